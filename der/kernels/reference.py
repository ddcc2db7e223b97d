"""Numpy twins of the numba kernels (:mod:`der.kernels.rod`, :mod:`der.kernels.rest`,
:mod:`der.kernels.contact`), written for clarity, not speed.

They evaluate the same quantities straight from their definitions (the energy: frames
transported from a source configuration, then curvature, twist and stretch; the rest state:
rotations composed and read back as strains; contact: distances of all segment pairs), without
any of the kernels' closed-form derivatives, so that tests can compare the two and
finite-difference the twin.
"""
import numpy as np


def transport(u, t0, t1):
    c = np.einsum("ij,ij->i", t0, t1)
    return u - (np.einsum("ij,ij->i", u, t1) / (1.0 + c))[:, None] * (t0 + t1)


def signed_angle(a, b, n):
    return np.arctan2(np.einsum("ij,ij->i", np.cross(a, b), n), np.einsum("ij,ij->i", a, b))


def frames(x, u_src, t_src, mref_src):
    """Tangents, lengths, transported reference directors and continuous reference twists."""
    e = np.roll(x, -1, axis=0) - x
    le = np.linalg.norm(e, axis=1)
    t = e / le[:, None]
    u = transport(u_src, t_src, t)
    u -= np.einsum("ij,ij->i", u, t)[:, None] * t
    u /= np.linalg.norm(u, axis=1)[:, None]
    te, ue = np.roll(t, 1, axis=0), np.roll(u, 1, axis=0)
    a = signed_angle(transport(ue, te, t), u, t)
    d = a - mref_src
    mref = mref_src + d - 2 * np.pi * np.floor((d + np.pi) / (2 * np.pi))
    return t, le, u, mref


def vertex_strains(t, d1, d2, theta, mref):
    """The discrete strains at each vertex ``i`` (between edges ``i - 1`` and ``i``, the previous
    entry along the first axis, cyclically): material curvatures (N, 2) from the curvature
    binormal ``kb = 2 t_e x t_f / (1 + t_e . t_f)`` and the two edges' directors, and twist
    (N,) ``theta_i - theta_{i-1} + mref_i``. Arrays (N, ..., 3) and (N, ...)."""
    kb = curvature_binormals(t)
    k1 = 0.5 * np.einsum("...j,...j->...", kb, np.roll(d1, 1, axis=0) + d1)
    k2 = 0.5 * np.einsum("...j,...j->...", kb, np.roll(d2, 1, axis=0) + d2)
    return np.stack([k1, k2], axis=-1), theta - np.roll(theta, 1, axis=0) + mref


def curvature_binormals(t):
    """The discrete curvature binormal ``kb = 2 t_e x t_f / (1 + t_e . t_f)`` at each vertex
    (edges ``e = i - 1`` and ``f = i``), |kb| = 2 tan(turning angle / 2)."""
    te = np.roll(t, 1, axis=0)
    return 2.0 * np.cross(te, t) / (1.0 + np.einsum("...j,...j->...", te, t))[..., None]


def energy(q, u_src, t_src, mref_src, lbar, kbar, mbar, S, ea):
    """Total energy at dofs ``q`` (4N,) with reference frames transported from the source."""
    n = q.size // 4
    x = q.reshape(n, 4)[:, :3]
    theta = q.reshape(n, 4)[:, 3]
    t, le, u, mref = frames(x, u_src, t_src, mref_src)
    v = np.cross(t, u)
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    d1 = c * u + s * v
    d2 = -s * u + c * v
    es = 0.5 * ea * lbar * (le / lbar - 1.0) ** 2
    kappa, m = vertex_strains(t, d1, d2, theta, mref)
    r = np.column_stack([kappa - kbar, m - mbar])
    eb = 0.5 * np.einsum("ia,iab,ib->i", r, S, r)
    return es.sum() + eb.sum()


def retract_positions(x, dx, dth, theta, u):
    """Numpy twin of :func:`der.kernels.rod.retract_positions`."""
    e = np.roll(x, -1, axis=0) - x
    le = np.linalg.norm(e, axis=1)
    t = e / le[:, None]
    d1 = np.cos(theta)[:, None] * u + np.sin(theta)[:, None] * np.cross(t, u)
    de = np.roll(dx, -1, axis=0) - dx
    a = np.einsum("ij,ij->i", de, t)
    w = np.cross(t, de) / le[:, None] + dth[:, None] * t
    th = np.linalg.norm(w, axis=1)
    k = w / np.maximum(th, 1e-300)[:, None]
    c, s = np.cos(th)[:, None], np.sin(th)[:, None]

    def turned(v):
        return c * v + s * np.cross(k, v) + (1 - c) * np.einsum("ij,ij->i", k, v)[:, None] * k
    tn = turned(t)
    en = (le + a)[:, None] * tn
    gap = en.sum(0)
    P = np.eye(3)[None] - tn[:, :, None] * tn[:, None, :]
    lam = np.linalg.solve(P.sum(0), gap)
    en -= P @ lam
    out = np.empty_like(x)
    out[0] = x[0] + dx[0]
    out[1:] = out[0] + np.cumsum(en[:-1], axis=0)
    return out, turned(d1)


def retract_state(x, dx, dth, theta, u, t, mref):
    """Numpy twin of :func:`der.kernels.rod.retract_state`."""
    xn, d1 = retract_positions(x, dx, dth, theta, u)
    tn, _, un, mn = frames(xn, u, t, mref)
    a = np.arctan2(np.einsum("ij,ij->i", d1, np.cross(tn, un)), np.einsum("ij,ij->i", d1, un))
    g = theta + dth
    d = a - g + np.pi
    return xn, g + (d - 2 * np.pi * np.floor(d / (2 * np.pi))) - np.pi, un, tn, mn


# ---------------------------------------------------------------- self-contact (kernels.contact)
CONTACT_PARALLEL_EPS = 1e-10  # as der.kernels.contact.PARALLEL_EPS


def segment_distances_all_pieces(p0, p1, q0, q1):
    """Distances between segments ``p0-p1`` and ``q0-q1`` (arrays (M, 3)) straight from their
    definition: the smallest of the nine candidate distances (four point-point, four point-line
    where the foot of the perpendicular falls inside the segment, one line-line where both
    closest points fall inside, unless the edges are parallel to ``CONTACT_PARALLEL_EPS``).

    Returns (M,) distances."""
    return _distance_pieces(p0, p1, q0, q1, False).min(axis=1)


def contact_barrier_energy(x, pi, pj, d, dhat, kappa, weight):
    """Numpy twin of :func:`der.kernels.contact.barrier_energy`: the sum over edge pairs
    ``(pi, pj)`` of ``weight kappa b(D - d)``, ``b(g) = -(g - dhat)^2 ln(g / dhat)`` on
    ``0 < g < dhat``, 0 above, ``+inf`` at or below 0."""
    n = len(x)
    D = segment_distances_all_pieces(x[pi], x[(pi + 1) % n], x[pj], x[(pj + 1) % n])
    g = D - d
    act = (g > 0) & (g < dhat)
    gs = np.where(act, g, dhat)
    b = np.where(act, -(gs - dhat) ** 2 * np.log(gs / dhat), 0.0)
    b = np.where(g <= 0, np.inf, b)
    return float(np.sum(weight * kappa * b))


def self_contact_all_pairs(x, thickness, skip=None):
    """The all-pairs self-contact check der used before the KD-tree one (O(N^2) time and
    memory), kept as the reference of :func:`der.analysis.contact.self_contact`: returns
    (in_contact, smallest distance, (i, j)) over edge pairs more than ``skip`` edges apart."""
    n = len(x)
    le = np.linalg.norm(np.roll(x, -1, axis=0) - x, axis=1)
    if skip is None:
        skip = max(2, int(np.ceil(3 * thickness / max(le.min(), 1e-300))))
    i, j = np.triu_indices(n, 1)
    gap = np.minimum(j - i, n - (j - i))
    keep = gap > skip
    i, j = i[keep], j[keep]
    if len(i) == 0:
        return False, np.inf, (-1, -1)
    p0, p1, q0, q1 = x[i], x[(i + 1) % n], x[j], x[(j + 1) % n]
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = np.einsum("ij,ij->i", d1, r)
    b = np.einsum("ij,ij->i", d1, d2)
    den = a * e - b * b
    s = np.where(den > 1e-14 * a * e, np.clip((b * f - c * e) / np.where(den > 0, den, 1), 0, 1), 0)
    t = (b * s + f) / e
    t_c = np.clip(t, 0, 1)
    s = np.where(t != t_c, np.clip((b * t_c - c) / a, 0, 1), s)
    d = np.linalg.norm(p0 + d1 * s[:, None] - q0 - d2 * t_c[:, None], axis=1)
    k = int(np.argmin(d))
    return bool(d[k] < thickness), float(d[k]), (int(i[k]), int(j[k]))


def contact_barrier_terms_energy(x, nodes, d, dhat, kappa, weight, eps_x):
    """Numpy twin of the energy of :func:`der.kernels.contact.barrier_terms`: pairs given by
    their nodes (M, 4), each barrier times IPC's mollifier ``2 c / eps - c^2 / eps^2`` of
    ``c = |a x b|^2`` below ``eps_x`` (``eps_x = 0``: none)."""
    p0, p1, q0, q1 = (x[nodes[:, k]] for k in range(4))
    D = segment_distances_all_pieces(p0, p1, q0, q1)
    g = D - d
    act = (g > 0) & (g < dhat)
    gs = np.where(act, g, dhat)
    b = np.where(act, -(gs - dhat) ** 2 * np.log(gs / dhat), 0.0)
    c = np.sum(np.cross(p1 - p0, q1 - q0) ** 2, axis=1)
    eps = np.where(eps_x > 0, eps_x, 1.0)
    m = np.where((eps_x > 0) & (c < eps_x), 2 * c / eps - c ** 2 / eps ** 2, 1.0)
    b = np.where(g <= 0, np.inf, m * b)
    return float(np.sum(weight * kappa * b))


def _distance_pieces(p0, p1, q0, q1, unclamped):
    """The nine candidate distances of :func:`segment_distances_all_pieces` (M, 9): four
    point-point, four point-line (p0 and p1 against q's line, q0 and q1 against p's), one
    line-line; a point-line or line-line candidate whose foot falls outside its segments is
    ``inf`` unless ``unclamped`` (its line's distance all the same)."""
    def dot(u, v):
        return np.einsum("ij,ij->i", u, v)

    cands = [np.linalg.norm(u - v, axis=1) for u in (p0, p1) for v in (q0, q1)]
    for pt, e0, e1 in ((p0, q0, q1), (p1, q0, q1), (q0, p0, p1), (q1, p0, p1)):
        u = e1 - e0
        with np.errstate(divide="ignore", invalid="ignore"):  # zero-length edges: no foot
            t = dot(pt - e0, u) / dot(u, u)
            dl = np.linalg.norm(np.cross(pt - e0, u), axis=1) / np.linalg.norm(u, axis=1)
        cands.append(np.where(unclamped | ((t > 0) & (t < 1)), dl, np.inf))
    a, b, r = p1 - p0, q1 - q0, p0 - q0
    n = np.cross(a, b)
    nn = dot(n, n)
    ok = nn > CONTACT_PARALLEL_EPS * dot(a, a) * dot(b, b)
    nns = np.where(ok, nn, 1.0)
    s = -dot(np.cross(b, n), r) / nns
    t = -dot(np.cross(a, n), r) / nns
    inside = ok & (unclamped | ((s > 0) & (s < 1) & (t > 0) & (t < 1)))
    cands.append(np.where(inside, np.abs(dot(r, n)) / np.sqrt(nns), np.inf))
    return np.stack(cands, axis=1)


def contact_barrier_continued_energy(x, nodes, d, dhat, kappa, weight, eps_x, xref):
    """Numpy twin of the energy of :func:`der.kernels.contact.barrier_terms_typed` with the
    pieces of :func:`der.kernels.contact.pair_types` at ``xref``: each pair's distance is the
    candidate that is the segment distance at ``xref`` (the smallest of the nine), taken at ``x``
    without its foot's bounds; its mollifier is the polynomial if ``|a x b|^2`` was below
    ``eps_x`` at ``xref``, else 1; a pair whose gap was not below ``dhat`` at ``xref`` is left
    out. An edge-edge piece of edges parallel at ``x`` is the segment distance there."""
    def at(y):
        return tuple(y[nodes[:, k]] for k in range(4))

    cref = _distance_pieces(*at(xref), False)
    piece = np.argmin(cref, axis=1)
    near = cref[np.arange(len(nodes)), piece] - d < dhat
    p0, p1, q0, q1 = at(x)
    D = _distance_pieces(p0, p1, q0, q1, True)[np.arange(len(nodes)), piece]
    # an edge-edge piece whose edges are parallel at x has no line-line distance there: like
    # the kernel (typed_parameters), take the segment distance
    lost = (piece == 8) & ~np.isfinite(D)
    D = np.where(lost, _distance_pieces(p0, p1, q0, q1, False).min(axis=1), D)
    g = D - d
    act = near & (g > 0) & (g < dhat)
    gs = np.where(act, g, dhat)
    b = np.where(act, -(gs - dhat) ** 2 * np.log(gs / dhat), 0.0)
    r0, r1, s0, s1 = at(xref)
    below = np.sum(np.cross(r1 - r0, s1 - s0) ** 2, axis=1) < eps_x
    c = np.sum(np.cross(p1 - p0, q1 - q0) ** 2, axis=1)
    eps = np.where(eps_x > 0, eps_x, 1.0)
    m = np.where((eps_x > 0) & below, 2 * c / eps - c ** 2 / eps ** 2, 1.0)
    b = np.where(near & (g <= 0), np.inf, m * b)
    return float(np.sum(weight * kappa * b))


# ---------------------------------------------------------------- the rest state (kernels.rest)


def rotation_matrices(w):
    """Rodrigues' formula for a stack of rotation vectors (M, 3) -> (M, 3, 3)."""
    th = np.linalg.norm(w, axis=1)
    k = w / np.where(th > 0, th, 1.0)[:, None]
    K = np.zeros((len(w), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s, c = np.sin(th)[:, None, None], np.cos(th)[:, None, None]
    return np.eye(3)[None] + s * K + (1 - c) * K @ K


def strains_of_rotations(R):
    """Discrete (kappa_1, kappa_2, twist) between a frame and the frame rotated by each ``R``
    (M, 3, 3) in its body coordinates (columns of the frames: d1, d2, t) -> three (M,)."""
    tf = R[:, :, 2]
    chi = 1.0 + tf[:, 2]
    kb = 2.0 * np.column_stack([-tf[:, 1], tf[:, 0], np.zeros(len(R))]) / chi[:, None]
    k1 = 0.5 * (kb[:, 0] + np.einsum("ij,ij->i", kb, R[:, :, 0]))
    k2 = 0.5 * (kb[:, 1] + np.einsum("ij,ij->i", kb, R[:, :, 1]))
    te = np.array([0.0, 0.0, 1.0])
    p = np.array([1.0, 0, 0])[None] - (tf[:, 0] / chi)[:, None] * (te[None] + tf)
    m = np.arctan2(np.einsum("ij,ij->i", np.cross(p, R[:, :, 0]), tf),
                   np.einsum("ij,ij->i", p, R[:, :, 0]))
    return k1, k2, m


def joint_stiffnesses(Kmat, la, lb, R, h=1e-6):
    """Stiffness (M, 3, 3) of the vertices at rigid joints (der.model.joints: the two half
    cells in series, read through the Jacobian of the discrete strains by central
    differences); ``la``, ``lb`` (M,) the edges' lengths, ``R`` (M, 3, 3) the rest rotations."""
    M = len(R)
    Ki = np.linalg.inv(Kmat)
    Keff = np.linalg.inv(0.5 * la[:, None, None] * Ki[None]
                         + 0.5 * lb[:, None, None] * R @ Ki[None] @ np.transpose(R, (0, 2, 1)))
    w = np.concatenate([h * np.eye(3), -h * np.eye(3)])           # (6, 3)
    Rp = rotation_matrices(np.tile(w, (M, 1))).reshape(M, 6, 3, 3) @ R[:, None]
    k1, k2, m = strains_of_rotations(Rp.reshape(-1, 3, 3))
    r = np.stack([k1, k2, m], axis=-1).reshape(M, 6, 3)
    J = np.transpose((r[:, :3] - r[:, 3:]) / (2 * h), (0, 2, 1))  # J[:, :, k] = dr / dw_k
    Ji = np.linalg.inv(J)
    S = np.transpose(Ji, (0, 2, 1)) @ Keff @ Ji
    return 0.5 * (S + np.transpose(S, (0, 2, 1)))


def rest_state(lbar, vlen, k1, k2, joints, joint_rot, Kmat, h=1e-6):
    """Numpy twin of :func:`der.kernels.rest.rest_state` (``joints``: the vertex of each rigid
    joint, in the order of ``joint_rot``)."""
    N = len(lbar)
    w = 0.5 * lbar[:, None] * np.column_stack([k1, k2, np.zeros(N)])
    half = rotation_matrices(w)
    R = np.roll(half, 1, axis=0) @ half  # half of edge i-1, then half of edge i
    if len(joints):
        R[joints] = np.roll(half, 1, axis=0)[joints] @ joint_rot @ half[joints]
    k1r, k2r, m = strains_of_rotations(R)
    S = np.repeat(Kmat[None], N, axis=0) / vlen[:, None, None]
    if len(joints):
        S[joints] = joint_stiffnesses(Kmat, lbar[(joints - 1) % N], lbar[joints], R[joints], h)
    return np.column_stack([k1r, k2r]), m, S


# ---------------------------------------------------------------- rigid modes (kernels.rod)
def rigid_basis(x, t):
    """Numpy twin of :func:`der.kernels.rod.rigid_basis`: the translations and the rotations
    ``dx = w x (x - c)``, ``dtheta_j = w . t_j`` about the centroid, orthonormal by the
    Cholesky factor of their Gram matrix."""
    n = x.shape[0]
    B = np.zeros((n, 4, 6))
    for a in range(3):
        B[:, a, a] = 1.0
    rx, ry, rz = (x - x.mean(0)).T
    B[:, 1, 3], B[:, 2, 3] = -rz, ry  # e_x x (x - c)
    B[:, 0, 4], B[:, 2, 4] = rz, -rx  # e_y x (x - c)
    B[:, 0, 5], B[:, 1, 5] = -ry, rx  # e_z x (x - c)
    B[:, 3, 3:] = t
    B = B.reshape(4 * n, 6)
    return B @ np.linalg.inv(np.linalg.cholesky(B.T @ B).T)
