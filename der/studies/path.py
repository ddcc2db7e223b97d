"""The path study (``[path]``): equilibria along a scene parameter, stability at every point,
folds and branch points, and the branches followed from them.

Writes ``path.csv``, ``energy_path.png``, ``path_animation.pvd`` (``path.animate`` and
``output.vtk``: one frame per point of the main path, timestep = point number, the parameter in
each frame's field data) and its summary entries.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from der.studies._base import (Progress, Result, base_summary, cells, column, log, new_axes,
                               param_label, progress_enabled, study_scene, warn)

TABLES = ("path",)
FOLDER = "path"

COLUMNS = ("param", "U_L_GJ", "energy_J", "stable", "index", "min_eig", "event", "branch",
           "segment", "t_param", "newton")


@dataclass
class Event:
    """A fold or branch point of a path (refined), in the path's parameter."""

    kind: str               # "fold" | "branch"; with contact "contact" (the first point with
    #                         a pair within the barrier's reach d + dhat) | "self_contact" (the
    #                         first below (1 - 1e-3) d: the rods pass through each other)
    param: float            # the event point's; with ``bracket``, the monitor's zero by the
    #                         secant between the two equilibria that bracket it last
    energy_UL_GJ: float
    energy_J: float
    branch: int             # 0 the main path, k the k-th followed branch
    refined: bool = True    # False: kept at its step's end, the refinement's correctors failing
    bracket: tuple | None = None  # (lo, hi): the parameter of those two equilibria, when the
    #                               refinement ended with its correctors failing round the zero
    #                               (at a branch point, where the bordered matrix is singular)


@dataclass(repr=False)
class Path(Result):
    """An equilibrium path: ``segments[0]`` the main path, then one per followed branch (each a
    :class:`der.solvers.continuation.PathResult` whose points hold their states)."""

    scene: object
    ring: object
    model: object
    param: str
    start: float
    stop: float
    segments: list
    status: str
    message: str
    wall_time_s: float = 0.0
    parameter: object = None  # der.solvers.continuation's parameter: the model at each value
    events: list = field(default_factory=list)
    contact: dict | None = None  # with [contact]: distances along the path (contact_along)
    study = "path"

    @property
    def completed(self) -> bool:
        return self.status == "completed"

    @property
    def points(self):
        """Every point of the main path and the followed branches, in table order."""
        return [p for r in self.segments for p in r.points]

    @property
    def folds(self):
        return [e for e in self.events if e.kind == "fold"]

    @property
    def branch_points(self):
        return [e for e in self.events if e.kind == "branch"]

    @property
    def newton_iterations(self) -> int:
        """Newton iterations of the whole path: the main path and its branches are runs of one
        continuation, whose count each segment records so far (the last segment's is the
        total; a sum counted the main path once per branch)."""
        return max((r.newton_iterations for r in self.segments), default=0)

    def _line(self):
        return (f"{self.param} {self.start:g} -> {self.stop:g}, {self.status}, "
                f"{len(self.points)} points, {len(self.folds)} folds, "
                f"{len(self.branch_points)} branch points, {len(self.segments) - 1} branches "
                f"followed, {self.wall_time_s:.1f} s")

    def table(self) -> dict:
        rows = [(seg, p) for seg, r in enumerate(self.segments) for p in r.points]
        scale = (self.parameter.energy_scale if self.parameter is not None
                 else lambda lam: self.ring.energy_scale)  # per point along a section key
        return {
            "param": column([p.lam for _, p in rows]),
            "U_L_GJ": column([p.energy for _, p in rows]),
            "energy_J": column([p.energy * scale(p.lam) for _, p in rows]),
            "stable": column([None if p.stable is None else int(p.stable) for _, p in rows], int),
            "index": column([p.index for _, p in rows], int),
            "min_eig": column([p.min_eig for _, p in rows]),
            "event": np.array([p.event if p.event != "end" else "" for _, p in rows], dtype=object),
            "branch": column([p.branch for _, p in rows], int),
            "segment": column([seg for seg, _ in rows], int),
            "t_param": column([p.t_lam for _, p in rows]),
            "newton": column([p.newton for _, p in rows], int),
        }

    def plot(self, ax=None, reference=None):
        """U L/GJ along the path on ``ax`` (stable solid, unstable dashed, events marked);
        ``reference``: an overlay (a CSV path or columns ``param``, ``U_L_GJ``)."""
        from der.output.plots import draw_energy_path

        ax = new_axes(ax)
        t = self.table()
        t["stable"] = np.where(t["stable"] < 0, np.nan, t["stable"])
        return draw_energy_path(ax, t, param_label=param_label(self.param), reference=reference,
                                title=f"{self.scene.name}: U L/GJ along {self.param}")


def compute(scene, progress=None, param=None, start=None, stop=None) -> Path:
    """Trace ``scene``'s ``[path]`` (defaults if it has none; ``param``, ``start``, ``stop``
    override its keys)."""
    import time

    from der.solvers.continuation import MODEL_PARAMS, CurvatureParameter, ModelParameter
    from der.solvers.multilevel import build
    from der.solvers.paths import trace_model_path, trace_parameter_path

    scene = study_scene(scene, "path", {"path.param": param, "path.from": start,
                                        "path.to": stop})
    spec = scene.path
    t0 = time.perf_counter()
    ring, model = build(scene)
    bar = Progress(progress_enabled(progress), spec.start, spec.stop, param_label(spec.param),
                   "", f"{scene.name} path")
    steps = dict(ds=spec.ds, ds_min=spec.ds_min, ds_max=spec.ds_max,
                 max_points=spec.max_points, stability=spec.stability, progress=bar)
    try:
        if spec.param in MODEL_PARAMS:  # the model rebuilt along the path
            results = trace_model_path(scene, spec.param, spec.start, spec.stop, **steps)
            # in the key's own units: the points' parameter values are the key's
            parameter = ModelParameter(scene, spec.param, scale=1.0, model=model)
        else:
            results = trace_parameter_path(scene, ring, model, spec.param, spec.start,
                                           spec.stop, **steps)
            parameter = CurvatureParameter(model, spec.param, (scene.curvature.out_of_plane,
                                                               scene.curvature.in_plane))
    finally:
        bar.close()
    main = results[0]
    events = [_event(p, parameter) for r in results for p in r.points
              if p.event in ("fold", "branch")]
    loose = [e for e in events if not e.refined]
    if loose:
        warn(f"{scene.name}: {len(loose)} event(s) located only to their step, the refinement's "
             "correctors failing beside them (" + ", ".join(
                 f"{e.kind} at {spec.param} = {e.param:.6g}" for e in loose) + "); "
             "refined: false in summary.json")
    path = Path(scene=scene, ring=ring, model=model, param=spec.param, start=spec.start,
                stop=spec.stop, segments=results, status=main.status, message=main.message,
                wall_time_s=time.perf_counter() - t0, parameter=parameter, events=events)
    if model.contact is not None:
        path.contact, contact_events = contact_along(model, results, parameter.energy_scale)
        path.events += contact_events
    log.info("%s: path %s", scene.name, path._line())
    return path


def contact_along(model, results, energy_scale):
    """With contact: the smallest segment distance over every point of every segment, the
    first point of each segment whose pairs come within the barrier's reach (``contact``) and
    the first below ``(1 - 1e-3) d`` (``self_contact``); ``energy_scale(param)`` is G J / L in J
    at a parameter value. Returns (summary dict, events)."""
    from der.studies._base import CONTACT_SLACK

    c = model.contact
    best, where, events = np.inf, None, []
    for k, r in enumerate(results):
        seen = set()
        for p in r.points:
            d = float(c.min_distance(p.state.x)[0])
            if d < best:
                best, where = d, (float(p.lam), k)
            for kind, below in (("contact", d < c.d + c.dhat),
                                ("self_contact", d < (1 - CONTACT_SLACK) * c.d)):
                if below and kind not in seen:
                    seen.add(kind)
                    events.append(Event(kind, float(p.lam), float(p.energy),
                                        float(p.energy) * energy_scale(p.lam), p.branch))
    out = {"path_min_edge_distance_over_thickness": best / c.d,
           "path_min_edge_distance_param": None if where is None else where[0],
           "path_min_edge_distance_segment": None if where is None else where[1],
           "path_contact_points": [{"kind": e.kind, "param": e.param, "U_L_GJ": e.energy_UL_GJ,
                                    "branch": e.branch} for e in events]}
    return out, events


def _event(p, parameter):
    """The :class:`Event` of the path point ``p``: at its secant estimate when it has one."""
    lam = p.lam if p.event_lam is None else p.event_lam
    energy = float(p.energy if p.event_energy is None else p.event_energy)
    return Event(p.event, float(lam), energy, energy * parameter.energy_scale(lam), p.branch,
                 not p.unrefined, p.event_bracket)


def _event_entry(e):
    return {"param": e.param, "U_L_GJ": e.energy_UL_GJ, "energy_J": e.energy_J,
            "branch": e.branch, "refined": e.refined,
            "bracket": None if e.bracket is None else list(e.bracket)}


def summary_entries(path) -> dict:
    results = path.segments
    main = results[0]
    extra = path.contact or {}
    return {**extra,
        "path_param": path.param, "path_from": path.start, "path_to": path.stop,
        "path_status": main.status, "path_message": main.message,
        "path_completed": main.completed, "path_points": len(path.points),
        "path_newton_iterations": path.newton_iterations,
        "path_wall_time_s": sum(r.wall_time_s for r in results),
        "branches_followed": len(results) - 1,
        "folds": [_event_entry(e) for e in path.folds],
        "branch_points": [_event_entry(e) for e in path.branch_points],
        "branch_status": [{"branch": i + 1, "status": r.status, "message": r.message}
                          for i, r in enumerate(results[1:])],
    }


def write(path, out) -> dict:
    """path.csv, energy_path.png, path_animation.pvd; returns the summary."""
    from der.output.plots import plot_energy_path
    from der.studies._files import frame_fields, write_animation

    scene = path.scene
    summary = base_summary(scene, path.ring)
    summary.update(summary_entries(path))
    t = path.table()
    out.write_csv("path.csv", COLUMNS, zip(*(cells(t[c]) for c in COLUMNS)))
    reference = _reference(scene)
    if path.points:  # a path that could not start has a table but nothing to draw
        plot_energy_path(out.path / "path.csv", out.path / "energy_path.png",
                         param_label=param_label(path.param), reference=reference,
                         title=f"{scene.name}: U L/GJ along {path.param}")
    if reference is not None:
        summary["path_reference"] = str(reference)
    if scene.path.animate and scene.output.vtk and path.segments[0].points:
        par = path.parameter  # the frames' model and units at their parameter value
        frames = [(float(i), p.state, frame_fields(
                      scene, path.ring, path.param, p.lam, p.energy, p.stable, p.index,
                      energy_scale=None if par is None else par.energy_scale(p.lam)))
                  for i, p in enumerate(path.segments[0].points)]
        summary["animation"] = write_animation(
            out, scene, path.ring, path.model, frames, "path_animation",
            model_at=None if par is None else lambda f: par.model_at(f["param"]),
            units_at=None if par is None else lambda f: (par.edge_length(f["param"]),
                                                         par.energy_scale(f["param"])))
    return summary


def _reference(scene):
    """The scene's ``path.reference`` overlay (a CSV file, relative to the scene file), if any."""
    ref = scene.path.reference
    if not ref:
        return None
    from pathlib import Path as _P

    p = _P(ref)
    if not p.is_absolute():
        p = _P(scene.source).resolve().parent / p
    return p if p.is_file() else None


def line(path) -> str:
    """The CLI's line: the main path's status, the counts, and every followed branch that
    neither completed nor returned (its status and where it stopped)."""
    main = path.segments[0]
    stopped = [f"branch {i} {r.status} at {path.param} = {r.points[-1].lam:.6g}"
               for i, r in enumerate(path.segments[1:], 1)
               if r.status not in ("completed", "returned") and r.points]
    return (f"{path.scene.name}: path {main.status} ({main.message}); {len(path.points)} points, "
            f"{len(path.folds)} folds, {len(path.branch_points)} branch points, "
            f"{len(path.segments) - 1} branches followed"
            + "".join(f" ({s})" for s in stopped) + ", "
            f"{sum(r.wall_time_s for r in path.segments):.1f} s")
