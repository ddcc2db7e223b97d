"""Tests of der.bvp: kernels against their numpy twins, Jacobians against finite differences,
the sparsity pattern, and the paper's numbers (der/data/README.md)."""
import csv
import math
import os
import subprocess
from pathlib import Path
import sys

import numpy as np
import pytest

from der.bvp import (BvpProblem, Segment, ring_full, solve, square_quarter, trace,
                     trace_bending, write_bend_csv, write_path_csv)
from der.bvp import _kernels, collocation as col, mesh, newton as nw
from der.bvp.layout import Layout, make_layout
from der.bvp.solution import BvpSolution, default_scales
from der.bvp.equations import rhs, rhs_jac
from der.bvp.problem import ring_bending

ALPHA, BETA = 12.293532960874552, 0.7683458100546595
# The project's path-comparison tool lies outside the repository, in shared/ beside the clone
# (as CI lays it out) or /work/shared on a developer machine; its check is skipped without it.
_TOOL = Path(__file__).resolve().parents[1] / ".." / "shared" / "tools" / "compare_path.py"
COMPARE = str(_TOOL if _TOOL.exists() else Path("/work/shared/tools/compare_path.py"))


def random_state(rng, m):
    y = rng.normal(size=(m, 13)) * 0.3
    y[:, 9:13] /= np.linalg.norm(y[:, 9:13], axis=1)[:, None]
    return y


def test_kernel_matches_numpy_twin():
    rng = np.random.default_rng(0)
    seg = Segment(3.7, 0.8, 0.2, -0.5)
    s, y = rng.uniform(size=7), random_state(rng, 7)
    f, fk = rhs(s, y, seg, ALPHA, BETA, 0.9)
    fK, fkK, JK = _kernels.point_rhs(s, y, seg.xi, seg.k0, seg.cn_a, seg.cn_b, ALPHA, BETA, 0.9)
    np.testing.assert_allclose(fK, f, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(fkK, fk, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(JK, rhs_jac(s, y, seg, ALPHA, BETA, 0.9), rtol=1e-13, atol=1e-14)


def test_rhs_jacobian_against_finite_differences():
    """The right-hand side is quadratic in y, so central differences are exact up to round-off
    at every step size: a wrong entry would show as an error independent of h."""
    rng = np.random.default_rng(1)
    seg = Segment(2.0, 1.0, 0.3, -0.4)
    s, y = rng.uniform(size=3), random_state(rng, 3)
    J = rhs_jac(s, y, seg, ALPHA, BETA, 0.7)
    errs = []
    for h in (1e-2, 1e-3, 1e-4):
        Jfd = np.stack([(rhs(s, y + h * e, seg, ALPHA, BETA, 0.7)[0]
                         - rhs(s, y - h * e, seg, ALPHA, BETA, 0.7)[0]) / (2 * h)
                        for e in np.eye(13)], axis=2)
        errs.append(np.abs(Jfd - J).max())
    assert max(errs) < 1e-9
    fk = rhs(s, y, seg, ALPHA, BETA, 0.7)[1]
    fkd = (rhs(s, y, seg, ALPHA, BETA, 0.7 + 1e-6)[0]
           - rhs(s, y, seg, ALPHA, BETA, 0.7 - 1e-6)[0]) / 2e-6
    np.testing.assert_allclose(fk, fkd, atol=1e-8)


PROBLEMS = {
    "quarter-II": (square_quarter(ALPHA, BETA, 20.0, 1.01, (1, -1)), "kappa"),
    "quarter-bend": (square_quarter(ALPHA, BETA, 20.0, load="bend").with_(kappa=0.4), "theta"),
    "full-rigid": (ring_full(4, ALPHA, BETA, 20.0, (1, -1, 1, -1), corners="rigid"), "kappa"),
    "full-rounded": (ring_full(3, ALPHA, BETA, 20.0, (1, 1, -1)), "kappa"),
    "bend-edges": (ring_bending(4, ALPHA, BETA, 20.0, (1, -1, 1, -1), at="edges", points=(0, 2))
                   .with_(kappa=0.4), "theta"),
    "bend-rigid-corners": (ring_bending(6, ALPHA, BETA, 20.0, corners="rigid", at="corners",
                                        points=(1, 3)).with_(kappa=0.4), "theta"),
    "bend-corners-kappa": (ring_bending(3, ALPHA, BETA, 20.0, (1, 1, -1), at="corners",
                                        points=(0, 1)).with_(theta=0.7), "kappa"),
}


def _small_system(name, seed=2):
    problem, which = PROBLEMS[name]
    rng = np.random.default_rng(seed)
    meshes = [np.r_[0, np.sort(rng.uniform(0.05, 0.95, 3)), 1] for _ in problem.segments]
    layout = make_layout(problem, meshes, default_scales(problem))
    z = layout.join([random_state(rng, len(x)) for x in meshes])
    return problem, which, layout, z, 0.37


@pytest.mark.parametrize("name", sorted(PROBLEMS))
def test_collocation_jacobian_against_finite_differences(name):
    problem, which, layout, z, p = _small_system(name)
    res, vals, _ = col.evaluate(problem, layout, z, p, which)
    A = layout.matrix(vals, bordered=False).toarray()
    h = 1e-6
    Afd = np.empty_like(A)
    for k in range(layout.n):
        e = np.zeros(layout.n)
        e[k] = h
        Afd[:, k] = (col.evaluate(problem, layout, z + e, p, which, False)[0]
                     - col.evaluate(problem, layout, z - e, p, which, False)[0]) / (2 * h)
    np.testing.assert_allclose(A, Afd, atol=1e-6 * max(1, np.abs(Afd).max()))
    dp = vals[len(vals) - layout.n:]
    dpfd = (col.evaluate(problem, layout, z, p + h, which, False)[0]
            - col.evaluate(problem, layout, z, p - h, which, False)[0]) / (2 * h)
    np.testing.assert_allclose(dp, dpfd, atol=1e-6 * max(1, np.abs(dpfd).max()))


@pytest.mark.parametrize("name", sorted(PROBLEMS))
def test_sparsity_pattern(name):
    """Every nonzero of the finite-difference Jacobian lies in the pattern; the pattern is
    banded (apart from the parameter column and the local-parametrization row)."""
    problem, which, layout, z, p = _small_system(name, seed=3)
    n = layout.n
    pattern = np.zeros((n + 1, n + 1), bool)
    pattern[layout.rows, layout.cols] = True
    h = 1e-6
    for k in range(n):
        e = np.zeros(n)
        e[k] = h
        d = (col.evaluate(problem, layout, z + e, p, which, False)[0]
             - col.evaluate(problem, layout, z - e, p, which, False)[0])
        assert np.all(pattern[:n, k][np.abs(d) > 1e-12]), f"column {k} outside the pattern"
    r, c = np.nonzero(pattern[:n, :n])
    assert np.abs(r - c).max() <= 3 * 13
    assert layout.n == len(layout.bcrow) + sum(13 * (M - 1) for M in layout.M)
    assert len(set(layout.bcrow) | set(np.nonzero(pattern[:n].any(1))[0])) == n


@pytest.mark.parametrize("name", sorted(PROBLEMS))
def test_block_system_matches_pattern_twin(name):
    """The fused kernel (all segments and conditions, block form) against the per-segment
    kernel plus ``boundary.conditions`` in pattern order."""
    problem, which, layout, z, p = _small_system(name)
    res, vals, _ = col.evaluate(problem, layout, z, p, which)
    bl = col.system(problem, layout, z, p, which)
    np.testing.assert_allclose(bl.res, res, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(bl.dense(), layout.matrix(vals, bordered=False).toarray(),
                               rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(bl.dpar, vals[len(vals) - layout.n:], rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("name", sorted(PROBLEMS))
def test_abd_solver_matches_dense_solve(name):
    """Staircase LU of G_z and of the bordered matrix (every kind of pivot component) against
    numpy's dense solve."""
    problem, which, layout, z, p = _small_system(name, seed=4)
    _, vals, _ = col.evaluate(problem, layout, z, p, which)
    bl = col.system(problem, layout, z, p, which)
    n = layout.n
    rng = np.random.default_rng(5)
    b = rng.normal(size=n)
    A = layout.matrix(vals, bordered=False).toarray()
    np.testing.assert_allclose(col.AbdLU(bl).solve(b), np.linalg.solve(A, b),
                               rtol=1e-8, atol=1e-8 * np.abs(np.linalg.solve(A, b)).max())
    done = 0
    for i in (0, 3, 14, n // 2, n - 3, n):
        Bm = layout.bordered(vals, i).toarray()
        if np.linalg.cond(Bm) > 1e10:        # a random point: some components cannot pivot
            continue
        b = rng.normal(size=n + 1)
        x = np.linalg.solve(Bm, b)
        np.testing.assert_allclose(col.AbdLU(bl, i).solve(b), x, rtol=1e-8,
                                   atol=1e-8 * np.abs(x).max())
        done += 1
    assert done >= 4


def test_abd_solver_reports_a_singular_matrix():
    problem, which, layout, z, p = _small_system("quarter-II")
    bl = col.system(problem, layout, z, p, which)
    bl.C[2] = 0.0                                  # block 2 rows vanish: exactly singular
    with pytest.raises(RuntimeError):
        col.AbdLU(bl)


@pytest.mark.parametrize("name", sorted(PROBLEMS))
def test_diagnostics_kernel_matches_numpy_twins(name):
    problem, which, layout, z, p = _small_system(name, seed=6)
    errs, U = mesh.diagnose(problem, layout, z, p, which)
    for e, en in zip(errs, mesh.interval_errors_numpy(problem, layout, z, p, which)):
        np.testing.assert_allclose(e, en, rtol=1e-12, atol=1e-14)
    assert U == pytest.approx(mesh.energy_numpy(problem, layout, z, p, which), rel=1e-12)


def test_flat_ring_is_the_solution_at_zero():
    problem = square_quarter(ALPHA, BETA)
    s = solve(problem, 0.0)
    assert s.success and s.status == 0 and s.residual < 1e-12 and s.U < 1e-10


@pytest.fixture(scope="module")
def quarter_path():
    problem = square_quarter(ALPHA, BETA, imperfection=1.001)
    return problem, trace(problem, 0.0, 0.6)


def test_quarter_energies_at_half(quarter_path):
    """The three equilibria at kappa_n L / 2 pi = 0.5 (reference: 5.29163, 5.64705, 5.09355)."""
    problem, path = quarter_path
    assert path.success
    found = []
    for a, b in zip(path.solutions[:-1], path.solutions[1:]):
        if (a.param - 0.5) * (b.param - 0.5) < 0:
            s = solve(problem, 0.5, guess=a)
            assert s.success and s.error <= 1e-4
            found.append(s.U)
    np.testing.assert_allclose(found, [5.29163, 5.64705, 5.09355], rtol=1e-3)
    np.testing.assert_allclose(found, [5.29163, 5.64705, 5.09355], rtol=2e-6)  # 5 digits agree


def test_continuation_passes_folds(quarter_path):
    problem, path = quarter_path
    folds = path.folds
    assert len(folds) == 2
    np.testing.assert_allclose(folds[:, 0], [0.52354, 0.46024], atol=2e-5)
    np.testing.assert_allclose(folds[:, 1], [5.6325, 6.2928], atol=2e-4)
    d = np.diff(path.param)
    assert (d < 0).any() and path.param[-1] == pytest.approx(0.6)


def test_rigid_joint_ring_has_zero_energy_at_one():
    """Sharp rigid joints, kappa_n L/2pi = 1: two orthogonal circles, U = 0 exactly."""
    problem = ring_full(4, ALPHA, BETA, corners="rigid")
    s = solve(problem, 1.0, guess="natural")
    assert s.success and s.U < 1e-10
    Y = [Y for _, Y in s.segments()]
    joints = np.array([Yj[0, 6:9] for Yj in Y[1:]])          # all four joints coincide
    assert np.ptp(joints, axis=0).max() < 1e-6 * problem.L_over_r    # discretization error


def test_full_ring_agrees_with_quarter_model():
    full = ring_full(4, ALPHA, BETA, factors=(1.001, 1, 1.001, 1))
    quarter = square_quarter(ALPHA, BETA, imperfection=1.001)
    pf, pq = trace(full, 0.0, 0.3), trace(quarter, 0.0, 0.3)
    assert pf.success and pq.success
    assert pf.U[-1] == pytest.approx(pq.U[-1], rel=1e-5)
    # the full ring's p, frame and forces close on themselves
    Y = [Y for _, Y in pf.solutions[-1].segments()]
    np.testing.assert_allclose(Y[-1][-1, 6:9], Y[0][0, 6:9], atol=1e-8)
    np.testing.assert_allclose(Y[-1][-1, :6], Y[0][0, :6], atol=1e-8)


def test_bending_zero_moment_states_are_free_equilibria(tmp_path):
    """M(Theta) = 0 at the free ring's stable states (no imperfection: 5.29543 and 5.10306)."""
    path, _ = trace_bending(square_quarter(ALPHA, BETA), 0.5)
    assert path.success
    U0 = []
    for i in range(len(path.M) - 1):
        if path.M[i] * path.M[i + 1] < 0:
            w = path.M[i] / (path.M[i] - path.M[i + 1])
            U0.append((1 - w) * path.U[i] + w * path.U[i + 1])
    for ref in (5.29543, 5.10306):
        assert min(abs(u - ref) for u in U0) < 1e-3 * ref
    f = tmp_path / "bvp_bend.csv"
    write_bend_csv(path, f)
    rows = list(csv.DictReader(open(f)))
    assert list(rows[0]) == ["theta", "M_L_GJ", "U_L_GJ", "stable", "index", "event"]
    assert float(rows[-1]["theta"]) == pytest.approx(2 * math.pi)


def test_path_csv_columns(quarter_path, tmp_path):
    _, path = quarter_path
    f = tmp_path / "bvp_path.csv"
    write_path_csv(path, f)
    rows = list(csv.DictReader(open(f)))
    assert list(rows[0]) == ["param", "U_L_GJ", "stable", "index", "min_eig", "event"]
    assert sum(r["event"] == "fold" for r in rows) == 2
    assert {r["event"] for r in rows} <= {"", "fold"} and rows[0]["stable"] == ""


def test_scene_adapter():
    der = pytest.importorskip("der.scene")
    from der.bvp import problem_from_scene
    scene_file = os.path.join(os.path.dirname(__file__), "..", "scenes", "square-I-reference.toml")
    if not os.path.exists(scene_file):
        pytest.skip("reference scene not present")
    scene = der.load_scene(scene_file)
    p = problem_from_scene(scene)
    assert p.model == "quarter" and p.alpha == ALPHA and p.beta == BETA and p.kappa == 0.5
    q = square_quarter(ALPHA, BETA, imperfection=1.001)
    assert [s.xi for s in p.segments] == pytest.approx([s.xi for s in q.segments])
    assert problem_from_scene(scene, model="full").m == 9


def test_bad_input_raises():
    with pytest.raises(ValueError):
        square_quarter(ALPHA, BETA, signs=(1, 2))
    with pytest.raises(ValueError):
        ring_full(2, ALPHA, BETA)
    with pytest.raises(ValueError):
        BvpProblem((Segment(1.0),), (), "quarter", -1.0, BETA, 100.0, 4.0)
    with pytest.raises(ValueError):
        trace(square_quarter(ALPHA, BETA), 0.0, 0.0)
    with pytest.raises(ValueError):
        Layout([np.array([0.0, 0.7, 0.5, 1.0])])


def test_non_convergence_is_a_result():
    problem = square_quarter(ALPHA, BETA)
    bad = solve(problem, 0.0)
    bad = BvpSolution(problem, bad.layout, bad.z * 0 + 1e3, 0.0, "kappa", *([0.0] * 5), True, 0, "")
    s = solve(problem, 1.5, guess=bad)
    assert not s.success and s.status != 0 and s.message


@pytest.mark.slow
def test_reference_path_within_tolerance(tmp_path):
    problem = square_quarter(ALPHA, BETA, imperfection=1.001)
    path = trace(problem, 0.0, 2.0)
    assert path.success
    f = tmp_path / "bvp_path.csv"
    write_path_csv(path, f)
    np.testing.assert_allclose(path.folds[:, 0], [0.52354, 0.46024, 1.50829, 1.48699], atol=2e-5)
    if not Path(COMPARE).exists():
        pytest.skip(f"{COMPARE} not found: folds checked, curve gap not")
    out = subprocess.run([sys.executable, COMPARE, str(f), "--tol", "0.005", "--fold-tol", "0.005"],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stdout


def test_chord_newton_lands_on_the_newton_solution():
    """Chord updates (factorization reused) converge to the same discrete solution as Newton, to
    the same residual level, with fewer factorizations."""
    problem = square_quarter(ALPHA, BETA, imperfection=1.001)
    s = solve(problem, 0.3)
    lay = s.layout
    start = s.z * (1 + 1e-3 * np.sin(np.arange(lay.n)))       # a perturbed start
    a = nw.newton(problem, lay, start, 0.3, chord=True)
    b = nw.newton(problem, lay, start, 0.3, chord=False)
    assert a.success and b.success
    assert a.nfactor < b.nfactor
    assert a.residual < 1e-9 and b.residual < 1e-9
    np.testing.assert_allclose(a.z, b.z, rtol=0, atol=1e-8 * np.abs(b.z).max())


def test_trace_keeps_a_time_budget():
    path = trace(square_quarter(ALPHA, BETA), 0.0, 1.0, time_budget_s=0.0)
    assert not path.success and path.status == 3 and "time budget" in path.message
    assert len(path.param) == 1                     # only the start point


def test_block_kernel_checks_its_conditions_once_per_problem(monkeypatch):
    """A condition the kernel does not implement is refused, not solved wrongly."""
    problem = square_quarter(ALPHA, BETA, 20.0, 1.01)
    good = col.kernel_data(problem)
    bad = {"seg": good["seg"], "cond": good["cond"]._replace(end_kind=2)}   # closure, not free
    monkeypatch.setattr(col, "kernel_data", lambda p: bad)
    layout = make_layout(problem, [np.linspace(0, 1, 4)] * problem.m)
    z = np.zeros(layout.n)
    for _ in range(2):
        with pytest.raises(NotImplementedError):
            col.system(problem, layout, z, 0.1)


def _der_shape(scene_file, nodes_per_edge):
    """A DER-relaxed ring as plain arrays (SI): s, positions, d1, d2, and DER's U L/GJ."""
    import der
    from der.kernels.rod import material_frames
    from der.solvers.multilevel import relax_scene

    scene = der.load_scene(scene_file, [f"mesh.nodes_per_edge={nodes_per_edge}"])
    ring, _, r = relax_scene(scene)
    assert r.converged
    st = r.state
    _, _, d1, d2 = material_frames(st.x, st.theta, st.u)
    s = np.r_[0.0, np.cumsum(ring.lbar)[:-1]] * ring.L
    return scene, ring, s, st.x * ring.L, d1, d2, r.energy


@pytest.mark.parametrize("name", ["square-I", "square-II"])
def test_reconverge_der_state(name):
    """DER's relaxed ring re-converges to one BVP state from either mesh; DER's energy error
    against it is its discretisation error (~2e-4 at 100 nodes per edge) and falls as h^2."""
    from der.bvp import reconverge

    out = {}
    for M in (50, 100):
        scene, ring, s, x, d1, d2, U_der = _der_shape(f"scenes/{name}.toml", M)
        r = reconverge(scene, s, x, d1, d2)
        assert r.converged and r.status == 0 and r.message == "converged"
        assert r.solution.residual < 1e-8 and r.solution.error <= 1e-5
        assert r.shape_gap < 0.05                    # the same state, not another one
        out[M] = (U_der, r.U)
        if M == 50:                                  # the same answer from L units
            rL = reconverge(scene, s / ring.L, x / ring.L, d1, d2, units="L")
            assert rL.converged and abs(rL.U - r.U) < 1e-9 * r.U
    U_bvp = out[100][1]
    assert abs(out[50][1] - U_bvp) < 1e-8 * U_bvp
    e50, e100 = ((out[M][0] - U_bvp) / U_bvp for M in (50, 100))
    assert 0 < e100 < 3e-4
    assert 3.0 < e50 / e100 < 5.0


def test_reconverge_rounded_corners():
    """The reference ring (rounded corners, L/r = 100) at its own mesh (100/20 nodes)."""
    from der.bvp import reconverge

    scene, ring, s, x, d1, d2, U_der = _der_shape("scenes/square-I-reference.toml", 100)
    r = reconverge(scene, s, x, d1, d2)
    assert r.converged and r.shape_gap < 0.01
    assert 0 < (U_der - r.U) / r.U < 5e-4


def test_reconverge_reports_failures():
    from der.bvp import reconverge

    scene, ring, s, x, d1, d2, _ = _der_shape("scenes/square-I.toml", 20)
    bad = reconverge(scene, s[:-1], x, d1, d2)
    assert not bad.converged and bad.status == 5 and "shape" in bad.message
    assert math.isnan(bad.U)
    short = reconverge(scene, s * 0.5, x * 0.5, d1, d2)
    assert not short.converged and short.status == 5 and "length" in short.message
    rng = np.random.default_rng(1)
    junk = reconverge(scene, s, x + rng.normal(size=x.shape) * 0.02, rng.normal(size=d1.shape),
                      rng.normal(size=d2.shape))
    assert not junk.converged and junk.status != 0 and math.isnan(junk.U) and junk.message


def test_full_ring_bending_matches_quarter():
    """The full ring loaded at the midpoints of edges 1 and 3 is the quarter model's bending
    problem: the same U and M along Theta."""
    q, _ = trace_bending(square_quarter(ALPHA, BETA), 0.5, 1.0, tol=1e-5)
    f, leg = trace_bending(ring_bending(4, ALPHA, BETA, 100.0, at="edges", points=(1, 3)), 0.5,
                           1.0, tol=1e-5)
    assert q.success and f.success and leg.success
    assert q.event[-1] == f.event[-1] == "end" and q.param[-1] == f.param[-1] == 1.0
    for k in (0, -1):
        assert abs(f.U[k] - q.U[k]) < 1e-6 * q.U[k]
        assert abs(f.M[k] - q.M[k]) < 1e-5 * abs(q.M[k])


def _der_bending(scene):
    from der.model.ring import build_ring
    from der.model.rod import RodModel
    from der.solvers.paths import trace_bending_path

    ring = build_ring(scene)
    _, bend, _ = trace_bending_path(scene, ring, RodModel(ring), scene.bending)
    assert bend is not None and bend.completed
    return bend.points


def test_bending_at_corners_against_der():
    """hexagon-I (rigid joints) bent at corners 0 and 3: DER's U and M along Theta converge to
    the full-ring BVP's as the mesh is refined (first order: DER clamps a whole edge after the
    joint), and are within a few % at 40 nodes per edge."""
    import der
    from der.bvp import problem_from_scene

    sets = ['bending.at="corners"', "bending.to=0.4"]
    scene = der.load_scene("scenes/hexagon-I.toml", sets)
    bp = problem_from_scene(scene, "full", bend=("corners", scene.bending.points))
    path, _ = trace_bending(bp, 0.5, 0.4, tol=1e-5)
    assert path.success and path.event[-1] == "end"
    errs = {}
    for M in (20, 40):
        pts = _der_bending(der.load_scene("scenes/hexagon-I.toml",
                                          sets + [f"mesh.nodes_per_edge={M}"]))
        th = np.array([p.lam for p in pts])
        assert np.all(np.diff(th) > 0) and th[-1] == pytest.approx(0.4)
        U = np.interp(th, path.param, path.U)
        Mb = np.interp(th, path.param, path.M)
        errs[M] = (np.abs(np.array([p.energy for p in pts]) - U).max() / U.max(),
                   np.abs(np.array([p.moment for p in pts]) - Mb).max() / np.abs(Mb).max())
    assert errs[40][0] < 0.03 and errs[40][1] < 0.03
    assert 1.5 < errs[20][0] / errs[40][0] < 3 and errs[40][1] < errs[20][1]


@pytest.mark.slow
def test_bending_path_stays_on_its_branch_through_branch_points():
    """hexagon-I bent at corners 0 and 3 passes branch points where the corrector used to land
    on the crossing branch and go round its loop again and again (1279 points); with the
    tangent-turn test it traces each of DER's four folds once."""
    import der
    from der.bvp import problem_from_scene

    scene = der.load_scene("scenes/hexagon-I.toml", ['bending.at="corners"'])
    bp = problem_from_scene(scene, "full", bend=("corners", scene.bending.points))
    path, _ = trace_bending(bp, 0.5, 2 * math.pi, tol=1e-5, keep=False)
    assert path.success and len(path.param) < 500
    np.testing.assert_allclose(path.folds[:, 0], [2.3004, 1.1182, 1.8380, 0.8331], atol=2e-4)
