"""Step control of the damped dynamics (:mod:`der.solvers.dynamics`): the :class:`Integrator`,
which sizes, retries and books the implicit steps of :mod:`der.solvers.dynamics_step`.

A step whose Newton solve fails (10 iterations, or not finite) is retried with a quarter of the
step. Accepted steps are sized by an estimate of the local error: the departure of ``D`` from
the extrapolation ``h v_n + h^2 a_n / 2`` (``a_n`` the previous step's mean acceleration), read
as the rotation of each edge (its transverse part over its length), so that the unresolved,
physically negligible axial and twist oscillations of the stiff rod do not set the step. The
step grows at most 2x, is shrunk if Newton needed many iterations, and is clipped to
``[dt_min, dt_max]`` and to land on the frame times.
"""
from __future__ import annotations

import math

import numpy as np

from der.solvers.dynamics_step import SCHEMES, scheme_alpha, take_step

ACCURACY = 2e-3      # default local error per step: edge rotation, rad


def _edge_rotation(D, s):
    """Largest edge rotation (rad) of the node increments in ``D`` at state ``s``."""
    dx = D.reshape(-1, 4)[:, :3]
    de = np.roll(dx, -1, axis=0) - dx
    t = s.t
    tr = de - np.einsum("ij,ij->i", de, t)[:, None] * t
    le = np.linalg.norm(np.roll(s.x, -1, axis=0) - s.x, axis=1)
    return float((np.linalg.norm(tr, axis=1) / le).max())


class Integrator:
    """Adaptive implicit time stepping of ``model`` from ``state`` at rest (dimensionless).

    ``t, state, v, elastic, kinetic, dissipated`` describe the current point; counters
    ``steps, rejected, newton_iterations`` the cost so far.
    """

    def __init__(self, model, mass, state, scheme="implicit-midpoint", damping=0.0, dt=1e-3,
                 dt_min=1e-9, dt_max=1.0, accuracy=ACCURACY, velocity=None,
                 twist_alpha=None, position_alpha=None):
        if scheme not in SCHEMES:
            raise ValueError(f"unknown scheme {scheme!r} (one of {', '.join(SCHEMES)})")
        self.model, self.mass, self.scheme, self.c = model, mass, scheme, float(damping)
        self.alpha = scheme_alpha(scheme, model.n, twist_alpha, position_alpha)
        self.mass_b = np.empty_like(mass)
        self.mass_b[model.pos] = mass
        self.dt, self.dt_min, self.dt_max, self.accuracy = dt, dt_min, dt_max, accuracy
        self.t = 0.0
        self.state = state
        self.v = np.zeros_like(mass) if velocity is None else np.array(velocity, float)
        self.elastic = model.energy(state)
        self.kinetic = self.kinetic_of(self.v)
        self.viscous = 0.0       # viscous dissipation so far
        self.numerical = 0.0     # numerical dissipation so far
        self.initial_total = self.elastic + self.kinetic
        self.vm = None           # mean velocity D / h of the last step
        self.last = None         # (start state, D) of the last step: its resolved state
        self.am = None           # its rate of change over the last two steps
        self.h_last = None
        self.steps = self.rejected = self.newton_iterations = self.shifted_steps = 0

    def kinetic_of(self, v):
        return 0.5 * float(v @ (self.mass * v))

    @property
    def dissipated(self):
        """Energy dissipated so far, viscous plus numerical."""
        return self.viscous + self.numerical

    @property
    def drift(self):
        """(U + K + dissipated) - (U0 + K0): zero for an exact energy balance (the midpoint
        family, to the Newton tolerance; by construction for backward Euler, whose numerical
        dissipation is inferred as the remainder)."""
        return self.elastic + self.kinetic + self.dissipated - self.initial_total

    @property
    def resolved_kinetic(self):
        """Kinetic energy of the last step's mean velocity ``D / h``: the motion the steps
        resolve. The end-point velocity of the midpoint family also carries the sawtooth of the
        stiff modes the step does not resolve (axial, element-scale bending: their end points
        alternate about the midpoint, and the family damps them only ~1e-2 / (w h)^2 per step),
        which keeps ``kinetic`` at ~1e-7 G J/L long after the ring has stopped moving. For
        backward Euler (``v = D / h``) this is ``kinetic``."""
        if self.vm is None:
            return self.kinetic
        return self.kinetic_of(self.vm)

    def resolved_state(self):
        """The state the last step resolves: its midpoint ``q_n + D / 2`` for the midpoint
        family (where its discrete gradient acts, the centre of the unresolved sawtooth), its
        end for backward Euler; the current state before the first step."""
        if self.last is None or self.alpha is None:
            return self.state
        s0, D = self.last
        return s0.moved(0.5 * D)

    def _predict(self, h):
        """Extrapolated ``D`` for a step ``h`` from the last two steps' mean velocities
        ``D / h``: these filter out the unresolved stiff oscillations (axial, twist) that the
        end-point velocities of the midpoint rule carry undamped."""
        if self.vm is None:
            return h * self.v
        p = h * self.vm
        if self.am is not None:
            p = p + 0.5 * h * (h + self.h_last) * self.am
        return p

    def step(self, t_stop=math.inf):
        """Advance by one accepted step, not beyond ``t_stop``. Returns the :class:`Step`, or
        one with ``ok = False`` if the step fell below ``dt_min``."""
        order = 3.0 if self.scheme == "implicit-midpoint" else 2.0
        while True:
            h = self.dt
            clipped = False
            if self.t + h >= t_stop * (1 - 1e-12):
                h, clipped = t_stop - self.t, True
            pred = self._predict(h)
            st = take_step(self.model, self.mass, self.mass_b, self.state, self.elastic, self.v,
                           h, self.c, self.alpha, pred)
            self.newton_iterations += st.iterations
            if not st.ok:
                self.rejected += 1
                self.dt = 0.25 * h
                if self.dt < self.dt_min:
                    st.reason = f"step below dt_min after {st.reason}"
                    return st
                continue
            factor_ = self._growth(st, pred, h, order)
            if factor_ is None:
                continue
            return self._accept(st, h, clipped, t_stop, factor_)

    def _growth(self, st, pred, h, order):
        """The factor of the next step from the local error estimate (``st.D`` against the
        prediction ``pred``) and Newton's effort; None when the error rejects the step (its
        retry's size then set)."""
        factor_ = 2.0
        if self.am is not None and self.accuracy:
            err = _edge_rotation(st.D - pred, self.state)
            grow = 0.9 * (self.accuracy / max(err, 1e-300)) ** (1 / order)
            factor_ = min(2.0, max(0.2, grow))
            if err > 4.0 * self.accuracy and h > self.dt_min * 1.0001:
                self.rejected += 1
                self.dt = max(factor_ * h, self.dt_min)
                return None
        if st.iterations > 6:
            factor_ = min(factor_, 0.7)
        elif st.iterations > 4:
            factor_ = min(factor_, 1.0)
        return factor_

    def _accept(self, st, h, clipped, t_stop, factor_):
        """Move to the end of the accepted step ``st`` of size ``h``: the next step's size, the
        mean velocities of the predictor, the energy books and the counters."""
        new = h * factor_ if not (clipped and factor_ >= 1.0) else max(self.dt, h * factor_)
        self.dt = min(max(new, self.dt_min), self.dt_max)
        vm = st.D / h
        if self.vm is not None:
            self.am = (vm - self.vm) / (0.5 * (h + self.h_last))
        self.vm, self.h_last = vm, h
        self.t = t_stop if clipped else self.t + h
        k1 = self.kinetic_of(st.v)
        if self.alpha is None:
            st.numerical = self.elastic + self.kinetic - st.energy - k1 - st.dissipated
        self.last = (self.state, st.D)
        self.state, self.v = st.state, st.v
        self.elastic, self.kinetic = st.energy, k1
        self.viscous += st.dissipated
        self.numerical += st.numerical
        self.steps += 1
        self.shifted_steps += st.shifted
        st.h = h
        return st
