import numpy as np
import pytest

from sim.cartpole import CartPoleEnv, CartPoleParams


def test_reset_is_seeded_and_within_start_box():
    env = CartPoleEnv()
    a, _ = env.reset(seed=5)
    b, _ = env.reset(seed=5)
    assert np.array_equal(a, b)
    assert abs(a[0]) <= 1.0 and abs(a[2]) <= np.deg2rad(10) and a[1] == a[3] == 0.0


def test_euler_step_and_termination():
    env = CartPoleEnv()
    env.reset(state=np.array([0.0, 1.0, 0.0, 0.0]))
    x, r, term, trunc, info = env.step([100.0])
    assert info["force_n"] == 10.0  # clipped
    assert np.isclose(x[0], 0.02) and x[1] > 1.0 and x[3] < 0.0  # pushing right tips the pole left
    assert r == pytest.approx(-(0.02**2))
    env.reset(state=np.array([2.39, 1.0, 0.0, 0.0]))
    assert env.step([0.0])[2] is True
    env = CartPoleEnv(CartPoleParams(max_steps=3))
    env.reset(state=np.zeros(4))
    results = [env.step([0.0]) for _ in range(3)]
    assert [r[3] for r in results] == [False, False, True]


def test_non_finite_action_is_refused():
    env = CartPoleEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step([np.nan])


def test_one_step_against_the_equations_by_hand():
    # x = 0, xdot = 0.5, theta = 0.1, thetadot = -0.2, F = 10 N; total mass 1.1 kg, m l = 0.05 kg m
    # temp = (10 + 0.05 * 0.04 * sin 0.1) / 1.1 = 9.09109061
    # thetaacc = (9.8 sin 0.1 - cos 0.1 * temp) / (0.5 (4/3 - 0.1 cos^2 0.1 / 1.1)) = -8.06730545 / 0.62166515
    #          = -12.97693
    # xacc = temp - 0.05 * thetaacc * cos 0.1 / 1.1 = 9.67801
    env = CartPoleEnv()
    env.reset(state=np.array([0.0, 0.5, 0.1, -0.2]))
    x, *_ = env.step([10.0])
    expected = [0.0 + 0.02 * 0.5, 0.5 + 0.02 * 9.67801, 0.1 + 0.02 * -0.2, -0.2 + 0.02 * -12.97693]
    assert np.allclose(x, expected, atol=2e-6)
