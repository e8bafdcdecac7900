"""The model check before flight: can this learned quadrotor model be trusted to fly a mission?

`check_model` runs the data checks of `autopilot.learning.check` (control effectiveness, length-
scales, held-out k-step error) and a closed-loop flight of the planner against the model itself:
the paper's rectangle (+-2, +-3) m inside the fence (-3, 3, -4, 4) m, no vehicle, no deadline
(deterministic). A planner that cannot keep its own model inside the velocity box and the fence
will not keep a real vehicle there. `autopilot train` stores the report in the model file;
`autopilot fly` refuses a model whose report failed or is missing (`--force` overrides).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from autopilot.companion.controllers import WaypointController
from autopilot.companion.estimate import QuadState
from autopilot.companion.missions import Fence, Waypoint
from autopilot.companion.monitor import MonitorLimits
from autopilot.companion.planning import planner_for
from autopilot.geometry import distance_outside_polygon
from autopilot.learning.check import CheckLimits, effectiveness, heldout_error, lengthscales
from autopilot.learning.dynamics import DynamicsModel
from autopilot.outcomes import AtEnd, PlanStatus
from autopilot.vocabulary import POSITION, QUAD_STATES, RECTANGLE_FENCE_M, RECTANGLE_NE_M, VELOCITY

CHECK_WAYPOINTS_M = RECTANGLE_NE_M  # north, east from the start
CHECK_FENCE_M = RECTANGLE_FENCE_M  # north min, max, east min, max
SPEED_TOLERANCE_MPS = 0.05  # above the 1 m/s box, as the flight tests allow


def closed_loop(
    model: DynamicsModel,
    waypoints_m=CHECK_WAYPOINTS_M,
    fence_m=CHECK_FENCE_M,
    speed_limit_mps: float = 1.0,
    max_cycles: int = 2000,
    tolerance_m: float = 0.1,
) -> tuple[dict, list[str]]:
    """Fly the planner against the model (heading north, from rest at the origin: x, y = north, east),
    as `autopilot fly` flies it: its WaypointController (weights, near-waypoint objective, offset-free
    estimate, uncertainty tightening), without a deadline."""
    fence = Fence.box(*fence_m)
    planner = planner_for(model, 0.0, fence, speed_limit_mps=speed_limit_mps)
    mission = [Waypoint(n, e) for n, e in waypoints_m]
    controller = WaypointController(planner, mission, 0.0, 2.0, AtEnd.LAND, tolerance_m, budget_s=None, model=model)
    x = np.zeros(model.layout.p)  # the model's state: the 8 measured ones and its target history
    max_speed, outside, relaxed, fallbacks, cycles = 0.0, 0.0, 0, 0, 0
    for cycles in range(1, max_cycles + 1):  # noqa: B007  (the count is reported)
        action, report = controller.step(QuadState(cycles * planner.problem.dt_s, x, 2.0, 0.0, 0.0), cycles)
        if controller.done:
            break
        relaxed += report.status == PlanStatus.RELAXED
        fallbacks += report.status == PlanStatus.FALLBACK
        x = model.step(x, np.asarray(action, dtype=float))
        if not np.all(np.isfinite(x)):
            break
        max_speed = max(max_speed, float(np.max(np.abs(x[VELOCITY]))))
        outside = max(outside, float(distance_outside_polygon(fence.vertices, x[POSITION])[0]))
    reached = len(mission) if controller.finished else controller.index
    report = {
        "waypoints_reached": reached,
        "waypoints_total": len(waypoints_m),
        "cycles": cycles,
        "max_speed_mps": max_speed,
        "fence_breach_m": outside,
        "relaxed_cycles": relaxed,
        "fallback_cycles": fallbacks,
    }
    reasons = []
    if reached < len(waypoints_m):
        reasons.append(f"flown against itself, the planner reached {reached} of {len(waypoints_m)} waypoints")
    if max_speed > speed_limit_mps + SPEED_TOLERANCE_MPS:
        reasons.append(f"flown against itself, the planner reached {max_speed:.2f} m/s (box {speed_limit_mps} m/s)")
    if outside > 0.0:
        reasons.append(f"flown against itself, the planner left the fence by {outside:.2f} m")
    return report, reasons


def check_model(
    model: DynamicsModel,
    X: NDArray,
    A: NDArray,
    held_states: list[NDArray] | None = None,
    held_actions: list[NDArray] | None = None,
    limits: CheckLimits = CheckLimits(),
    fly: bool = True,
) -> dict:
    """The whole check as one JSON-able report: {"passed", "reasons", "effectiveness", ...}."""
    report: dict = {}
    reasons: list[str] = []
    report["effectiveness"], r = effectiveness(model, X, A, limits)
    reasons += r
    report["lengthscales"], r = lengthscales(model, limits)
    reasons += r
    if held_states:
        judged = ("vx_mps", "vy_mps") if _quadrotor(model) else None
        report["heldout"], r = heldout_error(model, held_states, held_actions, limits, judged)
        reasons += r
    if fly and _quadrotor(model):
        report["closed_loop"], r = closed_loop(model)
        reasons += r
    fractions = [e["sign_ok_fraction"] for e in report["effectiveness"].values()]
    report["effectiveness_sign_ok_fraction"] = min(fractions) if fractions else None
    report["passed"] = not reasons
    report["reasons"] = reasons
    return report


def _quadrotor(model: DynamicsModel) -> bool:
    """A quadrotor model: its states start with QUAD_STATES (a target history may follow)."""
    return model.layout.state_names[: len(QUAD_STATES)] == QUAD_STATES


def refusal(model: DynamicsModel) -> str | None:
    """Why `fly` should not fly this model (None: it passed its check)."""
    check = model.check
    if check is None:
        return "the model file has no model check (trained by an older version): train it again with autopilot train"
    if not check.get("passed", False):
        return "the model failed its check: " + "; ".join(check.get("reasons", ["(no reason recorded)"]))
    return None


def speed_refusal(model: DynamicsModel, speed_limit_mps: float) -> str | None:
    """Why `fly` should not fly this model under `speed_limit_mps` (None: it may): the safety monitor
    takes the vehicle from a model outside the range its data covered, widened by
    `MonitorLimits.data_margin` of its span; a speed limit beyond that, in any of the four directions
    of vx and vy, is a flight the monitor would hold before it reaches its speed."""
    lo, hi = model.data_min, model.data_max
    margin = MonitorLimits().data_margin
    axes = (QUAD_STATES.index("vx_mps"), QUAD_STATES.index("vy_mps"))
    covered_mps = float(min(min(-lo[i], hi[i]) for i in axes))
    held_mps = float(min(min(-lo[i], hi[i]) + margin * (hi[i] - lo[i]) for i in axes))
    if speed_limit_mps <= held_mps:
        return None
    return (
        f"its training data reached {max(covered_mps, 0.0):.2f} m/s on each axis, so the safety monitor would take "
        f"the vehicle from it at {max(held_mps, 0.0):.2f} m/s (outside the data), below the {speed_limit_mps:g} m/s "
        f"speed limit. Collect data that flies that fast first: autopilot collect --speed-limit {speed_limit_mps:g}"
    )
