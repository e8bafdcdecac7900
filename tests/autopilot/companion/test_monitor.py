"""The safety monitor's rules, cycle by cycle (no vehicle: states in, verdicts out)."""

import numpy as np
import pytest

from autopilot.companion.missions import Fence
from autopilot.companion.monitor import MonitorLimits, SafetyMonitor
from autopilot.vehicle.telemetry import EstimatorStatus, GpsFix, estimator_sample

DT = 0.04
FENCE = Fence.box(-3, 3, -4, 4)


def state(vx=0.0, vy=0.0, x=0.0, y=0.0, roll=0.0, pitch=0.0):
    return np.array([roll, pitch, 0.0, 0.0, vx, vy, x, y])


def run(monitor, states, t0=0.0, status=None):
    return [monitor.observe(t0 + k * DT, s, status) for k, s in enumerate(states)]


def test_a_vehicle_inside_the_box_and_fence_flies():
    m = SafetyMonitor(0.0, FENCE)
    assert all(v.action == "fly" for v in run(m, [state(vx=0.98, x=1.0)] * 50))
    assert m.trips == []


def test_overspeed_for_two_cycles_holds_inside_the_fence():
    m = SafetyMonitor(0.0, FENCE)
    v = run(m, [state(vx=1.2, x=0.0)] * 3)
    assert [x.action for x in v] == ["fly", "hold", "hold"]
    assert v[1].tripped and "speed 1.20 m/s" in v[1].reason
    assert FENCE.contains(*v[1].hold_ne_m, margin_m=0.5)


def test_one_noisy_sample_above_the_box_does_not_trip():
    m = SafetyMonitor(0.0, FENCE)
    assert [x.action for x in run(m, [state(vx=1.2), state(vx=1.0), state(vx=1.2), state(vx=1.0)])] == ["fly"] * 4


def test_accelerating_out_of_the_box_trips_at_once():
    """Above the box and pitched down (accelerating +x at g tan 0.2 = 2 m/s^2): no second cycle."""
    m = SafetyMonitor(0.0, FENCE)
    v = m.observe(0.0, state(vx=1.08, pitch=-0.2), None)
    assert v.action == "hold"
    braking = SafetyMonitor(0.0, FENCE).observe(0.0, state(vx=1.08, pitch=0.2), None)
    assert braking.action == "fly"  # the same speed while braking is fine


def test_stopping_point_outside_the_fence_trips_before_the_fence():
    m = SafetyMonitor(0.0, FENCE)
    # 1 m/s towards north at 2.35 m: stops 0.3 + 1 / 5 = 0.5 m later, at 2.85 m: 0.15 m inside the 3 m
    # fence, outside the margin (0.1 s at 1 m/s: 0.1 m)
    assert m.observe(0.0, state(vx=1.0, x=2.35), None).action == "fly"
    assert m.observe(DT, state(vx=1.0, x=2.45), None).action == "fly"  # the evidence of one cycle
    v = m.observe(2 * DT, state(vx=1.0, x=2.46), None)  # ... and of a second: the stopping point stays in it
    assert v.action == "hold" and "would stop 0.04 m inside the fence (closer than 0.10 m at its speed)" in v.reason
    assert FENCE.contains(*v.hold_ne_m, margin_m=0.5)
    late = run(SafetyMonitor(0.0, FENCE), [state(vx=1.0, x=2.6)] * 2)[-1]
    assert late.action == "hold" and "would stop outside the fence (0.10 m beyond" in late.reason


def test_the_stop_margin_grows_with_the_speed():
    """The trip comes about two cycles late, so the margin is the distance 0.1 s flies: at 3 m/s
    north a stopping point 0.25 m inside the fence trips (0.9 + 9 / 5 = 2.7 m ahead of 0.05 m), while
    at 1 m/s the same 0.25 m flies on (a normal flight at 1.3 m/s ground speed must not hold)."""
    at_3 = MonitorLimits(speed_limit_mps=3.0)
    fast = run(SafetyMonitor(0.0, FENCE, limits=at_3), [state(vx=3.0, x=0.05)] * 2)[-1]
    assert fast.action == "hold" and "would stop 0.25 m inside the fence (closer than 0.30 m" in fast.reason
    assert run(SafetyMonitor(0.0, FENCE, limits=at_3), [state(vx=3.0, x=-0.05)] * 3)[-1].action == "fly"  # 0.35 m in
    slow = run(SafetyMonitor(0.0, FENCE), [state(vx=1.0, x=2.25)] * 3)  # stops at 2.75: 0.25 m inside
    assert [v.action for v in slow] == ["fly"] * 3


def test_outside_the_fence_holds_at_a_point_pulled_inside():
    m = SafetyMonitor(0.0, FENCE)
    v = run(m, [state(x=5.0, y=6.0)] * 2)[-1]
    assert v.action == "hold" and "is outside the fence" in v.reason
    assert FENCE.contains(*v.hold_ne_m, margin_m=0.5)


def test_one_frame_outside_the_fence_does_not_trip_and_a_hold_is_where_the_vehicle_was():
    """The fence needs the evidence of consecutive cycles; the hold point is the one the caller's
    trusted positions give (the estimator's median of its accepted positions), not the frame's."""
    m = SafetyMonitor(0.0, FENCE)
    assert [v.action for v in run(m, [state(x=1.0), state(x=99_996.0), state(x=1.0)])] == ["fly"] * 3
    m2 = SafetyMonitor(0.0, FENCE)
    run(m2, [state(x=5.0)])
    trip = m2.observe(DT, state(x=5.0), None, position_ne=(1.0, 1.0))
    assert trip.tripped and trip.hold_ne_m == (1.0, 1.0)  # inside: held where the vehicle is


def test_a_stale_state_holds_at_the_last_trusted_position_and_a_second_lands():
    m = SafetyMonitor(0.0, FENCE, limits=MonitorLimits(clear_s=0.5))
    v = m.observe_stale(0.0, "samples refused", (1.5, -2.0))
    assert v.action == "hold" and v.tripped and v.hold_ne_m == (1.5, -2.0) and "no trusted state" in v.reason
    run(m, [state()] * 20, t0=1.0)
    assert not m.holding
    second = m.observe_stale(3.0, "samples refused", (0.0, 0.0))
    assert second.action == "hold" and second.tripped and "then landing" in second.reason
    # without a state the speed is unknown: LAND after holding for land_after_s
    assert m.observe_stale(7.9, "samples refused", (0.0, 0.0)).action == "hold"
    assert m.observe_stale(8.0, "samples refused", (0.0, 0.0)).action == "land"


def test_a_second_trip_that_never_slows_lands_after_holding_land_after_s():
    m = SafetyMonitor(0.0, FENCE, limits=MonitorLimits(clear_s=0.5, land_after_s=2.0))
    run(m, [state(vx=1.3)] * 2)
    run(m, [state()] * 20, t0=1.0)
    assert run(m, [state(vx=1.3)] * 2, t0=3.0)[-1].action == "hold"
    assert run(m, [state(vx=1.3)] * 40, t0=3.1)[-1].action == "hold"  # until 4.66 s: held 1.6 s
    assert m.observe(5.05, state(vx=1.3), None).action == "land"


def test_the_stopping_point_keeps_the_tilts_acceleration_over_the_reaction_time():
    """1 m/s north at 1.9 m: braking at once it stops at 1.9 + 0.3 + 0.2 = 2.4 m, well inside the 3 m
    fence; pitched down 0.2 rad it is still accelerating (g tan 0.2 = 1.99 m/s^2) for the 0.3 s the
    autopilot takes to respond: 1.9 + 0.39 + 1.6^2 / 5 = 2.80 m; from 2.05 m that is 2.95 m, within
    the margin (0.1 m at 1 m/s): it trips."""
    from autopilot.companion.monitor import stopping_point

    lim = MonitorLimits()
    assert stopping_point(state(vx=1.0, x=1.9), lim) == pytest.approx((2.4, 0.0))
    accelerating = state(vx=1.0, x=1.9, pitch=-0.2)
    w = 1.0 + 9.80665 * np.tan(0.2) * 0.3
    expected = 1.9 + 0.3 + 0.5 * 9.80665 * np.tan(0.2) * 0.09 + w * w / 5.0
    assert stopping_point(accelerating, lim) == pytest.approx((expected, 0.0))
    assert expected == pytest.approx(2.80, abs=0.005)
    level = state(vx=1.0, x=2.05)
    assert [v.action for v in run(SafetyMonitor(0.0, FENCE), [level] * 3)] == ["fly"] * 3  # stops at 2.55
    tilted = run(SafetyMonitor(0.0, FENCE), [state(vx=1.0, x=2.05, pitch=-0.2)] * 2)
    assert tilted[-1].action == "hold" and "would stop 0.05 m inside the fence" in tilted[-1].reason


def test_heading_frame_is_rotated_into_north_east():
    """Heading east: x forward is east. 2.6 m forward at 1 m/s is inside the fence's +-4 m east."""
    m = SafetyMonitor(np.pi / 2, FENCE)
    assert m.observe(0.0, state(vx=1.0, x=2.6), None).action == "fly"


def test_resumes_after_clear_then_a_second_trip_lands():
    m = SafetyMonitor(0.0, FENCE, limits=MonitorLimits(clear_s=1.0, second_trip_s=30.0))
    run(m, [state(vx=1.3)] * 2)
    assert m.holding
    v = run(m, [state()] * 30, t0=1.0)
    assert v[-1].action == "fly" and any(x.cleared for x in v)
    assert sum(x.cleared for x in v) == 1
    v = run(m, [state(vy=-1.3)] * 2, t0=5.0)
    # the second trip holds until the vehicle has stopped (ArduCopter's LAND brakes no harder than
    # its hold, and 4 m/s near the fence left it): then LAND, and it stays landing
    assert v[-1].action == "hold" and v[-1].tripped and "second safety trip" in v[-1].reason
    assert FENCE.contains(*v[-1].hold_ne_m, margin_m=0.5)
    braking = run(m, [state(vy=-1.0), state(vy=-0.6), state(vy=-0.31)], t0=5.1)
    assert [x.action for x in braking] == ["hold"] * 3
    landing = m.observe(5.3, state(vy=-0.2), None)
    assert landing.action == "land" and "stopped (0.20 m/s) after a second safety trip" in landing.reason
    assert m.observe(6.0, state(vy=-1.0), None).action == "land"


def test_a_second_trip_long_after_the_first_holds_again():
    m = SafetyMonitor(0.0, FENCE, limits=MonitorLimits(clear_s=0.5, second_trip_s=10.0))
    run(m, [state(vx=1.3)] * 2)
    run(m, [state()] * 20, t0=1.0)
    assert run(m, [state(vx=1.3)] * 2, t0=30.0)[-1].action == "hold"


def test_a_streak_of_planner_fallbacks_trips():
    m = SafetyMonitor(0.0, FENCE)
    v = run(m, [state()] * 10, status="fallback")
    assert v[-2].action == "fly" and v[-1].action == "hold" and "10 planner fallbacks" in v[-1].reason


def test_leaving_the_training_data_trips():
    lo = np.array([-0.3, -0.3, -2, -2, -1, -1, -5, -5, -0.3, -0.3])
    m = SafetyMonitor(0.0, None, lo, -lo)
    assert run(m, [state(roll=0.55)] * 20)[-1].action == "fly"  # inside the 50 % widening
    v = run(m, [state(roll=0.65)] * 10, t0=1.0)
    assert v[-1].action == "hold" and "outside the range the model was trained on (roll_rad 0.65)" in v[-1].reason


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_state_never_flies(bad):
    """The estimator refuses non-finite telemetry; if one reached the monitor it must not pass as fine."""
    m = SafetyMonitor(0.0, FENCE)
    v = m.observe(0.0, state(vx=bad), None)
    assert v.action == "hold"


HEALTHY_FLAGS = 0x033F  # what ArduCopter 4.7 SITL's EKF3 reports in flight with GPS


def ekf(position_ratio=0.01, velocity_ratio=0.01, flags=HEALTHY_FLAGS):
    return EstimatorStatus(flags, velocity_ratio, position_ratio, 0.0, 0.0)


def test_one_high_innovation_report_does_not_trip_two_in_a_row_descend_for_good():
    m = SafetyMonitor(0.0, FENCE)
    m.observe_estimator(ekf(position_ratio=0.64))
    assert run(m, [state()])[0].action == "fly"
    m.observe_estimator(ekf())  # the streak is broken
    m.observe_estimator(ekf(position_ratio=0.64))
    assert run(m, [state()])[0].action == "fly"
    m.observe_estimator(ekf(position_ratio=0.5))
    v = run(m, [state()] * 3, t0=1.0)
    assert [x.action for x in v] == ["descend"] * 3 and v[0].tripped and not v[1].tripped
    assert "EKF horizontal position innovation at 0.50 of its gate" in v[0].reason
    for _ in range(10):  # the EKF settles: the frame it settled on is not trusted again
        m.observe_estimator(ekf())
    assert run(m, [state()] * 200, t0=2.0)[-1].action == "descend"
    assert m.estimate_degraded and len(m.trips) == 1


def test_ekf_flags_without_a_gps_position_and_a_lost_fix_each_descend():
    m = SafetyMonitor(0.0, FENCE)
    no_gps = ekf(flags=HEALTHY_FLAGS & ~0x10 | 0x80)  # no absolute position, constant-position mode
    m.observe_estimator(no_gps)
    m.observe_estimator(no_gps)
    v = run(m, [state()])[0]
    assert v.action == "descend" and "no absolute horizontal position" in v.reason and "constant-position" in v.reason
    m = SafetyMonitor(0.0, FENCE)
    m.observe_gps(GpsFix(3, 10))
    m.observe_gps(GpsFix(1, 3))
    assert run(m, [state()])[0].action == "fly"
    m.observe_gps(GpsFix(1, 3))
    v = run(m, [state()])[0]
    assert v.action == "descend" and "GPS without a 3D fix (fix type 1, 3 satellites)" in v.reason


def test_a_degraded_estimate_overrides_a_hold_and_a_stale_state():
    m = SafetyMonitor(0.0, FENCE)
    assert run(m, [state(vx=1.3)] * 3)[-1].action == "hold"
    m.observe_estimator(ekf(velocity_ratio=0.9))
    m.observe_estimator(ekf(velocity_ratio=0.9))
    v = run(m, [state(vx=1.3)], t0=1.0)[0]
    assert v.action == "descend" and v.tripped and "velocity innovation at 0.90" in v.reason
    assert m.observe_stale(2.0, "samples refused", None).action == "descend"


def test_estimator_samples_refuse_broken_ratios():
    from pymavlink.dialects.v20 import ardupilotmega as mav

    def report(ratio):
        return mav.MAVLink_ekf_status_report_message(HEALTHY_FLAGS, ratio, 0.1, 0.0, 0.0, 0.0, 0.0)

    assert estimator_sample(report(0.2)) == EstimatorStatus(HEALTHY_FLAGS, 0.2, 0.1, 0.0, 0.0)
    assert estimator_sample(report(0.2)).position_flags_ok
    for bad in (float("nan"), float("inf"), -0.1, 1e30):
        assert estimator_sample(report(bad)) is None


def test_a_disk_speed_limit_judges_the_horizontal_speed_and_the_box_each_axis():
    diagonal = [state(vx=0.85, vy=0.85)] * 3  # 1.20 m/s along the diagonal, 0.85 on each axis
    box = SafetyMonitor(0.0, FENCE)
    assert all(v.action == "fly" for v in run(box, diagonal))
    disk = SafetyMonitor(0.0, FENCE, limits=MonitorLimits(speed_shape="disk"))
    verdicts = run(disk, diagonal)
    assert verdicts[-1].action == "hold" and "1.20 m/s above the 1 m/s speed limit" in verdicts[-1].reason


def test_the_limited_speed_is_the_largest_axis_for_the_box_and_the_norm_for_the_disk():
    from autopilot.geometry import limited_speed_mps

    assert limited_speed_mps(0.6, -0.8, "box") == pytest.approx(0.8)
    assert limited_speed_mps(0.6, -0.8, "disk") == pytest.approx(1.0)
    assert limited_speed_mps(np.array([0.3, 1.0]), np.array([0.4, 0.0]), "disk") == pytest.approx([0.5, 1.0])
    with pytest.raises(ValueError, match="box or a disk"):
        limited_speed_mps(1.0, 1.0, "circle")


def test_the_stopping_points_speed_is_its_time_derivative_under_the_tilts_acceleration():
    """Against finite differences: the vehicle flown forward 1 us at the acceleration its tilt gives
    (v += a dt, p += v dt), its stopping point moves by `stopping_point_velocity_mps` x 1 us; level it
    is the vehicle's velocity."""
    from autopilot.companion.monitor import stopping_point, stopping_point_velocity_mps, tilt_acceleration_mps2

    lim = MonitorLimits()
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = state(vx=rng.normal(), vy=rng.normal(), roll=0.2 * rng.normal(), pitch=0.2 * rng.normal(), x=1.0)
        age, dt = 0.05 * rng.random(), 1e-6
        a = tilt_acceleration_mps2(x)
        later = x.copy()
        later[6:8] += x[4:6] * dt + 0.5 * a * dt * dt
        later[4:6] += a * dt
        moved = np.subtract(stopping_point(later, lim, age), stopping_point(x, lim, age)) / dt
        assert stopping_point_velocity_mps(x, lim, age) == pytest.approx(moved, rel=1e-4, abs=1e-6)
    assert stopping_point_velocity_mps(state(vx=0.6, vy=0.8), lim) == pytest.approx([0.6, 0.8])


def test_a_vehicle_accelerating_at_the_fence_trips_on_the_stopping_points_speed():
    """0.87 m/s towards the north fence and pitched down 0.13 rad (a wrong model's flight on the
    firmware): its stopping point comes closer at 1.9 m/s, so the margin is 0.19 m, not the 0.09 m its
    speed flies in 0.1 s. A stopping point 0.15 m inside trips; level at the same speed it flies on;
    tilted the same way but flying along the fence (east), the stopping point comes no closer: it
    flies on too."""
    from autopilot.companion.monitor import stopping_point

    lim = MonitorLimits()
    tilted = state(vx=0.87, pitch=-0.13)
    x = 3.0 - 0.15 - stopping_point(tilted, lim)[0]  # the stopping point 0.15 m inside
    tripped = run(SafetyMonitor(0.0, FENCE), [state(vx=0.87, pitch=-0.13, x=x)] * 2)[-1]
    assert (
        tripped.action == "hold"
        and "would stop 0.15 m inside the fence (closer than 0.19 m as fast as its stopping point comes"
        in tripped.reason
    )
    level_x = 3.0 - 0.15 - stopping_point(state(vx=0.87), lim)[0]
    assert [v.action for v in run(SafetyMonitor(0.0, FENCE), [state(vx=0.87, x=level_x)] * 3)] == ["fly"] * 3
    along = state(vy=0.87, roll=0.13)  # accelerating east, 1.5 m from the east fence (4 m)
    y = 4.0 - 1.5 - stopping_point(along, lim)[1]
    near_north = [state(vy=0.87, roll=0.13, x=2.85, y=y)] * 3  # 0.15 m from the north fence, flying along it
    assert [v.action for v in run(SafetyMonitor(0.0, FENCE), near_north)] == ["fly"] * 3


def test_the_stopping_point_counts_the_states_age():
    """A state 0.1 s old when the hold reaches the autopilot: the vehicle has flown on 0.1 s at its
    speed meanwhile. 1 m/s north at 2.32 m stops at 2.82 m (0.18 m inside the 3 m fence: flies)
    with a fresh state, at 2.92 m (0.08 m inside: within the 0.1 m margin, it trips) with a 0.1 s
    old one."""
    from autopilot.companion.monitor import stopping_point

    lim = MonitorLimits()
    assert stopping_point(state(vx=1.0, x=2.3), lim, age_s=0.1) == pytest.approx((2.3 + 0.4 + 0.2, 0.0))
    fresh = run(SafetyMonitor(0.0, FENCE), [state(vx=1.0, x=2.32)] * 3)
    assert [v.action for v in fresh] == ["fly"] * 3
    m = SafetyMonitor(0.0, FENCE)
    late = [m.observe(k * DT, state(vx=1.0, x=2.32), None, age_s=0.1) for k in range(2)]
    assert late[-1].action == "hold" and "would stop 0.08 m inside the fence" in late[-1].reason


def test_the_planners_stopping_margins_are_the_monitors_stopping_point_towards_each_row():
    """For a level vehicle the stopping point moves v (reaction_s + |v| / (2 brake)) along the velocity:
    towards a row (unit or not) by that projected, plus the margin 0.1 s |v|; away from it, only the margin."""
    from autopilot.companion.monitor import stopping_point, stopping_row_margins_m

    lim = MonitorLimits()
    rows = np.array([[1.0, 0.0], [0.0, -2.0], [-3.0, 4.0]])  # x <= ., -2 y <= ., a slanted row (norm 5)
    rng = np.random.default_rng(0)
    v = rng.normal(size=(20, 2)) * 2.0
    got = stopping_row_margins_m(v, rows, lim)
    for t in range(len(v)):
        x = state(vx=v[t, 0], vy=v[t, 1])
        travel = np.array(stopping_point(x, lim))  # from the origin
        for i, r in enumerate(rows):
            n = r / np.linalg.norm(r)
            want = max(float(n @ travel), 0.0) + 0.1 * np.hypot(*v[t])
            assert got[t, i] == pytest.approx(want * np.linalg.norm(r))
    # 3 m/s straight at the first row: 3 (0.3 + 3 / 5) + 0.3 = 3.0 m
    assert stopping_row_margins_m(np.array([[3.0, 0.0]]), rows[:1], lim)[0, 0] == pytest.approx(3.0)
