"""Numba kernels for symmetric matrices in LAPACK upper banded storage
``ab[bw + i - j, j] = A[i, j]`` (``j - bw <= i <= j``), as ``scipy.linalg.cholesky_banded`` takes.
"""
import numpy as np
from numba import njit


@njit(cache=True)
def matvec(ab, x):
    """``A x``."""
    w, n = ab.shape
    bw = w - 1
    y = np.zeros(n)
    for j in range(n):
        y[j] += ab[bw, j] * x[j]
        for i in range(max(0, j - bw), j):
            v = ab[bw + i - j, j]
            y[i] += v * x[j]
            y[j] += v * x[i]
    return y


@njit(cache=True)
def matmat(ab, xt):
    """``A X`` for the columns of ``X`` given as the rows of ``xt`` (m, n); returns (n, m)."""
    w, n = ab.shape
    bw = w - 1
    m = xt.shape[0]
    x = np.ascontiguousarray(xt.T)
    y = np.zeros((n, m))
    acc = np.empty(m)
    for j in range(n):
        d = ab[bw, j]
        for k in range(m):
            acc[k] = d * x[j, k]
        for i in range(max(0, j - bw), j):
            v = ab[bw + i - j, j]
            for k in range(m):
                y[i, k] += v * x[j, k]
                acc[k] += v * x[i, k]
        for k in range(m):
            y[j, k] += acc[k]
    return y


@njit(cache=True)
def quad(ab, x):
    """``x . A x`` (the upper triangle read once, without forming ``A x``)."""
    w, n = ab.shape
    bw = w - 1
    q = 0.0
    for j in range(n):
        s = 0.0
        for i in range(max(0, j - bw), j):
            s += ab[bw + i - j, j] * x[i]
        q += x[j] * (ab[bw, j] * x[j] + 2.0 * s)
    return q


@njit(cache=True)
def scatter_banded(hv, hs, vdofs, edofs, pos, bw, ab):
    """Add the local Hessians into LAPACK upper banded storage ``ab`` (bw + 1, 4N) of the matrix
    permuted by ``pos`` (pos[k] = row of dof k), i.e. ab[bw + pos[r] - pos[c], pos[c]] for
    pos[r] <= pos[c]: ``hv[i]`` on the dofs ``vdofs[i]`` (N, 11) of vertex stencil ``i``,
    ``hs[j]`` on ``edofs[j]`` (N, 6) of edge ``j`` (der.model.assembly.Stencils)."""
    ab[:, :] = 0.0
    for i in range(hv.shape[0]):
        for a in range(11):
            ra = pos[vdofs[i, a]]
            for b in range(11):
                cb = pos[vdofs[i, b]]
                if ra <= cb:
                    ab[bw + ra - cb, cb] += hv[i, a, b]
    for j in range(hs.shape[0]):
        for a in range(6):
            ra = pos[edofs[j, a]]
            for b in range(6):
                cb = pos[edofs[j, b]]
                if ra <= cb:
                    ab[bw + ra - cb, cb] += hs[j, a, b]


@njit(cache=True)
def scatter_bordered(hv, hs, vdofs, edofs, perm, ridx, rval, rptr, kl, ku, ab):
    """LAPACK general band storage ``ab`` (2 kl + ku + 1, n), ``ab[kl + ku + i - j, j] = K[i, j]``,
    of ``K = [[H, C^T], [C, 0]]`` permuted by ``perm`` (index -> banded position): ``H`` from
    the local Hessians on their stencils' dofs (as :func:`scatter_banded`) and the constraint
    rows in CSR form (``ridx[rptr[r]:rptr[r + 1]]`` dof indices, ``rval`` coefficients)."""
    nd = 4 * hv.shape[0]
    off = kl + ku
    ab[:, :] = 0.0
    p = np.empty(11, np.int64)
    for i in range(hv.shape[0]):
        for a in range(11):
            p[a] = perm[vdofs[i, a]]
        for b in range(11):
            cb = p[b]
            for a in range(11):
                ab[off + p[a] - cb, cb] += hv[i, a, b]
    for j in range(hs.shape[0]):
        for a in range(6):
            p[a] = perm[edofs[j, a]]
        for b in range(6):
            cb = p[b]
            for a in range(6):
                ab[off + p[a] - cb, cb] += hs[j, a, b]
    for r in range(len(rptr) - 1):
        pr = perm[nd + r]
        for k in range(rptr[r], rptr[r + 1]):
            pc = perm[ridx[k]]
            ab[off + pr - pc, pc] += rval[k]
            ab[off + pc - pr, pr] += rval[k]


@njit(cache=True)
def matvec_general(ab, kl, ku, x):
    """``K x`` for ``K`` in the general band storage of :func:`scatter_bordered`."""
    n = ab.shape[1]
    off = kl + ku
    y = np.zeros(n)
    for j in range(n):
        xj = x[j]
        for i in range(max(0, j - ku), min(n, j + kl + 1)):
            y[i] += ab[off + i - j, j] * xj
    return y


@njit(cache=True)
def scatter_position_blocks(blocks, nodes, pos, bw, ab):
    """Add Hessian blocks (M, 12, 12) on the positions of the four nodes ``nodes[m]`` (M, 4)
    (3 rows per node; a node may appear twice) into the upper banded storage ``ab`` of the
    matrix permuted by ``pos`` (pos[k] = row of dof k, 4 dofs per node, positions first)."""
    for m in range(blocks.shape[0]):
        for a in range(12):
            ra = pos[4 * nodes[m, a // 3] + a % 3]
            for b in range(12):
                cb = pos[4 * nodes[m, b // 3] + b % 3]
                if ra <= cb:
                    ab[bw + ra - cb, cb] += blocks[m, a, b]


@njit(cache=True)
def scatter_position_blocks_general(blocks, nodes, perm, kl, ku, ab):
    """As :func:`scatter_position_blocks` into LAPACK general band storage ``ab[kl + ku + i - j,
    j]`` (every entry, both triangles), ``perm`` index -> banded position."""
    off = kl + ku
    for m in range(blocks.shape[0]):
        for a in range(12):
            ra = perm[4 * nodes[m, a // 3] + a % 3]
            for b in range(12):
                cb = perm[4 * nodes[m, b // 3] + b % 3]
                ab[off + ra - cb, cb] += blocks[m, a, b]


@njit(cache=True)
def add_gauge_springs(ab, bw, pos, t0):
    """Add to the upper banded ``ab`` (rows ``pos``) the gauge springs of
    :func:`der.model.assembly.pin_gauge`, of stiffness ``k = max |diag|``: ``k`` on the four
    dofs 0-3 (node 0 and edge 0's twist) and ``k (I - t0 t0^T)`` on node 1's position."""
    n = ab.shape[1]
    k = 0.0
    for j in range(n):
        k = max(k, abs(ab[bw, j]))
    for a in range(4):
        ab[bw, pos[a]] += k
    for a in range(3):
        for b in range(3):
            i = pos[4 + a]
            j = pos[4 + b]
            if i <= j:
                ab[bw + i - j, j] += k * ((1.0 if a == b else 0.0) - t0[a] * t0[b])
