"""Issue 17, solver and scene items: each failure a new user found, as the command or call, its
exit code or status, and its one line."""
import csv
import json
import os
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from der import cli
from der.scene import SceneError, load_scene

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "scenes"
SQUARE = str(SCENES / "square-I.toml")
QUIET = ["--set", "output.vtk=false", "--set", "path.animate=false"]
QUIET_BEND = ["--set", "output.vtk=false", "--set", "bending.animate=false"]


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _err_line(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


# ------------------------------------------------------------------ 1. reversed ranges

def test_path_from_1_to_0_2_goes_down(tmp_path):
    """`der path scenes/square-I.toml --from 1.0 --to 0.2` traced 1.0 -> 19.6 before."""
    out = tmp_path / "p"
    code = cli.main(["path", SQUARE, "--from", "1.0", "--to", "0.2", "--set",
                     "mesh.nodes_per_edge=20", *QUIET, "--out", str(out)])
    summary = json.loads((out / "summary.json").read_text())
    assert code == 0 and summary["path_status"] == "completed", summary["path_message"]
    assert summary["path_message"] == "reached curvature.out_of_plane = 0.2"
    lam = [float(r["param"]) for r in _rows(out / "path.csv")]
    assert lam[0] == 1.0 and lam[-1] == 0.2
    assert all(0.2 <= x <= 1.0 for x in lam)
    assert np.all(np.diff(lam) < 0)  # no fold on this stretch: straight down


def test_bend_from_pi_to_0_goes_down(tmp_path):
    """`der bend --from 3.14159 --to 0` increased Theta to the point limit before."""
    out = tmp_path / "b"
    code = cli.main(["bend", SQUARE, "--from", "3.14159", "--to", "0", "--set",
                     "mesh.nodes_per_edge=20", *QUIET_BEND, "--out", str(out)])
    assert code == 0
    th = [float(r["theta"]) for r in _rows(out / "bend.csv")]
    assert th[0] == 3.14159 and th[-1] == 0.0
    assert all(0.0 <= x <= 3.14159 for x in th)


def test_path_that_turns_back_through_its_start_is_left_range():
    """square-I-reference at 30/6 folds at 0.524 and 0.458: from 0.5 towards 0.6 the path turns
    back at the first fold and passes 0.5 on its way down to the second."""
    from der.model.ring import build_ring
    from der.model.rod import RodModel
    from der.solvers.paths import trace_parameter_path

    scene = load_scene(SCENES / "square-I-reference.toml",
                       ["mesh.nodes_per_edge=30", "mesh.nodes_per_corner=6", "path.to=0.7"])
    ring = build_ring(scene)
    res = trace_parameter_path(scene, ring, RodModel(ring), "curvature.out_of_plane", 0.5, 0.6,
                               stability=False, switch=False)[0]
    assert res.status == "left_range" and not res.completed, res.message
    assert res.points[0].lam == 0.5 and res.points[-1].lam == 0.5
    assert res.points[-1].event == "end"
    folds = [p.lam for p in res.points if p.event == "fold"]
    assert folds == pytest.approx([0.52436], abs=0.01)
    assert max(p.lam for p in res.points) < 0.6
    assert "turned back (fold at curvature.out_of_plane = 0.52" in res.message
    assert "left the range through its start curvature.out_of_plane = 0.5" in res.message


# ------------------------------------------------------------------ 2. resolution and memory

@pytest.mark.parametrize("kappa, npe, need", [(25, 50, 400), (50, 50, 800), (1e6, 50, 16000000),
                                              (12.5, 50, 200), (5, 10, 80)])
def test_under_resolved_curvature_is_refused(capsys, kappa, npe, need):
    """Was ZeroDivisionError (25; 5 at 10 nodes) or a confident U = 0 (50, 1e6)."""
    code = cli.main(["check", SQUARE, "--set", f"curvature.out_of_plane={kappa}",
                     "--set", f"mesh.nodes_per_edge={npe}"])
    line = _err_line(capsys)
    assert code == 2
    assert line.startswith("error: --set: mesh.nodes_per_edge: ")
    assert f"curvature.out_of_plane = {kappa:g}" in line
    assert f"set mesh.nodes_per_edge >= {need} " in line
    assert "Error" not in line


def test_resolution_minimum_is_16_nodes_per_turn():
    ok = load_scene(SQUARE, ["curvature.out_of_plane=1.0", "mesh.nodes_per_edge=16"])
    assert ok.mesh.nodes_per_edge == 16
    with pytest.raises(SceneError, match=">= 16 "):
        load_scene(SQUARE, ["curvature.out_of_plane=1.0", "mesh.nodes_per_edge=15"])
    # in-plane and out-of-plane together
    with pytest.raises(SceneError, match="curvature.out_of_plane = 1 and curvature.in_plane = 1"):
        load_scene(SQUARE, ["curvature.out_of_plane=1.0", "curvature.in_plane=1.0",
                            "mesh.nodes_per_edge=16"])


def test_path_range_counts(capsys, tmp_path):
    """The largest curvature a path reaches is checked: 50 nodes per edge to 5 is refused."""
    code = cli.main(["path", SQUARE, "--to", "5", "--out", str(tmp_path / "p")])
    line = _err_line(capsys)
    assert code == 2 and not (tmp_path / "p").exists()
    assert "curvature.out_of_plane = 5 (reached by the path, path.to)" in line
    assert "set mesh.nodes_per_edge >= 80 " in line


def test_path_range_second_line_of_defence():
    """A path traced by a direct call past what the mesh resolves: status, no solve."""
    from der.model.ring import build_ring
    from der.model.rod import RodModel
    from der.solvers.paths import trace_parameter_path

    scene = load_scene(SQUARE, ["mesh.nodes_per_edge=12"])
    ring = build_ring(scene)
    res = trace_parameter_path(scene, ring, RodModel(ring), "curvature.out_of_plane", 0.0, 2.0)
    assert len(res) == 1 and res[0].status == "under_resolved" and res[0].points == []
    assert "set mesh.nodes_per_edge >= 32 " in res[0].message


def test_rest_state_never_divides_by_zero():
    from der.model.ring import build_ring

    geo = build_ring(load_scene(SQUARE)).geometry
    for fn in (geo.rest, geo.rest_numpy):
        with pytest.raises(ValueError, match="at least half a turn"):
            fn(25.0, 0.0)


def test_mesh_too_big_for_memory(capsys, monkeypatch):
    from der.scene import mesh

    monkeypatch.setattr(mesh, "memory_limit_bytes", lambda: 2e9)
    code = cli.main(["check", SQUARE, "--set", "mesh.nodes_per_edge=100000"])
    line = _err_line(capsys)
    assert code == 2
    assert "mesh.nodes_per_edge: 100000 nodes per edge (400000 nodes) need about 4.3 GB" in line
    assert "more than the 2 GB available: at most about 42500 nodes per edge fit" in line


def test_mesh_refused_under_a_1_gb_limit(tmp_path):
    """A mesh that cannot fit is refused up front (here 100000 nodes per edge under 1 GB of
    address space), with one line; 2000 nodes per edge, which raised MemoryError under 8 GB with
    the all-pairs contact check, now fits in about 0.23 GB."""
    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (1 << 30, 1 << 30))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-m", "der", "check", SQUARE, "--set",
                        "mesh.nodes_per_edge=100000"], cwd=tmp_path, env=env, text=True,
                       capture_output=True, timeout=120, preexec_fn=limit)
    assert r.returncode == 2, r.stderr
    assert "more than the 1.07 GB available" in r.stderr and len(r.stderr.splitlines()) == 1
    from der.scene.mesh import memory_estimate_bytes
    assert memory_estimate_bytes(8000) < 0.5e9


# ------------------------------------------------------------------ 3. numba cache fallback

@pytest.mark.skipif(not hasattr(os, "getuid"), reason="POSIX only")
def test_read_only_install_without_home(tmp_path):
    """A read-only copy of the package, HOME not writable, NUMBA_CACHE_DIR unset: the cache goes
    to <tempdir>/der-numba-<uid> and a relaxation runs. As root the write permission is dropped
    with the capabilities (setpriv), so the read-only bits bind as for an ordinary user."""
    pkg = tmp_path / "ro"
    shutil.copytree(ROOT / "der", pkg / "der", ignore=shutil.ignore_patterns("__pycache__"))
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    for d, _, files in os.walk(pkg):
        for f in files:
            os.chmod(os.path.join(d, f), 0o444)
        os.chmod(d, 0o555)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "XDG_"))}
    env.update(HOME=str(pkg), TMPDIR=str(tmp), PYTHONPATH=str(pkg))
    code = ("import der.kernels as k, os; "
            "from der.scene import load_scene; from der.solvers.multilevel import relax_scene; "
            f"s = load_scene({SQUARE!r}, ['mesh.nodes_per_edge=12']); "
            "_, _, r = relax_scene(s); "
            "print(r.status, os.environ['NUMBA_CACHE_DIR'])")
    cmd = [sys.executable, "-c", code]
    if os.getuid() == 0:
        if shutil.which("setpriv") is None:
            pytest.skip("root without setpriv: cannot drop the permission override")
        cmd = ["setpriv", "--inh-caps=-all", "--bounding-set=-all", *cmd]
    try:
        r = subprocess.run(cmd, cwd=pkg, env=env, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr[-2000:]
        assert r.stdout.split() == ["converged", str(tmp / f"der-numba-{os.getuid()}")]
        assert not (pkg / "der" / "kernels" / "__pycache__").exists()
        assert any((tmp / f"der-numba-{os.getuid()}").rglob("*.nbi"))
    finally:
        for d, _, _ in os.walk(pkg):
            os.chmod(d, 0o755)


def test_user_numba_cache_dir_is_kept(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT), NUMBA_CACHE_DIR=str(tmp_path))
    r = subprocess.run([sys.executable, "-c",
                        "import der.kernels as k; print(k.ensure_cache_dir())"],
                       env=env, capture_output=True, text=True, timeout=60)
    assert r.stdout.strip() == str(tmp_path)


# ------------------------------------------------------------------ 4. solvers return

@pytest.fixture(scope="module")
def square12():
    from der.model.ring import build_ring
    from der.model.rod import RodModel
    from der.solvers.multilevel import relax_scene

    scene = load_scene(SQUARE, ["mesh.nodes_per_edge=12"])
    ring = build_ring(scene)
    model = RodModel(ring)
    _, _, r = relax_scene(scene, ring, model)
    assert r.converged
    return scene, ring, model, r.state


def test_stability_retries_then_dense(square12, monkeypatch):
    """ARPACK failing every time: the dense fallback gives the same eigenvalues."""
    import scipy.sparse.linalg as spla
    from der.analysis.stability import stability

    _, _, model, state = square12
    ref = stability(model, state, 4)
    calls = []

    def fail(*a, **k):
        calls.append(k)
        raise spla.ArpackNoConvergence("forced", np.zeros(0), np.zeros((0, 0)))
    monkeypatch.setattr(spla, "eigsh", fail)
    st = stability(model, state, 4)
    assert len(calls) == 2 and "ncv" in calls[1]          # the larger Krylov space was tried
    assert st.ok and st.status == "ok"
    np.testing.assert_allclose(st.eigenvalues, ref.eigenvalues, rtol=1e-6, atol=1e-9)
    assert st.stable == ref.stable and st.index == ref.index


def test_stability_failure_is_a_result(square12, monkeypatch):
    import scipy.sparse.linalg as spla
    from der.analysis import stability as S

    _, _, model, state = square12
    monkeypatch.setattr(spla, "eigsh", lambda *a, **k: (_ for _ in ()).throw(
        spla.ArpackNoConvergence("forced", np.zeros(0), np.zeros((0, 0)))))
    monkeypatch.setattr(S, "DENSE_MAX_DOFS", 10)
    st = S.stability(model, state, 4)
    assert (st.status, st.stable, st.index, st.ok) == ("no_convergence", False, -1, False)
    assert st.message.startswith("stability: ARPACK did not converge") and "dense" in st.message
    monkeypatch.undo()
    st = S.stability(model, state, 4, time_budget_s=0.0)
    assert st.status == "time_budget" and st.message == "stability: time budget 0 s spent"
    bad = state.moved(np.full(4 * model.n, np.nan))
    st = S.stability(model, bad, 4)
    assert st.status == "not_finite" and "not finite" in st.message


def test_newton_escape_failure_is_a_result(square12, monkeypatch):
    """At a saddle whose unstable mode cannot be computed Newton reports escape_failed."""
    from der.solvers import newton
    from der.solvers.start import flat_state

    _, ring, model, _ = square12
    monkeypatch.setattr(newton, "lowest_mode", lambda m, s: (None, "stability: forced"))
    r = newton.relax(model, flat_state(ring))
    assert (r.status, r.converged) == ("escape_failed", False)
    assert "whose unstable mode could not be computed: stability: forced" in r.message


def test_stage_budgets_leave_the_real_model_half():
    from der.solvers.newton import stage_budgets

    assert stage_budgets(500, 2) == [125, 125]
    assert stage_budgets(10, 2) == [2, 2]
    assert stage_budgets(3, 2) == [1, 1]
    assert stage_budgets(500, 0) == []


def test_max_iter_message_counts_every_stage(square12):
    """The message said "0 iterations" when the early stages had spent max_iter."""
    from der.solvers.newton import relax
    from der.solvers.start import perturbed_state

    _, ring, model, _ = square12
    r = relax(model, perturbed_state(ring, 0, 1e-3), max_iter=8)
    assert r.status == "max_iter" and r.iterations == 8
    assert r.message.startswith("8 iterations in all (") and "max_iter 8" in r.message
    assert "0 iterations" not in r.message
    assert [s[0] for s in r.stages] == [1e-4, 1e-2, 1.0] and r.stages[-1][1] >= 4


def test_corner_radius_L_over_r_1000_converges_with_the_defaults():
    """L/r = 1000 spent the default iterations in the homotopy's early stages (max_iter)."""
    from der.solvers.multilevel import relax_scene

    scene = load_scene(SCENES / "square-I-reference.toml",
                       ["ring.corner_radius=0.0002", "ring.edge_length_factors=[1, 1, 1, 1]",
                        "mesh.nodes_per_edge=20", "mesh.nodes_per_corner=3", "path.to=0.5"])
    _, _, r = relax_scene(scene)
    assert r.converged, r.message
    assert r.energy == pytest.approx(5.309384, abs=1e-5)


def test_loosened_tolerance_is_stated(square12):
    """A tol below the gradient's round-off floor: the floor used is a field and in message."""
    from der.solvers.newton import relax

    _, _, model, state = square12
    r = relax(model, state.moved(1e-4 * np.sin(np.arange(4 * model.n))), tol=1e-15,
              homotopy=())
    assert r.converged and r.tol_used > 1e-15
    assert "relax.tol 1.0e-15 loosened to the round-off floor" in r.message
    assert f"< {r.tol_used:.1e}" in r.message
    r2 = relax(model, state, tol=1e-6, homotopy=())
    assert r2.tol_used == 1e-6 and "loosened" not in r2.message


def test_dynamics_time_budget(square12):
    from der.scene.specs import DynamicsSpec
    from der.solvers import dynamics as dyn

    scene, ring, model, _ = square12
    spec = DynamicsSpec(end_time=1.0, dt=1e-4, dt_min=1e-9, dt_max=1e-2, damping=10.0,
                        ke_tol=1e-12, max_steps=100000, frames=10, scheme="implicit-midpoint",
                        time_budget_s=0.0)
    res = dyn.simulate(model, dyn.lumped_mass(ring, scene.section), dyn.start_state(scene, ring),
                       spec, dyn.time_scale(ring, scene.material.density))
    assert res.status == "time_budget"
    assert res.message.startswith("time budget of 0 s spent at t = 0 s")
    r = dyn.dynamic_relax(model, dyn.start_state(scene, ring), scene, time_budget_s=0.0)
    assert (r.status, r.converged) == ("time_budget", False)


def test_time_budget_scene_keys():
    s = load_scene(SQUARE, ["dynamics.time_budget_s=5", "stability.time_budget_s=7"])
    assert s.dynamics.time_budget_s == 5 and s.stability.time_budget_s == 7
    assert load_scene(SQUARE).stability.time_budget_s == 600.0
    with pytest.raises(SceneError, match="dynamics.time_budget_s: must be > 0"):
        load_scene(SQUARE, ["dynamics.time_budget_s=0"])


def test_path_points_without_a_stability_verdict(square12):
    """A path whose eigensolver fails at every point still completes; its points have no
    index (None) instead of an exception."""
    from der.analysis import stability as S
    from der.solvers.continuation import Continuation, Problem

    scene, ring, model, _ = square12
    from der.solvers.start import flat_state

    pr = Problem.curvature(model, "curvature.out_of_plane", (0.0, 0.0))
    failed = S._failed("no_convergence", "stability: forced", 4 * model.n, 6, 0.0)
    cont = Continuation(pr, stability=lambda model, state, lam: failed)
    res = cont.run(flat_state(ring), 0.0, 0.3)
    assert res.completed and res.points[-1].lam == 0.3
    assert all(p.index is None and p.stable is None for p in res.points)
    assert not any(p.event in ("fold", "branch") for p in res.points)


def test_reach_the_start_below_zero():
    """The first run from the flat ring at 0 to a negative start goes down (it went up)."""
    from der.model.ring import build_ring
    from der.model.rod import RodModel
    from der.solvers.paths import trace_parameter_path

    scene = load_scene(SQUARE, ["mesh.nodes_per_edge=20"])
    ring = build_ring(scene)
    res = trace_parameter_path(scene, ring, RodModel(ring), "curvature.out_of_plane", -0.4,
                               -0.2, stability=False)[0]
    assert res.completed, res.message
    assert res.points[0].lam == -0.4 and res.points[-1].lam == -0.2
    assert all(-0.4 <= p.lam <= -0.2 for p in res.points)
