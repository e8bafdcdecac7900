"""The SITL's geofence as ArduCopter's: FENCE_* parameters, the fence as mission type 1 beside the mission,
breaches and their action, FENCE_STATUS. The SITL process with a pymavlink ground station (each test on a
fresh vehicle), the companion's own backstop against it, and the fence's state machine in process."""

import asyncio
import dataclasses

import numpy as np
import pytest

from autopilot.companion.missions import Fence as CompanionFence
from autopilot.geometry import grown_polygon, offset_latlon
from autopilot.link import mavlink
from autopilot.vehicle import geofence
from autopilot.vehicle.mission import download_mission
from autopilot.vehicle.params import get_param
from autopilot.vehicle.system import Vehicle
from sim.fence import ALT_MAX, CIRCLE, POLYGON, Fence, FenceItem, fence_error, fence_names, inside_polygon
from sim.fence import default_params as fence_params
from sim.process import sitl_process
from sim.quadrotor_fdm import QuadrotorParams
from tests.sim.conftest import ACCEPTED, GUIDED, TAKEOFF_ALT_M

HOME = QuadrotorParams()
HOME_DEG = (HOME.home_lat_deg, HOME.home_lon_deg)
HOME_E7 = (HOME.home_lat_deg * 1e7, HOME.home_lon_deg * 1e7)
BRAKE, LAND = 17, 9
FENCE = mavlink.MAV_MISSION_TYPE_FENCE
BOX_M = 10.0  # the test polygon: a square 20 m across around home
POSITION_ONLY = 0b110111111000
DEFAULTS = {
    "FENCE_ENABLE": 0,
    "FENCE_TYPE": 7,
    "FENCE_ACTION": 1,
    "FENCE_ALT_MAX": 100,
    "FENCE_RADIUS": 150,
    "FENCE_MARGIN": 2,
}


def e7(north_m, east_m):
    lat, lon = offset_latlon(north_m, east_m, HOME_DEG)
    return round(lat * 1e7), round(lon * 1e7)


def polygon_items(vertices_ne, command=5001):
    """MISSION_ITEM_INT fields (frame, command, param1, x, y, z) of one polygon, as the companion sends it."""
    return [(mavlink.MAV_FRAME_GLOBAL, command, len(vertices_ne), *e7(n, e), 0.0) for n, e in vertices_ne]


BOX = polygon_items([(-BOX_M, -BOX_M), (BOX_M, -BOX_M), (BOX_M, BOX_M), (-BOX_M, BOX_M)])


# -- the ground station's side of the protocols ----------------------------------------------------
def read_param(gcs, name):
    gcs.conn.mav.param_request_read_send(1, 1, name.encode(), -1)
    reply = gcs.wait_for("PARAM_VALUE", lambda m: m.param_id == name, 3)
    assert reply is not None, f"no PARAM_VALUE for {name}"
    return reply.param_value


def set_param(gcs, name, value):
    gcs.conn.mav.param_set_send(1, 1, name.encode(), float(value), mavlink.MAV_PARAM_TYPE_REAL32)
    reply = gcs.wait_for("PARAM_VALUE", lambda m: m.param_id == name, 3)
    assert reply is not None, f"no PARAM_VALUE for {name}"
    return reply.param_value


def upload(gcs, items, mission_type, texts=None):
    """Upload (frame, command, param1, x, y, z) items; the MISSION_ACK's result (STATUSTEXTs meanwhile: `texts`)."""
    texts = [] if texts is None else texts

    def answer(m):
        if m.get_type() == "STATUSTEXT":
            texts.append(m.text)
            return False
        return m.mission_type == mission_type

    gcs.conn.mav.mission_count_send(1, 1, len(items), mission_type)
    for _ in range(len(items) + 1):
        msg = gcs.wait_for(["MISSION_REQUEST_INT", "MISSION_ACK", "STATUSTEXT"], answer, 5)
        assert msg is not None, "the vehicle stopped answering the upload"
        if msg.get_type() == "MISSION_ACK":
            return msg.type
        frame, command, param1, x, y, z = items[msg.seq]
        gcs.conn.mav.mission_item_int_send(1, 1, msg.seq, frame, command, 0, 1, param1, 0, 0, 0, x, y, z, mission_type)
    raise AssertionError("no MISSION_ACK after the last item")


def download(gcs, mission_type):
    """The stored items of `mission_type` (MISSION_ITEM_INT messages)."""
    gcs.conn.mav.mission_request_list_send(1, 1, mission_type)
    count = gcs.wait_for("MISSION_COUNT", lambda m: m.mission_type == mission_type, 3)
    assert count is not None
    items = []
    for seq in range(count.count):
        gcs.conn.mav.mission_request_int_send(1, 1, seq, mission_type)
        item = gcs.wait_for("MISSION_ITEM_INT", lambda m, s=seq: m.seq == s and m.mission_type == mission_type, 3)
        assert item is not None
        items.append(item)
    gcs.conn.mav.mission_ack_send(1, 1, mavlink.MAV_MISSION_ACCEPTED, mission_type)
    return items


def fly_to(gcs, north_m, east_m=0.0):
    gcs.conn.mav.set_position_target_local_ned_send(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, POSITION_ONLY, north_m, east_m, -TAKEOFF_ALT_M, 0, 0, 0, 0, 0, 0, 0, 0
    )


def north_of(state):
    """Metres north of home of a SIM_STATE."""
    return (state.lat_int / 1e7 - HOME.home_lat_deg) * np.pi / 180 * 6_378_137


def arm_fence(gcs, action=4):
    assert upload(gcs, BOX, FENCE) == mavlink.MAV_MISSION_ACCEPTED
    assert set_param(gcs, "FENCE_ACTION", action) == action
    assert set_param(gcs, "FENCE_ENABLE", 1) == 1


# -- parameters and storage ----------------------------------------------------------------------------
def test_fence_params_have_arducopters_defaults_and_are_set(gcs):
    assert {name: read_param(gcs, name) for name in DEFAULTS} == DEFAULTS
    assert set_param(gcs, "FENCE_TYPE", 7 | 4) == 7
    assert set_param(gcs, "FENCE_ACTION", 4) == 4
    assert set_param(gcs, "FENCE_ALT_MAX", 60) == 60
    assert read_param(gcs, "FENCE_ACTION") == 4 and read_param(gcs, "FENCE_ALT_MAX") == 60


def test_fence_and_mission_are_stored_apart(gcs):
    mission = [(mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 16, 0.0, *e7(n, 0), 5.0) for n in (0, 3, 6)]
    assert upload(gcs, mission, 0) == mavlink.MAV_MISSION_ACCEPTED
    assert upload(gcs, BOX, FENCE) == mavlink.MAV_MISSION_ACCEPTED
    fence = download(gcs, FENCE)
    assert [(m.frame, m.command, m.param1, m.x, m.y, m.z) for m in fence] == BOX  # as sent: GLOBAL, z 0
    assert [(m.command, m.x, m.z) for m in download(gcs, 0)] == [(16, x, 5.0) for _, _, _, x, _, _ in mission]

    bad, texts = BOX[:2] + [(0, 5001, 3, *e7(0, 9), 0.0)], []  # a vertex count 3 among 4s: refused, the old fence kept
    assert upload(gcs, bad, FENCE, texts) == mavlink.MAV_MISSION_ERROR
    assert texts == ["Unexpected vertex count want=4 got=3", "Fence validation failed"]
    assert upload(gcs, [(0, 16, 0, *e7(0, 0), 0.0)], FENCE) == mavlink.MAV_MISSION_UNSUPPORTED  # not a fence item
    assert len(download(gcs, FENCE)) == 4
    assert upload(gcs, [], FENCE) == mavlink.MAV_MISSION_ACCEPTED  # count 0 clears the fence only
    assert download(gcs, FENCE) == [] and len(download(gcs, 0)) == 3
    assert upload(gcs, mission[:1], 0) == mavlink.MAV_MISSION_ACCEPTED and download(gcs, FENCE) == []
    assert upload(gcs, BOX, 2) == mavlink.MAV_MISSION_UNSUPPORTED  # rally points: not simulated


def test_arming_outside_the_polygon_is_refused(gcs):
    assert upload(gcs, polygon_items([(20, -5), (40, -5), (40, 5), (20, 5)]), FENCE) == mavlink.MAV_MISSION_ACCEPTED
    assert set_param(gcs, "FENCE_ENABLE", 1) == 1
    gcs.wait_position_estimate()
    assert gcs.command(176, 1, GUIDED) == ACCEPTED
    assert gcs.command(400, 1) == 4  # FAILED
    assert gcs.wait_for("STATUSTEXT", lambda m: m.text == "PreArm: Vehicle breaching Polygon fence", 3) is not None
    assert set_param(gcs, "FENCE_ENABLE", 0) == 0
    assert gcs.command(400, 1) == ACCEPTED


# -- breaches in flight ----------------------------------------------------------------------------------
def test_flying_out_of_the_polygon_brakes_and_guided_may_bring_it_back(flying):
    gcs = flying
    assert gcs.set_interval(162, 2) == ACCEPTED  # FENCE_STATUS
    arm_fence(gcs)
    status = gcs.wait_for("FENCE_STATUS", lambda m: True, 3)
    assert (status.breach_status, status.breach_count) == (0, 0)
    fly_to(gcs, 2 * BOX_M)
    assert gcs.wait_for("STATUSTEXT", lambda m: m.text == "Polygon fence breached", 15) is not None
    assert north_of(gcs.receive("SIM_STATE")) > BOX_M
    status = gcs.wait_for("FENCE_STATUS", lambda m: m.breach_status == 1, 3)  # sent at once, then at 2 Hz
    assert (status.breach_count, status.breach_type) == (1, mavlink.FENCE_BREACH_BOUNDARY)
    assert status.breach_time > 0
    assert gcs.wait_for("HEARTBEAT", lambda m: m.custom_mode == BRAKE, 3) is not None
    stopped = gcs.wait_for("SIM_STATE", lambda m: abs(m.vn) < 0.1, 10)
    assert stopped is not None and BOX_M < north_of(stopped) < 2 * BOX_M - 2  # braked short of the target

    assert gcs.command(176, 1, GUIDED) == ACCEPTED  # a mode change after the breach is the pilot's recovery
    assert gcs.wait_for("HEARTBEAT", lambda m: m.custom_mode == GUIDED, 3) is not None
    fly_to(gcs, 0.0)
    assert gcs.wait_for("STATUSTEXT", lambda m: m.text == "Fence breach cleared", 15) is not None
    status = gcs.wait_for("FENCE_STATUS", lambda m: True, 3)
    assert (status.breach_status, status.breach_count) == (0, 1)
    assert gcs.wait_for("HEARTBEAT", lambda m: m.custom_mode == GUIDED, 3) is not None  # still in the pilot's hands


def test_a_new_breach_after_the_recovery_time_acts_again(flying):
    gcs = flying
    assert gcs.set_interval(162, 2) == ACCEPTED
    arm_fence(gcs, action=2)  # always LAND
    fly_to(gcs, 2 * BOX_M)
    assert gcs.wait_for("HEARTBEAT", lambda m: m.custom_mode == LAND, 15) is not None
    t_breach = gcs.wait_for("FENCE_STATUS", lambda m: m.breach_count == 1, 3).breach_time
    assert gcs.command(176, 1, GUIDED) == ACCEPTED
    fly_to(gcs, 0.0)
    assert gcs.wait_for("STATUSTEXT", lambda m: m.text == "Fence breach cleared", 20) is not None
    # the manual recovery lasts 10 s (vehicle time) from the last mode change
    assert gcs.set_interval(30, 10) == ACCEPTED
    assert gcs.wait_for("ATTITUDE", lambda m: m.time_boot_ms > t_breach + 12_000, 20) is not None
    fly_to(gcs, 2 * BOX_M)
    assert gcs.wait_for("HEARTBEAT", lambda m: m.custom_mode == LAND, 15) is not None
    assert gcs.wait_for("FENCE_STATUS", lambda m: m.breach_count == 2 and m.breach_status == 1, 3) is not None


def test_a_disabled_fence_does_nothing(flying):
    gcs = flying
    assert gcs.set_interval(162, 2) == ACCEPTED
    assert upload(gcs, BOX, FENCE) == mavlink.MAV_MISSION_ACCEPTED
    assert set_param(gcs, "FENCE_ACTION", 4) == 4  # FENCE_ENABLE stays 0
    fly_to(gcs, 2 * BOX_M)
    seen = []

    def arrived(m):
        seen.append(m)
        return m.get_type() == "SIM_STATE" and north_of(m) > 2 * BOX_M - 0.5 and abs(m.vn) < 0.1

    assert gcs.wait_for(["SIM_STATE", "STATUSTEXT", "FENCE_STATUS", "HEARTBEAT"], arrived, 20) is not None
    assert not [m.text for m in seen if m.get_type() == "STATUSTEXT"]
    assert not [m for m in seen if m.get_type() == "FENCE_STATUS"]  # ArduCopter sends none while disabled
    assert {m.custom_mode for m in seen if m.get_type() == "HEARTBEAT"} == {GUIDED}


# -- the companion's backstop against our SITL -------------------------------------------------------
def test_the_companions_vehicle_fence_arms_and_restores():
    async def main():
        with sitl_process(["--position-delay", "1"], speedup=8.0, lockstep=False) as sitl:
            vehicle = await Vehicle.connect(sitl.url)
            try:
                fence = CompanionFence.box(-3, 3, -4, 4)
                armed = await geofence.arm_fence(vehicle, grown_polygon(fence.vertices, 1.0), HOME_E7)
                previous = {"FENCE_ENABLE": 0, "FENCE_TYPE": 7, "FENCE_ACTION": 1, "FENCE_MARGIN": 2}
                assert (armed.previous_params, armed.previous_items) == (previous, [])
                assert armed.params == {"FENCE_TYPE": 7, "FENCE_ACTION": 4, "FENCE_ENABLE": 1, "FENCE_MARGIN": 2}
                stored = await download_mission(vehicle, mission_type=FENCE)
                assert [(it.command, it.param1) for it in stored] == [(5001, 4)] * 4
                assert await download_mission(vehicle) == []  # the mission is untouched
                await geofence.restore_fence(vehicle, armed)
                assert await download_mission(vehicle, mission_type=FENCE) == []
                restored = [await get_param(vehicle, p) for p in ("FENCE_ENABLE", "FENCE_TYPE", "FENCE_ACTION")]
                assert restored == [0, 7, 1]
            finally:
                await vehicle.close()

    asyncio.run(asyncio.wait_for(main(), 60))


# -- the fence's state machine, in process ---------------------------------------------------------------
class Say(list):
    def __call__(self, text, severity):
        self.append(text)


def square_fence(**params):
    said = Say()
    box = [FenceItem(5001, 4, *e7(n, e)) for n, e in ((-10, -10), (10, -10), (10, 10), (-10, 10))]
    fence = Fence({**fence_params(), "FENCE_ENABLE": 1, **params}, HOME_E7, said)
    fence.load(box)
    return fence, said


def test_a_breach_is_new_once_and_the_circle_and_ceiling_breach_again_20_m_further():
    fence, said = square_fence(FENCE_RADIUS=30.0, FENCE_ALT_MAX=50.0)

    def at(n, alt=5.0, t=0.0):
        return fence.check(np.array([n, 0.0, -alt]), True, False, t)

    assert at(0) == 0 and at(11) == POLYGON and at(12) == 0 and fence.breaches == POLYGON
    assert at(31) == CIRCLE and at(50) == 0 and at(51.5) == CIRCLE  # the backup fence 20 m out
    assert at(0, alt=55) == ALT_MAX and fence.breaches == ALT_MAX and said == []
    assert at(0) == 0 and fence.breaches == 0 and said == ["Fence breach cleared"]
    assert fence.breach_count == 4


def test_the_manual_recovery_holds_new_breaches_for_10_s():
    fence, said = square_fence()
    assert fence.check(np.array([11.0, 0, -5]), True, False, 1.0) == POLYGON
    fence.mode_changed(1.0)
    assert said[-1] == "Manual recovery started"
    assert fence.check(np.array([0.0, 0, -5]), True, False, 2.0) == 0
    assert fence.check(np.array([11.0, 0, -5]), True, False, 3.0) == 0  # counted, not acted on
    assert fence.breach_count == 2
    assert fence.check(np.array([0.0, 0, -5]), True, False, 4.0) == 0
    assert fence.check(np.array([11.0, 0, -5]), True, False, 11.5) == POLYGON


def test_fence_items_are_validated_as_arducopters():
    v = [FenceItem(5001, 3, *e7(n, e)) for n, e in ((0, 0), (10, 0), (0, 10))]
    assert fence_error(v) is None and fence_error([]) is None
    assert fence_error(v[:2]) == "Incorrect item count"
    assert fence_error([FenceItem(5001, 2, 0, 0)] * 2) == "Invalid vertex count (2)"
    assert fence_error([FenceItem(5003, 0.0, *e7(0, 0))]) == "Non-positive circle radius"
    assert fence_error([FenceItem(5000, 0, 0, 0)] * 2) == "Multiple return points"
    assert fence_error([FenceItem(5001, 3, 91 * 10**7, 0)] * 3) == "Bad lat or lon"


def test_names_and_polygons():
    assert fence_names(POLYGON) == "Polygon fence"
    assert fence_names(ALT_MAX | POLYGON) == "Max Alt and Polygon fences"
    assert fence_names(ALT_MAX | CIRCLE | POLYGON) == "Max Alt, Circle and Polygon fences"
    notched = np.array([[0, 0], [10, 0], [10, 10], [5, 2], [0, 10]], dtype=float)  # not convex
    assert inside_polygon(np.array([5.0, 1.0]), notched) and not inside_polygon(np.array([5.0, 6.0]), notched)


@pytest.mark.parametrize(("action", "mode"), [(0, GUIDED), (1, LAND), (2, LAND), (4, BRAKE)])
def test_each_action_on_an_armed_flying_vehicle(fake_vehicle, action, mode):
    v = fake_vehicle
    v.fc.params.update(FENCE_ENABLE=1.0, FENCE_ACTION=float(action))
    v.missions.stored[FENCE] = [FenceItem(5001, 4, *e7(n, e)) for n, e in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    truth = v.fdm.truth()
    assert v.fc.set_mode(GUIDED, truth) and v.fc.arm(truth)[0]
    v.fc.landed = False  # as if flying
    v._check_fence(dataclasses.replace(truth, position_ned_m=np.array([5.0, 0.0, -3.0])))
    assert v.fc.mode == mode and v.fence.breach_count == 1 and v.fc.armed
    assert "Polygon fence breached" in [text for _, text in v.fc.status_texts]


def test_a_breach_while_landed_disarms(fake_vehicle):
    v = fake_vehicle
    truth = v.fdm.truth()
    assert v.fc.set_mode(GUIDED, truth) and v.fc.arm(truth)[0] and v.fc.landed
    v.fc.params.update(FENCE_ENABLE=1.0, FENCE_ACTION=4.0, FENCE_RADIUS=30.0)  # enabled after arming
    v._check_fence(dataclasses.replace(truth, position_ned_m=np.array([40.0, 0.0, 0.0])))
    assert not v.fc.armed and v.fc.mode == GUIDED and v.fence.breaches == CIRCLE
