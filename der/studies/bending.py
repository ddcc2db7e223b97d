"""The bending study (``[bending]``): the cross-sections at two points turned by Theta, the
reaction moment along Theta, and the free equilibria released at its zero-moment points.

Writes ``bend.csv``, ``bending.png``, ``stable_states.csv``, ``stable_state_K.*`` VTK (one per
distinct stable state), ``bend_animation.pvd`` and its summary entries.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from der.studies._base import (Progress, Result, base_summary, cells, column, contact_summary,
                               log, new_axes, progress_enabled, study_scene)

TABLES = ("bending",)
FOLDER = "bending"

COLUMNS = ("theta", "theta_pi", "M_L_GJ", "M_twist_L_GJ", "U_L_GJ", "energy_J", "stable",
           "index", "event")


@dataclass(repr=False)
class BendingPath(Result):
    """A bending path: ``ramp`` (the natural curvature loaded under the loads at Theta = 0),
    ``path`` (the PathResult in Theta, None if the ramp failed), the loaded discrete edges,
    ``released`` (every zero-moment point released and relaxed: ReleasedState records) and
    ``stable_states`` (the distinct stable ones: DistinctState records)."""

    scene: object
    ring: object
    model: object
    ramp: object
    path: object
    edges: tuple
    status: str
    message: str
    released: list = field(default_factory=list)
    stable_states: list = field(default_factory=list)
    contacts: list = field(default_factory=list)
    path_contact: dict | None = None  # with [contact]: distances along the bending path
    wall_time_s: float = 0.0
    study = "bending"

    @property
    def completed(self) -> bool:
        return self.path is not None and self.path.completed

    @property
    def points(self):
        return [] if self.path is None else self.path.points

    def _line(self):
        states = ", ".join(f"{d.energy:.5f}" for d in self.stable_states) or "none"
        return (f"{self.status}, {len(self.points)} points, stable states U L/GJ = {states}, "
                f"{self.wall_time_s:.1f} s")

    def table(self) -> dict:
        pts = self.points
        scale = self.ring.energy_scale
        return {
            "theta": column([p.lam for p in pts]),
            "theta_pi": column([p.lam / math.pi for p in pts]),
            "M_L_GJ": column([p.moment for p in pts]),
            "M_twist_L_GJ": column([p.moment_twist for p in pts]),
            "U_L_GJ": column([p.energy for p in pts]),
            "energy_J": column([p.energy * scale for p in pts]),
            "stable": column([None if p.stable is None else int(p.stable) for p in pts], int),
            "index": column([p.index for p in pts], int),
            "event": np.array([p.event if p.event != "end" else "" for p in pts], dtype=object),
        }

    def states_table(self) -> dict:
        """One row per released zero-moment point (see stable_states.csv)."""
        from der.solvers.release import group_of

        rs = self.released
        return {
            "theta": column([s.theta for s in rs]), "theta_pi": column([s.theta_pi for s in rs]),
            "kind": np.array([s.kind for s in rs], dtype=object),
            "U_L_GJ_loaded": column([s.energy_loaded for s in rs]),
            "free_converged": np.array([s.converged for s in rs], dtype=bool),
            "free_U_L_GJ": column([s.energy for s in rs]),
            "free_stable": np.array([s.stable for s in rs], dtype=object),
            "free_index": column([s.index for s in rs], int),
            "on_top": np.array([s.on_top for s in rs], dtype=object),
            "symmetry_group": column([group_of(self.stable_states, s) for s in rs], int),
            "self_contact": np.array([c.get("self_contact") for c in self.contacts],
                                     dtype=object),
        }

    def plot(self, ax=None, y="U"):
        """U L/GJ (``y="U"``) or the moment M L/GJ (``y="M"``) against Theta/pi on ``ax``, the
        free equilibria (M = 0) marked."""
        from der.output.plots import draw_bending

        ax = new_axes(ax)
        t = self.table()
        t["stable"] = np.where(t["stable"] < 0, np.nan, t["stable"])
        title = f"{self.scene.name}: bending at {self.scene.bending.at} " \
                f"{list(self.scene.bending.points)}"
        if y == "M":
            draw_bending(ax, None, t, title)
        else:
            draw_bending(None, ax, t, title)
        return ax


def compute(scene, progress=None, start=None, stop=None) -> BendingPath:
    """Trace ``scene``'s ``[bending]`` (defaults if it has none; ``start``/``stop`` in radians
    override its range) and release its free equilibria."""
    import time

    from der.solvers.multilevel import build
    from der.solvers.paths import bending_extrema, trace_bending_path
    from der.solvers.release import distinct_stable, release_extrema

    scene = study_scene(scene, "bending", {"bending.from": start, "bending.to": stop})
    spec = scene.bending
    t0 = time.perf_counter()
    ring, model = build(scene)
    bar = Progress(progress_enabled(progress), spec.start, spec.stop, "Θ", "rad",
                   f"{scene.name} bending")
    try:
        ramp, bend, edges = trace_bending_path(scene, ring, model, spec, progress=bar)
    finally:
        bar.close()
    res = BendingPath(scene=scene, ring=ring, model=model, ramp=ramp, path=bend,
                      edges=tuple(edges), status="not_started" if bend is None else bend.status,
                      message=ramp.message if bend is None else bend.message)
    if bend is not None:
        res.released = release_extrema(ring, model, bending_extrema(bend.points))
        res.contacts = [contact_summary(scene, ring, s.state, f" (released at Θ/π = "
                                        f"{s.theta_pi:.4f})") if s.converged else {}
                        for s in res.released]
        res.stable_states = distinct_stable(res.released)
        if model.contact is not None:
            from der.studies.path import contact_along

            scale = ring.energy_scale  # G J / L: the bending angle does not change it
            entries = contact_along(model, [bend], lambda _theta: scale)[0]
            res.path_contact = {k.replace("path_", "bend_", 1): v for k, v in entries.items()}
    res.wall_time_s = time.perf_counter() - t0
    log.info("%s: bending %s", scene.name, res._line())
    return res


def write(res, out) -> dict:
    """bend.csv, bending.png, stable_states.csv, stable_state_K VTK, bend_animation.pvd."""
    from der.output.plots import plot_bending
    from der.studies._files import frame_fields, write_animation, write_state

    scene, spec, ring = res.scene, res.scene.bending, res.ring
    summary = base_summary(scene, ring)
    summary.update({"loaded_edges": list(res.edges), "loaded_at": spec.at,
                    "loaded_points": list(spec.points), "bend_from": spec.start,
                    "bend_to": spec.stop, "ramp_status": res.ramp.status,
                    "ramp_message": res.ramp.message})
    if res.path is None:
        summary.update({"bend_status": "not_started", "bend_message": res.message,
                        "bend_completed": False})
        return summary
    t = res.table()
    out.write_csv("bend.csv", COLUMNS, zip(*(cells(t[c]) for c in COLUMNS)))
    plot_bending(out.path / "bend.csv", out.path / "bending.png",
                 title=f"{scene.name}: bending at {spec.at} {list(spec.points)}")
    st = res.states_table()
    names = list(st)
    out.write_csv("stable_states.csv", names, zip(*(cells(st[c]) for c in names)))
    distinct = []
    for i, d in enumerate(res.stable_states):
        entry = {"U_L_GJ": d.energy, "energy_J": d.energy * ring.energy_scale,
                 "on_top": d.on_top, "theta_pi": d.theta_pi,
                 "self_contact": res.contacts[res.released.index(d.source)].get("self_contact"),
                 "image_of": d.image_of, "group": d.group}
        f = write_state(out, scene, ring, res.model, d.source.state, f"stable_state_{i}",
                        frame_fields(scene, ring, "bending", 0.0, d.energy, True, 0))
        if f:
            entry["file"] = f
        distinct.append(entry)
    summary.update(res.path_contact or {})
    summary.update({
        "bend_status": res.path.status, "bend_message": res.path.message,
        "bend_completed": res.path.completed, "bend_points": len(res.path.points),
        "bend_newton_iterations": res.path.newton_iterations,
        "bend_wall_time_s": res.path.wall_time_s,
        "extrema": [{"theta": s.theta, "theta_pi": s.theta_pi, "U_L_GJ_loaded": s.energy_loaded,
                     "kind": s.kind, "free_converged": s.converged, "free_U_L_GJ": s.energy,
                     "free_stable": s.stable, "free_index": s.index, "on_top": s.on_top,
                     **c} for s, c in zip(res.released, res.contacts)],
        "distinct_stable_states": distinct,
    })
    if spec.animate and scene.output.vtk:
        frames = [(float(i), p.state, frame_fields(scene, ring, "bending", p.lam, p.energy,
                                                    p.stable, p.index))
                  for i, p in enumerate(res.path.points)]
        summary["animation"] = write_animation(out, scene, ring, res.model, frames,
                                               "bend_animation", loaded_edges=res.edges)
    return summary


def line(res) -> str:
    if res.path is None:
        return f"{res.scene.name}: {res.ramp.message}"
    states = ", ".join(f"U L/GJ = {d.energy:.5f} ({d.on_top}"
                       + ("" if d.image_of is None else f", image of {d.image_of}") + ")"
                       for d in res.stable_states)
    return (f"{res.scene.name}: bending {res.path.status}; {len(res.path.points)} points; "
            f"stable states {states or 'none'}; {res.wall_time_s:.1f} s")
