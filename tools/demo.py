"""One-command demo: bake a bundled pair, render both methods, plot the strain curves.

Usage (headless, with the bpy module; ``make demo`` runs this)::

    .venv/bin/python tools/demo.py [--pair trunk] [--out out] [--size 1600]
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

The measures are in ``demo_metrics.py`` (numpy and the core only), the plot,
the Blender scene and the render in ``demo_render.py``; this module runs the
steps and is the command line.
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
for _p in (REPO, REPO / "tools"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

import make_assets  # noqa: E402  (tools/make_assets.py)
from demo_metrics import linear_blend, strain_curve_data, surface_volume_deviation  # noqa: E402
from demo_render import bake_pair, evaluated_points, plot_strain_curves, register_addon, render_rows  # noqa: E402,E501

#: The times shown in demo.png (columns).
SHOW_TIMES = (0.0, 0.25, 0.5, 0.75, 1.0)
#: Strain interpolation per pair (paper 5.5: length-preserving for large size changes).
INTERPOLATION = {"grow": "length"}



def _log(line):
    print(line, flush=True)


def run(pair="trunk", out="out", size=1600, frames=21, solver_resolution=None,
        plot_frames=21, assets=None, grid=None, anchors="base", interpolation=None, log=_log):
    """Run the whole demo; returns a dict with the file paths, timings and numbers.

    size : width of demo.png in pixels; solver_resolution : the bake's resolution
    (tet edge = diagonal / resolution; None: the add-on's default);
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
        return _run(pair, out, size, frames, solver_resolution, plot_frames, assets,
                    grid, anchors, interpolation or INTERPOLATION.get(pair, "linear"), log)
    finally:
        if registered:
            import strain_morph
            strain_morph.unregister()


def _run(pair, out, size, frames, solver_resolution, plot_frames, assets, grid, anchors,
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
    render_rows(rows, faces, times, png, width=size, pair=pair)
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
    ap.add_argument("--size", type=int, default=1600, help="demo.png width in pixels")
    ap.add_argument("--frames", type=int, default=21, help="baked frames (4k + 1)")
    ap.add_argument("--solver-resolution", type=int, default=None,
                    help="the bake's resolution: tet edge = diagonal / resolution (default: the add-on's)")
    ap.add_argument("--plot-frames", type=int, default=21, help="frames of the strain plot")
    ap.add_argument("--anchors", choices=("base", "auto"), default="base",
                    help="A, B, C on the fixed end of the body (base) or the add-on's choice")
    ap.add_argument("--interpolation", choices=("linear", "length"), default=None,
                    help="strain interpolation (default: length for 'grow', else linear)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    run(args.pair, args.out, args.size, args.frames, args.solver_resolution,
        args.plot_frames, anchors=args.anchors, interpolation=args.interpolation)
    print(f"[demo] done in {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
