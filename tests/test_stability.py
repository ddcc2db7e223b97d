"""Stability: index of flat and relaxed rings, rigid-mode removal, and Michell's twisted ring."""
import math
import types

import numpy as np
import pytest
from scipy.optimize import brentq

from der.analysis.stability import stability
from der.model.rest import RestState
from der.model.rod import RodModel, RodState
from der.solvers.multilevel import relax_scene
from der.solvers.newton import relax
from der.solvers.start import flat_state


def test_flat_out_of_plane_ring_is_not_reported_stable(build):
    _, ring, model = build("square-I", "mesh.nodes_per_edge=25")
    st = stability(model, flat_state(ring), 4)
    assert not st.stable


@pytest.mark.parametrize("k0,unstable", [(0.4, False), (0.5, True)])
def test_flat_in_plane_ring_snaps_at_half_not_at_0_4(build, k0, unstable):
    """docs/model.md §1 (paper Fig. 1c, h/t = 4): the planar equilibrium of the in-plane curved
    square is stable at kappa_0 L/2pi = 0.4 and unstable at 0.5. Measured (50 nodes per edge):
    lowest physical eigenvalue +1.1e-3 at 0.4 (barely stable: the threshold is just above 0.4) and
    -0.048 at 0.5. The planar equilibrium is found by Newton from the exact flat ring without
    saddle escapes (the symmetric subspace)."""
    _, ring, model = build("square-inplane", f"curvature.in_plane={k0}", "mesh.nodes_per_edge=50")
    r = relax(model, flat_state(ring), escape_saddles=False)
    assert r.converged, r.message
    assert np.abs(r.state.x[:, 2]).max() < 1e-12  # still planar
    st = stability(model, r.state, 4)
    assert st.index == (1 if unstable else 0)
    assert (st.eigenvalues[0] < 0) == unstable
    if unstable:  # leaving along the unstable mode, the relaxation snaps to a stable state
        rs = relax(model, r.state)
        assert rs.converged and rs.escapes >= 1 and rs.energy < 0.5 * r.energy
        assert stability(model, rs.state, 2).stable


def test_planar_relaxation_converges_at_coarse_mesh(build):
    _, ring, model = build("square-inplane", "curvature.in_plane=0.4", "mesh.nodes_per_edge=25")
    r = relax(model, flat_state(ring), escape_saddles=False)
    assert r.converged, r.message


def test_stable_state_has_index_zero_and_six_rigid_modes(build):
    scene, ring, model = build("square-I", "mesh.nodes_per_edge=25")
    _, _, r = relax_scene(scene, ring, model)
    st = stability(model, r.state, 8)
    assert st.stable and st.index == 0 and not st.index_is_lower_bound
    assert len(st.rigid_eigenvalues) == 6
    assert np.abs(st.rigid_eigenvalues).max() < 1e-6 * st.eigenvalues[0]
    assert st.rigid_coupling < 1e-6 * st.eigenvalues[0]
    assert np.all(st.eigenvalues > 0) and np.all(np.diff(st.eigenvalues) >= 0)


def test_eigenvalues_are_those_of_the_hessian_off_the_rigid_modes(build):
    """The shift-invert iteration on the complement of the rigid modes gives the lowest
    eigenvalues of the Hessian restricted to that complement (dense reference), at an unstable
    equilibrium (the planar in-plane square at 0.5, index 1), with or without a shift hint, and
    with a shift hint far off. Measured: they agree to 4.3e-9; the dense reference itself is only
    good to about eps max|H| = 1.6e-8 (the stretching entries are 7e7)."""
    _, ring, model = build("square-inplane", "curvature.in_plane=0.5", "mesh.nodes_per_edge=25")
    r = relax(model, flat_state(ring), escape_saddles=False)
    assert r.converged, r.message
    _, _, hv, hs = model.local_hessians(r.state)
    H = model.csr(hv, hs).toarray()
    Q = model.rigid_modes(r.state)
    Z = np.linalg.svd(np.eye(H.shape[0]) - Q @ Q.T)[0][:, :H.shape[0] - 6]
    ref = np.linalg.eigvalsh(Z.T @ H @ Z)[:4]
    assert ref[0] < -1e-2 < 0 < ref[1]
    for hint in (None, ref[0], 0.2 * ref[0], 10 * ref[0]):
        st = stability(model, r.state, 4, shift_hint=hint)
        assert st.index == 1 and not st.stable
        assert np.abs(st.eigenvalues - ref).max() < 1e-7, (hint, st.eigenvalues - ref)
    assert np.abs(st.rigid_eigenvalues).max() < 1e-6 and st.rigid_coupling < 1e-6


def test_warm_started_eigensolver_agrees_with_the_cold_one_along_a_path(build):
    """ARPACK started from the previous point's modes (the path's stability function) returns
    the eigenvalues of a cold start, to 1e-8, at every point of square-I's path 0 -> 0.6 (its
    first branch point, ~0.22, on the way: an eigenvalue through zero), with the same index;
    at the last point (0.6) both copies of the symmetric square's degenerate pair (0.3379) are
    found, as a dense eigensolver finds them; and a start from modes of the wrong size, or of
    zeros, falls back to the fixed start. Measured (25 nodes per edge): they agree to ~1e-14,
    and with the dense reference to 5e-9 (its own round-off, eps max|H|). (A single-vector
    Krylov method sees one copy of an exactly double eigenvalue until round-off brings in the
    other: ARPACK at a residual tolerance of 1e-6 in a space of 12 vectors stops before that
    and returns the next eigenvalue in its place, so square-I's index at 1.11 came out 3
    instead of 4.)"""
    from der.solvers.continuation import Continuation, Problem, StepControl
    from der.solvers.paths import _stability_fn

    _, ring, model = build("square-I", "mesh.nodes_per_edge=25")
    cont = Continuation(Problem.curvature(model, "curvature.out_of_plane", (0.0, 0.0)),
                        stability=_stability_fn(4))
    res = cont.run(flat_state(ring), 0.0, 0.6, StepControl(ds=0.01, ds_max=0.05), detect=False)
    assert res.completed, res.message
    pts = [p for p in res.points if p.lam > 0.05]
    assert len(pts) > 10 and {p.index for p in pts} >= {0, 1}
    worst = 0.0
    for p in pts:
        cold = stability(cont.p.model_at(p.lam), p.state, 4, equilibrium_known=True)
        assert cold.index == p.index
        worst = max(worst, float(np.abs(cold.eigenvalues - p.eigs).max()))
    assert worst < 1e-8, worst
    p, m = pts[-1], cont.p.model_at(pts[-1].lam)
    _, _, hv, hs = m.local_hessians(p.state)
    H = m.csr(hv, hs).toarray()
    Q = m.rigid_modes(p.state)
    Z = np.linalg.svd(np.eye(H.shape[0]) - Q @ Q.T)[0][:, :H.shape[0] - 6]
    ref = np.linalg.eigvalsh(Z.T @ H @ Z)[:5]
    assert ref[3] - ref[2] < 1e-8 * ref[2] and ref[4] - ref[3] > 0.1, ref  # a double pair
    assert np.abs(p.eigs - ref[:4]).max() < 1e-7, (p.eigs, ref)
    cold = stability(m, p.state, 4, equilibrium_known=True)
    for bad in (np.ones((7, 3)), np.zeros((4 * ring.n_nodes, 2))):
        st = stability(m, p.state, 4, equilibrium_known=True, start_modes=bad)
        assert np.abs(st.eigenvalues - cold.eigenvalues).max() < 1e-8


# ------------------------------------------------------------------ Michell's twisted ring

BC = 1.3  # B / C = 1 + nu for a circular section, nu = 0.3
TW_CRIT = 2 * math.pi * math.sqrt(3) * BC  # |Tw| < 2 pi sqrt(3) B / C (Michell 1889)


def twisted_ring(N, Tw, B=1.0, ea=1e5):
    """A naturally straight isotropic rod of length 1 closed into a circle, carrying total twist
    Tw: the rest twist per vertex is Tw / N, the state untwisted (equivalent)."""
    C = B / BC
    R = 1 / (2 * math.pi)
    ph = 2 * math.pi * np.arange(N) / N
    x = R * np.column_stack([np.cos(ph), np.sin(ph), np.zeros(N)])
    lbar = np.full(N, 2 * R * math.sin(math.pi / N))  # chords: no stretch
    rest = RestState(kbar=np.zeros((N, 2)), mbar=np.full(N, Tw / N),
                     S=np.repeat(np.diag([B, B, C])[None], N, 0) / lbar[:, None, None])
    ring = types.SimpleNamespace(n_nodes=N, lbar=lbar, vlen=lbar.copy(), rest=rest,
                                 ea=np.full(N, ea))
    model = RodModel(ring)
    return model, RodState.from_positions(x, np.tile([0.0, 0.0, 1.0], (N, 1)))


def zero_modes(model, s):
    """The six rigid motions and, for an isotropic rod, the uniform spin of all theta."""
    spin = np.zeros(4 * model.n)
    spin[3::4] = 1.0
    return np.linalg.qr(np.column_stack([model.rigid_modes(s), spin]))[0]


def lowest_physical(N, Tw):
    model, s = twisted_ring(N, Tw)
    _, _, hv, hs = model.local_hessians(s)
    H = model.csr(hv, hs).toarray()
    Q = zero_modes(model, s)
    Z = np.linalg.svd(np.eye(4 * N) - Q @ Q.T)[0][:, :4 * N - 7]  # complement of the 7
    return np.linalg.eigvalsh(Z.T @ H @ Z)[0]


def critical_twist(N):
    return brentq(lambda tw: lowest_physical(N, tw), 0.7 * TW_CRIT, 1.3 * TW_CRIT, xtol=1e-5)


def test_twisted_ring_is_an_equilibrium_with_seven_zero_modes():
    model, s = twisted_ring(40, 0.9 * TW_CRIT)
    _, g = model.energy_grad(s)
    assert np.abs(g).max() < 1e-8
    _, _, hv, hs = model.local_hessians(s)
    H = model.csr(hv, hs).toarray()
    Q = zero_modes(model, s)
    assert np.abs(Q.T @ H @ Q).max() < 1e-8


@pytest.mark.parametrize("Ns", [(20, 40), pytest.param((20, 40, 80), marks=pytest.mark.slow)])
def test_michell_threshold(Ns):
    """The discrete critical twist converges to 2 pi sqrt(3) B / C at second order in 1/N
    (measured ratios 1.0810, 1.0195, 1.0047 at N = 20, 40, 80)."""
    crit = np.array([critical_twist(N) for N in Ns])
    err = np.abs(crit / TW_CRIT - 1)
    assert err[Ns.index(40)] < 0.03
    order = -np.polyfit(np.log(Ns), np.log(err), 1)[0]
    assert 1.8 < order < 2.2, (crit / TW_CRIT, order)


@pytest.mark.parametrize("f,index", [(0.95, 0), (1.05, 2)])
def test_der_stability_sees_michell(f, index):
    """der's own stability (six rigid modes removed) on the twisted ring: the spin mode stays at
    zero, not counted; above the threshold a degenerate pair of modes goes unstable."""
    model, s = twisted_ring(40, f * TW_CRIT)
    assert critical_twist(40) < 1.05 * TW_CRIT
    st = stability(model, s, 4)
    assert st.index == index
