"""Re-converge a given ring shape with the full-ring BVP (the cross-check of a DER state).

    reconverge(scene, s, positions, d1, d2, units="SI") -> ReconvergeResult

The shape comes as plain arrays, in the conventions of ``der.model.ring`` (no DER import here):

- ``s`` (n,): arclength of the n nodes along the ring, from the ring's start (rigid joints:
  joint 0; rounded corners: the start of side 0's straight part), increasing, ``s[0]`` = 0; the
  ring closes after node n - 1 (its total length is the scene's ring length).
- ``positions`` (n, 3): the nodes.
- ``d1``, ``d2`` (n, 3): the material directors of edge i (node i to node i + 1, mod n): ``d1``
  the height direction (the ring normal in the flat ring), ``d2`` the width direction, the
  tangent ``d1 x d2``. The BVP's body axes (e1, e2, e3) are (d1, d2, t).
- ``units``: ``"SI"`` (metres) or ``"L"`` (the nominal edge length).

The shape is moved by a rigid motion onto the BVP's gauge (position and frame at the middle of
edge 0), sampled on a collocation mesh (frames as quaternions, curvatures from the relative
rotation of neighbouring edges, forces from the moment balance), and Newton-converged at the
scene's parameters with mesh refinement to ``tol``. Non-convergence is a result (``converged``,
``status``, ``message``), never an exception; ``shape_gap`` says how far the converged shape is
from the given one (max node distance over L), so a Newton run that left for another state is
visible.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from der.bvp.boundary import qmul_left, qmul_right, qrot
from der.bvp.layout import make_layout
from der.bvp.solution import BvpSolution, correct, default_scales, pack


@dataclass
class ReconvergeResult:
    """Outcome of :func:`reconverge`.

    converged, status, message : Newton's outcome (status 0 converged; see ``NewtonResult``;
        5 bad input shape).
    U : U L / (G J) of the converged BVP state (NaN if not converged).
    shape_gap : max distance between the converged centreline and the given one (after the
        rigid motion onto the gauge), over L (NaN if not converged).
    solution : the BvpSolution (the last iterate if not converged: do not use its U).
    """

    converged: bool
    status: int
    message: str
    U: float
    shape_gap: float
    solution: BvpSolution | None


def _quat(R):
    """Unit quaternion (w, x, y, z) of a rotation matrix (scipy's, Shepperd's method)."""
    from scipy.spatial.transform import Rotation

    x = Rotation.from_matrix(R).as_quat()
    return np.r_[x[3], x[:3]]


def _rotvec(R):
    """Rotation vector of a rotation matrix (angle below pi)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_rotvec()


def _segment_ranges(problem):
    """Arclength (r units) of each BVP segment's ends, measured from the ring's start in the
    ``der.model.ring`` convention (the BVP starts at the middle of edge 0)."""
    xi = np.array([seg.xi for seg in problem.segments])
    # the BVP's s = 0 is the middle of edge 0's straight part, xi[0] after the ring's start
    return np.concatenate(([0.0], np.cumsum(xi))) + xi[0]


def _frames(d1, d2):
    R = np.stack([d1, d2, np.cross(d1, d2)], axis=2)      # columns: body axes
    return R


def reconverge(scene, s, positions, d1, d2, units="SI", tol=None, nodes=None):
    """Newton-converge the full-ring BVP of ``scene`` from the given shape (module docstring).

    tol : collocation tolerance (default: the scene's ``bvp.tol``, else 1e-5).
    nodes : mesh nodes per unit of edge length for the start (default: the number of given
        edges per edge, at least 20).
    Returns a ReconvergeResult.
    """
    from der.bvp.scene import problem_from_scene

    problem = problem_from_scene(scene, "full")
    spec = getattr(scene, "bvp", None)
    tol = tol if tol is not None else (spec.tol if spec is not None else 1e-5)
    s = np.asarray(s, float)
    X = np.asarray(positions, float)
    D1, D2 = np.asarray(d1, float), np.asarray(d2, float)
    try:
        _check_input(s, X, D1, D2, units)
        shape = _given_shape(problem, scene.ring.edge_length, s, X, D1, D2, units)
        if nodes is None:
            nodes = max(20, round(len(s) / scene.ring.sides))     # given edges per edge
        meshes, Ys = _sample(problem, shape, nodes)
    except _BadShape as exc:
        return ReconvergeResult(False, 5, f"bad input shape: {exc}", float("nan"), float("nan"),
                                None)
    _move_to_gauge(problem, Ys)
    target = [Y[:, 6:9].copy() for Y in Ys]
    # N = 0: the forces of these rings are small (GJ/L^2), and N from the moment balance
    # needs derivatives of sampled curvatures, which are rough where a corner begins
    layout = make_layout(problem, meshes, default_scales(problem))
    z = layout.join(Ys)
    res, lay, _, _, err = correct(problem, layout, z, problem.kappa, "kappa", tol)
    sol = pack(problem, lay, res, "kappa", err)
    if not sol.success:
        return ReconvergeResult(False, res.status, res.message, float("nan"), float("nan"), sol)
    gap = 0.0
    for x0, P0, x1, Y1 in zip(meshes, target, lay.meshes, lay.split(sol.z)):
        P1 = np.column_stack([np.interp(x0, x1, Y1[:, 6 + c]) for c in range(3)])
        gap = max(gap, float(np.abs(P1 - P0).max()))
    return ReconvergeResult(True, 0, "converged", float(sol.U), gap / problem.L_over_r, sol)


class _BadShape(ValueError):
    """The given shape is not a ring of the scene (reported as status 5, not raised)."""


def _check_input(s, X, D1, D2, units):
    n = len(s)
    if X.shape != (n, 3) or D1.shape != (n, 3) or D2.shape != (n, 3) or n < 6:
        raise _BadShape(f"shapes: s {s.shape}, positions {X.shape}, d1 {D1.shape}, "
                        f"d2 {D2.shape}")
    if units not in ("SI", "L"):
        raise ValueError(f"reconverge: units must be 'SI' or 'L' (got {units!r})")
    if np.any(np.diff(s) <= 0) or s[0] != 0.0:
        raise _BadShape("s must start at 0 and increase")


@dataclass
class _Shape:
    """The given ring in r units, closed (node n is node 0), rescaled to the BVP's length.

    s_nodes, X_nodes : (n + 1,), (n + 1, 3) arclength and position of the nodes.
    s_edge, frames : (n,), (n, 3, 3) arclength of the edge midpoints, the edges' body axes.
    s_vert, kv : (n,), (n, 3) arclength of vertex i + 1 (between edges i and i + 1), its
        curvature in the body frame of the edge before.
    total : the ring's length.   ends : (m + 1,) the BVP segments' ends (``_segment_ranges``).
    """

    s_nodes: np.ndarray
    X_nodes: np.ndarray
    s_edge: np.ndarray
    frames: np.ndarray
    s_vert: np.ndarray
    kv: np.ndarray
    total: float
    ends: np.ndarray


def _given_shape(problem, edge_length, s, X, D1, D2, units):
    """The given ring as a ``_Shape`` (``_BadShape`` if its length is not the scene's)."""
    n = len(s)
    to_r = problem.L_over_r / (edge_length if units == "SI" else 1.0)   # metres (or L) -> r
    s_r, X_r = s * to_r, X * to_r
    total = float(sum(seg.xi for seg in problem.segments))
    # the given ring's closing length: the last edge runs from node n-1 back to node 0
    last = np.linalg.norm(X_r[0] - X_r[-1])
    if abs(s_r[-1] + last - total) > 0.05 * total:
        raise _BadShape(f"ring length {s_r[-1] + last:.6g} r against the scene's {total:.6g} r")
    s_r = s_r * total / (s_r[-1] + last)                       # exactly the BVP's length
    s_nodes = np.r_[s_r, total]                                # node n = node 0, closed
    s_edge = 0.5 * (s_nodes[:-1] + s_nodes[1:])
    Rm = _frames(D1, D2)
    # vertex curvature (body frame of the edge before, r units): R_i^T R_{i+1} = exp(l k)
    vlen = s_edge[(np.arange(n) + 1) % n] - s_edge + np.where(np.arange(n) == n - 1, total, 0)
    kv = np.array([_rotvec(Rm[i].T @ Rm[(i + 1) % n]) / vlen[i] for i in range(n)])
    return _Shape(s_nodes, np.vstack([X_r, X_r[:1]]), s_edge, Rm, s_nodes[1:], kv, total,
                  _segment_ranges(problem))


def _sample(problem, shape, nodes):
    """Meshes and unknowns (M_j, 13) of every BVP segment (N = 0), sampled from the shape,
    the quaternions' signs continued along the ring."""
    meshes, Ys = [], []
    q_prev = None
    for j in range(problem.m):
        x, Y = _sample_segment(problem, shape, j, nodes)
        if q_prev is not None:                                 # continue the sign across the join
            rot = problem.interfaces[j - 1].rotation
            if (qmul_right(rot) @ q_prev) @ Y[0, 9:13] < 0:
                Y[:, 9:13] = -Y[:, 9:13]
        q_prev = Y[-1, 9:13]
        meshes.append(x)
        Ys.append(Y)
    return meshes, Ys


def _sample_segment(problem, shape, j, nodes):
    """Mesh and unknowns of segment ``j``, only from the edges and vertices inside it (frames
    jump at joints): positions interpolated between the nodes, frames (as quaternions) between
    the edge midpoints, curvatures between the vertices."""
    seg, total = problem.segments[j], shape.total
    a, b = shape.ends[j], shape.ends[j + 1]
    k = max(5, math.ceil(nodes * seg.xi / problem.L_over_r) + 1)
    if seg.k0 != 0.0:
        k = max(k, 9)
    x = np.linspace(0.0, 1.0, k)
    sg = (a + seg.xi * x) % total
    # positions: periodic linear interpolation of the nodes
    P = np.column_stack([np.interp(sg, shape.s_nodes, shape.X_nodes[:, c]) for c in range(3)])
    lo, hi = a % total, b % total
    lo = 0.0 if total - lo < 1e-9 * total else lo
    eps = 1e-7 * total              # vertices on a segment's end (a joint) are left out
    inside_e = _inside(shape.s_edge, lo, hi, total, 0.0)
    inside_v = _inside(shape.s_vert % total, lo, hi, total, eps)
    if inside_e.sum() < 1:
        raise _BadShape(f"no edge inside BVP segment {j}")
    su = _unwrap(sg, lo, total)
    se = _unwrap(shape.s_edge[inside_e], lo, total)
    qe = np.array([_quat(R) for R in shape.frames[inside_e]])
    for i in range(1, len(qe)):                                # sign-continuous along the edges
        if qe[i] @ qe[i - 1] < 0:
            qe[i] = -qe[i]
    Q = np.column_stack([np.interp(su, se, qe[:, c]) for c in range(4)])
    Q /= np.linalg.norm(Q, axis=1)[:, None]
    if inside_v.sum() >= 1:
        sv = _unwrap((shape.s_vert % total)[inside_v], lo, total)
        order = np.argsort(sv)
        Kv = shape.kv[inside_v][order]
        K = np.column_stack([np.interp(su, sv[order], Kv[:, c]) for c in range(3)])
    else:
        K = np.tile([seg.k0, 0.0, 0.0], (len(x), 1))
    Y = np.zeros((len(x), 13))
    Y[:, 3:6] = K
    Y[:, 6:9] = P
    Y[:, 9:13] = Q
    return x, Y


def _move_to_gauge(problem, Ys):
    """Move the sampled unknowns (in place) by the rigid motion that puts the frame and the
    position at s = 0 on the BVP's gauge."""
    R0 = qrot(Ys[0][0, 9:13])
    G = qrot(np.asarray(problem.gauge_q, float))
    A = G @ R0.T
    p0 = Ys[0][0, 6:9].copy()
    gq = np.asarray(problem.gauge_q, float)
    qa = _quat(A)
    for Y in Ys:
        Y[:, 6:9] = (Y[:, 6:9] - p0) @ A.T + np.asarray(problem.gauge_p, float)
        Y[:, 9:13] = Y[:, 9:13] @ qmul_left(qa).T
    if Ys[0][0, 9:13] @ gq < 0:
        for Y in Ys:
            Y[:, 9:13] *= -1


def _inside(v, lo, hi, total, eps):
    """Mask of the values in the periodic interval [lo + eps, hi - eps]."""
    if hi > lo:
        return (v >= lo + eps) & (v <= hi - eps)
    return (v >= lo + eps) | (v <= hi - eps)


def _unwrap(v, lo, total):
    """Periodic values as a continuous coordinate starting at ``lo``."""
    return np.where(v < lo - 1e-9 * total, v + total, v)

