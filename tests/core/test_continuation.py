"""The continuation in t: a fixed grid from the source, the Hermite predictor from the path
tangents, and frames between grid points."""

import numpy as np
import pytest

from strain_morph.core import morph_tets
from strain_morph.core import continuation
from strain_morph.core.meshes import bend, box_tets, twist

ROD = box_tets((20, 2, 2), (10.0, 1.0, 1.0))


def cubic_path(n=5, seed=0):
    """X(t) = a + b t + c t^2 + d t^3 for random (n, 3) coefficients, and its rate."""
    a, b, c, d = np.random.default_rng(seed).normal(size=(4, n, 3))
    return (lambda t: a + b * t + c * t**2 + d * t**3), (lambda t: b + 2 * c * t + 3 * d * t**2)


@pytest.mark.parametrize("t", [0.3, 0.5, 0.9, 1.4, 2.0])
def test_hermite_is_exact_on_a_cubic_path_between_and_beyond_its_points(t):
    X, V = cubic_path()
    p0, p1 = (0.25, X(0.25), V(0.25)), (1.0, X(1.0), V(1.0))
    np.testing.assert_allclose(continuation._hermite(p0, p1, t), X(t), rtol=0, atol=1e-12)


def test_hermite_uses_the_rates():
    X, V = cubic_path()
    p0, p1 = (0.0, X(0.0), V(0.0)), (1.0, X(1.0), V(1.0))
    wrong = (1.0, X(1.0), V(1.0) + 1.0)
    assert np.abs(continuation._hermite(p0, wrong, 0.5) - X(0.5)).max() > 0.1


@pytest.mark.parametrize("h_before, h", [(0.1, 0.1), (0.1, 0.2), (0.2, 0.1), (0.05, 0.17)])
def test_interpolation_error_from_the_miss_is_exact_on_a_quartic_path(h_before, h):
    # X(t) = c t^4 has a constant fourth derivative: the error of the Hermite interpolation
    # between two grid points follows from the miss of the extrapolation that predicted the
    # later one exactly, whatever the two steps
    c = np.random.default_rng(2).normal(size=(6, 3))
    X, V = (lambda t: c * t**4), (lambda t: 4 * c * t**3)  # noqa: E731
    t0 = 0.3
    t1, t2 = t0 + h_before, t0 + h_before + h
    p0, p1, p2 = ((s, X(s), V(s)) for s in (t0, t1, t2))
    miss = np.abs(continuation._hermite(p0, p1, t2) - X(t2)).max()
    between = np.linspace(t1, t2, 201)
    worst = max(np.abs(continuation._hermite(p1, p2, s) - X(s)).max() for s in between)
    assert continuation.interpolation_error(miss, h_before, h) == pytest.approx(worst, rel=1e-6)


def test_the_next_step_aims_at_the_error_bound_within_its_limits():
    aim = continuation.STEP_AIM * continuation.SMOOTH_ERROR
    # the error scales as h^4: 16 times the aim halves the step, a 16th doubles it
    assert continuation.next_step(16 * aim, 0.1, 0.01, 1.0) == pytest.approx(0.05)
    assert continuation.next_step(aim / 16, 0.1, 0.01, 1.0) == pytest.approx(0.2)
    assert continuation.next_step(aim, 0.1, 0.01, 1.0) == pytest.approx(0.1)
    # by at most STEP_CHANGE from one step to the next, and within [smallest, largest]
    assert continuation.next_step(0.0, 0.1, 0.01, 1.0) == pytest.approx(0.1 * continuation.STEP_CHANGE)
    assert continuation.next_step(1e6 * aim, 0.1, 0.01, 1.0) == pytest.approx(0.1 / continuation.STEP_CHANGE)
    assert continuation.next_step(aim / 16, 0.1, 0.01, 0.15) == 0.15
    assert continuation.next_step(16 * aim, 0.1, 0.08, 1.0) == 0.08


def test_steps_grow_where_the_path_is_smooth_with_the_same_frames():
    # a twisted rod's path is smooth: longer steps than the first ones need fewer Newton
    # iterations, and every frame stays within 1e-4 of the diagonal of a strict solve
    P, T = box_tets((30, 3, 3), (10.0, 1.0, 1.0))
    target = twist(P, np.pi)
    times = np.linspace(0, 1, 21)
    fixed = morph_tets(P, T, target, times, solver_options={"max_step": continuation.MAX_STEP})
    grown = morph_tets(P, T, target, times)
    strict = morph_tets(P, T, target, times, solver_options=dict(
        ftol=1e-14, xtol=1e-11, wtol=0.0, look=0.0, max_iter=200, predictor="secant"))
    work = lambda r: sum(s["iterations"] for s in r.stats)  # noqa: E731
    assert work(grown) < 0.75 * work(fixed)
    L = np.linalg.norm(np.ptp(P, axis=0))
    assert np.linalg.norm(grown.frames - strict.frames, axis=2).max() / L <= 1e-4
    with pytest.raises(ValueError, match="max_step"):
        morph_tets(P, T, target, times, solver_options={"max_step": 0.0})


def test_extrapolation_is_quadratic_then_secant():
    a, b, c = np.random.default_rng(1).normal(size=(3, 4, 3))
    X = lambda t: a + b * t + c * t**2  # noqa: E731
    history = [(t, X(t)) for t in (0.0, 0.1, 0.3)]
    quadratic, secant = continuation._extrapolate(history, 0.45)
    np.testing.assert_allclose(quadratic, X(0.45), rtol=0, atol=1e-12)
    line = X(0.3) + (0.45 - 0.3) / (0.3 - 0.1) * (X(0.3) - X(0.1))
    np.testing.assert_allclose(secant, line, rtol=0, atol=1e-12)
    assert len(continuation._extrapolate(history[:1], 0.45)) == 0


def test_a_repeated_time_gives_the_same_frame_and_stats():
    P, T = ROD
    target = twist(P, np.pi)
    r = morph_tets(P, T, target, [0.3, 0.3, 0.5])
    assert np.array_equal(r.frames[0], r.frames[1])
    assert r.stats[0]["energy"] == r.stats[1]["energy"]
    assert np.array_equal(morph_tets(P, T, target, [0.3]).frames[0], r.frames[0])


def test_grid_points_are_solved_and_times_between_them_interpolated():
    P, T = ROD
    step = continuation.MAX_STEP
    fixed = {"max_step": step}  # the grid t = j * step
    r = morph_tets(P, T, twist(P, np.pi / 2), [4 * step, 4.5 * step, 5 * step], solver_options=fixed)
    on, between, on_next = r.stats
    assert not on.get("interpolated") and not on_next.get("interpolated")
    assert between.get("interpolated")
    # the frame between costs no Newton iteration of its own: it carries the solve of the
    # next grid point, which it needs, and that grid point is then free
    grid_only = morph_tets(P, T, twist(P, np.pi / 2), [4 * step, 5 * step], solver_options=fixed)
    assert between["iterations"] == grid_only.stats[1]["iterations"] > 0
    assert on_next["iterations"] == 0
    assert np.array_equal(r.frames[[0, 2]], grid_only.frames)


@pytest.mark.parametrize("interpolation", ["linear", "length"])
def test_a_frame_does_not_depend_on_the_other_requested_times(interpolation):
    # the continuation runs on a fixed grid: the frame at t is the same whether 6, 11 or 41
    # frames are asked for, or t alone, or t among extrapolated times
    P, T = ROD
    target = twist(bend(P, np.pi / 3), np.pi)
    ref = morph_tets(P, T, target, [0.3, 0.5, 0.75], interpolation=interpolation).frames
    for times in (np.linspace(0, 1, 6), np.linspace(0, 1, 11), np.linspace(0, 1, 41), [0.3],
                  [-0.2, 0.3, 0.5, 0.75, 1.2]):
        r = morph_tets(P, T, target, times, interpolation=interpolation)
        for t, X in zip(r.times, r.frames):
            for t_ref, X_ref in zip((0.3, 0.5, 0.75), ref):
                if t == t_ref:
                    assert np.array_equal(X, X_ref), (times, t)


def fast_and_strict(times, **strict_options):
    """A bent, twisted bar large enough for the reused single-precision factors and GMRES
    (the fast path), morphed with the default solver and with a strict stop rule; returns
    both results and the distance between their frames over the diagonal."""
    P, T = box_tets((30, 5, 5), (10.0, 1.5, 1.5))
    assert 3 * len(P) > 3000
    target = twist(bend(P, np.pi / 2), np.pi)
    fast = morph_tets(P, T, target, times)
    strict = morph_tets(P, T, target, times, solver_options=dict(
        ftol=1e-14, xtol=1e-11, wtol=0.0, look=0.0, max_iter=200, **strict_options))
    gap = np.linalg.norm(fast.frames - strict.frames, axis=2).max() / np.linalg.norm(np.ptp(P, axis=0))
    return fast, strict, gap, (P, T, target)


def test_default_stop_rule_is_within_1e_4_of_the_diagonal_of_a_strict_solve():
    fast, strict, gap, _ = fast_and_strict(np.linspace(0, 1, 13))
    assert gap <= 1e-4


def test_frames_between_grid_points_on_the_fast_path_match_a_strict_solve():
    # times off the continuation grid (spacing 1/24): where the path is smooth they are the
    # Hermite interpolation of the grid points around them, elsewhere solved from it; either
    # way within 1e-4 of the diagonal of a strict solve, and the same when asked alone
    times = np.linspace(0, 1, 17)
    fast, strict, gap, (P, T, target) = fast_and_strict(times, predictor="secant")
    assert any(s.get("interpolated") for s in fast.stats)
    assert gap <= 1e-4
    alone = morph_tets(P, T, target, [times[7]])
    assert np.array_equal(alone.frames[0], fast.frames[7])


def test_a_coarser_grid_solves_its_own_points_with_fewer_iterations():
    P, T = ROD
    target = twist(P, np.pi / 2)
    times = [1.0 / 24, 3.0 / 8, 1.0]
    fine = morph_tets(P, T, target, times, solver_options={"max_step": 1.0 / 24})
    coarse = morph_tets(P, T, target, times, solver_options={"grid_step": 1.0 / 8, "max_step": 1.0 / 8})
    assert not coarse.stats[1].get("interpolated")  # 3/8 is a point of the coarse grid
    work = lambda r: sum(s["iterations"] for s in r.stats)  # noqa: E731
    assert work(coarse) < work(fine)
    with pytest.raises(ValueError, match="grid_step"):
        morph_tets(P, T, target, times, solver_options={"grid_step": 0.0})


class _ReachSolver:
    """A stand-in for the strain solver whose solve converges only within ``reach`` of the
    last time it converged at (the target is the time itself); counts its solves."""

    grid_step = 1.0 / 24

    def __init__(self, reach):
        self.reach, self.at, self.solves = reach, 0.0, 0

    def solve(self, target, guess, cancel=None):
        self.solves += 1
        converged = abs(target - self.at) <= self.reach + 1e-12
        if converged:
            self.at = target
        info = type("Info", (), dict(converged=converged, iterations=1, energy=0.0,
                                     min_volume_ratio=1.0))
        return np.full((2, 3), target), info

    def volume_ratios(self, X):
        return np.ones(1)

    def reset_preconditioner(self):
        pass


def test_a_hard_stretch_costs_about_one_failed_solve_per_sub_step():
    # the path can be followed only in eighths of the grid step: the first sub-step halves
    # three times (one solve from the last solution, then a prediction and the last solution
    # for each later halving); after that each sub-step tries twice the last one (fails, from
    # the prediction and from the last solution) and then the last one (converges), but the
    # last, which is all that is left
    solver = _ReachSolver(_ReachSolver.grid_step / 8)
    place, keep_branch = (lambda t, X: X), (lambda X, t: X)
    X, info = continuation._advance(solver, lambda t: t, [(0.0, np.zeros((2, 3)))],
                                    solver.grid_step, place, keep_branch, None, [])
    assert info["converged"] and info["substeps"] == 8 and X[0, 0] == solver.grid_step
    assert solver.solves == 4 + 6 * 3 + 1


def test_a_key_off_the_paths_branch_is_reported_and_a_smooth_path_is_not(monkeypatch):
    # a smooth morph reaches its key: no warning
    rest, tets = ROD
    target = bend(rest, np.pi / 2)
    times = np.linspace(0.0, 1.0, 5)
    assert morph_tets(rest, tets, target, times).warnings == []
    # the same key with a strain field that leads only half way there (as where the
    # interpolated strain has another shape at the key): the frames before it stay on their
    # branch, the key is reached by a jump, and the warning says how large
    from strain_morph.core import pipeline
    interpolate = pipeline.interpolate_target
    monkeypatch.setattr(pipeline, "interpolate_target",
                        lambda strain, t, *a: interpolate(strain, 0.5 * t if t < 1 else t, *a))
    r = morph_tets(rest, tets, target, times)
    jumps = [w for w in r.warnings if "by a jump of" in w]
    assert len(jumps) == 1 and "t = 1 " in jumps[0]
    # (a tenth of the diagonal or more: a quarter of the bend is left at t = 1)
    assert int(jumps[0].split("by a jump of ")[1].split("%")[0]) >= 10
