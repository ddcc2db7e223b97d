"""Multi-segment rod problems as plain frozen dataclasses, and builders for the paper's rings.

A problem is a chain of segments (straight edges, rounded corners) joined by interfaces (smooth,
or a sharp rigid joint that rotates the frame by a fixed quaternion), closed either by the
paper's symmetry conditions (``model="quarter"``) or by closure of position and frame with the
rigid-body gauge fixed at ``s = 0`` (``model="full"``). Everything is dimensionless with the
corner radius ``r`` (or, for sharp joints, the reference length ``L / L_over_r``).

The continuation parameter ``kappa`` is ``kappa_n L / 2 pi`` with ``L`` the nominal edge length;
a segment's out-of-plane natural curvature is ``kn r = kappa (cn_a + (cn_b - cn_a) sbar)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

IDENTITY_Q = (1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Segment:
    """One segment of the chain.

    xi : length over r.   k0 : in-plane natural curvature times r (1 on a rounded corner).
    cn_a, cn_b : out-of-plane natural curvature times r per unit kappa, at sbar = 0 and 1.
    kind : "edge", "half-edge", "corner" or "half-corner" (bookkeeping only).
    edge : index of the ring edge (or of the corner's joint) the segment belongs to.
    """

    xi: float
    k0: float = 0.0
    cn_a: float = 0.0
    cn_b: float = 0.0
    kind: str = "edge"
    edge: int = 0


@dataclass(frozen=True)
class Interface:
    """Join between segment j and j + 1.

    rotation : unit quaternion of the frame jump in the body frame of segment j's end
        (``q_right = q_left * rotation``); identity for a smooth interface. N and M are
        continuous in the global frame; k1, k2 jump so that M is continuous.
    load : None, or the flat ring's frame just right of the interface relative to the gauge
        frame, a unit quaternion D: a bending load point (full ring, ``load="bend"``). There
        the section is turned by -Theta about its tangent, as is the gauge section at s = 0;
        with the whole ring turned so that the gauge frame stays put, the frame right of the
        interface is ``q = r(Theta) D r(-Theta)`` (r the rotation about e3) and M may jump.
    """

    rotation: tuple = IDENTITY_Q
    load: tuple | None = None

    @property
    def smooth(self) -> bool:
        return tuple(self.rotation) == IDENTITY_Q


@dataclass(frozen=True)
class BvpProblem:
    """A multi-segment Kirchhoff rod boundary-value problem.

    segments : tuple of Segment (m).   interfaces : tuple of Interface (m - 1).
    model : "quarter" (paper's symmetry-reduced quarter ring, ends on symmetry planes) or
        "full" (closed ring, gauge p(0) = gauge_p, q(0) = gauge_q, closure at s = L).
    load : "free" or "bend" (quarter model: end section rotated by ``theta``; full ring: the
        gauge section at s = 0 and the interface with ``load`` set are the two load points).
    alpha, beta : E I1 / G J and E I2 / G J.
    L_over_r : nominal edge length over r (energies are reported as U L / G J).
    eta : copies of the model in the whole ring (4 for a quarter, 1 for the full ring).
    kappa, theta : values used for the parameter that is not being continued.
    closure : full ring: the frame jump from s = L to s = 0 (``q(0) ~ q(L) * closure``; a rigid
        joint when the ring starts just after one).
    """

    segments: tuple
    interfaces: tuple
    model: str
    alpha: float
    beta: float
    L_over_r: float
    eta: float
    load: str = "free"
    kappa: float = 0.0
    theta: float = 0.0
    gauge_p: tuple = (0.0, 0.0, 0.0)
    gauge_q: tuple = IDENTITY_Q
    name: str = ""
    closure: tuple = IDENTITY_Q

    def __post_init__(self):
        if self.model not in ("quarter", "full"):
            raise ValueError(f"BvpProblem.model: expected 'quarter' or 'full', got {self.model!r}")
        if self.load not in ("free", "bend"):
            raise ValueError(f"BvpProblem.load: expected 'free' or 'bend', got {self.load!r}")
        loads = sum(i.load is not None for i in self.interfaces)
        if loads and (self.model != "full" or loads != 1):
            raise ValueError("BvpProblem: a load interface needs the full ring, and only one")
        if self.load == "bend" and self.model == "full" and loads != 1:
            raise ValueError("BvpProblem.load='bend' on the full ring needs one load interface")
        if len(self.interfaces) != len(self.segments) - 1:
            raise ValueError(f"BvpProblem: {len(self.segments)} segments need "
                             f"{len(self.segments) - 1} interfaces, got {len(self.interfaces)}")
        if not (self.alpha > 0 and self.beta > 0):
            raise ValueError(f"BvpProblem: alpha, beta must be > 0 (got {self.alpha}, {self.beta})")
        for j, s in enumerate(self.segments):
            if not s.xi > 0:
                raise ValueError(f"BvpProblem.segments[{j}].xi must be > 0 (got {s.xi})")

    @property
    def m(self) -> int:
        return len(self.segments)

    def with_(self, **kw) -> "BvpProblem":
        """A copy with fields replaced (``load``, ``kappa``, ``theta`` ...)."""
        return replace(self, **kw)


def _rot_e1(phi):
    return (math.cos(phi / 2), math.sin(phi / 2), 0.0, 0.0)


def _kn_unit(L_over_r):
    """kn r per unit of kappa_n L / 2 pi."""
    return 2 * math.pi / L_over_r


def _check_signs(signs, n):
    signs = tuple(int(s) for s in signs)
    if len(signs) != n or any(s not in (-1, 0, 1) for s in signs):
        raise ValueError(f"signs: need {n} entries of +-1, got {signs!r}")
    return signs


def square_quarter(alpha, beta, L_over_r=100.0, imperfection=1.0, signs=(1, 1), load="free"):
    """The paper's quarter model of a square ring with rounded corners.

    Segments: half of the bottom edge, a quarter-circle corner, half of a side edge. ``signs`` are
    the natural-curvature signs of the bottom and side edge ((1, 1) type I, (1, -1) type II, the
    corner's kn ramping linearly between them). ``imperfection`` is the ratio of the first to the
    second straight half-edge (1.001 selects the paper's path 2).
    """
    sb, ss = _check_signs(signs, 2)
    if not imperfection > 0:
        raise ValueError(f"square_quarter: imperfection must be > 0 (got {imperfection})")
    c = _kn_unit(L_over_r)
    half = L_over_r / 2 - 1.0
    segs = (Segment(half * imperfection, 0.0, sb * c, sb * c, "half-edge", 0),
            Segment(math.pi / 2, 1.0, sb * c, ss * c, "corner", 1),
            Segment(half, 0.0, ss * c, ss * c, "half-edge", 1))
    return BvpProblem(segs, (Interface(), Interface()), "quarter", alpha, beta, L_over_r, 4.0,
                      load=load, name=f"square quarter (signs {signs}, l1/l2 = {imperfection})")


def hexagon_quarter(alpha, beta, L_over_r=50.0, imperfection=1.0):
    """Quarter model of a type-I hexagon: half edge, corner, edge, half corner (MODEL.md 3)."""
    c = _kn_unit(L_over_r)
    t = 1.0 / math.sqrt(3.0)
    segs = (Segment((L_over_r / 2 - t) * imperfection, 0.0, c, c, "half-edge", 0),
            Segment(math.pi / 3, 1.0, c, c, "corner", 1),
            Segment(L_over_r - 2 * t, 0.0, c, c, "edge", 1),
            Segment(math.pi / 6, 1.0, c, c, "half-corner", 2))
    return BvpProblem(segs, (Interface(),) * 3, "quarter", alpha, beta, L_over_r, 4.0,
                      name=f"hexagon quarter (type I, l1/l2 = {imperfection})")


def _check_ring(who, n, corners):
    if n < 3:
        raise ValueError(f"{who}: n must be >= 3 (got {n})")
    if corners not in ("rounded", "rigid"):
        raise ValueError(f"{who}: corners must be 'rounded' or 'rigid' (got {corners!r})")


@dataclass(frozen=True)
class _RingParts:
    """What the segments of a full ring of ``n`` edges are made of: the checked signs, the
    curvature unit ``c`` (kn r per unit kappa), the in-plane curvature ``k0e``, the corner angle
    ``phi`` and the straight parts' lengths (the factors scale the straight parts)."""

    n: int
    signs: tuple
    c: float
    k0e: float
    phi: float
    straight: tuple

    def edge(self, k, xi=None, kind="edge"):
        """The straight part of edge ``k`` (or a piece of it, of length ``xi``)."""
        kn = self.signs[k] * self.c
        return Segment(self.straight[k] if xi is None else xi, self.k0e, kn, kn, kind, k)

    def corner(self, k):
        """The rounded corner after edge ``k`` (kn ramping to the next edge's)."""
        nxt = (k + 1) % self.n
        return Segment(self.phi, 1.0, self.signs[k] * self.c, self.signs[nxt] * self.c, "corner",
                       nxt)


def _ring_parts(who, n, signs, factors, L_over_r, in_plane, corners):
    """The ``_RingParts`` of a full ring (ValueError for bad signs, factors or corner radius)."""
    signs = _check_signs(signs if signs is not None else (1,) * n, n)
    factors = tuple(float(f) for f in (factors if factors is not None else (1.0,) * n))
    if len(factors) != n or min(factors) <= 0:
        raise ValueError(f"{who}: factors need {n} positive entries, got {factors!r}")
    c = _kn_unit(L_over_r)
    phi = 2 * math.pi / n
    cut = math.tan(phi / 2) if corners == "rounded" else 0.0
    straight = tuple((L_over_r - 2 * cut) * f for f in factors)
    if min(straight) <= 0:
        raise ValueError(f"{who}: corner radius too large for the edges")
    return _RingParts(n, signs, c, in_plane * c, phi, straight)


def ring_full(n, alpha, beta, L_over_r=100.0, signs=None, factors=None, corners="rounded",
              in_plane=0.0):
    """Full closed ring of ``n`` edges, starting (s = 0) at the midpoint of edge 0.

    corners : "rounded" (circular arcs of radius r = L / L_over_r, kn ramping between the edges'
        values) or "rigid" (sharp joints rotating the frame by 2 pi / n about e1).
    signs : natural-curvature sign per edge (default all +1).  factors : scale the straight part
        of each edge (the authors' convention for l1 = 1.001 l2; for sharp joints the edge).
    in_plane : in-plane natural curvature of the edges, kappa_0n L / 2 pi (constant).
    Segments: half edge 0, [corner,] edge 1, ..., [corner,] half edge 0.
    """
    _check_ring("ring_full", n, corners)
    r = _ring_parts("ring_full", n, signs, factors, L_over_r, in_plane, corners)
    segs, ifs = [], []
    joint = Interface() if corners == "rounded" else Interface(_rot_e1(r.phi))
    for k in range(n + 1):
        e = k % n
        if k in (0, n):
            segs.append(r.edge(e, r.straight[e] / 2, "half-edge"))
        else:
            segs.append(r.edge(e))
        if k == n:
            break
        if corners == "rounded":
            ifs.append(Interface())
            segs.append(r.corner(e))
        ifs.append(joint)
    apothem = L_over_r / (2 * math.tan(r.phi / 2))
    return BvpProblem(tuple(segs), tuple(ifs), "full", alpha, beta, L_over_r, 1.0,
                      gauge_p=(0.0, apothem, 0.0), gauge_q=IDENTITY_Q,
                      name=f"full ring (n = {n}, {corners}, signs {r.signs})")


def ring_bending(n, alpha, beta, L_over_r=100.0, signs=None, factors=None, corners="rounded",
                 in_plane=0.0, at="edges", points=(0, 2)):
    """Full ring loaded in bending at two points (the loads of ``der bend``): edge midpoints
    (``at="edges"``) or corners (``"corners"``: the middle of a rounded corner's arc, or the
    section just after a rigid joint). Edge k runs from corner k to corner k + 1 (the order of
    ``der.model.ring``). The ring starts (s = 0, the gauge) at load point ``points[0]``; the
    other is a load interface (``Interface.load``). ``load="bend"``, ``theta = 0``; the natural
    curvatures and factors are as in :func:`ring_full`.
    """
    _check_ring("ring_bending", n, corners)
    if at not in ("edges", "corners"):
        raise ValueError(f"ring_bending: at must be 'edges' or 'corners' (got {at!r})")
    a, b = (int(p) % n for p in points)
    if a == b:
        raise ValueError(f"ring_bending: the two load points coincide ({points!r})")
    r = _ring_parts("ring_bending", n, signs, factors, L_over_r, in_plane, corners)
    segs, rots, closure, load_after = _cut_ring(_pieces(r, corners), _load_point(a, n, at, corners),
                                                _load_point(b, n, at, corners))
    ifs = [Interface(q) for q in rots[:-1]]
    prob = BvpProblem(tuple(segs), tuple(ifs), "full", alpha, beta, L_over_r, 1.0,
                      load="free", gauge_p=(0.0, 0.0, 0.0), gauge_q=IDENTITY_Q, closure=closure,
                      name=f"bent ring (n = {n}, {corners}, signs {r.signs}, at {at} {a}, {b})")
    # D: the flat frame right of the load interface (rotation about e1 by the in-plane angle)
    ang = sum(s.k0 * s.xi for s in segs[:load_after + 1])
    ang += sum(2 * math.atan2(q[1], q[0]) for q in rots[:load_after + 1])
    ifs[load_after] = Interface(rots[load_after], _rot_e1(ang))
    return replace(prob, interfaces=tuple(ifs), load="bend")


def _pieces(r, corners):
    """The ring from corner 0 as pieces (segment, rotation of the joint after it)."""
    joint = _rot_e1(r.phi)
    pieces = []
    for k in range(r.n):
        if corners == "rounded":
            pieces.append((r.edge(k), IDENTITY_Q))
            pieces.append((r.corner(k), IDENTITY_Q))
        else:
            pieces.append((r.edge(k), joint))
    return pieces


def _load_point(k, n, at, corners):
    """(piece index, fraction) of load point ``k`` in the pieces of :func:`_pieces`."""
    if at == "edges":
        return (2 * k if corners == "rounded" else k), 0.5
    if corners == "rounded":
        return 2 * ((k - 1) % n) + 1, 0.5
    return k, 0.0                            # just after joint k: the start of edge k


def _split(seg, f):
    """Segment ``seg`` cut at fraction ``f`` into two (kn ramps cut likewise)."""
    cm = seg.cn_a + (seg.cn_b - seg.cn_a) * f
    kind = "half-" + seg.kind
    return (Segment(seg.xi * f, seg.k0, seg.cn_a, cm, kind, seg.edge),
            Segment(seg.xi * (1 - f), seg.k0, cm, seg.cn_b, kind, seg.edge))


def _cut_ring(pieces, start, load):
    """The ring's segments from load point ``start`` round to it again, cut at load point
    ``load`` (both ``(piece index, fraction)``). Returns the segments, the rotation of the joint
    after each, the closure (the joint the ring ends at, or the identity) and the index of the
    segment just before the load point."""
    (ia, fa), (ib, fb) = start, load
    order = [(ia + i) % len(pieces) for i in range(len(pieces))]
    segs, rots, closure = [], [], IDENTITY_Q
    load_after = None
    for idx in order:
        seg, rot = pieces[idx]
        if idx == ia and fa > 0:                 # the ring starts inside this piece
            first, second = _split(seg, fa)
            segs.append(second)
            rots.append(rot)
            tail = first
            continue
        if idx == ib and fb > 0:
            left, right = _split(seg, fb)
            segs.append(left)
            rots.append(IDENTITY_Q)
            load_after = len(segs) - 1
            segs.append(right)
            rots.append(rot)
        else:
            if idx == ib:                        # just after the joint that ends the last piece
                load_after = len(segs) - 1
            segs.append(seg)
            rots.append(rot)
    if fa > 0:
        segs.append(tail)
        rots.append(IDENTITY_Q)
    else:
        closure = rots[-1]                       # the ring ends at joint a: q(0) = q(L) * joint
    return segs, rots, closure, load_after


def flat_state(problem, meshes):
    """Stress-free flat configuration at kappa = 0 (exact for a flat ring that closes).

    Returns a list of arrays (M_j, 13): N = 0, k = (k0, 0, 0), frame rotating about E1 = e1.
    For the quarter model the ring's centre is put at p2 = 0 of the end point.
    """
    theta, pos, out = 0.0, np.array(problem.gauge_p, float), []
    for j, (seg, x) in enumerate(zip(problem.segments, meshes)):
        Y = np.zeros((len(x), 13))
        k0, ell = seg.k0, seg.xi * x
        th = theta + k0 * ell
        if k0 != 0.0:
            dp = np.c_[np.zeros_like(x), (np.cos(th) - np.cos(theta)) / k0,
                       (np.sin(th) - np.sin(theta)) / k0]
        else:
            dp = np.c_[np.zeros_like(x), -ell * np.sin(theta), ell * np.cos(theta)]
        Y[:, 3] = k0
        Y[:, 6:9] = pos + dp
        Y[:, 9] = np.cos(th / 2)
        Y[:, 10] = np.sin(th / 2)
        out.append(Y)
        theta, pos = th[-1], Y[-1, 6:9].copy()
        if j < problem.m - 1:
            rq = problem.interfaces[j].rotation
            theta += 2 * math.atan2(rq[1], rq[0])
    if problem.model == "quarter":
        shift = out[-1][-1, 7]
        for Y in out:
            Y[:, 7] -= shift
    return out


def natural_state(problem, meshes, kappa, substeps=8):
    """Stress-free configuration at ``kappa``: N = 0, k = (k0, kn, 0), frame and position
    integrated from the gauge (RK4 with ``substeps`` per interval). Exact (up to the integration)
    when the natural shape closes, e.g. a rigid-joint type-I square at kappa = 1 (two circles);
    otherwise only a starting guess. Returns a list of (M_j, 13) arrays.
    """
    from der.bvp.equations import natural_kn

    def qdot(q, w):
        q0, q1, q2, q3 = q
        w1, w2, w3 = w
        return 0.5 * np.array([-q1 * w1 - q2 * w2 - q3 * w3, q0 * w1 - q3 * w2 + q2 * w3,
                               q3 * w1 + q0 * w2 - q1 * w3, -q2 * w1 + q1 * w2 + q0 * w3])

    def e3(q):
        q0, q1, q2, q3 = q
        return 2 * np.array([q1 * q3 + q0 * q2, q2 * q3 - q0 * q1, q0 * q0 + q3 * q3 - 0.5])

    q = np.array(problem.gauge_q, float)
    pos = np.array(problem.gauge_p, float)
    out = []
    for j, (seg, x) in enumerate(zip(problem.segments, meshes)):
        Y = np.zeros((len(x), 13))
        w = lambda s: seg.xi * np.array([seg.k0, natural_kn(s, kappa, seg.cn_a, seg.cn_b)[0], 0.0])
        for i, s in enumerate(x):
            if i:
                h = (s - x[i - 1]) / substeps
                for k in range(substeps):
                    s0 = x[i - 1] + k * h
                    def F(st, qq):
                        return e3(qq) * seg.xi, qdot(qq, w(st))
                    a1 = F(s0, q)
                    a2 = F(s0 + h / 2, q + h / 2 * a1[1])
                    a3 = F(s0 + h / 2, q + h / 2 * a2[1])
                    a4 = F(s0 + h, q + h * a3[1])
                    pos = pos + h / 6 * (a1[0] + 2 * a2[0] + 2 * a3[0] + a4[0])
                    q = q + h / 6 * (a1[1] + 2 * a2[1] + 2 * a3[1] + a4[1])
                    q /= np.linalg.norm(q)
            kn, _ = natural_kn(s, kappa, seg.cn_a, seg.cn_b)
            Y[i, 3], Y[i, 4] = seg.k0, kn
            Y[i, 6:9], Y[i, 9:13] = pos, q
        out.append(Y)
        if j < problem.m - 1:
            r0, r1, r2, r3 = problem.interfaces[j].rotation
            q0, q1, q2, q3 = q
            q = np.array([q0 * r0 - q1 * r1 - q2 * r2 - q3 * r3,
                          q0 * r1 + q1 * r0 + q2 * r3 - q3 * r2,
                          q0 * r2 - q1 * r3 + q2 * r0 + q3 * r1,
                          q0 * r3 + q1 * r2 - q2 * r1 + q3 * r0])
    return out
