"""The companion service: MAVLink state in, a controller every 0.04 s of vehicle time, attitude
targets out (SET_ATTITUDE_TARGET), everything to the flight recorder.

    companion = Companion(vehicle, FlightSettings(altitude_m=2.0), recorder)
    await companion.prepare()                     # streams, EKF origin, GUIDED, arm (retries), takeoff
    summary = await companion.fly(controller)     # the 25 Hz loop until the controller is done
    await companion.land_and_disarm()

The loop is clocked on the vehicle's timestamps (LOCAL_POSITION_NED time_boot_ms), never the wall
clock, so it flies the same in real time, at a speedup and in lockstep. Every cycle it estimates
the state, asks the controller for roll and pitch targets, adds the altitude loop's thrust and
sends one SET_ATTITUDE_TARGET. It stops commanding at once when the mode leaves GUIDED /
GUIDED_NOGPS (a pilot took over: it never fights the pilot), when the vehicle disarms, and while
the link is lost (the vehicle's GUID_TIMEOUT levels it); it resumes from the current state when
the link returns in a guided mode. Compute longer than the period (wall time) is a deadline miss.
"""

from __future__ import annotations

import asyncio
import math
import time
from dataclasses import dataclass, field

import numpy as np

from autopilot.estimate import QuadState, StateEstimator
from autopilot.link import mavlink
from autopilot.mission import Waypoint
from autopilot.mission_protocol import MissionReceiver, local_ne, waypoints_from_items
from autopilot.vehicle import COPTER_MODES, CommandRefused, CommandTimeout, Vehicle, VehicleError

GUIDED_MODE_NUMBERS = {COPTER_MODES["GUIDED"], COPTER_MODES["GUIDED_NOGPS"]}
MODE_NAMES = {v: k for k, v in COPTER_MODES.items()}
MAV_LANDED_STATE_IN_AIR = 2
M = mavlink


@dataclass(frozen=True)
class FlightSettings:
    """How the companion flies; every field can come from the CLI or a TOML file."""

    altitude_m: float = 2.0  # flight altitude above home (a waypoint's D overrides it)
    heading_deg: float | None = None  # held heading, deg from north; None: the vehicle's heading at start
    control_rate_hz: float = 25.0  # control cycles per second of vehicle time (the paper's 0.04 s)
    telemetry_rate_hz: float = 50.0  # ATTITUDE and LOCAL_POSITION_NED rates asked for
    mode: str = "GUIDED"  # the guided mode to fly in: GUIDED or GUIDED_NOGPS
    link_timeout_s: float = 1.0  # wall seconds without any message from the vehicle: link lost
    link_lost_abort_s: float = 30.0  # wall seconds of link loss after which the flight is given up
    arm_timeout_s: float = 120.0  # wall seconds of arming retries before giving up
    position_timeout_s: float = 120.0  # wall seconds to wait for LOCAL_POSITION_NED (the EKF origin)
    takeoff_timeout_s: float = 60.0  # wall seconds to reach the flight altitude
    climb_gain_per_s: float = 1.0  # altitude loop: climb-rate request per metre of altitude error
    max_climb_mps: float = 0.5  # altitude loop: largest climb or descent rate requested
    request_truth: bool = True  # ask for SIM_STATE (ground truth; simulators only, a refusal is fine)

    def __post_init__(self) -> None:
        if not 0.3 <= self.altitude_m <= 100:
            raise ValueError(f"altitude must be within 0.3..100 m, got {self.altitude_m}")
        if self.mode not in ("GUIDED", "GUIDED_NOGPS"):
            raise ValueError(f"mode must be GUIDED or GUIDED_NOGPS, got {self.mode!r}")
        if not (1 <= self.control_rate_hz <= 100 and self.telemetry_rate_hz >= self.control_rate_hz):
            raise ValueError("control rate must be 1..100 Hz and telemetry at least as fast")
        if self.heading_deg is not None and not math.isfinite(self.heading_deg):
            raise ValueError("heading must be a finite number of degrees")

    @property
    def period_s(self) -> float:
        return 1.0 / self.control_rate_hz


@dataclass
class FlightSummary:
    """What one `fly()` did."""

    # complete | timeout (a waypoint not reached in time) | stopped (SIGINT) | pilot | disarmed | link_lost
    result: str = "running"
    cycles: int = 0
    cycle_ms: list[float] = field(default_factory=list)  # compute time per cycle, wall ms
    deadline_misses: int = 0  # cycles whose compute took longer than the period
    late_cycles: int = 0  # cycles skipped because telemetry arrived late (vehicle time)
    link_losses: int = 0
    fallbacks: int = 0  # cycles flown on the level-hover fallback
    relaxations: int = 0  # cycles whose plan relaxed constraints
    waypoints_reached: list[tuple[int, float]] = field(default_factory=list)  # (index, vehicle time s)

    def merge(self, other: FlightSummary) -> None:
        """Add another flight phase's counts to these (the result is the latest phase's)."""
        self.result = other.result
        self.cycles += other.cycles
        self.cycle_ms += other.cycle_ms
        for name in ("deadline_misses", "late_cycles", "link_losses", "fallbacks", "relaxations"):
            setattr(self, name, getattr(self, name) + getattr(other, name))
        self.waypoints_reached += other.waypoints_reached

    def as_dict(self) -> dict:
        c = np.asarray(self.cycle_ms, dtype=float)
        return {
            "result": self.result,
            "cycles": self.cycles,
            "cycle_ms_median": float(np.median(c)) if len(c) else None,
            "cycle_ms_p99": float(np.percentile(c, 99)) if len(c) else None,
            "deadline_misses": self.deadline_misses,
            "late_cycles": self.late_cycles,
            "link_losses": self.link_losses,
            "fallbacks": self.fallbacks,
            "relaxations": self.relaxations,
            "waypoints_reached": [i for i, _ in self.waypoints_reached],
        }


class Companion:
    def __init__(self, vehicle: Vehicle, settings: FlightSettings = FlightSettings(), recorder=None, say=print):
        self.vehicle, self.settings, self.recorder, self._say = vehicle, settings, recorder, say
        heading = 0.0 if settings.heading_deg is None else math.radians(settings.heading_deg)
        self.estimator = StateEstimator(heading)
        self.heartbeat = None  # the autopilot's latest HEARTBEAT
        self.landed_state: int | None = None  # EXTENDED_SYS_STATE
        self.last_statustext = ""
        self.stop_requested = asyncio.Event()  # set by SIGINT / SIGTERM handlers: land and finish
        self._new_position = asyncio.Event()
        self.cycle = 0  # control cycles since start, all flights
        self.home_e7: tuple[int, int] | None = None  # HOME_POSITION latitude, longitude (degE7)
        # set by the flight: called with a new mission (list of Waypoint) from a ground station;
        # returns None to accept or the reason to refuse
        self.mission_listener = None
        self._receiver = MissionReceiver(vehicle, self._uploaded_mission)
        vehicle.observers.append(self._observe)

    # -- what the vehicle says ---------------------------------------------------------------
    def _observe(self, direction: str, msg) -> None:
        v = self.vehicle
        if self.recorder is not None:
            self.recorder.record_mavlink(direction, msg, v.time_s)
        if direction != "in":
            return
        if getattr(msg, "target_component", None) == v.link.source[1] and msg.target_system == v.link.source[0]:
            self._request(msg)  # addressed to the companion itself (routed by the autopilot)
            return
        if msg.get_srcSystem() != v.target_system:
            return
        kind = msg.get_type()
        if kind in ("ATTITUDE", "LOCAL_POSITION_NED"):
            self.estimator.update(msg)
            if kind == "LOCAL_POSITION_NED":
                self._new_position.set()
        elif kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            self.heartbeat = msg
        elif kind == "HOME_POSITION":
            self.home_e7 = (msg.latitude, msg.longitude)
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = msg.landed_state
        elif kind == "STATUSTEXT":
            text = msg.text.decode(errors="replace") if isinstance(msg.text, bytes) else str(msg.text)
            self.last_statustext = text.rstrip("\x00")
            self.log(f"vehicle: {self.last_statustext}", "warning" if msg.severity <= 4 else "info")

    def _request(self, msg) -> None:
        """A ground station's request to the companion: DO_REPOSITION or a mission upload."""
        kind = msg.get_type()
        if kind.startswith("MISSION_"):
            self._receiver.handle(msg)
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            result = M.MAV_RESULT_UNSUPPORTED
            if msg.command == M.MAV_CMD_DO_REPOSITION:
                if kind == "COMMAND_LONG":
                    lat_e7, lon_e7 = msg.param5 * 1e7, msg.param6 * 1e7
                    alt = msg.param7
                else:
                    lat_e7, lon_e7, alt = msg.x, msg.y, msg.z
                result = M.MAV_RESULT_DENIED
                if self.home_e7 is not None and math.isfinite(lat_e7 + lon_e7 + alt):
                    north, east = local_ne(lat_e7, lon_e7, self.home_e7)
                    try:
                        wp = Waypoint(north, east, -float(alt) if alt > 0.3 else None)
                        reason = self._new_mission([wp], "DO_REPOSITION")
                    except ValueError as e:
                        reason = str(e)
                    result = M.MAV_RESULT_ACCEPTED if reason is None else M.MAV_RESULT_DENIED
            self.vehicle.send(
                self.vehicle.mav.command_ack_encode(
                    msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
                )
            )

    def _uploaded_mission(self, items) -> str | None:
        if self.home_e7 is None:
            return "no HOME_POSITION yet"
        try:
            return self._new_mission(waypoints_from_items(items, self.home_e7), "mission upload")
        except ValueError as e:
            self.log(f"mission upload refused: {e}", "warning")
            return str(e)

    def _new_mission(self, waypoints, source: str) -> str | None:
        if self.mission_listener is None:
            return "not flying a mission"
        reason = self.mission_listener(waypoints)
        if reason is None:
            self.log(f"new mission from the ground station ({source}): {len(waypoints)} waypoint(s)")
        else:
            self.log(f"{source} refused: {reason}", "warning")
        return reason

    @property
    def mode(self) -> int | None:
        return None if self.heartbeat is None else self.heartbeat.custom_mode

    @property
    def mode_name(self) -> str:
        return MODE_NAMES.get(self.mode, str(self.mode))

    @property
    def armed(self) -> bool:
        return self.heartbeat is not None and bool(self.heartbeat.base_mode & 128)

    def in_air(self, state: QuadState | None = None) -> bool:
        if self.landed_state is not None:
            return self.landed_state == MAV_LANDED_STATE_IN_AIR
        return state is not None and state.altitude_m > 0.3

    def log(self, text: str, level: str = "info") -> None:
        self._say(text)
        if self.recorder is not None:
            self.recorder.record("/log", {"t_vehicle_s": self.vehicle.time_s, "level": level, "text": text})

    def event(self, event: str, **fields) -> None:
        if self.recorder is not None:
            self.recorder.record("/mission", {"t_vehicle_s": self.vehicle.time_s, "event": event, **fields})

    async def _wait_until(self, condition, timeout_s: float, what: str, stoppable: bool = True) -> None:
        deadline = time.monotonic() + timeout_s
        while not condition():
            if stoppable and self.stop_requested.is_set():
                raise VehicleError(f"stopped while {what}")
            if time.monotonic() > deadline:
                raise VehicleError(f"timed out after {timeout_s:.0f} s {what}")
            await asyncio.sleep(0.05)

    # -- before the flight -------------------------------------------------------------------
    async def prepare(self) -> None:
        """Streams, EKF origin, guided mode, arming with retries, takeoff to the flight altitude."""
        v, s = self.vehicle, self.settings
        for name, hz in (
            ("ATTITUDE", s.telemetry_rate_hz),
            ("LOCAL_POSITION_NED", s.telemetry_rate_hz),
            ("EXTENDED_SYS_STATE", 5),
        ):
            await v.set_message_interval(name, hz)
        for name, hz in (("HOME_POSITION", 0.5), ("SIM_STATE", s.control_rate_hz if s.request_truth else 0)):
            if hz:
                try:
                    await v.set_message_interval(name, hz)
                except VehicleError:
                    pass  # a real vehicle has no SIM_STATE; HOME_POSITION only helps the metrics
        self.log("waiting for the vehicle's position estimate (LOCAL_POSITION_NED)")
        await self._wait_until(
            lambda: self.estimator.position is not None and self.heartbeat is not None,
            s.position_timeout_s,
            "waiting for LOCAL_POSITION_NED (is the EKF origin set?)",
        )
        await self._check_telemetry_rates()
        if self.armed and self.in_air(self.estimator.estimate()) and self.mode in GUIDED_MODE_NUMBERS:
            self.log(f"already flying in {self.mode_name}: taking over from here")
        else:
            await self._set_mode_with_retries("GUIDED")
            await self._arm_with_retries()
            await v.takeoff(s.altitude_m)
            self.log(f"taking off to {s.altitude_m:.1f} m")
            await self._wait_until(
                lambda: (e := self.estimator.estimate()) is not None and e.altitude_m > 0.9 * s.altitude_m,
                s.takeoff_timeout_s,
                f"climbing to {s.altitude_m} m",
            )
        if s.mode == "GUIDED_NOGPS" and self.mode != COPTER_MODES["GUIDED_NOGPS"]:
            await v.set_mode("GUIDED_NOGPS")
        if s.heading_deg is None:
            self.estimator.heading_rad = float(self.estimator.attitude.yaw)
        self.log(f"holding heading {math.degrees(self.estimator.heading_rad):.1f} deg; x forward, y right")

    async def _check_telemetry_rates(self, window_s: float = 1.0) -> None:
        """Pre-flight: ATTITUDE and LOCAL_POSITION_NED at least at the control rate (vehicle time)."""
        need = self.settings.control_rate_hz
        stamps = {"ATTITUDE": [], "LOCAL_POSITION_NED": []}

        def count(direction, msg):
            kind = msg.get_type()
            if direction == "in" and kind in stamps and msg.get_srcSystem() == self.vehicle.target_system:
                stamps[kind].append(msg.time_boot_ms / 1000.0)

        self.vehicle.observers.append(count)
        try:
            await self._wait_until(
                lambda: all(len(t) > 1 and t[-1] - t[0] >= window_s for t in stamps.values()),
                10.0,
                "measuring the telemetry rates (ATTITUDE, LOCAL_POSITION_NED)",
            )
        finally:
            self.vehicle.observers.remove(count)
        rates = {k: (len(t) - 1) / (t[-1] - t[0]) for k, t in stamps.items()}
        slow = {k: round(r, 1) for k, r in rates.items() if r < 0.9 * need}
        if slow:
            raise VehicleError(f"telemetry too slow for a {need:.0f} Hz control loop: {slow} Hz")
        self.log("telemetry: " + ", ".join(f"{k} {r:.0f} Hz" for k, r in rates.items()))

    async def _set_mode_with_retries(self, mode: str) -> None:
        deadline = time.monotonic() + self.settings.arm_timeout_s
        while True:
            try:
                await self.vehicle.set_mode(mode)
                return
            except CommandRefused:
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(1.0)

    async def _arm_with_retries(self) -> None:
        """Arm; while the vehicle refuses (e.g. 'PreArm: Need Position Estimate'), retry with backoff."""
        deadline, delay = time.monotonic() + self.settings.arm_timeout_s, 0.5
        while True:
            try:
                await self.vehicle.arm()
                self.log("armed")
                return
            except CommandRefused as e:
                if time.monotonic() + delay > deadline:
                    raise VehicleError(
                        f"arming refused for {self.settings.arm_timeout_s:.0f} s: {e}; "
                        f"the vehicle said: {self.last_statustext!r}"
                    ) from None
                self.log(f"arming refused ({self.last_statustext or e}); retrying in {delay:.1f} s")
                if self.stop_requested.is_set():
                    raise VehicleError("stopped while arming") from None
                await asyncio.sleep(delay)
                delay = min(2 * delay, 8.0)

    # -- the flight ---------------------------------------------------------------------------
    def altitude_thrust(self, state: QuadState, altitude_m: float) -> float:
        """SET_ATTITUDE_TARGET thrust as ArduCopter reads it in GUIDED: 0.5 holds the altitude,
        above climbs and below descends (at up to WPNAV_SPEED_UP / _DN); a P loop on altitude."""
        err = altitude_m - state.altitude_m
        if abs(err) < 0.03:
            return 0.5
        climb = float(
            np.clip(self.settings.climb_gain_per_s * err, -self.settings.max_climb_mps, self.settings.max_climb_mps)
        )
        return 0.5 + climb / (2 * 2.5) if climb > 0 else 0.5 + climb / (2 * 1.5)

    def send_target(self, roll_rad: float, pitch_rad: float, thrust: float, cycle: int | None = None) -> None:
        """One SET_ATTITUDE_TARGET at the held heading; refuses non-finite numbers (ValueError)."""
        yaw = self.estimator.heading_rad
        self.vehicle.offboard.set_attitude(roll_rad, pitch_rad, yaw, thrust)
        if self.recorder is not None:
            self.recorder.record(
                "/command",
                {
                    "t_vehicle_s": self.vehicle.time_s,
                    "cycle": cycle,
                    "kind": "attitude_target",
                    "fields": {
                        "roll_target_rad": roll_rad,
                        "pitch_target_rad": pitch_rad,
                        "yaw_rad": yaw,
                        "thrust": thrust,
                    },
                },
                self.vehicle.time_s or None,
            )

    async def fly(self, controller) -> FlightSummary:
        """Run the control loop until the controller is done, a stop is requested, the pilot takes
        over or the vehicle disarms. `controller.step(state, cycle) -> ((roll, pitch), info)`."""
        s, v = self.settings, self.vehicle
        summary = FlightSummary()
        period, tol = s.period_s, 0.6 / s.telemetry_rate_hz
        next_tick: float | None = None
        link_lost = False
        while True:
            if self.stop_requested.is_set():
                summary.result = "stopped"
                break
            if controller.done:
                summary.result = getattr(controller, "result", "complete")
                break
            try:
                await asyncio.wait_for(self._new_position.wait(), timeout=0.25)
            except TimeoutError:
                pass
            self._new_position.clear()
            if v.message_age_s > s.link_timeout_s:
                if v.message_age_s > s.link_lost_abort_s:
                    summary.result = "link_lost"
                    self.log(f"no link for {v.message_age_s:.0f} s: giving up (the vehicle's failsafe has it)", "error")
                    break
                if not link_lost:
                    link_lost = True
                    summary.link_losses += 1
                    self.log(f"link lost (nothing heard for {v.message_age_s:.1f} s): stopped commanding", "error")
                    self.event("link_lost")
                continue
            if link_lost:
                link_lost, next_tick = False, None
                self.log(f"link back, vehicle in {self.mode_name}: resuming from the current state", "warning")
                self.event("link_back")
                controller.resume()
            if self.mode not in GUIDED_MODE_NUMBERS:
                summary.result = "pilot"
                self.log(f"mode changed to {self.mode_name}: stopped commanding (the pilot has control)", "warning")
                self.event("pilot_override", mode=self.mode_name)
                break
            if not self.armed:
                summary.result = "disarmed"
                self.log("the vehicle disarmed: stopped commanding", "warning")
                break
            state = self.estimator.estimate()
            if state is None:
                continue
            if next_tick is None:
                next_tick = state.t_s
            if state.t_s < next_tick - tol:
                continue
            if state.t_s > next_tick + period + tol:  # telemetry came late: skip to now
                summary.late_cycles += int((state.t_s - next_tick) / period)
                next_tick = state.t_s
            next_tick += period
            self._cycle(controller, state, summary)
        return summary

    def _cycle(self, controller, state: QuadState, summary: FlightSummary) -> None:
        wall0 = time.perf_counter()
        cycle = self.cycle
        (roll, pitch), info = controller.step(state, cycle)
        if not (math.isfinite(roll) and math.isfinite(pitch)):
            roll, pitch = 0.0, 0.0
            info = dict(info or {}, status="fallback", message="non-finite action replaced by level")
        altitude = getattr(controller, "altitude_m", None) or self.settings.altitude_m
        self.send_target(roll, pitch, self.altitude_thrust(state, altitude), cycle)
        compute_ms = (time.perf_counter() - wall0) * 1e3
        summary.cycles += 1
        summary.cycle_ms.append(compute_ms)
        if compute_ms > self.settings.period_s * 1e3:
            summary.deadline_misses += 1
        if info is not None:
            summary.fallbacks += info.get("status") == "fallback"
            summary.relaxations += info.get("status") == "relaxed"
            if info.get("level_hover"):
                self.log(f"planner trouble ({info.get('message', '')})", "error")
        for name, fields in controller.pop_events():
            if name == "waypoint_reached":
                summary.waypoints_reached.append((fields["waypoint_index"], state.t_s))
                self.log(f"waypoint {fields['waypoint_index'] + 1} reached at t = {state.t_s:.2f} s")
            self.event(name, **fields)
        rec = self.recorder
        if rec is not None:
            rec.record(
                "/state",
                {
                    "t_vehicle_s": state.t_s,
                    "cycle": cycle,
                    "names": list(state.names),
                    "values": state.values,
                    "altitude_m": state.altitude_m,
                    "climb_mps": state.climb_mps,
                    "yaw_rad": state.yaw_rad,
                    "heading_rad": self.estimator.heading_rad,
                    "mode": self.mode_name,
                    "armed": self.armed,
                    "in_air": self.in_air(state),
                },
                state.t_s,
            )
            if info is not None:
                rec.record(
                    "/planner/cycle",
                    {"t_vehicle_s": state.t_s, "cycle": cycle, "compute_ms": compute_ms, **info},
                    state.t_s,
                )
        self.cycle += 1

    # -- after the flight ---------------------------------------------------------------------
    async def land_and_disarm(self, timeout_s: float = 90.0) -> None:
        """Level, LAND, wait for the vehicle to disarm (it does on touchdown in LAND)."""
        v = self.vehicle
        if not self.armed:
            return
        if self.mode in GUIDED_MODE_NUMBERS:
            state = self.estimator.estimate()
            if state is not None:
                self.send_target(0.0, 0.0, 0.5)
        try:
            await v.set_mode("LAND")
        except (CommandRefused, CommandTimeout) as e:
            self.log(f"LAND refused: {e}; trying the NAV_LAND command", "error")
            await v.land()
        self.log("landing")
        self.event("landing")
        await self._wait_until(
            lambda: not self.armed, timeout_s, "waiting for the vehicle to land and disarm", stoppable=False
        )
        self.log("landed and disarmed")
