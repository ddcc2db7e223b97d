"""One implicit time step of the damped dynamics (:mod:`der.solvers.dynamics`): the schemes and
the Newton solve for the step's increment.

Schemes (``dynamics.scheme``). With ``D = q_{n+1} - q_n`` and ``h`` the step:

- ``"implicit-midpoint"`` (default): an energy-consistent midpoint family. Per dof
  ``D = h ((1 - alpha) v_n + alpha v_{n+1})`` and ``M (v_{n+1} - v_n) / h = -gbar - c M D / h``,
  where ``gbar`` is Gonzalez's discrete gradient in the mass metric, ``gbar = g + [(U_{n+1} - U_n
  - g . D) / (D . M D)] M D`` with ``g = grad U(q_n + D/2)``. Since ``gbar . D = U_{n+1} - U_n``
  exactly, every step satisfies, for any step size and to the Newton tolerance,

      U_{n+1} + K_{n+1} = U_n + K_n - c (D . M D) / h
                          - (v_{n+1} - v_n) . (alpha - 1/2) M (v_{n+1} - v_n)

  (viscous and numerical dissipation, both >= 0 and both booked: ``dissipated`` is their sum and
  the drift ``U + K + dissipated - U_0`` is zero to ~1e-9). Positions use ``alpha = 0.51``
  (``POSITION_ALPHA``): the midpoint rule (1/2) plus 1e-2. At exactly 1/2 a mode the step does
  not resolve becomes an undamped sawtooth whose mean velocity ``D / h`` is zero, so even the
  viscous term cannot damp it (the square's snap then never comes to rest, K ~ 3e-3 G J/L at
  0.8 s, and takes 3x the steps); 0.51 removes it at 4 % per step, while a resolved mode of
  frequency w loses only ~1e-2 w^2 h of its energy per unit time (<2 % of the viscous loss for
  the snap). Twist dofs use ``alpha = 1`` by default
  (``TWIST_ALPHA``): their rotary inertia is ~1e-5 of the translational one, their frequencies
  ~1e4 times the snap's; at ``alpha = 1/2`` the impulsive release leaves them ringing undamped
  (the midpoint rule maps an unresolved mode onto a sawtooth), which stalls Newton; at 1 they
  follow quasi-statically and the energy they take is booked as numerical dissipation (about a
  tenth of the released energy in the square's snap). ``twist_alpha = position_alpha = 1/2``
  gives the purely conservative scheme (the conservation test). The plain midpoint rule
  conserves only quadratic energies; with the stiff nonlinear stretching of a nearly
  inextensible rod it drifts.
- ``"backward-euler"``: ``D = h v_{n+1}``,
  ``M (v_{n+1} - v_n) / h = -grad U(q_n + D) - c M v_{n+1}``,
  the minimiser of the incremental potential ``|D - h v_n|^2_M / (2 h^2) + c |D|^2_M / (2 h) +
  U(q_n + D)``. First order, unconditionally dissipative (its numerical dissipation, inferred
  as the remainder of the balance, is large: ~60 % of the square's snap energy at damping
  50/s). Fast and robust at large steps: used by :func:`der.solvers.dynamics.dynamic_relax`.

Each step is a Newton solve for ``D`` with the banded Cholesky of ``a M + w H`` (``a = 2/h^2 +
c/h``, ``w = 1/2`` for the midpoint; ``1/h^2 + c/h`` and 1 for backward Euler); if that is not
positive definite the shifted factor ``+ tau M`` of :func:`der.solvers.newton.factor` is used.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import LinAlgError, cholesky_banded

from der.solvers.newton import _solve, factor

SCHEMES = ("implicit-midpoint", "backward-euler")
NEWTON_XTOL = 1e-10  # Newton converged when the largest increment is below this (L units, rad)
MAX_NEWTON = 10
TWIST_ALPHA = 1.0    # alpha of the twist dofs in the midpoint family (0.5: conservative)
POSITION_ALPHA = 0.51  # alpha of the positions: 1/2 + 1e-2 damps unresolved modes (see doc)


@dataclass
class Step:
    """An accepted (or attempted) time step."""

    ok: bool
    state: object = None     # RodState at the end
    D: np.ndarray = None     # q_{n+1} - q_n
    v: np.ndarray = None     # velocity at the end (dimensionless)
    energy: float = math.nan  # U_{n+1}
    dissipated: float = 0.0   # viscous dissipation of the step (numerical: see below)
    iterations: int = 0
    shifted: bool = False     # the Jacobian needed a shift
    reason: str = ""
    numerical: float = 0.0    # numerical dissipation of the step (midpoint family, exact)
    h: float = 0.0


def scheme_alpha(scheme, n_nodes, twist_alpha=None, position_alpha=None):
    """Per-dof weight ``alpha`` (4N,) of the end-point velocity in ``D = h ((1 - alpha) v_n +
    alpha v_{n+1})``: 1/2 (energy conserving) on positions and ``twist_alpha`` on the twist
    dofs for ``"implicit-midpoint"``; None for ``"backward-euler"``."""
    if scheme == "backward-euler":
        return None
    twist_alpha = TWIST_ALPHA if twist_alpha is None else twist_alpha
    position_alpha = POSITION_ALPHA if position_alpha is None else position_alpha
    al = np.full((n_nodes, 4), float(position_alpha))
    al[:, 3] = twist_alpha
    return al.ravel()


def _in_layout(lay, v):
    """``v`` (dof order) in the banded order of the layout ``lay``."""
    out = np.empty_like(v)
    out[lay.pos] = v
    return out


def _reaches_contact(model, s0, D):
    """Whether the straight path ``s0 -> s0 + D`` (positions) would close a contact gap."""
    if model.contact is None:
        return False
    return model.contact.max_step(s0.x, D.reshape(-1, 4)[:, :3]) < 1.0


class _Failed(Exception):
    """A Newton iteration of a step that cannot go on; its message is the step's reason."""


@dataclass
class _Point:
    """The state ``se`` where a Newton iterate evaluates the model: energy, gradient and the
    local Hessians (``hv``, ``hs``) there."""

    state: object
    energy: float
    g: np.ndarray
    hv: object
    hs: object


def _evaluate(model, se) -> _Point:
    return _Point(se, *model.local_hessians(se))


@dataclass
class _StepSystem:
    """What one step from ``(s0, v0)`` of size ``h`` solves: the scheme (``alpha`` per dof, None
    for backward Euler), the mass (dof and banded order), the damping ``c`` and the step's
    diagonal ``a`` (per dof for the midpoint family; ``a_b`` in banded order)."""

    model: object
    mass: np.ndarray
    mass_b: np.ndarray
    s0: object
    U0: float
    v0: np.ndarray
    h: float
    c: float
    alpha: np.ndarray | None
    a: object = field(init=False)
    a_b: object = field(init=False)

    def __post_init__(self):
        h, c = self.h, self.c
        if self.mid:
            self.a = 1.0 / (self.alpha * h * h) + c / h           # (4N,)
            self.a_b = np.empty_like(self.a)
            self.a_b[self.model.pos] = self.a
        else:
            self.a = 1.0 / (h * h) + c / h
            self.a_b = self.a

    @property
    def mid(self) -> bool:
        return self.alpha is not None

    @property
    def w(self) -> float:
        """Where the Hessian is taken along ``D``: the midpoint (1/2) or the end (1)."""
        return 0.5 if self.mid else 1.0

    def potential(self, D, U):
        """Backward Euler's incremental potential at ``D`` (``U`` the energy there)."""
        r = D - self.h * self.v0
        mass, h = self.mass, self.h
        return 0.5 * (r @ (mass * r)) / h ** 2 + 0.5 * self.c * (D @ (mass * D)) / h + U

    def residual(self, D, g):
        """The step's residual at ``D`` (``g`` the gradient at its evaluation point) and the
        discrete-gradient coefficient ``gam`` (0 for backward Euler)."""
        mass, h, v0 = self.mass, self.h, self.v0
        gam = 0.0
        if not self.mid:
            return self.a * (mass * D) - (mass * v0) / h + g, gam
        # Gonzalez's discrete gradient: gbar = g(mid) + gam M D
        U1 = self.model.energy(self.s0.moved(D))
        dMd = D @ (mass * D)
        num = U1 - self.U0 - g @ D
        if dMd > 0 and abs(num) > 1e3 * np.finfo(float).eps * (abs(self.U0) + abs(U1)):
            gam = num / dMd
        return mass * (D - h * v0) / (self.alpha * h * h) + (self.c / h + gam) * (mass * D) + g, gam

    def _band(self, pt):
        """The banded Hessian at ``pt`` with its layout (with contact: its blocks, in their
        layout), and the step's diagonal ``a`` and the mass in that layout's order."""
        model = self.model
        ab, lay = model.hessian(pt.state, pt.hv, pt.hs)
        if lay is model:
            return ab, lay, self.a_b, self.mass_b
        return ab, lay, (_in_layout(lay, self.a) if self.mid else self.a), _in_layout(lay,
                                                                                     self.mass)

    def direction(self, pt, gam, R):
        """The Newton direction ``d`` for the residual ``R`` and whether the matrix needed a
        shift; raises :class:`_Failed` when no factor or no finite direction is found."""
        ab, lay, al, ml = self._band(pt)
        if self.w != 1.0:
            ab *= self.w
        ab[-1] += np.maximum(al + gam, 0.5 * al) * ml
        shifted = False
        try:
            cf = cholesky_banded(ab, lower=False, check_finite=False)
        except LinAlgError:
            try:
                cf, _, _ = factor(ab, 0.0, metric=ml)
            except LinAlgError:
                raise _Failed("no positive definite shift") from None
            shifted = True
        d = -_solve(lay, cf, R)
        if not np.all(np.isfinite(d)):
            raise _Failed("not finite")
        return d, shifted

    def backtrack(self, D, d, phi):
        """Backward Euler's line search on its incremental potential from ``D`` along ``d``:
        (step length, new D, its potential, its evaluation point)."""
        step = 1.0
        for _ in range(8):
            Dn = D + step * d
            if _reaches_contact(self.model, self.s0, Dn):
                step *= 0.5
                continue
            pt = _evaluate(self.model, self.s0.moved(Dn))
            phin = self.potential(Dn, pt.energy)
            if np.isfinite(phin) and phin <= phi + 1e-12 * abs(phi):
                return step, Dn, phin, pt
            step *= 0.5
        raise _Failed("line search failed")

    def accepted(self, D, pt, iterations, shifted) -> Step:
        """The step ending at ``D`` (``pt``: the last evaluation point), its energy books."""
        mass, h, v0 = self.mass, self.h, self.v0
        if self.mid:
            alpha = self.alpha
            s1 = self.s0.moved(D)
            U1 = self.model.energy(s1)
            v1 = (D / h - (1.0 - alpha) * v0) / alpha
            dv = v1 - v0
            numerical = float(dv @ ((alpha - 0.5) * mass * dv))
        else:
            s1, U1, v1 = pt.state, pt.energy, D / h
            numerical = 0.0   # not known in closed form: it shows as the drift
        viscous = self.c * (D @ (mass * D)) / h
        return Step(True, s1, D, v1, U1, viscous, iterations, shifted, numerical=numerical)


def take_step(model, mass, mass_b, s0, U0, v0, h, c, alpha, guess, max_newton=MAX_NEWTON,
              xtol=NEWTON_XTOL) -> Step:
    """One implicit step of size ``h`` (dimensionless) from ``(s0, v0)`` with energy ``U0``.

    ``alpha`` (4N,) selects the energy-consistent midpoint family (see :func:`scheme_alpha`;
    residual ``M (D - h v_n) / (alpha h^2) + gbar + c M D / h``), None backward Euler.
    ``mass_b`` is ``mass`` in the banded (permuted) order; ``guess`` the initial ``D``.
    Backward Euler globalises Newton by backtracking on its incremental potential (needed for
    the large steps of dynamic relaxation); the midpoint family uses plain Newton (its steps
    are physical and small) and relies on retrying smaller steps.
    """
    sy = _StepSystem(model, mass, mass_b, s0, U0, v0, h, c, alpha)
    D = np.array(guess, dtype=float)
    shifted = False
    prev = math.inf
    pt = _evaluate(model, s0.moved(sy.w * D))
    phi = 0.0 if sy.mid else sy.potential(D, pt.energy)
    for it in range(1, max_newton + 1):
        try:
            R, gam = sy.residual(D, pt.g)
            if not np.all(np.isfinite(R)):
                raise _Failed("not finite")
            d, shifted_now = sy.direction(pt, gam, R)
            shifted = shifted or shifted_now
            if sy.mid:
                step = 1.0
                D = D + d
                if _reaches_contact(model, s0, D):
                    raise _Failed("the step reaches a contact")
                pt = _evaluate(model, s0.moved(sy.w * D))
            else:
                step, D, phi, pt = sy.backtrack(D, d, phi)
        except _Failed as e:
            return Step(False, iterations=it, reason=str(e))
        dn = step * float(np.abs(d).max())
        if dn <= xtol or (dn < 1e-8 and dn > 0.5 * prev):  # converged, or at round-off
            break
        prev = dn
    else:
        return Step(False, iterations=max_newton, reason=f"Newton: increment {dn:.1e}")
    return sy.accepted(D, pt, it, shifted)
