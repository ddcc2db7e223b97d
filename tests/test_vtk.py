"""VTK output: .vtu blocks grouped by .pvd files, read by pyvista, stock meshio and our reader."""
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from der.output.frames import (
    RingFrame,
    frame_from_state,
    material_curvatures,
    synthetic_frame,
)
from der.output.vtk import (
    AnimationWriter,
    read_frame,
    read_pvd,
    read_pvd_blocks,
    write_pvd,
    write_state,
)
from der.output.vtk_blocks import edge_tangents, strip_corners

FIELDS = {"scene": "square-I", "param_name": "curvature.out_of_plane", "param": 0.5,
          "U_L_GJ": 5.2869, "stable": False, "index": 2, "note": ""}


@pytest.fixture(params=["twisted_circle", "figure_eight"])
def frame(request):
    f = synthetic_frame(request.param, n=40, seed=3, time=0.25, fields=FIELDS)
    f.point_data["temperature"] = np.linspace(0, 1, f.n_nodes)
    f.cell_data["stretch"] = np.random.default_rng(1).normal(size=(f.n_nodes, 2))
    f.loaded[[3, 17]] = 1
    return f


NODE = {"node", "arclength", "curvature", "kappa_1", "kappa_2", "kappa_bar_1", "kappa_bar_2",
        "twist"}
EDGE = {"energy_density", "edge_index", "loaded", "d1", "d2"}


def _node_values(f):
    return {"node": np.arange(f.n_nodes), "arclength": f.arclength, "curvature": f.curvature,
            "kappa_1": f.kappa[:, 0], "kappa_2": f.kappa[:, 1], "kappa_bar_1": f.kappa_bar[:, 0],
            "kappa_bar_2": f.kappa_bar[:, 1], "twist": f.twist, **f.point_data}


def _edge_values(f):
    return {"energy_density": f.energy_density, "edge_index": f.edge_index, "loaded": f.loaded,
            "d1": f.d1, "d2": f.d2, **f.cell_data}


def test_frame_rejects_bad_shapes():
    f = synthetic_frame(n=10)
    with pytest.raises(ValueError, match="d1"):
        RingFrame(0.0, f.nodes, f.d1[:-1], f.d2, f.edge_index, f.energy_density, f.curvature,
                  f.twist, f.width, f.height)
    with pytest.raises(ValueError, match="extra"):
        RingFrame(0.0, f.nodes, f.d1, f.d2, f.edge_index, f.energy_density, f.curvature,
                  f.twist, f.width, f.height, point_data={"x": np.zeros(3)})
    with pytest.raises(ValueError, match="kappa"):
        RingFrame(0.0, f.nodes, f.d1, f.d2, f.edge_index, f.energy_density, f.curvature,
                  f.twist, f.width, f.height, kappa=np.zeros((10, 3)))
    with pytest.raises(TypeError, match="field"):
        synthetic_frame(n=10, fields={"param": [1.0, 2.0]})


def test_state_files(frame, tmp_path):
    pvd = write_state(tmp_path, "final", frame)
    assert pvd == tmp_path / "final.pvd"
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "final.pvd", "final_centreline.vtu", "final_strip.vtu"]
    root = ET.parse(pvd).getroot()
    sets = [d.attrib for d in root.iter("DataSet")]
    assert [(d["part"], d["name"], d["file"]) for d in sets] == [
        ("0", "centreline", "final_centreline.vtu"), ("1", "strip", "final_strip.vtu")]
    assert {float(d["timestep"]) for d in sets} == {0.25}
    assert read_pvd_blocks(pvd) == [(0.25, {"centreline": tmp_path / "final_centreline.vtu",
                                            "strip": tmp_path / "final_strip.vtu"})]


def test_pyvista_reads_the_blocks(frame, tmp_path):
    pv = pytest.importorskip("pyvista")
    n = frame.n_nodes
    pvd = write_state(tmp_path, "s", frame)
    line = pv.read(tmp_path / "s_centreline.vtu")
    assert line.n_points == n and line.n_cells == n
    assert set(line.celltypes) == {pv.CellType.LINE}
    np.testing.assert_array_equal(line.points, frame.nodes)
    np.testing.assert_array_equal(line.cell_connectivity.reshape(-1, 2),
                                  np.c_[np.arange(n), (np.arange(n) + 1) % n])
    assert set(line.point_data) == NODE | {"temperature"}
    assert set(line.cell_data) == EDGE | {"stretch"}
    for k, v in _node_values(frame).items():
        np.testing.assert_array_equal(line.point_data[k], v)
    for k, v in _edge_values(frame).items():
        np.testing.assert_array_equal(line.cell_data[k], v)
    # Integrate Variables on the centreline gives the energy in J
    length = np.linalg.norm(np.roll(frame.nodes, -1, 0) - frame.nodes, axis=1)
    assert line.integrate_data()["energy_density"][0] == pytest.approx(
        (frame.energy_density * length).sum(), rel=1e-12)

    strip = pv.read(tmp_path / "s_strip.vtu")
    assert strip.n_points == 4 * n and strip.n_cells == 4 * n
    assert set(strip.celltypes) == {pv.CellType.QUAD}
    np.testing.assert_array_equal(strip.points, strip_corners(frame).reshape(-1, 3))
    for k, v in _edge_values(frame).items():
        np.testing.assert_array_equal(strip.cell_data[k], np.repeat(v, 4, axis=0))
    np.testing.assert_array_equal(strip.cell_data["face"], np.tile(np.arange(4), n))
    np.testing.assert_array_equal(strip.point_data["twist"], np.repeat(frame.twist, 4))

    for mesh, block in ((line, "centreline"), (strip, "strip")):
        fd = mesh.field_data
        assert bytes(fd["block"]).decode() == block
        assert bytes(fd["scene"]).decode() == "square-I"
        assert "energy_density" in bytes(fd["units"]).decode()
        assert fd["TimeValue"][0] == 0.25 and fd["param"][0] == 0.5 and fd["index"][0] == 2

    mb = pv.read(pvd)                                   # the state as ParaView sees it
    assert isinstance(mb, pv.MultiBlock) and mb.n_blocks == 2
    assert mb[0].n_cells == n and mb[1].n_cells == 4 * n


def test_stock_meshio_reads_every_file(frame, tmp_path):
    meshio = pytest.importorskip("meshio")
    n = frame.n_nodes
    write_state(tmp_path, "final", frame)
    with AnimationWriter(tmp_path, name="path_animation") as w:
        for i in range(2):
            w.add(synthetic_frame(n=12, time=float(i), fields={"scene": "x", "stable": True}))
    files = sorted(tmp_path.rglob("*.vtu"))
    assert len(files) == 6
    for path in files:
        m = meshio.read(path)
        assert m.field_data["TimeValue"].shape == (1,)
        assert bytes(m.field_data["scene"]).decode() in ("square-I", "x")
    m = meshio.read(tmp_path / "final_centreline.vtu")
    assert [c.type for c in m.cells] == ["line"] and len(m.cells[0].data) == n
    np.testing.assert_array_equal(m.points, frame.nodes)
    np.testing.assert_array_equal(m.cell_data["energy_density"][0], frame.energy_density)
    np.testing.assert_array_equal(m.cell_data["d2"][0], frame.d2)
    np.testing.assert_array_equal(m.point_data["kappa_2"], frame.kappa[:, 1])
    assert bytes(m.field_data["note"]).decode() == ""           # an empty string survives
    assert m.field_data["stable"].dtype == np.int8 and m.field_data["stable"][0] == 0
    m = meshio.read(tmp_path / "final_strip.vtu")
    assert [c.type for c in m.cells] == ["quad"] and len(m.cells[0].data) == 4 * n
    np.testing.assert_array_equal(m.cell_data["loaded"][0], np.repeat(frame.loaded, 4))


@pytest.mark.parametrize("which", ["final.pvd", "final_centreline.vtu", "final_strip.vtu"])
def test_read_frame_round_trip(frame, tmp_path, which):
    write_state(tmp_path, "final", frame)
    back = read_frame(tmp_path / which)
    for name in ("nodes", "d1", "d2", "edge_index", "energy_density", "curvature", "twist",
                 "kappa", "kappa_bar", "arclength", "loaded"):
        np.testing.assert_array_equal(getattr(back, name), getattr(frame, name))
    assert (back.time, back.width, back.height) == (frame.time, frame.width, frame.height)
    assert back.fields == FIELDS
    assert type(back.fields["stable"]) is bool and type(back.fields["index"]) is int
    np.testing.assert_array_equal(back.point_data["temperature"], frame.point_data["temperature"])
    np.testing.assert_array_equal(back.cell_data["stretch"], frame.cell_data["stretch"])


def test_centreline_only(tmp_path):
    f = synthetic_frame(n=12)
    pvd = write_state(tmp_path, "c", f, strip=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.pvd", "c_centreline.vtu"]
    assert len(list(ET.parse(pvd).getroot().iter("DataSet"))) == 1
    np.testing.assert_array_equal(read_frame(pvd).nodes, f.nodes)


def test_reserved_field_names_are_refused(tmp_path):
    with pytest.raises(ValueError, match="clash"):
        write_state(tmp_path, "x", synthetic_frame(n=12, fields={"TimeValue": 1.0}))


def _signed_volume(points, tris):
    a, b, c = points[tris[:, 0]], points[tris[:, 1]], points[tris[:, 2]]
    return np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6


def test_strip_is_a_closed_outward_tube_of_the_right_volume(tmp_path):
    pv = pytest.importorskip("pyvista")
    f = synthetic_frame("twisted_circle", n=200, turns=2.0, width=4e-3, height=1e-3)
    write_state(tmp_path, "f", f)
    strip = pv.read(tmp_path / "f_strip.vtu")
    edges = strip.extract_surface(algorithm="dataset_surface").extract_feature_edges(
        boundary_edges=True, non_manifold_edges=True, feature_edges=False, manifold_edges=False)
    assert edges.n_cells == 0                          # watertight, manifold
    quads = strip.cell_connectivity.reshape(-1, 4)
    # twisted quads are not planar: either diagonal biases the volume at first order in the
    # twist per edge, their mean is the bilinear surface's volume to second order
    vol = 0.5 * (_signed_volume(strip.points, quads[:, [0, 1, 2, 3, 0, 2]].reshape(-1, 3))
                 + _signed_volume(strip.points, quads[:, [0, 1, 3, 1, 2, 3]].reshape(-1, 3)))
    length = np.linalg.norm(np.roll(f.nodes, -1, 0) - f.nodes, axis=1).sum()
    assert vol > 0                                     # outward-oriented
    assert vol == pytest.approx(f.width * f.height * length, rel=3e-3)


def test_strip_corners_mitre_a_sharp_corner():
    """At a 90 deg in-plane corner the section keeps its full width on both edges."""
    t, h = 0.02, 0.005
    a = np.linspace(0, 1, 5, endpoint=False)
    corners = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    xy = np.vstack([c + a[:, None] * (corners[(k + 1) % 4] - c) for k, c in enumerate(corners)])
    nodes = np.c_[xy, np.zeros(len(xy))]
    tan = edge_tangents(nodes)
    d1 = np.tile([0.0, 0.0, 1.0], (len(nodes), 1))
    d2 = np.cross(tan, d1)
    f = RingFrame(0.0, nodes, d1, d2, np.repeat(np.arange(4), 5), np.ones(20), np.zeros(20),
                  np.zeros(20), t, h)
    c = strip_corners(f)
    off = c - nodes[:, None, :]
    for edge in (np.roll(np.arange(20), 1), np.arange(20)):      # edge before and after node
        w = np.einsum("ikj,ij->ik", off, d2[edge])
        np.testing.assert_allclose(np.abs(w), t / 2, rtol=1e-12)
        np.testing.assert_allclose(np.abs(np.einsum("ikj,ij->ik", off, d1[edge])), h / 2)


def test_animation_writer(tmp_path):
    pv = pytest.importorskip("pyvista")
    times = [0.0, 0.1, 0.25, 0.5, 1.0]
    with AnimationWriter(tmp_path) as w:
        for t in times:
            w.add(synthetic_frame(n=16, time=t))
    assert len(w) == 5 and w.path == tmp_path / "animation.pvd"
    entries = read_pvd(w.path)
    assert [e[0] for e in entries] == times
    assert [e[1] for e in entries] == [tmp_path / "frames" / f"frame_{i:04d}_centreline.vtu"
                                       for i in range(5)]
    assert sorted(p.name for p in (tmp_path / "frames").iterdir()) == sorted(
        f"frame_{i:04d}_{b}.vtu" for i in range(5) for b in ("centreline", "strip"))
    reader = pv.get_reader(w.path)
    assert reader.time_values == times
    reader.set_active_time_value(0.25)
    mb = reader.read()
    assert mb.n_blocks == 2
    assert [bytes(b.field_data["block"]).decode() for b in mb] == ["centreline", "strip"]
    assert mb[0].field_data["TimeValue"][0] == 0.25
    with pytest.raises(RuntimeError, match="closed"):
        w.add(synthetic_frame(n=16, time=2.0))


@pytest.mark.parametrize("bad", [0.5, 0.25, float("nan")])
def test_pvd_timesteps_increase_strictly(tmp_path, bad):
    w = AnimationWriter(tmp_path, name="a")
    w.add(synthetic_frame(n=12, time=0.0))
    w.add(synthetic_frame(n=12, time=0.5))
    with pytest.raises(ValueError, match="timestep"):
        w.add(synthetic_frame(n=12, time=bad))
    assert len(w) == 2 and [t for t, _ in read_pvd(w.path)] == [0.0, 0.5]
    assert len(list((tmp_path / "a_frames").iterdir())) == 4          # nothing written
    with pytest.raises(ValueError, match="timestep"):
        write_pvd(tmp_path / "b.pvd", [(0.5, "x.vtu"), (bad, "y.vtu")])
    assert not (tmp_path / "b.pvd").exists()


def test_path_animation_plays_in_file_order(tmp_path):
    """Along a path with a fold the parameter turns back; the timestep is the frame index and
    the parameter rides along as field data, so playback follows the path."""
    pv = pytest.importorskip("pyvista")
    params = [0.1, 0.3, 0.5, 0.45, 0.3, 0.35]
    with AnimationWriter(tmp_path, name="path_animation") as w:
        for i, p in enumerate(params):
            w.add(synthetic_frame(n=12, time=i, fields={"param_name": "curvature.out_of_plane",
                                                          "param": p}))
    reader = pv.get_reader(w.path)
    assert reader.time_values == list(range(len(params)))
    seen = []
    for k in range(reader.number_time_points):
        reader.set_active_time_point(k)
        block = reader.read()[0]
        seen.append(block.field_data["param"][0])
    assert seen == params
    assert [read_frame(p).fields["param"] for _, p in read_pvd(w.path)] == params


def test_interrupted_animation_leaves_valid_pvd(tmp_path):
    pv = pytest.importorskip("pyvista")
    w = AnimationWriter(tmp_path, name="path_animation", strip=False)
    with pytest.raises(KeyboardInterrupt):
        for i in range(10):
            if i == 3:
                raise KeyboardInterrupt
            w.add(synthetic_frame(n=16, time=float(i)))
    pvd = tmp_path / "path_animation.pvd"
    root = ET.parse(pvd).getroot()                      # well-formed XML
    assert len(root.findall("Collection/DataSet")) == 3
    assert pv.get_reader(pvd).time_values == [0.0, 1.0, 2.0]
    assert sorted(p.name for p in (tmp_path / "path_animation_frames").iterdir()) == \
        [f"frame_{i:04d}_centreline.vtu" for i in range(3)]


def test_frame_from_state_quantities(build):
    """Energy density integrates to the model's energy; curvatures in the kernel's convention
    (their residuals against the natural ones give the bending and twisting energy)."""
    from der.model.rod import RodState
    from der.solvers.start import perturbed_state

    scene, ring, model = build("square-I", "mesh.nodes_per_edge=6")
    state = perturbed_state(ring, 1, 1e-2)
    assert isinstance(state, RodState)
    f = frame_from_state(ring, model, state, 3.0, scene.section, fields={"scene": scene.name},
                         loaded_edges=[2, 5])
    es, eb, et, _, _ = model.energy_parts(state)
    assert f.fields["U_L_GJ"] == pytest.approx(es + eb + et, rel=1e-14)
    assert f.fields["energy_J"] == pytest.approx((es + eb + et) * ring.energy_scale, rel=1e-14)
    assert f.fields["scene"] == scene.name and f.time == 3.0
    length = np.linalg.norm(np.roll(f.nodes, -1, 0) - f.nodes, axis=1)
    assert (f.energy_density * length).sum() == pytest.approx(f.fields["energy_J"], rel=1e-12)
    vl = ring.vlen * ring.L
    r = np.column_stack([(f.kappa - f.kappa_bar) * vl[:, None], f.twist * vl])
    bend_twist = 0.5 * np.einsum("ia,iab,ib->", r, ring.S, r)
    assert bend_twist == pytest.approx(eb + et, rel=1e-10)
    np.testing.assert_allclose(f.kappa_bar * vl[:, None], model.kbar, rtol=1e-14)
    # off the rigid joints the two edges' frames nearly agree and |kappa| = |kb| / l
    smooth = np.einsum("ij,ij->i", np.roll(f.d2, 1, axis=0), f.d2) > 0.99
    assert 0 < (~smooth).sum() <= 4
    np.testing.assert_allclose(np.hypot(*f.kappa.T)[smooth], f.curvature[smooth], rtol=1e-6)
    assert np.flatnonzero(f.loaded).tolist() == [2, 5]
    assert f.arclength[0] == 0 and np.all(np.diff(f.arclength) > 0)
    # the default kappa of a frame without one is the same formula with current lengths
    np.testing.assert_allclose(material_curvatures(f.nodes, f.d1, f.d2, vl), f.kappa)


def test_writing_imports_neither_vtk_nor_pyvista(tmp_path):
    code = (
        "import sys\n"
        "from der.output.frames import synthetic_frame\n"
        "from der.output.vtk import AnimationWriter, write_state, read_frame\n"
        f"folder = {str(tmp_path)!r}\n"
        "write_state(folder, 'final', synthetic_frame(n=12, fields={'scene': 's'}))\n"
        "with AnimationWriter(folder) as w:\n"
        "    for i in range(3):\n"
        "        w.add(synthetic_frame(n=12, time=i))\n"
        "read_frame(w.path)\n"
        "heavy = [m for m in ('pyvista', 'vtk', 'vtkmodules', 'meshio') if m in sys.modules]\n"
        "assert not heavy, heavy\n")
    subprocess.run([sys.executable, "-c", code], check=True)
    assert (tmp_path / "animation.pvd").exists() and (tmp_path / "final.pvd").exists()


def test_output_modules_import_light():
    code = ("import sys, der.output.vtk, der.output.render, der.output.plots, der.output.frames\n"
            "heavy = [m for m in ('pyvista', 'vtk', 'vtkmodules', 'matplotlib', 'meshio', 'PIL')"
            " if m in sys.modules]\n"
            "assert not heavy, heavy\n")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_path_and_bending_animations_from_the_studies(tmp_path):
    """The studies' animations: timestep = frame index, the parameter and the stability of each
    path point as field data, the loaded edges marked on the bending frames."""
    import csv
    import json

    import der
    from der.scene import scene_from_dict

    def run_path(scene, out):
        der.path(scene, progress=False).save(out)

    def run_bending(scene, out):
        der.bend(scene, progress=False).save(out)

    scenes = Path(__file__).resolve().parents[1] / "scenes"
    base = der.load_scene(scenes / "square-I.toml", ["mesh.nodes_per_edge=16"])
    data = dict(base.data, path={"param": "curvature.out_of_plane", "from": 0.5, "to": 1.0,
                                 "max_points": 6},
                bending={"max_points": 4})
    scene = scene_from_dict(data, base.name, base.source)
    run_path(scene, tmp_path / "p")
    entries = read_pvd(tmp_path / "p" / "path_animation.pvd")
    with open(tmp_path / "p" / "path.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [t for t, _ in entries] == list(range(len(entries))) and len(entries) >= 5
    frames = [read_frame(p) for _, p in entries]
    assert [f.fields["param"] for f in frames] == [float(r["param"]) for r in rows[:len(frames)]]
    assert {f.fields["param_name"] for f in frames} == {"curvature.out_of_plane"}
    assert [f.fields["index"] for f in frames] == [int(r["index"]) for r in rows[:len(frames)]]
    assert all(f.fields["scene"] == "square-I" and not f.loaded.any() for f in frames)

    run_bending(scene, tmp_path / "b")
    summary = json.loads((tmp_path / "b" / "summary.json").read_text())
    frames = [read_frame(p) for _, p in read_pvd(tmp_path / "b" / "bend_animation.pvd")]
    assert frames and {f.fields["param_name"] for f in frames} == {"bending"}
    for f in frames:
        assert np.flatnonzero(f.loaded).tolist() == sorted(summary["loaded_edges"])
