"""FITC sparse Gaussian process (Snelson and Ghahramani 2006), eqs. (4)-(6) of the paper.

With inducing inputs X_u [m, d], K_uu = k(X_u, X_u), K_uf = k(X_u, X):

    Q_AB   = K_Au K_uu^-1 K_uB                      (the paper's text drops the inverse)
    Lambda = diag(K_ff - Q_ff) + sigma_n^2 I
    C      = Q_ff + Lambda                          (the FITC prior covariance of y)
    log p(y | X, theta) = -1/2 y' C^-1 y - 1/2 log|C| - n/2 log 2 pi      (6)

Everything is computed through the m x m matrix B = I + V Lambda^-1 V' with V = L_u^-1 K_uf,
so one evaluation costs O(m^2 n) and no n x n matrix is ever formed.

`fit_fitc` standardizes the data, fixes X_u to a random subset of the data (as the paper does),
learns theta = (log sigma_f, log l_1..l_d, log sigma_n) by L-BFGS-B on the analytic gradient of
(6) with random restarts, and returns an immutable `FitcPredictor`.

Restart strategy: all R restarts are run on a random subsample (default 2000 points, with the
same X_u) and the best `polish_top` of them are then polished on all the data; the best polished
one wins. `scripts/bench_gp.py` checks this against R full restarts.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cholesky, solve_triangular
from scipy.optimize import minimize
from threadpoolctl import threadpool_limits

from autopilot.learning.kernel import ArdSquaredExponential

LOG_2PI = float(np.log(2.0 * np.pi))
OBJECTIVES = ("fitc", "vfe")
PRIOR_MEANS = ("zero", "linear")


@dataclass(frozen=True)
class FitcSettings:
    """How one FITC GP is trained."""

    num_inducing: int | None = None  # m; None means min(40, n), the paper's 40
    num_restarts: int = 10  # R random restarts of hyperparameter inference (the paper's 10)
    screen_subsample: int = 2000  # restarts are screened on this many points (all if n is smaller)
    polish_top: int = 2  # this many best screened restarts are polished on all the data
    max_iter_screen: int = 150  # L-BFGS-B iterations per screening restart
    max_iter_polish: int = 150  # L-BFGS-B iterations when polishing on all data
    jitter: float = 1e-6  # initial diagonal jitter on K_uu, relative to sigma_f^2 (raised if needed)
    min_noise_std: float = 1e-3  # lower bound on sigma_n, in standardized target units
    # lower bound on every length-scale, in standardized input units: shorter ones leave most
    # data points far from all m inducing inputs, where FITC's diagonal correction K_ff - Q_ff
    # turns into input-dependent noise and the mean collapses to the prior (the known FITC
    # pathology). Raising it (and min_noise_std) did not fix the fits on the MPC's own flight
    # data (docs/quadrotor.md, re-learning)
    min_lengthscale: float = 1e-2
    seed: int = 0  # seeds the inducing subset and the restarts
    inducing: str = "random"  # how the m inducing inputs are picked from the data: "random" or "spread"
    # the hyperparameters' objective: "fitc", the paper's likelihood (6), or "vfe", Titsias' bound
    # (see fitc_nlml_and_grad); the posterior follows it (Lambda = diag(K_ff - Q_ff) + sigma_n^2 or sigma_n^2)
    objective: str = "fitc"
    # the GP's prior mean: "zero" (the paper) or "linear", a least-squares plane in the inputs that
    # the GP then corrects (explicit basis functions, Rasmussen and Williams 2006, sec. 2.7): far
    # from the data the prediction follows the plane instead of reverting to a constant, so a
    # learned acceleration keeps its restoring terms where the planner extrapolates
    prior_mean: str = "zero"

    def __post_init__(self) -> None:
        if self.num_inducing is not None and self.num_inducing < 1:
            raise ValueError(f"num_inducing must be >= 1, got {self.num_inducing}")
        if self.num_restarts < 1:
            raise ValueError(f"num_restarts must be >= 1, got {self.num_restarts}")
        if self.polish_top < 1:
            raise ValueError(f"polish_top must be >= 1, got {self.polish_top}")
        if not 0.0 < self.jitter < 1.0:
            raise ValueError(f"jitter must be in (0, 1), got {self.jitter}")
        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {OBJECTIVES}, got {self.objective!r}")
        if self.prior_mean not in PRIOR_MEANS:
            raise ValueError(f"prior_mean must be one of {PRIOR_MEANS}, got {self.prior_mean!r}")
        if self.inducing not in ("spread", "random"):
            raise ValueError(f"inducing must be 'spread' or 'random', got {self.inducing!r}")


@dataclass(frozen=True)
class FitInfo:
    """What training found: per-point negative log likelihood (standardized data) and restarts."""

    nlml_per_point: float
    restarts_run: int
    restarts_failed: int
    num_train: int
    screen_s: float = 0.0  # time spent on the restarts on the subsample
    polish_s: float = 0.0  # time spent polishing on all the data


def unpack_theta(theta: NDArray, d: int) -> tuple[float, NDArray, float]:
    """theta = (log sigma_f, log l_1..l_d, log sigma_n) -> (log_sf, log_l [d], log_sn)."""
    return float(theta[0]), np.asarray(theta[1 : 1 + d]), float(theta[1 + d])


def cholesky_with_jitter(K: NDArray, jitter: float, scale: float) -> tuple[NDArray, float]:
    """Lower Cholesky factor of K + jitter*scale*I, raising jitter by 100x until it works.

    Returns (L, jitter used). Raises np.linalg.LinAlgError if even jitter 1e-2 fails.
    """
    eye = np.eye(K.shape[0])
    while jitter <= 1e-2:
        try:
            return cholesky(K + jitter * scale * eye, lower=True, check_finite=False), jitter
        except np.linalg.LinAlgError:
            jitter *= 100.0
    raise np.linalg.LinAlgError("K_uu is not positive definite even with jitter 1e-2")


def fitc_nlml_and_grad(
    theta: NDArray, X: NDArray, y: NDArray, Xu: NDArray, jitter: float, objective: str = "fitc"
) -> tuple[float, NDArray]:
    """Negative FITC log marginal likelihood -(6) and its analytic gradient with respect to theta.

    `objective` "vfe": instead, minus Titsias' (2009) variational lower bound,
    -log N(y | 0, Q_ff + sigma_n^2 I) + tr(K_ff - Q_ff) / (2 sigma_n^2). Its trace term charges the
    model for every training point the inducing inputs cannot explain, where FITC's likelihood
    turns it into input-dependent noise; FITC is known to under-fit the noise and collapse its
    length-scales on such data (Bauer, van der Wilk and Rasmussen 2016), VFE is not. Same
    gradient machinery with Lambda = sigma_n^2 I: A = R (W - I / sigma_n^2) and the trace term's
    own sigma_f and sigma_n derivatives.

    X [n, d], y [n], Xu [m, d]. The jitter (relative to sigma_f^2) is held fixed, so the gradient
    is exact for the objective actually computed. With W = C^-1 - alpha alpha', alpha = C^-1 y
    and R = K_uu^-1 K_uf: d(-log p)/d theta_j = 1/2 tr(W dC/d theta_j), evaluated in O(m^2 n) as
    sum(dK_uf * A) - 1/2 sum(dK_uu * M) + 1/2 w . d diag(K_ff) + 1/2 sum(w) d sigma_n^2,
    where w = diag(W), A = R (W - diag w), M = A R'.
    """
    n, d = X.shape
    m = Xu.shape[0]
    log_sf, log_l, log_sn = unpack_theta(theta, d)
    kern = ArdSquaredExponential(log_sf, log_l)
    sf2, sn2, ell = kern.sigma_f2, float(np.exp(2.0 * log_sn)), kern.lengthscales
    eye = np.eye(m)

    Kuu = kern(Xu, Xu) + jitter * sf2 * eye
    Kuf = kern(Xu, X)
    Lu = cholesky(Kuu, lower=True, check_finite=False)
    V = solve_triangular(Lu, Kuf, lower=True, check_finite=False)  # [m, n]
    vfe = objective == "vfe"
    q_diag = np.einsum("ij,ij->j", V, V)
    lam = np.full(n, sn2) if vfe else sf2 - q_diag + sn2  # [n], Lambda's diagonal
    if np.any(lam <= 0.0):
        raise np.linalg.LinAlgError("FITC Lambda is not positive")
    Vl = V / lam
    LB = cholesky(eye + Vl @ V.T, lower=True, check_finite=False)
    gamma = solve_triangular(LB, Vl @ y, lower=True, check_finite=False)
    nlml = 0.5 * (y @ (y / lam) - gamma @ gamma) + np.log(np.diag(LB)).sum()
    nlml += 0.5 * np.log(lam).sum() + 0.5 * n * LOG_2PI
    trace = 0.5 * np.maximum(sf2 - q_diag, 0.0).sum() / sn2 if vfe else 0.0
    nlml += trace

    # alpha = C^-1 y and diag(C^-1) by Woodbury through B.
    LBinvVl = solve_triangular(LB, Vl, lower=True, check_finite=False)  # [m, n]
    alpha = y / lam - LBinvVl.T @ gamma
    w = 1.0 / lam - np.einsum("ij,ij->j", LBinvVl, LBinvVl) - alpha**2
    # R C^-1 = L_u^-T B^-1 Vl (since R Vl' = L_u^-T (B - I)), so with R = L_u^-T V:
    # A = R (W - diag w) = L_u^-T [B^-1 Vl - (V alpha) alpha' - V diag(w)].
    LBinvT = solve_triangular(LB.T, eye, lower=False, check_finite=False)
    bracket = LBinvT @ LBinvVl - np.outer(V @ alpha, alpha) - (V / sn2 if vfe else V * w)
    A = solve_triangular(Lu.T, bracket, lower=False, check_finite=False)  # [m, n]
    # M = A R' = L_u^-T (bracket V') L_u^-1
    M = solve_triangular(Lu.T, solve_triangular(Lu.T, bracket @ V.T, lower=False).T, lower=False)

    grad = np.empty(d + 2)
    KA = Kuf * A
    # FITC: d diag(K_ff) inside Lambda; VFE: the trace term's n sigma_f^2 / (2 sigma_n^2)
    grad[0] = 2.0 * KA.sum() - 0.5 * np.sum(2.0 * Kuu * M) + (n * sf2 / sn2 if vfe else w.sum() * sf2)
    # sum(K_uf * A * (u_i - x_i)^2) expanded so that no [m, n, d] array is formed.
    KA_rows, KA_cols = KA.sum(1), KA.sum(0)
    cross = KA @ X  # [m, d]
    s_uf = (Xu**2).T @ KA_rows - 2.0 * np.einsum("jd,jd->d", Xu, cross) + KA_cols @ X**2
    Kuu0 = Kuu - jitter * sf2 * eye
    KM = Kuu0 * M
    s_uu = (Xu**2).T @ KM.sum(1) - 2.0 * np.einsum("jd,jd->d", Xu, KM @ Xu) + KM.sum(0) @ Xu**2
    grad[1 : 1 + d] = (s_uf - 0.5 * s_uu) / ell**2
    grad[1 + d] = w.sum() * sn2 - 2.0 * trace
    if not (np.isfinite(nlml) and np.all(np.isfinite(grad))):
        raise FloatingPointError("FITC likelihood is not finite")
    return float(nlml), grad


@dataclass(frozen=True)
class FitcPredictor:
    """A trained FITC GP: caches everything prediction needs; immutable.

    Works in original units: inputs are standardized by (x_mean, x_std), outputs de-standardized
    by (y_mean, y_std) internally. Predictive mean (4) costs O(m) per point, variance (5) O(m^2).
    """

    x_mean: NDArray  # [d]
    x_std: NDArray  # [d]
    y_mean: float
    y_std: float
    inducing_std: NDArray  # [m, d] inducing inputs, standardized
    theta: NDArray  # [d + 2] (log sigma_f, log l_1..l_d, log sigma_n), standardized units
    mean_weights: NDArray  # [m] K_uu-space weights: mean = k(x, X_u) @ mean_weights
    Lu_inv: NDArray  # [m, m] L_u^-1 with K_uu = L_u L_u'
    LB_inv_Lu_inv: NDArray  # [m, m] L_B^-1 L_u^-1, so K_*u Sigma K_u* = |LB_inv_Lu_inv k|^2
    info: FitInfo | None = field(default=None, compare=False)
    # [d] the linear prior mean, standardized units: mean = y_mean + y_std (z . linear_weights + GP(z));
    # None: the zero prior mean
    linear_weights: NDArray | None = None

    def __post_init__(self) -> None:
        # what every prediction reuses, computed once (a planning cycle asks the mean for two points
        # at a time, where building the kernel and scaling the inducing inputs was most of the cost)
        kern = self.kernel
        object.__setattr__(self, "_kern", kern)
        object.__setattr__(self, "_inducing_prepared", kern.prepare(self.inducing_std))
        # the variance's two projections side by side: one product per call for both (5)
        object.__setattr__(self, "_variance_proj", np.hstack([self.Lu_inv.T, self.LB_inv_Lu_inv.T]))

    def _mean_kernel(self, Z: NDArray) -> NDArray:
        """k(Z, X_u) [N, m] for standardized inputs Z [N, d]."""
        return self._kern(Z, self.inducing_std, self._inducing_prepared)

    @property
    def linear(self) -> NDArray:
        """The prior mean's weights [d] in standardized units (zeros for the zero prior mean)."""
        return np.zeros(self.input_dim) if self.linear_weights is None else self.linear_weights

    @property
    def input_dim(self) -> int:
        return int(self.x_mean.shape[0])

    @property
    def kernel(self) -> ArdSquaredExponential:
        log_sf, log_l, _ = unpack_theta(self.theta, self.input_dim)
        return ArdSquaredExponential(log_sf, log_l)

    @property
    def noise_std(self) -> float:
        """sigma_n in original target units."""
        return float(np.exp(self.theta[-1]) * self.y_std)

    @property
    def lengthscales(self) -> NDArray:
        """ARD length-scales in original input units [d]."""
        return self.kernel.lengthscales * self.x_std

    def _check(self, X: NDArray) -> NDArray:
        X = np.asarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] != self.input_dim:
            raise ValueError(f"expected inputs of shape [N, {self.input_dim}], got {X.shape}")
        return X

    def mean(self, X: NDArray) -> NDArray:
        """Predictive mean (4) at X [N, d] -> [N]."""
        Z = (self._check(X) - self.x_mean) / self.x_std
        return self.y_mean + self.y_std * (self._mean_kernel(Z) @ self.mean_weights + Z @ self.linear)

    def mean_and_jacobian(self, X: NDArray) -> tuple[NDArray, NDArray]:
        """Predictive mean [N] and its Jacobian with respect to the input [N, d], in one pass."""
        Z = (self._check(X) - self.x_mean) / self.x_std
        Kw = self._mean_kernel(Z) * self.mean_weights  # [N, m]
        beta = self.linear
        mean = self.y_mean + self.y_std * (Kw.sum(1) + Z @ beta)
        # d/dz sum_j w_j k(z, u_j) = -sum_j w_j k(z, u_j) (z - u_j) / l^2, plus the prior mean's beta
        jac_z = -(Kw.sum(1)[:, None] * Z - Kw @ self.inducing_std) / self._kern.lengthscales**2 + beta
        return mean, jac_z * (self.y_std / self.x_std)

    def variance(self, X: NDArray, include_noise: bool = False) -> NDArray:
        """Predictive variance (5) at X [N, d] -> [N], original units.

        Latent: diag(K_**) - Q_** + K_*u Sigma K_u*; plus sigma_n^2 for a noisy observation.
        """
        Z = (self._check(X) - self.x_mean) / self.x_std
        m = self.Lu_inv.shape[0]
        PS = self._mean_kernel(Z) @ self._variance_proj  # [N, 2m]: L_u^-1 k, then L_B^-1 L_u^-1 k
        sq = PS * PS
        # Q_** = |L_u^-1 k|^2, K_*u Sigma K_u* = |L_B^-1 L_u^-1 k|^2
        var = np.maximum(self._kern.sigma_f2 - sq[:, :m].sum(1) + sq[:, m:].sum(1), 0.0)
        if include_noise:
            var = var + np.exp(2.0 * self.theta[-1])
        return var * self.y_std**2


def fitc_posterior(
    X: NDArray,
    y: NDArray,
    Xu: NDArray,
    theta: NDArray,
    jitter: float = 1e-8,
    standardize: bool = True,
    info: FitInfo | None = None,
    objective: str = "fitc",
    linear_weights: NDArray | None = None,
) -> FitcPredictor:
    """The FITC posterior for fixed hyperparameters theta (standardized units if `standardize`);
    `objective` "vfe": Titsias' posterior (Lambda = sigma_n^2 I; same predictive equations).
    `linear_weights` [d] (standardized units): the GP is conditioned on the residuals of that
    linear prior mean.

    X [n, d], y [n], Xu [m, d] in original units. Raises ValueError on bad input.
    """
    X, y = check_data(X, y)
    Xu = np.asarray(Xu, dtype=float)
    if Xu.ndim != 2 or Xu.shape[1] != X.shape[1] or Xu.shape[0] < 1:
        raise ValueError(f"inducing inputs must be [m, {X.shape[1]}], got {Xu.shape}")
    x_mean, x_std, y_mean, y_std = standardization(X, y) if standardize else _identity(X)
    Z, Zu, t = (X - x_mean) / x_std, (Xu - x_mean) / x_std, (y - y_mean) / y_std
    if linear_weights is not None:
        linear_weights = np.asarray(linear_weights, dtype=float).copy()
        t = t - Z @ linear_weights
    d, m = X.shape[1], Zu.shape[0]
    log_sf, log_l, log_sn = unpack_theta(np.asarray(theta, dtype=float), d)
    kern = ArdSquaredExponential(log_sf, log_l)
    sf2, sn2 = kern.sigma_f2, float(np.exp(2.0 * log_sn))
    Lu, _ = cholesky_with_jitter(kern(Zu, Zu), jitter, sf2)
    V = solve_triangular(Lu, kern(Zu, Z), lower=True)
    lam = np.maximum(sf2 - np.einsum("ij,ij->j", V, V), 0.0) + sn2 if objective == "fitc" else np.full(len(t), sn2)
    Vl = V / lam
    LB = cholesky(np.eye(m) + Vl @ V.T, lower=True)
    # mean weights = Sigma K_uf Lambda^-1 y = L_u^-T B^-1 V Lambda^-1 t
    gamma = solve_triangular(LB, Vl @ t, lower=True)
    weights = solve_triangular(Lu.T, solve_triangular(LB.T, gamma, lower=False), lower=False)
    Lu_inv = solve_triangular(Lu, np.eye(m), lower=True)
    return FitcPredictor(
        x_mean=x_mean,
        x_std=x_std,
        y_mean=y_mean,
        y_std=y_std,
        inducing_std=Zu,
        theta=np.asarray(theta, dtype=float).copy(),
        mean_weights=weights,
        Lu_inv=Lu_inv,
        LB_inv_Lu_inv=solve_triangular(LB, Lu_inv, lower=True),
        info=info,
        linear_weights=linear_weights,
    )


def check_data(X: NDArray, y: NDArray) -> tuple[NDArray, NDArray]:
    """Validate training data: X [n, d] and y [n], finite, n >= 1. Raises ValueError."""
    X = np.asarray(X, dtype=float)
    y = np.asarray(y, dtype=float)
    if X.ndim != 2 or X.shape[0] == 0 or X.shape[1] == 0:
        raise ValueError(f"training inputs must be a non-empty [n, d] array, got shape {X.shape}")
    if y.ndim != 1 or y.shape[0] != X.shape[0]:
        raise ValueError(f"training targets must be [n] = [{X.shape[0]}], got shape {y.shape}")
    for name, arr in (("inputs", X), ("targets", y)):
        if not np.all(np.isfinite(arr)):
            bad = np.argwhere(~np.isfinite(arr))[0]
            raise ValueError(f"training {name} contain NaN or inf (first at index {tuple(bad)})")
    return X, y


def standardization(X: NDArray, y: NDArray) -> tuple[NDArray, NDArray, float, float]:
    """Column means and stds of X and y; a constant column gets std 1."""
    x_std = X.std(0)
    y_std = float(y.std())
    return X.mean(0), np.where(x_std > 1e-12, x_std, 1.0), float(y.mean()), y_std if y_std > 1e-12 else 1.0


def _identity(X: NDArray) -> tuple[NDArray, NDArray, float, float]:
    d = X.shape[1]
    return np.zeros(d), np.ones(d), 0.0, 1.0


def spread_subset(Z: NDArray, m: int, rng: np.random.Generator) -> NDArray:
    """Indices of m rows of Z [n, d] spread over the data (k-means++ seeding: each next point is
    drawn with probability proportional to its squared distance from those already picked).

    A uniformly random subset puts the inducing inputs where the data is dense (a hovering
    vehicle, a balanced pole); the GP then fits short length-scales to that cluster and is poor
    along the plans that leave it. Spread inputs cover the whole region the data visited."""
    n = len(Z)
    idx = [int(rng.integers(n))]
    d2 = np.sum((Z - Z[idx[0]]) ** 2, axis=1)
    for _ in range(m - 1):
        total = d2.sum()
        if total <= 0:  # fewer distinct points than m: fill with unused rows
            rest = np.setdiff1d(np.arange(n), idx)
            idx += list(rng.choice(rest, size=m - len(idx), replace=False))
            break
        k = int(rng.choice(n, p=d2 / total))
        idx.append(k)
        d2 = np.minimum(d2, np.sum((Z - Z[k]) ** 2, axis=1))
    return np.asarray(idx)


def fit_fitc(X: NDArray, y: NDArray, settings: FitcSettings = FitcSettings(), progress=None) -> FitcPredictor:
    """Learn a FITC GP from X [n, d], y [n] by maximizing (6) with random restarts;
    `progress(k, restarts, nlml_per_point)` after each restart's screening (nan if it failed).

    BLAS runs on one thread meanwhile: its [n, m] products are small enough that threads only
    contend for the cores (on 2 shared cores the restarts ran 10-25x slower threaded).
    Raises ValueError on bad data, RuntimeError if every restart failed.
    """
    with threadpool_limits(1, user_api="blas"):
        return _fit_fitc(X, y, settings, progress)


def _fit_fitc(X: NDArray, y: NDArray, settings: FitcSettings, progress=None) -> FitcPredictor:
    X, y = check_data(X, y)
    n, d = X.shape
    m = min(40, n) if settings.num_inducing is None else settings.num_inducing
    if m > n:
        raise ValueError(f"num_inducing m = {m} is larger than the number of data points n = {n}")
    rng = np.random.default_rng(settings.seed)
    x_mean, x_std, y_mean, y_std = standardization(X, y)
    Z, t = (X - x_mean) / x_std, (y - y_mean) / y_std
    beta = None
    if settings.prior_mean == "linear":  # least squares on standardized data (both centred: no intercept)
        beta = np.linalg.lstsq(Z, t, rcond=None)[0]
        t = t - Z @ beta
    inducing_idx = spread_subset(Z, m, rng) if settings.inducing == "spread" else rng.choice(n, size=m, replace=False)
    Zu = Z[inducing_idx]

    sub = np.arange(n) if n <= settings.screen_subsample else rng.choice(n, settings.screen_subsample, replace=False)
    bounds = (
        [(np.log(1e-2), np.log(1e2))]
        + [(np.log(settings.min_lengthscale), np.log(1e3))] * d
        + [(np.log(settings.min_noise_std), np.log(10.0))]
    )
    starts = [np.concatenate([[0.0], np.zeros(d), [np.log(0.1)]])]
    for _ in range(settings.num_restarts - 1):
        starts.append(
            np.concatenate(
                [
                    rng.uniform(np.log(0.5), np.log(2.0), 1),
                    rng.uniform(np.log(0.3), np.log(5.0), d),
                    rng.uniform(np.log(0.01), np.log(0.5), 1),
                ]
            )
        )

    failed = 0

    def optimize(theta0: NDArray, Zs: NDArray, ts: NDArray, max_iter: int) -> tuple[float, NDArray, float] | None:
        nonlocal failed
        jitter = settings.jitter
        # Find a jitter that works at the start point; it is then held fixed for exact gradients.
        try:
            log_sf, log_l, _ = unpack_theta(theta0, d)
            k0 = ArdSquaredExponential(log_sf, log_l)
            _, jitter = cholesky_with_jitter(k0(Zu, Zu), jitter, k0.sigma_f2)
            res = minimize(
                fitc_nlml_and_grad,
                theta0,
                args=(Zs, ts, Zu, jitter, settings.objective),
                jac=True,
                method="L-BFGS-B",
                bounds=bounds,
                options={"maxiter": max_iter},
            )
        except (np.linalg.LinAlgError, FloatingPointError, ValueError):
            failed += 1
            return None
        if not np.isfinite(res.fun):
            failed += 1
            return None
        return float(res.fun) / len(ts), res.x, jitter

    t0 = time.perf_counter()
    screened = []
    for k, start in enumerate(starts):
        r = optimize(start, Z[sub], t[sub], settings.max_iter_screen)
        if r is not None:
            screened.append(r)
        if progress is not None:
            progress(k + 1, len(starts), math.nan if r is None else r[0])
    if not screened:
        raise RuntimeError(f"all {settings.num_restarts} FITC restarts failed")
    screened.sort(key=lambda r: r[0])
    t1 = time.perf_counter()
    if len(sub) == n:
        best = screened[0]
    else:
        polished = [optimize(th, Z, t, settings.max_iter_polish) for _, th, _ in screened[: settings.polish_top]]
        polished = [r for r in polished if r is not None]
        if not polished:
            raise RuntimeError("every polished FITC restart failed on the full data")
        best = min(polished, key=lambda r: r[0])
    info = FitInfo(
        nlml_per_point=best[0],
        restarts_run=settings.num_restarts,
        restarts_failed=failed,
        num_train=n,
        screen_s=t1 - t0,
        polish_s=time.perf_counter() - t1,
    )
    # the posterior uses the jitter the likelihood was maximised with (raised for an ill-conditioned K_uu)
    return fitc_posterior(
        X, y, X[inducing_idx], best[1], jitter=best[2], info=info, objective=settings.objective, linear_weights=beta
    )
