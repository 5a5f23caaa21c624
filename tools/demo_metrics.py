"""The demo's measures: linear blending, volume deviations, the strain curve of the tip tet.

numpy and the core only (no bpy, no matplotlib), so tests check them directly.
"""

import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
for _p in (REPO, REPO / "tools"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

import make_assets  # noqa: E402  (tools/make_assets.py)
from strain_morph import core  # noqa: E402
from strain_morph.core.strain import signed_volumes  # noqa: E402
from strain_morph.core.surface_layer import enclosed_volume  # noqa: E402

#: Strain component names in the core's order (paper eq. 1).
COMPONENTS = ("ε_x", "ε_y", "ε_z", "γ_yz", "γ_zx", "γ_xy")


def linear_blend(source, target, times):
    """What shape keys do: ``(1 - t) source + t target``.

    source, target : (n, 3); times : (k,). Returns (k, n, 3).
    """
    t = np.asarray(times, dtype=float)[:, None, None]
    return (1.0 - t) * np.asarray(source, float)[None] + t * np.asarray(target, float)[None]


def volume_deviation(rest, tets, goal, frames, times):
    """How far the volumes of a morph stray from the straight path between the ends.

    rest, goal : (n, 3) tet-mesh vertices of source and target; tets : (m, 4);
    frames : (k, n, 3) the morph; times : (k,). The reference volume of each
    element at time t is ``(1 - t) v0 + t v1``. Returns a dict:
    ``total`` max over t of |V(t) / Vref(t) - 1| for the whole body,
    ``element`` max over t of the volume-weighted mean of |v(t) / vref(t) - 1|,
    ``worst`` the smallest v(t) / vref(t) of any element at any time
    (<= 0 means inverted elements).
    """
    v0 = signed_volumes(rest, tets)
    v1 = signed_volumes(goal, tets)
    total, element, worst = 0.0, 0.0, np.inf
    for t, X in zip(times, frames):
        ref = (1.0 - t) * v0 + t * v1
        v = signed_volumes(X, tets)
        total = max(total, abs(v.sum() / ref.sum() - 1.0))
        ratio = v / ref
        element = max(element, float(np.sum(np.abs(ratio - 1.0) * ref) / ref.sum()))
        worst = min(worst, float(ratio.min()))
    return {"total": float(total), "element": float(element), "worst": float(worst)}


def tip_tet(pair):
    """Index of a tetrahedron near the tip: in the last layer, closest to the axis.

    pair : a :class:`make_assets.Pair` with ``tets``, ``rest``, ``axis_param``.
    """
    s = pair.axis_param[pair.tets].mean(axis=1)
    last = np.flatnonzero(s >= s.max() - 1e-12)
    # distance of the centroid from the axis, measured in the rest shape's
    # cross-section: the axis is the line through the cross-section centres.
    c = pair.rest[pair.tets[last]].mean(axis=1)
    tip_layer = pair.rest[pair.axis_param >= s.max() - 1e-12]
    centre = tip_layer.mean(axis=0)
    return int(last[np.argmin(np.linalg.norm(c - centre, axis=1))])


def strain_curve_data(pair_name="trunk", n_frames=21, *, pair=None, interpolation="linear",
                      anchors="base", progress=None, **grid):
    """The data of the strain-time plot (paper Fig. 3) and the volume deviations.

    Morphs the pair's tetrahedral grid with ``core.morph_tets`` (strain field)
    and with linear blending, at ``n_frames`` evenly spaced times in [0, 1],
    and measures the Green strain of the tip tetrahedron in every frame.
    ``grid`` goes to the pair's builder (e.g. ``n_along=12, n_cross=2``).
    anchors : "base" (A, B, C on the fixed end, :func:`make_assets.base_anchors`)
    or "auto" (the engine's choice). Strain and volume do not depend on it.

    Returns a dict: ``times`` (k,), ``tet`` int, ``linear`` (k, 6) and
    ``strain`` (k, 6) strain of that tet (core order, see :data:`COMPONENTS`),
    ``volume`` {"linear": dict, "strain": dict} from :func:`volume_deviation`,
    ``solve_seconds`` float, ``warnings`` list of str, ``n_vertices``, ``n_tets``.
    """
    if pair is None:
        pair = make_assets.build_pair(pair_name, **grid)
    if pair.tets is None:
        raise ValueError(f"pair {pair.name!r} has no tetrahedral grid to plot strain on")
    times = np.linspace(0.0, 1.0, n_frames)
    t0 = time.perf_counter()
    tet_anchors = None
    if anchors == "base" and pair.base_anchors is not None:
        tet_anchors = tuple(int(i) for i in pair.surface_index[pair.base_anchors])
    result = core.morph_tets(pair.rest, pair.tets, pair.goal, times, anchors=tet_anchors,
                             interpolation=interpolation, progress=progress)
    solve = time.perf_counter() - t0
    lin = linear_blend(pair.rest, pair.goal, times)
    k = tip_tet(pair)
    one = pair.tets[k:k + 1]

    def curve(frames):
        return np.array([core.green_strain(pair.rest, one, X)[0] for X in frames])

    return {
        "pair": pair.name,
        "times": times,
        "tet": k,
        "linear": curve(lin),
        "strain": curve(result.frames),
        "volume": {"linear": volume_deviation(pair.rest, pair.tets, pair.goal, lin, times),
                   "strain": volume_deviation(pair.rest, pair.tets, pair.goal,
                                              result.frames, times)},
        "solve_seconds": solve,
        "warnings": list(result.warnings),
        "n_vertices": len(pair.rest),
        "n_tets": len(pair.tets),
    }


def reversal(curve):
    """How far each column of ``curve`` (k, c) moves against its overall direction.

    Half of (total variation - |end - start|): 0 for a monotone curve, and for a
    curve that dips by d and comes back, d. Returns (c,) float.
    """
    c = np.asarray(curve, dtype=float)
    tv = np.abs(np.diff(c, axis=0)).sum(axis=0)
    return 0.5 * (tv - np.abs(c[-1] - c[0]))


def is_monotone(curve, tol):
    """True if no column of ``curve`` (k, c) reverses by more than ``tol`` (see reversal)."""
    return bool(np.all(reversal(curve) <= tol))


def closed_surface_volume(points, faces):
    """Volume enclosed by ``faces`` (core.surface_layer.enclosed_volume), or None.

    None unless ``faces`` are triangles forming a closed, consistently oriented
    surface (every directed edge once, its reverse once), e.g. for Suzanne.
    """
    if any(len(f) != 3 for f in faces):
        return None
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    if len(np.unique(E, axis=0)) != len(E) or set(map(tuple, E)) != set(map(tuple, E[:, ::-1])):
        return None
    return enclosed_volume(np.asarray(points, float), F)


def surface_volume_deviation(frames, faces, times):
    """max over t of |V(t) / ((1-t) V0 + t V1) - 1| for closed triangle surfaces, else None."""
    vols = [closed_surface_volume(X, faces) for X in frames]
    if vols[0] is None:
        return None
    v0, v1 = vols[0], vols[-1]
    return max(abs(v / ((1 - t) * v0 + t * v1) - 1.0) for v, t in zip(vols, times))
