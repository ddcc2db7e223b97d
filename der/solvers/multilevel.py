"""Relaxation of a scene from its start, with the multilevel start on coarser meshes.

:func:`relax_scene` is the relaxation every study uses: it builds the scene's ring and model,
picks the start (the seeded perturbed flat ring, the flat ring pushed along its lowest mode, or
a given state) and runs Newton (or dynamic relaxation, ``relax.method = "dynamic"``).
"""
from __future__ import annotations

import time

import numpy as np

COARSEST_NODES_PER_EDGE = 12  # the multilevel start's coarsest mesh (see coarse_levels)
COARSE_TOL = 1e-4  # gradient tolerance of the coarse levels


def coarse_levels(scene):
    """Nodes per edge (and per corner) of the multilevel start's coarser meshes, coarsest
    first: the scene's mesh divided by 4, 16, ... while at least COARSEST_NODES_PER_EDGE; a
    mesh of 24 to 47 nodes per edge, which no factor of 4 leaves at 12 or more, gets the one
    level of 12 (from the flat ring, square-I at 30 nodes per edge takes 23 to 32 Newton
    iterations at natural curvatures 0.6 to 1.5; 17 to 21 at 12 and 3 to 8 at 30 instead)."""
    m, mc = scene.mesh.nodes_per_edge, scene.mesh.nodes_per_corner
    c = COARSEST_NODES_PER_EDGE
    levels = []
    f = 4
    while m // f >= c:
        levels.append((m // f, max(2, mc // f)))
        f *= 4
    if not levels and m >= 2 * c:
        levels.append((c, max(2, mc * c // m)))
    return levels[::-1]


def build(scene):
    """(ring, model) of ``scene``; with ``[contact]`` the model carries its barrier."""
    from der.model.ring import build_ring

    ring = build_ring(scene)
    return ring, model_of(scene, ring)


def model_of(scene, ring):
    """The :class:`der.model.rod.RodModel` of ``ring`` with ``scene``'s contact, if any."""
    from der.model.rod import RodModel

    if scene.contact is None:
        return RodModel(ring)
    from der.analysis.contact_model import ContactModel

    return RodModel(ring, contact=ContactModel.from_ring(ring, scene.contact))


def relax_scene(scene, ring=None, model=None, start=None):
    """Build ``scene``'s ring and relax it as ``[relax]`` says.

    ``start``: a :class:`der.model.rod.RodState` of this ring to start from (Newton from there,
    no homotopy and no multilevel start), or None for the scene's own start. With
    ``relax.multilevel`` (the default), Newton runs first on the coarser meshes of
    :func:`coarse_levels`, from the perturbed flat ring of the coarsest; each level's
    equilibrium, interpolated (:func:`der.solvers.start.prolong`), starts the next, and the
    scene's own mesh ends it, so the answer is always the full model's. A rounded-corner ring
    runs its coarse levels as the same polygon with rigid joints (``relax.coarse_corners =
    "rigid"``, the default: no short stiff corner edges there, the rounded square's coarse
    level at 12 nodes per edge takes 14 Newton iterations instead of 26), and the last of them
    is interpolated onto the rounded corners by :func:`der.solvers.start.prolong_rounded`;
    ``"rounded"`` runs them on the rounded ring itself. The two reach the same state of the
    perfect rings, but not always of a multistable one: square-I-reference (seed 0) ends in
    its state 5.293056 on rigid coarse levels (as seeds 1 and 2 do on either) and in 5.303724
    on rounded ones. If the last level does not converge from the interpolated start, the
    relaxation is redone from the flat ring.
    ``result.levels`` lists every level run (nodes per edge, iterations, energy, seconds).

    Returns (ring, model, RelaxResult)."""
    from der.solvers.newton import relax

    if ring is None:
        ring, model = build(scene)
    elif model is None:
        model = model_of(scene, ring)
    spec = scene.relax
    _load_kernels(ring, model)
    t0 = time.perf_counter()
    if start is not None:
        result = relax(model, start, tol=spec.tol, max_iter=spec.max_iter, homotopy=())
        result.levels = [_level(scene.mesh.nodes_per_edge, result)]
        result.wall_time_s = time.perf_counter() - t0
        return ring, model, result
    if spec.method == "dynamic":
        from der.solvers.dynamics import dynamic_relax

        return ring, model, dynamic_relax(model, start_state(scene, ring, model), scene,
                                          tol=spec.tol, max_iter=spec.max_iter)
    levels = coarse_levels(scene) if spec.multilevel else []
    # a coarse level only starts the next: its discretisation error (~1e-2) dwarfs a tight tol
    ctol = max(spec.tol, COARSE_TOL)
    prev = None
    log = []
    for m, mc in levels:
        sc = scene.with_values(_coarse_values(scene, m, mc),
                               check_mesh=False)  # coarser on purpose: it only starts the next
        rc, mod = build(sc)
        if prev is None:
            r = relax(mod, start_state(sc, rc, mod), tol=ctol, max_iter=spec.max_iter)
        else:
            r = relax(mod, _prolonged(prev, rc), tol=ctol, max_iter=spec.max_iter, homotopy=())
        log.append(_level(m, r))
        if not r.converged:
            break
        prev = (rc, r.state)
    result = None
    if prev is not None and len(log) == len(levels):
        result = relax(model, _prolonged(prev, ring), tol=spec.tol, max_iter=spec.max_iter,
                       homotopy=())
        log.append(_level(scene.mesh.nodes_per_edge, result))
        if not result.converged:
            result = None
    if result is None:  # single level, or the multilevel start failed: from the flat ring
        result = relax(model, start_state(scene, ring, model), tol=spec.tol,
                       max_iter=spec.max_iter)
        if levels:
            result.message += " (relaxed from the flat ring: the multilevel start failed)"
        log.append(_level(scene.mesh.nodes_per_edge, result))
    result.levels = log
    result.wall_time_s = time.perf_counter() - t0
    return ring, model, result


_KERNELS_LOADED = False


def _load_kernels(ring, model):
    """Once a process: call the compiled kernels a relaxation uses (frames, energy, gradient
    and Hessian, the band's scatter, quadratic form and gauge springs, the rigid modes, the
    retraction) on the flat ring, and find the
    BLAS libraries to hold to one thread, so that numba's loading of the kernels from its cache
    (5-15 ms each in a fresh process) and the library search (~45 ms, imports included) are not
    counted in ``result.wall_time_s``, which then times the solve. The same arrays' types as
    the solve's, so no other specialisation is compiled."""
    global _KERNELS_LOADED
    if _KERNELS_LOADED:
        return
    from der.linalg import single_thread
    from der.model.assembly import pin_gauge
    from der.solvers.start import flat_state

    single_thread()
    if model.contact is not None:  # the rod's kernels only (the barrier's load in the solve)
        from der.model.rod import RodModel

        model = RodModel(ring)
    s = flat_state(ring)
    model.energy_grad(s)
    _, _, hv, hs = model.local_hessians(s)
    ab, lay = model.hessian(s, hv, hs)
    lay.quad(ab, np.zeros(4 * s.n))
    pin_gauge(lay, s.t[0], ab)
    model.rigid(s)
    s.retracted(np.zeros(4 * s.n)).directors()
    _KERNELS_LOADED = True


def _coarse_values(scene, m, mc):
    """The keys a coarse level sets: its mesh; rigid joints for a rounded-corner ring with
    ``relax.coarse_corners = "rigid"``; and with contact a thickness larger by the activation
    distance, so that the interpolated state starts the next level with every gap positive
    (interpolation moves the nodes off the coarse polyline by more than the gap)."""
    values = {"mesh.nodes_per_edge": m, "mesh.nodes_per_corner": mc}
    if scene.ring.corners == "rounded" and scene.relax.coarse_corners == "rigid":
        values["ring.corners"] = "rigid"
    c = scene.contact
    if c is not None:
        values.update({"contact.thickness": c.thickness + c.activation,
                       "contact.activation": c.activation})
    return values


def _level(m, r):
    return {"nodes_per_edge": m, "iterations": r.iterations, "status": r.status,
            "energy_UL_GJ": r.energy, "wall_time_s": r.wall_time_s}


def _prolonged(prev, ring):
    from der.solvers.start import prolong, prolong_rounded

    if len(prev[0].joints) and not len(ring.joints):
        return prolong_rounded(prev[0], prev[1], ring)
    return prolong(prev[0], prev[1], ring)


def start_state(scene, ring, model):
    """The start ``[relax]`` asks for: the flat ring perturbed (seeded, or along its lowest
    mode), or the stress-free chain."""
    from der.solvers.start import perturbed_state

    spec = scene.relax
    if spec.start == "natural":  # the stress-free chain (its gap spread over the nodes)
        from der.solvers.start import natural_state

        return natural_state(ring, scene.curvature.out_of_plane, scene.curvature.in_plane)[0]
    if spec.start == "eigenvector":  # along the lowest mode of the flat ring
        from der.analysis.stability import stability
        from der.solvers.start import flat_state

        flat = flat_state(ring)
        st = stability(model, flat, n_eigs=1, want_vectors=True)
        if not st.ok or st.modes is None or st.modes.shape[1] == 0:
            import warnings

            warnings.warn(f"relax.start = \"eigenvector\": the flat ring's lowest mode could "
                          f"not be computed ({st.status}: {st.message}); starting from the "
                          "seeded perturbation instead", RuntimeWarning, stacklevel=2)
            return perturbed_state(ring, spec.seed, spec.perturbation)
        v = st.modes[:, 0]
        return flat.moved(spec.perturbation * v / np.abs(v.reshape(-1, 4)[:, :3]).max())
    return perturbed_state(ring, spec.seed, spec.perturbation)
