"""Benchmark of core.morph_tets against the paper's timings (section 6), and of the
solver's fast path against the previous one and a strict solve.

    python bench/bench_tets.py [--cases small,medium,large] [--no-previous] [--no-strict]
                               [--fixed-grid] [--factors] [--gmres] [--strict-dir DIR]

Cases (rods twisted by 180 degrees, as Fig. 4):
  small    80 vertices, 30 frames     paper: 3.4 s
  medium  164 vertices, 30 frames     paper: 14.7 s
  large   17,091 vertices, 80 frames  paper: about 55 min (a 17,000-vertex model)
  thick   19,125 vertices, 80 frames  (a thicker rod: 84 x 14 x 14 cells)
The paper's machine was a 3.2 GHz Pentium 4; ours is 2 shared cores, so the ratios are
indicative. Each case runs, in the same call, with today's solver ("new"), with the previous
continuation and linear solves (``PREVIOUS``: every frame solved from a secant prediction,
one GMRES cycle per step, no refresh of stale factors, the decrement alone ends a solve)
and with a strict stop rule (``STRICT``, the reference). For each run: time, Newton
iterations, factorizations and the distance to the strict frames (max over frames and
vertices, divided by the bounding-box diagonal; 1e-4 is the bound a frame may move).
``--fixed-grid`` adds today's solver on the grid t = j / 24 (``FIXED_GRID``); ``--factors``
adds it with SuperLU's factors alone (``LU_ONLY``, the solver before CHOLMOD) and as it runs
beside Blender's interface (``BESIDE_INTERFACE``: only factorizations short enough not to hold
Python's lock long are CHOLMOD's); ``--gmres`` adds it with restarted GMRES where factors are
reused (``GMRES``: nothing recycled from one Krylov solve to the next, the solver before
GCROT). ``--strict-dir``
keeps the strict frames of each case in that directory and reads them from there on later runs
(the strict solve of the 19k rod takes about 15 minutes); the file names the case, its frames and
the strict options, and the run says when its frames were read.
"""

import argparse
import hashlib
import time
from pathlib import Path

import numpy as np

from strain_morph.core import morph_tets
from strain_morph.core.linear_solve import CHOLESKY_MAX_FLOPS
from strain_morph.core.meshes import box_tets, twist

CASES = {
    "small": ((19, 1, 1), (9.5, 0.5, 0.5), 30, 3.4),
    "medium": ((40, 1, 1), (20.0, 0.5, 0.5), 30, 14.7),
    "large": ((210, 8, 8), (21.0, 0.8, 0.8), 80, 55 * 60.0),
    "thick": ((84, 14, 14), (21.0, 3.5, 3.5), 80, None),
}
#: The solver's path before path tangents (the strict reference below takes it too).
PREVIOUS_PATH = dict(predictor="secant", krylov_restarts=1, refresh=0, step_stop=0.0,
                     direct_ratio=0.0, xtol=1e-6)
#: The solver as it was before path tangents: reproduces its frames and its work (restarted
#: GMRES, nothing carried from one Krylov solve to the next).
PREVIOUS = dict(PREVIOUS_PATH, krylov_recycle=0)
#: Today's solver on the continuation grid t = j / 24 it had before its steps followed the path.
FIXED_GRID = dict(max_step=1.0 / 24)
#: Today's solver with SuperLU's factors alone (no CHOLMOD), and with the bound on CHOLMOD's
#: factorizations that a bake beside Blender's interface has (CHOLMOD holds Python's lock).
LU_ONLY = dict(cholesky=False)
BESIDE_INTERFACE = dict(cholesky_max_flops=CHOLESKY_MAX_FLOPS)
#: Today's solver with restarted GMRES where factors are reused (no directions recycled from
#: one Krylov solve to the next, as before GCROT).
GMRES = dict(krylov_recycle=0)
#: The reference: the previous path with a strict stop rule.
STRICT = dict(PREVIOUS_PATH, ftol=1e-14, xtol=1e-11, wtol=0.0, look=0.0, max_iter=200)


def run(name, options=None, verbose=False):
    shape, size, frames, paper = CASES[name]
    P, T = box_tets(shape, size)
    target = twist(P, np.pi)
    t_start = time.perf_counter()
    show = (lambda f, m: print(f"  {time.perf_counter() - t_start:7.1f} s  {m}", flush=True)) if verbose else None
    r = morph_tets(P, T, target, np.linspace(0, 1, frames), progress=show, solver_options=options)
    total = time.perf_counter() - t_start
    return dict(case=name, vertices=len(P), tets=len(T), frames=frames, total=total,
                per_frame=total / frames, paper=paper, iterations=sum(s["iterations"] for s in r.stats),
                factorizations=sum(s["factorizations"] for s in r.stats),
                interpolated=sum(bool(s.get("interpolated")) for s in r.stats),
                min_volume_ratio=min(s["min_volume_ratio"] for s in r.stats),
                converged=all(s["converged"] for s in r.stats), result=r,
                diagonal=float(np.linalg.norm(np.ptp(P, axis=0))))


def strict_run(name, directory, verbose=False):
    """The strict run of case ``name``; with ``directory``, its frames read from there when a
    run with the same case and options left them, else solved and written there."""
    if directory is None:
        return run(name, STRICT, verbose)
    key = hashlib.sha256(repr((CASES[name], sorted(STRICT.items()))).encode()).hexdigest()[:12]
    path = Path(directory) / f"strict-{name}-{key}.npz"
    if path.exists():
        with np.load(path) as z:
            saved = {k: z[k] for k in z.files}
        P, _ = box_tets(*CASES[name][:2])
        print(f"  ({name} strict: frames read from {path}, solved {str(saved['when'])})", flush=True)
        return dict(case=name, vertices=len(P), tets=int(saved["tets"]), frames=CASES[name][2],
                    total=float(saved["total"]), per_frame=float(saved["total"]) / CASES[name][2],
                    paper=CASES[name][3], iterations=int(saved["iterations"]),
                    factorizations=int(saved["factorizations"]), interpolated=0,
                    min_volume_ratio=float(saved["min_volume_ratio"]), converged=bool(saved["converged"]),
                    result=type("Saved", (), {"frames": saved["frames"]}),
                    diagonal=float(np.linalg.norm(np.ptp(P, axis=0))))
    r = run(name, STRICT, verbose)
    Path(directory).mkdir(parents=True, exist_ok=True)
    np.savez(path, frames=r["result"].frames, total=r["total"], tets=r["tets"],
             iterations=r["iterations"], factorizations=r["factorizations"],
             min_volume_ratio=r["min_volume_ratio"], converged=r["converged"],
             when=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()))
    return r


def distance(r, ref):
    """Max over frames and vertices of |X - X_ref|, over the diagonal."""
    return float(np.linalg.norm(r["result"].frames - ref["result"].frames, axis=2).max()) / r["diagonal"]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", default="small,medium,large")
    ap.add_argument("--no-previous", action="store_true", help="skip the previous solver path")
    ap.add_argument("--no-strict", action="store_true", help="skip the strict reference solve")
    ap.add_argument("--fixed-grid", action="store_true", help="also today's solver on the grid t = j / 24")
    ap.add_argument("--strict-dir", default=None, help="keep and reuse the strict frames here")
    ap.add_argument("--factors", action="store_true",
                    help="also today's solver with SuperLU alone and as beside an interface")
    ap.add_argument("--gmres", action="store_true",
                    help="also today's solver with restarted GMRES (no recycled directions)")
    ap.add_argument("--verbose", action="store_true", help="print a line per frame")
    args = ap.parse_args()
    print(f"{'case':7} {'run':10} {'verts':>7} {'tets':>7} {'frames':>6} {'total s':>9} {'s/frame':>8} "
          f"{'x paper':>8} {'Newton it':>9} {'factor':>6} {'to strict':>10} {'min vol':>8}", flush=True)
    for name in args.cases.split(","):
        variants = [("new", None)] + ([("fixed grid", FIXED_GRID)] if args.fixed_grid else [])
        variants += [("LU only", LU_ONLY), ("interface", BESIDE_INTERFACE)] if args.factors else []
        variants += [("GMRES", GMRES)] if args.gmres else []
        variants += [] if args.no_previous else [("previous", PREVIOUS)]
        variants += [] if args.no_strict else [("strict", STRICT)]
        runs = {}
        for label, options in variants:
            runs[label] = r = (strict_run(name, args.strict_dir, args.verbose) if label == "strict"
                               else run(name, options, args.verbose))
            print(f"  ({name} {label}: {r['total']:.2f} s, {r['iterations']} Newton iterations, "
                  f"{r['factorizations']} factorizations, {r['interpolated']} frames interpolated)",
                  flush=True)
        for label, r in runs.items():
            gap = f"{distance(r, runs['strict']):10.1e}" if "strict" in runs else f"{'-':>10}"
            speed = f"{r['paper'] / r['total']:8.1f}" if r["paper"] else f"{'-':>8}"
            print(f"{name:7} {label:10} {r['vertices']:7d} {r['tets']:7d} {r['frames']:6d} {r['total']:9.2f} "
                  f"{r['per_frame']:8.3f} {speed} {r['iterations']:9d} {r['factorizations']:6d} {gap} "
                  f"{r['min_volume_ratio']:8.4f}{'' if r['converged'] else '  (not all converged)'}",
                  flush=True)
        if "previous" in runs:
            print(f"{name:7} previous / new time: {runs['previous']['total'] / runs['new']['total']:.2f}",
                  flush=True)


if __name__ == "__main__":
    main()
