"""The paper's two planning problems, with the constraints taken from the problem statements."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from autopilot.control.problem import Objective, PlannerProblem, PlannerSettings
from autopilot.vocabulary import (
    CARTPOLE_ACTIONS,
    CARTPOLE_DT_S,
    CARTPOLE_STATES,
    POSITION,
    QUAD_ACTIONS,
    QUAD_DT_S,
    QUAD_STATES,
)

INF = np.inf
SPEED_SHAPES = ("box", "disk")  # |vx|, |vy| <= v in the heading frame (the paper's), or |v| <= v
# the quadrotor's planner: the horizon's first 0.8 s (20 steps) one QP stage per step, the other 80
# steps condensed four to a QP stage: 40 stages for the same 100 steps, a cycle about half as long
# (docs/companion_computer.md, "Condensed blocks"; 25 + blocks of 3, 50 stages, until 2026-12-18)
QUAD_PLANNER_SETTINGS = PlannerSettings(blocks_after_step=20, block_steps=4)


def speed_limit_of(problem: PlannerProblem) -> tuple[float, str]:
    """(the speed limit in m/s, its shape) of a quadrotor problem."""
    if problem.speed_cone is not None:
        return float(problem.speed_cone_limit), "disk"
    return float(problem.state_upper[QUAD_STATES.index("vx_mps")]), "box"


def cartpole_problem(horizon: int = 100, x_limit_m: float = 2.4, theta_limit_deg: float = 12.0) -> PlannerProblem:
    """|x| < 2.4 m, |theta| < 12 deg, |force| <= 10 N; terminal bounds tightened by a small margin."""
    th = float(np.deg2rad(theta_limit_deg))
    return PlannerProblem(
        CARTPOLE_STATES,
        CARTPOLE_ACTIONS,
        horizon=horizon,
        dt_s=CARTPOLE_DT_S,
        state_lower=[-x_limit_m, -INF, -th, -INF],
        state_upper=[x_limit_m, INF, th, INF],
        action_lower=[-10.0],
        action_upper=[10.0],
        stage_margin=[0.01, 0.0, np.deg2rad(0.2), 0.0],
        terminal_margin=[0.05, 0.0, np.deg2rad(1.0), 0.0],
    )


def cartpole_objective(target_x_m: float = 0.0) -> Objective:
    """The paper's utility -(x - target)^2, with a tiny force cost for a well-posed QP."""
    return Objective(
        target_state=[target_x_m, 0.0, 0.0, 0.0], state_weights=[1.0, 0.0, 0.0, 0.0], action_weights=[1e-4]
    )


def quadrotor_problem(
    horizon: int = 100,
    speed_limit_mps: float = 1.0,
    tilt_limit_rad: float = 0.35,
    rate_limit_radps: float = 3.0,
    speed_margin_mps: float = 0.005,
    action_limit_rad: float | None = None,
    position_rows: tuple[NDArray, NDArray] | None = None,
    speed_shape: str = "box",
    state_names: tuple[str, ...] = QUAD_STATES,
) -> PlannerProblem:
    """The paper's indoor box |vx|, |vy| <= 1 m/s, plus limits on angles, rates and attitude targets.
    `speed_shape` "disk": the horizontal speed |(vx, vy)| <= `speed_limit_mps` instead, a second-order
    cone (the same in every direction, where the box allows sqrt 2 times it along a diagonal).

    The velocity bounds are tightened at every stage by `speed_margin_mps` (the paper's margin of
    error for model and observation error) and twice that at the terminal stage.
    `action_limit_rad` (default: the tilt limit) bounds the attitude targets, e.g. to the range the
    training data covered; `position_rows` = (P [r, 2], c [r]) adds the linear constraints
    P @ [x_m, y_m] <= c on every stage (a geofence in the heading frame). `state_names`: the model's
    states, QUAD_STATES first (states after them, such as the target history, are unbounded).
    """
    if tuple(state_names[: len(QUAD_STATES)]) != QUAD_STATES:
        raise ValueError(f"a quadrotor problem's states start with {QUAD_STATES}, got {state_names}")
    extra = len(state_names) - len(QUAD_STATES)
    if speed_shape not in SPEED_SHAPES:
        raise ValueError(f"speed_shape is one of {SPEED_SHAPES}, not {speed_shape!r}")
    v, a, r = speed_limit_mps, tilt_limit_rad, rate_limit_radps
    disk = speed_shape == "disk"
    vb = INF if disk else v  # the disk bounds the norm, not each axis
    u = a if action_limit_rad is None else min(a, action_limit_rad)
    G_x = g = None
    if position_rows is not None:
        P, c = (np.asarray(m, dtype=float) for m in position_rows)
        G_x = np.zeros((len(c), len(state_names)))
        G_x[:, POSITION] = P
        g = -c
    return PlannerProblem(
        tuple(state_names),
        QUAD_ACTIONS,
        horizon=horizon,
        dt_s=QUAD_DT_S,
        state_lower=[-a, -a, -r, -r, -vb, -vb, -INF, -INF] + [-INF] * extra,
        state_upper=[a, a, r, r, vb, vb, INF, INF] + [INF] * extra,
        action_lower=[-u, -u],
        action_upper=[u, u],
        stage_margin=[0, 0, 0, 0, speed_margin_mps, speed_margin_mps, 0, 0] + [0] * extra,
        terminal_margin=[0, 0, 0, 0, speed_margin_mps, speed_margin_mps, 0, 0] + [0] * extra,
        G_x=G_x,
        g=g,
        speed_cone=("vx_mps", "vy_mps") if disk else None,
        speed_cone_limit=v if disk else INF,
    )


def waypoint_objective(
    x_m: float,
    y_m: float,
    velocity_weight: float = 0.0,
    rate_weight: float = 1.0,
    position_weight: float = 1.0,
    num_states: int = len(QUAD_STATES),
) -> Objective:
    """Reward proportional to minus the squared distance to a target point (x forward, y right).

    `velocity_weight` (s^2) adds -|v|^2 times it: damping that makes the plan arrive slower
    (less overshoot when the next waypoint turns the path); `rate_weight` penalizes changes of
    the attitude targets between steps (smoothness); `position_weight` scales the distance term.
    `num_states`: the model's (states after QUAD_STATES are free)."""
    w = velocity_weight
    free = [0] * (num_states - len(QUAD_STATES))
    return Objective(
        target_state=[0, 0, 0, 0, 0, 0, x_m, y_m] + free,
        state_weights=[0, 0, 0, 0, w, w, position_weight, position_weight] + free,
        action_weights=[0.1, 0.1],
        rate_weights=[rate_weight, rate_weight],
    )
