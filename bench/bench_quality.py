"""Quality of surface morphs: volume deviation and edge-length wobble (issue 3).

For cat-5 -> cat-0 (and camel-01 -> camel-05) compares plain linear vertex blending,
this engine (``core.morph_surface``, default settings) and, on the cat, the frames of a
public as-rigid-as-possible surface morph (Liu, Yan, Martin 2011) stored in
``../shared/data/cat/arap_surface_morph_5to0/`` (t = 1/6 ... 5/6).

Measures, for a sequence of frames at times t_0 = 0 < ... < t_K = 1:

volume   max over t of |V(t) - Vlin(t)| / Vlin(t), Vlin(t) = (1 - t) V(0) + t V(1),
         V the enclosed (signed) volume of the surface.
wobble   mean over edges of ( sum_i |l(t_{i+1}) - l(t_i)| - |l(1) - l(0)| ), divided by the
         mean edge length of the source: how much edge lengths travel beyond their net change
         (0 for monotonic lengths).

Usage: python bench/bench_quality.py [--frames 31] [--resolution R] [--only cat|camel]
Data in ../shared/data (skips pairs that are missing). Prints a table.
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DATA = ROOT / ".." / "shared" / "data"

from strain_morph import core  # noqa: E402


def read_off(path):
    with open(path) as f:
        tokens = f.read().split()
    assert tokens[0] == "OFF"
    nv, nf = int(tokens[1]), int(tokens[2])
    pts = np.array(tokens[4:4 + 3 * nv], float).reshape(nv, 3)
    rest = np.array(tokens[4 + 3 * nv:4 + 3 * nv + 4 * nf], np.int64).reshape(nf, 4)
    assert np.all(rest[:, 0] == 3)
    return pts, rest[:, 1:]


def enclosed_volume(frames, faces):
    """(k,) signed volume of each frame (k, n, 3)."""
    a, b, c = (frames[:, faces[:, i]] for i in range(3))
    return np.einsum("kfi,kfi->k", a, np.cross(b, c)) / 6.0


def edges_of(faces):
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    return np.unique(e, axis=0)


def volume_deviation(times, frames, faces):
    V = enclosed_volume(frames, faces)
    lin = (1 - times) * V[0] + times * V[-1]
    return float(np.max(np.abs(V - lin) / np.abs(lin)))


def wobble(frames, faces):
    e = edges_of(faces)
    L = np.linalg.norm(frames[:, e[:, 0]] - frames[:, e[:, 1]], axis=2)  # (k, edges)
    travel = np.abs(np.diff(L, axis=0)).sum(axis=0) - np.abs(L[-1] - L[0])
    return float(travel.mean() / L[0].mean())


def linear_frames(src, dst, times):
    return (1 - times)[:, None, None] * src + times[:, None, None] * dst


def row(name, times, frames, faces):
    return name, volume_deviation(times, frames, faces), wobble(frames, faces)


def pair(label, src_path, dst_path, frames_n, resolution, peer_dir=None):
    src, faces = read_off(src_path)
    dst, faces1 = read_off(dst_path)
    assert np.array_equal(faces, faces1)
    times = np.linspace(0.0, 1.0, frames_n)
    peer_times = np.arange(7) / 6.0
    rows = []
    rows.append(row(f"linear blending ({frames_n} frames)", times, linear_frames(src, dst, times), faces))
    rows.append(row("linear blending (t = k/6)", peer_times, linear_frames(src, dst, peer_times), faces))
    runs = {}
    for interp in ("linear", "length"):
        t0 = time.time()
        r = core.morph_surface(src, dst, faces, times, resolution=resolution, interpolation=interp)
        runs[interp] = (time.time() - t0, r)
        rows.append(row(f"strain morph, {interp} ({frames_n} frames)", times, r.frames, faces))
        r6 = core.morph_surface(src, dst, faces, peer_times, resolution=resolution, interpolation=interp)
        rows.append(row(f"strain morph, {interp} (t = k/6)", peer_times, r6.frames, faces))
    secs, r = runs["linear"]
    if peer_dir is not None and peer_dir.is_dir():
        names = ["0.167", "0.333", "0.5", "0.667", "0.833"]
        mids = [read_off(peer_dir / f"cat-5to0-t{s}.off")[0] for s in names]
        peer = np.stack([src] + mids + [dst])
        rows.append(row("peer ARAP surface morph (t = k/6)", peer_times, peer, faces))
    print(f"\n{label}: {len(src)} vertices, {len(faces)} faces; strain morph took {secs:.1f} s "
          f"(fit: {r.fit['inverted_initial']} inverted tets before relaxing, {r.fit['inverted']} after, "
          f"residual max {100 * r.fit['residual_max']:.2f}% / rms {100 * r.fit['residual_rms']:.3f}% "
          f"of the diagonal; {len(r.tet_mesh[0])} tet vertices, {len(r.tet_mesh[1])} tets)")
    for w in r.warnings:
        print("  warning:", w)
    print(f"| {'method':44s} | {'volume dev.':>12s} | {'wobble':>8s} |")
    print(f"|{'-' * 46}|{'-' * 14}|{'-' * 10}|")
    for name, v, w in rows:
        print(f"| {name:44s} | {100 * v:11.2f}% | {w:8.4f} |")
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=31)
    ap.add_argument("--resolution", type=float, default=None)
    ap.add_argument("--only", choices=["cat", "camel"], default=None)
    a = ap.parse_args(argv)
    if not DATA.is_dir():
        print(f"no data at {DATA}: nothing to measure")
        return
    if a.only in (None, "cat"):
        pair("cat-5 -> cat-0", DATA / "cat" / "cat-5.off", DATA / "cat" / "cat-0.off", a.frames,
             a.resolution, DATA / "cat" / "arap_surface_morph_5to0")
        print("reference (issue 3): linear 37% / 0.33, peer 2.8% / 0.029, "
              "Morphomatics DifferentialCoords 1.43% / 0.0071")
    if a.only in (None, "camel"):
        pair("camel-01 -> camel-05", DATA / "camel" / "camel-01.off", DATA / "camel" / "camel-05.off",
             a.frames, a.resolution)
        print("reference (issue 3): Morphomatics DifferentialCoords 0.14% / 0.0027")


if __name__ == "__main__":
    main()
