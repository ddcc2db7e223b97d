"""The linear constraints of a continuation: the gauge of a free ring, or the bending loads.

Rows are :class:`der.model.assembly.ConstraintRow` values, local (a few dofs each) so that the
bordered matrix stays banded:

- :class:`Gauge`: node 0 pinned, edge 0 held to its direction at the start (its motion along the
  two normals ``normals`` pinned) and edge 0's twist angle pinned: translations and rotations of
  the free ring removed without dense rows;
- :class:`Loads`: node 0 pinned, and at each loaded edge the tangent kept along its original
  direction (two rows) and the material frame turned by ``Theta`` about it (one row,
  ``theta_j = theta0_j - Theta``: the paper's sense, that of the BVP's end condition in
  MODEL.md 3); the loads themselves remove the rotations.

A :class:`Problem` is a parameter (der.solvers.continuation.parameters) with its loads (or
none, and then a gauge fixed at the start of the continuation).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from der.model.assembly import ConstraintRow, dense_rows


def unit_normals(t):
    """Two unit vectors normal to the unit vector ``t`` and to each other."""
    a = np.array([1.0, 0, 0]) if abs(t[0]) < 0.9 else np.array([0, 1.0, 0])
    n1 = np.cross(t, a)
    n1 /= np.linalg.norm(n1)
    return n1, np.cross(t, n1)


_PINS = tuple(ConstraintRow(np.array([a]), np.array([1.0]), 0.0, 0.0, 0) for a in range(3))


def _direction_template(n, j, normals, node):
    """The fixed parts (dof indices, coefficients) of the rows that hold edge ``j``'s
    direction: its motion along each of ``normals`` pinned."""
    jn = (j + 1) % n
    idx = np.r_[4 * jn + np.arange(3), 4 * j + np.arange(3)]
    return [(idx, np.r_[nv, -nv], nv, j, jn, node) for nv in normals]


def _direction_rows(state, template):
    """The rows of a :func:`_direction_template` at ``state`` (their residuals ``-nv . e``)."""
    x = state.x
    return [ConstraintRow(idx, val, -float(nv @ (x[jn] - x[j])), 0.0, node)
            for idx, val, nv, j, jn, node in template]


def _memo(obj, n, make):
    """``make()`` once per (frozen) ``obj`` and node count ``n``."""
    memo = obj.__dict__.setdefault("_rows_memo", {})
    if n not in memo:
        memo[n] = make()
    return memo[n]


_ONE = np.array([1.0])
_TWIST_PIN = ConstraintRow(np.array([3]), _ONE, 0.0, 0.0, 0)


@dataclass(frozen=True)
class Gauge:
    """The gauge of a free ring: edge 0's direction at the start, and its two normals."""

    normals: tuple

    @classmethod
    def of(cls, state):
        t = state.x[1] - state.x[0]
        return cls(unit_normals(t / np.linalg.norm(t)))

    @property
    def tangent(self):
        return np.cross(*self.normals)

    def rows(self, state):
        return [*_PINS, *_direction_rows(state, self._template(state.n)), _TWIST_PIN]

    def _template(self, n):
        return _memo(self, n, lambda: _direction_template(n, 0, self.normals, 0))


@dataclass(frozen=True)
class Loads:
    """Bending loads: at each edge of ``edges`` the tangent is held along its original direction
    ``t0`` and the material frame is turned by ``Theta`` about it."""

    edges: tuple
    t0: np.ndarray      # (k, 3)
    theta0: np.ndarray  # (k,) twist angle of each loaded edge at Theta = 0

    @classmethod
    def at(cls, state, edges):
        """Loads on ``edges`` of ``state`` (its tangents and twist angles there)."""
        t = np.array([state.x[(j + 1) % state.n] - state.x[j] for j in edges])
        t /= np.linalg.norm(t, axis=1)[:, None]
        return cls(edges=tuple(edges), t0=t, theta0=np.array([state.theta[j] for j in edges]))

    @cached_property
    def normals(self):
        """(k, 2, 3) two unit normals to each ``t0``."""
        return np.array([unit_normals(t) for t in self.t0])

    def rows(self, state, theta, clam):
        """The rows at the bending angle ``theta`` (``clam`` = d theta / d lam: -1 when ``lam``
        is Theta, 0 when Theta is held)."""
        rows = list(_PINS)
        for k, (template, twist) in enumerate(self._templates(state.n)):
            rows += _direction_rows(state, template)
            # the paper's sense (MODEL.md 3, the BVP's end quaternion): the section turns by
            # -Theta about the edge's tangent in the ring's traversal direction
            j = self.edges[k]
            rows.append(ConstraintRow(twist, _ONE, self.theta0[k] - theta - state.theta[j],
                                      clam, j))
        return rows

    def _templates(self, n):
        return _memo(self, n, lambda: [(_direction_template(n, j, self.normals[k], j),
                                        np.array([4 * j + 3])) for k, j in enumerate(self.edges)])


class Problem:
    """Equilibria of a ring as a function of one parameter ``lam``: ``parameter`` (its
    ``model_at``, ``dg_dlam``, ``energy_scale``, ``name``) and the ``loads`` (or None: a free
    ring, whose gauge the continuation fixes). ``theta_fixed``: Theta held while continuing in
    a curvature with loads applied."""

    def __init__(self, parameter, loads=None, theta_fixed=0.0):
        self.parameter, self.loads, self.theta_fixed = parameter, loads, theta_fixed
        self.param = parameter.name
        self.base = parameter.base
        self.ring = self.base.ring
        self.nd = 4 * self.base.n

    @classmethod
    def curvature(cls, model, param, curvature, loads=None):
        """Continuation in a natural curvature (der.solvers.continuation.CurvatureParameter)."""
        from der.solvers.continuation.parameters import CurvatureParameter

        return cls(CurvatureParameter(model, param, curvature), loads)

    @classmethod
    def bending(cls, model, loads):
        """Continuation in the bending angle Theta under ``loads``."""
        from der.solvers.continuation.parameters import BendingParameter

        return cls(BendingParameter(model), loads)

    @property
    def bending_angle(self):
        return self.param == "bending"

    def model_at(self, lam):
        return self.parameter.model_at(lam)

    def energy(self, state, lam):
        return self.model_at(lam).energy(state)

    def energy_scale(self, lam):
        """G J / L in joules at ``lam``."""
        return self.parameter.energy_scale(lam)

    def dg_dlam(self, state, lam):
        return self.parameter.dg_dlam(state, lam)

    def constraints(self, state, lam, gauge=None):
        """The rows at (state, lam): the loads' (Theta = ``lam`` when bending) or the gauge's."""
        if self.loads is None:
            return gauge.rows(state)
        if self.bending_angle:
            return self.loads.rows(state, lam, -1.0)
        return self.loads.rows(state, self.theta_fixed, 0.0)

    def load_rows(self, state, lam):
        """The loads' own rows (the node-0 pins left out: those are rigid modes)."""
        return self.constraints(state, lam)[3:]

    def dense_rows(self, rows):
        return dense_rows(rows, self.nd)
