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

import math
import time

import numpy as np

from der.solvers.atlas_identity import Atlas, AtlasState, Candidate, SearchReport, Transition
from der.solvers.atlas_transitions import (load_classes, load_sites, release_path, site_edge,
                                           site_name, transition_images)

__all__ = ["SEARCH_SHARE", "Atlas", "AtlasState", "Candidate", "SearchReport", "Transition",
           "bend_from", "build_atlas", "load_classes", "load_sites", "release_path",
           "search_bending", "search_deflation", "search_paths", "search_relax", "site_edge",
           "site_name"]

SEARCH_SHARE = 0.9  # of states.budget_s, for the searches


def _unit_push(v):
    """The mode ``v`` scaled so that its largest node displacement is 1 (in L)."""
    return v / np.abs(v.reshape(-1, 4)[:, :3]).max()


# ---------------------------------------------------------------------- the searches

def search_relax(atlas: Atlas):
    """Newton from the flat ring (seeded perturbations, and pushes along its lowest modes) and
    from the ring's stress-free chain (:func:`der.solvers.start.natural_state`)."""
    from der.analysis.stability import stability
    from der.solvers.newton import relax
    from der.solvers.start import flat_state, natural_state, perturbed_state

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
            v = _unit_push(st.modes[:, k])
            starts += [(f"mode {k} {'+-'[i]}", flat.moved(sg * amp * v))
                       for i, sg in enumerate((1.0, -1.0))]
    if "natural" in spec.start_modes:  # the stress-free chain: the zero-energy state if any
        sc = atlas.scene.curvature
        s, gap = natural_state(ring, sc.out_of_plane, sc.in_plane)
        starts.append((f"natural chain (closing gap {gap:.2g})", s))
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
    extra = {}
    if atlas.scene.contact is not None:  # the barrier's sharp folds (der.scene.schema)
        from der.scene.schema import DS_MIN_CONTACT

        extra["ds_min"] = DS_MIN_CONTACT
    segments = trace_parameter_path(sc, atlas.cring, atlas.cmodel, param, 0.0, stop,
                                    time_budget_s=max(1.0, 0.5 * atlas.left()), **extra)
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
                atlas.reject("paths", what, d.status)
                continue
            st = stability(atlas.cmodel, d.state, 4)
            if not st.stable:
                atlas.reject("paths", what, "unstable on the path", d.energy, st.index)
                continue
            atlas.consider(atlas.to_fine(d.state), "paths", what)
    rep.note = f"{param} from 0 to {stop:g}: " + ", ".join(
        f"{s.status} ({len(s.points)} points)" for s in segments)
    return "done"


# ---------------------------------------------------------------------- bending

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
    if bs is None:  # [bending]'s defaults, the smallest step as the scene's contact says
        from der.scene.schema import default_ds_min

        steps = StepControl(ds=0.02, ds_min=default_ds_min(atlas.scene.contact is not None),
                            ds_max=0.1)
    else:
        steps = StepControl(ds=bs.ds, ds_min=bs.ds_min, ds_max=bs.ds_max)
    return cont.run(s0, 0.0, direction * 2 * math.pi, steps, max_points=atlas.spec.max_points,
                    direction=float(direction), time_budget_s=max(1.0, atlas.left()))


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
    todo = [(st, pair, d) for st, pair, d in jobs if (st.id, pair, d) not in done]
    paths = bending_paths(atlas, todo)
    try:
        for (st, pair, d), path in paths:
            if time.perf_counter() > stop_at or atlas.left() <= 0:
                return "budget"
            done.add((st.id, pair, d))
            rep.runs += 1
            if path is None or not path.completed:
                rep.failed += 1
            if path is not None and release_path(atlas, st, pair, d, path) == "budget":
                return "budget"
    finally:
        paths.close()
    return "done"


_FORKED = None  # (atlas, jobs) that forked bending workers read (they inherit the parent's)


def bending_paths(atlas: Atlas, jobs):
    """The bending path of each job (state, load sites, direction), in order: on a process per
    core where the platform forks (Linux: the workers inherit the atlas as it is, and a path
    depends only on its job, so the paths are those of a run in one process), else one after
    the other. The releases stay with the caller, in job order, so the atlas is the same."""
    import os
    import sys

    for st, _, _ in jobs:
        atlas.to_coarse(st)  # before any fork: the workers read it
    workers = min(len(jobs), os.cpu_count() or 1)
    if workers < 2 or not sys.platform.startswith("linux"):
        for job in jobs:
            yield job, bend_from(atlas, *job)
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    global _FORKED
    _FORKED = (atlas, jobs)
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("fork"),
                             initializer=_bending_worker) as pool:
        futures = [pool.submit(_bending_job, k) for k in range(len(jobs))]
        try:
            for job, fut in zip(jobs, futures):
                try:
                    path = fut.result()
                except BrokenProcessPool:  # a worker died (killed, out of memory): here then
                    path = bend_from(atlas, *job)
                yield job, path
        finally:
            for fut in futures:
                fut.cancel()
            _FORKED = None


def _bending_worker():
    import signal

    from threadpoolctl import threadpool_limits

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    _bending_worker.limit = threadpool_limits(1)  # a process per core: one BLAS thread each


def _bending_job(k):
    atlas, jobs = _FORKED
    return bend_from(atlas, *jobs[k])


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
            v = _unit_push(ev.modes[:, k])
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
    if "bending" in order:
        added = transition_images(atlas)
        atlas.reports["bending"].note += (f"; {added} more transitions as the images of those "
                                          "found under the design's symmetries")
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
