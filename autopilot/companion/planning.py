"""The SQP planner for a learned quadrotor model: limits from the model's training data, the fence
as linear constraints. Used by `fly` and by the model check."""

from __future__ import annotations

from autopilot.companion.missions import Fence
from autopilot.control.presets import QUAD_PLANNER_SETTINGS, quadrotor_problem
from autopilot.control.sqp import SqpPlanner
from autopilot.geometry import heading_rotation
from autopilot.vocabulary import PITCH, PITCH_RATE, PITCH_TARGET, ROLL, ROLL_RATE, ROLL_TARGET

# the plan's margin below the speed limit (the paper's margin of error for model and observation).
# With the target history 0.04 flew at most 1.01 m/s true, but the monitor's trend rule (above the
# limit by 0.05 and tilted outwards, which cruising against drag also is) then held a normal flight
# on ArduCopter's own physics at 1.06 m/s measured: the monitor does not allow less (docs/quadrotor.md)
SPEED_MARGIN_MPS = 0.08


def planner_for(
    model,
    heading_rad: float,
    fence: Fence | None,
    speed_limit_mps: float = 1.0,
    speed_margin_mps: float = SPEED_MARGIN_MPS,
    fence_margin_m: float = 0.1,
    speed_shape: str = "box",
):
    """The SQP planner on the learned model: the speed limit (`speed_shape` "box": |vx|, |vy| in the
    heading frame, the paper's; "disk": the horizontal speed) less `speed_margin_mps`, angle, rate
    and action limits within the region the training data covered, and the fence as linear
    constraints in the heading frame. The QP condenses the horizon's later steps into blocks
    (`QUAD_PLANNER_SETTINGS`)."""
    lo, hi = model.data_min, model.data_max  # over [states, actions]
    sym = lambda i: float(min(-lo[i], hi[i]))  # noqa: E731  (largest symmetric range the data covers)
    act = model.layout.p  # actions follow the states
    tilt = min(0.35, sym(ROLL), sym(PITCH))
    rate = min(3.0, sym(ROLL_RATE), sym(PITCH_RATE))
    action = min(0.35, sym(act + ROLL_TARGET), sym(act + PITCH_TARGET))
    if min(tilt, rate, action) <= 0.02:
        raise ValueError("the model's training data barely moved the vehicle (angles, rates or targets near 0)")
    rows = None
    if fence is not None:
        rows = (fence.A @ heading_rotation(heading_rad), fence.b - fence_margin_m)  # A @ [N, E] = A R @ [x, y]
    problem = quadrotor_problem(
        speed_limit_mps=speed_limit_mps,
        speed_margin_mps=speed_margin_mps,
        tilt_limit_rad=tilt,
        rate_limit_radps=rate,
        action_limit_rad=action,
        position_rows=rows,
        speed_shape=speed_shape,
        state_names=model.layout.state_names,
    )
    return SqpPlanner(problem, model, QUAD_PLANNER_SETTINGS)
