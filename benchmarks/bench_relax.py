"""Benchmark: relaxation of the type-I square (scenes/square-I.toml, kappa_n L/2pi = 0.5, rigid
joints) from the perturbed flat ring, as ``der run`` does, at increasing mesh sizes; and the
same ring with rounded corners against rigid joints.

    python benchmarks/bench_relax.py                 # full table, cold runs, profile at 50
    python benchmarks/bench_relax.py --cold first --meshes 25 50 100
    python benchmarks/bench_relax.py --corners-only --repeat 7   # rounded corners only

Rounded corners (``--corners-only``, or after the mesh table): square-I at 50 nodes per edge
with rigid joints, with rounded corners (r = 2 mm, 8 nodes per corner) relaxed on rounded
coarse levels (``relax.coarse_corners = "rounded"``) and on rigid-joint ones (the default), at
kappa_n L/2pi = 0.5 and 1.0, and the other rounded rings of issue 16 (square-I-reference at
its own mesh and at 50/8, hexagon-I, square-II): Newton iterations per level and warm wall
time, the variants run in turn, best of ``--repeat`` rounds.

Columns: nodes per edge, total nodes N, Newton iterations, status, U L/GJ, |U - U_finest|,
warm wall time of ``relax_scene`` (numba compiled, best of ``--repeat``), cold wall time (a fresh
subprocess with an empty ``NUMBA_CACHE_DIR``: interpreter start, imports, compilation, scene,
relaxation), and the log-log slope of warm time against N. Targets (issue #3): < 20 ms warm at
50 nodes per edge, slope < 1.2, < 15 s for the first run on a fresh install.
"""
from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "scenes" / "square-I.toml"
MAX_ITER = 5000

COLD = """
import sys, time
t0 = time.perf_counter()
from der.scene import load_scene
from der.solvers.multilevel import relax_scene
scene = load_scene(sys.argv[1], [f"mesh.nodes_per_edge={sys.argv[2]}", "relax.max_iter=%d"])
_, _, r = relax_scene(scene)
print(time.perf_counter() - t0, r.iterations, r.energy)
""" % MAX_ITER


def scene(npe):
    from der.scene import load_scene

    return load_scene(SCENE, [f"mesh.nodes_per_edge={npe}", f"relax.max_iter={MAX_ITER}"])


def warm(npe, repeat):
    from der.solvers.multilevel import relax_scene

    sc = scene(npe)
    best, r = np.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        ring, _, r = relax_scene(sc)
        best = min(best, time.perf_counter() - t)
    return ring.n_nodes, best, r


ROUNDED = ['ring.corners="rounded"', "ring.corner_radius=0.002"]
CORNER_CASES = (  # (label, scene file, overrides); the rounded scenes' own corners kept
    ("square-I 0.5", "square-I.toml", []),
    ("square-I 1.0", "square-I.toml", ["curvature.out_of_plane=1.0"]),
    ("square-I-reference 100/20", "square-I-reference.toml", []),
    ("square-I-reference 50/8", "square-I-reference.toml",
     ["mesh.nodes_per_edge=50", "mesh.nodes_per_corner=8"]),
    ("hexagon-I", "hexagon-I.toml", []),
    ("square-II", "square-II.toml", []),
)


def corner_variants(name, over):
    """(variant, scene) of a case: rigid joints, rounded corners on rounded coarse levels,
    rounded corners on rigid-joint coarse levels (the default)."""
    from der.scene import load_scene

    f = ROOT / "scenes" / name
    rounded = over if load_scene(f).ring.corners == "rounded" else ROUNDED + over
    return [("rigid joints", load_scene(f, over + ['ring.corners="rigid"'])),
            ("rounded, rounded coarse", load_scene(f, rounded + [
                'relax.coarse_corners="rounded"'])),
            ("rounded, rigid coarse", load_scene(f, rounded + [
                'relax.coarse_corners="rigid"']))]


def corners(repeat):
    """The rounded-corner table: every variant of a case run in turn, best of ``repeat``."""
    from der.solvers.multilevel import relax_scene

    print(f"\nrounded corners (r = 2 mm) against rigid joints, warm, best of {repeat} "
          f"rounds (variants in turn)\n")
    print(f"{'case':>26} {'variant':>24} {'levels':>12} {'U L/GJ':>12} {'warm ms':>8} "
          f"{'(levels ms)':>14}")
    for label, name, over in CORNER_CASES:
        variants = corner_variants(name, over)
        best = [np.inf] * len(variants)
        res = [relax_scene(sc)[2] for _, sc in variants]  # warm-up at this mesh
        for _ in range(repeat):
            for i, (_, sc) in enumerate(variants):
                t = time.perf_counter()
                res[i] = relax_scene(sc)[2]
                best[i] = min(best[i], time.perf_counter() - t)
        for (v, _), r, t in zip(variants, res, best):
            lv = " + ".join(str(lev["iterations"]) for lev in r.levels)
            ms = " + ".join(f"{1e3 * lev['wall_time_s']:.1f}" for lev in r.levels)
            print(f"{label:>26} {v:>24} {lv:>12} {r.energy:12.8f} {1e3 * t:8.1f} {ms:>14}")


def cold(npe):
    """Wall time of a fresh interpreter with an empty numba cache (inner and outer)."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=str(ROOT))
        t = time.perf_counter()
        out = subprocess.run([sys.executable, "-c", COLD, str(SCENE), str(npe)], env=env,
                             capture_output=True, text=True, check=True).stdout.split()
        return time.perf_counter() - t, float(out[0])


def profile(npe, top=18):
    from der.solvers.multilevel import relax_scene

    sc = scene(npe)
    relax_scene(sc)
    pr = cProfile.Profile()
    pr.enable()
    for _ in range(5):
        relax_scene(sc)
    pr.disable()
    s = io.StringIO()
    pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(top)
    return s.getvalue()


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--meshes", type=int, nargs="+", default=[25, 50, 100, 200, 400, 800])
    p.add_argument("--cold", choices=["all", "first", "none"], default="all",
                   help="cold runs for every mesh, only the 50-node one (or the first), or none")
    p.add_argument("--repeat", type=int, default=3, help="warm repetitions (best is reported)")
    p.add_argument("--no-profile", action="store_true")
    p.add_argument("--no-corners", action="store_true", help="skip the rounded-corner table")
    p.add_argument("--corners-only", action="store_true", help="only the rounded-corner table")
    a = p.parse_args(argv)
    if a.corners_only:
        return corners(a.repeat)

    from der.solvers.multilevel import relax_scene

    relax_scene(scene(a.meshes[0]))  # compile (or load the cache) once: warm means warm
    rows = []
    cold_mesh = 50 if 50 in a.meshes else a.meshes[0]
    for npe in a.meshes:
        n, t, r = warm(npe, a.repeat if npe <= 200 else 1)
        c = cold(npe) if a.cold == "all" or (a.cold == "first" and npe == cold_mesh) else None
        rows.append((npe, n, r.iterations, r.status, r.energy, t, c))
        print(f"  ... {npe} nodes per edge: {t:.3f} s, {r.iterations} iterations", file=sys.stderr)
    Uf = rows[-1][4]
    print(f"\nrelax_scene, {SCENE.name}, kappa_n L/2pi = 0.5, max_iter {MAX_ITER}, "
          f"{os.cpu_count()} cores\n")
    print(f"{'npe':>5} {'N':>5} {'iters':>5} {'status':>10} {'U L/GJ':>10} {'|U-U_fin|':>9} "
          f"{'warm s':>8} {'ms/iter':>7} {'cold s':>7} {'(in-proc)':>9}")
    for npe, n, it, st, U, t, c in rows:
        cs = f"{c[0]:7.2f} {c[1]:9.2f}" if c else f"{'-':>7} {'-':>9}"
        err = f"{abs(U - Uf):9.2e}" if npe != rows[-1][0] else f"{'(ref)':>9}"
        print(f"{npe:5d} {n:5d} {it:5d} {st:>10} {U:10.6f} {err} {t:8.3f} "
              f"{1e3 * t / max(it, 1):7.2f} {cs}")
    N = np.array([r[1] for r in rows], float)
    T = np.array([r[5] for r in rows])
    I = np.array([r[2] for r in rows], float)
    if len(rows) > 1:
        print(f"\nlog-log slope: time vs N {np.polyfit(np.log(N), np.log(T), 1)[0]:.2f}, "
              f"iterations vs N {np.polyfit(np.log(N), np.log(I), 1)[0]:.2f}, "
              f"time per iteration vs N {np.polyfit(np.log(N), np.log(T / I), 1)[0]:.2f}")
    if not a.no_corners:
        corners(a.repeat)
    if not a.no_profile:
        print(f"\ncProfile, 5 warm relaxations at {cold_mesh} nodes per edge (by own time):\n")
        print(profile(cold_mesh))


if __name__ == "__main__":
    main()
