"""The ring builder: from a scene, the flat assembled ring and its natural (rest) quantities.

Everything the DER energy needs is computed here once, in dimensionless units: lengths over the
nominal edge length ``L``, stiffnesses over ``G J``, so energies come out as ``U L / (G J)``.

Discretisation. The polygon is traversed counter-clockwise seen from the ring normal ``+z``,
side 0 at the bottom running along ``+x``. With rigid joints, side ``k`` (from joint ``k`` to
joint ``k + 1``) is cut into ``M = mesh.nodes_per_edge`` discrete edges, and the vertex at node
``k M`` is joint ``k`` (:mod:`der.model.joints`: the slot-angle frames, the joint's rest
rotation and stiffness). With rounded corners, each side's straight part (length
``L_k - 2 r tan(pi / n)``) has ``M`` edges and each corner arc (turning ``2 pi / n``) has
``mesh.nodes_per_corner`` edges; the ring starts at the beginning of side 0's straight part.

Rest quantities at the vertex between discrete edges ``a`` and ``b`` come from the rest rotation
between their frames (:class:`der.model.rest.RestGeometry`), so a stress-free rest shape has
exactly zero energy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from der.model.joints import flat_directors, polygon_joint_rotations, section_stiffness, slot_roll
from der.model.rest import RestGeometry, RestState
from der.model.section import Stiffness, stiffness


@dataclass(frozen=True)
class Ring:
    """A built ring. Arrays are dimensionless (lengths / L, stiffness / G J) unless named ``_m``."""

    sides: int
    n_nodes: int
    L: float                 # nominal edge length, m
    stiff: Stiffness         # SI stiffnesses and alpha, beta
    x0: np.ndarray           # (N, 3) flat assembled ring, node positions / L
    d1_0: np.ndarray         # (N, 3) flat material director d1 per edge
    geometry: RestGeometry   # rest lengths, natural curvature per edge, joints (built once)
    rest: RestState          # kbar, mbar, S at the scene's natural curvatures
    ea: np.ndarray           # (N,) EA L^2 / (G J) per edge
    edge_label: np.ndarray   # (N,) polygon side 0..n-1, or n + k for corner k
    side_start: np.ndarray   # (n,) index of the first discrete edge of each side
    edges_per_side: int

    @property
    def lbar(self) -> np.ndarray:
        """(N,) rest edge lengths / L."""
        return self.geometry.lbar

    @property
    def vlen(self) -> np.ndarray:
        """(N,) Voronoi length of each vertex / L."""
        return self.geometry.vlen

    @property
    def joints(self) -> np.ndarray:
        """Vertex index of each rigid joint (empty for rounded corners)."""
        return self.geometry.joints

    @property
    def kbar(self) -> np.ndarray:
        """(N, 2) rest curvature (kappa_1, kappa_2) at each vertex (integrated)."""
        return self.rest.kbar

    @property
    def mbar(self) -> np.ndarray:
        """(N,) rest twist at each vertex (integrated)."""
        return self.rest.mbar

    @property
    def S(self) -> np.ndarray:
        """(N, 3, 3) stiffness of (kappa_1, kappa_2, twist) at each vertex."""
        return self.rest.S

    @property
    def alpha(self) -> float:
        return self.stiff.alpha

    @property
    def beta(self) -> float:
        return self.stiff.beta

    @property
    def energy_scale(self) -> float:
        """G J / L in joules: multiply a dimensionless energy by it to get J."""
        return self.stiff.GJ / self.L


@dataclass(frozen=True)
class _Edges:
    """One row per discrete edge: its length, natural curvature parts (1/L, linear in the
    scene's curvatures: see RestGeometry), label, in-plane angle ``psi`` and roll in the flat
    ring; and the first edge of each side."""

    length: np.ndarray
    k1c: np.ndarray
    k1i: np.ndarray
    k2o: np.ndarray
    label: np.ndarray
    psi: np.ndarray
    roll: np.ndarray
    side_start: np.ndarray

    @classmethod
    def of_columns(cls, columns, counts, side_start):
        """The table from its seven columns (length ... roll), each a list of parts in ring
        order, a part an array of its ``counts`` edges or a scalar repeated over them."""
        ends = np.cumsum(counts)

        def col(parts):
            out = np.empty(ends[-1])
            for p, a, b in zip(parts, ends - counts, ends):
                out[a:b] = p
            return out

        c = [col(parts) for parts in columns]
        return cls(*c[:4], c[4].astype(int), *c[5:], np.array(side_start))


def _rounded_edges(scene, lengths):
    """Straight parts of ``mesh.nodes_per_edge`` edges and corner arcs of
    ``mesh.nodes_per_corner``; a corner's out-of-plane curvature blends its two sides'."""
    r, n, M = scene.ring, scene.ring.sides, scene.mesh.nodes_per_edge
    sg, tp, ext = np.asarray(scene.curvature.signs, dtype=float), 2 * math.pi, 2 * math.pi / n
    rr = r.corner_radius / r.edge_length
    Mc = scene.mesh.nodes_per_corner
    straight = lengths - 2 * rr * math.tan(math.pi / n)
    c = np.arange(Mc) + 0.5  # corner edge c at the fraction (c + 0.5) / Mc of its arc
    cols, side_start, psi = [[] for _ in range(7)], [], 0.0
    for k in range(n):
        side_start.append(k * (M + Mc))
        knext = (k + 1) % n
        straight_part = (straight[k] / M, 0.0, tp * sg[k], tp * sg[k], k, psi, 0.0)
        corner = (rr * ext / Mc, 1.0 / rr, 0.0, tp * (sg[k] + (sg[knext] - sg[k]) * (c / Mc)),
                  n + knext, psi + c * ext / Mc, 0.0)
        for col, a, b in zip(cols, straight_part, corner):
            col += [a, b]
        psi += ext
    return _Edges.of_columns(cols, [M, Mc] * n, side_start)


def _rigid_edges(scene, lengths):
    """Sides of ``mesh.nodes_per_edge`` edges; an edge whose two ends sit in slots of different
    angles has its roll interpolated along the side (twisted in the assembled flat ring)."""
    n, M = scene.ring.sides, scene.mesh.nodes_per_edge
    sg, tp, ext = np.asarray(scene.curvature.signs, dtype=float), 2 * math.pi, 2 * math.pi / n
    slots = np.asarray(scene.ring.slot_angles_rad)
    f = (np.arange(M) + 0.5) / M
    roll = []
    for k in range(n):
        a = slot_roll(slots[k][1])            # outgoing edge at joint k: theta_2
        b = slot_roll(slots[(k + 1) % n][0])  # incoming edge at joint k+1: theta_1
        roll.append(a + (b - a) * f)
    cols = ([lengths[k] / M for k in range(n)], [0.0] * n, [tp * sg[k] for k in range(n)],
            [tp * sg[k] for k in range(n)], list(range(n)), [k * ext for k in range(n)], roll)
    return _Edges.of_columns(cols, [M] * n, [k * M for k in range(n)])


def _side_lengths(scene):
    """The sides' lengths / L; ValueError when the equiangular polygon does not close."""
    r = scene.ring
    lengths = np.asarray(r.edge_lengths) / r.edge_length
    ext = 2 * math.pi / r.sides
    gap = abs(sum(lk * np.exp(1j * k * ext) for k, lk in enumerate(lengths)))
    if gap > 1e-9 * r.sides:
        raise ValueError("ring.edge_length_factors: the equiangular polygon does not close "
                         f"(gap {gap:.3g} L); opposite-edge pairs must change together")
    return lengths


def rest_geometry(scene, edges, Kmat) -> RestGeometry:
    """The ring's :class:`RestGeometry` from its edge table."""
    lbar = edges.length
    vlen = 0.5 * (lbar + np.roll(lbar, 1))
    if scene.ring.corners == "rounded":
        joints, rot = np.array([], dtype=int), np.zeros((0, 3, 3))
    else:
        joints = np.asarray(edges.side_start, dtype=int)
        rot = polygon_joint_rotations(scene.ring.sides, np.asarray(scene.ring.slot_angles_rad))
    return RestGeometry(lbar=lbar, vlen=vlen, k1c=edges.k1c, k1i=edges.k1i, k2o=edges.k2o,
                        joints=joints, joint_rot=rot, Kmat=Kmat)


def build_ring(scene) -> Ring:
    """Build the flat assembled ring of ``scene`` (a :class:`der.scene.Scene`)."""
    L = scene.ring.edge_length
    st = stiffness(scene.section, scene.material)
    lengths = _side_lengths(scene)
    edges = (_rounded_edges if scene.ring.corners == "rounded" else _rigid_edges)(scene, lengths)
    geo = rest_geometry(scene, edges, section_stiffness(st.alpha, st.beta))
    rest = geo.rest(scene.curvature.out_of_plane, scene.curvature.in_plane)
    N = geo.n
    # flat assembled positions: each edge along its in-plane direction, centred
    d = np.column_stack([np.cos(edges.psi), np.sin(edges.psi), np.zeros(N)])
    x = np.vstack([np.zeros(3), np.cumsum(geo.lbar[:, None] * d, axis=0)[:-1]])
    x -= (geo.vlen[:, None] * x).sum(0) / geo.vlen.sum()
    return Ring(sides=scene.ring.sides, n_nodes=N, L=L, stiff=st, x0=x,
                d1_0=flat_directors(edges.psi, edges.roll), geometry=geo, rest=rest,
                ea=np.full(N, st.EA * L * L / st.GJ), edge_label=edges.label,
                side_start=edges.side_start, edges_per_side=scene.mesh.nodes_per_edge)
