"""Rolling actions through a model, and the trivial planner that is the safety fallback."""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import NDArray

from autopilot.control.problem import Objective, Plan, PlannerProblem
from autopilot.outcomes import PlanStatus


def rollout(model, x0: NDArray, actions: NDArray, disturbance: NDArray | None = None) -> NDArray:
    """States [T + 1, p] from x0 [p] under actions [T, q] through `model.predict` (exact dynamics),
    plus `disturbance` [p] on every step when given.

    Uses the model's own `rollout` when it has one (the learned model's is much faster)."""
    if hasattr(model, "rollout"):
        return model.rollout(x0, actions) if disturbance is None else model.rollout(x0, actions, disturbance)
    d = 0.0 if disturbance is None else np.asarray(disturbance, dtype=float)
    X = np.empty((len(actions) + 1, len(x0)))
    X[0] = x0
    for t, a in enumerate(actions):
        X[t + 1] = model.predict(X[t : t + 1], a[None, :])[0] + d
    return X


class HoverPlanner:
    """Holds a fixed action (e.g. level attitude) for the whole horizon; status `fallback`.

    A safety fallback and a test double with the planner protocol. The plan's states are the
    model's rollout, so they satisfy its dynamics; the action is clipped to the bounds.
    """

    def __init__(self, problem: PlannerProblem, model, hover_action: NDArray | None = None) -> None:
        self.problem, self.model = problem, model
        a = np.zeros(problem.q) if hover_action is None else np.asarray(hover_action, dtype=float)
        self.hover_action = np.clip(a, problem.action_lower, problem.action_upper)

    def reset(self, horizon: int | None = None) -> None:
        pass

    def plan(self, state: NDArray, objective: Objective | None = None, deadline_s: float | None = None) -> Plan:
        t0 = time.perf_counter()
        x0 = np.asarray(state, dtype=float)
        if x0.shape != (self.problem.p,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"state must be {self.problem.p} finite numbers, got {state!r}")
        A = np.tile(self.hover_action, (self.problem.horizon, 1))
        X = rollout(self.model, x0, A)
        return Plan(states=X, actions=A, status=PlanStatus.FALLBACK, total_s=time.perf_counter() - t0, message="hover")
