"""Quality of surface morphs: volume deviation and edge-length wobble, on the surface and the tet mesh.

Pairs (data in ../shared/data; missing pairs are skipped): cat-5->cat-0, cat-0->cat-7,
camel-01->camel-05 (quote them in a shell: --pairs 'cat-0->cat-7').

Measures, for a sequence of frames at times t_0 = 0 < ... < t_K = 1:

volume   max over t of |V(t) - Vlin(t)| / Vlin(t), Vlin(t) = (1 - t) V(0) + t V(1),
         V the enclosed (signed) volume of the surface, or on the tet mesh the sum of the
         tets' volumes.
wobble   mean over edges of ( sum_i |l(t_{i+1}) - l(t_i)| - |l(1) - l(0)| ), divided by the
         mean edge length of the source: how much edge lengths travel beyond their net change
         (0 for monotonic lengths); on the tet mesh over the tets' edges.

Two modes.

Comparison (default): per pair, plain linear vertex blending, this engine
(``core.morph_surface``, default settings, the default cache) with both interpolations over
the frames and at t = k/6 and, on cat-5 -> cat-0, the frames of a public as-rigid-as-possible
surface morph (Liu, Yan, Martin 2011) stored in ``../shared/data/cat/arap_surface_morph_5to0/``.

``--fresh N``: per pair and resolution, N runs of ``core.morph_surface``, each with its own
empty temporary cache, so that the mesher makes a new tet mesh every time (the default
lattice makes the same one; ``--mesher ftetwild`` a different one each time), and for each run:
the surface figures; the tet-mesh figures of the same morph (``core.morph_tets`` on
``r.tet_mesh`` with its automatic frame, on the tets not inverted in the fitted target); the
target fit (residual max / rms in % of the diagonal, smallest volume ratio, inverted tets,
tets left out of the solve); warnings; the time of the call. Prints min / median / worst over
the N runs as best / median / worst (best: the smallest, worst: the largest; for the volume
ratio the other way round). Tets crushed on the way are in the warnings. Then the spread:
the largest distance of a vertex between the frames of two of the runs at the same t (in % of
the diagonal; the worst pair of runs): how much the morph depends on the tet mesh.

Usage: python bench/bench_quality.py [--fresh N] [--resolution R [R ...]] [--pairs 'P' ...]
                                     [--interpolation linear|length] [--frames 31]
                                     [--mesher lattice|ftetwild]
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DATA = ROOT / ".." / "shared" / "data"

from strain_morph import core  # noqa: E402
from strain_morph.core import surface as _surface  # noqa: E402
from strain_morph.core.meshes import orient_tets  # noqa: E402
from strain_morph.core.strain import signed_volumes  # noqa: E402
from strain_morph.core.surface_layer import enclosed_volume  # noqa: E402

PAIRS = {
    "cat-5->cat-0": ("cat/cat-5.off", "cat/cat-0.off", "cat/arap_surface_morph_5to0"),
    "cat-0->cat-7": ("cat/cat-0.off", "cat/cat-7.off", None),
    "camel-01->camel-05": ("camel/camel-01.off", "camel/camel-05.off", None),
}
#: Published figures on the same pairs and measures (volume, wobble).
REFERENCES = {
    "cat-5->cat-0": "linear 37% / 0.33, peer ARAP 2.8% / 0.029, Morphomatics DifferentialCoords 1.43% / 0.0071",
    "cat-0->cat-7": "Morphomatics DifferentialCoords 2.3% / 0.026",
    "camel-01->camel-05": "Morphomatics DifferentialCoords 0.14% / 0.0027",
}


def read_pair(source, target):
    """(source points, target points, faces) of two OFF files under ``DATA``; None when the
    data is absent (a message says so)."""
    if not DATA.is_dir():
        print(f"no data at {DATA}: nothing to measure")
        return None
    src, faces = read_off(DATA / source)
    dst, _ = read_off(DATA / target)
    return src, dst, faces


def read_off(path):
    with open(path) as f:
        tokens = f.read().split()
    assert tokens[0] == "OFF"
    nv, nf = int(tokens[1]), int(tokens[2])
    pts = np.array(tokens[4:4 + 3 * nv], float).reshape(nv, 3)
    rest = np.array(tokens[4 + 3 * nv:4 + 3 * nv + 4 * nf], np.int64).reshape(nf, 4)
    assert np.all(rest[:, 0] == 3)
    return pts, rest[:, 1:]


def tet_volume(frames, tets):
    """(k,) total signed volume of the tets in each frame (k, p, 3)."""
    return np.array([signed_volumes(X, tets).sum() for X in frames])


def edges_of(faces):
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    return np.unique(e, axis=0)


def tet_edges(tets):
    pairs = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
    e = np.sort(np.concatenate([tets[:, list(p)] for p in pairs]), axis=1)
    return np.unique(e, axis=0)


def deviation_from_linear(times, V):
    lin = (1 - times) * V[0] + times * V[-1]
    return float(np.max(np.abs(V - lin) / np.abs(lin)))


def volume_deviation(times, frames, faces):
    return deviation_from_linear(times, np.array([enclosed_volume(X, faces) for X in frames]))


def edge_wobble(frames, e):
    L = np.linalg.norm(frames[:, e[:, 0]] - frames[:, e[:, 1]], axis=2)  # (k, edges)
    travel = np.abs(np.diff(L, axis=0)).sum(axis=0) - np.abs(L[-1] - L[0])
    return float(travel.mean() / L[0].mean())


def wobble(frames, faces):
    return edge_wobble(frames, edges_of(faces))


def linear_frames(src, dst, times):
    return (1 - times)[:, None, None] * src + times[:, None, None] * dst


def row(name, times, frames, faces):
    return name, volume_deviation(times, frames, faces), wobble(frames, faces)


def load_pair(name):
    s, d, peer = PAIRS[name]
    if not (DATA / s).is_file() or not (DATA / d).is_file():
        return None
    src, faces = read_off(DATA / s)
    dst, faces1 = read_off(DATA / d)
    assert np.array_equal(faces, faces1)
    return src, dst, faces, (DATA / peer if peer else None)


# ------------------------------------------------------------------------------ comparison


def compare(label, frames_n, resolution, mesher=core.DEFAULT_MESHER):
    src, dst, faces, peer_dir = load_pair(label)
    times = np.linspace(0.0, 1.0, frames_n)
    peer_times = np.arange(7) / 6.0
    rows = []
    rows.append(row(f"linear blending ({frames_n} frames)", times, linear_frames(src, dst, times), faces))
    rows.append(row("linear blending (t = k/6)", peer_times, linear_frames(src, dst, peer_times), faces))
    runs = {}
    for interp in ("linear", "length"):
        t0 = time.time()
        r = core.morph_surface(src, dst, faces, times, resolution=resolution, interpolation=interp,
                               mesher=mesher)
        runs[interp] = (time.time() - t0, r)
        rows.append(row(f"strain morph, {interp} ({frames_n} frames)", times, r.frames, faces))
        r6 = core.morph_surface(src, dst, faces, peer_times, resolution=resolution, interpolation=interp,
                                mesher=mesher)
        rows.append(row(f"strain morph, {interp} (t = k/6)", peer_times, r6.frames, faces))
    secs, r = runs["linear"]
    if peer_dir is not None and peer_dir.is_dir():
        names = ["0.167", "0.333", "0.5", "0.667", "0.833"]
        mids = [read_off(peer_dir / f"cat-5to0-t{s}.off")[0] for s in names]
        peer = np.stack([src] + mids + [dst])
        rows.append(row("peer ARAP surface morph (t = k/6)", peer_times, peer, faces))
    res = "default" if resolution is None else f"{resolution:g}"
    print(f"\n{label} (resolution {res}): {len(src)} vertices, {len(faces)} faces; strain morph took "
          f"{secs:.1f} s (fit: {r.fit['inverted_initial']} inverted tets before relaxing, "
          f"{r.fit['inverted']} after, residual max {100 * r.fit['residual_max']:.2f}% / rms "
          f"{100 * r.fit['residual_rms']:.3f}% of the diagonal; {len(r.tet_mesh[0])} tet vertices, "
          f"{len(r.tet_mesh[1])} tets)")
    for w in r.warnings:
        print("  warning:", w)
    print(f"| {'method':44s} | {'volume dev.':>12s} | {'wobble':>8s} |")
    print(f"|{'-' * 46}|{'-' * 14}|{'-' * 10}|")
    for name, v, w in rows:
        print(f"| {name:44s} | {100 * v:11.2f}% | {w:8.4f} |")
    print("reference:", REFERENCES[label])
    return rows


# ------------------------------------------------------------------------------ fresh runs

#: (key, label, format, worst is the smallest)
FIGURES = [
    ("volume", "surface: volume dev. (%)", "{:.2f}", False),
    ("wobble", "surface: wobble", "{:.4f}", False),
    ("tet_volume", "tet mesh: volume dev. (%)", "{:.2f}", False),
    ("tet_wobble", "tet mesh: wobble", "{:.5f}", False),
    ("residual_max", "fit: residual max (% of diag.)", "{:.2f}", False),
    ("residual_rms", "fit: residual rms (% of diag.)", "{:.3f}", False),
    ("min_volume_ratio", "fit: min volume ratio", "{:.3f}", True),
    ("inverted", "fit: inverted tets", "{:.0f}", False),
    ("left_out", "fit: tets left out of the solve", "{:.0f}", False),
    ("warnings", "warnings", "{:.0f}", False),
    ("seconds", "time, empty cache (s)", "{:.1f}", False),
]


def fresh_run(src, dst, faces, times, resolution, interpolation, volume="linear",
              mesher=core.DEFAULT_MESHER):
    """One morph_surface call on a new tet mesh, and the same morph measured on the tet mesh."""
    with tempfile.TemporaryDirectory(prefix="bench-quality-") as cache:
        t0 = time.time()
        r = core.morph_surface(src, dst, faces, times, resolution=resolution,
                               interpolation=interpolation, volume=volume, cache_dir=cache,
                               mesher=mesher)
        seconds = time.time() - t0
    P, T, Q = r.tet_mesh
    ok = signed_volumes(Q, T) * np.sign(signed_volumes(P, T)) > 0  # none inverted in the target
    tets = orient_tets(P, T[ok])
    rt = core.morph_tets(P, tets, Q, times, interpolation=interpolation, volume=volume)
    # what morph_surface leaves out of its solve: tets inverted in the fitted target, and
    # those the fit repaired unless leaving them out would cut the mesh
    repaired = np.zeros(len(T), bool)
    repaired[np.asarray(r.fit.get("repaired_tets", []), np.int64)] = True
    kept = _surface._without(ok, repaired, T, len(P))
    return dict(
        volume=100 * volume_deviation(times, r.frames, faces),
        wobble=wobble(r.frames, faces),
        tet_volume=100 * deviation_from_linear(times, tet_volume(rt.frames, tets)),
        tet_wobble=edge_wobble(rt.frames, tet_edges(tets)),
        residual_max=100 * r.fit["residual_max"],
        residual_rms=100 * r.fit["residual_rms"],
        min_volume_ratio=r.fit["min_volume_ratio"],
        inverted=r.fit["inverted"],
        left_out=int(np.sum(~kept)),
        warnings=len(r.warnings),
        seconds=seconds,
        tet_points=len(P), tets=len(T),
        warning_texts=list(r.warnings) + [f"(tet mesh) {w}" for w in rt.warnings],
        frames=r.frames,
    )


def fresh(label, n, frames_n, resolution, interpolation, volume="linear",
          mesher=core.DEFAULT_MESHER):
    src, dst, faces, _ = load_pair(label)
    times = np.linspace(0.0, 1.0, frames_n)
    res = "default" if resolution is None else f"{resolution:g}"
    print(f"\n{label}, resolution {res}, {mesher} mesher, {interpolation} interpolation, "
          f"volume {volume}, "
          f"{frames_n} frames, {n} fresh tet meshes ({len(src)} vertices, {len(faces)} faces)",
          flush=True)
    runs = []
    for i in range(n):
        f = fresh_run(src, dst, faces, times, resolution, interpolation, volume, mesher)
        runs.append(f)
        print(f"  run {i + 1}: {f['tet_points']} tet vertices, {f['tets']} tets; surface "
              f"{f['volume']:.2f}% / {f['wobble']:.4f}, tet mesh {f['tet_volume']:.2f}% / "
              f"{f['tet_wobble']:.5f}; {f['seconds']:.1f} s", flush=True)
        for w in f["warning_texts"]:
            print(f"    warning: {w}")
    diag = float(np.linalg.norm(src.max(axis=0) - src.min(axis=0)))
    spread = max((np.linalg.norm(a["frames"] - b["frames"], axis=2).max() / diag
                  for i, a in enumerate(runs) for b in runs[i + 1:]), default=0.0)
    lin = linear_frames(src, dst, times)
    print(f"spread between the {n} runs' frames: {100 * spread:.2f}% of the diagonal (largest "
          "distance of a vertex at the same t, worst pair)")
    print(f"| {'measure':32s} | {'best':>8s} | {'median':>8s} | {'worst':>8s} |")
    print(f"|{'-' * 34}|{'-' * 10}|{'-' * 10}|{'-' * 10}|")
    for key, name, fmt, low_is_worse in FIGURES:
        v = np.array([f[key] for f in runs], float)
        worst = v.min() if low_is_worse else v.max()
        best = v.max() if low_is_worse else v.min()
        cells = [fmt.format(x) for x in (best, float(np.median(v)), worst)]
        print(f"| {name:32s} | {cells[0]:>8s} | {cells[1]:>8s} | {cells[2]:>8s} |")
    print(f"linear blending: {100 * volume_deviation(times, lin, faces):.2f}% / {wobble(lin, faces):.4f}; "
          f"reference: {REFERENCES[label]}")
    return runs


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=31, help="frames from t = 0 to 1 (default 31)")
    ap.add_argument("--fresh", type=int, default=None, metavar="N",
                    help="min / median / worst over N fresh tet meshes per pair and resolution")
    ap.add_argument("--resolution", type=float, nargs="+", default=[None], metavar="R",
                    help="tet resolutions to sweep (default: the engine's)")
    ap.add_argument("--pairs", nargs="+", choices=list(PAIRS), default=list(PAIRS), metavar="P",
                    help=f"pairs to measure, of {', '.join(PAIRS)} (default all)")
    ap.add_argument("--interpolation", choices=["linear", "length"], default="linear",
                    help="strain interpolation of the --fresh runs (default linear)")
    ap.add_argument("--volume", choices=["linear", "strain"], default="linear",
                    help="what the --fresh runs' volume term aims at (default linear)")
    ap.add_argument("--mesher", choices=core.MESHERS, default=core.DEFAULT_MESHER,
                    help=f"the volume mesher (default {core.DEFAULT_MESHER}, the engine's)")
    a = ap.parse_args(argv)
    if a.fresh is not None and a.fresh < 1:
        ap.error("--fresh takes a positive number of runs")
    if not DATA.is_dir():
        print(f"no data at {DATA}: nothing to measure")
        return
    for label in a.pairs:
        if load_pair(label) is None:
            print(f"\n{label}: data missing in {DATA}, skipped")
            continue
        for res in a.resolution:
            if a.fresh is None:
                compare(label, a.frames, res, a.mesher)
            else:
                fresh(label, a.fresh, a.frames, res, a.interpolation, a.volume, a.mesher)


if __name__ == "__main__":
    main()
