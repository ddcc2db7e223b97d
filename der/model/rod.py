"""The DER state of a closed ring and its energy, gradient and Hessian (the Python API).

Degrees of freedom ``q`` (4N,): ``q[4p:4p+3]`` node ``p`` position / L, ``q[4p+3]`` twist angle of
edge ``p`` relative to its reference frame. Energies are ``U L / (G J)``.

Reference frames are carried by the state and parallel-transported from one state to the next
(time-parallel transport, Bergou et al. 2010). :meth:`RodState.moved` makes the state at
``q + dq`` with frames transported from this one; the Hessian of :meth:`RodModel.hessian_*` is
exact at the state it is evaluated at (its frames are its own source), which is what Newton needs.

The ring's periodic topology is first-class: the Hessian is stored in LAPACK upper banded form
of the dofs reordered node 0, N-1, 1, N-2, ... (``RodModel.pos``), which folds the loop's
wrap-around into a band of half-width about 20, so a Cholesky factorisation costs O(N).

Self-contact (optional, ``RodModel.contact``: e.g.
:class:`der.analysis.contact_model.ContactModel`)
adds its barrier to the energy and gradient, and its Hessian blocks couple nodes far apart
along the ring: :meth:`RodModel.hessian` then puts the dofs in a reverse Cuthill-McKee order
of the node graph with the contact pairs (:class:`BandLayout`), in which stacked layers (a
ladder graph) keep a narrow band, and the same banded Cholesky serves.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from der.kernels import rod as K
from der.model import assembly
from der.model.assembly import BandLayout, Stencils


@dataclass
class RodState:
    x: np.ndarray      # (N, 3) node positions / L
    theta: np.ndarray  # (N,) twist angle of each edge's material frame about its reference frame
    u: np.ndarray      # (N, 3) reference director of each edge (unit, normal to the edge)
    t: np.ndarray      # (N, 3) unit tangents at which ``u`` is given
    mref: np.ndarray   # (N,) reference twist at each vertex

    @classmethod
    def from_positions(cls, x, d1, mref_guess=None):
        """State with material director d1 (N, 3) on the edges of ``x`` (theta = 0)."""
        x = np.ascontiguousarray(x, dtype=float)
        e = np.roll(x, -1, axis=0) - x
        t = e / np.linalg.norm(e, axis=1)[:, None]
        u = d1 - np.einsum("ij,ij->i", d1, t)[:, None] * t
        u /= np.linalg.norm(u, axis=1)[:, None]
        m0 = np.zeros(len(x)) if mref_guess is None else mref_guess
        u, t, mref = K.transport_frames(x, u, t, m0)
        return cls(x, np.zeros(len(x)), u, t, mref)

    @property
    def q(self) -> np.ndarray:
        return np.column_stack([self.x, self.theta]).ravel()

    @property
    def n(self) -> int:
        return self.x.shape[0]

    def moved(self, dq) -> "RodState":
        """The state at q + dq, its reference frames transported from this state's."""
        q = self.q + dq
        x = np.ascontiguousarray(q.reshape(-1, 4)[:, :3])
        theta = np.ascontiguousarray(q.reshape(-1, 4)[:, 3])
        u, t, mref = K.transport_frames(x, self.u, self.t, self.mref)
        return RodState(x, theta, u, t, mref)

    def retracted(self, dq, twist_turns_edges=True) -> "RodState":
        """The state reached from this one by ``dq``, moving edges by rotation.

        The node increments of ``dq`` are read as a stretch along each edge plus a rotation
        ``w_j = t_j x de_j / |e_j| + dtheta_j t_j`` (its bending part from the nodes, its part
        along the edge from the twist increment); each edge, with its material frame, is
        rotated by ``w_j`` exactly, so that a step across a curved inextensible valley does not
        stretch edges at second order as the straight step ``q + dq`` does, and a rigid motion
        (``dx = w x x``, ``dtheta_j = w . t_j``) moves every edge and frame rigidly: it changes
        no strain at any angle (adding ``dtheta`` to the angle after transporting the frame
        instead leaves a twist and curvature error ~ angle^2, worst in short stiff edges: a
        rotation of 0.35 rad raised a rounded-corner square's energy by 0.8 G J / L). The
        loop's closure gap (second order in the step) is spread over the edges normal to them
        (least squares), so lengths stay right to third order. ``retracted(dq) = moved(dq) +
        O(|dq|^2)``: Newton keeps its quadratic rate.

        ``twist_turns_edges=False``: the edges turn by the bending part ``t_j x de_j / |e_j|``
        only and ``dtheta`` is added to the twist angles (not exact for a rigid rotation, but
        without the twist's second-order cross term in the positions): the fallback of the
        continuation's event refinement, whose trial correctors beside a nearly double crossing
        can fail with the coupled retraction (the imperfect rounded hexagon's split pair).
        """
        d = dq.reshape(self.n, 4)
        if not twist_turns_edges:
            x, _ = K.retract_positions(self.x, np.ascontiguousarray(d[:, :3]),
                                       np.zeros(self.n), self.theta, self.u)
            u, tt, mref = K.transport_frames(x, self.u, self.t, self.mref)
            return RodState(x, np.ascontiguousarray(self.theta + d[:, 3]), u, tt, mref)
        return RodState(*K.retract_state(self.x, np.ascontiguousarray(d[:, :3]),
                                         np.ascontiguousarray(d[:, 3]), self.theta, self.u,
                                         self.t, self.mref))

    def rotated(self, R, center=None) -> "RodState":
        """The state moved rigidly by the rotation matrix ``R`` about ``center`` (default the
        origin): positions and reference frames rotate, twist angles and reference twists stay."""
        c = np.zeros(3) if center is None else center
        x = np.ascontiguousarray((self.x - c) @ R.T + c)
        return RodState(x, self.theta.copy(), np.ascontiguousarray(self.u @ R.T),
                        np.ascontiguousarray(self.t @ R.T), self.mref.copy())

    def copy(self) -> "RodState":
        return RodState(self.x.copy(), self.theta.copy(), self.u.copy(), self.t.copy(),
                        self.mref.copy())

    def directors(self):
        """Material directors d1, d2 (N, 3), tangents (N, 3), edge lengths (N,)."""
        t, le, d1, d2 = K.material_frames(self.x, self.theta, self.u)
        return d1, d2, t, le


TERMS = ("stretch", "bend", "twist", "contact")


@dataclass(frozen=True)
class Strains:
    """The discrete strains of a state: per vertex the integrated material curvatures ``kappa``
    (N, 2) and twist ``twist`` (N,) (reference twist plus the twist angles' difference), and per
    edge the stretch ``stretch`` (N,) = l / lbar - 1; with what they come from, the curvature
    binormals ``binormal`` (N, 3), the material directors ``d1``, ``d2`` (N, 3) and the edge
    lengths ``length`` (N,)."""

    kappa: np.ndarray
    twist: np.ndarray
    stretch: np.ndarray
    binormal: np.ndarray
    d1: np.ndarray
    d2: np.ndarray
    length: np.ndarray


class RigidModes:
    """The infinitesimal rigid motions at a state: an orthonormal basis ``Q`` (4N, k) of
    translations and rotations ``dx = w x (x - c)``, ``dtheta_j = w . t_j``."""

    def __init__(self, Q):
        self.Q = Q

    @classmethod
    def at(cls, s):
        # orthonormal by the Cholesky factor of the 6 x 6 Gram matrix (a tenth of a QR's cost;
        # the columns are far from dependent: translations are orthogonal to the centred
        # rotations, and these to each other up to the ring's inertia), in one kernel
        # (:func:`der.kernels.rod.rigid_basis`; numpy twin ``reference.rigid_basis``)
        return cls(K.rigid_basis(s.x, s.t))

    def project(self, v):
        """``v`` with its rigid-motion part removed: ``v - Q (Q^T v)``."""
        return v - self.Q @ (self.Q.T @ v)


class RodModel:
    """The energy of a built ring (:class:`der.model.ring.Ring`) as a function of a RodState.

    A value: nothing is assigned after construction. A model at another rest state (a
    continuation in a natural curvature), with another stretching stiffness (the Newton
    homotopy), other arrays (a section or material key) or with self-contact is a new model,
    sharing the ring and its :class:`Stencils` (:meth:`with_rest`, :meth:`with_ea_scale`,
    :meth:`with_arrays`; self-contact is given at construction, ``contact=``).

    ``terms`` (of :meth:`energy`, :meth:`energy_grad`, :meth:`local_hessians`) picks the strains
    that enter the quadratic law, from :data:`TERMS`: the energy with the other strains held at
    rest (their stiffness rows and columns set aside). At rigid joints whose rotation turns the
    section the stiffness couples bending and twist, so ``bend`` plus ``twist`` is the total
    less the coupling; :meth:`energy_parts` splits the coupling evenly instead.
    """

    def __init__(self, ring, *, rest=None, ea=None, lbar=None, vlen=None, contact=None,
                 stencils=None):
        init = object.__setattr__
        rest = ring.rest if rest is None else rest
        init(self, "ring", ring)
        init(self, "n", ring.n_nodes)
        init(self, "rest", rest)
        init(self, "lbar", ring.lbar if lbar is None else np.ascontiguousarray(lbar))
        init(self, "vlen", ring.vlen if vlen is None else np.ascontiguousarray(vlen))
        init(self, "ea", ring.ea if ea is None else np.ascontiguousarray(ea))
        init(self, "contact", contact)  # self-contact barrier (terms(x, want_hess), energy(x))
        init(self, "stencils", Stencils.of_ring(self.n) if stencils is None else stencils)

    def __setattr__(self, name, value):
        raise AttributeError(f"RodModel is a value: {name} cannot be assigned (make a new model "
                             "with with_rest, with_ea_scale or with_arrays)")

    def _new(self, **kw):
        args = dict(rest=self.rest, ea=self.ea, lbar=self.lbar, vlen=self.vlen,
                    contact=self.contact, stencils=self.stencils)
        args.update(kw)
        return RodModel(self.ring, **args)

    def with_rest(self, rest):
        """The model at the rest state ``rest`` (a :class:`der.model.rest.RestState`)."""
        return self._new(rest=rest)

    def with_ea_scale(self, f):
        """The model with its stretching stiffness scaled by ``f``."""
        return self._new(ea=self.ea * f)

    def with_arrays(self, lbar, vlen, rest, ea):
        """The model with another rest geometry and stiffness on the same mesh."""
        if len(lbar) != self.n:
            raise ValueError("with_arrays: the node count differs")
        return self._new(lbar=lbar, vlen=vlen, rest=rest, ea=ea)

    # ---------------------------------------------------------------- rest state and layout
    @property
    def kbar(self):
        return self.rest.kbar

    @property
    def mbar(self):
        return self.rest.mbar

    @property
    def S(self):
        return self.rest.S

    @property
    def pos(self):
        """The folded dof order of the banded Hessian (pos[k] = row of dof k)."""
        return self.stencils.layout.pos

    @property
    def bw(self):
        return self.stencils.layout.bw

    @property
    def layout(self):
        return self.stencils.layout

    # ---------------------------------------------------------------- energy
    def _args(self, s, terms=None):
        S, ea = self.S, self.ea
        if terms is not None:
            bad = set(terms) - set(TERMS)
            if bad:
                raise ValueError(f"terms: unknown {sorted(bad)} (known: {', '.join(TERMS)})")
            sel = np.array([*(["bend" in terms] * 2), "twist" in terms], dtype=float)
            S = np.ascontiguousarray(S * np.outer(sel, sel)[None])
            ea = ea if "stretch" in terms else np.zeros_like(ea)
        return (s.x, s.theta, s.u, s.mref, self.lbar, self.kbar, self.mbar, S, ea)

    def _with_contact(self, terms):
        return self.contact is not None and (terms is None or "contact" in terms)

    def energy(self, s, terms=None) -> float:
        es, eb, et, _, _ = K.energy_terms(*self._args(s, terms))
        if not self._with_contact(terms):
            return es + eb + et
        return es + eb + et + self.contact.energy(s.x)

    def contact_energy(self, s) -> float:
        """The contact barrier's share of the energy (0 without contact)."""
        return 0.0 if self.contact is None else float(self.contact.energy(s.x))

    def _add_contact(self, s, E, g, want_hess=False):
        Ec, gc, H, nodes = self.contact.terms(s.x, want_hess)
        g.reshape(-1, 4)[:, :3] += gc
        return E + Ec, H, nodes

    def energy_parts(self, s):
        """(stretch, bend, twist) energies and per-vertex / per-edge densities."""
        return K.energy_terms(*self._args(s))

    def energy_grad(self, s, terms=None):
        E, g, _, _ = K.energy_grad_hess(*self._args(s, terms), False)
        if self._with_contact(terms):
            E = self._add_contact(s, E, g)[0]
        return E, g

    def retracted_energy_grad(self, s, dq):
        """(``s.retracted(dq)``, its energy, its gradient): :meth:`RodState.retracted` then
        :meth:`energy_grad`, in one kernel call without contact (the same numbers)."""
        if self.contact is not None:
            s2 = s.retracted(dq)
            return (s2, *self.energy_grad(s2))
        x, th, u, t, mref, E, g = K.retract_energy_grad(
            s.x, np.ascontiguousarray(dq), s.theta, s.u, s.t, s.mref, *self._args(s)[4:])
        return RodState(x, th, u, t, mref), E, g

    def local_hessians(self, s, terms=None):
        """(E, g, hv, hs): energy and gradient (with contact) and the rod's local Hessians (the
        contact's blocks come from :meth:`contact_blocks`; :meth:`hessian` joins them)."""
        E, g, hv, hs = K.energy_grad_hess(*self._args(s, terms), True)
        if self._with_contact(terms):  # the contact's blocks too, for hessian() to take
            E = self._add_contact(s, E, g, want_hess=True)[0]
        return E, g, hv, hs

    def strains(self, s) -> Strains:
        """The discrete strains of state ``s`` (the energy's own definitions)."""
        from der.kernels.reference import curvature_binormals, vertex_strains

        t, le, d1, d2 = K.material_frames(s.x, s.theta, s.u)
        kappa, twist = vertex_strains(t, d1, d2, s.theta, s.mref)
        return Strains(kappa, twist, le / self.lbar - 1.0, curvature_binormals(t), d1, d2, le)

    def moments(self, s, vertices=None):
        """(N, 3) the moments ``S r`` conjugate to each vertex's strains away from rest, ``r =
        (kappa_1 - kbar_1, kappa_2 - kbar_2, twist - mbar)``: bending moments and the twisting
        moment (integrated measures, over G J / L); only at ``vertices`` (an index array) if
        given, (len(vertices), 3)."""
        from der.kernels.reference import vertex_strains

        v = np.arange(self.n) if vertices is None else np.asarray(vertices)
        t, _, d1, d2 = K.material_frames(s.x, s.theta, s.u)
        e = (v - 1) % self.n
        kappa, twist = vertex_strains(np.stack([t[e], t[v]]), np.stack([d1[e], d1[v]]),
                                      np.stack([d2[e], d2[v]]),
                                      np.stack([s.theta[e], s.theta[v]]),
                                      np.stack([s.mref[e], s.mref[v]]))
        r = np.column_stack([kappa[1] - self.kbar[v], twist[1] - self.mbar[v]])
        return np.einsum("iab,ib->ia", self.S[v], r)

    # ---------------------------------------------------------------- Hessian
    def contact_blocks(self, s):
        """Hessian blocks (M, 12, 12) of the active contact pairs on their nodes (M, 4); None
        without contact or without an active pair."""
        if self.contact is None:
            return None
        _, _, H, nodes = self.contact.terms(s.x, True)
        return (H, nodes) if len(nodes) else None

    def hessian(self, s, hv, hs):
        """(ab, layout): the banded Hessian with the contact blocks and its dof layout (the
        folded :attr:`layout` when no contact pair is active: exactly :meth:`banded`; else a
        :class:`BandLayout` from the pairs)."""
        blocks = self.contact_blocks(s)
        if blocks is None:
            return self.banded(hv, hs), self.layout
        lay = BandLayout.with_pairs(self.stencils, blocks[1])
        return assembly.banded(self.stencils, hv, hs, lay, blocks), lay

    def banded(self, hv, hs):
        """Upper banded storage (bw + 1, 4N) of the permuted Hessian from local Hessians."""
        return assembly.banded(self.stencils, hv, hs)

    def csr(self, hv, hs):
        """The Hessian as a scipy CSR matrix in the natural dof order."""
        return assembly.csr(self.stencils, hv, hs)

    def rigid(self, s) -> RigidModes:
        """The rigid modes at state ``s``."""
        return RigidModes.at(s)

    def rigid_modes(self, s) -> np.ndarray:
        """Orthonormal basis (4N, 6) of the infinitesimal rigid motions at state ``s``."""
        return RigidModes.at(s).Q
