"""The telemetry encoder table, HEARTBEAT and the per-link stream schedule (no links, no JSBSim)."""

import numpy as np
import pytest

from autopilot.geometry import local_ne_e7
from autopilot.link import mavlink
from autopilot.link.modes import COPTER_MODES
from sim.fence import Fence
from sim.fence import default_params as fence_params
from sim.flight_controller import FlightController
from sim.quadrotor_fdm import QuadrotorParams, VehicleTruth
from sim.telemetry import (
    ENCODERS,
    GPS_RAW_INT,
    NOT_SIMULATED,
    STREAM_GROUPS,
    TELEMETRY_IDS,
    Snapshot,
    Streams,
    encode,
    heartbeat,
)

AIRFRAME = QuadrotorParams()


def snapshot(position_estimate_delay_s=0.0, time_s=7.0):
    truth = VehicleTruth(
        time_s=time_s,
        position_ned_m=np.array([3.0, -2.0, -5.0]),
        velocity_ned_mps=np.array([0.5, 0.25, -0.1]),
        euler_rad=np.array([0.05, -0.1, 1.0]),
        body_rates_radps=np.array([0.01, 0.02, 0.03]),
        specific_force_body_mps2=np.array([0.1, 0.2, -9.8]),
        height_agl_m=5.0,
        on_ground=False,
    )
    fc = FlightController(AIRFRAME, position_estimate_delay_s)
    fence = Fence(
        {**fence_params(), "FENCE_ENABLE": 1.0}, (AIRFRAME.home_lat_deg * 1e7, AIRFRAME.home_lon_deg * 1e7), fc.say
    )
    return Snapshot.of(mavlink.MAVLink(None, srcSystem=1, srcComponent=1), time_s, truth, fc, AIRFRAME, fence)


def decoded(msg, mav):
    return mavlink.MAVLink(None).parse_buffer(msg.pack(mav))[0]


@pytest.mark.parametrize("mid", sorted(TELEMETRY_IDS - NOT_SIMULATED))
def test_every_advertised_message_id_encodes_as_that_message(mid):
    s = snapshot()
    msg = encode(mid, s)
    assert msg is not None and msg.get_msgId() == mid
    assert decoded(msg, s.mav).get_msgId() == mid  # it packs and parses


def test_the_advertised_ids_are_the_table_and_the_stream_groups_are_within_them():
    assert (
        TELEMETRY_IDS
        == set(ENCODERS) | NOT_SIMULATED
        == {1, 24, 26, 30, 31, 32, 33, 105, 108, 147, 148, 162, 193, 242, 245}
    )
    assert {mid for group in STREAM_GROUPS.values() for mid in group} <= TELEMETRY_IDS
    assert NOT_SIMULATED == {GPS_RAW_INT}  # accepted in SET_MESSAGE_INTERVAL and EXTENDED_STATUS, never sent
    assert encode(GPS_RAW_INT, snapshot()) is None and encode(999, snapshot()) is None


def test_no_local_position_before_the_estimate():
    assert encode(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, snapshot(position_estimate_delay_s=5.0)) is None


def test_positions_agree_across_messages():
    s = snapshot()
    local = decoded(encode(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, s), s.mav)
    glob = decoded(encode(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, s), s.mav)
    truth = decoded(encode(mavlink.MAVLINK_MSG_ID_SIM_STATE, s), s.mav)
    home_e7 = (AIRFRAME.home_lat_deg * 1e7, AIRFRAME.home_lon_deg * 1e7)
    assert (local.x, local.y, local.z) == pytest.approx((3.0, -2.0, -5.0))
    for lat_e7, lon_e7 in ((glob.lat, glob.lon), (truth.lat_int, truth.lon_int)):
        assert local_ne_e7(lat_e7, lon_e7, home_e7) == pytest.approx((3.0, -2.0), abs=0.02)
    assert glob.relative_alt == 5000 and glob.alt == int((AIRFRAME.home_alt_amsl_m + 5.0) * 1000)
    assert glob.hdg == int(np.degrees(1.0) * 100) and glob.time_boot_ms == 7000


def test_heartbeat_says_mode_armed_and_guided():
    s = snapshot()
    fc, truth = s.fc, VehicleTruth(0.0, *([np.zeros(3)] * 5), height_agl_m=0.0, on_ground=True)
    assert (decoded(heartbeat(s.mav, fc), s.mav).base_mode, fc.landed) == (81, True)
    assert fc.set_mode(COPTER_MODES["GUIDED"], truth) and fc.arm(truth)[0]
    hb = decoded(heartbeat(s.mav, fc), s.mav)
    assert (hb.base_mode, hb.custom_mode) == (217, COPTER_MODES["GUIDED"])


def test_streams_keep_the_average_rate_and_never_burst():
    streams = Streams()
    streams.set_interval(30, 0.1, now_s=0.0)
    sent_at = [t for t in np.arange(0.0, 1.0, 0.01) if streams.due(t)]
    assert len(sent_at) == 10
    after_stall = [t for t in np.arange(5.0, 6.0, 0.01) if streams.due(t)]  # the 40 missed are not sent
    assert after_stall[0] == 5.0 and len(after_stall) <= 11
    streams.set_interval(30, 0, now_s=5.2)  # 0: the default, which is off
    assert streams.due(6.0) == []


def test_streams_at_one_rate_go_out_together():
    streams = Streams()
    streams.set_interval(30, 0.02, now_s=1.00)  # ATTITUDE
    assert streams.due(1.00) == [30]
    streams.set_interval(32, 0.02, now_s=1.01)  # LOCAL_POSITION_NED, asked for a period later
    streams.set_interval(245, 0.2, now_s=1.01)  # another rate keeps its own schedule
    assert streams.due(1.01) == [245]
    assert streams.due(1.02) == [30, 32]
