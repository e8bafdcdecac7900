import numpy as np
import pytest

from autopilot.experiments.cartpole import random_force_episodes
from autopilot.learning.dynamics import DynamicsLayout, LearnedRate, train_dynamics
from autopilot.learning.fitc import FitcSettings
from autopilot.learning.presets import cartpole_layout, quadrotor_layout
from autopilot.vocabulary import QUAD_STATES, QUAD_TARGET_HISTORY
from sim.cartpole import CartPoleEnv


@pytest.fixture(scope="module")
def cartpole_model():
    S, U = random_force_episodes(CartPoleEnv(), 25, seed=1)
    X = np.concatenate([s[:-1] for s in S])
    A = np.concatenate([u[:-1] for u in U])
    Xn = np.concatenate([s[1:] for s in S])
    return train_dynamics(cartpole_layout("ard"), X, A, Xn, FitcSettings(num_restarts=3, seed=0))


def test_linearize_matches_finite_differences(cartpole_model):
    rng = np.random.default_rng(0)
    X = rng.normal(size=(20, 4)) * [0.5, 0.5, 0.1, 0.5]
    A = rng.uniform(-5, 5, size=(20, 1))
    Fx, Fa, f = cartpole_model.linearize(X, A)
    assert Fx.shape == (20, 4, 4) and Fa.shape == (20, 4, 1) and f.shape == (20, 4)
    assert np.allclose(f, cartpole_model.predict(X, A))
    eps = 1e-4  # central differences; smaller steps drown in the rounding of the GP's mean sum
    for i in range(4):
        e = np.zeros(4)
        e[i] = eps
        fd = (cartpole_model.predict(X + e, A) - cartpole_model.predict(X - e, A)) / (2 * eps)
        assert np.allclose(Fx[:, :, i], fd, rtol=1e-5, atol=1e-8)
    fd = (cartpole_model.predict(X, A + eps) - cartpole_model.predict(X, A - eps)) / (2 * eps)
    assert np.allclose(Fa[:, :, 0], fd, rtol=1e-5, atol=1e-8)
    # kinematics are exact Euler rows
    assert np.allclose(Fx[:, 0, :], [1.0, 0.02, 0.0, 0.0])
    # the declared pattern covers every nonzero
    outside = np.concatenate([Fx, Fa], axis=2)[:, ~cartpole_model.jacobian_pattern()]
    assert np.all(outside == 0.0)


def test_model_predicts_the_true_cart_pole(cartpole_model):
    env = CartPoleEnv()
    x, _ = env.reset(seed=123)
    for force in [3.0, -2.0, 5.0, 0.0, -4.0]:
        pred = cartpole_model.step(x, [force])
        x, *_ = env.step([force])
        assert np.allclose(pred, x, atol=2e-3)


def test_rollout_equals_repeated_predict(cartpole_model):
    rng = np.random.default_rng(4)
    A = rng.uniform(-5, 5, size=(30, 1))
    x = np.array([0.1, 0.0, 0.05, 0.0])
    X = cartpole_model.rollout(x, A)
    for t in range(30):
        x = cartpole_model.predict(x[None], A[t : t + 1])[0]
        assert np.allclose(X[t + 1], x, rtol=1e-10, atol=1e-12)


def test_std_shape_and_kinematic_rows(cartpole_model):
    X, A = np.zeros((7, 4)), np.zeros((7, 1))
    s = cartpole_model.std(X, A)
    assert s.shape == (7, 4)
    assert np.all(s[:, [0, 2]] == 0.0) and np.all(s[:, [1, 3]] > 0.0)
    assert cartpole_model.std(X + [0, 0, 3.0, 0], A)[0, 3] > s[0, 3]  # far from data: more uncertain


def test_bad_inputs(cartpole_model):
    with pytest.raises(ValueError, match="NaN"):
        cartpole_model.linearize(np.full((3, 4), np.nan), np.zeros((3, 1)))
    with pytest.raises(ValueError, match="expected"):
        cartpole_model.linearize(np.zeros((3, 4)), np.zeros((2, 1)))
    with pytest.raises(ValueError, match="unknown input name"):
        DynamicsLayout(("x_m", "v_mps"), ("f_n",), 0.1, (LearnedRate("v_mps", ("bogus",)),), (("x_m", "v_mps"),))
    with pytest.raises(ValueError, match="missing"):
        DynamicsLayout(("x_m", "v_mps"), ("f_n",), 0.1, (LearnedRate("v_mps", ("f_n",)),))
    with pytest.raises(ValueError, match="no transitions"):
        train_dynamics(cartpole_layout(), np.zeros((0, 4)), np.zeros((0, 1)), np.zeros((0, 4)))


def test_quadrotor_layout_is_consistent():
    layout = quadrotor_layout()
    assert layout.p == 12 and layout.q == 2 and layout.state_names[:8] == QUAD_STATES
    assert layout.state_names[8:] == QUAD_TARGET_HISTORY
    assert DynamicsLayout.from_dict(layout.to_dict()) == layout
    copies = ("roll_target_rad", "roll_target_prev_rad", "roll_target_prev2_rad")
    assert layout.delayed_copies("roll_target_rad") == copies
    plain = quadrotor_layout(target_history=False)
    assert plain.state_names == QUAD_STATES and plain.delays == ()


def test_delays_shift_the_targets_and_their_jacobians_are_exact():
    """The target history is a shift register: next prev = this target, next prev2 = this prev;
    the Jacobians of the delayed rows are exact (finite differences of `predict`), and `rollout`
    agrees with repeated `predict`."""
    rng = np.random.default_rng(3)
    layout = quadrotor_layout()
    X, A = rng.normal(size=(80, 12)) * 0.2, rng.normal(size=(80, 2)) * 0.2
    Xn = X + 0.01 * rng.normal(size=X.shape)
    model = train_dynamics(layout, X, A, Xn, FitcSettings(num_restarts=1, num_inducing=8))
    x, a = X[:5], A[:5]
    nxt = model.predict(x, a)
    np.testing.assert_array_equal(nxt[:, 8:10], a)
    np.testing.assert_array_equal(nxt[:, 10:12], x[:, 8:10])
    Fx, Fa, f = model.linearize(x, a)
    np.testing.assert_allclose(f, nxt)
    h = 1e-6
    for j in range(14):
        dz = np.zeros(14)
        dz[j] = h
        up = model.predict(x + dz[:12], a + dz[12:])
        dn = model.predict(x - dz[:12], a - dz[12:])
        col = Fx[:, :, j] if j < 12 else Fa[:, :, j - 12]
        np.testing.assert_allclose(col, (up - dn) / (2 * h), atol=1e-5)
    mask = model.jacobian_pattern()
    assert mask[8, 12] and mask[10, 8] and not mask[8, 0]
    states = model.rollout(x[0], A[:6])
    step = x[:1]
    for t in range(6):
        step = model.predict(step, A[t : t + 1])
        np.testing.assert_allclose(states[t + 1], step[0], atol=1e-12)


def test_a_delay_needs_a_known_source():
    with pytest.raises(ValueError, match="source"):
        DynamicsLayout(
            ("x_m", "v_mps", "f_prev_n"),
            ("f_n",),
            0.1,
            (LearnedRate("v_mps", ("f_n",)),),
            (("x_m", "v_mps"),),
            delays=(("f_prev_n", "bogus"),),
        )
    with pytest.raises(ValueError, match="before it"):  # a copy of a copy after its source, one order for all
        DynamicsLayout(
            ("x_m", "v_mps", "f_prev2_n", "f_prev_n"),
            ("f_n",),
            0.1,
            (LearnedRate("v_mps", ("f_prev_n", "f_prev2_n")),),
            (("x_m", "v_mps"),),
            delays=(("f_prev2_n", "f_prev_n"), ("f_prev_n", "f_n")),
        )


def test_the_gp_switched_off_leaves_the_least_squares_plane_of_its_prior_mean():
    """`mean_only`: each rate is the linear prior mean alone, which is least squares on the
    standardized data (an independent fit with numpy's lstsq)."""
    from autopilot.learning.dynamics import mean_only

    layout = DynamicsLayout(
        state_names=("x", "v"),
        action_names=("u",),
        dt_s=0.1,
        learned=(LearnedRate("v", ("v", "u")),),
        kinematics=(("x", "v"),),
    )
    rng = np.random.default_rng(3)
    X = rng.normal(size=(300, 2))
    A = rng.normal(size=(300, 1))
    rate = -0.5 * X[:, 1] + 2.0 * A[:, 0] + 0.8 * np.sin(3 * X[:, 1])  # a plane and a curve
    Xn = X + 0.1 * np.column_stack([X[:, 1], rate])
    model = train_dynamics(layout, X, A, Xn, FitcSettings(num_restarts=2, seed=0, prior_mean="linear"))
    plain = mean_only(model)
    Z = np.column_stack([X[:, 1], A[:, 0]])
    Zs = (Z - Z.mean(0)) / Z.std(0)
    ys = (rate - rate.mean()) / rate.std()
    w, *_ = np.linalg.lstsq(Zs, ys, rcond=None)
    plane = rate.mean() + rate.std() * Zs @ w
    assert plain.predict(X, A)[:, 1] == pytest.approx(X[:, 1] + 0.1 * plane, abs=1e-6)
    curve_error = lambda m: np.sqrt(np.mean((m.predict(X, A)[:, 1] - Xn[:, 1]) ** 2))  # noqa: E731
    assert curve_error(model) < 0.5 * curve_error(plain)  # the GP adds the curve
    with pytest.raises(ValueError, match="zero prior mean"):
        mean_only(train_dynamics(layout, X, A, Xn, FitcSettings(num_restarts=1, seed=0)))


def test_the_stacked_gps_equal_each_fitc_predictor(cartpole_model):
    """`StackedGps` (all GPs in one set of array operations) against each `FitcPredictor` alone, the
    reference: means, Jacobians and variances, with one GP of fewer inducing points (padded) and a
    linear prior mean on it, the other without."""
    import dataclasses

    from autopilot.learning.fitc import fitc_posterior

    rng = np.random.default_rng(7)
    gp0, c0 = cartpole_model.gps[0], cartpole_model._cols[0]
    Zd = rng.normal(size=(200, len(c0)))
    small = fitc_posterior(
        Zd, Zd @ rng.normal(size=len(c0)), Zd[:13], gp0.theta, linear_weights=rng.normal(size=len(c0))
    )
    model = dataclasses.replace(cartpole_model, gps=(small, *cartpole_model.gps[1:]))
    assert len(small.mean_weights) == 13 < len(model.gps[1].mean_weights) and model.gps[1].linear_weights is None
    X = rng.normal(size=(9, 4)) * [0.5, 0.5, 0.1, 0.5]
    A = rng.uniform(-5, 5, size=(9, 1))
    Fx, Fa, f = model.linearize(X, A)
    Z, dt, idx = np.concatenate([X, A], axis=1), model.layout.dt_s, model.layout.index
    J = np.concatenate([Fx, Fa], axis=2)
    std = model.std(X, A)
    for r, gp, c in zip(model.layout.learned, model.gps, model._cols):
        mean, jac = gp.mean_and_jacobian(Z[:, c])
        i = idx(r.state)
        assert np.allclose(f[:, i], X[:, i] + dt * mean, rtol=1e-9, atol=1e-9)  # sums in another order
        assert np.allclose(J[:, i, c] - (np.arange(J.shape[2])[c] == i), dt * jac, rtol=1e-9, atol=1e-9)
        assert np.all(np.delete(J[:, i, :], np.append(c, i), axis=1) == 0.0)
        assert np.allclose(std[:, i], dt * np.sqrt(gp.variance(Z[:, c], include_noise=True)), rtol=1e-10)
    assert np.allclose(model.predict(X, A), f, rtol=0, atol=1e-14)
    assert np.allclose(model.rollout(X[0], A)[1], f[0], rtol=0, atol=1e-12)
