"""Multistability by brute force: relax the type-I square from many seeded starts.

Each start is the flat ring pushed by a seeded smooth perturbation of a given amplitude (``relax``
keys ``seed``, ``perturbation``, ``start``); each result is checked for stability and for self-
contact (the model has no contact: two parts of the ring closer than the section's larger side,
away from each other along the ring, mean the state is reached only through self-penetration and
is not physical). Distinct stable states are listed by energy and by which sides lie on top.

    python examples/multistability_sweep.py [--quick]   # --quick: 20 nodes per edge, 10 starts

Pushes from the flat ring, small or large, all find the same physical state (a large push along
the flat ring's lowest eigenvector can land in a zero-energy state that passes through itself).
The lower state is found by a curvature history: relax at a larger kappa_n, then go back to 0.5
from there. Writes results/examples/multistability/states.csv.
"""
import argparse
import csv
import itertools
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

import der

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "examples" / "multistability"


def self_contact(scene, x):
    """Smallest distance (/ L) between nodes more than 0.1 L apart along the ring, and whether
    it is below the section's larger side."""
    n = len(x)
    per_side = n // scene.ring.sides
    pairs = cKDTree(x).query_pairs(r=0.2, output_type="ndarray")
    gap = np.abs(pairs[:, 0] - pairs[:, 1])
    far = np.minimum(gap, n - gap) > 0.1 * per_side   # more than ~0.1 L apart
    d = np.linalg.norm(x[pairs[far, 0]] - x[pairs[far, 1]], axis=1)
    dmin = float(d.min()) if len(d) else np.inf
    return dmin, dmin < max(scene.section.width, scene.section.height) / scene.ring.edge_length


def on_top(scene, x):
    """Sign of each side midpoint's height above the ring's mean plane, e.g. '+-+-'. The plane
    is the nodes' least-squares plane (its normal the smallest principal axis, turned to +z),
    not z = const: a relaxed state may come out tilted (the flat ring's lowest eigenvector is
    degenerate, so the start along it, and the placement of the state it reaches, can turn)."""
    c = x - x.mean(0)
    normal = np.linalg.eigh(c.T @ c)[1][:, 0]
    normal *= 1.0 if normal[2] >= 0 else -1.0
    per_side = len(x) // scene.ring.sides
    z = c[np.arange(scene.ring.sides) * per_side + per_side // 2] @ normal
    return "".join("+" if v > 1e-6 else "-" if v < -1e-6 else "0" for v in z)


def canonical(top):
    """The type-I square is symmetric under turning by a side and under reversal: one name."""
    turns = [top[k:] + top[:k] for k in range(len(top))]
    return min(turns + [t[::-1] for t in turns])


def main(quick=False, out=OUT):
    """Returns the distinct stable, contact-free states as a list of (U L/GJ, on_top)."""
    seeds = range(2) if quick else range(6)
    amplitudes = (1e-3, 0.3) if quick else (1e-3, 0.03, 0.3)
    mesh = {"mesh.nodes_per_edge": 20 if quick else 50}
    starts = [(start, amp, seed) for start, amp, seed in
              itertools.product(("perturbed", "eigenvector"), amplitudes, seeds)]
    starts += [(f"from kappa {k}", 1e-3, 0) for k in (0.3, 0.8)]  # curvature history
    rows, states = [], []
    path = ROOT / "scenes" / "square-I.toml"
    for start, amp, seed in starts:
        sc = der.load_scene(path, {**mesh, "relax.seed": seed, "relax.perturbation": amp,
                                   "output.vtk": False})
        if start.startswith("from kappa"):  # relaxed at another curvature, then brought back
            k = float(start.split()[-1])
            first = der.relax(sc.with_values({"curvature.out_of_plane": k}), stability=False)
            eq = der.relax(sc, start=first, stability=True)
        else:
            eq = der.relax(sc.with_values({"relax.start": start}), stability=True)
        if not eq.converged:  # a failed start is a result of the sweep, not its end
            print(f"{start:14s} amp {amp:<6g} seed {seed}: {eq.status}: {eq.message}")
            rows.append([start, amp, seed, eq.status, "", "", "", ""])
            continue
        x = eq.positions / sc.ring.edge_length
        dmin, contact = self_contact(sc, x)
        top = on_top(sc, x)
        verdict = f"index {eq.index}" + (", SELF-CONTACT" if contact else "")
        print(f"{start:14s} amp {amp:<6g} seed {seed}: U L/GJ = {eq.energy_UL_GJ:.6f}, "
              f"{verdict}, on top {top}")
        rows.append([start, amp, seed, eq.status, eq.energy_UL_GJ, eq.index, top, contact])
        u = eq.energy_UL_GJ
        if eq.stable and not contact and not any(
                abs(v - u) < 1e-6 * abs(v) and t == canonical(top) for v, t in states):
            states.append((u, canonical(top)))
    Path(out).mkdir(parents=True, exist_ok=True)
    with open(Path(out) / "states.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["start", "perturbation", "seed", "status", "U_L_GJ", "index", "on_top",
                    "self_contact"])
        w.writerows(rows)
    states.sort()
    print("distinct stable states: " + "; ".join(f"U L/GJ = {u:.6f} ({t})" for u, t in states))
    return states


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="coarse mesh, 10 starts")
    main(**vars(ap.parse_args()))
