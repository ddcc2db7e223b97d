"""Self-contact: KD-tree proximity against the all-pairs check, the IPC barrier kernels against
their numpy twin and finite differences (every distance type, near-parallel edges), and the
continuous-collision step bound."""
import numpy as np
import pytest

from der.analysis.contact import (close_pairs, contact_energy, default_skip,
                                  max_step_before_contact, self_contact)
from der.kernels import contact as kc
from der.kernels import reference as ref


# ---------------------------------------------------------------- rings
def fourier_ring(rng, n, modes=4, amp=0.3):
    """A random smooth closed curve (N, 3) around the unit circle."""
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    x = np.c_[np.cos(th), np.sin(th), np.zeros(n)]
    for k in range(2, modes + 2):
        c = rng.normal(size=(2, 3)) * amp / k
        x += np.cos(k * th)[:, None] * c[0] + np.sin(k * th)[:, None] * c[1]
    return x


def figure_eight(n, lift=0.0):
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.c_[np.sin(th), np.sin(th) * np.cos(th), lift * np.cos(th)]


def double_circle(n_per_turn, sep, radius=1.0, stagger=False):
    """A closed ring that goes twice around a circle without crossing itself (a (2, 1) torus
    curve): the two turns lie on opposite sides of a tube of diameter ``sep``.

    With ``stagger``, one node more: each turn's nodes fall midway between the other's.
    Returns (2 n_per_turn (+ 1), 3) positions and the tube's core points (same shape)."""
    th = np.linspace(0, 4 * np.pi, 2 * n_per_turn + stagger, endpoint=False)
    rho = sep / 2
    core = np.c_[radius * np.cos(th), radius * np.sin(th), np.zeros_like(th)]
    off = np.c_[rho * np.cos(th / 2) * np.cos(th), rho * np.cos(th / 2) * np.sin(th),
                rho * np.sin(th / 2)]
    return core + off, core


def _same_as_all_pairs(x, thick, skip=None):
    hit, dmin, (i, j) = self_contact(x, thick, skip)
    rhit, rdmin, _ = ref.self_contact_all_pairs(x, thick, skip)
    assert hit == rhit
    assert dmin == pytest.approx(rdmin, rel=1e-12, abs=1e-15)
    if np.isfinite(dmin):  # the pair returned is at that distance (ties may differ)
        n = len(x)
        d = ref.segment_distances_all_pieces(x[[i]], x[[(i + 1) % n]], x[[j]], x[[(j + 1) % n]])
        assert d[0] == pytest.approx(dmin, rel=1e-12, abs=1e-15)
        sk = default_skip(x, thick) if skip is None else skip
        assert min(j - i, n - (j - i)) > sk
    return hit, dmin


# ---------------------------------------------------------------- proximity
def test_self_contact_matches_all_pairs_on_random_rings():
    rng = np.random.default_rng(0)
    hits = 0
    for _ in range(30):
        n = int(rng.integers(12, 400))
        x = fourier_ring(rng, n, amp=rng.uniform(0.1, 1.5)) * rng.uniform(0.01, 100)
        scale = np.ptp(x, axis=0).max()
        thick = scale * 10 ** rng.uniform(-3, -0.5)
        hits += _same_as_all_pairs(x, thick)[0]
        _same_as_all_pairs(x, thick, skip=int(rng.integers(2, 6)))
    assert 0 < hits < 30  # both outcomes were exercised


@pytest.mark.parametrize("lift", [0.0, 1e-3, 0.02, 0.3])
def test_self_contact_figure_eight(lift):
    x = figure_eight(240, lift)
    hit, dmin = _same_as_all_pairs(x, 0.01)
    assert hit == (lift < 0.01)
    if lift == 0.0:
        assert dmin < 1e-12  # the crossing


@pytest.mark.parametrize("sep", [1e-9, 1e-4, 0.01, 0.05])
def test_self_contact_parallel_layers(sep):
    """Two turns of one circle, nearly parallel, sep apart."""
    x = double_circle(150, sep)[0]
    _, dmin = _same_as_all_pairs(x, 0.02)
    assert sep * (1 - 1e-3) < dmin <= sep * (1 + 1e-12)


def test_self_contact_near_touching_and_degenerate():
    rng = np.random.default_rng(3)
    n = 200
    x = fourier_ring(rng, n)
    i, j = 20, 120
    x[j] = x[i] + [0, 0, 1e-7]  # a node almost on another
    x[j + 1] = x[i + 1] + [0, 0, 1e-7]  # so that edges i and j are parallel, 1e-7 apart
    hit, dmin = _same_as_all_pairs(x, 1e-3, skip=3)
    assert hit and dmin <= 1e-7 * (1 + 1e-9)  # edge j - 1 ends 1e-7 from edge i too
    # a zero-length edge (the all-pairs check divides by zero there): against the twin
    x[70] = x[71]
    x[150] = x[20] + [0, 2e-7, 0]
    hit, dmin, (i, j) = self_contact(x, 1e-3, skip=3)
    a, b = np.triu_indices(n, 1)
    keep = np.minimum(b - a, n - (b - a)) > 3
    a, b = a[keep], b[keep]
    da = ref.segment_distances_all_pieces(x[a], x[(a + 1) % n], x[b], x[(b + 1) % n])
    assert hit and dmin == pytest.approx(da.min(), rel=0, abs=1e-15)
    assert (i, j) == (a[np.argmin(da)], b[np.argmin(da)])


def test_self_contact_no_pairs_and_short_rings():
    x = double_circle(5, 0.1)[0]  # 10 nodes
    assert self_contact(x, 1.0, skip=5) == (False, np.inf, (-1, -1))
    assert ref.self_contact_all_pairs(x, 1.0, skip=5) == (False, np.inf, (-1, -1))
    _same_as_all_pairs(x, 0.2, skip=4)


def test_close_pairs_are_exactly_the_pairs_within_radius():
    rng = np.random.default_rng(1)
    x = fourier_ring(rng, 300, amp=1.0)
    n = len(x)
    for radius, skip in ((0.05, 3), (0.2, 5), (0.5, 10)):
        i, j, d = close_pairs(x, radius, skip)
        a, b = np.triu_indices(n, 1)
        keep = np.minimum(b - a, n - (b - a)) > skip
        a, b = a[keep], b[keep]
        da = ref.segment_distances_all_pieces(x[a], x[(a + 1) % n], x[b], x[(b + 1) % n])
        near = da < radius
        assert np.array_equal(i, a[near]) and np.array_equal(j, b[near])
        np.testing.assert_allclose(d, da[near], rtol=1e-12, atol=1e-15)
        assert len(i) > 0


# ---------------------------------------------------------------- distance kernels vs twin
def _random_pairs(rng, m):
    P = rng.normal(size=(m, 4, 3))
    k = m // 5
    P[:k, 3] = P[:k, 2] + rng.uniform(-2, 2, (k, 1)) * (P[:k, 1] - P[:k, 0])  # parallel
    P[k:2 * k, 3] = (P[k:2 * k, 2] + rng.uniform(-2, 2, (k, 1)) * (P[k:2 * k, 1] - P[k:2 * k, 0])
                     + 10.0 ** rng.uniform(-9, -2, (k, 1)) * rng.normal(size=(k, 3)))
    P[2 * k:3 * k, 2] = P[2 * k:3 * k, 0] + 1e-3 * rng.normal(size=(k, 3))  # near-touching
    P[3 * k:3 * k + 10, 1] = P[3 * k:3 * k + 10, 0]  # zero-length edge
    return P


def test_segment_distance_kernel_matches_twin_and_sampling():
    rng = np.random.default_rng(2)
    P = _random_pairs(rng, 5000)
    d = kc.segment_distances(P[:, 0], P[:, 1], P[:, 2], P[:, 3])
    dr = ref.segment_distances_all_pieces(P[:, 0], P[:, 1], P[:, 2], P[:, 3])
    np.testing.assert_allclose(d, dr, rtol=1e-12, atol=1e-14)
    # brute force on a 201 x 201 grid of the parameter square: an upper bound, close to it
    s = np.linspace(0, 1, 201)
    for p in P[::50]:
        a = p[0] + s[:, None] * (p[1] - p[0])
        b = p[2] + s[:, None] * (p[3] - p[2])
        dd = np.linalg.norm(a[:, None] - b[None], axis=2).min()
        dk = kc.segment_distance(p[0], p[1], p[2], p[3])
        assert dk <= dd + 1e-14
        assert dd - dk < 5e-3 * np.abs(p).max()


def test_distance_types():
    p0, p1 = np.zeros(3), np.array([1.0, 0, 0])
    cases = {
        kc.TYPE_EE: ([0.5, -0.5, 0.1], [0.4, 0.5, 0.12]),
        kc.TYPE_PE: ([1.1, -0.5, 0.0], [1.12, 0.5, 0.02]),
        kc.TYPE_EP: ([0.4, 0.05, 0.11], [0.3, 0.6, 0.9]),
        kc.TYPE_PP: ([1.08, 0.05, 0.03], [1.5, 0.5, 0.2]),
        # exactly parallel, overlapping: not edge-edge; the distance is exact
        -1: ([0.3, 0.0, 0.1], [1.3, 0.0, 0.1]),
    }
    for ty, (q0, q1) in cases.items():
        q0, q1 = np.array(q0), np.array(q1)
        _, _, t = kc.closest_parameters(p0, p1, q0, q1)
        if ty >= 0:
            assert t == ty
        else:
            assert t != kc.TYPE_EE
            assert kc.segment_distance(p0, p1, q0, q1) == pytest.approx(0.1, rel=1e-15)


def test_barrier_energy_kernel_matches_twin():
    rng = np.random.default_rng(4)
    x = double_circle(80, 0.1)[0] + 0.01 * rng.normal(size=(160, 3))
    skip = 4
    i, j, dist = close_pairs(x, 0.2, skip)
    d, dhat = 0.05, 0.1
    assert np.any((dist > d) & (dist < d + dhat))
    w = rng.uniform(0.5, 2, len(i))
    e = kc.barrier_energy(x, i, j, d, dhat, 3.0, w)
    er = ref.contact_barrier_energy(x, i, j, d, dhat, 3.0, w)
    assert e > 0 and e == pytest.approx(er, rel=1e-12)
    e2, _, _, nodes = contact_energy(x, i, j, d, dhat, 3.0, w)
    assert e2 == pytest.approx(e, rel=1e-14)
    n = len(x)
    assert np.array_equal(nodes, np.c_[i, (i + 1) % n, j, (j + 1) % n])
    # a pair in contact makes the energy infinite
    assert kc.barrier_energy(x, i, j, dist.max(), dhat, 1.0, w) == np.inf
    assert ref.contact_barrier_energy(x, i, j, dist.max(), dhat, 1.0, w) == np.inf


def test_barrier_is_c2_at_activation():
    dhat = 0.3
    for g in (dhat * (1 - 1e-6),):
        b0, b1, b2 = kc.barrier(g, dhat)
        assert abs(b0) < 1e-12 and abs(b1) < 1e-6 and abs(b2) < 1e-5
    b0, b1, b2 = kc.barrier(1e-6 * dhat, dhat)
    assert b0 > 0 and b1 < 0 and b2 > 0


# ---------------------------------------------------------------- finite differences
D_CONTACT, D_HAT, KAPPA = 0.05, 0.1, 1.0


def _energy(X):
    g, h = np.empty(12), np.empty((12, 12))
    return kc.pair_barrier(X[0:3], X[3:6], X[6:9], X[9:12], D_CONTACT, D_HAT, KAPPA, False, g, h)


def _twin_energy(X):
    x = X.reshape(4, 3)
    return ref.contact_barrier_energy(x, np.array([0]), np.array([2]), D_CONTACT, D_HAT, KAPPA,
                                      np.ones(1))


def _grad_hess(X):
    g, h = np.empty(12), np.empty((12, 12))
    kc.pair_barrier(X[0:3], X[3:6], X[6:9], X[9:12], D_CONTACT, D_HAT, KAPPA, True, g, h)
    return g, h


def _fd_errors(X, steps, rng):
    """Relative errors of central differences of the energy (kernel and twin) against the
    gradient, and of the gradient against the Hessian, along a random direction."""
    v = rng.normal(size=12)
    g, h = _grad_hess(X)
    eg, et, eh = [], [], []
    for s in steps:
        eg.append(abs((_energy(X + s * v) - _energy(X - s * v)) / (2 * s) - g @ v) / abs(g @ v))
        et.append(abs((_twin_energy(X + s * v) - _twin_energy(X - s * v)) / (2 * s) - g @ v)
                  / abs(g @ v))
        gp, gm = _grad_hess(X + s * v)[0], _grad_hess(X - s * v)[0]
        eh.append(np.linalg.norm((gp - gm) / (2 * s) - h @ v) / np.linalg.norm(h @ v))
    return np.array(eg), np.array(et), np.array(eh)


def _check_slope(err, steps, tol):
    """Second-order convergence of central differences (log-log slope 2 within 0.1 between
    three consecutive steps: a wrong derivative would level off at its error), down to
    ``tol``."""
    slope = np.diff(np.log10(err)) / np.diff(np.log10(steps))
    ok = np.abs(slope - 2) < 0.1
    assert np.any(ok[:-1] & ok[1:]), (err, slope)
    assert err.min() < tol, (err, slope)


def _rot(phi):
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


PAIRS = {  # (p0, p1, q0, q1), angle of near-parallel edges (None: not), distance type
    "EE": ([0, 0, 0], [1, 0, 0], [0.5, -0.5, 0.1], [0.4, 0.5, 0.12], None, kc.TYPE_EE),
    "PE": ([0, 0, 0], [1, 0, 0], [1.1, -0.5, 0.0], [1.12, 0.5, 0.02], None, kc.TYPE_PE),
    "EP": ([0, 0, 0], [1, 0, 0], [0.4, 0.05, 0.11], [0.3, 0.6, 0.9], None, kc.TYPE_EP),
    "PP": ([0, 0, 0], [1, 0, 0], [1.08, 0.05, 0.03], [1.5, 0.5, 0.2], None, kc.TYPE_PP),
    # exactly parallel, end to end: the parallel branch, a unique point-point
    "parallel-PP": ([0, 0, 0], [1, 0, 0], [1.06, 0.0, 0.07], [2.06, 0.0, 0.07], None, kc.TYPE_PP),
}
# near-parallel edge-edge, crossing at the middle, 0.1 apart: the closest points move by
# ~ h / phi^2 under a perturbation h, so edge-edge holds only for h below ~ phi^2
for _phi in (1e-2, 1e-3, 3e-4):  # (at 1e-4 the window of slope 2 narrows to a decade)
    _q = np.array([[-0.4, 0, 0], [0.4, 0, 0]]) @ _rot(_phi).T + [0.5, 0, 0.1]
    PAIRS[f"near-parallel-{_phi:g}"] = ([0, 0, 0], [1, 0, 0], _q[0], _q[1], _phi, kc.TYPE_EE)


@pytest.mark.parametrize("name", list(PAIRS))
def test_pair_barrier_finite_differences(name):
    *pts, phi, ty = PAIRS[name]
    X = np.concatenate([np.asarray(p, float) for p in pts])
    assert kc.closest_parameters(X[0:3], X[3:6], X[6:9], X[9:12])[2] == ty
    e = _energy(X)
    assert 0 < e < np.inf and e == pytest.approx(_twin_energy(X), rel=1e-12)
    _, h = _grad_hess(X)
    np.testing.assert_allclose(h, h.T, rtol=0, atol=1e-10 * np.abs(h).max())
    if phi is None:
        steps, tol = 10.0 ** -np.arange(2.0, 7.0), 1e-8
    else:  # the energy varies on the scale phi^2: central differences bottom out higher
        steps, tol = phi ** 2 * 10.0 ** -np.arange(-0.5, 4.0, 0.5), 1e-8 * phi ** (-2 / 3)
    rng = np.random.default_rng(5)
    for _ in range(3):
        eg, et, eh = _fd_errors(X, steps, rng)
        _check_slope(eg, steps, tol)
        _check_slope(et, steps, tol)
        _check_slope(eh, steps, tol)


def test_parallel_branch_is_finite_and_continuous():
    """Below the parallel threshold the edge-edge type is not used: the distance stays within
    phi^2 l^2 / (8 D) of the true one, continuously, and the derivatives stay bounded."""
    p0, p1 = np.zeros(3), np.array([1.0, 0, 0])
    dists = []
    for phi in (1e-3, 1e-4, 2e-5, 1e-5 * (1 + 1e-9), 1e-5 * (1 - 1e-9), 1e-6, 1e-8, 0.0):
        q = np.array([[-0.4, 0, 0], [0.4, 0, 0]]) @ _rot(phi).T + [0.5, 0, 0.1]
        X = np.concatenate([p0, p1, q[0], q[1]])
        t = kc.closest_parameters(p0, p1, q[0], q[1])[2]
        assert (t == kc.TYPE_EE) == (phi > 1e-5)
        D = kc.segment_distance(p0, p1, q[0], q[1])
        assert 0 <= D - 0.1 <= phi ** 2 * 0.8 ** 2 / (8 * 0.1) + 1e-15
        dists.append(D)
        if phi == 1e-5 * (1 - 1e-9):  # the jump at the threshold is within that bound
            assert abs(D - dists[-2]) < 1e-10
        g, h = _grad_hess(X)
        assert np.all(np.isfinite(g)) and np.all(np.isfinite(h)) and np.any(g != 0)


def test_assembly_finite_differences_on_a_ring():
    """Total energy, node gradient and Hessian blocks of a ring with many active pairs."""
    rng = np.random.default_rng(6)
    x = double_circle(60, 0.12)[0] + 0.005 * rng.normal(size=(120, 3))
    d, dhat, kappa = 0.08, 0.06, 2.0
    skip = 4
    i, j, dist = close_pairs(x, d + dhat, skip)
    assert len(i) > 20 and np.all(dist > d)
    n = len(x)
    w = rng.uniform(0.5, 2.0, len(i))
    e, g, hb, nodes = contact_energy(x, i, j, d, dhat, kappa, w)
    H = np.zeros((3 * n, 3 * n))
    for m in range(len(i)):
        idx = (3 * nodes[m][:, None] + np.arange(3)).ravel()
        H[np.ix_(idx, idx)] += hb[m]
    np.testing.assert_allclose(H, H.T, rtol=0, atol=1e-12 * np.abs(H).max())
    v = rng.normal(size=(n, 3))
    errs_g, errs_h = [], []
    steps = 10.0 ** -np.arange(3.0, 7.0)
    for s in steps:
        ep = ref.contact_barrier_energy(x + s * v, i, j, d, dhat, kappa, w)
        em = ref.contact_barrier_energy(x - s * v, i, j, d, dhat, kappa, w)
        errs_g.append(abs((ep - em) / (2 * s) - np.sum(g * v)) / abs(np.sum(g * v)))
        gp = contact_energy(x + s * v, i, j, d, dhat, kappa, w, want_hess=False)[1]
        gm = contact_energy(x - s * v, i, j, d, dhat, kappa, w, want_hess=False)[1]
        hv = H @ v.ravel()
        errs_h.append(np.linalg.norm(((gp - gm) / (2 * s)).ravel() - hv) / np.linalg.norm(hv))
    _check_slope(np.array(errs_g), steps, 1e-8)
    _check_slope(np.array(errs_h), steps, 1e-7)
    # without the Hessian: the same energy and gradient, no blocks
    e2, g2, hb2, _ = contact_energy(x, i, j, d, dhat, kappa, w, want_hess=False)
    assert e2 == e and np.array_equal(g2, g) and hb2.shape == (0, 12, 12)


# ---------------------------------------------------------------- continuous collision
def _min_gap_along(x, dx, d, skip, alphas):
    return np.array([self_contact(x + a * dx, d, skip)[1] - d for a in alphas])


def test_max_step_head_on():
    """Two layers driven into each other: the bound stops short of contact, not far short."""
    x, core = double_circle(100, 0.1)
    n = len(x)
    d, skip = 0.02, 5
    dx = -0.5 * (x - core)  # the layers close in on the tube's core
    assert max_step_before_contact(x, dx, d, skip) == 1.0  # 0.05 apart at the end
    alphas = np.linspace(0, 1, 2001)
    gaps = _min_gap_along(x, 2 * dx, d, skip, alphas)
    toi = alphas[np.flatnonzero(gaps <= 0)[0]]
    assert toi == pytest.approx(0.8, abs=2e-3)
    alpha = max_step_before_contact(x, 2 * dx, d, skip)
    assert 0.7 * toi < alpha < toi
    assert np.all(gaps[alphas <= alpha] > 0)
    # already in contact
    assert max_step_before_contact(x + 1.9 * dx, dx, d, skip) == 0.0
    # a translation cannot bring anything into contact
    assert max_step_before_contact(x, np.tile([5.0, -2, 1], (n, 1)), d, skip) == 1.0


def test_max_step_random_motions_never_pass_contact():
    rng = np.random.default_rng(7)
    checked = 0
    for trial in range(12):
        x = fourier_ring(rng, 150, amp=0.8)
        d, skip = 0.03, 6
        if self_contact(x, d, skip)[0]:
            continue
        dx = fourier_ring(rng, 150, amp=0.8) - x + 0.02 * rng.normal(size=x.shape)
        alpha = max_step_before_contact(x, dx, d, skip)
        fine = max_step_before_contact(x, dx, d, skip, substep=0.05)  # ~ 20 sub-steps
        alphas = np.linspace(0, 1, 401)
        gaps = _min_gap_along(x, dx, d, skip, alphas)
        hit = np.flatnonzero(gaps <= 0)
        toi = alphas[hit[0]] if len(hit) else np.inf
        assert alpha <= toi and fine <= toi
        assert np.all(gaps[alphas <= max(alpha, fine)] > 0)
        if len(hit):
            checked += 1
            assert min(alpha, fine) > 0.3 * alphas[hit[0] - 1]  # conservative, not useless
        else:
            assert min(alpha, fine) > 0.3
    assert checked >= 3


# ---------------------------------------------------------------- mollified edge-edge, node-edge
def _terms_fd(x, nodes, eps_x, d, dhat, kappa, steps, seed):
    from der.analysis.contact import contact_terms

    rng = np.random.default_rng(seed)
    w = rng.uniform(0.5, 2.0, len(nodes))
    e, g, hb = contact_terms(x, nodes, d, dhat, kappa, w, eps_x)
    assert 0 < e < np.inf
    assert e == pytest.approx(
        ref.contact_barrier_terms_energy(x, nodes, d, dhat, kappa, w, eps_x), rel=1e-12)
    n = len(x)
    H = _dense_symmetric(n, nodes, hb)
    v = rng.normal(size=(n, 3))
    eg, eh = [], []
    for s in steps:
        ep = ref.contact_barrier_terms_energy(x + s * v, nodes, d, dhat, kappa, w, eps_x)
        em = ref.contact_barrier_terms_energy(x - s * v, nodes, d, dhat, kappa, w, eps_x)
        eg.append(abs((ep - em) / (2 * s) - np.sum(g * v)) / abs(np.sum(g * v)))
        gp = contact_terms(x + s * v, nodes, d, dhat, kappa, w, eps_x, want_hess=False)[1]
        gm = contact_terms(x - s * v, nodes, d, dhat, kappa, w, eps_x, want_hess=False)[1]
        hv = H @ v.ravel()
        eh.append(np.linalg.norm(((gp - gm) / (2 * s)).ravel() - hv) / np.linalg.norm(hv))
    _check_slope(np.array(eg), steps, 1e-8)
    _check_slope(np.array(eh), steps, 1e-7)


def test_mollified_edge_edge_finite_differences():
    """Edges at 1 degree (|a x b|^2 below eps_x): the mollified barrier, every type."""
    from der.analysis.contact import edge_pair_nodes

    x = np.zeros((8, 3))
    x[0:2] = [[0, 0, 0], [1, 0, 0]]
    phi = np.radians(1.0)
    for k, (c, t) in enumerate([((0.5, 0, 0.1), 0.0), ((1.2, 0.03, 0.06), 0.5),
                                ((1.45, 0.05, 0.05), 1.0)]):  # EE, PE, PP
        u = 0.4 * np.array([np.cos(phi), np.sin(phi), t * np.sin(phi)])
        x[2 + 2 * k], x[3 + 2 * k] = np.array(c) - u, np.array(c) + u
    nodes = edge_pair_nodes(8, [0, 0, 0], [2, 4, 6])
    eps_x = np.full(3, 1e-3 * 1.0 * 0.8 ** 2)
    c = np.sum(np.cross(x[1] - x[0], x[nodes[:, 3]] - x[nodes[:, 2]]) ** 2, axis=1)
    assert np.all(c < eps_x) and np.all(c > 0.1 * eps_x)
    d, dhat = 0.02, 0.1
    D = kc.quad_distances(x, nodes)
    assert np.all((D > d) & (D < d + dhat))
    types = [kc.closest_parameters(*x[nd])[2] for nd in nodes]
    assert types[0] == kc.TYPE_EE and types[1] in (kc.TYPE_PE, kc.TYPE_EP)
    assert types[2] == kc.TYPE_PP
    _terms_fd(x, nodes, eps_x, d, dhat, 1.0, 10.0 ** -np.arange(3.0, 8.0), 8)
    # parallel edges: the mollified barrier vanishes
    x2 = x.copy()
    x2[3] = x2[2] + (x[1] - x[0]) * 0.8
    from der.analysis.contact import contact_terms

    e, g, _ = contact_terms(x2, nodes[:1], d, dhat, 1.0, None, eps_x[:1])
    assert e == 0 and not g.any()


def test_point_edge_pairs_finite_differences_and_search():
    """Node-edge pairs on two layers: the search against brute force, and the derivatives."""
    from der.analysis.contact import close_point_edge_pairs, point_edge_nodes

    rng = np.random.default_rng(9)
    x = double_circle(60, 0.12, stagger=True)[0]  # feet of the nodes mid-edge: no type switch
    x += 0.005 * rng.normal(size=x.shape)
    n, skip, radius = len(x), 4, 0.14
    k, j, dist = close_point_edge_pairs(x, radius, skip, block=50)
    K, J = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    K, J = K.ravel(), J.ravel()
    s0, s1 = np.abs(J - K), np.abs(J - (K - 1) % n)
    keep = (np.minimum(s0, n - s0) > skip) & (np.minimum(s1, n - s1) > skip)
    K, J = K[keep], J[keep]
    da = ref.segment_distances_all_pieces(x[K], x[K], x[J], x[(J + 1) % n])
    near = da < radius
    assert np.array_equal(k, K[near]) and np.array_equal(j, J[near]) and len(k) > 20
    np.testing.assert_allclose(dist, da[near], rtol=1e-12, atol=1e-15)
    nodes = point_edge_nodes(n, k, j)
    _terms_fd(x, nodes, np.zeros(len(k)), 0.08, 0.06, 2.0, 10.0 ** -np.arange(3.0, 7.0), 10)


# ---------------------------------------------------------------- the pieces together
@pytest.mark.parametrize("mode", ["segments", "ipc"])
def test_newton_with_barrier_and_ccd_keeps_layers_apart(mode):
    """Two layers of a ring pulled onto each other by springs (to a fifth of their 0.12
    separation, below the contact distance 0.05): Newton on springs + barrier, with the step
    bounded by the CCD and an Armijo backtracking, converges to layers in contact, apart.
    ``segments``: edge-edge pairs; ``ipc``: mollified edge-edge plus node-edge pairs."""
    from der.analysis.contact import (close_point_edge_pairs, contact_terms, edge_lengths,
                                      edge_pair_nodes, mollifier_eps, point_edge_nodes)

    x, core = double_circle(40, 0.12)
    n = len(x)
    target = core + 0.2 * (x - core)
    d, dhat, kappa = 0.05, 0.02, 1.0
    lbar = edge_lengths(x)
    skip = int(np.ceil(3 * (d + dhat) / lbar.min()))

    def terms(y, want_hess=True):
        i, j, _ = close_pairs(y, d + dhat, skip)
        nodes, w, eps = edge_pair_nodes(n, i, j), lbar[i] * lbar[j], np.zeros(len(i))
        if mode == "ipc":
            eps = mollifier_eps(lbar, i, j)
            k, jj, _ = close_point_edge_pairs(y, d + dhat, skip)
            nodes = np.vstack([nodes, point_edge_nodes(n, k, jj)])
            w, eps = np.r_[w, lbar[k] * lbar[jj]], np.r_[eps, np.zeros(len(k))]
        e, g, hb = contact_terms(y, nodes, d, dhat, kappa, w, eps, want_hess)
        E, G = e + 0.5 * np.sum((y - target) ** 2), g + (y - target)
        if not want_hess:
            return E, G, None
        H = np.eye(3 * n)
        for m in range(len(nodes)):
            idx = (3 * nodes[m][:, None] + np.arange(3)).ravel()
            np.add.at(H, (idx[:, None], idx[None, :]), hb[m])
        return E, G, H

    for _ in range(50):
        E, G, H = terms(x)
        if np.abs(G).max() < 1e-10:
            break
        shift = 0.0
        while True:  # Newton, shifted to a descent direction where H is not positive
            try:
                c = np.linalg.cholesky(H + shift * np.eye(3 * n))
                break
            except np.linalg.LinAlgError:
                shift = max(2 * shift, 1e-3)
        p = -np.linalg.solve(c.T, np.linalg.solve(c, G.ravel())).reshape(n, 3)
        a = max_step_before_contact(x, p, d, skip)
        assert a > 0
        while terms(x + a * p, False)[0] > E + 1e-4 * a * np.sum(G * p):
            a *= 0.5
            assert a > 1e-12
        x = x + a * p
    assert np.abs(G).max() < 1e-10
    _, dmin, _ = self_contact(x, d, skip)
    assert d < dmin < d + dhat  # in contact, not through
    assert E > 0.5 * np.sum((x - target) ** 2)  # the barrier holds them


# ---------------------------------------------------------------- the contact model in der
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _dense_symmetric(n, nodes, hb):
    """The dense (3N, 3N) Hessian of the pair blocks ``hb`` on ``nodes`` (node-edge blocks
    repeat their node: accumulated), checked symmetric."""
    H = np.zeros((3 * n, 3 * n))
    for m in range(len(nodes)):
        idx = (3 * nodes[m][:, None] + np.arange(3)).ravel()
        np.add.at(H, (idx[:, None], idx[None, :]), hb[m])
    np.testing.assert_allclose(H, H.T, rtol=0, atol=1e-12 * np.abs(H).max())
    return H


def _scene(name="square-I", *over):
    from der import load_scene

    return load_scene(ROOT / "scenes" / f"{name}.toml", list(over))


def _sha(*arrays):
    import hashlib

    return hashlib.sha256(b"".join(np.ascontiguousarray(a).tobytes() for a in arrays)
                          ).hexdigest()[:16]


def test_without_contact_table_relaxation_and_path_are_bit_for_bit_todays():
    """Absent [contact], the model is exactly the one before contact: the numbers (and state
    hashes) of main at the commit contact was built on (acb5c50), as the contact-free solvers
    have changed since: the rigid modes' basis from a Gram matrix (energy 5.311450448284692 ->
    ...6945), the retraction that turns each edge's frame with it (18 -> 16 iterations, the
    energy within the tolerance: ...6563; the path's last energy to 1e-16), the start's
    perturbation phased by arclength (equal edges: the same to round-off; ...6562), the
    bordered solver's gauge rows before node 0 in its band (the path's LU round-off) and the
    rigid modes' basis by a kernel (its round-off: ...6563, the same 16 iterations)."""
    from der.solvers.multilevel import build, relax_scene
    from der.solvers.paths import trace_parameter_path

    sc = _scene("square-I", "mesh.nodes_per_edge=20", "relax.multilevel=false")
    assert sc.contact is None
    ring, model, r = relax_scene(sc)
    assert model.contact is None
    assert (repr(r.energy), r.iterations, _sha(r.state.q)) == (
        "5.311450448286563", 16, "034b9d87b0298313")
    sc = _scene("square-I", "mesh.nodes_per_edge=20")
    ring, model = build(sc)
    pts = trace_parameter_path(sc, ring, model, "curvature.out_of_plane", 0.0, 0.3, ds=0.05,
                               ds_max=0.1, stability=False, switch=False,
                               check_resolution=False)[0].points
    e, lam = np.array([p.energy for p in pts]), np.array([p.lam for p in pts])
    assert (len(pts), repr(float(e[-1])), _sha(e, lam, pts[-1].state.q)) == (
        11, "1.997520459761907", "f74b8f59d6c88026")


def test_contact_table_defaults():
    sc = _scene("square-I", "contact.stiffness=2")
    assert sc.contact.thickness == sc.section.height
    assert sc.contact.activation == 0.25 * sc.section.height
    assert sc.contact.stiffness == 2.0
    sc = _scene("square-I", "contact.thickness=1e-3", "contact.activation=1e-4")
    assert (sc.contact.thickness, sc.contact.activation, sc.contact.stiffness) == (1e-3, 1e-4, 1.0)


def _stacked(thickness, m=20):
    from der.solvers.multilevel import relax_scene

    sc = _scene("square-I", f"mesh.nodes_per_edge={m}", "curvature.out_of_plane=1.0",
                f"contact.thickness={thickness}")
    return relax_scene(sc)


def test_square_at_curvature_one_relaxes_to_circles_a_thickness_apart():
    out = {}
    for h in (5e-4, 2.5e-4):
        ring, model, r = _stacked(h)
        assert r.converged, r.message
        c = model.contact
        dmin = c.min_distance(r.state.x)[0]
        assert dmin >= (1 - 1e-3) * c.d and dmin < c.d + c.dhat  # layers in contact
        assert 0 < model.contact_energy(r.state) < r.energy < 1e-2
        out[h] = r.energy
    assert out[2.5e-4] < out[5e-4]  # the energy falls with the thickness


def test_contact_hessian_matches_finite_differences_of_the_gradient():
    """The Hessian with contact blocks (its band layout) against central differences of the
    gradient, at the stacked circles where the barrier is active."""
    ring, model, r = _stacked(5e-4, m=16)
    s = r.state
    _, g, hv, hs = model.local_hessians(s)
    ab, lay = model.hessian(s, hv, hs)
    assert lay is not model and model.contact_blocks(s) is not None
    from der.kernels.banded import matvec

    rng = np.random.default_rng(3)
    v = rng.normal(size=g.size) * 1e-2
    eps = 1e-5
    gp = model.energy_grad(s.moved(eps * v))[1]
    gm = model.energy_grad(s.moved(-eps * v))[1]
    fd = (gp - gm) / (2 * eps)
    vb = np.empty_like(v)
    vb[lay.pos] = v
    hv_ = matvec(ab, vb)[lay.pos]
    err = np.abs(hv_ - fd).max()
    assert err < 1e-5 * np.abs(fd).max()
    # without its contact blocks the Hessian misses the differences by far more
    ab0 = model.banded(hv, hs)
    vb0 = np.empty_like(v)
    vb0[model.pos] = v
    assert np.abs(matvec(ab0, vb0)[model.pos] - fd).max() > 30 * err


def test_infeasible_start_is_a_status_and_steps_stop_short_of_contact():
    from der.solvers.dynamics_step import _reaches_contact
    from der.solvers.newton import _contact_capped, relax

    ring, model, r = _stacked(5e-4, m=16)
    s = r.state
    c = model.contact
    _, (i, j) = c.min_distance(s.x)
    # push two touching edges' nodes through each other, to a free place on the far side
    # (which pair and multiple of their offset lands free depends on the stacking: the first)
    n = ring.n_nodes
    mid = 0.5 * (s.x + np.roll(s.x, -1, axis=0))
    near = [(a, b) for a in range(n) for b in range(n)
            if min(abs(a - b), n - abs(a - b)) > 3
            and np.linalg.norm(mid[a] - mid[b]) < 2 * c.d]
    found = None
    for a, b in [(i, j)] + near:
        for k in (3.0, 2.5, 2.0, 3.5, 4.0):
            dq = np.zeros((n, 4))
            dq[[a, (a + 1) % n], :3] = k * (s.x[b] - s.x[a])
            dq = dq.ravel()
            if np.isfinite(model.energy(s.moved(dq))):
                found = (a, b, k)
                break
        if found:
            break
    assert found is not None  # the far side, free: only the bound sees the passage
    i, j, k = found
    assert _reaches_contact(model, s, dq)
    p = _contact_capped(model, s, dq)
    assert 0 < np.abs(p).max() < np.abs(dq).max()
    assert np.isfinite(model.energy(s.moved(p)))
    bad = s.moved(dq / k)  # edge i's first node on node j: a gap below zero
    assert not np.isfinite(model.energy(bad))
    res = relax(model, bad, homotopy=())
    assert (res.converged, res.status) == (False, "infeasible")


def test_hexagon_relaxes_without_passing_through_itself():
    from der.solvers.multilevel import relax_scene

    sc = _scene("hexagon-I", "mesh.nodes_per_edge=16", "contact.stiffness=1")
    ring, model, r = relax_scene(sc)
    assert r.converged, r.message
    assert model.contact.min_distance(r.state.x)[0] >= (1 - 1e-3) * model.contact.d


def test_a_path_with_contact_reports_its_closest_approach_and_contact_event():
    import der

    # 1 mm: the followed branch comes into contact at 0.475 and goes on in it to 0.6 (with
    # 0.5 mm it stops where it reaches the barrier's reach, within 1e-4 d of it either side)
    s = der.load_scene(ROOT / "scenes" / "square-I.toml",
                       {"mesh.nodes_per_edge": 16, "output.vtk": False,
                        "contact.thickness": 1e-3})
    p = der.path(s, stop=0.6, progress=False)
    assert p.completed and all(r.completed for r in p.segments)
    c = p.contact
    assert c["path_min_edge_distance_over_thickness"] >= 1 - 1e-3
    kinds = [e.kind for e in p.events]
    assert "contact" in kinds and "self_contact" not in kinds
    first = next(e for e in p.events if e.kind == "contact")
    assert first.energy_J == pytest.approx(first.energy_UL_GJ * p.ring.energy_scale)


def test_small_ring_kernels_match_the_search_and_the_ccd_of_all_pairs(monkeypatch):
    """A small ring's exact bounds (kernels over all pairs, midpoints first, which self_contact
    uses up to DENSE_MAX edges): the smallest distance and its pair are those of the KD-tree
    search, the step bound is additive_ccd's over every pair, on random, planar and stacked
    rings, far from and near contact."""
    from der.analysis import contact as C

    monkeypatch.setattr(C, "DENSE_MAX", 0)  # self_contact by its KD-tree search
    rng = np.random.default_rng(3)
    cases = 0
    for trial in range(60):
        n = int(rng.integers(8, 130))
        skip = int(rng.integers(2, 5))
        if trial % 3 == 0:
            x, _ = double_circle(n // 2, 0.05)
            n = len(x)
        else:
            x = fourier_ring(rng, n, amp=0.5)
            x[:, 2] *= trial % 2  # every other one planar
        x = np.ascontiguousarray(x)
        _, dmin, pair = self_contact(x, 0.01, skip)
        assert kc.ring_min_distance(x, skip) == (dmin, *pair)
        i, j = np.triu_indices(n, 1)
        keep = np.minimum(j - i, n - (j - i)) > skip
        nodes = np.ascontiguousarray(np.column_stack([i, (i + 1) % n, j, (j + 1) % n])[keep])
        dx = rng.normal(size=(n, 3)) * rng.choice([1e-3, 1e-2, 1e-1, 1.0])
        rel = np.ascontiguousarray(dx - dx.mean(axis=0))
        for d in (1e-3, 0.5 * dmin, 0.99 * dmin, 1.01 * dmin):
            t = kc.additive_ccd(x, rel, nodes, d, 0.1, 1000)
            assert kc.ring_additive_ccd(x, rel, skip, d, 0.1, 1000) == t
            cases += 0.0 < t < 1.0
    assert cases >= 20  # steps that the bound does cut


def test_contact_models_bounds_agree_on_small_and_large_rings(monkeypatch):
    """The contact model's exact bounds on a small ring (SMALL_RING) against its pair list and
    reference bounds: a lower bound of the smallest distance that holds, and a step bound that
    keeps every gap positive, on the stacked circles and small moves about them."""
    import der.analysis.contact_model as CM

    ring, model, r = _stacked(5e-4, m=16)
    c = model.contact
    assert c.n <= CM.SMALL_RING
    rng = np.random.default_rng(11)
    x0 = r.state.x.copy()
    for k in range(20):
        x = x0 + rng.normal(size=x0.shape) * 0.05 * c.dhat
        dx = rng.normal(size=x.shape) * c.dhat * (k % 4)
        exact = c.lower_bound(x)
        t_small = c.max_step(x, dx)
        monkeypatch.setattr(CM, "SMALL_RING", 0)
        big = CM.ContactModel(c.lbar, c.vlen, c.d, c.dhat, c.stiffness)
        assert big.lower_bound(x) <= exact == c.min_distance(x)[0]
        t_big = big.max_step(x, dx)
        monkeypatch.undo()
        for t in (t_small, t_big):
            alphas = np.linspace(0.0, t, 41)
            assert min(self_contact(x + a * dx, c.d, c.skip)[1] for a in alphas) > c.d
        assert t_small >= 0.5 * t_big  # not a useless bound (a heuristic margin)
    # passed through itself (two layers closer than d): no step, an infinite energy
    x = np.ascontiguousarray(x0.copy())
    k = c.min_distance(x0)[1]
    x[k[1]] = x[k[0]]  # one edge's first node onto the other's
    assert c.lower_bound(x) <= c.d
    assert c.max_step(x, rng.normal(size=x.shape) * c.dhat) == 0.0
    assert c.energy(x) == np.inf


@pytest.mark.parametrize("n", [30, 200, 500])
def test_small_rings_find_the_kd_trees_candidate_pairs(n, monkeypatch):
    """Up to DENSE_MAX edges the candidates come from all midpoint distances at once: the same
    pairs, in the same order, as the KD-tree's."""
    from der.analysis import contact as C

    rng = np.random.default_rng(n)
    for _ in range(4):
        x = np.cumsum(0.05 * rng.standard_normal((n, 3)), axis=0)
        r = 0.1 + 0.2 * rng.random()
        dense = list(C.candidate_blocks(x, r, 3))
        monkeypatch.setattr(C, "DENSE_MAX", 0)
        tree = list(C.candidate_blocks(x, r, 3))
        monkeypatch.undo()
        assert len(dense) == 1 and len(dense[0][0]) > 0
        for k in range(2):
            assert np.array_equal(dense[0][k], np.concatenate([b[k] for b in tree]))


def test_pair_list_gives_what_a_search_at_every_state_gives():
    """The contact model's pair list (kept while no node moves more than half its skin) against
    a fresh model, which searches at the state itself, along small random moves about the
    stacked circles: the same energy, gradient and active blocks, a lower bound of the smallest
    distance that holds, the same step bound; the list is not searched again at every state."""
    from der.analysis.contact import max_step_before_contact
    from der.analysis.contact_model import ContactModel

    ring, model, r = _stacked(5e-4, m=16)
    c = model.contact
    fresh = lambda: ContactModel(c.lbar, c.vlen, c.d, c.dhat, c.stiffness)
    rng = np.random.default_rng(7)
    x = r.state.x.copy()
    c.terms(x)
    searches = c.searches
    # a slow rigid rotation (no distance changes, but the nodes move out of the list's skin)
    # and small random moves
    th = 0.5 * c.dhat / np.abs(x).max()
    rot = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
    for k in range(40):
        x = x @ rot.T + rng.normal(size=x.shape) * 0.03 * c.dhat
        Et, gt, Ht, _ = c.terms(x)  # a trial state's: no blocks; then the blocks at it
        E, g, H, nodes = c.terms(x, True)
        E0, g0, H0, nodes0 = fresh().terms(x, True)
        assert Ht is None and Et == E and np.array_equal(gt, g)
        assert E == E0 and np.array_equal(g, g0)
        assert np.array_equal(nodes, nodes0) and np.array_equal(H, H0)
        assert 0 < E < np.inf
        dmin = c.min_distance(x)[0]
        assert c.lower_bound(x) <= dmin
        dx = rng.normal(size=x.shape) * 0.2 * c.dhat * (k % 3)
        assert c.max_step(x, dx) == max_step_before_contact(x, dx, c.d, c.skip)
    assert 0 < c.searches - searches < 20  # the list was kept, and renewed


def test_atlas_reads_contact_from_the_contact_model():
    """The atlas's ``self_contact`` flag: with [contact] a pair within the barrier's reach (the
    stacked circles touch, a gap above d); without it the contact-free criterion (closer than
    the section's larger side), which flags the same circles as passing through."""
    import math

    from der.solvers.atlas_identity import Atlas

    ring, model, r = _stacked(5e-4)
    atlas = Atlas(_scene("square-I", "mesh.nodes_per_edge=20", "curvature.out_of_plane=1.0",
                         "contact.thickness=5e-4", "states.budget_s=60"), math.inf)
    hit, dmin = atlas._contact(r.state.x)
    assert hit and dmin >= (1 - 1e-3) * model.contact.d
    bare = Atlas(_scene("square-I", "mesh.nodes_per_edge=20", "curvature.out_of_plane=1.0",
                        "states.budget_s=60"),
                 math.inf)
    assert bare.model.contact is None
    hit0, dmin0 = bare._contact(r.state.x)
    assert hit0 and dmin0 == pytest.approx(dmin, rel=1e-9)
    # 1.5 times larger: the layers 1.5 d apart, out of the barrier's reach (d + dhat = 1.25 d)
    # but closer than the section's width (4 d), which the contact-free criterion flags
    wide = r.state.x * 1.5
    assert not atlas._contact(wide)[0] and bare._contact(wide)[0]


def test_atlas_reads_every_stacking_order_in_contact():
    """With [contact] the gaps stay above d, so the atlas reads the order of parts wherever
    they cross (half of d as the threshold): the stacked circles' sides 1 and 3, which lie on
    each other by the contact-free threshold (the section's larger side, ``=``), are ordered."""
    import math

    from der.analysis.identity import stacking
    from der.solvers.atlas_identity import Atlas

    ring, model, r = _stacked(5e-4)
    over = ("mesh.nodes_per_edge=20", "curvature.out_of_plane=1.0", "states.budget_s=60")
    atlas = Atlas(_scene("square-I", *over, "contact.thickness=5e-4"), math.inf)
    bare = Atlas(_scene("square-I", *over), math.inf)
    assert atlas.order_thick == pytest.approx(0.5 * model.contact.d)
    with_contact = stacking(ring, r.state.x, atlas.order_thick)
    without = stacking(ring, r.state.x, bare.order_thick)
    assert "=" not in with_contact and "=" in without
    orders = {item[0] + item[2]: item[1] for item in with_contact.split()}
    assert orders["02"] in "<>" and orders["13"] in "<>"


def test_bending_with_contact_reports_its_closest_approach():
    """``der bend`` with [contact]: the bending path's distances and first contact (the study
    passed the float G J / L where the contact summary calls a function of the angle, and
    failed with a TypeError)."""
    import der

    s = der.load_scene(ROOT / "scenes" / "square-I.toml",
                       {"mesh.nodes_per_edge": 16, "output.vtk": False,
                        "contact.stiffness": 1.0})
    b = der.bend(s, progress=False)
    c = b.path_contact
    assert c["bend_min_edge_distance_over_thickness"] >= 1 - 1e-3
    first = c["bend_contact_points"][0]
    assert first["kind"] == "contact" and 0 < first["param"] < 2 * np.pi


# ------------------------------------------------------------ the barrier continued across kinks
def _continued(x, xref, nodes, eps_x, d, dhat, kappa, w, want_hess=True):
    types = kc.pair_types(xref, nodes, eps_x, d, dhat)
    return kc.barrier_terms_typed(x, nodes, d, dhat, kappa, w, eps_x, types, want_hess)


def _continued_fd(x, xref, nodes, eps_x, d, dhat, kappa, steps, seed):
    """The continued barrier at ``x`` from ``xref``'s pieces: its energy against the numpy twin,
    its gradient and Hessian against central differences."""
    rng = np.random.default_rng(seed)
    w = rng.uniform(0.5, 2.0, len(nodes))
    e, g, hb = _continued(x, xref, nodes, eps_x, d, dhat, kappa, w)
    assert 0 < e < np.inf
    assert e == pytest.approx(ref.contact_barrier_continued_energy(
        x, nodes, d, dhat, kappa, w, eps_x, xref), rel=1e-12)
    n = len(x)
    H = _dense_symmetric(n, nodes, hb)
    v = rng.normal(size=(n, 3))
    eg, eh = [], []
    for s in steps:
        ep, em = (ref.contact_barrier_continued_energy(x + t * v, nodes, d, dhat, kappa, w, eps_x,
                                                       xref) for t in (s, -s))
        eg.append(abs((ep - em) / (2 * s) - np.sum(g * v)) / abs(np.sum(g * v)))
        gp, gm = (_continued(x + t * v, xref, nodes, eps_x, d, dhat, kappa, w, False)[1]
                  for t in (s, -s))
        hv = H @ v.ravel()
        eh.append(np.linalg.norm(((gp - gm) / (2 * s)).ravel() - hv) / np.linalg.norm(hv))
    _check_slope(np.array(eg), steps, 1e-8)
    _check_slope(np.array(eh), steps, 1e-7)


def _ring_of(*pts):
    return np.array(pts, dtype=float)


# (x at the reference, x where the pair has left the reference's piece, nodes, eps_x, pieces)
CONTINUED = {
    # a node whose foot passes the end of the edge: point-edge continued as point-line
    "node-edge PE->PP": (_ring_of([0.9, 0.08, 0.01], [0, 0, 0], [1, 0, 0]),
                         _ring_of([1.1, 0.07, 0.02], [0, 0, 0], [1, 0, 0]),
                         [[0, 0, 1, 2]], [0.0], (kc.TYPE_PE, kc.TYPE_PP)),
    # and back: point-point continued as the distance to that end
    "node-edge PP->PE": (_ring_of([1.1, 0.07, 0.02], [0, 0, 0], [1, 0, 0]),
                         _ring_of([0.9, 0.08, 0.01], [0, 0, 0], [1, 0, 0]),
                         [[0, 0, 1, 2]], [0.0], (kc.TYPE_PP, kc.TYPE_PE)),
    # crossing edges whose closest point on one passes its end: edge-edge <-> point-edge
    "edge-edge EE->EP": (_ring_of([0, 0, 0], [1, 0, 0], [0.5, 0.9, 0.1], [0.5, -0.1, 0.1]),
                         _ring_of([0, 0, 0], [1, 0, 0], [0.5, 1.1, 0.1], [0.5, 0.1, 0.1]),
                         [[0, 1, 2, 3]], [0.0], (kc.TYPE_EE, kc.TYPE_EP)),
    "edge-edge PE->EE": (_ring_of([0, 0, 0], [1, 0, 0], [1.05, -0.5, 0.1], [1.05, 0.5, 0.12]),
                         _ring_of([0, 0, 0], [1, 0, 0], [0.95, -0.5, 0.1], [0.95, 0.5, 0.12]),
                         [[0, 1, 2, 3]], [0.0], (kc.TYPE_PE, kc.TYPE_EE)),
    # edges at 1 degree, mollified, turned to 2 degrees: the mollifier's polynomial continued
    "mollified 1->2 deg": (
        _ring_of([0, 0, 0], [1, 0, 0], [0.1, -0.00698, 0.1], [0.9, 0.00698, 0.1]),
        _ring_of([0, 0, 0], [1, 0, 0], [0.1, -0.014, 0.1], [0.9, 0.014, 0.1]),
        [[0, 1, 2, 3]], [1e-3 * 0.8 ** 2], (kc.TYPE_EE, kc.TYPE_EE)),
}


@pytest.mark.parametrize("name", list(CONTINUED))
def test_continued_barrier_matches_twin_and_finite_differences(name):
    """Off the reference's piece the continued barrier is its piece's smooth formula: the numba
    kernel against its numpy twin and central differences; on the piece it is the barrier."""
    xref, x, nodes, eps_x, (t_ref, t_x) = CONTINUED[name]
    nodes, eps_x = np.array(nodes, np.int64), np.array(eps_x)
    d, dhat = 0.05, 0.1
    assert kc.closest_parameters(*xref[nodes[0]])[2] == t_ref
    assert kc.closest_parameters(*x[nodes[0]])[2] == t_x
    _continued_fd(x, xref, nodes, eps_x, d, dhat, 1.0, 10.0 ** -np.arange(3.0, 8.0), 3)
    if "mollified" in name:  # the mollifier's side changed, not the type
        c = [np.sum(np.cross(y[1] - y[0], y[3] - y[2]) ** 2) for y in (xref, x)]
        assert c[0] < eps_x[0] < c[1]
    else:  # it differs from the barrier at x, which is on another piece
        e_plain = kc.barrier_terms(x, nodes, d, dhat, 1.0, np.ones(1), eps_x, False)[0]
        e_cont = _continued(x, xref, nodes, eps_x, d, dhat, 1.0, np.ones(1), False)[0]
        assert e_cont != pytest.approx(e_plain, rel=1e-6)
    # on its own piece: exactly the barrier's terms
    for y in (xref, x):
        w = np.array([1.3])
        plain = kc.barrier_terms(y, nodes, d, dhat, 1.0, w, eps_x, True)
        cont = _continued(y, y, nodes, eps_x, d, dhat, 1.0, w)
        for a, b in zip(plain, cont):
            np.testing.assert_array_equal(a, b)


def test_continued_edge_edge_piece_of_edges_turned_parallel_is_the_segment_distance():
    """An edge-edge pair at the reference that is parallel (|a x b|^2 below PARALLEL_EPS) at
    the state has no line-line piece there: kernel and twin both take the segment distance (the
    mollifier makes it small, but not zero)."""
    d, dhat = 0.05, 0.1
    nodes, w = np.array([[0, 1, 2, 3]], np.int64), np.ones(1)

    def pair(phi):  # edge 1 turned by phi about z, 0.12 above edge 0, overlapping it
        return np.array([[0.0, 0, 0], [1.0, 0, 0], [0.2, -0.5 * np.sin(phi), 0.12],
                         [0.2 + np.cos(phi), 0.5 * np.sin(phi), 0.12]])

    xref, x = pair(2e-4), pair(5e-6)
    eps_x = np.array([1e-6])  # the mollifier's threshold on |a x b|^2, above both
    assert kc.closest_parameters(*xref[nodes[0]])[2] == kc.TYPE_EE
    e = _continued(x, xref, nodes, eps_x, d, dhat, 1.0, w, False)[0]
    e_ref = ref.contact_barrier_continued_energy(x, nodes, d, dhat, 1.0, w, eps_x, xref)
    assert e > 0 and e == pytest.approx(e_ref, rel=1e-9)


def test_barrier_hessian_jumps_at_a_kink_and_the_continued_one_does_not():
    """A node sliding past the end of an edge: the barrier's Hessian jumps (it is C1 there),
    the barrier continued from one side changes by O(step)."""
    nodes, eps_x, w = np.array([[0, 0, 1, 2]]), np.zeros(1), np.ones(1)
    d, dhat = 0.05, 0.1

    def at(t):
        return _ring_of([1.0 + t, 0.08, 0.01], [0, 0, 0], [1, 0, 0])

    jumps, cont = [], []
    for eps in (1e-3, 1e-4, 1e-5):
        hm = kc.barrier_terms(at(-eps), nodes, d, dhat, 1.0, w, eps_x, True)[2][0]
        hp = kc.barrier_terms(at(eps), nodes, d, dhat, 1.0, w, eps_x, True)[2][0]
        hc = _continued(at(eps), at(-eps), nodes, eps_x, d, dhat, 1.0, w)[2][0]
        jumps.append(np.abs(hp - hm).max() / np.abs(hm).max())
        cont.append(np.abs(hc - hm).max() / np.abs(hm).max())
    assert min(jumps) > 0.1
    assert cont[-1] < 1e-3 and cont[0] / cont[-1] > 50  # O(step)


def test_pair_types_and_pieces_of_the_contact_model():
    """ContactModel.pieces counts the active pairs that changed piece or came within reach; the
    continued terms equal the model's terms where none did."""
    from der.analysis.contact_model import ContactModel

    x0 = double_circle(40, 0.105, stagger=True)[0]
    n = len(x0)
    lbar = np.linalg.norm(np.roll(x0, -1, axis=0) - x0, axis=1)
    cm = ContactModel(lbar, 0.5 * (lbar + np.roll(lbar, 1)), 0.1, 0.025, 1.0)
    E, g, H, nodes = cm.terms(x0, True)
    assert len(nodes) > 10 and 0 < E < np.inf
    assert cm.pieces(x0, x0)[1] == 0
    Ec, gc, Hc, nc = cm.terms_continued(x0, x0)
    assert Ec == E and np.array_equal(gc, g) and np.array_equal(Hc, H) and np.array_equal(nc, nodes)
    # one turn slid along the other by a quarter edge: the feet pass the edges' ends
    th = np.arctan2(x0[:, 1], x0[:, 0])
    rot = np.where(np.arange(n) < n // 2, 0.0, 0.25 * 2 * np.pi / 40)
    x1 = x0.copy()
    x1[:, 0] = np.cos(th + rot) * np.hypot(x0[:, 0], x0[:, 1])
    x1[:, 1] = np.sin(th + rot) * np.hypot(x0[:, 0], x0[:, 1])
    _, changed = cm.pieces(x1, x0)
    assert changed > 0
    E1 = cm.terms(x1)[0]
    Ec1 = cm.terms_continued(x1, x0)[0]
    assert np.isfinite(E1) and np.isfinite(Ec1) and Ec1 != E1


def test_a_path_crosses_the_barriers_kinks_at_the_default_thickness():
    """square-I at 16 per edge, d = h: the followed branch reaches the barrier at 0.475, where
    pairs come within reach and change piece and the tangent turns at any step (cos ~0.6 to
    0.9); the step across is taken (der.solvers.continuation.kinks) and both segments reach 0.6
    without passing through."""
    import der

    s = der.load_scene(ROOT / "scenes" / "square-I.toml",
                       {"mesh.nodes_per_edge": 16, "output.vtk": False, "contact.stiffness": 1.0})
    p = der.path(s, stop=0.6, progress=False)
    assert p.completed and all(r.completed for r in p.segments) and len(p.segments) == 2
    assert p.segments[1].points[-1].lam == pytest.approx(0.6)
    assert p.contact["path_min_edge_distance_over_thickness"] >= 1 - 1e-3
    assert "contact" in [e.kind for e in p.events]


def test_a_kink_step_must_land_on_the_path(monkeypatch):
    """The guard reads where a step lands, not only the continued tangent there. square-I at 16
    per edge: the step across the kink at 0.4749 (8 pairs coming within reach; tangent cos 0.64)
    is taken, its secant in the plane of the last and new tangents (cos 1 - 1e-9, 0.30 along
    the last, 0.78 along the new) and the tangent of the barrier continued from the last
    point's pieces at its point the last tangent (cos 1 - 2e-9). Its point moved by ds / 2
    either way along either of the two softest modes of the Hessian there (in the arclength
    plane; one of the four moves back off the kink) keeps that continued tangent (cos 1 - 6e-7:
    the guard on it alone took the step) but its secant leaves the plane (cos 0.89 to 0.91):
    refused."""
    import der
    from scipy.linalg import eigh, null_space

    from der.solvers.continuation import kinks

    offered = []
    crossed = kinks.crossed

    def record(cont, prev, state, lam, t0, t1, min_cos):
        ok = crossed(cont, prev, state, lam, t0, t1, min_cos)
        offered.append((cont, prev, state, lam, t0, t1, ok))
        return ok

    monkeypatch.setattr(kinks, "crossed", record)
    s = der.load_scene(ROOT / "scenes" / "square-I.toml",
                       {"mesh.nodes_per_edge": 16, "output.vtk": False, "contact.stiffness": 1.0})
    p = der.path(s, stop=0.6, progress=False)
    assert p.completed
    taken = [o for o in offered if o[6]]
    assert len(taken) == 1
    cont, prev, state, lam, t0, t1, _ = taken[0]
    assert lam == pytest.approx(0.47493, abs=1e-5)

    def tangent_at(y):  # as the tracer has it: oriented by the step's secant
        tq, tl = cont.tangent(y, lam, t0)
        if cont.w * tq @ (y.q - prev.state.q) + tl * (lam - prev.lam) < 0:
            tq, tl = -tq, -tl
        return tq, tl

    def cos(a, b):
        return cont.w * a[0] @ b[0] + a[1] * b[1]

    # the step taken: as the tracer took it
    t1 = tangent_at(state)
    assert cos(t0, t1) < 0.7
    sec, a, b = kinks.secant_in_plane(cont, prev, state, lam, t0, t1)
    assert sec > 1 - 1e-6 and a > 0.2 and b > 0.5
    assert cos(kinks.continued_tangent(cont, state, lam, prev.state, t0), t0) > 1 - 1e-8
    tangent_at(state)
    assert crossed(cont, prev, state, lam, t0, t1, 0.97)
    # its point moved along the softest modes of the constrained Hessian there
    bs = cont._factored(state, lam)[4]
    nd, nc = bs.nd, bs.nc
    K = np.array([bs.K_matvec(e) for e in np.eye(nd + nc)]).T
    Z = null_space(K[nd:, :nd])
    modes = Z @ eigh(Z.T @ K[:nd, :nd] @ Z)[1][:, :2]
    dq = state.q - prev.state.q
    ds = np.sqrt(cont.w * dq @ dq + (lam - prev.lam) ** 2)
    refused = 0
    for v in modes.T:
        v = v - (v @ t0[0]) / (t0[0] @ t0[0]) * t0[0]  # the arclength equation still holds
        v /= np.sqrt(cont.w * v @ v)
        for sign in (1.0, -1.0):
            y = state.retracted(0.5 * sign * ds * v)
            if cont.p.model_at(lam).contact.pieces(y.x, prev.state.x)[1] == 0:
                continue  # moved back off the kink: not a kink step
            ty = tangent_at(y)
            assert cos(kinks.continued_tangent(cont, y, lam, prev.state, t0), t0) > 1 - 1e-5
            assert kinks.secant_in_plane(cont, prev, y, lam, t0, ty)[0] < 0.95
            tangent_at(y)
            assert not crossed(cont, prev, y, lam, t0, ty, 0.97)
            refused += 1
    assert refused >= 3


def test_kink_steps_need_a_piece_change_and_a_continued_tangent():
    """kinks.crossed refuses a step across which no active pair changed piece, and one whose
    test fails (here the model at the new point); one too long (kinks.MAX_DS) is not offered
    to it."""
    from types import SimpleNamespace

    from der.solvers.continuation import kinks

    x0 = double_circle(40, 0.105, stagger=True)[0]
    lbar = np.linalg.norm(np.roll(x0, -1, axis=0) - x0, axis=1)
    from der.analysis.contact_model import ContactModel

    cm = ContactModel(lbar, 0.5 * (lbar + np.roll(lbar, 1)), 0.1, 0.025, 1.0)
    model = SimpleNamespace(contact=cm)
    cont = SimpleNamespace(p=SimpleNamespace(model_at=lambda lam: model), _last_factored=None)
    st = SimpleNamespace(x=x0)
    prev = SimpleNamespace(state=st)
    # no piece changed
    assert not kinks.crossed(cont, prev, st, 0.0, (None, 0.0), (None, 0.0), 0.97)
    assert kinks.continued_tangent(cont, st, 0.0, st, (None, 0.0)) is None  # nothing factored
    assert kinks.MAX_DS <= 1e-4

    def outside(lam):
        raise ValueError("a model that cannot be built")

    # a failure is a refused step, not an exception
    bad = SimpleNamespace(p=SimpleNamespace(model_at=outside), _last_factored=None)
    assert not kinks.crossed(bad, prev, st, 0.0, (None, 0.0), (None, 0.0), 0.97)


def test_hexagon_bending_ramp_with_contact_starts():
    """hexagon-I's ramp of the natural curvature under the loads (0 -> 0.5) meets the barrier at
    0.387, where pairs come within reach; it completes and the bending path starts."""
    import der
    from der.studies.bending import compute

    s = der.load_scene(ROOT / "scenes" / "hexagon-I.toml",
                       {"output.vtk": False, "contact.stiffness": 1.0})
    res = compute(s, progress=False, stop=0.02)
    assert res.ramp.completed and res.path is not None
    assert res.ramp.points[-1].lam == pytest.approx(s.curvature.out_of_plane)


@pytest.mark.slow
def test_square_path_with_contact_completes_at_50_per_edge():
    """benchmarks/bench_contact.py --on-off's path: 0 -> 1.2 at 50 per edge with contact. The
    main path completes; the followed branch gets past its contact at 0.472 and its folds to the
    sliding layers near natural curvature 1, where its outcome depends on round-off
    (docs/contact.md: it completes or stops between 1.02 and 1.09); nothing passes through."""
    import der

    s = der.load_scene(ROOT / "scenes" / "square-I.toml",
                       {"mesh.nodes_per_edge": 50, "output.vtk": False, "contact.stiffness": 1.0})
    p = der.path(s, start=0.0, stop=1.2, progress=False)
    assert p.completed and len(p.segments) >= 2
    assert p.segments[1].status in ("completed", "returned", "step_too_small")
    assert max(q.lam for q in p.segments[1].points) > 1.0
    assert p.contact["path_min_edge_distance_over_thickness"] >= 1 - 1e-3


def test_smallest_step_defaults_to_1e_9_with_contact():
    """path.ds_min and bending.ds_min: 1e-6 without [contact], 1e-9 with it (its folds are sharp
    on the scale of the gap), a value given kept; a default is resolved anew in a scene derived
    with [contact] added (e.g. a sweep's contact axis) and in the scene's TOML read back."""
    import der

    f = ROOT / "scenes" / "square-I.toml"
    off = der.load_scene(f).with_table("path").with_table("bending")
    on = der.load_scene(f, {"contact.stiffness": 1.0}).with_table("path").with_table("bending")
    assert (off.path.ds_min, off.bending.ds_min) == (1e-6, 1e-6)
    assert (on.path.ds_min, on.bending.ds_min) == (1e-9, 1e-9)
    given = der.load_scene(f, {"contact.stiffness": 1.0, "path.ds_min": 1e-7}).with_table("path")
    assert given.path.ds_min == 1e-7
    assert der.load_scene(on.to_toml()).path.ds_min == 1e-9
    derived = off.with_values({"contact.stiffness": 1.0})
    assert (derived.path.ds_min, derived.bending.ds_min) == (1e-9, 1e-9)
    assert given.with_values({"contact.activation": 1e-4}).path.ds_min == 1e-7
