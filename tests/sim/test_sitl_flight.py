import math
import random
import time

import numpy as np

from sim.flight_controller import euler_to_quaternion

GUIDED, LAND, GUIDED_NOGPS = 4, 9, 20
ACCEPTED, FAILED = 0, 4


def test_heartbeat_and_quiet_until_asked(sitl):
    gcs, _, _ = sitl
    hb = gcs.latest("HEARTBEAT")
    assert (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode) == (2, 3, 81, 0)
    assert gcs.conn.recv_match(type=["ATTITUDE", "LOCAL_POSITION_NED"], blocking=True, timeout=1.5) is None


def test_message_interval_is_honoured_in_vehicle_time(sitl):
    gcs, _, _ = sitl
    assert gcs.set_interval(30, 25) == ACCEPTED
    gcs.drain()
    stamps = [gcs.latest("ATTITUDE").time_boot_ms for _ in range(50)]
    rate_hz = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1000)
    assert abs(rate_hz - 25) < 1.5
    assert gcs.command(511, 30, -1) == ACCEPTED


def test_guided_arm_takeoff_and_hold(sitl):
    gcs, _, _ = sitl
    assert gcs.command(176, 1, GUIDED) == ACCEPTED
    # before the position estimate ArduCopter refuses; the fixture's delay is 2 s after boot
    deadline = time.time() + 10
    while gcs.command(400, 1) != ACCEPTED:
        assert time.time() < deadline
        time.sleep(0.5)
    assert gcs.command(400, 1) == ACCEPTED  # a resend is idempotent
    hb = gcs.wait_for("HEARTBEAT", lambda m: m.base_mode & 128, 3)
    assert hb.base_mode == 217 and hb.custom_mode == GUIDED
    assert gcs.command(22, 0, 0, 0, 0, 0, 0, 5.0) == ACCEPTED
    assert gcs.set_interval(108, 10) == ACCEPTED  # SIM_STATE: the truth
    assert gcs.wait_for("SIM_STATE", lambda m: m.alt - 488.0 > 4.8, 15) is not None
    time.sleep(2.0)
    gcs.drain()
    alts = [gcs.latest("SIM_STATE").alt - 488.0 for _ in range(20)]
    assert max(abs(a - 5.0) for a in alts) < 0.2


def test_position_target_in_guided_and_refusals(sitl):
    gcs, _, _ = sitl
    assert gcs.command(999) == 3  # an unknown command: MAV_RESULT_UNSUPPORTED
    assert gcs.command(176, 1, 77) == FAILED  # no such mode
    assert gcs.command(22, 0, 0, 0, 0, 0, 0, 8.0) == FAILED  # already flying: takeoff refused
    mask = 0b110111111000  # position only
    gcs.conn.mav.set_position_target_local_ned_send(0, 1, 1, 1, mask, 2.0, 1.0, -5.0, 0, 0, 0, 0, 0, 0, 0, 0)
    lat0 = gcs.latest("SIM_STATE").lat_int  # degE7: 1 unit is 1.1 cm north
    s = gcs.wait_for("SIM_STATE", lambda m: abs(m.vn) < 0.05 and abs(m.lat_int - lat0) > 150, 15)
    assert s is not None
    north = (s.lat_int - lat0) / 1e7 * 111_320
    assert abs(north - 2.0) < 0.3
    gcs.conn.mav.set_position_target_local_ned_send(0, 1, 1, 1, mask, 0.0, 0.0, -5.0, 0, 0, 0, 0, 0, 0, 0, 0)
    assert gcs.wait_for("SIM_STATE", lambda m: abs(m.lat_int - lat0) < 30 and abs(m.vn) < 0.05, 15) is not None


def test_garbage_and_nan_targets_change_nothing(sitl):
    gcs, _, _ = sitl
    rng = random.Random(0)
    for _ in range(50):  # garbage from the GCS's socket (the vehicle's udpout link hears only its peer)
        gcs.conn.write(rng.randbytes(rng.randint(1, 280)))
    nan_q = [math.nan, 0.0, 0.0, 0.0]
    gcs.conn.mav.set_attitude_target_send(0, 1, 1, 0x07, nan_q, 0, 0, 0, 0.5)
    gcs.conn.mav.set_position_target_local_ned_send(0, 1, 1, 1, 0b110111111000, math.nan, 0, -5, 0, 0, 0, 0, 0, 0, 0, 0)
    gcs.conn.mav.set_attitude_target_send(0, 1, 1, 0x07, [2.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.5)  # not unit length
    time.sleep(1.0)
    gcs.drain()
    s = gcs.latest("SIM_STATE")
    assert abs(s.alt - 488.0 - 5.0) < 0.2 and abs(s.roll) < 0.02 and abs(s.pitch) < 0.02
    assert gcs.latest("HEARTBEAT").custom_mode == GUIDED


def test_attitude_targets_in_guided_nogps_then_timeout(sitl):
    gcs, _, _ = sitl
    assert gcs.command(176, 1, GUIDED_NOGPS) == ACCEPTED
    assert gcs.wait_for("HEARTBEAT", lambda m: m.custom_mode == GUIDED_NOGPS, 3).base_mode == 209  # no guided bit
    assert gcs.set_interval(30, 50) == ACCEPTED  # ATTITUDE carries vehicle time
    q = euler_to_quaternion(0.0, math.radians(-10.0), 0.0)
    gcs.drain()
    start = gcs.latest("SIM_STATE")
    t_sent = gcs.latest("ATTITUDE").time_boot_ms / 1000
    reached_s = None
    for _ in range(60):  # 20 Hz targets for about 3 s
        gcs.conn.mav.set_attitude_target_send(0, 1, 1, 0x07, list(q), 0, 0, 0, 0.5)
        att = gcs.latest("ATTITUDE", timeout=1)
        if reached_s is None and abs(math.degrees(att.pitch) + 10) < 2:
            reached_s = att.time_boot_ms / 1000 - t_sent
        time.sleep(0.05)
    s = gcs.latest("SIM_STATE")
    assert reached_s is not None and reached_s < 0.5  # in vehicle time (ArduCopter SITL: 0.28 s)
    assert s.vn > 1.0 and abs(s.ve) < 0.2  # nose down flies north
    assert abs(s.alt - start.alt) < 0.5  # thrust 0.5 holds the altitude
    level = gcs.wait_for("SIM_STATE", lambda m: abs(m.pitch) < math.radians(1), 6)
    assert level is not None  # GUID_TIMEOUT levels it
    assert gcs.command(511, 30, -1) == ACCEPTED


def test_land_lands_and_disarms(sitl):
    gcs, _, _ = sitl
    assert gcs.command(21) == ACCEPTED
    hb = gcs.wait_for("HEARTBEAT", lambda m: not m.base_mode & 128, 25)
    assert hb is not None and hb.custom_mode == LAND
    s = gcs.latest("SIM_STATE")
    assert s.alt - 488.0 < 0.15
    assert np.isfinite(s.lat)
