"""The planner's QP (8) under Clarabel settings and structural variants, on the same QPs; prints one JSON.

    python scripts/bench_qp_variants.py               # 300 QPs of a GP quadrotor flight, every variant

The QPs are captured from the GP quadrotor of `bench_mpc.py` flown closed loop (the first QP of
each cycle), then every variant solves every QP in turn (interleaved, so that the machine's noise
hits all variants alike), on one Clarabel solver per variant updated in place as the planner does.
Times are this thread's CPU time of `update` + `solve`, in ms. Variants:
- settings: the planner's own (`today`), and one change each;
- structure, each a different QP (only timing is comparable): without the rate bounds, without the
  rate and angle bounds, without those and the action bounds, and with the roll-pitch coupling of
  the velocity models removed (the two axes then decouple into two independent chains).
Move blocking was tried too (later actions held over 2-10 stages); it lost (docs/companion_computer.md).
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import clarabel  # noqa: E402
import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402
from bench_mpc import closed_loop, quad_excitation, waypoint_follower  # noqa: E402

from autopilot.companion.training import settings_for  # noqa: E402
from autopilot.control import stagewise_qp  # noqa: E402
from autopilot.control.presets import quadrotor_problem  # noqa: E402
from autopilot.control.sqp import SqpPlanner  # noqa: E402
from autopilot.learning.dynamics import train_dynamics  # noqa: E402
from autopilot.learning.presets import quadrotor_layout  # noqa: E402
from autopilot.vocabulary import PITCH, QUAD_DT_S, ROLL, VX, VY  # noqa: E402
from sim.reference_models import QuadLateralModel, WithTargetHistory  # noqa: E402

SETTINGS = {
    "today": {},
    "static regularization off": dict(static_regularization_enable=False),
    "static regularization 1e-6": dict(static_regularization_constant=1e-6),
    "dynamic regularization off": dict(dynamic_regularization_enable=False),
    "equilibration 3 iterations": dict(equilibrate_max_iter=3),
    "max step fraction 0.995": dict(max_step_fraction=0.995),
    "faer instead of qdldl": dict(direct_solve_method="faer"),
    "iterative refinement on": dict(iterative_refinement_enable=True),
    "gap tolerance 1e-3": dict(tol_gap_abs=1e-3, tol_gap_rel=1e-3),
}


def capture(cycles: int, samples: int):
    """The first QP of each of `cycles` cycles of the GP quadrotor's closed loop, and the QP object."""
    layout = quadrotor_layout()  # with the target history, as `autopilot train` trains
    truth, problem = WithTargetHistory(QuadLateralModel(substeps=10)), quadrotor_problem(state_names=layout.state_names)
    X, A, Xn = quad_excitation(truth, samples, 0)
    model = train_dynamics(layout, X, A, Xn, settings_for("quadrotor", seed=0))
    planner = SqpPlanner(problem, model)
    kept, qp = [], planner.qp
    original = stagewise_qp.StagewiseQp.solve

    def solve(self, *args, **kwargs):
        result = original(self, *args, **kwargs)
        if self is qp and len(kept) < cycles:
            A, P = self.A_pat.matrix(self._A_vals), self.P_pat.matrix(self._P_vals)
            kept.append((A, self._b.copy(), self._c.copy(), P))
        return result

    stagewise_qp.StagewiseQp.solve = solve
    try:
        objective_at, _ = waypoint_follower(num_states=problem.p)
        closed_loop(planner, truth, problem, np.zeros(problem.p), objective_at, cycles, QUAD_DT_S, 0.5 * QUAD_DT_S)
    finally:
        stagewise_qp.StagewiseQp.solve = original
    return kept, qp


def without_bound_rows(qps, qp, states=(), actions=False):
    """The QPs without the simple-bound rows of `states` (indices) and, if `actions`, of the actions."""
    A0 = qps[0][0].tocsr()
    per_row = np.diff(A0.indptr)
    keep = np.ones(A0.shape[0], bool)
    stride = len(qp.free) + qp.q  # a stage's variables: the QP's states (no delayed ones) and actions
    states = [int(np.flatnonzero(qp.free == i)[0]) for i in states]  # their positions among the QP's states
    for r in range(qp.n_eq, A0.shape[0]):
        if per_row[r] != 1:
            continue
        c = A0.indices[A0.indptr[r]]
        if c >= qp.nx:
            continue  # a slack's own row
        offset = c % stride
        if (offset >= qp.q and offset - qp.q in states) or (offset < qp.q and actions):
            keep[r] = False
    out = []
    for A, b, c, P in qps:
        Ak = A.tocsr()[keep].tocsc()
        Ak.sort_indices()
        out.append((Ak, b[keep], c, P))
    return out, qp.n_eq


def decoupled(qps, qp):
    """The QPs with vx's dependence on roll and vy's on pitch removed from the dynamics rows."""
    row = lambda t, i: t * len(qp.free) + int(np.flatnonzero(qp.free == i)[0])  # noqa: E731  (the QP's states only)
    out = []
    for A, b, c, P in qps:
        M = A.tocoo()
        drop = np.zeros(M.nnz, bool)
        for t in range(1, qp.T):
            drop |= (M.row == row(t, VX)) & (M.col == qp.xcol_of[t, ROLL])
            drop |= (M.row == row(t, VY)) & (M.col == qp.xcol_of[t, PITCH])
        B = sp.csc_matrix((M.data[~drop], (M.row[~drop], M.col[~drop])), shape=M.shape)
        B.sort_indices()
        out.append((B, b, c, P))
    return out, qp.n_eq


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--qps", type=int, default=300, help="QPs captured and replayed (default 300)")
    ap.add_argument("--samples", type=int, default=12000, help="training samples for the GPs (as bench_mpc)")
    ap.add_argument("--cpu", type=int, default=os.cpu_count() - 1, help="core to pin to (-1: no pinning)")
    args = ap.parse_args()
    if args.cpu >= 0 and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {args.cpu})
    qps, qp = capture(args.qps + 1, args.samples)
    base = qp.solver.get_settings()
    variants = {f"settings: {k}": (qps, qp.n_eq, v) for k, v in SETTINGS.items()}
    structures = {
        "structure: no rate bounds": without_bound_rows(qps, qp, states=(2, 3)),
        "structure: no rate, angle bounds": without_bound_rows(qps, qp, states=(0, 1, 2, 3)),
        "structure: no rate, angle, action bounds": without_bound_rows(qps, qp, states=(0, 1, 2, 3), actions=True),
        "structure: decoupled axes": decoupled(qps, qp),
    }
    variants.update({k: (q, n_eq, {}) for k, (q, n_eq) in structures.items()})
    solvers = {}
    for name, (q, n_eq, changes) in variants.items():
        s = clarabel.DefaultSettings()
        for field in ("verbose", "presolve_enable", "max_threads", "tol_feas", "tol_gap_abs", "tol_gap_rel"):
            setattr(s, field, getattr(base, field))
        s.max_iter, s.iterative_refinement_enable = base.max_iter, base.iterative_refinement_enable
        for k, v in changes.items():
            setattr(s, k, v)
        A, b, c, P = q[0]
        cones = [clarabel.ZeroConeT(n_eq), clarabel.NonnegativeConeT(A.shape[0] - n_eq)]
        solvers[name] = clarabel.DefaultSolver(P, c, A, b, cones, s)
    cpu = {k: [] for k in variants}
    iters = {k: [] for k in variants}
    failed = dict.fromkeys(variants, 0)
    first = {k: [] for k in variants}
    for i in range(1, len(qps)):
        for name, solver in solvers.items():
            A, b, c, P = variants[name][0][i]
            t = time.thread_time()
            solver.update(A=A.data.tolist(), b=b.tolist(), q=c.tolist(), P=P.data.tolist())
            sol = solver.solve()
            cpu[name].append(time.thread_time() - t)
            iters[name].append(sol.iterations)
            failed[name] += sol.status not in stagewise_qp.OK
            first[name].append(np.asarray(sol.x)[: qp.q])  # the action step the vehicle would fly
    ref = np.array(first["settings: today"])
    out = {"qps": len(qps) - 1, "kkt_dimension_today": qp.nz + qp.nrow, "variants": {}}
    for name in variants:
        t = np.asarray(cpu[name]) * 1e3
        out["variants"][name] = {
            "rows": int(variants[name][0][0][0].shape[0]),
            "cpu_ms_median": round(float(np.median(t)), 3),
            "cpu_ms_p99": round(float(np.percentile(t, 99)), 3),
            "iterations_median": float(np.median(iters[name])),
            "not_solved": failed[name],
            "first_action_change_rad_max": round(float(np.abs(np.array(first[name]) - ref).max()), 5),
        }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
