"""The OBJ files of the bundled pairs (assets/<pair>/source.obj, target.obj): text and reading.

OBJ axes: files use the OBJ convention (Y up), i.e. file ``(x, y, z)`` = Blender ``(x, z, -y)``,
so Blender's OBJ importer with its default settings (forward -Z, up Y) shows the models upright.
:func:`obj_text` takes points in Blender axes and :func:`read_obj` converts back to them.
"""

from pathlib import Path

import numpy as np


def _to_obj_axes(p):
    return np.stack([p[:, 0], p[:, 2], -p[:, 1]], axis=1)


def _from_obj_axes(p):
    return np.stack([p[:, 0], -p[:, 2], p[:, 1]], axis=1)


def obj_text(points, faces, name):
    """OBJ text of a mesh in Blender axes. points : (n, 3); faces : polygons (index tuples)."""
    p = np.round(_to_obj_axes(np.asarray(points, float)), 6) + 0.0  # no "-0.000000"
    lines = ["# Strain Morph demo asset (see assets/README.md)", f"o {name}"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in p]
    lines += ["f " + " ".join(str(int(i) + 1) for i in f) for f in faces]
    return "\n".join(lines) + "\n"


def read_obj(path):
    """Read an OBJ written by :func:`obj_text` (or any plain v/f OBJ).

    Returns points : (n, 3) float64 in Blender axes and faces : list of tuples
    of 0-based vertex indices (texture/normal indices are dropped).
    """
    pts, faces = [], []
    for line in Path(path).read_text().splitlines():
        if line.startswith("v "):
            pts.append([float(t) for t in line.split()[1:4]])
        elif line.startswith("f "):
            faces.append(tuple(int(t.split("/")[0]) - 1 for t in line.split()[1:]))
    return _from_obj_axes(np.array(pts, dtype=float).reshape(-1, 3)), faces
