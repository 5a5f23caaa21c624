import threading

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from strain_morph import core
from strain_morph.core import Cancelled, MorphError, morph_tets
from strain_morph.core.meshes import bend, box_tets, split_at_joints, twist
from strain_morph.core.strain import signed_volumes

ROD = box_tets((20, 2, 2), (10.0, 1.0, 1.0))  # 189 vertices, like the paper's small rods


def section(points, x):
    return np.flatnonzero(np.isclose(points[:, 0], x))


def corner_angles(X, sec, ref_sec):
    """Rotation (degrees) of the corners of section ``sec`` relative to ``ref_sec``."""

    def ang(idx):
        c = X[idx].mean(axis=0)
        axis = X[sec].mean(axis=0) - X[ref_sec].mean(axis=0)
        axis /= np.linalg.norm(axis)
        d = X[idx] - c
        d -= np.outer(d @ axis, axis)
        u = np.cross(axis, [0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.cross(axis, [1.0, 0, 0])
        u /= np.linalg.norm(u)
        v = np.cross(axis, u)
        return np.arctan2(d @ v, d @ u)

    return np.degrees((ang(sec) - ang(ref_sec) + np.pi) % (2 * np.pi) - np.pi)


def cross_section_area(X, idx):
    d = X[idx] - X[idx].mean(axis=0)
    s = np.linalg.svd(d, compute_uv=False)
    return s[0] * s[1]


def test_twisted_rod_is_half_twisted_half_way_with_volume_kept():
    P, T = ROD
    target = twist(P, np.pi)
    times = np.linspace(0, 1, 11)
    r = morph_tets(P, T, target, times)
    end, start = section(P, 10.0), section(P, 0.0)
    corners = [i for i in end if abs(abs(P[i, 1] - 0.5) - 0.5) < 1e-9 and abs(abs(P[i, 2] - 0.5) - 0.5) < 1e-9]
    corners0 = [i for i in start if abs(abs(P[i, 1] - 0.5) - 0.5) < 1e-9 and abs(abs(P[i, 2] - 0.5) - 0.5) < 1e-9]
    v0 = np.abs(signed_volumes(P, T))
    for t, X in zip(times[1:-1], r.frames[1:-1]):
        angles = corner_angles(X, corners, corners0)
        assert np.all(np.abs(angles - 180 * t) < 2.0), (t, angles)
        ratio = np.abs(signed_volumes(X, T)) / v0
        assert np.all(np.abs(ratio - 1) < 0.03), (t, ratio.min(), ratio.max())
    assert all(s["min_volume_ratio"] > 0.97 for s in r.stats)
    # linear vertex blending collapses the end's cross-section at t = 0.5
    blend = 0.5 * (P + target)
    assert cross_section_area(blend, end) < 1e-9 * cross_section_area(P, end)
    assert cross_section_area(r.frames[5], end) > 0.97 * cross_section_area(P, end)


@pytest.mark.parametrize("interpolation", ["linear", "length"])
def test_bent_bar_bends_proportionally_and_keeps_sections(interpolation):
    P, T = box_tets((16, 2, 2), (8.0, 1.0, 1.0))
    target = bend(P, np.pi / 2)
    times = np.linspace(0, 1, 9)
    r = morph_tets(P, T, target, times, interpolation=interpolation)
    start, end = section(P, 0.0), section(P, 8.0)

    def normal(X, idx):
        d = X[idx] - X[idx].mean(axis=0)
        return np.linalg.svd(d)[2][2]

    area0 = cross_section_area(P, end)
    for t, X in zip(times, r.frames):
        c = abs(normal(X, start) @ normal(X, end))
        angle = np.degrees(np.arccos(min(c, 1.0)))
        assert abs(angle - 90 * t) < 3.0, (t, angle)
        assert abs(cross_section_area(X, end) / area0 - 1) < 0.03
    blend = 0.5 * (P + target)
    chord = np.linalg.norm(blend[end].mean(0) - blend[start].mean(0))
    arc = np.linalg.norm(r.frames[4][end].mean(0) - r.frames[4][start].mean(0))
    assert chord < arc  # linear blending shortens the bar; the morph keeps it on a circle


def test_pure_rigid_target_gives_rigid_frames_where_blending_shrinks():
    P, T = ROD
    Q = Rotation.from_rotvec(np.pi / 2 * np.array([1.0, 2.0, -1.0]) / np.sqrt(6)).as_matrix()
    target = P @ Q.T + [3.0, -2.0, 5.0]
    times = np.linspace(0, 1, 7)
    r = morph_tets(P, T, target, times)
    for X in r.frames:
        assert np.abs(core.green_strain(P, T, X)).max() < 1e-8
    blend = 0.5 * (P + target)
    assert np.abs(signed_volumes(blend, T)).sum() < 0.8 * np.abs(signed_volumes(P, T)).sum()


@pytest.mark.parametrize("rigid", ["slerp", "paper"])
def test_endpoints_exact_with_large_rigid_motion(rigid):
    P, T = ROD
    Q = Rotation.from_rotvec([2.0, -1.0, 2.5]).as_matrix()
    target = twist(P, 2.0) @ Q.T + [40.0, -10.0, 3.0]
    r = morph_tets(P, T, target, [0.0, 0.3, 1.0], rigid=rigid)
    diag = np.linalg.norm(np.ptp(P, axis=0))
    assert np.abs(r.frames[0] - P).max() < 1e-9 * diag
    assert np.abs(r.frames[-1] - target).max() < 1e-9 * diag
    assert r.frames.shape == (3, len(P), 3) and r.frames.dtype == np.float64
    assert [s["iterations"] for s in r.stats][0] == 0
    assert set(r.stats[1]) >= {"iterations", "energy", "min_volume_ratio"}


def test_negative_orientation_and_given_anchors_are_handled():
    P, T = ROD
    target = twist(P, 1.0)
    flipped = T[:, [1, 0, 2, 3]]
    a = morph_tets(P, T, target, [0.5], anchors=(0, 20, 3))
    b = morph_tets(P, flipped, target, [0.5], anchors=(0, 20, 3))
    np.testing.assert_allclose(a.frames, b.frames, atol=1e-6)
    assert a.anchors == (0, 20, 3)


def test_rest_shape_gauge_keeps_c_on_positive_y():
    P, T = ROD
    a, b, c = 0, 20, 2
    r = morph_tets(P, T, twist(P, np.pi), np.linspace(0, 1, 5), anchors=(a, b, c))
    # the canonical C stays at y > 0: no frame is the branch turned 180 degrees about AB,
    # which leaves A and B where they are and puts C at its mirror image across the line AB
    ab = (P[b] - P[a]) / np.linalg.norm(P[b] - P[a])
    off_line = np.linalg.norm((P[c] - P[a]) - ((P[c] - P[a]) @ ab) * ab)
    for X in r.frames[1:-1]:
        assert np.linalg.norm(X[c] - P[c]) < 0.5 * off_line  # the turned branch is 2 * off_line away


def test_automatic_anchors_are_deterministic_and_sensible():
    P, T = ROD
    a = core.choose_anchors(P, T)
    assert a == core.choose_anchors(P.copy(), T.copy())
    centre = P.mean(axis=0)
    assert np.linalg.norm(P[a[0]] - centre) <= np.linalg.norm(P - centre, axis=1).min() + 1e-12
    assert abs(P[a[1], 0] - centre[0]) == pytest.approx(5.0)  # far along the long axis


def test_two_pieces_move_apart_rigidly():
    P, T = box_tets((4, 2, 2), (2.0, 1.0, 1.0))
    P2 = np.vstack([P, P + [5.0, 0, 0]])
    T2 = np.vstack([T, T + len(P)])
    target = P2.copy()
    target[len(P):] += [3.0, 1.0, 0.0]
    r = morph_tets(P2, T2, target, [0.5])
    np.testing.assert_allclose(r.frames[0][len(P):], P2[len(P):] + [1.5, 0.5, 0.0], atol=1e-8)
    np.testing.assert_allclose(r.frames[0][:len(P)], P, atol=1e-8)


def test_progress_is_called_per_frame():
    P, T = ROD
    calls = []
    morph_tets(P, T, twist(P, 1.0), np.linspace(0, 1, 6), progress=lambda f, m: calls.append((f, m)))
    assert len(calls) == 6
    fr = [f for f, _ in calls]
    assert fr == pytest.approx(np.arange(1, 7) / 6)


class CountingEvent(threading.Event):
    def __init__(self):
        super().__init__()
        self.checks_after_set = 0

    def is_set(self):
        s = super().is_set()
        self.checks_after_set += s
        return s


def test_cancel_arrives_within_one_iteration(monkeypatch):
    P, T = ROD
    ev = CountingEvent()
    from strain_morph.core import solver

    iterations_after_cancel = []
    orig = solver.StrainSolver.linearize

    def linearize(self, *a, **k):
        if threading.Event.is_set(ev):
            iterations_after_cancel.append(1)
        return orig(self, *a, **k)

    monkeypatch.setattr(solver.StrainSolver, "linearize", linearize)
    with pytest.raises(Cancelled):
        morph_tets(P, T, twist(P, np.pi), np.linspace(0, 1, 6), cancel=ev,
                   progress=lambda f, m: ev.set())
    assert ev.checks_after_set == 1 and iterations_after_cancel == []


def bad_inputs():
    P, T = ROD
    tg = twist(P, 1.0)
    nan = P.copy()
    nan[3, 1] = np.nan
    flat = P.copy()
    flat[T[0]] = [[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]]
    flatT = T.copy()
    inv = tg.copy()
    inv[T[0][0]] = tg[T[0][0]] + 30 * (tg[T[0]].mean(0) - tg[T[0][0]])
    return [
        (dict(rest=P[:-1]), "same number of vertices"),
        (dict(rest=P[:, :2]), "shape"),
        (dict(rest=nan), "NaN"),
        (dict(target=np.where(np.isnan(nan), np.inf, tg)), "NaN or infinite"),
        (dict(tets=T[:, :3]), "tets"),
        (dict(tets=np.vstack([T, [[0, 1, 2, len(P)]]])), "out of range"),
        (dict(tets=np.vstack([T, [[0, 1, 1, 2]]])), "repeats"),
        (dict(tets=np.zeros((0, 4), int)), "tets"),
        (dict(rest=flat, tets=flatT), "zero volume"),
        (dict(target=inv), "inverted"),
        (dict(times=[0.5, 0.2]), "sorted"),
        (dict(times=[0.1, np.nan]), "finite"),
        (dict(times=[]), "no times"),
        (dict(anchors=(0, 1)), "three"),
        (dict(anchors=(0, 0, 5)), "different"),
        (dict(anchors=(0, 5, 10**6)), "out of range"),
        (dict(anchors=(0, 1, 2)), "collinear"),
        (dict(interpolation="cubic"), "interpolation"),
        (dict(rigid="none"), "rigid"),
    ]


@pytest.mark.parametrize("change, message", bad_inputs())
def test_bad_input_is_a_morph_error_naming_the_problem(change, message):
    P, T = ROD
    args = dict(rest=P, tets=T, target=twist(P, 1.0), times=[0.0, 0.5, 1.0])
    args.update(change)
    kw = {k: args.pop(k) for k in ("anchors", "interpolation", "rigid") if k in args}
    with pytest.raises(MorphError, match=message):
        morph_tets(args["rest"], args["tets"], args["target"], args["times"], **kw)
    assert issubclass(MorphError, ValueError)


def test_warns_when_c_crosses_the_line_ab():
    """A at the rod's centre, B and C on corners of opposite ends: C is almost on
    the line AB, and as the rod twists it crosses it (the frame of 5.1 is
    undefined there). The user is told which point to move."""
    P, T = ROD
    at = lambda p: int(np.argmin(np.linalg.norm(P - p, axis=1)))  # noqa: E731
    anchors = (at([5.0, 0.5, 0.5]), at([10.0, 0.0, 0.0]), at([0.0, 0.0, 1.0]))
    r = morph_tets(P, T, twist(P, np.pi), np.linspace(0, 1, 7), anchors=anchors)
    assert any("passes within" in w and f"vertex {anchors[2]}" in w for w in r.warnings), r.warnings
    # the automatic choice puts C beside A, away from the line: no such warning
    r = morph_tets(P, T, twist(P, np.pi), np.linspace(0, 1, 7))
    assert not any("passes within" in w for w in r.warnings), r.warnings


def test_each_frame_is_handed_over_once_as_it_is_final():
    P, T = box_tets((12, 2, 2), (6.0, 1.0, 1.0))
    seen = {}
    times = [0.0, 0.3, 0.3, 0.55, 1.0]
    r = morph_tets(P, T, twist(P, np.pi / 2), times,
                   on_frame=lambda i, X: seen.setdefault(i, []).append(X.copy()))
    assert sorted(seen) == list(range(len(times)))
    for i, got in seen.items():
        assert len(got) == 1 and np.array_equal(got[0], r.frames[i])


def test_a_part_hanging_from_a_vertex_is_reported():
    """Two boxes meeting at one corner vertex: the strain does not fix how one turns about the
    other, and the user is told how to fix the mesh; after splitting the joint they are two
    pieces with frames of their own and no warning."""
    P, T = box_tets((2, 2, 2))
    corner = int(np.argmax(P.sum(axis=1)))                      # the (1, 1, 1) corner
    Q = 2.0 - P                                                 # a copy that has it at (1, 1, 1)
    keep = np.arange(len(P)) != corner
    idx = np.full(len(P), -1)
    idx[keep] = len(P) + np.arange(keep.sum())
    idx[corner] = corner
    points = np.vstack([P, Q[keep]])
    tets = np.vstack([T, idx[T]])
    target = points.copy()
    target[len(P):] = corner + (points[len(P):] - points[corner]) @ np.diag([1.0, 1.0, 1.2])
    r = morph_tets(points, tets, target, [0.0, 0.5, 1.0])
    assert any("only at a vertex or an edge" in w for w in r.warnings)
    q, t = split_at_joints(points, tets)
    old = np.empty(len(q), np.int64)
    old[t.ravel()] = tets.ravel()
    r = morph_tets(q, t, target[old], [0.0, 0.5, 1.0])
    assert not any("only at a vertex or an edge" in w for w in r.warnings)


def test_a_stretched_block_changes_its_volume_at_a_constant_rate():
    """x stretched 4x: eq. (4) asks lengths sqrt(1 + 15 t) along x and none across (the volume
    ratio the strain implies, W = 0 with ``volume="strain"``); with the default the strain keeps
    that shape and takes the volume 1 + 3 t: C = s diag(1 + 15 t, 1, 1) with
    s = ((1 + 3 t)^2 / (1 + 15 t))^(1/3), one deformation, reached exactly (W = 0 again)."""
    P, T = box_tets((2, 1, 1), (2.0, 1.0, 1.0))
    corner = lambda *x: int(np.flatnonzero(np.all(np.isclose(P, x), axis=1))[0])  # noqa: E731
    anchors = (corner(0, 0, 0), corner(2, 0, 0), corner(0, 1, 0))
    times = [0.25, 0.5, 0.75]
    linear = morph_tets(P, T, P * [4.0, 1.0, 1.0], times, anchors=anchors)
    strain = morph_tets(P, T, P * [4.0, 1.0, 1.0], times, anchors=anchors, volume="strain")
    for t, X, Y in zip(times, linear.frames, strain.frames):
        assert np.ptp(Y[:, 0]) == pytest.approx(2 * np.sqrt(1 + 15 * t), rel=1e-6)
        assert np.ptp(Y[:, 1]) == pytest.approx(1.0, rel=1e-6)
        s = np.cbrt((1 + 3 * t) ** 2 / (1 + 15 * t))
        l, w = np.ptp(X[:, 0]) / 2, np.ptp(X[:, 1])
        assert l == pytest.approx(np.sqrt(s * (1 + 15 * t)), rel=1e-6)
        assert w == pytest.approx(np.sqrt(s), rel=1e-6)
        assert np.ptp(X[:, 2]) == pytest.approx(np.sqrt(s), rel=1e-6)
        assert l * w * w == pytest.approx(1 + 3 * t, rel=1e-6)  # the straight line of the volumes


@pytest.mark.parametrize("interpolation", ["linear", "length"])
def test_a_curled_bar_keeps_to_the_straight_line_of_its_volumes(interpolation):
    """A bar curled by 270 degrees: along the strain's own volume its tets swell part way
    (eq. 4 and 20-22 both change lengths slower than linearly on the inner side or shears
    faster); with every tet's volume ratio linear in t the total volume stays at less than half
    that distance from (1 - t) V(0) + t V(1)."""
    P, T = box_tets((16, 2, 2), (8.0, 1.0, 1.0))
    target = bend(P, np.radians(270.0))
    times = np.linspace(0, 1, 9)
    volume = lambda X: np.abs(signed_volumes(X, T)).sum()  # noqa: E731
    line = (1 - times) * volume(P) + times * volume(target)
    dev = {}
    for mode in ("linear", "strain"):
        r = morph_tets(P, T, target, times, interpolation=interpolation, volume=mode)
        assert all(s["converged"] for s in r.stats)
        dev[mode] = np.max(np.abs([volume(X) for X in r.frames] / line - 1))
    assert dev["linear"] < 0.5 * dev["strain"]


def test_an_unknown_volume_rule_is_refused():
    P, T = ROD
    with pytest.raises(MorphError, match="volume must be one of"):
        morph_tets(P, T, P, [0.5], volume="cubic")
