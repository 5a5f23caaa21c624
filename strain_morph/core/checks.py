"""Checks of index arrays given to the core: faces and tets, each a clear MorphError."""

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
