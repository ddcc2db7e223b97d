"""Pseudo-arclength continuation in kappa_n L / 2 pi or in the bending angle.

``trace`` follows the solution curve with Keller's pseudo-arclength condition in a
mesh-independent weighted L2 metric (the points are converged by ``der.bvp.solution.correct``),
adapts the mesh after every step, detects folds by the sign change of the parameter component of
the tangent and locates them by regula falsi on that component; ``StepControl`` holds its step
control. ``trace_bending`` runs the kappa leg and then the bending angle. Non-convergence is
reported in the result (``status``, ``message``, ``success``), never raised.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from der.bvp import mesh, newton as nw
from der.bvp.solution import BvpPath, correct, default_scales, pack, solve

# default_scales stays importable from here (benchmarks/bench_bvp.py imports it from here)
__all__ = ["StepControl", "default_scales", "trace", "trace_bending"]


def _start_tangent(problem, layout, z, p, which, direction):
    e = np.zeros(layout.n + 1)
    e[-1] = direction
    return nw.tangent(layout, problem, z, p, which, e)


def _moved(layout, z, new):
    """``z`` on the layout ``new`` (itself if the mesh did not change)."""
    return mesh.interpolate(layout, z, new) if new is not layout else z


@dataclass(frozen=True)
class StepControl:
    """The step control of :func:`trace` (its parameters of the same names)."""

    ds_min: float = 1e-6
    ds_max: float = 0.5
    dparam_max: float = 0.02
    dU_max: float = 0.1
    dU_rel: float = 0.02
    max_turn: float = 0.35
    max_tangent_turn: float = 0.6
    turn_ds_floor: float = 1e-3
    refine_folds: bool = True
    coarsen_every: int = 5
    refine_ahead: float = 0.5
    coarsen_factor: float = 0.02

    def dU_limit(self, U_top):
        """Largest accepted change of U per step on a path whose largest |U| is ``U_top``."""
        return max(self.dU_max, self.dU_rel * U_top)


@dataclass
class _Change:
    """How far a converged step moved along the (param, U) curve: ``dp``, ``dU``, the limit on
    ``dU`` at this point, the chord (param, U) and its turn from the last accepted chord."""

    dp: float
    dU: float
    dU_lim: float
    chord: np.ndarray
    turn: float
    scaled_length: float

    def too_far(self, ctl):
        return (self.dp > ctl.dparam_max or self.dU > self.dU_lim
                or (self.turn > ctl.max_turn and self.scaled_length > 0.02))

    def shrink(self, ctl):
        """The factor of the step size after a step that went :meth:`too_far`."""
        return 0.9 * min(ctl.dparam_max / max(self.dp, 1e-300), self.dU_lim / max(self.dU, 1e-300),
                         0.5 if self.turn > ctl.max_turn else 1.0)


class _Tracer:
    """State of one continuation run: the points so far, the current point (``layout``, ``z``,
    ``p``, tangent ``t``), the step size ``ds`` and the step control ``ctl``."""

    def __init__(self, problem, which, tol, keep, ctl=None):
        self.problem, self.which, self.tol, self.keep = problem, which, tol, keep
        self.ctl = ctl if ctl is not None else StepControl()
        self.points, self.events = [], []
        self.layout = self.z = self.p = self.t = None
        self.ds, self.rejected, self.last_chord, self.U_top = 0.0, 0, None, 0.0

    def add(self, sol, event=""):
        # without ``keep`` only the numbers of the path are kept: a full solution (mesh, state,
        # factorisation) per point grows to gigabytes on long paths at tight tolerances
        self.points.append(sol if self.keep else _Light(sol))
        self.events.append(event)

    def step(self, layout, z, p, t, ds):
        """One predictor-corrector step; returns (NewtonResult, layout, t, err)."""
        zr = np.r_[z, p]
        zp = zr + ds * t
        res, lay, t2, _, err = correct(self.problem, layout, None, None, self.which,
                                        self.tol, (t, zp))
        return res, lay, (t if t2 is None else t2), err

    def pack(self, layout, res, err):
        return pack(self.problem, layout, res, self.which, err)

    def change(self, res):
        """The :class:`_Change` of the converged step ``res`` from the current point."""
        ctl, U_new, U_last = self.ctl, res.U, self.points[-1].U
        dU_lim = ctl.dU_limit(max(self.U_top, abs(U_new)))
        chord = np.array([res.param - self.p, U_new - U_last])
        scaled = chord / (ctl.dparam_max, dU_lim)
        turn = _turn(None if self.last_chord is None
                     else self.last_chord / (ctl.dparam_max, dU_lim), scaled)
        return _Change(abs(res.param - self.p), abs(U_new - U_last), dU_lim, chord, turn,
                       float(np.hypot(*scaled)))

    def jumped(self, lay, t_new, t_use):
        """Whether the tangent turned too sharply for a step of this size (module docstring)."""
        cos_t = float(np.sum(lay.weights1 * t_new * t_use))     # no BLAS (see nw.tangent)
        return cos_t < math.cos(self.ctl.max_tangent_turn) and self.ds > self.ctl.turn_ds_floor

    def accept(self, lay, res, err, t_new, change, k):
        """Add the converged step as a point, move there and adapt the mesh."""
        self.add(self.pack(lay, res, err))
        self.last_chord = change.chord
        self.U_top = max(self.U_top, abs(res.U))
        self.layout, self.z, self.p, self.t = lay, res.z, res.param, t_new
        self._adapt(err, k)
        self.ds = self._next_ds(res, change)

    def _adapt(self, err, k):
        """Every ``coarsen_every`` steps coarsen the mesh, else refine it ahead where the error
        exceeds ``refine_ahead * tol``."""
        ctl, lay = self.ctl, self.layout
        if (k + 1) % ctl.coarsen_every == 0:
            self.layout, self.z, changed = mesh.coarsen(self.problem, lay, self.z, self.p,
                                                        self.tol, self.which,
                                                        factor=ctl.coarsen_factor)
        elif ctl.refine_ahead < 1.0 and err > ctl.refine_ahead * self.tol:
            self.layout, self.z, changed, _ = mesh.refine(self.problem, lay, self.z, self.p,
                                                          ctl.refine_ahead * self.tol, self.which)
        else:
            changed = False
        if changed:
            self.t = mesh.interpolate_bordered(lay, self.t, self.layout)

    def _next_ds(self, res, change):
        ctl, ds = self.ctl, self.ds
        rate_p, rate_U = change.dp / ds, change.dU / ds
        # corrector effort: one factorization and a few chord updates is an easy step (the
        # chord iterations replace Newton's second and third iterations)
        if res.nfactor <= 1 and res.niter <= 4:
            ds = min(ds * 1.5, ctl.ds_max)
        elif res.nfactor >= 3 or res.niter >= 8:
            ds *= 0.7
        return min(ds, 0.9 * ctl.dparam_max / max(rate_p, 1e-300),
                   0.9 * ctl.dU_limit(self.U_top) / max(rate_U, 1e-300))

    def finish(self, success, status, message, nsteps=0):
        return _finish(self, success, status, message, nsteps, self.rejected)


class _Light:
    """The scalar summary of a BvpSolution kept for a path point."""

    __slots__ = ("param", "U", "M", "residual", "error", "nodes")

    def __init__(self, sol):
        for a in self.__slots__:
            setattr(self, a, getattr(sol, a))


def _locate_fold(tr, layout, z, p, t, ds, ga, gb, iters=30):
    """Regula falsi (Illinois) on the parameter component of the tangent along the step."""
    sa, sb = 0.0, ds
    best = None
    side = 0
    for _ in range(iters):
        s = sb - gb * (sb - sa) / (gb - ga)
        res, lay, _, err = tr.step(layout, z, p, t, s)
        if not res.success:
            break
        # a fresh Jacobian at the point: the corrector's (chord) factorization is that of the
        # predictor, and the fold is where this tangent's parameter component vanishes
        tt = nw.tangent(lay, tr.problem, res.z, res.param, tr.which,
                        mesh.interpolate_bordered(layout, t, lay))
        g = tt[-1]
        best = (res, lay, err)
        if abs(g) < 1e-9 or abs(sb - sa) < 1e-10 * max(1.0, ds):
            break
        if np.sign(g) == np.sign(ga):
            sa, ga = s, g
            if side == -1:
                gb *= 0.5
            side = -1
        else:
            sb, gb = s, g
            if side == 1:
                ga *= 0.5
            side = 1
    return best


def _add_fold(tr, lay, t_use, t_new):
    """Locate the fold inside the step just taken from the current point and add it."""
    best = _locate_fold(tr, lay, _moved(tr.layout, tr.z, lay), tr.p, t_use, tr.ds, t_use[-1],
                        t_new[-1])
    if best is not None:
        fres, flay, ferr = best
        tr.add(tr.pack(flay, fres, ferr), "fold")


def trace(problem, param_from, param_to, which="kappa", start=None, ds=0.05, ds_min=1e-6,
          ds_max=0.5, dparam_max=0.02, dU_max=0.1, dU_rel=0.02, tol=1e-4, max_steps=20000,
          nodes=8, keep=True, refine_folds=True, coarsen_every=5, max_turn=0.35,
          time_budget_s=900.0, refine_ahead=0.5, coarsen_factor=0.02, max_tangent_turn=0.6,
          turn_ds_floor=1e-3):
    """Pseudo-arclength continuation of ``problem`` in ``which`` from param_from to param_to.

    Parameters
    ----------
    problem : BvpProblem
    param_from, param_to : float
        kappa_n L / 2 pi (which="kappa") or the bending angle Theta in radians (which="theta").
    start : BvpSolution or None
        Converged start point; None solves at param_from from the flat ring (exact at kappa 0).
    ds, ds_min, ds_max : initial, smallest and largest step in the continuation metric.
    dparam_max, dU_max, dU_rel : largest accepted change of the parameter and of U L/GJ per step
        (keeps the written curve well resolved); the limit on U is ``max(dU_max, dU_rel *
        Umax)`` with ``Umax`` the largest |U| on the path so far, i.e. relative to the scale of
        the curve (a rigid hexagon's U reaches 130 L/GJ, the square's 6).
    max_turn : largest turn (radians) between consecutive chords of the (param / dparam_max,
        U / dU limit) curve; sharper turns (the cusps of U at folds) are resolved by smaller
        steps.
    tol : collocation error tolerance of the adaptive mesh (relative residual of the cubic
        interpolant; 1e-4 gives U to about 1e-7 relative on the paper's square).
    coarsen_every : remove superfluous nodes every this many accepted steps.
    refine_ahead : after a step, refine the mesh where the error exceeds this fraction of
        ``tol`` (so the next step's corrector seldom has to restart on a refined mesh).
    coarsen_factor : remove nodes where the error is below this fraction of ``tol``.
    max_tangent_turn : largest angle (radians, in the continuation metric) between the tangents
        of consecutive points; a sharper turn means the corrector jumped onto another branch
        crossing this one (a branch point), and the step is retried shorter, down to
        ``turn_ds_floor``.
    max_steps, time_budget_s : budgets of the whole run (status 2 and 3).

    Returns
    -------
    BvpPath
    """
    if which not in ("kappa", "theta"):
        raise ValueError(f"trace: which must be 'kappa' or 'theta' (got {which!r})")
    if param_to == param_from:
        raise ValueError("trace: param_to equals param_from")
    ctl = StepControl(ds_min, ds_max, dparam_max, dU_max, dU_rel, max_turn, max_tangent_turn,
                      turn_ds_floor, refine_folds, coarsen_every, refine_ahead, coarsen_factor)
    tr = _Tracer(problem, which, tol, keep, ctl)
    sol = start if start is not None else solve(problem, param_from, which, tol=tol, nodes=nodes)
    if not sol.success:
        return _finish(tr, False, 1, f"start point did not converge: {sol.message}")
    tr.add(sol, "start")
    direction = 1.0 if param_to > param_from else -1.0
    tr.layout, tr.z, tr.p = sol.layout, sol.z, sol.param
    tr.t = _start_tangent(problem, tr.layout, tr.z, tr.p, which, direction)
    tr.ds, tr.U_top = ds, abs(sol.U)
    return _walk(tr, param_to, direction, max_steps, time_budget_s)


def _walk(tr, param_to, direction, max_steps, time_budget_s):
    """The predictor-corrector loop of :func:`trace` from the tracer's current point."""
    ctl = tr.ctl
    t_start = time.perf_counter()
    for k in range(max_steps):
        if time.perf_counter() - t_start > time_budget_s:
            return tr.finish(False, 3, f"time budget of {time_budget_s:g} s spent at "
                             f"param={tr.p:.6g}", k)
        res, lay, t_use, err = tr.step(tr.layout, tr.z, tr.p, tr.t, tr.ds)
        if not res.success:
            tr.rejected += 1
            tr.ds *= 0.5
            if tr.ds < ctl.ds_min:
                return tr.finish(False, 1, f"step size underflow at param={tr.p:.6g}: "
                                 f"{res.message}", k)
            continue
        change = tr.change(res)
        if change.too_far(ctl):
            tr.ds *= change.shrink(ctl)
            tr.rejected += 1
            if tr.ds < ctl.ds_min:
                return tr.finish(False, 1, f"step size underflow at param={tr.p:.6g}", k)
            continue
        t_new = nw.tangent(lay, tr.problem, res.z, res.param, tr.which, t_use, lu=res.lu)
        if tr.jumped(lay, t_new, t_use):
            # the corrector landed on another branch (near a branch point where two cross) or
            # the step was too long for the curve's bend: retry shorter. Below turn_ds_floor
            # the step is accepted: so close to the last point the corrector cannot reach
            # another branch, and next to a branch point the tangent itself is rough
            tr.rejected += 1
            tr.ds *= 0.5
            continue
        crossed = (res.param - param_to) * direction >= 0
        if np.sign(t_new[-1]) != np.sign(t_use[-1]) and ctl.refine_folds and not crossed:
            _add_fold(tr, lay, t_use, t_new)
        if crossed:
            fin = _land(tr, lay, res, param_to)
            return tr.finish(fin.success, 0 if fin.success else 1,
                             "reached param_to" if fin.success else fin.message, k + 1)
        tr.accept(lay, res, err, t_new, change, k)
    return tr.finish(False, 2, "step limit reached", max_steps)


def _turn(a, b):
    """Angle between two chords (0 when ``a`` is None)."""
    if a is None:
        return 0.0
    (a0, a1), (b0, b1) = (float(v) for v in a), (float(v) for v in b)
    na, nb = math.hypot(a0, a1), math.hypot(b0, b1)
    if na == 0 or nb == 0:
        return 0.0
    return math.acos(min(1.0, max(-1.0, (a0 * b0 + a1 * b1) / (na * nb))))


def _land(tr, lay, res, param_to):
    """Solve exactly at param_to from the two points bracketing it (the current point and the
    converged step ``res`` on ``lay``)."""
    za = _moved(tr.layout, tr.z, lay)
    w = (param_to - tr.p) / (res.param - tr.p)
    guess = (1 - w) * za + w * res.z
    r, lay2, _, _, err = correct(tr.problem, lay, guess, param_to, tr.which, tr.tol)
    sol = tr.pack(lay2, r, err)
    if sol.success:
        tr.add(sol, "end")
    return sol


def _finish(tr, success, status, message, nsteps=0, nrejected=0):
    pts = tr.points
    arr = lambda a: np.array([getattr(s, a) for s in pts], dtype=float)
    return BvpPath(tr.which, arr("param"), arr("U"), arr("M"), arr("residual"), arr("error"),
                   np.array([s.nodes for s in pts], dtype=int), list(tr.events),
                   pts if tr.keep else [], success, status, message, nsteps, nrejected)


def trace_bending(problem, kappa, theta_to=2 * math.pi, theta_from=0.0, **kw):
    """Bending continuation of a quarter model, or of a full ring with a load interface
    (:func:`der.bvp.problem.ring_bending`), at fixed kappa_n L / 2 pi (MODEL.md 3).

    The end section (quarter) or both load sections (full ring) are turned by -Theta about
    their tangent. First the clamped problem
    (Theta = theta_from) is continued in kappa from the flat ring to ``kappa``; then Theta is
    continued to ``theta_to``. ``kw`` go to :func:`trace` for the Theta leg (defaults:
    dparam_max 0.05 rad). Returns ``(path_theta, path_kappa)``; the first carries
    ``M = -2 k3(end) L / r`` (full ring: :func:`bending_moment`), the reaction moment in units
    of G J / L.
    """
    loaded = any(i.load is not None for i in problem.interfaces)
    if problem.model != "quarter" and not loaded:
        raise ValueError("trace_bending: needs a quarter model or a full ring with a load "
                         "interface (ring_bending)")
    pb = problem.with_(load="bend", theta=theta_from)
    tol = kw.get("tol", 1e-4)
    leg = trace(pb, 0.0, kappa, "kappa", tol=tol, keep=True)
    if not leg.success:
        empty = _finish(_Tracer(pb, "theta", tol, False), False, 1,
                        f"kappa leg failed: {leg.message}")
        return empty, leg
    pt = pb.with_(kappa=kappa)
    start = solve(pt, theta_from, "theta", guess=leg.solutions[-1], tol=tol)
    kw.setdefault("dparam_max", 0.05)
    return trace(pt, theta_from, theta_to, "theta", start=start, **kw), leg
