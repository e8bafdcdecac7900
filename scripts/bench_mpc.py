"""Closed-loop benchmark of the SQP planner (T = 100, at most 4 linearizations); prints one JSON.

Two systems, each planned with its analytic model (`analytic_*` keys) and with FITC GP models
trained on data from it (unprefixed keys: the real case). The truth is always the analytic system:
- cart pole: the classic equations at 0.02 s (the environment itself); episodes of 200 cycles
  from random starts, target x = 0;
- quadrotor: the reference problem's attitude response, tilt-to-acceleration and drag,
  integrated at 0.004 s (the planner's model steps 0.04 s), flying the rectangle (+-2, +-3) m,
  next waypoint within 10 cm, under the velocity box |v| <= 1 m/s.
Cycle times are wall times of `plan()` on one pinned core and one BLAS thread, pooled over runs;
`companion_quad_*` is the GP quadrotor as `autopilot fly` plans it (its weights, the offset-free
disturbance estimate and the uncertainty tightening, all timed in the cycle).
Each cycle gets a planning budget (`deadline_s`) of `--budget` times the control period (default
0.5: 20 ms of the quadrotor's 40 ms, 10 ms of the cart pole's 20 ms), leaving the rest of the
period to the control loop; `deadline_misses` counts cycles longer than the whole period.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from autopilot.companion.training import settings_for  # noqa: E402
from autopilot.control.presets import (  # noqa: E402
    QUAD_PLANNER_SETTINGS,
    cartpole_objective,
    cartpole_problem,
    quadrotor_problem,
    waypoint_objective,
)
from autopilot.control.problem import PlannerSettings  # noqa: E402
from autopilot.control.sqp import SqpPlanner  # noqa: E402
from autopilot.experiments.cartpole import random_force_episodes  # noqa: E402
from autopilot.learning.dynamics import train_dynamics  # noqa: E402
from autopilot.learning.presets import cartpole_layout, quadrotor_layout  # noqa: E402
from autopilot.outcomes import AtEnd, PlanStatus
from autopilot.vocabulary import POSITION, QUAD_DT_S, QUAD_STATES, RECTANGLE_NE_M, VX, VY, X, Y  # noqa: E402
from sim.cartpole import CartPoleEnv  # noqa: E402
from sim.reference_models import CartPoleModel, QuadLateralModel, WithTargetHistory  # noqa: E402

WAYPOINTS = list(RECTANGLE_NE_M)
SLOWDOWN = [1.0]  # --cpu-slowdown: how many times slower than this machine the emulated computer is


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def violation(problem, X: np.ndarray, A: np.ndarray) -> float:
    """Largest violation of a hard bound by closed-loop states [n, p] and actions [n, q] (own units)."""
    sv = problem.state_violation(X).max(initial=0.0)
    av = np.maximum(A - problem.action_upper, problem.action_lower - A).max(initial=0.0)
    return float(max(sv, av, 0.0))


def closed_loop(planner, truth, problem, x0, objective_at, cycles, period_s, budget_s=None):
    """Fly `cycles` cycles; `objective_at(x, current)` returns the objective for state x."""
    x, objective = x0.copy(), None
    X, A, plans, events = [x0.copy()], [], [], []
    for k in range(cycles):
        new = objective_at(x, objective)
        if new is not objective:
            events.append(k)
            objective = new
        plan = planner.plan(x, objective, deadline_s=period_s if budget_s is None else budget_s)
        plan = dataclasses.replace(plan, total_s=plan.total_s * SLOWDOWN[0])  # as the slower computer takes it
        plans.append(plan)
        x = truth.predict(x[None], plan.action[None])[0]
        X.append(x.copy())
        A.append(plan.action.copy())
        if problem.state_violation(x[None])[0] > 0.5:
            break  # lost control: stop this run
    return np.array(X), np.array(A), plans, events


def summarize(prefix: str, plans, X, A, problem, period_s, extra=None):
    cyc = np.array([p.total_s for p in plans]) * 1e3
    qp = np.array([p.qp_s for p in plans]) * 1e3
    qp_iters = [p.qp_iterations / p.qp_solves for p in plans if p.qp_solves]
    status = {str(s): sum(p.status == s for p in plans) for s in PlanStatus}
    out = {
        f"{prefix}cycle_ms_median": float(np.median(cyc)),
        f"{prefix}cycle_ms_p99": float(np.percentile(cyc, 99)),
        f"{prefix}cycle_ms_max": float(cyc.max()),
        f"{prefix}qp_ms_median": float(np.median(qp)),
        f"{prefix}qp_iters_median": float(np.median(qp_iters)),
        f"{prefix}sqp_iters_mean": float(np.mean([p.sqp_iterations for p in plans])),
        f"{prefix}qp_solves_mean": float(np.mean([p.qp_solves for p in plans])),
        f"{prefix}linearize_ms_median": float(np.median([p.linearize_s for p in plans]) * 1e3),
        f"{prefix}deadline_misses": int(np.sum(cyc > period_s * 1e3)),
        f"{prefix}cycles": len(plans),
        f"{prefix}max_constraint_violation": violation(problem, X, A),
        f"{prefix}status_counts": status,
    }
    out.update(extra or {})
    return out


def quad_excitation(truth, n: int, seed: int):
    """Transitions from `manual-like` flight: smooth random attitude targets (an Ornstein-Uhlenbeck
    process) plus a pilot's pull back towards the room's centre and below 0.9 m/s."""
    rng = np.random.default_rng(seed)
    x, ou = np.zeros(len(truth.state_names)), np.zeros(2)
    X, A, Xn = [], [], []
    for _ in range(n):
        ou += -ou * QUAD_DT_S / 1.0 + 0.12 * np.sqrt(QUAD_DT_S) * rng.normal(size=2)
        v_des = np.clip(-0.4 * x[POSITION], -0.9, 0.9)
        pilot = np.array([0.25 * (v_des[1] - x[VY]), -0.25 * (v_des[0] - x[VX])])
        a = np.clip(pilot + ou, -0.3, 0.3)
        x_next = truth.predict(x[None], a[None])[0]
        X.append(x)
        A.append(a)
        Xn.append(x_next)
        x = x_next
    return np.array(X), np.array(A), np.array(Xn)


def waypoint_follower(tolerance_m: float = 0.1, num_states: int = 8):
    """Objective schedule: the next waypoint once within `tolerance_m` of the current one
    (`num_states`: the planner's, the model's target history included)."""
    state = {"i": 0, "objs": [waypoint_objective(*w, num_states=num_states) for w in WAYPOINTS], "reached": []}

    def objective_at(x, current):
        i = state["i"]
        wx, wy = WAYPOINTS[i % len(WAYPOINTS)]
        if current is not None and np.hypot(x[X] - wx, x[Y] - wy) < tolerance_m:
            state["reached"].append(i)
            state["i"] = i + 1
        return state["objs"][state["i"] % len(WAYPOINTS)]

    return objective_at, state


def quad_pattern(args, model, problem):
    """The quadrotor planners' Jacobian pattern: the model's own, or with `--dense-dynamics` every entry
    of the measured states' rows a QP variable (the target history keeps its exact shift). That is
    the most fill-in that condensing a block of stages into one, F_x F_x F_x, can bring."""
    if not args.dense_dynamics:
        return None
    pattern = np.ones((problem.p, problem.p + problem.q), bool)
    if getattr(model, "jacobian_pattern", None) is not None:
        pattern[len(QUAD_STATES) :] = model.jacobian_pattern()[len(QUAD_STATES) :]
    return pattern


def quad_settings(args):
    """The quadrotor planners' settings: the companion's, with `--blocks-after` / `--block-steps`."""
    return dataclasses.replace(QUAD_PLANNER_SETTINGS, blocks_after_step=args.blocks_after, block_steps=args.block_steps)


def bench_quad(args, prefix, model, truth, problem):
    plans, Xs, As, reached = [], [], [], 0
    for r in range(args.runs):
        planner = SqpPlanner(problem, model, quad_settings(args), jacobian_pattern=quad_pattern(args, model, problem))
        objective_at, state = waypoint_follower(num_states=problem.p)
        budget_s = args.budget * QUAD_DT_S / args.cpu_slowdown
        X, A, p, _ = closed_loop(
            planner, truth, problem, np.zeros(problem.p), objective_at, args.quad_cycles, QUAD_DT_S, budget_s
        )
        plans += p
        Xs.append(X)
        As.append(A)
        reached += len(state["reached"])
        log(f"{prefix}quad run {r}: {len(p)} cycles, {len(state['reached'])} waypoints reached")
    X, A = np.concatenate(Xs), np.concatenate(As)
    extra = {
        f"{prefix}quad_waypoints_reached_per_run": reached / args.runs,
        f"{prefix}quad_max_speed_mps": float(np.abs(X[:, 4:6]).max()),
    }
    return summarize(f"{prefix}quad_", plans, X, A, problem, QUAD_DT_S, extra)


def bench_quad_companion(args, model, truth, problem):
    """The quadrotor as `autopilot fly` flies it: `companion.controllers.WaypointController.step`
    (its weights, the near-waypoint objective, the offset-free estimate and the uncertainty
    tightening), timed per cycle, against the analytic truth, on the bench's problem (no fence); the
    mission repeats the rectangle."""
    from autopilot.companion.controllers import WaypointController
    from autopilot.companion.estimate import QuadState
    from autopilot.companion.missions import Waypoint

    cycle_s, statuses, Xs, reached = [], [], [], 0
    for r in range(args.runs):
        mission = [Waypoint(n, e) for n, e in WAYPOINTS] * 10  # heading 0: x north, y east
        planner = SqpPlanner(problem, model, quad_settings(args), jacobian_pattern=quad_pattern(args, model, problem))
        controller = WaypointController(
            planner, mission, 0.0, 2.0, AtEnd.HOVER, budget_s=args.budget * QUAD_DT_S / args.cpu_slowdown, model=model
        )
        x, traj = np.zeros(8), [np.zeros(8)]
        for k in range(args.quad_cycles):
            t0 = time.perf_counter()
            seen = traj[max(0, len(traj) - 1 - round(args.state_age / QUAD_DT_S))]  # the state, that old
            state = QuadState(QUAD_DT_S * k, seen, 2.0, 0.0, 0.0, age_s=args.state_age)
            (roll, pitch), report = controller.step(state, k)
            cycle_s.append((time.perf_counter() - t0) * args.cpu_slowdown)
            statuses.append(report.status)
            x = truth.predict(x[None], np.array([[roll, pitch]]))[0]
            traj.append(x.copy())
        reached += controller.index
        Xs.append(np.array(traj))
        log(f"companion quad run {r}: {controller.index} waypoints reached")
    c = np.asarray(cycle_s) * 1e3
    X = np.concatenate(Xs)
    return {
        "companion_quad_cycle_ms_median": float(np.median(c)),
        "companion_quad_cycle_ms_p99": float(np.percentile(c, 99)),
        "companion_quad_deadline_misses": int(np.sum(c > 40.0)),
        "companion_quad_waypoints_reached_per_run": reached / args.runs,
        "companion_quad_max_speed_mps": float(np.abs(X[:, 4:6]).max()),
        "companion_quad_status_counts": {str(s): statuses.count(s) for s in PlanStatus},
    }


def cartpole_settings(args) -> PlannerSettings:
    """The cart pole's planner: eq. (8) as written (the paper's experiment), or with condensed blocks."""
    return PlannerSettings(blocks_after_step=args.cartpole_blocks_after, block_steps=args.cartpole_block_steps)


def bench_cartpole(args, prefix, model, problem):
    truth = CartPoleModel()
    rng = np.random.default_rng(args.seed)
    plans, Xs, As, final = [], [], [], []
    for r in range(args.runs):
        planner = SqpPlanner(problem, model, cartpole_settings(args))
        objective = cartpole_objective()
        x0 = np.array([rng.uniform(-1, 1), 0.0, np.deg2rad(rng.uniform(-10, 10)), 0.0])
        X, A, p, _ = closed_loop(
            planner,
            truth,
            problem,
            x0,
            lambda x, cur, o=objective: o,
            args.cartpole_cycles,
            0.02,
            args.budget * 0.02 / args.cpu_slowdown,
        )
        plans += p
        Xs.append(X)
        As.append(A)
        final.append(abs(X[-1, 0]))
        log(f"{prefix}cartpole run {r}: {len(p)} cycles, final |x| = {final[-1]:.2g} m")
    extra = {f"{prefix}cartpole_final_abs_x_m_median": float(np.median(final))}
    return summarize(f"{prefix}cartpole_", plans, np.concatenate(Xs), np.concatenate(As), problem, 0.02, extra)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=3, help="closed-loop runs per system and model (default 3)")
    ap.add_argument("--quad-cycles", type=int, default=400, help="cycles per quadrotor run (default 400)")
    ap.add_argument("--cartpole-cycles", type=int, default=200, help="cycles per cart pole run (default 200)")
    ap.add_argument("--quad-samples", type=int, default=12000, help="training samples for the quad GPs")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--budget", type=float, default=0.5, help="planning budget per cycle, fraction of the period")
    ap.add_argument("--cpu", type=int, default=os.cpu_count() - 1, help="core to pin to (-1: no pinning)")
    ap.add_argument(
        "--cpu-slowdown",
        type=float,
        default=1.0,
        metavar="N",
        help="emulate a computer N times slower: 1/N of the budget, cycle times times N (default 1)",
    )
    ap.add_argument("--only", choices=["all", "companion"], default="all", help="companion: only its quadrotor")
    ap.add_argument(
        "--no-target-history",
        action="store_true",
        help="GP models of the 8 measured states only, as before the target history (default: with it)",
    )
    ap.add_argument(
        "--speed-shape",
        choices=["box", "disk"],
        default="box",
        help="the quadrotor's speed limit: the paper's box, or the horizontal speed as a cone (default box)",
    )
    ap.add_argument(
        "--state-age",
        type=float,
        default=0.0,
        metavar="S",
        help="the companion's cycles are given the truth's state this old (whole periods), and this age, as "
        "TIMESYNC would measure it: the latency compensation at work, and its cost (default 0)",
    )
    ap.add_argument(
        "--quad-horizon",
        type=int,
        default=100,
        metavar="STAGES",
        help="the quadrotor planners' horizon in steps (default 100, the paper's): what the cycle costs per stage",
    )
    ap.add_argument(
        "--dense-dynamics",
        action="store_true",
        help="the quadrotor QPs with every Jacobian entry of the measured states a variable: the fill-in "
        "bound of condensed blocks (default: the model's sparse pattern)",
    )
    ap.add_argument(
        "--blocks-after",
        type=int,
        default=QUAD_PLANNER_SETTINGS.blocks_after_step,
        metavar="STEPS",
        help="condensed blocks in the quadrotor QPs after this many single steps (PlannerSettings."
        "blocks_after_step, at least 10; 0: none, eq. 8 as written; "
        f"default {QUAD_PLANNER_SETTINGS.blocks_after_step}, the companion's)",
    )
    ap.add_argument(
        "--block-steps",
        type=int,
        default=QUAD_PLANNER_SETTINGS.block_steps,
        metavar="N",
        help=f"model steps per condensed block (default {QUAD_PLANNER_SETTINGS.block_steps})",
    )
    ap.add_argument(
        "--cartpole-blocks-after",
        type=int,
        default=0,
        metavar="STEPS",
        help="condensed blocks in the cart pole's QPs after this many single steps (default 0: none, "
        "eq. 8 as written, as the paper's experiment plans it; at least 10 otherwise)",
    )
    ap.add_argument(
        "--cartpole-block-steps", type=int, default=3, metavar="N", help="model steps per cart pole block (default 3)"
    )
    args = ap.parse_args()
    if 0 < args.cartpole_blocks_after < 10 or not 1 <= args.cartpole_block_steps <= 10:
        ap.error("--cartpole-blocks-after takes 0 (no blocks) or at least 10 steps, --cartpole-block-steps 1..10")
    if 0 < args.blocks_after < 10 or not 1 <= args.block_steps <= 10:
        ap.error("--blocks-after takes 0 (no blocks) or at least 10 steps, --block-steps 1..10")
    if not 10 <= args.quad_horizon <= 400:
        ap.error("--quad-horizon takes 10..400 steps")
    if not 0.0 <= args.state_age <= 1.0:
        ap.error("--state-age takes 0..1 s")
    if not args.cpu_slowdown >= 1.0:
        ap.error("--cpu-slowdown must be >= 1")
    SLOWDOWN[0] = args.cpu_slowdown
    if args.cpu >= 0 and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {args.cpu})

    result = {"horizon": 100, "num_linearizations": 4, "runs": args.runs, "budget_fraction": args.budget}
    result["cpu_slowdown"] = args.cpu_slowdown
    result["state_age_s"] = args.state_age
    result["quad_horizon"] = args.quad_horizon
    result["quad_dense_dynamics"] = args.dense_dynamics
    result["cartpole_stage_steps"] = list(cartpole_settings(args).stage_steps(100))
    result["quad_blocks_after_step"] = args.blocks_after
    result["quad_block_steps"] = args.block_steps
    cp_problem = cartpole_problem()
    quad_problem = quadrotor_problem(horizon=args.quad_horizon, speed_shape=args.speed_shape)
    quad_truth = QuadLateralModel(substeps=10)
    # the GP models' plant: the truth carrying the target history the models take as states
    history = not args.no_target_history
    result["quad_gp_target_history"] = history
    gp_truth = WithTargetHistory(quad_truth) if history else quad_truth
    gp_layout = quadrotor_layout(target_history=history)
    gp_problem = quadrotor_problem(args.quad_horizon, speed_shape=args.speed_shape, state_names=gp_layout.state_names)
    if args.only == "companion":
        X, A, Xn = quad_excitation(gp_truth, args.quad_samples, args.seed)
        quad_gp = train_dynamics(gp_layout, X, A, Xn, settings_for("quadrotor", seed=args.seed))
        result.update(bench_quad_companion(args, quad_gp, quad_truth, gp_problem))
        print(json.dumps(result))
        return

    t = time.perf_counter()
    S, U = random_force_episodes(CartPoleEnv(), 40, seed=args.seed)
    result.update(bench_cartpole(args, "analytic_", CartPoleModel(), cp_problem))
    # the FITC model sees what an agent has after a few episodes: bootstrap data plus controlled flight
    planner = SqpPlanner(cp_problem, CartPoleModel())
    for k in range(3):
        env = CartPoleEnv()
        x, _ = env.reset(seed=100 + k)
        states, actions = [x], []
        for _ in range(150):
            a = planner.plan(x, cartpole_objective()).action
            x, *_ = env.step(a)
            actions.append(a)
            states.append(x)
        actions.append([0.0])
        S.append(np.array(states))
        U.append(np.array(actions))
    X = np.concatenate([s[:-1] for s in S])
    A = np.concatenate([u[:-1] for u in U])
    Xn = np.concatenate([s[1:] for s in S])
    # each GP trained as `autopilot train` trains it for its preset (the preset's objective and prior mean)
    cp_gp = train_dynamics(cartpole_layout("ard"), X, A, Xn, settings_for("cartpole", seed=args.seed))
    result["cartpole_gp_train_samples"] = len(X)
    result.update(bench_cartpole(args, "", cp_gp, cp_problem))
    log(f"cart pole done in {time.perf_counter() - t:.0f} s")

    t = time.perf_counter()
    result.update(bench_quad(args, "analytic_", QuadLateralModel(), quad_truth, quad_problem))
    X, A, Xn = quad_excitation(gp_truth, args.quad_samples, args.seed)
    t_train = time.perf_counter()
    quad_gp = train_dynamics(gp_layout, X, A, Xn, settings_for("quadrotor", seed=args.seed))
    result["quad_gp_train_samples"] = len(X)
    result["quad_gp_train_s"] = time.perf_counter() - t_train
    result.update(bench_quad(args, "", quad_gp, gp_truth, gp_problem))
    result.update(bench_quad_companion(args, quad_gp, quad_truth, gp_problem))
    log(f"quadrotor done in {time.perf_counter() - t:.0f} s")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
