"""Benchmark the FITC GP learning core; prints one JSON object.

Single process, one BLAS thread. Keys:
- train_s_*: training one GP, n = 12 000, d = 6, m = 40, 10 restarts (median and max of runs),
  with the time split between screening restarts on a subsample and polishing on all data;
- restart_gap_per_point: our screened restarts' final -log p / n minus that of 10 full restarts
  (<= 1e-3 means the strategy is as good as full restarts);
- predict_mean_jac_us_*, predict_var_us_*: one batch of 100 points (median and p99);
- fitc_vs_exact_max_rel_err: FITC with X_u = all points vs an exact GP (small problem);
- rmse_ratio_fitc_vs_exact: held-out RMSE of FITC (m = 40) over an exact GP's, n = 1000, on the
  cart pole's angular acceleration with noise 0.2 rad/s^2; `rmse_*` keys repeat it at lower noise
  and on a harder 6-D function, where 40 inducing points show their bias floor.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy.optimize import minimize  # noqa: E402

from autopilot.learning.fitc import FitcSettings, fit_fitc, fitc_posterior  # noqa: E402
from sim.cartpole import CartPoleParams, cartpole_derivatives  # noqa: E402


def target(X):
    """A smooth nonlinear function of 6 inputs (the last one irrelevant)."""
    return np.sin(X[:, 0]) * X[:, 1] + 0.5 * np.cos(1.3 * X[:, 2]) + 0.3 * X[:, 3] * X[:, 4]


def data(n, rng, noise=0.05):
    X = rng.uniform(-2, 2, size=(n, 6))
    return X, target(X) + noise * rng.normal(size=n)


CARTPOLE_BOX = np.array([2.4, 2.0, 0.21, 2.0, 10.0])  # |x|, |xdot|, |theta|, |thetadot|, |force|


def cartpole_theta_acc(X):
    """The cart pole's angular acceleration (rad/s^2) at [x, xdot, theta, thetadot, force]."""
    p = CartPoleParams()
    return cartpole_derivatives(X[:, 2], X[:, 3], X[:, 4], p)[1]


def exact_gp_fit_predict(X, y, Xs, restarts=3, seed=0):
    """Independent exact GP: O(n^3) log likelihood with analytic gradient, L-BFGS-B, restarts."""
    mx, sx, my, sy = X.mean(0), X.std(0), y.mean(), y.std()
    Z, t, Zs = (X - mx) / sx, (y - my) / sy, (Xs - mx) / sx
    n, d = Z.shape

    def nll(th):
        sf2, ell, sn2 = np.exp(2 * th[0]), np.exp(th[1 : 1 + d]), np.exp(2 * th[-1])
        D = (Z[:, None, :] - Z[None, :, :]) ** 2 / ell**2
        K = sf2 * np.exp(-0.5 * D.sum(-1))
        L = np.linalg.cholesky(K + sn2 * np.eye(n))
        a = np.linalg.solve(L.T, np.linalg.solve(L, t))
        Kinv = np.linalg.solve(L.T, np.linalg.solve(L, np.eye(n)))
        W = Kinv - np.outer(a, a)
        g = [0.5 * np.sum(W * 2 * K)] + [0.5 * np.sum(W * K * D[:, :, i]) for i in range(d)]
        g.append(0.5 * np.trace(W) * 2 * sn2)
        return 0.5 * t @ a + np.log(np.diag(L)).sum() + 0.5 * n * np.log(2 * np.pi), np.array(g)

    rng = np.random.default_rng(seed)
    best = None
    for r in range(restarts):
        th0 = np.concatenate([[0.0], rng.uniform(-1, 1.5, d) if r else np.zeros(d), [np.log(0.1)]])
        bounds = [(-4.6, 4.6)] + [(-4.6, 6.9)] * d + [(np.log(1e-3), 2.3)]
        res = minimize(nll, th0, jac=True, method="L-BFGS-B", bounds=bounds)
        if best is None or res.fun < best.fun:
            best = res
    th = best.x
    sf2, ell, sn2 = np.exp(2 * th[0]), np.exp(th[1 : 1 + d]), np.exp(2 * th[-1])
    k = lambda A, B: sf2 * np.exp(-0.5 * (((A[:, None, :] - B[None, :, :]) / ell) ** 2).sum(-1))
    return my + sy * k(Zs, Z) @ np.linalg.solve(k(Z, Z) + sn2 * np.eye(n), t)


def timed_us(fn, reps):
    out = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t) * 1e6)
    return float(np.median(out)), float(np.percentile(out, 99))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=3, help="training runs (default 3)")
    ap.add_argument("--quick", action="store_true", help="smaller problems, for a smoke test")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    n = 2000 if args.quick else 12_000
    X, y = data(n, rng)
    train, infos = [], []
    for r in range(args.runs):
        t = time.perf_counter()
        gp = fit_fitc(X, y, FitcSettings(seed=r))
        train.append(time.perf_counter() - t)
        infos.append(gp.info)
        print(f"train run {r}: {train[-1]:.2f} s", file=sys.stderr)
    full = fit_fitc(X, y, FitcSettings(seed=0, screen_subsample=10**9))
    gap = infos[0].nlml_per_point - full.info.nlml_per_point

    Xb = rng.uniform(-2, 2, size=(100, 6))
    mj_med, mj_p99 = timed_us(lambda: gp.mean_and_jacobian(Xb), 2000)
    v_med, v_p99 = timed_us(lambda: gp.variance(Xb), 2000)

    # FITC with every training point inducing is the exact GP.
    Xs_, ys_ = data(60, rng)
    Xq = rng.uniform(-2, 2, size=(40, 6))
    theta = np.array([0.2, 0.3, 0.5, 0.1, 0.4, 0.6, 1.0, np.log(0.1)])
    post = fitc_posterior(Xs_, ys_, Xs_, theta, jitter=1e-13, standardize=False)
    sf2, ell, sn2 = np.exp(2 * theta[0]), np.exp(theta[1:7]), np.exp(2 * theta[-1])
    k = lambda A, B: sf2 * np.exp(-0.5 * (((A[:, None, :] - B[None, :, :]) / ell) ** 2).sum(-1))
    Kinv = np.linalg.inv(k(Xs_, Xs_) + sn2 * np.eye(60))
    mean_ref = k(Xq, Xs_) @ Kinv @ ys_
    var_ref = sf2 - np.einsum("ij,jk,ik->i", k(Xq, Xs_), Kinv, k(Xq, Xs_))
    rel = max(
        np.max(np.abs(post.mean(Xq) - mean_ref) / np.abs(mean_ref)),
        np.max(np.abs(post.variance(Xq) - var_ref) / var_ref),
    )

    # Held-out RMSE, FITC (m = 40) over exact GP, n = 1000: the cart pole's angular acceleration
    # (the function the agent learns) at two noise levels, and the harder 6-D function above.
    ratios = {}
    for key, fn, hi, noise in (
        ("cartpole", cartpole_theta_acc, CARTPOLE_BOX, 0.2),
        ("cartpole_low_noise", cartpole_theta_acc, CARTPOLE_BOX, 0.05),
        ("6d", target, np.full(6, 2.0), 0.05),
    ):
        X1 = rng.uniform(-hi, hi, size=(1000, len(hi)))
        y1 = fn(X1) + noise * rng.normal(size=1000)
        Xt = rng.uniform(-hi, hi, size=(2000, len(hi)))
        fitc_rmse = np.sqrt(np.mean((fit_fitc(X1, y1, FitcSettings(seed=0)).mean(Xt) - fn(Xt)) ** 2))
        exact_rmse = np.sqrt(np.mean((exact_gp_fit_predict(X1, y1, Xt) - fn(Xt)) ** 2))
        ratios[key] = (float(fitc_rmse), float(exact_rmse), float(noise / fn(Xt).std()))

    print(
        json.dumps(
            {
                "n": n,
                "d": 6,
                "m": 40,
                "restarts": 10,
                "train_s": float(np.median(train)),
                "train_s_median": float(np.median(train)),
                "train_s_max": float(np.max(train)),
                "train_screen_s_median": float(np.median([i.screen_s for i in infos])),
                "train_polish_s_median": float(np.median([i.polish_s for i in infos])),
                "train_full_restarts_s": full.info.screen_s + full.info.polish_s,
                "restart_gap_per_point": float(gap),
                "restarts_failed": int(sum(i.restarts_failed for i in infos)),
                "predict_mean_jac_us": mj_med,
                "predict_mean_jac_us_p99": mj_p99,
                "predict_var_us": v_med,
                "predict_var_us_p99": v_p99,
                "fitc_vs_exact_max_rel_err": float(rel),
                "rmse_ratio_fitc_vs_exact": ratios["cartpole"][0] / ratios["cartpole"][1],
                **{
                    f"rmse_{k}_{name}": v
                    for k, (f, e, nr) in ratios.items()
                    for name, v in (("fitc", f), ("exact", e), ("ratio", f / e), ("noise_to_signal", nr))
                },
            }
        )
    )


if __name__ == "__main__":
    main()
