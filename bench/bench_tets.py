"""Benchmark of core.morph_tets against the paper's timings (section 6).

    python bench/bench_tets.py [--cases small,medium,large] [--baseline]

Cases (twisted rods, 180 degrees, as Fig. 4):
  small   80 vertices, 30 frames   paper: 3.4 s
  medium 164 vertices, 30 frames   paper: 14.7 s
  large  17,091 vertices, 80 frames paper: about 55 min (a 17,000-vertex model)
The paper's machine was a 3.2 GHz Pentium 4; ours is 2 shared cores, so the
ratios are indicative. ``--baseline`` also runs each case with the factor
reuse switched off (a fresh sparse LU every Newton iteration), in the same run.
"""

import argparse
import time

import numpy as np

from strain_morph.core import morph_tets, solver
from strain_morph.core.meshes import box_tets, twist

CASES = {
    "small": ((19, 1, 1), (9.5, 0.5, 0.5), 30, 3.4),
    "medium": ((40, 1, 1), (20.0, 0.5, 0.5), 30, 14.7),
    "large": ((210, 8, 8), (21.0, 0.8, 0.8), 80, 55 * 60.0),
}


def run(name, reuse=True, verbose=False):
    shape, size, frames, paper = CASES[name]
    P, T = box_tets(shape, size)
    target = twist(P, np.pi)
    init = solver.StrainSolver.__init__

    def patched(self, *a, **k):
        k["reuse"] = reuse
        init(self, *a, **k)

    solver.StrainSolver.__init__ = patched
    try:
        t0 = time.perf_counter()
        t_start = time.perf_counter()
        show = (lambda f, m: print(f"  {time.perf_counter() - t_start:7.1f} s  {m}", flush=True)) if verbose else None
        r = morph_tets(P, T, target, np.linspace(0, 1, frames), progress=show)
        total = time.perf_counter() - t0
    finally:
        solver.StrainSolver.__init__ = init
    its = sum(s["iterations"] for s in r.stats)
    worst = min(s["min_volume_ratio"] for s in r.stats)
    return dict(case=name, vertices=len(P), tets=len(T), frames=frames, total=total,
                per_frame=total / frames, paper=paper, speedup=paper / total, iterations=its,
                min_volume_ratio=worst, converged=all(s["converged"] for s in r.stats))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", default="small,medium,large")
    ap.add_argument("--baseline", action="store_true", help="also time without factor reuse")
    ap.add_argument("--verbose", action="store_true", help="print a line per frame")
    args = ap.parse_args()
    print(f"{'case':8} {'verts':>7} {'tets':>7} {'frames':>6} {'total s':>9} {'s/frame':>8} "
          f"{'paper s':>8} {'x paper':>8} {'Newton it':>9} {'min vol':>8}")
    for name in args.cases.split(","):
        variants = [("reuse", True)] + ([("no reuse", False)] if args.baseline else [])
        for label, reuse in variants:
            r = run(name, reuse, args.verbose)
            print(f"{name:8} {r['vertices']:7d} {r['tets']:7d} {r['frames']:6d} {r['total']:9.2f} "
                  f"{r['per_frame']:8.3f} {r['paper']:8.1f} {r['speedup']:8.1f} {r['iterations']:9d} "
                  f"{r['min_volume_ratio']:8.4f}  {label}{'' if r['converged'] else '  (not all converged)'}",
                  flush=True)


if __name__ == "__main__":
    main()
