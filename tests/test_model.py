"""RodModel: invariances of the energy, the Hessian's assemblies, rest shapes of the built ring."""
import dataclasses

import numpy as np
import pytest

from der.model.rest import RestState
from der.model.rod import RodModel, RodState
from der.solvers.start import flat_state

SCENES = {
    "rigid-90-45": ("square-slots-90-45", "mesh.nodes_per_edge=6"),
    "rounded": ("square-I-reference", "mesh.nodes_per_edge=6", "mesh.nodes_per_corner=3"),
}


def perturbed(ring, seed=1):
    rng = np.random.default_rng(seed)
    dq = np.zeros((ring.n_nodes, 4))
    dq[:, :3] = 0.1 * ring.vlen[:, None] * rng.standard_normal((ring.n_nodes, 3))
    dq[:, 3] = 0.3 * rng.standard_normal(ring.n_nodes)
    return flat_state(ring).moved(dq.ravel())


def random_rotation(seed):
    Q, R = np.linalg.qr(np.random.default_rng(seed).standard_normal((3, 3)))
    Q = Q * np.sign(np.diag(R))
    return Q if np.linalg.det(Q) > 0 else -Q


def dense(model, s):
    _, _, hv, hs = model.local_hessians(s)
    return model.csr(hv, hs).toarray()


@pytest.mark.parametrize("key", list(SCENES))
def test_rigid_motion_invariance(build, key):
    _, ring, model = build(*SCENES[key])
    s = perturbed(ring)
    E, g = model.energy_grad(s)
    H = dense(model, s)
    for seed in range(3):
        Rm = random_rotation(seed)
        c = np.random.default_rng(seed).standard_normal(3)
        s2 = RodState(s.x @ Rm.T + c, s.theta.copy(), s.u @ Rm.T, s.t @ Rm.T, s.mref.copy())
        E2, g2 = model.energy_grad(s2)
        assert abs(E2 - E) <= 1e-12 * abs(E)
        assert np.isclose(np.linalg.norm(g2), np.linalg.norm(g), rtol=1e-10)
        G, G2 = g.reshape(-1, 4), g2.reshape(-1, 4)
        scale = np.abs(g).max()
        assert np.allclose(G2[:, :3], G[:, :3] @ Rm.T, atol=1e-10 * scale, rtol=0)
        assert np.allclose(G2[:, 3], G[:, 3], atol=1e-10 * scale, rtol=0)
        # the Hessian transforms as a bilinear form: block-diag(R, 1) H block-diag(R, 1)^T
        P = np.kron(np.eye(ring.n_nodes), np.block([[Rm, np.zeros((3, 1))],
                                                    [np.zeros((1, 3)), np.ones((1, 1))]]))
        assert np.allclose(dense(model, s2), P @ H @ P.T, atol=1e-9 * np.abs(H).max(), rtol=0)


def rolled_ring(ring, k):
    roll = lambda a: np.roll(a, k, axis=0)  # noqa: E731
    geo = dataclasses.replace(ring.geometry, lbar=roll(ring.lbar), vlen=roll(ring.vlen))
    rest = RestState(roll(ring.kbar), roll(ring.mbar), roll(ring.S))
    return dataclasses.replace(ring, geometry=geo, rest=rest, ea=roll(ring.ea), x0=roll(ring.x0),
                               d1_0=roll(ring.d1_0))


@pytest.mark.parametrize("key", list(SCENES))
@pytest.mark.parametrize("k", [1, 5, -7])
def test_start_node_shift_invariance(build, key, k):
    """Rolling every per-node / per-edge array (state and rest) by k changes nothing but the
    numbering: the closing vertex is like any other."""
    _, ring, model = build(*SCENES[key])
    s = perturbed(ring)
    E, g = model.energy_grad(s)
    model2 = RodModel(rolled_ring(ring, k))
    roll = lambda a: np.ascontiguousarray(np.roll(a, k, axis=0))  # noqa: E731
    s2 = RodState(roll(s.x), roll(s.theta), roll(s.u), roll(s.t), roll(s.mref))
    E2, g2 = model2.energy_grad(s2)
    assert abs(E2 - E) <= 1e-12 * abs(E)
    assert np.allclose(g2.reshape(-1, 4), np.roll(g.reshape(-1, 4), k, axis=0),
                       atol=1e-10 * np.abs(g).max(), rtol=0)
    assert np.isclose(np.linalg.norm(g2), np.linalg.norm(g), rtol=1e-12)
    nd = 4 * ring.n_nodes
    perm = np.roll(np.arange(nd), 4 * k)  # new dof a is old dof perm[a]
    H, H2 = dense(model, s), dense(model2, s2)
    assert np.allclose(H2, H[np.ix_(perm, perm)], atol=1e-10 * np.abs(H).max(), rtol=0)
    # the rebuilt flat state of the rolled ring is the rolled flat state
    f1, f2 = flat_state(ring), flat_state(model2.ring)
    assert np.isclose(model2.energy(f2), model.energy(f1), rtol=1e-12)


@pytest.mark.parametrize("key", list(SCENES))
def test_banded_equals_csr(build, key):
    _, ring, model = build(*SCENES[key])
    s = perturbed(ring)
    _, _, hv, hs = model.local_hessians(s)
    H = model.csr(hv, hs).toarray()
    ab = model.banded(hv, hs)
    bw, nd = model.bw, 4 * ring.n_nodes
    P = np.zeros((nd, nd))  # the permuted matrix from upper banded storage
    for c in range(nd):
        for r in range(max(0, c - bw), c + 1):
            P[r, c] = P[c, r] = ab[bw + r - c, c]
    assert np.array_equal(P[np.ix_(model.pos, model.pos)], H) or np.allclose(
        P[np.ix_(model.pos, model.pos)], H, atol=1e-13 * np.abs(H).max(), rtol=0)
    assert bw <= 24  # the folded order keeps the loop's wrap-around in a narrow band


@pytest.mark.parametrize("key", list(SCENES))
def test_banded_quadratic_form_equals_the_product(build, key):
    """BandLayout.quad (the kernel der.kernels.banded.quad) is p . H p of the CSR Hessian."""
    _, ring, model = build(*SCENES[key])
    s = perturbed(ring)
    _, _, hv, hs = model.local_hessians(s)
    H = model.csr(hv, hs)
    p = np.random.default_rng(1).standard_normal(4 * ring.n_nodes)
    ref = p @ (H @ p)
    assert model.layout.quad(model.banded(hv, hs), p) == pytest.approx(ref, rel=1e-12,
                                                                        abs=1e-12 * abs(H).sum())

@pytest.mark.parametrize("key", list(SCENES))
def test_pin_gauge_adds_the_gauge_springs(build, key):
    """pin_gauge (its kernel) adds k = max |H_ii| on node 0's and edge 0's dofs and
    k (I - t0 t0^T) on node 1's position, in the dense matrix of the natural dof order."""
    from der.model.assembly import pin_gauge

    _, ring, model = build(*SCENES[key])
    s = perturbed(ring)
    _, _, hv, hs = model.local_hessians(s)
    H = model.csr(hv, hs).toarray()
    ab = model.banded(hv, hs)
    pin_gauge(model.layout, s.t[0], ab)
    bw, nd = model.bw, 4 * ring.n_nodes
    P = np.zeros((nd, nd))
    for c in range(nd):
        for r in range(max(0, c - bw), c + 1):
            P[r, c] = P[c, r] = ab[bw + r - c, c]
    k = np.abs(np.diag(H)).max()
    H[range(4), range(4)] += k
    H[4:7, 4:7] += k * (np.eye(3) - np.outer(s.t[0], s.t[0]))
    assert np.allclose(P[np.ix_(model.pos, model.pos)], H, atol=1e-13 * k, rtol=0)


@pytest.mark.parametrize("name", ["square-I", "square-slots-90-45", "hexagon-I"])
def test_flat_ring_without_curvature_is_stress_free(build, name):
    """With no natural curvature and equal slots, the assembled flat ring is the rest shape:
    zero energy and gradient (joints are exact concentrated rotations). With unequal slots the
    edges are twisted in the assembly and the energy is positive."""
    _, ring, model = build(name, "curvature.out_of_plane=0.0", "mesh.nodes_per_edge=8")
    E, g = model.energy_grad(flat_state(ring))
    if "slots" in name:
        assert E > 1e-3
    else:
        # positions are exact to round-off only: stretch forces of EA eps
        assert abs(E) < 1e-20 and np.abs(g).max() < 1e3 * np.finfo(float).eps * ring.ea.max()


@pytest.mark.parametrize("key", list(SCENES))
def test_rigid_modes_are_null_directions_at_any_state(build, key):
    """The six infinitesimal rigid motions are orthonormal and, to first order, do not change
    the energy: g . B = 0 even away from equilibrium."""
    _, ring, model = build(*SCENES[key])
    s = perturbed(ring)
    B = model.rigid_modes(s)
    assert np.allclose(B.T @ B, np.eye(6), atol=1e-12)
    _, g = model.energy_grad(s)
    assert np.abs(B.T @ g).max() < 1e-8 * np.abs(g).max()


@pytest.mark.parametrize("name", ["square-I", "square-slots-90-45", "square-I-reference",
                                  "hexagon-II"])
def test_rest_state_kernel_matches_its_numpy_twin(name):
    """The numba rest state (curvature, twist, stiffness) equals the numpy twin (the joints'
    stiffness to the round-off of its central-difference Jacobian, h = 1e-6)."""
    from conftest import SCENES as SCENE_DIR
    from der.model.ring import build_ring
    from der.scene import load_scene

    ring = build_ring(load_scene(SCENE_DIR / f"{name}.toml", ["mesh.nodes_per_edge=12"],
                                 check_mesh=False))  # a kernel test on purpose coarse
    for kn, k0 in ((0.0, 0.0), (0.7, 0.1), (1.9, -0.3)):
        a = dataclasses.astuple(ring.geometry.rest(kn, k0))
        b = dataclasses.astuple(ring.geometry.rest_numpy(kn, k0))
        np.testing.assert_allclose(a[0], b[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(a[1], b[1], rtol=0, atol=1e-12)
        np.testing.assert_allclose(a[2], b[2], rtol=1e-8, atol=1e-8 * np.abs(b[2]).max())


def test_rod_model_is_a_value(build):
    """Nothing can be assigned into a RodModel; its variants are new models sharing the ring's
    stencils, and leave the original as it was."""
    _, ring, model = build(*SCENES["rigid-90-45"])
    for name in ("kbar", "S", "ea", "contact", "lbar", "rest", "anything"):
        with pytest.raises(AttributeError, match="RodModel is a value"):
            setattr(model, name, None)
    s = perturbed(ring)
    E0 = model.energy(s)
    soft = model.with_ea_scale(1e-3)
    rest = ring.geometry.rest(0.3, 0.0)
    curved = model.with_rest(rest)
    assert soft.stencils is model.stencils and curved.stencils is model.stencils
    assert np.array_equal(soft.ea, 1e-3 * model.ea) and curved.rest is rest
    assert soft.energy(s) != E0 and curved.energy(s) != E0
    assert model.energy(s) == E0 and model.ea is ring.ea and model.rest is ring.rest


def test_a_path_leaves_the_model_it_was_given_unchanged(build):
    """Continuation works on the parameter's models: the model passed in keeps its rest state."""
    from der.solvers.paths import trace_parameter_path

    scene, ring, model = build("square-I", "mesh.nodes_per_edge=12")
    kbar = model.kbar.copy()
    res = trace_parameter_path(scene, ring, model, "curvature.out_of_plane", 0.0, 0.3,
                               stability=False, switch=False, check_resolution=False)
    assert res[0].completed and res[0].points[-1].lam == 0.3
    assert np.array_equal(model.kbar, kbar) and model.rest is ring.rest


@pytest.mark.parametrize("key", list(SCENES))
def test_terms_and_strains_add_up_to_the_energy(build, key):
    """``terms`` selects strains in the quadratic law; with every term it is the total. The
    strains and moments give the vertex energy r . S r / 2 and the stretching energy."""
    _, ring, model = build(*SCENES[key])
    s = perturbed(ring)
    E = model.energy(s)
    assert model.energy(s, terms=("stretch", "bend", "twist", "contact")) == E
    parts = [model.energy(s, terms=(t,)) for t in ("stretch", "bend", "twist")]
    assert all(p > 0 for p in parts)
    st = model.strains(s)
    r = np.column_stack([st.kappa - model.kbar, st.twist - model.mbar])
    vertex = 0.5 * np.einsum("ia,ia->", r, model.moments(s))
    stretch = 0.5 * np.sum(model.ea * model.lbar * st.stretch ** 2)
    assert np.isclose(vertex + stretch, E, rtol=1e-12, atol=0)
    assert np.isclose(stretch, parts[0], rtol=1e-12, atol=0)
    # bending plus twisting is the vertex energy less the bend-twist coupling of the joints
    coupling = np.einsum("ia,iab,ib->", r[:, :2], model.S[:, :2, 2:], r[:, 2:])
    assert np.isclose(parts[1] + parts[2] + coupling, vertex, rtol=1e-12, atol=0)
    with pytest.raises(ValueError, match="terms: unknown"):
        model.energy(s, terms=("bending",))
