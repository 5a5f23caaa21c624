"""Ray to nearest vertex of the hit face: the maths behind the Pick operator.

Plain numpy, no bpy, so it is tested without Blender. The operator
(``blender/anchor_ops.py``) casts the mouse ray into the source object's space
and hands this function the evaluated mesh (modifiers applied, as the user sees
it) as arrays.
"""

import numpy as np


def nearest_vertex_on_ray(origin, direction, co, tris, tri_polygon=None,
                          poly_loop_start=None, poly_loop_total=None, loop_vertex=None):
    """The vertex of the first face hit by a ray that lies nearest the hit point.

    origin, direction : (3,) float, the ray in the mesh's coordinates (direction
    need not be unit); co : (n, 3) float vertex positions; tris : (t, 3) int
    triangles (Blender's loop triangles); tri_polygon : (t,) int polygon of
    each triangle, or None when the triangles are the faces; poly_loop_start,
    poly_loop_total : (p,) int and loop_vertex : (l,) int describe the
    polygons (Blender's ``polygons`` and ``loops``), so the nearest vertex is
    taken over the whole hit polygon, not just its triangle.

    Returns ``(vertex, hit_point, polygon)`` with ``vertex`` an int index,
    ``hit_point`` (3,) float64 and ``polygon`` the hit face index, or None
    when the ray (a half line starting at ``origin``) misses every face.
    Faces are hit from both sides.
    """
    origin = np.asarray(origin, float)
    direction = np.asarray(direction, float)
    co = np.asarray(co, float)
    tris = np.asarray(tris, np.int64).reshape(-1, 3)
    if len(tris) == 0 or not np.any(direction):
        return None
    p0, p1, p2 = co[tris[:, 0]], co[tris[:, 1]], co[tris[:, 2]]
    # Moeller-Trumbore, vectorized over all triangles
    e1 = p1 - p0
    e2 = p2 - p0
    pvec = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, pvec)
    scale = np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1) * np.linalg.norm(direction)
    ok = np.abs(det) > 1e-12 * np.maximum(scale, 1e-300)
    inv = np.zeros_like(det)
    inv[ok] = 1.0 / det[ok]
    tvec = origin - p0
    u = np.einsum("ij,ij->i", tvec, pvec) * inv
    qvec = np.cross(tvec, e1)
    v = (qvec @ direction) * inv
    dist = np.einsum("ij,ij->i", e2, qvec) * inv
    eps = 1e-9
    hit = ok & (u >= -eps) & (v >= -eps) & (u + v <= 1 + eps) & (dist >= 0)
    if not hit.any():
        return None
    candidates = np.flatnonzero(hit)
    tri = int(candidates[np.argmin(dist[candidates])])
    point = origin + dist[tri] * direction
    if tri_polygon is None or poly_loop_start is None:
        polygon = tri
        verts = tris[tri]
    else:
        polygon = int(np.asarray(tri_polygon)[tri])
        start = int(np.asarray(poly_loop_start)[polygon])
        total = int(np.asarray(poly_loop_total)[polygon])
        verts = np.asarray(loop_vertex, np.int64)[start:start + total]
    nearest = int(verts[np.argmin(np.linalg.norm(co[verts] - point, axis=1))])
    return nearest, point, polygon
