"""Speed of core.morph_surface on the camel pair: time per stage, and the solve against the
previous solver path and a strict one.

camel-01 -> camel-05 (21,887 vertices, 43,814 faces, open and dirty), 30 frames, default
settings; once with an empty cache (unless --cache-dir is given) and once cached. Prints the breakdown
(contacts, tetrahedralize, embed, fit target, solve, map back). Targets: < 40 s uncached,
< 10 s cached, on 2 cores. Then, on the cached tet mesh, the solve with the previous solver path
(bench_tets.PREVIOUS), with today's on the grid t = j / 24 (bench_tets.FIXED_GRID) and with a
strict stop rule (bench_tets.STRICT), side by side with today's:
time, Newton iterations, factorizations and the distance of the frames to the strict ones (max
over frames and vertices, divided by the bounding-box diagonal; 1e-4 is the bound).
The cached call runs once more on one thread: the speed-up from the cores (surface frames are
mapped back on other threads while the solve goes on; the same frames but for the last bits,
printed as their distance). Last, "fTetWild first": the same call with ``mesher="ftetwild"``
and an empty cache of its own (fTetWild's tet mesh instead of the default lattice).

``--factors`` adds the cached call with SuperLU's factors alone (``bench_tets.LU_ONLY``, the
solver before CHOLMOD), its solve time and its frames' distance to the cached call's.
``--pair cat`` is cat-5 -> cat-0 (7,207 vertices), ``--pair cat07`` cat-0 -> cat-7 (the tail
curls up).

Usage: python bench/bench_surface.py [--frames 30] [--resolution R] [--pair cat|cat07] [--factors]
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from strain_morph import core  # noqa: E402
from strain_morph.core import parallel  # noqa: E402
from bench_quality import read_pair  # noqa: E402
from bench_tets import FIXED_GRID, LU_ONLY, PREVIOUS, STRICT  # noqa: E402

PAIRS = {"camel": ("camel/camel-01.off", "camel/camel-05.off"), "cat": ("cat/cat-5.off", "cat/cat-0.off"),
         "cat07": ("cat/cat-0.off", "cat/cat-7.off")}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--resolution", type=float, default=None)
    ap.add_argument("--pair", choices=sorted(PAIRS), default="camel")
    ap.add_argument("--cache-dir", default=None,
                    help="use (and fill) this cache instead of a fresh temporary one")
    ap.add_argument("--verbose", action="store_true", help="print progress messages")
    ap.add_argument("--factors", action="store_true",
                    help="also the cached call with SuperLU's factors alone (no CHOLMOD)")
    ap.add_argument("--no-compare", action="store_true",
                    help="skip the previous solver path, the strict solve and fTetWild")
    ap.add_argument("--save", default=None,
                    help="save the tet mesh, fitted target and tet anchors here (.npz) to "
                         "reproduce the solve with core.morph_tets")
    a = ap.parse_args(argv)
    pair = read_pair(*PAIRS[a.pair])
    if pair is None:
        return
    src, dst, faces = pair
    times = np.linspace(0.0, 1.0, a.frames)
    print(f"{a.pair}: {len(src)} vertices, {len(faces)} faces, {a.frames} frames, "
          f"resolution {a.resolution or 'default'}")
    last = [0.0]

    def progress(f, m):
        if a.verbose and time.perf_counter() - last[0] > 2.0:
            last[0] = time.perf_counter()
            print(f"  {f:5.3f} {m}", flush=True)

    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        cache = a.cache_dir or tmp
        variants = [("first", None), ("cached", None), ("1 thread", None)]
        variants += [("LU only", LU_ONLY)] if a.factors else []
        variants += [] if a.no_compare else [("fixed grid", FIXED_GRID), ("previous", PREVIOUS),
                                             ("strict", STRICT)]
        threads = parallel.workers()
        totals = {}
        variants += [] if a.no_compare else [("fTetWild first", None)]
        for label, options in variants:
            parallel.workers = (lambda: 1) if label == "1 thread" else (lambda: threads)
            mesher = "ftetwild" if label.startswith("fTetWild") else core.DEFAULT_MESHER
            where = str(Path(tmp) / "ftetwild") if mesher == "ftetwild" else cache
            t0 = time.perf_counter()
            r = core.morph_surface(src, dst, faces, times, resolution=a.resolution, cache_dir=where,
                                   progress=progress, solver_options=options, mesher=mesher)
            total = time.perf_counter() - t0
            parts = "  ".join(f"{k} {v:.2f}" for k, v in r.timings.items())
            print(f"{label:14s} total {total:6.2f} s   {parts}", flush=True)
            runs[label] = r
            totals[label] = total
        one = runs["1 thread"]
        many, alone = totals["cached"], totals["1 thread"]
        print(f"cached call on {threads} threads: {many:.2f} s, on one: {alone:.2f} s "
              f"(x{alone / many:.2f}; the map back runs beside the solve, its column is what is "
              "left after it)")
        diag = float(np.linalg.norm(np.ptp(src, axis=0)))
        gap = float(np.linalg.norm(one.frames - runs["cached"].frames, axis=2).max()) / diag
        print(f"frames on one thread against {threads}: {gap:.1e} of the diagonal apart (with "
              "several threads BLAS runs one thread, so the last bits of a sum may differ)")
        if "LU only" in runs:
            q = runs["LU only"]
            gap = float(np.linalg.norm(q.frames - runs["cached"].frames, axis=2).max()) / diag
            print(f"solve with SuperLU alone: {q.timings['solve']:.2f} s against "
                  f"{runs['cached'].timings['solve']:.2f} s with CHOLMOD (x"
                  f"{q.timings['solve'] / runs['cached'].timings['solve']:.2f}), "
                  f"{sum(s['iterations'] for s in q.stats)} Newton iterations against "
                  f"{sum(s['iterations'] for s in runs['cached'].stats)}; frames {gap:.1e} of the "
                  "diagonal apart")
        if "strict" in runs:
            print(f"{'solve':10s} {'time s':>8} {'Newton it':>9} {'factor':>6} {'to strict':>10}")
            for label in ("cached", "fixed grid", "previous", "strict"):
                q = runs[label]
                gap = float(np.linalg.norm(q.frames - runs["strict"].frames, axis=2).max()) / diag
                print(f"{label:10s} {q.timings['solve']:8.2f} {sum(s['iterations'] for s in q.stats):9d} "
                      f"{sum(s.get('factorizations', 0) for s in q.stats):6d} {gap:10.1e}")
            for label in ("fixed grid", "previous"):
                print(f"{label} / new solve time: "
                      f"{runs[label].timings['solve'] / runs['cached'].timings['solve']:.2f}")
        r = runs["cached"]
        its = [s["iterations"] for s in r.stats]
        if a.save:
            from strain_morph.core.strain import signed_volumes
            tp, tt, tx = r.tet_mesh
            keep = signed_volumes(tx, tt) * np.sign(signed_volumes(tp, tt)) > 0
            np.savez(a.save, rest=tp, tets=tt[keep], target=tx, times=times,
                     anchors=np.array(r.tet_anchors))
            print(f"saved {a.save}: morph_tets(rest, tets, target, times, anchors=anchors) "
                  "reproduces the solve")
        print(f"tet mesh: {len(r.tet_mesh[0])} vertices, {len(r.tet_mesh[1])} tets; fit: "
              f"{r.fit['iterations']} iterations, {r.fit['inverted_initial']} -> {r.fit['inverted']} "
              f"inverted, residual max {100 * r.fit['residual_max']:.2f}% rms "
              f"{100 * r.fit['residual_rms']:.3f}%; solve: {sum(its)} Newton iterations")
        for w in r.warnings:
            print("warning:", w)
        if "fTetWild first" in runs:
            q = runs["fTetWild first"]
            gap = float(np.linalg.norm(q.frames - r.frames, axis=2).max()) / diag
            print(f"fTetWild's tet mesh: {len(q.tet_mesh[0])} vertices, {len(q.tet_mesh[1])} "
                  f"tets; solve: {sum(s['iterations'] for s in q.stats)} Newton iterations; its "
                  f"frames {gap:.1e} of the diagonal from the lattice's (another volume mesh, "
                  "another morph)")


if __name__ == "__main__":
    main()
