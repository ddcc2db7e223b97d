"""The comparison study (``[compare]``, ``der compare``): DER on a ladder of meshes against the
Kirchhoff-rod BVP on the same equilibrium (the method is described in
:mod:`der.analysis.compare`).

Writes ``compare.csv``, ``convergence.png`` (error against DER run time, measured warm: a
first relaxation loads the kernels before the ladder is timed), ``convergence_h.png`` (error
against h) and its summary.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from der.analysis.compare import (BVP_TOL, ZERO_ENERGY, bvp_guess_from_der, bvp_problem,
                                  corner_nodes, der_state_from_bvp, fit_order, shape_error)
from der.studies._base import Result, column, counter, log, new_axes, provenance

TABLES = ("compare",)
FOLDER = "compare"


@dataclass
class CompareRow:
    """One DER run against its BVP equilibrium. Errors are None where undefined."""

    nodes_per_edge: int
    nodes_per_corner: int | None
    n_nodes: int
    h: float                      # longest discrete edge / L
    der_start: str                # "flat" (the scene's relaxation) or "bvp" (from the target)
    der_status: str
    der_converged: bool
    der_iterations: int
    der_time_s: float
    U_der: float | None           # U L / (G J); None unless converged
    bvp_success: bool = False
    bvp_status: str = ""
    bvp_time_s: float = 0.0
    bvp_nodes: int = 0
    bvp_residual: float | None = None
    U_bvp: float | None = None
    branch: int | None = None     # equilibria numbered by energy, 0 = the target
    energy_error: float | None = None       # |U_DER - U_BVP| / U_BVP (None if U_BVP ~ 0)
    energy_abs_error: float | None = None   # |U_DER - U_BVP| in U L / (G J)
    shape_error: float | None = None        # max node distance after Kabsch / L

    def csv_row(self):
        return [_cell(getattr(self, k)) for k in CSV_COLUMNS]


CSV_COLUMNS = ("nodes_per_edge", "nodes_per_corner", "n_nodes", "h", "der_start", "der_status",
               "der_converged", "der_iterations", "der_time_s", "U_der", "bvp_success",
               "bvp_status", "bvp_time_s", "bvp_nodes", "U_bvp", "branch", "energy_error",
               "energy_abs_error", "shape_error")


def _cell(v):
    """CSV cell: finite numbers as they are, None / NaN / inf as an empty cell."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else ""
    if isinstance(v, np.integer):
        return int(v)
    return v


@dataclass(repr=False)
class Comparison(Result):
    """DER on a ladder of meshes against the BVP: one :class:`CompareRow` per DER run."""

    rows: list
    target: object                 # BvpSolution of the target equilibrium (or None)
    target_how: str                # how the target was found
    U_target: float | None
    energy_order: float | None     # fitted d log(energy error) / d log h, target rows
    shape_order: float | None
    status: str                    # "ok" | "bvp_failed" | "der_failed" | "partial"
    message: str
    branches: list = field(default_factory=list)   # energies of the distinct equilibria
    wall_time_s: float = 0.0
    scene: object = None
    study = "compare"

    def _line(self):
        eo = "n/a" if self.energy_order is None else f"{self.energy_order:.2f}"
        return (f"{self.status}, {len(self.rows)} DER runs, U_BVP L/GJ = {self.U_target}, "
                f"energy order {eo}, {self.wall_time_s:.1f} s")

    def table(self) -> dict:
        """compare.csv's columns (None as NaN)."""
        out = {}
        for k in CSV_COLUMNS:
            vals = [getattr(r, k) for r in self.rows]
            if all(isinstance(v, str) for v in vals):
                out[k] = np.array(vals, dtype=object)
            else:
                out[k] = column([float(v) if v is not None else None for v in vals])
        return out

    def plot(self, ax=None, against="h"):
        """Energy and shape error against ``h`` (``against="h"``) or DER run time (``"time"``)
        on the target equilibrium, log-log, fitted orders in the legend."""
        from der.output.plots import draw_convergence

        ax = new_axes(ax)
        x_label = ("h = longest discrete edge / L" if against == "h" else "DER run time (s)")
        return draw_convergence(ax, _error_rows(self, against), title=f"{self.scene.name}: "
                                "DER vs BVP", x_label=x_label, y_label="error against the BVP")

    def target_rows(self):
        """One row per mesh on the target equilibrium (the from-flat run if it is there)."""
        best = {}
        for r in self.rows:
            if r.branch == 0 and r.der_converged:
                k = r.nodes_per_edge
                if k not in best or (best[k].der_start != "flat" and r.der_start == "flat"):
                    best[k] = r
        return [best[k] for k in sorted(best)]


def _der_scene(scene, npe, tol, max_iter=None):
    from der.scene import scene_from_dict

    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in scene.data.items()}
    data.setdefault("mesh", {})["nodes_per_edge"] = int(npe)
    if scene.ring.corners == "rounded":
        data["mesh"]["nodes_per_corner"] = corner_nodes(npe)
    rel = dict(data.get("relax") or {})
    rel["tol"] = float(tol)
    if max_iter is not None:
        rel["max_iter"] = int(max_iter)
    data["relax"] = rel
    return scene_from_dict(data, scene.name, scene.source)


def _run_der(scene, npe, tol, start=None, time_budget_s=600.0):
    """Relax ``scene`` on ``npe`` nodes per edge (from the scene's perturbed flat start, or from
    ``start(ring)``); returns (row, ring, model, RelaxResult)."""
    from der.model.ring import build_ring
    from der.model.rod import RodModel
    from der.solvers.multilevel import relax_scene
    from der.solvers.newton import relax

    sc = _der_scene(scene, npe, tol)
    t0 = time.perf_counter()
    ring = build_ring(sc)
    model = RodModel(ring)
    if start is None:
        ring, model, r = relax_scene(sc, ring, model)
    else:
        r = relax(model, start(ring), tol=tol, max_iter=sc.relax.max_iter,
                  time_budget_s=time_budget_s)
    dt = time.perf_counter() - t0
    ok = bool(r.converged and math.isfinite(r.energy))
    row = CompareRow(int(npe), sc.mesh.nodes_per_corner if sc.ring.corners == "rounded" else None,
                     int(ring.n_nodes), float(ring.lbar.max()),
                     "flat" if start is None else "bvp", r.status, ok, int(r.iterations),
                     dt, float(r.energy) if ok else None)
    return row, ring, model, r


def _seeded_bvp(problem, ring, model, state, tol):
    """BVP solution started from the DER state; (BvpSolution, seconds)."""
    from der.bvp import solve

    t0 = time.perf_counter()
    g = bvp_guess_from_der(problem, ring, model, state)
    sol = solve(problem, problem.kappa, guess=g, tol=tol)
    return sol, time.perf_counter() - t0


def _continued_bvp(problem, tol):
    """The equilibrium reached by continuation in kappa from the flat ring, polished at tol."""
    from der.bvp import solve, trace

    if problem.kappa == 0.0:
        return solve(problem, 0.0, tol=tol)
    path = trace(problem, 0.0, problem.kappa, tol=max(tol, 1e-4), keep=True, max_steps=2000)
    if not path.success:
        return None
    return solve(problem, problem.kappa, guess=path.solutions[-1], tol=tol)


def _same_energy(a, b, rtol=1e-7):
    return abs(a - b) <= rtol * max(abs(a), abs(b)) + ZERO_ENERGY


@dataclass
class _Ladder:
    """What every DER run of a comparison shares: the scene, its BVP problem, the DER and BVP
    tolerances, and the callback shown each row."""

    scene: object
    problem: object
    tol: float
    bvp_tol: float
    progress: object = None

    def run(self, npe, start=None) -> _Run:
        """DER on ``npe`` nodes per edge (from ``start(ring)`` if given), and where it
        converged the BVP started from its shape, attached to its row."""
        row, ring, model, r = _run_der(self.scene, npe, self.tol, start=start)
        sol = None
        if row.der_converged:
            sol, dt = _seeded_bvp(self.problem, ring, model, r.state, self.bvp_tol)
            _attach(row, sol, dt, ring, r.state)
        return _Run(row, sol)


@dataclass
class _Run:
    row: CompareRow
    sol: object = None   # its BVP solution (None: DER did not converge)


def compare_scene(scene, nodes_per_edge=None, tol=None, bvp_tol=BVP_TOL, progress=None):
    """Relax ``scene`` by DER on each mesh of the ladder and compare with the BVP.

    Target equilibrium: for a scene with an imperfection (unequal edge-length factors) the BVP
    continued in kappa from the flat ring (the branch the imperfection selects: the paper's
    path 2 for the reference square); otherwise the equilibrium of the finest converged DER run
    (a perfect ring's continuation follows the symmetric path 1, not what DER relaxes to).
    Every DER run gets its own BVP solution started from its shape; a run that landed on
    another equilibrium is also relaxed from the target's shape (``der_start = "bvp"``), so
    every mesh has a row on the target.
    """
    spec = scene.compare
    ladder = tuple(nodes_per_edge or (spec.nodes_per_edge if spec else (10, 20, 40, 80, 160)))
    tol = tol if tol is not None else (spec.tol if spec else 1e-10)
    t0 = time.perf_counter()
    lad = _Ladder(scene, bvp_problem(scene), tol, bvp_tol, progress)
    _run_der(scene, ladder[0], max(tol, 1e-6))  # warm-up: the cost axis measures solving only
    runs = []
    for npe in ladder:
        runs.append(lad.run(npe))
        if progress:
            progress(runs[-1].row)
    rows = [run.row for run in runs]
    target, how = _target(lad, runs)
    branches = _number_branches(rows, target)
    if target is not None:
        rows += _runs_on_target(lad, rows, target)
    res = Comparison(rows, target, how, None if target is None else float(target.U),
                     None, None, "ok", "", branches, scene=scene)
    _conclude(res, ladder)
    res.wall_time_s = time.perf_counter() - t0
    return res


def _target(lad, runs):
    """The target equilibrium (a BvpSolution, or None) and how it was found."""
    target, how = None, ""
    if len(set(lad.scene.ring.edge_length_factors)) > 1:  # an imperfection
        target = _continued_bvp(lad.problem, lad.bvp_tol)
        how = "BVP continuation in kappa from the flat ring (the imperfection's branch)"
        if target is None or not target.success:
            target, how = None, "continuation failed; "
    if target is None:
        done = [run for run in runs if run.sol is not None and run.row.bvp_success]
        if done:
            target = done[-1].sol
            how += (f"BVP started from the finest converged DER run "
                    f"({done[-1].row.nodes_per_edge} nodes per edge)")
    return target, how


def _number_branches(rows, target) -> list:
    """Number the equilibria the rows' BVP solutions reached by energy (0: the target), each
    row's ``branch``; returns their energies."""
    branches = []
    if target is not None:
        branches.append(target.U)
    for row in rows:
        if row.U_bvp is None:
            continue
        for i, u in enumerate(branches):
            if _same_energy(u, row.U_bvp):
                row.branch = i
                break
        else:
            branches.append(row.U_bvp)
            row.branch = len(branches) - 1
    return branches


def _runs_on_target(lad, rows, target) -> list:
    """The runs off the target relaxed again from the target's shape: their new rows."""
    new_rows = []
    for row in rows:
        if row.branch == 0 or (row.der_converged and row.branch is None):
            continue          # on the target, or its own BVP failed: nothing to redo
        run = lad.run(row.nodes_per_edge, start=lambda rg: der_state_from_bvp(target, rg))
        if run.sol is not None:
            run.row.branch = 0 if _same_energy(target.U, run.sol.U) else None
        new_rows.append(run.row)
        if lad.progress:
            lad.progress(run.row)
    return new_rows


def _conclude(res, ladder) -> None:
    """The fitted orders on the target rows, the status and the message of ``res``."""
    target = res.target
    tr = res.target_rows()
    res.energy_order = fit_order([r.h for r in tr], [r.energy_error if r.energy_error is not None
                                                     else r.energy_abs_error for r in tr])
    res.shape_order = fit_order([r.h for r in tr], [r.shape_error for r in tr])
    if target is not None and abs(target.U) <= ZERO_ENERGY:
        res.energy_order = None   # a stress-free target: DER's energy is zero to round-off too
    nconv = sum(r.der_converged for r in res.rows if r.der_start == "flat")
    if target is None:
        res.status, res.message = "bvp_failed", "no converged BVP solution"
    elif nconv < len(ladder):
        res.status = "partial"
        res.message = f"{len(ladder) - nconv} of {len(ladder)} DER runs did not converge"
    elif len(tr) < len(ladder):
        res.status = "partial"
        res.message = f"only {len(tr)} of {len(ladder)} meshes reached the target equilibrium"
    else:
        res.message = f"{len(tr)} meshes on the target equilibrium"
    if target is not None and abs(target.U) <= ZERO_ENERGY:
        res.message += "; the target is stress-free (U = 0): no relative energy error"


def _attach(row, sol, dt, ring, state):
    row.bvp_success, row.bvp_status = bool(sol.success), sol.message
    row.bvp_time_s, row.bvp_nodes = dt, int(sol.nodes)
    if not (sol.success and math.isfinite(sol.U)):
        return
    row.bvp_residual, row.U_bvp = float(sol.residual), float(sol.U)
    d = abs(row.U_der - sol.U)
    row.energy_abs_error = d
    row.energy_error = d / abs(sol.U) if abs(sol.U) > ZERO_ENERGY else None
    row.shape_error = shape_error(sol, ring, state)


# ------------------------------------------------------------------ der compare

def _error_rows(res, against):
    tr = res.target_rows()
    rel = all(r.energy_error is not None for r in tr)
    ekey = "energy_error" if rel else "energy_abs_error"
    elabel = "energy" if rel else "energy (absolute, U_BVP = 0)"
    x = (lambda r: r.h) if against == "h" else (lambda r: r.der_time_s)
    rows = ([{"method": f"DER {elabel}", "time": x(r), "error": getattr(r, ekey)} for r in tr]
            + [{"method": "DER shape", "time": x(r), "error": r.shape_error} for r in tr])
    return [r for r in rows if r["error"] and r["error"] > 0]


def _plots(res, out, name):
    from der.output.plots import plot_convergence

    if len(res.target_rows()) < 2:
        return
    order = "" if res.energy_order is None else f"; energy error ~ h^{res.energy_order:.2f}"
    plot_convergence(_error_rows(res, "time"), out.path / "convergence.png",
                     title=f"{name}: DER vs BVP{order}", x_label="DER run time (s)",
                     y_label="error against the BVP")
    plot_convergence(_error_rows(res, "h"), out.path / "convergence_h.png",
                     title=f"{name}: order in h", x_label="h = longest discrete edge / L",
                     y_label="error against the BVP")


def summary_of(res):
    """The JSON-able summary of a CompareResult (NaN never appears: None instead)."""
    tr = res.target_rows()
    return {
        "status": res.status, "message": res.message, "target": res.target_how,
        "U_target_L_GJ": res.U_target, "equilibria_U_L_GJ": [float(u) for u in res.branches],
        "energy_order": res.energy_order, "shape_order": res.shape_order,
        "target_meshes": [r.nodes_per_edge for r in tr],
        "bvp_tol": BVP_TOL, "corner_nodes_rule": "max(2, round(nodes_per_edge / 6))",
        "wall_time_s": res.wall_time_s,
    }


def compute(scene, progress=None) -> Comparison:
    """The mesh ladder of ``scene``'s ``[compare]`` (defaults if it has none) against the BVP."""
    scene = scene.with_table("compare")
    bar = counter(progress, len(scene.compare.nodes_per_edge), f"{scene.name} compare", "mesh")

    def show(r):
        e = "" if r.energy_error is None else f"energy error {r.energy_error:.3e}, "
        log.info("  %5d nodes/edge (%s): %s, %s%.2f s", r.nodes_per_edge, r.der_start,
                 r.der_status, e, r.der_time_s)
        if bar is not None:
            bar.update(1)

    try:
        return compare_scene(scene, progress=show)
    finally:
        if bar is not None:
            bar.close()


def write(res, out) -> dict:
    """compare.csv, convergence.png, convergence_h.png; returns the summary."""
    out.write_csv("compare.csv", CSV_COLUMNS, [r.csv_row() for r in res.rows])
    _plots(res, out, res.scene.name)
    return {**provenance(), "scene": res.scene.data, **summary_of(res)}


def line(res) -> str:
    eo = "n/a" if res.energy_order is None else f"{res.energy_order:.2f}"
    so = "n/a" if res.shape_order is None else f"{res.shape_order:.2f}"
    return (f"{res.scene.name}: compare {res.status} ({res.message}); target {res.target_how}, "
            f"U L/GJ = {res.U_target}; energy order {eo}, shape order {so}; "
            f"{res.wall_time_s:.1f} s")
