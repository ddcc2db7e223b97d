"""The mesh checks of a scene: enough nodes per turn of the natural curvature, and a mesh that
fits in memory."""
from __future__ import annotations

import math
import os
from pathlib import Path


# Nodes per turn of the natural curvature (a discrete edge of length h on curvature kappa turns
# by h kappa; a turn is 2 pi). Measured on square-I (rigid joints, equal edges, relaxed to 1e-10),
# the energy error against the converged value is about 9 / n^2 at kappa_n L/2pi = 0.5 and
# 15 / n^2 at 2.5 for n nodes per turn (12 % / 26 % at n = 8, 3.4 % / 5.9 % at 16, 0.9 % / 1.6 %
# at 32, 0.1 % / 0.2 % at 96); at n = 2 a half edge turns by pi and the rest state is undefined.
# Below MIN_NODES_PER_TURN the mesh is refused; about 30-40 give 1 % (docs/scenes.md).
MIN_NODES_PER_TURN = 16
# A rounded corner carries a small share of the energy: 2 nodes on a 90 degree corner (8 per turn)
# change U by 0.2 % (square-I-reference at 200 nodes per edge, against 40 corner nodes). So a
# corner is refused only where each corner edge turns by more than 60 degrees.
MIN_CORNER_NODES_PER_TURN = 6
# Peak memory of a run grows linearly with the nodes (banded matrices, the KD-tree contact
# check): 190 MB at 2000 nodes and 226 MB at 8000 (der run square-I with stability, maximum RSS),
# about 6 kB per node over the interpreter and its libraries; estimated with margin as
BASE_BYTES = 300e6
BYTES_PER_NODE = 10_000


def memory_limit_bytes():
    """The memory this process may use: the smallest of physical memory, the cgroup limit and
    the address-space limit (None if none is known)."""
    limits = []
    try:
        limits.append(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        pass
    for f in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            v = Path(f).read_text().strip()
        except OSError:
            continue
        if v.isdigit() and int(v) < 1 << 60:
            limits.append(int(v))
    try:
        import resource

        for r in (resource.RLIMIT_AS, resource.RLIMIT_DATA):
            soft = resource.getrlimit(r)[0]
            if soft != resource.RLIM_INFINITY and soft > 0:
                limits.append(soft)
    except (ImportError, ValueError, OSError):
        pass
    return min(limits) if limits else None


def memory_estimate_bytes(n_nodes):
    """Peak memory of a run on a ring of ``n_nodes`` nodes (linear in the nodes)."""
    return BASE_BYTES + BYTES_PER_NODE * n_nodes


def _largest(scene, key, include_path):
    """The largest |value| the scene's DER studies give the curvature ``key``: the scene's own,
    and (``include_path``) the ends of a path in it (a path starts from the flat ring at 0)."""
    own = abs(getattr(scene.curvature, key.split(".")[1]))
    if include_path and scene.path is not None and scene.path.param == key:
        return max(own, abs(scene.path.start), abs(scene.path.stop)), "path"
    return own, None


def mesh_problem(scene, include_path=True):
    """Why the scene's mesh cannot be used, as (key, one-line message, keys involved), or None.

    Nodes per turn of the natural curvature on every straight edge (out-of-plane and in-plane
    together, at the largest value a path reaches) must be at least MIN_NODES_PER_TURN, on every
    rounded corner (its 1/r and the out-of-plane curvature) at least MIN_CORNER_NODES_PER_TURN;
    the estimated peak memory must fit the machine."""
    r, c, m = scene.ring, scene.curvature, scene.mesh
    n, M = r.sides, m.nodes_per_edge
    kn, src_n = _largest(scene, "curvature.out_of_plane", include_path)
    k0, src_0 = _largest(scene, "curvature.in_plane", include_path)
    turns = math.hypot(kn, k0)  # turns per edge length L at sign 1
    rounded = r.corners == "rounded"
    straight = [f - (2 * r.corner_radius / r.edge_length * math.tan(math.pi / n) if rounded
                     else 0.0) for f in r.edge_length_factors]
    worst = max(abs(sg) * s for sg, s in zip(c.signs, straight)) * turns
    if worst > 0 and M / worst < MIN_NODES_PER_TURN:
        need = math.ceil(MIN_NODES_PER_TURN * worst)
        keys = [k for k, v in (("curvature.out_of_plane", kn), ("curvature.in_plane", k0)) if v]
        end = None
        if "path" in (src_n, src_0):
            end = "path.to" if abs(scene.path.stop) >= abs(scene.path.start) else "path.from"
        what = " and ".join(
            f"{k} = {v:g}" + (f" (reached by the path, {end})" if src == "path" else "")
            for k, v, src in (("curvature.out_of_plane", kn, src_n),
                              ("curvature.in_plane", k0, src_0)) if v)
        involved = keys + ["mesh.nodes_per_edge"] + (["path.to", "path.from"]
                                                     if "path" in (src_n, src_0) else [])
        return ("mesh.nodes_per_edge",
                f"{M} nodes per edge resolve {what} with {M / worst:.3g} nodes per turn of the "
                f"natural curvature, fewer than the {MIN_NODES_PER_TURN} needed: set "
                f"mesh.nodes_per_edge >= {need} (docs/scenes.md, mesh resolution)", involved)
    if rounded:
        Mc = m.nodes_per_corner
        rr = r.corner_radius / r.edge_length
        kc = math.hypot(1.0 / rr, 2 * math.pi * kn)  # 1/L units
        per_turn = 2 * math.pi * Mc / (rr * 2 * math.pi / n * kc)
        if per_turn < MIN_CORNER_NODES_PER_TURN:
            need = math.ceil(Mc * MIN_CORNER_NODES_PER_TURN / per_turn)
            return ("mesh.nodes_per_corner",
                    f"{Mc} nodes per corner resolve the rounded corners (radius "
                    f"{r.corner_radius:g} m, curvature.out_of_plane = {kn:g}) with "
                    f"{per_turn:.3g} nodes per turn, fewer than the {MIN_CORNER_NODES_PER_TURN} "
                    f"needed: set mesh.nodes_per_corner >= {need}",
                    ["mesh.nodes_per_corner", "ring.corner_radius", "curvature.out_of_plane"])
    nodes = n * (M + (m.nodes_per_corner if rounded else 0))
    limit = memory_limit_bytes()
    if limit is not None and memory_estimate_bytes(nodes) > limit:
        per_side = nodes / n - M
        fit = int((limit - BASE_BYTES) / BYTES_PER_NODE / n - per_side)
        return ("mesh.nodes_per_edge",
                f"{M} nodes per edge ({nodes} nodes) need about "
                f"{memory_estimate_bytes(nodes) / 1e9:.3g} GB, more than the "
                f"{limit / 1e9:.3g} GB available: at most about {max(fit, 0)} nodes per edge fit",
                ["mesh.nodes_per_edge"])
    return None
