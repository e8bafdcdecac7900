"""Where one planning cycle's time goes: the GP quadrotor of `bench_mpc.py`, flown closed loop; prints one JSON.

    python scripts/profile_mpc.py                 # 300 cycles after 50 of warm-up, one pinned core
    python scripts/profile_mpc.py --cycles 600

Per cycle (medians and p99 over the cycles, milliseconds, CPU time of this thread):
- `linearize`: the GP models' means and Jacobians along the trajectory (eq. 4 and its derivative), the
  rollout's defects;
- `qp_fill`: the numbers of the QP (8) written into its fixed pattern (`StagewiseQp._fill`);
- `clarabel_update`: the new numbers handed to Clarabel (`solver.update`, Python lists);
- `clarabel_solve`: the interior-point solve;
- `python_rest`: the rest of `SqpPlanner.plan` (shift, checks, the step, the plan's record).
Inside the solve, Clarabel's own timers of the same QPs solved again on a fresh solver (its nested
timers are reliable only for a solver's first solve): `default_start`, `kkt_update` (the KKT
matrix's new scaling block and its LDL factorization), `kkt_solve` (two triangular solves per
iteration and the step's recovery), `scale_cones`, and `ip_other` (residuals, step lengths,
termination checks). The KKT system's size and the interior-point iterations are reported too.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import sys
import tempfile
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import clarabel  # noqa: E402
import numpy as np  # noqa: E402
from bench_mpc import closed_loop, quad_excitation, waypoint_follower  # noqa: E402

from autopilot.companion.training import settings_for  # noqa: E402
from autopilot.control.presets import QUAD_PLANNER_SETTINGS, quadrotor_problem  # noqa: E402
from autopilot.control.sqp import SqpPlanner  # noqa: E402
from autopilot.learning.dynamics import train_dynamics  # noqa: E402
from autopilot.learning.presets import quadrotor_layout  # noqa: E402
from autopilot.vocabulary import QUAD_DT_S  # noqa: E402
from sim.reference_models import QuadLateralModel, WithTargetHistory  # noqa: E402

TIMER = re.compile(r"^\s*([A-Za-z\- ]+?)\s*:\s*([0-9.]+)\s*(ns|µs|us|ms|s)\s*$")
UNIT_MS = {"ns": 1e-6, "µs": 1e-3, "us": 1e-3, "ms": 1.0, "s": 1e3}


class Timed:
    """Wraps a callable and adds its thread CPU time to `self.s`."""

    def __init__(self, fn) -> None:
        self.fn, self.s = fn, 0.0

    def __call__(self, *args, **kwargs):
        t = time.thread_time()
        try:
            return self.fn(*args, **kwargs)
        finally:
            self.s += time.thread_time() - t


class TimedSolver:
    """Clarabel's solver with its update and solve timed, and each solved QP's data kept."""

    def __init__(self, solver, qp, keep: list) -> None:
        self.solver, self.qp, self.keep = solver, qp, keep
        self.update = Timed(solver.update)
        self.solve_t = Timed(solver.solve)

    def solve(self):
        sol = self.solve_t()
        q = self.qp
        self.keep.append((q.A_pat.matrix(q._A_vals), q._b.copy(), q._c.copy(), q.P_pat.matrix(q._P_vals)))
        return sol

    def get_settings(self):
        return self.solver.get_settings()


def clarabel_timers(P, c, A, b, cones, settings) -> dict[str, float]:
    """Clarabel's timers (ms) of one solve of this QP on a fresh solver (they print to fd 1)."""
    solver = clarabel.DefaultSolver(P, c, A, b, cones, settings)
    solver.solve()
    sys.stdout.flush()
    with tempfile.TemporaryFile(mode="w+") as f:
        saved = os.dup(1)
        os.dup2(f.fileno(), 1)
        try:
            solver.print_timers()
        finally:
            os.dup2(saved, 1)
            os.close(saved)
        f.seek(0)
        out = {}
        for line in f:
            m = TIMER.match(line)
            if m:
                out[m.group(1).strip()] = float(m.group(2)) * UNIT_MS[m.group(3)]
    return out


def stats(values) -> dict[str, float]:
    v = np.asarray(values, dtype=float)
    return {"median": round(float(np.median(v)), 3), "p99": round(float(np.percentile(v, 99)), 3)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cycles", type=int, default=300, help="profiled cycles (default 300)")
    ap.add_argument("--warmup", type=int, default=50, help="cycles flown before profiling (default 50)")
    ap.add_argument("--samples", type=int, default=12000, help="training samples for the GPs (as bench_mpc)")
    ap.add_argument("--resolve", type=int, default=100, help="QPs re-solved for Clarabel's inner timers")
    ap.add_argument("--cpu", type=int, default=os.cpu_count() - 1, help="core to pin to (-1: no pinning)")
    ap.add_argument(
        "--blocks-after",
        type=int,
        default=QUAD_PLANNER_SETTINGS.blocks_after_step,
        metavar="STEPS",
        help="condensed blocks of 3 steps after this many single ones (0: none, eq. 8 as written; "
        f"default {QUAD_PLANNER_SETTINGS.blocks_after_step}, the companion's)",
    )
    args = ap.parse_args()
    if 0 < args.blocks_after < 10:
        ap.error("--blocks-after takes 0 (no blocks) or at least 10 steps")
    if args.cpu >= 0 and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {args.cpu})

    layout = quadrotor_layout()  # with the target history, as `autopilot train` trains
    truth, problem = WithTargetHistory(QuadLateralModel(substeps=10)), quadrotor_problem(state_names=layout.state_names)
    X, A, Xn = quad_excitation(truth, args.samples, 0)
    model = train_dynamics(layout, X, A, Xn, settings_for("quadrotor", seed=0))
    planner_settings = dataclasses.replace(QUAD_PLANNER_SETTINGS, blocks_after_step=args.blocks_after)
    planner = SqpPlanner(problem, model, planner_settings)
    objective_at, _ = waypoint_follower(num_states=problem.p)
    x = np.zeros(problem.p)
    Xw, *_ = closed_loop(planner, truth, problem, x, objective_at, args.warmup, QUAD_DT_S, 0.5 * QUAD_DT_S)

    qp, kept = planner.qp, []
    qp.solver = solver = TimedSolver(qp.solver, qp, kept)
    fill = qp._fill = Timed(qp._fill)
    plan = Timed(planner.plan)
    planner.plan = plan
    rows: dict[str, list[float]] = {k: [] for k in ("cycle", "linearize", "qp_fill", "update", "solve", "rest")}
    iters, solves = [], []
    xk = Xw[-1]
    for _ in range(args.cycles):
        before = (plan.s, fill.s, solver.update.s, solver.solve_t.s)
        objective = objective_at(xk, planner._objective)
        result = planner.plan(xk, objective, deadline_s=0.5 * QUAD_DT_S)
        cyc, f, u, s = (now - b for now, b in zip((plan.s, fill.s, solver.update.s, solver.solve_t.s), before))
        rows["cycle"].append(cyc * 1e3)
        rows["linearize"].append(result.linearize_s * 1e3)
        rows["qp_fill"].append(f * 1e3)
        rows["update"].append(u * 1e3)
        rows["solve"].append(s * 1e3)
        rows["rest"].append(max(0.0, cyc - f - u - s - result.linearize_s) * 1e3)
        iters.append(result.qp_iterations / max(result.qp_solves, 1))
        solves.append(result.qp_solves)
        xk = truth.predict(xk[None], result.action[None])[0]

    # Clarabel's inner timers: a sample of the QPs just solved, each on a fresh solver with the planner's settings
    settings = qp.solver.solver.get_settings()
    settings.time_limit = float("inf")
    cones = [clarabel.ZeroConeT(qp.n_eq), clarabel.NonnegativeConeT(qp.nrow - qp.n_eq)]
    inner: dict[str, list[float]] = {}
    for Aq, bq, cq, Pq in kept[:: max(1, len(kept) // args.resolve)]:
        t = clarabel_timers(Pq, cq, Aq, bq, cones, settings)
        ip = t.get("IP iteration", 0.0)
        parts = {
            "total": t.get("solve", 0.0),
            "default_start": t.get("default start", 0.0),
            "kkt_update": t.get("kkt update", 0.0),
            "kkt_solve": t.get("kkt solve", 0.0),
            "scale_cones": t.get("scale cones", 0.0),
        }
        parts["ip_other"] = max(0.0, ip - parts["kkt_update"] - parts["kkt_solve"] - parts["scale_cones"])
        for k, v in parts.items():
            inner.setdefault(k, []).append(v)

    out = {
        "cycles": args.cycles,
        "blocks_after_step": args.blocks_after,
        "qp_stages": qp.T,
        "kkt_dimension": qp.nz + qp.nrow,
        "qp_variables": qp.nz,
        "qp_rows": qp.nrow,
        "qp_equality_rows": qp.n_eq,
        "A_nonzeros": int(len(qp._A_vals)),
        "qp_iterations": stats(iters),
        "qp_solves_per_cycle_mean": round(float(np.mean(solves)), 3),
        "cycle_cpu_ms": {k: stats(v) for k, v in rows.items()},
        "clarabel_solve_inner_ms": {k: stats(v) for k, v in inner.items()},
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
