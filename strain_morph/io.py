"""Mesh and point-cache files for the command line (not used by the Blender add-on).

Reading goes through meshio (OBJ, PLY, OFF, STL and the other formats it knows; install it with
``pip install meshio`` or the ``cli`` extra). Polygons are fan-triangulated. meshio's OFF reader
only accepts triangles: OFF files with quads or larger polygons, which it rejects, are read by a
minimal OFF reader here. For OBJ, normals and texture coordinates are dropped before meshio
parses the file (its reader rejects files with per-corner normals, as Blender writes them). Vertex order is kept as in the file, so two consistent meshes stay
consistent.

Writing: Wavefront OBJ (``write_obj``) and the PC2 point cache that Blender's Mesh Cache
modifier plays (``write_pc2``; layout: 12 bytes ``b"POINTCACHE2\\0"``, int32 version 1, int32
number of points, float32 start frame, float32 sample rate, int32 number of samples, then
``samples * points * 3`` float32, all little-endian).
"""

from __future__ import annotations

import io
import os
import struct
from pathlib import Path

import numpy as np

from .core.errors import MorphError

__all__ = ["read_mesh", "write_obj", "write_pc2", "read_pc2"]

_PC2_MAGIC = b"POINTCACHE2\0"
_PC2_HEADER = struct.Struct("<12siiffi")


def read_mesh(path):
    """Read a surface mesh.

    Returns ``points`` (n, 3) float64 and ``faces`` (f, 3) int64 (polygons fan-triangulated, in
    file order). Raises FileNotFoundError for a missing file and MorphError for a file that
    cannot be read or holds no polygons.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    try:
        import meshio
    except ImportError:
        raise MorphError("reading mesh files needs meshio: pip install meshio") from None
    try:
        mesh = _meshio_read(meshio, path)
    except meshio.ReadError as exc:
        if path.suffix.lower() == ".off":
            points, polygons = _read_off_polygons(path)
        else:
            raise MorphError(f"{path}: cannot read this mesh file ({exc})") from None
    except (ValueError, IndexError, KeyError, UnicodeDecodeError) as exc:
        if path.suffix.lower() == ".off":
            points, polygons = _read_off_polygons(path)
        else:
            raise MorphError(f"{path}: cannot read this mesh file ({exc})") from None
    else:
        points = np.asarray(mesh.points, dtype=np.float64)
        polygons = []
        for block in mesh.cells:
            if block.type in ("triangle", "quad") or block.type.startswith("polygon"):
                polygons.append(np.asarray(block.data, dtype=np.int64))
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise MorphError(f"{path}: points must be 3D, got shape {points.shape}")
    if points.shape[1] == 2:
        points = np.column_stack([points, np.zeros(len(points))])
    faces = _fan_triangulate(polygons)
    if len(faces) == 0:
        raise MorphError(f"{path}: the file holds no faces (a surface mesh is needed)")
    if faces.min() < 0 or faces.max() >= len(points):
        raise MorphError(f"{path}: a face refers to a vertex that does not exist")
    return points, faces


def _meshio_read(meshio, path):
    """meshio.read, without its habit of printing and calling sys.exit on a file it cannot
    parse: the formats used here are passed as open buffers, which meshio reads without that.
    meshio's OBJ reader also rejects files whose normal or texture-coordinate count differs from
    the vertex count, which is what Blender and most tools write (one per face corner); only
    positions and faces are needed, so the vn/vt/vp lines are dropped first."""
    suffix = path.suffix.lower()
    if suffix == ".obj":
        with open(path, "r", encoding="utf-8", errors="replace") as fh:
            kept = [ln for ln in fh if not ln.lstrip().startswith(("vn", "vt", "vp"))]
        return meshio.read(io.StringIO("".join(kept)), file_format="obj")
    if suffix == ".off":
        with open(path, "r", encoding="utf-8", errors="replace") as fh:
            return meshio.read(fh, file_format="off")
    if suffix == ".ply":
        with open(path, "rb") as fh:
            return meshio.read(fh, file_format=suffix[1:])
    try:
        return meshio.read(str(path))
    except SystemExit:
        raise meshio.ReadError("meshio cannot read this file") from None


def _fan_triangulate(polygons):
    """List of (f_i, k_i) int arrays -> (f, 3) int64 fans (v0, vj, vj+1), in order."""
    tris = []
    for poly in polygons:
        poly = np.asarray(poly, dtype=np.int64)
        if poly.ndim != 2 or poly.shape[1] < 3 or len(poly) == 0:
            continue
        k = poly.shape[1]
        j = np.arange(1, k - 1)
        tris.append(np.stack([np.repeat(poly[:, :1], k - 2, axis=1), poly[:, j], poly[:, j + 1]],
                             axis=-1).reshape(-1, 3))
    if not tris:
        return np.zeros((0, 3), dtype=np.int64)
    return np.concatenate(tris)


def _read_off_polygons(path):
    """OFF with arbitrary polygons (meshio reads only triangle OFF files).

    Returns points (n, 3) and a list of (f_k, k) polygon arrays: runs of equal size, in file
    order. Values after a face's indices (colours) are ignored."""
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise MorphError(f"{path}: cannot read ({exc})") from None
    lines = [ln.split("#", 1)[0].split() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln]
    try:
        if not lines or lines[0][0].upper() != "OFF":
            raise ValueError("the file does not start with OFF")
        head = lines[0][1:] if len(lines[0]) > 1 else lines[1]
        body = lines[1:] if len(lines[0]) > 1 else lines[2:]
        nv, nf = int(head[0]), int(head[1])
        if len(body) < nv + nf:
            raise ValueError("fewer lines than the header's vertex and face counts")
        points = np.array([ln[:3] for ln in body[:nv]], dtype=np.float64)
        runs = []
        for ln in body[nv:nv + nf]:
            k = int(ln[0])
            idx = [int(t) for t in ln[1:1 + k]]
            if len(idx) != k:
                raise ValueError(f"a face line lists fewer than its {k} vertices")
            if runs and len(runs[-1][0]) == k:
                runs[-1].append(idx)
            else:
                runs.append([idx])
    except (ValueError, IndexError) as exc:
        raise MorphError(f"{path}: cannot read this OFF file ({exc})") from None
    return points, [np.asarray(r, dtype=np.int64) for r in runs]


def write_obj(path, points, faces):
    """Write a Wavefront OBJ with vertices ``points`` (n, 3) and triangles ``faces`` (f, 3)."""
    points = np.asarray(points, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    buf = io.StringIO()
    buf.write("# written by strain_morph\n")
    np.savetxt(buf, points, fmt="v %.9g %.9g %.9g")
    np.savetxt(buf, faces + 1, fmt="f %d %d %d")
    tmp = f"{path}.part"
    with open(tmp, "w", encoding="ascii", newline="\n") as fh:
        fh.write(buf.getvalue())
    os.replace(tmp, path)


def write_pc2(path, frames, *, start=0.0, sample_rate=1.0):
    """Write frames (k, n, 3) as a PC2 point cache (Blender's Mesh Cache modifier format).

    ``start`` is the first frame number and ``sample_rate`` the frames between samples, as
    stored in the header (Blender uses them only in its "seconds" time mode)."""
    frames = np.asarray(frames, dtype="<f4")
    if frames.ndim != 3 or frames.shape[2] != 3:
        raise MorphError(f"frames must have shape (k, n, 3), got {frames.shape}")
    k, n, _ = frames.shape
    tmp = f"{path}.part"
    with open(tmp, "wb") as fh:
        fh.write(_PC2_HEADER.pack(_PC2_MAGIC, 1, n, float(start), float(sample_rate), k))
        fh.write(np.ascontiguousarray(frames).tobytes())
    os.replace(tmp, path)


def read_pc2(path):
    """Read a PC2 point cache: frames (k, n, 3) float32."""
    path = Path(path)
    with open(path, "rb") as fh:
        head = fh.read(_PC2_HEADER.size)
        if len(head) < _PC2_HEADER.size:
            raise MorphError(f"{path}: too short for a PC2 file")
        magic, version, n, _start, _rate, k = _PC2_HEADER.unpack(head)
        if magic != _PC2_MAGIC:
            raise MorphError(f"{path}: not a PC2 file (bad signature)")
        if version != 1 or n < 0 or k < 0:
            raise MorphError(f"{path}: unsupported PC2 header (version {version})")
        data = np.frombuffer(fh.read(), dtype="<f4")
    if data.size != k * n * 3:
        raise MorphError(f"{path}: PC2 data holds {data.size} values, the header says "
                         f"{k} x {n} x 3")
    return data.reshape(k, n, 3).astype(np.float32)
