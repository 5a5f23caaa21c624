"""How soon a cancel lands, and how freely the caller's thread runs while fTetWild and the
solver work.

    .venv/bin/python bench/bench_cancel.py [--resolution 100] [--solve-resolution 20]

fTetWild holds the GIL, so it runs in a child process: the caller's thread (Blender's UI)
must keep ticking (the longest gap between 10 ms sleeps is printed) and a cancel must
kill the child at once. Then ``core.morph_surface`` is cancelled in each phase (tet mesh,
target fit, solve) and the time from the cancel to ``Cancelled`` is printed. Last, a thick
solid (a cube stretched to twice its height, ``--solve-resolution``) is morphed in a worker
thread, as the modal bake does, while the caller sleeps 10 ms at a time: the longest gap and
the total, with the bake's solver options beside the interface (CHOLMOD's large
factorizations in a child process), with CHOLMOD in this process at any size (the default
without an interface: cvxopt holds the GIL while it factors) and with SuperLU alone.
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


def solve_gaps(resolution):
    from strain_morph.core.linear_solve import CHOLESKY_MAX_FLOPS
    interface = {"cholesky_max_flops": CHOLESKY_MAX_FLOPS}  # the modal bake's job.INTERFACE_SOLVER
    v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    f = ConvexHull(v).simplices.copy()
    centre = v.mean(axis=0)
    for k, tri in enumerate(f):
        if np.cross(v[tri[1]] - v[tri[0]], v[tri[2]] - v[tri[0]]) @ (v[tri[0]] - centre) < 0:
            f[k] = tri[[0, 2, 1]]
    target = v * [1.0, 1.0, 2.0]
    for label, options in [("beside the interface", interface),
                           ("CHOLMOD in this process", {}), ("SuperLU alone", {"cholesky": False})]:
        outcome = {}

        def work():
            with tempfile.TemporaryDirectory() as fresh:
                t0 = time.monotonic()
                r = core.morph_surface(v, target, f, np.linspace(0, 1, 31), resolution=resolution,
                                       cache_dir=fresh, solver_options=options)
                outcome["took"], outcome["tets"] = time.monotonic() - t0, len(r.tet_mesh[0])

        th = threading.Thread(target=work)
        th.start()
        gaps, last = [], time.monotonic()
        while th.is_alive():
            time.sleep(0.01)
            now = time.monotonic()
            gaps.append(now - last)
            last = now
        th.join()
        print(f"cube, resolution {resolution:g} ({outcome['tets']} tet vertices), {label}: "
              f"{outcome['took']:.2f} s, longest gap in the caller {max(gaps) * 1e3:.0f} ms, 99th "
              f"percentile {np.percentile(gaps, 99) * 1e3:.0f} ms (10 ms sleeps)")


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--resolution", type=float, default=100.0)
    ap.add_argument("--solve-resolution", type=float, default=20.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as cache:
        child_process(args.resolution, cache)
        phases(cache)
    solve_gaps(args.solve_resolution)


if __name__ == "__main__":
    main()
