"""StrainSolver (paper 5.3): derivatives against finite differences, the
Dirichlet rows of the gauge, the reused-factor path against a direct solve, and
the convergence tests."""

import numpy as np
import pytest

from strain_morph.core import Cancelled, MorphError
from strain_morph.core.meshes import box_tets, twist
from strain_morph.core.meshes import orient_tets
from strain_morph.core.solver import StrainSolver
from strain_morph.core.strain import green_strain


def bar(shape=(4, 2, 2), size=(2.0, 1.0, 1.0)):
    P, T = box_tets(shape, size)
    return P, orient_tets(P, T)


GAUGE = [0, 1, 2, 3 * 4 + 1, 3 * 4 + 2, 3 * 5 + 2]


def _state(seed=0):
    """A bar, a target strain field from a twist, and a perturbed, non-inverted position."""
    P, T = bar()
    rng = np.random.default_rng(seed)
    target = green_strain(P, T, twist(P, 0.8))
    X = twist(P, 0.3) + 0.01 * rng.standard_normal(P.shape)
    return P, T, target, X


@pytest.mark.parametrize("volume_weight", [0.0, 1.0])
def test_gradient_matches_finite_differences_of_energy(volume_weight):
    P, T, target, X = _state()
    s = StrainSolver(P, T, [], volume_weight=volume_weight)
    F, r, W = s.energy_terms(X, target)
    phi, _ = s.linearize(F, r)
    h = 1e-6
    fd = np.empty(X.size)
    for k in range(X.size):
        d = np.zeros(X.size)
        d[k] = h
        fd[k] = (s.energy_terms(X + d.reshape(X.shape), target)[2]
                 - s.energy_terms(X - d.reshape(X.shape), target)[2]) / (2 * h)
    np.testing.assert_allclose(phi, fd, rtol=1e-6, atol=1e-9 * np.abs(fd).max())


@pytest.mark.parametrize("volume_weight", [0.0, 1.0])
@pytest.mark.parametrize("mode", ["newton", "gauss-newton", "projected"])
def test_newton_matrix(mode, volume_weight):
    """"newton" is the exact Hessian (FD of the gradient), with the volume term too; the
    others are PSD and differ from it by (a part of) the second-order terms."""
    P, T, target, X = _state(1)
    s = StrainSolver(P, T, [], volume_weight=volume_weight)
    F, r, _ = s.energy_terms(X, target)
    _, K = s.linearize(F, r, mode)
    K = K.toarray()
    np.testing.assert_allclose(K, K.T, atol=1e-12 * np.abs(K).max())
    if mode == "newton":
        h = 1e-6
        H = np.empty((X.size, X.size))
        for k in range(X.size):
            d = np.zeros(X.size)
            d[k] = h
            gp = s.linearize(*s.energy_terms(X + d.reshape(X.shape), target)[:2])[0]
            gm = s.linearize(*s.energy_terms(X - d.reshape(X.shape), target)[:2])[0]
            H[:, k] = (gp - gm) / (2 * h)
        np.testing.assert_allclose(K, H, atol=1e-6 * np.abs(H).max())
    else:
        assert np.linalg.eigvalsh(K).min() > -1e-10 * np.abs(K).max()


def test_fixed_dofs_are_identity_rows_with_zero_gradient():
    P, T, target, X = _state(2)
    s = StrainSolver(P, T, GAUGE)
    F, r, _ = s.energy_terms(X, target)
    phi, K = s.linearize(F, r)
    K = K.toarray()
    for d in GAUGE:
        e = np.zeros(len(K))
        e[d] = 1.0
        np.testing.assert_array_equal(K[d], e)
        np.testing.assert_array_equal(K[:, d], e)
        assert phi[d] == 0.0


def test_compatible_target_is_reached_exactly():
    """Strain of a real deformation: W goes to ~0 and the positions are that deformation."""
    P, T = bar((6, 2, 2), (3.0, 1.0, 1.0))
    goal = twist(P, 0.6)
    goal = goal - goal[0]  # gauge: vertex 0 at the origin ...
    s = StrainSolver(P, T, [0, 1, 2])
    # ... and only translations fixed: the rotation is free, so compare shapes via strain
    target = green_strain(P, T, goal)
    X, info = s.solve(target, P)
    assert info.converged
    # W at the stop is below the stop rule's own bound, ftol times the field's energy scale
    scale = 0.5 * float(s.vol @ np.einsum("ec,ec->e", target, target))
    assert info.energy <= s.ftol * scale
    np.testing.assert_allclose(green_strain(P, T, X), green_strain(P, T, goal), atol=1e-7)
    assert info.min_volume_ratio > 0


#: the linear solves as they were before GMRES restarts, the refresh of stale factors and the
#: step size in the stop rule
PREVIOUS_LINEAR = dict(krylov_restarts=1, refresh=0, step_stop=0.0)


@pytest.mark.parametrize("options", [{}, PREVIOUS_LINEAR], ids=["default", "previous"])
def test_reused_factor_path_matches_direct_solve(options):
    """Above the size threshold the solver preconditions GMRES with older,
    turned, single-precision factors; it must reach the same minimum as a
    fresh double-precision LU every iteration. (Positions are compared through
    their strain: half way through a twist W has a nearly flat direction, a
    slight sideways bend, along which two converged solutions may differ.)"""
    P, T = bar((24, 4, 4), (6.0, 1.0, 1.0))  # 3 * 625 dofs
    fixed = [0, 1, 2, 3 * 24 + 1, 3 * 24 + 2, 3 * 26 + 2]
    goal = twist(P, 1.5)
    # wtol=0: only the strict stop rules, so that this compares the linear algebra
    direct = StrainSolver(P, T, fixed, reuse=False, wtol=0.0)
    reused = StrainSolver(P, T, fixed, wtol=0.0, direct_ratio=0.0, **options)
    reused.linear.reuse_min_size = 0
    X_d, X_r = P.copy(), P.copy()
    for t in np.linspace(0.1, 0.9, 9):
        target = t * green_strain(P, T, goal)
        X_d, info_d = direct.solve(target, X_d)
        X_r, info_r = reused.solve(target, X_r)
        assert info_d.converged and info_r.converged
        assert abs(info_r.energy - info_d.energy) <= 1e-3 * info_d.energy
        e_d, e_r = green_strain(P, T, X_d), green_strain(P, T, X_r)
        assert np.linalg.norm(e_r - e_d) <= 0.02 * np.linalg.norm(target)
    assert reused.factorizations < direct.factorizations / 3  # the reuse is real


def test_cheap_factorization_is_solved_directly():
    """Above the size threshold a system whose LU costs few solves (a thin bar fills in
    little) gets a fresh double-precision LU every iteration: the same steps as the direct
    solver (to rounding: its first factors were single precision); with direct_ratio = 0 the
    reused factors and GMRES run instead."""
    P, T = bar((24, 4, 4), (6.0, 1.0, 1.0))
    fixed = [0, 1, 2, 3 * 24 + 1, 3 * 24 + 2, 3 * 26 + 2]
    target = 0.5 * green_strain(P, T, twist(P, 1.5))
    direct = StrainSolver(P, T, fixed, reuse=False)
    chosen = StrainSolver(P, T, fixed)
    reused = StrainSolver(P, T, fixed, direct_ratio=0.0)
    chosen.linear.reuse_min_size = reused.linear.reuse_min_size = 0
    X_d, info_d = direct.solve(target, P)
    X_c, info_c = chosen.solve(target, P)
    X_r, info_r = reused.solve(target, P)
    assert chosen.direct
    assert info_c.iterations == info_d.iterations and info_c.krylov_iterations == 0
    assert np.abs(X_c - X_d).max() <= 1e-12 * np.ptp(P)
    assert info_r.krylov_iterations > 0


def test_line_search_never_inverts_and_reports_volume_ratio():
    P, T = bar()
    s = StrainSolver(P, T, GAUGE)
    target = np.zeros((len(T), 6))
    target[:, 0] = -0.45  # compress x to sqrt(0.1) of its length: far from the start
    X, info = s.solve(target, P)
    ratios = s.volume_ratios(X)
    assert ratios.min() > 0
    assert info.min_volume_ratio == pytest.approx(ratios.min())


def test_a_strain_no_deformation_has_is_refused_not_crushed():
    P, T = bar()
    target = np.zeros((len(T), 6))
    target[3, 3:] = (0.1, 0.9, 0.9)  # unit axes at angles no three vectors have
    with pytest.raises(MorphError, match="tetrahedron 3 is no deformation's"):
        StrainSolver(P, T, GAUGE).solve(target, P)
    X, info = StrainSolver(P, T, GAUGE, volume_weight=0.0).solve(target, P)  # eq. (5) alone
    assert StrainSolver(P, T, GAUGE).volume_ratios(X).min() > 0
    with_volume = np.zeros((len(T), 7))
    with_volume[:, 6] = 1.0
    with_volume[2, 6] = 0.0
    with pytest.raises(MorphError, match="volume ratio asked of tetrahedron 2 is not positive"):
        StrainSolver(P, T, GAUGE).solve(with_volume, P)


def test_a_volume_ratio_given_with_the_target_is_aimed_at():
    """Zero strain asked with the volume ratio 1.2 everywhere: the bar grows uniformly (rigid
    motion aside), by the homogeneous minimiser of 3/2 e(s)^2 + 1/2 (log(s^3 / 1.2))^2; the
    strain's own volume ratio (six columns) keeps it as it is."""
    from scipy.optimize import minimize_scalar

    P, T = bar()
    at = lambda *x: int(np.flatnonzero(np.all(np.isclose(P, x), axis=1))[0])  # noqa: E731
    a, b, c = at(0, 0, 0), at(2, 0, 0), at(0, 1, 0)  # a gauge of rigid motions alone (5.1)
    gauge = [3 * a, 3 * a + 1, 3 * a + 2, 3 * b + 1, 3 * b + 2, 3 * c + 2]
    target = np.zeros((len(T), 7))
    target[:, 6] = 1.2
    X, info = StrainSolver(P, T, gauge).solve(target, P)
    assert info.converged
    e = lambda x: 0.5 * (x * x - 1.0)  # noqa: E731
    s = minimize_scalar(lambda x: 1.5 * e(x) ** 2 + 0.5 * np.log(x**3 / 1.2) ** 2,
                        bounds=(1.0, 1.2), method="bounded", options={"xatol": 1e-12}).x
    d = lambda Y: np.linalg.norm(Y[:, None] - Y[None], axis=2)  # noqa: E731
    np.testing.assert_allclose(d(X), s * d(P), atol=1e-6)
    X6, _ = StrainSolver(P, T, gauge).solve(target[:, :6], P)
    np.testing.assert_allclose(d(X6), d(P), atol=1e-9)


def test_cancel_is_checked_every_iteration():
    import threading

    P, T, target, X = _state(3)
    s = StrainSolver(P, T, GAUGE)
    ev = threading.Event()
    ev.set()
    with pytest.raises(Cancelled):
        s.solve(target, X, cancel=ev)


def test_relative_stop_rule_is_close_to_the_strict_minimum():
    """wtol and the look-ahead (off by default) end a frame when the Newton model says
    less than about wtol/2 of W is left to gain; along a twist the frames must then sit
    within a fraction of a percent of the energy the default strict rules reach."""
    P, T = bar((24, 4, 4), (6.0, 1.0, 1.0))
    fixed = [0, 1, 2, 3 * 24 + 1, 3 * 24 + 2, 3 * 26 + 2]
    goal = green_strain(P, T, twist(P, 1.5))
    strict = StrainSolver(P, T, fixed)
    default = StrainSolver(P, T, fixed, wtol=1e-3, look=0.05)
    X_s, X_d = P.copy(), P.copy()
    its_s = its_d = 0
    for t in np.linspace(0.05, 0.95, 19):
        X_s, info_s = strict.solve(t * goal, X_s)
        X_d, info_d = default.solve(t * goal, X_d)
        its_s, its_d = its_s + info_s.iterations, its_d + info_d.iterations
        assert info_d.converged
        assert info_d.energy <= 1.005 * info_s.energy + 1e-14
    assert its_d < its_s  # and the relative rules are what saves iterations


def _twist_path(reuse):
    """A bar followed with strict direct solves to half of a twist; the solver under test
    (direct, or with the reused factors) has solved the last frame once more."""
    P, T = bar((24, 4, 4), (6.0, 1.0, 1.0))
    fixed = [0, 1, 2, 3 * 24 + 1, 3 * 24 + 2, 3 * 26 + 2]
    strict = dict(ftol=1e-16, xtol=1e-13, max_iter=100)
    direct = StrainSolver(P, T, fixed, reuse=False, **strict)
    goal = green_strain(P, T, twist(P, 1.5))
    X = P.copy()
    for t in np.linspace(0.1, 0.5, 5):  # follow the path to t = 0.5
        X, _ = direct.solve(t * goal, X)
    s = StrainSolver(P, T, fixed, **strict)
    s.linear.reuse_min_size = 0 if reuse else 10**9
    s.linear.direct_ratio = 0.0  # reused factors even where a fresh LU would be cheaper
    s.solve(0.5 * goal, X)
    return P, T, fixed, direct, s, goal, X


@pytest.mark.parametrize("reuse", [False, True], ids=["direct", "reused factors"])
def test_tangent_is_the_rate_of_the_path_of_minima(reuse):
    """K dX/dt = -d phi/dt: the tangent at t = 0.5 against the central difference of two
    strict direct solves at 0.5 -+ h, with a fresh LU and with the reused factors."""
    P, T, fixed, direct, s, goal, X = _twist_path(reuse)
    h = 1e-3
    V = s.tangent(0.5 * goal, (0.5 + 1e-6) * goal, 1e-6)  # the last solve's own matrix
    Xp, _ = direct.solve((0.5 + h) * goal, X + h * V)
    Xm, _ = direct.solve((0.5 - h) * goal, X - h * V)
    fd = (Xp - Xm) / (2 * h)
    assert np.abs(V - fd).max() <= 1e-3 * np.abs(fd).max()
    V_at = s.tangent(0.5 * goal, (0.5 + 1e-6) * goal, 1e-6, X)  # assembled at X
    assert np.abs(V_at - fd).max() <= 1e-3 * np.abs(fd).max()
    assert np.all(V[np.array(fixed) // 3, np.array(fixed) % 3] == 0.0)


def test_tangent_is_exact_with_stale_factors():
    """A tangent is solved to its own tolerance whatever factors the solver holds: with the
    factors of an earlier frame (t = 0.4 for a tangent at 0.5) and GMRES cycles of 3 to 12
    iterations, whose answers are off by 1e-4 to 0.5 of the right-hand side, the rate equals
    the one from a fresh LU of the matrix at X."""
    P, T, fixed, direct, s, goal, X = _twist_path(True)
    ref = direct.tangent(0.5 * goal, (0.5 + 1e-6) * goal, 1e-6, X)
    for cycle in range(3, 13):
        s.reset_preconditioner()
        s.linear.krylov_max = 40
        s.solve(0.4 * goal, X.copy())  # the factors at hand: of an earlier frame's matrix
        s.linear.krylov_max = cycle
        V = s.tangent(0.5 * goal, (0.5 + 1e-6) * goal, 1e-6, X)
        assert np.abs(V - ref).max() <= 1e-6 * np.abs(ref).max(), cycle


def test_a_singular_newton_matrix_fails_the_step_not_the_morph(monkeypatch):
    # SuperLU raises on an exactly singular matrix (a tet all but flat on a hard path): the
    # Newton step fails instead, the continuation halves its step and carries on, and the frame
    # is reported if it stays unconverged; the morph never dies with the factorization's error
    from strain_morph.core import linear_solve, morph_tets

    P, T = box_tets((6, 1, 1), (3.0, 0.5, 0.5))
    target = twist(P, np.pi / 2)
    times = np.linspace(0.0, 1.0, 5)
    clean = morph_tets(P, T, target, times)
    real, calls = linear_solve.LinearSolver.solve, [0]

    def singular_once(self, K, rhs, F, definite=False):
        calls[0] += 1
        if calls[0] == 3:
            raise RuntimeError("Factor is exactly singular")
        return real(self, K, rhs, F, definite)

    monkeypatch.setattr(linear_solve.LinearSolver, "solve", singular_once)
    r = morph_tets(P, T, target, times)
    assert calls[0] > 3
    L = np.linalg.norm(np.ptp(P, axis=0))
    assert np.linalg.norm(r.frames - clean.frames, axis=2).max() / L <= 1e-4
