"""Speed of a preview morph on the camel pair, with an empty cache for every run.

camel-01 -> camel-05 (21,887 vertices), ``core.morph_surface`` at low resolutions with few
frames and a looser stop rule, each run in a fresh temporary cache directory (so fTetWild,
the contact search and the target fit all run). Prints the total and the time of each stage
(contacts, tetrahedralize, embed, fit, solve, map_back) and the tet mesh size, so the
preview settings can be chosen by what dominates.

Usage: python bench/bench_preview.py [--resolutions 6 8 10] [--frames 5] [--ftol 1e-6]
       [--repeat 2] [--pair camel] [--in-process]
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
DATA = ROOT / ".." / "shared" / "data"

from strain_morph import core  # noqa: E402
from bench_quality import read_off  # noqa: E402
from bench_surface import PAIRS  # noqa: E402


def run(src, dst, faces, resolution, frames, ftol, in_process):
    """One preview-like morph in a fresh cache; (total seconds, result)."""
    options = {"ftol": ftol} if ftol else None
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        r = core.morph_surface(src, dst, faces, np.linspace(0.0, 1.0, frames),
                               resolution=resolution, cache_dir=tmp, in_process=in_process,
                               solver_options=options)
        return time.perf_counter() - t0, r


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--resolutions", type=float, nargs="+", default=[6, 8, 10, 12])
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--ftol", type=float, default=1e-6,
                    help="the solver's stop rule for the preview (0: the strict default)")
    ap.add_argument("--repeat", type=int, default=2, help="runs per resolution")
    ap.add_argument("--pair", choices=sorted(PAIRS), default="camel")
    ap.add_argument("--in-process", action="store_true",
                    help="run fTetWild in this process (no child process start-up)")
    a = ap.parse_args(argv)
    if not DATA.is_dir():
        print(f"no data at {DATA}: nothing to measure")
        return
    src, faces = read_off(DATA / PAIRS[a.pair][0])
    dst, _ = read_off(DATA / PAIRS[a.pair][1])
    print(f"{a.pair}: {len(src)} vertices, {len(faces)} faces, {a.frames} frames, "
          f"ftol {a.ftol or 'strict'}, empty cache each run, "
          f"fTetWild {'in process' if a.in_process else 'in a child process'}")
    for res in a.resolutions:
        for k in range(a.repeat):
            total, r = run(src, dst, faces, res, a.frames, a.ftol, a.in_process)
            parts = "  ".join(f"{name} {sec:.2f}" for name, sec in r.timings.items())
            its = sum(s["iterations"] for s in r.stats)
            print(f"R {res:4g} run {k + 1}: total {total:5.2f} s   {parts}   "
                  f"tets {len(r.tet_mesh[0])} v / {len(r.tet_mesh[1])} t, "
                  f"{its} Newton iterations", flush=True)


if __name__ == "__main__":
    main()
