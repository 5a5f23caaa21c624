"""Surface morphs through a tet mesh: core.morph_surface (strain_morph/core/surface.py)."""

import threading
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from strain_morph import core
from strain_morph.core import Cancelled, MorphError
from strain_morph.core import surface as S
from strain_morph.core.contacts import ContactSettings, find_contacts
from strain_morph.core.strain import signed_volumes
from strain_morph.core.surface_layer import enclosed_volume
from strain_morph.core.surface_reference import anchor_tet_vertices

RES = 10  # coarse tets keep fTetWild fast


# ------------------------------------------------------------------------- procedural meshes


def icosphere(level=2):
    t = (1 + 5 ** 0.5) / 2
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
                  [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], float)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
                  [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
                  [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    for _ in range(level):
        e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        ue, inv = np.unique(e, axis=0, return_inverse=True)
        mid = len(v) + inv.reshape(3, -1).T
        v = np.concatenate([v, 0.5 * (v[ue[:, 0]] + v[ue[:, 1]])])
        a, b, c = f.T
        ab, bc, ca = mid.T
        f = np.concatenate([np.stack(x, 1) for x in ([a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca])])
    return v / np.linalg.norm(v, axis=1, keepdims=True), f


def box_surface(lo, hi, cells):
    """Closed, outward-oriented triangulated surface of a box with a grid on every side."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    g = np.stack(np.meshgrid(*(np.linspace(lo[k], hi[k], cells[k] + 1) for k in range(3)),
                             indexing="ij"), -1)
    idx = np.arange(g[..., 0].size).reshape(g.shape[:3])
    faces = []
    for ax in range(3):
        o = [k for k in range(3) if k != ax]
        right_handed = (o[0], o[1]) in ((0, 1), (1, 2), (2, 0))
        for side in (0, -1):
            sl = [slice(None)] * 3
            sl[ax] = side
            q = idx[tuple(sl)]
            a, b, c, d = q[:-1, :-1], q[1:, :-1], q[1:, 1:], q[:-1, 1:]
            tri = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                                  np.stack([a, c, d], -1).reshape(-1, 3)])
            if (side == 0) == right_handed:
                tri = tri[:, ::-1]
            faces.append(tri)
    faces = np.concatenate(faces)
    used, inv = np.unique(faces, return_inverse=True)
    return g.reshape(-1, 3)[used], inv.reshape(-1, 3)


def merge(*meshes):
    pts, fs, off = [], [], 0
    for p, f in meshes:
        pts.append(p)
        fs.append(f + off)
        off += len(p)
    return np.concatenate(pts), np.concatenate(fs)


def edge_lengths(P, F):
    e = np.unique(np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1), axis=0)
    return np.linalg.norm(P[..., e[:, 0], :] - P[..., e[:, 1], :], axis=-1)


def ellipsoid():
    v, f = icosphere(2)
    return v * [1.0, 0.6, 0.4], f


def bent(P, angle=np.pi / 3):
    """Bend along x in the x-y plane (arc of the centre line, lengths kept)."""
    L = P[:, 0].max() - P[:, 0].min()
    r = L / angle
    a = (P[:, 0] - P[:, 0].min()) / r - angle / 2
    rad = r - P[:, 1]
    return np.stack([rad * np.sin(a), r - rad * np.cos(a), P[:, 2]], axis=1)


def fingers(gap=0.002, spread=0.15):
    """A palm and two fingers whose facing sides are ``gap`` apart (0.14% of the diagonal);
    in the target the fingers bend apart (lateral offset spread * x^2: tips 0.3 apart)."""
    palm = box_surface([-0.4, 0, 0], [0.0, 0.4 + gap, 0.2], (4, 4, 2))
    fa = box_surface([-0.05, 0, 0], [1.0, 0.2, 0.2], (20, 4, 4))
    fb = box_surface([-0.05, 0.2 + gap, 0], [1.0, 0.4 + gap, 0.2], (20, 4, 4))
    P, F = merge(palm, fa, fb)
    Q = P.copy()
    x = np.clip(P[:, 0], 0.0, None)
    a = slice(len(palm[0]), len(palm[0]) + len(fa[0]))
    b = slice(len(P) - len(fb[0]), len(P))
    Q[a, 1] -= spread * x[a] ** 2
    Q[b, 1] += spread * x[b] ** 2
    return P, Q, F, np.arange(len(palm[0]), len(P))


def diagonal(P):
    return float(np.linalg.norm(P.max(0) - P.min(0)))


def refined(shapes, F, where):
    """The faces ``where`` (f,) bool split in four at their edge midpoints, their neighbours in
    two or three so that the surface stays conforming: the same surfaces (each of ``shapes``,
    (n, 3) each) on more vertices, the first n the old ones. Returns (shapes, faces)."""
    e = np.sort(np.stack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]], axis=1), axis=2)  # (f, 3, 2)
    ue, inv = np.unique(e.reshape(-1, 2), axis=0, return_inverse=True)
    split = np.zeros(len(ue), bool)
    split[inv.reshape(-1, 3)[where].ravel()] = True
    mid = np.full(len(ue), -1)
    mid[split] = len(shapes[0]) + np.arange(split.sum())
    shapes = [np.concatenate([X, 0.5 * (X[ue[split, 0]] + X[ue[split, 1]])]) for X in shapes]
    m = mid[inv.reshape(-1, 3)]  # (f, 3): midpoint of edge k (corner k to k + 1), or -1
    out = [F[(m < 0).all(axis=1)]]
    for r in range(3):  # turn each face so that its split edges come first
        v = np.roll(F, -r, axis=1)
        mm = np.roll(m, -r, axis=1)
        a, b, c = v.T
        ab, bc, ca = mm.T
        one = (ab >= 0) & (bc < 0) & (ca < 0)
        two = (ab >= 0) & (bc >= 0) & (ca < 0)
        out += [np.stack([a, ab, c], 1)[one], np.stack([ab, b, c], 1)[one],
                np.stack([a, ab, c], 1)[two], np.stack([ab, b, bc], 1)[two],
                np.stack([ab, bc, c], 1)[two]]
    a, b, c = F[(m >= 0).all(axis=1)].T
    ab, bc, ca = m[(m >= 0).all(axis=1)].T
    out += [np.stack(x, 1) for x in ([a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca])]
    return shapes, np.concatenate(out)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("tets")


# ------------------------------------------------------------------------------- errors


def _bad_inputs():
    P, F = icosphere(1)
    Q = P * 1.1
    nan = P.copy()
    nan[5, 1] = np.nan
    inf = P.copy()
    inf[7, 2] = np.inf
    F2 = F.copy()
    F2[3] = F2[3, ::-1]
    oob = F.copy()
    oob[4, 1] = len(P)
    neg = F.copy()
    neg[2, 0] = -1
    rep = F.copy()
    rep[6, 2] = rep[6, 0]
    flat = P.copy()
    flat[:, 2] = 0.0
    line = np.zeros_like(P)
    line[:, 0] = np.arange(len(P))
    return [
        ((P, Q[:-1], F), "different vertex counts"),
        ((P, Q, (F, F2)), "faces differ first at face 3"),
        ((P, Q, (F, F2[:-1])), "different face counts"),
        ((np.zeros((0, 3)), np.zeros((0, 3)), F), "no vertices"),
        ((P, Q, np.zeros((0, 3), int)), "no triangles"),
        ((P, Q, F[:, :2]), "(f, 3)"),
        ((P[:, :2], Q[:, :2], F), "shape (n, 3)"),
        ((nan, Q, F), "NaN or infinite coordinates (first at vertex 5)"),
        ((P, inf, F), "NaN or infinite coordinates (first at vertex 7)"),
        ((P, Q, oob), "face 4"),
        ((P, Q, neg), "face 2"),
        ((P, Q, rep), "face 6"),
        ((line, Q, F), "source mesh has zero area"),
        ((P, line, F), "target mesh has zero area"),
        ((P, Q, F.astype(float) + 0.5), "integer"),
    ]


@pytest.mark.parametrize("args,message", _bad_inputs())
def test_bad_input_raises_morph_error_naming_the_problem(args, message):
    with pytest.raises(MorphError, match=message.replace("(", r"\(").replace(")", r"\)")):
        core.morph_surface(*args, [0.0, 0.5, 1.0])


@pytest.mark.parametrize("anchors,message", [((0, 1), "three"), ((0, 1, 10**6), "out of range"),
                                              ((3, 3, 4), "different"), ((0.5, 1, 2), "three")])
def test_bad_anchors(anchors, message):
    P, F = icosphere(1)
    with pytest.raises(MorphError, match=message):
        core.morph_surface(P, P * 1.1, F, [0.0, 1.0], anchors=anchors)


@pytest.mark.parametrize("resolution", ["fine", -3.0, np.inf])
def test_bad_resolution(resolution):
    P, F = icosphere(1)
    with pytest.raises(MorphError, match="resolution"):
        core.morph_surface(P, P * 1.1, F, [0.0, 1.0], resolution=resolution)


@pytest.mark.parametrize("times,message", [([], "no times"), ([0.0, np.nan], "finite"),
                                            ([0.5, 0.2], "sorted")])
def test_bad_times(times, message):
    P, F = icosphere(1)
    with pytest.raises(MorphError, match=message):
        core.morph_surface(P, P * 1.1, F, times)


# ---------------------------------------------------------------------------- morphing


def test_closed_mesh_endpoints_progress_and_anchors(cache):
    P, F = ellipsoid()
    d = diagonal(P)
    normals = P / np.linalg.norm(P, axis=1, keepdims=True)
    bumps = 0.01 * d * np.random.default_rng(5).standard_normal(len(P))  # finer than the tets
    Q = bent(P + bumps[:, None] * normals)
    times = np.array([0.0, 0.25, 0.5, 1.0 - 1e-9, 1.0])
    calls = []
    r = core.morph_surface(P, Q, F, times, resolution=RES, cache_dir=cache,
                           progress=lambda f, m: calls.append((f, m)))
    assert r.frames.shape == (5, len(P), 3)
    assert np.abs(r.frames[0] - P).max() <= 1e-6 * d
    assert np.abs(r.frames[-1] - Q).max() <= 1e-6 * d
    # not substituted: the residual carried in the local frames brings t -> 1 onto the target
    assert r.fit["residual_max"] > 1e-3  # coarse tets cannot follow the target exactly ...
    assert np.abs(r.frames[3] - Q).max() <= 1e-4 * d  # ... the residual makes up for it
    assert r.fit["inverted"] == 0
    # the bend keeps lengths: the morph's volume follows its straight line in time (the bumps
    # change the volume a little), linear blending's falls below it
    line = 0.5 * (enclosed_volume(P, F) + enclosed_volume(Q, F))
    lin = 0.5 * (P + Q)
    assert abs(enclosed_volume(r.frames[2], F) / line - 1) < 0.5 * abs(enclosed_volume(lin, F) / line - 1)
    # progress covers tetrahedralization, fit and solve, in order, within [0, 1]
    fr = [f for f, _ in calls]
    assert fr == sorted(fr) and fr[0] >= 0.0 and fr[-1] == 1.0
    text = " ".join(m for _, m in calls)
    assert "tetrahedralization" in text and "fitting" in text and "solved t =" in text
    # the automatic frame: a start for setting A, B, C is returned as three surface vertices,
    # and the same call again gives the same morph
    assert len(r.anchors) == 3 and len(set(r.anchors)) == 3
    assert all(0 <= a < len(P) for a in r.anchors)
    r2 = core.morph_surface(P, Q, F, times, resolution=RES, cache_dir=cache)
    assert np.abs(r2.frames - r.frames).max() <= 1e-9 * d
    # the second call found contacts, embedding and fit in the cache
    assert r2.fit == r.fit and any(Path(cache).glob("fit-*.npz"))
    assert np.array_equal(r2.tet_mesh[2], r.tet_mesh[2])
    # user anchors are kept
    a = (int(np.argmin(P[:, 0])), int(np.argmax(P[:, 0])), int(np.argmax(P[:, 1])))
    r3 = core.morph_surface(P, Q, F, [0.0, 0.5, 1.0], anchors=a, resolution=RES, cache_dir=cache)
    assert r3.anchors == a


def test_rigid_target_gives_rigid_frames(cache):
    P, F = ellipsoid()
    Rm = Rotation.from_rotvec([0.4, 1.3, -0.6]).as_matrix()
    Q = P @ Rm.T + [2.0, -1.0, 0.5]
    times = np.linspace(0.0, 1.0, 5)
    r = core.morph_surface(P, Q, F, times, resolution=RES, cache_dir=cache)
    l0 = edge_lengths(P, F)
    for X in r.frames:
        assert np.abs(edge_lengths(X, F) / l0 - 1).max() < 1e-6
    # linear blending shrinks it half-way; the morph does not
    assert np.abs(edge_lengths(0.5 * (P + Q), F) / l0 - 1).max() > 0.1


def test_a_shape_far_from_the_origin_morphs_as_it_does_near_it(cache):
    # the morph of a moved pair is the same morph moved: at a million units from the origin
    # (a shape a few units across) the volumes, sums of triple products of coordinates, would
    # cancel to noise if the morph were computed there
    P, F = ellipsoid()
    Q = bent(P, np.pi / 3)
    times = np.linspace(0.0, 1.0, 5)
    near = core.morph_surface(P, Q, F, times, resolution=RES, cache_dir=cache)
    away = np.array([1e6, -3e5, 2e5])
    far = core.morph_surface(P + away, Q + away, F, times, resolution=RES, cache_dir=cache)
    assert np.abs(far.frames - away - near.frames).max() <= 1e-6 * diagonal(P)
    assert np.array_equal(far.frames[0], P + away) and np.array_equal(far.frames[-1], Q + away)
    np.testing.assert_allclose(far.tet_mesh[0] - away, near.tet_mesh[0], rtol=0, atol=1e-6)


def test_the_same_surface_on_more_vertices_morphs_the_same(cache):
    # the target fit weighs each vertex by its share of the surface: where a modeller put more
    # vertices (here one half of the shape, refined twice: 16 times as dense), the fit is not
    # pulled harder, and the old vertices move as they did (to 6.6e-4 of the diagonal; with
    # every vertex weighing the same, 2.3e-3)
    P, F = ellipsoid()
    Q = bent(P, np.pi)
    times = np.linspace(0.0, 1.0, 5)
    coarse = core.morph_surface(P, Q, F, times, resolution=RES, cache_dir=cache)
    (P2, Q2), F2 = refined([P, Q], F, P[F].mean(axis=1)[:, 0] < 0)
    (P2, Q2), F2 = refined([P2, Q2], F2, P2[F2].mean(axis=1)[:, 0] < 0)
    assert len(P2) > 4 * len(P)
    assert enclosed_volume(P2, F2) == pytest.approx(enclosed_volume(P, F), rel=1e-12)
    fine = core.morph_surface(P2, Q2, F2, times, resolution=RES, cache_dir=cache)
    moved = np.linalg.norm(fine.frames[:, :len(P)] - coarse.frames, axis=2).max()
    assert moved <= 1e-3 * diagonal(P)


def test_open_mesh(cache):
    P, F = ellipsoid()
    keep = P[F].mean(axis=1)[:, 0] < 0.7  # cut a cap off: a hole at +x
    used, inv = np.unique(F[keep], return_inverse=True)
    P, F = P[used], inv.reshape(-1, 3)
    Q = bent(P, np.pi / 4)
    d = diagonal(P)
    r = core.morph_surface(P, Q, F, [0.0, 0.5, 1.0 - 1e-9, 1.0], resolution=RES, cache_dir=cache)
    assert np.abs(r.frames[2] - Q).max() <= 1e-4 * d
    assert np.abs(r.frames[-1] - Q).max() <= 1e-6 * d
    mid = r.frames[1]
    assert np.abs(edge_lengths(mid, F) / edge_lengths(P, F) - 1).max() < 0.5
    assert r.fit["inverted"] == 0


def test_two_separate_pieces_move_rigidly_each(cache):
    a = ellipsoid()
    b = (a[0] * 0.7 + [3.0, 0.0, 0.0], a[1])
    P, F = merge(a, b)
    n = len(a[0])
    Q = P.copy()
    R1 = Rotation.from_rotvec([0.0, 0.0, 1.2]).as_matrix()
    R2 = Rotation.from_rotvec([0.9, 0.3, 0.0]).as_matrix()
    Q[:n] = P[:n] @ R1.T + [0.0, 1.0, 0.0]
    Q[n:] = (P[n:] - [3.0, 0, 0]) @ R2.T + [3.5, -0.5, 1.0]
    r = core.morph_surface(P, Q, F, np.linspace(0, 1, 5), resolution=RES, cache_dir=cache)
    l0 = edge_lengths(P, F)
    for X in r.frames:
        assert np.abs(edge_lengths(X, F) / l0 - 1).max() < 1e-6
    assert np.abs(r.frames[-1] - Q).max() <= 1e-6 * diagonal(P)


def test_touching_fingers_are_separated(cache, monkeypatch):
    P, Q, F, fing = fingers()
    d = diagonal(P)
    edge = d / 12
    i, j = find_contacts(P, F, edge)
    assert len(i) > 0
    # along the fingers, contacts are on the two facing sides only (near the palm, where the
    # boxes intersect, faces of the palm and the fingers' sides meet too)
    out = (P[i, 0] > 0.05) & (P[j, 0] > 0.05)
    assert out.sum() > 20
    y = np.concatenate([P[i[out], 1], P[j[out], 1]])
    assert np.all(np.abs(y - 0.201) < 0.0011)
    r = core.morph_surface(P, Q, F, [0.0, 0.5, 1.0], resolution=12, cache_dir=cache)
    assert r.fit["inverted_initial"] == 0 and r.fit["inverted"] == 0
    motion = np.linalg.norm(Q - P, axis=1).max() / d  # the tips move 10% of the diagonal
    assert r.fit["residual_max"] < 0.2 * motion  # the separated tets follow the fingers
    assert not r.warnings
    # half-way the fingertips have opened a good part of the way (strain interpolation
    # bends both fingers gradually; glued, they could not open without tearing tets)
    na = len(fing) // 2  # finger A, then finger B (same size)
    tip_a, tip_b = fing[:na][P[fing[:na], 0] > 0.99], fing[na:][P[fing[na:], 0] > 0.99]

    def tip_gap(X):
        return X[tip_b, 1].min() - X[tip_a, 1].max()

    assert 0.3 * tip_gap(Q) < tip_gap(r.frames[1]) < 0.7 * tip_gap(Q)
    # without the separation the tet mesh glues them: inverted tets or large residuals
    monkeypatch.setattr(S, "_DEFAULTS", S.SurfaceSettings(contacts=ContactSettings(radius=0.0)))
    glued = core.morph_surface(P, Q, F, [0.0, 1.0], resolution=12, cache_dir=cache)
    # (glued, the fit cannot open them and the residual carries nearly all of the motion)
    assert glued.fit["inverted_initial"] > 0 or glued.fit["residual_max"] > 5 * r.fit["residual_max"]


@pytest.mark.parametrize("phase", ["tet", "fit", "solve"])
def test_cancel_in_each_phase(cache, tmp_path, phase):
    P, F = ellipsoid()
    Q = bent(P, 1.1)  # a target no other test fits (fits are cached too)
    ev = threading.Event()
    lo, hi = S._STAGES[phase]
    seen = []

    def progress(f, m):
        seen.append(f)
        if ev.is_set():
            return
        if (phase == "tet" and "reducing" not in m) or (phase != "tet" and lo < f < hi):
            ev.set()  # tet: while fTetWild runs in its child process

    cache_dir = tmp_path if phase == "tet" else cache  # uncached: the child process is killed
    with pytest.raises(Cancelled):
        core.morph_surface(P, Q, F, np.linspace(0, 1, 6), resolution=RES, cache_dir=cache_dir,
                           progress=progress, cancel=ev)
    assert ev.is_set()
    assert max(seen) < hi + 1e-9  # nothing of a later phase ran
    if phase == "tet":
        assert not any(Path(tmp_path).glob("tets-*.npz"))  # nothing cached from a killed run


def test_in_process_tetrahedralization(tmp_path):
    P, F = icosphere(1)
    Q = P * [1.2, 1.0, 0.9]
    r = core.morph_surface(P, Q, F, [0.0, 0.5, 1.0], resolution=6, in_process=True, cache_dir=tmp_path)
    assert np.abs(r.frames[-1] - Q).max() <= 1e-6 * diagonal(P)
    assert np.all(np.isfinite(r.frames))


DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"


@pytest.mark.slow
@pytest.mark.data
@pytest.mark.skipif(not (DATA / "camel").is_dir(), reason="needs ../shared/data")
def test_dirty_camel_morphs(cache):
    def read_off(path):
        tok = Path(path).read_text().split()
        nv, nf = int(tok[1]), int(tok[2])
        pts = np.array(tok[4:4 + 3 * nv], float).reshape(nv, 3)
        return pts, np.array(tok[4 + 3 * nv:4 + 3 * nv + 4 * nf], np.int64).reshape(nf, 4)[:, 1:]

    P, F = read_off(DATA / "camel" / "camel-01.off")
    Q, _ = read_off(DATA / "camel" / "camel-05.off")
    r = core.morph_surface(P, Q, F, [0.0, 0.5, 1.0], resolution=12, cache_dir=cache)
    assert np.all(np.isfinite(r.frames))
    assert np.abs(r.frames[-1] - Q).max() <= 1e-6 * diagonal(P)
    # tets the ARAP rounds leave folded (at this coarse resolution: hips, thin legs) are
    # unfolded; what even that cannot unfold (rare, at most 1%) is left out and reported
    tp, tt, tx = r.tet_mesh
    folded = int(np.sum(signed_volumes(tx, tt) * np.sign(signed_volumes(tp, tt)) <= 0))
    assert folded == r.fit["inverted"] <= 0.01 * len(tt)
    assert (folded > 0) == any("inverted" in w and S.RESOLUTION_ADVICE in w for w in r.warnings)


def _off(path):
    tok = Path(path).read_text().split()
    nv, nf = int(tok[1]), int(tok[2])
    pts = np.array(tok[4:4 + 3 * nv], float).reshape(nv, 3)
    return pts, np.array(tok[4 + 3 * nv:4 + 3 * nv + 4 * nf], np.int64).reshape(nf, 4)[:, 1:]


@pytest.mark.skipif(not (DATA / "cat").is_dir(), reason="needs ../shared/data")
def test_a_target_the_path_does_not_lead_to_is_reported(cache):
    # cat-5 -> cat-7: the interpolated strain has two shapes near the end (one from the
    # source, one from the target, 20% of the diagonal apart from t = 0 to 1); the frames
    # follow the source's and reach the target by a jump in the last frame, which is said
    P, F = _off(DATA / "cat" / "cat-5.off")
    Q, _ = _off(DATA / "cat" / "cat-7.off")
    r = core.morph_surface(P, Q, F, np.linspace(0.0, 1.0, 31), resolution=20, cache_dir=cache)
    assert sum("by a jump of" in w for w in r.warnings) == 1
    step = np.linalg.norm(np.diff(r.frames, axis=0), axis=2).max(axis=1)
    assert step[-1] > 2 * np.median(step)
    # the cat's other pair gets there smoothly, and says nothing
    Q0, _ = _off(DATA / "cat" / "cat-0.off")
    assert core.morph_surface(P, Q0, F, np.linspace(0.0, 1.0, 31), resolution=20,
                              cache_dir=cache).warnings == []


def test_crushed_flags_tets_that_dip_far_below_both_ends():
    """A tet whose volume falls to a few percent half-way while both ends are
    healthy is crushed; one that shrinks steadily to a small target is not."""
    from strain_morph.core.meshes import box_tets

    P, T = box_tets((2, 1, 1), (2.0, 1.0, 1.0))
    target = P.copy()  # the same shape at both ends ...
    small = P.copy()
    small[:, 2] *= 0.2  # ... or everything flattened to a fifth at t = 1
    mid = P.copy()
    mid[P[:, 0] > 1.5, 2] *= 0.01  # far end squashed half-way only
    crushed = S._crushed(np.stack([P, mid, target]), P, T, target)
    far = (P[T][:, :, 0] > 1.5).any(axis=1)
    assert crushed.any() and not crushed[~far].any()
    steady = S._crushed(np.stack([P, 0.5 * (P + small), small]), P, T, small)
    assert not steady.any()


def test_a_surface_frame_does_not_depend_on_the_other_requested_times(cache):
    P, F = ellipsoid()
    Q = bent(P)
    alone = core.morph_surface(P, Q, F, [0.4], resolution=RES, cache_dir=cache).frames[0]
    for times in (np.linspace(0.0, 1.0, 6), np.linspace(0.0, 1.0, 11), [0.1, 0.4, 1.3]):
        r = core.morph_surface(P, Q, F, times, resolution=RES, cache_dir=cache)
        i = int(np.argmin(np.abs(np.asarray(times) - 0.4)))
        assert np.array_equal(r.frames[i], alone)


def test_anchors_in_one_tet_get_three_of_its_corners():
    # three surface anchors close together (a coarse preview mesh) may share a tet and its
    # heaviest corner: each still gets its own tet vertex, the heaviest one left
    tets = np.array([[4, 5, 6, 7]])
    bary = np.array([[0.7, 0.1, 0.1, 0.1], [0.6, 0.3, 0.05, 0.05], [0.5, 0.2, 0.25, 0.05]])
    assert anchor_tet_vertices([0, 1, 2], np.zeros(3, np.int64), bary, tets) == (4, 5, 6)


def test_frames_mapped_back_on_several_threads_equal_one_thread(cache, monkeypatch):
    """The map back runs frames on parallel threads; each frame is computed alone, so the
    result is the one thread's (but for the last bits of BLAS sums: beside the threads BLAS runs
    one thread of its own)."""
    from strain_morph.core import parallel
    P, F = ellipsoid()
    Q = bent(P)
    times = np.linspace(0.0, 1.0, 7)
    monkeypatch.setattr(parallel, "workers", lambda: 3)
    threaded = core.morph_surface(P, Q, F, times, resolution=RES, cache_dir=cache).frames
    monkeypatch.setattr(parallel, "workers", lambda: 1)
    alone = core.morph_surface(P, Q, F, times, resolution=RES, cache_dir=cache).frames
    np.testing.assert_allclose(threaded, alone, rtol=0, atol=1e-12 * diagonal(P))


def test_map_back_beside_the_solve_runs_with_one_blas_thread_and_restores_it(cache, monkeypatch,
                                                                          two_blas_threads):
    """While the solve and the map back share the cores BLAS runs one thread; after the morph,
    finished or stopped between the solve and the map back, the BLAS libraries have their
    threads back."""
    from strain_morph.core import map_back, parallel

    blas_threads = two_blas_threads
    P, F = ellipsoid()
    Q = bent(P)
    times = np.linspace(0.0, 1.0, 5)
    monkeypatch.setattr(parallel, "workers", lambda: 2)
    seen = []
    mapped = map_back.SurfaceMapper.map
    monkeypatch.setattr(map_back.SurfaceMapper, "map",
                        lambda self, i, X: (seen.append(blas_threads()), mapped(self, i, X)))
    core.morph_surface(P, Q, F, times, resolution=RES, cache_dir=cache)
    assert seen and all(s == {1} for s in seen)
    assert blas_threads() == {2}

    def progress(f, m):  # a caller's callback failing once the solve has ended
        if "mapping" in m:
            raise KeyboardInterrupt

    try:
        core.morph_surface(P, Q, F, times, resolution=RES, cache_dir=cache,
                           progress=progress)
    except KeyboardInterrupt:  # (checked while the traceback still holds the call's frames)
        assert blas_threads() == {2}
    else:
        pytest.fail("the callback's error did not reach the caller")


def test_with_linear_volume_the_enclosed_volume_changes_at_a_steady_rate(tmp_path):
    """volume="linear": every frame encloses (1 - t) V0 + t V1 (to the layer's 1e-6); with
    the strain's own volume the bent, thickened ellipsoid swells part way instead."""
    from strain_morph.core.surface_layer import enclosed_volume

    P, F = ellipsoid()
    Q = bent(P, np.pi / 2) * [1.0, 1.0, 1.3]
    times = np.linspace(0.0, 1.0, 5)
    V0, V1 = enclosed_volume(P, F), enclosed_volume(Q, F)
    line = (1 - times) * V0 + times * V1
    for volume in ("linear", "strain"):
        r = core.morph_surface(P, Q, F, times, resolution=8, volume=volume, cache_dir=tmp_path)
        off = np.abs(np.array([enclosed_volume(X, F) for X in r.frames]) / line - 1)
        if volume == "linear":
            assert off.max() < 2e-6
        else:
            assert off.max() > 1e-4                # fifty times the bound above


@pytest.mark.parametrize("collapsed", ["source", "target", "both"])
def test_triangles_of_zero_area_are_morphed_through(collapsed):
    # an edge collapsed to a point (two triangles of zero area, common in real meshes): the
    # morph has finite frames, the keys at its ends and its volume on the straight line
    from strain_morph.core.meshes import bend
    from strain_morph.core.surface_layer import enclosed_volume

    P, F = icosphere(3)
    P = P * [2.0, 0.5, 0.5]
    flat = P.copy()
    flat[F[0, 1]] = flat[F[0, 0]]
    src = flat if collapsed in ("source", "both") else P
    dst = bend(flat if collapsed in ("target", "both") else P, np.pi / 2)
    times = np.linspace(0.0, 1.0, 5)
    r = core.morph_surface(src, dst, F, times)
    assert np.isfinite(r.frames).all()
    assert np.array_equal(r.frames[0], src) and np.array_equal(r.frames[-1], dst)
    V = np.array([enclosed_volume(X, F) for X in r.frames])
    line = (1 - times) * V[0] + times * V[-1]
    assert np.abs(V / line - 1).max() < 1e-5


def seamed(level=3):
    """An elongated icosphere cut along a seam: the upper triangles use copies of the seam's
    vertices. (points, faces, copies (s, 2): each seam vertex and its copy)."""
    P, F = icosphere(level)
    P = P * [2.0, 0.5, 0.5]
    seam = np.flatnonzero(np.abs(P[:, 1]) < 0.05)
    copy = np.full(len(P), -1)
    copy[seam] = len(P) + np.arange(len(seam))
    upper = P[F].mean(axis=1)[:, 2] > 0
    F2 = F.copy()
    F2[upper] = np.where(copy[F[upper]] >= 0, copy[F[upper]], F[upper])
    return np.vstack([P, P[seam]]), F2, np.stack([seam, copy[seam]], axis=1)


def test_a_seam_stays_shut():
    # copies of a vertex (a mesh split along a seam) are one point of the body: they move
    # together, and the morph is the one of the welded mesh
    from strain_morph.core.meshes import bend
    from strain_morph.core.weld import Weld

    P, F, copies = seamed()
    Q = bend(P, np.pi / 2)
    times = np.linspace(0.0, 1.0, 5)
    r = core.morph_surface(P, Q, F, times, anchors=(0, 1, int(copies[0, 1])))
    assert np.array_equal(r.frames[:, copies[:, 0]], r.frames[:, copies[:, 1]])
    w = Weld([P, Q], F)
    welded = core.morph_surface(w.keys[0], w.keys[1], w.faces, times,
                                anchors=w.welded((0, 1, int(copies[0, 1]))))
    assert np.array_equal(r.frames, welded.frames[:, w.index])
    assert r.anchors == (0, 1, int(copies[0, 0]))  # the first copy
    auto = core.morph_surface(P, Q, F, times)
    assert max(auto.anchors) < len(P) and np.array_equal(
        auto.frames[:, copies[:, 0]], auto.frames[:, copies[:, 1]])
