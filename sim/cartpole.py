"""The extended cart pole of the paper, Gymnasium-shaped.

Classic cart pole dynamics (Barto, Sutton and Anderson 1983, as in gymnasium's
`classic_control/cartpole.py`), Euler-integrated, with a continuous force action.

State: [x_m, xdot_mps, theta_rad, thetadot_radps]; theta = 0 is upright, positive clockwise.
Action: [force_n], clipped to [-force_max_n, force_max_n].
Start: x uniform in [-1, 1] m, theta uniform in [-10, 10] deg, velocities zero.
Reward: -(x - target_x_m)^2 (the paper's utility).
Terminated: |x| >= 2.4 m or |theta| >= 12 deg (a failure). Truncated: after max_steps steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autopilot.vocabulary import CARTPOLE_DT_S


@dataclass(frozen=True)
class CartPoleParams:
    gravity_mps2: float = 9.8
    cart_mass_kg: float = 1.0
    pole_mass_kg: float = 0.1
    pole_half_length_m: float = 0.5  # distance from the pivot to the pole's centre of mass
    force_max_n: float = 10.0  # the action is clipped to +-force_max_n
    dt_s: float = CARTPOLE_DT_S  # Euler step
    x_limit_m: float = 2.4  # |x| >= this ends the episode as a failure
    theta_limit_rad: float = float(np.deg2rad(12.0))  # |theta| >= this ends the episode as a failure
    start_x_m: float = 1.0  # start x is uniform in [-start_x_m, start_x_m]
    start_theta_rad: float = float(np.deg2rad(10.0))  # start theta uniform in [-this, this]
    max_steps: int = 200  # episode length
    target_x_m: float = 0.0  # the utility's target position

    def __post_init__(self) -> None:
        if self.dt_s <= 0 or self.max_steps < 1 or self.force_max_n <= 0:
            raise ValueError("dt_s, max_steps and force_max_n must be positive")


def cartpole_derivatives(theta, theta_dot, force_n, p: CartPoleParams):
    """(x acceleration m/s^2, theta acceleration rad/s^2) of the classic equations.

    Works elementwise on floats or arrays (real or complex, for complex-step Jacobians).
    """
    total = p.cart_mass_kg + p.pole_mass_kg
    pml = p.pole_mass_kg * p.pole_half_length_m
    sin, cos = np.sin(theta), np.cos(theta)
    temp = (force_n + pml * theta_dot**2 * sin) / total
    theta_acc = (p.gravity_mps2 * sin - cos * temp) / (
        p.pole_half_length_m * (4.0 / 3.0 - p.pole_mass_kg * cos**2 / total)
    )
    x_acc = temp - pml * theta_acc * cos / total
    return x_acc, theta_acc


class CartPoleEnv:
    """Gymnasium-shaped extended cart pole: `reset(seed=...)`, `step(action)`."""

    state_names = ("x_m", "xdot_mps", "theta_rad", "thetadot_radps")
    action_names = ("force_n",)

    def __init__(self, params: CartPoleParams = CartPoleParams()) -> None:
        self.params = params
        self.state = np.zeros(4)
        self.steps = 0
        self._rng = np.random.default_rng()

    def reset(self, *, seed: int | None = None, state: NDArray | None = None) -> tuple[NDArray, dict]:
        """Random start (or the given `state`); returns (observation, info)."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        p = self.params
        if state is None:
            x = self._rng.uniform(-p.start_x_m, p.start_x_m)
            th = self._rng.uniform(-p.start_theta_rad, p.start_theta_rad)
            state = np.array([x, 0.0, th, 0.0])
        self.state = np.asarray(state, dtype=float).copy()
        self.steps = 0
        return self.state.copy(), {}

    def step(self, action) -> tuple[NDArray, float, bool, bool, dict]:
        p = self.params
        force = float(np.clip(np.asarray(action, dtype=float).reshape(-1)[0], -p.force_max_n, p.force_max_n))
        if not np.isfinite(force):
            raise ValueError(f"cart pole action must be finite, got {action!r}")
        x_acc, theta_acc = cartpole_derivatives(self.state[2], self.state[3], force, p)
        x, x_dot, th, th_dot = self.state
        self.state = np.array(
            [x + p.dt_s * x_dot, x_dot + p.dt_s * x_acc, th + p.dt_s * th_dot, th_dot + p.dt_s * theta_acc]
        )
        self.steps += 1
        terminated = bool(abs(self.state[0]) >= p.x_limit_m or abs(self.state[2]) >= p.theta_limit_rad)
        truncated = self.steps >= p.max_steps and not terminated
        reward = -float((self.state[0] - p.target_x_m) ** 2)
        return self.state.copy(), reward, terminated, truncated, {"force_n": force}
