"""Numba kernels of the collocation solver: plain arrays in, plain arrays out.

Each kernel has a numpy twin (``der.bvp.equations.rhs``/``rhs_jac`` for the point functions,
``der.bvp.collocation.segment_residual_numpy`` for the segment residual); tests compare them.
"""
from __future__ import annotations

from collections import namedtuple

import numba
import numpy as np

NY = 13

# Structured kernel arguments (numba takes named tuples of arrays; built by boundary.kernel_data)
SegData = namedtuple("SegData", "xi k0 cn_a cn_b")
SegData.__doc__ = "Segment data, each (m,): length over r, k0 r, kn r per unit kappa at 0 and 1."
CondData = namedtuple("CondData", "s_idx s_val Ma Mb c0 ck end_kind Lc load_j A1 A2")
CondData.__doc__ = """Conditions for ``system``: start rows ``Z[0, s_idx] - s_val`` (ns,);
interfaces ``Ma ya_{j+1} + Mb yb_j - c0 - kappa ck`` ((m - 1, 13, 13), (m - 1, 13)); ``end_kind``
0 free quarter end, 1 bending end, 2 full-ring closure; ``Lc`` (4, 4) the closure's map of q(L)
(conj(gauge q) * q * closure); ``load_j`` the load interface (-1: none), whose rows 3..5 add
``(cos(theta) A1 + sin(theta) A2) q`` on the frame right of it (A1, A2 (3, 4))."""


@numba.njit(cache=True)
def _point(s, y, xi, k0, cn_a, cn_b, a, b, kappa, f, fk, J, want_jac):
    """f(y), df/dkappa and (if ``want_jac``) df/dy at one point, written into f, fk, J."""
    dkn_dk = cn_a + (cn_b - cn_a) * s
    ddkn_dk = cn_b - cn_a
    kn = kappa * dkn_dk
    dkn = kappa * ddkn_dk
    N1, N2, N3, k1, k2, k3 = y[0], y[1], y[2], y[3], y[4], y[5]
    q0, q1, q2, q3 = y[9], y[10], y[11], y[12]
    f[0] = xi * (N2 * k3 - N3 * k2)
    f[1] = xi * (N3 * k1 - N1 * k3)
    f[2] = xi * (N1 * k2 - N2 * k1)
    f[3] = xi * (N2 + (b - 1) * k2 * k3 - b * kn * k3) / a
    f[4] = dkn - xi * (N1 + (a - 1) * k1 * k3 - a * k0 * k3) / b
    f[5] = xi * ((a - b) * k1 * k2 - a * k0 * k2 + b * kn * k1)
    f[6] = 2 * xi * (q1 * q3 + q0 * q2)
    f[7] = 2 * xi * (q2 * q3 - q0 * q1)
    f[8] = 2 * xi * (q0 * q0 + q3 * q3 - 0.5)
    h = 0.5 * xi
    f[9] = h * (-q1 * k1 - q2 * k2 - q3 * k3)
    f[10] = h * (q0 * k1 - q3 * k2 + q2 * k3)
    f[11] = h * (q3 * k1 + q0 * k2 - q1 * k3)
    f[12] = h * (-q2 * k1 + q1 * k2 + q0 * k3)
    for i in range(NY):
        fk[i] = 0.0
    fk[3] = -xi * b * k3 * dkn_dk / a
    fk[4] = ddkn_dk
    fk[5] = xi * b * k1 * dkn_dk
    if not want_jac:
        return
    for i in range(NY):
        for j in range(NY):
            J[i, j] = 0.0
    J[0, 1] = xi * k3
    J[0, 2] = -xi * k2
    J[0, 4] = -xi * N3
    J[0, 5] = xi * N2
    J[1, 0] = -xi * k3
    J[1, 2] = xi * k1
    J[1, 3] = xi * N3
    J[1, 5] = -xi * N1
    J[2, 0] = xi * k2
    J[2, 1] = -xi * k1
    J[2, 3] = -xi * N2
    J[2, 4] = xi * N1
    J[3, 1] = xi / a
    J[3, 4] = xi * (b - 1) * k3 / a
    J[3, 5] = xi * ((b - 1) * k2 - b * kn) / a
    J[4, 0] = -xi / b
    J[4, 3] = -xi * (a - 1) * k3 / b
    J[4, 5] = -xi * ((a - 1) * k1 - a * k0) / b
    J[5, 3] = xi * ((a - b) * k2 + b * kn)
    J[5, 4] = xi * ((a - b) * k1 - a * k0)
    J[6, 9] = 2 * xi * q2
    J[6, 10] = 2 * xi * q3
    J[6, 11] = 2 * xi * q0
    J[6, 12] = 2 * xi * q1
    J[7, 9] = -2 * xi * q1
    J[7, 10] = -2 * xi * q0
    J[7, 11] = 2 * xi * q3
    J[7, 12] = 2 * xi * q2
    J[8, 9] = 4 * xi * q0
    J[8, 12] = 4 * xi * q3
    J[9, 3] = -h * q1
    J[9, 4] = -h * q2
    J[9, 5] = -h * q3
    J[9, 10] = -h * k1
    J[9, 11] = -h * k2
    J[9, 12] = -h * k3
    J[10, 3] = h * q0
    J[10, 4] = -h * q3
    J[10, 5] = h * q2
    J[10, 9] = h * k1
    J[10, 11] = h * k3
    J[10, 12] = -h * k2
    J[11, 3] = h * q3
    J[11, 4] = h * q0
    J[11, 5] = -h * q1
    J[11, 9] = h * k2
    J[11, 10] = -h * k3
    J[11, 12] = h * k1
    J[12, 3] = -h * q2
    J[12, 4] = h * q1
    J[12, 5] = h * q0
    J[12, 9] = h * k3
    J[12, 10] = h * k2
    J[12, 11] = -h * k1


@numba.njit(cache=True)
def point_rhs(s, y, xi, k0, cn_a, cn_b, a, b, kappa):
    """Kernel twin of ``equations.rhs`` / ``rhs_jac``: ``(f (m,13), fk (m,13), J (m,13,13))``."""
    m = s.shape[0]
    f = np.empty((m, NY))
    fk = np.empty((m, NY))
    J = np.empty((m, NY, NY))
    for i in range(m):
        _point(s[i], y[i], xi, k0, cn_a, cn_b, a, b, kappa, f[i], fk[i], J[i], True)
    return f, fk, J


@numba.njit(cache=True)
def segment_residual(x, Y, xi, k0, cn_a, cn_b, a, b, kappa, want_jac):
    """Lobatto IIIA (Hermite-Simpson) collocation residual of one segment.

    Parameters: ``x`` (M,) mesh in [0, 1]; ``Y`` (M, 13) nodal values.
    Returns ``R`` (M-1, 13), ``A = dR/dY_i`` (M-1, 13, 13), ``B = dR/dY_{i+1}`` (M-1, 13, 13),
    ``Rk = dR/dkappa`` (M-1, 13), ``F`` (M, 13) nodal slopes and ``Ym`` (M-1, 13) midpoint values.
    """
    M = x.shape[0]
    F = np.empty((M, NY))
    Fk = np.empty((M, NY))
    JJ = np.empty((M, NY, NY))
    for i in range(M):
        _point(x[i], Y[i], xi, k0, cn_a, cn_b, a, b, kappa, F[i], Fk[i], JJ[i], want_jac)
    R = np.empty((M - 1, NY))
    Rk = np.empty((M - 1, NY))
    Ym = np.empty((M - 1, NY))
    A = np.zeros((M - 1, NY, NY))
    B = np.zeros((M - 1, NY, NY))
    fm = np.empty(NY)
    fkm = np.empty(NY)
    Jm = np.empty((NY, NY))
    ymk = np.empty(NY)
    for i in range(M - 1):
        h = x[i + 1] - x[i]
        for c in range(NY):
            Ym[i, c] = 0.5 * (Y[i, c] + Y[i + 1, c]) - 0.125 * h * (F[i + 1, c] - F[i, c])
        _point(0.5 * (x[i] + x[i + 1]), Ym[i], xi, k0, cn_a, cn_b, a, b, kappa, fm, fkm, Jm,
               want_jac)
        for c in range(NY):
            R[i, c] = Y[i + 1, c] - Y[i, c] - h / 6.0 * (F[i, c] + 4.0 * fm[c] + F[i + 1, c])
            ymk[c] = -0.125 * h * (Fk[i + 1, c] - Fk[i, c])
        for c in range(NY):
            acc = fkm[c]
            for d in range(NY):
                acc += Jm[c, d] * ymk[d]
            Rk[i, c] = -h / 6.0 * (Fk[i, c] + 4.0 * acc + Fk[i + 1, c])
        if want_jac:
            # dYm/dY_i = I/2 + h/8 J_i ; dYm/dY_{i+1} = I/2 - h/8 J_{i+1}
            for c in range(NY):
                for d in range(NY):
                    sa = 0.0
                    sb = 0.0
                    for e in range(NY):
                        sa += Jm[c, e] * JJ[i, e, d]
                        sb += Jm[c, e] * JJ[i + 1, e, d]
                    A[i, c, d] = -h / 6.0 * (JJ[i, c, d] + 2.0 * Jm[c, d] + 0.5 * h * sa)
                    B[i, c, d] = -h / 6.0 * (JJ[i + 1, c, d] + 2.0 * Jm[c, d] - 0.5 * h * sb)
                A[i, c, c] -= 1.0
                B[i, c, c] += 1.0
    return R, A, B, Rk, F, Ym


@numba.njit(cache=True)
def _jprod(A, B, out):
    """``out = A @ B`` for two matrices with the sparsity of df/dy (``_point``): rows 0-5 use
    columns 0-5, rows 6-8 columns 9-12, rows 9-12 columns 3-5 and 9-12 (columns 6-8, the
    positions, are zero). Exact: only structural zeros are skipped."""
    for c in range(NY):
        for d in range(NY):
            out[c, d] = 0.0
    for c in range(NY):
        if c < 6:
            e0, e1, e2, e3 = 0, 6, 6, 6
        elif c < 9:
            e0, e1, e2, e3 = 9, 13, 13, 13
        else:
            e0, e1, e2, e3 = 3, 6, 9, 13
        for e in range(e0, e1):
            v = A[c, e]
            if e < 6:
                for d in range(6):
                    out[c, d] += v * B[e, d]
            else:
                for d in range(3, 6):
                    out[c, d] += v * B[e, d]
                for d in range(9, 13):
                    out[c, d] += v * B[e, d]
        for e in range(e2, e3):
            v = A[c, e]
            for d in range(3, 6):
                out[c, d] += v * B[e, d]
            for d in range(9, 13):
                out[c, d] += v * B[e, d]


@numba.njit(cache=True)
def system(X, Z, sstart, seg, cond, a, b, kappa, dkap, end_vec, end_dp, want_jac, Cbuf, JJbuf,
           theta, dth):
    """Residual and structured Jacobian of the whole collocation system (all segments and
    conditions in one call), in the block form the ABD solver of ``der.bvp._abd`` takes.

    Parameters
    ----------
    X : (N,) all mesh nodes, segment after segment (``sstart`` (m + 1,) first node of each).
    Z : (N, 13) nodal values (the flat unknown vector reshaped).
    seg : SegData.  cond : CondData.  a, b : alpha, beta.  kappa : kappa_n L / 2 pi.
    dkap : 1.0 if kappa is the continued parameter (d/dparam of the kappa terms), else 0.0.
    end_vec, end_dp : (4,) bending end: the end quaternion and its d/dparam rows; closure: the
        gauge position in ``end_vec[:3]``.
    theta, dth : bending angle of a load interface and 1.0 if it is the continued parameter.
    Cbuf, JJbuf : work arrays of at least (N - 1, 13, 26) and (N, 13, 13) (if ``want_jac``;
        reused between calls: fresh large arrays cost page faults); ``C`` is a view of Cbuf.

    Returns
    -------
    res : (13 N,) rows ordered as in ``layout.Layout`` (start, block 0, ..., end).
    T0 : (ns, 13) d(start rows)/dY_0.
    C : (N - 1, 13, 26) block k: d(rows of block k)/d(Y_k, Y_{k+1}) (a collocation interval or
        an interface).
    Te : (13 - ns, 13) d(end rows)/dY_{N-1}.
    dpar : (13 N,) d res / d param.
    """
    xi, k0, cn_a, cn_b = seg.xi, seg.k0, seg.cn_a, seg.cn_b
    s_idx, s_val, Ma, Mb, c0, ck = cond.s_idx, cond.s_val, cond.Ma, cond.Mb, cond.c0, cond.ck
    end_kind, Lc = cond.end_kind, cond.Lc
    N = X.shape[0]
    m = sstart.shape[0] - 1
    ns = s_idx.shape[0]
    ne = NY - ns
    n = N * NY
    res = np.empty(n)
    dpar = np.zeros(n)
    nb = N - 1 if want_jac else 0
    C = Cbuf[:nb]
    T0 = np.zeros((ns, NY))
    Te = np.zeros((ne, NY))
    F = np.empty((N, NY))
    Fk = np.empty((N, NY))
    JJ = JJbuf[:N] if want_jac else JJbuf[:1]
    fm = np.empty(NY)
    fkm = np.empty(NY)
    Jm = np.empty((NY, NY))
    ymk = np.empty(NY)
    ym = np.empty(NY)
    PA = np.empty((NY, NY))
    PB = np.empty((NY, NY))
    for r in range(ns):
        res[r] = Z[0, s_idx[r]] - s_val[r]
        T0[r, s_idx[r]] = 1.0
    for j in range(m):
        i0, i1 = sstart[j], sstart[j + 1]
        for i in range(i0, i1):
            _point(X[i], Z[i], xi[j], k0[j], cn_a[j], cn_b[j], a, b, kappa, F[i], Fk[i], JJ[i],
                   want_jac)
        for i in range(i0, i1 - 1):
            r0 = ns + NY * i
            h = X[i + 1] - X[i]
            for c in range(NY):
                ym[c] = 0.5 * (Z[i, c] + Z[i + 1, c]) - 0.125 * h * (F[i + 1, c] - F[i, c])
            _point(0.5 * (X[i] + X[i + 1]), ym, xi[j], k0[j], cn_a[j], cn_b[j], a, b, kappa,
                   fm, fkm, Jm, want_jac)
            for c in range(NY):
                res[r0 + c] = (Z[i + 1, c] - Z[i, c]
                               - h / 6.0 * (F[i, c] + 4.0 * fm[c] + F[i + 1, c]))
                ymk[c] = -0.125 * h * (Fk[i + 1, c] - Fk[i, c])
            for c in range(NY):
                acc = fkm[c]
                for d in range(NY):
                    acc += Jm[c, d] * ymk[d]
                dpar[r0 + c] = -h / 6.0 * (Fk[i, c] + 4.0 * acc + Fk[i + 1, c]) * dkap
            if want_jac:
                _jprod(Jm, JJ[i], PA)
                _jprod(Jm, JJ[i + 1], PB)
                for c in range(NY):
                    for d in range(NY):
                        C[i, c, d] = -h / 6.0 * (JJ[i, c, d] + 2.0 * Jm[c, d] + 0.5 * h * PA[c, d])
                        C[i, c, NY + d] = -h / 6.0 * (JJ[i + 1, c, d] + 2.0 * Jm[c, d]
                                                      - 0.5 * h * PB[c, d])
                    C[i, c, c] -= 1.0
                    C[i, c, NY + c] += 1.0
        if j < m - 1:                       # interface j: block of the last node of segment j
            k = i1 - 1
            r0 = ns + NY * k
            for c in range(NY):
                acc = -c0[j, c] - kappa * ck[j, c]
                for d in range(NY):
                    acc += Ma[j, c, d] * Z[k + 1, d] + Mb[j, c, d] * Z[k, d]
                res[r0 + c] = acc
                dpar[r0 + c] = -ck[j, c] * dkap
                if want_jac:
                    for d in range(NY):
                        C[k, c, d] = Mb[j, c, d]
                        C[k, c, NY + d] = Ma[j, c, d]
            if j == cond.load_j:            # the load rows' theta-dependent part
                ct, st = np.cos(theta), np.sin(theta)
                for r in range(3):
                    acc = 0.0
                    dacc = 0.0
                    for d in range(4):
                        v = ct * cond.A1[r, d] + st * cond.A2[r, d]
                        acc += v * Z[k + 1, 9 + d]
                        dacc += (ct * cond.A2[r, d] - st * cond.A1[r, d]) * Z[k + 1, 9 + d]
                        if want_jac:
                            C[k, 3 + r, NY + 9 + d] += v
                    res[r0 + 3 + r] += acc
                    dpar[r0 + 3 + r] = dacc * dth
    e = ns + NY * (N - 1)
    y = Z[N - 1]
    if end_kind == 0:
        comps = (0, 1, 7, 5)
        for r in range(4):
            res[e + r] = y[comps[r]]
            Te[r, comps[r]] = 1.0
        res[e + 4] = y[9] - y[10]
        Te[4, 9] = 1.0
        Te[4, 10] = -1.0
        res[e + 5] = y[11] + y[12]
        Te[5, 11] = 1.0
        Te[5, 12] = 1.0
        res[e + 6] = y[9] * y[9] + y[11] * y[11] - 0.5
        Te[6, 9] = 2 * y[9]
        Te[6, 11] = 2 * y[11]
    elif end_kind == 1:
        comps = (0, 1, 7)
        for r in range(3):
            res[e + r] = y[comps[r]]
            Te[r, comps[r]] = 1.0
        for r in range(4):
            res[e + 3 + r] = y[9 + r] - end_vec[r]
            Te[3 + r, 9 + r] = 1.0
            dpar[e + 3 + r] = end_dp[r]
    else:
        for r in range(3):
            res[e + r] = y[6 + r] - end_vec[r]
            Te[r, 6 + r] = 1.0
        for r in range(3):
            acc = 0.0
            for c in range(4):
                acc += Lc[r + 1, c] * y[9 + c]
                Te[3 + r, 9 + c] = Lc[r + 1, c]
            res[e + 3 + r] = acc
    return res, T0, C, Te, dpar


@numba.njit(cache=True)
def diagnostics(X, Z, sstart, seg, a, b, kappa, t1, t2):
    """Interval errors and the energy integral of a discrete solution.

    Returns ``err`` (N - 1,): the relative collocation residual ``|S' - f(S)| / (1 + |f|)`` of the
    cubic Hermite interpolant at the interior Lobatto points ``t1``, ``t2`` (max over the two
    points and the components; 0 on the interface blocks), and ``E = sum_j xi_j int_0^1 e ds``
    (Simpson on every interval, e = alpha (k1 - k0)^2 + beta (k2 - kn)^2 + k3^2).
    """
    xi, k0, cn_a, cn_b = seg.xi, seg.k0, seg.cn_a, seg.cn_b
    N = X.shape[0]
    m = sstart.shape[0] - 1
    err = np.zeros(N - 1)
    F = np.empty((N, NY))
    Fk = np.empty((N, NY))
    J = np.empty((NY, NY))
    f = np.empty(NY)
    fk = np.empty(NY)
    S = np.empty(NY)
    dS = np.empty(NY)
    total = 0.0
    for j in range(m):
        i0, i1 = sstart[j], sstart[j + 1]
        for i in range(i0, i1):
            _point(X[i], Z[i], xi[j], k0[j], cn_a[j], cn_b[j], a, b, kappa, F[i], Fk[i], J, False)
        seg = 0.0
        for i in range(i0, i1 - 1):
            h = X[i + 1] - X[i]
            emax = 0.0
            for t in (t1, t2, 0.5):
                h00 = 2 * t**3 - 3 * t**2 + 1
                h10 = t**3 - 2 * t**2 + t
                h01 = -2 * t**3 + 3 * t**2
                h11 = t**3 - t**2
                d00 = (6 * t**2 - 6 * t) / h
                d01 = -d00
                d10 = 3 * t**2 - 4 * t + 1
                d11 = 3 * t**2 - 2 * t
                for c in range(NY):
                    S[c] = (h00 * Z[i, c] + h10 * h * F[i, c] + h01 * Z[i + 1, c]
                            + h11 * h * F[i + 1, c])
                    dS[c] = d00 * Z[i, c] + d01 * Z[i + 1, c] + d10 * F[i, c] + d11 * F[i + 1, c]
                s = X[i] + h * t
                if t == 0.5:
                    kn = kappa * (cn_a[j] + (cn_b[j] - cn_a[j]) * s)
                    em = a * (S[3] - k0[j]) ** 2 + b * (S[4] - kn) ** 2 + S[5] ** 2
                    continue
                _point(s, S, xi[j], k0[j], cn_a[j], cn_b[j], a, b, kappa, f, fk, J, False)
                for c in range(NY):
                    r = abs(dS[c] - f[c]) / (1.0 + abs(f[c]))
                    if r > emax:
                        emax = r
            err[i] = emax
            kn0 = kappa * (cn_a[j] + (cn_b[j] - cn_a[j]) * X[i])
            kn1 = kappa * (cn_a[j] + (cn_b[j] - cn_a[j]) * X[i + 1])
            e0 = a * (Z[i, 3] - k0[j]) ** 2 + b * (Z[i, 4] - kn0) ** 2 + Z[i, 5] ** 2
            e1 = a * (Z[i + 1, 3] - k0[j]) ** 2 + b * (Z[i + 1, 4] - kn1) ** 2 + Z[i + 1, 5] ** 2
            seg += h / 6.0 * (e0 + 4.0 * em + e1)
        total += xi[j] * seg
    return err, total
