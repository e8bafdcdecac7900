"""The safety layer: the monitor's verdict acted on, every cycle. A trip raises the alarm (log,
/mission event, STATUSTEXT to the ground stations) and hands the vehicle to the autopilot's own
position hold (GUIDED; a level attitude target in GUIDED_NOGPS, which has no position); a second
trip holds to a stop, then lands; a degraded estimate of the autopilot's own (its EKF_STATUS_REPORT
and GPS_RAW_INT, fed to the monitor as they arrive, every change of their verdict a /mission
"estimator" event) descends on attitude targets that brake on the measured velocity, to the ground.
The judging itself is the monitor's (`autopilot.companion.monitor`), on what the vehicle measures,
never on the model."""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Awaitable, Callable

from autopilot.companion.altitude import climb_thrust, descent_thrust
from autopilot.companion.commands import Commander
from autopilot.companion.estimate import QuadState, StateEstimator
from autopilot.companion.journal import FlightJournal
from autopilot.companion.monitor import SafetyMonitor, Verdict
from autopilot.companion.settings import FlightSettings
from autopilot.geometry import GRAVITY_MPS2
from autopilot.outcomes import PlanStatus, SafetyAction
from autopilot.vehicle import VehicleError
from autopilot.vehicle.telemetry import EstimatorStatus, GpsFix
from autopilot.vocabulary import VX, VY

log = logging.getLogger(__name__)


class SafetyLayer:
    def __init__(
        self,
        monitor: SafetyMonitor,
        commander: Commander,
        journal: FlightJournal,
        settings: FlightSettings,
        estimator: StateEstimator,
        on_descend: Callable[[str], Awaitable[None]] | None = None,
    ) -> None:
        """`on_descend(reason)`: run once when a degraded estimate starts the descent (the session
        stands the autopilot's fence down)."""
        self.monitor, self.commander, self.journal, self.settings = monitor, commander, journal, settings
        self.estimator, self.on_descend = estimator, on_descend
        self._descend_task: asyncio.Task | None = None
        self._estimate_words: dict[str, str] = {}  # the last journaled verdict on each of the autopilot's reports
        self._landing_announced = False
        telemetry = commander.vehicle.telemetry
        telemetry.watch(EstimatorStatus, self._on_estimator)
        telemetry.watch(GpsFix, self._on_gps)

    def _on_estimator(self, status: EstimatorStatus) -> None:
        self.monitor.observe_estimator(status)
        words = "healthy" if status.position_flags_ok else f"flags: {status.flag_names()}"
        ratio = max(status.position_horizontal_ratio, status.velocity_ratio)
        if ratio >= self.monitor.limits.estimator_ratio_limit:
            words = "innovations high" if words == "healthy" else words + "; innovations high"
        self._note_estimate(
            "ekf",
            words,
            flags=status.flags,
            velocity_ratio=status.velocity_ratio,
            position_horizontal_ratio=status.position_horizontal_ratio,
        )

    def _on_gps(self, fix: GpsFix) -> None:
        self.monitor.observe_gps(fix)
        words = "3D fix" if fix.has_3d_fix else "no 3D fix"
        self._note_estimate("gps", words, fix_type=fix.fix_type, satellites=fix.satellites)

    def _note_estimate(self, source: str, words: str, **fields) -> None:
        """An "estimator" event when a report's verdict changes (the first one included)."""
        if self._estimate_words.get(source) == words:
            return
        first = source not in self._estimate_words
        self._estimate_words[source] = words
        if not first or words not in ("healthy", "3D fix"):
            log.warning("the autopilot's %s: %s", "EKF" if source == "ekf" else "GPS", words)
        self.journal.event("estimator", source=source, verdict=words, **fields)

    def judge(self, state: QuadState, planner_status: PlanStatus | None) -> Verdict:
        """The monitor's verdict on this cycle, with its alarms; the hold point from the vehicle's
        recent accepted positions."""
        where = self.estimator.trusted_position_ne()
        return self._alarms(self.monitor.observe(state.t_s, state.values, planner_status, where, state.age_s))

    def judge_stale(self, t_s: float, why: str) -> Verdict:
        """The verdict on a cycle without a trusted state (`why`), with its alarms."""
        return self._alarms(self.monitor.observe_stale(t_s, why, self.estimator.trusted_position_ne()))

    def _alarms(self, verdict: Verdict) -> Verdict:
        if verdict.tripped:
            what = _RESPONSE_WORDS[verdict.action]
            log.error("SAFETY: %s: %s", verdict.reason, what)
            self.journal.event("safety_trip", reason=verdict.reason, action=verdict.action, hold_ne_m=verdict.hold_ne_m)
            self.commander.vehicle.status_text(f"companion: {what[:12]}: {verdict.reason}"[:50])
        if verdict.tripped and verdict.action == SafetyAction.DESCEND and self.on_descend is not None:
            self._descend_task = asyncio.get_running_loop().create_task(self._run_on_descend(verdict.reason))
        if verdict.cleared:
            log.warning("safety: %s", verdict.reason)
            self.journal.event("safety_clear", reason=verdict.reason)
        if verdict.action == SafetyAction.LAND and not self._landing_announced:  # held to a stop first
            self._landing_announced = True
            log.error("SAFETY: %s", verdict.reason)
            self.journal.event("safety_land", reason=verdict.reason)
        return verdict

    async def _run_on_descend(self, reason: str) -> None:
        try:
            await self.on_descend(reason)
        except (VehicleError, TimeoutError) as e:
            log.error("at the descent: %s", e)

    def act(self, state: QuadState | None, verdict: Verdict, cycle: int) -> None:
        """Carry out a HOLD or a DESCEND (LAND is the session's, FLY the controller's)."""
        if verdict.action == SafetyAction.HOLD:
            self.hold(state, verdict, cycle)
        elif verdict.action == SafetyAction.DESCEND:
            self.descend(state, cycle)

    def descend(self, state: QuadState | None, cycle: int) -> None:
        """Brake on the measured velocity and descend, by attitude targets: every position or velocity
        target of ArduCopter's (GUIDED velocity targets too: AC_PosControl integrates them into a
        position target) follows a drifting estimate with the real vehicle; the EKF's velocity is off
        by less (0.5 m/s while a 3 m glitch was fused). Level without a state."""
        lim = self.monitor.limits
        roll, pitch = (
            (0.0, 0.0) if state is None else brake_attitude(state.values, lim.brake_gain_per_s, lim.brake_tilt_rad)
        )
        self.commander.attitude(roll, pitch, descent_thrust(lim.descend_mps), cycle)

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


def brake_attitude(x, gain_per_s: float, tilt_max_rad: float) -> tuple[float, float]:
    """(roll, pitch) that decelerate the heading-frame velocity of state x at `gain_per_s` (a = -k v;
    thrust tilted by theta accelerates g tan(theta): pitch up -x, roll right +y), within `tilt_max_rad`."""
    ax, ay = -gain_per_s * x[VX], -gain_per_s * x[VY]
    pitch = math.atan(ax / -GRAVITY_MPS2)
    roll = math.atan(ay / GRAVITY_MPS2)
    return (max(-tilt_max_rad, min(tilt_max_rad, roll)), max(-tilt_max_rad, min(tilt_max_rad, pitch)))


_RESPONSE_WORDS = {
    SafetyAction.HOLD: "holding position (the autopilot flies it)",
    SafetyAction.LAND: "landing",
    SafetyAction.DESCEND: "braking and descending (attitude targets)",
}
