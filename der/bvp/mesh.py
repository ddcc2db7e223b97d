"""Interval errors, energy and mesh adaptation of a collocation solution.

The error of an interval is the relative residual of the cubic Hermite interpolant at the two
interior Lobatto points; ``refine`` inserts nodes where it exceeds the tolerance, ``coarsen``
removes every other node where it is far below, ``interpolate`` carries a nodal vector to other
meshes. ``diagnose`` computes the errors and the energy in one kernel call; the ``*_numpy``
functions are their numpy twins (the tests compare them).
"""
from __future__ import annotations

import numpy as np

from der.bvp import _kernels
from der.bvp.boundary import kernel_data
from der.bvp.collocation import evaluate
from der.bvp.equations import NY, energy_density

LOBATTO = (0.5 - np.sqrt(21) / 14, 0.5 + np.sqrt(21) / 14)   # interior 4-point Lobatto nodes


def _cubic(y0, y1, f0, f1, h, t):
    """The cubic Hermite interpolant of values ``y0, y1`` and slopes ``f0, f1`` (per unit sbar)
    on intervals of length ``h``, at fractions ``t`` (all broadcast together)."""
    return ((2 * t**3 - 3 * t**2 + 1) * y0 + (t**3 - 2 * t**2 + t) * h * f0
            + (-2 * t**3 + 3 * t**2) * y1 + (t**3 - t**2) * h * f1)


def _hermite(x, Y, F, t):
    """Cubic Hermite interpolant S and S' at fractions ``t`` of every interval.

    Returns S, dS of shape (M-1, len(t), 13) (dS with respect to sbar).
    """
    h = np.diff(x)[:, None, None]
    t = np.asarray(t)[None, :, None]
    y0, y1, f0, f1 = Y[:-1, None], Y[1:, None], F[:-1, None], F[1:, None]
    S = _cubic(y0, y1, f0, f1, h, t)
    dS = ((6 * t**2 - 6 * t) * y0 + (-6 * t**2 + 6 * t) * y1) / h \
        + (3 * t**2 - 4 * t + 1) * f0 + (3 * t**2 - 2 * t) * f1
    return S, dS


def diagnose(problem, layout, z, param, which="kappa"):
    """Interval errors (list of (M_j - 1,) arrays, see :func:`interval_errors`) and the energy
    ``U L / (G J)`` from one kernel call (``_kernels.diagnostics``)."""
    d = kernel_data(problem)
    kappa = param if which == "kappa" else problem.kappa
    err, tot = _kernels.diagnostics(layout.X, z.reshape(-1, NY), layout.sstart, d["seg"],
                                    problem.alpha, problem.beta, kappa, LOBATTO[0], LOBATTO[1])
    st = layout.sstart
    errs = [err[st[j]:st[j + 1] - 1] for j in range(layout.m)]
    return errs, problem.eta / 2 * problem.L_over_r * tot


def interval_errors(problem, layout, z, param, which="kappa"):
    """Relative collocation residual ``|S' - f(S)| / (1 + |f|)`` per interval (max over the two
    interior Lobatto points and the components), a list of arrays (M_j - 1,). Kernel version of
    :func:`interval_errors_numpy`."""
    return diagnose(problem, layout, z, param, which)[0]


def interval_errors_numpy(problem, layout, z, param, which="kappa"):
    """Numpy twin of :func:`interval_errors` (the tests compare them)."""
    kappa = param if which == "kappa" else problem.kappa
    _, _, aux = evaluate(problem, layout, z, param, which, want_jac=False)
    out = []
    for seg, x, Y, F in zip(problem.segments, layout.meshes, layout.split(z), aux["F"]):
        S, dS = _hermite(x, Y, F, LOBATTO)
        xs = (x[:-1, None] + np.diff(x)[:, None] * np.array(LOBATTO)[None, :]).ravel()
        f, _, _ = _kernels.point_rhs(xs, S.reshape(-1, NY), seg.xi, seg.k0, seg.cn_a, seg.cn_b,
                                     problem.alpha, problem.beta, kappa)
        f = f.reshape(S.shape)
        r = np.abs(dS - f) / (1 + np.abs(f))
        out.append(r.max(axis=(1, 2)))
    return out


def refine(problem, layout, z, param, tol, which="kappa", max_nodes=2000, errs=None):
    """Insert nodes where the interval error exceeds ``tol``.

    Returns ``(layout_new, z_new, changed, errs)``; z_new is the Hermite interpolant of z, errs the
    interval errors on the old mesh (pass them as ``errs`` if already computed).
    """
    if errs is None:
        errs = interval_errors(problem, layout, z, param, which)
    if max(e.max() for e in errs) <= tol:
        return layout, z, False, errs
    kappa = param if which == "kappa" else problem.kappa
    meshes, Ys = [], []
    for seg, x, Y, e in zip(problem.segments, layout.meshes, layout.split(z), errs):
        code = (e > tol).astype(np.int64) + (e > 100 * tol)   # nodes to insert per interval
        if len(x) >= max_nodes or not code.any():
            meshes.append(x)
            Ys.append(Y)
            continue
        F = _kernels.point_rhs(x, Y, seg.xi, seg.k0, seg.cn_a, seg.cn_b, problem.alpha,
                               problem.beta, kappa)[0]
        h = np.diff(x)
        S = np.empty((len(h), 3, NY))
        sel = np.nonzero(code)[0]               # the cubic interpolant only where nodes go in
        t = np.array([1 / 3, 0.5, 2 / 3])[None, :, None]
        S[sel] = _cubic(Y[sel][:, None], Y[sel + 1][:, None], F[sel][:, None],
                        F[sel + 1][:, None], h[sel][:, None, None], t)
        ends = np.cumsum(code + 1)              # new index of each interval's right node
        xs = np.empty(ends[-1] + 1)
        ys = np.empty((ends[-1] + 1, NY))
        xs[0], ys[0] = x[0], Y[0]
        xs[ends], ys[ends] = x[1:], Y[1:]
        one, two = code == 1, code == 2
        xs[ends[one] - 1] = x[:-1][one] + h[one] / 2
        ys[ends[one] - 1] = S[one, 1]
        xs[ends[two] - 2] = x[:-1][two] + h[two] * (1 / 3)
        ys[ends[two] - 2] = S[two, 0]
        xs[ends[two] - 1] = x[:-1][two] + h[two] * (2 / 3)
        ys[ends[two] - 1] = S[two, 2]
        meshes.append(xs)
        Ys.append(ys)
    new = layout.like(meshes)
    return new, new.join(Ys), True, errs


def coarsen(problem, layout, z, param, tol, which="kappa", factor=0.05, min_nodes=5):
    """Remove every other node where both adjacent intervals have error below ``factor * tol``.

    Returns ``(layout_new, z_new, changed)``; z_new keeps the values at the remaining nodes (it
    is no longer an exact discrete solution: re-solve before use).
    """
    errs = interval_errors(problem, layout, z, param, which)
    meshes, Ys, changed = [], [], False
    for x, Y, e in zip(layout.meshes, layout.split(z), errs):
        keep = np.ones(len(x), bool)
        small = e < factor * tol
        for i in range(1, len(x) - 1, 2):
            if small[i - 1] and small[i] and keep.sum() > min_nodes:
                keep[i] = False
        changed |= not keep.all()
        meshes.append(x[keep])
        Ys.append(Y[keep])
    if not changed:
        return layout, z, False
    new = layout.like(meshes)
    return new, new.join(Ys), True


def interpolate(layout_from, z, layout_to):
    """Piecewise-linear transfer of a nodal vector to another set of meshes (predictors only)."""
    out = []
    for xf, Y, xt in zip(layout_from.meshes, layout_from.split(z), layout_to.meshes):
        i = np.clip(np.searchsorted(xf, xt, side="right") - 1, 0, len(xf) - 2)
        w = ((xt - xf[i]) / (xf[i + 1] - xf[i]))[:, None]
        out.append(Y[i] * (1 - w) + Y[i + 1] * w)
    return layout_to.join(out)


def interpolate_bordered(layout_from, v, layout_to):
    """:func:`interpolate` of a vector (n + 1,) with the parameter last (a tangent, a predictor)."""
    return np.r_[interpolate(layout_from, v[:-1], layout_to), v[-1]]


def energy(problem, layout, z, param, which="kappa"):
    """Strain energy of the whole ring, ``U L / (G J)`` (Simpson on every interval)."""
    return diagnose(problem, layout, z, param, which)[1]


def energy_numpy(problem, layout, z, param, which="kappa"):
    """Numpy twin of :func:`energy` (the tests compare them)."""
    kappa = param if which == "kappa" else problem.kappa
    _, _, aux = evaluate(problem, layout, z, param, which, want_jac=False)
    total = 0.0
    for seg, x, Y, Ym in zip(problem.segments, layout.meshes, layout.split(z), aux["Ym"]):
        e = energy_density(x, Y, seg, problem.alpha, problem.beta, kappa)
        em = energy_density(0.5 * (x[:-1] + x[1:]), Ym, seg, problem.alpha, problem.beta, kappa)
        total += seg.xi * np.sum(np.diff(x) / 6 * (e[:-1] + 4 * em + e[1:]))
    return problem.eta / 2 * problem.L_over_r * total
