"""What the companion's loop asks each cycle: `step(state, cycle) -> ((roll_rad, pitch_rad), report)`.

- `ExcitationPilot` (for `autopilot collect`): smooth random attitude targets inside a safe box,
  like a pilot keeping a drone in a room; the report is None (no planner).
- `WaypointController` (for `autopilot fly`): the learned-GP MPC (Algorithm 1) flying waypoints
  in the heading frame; the report is the planner's cycle (`CycleReport`) for the loop and the log.

- `HoldUntil`: another controller until a future is done (hovering while models are re-learned).

Each is a `Controller` (the protocol below).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from autopilot.companion.estimate import QuadState
from autopilot.companion.missions import Waypoint
from autopilot.companion.monitor import MonitorLimits, stopping_row_margins_m
from autopilot.control.disturbance import DisturbanceEstimator, UncertaintyMargins, uncertainty_margins
from autopilot.control.presets import speed_limit_of, waypoint_objective
from autopilot.control.sqp import SqpPlanner
from autopilot.geometry import to_heading_frame
from autopilot.outcomes import AtEnd, FlightResult, PlanStatus
from autopilot.vocabulary import (
    POSITION,
    QUAD_DT_S,
    QUAD_STATES,
    QUAD_TARGET_HISTORY,
    ROLL_TARGET,
    TILT,
    VELOCITY,
    VX,
    VY,
    X,
    Y,
)


@dataclass(frozen=True)
class CycleReport:
    """What the planner did in one cycle: the loop counts it, the journal logs it (/planner/cycle)."""

    status: PlanStatus
    message: str = ""  # why a fallback or relaxation happened
    level_hover: bool = False  # persistent trouble: the level target was flown instead of the plan
    waypoint_index: int = 0
    relaxed_stages: int = 0
    violating_stages: int = 0
    soft: bool = False
    sqp_iterations: int = 0
    qp_iterations: int = 0
    qp_solves: int = 0
    plan_ms: float = 0.0  # the planner's share of the cycle, wall ms
    qp_ms: float = 0.0
    linearize_ms: float = 0.0
    deadline_hit: bool = False
    states: NDArray | None = None  # [T + 1, p] the plan (the model's states)
    actions: NDArray | None = None  # [T, 2]
    std: NDArray | None = None  # [T, p] the model's latent std along the plan
    disturbance_mps2: list[float] | None = None  # the offset-free correction on vx, vy, as an acceleration
    speed_margin_mps: float = 0.0  # the largest uncertainty tightening of the box
    fence_margin_m: float = 0.0  # ... and of the fence rows


class Controller(Protocol):
    """What the companion's loop asks every control cycle."""

    done: bool  # the loop ends when this turns true
    result: FlightResult  # why it ended: complete or timeout

    @property
    def altitude_m(self) -> float | None:
        """The altitude above home the loop holds now (None: the flight altitude)."""

    def step(self, state: QuadState, cycle: int) -> tuple[tuple[float, float], CycleReport | None]:
        """((roll_target_rad, pitch_target_rad), the planner's report, or None when nothing planned)."""

    def resume(self) -> None:
        """Start over from the current state (after a link loss)."""

    def pop_events(self) -> list[tuple[str, dict]]:
        """Mission events since the last call, (name, fields), for the log."""


RUN_TIMEOUT_S = 30.0  # the longest fast run of the excitation pilot
RETURN_S = 60.0  # the longest flight home after the fast runs


class ExcitationPilot:
    """Attitude targets = an Ornstein-Uhlenbeck process (time constant `tau_s`, stationary std
    about sigma sqrt(tau/2)) plus a pilot's pull back towards the box centre and below
    `max_speed_mps`; clipped to +-`max_tilt_rad`. Done after `duration_s` of vehicle time.

    `field_m` > 0: fast runs instead of the pull to the centre, for a model that must know speed
    (and drag): the pilot flies straight at a random speed of 0.4-1.2 `max_speed_mps` (short of it
    by the drag) to a random point of the square +-`field_m` m around home (heading frame), the
    farthest of three draws, and on to the next one within 1 m of it; after `duration_s` it flies
    home and is done there. The pull to the centre keeps the speed near its start and end, so the
    data would barely reach a fast box otherwise."""

    def __init__(
        self,
        duration_s: float,
        altitude_m: float,
        seed: int = 0,
        period_s: float = QUAD_DT_S,
        max_tilt_rad: float = 0.3,
        max_speed_mps: float = 0.9,
        tau_s: float = 1.0,
        sigma: float = 0.12,
        pull_per_s: float = 0.4,
        field_m: float = 0.0,
        on_step=None,
    ) -> None:
        if duration_s <= 0:
            raise ValueError(f"collection duration must be positive, got {duration_s}")
        self.duration_s, self.altitude_m, self.period_s = duration_s, altitude_m, period_s
        self.max_tilt_rad, self.max_speed_mps, self.tau_s, self.sigma = max_tilt_rad, max_speed_mps, tau_s, sigma
        self.pull_per_s, self.field_m = pull_per_s, field_m
        self.rng = np.random.default_rng(seed)
        self.goal_rng = np.random.default_rng([seed, 1])  # the runs' own draws: the OU sequence stays the seed's
        self.goal: NDArray | None = None  # the run's end point, m (heading frame)
        self.run_speed_mps = 0.0
        self.goal_t_s = 0.0  # vehicle time the run began
        self.ou = np.zeros(2)
        self.t0: float | None = None
        self.done = False
        self.result = FlightResult.COMPLETE
        self.samples = 0
        self.on_step = on_step  # called as on_step(vehicle seconds flown, samples) every cycle (progress)

    def resume(self) -> None:
        self.ou[:] = 0.0

    def pop_events(self) -> list:
        return []

    def step(self, state: QuadState, cycle: int):
        if self.t0 is None:
            self.t0 = state.t_s
        x, flown_s = state.values, state.t_s - self.t0
        returning = self.field_m > 0 and flown_s >= self.duration_s
        if returning:
            # fast runs end anywhere in the field: fly home first (the mission's fence is around home,
            # and a pilot lands where it took off), without the noise; done there and slow, or after RETURN_S
            at_home = np.hypot(*x[POSITION]) < 0.5 and np.hypot(x[VX], x[VY]) < 0.3
            self.done = at_home or flown_s >= self.duration_s + RETURN_S
            self.ou[:] = 0.0
        elif flown_s >= self.duration_s:
            self.done = True
        if not returning:
            dt = self.period_s
            self.ou += -self.ou * dt / self.tau_s + self.sigma * math.sqrt(dt) * self.rng.normal(size=2)
        if self.field_m > 0:
            v_des = self._run_velocity(state.t_s, x[POSITION], home=returning)
        else:
            v_des = np.clip(-self.pull_per_s * x[POSITION], -self.max_speed_mps, self.max_speed_mps)
        # roll right accelerates +y, pitch up accelerates -x
        pilot = np.array([0.25 * (v_des[1] - x[VY]), -0.25 * (v_des[0] - x[VX])])
        a = np.clip(pilot + self.ou, -self.max_tilt_rad, self.max_tilt_rad)
        self.samples += 1
        if self.on_step is not None:
            self.on_step(flown_s, self.samples)
        return (float(a[0]), float(a[1])), None

    def _run_velocity(self, t_s: float, p_m: NDArray, home: bool) -> NDArray:
        """The wanted velocity of a fast run: towards the run's end point at the run's speed (a new
        run within 1 m of it, or after RUN_TIMEOUT_S, should wind keep the vehicle off it); `home`:
        towards home at the top speed."""
        if home:
            self.goal, self.run_speed_mps = np.zeros(2), self.max_speed_mps
        elif self.goal is None or np.hypot(*(self.goal - p_m)) < 1.0 or t_s - self.goal_t_s > RUN_TIMEOUT_S:
            self.goal_t_s = t_s
            draws = self.goal_rng.uniform(-self.field_m, self.field_m, size=(3, 2))
            self.goal = draws[np.argmax(np.hypot(*(draws - p_m).T))]
            self.run_speed_mps = self.goal_rng.uniform(0.4, 1.2) * self.max_speed_mps
        v = self.pull_per_s * (self.goal - p_m)
        return v * min(1.0, self.run_speed_mps / max(float(np.hypot(*v)), 1e-9))


# the waypoint objective's weights (control.presets.waypoint_objective). The damping -w |v|^2 makes
# the plan arrive slower: heavier, the approach crawls into every waypoint; lighter, the corners
# overshoot. Measurements: docs/quadrotor.md, "The approach"
VELOCITY_WEIGHT_S2 = 0.5
# on changes of the attitude targets between steps (rad^-2, against 1 per m^2 of distance). Riding
# the velocity box needs precise tilt, and the learned model is wrong about fast target changes
# (it has no state for the flight controller's rate integrator, motor lag or input shaping): light,
# the plan rides the box with bang-bang targets; this heavy, the targets at constant speed are
# smooth. The price is a slower final approach (the closed loop's bandwidth), which the offset-free
# estimate keeps from stalling short of the waypoint. Measurements: docs/quadrotor.md, "Smooth commands"
RATE_WEIGHT = 1.0e5
# with the target history as state (`quadrotor_layout()`) the model knows what the autopilot is still
# executing, and a weight ten times lighter keeps the targets smooth: the 1 m/s rectangle on both
# vehicles flew its worst leg in 1.11-1.14 times its minimum (1.25-1.34 at 1e5), with half the ripple
# of the 8-state model at this weight (docs/quadrotor.md, "The command lag as state")
RATE_WEIGHT_WITH_HISTORY = 1.0e4
# within NEAR_M of a waypoint the distance weighs NEAR_WEIGHT times more: with the rate weight above,
# the last few centimetres are not worth a target change, and the vehicle would hover at the 10 cm
# tolerance for seconds (one objective switch per waypoint, like reaching it); from 1 m the last
# metre is flown at speed, not crawled (docs/quadrotor.md, "The approach")
NEAR_M = 1.0
NEAR_WEIGHT = 20.0
DISTURBANCE_TIME_CONSTANT_S = 0.25  # the offset-free filter (slower takes up the wind late near waypoints)
DISTURBANCE_BOUND_MPS2 = 1.25  # |d| per axis, as an acceleration (about 7 degrees of tilt)
STOP_MARGIN_CAP_M = 2.0  # the most the fence rows are tightened (uncertainty and stopping together)
SENT_KEPT = 8  # targets kept: the history (2) and the latency compensation (up to 0.2 s: 5)


def trained_state_age_s(model) -> float:
    """How old the states of the model's training data were when their targets arrived (recorded by
    training, `median_state_age_s`); 0 when not recorded (data tables, older logs and models)."""
    training = (getattr(model, "check", None) or {}).get("training") or {}
    age_s = training.get("state_age_s")
    return float(age_s) if isinstance(age_s, int | float) and math.isfinite(age_s) and age_s >= 0 else 0.0


class WaypointController:
    """The learned-GP MPC over waypoints given north/east/down from home (converted to the heading
    frame). A waypoint counts as reached within `tolerance_m`; the next one is the objective in the
    same cycle. After the last: done (`at_end` land) or keep holding it (`hover`). When the planner
    falls back (no QP solved in time) the previous plan, shifted, is flown for up to
    `max_stale_cycles` cycles; beyond that the target is level (hover) until it recovers.
    `set_waypoints()` changes the mission while flying (the next cycle plans for it)."""

    def __init__(
        self,
        planner: SqpPlanner,
        waypoints: list[Waypoint],
        heading_rad: float,
        altitude_m: float,
        at_end: AtEnd = AtEnd.LAND,
        tolerance_m: float = 0.1,
        budget_s: float = 0.03,
        model=None,
        max_stale_cycles: int = 3,
        max_leg_s: float = 120.0,
        velocity_weight: float = VELOCITY_WEIGHT_S2,
        rate_weight: float | None = None,
        near_weight: float = NEAR_WEIGHT,
        offset_free: bool = True,
        margins: UncertaintyMargins | None = UncertaintyMargins(),
        max_compensated_age_s: float = 0.2,
        stop_limits: MonitorLimits | None = MonitorLimits(),
    ) -> None:
        if at_end not in tuple(AtEnd):
            raise ValueError(f"--at-end must be land or hover, got {at_end!r}")
        at_end = AtEnd(at_end)
        self.planner, self.heading_rad, self.default_altitude_m = planner, heading_rad, altitude_m
        self.at_end, self.tolerance_m, self.budget_s = at_end, tolerance_m, budget_s
        self.model = model if model is not None else planner.model
        self.problem = planner.problem
        self.done = False
        self._events: list = []
        self.max_stale_cycles = max_stale_cycles
        self.max_leg_s = max_leg_s  # vehicle seconds to reach a waypoint before the flight is ended
        if rate_weight is None:  # the weight the model's fidelity allows
            rate_weight = RATE_WEIGHT_WITH_HISTORY if self.problem.p > len(QUAD_STATES) else RATE_WEIGHT
        self.velocity_weight, self.rate_weight = velocity_weight, rate_weight
        self.near_weight = near_weight
        self.fallbacks_in_row = 0
        dt = self.problem.dt_s
        self.disturbance = (
            DisturbanceEstimator(self.problem.p, [VX, VY], dt, DISTURBANCE_TIME_CONSTANT_S, DISTURBANCE_BOUND_MPS2 * dt)
            if offset_free
            else None
        )
        self.margins = margins
        self._sigma = None  # the model's latent std along the last plan [T, p] (next cycle's margins)
        # the fence rows kept as far in as the monitor's stopping rule needs at the last plan's
        # velocities (`monitor.stopping_row_margins_m`); None: not
        self.stop_limits = stop_limits
        self._plan_velocity: NDArray | None = None  # [T, 2] the last plan's velocities, one stage on
        history = self.problem.state_names[len(QUAD_STATES) :]
        if history and history != QUAD_TARGET_HISTORY[: len(history)]:
            raise ValueError(f"the model's states after the 8 measured ones are {QUAD_TARGET_HISTORY}, not {history}")
        self.max_compensated_age_s = max_compensated_age_s  # latency compensation (`compensated`); 0: off
        self._trained_age_s = trained_state_age_s(self.model)
        self._sent_actions: deque[NDArray] = deque(maxlen=SENT_KEPT)  # the targets sent, the latest first
        self.set_waypoints(waypoints)

    def set_waypoints(self, waypoints: list[Waypoint]) -> None:
        """A new mission from its first waypoint (the Python API; also DO_REPOSITION / uploads)."""
        if not waypoints:
            raise ValueError("a mission needs at least one waypoint")
        self.waypoints = list(waypoints)
        self.targets = [to_heading_frame(w.north_m, w.east_m, self.heading_rad) for w in self.waypoints]
        p = self.problem.p
        self.objectives = [
            waypoint_objective(x, y, self.velocity_weight, self.rate_weight, num_states=p) for x, y in self.targets
        ]
        self.near_objectives = [
            waypoint_objective(x, y, self.velocity_weight, self.rate_weight, self.near_weight, num_states=p)
            for x, y in self.targets
        ]
        self.index = 0
        self._near_index: int | None = None  # the waypoint whose near objective is flown
        self.finished = False
        self.done = False
        self.result = FlightResult.COMPLETE
        self._leg_start_s: float | None = None  # vehicle time the current leg began
        speed_limit_mps, speed_shape = speed_limit_of(self.problem)
        self._events.append(
            (
                "mission",
                {
                    "waypoints": [[w.north_m, w.east_m, w.down_m] for w in self.waypoints],
                    "waypoint_index": 0,
                    "heading_rad": self.heading_rad,
                    "speed_limit_mps": speed_limit_mps,
                    "speed_shape": speed_shape,
                    "tilt_limit_rad": float(self.problem.action_upper[ROLL_TARGET]),
                    "north_m": self.waypoints[0].north_m,
                    "east_m": self.waypoints[0].east_m,
                },
            )
        )

    @property
    def altitude_m(self) -> float:
        w = self.waypoints[self.index]
        return self.default_altitude_m if w.down_m is None else -w.down_m

    def resume(self) -> None:
        """Start over: the vehicle was flown by something else (a hold, a link loss)."""
        self.planner.reset()
        self.reset_estimates()
        self._sent_actions.clear()  # its targets were not ours

    def _sent_before(self, skip: int, count: int, x: NDArray) -> list[NDArray]:
        """The targets sent `skip` periods ago and before, `count` of them, the latest first; after a
        start or a hold the measured attitude stands in for those not sent (the autopilot held it)."""
        sent = list(self._sent_actions)[skip : skip + count]
        return sent + [x[TILT]] * (count - len(sent))

    def model_state(self, x: NDArray, skip: int = 0) -> NDArray:
        """The model's state for the measured state x [8]: x and the targets sent in the periods before
        it (QUAD_TARGET_HISTORY; `skip`: the state is that many periods older than the latest target).
        A state of the model's size is taken as it is."""
        extra = self.problem.p - len(x)
        if extra <= 0:
            return x
        return np.concatenate([x, *self._sent_before(skip, 2, x)])[: self.problem.p]

    def compensated_steps(self, age_s: float) -> float:
        """The periods to predict a state forward that is `age_s` old when its target arrives: the
        age beyond the one the model's data had (it learned that latency), at most
        `max_compensated_age_s`."""
        return min(max(age_s - self._trained_age_s, 0.0), self.max_compensated_age_s) / self.problem.dt_s

    def compensated(self, x: NDArray, age_s: float, d: NDArray | None = None) -> NDArray:
        """Latency compensation (issue 28): the state x [8], `age_s` old when this cycle's target
        reaches the autopilot, predicted forward to that moment with the model (and the offset-free
        correction d) through the targets sent since x was measured, which the autopilot is
        executing meanwhile (`compensated_steps` periods; a fraction is interpolated). Returns the
        model's state at the target's arrival (its history: the latest targets)."""
        steps = self.compensated_steps(age_s)
        behind = math.ceil(steps - 1e-9)  # the targets sent after x's time
        z = self.model_state(x, skip=behind)
        if behind == 0:
            return z
        acting = self._sent_before(0, behind, x)[::-1]  # the oldest first
        for j, u in enumerate(acting):
            nxt = self.model.predict(z[None, :], u[None, :])[0] + (0.0 if d is None else d)
            fraction = min(steps - j, 1.0)
            z = nxt if fraction >= 1.0 else z + fraction * (nxt - z)
        return np.concatenate([z[: len(x)], self.model_state(x)[len(x) :]])  # the history: the latest targets

    def set_model(self, model) -> None:
        """Fly a new (re-learned) model from the next cycle; its errors are not the old one's."""
        self.planner.set_model(model)
        self.model = model
        self._trained_age_s = trained_state_age_s(model)
        self.reset_estimates()

    def reset_estimates(self) -> None:
        """Forget the disturbance and uncertainty estimates (also when the model changes)."""
        if self.disturbance is not None:
            self.disturbance.reset()
        self._sigma = None
        self._plan_velocity = None

    def pop_events(self) -> list:
        events, self._events = self._events, []
        return events

    def step(self, state: QuadState, cycle: int):
        measured = state.values
        steps = self.compensated_steps(state.age_s)
        behind = round(steps)  # the periods between x's time and the latest target's, by the nearest
        # the offset-free error compares like with like: x with the model's step from the last measured state
        z0 = self.model_state(measured, skip=behind)
        d = self.disturbance.update(z0) if self.disturbance is not None else None
        x = self.compensated(measured, state.age_s, d)  # (no age beyond the data's: x's model state)
        if self._leg_start_s is None:
            self._leg_start_s = state.t_s
        if not self.finished and state.t_s - self._leg_start_s > self.max_leg_s:
            self._events.append(("waypoint_timeout", {"waypoint_index": self.index}))
            self.result, self.done = FlightResult.TIMEOUT, True  # never circle forever: land
        tx, ty = self.targets[self.index]
        if not self.finished and math.hypot(x[X] - tx, x[Y] - ty) < self.tolerance_m:
            w = self.waypoints[self.index]
            self._events.append(
                ("waypoint_reached", {"waypoint_index": self.index, "north_m": w.north_m, "east_m": w.east_m})
            )
            self._leg_start_s = state.t_s
            if self.index + 1 < len(self.waypoints):
                self.index += 1
                n = self.waypoints[self.index]
                self._events.append(
                    ("next_waypoint", {"waypoint_index": self.index, "north_m": n.north_m, "east_m": n.east_m})
                )
            else:
                self.finished = True
                self._events.append(("mission_complete", {"waypoint_index": self.index}))
                self.done = self.at_end == AtEnd.LAND
        state_margin = row_margin = None
        if self.margins is not None and self._sigma is not None:
            pr = self.problem
            rows = pr.G_x[:, POSITION] if len(pr.g) else None
            state_margin, row_margin = uncertainty_margins(self._sigma, VELOCITY, pr.dt_s, rows, self.margins)
        if self.stop_limits is not None and self._plan_velocity is not None and len(self.problem.g):
            stop = stopping_row_margins_m(self._plan_velocity, self.problem.G_x[:, POSITION], self.stop_limits)
            row_margin = np.minimum(stop if row_margin is None else row_margin + stop, STOP_MARGIN_CAP_M)
        tx, ty = self.targets[self.index]
        if math.hypot(x[X] - tx, x[Y] - ty) < NEAR_M:
            self._near_index = self.index  # stays near until the next waypoint (no switching back and forth)
        near = self._near_index == self.index
        try:
            plan = self.planner.plan(
                x,
                (self.near_objectives if near else self.objectives)[self.index],
                deadline_s=self.budget_s,
                disturbance=d,
                state_margin=state_margin,
                row_margin=row_margin,
            )
        except ValueError as e:  # a non-finite model output: never fly on it
            self.reset_estimates()
            return (0.0, 0.0), CycleReport(PlanStatus.FALLBACK, f"planner refused: {e}")
        pr = self.problem
        a = plan.action
        # a fallback plan is the previous plan shifted: fine for a few cycles (the planner only ran
        # out of time once); persistent trouble -> the level hover target
        self.fallbacks_in_row = self.fallbacks_in_row + 1 if plan.status == PlanStatus.FALLBACK else 0
        ok = self.fallbacks_in_row <= self.max_stale_cycles and np.isfinite(a).all()
        action = np.clip(a, pr.action_lower, pr.action_upper) if ok else np.zeros(2)
        message = plan.message
        if plan.status == PlanStatus.FALLBACK:
            message += "; flying the previous plan" if ok else "; level hover target"
        std = None
        if hasattr(self.model, "std"):
            std = self.model.std(plan.states[:-1], plan.actions, include_noise=False)
            self._sigma = np.vstack([std[1:], std[-1:]])  # next cycle's plan starts one step later
        if plan.status != PlanStatus.FALLBACK:
            self._plan_velocity = plan.states[1:, VELOCITY].copy()  # stage t of the next plan ~ t + 1 of this
        if self.disturbance is not None:  # x's next period flies the target then acting
            u = action if behind == 0 else self._sent_before(behind - 1, 1, measured)[0]
            self.disturbance.predicted(self.model.predict(z0[None, :], u[None, :])[0])
        self._sent_actions.appendleft(np.asarray(action, dtype=float).copy())
        report = CycleReport(
            status=plan.status,
            message=message,
            level_hover=not ok,
            waypoint_index=self.index,
            relaxed_stages=plan.relaxed_stages,
            violating_stages=plan.violating_stages,
            soft=plan.soft,
            sqp_iterations=plan.sqp_iterations,
            qp_iterations=plan.qp_iterations,
            qp_solves=plan.qp_solves,
            plan_ms=plan.total_s * 1e3,
            qp_ms=plan.qp_s * 1e3,
            linearize_ms=plan.linearize_s * 1e3,
            deadline_hit=plan.deadline_hit,
            states=plan.states.copy(),
            actions=plan.actions.copy(),
            std=std,
            disturbance_mps2=None if d is None else [float(d[VX]) / pr.dt_s, float(d[VY]) / pr.dt_s],
            speed_margin_mps=0.0 if state_margin is None else float(state_margin[:, VELOCITY].max()),
            fence_margin_m=0.0 if row_margin is None else float(row_margin.max()),
        )
        return (float(action[0]), float(action[1])), report


class HoldUntil:
    """Runs a controller until a future is done (e.g. hovering while models are re-learned)."""

    def __init__(self, controller: Controller, future) -> None:
        self.controller, self.future = controller, future
        self.result = FlightResult.COMPLETE

    @property
    def done(self) -> bool:
        return self.future.done()

    @property
    def altitude_m(self) -> float | None:
        return self.controller.altitude_m

    def step(self, state, cycle):
        return self.controller.step(state, cycle)

    def resume(self) -> None:
        self.controller.resume()

    def pop_events(self) -> list:
        return self.controller.pop_events()
