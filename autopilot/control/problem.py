"""The trajectory optimization problem (1) as data: constraints, objective, settings, plan.

Stages: the plan has states x_0 .. x_T (x_0 is the measured state) and actions a_0 .. a_{T-1};
x_{t+1} = f(x_t, a_t) is the model. The utility of eq. (1) is quadratic,

    U = -sum_{t=1..T} |x_t - x*|^2_W  - sum_{t=0..T-1} (|a_t - a*|^2_R + |a_t - a_{t-1}|^2_S)

with diagonal weights (W_T at the terminal stage) and a_{-1} the action applied last cycle.
Hard constraints (the g <= 0 and h = 0 of eq. 1): per-stage box bounds on states (x_1 .. x_T)
and actions (a_0 .. a_{T-1}), general rows G_x x_t + G_a a_t + g <= 0 and H_x x_t + H_a a_t + h = 0
for t = 0 .. T-1, terminal state bounds tightened by `terminal_margin`, and optionally a norm bound
|(x_i, x_j)| <= limit on two states at every stage (`speed_cone`: a horizontal speed, a
second-order cone), tightened by the margins of its first state.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from autopilot.outcomes import PlanStatus
from autopilot.vocabulary import QUAD_DT_S, StateActionNames


def _vec(values, n: int, name: str, fill: float | None = None) -> NDArray:
    if values is None:
        if fill is None:
            raise ValueError(f"{name} is required")
        return np.full(n, fill)
    arr = np.asarray(values, dtype=float).reshape(-1)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have {n} entries, got {arr.shape[0]}")
    if np.any(np.isnan(arr)):
        raise ValueError(f"{name} contains NaN")
    return arr


@dataclass(frozen=True)
class PlannerProblem(StateActionNames):
    """Layout, horizon and hard constraints; fixed when a planner is built (its QP pattern)."""

    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    horizon: int = 100  # T, stages planned ahead
    dt_s: float = QUAD_DT_S  # model time step, for reporting
    state_lower: NDArray | None = None  # [p], -inf for none
    state_upper: NDArray | None = None  # [p], +inf for none
    action_lower: NDArray | None = None  # [q], -inf for none
    action_upper: NDArray | None = None  # [q], +inf for none
    terminal_margin: NDArray | None = None  # [p] >= 0: x_T bounds tightened by this (the paper's margin)
    stage_margin: NDArray | None = None  # [p] >= 0: every x_t bound tightened by this (model error margin)
    G_x: NDArray | None = None  # [r, p] general inequalities G_x x + G_a a + g <= 0
    G_a: NDArray | None = None  # [r, q]
    g: NDArray | None = None  # [r]
    H_x: NDArray | None = None  # [e, p] general equalities H_x x + H_a a + h = 0
    H_a: NDArray | None = None  # [e, q]
    h: NDArray | None = None  # [e]
    speed_cone: tuple[str, str] | None = None  # two states whose Euclidean norm is bounded on x_1..x_T
    speed_cone_limit: float = np.inf  # that bound (tightened by the stage and terminal margins of the first)

    def __post_init__(self) -> None:
        p, q = len(self.state_names), len(self.action_names)
        if p == 0 or q == 0:
            raise ValueError("a problem needs at least one state and one action")
        if self.horizon < 2:
            raise ValueError(f"horizon must be >= 2, got {self.horizon}")
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("state_lower", _vec(self.state_lower, p, "state_lower", -np.inf))
        set_("state_upper", _vec(self.state_upper, p, "state_upper", np.inf))
        set_("action_lower", _vec(self.action_lower, q, "action_lower", -np.inf))
        set_("action_upper", _vec(self.action_upper, q, "action_upper", np.inf))
        set_("terminal_margin", _vec(self.terminal_margin, p, "terminal_margin", 0.0))
        set_("stage_margin", _vec(self.stage_margin, p, "stage_margin", 0.0))
        if np.any(self.terminal_margin < 0) or np.any(self.stage_margin < 0):
            raise ValueError("margins must be >= 0")
        if self.speed_cone is not None:
            if len(self.speed_cone) != 2 or any(n not in self.state_names for n in self.speed_cone):
                raise ValueError(f"speed_cone names two of the states {self.state_names}, got {self.speed_cone}")
            if not (np.isfinite(self.speed_cone_limit) and self.cone_limit_at(self.horizon) > 0):
                raise ValueError(f"speed_cone_limit must be finite and above its margins, got {self.speed_cone_limit}")
        lo_T, hi_T = self.bounds_at(self.horizon)
        if np.any(self.state_lower > self.state_upper) or np.any(lo_T > hi_T):
            raise ValueError("state bounds (after tightening) are empty")
        if np.any(self.action_lower > self.action_upper):
            raise ValueError("action bounds are empty")
        for M, Ma, v, name in ((self.G_x, self.G_a, self.g, "G"), (self.H_x, self.H_a, self.h, "H")):
            r = 0 if v is None else len(np.asarray(v).reshape(-1))
            Mx = np.zeros((r, p)) if M is None else np.asarray(M, dtype=float).reshape(r, p)
            Mu = np.zeros((r, q)) if Ma is None else np.asarray(Ma, dtype=float).reshape(r, q)
            vv = np.zeros(r) if v is None else np.asarray(v, dtype=float).reshape(r)
            if not (np.all(np.isfinite(Mx)) and np.all(np.isfinite(Mu)) and np.all(np.isfinite(vv))):
                raise ValueError(f"general constraint {name} contains NaN or inf")
            set_(f"{name}_x", Mx)
            set_(f"{name}_a", Mu)
            set_(name.lower(), vv)

    def bounds_at(self, t: int) -> tuple[NDArray, NDArray]:
        """(lower [p], upper [p]) on x_t, tightened by the stage margin and, at t = T, the terminal one."""
        m = self.stage_margin + (self.terminal_margin if t == self.horizon else 0.0)
        return self.state_lower + m, self.state_upper - m

    @property
    def cone_indices(self) -> tuple[int, int] | None:
        """The indices of the speed cone's two states (None: no cone)."""
        return None if self.speed_cone is None else tuple(self.state_names.index(n) for n in self.speed_cone)

    def cone_limit_at(self, t: int) -> float:
        """The cone's bound on x_t, tightened as a bound of its first state is."""
        i = self.state_names.index(self.speed_cone[0])
        return float(
            self.speed_cone_limit - self.stage_margin[i] - (self.terminal_margin[i] if t == self.horizon else 0)
        )

    def state_violation(self, X: NDArray) -> NDArray:
        """Largest violation [len(X)] of the untightened state bounds (and the cone) by each row of X
        [n, p] (0 inside)."""
        over = np.maximum(X - self.state_upper, self.state_lower - X)
        worst = np.nan_to_num(over, nan=np.inf, neginf=0.0).max(axis=1)
        if self.speed_cone is not None:
            i, j = self.cone_indices
            worst = np.maximum(worst, np.nan_to_num(np.hypot(X[:, i], X[:, j]) - self.speed_cone_limit, nan=np.inf))
        return np.maximum(worst, 0.0)


WEIGHT_FIELDS = ("state_weights", "terminal_weights", "action_weights", "rate_weights")


@dataclass(frozen=True)
class Objective:
    """The quadratic utility of eq. (1). Hand the planner a new object to change it (any cycle)."""

    target_state: NDArray  # [p] x*
    state_weights: NDArray  # [p] diagonal of W (0 leaves a state free)
    terminal_weights: NDArray | None = None  # [p] W_T at x_T (default: state_weights)
    target_action: NDArray | None = None  # [q] a* (default 0)
    action_weights: NDArray | None = None  # [q] diagonal of R (default 0)
    rate_weights: NDArray | None = None  # [q] diagonal of S on a_t - a_{t-1} (default 0)

    def resolved(self, p: int, q: int) -> Objective:
        """A copy with defaults filled in and shapes checked (ValueError)."""
        out = Objective(
            target_state=_vec(self.target_state, p, "target_state"),
            state_weights=_vec(self.state_weights, p, "state_weights"),
            terminal_weights=_vec(
                self.terminal_weights if self.terminal_weights is not None else self.state_weights,
                p,
                "terminal_weights",
            ),
            target_action=_vec(self.target_action, q, "target_action", 0.0),
            action_weights=_vec(self.action_weights, q, "action_weights", 0.0),
            rate_weights=_vec(self.rate_weights, q, "rate_weights", 0.0),
        )
        for name in (
            "target_state",
            "state_weights",
            "terminal_weights",
            "target_action",
            "action_weights",
            "rate_weights",
        ):
            v = getattr(out, name)
            if not np.all(np.isfinite(v)):
                raise ValueError(f"objective {name} must be finite")
        for name in WEIGHT_FIELDS:
            if np.any(getattr(out, name) < 0):
                raise ValueError(f"objective {name} must be >= 0")
        return out


@dataclass(frozen=True)
class PlannerSettings:
    """How the SQP planner iterates (Algorithm 1) and how Clarabel solves each QP."""

    num_linearizations: int = 4  # SQP iterations per control cycle (the paper's 4)
    max_initial_iterations: int = 20  # SQP iterations for a new objective ("until convergence")
    step_tol: float = 1e-4  # stop early when max |delta| (scaled by the bounds' span) is below this
    defect_tol: float = 1e-3  # ... or when max |f(x_t, a_t) - x_{t+1}| (same scaling) after a step is
    relax_fraction: float = 0.05  # constraints are relaxed on this fraction of the horizon at a time
    max_relax_fraction: float = 0.1  # beyond this, fall back to the L1 exact-penalty QP
    penalty_weight: float = 1e4  # L1 penalty per unit of constraint violation in the fallback QP
    qp_tol: float = 1e-6  # Clarabel feasibility tolerance (constraints hold to about this)
    qp_gap_tol: float = 1e-4  # Clarabel duality-gap tolerances: a step need not be optimal to 1e-6
    qp_max_iter: int = 50  # Clarabel iterations per QP
    iterative_refinement: bool = False  # Clarabel's iterative refinement (off: faster, enough for SQP)
    feasibility_tol: float = 1e-6  # a state further than this outside a bound counts as a violation
    # when the budget left cannot afford two more QP solves, skip the block-by-block relaxation and
    # solve the L1 form at once (helped the cart pole under a 20 ms budget; the quadrotor, whose
    # L1 form is slower, fell back more often with it: off by default)
    relax_shortcut: bool = False
    # condensed blocks: after this many single-step QP stages, the later steps of the horizon are
    # condensed `block_steps` at a time into one QP stage each (the action's step held over the
    # block, its inner states eliminated: x_{t+n} ~ Phi x_t + Gamma a + r); the plan keeps every
    # step. 0: one QP stage per model step, eq. (8) as written
    blocks_after_step: int = 0
    block_steps: int = 3

    def __post_init__(self) -> None:
        if self.num_linearizations < 1 or self.max_initial_iterations < 1:
            raise ValueError("num_linearizations and max_initial_iterations must be >= 1")
        if self.blocks_after_step < 0 or self.block_steps < 1:
            raise ValueError("need blocks_after_step >= 0 and block_steps >= 1")
        if not 0.0 < self.relax_fraction <= self.max_relax_fraction <= 1.0:
            raise ValueError("need 0 < relax_fraction <= max_relax_fraction <= 1")
        if min(self.qp_tol, self.qp_gap_tol, self.step_tol, self.defect_tol, self.penalty_weight) <= 0:
            raise ValueError("tolerances and penalty_weight must be positive")

    def stage_steps(self, horizon: int) -> tuple[int, ...]:
        """Model steps per QP stage over a horizon of `horizon` steps (all 1 without blocks)."""
        single = horizon if self.blocks_after_step == 0 else min(self.blocks_after_step, horizon)
        full, rest = divmod(horizon - single, self.block_steps)
        return (1,) * single + (self.block_steps,) * full + ((rest,) if rest else ())


@dataclass(frozen=True)
class Plan:
    """What one planning cycle returns. `action` is the one to apply now."""

    states: NDArray  # [T + 1, p] x_0 .. x_T
    actions: NDArray  # [T, q] a_0 .. a_{T-1}
    status: PlanStatus
    relaxed_stages: int = 0  # leading model steps whose state constraints were relaxed (0 when optimal)
    violating_stages: int = 0  # of those, stages whose planned states actually leave the bounds
    soft: bool = False  # the L1 exact-penalty QP produced this plan
    sqp_iterations: int = 0  # SQP iterations accepted this cycle
    qp_iterations: int = 0  # Clarabel iterations this cycle, all QPs included
    qp_solves: int = 0  # QPs solved this cycle (relaxation retries included)
    converged: bool = False  # the last step was negligible
    deadline_hit: bool = False  # stopped because the time budget ran out
    new_objective: bool = False  # this cycle started a new objective (Algorithm 1, line 4)
    step_norm: float = float("nan")  # scaled max |delta| of the last accepted step
    defect_norm: float = float("nan")  # scaled max model defect |f(x_t, a_t) - x_{t+1}| after it
    linearize_s: float = 0.0  # time in the model's linearize and predict
    qp_s: float = 0.0  # time in Clarabel (build of numbers + solve)
    total_s: float = 0.0  # wall time of the whole cycle
    message: str = ""  # why a fallback or relaxation happened
    extra: dict = field(default_factory=dict)

    @property
    def action(self) -> NDArray:
        return self.actions[0]
