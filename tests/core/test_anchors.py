"""The automatic frame: what is still stays still; with nothing still, the whole body's
least-squares rigid motion; three points on the part that deforms least for setting A, B, C."""

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from strain_morph import core
from strain_morph.core import morph_tets
from strain_morph.core.anchors import choose_anchors, paper_anchors, still_tets
from strain_morph.core.meshes import bend, box_tets, twist
from strain_morph.core.strain import signed_volumes

REPO = Path(__file__).resolve().parents[2]
BOX = box_tets((20, 2, 2), (10.0, 1.0, 1.0))  # 10 x 1 x 1, still for x <= 5
TIMES = np.linspace(0.0, 1.0, 9)
STILL = 0.002  # of the diagonal: how far vertices identical in both shapes may move (tet mesh)


def curl_right_half(P, angle):
    """Bend the part x > 5 into a circular arc of ``angle`` (lengths kept); x <= 5 unchanged."""
    radius = 5.0 / angle
    s = np.clip(P[:, 0] - 5.0, 0.0, None)
    h = P[:, 1] - 0.5
    out = P.copy()
    right = P[:, 0] > 5.0
    theta = s[right] / radius
    out[right, 0] = 5.0 + (radius - h[right]) * np.sin(theta)
    out[right, 1] = 0.5 + radius - (radius - h[right]) * np.cos(theta)
    return out


def twist_right_half(P, angle):
    """Twist the part x > 5 about the line y = z = -0.5 (outside the box), by ``angle`` at
    x = 10; x <= 5 unchanged."""
    a = angle * np.clip(P[:, 0] - 5.0, 0.0, None) / 5.0
    u, v = P[:, 1] + 0.5, P[:, 2] + 0.5
    out = P.copy()
    out[:, 1] = np.cos(a) * u - np.sin(a) * v - 0.5
    out[:, 2] = np.sin(a) * u + np.cos(a) * v - 0.5
    return out


def largest_move(frames, rest, idx):
    diag = np.linalg.norm(np.ptp(rest, axis=0))
    return np.linalg.norm(frames[:, idx] - rest[idx], axis=2).max() / diag


TARGETS = {
    "curled": lambda P: curl_right_half(P, np.pi / 2),
    "twisted": lambda P: twist_right_half(P, np.pi / 2),
    "curled and twisted": lambda P: twist_right_half(curl_right_half(P, np.pi / 2), np.pi / 2),
}


@pytest.mark.parametrize("name", list(TARGETS))
def test_the_still_half_of_a_box_stays_still(name):
    P, T = BOX
    target = TARGETS[name](P)
    same = np.flatnonzero(np.all(P == target, axis=1))
    assert np.array_equal(same, np.flatnonzero(P[:, 0] <= 5.0))
    r = morph_tets(P, T, target, TIMES)
    assert largest_move(r.frames, P, same) <= STILL
    assert all(P[a, 0] <= 5.0 for a in r.anchors)
    # the paper's rule on the whole box follows the long moving half: the still half swings
    # beyond the bound
    paper = morph_tets(P, T, target, TIMES, anchors=paper_anchors(P, T))
    assert largest_move(paper.frames, P, same) > STILL


def _rigid_fit(P, X, w):
    """Weighted least-squares rigid motion P -> X: (rotation (3, 3), centroids of P and X)."""
    cp, cx = w @ P / w.sum(), w @ X / w.sum()
    U, _, Vt = np.linalg.svd(((X - cx) * w[:, None]).T @ (P - cp))
    D = np.diag([1.0, 1.0, np.linalg.det(U @ Vt)])
    return U @ D @ Vt, cp, cx


@pytest.mark.parametrize("rigid", ["slerp", "paper"])
def test_with_nothing_still_the_whole_body_turns_evenly(rigid):
    """No vertex is identical in both shapes (the whole bar bends, then turns and moves): the
    frame is the whole mesh's least-squares rigid motion, which turns at a constant rate about
    one axis and moves along a straight line in between (with ``rigid="paper"`` as well: its
    rule differs for the frames of three points, not for the motion of one frame's centre)."""
    P, T = BOX
    turn = Rotation.from_rotvec([0.4, 1.3, -0.7])
    target = turn.apply(bend(P, np.pi / 2)) + [2.0, -3.0, 1.0]
    assert not np.any(np.all(P == target, axis=1))
    r = morph_tets(P, T, target, TIMES, rigid=rigid)
    vol = np.abs(signed_volumes(P, T))
    w = np.bincount(T.ravel(), np.repeat(vol / 4.0, 4), minlength=len(P))
    R1, c0, c1 = _rigid_fit(P, target, w)
    for t, X in zip(TIMES, r.frames):
        R, _, c = _rigid_fit(P, X, w)
        np.testing.assert_allclose(c, (1 - t) * c0 + t * c1, atol=1e-9)
        if rigid == "slerp":
            even = Rotation.from_rotvec(t * Rotation.from_matrix(R1).as_rotvec()).as_matrix()
            np.testing.assert_allclose(R, even, atol=1e-9)


def test_identical_tets_are_held_exactly():
    """The tets identical in both shapes stay exactly where they are, in every frame (also
    those interpolated between the solver's grid points)."""
    P, T = BOX
    target = curl_right_half(P, np.pi / 2)
    same = np.all(P == target, axis=1)
    held = np.unique(T[same[T].all(axis=1)])
    assert len(held) > 50
    r = morph_tets(P, T, target, np.linspace(0.0, 1.0, 25))
    diag = np.linalg.norm(np.ptp(P, axis=0))
    assert np.abs(r.frames[:, held] - P[held]).max() <= 1e-12 * diag


def test_the_still_part_is_found_exactly():
    P, T = BOX
    still = still_tets(P, T, curl_right_half(P, np.pi / 2))
    assert np.array_equal(still, np.all(P[T, 0] <= 5.0, axis=1))


def test_a_rigidly_moved_mesh_is_still_everywhere():
    P, T = BOX
    Q = Rotation.from_rotvec([0.4, -1.1, 2.0]).as_matrix()
    target = P @ Q.T + [3.0, -7.0, 0.5]
    assert still_tets(P, T, target).all()
    a = choose_anchors(P, T, target)
    assert a == paper_anchors(P, T)  # the support is the whole mesh
    assert a == choose_anchors(P.copy(), T.copy(), target.copy())


def test_a_body_deforming_everywhere_falls_back_to_the_paper_rule():
    P, T = BOX
    target = twist(P * [1.25, 1.0, 1.0], np.pi)  # stretched and twisted: no tet moves rigidly
    assert not still_tets(P, T, target).any()
    assert choose_anchors(P, T, target) == paper_anchors(P, T) == choose_anchors(P, T)


@pytest.mark.parametrize("name", list(TARGETS))
def test_the_choice_is_deterministic(name):
    P, T = BOX
    target = TARGETS[name](P)
    a = choose_anchors(P, T, target)
    assert a == choose_anchors(P.copy(), T.copy(), target.copy())
    assert len(set(a)) == 3 and all(isinstance(v, int) for v in a)


def test_user_anchors_are_kept():
    P, T = BOX
    r = morph_tets(P, T, curl_right_half(P, np.pi / 2), [0.5], anchors=(0, 20, 3))
    assert r.anchors == (0, 20, 3)


def test_the_trunk_base_stays_still(tmp_path):
    """The bundled trunk: its base (identical in both shapes) stays exactly where it is in
    between, also next to the part that moves, and the surface around it stays smooth."""
    sys.path.insert(0, str(REPO / "tools"))
    import make_assets as M

    src, faces = M.read_obj(REPO / "assets" / "trunk" / "source.obj")
    tgt, _ = M.read_obj(REPO / "assets" / "trunk" / "target.obj")
    same = np.flatnonzero(np.all(src == tgt, axis=1))
    assert len(same) > 20
    times = np.linspace(0.0, 1.0, 11)
    r = core.morph_surface(src, tgt, np.asarray(faces), times, cache_dir=tmp_path)
    diag = np.linalg.norm(np.ptp(src, axis=0))
    assert np.abs(r.frames[:, same] - src[same]).max() <= 1e-12 * diag
    # the edges from the still base to the moving part change steadily, as elsewhere
    moving = ~np.all(src == tgt, axis=1)
    edges = np.unique(np.sort(np.concatenate([np.asarray(faces)[:, [a, b]] for a, b in
                                              ((0, 1), (1, 2), (2, 0))]), axis=1), axis=0)
    border = edges[moving[edges].sum(axis=1) == 1]
    assert len(border) > 0
    length = np.linalg.norm(r.frames[:, border[:, 0]] - r.frames[:, border[:, 1]], axis=2)
    straight = length[0] + times[:, None] * (length[-1] - length[0])
    assert np.abs(length - straight).max() <= 0.05 * length[0].mean()


def test_a_single_tet_gets_three_distinct_anchors_off_a_line():
    # the vertex nearest the centroid is also the farthest along the (arbitrary) first axis
    # of a one-tet piece, whose centroid cloud has no spread
    P = np.array([[0, 0, 1], [4, 0, 0], [-2, 4, 0], [-2, -4, 0]], float)
    T = np.array([[0, 1, 2, 3]])
    with np.errstate(all="raise"):
        a, b, c = paper_anchors(P, T)
    assert len({a, b, c}) == 3
    u, v = P[b] - P[a], P[c] - P[a]
    assert np.linalg.norm(np.cross(u, v)) > 0.1 * np.linalg.norm(u) * np.linalg.norm(v)
