"""The self-contact barrier of a ring as a term of its energy (:class:`ContactModel`, for
:class:`der.model.rod.RodModel`'s ``contact``), built on :mod:`der.analysis.contact`.

Pairs: edge-edge (IPC's mollifier, zero for parallel edges, weight ``lbar_i lbar_j``) and
node-edge (weight ``vlen_k lbar_j``), more than ``skip = max(2, ceil(3 (d + dhat) / min lbar))``
edges apart (fixed, so the pairs considered never change with the state). Units: lengths / L,
energies / (G J / L).

The pair list (a Verlet list). The pairs are searched within ``R = (1 + SKIN) (d + dhat)`` at a
reference state ``x_r`` and the list is kept while no node is more than ``(R - d - dhat) / 2``
from ``x_r``: a segment distance moves by at most twice the largest node displacement, so every
pair within ``d + dhat`` at ``x`` (every pair whose barrier is not zero) is in the list, and
the energy, gradient and Hessian are those of a search at ``x`` itself. The same list bounds
the smallest distance from below (the list's smallest distance at ``x``, or ``R`` less twice
the displacement) and serves the step bound of a step too short to bring any other pair within
``d``. Far from contact (the smallest distance at a reference state, less twice the largest node
displacement since, at least ``d + dhat``) no pair is searched at all.

A ring of at most ``SMALL_RING`` edges (a coarse level of the multilevel start, or a coarse
mesh) gets the smallest distance and the step bound over all its pairs at once instead
(:func:`der.kernels.contact.ring_min_distance`, :func:`der.kernels.contact.ring_additive_ccd`):
there the pairs a few edges apart along the rod set the smallest distance, and a coarse step
moves the nodes by more than it, so a bound kept from a reference state would be renewed at
nearly every trial state. Its ``searches`` count only the pair lists made.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from der.analysis.contact import (close_pairs, close_point_edge_pairs, contact_terms,
                                  edge_pair_nodes, max_step_before_contact, mollifier_eps,
                                  point_edge_nodes, self_contact)

SKIN = 1.0  # the pair list's radius is (1 + SKIN) (d + dhat)
SMALL_RING = 128  # up to this many edges the bounds are exact, over all pairs (kernels)
SAFE = 1 + 1e-12  # relative margin on the bounds (round-off of the displacements)


def _layer_pressure(d, dhat, gap, kappa=1.0, samples=4001):
    """Line pressure between two parallel straight layers at gap ``gap`` of the node-edge
    barrier summed as a double integral (pair weight ``ds ds'``, both layers' nodes), for
    stiffness ``kappa``: ``-dE/dD`` per unit length, ``D = d + gap``."""
    D = d + gap
    smax = np.sqrt(max((d + dhat) ** 2 - D ** 2, 0.0))
    s = np.linspace(-smax, smax, samples)
    r = np.sqrt(D * D + s * s)
    g = r - d
    h = g - dhat
    inside = g < dhat
    b1 = np.where(inside, -(2.0 * h * np.log(np.where(inside, g, dhat) / dhat) + h * h / g), 0.0)
    return float(-2.0 * kappa * np.trapezoid(b1 * D / r, s))


def max_displacement(x, xr):
    """The largest node displacement ``max_k |x_k - xr_k|`` (a kernel)."""
    from der.kernels.contact import max_displacement as kernel

    return float(kernel(np.ascontiguousarray(x, dtype=float), xr))


@dataclass(frozen=True)
class PairList:
    """The pairs within ``radius`` at the reference state ``x``: edge-edge pairs' nodes ``ee``
    (sorted by edges), then all pairs (edge-edge, then node-edge) with weights and mollifier
    thresholds, as :func:`der.analysis.contact.contact_terms` takes them."""

    x: np.ndarray
    radius: float
    ee: np.ndarray
    nodes: np.ndarray
    weight: np.ndarray
    eps: np.ndarray

    def lower_bound(self, x, disp):
        """The smallest edge-edge distance at ``x`` (``disp`` from the reference) or less."""
        from der.kernels.contact import quad_distances

        far = self.radius - 2.0 * disp * SAFE
        return min(float(quad_distances(x, self.ee).min()), far) if len(self.ee) else far


class ContactModel:
    """The self-contact barrier of a ring (module docstring). The stiffness is scaled so that two
    parallel layers at the gap ``dhat / 4`` press on each other with the line pressure
    ``stiffness`` (G J / L^2)."""

    def __init__(self, lbar, vlen, thickness, activation, stiffness):
        self.lbar = np.ascontiguousarray(lbar, dtype=float)
        self.vlen = np.ascontiguousarray(vlen, dtype=float)
        self.n = len(self.lbar)
        self.d, self.dhat, self.stiffness = float(thickness), float(activation), float(stiffness)
        self.skip = max(2, int(np.ceil(3 * (self.d + self.dhat) / self.lbar.min())))
        self.kappa = self.stiffness / _layer_pressure(self.d, self.dhat, 0.25 * self.dhat)
        self._ref = None  # (x, smallest distance there): see lower_bound
        self._small = None  # (x, smallest distance there) of a small ring's last lower_bound
        self._list = None  # the PairList
        self._last = None  # (x, terms): energy, gradient and (or None) blocks at one x
        self.searches = 0  # pair searches (self_contact or a new list) so far

    @classmethod
    def from_ring(cls, ring, spec):
        """From a built ring and a :class:`der.scene.specs.ContactSpec` (metres)."""
        return cls(ring.lbar, ring.vlen, spec.thickness / ring.L, spec.activation / ring.L,
                   spec.stiffness)

    def pairs(self, x, radius=None):
        """(nodes (M, 4), weight (M,), eps_x (M,)) of the pairs within ``radius`` (default
        ``d + dhat``) at ``x``."""
        n, r = self.n, self.d + self.dhat if radius is None else radius
        i, j, _ = close_pairs(x, r, self.skip)
        k, e, _ = close_point_edge_pairs(x, r, self.skip)
        nodes = np.concatenate([edge_pair_nodes(n, i, j), point_edge_nodes(n, k, e)])
        weight = np.concatenate([self.lbar[i] * self.lbar[j], self.vlen[k] * self.lbar[e]])
        eps = np.concatenate([mollifier_eps(self.lbar, i, j), np.zeros(len(k))])
        return nodes, weight, eps

    def _new_list(self, x):
        r = (1.0 + SKIN) * (self.d + self.dhat)
        nodes, w, eps = self.pairs(x, r)
        ee = np.ascontiguousarray(nodes[nodes[:, 0] != nodes[:, 1]])  # edge-edge rows
        self.searches += 1
        self._list = PairList(np.array(x, dtype=float), r, ee, nodes, w, eps)
        return self._list

    def _valid_list(self, x):
        """(the pair list, the displacement from its reference) if it holds at ``x``, else
        (None, 0)."""
        pl = self._list
        if pl is None or pl.x.shape != x.shape:
            return None, 0.0
        disp = max_displacement(x, pl.x)
        if 2.0 * disp * SAFE > pl.radius - self.d - self.dhat:
            return None, 0.0
        return pl, disp

    def lower_bound(self, x):
        """A lower bound of the smallest distance at ``x`` between edges more than ``skip``
        apart: from the pair list where it holds; else the smallest distance at a reference
        state less twice the largest node displacement from it (a segment distance moves by at
        most that); the reference is renewed at ``x`` (one :func:`self_contact`) when that
        bound comes within ``d + dhat``, and a pair list is made there if the distance is within
        the list's radius. A ring of at most ``SMALL_RING`` edges (a coarse level) gets the
        smallest distance itself, over all pairs (:func:`der.kernels.contact.ring_min_distance`):
        there the pairs a few edges apart along the rod set the reference's distance, and a
        coarse step moves the nodes by more than it, so the bound from a reference would be
        renewed at nearly every trial state."""
        if self.n <= SMALL_RING:
            from der.kernels.contact import ring_min_distance

            x = np.ascontiguousarray(x, dtype=float)
            last = self._small
            if last is not None and np.array_equal(last[0], x):  # the terms, then the step
                return last[1]
            dmin = float(ring_min_distance(x, self.skip)[0])
            self._small = (x.copy(), dmin)
            return dmin
        pl, disp = self._valid_list(x)
        if pl is not None:
            return pl.lower_bound(x, disp)
        if self._ref is not None and self._ref[0].shape == x.shape:
            xr, dr = self._ref
            lb = dr - 2.0 * max_displacement(x, xr) * SAFE
            if lb >= self.d + self.dhat:
                return lb
        dmin = float(self.min_distance(x)[0])
        self.searches += 1
        self._ref = (np.array(x, dtype=float), dmin)
        if dmin < (1.0 + SKIN) * (self.d + self.dhat):
            self._new_list(x)
        return dmin

    def terms(self, x, want_hess=False):
        """(energy, gradient (N, 3), Hessian blocks (M, 12, 12), nodes (M, 4)) at ``x``, only
        the pairs whose barrier is active; without ``want_hess`` the blocks are not computed
        (a trial state's energy and gradient cost a fraction of them) and (energy, gradient,
        None, None) is returned. The energy is ``inf`` if a gap is not positive. Far from
        contact (:meth:`lower_bound` at least ``d + dhat``, where every barrier is exactly
        zero) no pair is evaluated, and the blocks are empty arrays either way. The last
        state's terms are kept (e.g. a gradient, then the blocks at the same state)."""
        x = np.ascontiguousarray(x, dtype=float)
        if self.lower_bound(x) >= self.d + self.dhat:
            return 0.0, np.zeros((self.n, 3)), np.zeros((0, 12, 12)), np.zeros((0, 4), np.int64)
        last = self._last
        if (last is not None and (not want_hess or last[1][2] is not None)
                and np.array_equal(last[0], x)):
            E, g, H, nodes = last[1]
            return (E, g.copy(), H, nodes) if want_hess else (E, g.copy(), None, None)
        pl = self._valid_list(x)[0] or self._new_list(x)
        E, g, H = contact_terms(x, pl.nodes, self.d, self.dhat, self.kappa, pl.weight, pl.eps,
                                want_hess)
        if want_hess:
            keep = np.any(H != 0.0, axis=(1, 2))
            H, nodes = H[keep], pl.nodes[keep]
        else:
            H = nodes = None
        self._last = (x.copy(), (E, g.copy(), H, nodes))
        return E, g, H, nodes

    def energy(self, x):
        return self.terms(x, False)[0]

    def pieces(self, x, xref):
        """The active pairs at ``x`` (:meth:`terms`' nodes) and how many of them are on
        another piece of the barrier than at ``xref`` (:func:`der.kernels.contact.pair_types`:
        distance type, the ends it fixes, the mollifier's side; where the barrier is only C1)
        or were out of reach there (where it is C2, but its second derivative rises from zero
        at a rate ``kappa / dhat``, on the path's scale as sharp as a kink): (nodes (M, 4), the
        count)."""
        from der.kernels.contact import pair_types

        nodes = self.terms(x, True)[3]
        if not len(nodes):
            return nodes, 0
        eps = self._eps_of(nodes)
        a = pair_types(np.ascontiguousarray(x, dtype=float), nodes, eps, self.d, self.dhat)
        b = pair_types(np.ascontiguousarray(xref, dtype=float), nodes, eps, self.d, self.dhat)
        ty = a[:, 0].astype(int)
        same = (ty == b[:, 0]) & (a[:, 3] == b[:, 3]) & (b[:, 4] == 1.0)
        # the parameters a type fixes at an end: sigma but for TYPE_EP and EE, tau but for PE, EE
        same &= (a[:, 1] == b[:, 1]) | (ty == 2) | (ty == 3)
        same &= (a[:, 2] == b[:, 2]) | (ty == 1) | (ty == 3)
        return nodes, int((~same).sum())

    def _eps_of(self, nodes):
        """The mollifier thresholds of pairs given by their nodes (0 for node-edge pairs)."""
        from der.analysis.contact import mollifier_eps

        ee = nodes[:, 0] != nodes[:, 1]
        eps = np.zeros(len(nodes))
        eps[ee] = mollifier_eps(self.lbar, nodes[ee, 0], nodes[ee, 2])
        return eps

    def terms_continued(self, x, xref):
        """(energy, gradient, Hessian blocks, nodes) at ``x`` as :meth:`terms`, of the barrier
        continued smoothly from the pieces its pairs are on at ``xref``
        (:func:`der.kernels.contact.barrier_terms_typed`): across a kink of the barrier (a pair
        whose closest point passes an end of an edge, or whose mollifier's threshold is crossed,
        where the barrier is only C1) the one-sided terms from ``xref``'s side; pairs out of reach
        at ``xref`` are left out."""
        from der.kernels.contact import barrier_terms_typed, pair_types

        x = np.ascontiguousarray(x, dtype=float)
        if self.lower_bound(x) >= self.d + self.dhat:
            return 0.0, np.zeros((self.n, 3)), np.zeros((0, 12, 12)), np.zeros((0, 4), np.int64)
        pl = self._valid_list(x)[0] or self._new_list(x)
        types = pair_types(np.ascontiguousarray(xref, dtype=float), pl.nodes, pl.eps, self.d,
                           self.dhat)
        E, g, H = barrier_terms_typed(x, pl.nodes, self.d, self.dhat, self.kappa, pl.weight,
                                      pl.eps, types, True)
        keep = np.any(H != 0.0, axis=(1, 2))
        return E, g, H[keep], pl.nodes[keep]


    def min_distance(self, x):
        """(smallest segment distance between edges more than ``skip`` apart, its pair)."""
        _, dmin, pair = self_contact(x, self.d, self.skip)
        return dmin, pair

    def max_step(self, x, dx):
        """A step fraction in [0, 1] along ``x + t dx`` (positions) keeping every gap positive:
        1 at once when no distance can fall by the step's ``2 max |dx|`` to ``d``; from the
        pair list when the step cannot bring a pair outside it within ``d``; else
        :func:`der.analysis.contact.max_step_before_contact`; for a ring of at most
        ``SMALL_RING`` edges, the same additive CCD over all pairs at once
        (:func:`der.kernels.contact.ring_additive_ccd`)."""
        x = np.ascontiguousarray(x, dtype=float)
        dx = np.asarray(dx, dtype=float)
        vmax = float(np.sqrt((dx ** 2).sum(1).max()))
        if self.lower_bound(x) - self.d > 2.0 * vmax * SAFE:
            return 1.0
        rel = np.ascontiguousarray(dx - dx.mean(axis=0))  # a translation changes no distance
        if self.n <= SMALL_RING:
            from der.kernels.contact import ring_additive_ccd

            return float(ring_additive_ccd(x, rel, self.skip, self.d, 0.1, 1000))
        pl, disp = self._valid_list(x)
        vrel = float(np.sqrt((rel ** 2).sum(1).max()))
        if pl is None or (self.d + 2.0 * vrel) * SAFE >= pl.radius - 2.0 * disp * SAFE:
            return max_step_before_contact(x, dx, self.d, self.skip)
        return _list_step(x, rel, vrel, pl.ee, self.d)


def _list_step(x, rel, vrel, ee, d):
    """:func:`der.analysis.contact.max_step_before_contact` of a step ``rel`` (its translation
    removed, ``vrel`` its largest node displacement) on the edge pairs ``ee`` (M, 4) that
    contain every pair within ``d + 2 vrel`` at ``x``: the same pairs, the same bound."""
    from der.kernels.contact import additive_ccd, quad_distances

    if vrel == 0.0 or not len(ee):
        return 1.0
    dist = quad_distances(x, ee)
    near = dist < (d + 2.0 * vrel) * SAFE
    if not near.any():
        return 1.0
    if np.any(dist[near] <= d):
        return 0.0
    return float(additive_ccd(x, rel, np.ascontiguousarray(ee[near]), float(d), 0.1, 1000))
