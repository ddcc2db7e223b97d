"""Writing a path's results folder: ``Path.save`` of a computed path, warm.

    python benchmarks/bench_output.py [--scene scenes/hexagon-I.toml] [--set KEY=VALUE ...]
                                      [--repeat 3]

Computes the scene's path once (default: the type-I hexagon with rounded corners and a 0.1 %
imperfection, 0 to 2, the case of issue 16), then saves its results folder ``--repeat`` times
into a temporary folder and prints the best and median wall time, the number of animation frames
and files, the folder's size, the time per frame, and where the best save's time goes (one
cProfile run: the animation's ``.vtu`` files, its ``.pvd``, the energy plot, the CSV and JSON).
"""
from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import shutil
import statistics
import tempfile
import time

import der

IMPERFECT = ["ring.corners=rounded", "ring.corner_radius=0.002",
             "ring.edge_length_factors=[1.0, 1.001, 1.001, 1.0, 1.001, 1.001]"]


def folder_size(path):
    n, size = 0, 0
    for root, _, files in os.walk(path):
        for f in files:
            n += 1
            size += os.path.getsize(os.path.join(root, f))
    return n, size


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="scenes/hexagon-I.toml")
    ap.add_argument("--set", action="append", default=None, dest="sets")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    sets = IMPERFECT if args.sets is None and args.scene.endswith("hexagon-I.toml") else (
        args.sets or [])
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    scene = der.load_scene(os.path.join(root, args.scene), sets)
    t = time.perf_counter()
    path = der.path(scene, progress=False)
    print(f"{args.scene} {' '.join(sets)}: {len(path.points)} points, {path.status}, computed "
          f"in {time.perf_counter() - t:.1f} s")
    tmp = tempfile.mkdtemp(prefix="der-output-")
    out = os.path.join(tmp, "run")
    times = []
    for _ in range(args.repeat):
        shutil.rmtree(out, ignore_errors=True)
        t = time.perf_counter()
        path.save(out)
        times.append(time.perf_counter() - t)
    n_pvd = sum(1 for f in os.listdir(out) if f.endswith(".pvd"))
    vtu = [f for r, _, fs in os.walk(out) for f in fs if f.endswith(".vtu")]
    n, size = folder_size(out)
    n_frames = sum(1 for f in vtu if f.endswith("_centreline.vtu"))
    print(f"save: best {min(times):.2f} s, median {statistics.median(times):.2f} s "
          f"({args.repeat} runs); {n_frames} frames ({len(vtu)} .vtu, {n_pvd} .pvd), {n} files, "
          f"{size / 1e6:.1f} MB; {1e3 * min(times) / max(n_frames, 1):.1f} ms per frame")

    shutil.rmtree(out, ignore_errors=True)
    prof = cProfile.Profile()
    prof.runcall(path.save, out)
    ps = pstats.Stats(prof)
    total = max(v[3] for v in ps.stats.values())
    print(f"one cProfile run ({total:.2f} s under the profiler), cumulative s:")
    for label, part, func in (("animation (der.studies._files.write_animation)",
                               "der/studies/_files", "write_animation"),
                              ("  .vtu files (der.output.vtk_xml.write_vtu)",
                               "der/output/vtk_xml", "write_vtu"),
                              ("    zlib", "~", "<built-in method zlib.compress>"),
                              ("  .pvd rewrites (der.output.vtk._write_pvd_lines)",
                               "der/output/vtk", "_write_pvd_lines"),
                              ("  frames (der.output.frames.frame_from_state)",
                               "der/output/frames", "frame_from_state"),
                              ("energy plot (der.output.plots.plot_energy_path)",
                               "der/output/plots", "plot_energy_path")):
        hits = [v for k, v in ps.stats.items() if part in k[0] and k[2] == func]
        print(f"  {label:52s} {sum(h[3] for h in hits):6.2f}  ({sum(h[1] for h in hits)} calls)")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
