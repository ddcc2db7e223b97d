"""The plain-data snapshot of a ring that the output layer writes, renders and plots.

A :class:`RingFrame` is what a solver hands to ``der.output``: numpy arrays only, no solver
objects, so VTK writing and rendering can be tested without any mechanics.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class RingFrame:
    """One state of a closed ring of ``N`` nodes and ``N`` edges.

    Edge ``j`` joins node ``j`` and node ``(j + 1) % N``; vertex ``i`` sits at node ``i``
    between edge ``i - 1`` and edge ``i``. Curvatures and twist are vertex (node) quantities,
    energy densities and directors edge quantities.

    time : float
        the ``.pvd`` timestep: simulated time (s) for dynamics, a frame index or an
        arclength along a path; strictly increasing within one animation.
    nodes : ndarray, shape (N, 3)
        node positions (m), in ring order.
    d1 : ndarray, shape (N, 3)
        material director 1 per edge: the height direction (along ``h``).
    d2 : ndarray, shape (N, 3)
        material director 2 per edge: the width direction (along ``t``).
    edge_index : ndarray, shape (N,), int
        polygon edge ``k`` (0..n-1) or corner ``n + k`` that each discrete edge belongs to.
    energy_density : ndarray, shape (N,)
        strain energy of each discrete edge divided by its current length (J/m), so that its
        integral along the centreline is the ring's energy.
    curvature : ndarray, shape (N,)
        curvature magnitude at each node (1/m).
    twist : ndarray, shape (N,)
        twist rate at each node (1/m), away from the natural twist.
    width : float
        section width ``t`` (m), along d2.
    height : float
        section height ``h`` (m), along d1.
    point_data, cell_data : dict[str, ndarray]
        optional extras, first axis of length N (per node / per edge).
    kappa : ndarray, shape (N, 2), optional
        material curvatures ``(kappa_1, kappa_2)`` at each node (1/m) in the convention of
        :mod:`der.kernels.rod`; default: computed from ``nodes``, ``d1``, ``d2``
        (:func:`material_curvatures`).
    kappa_bar : ndarray, shape (N, 2), optional
        natural curvatures at each node (1/m); default zero.
    arclength : ndarray, shape (N,), optional
        arclength of each node from node 0 along the current centreline (m); default computed.
    loaded : ndarray, shape (N,), optional
        1 on the edges that carry the loads (bending), else 0; default zero.
    fields : dict[str, float | int | str | bool]
        scalars written as field data: conventionally ``scene``, ``param_name``, ``param``,
        ``U_L_GJ``, ``energy_J``, ``stable``, ``index`` (see :mod:`der.output.vtk`).
    """

    time: float
    nodes: np.ndarray
    d1: np.ndarray
    d2: np.ndarray
    edge_index: np.ndarray
    energy_density: np.ndarray
    curvature: np.ndarray
    twist: np.ndarray
    width: float
    height: float
    point_data: dict = field(default_factory=dict)
    cell_data: dict = field(default_factory=dict)
    kappa: np.ndarray | None = None
    kappa_bar: np.ndarray | None = None
    arclength: np.ndarray | None = None
    loaded: np.ndarray | None = None
    fields: dict = field(default_factory=dict)

    def __post_init__(self):
        self.nodes = np.asarray(self.nodes, dtype=float)
        n = len(self.nodes)
        if self.nodes.shape != (n, 3) or n < 3:
            raise ValueError(f"nodes must have shape (N, 3) with N >= 3, got {self.nodes.shape}")
        for name in ("d1", "d2"):
            setattr(self, name, _check(name, getattr(self, name), (n, 3), float))
        self.edge_index = _check("edge_index", self.edge_index, (n,), np.int64)
        for name in ("energy_density", "curvature", "twist"):
            setattr(self, name, _check(name, getattr(self, name), (n,), float))
        if self.kappa is None:
            self.kappa = material_curvatures(self.nodes, self.d1, self.d2)
        self.kappa = _check("kappa", self.kappa, (n, 2), float)
        self.kappa_bar = _check("kappa_bar", np.zeros((n, 2)) if self.kappa_bar is None
                                else self.kappa_bar, (n, 2), float)
        if self.arclength is None:
            self.arclength = node_arclength(self.nodes)
        self.arclength = _check("arclength", self.arclength, (n,), float)
        self.loaded = _check("loaded", np.zeros(n) if self.loaded is None else self.loaded,
                             (n,), np.int8)
        for group in (self.point_data, self.cell_data):
            for name, value in group.items():
                value = np.asarray(value)
                if value.shape[:1] != (n,):
                    raise ValueError(
                        f"extra array {name!r} must have first axis {n}, got {value.shape}")
                group[name] = value
        self.fields = dict(self.fields)
        for key, value in self.fields.items():
            if not isinstance(key, str) or not isinstance(value, (str, bool, int, float,
                                                                  np.integer, np.floating,
                                                                  np.bool_)):
                raise TypeError(f"field {key!r} must map a str to a float, int, str or bool, "
                                 f"got {type(value).__name__}")
        self.time = float(self.time)
        self.width = float(self.width)
        self.height = float(self.height)

    @property
    def n_nodes(self) -> int:
        return len(self.nodes)


def node_arclength(nodes):
    """Arclength of each node from node 0 along the closed polygon ``nodes`` (N,), in its units."""
    le = np.linalg.norm(np.roll(nodes, -1, axis=0) - nodes, axis=1)
    return np.concatenate([[0.0], np.cumsum(le[:-1])])


def material_curvatures(nodes, d1, d2, vlen=None):
    """Material curvatures ``(kappa_1, kappa_2)`` at each node, shape (N, 2), in 1/length.

    The convention of :mod:`der.kernels.rod`: ``kb = 2 te x tf / (1 + te . tf)`` at vertex ``i``
    (``te``, ``tf`` the unit tangents of edges ``i - 1`` and ``i``), ``kappa_a = kb . (d_a^e +
    d_a^f) / 2``, divided by the vertex's Voronoi length ``vlen`` (default: half the two edges'
    current lengths).
    """
    e = np.roll(nodes, -1, axis=0) - nodes
    le = np.linalg.norm(e, axis=1)
    tf = e / le[:, None]
    te = np.roll(tf, 1, axis=0)
    kb = 2 * np.cross(te, tf) / (1 + np.einsum("ij,ij->i", te, tf))[:, None]
    if vlen is None:
        vlen = 0.5 * (le + np.roll(le, 1))
    k1 = 0.5 * np.einsum("ij,ij->i", kb, np.roll(d1, 1, axis=0) + d1)
    k2 = 0.5 * np.einsum("ij,ij->i", kb, np.roll(d2, 1, axis=0) + d2)
    return np.column_stack([k1, k2]) / np.asarray(vlen)[:, None]


def _check(name, value, shape, dtype):
    value = np.asarray(value, dtype=dtype)
    if value.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {value.shape}")
    return value


def synthetic_frame(shape="twisted_circle", n=96, radius=0.1, turns=1.0, time=0.0,
                    width=2e-3, height=0.5e-3, seed=0, fields=None) -> RingFrame:
    """A made-up ring for demos and tests of the output layer (no mechanics behind it).

    ``shape``: ``"twisted_circle"`` (a wavy circle whose section turns ``turns`` times about the
    tangent) or ``"figure_eight"`` (a non-planar figure eight with random directors, made
    orthonormal to the tangent). Directors are right-handed: d1 x d2 = tangent. ``fields``
    become the frame's field data.
    """
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    if shape == "twisted_circle":
        nodes = radius * np.column_stack([np.cos(s), np.sin(s), 0.2 * np.sin(2 * s + time)])
    elif shape == "figure_eight":
        nodes = radius * np.column_stack([np.sin(s), np.sin(s) * np.cos(s), 0.3 * np.cos(s)])
    else:
        raise ValueError(f"unknown synthetic shape {shape!r}")
    e = np.roll(nodes, -1, axis=0) - nodes
    tan = e / np.linalg.norm(e, axis=1, keepdims=True)
    if shape == "twisted_circle":
        mid = s + np.pi / n
        ref = np.column_stack([np.cos(mid), np.sin(mid), np.zeros(n)])
    else:
        ref = rng.normal(size=(n, 3))
    u = ref - np.einsum("ij,ij->i", ref, tan)[:, None] * tan
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(tan, u)
    phi = turns * (s + np.pi / n) if shape == "twisted_circle" else np.zeros(n)
    d2 = np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v
    d1 = np.cross(d2, tan)
    return RingFrame(
        time=time, nodes=nodes, d1=d1, d2=d2, edge_index=(np.arange(n) * 4) // n,
        energy_density=1.0 + np.sin(s + time) ** 2 + 0.1 * rng.random(n),
        curvature=np.full(n, 1.0 / radius) + 0.01 * rng.random(n),
        twist=np.full(n, turns / (2 * np.pi * radius)), width=width, height=height,
        fields=fields or {},
    )


def frame_from_state(ring, model, state, time=0.0, section=None, fields=None,
                     loaded_edges=(), units=None) -> RingFrame:
    """The :class:`RingFrame` of a DER state, in SI units.

    Parameters
    ----------
    ring, model, state
        a built ring (:class:`der.model.ring.Ring`), the :class:`der.model.rod.RodModel` of the
        frame (whose ``kbar``, ``mbar`` are the natural curvature and twist; its strains,
        :meth:`~der.model.rod.RodModel.strains`, give the curvatures and twist) and a
        ``RodState``.
    time : float
        the frame's ``.pvd`` timestep (see :class:`RingFrame`).
    section : object with ``width``, ``height`` (m), optional
        the cross-section drawn as the strip; zero without.
    fields : dict, optional
        field data (``scene``, ``param_name``, ``param``, ``stable``, ``index``, ...), written
        over the computed ``U_L_GJ`` (the model's dimensionless energy) and ``energy_J``.
    loaded_edges : sequence of int
        edges carrying the loads, marked ``loaded = 1``.
    units : (L, energy_scale), optional
        the edge length L (m) that the state's positions are in units of and G J / L (J), when
        they are not the ring's: along a path in ``ring.edge_length`` or a section key, the
        values at the frame's parameter.

    Returns
    -------
    RingFrame
        nodes in metres; energy density per edge in J/m of current length (each vertex's
        bending and twisting energy split between its two edges, plus the edge's stretching),
        so that its integral along the centreline is ``energy_J``; curvature ``|kb| / l``,
        material curvatures ``kappa`` and natural ones ``kappa_bar`` (``model.kbar / l``), twist
        rate ``(m - mbar) / l`` (away from the natural twist, so that a rigid joint's built-in
        twist does not show) per node in 1/m, ``l`` the vertex's Voronoi length.
    """
    L, scale = (ring.L, ring.energy_scale) if units is None else units
    es_, eb_, et_, ev, es = model.energy_parts(state)
    st = model.strains(state)
    d1, d2, le = st.d1, st.d2, st.length
    dens = (0.5 * (ev + np.roll(ev, -1)) + es) * scale / (le * L)
    w = section.width if section is not None else 0.0
    h = section.height if section is not None else 0.0
    vl = model.vlen * L
    loaded = np.zeros(len(state.x), dtype=np.int8)
    loaded[np.asarray(loaded_edges, dtype=int)] = 1
    energy = float(es_ + eb_ + et_)
    info = {"U_L_GJ": energy, "energy_J": energy * scale}
    info.update(fields or {})
    return RingFrame(time=float(time), nodes=state.x * L, d1=d1, d2=d2,
                     edge_index=ring.edge_label.astype(int), energy_density=dens,
                     curvature=np.linalg.norm(st.binormal, axis=1) / vl,
                     twist=(st.twist - model.mbar) / vl, width=w, height=h,
                     kappa=st.kappa / vl[:, None],
                     kappa_bar=np.asarray(model.kbar) / vl[:, None],
                     arclength=node_arclength(state.x * L), loaded=loaded, fields=info)
