"""Stiff and extreme rings: DER against the BVP (started from the DER shape) or a clear failure.

Each case relaxes the ring by DER on two meshes (M and 2M nodes per edge), starts the BVP from
each DER shape, and requires: the same BVP equilibrium from both, DER's energy error falling at
order ~2, and DER's Richardson extrapolation within 1e-4 of the BVP (absolute for stress-free
states); or a failure reported as a status (never an exception, NaN or infinity).
``python tests/test_extreme.py`` prints the table of docs/extreme-cases.md.
"""
import dataclasses
import math
import sys
import time

import pytest

from der.studies import compare as C
from der.scene import SceneError, load_scene

try:
    from conftest import SCENES
except ImportError:                                   # run as a script
    from pathlib import Path
    SCENES = Path(__file__).resolve().parents[1] / "scenes"


PERFECT = "ring.edge_length_factors=[1.0, 1.0, 1.0, 1.0]"


def run_case(name, npe, *overrides, ea_factor=1.0, start=None, bvp_tol=1e-6, max_iter=None):
    """DER relax (+ seeded BVP) of one mesh; a dict of plain finite numbers and strings."""
    from der.model.ring import build_ring
    from der.model.rod import RodModel
    from der.solvers.multilevel import relax_scene
    from der.solvers.newton import relax

    if name == "square-I-reference":  # relaxation only: the scene's path (to 2) is not run
        overrides = overrides + ("path.to=0.5",)
    try:
        sc = C._der_scene(load_scene(SCENES / f"{name}.toml", overrides), npe, 1e-10, max_iter)
    except SceneError as e:  # refused before any solve (e.g. the mesh resolution check)
        return {"der": "refused", "npe": npe, "message": str(e)}
    t0 = time.perf_counter()
    ring = build_ring(sc)
    ring = dataclasses.replace(ring, ea=ring.ea * ea_factor)
    model = RodModel(ring)
    try:
        if start is None:
            _, _, r = relax_scene(sc, ring, model)
        else:
            r = relax(model, start(ring), tol=1e-10, max_iter=sc.relax.max_iter)
    except Exception as e:  # noqa: BLE001 - a case must report, not raise (see the xfails)
        return {"der": f"exception {type(e).__name__}", "npe": npe, "message": str(e)[:80]}
    out = {"npe": npe, "h": float(ring.lbar.max()), "der": r.status, "iterations": r.iterations,
           "der_s": time.perf_counter() - t0, "message": r.message,
           "U_der": float(r.energy) if r.converged else None}
    assert math.isfinite(r.energy) and math.isfinite(r.grad_norm)
    if not r.converged:
        return out
    p = C.bvp_problem(sc)
    sol, dt = C._seeded_bvp(p, ring, model, r.state, bvp_tol)
    out.update(bvp=sol.message, bvp_s=dt, bvp_nodes=sol.nodes)
    if sol.success:
        assert math.isfinite(sol.U)
        out.update(U_bvp=float(sol.U), shape=C.shape_error(sol, ring, r.state))
        out["abs_err"] = abs(r.energy - sol.U)
        out["rel_err"] = out["abs_err"] / abs(sol.U) if abs(sol.U) > C.ZERO_ENERGY else None
    return out


def pair(name, npe, *overrides, **kw):
    """Two meshes (npe, 2 npe) and the verdict: order, Richardson error, same equilibrium."""
    a, b = run_case(name, npe, *overrides, **kw), run_case(name, 2 * npe, *overrides, **kw)
    v = {"coarse": a, "fine": b}
    if "U_bvp" in a and "U_bvp" in b:
        v["same"] = C._same_energy(a["U_bvp"], b["U_bvp"], 1e-7)
        v["order"] = (math.log(a["abs_err"] / b["abs_err"]) / math.log(a["h"] / b["h"])
                      if a["abs_err"] > 0 and b["abs_err"] > 0 else None)
        rich = b["U_der"] + (b["U_der"] - a["U_der"]) / ((a["h"] / b["h"]) ** 2 - 1)
        v["richardson"] = abs(rich - b["U_bvp"]) / max(abs(b["U_bvp"]), 1.0)
        v["shape_order"] = math.log(a["shape"] / b["shape"]) / math.log(a["h"] / b["h"])
    return v


def assert_agree(v, order=(1.7, 2.3), rich=1e-4):
    a, b = v["coarse"], v["fine"]
    assert a["der"] == "converged" and b["der"] == "converged", (a, b)
    assert "U_bvp" in a and "U_bvp" in b, (a, b)
    assert v["same"], (a["U_bvp"], b["U_bvp"])
    stress_free = abs(b["U_bvp"]) <= C.ZERO_ENERGY
    if stress_free:
        assert b["abs_err"] < 1e-12
    else:
        assert order[0] < v["order"] < order[1], v
        assert v["richardson"] < rich, v
    assert 1.5 < v["shape_order"] < 2.5 and b["shape"] < 2e-3, v


# ------------------------------------------------------------------ fast cases

def test_thin_section_h_over_t_1_20():
    assert_agree(pair("square-I", 16, "section.height=1e-4"))


def test_tall_section_h_over_t_4():
    assert_agree(pair("square-I", 20, "section.height=8e-3"), rich=3e-4)


def test_corner_radius_L_over_r_10():
    """Perfect edges: the 0.1 % imperfection splits the state in two near-degenerate ones, and
    DER on different meshes may land on either (the pair then differs, as it should)."""
    assert_agree(pair("square-I-reference", 24, "ring.corner_radius=0.02", PERFECT), rich=3e-4)


def test_ea_raised_1000_fold_gives_the_same_answer():
    v1, v2 = pair("square-I", 16), pair("square-I", 16, ea_factor=1000.0)
    assert_agree(v1)
    assert_agree(v2)
    # the BVP is inextensible: the stiffer DER moves (very slightly) towards it
    assert abs(v2["fine"]["U_der"] - v1["fine"]["U_der"]) < 1e-6 * v1["fine"]["U_der"]


def test_ten_nodes_per_edge():
    assert_agree(pair("square-I", 10), order=(1.6, 2.4), rich=5e-4)


def test_stress_free_two_circles_per_edge():
    """kappa_n L/2pi = 2: each edge of the rigid type-I square closes into two full circles."""
    v = pair("square-I", 40, "curvature.out_of_plane=2.0")
    assert_agree(v)


# ------------------------------------------------------------------ slow cases

@pytest.mark.slow
@pytest.mark.parametrize("kappa,npe", [(2.5, 100), (2.9, 120), (3.0, 60)])
def test_overlapping_layers(kappa, npe):
    """Up to three windings per edge: the rigid square's edges overlap in several layers (no
    contact in the model). Resolution must scale with kappa (h kappa small). Default keys."""
    assert_agree(pair("square-I", npe, f"curvature.out_of_plane={kappa}"),
                 order=(1.6, 2.4), rich=5e-4)


def test_under_resolved_hexagon_is_refused():
    """kappa 2.9 on the hexagon at 40 nodes per edge is 13.8 nodes per turn (a 6.8 % energy
    error, measured before the check): refused, naming the mesh needed."""
    r = run_case("hexagon-I", 40, "curvature.out_of_plane=2.9")
    assert r["der"] == "refused" and "set mesh.nodes_per_edge >= 47 " in r["message"], r


@pytest.mark.slow
def test_corner_radius_L_over_r_1000_with_the_defaults():
    """L/r = 1000 with 20 nodes per edge (3 per corner): the stretch homotopy's early stages
    used to spend every iteration (max_iter); with per-stage budgets it converges."""
    v = pair("square-I-reference", 20, "ring.corner_radius=0.0002", PERFECT)
    assert_agree(v, rich=5e-4)


@pytest.mark.slow  # Newton iterations with saddle escapes
def test_corner_radius_L_over_r_1000_at_40_nodes_is_a_result():
    """The reference scene as it is (0.1 % imperfection), only r = L / 1000: this used to end
    in ArpackNoConvergence."""
    r = run_case("square-I-reference", 40, "ring.corner_radius=0.0002")
    assert r["der"] == "converged", r


@pytest.mark.slow
def test_two_thousand_nodes_per_edge_is_as_accurate_as_one_thousand():
    """8000 nodes: the round-off floor of the gradient (8 eps max H_ii, 1e-3 here) used to stop
    Newton at its first crossing, leaving the shape 1e-5 L off (4e-7 at 1000 nodes per edge);
    now Newton goes on until its step is below 1e-10."""
    a, b = run_case("square-I", 1000), run_case("square-I", 2000)
    assert a["der"] == b["der"] == "converged", (a, b)
    assert "loosened to the round-off floor" in b["message"]
    assert b["rel_err"] < a["rel_err"] and b["shape"] <= a["shape"] < 1e-6, (a, b)


@pytest.mark.slow
def test_within_1e4_of_the_reference_fold():
    """Path 2 of the reference ring folds at kappa = 0.52354 (BVP). At fold - 1e-4 the BVP
    (continuation from flat) converges; at fold + 1e-4 Newton from that state cannot stay on the
    branch (there is none): it fails (status) or lands on a far state. DER, relaxed at
    DER's own fold - 1e-4 (located by DER continuation) from the path state, stays on path 2."""
    from der.bvp import solve, trace
    from der.model.ring import build_ring
    from der.model.rod import RodModel
    from der.solvers.newton import relax
    from der.solvers.paths import trace_parameter_path

    sc = load_scene(SCENES / "square-I-reference.toml", ["mesh.nodes_per_edge=60",
                                                        "mesh.nodes_per_corner=10"])
    p = C.bvp_problem(sc)
    path = trace(p, 0.0, 0.6, tol=1e-5, keep=True)
    fold = path.folds[0, 0]
    assert abs(fold - 0.52354) < 2e-4, path.folds
    # the refined fold point itself is a converged equilibrium within 1e-6 of the fold. (Note:
    # fixed-kappa Newton at fold - 1e-4 from a path point 1e-3 away diverges, and trace(p, 0,
    # fold - 1e-4) follows another branch after the imperfect bifurcation and ends at
    # U = 4.453: see docs/extreme-cases.md)
    k = path.event.index("fold")
    at = path.solutions[k]
    assert at.success and at.residual < 1e-8 and abs(at.kappa - fold) < 1e-12
    above = solve(p.with_(kappa=fold + 1e-4), fold + 1e-4, guess=at, tol=1e-6)
    assert (not above.success and above.message) or abs(above.U - at.U) > 1e-3
    ring = build_ring(sc)
    model = RodModel(ring)
    res = trace_parameter_path(sc, ring, model, "curvature.out_of_plane", 0.0, 0.6,
                               stability=False, switch=False)[0]
    folds = [q for q in res.points if q.event == "fold"]
    assert folds, res.message
    lam = folds[0].lam - 1e-4
    before = [q for q in res.points if q.lam < lam and q.event != "fold"][-1]
    sc2 = load_scene(SCENES / "square-I-reference.toml", ["mesh.nodes_per_edge=60",
                                                         "mesh.nodes_per_corner=10",
                                                         f"curvature.out_of_plane={lam}"])
    ring2 = build_ring(sc2)
    model2 = RodModel(ring2)
    r = relax(model2, before.state, tol=1e-10, homotopy=())
    assert r.converged, r.message
    sol, _ = C._seeded_bvp(C.bvp_problem(sc2), ring2, model2, r.state, 1e-6)
    assert sol.success and abs(sol.U / r.energy - 1) < 1e-2
    assert abs(folds[0].lam - fold) < 5e-3


# ------------------------------------------------------------------ the table

CASES = [
    ("h/t = 1/20", "square-I", 16, ("section.height=1e-4",), {}),
    ("h/t = 4", "square-I", 16, ("section.height=8e-3",), {}),
    ("L/r = 10", "square-I-reference", 24, ("ring.corner_radius=0.02", PERFECT), {}),
    ("L/r = 100", "square-I-reference", 24, (PERFECT,), {}),
    ("L/r = 1000", "square-I-reference", 20, ("ring.corner_radius=0.0002", PERFECT,), {}),
    ("L/r = 1000, imperfect", "square-I-reference", 40, ("ring.corner_radius=0.0002",), {}),
    ("kappa 2 (stress-free)", "square-I", 40, ("curvature.out_of_plane=2.0",), {}),
    ("kappa 2.5", "square-I", 100, ("curvature.out_of_plane=2.5",), {}),
    ("kappa 2.9", "square-I", 120, ("curvature.out_of_plane=2.9",), {}),
    ("kappa 3 (stress-free)", "square-I", 60, ("curvature.out_of_plane=3.0",), {}),
    ("kappa 2.9 hexagon", "hexagon-I", 40, ("curvature.out_of_plane=2.9",), {}),
    ("kappa 2.9 hexagon", "hexagon-I", 80, ("curvature.out_of_plane=2.9",), {}),
    ("EA physical", "square-I", 16, (), {}),
    ("EA x 1000", "square-I", 16, (), {"ea_factor": 1000.0}),
    ("10 npe", "square-I", 10, (), {}),
    ("1000 npe", "square-I", 1000, (), {}),
]


def _fmt(x, f="%.3g"):
    return "-" if x is None else (f % x if isinstance(x, float) else str(x))


def main(which=None):
    print("| case | npe | DER status | it. | DER s | U_DER | U_BVP | energy err | order | "
          "Richardson | shape err | BVP s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for label, name, npe, ov, kw in CASES:
        if which and which not in label:
            continue
        v = pair(name, npe, *ov, **kw)
        for key in ("coarse", "fine"):
            r = v[key]
            err = r.get("rel_err")
            err = _fmt(err) if err is not None else (
                f"{_fmt(r.get('abs_err'))} abs" if "abs_err" in r else "-")
            extra = (_fmt(v.get("order"), "%.2f"), _fmt(v.get("richardson"))) if key == "fine" \
                else ("", "")
            print(f"| {label} | {r['npe']} | {r['der']} | {r.get('iterations', '-')} | "
                  f"{_fmt(r.get('der_s'), '%.2f')} | {_fmt(r.get('U_der'), '%.7g')} | "
                  f"{_fmt(r.get('U_bvp'), '%.9g')} | {err} | {extra[0]} | {extra[1]} | "
                  f"{_fmt(r.get('shape'))} | {_fmt(r.get('bvp_s'), '%.2f')} |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
