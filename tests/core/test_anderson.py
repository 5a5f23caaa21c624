import numpy as np

from strain_morph.core.anderson import Anderson


def _linear_map(k=6, seed=0):
    """g(x) = M x + b with M a contraction of spectral radius 0.95: (g, fixed point)."""
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(k, k)))
    M = Q @ np.diag(np.linspace(0.5, 0.95, k)) @ Q.T
    b = rng.normal(size=k)
    return (lambda x: M @ x + b), np.linalg.solve(np.eye(k) - M, b)


def test_on_a_linear_map_it_reaches_the_fixed_point_in_dimension_plus_one_steps():
    # with a window at least the dimension, Anderson mixing on an affine map is GMRES on
    # (I - M) x = b: exact after k + 1 images
    k = 6
    g, star = _linear_map(k)
    x, mixing = np.zeros(k), Anderson(window=k)
    for _ in range(k + 1):
        x = mixing.step(x, g(x))
    assert np.abs(x - star).max() < 1e-9
    plain = np.zeros(k)
    for _ in range(k + 1):
        plain = g(plain)
    assert np.abs(plain - star).max() > 1e-2      # the plain iteration is far from it


def test_window_zero_and_reset_give_the_plain_image():
    g, _ = _linear_map()
    x = np.ones(6)
    plain = Anderson(window=0)
    for _ in range(3):
        assert np.array_equal(plain.step(x, g(x)), g(x))
        x = g(x)
    mixing = Anderson(window=3)
    mixing.step(x, g(x))
    mixing.reset()
    assert np.array_equal(mixing.step(g(x), g(g(x))), g(g(x)))


def test_the_window_bounds_the_history():
    g, star = _linear_map(k=12)
    x, mixing = np.zeros(12), Anderson(window=3)
    for _ in range(60):
        x = mixing.step(x, g(x))
    assert len(mixing._dF) == 3
    assert np.abs(x - star).max() < 1e-8          # still converges, with three differences
