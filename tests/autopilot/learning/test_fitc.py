import numpy as np
import pytest

from autopilot.learning.fitc import FitcSettings, fit_fitc, fitc_nlml_and_grad, fitc_posterior


def exact_gp(X, y, Xs, sf, ell, sn):
    """Independent exact GP regression (Rasmussen and Williams, Alg. 2.1) with an ARD SE kernel."""

    def k(A, B):
        d = (A[:, None, :] - B[None, :, :]) / ell
        return sf**2 * np.exp(-0.5 * (d**2).sum(-1))

    K = k(X, X) + sn**2 * np.eye(len(X))
    Ks = k(Xs, X)
    mean = Ks @ np.linalg.solve(K, y)
    var = sf**2 - np.einsum("ij,ji->i", Ks, np.linalg.solve(K, Ks.T))
    return mean, var


@pytest.mark.parametrize("objective", ["fitc", "vfe"])
def test_likelihood_gradient_matches_finite_differences(objective):
    rng = np.random.default_rng(0)
    X = rng.normal(size=(150, 3))
    y = np.sin(2 * X[:, 0]) + 0.1 * rng.normal(size=150)
    Xu = X[rng.choice(150, 12, replace=False)]
    theta = np.array([0.1, -0.2, 0.4, 0.7, np.log(0.15)])
    _, grad = fitc_nlml_and_grad(theta, X, y, Xu, 1e-6, objective)
    eps = 1e-6
    fd = np.array(
        [
            (
                fitc_nlml_and_grad(theta + eps * e, X, y, Xu, 1e-6, objective)[0]
                - fitc_nlml_and_grad(theta - eps * e, X, y, Xu, 1e-6, objective)[0]
            )
            / (2 * eps)
            for e in np.eye(len(theta))
        ]
    )
    assert np.max(np.abs(grad - fd) / np.abs(fd)) < 1e-5


def test_fitc_with_all_points_inducing_equals_exact_gp():
    rng = np.random.default_rng(1)
    X = rng.uniform(-2, 2, size=(40, 2))
    y = np.sin(X[:, 0]) * np.cos(X[:, 1]) + 0.05 * rng.normal(size=40)
    Xs = rng.uniform(-2, 2, size=(25, 2))
    sf, ell, sn = 1.3, np.array([0.8, 1.4]), 0.1
    theta = np.concatenate([[np.log(sf)], np.log(ell), [np.log(sn)]])
    post = fitc_posterior(X, y, X, theta, jitter=1e-13, standardize=False)
    mean_ref, var_ref = exact_gp(X, y, Xs, sf, ell, sn)
    assert np.max(np.abs(post.mean(Xs) - mean_ref) / np.abs(mean_ref)) < 1e-6
    assert np.max(np.abs(post.variance(Xs) - var_ref) / var_ref) < 1e-6
    assert np.allclose(post.variance(Xs, include_noise=True), var_ref + sn**2, rtol=1e-6)


def exact_nlml(X, y, sf, ell, sn):
    """-log N(y | 0, K + sn^2 I), computed directly (the exact GP's evidence)."""
    d = (X[:, None, :] - X[None, :, :]) / ell
    C = sf**2 * np.exp(-0.5 * (d**2).sum(-1)) + sn**2 * np.eye(len(X))
    _, logdet = np.linalg.slogdet(C)
    return 0.5 * (y @ np.linalg.solve(C, y) + logdet + len(X) * np.log(2 * np.pi))


@pytest.mark.parametrize("objective", ["fitc", "vfe"])
def test_objective_with_all_points_inducing_equals_exact_evidence(objective):
    """With X_u = X both FITC's likelihood and the VFE bound are the exact GP's evidence."""
    rng = np.random.default_rng(3)
    X = rng.normal(size=(50, 2))
    y = np.sin(X[:, 0]) + 0.1 * rng.normal(size=50)
    sf, ell, sn = 1.2, np.array([0.9, 1.7]), 0.2
    theta = np.concatenate([[np.log(sf)], np.log(ell), [np.log(sn)]])
    nlml, _ = fitc_nlml_and_grad(theta, X, y, X, 1e-12, objective)
    assert nlml == pytest.approx(exact_nlml(X, y, sf, ell, sn), rel=1e-7)


def test_vfe_bound_lies_below_the_exact_evidence_with_few_inducing_points():
    """Titsias' bound: -VFE >= -exact, i.e. the minimized objective is never below the evidence."""
    rng = np.random.default_rng(4)
    X = rng.normal(size=(80, 2))
    y = np.sin(2 * X[:, 0]) + 0.1 * rng.normal(size=80)
    sf, ell, sn = 1.0, np.array([0.7, 1.3]), 0.15
    theta = np.concatenate([[np.log(sf)], np.log(ell), [np.log(sn)]])
    vfe, _ = fitc_nlml_and_grad(theta, X, y, X[:10], 1e-8, "vfe")
    assert vfe > exact_nlml(X, y, sf, ell, sn) + 1.0


def test_ard_finds_irrelevant_input_and_predicts_nonlinear_function():
    rng = np.random.default_rng(2)
    n = 800
    X = rng.uniform(-3, 3, size=(n, 3))
    f = lambda Z: np.sin(Z[:, 0]) + 0.5 * np.cos(1.5 * Z[:, 1])  # noqa: E731  (input 2 is irrelevant)
    y = f(X) + 0.05 * rng.normal(size=n)
    gp = fit_fitc(X, y, FitcSettings(seed=0))
    ls = gp.lengthscales
    assert ls[2] > 10 * max(ls[0], ls[1])
    Xt = rng.uniform(-2.8, 2.8, size=(500, 3))
    rmse = np.sqrt(np.mean((gp.mean(Xt) - f(Xt)) ** 2))
    assert rmse < 0.05
    assert gp.info.restarts_run == 10 and gp.info.restarts_failed == 0
    # variance: small inside the data, back to the prior far away
    assert gp.variance(Xt).max() < 0.01
    assert gp.variance(np.array([[30.0, 30.0, 0.0]]))[0] > 0.5 * gp.y_std**2


def test_mean_jacobian_matches_finite_differences():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(300, 4)) * np.array([1.0, 2.0, 0.5, 3.0]) + 5.0
    y = np.tanh(X[:, 0] - 5) * X[:, 1] + 0.01 * rng.normal(size=300)
    gp = fit_fitc(X, y, FitcSettings(num_restarts=2, seed=1))
    Xs = X[:50] + 0.1
    mean, jac = gp.mean_and_jacobian(Xs)
    assert np.allclose(mean, gp.mean(Xs), rtol=1e-9, atol=1e-9)
    eps = 1e-4  # central differences; smaller steps drown in the rounding of the mean's weighted sum
    fd = np.stack([(gp.mean(Xs + eps * e) - gp.mean(Xs - eps * e)) / (2 * eps) for e in np.eye(4)], axis=1)
    assert np.max(np.abs(jac - fd)) < 1e-6 * np.max(np.abs(jac))


def test_subsample_screening_matches_full_restarts():
    rng = np.random.default_rng(4)
    X = rng.uniform(-3, 3, size=(3000, 2))
    y = np.sin(X[:, 0]) * X[:, 1] + 0.1 * rng.normal(size=3000)
    screened = fit_fitc(X, y, FitcSettings(num_restarts=4, screen_subsample=800, seed=0))
    full = fit_fitc(X, y, FitcSettings(num_restarts=4, screen_subsample=10**9, seed=0))
    assert screened.info.nlml_per_point <= full.info.nlml_per_point + 1e-3


@pytest.mark.parametrize(
    "X, y, settings, message",
    [
        (np.array([[0.0], [np.nan]]), np.zeros(2), FitcSettings(), "NaN"),
        (np.array([[0.0], [1.0]]), np.array([0.0, np.inf]), FitcSettings(), "NaN or inf"),
        (np.zeros((0, 2)), np.zeros(0), FitcSettings(), "non-empty"),
        (np.zeros((5, 2)), np.zeros(4), FitcSettings(), r"\[n\]"),
        (np.random.default_rng(0).normal(size=(5, 2)), np.zeros(5), FitcSettings(num_inducing=6), "larger than"),
    ],
)
def test_bad_input_raises_clear_value_error(X, y, settings, message):
    with pytest.raises(ValueError, match=message):
        fit_fitc(X, y, settings)


def test_predictor_rejects_wrong_input_width():
    rng = np.random.default_rng(5)
    gp = fit_fitc(rng.normal(size=(30, 2)), rng.normal(size=30), FitcSettings(num_restarts=1))
    with pytest.raises(ValueError, match="shape"):
        gp.mean(np.zeros((3, 3)))


def test_settings_validation():
    with pytest.raises(ValueError):
        FitcSettings(num_restarts=0)


def test_linear_prior_mean_extrapolates_along_the_plane_and_its_jacobian_is_exact(tmp_path):
    """y = 3 x0 - 2 x1 + 0.3 sin(2 x0): inside the data the GP fits the wiggle; 10 standard
    deviations out, the zero-mean GP reverts to the mean, the linear one follows the plane.
    The mean's Jacobian matches central finite differences; the model file keeps the plane."""
    from autopilot.learning.dynamics import DynamicsLayout, DynamicsModel, LearnedRate
    from autopilot.learning.model_file import load_model, save_model

    rng = np.random.default_rng(5)
    X = rng.normal(size=(400, 2))
    y = 3 * X[:, 0] - 2 * X[:, 1] + 0.3 * np.sin(2 * X[:, 0]) + 0.01 * rng.normal(size=400)
    far = np.array([[10.0, -10.0]])
    zero = fit_fitc(X, y, FitcSettings(num_restarts=2, prior_mean="zero"))
    lin = fit_fitc(X, y, FitcSettings(num_restarts=2, prior_mean="linear", objective="vfe"))
    plane = 3 * far[0, 0] - 2 * far[0, 1]
    assert abs(lin.mean(far)[0] - plane) < 0.1 * abs(plane)
    assert abs(zero.mean(far)[0] - plane) > 0.5 * abs(plane)
    Xs = rng.normal(size=(5, 2))
    assert np.max(np.abs(lin.mean(Xs) - (3 * Xs[:, 0] - 2 * Xs[:, 1] + 0.3 * np.sin(2 * Xs[:, 0])))) < 0.1
    _, jac = lin.mean_and_jacobian(Xs)
    eps = 1e-6
    fd = np.stack([(lin.mean(Xs + eps * e) - lin.mean(Xs - eps * e)) / (2 * eps) for e in np.eye(2)], axis=1)
    assert np.allclose(jac, fd, atol=1e-5)
    layout = DynamicsLayout(("v_mps",), ("f_n",), 0.1, (LearnedRate("v_mps", ("v_mps", "f_n")),))
    model = DynamicsModel(layout, (lin,), X.min(0), X.max(0))
    loaded = load_model(save_model(model, tmp_path / "lin.npz"))
    assert np.allclose(loaded.gps[0].mean(far), lin.mean(far))
    # the fast rollout (its own inlined mean) agrees with step-by-step prediction, plane included
    A = rng.normal(size=(6, 1))
    steps = [np.array([0.5])]
    for a in A:
        steps.append(model.predict(steps[-1][None, :], a[None, :])[0])
    assert np.allclose(model.rollout(np.array([0.5]), A), np.stack(steps))
