"""Branches: leaving a turning branch point, entering a bifurcating branch, and recognising a
branch that closes on itself."""
from __future__ import annotations

import math

import numpy as np

from der.solvers.continuation.records import StepControl


def other_tangent(cont, bp, sense):
    """At a turning branch point ``bp`` (``t_lam = 0``, the tangent ``t`` of the arriving
    branch a null vector of H), the unit tangent of the other branch through it, with
    ``sign(t_lam) = sense``, or None.

    There the extended Jacobian ``J = [K | b]`` has a two-dimensional kernel, ``t`` and the
    other branch's tangent. A kernel vector ``t2`` beside ``t``, with ``t_lam = 1`` (the other
    branch crosses ``lam`` transversally), solves ``K z + psi sigma = -b``, ``t . z =
    -t_lam(bp)``, bordered by ``psi = (tq, 0)`` (the null vector, for the missing range
    direction; ``sigma`` comes out ~0). The other branch's tangent is the combination of ``t``
    and ``t2`` that solves the algebraic bifurcation equation (:func:`_bifurcation_tangent`):
    ``t2`` itself only where the pitchfork is symmetric (on square-inplane at 1.4325 they are
    41 degrees apart, and the trial steps along ``t2`` fail where the root's converge).

    At a double branch point (two eigenvalues at zero together, :func:`events.null_dim`) the
    kernel of H is two-dimensional and ``t`` spans only part of it: the other branch (the
    more symmetric path through the point) is then the solution of ``K z = -b`` orthogonal to
    K's whole near kernel, computed from the LU (:meth:`BorderedSolver.near_kernel`) and
    bordering the system instead of ``psi``."""
    from der.solvers.continuation import events

    tq, tl = bp.tangent, bp.t_lam
    _, _, bs, ok, b, _, _ = cont._system(bp.state, bp.lam)
    nd = bs.nd
    k = events.null_dim(bp.eigs)
    if k >= 2:
        z, _ = bs.solve_bordered(bs.near_kernel(k)[1], -b)
    else:
        psi = np.concatenate([tq, np.zeros(bs.nc)])
        c = np.concatenate([cont.w * tq, np.zeros(bs.nc)])
        z, _ = bs.solve(psi, c, 0.0, -b, -tl)
    dq = z[:nd]
    if not np.all(np.isfinite(dq)):
        return None
    nrm = math.sqrt(cont.w * dq @ dq + 1.0)
    t = (dq / nrm, 1.0 / nrm)
    if k == 1:
        t = _bifurcation_tangent(cont, bp, bs, t)
    s = 1.0 if sense >= 0 else -1.0
    return s * t[0], s * t[1]


def _bifurcation_tangent(cont, bp, bs, t2, h=1e-3):
    """The tangent of the other branch through the simple branch point ``bp``: the root of the
    algebraic bifurcation equation ``phi . g''[a t + b t2]^2 = 0`` (``phi`` K's null vector,
    :meth:`BorderedSolver.near_kernel`; ``t`` the arriving branch's tangent, ``t2`` a kernel
    vector of ``[K | b]`` beside it; ``g''`` the second derivative of the gradient in (q,
    lam), by central second differences of ``g`` along each direction, ``h`` in the
    arclength metric) that lies farther from ``t`` (the other root is ``t`` itself, to the
    accuracy of ``bp``), as a unit tangent with ``t_lam > 0``; ``t2`` where the equation has
    no real roots or the root does not cross ``lam`` (``|t_lam| < 0.01``)."""
    w = cont.w
    t1 = (bp.tangent, bp.t_lam)
    phi = bs.near_kernel(1)[1][:bs.nd, 0]
    g0 = cont.p.model_at(bp.lam).energy_grad(bp.state)[1]

    def form(a, b):
        tq, tl = a * t1[0] + b * t2[0], a * t1[1] + b * t2[1]

        def g(e):
            return cont.p.model_at(bp.lam + e * tl).energy_grad(bp.state.moved(e * tq))[1]
        return phi @ (g(h) + g(-h) - 2 * g0) / (h * h)
    A, C = form(1.0, 0.0), form(0.0, 1.0)
    B = 0.5 * (form(1.0, 1.0) - A - C)
    disc = B * B - A * C
    if not (np.isfinite(disc) and disc >= 0):
        return t2
    r = -(B + math.copysign(math.sqrt(disc), B))
    best = None
    for a, b in ((r, A), (C, r)):  # the roots a / b of A a^2 + 2 B a b + C b^2 = 0
        tq, tl = a * t1[0] + b * t2[0], a * t1[1] + b * t2[1]
        nrm = math.sqrt(w * tq @ tq + tl * tl)
        if nrm == 0:
            continue
        tq, tl = (tq / nrm, tl / nrm) if tl >= 0 else (-tq / nrm, -tl / nrm)
        cos = abs(w * tq @ t1[0] + tl * t1[1])
        if best is None or cos < best[0]:
            best = (cos, tq, tl)
    if best is None or best[2] < 0.01:
        return t2
    return best[1], best[2]


def leave_turn(cont, bp, sense, ds):
    """How to leave the turning branch point ``bp``: along the half of the other branch
    through it with the lower index (one eigenvalue crosses zero there, so one half is one
    index lower: the stable one where there is one, which a ring loaded slowly follows),
    measured at a trial step ``ds`` each way; on a tie (or without stability) the half with
    ``sign(t_lam) = sense``. Returns (tangent, start) or None: ``start`` None, leave ``bp``
    along ``tangent``; else ``start`` is an equilibrium on that half, a trial's, to go on from.

    The other branch's tangent (:func:`other_tangent`) is rough where ``bp`` is located only
    roughly (the corrector fails beside a branch point, so regula falsi stops short of it: on
    square-inplane at 1.434 the located point has ``t_lam = -0.004`` and lies ~0.02 off the
    other branch, whose tangent comes out 40 degrees off). A trial whose corrector fails
    along it is then a Newton solve at the trial's ``lam`` (from ``bp`` moved along the
    tangent, or from ``bp`` itself), and the half chosen by such a trial is entered at the
    trial's equilibrium, with its own tangent.

    At a double branch point (:func:`events.null_dim`) the arriving branch reaches the more
    symmetric path only to within its offset along the two-dimensional kernel (pentagon-I at
    50 nodes per edge: the trial steps' correctors move ~0.0034 from the predictor, 4 ds at
    ds = 8e-4), which no step's drift check passes; there the half chosen is always entered
    at its trial's equilibrium, when the trial's tangent is within ``min_cos_leaving`` of the
    predicted one (else the trial counts as failed)."""
    from der.solvers.continuation import events

    t = other_tangent(cont, bp, 1.0)
    if t is None:
        return None
    double = events.null_dim(bp.eigs) >= 2
    best = None
    for sgn in (1.0, -1.0):
        ts = (sgn * t[0], sgn * t[1])
        pt, start = None, None
        if cont.stability_fn is not None:
            pt = events.sub(cont, bp, ts[0], ts[1], ds)
            if double and pt is not None:
                along = cont.w * pt.tangent @ ts[0] + pt.t_lam * ts[1]
                pt = start = pt if along > StepControl.min_cos_leaving else None
            if pt is None:
                pt = start = _trial_at_fixed_lam(cont, bp, ts, ds)
        idx = pt.index if pt is not None and pt.index is not None else math.inf
        key = (idx, 0 if ts[1] * sense > 0 else 1)

        if best is None or key < best[0]:
            best = (key, ts, start)
    return best[1], best[2]


def _trial_at_fixed_lam(cont, bp, t, ds):
    """The equilibrium that Newton reaches at ``lam = bp.lam + ds t_lam`` from ``bp`` moved by
    ``ds tq`` (``t`` = (tq, t_lam) a rough tangent of a branch through ``bp``), or from ``bp``
    itself, as a path point with its stability and its tangent (oriented away from ``bp``),
    or None: no convergence, or a point whose tangent runs along ``bp``'s own (the arriving
    branch, not the other)."""
    res = None
    for f in (1.0, 0.5, 0.25, 0.125):  # nearer the branch point the trial's Newton does better
        lam1 = bp.lam + f * ds * t[1]
        for d in (f * ds, 0.0):
            res = cont.correct(bp.state.retracted(d * t[0]), lam1, t[0], t[1], fixed_lam=lam1)
            if res is not None:
                break
        if res is not None:
            break
    if res is None:
        return None
    sgn = 1.0 if t[1] > 0 else -1.0
    tq, tl = cont.tangent(res[0], res[1], (np.zeros_like(t[0]), sgn))
    arriving = cont.w * tq @ bp.tangent + tl * bp.t_lam
    if abs(arriving) > 0.9:
        return None
    return cont.point(res[0], res[1], tq, tl, res[2], bp.branch)


def state_distance(a, b, w):
    """Root-mean-square distance of two states per node (weight ``w = 1/N``): node positions
    and material directors d1. Not the dofs: around a closed loop of the path the reference
    frames come back turned (a holonomy) and the twist angles with them, the same shape having
    other (u, theta)."""
    d1a, d1b = a.directors()[0], b.directors()[0]
    return math.sqrt(w * (np.sum((a.x - b.x) ** 2) + np.sum((d1a - d1b) ** 2)))


def returned(cont, home, pt, pts, ds):
    """Has a followed branch closed on itself: back at its branch point ``home`` after going
    away, or back on its own earlier path, travelling the same way (a closed loop, e.g.
    when the minimisation that entered it landed on an isola: it never passes ``home``)?
    The latter: within half a step ``ds`` of a point 20 or more points back, in the
    arclength metric, with tangents within 25 degrees."""
    w = cont.w

    def dist(a, b):
        return abs(a.lam - b.lam) + abs(a.energy - b.energy) / max(1.0, abs(b.energy))

    # the same state, not a mirror image of it at the same (lam, U): the gauge is fixed, so
    # the states compare directly (mirror images differ by O(1))
    far = max(dist(q, home) for q in pts)
    if far > 0.05 and dist(pt, home) < 0.01 and state_distance(pt.state, home.state, w) < 0.2:
        return True
    r = 0.5 * ds
    for q in pts[:-20]:
        if abs(q.lam - pt.lam) >= r or q.tangent is None:
            continue
        if (state_distance(pt.state, q.state, w) ** 2 + (pt.lam - q.lam) ** 2 < r * r
                and w * pt.tangent @ q.tangent + pt.t_lam * q.t_lam > 0.9):
            return True
    return False


def align(state, t_gauge):
    """Rotate ``state`` rigidly about node 0 so that edge 0 points along ``t_gauge``."""
    from der.model.rotations import rotation_between

    e = state.x[1] - state.x[0]
    R = rotation_between(e / np.linalg.norm(e), t_gauge)
    return state if R is None else state.rotated(R, center=state.x[0])


def switch_branch(cont, bp, stop, steps=StepControl(ds=0.01), **run):
    """Follow the branch that bifurcates at the branch point ``bp`` of a free ring.

    The bifurcating branch leaves along the null eigenvector ``phi`` (the mode whose eigenvalue
    goes through zero). A supercritical pitchfork (the main path loses stability, a stable pair
    of branches appears beyond it) is entered by energy minimisation at ``lam_bp + ds`` from
    ``q_bp + eps phi``; the result is accepted if it has moved off the main path along ``phi``,
    and continuation then follows it to ``stop`` (``run``: :meth:`Continuation.run`'s options;
    ``switch_at_turns`` on by default). Returns the PathResult, or None when the minimisation
    falls back onto the main path (a subcritical branch: not followed) or under loads (the
    minimisation would need the loads' constraints)."""
    from der.analysis.stability import stability
    from der.solvers.newton import relax

    p = cont.p
    if p.loads is not None:
        return None
    st = stability(p.model_at(bp.lam), bp.state, n_eigs=3, want_vectors=True)
    if not st.ok:
        return None  # no null eigenvector to leave along
    phi = st.modes[:, int(np.argmin(np.abs(st.eigenvalues)))]  # the mode through zero
    phi = phi / math.sqrt(cont.w * phi @ phi)
    direction = 1.0 if stop > bp.lam else -1.0
    lam1 = bp.lam + direction * steps.ds
    eps = 0.05
    r = relax(p.model_at(lam1), bp.state.moved(eps * phi), tol=cont.tol, max_iter=200,
              homotopy=())
    if not r.converged:
        return None
    if abs(cont.w * phi @ (r.state.q - bp.state.q)) < 0.2 * eps:
        return None
    s1 = align(r.state, cont.gauge.tangent)
    nt = cont.tangent(s1, lam1, (np.zeros(p.nd), direction))
    run.setdefault("switch_at_turns", True)
    return cont.run(s1, lam1, stop, steps, first_tangent=nt, branch=bp.branch + 1, home=bp,
                    **run)
