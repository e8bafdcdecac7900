"""The safety layer: the monitor's verdict acted on, every cycle. A trip raises the alarm (log,
/mission event, STATUSTEXT to the ground stations) and hands the vehicle to the autopilot's own
position hold (GUIDED; a level attitude target in GUIDED_NOGPS, which has no position); a second
trip lands. The judging itself is the monitor's (`autopilot.companion.monitor`), on what the
vehicle measures, never on the model."""

from __future__ import annotations

import logging

from autopilot.companion.altitude import climb_thrust
from autopilot.companion.commands import Commander
from autopilot.companion.estimate import QuadState, StateEstimator
from autopilot.companion.journal import FlightJournal
from autopilot.companion.monitor import SafetyMonitor, Verdict
from autopilot.companion.settings import FlightSettings
from autopilot.outcomes import PlanStatus, SafetyAction

log = logging.getLogger(__name__)


class SafetyLayer:
    def __init__(
        self,
        monitor: SafetyMonitor,
        commander: Commander,
        journal: FlightJournal,
        settings: FlightSettings,
        estimator: StateEstimator,
    ) -> None:
        self.monitor, self.commander, self.journal, self.settings = monitor, commander, journal, settings
        self.estimator = estimator

    def judge(self, state: QuadState, planner_status: PlanStatus | None) -> Verdict:
        """The monitor's verdict on this cycle, with its alarms; the hold point from the vehicle's
        recent accepted positions."""
        where = self.estimator.trusted_position_ne()
        return self._alarms(self.monitor.observe(state.t_s, state.values, planner_status, where))

    def judge_stale(self, t_s: float, why: str) -> Verdict:
        """The verdict on a cycle without a trusted state (`why`), with its alarms."""
        return self._alarms(self.monitor.observe_stale(t_s, why, self.estimator.trusted_position_ne()))

    def _alarms(self, verdict: Verdict) -> Verdict:
        if verdict.tripped:
            what = "landing" if verdict.action == SafetyAction.LAND else "holding position (the autopilot flies it)"
            log.error("SAFETY: %s: %s", verdict.reason, what)
            self.journal.event("safety_trip", reason=verdict.reason, action=verdict.action, hold_ne_m=verdict.hold_ne_m)
            self.commander.vehicle.status_text(f"companion: {what[:12]}: {verdict.reason}"[:50])
        if verdict.cleared:
            log.warning("safety: %s", verdict.reason)
            self.journal.event("safety_clear", reason=verdict.reason)
        return verdict

    def hold(self, state: QuadState | None, verdict: Verdict, cycle: int) -> None:
        """The autopilot holds the monitor's point (GUIDED position target); level in GUIDED_NOGPS
        (holding the altitude by the state, or asking for none without one)."""
        n, e = verdict.hold_ne_m if verdict.hold_ne_m is not None else (0.0, 0.0)
        altitude = self.settings.altitude_m
        if self.settings.mode == "GUIDED":
            self.commander.hold_position(n, e, altitude, verdict.reason, cycle)
        else:
            thrust = 0.5 if state is None else climb_thrust(altitude - state.altitude_m, self.settings)
            self.commander.attitude(0.0, 0.0, thrust, cycle)
