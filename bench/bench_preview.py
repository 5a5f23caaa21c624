"""Speed of a preview morph on the camel pair, with an empty cache for every run.

camel-01 -> camel-05 (21,887 vertices), ``core.morph_surface`` at the preview's resolution
(``--resolutions``, default 20: the add-on previews a bake at 20 or below on the bake's own
volume mesh) with few frames and a looser stop rule, each run in a fresh temporary cache
directory (so the contacts, the volume mesh and the target fit are made every time), with the
lattice (``--mesher lattice``, the default) or fTetWild (``--mesher ftetwild``). Prints the total and the time of each stage
(contacts, tetrahedralize, embed, fit, solve, map_back) and the tet mesh size, so the
preview settings can be chosen by what dominates. Beside the wall time it prints the CPU
time (this process and the fTetWild child), which a busy shared machine inflates less, and
how far each preview frame is from a strict solve at the full resolution (``--reference``,
default 20; fraction of the bounding-box diagonal, largest over the vertices): a preview is
only useful while it shows the path the full bake will take.
``--prepared`` times the morph after ``core.prepare_surface`` of the same pair and resolution
(contacts, tet mesh and fit cached: what a Preview click costs once the work before the click
is done).
``--knobs`` times fTetWild alone (in this process, CPU seconds) on the reduced camel surface
at each resolution with looser envelopes and fewer optimisation passes than the engine uses,
the floor of any preview that tetrahedralizes.
``--responsiveness`` runs ``core.prepare_surface`` as the work before the click does (the tet
mesh in a thread at low priority, then the target fit in a thread at normal priority) while
the main thread sleeps 2 ms at a time, and prints the longest
time the main thread waited (what the Blender UI would feel), beside the same loop's longest
wait with no work running (what the machine's own load causes).
``--bake`` times ``api.bake(preview=True)`` in Blender (the bpy module) on the pair as two
objects, with an empty cache each run: a Preview from the Python API, reading the meshes and
writing the keys included.
``--copy-out`` times, in Blender (the bpy module), what the panel's work before the click
does on the main thread for the camel as a Blender mesh: the panel's cheap signature, and
the copy of the Basis and the triangles when the work starts.

Usage: python bench/bench_preview.py [--resolutions 20] [--frames 5] [--ftol 1e-6] [--grid-step 0.25]
       [--rotation-fits 0] [--repeat 2] [--pair camel] [--mesher lattice|ftetwild] [--in-process] [--prepared] [--copy-out]
       [--bake]
       [--reference 20] [--knobs] [--responsiveness]
"""

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from strain_morph import core  # noqa: E402
from bench_quality import read_pair  # noqa: E402
from bench_surface import PAIRS  # noqa: E402


def cpu_seconds():
    """CPU seconds used so far by this process (all threads) and by its finished children."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time(), children.ru_utime + children.ru_stime


def run(src, dst, faces, resolution, frames, ftol, in_process, prepared, grid_step=None,
        mesher="ftetwild", rotation_fits=0):
    """One preview-like morph in a fresh cache: (wall s, own CPU s, child CPU s, result)."""
    options = dict({"ftol": ftol} if ftol else {}, **({"grid_step": grid_step} if grid_step else {}))
    options = options or None
    with tempfile.TemporaryDirectory() as tmp:
        if prepared:
            core.prepare_surface(src, faces, target=dst, resolution=resolution, cache_dir=tmp,
                                 in_process=in_process, mesher=mesher)
        own0, child0 = cpu_seconds()
        t0 = time.perf_counter()
        r = core.morph_surface(src, dst, faces, np.linspace(0.0, 1.0, frames),
                               resolution=resolution, cache_dir=tmp, in_process=in_process,
                               solver_options=options, mesher=mesher,
                               rotation_fits=rotation_fits)
        wall = time.perf_counter() - t0
        own1, child1 = cpu_seconds()
        return wall, own1 - own0, child1 - child0, r


def ftetwild_knobs(src, faces, resolutions):
    """CPU seconds and tet mesh size of fTetWild on the engine's reduced surface, per setting."""
    import os

    import pytetwild
    from strain_morph.core import tetrahedralize as T
    from strain_morph.core.clustering import cluster_vertices

    diag = float(np.linalg.norm(src.max(0) - src.min(0)))
    rows = []
    old = os.getcwd()
    with tempfile.TemporaryDirectory() as tmp:
        os.chdir(tmp)               # fTetWild writes a debug file into its working directory
        try:
            for res in resolutions:
                p, f = cluster_vertices(src, faces, T._CLUSTER_FRACTION * diag / res)
                for eps in (T._ENVELOPE, 5e-3, 1e-2):
                    for stop, passes in ((T._STOP_ENERGY, T._NUM_OPT_ITER), (50.0, 5)):
                        c0 = time.process_time()
                        v, t = pytetwild.tetrahedralize(
                            p, f.astype(np.int32), edge_length_fac=1.0 / res, epsilon=eps,
                            simplify=False, stop_energy=stop, num_opt_iter=passes, quiet=True)
                        rows.append((res, len(f), eps, stop, passes, time.process_time() - c0,
                                     len(v), len(t)))
        finally:
            os.chdir(old)
    return rows


def _waits(done, seconds=None):
    """Sleep 2 ms at a time until ``done`` is set (or for ``seconds``): (longest gap, gaps over
    0.1 s, seconds)."""
    t0 = last = time.perf_counter()
    worst, slow = 0.0, 0
    while not done.is_set() and (seconds is None or last - t0 < seconds):
        time.sleep(0.002)
        now = time.perf_counter()
        worst, slow, last = max(worst, now - last), slow + (now - last > 0.1), now
    return worst, slow, last - t0


def responsiveness(src, dst, faces, resolution):
    """((longest main-thread gap s, gaps over 0.1 s, seconds) while the work before the click
    runs in a fresh cache, the same with no work for as long)."""
    import threading

    done = threading.Event()
    errors = []

    def work():
        with tempfile.TemporaryDirectory() as tmp:
            def tets():
                core.prepare_surface(src, faces, resolution=resolution, cache_dir=tmp,
                                     low_priority=True)

            try:
                lowered = threading.Thread(target=tets)
                lowered.start()
                lowered.join()
                core.prepare_surface(src, faces, target=dst, resolution=resolution,
                                     cache_dir=tmp)
            except Exception as e:  # reported with the figures
                errors.append(e)
        done.set()

    threading.Thread(target=work).start()
    busy = _waits(done)
    if errors:
        raise errors[0]
    return busy, _waits(threading.Event(), busy[2])


def copy_out(src, faces, repeat=20):
    """Seconds (best of ``repeat``) of the main-thread steps of the work before the click."""
    import bpy

    import strain_morph
    from strain_morph.blender import prework, reading

    strain_morph.register()
    try:
        mesh = bpy.data.meshes.new("bench")
        mesh.from_pydata(src.tolist(), [], faces.tolist())
        obj = bpy.data.objects.new("bench", mesh)
        bpy.context.scene.collection.objects.link(obj)
        obj.shape_key_add(name="Basis", from_mix=False)
        steps = {
            "signature (each panel draw)": lambda: prework.signature(obj, obj, obj.strain_morph),
            "Basis positions": lambda: reading.basis_positions(obj),
            "triangles": lambda: reading.triangles(obj.data),
        }
        out = {}
        for name, fn in steps.items():
            best = np.inf
            for _ in range(repeat):
                t0 = time.perf_counter()
                fn()
                best = min(best, time.perf_counter() - t0)
            out[name] = best
        return len(mesh.vertices), out
    finally:
        strain_morph.unregister()


def blender_bake(src, dst, faces, repeat):
    """Seconds of ``api.bake(preview=True)`` in Blender (the bpy module) on the pair as two
    objects, each with an empty cache: what a Preview costs from the Python API."""
    import os

    import bpy

    import strain_morph
    from strain_morph import api

    strain_morph.register()
    try:
        objects = []
        for name, points in (("source", src), ("target", dst)):
            mesh = bpy.data.meshes.new(name)
            mesh.from_pydata(points.tolist(), [], faces.tolist())
            objects.append(bpy.data.objects.new(name, mesh))
            bpy.context.scene.collection.objects.link(objects[-1])
        out = []
        old = os.environ.get("STRAIN_MORPH_CACHE")
        for _ in range(repeat):
            with tempfile.TemporaryDirectory() as tmp:
                os.environ["STRAIN_MORPH_CACHE"] = tmp
                t0 = time.perf_counter()
                api.bake(*objects, name="Morph", frames=30, preview=True,
                         progress=lambda f, m: None)
                out.append(time.perf_counter() - t0)
        if old is None:
            os.environ.pop("STRAIN_MORPH_CACHE", None)
        else:
            os.environ["STRAIN_MORPH_CACHE"] = old
        return out
    finally:
        strain_morph.unregister()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--resolutions", type=float, nargs="+", default=[20],
                    help="preview resolutions to time (default 20: the add-on's preview of a "
                         "bake at the default resolution)")
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--ftol", type=float, default=1e-6,
                    help="the solver's stop rule for the preview (0: the strict default)")
    ap.add_argument("--grid-step", type=float, default=0.25,
                    help="the continuation's grid step (the preview's 1/4; 0: the full bake's)")
    ap.add_argument("--rotation-fits", type=int, default=0,
                    help="the surface layer's rotation fits (the preview's 0)")
    ap.add_argument("--repeat", type=int, default=2, help="runs per resolution")
    ap.add_argument("--pair", choices=sorted(PAIRS), default="camel")
    ap.add_argument("--mesher", choices=core.MESHERS, default="lattice",
                    help="the volume mesher (default lattice, the add-on's)")
    ap.add_argument("--in-process", action="store_true",
                    help="run fTetWild in this process (no child process start-up)")
    ap.add_argument("--reference", type=float, default=20,
                    help="resolution of the strict solve the previews are compared with (0: none)")
    ap.add_argument("--knobs", action="store_true",
                    help="time fTetWild alone with looser envelopes and fewer passes")
    ap.add_argument("--responsiveness", action="store_true",
                    help="longest main-thread wait while the volume mesh is prepared in a thread")
    ap.add_argument("--copy-out", action="store_true",
                    help="time the main-thread steps of the work before the click in Blender")
    ap.add_argument("--bake", action="store_true",
                    help="time api.bake(preview=True) in Blender (bpy), empty cache each run")
    ap.add_argument("--prepared", action="store_true",
                    help="time the morph after core.prepare_surface (contacts, tets, fit cached)")
    a = ap.parse_args(argv)
    pair = read_pair(*PAIRS[a.pair])
    if pair is None:
        return
    src, dst, faces = pair
    if a.knobs:
        print(f"{a.pair}: fTetWild alone, in process, CPU seconds")
        for res, nf, eps, stop, passes, cpu, nv, nt in ftetwild_knobs(src, faces, a.resolutions):
            print(f"R {res:4g} ({nf} faces in) envelope {eps:g} stop energy {stop:g} passes "
                  f"{passes:2d}: {cpu:5.2f} s -> {nv} vertices, {nt} tets", flush=True)
        return
    if a.responsiveness:
        for res in a.resolutions:
            (worst, slow, total), (idle, idle_slow, _) = responsiveness(src, dst, faces, res)
            print(f"{a.pair} R {res:g}: work before the click {total:.2f} s; the main thread "
                  f"waited at most {1000 * worst:.0f} ms ({slow} waits over 100 ms); with no "
                  f"work at most {1000 * idle:.0f} ms ({idle_slow} over 100 ms)", flush=True)
        return
    if a.bake:
        secs = blender_bake(src, dst, faces, a.repeat)
        print(f"{a.pair}: api.bake(preview=True) in Blender, empty cache: "
              + ", ".join(f"{x:.2f} s" for x in secs))
        return
    if a.copy_out:
        n, steps = copy_out(src, faces)
        print(f"{a.pair} as a Blender mesh ({n} vertices), main thread, best of 20:")
        for name, sec in steps.items():
            print(f"  {name:28s} {1000 * sec:7.2f} ms")
        return
    print(f"{a.pair}: {len(src)} vertices, {len(faces)} faces, {a.frames} frames, "
          f"ftol {a.ftol or 'strict'}, grid step {a.grid_step or 'default'}, "
          f"{'after prepare_surface' if a.prepared else 'empty cache'} each run, "
          + ("lattice volume mesh" if a.mesher == "lattice" else
             f"fTetWild {'in process' if a.in_process else 'in a child process'}"))
    times = np.linspace(0.0, 1.0, a.frames)
    diag = float(np.linalg.norm(src.max(0) - src.min(0)))
    reference = None
    if a.reference:
        with tempfile.TemporaryDirectory() as tmp:
            reference = core.morph_surface(src, dst, faces, times, resolution=a.reference,
                                           cache_dir=tmp).frames
    for res in a.resolutions:
        for k in range(a.repeat):
            total, own, child, r = run(src, dst, faces, res, a.frames, a.ftol, a.in_process,
                                       a.prepared, a.grid_step, a.mesher, a.rotation_fits)
            parts = "  ".join(f"{name} {sec:.2f}" for name, sec in r.timings.items())
            its = sum(s["iterations"] for s in r.stats)
            off = ""
            if reference is not None:
                dist = np.linalg.norm(r.frames - reference, axis=2).max(axis=1) / diag
                off = f", from strict R {a.reference:g}: {100 * dist.max():.2f}% of the diagonal"
            print(f"R {res:4g} run {k + 1}: total {total:5.2f} s (CPU {own:.2f} s + fTetWild "
                  f"child {child:.2f} s)   {parts}   "
                  f"tets {len(r.tet_mesh[0])} v / {len(r.tet_mesh[1])} t, "
                  f"{its} Newton iterations{off}", flush=True)


if __name__ == "__main__":
    main()
