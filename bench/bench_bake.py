"""Bake 80 solved frames of a 50,000-vertex mesh: time and peak extra memory of the writer.

Run: .venv/bin/python bench/bench_bake.py [--frames 80] [--cuts 91] [--space WORLD]
Only the Blender side is measured (reading the meshes, writing keys, drivers and the
slider's keyframes, re-baking over a previous bake); the frames are made up, not
solved. The frames arrive as the solver gives them, (k, n, 3) float64; the writer
converts (and in World space transforms) them one frame at a time, so its own peak
is a few frames, not a float64 or float32 copy of all of them. The memory lines:

- frames from the solver: the float64 input (held by the caller, not counted);
- shape keys written: what Blender itself holds for the keys (k * n * 3 float32);
- writer's Python peak: the largest amount numpy/Python allocated during the write
  (tracemalloc), beyond what was allocated before it;
- process peak growth: the growth of the resident set's high-water mark during the
  write (Linux; Blender's key data included), when the kernel allows resetting it.

With --solve K the real solver also runs as the UI would run it (a worker thread
polled every 10 ms) on the same mesh bent by 90 degrees, K frames, without a
cached tet mesh, and the longest gap between two polls is printed (the UI
must never freeze for more than about 0.1 s).

With --camel K the same polled solve runs on the camel pair 01 -> 05 from
../shared/data (21,887 vertices; skipped when absent), using the tet-mesh cache,
and the result is baked.
"""

import argparse
import time
import tracemalloc

import bpy  # noqa: I001  (bpy first: it makes bmesh importable)
import bmesh
import numpy as np

import strain_morph
from strain_morph.blender import bake, job
from strain_morph.core.pipeline import MorphResult

MB = 1024.0 * 1024.0


def _status_kb(field):
    """A ``VmRSS``/``VmHWM`` line of /proc/self/status in kB, or None off Linux."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _reset_peak_rss():
    """Give freed heap back to the system, then reset the resident set's high-water mark
    (Linux 4.0+); False when not allowed."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        return False
    return True


def measured(write):
    """Run ``write()``; returns (seconds, Python peak bytes, process peak growth bytes or None)."""
    rss_reset = _reset_peak_rss()
    rss0 = _status_kb("VmRSS")
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    t0 = time.perf_counter()
    write()
    seconds = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1] - base
    tracemalloc.stop()
    hwm = _status_kb("VmHWM")
    growth = (hwm - rss0) * 1024 if rss_reset and hwm is not None and rss0 is not None else None
    return seconds, peak, growth


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=80)
    ap.add_argument("--cuts", type=int, default=91,
                    help="subdivisions per cube edge (91: 50,786 vertices)")
    ap.add_argument("--space", choices=("LOCAL", "WORLD"), default="WORLD",
                    help="WORLD also transforms every frame back to the object's coordinates")
    ap.add_argument("--solve", type=int, default=0, metavar="K",
                    help="also solve K frames with the real engine in a polled worker thread")
    ap.add_argument("--camel", type=int, default=0, metavar="K",
                    help="also morph the camel pair (../shared/data) in K frames, polled")
    args = ap.parse_args()

    strain_morph.register()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bm = bmesh.new()
    bmesh.ops.create_cube(bm, size=2.0)
    bmesh.ops.subdivide_edges(bm, edges=bm.edges[:], cuts=args.cuts, use_grid_fill=True)
    mesh = bpy.data.meshes.new("Big")
    bm.to_mesh(mesh)
    bm.free()
    src = bpy.data.objects.new("Big", mesh)
    tgt = bpy.data.objects.new("Big.target", mesh.copy())
    for o in (src, tgt):
        bpy.context.scene.collection.objects.link(o)
    src.location = (0.5, -1.0, 0.25)
    src.rotation_euler = (0.2, 0.0, 0.7)
    co = job.vertex_positions(tgt.data)
    co[:, 2] *= 1.5                                          # the target: stretched along z
    tgt.data.vertices.foreach_set("co", co.astype(np.float32).ravel())
    tgt.data.update()
    bpy.context.view_layer.update()
    n = len(mesh.vertices)

    t0 = time.perf_counter()
    inputs = job.gather(src, tgt, frames=args.frames, frame_start=1, anchors=None,
                        interpolation="LINEAR", rigid="SLERP", space=args.space, resolution=0)
    t_gather = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    t = inputs.times[:, None, None]
    frames = (1 - t) * inputs.source + t * inputs.target
    frames += rng.normal(scale=0.01, size=frames.shape)
    result = MorphResult(times=inputs.times, frames=frames, stats=[], warnings=[])

    t0 = time.perf_counter()
    for _ in range(10):
        job.pair_problem(src, tgt)
    t_check = (time.perf_counter() - t0) / 10
    t_bake, py_bake, rss_bake = measured(lambda: bake.write_bake(src, inputs, result))
    t_rebake, py_rebake, rss_rebake = measured(lambda: bake.write_bake(src, inputs, result))
    t0 = time.perf_counter()
    bpy.context.scene.frame_set(args.frames // 2)
    bpy.context.evaluated_depsgraph_get()
    t_eval = time.perf_counter() - t0
    t0 = time.perf_counter()
    bake.remove_bake(src, inputs.name)
    t_remove = time.perf_counter() - t0
    left = len(src.data.shape_keys.key_blocks)
    assert left == 1 and not bake.bakes(src), f"{left} keys left after removing the bake"

    def rss(v):
        return "n/a (peak reset not allowed)" if v is None else f"{v / MB:7.1f} MB"

    keys_bytes = args.frames * n * 3 * 4
    print(f"mesh: {n} vertices, {len(mesh.polygons)} faces; {args.frames} frames, "
          f"{args.space.lower()} space")
    print(f"gather (copy out + checks):   {t_gather:7.3f} s")
    print(f"consistency check (per panel redraw): {1000 * t_check:5.1f} ms")
    print(f"bake (keys, drivers, slider): {t_bake:7.3f} s")
    print(f"re-bake (replace previous):   {t_rebake:7.3f} s")
    print(f"evaluate one frame:           {t_eval:7.3f} s")
    print(f"remove the bake:              {t_remove:7.3f} s")
    print(f"frames from the solver (float64, not counted): {frames.nbytes / MB:7.1f} MB")
    print(f"shape keys written (float32, held by Blender): {keys_bytes / MB:7.1f} MB")
    print(f"writer's Python peak, bake / re-bake:         {py_bake / MB:7.1f} MB / "
          f"{py_rebake / MB:.1f} MB  (one frame: {n * 3 * 8 / MB:.1f} MB float64)")
    print(f"process peak growth, bake:                    {rss(rss_bake)}")
    print(f"process peak growth, re-bake:                 {rss(rss_rebake)}  "
          "(old and new keys coexist until the new bake is complete)")
    if args.solve:
        solve(src, tgt, args.solve)
    if args.camel:
        camel(args.camel)
    strain_morph.unregister()


def polled(src, tgt, frames):
    """Run the job as the modal timer would; returns (job, seconds, longest gap, its message)."""
    inputs = job.gather(src, tgt, frames=frames, frame_start=1, anchors=None,
                        interpolation="LINEAR", rigid="SLERP", space="LOCAL", resolution=0)
    t0 = last = time.monotonic()
    longest, where = 0.0, ""
    j = job.start(inputs)
    while j.poll() == job.RUNNING:
        time.sleep(0.01)
        now = time.monotonic()
        if now - last > longest:
            longest, where = now - last, j.message
        last = now
    return j, time.monotonic() - t0, longest, where


def camel(frames):
    from pathlib import Path

    from strain_morph.io import read_mesh

    data = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "camel"
    if not (data / "camel-01.off").exists():
        print(f"camel: skipped ({data} not found)")
        return
    objs = []
    for name in ("camel-01", "camel-05"):
        points, faces = read_mesh(data / f"{name}.off")[:2]
        mesh = bpy.data.meshes.new(name)
        mesh.from_pydata(np.asarray(points).tolist(), [], np.asarray(faces).tolist())
        obj = bpy.data.objects.new(name, mesh)
        bpy.context.scene.collection.objects.link(obj)
        objs.append(obj)
    j, total, longest, where = polled(objs[0], objs[1], frames)
    t0 = time.perf_counter()
    _, keys = job.finish(j, lambda kind, msg: None)
    t_bake = time.perf_counter() - t0
    print(f"camel 01 -> 05 ({len(objs[0].data.vertices)} vertices), {frames} frames in a worker: "
          f"{total:.1f} s, state {j.state}" + (f" ({j.error})" if j.error else ""))
    print(f"  bake {len(keys)} keys: {t_bake:.2f} s; longest gap between polls {longest:.3f} s "
          f"(during: {where})")


def solve(src, tgt, frames):
    import math
    import os
    import tempfile

    co = job.vertex_positions(src.data)
    z0, z1 = co[:, 2].min(), co[:, 2].max()
    theta = (co[:, 2] - z0) / (z1 - z0) * math.pi / 2           # bend by 90 degrees about y
    radius = (z1 - z0) / (math.pi / 2)
    r = radius - co[:, 0]
    bent = co.copy()
    bent[:, 0] = radius - r * np.cos(theta)
    bent[:, 2] = z0 + r * np.sin(theta)
    tgt.data.vertices.foreach_set("co", bent.astype(np.float32).ravel())
    tgt.data.update()
    previous = os.environ.get("STRAIN_MORPH_CACHE")
    with tempfile.TemporaryDirectory() as cache:
        os.environ["STRAIN_MORPH_CACHE"] = cache                  # tetrahedralize afresh
        j, total, longest, where = polled(src, tgt, frames)
        job.forget(j)
    if previous is None:
        del os.environ["STRAIN_MORPH_CACHE"]
    else:
        os.environ["STRAIN_MORPH_CACHE"] = previous
    print(f"solve {frames} frames in a worker: {total:7.1f} s, state {j.state}"
          + (f" ({j.error})" if j.error else ""))
    print(f"longest gap between polls:    {longest:7.3f} s   (during: {where})")


if __name__ == "__main__":
    main()
