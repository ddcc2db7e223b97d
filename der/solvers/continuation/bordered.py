"""The bordered continuation system, solved by block elimination around a banded LU.

``K = [[H, C^T], [C, 0]]`` (the Hessian and the local constraint rows) is put in a narrow band:
dofs in the folded node order of the ring's stencils (der.model.assembly), each constraint row
right before the node it acts on; LAPACK ``gbtrf`` factors it in O(N). (A free ring's gauge rows
act on nodes 0 and 1, the first and third of the folded order: before node 0 they widen no
coupling between nodes, and the band stays the Hessian's own, 19 sub-diagonals on the shipped
meshes, instead of 24 with the rows after node 0; gbtrf's work goes with its square.) The
dense border (the parameter column ``b``, the arclength row ``c``) is eliminated through the
scalar Schur complement, with one step of iterative refinement against the full matrix (K may
be nearly singular near a fold).
"""
from __future__ import annotations

import numpy as np

from der.model.assembly import BandLayout, pair_span


class BorderedSolver:
    """Factors ``K`` for one set of constraint rows' places (their count, first dof and node);
    :meth:`factor` takes the current rows' values."""

    def __init__(self, model, rows):
        from scipy.linalg.lapack import dgbtrf

        self._dgbtrf = dgbtrf
        self.stencils = model.stencils
        self.nd = 4 * model.n
        self.nc = len(rows)
        self.rows = rows
        self._order(model.pos)
        self._plain = (self.perm, self.kl)

    @staticmethod
    def key(rows):
        """What fixes the band of K: each row's length, first dof and node."""
        return tuple((len(r.idx), int(r.idx[0]), r.node) for r in rows)

    def _order(self, pos):
        """The banded order of K from a dof order ``pos`` of the Hessian (the model's folded
        order, or a contact layout's): each constraint row right before the node it acts on."""
        node_pos = pos[0::4] // 4
        n = len(node_pos)
        row_node = np.array([row.node for row in self.rows], dtype=int)
        counts = np.bincount(row_node, minlength=n)
        # each node's block, in the nodes' banded order: its rows (in row order), its 4 dofs
        by_pos = np.argsort(node_pos)
        start = np.empty(n, dtype=int)
        start[by_pos] = np.concatenate([[0], np.cumsum((counts + 4)[by_pos])[:-1]])
        self.perm = np.empty(self.nd + self.nc, dtype=int)  # index -> banded position
        self.perm[:self.nd] = (start + counts)[:, None].repeat(4, 1).ravel() + np.tile(
            np.arange(4), n)
        seen = np.zeros(n, dtype=int)
        for r, p in enumerate(row_node):  # the constraint rows: a handful
            self.perm[self.nd + r] = start[p] + seen[p]
            seen[p] += 1
        self.kl = self.ku = None

    def _csr_rows(self):
        """The rows' dof indices and coefficients in CSR form (made again only when the rows'
        coefficient arrays are other objects: their fixed parts are shared from call to call)."""
        key = tuple(id(r.val) for r in self.rows)
        if getattr(self, "_csr_key", None) != key:
            ridx = np.concatenate([r.idx for r in self.rows]).astype(np.int64)
            rval = np.concatenate([r.val for r in self.rows]).astype(float)
            rptr = np.concatenate([[0], np.cumsum([len(r.idx) for r in self.rows])]).astype(
                np.int64)
            # the arrays are kept, so that their ids cannot be reused by others while cached
            self._csr, self._csr_key = (ridx, rval, rptr), key
            self._csr_vals = [r.val for r in self.rows]
        return self._csr

    def _band(self, ridx, rptr, contact):
        """The half-bandwidth of K: fixed by the stencils, the rows' places and the pairs."""
        w = self.stencils.span(self.perm)
        rr = np.repeat(self.perm[self.nd + np.arange(self.nc)], np.diff(rptr))
        w = max(w, int(np.abs(rr - self.perm[ridx]).max()))
        if contact is not None:
            w = max(w, pair_span(self.perm, contact[1]))
        return w

    def factor(self, hv, hs, contact=None):
        """Factor K from the local Hessians ``hv``, ``hs``, the current ``rows`` and the
        contact blocks ``contact`` ((M, 12, 12) blocks, (M, 4) nodes) if any: these couple
        nodes far apart, and K is then ordered by their layout (:class:`BandLayout`)."""
        from der.kernels.banded import scatter_bordered, scatter_position_blocks_general

        ridx, rval, rptr = self._csr_rows()
        if contact is not None:
            lay = BandLayout.with_pairs(self.stencils, contact[1])
            if lay is not getattr(self, "_contact", (None,))[0]:
                self._order(lay.pos)
            else:  # the same pairs as last time: the same order and band
                self.perm, self.kl = self._contact[1:]
                self.ku = self.kl
        elif self.kl is None or self.perm is not self._plain[0]:
            self.perm, self.kl = self._plain
            self.ku = self.kl
        if self.kl is None:
            self.kl = self.ku = self._band(ridx, rptr, contact)
            if contact is None:
                self._plain = (self.perm, self.kl)
            else:
                self._contact = (lay, self.perm, self.kl)
        kl = ku = self.kl
        ab = np.empty((2 * kl + ku + 1, self.nd + self.nc), order="F")
        st = self.stencils
        scatter_bordered(hv, hs, st.vertex, st.edge, self.perm, ridx, rval, rptr, kl, ku, ab)
        if contact is not None:
            scatter_position_blocks_general(np.ascontiguousarray(contact[0]), contact[1],
                                            self.perm, kl, ku, ab)
        self.ab = ab  # K (gbtrf factors a copy)
        self.lu, self.piv, self.info = self._dgbtrf(ab, kl, ku)
        return self.info == 0

    def K_matvec(self, z):
        from der.kernels.banded import matvec_general

        zp = np.empty_like(z)
        zp[self.perm] = z
        return matvec_general(self.ab, self.kl, self.ku, zp)[self.perm]

    def solve_K(self, r):
        from scipy.linalg.lapack import dgbtrs

        rp = np.empty_like(r)
        rp[self.perm] = r
        x, info = dgbtrs(self.lu, self.kl, self.ku, rp, self.piv)
        return x[self.perm]

    def solve(self, b, c, d, r, rlast):
        """Solve [[K, b], [c^T, d]] [z; s] = [r; rlast]."""
        xb = self.solve_K(b)
        den = d - c @ xb

        def once(r, rl):
            y = self.solve_K(r)
            s_ = (rl - c @ y) / den
            return y - xb * s_, s_
        z, s_ = once(r, rlast)
        # one step of iterative refinement against the full bordered matrix
        res = r - (self.K_matvec(z) + b * s_)
        resl = rlast - (c @ z + d * s_)
        dz, ds_ = once(res, resl)
        return z + dz, s_ + ds_

    def near_kernel(self, k, iters=3):
        """An orthonormal basis (columns) of the span of K's ``k`` eigenvectors nearest zero:
        subspace inverse iteration from the LU (``k + 2`` seeded start vectors, so that the
        ``k``-th is set apart from the next), then a Rayleigh-Ritz step. Returns (the ``k``
        Ritz values nearest zero, the basis (nd + nc, k)). Near a point where ``k``
        eigenvalues are at zero together the rest are amplified ~1e4 times less per
        iteration."""
        V = np.random.default_rng(0).standard_normal((self.nd + self.nc, k + 2))
        for _ in range(iters):
            V = np.linalg.qr(np.column_stack([self.solve_K(v) for v in V.T]))[0]
        KV = np.column_stack([self.K_matvec(v) for v in V.T])
        T = V.T @ KV
        ev, W = np.linalg.eigh(0.5 * (T + T.T))
        near = np.argsort(np.abs(ev))[:k]
        return ev[near], V @ W[:, near]

    def solve_bordered(self, B, r):
        """Solve [[K, B], [B^T, 0]] [z; s] = [r; 0] (``B`` (nd + nc, k), e.g. K's near kernel
        from :meth:`near_kernel`, which makes the matrix regular where K is singular) by
        block elimination, with one step of iterative refinement. Returns (z, s)."""
        X = np.column_stack([self.solve_K(col) for col in B.T])
        S = B.T @ X

        def once(r, rl):
            y = self.solve_K(r)
            s_ = np.linalg.solve(S, B.T @ y - rl)
            return y - X @ s_, s_
        z, s_ = once(r, np.zeros(B.shape[1]))
        dz, ds_ = once(r - (self.K_matvec(z) + B @ s_), -(B.T @ z))
        return z + dz, s_ + ds_

    def det_sign(self):
        """Sign of ``det K`` from its banded LU: the signs of U's diagonal and the parity of the
        row interchanges."""
        dia = self.lu[self.kl + self.ku]
        swaps = int(np.count_nonzero(self.piv != np.arange(len(self.piv))))
        return int(np.prod(np.sign(dia))) * (-1 if swaps % 2 else 1)
