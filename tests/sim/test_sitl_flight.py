"""The SITL process flown by a pymavlink ground station over loopback UDP; each test on a fresh vehicle."""

import math
import random

import numpy as np
import pytest

from autopilot.geometry import euler_to_quaternion
from tests.sim.conftest import HOME_ALT_M, TAKEOFF_ALT_M

pytestmark = pytest.mark.sitl

GUIDED, LAND, GUIDED_NOGPS = 4, 9, 20
ACCEPTED, FAILED = 0, 4


def test_heartbeat_and_quiet_until_asked(gcs):
    hb = gcs.receive("HEARTBEAT")
    assert (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode) == (2, 3, 81, 0)
    heard = gcs.receive_until("HEARTBEAT", 3)  # 2 s of vehicle time
    assert {m.get_type() for m in heard} == {"HEARTBEAT"}


def test_message_interval_is_honoured_in_vehicle_time(gcs):
    assert gcs.set_interval(30, 25) == ACCEPTED
    gcs.drain()
    stamps = [m.time_boot_ms for m in gcs.receive_n("ATTITUDE", 50)]
    rate_hz = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1000)
    assert abs(rate_hz - 25) < 1.5
    assert gcs.command(511, 30, -1) == ACCEPTED


def test_guided_arm_takeoff_and_hold(gcs):
    gcs.arm_in_guided()  # after the position estimate: before it ArduCopter refuses both
    assert gcs.command(400, 1) == ACCEPTED  # a resend is idempotent
    hb = gcs.wait_for("HEARTBEAT", lambda m: m.base_mode & 128, 3)
    assert hb.base_mode == 217 and hb.custom_mode == GUIDED
    assert gcs.command(22, 0, 0, 0, 0, 0, 0, 5.0) == ACCEPTED
    assert gcs.set_interval(108, 10) == ACCEPTED  # SIM_STATE: the truth
    assert gcs.wait_for("SIM_STATE", lambda m: m.alt - HOME_ALT_M > 4.8, 15) is not None
    gcs.receive_n("SIM_STATE", 20)  # 2 s of vehicle time
    alts = [m.alt - HOME_ALT_M for m in gcs.receive_n("SIM_STATE", 20)]
    assert max(abs(a - 5.0) for a in alts) < 0.2


def test_position_target_in_guided_and_refusals(flying):
    gcs = flying
    assert gcs.command(999) == 3  # an unknown command: MAV_RESULT_UNSUPPORTED
    assert gcs.command(176, 1, 77) == FAILED  # no such mode
    assert gcs.command(22, 0, 0, 0, 0, 0, 0, 8.0) == FAILED  # already flying: takeoff refused
    mask = 0b110111111000  # position only
    gcs.conn.mav.set_position_target_local_ned_send(0, 1, 1, 1, mask, 2.0, 1.0, -5.0, 0, 0, 0, 0, 0, 0, 0, 0)
    lat0 = gcs.receive("SIM_STATE").lat_int  # degE7: 1 unit is 1.1 cm north
    s = gcs.wait_for("SIM_STATE", lambda m: abs(m.vn) < 0.05 and abs(m.lat_int - lat0) > 150, 15)
    assert s is not None
    north = (s.lat_int - lat0) / 1e7 * 111_320
    assert abs(north - 2.0) < 0.3
    gcs.conn.mav.set_position_target_local_ned_send(0, 1, 1, 1, mask, 0.0, 0.0, -5.0, 0, 0, 0, 0, 0, 0, 0, 0)
    assert gcs.wait_for("SIM_STATE", lambda m: abs(m.lat_int - lat0) < 30 and abs(m.vn) < 0.05, 15) is not None


def test_garbage_and_nan_targets_change_nothing(flying):
    gcs = flying
    rng = random.Random(0)
    for _ in range(50):  # garbage from the GCS's socket (the vehicle's udpout link hears only its peer)
        gcs.conn.write(rng.randbytes(rng.randint(1, 280)))
    nan_q = [math.nan, 0.0, 0.0, 0.0]
    gcs.conn.mav.set_attitude_target_send(0, 1, 1, 0x07, nan_q, 0, 0, 0, 0.5)
    gcs.conn.mav.set_position_target_local_ned_send(0, 1, 1, 1, 0b110111111000, math.nan, 0, -5, 0, 0, 0, 0, 0, 0, 0, 0)
    gcs.conn.mav.set_attitude_target_send(0, 1, 1, 0x07, [2.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.5)  # not unit length
    gcs.drain()
    for s in gcs.receive_n("SIM_STATE", 10):  # 1 s of vehicle time
        assert abs(s.alt - HOME_ALT_M - TAKEOFF_ALT_M) < 0.2 and abs(s.roll) < 0.02 and abs(s.pitch) < 0.02
    assert gcs.receive("HEARTBEAT").custom_mode == GUIDED


def test_attitude_targets_in_guided_nogps_then_timeout(flying):
    gcs = flying
    assert gcs.command(176, 1, GUIDED_NOGPS) == ACCEPTED
    assert gcs.wait_for("HEARTBEAT", lambda m: m.custom_mode == GUIDED_NOGPS, 3).base_mode == 209  # no guided bit
    assert gcs.set_interval(30, 20) == ACCEPTED  # ATTITUDE carries vehicle time; one target each: 20 Hz
    q = euler_to_quaternion(0.0, math.radians(-10.0), 0.0)
    gcs.drain()
    start = gcs.receive("SIM_STATE")
    t_sent = gcs.receive("ATTITUDE").time_boot_ms / 1000
    reached_s = None
    for _ in range(60):  # 20 Hz targets for 3 s of vehicle time
        gcs.conn.mav.set_attitude_target_send(0, 1, 1, 0x07, list(q), 0, 0, 0, 0.5)
        att = gcs.receive("ATTITUDE", timeout=1)
        if reached_s is None and abs(math.degrees(att.pitch) + 10) < 2:
            reached_s = att.time_boot_ms / 1000 - t_sent
    s = gcs.receive("SIM_STATE")
    assert reached_s is not None and reached_s < 0.5  # in vehicle time (ArduCopter SITL: 0.28 s)
    assert s.vn > 1.0 and abs(s.ve) < 0.2  # nose down flies north
    assert abs(s.alt - start.alt) < 0.5  # thrust 0.5 holds the altitude
    level = gcs.wait_for("SIM_STATE", lambda m: abs(m.pitch) < math.radians(1), 6)
    assert level is not None  # GUID_TIMEOUT levels it
    assert gcs.command(511, 30, -1) == ACCEPTED


def test_land_lands_and_disarms(flying):
    gcs = flying
    assert gcs.command(21) == ACCEPTED
    hb = gcs.wait_for("HEARTBEAT", lambda m: not m.base_mode & 128, 25)
    assert hb is not None and hb.custom_mode == LAND
    s = gcs.receive("SIM_STATE")
    assert s.alt - HOME_ALT_M < 0.15
    assert np.isfinite(s.lat)
