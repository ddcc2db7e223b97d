"""Numba kernels of the discrete elastic rod energy of a closed loop.

Plain arrays in and out; no scene or model objects here. Conventions (see ``der.model.rod``):

- ``N`` nodes and ``N`` edges; edge ``j`` joins node ``j`` to node ``(j + 1) % N``; vertex ``i``
  sits at node ``i`` between edge ``i - 1`` (called *e*) and edge ``i`` (called *f*).
- Degrees of freedom ``q`` (length ``4 N``): ``q[4 p : 4 p + 3]`` the position of node ``p``,
  ``q[4 p + 3]`` the twist angle of edge ``p`` (material frame relative to the reference frame).
- Reference directors ``u`` (N, 3) are unit and normal to the edge; ``v = t x u``. The material
  frame is ``d1 = cos(theta) u + sin(theta) v``, ``d2 = -sin(theta) u + cos(theta) v``,
  ``t = d1 x d2``.
- Bending at vertex ``i``: ``kb = 2 te x tf / (1 + te . tf)``,
  ``kappa_a = kb . (d_a^e + d_a^f) / 2`` (``kappa_1`` about d1, the in-plane bend of a flat ring;
  ``kappa_2`` about d2, out of plane).
- Twist at vertex ``i``: ``m = theta_f - theta_e + mref`` with ``mref`` the reference twist.

Energy ``E = sum_i r_i . S_i r_i / 2 + sum_j EA_j lbar_j (|e_j| / lbar_j - 1)^2 / 2`` with
``r_i = (k1 - kbar1, k2 - kbar2, m - mbar)`` at vertex ``i`` and ``S_i`` its (3, 3) stiffness
(``diag(EI1, EI2, GJ) / l_i`` on a smooth rod; a full matrix at a rigid joint).

The Hessian is exact for the energy in which reference frames are parallel-transported from the
current ones (time-parallel transport): it is exact at the configuration the frames were last
updated at (``update_frames``), not elsewhere.
"""
import numpy as np
from numba import njit

# ---------------------------------------------------------------- 3-vectors as tuples
# Tuples live in registers: the kernels below allocate no array inside their loops.


@njit(cache=True)
def _row(a, i):
    return (a[i, 0], a[i, 1], a[i, 2])


@njit(cache=True)
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True)
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True)
def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@njit(cache=True)
def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(cache=True)
def _mul(s, a):
    return (s * a[0], s * a[1], s * a[2])


@njit(cache=True)
def _axpy(s, a, b):
    """s a + b"""
    return (s * a[0] + b[0], s * a[1] + b[1], s * a[2] + b[2])


@njit(cache=True)
def _put(out, i, a):
    out[i, 0] = a[0]
    out[i, 1] = a[1]
    out[i, 2] = a[2]


@njit(cache=True)
def _transport(u, t0, t1):
    """Parallel transport of ``u`` (normal to unit ``t0``) to be normal to unit ``t1``."""
    c = _dot(t0, t1)
    if c < -1.0 + 1e-14:
        return u  # antiparallel: undefined; never met in a healthy rod
    return _axpy(-_dot(u, t1) / (1.0 + c), _add(t0, t1), u)


@njit(cache=True)
def _signed_angle(a, b, n):
    """Angle from ``a`` to ``b`` about the axis ``n`` (a, b normal to n)."""
    return np.arctan2(_dot(_cross(a, b), n), _dot(a, b))


@njit(cache=True)
def _edge(x, j, n):
    """Unit tangent and length of edge j."""
    jn = (j + 1) % n
    e = (x[jn, 0] - x[j, 0], x[jn, 1] - x[j, 1], x[jn, 2] - x[j, 2])
    le = np.sqrt(_dot(e, e))
    return _mul(1.0 / le, e), le


# ---------------------------------------------------------------- frames


@njit(cache=True)
def material_frames(x, theta, u):
    """Tangents ``t`` (N,3), lengths ``le`` (N,), directors ``d1``, ``d2`` (N,3)."""
    n = x.shape[0]
    t = np.empty((n, 3))
    le = np.empty(n)
    d1 = np.empty((n, 3))
    d2 = np.empty((n, 3))
    for j in range(n):
        tj, le[j] = _edge(x, j, n)
        uj = _row(u, j)
        v = _cross(tj, uj)
        c = np.cos(theta[j])
        s = np.sin(theta[j])
        _put(t, j, tj)
        _put(d1, j, _axpy(c, uj, _mul(s, v)))
        _put(d2, j, _axpy(-s, uj, _mul(c, v)))
    return t, le, d1, d2


@njit(cache=True)
def transport_frames(x, u_src, t_src, mref_src):
    """Reference directors transported from the source tangents to the tangents of ``x``, and
    the reference twists, kept continuous with ``mref_src`` (no 2 pi jumps)."""
    n = x.shape[0]
    u = np.empty((n, 3))
    t = np.empty((n, 3))
    for j in range(n):
        tj, _ = _edge(x, j, n)
        w = _transport(_row(u_src, j), _row(t_src, j), tj)
        w = _axpy(-_dot(w, tj), tj, w)
        _put(u, j, _mul(1.0 / np.sqrt(_dot(w, w)), w))
        _put(t, j, tj)
    mref = np.empty(n)
    for i in range(n):
        e = (i - 1) % n
        ti = _row(t, i)
        pu = _transport(_row(u, e), _row(t, e), ti)
        a = _signed_angle(pu, _row(u, i), ti)
        d = a - mref_src[i]
        d = d - 2.0 * np.pi * np.floor((d + np.pi) / (2.0 * np.pi))
        mref[i] = mref_src[i] + d
    return u, t, mref


# ---------------------------------------------------------------- the vertex stencil
# Local variables of vertex i: w = [e (3), f (3), theta_e, theta_f], e and f the edge vectors
# before and after it. Stencil dofs: [x_{i-1}, theta_e, x_i, theta_f, x_{i+1}] (11).


@njit(cache=True)
def _sym_block(H, r0, c0, s, a, b):
    """H[r0+p, c0+q] += s (a_p b_q + b_p a_q)."""
    for p in range(3):
        for q in range(3):
            H[r0 + p, c0 + q] += s * (a[p] * b[q] + b[p] * a[q])


@njit(cache=True)
def _cross_block(H, s, a):
    """H[e, f] += s [a]x (the cross-product matrix) and H[f, e] += its transpose."""
    for p, q, r in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):  # [a]x[p, q] = -a[r], [a]x[q, p] = a[r]
        H[p, 3 + q] -= s * a[r]
        H[q, 3 + p] += s * a[r]
        H[3 + q, p] -= s * a[r]
        H[3 + p, q] += s * a[r]


@njit(cache=True)
def _curvature(te, tf, ne, nf, chi, kb, tt, pe, pf, qe, qf, w, g, H, want_hess):
    """A curvature ``k = kb . (pe + pf) / 2`` of the vertex, with ``p`` a material director that
    turns with the twist angle as ``dp/dtheta = -q`` (``k2``: p = d2, q = d1; ``k1``: p = d1,
    q = -d2). Writes its gradient in the local variables into ``g`` (8,), adds ``w`` times its
    Hessian into ``H`` (8, 8), returns k."""
    k = 0.5 * _dot(kb, _add(pe, pf))
    tdp = _mul(1.0 / chi, _add(pe, pf))
    a = _cross(tf, tdp)
    b = _cross(te, tdp)
    ge = _mul(1.0 / ne, _axpy(-k, tt, a))
    gf = _mul(1.0 / nf, _sub(_mul(-k, tt), b))
    for p in range(3):
        g[p] = ge[p]
        g[3 + p] = gf[p]
    kqe = _dot(kb, qe)
    kqf = _dot(kb, qf)
    g[6] = -0.5 * kqe
    g[7] = -0.5 * kqf
    if not want_hess or w == 0.0:
        return k
    ne2 = ne * ne
    nf2 = nf * nf
    nef = ne * nf
    # (e, e)
    for p in range(3):
        for q in range(3):
            dl = 1.0 if p == q else 0.0
            H[p, q] += w * (2 * k * tt[p] * tt[q] / ne2 - k / (chi * ne2) * (dl - te[p] * te[q]))
            H[3 + p, 3 + q] += w * (2 * k * tt[p] * tt[q] / nf2
                                    - k / (chi * nf2) * (dl - tf[p] * tf[q]))
            ef = (-k / chi * (dl + te[p] * tf[q])
                  + 2 * k * tt[p] * tt[q] - a[p] * tt[q] + tt[p] * b[q]) / nef
            H[p, 3 + q] += w * ef
            H[3 + q, p] += w * ef
    _sym_block(H, 0, 0, -w / ne2, a, tt)
    _sym_block(H, 0, 0, w / (4 * ne2), kb, pe)
    _sym_block(H, 3, 3, w / nf2, b, tt)
    _sym_block(H, 3, 3, w / (4 * nf2), kb, pf)
    _cross_block(H, -w / nef, tdp)
    H[6, 6] += w * (-0.5 * _dot(kb, pe))
    H[7, 7] += w * (-0.5 * _dot(kb, pf))
    ce = _cross(tf, qe)
    cf = _cross(tf, qf)
    de = _cross(te, qe)
    df = _cross(te, qf)
    for p in range(3):
        v = w * (0.5 * kqe * tt[p] - ce[p] / chi) / ne
        H[p, 6] += v
        H[6, p] += v
        v = w * (0.5 * kqf * tt[p] - cf[p] / chi) / ne
        H[p, 7] += v
        H[7, p] += v
        v = w * (0.5 * kqe * tt[p] + de[p] / chi) / nf
        H[3 + p, 6] += v
        H[6, 3 + p] += v
        v = w * (0.5 * kqf * tt[p] + df[p] / chi) / nf
        H[3 + p, 7] += v
        H[7, 3 + p] += v
    return k


@njit(cache=True)
def _twist(te, tf, ne, nf, chi, kb, tt, w, g, H, want_hess):
    """Gradient of the twist m in the local variables into ``g``; ``w`` times its Hessian
    added into ``H``."""
    for p in range(3):
        g[p] = kb[p] / (2 * ne)
        g[3 + p] = kb[p] / (2 * nf)
    g[6] = -1.0
    g[7] = 1.0
    if not want_hess or w == 0.0:
        return
    _sym_block(H, 0, 0, -w / (4 * ne * ne), kb, _add(te, tt))
    _sym_block(H, 3, 3, -w / (4 * nf * nf), kb, _add(tf, tt))
    s = w / (2 * ne * nf)
    for p in range(3):
        for q in range(3):
            ef = -s * kb[p] * tt[q]
            H[p, 3 + q] += ef
            H[3 + q, p] += ef
    _cross_block(H, 2.0 * s / chi, te)


# local variable k of the vertex = sum of sign * stencil dof: e = x_i - x_{i-1},
# f = x_{i+1} - x_i, theta_e, theta_f (second entry -1: none)
_PLUS = np.array([4, 5, 6, 8, 9, 10, 3, 7])
_MINUS = np.array([0, 1, 2, 4, 5, 6, -1, -1])


@njit(cache=True)
def _stretch(ea, lbar, le, j):
    """Edge ``j``'s strain ``s = l / lbar - 1`` and stretching energy ``ea lbar s^2 / 2``."""
    s = le[j] / lbar[j] - 1.0
    return s, 0.5 * ea[j] * lbar[j] * s * s


@njit(cache=True)
def _law(S, i, r0, r1, r2):
    """The quadratic law at vertex ``i``: the moments ``S_i r`` conjugate to the strains
    ``r = (kappa_1 - kbar_1, kappa_2 - kbar_2, m - mbar)``; the vertex energy is
    ``r . S_i r / 2``."""
    return (S[i, 0, 0] * r0 + S[i, 0, 1] * r1 + S[i, 0, 2] * r2,
            S[i, 1, 0] * r0 + S[i, 1, 1] * r1 + S[i, 1, 2] * r2,
            S[i, 2, 0] * r0 + S[i, 2, 1] * r1 + S[i, 2, 2] * r2)


@njit(cache=True)
def _vertex(x, theta, t, le, d1, d2, i, mref, kbar, mbar, S, want_hess, G, Hl):
    """Energy of vertex i; its gradient in the local variables into ``G[3]``; its Hessian in
    the local variables into ``Hl`` (8, 8) if ``want_hess``."""
    n = x.shape[0]
    e = (i - 1) % n
    te = _row(t, e)
    tf = _row(t, i)
    ne = le[e]
    nf = le[i]
    chi = 1.0 + _dot(te, tf)
    kb = _mul(2.0 / chi, _cross(te, tf))
    tt = _mul(1.0 / chi, _add(te, tf))
    d1e = _row(d1, e)
    d1f = _row(d1, i)
    d2e = _row(d2, e)
    d2f = _row(d2, i)
    k1 = 0.5 * _dot(kb, _add(d1e, d1f))
    k2 = 0.5 * _dot(kb, _add(d2e, d2f))
    m = theta[i] - theta[e] + mref[i]
    r0 = k1 - kbar[i, 0]
    r1 = k2 - kbar[i, 1]
    r2 = m - mbar[i]
    sr0, sr1, sr2 = _law(S, i, r0, r1, r2)
    energy = 0.5 * (r0 * sr0 + r1 * sr1 + r2 * sr2)
    if want_hess:
        Hl[:, :] = 0.0
    _curvature(te, tf, ne, nf, chi, kb, tt, d1e, d1f, _mul(-1.0, d2e), _mul(-1.0, d2f), sr0,
               G[0], Hl, want_hess)
    _curvature(te, tf, ne, nf, chi, kb, tt, d2e, d2f, d1e, d1f, sr1, G[1], Hl, want_hess)
    _twist(te, tf, ne, nf, chi, kb, tt, sr2, G[2], Hl, want_hess)
    for a in range(8):
        G[3, a] = sr0 * G[0, a] + sr1 * G[1, a] + sr2 * G[2, a]
    if want_hess:
        for a in range(8):
            for c in range(3):
                w = S[i, c, 0] * G[0, a] + S[i, c, 1] * G[1, a] + S[i, c, 2] * G[2, a]
                for b in range(8):
                    Hl[a, b] += G[c, b] * w
    return energy


# ---------------------------------------------------------------- energy, gradient, Hessian


@njit(cache=True)
def energy_terms(x, theta, u, mref, lbar, kbar, mbar, S, ea):
    """Energy split by term: (stretch, bend, twist), and per-vertex bending+twist energy (N,)
    and per-edge stretching energy (N,)."""
    n = x.shape[0]
    t, le, d1, d2 = material_frames(x, theta, u)
    es = np.zeros(n)
    ev = np.zeros(n)
    tot_s = 0.0
    tot_b = 0.0
    tot_t = 0.0
    for j in range(n):
        es[j] = _stretch(ea, lbar, le, j)[1]
        tot_s += es[j]
    for i in range(n):
        e = (i - 1) % n
        te = _row(t, e)
        tf = _row(t, i)
        kb = _mul(2.0 / (1.0 + _dot(te, tf)), _cross(te, tf))
        r0 = 0.5 * _dot(kb, _add(_row(d1, e), _row(d1, i))) - kbar[i, 0]
        r1 = 0.5 * _dot(kb, _add(_row(d2, e), _row(d2, i))) - kbar[i, 1]
        r2 = theta[i] - theta[e] + mref[i] - mbar[i]
        sr0, sr1, sr2 = _law(S, i, r0, r1, r2)
        b = 0.5 * (r0 * sr0 + r1 * sr1)
        w = 0.5 * r2 * sr2
        ev[i] = b + w
        tot_b += b
        tot_t += w
    return tot_s, tot_b, tot_t, ev, es


@njit(cache=True)
def energy_grad_hess(x, theta, u, mref, lbar, kbar, mbar, S, ea, want_hess):
    """Total energy, gradient (4N,), and the local Hessians of the vertex stencils (N, 11, 11)
    and of the stretching stencils (N, 6, 6) (zeros unless ``want_hess``)."""
    n = x.shape[0]
    nd = 4 * n
    t, le, d1, d2 = material_frames(x, theta, u)
    grad = np.zeros(nd)
    hv = np.zeros((n, 11, 11)) if want_hess else np.zeros((1, 11, 11))
    hs = np.zeros((n, 6, 6)) if want_hess else np.zeros((1, 6, 6))
    G = np.empty((4, 8))
    Hl = np.empty((8, 8))
    energy = 0.0
    for j in range(n):
        s, ej = _stretch(ea, lbar, le, j)
        energy += ej
        a = 4 * j
        b = 4 * ((j + 1) % n)
        for k in range(3):
            ge = ea[j] * s * t[j, k]
            grad[a + k] -= ge
            grad[b + k] += ge
        if want_hess:
            for p in range(3):
                for q in range(3):
                    tpq = t[j, p] * t[j, q]
                    h = ea[j] * (tpq / lbar[j] + s / le[j] * ((1.0 if p == q else 0.0) - tpq))
                    hs[j, p, q] = h
                    hs[j, 3 + p, 3 + q] = h
                    hs[j, p, 3 + q] = -h
                    hs[j, 3 + p, q] = -h
    for i in range(n):
        energy += _vertex(x, theta, t, le, d1, d2, i, mref, kbar, mbar, S, want_hess, G, Hl)
        base = 4 * ((i - 1) % n)
        for k in range(8):
            grad[(base + _PLUS[k]) % nd] += G[3, k]
            if _MINUS[k] >= 0:
                grad[(base + _MINUS[k]) % nd] -= G[3, k]
        if want_hess:  # stencil Hessian C^T Hl C
            for k in range(8):
                for m in range(8):
                    h = Hl[k, m]
                    hv[i, _PLUS[k], _PLUS[m]] += h
                    if _MINUS[m] >= 0:
                        hv[i, _PLUS[k], _MINUS[m]] -= h
                    if _MINUS[k] >= 0:
                        hv[i, _MINUS[k], _PLUS[m]] -= h
                        if _MINUS[m] >= 0:
                            hv[i, _MINUS[k], _MINUS[m]] += h
    return energy, grad, hv, hs


@njit(cache=True)
def _solve3(A, b):
    """Solution of the 3x3 system A y = b (Cramer's rule; A well conditioned here)."""
    c0 = (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1], A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2],
          A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0])
    det = A[0, 0] * c0[0] + A[0, 1] * c0[1] + A[0, 2] * c0[2]
    r0 = (b[0], A[0, 1], A[0, 2])
    r1 = (b[1], A[1, 1], A[1, 2])
    r2 = (b[2], A[2, 1], A[2, 2])
    y0 = _dot(r0, _cross(r1, r2))
    r0 = (A[0, 0], b[0], A[0, 2])
    r1 = (A[1, 0], b[1], A[1, 2])
    r2 = (A[2, 0], b[2], A[2, 2])
    y1 = _dot(r0, _cross(r1, r2))
    r0 = (A[0, 0], A[0, 1], b[0])
    r1 = (A[1, 0], A[1, 1], b[1])
    r2 = (A[2, 0], A[2, 1], b[2])
    y2 = _dot(r0, _cross(r1, r2))
    return (y0 / det, y1 / det, y2 / det)


@njit(cache=True)
def retract_positions(x, dx, dth, theta, u):
    """Node positions after the increment ``dx`` (N, 3), twist increments ``dth`` (N,), read as a
    stretch plus a rotation of each edge by ``w_j = t_j x de_j / |e_j| + dth_j t_j``, and each
    edge's material director ``d1`` (from ``theta``, ``u``) turned by the same rotation (see
    ``RodState.retracted``; numpy twin: ``reference.retract_positions``). Returns (positions
    (N, 3), turned directors (N, 3))."""
    n = x.shape[0]
    en = np.empty((n, 3))
    d1n = np.empty((n, 3))
    Psum = np.zeros((3, 3))
    gap = (0.0, 0.0, 0.0)
    for j in range(n):
        jn = (j + 1) % n
        t, le = _edge(x, j, n)
        uj = _row(u, j)
        d1 = _axpy(np.cos(theta[j]), uj, _mul(np.sin(theta[j]), _cross(t, uj)))
        de = (dx[jn, 0] - dx[j, 0], dx[jn, 1] - dx[j, 1], dx[jn, 2] - dx[j, 2])
        a = _dot(de, t)
        w = _axpy(dth[j], t, _mul(1.0 / le, _cross(t, de)))
        th = np.sqrt(_dot(w, w))
        if th > 0.0:
            k = _mul(1.0 / th, w)
            c = np.cos(th)
            s = np.sin(th)
            tn = _axpy(c, t, _axpy(s, _cross(k, t), _mul((1.0 - c) * _dot(k, t), k)))
            dn = _axpy(c, d1, _axpy(s, _cross(k, d1), _mul((1.0 - c) * _dot(k, d1), k)))
        else:
            tn = t
            dn = d1
        ej = _mul(le + a, tn)
        _put(en, j, ej)
        _put(d1n, j, dn)
        gap = _add(gap, ej)
        for p in range(3):
            for q in range(3):
                Psum[p, q] += (1.0 if p == q else 0.0) - tn[p] * tn[q]
    lam = _solve3(Psum, gap)
    out = np.empty((n, 3))
    _put(out, 0, (x[0, 0] + dx[0, 0], x[0, 1] + dx[0, 1], x[0, 2] + dx[0, 2]))
    for j in range(n - 1):
        ej = _row(en, j)
        tn = _mul(1.0 / np.sqrt(_dot(ej, ej)), ej)
        corr = _axpy(-_dot(tn, lam), tn, lam)
        _put(out, j + 1, _add(_row(out, j), _sub(ej, corr)))
    return out, d1n


@njit(cache=True)
def retract_state(x, dx, dth, theta, u, t, mref):
    """The state after the increment (``dx``, ``dth``) (see ``RodState.retracted``): node
    positions and turned directors from :func:`retract_positions`, reference frames transported
    to the new tangents (:func:`transport_frames`), and the twist angles that put the material
    directors where the edges' rotations took them, on the branch nearest ``theta + dth``.
    Returns (x, theta, u, t, mref)."""
    xn, d1 = retract_positions(x, dx, dth, theta, u)
    un, tn, mn = transport_frames(xn, u, t, mref)
    n = x.shape[0]
    th = np.empty(n)
    for j in range(n):
        uj = _row(un, j)
        dj = _row(d1, j)
        a = np.arctan2(_dot(dj, _cross(_row(tn, j), uj)), _dot(dj, uj))
        g = theta[j] + dth[j]
        d = a - g + np.pi
        th[j] = g + (d - 2.0 * np.pi * np.floor(d / (2.0 * np.pi))) - np.pi
    return xn, th, un, tn, mn


# ---------------------------------------------------------------- rigid modes


@njit(cache=True)
def rigid_basis(x, t):
    """Orthonormal basis Q (4N, 6) of the infinitesimal rigid motions at node positions ``x``
    (N, 3) and edge tangents ``t`` (N, 3): the translations, then the rotations about the
    centroid's axes (``dx = e_a x (x - c)``, ``dtheta_j = e_a . t_j``), made orthonormal by the
    Cholesky factor of their 6 x 6 Gram matrix (numpy twin: ``reference.rigid_basis``)."""
    n = x.shape[0]
    c0 = 0.0
    c1 = 0.0
    c2 = 0.0
    for p in range(n):
        c0 += x[p, 0]
        c1 += x[p, 1]
        c2 += x[p, 2]
    c0 /= n
    c1 /= n
    c2 /= n
    B = np.zeros((4 * n, 6))
    for p in range(n):
        rx = x[p, 0] - c0
        ry = x[p, 1] - c1
        rz = x[p, 2] - c2
        r = 4 * p
        B[r, 0] = 1.0
        B[r + 1, 1] = 1.0
        B[r + 2, 2] = 1.0
        B[r + 1, 3] = -rz
        B[r + 2, 3] = ry
        B[r, 4] = rz
        B[r + 2, 4] = -rx
        B[r, 5] = -ry
        B[r + 1, 5] = rx
        B[r + 3, 3] = t[p, 0]
        B[r + 3, 4] = t[p, 1]
        B[r + 3, 5] = t[p, 2]
    G = np.zeros((6, 6))
    for r in range(4 * n):
        for a in range(6):
            ba = B[r, a]
            if ba != 0.0:
                for b in range(6):
                    G[a, b] += ba * B[r, b]
    # G = U^T U (U upper), then Q = B U^-1
    U = np.zeros((6, 6))
    for j in range(6):
        for i in range(j + 1):
            s = G[i, j]
            for k in range(i):
                s -= U[k, i] * U[k, j]
            if i == j:
                U[j, j] = np.sqrt(s)
            else:
                U[i, j] = s / U[i, i]
    V = np.zeros((6, 6))  # U^-1, upper
    for j in range(6):
        V[j, j] = 1.0 / U[j, j]
        for i in range(j - 1, -1, -1):
            s = 0.0
            for k in range(i + 1, j + 1):
                s += U[i, k] * V[k, j]
            V[i, j] = -s / U[i, i]
    Q = np.zeros((4 * n, 6))
    for r in range(4 * n):
        for j in range(6):
            s = 0.0
            for k in range(j + 1):
                s += B[r, k] * V[k, j]
            Q[r, j] = s
    return Q


@njit(cache=True)
def retract_energy_grad(x, dq, theta, u, t, mref, lbar, kbar, mbar, S, ea):
    """:func:`retract_state` by the dof increment ``dq`` (4N,) followed by the energy and
    gradient there (:func:`energy_grad_hess` without the Hessian), in one call: (x, theta, u,
    t, mref, E, g)."""
    d = dq.reshape(x.shape[0], 4)
    xn, th, un, tn, mn = retract_state(x, d[:, :3], d[:, 3], theta, u, t, mref)
    E, g, _, _ = energy_grad_hess(xn, th, un, mn, lbar, kbar, mbar, S, ea, False)
    return xn, th, un, tn, mn, E, g
