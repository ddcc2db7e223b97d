"""Numba kernel of the ring's rest state: rest curvatures, twists and vertex stiffnesses from
the natural curvature of each edge (numpy twin: ``der.kernels.reference.rest_state``).
A continuation in natural curvature redoes it at every Newton iteration."""
import numpy as np
from numba import njit


@njit(cache=True)
def _rodrigues(w0, w1, w2, out):
    th = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    for a in range(3):
        for b in range(3):
            out[a, b] = 1.0 if a == b else 0.0
    if th < 1e-300:
        return
    k = (w0 / th, w1 / th, w2 / th)
    s, c = np.sin(th), 1.0 - np.cos(th)
    # exp([w]x) = I + s [k]x + c (k k^T - I)
    for a in range(3):
        for b in range(3):
            out[a, b] += c * (k[a] * k[b] - (1.0 if a == b else 0.0))
    out[0, 1] -= s * k[2]
    out[1, 0] += s * k[2]
    out[0, 2] += s * k[1]
    out[2, 0] -= s * k[1]
    out[1, 2] -= s * k[0]
    out[2, 1] += s * k[0]


@njit(cache=True)
def _from_rotation(R):
    """(kappa_1, kappa_2, twist) of the rotation R (twin: ``reference.strains_of_rotations``)."""
    tf0, tf1, tf2 = R[0, 2], R[1, 2], R[2, 2]
    chi = 1.0 + tf2
    kb0, kb1 = -2.0 * tf1 / chi, 2.0 * tf0 / chi
    k1 = 0.5 * (kb0 + kb0 * R[0, 0] + kb1 * R[1, 0])
    k2 = 0.5 * (kb1 + kb0 * R[0, 1] + kb1 * R[1, 1])
    f = tf0 / chi
    p0, p1, p2 = 1.0 - f * tf0, -f * tf1, -f * (1.0 + tf2)
    d0, d1, d2 = R[0, 0], R[1, 0], R[2, 0]
    cx = (p1 * d2 - p2 * d1, p2 * d0 - p0 * d2, p0 * d1 - p1 * d0)
    m = np.arctan2(cx[0] * tf0 + cx[1] * tf1 + cx[2] * tf2, p0 * d0 + p1 * d1 + p2 * d2)
    return k1, k2, m


@njit(cache=True)
def _mm(A, B):
    """3x3 product (explicit: numba's ``@`` goes through BLAS and costs seconds to compile)."""
    out = np.zeros((3, 3))
    for i in range(3):
        for k in range(3):
            a = A[i, k]
            for j in range(3):
                out[i, j] += a * B[k, j]
    return out


@njit(cache=True)
def _inv3(A):
    out = np.empty((3, 3))
    det = (A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1])
           - A[0, 1] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0])
           + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]))
    for i in range(3):
        for j in range(3):
            a, b = (j + 1) % 3, (j + 2) % 3
            c, d = (i + 1) % 3, (i + 2) % 3
            out[i, j] = (A[a, c] * A[b, d] - A[a, d] * A[b, c]) / det
    return out


@njit(cache=True)
def _joint_stiffness(Kmat, la, lb, R, h, out):
    """Stiffness of a rigid joint's vertex into ``out`` (derived in ``der.model.joints``; twin
    ``reference.joint_stiffnesses``); plain loops throughout (array expressions are slow to
    compile)."""
    Ki = _inv3(Kmat)
    RKR = _mm(_mm(R, Ki), R.T.copy())
    C = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            C[a, b] = 0.5 * la * Ki[a, b] + 0.5 * lb * RKR[a, b]
    Keff = _inv3(C)
    J = np.empty((3, 3))
    E = np.empty((3, 3))
    for k in range(3):
        w = np.zeros(3)
        w[k] = h
        _rodrigues(w[0], w[1], w[2], E)
        rp = _from_rotation(_mm(E, R))
        _rodrigues(-w[0], -w[1], -w[2], E)
        rm = _from_rotation(_mm(E, R))
        for a in range(3):
            J[a, k] = (rp[a] - rm[a]) / (2 * h)
    Ji = _inv3(J)
    S = _mm(_mm(Ji.T.copy(), Keff), Ji)
    for a in range(3):
        for b in range(3):
            out[a, b] = 0.5 * (S[a, b] + S[b, a])


@njit(cache=True)
def rest_state(lbar, vlen, k1, k2, joint_of, joint_rot, Kmat, h):
    """Rest curvature (N, 2), twist (N,) and stiffness (N, 3, 3) of every vertex; ``k1``, ``k2``
    the natural curvature of each edge (1/L), ``joint_of[i]`` the index into ``joint_rot`` of
    the rigid joint at vertex ``i`` or -1."""
    n = lbar.shape[0]
    half = np.empty((n, 3, 3))
    for j in range(n):
        _rodrigues(0.5 * lbar[j] * k1[j], 0.5 * lbar[j] * k2[j], 0.0, half[j])
    kbar = np.empty((n, 2))
    mbar = np.empty(n)
    S = np.empty((n, 3, 3))
    for i in range(n):
        e = (i - 1) % n
        if joint_of[i] >= 0:
            R = _mm(_mm(half[e], joint_rot[joint_of[i]]), half[i])
        else:
            R = _mm(half[e], half[i])
        kbar[i, 0], kbar[i, 1], mbar[i] = _from_rotation(R)
        if joint_of[i] >= 0:
            _joint_stiffness(Kmat, lbar[e], lbar[i], R, h, S[i])
        else:
            for a in range(3):
                for b in range(3):
                    S[i, a, b] = Kmat[a, b] / vlen[i]
    return kbar, mbar, S
