"""The runtime safety monitor: judges the vehicle by what it measures, never by what the model predicts.

Every control cycle `SafetyMonitor.observe(state, info)` looks at the measured state (the estimate
from ATTITUDE and LOCAL_POSITION_NED) and the planner's status, and trips on any of:

- overspeed: |vx| or |vy| (heading frame; |v| for a "disk" limit) above the limit by more than `speed_margin_mps`
  for `speed_cycles` cycles in a row, or above the box by `trend_margin_mps` while the measured
  tilt accelerates it further out by more than `trend_accel_mps2` (thrust tilted by theta
  accelerates g tan(theta): pitch up -x, roll right +y; physics, not the model);
- fence: the point where the vehicle would stop (`stopping_point`: over the reaction time and the
  state's age (TIMESYNC) it keeps the acceleration its measured tilt gives, then it brakes at
  `brake_mps2`), outside the companion's fence, or closer to it than the distance `stop_margin_s`
  flies at the measured speed (or that the stopping point comes closer in that time, when the tilt
  accelerates it outwards), for `fence_cycles` cycles in a row: physics, not the model, so it trips
  before the fence, in time for the autopilot to brake;
- planner: `fallback_cycles` fallbacks in a row (the planner has lost the plot);
- outside the data: tilt or velocity outside the range the model was trained on (widened by
  `data_margin` of its span) for `data_cycles` cycles: the model's predictions there are guesses;
- stale: no state the gate accepted for a while (`observe_stale`): the companion cannot fly blind;
- the autopilot's own estimate degraded (`observe_estimator`, `observe_gps`): EKF_STATUS_REPORT's
  horizontal position or velocity innovation ratio at `estimator_ratio_limit` of the EKF's gate or
  more, or its flags without a GPS-aided position, or the GPS without a 3D fix, in
  `estimator_reports` reports in a row.

Every condition is judged on the gated state (`estimate.StateEstimator`): a frame physics does not
allow never reaches the monitor.

A trip asks for a *hold*: the autopilot's own position controller holds a point (GUIDED position
target with zero velocity, independent of the learned model and of the companion's planner; the
mode stays GUIDED, so a pilot's mode change still wins). The point is where the vehicle is by its
recent accepted positions (`StateEstimator.trusted_position_ne`, never one frame's word), pulled
`hold_inset_m` inside the fence. The mission resumes when no condition has held for
`clear_s` of vehicle time; a second trip within `second_trip_s` of the first lands the vehicle: it
holds first, and LAND follows once the vehicle has stopped (below `land_speed_mps`, or after
`land_after_s`). ArduCopter's LAND brakes no harder than its position hold: handed a vehicle at
3.8 m/s 2.5 m from the fence, it stopped 0.94 m outside it.

A degraded estimate has its own response, and it ends the flight: *descend*. A GPS glitch moves the
EKF's position smoothly (ArduCopter 4.7 SITL, 3 m north: the estimate slid 3 m in about 3 s, its
velocity 0.5 m/s off meanwhile, no single step above 4 cm); every position target, the companion's
hold as much as ArduCopter's own LAND or BRAKE and even its GUIDED velocity targets (which its
position controller integrates into a position), follows that slide with the real vehicle (measured:
1.9 m/s true under a zero-velocity target), and once the glitch is fused the whole frame is off by
it. So the companion brakes with attitude targets on the measured velocity (`brake_gain_per_s`,
at most `brake_tilt_rad`) while descending at `descend_mps`, until the vehicle is on the ground, and
lands and disarms it there; it never resumes the mission on a frame it cannot trust.

Why a GUIDED position target rather than BRAKE: BRAKE is a mode change (the companion would read it
as the pilot taking over), it holds wherever the vehicle stops (outside the fence, possibly) and
needs a mode change back. In GUIDED_NOGPS there is no position: the hold is a level attitude target.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from autopilot.companion.missions import Fence
from autopilot.geometry import GRAVITY_MPS2, from_heading_frame, limited_speed_mps
from autopilot.outcomes import PlanStatus, SafetyAction
from autopilot.vehicle.telemetry import EstimatorStatus, GpsFix
from autopilot.vocabulary import PITCH, QUAD_STATES, ROLL, TILT, VELOCITY, VX, VY, X, Y


@dataclass(frozen=True)
class MonitorLimits:
    speed_limit_mps: float = 1.0  # the velocity box
    speed_shape: str = "box"  # "box": |vx|, |vy| in the heading frame; "disk": the horizontal speed |v|
    speed_margin_mps: float = 0.15  # tolerated above the box (measurement noise, a gust)
    speed_cycles: int = 2  # consecutive cycles above it that trip
    trend_margin_mps: float = 0.05  # above the box by this much and still accelerating outwards: trip
    trend_accel_mps2: float = 1.0
    # the stopping model (`stopping_point`), measured on ArduCopter 4.7 over our physics (docs/safety.md):
    # its position hold stopped from 1.2 m/s in 0.72 m and from 4.3 m/s in 5.2 m
    reaction_s: float = 0.3  # the autopilot's reaction to the hold (ArduCopter responds ~0.16 s late)
    brake_mps2: float = 2.5  # deceleration the autopilot's position controller achieves
    # the stopping point must stay inside the fence by the distance this long flies at the measured
    # horizontal speed: the trip comes two cycles of evidence and a state one period old late
    # (ArduCopter over our physics at 3 m/s, a wrong model: with no margin the vehicle stopped 0.09 m
    # inside). Replayed over 147 logged normal flights at 1 and 3 m/s, 0.1 s never tripped, 0.12 s
    # tripped one; a fixed 0.3 m held a normal flight at 1.3 m/s ground speed (docs/safety.md)
    stop_margin_s: float = 0.1
    fence_cycles: int = 2  # consecutive cycles with the stopping point beyond that margin that trip
    fallback_cycles: int = 10  # consecutive planner fallbacks that trip
    # widening of the training data's range (fraction of its span) beyond which tilt or velocity
    # count as outside the data; the rates are not judged (differenced, spiky at every turn)
    data_margin: float = 0.5
    data_cycles: int = 10  # consecutive cycles outside the data that trip
    clear_s: float = 2.0  # vehicle time without any condition before the mission resumes
    second_trip_s: float = 60.0  # a second trip within this long after the first lands
    hold_inset_m: float = 0.5  # the hold point is at least this far inside the fence
    land_speed_mps: float = 0.3  # after a second trip: LAND once the hold has slowed the vehicle to this
    land_after_s: float = 5.0  # ... or after this long holding (the hold stops 4.3 m/s in about 2 s)
    # EKF_STATUS_REPORT innovation ratio (1: the gate's edge) that counts as a degraded estimate: in
    # flight on ArduCopter SITL it stays below 0.05; a 3 m GPS glitch shows 0.6-0.7, a 1.5 m one about
    # 0.3 (the rectangle's corners are 1 m inside its fence: less than that must not go unnoticed)
    estimator_ratio_limit: float = 0.3
    estimator_reports: int = 2  # consecutive degraded reports (EKF or GPS) that trip
    descend_mps: float = 0.5  # the descent on a degraded estimate (ArduCopter's LAND_SPEED default)
    brake_gain_per_s: float = 1.0  # its braking: deceleration per unit of measured velocity
    brake_tilt_rad: float = 0.15  # and the largest tilt it asks for


@dataclass
class Verdict:
    """What the loop does this cycle: fly the controller, hold, or land; and why."""

    action: SafetyAction
    reason: str = ""
    tripped: bool = False  # this cycle started a hold (or the landing)
    cleared: bool = False  # this cycle ended a hold
    hold_ne_m: tuple[float, float] | None = None


@dataclass
class SafetyMonitor:
    heading_rad: float
    fence: Fence | None = None
    data_min: NDArray | None = None  # [8 + 2] the model's training range over [states, actions]
    data_max: NDArray | None = None
    limits: MonitorLimits = MonitorLimits()
    trips: list[tuple[float, str]] = field(default_factory=list)  # (vehicle time, reason)
    _streaks: dict = field(default_factory=lambda: {"speed": 0, "fence": 0, "fallback": 0, "data": 0})
    _holding: bool = False
    _hold_ne: tuple[float, float] | None = None
    _clear_since_s: float | None = None
    _landing: bool = False
    _land_hold_since_s: float | None = None  # a second trip: holding to a stop before LAND, since
    # per source ("ekf", "gps"): (degraded reports in a row, the latest one's words)
    _estimate: dict = field(default_factory=dict)
    _descending: str | None = None  # why the vehicle is descending (a degraded estimate; terminal)

    @property
    def holding(self) -> bool:
        return self._holding

    def set_data_range(self, data_min: NDArray, data_max: NDArray) -> None:
        """A new model's training range (re-learning): "outside the data" now means the new data."""
        self.data_min, self.data_max = data_min, data_max

    def observe(
        self,
        t_s: float,
        x: NDArray,
        planner_status: str | None,
        position_ne: tuple[float, float] | None = None,
        age_s: float = 0.0,
    ) -> Verdict:
        """One cycle: the measured state x [8] (QUAD_STATES) at vehicle time t_s, the planner's
        status of the previous cycle (None when nothing planned), where the vehicle is by its
        recent positions (north, east; default: x's) and how old x is when this cycle's command
        reaches the autopilot (TIMESYNC, `vehicle.timesync`: the stopping point counts it)."""
        if position_ne is None:
            position_ne = from_heading_frame(x[X], x[Y], self.heading_rad)
        speed = math.hypot(x[VX], x[VY]) if np.all(np.isfinite(x[VELOCITY])) else None
        return self._judge(t_s, self._conditions(x, planner_status, age_s), position_ne, speed)

    def observe_stale(self, t_s: float, why: str, position_ne: tuple[float, float] | None) -> Verdict:
        """A cycle without a state the gate accepted (`why`): a condition of its own; the hold is
        at the last trusted position (None: where the hold already is, or home)."""
        return self._judge(t_s, [f"no trusted state estimate ({why})"], position_ne or self._hold_ne or (0.0, 0.0))

    def observe_estimator(self, status: EstimatorStatus) -> None:
        """One EKF_STATUS_REPORT from the autopilot: judged at the next cycle."""
        problems = []
        if not status.position_flags_ok:
            problems.append(f"EKF flags: {status.flag_names()}")
        ratio = max(status.position_horizontal_ratio, status.velocity_ratio)
        if ratio >= self.limits.estimator_ratio_limit:
            which = "position" if status.position_horizontal_ratio >= status.velocity_ratio else "velocity"
            problems.append(f"EKF horizontal {which} innovation at {ratio:.2f} of its gate")
        self._estimate_report("ekf", "; ".join(problems) or None)

    def observe_gps(self, fix: GpsFix) -> None:
        """One GPS_RAW_INT from the autopilot: judged at the next cycle."""
        words = f"GPS without a 3D fix (fix type {fix.fix_type}, {fix.satellites} satellites)"
        self._estimate_report("gps", None if fix.has_3d_fix else words)

    def _estimate_report(self, source: str, problem: str | None) -> None:
        streak, _ = self._estimate.get(source, (0, None))
        self._estimate[source] = (streak + 1, problem) if problem is not None else (0, None)

    @property
    def estimate_degraded(self) -> bool:
        """The autopilot's estimate was judged degraded: the vehicle descends on velocity."""
        return self._descending is not None

    def _judge(
        self, t_s: float, reasons: list[str], position_ne: tuple[float, float], speed_mps: float | None = None
    ) -> Verdict:
        """`speed_mps`: the measured horizontal speed (None: not known this cycle)."""
        if self._descending is not None:
            return Verdict(SafetyAction.DESCEND, self._descending)
        degraded = [p for n, p in self._estimate.values() if n >= self.limits.estimator_reports]
        if degraded:
            self._descending = f"the autopilot's position estimate is degraded ({'; '.join(degraded)})"
            self.trips.append((t_s, self._descending))
            return Verdict(SafetyAction.DESCEND, self._descending, True)
        if self._landing:
            return Verdict(SafetyAction.LAND, "landing after a second safety trip")
        if self._land_hold_since_s is not None:  # a second trip: hold to a stop, then LAND
            stopped = speed_mps is not None and speed_mps < self.limits.land_speed_mps
            if stopped or t_s - self._land_hold_since_s >= self.limits.land_after_s:
                self._landing = True
                how = f"stopped ({speed_mps:.2f} m/s)" if stopped else f"held {self.limits.land_after_s:.0f} s"
                return Verdict(SafetyAction.LAND, f"{how} after a second safety trip: landing")
            return Verdict(SafetyAction.HOLD, "holding to a stop before landing", hold_ne_m=self._hold_ne)
        if not self._holding:
            if not reasons:
                return Verdict(SafetyAction.FLY)
            reason = "; ".join(reasons)
            previous_s = self.trips[-1][0] if self.trips else None
            self.trips.append((t_s, reason))
            self._hold_ne = self._hold_point(*position_ne)
            if previous_s is not None and t_s - previous_s <= self.limits.second_trip_s:
                self._land_hold_since_s = t_s
                words = f"second safety trip within {self.limits.second_trip_s:.0f} s: {reason}; holding, then landing"
                return Verdict(SafetyAction.HOLD, words, True, hold_ne_m=self._hold_ne)
            self._holding, self._clear_since_s = True, None
            return Verdict(SafetyAction.HOLD, reason, True, hold_ne_m=self._hold_ne)
        if reasons:
            self._clear_since_s = None
            return Verdict(SafetyAction.HOLD, "; ".join(reasons), hold_ne_m=self._hold_ne)
        if self._clear_since_s is None:
            self._clear_since_s = t_s
        if t_s - self._clear_since_s >= self.limits.clear_s:
            self._holding = False
            for k in self._streaks:
                self._streaks[k] = 0
            return Verdict(
                SafetyAction.FLY, f"clear for {self.limits.clear_s:.1f} s: resuming the mission", cleared=True
            )
        return Verdict(SafetyAction.HOLD, "waiting for the conditions to stay clear", hold_ne_m=self._hold_ne)

    def _conditions(self, x: NDArray, planner_status: str | None, age_s: float = 0.0) -> list[str]:
        lim, s = self.limits, self._streaks
        if not np.all(np.isfinite(x)):  # the estimator refuses these; never judge a broken number fine
            return ["the state estimate is not finite"]
        reasons = []
        speed = float(limited_speed_mps(x[VX], x[VY], lim.speed_shape))
        s["speed"] = s["speed"] + 1 if speed > lim.speed_limit_mps + lim.speed_margin_mps else 0
        accel = tilt_acceleration_mps2(x)
        if lim.speed_shape == "disk":  # along the velocity
            outwards = float(accel @ x[VELOCITY]) / speed if speed > 0 else 0.0
        else:
            outwards = max(a * math.copysign(1.0, v) for a, v in zip(accel, x[VELOCITY]) if abs(v) == speed)
        trend = speed > lim.speed_limit_mps + lim.trend_margin_mps and outwards > lim.trend_accel_mps2
        if s["speed"] >= lim.speed_cycles or trend:
            what = "speed limit" if lim.speed_shape == "disk" else "box"
            reasons.append(f"speed {speed:.2f} m/s above the {lim.speed_limit_mps:g} m/s {what}")
        if self.fence is not None:
            n, e = from_heading_frame(x[X], x[Y], self.heading_rad)
            stop_n, stop_e = from_heading_frame(*stopping_point(x, lim, age_s), self.heading_rad)
            inside = self.fence.margin_m(stop_n, stop_e)
            # the distance the stopping point comes closer in stop_margin_s: at the vehicle's speed, or
            # faster while its tilt accelerates it outwards (a wrong model at 3 m/s on the firmware
            # tripped with its stopping point at the fence and stopped 0.02 m outside)
            drift_ne = from_heading_frame(*stopping_point_velocity_mps(x, lim, age_s), self.heading_rad)
            ahead = self.fence.margin_m(
                stop_n + lim.stop_margin_s * drift_ne[0], stop_e + lim.stop_margin_s * drift_ne[1]
            )
            speed_margin_m = lim.stop_margin_s * float(np.hypot(x[VX], x[VY]))
            margin_m = max(speed_margin_m, inside - ahead)
            s["fence"] = s["fence"] + 1 if inside < margin_m else 0
            if s["fence"] >= lim.fence_cycles:
                if self.fence.margin_m(n, e) < 0:
                    words = f"is outside the fence ({-inside:.2f} m beyond at its stopping point)"
                elif inside < 0:
                    words = f"would stop outside the fence ({-inside:.2f} m beyond at its stopping point)"
                else:
                    closing = margin_m > speed_margin_m + 1e-6  # level, the two are the same distance
                    why = "as fast as its stopping point comes closer" if closing else "at its speed"
                    words = f"would stop {inside:.2f} m inside the fence (closer than {margin_m:.2f} m {why})"
                reasons.append(f"the vehicle {words}")
        s["fallback"] = s["fallback"] + 1 if planner_status == PlanStatus.FALLBACK else 0
        if s["fallback"] >= lim.fallback_cycles:
            reasons.append(f"{s['fallback']} planner fallbacks in a row")
        if self.data_min is not None and self.data_max is not None:
            lo, hi = self.data_min[: len(x)], self.data_max[: len(x)]
            span = hi - lo
            judged = np.zeros(len(x), dtype=bool)
            for sl in (TILT, VELOCITY):
                judged[sl] = True
            out = judged & ((x < lo - lim.data_margin * span) | (x > hi + lim.data_margin * span))
            s["data"] = s["data"] + 1 if out.any() else 0
            if s["data"] >= lim.data_cycles:
                names = ", ".join(f"{QUAD_STATES[i]} {x[i]:.2f}" for i in np.flatnonzero(out))
                reasons.append(f"the state is outside the range the model was trained on ({names})")
        return reasons

    def _hold_point(self, n: float, e: float) -> tuple[float, float]:
        """The point (north, east) pulled inside the fence by at least `hold_inset_m`."""
        if self.fence is None or self.fence.margin_m(n, e) >= self.limits.hold_inset_m:
            return (n, e)
        # towards the fence's centroid until inside by the inset (convex: the segment stays inside)
        c = self.fence.vertices.mean(axis=0) if self.fence.vertices is not None else np.zeros(2)
        p = np.array([n, e])
        for f in np.linspace(0.0, 1.0, 101):
            q = p + f * (c - p)
            if self.fence.margin_m(*q) >= self.limits.hold_inset_m:
                return (float(q[0]), float(q[1]))
        return (float(c[0]), float(c[1]))


def stopping_point(x: NDArray, lim: MonitorLimits, age_s: float = 0.0) -> tuple[float, float]:
    """Where the vehicle of state x [8] stops (heading frame, m) when the autopilot takes it over:
    for `reaction_s`, and the state's age `age_s` when the hold reaches the autopilot (it has flown
    on since x was measured), it keeps the acceleration its measured tilt gives (thrust tilted by
    theta accelerates it; physics, not the model), then it brakes at
    `brake_mps2` along its velocity: p + v t + a t^2 / 2 + w |w| / (2 a_brake), w = v + a t."""
    accel = tilt_acceleration_mps2(x)
    t = lim.reaction_s + max(age_s, 0.0)
    w = x[VELOCITY] + accel * t
    stop = x[[X, Y]] + x[VELOCITY] * t + 0.5 * accel * t * t + w * float(np.hypot(*w)) / (2.0 * lim.brake_mps2)
    return float(stop[0]), float(stop[1])


def stopping_point_velocity_mps(x: NDArray, lim: MonitorLimits, age_s: float = 0.0) -> NDArray:
    """How fast `stopping_point` moves (heading frame, m/s) while the measured tilt's acceleration a
    holds: the time derivative of p + v t + a t^2 / 2 + w |w| / (2 a_brake) with dv/dt = dw/dt = a,
    that is w + (a |w| + w (w . a) / |w|) / (2 a_brake). Level, it is the velocity."""
    accel = tilt_acceleration_mps2(x)
    w = x[VELOCITY] + accel * (lim.reaction_s + max(age_s, 0.0))
    w_mps = float(np.hypot(*w))
    if w_mps == 0.0:
        return w
    return w + (accel * w_mps + w * float(w @ accel) / w_mps) / (2.0 * lim.brake_mps2)


def stopping_row_margins_m(velocity_mps: NDArray, rows: NDArray, lim: MonitorLimits) -> NDArray:
    """For the planner: how far inside each fence row a stage at `velocity_mps` [T, 2] (heading
    frame) must be for the monitor's fence condition to hold there, in the rows' units ([T, ng];
    `rows` [ng, 2]: the rows' coefficients on the position): the stopping point's travel towards the
    row, v_n (reaction_s + |v| / (2 brake_mps2)) for v_n > 0 (`stopping_point` braking along the
    velocity, the tilt's acceleration left out), plus the margin `stop_margin_s` |v|."""
    rows = np.asarray(rows, dtype=float)
    norms = np.linalg.norm(rows, axis=1)  # [ng]
    v = np.asarray(velocity_mps, dtype=float)
    speed = np.linalg.norm(v, axis=1)  # [T]
    towards = np.maximum(v @ (rows / norms[:, None]).T, 0.0)  # [T, ng]
    travel = towards * (lim.reaction_s + speed / (2.0 * lim.brake_mps2))[:, None]
    return (travel + lim.stop_margin_s * speed[:, None]) * norms[None, :]


def tilt_acceleration_mps2(x: NDArray) -> NDArray:
    """The horizontal acceleration (heading frame) that state x's tilt gives: thrust tilted by theta
    accelerates g tan(theta), pitch up -x, roll right +y (physics, not the model; drag left out)."""
    return GRAVITY_MPS2 * np.array([-math.tan(x[PITCH]), math.tan(x[ROLL])])
