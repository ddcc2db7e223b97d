"""Benchmark: the self-contact check (der.analysis.contact.self_contact, KD-tree) on the relaxed
type-I square (scenes/square-I.toml) at increasing mesh sizes, against the relaxation itself.

    python benchmarks/bench_contact.py                       # 50 200 800 2000 nodes per edge
    python benchmarks/bench_contact.py --meshes 50 200 --all-pairs
    python benchmarks/bench_contact.py --on-off           # the contact model's cost, 50 per edge
    python benchmarks/bench_contact.py --on-off --der ../other-checkout

Columns: nodes per edge, total nodes N, warm wall time of ``relax_scene`` (one run, numba
compiled), best-of-``--repeat`` time of ``self_contact`` with the thickness max(t, h) as
``der run`` calls it, their ratio, its peak traced memory (tracemalloc: numpy and Python
allocations) and the rise of the peak resident set of a fresh process during one check (VmHWM,
reset through /proc/self/clear_refs: also counts the KD-tree's and numba's own allocations), the
same for the barrier's pair search and assembly (``close_pairs`` within h + 0.5 h and
``contact_energy``), and the time of ``max_step_before_contact`` for smooth steps of amplitude
1e-3 L and 1e-2 L. With ``--all-pairs`` the old O(N^2) check (der.kernels.reference) too, up
to 800 nodes per edge. Target (issue #15): at 800 nodes per edge, under 10 % of the relaxation
and under 100 MB.

``--on-off``: the contact model's cost (issue #15, target at most 2x): square-I at
``--on-off-mesh`` nodes per edge (50), warm, without and with ``[contact]`` (its defaults), the
two run in turn (off, on, off, on, ...): the relaxation at natural curvature 0.5 (no contact
reached) and 1 (stacked circles, the barrier active), best of ``--relax-repeat`` runs, and the
path in ``curvature.out_of_plane`` from 0 to 1.2 with stability and branch switching (the
branch followed reaches the stacked circles), once. ``--der PATH``: time the der of another
checkout (e.g. a worktree of an older commit) with this script.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "scenes" / "square-I.toml"
if "--der" in sys.argv:  # the der of another checkout
    sys.path.insert(0, str(Path(sys.argv[sys.argv.index("--der") + 1]).resolve()))
else:
    sys.path.insert(0, str(ROOT))  # the der of this checkout


def _hwm_reset():
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def _status_kb(key):
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key):
                return int(line.split()[1])
    return 0


def measure(fn, repeat):
    """(best seconds, tracemalloc peak MB, result)."""
    best, out = np.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    tracemalloc.start()
    fn()
    peak = tracemalloc.get_traced_memory()[1] / 1e6
    tracemalloc.stop()
    return best, peak, out


RSS = """
import sys
import numpy as np
sys.path.insert(0, sys.argv[1])
from bench_contact import _hwm_reset, _status_kb
from der.analysis.contact import self_contact
x = np.load(sys.argv[2])
self_contact(x, float(sys.argv[3]))  # compiled, warm
rss0 = _status_kb("VmRSS:")
ok = _hwm_reset()
self_contact(x, float(sys.argv[3]))
print((_status_kb("VmHWM:") - rss0) / 1e3 if ok else float("nan"))
"""


def rss_rise(x, thick):
    """Rise of the peak resident set (MB) of a fresh process during one ``self_contact``:
    counts what tracemalloc does not see (the KD-tree's C++ and numba's allocations)."""
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "x.npy"
        np.save(f, x)
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        out = subprocess.run([sys.executable, "-c", RSS, str(ROOT / "benchmarks"), str(f),
                              repr(thick)], capture_output=True, text=True, env=env)
    try:
        return max(float(out.stdout.split()[-1]), 0.0)
    except (IndexError, ValueError):
        return float("nan")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", type=int, nargs="+", default=[50, 200, 800, 2000])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--relax-repeat", type=int, default=2)
    ap.add_argument("--all-pairs", action="store_true", help="also time the old O(N^2) check")
    ap.add_argument("--on-off", action="store_true", help="contact on against off, and stop")
    ap.add_argument("--on-off-mesh", type=int, default=50)
    ap.add_argument("--der", help="the checkout whose der is timed (default this one)")
    args = ap.parse_args(argv)
    if args.on_off:
        return on_off(args.on_off_mesh, args.relax_repeat)

    import der
    from der.analysis.contact import (close_pairs, contact_energy, max_step_before_contact,
                                      self_contact)
    from der.kernels.reference import self_contact_all_pairs
    from der.solvers.multilevel import relax_scene

    print(f"der from {Path(der.__file__).parent}")
    warm = der.load_scene(SCENE, [("mesh.nodes_per_edge", 12)])
    relax_scene(warm)  # compile
    head = (f"{'m':>5} {'N':>6} {'relax s':>8} {'check s':>8} {'ratio':>7} {'trace MB':>8} "
            f"{'rss MB':>7} {'pairs s':>8} {'ratio':>7} {'trace MB':>8} {'dmin/thick':>10} "
            f"{'ccd 1e-3':>8} {'ccd 1e-2':>8}")
    if args.all_pairs:
        head += f" {'all-pairs s':>11} {'MB':>7}"
    print(head)
    for m in args.meshes:
        scene = der.load_scene(SCENE, [("mesh.nodes_per_edge", m)])
        t_relax = np.inf
        for _ in range(args.relax_repeat):
            t = time.perf_counter()
            ring, _, r = relax_scene(scene)
            t_relax = min(t_relax, time.perf_counter() - t)
        x = r.state.x * ring.L
        thick = max(scene.section.width, scene.section.height)
        if m == args.meshes[0]:
            self_contact(x, thick)  # compile
            close_pairs(x, thick, 2)
        rss_chk = rss_rise(x, thick)
        t_chk, tr_chk, (hit, dmin, _) = measure(
            lambda x=x, thick=thick: self_contact(x, thick), args.repeat)
        # the barrier's work per Newton iteration: pairs within d + dhat, energy and Hessian
        xd, d = r.state.x, scene.section.height / ring.L
        skip = max(2, int(np.ceil(3 * 1.5 * d / ring.lbar.min())))

        def barrier(xd=xd, d=d, skip=skip):
            i, j, _ = close_pairs(xd, 1.5 * d, skip)
            return contact_energy(xd, i, j, d, 0.5 * d, 1.0)

        if m == args.meshes[0]:
            barrier()
        t_bar, tr_bar, _ = measure(barrier, args.repeat)
        # continuous collision detection of a smooth step of amplitude 1e-3 L and 1e-2 L
        th = np.linspace(0, 2 * np.pi, len(xd), endpoint=False)
        field = np.c_[np.sin(3 * th + 1), np.cos(2 * th), np.sin(5 * th)]
        if m == args.meshes[0]:
            max_step_before_contact(xd, 1e-3 * field, d, skip)
        t_ccd = [measure(lambda a=a, xd=xd, f=field, d=d, s=skip:
                         max_step_before_contact(xd, a * f, d, s), 1)[0]
                 for a in (1e-3, 1e-2)]
        line = (f"{m:5d} {ring.n_nodes:6d} {t_relax:8.3f} {t_chk:8.4f} {t_chk / t_relax:7.2%} "
                f"{tr_chk:8.2f} {rss_chk:7.1f} {t_bar:8.4f} {t_bar / t_relax:7.2%} "
                f"{tr_bar:8.2f} {dmin / thick:10.4f} {t_ccd[0]:8.4f} {t_ccd[1]:8.4f}")
        if args.all_pairs and m <= 800:
            t_old, tr_old, old = measure(
                lambda x=x, thick=thick: self_contact_all_pairs(x, thick), 1)
            assert old[0] == hit and abs(old[1] - dmin) <= 1e-12 * dmin
            line += f" {t_old:11.3f} {tr_old:7.0f}"
        print(line, flush=True)


def _interleaved(fns, repeat):
    """Best-of-``repeat`` seconds and last result of each of ``fns``, run in turn (A, B, A, B,
    ...) so that a change in the machine's load falls on all of them alike."""
    best, out = [np.inf] * len(fns), [None] * len(fns)
    for _ in range(repeat):
        for k, fn in enumerate(fns):
            t = time.perf_counter()
            out[k] = fn()
            best[k] = min(best[k], time.perf_counter() - t)
    return best, out


def _relax_case(m, curv, contact):
    import der
    from der.solvers.multilevel import relax_scene

    over = [("mesh.nodes_per_edge", m), ("curvature.out_of_plane", curv)]
    if contact:
        over.append(("contact.stiffness", 1.0))
    scene = der.load_scene(SCENE, over)

    def run():
        ring, model, r = relax_scene(scene)
        d = model.contact.min_distance(r.state.x)[0] / model.contact.d if contact else np.nan
        return f"{r.status}, {r.iterations} it, U L/GJ {r.energy:.6g}, dmin/d {d:.4f}"
    return run


def _path_case(m, contact, stop=1.2):
    import der
    from der.studies.path import compute

    over = [("mesh.nodes_per_edge", m), ("path.from", 0.0), ("path.to", stop)]
    if contact:
        over.append(("contact.stiffness", 1.0))
    scene = der.load_scene(SCENE, over).with_table("path")

    def run():
        p = compute(scene, progress=False)
        c = p.contact or {}
        d = c.get("path_min_edge_distance_over_thickness", np.nan)
        first = [e["param"] for e in c.get("path_contact_points", []) if e["kind"] == "contact"]
        return (f"{p.status}, {len(p.points)} points, {len(p.segments) - 1} branches, "
                f"{p.newton_iterations} Newton, dmin/d {d:.4f}, contact at {first}")
    return run


def on_off(m, repeat):
    """The contact model's cost: wall time with ``[contact]`` over without, at ``m`` per edge."""
    import der

    print(f"der from {Path(der.__file__).parent}; square-I, {m} nodes per edge, best of {repeat}")
    _relax_case(16, 1.0, True)()  # compile everything once
    _path_case(16, True, 0.2)()
    cases = [("relax, curvature 0.5", lambda c: _relax_case(m, 0.5, c), repeat),
             ("relax, curvature 1.0", lambda c: _relax_case(m, 1.0, c), repeat),
             ("path 0 -> 1.2", lambda c: _path_case(m, c), 1)]
    print(f"{'case':>22} {'off s':>8} {'on s':>8} {'on/off':>7}  results (off | on)")
    for name, make, rep in cases:
        (t_off, t_on), (r_off, r_on) = _interleaved([make(False), make(True)], rep)
        print(f"{name:>22} {t_off:8.3f} {t_on:8.3f} {t_on / t_off:7.2f}  {r_off} | {r_on}",
              flush=True)


if __name__ == "__main__":
    main()
