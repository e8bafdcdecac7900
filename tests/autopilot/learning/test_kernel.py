import numpy as np

from autopilot.learning.kernel import ArdSquaredExponential


def test_kernel_value_matches_formula():
    k = ArdSquaredExponential(np.log(1.5), np.log(np.array([0.5, 2.0])))
    a, b = np.array([[0.1, -0.3]]), np.array([[0.4, 0.9]])
    expected = 1.5**2 * np.exp(-0.5 * (((0.1 - 0.4) / 0.5) ** 2 + ((-0.3 - 0.9) / 2.0) ** 2))
    assert np.isclose(k(a, b)[0, 0], expected, rtol=1e-14)


def test_hyper_and_input_gradients_match_finite_differences():
    rng = np.random.default_rng(1)
    A, B = rng.normal(size=(5, 3)), rng.normal(size=(4, 3))
    theta = np.array([0.2, -0.1, 0.3, 0.5])
    k = ArdSquaredExponential(theta[0], theta[1:])
    grads = k.grad_hyper(A, B, k(A, B))
    eps = 1e-6
    for j in range(4):
        e = np.zeros(4)
        e[j] = eps
        kp, km = ArdSquaredExponential(*_split(theta + e)), ArdSquaredExponential(*_split(theta - e))
        fd = (kp(A, B) - km(A, B)) / (2 * eps)
        assert np.allclose(grads[j], fd, rtol=1e-6, atol=1e-9)
    gx = k.grad_x(A, B, k(A, B))
    for i in range(3):
        e = np.zeros(3)
        e[i] = eps
        fd = (k(A + e, B) - k(A - e, B)) / (2 * eps)
        assert np.allclose(gx[:, :, i], fd, rtol=1e-6, atol=1e-9)


def _split(theta):
    return theta[0], theta[1:]
