"""Checks of the arrays given to the core: vertex positions, faces and tets, times and
anchors, each refusing bad input with a MorphError that names the argument and the problem."""

import numpy as np

from .errors import MorphError


def check_cells(cells, n, corners, *, name, cell, distinct=True, hint=""):
    """Validated (m, corners) int64 vertex indices of faces or tets into ``n`` vertices.

    cells : array-like; corners : 3 (triangles) or 4 (tets); name : the argument's name
    and cell : one element's name ("face", "tetrahedron"), for the messages; distinct :
    refuse an element that repeats a vertex; hint : appended to the shape message.
    Integer-valued floats are accepted; anything else raises MorphError naming the
    first bad element.
    """
    arr = np.asarray(cells)
    if arr.ndim != 2 or arr.shape[1] != corners:
        rows = "f" if corners == 3 else "m"
        raise MorphError(f"{name} must be an ({rows}, {corners}) array, got shape {arr.shape}{hint}")
    if len(arr) == 0:
        raise MorphError(f"{name} is empty")
    if not np.issubdtype(arr.dtype, np.integer):
        if not np.issubdtype(arr.dtype, np.number) or not np.all(np.isfinite(arr)) \
                or np.any(arr != np.round(arr)):
            raise MorphError(f"{name} must hold integer vertex indices")
    arr = arr.astype(np.int64)
    out = np.any((arr < 0) | (arr >= n), axis=1)
    if np.any(out):
        i = int(np.argmax(out))
        raise MorphError(f"{cell} {i} {arr[i].tolist()} has a vertex index out of range 0..{n - 1}")
    if distinct:
        s = np.sort(arr, axis=1)
        rep = np.any(s[:, 1:] == s[:, :-1], axis=1)
        if np.any(rep):
            i = int(np.argmax(rep))
            raise MorphError(f"{cell} {i} {arr[i].tolist()} repeats a vertex")
    return arr


def check_points(a, name):
    """Vertex positions as an (n, 3) float array, n > 0; MorphError naming ``name`` otherwise."""
    try:
        arr = np.asarray(a, dtype=float)
    except (TypeError, ValueError) as exc:
        raise MorphError(f"{name} must be an (n, 3) array of vertex positions") from exc
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise MorphError(f"{name} must have shape (n, 3), got {arr.shape}")
    if len(arr) == 0:
        raise MorphError(f"{name} has no vertices")
    bad = ~np.all(np.isfinite(arr), axis=1)
    if np.any(bad):
        raise MorphError(f"{name} has NaN or infinite coordinates (first at vertex {int(np.argmax(bad))})")
    return arr


def check_times(times):
    """Requested times as a (k,) float array; MorphError unless finite, non-empty and sorted."""
    try:
        times = np.asarray(times, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise MorphError("times must be a sequence of numbers") from exc
    if len(times) == 0:
        raise MorphError("no times requested")
    if not np.all(np.isfinite(times)):
        raise MorphError("times must be finite numbers")
    if np.any(np.diff(times) < 0):
        raise MorphError("times must be sorted in increasing order")
    return times


def check_anchors(anchors, n, what="vertex"):
    """Three distinct in-range indices (A, B, C) as a tuple; MorphError otherwise."""
    try:
        a = np.asarray(anchors).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise MorphError(f"anchors must be three {what} indices (A, B, C)") from exc
    if a.size != 3 or not np.issubdtype(a.dtype, np.number) or not np.all(a == np.round(a)):
        raise MorphError(f"anchors must be three {what} indices (A, B, C)")
    a = a.astype(np.int64)
    if np.any((a < 0) | (a >= n)):
        raise MorphError(f"anchor indices {a.tolist()} are out of range 0..{n - 1}")
    if len(set(a.tolist())) < 3:
        raise MorphError(f"anchors {a.tolist()} must be three different vertices")
    return tuple(int(v) for v in a)
