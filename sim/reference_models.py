"""Analytic models of the paper's two systems, with the planner's model interface.

They are the truth in closed-loop benchmarks and the test doubles of the planner: each has
`predict(X, A)`, `linearize(X, A)` (exact Jacobians by complex-step differentiation) and
`jacobian_pattern()`, like `autopilot.learning.dynamics.DynamicsModel`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autopilot.geometry import GRAVITY_MPS2
from autopilot.vocabulary import (
    CARTPOLE_ACTIONS,
    CARTPOLE_STATES,
    PITCH,
    PITCH_RATE,
    PITCH_TARGET,
    QUAD_ACTIONS,
    QUAD_DT_S,
    QUAD_STATES,
    QUAD_TARGET_HISTORY,
    ROLL,
    ROLL_RATE,
    ROLL_TARGET,
    VX,
    VY,
)
from sim.cartpole import CartPoleParams, cartpole_derivatives


class AnalyticModel:
    """Base: subclasses name their `params_type` (a dataclass with `dt_s`) and define `derivatives(X, A)`
    -> dX/dt [T, p]; Euler steps of `dt_s`."""

    state_names: tuple[str, ...] = ()
    action_names: tuple[str, ...] = ()
    params_type: type

    def __init__(self, params=None, substeps: int = 1) -> None:
        self.params = self.params_type() if params is None else params
        self.dt_s, self.substeps = self.params.dt_s, substeps

    def derivatives(self, X, A):  # pragma: no cover - abstract
        raise NotImplementedError

    def predict(self, X: NDArray, A: NDArray) -> NDArray:
        """Next states [T, p]: `substeps` Euler steps of dt_s / substeps (works on complex input)."""
        h = self.dt_s / self.substeps
        for _ in range(self.substeps):
            X = X + h * self.derivatives(X, A)
        return X

    def linearize(self, X: NDArray, A: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """F_x [T, p, p], F_a [T, p, q], f [T, p] by complex-step differentiation (exact to rounding)."""
        X, A = np.asarray(X, dtype=float), np.asarray(A, dtype=float)
        T, p = X.shape
        q = A.shape[1]
        h = 1e-30
        J = np.empty((T, p, p + q))
        Xc, Ac = X.astype(complex), A.astype(complex)
        for k in range(p + q):
            if k < p:
                Xc[:, k] += 1j * h
                J[:, :, k] = self.predict(Xc, Ac).imag / h
                Xc[:, k] = X[:, k]
            else:
                Ac[:, k - p] += 1j * h
                J[:, :, k] = self.predict(Xc, Ac).imag / h
                Ac[:, k - p] = A[:, k - p]
        return J[:, :, :p], J[:, :, p:], self.predict(X, A)

    def jacobian_pattern(self) -> NDArray:
        """Structural nonzeros [p, p + q] found by linearizing at random points."""
        rng = np.random.default_rng(0)
        p, q = len(self.state_names), len(self.action_names)
        Fx, Fa, _ = self.linearize(rng.normal(size=(8, p)) * 0.3, rng.normal(size=(8, q)) * 0.3)
        return np.any(np.concatenate([Fx, Fa], axis=2) != 0.0, axis=0)


class CartPoleModel(AnalyticModel):
    """The cart pole's classic equations (as `sim.cartpole`), state [x, xdot, theta, thetadot]."""

    state_names = CARTPOLE_STATES
    action_names = CARTPOLE_ACTIONS
    params_type = CartPoleParams

    def derivatives(self, X, A):
        x_acc, theta_acc = cartpole_derivatives(X[:, 2], X[:, 3], A[:, 0], self.params)
        return np.stack([X[:, 1], x_acc, X[:, 3], theta_acc], axis=1)


@dataclass(frozen=True)
class QuadParams:
    """The quadrotor reference problem's lateral dynamics (see shared toolchain facts)."""

    attitude_wn_radps: float = 12.0  # natural frequency of the attitude response
    attitude_zeta: float = 0.8  # damping ratio of the attitude response
    drag_per_s: float = 0.3  # linear drag on the lateral velocities
    dt_s: float = QUAD_DT_S  # control step


class QuadLateralModel(AnalyticModel):
    """State [roll, pitch, roll rate, pitch rate, vx, vy, x, y], actions [roll, pitch targets].

    Attitude: second-order response to the target; vx' = -g tan(pitch) - c vx,
    vy' = g tan(roll) / cos(pitch) - c vy (x forward, y right, pitch up positive).
    """

    state_names = QUAD_STATES
    action_names = QUAD_ACTIONS
    params_type = QuadParams

    def derivatives(self, X, A):
        p = self.params
        wn2, c2 = p.attitude_wn_radps**2, 2.0 * p.attitude_zeta * p.attitude_wn_radps
        roll, pitch, roll_rate, pitch_rate, vx, vy = (X[:, i] for i in (ROLL, PITCH, ROLL_RATE, PITCH_RATE, VX, VY))
        roll_acc = wn2 * (A[:, ROLL_TARGET] - roll) - c2 * roll_rate
        pitch_acc = wn2 * (A[:, PITCH_TARGET] - pitch) - c2 * pitch_rate
        ax = -GRAVITY_MPS2 * np.tan(pitch) - p.drag_per_s * vx
        ay = GRAVITY_MPS2 * np.tan(roll) / np.cos(pitch) - p.drag_per_s * vy
        return np.stack([roll_rate, pitch_rate, roll_acc, pitch_acc, ax, ay, vx, vy], axis=1)


class WithTargetHistory:
    """An 8-state quadrotor model (QUAD_STATES) that also carries the targets of the two periods
    before as states (QUAD_TARGET_HISTORY, shifted every step; its dynamics do not use them): the
    plant of a benchmark for a model with a target history (`quadrotor_layout()`)."""

    def __init__(self, model: AnalyticModel) -> None:
        self.model = model
        self.state_names = QUAD_STATES + QUAD_TARGET_HISTORY
        self.action_names, self.dt_s = model.action_names, model.dt_s

    def predict(self, X: NDArray, A: NDArray) -> NDArray:
        X, A = np.asarray(X), np.asarray(A)
        n = len(QUAD_STATES)
        return np.concatenate([self.model.predict(X[:, :n], A), A, X[:, n : n + len(QUAD_ACTIONS)]], axis=1)
