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
        gap0 = segment_distance(x[nd[0]], x[nd[1]], x[nd[2]], x[nd[3]]) - d
        if gap0 <= 0.0:
            return 0.0
        for c in range(3):
            mean = 0.25 * (dx[nd[0], c] + dx[nd[1], c] + dx[nd[2], c] + dx[nd[3], c])
            for s in range(4):
                v[s, c] = dx[nd[s], c] - mean
        sp = np.empty(4)
        for s in range(4):
            sp[s] = np.sqrt(v[s, 0] ** 2 + v[s, 1] ** 2 + v[s, 2] ** 2)
        lp = max(sp[0], sp[1]) + max(sp[2], sp[3])
        if gap0 >= lp * best:  # cannot close before best
            continue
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
        best = min(best, t)
    return best
