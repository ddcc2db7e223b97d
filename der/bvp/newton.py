"""Newton's method on the collocation system (fixed parameter or bordered by a local
parametrization, with chord updates) and the unit tangent of the solution curve."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from der.bvp.collocation import AbdLU, system

CHORD_MARGIN = 0.01  # a chord update converges linearly: certify two more digits (the residual
                     # then stays at the level Newton's quadratic last step reached, ~1e-11)


@dataclass
class NewtonResult:
    """Outcome of one Newton solve: ``z`` (n,), ``param``, ``success``, ``status`` (0 converged,
    1 iteration limit, 2 singular Jacobian, 3 diverged), ``message``, ``niter`` (residual
    evaluations), ``residual``, ``lu`` (the last factorization: the Jacobian at an earlier
    iterate) and ``nfactor`` (factorizations)."""

    z: np.ndarray
    param: float
    success: bool
    status: int
    message: str
    niter: int
    residual: float
    lu: object = None
    nfactor: int = 0
    U: float = float("nan")     # U L / GJ of the converged point (set by the continuation)


def pivot_index(layout, t):
    """Component of ``t`` (n + 1,) that parametrizes the curve locally: the largest weighted one."""
    return int(np.argmax(np.abs(t) * layout.sqrt_weights1))


def newton(problem, layout, z0, param0, which="kappa", arclength=None, tol=1e-9, maxiter=12,
           chord=True, max_evals=30):
    """Newton's method on the collocation system.

    ``arclength=None``: parameter fixed, square system in z. Otherwise ``(i, value)``: the
    parameter is an unknown and the local parametrization ``(z, param)[i] = value`` closes the
    system (Rheinboldt's choice of ``i``, the largest tangent component, keeps the bordered matrix
    nonsingular through folds and sparse: its last row is a unit vector). The start
    ``(z0, param0)`` must satisfy the condition.

    ``chord``: reuse the factorization while it contracts well (update ratio below 0.3): from a
    good predictor the Jacobian at the first iterate is accurate to the predictor's error, and an
    iteration then costs a residual and a solve instead of a Jacobian and a factorization. A
    chord update that contracts worse than 0.5 is undone and the Jacobian refreshed at the point
    it started from. ``maxiter`` bounds the factorizations, ``max_evals`` the residual
    evaluations. Converged when the scaled update (or, from the contraction estimate, the
    remaining error) is below ``tol`` (``CHORD_MARGIN * tol`` after a chord update) and the
    residual before the update below 1e-4.
    """
    z, p = z0.copy(), float(param0)
    n = layout.n
    bordered = None if arclength is None else arclength[0]
    last = np.inf
    rnorm = np.inf
    prev = 0.0
    lu, nfact, fresh = None, 0, False
    z_old, p_old = z, p              # the point a chord step started from (set at each step)
    rhs = np.zeros(n + 1)
    for it in range(1, max_evals + 1):
        fresh = lu is None
        if fresh and nfact >= maxiter:
            break
        bl = system(problem, layout, z, p, which, want_jac=fresh)
        res = bl.res
        rnorm = float(np.abs(res).max())
        if not np.isfinite(rnorm) or rnorm > 1e3 * max(last, 1e-3):
            if not fresh:                   # a chord step went wrong: refresh and retry
                z, p, lu = z_old, p_old, None
                continue
            return NewtonResult(z, p, False, 3, "Newton diverged", it, rnorm, nfactor=nfact)
        if fresh:
            try:
                lu = AbdLU(bl, bordered)
            except RuntimeError as exc:
                return NewtonResult(z, p, False, 2, f"singular Jacobian ({exc})", it, rnorm,
                                    nfactor=nfact)
            nfact += 1
        if arclength is None:
            dz = lu.solve(-res)
        else:
            rhs[:n] = -res
            dz = lu.solve(rhs)
        step = float(np.abs(dz).max())              # nan or inf if any entry is
        if not math.isfinite(step):
            return NewtonResult(z, p, False, 2, "singular Jacobian", it, rnorm, nfactor=nfact)
        known = prev > 0
        theta = step / prev if known else 1.0      # contraction estimate
        if not fresh and theta > 0.5:
            lu = None                                 # slow chord: refresh at the same point
            continue
        z_old, p_old = z, p
        z = z + dz[:n]
        if arclength is not None:
            p += dz[n]
        prev, last = step, rnorm
        scale = tol * (1 + np.abs(z).max())
        if not fresh:
            scale *= CHORD_MARGIN
        if (step < scale or (theta < 0.1 and step * theta / (1 - theta) < scale)) and rnorm < 1e-4:
            res = system(problem, layout, z, p, which, want_jac=False).res
            rn = float(np.abs(res).max())
            return NewtonResult(z, p, True, 0, "converged", it, rn, lu, nfact)
        if not chord or (known and theta > 0.3):
            lu = None
    return NewtonResult(z, p, False, 1, "iteration limit reached", it, rnorm, None, nfact)


def tangent(layout, problem, z, p, which, t_prev, lu=None):
    """Unit tangent (n + 1,) of the solution curve at (z, p), oriented along ``t_prev``.

    Solves ``[G_z G_p; e_i^T] t = [0; 1]`` (i the pivot component of ``t_prev``) and normalizes in
    the weighted L2 metric. ``lu``: factors of that matrix from the corrector, reused instead of
    a fresh factorization (with chord iterations the Jacobian at the predictor or at the last
    refresh, so the tangent is accurate to the predictor's error: enough for the next predictor
    and the sign test of a fold; fold location uses fresh Jacobians).
    """
    w = layout.weights1
    rhs = np.zeros(layout.n + 1)
    rhs[-1] = 1.0
    if lu is None:
        lu = AbdLU(system(problem, layout, z, p, which), pivot_index(layout, t_prev))
    t = lu.solve(rhs)
    # sums, not BLAS dot products: a threaded BLAS on a busy machine spends milliseconds waking
    # its threads for each of these
    t = t / math.sqrt(np.sum(w * t * t))
    return t if np.sum(w * t * t_prev) >= 0 else -t
