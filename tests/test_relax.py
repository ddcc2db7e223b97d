"""Static relaxation: exact zero-energy shapes, the paper's type-I square against the reference,
mesh convergence at second order, Newton's rate, and non-convergence reported as a result."""
import json
import math

import numpy as np
import pytest

from der import cli
from der.analysis.stability import stability
from der.model.rod import RodState
from der.solvers.multilevel import relax_scene
from der.solvers.newton import relax
from der.solvers.start import flat_state, perturbation

from conftest import SCENES

R_CIRCLE = 1 / (2 * math.pi)  # L / (2 pi) in units of L
# der/data/README.md: type-I square, L/r = 100, the authors' alpha and beta,
# kappa_n L/2pi = 0.5
U_PATH2_STABLE = (5.29163, 5.09355)  # one pair of opposite edges 0.1 % longer (path 2)
U_PERFECT = 5.29543                  # all edges equal, the higher of the two stable states
MESHES = [(25, 4), (50, 8), (100, 16)]
PERFECT = "ring.edge_length_factors=[1.0, 1.0, 1.0, 1.0]"


def relaxed(build, name, *overrides):
    scene, ring, model = build(name, *overrides)
    _, _, r = relax_scene(scene, ring, model)
    assert r.converged, r.message
    return ring, model, r


def side_nodes(ring, k):
    """Nodes at the start of every discrete edge of side k (sharp joints)."""
    return np.nonzero(ring.edge_label == k)[0]


def plane_normal(p):
    return np.linalg.svd(p - p.mean(0))[2][2]


def test_type_I_at_one_is_two_orthogonal_circles(build):
    ring, model, r = relaxed(build, "square-I", "curvature.out_of_plane=1.0",
                             "mesh.nodes_per_edge=25")
    assert r.energy < 1e-3 * model.energy(flat_state(ring))
    x = r.state.x
    normals = []
    for pair in ((0, 2), (1, 3)):  # each circle traced by two opposite edges
        idx = np.r_[side_nodes(ring, pair[0]), side_nodes(ring, pair[1])]
        c = x[idx].mean(0)
        d = np.linalg.norm(x[idx] - c, axis=1)
        assert np.all(np.abs(d / R_CIRCLE - 1) < 0.01), d / R_CIRCLE
        normals.append(plane_normal(x[idx]))
    assert abs(normals[0] @ normals[1]) < 0.01  # orthogonal planes


def test_type_II_at_one_is_a_figure_eight(build):
    ring, model, r = relaxed(build, "square-II", "curvature.out_of_plane=1.0",
                             "mesh.nodes_per_edge=25")
    assert r.energy < 1e-10 * model.energy(flat_state(ring))  # exactly stress-free
    x = r.state.x
    centres = []
    for pair in ((0, 2), (1, 3)):
        idx = np.r_[side_nodes(ring, pair[0]), side_nodes(ring, pair[1])]
        c = x[idx].mean(0)
        d = np.linalg.norm(x[idx] - c, axis=1)
        assert np.all(np.abs(d / R_CIRCLE - 1) < 0.01), d / R_CIRCLE
        centres.append(c)
    # two circles of radius L/2pi, tangent: centres 2 R apart
    gap = np.linalg.norm(centres[0] - centres[1])
    assert abs(gap / (2 * R_CIRCLE) - 1) < 0.01


@pytest.fixture(scope="module")
def perfect_runs(build):
    """The perfect reference ring relaxed from the perturbed flat state at each mesh."""
    return {m: relaxed(build, "square-I-reference", f"mesh.nodes_per_edge={m[0]}",
                       f"mesh.nodes_per_corner={m[1]}", PERFECT) for m in MESHES}


def h_of(ring):
    return ring.lbar.max()  # the straight edges' discrete length / L


@pytest.mark.parametrize("mesh", MESHES, ids=[f"{a}-{b}" for a, b in MESHES])
def test_reference_square_from_flat_is_a_stable_3d_state(build, mesh):
    """With the 0.1 % imperfection the relaxation from flat ends in a stable 3D state within
    1 % of a stable state of the reference path."""
    ring, model, r = relaxed(build, "square-I-reference", f"mesh.nodes_per_edge={mesh[0]}",
                             f"mesh.nodes_per_corner={mesh[1]}")
    st = stability(model, r.state, 4)
    assert st.stable and st.index == 0
    assert np.ptp(r.state.x[:, 2]) > 0.1  # out of plane
    assert min(abs(r.energy / u - 1) for u in U_PATH2_STABLE) < 0.01, r.energy


def test_perfect_ring_converges_at_second_order(perfect_runs):
    """Perfect ring against the reference U L/GJ = 5.29543: error ~ h^2 and Richardson."""
    hs = np.array([h_of(perfect_runs[m][0]) for m in MESHES])
    U = np.array([perfect_runs[m][2].energy for m in MESHES])
    for m in MESHES:  # every mesh in the same state
        assert abs(perfect_runs[m][2].energy / U_PERFECT - 1) < 0.01
    err = np.abs(U - U_PERFECT)
    order = np.polyfit(np.log(hs), np.log(err), 1)[0]
    assert 1.85 < order < 2.15, (U, order)
    richardson = U[-1] + (U[-1] - U[-2]) / ((hs[-2] / hs[-1]) ** 2 - 1)
    assert abs(richardson / U_PERFECT - 1) < 2e-5, richardson


def quarter_turn(s, k):
    roll = lambda a: np.ascontiguousarray(np.roll(a, k, axis=0))  # noqa: E731
    return RodState(roll(s.x), roll(s.theta), roll(s.u), roll(s.t), roll(s.mref))


def test_imperfection_splits_the_perfect_state_into_two(build, perfect_runs):
    """The perfect ring's state and its quarter turn are the same state; the 0.1 % imperfection
    splits them into two near-degenerate stable states. The lower one is the reference path 2
    state (5.29163), converging at second order; the other lies about 0.2 % above it. Which one
    a relaxation from flat reaches depends on the seed and the mesh."""
    lower, upper = [], []
    for m in MESHES:
        ring, model, r = perfect_runs[m]
        _, ring2, model2 = build("square-I-reference", f"mesh.nodes_per_edge={m[0]}",
                                 f"mesh.nodes_per_corner={m[1]}")
        pair = []
        for s in (r.state, quarter_turn(r.state, ring.n_nodes // 4)):
            assert np.isclose(model.energy(s), r.energy, rtol=1e-12)
            r2 = relax(model2, s, tol=1e-8, homotopy=())
            assert r2.converged and stability(model2, r2.state, 2).stable
            pair.append(r2.energy)
        lower.append(min(pair))
        upper.append(max(pair))
    lower, upper = np.array(lower), np.array(upper)
    assert np.all((upper - lower) / lower > 1e-3)
    hs = np.array([h_of(perfect_runs[m][0]) for m in MESHES])
    err = np.abs(lower - U_PATH2_STABLE[0])
    order = np.polyfit(np.log(hs), np.log(err), 1)[0]
    assert 1.8 < order < 2.2, (lower, order)


@pytest.mark.slow
def test_perfect_ring_order_with_finest_mesh(build, perfect_runs):
    meshes = MESHES + [(200, 32)]
    runs = dict(perfect_runs)
    runs[(200, 32)] = relaxed(build, "square-I-reference", "mesh.nodes_per_edge=200",
                              "mesh.nodes_per_corner=32", PERFECT, "relax.max_iter=2000")
    hs = np.array([h_of(runs[m][0]) for m in meshes])
    err = np.abs(np.array([runs[m][2].energy for m in meshes]) - U_PERFECT)
    order = np.polyfit(np.log(hs), np.log(err), 1)[0]
    assert 1.9 < order < 2.1, (err, order)


def local_run(model, r, amplitude=3e-4):
    """Newton (no homotopy) from the converged state of ``r`` pushed by a smooth displacement
    of ``amplitude`` L: a test of the local rate, free of the globalisation's path from flat."""
    return relax(model, r.state.retracted(perturbation(model.n, seed=7, amplitude=amplitude)),
                 tol=1e-8, homotopy=())


def pure_newton_contractions(r):
    """(eps_k, eps_k+1) of the relative energy error over the undamped (lam = 0) steps."""
    E = np.array([h[0] for h in r.history] + [r.energy])
    eps = np.abs(E - r.energy) / abs(r.energy)
    return [(eps[k], eps[k + 1]) for k, h in enumerate(r.history)
            if h[2] == 0.0 and 1e-12 < eps[k] < 1e-3]


@pytest.mark.parametrize("case", [("square-I", "mesh.nodes_per_edge=25"),
                                  ("square-I-reference", "mesh.nodes_per_edge=100",
                                   "mesh.nodes_per_corner=16", PERFECT),
                                  ("square-slots-90-45", "mesh.nodes_per_edge=25")])
def test_newton_is_quadratic_in_the_final_iterations(build, case):
    """History (E, gn, lam, rho): from near a minimum, every undamped step squares the relative
    energy error (eps_k+1 <= 1e3 eps_k^2; a linear rate of 1e-2 would fail once eps < 1e-5,
    and the tails reach 1e-7 to 1e-9), because the Hessian is exact; and the last step cuts the
    gradient by far, unless it reached the round-off floor. Measured (eps_k -> eps_k+1):
    square-I 2.5e-7 -> 3.8e-13, reference 7.7e-5 -> 7.4e-13 (one step), slots 5.3e-5 ->
    3.4e-9 -> 6e-15."""
    _, model, r = relaxed(build, *case)
    res = local_run(model, r)
    assert res.converged and res.energy == pytest.approx(r.energy, rel=1e-10)
    assert all(len(h) == 4 for h in res.history)
    assert len(res.history) == res.iterations
    pairs = pure_newton_contractions(res)
    # a pair that a linear rate of 1e-2 could not give: below 1e-6 the bound 1e3 eps^2 is
    # tighter than it; or a single step that cuts the error a millionfold
    assert any(e0 < 1e-6 or e1 < 1e-6 * e0 for e0, e1 in pairs), pairs
    for e0, e1 in pairs:
        assert e1 <= 1e3 * e0 ** 2 + 1e-14, pairs
    assert (res.grad_norm < 1e-2 * res.history[-1][1]
            or "round-off floor" in res.message), (res.grad_norm, res.message)


def test_non_convergence_is_a_result(build):
    scene, ring, model = build("square-I", "mesh.nodes_per_edge=12")
    r = relax(model, flat_state(ring), max_iter=2)
    assert not r.converged and r.status == "max_iter"
    assert r.iterations == 2 and "iterations" in r.message and np.isfinite(r.energy)


def test_der_run_exits_1_when_not_converged(tmp_path, capsys):
    out = tmp_path / "out"
    code = cli.main(["run", str(SCENES / "square-I.toml"), "--out", str(out),
                     "--set", "relax.max_iter=2", "--set", "mesh.nodes_per_edge=12",
                     "--set", "output.vtk=false"])
    assert code == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["converged"] is False and summary["status"] == "max_iter"
    assert summary["energy_UL_GJ"] is None and summary["last_iterate_energy_UL_GJ"] > 0
    assert "stable" not in summary  # no stability verdict on a state that is not an equilibrium
    assert (out / "last_iterate_nodes.csv").exists() and not (out / "final_nodes.csv").exists()
    assert "NOT CONVERGED" in capsys.readouterr().out


def test_coarse_levels_of_a_mesh():
    """Factors of 4 down to 12 nodes per edge; 24 to 47 nodes per edge get one level of 12."""
    from der.scene import load_scene
    from der.solvers.multilevel import coarse_levels

    base = load_scene(SCENES / "square-I.toml")
    got = {m: coarse_levels(base.with_values({"mesh.nodes_per_edge": m,
                                              "mesh.nodes_per_corner": c}, check_mesh=False))
           for m, c in ((16, 3), (23, 4), (24, 4), (30, 6), (47, 8), (48, 8), (100, 20),
                        (200, 40))}
    assert got == {16: [], 23: [], 24: [(12, 2)], 30: [(12, 2)], 47: [(12, 2)], 48: [(12, 2)],
                   100: [(25, 5)], 200: [(12, 2), (50, 10)]}


@pytest.mark.parametrize("name, npe", [("square-I", 50), ("square-I-reference", 100),
                                       ("square-slots-90-45", 48), ("hexagon-I", 48),
                                       ("octagon-I", 30), ("pentagon-I", 30)])
def test_multilevel_start_reaches_the_same_state_as_flat(build, name, npe):
    """Relaxing on 12- (and 25-) node meshes first and interpolating up ends in a stable state
    in fewer fine iterations; on these rings the state that a relaxation from the flat ring
    reaches. Measured: square-I 50: 5 fine iterations (plus ~20 at 12 nodes) against 24 from
    flat; octagon-I at 30: 2 (plus 35 at 12) against 48, pentagon-I at 30: 5 (plus 22)
    against 35. square-I-reference (imperfect): one of its two near-degenerate states (5.30383 and
    5.29317 at 100/16; both starts reach 5.29317 now, and a change of seed, mesh or of Newton's
    steps can make either reach the other)."""
    extra = ("mesh.nodes_per_corner=16",) if "reference" in name else ()
    _, model, ml = relaxed(build, name, f"mesh.nodes_per_edge={npe}", *extra)
    _, _, flat = relaxed(build, name, f"mesh.nodes_per_edge={npe}", *extra,
                         "relax.multilevel=false")
    assert len(ml.levels) >= 2 and [lv["nodes_per_edge"] for lv in ml.levels][-1] == npe
    assert all(lv["status"] == "converged" for lv in ml.levels)
    assert ml.iterations < flat.iterations
    assert stability(model, ml.state, 2).stable
    if "reference" in name:
        for u in (ml.energy, flat.energy):
            assert min(abs(u - 5.29317), abs(u - 5.30383)) < 1e-5, u
        return
    assert ml.energy == pytest.approx(flat.energy, rel=1e-9)
    # the same state or a symmetry image of it (the perfect square's quarter turns): the same
    # multiset of vertex energies
    ev_ml, ev_flat = model.energy_parts(ml.state)[3], model.energy_parts(flat.state)[3]
    assert np.allclose(np.sort(ev_ml), np.sort(ev_flat), rtol=1e-5, atol=1e-10)


def test_prolongation_keeps_rest_lengths_and_the_shape(build):
    """A relaxed 12-node square-I interpolated onto 48 nodes: rest edge lengths exactly, nodes
    within 1 % of L of the 48-node equilibrium, energy within 2 x of it (measured: 0.0024 L,
    7.23 against 5.287), and Newton from there converges in few iterations (5)."""
    from der.solvers.start import prolong

    _, ring_c, model_c = build("square-I", "mesh.nodes_per_edge=12")
    rc = relax(model_c, flat_state(ring_c).moved(perturbation(ring_c.n_nodes)), tol=1e-8)
    _, ring, model = build("square-I", "mesh.nodes_per_edge=48")
    s = prolong(ring_c, rc.state, ring)
    le = np.linalg.norm(np.roll(s.x, -1, axis=0) - s.x, axis=1)
    assert np.abs(le / ring.lbar - 1).max() < 1e-10
    assert np.abs(s.x[::4] - rc.state.x).max() < 5e-3  # measured 0.0020
    r = relax(model, s, tol=1e-8, homotopy=())
    assert r.converged and r.iterations <= 8, (r.iterations, r.message)
    assert np.abs(s.x - r.state.x).max() < 0.01
    assert model.energy(s) < 2 * r.energy


ROUNDED = ('ring.corners="rounded"', "ring.corner_radius=0.002")


def test_rounded_prolongation_from_rigid_joints(build):
    """The rigid-joint square-I at 12 nodes per edge, relaxed, carried onto the rounded square
    at 50/8 (start.prolong_rounded): rest edge lengths exactly, every corner arc near its flat
    shape (its vertices' in-plane curvature within 2 % of rest; measured 1.2 %, the gap to the
    next straight part spread along the arc), energy within 1.25 x of the rounded
    equilibrium (measured 6.34 against 5.318), and Newton from there reaches that equilibrium
    in few iterations (6)."""
    from der.solvers.start import prolong_rounded

    _, ring_c, model_c = build("square-I", "mesh.nodes_per_edge=12")
    rc = relax(model_c, flat_state(ring_c).moved(perturbation(ring_c.n_nodes)), tol=1e-4)
    _, ring, model = build("square-I", *ROUNDED)
    s = prolong_rounded(ring_c, rc.state, ring)
    le = np.linalg.norm(np.roll(s.x, -1, axis=0) - s.x, axis=1)
    assert np.abs(le / ring.lbar - 1).max() < 1e-10
    corner = ring.edge_label >= ring.sides
    inner = corner & np.roll(corner, 1)  # vertices between two corner edges
    k1 = model.strains(s).kappa[:, 0]
    assert np.abs(k1[inner] / ring.kbar[inner, 0] - 1).max() < 0.02
    r = relax(model, s, tol=1e-8, homotopy=())
    assert r.converged and r.iterations <= 9, (r.iterations, r.message)
    assert model.energy(s) < 1.25 * r.energy
    assert r.energy == pytest.approx(5.3176727867, rel=1e-9)


@pytest.mark.parametrize("over", [(), ("curvature.out_of_plane=1.0",)])
def test_rigid_coarse_levels_reach_the_rounded_state(build, over):
    """relax.coarse_corners = "rigid": the rounded square (50/8) relaxed on a rigid-joint coarse
    level reaches the state the rounded coarse level reaches, to round-off (energy, positions
    after alignment, index), in fewer coarse iterations (measured 14 against 26, 18 against
    63)."""
    from der.analysis.identity import shape_distance

    out = []
    for v in ("rounded", "rigid"):
        scene, ring, model = build("square-I", *ROUNDED, *over, f'relax.coarse_corners="{v}"')
        _, _, r = relax_scene(scene, ring, model)
        assert r.converged, r.message
        out.append((r, stability(model, r.state, n_eigs=2).index))
    (a, ia), (b, ib) = out
    assert b.energy == pytest.approx(a.energy, rel=1e-10, abs=1e-14)
    assert shape_distance(a.state.x, b.state.x) < 1e-9 and ia == ib == 0
    assert b.levels[0]["iterations"] < a.levels[0]["iterations"]


def test_shift_search_from_a_hint_finds_the_same_shift(build):
    """newton.factor with a hint (where the search starts) returns the same shift, index and
    factor as the search from tau_rel, on the indefinite Hessian of the flat ring and of a
    state off the 3D equilibrium, for hints below, at and above the answer."""
    from der.solvers.newton import factor

    _, ring, model = build("square-I", "mesh.nodes_per_edge=12")
    model = model.with_ea_scale(1e-4)  # the first stage of the stretch homotopy
    s0 = flat_state(ring).moved(perturbation(ring.n_nodes))
    s1 = relax(model, s0, tol=1e-4).state.moved(0.2 * perturbation(ring.n_nodes, seed=4))
    W = model.layout.to_band(np.column_stack([np.repeat(model.vlen[:, None], 3, 1),
                                              1e-2 * model.lbar]).ravel())
    for s in (s0, s1):
        _, _, hv, hs = model.local_hessians(s)
        ab = model.banded(hv, hs)
        for tau_rel in (0.0, 1e-6):
            c, tau, k = factor(ab, tau_rel, shift_floor=1e-12, metric=W)
            assert k > 3  # the search galloped
            for hint in (1e-9, 1e-5, tau / 1e3, tau / 10, tau, 10 * tau, 1e6 * tau):
                c2, tau2, k2 = factor(ab, tau_rel, shift_floor=1e-12, metric=W, hint=hint)
                assert (tau2, k2) == (tau, k) and np.array_equal(c2, c)


def test_at_the_round_off_floor_the_search_for_a_step_is_bounded(build, monkeypatch):
    """Restarted from its own equilibrium with a tolerance far below the gradient's round-off
    floor, Newton stops at the floor (a converged result that says so, no saddle escape)
    after at most one iteration and a bounded number of factorisations: a pure Newton step
    below STEP_TOL that the energy cannot confirm is followed by at most FLOOR_TRIES shifted
    ones (the search used to raise the shift up to 40 times, to 1e38, then run the saddle
    test's eigensolver: square-I at 400 nodes per edge)."""
    from der.solvers import newton

    for npe in (50, 100, 200):
        sc, ring, model = build("square-I", f"mesh.nodes_per_edge={npe}")
        r = relax_scene(sc, ring, model)[2]
        calls = []
        chol = newton.cholesky
        monkeypatch.setattr(newton, "cholesky", lambda m: calls.append(1) or chol(m))
        r2 = relax(model, r.state, tol=1e-14, homotopy=())
        monkeypatch.setattr(newton, "cholesky", chol)
        assert r2.converged and r2.escapes == 0 and "round-off floor" in r2.message
        assert r2.iterations <= 1 and len(calls) <= 3 + newton.FLOOR_TRIES, (npe, len(calls))
        assert np.abs(r2.state.x - r.state.x).max() < 1e-9


def test_a_failed_multilevel_start_is_said_in_the_line():
    """With contact, square-slots-90-45's state interpolated from 12 nodes per edge onto 30
    touches itself (status infeasible), so the relaxation is redone from the flat ring: the
    result's line says so instead of counting the coarse level as a start."""
    import der
    from der.studies.relax import line

    scene = der.load_scene(SCENES / "square-slots-90-45.toml",
                           {"mesh.nodes_per_edge": 30, "contact.stiffness": 1.0})
    eq = der.relax(scene, stability=False, progress=False)
    assert eq.converged, eq.message
    assert [lv["status"] for lv in eq.levels] == ["converged", "infeasible", "converged"]
    for text in (repr(eq), line(eq)):
        assert "Newton iterations from the flat ring (the multilevel start failed" in text
    ok = der.relax(der.load_scene(SCENES / "square-I.toml"), stability=False, progress=False)
    assert "Newton iterations (+" in repr(ok) and "nodes per edge first)" in repr(ok)
