"""One-command demo: bake a bundled pair, render both methods, plot the strain curves.

Usage (headless, with the bpy module; ``make demo`` runs this)::

    .venv/bin/python tools/demo.py [--pair trunk] [--out out] [--resolution 1600]
                                   [--frames 21] [--solver-resolution N]

Steps:

1. loads ``assets/<pair>/source.obj`` and ``target.obj``, lets the add-on pick
   the reference points A, B, C automatically, runs
   ``bpy.ops.strain_morph.bake(...)`` and saves ``out/demo.blend`` with the
   baked shape keys on the timeline (open it in Blender and press play);
2. renders ``out/demo.png`` with Workbench: plain linear blending (what shape
   keys do) above strain-field morphing, at t = 0, 0.25, 0.5, 0.75, 1;
3. plots ``out/strain_curves.png`` like the paper's Fig. 3: the six strain
   components of a tetrahedron near the tip over time, for both methods (from
   ``core.morph_tets`` on the pair's own tetrahedral grid), and prints the
   volume deviation of both methods;
4. prints where the files are and how long each step took.

Only this script needs bpy and matplotlib; the functions that compute data
(:func:`strain_curve_data`, :func:`volume_deviation`, :func:`linear_blend`)
use numpy and the core only, so tests can check them directly.
"""

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
for _p in (REPO, REPO / "tools"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

import make_assets  # noqa: E402  (tools/make_assets.py)
from strain_morph import core  # noqa: E402
from strain_morph.core.strain import signed_volumes  # noqa: E402

#: The times shown in demo.png (columns).
SHOW_TIMES = (0.0, 0.25, 0.5, 0.75, 1.0)
#: Strain component names in the core's order (paper eq. 1).
COMPONENTS = ("ε_x", "ε_y", "ε_z", "γ_yz", "γ_zx", "γ_xy")
#: Strain interpolation per pair (paper 5.5: length-preserving for large size changes).
INTERPOLATION = {"grow": "length"}
#: Colours (RGBA) of the two rows.
ROW_COLORS = {"linear blend": (0.85, 0.45, 0.35, 1.0), "strain field": (0.35, 0.6, 0.85, 1.0)}
#: A view rotation per pair (degrees about z, then y, then x) so the deformation
#: reads well from the front (the camera looks along +y).
VIEWS = {"trunk": (-25.0, 0.0, 8.0), "twist": (-15.0, 0.0, -25.0), "bend": (-25.0, 0.0, 8.0),
         "grow": (-25.0, 0.0, 8.0), "suzanne": (20.0, 0.0, 5.0)}


# --------------------------------------------------------------------------
# Data (numpy + core only)
# --------------------------------------------------------------------------

def linear_blend(source, target, times):
    """What shape keys do: ``(1 - t) source + t target``.

    source, target : (n, 3); times : (k,). Returns (k, n, 3).
    """
    t = np.asarray(times, dtype=float)[:, None, None]
    return (1.0 - t) * np.asarray(source, float)[None] + t * np.asarray(target, float)[None]


def volume_deviation(rest, tets, goal, frames, times):
    """How far the volumes of a morph stray from the straight path between the ends.

    rest, goal : (n, 3) tet-mesh vertices of source and target; tets : (m, 4);
    frames : (k, n, 3) the morph; times : (k,). The reference volume of each
    element at time t is ``(1 - t) v0 + t v1``. Returns a dict:
    ``total`` max over t of |V(t) / Vref(t) - 1| for the whole body,
    ``element`` max over t of the volume-weighted mean of |v(t) / vref(t) - 1|,
    ``worst`` the smallest v(t) / vref(t) of any element at any time
    (<= 0 means inverted elements).
    """
    v0 = signed_volumes(rest, tets)
    v1 = signed_volumes(goal, tets)
    total, element, worst = 0.0, 0.0, np.inf
    for t, X in zip(times, frames):
        ref = (1.0 - t) * v0 + t * v1
        v = signed_volumes(X, tets)
        total = max(total, abs(v.sum() / ref.sum() - 1.0))
        ratio = v / ref
        element = max(element, float(np.sum(np.abs(ratio - 1.0) * ref) / ref.sum()))
        worst = min(worst, float(ratio.min()))
    return {"total": float(total), "element": float(element), "worst": float(worst)}


def tip_tet(pair):
    """Index of a tetrahedron near the tip: in the last layer, closest to the axis.

    pair : a :class:`make_assets.Pair` with ``tets``, ``rest``, ``axis_param``.
    """
    s = pair.axis_param[pair.tets].mean(axis=1)
    last = np.flatnonzero(s >= s.max() - 1e-12)
    # distance of the centroid from the axis, measured in the rest shape's
    # cross-section: the axis is the line through the cross-section centres.
    c = pair.rest[pair.tets[last]].mean(axis=1)
    tip_layer = pair.rest[pair.axis_param >= s.max() - 1e-12]
    centre = tip_layer.mean(axis=0)
    return int(last[np.argmin(np.linalg.norm(c - centre, axis=1))])


def strain_curve_data(pair_name="trunk", n_frames=21, *, pair=None, interpolation="linear",
                      anchors="base", progress=None, **grid):
    """The data of the strain-time plot (paper Fig. 3) and the volume deviations.

    Morphs the pair's tetrahedral grid with ``core.morph_tets`` (strain field)
    and with linear blending, at ``n_frames`` evenly spaced times in [0, 1],
    and measures the Green strain of the tip tetrahedron in every frame.
    ``grid`` goes to the pair's builder (e.g. ``n_along=12, n_cross=2``).
    anchors : "base" (A, B, C on the fixed end, :func:`make_assets.base_anchors`)
    or "auto" (the engine's choice). Strain and volume do not depend on it.

    Returns a dict: ``times`` (k,), ``tet`` int, ``linear`` (k, 6) and
    ``strain`` (k, 6) strain of that tet (core order, see :data:`COMPONENTS`),
    ``volume`` {"linear": dict, "strain": dict} from :func:`volume_deviation`,
    ``solve_seconds`` float, ``warnings`` list of str, ``n_vertices``, ``n_tets``.
    """
    if pair is None:
        pair = make_assets.build_pair(pair_name, **grid)
    if pair.tets is None:
        raise ValueError(f"pair {pair.name!r} has no tetrahedral grid to plot strain on")
    times = np.linspace(0.0, 1.0, n_frames)
    t0 = time.perf_counter()
    tet_anchors = None
    if anchors == "base" and pair.base_anchors is not None:
        tet_anchors = tuple(int(i) for i in pair.surface_index[pair.base_anchors])
    result = core.morph_tets(pair.rest, pair.tets, pair.goal, times, anchors=tet_anchors,
                             interpolation=interpolation, progress=progress)
    solve = time.perf_counter() - t0
    lin = linear_blend(pair.rest, pair.goal, times)
    k = tip_tet(pair)
    one = pair.tets[k:k + 1]

    def curve(frames):
        return np.array([core.green_strain(pair.rest, one, X)[0] for X in frames])

    return {
        "pair": pair.name,
        "times": times,
        "tet": k,
        "linear": curve(lin),
        "strain": curve(result.frames),
        "volume": {"linear": volume_deviation(pair.rest, pair.tets, pair.goal, lin, times),
                   "strain": volume_deviation(pair.rest, pair.tets, pair.goal,
                                              result.frames, times)},
        "solve_seconds": solve,
        "warnings": list(result.warnings),
        "n_vertices": len(pair.rest),
        "n_tets": len(pair.tets),
    }


def reversal(curve):
    """How far each column of ``curve`` (k, c) moves against its overall direction.

    Half of (total variation - |end - start|): 0 for a monotone curve, and for a
    curve that dips by d and comes back, d. Returns (c,) float.
    """
    c = np.asarray(curve, dtype=float)
    tv = np.abs(np.diff(c, axis=0)).sum(axis=0)
    return 0.5 * (tv - np.abs(c[-1] - c[0]))


def is_monotone(curve, tol):
    """True if no column of ``curve`` (k, c) reverses by more than ``tol`` (see reversal)."""
    return bool(np.all(reversal(curve) <= tol))


# --------------------------------------------------------------------------
# Plot (matplotlib)
# --------------------------------------------------------------------------

def save_png(fig, path, colors=256, **kwargs):
    """Save a matplotlib figure as a palette PNG (about 3x smaller than RGB, for docs/)."""
    import io

    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, format="png", **kwargs)
    buf.seek(0)
    with Image.open(buf) as im:
        im.convert("RGB").quantize(colors=colors).save(path, optimize=True)


def plot_strain_curves(data, path):
    """Write the two-panel strain-time plot of ``data`` (from strain_curve_data)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6), dpi=100, sharey=True)
    styles = ["-", "--", ":", "-.", (0, (5, 1)), (0, (1, 1))]
    for ax, key, title in zip(axes, ("linear", "strain"),
                              ("linear blending (shape keys)", "strain field interpolation")):
        for c in range(6):
            ax.plot(data["times"], data[key][:, c], linestyle=styles[c], lw=1.8,
                    label=COMPONENTS[c])
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.set_title(title, fontsize=11)
        ax.set_xlabel("time t")
        ax.set_xlim(0, 1)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("Green strain")
    axes[1].legend(loc="best", fontsize=8, ncol=2)
    fig.suptitle(f"Strain of a tetrahedron near the tip ({data['pair']}), cf. paper Fig. 3",
                 fontsize=11)
    fig.tight_layout()
    save_png(fig, path)
    plt.close(fig)


# --------------------------------------------------------------------------
# Blender (bpy)
# --------------------------------------------------------------------------

def _bpy():
    import bpy
    return bpy


def _bake_registered():
    bpy = _bpy()
    try:
        bpy.ops.strain_morph.bake.get_rna_type()
    except (AttributeError, KeyError):
        return False
    return True


def register_addon():
    """Register the add-on from this checkout unless it is already; True if we did."""
    import strain_morph

    if _bake_registered():
        return False
    strain_morph.register()
    if not _bake_registered():
        raise RuntimeError("registering strain_morph did not add bpy.ops.strain_morph.bake")
    return True


def mesh_object(name, points, faces, collection=None, color=None):
    """A new mesh object from numpy data (vertex order kept)."""
    bpy = _bpy()
    me = bpy.data.meshes.new(name)
    me.from_pydata(np.asarray(points, float).tolist(), [], [list(f) for f in faces])
    me.update()
    smooth_with_sharp_edges(me)
    ob = bpy.data.objects.new(name, me)
    (collection or bpy.context.scene.collection).objects.link(ob)
    if color is not None:
        ob.color = color
    return ob


def smooth_with_sharp_edges(me, angle_deg=50.0):
    """Smooth shading, with edges sharper than ``angle_deg`` marked sharp (numpy, bulk)."""
    npoly, nloop, nedge = len(me.polygons), len(me.loops), len(me.edges)
    me.polygons.foreach_set("use_smooth", np.ones(npoly, dtype=bool))
    normals = np.empty(npoly * 3)
    me.polygons.foreach_get("normal", normals)
    normals = normals.reshape(-1, 3)
    loop_edge = np.empty(nloop, dtype=np.int32)
    me.loops.foreach_get("edge_index", loop_edge)
    totals = np.empty(npoly, dtype=np.int32)
    me.polygons.foreach_get("loop_total", totals)
    loop_poly = np.repeat(np.arange(npoly), totals)
    order = np.argsort(loop_edge, kind="stable")
    e, p = loop_edge[order], loop_poly[order]
    pair = np.flatnonzero(e[1:] == e[:-1])  # consecutive loops on the same edge
    cos = np.einsum("ij,ij->i", normals[p[pair]], normals[p[pair + 1]])
    sharp = np.zeros(nedge, dtype=bool)
    sharp[e[pair][cos < np.cos(np.radians(angle_deg))]] = True
    attr = me.attributes.get("sharp_edge") or me.attributes.new("sharp_edge", "BOOLEAN", "EDGE")
    attr.data.foreach_set("value", sharp)


def evaluated_points(ob, scene, frame):
    """World-independent (local) vertex positions of ``ob`` evaluated at ``frame``."""
    bpy = _bpy()
    scene.frame_set(frame)
    dg = bpy.context.evaluated_depsgraph_get()
    ev = ob.evaluated_get(dg)
    me = ev.to_mesh()
    co = np.empty(len(me.vertices) * 3)
    me.vertices.foreach_get("co", co)
    ev.to_mesh_clear()
    return co.reshape(-1, 3)


def bake_pair(source, target, faces, frames, out_blend, solver_resolution=None, name="trunk",
              anchors=None, interpolation="linear"):
    """Step 1: bake the strain-field morph onto a source object and save the .blend.

    anchors : (3,) surface vertex indices A, B, C, or None for the add-on's
    automatic choice.

    Returns (source_object, scene, list of the baked frame numbers).
    """
    bpy = _bpy()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    src = mesh_object("Source", source, faces, color=ROW_COLORS["strain field"])
    tgt = mesh_object("Target", target, faces, color=(0.6, 0.6, 0.6, 1.0))
    for ob in (src, tgt):
        ob.select_set(True)
    bpy.context.view_layer.objects.active = src
    kwargs = dict(source=src.name, target=tgt.name, frames=frames, frame_start=1,
                  interpolation=interpolation.upper())
    if solver_resolution is not None:
        kwargs["resolution"] = solver_resolution
    if anchors is not None:
        kwargs["anchors"] = tuple(int(a) for a in anchors)
    res = bpy.ops.strain_morph.bake(**kwargs)
    if "FINISHED" not in res:
        raise RuntimeError(f"bake operator returned {res}")
    # Target aside (local space morph: moving it does not change the bake).
    width = np.ptp(np.vstack([source, target])[:, 0])
    tgt.location.x = 1.5 * width + 1.0
    scene.frame_start, scene.frame_end = 1, frames
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.frame_set(1)
    Path(out_blend).unlink(missing_ok=True)  # else Blender keeps the old one as demo.blend1
    bpy.ops.wm.save_as_mainfile(filepath=str(out_blend), compress=True)
    return src, scene, list(range(1, frames + 1))


def _view_matrix(pair):
    az, ay, ax = np.radians(VIEWS.get(pair, (0.0, 0.0, 0.0)))
    rx = np.array([[1, 0, 0], [0, np.cos(ax), -np.sin(ax)], [0, np.sin(ax), np.cos(ax)]])
    ry = np.array([[np.cos(ay), 0, np.sin(ay)], [0, 1, 0], [-np.sin(ay), 0, np.cos(ay)]])
    rz = np.array([[np.cos(az), -np.sin(az), 0], [np.sin(az), np.cos(az), 0], [0, 0, 1]])
    return rx @ ry @ rz


def render_rows(rows, faces, times, path, width=1600, pair="trunk"):
    """Step 2: render a grid (rows x times) of meshes with Workbench and label it.

    rows : dict label -> (len(times), n, 3) vertex positions; faces : polygons.
    Renders one image of all meshes laid out on a grid (orthographic camera
    looking along +y), then adds the labels with matplotlib.
    """
    bpy = _bpy()
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    R = _view_matrix(pair)
    labels = list(rows)
    shown = {lab: np.asarray(rows[lab]) @ R.T for lab in labels}
    allp = np.concatenate([shown[lab].reshape(-1, 3) for lab in labels])
    lo, hi = allp.min(0), allp.max(0)
    centre = (lo + hi) / 2
    cw, ch = (hi[0] - lo[0]) * 1.12, (hi[2] - lo[2]) * 1.12
    ncol, nrow = len(times), len(labels)

    scene = bpy.data.scenes.new("DemoPreview")
    scene.render.engine = "BLENDER_WORKBENCH"
    shading = scene.display.shading
    shading.light = "STUDIO"
    shading.color_type = "OBJECT"
    shading.show_cavity = True
    shading.cavity_type = "WORLD"
    shading.show_shadows = False
    scene.display.render_aa = "8"
    scene.render.film_transparent = True
    W = int(width)
    H = max(8, int(round(W * nrow * ch / (ncol * cw))))
    scene.render.resolution_x, scene.render.resolution_y = W, H
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGBA"
    scene.view_settings.view_transform = "Standard"

    for r, lab in enumerate(labels):
        for c in range(ncol):
            offset = np.array([(c - (ncol - 1) / 2) * cw, 0.0, ((nrow - 1) / 2 - r) * ch])
            pts = shown[lab][c] - centre + offset
            mesh_object(f"{lab} t={times[c]:g}", pts, faces, collection=scene.collection,
                        color=ROW_COLORS.get(lab, (0.7, 0.7, 0.7, 1.0)))
    cam_data = bpy.data.cameras.new("DemoCamera")
    cam_data.type = "ORTHO"
    cam_data.ortho_scale = max(ncol * cw, nrow * ch)
    cam = bpy.data.objects.new("DemoCamera", cam_data)
    scene.collection.objects.link(cam)
    cam.location = (0.0, -100.0, 0.0)
    cam.rotation_euler = (np.pi / 2, 0.0, 0.0)
    cam_data.clip_end = 1000.0
    scene.camera = cam

    raw = Path(path).with_name(Path(path).stem + "_raw.png")
    scene.render.filepath = str(raw)
    bpy.ops.render.render(write_still=True, scene=scene.name)
    img = plt.imread(str(raw))
    raw.unlink()
    rgb = img[..., :3] * img[..., 3:4] + (1.0 - img[..., 3:4])  # over white

    dpi = 100
    fs = max(6.0, W / 90.0)
    ml, mt = 2.2 * fs * 5, 2.4 * fs  # margins in pixels: row labels, column labels
    fig = plt.figure(figsize=((W + ml) / dpi, (H + mt) / dpi), dpi=dpi)
    ax = fig.add_axes([ml / (W + ml), 0.0, W / (W + ml), H / (H + mt)])
    ax.imshow(rgb, interpolation="nearest")
    ax.set_axis_off()
    for c, t in enumerate(times):
        x = (ml + (c + 0.5) * W / ncol) / (W + ml)
        fig.text(x, 1.0 - 0.5 * mt / (H + mt), f"t = {t:g}", ha="center", va="center", fontsize=fs)
    for r, lab in enumerate(labels):
        y = (H - (r + 0.5) * H / nrow) / (H + mt)
        fig.text(0.5 * ml / (W + ml), y, lab.replace(" ", "\n"), ha="center", va="center",
                 fontsize=fs, color=ROW_COLORS.get(lab, (0, 0, 0, 1))[:3], weight="bold")
    save_png(fig, path, dpi=dpi, facecolor="white")
    plt.close(fig)
    bpy.data.scenes.remove(scene)


def enclosed_volume(points, faces):
    """Volume enclosed by a closed triangle mesh (divergence theorem).

    None unless ``faces`` are triangles forming a closed, consistently oriented
    surface (every directed edge once, its reverse once), e.g. for Suzanne.
    """
    if any(len(f) != 3 for f in faces):
        return None
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    if len(np.unique(E, axis=0)) != len(E) or set(map(tuple, E)) != set(map(tuple, E[:, ::-1])):
        return None
    P = np.asarray(points, float)
    return float(np.einsum("ij,ij->i", P[F[:, 0]], np.cross(P[F[:, 1]], P[F[:, 2]])).sum() / 6.0)


def surface_volume_deviation(frames, faces, times):
    """max over t of |V(t) / ((1-t) V0 + t V1) - 1| for closed triangle surfaces, else None."""
    vols = [enclosed_volume(X, faces) for X in frames]
    if vols[0] is None:
        return None
    v0, v1 = vols[0], vols[-1]
    return max(abs(v / ((1 - t) * v0 + t * v1) - 1.0) for v, t in zip(vols, times))


# --------------------------------------------------------------------------
# The demo
# --------------------------------------------------------------------------

def _log(line):
    print(line, flush=True)


def run(pair="trunk", out="out", resolution=1600, frames=21, solver_resolution=None,
        plot_frames=21, assets=None, grid=None, anchors="base", interpolation=None, log=_log):
    """Run the whole demo; returns a dict with the file paths, timings and numbers.

    frames : number of baked frames (4k + 1 so that t = 0.25, 0.5, 0.75 are
    frames); plot_frames : frames of the strain plot; grid : builder keyword
    arguments for the tet grid of the strain plot (coarser = faster).
    anchors : "base" puts A, B, C on the fixed end of the procedural pairs (the
    base of the trunk stays still, as in the paper's Figs. 1-2, where the head
    does not move); "auto" (and any pair without a fixed end, e.g. Suzanne)
    uses the add-on's automatic choice. interpolation : "linear" or "length"
    (None: :data:`INTERPOLATION` of the pair, "length" for the growing body,
    linear otherwise). The add-on is registered for the run (and unregistered after it, unless it
    was registered already).
    """
    registered = register_addon()
    try:
        return _run(pair, out, resolution, frames, solver_resolution, plot_frames, assets,
                    grid, anchors, interpolation or INTERPOLATION.get(pair, "linear"), log)
    finally:
        if registered:
            import strain_morph
            strain_morph.unregister()


def _run(pair, out, resolution, frames, solver_resolution, plot_frames, assets, grid, anchors,
         interpolation, log):
    if (frames - 1) % 4:
        raise ValueError("frames must be 4k + 1 (e.g. 5, 9, 21, 41) so t = 0.25 ... are frames")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    assets = Path(assets) if assets else make_assets.ASSETS
    d = assets / pair
    if not (d / "source.obj").exists():
        raise FileNotFoundError(f"{d}/source.obj not found; run tools/make_assets.py "
                                f"(pairs: {', '.join(make_assets.PAIRS)})")
    timings = {}
    source, faces = make_assets.read_obj(d / "source.obj")
    target, faces_t = make_assets.read_obj(d / "target.obj")
    if faces != faces_t or source.shape != target.shape:
        raise ValueError(f"{d}: source and target are not consistent meshes")
    log(f"[demo] pair {pair!r}: {len(source)} vertices, {len(faces)} faces")

    # The procedural pairs (tet grid for the plot, fixed end for A, B, C); Suzanne needs bpy.
    pair_obj = (make_assets.build_pair(pair, **(grid or {}))
                if pair in make_assets.PROCEDURAL else None)
    surface_anchors = None
    if anchors == "base":
        full = pair_obj if not grid else make_assets.build_pair(pair)
        if full is not None and full.base_anchors is not None:
            if not np.allclose(full.source, source, atol=1e-5):
                raise ValueError(f"{d}/source.obj differs from tools/make_assets.py's {pair!r};"
                                 " regenerate the assets")
            surface_anchors = full.base_anchors
    elif anchors != "auto":
        raise ValueError(f"anchors must be 'base' or 'auto', not {anchors!r}")
    log("[demo] reference points A, B, C: " + (
        f"vertices {', '.join(map(str, surface_anchors))} on the fixed end"
        if surface_anchors is not None else "the add-on's automatic choice"))

    # 1. bake
    t0 = time.perf_counter()
    blend = out / "demo.blend"
    src, scene, baked = bake_pair(source, target, faces, frames, blend,
                                  solver_resolution=solver_resolution, name=pair,
                                  anchors=surface_anchors, interpolation=interpolation)
    timings["bake"] = time.perf_counter() - t0
    log(f"[demo] 1. baked {frames} frames ({interpolation} strain interpolation), saved {blend} ({timings['bake']:.1f} s)")

    # 2. render
    t0 = time.perf_counter()
    times = np.array(SHOW_TIMES)
    idx = [int(round(t * (frames - 1))) for t in times]
    strain_frames = np.array([evaluated_points(src, scene, baked[i]) for i in idx])
    rows = {"linear blend": linear_blend(source, target, times), "strain field": strain_frames}
    png = out / "demo.png"
    render_rows(rows, faces, times, png, width=resolution, pair=pair)
    timings["render"] = time.perf_counter() - t0
    log(f"[demo] 2. rendered {png} ({timings['render']:.1f} s)")
    all_t = np.linspace(0, 1, frames)
    all_baked = np.array([evaluated_points(src, scene, f) for f in baked])
    surf = {"linear": surface_volume_deviation(linear_blend(source, target, all_t), faces, all_t),
            "strain": surface_volume_deviation(all_baked, faces, all_t)}
    if surf["linear"] is not None:
        log(f"[demo]    enclosed volume of the surface, max |V(t) / ((1-t) V0 + t V1) - 1|:"
            f" linear blend {100 * surf['linear']:.1f} %, strain field (bake)"
            f" {100 * surf['strain']:.1f} %")

    # 3. strain curves
    t0 = time.perf_counter()
    curves_png = out / "strain_curves.png"
    data = None
    if pair_obj is not None and pair_obj.tets is not None:
        data = strain_curve_data(pair, plot_frames, pair=pair_obj, anchors=anchors,
                                 interpolation=interpolation)
        plot_strain_curves(data, curves_png)
        timings["strain curves"] = time.perf_counter() - t0
        vl, vs = data["volume"]["linear"], data["volume"]["strain"]
        log(f"[demo] 3. plotted {curves_png} ({timings['strain curves']:.1f} s; morph_tets on"
            f" {data['n_vertices']} vertices / {data['n_tets']} tets, {plot_frames} frames,"
            f" {data['solve_seconds']:.1f} s)")
        log(f"[demo]    volume deviation from (1-t) v0 + t v1 (tet mesh)"
            f"  linear blend   strain field")
        log(f"[demo]    whole body, max over t                          {100 * vl['total']:9.2f} %  "
            f"{100 * vs['total']:9.2f} %")
        log(f"[demo]    per element, mean |dv|/v, max over t            {100 * vl['element']:9.2f} %  "
            f"{100 * vs['element']:9.2f} %")
        log(f"[demo]    smallest element volume ratio v / vref          {vl['worst']:9.3f}    {vs['worst']:9.3f}")
    else:
        log(f"[demo] 3. skipped: pair {pair!r} has no bundled tetrahedral grid for the strain plot")
        curves_png = None

    log("[demo] 4. files:")
    for f in (blend, png, curves_png):
        if f is not None:
            log(f"[demo]    {f.resolve()}")
    log("[demo]    times: " + ", ".join(f"{k} {v:.1f} s" for k, v in timings.items()))
    return {"blend": blend, "png": png, "curves": curves_png, "timings": timings,
            "data": data, "surface_volume": surf}


def main(argv=None):
    ap = argparse.ArgumentParser(description="Strain Morph demo (headless, needs bpy)")
    ap.add_argument("--pair", default=make_assets.DEFAULT_PAIR, choices=make_assets.PAIRS)
    ap.add_argument("--out", default="out")
    ap.add_argument("--resolution", type=int, default=1600, help="demo.png width in pixels")
    ap.add_argument("--frames", type=int, default=21, help="baked frames (4k + 1)")
    ap.add_argument("--solver-resolution", type=int, default=None,
                    help="rough vertex count of the solver mesh (bake operator resolution; default automatic)")
    ap.add_argument("--plot-frames", type=int, default=21, help="frames of the strain plot")
    ap.add_argument("--anchors", choices=("base", "auto"), default="base",
                    help="A, B, C on the fixed end of the body (base) or the add-on's choice")
    ap.add_argument("--interpolation", choices=("linear", "length"), default=None,
                    help="strain interpolation (default: length for 'grow', else linear)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    run(args.pair, args.out, args.resolution, args.frames, args.solver_resolution,
        args.plot_frames, anchors=args.anchors, interpolation=args.interpolation)
    print(f"[demo] done in {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
