"""The study layer: ``der run`` runs every study table a scene has, and the scene keys accept
only what the solvers implement."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import der
from der.scene.schema import BVP_PARAMS, PATH_PARAMS, SCHEMA
from der.studies import ORDER, asked_for, registry

ROOT = Path(__file__).resolve().parents[1]
SQUARE = ROOT / "scenes" / "square-I.toml"

EVERY_STUDY = """
[ring]
sides = 4
edge_length = 0.2
[section]
width = 2e-3
height = 0.5e-3
[material]
E = 200e9
nu = 0.3
[curvature]
out_of_plane = 0.3
[mesh]
nodes_per_edge = 12
[relax]
[stability]
n_eigs = 4
[dynamics]
end_time = 0.004
frames = 3
[path]
to = 0.35
from = 0.3
[bending]
to = 0.3
animate = false
[states]
searches = ["relax"]
seeds = [0]
start_modes = ["perturbed"]
[bvp]
to = 0.1
max_points = 200
[compare]
nodes_per_edge = [10, 12]
[output]
vtk = false
"""


def der_cmd(*args, cwd):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "der", *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


def test_der_run_runs_every_study_table(tmp_path):
    scene = tmp_path / "every.toml"
    scene.write_text(EVERY_STUDY)
    proc = der_cmd("run", scene, "--out", tmp_path / "out", cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = tmp_path / "out"
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["studies"]) == list(ORDER)
    assert all(s["status"] in ("converged", "completed", "rest", "end_time", "ok")
               for s in summary["studies"].values()), summary["studies"]
    for f in ("final_nodes.csv", "lowest_mode.csv", "dynamics.csv", "energy_history.png",
              "dynamics_final_nodes.csv", "path/path.csv", "path/energy_path.png",
              "bending/bend.csv", "bending/stable_states.csv", "states/states.csv",
              "states/states.png", "states/transitions.png", "bvp/bvp_path.csv",
              "compare/compare.csv", "compare/summary.json"):
        assert (out / f).is_file(), f
    for line in ("U L/GJ =", "dynamics", "path completed", "bending", "stable state", "BVP",
                 "compare"):
        assert line in proc.stdout, line


def test_der_run_quiet_prints_nothing(tmp_path):
    proc = der_cmd("-q", "run", SQUARE, "--set", "mesh.nodes_per_edge=12", "--set",
                   "output.vtk=false", "--out", tmp_path / "q", cwd=tmp_path)
    assert proc.returncode == 0 and proc.stdout == "" and proc.stderr == ""
    assert (tmp_path / "q" / "summary.json").is_file()


def test_summary_records_the_command_and_versions(tmp_path):
    proc = der_cmd("run", SQUARE, "--set", "mesh.nodes_per_edge=12", "--set",
                   "output.vtk=false", "--out", tmp_path / "v", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    s = json.loads((tmp_path / "v" / "summary.json").read_text())
    assert s["command"].startswith("der run ") and "mesh.nodes_per_edge=12" in s["command"]
    assert set(s["versions"]) == {"der", "numpy", "scipy", "numba"}


# a short range of each key, in its own units (the section and material keys have no 0)
PATH_RANGES = {"section.height": (0.5e-3, 0.55e-3), "section.width": (2e-3, 2.2e-3),
               "material.nu": (0.3, 0.35), "ring.edge_length": (0.2, 0.22)}


@pytest.mark.parametrize("param", PATH_PARAMS)
def test_every_accepted_path_param_is_continuable(param):
    scene = der.load_scene(SQUARE, {"mesh.nodes_per_edge": 12, "output.vtk": False,
                                    "curvature.out_of_plane": 0.0})
    start, stop = PATH_RANGES.get(param, (0.0, 0.05))
    p = der.path(scene, param=param, start=start, stop=stop, progress=False)
    assert p.completed, (param, p.status, p.message)
    assert p.points[-1].lam == pytest.approx(stop)


@pytest.mark.parametrize("param", BVP_PARAMS)
def test_every_accepted_bvp_param_is_continuable(param):
    scene = der.load_scene(SQUARE, {"bvp.param": param, "bvp.to": 0.05})
    assert der.bvp(scene, progress=False).status == "converged"


def test_path_and_bvp_params_refuse_what_the_solvers_do_not_do():
    for key in ("path.param", "bvp.param"):
        with pytest.raises(der.SceneError, match=f"{key}: must be one of"):
            der.load_scene(SQUARE, {key: "mesh.nodes_per_edge"})


def test_registry_order_and_tables():
    reg = registry()
    assert list(reg) == list(ORDER)
    for name, mod in reg.items():
        assert callable(mod.compute) and callable(mod.write) and callable(mod.line)
        assert all(t in SCHEMA for t in mod.TABLES)
    scene = der.load_scene(SQUARE)
    assert asked_for(scene) == ["relax"]


def test_schema_and_docs_list_the_same_keys():
    proc = subprocess.run([sys.executable, "-m", "der", "schema"], capture_output=True,
                          text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    schema = json.loads(proc.stdout)
    keys = {f"{t}.{k}" for t, v in schema["properties"].items() if "properties" in v
            for k in v["properties"]} | {"description"}
    docs = (ROOT / "docs" / "scenes.md").read_text()
    import re
    documented = set(re.findall(r"^\| `(\w+(?:\.\w+)?)`", docs, flags=re.M))
    assert keys == documented, (sorted(keys - documented), sorted(documented - keys))


def test_default_run_imports_neither_vtk_nor_pyvista_and_meshio_reads_its_frames(tmp_path):
    code = (
        "import sys\n"
        "from der import cli\n"
        f"rc = cli.main(['-q', 'run', {str(SQUARE)!r}, '--set', 'mesh.nodes_per_edge=12',"
        f" '--out', {str(tmp_path / 'r')!r}])\n"
        "assert rc == 0, rc\n"
        "print(sorted(m for m in ('vtk', 'pyvista', 'vtkmodules') if m in sys.modules))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"
    import meshio

    files = sorted((tmp_path / "r").glob("*.vtu"))
    assert {f.name for f in files} == {"final_centreline.vtu", "final_strip.vtu"}
    for f in files:
        mesh = meshio.read(f)       # stock meshio: no registration
        assert len(mesh.points) >= 48


def test_bvp_time_budget_is_a_status():
    scene = der.load_scene(SQUARE, {"bvp.to": 2.0, "bvp.time_budget_s": 1e-3})
    res = der.bvp(scene, progress=False)
    assert res.status == "not_converged" and "time budget" in res.message


def test_edge_length_path_frames_are_drawn_at_their_own_length(tmp_path):
    """Along ``ring.edge_length`` each animation frame is in metres at its own L (the ring's
    perimeter 4 L at that value) with its own G J / L in ``energy_J``, as path.csv has it."""
    import csv

    import numpy as np

    from der.output.vtk import read_frame, read_pvd

    scene = der.load_scene(SQUARE, {"mesh.nodes_per_edge": 12, "curvature.out_of_plane": 0.3})
    p = der.path(scene, param="ring.edge_length", start=0.2, stop=0.3, progress=False)
    assert p.completed, p.message
    out = p.save(tmp_path / "p")
    steps = read_pvd(out / "path_animation.pvd")
    rows = list(csv.DictReader(open(out / "path.csv")))
    assert len(steps) == len(rows) == len(p.points)
    for k in (0, len(steps) // 2, len(steps) - 1):
        fr = read_frame(steps[k][1])
        L = float(rows[k]["param"])  # in metres
        perimeter = np.linalg.norm(np.roll(fr.nodes, -1, axis=0) - fr.nodes, axis=1).sum()
        assert perimeter == pytest.approx(4 * L, rel=1e-6)
        assert float(fr.fields["energy_J"]) == pytest.approx(float(rows[k]["energy_J"]),
                                                             rel=1e-9)
    assert float(rows[-1]["param"]) == pytest.approx(0.3)


def test_path_newton_iterations_count_the_main_path_once():
    """The main path and its branches are runs of one continuation, each segment recording the
    count so far: the study's total is the last segment's (a sum counted the main path again
    for every branch), at least the iterations of its points' own correctors."""
    import der

    s = der.load_scene(ROOT / "scenes" / "square-I.toml",
                       {"mesh.nodes_per_edge": 20, "output.vtk": False})
    p = der.path(s, start=0.0, stop=0.5, progress=False)
    counts = [r.newton_iterations for r in p.segments]
    assert len(counts) >= 2 and counts == sorted(counts)
    assert p.newton_iterations == counts[-1] < sum(counts)
    assert p.newton_iterations >= sum(pt.newton for pt in p.points)
