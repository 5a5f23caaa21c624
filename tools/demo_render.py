"""The demo's pictures: the strain-time plot (matplotlib) and the two rows of demo.png (bpy).

Also the Blender side of the demo: a mesh object from arrays, the bake through
the add-on's operator, the evaluated vertices of a baked frame.
"""

from pathlib import Path

import numpy as np

from demo_metrics import COMPONENTS

#: Colours (RGBA) of the two rows.
ROW_COLORS = {"linear blend": (0.85, 0.45, 0.35, 1.0), "strain field": (0.35, 0.6, 0.85, 1.0)}
#: A view rotation per pair (degrees about z, then y, then x) so the deformation
#: reads well from the front (the camera looks along +y).
VIEWS = {"trunk": (-25.0, 0.0, 8.0), "twist": (-15.0, 0.0, -25.0), "bend": (-25.0, 0.0, 8.0),
         "grow": (-25.0, 0.0, 8.0), "suzanne": (20.0, 0.0, 5.0)}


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
