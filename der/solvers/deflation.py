"""Deflated Newton (Farrell, Birkisson & Funke 2015, SIAM J. Sci. Comput. 37 A2026): new
equilibria of the free ring away from those already known.

The residual is the gradient ``g(u)`` of the energy with the rigid modes projected out. Deflation
solves ``G(u) = M(u) g(u) = 0`` with the deflation operator ``M(u) = prod_k (1 / d_k(u)^p +
shift)``, where ``d_k`` is the RMS node distance from ``u`` to the known state ``u_k`` *after the
best proper rigid motion* (Kabsch): the metric quotients out the rigid motions, so a known state
moved rigidly stays deflated, and the gradient of ``d_k`` is the aligned node difference over
``N d_k`` (the optimal rotation is stationary). ``G`` has no root at any ``u_k`` and the same roots
as ``g`` elsewhere. Its Newton step is the plain Newton step ``delta`` scaled (Sherman-Morrison
on ``J_G = M J + g grad M^T``):

    delta_G = delta / (1 - grad(log M) . delta)

so deflation is a small modification of Newton's step. The plain step solves ``H p = -g`` in
the pinned gauge of the relaxation (banded LU, for any index), its rigid part projected out,
so saddles are roots as much as minima: the caller judges stability. A backtracking search on
``|G|`` and a step cap keep it from flying off.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from der.analysis.identity import kabsch


@dataclass
class DeflationResult:
    state: object
    converged: bool
    status: str            # "converged" | "max_iter" | "stalled" | "diverged" | "deflated"
    message: str
    iterations: int
    energy: float
    grad_norm: float
    min_distance: float    # RMS distance / L to the nearest known state at the end
    history: list = field(default_factory=list)


def deflation(x, known, power=2.0, shift=1.0):
    """(M, dlogM): the deflation operator at positions ``x`` (N, 3) and the gradient of its log
    with respect to the node positions (N, 3), over the known centrelines ``known``."""
    N = len(x)
    logm = 0.0
    grad = np.zeros_like(x)
    for xk in known:
        R, ck, cx, d = kabsch(xk, x)
        d = max(d, 1e-300)
        r = x - ((xk - ck) @ R.T + cx)              # aligned difference; grad d = r / (N d)
        m = d ** -power + shift
        logm += np.log(m)
        grad += (-power * d ** (-power - 2) / N / m) * r
    return float(np.exp(logm)), grad


def _newton_step(model, s, g):
    """The plain Newton step in the pinned gauge of :func:`der.model.assembly.pin_gauge`
    (springs on the six rigid motions), by banded LU (the Hessian may be indefinite), its
    rigid part projected out. Returns (step, rigid modes)."""
    from scipy.linalg import solve_banded

    from der.model.assembly import pin_gauge

    _, _, hv, hs = model.local_hessians(s)
    ab = np.array(model.banded(hv, hs), order="F")
    pin_gauge(model.layout, s.t[0], ab)
    bw, n = model.bw, ab.shape[1]
    full = np.zeros((2 * bw + 1, n))
    full[: bw + 1] = ab
    for k in range(1, bw + 1):
        full[bw + k, : n - k] = ab[bw - k, k:]
    with np.errstate(all="ignore"):
        try:
            y = solve_banded((bw, bw), full, model.layout.to_band(-g), check_finite=False)
        except (ValueError, np.linalg.LinAlgError):
            return np.full_like(g, np.nan), None
    modes = model.rigid(s)
    return modes.project(model.layout.from_band(y)), modes


def _residual(model, s, known, power, shift):
    E, g = model.energy_grad(s)
    g = model.rigid(s).project(g)
    m, dlog = deflation(s.x, known, power, shift) if known else (1.0, None)
    return E, g, m, dlog


def deflated_newton(model, state, known, power=2.0, shift=1.0, tol=1e-8, max_iter=60,
                    max_step=0.2) -> DeflationResult:
    """Deflated Newton from ``state`` away from the centrelines ``known`` (each (N, 3), / L).
    ``max_step``: cap on the largest node displacement of a step, / L. Non-convergence is a
    status, never an exception; a converged point is an equilibrium of any index."""
    from der.linalg import single_thread

    with single_thread():
        return _deflated(model, state, [np.asarray(k) for k in known], power, shift, tol,
                         max_iter, max_step)


def _deflated(model, s, known, power, shift, tol, max_iter, max_step):
    hist = []
    E, g, m, dlog = _residual(model, s, known, power, shift)
    for it in range(max_iter + 1):
        if not (np.isfinite(E) and np.all(np.isfinite(g))):
            return _result(s, False, "diverged", "energy or gradient not finite", it, E, g, known,
                           hist)
        gn = float(np.abs(g).max())
        hist.append((E, gn, m))
        if gn < tol:
            return _result(s, True, "converged", f"gradient {gn:.2e} < tol {tol:.1e}", it, E, g,
                           known, hist)
        if it == max_iter:
            break
        p, _ = _newton_step(model, s, g)
        if not np.all(np.isfinite(p)):
            return _result(s, False, "stalled", "singular Newton system", it, E, g, known, hist)
        if dlog is not None:  # the deflated step: the Newton step scaled (Sherman-Morrison)
            den = 1.0 - float((dlog * p.reshape(-1, 4)[:, :3]).sum())
            if abs(den) > 1e-12:
                p = p / den
        big = np.abs(p.reshape(-1, 4)[:, :3]).max()
        if big > max_step:
            p *= max_step / big
        r0 = m * np.linalg.norm(g)
        for _ in range(12):  # backtracking on |G| = M |g|
            s2 = s.retracted(p)
            E2, g2, m2, dlog2 = _residual(model, s2, known, power, shift)
            if np.isfinite(E2) and m2 * np.linalg.norm(g2) < r0:
                break
            p = 0.5 * p
        else:
            return _result(s, False, "stalled", f"no step lowers |G| (gradient {gn:.2e})", it,
                           E, g, known, hist)
        s, E, g, m, dlog = s2, E2, g2, m2, dlog2
    return _result(s, False, "max_iter", f"{max_iter} iterations, gradient {gn:.2e}", max_iter,
                   E, g, known, hist)


def _result(s, ok, status, msg, it, E, g, known, hist):
    dmin = min((kabsch(k, s.x)[3] for k in known), default=np.inf)
    return DeflationResult(s, ok, status, msg, it, float(E), float(np.abs(g).max()),
                           float(dmin), hist)
