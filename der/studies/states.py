"""The state atlas (``[states]``): every stable state of the ring the searches reach, told apart
by the identity rule, and the snaps between them (docs/states.md).

Writes ``states.csv`` (one row per stable state), ``transitions.csv``, ``candidates.csv`` (every
candidate of every search, kept or not), ``state_K`` VTK per state, ``states.png`` (a gallery:
matplotlib centrelines, or the renders when ``output.render`` is on), ``transitions.png`` (the
graph) and ``summary.json`` with ``n_stable_states``, ``n_configurations`` and the coverage.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from der.studies._base import Result, base_summary, cells, column, log, new_axes, warn

TABLES = ("states",)
FOLDER = "states"

COLUMNS = ("state", "configuration", "U_L_GJ", "energy_J", "min_eig", "stacking",
           "self_contact", "found_by", "bvp_U_L_GJ")
TRANSITION_COLUMNS = ("start", "load", "direction", "theta", "theta_pi", "kind", "landing",
                      "barrier_U_L_GJ", "barrier_J", "by_symmetry")

BVP_PENDING = ("not run: states.bvp = false (der.studies.states.cross_check re-converges each "
               "state on the full-ring BVP when it is true)")


@dataclass(repr=False)
class StateAtlas(Result):
    """The atlas: ``states`` (AtlasState: ``id``, ``state``, ``energy``, ``min_eig``,
    ``stacking``, ``configuration``, ``found_by``, ...), ``transitions`` (Transition),
    ``candidates`` (every candidate, kept or not), ``reports`` (search name -> SearchReport)
    and ``symmetries`` (the design's symmetry group)."""

    scene: object
    ring: object
    model: object
    states: list
    transitions: list
    candidates: list
    reports: dict
    symmetries: list
    status: str
    message: str
    bvp_status: str = BVP_PENDING
    wall_time_s: float = 0.0
    study = "states"

    @property
    def ok(self) -> bool:
        """The searches ran (to their end, or until the time budget: see ``coverage()``)."""
        return self.status in ("completed", "budget")

    @property
    def n_stable_states(self) -> int:
        return len(self.states)

    @property
    def n_configurations(self) -> int:
        return len({s.configuration for s in self.states})

    def _line(self):
        return (f"{_count(self.n_stable_states, 'stable state')} in "
                f"{_count(self.n_configurations, 'configuration')}, "
                f"{_count(len(self.transitions), 'transition')}, {self.status}, "
                f"{self.wall_time_s:.1f} s")

    def table(self) -> dict:
        s = self.states
        scale = self.ring.energy_scale
        return {
            "state": column([a.id for a in s], int),
            "configuration": column([a.configuration for a in s], int),
            "U_L_GJ": column([a.energy for a in s]),
            "energy_J": column([a.energy * scale for a in s]),
            "min_eig": column([a.min_eig for a in s]),
            "stacking": np.array([a.stacking for a in s], dtype=object),
            "self_contact": np.array([a.self_contact for a in s], dtype=bool),
            "found_by": np.array([" ".join(a.found_by) for a in s], dtype=object),
            "bvp_U_L_GJ": column([a.bvp_energy for a in s]),
        }

    def transitions_table(self) -> dict:
        t = self.transitions
        scale = self.ring.energy_scale
        return {
            "start": column([x.start for x in t], int),
            "load": np.array([x.load for x in t], dtype=object),
            "direction": np.array(["+" if x.direction > 0 else "-" for x in t], dtype=object),
            "theta": column([x.theta for x in t]),
            "theta_pi": column([x.theta / math.pi for x in t]),
            "kind": np.array([x.kind for x in t], dtype=object),
            "landing": column([x.landing for x in t], int),
            "barrier_U_L_GJ": column([x.barrier for x in t]),
            "barrier_J": column([x.barrier * scale for x in t]),
            "by_symmetry": column([x.by_symmetry for x in t], int),
        }

    def coverage(self) -> dict:
        """Per search: status, runs planned and done, candidates, converged, stable, new."""
        return {name: {k: getattr(r, k) for k in ("status", "planned", "runs", "failed",
                                                  "candidates", "converged", "stable", "new",
                                                  "wall_time_s", "note")}
                for name, r in self.reports.items()}

    def graph_edges(self):
        """One arrow per (start, landing): the transition of lowest barrier, its label."""
        best = {}
        for t in self.transitions:
            k = (t.start, t.landing)
            if k not in best or t.barrier < best[k][0].barrier:
                best[k] = (t, sum(1 for u in self.transitions if (u.start, u.landing) == k))
        return [(t.start, t.landing, f"{t.load} {'+' if t.direction > 0 else '-'}\n"
                 f"ΔU={t.barrier:.3g}" + (f" ({n} ways)" if n > 1 else ""))
                for t, n in best.values()]

    def plot(self, ax=None):
        """U L/GJ of every state against its index, coloured by configuration."""
        ax = new_axes(ax)
        t = self.table()
        ax.scatter(t["state"], t["U_L_GJ"], c=t["configuration"], cmap="tab10")
        ax.set_xlabel("state")
        ax.set_ylabel("U L/GJ")
        ax.set_title(f"{self.scene.name}: {self._line()}", fontsize=9)
        return ax


def _count(n, what):
    return f"{n} {what}" + ("" if n == 1 else "s")


def compute(scene, progress=None) -> StateAtlas:
    """Search ``scene``'s stable states as its ``[states]`` table says (defaults if none)."""
    from der.solvers.atlas import build_atlas

    scene = scene.with_table("states")
    t0 = time.perf_counter()
    atlas = build_atlas(scene, progress=_bar(progress, scene))
    budget = any(r.status == "budget" for r in atlas.reports.values())
    status = "completed" if not budget else "budget"
    msg = ("every search ran to its end" if not budget else
           f"the time budget ({scene.states.budget_s:g} s) stopped "
           + ", ".join(n for n, r in atlas.reports.items() if r.status == "budget"))
    res = StateAtlas(scene=scene, ring=atlas.ring, model=atlas.model, states=atlas.states,
                     transitions=atlas.transitions, candidates=atlas.candidates,
                     reports=atlas.reports, symmetries=atlas.syms,
                     status=status if atlas.states else "no_state", message=msg)
    if scene.states.bvp:
        cross_check(res, deadline=t0 + 0.97 * scene.states.budget_s)
    res.wall_time_s = time.perf_counter() - t0
    n_contact = sum(a.self_contact for a in res.states)
    if n_contact and scene.contact is not None:
        log.info("%s: %d of %d stable states are in contact (a pair within the barrier's "
                 "reach; self_contact in states.csv)", scene.name, n_contact, len(res.states))
    elif n_contact:
        warn(f"{scene.name}: {n_contact} of {len(res.states)} stable states touch or pass "
             "through themselves (self_contact in states.csv); the model has no contact, so "
             "they are not physical")
    log.info("%s: states %s", scene.name, res._line())
    return res


def cross_check(res: StateAtlas, deadline=None) -> None:
    """Re-converge each state on the full-ring BVP started from its DER shape and fill
    ``bvp_energy`` (``bvp_U_L_GJ``): the one call to change when der.bvp's full-ring
    re-convergence lands. Failures are statuses, never exceptions; states left when the
    ``deadline`` (perf_counter time) has passed are "not run"."""
    from der.analysis.compare import bvp_problem
    from der.studies.compare import _seeded_bvp

    try:
        problem = bvp_problem(res.scene)
    except Exception as e:  # the BVP does not model this ring: a status
        res.bvp_status = f"not available for this ring: {e}"
        return
    from der.analysis.compare import shape_error

    tol = res.scene.bvp.tol if res.scene.bvp else 1e-5
    done = 0
    for a in res.states:
        if deadline is not None and time.perf_counter() > deadline:
            a.bvp_status = "not run: the time budget was spent"
            continue
        try:
            sol, dt = _seeded_bvp(problem, res.ring, res.model, a.state, tol)
            if not getattr(sol, "success", False):
                a.bvp_status = f"not converged: {getattr(sol, 'message', '')}"
                continue
            gap = shape_error(sol, res.ring, a.state)
        except Exception as e:  # numerical trouble is a status, never an exception
            a.bvp_status = f"failed: {type(e).__name__}: {e}"
            continue
        if gap > 0.05:
            a.bvp_status = (f"converged to another shape (largest node distance {gap:.3g} L, "
                            f"U L/GJ = {float(sol.U):.6g})")
            continue
        a.bvp_energy = float(sol.U)
        a.bvp_status = f"converged (shape within {gap:.2g} L, {dt:.2f} s)"
        done += 1
    res.bvp_status = (f"der.studies.compare._seeded_bvp ({problem.model} model): {done} of "
                      f"{len(res.states)} states re-converged to the same shape")


def _bar(progress, scene):
    from der.studies._base import counter

    bar = counter(progress, len(scene.states.searches), f"{scene.name} states", "search")
    if bar is None:
        return None

    def step(name, atlas):
        bar.set_postfix_str(f"{name}: {len(atlas.states)} states", refresh=False)
        bar.update(0)
    return step


# ---------------------------------------------------------------------- files

def write(res, out) -> dict:
    """states.csv, transitions.csv, candidates.csv, state_K VTK, states.png, transitions.png."""
    from der.studies._files import frame_fields, write_state

    scene, ring = res.scene, res.ring
    t = res.table()
    out.write_csv("states.csv", COLUMNS, zip(*(cells(t[c]) for c in COLUMNS)))
    tt = res.transitions_table()
    out.write_csv("transitions.csv", TRANSITION_COLUMNS,
                  zip(*(cells(tt[c]) for c in TRANSITION_COLUMNS)))
    cand = ("search", "detail", "status", "U_L_GJ", "index", "state", "new")
    out.write_csv("candidates.csv", cand, [
        (c.search, c.detail, c.status, "" if c.energy is None else c.energy,
         "" if c.index is None else c.index, "" if c.state_id is None else c.state_id, c.new)
        for c in res.candidates])
    files = []
    for a in res.states:
        f = write_state(out, scene, ring, res.model, a.state, f"state_{a.id}",
                        frame_fields(scene, ring, "state", a.id, a.energy, True, 0))
        files.append(f)
    _pictures(res, out, files)
    summary = base_summary(scene, ring)
    summary.update({
        "states_status": res.status, "states_message": res.message,
        "n_stable_states": res.n_stable_states, "n_configurations": res.n_configurations,
        "n_transitions": len(res.transitions), "wall_time_s": res.wall_time_s,
        "budget_s": scene.states.budget_s,
        "search_nodes_per_edge": scene.states.search_nodes_per_edge or scene.mesh.nodes_per_edge,
        "design_symmetries": len(res.symmetries),
        "coverage": res.coverage(), "bvp_status": res.bvp_status,
        "states": [{"state": a.id, "configuration": a.configuration, "U_L_GJ": a.energy,
                    "energy_J": a.energy * ring.energy_scale, "min_eig": a.min_eig,
                    "stacking": a.stacking, "self_contact": a.self_contact,
                    "min_edge_distance_over_L": a.min_edge_distance, "found_by": a.found_by,
                    "bvp_U_L_GJ": a.bvp_energy, "bvp_status": a.bvp_status, "file": f}
                   for a, f in zip(res.states, files)],
    })
    return summary


def _label(a):
    return f"state {a.id}: U L/GJ = {a.energy:.4f}\nconfiguration {a.configuration}" + (
        ", self-contact" if a.self_contact else "")


def _pictures(res, out, files):
    from der.output.atlas import gallery_png, tiles_or_none, transitions_png

    scene = res.scene
    pos = [a.state.x for a in res.states]
    labels = [_label(a) for a in res.states]
    title = f"{scene.name}: {res._line()}"
    tiles = tiles_or_none(out.path, files, labels, title) if scene.output.render else None
    if tiles is None:
        gallery_png(pos, labels, out.path / "states.png", title=title, joints=res.ring.joints,
                    edge_label=res.ring.edge_label, sides=res.ring.sides)
    short = [f"{a.id}: {a.energy:.3f} (c{a.configuration})" for a in res.states]
    edges = res.graph_edges()
    lowest = {}
    for t in res.transitions:
        k = (t.start, t.landing)
        lowest[k] = min(lowest.get(k, math.inf), t.barrier)
    transitions_png(pos, short, [a.energy for a in res.states], edges,
                    out.path / "transitions.png", title=f"{scene.name}: transitions (arrow: "
                    "load sites, direction of Theta, barrier ΔU L/GJ)",
                    edge_label=res.ring.edge_label, sides=res.ring.sides,
                    barriers=[lowest[(a, b)] for a, b, _ in edges])


def line(res) -> str:
    states = ", ".join(f"{a.energy:.5f} (c{a.configuration})" for a in res.states) or "none"
    cov = "; ".join(f"{n} {r.status} {r.runs}/{r.planned} runs, {r.new} new"
                    for n, r in res.reports.items())
    return (f"{res.scene.name}: {_count(res.n_stable_states, 'stable state')}, "
            f"{_count(res.n_configurations, 'configuration')}, "
            f"{_count(len(res.transitions), 'transition')} ({res.status}, "
            f"{res.wall_time_s:.1f} s): U L/GJ {states}; {cov}")


def sweep_rows(scene):
    """The atlas at one point of a sweep (``der sweep --study states``): one row per stable
    state, each with its point's counts; a point with no stable state is one row of counts."""
    atlas = compute(scene, progress=False)
    counts = {"n_stable_states": atlas.n_stable_states,
              "n_configurations": atlas.n_configurations}
    rows = [{"state": s.id, "configuration": s.configuration, "U_L_GJ": s.energy,
             "energy_J": s.energy * atlas.ring.energy_scale, "min_eig": s.min_eig,
             "stacking": s.stacking, "self_contact": int(bool(s.self_contact)),
             "found_by": ",".join(s.found_by), **counts} for s in atlas.states]
    return atlas.status, atlas.message, rows or [counts]


def _sweep_study():
    from der.studies.sweep import PointStudy

    return PointStudy("states", "der.studies.states:sweep_rows",
                      (("state", int), ("configuration", int), ("U_L_GJ", float),
                       ("energy_J", float), ("min_eig", float), ("stacking", str),
                       ("self_contact", int), ("found_by", str), ("n_stable_states", int),
                       ("n_configurations", int)), "n_stable_states")


SWEEP = _sweep_study()
