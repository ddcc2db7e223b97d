"""The state atlas: every stable equilibrium of a ring that the searches reach, and the snaps
between them (docs/states.md).

Searches, in order, each recorded with what it produced (:class:`SearchReport`):

- ``relax``: Newton from the flat ring pushed by each seeded perturbation and along its lowest
  modes (both signs);
- ``paths``: the equilibrium path in the natural curvature from 0 (main path and the branches
  followed from its branch points), every point where it crosses the scene's value corrected
  there by Newton; the stable ones are candidates;
- ``bending``: the bending loads at every inequivalent pair of load sites (edge midpoints and
  corners) in both directions (Theta 0 -> 2 pi and 0 -> -2 pi), from every configuration
  found; every zero-moment point and fold released and relaxed;
- ``deflation``: deflated Newton (:mod:`der.solvers.deflation`) from every configuration found
  along its lowest modes, with every known equilibrium (stable or not) deflated; each end
  point is also relaxed by energy minimisation;
- ``symmetry``: whenever a search finds a new configuration, its images under every design
  symmetry are added (relaxed on the scene's mesh), so every configuration comes with all its
  states. Bending and deflation then start from the first state of each configuration only
  (the runs from its images are the images of those), bending with every pair of load sites
  up to the symmetries that map that state onto itself.

Paths and bending run on the search mesh (``states.search_nodes_per_edge``); every candidate is
interpolated onto the scene's mesh and relaxed there, and only a state that converges there with
index 0 is kept (:meth:`Atlas.consider`). Identity: :mod:`der.analysis.identity`.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np

from der.analysis.identity import (SAME_SHAPE, configuration_distance, design_symmetries,
                                   same_state, stacking)

log = logging.getLogger("der")

SEARCH_SHARE = 0.9  # of states.budget_s, for the searches


@dataclass
class AtlasState:
    """A stable state of the atlas (positions on the scene's mesh)."""

    id: int
    state: object            # RodState on the scene's mesh
    energy: float            # U L / (G J)
    min_eig: float
    stacking: str
    configuration: int
    symmetry: int            # index of the design symmetry mapping the configuration's first
    found_by: list           # state onto this one (0: it is the first)
    self_contact: bool = False
    min_edge_distance: float = math.nan  # / L
    coarse: object = None    # the same state on the search mesh (None until needed)
    bvp_energy: float | None = None
    bvp_status: str = "not run"


@dataclass
class Transition:
    """A snap seen along one bending path: from ``start`` under ``load`` in ``direction``, released
    at Theta ``theta`` (a zero-moment point or fold, ``kind``), landing in ``landing``."""

    start: int
    load: str
    direction: int           # +1: Theta 0 -> 2 pi, -1: 0 -> -2 pi
    theta: float             # rad
    kind: str                # "minimum" | "maximum" | "fold"
    landing: int
    barrier: float           # max U L/GJ along the path up to the release, minus the start's


@dataclass
class SearchReport:
    name: str
    planned: int = 0         # runs planned (bending: load classes x directions x states)
    runs: int = 0            # runs done
    candidates: int = 0      # candidates handed to the identity rule
    converged: int = 0       # candidates that converged on the scene's mesh
    stable: int = 0          # ... with index 0
    new: int = 0             # new states
    failed: int = 0          # runs that did not complete (their points so far are used)
    wall_time_s: float = 0.0
    status: str = "not run"  # "done" | "budget" (stopped by the time budget) | "not run"
    note: str = ""


@dataclass
class Candidate:
    search: str
    detail: str
    status: str              # the fine relaxation's status, or "unstable"
    energy: float | None
    index: int | None
    state_id: int | None     # the atlas state it is (None: not kept)
    new: bool = False


class Atlas:
    """The searches and their results; :func:`build_atlas` runs them."""

    def __init__(self, scene, deadline):
        from der.solvers.multilevel import build

        self.scene, self.spec, self.deadline = scene, scene.states, deadline
        self.ring, self.model = build(scene)
        self.syms = design_symmetries(self.ring, self.model)
        self.thick = max(scene.section.width, scene.section.height) / scene.ring.edge_length
        m = self.spec.search_nodes_per_edge
        if m and m < scene.mesh.nodes_per_edge:
            mc = max(2, scene.mesh.nodes_per_corner * m // scene.mesh.nodes_per_edge)
            from der.scene.parse import check_mesh

            # the search mesh must resolve the scene's curvature (the bending search runs at
            # it); the scene's own [path] range is not the search's: the paths search checks
            # its range itself (status under_resolved in the coverage report)
            self.cscene = scene.with_values({"mesh.nodes_per_edge": m,
                                             "mesh.nodes_per_corner": mc}, check_mesh=False)
            check_mesh(self.cscene, include_path=False)
            self.cring, self.cmodel = build(self.cscene)
        else:
            self.cscene, self.cring, self.cmodel = scene, self.ring, self.model
        self.states: list[AtlasState] = []
        self.saddles: list = []       # positions of unstable equilibria found (deflated too)
        self.candidates: list[Candidate] = []
        self.transitions: list[Transition] = []
        self.reports: dict[str, SearchReport] = {"symmetry": SearchReport("symmetry")}
        self._pending: list[int] = []   # new configurations whose images are still to add
        self._closing = False

    # ------------------------------------------------------------------ time
    def left(self) -> float:
        return self.deadline - time.perf_counter()

    # ------------------------------------------------------------------ meshes
    def to_fine(self, cstate):
        if self.cring is self.ring:
            return cstate
        from der.solvers.start import prolong

        return prolong(self.cring, cstate, self.ring)

    def to_coarse(self, st: AtlasState):
        """The state on the search mesh (interpolated and relaxed there), or None."""
        if st.coarse is None:
            from der.solvers.newton import relax
            from der.solvers.start import prolong

            if self.cring is self.ring:
                st.coarse = st.state
            else:
                r = relax(self.cmodel, prolong(self.ring, st.state, self.cring),
                          tol=self.spec.tol, homotopy=())
                st.coarse = r.state if r.converged else False
        return st.coarse or None

    # ------------------------------------------------------------------ identity
    def consider(self, start, search, detail, relaxed=None):
        """Relax ``start`` (a state on the scene's mesh) and keep it if it converges with index
        0 and is new; returns the atlas state id or None. ``relaxed``: a RelaxResult already
        run from it."""
        from der.analysis.stability import stability
        from der.solvers.newton import relax

        rep = self.reports[search]
        rep.candidates += 1
        r = relaxed or relax(self.model, start, tol=self.spec.tol, homotopy=())
        if not r.converged:
            self.candidates.append(Candidate(search, detail, r.status, None, None, None))
            return None
        rep.converged += 1
        known = self.known(r.state)
        if known is not None:  # a known (stable) state: no need for its stability again
            return self.matched(known, search, detail, r.energy)
        st = stability(self.model, r.state, 4)
        if not st.stable:
            self.candidates.append(Candidate(search, detail, "unstable", r.energy, st.index,
                                             None))
            self._saddle(r.state.x)
            return None
        rep.stable += 1
        sid, new = self._match(r.state, r.energy, float(st.eigenvalues[0]), search)
        rep.new += int(new)
        self.candidates.append(Candidate(search, detail, "converged", r.energy, 0, sid, new))
        self.close_under_symmetry()
        return sid

    def close_under_symmetry(self):
        """Add the images of each new configuration's first state under every design symmetry
        (each relaxed on the scene's mesh: 0 or 1 Newton iterations): every state of a
        configuration is then in the atlas, whichever search found the configuration."""
        if self._closing:
            return
        self._closing = True
        rep = self.reports["symmetry"]
        t = time.perf_counter()
        try:
            from der.analysis.identity import image_state

            while self._pending:
                a = self.states[self._pending.pop(0)]
                for k, sym in enumerate(self.syms[1:], start=1):
                    img = image_state(self.model, a.state, sym)
                    rep.runs += 1
                    if self.known(img) is None:  # not the state itself (a symmetric state)
                        self.consider(img, "symmetry",
                                      f"image of state {a.id} under symmetry {k}")
        finally:
            self._closing = False
            rep.wall_time_s += time.perf_counter() - t
            rep.planned = rep.runs
            rep.status = "done"

    def known(self, state, coarse=False):
        """The id of the atlas state ``state`` is (on the scene's mesh, or ``coarse``: on the
        search mesh, against each state's version there), or None."""
        ring = self.cring if coarse else self.ring
        for a in self.states:
            x = (self.to_coarse(a) if coarse else a.state)
            if x is not None and same_state(x.x, state.x, ring, self.thick):
                return a.id
        return None

    def matched(self, sid, search, detail, energy):
        """Record a candidate that is the known state ``sid``."""
        rep = self.reports[search]
        rep.stable += 1
        a = self.states[sid]
        if search not in a.found_by:
            a.found_by.append(search)
        self.candidates.append(Candidate(search, detail, "converged", energy, 0, sid, False))
        return sid

    def stabiliser(self, st):
        """The design symmetries that map the state ``st`` onto itself."""
        from der.analysis.identity import shape_distance

        return [g for g in self.syms if shape_distance(g.image(st.state.x), st.state.x)
                < SAME_SHAPE]

    def _saddle(self, x):
        from der.analysis.identity import shape_distance

        if all(shape_distance(x, y) > SAME_SHAPE for y in self.saddles):
            self.saddles.append(x.copy())

    def _match(self, state, energy, min_eig, search):
        for a in self.states:
            if same_state(a.state.x, state.x, self.ring, self.thick):
                if search not in a.found_by:
                    a.found_by.append(search)
                return a.id, False
        conf, sym, new_conf = len({a.configuration for a in self.states}), 0, True
        for a in self.states:
            if a.symmetry != 0:
                continue
            d, k = configuration_distance(a.state.x, state.x, self.syms)
            if d < SAME_SHAPE:
                conf, sym, new_conf = a.configuration, k, False
                break
        from der.analysis.contact import self_contact

        hit, dmin, _ = self_contact(state.x, self.thick)
        a = AtlasState(len(self.states), state, float(energy), min_eig,
                       stacking(self.ring, state.x, self.thick), conf, sym, [search],
                       bool(hit), float(dmin))
        self.states.append(a)
        if new_conf:
            self._pending.append(a.id)
        log.info("%s: state %d, U L/GJ = %.6f, configuration %d (%s)", self.scene.name, a.id,
                 energy, conf, search)
        return a.id, True


# ---------------------------------------------------------------------- the searches

def search_relax(atlas: Atlas):
    """Newton from the flat ring: seeded perturbations, and pushes along its lowest modes."""
    from der.analysis.stability import stability
    from der.solvers.newton import relax
    from der.solvers.start import flat_state, perturbed_state

    spec, ring, model = atlas.spec, atlas.ring, atlas.model
    rep = atlas.reports["relax"]
    amp = atlas.scene.relax.perturbation if atlas.scene.relax else 1e-3
    starts = []
    if "perturbed" in spec.start_modes:
        starts += [(f"seed {s}", perturbed_state(ring, s, amp)) for s in spec.seeds]
    if "eigenvector" in spec.start_modes:
        flat = flat_state(ring)
        st = stability(model, flat, n_eigs=2, want_vectors=True)
        for k in range(st.modes.shape[1]):
            v = st.modes[:, k]
            v = v / np.abs(v.reshape(-1, 4)[:, :3]).max()
            starts += [(f"mode {k} {'+-'[i]}", flat.moved(sg * amp * v))
                       for i, sg in enumerate((1.0, -1.0))]
    rep.planned = len(starts)
    for detail, s in starts:
        if atlas.left() <= 0:
            return "budget"
        rep.runs += 1
        r = relax(model, s, tol=spec.tol, max_iter=500)
        atlas.consider(r.state, "relax", detail, relaxed=r)
    return "done"


def _crossings(points, target):
    """Indices of the path points nearest to each crossing of ``lam = target``."""
    out = []
    for i in range(len(points) - 1):
        a, b = points[i].lam - target, points[i + 1].lam - target
        if a == 0 or a * b < 0:
            out.append(i if abs(a) <= abs(b) else i + 1)
    if points and points[-1].lam == target:
        out.append(len(points) - 1)
    return sorted(set(out))


def search_paths(atlas: Atlas):
    """Stable equilibria at the scene's value on the equilibrium paths from 0 (main path and
    followed branches), on the search mesh."""
    from der.analysis.stability import stability
    from der.solvers.deflation import deflated_newton
    from der.solvers.paths import trace_parameter_path

    sc, spec = atlas.cscene, atlas.spec
    rep = atlas.reports["paths"]
    kn, k0 = sc.curvature.out_of_plane, sc.curvature.in_plane
    param = "curvature.out_of_plane" if kn != 0 or k0 == 0 else "curvature.in_plane"
    target = kn if param.endswith("out_of_plane") else k0
    if target == 0:
        rep.note = "the scene's natural curvature is 0: no path to follow"
        return "done"
    stop = spec.path_to or 2 * target
    segments = trace_parameter_path(sc, atlas.cring, atlas.cmodel, param, 0.0, stop,
                                    time_budget_s=max(1.0, 0.5 * atlas.left()))
    rep.planned = rep.runs = len(segments)
    rep.failed = sum(1 for s in segments if s.status not in ("completed", "returned"))
    for k, seg in enumerate(segments):
        for i in _crossings(seg.points, target):
            if atlas.left() <= 0:
                return "budget"
            p = seg.points[i]
            d = deflated_newton(atlas.cmodel, p.state, [], tol=spec.tol)  # Newton at target
            what = f"{'main path' if k == 0 else f'branch {k}'} at {param} = {p.lam:.4g}"
            if not d.converged:
                atlas.candidates.append(Candidate("paths", what, d.status, None, None, None))
                rep.candidates += 1
                continue
            st = stability(atlas.cmodel, d.state, 4)
            if not st.stable:
                atlas.candidates.append(Candidate("paths", what, "unstable on the path",
                                                  d.energy, st.index, None))
                rep.candidates += 1
                continue
            atlas.consider(atlas.to_fine(d.state), "paths", what)
    rep.note = f"{param} from 0 to {stop:g}: " + ", ".join(
        f"{s.status} ({len(s.points)} points)" for s in segments)
    return "done"


# ---------------------------------------------------------------------- bending

def load_sites(ring, kinds):
    """The load sites: ("edge", k) the middle of side k, ("corner", k) joint k."""
    return [(kind, k) for kind in ("edge", "corner") if kind + "s" in kinds
            for k in range(ring.sides)]


def site_edge(ring, site) -> int:
    """The discrete edge that carries the load at ``site`` (as der.solvers.paths.loaded_edges)."""
    kind, k = site
    if kind == "corner":
        if len(ring.joints):
            return int(ring.joints[k % ring.sides])
        idx = np.nonzero(ring.edge_label == ring.sides + (k % ring.sides))[0]
        return int(idx[len(idx) // 2])
    return int(ring.side_start[k % ring.sides] + ring.edges_per_side // 2)


def load_classes(ring, syms, kinds):
    """Representatives of the unordered pairs of load sites up to the design's symmetry, each
    with the size of its orbit."""
    sites = load_sites(ring, kinds)

    def image(site, s):
        kind, k = site
        return (kind, (s.sides if kind == "edge" else s.corners)[k])

    seen, out = set(), []
    for i, a in enumerate(sites):
        for b in sites[i + 1:]:
            pair = tuple(sorted((a, b)))
            if pair in seen:
                continue
            orbit = {tuple(sorted((image(a, s), image(b, s)))) for s in syms}
            seen |= orbit
            out.append((pair, len(orbit)))
    return out


def site_name(pair) -> str:
    return " + ".join(f"{kind} {k}" for kind, k in pair)


def bend_from(atlas: Atlas, st: AtlasState, pair, direction):
    """One bending path from the atlas state ``st`` (on the search mesh) with the loads at the
    sites ``pair``; releases its zero-moment points and folds. Returns the PathResult or None."""
    from der.solvers.continuation import Continuation, Loads, Problem, StepControl

    s0 = atlas.to_coarse(st)
    if s0 is None:
        return None
    ring, model = atlas.cring, atlas.cmodel
    edges = tuple(site_edge(ring, s) for s in pair)
    cont = Continuation(Problem.bending(model, Loads.at(s0, edges)), stability=None)
    bs = atlas.scene.bending
    steps = (StepControl(ds=bs.ds, ds_min=bs.ds_min, ds_max=bs.ds_max) if bs
             else StepControl(ds=0.02, ds_min=1e-6, ds_max=0.1))
    return cont.run(s0, 0.0, direction * 2 * math.pi, steps, max_points=atlas.spec.max_points,
                    direction=float(direction), time_budget_s=max(1.0, atlas.left()))


def _releases(points):
    """(point index, Theta, kind) of every zero-moment point and fold of a bending path, in
    path order (the start itself left out)."""
    from der.solvers.paths import bending_extrema

    out = []
    for e in bending_extrema(points):
        i = next(k for k, p in enumerate(points) if p is e["point"])
        if abs(e["theta"]) > 1e-9:
            out.append((i, e["theta"], e["kind"]))
    out += [(i, p.lam, "fold") for i, p in enumerate(points) if p.event == "fold"]
    return sorted(out)


def release_path(atlas: Atlas, st: AtlasState, pair, direction, path):
    """Release and relax every zero-moment point and fold of ``path``; record the transitions
    (the first landing in each state other than the start)."""
    from der.solvers.newton import relax

    pts = path.points
    U0 = pts[0].energy
    landed = set()
    for i, theta, kind in _releases(pts):
        if atlas.left() <= 0:
            return "budget"
        r = relax(atlas.cmodel, pts[i].state, tol=atlas.spec.tol, homotopy=())
        what = f"from state {st.id}, {site_name(pair)}, Theta/pi = {theta / math.pi:+.4f} ({kind})"
        if not r.converged:
            atlas.candidates.append(Candidate("bending", what, r.status, None, None, None))
            atlas.reports["bending"].candidates += 1
            continue
        sid = atlas.known(r.state, coarse=True)  # a known state, recognised on the search mesh
        if sid is not None:
            atlas.reports["bending"].candidates += 1
            atlas.reports["bending"].converged += 1
            atlas.matched(sid, "bending", what + " (on the search mesh)", r.energy)
        else:
            sid = atlas.consider(atlas.to_fine(r.state), "bending", what)
        if sid is None or sid == st.id or sid in landed:
            continue
        landed.add(sid)
        barrier = max(p.energy for p in pts[: i + 1]) - U0
        atlas.transitions.append(Transition(st.id, site_name(pair), direction, theta, kind, sid,
                                            float(barrier)))
    return "done"


def search_bending(atlas: Atlas, done: set, stop_at):
    """Bending paths from every atlas state not yet bent, for every load class and direction,
    until ``stop_at`` (perf_counter time). ``done``: the (state, class, direction) runs made."""
    rep = atlas.reports["bending"]
    reps = [st for st in atlas.states if st.symmetry == 0]  # one state per configuration
    jobs = []
    for st in reps:
        classes = load_classes(atlas.cring, atlas.stabiliser(st), atlas.spec.load_points)
        jobs += [(st, pair, d) for pair, _ in classes for d in (1, -1)]
    rep.planned = len(jobs)
    rep.note = (f"from the first state of each of {len(reps)} configurations, every pair of "
                "load sites up to the symmetries that map that state onto itself")
    for st, pair, d in jobs:
        key = (st.id, pair, d)
        if key in done:
            continue
        if time.perf_counter() > stop_at or atlas.left() <= 0:
            return "budget"
        done.add(key)
        rep.runs += 1
        path = bend_from(atlas, st, pair, d)
        if path is None:
            rep.failed += 1
            continue
        if not path.completed:
            rep.failed += 1
        if release_path(atlas, st, pair, d, path) == "budget":
            return "budget"
    return "done"


# ---------------------------------------------------------------------- deflation

def search_deflation(atlas: Atlas, done: set, stop_at):
    """Deflated Newton from the first state of every configuration not yet used, along its
    lowest modes (both signs), deflating every equilibrium known (the images of each state
    included); each end is also relaxed by energy minimisation."""
    from der.analysis.stability import stability
    from der.solvers.deflation import deflated_newton
    from der.solvers.newton import relax

    spec, model = atlas.spec, atlas.model
    rep = atlas.reports["deflation"]
    n_modes = max(1, (spec.deflation_starts + 1) // 2)
    reps = [st for st in atlas.states if st.symmetry == 0]  # one state per configuration
    rep.planned = len(reps) * 2 * n_modes * len(spec.deflation_amplitudes)
    for st in reps:
        if st.id in done:
            continue
        if time.perf_counter() > stop_at or atlas.left() <= 0:
            return "budget"
        done.add(st.id)
        ev = stability(model, st.state, n_modes, want_vectors=True)
        pushes = [(k, sg, amp) for amp in spec.deflation_amplitudes
                  for k in range(min(n_modes, ev.modes.shape[1])) for sg in (1.0, -1.0)]
        for k, sg, amp in pushes:
            if atlas.left() <= 0:
                return "budget"
            v = ev.modes[:, k] / np.abs(ev.modes[:, k].reshape(-1, 4)[:, :3]).max()
            rep.runs += 1
            known = [a.state.x for a in atlas.states] + atlas.saddles
            d = deflated_newton(model, st.state.moved(sg * amp * v), known,
                                spec.deflation_power, spec.deflation_shift, spec.tol)
            what = f"from state {st.id}, mode {k} {'+' if sg > 0 else '-'}{amp:g}"
            if d.converged:
                atlas.consider(d.state, "deflation", what + " (deflated Newton root)")
            r = relax(model, d.state, tol=spec.tol, homotopy=())
            atlas.consider(d.state, "deflation", what + " (relaxed from its end)", relaxed=r)
    return "done"


# ---------------------------------------------------------------------- driver

def build_atlas(scene, progress=None) -> Atlas:
    """Run the searches ``states.searches`` within ``states.budget_s``: relax, paths, then
    rounds of bending (from every state found) and deflation (from every state found) until
    neither has anything left to do or the budget is spent."""
    t0 = time.perf_counter()
    # the searches end at 90 % of the budget: the rest is for the runs under way to stop,
    # the pictures and the files
    atlas = Atlas(scene, t0 + SEARCH_SHARE * scene.states.budget_s)
    order = scene.states.searches
    for name in order:
        atlas.reports[name] = SearchReport(name)
    for name, fn in (("relax", search_relax), ("paths", search_paths)):
        if name in order:
            _timed(atlas, name, lambda fn=fn: fn(atlas), progress)
    bent, deflated = set(), set()
    while atlas.left() > 0:
        before = (len(bent), len(deflated))
        if "bending" in order:
            # bending may take most of what is left, deflation is quick: keep it a share
            share = atlas.left() * (0.8 if "deflation" in order else 1.0)
            stop = time.perf_counter() + share
            _timed(atlas, "bending", lambda: search_bending(atlas, bent, stop), progress)
        if "deflation" in order:
            stop = atlas.deadline
            _timed(atlas, "deflation", lambda: search_deflation(atlas, deflated, stop), progress)
        if (len(bent), len(deflated)) == before:
            break
    atlas.wall_time_s = time.perf_counter() - t0
    return atlas


def _timed(atlas, name, fn, progress):
    rep = atlas.reports[name]
    t = time.perf_counter()
    try:
        status = fn()
    finally:
        rep.wall_time_s += time.perf_counter() - t
    rep.status = status
    if progress is not None:
        progress(name, atlas)
