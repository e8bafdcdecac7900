"""Telemetry: HEARTBEAT, the table of message encoders (message id -> encoder) and each link's streams.

As ArduCopter: HEARTBEAT at 1 Hz and STATUSTEXT always; every other stream is off until asked for
(SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM), at rates kept per link. Every timestamp is vehicle time.
An encoder returns None where ArduCopter sends nothing (LOCAL_POSITION_NED before a position estimate).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from autopilot.geometry import GRAVITY_MPS2, euler_to_quaternion, offset_latlon
from autopilot.link import mavlink
from sim.estimate import PositionEstimate
from sim.fence import Fence
from sim.flight_controller import FlightController
from sim.quadrotor_fdm import QuadrotorParams, VehicleTruth

M = mavlink  # the dialect
GPS_RAW_INT = M.MAVLINK_MSG_ID_GPS_RAW_INT
SIM_STATE = M.MAVLINK_MSG_ID_SIM_STATE
AUTOPILOT_VERSION = M.MAVLINK_MSG_ID_AUTOPILOT_VERSION

Vector = tuple[float, float, float]


@dataclass(frozen=True)
class Snapshot:
    """The vehicle at one instant, as a telemetry message on one link reports it (SI floats, frames NED / FRD)."""

    mav: M.MAVLink  # the link's packer
    time_s: float  # vehicle time
    fc: FlightController
    airframe: QuadrotorParams  # where home is
    euler_rad: Vector
    rates_radps: Vector
    ned_m: Vector
    velocity_ned_mps: Vector
    specific_force_mps2: Vector
    fence: Fence | None = None  # the geofence (None: FENCE_STATUS not sent)
    estimate: PositionEstimate | None = None  # the position estimate's health (None: EKF_STATUS_REPORT healthy)

    @classmethod
    def of(
        cls,
        mav,
        time_s: float,
        truth: VehicleTruth,
        fc: FlightController,
        airframe: QuadrotorParams,
        fence: Fence | None = None,
        estimate: PositionEstimate | None = None,
    ):
        """`truth` as measured (with sensor noise), or the truth itself for SIM_STATE and REQUEST_MESSAGE."""
        vectors = (
            truth.euler_rad,
            truth.body_rates_radps,
            truth.position_ned_m,
            truth.velocity_ned_mps,
            truth.specific_force_body_mps2,
        )
        return cls(mav, time_s, fc, airframe, *(tuple(float(v) for v in vector) for vector in vectors), fence, estimate)

    @property
    def time_ms(self) -> int:
        return round(self.time_s * 1000)  # not int(): the period sum runs a hair below whole milliseconds

    @property
    def latlon_e7(self) -> tuple[int, int]:
        north_m, east_m, _ = self.ned_m
        lat_deg, lon_deg = offset_latlon(north_m, east_m, (self.airframe.home_lat_deg, self.airframe.home_lon_deg))
        return int(lat_deg * 1e7), int(lon_deg * 1e7)

    @property
    def alt_amsl_m(self) -> float:
        return self.airframe.home_alt_amsl_m - self.ned_m[2]


def sys_status(s: Snapshot):
    sensors = 0x3FFFFFFF  # every sensor present, enabled and healthy
    return s.mav.sys_status_encode(sensors, sensors, sensors, 200, 12600, -1, 100, 0, 0, 0, 0, 0, 0)


def scaled_imu(s: Snapshot):
    ax_mg, ay_mg, az_mg = (int(v / GRAVITY_MPS2 * 1000) for v in s.specific_force_mps2)
    p_mradps, q_mradps, r_mradps = (int(v * 1000) for v in s.rates_radps)
    return s.mav.scaled_imu_encode(s.time_ms, ax_mg, ay_mg, az_mg, p_mradps, q_mradps, r_mradps, 0, 0, 0)


def attitude(s: Snapshot):
    return s.mav.attitude_encode(s.time_ms, *s.euler_rad, *s.rates_radps)


def attitude_quaternion(s: Snapshot):
    return s.mav.attitude_quaternion_encode(s.time_ms, *euler_to_quaternion(*s.euler_rad), *s.rates_radps)


def local_position_ned(s: Snapshot):
    if not s.fc.position_ok:
        return None  # ArduCopter sends no local position before it has an estimate
    return s.mav.local_position_ned_encode(s.time_ms, *s.ned_m, *s.velocity_ned_mps)


def global_position_int(s: Snapshot):
    down_m = s.ned_m[2]
    vn, ve, vd = s.velocity_ned_mps
    heading_cdeg = int(math.degrees(s.euler_rad[2]) % 360 * 100)
    alt_mm, relative_alt_mm = int(s.alt_amsl_m * 1000), int(-down_m * 1000)
    cm = (int(vn * 100), int(ve * 100), int(vd * 100))
    return s.mav.global_position_int_encode(s.time_ms, *s.latlon_e7, alt_mm, relative_alt_mm, *cm, heading_cdeg)


def highres_imu(s: Snapshot):
    pressure_alt_m = -s.ned_m[2]
    time_us = int(s.time_s * 1e6)
    return s.mav.highres_imu_encode(
        time_us, *s.specific_force_mps2, *s.rates_radps, 0, 0, 0, 1013.0, 0, pressure_alt_m, 20.0, 0x1FFF
    )


def sim_state(s: Snapshot):
    euler = s.euler_rad
    lat_e7, lon_e7 = s.latlon_e7
    return s.mav.sim_state_encode(
        *euler_to_quaternion(*euler),
        *euler,
        *s.specific_force_mps2,
        *s.rates_radps,
        lat_e7 / 1e7,
        lon_e7 / 1e7,
        s.alt_amsl_m,
        0,
        0,
        *s.velocity_ned_mps,
        lat_e7,  # lat_int, lon_int: float32 degrees lose 0.3 m
        lon_e7,
    )


def battery_status(s: Snapshot):
    cells_mv = [4200, 4200, 4200] + [65535] * 7  # 3S, full
    return s.mav.battery_status_encode(
        0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 2000, cells_mv, -1, -1, -1, 100
    )


def autopilot_version(s: Snapshot):
    capabilities = (
        M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    )
    version = 0x04070000  # 4.7.0
    return s.mav.autopilot_version_encode(capabilities, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1)


def home_position(s: Snapshot):
    a = s.airframe
    lat_e7, lon_e7, alt_mm = int(a.home_lat_deg * 1e7), int(a.home_lon_deg * 1e7), int(a.home_alt_amsl_m * 1000)
    return s.mav.home_position_encode(lat_e7, lon_e7, alt_mm, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0)


def extended_sys_state(s: Snapshot):
    landed = M.MAV_LANDED_STATE_ON_GROUND if s.fc.landed else M.MAV_LANDED_STATE_IN_AIR
    return s.mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, landed)


# EKF_STATUS_REPORT flags: what ArduCopter 4.7 SITL's EKF3 reports flying with GPS (0x033F), and before
# it has a position (attitude and height only, constant-position mode)
EKF_FLAGS_POSITION = (
    M.EKF_ATTITUDE
    | M.EKF_VELOCITY_HORIZ
    | M.EKF_VELOCITY_VERT
    | M.EKF_POS_HORIZ_REL
    | M.EKF_POS_HORIZ_ABS
    | M.EKF_POS_VERT_ABS
    | M.EKF_PRED_POS_HORIZ_REL
    | M.EKF_PRED_POS_HORIZ_ABS
)
EKF_FLAGS_NO_POSITION = M.EKF_ATTITUDE | M.EKF_VELOCITY_VERT | M.EKF_POS_VERT_ABS | M.EKF_CONST_POS_MODE


def ekf_status_report(s: Snapshot):
    """The estimate's flags and innovation test ratios, as ArduPilot fills the "variance" fields."""
    flags = EKF_FLAGS_POSITION if s.fc.position_ok else EKF_FLAGS_NO_POSITION
    e = s.estimate
    velocity, position = (0.0, 0.0) if e is None else (e.velocity_ratio, e.position_ratio)
    return s.mav.ekf_status_report_encode(flags, velocity, position, 0.0, 0.0, 0.0, 0.0)


def fence_status(s: Snapshot):
    """None while the fence is disabled: ArduCopter sends FENCE_STATUS only when it is enabled."""
    return None if s.fence is None else s.fence.status(s.mav)


ENCODERS: dict[int, Callable[[Snapshot], object]] = {  # each under the id of the message it is named after
    getattr(M, f"MAVLINK_MSG_ID_{encoder.__name__.upper()}"): encoder
    for encoder in (
        sys_status,
        scaled_imu,
        attitude,
        attitude_quaternion,
        local_position_ned,
        global_position_int,
        highres_imu,
        sim_state,
        battery_status,
        autopilot_version,
        home_position,
        extended_sys_state,
        fence_status,
        ekf_status_report,
    )
}
NOT_SIMULATED = frozenset({GPS_RAW_INT})  # rates accepted (ArduCopter's EXTENDED_STATUS group has it), none sent
TELEMETRY_IDS = frozenset(ENCODERS) | NOT_SIMULATED  # the ids SET_MESSAGE_INTERVAL accepts
# REQUEST_DATA_STREAM groups (ArduCopter's), message ids
STREAM_GROUPS = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (M.MAVLINK_MSG_ID_SYS_STATUS, GPS_RAW_INT, M.MAVLINK_MSG_ID_FENCE_STATUS),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_BATTERY_STATUS, M.MAVLINK_MSG_ID_EKF_STATUS_REPORT),
    M.MAV_DATA_STREAM_RAW_SENSORS: (),  # ArduCopter: RAW_IMU, SCALED_IMU2/3, not simulated (SCALED_IMU: no group)
}


def encode(mid: int, snapshot: Snapshot):
    """Message `mid` of `snapshot`, or None (an id not simulated, or nothing to send now)."""
    encoder = ENCODERS.get(mid)
    return None if encoder is None else encoder(snapshot)


def heartbeat(mav: M.MAVLink, fc: FlightController):
    base_mode = (
        M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    )
    if fc.position_control_active:
        base_mode |= M.MAV_MODE_FLAG_GUIDED_ENABLED
    if fc.armed:
        base_mode |= M.MAV_MODE_FLAG_SAFETY_ARMED
    status = M.MAV_STATE_STANDBY if fc.landed else M.MAV_STATE_ACTIVE
    return mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base_mode, fc.mode, status, 3)


@dataclass
class Streams:
    """One link's stream rates (ArduPilot keeps them per link), scheduled in vehicle time."""

    interval_s: dict[int, float] = field(default_factory=dict)
    next_due_s: dict[int, float] = field(default_factory=dict)

    def set_interval(self, mid: int, interval_s: float, now_s: float) -> None:
        """Send `mid` every `interval_s` from now, or with the streams already at that interval (they go out
        together, as ArduPilot's message buckets); <= 0 stops it (-1 off; 0 default: off for every Copter stream)."""
        if interval_s <= 0:
            self.interval_s.pop(mid, None)
            self.next_due_s.pop(mid, None)
        else:
            bucket = [self.next_due_s[m] for m, i in self.interval_s.items() if m != mid and i == interval_s]
            self.interval_s[mid] = interval_s
            self.next_due_s[mid] = bucket[0] if bucket else now_s

    def due(self, now_s: float) -> list[int]:
        """The ids due now, each rescheduled one interval on: the exact average rate, never a burst after a stall."""
        ids = [mid for mid, due_s in self.next_due_s.items() if now_s + 1e-9 >= due_s]
        for mid in ids:
            self.next_due_s[mid] = max(self.next_due_s[mid] + self.interval_s[mid], now_s)
        return ids
