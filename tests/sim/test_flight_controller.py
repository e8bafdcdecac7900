import math

import numpy as np
import pytest

from autopilot.geometry import euler_to_quaternion, quaternion_to_euler
from autopilot.link.modes import COPTER_MODES
from sim.flight_controller import AttitudeTarget, FlightController
from sim.quadrotor_fdm import QuadrotorFdm, WindSettings


class Vehicle:
    """JSBSim airframe plus flight controller, stepped in process (no MAVLink)."""

    def __init__(self, delay_s=0.0):
        self.fdm, self.fc = QuadrotorFdm(), FlightController(position_estimate_delay_s=delay_s)

    def run(self, seconds, controller_hz=100):
        substeps = round(400 / controller_hz)
        for _ in range(int(round(seconds * controller_hz))):
            self.fdm.step(self.fc.update(self.fdm.truth(), 1 / controller_hz), substeps)
        return self.fdm.truth()

    def takeoff(self, alt=5.0):
        tr = self.fdm.truth()
        assert self.fc.set_mode(COPTER_MODES["GUIDED"], tr) and self.fc.arm(tr)[0]
        assert self.fc.takeoff(alt, self.fdm.truth())
        return self.run(9.0)


@pytest.fixture(scope="module")
def hovering():
    v = Vehicle()
    v.takeoff()
    return v


def test_arming_waits_for_a_position_estimate():
    v = Vehicle(delay_s=5.0)
    v.run(1.0)
    ok, why = v.fc.arm(v.fdm.truth())
    assert not ok and "Need Position Estimate" in why
    assert any("PreArm: Need Position Estimate" in t for _, t in v.fc.status_texts)
    v.run(4.5)
    assert v.fc.arm(v.fdm.truth())[0]


def test_takeoff_reaches_and_holds_5_m(hovering):
    heights = []
    for _ in range(10):
        heights.append(-hovering.run(0.3).position_ned_m[2])
    assert all(abs(h - 5.0) < 0.2 for h in heights)
    assert np.linalg.norm(hovering.fdm.truth().position_ned_m[:2]) < 0.2


def test_attitude_target_tilts_and_accelerates_the_right_way_then_times_out():
    v = Vehicle()
    v.takeoff()
    fc = v.fc
    assert fc.set_mode(COPTER_MODES["GUIDED_NOGPS"], v.fdm.truth())
    q = euler_to_quaternion(0.0, np.radians(-10.0), 0.0)  # nose down
    assert np.allclose(quaternion_to_euler(q), [0.0, np.radians(-10.0), 0.0])
    alt0 = -v.fdm.truth().position_ned_m[2]
    fc.set_attitude_target(AttitudeTarget(quaternion_to_euler(q), None, 0.5, v.fdm.truth().time_s))
    tr = v.run(0.5)
    assert abs(np.degrees(tr.euler_rad[1]) + 10.0) < 2.0
    tr = v.run(1.5)
    assert tr.velocity_ned_mps[0] > 1.5 and abs(tr.velocity_ned_mps[1]) < 0.1  # north, as nose-down pitch
    assert abs(-tr.position_ned_m[2] - alt0) < 0.3  # thrust 0.5 holds the altitude
    tr = v.run(2.5)  # GUID_TIMEOUT is 3 s after the target
    assert abs(np.degrees(tr.euler_rad[1])) < 1.0


def test_land_lands_and_disarms(hovering):
    assert hovering.fc.set_mode(COPTER_MODES["LAND"], hovering.fdm.truth())
    tr = hovering.run(14.0)
    assert tr.on_ground and not hovering.fc.armed


def test_raw_thrust_option_takes_off_and_holds_altitude_after_the_timeout():
    v = Vehicle()
    fc = v.fc
    fc.params["GUID_OPTIONS"] = 8.0  # SET_ATTITUDE_TARGET thrust is raw collective
    tr = v.fdm.truth()
    assert fc.set_mode(COPTER_MODES["GUIDED_NOGPS"], tr) and fc.arm(tr)[0]
    fc.set_attitude_target(AttitudeTarget(np.zeros(3), None, 0.6, tr.time_s))
    tr = v.run(2.5)
    assert not fc.landed and -tr.position_ned_m[2] > 1.0
    alt = -v.run(3.0).position_ned_m[2]  # the target is now older than GUID_TIMEOUT
    tr = v.run(3.0)
    assert fc.armed and abs(-tr.position_ned_m[2] - alt) < 1.0 and tr.velocity_ned_mps[2] < 0.5


def test_land_keeps_leaning_into_the_wind_it_takes_over_in():
    """As ArduCopter's AC_PosControl::init_xy_controller: a position mode starts its velocity loop's
    I term from the current lean. A vehicle holding its place against a 2 m/s wind on attitude
    targets then stays put when LAND takes over (with the I term at zero it drifted downwind)."""
    v = Vehicle()
    v.takeoff()  # in calm air: the position loop's I term has no wind in it
    v.fdm.wind = WindSettings(north_mps=2.0)
    fc = v.fc
    tr = v.fdm.truth()
    hold = tr.position_ned_m[:2].copy()
    assert fc.set_mode(COPTER_MODES["GUIDED"], tr)
    for _ in range(400):  # a pilot's loop on attitude targets: lean into the wind, hold the place
        tr = v.fdm.truth()
        pitch = float(np.clip(0.05 * (tr.position_ned_m[0] - hold[0]) + 0.1 * tr.velocity_ned_mps[0], -0.3, 0.3))
        fc.set_attitude_target(AttitudeTarget(np.array([0.0, pitch, 0.0]), None, 0.5, tr.time_s))
        tr = v.run(0.02, controller_hz=50)
    assert abs(tr.velocity_ned_mps[0]) < 0.1 and tr.euler_rad[1] > 0.02  # leaning back against the wind
    start = tr.position_ned_m[:2].copy()
    assert fc.set_mode(COPTER_MODES["LAND"], tr)
    drift = max(np.linalg.norm(v.run(0.1).position_ned_m[:2] - start) for _ in range(30))
    assert drift < 0.05, f"LAND drifted {drift:.3f} m downwind"


def test_sticks_map_to_a_lean_as_arducopters_and_the_scripted_pilot_inverts_it():
    """ArduPilot's mapping (dead zone 20 us, ANGLE_MAX 30 deg) against the pilot's inverse."""
    from autopilot.experiments.stick_pilot import ANGLE_MAX_RAD, lean_to_pwm
    from sim.flight_controller import stick_lean_rad, stick_unit

    assert stick_unit(1500) == stick_unit(1519) == stick_unit(1481) == 0.0  # the dead zone
    assert stick_unit(2000) == 1.0 and stick_unit(1000) == -1.0 and stick_unit(2100) == 1.0
    assert stick_unit(1760) == pytest.approx(0.5)
    for lean in (-0.2, -0.05, 0.01, 0.1, 0.25):
        roll, pitch = stick_lean_rad(lean_to_pwm(lean), 1500, ANGLE_MAX_RAD)
        assert roll == pytest.approx(lean, abs=0.002) and pitch == 0.0
        roll, pitch = stick_lean_rad(1500, lean_to_pwm(lean), ANGLE_MAX_RAD)
        assert pitch == pytest.approx(lean, abs=0.002) and roll == 0.0
    roll, pitch = stick_lean_rad(2000, 2000, ANGLE_MAX_RAD)  # both full: the total lean is limited
    assert math.hypot(math.tan(roll) / math.cos(pitch), math.tan(pitch)) == pytest.approx(math.tan(ANGLE_MAX_RAD))
