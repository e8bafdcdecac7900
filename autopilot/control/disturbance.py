"""What the model gets wrong, estimated every cycle, and what the planner does about it.

- `DisturbanceEstimator` (offset-free MPC): the model's one-step prediction error on chosen
  states (the quadrotor's velocities: a steady wind, a payload, a trim the collection did not
  see), exponentially filtered, bounded. The planner adds it to every prediction over the
  horizon, x_{t+1} = f(x_t, a_t) + d, so a constant model error leaves no steady offset.
- `uncertainty_margins`: the GP's predictive standard deviation along the planned trajectory,
  propagated over the horizon, as per-stage tightening of the velocity box and the fence rows
  (beyond the paper, which tightens by a fixed margin).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


class DisturbanceEstimator:
    """d_k = d_{k-1} + alpha (e_k - d_{k-1}), e_k = x_k - f(x_{k-1}, a_{k-1}) on `states` (indices).

    An exponential filter with time constant `time_constant_s` (alpha = dt / (tau + dt)): the
    velocity estimate's noise (a few mm/s per step) and gusts shorter than tau average out,
    a steady wind is taken up in about 3 tau. Each component is bounded by `bound` (state
    units per step). `reset()` when the model changes or the vehicle was flown by something
    else (a hold, a link loss): the previous (x, a) then no longer explains x_k.
    A non-finite prediction or measurement leaves d as it was (never flies on a broken number).
    """

    def __init__(self, p: int, states, dt_s: float, time_constant_s: float = 1.0, bound=0.02) -> None:
        if not (time_constant_s > 0 and dt_s > 0):
            raise ValueError("time constant and dt must be positive")
        self.p, self.states = p, np.asarray(states, dtype=int)
        self.alpha = dt_s / (time_constant_s + dt_s)
        self.bound = np.broadcast_to(np.asarray(bound, dtype=float), self.states.shape).copy()
        self.d = np.zeros(p)
        self._predicted: NDArray | None = None  # f(x_{k-1}, a_{k-1}) without d
        self.last_error = np.full(len(self.states), math.nan)

    def reset(self) -> None:
        self.d[:] = 0.0
        self._predicted = None

    def update(self, x: NDArray) -> NDArray:
        """Take the measured state x_k; returns d [p] for this cycle's plan."""
        if self._predicted is not None and np.isfinite(x).all():
            e = np.asarray(x, dtype=float)[self.states] - self._predicted[self.states]
            self.last_error = e
            s = self.states
            self.d[s] = np.clip(self.d[s] + self.alpha * (e - self.d[s]), -self.bound, self.bound)
        self._predicted = None
        return self.d.copy()

    def predicted(self, x_next: NDArray) -> None:
        """The model's own prediction f(x_k, a_k) (without d) of the next state, for the next update."""
        self._predicted = np.asarray(x_next, dtype=float) if np.isfinite(x_next).all() else None


@dataclass(frozen=True)
class UncertaintyMargins:
    """How the GP's uncertainty tightens the constraints: k sigma, above the fixed floors."""

    k_sigma: float = 2.0  # one-sided ~98 % if the errors were Gaussian
    speed_floor_mps: float = 0.08  # the planner's fixed velocity margin (`planning.planner_for`)
    fence_floor_m: float = 0.1  # the planner's fixed fence margin
    speed_cap_mps: float = 0.3  # never tighten the velocity box by more than this ...
    fence_cap_m: float = 1.0  # ... or the fence


def uncertainty_margins(
    sigma_next: NDArray,
    velocity: slice,
    dt_s: float,
    fence_rows: NDArray | None = None,
    rules: UncertaintyMargins = UncertaintyMargins(),
) -> tuple[NDArray, NDArray | None]:
    """(state margin [T, p], fence-row margin [T, ng] or None) beyond the planner's fixed margins.

    `sigma_next` [T, p]: the model's predictive std of x_{t+1} at (x_t, a_t) along the plan (the
    GP's latent std, without its observation noise: what the model does not know). The
    one-step velocity errors are taken as independent, so the velocity std after t steps is
    sigma_v(t) = sqrt(sum_{s<t} sigma_s^2) (a random walk; a model error correlated along the
    trajectory is what the disturbance estimate takes up), and the position std integrates it,
    sigma_p(t) = dt sum_{s<t} sigma_v(s). The margin at stage t is k sigma, minus the fixed floor
    already in the bounds, capped: where the model is sure the box is the paper's, where it is
    not the plan keeps away from the bounds.
    `fence_rows` [ng, 2]: the fence rows' coefficients on the position (their norms scale it).
    """
    T, p = sigma_next.shape
    sv = np.sqrt(np.cumsum(sigma_next[:, velocity] ** 2, axis=0))  # [T, 2]: std of v_{t+1}
    state_margin = np.zeros((T, p))
    state_margin[:, velocity] = np.clip(rules.k_sigma * sv - rules.speed_floor_mps, 0.0, rules.speed_cap_mps)
    row_margin = None
    if fence_rows is not None and len(fence_rows):
        # the std of x_t (rows act on stages 0..T-1): x_0 is measured, x_t integrates v_1..v_t
        sp = np.vstack([np.zeros((1, sv.shape[1])), dt_s * np.cumsum(sv, axis=0)[:-1]])  # [T, 2]
        along = np.sqrt((np.asarray(fence_rows) ** 2) @ (sp**2).T).T  # [T, ng]: std along each row's normal
        row_margin = np.clip(rules.k_sigma * along - rules.fence_floor_m, 0.0, rules.fence_cap_m)
    return state_margin, row_margin
