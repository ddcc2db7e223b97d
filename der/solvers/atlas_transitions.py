"""The bending search's load sites and transitions (:mod:`der.solvers.atlas`): the sites a
bending load can take, their pairs up to the design's symmetry, and the release of a bending
path's zero-moment points and folds into the snaps (:class:`Transition`) it records."""
from __future__ import annotations

import math

import numpy as np

from der.solvers.atlas_identity import Atlas, AtlasState, Transition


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


def site_image(site, sym):
    """The load site that the design symmetry ``sym`` maps ``site`` to."""
    kind, k = site
    return (kind, (sym.sides if kind == "edge" else sym.corners)[k])


def load_classes(ring, syms, kinds):
    """Representatives of the unordered pairs of load sites up to the design's symmetry, each
    with the size of its orbit."""
    sites = load_sites(ring, kinds)

    seen, out = set(), []
    for i, a in enumerate(sites):
        for b in sites[i + 1:]:
            pair = tuple(sorted((a, b)))
            if pair in seen:
                continue
            orbit = {tuple(sorted((site_image(a, s), site_image(b, s)))) for s in syms}
            seen |= orbit
            out.append((pair, len(orbit)))
    return out


def site_name(pair) -> str:
    return " + ".join(f"{kind} {k}" for kind, k in pair)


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
            atlas.reject("bending", what, r.status)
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
                                            float(barrier), sites=tuple(pair)))
    return "done"


def transition_images(atlas: Atlas):
    """Add the images of every transition a bending run found under every design symmetry:
    bending runs start only from the first state of each configuration, and the image of a
    snap from state ``a`` to ``b`` under loads at sites ``P`` is a snap from ``g a`` to ``g b``
    under loads at ``g P``. The bending angle's sense is kept by a rotation of the ring and
    reversed by a reversal of its traversal direction (the section turns about the tangent) and
    by a reflection (rotations change sense in a mirror). Returns how many were added."""
    import dataclasses

    from der.analysis.identity import image_state

    images = {}
    for k, g in enumerate(atlas.syms[1:], start=1):
        for a in atlas.states:
            images[k, a.id] = atlas.known(image_state(atlas.model, a.state, g))
    seen = {(t.start, t.sites, t.direction, t.landing) for t in atlas.transitions}
    added = []
    for t in [t for t in atlas.transitions if t.by_symmetry == 0]:
        for k, g in enumerate(atlas.syms[1:], start=1):
            start, landing = images[k, t.start], images[k, t.landing]
            if start is None or landing is None:
                continue
            sites = tuple(sorted(site_image(s, g) for s in t.sites))
            sense = (-1 if g.reverses else 1) * (-1 if g.improper else 1)
            key = (start, sites, t.direction * sense, landing)
            if key in seen:
                continue
            seen.add(key)
            added.append(dataclasses.replace(t, start=start, landing=landing, sites=sites,
                                             load=site_name(sites),
                                             direction=t.direction * sense,
                                             theta=t.theta * sense, by_symmetry=k))
    atlas.transitions += added
    return len(added)
