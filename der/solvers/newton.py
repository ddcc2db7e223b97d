"""Static relaxation: Newton's method with a modified Cholesky, a line search and saddle escape.

Globalisation. Each iteration factors ``H + lam D`` (``D = diag |H|``) by banded Cholesky, with
``lam`` raised until the factorisation succeeds and the step, followed by a second-order
correction, lowers the energy by a fair share of what the quadratic model predicts
(Levenberg-Marquardt); the step is a descent direction even where ``H`` is indefinite (the flat
ring). Near a minimum ``lam = 0`` and convergence is quadratic. A homotopy in the stretching
stiffness (see :func:`relax`) keeps the stiff inextensibility from shrinking Newton's basin.

Stopping. Converged when the largest gradient component of ``U L / (G J)`` with respect to the
dofs ``(x / L, theta)`` is below ``tol``: a force below ``tol G J / L^2`` on every node and a
moment below ``tol G J / L`` on every edge. The gradient cannot be computed more accurately than
about ``eps max_i H_ii`` (round-off in the stiff stretching forces of short edges; the floor
``8 eps max_i H_ii`` grows as 1 / h: 1.3e-4 at 1000 nodes per edge, 1e-3 at 2000). Below that
floor the test accepts a gradient above ``tol`` only once a Newton step has moved no dof by more
than ``STEP_TOL`` (1e-10) (or the pure Newton step computed there is that small and no step
the energy or gradient can confirm is found in ``FLOOR_TRIES`` more), or after
``FLOOR_ITERATIONS`` iterations there: the round-off lies in
the stiff stretching and moves the state by round-off only, so the state's accuracy does not
degrade with the mesh (stopping where the floor is first crossed left the shape 1e-5 L off at
2000 nodes per edge, against 4e-7 at 1000; now 1.2e-7 and 4.7e-7). The tolerance applied is the
result's ``tol_used`` and is stated in its message. A point that meets the test but whose
Hessian is not positive definite (it fails Cholesky with only the rigid-body shift) is a saddle:
Newton does not stop there, it steps along the most negative eigenvector and goes on
(``escapes`` counts them). Non-convergence is a result (``converged = False`` with a status and
a message), never an exception: ``max_iter``, ``stalled``, ``diverged``, ``time_budget``,
``escape_failed`` (the saddle's unstable mode could not be computed).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import LinAlgError
from scipy.linalg.lapack import dpbtrf, dpbtrs

from der.model.assembly import pin_gauge


@dataclass
class RelaxResult:
    state: object
    converged: bool
    status: str          # "converged" | "max_iter" | "stalled" | "diverged" | "time_budget"
    #                      | "escape_failed" (the saddle's lowest mode could not be computed)
    #                      | "infeasible" (with contact: the start touches or passes through itself)
    message: str
    iterations: int
    energy: float        # U L / (G J)
    grad_norm: float     # max |dU/dq| (dimensionless)
    escapes: int = 0     # saddle escapes along negative-curvature directions
    wall_time_s: float = 0.0
    history: list = field(default_factory=list)  # (energy, grad_norm, tau, step) per iteration
    levels: list = field(default_factory=list)   # multilevel start (solvers.multilevel)
    tol_used: float = 0.0  # the gradient test applied: tol, or the round-off floor above it
    stages: list = field(default_factory=list)   # (EA factor, iterations, status) per stage


THETA_WEIGHT = 1e-2  # metric weight of a twist dof per unit length, relative to a position dof


def cholesky(m):
    """Upper banded Cholesky factor of ``m`` (F-ordered, overwritten), or None if ``m`` is not
    positive definite (LAPACK stops at the first bad pivot: a failure costs less than a
    success)."""
    c, info = dpbtrf(m, lower=0, overwrite_ab=1)
    return c if info == 0 else None


def factor(ab, tau_rel=0.0, shift_floor=0.0, max_tries=60, metric=None, hint=None):
    """Cholesky of ``ab + tau W + shift_floor D`` (banded; ``D = diag |H|``; ``W`` the diagonal
    ``metric`` in banded order, default ``D``), with ``tau`` the first of ``tau_rel``, then
    tenfold, that succeeds. Returns (factor, tau, k): ``tau`` the ``k``-th of the sequence
    (the failures, had every smaller one been tried). ``hint``: a shift that is likely close
    (the last one found); the search starts there, the answer is the same."""
    d = np.abs(ab[-1])
    d = np.maximum(d, 1e-12 * d.max())
    w = d if metric is None else metric
    floor = shift_floor * d if shift_floor else None
    taus = [tau_rel]

    def tau(k):
        while len(taus) <= k:  # the sequence as far as needed: tau_rel, then tenfold
            taus.append(1e-8 if taus[-1] == 0.0 else taus[-1] * 10.0)
        return taus[k]

    def attempt(k):
        m = np.array(ab, order="F")
        m[-1] += tau(k) * w if floor is None else tau(k) * w + floor
        return cholesky(m)

    # the first shift of the sequence that succeeds. As positive definiteness only grows with
    # tau: from the hint, or after the first three in turn (the common case), gallop (steps
    # 2, 4, 8, ...) and bisect, the same tau as trying them all in turn, in about 2 log2(k)
    # factorisations instead of k + 1 (13 failures on the first step from a prolonged start)
    kh = 0
    if hint is not None and hint > tau_rel:
        while kh < max_tries - 1 and tau(kh) < hint:
            kh += 1
    if kh > 2:
        c = attempt(kh)
        if c is not None:  # gallop down to a failure (or to k = 0), then bisect
            lo, hi, step = -1, kh, 1
            while hi - step > lo:
                ck = attempt(hi - step)
                if ck is None:
                    lo = hi - step
                    break
                hi, c, step = hi - step, ck, 2 * step
            return _bisect(attempt, lo, hi, c, taus)
        lo, step = kh, 1
    else:
        for k in range(min(3, max_tries)):
            c = attempt(k)
            if c is not None:
                return c, taus[k], k
        if max_tries <= 3:
            raise LinAlgError("no positive definite shift found")
        lo, step = 2, 2  # lo: a shift that fails
    while True:
        k = min(lo + step, max_tries - 1)
        ck = attempt(k)
        if ck is not None:
            return _bisect(attempt, lo, k, ck, taus)
        if k == max_tries - 1:
            raise LinAlgError("no positive definite shift found")
        lo, step = k, 2 * step


def _bisect(attempt, lo, hi, c, taus):
    """The first success between a failing ``lo`` (-1: none known) and a succeeding ``hi`` (its
    factor ``c``): (factor, tau, index)."""
    while hi - lo > 1:
        mid = (lo + hi) // 2
        cm = attempt(mid)
        if cm is not None:
            hi, c = mid, cm
        else:
            lo = mid
    return c, taus[hi], hi


def _solve(layout, c, g):
    """Solve with the factor ``c`` of a banded matrix in ``layout`` a system in the natural dof
    order."""
    y, _ = dpbtrs(c, layout.to_band(g), lower=0, overwrite_b=1)
    return layout.from_band(y)


def lowest_mode(model, state):
    """Most negative eigenpair of the Hessian (rigid-body modes projected out)."""
    from der.analysis.stability import stability

    st = stability(model, state, n_eigs=1, want_vectors=True)
    if not st.ok:
        return None, st.message
    return st.eigenvalues[0], st.modes[:, 0]


def relax(model, state, tol=1e-8, max_iter=200, escape_saddles=True, homotopy=(1e-4, 1e-2),
          time_budget_s=600.0) -> RelaxResult:
    """Minimise the energy of ``model`` from ``state``.

    Nearly inextensible rods make Newton's quadratic basin tiny far from equilibrium (a step
    across a curved inextensible valley stretches edges at second order and the real E A
    punishes it). So the minimisation first runs with the stretching stiffness scaled by each
    factor of ``homotopy`` in turn, to a loose tolerance, and ends with the real E A to ``tol``:
    the intermediate minima are only starting points, the answer is always the real model's.
    ``max_iter`` counts every stage; an early stage may use at most a quarter of it
    (:func:`stage_budgets`) and hands its last iterate on when it runs out, so the real model
    keeps at least half. ``time_budget_s``: wall-clock seconds for all stages together.
    """
    from der.linalg import single_thread

    with single_thread():
        return _relax(model, state, tol, max_iter, escape_saddles, homotopy, time_budget_s)


STAGE_SHARE = 0.25  # the most of max_iter one early stage of the stretch homotopy may use


def stage_budgets(max_iter, n_early):
    """Iteration budgets of the ``n_early`` early homotopy stages: each at most a quarter of
    ``max_iter`` (an early stage only provides a start; one that runs out hands its last
    iterate on), so the final stage, the real model, keeps at least half of ``max_iter``."""
    share = max(1, int(STAGE_SHARE * max_iter)) if n_early else 0
    share = min(share, max_iter // (2 * n_early)) if n_early else 0
    return [max(1, share)] * n_early


def _relax(model, state, tol, max_iter, escape_saddles, homotopy, time_budget_s):
    t0 = time.perf_counter()
    s = state
    hist = []
    total = 0
    escapes = 0
    stages = []
    factors = tuple(homotopy)
    budgets = stage_budgets(max_iter, len(factors))
    for f, budget in zip(factors + (1.0,), budgets + [None]):
        last = f == 1.0 and budget is None
        budget = max_iter - total if last else budget
        r = _newton(model if f == 1.0 else model.with_ea_scale(f), s,
                    tol if last else max(1e-6, tol), budget, escape_saddles and last,
                    t0 + time_budget_s, early=not last)
        total += r.iterations
        escapes += r.escapes
        hist += r.history
        stages.append((f, r.iterations, r.status))
        s = r.state
        if not r.converged and (last or r.status != "max_iter"):
            break
    if r.status == "max_iter":
        parts = ", ".join(f"{it} at EA x {f:g}" for f, it, _ in stages)
        r.message = (f"{total} iterations in all ({parts}), max_iter {max_iter}; "
                     f"gradient {r.grad_norm:.2e} > tol {tol:.1e}")
    elif not r.converged and len(stages) > 1:
        r.message += f" (in the stage at EA x {stages[-1][0]:g}, after {total} iterations)"
    r.iterations, r.escapes, r.history, r.stages = total, escapes, hist, stages
    r.wall_time_s = time.perf_counter() - t0
    return r


@dataclass
class _Walk:
    """The iterate of :func:`_newton` and what it carries from one iteration to the next."""

    s: object
    E: float
    g: np.ndarray
    tol: float
    lam: float = 0.0     # the Levenberg-Marquardt shift
    lam_pd: float = 0.0  # a shift the Hessian was last seen to need to be positive definite
    lam_found: float = 0.0  # the last shift the search found (where the next one starts)
    it: int = 0
    escapes: int = 0
    last_step: float = np.inf  # max |dq| of the last accepted step (x / L and theta)
    at_floor: int = 0          # iterations taken with the gradient below the round-off floor
    hist: list = field(default_factory=list)

    def result(self, converged, status, message, gn, tol_used=None):
        return RelaxResult(self.s, converged, status, message, self.it, self.E, gn,
                           self.escapes, 0.0, self.hist,
                           tol_used=self.tol if tol_used is None else tol_used)


def _newton(model, s, tol, max_iter, escape_saddles, deadline, chord_steps=4,
            early=False) -> RelaxResult:
    """Levenberg-Marquardt-damped Newton with a second-order correction.

    Solve ``(H + lam D) p = -g`` (``D = diag |H|``); take ``s + p``, then up to ``chord_steps``
    corrector steps ``c = -(H + lam D)^-1 g`` with the same factor while they lower the energy:
    they restore the edge lengths that a straight step across a curved valley stretches, and
    carry the step on along the valley, at the cost of a back-substitution each. Accept if the
    energy falls by at least a tenth of the quadratic model's prediction; adapt ``lam`` by the
    ratio. ``lam = 0`` near a minimum: quadratic convergence.

    ``early``: an early stage of the stretch homotopy (no saddle escape; its result only starts
    the next stage): a gradient below ``tol`` ends it without the Hessian, whose Cholesky would
    only word the message (a minimum or not) that the next stage's result replaces.
    """
    E, g = model.energy_grad(s)
    if model.contact is not None and not np.isfinite(E):
        return RelaxResult(s, False, "infeasible", "the start touches or passes through itself "
                           "(a contact gap is not positive)", 0, E, np.inf, tol_used=tol)
    w = _Walk(s, E, g, tol)
    # a mass-like metric: node weight its Voronoi length, edge its length (natural dof order)
    Wn = _Metric(np.column_stack([np.repeat(model.vlen[:, None], 3, 1),
                                  THETA_WEIGHT * model.lbar]).ravel())
    while w.it < max_iter:
        if not np.isfinite(w.E) or not np.all(np.isfinite(w.g)):
            return w.result(False, "diverged", "energy or gradient not finite", np.inf)
        modes = model.rigid(w.s)
        w.g = modes.project(w.g)
        gn = float(np.abs(w.g).max())
        if early and gn < tol:  # ends the stage whatever the Hessian (no escape there)
            return w.result(True, "converged", _converged_msg(gn, tol, tol, w.last_step), gn)
        ab, lay, W, pinned = _assembled(model, w.s, Wn)
        floor = FLOOR_FACTOR * np.finfo(float).eps * np.abs(ab[-1]).max()
        # below tol; or below the round-off floor once Newton's own steps have become too small
        # to matter (the gradient's round-off lies in the stiff stretching, which moves the
        # state by round-off only; stopping at the floor's first crossing instead leaves the
        # state as far from the equilibrium as the last step, 1e-5 L at 2000 nodes per edge)
        floor_ok = gn < floor and (w.last_step < STEP_TOL or w.at_floor >= FLOOR_ITERATIONS)
        if gn < tol or floor_ok:
            done = _stationary(model, w, gn, floor, pinned, escape_saddles)
            if done is not None:
                return done
            continue
        if time.perf_counter() > deadline:
            return w.result(False, "time_budget", "time budget spent", gn)
        if gn < floor:
            w.at_floor += 1
        w.it += 1
        step = _damped_step(model, w, ab, lay, W, pinned, modes, gn, chord_steps, floor)
        if isinstance(step, float):  # at the floor, a Newton step below STEP_TOL: stationary
            w.it -= 1
            w.at_floor -= gn < floor
            w.last_step = step
            done = _stationary(model, w, gn, floor, pinned, escape_saddles, minimum=True)
            if done is not None:
                return done
            continue
        if step is None:
            if gn < 10 * max(tol, floor):  # stationary to round-off: a minimum, or a saddle
                used = 10 * max(tol, floor)
                done = _stationary(model, w, gn, floor, pinned, escape_saddles, loosened=(
                    used, f"gradient {gn:.2e} at the round-off floor: no step lowers it "
                    f"further (tol {tol:.1e} loosened to {used:.1e})"))
                if done is not None:
                    return done
                continue
            return w.result(False, "stalled", f"no acceptable step (gradient {gn:.2e})", gn)
        s2, E2, g2, rho = step
        w.hist.append((w.E, gn, w.lam, rho))
        w.last_step = _step_size(model, w.s, s2)
        w.s, w.E, w.g = s2, E2, g2
        # good steps let the damping fall fast, so the last iterations are pure Newton
        lam = 0.0 if abs(rho - 1.0) < 0.1 else w.lam  # the quadratic model is right
        w.lam = 0.0 if lam < 1e-4 else (lam / 100 if rho > 0.75 else (lam / 4 if rho > 0.5
                                                                       else lam))
    gn = float(np.abs(model.rigid(w.s).project(w.g)).max())
    return w.result(False, "max_iter", f"{max_iter} iterations, gradient {gn:.2e}", gn)


def _stationary(model, w, gn, floor, pinned, escape_saddles, loosened=None, minimum=None):
    """At a point that meets the gradient test (or, ``loosened`` = (tolerance, message), one
    where no step lowers a gradient already at the round-off floor): the result if it is a
    minimum (or saddles are not escaped), else step off the saddle along its unstable mode
    (None: iterate on). ``minimum``: True when the pinned Hessian was just factored."""
    if minimum is None:
        try:  # a minimum? Cholesky with a shift that only lifts the rigid-body modes
            factor(pinned, 0.0, max_tries=1)
            minimum = True
        except LinAlgError:
            minimum = False
    if loosened is None:
        used = w.tol if gn < w.tol else floor
        msg = _converged_msg(gn, w.tol, used, w.last_step, floor)
    else:
        used, msg = loosened
    if minimum or not escape_saddles:
        return w.result(True, "converged", msg + ("" if minimum else " (not a minimum)"), gn,
                        used)
    lam_min, v = lowest_mode(model, w.s)
    if lam_min is None:
        return w.result(False, "escape_failed", f"a saddle (gradient {gn:.2e}) whose unstable "
                        f"mode could not be computed: {v}", gn, used)
    w.escapes += 1
    if lam_min >= 0 or w.escapes > 20:
        return w.result(True, "converged", msg, gn, used)
    w.s, w.E, w.g = _escape(model, w.s, w.E, v)
    w.lam = 0.0
    w.last_step, w.at_floor = np.inf, 0
    return None


def _damped_step(model, w, ab, lay, W, pinned, modes, gn, chord_steps, floor=0.0):
    """The accepted Newton step from ``w``, raising the shift ``w.lam`` until one lowers the
    energy by a fair share of the prediction: (state, E, g, rho), or None; or, with the
    gradient below the round-off ``floor``, the size of a pure Newton step (positive definite
    pinned Hessian) that moves no dof by more than STEP_TOL when neither it nor the
    ``FLOOR_TRIES`` shifted steps after it are confirmed by the energy or the gradient: the
    point is stationary to round-off (the floor test of :func:`_newton`, met by the Newton
    step computed instead of one accepted; raising the shift further only shortens the step:
    on square-I at 400 nodes per edge it went 40 times, to 1e38, for a gradient that stayed
    at 4.6e-7, and then the saddle test's eigensolver ran)."""
    s, E, g = w.s, w.E, w.g
    newton_size, tries_at_floor = None, 0
    for _ in range(40):
        c = cholesky(pinned) if w.lam == 0.0 else None  # a pure Newton step in the gauge
        pure = c is not None
        if c is None:
            c, w.lam, fails = factor(ab, max(w.lam, w.lam_pd), shift_floor=1e-12, metric=W,
                                     hint=w.lam_found)
            w.lam_pd = w.lam / 2 if fails else 0.0  # the shift needed is in (lam / 10, lam]
            w.lam_found = w.lam
        p = -_solve(lay, c, g)
        if w.lam > 0:  # the shift leaves the rigid part of the step arbitrary: remove it
            p = modes.project(p)
        newton_max = float(np.abs(p).max())  # the step's size before any contact cut
        p = _contact_capped(model, s, p)
        pred = g @ p + 0.5 * lay.quad(ab, p)
        noise = 100 * np.finfo(float).eps * max(abs(E), 1.0)
        # no chord after a step whose predicted decrease is below the energy's round-off and
        # below what a chord must gain to be taken (1e-12 |E|, absolute below |E| = 1: the
        # round-off's bound alone would skip chords a near-zero energy takes): a heuristic,
        # nothing bounds a chord's decrease by the step's predicted one
        skip = -pred < min(noise, 1e-12 * abs(E))
        s2, E2, g2 = _chords(model, s, p, lay, c, modes, 0 if skip else chord_steps)
        rho = (E2 - E) / pred if pred < 0 else -1.0
        if np.isfinite(E2) and rho > 0.1:
            return s2, E2, g2, rho
        if np.isfinite(E2) and -pred < noise and E2 - E < noise:
            # the step's energy change is below round-off: judge it by the gradient
            if np.abs(modes.project(g2)).max() < 0.5 * gn:
                return s2, E2, g2, 1.0
            if pure and gn < floor and newton_max < STEP_TOL:
                newton_size = newton_max
            if newton_size is not None:
                tries_at_floor += 1
                if tries_at_floor > FLOOR_TRIES:
                    return newton_size
        w.lam = 1e-6 if w.lam == 0.0 else w.lam * 10.0
    return None


def _chords(model, s, p, lay, c, modes, chord_steps):
    """The step ``p`` from ``s`` (retracted), then chord corrections with the same factor
    ``c`` while they lower the energy: (state, energy, gradient)."""
    s2, E2, g2 = model.retracted_energy_grad(s, p)
    for _k in range(chord_steps):
        cc = -_solve(lay, c, modes.project(g2))
        if model.contact is not None and _contact_capped(model, s2, cc) is not cc:
            break  # a chord step that would reach a contact: not taken
        s3, E3, g3 = model.retracted_energy_grad(s2, cc)
        if not (E3 < E2 - 1e-12 * abs(E2)):
            break
        s2, E2, g2 = s3, E3, g3
    return s2, E2, g2


FLOOR_FACTOR = 8       # the gradient's round-off floor: FLOOR_FACTOR eps max_i H_ii
STEP_TOL = 1e-10       # at the floor, stop once a Newton step moves no dof by more than this
FLOOR_ITERATIONS = 8   # ... or after this many iterations at the floor
FLOOR_TRIES = 4        # shifted steps tried after such a Newton step the energy cannot confirm


def _assembled(model, s, Wn):
    """The banded Hessian at ``s`` and its layout (the model's folded order, or with active
    contact pairs their :class:`der.model.assembly.BandLayout`), the metric ``Wn`` (natural dof
    order) in that layout, and a copy with the gauge pinned
    (:func:`der.model.assembly.pin_gauge`)."""
    _, _, hv, hs = model.local_hessians(s)
    ab, lay = model.hessian(s, hv, hs)
    pinned = np.array(ab, order="F")
    pin_gauge(lay, s.t[0], pinned)
    return ab, lay, Wn.band(lay), pinned


class _Metric:
    """The diagonal metric of :func:`_newton` (natural dof order) and its banded order in the
    last layout asked for (the same layout every iteration without contact)."""

    def __init__(self, natural):
        self.natural = natural
        self._lay = self._band = None

    def band(self, lay):
        if lay is not self._lay:
            self._lay, self._band = lay, lay.to_band(self.natural)
        return self._band


CONTACT_STEP_SHARE = 0.9  # a step reaching a contact is cut to this share of the way there


def _contact_capped(model, s, p):
    """The step ``p`` (dofs) cut so that along ``s.x + t dx``, ``t <= 1``, no contact gap
    closes (additive CCD on the positions, :meth:`ContactModel.max_step`): ``p`` itself when
    no contact is in reach (or without contact), else ``CONTACT_STEP_SHARE`` of the bound."""
    if model.contact is None:
        return p
    t = model.contact.max_step(s.x, p.reshape(-1, 4)[:, :3])
    return p if t >= 1.0 else p * (CONTACT_STEP_SHARE * t)


def _step_size(model, a, b):
    """Largest dof change from state ``a`` to ``b``: node positions over L and twist angles."""
    return float(max(np.abs(b.x - a.x).max(), np.abs(b.theta - a.theta).max()))


def _converged_msg(gn, tol, used, last_step, floor=0.0):
    if used <= tol:
        return f"gradient {gn:.2e} < tol {tol:.1e}" + (
            f" (below the round-off floor {floor:.1e}: the gradient is round-off)"
            if floor > tol else "")
    return (f"gradient {gn:.2e} < {used:.1e}: relax.tol {tol:.1e} loosened to the round-off floor "
            f"({FLOOR_FACTOR} eps max H_ii), last Newton step {last_step:.1e}")


def _escape(model, s, E, v):
    """Leave a saddle along the unstable eigenvector v (either sign), by backtracking."""
    v = v / np.abs(v.reshape(-1, 4)[:, :3]).max()
    best = None
    for amp in (1e-2, 3e-3, 1e-3, 3e-4, 1e-4):
        for sign in (1.0, -1.0):
            trial = s.moved(sign * amp * v)
            Et = model.energy(trial)
            if Et < E and (best is None or Et < best[1]):
                best = (trial, Et)
        if best is not None:
            break
    if best is None:
        best = (s.moved(1e-3 * v), None)
    trial = best[0]
    Et, g = model.energy_grad(trial)
    if not np.isfinite(Et):  # the fallback move reached a contact: stay
        trial = s
        Et, g = model.energy_grad(s)
    return trial, Et, g
