"""The collocation system: residual and analytic Jacobian, in block form and in sparse order.

Each segment ``j`` has its own mesh ``x_j`` (M_j nodes in [0, 1], see ``der.bvp.layout``); the
residual has ``13 (M_j - 1)`` Lobatto IIIA (Hermite-Simpson, 4th order, as in scipy's
``solve_bvp``) rows per segment and the ``13 m`` boundary/interface rows of
``der.bvp.boundary``, ordered along the ring; it is square. The continuation parameter is one
extra unknown, appended last.

The solver works on the block form (``system`` -> ``Blocks``, factored by ``AbdLU``, the
staircase elimination of ``der.bvp._abd``); ``evaluate`` and ``Layout.matrix`` give the same
Jacobian in sparse pattern order, for the tests. Newton and the tangent are in
``der.bvp.newton``, interval errors, energy and mesh adaptation in ``der.bvp.mesh``.
"""
from __future__ import annotations

import numpy as np

from der.bvp import _abd, _kernels
from der.bvp.boundary import conditions, end_values, kernel_data
from der.bvp.equations import NY
from der.bvp.layout import make_layout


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
