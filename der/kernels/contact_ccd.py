"""Numba kernel of the largest safe step of a closed rod: additive continuous collision
detection of its segment pairs, the step bound of the self-contact barrier
(:mod:`der.kernels.contact`)."""
import numpy as np
from numba import njit

from der.kernels.contact_distance import segment_distance


@njit(cache=True)
def additive_ccd(x, dx, nodes, d, min_fraction, max_iter):
    """Additive continuous collision detection (Li, Kaufman and Jiang 2021) of segment pairs
    along ``x + t dx``, ``0 <= t <= 1``: a step fraction ``t`` such that no pair's gap
    ``D - d`` reaches 0 on ``[0, t]``.

    Per pair, ``l = max |dp| + max |dq|`` (the pair's mean displacement removed) bounds how
    fast its distance falls, so advancing by ``gap / l`` is safe: the pair advances by
    ``(1 - min_fraction) gap0 / l``, then by ``0.9 gap / l``, until its gap falls below
    ``min_fraction gap0`` (the fraction reached before is its bound) or ``t`` reaches 1.

    Parameters
    ----------
    x, dx : (N, 3) float
    nodes : (M, 4) int
        ``(p0, p1, q0, q1)`` of each pair.
    d : float
    min_fraction : float
        Each pair keeps at least this fraction of its initial gap on ``[0, t]``.
    max_iter : int
        Advances per pair; a pair that has not finished bounds ``t`` by where it got.

    Returns
    -------
    float
        ``t`` in [0, 1]: the smallest over pairs, 0 if a gap is not positive at ``x``.
    """
    best = 1.0
    y = np.empty((4, 3))
    v = np.empty((4, 3))
    for k in range(nodes.shape[0]):
        nd = nodes[k]
        t = _pair_ccd(x, dx, nd[0], nd[1], nd[2], nd[3], d, min_fraction, max_iter, best, y, v)
        if t < 0.0:
            return 0.0
        best = min(best, t)
    return best


@njit(cache=True)
def _pair_ccd(x, dx, a, b, c0, c1, d, min_fraction, max_iter, best, y, v):
    """:func:`additive_ccd` of the pair of segments ``a-b`` and ``c0-c1`` given the bound
    ``best`` so far: its ``t`` (never below 0: a gap at round-off can drift the advances below
    it), at least ``best`` if it cannot lower it, -1 if its gap is not positive at ``x`` (``y``,
    ``v``: (4, 3) work arrays)."""
    nd = (np.int64(a), np.int64(b), np.int64(c0), np.int64(c1))
    gap0 = segment_distance(x[a], x[b], x[c0], x[c1]) - d
    if gap0 <= 0.0:
        return -1.0
    for c in range(3):
        mean = 0.25 * (dx[a, c] + dx[b, c] + dx[c0, c] + dx[c1, c])
        for s in range(4):
            v[s, c] = dx[nd[s], c] - mean
    sp = np.empty(4)
    for s in range(4):
        sp[s] = np.sqrt(v[s, 0] ** 2 + v[s, 1] ** 2 + v[s, 2] ** 2)
    lp = max(sp[0], sp[1]) + max(sp[2], sp[3])
    if gap0 >= lp * best:  # cannot close before best
        return best
    t = 0.0
    tl = (1.0 - min_fraction) * gap0 / lp
    target = min_fraction * gap0
    it = 0
    while True:
        tn = t + tl
        for s in range(4):
            for c in range(3):
                y[s, c] = x[nd[s], c] + tn * dx[nd[s], c]
        g = segment_distance(y[0], y[1], y[2], y[3]) - d
        if t > 0.0 and g < target:
            break
        t = tn
        it += 1
        if t >= best or it >= max_iter:
            break
        tl = 0.9 * g / lp
    return max(t, 0.0)


@njit(cache=True)
def _midpoints(x):
    """Edge midpoints and half lengths of the closed polyline ``x`` (N, 3)."""
    n = x.shape[0]
    mid = np.empty((n, 3))
    half = np.empty(n)
    for i in range(n):
        j = (i + 1) % n
        s = 0.0
        for c in range(3):
            mid[i, c] = 0.5 * (x[i, c] + x[j, c])
            s += (x[j, c] - x[i, c]) ** 2
        half[i] = 0.5 * np.sqrt(s)
    return mid, half


@njit(cache=True)
def _apart(i, j, n, skip):
    sep = j - i
    return min(sep, n - sep) > skip


@njit(cache=True)
def ring_min_distance(x, skip):
    """The smallest segment distance between edges of the closed ring ``x`` (N, 3) more than
    ``skip`` edges apart, over all pairs, and its pair ``(i, j)``, ``i < j`` (the first in
    ``(i, j)`` order of equals; ``(inf, -1, -1)`` if none). A pair whose midpoints' distance
    less the two half lengths (a lower bound of its distance) exceeds the best so far is not
    measured: for a small ring the whole search costs about as much as a few exact distances
    per edge."""
    n = x.shape[0]
    mid, half = _midpoints(x)
    best, bi, bj = np.inf, -1, -1
    for i in range(n):
        for j in range(i + 1, n):
            if not _apart(i, j, n, skip):
                continue
            r = (best + half[i] + half[j]) * (1.0 + 1e-12)  # margin: the midpoints' round-off
            m2 = ((mid[i, 0] - mid[j, 0]) ** 2 + (mid[i, 1] - mid[j, 1]) ** 2
                  + (mid[i, 2] - mid[j, 2]) ** 2)
            if m2 > r * r:
                continue
            dd = segment_distance(x[i], x[(i + 1) % n], x[j], x[(j + 1) % n])
            if dd < best:
                best, bi, bj = dd, i, j
    return best, bi, bj


@njit(cache=True)
def ring_additive_ccd(x, dx, skip, d, min_fraction, max_iter):
    """:func:`additive_ccd` of every pair of edges of the closed ring ``x`` more than ``skip``
    apart (the same ``t``), for a small ring. A pair whose gap's lower bound from its midpoints
    exceeds ``4 u best`` (``u`` the largest displacement of its four nodes less the mean one
    of all nodes, so ``4 u`` bounds the pair's ``l``) cannot lower ``best`` and is passed over
    unmeasured, as :func:`additive_ccd` passes over a pair with ``gap >= l best``."""
    n = x.shape[0]
    mid, half = _midpoints(x)
    mean = np.zeros(3)
    for k in range(n):
        for c in range(3):
            mean[c] += dx[k, c] / n
    u = np.empty(n)  # node speeds less the mean
    for k in range(n):
        u[k] = np.sqrt((dx[k, 0] - mean[0]) ** 2 + (dx[k, 1] - mean[1]) ** 2
                       + (dx[k, 2] - mean[2]) ** 2)
    ue = np.empty(n)  # an edge's largest node speed
    for k in range(n):
        ue[k] = 4.0 * max(u[k], u[(k + 1) % n]) * (1.0 + 1e-12)
    best = 1.0
    y = np.empty((4, 3))
    v = np.empty((4, 3))
    for i in range(n):
        for j in range(i + 1, n):
            if not _apart(i, j, n, skip):
                continue
            r = (max(ue[i], ue[j]) * best + d + half[i] + half[j]) * (1.0 + 1e-12)
            m2 = ((mid[i, 0] - mid[j, 0]) ** 2 + (mid[i, 1] - mid[j, 1]) ** 2
                  + (mid[i, 2] - mid[j, 2]) ** 2)
            if m2 > r * r:
                continue
            t = _pair_ccd(x, dx, i, (i + 1) % n, j, (j + 1) % n, d, min_fraction, max_iter,
                          best, y, v)
            if t < 0.0:
                return 0.0
            best = min(best, t)
    return best


@njit(cache=True)
def max_displacement(x, xr):
    """The largest node displacement ``max_k |x_k - xr_k|`` of (N, 3) positions (each
    squared length summed in the order x, y, z, as numpy's ``((x - xr) ** 2).sum(1)``)."""
    m = 0.0
    for k in range(x.shape[0]):
        s = (x[k, 0] - xr[k, 0]) ** 2 + (x[k, 1] - xr[k, 1]) ** 2 + (x[k, 2] - xr[k, 2]) ** 2
        if s > m:
            m = s
    return np.sqrt(m)
