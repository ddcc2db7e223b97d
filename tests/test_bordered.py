"""The continuation's bordered solver (der.solvers.continuation.bordered) against dense linear
algebra, at an equilibrium of a path and away from one."""
import numpy as np
import pytest

from der.solvers.continuation import Continuation, Problem, StepControl
from der.solvers.continuation.constraints import Gauge
from der.solvers.start import flat_state


@pytest.fixture(scope="module")
def rounded(build):
    """square-I-reference (rounded corners) at 20/4 nodes, on its path to 0.3."""
    _, ring, model = build("square-I-reference", "mesh.nodes_per_edge=20",
                           "mesh.nodes_per_corner=4")
    cont = Continuation(Problem.curvature(model, "curvature.out_of_plane", (0.0, 0.0)))
    res = cont.run(flat_state(ring), 0.0, 0.3, StepControl(ds=0.02, ds_max=0.05), detect=False)
    assert res.completed, res.message
    return cont, res


def _dense_K(cont, state, lam):
    model = cont.p.model_at(lam)
    _, _, hv, hs = model.local_hessians(state)
    H = model.csr(hv, hs).toarray()
    C = cont.p.dense_rows(cont.constraints(state, lam))
    nc = len(C)
    return np.block([[H, C.T], [C, np.zeros((nc, nc))]])


def test_gauge_rows_keep_the_band_of_the_hessian(rounded):
    """A free ring's gauge rows (nodes 0 and 1) sit before node 0 in the band order, so the
    bordered matrix has the Hessian's own half-bandwidth (19 here; 24 with the rows after
    node 0)."""
    cont, res = rounded
    p = res.points[-1]
    bs = cont._factored(p.state, p.lam)[4]
    model = cont.p.model_at(p.lam)
    _, _, hv, hs = model.local_hessians(p.state)
    assert bs.kl == model.banded(hv, hs).shape[0] - 1


@pytest.mark.parametrize("where", ["point", "off"])
def test_bordered_solve_and_det_sign_match_dense(rounded, where):
    """solve_K, the bordered solve and the sign of det K agree with dense LAPACK, at a path
    point and at a state moved off it (a non-equilibrium, as the corrector's iterates)."""
    cont, res = rounded
    p = res.points[len(res.points) // 2]
    state = p.state
    if where == "off":
        state = state.retracted(1e-3 * np.sin(np.arange(state.q.size)))
    cont.gauge = cont.gauge or Gauge.of(res.points[0].state)
    bs = cont._factored(state, p.lam)[4]
    K = _dense_K(cont, state, p.lam)
    r = np.cos(np.arange(len(K)))
    # K is stiff (stretching entries ~4e8, condition ~1e12): compare backward errors
    scale = np.abs(K).max()
    y = bs.solve_K(r)
    assert np.abs(K @ y - r).max() < 1e-13 * scale * np.abs(y).max()
    assert np.abs(y - np.linalg.solve(K, r)).max() < 1e-4 * np.abs(y).max()
    b, c = np.sin(np.arange(len(K)) * 0.3), np.cos(np.arange(len(K)) * 0.2)
    z, s = bs.solve(b, c, 0.7, r, 0.1)
    assert np.abs(K @ z + b * s - r).max() < 1e-13 * scale * np.abs(z).max()
    assert abs(c @ z + 0.7 * s - 0.1) < 1e-13 * scale * np.abs(z).max()
    assert bs.det_sign() == int(np.sign(np.linalg.slogdet(K)[0]))
