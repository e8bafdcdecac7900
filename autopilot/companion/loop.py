"""The control loop: the state estimate in, a controller every 0.04 s of vehicle time, attitude
targets out (SET_ATTITUDE_TARGET), every cycle to the journal.

    loop = ControlLoop(vehicle, settings, journal, estimator, commander, safety, stop)
    summary = await loop.run(controller)     # one phase of a flight: until the controller is done

The loop is clocked on the vehicle's timestamps (`CycleClock`, LOCAL_POSITION_NED time_boot_ms),
never the wall clock, so it flies the same in real time, at a speedup and in lockstep. Every cycle
it asks the safety layer for its verdict, then the controller for roll and pitch targets, adds the
altitude loop's thrust and sends one SET_ATTITUDE_TARGET. It stops commanding at once when the mode
leaves GUIDED / GUIDED_NOGPS (a pilot took over: it never fights the pilot), when the vehicle
disarms, and while the link is lost (the vehicle's GUID_TIMEOUT levels it); it resumes from the
current state when the link returns in a guided mode. Compute longer than the period (wall time)
is a deadline miss.

Without a state the gate accepted (stale: samples keep being refused), every period of vehicle
time is a cycle of its own: the safety layer holds (a level target when there is none), never a
target from a broken number. A jump the gate took as the vehicle's own reset restarts the planner
from the new state. An exception in the companion's own watchers of telemetry is a bug: the
flight ends (FAULT) and the companion lands.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import math
import time

from autopilot.companion.altitude import climb_thrust
from autopilot.companion.commands import Commander
from autopilot.companion.controllers import Controller, CycleReport
from autopilot.companion.estimate import QuadState, StateEstimator
from autopilot.companion.journal import FlightJournal
from autopilot.companion.safety import SafetyLayer
from autopilot.companion.settings import FlightSettings, FlightSummary
from autopilot.outcomes import FlightResult, PlanStatus, SafetyAction
from autopilot.vehicle import LocalPosition, Vehicle

log = logging.getLogger(__name__)


class CycleClock:
    """When a control cycle is due, on the vehicle's clock: every `period_s` of telemetry time,
    within `tol_s`; telemetry that comes late skips to now (the skipped cycles are counted)."""

    def __init__(self, period_s: float, tol_s: float) -> None:
        self.period_s, self.tol_s = period_s, tol_s
        self._next_s: float | None = None

    def restart(self) -> None:
        """The next sample starts the count again (after the link returns)."""
        self._next_s = None

    def due(self, t_s: float) -> tuple[bool, int]:
        """(a cycle runs at this sample, cycles skipped because telemetry came late)."""
        if self._next_s is None:
            self._next_s = t_s
        if t_s < self._next_s - self.tol_s:
            return False, 0
        skipped = 0
        if t_s > self._next_s + self.period_s + self.tol_s:
            skipped = int((t_s - self._next_s) / self.period_s)
            self._next_s = t_s
        self._next_s += self.period_s
        return True, skipped


class ControlLoop:
    def __init__(
        self,
        vehicle: Vehicle,
        settings: FlightSettings,
        journal: FlightJournal,
        estimator: StateEstimator,
        commander: Commander,
        safety: SafetyLayer | None,
        stop: asyncio.Event,
    ) -> None:
        self.vehicle, self.settings, self.journal, self.estimator = vehicle, settings, journal, estimator
        self.commander, self.safety, self.stop = commander, safety, stop
        self.cycle = 0  # control cycles since start, all phases
        self._last_status: PlanStatus | None = None  # the planner's status in the previous cycle
        self._new_position = asyncio.Event()
        self._watcher_errors = vehicle.watcher_errors  # before the loop: bugs found since end the flight
        self._stale_cycle_s: float | None = None  # vehicle time of the last cycle without a state
        vehicle.telemetry.watch(LocalPosition, lambda _sample: self._new_position.set())

    async def run(self, controller: Controller) -> FlightSummary:
        """Run the loop until the controller is done, a stop is requested, the pilot takes over, the
        vehicle disarms, the link is lost for good or the safety layer lands."""
        summary = FlightSummary()
        clock = CycleClock(self.settings.period_s, 0.6 / self.settings.telemetry_rate_hz)
        link_lost = False
        self.commander.forget()
        self.vehicle.state_age.reset()  # the ages this phase's targets meet (the last phase's ran other paths)
        while (result := self._ended(controller)) is None:
            try:
                await asyncio.wait_for(self._new_position.wait(), timeout=self.settings.resend_s)
            except TimeoutError:
                if not link_lost and self.vehicle.status.guided and self.commander.resend():
                    summary.resends += 1
            self._new_position.clear()
            if self.vehicle.message_age_s > self.settings.link_timeout_s:
                if self.vehicle.message_age_s > self.settings.link_lost_abort_s:
                    log.error(
                        "no link for %.0f s: giving up (the vehicle's failsafe has it)", self.vehicle.message_age_s
                    )
                    result = FlightResult.LINK_LOST
                    break
                if not link_lost:
                    link_lost = True
                    summary.link_losses += 1
                    log.error("link lost (nothing heard for %.1f s): stopped commanding", self.vehicle.message_age_s)
                    self.journal.event("link_lost")
                continue
            if link_lost:
                link_lost = False
                clock.restart()
                log.warning("link back, vehicle in %s: resuming from the current state", self.vehicle.status.mode_name)
                self.journal.event("link_back")
                self.vehicle.state_age.reset()
                controller.resume()
            if (result := self._vehicle_took_over() or self._bug()) is not None:
                break
            self.vehicle.streams.check(self.vehicle.time_s)  # with or without a state: a late stream is asked for
            state = self.estimator.estimate()
            if state is None:
                if (result := self._stale(controller, summary)) is not None:
                    break
                continue
            self._stale_cycle_s = None
            if self.estimator.take_reset():
                log.warning("the state was reset by the vehicle (an EKF reset): planning again from the new state")
                self.journal.event("state_reset", resets=self.estimator.resets)
                summary.state_resets += 1
                controller.resume()
                clock.restart()
            due, skipped = clock.due(state.t_s)
            summary.late_cycles += skipped
            if due and (result := self._cycle(controller, state, summary)) is not None:
                break
        summary.result = result
        return summary

    def _ended(self, controller: Controller) -> FlightResult | None:
        if self.stop.is_set():
            return FlightResult.STOPPED
        if controller.done:
            return controller.result
        return None

    def _vehicle_took_over(self) -> FlightResult | None:
        status = self.vehicle.status
        if not status.guided:
            log.warning("mode changed to %s: stopped commanding (the pilot has control)", status.mode_name)
            self.journal.event("pilot_override", mode=status.mode_name)
            return FlightResult.PILOT
        if not status.armed:
            log.warning("the vehicle disarmed: stopped commanding")
            return FlightResult.DISARMED
        return None

    def _bug(self) -> FlightResult | None:
        """An exception in the companion's own watchers: a bug; the flight ends (and lands)."""
        if self.vehicle.watcher_errors == self._watcher_errors:
            return None
        log.error("a bug in the companion (%s): ending the flight", self.vehicle.telemetry.last_watcher_error)
        self.journal.event("fault", error=self.vehicle.telemetry.last_watcher_error)
        return FlightResult.FAULT

    def _stale(self, controller: Controller, summary: FlightSummary) -> FlightResult | None:
        """Once a period of vehicle time while the state is stale (after the first state of this
        phase): the safety layer's hold, or a level target without one."""
        t_s, last = self.vehicle.time_s, self.estimator.position
        if last is None or (self._stale_cycle_s is not None and t_s - self._stale_cycle_s < self.settings.period_s):
            return None
        self._stale_cycle_s = t_s
        cycle, self.cycle = self.cycle, self.cycle + 1
        summary.cycles += 1
        summary.stale_cycles += 1
        why = f"{sum(self.estimator.refused.values())} samples refused, the last accepted {t_s - last.t_s:.2f} s ago"
        if self.safety is None:
            self.commander.attitude(0.0, 0.0, 0.5, cycle)  # level, holding the altitude
            return None
        verdict = self.safety.judge_stale(t_s, why)
        summary.safety_trips += verdict.tripped
        self._last_status = None
        if (result := self._safety_ends(verdict, None)) is not None:
            return result
        self.safety.act(None, verdict, cycle)
        summary.hold_cycles += 1
        return None

    def _safety_ends(self, verdict, state: QuadState | None) -> FlightResult | None:
        """The flight ends here: the safety layer lands, or its descent has reached the ground."""
        if verdict.action == SafetyAction.LAND:
            return FlightResult.SAFETY
        if verdict.action == SafetyAction.DESCEND and self.vehicle.status.on_ground(
            None if state is None else state.altitude_m
        ):
            log.warning("on the ground after the descent: landing and disarming")
            return FlightResult.SAFETY
        return None

    def _cycle(self, controller: Controller, state: QuadState, summary: FlightSummary) -> FlightResult | None:
        """One control cycle; a result when the flight ends here (the safety layer lands)."""
        wall0 = time.perf_counter()
        cycle, self.cycle = self.cycle, self.cycle + 1
        summary.cycles += 1
        if (age_s := self.vehicle.state_age.age_s) is not None:
            state = dataclasses.replace(state, age_s=age_s)  # the controller predicts it forward
        verdict = self.safety.judge(state, self._last_status) if self.safety is not None else None
        if verdict is not None:
            summary.safety_trips += verdict.tripped
            if verdict.cleared:
                controller.resume()
            if verdict.action != SafetyAction.FLY:
                ended = self._safety_ends(verdict, state)
                if ended is None:
                    self.safety.act(state, verdict, cycle)
                self._last_status = None
                summary.hold_cycles += 1
                self.journal.cycle(state, cycle, (time.perf_counter() - wall0) * 1e3, None, **self._status(state))
                return ended
        (roll, pitch), report = controller.step(state, cycle)
        if not (math.isfinite(roll) and math.isfinite(pitch)):
            roll, pitch = 0.0, 0.0
            message = "non-finite action replaced by level"
            report = dataclasses.replace(
                report or CycleReport(PlanStatus.FALLBACK), status=PlanStatus.FALLBACK, message=message
            )
        altitude = controller.altitude_m or self.settings.altitude_m
        self.vehicle.state_age.probe(state.t_s)  # just before the target, on its way: its state's age
        self.commander.attitude(roll, pitch, climb_thrust(altitude - state.altitude_m, self.settings), cycle)
        compute_ms = (time.perf_counter() - wall0) * 1e3
        summary.cycle_ms.append(compute_ms)
        summary.deadline_misses += compute_ms > self.settings.period_s * 1e3
        self._last_status = None if report is None else report.status
        if report is not None:
            summary.fallbacks += report.status == PlanStatus.FALLBACK
            summary.relaxations += report.status == PlanStatus.RELAXED
            if report.level_hover:
                log.error("planner trouble (%s)", report.message)
        for name, fields in controller.pop_events():
            if name == "waypoint_reached":
                summary.waypoints_reached.append((fields["waypoint_index"], state.t_s))
                log.info("waypoint %d reached at t = %.2f s", fields["waypoint_index"] + 1, state.t_s)
            self.journal.event(name, **fields)
        self.journal.cycle(state, cycle, compute_ms, report, **self._status(state))
        return None

    def _status(self, state: QuadState) -> dict:
        status = self.vehicle.status
        return {
            "heading_rad": self.estimator.heading_rad,
            "mode": status.mode_name,
            "armed": status.armed,
            "in_air": status.in_air(state.altitude_m),
        }
