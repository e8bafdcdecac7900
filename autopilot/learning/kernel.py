"""ARD squared-exponential covariance function, eq. (3) of the paper.

    k(x, x') = sigma_f^2 * exp(-1/2 * sum_i ((x_i - x'_i) / l_i)^2)

Hyperparameters are kept in log space, theta = (log sigma_f, log l_1..l_d), so
that an unconstrained optimizer can move them freely.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class ArdSquaredExponential:
    """ARD squared-exponential kernel with signal std `sigma_f` and one length-scale per input."""

    log_sigma_f: float
    log_lengthscales: NDArray  # [d]

    @property
    def sigma_f2(self) -> float:
        return float(np.exp(2.0 * self.log_sigma_f))

    @property
    def lengthscales(self) -> NDArray:
        return np.exp(self.log_lengthscales)

    def prepare(self, B: NDArray) -> tuple[NDArray, NDArray]:
        """The side of `scaled_sqdist` that depends on B [m, d] only, to pass as `prepared` when
        B is fixed (a GP's inducing inputs)."""
        return prepare_sqdist(B, self.lengthscales)

    def __call__(self, A: NDArray, B: NDArray, prepared: tuple[NDArray, NDArray] | None = None) -> NDArray:
        """Covariance matrix k(A, B): A [n, d], B [m, d] -> [n, m] (`prepared`: `prepare(B)`)."""
        K = scaled_sqdist(A, B, self.lengthscales, prepared)
        K *= -0.5
        np.exp(K, out=K)
        K *= self.sigma_f2
        return K

    def diag(self, A: NDArray) -> NDArray:
        """k(a, a) for each row of A [n, d] -> [n] (constant sigma_f^2 for a stationary kernel)."""
        return np.full(A.shape[0], self.sigma_f2)

    def grad_hyper(self, A: NDArray, B: NDArray, K: NDArray) -> list[NDArray]:
        """dK/dtheta for theta = (log sigma_f, log l_1..l_d), given K = k(A, B).

        d k / d log sigma_f = 2 k;  d k / d log l_i = k * (a_i - b_i)^2 / l_i^2.
        """
        grads = [2.0 * K]
        for i, ell in enumerate(self.lengthscales):
            diff = A[:, i, None] - B[None, :, i]
            grads.append(K * (diff / ell) ** 2)
        return grads

    def grad_x(self, Xs: NDArray, B: NDArray, K: NDArray) -> NDArray:
        """d k(x, b) / d x for each row x of Xs [N, d] and b of B [m, d], given K = k(Xs, B).

        Returns [N, m, d]: -k(x, b) * (x - b) / l^2.
        """
        diff = Xs[:, None, :] - B[None, :, :]
        return -K[:, :, None] * diff / self.lengthscales**2


def prepare_sqdist(B: NDArray, lengthscales: NDArray) -> tuple[NDArray, NDArray]:
    """(-2 (B / l)^T [d, m], |B / l|^2 [m]): what `scaled_sqdist` needs of B."""
    Bs = B / lengthscales
    return -2.0 * Bs.T, (Bs**2).sum(1)


def scaled_sqdist(
    A: NDArray, B: NDArray, lengthscales: NDArray, prepared: tuple[NDArray, NDArray] | None = None
) -> NDArray:
    """sum_i ((a_i - b_i) / l_i)^2 for all pairs of rows: [n, d], [m, d] -> [n, m], never negative.

    Computed as |a|^2 + |b|^2 - 2 a.b (4x faster than differences here); its rounding error,
    about 1e-16 (|a|^2 + |b|^2) on standardized inputs, is far below any data's noise.
    `prepared`: `prepare_sqdist(B, lengthscales)`, computed once where B is fixed.
    """
    As = A / lengthscales
    Bt_x2, B_sqnorm = prepare_sqdist(B, lengthscales) if prepared is None else prepared
    d2 = As @ Bt_x2
    d2 += (As**2).sum(1)[:, None]
    d2 += B_sqnorm[None, :]
    return np.maximum(d2, 0.0, out=d2)
