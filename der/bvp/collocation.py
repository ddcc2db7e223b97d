"""Collocation on per-segment meshes: residual, analytic Jacobian, Newton, mesh adaptation.

Each segment ``j`` has its own mesh ``x_j`` (M_j nodes in [0, 1]); the unknowns are all nodal
values, stacked segment by segment (``Y_j`` of shape (M_j, 13), node-major). The residual has
``13 (M_j - 1)`` Lobatto IIIA (Hermite-Simpson, 4th order, as in scipy's ``solve_bvp``) rows per
segment and the ``13 m`` boundary/interface rows of ``der.bvp.boundary``, ordered along the ring
(see ``Layout``); it is square. The continuation parameter is one extra unknown, appended last.

The solver works on the block form (``system`` -> ``Blocks``, factored by ``AbdLU``, the
staircase elimination of ``der.bvp._abd``); ``evaluate`` and ``Layout.matrix`` give the same
Jacobian in sparse pattern order, for the tests.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from der.bvp import _abd, _kernels
from der.bvp.boundary import conditions, end_values, kernel_data, n_start_conditions, sparsity
from der.bvp.equations import NY, energy_density

CHORD_MARGIN = 0.01  # a chord update converges linearly: certify two more digits (the residual
                     # then stays at the level Newton's quadratic last step reached, ~1e-11)
LOBATTO = (0.5 - np.sqrt(21) / 14, 0.5 + np.sqrt(21) / 14)   # interior 4-point Lobatto nodes


class Layout:
    """Index bookkeeping and the fixed sparsity pattern for one set of meshes.

    Unknowns are ordered along the ring (segment by segment, node by node) and the rows so that
    the matrix is banded: the conditions at s = 0, the collocation rows of segment 0, the 13
    conditions of interface 0, segment 1, ..., the end (or closure) conditions.

    Attributes
    ----------
    meshes : list of ndarray (M_j,)
    off : ndarray, shape (m + 1,)   first unknown of each segment (and the total n)
    n : int                         number of nodal unknowns (= number of residual rows)
    crow : ndarray, shape (m,)      first collocation row of each segment
    bcrow : ndarray, shape (13 m,)  row of each condition of ``boundary.conditions``
    rows, cols : ndarray            COO pattern of the (n + 1) x (n + 1) bordered matrix
    weights : ndarray, shape (n,)   L2 (trapezoid) weights times the component scales squared
    """

    def __init__(self, meshes, scales=None, nstart=6, bc_mask=None):
        self.scales = np.ones(NY) if scales is None else np.asarray(scales, float)
        self.meshes = [np.asarray(x, float) for x in meshes]
        for j, x in enumerate(self.meshes):
            if x.ndim != 1 or len(x) < 2 or x[0] != 0.0 or x[-1] != 1.0 or np.any(np.diff(x) <= 0):
                raise ValueError(f"mesh {j}: need increasing nodes from 0 to 1")
        m = len(self.meshes)
        M = np.array([len(x) for x in self.meshes])
        self.m, self.M, self.nstart = m, M, nstart
        self.bc_mask = np.ones((NY * m, 2 * NY * m), bool) if bc_mask is None else bc_mask
        self.off = np.concatenate(([0], np.cumsum(NY * M)))
        self.n = int(self.off[-1])
        self.ia = self.off[:-1].copy()                       # first column of ya_j
        self.ib = self.off[:-1] + NY * (M - 1)               # first column of yb_j
        ncol = NY * (M - 1)
        self.crow = nstart + np.concatenate(([0], np.cumsum(ncol + NY)[:-1]))
        bcrow = [np.arange(nstart)]
        for j in range(m - 1):
            bcrow.append(self.crow[j] + ncol[j] + np.arange(NY))
        bcrow.append(self.crow[-1] + ncol[-1] + np.arange(NY * m - nstart - NY * (m - 1)))
        self.bcrow = np.concatenate(bcrow)
        self.X = np.concatenate(self.meshes)                 # all nodes, in ring order
        self.sstart = np.concatenate(([0], np.cumsum(M))).astype(np.int64)   # segment starts
        self.weights = self._l2_weights()
        self.weights1 = np.append(self.weights, 1.0)        # with the parameter's weight
        self.sqrt_weights1 = np.sqrt(self.weights1)
        self._pattern = False

    def like(self, meshes):
        """A layout for other meshes of the same problem."""
        return Layout(meshes, self.scales, self.nstart, self.bc_mask)

    @property
    def rows(self):
        self._build_pattern()
        return self._rows

    @property
    def cols(self):
        self._build_pattern()
        return self._cols

    def _build_pattern(self):
        """COO pattern and CSC permutations of the sparse form (built on first use: the
        solver itself uses the block form of ``system`` and ``AbdLU``)."""
        if self._pattern:
            return
        self._pattern = True
        r13 = np.arange(NY)
        rr, cc = [], []
        for j in range(self.m):
            k = np.arange(self.M[j] - 1)
            R = self.crow[j] + NY * k[:, None, None] + r13[None, :, None]
            CA = self.off[j] + NY * k[:, None, None] + r13[None, None, :]
            for C in (CA, CA + NY):
                rr.append(np.broadcast_to(R, (len(k), NY, NY)).ravel())
                cc.append(np.broadcast_to(C, (len(k), NY, NY)).ravel())
        ecols = np.concatenate([np.r_[a + r13, b + r13] for a, b in zip(self.ia, self.ib)])
        bi, bj = np.nonzero(self.bc_mask)
        rr.append(self.bcrow[bi])
        cc.append(ecols[bj])
        n = self.n
        rr.append(np.arange(n))
        cc.append(np.full(n, n))                   # d/dparam column
        rr.append(np.full(n + 1, n))
        cc.append(np.arange(n + 1))           # arclength row
        self._rows, self._cols = np.concatenate(rr), np.concatenate(cc)
        nnz = len(self._rows)
        P = sp.coo_matrix((np.arange(1, nnz + 1, dtype=float), (self._rows, self._cols)),
                          shape=(n + 1, n + 1)).tocsc()
        self._perm = P.data.astype(np.int64) - 1
        self._indices, self._indptr = P.indices, P.indptr
        k = nnz - 2 * n - 1
        Q = sp.coo_matrix((np.arange(1, k + 1, dtype=float), (self._rows[:k], self._cols[:k])),
                          shape=(n, n)).tocsc()
        self._perm_sq = Q.data.astype(np.int64) - 1
        self._indices_sq, self._indptr_sq = Q.indices, Q.indptr

    def _l2_weights(self):
        """Trapezoid weights of the nodal unknowns for a mesh-independent L2 inner product."""
        wn = []
        for x in self.meshes:
            h = np.diff(x) / 2
            w = np.empty(len(x))
            w[:-1] = h
            w[-1] = 0.0
            w[1:] += h
            wn.append(w)
        return (np.concatenate(wn)[:, None] * (self.scales ** 2 / self.m)[None, :]).ravel()

    def split(self, z):
        """Flat nodal vector (n,) -> list of (M_j, 13) views."""
        return [z[self.off[j]:self.off[j + 1]].reshape(-1, NY) for j in range(self.m)]

    def join(self, Ys):
        return np.concatenate([np.asarray(Y).ravel() for Y in Ys])

    def bordered(self, vals, i):
        """CSC matrix ``[G_z G_p; e_i^T]`` (n + 1, n + 1) from ``evaluate``'s values."""
        self._build_pattern()
        n = self.n
        k = len(self._perm_sq)
        data = vals[:k][self._perm_sq]
        indices, indptr = self._indices_sq, self._indptr_sq
        if i < n:
            pos = indptr[i + 1]
            data = np.insert(data, pos, 1.0)
            indices = np.insert(indices, pos, n)
            indptr = indptr.copy()
            indptr[i + 1:] += 1
            corner = 0.0
        else:
            corner = 1.0
        data = np.r_[data, vals[k:k + n], corner]
        indices = np.r_[indices, np.arange(n + 1, dtype=indices.dtype)]
        indptr = np.r_[indptr, indptr[-1] + n + 1]
        return sp.csc_matrix((data, indices, indptr), shape=(n + 1, n + 1))

    def matrix(self, vals, bordered):
        """CSC matrix from values listed in pattern order."""
        self._build_pattern()
        if bordered:
            return sp.csc_matrix((vals[self._perm], self._indices, self._indptr),
                                 shape=(self.n + 1, self.n + 1))
        k = len(self._perm_sq)
        return sp.csc_matrix((vals[:k][self._perm_sq], self._indices_sq, self._indptr_sq),
                             shape=(self.n, self.n))


def make_layout(problem, meshes, scales=None):
    """Layout for ``problem`` on ``meshes`` (the conditions' sparsity is computed once here)."""
    return Layout(meshes, scales, n_start_conditions(problem), sparsity(problem))


def evaluate(problem, layout, z, param, which="kappa", want_jac=True):
    """Residual and Jacobian values at the nodal vector ``z`` (n,) and parameter ``param``.

    Returns
    -------
    res : ndarray, shape (n,)
    vals : ndarray or None
        Jacobian entries in the pattern order of ``layout`` without the arclength row, i.e. the
        d/dY entries followed by the d/dparam column (n entries).
    aux : dict  slopes ``F`` and midpoints ``Ym`` per segment
    """
    kappa = param if which == "kappa" else problem.kappa
    Ys = layout.split(z)
    res = np.empty(layout.n)
    blocks, dpar, Fs, Yms = [], np.empty(layout.n), [], []
    a, b = problem.alpha, problem.beta
    for j, (seg, x, Y) in enumerate(zip(problem.segments, layout.meshes, Ys)):
        R, A, B, Rk, F, Ym = _kernels.segment_residual(x, Y, seg.xi, seg.k0, seg.cn_a, seg.cn_b,
                                                       a, b, kappa, want_jac)
        r0 = layout.crow[j]
        r1 = r0 + R.size
        res[r0:r1] = R.ravel()
        dpar[r0:r1] = Rk.ravel() if which == "kappa" else 0.0
        blocks += [A.ravel(), B.ravel()]
        Fs.append(F)
        Yms.append(Ym)
    ya = np.array([Y[0] for Y in Ys])
    yb = np.array([Y[-1] for Y in Ys])
    bres, E, dp = conditions(problem, ya, yb, param, which)
    res[layout.bcrow] = bres
    dpar[layout.bcrow] = dp
    if not want_jac:
        return res, None, {"F": Fs, "Ym": Yms}
    vals = np.concatenate(blocks + [E[layout.bc_mask], dpar])
    return res, vals, {"F": Fs, "Ym": Yms}


class _Pool:
    """Reused work arrays of the kernels (the Jacobian blocks, the LU panels): a fresh array of
    a few megabytes costs its page faults on every call, as much as the factorization itself on
    the full ring's meshes. ``take(rows, tail)`` returns an array of at least ``rows`` rows;
    ``give`` puts it back (the owners, ``Blocks`` and ``AbdLU``, do so when they are freed)."""

    def __init__(self, keep=4):
        self.free, self.keep = {}, keep

    def take(self, rows, tail):
        lst = self.free.get(tail)
        if lst:
            for k, a in enumerate(lst):
                if rows <= a.shape[0] <= 2 * rows + 64:
                    return lst.pop(k)
        return np.empty((int(rows * 1.25) + 16,) + tail)

    def give(self, a):
        if a is None:
            return
        lst = self.free.setdefault(a.shape[1:], [])
        if len(lst) < self.keep:
            lst.append(a)


_POOL = _Pool()


class Blocks:
    """The collocation system at one point in the block form of ``der.bvp._abd``.

    res (n,), T0 (ns, 13), C (N - 1, 13, 26), Te (13 - ns, 13), dpar (n,): see
    ``_kernels.system``. ``column(i)`` is column i of G_z (n,).
    """

    __slots__ = ("res", "T0", "C", "Te", "dpar", "ns", "_bufs")

    def __init__(self, res, T0, C, Te, dpar, bufs=()):
        self.res, self.T0, self.C, self.Te, self.dpar = res, T0, C, Te, dpar
        self.ns = T0.shape[0]
        self._bufs = bufs

    def __del__(self):
        try:
            for b in self._bufs:
                _POOL.give(b)
        except Exception:          # pragma: no cover - interpreter shutdown
            pass

    def column(self, i):
        """Column ``i`` of G_z, dense (n,)."""
        n, ns = len(self.res), self.ns
        k, c = divmod(i, NY)
        col = np.zeros(n)
        N = n // NY
        if k == 0:
            col[:ns] = self.T0[:, c]
        else:
            col[ns + NY * (k - 1):ns + NY * k] = self.C[k - 1, :, NY + c]
        if k < N - 1:
            col[ns + NY * k:ns + NY * (k + 1)] = self.C[k, :, c]
        else:
            col[ns + NY * k:] = self.Te[:, c]
        return col

    def dense(self):
        """G_z as a dense array (tests)."""
        return np.column_stack([self.column(i) for i in range(len(self.res))])


def system(problem, layout, z, param, which="kappa", want_jac=True):
    """Residual and Jacobian blocks of the whole system in one kernel call (``Blocks``).

    Same residual as :func:`evaluate` (its pattern-order twin, built from the per-segment kernel
    and ``boundary.conditions``); the tests compare the two.
    """
    d = kernel_data(problem)
    if not d.get("checked") and not d.get("checking"):
        d["checking"] = True
        try:
            _check_kernel(problem)
        finally:
            d["checking"] = False
        d["checked"] = True
    kappa = param if which == "kappa" else problem.kappa
    ev, edp = end_values(problem, param, which)
    N = len(layout.X)
    if want_jac:
        bufs = (_POOL.take(N, (NY, 2 * NY)), _POOL.take(N, (NY, NY)))
    else:
        bufs = (np.empty((0, NY, 2 * NY)), np.empty((1, NY, NY)))
    out = _kernels.system(layout.X, z.reshape(-1, NY), layout.sstart, d["seg"], d["cond"],
                          problem.alpha, problem.beta, kappa, 1.0 if which == "kappa" else 0.0,
                          ev, edp, want_jac, *bufs,
                          problem.theta if which == "kappa" else param,
                          1.0 if which == "theta" else 0.0)
    return Blocks(*out, bufs=bufs if want_jac else ())


def _check_kernel(problem):
    """Once per problem: the block kernel's conditions (``boundary.kernel_data``, written for the
    condition kinds that exist) must reproduce ``boundary.conditions``, residual, Jacobian and
    d/dparam; raises NotImplementedError otherwise (a new kind of condition needs the kernel
    extended)."""
    rng = np.random.default_rng(0)
    lay = make_layout(problem, [np.array([0.0, 0.4, 1.0])] * problem.m)
    Z = rng.normal(size=(lay.M.sum(), NY)) * 0.3
    ia, ib = lay.sstart[:-1], lay.sstart[1:] - 1
    r13 = np.arange(NY)
    cols = np.concatenate([np.r_[NY * a + r13, NY * b + r13] for a, b in zip(ia, ib)])
    for which in ("kappa", "theta"):
        res, E, dp = conditions(problem, Z[ia], Z[ib], 0.37, which)
        bl = system(problem, lay, Z.ravel(), 0.37, which)
        Ek = bl.dense()[lay.bcrow][:, cols]
        tol = 1e-12 * max(1.0, np.abs(E).max(), np.abs(res).max())
        if not (np.abs(bl.res[lay.bcrow] - res).max() < tol and np.abs(Ek - E).max() < tol
                and np.abs(bl.dpar[lay.bcrow] - dp).max() < tol):
            raise NotImplementedError(f"der.bvp: the block kernel does not reproduce the "
                                      f"conditions of {problem.name or 'this problem'}")


class AbdLU:
    """Factors of the collocation matrix (``bordered=None``: G_z) or of the bordered matrix
    ``[G_z G_p; e_i^T]`` (``bordered=i``), by the staircase elimination of ``der.bvp._abd``.

    ``solve(b)`` takes (n,) or, bordered, (n + 1,) right-hand sides. Raises ``RuntimeError``
    when a pivot is exactly zero (as SuperLU does).
    """

    def __init__(self, blocks, bordered=None):
        n = len(blocks.res)
        self.n, self.ns, self.i = n, blocks.ns, bordered
        if bordered is None:
            skip, dcol, self._c = -1, np.zeros(0), None
        elif bordered < n:
            skip, dcol, self._c = bordered, blocks.dpar, blocks.column(bordered)
        else:
            skip, dcol, self._c = -1, np.zeros(0), blocks.dpar
        self.skip = skip
        N = n // NY
        self._buf = _POOL.take(N, (self.ns + NY + 1, 2 * NY + 1))
        *self._f, status = _abd.factor(blocks.T0, blocks.C, blocks.Te, dcol, skip, self._buf)
        if status != 0:
            raise RuntimeError("Factor is exactly singular" if status == 2 else
                               f"factor: work array of the wrong shape ({status})")

    def __del__(self):
        try:
            _POOL.give(getattr(self, "_buf", None))
        except Exception:          # pragma: no cover - interpreter shutdown
            pass

    def solve(self, b):
        n = self.n
        if self.i is None:
            return _abd.solve(*self._f, self.ns, self.skip, np.ascontiguousarray(b, float))
        beta = float(b[n])
        out = np.empty(n + 1)
        out[:n] = _abd.solve(*self._f, self.ns, self.skip,
                             b[:n] - beta * self._c if beta != 0.0 else b[:n])
        if self.i < n:
            out[n] = out[self.i]
            out[self.i] = beta
        else:
            out[n] = beta
        return out


def _hermite(x, Y, F, t):
    """Cubic Hermite interpolant S and S' at fractions ``t`` of every interval.

    Returns S, dS of shape (M-1, len(t), 13) (dS with respect to sbar).
    """
    h = np.diff(x)[:, None, None]
    t = np.asarray(t)[None, :, None]
    y0, y1, f0, f1 = Y[:-1, None], Y[1:, None], F[:-1, None], F[1:, None]
    S = (2 * t**3 - 3 * t**2 + 1) * y0 + (t**3 - 2 * t**2 + t) * h * f0 \
        + (-2 * t**3 + 3 * t**2) * y1 + (t**3 - t**2) * h * f1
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
        hs = h[sel][:, None, None]
        S[sel] = ((2 * t**3 - 3 * t**2 + 1) * Y[sel][:, None] + (t**3 - 2 * t**2 + t) * hs
                  * F[sel][:, None] + (-2 * t**3 + 3 * t**2) * Y[sel + 1][:, None]
                  + (t**3 - t**2) * hs * F[sel + 1][:, None])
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
