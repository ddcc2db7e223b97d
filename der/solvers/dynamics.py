"""Implicit damped dynamics of a ring, and dynamic relaxation.

Equations of motion, dimensionless. Positions are ``x / L``, energies ``U L / (G J)``, time
``tau = t / T`` with ``T = L^2 sqrt(rho A / (G J))``. Then the kinetic energy (in ``G J / L``) is
``K = qdot . M qdot / 2`` with the lumped, diagonal mass ``M`` (:func:`lumped_mass`): a node's
three position dofs carry its Voronoi length ``vlen_p`` (``rho A vlen_p L`` in kg), an edge's twist
dof carries ``lbar_j (t^2 + h^2) / (12 L^2)`` (the polar moment ``rho A (t^2 + h^2) / 12`` per
unit length times the edge length). Viscous damping is mass proportional, ``c`` in 1/s, ``c T``
dimensionless::

    M qddot + c M qdot + grad U(q) = 0

Twist angles are measured from reference frames parallel-transported in time (each step's frames
come from the previous step's, :meth:`RodState.moved`), so ``thetadot`` is the spin of the
material frame about the tangent. The energy of a step is that of ``s_n.moved(q - q_n)``; rigid
joints are part of it.

The schemes (``dynamics.scheme``: the energy-consistent implicit midpoint family, backward
Euler) and the Newton solve of one step are in :mod:`der.solvers.dynamics_step`; the step
control (local error estimate, retries, the energy books) in the :class:`Integrator` of
:mod:`der.solvers.dynamics_control`. Both are importable from here. This module has the
physics (mass, time scale), the start, the run with its frames, stopping rules and records
(:func:`simulate`), and dynamic relaxation.

Start. :func:`start_state` is the relaxation's seeded perturbation of the flat ring with every
edge restored to its rest length (the perturbation stretches edges ~150 times the Euler strain
of an edge, which would start axial vibrations and element-scale dynamic buckling).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from der.solvers.dynamics_control import ACCURACY, Integrator
from der.solvers.dynamics_step import (MAX_NEWTON, NEWTON_XTOL, POSITION_ALPHA, SCHEMES,
                                       TWIST_ALPHA, Step, scheme_alpha, take_step)
from der.solvers.newton import RelaxResult

__all__ = ["ACCURACY", "MAX_NEWTON", "NEWTON_XTOL", "POSITION_ALPHA", "SCHEMES", "TWIST_ALPHA",
           "DynamicsResult", "Integrator", "Step", "dynamic_relax", "inextensible",
           "lumped_mass", "scheme_alpha", "simulate", "start_state", "take_step", "time_scale"]


# ----------------------------------------------------------------------------- physics


def time_scale(ring, density) -> float:
    """``T = L^2 sqrt(rho A / (G J))`` in seconds: the unit of dimensionless time."""
    return ring.L ** 2 * math.sqrt(density * ring.stiff.A / ring.stiff.GJ)


def lumped_mass(ring, section) -> np.ndarray:
    """Diagonal mass (4N,) in units of ``rho A L``; twist dofs in ``rho A L^3`` (see module doc)."""
    rot = (section.width ** 2 + section.height ** 2) / (12.0 * ring.L ** 2)
    return np.column_stack([np.repeat(ring.vlen[:, None], 3, axis=1),
                            rot * ring.lbar]).ravel()


# ----------------------------------------------------------------------------- the run


@dataclass
class DynamicsResult:
    status: str                # "rest" | "end_time" | "max_steps" | "step_failed" | "interrupted"
    #                            | "time_budget" (spec.time_budget_s of wall-clock time spent)
    message: str
    integrator: Integrator
    history: list = field(default_factory=list)  # (t, U, K, D, h, newton_iters), dimensionless
    frames: int = 0
    wall_time_s: float = 0.0
    # with contact: the smallest segment distance (/ L) over every accepted step, where it was
    # (t in s), and the first time a pair came within the barrier's reach d + dhat (None: never)
    min_distance: float | None = None
    min_distance_t: float | None = None
    first_contact_t: float | None = None
    # the at-rest test's Newton solves (see _Rest) and their iterations
    rest_polishes: int = 0
    rest_polish_iterations: int = 0

    def track_contact(self, model, state, t):
        """Record the contact distances of the state reached at time ``t`` (s)."""
        if model.contact is None:
            return
        dmin = float(model.contact.min_distance(state.x)[0])
        if self.min_distance is None or dmin < self.min_distance:
            self.min_distance, self.min_distance_t = dmin, t
        if self.first_contact_t is None and dmin < model.contact.d + model.contact.dhat:
            self.first_contact_t = t


REST_TOL = 1e-8     # gradient tolerance of the at-rest test's Newton solve
REST_RETRY = 10     # steps between two Newton solves of the at-rest test


@dataclass
class _Rest:
    """The at-rest test: the energy the ring has still to dissipate, the kinetic energy of its
    resolved motion plus its elastic energy above the equilibrium it settles in, below
    ``ke_tol``.

    The equilibrium is found by Newton (:func:`der.solvers.newton.relax`) from the step's
    resolved state (:meth:`Integrator.resolved_state`) once the resolved kinetic energy is below
    ``ke_tol``; its energy ``target`` then serves every later step (one energy evaluation each).
    A state below ``target`` (the ring left a saddle, or Newton's answer was not the basin's) or
    a Newton solve that fails asks for a new solve, at most every ``REST_RETRY`` steps.
    ``polishes`` and ``iterations`` count the Newton solves and their iterations.
    """

    model: object
    ke_tol: float
    target: float | None = None
    left: float = math.inf      # the energy left at the last test, G J / L
    next_try: int = 0
    polishes: int = 0
    iterations: int = 0

    def at_rest(self, it) -> bool:
        from der.solvers.newton import relax

        km = it.resolved_kinetic
        if km >= self.ke_tol:
            return False
        s = it.resolved_state()
        U = self.model.energy(s)
        if self.target is None or U < self.target - self.ke_tol:
            if it.steps < self.next_try:
                return False
            self.next_try = it.steps + REST_RETRY
            r = relax(self.model, s, tol=REST_TOL, max_iter=50, homotopy=())
            self.polishes += 1
            self.iterations += r.iterations
            self.target = r.energy if r.converged else None
            if self.target is None:
                return False
        self.left = km + abs(U - self.target)
        return self.left < self.ke_tol


@dataclass
class _Run:
    """One run of :func:`simulate`: its stopping rules, the frame times (dimensionless) and the
    next of them, and the result it records into."""

    spec: object
    T: float
    times: np.ndarray
    end: float
    frame_callback: object
    t0: float
    time_budget_s: float
    res: DynamicsResult
    k: int = 0           # the next frame
    k_peak: float = 0.0  # the largest kinetic energy so far
    rest: _Rest = None

    def __post_init__(self):
        self.rest = _Rest(self.res.integrator.model, self.spec.ke_tol)

    def frame(self, it):
        if self.frame_callback:
            self.frame_callback(it)
        self.res.frames += 1

    def out_of_budget(self, it) -> bool:
        """Whether the step or the time budget is spent (the result says which)."""
        spec, T, res = self.spec, self.T, self.res
        if it.steps >= spec.max_steps:
            res.status = "max_steps"
            res.message = (f"step budget of {spec.max_steps} steps ran out at "
                           f"t = {it.t * T:.4g} s of {spec.end_time:.4g} s")
            return True
        if time.perf_counter() - self.t0 > self.time_budget_s:
            res.status = "time_budget"
            res.message = (f"time budget of {self.time_budget_s:g} s spent at "
                           f"t = {it.t * T:.4g} s of {spec.end_time:.4g} s")
            return True
        return False

    def record(self, it, st, bar):
        """The accepted step ``st``: its history row, contact distances, progress."""
        T = self.T
        self.res.history.append((it.t, it.elastic, it.kinetic, it.dissipated, st.h,
                                 st.iterations))
        self.res.track_contact(it.model, it.state, it.t * T)
        if bar is not None:
            bar.update(st.h * T)
            bar.set_postfix_str(f"K={it.kinetic:.2e} dt={st.h * T:.1e}s", refresh=False)
        self.k_peak = max(self.k_peak, it.kinetic)

    def ends_here(self, it) -> bool:
        """The frame due at the new time; whether the run ends there (end time, or at rest)."""
        spec, res = self.spec, self.res
        if self.k < len(self.times) and it.t >= self.times[self.k] * (1 - 1e-12):
            self.frame(it)
            self.k += 1
        if self.k >= len(self.times):
            res.status = "end_time"
            res.message = f"reached end_time {spec.end_time:.4g} s"
            return True
        if self.k_peak > 100 * spec.ke_tol and self.rest.at_rest(it):
            res.status = "rest"
            res.message = (f"at rest at t = {it.t * self.T:.4g} s: energy left to dissipate "
                           f"{self.rest.left:.2e} G J/L < ke_tol {spec.ke_tol:.1e} (kinetic "
                           f"{it.resolved_kinetic:.1e}; equilibrium U L/GJ = "
                           f"{self.rest.target:.6f})")
            self.frame(it)
            return True
        return False

    def advance(self, it, bar):
        """Step ``it`` until a stopping rule holds, with the frames on the way."""
        if self.times[0] <= 0.0:
            self.frame(it)
            self.k = 1
        while not self.out_of_budget(it):
            st = it.step(self.times[self.k] if self.k < len(self.times) else self.end)
            if not st.ok:
                self.res.status, self.res.message = "step_failed", st.reason
                return
            self.record(it, st, bar)
            if self.ends_here(it):
                return


def _progress_bar(spec):
    from tqdm.auto import tqdm

    return tqdm(total=float(spec.end_time), unit="s", desc="dynamics", leave=False,
                bar_format="{l_bar}{bar}| {n:.4g}/{total:.4g} s "
                           "[{elapsed}<{remaining}]{postfix}")


def simulate(model, mass, start, spec, T, frame_callback=None, progress=False,
             accuracy=ACCURACY, time_budget_s=None) -> DynamicsResult:
    """Integrate from ``start`` at rest as ``spec`` (a DynamicsSpec, SI) says; time unit ``T`` s.

    ``frame_callback(integrator)`` is called at ``spec.frames`` evenly spaced times over
    ``[0, end_time]`` (and once more at the stop time if the ring comes to rest earlier).
    Stops at ``end_time``; at rest (status ``"rest"``, once the ring has moved), when the
    energy it has still to dissipate is below ``ke_tol``: the kinetic energy of the resolved
    motion (:attr:`Integrator.resolved_kinetic`) plus the elastic energy above the equilibrium
    Newton reaches from the step's resolved state (:class:`_Rest`), so that the run's cost
    follows the dynamics, not ``end_time``; after ``max_steps``, or if the step falls below
    ``dt_min``, or when ``time_budget_s`` seconds of wall-clock time are spent (status
    ``"time_budget"``; default ``spec.time_budget_s``). KeyboardInterrupt ends the run with
    status ``"interrupted"`` (frames written so far stay valid).
    """
    from threadpoolctl import threadpool_limits

    t0 = time.perf_counter()
    if time_budget_s is None:
        time_budget_s = getattr(spec, "time_budget_s", math.inf)
    it = Integrator(model, mass, start, spec.scheme, spec.damping * T, spec.dt / T,
                    spec.dt_min / T, spec.dt_max / T, accuracy)
    end = spec.end_time / T
    times = np.linspace(0.0, end, spec.frames) if spec.frames > 1 else np.array([end])
    res = DynamicsResult("end_time", "", it, [(0.0, it.elastic, it.kinetic, 0.0, 0.0, 0)])
    res.track_contact(model, start, 0.0)
    run = _Run(spec, T, times, end, frame_callback, t0, time_budget_s, res)
    bar = None
    try:
        if progress:
            bar = _progress_bar(spec)
        with threadpool_limits(1):
            run.advance(it, bar)
    except KeyboardInterrupt:
        res.status = "interrupted"
        res.message = f"interrupted at t = {it.t * T:.4g} s"
    finally:
        if bar is not None:
            bar.close()
    res.rest_polishes, res.rest_polish_iterations = run.rest.polishes, run.rest.iterations
    res.wall_time_s = time.perf_counter() - t0
    return res


def inextensible(state, lbar):
    """``state`` with every edge restored to its rest length ``lbar``, directions kept.

    The loop's closure gap is spread over the edges normal to them (least squares, twice), so
    lengths come out right to round-off; frames are transported from ``state``.
    """
    x = state.x
    e = np.roll(x, -1, axis=0) - x
    t = e / np.linalg.norm(e, axis=1)[:, None]
    en = lbar[:, None] * t
    for _ in range(3):
        tn = en / np.linalg.norm(en, axis=1)[:, None]
        en = lbar[:, None] * tn
        P = np.eye(3)[None] - tn[:, :, None] * tn[:, None, :]
        en = en - P @ np.linalg.solve(P.sum(0), en.sum(0))
    xn = np.empty_like(x)
    xn[0] = x[0]
    xn[1:] = x[0] + np.cumsum(en[:-1], axis=0)
    dq = np.zeros((len(x), 4))
    dq[:, :3] = xn - x
    return state.moved(dq.ravel())


def start_state(scene, ring):
    """The perturbed flat ring of the relaxation (``relax.seed``, ``relax.perturbation``; seed 0,
    amplitude 1e-3 without ``[relax]``), with its edges restored to their rest lengths.

    The perturbation's in-plane part stretches edges by up to ~8e-4, some 150 times the Euler
    strain ``pi^2 h^2 / (12 L^2)`` of an edge: left in, it would start axial vibrations and
    element-scale dynamic buckling that have nothing to do with the snap and would set the time
    step. The shape of the perturbation (what breaks the symmetry) is kept.
    """
    from der.solvers.start import perturbed_state

    if scene.relax is not None:
        s = perturbed_state(ring, scene.relax.seed, scene.relax.perturbation)
    else:
        s = perturbed_state(ring, 0, 1e-3)
    return inextensible(s, ring.lbar)


# ----------------------------------------------------------------------------- dynamic relaxation


def dynamic_relax(model, start, scene, tol=1e-8, max_iter=200, polish=True, dr_tol=1e-5,
                  dt0=0.05, dt_max=1e4, max_steps=None, time_budget_s=600.0) -> RelaxResult:
    """Relax by damped dynamics, then (``polish``) Newton from where the ring came to rest.

    Backward Euler with kinetic damping: velocities are zeroed whenever the kinetic energy
    passes a peak; no viscous damping. The step starts at ``dt0`` (dimensionless time) and
    doubles whenever Newton converges in at most 4 iterations, up to ``dt_max``: late steps are
    Newton steps regularised by ``M / dt^2`` (pseudo-transient continuation), which keeps the
    descent on the energy while the ring is far from equilibrium. Stops when the largest
    gradient component (rigid-body part removed) is below ``max(dr_tol, tol)``, then polishes
    with :func:`der.solvers.newton.relax` to ``tol``. ``iterations`` counts time steps plus
    polish iterations; ``history`` has one ``(energy, grad_norm, dt, newton_iters)`` per step.
    ``time_budget_s`` (wall-clock seconds) bounds the time stepping and the polish together
    (status ``"time_budget"``).
    """
    from threadpoolctl import threadpool_limits

    from der.solvers.newton import relax

    t0 = time.perf_counter()
    mass = lumped_mass(model.ring, scene.section)
    max_steps = max_iter if max_steps is None else max_steps
    it = Integrator(model, mass, start, "backward-euler", 0.0, dt0, 1e-12, dt_max, accuracy=None)
    hist = []
    status, msg = "max_iter", f"{max_steps} time steps"
    gn = math.inf
    k_prev = 0.0
    with threadpool_limits(1):
        while it.steps < max_steps:
            if time.perf_counter() - t0 > time_budget_s:
                status, msg = "time_budget", f"time budget of {time_budget_s:g} s spent"
                break
            st = it.step()
            if not st.ok:
                status, msg = "stalled", st.reason
                break
            if it.kinetic < k_prev:  # kinetic damping: past a peak, start again from rest
                it.v[:] = 0.0
                it.vm = it.am = None
                it.kinetic = 0.0
            k_prev = it.kinetic
            _, g = model.energy_grad(it.state)
            gn = float(np.abs(model.rigid(it.state).project(g)).max())
            hist.append((it.elastic, gn, st.h, st.iterations))
            if st.iterations <= 4:
                it.dt = min(2.0 * st.h, dt_max)
            if gn < max(dr_tol, tol):
                status, msg = "converged", f"gradient {gn:.2e} < {max(dr_tol, tol):.1e}"
                break
    steps = it.steps
    if status == "time_budget":
        return RelaxResult(it.state, False, status, msg, steps, it.elastic, gn, 0,
                           time.perf_counter() - t0, hist, tol_used=tol)
    if polish or status != "converged":
        budget = max(max_iter - steps, 20)
        r = relax(model, it.state, tol=tol, max_iter=budget, homotopy=(),
                  time_budget_s=max(time_budget_s - (time.perf_counter() - t0), 0.0))
        r.iterations += steps
        r.message = f"dynamic relaxation: {steps} steps ({msg}); Newton polish: {r.message}"
        r.history = hist + r.history
        r.wall_time_s = time.perf_counter() - t0
        return r
    return RelaxResult(it.state, status == "converged" and gn < tol, status, msg, steps,
                       it.elastic, gn, 0, time.perf_counter() - t0, hist, tol_used=tol)
