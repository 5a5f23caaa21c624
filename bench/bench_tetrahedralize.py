"""Time tetrahedralize (uncached and cached) and embed_points on the cat and camel meshes.

    .venv/bin/python bench/bench_tetrahedralize.py [--resolution R] [--in-process]

Needs ../shared/data (the deformation-transfer meshes); prints one line per mesh.
"""

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from strain_morph.core import tetrahedralize as T  # noqa: E402
from strain_morph.core.clustering import cluster_vertices  # noqa: E402
from strain_morph.core.embedding import apply_embedding, embed_points  # noqa: E402
from strain_morph.io import read_mesh  # noqa: E402

DATA = REPO / ".." / "shared" / "data"
MESHES = [("cat-5", DATA / "cat" / "cat-5.off"), ("camel-01", DATA / "camel" / "camel-01.off")]


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--resolution", type=float, default=T.DEFAULT_RESOLUTION)
    ap.add_argument("--in-process", action="store_true")
    args = ap.parse_args()
    if not DATA.is_dir():
        sys.exit(f"no data in {DATA.resolve()}")
    print(f"resolution {args.resolution:g} (edge = diagonal / {args.resolution:g}), "
          f"{'in process' if args.in_process else 'child process'}")
    print(f"{'mesh':9} {'verts':>6} {'faces':>6} {'reduced':>7} {'tet v':>6} {'tets':>6} "
          f"{'uncached s':>10} {'(cpu s)':>7} {'cached s':>8} {'embed s':>7} {'outside':>7} "
          f"{'max err':>8} {'min bary':>8}")
    for name, path in MESHES:
        if not path.is_file():
            print(f"{name}: missing {path}")
            continue
        v, f = read_mesh(path)
        diag = float(np.linalg.norm(v.max(0) - v.min(0)))
        reduced = cluster_vertices(v, f, T._CLUSTER_FRACTION * diag / args.resolution)[1]
        with tempfile.TemporaryDirectory() as cache:
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            s0 = resource.getrusage(resource.RUSAGE_SELF)
            t0 = time.perf_counter()
            p, tets = T.tetrahedralize(v, f, resolution=args.resolution, cache_dir=cache,
                                       in_process=args.in_process)
            t1 = time.perf_counter()
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            s1 = resource.getrusage(resource.RUSAGE_SELF)
            cpu = sum(b.ru_utime + b.ru_stime - a.ru_utime - a.ru_stime
                      for a, b in ((r0, r1), (s0, s1)))
            p2, tets2 = T.tetrahedralize(v, f, resolution=args.resolution, cache_dir=cache)
            t2 = time.perf_counter()
        assert np.array_equal(p, p2) and np.array_equal(tets, tets2)
        ti, b = embed_points(v, p, tets)
        t3 = time.perf_counter()
        err = np.abs(apply_embedding(ti, b, tets, p) - v).max() / diag
        print(f"{name:9} {len(v):6d} {len(f):6d} {len(reduced):7d} {len(p):6d} {len(tets):6d} "
              f"{t1 - t0:10.1f} {cpu:7.1f} {t2 - t1:8.3f} {t3 - t2:7.2f} {np.mean(b.min(1) < 0):7.2f} "
              f"{err:8.1e} {b.min():8.2f}")
    print(f"load average at the end: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores "
          "(fTetWild's wall time grows with other load; cpu s is its own CPU time)")
    print("reduced = triangles after vertex clustering; outside = fraction of surface vertices "
          "outside the tets (embedded by extrapolation); max err = reproduction error / diagonal")


if __name__ == "__main__":
    main()
