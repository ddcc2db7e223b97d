"""Single solves and pseudo-arclength continuation in kappa_n L / 2 pi or in the bending angle.

``solve`` converges one point (fixed parameter) with mesh adaptation; ``trace`` follows the
solution curve with Keller's pseudo-arclength condition in a mesh-independent weighted L2 metric,
adapts the mesh after every step, detects folds by the sign change of the parameter component of
the tangent and locates them by regula falsi on that component. Non-convergence is reported in
the result (``status``, ``message``, ``success``), never raised.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from der.bvp import mesh, newton as nw
from der.bvp.layout import make_layout
from der.bvp.problem import flat_state, natural_state


@dataclass
class BvpSolution:
    """One converged (or not) point.

    layout : layout.Layout (meshes)    z : ndarray (n,) nodal values
    param : value of the parameter ``which`` ("kappa" or "theta")
    U : U L / (G J) of the whole ring     M : M L / (G J) = -2 k3(end) L / r (quarter model)
    residual : max residual of the discrete equations    error : max relative collocation error
    nodes : total mesh nodes    success, status, message : as in ``NewtonResult``
    """

    problem: object
    layout: object
    z: np.ndarray
    param: float
    which: str
    U: float
    M: float
    residual: float
    error: float
    nodes: int
    success: bool
    status: int
    message: str

    def segments(self):
        """Per-segment ``(x (M_j,), Y (M_j, 13))``."""
        return list(zip(self.layout.meshes, self.layout.split(self.z)))

    @property
    def kappa(self):
        return self.param if self.which == "kappa" else self.problem.kappa

    @property
    def theta(self):
        return self.param if self.which == "theta" else self.problem.theta


@dataclass
class BvpPath:
    """A traced path: arrays over points in path order plus events ("fold", "end", "").

    param, U, M, residual, error : ndarray (npoints,)    nodes : ndarray of int
    event : list of str    solutions : list of BvpSolution (all points, if ``keep``)
    success, status, message : overall outcome (status 0 reached ``param_to``, 1 step size
        underflow, 2 step limit, 3 time budget)
    """

    which: str
    param: np.ndarray
    U: np.ndarray
    M: np.ndarray
    residual: np.ndarray
    error: np.ndarray
    nodes: np.ndarray
    event: list
    solutions: list
    success: bool
    status: int
    message: str
    nsteps: int = 0
    nrejected: int = 0

    @property
    def folds(self):
        """``(param, U)`` of the refined folds, shape (k, 2)."""
        i = [k for k, e in enumerate(self.event) if e == "fold"]
        return np.c_[self.param[i], self.U[i]]


def default_scales(problem):
    """Component weights of the continuation metric (N L^2/GJ, k L, p / L, q all O(1))."""
    L = problem.L_over_r
    return np.r_[[L * L] * 3, [L] * 3, [1 / L] * 3, [1.0] * 4]


def initial_layout(problem, nodes=8):
    """Uniform meshes with ``nodes`` nodes per segment (more on long ones)."""
    meshes = []
    for seg in problem.segments:
        k = max(nodes, int(math.ceil(nodes * seg.xi / 25.0)))
        meshes.append(np.linspace(0.0, 1.0, k))
    return make_layout(problem, meshes, default_scales(problem))


def _pack(problem, layout, res, which, tol_err, err=None):
    if err is None:
        err = max(e.max() for e in mesh.interval_errors(problem, layout, res.z, res.param, which))
    U = res.U if np.isfinite(res.U) else mesh.energy(problem, layout, res.z, res.param, which)
    if problem.model == "quarter":
        M = -2.0 * layout.split(res.z)[-1][-1, 5] * problem.L_over_r
    elif problem.load == "bend":
        M = bending_moment(problem, layout, res.z)
    else:
        M = float("nan")
    return BvpSolution(problem, layout, res.z, res.param, which, U, M, res.residual, float(err),
                       int(layout.M.sum()), res.success, res.status, res.message)


def bending_moment(problem, layout, z):
    """Reaction moment of a bent full ring, M L / (G J): the mean over the two load points of the
    jump of the twisting moment ``(M(s+) - M(s-)) . t(s+)`` (the quarter model's
    ``-2 k3(end)``)."""
    from der.bvp.boundary import qrot

    Ys = layout.split(z)
    D = np.array([problem.alpha, problem.beta, 1.0])
    kbar = lambda seg, sbar: np.array([seg.k0, problem.kappa * (seg.cn_a + (seg.cn_b - seg.cn_a)
                                                                * sbar), 0.0])

    def jump(seg_l, yl, seg_r, yr, rot):
        ml = D * (yl[3:6] - kbar(seg_l, 1.0))
        mr = D * (yr[3:6] - kbar(seg_r, 0.0))
        return mr[2] - (qrot(rot).T @ ml)[2]

    j = next(i for i, itf in enumerate(problem.interfaces) if itf.load is not None)
    segs = problem.segments
    jb = jump(segs[j], Ys[j][-1], segs[j + 1], Ys[j + 1][0], problem.interfaces[j].rotation)
    ja = jump(segs[-1], Ys[-1][-1], segs[0], Ys[0][0], problem.closure)
    return 0.5 * (ja + jb) * problem.L_over_r


def _correct(problem, layout, z, p, which, tol, arclength=None, max_refine=8):
    """Newton + mesh refinement until the collocation error is below tol.

    ``arclength`` is ``(t, zpred)`` (both (n + 1,), on ``layout``): the corrector keeps the
    pivot component of the predictor fixed; both are re-interpolated when the mesh changes, and
    Newton restarts from the refined solution with that component set to the predictor's.
    Returns ``(NewtonResult, layout, t, zref, err)``; ``NewtonResult.U`` is the energy.
    """
    t = zr = None
    if arclength is not None:
        t, zr = arclength           # tangent and predictor (n + 1,), on layout
        z = None
    for _ in range(max_refine + 1):
        if t is not None:
            i = nw.pivot_index(layout, t)
            if z is None:           # the predictor
                z, p = zr[:-1].copy(), zr[-1]
            else:                   # after refinement: the interpolated solution, moved onto
                z = z.copy()        # the local parametrization's hyperplane
                if i < layout.n:
                    z[i] = zr[i]
                else:
                    p = zr[-1]
        res = nw.newton(problem, layout, z, p, which, None if t is None else (i,))
        if not res.success:
            return res, layout, t, zr, np.inf
        errs, res.U = mesh.diagnose(problem, layout, res.z, res.param, which)
        new, znew, changed, errs = mesh.refine(problem, layout, res.z, res.param, tol, which,
                                              errs=errs)
        if not changed:
            return res, layout, t, zr, max(e.max() for e in errs)
        if t is not None:
            t = np.r_[mesh.interpolate(layout, t[:-1], new), t[-1]]
            zr = np.r_[mesh.interpolate(layout, zr[:-1], new), zr[-1]]
        layout, z, p = new, znew, res.param
    res.success, res.status, res.message = False, 4, "mesh refinement limit reached"
    return res, layout, t, zr, np.inf


def solve(problem, param, which="kappa", guess=None, tol=1e-4, nodes=8):
    """Solve at a fixed parameter value.

    guess : BvpSolution, "flat" / None (the flat ring, exact at kappa = 0) or "natural" (the
        stress-free shape integrated from the gauge, exact where it closes).
    Returns a BvpSolution (check ``success``).
    """
    if guess is None or isinstance(guess, str):
        layout = initial_layout(problem, nodes)
        kap = param if which == "kappa" else problem.kappa
        if guess in (None, "flat"):
            z = layout.join(flat_state(problem, layout.meshes))
        elif guess == "natural":
            z = layout.join(natural_state(problem, layout.meshes, kap))
        else:
            raise ValueError(f"solve: unknown guess {guess!r}")
    else:
        layout, z = guess.layout, guess.z
    res, layout, _, _, err = _correct(problem, layout, z, param, which, tol)
    return _pack(problem, layout, res, which, tol, err)


def _start_tangent(problem, layout, z, p, which, direction):
    e = np.zeros(layout.n + 1)
    e[-1] = direction
    return nw.tangent(layout, problem, z, p, which, e)


def _transfer(layout, t, new):
    return np.r_[mesh.interpolate(layout, t[:-1], new), t[-1]]


class _Tracer:
    """State of one continuation run (kept small: the loop is in ``trace``)."""

    def __init__(self, problem, which, tol, keep):
        self.problem, self.which, self.tol, self.keep = problem, which, tol, keep
        self.points, self.events = [], []

    def add(self, sol, event=""):
        # without ``keep`` only the numbers of the path are kept: a full solution (mesh, state,
        # factorisation) per point grows to gigabytes on long paths at tight tolerances
        self.points.append(sol if self.keep else _Light(sol))
        self.events.append(event)

    def step(self, layout, z, p, t, ds):
        """One predictor-corrector step; returns (NewtonResult, layout, t, err)."""
        zr = np.r_[z, p]
        zp = zr + ds * t
        res, lay, t2, _, err = _correct(self.problem, layout, None, None, self.which,
                                        self.tol, (t, zp))
        return res, lay, (t if t2 is None else t2), err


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
        tt = nw.tangent(lay, tr.problem, res.z, res.param, tr.which, _transfer(layout, t, lay))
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
    tr = _Tracer(problem, which, tol, keep)
    sol = start if start is not None else solve(problem, param_from, which, tol=tol, nodes=nodes)
    if not sol.success:
        return _finish(tr, False, 1, f"start point did not converge: {sol.message}")
    tr.add(sol, "start")
    direction = 1.0 if param_to > param_from else -1.0
    layout, z, p = sol.layout, sol.z, sol.param
    t = _start_tangent(problem, layout, z, p, which, direction)
    rejected = 0
    last_chord = None
    U_top = abs(sol.U)
    t_start = time.perf_counter()
    for k in range(max_steps):
        if time.perf_counter() - t_start > time_budget_s:
            return _finish(tr, False, 3, f"time budget of {time_budget_s:g} s spent at "
                           f"param={p:.6g}", k, rejected)
        res, lay, t_use, err = tr.step(layout, z, p, t, ds)
        ok = res.success
        if ok:
            U_new = res.U
            dp_ = abs(res.param - p)
            dU = abs(U_new - tr.points[-1].U)
            dU_lim = max(dU_max, dU_rel * max(U_top, abs(U_new)))
            chord = np.array([res.param - p, U_new - tr.points[-1].U])
            scaled = chord / (dparam_max, dU_lim)
            turn = _turn(None if last_chord is None else last_chord / (dparam_max, dU_lim),
                         scaled)
            if dp_ > dparam_max or dU > dU_lim or (turn > max_turn and np.hypot(*scaled) > 0.02):
                ok = False
                ds *= 0.9 * min(dparam_max / max(dp_, 1e-300), dU_lim / max(dU, 1e-300),
                                0.5 if turn > max_turn else 1.0)
                rejected += 1
                if ds < ds_min:
                    return _finish(tr, False, 1, f"step size underflow at param={p:.6g}", k,
                                   rejected)
                continue
        if not ok:
            rejected += 1
            ds *= 0.5
            if ds < ds_min:
                return _finish(tr, False, 1, f"step size underflow at param={p:.6g}: {res.message}",
                               k, rejected)
            continue
        t_new = nw.tangent(lay, problem, res.z, res.param, which, t_use, lu=res.lu)
        cos_t = float(np.sum(lay.weights1 * t_new * t_use))     # no BLAS (see nw.tangent)
        if cos_t < math.cos(max_tangent_turn) and ds > turn_ds_floor:
            # the corrector landed on another branch (near a branch point where two cross) or
            # the step was too long for the curve's bend: retry shorter. Below turn_ds_floor
            # the step is accepted: so close to the last point the corrector cannot reach
            # another branch, and next to a branch point the tangent itself is rough
            rejected += 1
            ds *= 0.5
            continue
        crossed = (res.param - param_to) * direction >= 0
        if np.sign(t_new[-1]) != np.sign(t_use[-1]) and refine_folds and not crossed:
            z_a = mesh.interpolate(layout, z, lay) if lay is not layout else z
            t_a = t_use
            best = _locate_fold(tr, lay, z_a, p, t_a, ds, t_a[-1], t_new[-1])
            if best is not None:
                fres, flay, ferr = best
                tr.add(_pack(problem, flay, fres, which, tol, ferr), "fold")
        if crossed:
            fin = _land(tr, layout, z, p, lay, res, param_to)
            return _finish(tr, fin.success, 0 if fin.success else 1,
                           "reached param_to" if fin.success else fin.message, k + 1, rejected)
        tr.add(_pack(problem, lay, res, which, tol, err))
        last_chord = chord
        U_top = max(U_top, abs(res.U))
        layout, z, p, t = lay, res.z, res.param, t_new
        if (k + 1) % coarsen_every == 0:
            layout, z, changed = mesh.coarsen(problem, lay, z, p, tol, which,
                                             factor=coarsen_factor)
            if changed:
                t = _transfer(lay, t, layout)
        elif refine_ahead < 1.0 and err > refine_ahead * tol:
            layout, z, changed, _ = mesh.refine(problem, lay, z, p, refine_ahead * tol, which)
            if changed:
                t = _transfer(lay, t, layout)
        rate_p, rate_U = dp_ / ds, dU / ds
        # corrector effort: one factorization and a few chord updates is an easy step (the
        # chord iterations replace Newton's second and third iterations)
        if res.nfactor <= 1 and res.niter <= 4:
            ds = min(ds * 1.5, ds_max)
        elif res.nfactor >= 3 or res.niter >= 8:
            ds *= 0.7
        ds = min(ds, 0.9 * dparam_max / max(rate_p, 1e-300),
                 0.9 * max(dU_max, dU_rel * U_top) / max(rate_U, 1e-300))
    return _finish(tr, False, 2, "step limit reached", max_steps, rejected)


def _turn(a, b):
    """Angle between two chords (0 when ``a`` is None)."""
    if a is None:
        return 0.0
    (a0, a1), (b0, b1) = (float(v) for v in a), (float(v) for v in b)
    na, nb = math.hypot(a0, a1), math.hypot(b0, b1)
    if na == 0 or nb == 0:
        return 0.0
    return math.acos(min(1.0, max(-1.0, (a0 * b0 + a1 * b1) / (na * nb))))


def _land(tr, layout, z, p, lay, res, param_to):
    """Solve exactly at param_to from the two points bracketing it."""
    za = mesh.interpolate(layout, z, lay) if lay is not layout else z
    w = (param_to - p) / (res.param - p)
    guess = (1 - w) * za + w * res.z
    r, lay2, _, _, err = _correct(tr.problem, lay, guess, param_to, tr.which, tr.tol)
    sol = _pack(tr.problem, lay2, r, tr.which, tr.tol, err)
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
