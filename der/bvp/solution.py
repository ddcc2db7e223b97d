"""One point of a BVP solution curve: the result types, the corrector and ``solve``.

``correct`` is Newton with mesh refinement until the collocation error is below the tolerance
(at a fixed parameter, or on the local parametrization of a continuation step); ``solve``
converges one point from a guess; ``pack`` turns Newton's result into a ``BvpSolution`` (energy,
reaction moment, error). ``BvpPath`` is what ``der.bvp.continuation.trace`` returns.
Non-convergence is reported in the result (``status``, ``message``, ``success``), never raised.
"""
from __future__ import annotations

import math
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
    def energy(self):
        """U L / (G J): the name der's continuation uses (``PathPoint.energy``)."""
        return self.U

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
    def energy(self):
        """U L / (G J) per point: the name der's continuation uses."""
        return self.U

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


def pack(problem, layout, res, which, err=None):
    """The BvpSolution of Newton's result ``res`` on ``layout`` (``err``: its interval error, if
    known)."""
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


def correct(problem, layout, z, p, which, tol, arclength=None, max_refine=8):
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
            t = mesh.interpolate_bordered(layout, t, new)
            zr = mesh.interpolate_bordered(layout, zr, new)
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
    res, layout, _, _, err = correct(problem, layout, z, param, which, tol)
    return pack(problem, layout, res, which, err)
