"""der beside a peer on the same ring at equal accuracy (issue 16, item 6): PyElastica's damped
Cosserat-rod dynamics against der's static relaxation, to 1 % of the converged energy.

    python benchmarks/bench_peers.py --elastica-python /tmp/peer-venv/bin/python [--repeat 3]

PyElastica is not a dependency of der. It runs in its own environment, as a subprocess of this
script (``--elastica-python``; the PyElastica part of this file imports only numpy and elastica):

    python3.11 -m venv /tmp/peer-venv
    /tmp/peer-venv/bin/pip install pyelastica numpy scipy numba

The ring is ``scenes/square-I-reference.toml``: type-I square, L = 200 mm per edge (one pair of
opposite edges 0.1 % longer), rounded corners L/r = 100, section t x h = 2 x 0.5 mm, E = 200 GPa,
the scene's alpha = EI1/GJ and beta = EI2/GJ, natural out-of-plane curvature kappa_n L/2pi = 0.5
on the edges and the corners (der carries it around the corners too), in-plane curvature 1/r in
the corners.

der (its default keys throughout): the converged energy U* at the scene's reference mesh (100
nodes per edge, 20 per corner). The ring has two stable states of nearly the same energy (U
L/GJ 5.293056, the one der's default relaxation reaches through its multilevel start, and
5.303724, which the relaxation from the flat ring at 100/20 reaches), so a mesh counts only
if its state is U*'s: interpolated onto the reference mesh and relaxed there, it ends in U*
(:func:`reference_state_energy`); PyElastica's final state is checked the same way, through
der's Newton at PyElastica's mesh (it is U*'s: 5.318082 at 25/4). Of the ladder's
meshes within 1 % of U* in U*'s state, the fastest: its warm relaxation time (``der.relax``,
kernels compiled, the best of three calls in a row in each of ``--repeat`` rounds) and a fresh
process doing the same (``python -c "import der; der.relax(...)"``, best of ``--repeat``).

PyElastica (``CosseratRod.ring_rod``, a closed rod): the same rounded square at
``--pe-mesh M MC`` elements per edge and per corner, directors d1 = ring normal (the height),
d3 = tangent; bend matrix diag(EI1, EI2, GJ) of the rectangular section, shear matrix
diag(5/6 GA, 5/6 GA, EA), rest curvature: the flat ring's own in-plane curvature (so the flat
rounded square is stress-free in its plane) and kappa_n out of plane. The flat ring with a
seeded out-of-plane perturbation (Fourier modes 1 to 4 along the ring, at most 1e-4 L) is
integrated with PositionVerlet (the time step ``--cfl`` 0.5 of the stable one; 0.7 blows up)
and damped with ``AnalyticalLinearDamper(uniform_damping_constant=c)`` (``--damping``, default
80 1/s: the fewest steps of a scan over 30 ... 300 1/s at 25/4); it stops when the elastic energy
U (bending + shear) and U + kinetic energy are both within 1 % of U* (so, with the damping, it
stays there). Statics do not depend on inertia, so the masses are scaled (unless
``--no-mass-scaling``) to the stable step of the straight edges: each element's density is raised by
(l_edge / l_e)^2 (the short corner elements), and each element's rotational inertia is at least
rho A l^2 / 3 (a rectangle this thin has shear-rotation modes far above its axial ones). The
stable step is ``l / sqrt(E / rho)``. Reported: steps, simulated
time, wall time of the loop (numba's compilation excluded by a few warm-up steps), the fresh
process's total, the energy at the stop and, with ``--pe-long``, where PyElastica's energy
settles at that mesh. Ratios PyElastica / der come from the same run.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import statistics
import subprocess
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join(ROOT, "scenes", "square-I-reference.toml")
LADDER = [(12, 2), (12, 4), (16, 3), (20, 4), (25, 4), (32, 6), (50, 8)]
REF_MESH = (100, 20)
WARM_CALLS = 3  # der's warm time: the best of this many calls in a row, each round


# ---------------------------------------------------------------------------------------------
# PyElastica part: runs in the peer's interpreter, imports only numpy and elastica
# ---------------------------------------------------------------------------------------------

def _rounded_square(p, M, Mc):
    """Node positions (3, N) of the flat rounded ring, counter-clockwise, and element lengths."""
    n = p["sides"]
    ext = 2 * math.pi / n
    r = p["corner_radius"]
    vecs = []
    psi = 0.0
    for k in range(n):
        straight = p["edge_length"] * p["factors"][k] - 2 * r * math.tan(math.pi / n)
        for _ in range(M):
            vecs.append((straight / M) * np.array([math.cos(psi), math.sin(psi), 0.0]))
        d = ext / Mc
        for j in range(Mc):
            a = psi + (j + 0.5) * d
            vecs.append(2 * r * math.sin(d / 2) * np.array([math.cos(a), math.sin(a), 0.0]))
        psi += ext
    vecs = np.array(vecs)
    x = np.vstack([np.zeros(3), np.cumsum(vecs, axis=0)[:-1]])
    x -= x.mean(axis=0)
    return x.T.copy(), np.linalg.norm(vecs, axis=1)


def elastica_worker(p):
    t_start = time.perf_counter()
    import elastica as ea
    from elastica.rod.cosserat_rod import CosseratRod
    t_import = time.perf_counter() - t_start

    M, Mc = p["mesh"]
    E, rho = p["E"], p["density"]
    t, h = p["width"], p["height"]
    A = t * h
    I_d1 = h * t ** 3 / 12           # about d1 = ring normal: in-plane bending
    I_d2 = t * h ** 3 / 12           # about d2 (width direction): out-of-plane bending
    EI1, EI2, GJ, EA = p["EI1"], p["EI2"], p["GJ"], p["EA"]   # der's (the scene's alpha, beta)
    G = E / (2 * (1 + p["nu"]))
    pos, le = _rounded_square(p, M, Mc)
    N = pos.shape[1]
    tang = np.roll(pos, -1, axis=1) - pos
    tang /= np.linalg.norm(tang, axis=0)
    normal = np.array([0.0, 0.0, 1.0])
    directors = np.zeros((3, 3, N))
    directors[0] = normal[:, None]
    directors[1] = np.cross(tang.T, normal).T
    directors[2] = tang
    rng = np.random.default_rng(p["seed"])
    # a smooth seeded out-of-plane perturbation: Fourier modes 1..4 of the arclength, random
    # amplitudes, largest 1 (times perturbation * L); a nodal white noise would load the stiff
    # shear springs instead of the ring's bending
    s_node = np.r_[0.0, np.cumsum(le)[:-1]] / le.sum() * 2 * math.pi
    pert = sum(rng.standard_normal() * np.cos(k * s_node) + rng.standard_normal()
               * np.sin(k * s_node) for k in range(1, 5))
    pert *= p["perturbation"] * p["edge_length"] / np.abs(pert).max()

    class Sim(ea.BaseSystemCollection, ea.Constraints, ea.Damping):
        pass

    def forces(sim, t=0.0):
        sim.constrain_values(np.float64(t))          # the ring's periodic ghosts
        for blk in sim.final_systems():
            blk.compute_internal_forces_and_torques(np.float64(t))

    l_edge = le.max()
    c_wave = math.sqrt(E / rho)
    dt = p["cfl"] * (l_edge if p["mass_scaling"] else le.min()) / c_wave

    def build(rest_kappa=None, damped=False):
        sim = Sim()
        kw = {} if rest_kappa is None else {"rest_kappa": rest_kappa}
        rod = CosseratRod.ring_rod(N, np.zeros(3), np.array([1.0, 0.0, 0.0]), normal.copy(),
                                   float(le.sum()), base_radius=math.sqrt(A / math.pi),
                                   density=rho, youngs_modulus=E, shear_modulus=G,
                                   position=pos.copy(), directors=directors.copy(), **kw)
        # the rectangular section's stiffness and the (scaled) inertia
        rod.bend_matrix[:] = 0.0
        for i, v in enumerate((EI1, EI2, GJ)):
            rod.bend_matrix[i, i, :] = v
        rod.shear_matrix[:] = 0.0
        for i, v in enumerate((5 / 6 * G * A, 5 / 6 * G * A, EA)):
            rod.shear_matrix[i, i, :] = v
        rho_e = rho * (l_edge / le) ** 2 if p["mass_scaling"] else np.full(N, rho)
        rod.mass[:] = rho_e * A * le
        Irot = np.array([I_d1, I_d2, I_d1 + I_d2])[:, None] * np.ones(N)
        if p["mass_scaling"]:
            Irot = np.maximum(Irot, A * le ** 2 / 3)
        J = rho_e * le * Irot
        rod.mass_second_moment_of_inertia[:] = 0.0
        rod.inv_mass_second_moment_of_inertia[:] = 0.0
        for i in range(3):
            rod.mass_second_moment_of_inertia[i, i, :] = J[i]
            rod.inv_mass_second_moment_of_inertia[i, i, :] = 1.0 / J[i]
        sim.append(rod)
        if damped:
            sim.dampen(rod).using(ea.AnalyticalLinearDamper,
                                  uniform_damping_constant=p["damping"], time_step=dt)
        sim.finalize()
        return sim, rod

    # rest curvature: the flat ring's own (PyElastica's discrete) in-plane curvature, so that the
    # flat rounded square is stress-free in its plane, and kappa_n out of plane
    sim0, rod0 = build()
    forces(sim0)
    kn = 2 * math.pi * p["kappa_n_L_2pi"] / p["edge_length"]
    rk = np.array(rod0.kappa, copy=True)
    rk[1, :] = p["kappa_sign"] * kn
    sim, rod = build(rest_kappa=rk, damped=True)
    rod.position_collection[2, :] += pert
    stepper = ea.PositionVerlet()
    U_target = p["U_target"]

    def energies():
        forces(sim)
        U = float(rod.compute_bending_energy() + rod.compute_shear_energy())
        K = float(rod.compute_translational_energy() + rod.compute_rotational_energy())
        return U, K

    U0, _ = energies()
    time_s = np.float64(0.0)
    warm = 5                                   # numba compiles here, outside the timed loop
    for _ in range(warm):
        time_s = stepper.step(sim, time_s, dt)
    check = p["check_every"]
    steps, hist = warm, []
    t0 = time.perf_counter()
    reached = first = None
    while steps < p["max_steps"]:
        for _ in range(check):
            time_s = stepper.step(sim, time_s, dt)
        steps += check
        U, K = energies()
        if not math.isfinite(U):
            break
        if len(hist) < 2000 and steps % (check * 10) == 0:
            hist.append((steps, U, K))
        if first is None and abs(U / U_target - 1) <= p["tol"]:
            first = dict(steps=steps, wall_s=time.perf_counter() - t0, U_J=U, K_J=K)
        if reached is None and abs(U / U_target - 1) <= p["tol"] and \
                (U + K) <= (1 + p["tol"]) * U_target:
            reached = dict(steps=steps, sim_time_s=float(time_s),
                           wall_s=time.perf_counter() - t0, U_J=U, K_J=K)
            if not p["long"]:
                break
        if p["long"] and K < 1e-10 * U and steps > 20 * check:
            break
    wall = time.perf_counter() - t0
    U, K = energies()
    return dict(elastica_version=getattr(ea, "__version__", None) or _version(),
                x_end=rod.position_collection.T.tolist(),
                d1_end=rod.director_collection[0].T.tolist(),
                n_elements=N, dt=dt, damping=p["damping"], cfl=p["cfl"], U0_J=U0,
                import_s=t_import, reached=reached, first_U_within=first, steps_run=steps,
                loop_wall_s=wall,
                U_end_J=U, K_end_J=K, sim_time_end_s=float(time_s),
                per_step_us=wall / max(steps - warm, 1) * 1e6, hist=hist[-50:],
                total_in_process_s=time.perf_counter() - t_start)


def _version():
    try:
        from importlib.metadata import version
        return version("pyelastica")
    except Exception:
        return "unknown"


# ---------------------------------------------------------------------------------------------
# der part: runs in der's interpreter
# ---------------------------------------------------------------------------------------------

def scene_text():
    """The reference scene without its [path] table (the path's curvature range would ask for
    a finer mesh than the static ring at kappa_n L/2pi = 0.5 needs)."""
    with open(SCENE) as f:
        return re.sub(r"(?ms)^\[path\].*?(?=^\[|\Z)", "", f.read())


def der_relax(mesh):
    import der
    sc = der.load_scene(scene_text(), {"mesh.nodes_per_edge": mesh[0],
                                       "mesh.nodes_per_corner": mesh[1]})
    t0 = time.perf_counter()
    eq = der.relax(sc, stability=False, progress=False)
    return eq, time.perf_counter() - t0


def reference_state_energy(ref, ring, state):
    """U L/GJ at the reference mesh of the stable state that ``state`` (on ``ring``, a coarser
    mesh of the same rounded ring) belongs to: the state interpolated onto the reference mesh
    (der.solvers.start.prolong) and relaxed there by Newton from it. The ring has two stable
    states of nearly the same energy (5.303724 and 5.293056 at 100/20), so an energy within 1 %
    of U* does not say which one a coarse mesh is in; this does."""
    from der.solvers.newton import relax
    from der.solvers.start import prolong

    r = relax(ref.model, prolong(ring, state, ref.ring), tol=1e-8, homotopy=())
    return r.energy if r.converged else float("nan")


def iterations(eq):
    """'13+7': the Newton iterations of each multilevel level, coarsest first."""
    return "+".join(str(lv["iterations"]) for lv in eq.levels)


def state_word(ref, u_ref):
    """Whether ``u_ref`` (from :func:`reference_state_energy`) is U*'s state, in words."""
    if not math.isfinite(u_ref):
        return "state check failed (the relaxation at the reference mesh did not converge)"
    if abs(u_ref / ref.energy_UL_GJ - 1) < 1e-8:
        return "U*'s state"
    return f"the other state ({u_ref:.6f} at the reference)"


def elastica_state_check(ref, pe_mesh, result):
    """(der's U L/GJ at PyElastica's mesh relaxed from PyElastica's final state, the U L/GJ at
    the reference mesh of the state that belongs to, :func:`reference_state_energy`), NaN where
    a relaxation does not converge. PyElastica's nodes are der's at the same mesh (the rounded
    square from the start of side 0's straight part, counter-clockwise, within 7e-5 L; d1 the
    ring normal in both; its corner elements are the arcs' chords), so its final positions and
    d1 directors make a der state, which der's Newton relaxes to the nearest equilibrium of
    der's model."""
    from der.model.rod import RodState
    from der.solvers.newton import relax

    eq, _ = der_relax(tuple(pe_mesh))
    L = eq.ring.L
    x = np.asarray(result["x_end"]) / L
    s = RodState.from_positions(x - x.mean(0), np.asarray(result["d1_end"]))
    r = relax(eq.model, s, tol=1e-8, homotopy=())
    if not r.converged:
        return float("nan"), float("nan")
    return r.energy, reference_state_energy(ref, eq.ring, r.state)


FRESH = """import sys, time, re
t0 = time.perf_counter()
sys.path.insert(0, {root!r})
import der
text = re.sub(r"(?ms)^\\[path\\].*?(?=^\\[|\\Z)", "", open({scene!r}).read())
sc = der.load_scene(text, {{"mesh.nodes_per_edge": {m}, "mesh.nodes_per_corner": {mc}}})
eq = der.relax(sc, stability=False, progress=False)
print(eq.energy_J, time.perf_counter() - t0)
"""


def der_fresh(mesh):
    code = FRESH.format(root=ROOT, scene=SCENE, m=mesh[0], mc=mesh[1])
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT).stdout.split()
    return time.perf_counter() - t0, float(out[0]), float(out[1])


def run_elastica(py, params):
    t0 = time.perf_counter()
    p = subprocess.run([py, os.path.abspath(__file__), "--worker", json.dumps(params)],
                       capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"PyElastica worker failed ({py}):\n{p.stderr[-3000:]}")
    res = json.loads(p.stdout.strip().splitlines()[-1])
    res["process_wall_s"] = wall
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--elastica-python", default="/tmp/peer-venv/bin/python",
                    help="an interpreter with pyelastica installed (default /tmp/peer-venv)")
    ap.add_argument("--repeat", type=int, default=3, help="best of N, interleaved (default 3)")
    ap.add_argument("--tol", type=float, default=0.01, help="relative energy accuracy (0.01)")
    ap.add_argument("--pe-mesh", type=int, nargs=2, default=[25, 4], metavar=("M", "MC"),
                    help="PyElastica elements per edge and per corner (default 25 4)")
    ap.add_argument("--damping", type=float, default=80.0,
                    help="uniform damping constant c, 1/s (default 80, the fastest of a scan)")
    ap.add_argument("--cfl", type=float, default=0.5)
    ap.add_argument("--no-mass-scaling", action="store_true")
    ap.add_argument("--max-steps", type=int, default=3_000_000)
    ap.add_argument("--pe-long", action="store_true",
                    help="also run PyElastica on until it is at rest (its own converged energy)")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(elastica_worker(json.loads(args.worker))))
        return

    sys.path.insert(0, ROOT)
    import der
    print(f"der {der.__version__} from {os.path.dirname(der.__file__)}; PyElastica in "
          f"{args.elastica_python}")
    ref, _ = der_relax(REF_MESH)
    U_ref = ref.energy_J
    sc, st = ref.scene, ref.ring.stiff
    print(f"der at the reference mesh {REF_MESH[0]}/{REF_MESH[1]}: U* = {U_ref:.6f} J "
          f"(U L/GJ = {ref.energy_UL_GJ:.6f}), {ref.status}")
    print(f"\nder mesh ladder (target |U/U* - 1| <= {args.tol:.0%}, in U*'s state: the state "
          f"interpolated onto {REF_MESH[0]}/{REF_MESH[1]} and relaxed there is U*):")
    chosen, best = None, None
    for mesh in LADDER:
        try:
            eq, _ = der_relax(mesh)
        except Exception as e:                      # a mesh the scene checks refuse
            print(f"  {mesh[0]:3d}/{mesh[1]:<3d} refused: {e}")
            continue
        if not eq.converged:
            print(f"  {mesh[0]:3d}/{mesh[1]:<3d} NOT CONVERGED ({eq.status}): {eq.message}")
            continue
        err = eq.energy_J / U_ref - 1
        tw = min(der_relax(mesh)[1] for _ in range(args.repeat))
        word = state_word(ref, reference_state_energy(ref, eq.ring, eq.state))
        same = word == "U*'s state"
        print(f"  {mesh[0]:3d}/{mesh[1]:<3d} U = {eq.energy_J:.6f} J  {err:+.3%}  "
              f"{iterations(eq):>7s} Newton iterations  warm {tw * 1e3:6.1f} ms  {word}")
        if abs(err) <= args.tol and same and (best is None or tw < best):
            chosen, best = mesh, tw
    if chosen is None:
        raise SystemExit(f"no mesh of the ladder is within {args.tol:.0%} of U* in U*'s state")
    print(f"  the fastest within {args.tol:.0%} in U*'s state: {chosen[0]}/{chosen[1]} nodes "
          "per edge/corner")

    r = sc.ring
    params = dict(sides=r.sides, edge_length=r.edge_length,
                  factors=[x / r.edge_length for x in r.edge_lengths],
                  corner_radius=r.corner_radius, width=sc.section.width,
                  height=sc.section.height, E=sc.material.E, nu=sc.material.nu,
                  density=sc.material.density, EI1=st.EI1, EI2=st.EI2, GJ=st.GJ, EA=st.EA,
                  kappa_n_L_2pi=sc.curvature.out_of_plane, kappa_sign=1.0,
                  perturbation=1e-4, seed=0, mesh=list(args.pe_mesh), cfl=args.cfl,
                  mass_scaling=not args.no_mass_scaling, U_target=U_ref, tol=args.tol,
                  check_every=100, max_steps=args.max_steps, long=False)
    params["damping"] = args.damping

    # interleaved: der warm, der fresh, PyElastica fresh; best and median of --repeat
    warm, fresh, pe = [], [], []
    der_relax(chosen)
    der_fresh(chosen)                                 # numba's cache and the file cache warm
    for _ in range(args.repeat):
        # warm: the best of WARM_CALLS calls in a row (the first after PyElastica's run finds
        # the caches cold: 1.5-1.8x slower)
        runs = [der_relax(chosen) for _ in range(WARM_CALLS)]
        eq, t = min(runs, key=lambda r: r[1])
        warm.append(t)
        fresh.append(der_fresh(chosen))
        pe.append(run_elastica(args.elastica_python, params))
    e = pe[0]
    print(f"\nPyElastica {e['elastica_version']}: ring_rod, {e['n_elements']} elements "
          f"({args.pe_mesh[0]}/edge, {args.pe_mesh[1]}/corner), PositionVerlet dt = "
          f"{e['dt']:.3e} s (cfl {args.cfl}), AnalyticalLinearDamper uniform c = "
          f"{params['damping']:.1f} 1/s, mass scaling {'on' if params['mass_scaling'] else 'off'}")
    print(f"  flat ring U0 = {e['U0_J']:.6f} J; per step {e['per_step_us']:.1f} us")
    for i, x in enumerate(pe):
        rc = x["reached"]
        if rc:
            print(f"  run {i}: reached {args.tol:.0%} at step {rc['steps']} (t = "
                  f"{rc['sim_time_s']:.4f} s simulated), U = {rc['U_J']:.6f} J "
                  f"({rc['U_J'] / U_ref - 1:+.3%}), K = {rc['K_J']:.2e} J; loop "
                  f"{rc['wall_s']:.2f} s, fresh process {x['process_wall_s']:.2f} s")
            f1 = x["first_U_within"]
            print(f"         (U alone first within {args.tol:.0%} at step {f1['steps']}, loop "
                  f"{f1['wall_s']:.2f} s, K = {f1['K_J']:.2e} J then)")
        else:
            print(f"  run {i}: NOT reached in {x['steps_run']} steps ({x['loop_wall_s']:.1f} s)"
                  f"; U = {x['U_end_J']:.6f} J ({x['U_end_J'] / U_ref - 1:+.3%}), K = "
                  f"{x['K_end_J']:.2e} J")
            for s_, u_, k_ in x["hist"][-8:]:
                print(f"      step {s_}: U = {u_:.6f} J, K = {k_:.2e} J")
    if pe[0]["reached"]:
        u_pe, u_pe_ref = elastica_state_check(ref, args.pe_mesh, pe[0])
        word = state_word(ref, u_pe_ref)
        print(f"  PyElastica's state (run 0), relaxed by der at {args.pe_mesh[0]}/"
              f"{args.pe_mesh[1]}: U L/GJ = {u_pe:.6f}, at {REF_MESH[0]}/{REF_MESH[1]} "
              f"{u_pe_ref:.6f}: {word}"
              + ("" if word == "U*'s state" else ": the comparison is NOT at equal accuracy"))
    fr = [f[0] for f in fresh]
    print(f"\nder at {chosen[0]}/{chosen[1]}: U = {eq.energy_J:.6f} J "
          f"({eq.energy_J / U_ref - 1:+.3%}), {iterations(eq)} Newton iterations; warm "
          f"best {min(warm) * 1e3:.1f} ms, median {statistics.median(warm) * 1e3:.1f} ms; "
          f"fresh process best {min(fr):.2f} s, median {statistics.median(fr):.2f} s "
          f"(in-process {min(f[2] for f in fresh):.2f} s)")
    if all(x["reached"] for x in pe):
        loops = [x["reached"]["wall_s"] for x in pe]
        procs = [x["process_wall_s"] for x in pe]
        print(f"PyElastica to {args.tol:.0%}: loop best {min(loops):.2f} s, median "
              f"{statistics.median(loops):.2f} s; fresh process best {min(procs):.2f} s, "
              f"median {statistics.median(procs):.2f} s")
        print(f"ratio PyElastica / der, warm (loop / der.relax): best "
              f"{min(loops) / min(warm):.0f}x, median "
              f"{statistics.median(loops) / statistics.median(warm):.0f}x")
        print(f"ratio PyElastica / der, fresh processes: best {min(procs) / min(fr):.1f}x, "
              f"median {statistics.median(procs) / statistics.median(fr):.1f}x")
    if args.pe_long:
        lp = run_elastica(args.elastica_python, {**params, "long": True})
        print(f"\nPyElastica run on to rest ({lp['steps_run']} steps, "
              f"{lp['sim_time_end_s']:.3f} s simulated, {lp['loop_wall_s']:.1f} s): U = "
              f"{lp['U_end_J']:.6f} J ({lp['U_end_J'] / U_ref - 1:+.3%} from der's U*), "
              f"K = {lp['K_end_J']:.2e} J")


if __name__ == "__main__":
    main()
