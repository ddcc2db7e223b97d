"""Steps across a kink of the contact barrier.

The barrier (der.kernels.contact) is C2 in each pair's distance but only C1 where a pair
changes piece: its closest point passes an end of an edge (the distance type changes, as in
IPC) or its mollifier's threshold is crossed. The Hessian jumps there, and so does the path's
tangent: every step across is refused by the tangent test, however short. A step of at most
``MAX_DS`` refused by the tangent test alone (its drift below ds) is accepted when the jump is
explained by a kink: some active pair is on another piece at the new point than at the last
(:meth:`ContactModel.pieces`), and the tangent at the new point of the barrier continued
smoothly from the last point's pieces (:meth:`ContactModel.terms_continued`) is within the
test's cosine of the last tangent. Across a kink that continued path is the path before it, so
its tangent turns no more than along any smooth stretch. What is checked is the tangent at the
point reached, not where the point lies: a point moved by ds off the path in a random direction
gives a continued cosine of 0.06 (square-I, 16 nodes per edge, at 0.4749) and is refused, but a
corrector that converged on a nearby branch along a soft mode, or a branch point exactly on a
kink, is not told apart. Folds and index changes across such a step are still found (the
events' test reads the true model at both points). The next step's predictor is first order
(the tangent's jump is not the path's curvature).
"""
from __future__ import annotations

import math

import numpy as np

MAX_DS = 1e-4  # a step this short at most crosses a kink: the path on either side is resolved


def _solve_tangent(cont, bs, glam, orient):
    """The unit tangent of the bordered system just factored in ``bs`` (its rows' ``clam``,
    ``dg/dlam`` = ``glam``), oriented along ``orient`` = (tq, tlam); None if not finite."""
    clam = np.array([r.clam for r in bs.rows])
    b = np.concatenate([glam, -clam])
    tq, tlam = orient
    nd = bs.nd
    c = np.concatenate([cont.w * tq, np.zeros(bs.nc)])
    z, dl = bs.solve(b, c, tlam, np.zeros(nd + bs.nc), 1.0)
    dq = z[:nd]
    nrm = math.sqrt(cont.w * dq @ dq + dl * dl)
    if not np.isfinite(nrm) or nrm == 0.0:
        return None
    dq, dl = dq / nrm, dl / nrm
    if cont.w * dq @ tq + dl * tlam < 0:
        dq, dl = -dq, -dl
    return dq, dl


def continued_tangent(cont, state, lam, ref, prev):
    """The unit tangent at (state, lam) of the path of the model whose barrier is continued from
    the pieces of the state ``ref`` (oriented along ``prev`` = (tq, tlam)), or None if its
    factorisation fails. Uses the factorisation's local Hessians and ``dg/dlam`` of the tangent
    just computed at the point (``cont.tangent``) and refactors the shared solver, so the cached
    factorisation is dropped."""
    last = cont._last_factored
    if last is None or last[0] is not state or last[1] != lam or cont._glam is None:
        return None
    _, _, hv, hs, bs, _ = last[2]
    model = cont.p.model_at(lam)
    _, _, H, nodes = model.contact.terms_continued(state.x, ref.x)
    cont._last_factored = None
    ok = bs.factor(hv, hs, (H, nodes) if len(nodes) else None)
    cont.factorizations += 1
    if not ok:
        return None
    return _solve_tangent(cont, bs, cont._glam, prev)


def continued_tangent_back(cont, prev, ref, orient):
    """The unit tangent at the path point ``prev`` of the path of the model whose barrier is
    continued from the pieces of the state ``ref`` (oriented along ``orient``), or None if it
    fails: its local Hessians, constraint rows and ``dg/dlam`` made there (as
    :meth:`Continuation._system` makes them), factored in the shared solver (or one of its own
    for rows of another band), so the cached factorisation is dropped."""
    from der.solvers.continuation.bordered import BorderedSolver

    state, lam = prev.state, prev.lam
    model = cont.p.model_at(lam)
    _, _, hv, hs = model.local_hessians(state)
    glam = cont.p.dg_dlam(state, lam)
    rows = cont.constraints(state, lam)
    _, _, H, nodes = model.contact.terms_continued(state.x, ref.x)
    cont._last_factored = None
    key = BorderedSolver.key(rows)
    bs = cont._bs if getattr(cont, "_bs_key", None) == key else BorderedSolver(model, rows)
    bs.rows = rows
    ok = bs.factor(hv, hs, (H, nodes) if len(nodes) else None)
    cont.factorizations += 1
    if not ok:
        return None
    return _solve_tangent(cont, bs, glam, orient)


def _cos(cont, a, b):
    return float(cont.w * a[0] @ b[0] + a[1] * b[1])


def crossed(cont, prev, state, lam, prev_tangent, new_tangent, min_cos):
    """Did the step from the point ``prev`` to (state, lam), refused by the tangent test, cross
    a kink of the barrier and nothing else (module docstring)? ``state`` must be the point of
    the last ``cont.tangent`` call, ``new_tangent`` its tangent (oriented by the step). Any
    failure of the test's factorisations or solves is a refusal."""
    contact = cont.p.model_at(lam).contact
    try:
        if contact is None or contact.pieces(state.x, prev.state.x)[1] == 0:
            return False
        t = continued_tangent(cont, state, lam, prev.state, prev_tangent)
        if t is None or not _cos(cont, t, prev_tangent) > min_cos:
            return False
        tb = continued_tangent_back(cont, prev, state, new_tangent)
        return tb is not None and _cos(cont, tb, new_tangent) > min_cos
    except (ArithmeticError, ValueError):  # np.linalg.LinAlgError is a ValueError
        return False
