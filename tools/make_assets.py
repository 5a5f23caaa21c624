"""Build the bundled source/target pairs of the demo (assets/<pair>/).

Usage::

    .venv/bin/python tools/make_assets.py [--out assets] [--blend]

Every pair is written as two OBJ files with the same vertices (in the same
order) and the same faces: ``assets/<pair>/source.obj`` and
``assets/<pair>/target.obj``. ``--blend`` also writes ``assets/pairs.blend``
with each pair's two objects side by side (one collection per pair).

The procedural pairs (trunk, twist, bend, grow) are built as a structured
tetrahedral grid of the body's volume; the OBJ surface is the boundary of that
grid, so :func:`build_pair` also returns the tetrahedral mesh (used by the
demo's strain-time plot, the paper's Fig. 3). Suzanne is Blender's own
primitive, posed with a lattice deformation that is applied; building it needs
the ``bpy`` module. Output is deterministic: the same command writes the same
bytes. The OBJ text and its axes (Y up in the files, Z up in the pairs):
``tools/obj_files.py``.
"""

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
ASSETS = REPO / "assets"
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from obj_files import obj_text, read_obj  # noqa: E402, F401  (read_obj: how the assets are read)
from strain_morph.core.meshes import boundary_faces, box_tets, orient_tets, twist  # noqa: E402

#: The bundled pairs; the first is the demo's default.
PAIRS = ("trunk", "twist", "bend", "grow", "suzanne")
DEFAULT_PAIR = "trunk"
#: The pairs built from formulas alone (with a tetrahedral grid; no bpy needed).
PROCEDURAL = ("trunk", "twist", "bend", "grow")

DESCRIPTIONS = {
    "trunk": "a tapered trunk that curls by 270 degrees towards its tip (paper Figs. 1-3)",
    "twist": "a square rod twisted by 180 degrees about its axis (paper Fig. 4)",
    "bend": "a square bar bent by 90 degrees into a quarter circle",
    "grow": "a tapered sprout that grows 2.5x longer and 1.5x thicker, more at the tip",
    "suzanne": "Blender's Suzanne posed with a 3x3x3 lattice (nod, turn, squash), applied",
}


@dataclass
class Pair:
    """A consistent source/target pair, in Blender axes (Z up).

    source, target : (n, 3) float64 surface vertices, same order;
    faces : (f, 3) int64 triangles, or a list of index tuples (Suzanne);
    rest, goal : (N, 3) float64 tetrahedral-mesh vertices or None;
    tets : (m, 4) int64 positively oriented in ``rest``, or None;
    surface_index : (n,) int64, ``source == rest[surface_index]``, or None;
    axis_param : (N,) float64 arc-length parameter in [0, 1] along the body
        (0 = base), or None. The demo uses it to find the tip tetrahedron.
    base_anchors : (3,) int64 surface vertex indices A, B, C on the body's fixed
        end (see :func:`base_anchors`), or None.
    """

    name: str
    source: np.ndarray
    target: np.ndarray
    faces: object
    rest: np.ndarray = None
    goal: np.ndarray = None
    tets: np.ndarray = None
    surface_index: np.ndarray = None
    axis_param: np.ndarray = None
    base_anchors: np.ndarray = None


# --------------------------------------------------------------------------
# Structured tetrahedral grids of tube-like bodies
# --------------------------------------------------------------------------

def tube_grid(n_along, n_cross):
    """Parameter grid of a tube: vertices and Kuhn tetrahedra (``core.meshes.box_tets``).

    Returns P : (N, 3) with ``P[:, 0] = s`` in [0, 1] along the axis and
    ``P[:, 1:] = (u, v)`` in [-1, 1]^2 across; tets : (m, 4) int64 (not yet
    oriented). N = (n_along+1)(n_cross+1)^2, m = 6 n_along n_cross^2.
    """
    P, tets = box_tets((n_along, n_cross, n_cross), (1.0, 2.0, 2.0))
    return P - [0.0, 1.0, 1.0], tets


def square_to_disk(u, v):
    """Map the square [-1, 1]^2 onto the unit disk along rays (concentric).

    Keeps the square's rings as circles, so the grid stays regular and no
    element degenerates (unlike the smooth elliptical map, singular at corners).
    """
    m = np.maximum(np.abs(u), np.abs(v))
    r = np.hypot(u, v)
    f = np.divide(m, r, out=np.ones_like(r), where=r > 0)
    return u * f, v * f


def _planar_curve(theta, length, n=4001):
    """Arc-length parametrised planar curve in the x-z plane.

    theta : callable s -> tangent angle (s in [0, 1], arc length s*length);
    tangent = (sin th, 0, -cos th), i.e. starting downwards (-z) and turning
    towards +x. Returns callables c(s) (k, 3) and normal(s) (k, 3) where
    normal = d tangent / d theta = (cos th, 0, sin th).
    """
    ss = np.linspace(0.0, 1.0, n)
    th = theta(ss)
    tx, tz = np.sin(th), -np.cos(th)
    ds = length / (n - 1)
    cx = np.concatenate([[0.0], np.cumsum(0.5 * (tx[1:] + tx[:-1]) * ds)])
    cz = np.concatenate([[0.0], np.cumsum(0.5 * (tz[1:] + tz[:-1]) * ds)])

    def c(s):
        return np.stack([np.interp(s, ss, cx), np.zeros_like(s), np.interp(s, ss, cz)], 1)

    def normal(s):
        t = theta(s)
        return np.stack([np.cos(t), np.zeros_like(s), np.sin(t)], 1)

    return c, normal


def _bent_tube(s, x, y, length, theta):
    """Place cross-section offsets (x, y) along the curve of tangent angle theta."""
    c, normal = _planar_curve(theta, length)
    return c(s) + x[:, None] * normal(s) + y[:, None] * np.array([0.0, 1.0, 0.0])


def _straight_tube(s, x, y, length):
    return np.stack([x, y, -s * length], axis=1)


def _tube_pair(name, n_along, n_cross, rest_map, goal_map):
    """Tet grid + boundary surface of a tube, mapped to rest and goal shapes."""
    P, tets = tube_grid(n_along, n_cross)
    rest = rest_map(P)
    goal = goal_map(P)
    tets = orient_tets(rest, tets)
    faces_full = boundary_faces(tets)
    surface_index = np.unique(faces_full)
    remap = np.full(len(P), -1, dtype=np.int64)
    remap[surface_index] = np.arange(len(surface_index))
    pair = Pair(name=name, source=rest[surface_index], target=goal[surface_index],
                faces=remap[faces_full], rest=rest, goal=goal, tets=tets,
                surface_index=surface_index, axis_param=P[:, 0].copy())
    pair.base_anchors = base_anchors(pair)
    return pair


def base_anchors(pair):
    """Reference points A, B, C on the fixed end (s = 0) of a tube pair.

    A is the cap vertex nearest the cap's centre, B the cap vertex farthest from
    A, C the cap vertex farthest from the line AB (lowest index on ties). The
    base is where the body is attached (a trunk to its head), so with these
    points the morph keeps the base still, as an animator would.
    Returns (3,) int64 surface vertex indices.
    """
    cap = np.flatnonzero(pair.axis_param[pair.surface_index] == 0.0)
    P = pair.source[cap]
    a = int(np.argmin(np.linalg.norm(P - P.mean(0), axis=1)))
    b = int(np.argmax(np.linalg.norm(P - P[a], axis=1)))
    c = int(np.argmax(np.linalg.norm(np.cross(P[b] - P[a], P - P[a]), axis=1)))
    return cap[[a, b, c]].astype(np.int64)


# Trunk: tapered round tube hanging down from z = 0, curling in the x-z plane.
TRUNK_LENGTH = 4.0
TRUNK_RADII = (0.5, 0.15)  # base, tip
TRUNK_CURL = 1.5 * math.pi  # tangent angle at the tip; theta(s) = CURL * s^2


def build_trunk(n_along=40, n_cross=6):
    """The default pair: a tapered trunk whose tip curls up (like Figs. 1-3)."""
    r0, r1 = TRUNK_RADII

    def section(P):
        x, y = square_to_disk(P[:, 1], P[:, 2])
        r = r0 + (r1 - r0) * P[:, 0]
        return x * r, y * r

    def rest(P):
        return _straight_tube(P[:, 0], *section(P), TRUNK_LENGTH)

    def goal(P):
        return _bent_tube(P[:, 0], *section(P), TRUNK_LENGTH, lambda s: TRUNK_CURL * s**2)

    return _tube_pair("trunk", n_along, n_cross, rest, goal)


# Twist: square rod along x, twisted by 180 degrees about the x axis.
TWIST_LENGTH = 4.0
TWIST_WIDTH = 0.6
TWIST_ANGLE = math.pi


def build_twist(n_along=32, n_cross=4):
    """A square rod twisted by 180 degrees (the paper's Fig. 4)."""
    h = TWIST_WIDTH / 2

    def rest(P):
        return np.stack([(P[:, 0] - 0.5) * TWIST_LENGTH, P[:, 1] * h, P[:, 2] * h], 1)

    def goal(P):
        return twist(rest(P), TWIST_ANGLE, axis=0)   # about the rod's axis, 0 at x = -L/2

    return _tube_pair("twist", n_along, n_cross, rest, goal)


# Bend: square bar hanging down, bent by 90 degrees with constant curvature.
BEND_LENGTH = 4.0
BEND_WIDTH = 0.5


def build_bend(n_along=32, n_cross=4):
    """A square bar bent by 90 degrees into a quarter circle."""
    h = BEND_WIDTH / 2

    def rest(P):
        return _straight_tube(P[:, 0], P[:, 1] * h, P[:, 2] * h, BEND_LENGTH)

    def goal(P):
        return _bent_tube(P[:, 0], P[:, 1] * h, P[:, 2] * h, BEND_LENGTH,
                          lambda s: 0.5 * math.pi * s)

    return _tube_pair("bend", n_along, n_cross, rest, goal)


# Grow: a short tapered sprout that grows, more towards its tip.
GROW_LENGTH = 1.6
GROW_RADII = (0.4, 0.2)


def build_grow(n_along=16, n_cross=6):
    """A sprout that grows 2.5x longer and 1.5x thicker (growth rising to the tip).

    Axial stretch rises linearly from 1.5 at the base to 3.5 at the tip
    (mean 2.5); the radius scales from 1.3 at the base to 1.7 at the tip.
    """
    r0, r1 = GROW_RADII

    def section(P, grow):
        x, y = square_to_disk(P[:, 1], P[:, 2])
        s = P[:, 0]
        r = (r0 + (r1 - r0) * s) * (1.0 + grow * (0.3 + 0.4 * s))
        return x * r, y * r

    def rest(P):
        return _straight_tube(P[:, 0], *section(P, 0.0), GROW_LENGTH)

    def goal(P):
        s = P[:, 0]
        z = -GROW_LENGTH * (1.5 * s + s**2)  # d z / d s rises from 1.5 to 3.5
        x, y = section(P, 1.0)
        return np.stack([x, y, z], axis=1)

    return _tube_pair("grow", n_along, n_cross, rest, goal)


# --------------------------------------------------------------------------
# Suzanne (needs bpy)
# --------------------------------------------------------------------------

def _lattice_pose(P):
    """Deformed positions of lattice points P : (n, 3) given in lattice space [-1, 1]^3.

    The top layer (z = 1) nods forward by 35 degrees and turns by 35 degrees,
    the middle layer follows half way; the bottom (chin) widens by 25 %.
    """
    k = (P[:, 2] + 1.0) / 2.0  # 0 bottom, 0.5 middle, 1 top
    nod = np.radians(35.0) * k
    turn = np.radians(35.0) * k
    x, y, z = P.T
    x, y = np.cos(turn) * x - np.sin(turn) * y, np.sin(turn) * x + np.cos(turn) * y
    y, z = np.cos(nod) * y - np.sin(nod) * z, np.sin(nod) * y + np.cos(nod) * z  # top to -y
    x = x * (1.0 + 0.25 * (1.0 - k) ** 2)
    return np.stack([x, y, z], axis=1)


def build_suzanne():
    """Suzanne (Blender's monkey primitive) and a lattice-posed copy, applied.

    Needs bpy. The scene is reset to factory settings first.
    """
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_monkey_add(size=2.0, location=(0.0, 0.0, 0.0))
    src = bpy.context.active_object
    me = src.data
    n = len(me.vertices)
    source = np.empty(n * 3)
    me.vertices.foreach_get("co", source)
    source = source.reshape(n, 3)
    faces = [tuple(p.vertices) for p in me.polygons]

    lo, hi = source.min(0), source.max(0)
    lat_data = bpy.data.lattices.new("Pose")
    lat_data.points_u = lat_data.points_v = lat_data.points_w = 3
    lat_data.interpolation_type_u = lat_data.interpolation_type_v = 'KEY_BSPLINE'
    lat_data.interpolation_type_w = 'KEY_BSPLINE'
    lat = bpy.data.objects.new("Pose", lat_data)
    bpy.context.scene.collection.objects.link(lat)
    lat.location = (lo + hi) / 2
    lat.scale = (hi - lo) / 2 * 1.05  # lattice points span [-1, 1]^3
    rest = np.array([p.co for p in lat_data.points])
    posed = _lattice_pose(rest)
    for p, co in zip(lat_data.points, posed):
        p.co_deform = co.tolist()
    mod = src.modifiers.new("Pose", 'LATTICE')
    mod.object = lat
    dg = bpy.context.evaluated_depsgraph_get()
    ev = src.evaluated_get(dg)
    m2 = ev.to_mesh()
    if len(m2.vertices) != n:
        raise RuntimeError("lattice changed the vertex count")
    target = np.empty(n * 3)
    m2.vertices.foreach_get("co", target)
    ev.to_mesh_clear()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return Pair(name="suzanne", source=source, target=target.reshape(n, 3), faces=faces)


BUILDERS = {
    "trunk": build_trunk,
    "twist": build_twist,
    "bend": build_bend,
    "grow": build_grow,
    "suzanne": build_suzanne,
}


def build_pair(name, **kwargs):
    """Build pair ``name`` (one of :data:`PAIRS`); kwargs go to its builder."""
    if name not in BUILDERS:
        raise ValueError(f"unknown pair {name!r}; choose one of {', '.join(PAIRS)}")
    return BUILDERS[name](**kwargs)


# --------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------

def write_pair(pair, out_dir):
    """Write ``out_dir/<name>/source.obj`` and ``target.obj``; return the paths."""
    d = Path(out_dir) / pair.name
    d.mkdir(parents=True, exist_ok=True)
    paths = []
    for which, pts in (("source", pair.source), ("target", pair.target)):
        path = d / f"{which}.obj"
        path.write_text(obj_text(pts, pair.faces, f"{pair.name}_{which}"))
        paths.append(path)
    return paths


def write_blend(pairs, path):
    """A .blend with each pair's source and target side by side (needs bpy)."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    x = 0.0
    for pair in pairs:
        coll = bpy.data.collections.new(pair.name)
        scene.collection.children.link(coll)
        width = np.ptp(np.vstack([pair.source, pair.target])[:, 0]) + 1.0
        for k, (which, pts) in enumerate((("source", pair.source), ("target", pair.target))):
            me = bpy.data.meshes.new(f"{pair.name}_{which}")
            me.from_pydata(pts.tolist(), [], [list(f) for f in pair.faces])
            me.update()
            ob = bpy.data.objects.new(f"{pair.name}_{which}", me)
            ob.location = (x + k * width, 0.0, 0.0)
            coll.objects.link(ob)
        x += 2 * width + 1.0
    bpy.ops.wm.save_as_mainfile(filepath=str(path), compress=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ASSETS), help="output folder (default: assets/)")
    ap.add_argument("--pairs", nargs="*", default=list(PAIRS), choices=PAIRS)
    ap.add_argument("--blend", action="store_true", help="also write <out>/pairs.blend")
    args = ap.parse_args(argv)
    pairs = []
    for name in args.pairs:
        pair = build_pair(name)
        pairs.append(pair)
        for path in write_pair(pair, args.out):
            print(f"{path}  ({len(pair.source)} vertices, {len(pair.faces)} faces,"
                  f" {path.stat().st_size // 1024} KB)")
    if args.blend:
        path = Path(args.out) / "pairs.blend"
        write_blend(pairs, path)
        print(f"{path}  ({path.stat().st_size // 1024} KB)")


if __name__ == "__main__":
    main()
