"""When two equilibria of a ring are the same: the identity rule of the state atlas.

- **state**: the same labelled centreline up to a proper rigid motion (Kabsch, no relabelling of
  the nodes) and the same stacking (:func:`stacking`) wherever the ring lies on or across itself;
- **configuration**: the same centreline up to a rigid motion and a relabelling that maps the
  design onto itself (:func:`design_symmetries`: the rotations and reflections of the polygon,
  with or without the flip of its plane, that leave the energy of the ring unchanged: the
  curvature pattern, slot angles, edge lengths and corners are all tested at once).

Distances are RMS node distances over L after the optimal proper rigid motion.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SAME_SHAPE = 1e-4   # RMS node distance / L below which two converged states are one shape
FLIP = np.diag([1.0, 1.0, -1.0])


def kabsch(A, B):
    """(R, ca, cb, rms): the proper rotation R with ``(A - ca) R^T + cb`` closest to ``B`` in
    least squares, and the RMS node distance left."""
    ca, cb = A.mean(0), B.mean(0)
    H = (A - ca).T @ (B - cb)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    r = (A - ca) @ R.T + cb - B
    return R, ca, cb, float(np.sqrt((r * r).sum(1).mean()))


def shape_distance(xa, xb) -> float:
    """RMS node distance between two labelled centrelines after the best proper rigid motion."""
    return kabsch(xa, xb)[3]


@dataclass(frozen=True)
class DesignSymmetry:
    """A relabelling that maps the design onto itself: node ``i`` goes to ``nodes[i]``, the
    point ``x`` to ``g x`` (``g`` orthogonal; ``det g = -1``: a reflection)."""

    nodes: np.ndarray        # (N,) image of each node
    g: np.ndarray            # (3, 3)
    reverses: bool           # the traversal direction is reversed
    sides: tuple             # image of each side k (its middle)
    corners: tuple           # image of each corner k (joint k, between side k-1 and side k)

    @property
    def improper(self) -> bool:
        return bool(np.linalg.det(self.g) < 0)

    def image(self, x):
        """Positions (N, 3) of the image of the labelled centreline ``x``."""
        y = np.empty_like(x)
        y[self.nodes] = x @ self.g.T
        return y


def _edge_map(sym_nodes, reverses, n):
    e = np.arange(n)
    return (sym_nodes[(e + 1) % n] if reverses else sym_nodes[e]) % n


def _planar(x0, y0):
    """The orthogonal 2 x 2 map A with A x0 = y0 (in the plane), or None."""
    a, b = x0[:, :2], y0[:, :2]
    M, *_ = np.linalg.lstsq(a, b, rcond=None)
    A = M.T
    if np.abs(A @ A.T - np.eye(2)).max() > 1e-8 or np.abs(a @ A.T - b).max() > 1e-9:
        return None
    return A


def _generic_states(ring, count=2, amplitude=0.05):
    """Generic states of the ring (large seeded smooth perturbations of the flat ring)."""
    from der.model.rod import RodState

    out = []
    ph = 2 * np.pi * np.arange(ring.n_nodes) / ring.n_nodes
    for seed in range(101, 101 + count):
        rng = np.random.default_rng(seed)
        dx = np.zeros((ring.n_nodes, 3))
        for axis in range(3):
            for k in range(1, 5):
                a, b = rng.standard_normal(2)
                dx[:, axis] += (a * np.cos(k * ph) + b * np.sin(k * ph)) / k
        dx *= amplitude / np.abs(dx).max()
        out.append(RodState.from_positions(ring.x0 + dx, ring.d1_0,
                                           mref_guess=ring.mbar.copy()))
    return out


def _maps_energy(model, states, nodes, g, reverses, rtol=1e-9):
    """Whether the energy of every state equals that of its image (either sign of d1)."""
    from der.model.rod import RodState

    n = len(nodes)
    em = _edge_map(nodes, reverses, n)
    for s in states:
        E = model.energy(s)
        d1 = s.directors()[0]
        ok = False
        for sign in (1.0, -1.0):
            y = np.empty_like(s.x)
            y[nodes] = s.x @ g.T
            dy = np.empty_like(d1)
            dy[em] = sign * d1 @ g.T
            img = RodState.from_positions(y, dy, mref_guess=model.mbar.copy())
            if abs(model.energy(img) - E) <= rtol * max(abs(E), 1e-12):
                ok = True
                break
        if not ok:
            return False
    return True


def image_state(model, state, sym):
    """The image of the RodState ``state`` under the design symmetry ``sym``: positions moved
    and relabelled, the material director d1 carried along with the sign that keeps the
    energy (an equilibrium's image is an equilibrium of the same energy and stability)."""
    from der.model.rod import RodState

    em = _edge_map(sym.nodes, sym.reverses, len(sym.nodes))
    y = sym.image(state.x)
    d1 = state.directors()[0]
    E = model.energy(state)
    best = None
    for sign in (1.0, -1.0):
        dy = np.empty_like(d1)
        dy[em] = sign * d1 @ sym.g.T
        img = RodState.from_positions(y, dy, mref_guess=model.mbar.copy())
        gap = abs(model.energy(img) - E)
        if best is None or gap < best[0]:
            best = (gap, img)
    return best[1]


def _site_maps(ring, nodes, reverses):
    """Images of the sides (by their middle) and corners (by their first node) of the ring."""
    N, n = ring.n_nodes, ring.sides
    label = ring.edge_label
    em = _edge_map(nodes, reverses, N)
    sides, corners = [], []
    for k in range(n):
        side_edges = np.nonzero(label == k)[0]
        sides.append(int(label[em[side_edges[len(side_edges) // 2]]]))
        # corner k: the vertex between side k-1 and side k (rigid) or the arc labelled n + k
        if len(ring.joints):
            v = int(nodes[ring.joints[k]])
            corners.append(int(np.nonzero(ring.joints == v)[0][0]))
        else:
            ce = np.nonzero(label == n + k)[0]
            corners.append(int(label[em[ce[len(ce) // 2]]]) - n)
    return tuple(sides), tuple(corners)


def design_symmetries(ring, model) -> list[DesignSymmetry]:
    """Every relabelling of the mesh that maps the flat ring onto itself by a rotation or
    reflection of its plane, combined with or without the flip of the plane, and leaves the
    energy of generic (non-equilibrium) states unchanged: the design's symmetry group, the
    identity first."""
    N = ring.n_nodes
    x0 = ring.x0 - ring.x0.mean(0)
    states = _generic_states(ring)
    out = []
    i = np.arange(N)
    for reverses in (False, True):
        for c in range(N):
            nodes = (c - i) % N if reverses else (i + c) % N
            A = _planar(x0, x0[nodes])  # g x0[i] = x0[nodes[i]]
            if A is None:
                continue
            for f in (1.0, -1.0):
                g = np.eye(3)
                g[:2, :2], g[2, 2] = A, f
                if _maps_energy(model, states, nodes, g, reverses):
                    sides, corners = _site_maps(ring, nodes, reverses)
                    out.append(DesignSymmetry(nodes, g, reverses, sides, corners))
    out.sort(key=lambda s: (s.reverses, s.improper, int(s.nodes[0])))
    return out


def configuration_distance(xa, xb, symmetries) -> tuple[float, int]:
    """(distance, k): the smallest RMS distance between ``xb`` and an image of ``xa`` under the
    design symmetry ``symmetries[k]`` (proper rigid motions on top)."""
    best = (np.inf, -1)
    for k, s in enumerate(symmetries):
        d = shape_distance(s.image(xa), xb)
        if d < best[0]:
            best = (d, k)
    return best


# ------------------------------------------------------------------------------ stacking

def ring_frame(x):
    """A frame intrinsic to the labelled centreline: origin its centroid, normal its axis of
    largest inertia, oriented so that the ring turns counter-clockwise in label order seen
    from above (its projected signed area positive)."""
    c = x.mean(0)
    y = x - c
    w, V = np.linalg.eigh(y.T @ y)
    n = V[:, 0]  # the direction of least spread
    e1 = V[:, 2]
    e2 = np.cross(n, e1)
    p = np.column_stack([y @ e1, y @ e2])
    area = 0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])
    if area < 0:
        n, e2 = -n, -e2
    return c, np.column_stack([e1, e2, n])


def _crossings(x, skip):
    """Pairs of edges (i, j), ``i < j`` in that order, whose projections on the frame's plane
    cross, with the parameter of the crossing on each and their height difference (edge i
    minus edge j); edges fewer than ``skip`` apart along the ring (either way) are not
    compared."""
    N = len(x)
    a, b = x, np.roll(x, -1, axis=0)
    i, j = np.nonzero(np.triu(np.ones((N, N), bool), skip))
    keep = (N - j + i) >= skip  # not neighbours across the wrap
    i, j = i[keep], j[keep]
    p, r = a[i, :2], b[i, :2] - a[i, :2]
    q, s = a[j, :2], b[j, :2] - a[j, :2]
    den = r[:, 0] * s[:, 1] - r[:, 1] * s[:, 0]
    ok = np.abs(den) > 1e-14
    qp = q - p
    t = np.where(ok, (qp[:, 0] * s[:, 1] - qp[:, 1] * s[:, 0]) / np.where(ok, den, 1), -1)
    u = np.where(ok, (qp[:, 0] * r[:, 1] - qp[:, 1] * r[:, 0]) / np.where(ok, den, 1), -1)
    hit = ok & (t >= 0) & (t < 1) & (u >= 0) & (u < 1)
    i, j, t, u = i[hit], j[hit], t[hit], u[hit]
    zi = a[i, 2] + t * (b[i, 2] - a[i, 2])
    zj = a[j, 2] + u * (b[j, 2] - a[j, 2])
    return [(int(ii), int(jj), float(d)) for ii, jj, d in zip(i, j, zi - zj)]


def stacking(ring, x, thickness, frame=None) -> str:
    """The stacking signature of the labelled centreline ``x`` (/ L): for every pair of parts
    (sides or corners) of the ring whose projections cross in the plane of the state's own
    frame (:func:`ring_frame`, or ``frame`` = (origin, axes) to read it in another state's frame),
    which lies on top, e.g. ``"0>2 1>3"`` (part 0 above part 2 wherever they cross); ``=``
    where they cross closer than ``thickness`` (/ L: on each other, order undetermined by the
    model, which has no contact), ``~`` where the order differs from crossing to crossing.
    Parts are side indices, corners ``c0``, ``c1``, ...; the empty string: no crossings."""
    c, E = ring_frame(x) if frame is None else frame
    y = (x - c) @ E
    n = ring.sides
    labels = [str(k) if k < n else f"c{k - n}" for k in ring.edge_label]
    skip = max(2, ring.edges_per_side // 5)
    pairs: dict = {}
    for i, j, dz in _crossings(y, skip):
        a, b = labels[i], labels[j]
        if a == b:
            key, sgn = (a, a), 1.0
        else:
            key, sgn = (a, b) if ring.edge_label[i] < ring.edge_label[j] else (b, a), 1.0
            if key[0] != a:
                sgn = -1.0
        sym = "=" if abs(dz) < thickness else (">" if sgn * dz > 0 else "<")
        prev = pairs.get(key)
        pairs[key] = sym if prev in (None, sym) else "~"
    return " ".join(f"{a}{s}{b}" for (a, b), s in sorted(pairs.items()))


def definite_order(signature: str) -> dict:
    """The pairs of a stacking signature whose order is definite (``>`` or ``<``)."""
    out = {}
    for item in signature.split():
        for sym in "><":
            if sym in item:
                a, b = item.split(sym)
                out[(a, b)] = sym
    return out


def same_state(xa, xb, ring, thickness, tol=SAME_SHAPE) -> bool:
    """The identity rule's ``state``: congruent by a proper rigid motion without relabelling,
    and stacked the same way wherever the order is definite in both, read in one frame
    (``xa``'s, ``xb`` moved onto it). Where parts lie on each other (closer than
    ``thickness``: ``=``, or ``~``) the model, which has no contact, does not tell the order,
    and crossings of parts that coincide are found or missed by round-off: those pairs are not
    compared."""
    R, ca, cb, rms = kabsch(xb, xa)
    if rms > tol:
        return False
    frame = ring_frame(xa)
    xb_on_a = (xb - ca) @ R.T + cb
    oa = definite_order(stacking(ring, xa, thickness, frame))
    ob = definite_order(stacking(ring, xb_on_a, thickness, frame))
    return all(ob[k] == v for k, v in oa.items() if k in ob)
