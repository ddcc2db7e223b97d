"""Continuation parameters: what ``lam`` is, and the model at each value of it.

A parameter gives :meth:`model_at` (the :class:`der.model.rod.RodModel` at ``lam``, a new
value for each ``lam``: nothing is assigned into a shared model), :meth:`dg_dlam` (the
derivative of the gradient in ``lam`` at fixed dofs, the bordered system's parameter column),
:meth:`energy_scale` (G J / L in joules at ``lam``), :meth:`value` (``lam`` in the scene key's
own units) and ``name`` (the scene key, or ``"bending"``).

- :class:`CurvatureParameter`: ``curvature.out_of_plane`` or ``curvature.in_plane``, the rest
  state redone by the rest kernel at each value (:meth:`der.model.rest.RestGeometry.rest`).
- :class:`BendingParameter`: the bending angle Theta, which enters through the loads'
  constraint rows only; the model is fixed.
- :class:`ModelParameter`: a section, material or ring key, the ring rebuilt at each value.

Units of a model parameter. The dofs are dimensionless (x/L, twist angles) and the energy is
U L/(G J) with the G J and L *of the current parameter value*: at fixed dofs it is a smooth
function of the parameter (through alpha = EI1/GJ, beta = EI2/GJ and EA L^2/GJ; for
``ring.edge_length`` with rounded corners also through the rest lengths and curvatures, r/L
changing), and since U in joules is that times G J/L > 0, the equilibria and their stability
are those of the physical ring. The natural curvatures are held at their dimensionless values
kappa L/(2 pi), so along ``ring.edge_length`` kappa itself scales with 1/L. The continuation
runs in a dimensionless ``lam = value / scale`` (``scale``: the section's other side for the
section keys, so a path in ``section.height`` runs in h/t; 1 for ``material.nu``; the start
value for ``ring.edge_length``), so that the default arclength steps suit every key.
"""
from __future__ import annotations

import math

import numpy as np

from der.model.rest import RestState

MODEL_PARAMS = ("section.height", "section.width", "material.nu", "ring.edge_length")
CURVATURE_PARAMS = ("curvature.out_of_plane", "curvature.in_plane")


class _Cache:
    """The last few values of a function of ``lam`` (a corrector and its dg/dlam revisit a
    handful)."""

    def __init__(self, size):
        self.size, self.d = size, {}

    def get(self, lam, make):
        hit = self.d.get(lam)
        if hit is None:
            hit = make(lam)
            if len(self.d) >= self.size:
                self.d.pop(next(iter(self.d)))
            self.d[lam] = hit
        return hit


class CurvatureParameter:
    """A natural curvature as the parameter: ``name`` one of :data:`CURVATURE_PARAMS`, the
    other curvature held at its value in ``curvature`` = (out_of_plane, in_plane)."""

    def __init__(self, model, name, curvature):
        if name not in CURVATURE_PARAMS:
            raise ValueError(f"{name}: not a curvature parameter ({', '.join(CURVATURE_PARAMS)})")
        self.base, self.name, self.curvature = model, name, tuple(curvature)
        self._k = 0 if name == "curvature.out_of_plane" else 1
        self._models = _Cache(8)

    def value(self, lam):
        return lam

    def curvatures(self, lam):
        """(out_of_plane, in_plane) at ``lam``."""
        c = list(self.curvature)
        c[self._k] = lam
        return tuple(c)

    def model_at(self, lam):
        return self._models.get(lam, lambda v: self.base.with_rest(
            self.base.ring.geometry.rest(*self.curvatures(v))))

    def dg_dlam(self, state, lam, h=1e-6):
        gp = self.model_at(lam + h).energy_grad(state)[1]
        gm = self.model_at(lam - h).energy_grad(state)[1]
        return (gp - gm) / (2 * h)

    def energy_scale(self, lam):
        return self.base.ring.energy_scale

    def edge_length(self, lam):
        """L (m) at ``lam``: the positions' unit."""
        return self.base.ring.L


class BendingParameter:
    """The bending angle Theta (radians) as the parameter: the model is fixed; Theta enters
    through the loads' constraint rows (:class:`der.solvers.continuation.constraints.Loads`)."""

    name = "bending"

    def __init__(self, model):
        self.base = model

    def value(self, lam):
        return lam

    def model_at(self, lam):
        return self.base

    def dg_dlam(self, state, lam):
        return np.zeros(4 * self.base.n)

    def energy_scale(self, lam):
        return self.base.ring.energy_scale

    def edge_length(self, lam):
        """L (m) at ``lam``: the positions' unit."""
        return self.base.ring.L


class ModelParameter:
    """The scene key ``key`` (one of :data:`MODEL_PARAMS`) as a continuation parameter of
    ``scene``'s model: the ring rebuilt at each value. ``model``: the model at the start (its
    contact and mesh carry over); needed for :meth:`model_at` and :meth:`dg_dlam`, not for the
    unit conversions."""

    def __init__(self, scene, key, scale=None, model=None):
        if key not in MODEL_PARAMS:
            raise ValueError(f"{key}: not a model parameter ({', '.join(MODEL_PARAMS)})")
        self.scene, self.name, self.base = scene, key, model
        if scale is None:
            scale = {"section.height": scene.section.width, "section.width": scene.section.height,
                     "material.nu": 1.0}.get(key, scene.ring.edge_length)
        self.scale = float(scale)
        # the rest geometry depends on the value only through r/L (ring.edge_length, rounded)
        self.stiffness_only = not (key == "ring.edge_length" and scene.ring.corners == "rounded")
        self._arrays = _Cache(16)
        self._models = _Cache(16)

    def value(self, lam):
        """The key's value (its own units) at the continuation parameter ``lam``."""
        return lam * self.scale

    def lam(self, value):
        return value / self.scale

    def arrays(self, lam):
        """The model arrays at ``lam``: dict of lbar, vlen, rest, ea, energy_scale."""
        return self._arrays.get(lam, self._build)

    def _build(self, lam):
        from der.model.ring import build_ring
        from der.scene import SceneError

        try:
            ring = build_ring(self.scene.with_values({self.name: self.value(lam)}))
        except (SceneError, ValueError):
            # outside the key's range (h <= 0, nu >= 0.5, ...): a model whose energy is NaN,
            # which the corrector refuses, so a path stops at the edge of the range
            return self._outside()
        return {"lbar": ring.lbar, "vlen": ring.vlen, "rest": ring.rest, "ea": ring.ea,
                "energy_scale": ring.energy_scale}

    def _outside(self):
        a = dict(next(iter(self._arrays.d.values())))
        r = a["rest"]
        a["rest"] = RestState(r.kbar, r.mbar, np.full_like(r.S, np.nan))
        a["ea"], a["energy_scale"] = np.full_like(a["ea"], np.nan), math.nan
        return a

    def model_at(self, lam):
        def make(v):
            a = self.arrays(v)
            if len(a["lbar"]) != self.base.n:
                raise ValueError(f"{self.name} = {self.value(v):g} changes the node count")
            return self.base.with_arrays(a["lbar"], a["vlen"], a["rest"], a["ea"])
        return self._models.get(lam, make)

    def energy_scale(self, lam):
        """G J / L in joules at ``lam``."""
        return self.arrays(lam)["energy_scale"]

    def edge_length(self, lam):
        """L (m) at ``lam``: the positions' unit (the value itself along ``ring.edge_length``)."""
        return self.value(lam) if self.name == "ring.edge_length" else self.scene.ring.edge_length

    def _step(self, lam):
        return 1e-3 * max(abs(lam), 1e-2)

    def d_stiffness(self, lam):
        """(dS/dlam, dea/dlam): central differences in ``lam`` of the rebuilt stiffnesses,
        Richardson-extrapolated (error O(h^4), h = 1e-3 |lam|): smooth functions of one scalar,
        so this is accurate to ~1e-11 relative."""
        h = self._step(lam)

        def diff(get, h):
            return (get(self.arrays(lam + h)) - get(self.arrays(lam - h))) / (2 * h)
        return tuple((4 * diff(get, h / 2) - diff(get, h)) / 3
                      for get in (lambda a: a["rest"].S, lambda a: a["ea"]))

    def dg_dlam(self, state, lam):
        """dg/dlam at fixed dofs. The energy is linear in the stiffnesses ``S`` and ``ea`` at a
        fixed rest geometry, so for the stiffness-only keys dg/dlam is the gradient of the
        energy with (dS/dlam, dea/dlam) in their place; otherwise (the rest geometry moving
        too) a central difference of the gradient, Richardson-extrapolated. The contact
        barrier does not depend on ``lam`` and has no part in it."""
        if not self.stiffness_only:
            def diff(h):
                gp = self.model_at(lam + h).energy_grad(state)[1]
                gm = self.model_at(lam - h).energy_grad(state)[1]
                return (gp - gm) / (2 * h)
            h = self._step(lam)
            return (4 * diff(h / 2) - diff(h)) / 3  # Richardson: O(h^4)
        m = self.model_at(lam)
        dS, dea = self.d_stiffness(lam)
        d = m.with_arrays(m.lbar, m.vlen, RestState(m.kbar, m.mbar, np.ascontiguousarray(dS)),
                          np.ascontiguousarray(dea))
        return d.energy_grad(state, terms=("stretch", "bend", "twist"))[1]  # contact: no lam
