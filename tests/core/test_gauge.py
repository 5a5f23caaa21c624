"""gauge: the three vertices that hold the rigid motion in the solve, and that the frames do not
depend on them."""

import numpy as np

from strain_morph.core import morph_tets
from strain_morph.core import pipeline
from strain_morph.core.gauge import solve_gauge
from strain_morph.core.meshes import bend, box_tets


def _bar():
    """A bar bent by +90 degrees, to be morphed to -90: straight half way."""
    P, T = box_tets((24, 3, 3), (6.0, 0.5, 0.5))
    P = P - P.mean(axis=0)
    return P, T, bend(P, np.pi / 2), bend(P, -np.pi / 2)


def _vertex(P, x):
    return int(np.argmin(np.linalg.norm(P - x, axis=1)))


def test_the_gauge_is_a_face_of_the_best_shaped_tet():
    # a regular tet of edge 1 beside slivers: its corners hold the frame best
    reg = np.array([[0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0],
                    [0.5, np.sqrt(3) / 6, np.sqrt(2 / 3)]])
    sliver = np.array([[3, 0, 0], [5, 0, 0], [4, 0.05, 0], [4, 0.02, 0.05]])
    P = np.vstack([sliver, reg])
    T = np.array([[0, 1, 2, 3], [4, 5, 6, 7]])
    g = solve_gauge([P, P * [1.0, 1.0, 2.0]], T)
    assert set(g) <= {4, 5, 6, 7} and len(set(g)) == 3
    # the lever is taken at its worst over the shapes: flatten the regular tet in the second
    flat = P.copy()
    flat[4:, 2] *= 1e-3
    flat[4:, 1] *= 1e-3
    assert set(solve_gauge([P, flat], T)) <= {0, 1, 2, 3}


def test_the_frames_do_not_depend_on_the_gauge(monkeypatch):
    P, T, src, dst = _bar()
    times = np.linspace(0.0, 1.0, 11)
    tight = dict(xtol=1e-11, ftol=1e-14, wtol=0.0, look=0.0, max_iter=200)
    ref = morph_tets(src, T, dst, times, solver_options=tight)
    far = (_vertex(P, [-3, 0, 0]), _vertex(P, [3, 0, 0]), _vertex(P, [0, 0.25, 0.25]))
    monkeypatch.setattr(pipeline, "solve_gauge", lambda shapes, tets: far)
    other = morph_tets(src, T, dst, times, solver_options=tight)
    assert other.anchors == ref.anchors
    diag = np.linalg.norm(np.ptp(src, axis=0))
    assert np.abs(other.frames - ref.frames).max() <= 1e-5 * diag


def test_a_c_near_the_line_ab_half_way_costs_the_solve_nothing():
    """A and B at the ends of the bar and C beside its middle: straight half way, C passes
    within 6 degrees of the line AB. The solve is as easy as with automatic anchors, and
    stays within 1e-4 of the diagonal of a strict solve."""
    P, T, src, dst = _bar()
    times = np.linspace(0.0, 1.0, 21)
    anchors = (_vertex(P, [-3, 0, 0]), _vertex(P, [3, 0, 0]), _vertex(P, [0, 0.25, 0.25]))
    auto = morph_tets(src, T, dst, times)
    r = morph_tets(src, T, dst, times, anchors=anchors)
    a, b, c = anchors
    mid = r.frames[10]
    sine = np.linalg.norm(np.cross(mid[b] - mid[a], mid[c] - mid[a])) / (
        np.linalg.norm(mid[b] - mid[a]) * np.linalg.norm(mid[c] - mid[a]))
    assert sine < 0.1
    iterations = lambda res: sum(s["iterations"] for s in res.stats)  # noqa: E731
    assert iterations(r) <= 1.1 * iterations(auto)
    strict = morph_tets(src, T, dst, times, anchors=anchors,
                        solver_options=dict(xtol=1e-11, ftol=1e-14, wtol=0.0, look=0.0,
                                            max_iter=200))
    diag = np.linalg.norm(np.ptp(src, axis=0))
    assert np.abs(r.frames - strict.frames).max() <= 1e-4 * diag
