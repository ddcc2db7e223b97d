"""The path studies, built on :mod:`der.solvers.continuation`.

- :func:`trace_parameter_path`: equilibria against a natural curvature (``curvature.out_of_plane``
  or ``curvature.in_plane``), from the flat ring at 0, with stability at every point, folds and
  branch points; at each branch point the bifurcating branch can be followed too.
- :func:`trace_bending_path`: equilibria against the bending angle Theta. The loads are first
  applied at Theta = 0 while the natural curvature grows from 0 to the scene's value (the flat
  ring is the equilibrium at 0), then Theta runs over the range.
- :func:`trace_model_path`: equilibria against a section, material or ring key, the ring
  rebuilt at each value, from the scene relaxed at the start value.
"""
from __future__ import annotations

import math

import numpy as np

from der.solvers.continuation import (CURVATURE_PARAMS, Continuation, Loads, PathResult, Problem,
                                      StepControl, switch_branch)
from der.solvers.start import flat_state


def _stability_fn(n_eigs, constraints_of=None, n_rigid=6):
    """Stability of path points, ``fn(model, state, lam, local_hessians=None)``: each call
    starts its shift search at the lowest eigenvalue of the call before and ARPACK from the
    modes found there (the path's eigenvalues and modes move little from point to point), and,
    where the index found there was at least ``n_eigs``, asks for ``n_eigs`` eigenvalues more
    than that index (an unstable stretch of index 30 would otherwise solve for 4, 8, 16 and 32
    eigenvalues at every point), doubling their number while every one found is negative.
    ``constraints_of(state, lam)``: the constraint rows the Hessian is restricted to;
    ``local_hessians``: (hv, hs) at ``state`` when the caller has them."""
    from der.analysis.stability import stability

    last = [None, 0, None]  # the lowest eigenvalue, the index and the modes of the call before

    def fn(model, state, lam, local_hessians=None):
        cons = constraints_of(state, lam) if constraints_of else None
        k = n_eigs if last[1] < n_eigs else min(64, last[1] + n_eigs)
        while True:
            st = stability(model, state, k, want_vectors=True, constraints=cons,
                           n_rigid=n_rigid,
                           equilibrium_known=True,  # path points are converged equilibria
                           shift_hint=last[0], start_modes=last[2],
                           local_hessians=local_hessians)
            if not st.index_is_lower_bound or k >= 64:
                break
            k *= 2  # every eigenvalue found is negative: more, for the whole index
        if len(st.eigenvalues):
            last[:] = float(st.eigenvalues[0]), st.index, st.modes
        st.modes = None  # kept here only, for the next call's start
        return st
    fn.takes_local_hessians = True
    return fn


def trace_parameter_path(scene, ring, model, param, start, stop, ds=0.01, ds_min=1e-5,
                         ds_max=0.05, max_points=2000, stability=True, switch=True,
                         progress=None, time_budget_s=900.0, check_resolution=True):
    """Trace equilibria in ``param`` from ``start`` to ``stop``. Returns a list of PathResults:
    the main path, then one per branch point followed (``switch``). A mesh that cannot resolve
    the largest curvature of the range (fewer than der.scene.mesh.MIN_NODES_PER_TURN nodes per
    turn) gives one PathResult with status ``under_resolved`` and no point, unless
    ``check_resolution`` is off (tests of the algorithm on deliberately coarse meshes)."""
    if param not in CURVATURE_PARAMS:
        raise ValueError(f"path.param: continuation is implemented in {', '.join(CURVATURE_PARAMS)}"
                         f" (got {param!r})")
    curv = (scene.curvature.out_of_plane, scene.curvature.in_plane)
    coarse = (_under_resolved(ring, param, curv, max(abs(start), abs(stop)))
              if check_resolution else None)
    if coarse is not None:
        return [PathResult([], "under_resolved", coarse, param=param)]
    pr = Problem.curvature(model, param, curv)
    cont = Continuation(pr, stability=_stability_fn(4) if stability else None)
    steps = StepControl(ds=ds, ds_min=ds_min, ds_max=ds_max)
    state = flat_state(ring)
    start_model = pr.model_at(0.0)
    g = start_model.energy_grad(state)[1]
    if np.abs(start_model.rigid(state).project(g)).max() > 1e-6:
        # the flat ring is not an equilibrium at zero curvature (e.g. slots that twist the
        # edges): start from the equilibrium that Newton reaches from it
        from der.solvers.newton import relax

        r = relax(start_model, state)
        if not r.converged:
            return [PathResult([], "start_not_equilibrium",
                               "the flat ring is not an equilibrium at zero natural curvature and "
                               f"relaxing it failed: {r.message}", param=param)]
        state = r.state
    if start != 0.0:
        # reach the start by a first continuation from the flat ring (no events recorded)
        first = cont.run(state, 0.0, start, steps, detect=False)
        if not first.completed:
            first.message = f"could not reach the start {start}: {first.message}"
            return [first]
        state = first.points[-1].state
    run = dict(max_points=max_points, progress=progress, time_budget_s=time_budget_s)
    main = cont.run(state, start, stop, steps, **run)
    out = [main]
    if switch and stability:
        for bp in _stability_branch_points(main.points):
            br = switch_branch(cont, bp, stop, steps, range_start=start, **run)
            if br is not None:
                out.append(br)
    return out


def _under_resolved(ring, param, curv, peak):
    """Why the mesh cannot resolve the path's largest curvature ``peak`` (the scene check of
    der.scene.mesh.mesh_problem, for callers that build the path's range themselves), or
    None: fewer than MIN_NODES_PER_TURN nodes per turn on a straight edge."""
    from der.scene.mesh import MIN_NODES_PER_TURN

    c = list(curv)
    c[0 if param == "curvature.out_of_plane" else 1] = peak
    turn = ring.geometry.turn_on_straight_edges(*c)
    if turn <= 0.0 or 2 * math.pi / turn >= MIN_NODES_PER_TURN:
        return None
    need = math.ceil(ring.edges_per_side * MIN_NODES_PER_TURN * turn / (2 * math.pi))
    return (f"{param} = {peak:g} on this mesh has {2 * math.pi / turn:.3g} nodes per turn of "
            f"the natural curvature, fewer than the {MIN_NODES_PER_TURN} needed: set "
            f"mesh.nodes_per_edge >= {need} (docs/scenes.md, mesh resolution)")


def _stability_branch_points(points):
    """The branch points where the path loses or regains stability (index 0 on one side, above
    0 on the other): the supercritical pitchforks that :func:`switch_branch` enters by energy
    minimisation. Index 0 -> 2 is a double eigenvalue crossing at once (a symmetric ring's
    degenerate pair, e.g. the hexagons'). Elsewhere (index 1 -> 2, ...) minimisation would land
    on some stable branch unrelated to the branch point. Two events at one point (two
    eigenvalues crossing together) are tried once: events of one step (no plain point between
    them), however far apart refinement located them (hexagon-I's degenerate pair at 0.1432468
    and 0.1432448, triangle-I's at 0.931547 and 0.931887, each followed to a congruent copy of
    the same branch when they were told apart by 1e-6 in the parameter)."""
    out, last = [], None
    plain = [i for i, p in enumerate(points) if not p.event or p.event == "end"]
    for i, p in enumerate(points):
        if p.event != "branch":
            continue
        before = [points[j].index for j in plain if j < i]
        after = [points[j].index for j in plain if j > i]
        if not before or not after or before[-1] == after[0] or 0 not in (before[-1], after[0]):
            continue
        if out and (abs(out[-1].lam - p.lam) < 1e-6
                    or not any(last < j < i for j in plain)):
            continue
        out.append(p)
        last = i
    return out


def loaded_edges(ring, spec):
    """Discrete edges carrying the bending loads: the middle edge of each loaded side
    (``at = "edges"``) or of each loaded corner (rounded) / the first edge after the joint
    (rigid, ``at = "corners"``)."""
    M = ring.edges_per_side
    out = []
    for k in spec.points:
        if spec.at == "corners":
            if len(ring.joints):
                out.append(int(ring.joints[k % ring.sides]))
            else:
                idx = np.nonzero(ring.edge_label == ring.sides + (k % ring.sides))[0]
                out.append(int(idx[len(idx) // 2]))
        else:
            out.append(int(ring.side_start[k % ring.sides] + M // 2))
    return tuple(out)


def trace_bending_path(scene, ring, model, spec, progress=None, time_budget_s=900.0):
    """Bending continuation as described in the module docstring. Returns (PathResult of the
    curvature ramp under loads, PathResult in Theta, the loaded edges)."""
    edges = loaded_edges(ring, spec)
    s0 = flat_state(ring)
    loads = Loads.at(s0, edges)
    kn, k0 = scene.curvature.out_of_plane, scene.curvature.in_plane
    param = "curvature.out_of_plane" if kn != 0 or k0 == 0 else "curvature.in_plane"
    target = kn if param == "curvature.out_of_plane" else k0
    pr = Problem.curvature(model, param, (0.0, k0) if param.endswith("out_of_plane")
                           else (kn, 0.0), loads=loads)
    ramp = Continuation(pr).run(s0, 0.0, target, StepControl(ds=0.01, ds_max=0.05),
                                detect=False, time_budget_s=time_budget_s)
    if not ramp.completed:
        ramp.message = f"loading the natural curvature under the loads failed: {ramp.message}"
        return ramp, None, edges
    state = ramp.points[-1].state
    prb = Problem.bending(pr.model_at(target), loads)
    # the loads' rows (translation pins are rigid modes)
    cont_b = Continuation(prb, stability=_stability_fn(4, prb.load_rows, n_rigid=3))
    steps = StepControl(ds=spec.ds, ds_min=spec.ds_min, ds_max=spec.ds_max)
    if spec.start != 0.0:
        first = cont_b.run(state, 0.0, spec.start, steps, detect=False,
                           time_budget_s=time_budget_s)
        if not first.completed:
            first.message = f"could not reach the start Theta = {spec.start}: {first.message}"
            return ramp, first, edges
        state = first.points[-1].state
    bend = cont_b.run(state, spec.start, spec.stop, steps, max_points=spec.max_points,
                      progress=progress, time_budget_s=time_budget_s)
    return ramp, bend, edges


def bending_extrema(points):
    """Local minima and maxima of U(Theta) along a bending path: where the reaction moment
    crosses zero (linear interpolation between points). Returns a list of dicts."""
    out = []
    for a, b in zip(points[:-1], points[1:]):
        if a.moment is None or b.moment is None:
            continue
        if a.moment == 0 or a.moment * b.moment < 0:
            f = a.moment / (a.moment - b.moment) if a.moment != b.moment else 0.0
            th = a.lam + f * (b.lam - a.lam)
            U = a.energy + f * (b.energy - a.energy)
            # dM/dTheta > 0: minimum of U along the load path
            rising = (b.moment - a.moment) * (b.lam - a.lam) > 0
            near = a if f < 0.5 else b
            out.append({"theta": th, "theta_pi": th / math.pi, "U_L_GJ": U,
                        "kind": "minimum" if rising else "maximum",
                        "index": near.index, "stable_free": None, "point": near})
    return out


def trace_model_path(scene, param, start, stop, ds=0.01, ds_min=1e-5, ds_max=0.05,
                     max_points=2000, stability=True, switch=True, progress=None,
                     time_budget_s=900.0):
    """Equilibria of ``scene`` against the model key ``param`` (a section, material or ring
    key: :class:`der.solvers.continuation.ModelParameter`) from ``start`` to ``stop`` (its
    units): the scene relaxed at ``start`` as its ``[relax]`` says (the state a ring of that
    section settles in), then continued with stability, folds and branch points, and the
    branches that bifurcate where it loses stability followed, as
    :func:`trace_parameter_path` does. Returns the PathResults (parameter values in the key's
    units; ``t_lam`` in the dimensionless ``value / scale``)."""
    from types import SimpleNamespace

    from der.solvers.continuation import ModelParameter
    from der.solvers.multilevel import build, relax_scene

    first = scene.with_values({param: start})
    ring, model = build(first)
    _, _, r = relax_scene(first, ring, model)
    if not r.converged:
        return [PathResult([], "start_not_equilibrium", f"relaxing the scene at {param} = "
                           f"{start:g} failed: {r.message}", param=param)]
    par = ModelParameter(scene, param, scale=abs(start) if param == "ring.edge_length" else None,
                         model=model)
    cont = Continuation(Problem(par), stability=_stability_fn(4) if stability else None)
    bar = None
    if progress is not None:
        def bar(pt):
            progress(SimpleNamespace(lam=par.value(pt.lam), branch=pt.branch))
    lo, hi = par.lam(start), par.lam(stop)
    steps = StepControl(ds=ds, ds_min=ds_min, ds_max=ds_max)
    run = dict(max_points=max_points, progress=bar, time_budget_s=time_budget_s)
    out = [cont.run(r.state, lo, hi, steps, direction=1.0 if hi >= lo else -1.0,
                    switch_at_turns=True, **run)]
    if switch and stability:
        for bp in _stability_branch_points(out[0].points):
            br = switch_branch(cont, bp, hi, steps, **run)
            if br is not None:
                out.append(br)
    for res in out:
        for p in res.points:
            p.lam = par.value(p.lam)
        if res.completed:
            res.message = f"reached {param} = {stop:g}"
    if out[0].points and math.isclose(out[0].points[-1].lam, stop, rel_tol=1e-12):
        out[0].points[-1].lam = stop  # exactly the end asked for, not its round trip
    return out
