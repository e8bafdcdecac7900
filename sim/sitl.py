"""The SITL vehicle: JSBSim quadrotor + ArduCopter-like flight controller + MAVLink endpoint.

MAVLink 2 as ArduCopter speaks it (sysid 1, compid 1; see shared mavlink-conventions): HEARTBEAT
at 1 Hz and STATUSTEXT always, every other stream off until asked (SET_MESSAGE_INTERVAL,
REQUEST_DATA_STREAM) with rates per link; COMMAND_ACK for every COMMAND_LONG / COMMAND_INT;
SET_MODE and DO_SET_MODE; arming (both force codes); NAV_TAKEOFF, NAV_LAND; SET_ATTITUDE_TARGET
(GUIDED, GUIDED_NOGPS) and SET_POSITION_TARGET_LOCAL_NED (GUIDED); a small parameter set;
SIM_STATE with the ground truth. Every timestamp is vehicle time. Bad input (garbage, NaN
targets, messages for other systems) is dropped and counted, never acted on.

Lockstep: time advances in frames of `lockstep_frame_s`, each released by the next accepted
SET_ATTITUDE_TARGET (or after `lockstep_timeout_s` of wall time), while a guided mode is active,
the vehicle is armed and targets have started; otherwise it free-runs at the speedup.

Faults for tests (seeded): per-link loss, latency and outage (`LinkFaults`), sensor noise on the
reported position, velocity and attitude (`SensorNoise`; SIM_STATE stays the truth), wind.

Missions: uploaded and downloaded with the mission protocol and stored (`sim/mission_store.py`);
executing AUTO missions is not built.

Not yet built (see the issue): BRAKE's full behaviour, ArduPilot's unsigned-on-channel-0 exception.
"""

from __future__ import annotations

import asyncio
import math
import time
from dataclasses import dataclass, field

import numpy as np

from autopilot.link import Link, mavlink, open_link
from sim.flight_controller import (
    GUIDED_MODES,
    MODE_NAMES,
    MODES,
    AttitudeTarget,
    FlightController,
    euler_to_quaternion,
    quaternion_to_euler,
)
from sim.mission_store import MissionStore
from sim.quadrotor_fdm import QuadrotorFdm, QuadrotorParams, VehicleTruth, WindSettings

M = mavlink
SYSID, COMPID = 1, 1
FORCE_CODES = (2989, 21196)  # ArduPilot force-arm, and MAVLink's force (arm and disarm)
# REQUEST_DATA_STREAM groups (ArduCopter's), message ids
STREAM_GROUPS = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (1, 24),  # SYS_STATUS, GPS_RAW_INT
    M.MAV_DATA_STREAM_POSITION: (33, 32),  # GLOBAL_POSITION_INT, LOCAL_POSITION_NED
    M.MAV_DATA_STREAM_EXTRA1: (30,),  # ATTITUDE
    M.MAV_DATA_STREAM_EXTRA3: (147,),  # BATTERY_STATUS
    M.MAV_DATA_STREAM_RAW_SENSORS: (),  # ArduCopter: RAW_IMU, SCALED_IMU2/3, not simulated (SCALED_IMU: no group)
}
MISSION_MESSAGES = {
    "MISSION_COUNT",
    "MISSION_ITEM_INT",
    "MISSION_ITEM",
    "MISSION_REQUEST_LIST",
    "MISSION_REQUEST_INT",
    "MISSION_REQUEST",
    "MISSION_CLEAR_ALL",
}
TELEMETRY_IDS = {1, 24, 26, 30, 31, 32, 33, 105, 108, 147, 148, 242, 245}


@dataclass(frozen=True)
class LinkFaults:
    """Faults of one link, for tests; all seeded, all in vehicle time."""

    loss: float = 0.0  # probability that a message (either way) is lost
    latency_s: float = 0.0  # delay of every outgoing message
    outage_start_s: float | None = None  # the link is dead from this vehicle time ...
    outage_s: float = 0.0  # ... for this long

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss <= 1.0 or self.latency_s < 0 or self.outage_s < 0:
            raise ValueError("loss must be in [0, 1]; latency and outage lengths >= 0")

    def down(self, t_s: float) -> bool:
        return self.outage_start_s is not None and self.outage_start_s <= t_s < self.outage_start_s + self.outage_s


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of the noise on the telemetry the vehicle reports (never on SIM_STATE)."""

    position_m: float = 0.0
    velocity_mps: float = 0.0
    attitude_rad: float = 0.0


@dataclass
class LinkState:
    """One link's own stream rates (as ArduPilot, per link), faults and counters."""

    link: Link
    faults: LinkFaults = LinkFaults()
    intervals_s: dict[int, float] = field(default_factory=dict)
    next_due_s: dict[int, float] = field(default_factory=dict)
    delayed: list = field(default_factory=list)  # (due vehicle time, frame bytes) under latency
    dropped: int = 0  # messages ignored (other systems, unknown, invalid)
    lost: int = 0  # messages lost to the fault model
    seen: set = field(default_factory=set)  # (system, component) heard on this link, for routing
    routed: int = 0  # messages forwarded to other links


@dataclass(frozen=True)
class SitlSettings:
    links: tuple[str, ...] = ("tcpin:127.0.0.1:5760",)
    speedup: float = 1.0  # simulated seconds per wall second
    position_estimate_delay_s: float = 5.0  # arming refused and no LOCAL_POSITION_NED until then
    seed: int = 0
    wind: WindSettings = WindSettings()
    frame_s: float = 0.01  # simulated time advanced per scheduler tick
    controller_rate_hz: float = 100.0  # flight-controller loop rate; JSBSim steps at 400 Hz beneath it
    signing_key: bytes | None = None  # MAVLink 2 signing on every link (unsigned frames are dropped)
    link_faults: tuple[LinkFaults, ...] = ()  # per link, in the order of `links` (missing: none)
    noise: SensorNoise = SensorNoise()
    lockstep: bool = False  # in guided modes with attitude targets streaming, each target releases one frame
    lockstep_frame_s: float = 0.04  # vehicle time per lockstep frame (the companion's control period)
    lockstep_timeout_s: float = 1.0  # wall-clock bound: a frame runs anyway after this long

    def __post_init__(self) -> None:
        if not (self.speedup > 0 and math.isfinite(self.speedup)):
            raise ValueError(f"speedup must be a positive number, got {self.speedup}")
        if not self.links:
            raise ValueError("at least one link is needed")
        if not 10.0 <= self.controller_rate_hz <= 400.0:
            raise ValueError(f"controller_rate_hz must be within 10..400, got {self.controller_rate_hz}")


class SitlVehicle:
    def __init__(self, settings: SitlSettings = SitlSettings()) -> None:
        self.settings = settings
        self.airframe = QuadrotorParams()
        self.fdm = QuadrotorFdm(self.airframe, settings.wind, settings.seed)
        self.fc = FlightController(self.airframe, settings.position_estimate_delay_s)
        self.links: list[LinkState] = []
        self.time_s = 0.0
        self._next_heartbeat_s = 0.0
        self.stopped = asyncio.Event()
        self._rng = np.random.default_rng(settings.seed + 1)  # faults and sensor noise
        self.missions = MissionStore()
        self._mission_link: LinkState | None = None
        self._targets_since_guided = 0  # attitude targets accepted since the last mode change
        self._frame_released = False  # lockstep: the next frame may run

    # -- running -----------------------------------------------------------------------------
    async def start(self) -> list[str]:
        """Open the links; returns the addresses served (with real ports)."""
        served = []
        for url in self.settings.links:
            link = await open_link(url, source=(SYSID, COMPID), key=self.settings.signing_key)
            i = len(self.links)
            faults = self.settings.link_faults[i] if i < len(self.settings.link_faults) else LinkFaults()
            self.links.append(LinkState(link, faults))
            local = link.local_address
            listening = link.address.kind in ("udpin", "tcpin") and local
            served.append(f"{link.address.kind}:{local[0]}:{local[1]}" if listening else str(link.address))
        return served

    async def run(self) -> None:
        """Advance the simulation in step with the wall clock (times the speedup) until stopped."""
        substeps = max(1, round(self.airframe.rate_hz / self.settings.controller_rate_hz))
        dt = substeps * self.fdm.dt_s  # one flight-controller period
        wall0, sim0 = time.perf_counter(), self.time_s
        while not self.stopped.is_set():
            self._handle_incoming()
            if self._lockstep_engaged():
                await self._lockstep_frame(substeps, dt)
                wall0, sim0 = time.perf_counter(), self.time_s  # free-running resumes from here
                continue
            target = sim0 + (time.perf_counter() - wall0) * self.settings.speedup
            ticks = 0
            while self.time_s + dt <= target + 1e-9 and ticks < 100:
                self.tick(substeps, dt)
                self._send_due(self.fdm.truth())  # every period, so rates hold at any speedup
                ticks += 1
                if ticks % 10 == 0:
                    self._handle_incoming()
            if ticks >= 100:  # cannot keep up: rebase instead of spiralling
                wall0, sim0 = time.perf_counter(), self.time_s
            await asyncio.sleep(max(0.0, self.settings.frame_s / self.settings.speedup - 0.001))

    def _lockstep_engaged(self) -> bool:
        """Lockstep holds time while a guided mode is active and attitude targets are streaming."""
        return (
            self.settings.lockstep and self.fc.mode in GUIDED_MODES and self.fc.armed and self._targets_since_guided > 0
        )

    async def _lockstep_frame(self, substeps: int, dt: float) -> None:
        """Advance one frame once the next SET_ATTITUDE_TARGET arrives (or the wall-clock bound passes)."""
        deadline = time.perf_counter() + self.settings.lockstep_timeout_s
        while not self._frame_released and time.perf_counter() < deadline and not self.stopped.is_set():
            await asyncio.sleep(0.0002)
            self._handle_incoming()
        self._frame_released = False
        end = self.time_s + self.settings.lockstep_frame_s - 1e-9
        while self.time_s < end:
            self.tick(substeps, dt)
            self._send_due(self.fdm.truth())

    def tick(self, substeps: int, dt: float) -> None:
        """One flight-controller period: control, then `substeps` JSBSim steps."""
        self.fdm.step(self.fc.update(self.fdm.truth(), dt), substeps)
        self.time_s = self.fdm.time_s

    async def close(self) -> None:
        self.stopped.set()
        for ls in self.links:
            await ls.link.close()

    # -- incoming ------------------------------------------------------------------------------
    def _handle_incoming(self) -> None:
        for ls in self.links:
            while (msg := ls.link.recv_nowait()) is not None:
                if ls.faults.down(self.time_s) or (ls.faults.loss and self._rng.random() < ls.faults.loss):
                    ls.lost += 1
                    continue
                ls.seen.add((msg.get_srcSystem(), msg.get_srcComponent()))
                if self._route(ls, msg):
                    continue
                try:
                    self._handle(ls, msg)
                except (ValueError, TypeError, OverflowError):
                    ls.dropped += 1

    def _route(self, ls: LinkState, msg) -> bool:
        """ArduPilot's MAVLink routing: a message for another system or component goes, as its
        original frame, to the links where that target was heard (broadcasts to all other links,
        and are handled here too). Returns True when the message was not for this vehicle."""
        target_sys = getattr(msg, "target_system", 0)
        target_comp = getattr(msg, "target_component", 0)
        broadcast = target_sys == 0
        for other in self.links:
            if other is ls:
                continue
            heard = any(
                sys_id == target_sys and (target_comp == 0 or comp == target_comp) for sys_id, comp in other.seen
            )
            if (broadcast and other.seen) or heard:
                other.link.send_bytes(bytes(msg.get_msgbuf()))
                other.routed += 1
        return not broadcast and (target_sys != SYSID or target_comp not in (0, COMPID))

    def _send(self, ls: LinkState, msg) -> None:
        """Send through the link's fault model: outage and loss drop, latency delays."""
        if msg is None:
            return
        f = ls.faults
        if f.down(self.time_s) or (f.loss and self._rng.random() < f.loss):
            ls.lost += 1
            return
        if f.latency_s > 0:
            ls.delayed.append((self.time_s + f.latency_s, ls.link.codec.encode(msg)))
            return
        ls.link.send(msg)

    def _flush_delayed(self) -> None:
        for ls in self.links:
            while ls.delayed and ls.delayed[0][0] <= self.time_s:
                ls.link.send_bytes(ls.delayed.pop(0)[1])

    def _for_us(self, msg) -> bool:
        target = getattr(msg, "target_system", 0)
        return target in (0, SYSID)

    def _handle(self, ls: LinkState, msg) -> None:
        kind = msg.get_type()
        if not self._for_us(msg):
            ls.dropped += 1
            return
        truth = self.fdm.truth()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            params = [msg.param1, msg.param2, msg.param3, msg.param4]
            if kind == "COMMAND_LONG":
                params += [msg.param5, msg.param6, msg.param7]
            else:
                params += [msg.x / 1e7, msg.y / 1e7, msg.z]
            result = self._command(ls, msg.command, params, truth)
            self._send(
                ls,
                ls.link.codec.mav.command_ack_encode(
                    msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
                ),
            )
        elif kind == "SET_MODE":
            ok = bool(msg.base_mode & 1) and self._set_mode(int(msg.custom_mode), truth)
            result = M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_FAILED
            self._send(
                ls, ls.link.codec.mav.command_ack_encode(11, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
            )
        elif kind == "SET_ATTITUDE_TARGET":
            if not self._attitude_target(msg):
                ls.dropped += 1
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            if not self._position_target(msg):
                ls.dropped += 1
        elif kind == "REQUEST_DATA_STREAM":
            groups = (
                STREAM_GROUPS
                if msg.req_stream_id == M.MAV_DATA_STREAM_ALL
                else {msg.req_stream_id: STREAM_GROUPS.get(msg.req_stream_id, ())}
            )
            for ids in groups.values():
                for mid in ids:
                    self._set_interval(
                        ls, mid, 1.0 / msg.req_message_rate if msg.start_stop and msg.req_message_rate > 0 else -1
                    )
        elif kind in MISSION_MESSAGES:
            for reply in self.missions.handle(msg, self.time_s, ls.link.codec.mav):
                self._send(ls, reply)
            self._mission_link = ls
        elif kind in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            self._params(ls, msg)
        elif kind == "FILE_TRANSFER_PROTOCOL":  # no MAVFTP: a NAK makes MAVProxy fall back at once
            req = bytes(msg.payload)
            seq = (int.from_bytes(req[0:2], "little") + 1) & 0xFFFF
            reply = bytearray(251)
            reply[0:2] = seq.to_bytes(2, "little")
            reply[2] = req[2]  # session
            reply[3] = 129  # opcode: NAK
            reply[4] = 1  # data size
            reply[5] = req[3]  # the request's opcode
            reply[12] = 1  # error: Fail
            mav = ls.link.codec.mav
            self._send(
                ls, mav.file_transfer_protocol_encode(0, msg.get_srcSystem(), msg.get_srcComponent(), list(reply))
            )
        elif kind not in ("HEARTBEAT", "SYSTEM_TIME", "TIMESYNC", "RADIO_STATUS"):
            ls.dropped += 1

    def _command(self, ls: LinkState, command: int, p: list[float], truth: VehicleTruth) -> int:
        A, F, U = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_FAILED, M.MAV_RESULT_UNSUPPORTED
        if not all(math.isfinite(v) for v in p[:4]):
            return M.MAV_RESULT_DENIED
        if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            code = int(round(p[1]))
            force = code in FORCE_CODES if p[0] == 1 else code == 21196  # ArduPilot force-disarms only with 21196
            if p[0] == 1:
                return A if self.fc.arm(truth, force=force)[0] else F
            if p[0] == 0:
                return A if (not self.fc.armed or self.fc.disarm(force=force)) else F
            return M.MAV_RESULT_DENIED
        if command == M.MAV_CMD_DO_SET_MODE:
            return A if int(p[0]) & 1 and self._set_mode(int(p[1]), truth) else F
        if command == M.MAV_CMD_NAV_TAKEOFF:
            return A if math.isfinite(p[6]) and self.fc.takeoff(float(p[6]), truth) else F
        if command == M.MAV_CMD_NAV_LAND:
            return A if self._set_mode(MODES["LAND"], truth) else F
        if command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid, interval_us = int(p[0]), p[1]
            if mid not in TELEMETRY_IDS:
                return M.MAV_RESULT_DENIED
            self._set_interval(ls, mid, -1 if interval_us < 0 else (0 if interval_us == 0 else interval_us / 1e6))
            return A
        if command == M.MAV_CMD_REQUEST_MESSAGE:
            mid = int(p[0])
            msg = self._telemetry(mid, truth)
            if msg is None:
                return F
            self._send(ls, msg)
            return A
        if command == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send(ls, self._telemetry(148, truth))
            return A
        return U

    def _set_mode(self, mode: int, truth: VehicleTruth) -> bool:
        ok = self.fc.set_mode(mode, truth)
        if ok:
            self._targets_since_guided = 0  # lockstep waits for the new mode's first target
        return ok

    def _set_interval(self, ls: LinkState, mid: int, interval_s: float) -> None:
        if interval_s < 0 or interval_s == 0:  # -1 off; 0 default, which is off for every Copter stream
            ls.intervals_s.pop(mid, None)
            ls.next_due_s.pop(mid, None)
        else:
            ls.intervals_s[mid] = interval_s
            ls.next_due_s[mid] = self.time_s

    def _attitude_target(self, msg) -> bool:
        """ArduCopter's handle_message_set_attitude_target: silent rejects, then the target."""
        if self.fc.mode not in GUIDED_MODES:
            return False
        mask = msg.type_mask
        q = np.array(msg.q, dtype=float)
        rates = np.array([msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate], dtype=float)
        if mask & 64:  # throttle ignored: rejected
            return False
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(rates)) and math.isfinite(msg.thrust)):
            return False
        rate_ignored = [bool(mask & b) for b in (1, 2, 4)]
        if any(rate_ignored) and not all(rate_ignored):
            return False  # only some of the three rates given
        if not mask & 128 and abs(np.linalg.norm(q) - 1.0) > 1e-3:
            return False
        euler = quaternion_to_euler(q) if not mask & 128 else self.fdm.truth().euler_rad.copy()
        target = AttitudeTarget(euler, None if all(rate_ignored) else rates, float(msg.thrust), self.time_s)
        if not self.fc.set_attitude_target(target):
            return False
        self._targets_since_guided += 1
        self._frame_released = True
        return True

    def _position_target(self, msg) -> bool:
        if msg.coordinate_frame != M.MAV_FRAME_LOCAL_NED or self.fc.mode != MODES["GUIDED"]:
            return False
        mask = msg.type_mask
        pos = None if (mask & 0b111) == 0b111 else np.array([msg.x, msg.y, msg.z], dtype=float)
        vel = None if (mask & 0b111000) == 0b111000 else np.array([msg.vx, msg.vy, msg.vz], dtype=float)
        yaw = None if mask & 1024 else float(msg.yaw)
        for v in (pos, vel):
            if v is not None and not np.all(np.isfinite(v)):
                return False
        if yaw is not None and not math.isfinite(yaw):
            return False
        return self.fc.set_position_target(pos, vel, yaw)

    def _params(self, ls: LinkState, msg) -> None:
        names = list(self.fc.params)
        mav = ls.link.codec.mav

        def value(i: int):
            n = names[i]
            return mav.param_value_encode(n.encode(), float(self.fc.params[n]), M.MAV_PARAM_TYPE_REAL32, len(names), i)

        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            for i in range(len(names)):
                self._send(ls, value(i))
        elif kind == "PARAM_REQUEST_READ":
            name = (
                msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id.decode().rstrip("\x00")
            )
            i = names.index(name) if name in names else msg.param_index
            if 0 <= i < len(names):
                self._send(ls, value(i))
        else:  # PARAM_SET
            name = (
                msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id.decode().rstrip("\x00")
            )
            if name in self.fc.params and math.isfinite(msg.param_value):
                self.fc.params[name] = float(msg.param_value)
                self._send(ls, value(names.index(name)))
            else:
                ls.dropped += 1

    # -- outgoing ------------------------------------------------------------------------------
    def _send_due(self, truth: VehicleTruth) -> None:
        self._flush_delayed()
        if self._mission_link is not None:
            for reply in self.missions.poll(self.time_s, self._mission_link.link.codec.mav):
                self._send(self._mission_link, reply)
        for severity, text in self.fc.status_texts:
            for ls in self.links:
                self._send(ls, ls.link.codec.mav.statustext_encode(severity, text.encode()[:50]))
        self.fc.status_texts.clear()
        if self.time_s >= self._next_heartbeat_s:
            self._next_heartbeat_s = self.time_s + 1.0
            for ls in self.links:
                self._send(ls, self._heartbeat(ls.link))
        for ls in self.links:
            for mid, due in list(ls.next_due_s.items()):
                if self.time_s + 1e-9 >= due:
                    # keep the exact average rate; never burst to catch up after a stall
                    ls.next_due_s[mid] = max(due + ls.intervals_s[mid], self.time_s)
                    self._send(ls, self._telemetry(mid, truth if mid == 108 else self._measured(truth), ls.link))

    def _measured(self, truth: VehicleTruth) -> VehicleTruth:
        """What the vehicle's sensors report: the truth plus the configured noise."""
        n = self.settings.noise
        if not (n.position_m or n.velocity_mps or n.attitude_rad):
            return truth
        r = self._rng
        return VehicleTruth(
            time_s=truth.time_s,
            position_ned_m=truth.position_ned_m + n.position_m * r.normal(size=3),
            velocity_ned_mps=truth.velocity_ned_mps + n.velocity_mps * r.normal(size=3),
            euler_rad=truth.euler_rad + n.attitude_rad * r.normal(size=3),
            body_rates_radps=truth.body_rates_radps,
            specific_force_body_mps2=truth.specific_force_body_mps2,
            height_agl_m=truth.height_agl_m,
            on_ground=truth.on_ground,
        )

    def _heartbeat(self, link: Link):
        fc = self.fc
        base = (
            M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | M.MAV_MODE_FLAG_STABILIZE_ENABLED
            | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        )
        if fc.mode in (4, 9, 17) and fc._attitude_target is None:  # while position control is active
            base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if fc.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        status = M.MAV_STATE_STANDBY if fc.landed else M.MAV_STATE_ACTIVE
        return link.codec.mav.heartbeat_encode(
            M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, fc.mode, status, 3
        )

    def _telemetry(self, mid: int, truth: VehicleTruth, link: Link | None = None):
        mav = (link or self.links[0].link).codec.mav
        t_ms = int(self.time_s * 1000)
        roll, pitch, yaw = (float(v) for v in truth.euler_rad)
        p, q, r = (float(v) for v in truth.body_rates_radps)
        n, e, d = (float(v) for v in truth.position_ned_m)
        vn, ve, vd = (float(v) for v in truth.velocity_ned_mps)
        a = self.airframe
        lat = int((a.home_lat_deg + math.degrees(n / 6378137.0)) * 1e7)
        lon = int((a.home_lon_deg + math.degrees(e / (6378137.0 * math.cos(math.radians(a.home_lat_deg))))) * 1e7)
        if mid == 30:
            return mav.attitude_encode(t_ms, roll, pitch, yaw, p, q, r)
        if mid == 31:
            w, x, y, z = euler_to_quaternion(roll, pitch, yaw)
            return mav.attitude_quaternion_encode(t_ms, w, x, y, z, p, q, r)
        if mid == 32:
            if not self.fc.position_ok:
                return None  # ArduCopter sends no local position before it has an estimate
            return mav.local_position_ned_encode(t_ms, n, e, d, vn, ve, vd)
        if mid == 33:
            return mav.global_position_int_encode(
                t_ms,
                lat,
                lon,
                int((a.home_alt_amsl_m - d) * 1000),
                int(-d * 1000),
                int(vn * 100),
                int(ve * 100),
                int(vd * 100),
                int(math.degrees(yaw) % 360 * 100),
            )
        if mid == 1:
            sensors = 0x3FFFFFFF
            return mav.sys_status_encode(sensors, sensors, sensors, 200, 12600, -1, 100, 0, 0, 0, 0, 0, 0)
        if mid == 105:
            fx, fy, fz = (float(v) for v in truth.specific_force_body_mps2)
            return mav.highres_imu_encode(
                int(self.time_s * 1e6), fx, fy, fz, p, q, r, 0, 0, 0, 1013.0, 0, -d, 20.0, 0x1FFF
            )
        if mid == 26:
            fx, fy, fz = (int(v / 9.80665 * 1000) for v in truth.specific_force_body_mps2)
            return mav.scaled_imu_encode(t_ms, fx, fy, fz, int(p * 1000), int(q * 1000), int(r * 1000), 0, 0, 0)
        if mid == 245:
            landed = M.MAV_LANDED_STATE_ON_GROUND if self.fc.landed else M.MAV_LANDED_STATE_IN_AIR
            return mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, landed)
        if mid == 242:
            return mav.home_position_encode(
                int(a.home_lat_deg * 1e7),
                int(a.home_lon_deg * 1e7),
                int(a.home_alt_amsl_m * 1000),
                0,
                0,
                0,
                [1, 0, 0, 0],
                0,
                0,
                0,
            )
        if mid == 147:
            return mav.battery_status_encode(
                0,
                M.MAV_BATTERY_FUNCTION_ALL,
                M.MAV_BATTERY_TYPE_LIPO,
                2000,
                [4200, 4200, 4200] + [65535] * 7,
                -1,
                -1,
                -1,
                100,
            )
        if mid == 108:
            w, x, y, z = __import__("sim.flight_controller", fromlist=["euler_to_quaternion"]).euler_to_quaternion(
                roll, pitch, yaw
            )
            fx, fy, fz = (float(v) for v in truth.specific_force_body_mps2)
            return mav.sim_state_encode(
                w,
                x,
                y,
                z,
                roll,
                pitch,
                yaw,
                fx,
                fy,
                fz,
                p,
                q,
                r,
                lat / 1e7,
                lon / 1e7,
                a.home_alt_amsl_m - d,
                0,
                0,
                vn,
                ve,
                vd,
                lat,
                lon,  # lat_int, lon_int: float32 degrees lose 0.3 m
            )
        if mid == 148:
            return mav.autopilot_version_encode(
                M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                0x04070000,
                0,
                0,
                0,
                [0] * 8,
                [0] * 8,
                [0] * 8,
                0,
                0,
                1,
            )
        return None


async def run_sitl(settings: SitlSettings, on_ready=None) -> None:
    """Start the vehicle, report the addresses, run until cancelled; closes the links."""
    vehicle = SitlVehicle(settings)
    served = await vehicle.start()
    if on_ready is not None:
        on_ready(served, vehicle)
    try:
        await vehicle.run()
    finally:
        await vehicle.close()


__all__ = ["SitlSettings", "SitlVehicle", "run_sitl", "MODE_NAMES"]
