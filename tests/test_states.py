"""The state atlas (der states): identity rule, deflation, the searches, the files."""
from __future__ import annotations

import json

import numpy as np
import pytest

import der
from der.analysis.identity import (configuration_distance, design_symmetries, same_state,
                                   shape_distance, stacking)
from der.scene import SceneError
from der.solvers.deflation import deflated_newton, deflation
from der.solvers.multilevel import build, relax_scene

from conftest import SCENES


def _scene(name, m=12, **over):
    return der.load_scene(f"{SCENES}/{name}.toml", {"mesh.nodes_per_edge": m,
                                                    "mesh.nodes_per_corner": 4,
                                                    "output.vtk": False, **over})


@pytest.mark.parametrize("name, count, improper_rotations", [
    ("square-I", 8, 0), ("square-II", 8, 2), ("square-slots-90-45", 4, 0),
    ("square-I-reference", 4, 0), ("hexagon-I", 12, 0)])
def test_design_symmetries(name, count, improper_rotations):
    """The group found by energy invariance: D4 for square-I; for square-II (alternating
    curvature) the quarter turns only with the flip of the plane; the chiral 90/45 slots: no
    reflections; the imperfect reference ring: D2."""
    # the reference scene's own path (to 2) is set within what 8 nodes per edge resolve
    ring, model = build(_scene(name, 8, **({"path.to": 0.5} if name.endswith("reference")
                                           else {})))
    syms = design_symmetries(ring, model)
    assert len(syms) == count
    assert np.array_equal(syms[0].nodes, np.arange(ring.n_nodes))  # the identity first
    assert sum(1 for s in syms if not s.reverses and s.improper) == improper_rotations
    if name == "square-slots-90-45":
        assert not any(s.reverses for s in syms)


@pytest.fixture(scope="module")
def square():
    sc = _scene("square-I").with_table("states")
    ring, model, r = relax_scene(sc)
    assert r.converged
    return sc, ring, model, r.state


def test_identity_rule(square):
    """A rigid motion of a state is the same state; its image under a quarter turn of the
    ring (a relabelling) is the same configuration but another state."""
    sc, ring, model, s = square
    thick = max(sc.section.width, sc.section.height) / sc.ring.edge_length
    c, sn = np.cos(0.7), np.sin(0.7)
    R = np.array([[c, -sn, 0], [sn, c, 0], [0, 0, 1.0]]) @ np.array(
        [[1, 0, 0], [0, c, -sn], [0, sn, c]])
    moved = s.x @ R.T + 0.3
    assert same_state(s.x, moved, ring, thick)
    syms = design_symmetries(ring, model)
    quarter = next(g for g in syms if not g.reverses and g.sides == (1, 2, 3, 0))
    img = quarter.image(s.x)
    assert shape_distance(s.x, img) > 0.05          # not congruent without relabelling
    assert not same_state(s.x, img, ring, thick)
    d, k = configuration_distance(s.x, img, syms)
    assert d < 1e-8 and k > 0
    assert stacking(ring, s.x, thick) == stacking(ring, moved, thick)


def test_deflation_operator(square):
    """M blows up at a known state and at its rigid motions; dlog M is the gradient of log M."""
    _, _, _, s = square
    x = s.x + 0.01 * np.sin(np.arange(s.x.size)).reshape(s.x.shape)
    m, g = deflation(x, [s.x], power=2.0, shift=1.0)
    h = 1e-6
    e = np.zeros_like(x)
    e[3, 1] = h
    fd = (np.log(deflation(x + e, [s.x])[0]) - np.log(deflation(x - e, [s.x])[0])) / (2 * h)
    assert abs(fd - g[3, 1]) < 1e-5 * max(1.0, abs(fd))
    near = deflation(s.x + 1e-7, [s.x @ np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]]).T])[0]
    assert near > 1e10


def test_deflated_newton_leaves_the_known_state(square):
    """From a small push off the known state, plain Newton returns to it; deflated Newton
    does not."""
    from der.analysis.stability import stability

    sc, ring, model, s = square
    v = stability(model, s, 1, want_vectors=True).modes[:, 0]
    start = s.moved(0.05 * v / np.abs(v.reshape(-1, 4)[:, :3]).max())
    plain = deflated_newton(model, start, [])
    assert plain.converged and shape_distance(plain.state.x, s.x) < 1e-6
    d = deflated_newton(model, start, [s.x])
    assert d.min_distance > 1e-3  # converged or not, it is away from the known state


def _atlas(name="square-I", **over):
    # 16 nodes per edge: the paths search runs to twice the scene's curvature (1.0), which
    # the mesh resolution guard accepts from 16 nodes per edge
    sc = _scene(name, 16, **{"states.search_nodes_per_edge": 0, **over})
    return der.states(sc, progress=False)


def test_a_state_found_only_by_deflation_is_kept():
    """Relaxation from one seed finds the alternating state, and the symmetry closure its
    image under a quarter turn (the same configuration, another state); deflation from it
    finds the all-up state, which no other search ran here reaches: kept, found_by
    deflation alone."""
    a = _atlas(**{"states.searches": ["relax", "deflation"], "states.seeds": [0],
                  "states.start_modes": ["perturbed"]})
    assert a.status == "completed"
    first = a.states[0]
    assert first.found_by[0] == "relax"
    images = [s for s in a.states if s.configuration == first.configuration and s is not first]
    assert images and all(s.found_by[0] == "symmetry" for s in images)
    only = [s for s in a.states if s.found_by == ["deflation"]]
    assert only, [s.found_by for s in a.states]
    assert all(s.configuration != first.configuration for s in only)
    assert a.reports["deflation"].new >= len(only)


def _same_atlas(a, b):
    thick = max(a.scene.section.width, a.scene.section.height) / a.scene.ring.edge_length
    assert len(a.states) == len(b.states)
    assert a.n_configurations == b.n_configurations
    for s in a.states:
        assert sum(same_state(s.state.x, t.state.x, a.ring, thick) for t in b.states) == 1


def test_two_seeds_same_atlas_relax_and_paths():
    """Seeds 0 and (3, 4): the same states (relaxation and paths searches)."""
    over = {"states.searches": ["relax", "paths"]}
    a = _atlas(**over, **{"states.seeds": [0]})
    b = _atlas(**over, **{"states.seeds": [3, 4]})
    assert a.status == b.status == "completed"
    # alternating, its image, all up (self-contacting), and the stress-free chain's zero-energy
    # state (self-contacting)
    assert len(a.states) == 4
    assert sum(s.energy < 1e-12 for s in a.states) == 1
    _same_atlas(a, b)


@pytest.mark.slow
def test_two_seeds_same_atlas_every_search():
    """Every search, seeds 0 and (3, 4): the same atlas."""
    a = _atlas(**{"states.seeds": [0], "states.budget_s": 600})
    b = _atlas(**{"states.seeds": [3, 4], "states.budget_s": 600})
    assert a.status == b.status == "completed"
    _same_atlas(a, b)
    assert len(a.transitions) > 0


def test_cli_writes_every_file(tmp_path):
    from der.cli import main

    out = tmp_path / "sq"
    rc = main(["-q", "states", f"{SCENES}/square-I.toml", "--out", str(out),
               "--set", "mesh.nodes_per_edge=12", "--set", "states.search_nodes_per_edge=0",
               "--set", 'states.searches=["relax", "bending"]', "--set", "states.seeds=[0]",
               "--set", 'states.start_modes=["perturbed"]',
               "--set", 'states.load_points=["edges"]', "--set", "states.budget_s=60"])
    assert rc == 0
    for f in ("states.csv", "transitions.csv", "candidates.csv", "states.png",
              "transitions.png", "summary.json", "state_0.pvd"):
        assert (out / f).is_file(), f
    s = json.loads((out / "summary.json").read_text())
    assert s["n_stable_states"] >= 2 and s["n_configurations"] >= 1
    assert set(s["coverage"]) == {"relax", "bending", "symmetry"}
    assert s["coverage"]["bending"]["runs"] == s["coverage"]["bending"]["planned"]
    head = (out / "states.csv").read_text().splitlines()[0]
    assert head == ("state,configuration,U_L_GJ,energy_J,min_eig,stacking,self_contact,"
                    "found_by,bvp_U_L_GJ")
    assert "re-converged to the same shape" in s["bvp_status"], s["bvp_status"]
    assert all(x["bvp_U_L_GJ"] is not None for x in s["states"])
    assert len((out / "transitions.csv").read_text().splitlines()) > 1


@pytest.mark.parametrize("key, value", [("states.budget_s", 0), ("states.searches", ["walk"]),
                                        ("states.seeds", [-1]),
                                        ("states.load_points", ["edges", "edges"])])
def test_bad_states_keys(key, value):
    with pytest.raises(SceneError) as e:
        der.load_scene(f"{SCENES}/square-I.toml", {key: value})
    assert key in str(e.value)


def test_registered_for_der_run():
    from der.studies import ORDER, asked_for

    assert ORDER.index("states") == ORDER.index("bending") + 1
    sc = der.load_scene(f"{SCENES}/square-I.toml", {"states.budget_s": 10})
    assert "states" in asked_for(sc)
    assert callable(der.states)


def test_the_search_mesh_is_not_checked_against_the_scenes_own_path_range():
    """square-I-reference has a [path] to 2, which its 20-node search mesh does not resolve;
    the atlas's search runs only to twice the scene's curvature, so the atlas runs."""
    sc = der.load_scene(f"{SCENES}/square-I-reference.toml",
                        {"mesh.nodes_per_edge": 32, "mesh.nodes_per_corner": 6,
                         "output.vtk": False, "states.searches": ["relax"],
                         "states.seeds": [0], "states.bvp": False,
                         "states.search_nodes_per_edge": 20})
    a = der.states(sc, progress=False)
    assert a.status == "completed" and len(a.states) >= 1


@pytest.mark.parametrize("name, closes", [("square-I", True), ("hexagon-I", True),
                                          ("square-II", False), ("square-slots-90-45", False)])
def test_stress_free_chain(name, closes):
    """The chain of rest lengths and rest rotations closes for the type-I designs at 0.5 (their
    zero-energy states: exactly zero energy before any Newton step) and not for square-II or
    the 90/45 slots, where it is only a start."""
    from der.solvers.start import natural_state

    sc = _scene(name)
    ring, model = build(sc)
    s, gap = natural_state(ring, sc.curvature.out_of_plane, sc.curvature.in_plane)
    lengths = np.linalg.norm(np.roll(s.x, -1, axis=0) - s.x, axis=1)
    if closes:
        assert gap < 1e-12 and model.energy(s) < 1e-20
        assert np.allclose(lengths, ring.lbar, rtol=1e-12)
    else:
        assert gap > 0.1 and model.energy(s) > 1.0


def test_transition_images_are_transitions():
    """A snap found from one state, mapped by a design symmetry (bending runs start from one
    state per configuration), is a snap of the image state: a bending run from it with the
    mapped loads and sense releases at the same Theta into the mapped landing (checked on the
    images of releases at minima of U(Theta), which are not ambiguous)."""
    import math

    from der.solvers.atlas import bend_from, build_atlas
    from der.solvers.atlas_transitions import _releases
    from der.solvers.newton import relax

    sc = _scene("square-I", 16, **{"states.search_nodes_per_edge": 0, "states.seeds": [0],
                                   "states.searches": ["relax", "bending"],
                                   "states.start_modes": ["perturbed"],
                                   "states.load_points": ["edges"]}).with_table("states")
    a = build_atlas(sc)
    images = [t for t in a.transitions if t.by_symmetry and t.kind == "minimum"]
    assert images and len({(t.start, t.landing) for t in a.transitions}) > len(
        {(t.start, t.landing) for t in a.transitions if not t.by_symmetry})
    for t in images[:2]:
        path = bend_from(a, a.states[t.start], t.sites, t.direction)
        landings = []
        for i, theta, kind in _releases(path.points):
            r = relax(a.cmodel, path.points[i].state, tol=1e-8, homotopy=())
            if kind == "minimum" and r.converged and abs(theta - t.theta) < 1e-2 * math.pi:
                landings.append(a.known(r.state, coarse=True))
        assert t.landing in landings, (t, landings)
