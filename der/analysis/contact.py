"""Self-contact of a closed ring: proximity, the contact barrier, and a collision-free step bound.

The ring is a closed polyline ``x`` (N, 3); edge ``i`` joins node ``i`` to node ``(i + 1) % N``.
Two edges are compared only when they are more than ``skip`` edges apart along the ring
(neighbours along the rod are always close); the default ``skip`` spans three contact distances
(:func:`default_skip`).

Proximity runs in O(N log N) time and O(N) memory: a KD-tree (``scipy.spatial.cKDTree``) on the
edge midpoints yields the pairs whose midpoints are within ``r + l_max`` (``l_max`` the longest
edge), a superset of the pairs whose segments are within ``r`` (the segment distance is at least
the midpoint distance minus the two half lengths), block by block of edges; their exact
segment-segment distances come from :mod:`der.kernels.contact`. The time also grows with the
number of neighbours along the rod within ``r`` (~ r / l per edge, all skipped).

- :func:`self_contact`: the flag of a state that touches or passes through itself (the smallest
  distance between edges that are not neighbours, against a thickness). Up to ``DENSE_MAX``
  edges every pair is compared in one kernel (:func:`der.kernels.contact.ring_min_distance`,
  a pair passed over when its midpoints put it beyond the best so far): the same distance and
  pair as the search, at a fraction of its cost there.
- :func:`close_pairs` (edge-edge) and :func:`close_point_edge_pairs` (node-edge): the pairs
  within a distance, for the contact energy.
- :func:`contact_energy` (edge pairs) and :func:`contact_terms` (pairs given by their nodes:
  edge-edge, optionally mollified as IPC does near parallel, and node-edge): the IPC barrier
  summed over pairs, its gradient on the nodes and its Hessian blocks.
- :func:`max_step_before_contact`: a step fraction that keeps every gap positive (additive CCD).

For a contact energy fix ``skip`` once from the rest lengths (e.g. ``max(2, ceil(3 (d + dhat)
/ min(lbar)))``) so that the pairs considered never change with the state. The barrier as a
term of a model's energy is :class:`der.analysis.contact_model.ContactModel`.
"""
from __future__ import annotations

import numpy as np


def edge_lengths(x):
    """Lengths (N,) of the edges of the closed polyline ``x`` (N, 3)."""
    return np.linalg.norm(np.roll(x, -1, axis=0) - x, axis=1)


def default_skip(x, distance):
    """Edges closer than this along the ring are not compared: enough to span three
    ``distance`` at the shortest edge of ``x`` (N, 3), at least 2 (as the all-pairs check did)."""
    return max(2, int(np.ceil(3 * distance / max(edge_lengths(x).min(), 1e-300))))


BLOCK = 2048  # edges per block of the KD-tree search: bounds its memory
DENSE_MAX = 512  # up to this many edges the midpoints' distances are all compared at once


def _apart(i, j, n, skip):
    """Which pairs ``(i, j)`` have ``i < j`` and are more than ``skip`` edges apart around the
    ring of ``n`` edges."""
    sep = j - i
    return (sep > 0) & (np.minimum(sep, n - sep) > skip)


def _dense_candidates(mid, r, skip):
    """The pairs of :func:`candidate_blocks` for a small ring: every midpoint distance (n^2,
    at most 2 MB here) from the Gram matrix, cheaper than importing and querying a KD-tree (the
    radius's relative margin of 1e-12 covers the Gram form's round-off)."""
    n = len(mid)
    c = mid - mid.mean(0)  # centred: the Gram form's round-off is relative to the ring's size
    sq = np.einsum("ij,ij->i", c, c)
    d2 = sq[:, None] + sq[None, :] - 2.0 * (c @ c.T)
    i, j = np.nonzero(d2 <= r * r)
    keep = _apart(i, j, n, skip)
    return i[keep].astype(np.int64), j[keep].astype(np.int64)


def candidate_blocks(x, radius, skip, block=BLOCK):
    """Edge pairs ``(i, j)``, ``i < j``, more than ``skip`` edges apart, that may be within
    ``radius`` of each other: every pair whose segment distance is at most ``radius`` is in.

    The pairs come block by block of ``i`` (``block`` edges at a time), so that memory stays
    O(block x pairs per edge) however fine the mesh: along a smooth rod every edge has
    ~ 2 radius / l neighbours within ``radius``, all skipped but found by the tree first. Rings
    of up to ``DENSE_MAX`` edges compare all midpoints at once instead (one block).

    Parameters
    ----------
    x : (N, 3) float
    radius : float
    skip : int
    block : int

    Yields
    ------
    i, j : (M,) int64, sorted by ``i`` then ``j``.
    """
    n = len(x)
    mid = 0.5 * (x + np.roll(x, -1, axis=0))
    lmax = edge_lengths(x).max()
    r = (radius + lmax) * (1 + 1e-12) + 1e-300
    if n <= DENSE_MAX:
        yield _dense_candidates(mid, r, skip)
        return
    from scipy.spatial import cKDTree

    tree = cKDTree(mid)
    for b0 in range(0, n, block):
        sub = cKDTree(mid[b0:b0 + block])
        m = sub.sparse_distance_matrix(tree, r, output_type="ndarray")
        i = m["i"].astype(np.int64) + b0
        j = m["j"].astype(np.int64)
        del m
        keep = _apart(i, j, n, skip)
        i, j = i[keep], j[keep]
        order = np.lexsort((j, i))
        yield i[order], j[order]


def candidate_pairs(x, radius, skip):
    """All of :func:`candidate_blocks` at once: (i, j), (M,) int64 each, sorted."""
    blocks = list(candidate_blocks(x, radius, skip))
    if not blocks:
        return np.empty(0, np.int64), np.empty(0, np.int64)
    return np.concatenate([b[0] for b in blocks]), np.concatenate([b[1] for b in blocks])


def close_pairs(x, radius, skip=None):
    """Edge pairs more than ``skip`` edges apart whose segments are closer than ``radius``.

    Parameters
    ----------
    x : (N, 3) float
    radius : float
    skip : int, optional
        Default :func:`default_skip` ``(x, radius)``. For a contact energy pass a fixed value
        (from the rest lengths) so that the set of pairs considered does not change with ``x``.

    Returns
    -------
    i, j : (M,) int64
        Edge indices, ``i < j``, sorted.
    dist : (M,) float
        Their segment-segment distances.
    """
    from der.kernels.contact_distance import pair_distances

    if skip is None:
        skip = default_skip(x, radius)
    x = np.ascontiguousarray(x, dtype=float)
    out_i, out_j, out_d = [np.empty(0, np.int64)], [np.empty(0, np.int64)], [np.empty(0)]
    for i, j in candidate_blocks(x, radius, skip):
        dist, _ = pair_distances(x, i, j)
        keep = dist < radius
        out_i.append(i[keep])
        out_j.append(j[keep])
        out_d.append(dist[keep])
    return np.concatenate(out_i), np.concatenate(out_j), np.concatenate(out_d)


def close_point_edge_pairs(x, radius, skip, block=BLOCK):
    """Node-edge pairs closer than ``radius``: node ``k`` against edge ``j`` when ``j`` is more
    than ``skip`` edges from both edges at the node (``k - 1`` and ``k``).

    Parameters
    ----------
    x : (N, 3) float
    radius : float
    skip : int
    block : int
        Nodes per block of the KD-tree search.

    Returns
    -------
    k, j : (M,) int64
        Node and edge indices, sorted by ``k`` then ``j``.
    dist : (M,) float
        Point-segment distances.
    """
    from scipy.spatial import cKDTree

    from der.kernels.contact_distance import quad_distances

    x = np.ascontiguousarray(x, dtype=float)
    n = len(x)
    mid = 0.5 * (x + np.roll(x, -1, axis=0))
    r = (radius + 0.5 * edge_lengths(x).max()) * (1 + 1e-12) + 1e-300
    tree = cKDTree(mid)
    out_k, out_j, out_d = [np.empty(0, np.int64)], [np.empty(0, np.int64)], [np.empty(0)]
    for b0 in range(0, n, block):
        m = cKDTree(x[b0:b0 + block]).sparse_distance_matrix(tree, r, output_type="ndarray")
        k = m["i"].astype(np.int64) + b0
        j = m["j"].astype(np.int64)
        del m
        s0, s1 = np.abs(j - k), np.abs(j - (k - 1) % n)
        keep = (np.minimum(s0, n - s0) > skip) & (np.minimum(s1, n - s1) > skip)
        k, j = k[keep], j[keep]
        order = np.lexsort((j, k))
        k, j = k[order], j[order]
        dist = quad_distances(x, point_edge_nodes(n, k, j))
        keep = dist < radius
        out_k.append(k[keep])
        out_j.append(j[keep])
        out_d.append(dist[keep])
    return np.concatenate(out_k), np.concatenate(out_j), np.concatenate(out_d)


def edge_pair_nodes(n, i, j):
    """Nodes (M, 4) ``(i, i + 1, j, j + 1) mod n`` of edge pairs, for :func:`contact_terms`."""
    i, j = np.asarray(i, np.int64), np.asarray(j, np.int64)
    return np.stack([i, (i + 1) % n, j, (j + 1) % n], axis=1)


def point_edge_nodes(n, k, j):
    """Nodes (M, 4) ``(k, k, j, j + 1) mod n`` of node-edge pairs, for :func:`contact_terms`."""
    k, j = np.asarray(k, np.int64), np.asarray(j, np.int64)
    return np.stack([k, k, j, (j + 1) % n], axis=1)


def mollifier_eps(lbar, i, j, factor=1e-3):
    """IPC's mollifier thresholds ``factor |a_rest|^2 |b_rest|^2`` (M,) of edge pairs ``(i, j)``,
    ``lbar`` (N,) the rest edge lengths."""
    return factor * lbar[i] ** 2 * lbar[j] ** 2


def self_contact(x, thickness, skip=None):
    """Whether the closed ring ``x`` touches or passes through itself.

    Parameters
    ----------
    x : (N, 3) float
        Node positions.
    thickness : float
        Contact distance (same units as ``x``).
    skip : int, optional
        Pairs of edges closer than this many edges along the ring are not compared (default
        :func:`default_skip`: enough edges to span 3 thicknesses, at least 2).

    Returns
    -------
    in_contact : bool
        The smallest distance is below ``thickness``.
    dmin : float
        The smallest segment-segment distance over the pairs compared (``inf`` if none).
    pair : (int, int)
        The edges ``(i, j)``, ``i < j``, at that distance (``(-1, -1)`` if none).
    """
    from der.kernels.contact_distance import pair_distances

    x = np.ascontiguousarray(x, dtype=float)
    n = len(x)
    if skip is None:
        skip = default_skip(x, thickness)
    if n <= 2 * skip + 1:  # no pair is more than skip edges apart
        return False, np.inf, (-1, -1)
    if n <= DENSE_MAX:  # every pair in one kernel (those its midpoints put beyond the best
        # so far not measured)
        from der.kernels.contact import ring_min_distance

        best, i, j = ring_min_distance(x, skip)
        return bool(best < thickness), float(best), (int(i), int(j))
    # an upper bound of the smallest distance: the pairs just skip + 1 edges apart
    i0 = np.arange(n, dtype=np.int64)
    d0, _ = pair_distances(x, i0, (i0 + skip + 1) % n)
    best, pair = np.inf, (-1, -1)
    for i, j in candidate_blocks(x, float(d0.min()), skip):  # every pair at most that far
        if len(i):
            d, _ = pair_distances(x, i, j)
            k = int(np.argmin(d))
            if d[k] < best:  # blocks come in increasing i: the first of equals is kept
                best, pair = float(d[k]), (int(i[k]), int(j[k]))
    return bool(best < thickness), best, pair


def contact_energy(x, i, j, d, dhat, kappa, weight=None, want_hess=True):
    """IPC barrier of the edge pairs ``(i, j)``: energy, gradient and Hessian blocks.

    Parameters
    ----------
    x : (N, 3) float
    i, j : (M,) int
        Edge pairs (e.g. from :func:`close_pairs` ``(x, d + dhat, skip)``; pairs whose gap is
        at least ``dhat`` contribute nothing).
    d, dhat, kappa : float
        Contact distance, activation distance of the gap ``D - d``, stiffness.
    weight : (M,) float, optional
        Weight of each pair's barrier (default 1).
    want_hess : bool

    Returns
    -------
    energy : float
        ``sum weight kappa b(D - d)``, ``b(g) = -(g - dhat)^2 ln(g / dhat)``; ``inf`` if a gap is
        not positive.
    grad : (N, 3) float
    hess : (M, 12, 12) float
        Hessian block of pair ``m`` on the nodes ``nodes[m]`` (3 rows per node).
    nodes : (M, 4) int64
        ``(i, i + 1, j, j + 1) mod N``.
    """
    from der.kernels.contact import barrier_energy_grad_hess

    i = np.ascontiguousarray(i, dtype=np.int64)
    j = np.ascontiguousarray(j, dtype=np.int64)
    w = np.ones(len(i)) if weight is None else np.ascontiguousarray(weight, dtype=float)
    return barrier_energy_grad_hess(np.ascontiguousarray(x, dtype=float), i, j, float(d),
                                    float(dhat), float(kappa), w, bool(want_hess))


def contact_terms(x, nodes, d, dhat, kappa, weight=None, eps_x=None, want_hess=True):
    """IPC barrier of pairs given by their nodes (edge-edge, optionally mollified, and
    node-edge): energy, gradient and Hessian blocks (:func:`der.kernels.contact.barrier_terms`).

    Parameters
    ----------
    x : (N, 3) float
    nodes : (M, 4) int
        From :func:`edge_pair_nodes` and :func:`point_edge_nodes` (concatenated).
    d, dhat, kappa : float
    weight : (M,) float, optional
        Default 1.
    eps_x : (M,) float, optional
        Mollifier thresholds of the edge-edge pairs (:func:`mollifier_eps`), 0 for node-edge
        pairs; default none.
    want_hess : bool

    Returns
    -------
    energy : float
    grad : (N, 3) float
    hess : (M, 12, 12) float
        Block of pair ``m`` on ``nodes[m]``.
    """
    from der.kernels.contact import barrier_terms

    nodes = np.ascontiguousarray(nodes, dtype=np.int64).reshape(-1, 4)
    m = len(nodes)
    w = np.ones(m) if weight is None else np.ascontiguousarray(weight, dtype=float)
    ex = np.zeros(m) if eps_x is None else np.ascontiguousarray(eps_x, dtype=float)
    return barrier_terms(np.ascontiguousarray(x, dtype=float), nodes, float(d), float(dhat),
                         float(kappa), w, ex, bool(want_hess))


SUBSTEP_PAIRS = 100000  # candidate pairs a sub-step of max_step_before_contact may search


def max_step_before_contact(x, dx, d, skip=None, min_fraction=0.1, max_iter=1000,
                            substep=None):
    """A conservative step bound: an ``alpha`` in [0, 1] such that along ``x + s dx``,
    ``0 <= s <= alpha``, no gap ``D - d`` between edges more than ``skip`` apart reaches 0.

    Additive continuous collision detection (:func:`der.kernels.contact.additive_ccd`, after
    Li, Kaufman and Jiang 2021) on the pairs that can come within ``d``: with the step's
    common translation removed, no node moves more than ``v``, so no distance falls by more
    than ``2 v``; the step is cut into sub-steps over which ``2 v`` stays below ``substep``
    (default the most of ``d``, 16 mean edge lengths and ``SUBSTEP_PAIRS / N`` of them), so
    that the pairs searched per sub-step stay O(N) however long the step; a step whose ``2 v``
    is below the smallest gap is taken whole. Node-edge pairs need no separate test (a
    node-edge distance is at least that of the edges at the node).

    Parameters
    ----------
    x, dx : (N, 3) float
        Positions and step.
    d : float
        Contact distance.
    skip : int, optional
        Default :func:`default_skip` ``(x, d)``.
    min_fraction : float
        Each pair keeps at least this fraction of its gap at the start of a sub-step.
    max_iter : int
        Advances per pair and sub-step (a pair that has not finished is safe where it got).
    substep : float, optional

    Returns
    -------
    float
        ``alpha``: 1.0 if no pair can reach contact, 0.0 if a gap is already not positive.
    """
    from der.kernels.contact import additive_ccd

    x = np.ascontiguousarray(x, dtype=float)
    dx = np.asarray(dx, dtype=float)
    if skip is None:
        skip = default_skip(x, d)
    rel = np.ascontiguousarray(dx - dx.mean(axis=0))  # a translation changes no distance
    vmax = float(np.linalg.norm(rel, axis=1).max())
    if vmax == 0.0:
        return 1.0
    n = len(x)
    lmean = float(edge_lengths(x).mean())
    if substep is None:  # about SUBSTEP_PAIRS candidate pairs per sub-step
        substep = max(d, 16 * lmean, SUBSTEP_PAIRS * lmean / n)
    k_sub = max(1, int(np.ceil(2 * vmax / substep)))
    if k_sub > 1:  # no pair can close by more than 2 vmax: far from contact, the whole step
        _, dmin, _ = self_contact(x, d, skip)
        if dmin - d > 2 * vmax * (1 + 1e-12):
            return 1.0
    for k in range(k_sub):
        a0 = k / k_sub
        xk = x + a0 * rel
        i, j, dist = close_pairs(xk, (d + 2 * vmax / k_sub) * (1 + 1e-12), skip)
        if len(i) == 0:
            continue
        if np.any(dist <= d):
            return a0
        t = additive_ccd(xk, rel / k_sub, edge_pair_nodes(n, i, j), float(d),
                         float(min_fraction), int(max_iter))
        if t < 1.0:
            return a0 + t / k_sub
    return 1.0
