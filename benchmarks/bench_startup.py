"""Start-up cost of the command line (issue 16, item 1): ``der check`` and a default ``der run``
of square-I against the bare imports, each in a fresh interpreter.

    python benchmarks/bench_startup.py [--repeat 7] [--importtime 3]

Times, in fresh subprocesses, interleaved (one of each per round, ``--repeat`` rounds, after one
warm-up run of each so that the numba cache and the OS file cache are warm):

    python -c pass                                                  (interpreter alone)
    python -c "import numpy"
    python -c "import numpy, scipy.sparse.linalg, scipy.linalg, numba"
    python -c "import numpy, scipy..., numba; <a module with one cached njit kernel>; <its call>"
    python -m der check scenes/square-I.toml
    python -m der -q run scenes/square-I.toml --out <tmp>

(``python -m der`` from the repository root, so the checkout's ``der`` is the one timed.) Prints
best and median wall times and the ratios against the issue's targets: ``der check`` within
1.5x of ``import numpy``, ``der run`` within 1.3x of the numpy+scipy+numba import.

The fourth line is the floor of any command that imports those and calls a numba kernel: the
same imports, then the first call of a one-loop ``@njit(cache=True)`` function whose cache is
warm (written to the temporary folder). That first call sets up numba's typing and target
registries (``numba.core.cpu`` ``load_additional_registries``, ``typing.context``
``install_registry``), whatever the kernel; without scipy imported first it costs more (the
registries import part of what scipy does). Its ratio to the bare import bounds ``der run``'s
from below.

Then the run's time split: from the fastest run's ``summary.json`` (``relax_wall_time_s``, the
multigrid levels, ``wall_time_s`` of the studies), and from ``python -X importtime`` of the same
command (best of ``--importtime`` runs) the import time per top-level package (self times
summed), the packages that der's own modules pull in, and der's most expensive modules.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PY = sys.executable
SCENE = "scenes/square-I.toml"
BASE = ("numpy", "scipy", "numba", "llvmlite")


FLOOR_KERNEL = """import numba


@numba.njit(cache=True)
def f(x):
    s = 0.0
    for i in range(x.shape[0]):
        s += x[i]
    return s
"""


def commands(out, tmp):
    with open(os.path.join(tmp, "floor_kernel.py"), "w") as f:
        f.write(FLOOR_KERNEL)
    floor = ("import numpy, scipy.sparse.linalg, scipy.linalg, numba, sys; "
             f"sys.path.insert(0, {tmp!r}); import floor_kernel; floor_kernel.f(numpy.ones(3))")
    return {
        "python -c pass": [PY, "-c", "pass"],
        "import numpy": [PY, "-c", "import numpy"],
        "import numpy+scipy+numba": [PY, "-c",
                                     "import numpy, scipy.sparse.linalg, scipy.linalg, numba"],
        "numba: first cached call": [PY, "-c", floor],
        "der check": [PY, "-m", "der", "check", SCENE],
        "der run": [PY, "-m", "der", "-q", "run", SCENE, "--out", out],
    }


def timed(cmd, env=None):
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                       text=True, env=env)
    dt = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({p.returncode}):\n{p.stderr}")
    return dt, p.stderr


def parse_importtime(text):
    """(name, depth, self_us, cumulative_us, parent) per imported module, in import order."""
    rows = []
    for line in text.splitlines():
        if not line.startswith("import time:") or "imported package" in line:
            continue
        head, c, raw = line.split("|", 2)
        depth = (len(raw) - len(raw.lstrip(" ")) - 1) // 2
        rows.append([raw.strip(), depth, int(head.split(":", 1)[1]), int(c), None])
    last = {}
    for r in reversed(rows):       # post-order: a module's parent is the next line one level up
        r[4] = last.get(r[1] - 1)
        last[r[1]] = r[0]
    return rows


def top(name):
    return name.split(".")[0]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=7, help="interleaved rounds (default 7)")
    ap.add_argument("--importtime", type=int, default=3,
                    help="-X importtime runs, at least 1 (default 3)")
    args = ap.parse_args(argv)
    if args.repeat < 1 or args.importtime < 1:
        ap.error("--repeat and --importtime must be at least 1")

    tmp = tempfile.mkdtemp(prefix="der-startup-")
    out = os.path.join(tmp, "run")
    cmds = commands(out, tmp)
    print(f"python {sys.version.split()[0]} ({PY}), cwd {ROOT}, {os.cpu_count()} cpus")
    for name, cmd in cmds.items():                 # warm-up: numba cache, file cache
        timed(cmd)
    times = {k: [] for k in cmds}
    best_summary, best_run = None, float("inf")
    for _ in range(args.repeat):
        for name, cmd in cmds.items():
            dt, _ = timed(cmd)
            times[name].append(dt)
            if name == "der run" and dt < best_run:
                best_run = dt
                with open(os.path.join(out, "summary.json")) as f:
                    best_summary = json.load(f)

    print(f"\nwall time of fresh processes, {args.repeat} interleaved rounds (s):")
    print(f"  {'command':28s} {'best':>6s} {'median':>7s}   all")
    for name, ts in times.items():
        print(f"  {name:28s} {min(ts):6.3f} {statistics.median(ts):7.3f}   "
              + ", ".join(f"{t:.3f}" for t in ts))
    b = {k: min(v) for k, v in times.items()}
    m = {k: statistics.median(v) for k, v in times.items()}
    floor, base = b["numba: first cached call"], b["import numpy+scipy+numba"]
    fm = m["numba: first cached call"] / m["import numpy+scipy+numba"]
    print(f"  numba's first cached call after those imports costs {floor - base:.3f} s (best "
          "against best): no command that imports them and calls a kernel can be below "
          f"{floor / base:.2f}x the numpy+scipy+numba import (median {fm:.2f}x)")
    for a, ref, target in (("der check", "import numpy", 1.5),
                           ("der run", "import numpy+scipy+numba", 1.3)):
        rb, rm = b[a] / b[ref], m[a] / m[ref]
        verdict = "met" if rb <= target else "NOT met"
        print(f"  ratio {a} / {ref}: best {rb:.2f}x, median {rm:.2f}x  "
              f"(target {target}x: {verdict} on best)")

    s = best_summary
    print(f"\nfastest der run ({best_run:.3f} s), from its summary.json:")
    print(f"  wall_time_s (the studies: relax + stability) {s['wall_time_s']:.3f} s")
    print(f"  relax_wall_time_s {s['relax_wall_time_s']:.3f} s, levels: " + ", ".join(
        f"{lv['nodes_per_edge']}/edge {lv['iterations']} it {lv['wall_time_s'] * 1e3:.1f} ms"
        for lv in s.get("relax_levels", [])))
    rest = s["wall_time_s"] - s["relax_wall_time_s"]
    print(f"  stability and the rest of the studies {rest:.3f} s")

    # import time, best of --importtime runs of the same command
    best_imp = None
    for _ in range(args.importtime):
        t, err = timed([PY, "-X", "importtime"] + cmds["der run"][1:])
        rows = parse_importtime(err)
        tot = sum(r[3] for r in rows if r[1] == 0)
        if best_imp is None or tot < best_imp[0]:
            best_imp = (tot, rows, t)
    tot, rows, t_imp = best_imp
    print(f"  imports (-X importtime, best of {args.importtime}): {tot / 1e6:.3f} s "
          f"of that run's {t_imp:.3f} s (importtime itself adds overhead)")
    # stage split in a fresh process: import der.cli, then der.cli.main; the studies' own
    # wall_time_s comes from summary.json (best of the same number of runs)
    # (and the end as the console script ends: flushed, then os._exit)
    drv = ("import time, json, sys, os; t0 = time.perf_counter(); import der.cli; "
           "t1 = time.perf_counter(); rc = der.cli.main(sys.argv[1:]); t2 = time.perf_counter(); "
           "print(json.dumps([t1 - t0, t2 - t1]), file=sys.stderr); sys.stdout.flush(); "
           "sys.stderr.flush(); os._exit(rc)")
    best_split = None
    for _ in range(args.importtime):
        t, err = timed([PY, "-c", drv, "-q", "run", SCENE, "--out", out])
        t_cli, t_main = json.loads(err.strip().splitlines()[-1])
        with open(os.path.join(out, "summary.json")) as f:
            st = json.load(f)["wall_time_s"]
        if best_split is None or t < best_split[0]:
            best_split = (t, t_cli, t_main, st)
    t, t_cli, t_main, st = best_split
    interp = b["python -c pass"]
    print(f"  split of a der run (best of {args.importtime}, {t:.3f} s): interpreter "
          f"{interp:.3f} s, import der.cli {t_cli:.3f} s, scene + results writing "
          f"{t_main - st:.3f} s, the studies {st:.3f} s, exit "
          f"{t - interp - t_cli - t_main:.3f} s")

    # where the studies' time goes, from one cProfile of the same command
    import pstats
    prof = os.path.join(tmp, "run.prof")
    # der.cli.main, not the console script: that ends with os._exit, before cProfile writes
    timed([PY, "-c", f"import cProfile, der.cli; cProfile.run(\"der.cli.main(['-q', 'run', "
           f"{SCENE!r}, '--out', {out!r}])\", {prof!r})"])
    ps = pstats.Stats(prof)
    total = max(v[3] for v in ps.stats.values())

    def cum(file_part, func):
        hits = [(v[1], v[3]) for k, v in ps.stats.items() if file_part in k[0] and k[2] == func]
        return sum(h[0] for h in hits), sum(h[1] for h in hits)

    print(f"\n  one cProfile run ({total:.2f} s under the profiler), cumulative s:")
    for label, fp, fn in (("numba: loading cached kernels (load_overload)",
                           "numba/core/caching", "load_overload"),
                          ("numba: first-call dispatch (_compile_for_args)",
                           "numba/core/dispatcher", "_compile_for_args"),
                          ("der.model.ring.build_ring", "der/model/ring", "build_ring"),
                          ("der.solvers.multilevel.relax_scene", "der/solvers/multilevel",
                           "relax_scene"),
                          ("der.analysis.stability.stability", "der/analysis/stability",
                           "stability"),
                          ("der.studies._base.contact_summary", "der/studies/_base",
                           "contact_summary"),
                          ("scipy.spatial import", "scipy/spatial/__init__", "<module>"),
                          ("scipy.sparse.linalg import", "scipy/sparse/linalg/__init__",
                           "<module>"),
                          ("results writing (der.studies.run.write)", "der/studies/run", "write")):
        n, c = cum(fp, fn)
        print(f"    {label:50s} {c:6.3f}  ({n} calls)")

    by_pkg = {}
    for r in rows:
        by_pkg[top(r[0])] = by_pkg.get(top(r[0]), 0) + r[2]
    print("\n  import time by top-level package (self times summed, ms):")
    for k, v in sorted(by_pkg.items(), key=lambda kv: -kv[1])[:14]:
        print(f"    {k:24s} {v / 1e3:8.1f}")
    pulled = {}
    for r in rows:
        if top(r[0]) != "der" and r[4] and top(r[4]) == "der":
            p = pulled.setdefault(top(r[0]), [0, set()])
            p[0] += r[3]
            p[1].add(r[4])
    print("\n  packages imported first by der's modules (cumulative ms; numpy/scipy/numba are "
          "the baseline's):")
    for k, (v, who) in sorted(pulled.items(), key=lambda kv: -kv[1][0])[:12]:
        tag = " (baseline)" if k in BASE else ""
        print(f"    {k:24s} {v / 1e3:8.1f}{tag}  by {', '.join(sorted(who)[:3])}")
    print("\n  the largest top-level import statements (cumulative ms; an import inside a function "
          "shows up here, whoever made it):")
    for r in sorted((r for r in rows if r[1] == 0), key=lambda r: -r[3])[:8]:
        print(f"    {r[0]:40s} {r[3] / 1e3:8.1f}")
    der_self = sorted((r for r in rows if top(r[0]) == "der"), key=lambda r: -r[2])
    print(f"\n  der's own modules: {sum(r[2] for r in der_self) / 1e3:.1f} ms self time in "
          f"{len(der_self)} modules; the largest (self ms / cumulative ms):")
    for r in der_self[:10]:
        print(f"    {r[0]:40s} {r[2] / 1e3:7.1f} {r[3] / 1e3:8.1f}")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
