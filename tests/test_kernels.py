"""The numba energy kernels against their numpy twin, and their derivatives by finite differences.

The Hessian of ``energy_grad_hess`` is exact for the energy whose reference frames are
parallel-transported from the *current* state (time-parallel transport), so every finite
difference here is of the twin ``reference.energy(q, u_src, t_src, mref_src, ...)`` with the
source frames held fixed at the state's own: first differences for the gradient, second
differences of the energy for the Hessian. Never of the kernel gradient at moved states (their
frames would come from a different source).

The states are real built rings (a rigid-joint square with slots 90/45, so edges are twisted in
the assembled ring, and a rounded-corner square), naturally curved, randomly perturbed out of
equilibrium; vertex 0 is both the vertex that closes the loop and a joint. Each energy term is
isolated by zeroing the other terms' stiffness in ``S`` and ``ea``. The step is swept over
decades and the error's slope is asserted (central differences: error ~ h^2 until round-off).
"""
import numpy as np
import pytest

from der.kernels import reference as R
from der.kernels import rod as K
from der.model.rod import RodModel
from der.solvers.start import flat_state

RINGS = {
    "rigid-90-45": ("square-slots-90-45", "mesh.nodes_per_edge=4"),
    "rounded": ("square-I-reference", "mesh.nodes_per_edge=4", "mesh.nodes_per_corner=2"),
}
EA_TEST = 100.0  # a moderate stretching stiffness, so that no term swamps the others


def term_stiffness(S, ea, term):
    """(S, ea) with every term but ``term`` switched off."""
    if term == "stretch":
        return np.zeros_like(S), ea
    if term == "bend":
        Sb = S.copy()
        Sb[:, 2, :] = 0.0
        Sb[:, :, 2] = 0.0
        return Sb, np.zeros_like(ea)
    if term == "twist":
        St = np.zeros_like(S)
        St[:, 2, 2] = S[:, 2, 2]
        return St, np.zeros_like(ea)
    return S, ea


TERM_SETS = {"stretch": ("stretch",), "bend": ("bend",), "twist": ("twist",), "total": None}


class Case:
    """A perturbed state of a built ring and everything needed to evaluate its energy: the twin
    with the other terms' stiffness zeroed (:func:`term_stiffness`), the kernel through
    ``RodModel``'s ``terms``."""

    def __init__(self, build, ring_key, term="total", seed=3, ea=EA_TEST):
        _, self.ring, self.model = build(*RINGS[ring_key])
        ring = self.ring
        n = ring.n_nodes
        rng = np.random.default_rng(seed)
        dq = np.zeros((n, 4))
        dq[:, :3] = 0.1 * ring.vlen[:, None] * rng.standard_normal((n, 3))  # ~ edge / 10
        dq[:, 3] = 0.3 * rng.standard_normal(n)
        self.s = flat_state(ring).moved(dq.ravel())
        self.term = term
        self.full_ea = np.full(n, float(ea))

    @property
    def S(self):
        return term_stiffness(self.ring.S, self.full_ea, self.term)[0]

    @property
    def ea(self):
        return term_stiffness(self.ring.S, self.full_ea, self.term)[1]

    def twin_args(self):
        s, r = self.s, self.ring
        return (s.u, s.t, s.mref, r.lbar, r.kbar, r.mbar, self.S, self.ea)

    def twin(self, q):
        return R.energy(q, *self.twin_args())

    def kernel(self, want_hess=True):
        """(E, g, hv, hs) of the term (hv, hs None without ``want_hess``)."""
        model = RodModel(self.ring, ea=self.full_ea)
        terms = TERM_SETS[self.term]
        if want_hess:
            return model.local_hessians(self.s, terms=terms)
        return (*model.energy_grad(self.s, terms=terms), None, None)


def slope(hs, errs):
    return np.polyfit(np.log(hs), np.log(errs), 1)[0]


def fd_gradient(f, q, h):
    I = np.eye(q.size)
    return np.array([(f(q + h * I[k]) - f(q - h * I[k])) / (2 * h) for k in range(q.size)])


def band_pairs(nd, width=10):
    """Dof pairs (a <= b) within ``width`` of each other around the loop: every vertex stencil
    (11 consecutive dofs, cyclically) lies inside this band."""
    return [(a, b) for a in range(nd) for b in range(a, nd) if min(b - a, nd - (b - a)) <= width]


def fd_hessian(f, q, h, pairs):
    nd = q.size
    I = np.eye(nd)
    H = np.zeros((nd, nd))
    for a, b in pairs:
        da, db = h * I[a], h * I[b]
        v = (f(q + da + db) - f(q + da - db) - f(q - da + db) + f(q - da - db)) / (4 * h * h)
        H[a, b] = H[b, a] = v
    return H


@pytest.mark.parametrize("ring_key", list(RINGS))
@pytest.mark.parametrize("ea", [EA_TEST, None])
def test_kernel_energy_matches_twin(build, ring_key, ea):
    """Kernel energy == numpy twin to 1e-12 relative, with moderate and with the real EA, on
    several random states; and the kernel's split into terms adds up."""
    for seed in range(3):
        c = Case(build, ring_key, seed=seed, ea=EA_TEST if ea is None else ea)
        if ea is None:
            c.full_ea = c.ring.ea
        E, _, _, _ = c.kernel(False)
        Et = c.twin(c.s.q)
        assert abs(E - Et) <= 1e-12 * abs(Et)
        es, eb, et, ev, ee = K.energy_terms(c.s.x, c.s.theta, c.s.u, c.s.mref, c.ring.lbar,
                                            c.ring.kbar, c.ring.mbar, c.S, c.ea)
        assert abs(es + eb + et - Et) <= 1e-12 * abs(Et)
        assert np.isclose(ev.sum() + ee.sum(), Et, rtol=1e-12, atol=0)


@pytest.mark.parametrize("ring_key", list(RINGS))
@pytest.mark.parametrize("term", ["stretch", "bend", "twist"])
def test_isolated_terms(build, ring_key, term):
    """Zeroing the other stiffnesses leaves exactly the one term (in the kernel's split too)."""
    c = Case(build, ring_key, term)
    es, eb, et, _, _ = K.energy_terms(c.s.x, c.s.theta, c.s.u, c.s.mref, c.ring.lbar,
                                      c.ring.kbar, c.ring.mbar, c.S, c.ea)
    parts = {"stretch": es, "bend": eb, "twist": et}
    assert parts[term] > 0.1
    assert all(v == 0.0 for k, v in parts.items() if k != term)
    assert np.isclose(parts[term], c.twin(c.s.q), rtol=1e-12, atol=0)


@pytest.mark.parametrize("ring_key", list(RINGS))
@pytest.mark.parametrize("term", ["stretch", "bend", "twist", "total"])
def test_gradient_by_finite_differences(build, ring_key, term):
    c = Case(build, ring_key, term)
    _, g, _, _ = c.kernel(False)
    q = c.s.q
    rel = 10.0 ** -np.arange(1, 8)
    hs = rel * c.ring.lbar.min()  # steps relative to the shortest edge
    errs = np.array([np.abs(fd_gradient(c.twin, q, h) - g).max() for h in hs]) / np.abs(g).max()
    trunc = rel >= 1e-4  # truncation-dominated: error ~ h^2
    assert 1.8 < slope(hs[trunc], errs[trunc]) < 2.2, errs
    assert errs[0] < 1e-2, errs
    assert errs.min() < 1e-9, errs  # no error floor above round-off


HESS_CASES = [("rigid-90-45", t) for t in ("stretch", "bend", "twist", "total")] + [
    ("rounded", "total")]


@pytest.mark.parametrize("ring_key,term", HESS_CASES)
def test_hessian_by_finite_differences(build, ring_key, term):
    """Kernel Hessian (assembled by ``RodModel.csr``) against second differences of the twin's
    energy, over every dof pair a vertex stencil couples; zero outside that band."""
    c = Case(build, ring_key, term)
    _, _, hv, hs_ = c.kernel(True)
    H = c.model.csr(hv, hs_).toarray()
    assert np.abs(H - H.T).max() <= 1e-12 * np.abs(H).max()
    q = c.s.q
    nd = q.size
    pairs = band_pairs(nd)
    mask = np.zeros((nd, nd), bool)
    for a, b in pairs:
        mask[a, b] = mask[b, a] = True
    assert np.all(H[~mask] == 0.0)
    # the closing vertex's and the joints' stencils, checked on their own as well as overall
    stencil = lambda i: (4 * (i - 1) + np.arange(11)) % nd  # noqa: E731
    blocks = [np.ix_(stencil(i), stencil(i)) for i in np.r_[0, c.ring.joints]]
    hsteps = np.array([1e-1, 1e-2, 1e-3]) * c.ring.lbar.min()
    errs, block_errs = [], []
    for h in hsteps:
        D = np.abs(fd_hessian(c.twin, q, h, pairs) - H)
        errs.append(D[mask].max() / np.abs(H).max())
        block_errs.append(max(D[b].max() for b in blocks) / np.abs(H).max())
    errs, block_errs = np.array(errs), np.array(block_errs)
    assert 1.8 < slope(hsteps, errs) < 2.2, errs
    assert 1.8 < slope(hsteps, block_errs) < 2.2, block_errs
    assert errs[-1] < 1e-5, errs


def test_frames_are_time_parallel(build):
    """At its own configuration the twin's transported frames are the state's frames, and a
    moved state's frames are those the twin transports from the source."""
    c = Case(build, "rigid-90-45")
    s = c.s
    t, le, u, mref = R.frames(s.x, s.u, s.t, s.mref)
    assert np.allclose(u, s.u, atol=1e-14) and np.allclose(mref, s.mref, atol=1e-13)
    rng = np.random.default_rng(0)
    dq = 1e-2 * rng.standard_normal(s.q.size)
    s2 = s.moved(dq)
    t2, _, u2, mref2 = R.frames(s2.x, s.u, s.t, s.mref)
    assert np.allclose(u2, s2.u, atol=1e-13) and np.allclose(mref2, s2.mref, atol=1e-13)


def test_retraction_kernel_matches_its_numpy_twin_and_keeps_lengths():
    """der.kernels.rod.retract_positions against reference.retract_positions, and edge lengths
    kept to third order in the step (the straight step changes them at second order)."""
    from der.kernels import reference as R
    from der.kernels import rod as K

    rng = np.random.default_rng(3)
    n = 40
    s = np.linspace(0, 2 * np.pi, n, endpoint=False)
    x = np.c_[np.cos(s), np.sin(s), 0.2 * np.sin(3 * s)]
    le0 = np.linalg.norm(np.roll(x, -1, 0) - x, axis=1)
    theta = rng.standard_normal(n)
    e0 = np.roll(x, -1, 0) - x
    u = np.cross(e0, [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u, axis=1)[:, None]
    errs = []
    for h in (1e-2, 5e-3, 2.5e-3):
        dx = h * rng.standard_normal((n, 3))
        dth = h * rng.standard_normal(n)
        # keep the lengths to first order: remove each edge's stretch from the increment
        a, d1 = K.retract_positions(x, dx, dth, theta, u)
        ar, d1r = R.retract_positions(x, dx, dth, theta, u)
        assert np.abs(a - ar).max() < 1e-13 and np.abs(d1 - d1r).max() < 1e-13
        le = np.linalg.norm(np.roll(a, -1, 0) - a, axis=1)
        e = np.roll(x, -1, 0) - x
        stretch = np.einsum("ij,ij->i", np.roll(dx, -1, 0) - dx, e / le0[:, None])
        errs.append(np.abs(le - le0 - stretch).max())
    slope = np.polyfit(np.log([1e-2, 5e-3, 2.5e-3]), np.log(errs), 1)[0]
    assert slope > 2.5, (errs, slope)


def test_retraction_moves_a_rigid_motion_rigidly():
    """``RodState.retracted`` of a rigid rotation (dx = w x (x - c), dtheta_j = w . t_j) changes
    no strain at any angle (the positions are the rotation's, node 0 moved by its dx), on a
    rounded-corner ring (short stiff corner edges) and with rigid
    joints: the energy stays the same to round-off (it rose by 0.8 G J / L at 0.35 rad on the
    rounded square when the twist increment was added after transporting the frame)."""
    from pathlib import Path

    from scipy.spatial.transform import Rotation

    import der
    from der.solvers.multilevel import relax_scene

    for sets in ({}, {"ring.corners": "rounded", "ring.corner_radius": 0.002,
                      "mesh.nodes_per_corner": 2}):
        sc = der.load_scene(Path(__file__).resolve().parents[1] / "scenes" / "square-I.toml")
        sc = sc.with_values({"mesh.nodes_per_edge": 12, **sets}, check_mesh=False)
        _, model, r = relax_scene(sc)
        s = r.state
        _, _, t, _ = s.directors()
        c = s.x.mean(0)
        for axis in np.eye(3):
            w = 0.35 * axis
            dq = np.column_stack([np.cross(w, s.x - c), t @ w]).ravel()
            s2 = s.retracted(dq)
            assert abs(model.energy(s2) - r.energy) < 1e-12 * abs(r.energy)
            rot = Rotation.from_rotvec(w).as_matrix()  # the rotation, node 0 moved by dx_0
            assert np.abs((s2.x - s2.x[0]) - (s.x - s.x[0]) @ rot.T).max() < 1e-12


@pytest.mark.parametrize("ring_key", list(RINGS))
def test_retract_state_matches_its_numpy_twin(build, ring_key):
    from der.kernels import reference as Rf

    rng = np.random.default_rng(5)
    _, ring, _ = build(*RINGS[ring_key])
    s = flat_state(ring).moved(1e-2 * rng.standard_normal(4 * ring.n_nodes))
    d = 1e-2 * rng.standard_normal((ring.n_nodes, 4))
    args = (s.x, np.ascontiguousarray(d[:, :3]), np.ascontiguousarray(d[:, 3]), s.theta, s.u,
            s.t, s.mref)
    for a, b in zip(K.retract_state(*args), Rf.retract_state(*args)):
        assert np.abs(a - b).max() < 1e-12


def test_rigid_basis_kernel_matches_its_numpy_twin(build):
    """der.kernels.rod.rigid_basis against reference.rigid_basis (the same orthonormal basis,
    column by column) at a perturbed state of each test ring, and orthonormal."""
    for key in RINGS:
        s = Case(build, key).s
        Q = K.rigid_basis(s.x, s.t)
        Qr = R.rigid_basis(s.x, s.t)
        assert np.abs(Q - Qr).max() < 1e-13
        assert np.abs(Q.T @ Q - np.eye(6)).max() < 1e-13
