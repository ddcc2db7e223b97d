"""Numba kernels of the self-contact barrier of a closed rod (Incremental Potential Contact style).

Plain arrays in and out, as in :mod:`der.kernels.rod`. The rod is a chain of capsules of
diameter ``d``: edge ``i`` joins node ``i`` to node ``(i + 1) % N``. The distance ``D`` of two
segments, its closest-point parameters ``(sigma, tau)`` and its *distance type* (which of them
are free) come from :mod:`der.kernels.contact_distance`; on each type ``D^2`` is the smooth
unclamped line/point distance, as IPC (Li et al. 2020) treats it. Its gradient is ``2 c_k w`` on
node ``k`` with ``c = (1 - sigma, sigma, -(1 - tau), -tau)`` (the stationarity of the free
parameters removes their terms), and its Hessian the Schur complement ``f_XX - f_Xy f_yy^-1
f_yX`` of the free parameters ``y`` (implicit function theorem), exact on each type.

Barrier on the gap ``g = D - d`` with activation distance ``dhat`` (IPC's C2 clamped log):

    b(g) = -kappa (g - dhat)^2 ln(g / dhat)  for 0 < g < dhat,  0 for g >= dhat,  +inf for g <= 0,

times a per-pair weight ``w`` (e.g. the product of the two rest edge lengths, so that the sum
approximates a double integral along the rod and does not grow with the mesh). In the model's
units (lengths over L, energies over G J / L) ``kappa`` is a pure number.

Two segments' distance is only C0 where they are parallel (the closest points jump from end to
end), which is where stacked layers of a ring sit, and their edge-edge Hessian grows as
``D / phi^2`` at a small angle ``phi``. IPC's remedy is available: :func:`mollified_pair_barrier`
multiplies the barrier by a mollifier of ``|a x b|^2`` that vanishes for parallel edges, and
node-edge pairs (a zero-length first segment, nodes ``(k, k, j, j + 1)``) then hold parallel
layers apart. :func:`barrier_terms` assembles either kind; :func:`additive_ccd`
(:mod:`der.kernels.contact_ccd`) bounds a step. The distance and step kernels are importable
from here too.
"""
import numpy as np
from numba import njit

from der.kernels.contact_ccd import (additive_ccd, max_displacement, ring_additive_ccd,
                                     ring_min_distance)
from der.kernels.contact_distance import (PARALLEL_EPS, TYPE_EE, TYPE_EP, TYPE_PE, TYPE_PP,
                                          _distance_at, closest_parameters, edge_vectors,
                                          pair_distances,
                                          quad_distances, segment_distance, segment_distances)

__all__ = ["PARALLEL_EPS", "TYPE_EE", "TYPE_EP", "TYPE_PE", "TYPE_PP", "additive_ccd", "barrier",
           "barrier_energy", "barrier_energy_grad_hess", "barrier_terms", "barrier_terms_typed",
           "closest_parameters", "max_displacement", "mollified_pair_barrier", "mollifier",
           "pair_barrier", "pair_barrier_at", "pair_distances", "pair_types", "quad_distances",
           "ring_additive_ccd", "ring_min_distance", "segment_distance", "segment_distances",
           "typed_parameters"]


@njit(cache=True)
def barrier(g, dhat):
    """``b(g) = -(g - dhat)^2 ln(g / dhat)`` and its first two derivatives, for 0 < g < dhat."""
    lg = np.log(g / dhat)
    h = g - dhat
    return -h * h * lg, -(2.0 * h * lg + h * h / g), -(2.0 * lg + 4.0 * h / g - h * h / (g * g))


@njit(cache=True)
def pair_barrier(p0, p1, q0, q1, d, dhat, kappa, want_hess, grad, hess):
    """Barrier energy of one pair of edges, its gradient and Hessian.

    Parameters
    ----------
    p0, p1, q0, q1 : (3,) float
        End nodes of the two edges.
    d, dhat, kappa : float
        Contact distance (capsule diameter), activation distance of the gap, stiffness.
    want_hess : bool
    grad : (12,) float, out
        Gradient on (p0, p1, q0, q1); zero when the pair is inactive or in contact.
    hess : (12, 12) float, out
        Hessian (written only with ``want_hess``).

    Returns
    -------
    float
        The energy: 0 if the gap is at least ``dhat``, ``+inf`` if it is not positive.
    """
    sig, tau, ty = closest_parameters(p0, p1, q0, q1)
    return pair_barrier_at(p0, p1, q0, q1, sig, tau, ty, d, dhat, kappa, want_hess, grad,
                           hess)


@njit(cache=True)
def pair_barrier_at(p0, p1, q0, q1, sig, tau, ty, d, dhat, kappa, want_hess, grad, hess):
    """:func:`pair_barrier` with the closest-point parameters ``sig, tau`` and distance type
    ``ty`` given: those of :func:`closest_parameters`, or a type continued off its region
    (:func:`typed_parameters`), where the same formulas are the smooth continuation."""
    c0, c1, c2, c3 = 1.0 - sig, sig, tau - 1.0, -tau
    w0 = c0 * p0[0] + c1 * p1[0] + c2 * q0[0] + c3 * q1[0]
    w1 = c0 * p0[1] + c1 * p1[1] + c2 * q0[1] + c3 * q1[1]
    w2 = c0 * p0[2] + c1 * p1[2] + c2 * q0[2] + c3 * q1[2]
    if ty == TYPE_EE:  # w is along n = a x b: take it so, free of the parameters' rounding
        a0, a1, a2 = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
        b0, b1, b2 = q1[0] - q0[0], q1[1] - q0[1], q1[2] - q0[2]
        n0 = a1 * b2 - a2 * b1
        n1 = a2 * b0 - a0 * b2
        n2 = a0 * b1 - a1 * b0
        f = ((p0[0] - q0[0]) * n0 + (p0[1] - q0[1]) * n1 + (p0[2] - q0[2]) * n2) / (
            n0 * n0 + n1 * n1 + n2 * n2)
        w0, w1, w2 = f * n0, f * n1, f * n2
    s = w0 * w0 + w1 * w1 + w2 * w2
    dist = np.sqrt(s)
    gap = dist - d
    grad[:] = 0.0
    if want_hess:
        hess[:, :] = 0.0
    if gap >= dhat:  # out of reach (most pairs of a pair list): before any array is made
        return 0.0
    if gap <= 0.0:
        return np.inf
    c = np.array([c0, c1, c2, c3])
    w = np.array([w0, w1, w2])
    a = np.empty(3)
    b = np.empty(3)
    for k in range(3):
        a[k] = p1[k] - p0[k]
        b[k] = q1[k] - q0[k]
    e0, e1, e2 = barrier(gap, dhat)
    es = kappa * e1 / (2.0 * dist)  # dE/ds, s = D^2
    ess = kappa * (e2 / (4.0 * s) - e1 / (4.0 * s * dist))
    gs = np.empty(12)  # gradient of s
    for k in range(4):
        for j in range(3):
            gs[3 * k + j] = 2.0 * c[k] * w[j]
    for i in range(12):
        grad[i] = es * gs[i]
    if want_hess:
        # Hessian of s: 2 (c c^T) x I3 minus the Schur term of the free parameters
        for k in range(4):
            for m in range(4):
                v = 2.0 * c[k] * c[m] * es
                for j in range(3):
                    hess[3 * k + j, 3 * m + j] = v
        nfree = 0
        F = np.zeros((12, 2))
        if ty == TYPE_EE or ty == TYPE_EP:  # sigma free: F = 2 (c_sigma w + c a)
            cs = (-1.0, 1.0, 0.0, 0.0)
            for k in range(4):
                for j in range(3):
                    F[3 * k + j, nfree] = 2.0 * (cs[k] * w[j] + c[k] * a[j])
            nfree += 1
        if ty == TYPE_EE or ty == TYPE_PE:  # tau free: F = 2 (c_tau w - c b)
            ct = (0.0, 0.0, 1.0, -1.0)
            for k in range(4):
                for j in range(3):
                    F[3 * k + j, nfree] = 2.0 * (ct[k] * w[j] - c[k] * b[j])
            nfree += 1
        aa = a[0] * a[0] + a[1] * a[1] + a[2] * a[2]
        bb = b[0] * b[0] + b[1] * b[1] + b[2] * b[2]
        ab = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
        M = np.zeros((2, 2))  # inverse of f_yy
        if ty == TYPE_EE:
            n0 = a[1] * b[2] - a[2] * b[1]
            n1 = a[2] * b[0] - a[0] * b[2]
            n2 = a[0] * b[1] - a[1] * b[0]
            det = 2.0 * (n0 * n0 + n1 * n1 + n2 * n2)  # det(f_yy) / 2 = 2 |a x b|^2
            M[0, 0], M[0, 1], M[1, 0], M[1, 1] = bb / det, ab / det, ab / det, aa / det
        elif ty == TYPE_EP:
            M[0, 0] = 0.5 / aa
        elif ty == TYPE_PE:
            M[0, 0] = 0.5 / bb
        for i in range(12):
            for j in range(12):
                schur = 0.0
                for u in range(nfree):
                    for v in range(nfree):
                        schur += F[i, u] * M[u, v] * F[j, v]
                hess[i, j] += ess * gs[i] * gs[j] - es * schur
    return kappa * e0


@njit(cache=True)
def mollifier(c, eps_x):
    """IPC's edge-edge mollifier ``m(c) = 2 c / eps_x - c^2 / eps_x^2`` below ``eps_x``, 1 above,
    of ``c = |a x b|^2``, and its first two derivatives."""
    if c >= eps_x:
        return 1.0, 0.0, 0.0
    return (2.0 - c / eps_x) * c / eps_x, 2.0 / eps_x - 2.0 * c / (eps_x * eps_x), -2.0 / (
        eps_x * eps_x)


@njit(cache=True)
def mollified_pair_barrier(p0, p1, q0, q1, d, dhat, kappa, eps_x, want_hess, grad, hess):
    """:func:`pair_barrier` times IPC's mollifier ``m(|a x b|^2)`` (``eps_x <= 0``: none).

    The barrier of two segments, a function of their distance, is only C0 where they are
    parallel (the closest points jump from one end to the other); the product is C1 there and
    vanishes for parallel edges, which must then be held apart by point-edge pairs
    (``p0 = p1``, see :func:`barrier_terms`), as in IPC. Suggested
    ``eps_x = 1e-3 |a_rest|^2 |b_rest|^2``. Arguments and return as :func:`pair_barrier`.
    """
    e = pair_barrier(p0, p1, q0, q1, d, dhat, kappa, want_hess, grad, hess)
    return _mollified(p0, p1, q0, q1, e, eps_x, -1, want_hess, grad, hess)


@njit(cache=True)
def _mollifier_in(c, eps_x, region):
    """:func:`mollifier` on its side of ``eps_x`` (``region`` -1), or continued from one side:
    its polynomial (``region`` 1) or 1 (``region`` 0) whatever ``c``."""
    if region == 0 or (region < 0 and c >= eps_x):
        return 1.0, 0.0, 0.0
    return (2.0 - c / eps_x) * c / eps_x, 2.0 / eps_x - 2.0 * c / (eps_x * eps_x), -2.0 / (
        eps_x * eps_x)


@njit(cache=True)
def _mollified(p0, p1, q0, q1, e, eps_x, region, want_hess, grad, hess):
    """The barrier ``e`` of a pair with its gradient ``grad`` and Hessian ``hess`` (in place)
    times the mollifier (:func:`_mollifier_in` with ``region``): the product's."""
    if eps_x <= 0.0 or e == 0.0 or e == np.inf:
        return e
    a = np.empty(3)
    b = np.empty(3)
    for k in range(3):
        a[k] = p1[k] - p0[k]
        b[k] = q1[k] - q0[k]
    aa = a[0] * a[0] + a[1] * a[1] + a[2] * a[2]
    bb = b[0] * b[0] + b[1] * b[1] + b[2] * b[2]
    ab = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    n0 = a[1] * b[2] - a[2] * b[1]
    n1 = a[2] * b[0] - a[0] * b[2]
    n2 = a[0] * b[1] - a[1] * b[0]
    c = n0 * n0 + n1 * n1 + n2 * n2
    m0, m1, m2 = _mollifier_in(c, eps_x, region)
    if m1 == 0.0:
        return e
    gc = np.empty(12)  # gradient of c: dc/da = 2 bb a - 2 ab b, dc/db = 2 aa b - 2 ab a
    for k in range(3):
        ga = 2.0 * bb * a[k] - 2.0 * ab * b[k]
        gb = 2.0 * aa * b[k] - 2.0 * ab * a[k]
        gc[k], gc[3 + k], gc[6 + k], gc[9 + k] = -ga, ga, -gb, gb
    if want_hess:
        sg = (-1.0, 1.0, -1.0, 1.0)
        for u in range(4):
            for v in range(4):
                su = sg[u] * sg[v]
                for k in range(3):
                    for l in range(3):
                        dk = 1.0 if k == l else 0.0
                        if u < 2 and v < 2:  # d2c / da da = 2 bb I - 2 b b^T
                            hc = 2.0 * bb * dk - 2.0 * b[k] * b[l]
                        elif u >= 2 and v >= 2:  # d2c / db db = 2 aa I - 2 a a^T
                            hc = 2.0 * aa * dk - 2.0 * a[k] * a[l]
                        elif u < 2:  # d2c / da db = 4 a b^T - 2 b a^T - 2 ab I
                            hc = 4.0 * a[k] * b[l] - 2.0 * b[k] * a[l] - 2.0 * ab * dk
                        else:
                            hc = 4.0 * a[l] * b[k] - 2.0 * b[l] * a[k] - 2.0 * ab * dk
                        i, j = 3 * u + k, 3 * v + l
                        hess[i, j] = (m0 * hess[i, j] + m1 * (gc[i] * grad[j] + grad[i] * gc[j])
                                      + e * (m2 * gc[i] * gc[j] + m1 * su * hc))
    for i in range(12):
        grad[i] = m0 * grad[i] + m1 * e * gc[i]
    return m0 * e


@njit(cache=True)
def _accumulate(k, nd, wk, g, h, want_hess, grad, hess):
    """Add pair ``k``'s weighted gradient ``wk g`` (12,) on its nodes ``nd`` to ``grad`` and
    store its weighted Hessian block ``wk h`` (12, 12) as ``hess[k]``."""
    for c in range(4):
        for r in range(3):
            grad[nd[c], r] += wk * g[3 * c + r]
    if want_hess:
        for r in range(12):
            for s in range(12):
                hess[k, r, s] = wk * h[r, s]


@njit(cache=True)
def barrier_terms(x, nodes, d, dhat, kappa, weight, eps_x, want_hess):
    """Barrier energy, node gradient and Hessian blocks of pairs given by their four nodes.

    Parameters
    ----------
    x : (N, 3) float
    nodes : (M, 4) int
        ``(p0, p1, q0, q1)`` node indices of each pair: ``(i, i + 1, j, j + 1)`` for edges
        ``i`` and ``j``, ``(k, k, j, j + 1)`` for node ``k`` against edge ``j`` (a zero-length
        first segment: point-point or point-edge types only; its second slot stays zero).
    d, dhat, kappa : float
    weight : (M,) float
    eps_x : (M,) float
        Mollifier threshold of each pair (:func:`mollified_pair_barrier`; 0: none, and
        always 0 for point-edge pairs).
    want_hess : bool

    Returns
    -------
    energy : float
        ``+inf`` if a gap is not positive.
    grad : (N, 3) float
    hess : (M, 12, 12) float
        Block of pair ``m`` on ``nodes[m]`` (``(0, 12, 12)`` without ``want_hess``). A
        node-edge block names its node twice: scatter with accumulation (``np.add.at``).
    """
    return _pairs_terms(x, nodes, d, dhat, kappa, weight, eps_x, np.zeros((0, 5)), want_hess)


@njit(cache=True)
def _pairs_terms(x, nodes, d, dhat, kappa, weight, eps_x, types, want_hess):
    """:func:`barrier_terms` (``types`` with no row) or :func:`barrier_terms_typed`."""
    typed = types.shape[0] > 0
    n = x.shape[0]
    m = nodes.shape[0]
    grad = np.zeros((n, 3))
    hess = np.zeros((m if want_hess else 0, 12, 12))
    g = np.empty(12)
    h = np.empty((12, 12))
    e = 0.0
    for k in range(m):
        if typed and types[k, 4] == 0.0:
            continue
        nd = nodes[k]
        p0, p1, q0, q1 = x[nd[0]], x[nd[1]], x[nd[2]], x[nd[3]]
        if typed:
            sig, tau, ty = typed_parameters(p0, p1, q0, q1, int(types[k, 0]), types[k, 1],
                                            types[k, 2])
            ek = pair_barrier_at(p0, p1, q0, q1, sig, tau, ty, d, dhat, kappa, want_hess, g, h)
            ek = _mollified(p0, p1, q0, q1, ek, eps_x[k], int(types[k, 3]), want_hess, g, h)
        else:
            ek = mollified_pair_barrier(p0, p1, q0, q1, d, dhat, kappa, eps_x[k], want_hess, g,
                                        h)
        if ek == 0.0:
            continue
        wk = weight[k]
        e += wk * ek
        if ek != np.inf:
            _accumulate(k, nd, wk, g, h, want_hess, grad, hess)
    return e, grad, hess


@njit(cache=True)
def typed_parameters(p0, p1, q0, q1, ty, sig0, tau0):
    """Closest-point parameters of segments ``p0-p1``, ``q0-q1`` for the distance type ``ty``
    continued off its region: the parameters it fixes at the ends it fixes (``sig0``, ``tau0``,
    0 or 1) and the free ones unclamped (the foot of the perpendicular on the line, or the
    lines' closest points). On its own region this is :func:`closest_parameters`; the barrier
    at these parameters (:func:`pair_barrier_at`) is the smooth continuation of its piece.
    Parallel edges (``|a x b|^2 <= PARALLEL_EPS |a|^2 |b|^2``) have no edge-edge piece: for
    ``TYPE_EE`` their own parameters and type are returned."""
    a0, a1, a2, b0, b1, b2, r0, r1, r2, aa, bb, ab = edge_vectors(p0, p1, q0, q1)
    if ty == TYPE_PE and bb > 0.0:
        return sig0, (b0 * r0 + b1 * r1 + b2 * r2 + sig0 * ab) / bb, TYPE_PE
    if ty == TYPE_EP and aa > 0.0:
        return (tau0 * ab - (a0 * r0 + a1 * r1 + a2 * r2)) / aa, tau0, TYPE_EP
    if ty == TYPE_EE:
        n0, n1, n2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
        nn = n0 * n0 + n1 * n1 + n2 * n2
        if aa > 0.0 and bb > 0.0 and nn > PARALLEL_EPS * aa * bb:
            sig = -((b1 * n2 - b2 * n1) * r0 + (b2 * n0 - b0 * n2) * r1
                    + (b0 * n1 - b1 * n0) * r2) / nn
            tau = -((a1 * n2 - a2 * n1) * r0 + (a2 * n0 - a0 * n2) * r1
                    + (a0 * n1 - a1 * n0) * r2) / nn
            return sig, tau, TYPE_EE
        return closest_parameters(p0, p1, q0, q1)
    if ty == TYPE_PP:
        return sig0, tau0, TYPE_PP
    return closest_parameters(p0, p1, q0, q1)


@njit(cache=True)
def pair_types(x, nodes, eps_x, d, dhat):
    """The piece each pair's barrier is on at ``x``: (M, 5) float of its distance type
    (``TYPE_*``), ``sigma`` and ``tau`` (:func:`closest_parameters`), its mollifier's side
    (1 below ``eps_x``, 0 above or without one) and whether it is within reach (1 if its gap
    ``D - d`` is below ``dhat``), for :func:`barrier_terms_typed`."""
    m = nodes.shape[0]
    out = np.empty((m, 5))
    for k in range(m):
        nd = nodes[k]
        p0, p1, q0, q1 = x[nd[0]], x[nd[1]], x[nd[2]], x[nd[3]]
        sig, tau, ty = closest_parameters(p0, p1, q0, q1)
        below = 0.0
        if eps_x[k] > 0.0:
            c = 0.0
            for j in range(3):
                aj = p1[(j + 1) % 3] - p0[(j + 1) % 3]
                ak = p1[(j + 2) % 3] - p0[(j + 2) % 3]
                bj = q1[(j + 1) % 3] - q0[(j + 1) % 3]
                bk = q1[(j + 2) % 3] - q0[(j + 2) % 3]
                nj = aj * bk - ak * bj
                c += nj * nj
            below = 1.0 if c < eps_x[k] else 0.0
        near = 1.0 if _distance_at(p0, p1, q0, q1, sig, tau) - d < dhat else 0.0
        out[k, 0], out[k, 1], out[k, 2], out[k, 3], out[k, 4] = ty, sig, tau, below, near
    return out


@njit(cache=True)
def barrier_terms_typed(x, nodes, d, dhat, kappa, weight, eps_x, types, want_hess):
    """:func:`barrier_terms` with every pair on the piece ``types`` gives it (:func:`pair_types`
    at another state: its distance type continued, :func:`typed_parameters`, and its
    mollifier's side; a pair out of reach there is left out, its barrier continued as zero):
    the smooth continuation of the barrier from that state's pieces, equal to
    :func:`barrier_terms` wherever no pair has left its piece or come within reach. Arguments
    and returns as :func:`barrier_terms`."""
    return _pairs_terms(x, nodes, d, dhat, kappa, weight, eps_x, types, want_hess)


@njit(cache=True)
def barrier_energy(x, pi, pj, d, dhat, kappa, weight):
    """Total barrier energy of the edge pairs ``(pi[m], pj[m])`` of the closed polyline ``x``.

    Parameters
    ----------
    x : (N, 3) float
    pi, pj : (M,) int
        Edge indices of the pairs (edge ``i`` joins nodes ``i`` and ``(i + 1) % N``).
    d, dhat, kappa : float
        Contact distance, activation distance of the gap, stiffness.
    weight : (M,) float
        Weight of each pair's barrier.

    Returns
    -------
    float
        ``sum_m weight[m] kappa b(g_m)``; ``+inf`` if a gap is not positive.
    """
    n = x.shape[0]
    g = np.empty(12)
    h = np.empty((12, 12))
    e = 0.0
    for k in range(pi.shape[0]):
        i, j = pi[k], pj[k]
        e += weight[k] * pair_barrier(x[i], x[(i + 1) % n], x[j], x[(j + 1) % n],
                                      d, dhat, kappa, False, g, h)
    return e


@njit(cache=True)
def _edge_pair_nodes(n, pi, pj):
    """``(i, i + 1, j, j + 1) mod n`` of each edge pair ``(pi[m], pj[m])``: (M, 4) int64."""
    nodes = np.empty((pi.shape[0], 4), np.int64)
    for k in range(pi.shape[0]):
        i, j = pi[k], pj[k]
        nodes[k, 0], nodes[k, 1], nodes[k, 2], nodes[k, 3] = i, (i + 1) % n, j, (j + 1) % n
    return nodes


@njit(cache=True)
def barrier_energy_grad_hess(x, pi, pj, d, dhat, kappa, weight, want_hess):
    """Barrier energy, gradient on the nodes and per-pair Hessian blocks.

    Parameters
    ----------
    x : (N, 3) float
    pi, pj : (M,) int
        Edge indices of the pairs.
    d, dhat, kappa : float
    weight : (M,) float
    want_hess : bool

    Returns
    -------
    energy : float
        ``+inf`` if a gap is not positive (gradient and blocks of such pairs are zero).
    grad : (N, 3) float
        Gradient on node positions.
    hess : (M, 12, 12) float
        Hessian block of each pair on its nodes ``nodes[m]`` (``(0, 12, 12)`` without
        ``want_hess``); zero for inactive pairs.
    nodes : (M, 4) int64
        ``(i, i + 1, j, j + 1) mod N``: the node of each 3-row/column block of ``hess[m]``.
    """
    nodes = _edge_pair_nodes(x.shape[0], pi, pj)
    # unmollified: mollified_pair_barrier with eps_x = 0 is pair_barrier
    e, grad, hess = barrier_terms(x, nodes, d, dhat, kappa, weight, np.zeros(pi.shape[0]),
                                  want_hess)
    return e, grad, hess, nodes
