"""Numba kernels of segment-segment distances of a closed rod (the geometry of self-contact).

Plain arrays in and out, as in :mod:`der.kernels.rod`. The rod is a chain of capsules:
edge ``i`` joins node ``i`` to node ``(i + 1) % N``. For a pair of edges ``(p0, p1)``,
``(q0, q1)`` the distance ``D`` between the two segments is

    D^2 = min over (sigma, tau) in [0, 1]^2 of |w|^2,  w = p0 + sigma a - q0 - tau b,

``a = p1 - p0``, ``b = q1 - q0``. The minimiser lies in the interior of the square (edge-edge,
both parameters free), on one of its sides (point-edge, one free) or at a corner (point-point,
none free): the *distance types* ``TYPE_*`` that :func:`closest_parameters` returns, on each of
which the barrier of :mod:`der.kernels.contact` is smooth.

Near-parallel edges: when ``|a x b|^2 <= PARALLEL_EPS |a|^2 |b|^2`` the edge-edge type is not used
and the minimum is taken over the four sides of the square (point-edge or point-point). For
exactly parallel edges this is exact; for an angle ``phi`` below ``1e-5`` the distance so found
exceeds the true one by at most ``phi^2 l^2 / (8 D)`` (a relative ``1e-10`` when ``l ~ D``), and
the edge-edge Hessian, whose conditioning is ``1 / phi^2``, is never formed there.
"""
import numpy as np
from numba import njit

PARALLEL_EPS = 1e-10  # |a x b|^2 / (|a|^2 |b|^2) below which edges count as parallel

# distance types: which of (sigma, tau) are free
TYPE_PP, TYPE_PE, TYPE_EP, TYPE_EE = 0, 1, 2, 3  # PE: a point of p vs edge q (tau free)



@njit(cache=True)
def edge_vectors(p0, p1, q0, q1):
    """The components of ``a = p1 - p0``, ``b = q1 - q0``, ``r = p0 - q0`` and the products
    ``a.a``, ``b.b``, ``a.b`` (a flat tuple of 12 floats)."""
    a0, a1, a2 = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
    b0, b1, b2 = q1[0] - q0[0], q1[1] - q0[1], q1[2] - q0[2]
    r0, r1, r2 = p0[0] - q0[0], p0[1] - q0[1], p0[2] - q0[2]
    aa = a0 * a0 + a1 * a1 + a2 * a2
    bb = b0 * b0 + b1 * b1 + b2 * b2
    ab = a0 * b0 + a1 * b1 + a2 * b2
    return a0, a1, a2, b0, b1, b2, r0, r1, r2, aa, bb, ab


@njit(cache=True)
def closest_parameters(p0, p1, q0, q1):
    """Closest-point parameters of segments ``p0-p1`` and ``q0-q1`` (arrays (3,)).

    Returns
    -------
    sigma, tau : float
        Parameters in [0, 1] of the closest points ``p0 + sigma a`` and ``q0 + tau b``.
    dtype : int
        ``TYPE_PP`` (both at endpoints), ``TYPE_PE`` (tau free: an endpoint of p against edge q),
        ``TYPE_EP`` (sigma free) or ``TYPE_EE`` (both free).
    """
    a0, a1, a2, b0, b1, b2, r0, r1, r2, aa, bb, ab = edge_vectors(p0, p1, q0, q1)
    ar = a0 * r0 + a1 * r1 + a2 * r2
    br = b0 * r0 + b1 * r1 + b2 * r2
    n0, n1, n2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
    nn = n0 * n0 + n1 * n1 + n2 * n2
    if aa > 0.0 and bb > 0.0 and nn > PARALLEL_EPS * aa * bb:
        # sigma = -(b x n) . r / |n|^2, tau = -(a x n) . r / |n|^2: relative error ~ eps / phi
        # (the normal equations' ab br - bb ar would lose eps / phi^2 near parallel)
        sig = -((b1 * n2 - b2 * n1) * r0 + (b2 * n0 - b0 * n2) * r1 + (b0 * n1 - b1 * n0) * r2) / nn
        tau = -((a1 * n2 - a2 * n1) * r0 + (a2 * n0 - a0 * n2) * r1 + (a0 * n1 - a1 * n0) * r2) / nn
        if 0.0 < sig < 1.0 and 0.0 < tau < 1.0:
            return sig, tau, TYPE_EE
    # the minimum is on a side of the parameter square: the closest of the four endpoint-edge
    best, bs, bt, bty = np.inf, 0.0, 0.0, TYPE_PP
    for side in range(4):
        if side < 2:  # endpoint of p (sigma = side) against edge q
            sig = float(side)
            tau = (br + sig * ab) / bb if bb > 0.0 else 0.0
            tau = min(max(tau, 0.0), 1.0)
            free = 0.0 < tau < 1.0
            ty = TYPE_PE
        else:  # endpoint of q (tau = side - 2) against edge p
            tau = float(side - 2)
            sig = (tau * ab - ar) / aa if aa > 0.0 else 0.0
            sig = min(max(sig, 0.0), 1.0)
            free = 0.0 < sig < 1.0
            ty = TYPE_EP
        w0 = r0 + sig * a0 - tau * b0
        w1 = r1 + sig * a1 - tau * b1
        w2 = r2 + sig * a2 - tau * b2
        s = w0 * w0 + w1 * w1 + w2 * w2
        if s < best:
            best, bs, bt, bty = s, sig, tau, (ty if free else TYPE_PP)
    return bs, bt, bty


@njit(cache=True)
def _distance_at(p0, p1, q0, q1, sig, tau):
    """``|p0 + sig a - q0 - tau b|``: the distance of the points at parameters ``sig, tau``."""
    s = 0.0
    for k in range(3):
        w = (1.0 - sig) * p0[k] + sig * p1[k] - (1.0 - tau) * q0[k] - tau * q1[k]
        s += w * w
    return np.sqrt(s)


@njit(cache=True)
def segment_distance(p0, p1, q0, q1):
    """Distance between segments ``p0-p1`` and ``q0-q1`` (arrays (3,))."""
    sig, tau, _ = closest_parameters(p0, p1, q0, q1)
    return _distance_at(p0, p1, q0, q1, sig, tau)


@njit(cache=True)
def pair_distances(x, pi, pj):
    """Distances between edges ``pi[m]`` and ``pj[m]`` of the closed polyline ``x`` (N, 3).

    Returns
    -------
    dist : (M,) float
    dtype : (M,) int8, the distance type of each pair (``TYPE_*``).
    """
    n = x.shape[0]
    m = pi.shape[0]
    dist = np.empty(m)
    dtype = np.empty(m, np.int8)
    for k in range(m):
        i, j = pi[k], pj[k]
        p0, p1, q0, q1 = x[i], x[(i + 1) % n], x[j], x[(j + 1) % n]
        sig, tau, ty = closest_parameters(p0, p1, q0, q1)
        dist[k] = _distance_at(p0, p1, q0, q1, sig, tau)
        dtype[k] = ty
    return dist, dtype


@njit(cache=True)
def segment_distances(p0, p1, q0, q1):
    """Distances between segments ``p0[m]-p1[m]`` and ``q0[m]-q1[m]`` (arrays (M, 3)); (M,)."""
    m = p0.shape[0]
    out = np.empty(m)
    for k in range(m):
        out[k] = segment_distance(p0[k], p1[k], q0[k], q1[k])
    return out


@njit(cache=True)
def quad_distances(x, nodes):
    """Segment distances of pairs given by their nodes ``(p0, p1, q0, q1)`` (M, 4); (M,)."""
    m = nodes.shape[0]
    out = np.empty(m)
    for k in range(m):
        nd = nodes[k]
        out[k] = segment_distance(x[nd[0]], x[nd[1]], x[nd[2]], x[nd[3]])
    return out
