"""The sparse layout of a stiffness-like matrix of a tet mesh, built once per mesh.

The (3n x 3n) matrix has one 3x3 block per pair of vertices sharing a tetrahedron (and every
diagonal block). :class:`BlockPattern` precomputes, for that pattern in CSR form, where each
entry of each (12 x 12) element matrix lands, so that assembling is one ``bincount`` over all
elements; fixed degrees of freedom become identity rows and columns.
"""

import numpy as np
import scipy.sparse as sp


class BlockPattern:
    """CSR pattern of the vertex-block matrices of one tet mesh.

    tets : (m, 4) int; n : the vertex count; fixed : (f,) flat indices ``3 * vertex + axis``
    whose rows and columns :meth:`assemble` replaces by identity ones.
    """

    def __init__(self, tets, n, fixed):
        tets = np.asarray(tets, np.int64)
        m = len(tets)
        self.shape = (3 * n, 3 * n)
        is_free = np.ones(3 * n, bool)
        is_free[np.asarray(fixed, np.int64)] = False
        # one 3x3 block per pair of vertices sharing a tetrahedron
        vi = np.broadcast_to(tets[:, :, None], (m, 4, 4)).ravel()
        vj = np.broadcast_to(tets[:, None, :], (m, 4, 4)).ravel()
        diag = np.arange(n) * (n + 1)  # every vertex has its diagonal block, even if in no tet
        keys, slot = np.unique(np.concatenate([vi * n + vj, diag]), return_inverse=True)
        self.block_slot = slot[: m * 16]
        bi, bj = keys // n, keys % n
        self.n_blocks = len(keys)
        # CSR of the full (3n x 3n) matrix; blocks are sorted by (bi, bj) so rows stay sorted
        block_start = np.searchsorted(bi, np.arange(n + 1))
        row_len = 3 * np.diff(block_start)  # entries per scalar row of vertex v
        self.indptr = np.concatenate([[0], np.cumsum(np.repeat(row_len, 3))]).astype(np.int64)
        # position of block entry (b, i, j) in the CSR data
        b = np.arange(self.n_blocks)
        within = b - block_start[bi]  # block's rank within its vertex row
        ii = np.arange(3)[None, :, None]
        jj = np.arange(3)[None, None, :]
        pos = (self.indptr[3 * bi[:, None, None] + ii] + 3 * within[:, None, None] + jj)
        csr_pos = pos.ravel()
        self.block_diag = pos[:, np.arange(3), np.arange(3)]  # (blocks, 3): diagonal of each block
        # CSR position of every entry of every element matrix, in its (m, 12, 12) layout
        blk = self.block_slot.reshape(m, 4, 4)
        self.entry_pos = pos[blk[:, :, None, :, None], ii[:, :, :, None, None].reshape(1, 1, 3, 1, 1),
                             jj.reshape(1, 1, 1, 1, 3)].reshape(m, 12, 12)
        cols = (3 * bj[:, None, None] + jj + 0 * ii).ravel()
        self.indices = np.empty(len(csr_pos), np.int64)
        self.indices[csr_pos] = cols
        rows = np.repeat(np.arange(3 * n), np.diff(self.indptr))
        self.nnz = len(self.indices)
        # Dirichlet rows/columns for the fixed dofs: zero them, one on the diagonal
        self.clear = np.flatnonzero(~is_free[rows] | ~is_free[self.indices])
        self.unit = np.flatnonzero(~is_free[rows] & (rows == self.indices))
        if self.nnz < 2**31:
            self.indptr = self.indptr.astype(np.int32)
            self.indices = self.indices.astype(np.int32)

    def assemble(self, Ke, geo=None):
        """The matrix (CSR, 3n x 3n) from element matrices Ke (m, 12, 12) in the dof order
        ``3 * corner + axis``, plus ``geo (x) I3`` for per-vertex-pair weights geo (m, 4, 4)
        when given; fixed dofs get identity rows and columns."""
        data = np.bincount(self.entry_pos.ravel(), Ke.ravel(), self.nnz)
        if geo is not None:  # summed per vertex block, added to its diagonal
            data[self.block_diag] += np.bincount(self.block_slot, geo.ravel(), self.n_blocks)[:, None]
        data[self.clear] = 0.0
        data[self.unit] = 1.0
        return sp.csr_matrix((data, self.indices, self.indptr), shape=self.shape)
