"""The delta-form QP of eq. (8) with a sparsity pattern built once, solved by Clarabel.

Variables z = [da_0, dx_1, da_1, dx_2, ..., da_{T-1}, dx_T, slacks], the
step from the current trajectory (xbar, abar). Clarabel solves min 1/2 z'Pz + c'z subject to
A z + s = b, s in {0}^(eq) x R+^(ineq). Rows:

  dynamics   dx_{t+1} - F_x,t dx_t - F_a,t da_t = f_t - xbar_{t+1}        (t = 0..T-1, dx_0 = 0)
  equalities H_x dx_t + H_a da_t = -(h + H_x xbar_t + H_a abar_t)
  states     +-dx_t <= (ub_t - xbar_t) or (xbar_t - lb_t), finite bounds only  (t = 1..T)
  general    G_x dx_t + G_a da_t <= -(g + G_x xbar_t + G_a abar_t)
  (`set_margins` tightens the state and general rows per stage: only b changes, not the pattern)
  actions    +-da_t <= (ub - abar_t) or (abar_t - lb)

  cone       (limit_t + sigma_t, xbar_t[i] + dx_t[i], xbar_t[j] + dx_t[j]) in the second-order cone
             (t = 1..T, only with the problem's `speed_cone`: |(x_i, x_j)| <= limit_t; after every
             other row, as Clarabel orders its cones)

Relaxation (the paper's, 5 % of the horizon at a time from the first stages) makes the state
and general rows of stages 1..k soft: each (stage, state) and (stage, general row) has a slack
sigma >= 0 with an exact L1 penalty, x <= ub + sigma, -x <= -lb + sigma, costing
penalty * sigma. A relaxed stage may leave its bounds only as far as it has to, never to gain
utility (dropping the rows instead lets the plan exploit them). The slacks of the first
`soft_stages` stages are in the pattern from the start; a stage is relaxed by writing -1 rather
than 0 as its slack's coefficient, so the pattern never changes. With soft_stages = T and every
stage relaxed this is the last-resort exact-penalty form. Only true structural nonzeros of
F_x, F_a are in the pattern (`jac_mask`).
Each SQP iteration writes numbers into preallocated arrays and calls `solver.update`.

A delayed state (the model's `delays`: x_{t+1}[j] = a_t[k], a target history) is no variable and
has no dynamics row: wherever dx_t[j] appears, da_{t-1}[k] stands (nothing at t = 1 for a copy
of x_0's), so the QP keeps the size of the model without it.

Condensed blocks (`stage_steps`, PlannerSettings.blocks_after_step): a QP stage may span n > 1
model steps. Its action step da is held over the n steps (the actions themselves need not be
equal), its inner states are no variables, and its dynamics row is the composition of the n
steps' rows: dx_end = Phi dx_start + Gamma da + r with Phi = F_x,n-1 ... F_x,0, Gamma =
sum_s F_x,n-1 ... F_x,s+1 F_a,s and r the defects carried the same way. State bounds, the cone
and the state cost are at the block's end (weighted by n), general rows at its start, action
bounds on every step of it. Half the stages over the same 100 steps halve the KKT system (the
cost of a cycle, docs/companion_computer.md). Inputs and results stay per model step: the inner
states' steps come from the same composition.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import clarabel
import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from autopilot.control.problem import Objective, PlannerProblem, PlannerSettings

OK = {clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved}


def composed_mask(jac_mask: NDArray, n: int) -> NDArray:
    """Structural nonzeros [p, p + q] of (Phi, Gamma) for n model steps of pattern `jac_mask`
    under one held action."""
    p = jac_mask.shape[0]
    Mx, Ma = jac_mask[:, :p].astype(int), jac_mask[:, p:].astype(int)
    P, G = np.eye(p, dtype=int), np.zeros_like(Ma)
    for _ in range(n):
        P, G = (Mx @ P > 0).astype(int), (Mx @ G + Ma > 0).astype(int)
    return np.hstack([P, G]).astype(bool)


class CscPattern:
    """A fixed CSC pattern from triplets: `data(values)` reorders triplet-ordered values to CSC."""

    def __init__(self, rows: NDArray, cols: NDArray, shape: tuple[int, int]) -> None:
        ids = np.arange(1, len(rows) + 1, dtype=float)
        M = sp.coo_matrix((ids, (rows, cols)), shape=shape).tocsc()
        M.sort_indices()
        if M.nnz != len(rows):
            raise ValueError("duplicate entries in a QP pattern")
        self.order = M.data.astype(np.int64) - 1
        self.indices, self.indptr, self.shape = M.indices.copy(), M.indptr.copy(), shape

    def matrix(self, values: NDArray) -> sp.csc_matrix:
        return sp.csc_matrix((values[self.order], self.indices, self.indptr), shape=self.shape)

    def data(self, values: NDArray) -> NDArray:
        return values[self.order]


@dataclass
class QpResult:
    ok: bool
    infeasible: bool
    timed_out: bool
    dX: NDArray | None  # [H, p] steps of x_1 .. x_H, per model step (a condensed stage's inner ones too)
    dA: NDArray | None  # [H, q] steps of a_0 .. a_{H-1}
    iterations: int
    status: str
    slack_stages: int = 0  # relaxed stages that actually leave their bounds (positive slack)
    last_slack_stage: int = 0  # the last stage with a positive slack (0: none)


class StagewiseQp:
    """One Clarabel instance for (8) over the horizon, with slacks for the first `soft_stages`."""

    def __init__(
        self,
        problem: PlannerProblem,
        jac_mask: NDArray,
        settings: PlannerSettings,
        soft_stages: int = 0,
        delays: tuple[tuple[int, int], ...] = (),
        stage_steps: tuple[int, ...] | None = None,
    ) -> None:
        """`delays` (state j, source s): x_{t+1}[j] = z_t[s], s an index into [states, actions] (a
        model's `DynamicsLayout.delays`, sources first). Such a state is no variable of the QP: dx_t[j] is the step
        of its source one stage earlier (an earlier action's, for a target history), so the QP keeps
        the size of the states without it (the planner keeps the trajectory consistent with it).
        `stage_steps`: model steps per QP stage, summing to the horizon (None: one each)."""
        pr, p, q = problem, problem.p, problem.q
        H = problem.horizon
        steps = np.ones(H, int) if stage_steps is None else np.asarray(stage_steps, dtype=int).reshape(-1)
        if np.any(steps < 1) or steps.sum() != H:
            raise ValueError(f"stage_steps must be positive and sum to the horizon {H}, got {steps.sum()}")
        T = len(steps)  # QP stages
        self.steps, self.ends = steps, np.cumsum(steps)  # ends[t]: the model step at stage t's end
        self.starts = self.ends - steps
        self.condensed = bool(np.any(steps > 1))
        # stages of each length (one composition per length, vectorized over its stages)
        self._groups = [(int(n), np.flatnonzero(steps == n)) for n in np.unique(steps) if n > 1]
        soft_stages = int(min(max(soft_stages, 0), T))
        self.problem, self.settings, self.soft_stages = problem, settings, soft_stages
        self.T, self.p, self.q = T, p, q
        jac_mask = np.asarray(jac_mask, dtype=bool)
        if jac_mask.shape != (p, p + q):
            raise ValueError(f"jacobian pattern must be [{p}, {p + q}], got {jac_mask.shape}")
        source = dict(delays)
        for j in source:
            bounded = np.isfinite([pr.state_lower[j], pr.state_upper[j]]).any()
            if bounded or np.any(pr.G_x[:, j]) or np.any(pr.H_x[:, j]):
                raise ValueError(f"the delayed state {pr.state_names[j]!r} cannot be bounded or in general rows")
        self.free = np.array([i for i in range(p) if i not in source], dtype=int)  # the QP's states
        pf = len(self.free)
        self.delays = tuple(delays)
        nx = T * (pf + q)
        acol = lambda t, j: t * (pf + q) + j  # noqa: E731  column of da_t[j], t = 0..T-1
        # xcol[t, i]: the column of dx_t[i] (t = 0..T), -1 where it is fixed (dx_0 = 0); a delayed
        # state's is its source's one stage earlier
        xcol_of = np.full((T + 1, p), -1, dtype=int)
        xcol_of[1:, self.free] = np.arange(T)[:, None] * (pf + q) + q + np.arange(pf)[None, :]
        lag, act = {}, {}  # a delayed state's age in steps and the action it is a copy of
        for k, (j, s_) in enumerate(delays):  # sources first, as a DynamicsLayout lists them
            if s_ in dict(delays[k:]):
                raise ValueError("a delay of a delayed state must come after that state's own")
            if s_ >= p or s_ in lag:
                lag[j], act[j] = (1, s_ - p) if s_ >= p else (lag[s_] + 1, act[s_])
            elif self.condensed:
                raise ValueError("condensed blocks need every delayed state to be a copy of an action")
            if not self.condensed:
                xcol_of[1:, j] = acol(np.arange(T), s_ - p) if s_ >= p else xcol_of[:-1, s_]
        if self.condensed:  # x[j] at a stage's end is the action of the stage holding step end - lag
            stage_of_step = np.repeat(np.arange(T), steps)
            for j in lag:
                src = self.ends - lag[j]
                xcol_of[1:, j] = np.where(src >= 0, acol(stage_of_step[np.maximum(src, 0)], act[j]), -1)
        self.xcol_of = xcol_of
        xcol = lambda t, i: xcol_of[t, i]  # noqa: E731  column of dx_t[i], t = 1..T
        tt = np.arange(T)
        free_row = np.full(p, -1, dtype=int)
        free_row[self.free] = np.arange(pf)
        masks = {int(n): composed_mask(jac_mask, int(n)) for n in np.unique(steps)}
        stage_mask = np.stack([masks[int(n)] for n in steps])  # [T, p, p + q] of each stage's (Phi, Gamma)

        rows, cols, self._segments = [], [], []
        nrow = 0

        def add(name, r, c, nrows_added):
            nonlocal nrow
            rows.append(np.asarray(r).ravel() + nrow)
            cols.append(np.asarray(c).ravel())
            self._segments.append((name, len(rows[-1])))
            start = nrow
            nrow += nrows_added
            return start

        # dynamics (rows of the QP's states): identity on dx_{t+1}, -F_x on dx_t (t >= 1; a delayed
        # input's column is its source's), -F_a on da_t
        r_dyn = tt[:, None] * pf + np.arange(pf)[None, :]
        add("dyn_I", r_dyn, xcol(tt[:, None] + 1, self.free[None, :]), 0)
        t1, i1, j1 = np.nonzero(stage_mask[:, :, :p])
        # the delayed rows are no rows; dx_0 = 0 and a delayed input fixed by x_0 have no column
        live = (t1 >= 1) & (free_row[i1] >= 0) & (xcol_of[t1, j1] >= 0)
        self._fx_t, self._fx_ii, self._fx_jj = t1[live], i1[live], j1[live]
        # two delayed inputs can stand for one action (both copies of a block's): their entries add
        fx_rc = np.stack([self._fx_t * pf + free_row[self._fx_ii], xcol_of[self._fx_t, self._fx_jj]])
        fx_rc, self._fx_slot = np.unique(fx_rc, axis=1, return_inverse=True)
        self._fx_slot = self._fx_slot.reshape(-1)
        self._n_fx = fx_rc.shape[1]
        add("dyn_Fx", fx_rc[0], fx_rc[1], 0)
        ta, ia, ja = np.nonzero(stage_mask[:, :, p:])
        keep = free_row[ia] >= 0
        self._fa_t, self._fa_ii, self._fa_jj = ta[keep], ia[keep], ja[keep]
        add("dyn_Fa", self._fa_t * pf + free_row[self._fa_ii], acol(self._fa_t, self._fa_jj), T * pf)
        self.n_eq_dyn = T * pf

        # general equalities H at t = 0..T-1 (dx_0 = 0: no x part at t = 0)
        ne = len(pr.h)
        self.h_rows = self._general_rows(pr.H_x, pr.H_a, ne, add, xcol, acol, "H")
        self.n_eq = nrow

        # state bounds on x_1..x_T (finite ones only), then general inequalities, then actions
        self.lb_T = np.array([pr.bounds_at(t)[0] for t in self.ends])  # [T, p], at each stage's end
        self.ub_T = np.array([pr.bounds_at(t)[1] for t in self.ends])
        self.ub_mask = np.isfinite(self.ub_T)
        self.lb_mask = np.isfinite(self.lb_T)
        self._lb_base, self._ub_base = self.lb_T.copy(), self.ub_T.copy()
        self._row_margin: NDArray | None = None  # [T, ng] tightening of the general rows (set_margins)
        ub_t, ub_i = np.nonzero(self.ub_mask)
        lb_t, lb_i = np.nonzero(self.lb_mask)
        self.state_row_stage = np.concatenate([ub_t + 1, lb_t + 1])  # stage of each state row
        start_state = add("x_ub", np.arange(len(ub_t)), xcol(ub_t + 1, ub_i), len(ub_t))
        add("x_lb", np.arange(len(lb_t)), xcol(lb_t + 1, lb_i), len(lb_t))
        ng = len(pr.g)
        self.g_start = nrow
        self._general_rows(pr.G_x, pr.G_a, ng, add, xcol, acol, "G")
        self.general_row_stage = np.repeat(np.maximum(tt, 1), ng)
        self.n_soft = nrow - start_state  # rows that relaxation and slacks act on
        self.soft_start = start_state
        au_mask, al_mask = np.isfinite(pr.action_upper), np.isfinite(pr.action_lower)
        au_t, au_j = np.nonzero(np.broadcast_to(au_mask, (T, q)))
        al_t, al_j = np.nonzero(np.broadcast_to(al_mask, (T, q)))
        self.au_mask, self.al_mask = au_mask, al_mask
        add("a_ub", np.arange(len(au_t)), acol(au_t, au_j), len(au_t))
        add("a_lb", np.arange(len(al_t)), acol(al_t, al_j), len(al_t))
        self.relax_stage = np.concatenate([self.state_row_stage, self.general_row_stage])

        # slacks: one per (stage, state with a finite bound) and per (stage, general row), for the
        # first soft_stages stages; the upper and lower rows of a state share theirs
        state_keys = np.concatenate([ub_t * p + ub_i, lb_t * p + lb_i])  # (stage-1, state) keys
        soft_state = self.state_row_stage <= soft_stages
        keys, state_slack = np.unique(state_keys[soft_state], return_inverse=True)
        n_state_slack = len(keys)
        gen_soft = np.flatnonzero(self.general_row_stage <= soft_stages)
        slack_of_row = np.full(self.n_soft, -1)
        slack_of_row[np.flatnonzero(soft_state)] = state_slack
        n_state_rows = len(self.state_row_stage)
        slack_of_row[n_state_rows + gen_soft] = n_state_slack + np.arange(len(gen_soft))
        ns_rows = n_state_slack + len(gen_soft)
        self.cone = pr.cone_indices
        cone_soft = np.arange(1, soft_stages + 1) if self.cone is not None else np.zeros(0, int)
        ns = ns_rows + len(cone_soft)  # then one slack per soft stage of the cone
        slack_rows = np.flatnonzero(slack_of_row >= 0)
        self.slack_row_stage = self.relax_stage[slack_rows]
        self.slack_stage = np.zeros(ns, int)
        self.slack_stage[slack_of_row[slack_rows]] = self.slack_row_stage
        self.slack_stage[ns_rows:] = cone_soft
        add("slack_in_rows", slack_rows - (nrow - start_state), nx + slack_of_row[slack_rows], 0)
        add("slack_nonneg", np.arange(ns), nx + np.arange(ns), ns)
        self.ns = ns
        self.n_nonneg_end = nrow  # the cone rows follow
        self.cone_stage = cone_soft
        if self.cone is not None:
            i, j = self.cone
            r_v = np.concatenate([3 * tt + 1, 3 * tt + 2])
            add("cone_v", r_v, np.concatenate([xcol(tt + 1, i), xcol(tt + 1, j)]), 0)
            add("cone_slack", 3 * (cone_soft - 1), nx + ns_rows + np.arange(len(cone_soft)), 3 * T)
            self._cone_base = np.array([pr.cone_limit_at(t) for t in self.ends])
            self.cone_limit_T = self._cone_base.copy()
        nz = nx + ns
        self.nx, self.nz, self.nrow = nx, nz, nrow
        self.A_pat = CscPattern(np.concatenate(rows), np.concatenate(cols), (nrow, nz))
        self._A_vals = np.zeros(self.A_pat.order.shape[0])
        self._seg_slices = {}
        pos = 0
        for name, n in self._segments:
            self._seg_slices[name] = slice(pos, pos + n)
            pos += n
        self._A_vals[self._seg_slices["dyn_I"]] = 1.0
        self._A_vals[self._seg_slices["x_ub"]] = 1.0
        self._A_vals[self._seg_slices["x_lb"]] = -1.0
        self._A_vals[self._seg_slices["a_ub"]] = 1.0
        self._A_vals[self._seg_slices["a_lb"]] = -1.0
        self._A_vals[self._seg_slices["slack_nonneg"]] = -1.0
        if self.cone is not None:
            self._A_vals[self._seg_slices["cone_v"]] = -1.0  # s = b - A z = xbar + dx
        self._g_x_vals = self._general_values(pr.G_x, pr.G_a, T)
        self._h_x_vals = self._general_values(pr.H_x, pr.H_a, T)
        if "G" in self._seg_slices:
            self._A_vals[self._seg_slices["G"]] = self._g_x_vals
        if "H" in self._seg_slices:
            self._A_vals[self._seg_slices["H"]] = self._h_x_vals

        # cost pattern: diagonal of every step variable, and a_{t-1}, a_t coupling (rate cost)
        self.a_cols = acol(tt[:, None], np.arange(q)[None, :])  # [T, q]
        self.x_cols = xcol(tt[:, None] + 1, self.free[None, :])  # [T, pf] the QP's states
        prow = np.concatenate([np.arange(nx), self.a_cols[:-1].ravel()])
        pcol = np.concatenate([np.arange(nx), self.a_cols[1:].ravel()])
        self.P_pat = CscPattern(prow, pcol, (nz, nz))
        self._c = np.zeros(nz)
        self._c[nx:] = settings.penalty_weight
        self._b = np.zeros(nrow)
        self.objective: Objective | None = None
        self.solver = None
        # Clarabel 0.11's clock for `time_limit` also counts its setup and a little of every
        # earlier solve (Clarabel.rs issue #233: 0.3-3 us per solve, more for larger QPs), so a long-lived
        # solver would end every solve with MaxTime after some thousand cycles; each solve's
        # limit is extended by the clock's measured excess over the wall time
        self._clock_excess_s = 0.0
        self.relaxed = 0

    # -- pattern helpers -------------------------------------------------------------------
    def _general_rows(self, Mx, Ma, r, add, xcol, acol, name):
        if r == 0:
            return None
        T = self.T
        xi, xj = np.nonzero(Mx)
        ai, aj = np.nonzero(Ma)
        t = np.arange(T)
        # x part for t >= 1 (dx_0 = 0), a part for every t; entries ordered stage by stage
        rr = [np.concatenate([k * r + xi if k >= 1 else np.array([], int), k * r + ai]) for k in t]
        cc = [np.concatenate([xcol(k, xj) if k >= 1 else np.array([], int), acol(k, aj)]) for k in t]
        return add(name, np.concatenate(rr), np.concatenate(cc), T * r)

    def _general_values(self, Mx, Ma, T):
        xi, xj = np.nonzero(Mx)
        ai, aj = np.nonzero(Ma)
        vals = [np.concatenate([Mx[xi, xj] if k >= 1 else np.array([]), Ma[ai, aj]]) for k in range(T)]
        return np.concatenate(vals) if vals else np.array([])

    # -- numbers ---------------------------------------------------------------------------
    def set_margins(self, state_margin: NDArray | None = None, row_margin: NDArray | None = None) -> None:
        """Tighten the bounds of x_1..x_T by `state_margin` [T, p] >= 0 (on top of the problem's own
        margins; never past the middle of a bound pair) and the general rows of stages 0..T-1 by
        `row_margin` [T, ng] >= 0 (T: the horizon's model steps; a condensed stage takes its end's state
        margin and its start's row margin). None: no extra tightening. Only right-hand sides change."""
        T, p, ng = self.problem.horizon, self.p, len(self.problem.g)
        if state_margin is None:
            self.lb_T, self.ub_T = self._lb_base.copy(), self._ub_base.copy()
            if self.cone is not None:
                self.cone_limit_T = self._cone_base.copy()
        else:
            m = np.asarray(state_margin, dtype=float)
            if m.shape != (T, p) or not np.isfinite(m).all() or (m < 0).any():
                raise ValueError(f"state_margin must be [{T}, {p}] finite numbers >= 0")
            m = m[self.ends - 1]
            if self.cone is not None:  # never past half the bound
                self.cone_limit_T = self._cone_base - np.minimum(m[:, list(self.cone)].max(axis=1), self._cone_base / 2)
            half = np.where(np.isfinite(self._ub_base - self._lb_base), (self._ub_base - self._lb_base) / 2, np.inf)
            m = np.minimum(m, half)
            self.lb_T, self.ub_T = self._lb_base + m, self._ub_base - m
        if row_margin is None or ng == 0:
            self._row_margin = None
        else:
            r = np.asarray(row_margin, dtype=float)
            if r.shape != (T, ng) or not np.isfinite(r).all() or (r < 0).any():
                raise ValueError(f"row_margin must be [{T}, {ng}] finite numbers >= 0")
            self._row_margin = r[self.starts]

    def set_objective(self, objective: Objective) -> None:
        """Write the cost Hessian for a (resolved) objective; rebuilds nothing."""
        T = self.T
        delayed = [j for j, _ in self.delays]
        if np.any(objective.state_weights[delayed]) or np.any(objective.terminal_weights[delayed]):
            raise ValueError("a delayed state (a target history) cannot carry a state weight")
        self.objective = objective
        diag = np.zeros(self.nx)
        # a stage of n steps carries the cost of its n states at its end, and its action n times
        n = self.steps[:, None].astype(float)
        W = n * objective.state_weights
        W[-1] = (n[-1] - 1) * objective.state_weights + objective.terminal_weights
        self._W, self._R = W, n * objective.action_weights
        diag[self.x_cols.ravel()] = 2.0 * W[:, self.free].ravel()
        s = objective.rate_weights
        ad = 2.0 * self._R + 2.0 * s
        ad[:-1] += 2.0 * s  # a_t appears in (a_t - a_{t-1}) and (a_{t+1} - a_t)
        diag[self.a_cols.ravel()] = ad.ravel()
        diag += 1e-9  # keeps the KKT system quasi-definite when a variable has no cost
        off = np.tile(-2.0 * s, (T - 1, 1)).ravel()
        self._P_vals = np.concatenate([diag, off])
        if self.solver is not None:
            self.solver.update(P=self.P_pat.data(self._P_vals).tolist())

    def _stage_dynamics(self, X: NDArray, Fx, Fa, f) -> tuple[NDArray, NDArray, NDArray]:
        """(Phi [T, p, p], Gamma [T, p, q], r [T, p]) of each QP stage from the model steps' rows:
        dx_end = Phi dx_start + Gamma da + r (one step: F_x, F_a and the defect f - x_{t+1}). The
        steps' rows are kept for `_expand`, which carries the solution through the inner steps."""
        d = f - X[1:]
        self._step_rows = (Fx, Fa, d)
        if not self.condensed:
            return Fx, Fa, d
        s0 = self.starts
        Phi, Gam, r = Fx[s0].copy(), Fa[s0].copy(), d[s0].copy()
        for n, idx in self._groups:
            P, G, R = Phi[idx], Gam[idx], r[idx]
            for k in range(1, n):
                F = Fx[s0[idx] + k]
                P, G = F @ P, F @ G + Fa[s0[idx] + k]
                R = (F @ R[:, :, None])[:, :, 0] + d[s0[idx] + k]
            Phi[idx], Gam[idx], r[idx] = P, G, R
        return Phi, Gam, r

    def _fill(self, X: NDArray, A: NDArray, a_prev: NDArray, Fx, Fa, f) -> None:
        """Numbers of (8) around the trajectory X [H+1, p] (x_0..x_H), A [H, q] (H model steps)."""
        pr, ob, T = self.problem, self.objective, self.T
        Phi, Gam, r = self._stage_dynamics(X, Fx, Fa, f)
        v = self._A_vals
        v[self._seg_slices["dyn_Fx"]] = -np.bincount(
            self._fx_slot, weights=Phi[self._fx_t, self._fx_ii, self._fx_jj], minlength=self._n_fx
        )
        v[self._seg_slices["dyn_Fa"]] = -Gam[self._fa_t, self._fa_ii, self._fa_jj]
        b = self._b
        b[: self.n_eq_dyn] = r[:, self.free].ravel()
        Xs, Xr = X[self.ends], X[self.starts]  # each stage's end and start
        Ar = A[self.starts]
        if self.h_rows is not None:
            b[self.n_eq_dyn : self.n_eq] = -(pr.h + Xr @ pr.H_x.T + Ar @ pr.H_a.T).ravel()
        i = self.soft_start
        ub = (self.ub_T - Xs)[self.ub_mask]
        lb = (Xs - self.lb_T)[self.lb_mask]
        b[i : i + len(ub)] = ub
        b[i + len(ub) : i + len(ub) + len(lb)] = lb
        i += len(ub) + len(lb)
        ng = len(pr.g)
        if ng:
            rhs = -(pr.g + Xr @ pr.G_x.T + Ar @ pr.G_a.T)
            if self._row_margin is not None:
                rhs = rhs - self._row_margin
            b[i : i + T * ng] = rhs.ravel()
            i += T * ng
        room_up, room_down = pr.action_upper - A, A - pr.action_lower  # a held step keeps every step inside
        if self.condensed:
            room_up = np.minimum.reduceat(room_up, self.starts, axis=0)
            room_down = np.minimum.reduceat(room_down, self.starts, axis=0)
        au = room_up[:, self.au_mask].ravel()
        al = room_down[:, self.al_mask].ravel()
        b[i : i + len(au)] = au
        b[i + len(au) : i + len(au) + len(al)] = al
        if self.cone is not None:
            cone_b = b[self.n_nonneg_end :].reshape(T, 3)
            cone_b[:, 0] = self.cone_limit_T
            cone_b[:, 1:] = Xs[:, list(self.cone)]
        # relaxation: stages 1..relaxed lose their state and general rows
        self._relax_values()
        # gradient of the cost at the current trajectory
        c = self._c
        c[self.x_cols.ravel()] = (2.0 * self._W * (Xs - ob.target_state))[:, self.free].ravel()
        s = ob.rate_weights
        # a_t - a_{t-1} where a stage begins (inside a block the held step cancels)
        dA = A[self.starts] - np.vstack([a_prev, A[self.ends[:-1] - 1]])
        off_target = A - ob.target_action
        if self.condensed:
            off_target = np.add.reduceat(off_target, self.starts, axis=0)
        grad_a = 2.0 * ob.action_weights * off_target + 2.0 * s * dA
        grad_a[:-1] -= 2.0 * s * dA[1:]
        c[self.a_cols.ravel()] = grad_a.ravel()

    def _relax_values(self) -> None:
        """Stages 1..relaxed get their slacks (coefficient -1); the others' slacks are cut off (0)."""
        on = self.slack_row_stage <= self.relaxed
        self._A_vals[self._seg_slices["slack_in_rows"]] = np.where(on, -1.0, 0.0)
        if self.cone is not None:
            self._A_vals[self._seg_slices["cone_slack"]] = np.where(self.cone_stage <= self.relaxed, -1.0, 0.0)

    def solve(self, X, A, a_prev, Fx, Fa, f, relaxed: int, time_limit_s: float) -> QpResult:
        """Solve (8) around (X, A) with the first `relaxed` stages relaxed."""
        self.relaxed = relaxed
        self._fill(X, A, a_prev, Fx, Fa, f)
        if self.solver is None:
            t_build = time.perf_counter()
            self._build()
            self._clock_excess_s = time.perf_counter() - t_build  # the setup counts in the first solve
        else:
            # Python lists cross into Clarabel faster than numpy arrays (scripts/bench_mpc.py, docs/quadrotor.md)
            self.solver.update(A=self.A_pat.data(self._A_vals).tolist(), b=self._b.tolist(), q=self._c.tolist())
        st = self.solver.get_settings()
        st.time_limit = max(time_limit_s, 1e-4) + self._clock_excess_s
        self.solver.update(settings=st)
        t_solve = time.perf_counter()
        sol = self.solver.solve()
        self._clock_excess_s = max(0.0, sol.solve_time - (time.perf_counter() - t_solve))
        status = sol.status
        x = np.asarray(sol.x)
        ok = status in OK and np.isfinite(x).all()
        T, q = self.T, self.q
        dX = dA = None
        slack_stages = last_slack_stage = 0
        if ok:
            Z = x[: self.nx].reshape(T, len(self.free) + q)
            dA = Z[:, :q].copy()
            # every state's step from its column (a delayed state's is its source's, 0 where fixed)
            cols = self.xcol_of[1:]
            dX = np.where(cols >= 0, x[np.maximum(cols, 0)], 0.0)
            if self.condensed:
                dX, dA = self._expand(dX, dA)
            active = x[self.nx :] > 1e-6
            active &= self.slack_stage <= self.relaxed
            slack_stages = int(np.unique(self.slack_stage[active]).size)
            last_slack_stage = int(self.slack_stage[active].max()) if active.any() else 0
        return QpResult(
            ok=ok,
            infeasible=status in (clarabel.SolverStatus.PrimalInfeasible, clarabel.SolverStatus.AlmostPrimalInfeasible),
            timed_out=status == clarabel.SolverStatus.MaxTime,
            dX=dX,
            dA=dA,
            iterations=int(sol.iterations),
            status=str(status),
            slack_stages=slack_stages,
            last_slack_stage=last_slack_stage,
        )

    def _expand(self, dX: NDArray, dA: NDArray) -> tuple[NDArray, NDArray]:
        """Per-stage steps [T, p], [T, q] -> per model step [H, p], [H, q]: a held action step, and
        the inner states' steps carried through their model steps' rows from the stage's start."""
        Fx, Fa, d = self._step_rows
        dA_steps = np.repeat(dA, self.steps, axis=0)
        dX_steps = np.empty((self.problem.horizon, self.p))
        dX_steps[self.ends - 1] = dX
        for n, idx in self._groups:
            s0 = self.starts[idx]
            x = np.where((idx >= 1)[:, None], dX[np.maximum(idx - 1, 0)], 0.0)
            for k in range(n - 1):
                x = (Fx[s0 + k] @ x[:, :, None])[:, :, 0] + (Fa[s0 + k] @ dA[idx][:, :, None])[:, :, 0] + d[s0 + k]
                dX_steps[s0 + k] = x
        return dX_steps, dA_steps

    def _build(self) -> None:
        s = clarabel.DefaultSettings()
        s.verbose = False
        s.presolve_enable = False  # presolve would forbid data updates
        s.max_threads = 1
        s.tol_feas = self.settings.qp_tol
        s.tol_gap_abs = s.tol_gap_rel = self.settings.qp_gap_tol
        s.max_iter = self.settings.qp_max_iter
        s.iterative_refinement_enable = self.settings.iterative_refinement
        cones = [clarabel.ZeroConeT(self.n_eq), clarabel.NonnegativeConeT(self.n_nonneg_end - self.n_eq)]
        if self.cone is not None:
            cones += [clarabel.SecondOrderConeT(3)] * self.T
        P = self.P_pat.matrix(self._P_vals)
        A = self.A_pat.matrix(self._A_vals)
        self.solver = clarabel.DefaultSolver(P, self._c.copy(), A, self._b.copy(), cones, s)
        if not self.solver.is_data_update_allowed():
            raise RuntimeError("Clarabel refuses data updates for the planner QP (presolve must be off)")
