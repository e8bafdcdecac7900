"""The RL-RCO planner: real-time SQP over a learned model (eq. 8, Algorithm 1), on Clarabel.

Every control cycle:
- on a new objective (a new `Objective` object): the trajectory starts at x_0 for every stage,
  so the first linearization is at x_0 for all time steps (Algorithm 1, line 5), and SQP runs
  up to `max_initial_iterations` towards convergence, within the deadline;
- otherwise: the previous trajectory is shifted one step (line 8) and `num_linearizations`
  SQP iterations run (lines 9-13), stopping early once the step is negligible.
Each iteration linearizes the model around the trajectory, solves the QP (8) for the step and
takes it. When the QP is infeasible (the state crossed a boundary), the constraints of the first
5 % of the horizon are relaxed, then 10 %, ... up to `max_relax_fraction`; beyond that the L1
exact-penalty QP gives a plan that violates the constraints as little as it can. If even that
fails, the fallback plan is the previous actions shifted and clipped, rolled through the model.
The planner never raises from the solver; it raises ValueError only for bad input (NaN state,
NaN model output), and then leaves its own state as it was.
"""

from __future__ import annotations

import math
import time
from collections import deque

import numpy as np
from numpy.typing import NDArray

from autopilot.control.problem import Objective, Plan, PlannerProblem, PlannerSettings
from autopilot.control.rollout import rollout
from autopilot.control.stagewise_qp import StagewiseQp
from autopilot.outcomes import PlanStatus

FALLBACK_RESERVE_MAX = 0.25  # of the deadline: the most a cycle keeps free for its fallback rollout


class SqpPlanner:
    """`plan(state, objective, deadline_s) -> Plan`, warm-started from its previous plan."""

    def __init__(
        self,
        problem: PlannerProblem,
        model,
        settings: PlannerSettings = PlannerSettings(),
        jacobian_pattern: NDArray | None = None,
    ) -> None:
        self.problem, self.model, self.settings = problem, model, settings
        p, q = problem.p, problem.q
        if jacobian_pattern is None:
            pattern_fn = getattr(model, "jacobian_pattern", None)
            jacobian_pattern = pattern_fn() if pattern_fn is not None else np.ones((p, p + q), bool)
        self.jac_mask = np.asarray(jacobian_pattern, dtype=bool)
        self.delays = delays_of(model, problem)
        self.block = max(1, round(settings.relax_fraction * problem.horizon))
        self.max_relax = max(self.block, round(settings.max_relax_fraction * problem.horizon))
        self.stage_steps = settings.stage_steps(problem.horizon)
        if any(n > 1 for n in self.stage_steps[: self.max_relax]):
            raise ValueError(
                f"blocks_after_step must be at least the relaxed stages ({self.max_relax}): "
                "relaxation counts single steps"
            )
        self.qp = StagewiseQp(
            problem, self.jac_mask, settings, self.max_relax, self.delays, stage_steps=self.stage_steps
        )
        self._soft_qp: StagewiseQp | None = None  # the all-stages L1 form, built on first need
        span = np.concatenate([problem.state_upper - problem.state_lower, problem.action_upper - problem.action_lower])
        self._step_scale = np.where(np.isfinite(span) & (span > 0), span, 1.0)
        self.reset()

    def reset(self, horizon: int | None = None) -> None:
        """Forget the previous plan and objective (the horizon is fixed by the problem)."""
        if horizon is not None and horizon != self.problem.horizon:
            raise ValueError(f"this planner was built for horizon {self.problem.horizon}")
        self._X: NDArray | None = None
        self._A: NDArray | None = None
        self._objective: Objective | None = None
        self._resolved: Objective | None = None
        self._relaxed = 0
        self._relax_hold = 0  # cycles left that start with the first block relaxed (see the end of `plan`)
        self._a_prev = np.clip(np.zeros(self.problem.q), self.problem.action_lower, self.problem.action_upper)
        self._iter_s = 0.0  # running estimate of one SQP iteration's time
        self._qp_solve_s = 0.0  # running estimate of one successful QP solve's time
        self._fallback_times_s: deque[float] = deque(maxlen=8)  # the last fallback rollouts' times
        self._lin = None  # the model's linearization at (_X, _A), reused shifted by the next cycle
        self._margins = (None, None)  # this cycle's extra (state, general-row) margins

    def set_model(self, model) -> None:
        """Plan with a new (e.g. re-learned) model from the next cycle on; keeps the warm start."""
        if delays_of(model, self.problem) != self.delays:
            raise ValueError("the new model's delayed states differ from the planner's (its QP is built for them)")
        self.model = model
        self._lin = None

    # -- the cycle -----------------------------------------------------------------------
    def plan(
        self,
        state: NDArray,
        objective: Objective,
        deadline_s: float | None = None,
        disturbance: NDArray | None = None,
        state_margin: NDArray | None = None,
        row_margin: NDArray | None = None,
    ) -> Plan:
        """One cycle of Algorithm 1 from `state` [p].

        `disturbance` [p]: added to every model prediction over the horizon, x_{t+1} = f(x_t, a_t) + d
        (offset-free MPC: the estimated model error, see `control.disturbance`). `state_margin`
        [T, p] and `row_margin` [T, ng] (>= 0) tighten the state bounds of x_1..x_T and the general
        rows of stages 0..T-1 beyond the problem's own margins, for this cycle (uncertainty-aware
        constraints); only bounds change, the QP's pattern stays."""
        t_start = time.perf_counter()
        # the solver's time ends early enough to leave room for a fallback rollout
        t_end = math.inf if deadline_s is None else t_start + deadline_s - self._fallback_reserve_s(deadline_s)
        pr, st, T = self.problem, self.settings, self.problem.horizon
        x0 = np.asarray(state, dtype=float).reshape(-1)
        if x0.shape != (pr.p,):
            raise ValueError(f"state must have {pr.p} entries ({', '.join(pr.state_names)}), got {x0.shape[0]}")
        if not np.isfinite(x0).all():
            bad = [n for n, v in zip(pr.state_names, x0) if not np.isfinite(v)]
            raise ValueError(f"state contains NaN or inf in {bad}; refusing to plan on it")
        d = np.zeros(pr.p) if disturbance is None else np.asarray(disturbance, dtype=float).reshape(-1)
        if d.shape != (pr.p,) or not np.isfinite(d).all():
            raise ValueError(f"disturbance must be {pr.p} finite numbers")
        for qp in (self.qp, self._soft_qp):
            if qp is not None:
                qp.set_margins(state_margin, row_margin)
        self._margins = (state_margin, row_margin)
        new_objective = objective is not self._objective or self._X is None
        resolved = objective.resolved(pr.p, pr.q) if new_objective else self._resolved

        if new_objective:
            X = np.tile(x0, (T + 1, 1))  # Algorithm 1 line 5: linearize at x_0 for all steps
            A = np.tile(self._a_prev, (T, 1))
            relaxed = 0
            budget = st.max_initial_iterations
        else:
            X = np.vstack([x0, self._X[2:], self._X[-1:]])  # line 8: shift one step
            A = np.vstack([self._A[1:], self._A[-1:]])
            relaxed = max(0, self._relaxed - 1)
            budget = st.num_linearizations
        if self._relax_hold > 0:
            relaxed = max(relaxed, self.block)
            self._relax_hold -= 1
        relaxed_at_start = relaxed
        consistent_delays(X, A, self.delays)  # the QP has no rows for them: they hold exactly
        if self.qp.objective is not resolved:  # also undoes an objective whose cycle raised
            self.qp.set_objective(resolved)
        stats = dict(sqp=0, qp_iters=0, qp_solves=0, lin_s=0.0, qp_s=0.0)
        status, message = PlanStatus.OPTIMAL, ""
        soft, step_norm, converged, deadline_hit = False, math.nan, False, False
        defect_norm = math.nan
        any_accepted = False
        slack_stages = last_slack = 0
        lin = (
            self._linearize(X, A, stats)
            if new_objective or self._lin is None
            else self._shifted_linearization(X, A, stats)
        )
        # `lin` holds the model's own f; the QP sees f + d (the disturbance, constant over the horizon)
        if relaxed < self.block and self._leading_stages_violate(X, lin, d):
            relaxed = self.block  # the first stages cannot stay inside: relax them at once
        for _ in range(budget):
            now = time.perf_counter()
            if any_accepted and now + self._iter_s > t_end or now >= t_end:
                deadline_hit = True
                break
            Fx, Fa, f = lin
            result, relaxed, soft_used = self._solve_with_relaxation(
                X, A, Fx, Fa, f + d, relaxed, t_end, stats, resolved
            )
            if result is None or not result.ok:
                deadline_hit = deadline_hit or result.timed_out or time.perf_counter() >= t_end
                message = "no QP solution this iteration" + (f" ({result.status})" if result is not None else "")
                break
            X = X.copy()
            X[1:] += result.dX
            A = A + result.dA
            consistent_delays(X, A, self.delays)  # (they are already, up to rounding)
            # the model's defects f_t - x_{t+1} at the new trajectory tell whether the step landed
            # where the model agrees (then another QP would hardly move: converged)
            f_new = self._predict(X, A, stats)
            any_accepted = True
            stats["sqp"] += 1
            soft = soft_used
            slack_stages, last_slack = result.slack_stages, result.last_slack_stage
            step = np.concatenate([np.abs(result.dX).max(0), np.abs(result.dA).max(0)]) / self._step_scale
            step_norm = float(step.max())
            defect_norm = float((np.abs(f_new + d - X[1:]).max(0) / self._step_scale[: pr.p]).max())
            converged = step_norm < st.step_tol or defect_norm < st.defect_tol
            if converged:
                # keep the Jacobians of this iteration (one small step old) with the exact f: the
                # next cycle reuses them shifted; an inexact Jacobian still converges to f's fixed point
                lin = (lin[0], lin[1], f_new)
            else:
                lin = self._linearize(X, A, stats)
            elapsed = time.perf_counter() - now
            self._iter_s = 0.7 * self._iter_s + 0.3 * elapsed if self._iter_s else elapsed
            if converged:
                break

        if not any_accepted and self._X is None:
            # nothing to fall back on but holding the previous action
            A = np.tile(self._a_prev, (T, 1))
        if not any_accepted:
            A = np.clip(A, pr.action_lower, pr.action_upper)
            t_fb = time.perf_counter()
            X = rollout(self.model, x0, A, d if disturbance is not None else None)
            self._fallback_times_s.append(time.perf_counter() - t_fb)
            status = PlanStatus.FALLBACK
            message = message or "deadline before any SQP iteration"
        elif soft or slack_stages > 0:
            status = PlanStatus.RELAXED  # the plan leaves the hard constraints somewhere (as little as it can)
        A = np.clip(A, pr.action_lower, pr.action_upper)

        # Algorithm 1 line 12: next cycle keeps relaxed only the blocks whose states still
        # leave their bounds (within a cycle relaxation only grows: with the exact penalty a
        # relaxed stage that could stay inside does, and re-detecting infeasibility is costly).
        keep = 0 if soft else min(relaxed, self.block * math.ceil(last_slack / self.block))
        # ... except after this cycle found the first block unable to stay inside (a hard QP primal
        # infeasible, or the leading stages outside): the next `block` cycles start with it relaxed,
        # until the steps that were infeasible have shifted out of it. The plans are the same (exact
        # penalty), but the hard QPs of those cycles were often infeasible by a hair and Clarabel took
        # 22-32 iterations to say so (bench_mpc's companion: iterations p99 36 -> 16, docs/companion_computer.md)
        if relaxed > relaxed_at_start:
            self._relax_hold = self.block
        self._X, self._A, self._relaxed = X, A, keep
        self._lin = lin if any_accepted else None
        self._objective, self._resolved = objective, resolved
        self._a_prev = A[0].copy()
        return Plan(
            states=X,
            actions=A,
            status=status,
            relaxed_stages=int(self.qp.ends[relaxed - 1]) if status == PlanStatus.RELAXED and relaxed else 0,
            violating_stages=slack_stages,
            soft=soft,
            sqp_iterations=stats["sqp"],
            qp_iterations=stats["qp_iters"],
            qp_solves=stats["qp_solves"],
            converged=converged,
            deadline_hit=deadline_hit,
            new_objective=new_objective,
            step_norm=step_norm,
            defect_norm=defect_norm,
            linearize_s=stats["lin_s"],
            qp_s=stats["qp_s"],
            total_s=time.perf_counter() - t_start,
            message=message,
        )

    # -- pieces ----------------------------------------------------------------------------
    def _fallback_reserve_s(self, deadline_s: float) -> float:
        """The time kept free for a fallback rollout: the median of the last few (a rollout the
        computer preempted does not shrink the budget of the cycles after it), at most a quarter of
        the deadline (a reserve beyond that would make every cycle a fallback)."""
        if not self._fallback_times_s:
            return 0.0
        return min(float(np.median(self._fallback_times_s)), FALLBACK_RESERVE_MAX * deadline_s)

    def _predict(self, X: NDArray, A: NDArray, stats: dict) -> NDArray:
        t = time.perf_counter()
        f = self.model.predict(X[:-1], A)
        stats["lin_s"] += time.perf_counter() - t
        if not np.isfinite(f).all():
            raise ValueError("the model's prediction contains NaN or inf; refusing to plan on it")
        return f

    def _linearize(self, X: NDArray, A: NDArray, stats: dict) -> tuple[NDArray, NDArray, NDArray]:
        t = time.perf_counter()
        Fx, Fa, f = self.model.linearize(X[:-1], A)
        stats["lin_s"] += time.perf_counter() - t
        self._check_model_output(Fx, Fa, f)
        return Fx, Fa, f

    def _shifted_linearization(self, X: NDArray, A: NDArray, stats: dict):
        """Linearization at the shifted trajectory: stages 1..T-2 are the previous cycle's stages
        2..T-1 (the same points), so only stage 0 (the new x_0) and stage T-1 are computed."""
        Fx0, Fa0, f0 = self._lin
        T = self.problem.horizon
        t = time.perf_counter()
        idx = np.array([0, T - 1])
        Fx2, Fa2, f2 = self.model.linearize(X[idx], A[idx])
        stats["lin_s"] += time.perf_counter() - t
        Fx = np.concatenate([Fx2[:1], Fx0[2:], Fx2[1:]])
        Fa = np.concatenate([Fa2[:1], Fa0[2:], Fa2[1:]])
        f = np.concatenate([f2[:1], f0[2:], f2[1:]])
        self._check_model_output(Fx, Fa, f)
        return Fx, Fa, f

    def _check_model_output(self, Fx, Fa, f) -> None:
        T, p, q = self.problem.horizon, self.problem.p, self.problem.q
        if Fx.shape != (T, p, p) or Fa.shape != (T, p, q) or f.shape != (T, p):
            raise ValueError(f"model.linearize returned shapes {Fx.shape}, {Fa.shape}, {f.shape}")
        for name, arr in (("F_x", Fx), ("F_a", Fa), ("f", f)):
            if not np.isfinite(arr).all():
                raise ValueError(f"the model's {name} contains NaN or inf; refusing to plan on it")
        outside = np.abs(np.concatenate([Fx, Fa], axis=2)[:, ~self.jac_mask])
        if outside.size and outside.max() > 1e-12:
            raise ValueError("the model's Jacobian has nonzeros outside its declared jacobian_pattern")

    def _solve_with_relaxation(self, X, A, Fx, Fa, f, relaxed, t_end, stats, resolved):
        """Hard QP, relaxing 5 % more of the horizon while infeasible, then the L1 form."""
        while True:
            res = self._timed_solve(self.qp, X, A, Fx, Fa, f, relaxed, t_end, stats)
            if res.ok or res.timed_out:
                return res, relaxed, False
            # infeasible, or a numerical failure (InsufficientProgress, MaxIterations): relaxing and
            # the L1 form rescue most of the latter too; falling back at once lost the cart pole
            # in bench_mpc (104 fallbacks in 500 cycles against 2)
            if time.perf_counter() >= t_end:
                return res, relaxed, False  # out of time: the caller falls back
            if relaxed + self.block > self.max_relax:
                break
            if self.settings.relax_shortcut and time.perf_counter() + 2.0 * self._qp_solve_s > t_end:
                break  # no time to climb block by block: the L1 form answers in one solve
            relaxed += self.block
        T = self.qp.T  # QP stages
        if self._soft_qp is None:
            self._soft_qp = StagewiseQp(
                self.problem, self.jac_mask, self.settings, T, self.delays, stage_steps=self.stage_steps
            )
            self._soft_qp.set_margins(*self._margins)
        if self._soft_qp.objective is not resolved:
            self._soft_qp.set_objective(resolved)
        res = self._timed_solve(self._soft_qp, X, A, Fx, Fa, f, T, t_end, stats)
        return res, T, True

    def _timed_solve(self, qp, X, A, Fx, Fa, f, relaxed, t_end, stats):
        t = time.perf_counter()
        limit = t_end - t if math.isfinite(t_end) else 10.0
        res = qp.solve(X, A, self._a_prev, Fx, Fa, f, relaxed, limit)
        elapsed = time.perf_counter() - t
        stats["qp_s"] += elapsed
        if res.ok:  # running estimate of one QP solve (for the relaxation shortcut)
            self._qp_solve_s = 0.8 * self._qp_solve_s + 0.2 * elapsed if self._qp_solve_s else elapsed
        stats["qp_iters"] += res.iterations
        stats["qp_solves"] += 1
        return res

    def _leading_stages_violate(self, X: NDArray, lin, d: NDArray) -> bool:
        """Whether the first relaxation block, propagated from x_0 under the planned actions with
        the linearization, leaves the (tightened) state bounds: then the QP would be infeasible,
        and detecting that costs a whole interior-point solve, while relaxing a stage that can
        stay inside costs nothing (exact penalty)."""
        Fx, _, f = lin
        tol = self.settings.feasibility_tol
        lb, ub = self.qp.lb_T, self.qp.ub_T  # this cycle's bounds (with any extra margins)
        x = f[0] + d
        cone = self.qp.cone
        for t in range(1, self.block + 1):
            if (x > ub[t - 1] + tol).any() or (x < lb[t - 1] - tol).any():
                return True
            if cone is not None and np.hypot(x[cone[0]], x[cone[1]]) > self.qp.cone_limit_T[t - 1] + tol:
                return True
            if t < self.block:
                x = f[t] + d + Fx[t] @ (x - X[t])
        return False


def delays_of(model, problem: PlannerProblem) -> tuple[tuple[int, int], ...]:
    """The model's delayed states as (state, source) indices into [states, actions], sources first
    (`DynamicsLayout.delays`; none for a model without a layout)."""
    layout = getattr(model, "layout", None)
    pairs = tuple(getattr(layout, "delays", ()))
    if not pairs:
        return ()
    if tuple(layout.state_names) != tuple(problem.state_names):
        raise ValueError(f"the model's states {layout.state_names} are not the problem's {problem.state_names}")
    return tuple((layout.index(j), layout.index(s)) for j, s in pairs)  # the layout lists sources first


def consistent_delays(X: NDArray, A: NDArray, delays) -> None:
    """Set each delayed state of x_1..x_T (in place) to its source one stage earlier."""
    p = X.shape[1]
    for j, s in delays:
        X[1:, j] = A[:, s - p] if s >= p else X[:-1, s]
