"""A learned dynamics model x_{t+1} = E[p(x_{t+1} | x_t, a_t)], eq. (7) of the paper.

The model is a composition, described by names:
- each `LearnedRate` is one FITC GP that predicts the rate of change of one state,
  (x_{i,t+1} - x_{i,t}) / dt_s (an acceleration obtained by differencing), from its own
  selection of named state and action inputs (full ARD or manual variable selection);
- each kinematic pair (state, rate_state) is known physics, integrated by an explicit Euler
  step: x_{t+1} = x_t + dt_s * rate_t (positions from velocities, angles from rates).

Learned states are Euler-integrated too: x_{i,t+1} = x_{i,t} + dt_s * gp_i(z_t).
- each delay (state, source) is a known shift: x_{state,t+1} = z_{source,t}, a past action (or a
  past value of another state) carried as state, so that a GP can see what the vehicle is still
  executing (the quadrotor's previous attitude targets: the autopilot follows them late).

This is the seam with the planner: `linearize(X, A)` and `std(X, A)` over a whole trajectory.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from autopilot.learning.fitc import FitcPredictor, FitcSettings, fit_fitc
from autopilot.vocabulary import StateActionNames


@dataclass(frozen=True)
class LearnedRate:
    """One GP: predicts d(state)/dt by differencing, from the named inputs (states or actions)."""

    state: str
    inputs: tuple[str, ...]


@dataclass(frozen=True)
class DynamicsLayout(StateActionNames):
    """Names, time step and composition of a dynamics model. Names carry units (`x_m`, `force_n`)."""

    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    dt_s: float
    learned: tuple[LearnedRate, ...]
    kinematics: tuple[tuple[str, str], ...] = ()  # (state, rate_state): x' = x + dt_s * rate
    # (learned state, action, +1 or -1): the physically expected sign of d(rate of state)/d(action),
    # which the model check holds the trained GPs to (e.g. a roll target rolls the vehicle right)
    effects: tuple[tuple[str, str, int], ...] = ()
    # (state, source): x_{state,t+1} = the source (an action or a state) at t: a shift register;
    # a delay of a delayed state comes after that state's own
    delays: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        names = self.state_names + self.action_names
        if len(set(names)) != len(names):
            raise ValueError(f"state and action names must be unique, got {names}")
        if not (np.isfinite(self.dt_s) and self.dt_s > 0.0):
            raise ValueError(f"dt_s must be a positive number, got {self.dt_s}")
        covered = [r.state for r in self.learned] + [k for k, _ in self.kinematics] + [d for d, _ in self.delays]
        for name in covered:
            if name not in self.state_names:
                raise ValueError(f"unknown state name {name!r}; states are {self.state_names}")
        if sorted(covered) != sorted(self.state_names):
            missing = set(self.state_names) - set(covered)
            raise ValueError(
                f"every state must be learned or kinematic exactly once; missing {sorted(missing)}"
                if missing
                else f"a state is more than one of learned, kinematic, delayed or listed twice: {covered}"
            )
        delayed = [d for d, _ in self.delays]
        for k, (state, source) in enumerate(self.delays):
            if source not in names or source == state:
                raise ValueError(f"delay ({state!r}, {source!r}): the source must be another state or an action")
            if source in delayed[k:]:  # one order for every user: a copy after the delay it copies
                raise ValueError(f"delay ({state!r}, {source!r}): list the delay of {source!r} before it")
        for _, rate in self.kinematics:
            if rate not in self.state_names:
                raise ValueError(f"unknown rate state {rate!r} in kinematics; states are {self.state_names}")
        learned_inputs = {r.state: r.inputs for r in self.learned}
        for state, action, sign in self.effects:
            if action not in learned_inputs.get(state, ()) or sign not in (-1, 1) or action not in self.action_names:
                raise ValueError(f"effect ({state!r}, {action!r}, {sign}): needs a learned state, its input, +-1")
        for r in self.learned:
            if not r.inputs:
                raise ValueError(f"the GP for {r.state!r} has no inputs")
            for name in r.inputs:
                if name not in names:
                    raise ValueError(f"unknown input name {name!r} for the GP of {r.state!r}; known: {names}")

    def index(self, name: str) -> int:
        """Column of a name in the joint [state, action] vector."""
        return (self.state_names + self.action_names).index(name)

    def delayed_copies(self, name: str) -> tuple[str, ...]:
        """`name` and the delay states that carry its past values (name, its copy one step old, ...)."""
        out = [name]
        for state, source in self.delays:  # sources come first
            if source in out:
                out.append(state)
        return tuple(out)

    def to_dict(self) -> dict:
        return {
            "state_names": list(self.state_names),
            "action_names": list(self.action_names),
            "dt_s": self.dt_s,
            "learned": [{"state": r.state, "inputs": list(r.inputs)} for r in self.learned],
            "kinematics": [list(k) for k in self.kinematics],
            "effects": [list(e) for e in self.effects],
            "delays": [list(d) for d in self.delays],
        }

    @staticmethod
    def from_dict(d: dict) -> DynamicsLayout:
        return DynamicsLayout(
            state_names=tuple(d["state_names"]),
            action_names=tuple(d["action_names"]),
            dt_s=float(d["dt_s"]),
            learned=tuple(LearnedRate(r["state"], tuple(r["inputs"])) for r in d["learned"]),
            kinematics=tuple((k[0], k[1]) for k in d["kinematics"]),
            effects=tuple((e[0], e[1], int(e[2])) for e in d.get("effects", ())),
            delays=tuple((k[0], k[1]) for k in d.get("delays", ())),
        )


@dataclass(frozen=True)
class DynamicsModel:
    """Learned GPs plus Euler kinematics; predicts next states, Jacobians and uncertainty."""

    layout: DynamicsLayout
    gps: tuple[FitcPredictor, ...]  # one per layout.learned, same order
    data_min: NDArray  # [p + q] smallest value of each state and action in the training data
    data_max: NDArray  # [p + q] largest value
    check: dict | None = field(default=None, compare=False)  # the model check's report (see `autopilot train`)
    _cols: tuple[NDArray, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(self.gps) != len(self.layout.learned):
            raise ValueError(f"{len(self.layout.learned)} learned rates but {len(self.gps)} GPs")
        cols = tuple(np.array([self.layout.index(n) for n in r.inputs]) for r in self.layout.learned)
        for r, gp, c in zip(self.layout.learned, self.gps, cols):
            if gp.input_dim != len(c):
                raise ValueError(f"GP for {r.state!r} takes {gp.input_dim} inputs, layout says {len(c)}")
        object.__setattr__(self, "_cols", cols)

    def _joint(self, X: NDArray, A: NDArray) -> NDArray:
        return joint_inputs(self.layout, X, A)

    def step(self, x: NDArray, a: NDArray) -> NDArray:
        """Predicted next state [p] for one state x [p] and action a [q]."""
        return self.linearize(np.atleast_2d(x), np.atleast_2d(a))[2][0]

    def predict(self, X: NDArray, A: NDArray) -> NDArray:
        """Predicted next states [T, p] for states X [T, p] and actions A [T, q] (no Jacobians)."""
        Z = self._joint(X, A)
        return self._next_states(Z, self._stacked.kernel(Z)[1])

    def linearize(self, X: NDArray, A: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """Linearize the model along a trajectory.

        X [T, p] = x_0 .. x_{T-1}, A [T, q] = a_0 .. a_{T-1}. Returns F_x [T, p, p],
        F_a [T, p, q] and f [T, p], where f_t is the predicted next state at (x_t, a_t) and
        x_{t+1} ~ f_t + F_x,t dx_t + F_a,t da_t (the rows of eq. (8)).
        """
        Z = self._joint(X, A)
        T, p = X.shape
        dt, g = self.layout.dt_s, self._stacked
        u, k = g.kernel(Z)
        f = self._next_states(Z, k)
        J = np.zeros((T, p, Z.shape[1]))
        J[:, np.arange(p), np.arange(p)] = 1.0
        J[:, g.rows, :] += dt * g.jacobian(u, k).transpose(1, 0, 2)  # zero outside each GP's inputs
        kin_i, kin_j, delay_i, delay_j = self._known_indices
        J[:, kin_i, kin_j] += dt
        J[:, delay_i, delay_i] = 0.0
        J[:, delay_i, delay_j] = 1.0
        return J[:, :, :p], J[:, :, p:], f

    def _next_states(self, Z: NDArray, k: NDArray) -> NDArray:
        """The next states [N, p] at the checked joint inputs Z [N, p + q], given the stacked kernel k:
        the learned rates Euler-integrated, the kinematics, then the delays' shifts."""
        g, dt = self._stacked, self.layout.dt_s
        kin_i, kin_j, delay_i, delay_j = self._known_indices
        f = Z[:, : self.layout.p].copy()
        f[:, g.rows] += dt * g.rates(Z, k).T
        f[:, kin_i] += dt * Z[:, kin_j]
        f[:, delay_i] = Z[:, delay_j]
        return f

    def rollout(self, x0: NDArray, A: NDArray, disturbance: NDArray | None = None) -> NDArray:
        """States [T + 1, p] from x0 [p] under actions A [T, q]: the same as T calls of `predict`,
        with the inputs checked once (a fallback plan must be cheap: the planner keeps its time free
        in every cycle's budget); `disturbance` [p] is added to every predicted next state
        (the planner's offset-free correction)."""
        A = np.asarray(A, dtype=float)
        x0 = np.asarray(x0, dtype=float)
        joint_inputs(self.layout, x0[None, :], A[:1])  # shape and NaN checks
        if not np.isfinite(A).all():
            raise ValueError("actions contain NaN or inf")
        g, dt = self._stacked, self.layout.dt_s
        kin_i, kin_j, delay_i, delay_j = self._known_indices
        X = np.empty((len(A) + 1, self.layout.p))
        X[0] = x0
        for t in range(len(A)):  # `_next_states` on one point, in 1-D (the 2-D one costs a third more here)
            z = np.concatenate([X[t], A[t]])
            u = (z - g.mean) * g.inv_scale  # [G, p + q]: each GP's scaled inputs (0 where it has none)
            k = np.exp(-0.5 * ((g.U - u[:, None, :]) ** 2).sum(2))  # [G, m]
            nxt = X[t].copy()
            nxt[g.rows] += dt * (g.y_mean + g.y_std * ((g.w * k).sum(1) + g.lin_w @ z - g.lin_b))
            nxt[kin_i] += dt * z[kin_j]
            nxt[delay_i] = z[delay_j]
            X[t + 1] = nxt if disturbance is None else nxt + disturbance
        return X

    @cached_property
    def _known_indices(self) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """(kinematics' targets, their sources, delays' targets, their sources) as state indices."""
        idx = self.layout.index
        kin, delays = self.layout.kinematics, self.layout.delays
        return tuple(np.array([idx(pair[k]) for pair in pairs], dtype=int) for pairs in (kin, delays) for k in (0, 1))

    @cached_property
    def _stacked(self) -> StackedGps:
        return StackedGps(self.gps, self._cols, self.layout)

    def jacobian_pattern(self) -> NDArray:
        """Structural nonzeros [p, p + q] of [F_x, F_a]: identity, each GP's inputs, kinematics, delays."""
        p, idx = self.layout.p, self.layout.index
        mask = np.zeros((p, p + self.layout.q), dtype=bool)
        mask[np.arange(p), np.arange(p)] = True
        for r, c in zip(self.layout.learned, self._cols):
            mask[idx(r.state), c] = True
        for state, rate in self.layout.kinematics:
            mask[idx(state), idx(rate)] = True
        for state, source in self.layout.delays:
            mask[idx(state), idx(source)] = True
        return mask

    def std(self, X: NDArray, A: NDArray, include_noise: bool = True) -> NDArray:
        """Predictive standard deviation [T, p] of each next-state component (0 for kinematics and delays)."""
        Z = self._joint(X, A)
        g = self._stacked
        _, k = g.kernel(Z)
        out = np.zeros((Z.shape[0], self.layout.p))
        out[:, g.rows] = self.layout.dt_s * np.sqrt(g.variance(k, include_noise)).T
        return out


class StackedGps:
    """A model's GPs side by side over the whole joint input z = [x, a] (G GPs, m inducing points,
    nz = p + q inputs), so that one set of array operations serves all of them: the means (4), their
    input Jacobians and the variances (5) of `FitcPredictor`, which stays the reference. Each GP's
    inputs are scaled by 1 / (x_std l) and the others by 0; a GP with fewer inducing points is
    padded with ones of zero weight. A planning cycle asks for two points at a time, where four GPs'
    calls were mostly per-call overhead."""

    def __init__(self, gps, cols, layout: DynamicsLayout) -> None:
        G, m, nz = len(gps), max(len(gp.mean_weights) for gp in gps), layout.p + layout.q
        self.rows = np.array([layout.index(r.state) for r in layout.learned], dtype=int)
        self.mean, self.inv_scale = np.zeros((G, nz)), np.zeros((G, nz))
        self.U, self.w = np.zeros((G, m, nz)), np.zeros((G, m))
        self.lin_w, self.lin_b = np.zeros((G, nz)), np.zeros(G)
        self.proj = np.zeros((G, m, 2 * m))  # sigma_f^2 [L_u^-T, (L_B^-1 L_u^-1)^T], as FitcPredictor.variance's
        self.sigma_f2, self.noise_var = np.zeros(G), np.zeros(G)
        for g, (gp, c) in enumerate(zip(gps, cols)):
            n, kern = len(gp.mean_weights), gp.kernel
            self.mean[g, c] = gp.x_mean
            self.inv_scale[g, c] = 1.0 / (gp.x_std * kern.lengthscales)
            self.U[g, :n][:, c] = gp.inducing_std / kern.lengthscales
            self.w[g, :n] = kern.sigma_f2 * gp.mean_weights
            self.lin_w[g, c] = gp.linear / gp.x_std  # the linear mean on the standardized inputs
            self.lin_b[g] = (gp.x_mean / gp.x_std) @ gp.linear
            self.proj[g, :n, :n] = kern.sigma_f2 * gp.Lu_inv.T
            self.proj[g, :n, m : m + n] = kern.sigma_f2 * gp.LB_inv_Lu_inv.T
            self.sigma_f2[g] = kern.sigma_f2
            self.noise_var[g] = np.exp(2.0 * gp.theta[-1])
        self.Ut = self.U.transpose(0, 2, 1).copy()  # [G, nz, m]
        self.U_sq = (self.U**2).sum(2)  # [G, m]
        self.y_mean = np.array([gp.y_mean for gp in gps], dtype=float)
        self.y_std = np.array([gp.y_std for gp in gps], dtype=float)

    def kernel(self, Z: NDArray) -> tuple[NDArray, NDArray]:
        """(u [G, N, nz] the scaled inputs, k [G, N, m] the kernel over sigma_f^2) at Z [N, nz], eq. (3)."""
        u = (Z[None, :, :] - self.mean[:, None, :]) * self.inv_scale[:, None, :]
        d2 = u @ self.Ut
        d2 *= -2.0
        d2 += (u * u).sum(2)[:, :, None]
        d2 += self.U_sq[:, None, :]
        np.maximum(d2, 0.0, out=d2)  # |u|^2 + |U|^2 - 2 u.U, never negative (as `scaled_sqdist`)
        d2 *= -0.5
        return u, np.exp(d2, out=d2)

    def rates(self, Z: NDArray, k: NDArray) -> NDArray:
        """The GPs' means [G, N] (4), with their linear prior means."""
        gp = (k @ self.w[:, :, None])[:, :, 0] + self.lin_w @ Z.T - self.lin_b[:, None]
        return self.y_mean[:, None] + self.y_std[:, None] * gp

    def jacobian(self, u: NDArray, k: NDArray) -> NDArray:
        """d mean / d z [G, N, nz]: -sum_j w_j k_j (u - U_j) / (x_std l) + the prior mean's slope."""
        Kw = k * self.w[:, None, :]
        grad = Kw @ self.U
        grad -= Kw.sum(2)[:, :, None] * u
        grad *= self.inv_scale[:, None, :]
        grad += self.lin_w[:, None, :]
        return grad * self.y_std[:, None, None]

    def variance(self, k: NDArray, include_noise: bool) -> NDArray:
        """The GPs' predictive variances [G, N] (5), original units."""
        m = self.w.shape[1]
        PS = k @ self.proj  # [G, N, 2m]
        PS *= PS
        var = np.maximum(self.sigma_f2[:, None] - PS[:, :, :m].sum(2) + PS[:, :, m:].sum(2), 0.0)
        if include_noise:
            var += self.noise_var[:, None]
        return var * (self.y_std**2)[:, None]


def joint_inputs(layout: DynamicsLayout, X: NDArray, A: NDArray) -> NDArray:
    """[X, A] as one [T, p + q] array, after checking shapes and finiteness (ValueError)."""
    X = np.asarray(X, dtype=float)
    A = np.asarray(A, dtype=float)
    p, q = layout.p, layout.q
    if X.ndim != 2 or A.ndim != 2 or X.shape[1] != p or A.shape[1] != q or X.shape[0] != A.shape[0]:
        raise ValueError(f"expected X [T, {p}] and A [T, {q}], got {X.shape} and {A.shape}")
    Z = np.concatenate([X, A], axis=1)
    if not np.isfinite(Z).all():
        raise ValueError("state or action contains NaN or inf")
    return Z


def train_dynamics(
    layout: DynamicsLayout,
    X: NDArray,
    A: NDArray,
    X_next: NDArray,
    settings: FitcSettings = FitcSettings(),
    progress=None,
    restart_progress=None,
) -> DynamicsModel:
    """Fit one FITC GP per learned rate on transitions (x_t, a_t) -> x_{t+1}.

    X [n, p], A [n, q], X_next [n, p]. `progress(i, total, state_name)` is called before each GP,
    `restart_progress(state_name, k, restarts, nlml_per_point)` after each of its restarts.
    Raises ValueError on bad input.
    """
    X_next = np.asarray(X_next, dtype=float)
    Z = joint_inputs(layout, X, A)
    if X_next.shape != (Z.shape[0], layout.p):
        raise ValueError(f"X_next must be [{Z.shape[0]}, {layout.p}], got {X_next.shape}")
    if not np.isfinite(X_next).all():
        raise ValueError("next states contain NaN or inf")
    if Z.shape[0] == 0:
        raise ValueError("no transitions to train on")
    gps = []
    for k, r in enumerate(layout.learned):
        if progress is not None:
            progress(k, len(layout.learned), r.state)
        i = layout.index(r.state)
        rate = (X_next[:, i] - Z[:, i]) / layout.dt_s
        cols = [layout.index(n) for n in r.inputs]
        hook = None if restart_progress is None else (lambda k, n, nlml, s=r.state: restart_progress(s, k, n, nlml))
        gps.append(fit_fitc(Z[:, cols], rate, settings, hook))
    return DynamicsModel(layout, tuple(gps), Z.min(0), Z.max(0))


def mean_only(model: DynamicsModel) -> DynamicsModel:
    """The model with its GPs switched off: each learned rate is its linear prior mean alone (the
    least-squares plane), the variance kept (ValueError for a GP with the zero prior mean: nothing
    would be left). To see what the GP adds over its own mean."""
    if any(gp.linear_weights is None for gp in model.gps):
        raise ValueError("a GP with the zero prior mean has no mean to keep (train with the linear prior mean)")
    gps = tuple(dataclasses.replace(gp, mean_weights=np.zeros_like(gp.mean_weights)) for gp in model.gps)
    return dataclasses.replace(model, gps=gps, check=None)
