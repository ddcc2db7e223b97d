"""Steps across a kink of the contact barrier.

The barrier (der.kernels.contact) is C2 in each pair's distance but only C1 where a pair
changes piece: its closest point passes an end of an edge (the distance type changes, as in
IPC) or its mollifier's threshold is crossed. The Hessian jumps there, and so does the path's
tangent: every step across is refused by the tangent test, however short. Where a pair comes
within reach the barrier is C2, but its second derivative rises from zero at a rate
``kappa / dhat``, on the path's scale as sharp. A step of at most ``MAX_DS`` refused by the
tangent test alone (its drift below ds) is accepted when the jump is explained by a kink
(:func:`crossed`), from both ends of the step:

- some active pair is on another piece at the new point than at the last, or was out of reach
  there (:meth:`ContactModel.pieces`);
- the step lands where a path through a kink goes: its secant lies within the test's cosine
  of the plane of the last and the new tangents, with positive coefficients along both (the
  path went on along the last tangent, then along the new one; :func:`secant_in_plane`, no
  factorisation);
- the tangent at the new point of the barrier continued smoothly from the last point's pieces
  (:meth:`ContactModel.terms_continued`) is within the test's cosine of the last tangent: the
  jump is the changed pieces' (:func:`continued_tangent`, one factorisation).

At the steps taken on square-I (16 and 50 nodes per edge, its bending at 30) and hexagon-I's
ramp the secant's cosine is 1 - 9e-4 to 1 - 5e-11 and the continued tangent's 0.971 to
1 - 2e-9, against 0.64 to 0.95 for the true tangent's. A point moved by ds / 2 along a soft mode
of the Hessian keeps the continued tangent (cos 1 - 6e-7) but not the secant (0.89 to 0.91),
and one moved by ds in a random direction neither (0.06, 0.64): both are refused. A point
within about ds / 4 of the plane, or a branch point exactly on a kink, is not told apart.

The tangent at the last point of the barrier continued from the new point's pieces is no test:
where pairs come within reach (most kink steps) that barrier is the last point's own (the pairs
are out of reach there), so its tangent is the last tangent (to 1e-7), and with the barrier's
formula continued past the activation distance instead it turns faster than the path (cos 0.29
to 0.97 against the new tangent).

Folds and index changes across such a step are still found (the events' test reads the true
model at both points). The next step's predictor is first order (the tangent's jump is not the
path's curvature).
"""
from __future__ import annotations

import math

import numpy as np

MAX_DS = 1e-4  # a step this short at most crosses a kink: the path on either side is resolved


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
    clam = np.array([r.clam for r in bs.rows])
    try:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = cont.unit_tangent(bs, np.concatenate([cont._glam, -clam]), prev)
    except ZeroDivisionError:
        return None
    return t if np.isfinite(t[1]) and np.all(np.isfinite(t[0])) else None  # a zero solution


def secant_in_plane(cont, prev, state, lam, t0, t1):
    """Where the step's secant from the point ``prev`` to (state, lam) lies against the plane
    of the unit tangents ``t0`` (the last) and ``t1`` (the new): (the cosine of its angle to
    that plane, its projection's coefficients along ``t0`` and ``t1`` over its length), or None
    when the tangents are parallel."""
    w = cont.w
    sq, sl = state.q - prev.state.q, lam - prev.lam
    c = float(w * t0[0] @ t1[0] + t0[1] * t1[1])
    det = 1.0 - c * c
    ns = math.sqrt(w * sq @ sq + sl * sl)
    if not det > 1e-12 or not ns > 0.0:
        return None
    r0 = float(w * t0[0] @ sq + t0[1] * sl)
    r1 = float(w * t1[0] @ sq + t1[1] * sl)
    a, b = (r0 - c * r1) / det, (r1 - c * r0) / det
    return math.sqrt(max(a * r0 + b * r1, 0.0)) / ns, a / ns, b / ns


def _cos(cont, a, b):
    return float(cont.w * a[0] @ b[0] + a[1] * b[1])


def crossed(cont, prev, state, lam, prev_tangent, new_tangent, min_cos):
    """Did the step from the point ``prev`` to (state, lam), refused by the tangent test, cross
    a kink of the barrier and nothing else (module docstring)? ``state`` must be the point of
    the last ``cont.tangent`` call, ``new_tangent`` its tangent (oriented by the step). Any
    failure of the test's factorisations or solves is a refusal."""
    try:
        contact = cont.p.model_at(lam).contact
        if contact is None or contact.pieces(state.x, prev.state.x)[1] == 0:
            return False
        sec = secant_in_plane(cont, prev, state, lam, prev_tangent, new_tangent)
        if sec is None or not (sec[0] > min_cos and sec[1] > 0.0 and sec[2] > 0.0):
            return False
        t = continued_tangent(cont, state, lam, prev.state, prev_tangent)
        return t is not None and _cos(cont, t, prev_tangent) > min_cos
    except (ArithmeticError, ValueError):  # np.linalg.LinAlgError is a ValueError
        return False
