"""Lagrange (Green) strain of linear tetrahedra, paper eq. (1)-(3) and (8).

A tiny tensor vocabulary keeps the element axis ``m`` first in every array, so
each formula below is one vectorized pass over all tetrahedra::

    G = shape_gradients(rest, tets)        # (m, 4, 3)  dN_k/dx of eq. (3)
    F = deformation_gradient(G, X[tets])   # (m, 3, 3)  dx'_i/dx_j of eq. (2)
    e = strain_of(F)                       # (m, 6)     eq. (1)
    B = strain_jacobian(F, G)              # (m, 6, 4, 3)  eq. (8)

The strain vector is in the paper's order
``[eps_x, eps_y, eps_z, gamma_yz, gamma_zx, gamma_xy]`` with engineering shear
(``gamma_yz = 2 E_yz``).
"""

import numpy as np

#: (row, column) of the strain tensor for each of the 6 components of eq. (1).
VOIGT = np.array([[0, 0], [1, 1], [2, 2], [1, 2], [2, 0], [0, 1]])


def det3(A):
    """Determinants of a stack of 3x3 matrices, (m, 3, 3) -> (m,), in closed form."""
    return (A[:, 0, 0] * (A[:, 1, 1] * A[:, 2, 2] - A[:, 1, 2] * A[:, 2, 1])
            - A[:, 0, 1] * (A[:, 1, 0] * A[:, 2, 2] - A[:, 1, 2] * A[:, 2, 0])
            + A[:, 0, 2] * (A[:, 1, 0] * A[:, 2, 1] - A[:, 1, 1] * A[:, 2, 0]))


#: The cofactor entries of a 3x3 matrix with entries (a, ..., i) = 0, ..., 8 row by row: entry k
#: is ``v[p] * v[q] - v[r] * v[s]`` for the k-th (p, q, r, s).
_COFACTOR_TERMS = ((4, 8, 5, 7), (5, 6, 3, 8), (3, 7, 4, 6),
                   (2, 7, 1, 8), (0, 8, 2, 6), (1, 6, 0, 7),
                   (1, 5, 2, 4), (2, 3, 0, 5), (0, 4, 1, 3))


def _cofactor_entries(*v):
    """The nine entries of the cofactor matrix of [[a, b, c], [d, e, f], [g, h, i]] (the nine
    arguments, arrays of any equal shape), row by row."""
    return tuple(v[p] * v[q] - v[r] * v[s] for p, q, r, s in _COFACTOR_TERMS)


def _cofactor_rows(X, C, tmp):
    """:func:`_cofactor_entries` of the rows of X (9, k) into C (9, k): the same products in
    the same order, written into C and one (k,) buffer ``tmp`` instead of fresh arrays."""
    for k, (p, q, r, s) in enumerate(_COFACTOR_TERMS):
        np.multiply(X[p], X[q], out=C[k])
        np.multiply(X[r], X[s], out=tmp)
        C[k] -= tmp


def cross3(u, v, rows=False):
    """Cross products of two stacks of 3-vectors, (m, 3) x (m, 3) -> (m, 3), written out
    (np.cross on (m, 3) arrays is several times slower); rows=True: the components as
    contiguous rows, (3, m) x (3, m) -> (3, m)."""
    if rows:
        return np.stack([u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2],
                         u[0] * v[1] - u[1] * v[0]])
    out = np.empty(np.broadcast_shapes(u.shape, v.shape))
    out[:, 0] = u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1]
    out[:, 1] = u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2]
    out[:, 2] = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    return out


def cofactor3(A):
    """Cofactor matrices ``det(A) A^-T`` of a stack of 3x3 matrices, (m, 3, 3) -> (m, 3, 3).

    Row k is the cross product of the other two rows of A; defined for singular A too.
    Written out entry by entry: np.cross on (m, 3) rows is several times slower.
    """
    C = np.empty(A.shape)
    for k, entry in enumerate(_cofactor_entries(*(A[:, k // 3, k % 3] for k in range(9)))):
        C[:, k // 3, k % 3] = entry
    return C


def inv3(A):
    """Inverses of a stack of invertible 3x3 matrices by the adjugate, (m, 3, 3)."""
    C = cofactor3(A)
    det = np.einsum("ei,ei->e", A[:, 0], C[:, 0])
    return np.swapaxes(C, 1, 2) / det[:, None, None]


def as_rows(A):
    """A stack of 3x3 matrices (k, 3, 3) as nine contiguous rows (9, k): entry (i, j) of every
    matrix in row 3 i + j, the layout in which a product of two stacks is 27 long vector
    operations (several times faster than ``np.matmul`` on many 3x3 matrices)."""
    return np.ascontiguousarray(np.reshape(A, (-1, 9)).T)


def from_rows(X):
    """The stack (k, 3, 3), C-contiguous, of matrices given as rows (9, k) (:func:`as_rows`)."""
    return np.ascontiguousarray(X.T).reshape(-1, 3, 3)


def rows_product(A, B, transpose_b=False):
    """The products A_e B_e (or A_e B_e^T) of two stacks of 3x3 matrices given as rows (9, k)
    (:func:`as_rows`); returns rows (9, k)."""
    out = np.empty(np.broadcast_shapes(A.shape, B.shape))
    tmp = np.empty(out.shape[1:])
    for i in range(3):
        for k in range(3):
            o = out[3 * i + k]
            col = [3 * k + j if transpose_b else 3 * j + k for j in range(3)]
            np.multiply(A[3 * i], B[col[0]], out=o)
            for j in (1, 2):
                o += np.multiply(A[3 * i + j], B[col[j]], out=tmp)
    return out


def polar_rotation(A, rows=False):
    """The rotation nearest each 3x3 matrix: R (det +1) minimizing |A - R|_F; (..., 3, 3), or
    with ``rows`` matrices as rows (9, k) in and out (:func:`as_rows`).

    For det A > 0 this is the rotation factor of the polar decomposition A = R U, found
    by Newton's iteration ``R <- (R + R^-T) / 2`` with the determinant scaling of Higham
    (quadratically convergent). Matrices with det A <= 0 (reflections, singular ones) and
    any the iteration leaves unconverged get it from a batched SVD, ``U diag(1, 1, s) V^T``
    with s = det(U V^T).
    """
    A = np.asarray(A, dtype=float)
    shape = A.shape
    # entries as 9 rows (9, k): each step of the iteration is then a few elementwise passes
    # into buffers reused from step to step, several times faster than on the strided
    # (k, 3, 3) layout or with fresh arrays (large temporaries cost page faults)
    rows_in = A if rows else np.ascontiguousarray(A.reshape(-1, 9).T)
    k = rows_in.shape[1]
    R = np.empty((9, k))
    scale = np.maximum(rows_in.max(axis=0), -rows_in.min(axis=0))  # no (9, k) temporary
    C, tmp = np.empty((9, k)), np.empty(k)
    _cofactor_rows(rows_in, C, tmp)
    det = rows_in[0] * C[0] + rows_in[1] * C[1] + rows_in[2] * C[2]
    ok = np.flatnonzero(det > 1e-6 * scale**3)
    X = rows_in / scale if len(ok) == k else rows_in[:, ok] / scale[ok]
    Y, C = np.empty_like(X), C[:, :len(ok)]
    det, g, h, tmp = (np.empty(len(ok)) for _ in range(4))
    change = np.zeros(len(ok))
    active = ok  # the matrices still iterating, X's columns
    done = np.zeros(k, bool)
    for _ in range(12):
        _cofactor_rows(X, C, tmp)
        np.multiply(X[0], C[0], out=det)
        det += np.multiply(X[1], C[1], out=tmp)
        det += np.multiply(X[2], C[2], out=tmp)
        np.abs(det, out=g)
        np.cbrt(g, out=g)
        np.divide(1.0, g, out=g)
        np.multiply(g, det, out=h)
        np.divide(0.5, h, out=h)            # 0.5 / (g det)
        g *= 0.5                            # 0.5 g
        np.multiply(X, g, out=Y)
        np.multiply(C, h, out=C)
        Y += C
        np.subtract(Y, X, out=C)
        np.abs(C, out=C)
        C.max(axis=0, out=change)
        X, Y = Y, X
        # quadratic convergence: X = R (I + E) becomes R (I + E^2 / 2 + ...), so a step that
        # changed no entry by more than 1e-6 leaves X within about 1e-12 of R
        still = change >= 1e-6
        if not np.any(still):
            break
        if np.count_nonzero(still) <= len(still) // 2:
            # most have converged (well-conditioned matrices take 3-4 steps, a few up to
            # 7): keep those, iterate on the rest alone
            R[:, active[~still]] = X[:, ~still]
            done[active[~still]] = True
            active, X, change = active[still], X[:, still], change[still]
            Y, C = np.empty_like(X), np.empty_like(X)
            det, g, h, tmp = (np.empty(len(active)) for _ in range(4))
    converged = change < 1e-6
    done[active[converged]] = True
    R[:, active[converged]] = X[:, converged]
    if not np.all(done):
        U, _, Vt = np.linalg.svd(rows_in[:, ~done].T.reshape(-1, 3, 3))
        s = np.sign(det3(U @ Vt))
        s[s == 0] = 1.0
        U[:, :, 2] *= s[:, None]
        R[:, ~done] = (U @ Vt).reshape(-1, 9).T
    return R if rows else from_rows(R).reshape(shape)


def edge_matrix(P):
    """Edge vectors of each tetrahedron as columns.

    P : (m, 4, 3) float, vertex positions per tetrahedron.
    Returns D : (m, 3, 3), ``D[:, :, k] = P[:, k+1] - P[:, 0]``.
    """
    return np.swapaxes(P[:, 1:] - P[:, :1], 1, 2)


def signed_volumes(points, tets):
    """Signed volume of every tetrahedron.

    points : (n, 3) float; tets : (m, 4) int. Returns (m,) float, positive for
    the right-handed orientation (v1-v0, v2-v0, v3-v0).
    """
    return det3(edge_matrix(points[tets])) / 6.0


def shape_gradients(rest, tets):
    """Gradients of the linear shape functions N_k (eq. 3) in the rest shape.

    rest : (n, 3) float; tets : (m, 4) int with nonzero volume.
    Returns G : (m, 4, 3), ``G[e, k] = grad N_k`` (constant per element); the
    four rows of each element sum to zero.
    """
    Dinv = inv3(edge_matrix(rest[tets]))  # (m, 3, 3): row k = grad N_{k+1}
    G = np.empty((len(tets), 4, 3))
    G[:, 1:] = Dinv
    G[:, 0] = -Dinv.sum(axis=1)
    return G


def deformation_gradient(G, P):
    """Deformation gradient F = sum_k x'_k (grad N_k)^T of each element (eq. 2).

    G : (m, 4, 3) shape gradients; P : (m, 4, 3) deformed vertex positions.
    Returns F : (m, 3, 3) with ``F[e, i, j] = d x'_i / d x_j``.
    """
    return np.matmul(np.swapaxes(P, 1, 2), G)


def strain_of(F):
    """Green strain vector of eq. (1) from deformation gradients.

    F : (m, 3, 3). Returns (m, 6) ``[eps_x, eps_y, eps_z, g_yz, g_zx, g_xy]``
    where ``eps_a = (|F e_a|^2 - 1) / 2`` and ``g_ab = (F e_a) . (F e_b)``.
    """
    C = np.matmul(np.swapaxes(F, 1, 2), F)  # right Cauchy-Green tensor
    e = C[:, VOIGT[:, 0], VOIGT[:, 1]]
    e[:, :3] -= 1.0
    e[:, :3] *= 0.5
    return e


def voigt_to_tensor(v):
    """Symmetric 3x3 weights S with ``sum_c v_c d(eps_c) = sum_ab S_ab d(C_ab)/2``.

    v : (m, 6) in the strain order. Returns S : (m, 3, 3) with the tension
    entries on the diagonal and each shear entry at both off-diagonal places.
    This is the tensor that turns a residual in strain space into forces.
    """
    S = np.empty((len(v), 3, 3))
    S[:, VOIGT[:, 0], VOIGT[:, 1]] = v
    S[:, VOIGT[:, 1], VOIGT[:, 0]] = v
    return S


def tensor_to_strain(E):
    """Strain vector from a symmetric Green strain tensor E = (C - I)/2.

    E : (m, 3, 3). Returns (m, 6) with engineering shear (2 E_ab).
    """
    v = E[:, VOIGT[:, 0], VOIGT[:, 1]].copy()
    v[:, 3:] *= 2.0
    return v


def strain_to_tensor(v):
    """Inverse of :func:`tensor_to_strain`: (m, 6) -> symmetric (m, 3, 3)."""
    w = np.array(v, dtype=float, copy=True)
    w[:, 3:] *= 0.5
    return voigt_to_tensor(w)


def leading_minors(strain):
    """The leading principal minors of C = I + 2 E, (m, 3); strain : (m, 6) as in eq. (1)."""
    C = np.eye(3) + 2.0 * strain_to_tensor(strain)
    return np.stack([C[:, 0, 0], C[:, 0, 0] * C[:, 1, 1] - C[:, 0, 1] ** 2, det3(C)], axis=1)


def volume_ratio(strain):
    """The volume ratio sqrt(det(I + 2 E)) of any deformation with the strain (m, 6) of eq. (1),
    (m,); 0 where det(I + 2 E) <= 0 (a strain that is no deformation's)."""
    return np.sqrt(np.maximum(leading_minors(strain)[:, 2], 0.0))


def not_metric(strain):
    """Which strains are no Cauchy-Green tensor of a deformation.

    strain : (m, 6) in the order of eq. (1). Returns (m,) bool: True where C = I + 2 E is
    not positive definite (a leading minor of C is not positive, Sylvester).
    """
    return np.any(leading_minors(strain) <= 0.0, axis=1)


def strain_jacobian(F, G, out=None):
    """The strain matrix B of eq. (8): d eps_c / d x'_{k,i} for every element.

    F : (m, 3, 3) deformation gradients; G : (m, 4, 3) shape gradients;
    out : optional (6, 4, 3, m) float buffer to write into.
    Returns B : (m, 6, 4, 3) (a strided view; the element axis is innermost in
    memory so each of the nine products below is one long vector operation).
    Tension rows are ``g_ka F_ia``; shear rows are ``g_ka F_ib + g_kb F_ia``
    for the pair (a, b).
    """
    m = len(F)
    Gs = np.ascontiguousarray(np.moveaxis(G, 0, -1))  # (4, 3, m): G[k, a]
    Fs = np.ascontiguousarray(np.moveaxis(F, 0, -1))  # (3, 3, m): F[i, a]
    B = np.empty((6, 4, 3, m)) if out is None else out
    for c, (a, b) in enumerate(VOIGT):
        np.multiply(Gs[:, a, None], Fs[None, :, b], out=B[c])
        if a != b:
            B[c] += Gs[:, b, None] * Fs[None, :, a]
    return np.moveaxis(B, -1, 0)


def green_strain(rest, tets, points):
    """Lagrange strain of every tetrahedron between ``rest`` and ``points``.

    rest : (n, 3) float, source positions; tets : (m, 4) int;
    points : (n, 3) float, deformed positions with the same connectivity.
    Returns (m, 6) float in the paper's order
    ``[eps_x, eps_y, eps_z, gamma_yz, gamma_zx, gamma_xy]`` (eq. 1), in the
    axes of ``rest``.
    """
    rest = np.asarray(rest, dtype=float)
    points = np.asarray(points, dtype=float)
    tets = np.asarray(tets, dtype=np.int64)
    G = shape_gradients(rest, tets)
    return strain_of(deformation_gradient(G, points[tets]))


def psd_part(S):
    """Project symmetric (m, 3, 3) matrices onto their non-negative eigenvalues."""
    w, V = np.linalg.eigh(S)
    return np.einsum("eij,ej,ekj->eik", V, np.clip(w, 0.0, None), V)


def neighbourhood_rotations(tets, A, weights, n):
    """The rotation of each vertex's neighbourhood: the polar rotation of the weighted sum of
    the matrices of the tets around it.

    tets : (m, 4) int; A : (m, 3, 3) one matrix per tet (a deformation gradient, or the
    change of one); weights : (m,) (the tets' volumes); n : the vertex count.
    Returns (n, 3, 3); the identity where the sum is singular (a vertex in no tet), whose
    polar rotation is not unique.
    """
    wA = A.reshape(-1, 9) * weights[:, None]
    S = np.stack([np.bincount(tets.ravel(), np.repeat(wA[:, c], 4), n) for c in range(9)], axis=1)
    S = S.reshape(-1, 3, 3)
    S[np.abs(det3(S)) < 1e-300] = np.eye(3)
    return polar_rotation(S)


def vertex_rotations(rest, tets, positions):
    """Rotation of the neighbourhood of every tet vertex, from ``rest`` to ``positions``.

    rest : (p, 3); tets : (m, 4); positions : (p, 3) or (k, p, 3). Returns (p, 3, 3) or
    (k, p, 3, 3): :func:`neighbourhood_rotations` of the deformation gradients, weighted by
    the rest volumes. Interpolated with barycentric weights it gives a frame field that is
    continuous across tet faces.
    """
    rest = np.asarray(rest, float)
    tets = np.asarray(tets, np.int64)
    pos = np.asarray(positions, dtype=float)
    single = pos.ndim == 2
    if single:
        pos = pos[None]
    G = shape_gradients(rest, tets)
    vol = np.abs(signed_volumes(rest, tets))
    out = np.empty((len(pos), len(rest), 3, 3))
    for i, X in enumerate(pos):  # one pass per frame, vectorized over tets and vertices
        out[i] = neighbourhood_rotations(tets, deformation_gradient(G, X[tets]), vol, len(rest))
    return out[0] if single else out
