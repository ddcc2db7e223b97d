"""Sweeps: the same table from the local pool and a loopback Dask cluster, an interrupted sweep
resumed to the table of an uninterrupted one, failed points as rows, windows, bad flags."""
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import der
from der.studies import sweep as sw

ROOT = Path(__file__).resolve().parents[1]
SQUARE = ROOT / "scenes" / "square-I.toml"
ENV = dict(os.environ, PYTHONPATH=str(ROOT), TQDM_DISABLE="1")


def _scene(nodes=12):
    return der.load_scene(SQUARE, {"mesh.nodes_per_edge": nodes})


GRID20 = {"curvature.out_of_plane": [round(0.05 * k, 2) for k in range(1, 11)],
          "relax.seed": [0, 1]}


def _frames_equal(a, b):
    import pandas as pd

    pd.testing.assert_frame_equal(a.to_pandas(), b.to_pandas(), check_exact=True)


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def dask_cluster():
    """A scheduler and two one-thread workers on 127.0.0.1, killed at the end."""
    pytest.importorskip("distributed")
    dask = Path(sys.executable).parent / "dask"
    if not dask.is_file():
        pytest.skip("no dask command next to the interpreter")
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    procs = [subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port",
                               str(port), "--no-dashboard"], env=ENV, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    try:
        from dask.distributed import Client

        deadline = time.time() + 30
        while True:  # the scheduler is up when a client connects
            try:
                client = Client(addr, timeout="2s")
                break
            except OSError:
                if time.time() > deadline:
                    raise
                time.sleep(0.3)
        for _ in range(2):
            procs.append(subprocess.Popen(
                [str(dask), "worker", addr, "--nworkers", "1", "--nthreads", "1",
                 "--no-dashboard", "--host", "127.0.0.1"], env=ENV, stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL))
        client.wait_for_workers(2, timeout=60)
        client.close()
        yield addr
    finally:
        for p in procs[::-1]:
            p.kill()
            p.wait(10)


def test_dask_cluster_and_local_pool_give_identical_tables(dask_cluster, tmp_path):
    scene = _scene()
    on_dask = der.sweep(scene, GRID20, scheduler=dask_cluster, progress=False,
                        out=tmp_path / "dask")
    local = der.sweep(scene, GRID20, workers=2, progress=False)
    assert on_dask.completed and local.completed, (on_dask.message, local.message)
    assert len(on_dask.points) == 20 and on_dask.failed == 0
    assert (on_dask.table()["status"] == "converged").all()
    _frames_equal(on_dask, local)
    summary = json.loads((tmp_path / "dask" / "summary.json").read_text())
    assert summary["complete"] is True and summary["computed"] == 20
    assert len(list((tmp_path / "dask" / "points").glob("*.json"))) == 20


def _points(folder):
    d = folder / "points"
    return len(list(d.glob("*.json"))) if d.is_dir() else 0


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_interrupted_sweep_resumes_to_the_table_of_an_uninterrupted_one(tmp_path, sig):
    grid = {"curvature.out_of_plane": [round(0.05 * k, 2) for k in range(1, 21)],
            "relax.seed": [0, 1]}
    out = tmp_path / "cut"
    cmd = [sys.executable, "-m", "der", "-q", "sweep", str(SQUARE), "--grid",
           "curvature.out_of_plane=0.05:1:20", "--values", "relax.seed=0,1", "--set",
           "mesh.nodes_per_edge=20", "--workers", "2", "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=ENV, start_new_session=True,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while _points(out) < 4 and proc.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    if sig == signal.SIGKILL:
        os.killpg(proc.pid, sig)  # the sweep and its workers, as a lost machine would
    else:
        proc.send_signal(sig)     # Ctrl-C: the parent stops, keeps what is finished
    rc = proc.wait(30)
    if sig == signal.SIGINT:
        assert rc == 130, proc.stderr.read()
        time.sleep(0.5)
    kept = _points(out)
    assert 4 <= kept < 40, kept
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False
    assert not (out / "sweep.csv").exists()
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # any worker left behind
    except ProcessLookupError:
        pass
    scene = _scene(20)
    resumed = der.sweep(scene, grid, workers=2, progress=False, out=out, resume=True)
    assert resumed.completed and resumed.resumed >= kept
    assert resumed.computed == 40 - resumed.resumed
    whole = der.sweep(scene, grid, workers=2, progress=False)
    _frames_equal(resumed, whole)
    assert json.loads((out / "summary.json").read_text())["complete"] is True
    assert len(der.load_results(out)["tables"]["sweep"]["hash"]) == 40


def test_failed_points_are_rows_and_the_sweep_goes_on(tmp_path):
    scene = _scene()
    res = der.sweep(scene, {"ring.sides": [3, 4], "curvature.pattern": ["I", "II"],
                            "relax.max_iter": [1, 500]}, workers=1, progress=False,
                    out=tmp_path / "s")
    t = res.table()
    assert res.completed and len(t["status"]) == 8
    status = dict(zip(zip(t["ring.sides"], t["curvature.pattern"], t["relax.max_iter"]),
                      t["status"]))
    assert status[(3, "II", 1)] == status[(3, "II", 500)] == "invalid"
    msg = t["message"][list(status).index((3, "II", 500))]
    assert "curvature.pattern" in msg and "even number of sides" in msg
    assert status[(4, "II", 500)] == status[(3, "I", 500)] == "converged"
    assert status[(4, "I", 1)] not in ("converged", "invalid")  # not converged: a row too
    assert res.failed == 5  # two invalid, three not converged
    assert np.isnan(t["U_L_GJ"][list(status).index((3, "II", 1))])
    from matplotlib.figure import Figure

    ax = Figure().subplots()
    assert res.plot(ax, x="ring.sides", y="curvature.pattern", color="U_L_GJ") is ax
    assert len(ax.collections) == 1  # the map's mesh
    ax = Figure().subplots()
    res.plot(ax, x="ring.sides", y="U_L_GJ", color="curvature.pattern")
    assert len(ax.get_legend().get_texts()) == 2
    with pytest.raises(ValueError, match="not an axis"):
        res.plot(Figure().subplots(), x="U_L_GJ")
    csv = (tmp_path / "s" / "sweep.csv").read_text().splitlines()
    assert len(csv) == 9 and csv[0].startswith("ring.sides,curvature.pattern,relax.max_iter,hash")


def test_any_executor_and_a_list_valued_axis(tmp_path):
    from concurrent.futures import ThreadPoolExecutor

    scene = der.load_scene(SQUARE, {"mesh.nodes_per_edge": 12, "curvature.out_of_plane": 0.4})
    grid = {"ring.slot_angles": [[90, 90], [90, 45]]}
    with ThreadPoolExecutor(2) as ex:
        res = der.sweep(scene, grid, executor=ex, progress=False)
    t = res.table()
    assert list(t["ring.slot_angles"]) == ["[90, 90]", "[90, 45]"]
    assert (t["status"] == "converged").all()
    assert t["U_L_GJ"][0] != pytest.approx(t["U_L_GJ"][1], rel=1e-3)
    assert len(set(t["hash"])) == 2 and all(len(h) == 12 for h in t["hash"])
    from matplotlib.figure import Figure

    ax = Figure().subplots()
    assert res.plot(ax) is ax and len(ax.lines) >= 1  # a list axis drawn as categories
    assert [tk.get_text() for tk in ax.get_xticklabels()] == ["[90, 90]", "[90, 45]"]
    res.save(tmp_path / "saved")  # an in-memory sweep written afterwards: the same folder
    loaded = der.load_results(tmp_path / "saved")
    assert loaded["complete"] is True and list(loaded["tables"]["sweep"]["hash"]) == list(t["hash"])
    assert (tmp_path / "saved" / "sweep.png").is_file()


def test_grid_flags_and_bad_input_exit_2(tmp_path):
    assert sw.parse_grid("curvature.out_of_plane=0:2:5") == ("curvature.out_of_plane",
                                                             [0.0, 0.5, 1.0, 1.5, 2.0])
    assert sw.parse_grid("relax.seed=0:3:4")[1] == [0, 1, 2, 3]
    assert sw.parse_values("ring.slot_angles=[90,90],[90,45]")[1] == [[90, 90], [90, 45]]
    assert sw.parse_values("curvature.pattern=I,II")[1] == ["I", "II"]
    for args, where in ((["--grid", "foo.bar=0:1:3"], "--grid: foo.bar"),
                        (["--grid", "curvature.out_of_plane=0:1"], "--grid"),
                        (["--grid", "relax.seed=0:1:3"], "--grid: relax.seed"),
                        (["--grid", "relax.seed=0:1:2", "--study", "nope"], "--study"),
                        ([], "--grid")):
        proc = subprocess.run([sys.executable, "-m", "der", "sweep", str(SQUARE), *args,
                               "--out", str(tmp_path / "x")], cwd=ROOT, env=ENV,
                              capture_output=True, text=True)
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.startswith(f"error: {where}") and proc.stderr.count("\n") == 1
        assert not (tmp_path / "x").exists()


def _pt(lam, energy, stable):
    return SimpleNamespace(lam=lam, energy=energy, stable=stable)


def test_multistability_window_of_an_s_shaped_path():
    # lower branch stable to the fold at 0.6, unstable back to the fold at 0.4, stable onwards
    lo = [_pt(x, x, True) for x in np.linspace(0, 0.6, 7)]
    mid = [_pt(x, 1 - x, False) for x in np.linspace(0.6, 0.4, 5)[1:-1]]
    up = [_pt(x, 2 - x, True) for x in np.linspace(0.4, 1.0, 7)]
    path = SimpleNamespace(segments=[SimpleNamespace(points=lo + mid + up)])
    windows, most = sw.multistability_windows(path)
    assert windows == [(pytest.approx(0.4), pytest.approx(0.6))] and most == 2
    # a mirror image traced back at the same energies is not a second state
    back = [_pt(x, x, True) for x in np.linspace(0.6, 0, 7)]
    path = SimpleNamespace(segments=[SimpleNamespace(points=lo + back)])
    assert sw.multistability_windows(path) == ([], 1)


@pytest.mark.parametrize("key,value,corners", [("section.height", 0.5e-3, "rigid"),
                                               ("section.width", 2e-3, "rigid"),
                                               ("material.nu", 0.3, "rigid"),
                                               ("ring.edge_length", 0.2, "rigid"),
                                               ("ring.edge_length", 0.2, "rounded")])
def test_g_lam_of_a_model_parameter_against_finite_differences(key, value, corners):
    """dg/dlam at fixed dofs against central differences of the rebuilt model's gradient,
    at a curved, non-equilibrium state (a relaxed ring, perturbed)."""
    from der.model.ring import build_ring
    from der.model.rod import RodModel
    from der.solvers.continuation import ModelParameter

    over = {"mesh.nodes_per_edge": 12, "curvature.out_of_plane": 0.5, "ring.corners": corners,
            "mesh.nodes_per_corner": 4}
    if corners == "rounded":
        over["ring.corner_radius"] = 0.01
    scene = der.load_scene(SQUARE, over)
    eq = der.relax(scene, progress=False, stability=False)
    state = eq.state.moved(1e-3 * np.random.default_rng(1).standard_normal(4 * eq.state.n))
    par = ModelParameter(scene, key, model=RodModel(build_ring(scene)))
    lam = par.lam(value)
    g_lam = par.dg_dlam(state, lam)

    def grad(lam):
        return par.model_at(lam).energy_grad(state)[1]
    errs = []
    for h in (2e-3 * lam, 2e-4 * lam):  # not the steps g_lam takes itself
        fd = (grad(lam + h) - grad(lam - h)) / (2 * h)
        errs.append(np.abs(fd - g_lam).max() / np.abs(g_lam).max())
    assert np.abs(g_lam).max() > 0
    assert errs[1] < 1e-6, errs
    assert errs[1] < errs[0] or errs[1] < 1e-9, errs  # converges as h^2 to g_lam


def test_path_in_section_height_agrees_with_a_grid_of_relaxations():
    scene = der.load_scene(SQUARE, {"mesh.nodes_per_edge": 20, "output.vtk": False})
    p = der.path(scene, param="section.height", start=0.25e-3, stop=4e-3, progress=False)
    assert p.completed, p.message
    assert p.points[-1].lam == 4e-3 or p.segments[1].points[-1].lam == pytest.approx(4e-3)
    t = p.table()
    assert set(t["stable"]) >= {0, 1}
    # five stable points: three on the main path, two on the branch followed from the pitchfork
    main = [i for i in range(len(t["param"])) if t["segment"][i] == 0 and t["stable"][i] == 1
            and not t["event"][i]]
    branch = [i for i in range(len(t["param"])) if t["segment"][i] == 1 and t["stable"][i] == 1]
    picks = [main[0], main[len(main) // 2], main[-2], branch[len(branch) // 2], branch[-1]]
    hs = [float(t["param"][i]) for i in picks]
    grid = der.sweep(scene, {"section.height": hs}, workers=1, progress=False)
    g = grid.table()
    assert list(g["section.height"]) == hs and (g["status"] == "converged").all()
    np.testing.assert_allclose(g["U_L_GJ"], t["U_L_GJ"][picks], rtol=1e-7)
    np.testing.assert_allclose(g["energy_J"], t["energy_J"][picks], rtol=1e-7)
    assert (g["stable"] == 1).all()


DIE = {"at": None}


def _dying_rows(scene):
    """The relax point study, except that the worker computing ``DIE["at"]`` dies."""
    if scene.curvature.out_of_plane == DIE["at"] and os.getpid() != DIE.get("parent"):
        os._exit(1)
    return sw.relax_rows(scene)


def test_a_killed_worker_loses_only_its_points_and_resume_completes(tmp_path):
    import sys as _sys

    if not _sys.platform.startswith("linux"):
        pytest.skip("the worker inherits the test's study by fork")
    sw.register(sw.PointStudy("dying", f"{__name__}:_dying_rows", sw.STUDIES["relax"].columns,
                              "U_L_GJ"))
    grid = {"curvature.out_of_plane": [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]}
    DIE.update(at=0.5, parent=os.getpid())
    try:
        cut = der.sweep(_scene(), grid, study="dying", workers=2, progress=False,
                        out=tmp_path / "k")
    finally:
        DIE["at"] = None
    assert cut.status == "incomplete" and cut.lost and "resume" in cut.message
    summary = json.loads((tmp_path / "k" / "summary.json").read_text())
    assert summary["complete"] is False and not (tmp_path / "k" / "sweep.csv").exists()
    kept = _points(tmp_path / "k")
    assert kept == len(cut.records) and kept < 8
    done = der.sweep(_scene(), grid, study="dying", workers=2, progress=False,
                     out=tmp_path / "k", resume=True)
    assert done.completed and done.resumed == kept and done.computed == 8 - kept
    _frames_equal(done, der.sweep(_scene(), grid, study="dying", workers=1, progress=False))
    sw.STUDIES.pop("dying")


def test_a_study_module_with_sweep_plugs_in(monkeypatch):
    import types

    from der.scene import SceneError

    with pytest.raises(SceneError, match="--study: unknown sweep study 'nope'"):
        sw.point_study("nope")
    mod = types.ModuleType("der.studies.fake_states")
    mod.SWEEP = sw.PointStudy("fake_states", "der.studies.sweep:relax_rows",
                              sw.STUDIES["relax"].columns, "U_L_GJ")
    monkeypatch.setitem(sys.modules, "der.studies.fake_states", mod)
    monkeypatch.delitem(sw.STUDIES, "fake_states", raising=False)
    assert sw.point_study("fake_states") is mod.SWEEP
    sw.STUDIES.pop("fake_states")


def test_path_and_bend_points():
    scene = der.load_scene(SQUARE, {"mesh.nodes_per_edge": 12, "path.to": 0.7})
    p = der.sweep(scene, {"section.height": [0.25e-3]}, study="path", workers=1,
                  progress=False).rows()[0]
    assert p["status"] == "completed" and p["path_param"] == "curvature.out_of_plane"
    folds, windows = json.loads(p["folds"]), json.loads(p["windows"])
    assert p["n_folds"] == len(folds) >= 1 and p["n_windows"] == len(windows) == 1
    lo, hi = windows[0]
    assert 0.4 < lo < 0.5 < hi < 0.6 and p["max_stable"] == 2
    # at 12 nodes per edge the window ends at the fold where the followed branch turns back
    # (and starts where that branch is stable from, its branch point)
    assert min(abs(f - hi) for f in folds) < 1e-3
    b = der.sweep(scene, {"curvature.out_of_plane": [0.5]}, study="bend", workers=1,
                  progress=False).rows()[0]
    assert b["status"] == "completed" and b["n_stable_states"] == 2  # docs/results.md
    assert b["lowest_U_L_GJ"] == min(json.loads(b["stable_energies"]))


def test_a_states_sweep_has_one_row_per_stable_state(tmp_path):
    scene = der.load_scene(SQUARE, {"mesh.nodes_per_edge": 12, "states.searches": ["relax"],
                                    "states.seeds": [0], "states.bvp": False})
    sw = der.sweep(scene, {"curvature.out_of_plane": [0.3, 0.5]}, study="states", workers=1,
                   progress=False, out=tmp_path / "s")
    t = sw.table()
    assert sw.completed and sw.failed == 0
    for k in (0.3, 0.5):
        rows = t["curvature.out_of_plane"] == k
        assert rows.sum() == t["n_stable_states"][rows][0] >= 1
        assert (t["state"][rows] == np.arange(rows.sum())).all()
