"""Surface detail on top of the volume solve: a gradient-domain layer.

The tet mesh carries the shape at the scale of its tetrahedra; what a surface does
below that scale (a thin tail, an ear, a paw the coarse tets cannot follow) it
carries only as a residual. This layer gives the surface its own interpolation of
what the volume does not carry, and keeps the volume's answer for the rest.

Per triangle ``f``: ``D_f`` maps the source triangle's frame (two edges and the scaled
normal) to the target's; ``Q_f(t)`` is the rotation the volume solve gives the
triangle at time t (the smooth frame field of the tet mesh, see ``surface``). At
t = 1 the triangle still needs ``Q_f(1)^T D_f = dR_f dS_f`` (polar decomposition):
a residual rotation and stretch measured against the volume's frame field, never
against the fitted embedded surface (which can fold where the tets do not follow).
The tet mesh carries the large turns, so the residual rotation is the local misfit and
is taken as the shortest one (growing a branch choice over the surface instead spreads
one wrong choice across a whole region where the misfit is noisy; measured on the cat).
At time t the triangle's deformation is ::

    D_f(t) = Q_f(t) exp(t log dR_f) ((1 - t) I + t dS_f)

and the surface is the least-squares fit of those gradients, placed by the volume
solve's surface ``p(t)``::

    x(t) = argmin  sum_f A_f |grad x - D_f(t) grad x0|^2 + sum_i a_i / s^2 |x_i - p_i(t)|^2

(A_f triangle areas, a_i vertex areas, s the size of the shape: the second term only
fixes the placement and the shape's coarsest modes; everything finer comes from the
gradients).

The rotations ``Q_f(t) exp(t log dR_f)`` are each triangle's own: where the residual
rotations of neighbouring triangles differ (a strongly stretched patch, whose polar rotations
are far apart), the gradients at time t do not fit together, and the least-squares surface
gives the edges between them lengths that dip and rise again on the way. So the rotations
are then fitted to the surface as well: ``ROTATION_FITS`` local/global steps (Sorkine and
Alexa 2007) keep the interpolated stretch ``U_f(t) = (1 - t) I + t dS_f`` and replace each
rotation by the one nearest to the triangle's current frame map times ``U_f(t)^T`` (its
edges and normal, :func:`triangle_frames`), then solve for the surface again. The volume's
rotations are the start, so the large turns stay the volume's; on the cats and the camel (and
in the tests) each step brought the edge lengths nearer the interpolated stretch's. At t = 0
and t = 1 the gradients fit together exactly and the steps change nothing. Every placement
meets the enclosed volume (one Lagrange multiplier, steps along K^-1 grad V on the cubic
constraint, the direction kept while it converges; ``FIT_VOLUME_RTOL`` of it before the last
placement, ``VOLUME_RTOL`` at it), so the steps are a fixed-point iteration of the
volume-constrained fit and more of them keep lowering its energy. The volume is given by the
caller: the straight line between the keys' volumes, or the volume the tets carry plus the
residual's share (``map_back``), or without one the volume of ``p(t)``.
Vertices ``held`` keep given positions (what is still: with automatic frames, the vertices
identical in every key, where they are) or the volume's answer, x_i = p_i(t).
One sparse factorization serves every frame. At t = 0 all D_f are the identity and
p = source; at t = 1 they are the target's gradients and p = target: both ends are
reproduced exactly.
"""

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from .meshes import vertex_areas
from .rotations import rotation_rows, rotation_vectors
from .strain import as_rows, cross3, det3, from_rows, inv3, polar_rotation, rows_product


def triangle_frames(points, faces, rows=False):
    """Frame of every triangle: (f, 3, 3) with columns e1, e2, n / sqrt|n| (``rows``: as rows
    (9, f), ``strain.as_rows``).

    points : (n, 3); faces : (f, 3). e1, e2 are the edges from the first corner and
    n = e1 x e2 (so the third column scales like a length).
    """
    if rows:
        x = np.ascontiguousarray(np.asarray(points, float).T)
        P = [x.take(faces[:, k], axis=1) for k in range(3)]
        e1, e2 = P[1] - P[0], P[2] - P[0]
        n = cross3(e1, e2, rows=True)
        n /= np.sqrt(np.maximum(np.sqrt(np.einsum("ij,ij->j", n, n)), 1e-300))
        out = np.empty((9, len(faces)))
        out[0::3], out[1::3], out[2::3] = e1, e2, n  # row 3 i + j: component i of column j
        return out
    P = points[faces]
    e1, e2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    n = np.cross(e1, e2)
    n = n / np.sqrt(np.maximum(np.linalg.norm(n, axis=1), 1e-300))[:, None]
    return np.stack([e1, e2, n], axis=2)


def triangle_gradient(points, faces):
    """Gradient operator of piecewise linear functions on a triangle mesh.

    points : (n, 3); faces : (f, 3). Returns (G, areas): G (3f, n) sparse with
    ``(G @ u).reshape(f, 3)[j]`` the gradient of the vertex function u on triangle j,
    and areas (f,).
    """
    P = points[faces]
    nrm = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    twice = np.maximum(np.linalg.norm(nrm, axis=1), 1e-300)
    N = nrm / twice[:, None]
    opposite = P[:, [2, 0, 1]] - P[:, [1, 2, 0]]                  # (f, 3 corners, 3)
    g = np.cross(N[:, None, :], opposite) / twice[:, None, None]  # grad of each hat function
    f = len(faces)
    rows = 3 * np.arange(f)[:, None, None] + np.arange(3)[None, None, :]
    rows = np.broadcast_to(rows, (f, 3, 3))
    cols = np.broadcast_to(faces[:, :, None], (f, 3, 3))
    G = sp.csr_matrix((g.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * f, len(points)))
    return G, 0.5 * twice


#: The rows (``strain.as_rows``) of the transposed matrices.
_TRANSPOSED = [0, 3, 6, 1, 4, 7, 2, 5, 8]

#: The layer's enclosed volume is met to this fraction of it, in at most this many steps.
VOLUME_RTOL = 1e-6
VOLUME_STEPS = 8
#: Local/global steps that fit the triangles' rotations to the surface (module docstring),
#: and the fraction of the volume met by the placements before the last one (every placement
#: meets it: the steps are then a fixed-point iteration of the volume-constrained fit, and
#: more of them keep lowering its energy).
ROTATION_FITS = 2
FIT_VOLUME_RTOL = 1e-4


class SurfaceLayer:
    """The gradient-domain layer of one surface morph (see the module docstring).

    source, target : (n, 3); faces : (f, 3); rotation_1 : (f, 3, 3), the volume's rotation
    of every triangle at t = 1; scale : the length above which the layer follows the volume
    solve's surface; held : (n,) bool, the vertices that keep ``held_at`` ((h, 3), their
    positions in every frame) or, without it, the volume's answer; rotation_fits : the
    local/global steps that fit the rotations to the surface (None: ``ROTATION_FITS``).
    """

    def __init__(self, source, target, faces, rotation_1, scale, held=None, held_at=None,
                 rotation_fits=None):
        self.source = np.asarray(source, float)
        self.faces = np.asarray(faces, np.int64)
        self.rotation_fits = ROTATION_FITS if rotation_fits is None else int(rotation_fits)
        # the source triangles' frames inverted, as rows: frame map = frames(x) @ this
        frames0 = triangle_frames(self.source, self.faces)
        # triangles of zero area (a collapsed edge) have no frame to invert; they carry no
        # weight in the fit, and keep the identity
        det0 = np.abs(det3(frames0))
        self.degenerate = ~(det0 > 1e-30 * max(float(det0.max(initial=0.0)), 1e-300))
        frames0[self.degenerate] = np.eye(3)
        self._frames0_inv_stack = inv3(frames0)
        self._frames0_inv = as_rows(self._frames0_inv_stack)
        n = len(self.source)
        G, area = triangle_gradient(self.source, self.faces)
        self.G = G
        self.GtA = G.T @ sp.diags(np.repeat(area, 3))
        # its columns by derivative, then triangle: G^T A g for gradients g as rows (9, f)
        f = len(self.faces)
        by_derivative = (3 * np.arange(f)[None, :] + np.arange(3)[:, None]).ravel()
        self._GtA_rows = self.GtA.tocsc()[:, by_derivative].tocsr()
        vertex_area = vertex_areas(self.source, self.faces)
        self.mass = np.maximum(vertex_area, 1e-12 * max(area.max(), 1e-300)) / np.square(scale)
        K = (self.GtA @ G + sp.diags(self.mass)).tocsc()
        # held vertices (what is still) keep held_at (h, 3), or the volume's answer without it
        self.held = None if held is None or not np.any(held) else np.flatnonzero(held)
        self.held_at = None if self.held is None or held_at is None else np.asarray(held_at, float)
        if self.held is not None:
            self.free = np.flatnonzero(~np.asarray(held, bool))
            K = K.tocsr()[self.free]
            self._coupling = K[:, self.held]
            K = K[:, self.free].tocsc()
        self._lu = spla.splu(K, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                             options={"SymmetricMode": True})
        self.grad0 = (G @ self.source).reshape(-1, 3, 3)  # [f, d, c] = d x_c / d d
        self._grad0_rows = as_rows(self.grad0)
        self.omega, self.stretch = self.residual(target, rotation_1)

    def residual(self, target, rotation):
        """(omega (f, 3), stretch (f, 3, 3)): the residual rotation vector and stretch of every
        triangle in the shape ``target`` (n, 3) against the volume's triangle rotations there
        (f, 3, 3)."""
        D = rows_product(triangle_frames(np.asarray(target, float), self.faces, rows=True),
                         self._frames0_inv)
        rest = rows_product(as_rows(rotation)[_TRANSPOSED], D)
        rest[:, self.degenerate] = as_rows(np.eye(3)[None])
        dR = polar_rotation(rest, rows=True)
        return rotation_vectors(dR, rows=True).T, from_rows(rows_product(dR[_TRANSPOSED], rest))

    def residual_angles(self):
        """(f,) degrees of the residual rotation of every triangle."""
        return np.degrees(np.linalg.norm(self.omega, axis=1))

    def frame(self, t, rotation_t, prior):
        """Surface at time t: (n, 3). rotation_t : (f, 3, 3) the volume's triangle rotations at
        t; prior : (n, 3) the volume solve's surface at t."""
        eye = np.eye(3)
        return self.solve(rotation_t, prior, t * self.omega, (1.0 - t) * eye + t * self.stretch)

    def solve(self, rotation_t, prior, omega_t, stretch_t, volume=None, rows=False):
        """Surface (n, 3) with the triangle deformations ``rotation_t exp(omega_t) stretch_t``
        (the residual rotation vectors (f, 3) and stretches (f, 3, 3) interpolated to the
        frame's time by the caller), placed by ``prior`` (n, 3), enclosing ``volume`` (a
        float; None: the volume ``prior`` encloses), the rotations then fitted to the surface
        by ``rotation_fits`` local/global steps (module docstring). ``rows``: the rotations
        and stretches are given as rows (9, f) and the rotation vectors as rows (3, f)
        (``strain.as_rows``).
        """
        # the 3x3 products as rows (strain.as_rows): several times faster than np.matmul here
        if not rows:
            rotation_t, stretch_t = as_rows(rotation_t), as_rows(stretch_t)
            omega_t = np.ascontiguousarray(np.asarray(omega_t, float).T)
        if volume is None:
            volume = enclosed_volume(prior, self.faces)
        # with D = R U the gradients are grad0 D^T = (grad0 U^T) R^T, and the rotation fits'
        # matrices frames(x) frames0^-1 U^T: both products with U made once per frame
        grad_u = rows_product(self._grad0_rows, stretch_t, transpose_b=True)
        fit_u = rows_product(self._frames0_inv, stretch_t, transpose_b=True)
        R = rows_product(rotation_t, rotation_rows(omega_t, rows=True))
        fits = self.rotation_fits
        # only the rotations of the placements before the last are kept: they meet the volume
        # to FIT_VOLUME_RTOL, each starting from the move of the one before
        x, push, chord = self._place(rows_product(grad_u, R, transpose_b=True), prior, volume,
                                     rtol=FIT_VOLUME_RTOL if fits else VOLUME_RTOL)
        for k in range(fits):
            # the rotation nearest the frame map times U^T, then the surface for it
            R = polar_rotation(rows_product(triangle_frames(x, self.faces, rows=True), fit_u),
                               rows=True)
            x, push, chord = self._place(rows_product(grad_u, R, transpose_b=True), prior, volume,
                                         push, VOLUME_RTOL if k == fits - 1 else FIT_VOLUME_RTOL,
                                         chord)
        return x

    def _place(self, grad, prior, volume, push=None, rtol=VOLUME_RTOL, chord=None):
        """The surface (n, 3) whose triangles' gradients best fit ``grad`` (rows (9, f), entry
        3 d + c the derivative along d of coordinate c: the source's gradients times the
        deformations), placed by ``prior`` (n, 3), enclosing ``volume``; returns (it, the move
        its volume constraint made, the constraint's direction). push : that move of a
        placement just before, taken first (the constraint's multiplier changes little between
        the rotation fits); rtol : the volume is met to this fraction of it (None: the push
        alone); chord : the direction (K^-1 grad V, (n, 3), zero at the held vertices) of a
        placement before and the volume's slope along it, or None. The move and the direction
        are whole (n, 3) arrays, zero at the held vertices, so that adding them is one
        contiguous pass."""
        rhs = np.empty(np.shape(prior))
        for c in range(3):
            rhs[:, c] = self._GtA_rows @ grad[c::3].ravel()
        rhs += self.mass[:, None] * prior
        if self.held is None:
            x = self._lu.solve(rhs)
            free = slice(None)
        else:
            free = self.free
            x = np.array(prior, float)
            if self.held_at is not None:
                x[self.held] = self.held_at
            x[free] = self._lu.solve(rhs.take(free, axis=0)
                                     - self._coupling @ x.take(self.held, axis=0))
        # min energy subject to V(x) = volume: steps x += lam K^-1 grad V until the gap is
        # below rtol. The direction K^-1 grad V (``chord``) is kept from step to step and from
        # a placement to the next, with the volume's slope along it from the last step
        # (secant), while each step leaves at most a tenth of the gap before it (grad V changes
        # by a fraction of the moves: a gap of 1% leaves about 1e-4 of it), and made again at
        # the current surface otherwise (Shamanskii's refresh)
        unconstrained = x.copy()
        if push is not None:
            x += push
        last, moved = np.inf, None
        for _ in range(VOLUME_STEPS if rtol is not None else 0):
            gap = float(volume) - enclosed_volume(x, self.faces)
            if abs(gap) <= rtol * abs(float(volume)):
                break
            if abs(gap) > 0.1 * last:
                chord = None
            elif moved is not None and (last_gap - gap) / moved > 0:
                # the volume's slope along the direction, as the last step found it (secant)
                chord = chord[0], (last_gap - gap) / moved
            last, last_gap = abs(gap), gap
            if chord is None:
                g = volume_gradient(x, self.faces)
                g = g if self.held is None else g.take(free, axis=0)
                solved = self._lu.solve(g)
                step = np.zeros_like(x)
                step[free] = solved
                chord = step, float(np.einsum("ij,ij->", g, solved))
            step, curv = chord
            if curv <= 0:
                break
            moved = gap / curv
            x += moved * step
        return x, x - unconstrained, chord


def enclosed_volume(points, faces):
    """Signed volume enclosed by a triangle surface (n, 3), (f, 3): a float, the sum of the
    triple products a . (b x c) of the corners over 6 (each coordinate gathered on its own:
    one-dimensional gathers are several times faster than gathering rows)."""
    x = np.asarray(points, float)
    columns = [np.ascontiguousarray(x[:, d]) for d in range(3)]
    a, b, c = ([col.take(faces[:, k]) for col in columns] for k in range(3))
    return float(a[0] @ (b[1] * c[2] - b[2] * c[1]) + a[1] @ (b[2] * c[0] - b[0] * c[2])
                 + a[2] @ (b[0] * c[1] - b[1] * c[0])) / 6.0


def volume_gradient(points, faces):
    """Gradient (n, 3) of :func:`enclosed_volume` with respect to the vertex positions:
    d/dx_a of x_a . (x_b x x_c) is x_b x x_c, cyclically; the corners' coordinates as
    contiguous rows (3, f) and one ``bincount`` per corner and axis."""
    x = np.ascontiguousarray(np.asarray(points, float).T)            # (3, n)
    P = [x.take(faces[:, k], axis=1) for k in range(3)]                          # (3, f) per corner
    crosses = [cross3(P[(k + 1) % 3], P[(k + 2) % 3], rows=True) for k in range(3)]
    n = x.shape[1]
    g = np.empty((n, 3))
    for d in range(3):
        g[:, d] = sum(np.bincount(faces[:, k], crosses[k][d], n) for k in range(3))
    return g / 6.0
