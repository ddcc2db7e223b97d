"""Numba solver for the almost block diagonal (ABD) collocation matrix, optionally bordered.

The collocation matrix of ``der.bvp`` has, with unknowns Y_0 .. Y_{N-1} (13 each, all segments'
nodes in ring order) and rows in the order of ``layout.Layout``, the staircase form

    [ T0                     ]   ns rows on Y_0 (start conditions)
    [ C0[:, :13] C0[:, 13:]  ]   13 rows on Y_0, Y_1 (collocation interval or interface)
    [      C1[:, :13] ...    ]
    [                  Te    ]   13 - ns rows on Y_{N-1} (end or closure conditions)

``factor`` runs Gaussian elimination with partial (row) pivoting node by node: the rows that
touch Y_k are the ``ns`` rows left over from node k - 1 and the 13 rows of block k, so each step
is the LU of a (ns + 13) x 13 panel and GEPP on the whole matrix costs O(N) small dense
operations, without fill outside the blocks.

The continuation's bordered matrix ``[G_z G_p; e_i^T]`` is handled by eliminating its last
row: x_i is fixed by it, so column i of G_z moves to the right-hand side and the dense column
G_p takes its place, factored last (``skip = i``). This is GEPP on the bordered matrix with the
dense column ordered last, so it is as stable as partial pivoting and nonsingular at folds as
long as the bordered matrix is (Rheinboldt's choice of i).

Kernels only (plain arrays in and out); ``collocation.AbdLU`` is the Python side and the tests
compare it with a dense solve.
"""
from __future__ import annotations

import numba
import numpy as np

NY = 13
W = 2 * NY + 1          # panel width: Y_k, Y_{k+1}, the dense column


@numba.njit(cache=True)
def factor(T0, C, Te, dcol, skip, Pbuf):
    """LU factors of the staircase matrix (column ``skip`` replaced by ``dcol``, if skip >= 0).

    ``Pbuf``: work array of shape (>= N, ns + 14, 27) for the panels (reused between calls:
    fresh large arrays cost page faults); the returned P is a view of it.

    Returns ``(P, piv, cols, nrow, ncol, status)``: P (N, R, 27) the eliminated panels (L
    multipliers below the pivots, U rows above; as in LINPACK's dgefa a row interchange does
    not move the multipliers of earlier columns, so ``solve`` interleaves interchanges and
    elimination), piv (N, 13) row interchanges, cols (N, 13) pivot
    columns (local), nrow (N,) panel rows, ncol (N,) pivots per node, status 0, 2 (exactly
    singular: a zero pivot, or the staircase does not close) or 3 (Pbuf has the wrong shape).
    """
    N = C.shape[0] + 1
    ns = T0.shape[0]
    ne = Te.shape[0]
    R = ns + NY + 1
    if Pbuf.shape[0] < N or Pbuf.shape[1] != R or Pbuf.shape[2] != W:
        return Pbuf, np.zeros((N, NY), np.int64), np.zeros((N, NY), np.int64), \
            np.zeros(N, np.int64), np.zeros(N, np.int64), 3
    P = Pbuf[:N]                        # every entry read later is written first
    piv = np.zeros((N, NY), np.int64)
    cols = np.zeros((N, NY), np.int64)
    nrow = np.zeros(N, np.int64)
    ncol = np.zeros(N, np.int64)
    dense = skip >= 0
    left = np.zeros((R, W))
    ell = ns
    for r in range(ns):
        for c in range(NY):
            left[r, c] = T0[r, c]
        left[r, W - 1] = dcol[r] if dense else 0.0
    pos = ns
    for k in range(N):
        Pk = P[k]
        for r in range(ell):
            for c in range(NY):
                Pk[r, c] = left[r, c]
            for c in range(NY, W - 1):
                Pk[r, c] = 0.0
            Pk[r, W - 1] = left[r, W - 1]
        if k < N - 1:
            nb, wb = NY, 2 * NY
        else:
            nb, wb = ne, NY
        r = ell + nb
        if r > R:
            return P, piv, cols, nrow, ncol, 2
        for q in range(nb):
            for c in range(wb):
                Pk[ell + q, c] = C[k, q, c] if k < N - 1 else Te[q, c]
            for c in range(wb, W - 1):
                Pk[ell + q, c] = 0.0
            Pk[ell + q, W - 1] = dcol[pos + q] if dense else 0.0
        pos += nb
        nrow[k] = r
        nc = 0
        for c in range(NY):
            if NY * k + c != skip:
                cols[k, nc] = c
                nc += 1
        ncol[k] = nc
        if r < nc:
            return P, piv, cols, nrow, ncol, 2
        for p in range(nc):
            c = cols[k, p]
            best = p
            bv = abs(Pk[p, c])
            for q in range(p + 1, r):
                v = abs(Pk[q, c])
                if v > bv:
                    bv, best = v, q
            piv[k, p] = best
            if not bv > 0.0:
                return P, piv, cols, nrow, ncol, 2
            if best != p:                 # LINPACK style: the multipliers stay in place
                for cc in range(c, W):
                    t = Pk[p, cc]
                    Pk[p, cc] = Pk[best, cc]
                    Pk[best, cc] = t
            inv = 1.0 / Pk[p, c]
            for q in range(p + 1, r):
                l = Pk[q, c] * inv
                Pk[q, c] = l
                if l != 0.0:
                    for cc in range(c + 1, W):
                        Pk[q, cc] -= l * Pk[p, cc]
        ell = r - nc
        for q in range(ell):
            for c in range(NY):
                left[q, c] = Pk[nc + q, NY + c] if k < N - 1 else 0.0
            left[q, W - 1] = Pk[nc + q, W - 1]
    if ell != (1 if dense else 0):
        return P, piv, cols, nrow, ncol, 2
    if dense and not abs(P[N - 1, ncol[N - 1], W - 1]) > 0.0:
        return P, piv, cols, nrow, ncol, 2
    return P, piv, cols, nrow, ncol, 0


@numba.njit(cache=True)
def solve(P, piv, cols, nrow, ncol, ns, skip, b):
    """Solve with the factors of :func:`factor` for one right-hand side ``b`` (13 N,).

    Returns x (13 N,); with ``skip >= 0``, x[skip] is the unknown of the dense column.
    """
    N = P.shape[0]
    R = P.shape[1]
    y = np.zeros((N, NY))
    w = np.zeros(R)
    lrhs = np.zeros(R)
    ell = ns
    for r in range(ns):
        lrhs[r] = b[r]
    pos = ns
    for k in range(N):
        r = nrow[k]
        nc = ncol[k]
        for q in range(ell):
            w[q] = lrhs[q]
        for q in range(ell, r):
            w[q] = b[pos]
            pos += 1
        for p in range(nc):
            bp = piv[k, p]
            if bp != p:
                t = w[p]
                w[p] = w[bp]
                w[bp] = t
            c = cols[k, p]
            wp = w[p]
            if wp != 0.0:
                for q in range(p + 1, r):
                    w[q] -= P[k, q, c] * wp
        for p in range(nc):
            y[k, p] = w[p]
        ell = r - nc
        for q in range(ell):
            lrhs[q] = w[nc + q]
    xp = 0.0
    if skip >= 0:
        xp = lrhs[0] / P[N - 1, ncol[N - 1], W - 1]
    x = np.zeros(NY * N)
    for k in range(N - 1, -1, -1):
        nc = ncol[k]
        o = NY * k
        for p in range(nc - 1, -1, -1):
            c = cols[k, p]
            row = P[k, p]
            v0 = y[k, p]
            v1 = 0.0
            v2 = 0.0
            v3 = 0.0
            if k < N - 1:                   # four partial sums: the chain is latency-bound
                for j in range(0, 12, 4):
                    v0 -= row[NY + j] * x[o + NY + j]
                    v1 -= row[NY + j + 1] * x[o + NY + j + 1]
                    v2 -= row[NY + j + 2] * x[o + NY + j + 2]
                    v3 -= row[NY + j + 3] * x[o + NY + j + 3]
                v0 -= row[2 * NY - 1] * x[o + 2 * NY - 1]
            for q in range(p + 1, nc):
                cq = cols[k, q]
                v1 -= row[cq] * x[o + cq]
            if skip >= 0:
                v2 -= row[W - 1] * xp
            x[o + c] = ((v0 + v1) + (v2 + v3)) / row[c]
    if skip >= 0:
        x[skip] = xp
    return x
