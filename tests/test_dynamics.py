"""Implicit dynamics and dynamic relaxation (der.solvers.dynamics), on coarse type-I squares.

Tolerances: energies are U L / (G J) (about 15 at the start, 5 at rest). A step's energy
balance is exact up to the Newton tolerance (increments below 1e-10), so the books close to
1e-8 over a run; monotone decrease is checked per step to 1e-10 (round-off of U ~ 10).
"""
import json
import math
from dataclasses import replace

import numpy as np
import pytest

from der.solvers import dynamics as dyn
from der.solvers.newton import relax


@pytest.fixture(scope="module")
def square12(build):
    scene, ring, model = build("square-I", "mesh.nodes_per_edge=12")
    return scene, ring, model


def _integrator(scene, ring, model, **kw):
    mass = dyn.lumped_mass(ring, scene.section)
    T = dyn.time_scale(ring, scene.material.density)
    opts = dict(scheme="implicit-midpoint", damping=0.0, dt=2e-3, dt_min=1e-9, dt_max=0.05)
    opts.update(kw)
    return dyn.Integrator(model, mass, dyn.start_state(scene, ring), **opts), T


def test_mass_and_time_scale(square12):
    scene, ring, model = square12
    m = dyn.lumped_mass(ring, scene.section).reshape(-1, 4)
    assert m[:, 0].sum() == pytest.approx(4.0)          # ring length / L, in rho A L
    t, h = scene.section.width, scene.section.height
    assert m[:, 3].sum() == pytest.approx(4.0 * (t * t + h * h) / (12 * ring.L ** 2))
    T = dyn.time_scale(ring, 7850.0)
    assert T == pytest.approx(ring.L ** 2 * math.sqrt(7850 * t * h / ring.stiff.GJ))


def test_start_is_inextensible(square12):
    scene, ring, model = square12
    s = dyn.start_state(scene, ring)
    le = np.linalg.norm(np.roll(s.x, -1, axis=0) - s.x, axis=1)
    assert np.abs(le / ring.lbar - 1).max() < 1e-12
    assert np.ptp(s.x[:, 2]) > 1e-3          # the perturbation is kept


def _run(it, n):
    totals = [it.elastic + it.kinetic]
    for _ in range(n):
        st = it.step()
        assert st.ok, st.reason
        totals.append(it.elastic + it.kinetic)
    return np.array(totals)


@pytest.mark.parametrize("scheme", ["implicit-midpoint", "backward-euler"])
def test_damped_energy_never_increases(square12, scheme):
    scene, ring, model = square12
    it, T = _integrator(scene, ring, model, scheme=scheme, damping=10.0 * 0.048)
    tot = _run(it, 120)
    assert np.all(np.diff(tot) <= 1e-10 * tot[0])
    assert tot[-1] < tot[0] - 1.0              # it really moved and lost energy
    assert abs(it.drift) < 1e-8 * tot[0]       # viscous + numerical dissipation close the books
    assert it.viscous > 0 and it.numerical >= -1e-12


def test_undamped_midpoint_conserves_energy(square12):
    """The energy-consistent midpoint (alpha 1/2 on every dof) without damping: U + K constant
    to 1e-8 relative, whatever the step size."""
    scene, ring, model = square12
    it, T = _integrator(scene, ring, model, twist_alpha=0.5, position_alpha=0.5, dt=1e-3)
    tot = _run(it, 80)
    assert it.elastic < tot[0] - 0.5            # energy went from elastic to kinetic
    assert np.abs(tot - tot[0]).max() < 1e-8 * tot[0]
    assert it.numerical == pytest.approx(0.0, abs=1e-14)


def test_damped_run_polishes_to_newton_equilibrium(square12):
    """A damped run's end state, polished by Newton, is the equilibrium Newton reaches from it
    (1e-6 relative), and, with critical-ish damping, the one Newton reaches from the start."""
    scene, ring, model = square12
    spec = replace(scene.dynamics or _default_spec(), end_time=0.4, damping=50.0, frames=2,
                   scheme="backward-euler", dt=1e-4, dt_max=1e-2, max_steps=5000)
    T = dyn.time_scale(ring, scene.material.density)
    res = dyn.simulate(model, dyn.lumped_mass(ring, scene.section), dyn.start_state(scene, ring),
                       spec, T)
    assert res.status in ("end_time", "rest")
    U = res.integrator.elastic
    pol = relax(model, res.integrator.state, tol=1e-8, homotopy=())
    assert pol.converged
    assert abs(U - pol.energy) < 1e-6 * pol.energy
    newton = relax(model, dyn.start_state(scene, ring), tol=1e-8)
    assert abs(pol.energy - newton.energy) < 1e-6 * newton.energy


def _default_spec():
    from der.scene.specs import DynamicsSpec

    return DynamicsSpec(end_time=1.0, dt=1e-4, dt_min=1e-9, dt_max=1e-2, damping=10.0,
                        ke_tol=1e-12, max_steps=100000, frames=100, scheme="implicit-midpoint")


def test_dynamic_relax_matches_newton(square12):
    scene, ring, model = square12
    from der.solvers.start import perturbed_state

    start = perturbed_state(ring, 0, 1e-3)
    r = dyn.dynamic_relax(model, start, scene, tol=1e-8, max_iter=200)
    n = relax(model, start, tol=1e-8)
    assert r.converged, r.message
    assert abs(r.energy - n.energy) < 1e-6 * n.energy
    assert r.iterations > len([h for h in r.history if len(h) == 4]) - 1
    assert "dynamic relaxation" in r.message


# ----------------------------------------------------------------------------- run_dynamics


def _scene(build, *extra):
    scene, ring, model = build("square-I", "mesh.nodes_per_edge=12", "dynamics.end_time=0.03",
                               "dynamics.frames=6", "dynamics.damping=50.0", *extra)
    return scene, ring


def _run_scene(scene, ring, tmp_path):
    """What ``der run`` does for [dynamics]: compute, save; (exit code, summary, folder)."""
    from der.studies import dynamics

    traj = dynamics.compute(scene, progress=False)
    out = traj.save(tmp_path / "out")
    summary = json.loads((out / "summary.json").read_text())
    return (0 if traj.ok else 1), summary, out


def test_run_dynamics_writes_results(build, tmp_path):
    scene, ring = _scene(build)
    code, summary, out = _run_scene(scene, ring, tmp_path)
    assert code == 0
    for f in ("animation.pvd", "dynamics.csv", "dynamics_frames.csv", "energy_history.png"):
        assert (out / f).is_file(), f
    from der.output.vtk import read_pvd

    entries = read_pvd(out / "animation.pvd")
    assert len(entries) == 6 == summary["dynamics_frames"]
    times = [t for t, _ in entries]
    assert times == pytest.approx(np.linspace(0, 0.03, 6), rel=1e-9, abs=1e-12)
    import meshio

    mesh = meshio.read(entries[-1][1])
    assert "velocity" in mesh.point_data
    rows = np.genfromtxt(out / "dynamics.csv", delimiter=",", names=True)
    assert rows.dtype.names == ("time_s", "elastic_J", "kinetic_J", "dissipated_J", "dt_s",
                                "newton_iters")
    assert len(rows) == summary["dynamics_steps"] + 1
    total = rows["elastic_J"] + rows["kinetic_J"] + rows["dissipated_J"]
    assert np.abs(total - total[0]).max() < 1e-7 * total[0]
    for key in ("dynamics_steps", "dynamics_rejected_steps", "dynamics_wall_time_s",
                "dynamics_end_time_s", "final_kinetic_J", "energy_drift_J", "dissipated_J",
                "dynamics_final_energy_UL_GJ"):
        assert key in summary, key
    assert summary["dynamics_end_time_s"] == pytest.approx(0.03)
    assert summary["interrupted"] is False
    json.loads((out / "summary.json").read_text())


def test_run_dynamics_budget_exhausted(build, tmp_path):
    scene, ring = _scene(build, "dynamics.max_steps=3")
    code, summary, out = _run_scene(scene, ring, tmp_path)
    assert code == 1
    assert summary["dynamics_status"] == "max_steps"
    assert "step budget" in summary["dynamics_message"]
    assert summary["dynamics_steps"] == 3


def test_run_dynamics_ends_in_its_own_final_state(build, tmp_path):
    """The end of the snap has its own files and contact flag, beside the relaxation's."""
    scene, ring = _scene(build)
    code, summary, out = _run_scene(scene, ring, tmp_path)
    x = np.genfromtxt(out / "dynamics_final_nodes.csv", delimiter=",", names=True)
    assert len(x) == ring.n_nodes
    assert (out / summary["dynamics_final_file"]).is_file()
    assert "dynamics_self_contact" in summary and "dynamics_min_edge_distance_m" in summary


def test_run_dynamics_interrupted(build, tmp_path, monkeypatch):
    """Ctrl-C during the dynamics: KeyboardInterrupt reaches the caller (the CLI exits 130) and
    no results folder is written."""
    from der.studies import dynamics

    scene, ring = _scene(build)
    calls = {"n": 0}
    real = dyn.Integrator.step

    def step(self, *a, **k):
        calls["n"] += 1
        if calls["n"] > 12:
            raise KeyboardInterrupt
        return real(self, *a, **k)

    monkeypatch.setattr(dyn.Integrator, "step", step)
    with pytest.raises(KeyboardInterrupt):
        dynamics.compute(scene, progress=False)
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- at rest


@pytest.fixture(scope="module")
def snap12(build):
    return build("square-I-snap", "mesh.nodes_per_edge=12")


def _snap(scene, ring, model, **kw):
    spec = replace(scene.dynamics, frames=2, **kw)
    T = dyn.time_scale(ring, scene.material.density)
    res = dyn.simulate(model, dyn.lumped_mass(ring, scene.section),
                       dyn.start_state(scene, ring), spec, T)
    return res, T


@pytest.mark.parametrize("scheme, max_steps", [("implicit-midpoint", 1800),
                                               ("backward-euler", 600)])
def test_snap_ends_at_rest_not_at_end_time(snap12, scheme, max_steps):
    """The shipped snap (ke_tol 1e-10, damping 50/s) at 12 nodes per edge, run to 5 s: it ends
    at rest at ~0.6 s (the energy left to dissipate, resolved kinetic plus elastic above the
    equilibrium, below ke_tol), so its steps do not grow with end_time (before: the midpoint's
    end-point kinetic energy, carrying the stiff modes' sawtooth, never fell below ~1e-7 and the
    run went on to end_time, ~3900 steps), and in the state Newton reaches from the start."""
    scene, ring, model = snap12
    res, T = _snap(scene, ring, model, scheme=scheme, end_time=5.0)
    it = res.integrator
    assert res.status == "rest", res.message
    assert res.message.startswith("at rest at t = ")
    assert 0.1 < it.t * T < 1.0
    assert it.steps < max_steps
    pol = relax(model, it.state, tol=1e-8, homotopy=())
    newton = relax(model, dyn.start_state(scene, ring), tol=1e-8)
    assert pol.converged and abs(pol.energy - newton.energy) < 1e-6 * newton.energy
    # at rest: what the steps resolve is within ke_tol of the equilibrium
    left = it.resolved_kinetic + abs(model.energy(it.resolved_state()) - pol.energy)
    assert left < scene.dynamics.ke_tol
    assert abs(it.drift) < 1e-8 * it.initial_total
    if scheme == "implicit-midpoint":   # the sawtooth the rest test looks through
        assert it.kinetic > 100 * it.resolved_kinetic


def test_rest_needs_the_elastic_energy_too(snap12):
    """Backward Euler's heavy numerical damping brings the kinetic energy below ke_tol while the
    ring still creeps towards its equilibrium: the run goes on until the elastic energy above
    the equilibrium is below ke_tol too."""
    scene, ring, model = snap12
    res, T = _snap(scene, ring, model, scheme="backward-euler", end_time=5.0)
    t_k = next(t for t, U, K, *_ in res.history[1:] if K < scene.dynamics.ke_tol)
    assert res.integrator.t > 1.2 * t_k


@pytest.mark.slow
def test_shipped_snap_comes_to_rest(build):
    """scenes/square-I-snap.toml as shipped (50 nodes per edge, to 0.8 s): at rest at ~0.6 s, in
    the alternating state (polished U L/GJ = 5.286877), the books closed."""
    scene, ring, model = build("square-I-snap")
    res, T = _snap(scene, ring, model)
    it = res.integrator
    assert res.status == "rest", res.message
    assert 0.3 < it.t * T < 0.75
    pol = relax(model, it.state, tol=1e-8, homotopy=())
    assert pol.energy == pytest.approx(5.286877, abs=1e-6)
    assert abs(it.drift) < 1e-8 * it.initial_total
