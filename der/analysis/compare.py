"""DER against the Kirchhoff-rod BVP: mesh convergence of the same equilibrium.

The crux of a comparison is that both solvers sit on the *same* equilibrium: a type-I square at
kappa_n L/2pi = 0.5 has several (the paper's paths 1 and 2, and quarter turns of each), and a
BVP continued from the flat ring follows the symmetric path 1 while DER, relaxed from a
perturbed flat ring, ends in a stable state. So the BVP is started **from the DER shape**:
:func:`bvp_guess_from_der` maps a relaxed DER state onto the full-ring BVP unknowns (positions,
frames as quaternions, curvatures from the frames' rotation; N = 0), and Newton with mesh
adaptation converges it at a tight collocation tolerance. Newton from a guess this close lands
on the nearest equilibrium, which is DER's (checked: the shape error then falls at second order
with the mesh). Every DER run gets its own seeded BVP solution; runs whose BVP solutions differ
in energy are reported as different equilibria (``branch`` column), and the convergence order is
fitted over the runs on the finest run's equilibrium only.

Conventions. BVP problem: :func:`der.bvp.ring_full` with the scene's corners (sharp rigid
joints or rounded arcs), its factors adjusted so that every straight part has DER's length
(DER: ``L f - 2 r tan(pi/n)``; the BVP's own scene adapter scales the straight part,
``(L - 2 r tan(pi/n)) f``, the authors' convention: they differ by ``2 r tan(pi/n) (f - 1)``).
Rounded corners: ``nodes_per_corner = max(2, round(nodes_per_edge / 6))`` at every rung, so the
corner's and the edges' spacings shrink together (the test meshes 25/4, 50/8, 100/16 follow
the same ratio). ``h`` is the longest discrete edge / L.

Errors, per DER run: energy ``|U_DER - U_BVP| / U_BVP``; shape: the largest distance between
a DER node and the BVP centreline at the node's arclength, after the optimal rigid (proper,
Kabsch) alignment, over L.
"""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

BVP_TOL = 1e-6        # collocation tolerance of the reference solutions (U to ~1e-10 relative)


def corner_nodes(nodes_per_edge: int) -> int:
    """Nodes per rounded corner used with ``nodes_per_edge`` in the ladder."""
    return max(2, int(round(nodes_per_edge / 6)))


# ------------------------------------------------------------------ the BVP problem

def bvp_problem(scene):
    """Full-ring BvpProblem of ``scene`` with DER's straight lengths (see module docstring)."""
    from der.bvp import ring_full
    from der.bvp.scene import _alpha_beta

    r, c = scene.ring, scene.curvature
    n = r.sides
    if any(abs(a - math.pi / 2) > 1e-12 or abs(b - math.pi / 2) > 1e-12
           for a, b in r.slot_angles_rad):
        raise NotImplementedError("compare: der.bvp supports only 90/90 slot angles")
    alpha, beta = _alpha_beta(scene)
    f = np.asarray(r.edge_length_factors, float)
    if r.corners == "rounded":
        L_over_r = r.edge_length / r.corner_radius
        cut = 2 * math.tan(math.pi / n) / L_over_r            # 2 r tan(pi/n) / L
        factors = (f - cut) / (1 - cut)
    else:
        L_over_r, factors = 100.0, f
    p = ring_full(n, alpha, beta, L_over_r, tuple(c.signs), tuple(factors), r.corners,
                  c.in_plane)
    return p.with_(kappa=c.out_of_plane, name=f"{scene.name}: {p.name}")


def segment_bounds(problem):
    """Arclength (over L) of each segment's start and end, measured from the BVP's s = 0."""
    xi = np.array([s.xi for s in problem.segments]) / problem.L_over_r
    b = np.r_[0.0, np.cumsum(xi)]
    return b[:-1], b[1:]


# ------------------------------------------------------------------ quaternions

def quat_from_frames(d1, d2, t):
    """Unit quaternions (K, 4) of the BVP convention [e1; e2; e3] = A(q) [E1; E2; E3] for frames
    given as rows (K, 3) each (components in the BVP's global frame)."""
    from scipy.spatial.transform import Rotation

    A = np.stack([d1, d2, t], axis=1)                # (K, 3, 3), rows e1, e2, e3
    xyzw = Rotation.from_matrix(np.transpose(A, (0, 2, 1))).as_quat()
    return np.c_[xyzw[:, 3], xyzw[:, :3]]


def _qmul(a, b):
    a0, a1, a2, a3 = a.T
    b0, b1, b2, b3 = b.T
    return np.c_[a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3, a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
                 a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1, a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0]


def _conj(q):
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _continuous(q, ref=None):
    """Flip signs so that consecutive quaternions have positive dot products."""
    q = q.copy()
    prev = ref
    for i in range(len(q)):
        if prev is not None and q[i] @ prev < 0:
            q[i] = -q[i]
        prev = q[i]
    return q


# ------------------------------------------------------------------ DER -> BVP

def der_arclength(ring):
    """Arclength (over L) of each DER node from node 0, and of each edge midpoint."""
    s = np.r_[0.0, np.cumsum(ring.lbar)[:-1]]
    return s, s + ring.lbar / 2


def _start_offset(ring, problem):
    """DER arclength of the BVP's s = 0 (the midpoint of side 0's straight part)."""
    return problem.segments[0].xi / problem.L_over_r


def bvp_guess_from_der(problem, ring, model, state, nodes=None):
    """BVP layout and unknowns ``z`` interpolated from a DER state (see module docstring).

    Returns a ``SimpleNamespace(layout, z)`` usable as ``der.bvp.solve(..., guess=...)``."""
    from der.bvp.layout import make_layout
    from der.bvp.solution import default_scales

    Lr = problem.L_over_r
    d1, d2, t, _ = state.directors()
    x = state.x
    N = len(x)
    total = ring.lbar.sum()
    s_node, s_mid = der_arclength(ring)
    s0 = _start_offset(ring, problem)
    i0 = np.searchsorted(s_mid, s0)                   # edge containing the BVP origin
    ie = min(i0, N - 1)
    R = np.stack([d1[ie], d2[ie], t[ie]])             # DER -> BVP global: frame to identity
    x0 = np.interp(s0, np.r_[s_node, total], np.r_[x[:, 0], x[0, 0]]), \
        np.interp(s0, np.r_[s_node, total], np.r_[x[:, 1], x[0, 1]]), \
        np.interp(s0, np.r_[s_node, total], np.r_[x[:, 2], x[0, 2]])
    x0 = np.array(x0)
    gp = np.asarray(problem.gauge_p, float)
    P = (x - x0) @ R.T * Lr + gp                       # node positions in BVP units
    F1, F2, F3 = d1 @ R.T, d2 @ R.T, t @ R.T
    Q = quat_from_frames(F1, F2, F3)
    # BVP arclength of DER nodes and edge midpoints, unwrapped so that 0 is the BVP origin
    sb_node = (s_node - s0) % total
    sb_mid = (s_mid - s0) % total
    on = np.argsort(sb_node)
    sb_node, P = sb_node[on], P[on]
    sb_node = np.r_[sb_node, total + sb_node[0]] if sb_node[0] > 0 else np.r_[sb_node, total]
    P = np.r_[P, P[:1]] if len(P) < len(sb_node) else P
    om = np.argsort(sb_mid)
    sb_mid, Q = sb_mid[om], Q[om]
    a, b = segment_bounds(problem)
    if nodes is None:
        nodes = 8
    Ys = []
    from der.bvp.solution import initial_layout

    lay0 = initial_layout(problem, nodes)
    qprev = np.array([1.0, 0.0, 0.0, 0.0])
    for j, seg in enumerate(problem.segments):
        xs = lay0.meshes[j]
        sj = a[j] + xs * (b[j] - a[j])
        Y = np.zeros((len(xs), 13))
        for k in range(3):
            Y[:, 6 + k] = np.interp(sj, sb_node, P[:, k])
        sel = (sb_mid > a[j]) & (sb_mid < b[j])
        sm, qm = sb_mid[sel], _continuous(Q[sel], qprev)
        if len(sm) == 1:
            sm, qm = np.r_[sm - 1e-9, sm + 1e-9], np.r_[qm, qm]
        qs = np.column_stack([np.interp(sj, sm, qm[:, k]) for k in range(4)])
        qs /= np.linalg.norm(qs, axis=1)[:, None]
        # curvatures from the rotation between neighbouring edges: omega = 2 vec(conj(q) q')
        dq = np.diff(qm, axis=0) / np.diff(sm)[:, None]
        iv = np.clip(np.searchsorted(sm, sj) - 1, 0, len(sm) - 2)
        qd = dq[iv]
        w = 2 * _qmul(_conj(qs), qd)[:, 1:] / Lr      # per unit length in r units
        Y[:, 3:6] = w
        Y[:, 9:13] = qs
        Ys.append(Y)
        qprev = qm[-1]
    # gauge: exactly the identity frame and gauge position at s = 0
    Ys[0][0, 9:13] = problem.gauge_q
    Ys[0][0, 6:9] = gp
    lay = make_layout(problem, lay0.meshes, default_scales(problem))
    return SimpleNamespace(layout=lay, z=lay.join(Ys))


# ------------------------------------------------------------------ shape error

def _e3(q):
    q0, q1, q2, q3 = q.T
    return 2 * np.c_[q1 * q3 + q0 * q2, q2 * q3 - q0 * q1, q0 * q0 + q3 * q3 - 0.5]


def bvp_centreline(sol, s):
    """BVP centreline (over L) at arclengths ``s`` (over L, from the BVP's s = 0, in [0, total]):
    cubic Hermite interpolation of p with p' = e3 on each segment's mesh."""
    problem = sol.problem
    Lr = problem.L_over_r
    a, b = segment_bounds(problem)
    s = np.asarray(s, float)
    out = np.empty((len(s), 3))
    j_of = np.clip(np.searchsorted(b, s, side="left"), 0, problem.m - 1)
    for j, (x, Y) in enumerate(sol.segments()):
        sel = j_of == j
        if not np.any(sel):
            continue
        ell = b[j] - a[j]
        u = np.clip((s[sel] - a[j]) / ell, 0.0, 1.0)
        p, dp = Y[:, 6:9] / Lr, _e3(Y[:, 9:13]) * ell      # dp/dsbar over L
        i = np.clip(np.searchsorted(x, u) - 1, 0, len(x) - 2)
        h = x[i + 1] - x[i]
        tt = ((u - x[i]) / h)[:, None]
        h00, h10 = 2 * tt**3 - 3 * tt**2 + 1, tt**3 - 2 * tt**2 + tt
        h01, h11 = -2 * tt**3 + 3 * tt**2, tt**3 - tt**2
        out[sel] = (h00 * p[i] + h10 * h[:, None] * dp[i] + h01 * p[i + 1]
                    + h11 * h[:, None] * dp[i + 1])
    return out


def kabsch_distance(A, B):
    """Largest distance between rows of A and B (N, 3) after the optimal proper rigid motion of
    A onto B (least squares, Kabsch)."""
    ca, cb = A.mean(0), B.mean(0)
    H = (A - ca).T @ (B - cb)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    Rm = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return float(np.linalg.norm((A - ca) @ Rm.T + cb - B, axis=1).max())


def shape_error(sol, ring, state):
    """Largest DER node distance to the BVP centreline at the same arclength, after Kabsch, / L."""
    s_node, _ = der_arclength(ring)
    total = ring.lbar.sum()
    sb = (s_node - _start_offset(ring, sol.problem)) % total
    sb = sb * (segment_bounds(sol.problem)[1][-1] / total)      # same total length
    return kabsch_distance(state.x, bvp_centreline(sol, sb))


# ------------------------------------------------------------------ BVP -> DER

def der_state_from_bvp(sol, ring):
    """A DER state of ``ring`` on the BVP solution's centreline and frames (BVP global frame,
    lengths over L): the start that puts DER on the BVP's equilibrium."""
    from der.model.rod import RodState

    total = ring.lbar.sum()
    scale = segment_bounds(sol.problem)[1][-1] / total
    s_node, s_mid = der_arclength(ring)
    s0 = _start_offset(ring, sol.problem)
    x = bvp_centreline(sol, ((s_node - s0) % total) * scale)
    q = _bvp_quaternions(sol, ((s_mid - s0) % total) * scale)
    q0, q1, q2, q3 = q.T
    d1 = 2 * np.c_[q0 * q0 + q1 * q1 - 0.5, q1 * q2 + q0 * q3, q1 * q3 - q0 * q2]
    return RodState.from_positions(x, d1)


def _bvp_quaternions(sol, s):
    """Frame quaternions at arclengths ``s`` (over L; linear interpolation, normalised)."""
    a, b = segment_bounds(sol.problem)
    j_of = np.clip(np.searchsorted(b, s, side="left"), 0, sol.problem.m - 1)
    out = np.empty((len(s), 4))
    for j, (x, Y) in enumerate(sol.segments()):
        sel = j_of == j
        if np.any(sel):
            u = np.clip((s[sel] - a[j]) / (b[j] - a[j]), 0, 1)
            out[sel] = np.column_stack([np.interp(u, x, Y[:, 9 + k]) for k in range(4)])
    return out / np.linalg.norm(out, axis=1)[:, None]


# ------------------------------------------------------------------ errors

ZERO_ENERGY = 1e-9    # U L / GJ below this is a stress-free state: relative error undefined


def fit_order(h, err):
    """Least-squares slope of log err against log h; None with fewer than two usable points."""
    from der.output.plots import fit_order as slope

    return slope(h, err, empty=None)
