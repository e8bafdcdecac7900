"""Command handlers: what the vehicle does with each message for it, as ArduCopter's GCS_MAVLink.

`MESSAGE_HANDLERS` maps a message type to its handler; `COMMAND_HANDLERS` maps a MAV_CMD (in COMMAND_LONG
or COMMAND_INT) to the function returning the MAV_RESULT that its COMMAND_ACK carries. Handlers take
(vehicle, link, message). Bad input (NaN, unknown names, targets in the wrong mode) is dropped and counted
in the link's `dropped`, never acted on.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from autopilot.geometry import quaternion_to_euler
from autopilot.link import mavlink
from autopilot.link.modes import COPTER_MODES, GUIDED_MODES
from sim import mission_store
from sim.flight_controller import AttitudeTarget
from sim.telemetry import AUTOPILOT_VERSION, STREAM_GROUPS, TELEMETRY_IDS

if TYPE_CHECKING:
    from sim.sitl import LinkState, SitlVehicle

M = mavlink  # the dialect
ACCEPTED, DENIED, FAILED = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED, M.MAV_RESULT_FAILED
FORCE_DISARM = 21196  # MAVLink's force code (arm and disarm)
FORCE_CODES = (2989, FORCE_DISARM)  # ArduPilot's force-arm, and MAVLink's
QUIET = {"HEARTBEAT", "SYSTEM_TIME", "RADIO_STATUS"}  # heard, nothing to do, not counted as dropped
# SET_ATTITUDE_TARGET type_mask bits
BODY_RATES_IGNORED = (1, 2, 4)  # roll, pitch, yaw rate
THROTTLE_IGNORED = 64
ATTITUDE_IGNORED = 128
# SET_POSITION_TARGET_LOCAL_NED type_mask bits
POSITION_IGNORED = 0b111
VELOCITY_IGNORED = 0b111000
YAW_IGNORED = 1024

Handler = Callable[["SitlVehicle", "LinkState", object], None]
Command = Callable[["SitlVehicle", "LinkState", list[float]], int]


def handle(v: SitlVehicle, ls: LinkState, msg) -> None:
    """Act on a message for this vehicle; one no handler knows is dropped (but the QUIET ones)."""
    kind = msg.get_type()
    handler = MESSAGE_HANDLERS.get(kind)
    if handler is not None:
        handler(v, ls, msg)
    elif kind not in QUIET:
        ls.dropped += 1


def set_mode(v: SitlVehicle, mode: int) -> bool:
    """Change the mode (any caller's: a ground station, the companion, the fence); lockstep then waits for
    the new mode's first attitude target; during a fence breach it starts the fence's manual recovery."""
    ok = v.fc.set_mode(mode, v.fdm.truth())
    if ok:
        v.lockstep.mode_changed()
        v.fence.mode_changed(v.time_s)
    return ok


def _result(ok) -> int:
    return ACCEPTED if ok else FAILED


def _ack(ls: LinkState, msg, command: int, result: int) -> None:
    mav = ls.link.codec.mav
    ls.send(mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))


# -- COMMAND_LONG, COMMAND_INT -------------------------------------------------------------
def command_long(v: SitlVehicle, ls: LinkState, msg) -> None:
    params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
    _ack(ls, msg, msg.command, run_command(v, ls, msg.command, params))


def command_int(v: SitlVehicle, ls: LinkState, msg) -> None:
    params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x / 1e7, msg.y / 1e7, msg.z]
    _ack(ls, msg, msg.command, run_command(v, ls, msg.command, params))


def run_command(v: SitlVehicle, ls: LinkState, command: int, p: list[float]) -> int:
    """The MAV_RESULT of a command with params 1..7 (5 and 6 in degrees for COMMAND_INT)."""
    if not all(math.isfinite(x) for x in p[:4]):
        return DENIED
    handler = COMMAND_HANDLERS.get(command)
    return M.MAV_RESULT_UNSUPPORTED if handler is None else handler(v, ls, p)


def arm_disarm(v: SitlVehicle, ls: LinkState, p: list[float]) -> int:
    code = int(round(p[1]))
    if p[0] == 1:
        return _result(v.fc.arm(v.fdm.truth(), force=code in FORCE_CODES)[0])
    if p[0] == 0:  # ArduPilot force-disarms only with 21196
        return _result(not v.fc.armed or v.fc.disarm(force=code == FORCE_DISARM))
    return DENIED


def do_set_mode(v: SitlVehicle, ls: LinkState, p: list[float]) -> int:
    return _result(int(p[0]) & 1 and set_mode(v, int(p[1])))


def nav_takeoff(v: SitlVehicle, ls: LinkState, p: list[float]) -> int:
    altitude_m = p[6]
    return _result(math.isfinite(altitude_m) and v.fc.takeoff(float(altitude_m), v.fdm.truth()))


def nav_land(v: SitlVehicle, ls: LinkState, p: list[float]) -> int:
    return _result(set_mode(v, COPTER_MODES["LAND"]))


def set_message_interval(v: SitlVehicle, ls: LinkState, p: list[float]) -> int:
    mid, interval_us = int(p[0]), p[1]
    if mid not in TELEMETRY_IDS:
        return DENIED
    ls.streams.set_interval(mid, interval_us / 1e6, v.time_s)  # -1 off, 0 default (off)
    return ACCEPTED


def request_message(v: SitlVehicle, ls: LinkState, p: list[float]) -> int:
    msg = v.telemetry(ls, int(p[0]), v.fdm.truth())
    if msg is None:
        return FAILED
    ls.send(msg)
    return ACCEPTED


def request_autopilot_capabilities(v: SitlVehicle, ls: LinkState, p: list[float]) -> int:
    ls.send(v.telemetry(ls, AUTOPILOT_VERSION, v.fdm.truth()))
    return ACCEPTED


COMMAND_HANDLERS: dict[int, Command] = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: arm_disarm,
    M.MAV_CMD_DO_SET_MODE: do_set_mode,
    M.MAV_CMD_NAV_TAKEOFF: nav_takeoff,
    M.MAV_CMD_NAV_LAND: nav_land,
    M.MAV_CMD_SET_MESSAGE_INTERVAL: set_message_interval,
    M.MAV_CMD_REQUEST_MESSAGE: request_message,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: request_autopilot_capabilities,
}


# -- modes, streams, missions --------------------------------------------------------------
def set_mode_message(v: SitlVehicle, ls: LinkState, msg) -> None:
    ok = bool(msg.base_mode & 1) and set_mode(v, int(msg.custom_mode))
    _ack(ls, msg, M.MAVLINK_MSG_ID_SET_MODE, _result(ok))  # ArduPilot acks SET_MODE with its message id


def request_data_stream(v: SitlVehicle, ls: LinkState, msg) -> None:
    if msg.req_stream_id == M.MAV_DATA_STREAM_ALL:
        ids = [mid for group in STREAM_GROUPS.values() for mid in group]
    else:
        ids = STREAM_GROUPS.get(msg.req_stream_id, ())
    interval_s = 1.0 / msg.req_message_rate if msg.start_stop and msg.req_message_rate > 0 else -1
    for mid in ids:
        ls.streams.set_interval(mid, interval_s, v.time_s)


def mission(v: SitlVehicle, ls: LinkState, msg) -> None:
    for reply in v.missions.handle(msg, v.time_s, ls.link.codec.mav):
        ls.send(reply)
    v.mission_link = ls  # where the store's retries go


# -- signing ------------------------------------------------------------------------------------
def setup_signing(v: SitlVehicle, ls: LinkState, msg) -> None:
    """ArduPilot's SETUP_SIGNING: the key for every link from now on, no answer; all zeros (key and
    timestamp) remove signing."""
    key = bytes(msg.secret_key)
    off = not any(key) and msg.initial_timestamp == 0
    for link in v.links:
        link.link.set_key(None if off else key)


# -- attitude and position targets ---------------------------------------------------------
def set_attitude_target(v: SitlVehicle, ls: LinkState, msg) -> None:
    if not _attitude_target(v, msg, ls.faults.latency_s):
        ls.dropped += 1


def _attitude_target(v: SitlVehicle, msg, latency_s: float = 0.0) -> bool:
    """ArduCopter's handle_message_set_attitude_target: silent rejects, then the target."""
    if v.fc.mode not in GUIDED_MODES:
        return False
    mask = msg.type_mask
    q = np.array(msg.q, dtype=float)
    rates_radps = np.array([msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate], dtype=float)
    if mask & THROTTLE_IGNORED:
        return False
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(rates_radps)) and math.isfinite(msg.thrust)):
        return False
    rate_ignored = [bool(mask & bit) for bit in BODY_RATES_IGNORED]
    if any(rate_ignored) and not all(rate_ignored):
        return False  # only some of the three rates given
    if not mask & ATTITUDE_IGNORED and abs(np.linalg.norm(q) - 1.0) > 1e-3:
        return False
    euler_rad = quaternion_to_euler(q) if not mask & ATTITUDE_IGNORED else v.fdm.truth().euler_rad.copy()
    target = AttitudeTarget(euler_rad, None if all(rate_ignored) else rates_radps, float(msg.thrust), v.time_s)
    if not v.fc.set_attitude_target(target):
        return False
    _release_frame(v, msg, latency_s)
    return True


def _release_frame(v: SitlVehicle, msg, latency_s: float) -> None:
    """In lockstep, a target releases a frame. A stamped one answers the state of its stamp, which
    reached the companion `latency_s` (this link's delay of telemetry) later: its frame ends one frame
    after that."""
    stamp_s = msg.time_boot_ms / 1000.0
    v.lockstep.target_accepted(stamp_s + latency_s if stamp_s else None)  # 0: unstamped


GCS_SYSID = 255  # SYSID_MYGCS: ArduPilot takes RC overrides from its ground station only
OVERRIDE_IGNORED, OVERRIDE_RELEASED = 65535, 0  # a channel's value that leaves it as it is / releases it


def rc_channels_override(v: SitlVehicle, ls: LinkState, msg) -> None:
    """ArduCopter's handle_rc_channels_override for channels 1-4 (the sticks), from the ground station."""
    raw = [msg.chan1_raw, msg.chan2_raw, msg.chan3_raw, msg.chan4_raw]
    if msg.get_srcSystem() != GCS_SYSID or all(c == OVERRIDE_IGNORED for c in raw):
        ls.dropped += 1
        return
    v.fc.set_sticks([None if c in (OVERRIDE_IGNORED, OVERRIDE_RELEASED) else c for c in raw])


def set_position_target_local_ned(v: SitlVehicle, ls: LinkState, msg) -> None:
    if not _position_target(v, msg):
        ls.dropped += 1
    elif v.lockstep.targets:  # a hold among attitude targets releases its frame like them
        _release_frame(v, msg, ls.faults.latency_s)


def _position_target(v: SitlVehicle, msg) -> bool:
    if msg.coordinate_frame != M.MAV_FRAME_LOCAL_NED or v.fc.mode != COPTER_MODES["GUIDED"]:
        return False
    mask = msg.type_mask
    pos_ignored, vel_ignored = (
        (mask & POSITION_IGNORED) == POSITION_IGNORED,
        (mask & VELOCITY_IGNORED) == VELOCITY_IGNORED,
    )
    pos_ned_m = None if pos_ignored else np.array([msg.x, msg.y, msg.z], dtype=float)
    vel_ned_mps = None if vel_ignored else np.array([msg.vx, msg.vy, msg.vz], dtype=float)
    yaw_rad = None if mask & YAW_IGNORED else float(msg.yaw)
    for vector in (pos_ned_m, vel_ned_mps):
        if vector is not None and not np.all(np.isfinite(vector)):
            return False
    if yaw_rad is not None and not math.isfinite(yaw_rad):
        return False
    return v.fc.set_position_target(pos_ned_m, vel_ned_mps, yaw_rad)


# -- parameters ----------------------------------------------------------------------------
def _param_value(v: SitlVehicle, ls: LinkState, i: int):
    names = list(v.fc.params)
    name = names[i]
    value = float(v.fc.params[name])
    return ls.link.codec.mav.param_value_encode(name.encode(), value, M.MAV_PARAM_TYPE_REAL32, len(names), i)


def _param_name(msg) -> str:
    name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
    return name.rstrip("\x00")


def param_request_list(v: SitlVehicle, ls: LinkState, msg) -> None:
    for i in range(len(v.fc.params)):
        ls.send(_param_value(v, ls, i))


def param_request_read(v: SitlVehicle, ls: LinkState, msg) -> None:
    names, name = list(v.fc.params), _param_name(msg)
    i = names.index(name) if name in names else msg.param_index
    if 0 <= i < len(names):
        ls.send(_param_value(v, ls, i))


def param_set(v: SitlVehicle, ls: LinkState, msg) -> None:
    name = _param_name(msg)
    if name in v.fc.params and math.isfinite(msg.param_value):
        v.fc.params[name] = float(msg.param_value)
        ls.send(_param_value(v, ls, list(v.fc.params).index(name)))
    else:
        ls.dropped += 1


# -- MAVFTP --------------------------------------------------------------------------------
def file_transfer_protocol(v: SitlVehicle, ls: LinkState, msg) -> None:
    """No MAVFTP: a NAK makes MAVProxy fall back at once."""
    request = bytes(msg.payload)
    reply = bytearray(251)
    reply[0:2] = ((int.from_bytes(request[0:2], "little") + 1) & 0xFFFF).to_bytes(2, "little")  # seq
    reply[2] = request[2]  # session
    reply[3] = 129  # opcode: NAK
    reply[4] = 1  # data size
    reply[5] = request[3]  # the request's opcode
    reply[12] = 1  # error: Fail
    mav = ls.link.codec.mav
    ls.send(mav.file_transfer_protocol_encode(0, msg.get_srcSystem(), msg.get_srcComponent(), list(reply)))


def timesync(v: SitlVehicle, ls: LinkState, msg) -> None:
    """ArduPilot's handle_timesync: a request (tc1 0) is answered with the vehicle's time in ns as
    tc1 (the time base of time_boot_ms) and ts1 echoed, on the link it came from (under its faults);
    an answer (tc1 set) is heard, nothing to do."""
    if msg.tc1 == 0:
        ls.send(ls.link.codec.mav.timesync_encode(max(1, round(v.time_s * 1e9)), msg.ts1))


MESSAGE_HANDLERS: dict[str, Handler] = {
    "TIMESYNC": timesync,
    "COMMAND_LONG": command_long,
    "COMMAND_INT": command_int,
    "SET_MODE": set_mode_message,
    "SET_ATTITUDE_TARGET": set_attitude_target,
    "SETUP_SIGNING": setup_signing,
    "SET_POSITION_TARGET_LOCAL_NED": set_position_target_local_ned,
    "RC_CHANNELS_OVERRIDE": rc_channels_override,
    "REQUEST_DATA_STREAM": request_data_stream,
    "PARAM_REQUEST_LIST": param_request_list,
    "PARAM_REQUEST_READ": param_request_read,
    "PARAM_SET": param_set,
    "FILE_TRANSFER_PROTOCOL": file_transfer_protocol,
    **dict.fromkeys(mission_store.MESSAGES, mission),
}
