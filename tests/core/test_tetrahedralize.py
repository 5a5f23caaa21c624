"""tetrahedralize: valid tet meshes for closed, open, multi-piece and messy surfaces; content
cache (also across processes); child process and in-process paths; cancel; errors."""

import hashlib
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from strain_morph.core import Cancelled, MorphError
from strain_morph.core import ftetwild as F
from strain_morph.core import tetrahedralize as T
from strain_morph.core.clustering import cluster_vertices, merge_duplicate_faces
from strain_morph.core.embedding import apply_embedding, embed_points
from strain_morph.core.tetrahedralize import tetrahedralize

REPO = Path(__file__).resolve().parents[2]
RES = 8.0   # coarse: a handful of seconds per fTetWild run on these small meshes


# ---------------------------------------------------------------------------------------------
# meshes built here


def icosphere(subdivisions=2, radius=1.0, center=(0.0, 0.0, 0.0)):
    t = (1 + 5 ** 0.5) / 2
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
                  [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], float)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9],
                  [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2],
                  [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
                  [8, 6, 7], [9, 8, 1]])
    for _ in range(subdivisions):
        e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        u, inv = np.unique(e, axis=0, return_inverse=True)
        mid = len(v) + inv.ravel().reshape(3, -1).T
        v = np.vstack([v, (v[u[:, 0]] + v[u[:, 1]]) / 2])
        a, b, c = f.T
        ab, bc, ca = mid.T
        f = np.vstack([np.c_[a, ab, ca], np.c_[b, bc, ab], np.c_[c, ca, bc], np.c_[ab, bc, ca]])
    v = v / np.linalg.norm(v, axis=1)[:, None] * radius + np.asarray(center)
    return v, f


def open_cube(n=4):
    """Unit cube surface, n x n quads per side split into triangles, the top (z = 1) removed."""
    g = np.linspace(0, 1, n + 1)
    pts, faces = [], []
    for axis in range(3):
        for side in (0.0, 1.0):
            if axis == 2 and side == 1.0:
                continue
            u, w = np.meshgrid(g, g, indexing="ij")
            p = np.zeros((n + 1, n + 1, 3))
            others = [a for a in range(3) if a != axis]
            p[..., axis] = side
            p[..., others[0]] = u
            p[..., others[1]] = w
            base = sum(len(x) for x in pts)
            pts.append(p.reshape(-1, 3))
            i = np.arange(n)[:, None] * (n + 1) + np.arange(n)[None, :]
            i = i.ravel() + base
            faces.append(np.c_[i, i + n + 1, i + 1])
            faces.append(np.c_[i + 1, i + n + 1, i + n + 2])
    pts = np.concatenate(pts)
    faces = np.concatenate(faces)
    # weld the shared edges of the sides
    u, inv = np.unique(np.round(pts, 9), axis=0, return_inverse=True)
    return u, inv.ravel()[faces]


def signed_volume(points, faces):
    """Volume enclosed by a closed triangle surface (divergence theorem)."""
    a, b, c = (points[faces[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def tet_volumes(points, tets):
    x = points[tets]
    return np.einsum("ij,ij->i", np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]),
                     x[:, 3] - x[:, 0]) / 6.0


def deviation_bound(points, resolution):
    """How far the tet mesh boundary may lie from the input surface, from the documented steps:
    a clustered vertex stays within one cell (+ the cell's diagonal) of its vertices, and
    fTetWild's output surface within its envelope of that reduced surface."""
    diag = np.linalg.norm(points.max(0) - points.min(0))
    cell = T._CLUSTER_FRACTION * diag / resolution
    return cell * (1 + 3 ** 0.5) + T._ENVELOPE * diag


def check_valid(points, tets):
    assert points.dtype == np.float64 and points.ndim == 2 and points.shape[1] == 3
    assert tets.dtype == np.int64 and tets.ndim == 2 and tets.shape[1] == 4 and len(tets) > 0
    np.testing.assert_array_equal(np.unique(tets), np.arange(len(points)))  # all referenced
    vol = tet_volumes(points, tets)
    x = points[tets]
    longest = max(np.linalg.norm(x[:, i] - x[:, j], axis=1).max()
                  for i in range(4) for j in range(i + 1, 4))
    assert (vol > T._DEGENERATE_VOLUME * longest ** 3).all()  # positive, not degenerate


def surface_distance_to_tets(surface, points, tets):
    """Distance from every surface point to the tet mesh (0 inside)."""
    ti, b = embed_points(surface, points, tets)
    clamped = np.clip(b, 0, None)
    clamped /= clamped.sum(1, keepdims=True)
    # an upper bound of the distance to the chosen tet (exact when inside)
    return np.linalg.norm((clamped[:, :, None] * points[tets[ti]]).sum(1) - surface, axis=1)


@pytest.fixture
def cache(tmp_path):
    return tmp_path / "cache"


@pytest.fixture(scope="module")
def sphere_run(tmp_path_factory):
    """One real fTetWild run in a child process, shared by several tests."""
    v, f = icosphere(2)
    cache_dir = tmp_path_factory.mktemp("sphere_cache")
    calls = []
    pts, tets = tetrahedralize(v, f, resolution=RES, cache_dir=cache_dir,
                               progress=lambda fr, msg: calls.append((fr, msg)))
    return v, f, pts, tets, cache_dir, calls


# ---------------------------------------------------------------------------------------------
# real fTetWild runs


def test_closed_sphere_valid_and_close_to_the_surface(sphere_run):
    v, f, pts, tets, _, _ = sphere_run
    check_valid(pts, tets)
    bound = deviation_bound(v, RES)
    # volume of the tet mesh within (surface area) x (deviation bound) of the enclosed volume
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]),
                                axis=1).sum()
    assert abs(tet_volumes(pts, tets).sum() - signed_volume(v, f)) <= area * bound
    assert surface_distance_to_tets(v, pts, tets).max() <= bound
    # every tet vertex within the bound of the solid ball (inside it, or near its surface)
    assert (np.linalg.norm(pts, axis=1) <= 1.0 + bound).all()


def test_progress_reported_in_order_and_finished(sphere_run):
    *_, calls = sphere_run
    fr = [c[0] for c in calls]
    assert len(calls) >= 2 and all(0.0 <= x <= 1.0 for x in fr)
    assert fr == sorted(fr) and fr[-1] == 1.0
    assert all(isinstance(c[1], str) and c[1] for c in calls)


def test_embedding_reproduces_the_surface_from_the_tets(sphere_run):
    v, _, pts, tets, _, _ = sphere_run
    ti, b = embed_points(v, pts, tets)
    assert np.abs(apply_embedding(ti, b, tets, pts) - v).max() <= 1e-12 * 2.0


def test_open_cube_is_filled(cache):
    v, f = open_cube()
    pts, tets = tetrahedralize(v, f, resolution=RES, cache_dir=cache)
    check_valid(pts, tets)
    bound = deviation_bound(v, RES)
    assert surface_distance_to_tets(v, pts, tets).max() <= bound
    # the cube's volume is 1: the missing lid does not empty it
    assert abs(tet_volumes(pts, tets).sum() - 1.0) <= 5.0 * bound   # 5 = its surface area


def test_two_separate_pieces_both_tetrahedralized(cache, tmp_path, monkeypatch):
    (tmp_path / "cwd").mkdir()
    monkeypatch.chdir(tmp_path / "cwd")
    a = icosphere(2, 1.0, (0, 0, 0))
    b = icosphere(2, 0.7, (3, 0, 0))
    v = np.vstack([a[0], b[0]])
    f = np.vstack([a[1], b[1] + len(a[0])])
    pts, tets = tetrahedralize(v, f, resolution=2 * RES, cache_dir=cache)
    check_valid(pts, tets)
    left = np.linalg.norm(pts, axis=1) < 1.5
    right = np.linalg.norm(pts - [3, 0, 0], axis=1) < 1.2
    assert (left | right).all() and left.any() and right.any()
    # no tet joins the pieces
    side = left[tets]
    assert (side.all(1) | (~side).all(1)).all()
    vol = tet_volumes(pts, tets)
    np.testing.assert_allclose([vol[side.all(1)].sum(), vol[(~side).all(1)].sum()],
                               [signed_volume(*a), signed_volume(*b)], rtol=0.15)
    assert not list((tmp_path / "cwd").iterdir())   # fTetWild's debug files not left here


def suzanne():
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_monkey_add()
    me = bpy.context.active_object.data
    me.calc_loop_triangles()
    co = np.zeros(len(me.vertices) * 3)
    me.vertices.foreach_get("co", co)
    tri = np.zeros(len(me.loop_triangles) * 3, dtype=np.int64)
    me.loop_triangles.foreach_get("vertices", tri)
    return co.reshape(-1, 3), tri.reshape(-1, 3)


@pytest.mark.blender
def test_suzanne_open_self_intersecting(cache):
    v, f = suzanne()
    assert len(v) == 507
    pts, tets = tetrahedralize(v, f, resolution=RES, cache_dir=cache)
    check_valid(pts, tets)
    ti, b = embed_points(v, pts, tets)
    diag = np.linalg.norm(v.max(0) - v.min(0))
    assert np.abs(apply_embedding(ti, b, tets, pts) - v).max() <= 1e-12 * diag
    # the head is solid: most of its vertices are on or in the tets
    assert np.median(surface_distance_to_tets(v, pts, tets)) <= deviation_bound(v, RES)


def test_in_process_path_gives_a_valid_mesh(cache, tmp_path, monkeypatch):
    (tmp_path / "cwd").mkdir()
    monkeypatch.chdir(tmp_path / "cwd")
    v, f = icosphere(1)
    pts, tets = tetrahedralize(v, f, resolution=RES, cache_dir=cache, in_process=True)
    check_valid(pts, tets)
    assert not list((tmp_path / "cwd").iterdir())   # fTetWild's debug files not left here
    assert Path.cwd() == tmp_path / "cwd"
    assert surface_distance_to_tets(v, pts, tets).max() <= deviation_bound(v, RES)


def test_cancel_kills_the_child_process_and_caches_nothing(cache, monkeypatch):
    """fTetWild runs in a child process; cancelling kills it. How long the caller's thread
    waits meanwhile and how soon the cancel lands: bench/bench_cancel.py."""
    popen = []
    real_popen = F.subprocess.Popen

    def spy(*args, **kwargs):
        popen.append(real_popen(*args, **kwargs))
        return popen[-1]

    monkeypatch.setattr(F.subprocess, "Popen", spy)
    v, f = icosphere(4)
    cancel = threading.Event()
    outcome = {}

    def work():
        try:
            tetrahedralize(v, f, resolution=100, cache_dir=cache, cancel=cancel)
            outcome["result"] = "finished"
        except Cancelled:
            outcome["result"] = "cancelled"

    th = threading.Thread(target=work)
    th.start()
    while not popen and th.is_alive():
        time.sleep(0.01)
    assert popen, "no child process was started"
    cancel.set()
    th.join()
    assert outcome.get("result") == "cancelled"
    assert popen[0].poll() is not None            # the child is gone
    assert not list(Path(cache).glob("*.npz"))    # nothing cached


def test_subprocess_that_cannot_start_falls_back_in_process(cache, monkeypatch):
    def broken(*args, **kwargs):
        raise OSError("no processes here")

    monkeypatch.setattr(F.subprocess, "Popen", broken)
    ran = []
    real = F.run_in_process
    monkeypatch.setattr(F, "run_in_process",
                        lambda *a, **k: ran.append(1) or real(*a, **k))
    v, f = icosphere(1)
    with pytest.warns(RuntimeWarning, match="child process"):
        pts, tets = tetrahedralize(v, f, resolution=RES, cache_dir=cache)
    assert ran == [1]
    check_valid(pts, tets)


def test_child_without_pytetwild_falls_back_in_process(cache, monkeypatch):
    monkeypatch.setattr(F, "_CHILD_CODE", "import sys\nsys.stderr.write('IMPORT-ERROR: x\\n')\n"
                                          "sys.exit(3)\n")
    fake = (np.eye(4, 3), np.array([[0, 1, 2, 3]]))
    monkeypatch.setattr(F, "run_in_process", lambda *a, **k: fake)
    v, f = icosphere(0)
    with pytest.warns(RuntimeWarning, match="could not import pytetwild"):
        pts, tets = tetrahedralize(v, f, cache_dir=cache)
    assert len(tets) == 1


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="niceness is POSIX")
def test_child_runs_below_the_callers_priority(cache, monkeypatch, tmp_path):
    """fTetWild's child process runs CHILD_NICENESS below its caller, so a UI thread that
    polls it keeps its core (a pytetwild stand-in on the child's path records its niceness)."""
    import os

    fake = tmp_path / "fake"
    fake.mkdir()
    seen = tmp_path / "niceness.txt"
    (fake / "pytetwild.py").write_text(
        "import os\nimport numpy as np\n"
        "def tetrahedralize(v, f, **kw):\n"
        f"    open({str(seen)!r}, 'w').write(str(os.nice(0)))\n"
        "    return np.eye(4, 3), np.array([[0, 1, 2, 3]], np.int32)\n")
    monkeypatch.syspath_prepend(str(fake))
    v, f = icosphere(0)
    pts, tets = tetrahedralize(v, f, cache_dir=cache)
    assert len(tets) == 1
    assert int(seen.read_text()) == min(os.nice(0) + F.CHILD_NICENESS, 19)


def test_child_failure_is_a_morph_error_with_its_message(cache, monkeypatch):
    monkeypatch.setattr(F, "_CHILD_CODE", "import sys\nsys.exit('fTetWild exploded')\n")
    v, f = icosphere(0)
    with pytest.raises(MorphError, match="fTetWild exploded"):
        tetrahedralize(v, f, cache_dir=cache)


# ---------------------------------------------------------------------------------------------
# cache (fake compute: no fTetWild needed)


@pytest.fixture
def fake_compute(monkeypatch):
    """Replace fTetWild by a fixed two-tet mesh; count the calls."""
    calls = []

    def fake(points, faces, params, report, cancel, *rest):
        calls.append(len(points))
        rng = np.random.default_rng(len(calls))      # differs per call, like fTetWild
        p = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], float)
        p += rng.normal(scale=1e-3, size=p.shape)
        return p, np.array([[0, 1, 2, 3], [1, 2, 3, 4]])

    monkeypatch.setattr(F, "run_child", fake)
    monkeypatch.setattr(F, "run_in_process", fake)
    return calls


def test_cache_hit_returns_identical_mesh_without_recomputing(cache, fake_compute):
    v, f = icosphere(1)
    a = tetrahedralize(v, f, cache_dir=cache)
    b = tetrahedralize(v, f, cache_dir=cache)
    assert len(fake_compute) == 1
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    files = list(Path(cache).iterdir())
    assert len(files) == 1 and files[0].suffix == ".npz"      # no temporary leftovers


def test_cache_key_depends_on_points_faces_and_resolution(cache, fake_compute):
    v, f = icosphere(1)
    tetrahedralize(v, f, cache_dir=cache)
    tetrahedralize(v, f, cache_dir=cache, resolution=T.DEFAULT_RESOLUTION + 1)
    moved = v.copy()
    moved[0, 0] += 1e-9
    tetrahedralize(moved, f, cache_dir=cache)
    tetrahedralize(v, f[:, [0, 2, 1]], cache_dir=cache)
    assert len(fake_compute) == 4
    tetrahedralize(v.copy(), f.astype(np.int32), cache_dir=cache)    # same content: a hit
    assert len(fake_compute) == 4


def test_cache_location_from_environment(tmp_path, monkeypatch, fake_compute):
    monkeypatch.setenv("STRAIN_MORPH_CACHE", str(tmp_path / "envcache"))
    assert T.default_cache_dir() == tmp_path / "envcache"
    v, f = icosphere(0)
    tetrahedralize(v, f)
    assert len(list((tmp_path / "envcache").glob("tets-*.npz"))) == 1


def test_unwritable_cache_warns_and_still_returns(tmp_path, fake_compute):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    v, f = icosphere(0)
    with pytest.warns(RuntimeWarning, match="cache"):
        pts, tets = tetrahedralize(v, f, cache_dir=blocker / "sub")
    assert len(tets) == 2


def test_corrupt_cache_file_is_recomputed(cache, fake_compute):
    v, f = icosphere(0)
    tetrahedralize(v, f, cache_dir=cache)
    (path,) = Path(cache).glob("*.npz")
    path.write_bytes(b"garbage")
    with pytest.warns(RuntimeWarning, match="unreadable"):
        tetrahedralize(v, f, cache_dir=cache)
    assert len(fake_compute) == 2


def test_cache_shared_across_processes(sphere_run):
    v, f, pts, tets, cache_dir, _ = sphere_run
    code = ("import sys, hashlib, numpy as np\n"
            "from strain_morph.core import ftetwild as F, tetrahedralize as T\n"
            "F.run_child = F.run_in_process = None\n"      # must not compute
            "v, f = np.load(sys.argv[1]), np.load(sys.argv[2])\n"
            "p, t = T.tetrahedralize(v, f, resolution=float(sys.argv[3]), cache_dir=sys.argv[4])\n"
            "print(hashlib.sha256(p.tobytes() + t.tobytes()).hexdigest())\n")
    np.save(cache_dir / "v.npy", v)
    np.save(cache_dir / "f.npy", f)
    out = subprocess.run([sys.executable, "-c", code, str(cache_dir / "v.npy"),
                          str(cache_dir / "f.npy"), str(RES), str(cache_dir)],
                         capture_output=True, text=True, cwd=REPO, check=True)
    assert out.stdout.strip() == hashlib.sha256(pts.tobytes() + tets.tobytes()).hexdigest()


# ---------------------------------------------------------------------------------------------
# pieces


def test_clean_orients_drops_degenerate_and_unreferenced():
    p = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1],      # a unit corner tet
                  [5, 5, 5],                                       # unreferenced
                  [1, 1, 0], [2, 2, 0]], float)                     # flat with 0, 1 / 0, 5
    tets = np.array([[0, 2, 1, 3],        # negative orientation
                     [0, 1, 5, 6],        # zero volume (all z = 0)
                     [0, 1, 2, 3]])
    q, t = T._clean(p, tets)
    assert len(q) == 4 and len(t) == 2
    assert (tet_volumes(q, t) > 0).all()
    np.testing.assert_allclose(tet_volumes(q, t), 1 / 6)


def test_clean_gives_a_part_joined_at_a_vertex_its_own_vertices():
    """fTetWild can leave a tet hanging from the rest by one vertex: nothing in the strain
    fixes how it turns about that vertex, so it must be a piece of its own."""
    p = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0],
                  [-1, 0, 0], [0, -1, 0], [0, 0, -1]], float)
    tets = np.array([[0, 1, 2, 3], [1, 4, 2, 3], [0, 5, 6, 7]])   # the third hangs from 0
    q, t = T._clean(p, tets)
    assert len(q) == 9 and len(t) == 3
    i = np.repeat(t[:, :1], 3, axis=1).ravel()
    graph = coo_matrix((np.ones(len(i)), (i, t[:, 1:].ravel())), shape=(len(q), len(q)))
    assert connected_components(graph, directed=False)[0] == 2
    np.testing.assert_allclose(np.sort(np.abs(tet_volumes(q, t))), 1 / 6)


def test_clustering_keeps_facing_sheets_apart():
    """Two parallel sheets facing each other closer than a cell are not welded."""
    g = np.linspace(0, 1, 21)
    u, w = np.meshgrid(g, g, indexing="ij")
    sheet = np.c_[u.ravel(), w.ravel(), np.zeros(u.size)]
    i = (np.arange(20)[:, None] * 21 + np.arange(20)[None, :]).ravel()
    tri_up = np.vstack([np.c_[i, i + 21, i + 1], np.c_[i + 1, i + 21, i + 22]])   # normal +z
    gap = 0.01
    v = np.vstack([sheet, sheet + [0, 0, gap]])
    f = np.vstack([tri_up, tri_up[:, [0, 2, 1]] + len(sheet)])                     # facing -z
    q, g2 = cluster_vertices(v, f, cell=0.1)
    assert len(g2) > 0 and len(q) < len(v)
    z = q[g2][:, :, 2]
    lower = z < gap / 2
    assert (lower.all(1) | (~lower).all(1)).all()     # no triangle spans the gap
    assert lower.all(1).any() and (~lower).all(1).any()
    np.testing.assert_allclose(np.sort(np.unique(np.round(q[:, 2], 12))), [0.0, gap],
                               atol=1e-12)             # flat sheets stay exactly flat


def test_clustered_surface_stays_close():
    v, f = icosphere(4)
    cell = 0.25
    q, g = cluster_vertices(v, f, cell)
    assert len(q) < len(v) and len(g) < len(f)
    # clustered vertices within one cell of the sphere (quadric positions, not shrunk means)
    assert np.abs(np.linalg.norm(q, axis=1) - 1.0).max() <= cell


# ---------------------------------------------------------------------------------------------
# errors


@pytest.mark.parametrize("case, match", [
    ("empty", "empty"),
    ("nan", "NaN"),
    ("range", "out of range"),
    ("negative", "out of range"),
    ("shape", "shape"),
    ("quads", "triangles"),
    ("point", "same position"),
    ("float_faces", "integer vertex indices"),
    ("resolution_low", "resolution"),
    ("resolution_nan", "resolution"),
    ("resolution_text", "resolution"),
])
def test_bad_input_raises_morph_error(case, match, cache):
    v, f = icosphere(0)
    kw = {}
    if case == "empty":
        v, f = v[:0], f[:0]
    elif case == "nan":
        v = v.copy()
        v[3, 1] = np.nan
    elif case == "range":
        f = f.copy()
        f[2, 1] = len(v)
    elif case == "negative":
        f = f.copy()
        f[0, 0] = -1
    elif case == "shape":
        v = v[:, :2]
    elif case == "quads":
        f = np.c_[f, f[:, 0]]
    elif case == "point":
        v = np.zeros_like(v)
    elif case == "float_faces":
        f = f + 0.5
    elif case == "resolution_low":
        kw["resolution"] = 1.0
    elif case == "resolution_nan":
        kw["resolution"] = float("nan")
    elif case == "resolution_text":
        kw["resolution"] = "fine"
    with pytest.raises(MorphError, match=match):
        tetrahedralize(v, f, cache_dir=cache, **kw)


def test_missing_pytetwild_says_how_to_install(cache, monkeypatch):
    real = F.importlib.util.find_spec
    monkeypatch.setattr(F.importlib.util, "find_spec",
                        lambda name, *a: None if name == "pytetwild" else real(name, *a))
    v, f = icosphere(0)
    with pytest.raises(MorphError, match="pip install"):
        tetrahedralize(v, f, cache_dir=cache)
    with pytest.raises(MorphError, match="pip install"):
        tetrahedralize(v, f, cache_dir=cache, in_process=True)


def test_flat_sheet_has_no_volume(cache):
    g = np.linspace(0, 1, 6)
    u, w = np.meshgrid(g, g, indexing="ij")
    v = np.c_[u.ravel(), w.ravel(), np.zeros(u.size)]
    i = (np.arange(5)[:, None] * 6 + np.arange(5)[None, :]).ravel()
    f = np.vstack([np.c_[i, i + 6, i + 1], np.c_[i + 1, i + 6, i + 7]])
    with pytest.raises(MorphError, match="flat"):
        tetrahedralize(v, f, resolution=RES, cache_dir=cache)


def test_empty_result_is_a_morph_error(cache, monkeypatch):
    monkeypatch.setattr(F, "run_child",
                        lambda *a, **k: (np.zeros((0, 3)), np.zeros((0, 4), dtype=np.int64)))
    v, f = icosphere(0)
    with pytest.raises(MorphError, match="no tetrahedra"):
        tetrahedralize(v, f, cache_dir=cache)


def test_cancel_before_start(cache):
    ev = threading.Event()
    ev.set()
    v, f = icosphere(0)
    with pytest.raises(Cancelled):
        tetrahedralize(v, f, cache_dir=cache, cancel=ev)


def test_duplicate_faces_merge_by_orientation():
    g = np.array([[0, 1, 2], [2, 1, 0],               # opposite pair: cancels
                  [3, 4, 5], [4, 5, 3],               # the same face twice: one kept
                  [6, 7, 8], [8, 7, 6], [7, 6, 8],    # net one negative: a negative one kept
                  [0, 2, 9]])
    np.testing.assert_array_equal(merge_duplicate_faces(g), [[3, 4, 5], [8, 7, 6], [0, 2, 9]])


def test_crashing_child_is_a_morph_error(cache, monkeypatch):
    monkeypatch.setattr(F, "_CHILD_CODE", "import os, signal\nos.kill(os.getpid(), signal.SIGKILL)\n")
    v, f = icosphere(0)
    with pytest.raises(MorphError, match="crashed with signal 9"):
        tetrahedralize(v, f, cache_dir=cache)


def test_executable_that_is_not_python_falls_back_in_process(cache, monkeypatch):
    """E.g. an application embedding Python whose sys.executable is the application itself."""
    monkeypatch.setattr(F.sys, "executable", "/opt/someapp/someapp")
    started = []
    monkeypatch.setattr(F.subprocess, "Popen", lambda *a, **k: started.append(a))
    fake = (np.eye(4, 3), np.array([[0, 1, 2, 3]]))
    monkeypatch.setattr(F, "run_in_process", lambda *a, **k: fake)
    v, f = icosphere(0)
    with pytest.warns(RuntimeWarning, match="not a Python interpreter"):
        tetrahedralize(v, f, cache_dir=cache)
    assert not started


def test_pytetwild_that_cannot_load_is_a_clear_morph_error(monkeypatch):
    import builtins

    from strain_morph.core import MorphError
    from strain_morph.core import ftetwild

    real_import = builtins.__import__

    def fake_import(name, *args, **kwargs):
        if name == "pytetwild":
            raise ImportError("dlopen: incompatible macOS version")
        return real_import(name, *args, **kwargs)

    monkeypatch.delitem(__import__("sys").modules, "pytetwild", raising=False)
    monkeypatch.setattr(builtins, "__import__", fake_import)
    with pytest.raises(MorphError, match="cannot be loaded on this system"):
        ftetwild.run_in_process(np.zeros((4, 3)), np.zeros((1, 3), int), {}, lambda f, m: None, None)
