"""Equilibrium paths (der.solvers.paths, der.solvers.continuation, der.studies.path/bending).

Fast tests run coarse meshes (~20 s in all, warm numba cache); ``-m slow`` (~30 s) adds the
reference path at the scene's own mesh checked by the project's path-comparison tool
(``compare_path.py``, outside the repository; skipped without it).
Reference values: der/data/README.md.
"""
import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import der
from der.model.ring import build_ring
from der.model.rod import RodModel
from der.studies import bending as bending_study
from der.studies import path as path_study
from der.solvers.continuation import Continuation, Problem, StepControl, switch_branch
from der.solvers.paths import _stability_fn
from der.solvers.start import flat_state


def _saved(mod, scene, out):
    """What ``der path``/``der bend`` does: compute, save the folder; the exit code."""
    res = mod.compute(scene, progress=False)
    res.save(out)
    return 0 if res.ok else 1


def run_path(scene, out):
    return _saved(path_study, scene, out)


def run_bending(scene, out):
    return _saved(bending_study, scene, out)

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "scenes"
# the project's path-comparison tool, in shared/ beside the clone (outside the repository)
COMPARE = ROOT / ".." / "shared" / "tools" / "compare_path.py"
REF_FOLDS = (0.52354, 0.46024)          # path 2 up to kappa_n L/2pi = 0.7
QUIET = ["output.vtk=false", "path.animate=false", "bending.animate=false"]


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _turning_points(lam):
    """Parameter values where the path turns back (folds, whatever the event labels say)."""
    lam = np.asarray(lam, float)
    d = np.diff(lam)
    d = d[d != 0]
    idx = np.nonzero(np.sign(d[1:]) != np.sign(d[:-1]))[0]
    nz = np.nonzero(np.diff(lam) != 0)[0]
    return lam[nz[idx] + 1]


# ------------------------------------------------------------------ (a), (f): the reference path

@pytest.fixture(scope="module")
def reference_coarse(tmp_path_factory):
    """square-I-reference at 30/6 nodes, kappa_n L/2pi 0..0.7, through run_path (~12 s)."""
    out = tmp_path_factory.mktemp("ref") / "path"
    scene = der.load_scene(SCENES / "square-I-reference.toml",
                           ["mesh.nodes_per_edge=30", "mesh.nodes_per_corner=6", "path.to=0.7",
                            *QUIET])
    code = run_path(scene, out)
    return code, out, json.loads((out / "summary.json").read_text())


def test_reference_path_folds_on_a_coarse_mesh(reference_coarse):
    """Measured at 30/6: folds 0.52436 and 0.45804 (reference 0.52354, 0.46024)."""
    code, _, summary = reference_coarse
    assert code == 0 and summary["path_status"] == "completed", summary["path_message"]
    folds = [f["param"] for f in summary["folds"]]
    assert folds == pytest.approx(REF_FOLDS, abs=0.01)
    assert summary["branch_points"] == []          # the imperfection leaves no pitchfork


def test_path_csv_columns_and_events(reference_coarse):
    _, out, summary = reference_coarse
    rows = _rows(out / "path.csv")
    assert list(rows[0]) == ["param", "U_L_GJ", "energy_J", "stable", "index", "min_eig", "event",
                             "branch", "segment", "t_param", "newton"]
    assert len(rows) == summary["path_points"]
    lam = np.array([float(r["param"]) for r in rows])
    assert lam[0] == 0.0 and lam[-1] == 0.7
    assert {r["event"] for r in rows} == {"", "fold"}
    assert {r["segment"] for r in rows} == {"0"}                   # no branch followed
    folds = [r for r in rows if r["event"] == "fold"]
    assert [float(r["param"]) for r in folds] == [f["param"] for f in summary["folds"]]
    assert all(abs(float(r["t_param"])) < 1e-2 for r in folds)       # refined onto the fold
    # the stable flag agrees with the index; the part between the folds is unstable
    for r in rows:
        assert r["stable"] == ("1" if r["index"] == "0" else "0")
    a, b = (rows.index(f) for f in folds)
    assert all(r["stable"] == "0" for r in rows[a + 1:b])
    assert (out / "energy_path.png").stat().st_size > 0
    # turning points of the parameter are exactly the labelled folds
    assert _turning_points(lam) == pytest.approx([float(r["param"]) for r in folds], abs=1e-6)


@pytest.mark.slow
def test_reference_path_passes_compare_path(tmp_path):
    """The whole path 0..2 at the scene's mesh (100/20): gap 0.39 %, folds within 2e-4."""
    if not COMPARE.exists():
        pytest.skip(f"{COMPARE} not found")
    scene = der.load_scene(SCENES / "square-I-reference.toml", QUIET)
    assert run_path(scene, tmp_path / "path") == 0
    r = subprocess.run([sys.executable, str(COMPARE), str(tmp_path / "path" / "path.csv")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


# ------------------------------------------------------------------ (c) bending

@pytest.fixture(scope="module")
def bending(tmp_path_factory):
    """square-I at kappa_n L/2pi = 0.5 bent at two opposite edge midpoints, 21 and 31 nodes."""
    out = {}
    for n in (21, 31):
        d = tmp_path_factory.mktemp(f"bend{n}") / "bend"
        scene = der.load_scene(SCENES / "square-I.toml", [f"mesh.nodes_per_edge={n}", *QUIET,
                                                          "path.to=0.5"])  # (QUIET makes a path)
        code = run_bending(scene, d)
        rows = _rows(d / "bend.csv")
        cols = {k: np.array([float(r[k]) for r in rows])
                for k in ("theta", "M_L_GJ", "M_twist_L_GJ", "U_L_GJ")}
        out[n] = code, cols, json.loads((d / "summary.json").read_text())
    return out


def test_reaction_moment_is_half_the_energy_slope(bending):
    """M = (1/2) dU/dTheta (two loads share the work). Differences of U between neighbouring
    points against the mean of their moments (second order on the uneven steps); measured at 31
    nodes: median relative error 0.46 %, largest error 1.1 % of max |M|."""
    code, c, summary = bending[31]
    assert code == 0 and summary["bend_completed"], summary.get("bend_message")
    slope = np.diff(c["U_L_GJ"]) / np.diff(c["theta"])
    m = 0.5 * (c["M_L_GJ"][1:] + c["M_L_GJ"][:-1])
    assert c["theta"][-1] == pytest.approx(2 * math.pi)
    assert np.median(np.abs(slope / 2 - m) / np.abs(m)) < 0.01
    assert np.abs(slope / 2 - m).max() < 0.02 * np.abs(m).max()


def test_twisting_moment_estimate_converges_to_the_reaction(bending):
    """moment_twist (the jump of the internal twisting moment across the loaded edge) is a
    first-order estimate: largest gap 17.8 % of max |M| at 21 nodes, 11.9 % at 31 (order 1.0)."""
    gaps = {}
    for n, (_, c, _) in bending.items():
        gaps[n] = np.abs(c["M_twist_L_GJ"] - c["M_L_GJ"]).max() / np.abs(c["M_L_GJ"]).max()
    assert gaps[31] < 0.15
    order = -math.log(gaps[31] / gaps[21]) / math.log(31 / 21)
    assert 0.7 < order < 1.5


def test_bending_reports_two_stable_states(bending):
    """31 nodes: 5.13077 (all sides up) and 5.29443 (alternating); 50 nodes 5.1126, 5.2869."""
    _, _, summary = bending[31]
    energies = sorted({round(d["U_L_GJ"], 5) for d in summary["distinct_stable_states"]})
    assert energies == pytest.approx([5.13077, 5.29443], abs=2e-5)


def test_bending_groups_symmetry_images(bending):
    """Stable states stay listed by which sides lie on top (the paper tells +-+- and -+-+
    apart); those that are images of each other share a group (at 30 nodes +-+- and -+-+, both
    5.29525, are one group), so that the groups are the two physical states."""
    _, _, summary = bending[31]
    d = summary["distinct_stable_states"]
    for s in d:
        if s["image_of"] is not None:
            ref = d[s["image_of"]]
            assert ref["image_of"] is None and ref["on_top"] != s["on_top"]
            assert ref["U_L_GJ"] == pytest.approx(s["U_L_GJ"], rel=1e-6)
            assert s["group"] == s["image_of"]
    firsts = [s for s in d if s["image_of"] is None]
    assert sorted(round(s["U_L_GJ"], 5) for s in firsts) == pytest.approx([5.13077, 5.29443],
                                                                          abs=2e-5)


def test_congruent_states_are_told_apart_from_different_ones():
    from der.solvers.release import congruent as _congruent

    rng = np.random.default_rng(0)
    x = rng.normal(size=(40, 3))
    c, s_ = math.cos(0.7), math.sin(0.7)
    R = np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1]]) @ np.diag([1, 1, -1])  # turn and mirror
    image = np.roll(x[::-1], 7, axis=0) @ R.T + 0.3                          # and relabel
    assert _congruent(x, image)
    y = x.copy()
    y[3] += 1e-3
    assert not _congruent(x, y)


# ------------------------------------------------------------------ (d) branch switching

@pytest.fixture(scope="module")
def square_branch():
    """Perfect square-I, rigid corners, 25 nodes per edge: the symmetric path to 0.6, then the
    branch from its first branch point (~15 s)."""
    scene = der.load_scene(SCENES / "square-I.toml", ["mesh.nodes_per_edge=25"])
    ring = build_ring(scene)
    model = RodModel(ring)
    cont = Continuation(Problem.curvature(model, "curvature.out_of_plane", (0.0, 0.0)),
                        stability=_stability_fn(4))
    steps = StepControl(ds=0.01, ds_max=0.05)
    main = cont.run(flat_state(ring), 0.0, 0.6, steps)
    bps = [i for i, p in enumerate(main.points) if p.event == "branch"]
    br = switch_branch(cont, main.points[bps[0]], 0.6, steps) if bps else None
    return main, bps, br


def test_symmetric_path_has_a_branch_point_near_0_22(square_branch):
    """Measured at 25 nodes: 0.21975, index 0 before and 1 after."""
    main, bps, _ = square_branch
    assert main.completed, main.message
    assert bps, "no branch point on the symmetric path"
    pts = main.points
    i = bps[0]
    assert pts[i].lam == pytest.approx(0.22, abs=0.01)
    assert (pts[i - 1].index, pts[i + 1].index) == (0, 1)


def test_switched_branch_folds_near_0_52_and_0_46(square_branch):
    """The bifurcating branch is path 2: measured at 25 nodes, turning points 0.52388, 0.45848
    (rounded reference geometry without imperfection: 0.5248, 0.4572)."""
    _, _, br = square_branch
    assert br is not None, "switch_branch did not leave the symmetric path"
    turns = _turning_points([p.lam for p in br.points])
    assert turns[:2] == pytest.approx([0.52, 0.46], abs=0.01)


def test_switched_branch_passes_the_lower_fold(square_branch):
    """On the perfect ring the lower turning point of path 2 is not a fold but a branch point:
    the unstable middle part meets the stable lower part there (a pitchfork of the lower part,
    seen from the bifurcating branch), t_lam = 0 with the index 1 on both sides and det K of the
    same sign. Going straight on traced the middle part's mirror image (same U, same lam, which
    looked like a retrace and ended 'returned'); the branch now leaves along the lower part.
    Measured at 25 nodes: fold 0.523881, branch point 0.458476 (U 6.41392), U 2.73414 at 0.6
    (imperfect rounded reference: about 2.71)."""
    _, _, br = square_branch
    assert br.completed, f"{br.status}: {br.message}"
    pts = br.points
    ev = [(i, p) for i, p in enumerate(pts) if p.event in ("fold", "branch")]
    assert [p.event for _, p in ev] == ["fold", "branch"]
    i, bp = ev[1]
    assert bp.turning and bp.lam == pytest.approx(0.4585, abs=0.002)
    assert abs(bp.t_lam) < 1e-3 and abs(bp.min_eig) < 1e-5
    # the sign of det K is that of the turning branch point's arriving and departing sides (the
    # classification); at the branch point itself it is the sign of an eigenvalue of ~1e-9
    # (the arriving side: the last point before it off the branch point's own round-off)
    arrive = next(p for p in reversed(pts[:i]) if abs(p.min_eig) > 1e-6)
    assert arrive.index == 1 and arrive.det_sign == -1
    after = pts[i + 1:]
    assert all(p.index == 0 for p in after)                  # the stable lower part
    assert all(b.lam > a.lam and b.energy < a.energy for a, b in zip(after, after[1:]))
    assert after[-1].lam == 0.6 and after[-1].energy == pytest.approx(2.734, abs=0.01)


def test_second_branch_point_of_the_symmetric_path_is_recorded(square_branch):
    """The index goes 0 -> 1 -> 2 on the symmetric path to 0.6: both branch points are listed,
    the second located on the second eigenvalue (measured at 25 nodes: 0.219761, 0.348745)."""
    main, bps, _ = square_branch
    lam = [main.points[i].lam for i in bps]
    assert lam == pytest.approx([0.2198, 0.3487], abs=0.002)
    i = bps[1]
    assert (main.points[i - 1].index, main.points[i + 1].index) == (1, 2)
    assert abs(main.points[i].eigs[1]) < 1e-5


def test_a_followed_branch_that_is_a_closed_loop_stops_after_one_turn():
    """triangle-I: the branch entered from the main path's first branch point (by energy
    minimisation) is a closed loop with 6 folds that never passes that branch point again.
    Around the loop the reference frames come back turned (a holonomy), the twist angles with
    them: the same shape has other dofs, so the loop is recognised on positions and material
    frames. Measured at 20 nodes per edge: 161 points, 6 folds, 'returned' (before: the point
    limit, 23 folds in 600 points, the loop traced again and again)."""
    scene = der.load_scene(SCENES / "triangle-I.toml", ["mesh.nodes_per_edge=20"])
    ring = build_ring(scene)
    from der.solvers.paths import trace_parameter_path

    # (20 nodes per edge is 10 per turn at 2.0: coarse on purpose, for the branch logic)
    main, br = trace_parameter_path(scene, ring, RodModel(ring), "curvature.out_of_plane", 0.0,
                                    2.0, max_points=600, check_resolution=False)[:2]
    assert main.completed, main.message
    assert br.status == "returned", f"{br.status}: {br.message}"
    assert len(br.points) < 300
    assert sum(p.event == "fold" for p in br.points) == 6


def test_branch_leaves_a_turning_branch_point_whose_other_tangent_is_rough():
    """square-slots-45-45: the followed branch meets a turning branch point near 0.18, where
    the kernel vector orthogonal to the arriving tangent is ~15 degrees off the other branch
    (cosine 0.964-0.969 with the tangents a step on, which the normal step checks, 0.97 and
    0.25 ds, refuse down to ds_min); the step that leaves such a point allows 0.9 and 0.5 ds,
    and other_tangent gives the bifurcation equation's root. Measured at 20 nodes per edge:
    the branch reaches 2.0."""
    scene = der.load_scene(SCENES / "square-slots-45-45.toml", ["mesh.nodes_per_edge=20"])
    ring = build_ring(scene)
    from der.solvers.paths import trace_parameter_path

    # (20 nodes per edge is 10 per turn at 2.0: coarse on purpose, for the branch logic)
    main, br = trace_parameter_path(scene, ring, RodModel(ring), "curvature.out_of_plane", 0.0,
                                    2.0, max_points=600, check_resolution=False)[:2]
    assert main.completed, main.message
    assert sum(p.turning for p in br.points) == 1
    assert br.completed, f"{br.status}: {br.message}"
    assert br.points[-1].lam == 2.0


def test_other_tangent_solves_the_bifurcation_equation(monkeypatch):
    """square-slots-45-45 at 20 nodes per edge, the followed branch's turning branch point near
    0.18: the slots make the pitchfork asymmetric, so the other branch's tangent is not the
    kernel vector orthogonal to the arriving one (that one is ~15 degrees off: cosine 0.964
    with the tangent one step on at the scene's 50 nodes) but the root of the algebraic
    bifurcation equation. Its cosine with the tangent of the point the branch leaves to
    (one step on) is above 0.99; the arriving tangent is the other root."""
    from der.solvers.continuation import branching
    from der.solvers.paths import trace_parameter_path

    seen = []
    leave = branching.leave_turn

    def spy(cont, bp, sense, ds):
        seen.append((cont, bp, branching.other_tangent(cont, bp, 1.0)))
        return leave(cont, bp, sense, ds)
    monkeypatch.setattr(branching, "leave_turn", spy)
    scene = der.load_scene(SCENES / "square-slots-45-45.toml", ["mesh.nodes_per_edge=20"])
    ring = build_ring(scene)
    br = trace_parameter_path(scene, ring, RodModel(ring), "curvature.out_of_plane", 0.0, 0.4,
                              max_points=300, check_resolution=False)[1]
    assert len(seen) == 1
    cont, bp, t = seen[0]
    i = next(i for i, p in enumerate(br.points) if p.turning)
    assert br.points[i] is bp
    nxt = br.points[i + 1]
    w = cont.w
    cos_next = w * t[0] @ nxt.tangent + t[1] * nxt.t_lam
    assert cos_next > 0.99, cos_next
    assert abs(w * t[0] @ bp.tangent + t[1] * bp.t_lam) < 0.9   # not the arriving branch


def test_branch_leaves_a_turning_branch_point_where_the_other_tangent_fails():
    """square-inplane (continued in its out-of-plane curvature): the followed branch meets a
    turning branch point near 1.434 where the corrector fails beside the branch point, so the
    point is located only to t_lam ~ -0.004, ~0.02 off the other branch; other_tangent's
    tangent there is 40 degrees off and every step along it failed down to ds_min (the branch
    ended 'step_too_small' at 1.43426, 59 points). The half of lower index is now entered by
    a Newton solve at a trial lam beside the branch point. Measured at 25 nodes per edge: the
    branch reaches 2.0 in 96 points, stable (index 0) on both sides of the branch point, U
    3.1026 there and falling smoothly to 0.036 at 2.0."""
    scene = der.load_scene(SCENES / "square-inplane.toml", ["mesh.nodes_per_edge=25"])
    ring = build_ring(scene)
    from der.solvers.paths import trace_parameter_path

    main, br = trace_parameter_path(scene, ring, RodModel(ring), "curvature.out_of_plane", 0.0,
                                    2.0, ds_min=1e-6, max_points=600,
                                    check_resolution=False)[:2]
    assert main.completed, main.message
    assert br.completed, f"{br.status}: {br.message}"
    i = next(i for i, p in enumerate(br.points) if p.turning)
    bp, nxt = br.points[i], br.points[i + 1]
    assert bp.lam == pytest.approx(1.434, abs=0.003)
    # the point entered: on the other branch beside it, the energy continuous (dU/dlam ~ -25)
    assert 0 < nxt.lam - bp.lam < 0.03 and abs(nxt.energy - bp.energy) < 30 * (nxt.lam - bp.lam)
    assert all(p.index == 0 for p in br.points[i + 1:])
    assert all(b.lam > a.lam for a, b in zip(br.points[i + 1:], br.points[i + 2:]))
    assert br.points[-1].lam == 2.0 and br.points[-1].energy < 0.1


def test_null_dim_counts_the_eigenvalues_at_zero_together():
    from der.solvers.continuation.events import null_dim

    assert null_dim([-7.5e-7, -1.7e-10, 0.0801, 0.0803]) == 2    # pentagon-I's double point
    assert null_dim([-1.0e-6, 1.4e-10, 0.1616, 0.1619]) == 2     # the same at 25 nodes
    assert null_dim([3e-7, 0.02, 0.05, 0.1]) == 1                # a simple branch point
    assert null_dim([-0.01, 0.02, 0.05]) == 1                    # no gap: nothing at zero
    assert null_dim(None) == 1


def test_branch_leaves_a_double_branch_point_along_the_symmetric_path():
    """pentagon-I at its own 50 nodes per edge: the followed branch (mirror-symmetric, from the
    main path's double branch point at 0.1778) runs back into a point near 0.2398 where t_lam
    -> 0 and two eigenvalues go to zero together (-7.5e-7 and -1.7e-10 at the located point,
    the next two 0.0801 and 0.0803): a double branch point of another D5-symmetric path. With
    one kernel vector bordered (other_tangent's simple case) the step off it failed down to
    ds_min and the branch ended 'step_too_small' at 0.239816 (112 points). The point is now a
    turning branch point with a two-dimensional kernel; the symmetric path's tangent (K z = -b
    orthogonal to K's near kernel) gives index 0 one way and 2 the other a trial step on, and
    the branch goes on along the stable half. Measured to 0.5: 'completed', one turning branch
    point at 0.239816, index 0 from there with the lowest pair equal (0.0003 at 0.2405,
    growing). Round-off decides whether a step passes the turn of t_lam (the rigid modes' basis
    from a QR does) or the branch runs into the point head on (from their Gram matrix: 0.2398154,
    eigenvalues -1.2e-7 and -1.5e-11, and every step beyond fails); then the point the steps
    fail from is the turning branch point (Continuation._leave_double_point). Both pass."""
    scene = der.load_scene(SCENES / "pentagon-I.toml")
    ring = build_ring(scene)
    from der.solvers.continuation.events import null_dim
    from der.solvers.paths import trace_parameter_path

    main, br = trace_parameter_path(scene, ring, RodModel(ring), "curvature.out_of_plane", 0.0,
                                    0.5, max_points=600)[:2]
    assert main.completed, main.message
    assert br.completed, f"{br.status}: {br.message}"
    assert br.points[-1].lam == 0.5
    turns = [i for i, p in enumerate(br.points) if p.turning]
    assert len(turns) == 1
    i = turns[0]
    bp = br.points[i]
    assert bp.lam == pytest.approx(0.2398, abs=5e-4)
    assert null_dim(bp.eigs) == 2 and np.abs(bp.eigs[:2]).max() < 1e-5 < bp.eigs[2]
    after = br.points[i + 1:]
    assert all(b.lam > a.lam for a, b in zip(after, after[1:]))
    assert all(p.index == 0 for p in after)
    # the D5-symmetric path: its lowest eigenvalues are a degenerate pair
    assert all(abs(p.eigs[1] - p.eigs[0]) < 1e-6 * abs(p.eigs[1]) + 1e-9 for p in after)
    assert after[0].lam - bp.lam < 0.01
    assert abs(after[0].energy - bp.energy) < 50 * (after[0].lam - bp.lam)


# ------------------------------------------------------------------ (e) paths that stop

def test_failed_corrector_stops_with_status_and_keeps_the_start(build):
    """A corrector allowed one Newton iteration cannot converge: the path stops at once."""
    scene, ring, model = build("square-I", "mesh.nodes_per_edge=12")
    cont = Continuation(Problem.curvature(model, "curvature.out_of_plane", (0.0, 0.0)),
                        max_newton=1)
    res = cont.run(flat_state(ring), 0.0, 0.5, StepControl(ds=0.01, ds_min=1e-3))
    assert res.status == "step_too_small" and not res.completed
    assert "curvature.out_of_plane = 0" in res.message and "ds < 0.001" in res.message
    assert len(res.points) == 1 and res.points[0].lam == 0.0


def test_a_failed_landing_on_the_end_is_retried_with_a_shorter_step(build, monkeypatch):
    """The last step passes the range's end and the corrector is asked to land on it exactly.
    When that fails (made to here unless the step ended within 1e-3 of the end), the step is
    retried shorter: the path still ends exactly at the end, never short of it as 'completed'."""
    scene, ring, model = build("square-I", "mesh.nodes_per_edge=12")
    cont = Continuation(Problem.curvature(model, "curvature.out_of_plane", (0.0, 0.0)))
    real = Continuation.correct
    refused = []

    def picky(self, state, lam, tq, tlam, anchor=None, fixed_lam=None):
        if fixed_lam is not None and abs(lam - fixed_lam) > 1e-3:
            refused.append(lam)
            return None
        return real(self, state, lam, tq, tlam, anchor, fixed_lam)
    monkeypatch.setattr(Continuation, "correct", picky)
    res = cont.run(flat_state(ring), 0.0, 0.3, StepControl(ds=0.01, ds_max=0.05), detect=False)
    assert refused, "the test did not exercise a failed landing"
    assert res.completed, res.message
    assert res.points[-1].lam == 0.3 and res.points[-1].event == "end"
    assert all(p.lam < 0.3 for p in res.points[:-1])


def test_point_limit_stops_run_path_and_writes_what_it_has(tmp_path):
    scene = der.load_scene(SCENES / "square-I.toml",
                           ["mesh.nodes_per_edge=12", "path.max_points=5", "path.to=0.7", *QUIET])
    assert run_path(scene, tmp_path / "p") == 1
    summary = json.loads((tmp_path / "p" / "summary.json").read_text())
    assert (summary["path_status"], summary["path_completed"]) == ("max_points", False)
    assert summary["path_message"] == "5 points"
    rows = _rows(tmp_path / "p" / "path.csv")
    assert len(rows) == 5 and float(rows[-1]["param"]) > 0


def test_der_bending_path_matches_the_bvp_quarter_model(tmp_path):
    """The sense of Theta and the sign and size of M agree with the bundled BVP (the paper's end
    condition): perfect reference ring at kappa 0.5, DER at 31/6 nodes. Measured at 51/8:
    M within 2 % and U within 0.3 % at Theta = 0, 1, 2, 3, 4.5, 6."""
    from der.bvp import problem_from_scene
    from der.bvp.continuation import trace_bending
    from der.solvers.paths import trace_bending_path

    scene = der.load_scene(SCENES / "square-I-reference.toml",
                           ["ring.edge_length_factors=[1,1,1,1]", "mesh.nodes_per_edge=31",
                            "mesh.nodes_per_corner=6", "bending.from=0.0", "bending.to=3.2",
                            "path.to=0.5"])  # (the scene's path is not run here)
    ring = build_ring(scene)
    _, bend, _ = trace_bending_path(scene, ring, RodModel(ring), scene.bending)
    assert bend.completed
    bvp, _ = trace_bending(problem_from_scene(scene, "quarter"), 0.5, 3.2, 0.0, tol=1e-4)
    td = np.array([p.lam for p in bend.points])
    Md = np.array([p.moment for p in bend.points])
    Ud = np.array([p.energy for p in bend.points])
    for th in (0.0, 1.0, 2.0, 3.0):
        Mb = np.interp(th, bvp.param, bvp.M)
        Ub = np.interp(th, bvp.param, bvp.U)
        assert abs(np.interp(th, td, Md) - Mb) < 0.05 * max(abs(Mb), 0.3), th
        assert abs(np.interp(th, td, Ud) - Ub) < 0.01 * Ub, th


def test_step_control_is_a_record_a_test_can_pin():
    """The step rules of continuation are one frozen record: its defaults, and how a step
    grows after a quick corrector, holds after a slower one and shrinks after a slow one."""
    import dataclasses

    sc = StepControl()
    assert (sc.ds, sc.ds_min, sc.ds_max, sc.min_cos, sc.max_drift) == (0.02, 1e-5, 0.1, 0.97,
                                                                        0.25)
    with pytest.raises(dataclasses.FrozenInstanceError):
        sc.ds = 1.0
    assert sc.next_ds(0.01, 3) == pytest.approx(0.016) and sc.next_ds(0.01, 6) == 0.01
    assert sc.next_ds(0.01, 7) == pytest.approx(0.006) and sc.next_ds(0.09, 1) == 0.1


def test_branch_events_of_one_step_are_followed_once():
    """Two eigenvalues crossing zero in one step (a symmetric ring's degenerate pair) give one
    branch to follow, however far apart refinement put the two events (hexagon-I: 0.1432468
    and 0.1432448, 2e-6 apart, were followed twice to congruent copies); events of two steps
    are followed each."""
    from types import SimpleNamespace

    from der.solvers.paths import _stability_branch_points

    def pt(lam, index, event=""):
        return SimpleNamespace(lam=lam, index=index, event=event)

    one_step = [pt(0.13, 0), pt(0.1432468, 2, "branch"), pt(0.1432448, 0, "branch"),
                pt(0.15, 2)]
    assert [p.lam for p in _stability_branch_points(one_step)] == [0.1432468]
    two_steps = [pt(0.13, 0), pt(0.1432468, 1, "branch"), pt(0.1433, 1),
                 pt(0.1440, 1, "branch"), pt(0.15, 0)]
    assert [p.lam for p in _stability_branch_points(two_steps)] == [0.1432468, 0.1440]


def test_an_event_whose_refinement_never_solves_is_marked_unrefined():
    """Regula falsi whose trial correctors all fail keeps the bracket's far end (the path
    point) and says so; one that solves its trials locates the zero and does not."""
    from der.solvers.continuation.events import _regula_falsi

    far = object()
    sig, pt, unrefined, bracket, _ = _regula_falsi(lambda s: (None, None), -1.0, 1.0, 1.0, far,
                                                   12, 1e-5)
    assert pt is far and sig == 1.0 and unrefined and bracket is None
    sig, pt, unrefined, bracket, _ = _regula_falsi(lambda s: (("pt", s), s - 0.3), -0.3, 0.7,
                                                   1.0, far, 12, 1e-5)
    assert not unrefined and pt == ("pt", pytest.approx(0.3, abs=1e-5)) and bracket is None


def test_an_event_whose_correctors_fail_round_the_zero_gets_the_secant_estimate():
    """As beside a branch point, where the bordered matrix is singular: trials within 0.015
    of the zero fail. The iteration ends with a bracket wider than its tolerance, the event point
    is the nearer end (up to the width off), and the secant between the ends gives the zero
    of a linear monitor exactly, with the bracket's parameter interval."""
    from types import SimpleNamespace

    from der.solvers.continuation.events import _put_estimate, _regula_falsi

    def point(s):
        return SimpleNamespace(lam=1.0 + 2.0 * s, energy=5.0 - s)

    def at(s):
        return (None, None) if abs(s - 0.3) < 0.015 else (point(s), s - 0.3)

    far = point(1.0)
    sig, pt, unrefined, bracket, jumped = _regula_falsi(at, -0.3, 0.7, 1.0, far, 12, 1e-5)
    assert not unrefined and bracket is not None and not jumped
    (lo, plo, _), (hi, phi, _) = bracket
    assert lo <= 0.285 and hi >= 0.315
    assert abs(sig - 0.3) >= 0.015
    _put_estimate(pt, point(0.0), bracket)
    assert pt.event_lam == pytest.approx(1.6, abs=1e-12)
    assert pt.event_energy == pytest.approx(4.7, abs=1e-12)
    assert pt.event_bracket == pytest.approx((1.0 + 2.0 * lo, 1.0 + 2.0 * hi))


def test_split_degenerate_pair_is_refined_through_the_fallback_retraction():
    """The imperfect rounded hexagon's degenerate pair, split into two crossings in one step:
    the refinement's trial correctors beside it fail with the retraction that turns the edges
    with the twist increment and converge without it, so both are located (0.14494, 0.14123),
    not left at the step's end (0.150093, marked unrefined)."""
    scene = der.load_scene(SCENES / "hexagon-I.toml", {
        "ring.corners": "rounded", "ring.corner_radius": 0.002,
        "ring.edge_length_factors": [1.0, 1.001, 1.001, 1.0, 1.001, 1.001]})
    ring = build_ring(scene)
    from der.solvers.paths import trace_parameter_path

    main = trace_parameter_path(scene, ring, RodModel(ring), "curvature.out_of_plane", 0.0,
                                0.2, switch=False)[0]
    pair = [p for p in main.points if p.event == "branch" and 0.13 < p.lam < 0.16]
    assert len(pair) == 2 and not any(p.unrefined for p in pair)
    assert sorted(p.lam for p in pair) == pytest.approx([0.14123, 0.14494], abs=2e-4)


def test_an_eigenvalue_that_jumps_over_zero_is_no_branch_point():
    """events._regula_falsi on a monitor that passes through zero (a smooth eigenvalue: the
    bracket closes on the zero) and on one that jumps over it (the barrier's Hessian jumps at a
    kink of the contact barrier, -0.64 to +0.30 in a step of 9e-6 on square-I's branch at
    0.9903): the first is located, the second is flagged ``jumped`` and refine gives no event."""
    from types import SimpleNamespace

    from der.solvers.continuation import events

    def run(f, ds=3.7e-3):
        return events._regula_falsi(lambda s: (SimpleNamespace(s=s), f(s)), f(0.0), f(ds), ds,
                                    SimpleNamespace(s=ds), 12, 1e-5)

    smooth = run(lambda s: 0.3 - 200.0 * s)  # zero at 1.5e-3
    assert not smooth[4] and smooth[0] == pytest.approx(1.5e-3, abs=1e-5)
    for where in (1e-4, 1.5e-3, 3.6e-3):
        jump = run(lambda s, w=where: 0.3 if s < w else -0.64)
        assert jump[4] and abs(jump[0] - where) < 4e-5
    steep = run(lambda s: math.tanh((1.5e-3 - s) / 2e-5))  # steep, but it passes through zero
    assert not steep[4]
    # a step too short to narrow the bracket says nothing
    assert not run(lambda s: 0.3 if s < 2e-5 else -0.64, ds=4e-5)[4]


def test_the_path_line_names_a_followed_branch_that_stopped():
    """der path's line: the main path's status, and each followed branch that neither
    completed nor returned, with where it stopped (the study's status is the main path's)."""
    from types import SimpleNamespace

    def seg(status, lam):
        return SimpleNamespace(status=status, message="", points=[SimpleNamespace(lam=lam)],
                               wall_time_s=0.0)

    path = SimpleNamespace(scene=SimpleNamespace(name="sq"), param="curvature.out_of_plane",
                           segments=[seg("completed", 1.2), seg("step_too_small", 1.0933),
                                     seg("returned", 0.4)], points=[], folds=[],
                           branch_points=[])
    text = path_study.line(path)
    assert "path completed" in text and "2 branches followed" in text
    assert "branch 1 step_too_small at curvature.out_of_plane = 1.0933" in text
    assert "branch 2" not in text
