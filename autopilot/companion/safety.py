"""The safety layer: the monitor's verdict acted on, every cycle. A trip raises the alarm (log,
/mission event, STATUSTEXT to the ground stations) and hands the vehicle to the autopilot's own
position hold (GUIDED; a level attitude target in GUIDED_NOGPS, which has no position); a second
trip lands. The judging itself is the monitor's (`autopilot.companion.monitor`), on what the
vehicle measures, never on the model."""

from __future__ import annotations

import logging

from autopilot.companion.altitude import climb_thrust
from autopilot.companion.commands import Commander
from autopilot.companion.estimate import QuadState
from autopilot.companion.journal import FlightJournal
from autopilot.companion.monitor import SafetyMonitor, Verdict
from autopilot.companion.settings import FlightSettings
from autopilot.outcomes import PlanStatus, SafetyAction

log = logging.getLogger(__name__)


class SafetyLayer:
    def __init__(
        self, monitor: SafetyMonitor, commander: Commander, journal: FlightJournal, settings: FlightSettings
    ) -> None:
        self.monitor, self.commander, self.journal, self.settings = monitor, commander, journal, settings

    def judge(self, state: QuadState, planner_status: PlanStatus | None) -> Verdict:
        """The monitor's verdict on this cycle, with its alarms."""
        verdict = self.monitor.observe(state.t_s, state.values, planner_status)
        if verdict.tripped:
            what = "landing" if verdict.action == SafetyAction.LAND else "holding position (the autopilot flies it)"
            log.error("SAFETY: %s: %s", verdict.reason, what)
            self.journal.event("safety_trip", reason=verdict.reason, action=verdict.action, hold_ne_m=verdict.hold_ne_m)
            self.commander.vehicle.status_text(f"companion: {what[:12]}: {verdict.reason}"[:50])
        if verdict.cleared:
            log.warning("safety: %s", verdict.reason)
            self.journal.event("safety_clear", reason=verdict.reason)
        return verdict

    def hold(self, state: QuadState, verdict: Verdict, cycle: int) -> None:
        """The autopilot holds the monitor's point (GUIDED position target); level in GUIDED_NOGPS."""
        n, e = verdict.hold_ne_m if verdict.hold_ne_m is not None else (0.0, 0.0)
        altitude = self.settings.altitude_m
        if self.settings.mode == "GUIDED":
            self.commander.hold_position(n, e, altitude, verdict.reason, cycle)
        else:
            self.commander.attitude(0.0, 0.0, climb_thrust(altitude - state.altitude_m, self.settings), cycle)
