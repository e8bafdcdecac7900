"""The SITL's position estimate under a GPS glitch, against the closed form of its fusion."""

import math

import numpy as np

from autopilot.geometry import EARTH_RADIUS_M
from sim.estimate import FUSE_TAU_S, GLITCH_PARAMS, POSITION_GATE_M, PositionEstimate
from sim.quadrotor_fdm import VehicleTruth

DT = 0.01


def truth():
    z = np.zeros(3)
    return VehicleTruth(0.0, z, z, z, z, z, 2.0, False)


def test_without_a_glitch_the_estimate_is_the_truth():
    e = PositionEstimate(dict(GLITCH_PARAMS), 47.0)
    for _ in range(100):
        e.step(DT)
    t = truth()
    assert e.of(t) is t and e.position_ratio == 0.0 and e.velocity_ratio == 0.0


def test_a_glitch_slides_the_estimate_as_a_first_order_fusion_and_back():
    params = dict(GLITCH_PARAMS, SIM_GPS1_GLTCH_X=math.degrees(3.0 / EARTH_RADIUS_M))  # 3 m north
    e = PositionEstimate(params, 47.0)
    e.step(DT)
    assert abs(e.position_ratio - 3.0 / POSITION_GATE_M) < 0.01  # 0.8 at once, as EKF3 showed
    for k in range(2, 301):
        e.step(DT)
        t_s = k * DT
        exact = 3.0 * (1 - math.exp(-t_s / FUSE_TAU_S))
        assert abs(e.error_ne_m[0] - exact) < 0.02, (k, e.error_ne_m[0], exact)
        if k == 100:  # after 1 s the velocity is off by about 0.5 m/s, as EKF3's was
            assert 0.3 < e.velocity_error_ne_mps[0] < 0.7, e.velocity_error_ne_mps
    assert e.error_ne_m[1] == 0.0
    believed = e.of(truth())
    assert believed.position_ned_m[0] == e.error_ne_m[0] and believed.velocity_ned_mps[0] > 0
    params["SIM_GPS1_GLTCH_X"] = 0.0  # the glitch ends: the estimate slides back
    for _ in range(2000):
        e.step(DT)
    assert abs(e.error_ne_m[0]) < 0.01 and e.position_ratio < 0.01
