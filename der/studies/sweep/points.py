"""The point studies of a sweep: what runs at each point and the row it gives (a registry:
:data:`STUDIES`, :func:`register`, :func:`point_study`), and the multistability windows of a
path point."""
from __future__ import annotations

import importlib
import json
from dataclasses import dataclass

import numpy as np

KEY_COLUMNS = ("hash", "status", "message")
OK = ("converged", "completed", "ok")   # the statuses of a point that succeeded


@dataclass(frozen=True)
class PointStudy:
    """A study a sweep can run at each point. ``target``: ``"module:function"``, a function of a
    :class:`der.scene.Scene` returning ``(status, message, rows)`` (``rows`` a list of dicts of
    plain values, one per table row: one for relax, path and bend; one per stable state for
    ``states``). ``columns``: ``(name, dtype)`` of the rows' outputs (float, int or str; a
    str column holds JSON text for lists). ``plot``: the output drawn by default."""

    name: str
    target: str
    columns: tuple
    plot: str


STUDIES: dict = {}


def register(study: PointStudy) -> PointStudy:
    """Make ``study`` available to sweeps (``der sweep --study NAME``)."""
    STUDIES[study.name] = study
    return study


def point_study(name: str) -> PointStudy:
    """The registered point study ``name`` (or ``der.studies.NAME.SWEEP``); SceneError if none."""
    if name not in STUDIES:
        try:
            mod = importlib.import_module(f"der.studies.{name}")
        except ImportError:
            mod = None
        if mod is not None and isinstance(getattr(mod, "SWEEP", None), PointStudy):
            register(mod.SWEEP)
    if name not in STUDIES:
        from der.scene import SceneError

        raise SceneError(f"unknown sweep study {name!r} (known: {', '.join(STUDIES)})", "--study")
    return STUDIES[name]


# ------------------------------------------------------------------------------ point studies

def relax_rows(scene):
    """The relaxation with stability: U L/GJ, J, stable, index, Newton iterations, self-contact."""
    from der.studies import relax

    eq = relax.compute(scene, progress=False, stability=True)
    contact = (eq.contact or {}).get("self_contact")
    row = {"U_L_GJ": eq.energy_UL_GJ, "energy_J": eq.energy_J,
           "stable": None if eq.stable is None else int(eq.stable), "index": eq.index,
           "iterations": eq.iterations, "self_contact": None if contact is None else int(contact)}
    return eq.status, eq.message, [row]


def path_rows(scene):
    """The path study: folds, multistability windows (:func:`multistability_windows`)."""
    from der.studies import path as study

    p = study.compute(scene, progress=False)
    windows, most = multistability_windows(p)
    row = {"path_param": p.param, "n_points": len(p.points), "n_folds": len(p.folds),
           "folds": json.dumps([e.param for e in p.folds]),
           "n_branch_points": len(p.branch_points), "n_windows": len(windows),
           "windows": json.dumps([list(w) for w in windows]), "max_stable": most}
    return p.status, p.message, [row]


def bend_rows(scene):
    """The bending study: the number of distinct stable states released (symmetry images of
    another counted once) and their energies."""
    from der.studies import bending

    b = bending.compute(scene, progress=False)
    energies = sorted(d.energy for d in b.stable_states if d.image_of is None)
    row = {"n_stable_states": len(energies), "stable_energies": json.dumps(energies),
           "lowest_U_L_GJ": energies[0] if energies else None}
    return b.status, b.message, [row]


register(PointStudy("relax", "der.studies.sweep:relax_rows",
                    (("U_L_GJ", float), ("energy_J", float), ("stable", int), ("index", int),
                     ("iterations", int), ("self_contact", int)), "U_L_GJ"))
register(PointStudy("path", "der.studies.sweep:path_rows",
                    (("path_param", str), ("n_points", int), ("n_folds", int), ("folds", str),
                     ("n_branch_points", int), ("n_windows", int), ("windows", str),
                     ("max_stable", int)), "windows"))
register(PointStudy("bend", "der.studies.sweep:bend_rows",
                    (("n_stable_states", int), ("stable_energies", str),
                     ("lowest_U_L_GJ", float)), "n_stable_states"))


def _stable_runs(path):
    """Maximal runs of consecutive stable points of each traced segment, monotone in the
    parameter: lists of (lam, U) sorted by lam, at least two points each."""
    runs = []
    for seg in path.segments:
        cur, direction = [], 0
        for p in seg.points:
            if not p.stable:
                cur, direction = _close(runs, cur), 0
                continue
            if cur:
                d = np.sign(p.lam - cur[-1][0])
                if direction and d and d != direction:  # the run turns back: a new one
                    cur, direction = _close(runs, cur), 0
                    cur = [runs[-1][-1]] if runs and runs[-1][-1][0] != p.lam else []
                direction = direction or d
            cur.append((float(p.lam), float(p.energy)))
        _close(runs, cur)
    return runs


def _close(runs, cur):
    if len(cur) >= 2:
        runs.append(sorted(cur))
    return []


def distinct(values, rtol=1e-6) -> list:
    """The sorted values, those within ``rtol`` (relative to max(1, |v|)) of the previous one
    left out (a symmetry image of a state counts once)."""
    out = []
    for e in sorted(values):
        if not out or abs(e - out[-1]) > rtol * max(1.0, abs(e)):
            out.append(e)
    return out


def multistability_windows(path, rtol=1e-6):
    """The multistability windows of a path: the parameter ranges where two or more stable
    equilibria of different energy coexist on the traced path and its followed branches.

    The stable points of each segment form runs (consecutive stable points, monotone in the
    parameter); at a parameter value the stable states are the runs covering it, two runs with
    energies (interpolated) within ``rtol`` counting once (a symmetry image). A window is a
    maximal interval where that count is >= 2; for an S-shaped path it runs from the upper
    fold's parameter to the lower fold's (the path stable on both sides of the fold pair).
    Returns ([(lo, hi), ...], the largest count)."""
    runs = _stable_runs(path)
    if not runs:
        return [], 0
    ends = sorted({r[0][0] for r in runs} | {r[-1][0] for r in runs})
    windows, most = [], 1
    for a, b in zip(ends[:-1], ends[1:]):
        m = 0.5 * (a + b)
        es = [np.interp(m, [q[0] for q in r], [q[1] for q in r]) for r in runs
              if r[0][0] <= m <= r[-1][0]]
        n_distinct = len(distinct(es, rtol))
        most = max(most, n_distinct)
        if n_distinct >= 2:
            if windows and windows[-1][1] == a:
                windows[-1] = (windows[-1][0], b)
            else:
                windows.append((a, b))
    return windows, most
