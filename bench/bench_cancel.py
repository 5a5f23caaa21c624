"""How soon a cancel lands, and how freely the caller's thread runs while fTetWild works.

    .venv/bin/python bench/bench_cancel.py [--resolution 100]

fTetWild holds the GIL, so it runs in a child process: the caller's thread (Blender's UI)
must keep ticking (the longest gap between 10 ms sleeps is printed) and a cancel must
kill the child at once. Then ``core.morph_surface`` is cancelled in each phase (tet mesh,
target fit, solve) and the time from the cancel to ``Cancelled`` is printed.
"""

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from strain_morph import core  # noqa: E402
from strain_morph.core import Cancelled  # noqa: E402
from strain_morph.core import surface as S  # noqa: E402
from strain_morph.core.tetrahedralize import tetrahedralize  # noqa: E402


def sphere(n=2000, seed=0):
    """Points on the unit sphere and their convex hull's outward triangles."""
    p = np.random.default_rng(seed).normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    hull = ConvexHull(p)
    f = hull.simplices.copy()
    flip = np.einsum("ij,ij->i", np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]]), p[f[:, 0]]) < 0
    f[flip] = f[flip][:, ::-1]
    return p, f


def child_process(resolution, cache):
    v, f = sphere()
    cancel, outcome = threading.Event(), {}

    def work():
        try:
            tetrahedralize(v, f, resolution=resolution, cache_dir=cache, cancel=cancel)
            outcome["result"] = "finished before the cancel"
        except Cancelled:
            outcome["result"], outcome["at"] = "cancelled", time.monotonic()

    th = threading.Thread(target=work)
    start = time.monotonic()
    th.start()
    gaps, last = [], time.monotonic()
    while time.monotonic() - start < 1.5 and th.is_alive():
        time.sleep(0.01)
        now = time.monotonic()
        gaps.append(now - last)
        last = now
    cancel.set()
    t_cancel = time.monotonic()
    th.join()
    latency = outcome.get("at", t_cancel) - t_cancel
    print(f"fTetWild in a child process: longest gap in the caller {max(gaps) * 1e3:.0f} ms "
          f"(10 ms sleeps, 1.5 s), {outcome['result']} {latency * 1e3:.0f} ms after the cancel")


def phases(cache):
    v, f = sphere(600)
    for phase in ("tet", "fit", "solve"):
        lo, hi = S._STAGES[phase]
        ev, set_at = threading.Event(), []

        def progress(frac, message):
            if not ev.is_set() and ((phase == "tet" and "reducing" not in message)
                                    or (phase != "tet" and lo < frac < hi)):
                ev.set()
                set_at.append(time.monotonic())

        target = v * [1.3, 1.0, 0.8]
        with tempfile.TemporaryDirectory() as fresh:
            try:
                core.morph_surface(v, target, f, np.linspace(0, 1, 6), resolution=10,
                                   cache_dir=fresh if phase == "tet" else cache,
                                   progress=progress, cancel=ev)
                print(f"{phase:5}: finished, never cancelled")
            except Cancelled:
                print(f"{phase:5}: Cancelled {(time.monotonic() - set_at[0]) * 1e3:.0f} ms after the cancel")


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--resolution", type=float, default=100.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as cache:
        child_process(args.resolution, cache)
        phases(cache)


if __name__ == "__main__":
    main()
