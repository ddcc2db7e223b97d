"""Index bookkeeping of the collocation unknowns on per-segment meshes (``Layout``).

The unknowns are all nodal values, stacked segment by segment (``Y_j`` of shape (M_j, 13),
node-major); the rows (``13 (M_j - 1)`` collocation rows per segment, the ``13 m`` conditions of
``der.bvp.boundary``) are ordered along the ring so that the matrix is banded. The sparse
pattern built here is the tests' form of the Jacobian; the solver uses the block form of
``der.bvp.collocation``.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from der.bvp.boundary import n_start_conditions, sparsity
from der.bvp.equations import NY


class Layout:
    """Index bookkeeping and the fixed sparsity pattern for one set of meshes.

    Unknowns are ordered along the ring (segment by segment, node by node) and the rows so that
    the matrix is banded: the conditions at s = 0, the collocation rows of segment 0, the 13
    conditions of interface 0, segment 1, ..., the end (or closure) conditions.

    Attributes
    ----------
    meshes : list of ndarray (M_j,)
    off : ndarray, shape (m + 1,)   first unknown of each segment (and the total n)
    n : int                         number of nodal unknowns (= number of residual rows)
    crow : ndarray, shape (m,)      first collocation row of each segment
    bcrow : ndarray, shape (13 m,)  row of each condition of ``boundary.conditions``
    rows, cols : ndarray            COO pattern of the (n + 1) x (n + 1) bordered matrix
    weights : ndarray, shape (n,)   L2 (trapezoid) weights times the component scales squared
    """

    def __init__(self, meshes, scales=None, nstart=6, bc_mask=None):
        self.scales = np.ones(NY) if scales is None else np.asarray(scales, float)
        self.meshes = [np.asarray(x, float) for x in meshes]
        for j, x in enumerate(self.meshes):
            if x.ndim != 1 or len(x) < 2 or x[0] != 0.0 or x[-1] != 1.0 or np.any(np.diff(x) <= 0):
                raise ValueError(f"mesh {j}: need increasing nodes from 0 to 1")
        m = len(self.meshes)
        M = np.array([len(x) for x in self.meshes])
        self.m, self.M, self.nstart = m, M, nstart
        self.bc_mask = np.ones((NY * m, 2 * NY * m), bool) if bc_mask is None else bc_mask
        self.off = np.concatenate(([0], np.cumsum(NY * M)))
        self.n = int(self.off[-1])
        self.ia = self.off[:-1].copy()                       # first column of ya_j
        self.ib = self.off[:-1] + NY * (M - 1)               # first column of yb_j
        ncol = NY * (M - 1)
        self.crow = nstart + np.concatenate(([0], np.cumsum(ncol + NY)[:-1]))
        bcrow = [np.arange(nstart)]
        for j in range(m - 1):
            bcrow.append(self.crow[j] + ncol[j] + np.arange(NY))
        bcrow.append(self.crow[-1] + ncol[-1] + np.arange(NY * m - nstart - NY * (m - 1)))
        self.bcrow = np.concatenate(bcrow)
        self.X = np.concatenate(self.meshes)                 # all nodes, in ring order
        self.sstart = np.concatenate(([0], np.cumsum(M))).astype(np.int64)   # segment starts
        self.weights = self._l2_weights()
        self.weights1 = np.append(self.weights, 1.0)        # with the parameter's weight
        self.sqrt_weights1 = np.sqrt(self.weights1)
        self._pattern = False

    def like(self, meshes):
        """A layout for other meshes of the same problem."""
        return Layout(meshes, self.scales, self.nstart, self.bc_mask)

    @property
    def rows(self):
        self._build_pattern()
        return self._rows

    @property
    def cols(self):
        self._build_pattern()
        return self._cols

    def _build_pattern(self):
        """COO pattern and CSC permutations of the sparse form (built on first use: the
        solver itself uses the block form of ``system`` and ``AbdLU``)."""
        if self._pattern:
            return
        self._pattern = True
        r13 = np.arange(NY)
        rr, cc = [], []
        for j in range(self.m):
            k = np.arange(self.M[j] - 1)
            R = self.crow[j] + NY * k[:, None, None] + r13[None, :, None]
            CA = self.off[j] + NY * k[:, None, None] + r13[None, None, :]
            for C in (CA, CA + NY):
                rr.append(np.broadcast_to(R, (len(k), NY, NY)).ravel())
                cc.append(np.broadcast_to(C, (len(k), NY, NY)).ravel())
        ecols = np.concatenate([np.r_[a + r13, b + r13] for a, b in zip(self.ia, self.ib)])
        bi, bj = np.nonzero(self.bc_mask)
        rr.append(self.bcrow[bi])
        cc.append(ecols[bj])
        n = self.n
        rr.append(np.arange(n))
        cc.append(np.full(n, n))                   # d/dparam column
        rr.append(np.full(n + 1, n))
        cc.append(np.arange(n + 1))           # arclength row
        self._rows, self._cols = np.concatenate(rr), np.concatenate(cc)
        nnz = len(self._rows)
        P = sp.coo_matrix((np.arange(1, nnz + 1, dtype=float), (self._rows, self._cols)),
                          shape=(n + 1, n + 1)).tocsc()
        self._perm = P.data.astype(np.int64) - 1
        self._indices, self._indptr = P.indices, P.indptr
        k = nnz - 2 * n - 1
        Q = sp.coo_matrix((np.arange(1, k + 1, dtype=float), (self._rows[:k], self._cols[:k])),
                          shape=(n, n)).tocsc()
        self._perm_sq = Q.data.astype(np.int64) - 1
        self._indices_sq, self._indptr_sq = Q.indices, Q.indptr

    def _l2_weights(self):
        """Trapezoid weights of the nodal unknowns for a mesh-independent L2 inner product."""
        wn = []
        for x in self.meshes:
            h = np.diff(x) / 2
            w = np.empty(len(x))
            w[:-1] = h
            w[-1] = 0.0
            w[1:] += h
            wn.append(w)
        return (np.concatenate(wn)[:, None] * (self.scales ** 2 / self.m)[None, :]).ravel()

    def split(self, z):
        """Flat nodal vector (n,) -> list of (M_j, 13) views."""
        return [z[self.off[j]:self.off[j + 1]].reshape(-1, NY) for j in range(self.m)]

    def join(self, Ys):
        return np.concatenate([np.asarray(Y).ravel() for Y in Ys])

    def bordered(self, vals, i):
        """CSC matrix ``[G_z G_p; e_i^T]`` (n + 1, n + 1) from ``evaluate``'s values."""
        self._build_pattern()
        n = self.n
        k = len(self._perm_sq)
        data = vals[:k][self._perm_sq]
        indices, indptr = self._indices_sq, self._indptr_sq
        if i < n:
            pos = indptr[i + 1]
            data = np.insert(data, pos, 1.0)
            indices = np.insert(indices, pos, n)
            indptr = indptr.copy()
            indptr[i + 1:] += 1
            corner = 0.0
        else:
            corner = 1.0
        data = np.r_[data, vals[k:k + n], corner]
        indices = np.r_[indices, np.arange(n + 1, dtype=indices.dtype)]
        indptr = np.r_[indptr, indptr[-1] + n + 1]
        return sp.csc_matrix((data, indices, indptr), shape=(n + 1, n + 1))

    def matrix(self, vals, bordered):
        """CSC matrix from values listed in pattern order."""
        self._build_pattern()
        if bordered:
            return sp.csc_matrix((vals[self._perm], self._indices, self._indptr),
                                 shape=(self.n + 1, self.n + 1))
        k = len(self._perm_sq)
        return sp.csc_matrix((vals[:k][self._perm_sq], self._indices_sq, self._indptr_sq),
                             shape=(self.n, self.n))


def make_layout(problem, meshes, scales=None):
    """Layout for ``problem`` on ``meshes`` (the conditions' sparsity is computed once here)."""
    return Layout(meshes, scales, n_start_conditions(problem), sparsity(problem))
