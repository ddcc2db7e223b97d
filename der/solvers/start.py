"""Starting states: the flat assembled ring, and the same with a seeded symmetry-breaking push.

The perturbation is smooth and reproducible: node heights ``z`` (out of the ring's plane) and
in-plane offsets are sums of the first four Fourier modes of the rest arclength around the
ring, with coefficients drawn from ``numpy.random.default_rng(seed)`` and scaled so that the
largest displacement is ``amplitude`` (in units of L). In arclength, not node index, so that a
rounded corner's short edges get the same smooth push as the straight parts (in node index
their slope was l_edge / l_corner times steeper: a rough start at the corners). A flat ring
is symmetric; without such a push a minimiser stays in the symmetric subspace and may
converge to a symmetric saddle.
"""
from __future__ import annotations

import numpy as np

from der.model.rod import RodState


def flat_state(ring) -> RodState:
    return RodState.from_positions(ring.x0, ring.d1_0)


def perturbation(n_nodes, seed=0, amplitude=1e-3, modes=4, lengths=None) -> np.ndarray:
    """The seeded smooth perturbation as a dof increment (4N,); ``lengths`` (N,), the rest
    edge lengths (edge i from node i to i + 1), set the modes' phase by arclength (equal
    lengths if None)."""
    rng = np.random.default_rng(seed)
    if lengths is None:
        ph = 2 * np.pi * np.arange(n_nodes) / n_nodes
    else:
        ph = 2 * np.pi * np.concatenate([[0.0], np.cumsum(lengths)[:-1]]) / np.sum(lengths)
    dx = np.zeros((n_nodes, 3))
    kph = np.arange(1, modes + 1)[:, None] * ph[None, :]
    cos, sin = np.cos(kph), np.sin(kph)
    ab = rng.standard_normal((3, modes, 2))  # the draws in the order of the loops below
    for i, (axis, weight) in enumerate(((2, 1.0), (0, 0.1), (1, 0.1))):
        for k in range(1, modes + 1):
            a, b = ab[i, k - 1]
            dx[:, axis] += weight * (a * cos[k - 1] + b * sin[k - 1]) / k
    dx *= amplitude / np.abs(dx).max()
    dq = np.zeros((n_nodes, 4))
    dq[:, :3] = dx
    return dq.ravel()


def perturbed_state(ring, seed=0, amplitude=1e-3) -> RodState:
    return flat_state(ring).moved(perturbation(ring.n_nodes, seed, amplitude,
                                               lengths=ring.lbar))


def _node_tangents(state, joints, junctions=None):
    """Left and right unit tangents (N, 3) at each node: the bisector of the two edges at a
    smooth vertex; at a rigid joint (where the curve has a kink) each side's end tangent, the
    bisector at the edge's far node reflected in the edge (exact on a circular arc: the edge's
    own direction, the chord, is off by half its turning angle: on square-I at 12 nodes per
    edge that put an error of 0.1 into the prolonged joints' integrated curvature). At a
    ``junction`` (a smooth vertex where the curvature jumps: a rounded corner's arc meeting a
    straight part) both tangents are the mean of those two end tangents: the bisector splits
    the vertex's turn evenly between a corner edge and a straight one, whereas nearly all of it
    belongs to the corner's side (on the rounded square at 12/2 nodes the bisector was off by
    11 degrees there, and the prolonged state's energy was 609 against 5.3 at equilibrium)."""
    _, _, t, _ = state.directors()
    tl, tr = np.roll(t, 1, axis=0), t.copy()
    b = tl + tr
    b /= np.linalg.norm(b, axis=1)[:, None]
    n = len(t)
    smooth = np.ones(n, bool)
    smooth[joints] = False
    not_joint = smooth.copy()
    junctions = np.asarray([] if junctions is None else junctions, dtype=int)
    smooth[junctions] = False  # (an int array: an empty tuple would index every element)
    j = np.flatnonzero(~smooth)
    after, before = (j + 1) % n, (j - 1) % n  # far nodes of edge j and of edge j - 1
    for side, far, edge in ((tr, after, j), (tl, before, before)):
        ok = smooth[far]  # the far node is smooth (else keep the chord)
        te, bf = t[edge[ok]], b[far[ok]]
        side[j[ok]] = 2 * np.einsum("ij,ij->i", bf, te)[:, None] * te - bf
    tl[smooth] = b[smooth]
    tr[smooth] = b[smooth]
    jn = np.asarray(junctions, dtype=int)
    jn = jn[not_joint[jn]] if len(jn) else jn
    if len(jn):
        m = tl[jn] + tr[jn]
        m /= np.linalg.norm(m, axis=1)[:, None]
        tl[jn] = m
        tr[jn] = m
    return tl, tr


def junctions(ring):
    """The smooth vertices where the ring's edge label changes (a rounded corner's arc meeting
    a side's straight part; none with rigid joints, whose label changes only at the joints)."""
    lab = ring.edge_label
    change = lab != np.roll(lab, 1)
    change[ring.joints] = False
    return np.flatnonzero(change)


def _with_rest_lengths(x, lbar):
    """Node positions whose edges keep the directions of ``x``'s but have the rest lengths,
    the loop closed by the least-squares normal correction of ``RodState.retracted``."""
    e = np.roll(x, -1, axis=0) - x
    t = e / np.linalg.norm(e, axis=1)[:, None]
    en = lbar[:, None] * t
    P = np.eye(3)[None] - t[:, :, None] * t[:, None, :]
    lam = np.linalg.solve(P.sum(0), en.sum(0))
    en -= P @ lam
    out = np.empty_like(x)
    out[0] = x[0]
    out[1:] = x[0] + np.cumsum(en[:-1], axis=0)
    return out


def prolong(coarse_ring, coarse_state, ring) -> RodState:
    """A state of ``ring`` interpolated from ``coarse_state`` of ``coarse_ring``, the same ring
    on a coarser mesh: node positions by cubic Hermite interpolation in rest arclength on each
    coarse edge (tangents one-sided at rigid joints, and at rounded corners' ends the mean of
    the one-sided ones: :func:`_node_tangents`), material director d1 interpolated
    linearly between coarse edge midpoints (never across a joint), reference twists taken on
    the branch nearest the rest twist."""
    c = _Coarse(coarse_ring, coarse_state)
    sf = np.concatenate([[0.0], np.cumsum(ring.lbar)[:-1]])
    sf *= c.length / (sf[-1] + ring.lbar[-1])
    x = _with_rest_lengths(c.positions(sf), ring.lbar)
    d1 = c.director(sf + 0.5 * ring.lbar * c.length / (sf[-1] + ring.lbar[-1]))
    return RodState.from_positions(x, d1, mref_guess=ring.mbar.copy())


class _Coarse:
    """A coarse state read as a curve of its ring's rest arclength: positions by cubic Hermite
    interpolation on each coarse edge, the material director d1 linear between coarse edge
    midpoints and, between a joint and the nearest midpoint, extrapolated from that side."""

    def __init__(self, ring, state):
        self.ring, self.state = ring, state
        self.sc = np.concatenate([[0.0], np.cumsum(ring.lbar)])  # node arclength, closed
        self.length = self.sc[-1]
        self.tl, self.tr = _node_tangents(state, ring.joints, junctions(ring))
        self.d1 = state.directors()[0]
        self.joint = np.zeros(state.n, bool)
        self.joint[ring.joints] = True

    def positions(self, s):
        """(len(s), 3) positions at arclengths ``s`` in [0, length)."""
        xc, sc, nc = self.state.x, self.sc, self.state.n
        j = np.clip(np.searchsorted(sc, s, side="right") - 1, 0, nc - 1)
        u = ((s - sc[j]) / self.ring.lbar[j])[:, None]
        jn = (j + 1) % nc
        chord = np.linalg.norm(xc[jn] - xc[j], axis=1)[:, None]
        h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
        h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
        return h00 * xc[j] + h10 * chord * self.tr[j] + h01 * xc[jn] + h11 * chord * self.tl[jn]

    def director(self, mf):
        """(len(mf), 3) d1 at arclengths ``mf`` (not unit, not normal to any tangent)."""
        sc, nc, d1c, period = self.sc, self.state.n, self.d1, self.length
        mc = 0.5 * (sc[:-1] + sc[1:])
        k = np.searchsorted(mc, mf) - 1  # coarse midpoints k and k + 1 bracket the fine one
        a, b = k % nc, (k + 1) % nc
        w = ((mf - mc[a]) % period) / ((mc[b] - mc[a]) % period)
        d1 = (1 - w)[:, None] * d1c[a] + w[:, None] * d1c[b]
        across = self.joint[b]  # a joint at node b separates coarse edges a and b: extrapolate
        after = ((mf - sc[b]) % period) < 0.5 * period  # on the fine edge's side
        i = np.flatnonzero(across)
        d1[i] = _extrapolated(d1c, mc, mf[i], a[i], b[i], after[i], self.joint, period)
        return d1


def prolong_rounded(coarse_ring, coarse_state, ring) -> RodState:
    """A state of the rounded-corner ``ring`` from ``coarse_state`` of ``coarse_ring``, the same
    polygon with rigid joints on a coarser mesh. The straight parts sample the coarse sides by
    rest arclength (:class:`_Coarse`; each starts and ends the corner's tangent length
    ``r tan(pi / n)`` from its joints). Each corner arc keeps its flat-state shape, turned
    rigidly by the joint's rotation (:func:`_joint_rotation`), chained edge by edge from the
    straight part's end before it, the gap to the straight part's start after it spread along
    the arc in proportion to arclength; its directors are the flat ones turned likewise."""
    c = _Coarse(coarse_ring, coarse_state)
    n, M = ring.sides, ring.edges_per_side
    Mc = (ring.n_nodes - n * M) // n  # edges per corner
    side = c.sc[coarse_ring.side_start]  # the coarse joints' rest arclengths
    straight = np.array([ring.lbar[i:i + M].sum() for i in ring.side_start])
    a = 0.5 * (np.diff(np.append(side, c.length)) - straight)  # the corners' tangent lengths
    s = (side + a)[:, None] + np.arange(M + 1)[None, :] * (straight / M)[:, None]
    xs = c.positions(s.ravel() % c.length).reshape(n, M + 1, 3)
    ds = c.director((0.5 * (s[:, :-1] + s[:, 1:])).ravel()).reshape(n, M, 3)
    t0 = np.roll(ring.x0, -1, axis=0) - ring.x0
    t0 /= np.linalg.norm(t0, axis=1)[:, None]
    x, d1 = np.empty((ring.n_nodes, 3)), np.empty((ring.n_nodes, 3))
    for k in range(n):
        i0, kn = ring.side_start[k], (k + 1) % n
        x[i0:i0 + M + 1], d1[i0:i0 + M] = xs[k], ds[k]
        arc = np.arange(i0 + M, i0 + M + Mc)  # the corner's edges (at joint kn)
        R = _joint_rotation(c, coarse_ring.side_start[kn], side[kn],
                            (arc[0] - 1, ring.side_start[kn]), ring, t0)
        chain = xs[k, M] + np.vstack([np.zeros(3), np.cumsum(
            ring.lbar[arc][:, None] * (t0[arc] @ R.T), axis=0)])
        w = np.concatenate([[0.0], np.cumsum(ring.lbar[arc])]) / ring.lbar[arc].sum()
        x[arc] = (chain + w[:, None] * (xs[kn, 0] - chain[-1]))[:-1]
        d1[arc] = ring.d1_0[arc] @ R.T
    x = _with_rest_lengths(x, ring.lbar)
    return RodState.from_positions(x, d1, mref_guess=ring.mbar.copy())


def _joint_rotation(c, J, sj, edges, ring, t0):
    """The rotation from the flat ring's frame to the coarse state's at coarse joint node ``J``
    (rest arclength ``sj``): halfway between the incoming side's end frame and the outgoing
    side's, each the end tangent of :func:`_node_tangents` with d1 extrapolated to the joint
    (:class:`_Coarse`) made normal to it. ``edges``: the fine ring's straight edges beside the
    corner (their flat frames are the flat frames at the joint). Halfway, because the rigid
    joint's residual turn (0.026 rad in plane on square-I at 12 nodes per edge) belongs to the
    sides beside it, not to the stiff arc: spread along the arc, it put 2.5 of the prolonged
    state's excess energy of 3 into the corners."""
    from der.kernels.reference import rotation_matrices

    eps = 1e-9 * c.length
    frames = []
    for T, s, e in ((c.tl[J], sj - eps, edges[0]), (c.tr[J], sj + eps, edges[1])):
        d = c.director(np.array([s % c.length]))[0]
        d = d - (d @ T) * T
        d /= np.linalg.norm(d)
        F = np.column_stack([d, np.cross(T, d), T])
        F0 = np.column_stack([ring.d1_0[e], np.cross(t0[e], ring.d1_0[e]), t0[e]])
        frames.append(F @ F0.T)
    Rin, Rout = frames
    v, th = _rotation_angle(Rin.T @ Rout)
    sn = np.linalg.norm(v)
    w = v * (th / sn if sn > 1e-300 else 1.0)
    return Rin @ rotation_matrices(0.5 * w[None, :])[0]


def _rotation_angle(D):
    """(v, angle) of the rotation matrix ``D``: v the axial vector of its skew part
    (sin(angle) times the unit axis) and the angle in [0, pi]."""
    v = 0.5 * np.array([D[2, 1] - D[1, 2], D[0, 2] - D[2, 0], D[1, 0] - D[0, 1]])
    return v, float(np.arctan2(np.linalg.norm(v), 0.5 * (np.trace(D) - 1.0)))


def _extrapolated(d1c, mc, mf, a, b, after, joint, period):
    """d1 at fine edge midpoints ``mf`` between the coarse midpoint of edge ``a`` and a joint
    (``after`` False) or between the joint and coarse edge ``b``'s midpoint (True): linear in
    arclength from that coarse edge and its neighbour away from the joint, so the coarse
    edges' twist carries on to the joint (a constant d1 there put the twist of half a coarse
    edge, 0.12 rad on square-I, into the joint's vertex). Constant where the neighbour is
    beyond another joint (a side of one coarse edge)."""
    nc = len(d1c)
    near = np.where(after, b, a)
    far = np.where(after, (b + 1) % nc, (a - 1) % nc)
    # the far edge shares a node with the near one: after, node far; before, node near
    shared = np.where(after, far, near)
    ok = ~joint[shared]
    w = ((mf - mc[near] + 0.5 * period) % period - 0.5 * period) / (
        (mc[near] - mc[far] + 0.5 * period) % period - 0.5 * period)
    w = np.where(ok, w, 0.0)
    return d1c[near] + w[:, None] * (d1c[near] - d1c[far])


def natural_state(ring, out_of_plane, in_plane):
    """The ring's stress-free chain: every edge at its rest length, every vertex at its rest
    rotation (natural curvature and twist, and the joints' rotations), chained from edge 0 of
    the flat ring; and how far it is from closing. Where the chain closes (``gap`` ~ 0) it is
    a state of exactly zero energy, and the only one up to rigid motions: the rest rotations
    and lengths fix the chain. Where it does not, the position gap is spread linearly over the
    nodes, which makes a start near the ring's least-strained shapes.

    Returns (RodState, gap): ``gap`` the larger of the position gap (/ L) and the angle (rad)
    between edge 0's frame and the chain's return to it."""
    from der.kernels.reference import rotation_matrices

    geo = ring.geometry
    n = ring.n_nodes
    k1, k2 = geo.curvatures(out_of_plane, in_plane)
    half = rotation_matrices(0.5 * geo.lbar[:, None] * np.column_stack([k1, k2, np.zeros(n)]))
    R = np.roll(half, 1, axis=0) @ half  # vertex i: half of edge i - 1, then half of edge i
    if len(geo.joints):
        R[geo.joints] = np.roll(half, 1, axis=0)[geo.joints] @ geo.joint_rot @ half[geo.joints]
    d1 = ring.d1_0[0]
    e0 = ring.x0[1] - ring.x0[0]
    t0 = e0 / np.linalg.norm(e0)
    F = np.empty((n + 1, 3, 3))
    F[0] = np.column_stack([d1, np.cross(t0, d1), t0])
    for j in range(1, n + 1):
        F[j] = F[j - 1] @ R[j % n]
    x = ring.x0[0] + np.vstack([np.zeros(3), np.cumsum(geo.lbar[:, None] * F[:n, :, 2], axis=0)])
    gap_x = x[n] - x[0]
    turn = _rotation_angle(F[0].T @ F[n])[1]
    gap = max(float(np.linalg.norm(gap_x)), turn)
    x = x[:n] - np.arange(n)[:, None] / n * gap_x
    return RodState.from_positions(x, F[:n, :, 0], mref_guess=ring.mbar.copy()), gap

