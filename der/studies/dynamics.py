"""The dynamics study (``[dynamics]``): the damped snap of the ring from its perturbed flat state.

Writes ``frames/`` and ``animation.pvd`` (``output.vtk``; timestep = simulated time in s),
``dynamics.csv`` (one row per step), ``dynamics_frames.csv``, ``energy_history.png``, the state
the snap ended in (``dynamics_final_nodes.csv``, ``dynamics_final.*``) and its summary entries.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from der.studies._base import (Result, base_summary, contact_summary, log, new_axes,
                               progress_enabled)

TABLES = ("dynamics",)
FOLDER = ""


@dataclass(repr=False)
class Trajectory(Result):
    """A damped dynamics run. ``history`` rows are (t, U, K, D, dt, Newton iterations) with
    time in units of ``time_scale_s`` and energies in G J / L; ``frames`` are (time s, state,
    elastic J, kinetic J, dissipated J, velocity m/s) at the frame times; ``final`` is the
    state the run ended in, ``polished`` the equilibrium Newton reaches from it (or None)."""

    scene: object
    ring: object
    model: object
    status: str
    message: str
    result: object                     # der.solvers.dynamics.DynamicsResult
    time_scale_s: float
    frames: list = field(default_factory=list)
    polished: object = None
    contact: dict | None = None
    study = "dynamics"

    @property
    def final(self):
        return self.result.integrator.state

    @property
    def end_time_s(self) -> float:
        return self.result.integrator.t * self.time_scale_s

    @property
    def final_energy_UL_GJ(self) -> float:
        return self.result.integrator.elastic

    @property
    def wall_time_s(self) -> float:
        return self.result.wall_time_s

    @property
    def ok(self) -> bool:
        return self.status in ("rest", "end_time")

    def _line(self):
        it = self.result.integrator
        pol = "" if self.polished is None else f" (Newton from there {self.polished.energy:.6f})"
        return (f"{self.status} at t = {self.end_time_s:.4g} s, {it.steps} steps, "
                f"U L/GJ = {it.elastic:.6f}{pol}, {self.wall_time_s:.1f} s")

    def table(self) -> dict:
        """One row per time step, SI: time_s, elastic_J, kinetic_J, dissipated_J, dt_s,
        newton_iters."""
        h = np.array(self.result.history, float).reshape(-1, 6)
        T, E = self.time_scale_s, self.ring.energy_scale
        return {"time_s": h[:, 0] * T, "elastic_J": h[:, 1] * E, "kinetic_J": h[:, 2] * E,
                "dissipated_J": h[:, 3] * E, "dt_s": h[:, 4] * T,
                "newton_iters": h[:, 5].astype(int)}

    def plot(self, ax=None):
        """Elastic, kinetic and dissipated energy (J) against time (s) on ``ax``."""
        from der.output.plots import draw_energy_history

        ax = new_axes(ax)
        t = self.table()
        spec = self.scene.dynamics
        return draw_energy_history(ax, t["time_s"], t["elastic_J"], t["kinetic_J"],
                                   t["dissipated_J"], title=f"{self.scene.name}: dynamics "
                                   f"({spec.scheme}, c = {spec.damping:g}/s)")


def compute(scene, progress=None) -> Trajectory:
    """Integrate ``scene``'s ``[dynamics]`` (defaults if it has none) from the perturbed flat
    ring; the end state is then relaxed by Newton (``polished``) to name the equilibrium."""
    from der.solvers.dynamics import lumped_mass, simulate, start_state, time_scale
    from der.solvers.multilevel import build
    from der.solvers.newton import relax

    scene = scene.with_table("dynamics")
    spec = scene.dynamics
    ring, model = build(scene)
    T = time_scale(ring, scene.material.density)
    mass = lumped_mass(ring, scene.section)
    E = ring.energy_scale
    frames = []

    def on_frame(it):
        v = it.v.reshape(-1, 4)[:, :3] * (ring.L / T)
        frames.append((it.t * T, it.state.copy(), it.elastic * E, it.kinetic * E,
                       it.dissipated * E, v))

    res = simulate(model, mass, start_state(scene, ring), spec, T, on_frame,
                   progress=progress_enabled(progress))
    if res.status == "interrupted":  # Ctrl-C: no result, and no folder that looks complete
        raise KeyboardInterrupt
    traj = Trajectory(scene=scene, ring=ring, model=model, status=res.status,
                      message=res.message, result=res, time_scale_s=T, frames=frames)
    if res.status != "interrupted":
        tol = scene.relax.tol if scene.relax is not None else 1e-8
        pol = relax(model, res.integrator.state, tol=tol, max_iter=200, homotopy=())
        traj.polished = pol if pol.converged else None
        traj.contact = contact_summary(scene, ring, res.integrator.state, " (end of the snap)")
        if res.min_distance is not None:  # with contact: over every step of the run
            traj.contact.update({
                "min_edge_distance_all_steps_m": res.min_distance * ring.L,
                "min_edge_distance_all_steps_over_thickness":
                    res.min_distance * ring.L / scene.contact.thickness,
                "min_edge_distance_time_s": res.min_distance_t,
                "first_contact_time_s": res.first_contact_t})
    log.info("%s: dynamics %s", scene.name, traj._line())
    return traj


def write(traj, out) -> dict:
    """Frames, CSVs, the energy plot and the end state; returns the summary entries."""
    from der.output.plots import plot_energy_history
    from der.studies._files import frame_fields, write_animation, write_state

    scene, ring, spec = traj.scene, traj.ring, traj.scene.dynamics
    res, it, T, E = traj.result, traj.result.integrator, traj.time_scale_s, ring.energy_scale
    summary = base_summary(scene, ring)
    if scene.output.vtk and traj.frames:
        frames = [(t, st, frame_fields(scene, ring, "time", t, u / E), {"velocity": v})
                  for t, st, u, _, _, v in _increasing(traj.frames)]
        summary["dynamics_animation"] = write_animation(out, scene, ring, traj.model, frames,
                                                        "animation")
    t = traj.table()
    out.write_csv("dynamics.csv", list(t), zip(*(t[c].tolist() for c in t)))
    out.write_csv("dynamics_frames.csv", ["frame", "time_s", "elastic_J", "kinetic_J",
                                          "dissipated_J"],
                  [(i, f[0], f[2], f[3], f[4]) for i, f in enumerate(traj.frames)])
    plot_energy_history(t["time_s"], t["elastic_J"], t["kinetic_J"], t["dissipated_J"],
                        out.path / "energy_history.png",
                        title=f"{scene.name}: dynamics ({spec.scheme}, c = {spec.damping:g}/s)")
    out.write_csv("dynamics_final_nodes.csv", ["x", "y", "z"], (it.state.x * ring.L).tolist())
    f = write_state(out, scene, ring, traj.model, it.state, "dynamics_final",
                    frame_fields(scene, ring, "time", traj.end_time_s, it.elastic))
    sim_s = traj.end_time_s
    summary.update({
        "dynamics_status": res.status, "dynamics_message": res.message,
        "dynamics_scheme": spec.scheme, "dynamics_time_scale_s": T,
        "dynamics_damping_per_s": spec.damping, "dynamics_steps": it.steps,
        "dynamics_rejected_steps": it.rejected,
        "dynamics_newton_iterations": it.newton_iterations,
        "dynamics_rest_newton_iterations": res.rest_polish_iterations,
        "dynamics_shifted_steps": it.shifted_steps, "dynamics_wall_time_s": res.wall_time_s,
        "dynamics_end_time_s": sim_s, "dynamics_frames": res.frames,
        "dynamics_simulated_s_per_wall_s": sim_s / res.wall_time_s if res.wall_time_s else None,
        "initial_energy_J": it.initial_total * E, "final_elastic_J": it.elastic * E,
        "final_kinetic_J": it.kinetic * E, "dissipated_J": it.dissipated * E,
        "viscous_dissipated_J": it.viscous * E, "numerical_dissipated_J": it.numerical * E,
        "energy_drift_J": it.drift * E,
        "energy_drift_relative": it.drift / it.initial_total if it.initial_total else 0.0,
        "dynamics_final_energy_UL_GJ": it.elastic,
        "dynamics_final_file": f,
        "interrupted": res.status == "interrupted",
    })
    if traj.contact:
        summary.update({f"dynamics_{k}": v for k, v in traj.contact.items()})
    if traj.polished is not None:
        pol = traj.polished
        summary["dynamics_polished_energy_UL_GJ"] = pol.energy
        summary["dynamics_polish_iterations"] = pol.iterations
        summary["dynamics_final_energy_rel_error"] = (it.elastic - pol.energy) / abs(pol.energy)
    return summary


def _increasing(frames):
    """Frames with strictly increasing times (a rest frame may repeat the last time)."""
    out = []
    for f in frames:
        if not out or f[0] > out[-1][0]:
            out.append(f)
    return out


def line(traj) -> str:
    it = traj.result.integrator
    pol = "" if traj.polished is None else f" (Newton from there: {traj.polished.energy:.6f})"
    rate = f" ({traj.end_time_s / traj.wall_time_s:.3g} simulated s per wall s)" \
        if traj.wall_time_s else ""
    return (f"{traj.scene.name}: dynamics {traj.status} at t = {traj.end_time_s:.4g} s, "
            f"{it.steps} steps ({it.rejected} rejected), {traj.result.frames} frames, "
            f"U L/GJ = {it.elastic:.6f}{pol}, {traj.wall_time_s:.1f} s{rate}")
