"""autopilot.geometry against independent references: scipy's Rotation and closed forms."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from autopilot.geometry import (
    EARTH_RADIUS_M,
    euler_to_quaternion,
    from_heading_frame,
    heading_rotation,
    local_ne,
    local_ne_e7,
    offset_latlon,
    quaternion_to_euler,
    to_heading_frame,
    wrap_pi,
)

RNG = np.random.default_rng(0)
ANGLES = [tuple(a) for a in RNG.uniform([-3, -1.5, -3], [3, 1.5, 3], size=(20, 3))]


@pytest.mark.parametrize("roll,pitch,yaw", ANGLES)
def test_quaternion_matches_scipy_zyx_euler(roll, pitch, yaw):
    x, y, z, w = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()  # scipy: scalar last
    q = euler_to_quaternion(roll, pitch, yaw)
    assert np.allclose(q, [w, x, y, z]) or np.allclose(q, [-w, -x, -y, -z])
    assert np.allclose(quaternion_to_euler(q), [roll, pitch, yaw])


def test_wrap_pi():
    for a in np.linspace(-20, 20, 101):
        w = wrap_pi(a)
        assert -math.pi <= w < math.pi and math.isclose(math.cos(w), math.cos(a), abs_tol=1e-12)
        assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-12)


@pytest.mark.parametrize("heading", [0.0, 0.7, math.pi / 2, -2.5])
def test_heading_frame_round_trip_and_rotation(heading):
    north, east = 2.0, -3.0
    x, y = to_heading_frame(north, east, heading)
    assert np.allclose(from_heading_frame(x, y, heading), (north, east))
    assert np.allclose(heading_rotation(heading) @ [x, y], [north, east])
    # facing east (psi = 90 deg), north is to the left: y = -north
    if heading == math.pi / 2:
        assert np.allclose((x, y), (east, -north))


def test_local_ne_and_its_inverse():
    home = (47.397742, 8.545594)
    lat, lon = offset_latlon(120.0, -35.0, home)
    assert np.allclose(local_ne(lat, lon, home), (120.0, -35.0))
    assert np.allclose(local_ne_e7(lat * 1e7, lon * 1e7, (home[0] * 1e7, home[1] * 1e7)), (120.0, -35.0))
    # one degree of latitude is 2 pi R / 360 on this sphere, one of longitude that times cos(lat)
    assert math.isclose(local_ne(1.0, 0.0, (0.0, 0.0))[0], 2 * math.pi * EARTH_RADIUS_M / 360)
    assert math.isclose(local_ne(60.0, 1.0, (60.0, 0.0))[1], math.pi * EARTH_RADIUS_M / 360, rel_tol=1e-12)
