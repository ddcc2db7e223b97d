"""Benchmark: whole equilibrium paths, warm (numba compiled first).

    python benchmarks/bench_paths.py [--nodes 50] [--repeat 5]

Prints, for each case, the number of path points, Newton iterations, bordered LU factorisations,
applications of the stability's shift-inverted operator (ARPACK's), wall time (best and median
of ``--repeat`` runs in this process) and time per point: the natural-curvature path 0 to 2 with
stability at every point (square-I with rigid joints, and the reference ring with rounded
corners), and the bending path 0 to 2 pi of square-I at kappa_n L/2pi = 0.5. Targets: under 2 s
for each at 50 nodes per edge (issue 5), the reference ring's under 1.5 s (issue 16). Then a
cProfile of one square-I path (top functions by own time) unless ``--no-profile``.
"""
import argparse
import cProfile
import pathlib
import pstats
import statistics
import time

from der.analysis import stability as _stability
from der.model.ring import build_ring
from der.model.rod import RodModel
from der.scene import load_scene
from der.solvers.paths import trace_bending_path, trace_parameter_path

ROOT = pathlib.Path(__file__).resolve().parents[1]
OPS = [0]  # applications of the stability's operator (counted here, by wrapping it)
_op_band = _stability._ShiftedHessian.op_band


def _counted(self, v):
    OPS[0] += 1
    return _op_band(self, v)


_stability._ShiftedHessian.op_band = _counted


def curvature_case(scene_file, sets):
    sc = load_scene(ROOT / "scenes" / scene_file, sets)
    ring = build_ring(sc)
    t = time.perf_counter()
    res = trace_parameter_path(sc, ring, RodModel(ring), "curvature.out_of_plane", 0.0, 2.0,
                               switch=False)[0]
    return time.perf_counter() - t, ring.n_nodes, res, res.newton_iterations, res.factorizations


def bending_case(n):
    sc = load_scene(ROOT / "scenes/square-I.toml", [f"mesh.nodes_per_edge={n | 1}",
                                                    "bending.from=0.0"])
    ring = build_ring(sc)
    t = time.perf_counter()
    ramp, bend, _ = trace_bending_path(sc, ring, RodModel(ring), sc.bending)
    return (time.perf_counter() - t, ring.n_nodes, bend,
            ramp.newton_iterations + bend.newton_iterations,
            ramp.factorizations + bend.factorizations)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, default=50)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--no-profile", action="store_true")
    a = ap.parse_args()
    n = a.nodes
    # warm-up: compile every kernel, at this mesh (a first run at a new size is slower)
    warm = load_scene(ROOT / "scenes/square-I.toml", [f"mesh.nodes_per_edge={n}"])
    ring = build_ring(warm)
    trace_parameter_path(warm, ring, RodModel(ring), "curvature.out_of_plane", 0.0, 0.3,
                         switch=False)
    bending_case(9)
    cases = [
        ("path 0..2, square-I (rigid)",
         lambda: curvature_case("square-I.toml", [f"mesh.nodes_per_edge={n}"])),
        (f"path 0..2, square-I-reference (rounded, {n}/{max(2, n // 6)})",
         lambda: curvature_case("square-I-reference.toml",
                                [f"mesh.nodes_per_edge={n}",
                                 f"mesh.nodes_per_corner={max(2, n // 6)}"])),
        (f"bending 0..2pi, square-I ({n | 1}/edge)", lambda: bending_case(n)),
    ]
    print(f"{'case':48s} {'N':>5s} {'points':>7s} {'newton':>7s} {'LU':>6s} {'ops':>6s} "
          f"{'best s':>7s} {'median':>7s} {'ms/point':>9s}")
    for name, run in cases:
        times = []
        for _ in range(a.repeat):
            OPS[0] = 0
            dt, N, res, newton, lu = run()
            times.append(dt)
        best = min(times)
        print(f"{name:48s} {N:5d} {len(res.points):7d} {newton:7d} {lu:6d} {OPS[0]:6d} {best:7.2f} "
              f"{statistics.median(times):7.2f} {1e3 * best / len(res.points):9.1f}  {res.status}"
              f"  (all: {', '.join(f'{t:.2f}' for t in times)})")
    if not a.no_profile:
        pr = cProfile.Profile()
        pr.enable()
        cases[0][1]()
        pr.disable()
        print("\ncProfile of one square-I path (own time):")
        pstats.Stats(pr).sort_stats("tottime").print_stats(12)


if __name__ == "__main__":
    main()
