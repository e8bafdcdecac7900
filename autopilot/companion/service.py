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

import numpy as np

from autopilot.companion.altitude import climb_thrust
from autopilot.companion.controllers import Controller
from autopilot.companion.estimate import QuadState, StateEstimator
from autopilot.companion.ground_station import GroundStationServer
from autopilot.companion.monitor import SafetyMonitor, Verdict
from autopilot.companion.preflight import prepare, wait_until
from autopilot.companion.settings import FlightSettings, FlightSummary
from autopilot.companion.status import VehicleStatus
from autopilot.companion.streams import StreamKeeper
from autopilot.vehicle import CommandRefused, CommandTimeout, Vehicle
from logs import topics

# /planner/cycle: the plan's trajectories (101 x 8 states, 100 x 2 actions, 100 x 8 std: 90 % of a
# log) every PLAN_LOG_EVERY cycles and on every fallback; the action flown and the scalars every cycle
PLAN_LOG_EVERY = 5
TRAJECTORY_FIELDS = ("states", "actions", "std")


def planner_cycle_record(t_s: float, cycle: int, compute_ms: float, info: dict) -> dict:
    """The /planner/cycle message of one cycle: the controller's info, the trajectories only every
    PLAN_LOG_EVERY cycles (and on a fallback), rounded to 0.1 mm / 0.1 mrad (std: 3 digits)."""
    body = {k: v for k, v in info.items() if k not in TRAJECTORY_FIELDS}
    actions = info.get("actions")
    if actions is not None:
        body["action"] = np.round(np.asarray(actions)[0], 5)  # what this cycle flew
    if cycle % PLAN_LOG_EVERY == 0 or info.get("status") == "fallback":
        for k in TRAJECTORY_FIELDS:
            if info.get(k) is not None:
                body[k] = np.round(info[k], 4) if k != "std" else _significant(info[k], 3)
    return {"t_vehicle_s": t_s, "cycle": cycle, "compute_ms": compute_ms, **body}


def _significant(values, digits: int):
    """An array rounded to `digits` significant digits (for small numbers such as the GP's std)."""
    a = np.asarray(values, dtype=float)
    scale = 10.0 ** (digits - 1 - np.floor(np.log10(np.where(a == 0, 1.0, np.abs(a)))))
    return np.round(a * scale) / scale


class Companion:
    """The service around one vehicle: its status, the state estimate, requests from ground
    stations, the control loop and the flight log (`recorder`, optional)."""

    def __init__(self, vehicle: Vehicle, settings: FlightSettings = FlightSettings(), recorder=None, say=print):
        self.vehicle, self.settings, self.recorder, self._say = vehicle, settings, recorder, say
        heading = 0.0 if settings.heading_deg is None else math.radians(settings.heading_deg)
        self.estimator = StateEstimator(heading)
        self.status = VehicleStatus()
        self.ground_station = GroundStationServer(vehicle, self.status, self.log, settings.gcs_sysids)
        self.stop_requested = asyncio.Event()  # set by SIGINT / SIGTERM handlers: land and finish
        self._new_position = asyncio.Event()
        self.cycle = 0  # control cycles since start, all flights
        self.monitor: SafetyMonitor | None = None  # set by `fly` (the mission's box and fence)
        self.streams: StreamKeeper | None = None  # set by `prepare`: keeps the telemetry rates
        self._last_status: str | None = None  # the planner's status in the previous cycle
        self._safety_land = False
        self.before_arming: list = []  # async hooks(companion) run by `prepare` just before arming
        self.after_landing: list = []  # async hooks(companion) run once the vehicle has landed
        vehicle.observers.append(self._observe)

    # -- what the vehicle says ---------------------------------------------------------------
    def _observe(self, direction: str, msg) -> None:
        v = self.vehicle
        if self.recorder is not None:
            self.recorder.record_mavlink(direction, msg, v.time_s)
        if direction != "in":
            return
        if self.ground_station.addressed_to_us(msg):
            self.ground_station.handle(msg)
            return
        if msg.get_srcSystem() != v.target_system:
            return
        kind = msg.get_type()
        if kind in ("ATTITUDE", "LOCAL_POSITION_NED"):
            self.estimator.update(msg)
            if kind == "LOCAL_POSITION_NED":
                self._new_position.set()
        elif kind == "HOME_POSITION":
            if (problem := self.status.update_home(msg)) is not None and self.status.home_refused in (1, 10, 100):
                self.log(f"{problem} ({self.status.home_refused} so far)", "warning")
        elif (text := self.status.update(msg)) is not None:
            self.log(f"vehicle: {text}", "warning" if msg.severity <= 4 else "info")

    @property
    def home_e7(self) -> tuple[int, int] | None:
        return self.status.home_e7

    @property
    def mission_listener(self):
        return self.ground_station.on_mission

    @mission_listener.setter
    def mission_listener(self, listener) -> None:
        """`listener(waypoints) -> None | reason`: a new mission from a ground station."""
        self.ground_station.on_mission = listener

    def log(self, text: str, level: str = "info") -> None:
        self._say(text)
        if self.recorder is not None:
            self.recorder.record(topics.LOG, {"t_vehicle_s": self.vehicle.time_s, "level": level, "text": text})

    def event(self, event: str, **fields) -> None:
        if self.recorder is not None:
            self.recorder.record(topics.MISSION, {"t_vehicle_s": self.vehicle.time_s, "event": event, **fields})

    # -- before the flight -------------------------------------------------------------------
    async def prepare(self) -> None:
        """Streams, EKF origin, guided mode, arming with retries, takeoff (`preflight.prepare`)."""
        await prepare(self)

    # -- the flight ---------------------------------------------------------------------------
    def send_target(self, roll_rad: float, pitch_rad: float, thrust: float, cycle: int | None = None) -> None:
        """One SET_ATTITUDE_TARGET at the held heading; refuses non-finite numbers (ValueError).
        `thrust` is ArduCopter's GUIDED climb-rate request (0.5 holds the altitude)."""
        yaw = self.estimator.heading_rad
        self.vehicle.offboard.set_attitude(roll_rad, pitch_rad, yaw, thrust)
        if self.recorder is not None:
            self.recorder.record(
                topics.COMMAND,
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

    async def fly(self, controller: Controller) -> FlightSummary:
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
                summary.result = controller.result
                break
            if self._safety_land:
                summary.result = "safety"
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
                self.log(f"link back, vehicle in {self.status.mode_name}: resuming from the current state", "warning")
                self.event("link_back")
                controller.resume()
            if not self.status.guided:
                summary.result = "pilot"
                self.log(
                    f"mode changed to {self.status.mode_name}: stopped commanding (the pilot has control)", "warning"
                )
                self.event("pilot_override", mode=self.status.mode_name)
                break
            if not self.status.armed:
                summary.result = "disarmed"
                self.log("the vehicle disarmed: stopped commanding", "warning")
                break
            state = self.estimator.estimate()
            if state is None:
                continue
            if self.streams is not None:
                self.streams.check(state.t_s)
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

    def _safety(self, controller: Controller, state: QuadState, summary: FlightSummary) -> Verdict:
        """The monitor's verdict on this cycle, with its alarms (log, event, STATUSTEXT)."""
        if self.monitor is None:
            return Verdict("fly")
        verdict = self.monitor.observe(state.t_s, state.values, self._last_status)
        if verdict.tripped:
            summary.safety_trips += 1
            what = "landing" if verdict.action == "land" else "holding position (the autopilot flies it)"
            self.log(f"SAFETY: {verdict.reason}: {what}", "error")
            self.event("safety_trip", reason=verdict.reason, action=verdict.action, hold_ne_m=verdict.hold_ne_m)
            self.vehicle.status_text(f"companion: {what[:12]}: {verdict.reason}"[:50])
        if verdict.cleared:
            self.log(f"safety: {verdict.reason}", "warning")
            self.event("safety_clear", reason=verdict.reason)
            controller.resume()
        return verdict

    def _hold(self, state: QuadState, verdict: Verdict, cycle: int) -> None:
        """The autopilot holds the monitor's point (GUIDED position target); level in GUIDED_NOGPS."""
        if verdict.action == "land":
            self._safety_land = True
            return
        n, e = verdict.hold_ne_m if verdict.hold_ne_m is not None else (0.0, 0.0)
        altitude = self.settings.altitude_m
        if self.settings.mode == "GUIDED":
            self.vehicle.offboard.hold_position(n, e, -altitude, self.estimator.heading_rad)
        else:
            self.send_target(0.0, 0.0, climb_thrust(altitude - state.altitude_m, self.settings), cycle)
        if self.recorder is not None:
            self.recorder.record(
                topics.COMMAND,
                {
                    "t_vehicle_s": self.vehicle.time_s,
                    "cycle": cycle,
                    "kind": "hold_position",
                    "fields": {"north_m": n, "east_m": e, "down_m": -altitude, "reason": verdict.reason},
                },
                self.vehicle.time_s or None,
            )

    def _cycle(self, controller: Controller, state: QuadState, summary: FlightSummary) -> None:
        wall0 = time.perf_counter()
        cycle = self.cycle
        verdict = self._safety(controller, state, summary)
        if verdict.action != "fly":
            self._hold(state, verdict, cycle)
            self._last_status = None
            summary.cycles += 1
            summary.hold_cycles += 1
            self._record_cycle(state, cycle, (time.perf_counter() - wall0) * 1e3, None)
            self.cycle += 1
            return
        (roll, pitch), info = controller.step(state, cycle)
        if not (math.isfinite(roll) and math.isfinite(pitch)):
            roll, pitch = 0.0, 0.0
            info = dict(info or {}, status="fallback", message="non-finite action replaced by level")
        altitude = controller.altitude_m or self.settings.altitude_m
        self.send_target(roll, pitch, climb_thrust(altitude - state.altitude_m, self.settings), cycle)
        compute_ms = (time.perf_counter() - wall0) * 1e3
        summary.cycles += 1
        summary.cycle_ms.append(compute_ms)
        if compute_ms > self.settings.period_s * 1e3:
            summary.deadline_misses += 1
        self._last_status = None if info is None else info.get("status")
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
        self._record_cycle(state, cycle, compute_ms, info)
        self.cycle += 1

    def _record_cycle(self, state: QuadState, cycle: int, compute_ms: float, info: dict | None) -> None:
        """/state every cycle; /planner/cycle when the controller planned."""
        rec = self.recorder
        if rec is None:
            return
        rec.record(
            topics.STATE,
            {
                "t_vehicle_s": state.t_s,
                "cycle": cycle,
                "names": list(state.names),
                "values": state.values,
                "altitude_m": state.altitude_m,
                "climb_mps": state.climb_mps,
                "yaw_rad": state.yaw_rad,
                "heading_rad": self.estimator.heading_rad,
                "mode": self.status.mode_name,
                "armed": self.status.armed,
                "in_air": self.status.in_air(state.altitude_m),
            },
            state.t_s,
        )
        if info is not None:
            rec.record(topics.PLANNER_CYCLE, planner_cycle_record(state.t_s, cycle, compute_ms, info), state.t_s)

    # -- after the flight ---------------------------------------------------------------------
    async def land_and_disarm(self, timeout_s: float = 90.0) -> None:
        """Level, LAND, wait for the vehicle to disarm (it does on touchdown in LAND)."""
        v = self.vehicle
        if not self.status.armed:
            return
        if self.status.guided:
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
        await wait_until(lambda: not self.status.armed, timeout_s, "waiting for the vehicle to land and disarm")
        self.log("landed and disarmed")
