"""Cost of the dynamics: relax.method "dynamic" against "newton", and the snap of the type-I
square in each time integrator.

    python benchmarks/bench_dynamics.py [--nodes 50] [--end-time 0.8] [--skip-snap]

Relaxation: both routes from the same perturbed flat ring (seed 0, 1e-3 L), tol 1e-8; prints
wall time, iterations (dynamic: time steps + Newton polish) and energies. Snap: the scene
scenes/square-I-snap.toml ([dynamics] as shipped, damping 50/s) integrated to --end-time with
each scheme; prints how the run ended (``rest``: the energy left to dissipate fell below
``ke_tol``, see :func:`der.solvers.dynamics.simulate`) and the simulated time it ended at, steps,
rejected steps, Newton iterations (time steps + the at-rest test's Newton solves), wall time,
simulated seconds per wall second, viscous and numerical dissipation, drift, the final energy
and the polished one (Newton from the final state). The run ends at rest, so a longer
--end-time costs nothing more. One run each.
"""
from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--nodes", type=int, default=50)
    ap.add_argument("--end-time", type=float, default=0.8)
    ap.add_argument("--skip-snap", action="store_true")
    args = ap.parse_args()

    from der.model.ring import build_ring
    from der.model.rod import RodModel
    from der.scene import load_scene
    from der.solvers import dynamics as dyn
    from der.solvers.newton import relax
    from der.solvers.start import perturbed_state

    scene = load_scene(ROOT / "scenes" / "square-I-snap.toml",
                       [f"mesh.nodes_per_edge={args.nodes}"])
    ring = build_ring(scene)
    model = RodModel(ring)
    start = perturbed_state(ring, 0, 1e-3)
    relax(model, start, tol=1e-8)  # warm the numba caches

    print(f"relaxation, type-I square, {ring.n_nodes} nodes")
    print(f"{'method':>10} {'wall s':>8} {'iters':>6} {'U L/GJ':>12} status")
    for name in ("newton", "dynamic"):
        t0 = time.perf_counter()
        if name == "newton":
            r = relax(model, start, tol=1e-8)
        else:
            r = dyn.dynamic_relax(model, start, scene, tol=1e-8, max_iter=200)
        wall = time.perf_counter() - t0
        print(f"{name:>10} {wall:8.3f} {r.iterations:6d} {r.energy:12.7f} {r.status}: {r.message}")

    if args.skip_snap:
        return
    T = dyn.time_scale(ring, scene.material.density)
    mass = dyn.lumped_mass(ring, scene.section)
    print(f"\nsnap to t = {args.end_time} s, damping {scene.dynamics.damping}/s, T = {T:.4g} s")
    print(f"{'scheme':>18} {'status':>8} {'t_end s':>7} {'steps':>6} {'rej':>4} {'newton':>9} "
          f"{'wall s':>7} {'sim/wall':>8} {'viscous':>8} {'numer.':>8} {'drift':>9} "
          f"{'U L/GJ':>10} {'polished':>10}")
    for scheme in ("implicit-midpoint", "backward-euler"):
        spec = replace(scene.dynamics, scheme=scheme, end_time=args.end_time, frames=2)
        res = dyn.simulate(model, mass, dyn.start_state(scene, ring), spec, T)
        it = res.integrator
        pol = relax(model, it.state, tol=1e-8, homotopy=())
        newton = f"{it.newton_iterations}+{res.rest_polish_iterations}"
        print(f"{scheme:>18} {res.status:>8} {it.t * T:7.4f} {it.steps:6d} {it.rejected:4d} "
              f"{newton:>9} {res.wall_time_s:7.1f} {it.t * T / res.wall_time_s:8.4f} "
              f"{it.viscous:8.4f} {it.numerical:8.4f} {it.drift:9.1e} {it.elastic:10.6f} "
              f"{pol.energy:10.6f}")


if __name__ == "__main__":
    main()
