"""The state estimator's physics gate, sample by sample (no vehicle: samples in, states out)."""

import math

import numpy as np
import pytest

from autopilot.companion.estimate import GateLimits, StateEstimator
from autopilot.vehicle import Attitude, LocalPosition

DT = 0.02  # 50 Hz


def position(t, n, e=0.0, d=-2.0, vn=0.0, ve=0.0, vd=0.0):
    return LocalPosition(t, n, e, d, vn, ve, vd)


def attitude(t, roll=0.0, pitch=0.0, yaw=0.0, p=0.0, q=0.0):
    return Attitude(t, roll, pitch, yaw, p, q)


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def fly_straight(est, clock, t0, n0, vn, steps):
    """`steps` samples of both kinds along north at vn m/s; returns the last time and north."""
    t, n = t0, n0
    for _ in range(steps):
        t, n = t + DT, n + vn * DT
        clock.t = t
        est.update_attitude(attitude(t))
        est.update_position(position(t, n, vn=vn))
    return t, n


def test_one_impossible_position_is_refused_and_the_state_stays_where_physics_puts_it():
    clock = Clock()
    est = StateEstimator(clock=clock)
    t, n = fly_straight(est, clock, 0.0, 0.0, 1.0, 50)
    est.update_position(position(t + DT, 99_996.0, vn=1.0))  # one frame 100 km away, at a plausible speed
    assert est.refused["position"] == 1 and est.resets == 0
    assert est.estimate().values[6] == pytest.approx(n)  # x: where the vehicle is, not the frame
    t, n = fly_straight(est, clock, t + DT, n + DT, 1.0, 10)  # the real stream goes on, accepted
    assert est.refused["position"] == 1 and est.estimate().values[6] == pytest.approx(n)


@pytest.mark.parametrize(
    "bad",
    [
        dict(n=0.6),  # 0.6 m in 20 ms at rest: beyond 0.5 a dt^2 + noise
        dict(n=0.0, vn=1.5),  # 1.5 m/s more in 20 ms: beyond a dt + noise
    ],
)
def test_position_and_velocity_jumps_beyond_physics_are_refused(bad):
    clock = Clock()
    est = StateEstimator(clock=clock)
    fly_straight(est, clock, 0.0, 0.0, 0.0, 10)
    clock.t += DT
    est.update_position(position(clock.t, **bad))
    assert est.refused["position"] == 1


def test_what_physics_allows_is_accepted():
    """The bound against its formula: |p - p0 - v0 dt| <= a dt^2 / 2 + noise, |v - v0| <= a dt + noise."""
    lim = GateLimits()
    clock = Clock()
    est = StateEstimator(clock=clock, limits=lim)
    fly_straight(est, clock, 0.0, 0.0, 0.0, 10)
    dt = 0.1
    clock.t += dt
    edge = 0.5 * lim.accel_mps2 * dt**2 + lim.position_noise_m
    est.update_position(position(clock.t, 0.99 * edge, vn=0.99 * (lim.accel_mps2 * dt + lim.velocity_noise_mps)))
    assert est.refused["position"] == 0
    clock.t += dt
    est.update_position(position(clock.t, est.position.north_m + est.position.north_mps * dt + 1.01 * edge))
    assert est.refused["position"] == 1


def test_a_turn_faster_than_any_body_rate_is_refused():
    clock = Clock()
    est = StateEstimator(clock=clock)
    fly_straight(est, clock, 0.0, 0.0, 0.0, 5)
    clock.t += DT
    est.update_attitude(attitude(clock.t, roll=1.0))  # 1 rad in 20 ms: 50 rad/s
    assert est.refused["attitude"] == 1
    est.update_attitude(attitude(clock.t + DT, roll=0.1))  # 0.1 rad in 40 ms: fine
    assert est.refused["attitude"] == 1 and est.attitude.roll_rad == 0.1


def test_a_jump_that_persists_and_agrees_with_itself_is_taken_as_a_reset():
    """An EKF reset: the position moves 3 m at once and stays there; after `reset_samples` samples
    that agree with each other it is the state, counted and reported once."""
    clock = Clock()
    est = StateEstimator(clock=clock)
    t, _ = fly_straight(est, clock, 0.0, 0.0, 0.0, 10)
    needed = round(GateLimits().reset_span_s / DT) + 1  # 0.2 s of agreeing samples: 11 at 50 Hz
    for k in range(1, needed + 1):
        clock.t = t + k * DT
        est.update_position(position(clock.t, 3.0))
        est.update_attitude(attitude(clock.t))
        assert est.resets == (k == needed)
    assert est.refused["position"] == needed - 1
    assert est.estimate().values[6] == pytest.approx(3.0)
    assert est.take_reset() and not est.take_reset()


def test_jumps_interleaved_with_the_real_stream_never_become_a_reset():
    """Hostile frames that agree with each other, many between each two of the vehicle's own: each
    real sample keeps the track, so no run of agreeing jumps lasts."""
    clock = Clock()
    est = StateEstimator(clock=clock)
    t, n = 0.0, 0.0
    for _ in range(100):
        t, n = fly_straight(est, clock, t, n, 0.5, 1)
        for j in range(1, 10):  # nine at 50 m, each a plausible 2 ms after the one before
            est.update_position(position(t + 0.002 * j, 50.0, vn=0.5))
    assert est.resets == 0 and est.refused["position"] == 900
    assert est.estimate().values[6] == pytest.approx(n)


def test_a_sample_stamped_past_the_vehicle_clock_is_refused_and_a_stale_state_is_none():
    clock = Clock()
    est = StateEstimator(clock=clock, stale_s=0.3)
    t, _ = fly_straight(est, clock, 0.0, 0.0, 0.0, 10)
    est.update_position(position(t + 1e6, 0.0))  # a spoofed time_boot_ms
    assert est.refused["position"] == 1
    assert est.estimate() is not None
    for k in range(1, 20):  # 0.4 s of refused positions while the vehicle's clock runs on
        clock.t = t + k * DT
        est.update_attitude(attitude(clock.t))
        est.update_position(position(clock.t, 40.0 + k))  # jumps that do not agree with each other either
    assert est.estimate() is None  # stale: no accepted position for 0.38 s
    assert est.trusted_position_ne() == (pytest.approx(0.0), pytest.approx(0.0))


def test_the_trusted_position_is_the_median_of_the_recent_accepted_ones():
    clock = Clock()
    est = StateEstimator(clock=clock)
    fly_straight(est, clock, 0.0, 0.0, 1.0, 50)  # 1 m/s for 1 s: the last 0.5 s span 0.5 .. 1.0 m
    n, e = est.trusted_position_ne()
    assert n == pytest.approx(np.median(np.arange(26, 51) * DT)) and e == 0.0
    assert not math.isnan(n)


def test_an_attitude_ahead_of_its_position_after_a_gap_pairs_with_the_earlier_one():
    """A router slowed both streams: after 0.21 s without frames the attitude arrives a moment
    before the position stamped with it. In between, the estimate is the last consistent pair (no
    cycle without a state), and with the position, the new pair; pairs further apart than
    `max_age_s` are no state."""
    clock = Clock()
    est = StateEstimator(clock=clock)
    t, n = fly_straight(est, clock, 0.0, 0.0, 1.0, 50)
    before = est.estimate()
    clock.t = t + 0.21
    est.update_attitude(attitude(t + 0.21, pitch=-0.1))
    between = est.estimate()
    assert between is not None and between.t_s == before.t_s and between.values[1] == 0.0
    est.update_position(position(t + 0.21, n + 0.21, vn=1.0))
    after = est.estimate()
    assert (
        after.t_s == pytest.approx(t + 0.21) and after.values[1] == -0.1 and after.values[6] == pytest.approx(n + 0.21)
    )
    clock.t = t + 0.5
    est.update_position(position(t + 0.5, n + 0.5, vn=1.0))  # the attitude stream stopped: 0.29 s apart
    assert est.estimate().t_s == pytest.approx(t + 0.21)  # the last pair, not the lone position
    clock.t = t + 0.6
    assert est.estimate() is None  # that pair is now 0.39 s old on the vehicle's clock: stale
