"""The pseudo-arclength tracer: predictor, corrector, tangents, path points, the stepping loop.

Unknowns ``y = (q, lam)``. An equilibrium satisfies ``g(q; lam) + C^T mu = 0`` together with the
linear constraints ``C q = c(lam)`` (der.solvers.continuation.constraints). The corrector is
Newton's method on the bordered system (one banded LU per iteration, der.solvers.continuation.
bordered)

    [ H    C^T  g_lam ] [dq ]     [ -g            ]
    [ C    0   -c_lam ] [dmu]  =  [ c(lam) - C q  ]
    [ w tq^T 0  t_lam ] [dlam]    [ -arclength    ]

with ``w = 1 / N`` (the arclength counts the root-mean-square dof change and the parameter
alike). The predictor is the tangent, which solves the same matrix with right-hand side
``(0, 0, 1)``, plus the path's curvature from the last two tangents. The step adapts to the
corrector's iteration count (:class:`StepControl`); a step that fails is halved down to
``ds_min``, below which the path stops with a clear status and keeps what it computed.

Every evaluation takes the parameter value as an argument: the model at ``lam`` is
``problem.model_at(lam)``, a value of its own, and the stability function is called with it.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from der.solvers.continuation import branching, events, kinks
from der.solvers.continuation.bordered import BorderedSolver
from der.solvers.continuation.constraints import Gauge
from der.solvers.continuation.records import PathPoint, PathResult, StepControl


@dataclass
class _Walk:
    """The state of one run of the stepping loop."""

    pts: list
    stop: float
    sgn: float          # the direction of travel in lam
    lo: float           # the start side of the range (a path that turns back past it has left)
    ds: float
    tq: np.ndarray
    tl: float
    branch: int
    base: PathPoint | None = None   # the point the next step leaves from, if not pts[-1]
    curv: tuple | None = None       # d(tangent)/ds of the last step: the predictor's 2nd order
    kinked: bool = False            # the last step was accepted across a kink (kinks.py)
    status: str = "completed"
    message: str = ""


class Continuation:
    """Pseudo-arclength continuation driver for a :class:`Problem`. ``stability``: a callable
    ``(model, state, lam) -> StabilityResult`` or None; one with a true ``takes_local_hessians``
    attribute (der.solvers.paths._stability_fn) is also given the keyword ``local_hessians``
    (hv, hs) when the last factorisation was made at the point."""

    def __init__(self, problem, tol=1e-7, max_newton=12, stability=None):
        self.p = problem
        self.tol = tol
        self.factorizations = 0
        self.max_newton = max_newton
        self.stability_fn = stability
        self.w = 1.0 / problem.ring.n_nodes
        self.newton_total = 0
        self.gauge = None  # fixed at the start of the first run of a free ring
        self._bs_key = None
        self._glam = None
        self._last_factored = None  # (state, lam, _factored's result)

    # ------------------------------------------------------------------ building blocks
    def constraints(self, state, lam):
        return self.p.constraints(state, lam, self.gauge)

    def _factored(self, state, lam):
        """Energy, gradient, local Hessians and the factored bordered matrix at (state, lam):
        (E, g, hv, hs, BorderedSolver, factorisation succeeded)."""
        last = self._last_factored
        if last is not None and last[0] is state and last[1] == lam:
            return last[2]  # the corrector's last iterate: the tangent and det K reuse its LU
        model = self.p.model_at(lam)
        E, g, hv, hs = model.local_hessians(state)
        rows = self.constraints(state, lam)
        key = BorderedSolver.key(rows)
        if self._bs_key != key:
            self._bs = BorderedSolver(model, rows)
            self._bs_key = key
        bs = self._bs
        bs.rows = rows
        out = (E, g, hv, hs, bs, bs.factor(hv, hs, model.contact_blocks(state)))
        self.factorizations += 1
        # one entry: the next factorisation overwrites the shared solver's LU
        self._last_factored = (state, lam, out)
        return out

    def _system(self, state, lam, glam=None):
        """Everything one Newton iteration needs. ``glam`` (dg/dlam) may be passed in: within
        one corrector it changes little, and an approximate bordering column costs the Newton
        iteration its quadratic rate only in the parameter direction."""
        E, g, hv, hs, bs, ok = self._factored(state, lam)
        rows = bs.rows
        if glam is None:
            glam = self.p.dg_dlam(state, lam)
        self._glam = glam
        crhs = np.array([r.rhs for r in rows])
        clam = np.array([r.clam for r in rows])
        b = np.concatenate([glam, -clam])
        # round-off floor of the residual: the stiffest local entries (stretching of short edges)
        floor = 32 * np.finfo(float).eps * max(np.abs(hv).max(), np.abs(hs).max())
        return E, g, bs, ok, b, crhs, floor

    def tangent(self, state, lam, prev):
        """Unit tangent (tq, tlam), oriented along ``prev`` = (tq, tlam)."""
        _, _, bs, ok, b, _, _ = self._system(state, lam)
        return self.unit_tangent(bs, b, prev)

    def unit_tangent(self, bs, b, prev):
        """The unit tangent of the bordered system factored in ``bs`` whose parameter column is
        ``b`` (dg/dlam and the rows' dc/dlam), oriented along ``prev`` = (tq, tlam)."""
        tq, tlam = prev
        nd = bs.nd
        c = np.concatenate([self.w * tq, np.zeros(bs.nc)])
        z, dl = bs.solve(b, c, tlam, np.zeros(nd + bs.nc), 1.0)
        dq = z[:nd]
        nrm = math.sqrt(self.w * dq @ dq + dl * dl)
        dq, dl = dq / nrm, dl / nrm
        if self.w * dq @ tq + dl * tlam < 0:
            dq, dl = -dq, -dl
        return dq, dl

    def _converged(self, g, C, mu, crhs, r_arc, last_step, floor):
        """The corrector's test (see :meth:`correct`)."""
        res = np.abs(g + C.T @ mu).max()
        held = np.abs(crhs).max() < 1e-10 and abs(r_arc) < 1e-10
        tol = max(self.tol, floor)
        return held and ((res < tol and last_step < 1e-5)
                         # a step at round-off level: the iterate cannot improve further
                         or (last_step < 1e-8 and res < 100 * tol))

    def correct(self, state, lam, tq, tlam, anchor=None, fixed_lam=None,
                twist_turns_edges=True):
        """Newton on the bordered system from (state, lam). With ``fixed_lam`` the arclength
        row is replaced by ``lam = fixed_lam``. ``anchor`` = (q0, lam0) of the arclength
        equation (the predictor's base point plus ds). Returns (state, lam, iters) or None.

        Converged when the equilibrium residual ``|g + C^T mu|`` (``mu`` the constraint forces
        of the last solve) is below ``tol`` (or the round-off floor), the constraints hold to
        1e-10 and the last Newton step was below 1e-5 (Newton converges quadratically, so the
        state is then about 1e-10 from the solution), or when the last step was below 1e-8 (at
        round-off level) with the residual within 100 times that bound. Steps move edges by
        rotation (:meth:`RodState.retracted`), cut short of any contact. The factorisation made
        at the converged state stays cached for the tangent and ``det K`` there.
        ``twist_turns_edges``: the retraction's (:meth:`RodState.retracted`)."""
        mu, glam, C, last_step = None, None, None, np.inf
        for it in range(1, self.max_newton + 1):
            E, g, bs, ok, b, crhs, floor = self._system(state, lam, glam)
            glam = self._glam
            nd = bs.nd
            if fixed_lam is not None:
                c, dd, r_arc = np.zeros(nd + bs.nc), 1.0, fixed_lam - lam
            else:
                q0, l0 = anchor
                c = np.concatenate([self.w * tq, np.zeros(bs.nc)])
                dd = tlam
                r_arc = -(self.w * tq @ (state.q - q0) + tlam * (lam - l0))
            if mu is not None and it > 1:
                if C is None:
                    C = self.p.dense_rows(bs.rows)  # the rows' coefficients do not change
                if self._converged(g, C, mu, crhs, r_arc, last_step, floor):
                    return state, lam, it - 1
            z, dl = bs.solve(b, c, dd, np.concatenate([-g, crhs]), r_arc)
            if not (np.all(np.isfinite(z)) and np.isfinite(dl)):
                return None
            dq, mu = z[:nd], z[nd:]
            contact = self.p.model_at(lam).contact
            if contact is not None:  # a step that would reach a contact is cut short of it
                t = contact.max_step(state.x, dq.reshape(-1, 4)[:, :3])
                if t <= 0.0:
                    return None
                if t < 1.0:
                    dq, dl = 0.9 * t * dq, 0.9 * t * dl
            state = state.retracted(dq, twist_turns_edges)
            lam = lam + dl
            self.newton_total += 1
            last_step = max(np.abs(dq).max(), abs(dl))
            if last_step > 0.5:
                return None
        return None

    def det_sign(self, state, lam):
        """Sign of ``det K`` (Hessian bordered by the local constraint rows) from its banded LU.
        It is ``(-1)^(n_constraints + index)``: the parity of the index without an eigenvalue
        tolerance, exact wherever the LU is (a fold changes it, a turning branch point does
        not)."""
        return self._factored(state, lam)[4].det_sign()

    def stability(self, state, lam):
        """The stability function at (state, lam), with the model at ``lam`` (and the local
        Hessians of the last factorisation, when it was made at this point and the function
        takes them)."""
        model = self.p.model_at(lam)
        last = self._last_factored
        if (getattr(self.stability_fn, "takes_local_hessians", False) and last is not None
                and last[0] is state and last[1] == lam):
            return self.stability_fn(model, state, lam, local_hessians=last[2][2:4])
        return self.stability_fn(model, state, lam)

    def point(self, state, lam, tq, tlam, it=0, branch=0, stability=True):
        """The path point at (state, lam), with its stability (unless ``stability`` is off or
        the continuation has none) and, under loads, the reaction moments."""
        p = self.p
        pt = PathPoint(lam=lam, energy=p.energy(state, lam), state=state, t_lam=tlam,
                       tangent=tq, newton=it, branch=branch)
        if stability and self.stability_fn is not None:
            self.add_stability(pt)
        if p.loads is not None:
            pt.moment, pt.moment_twist = self.moments(state, lam)
        return pt

    def add_stability(self, pt):
        """Put the stability at ``pt`` and the sign of det K into it."""
        pt.set_stability(self.stability(pt.state, pt.lam))
        pt.det_sign = self.det_sign(pt.state, pt.lam)

    def moments(self, state, lam):
        """Reaction moment per load (M L / G J): the generalised force on the loaded edges' twist
        (the multiplier of the Theta rows), and the jump of the internal twisting moment."""
        model = self.p.model_at(lam)
        last = self._last_factored  # the corrector's converged state: its gradient is there
        if last is not None and last[0] is state and last[1] == lam:
            g = last[2][1]
        else:
            g = model.energy_grad(state)[1]
        edges = self.p.loads.edges
        n = model.n
        # theta_j = theta0_j - Theta, so each load's moment dU/dTheta is -dU/dtheta_j
        react = -np.mean([g[4 * j + 3] for j in edges])
        v = np.array([[(j + 1) % n, j] for j in edges]).ravel()
        twist = model.moments(state, v)[:, 2].reshape(-1, 2)
        return float(react), float(np.mean(twist[:, 0] - twist[:, 1]))

    # ------------------------------------------------------------------ the path
    def run(self, state, lam0, stop, steps=StepControl(), *, max_points=2000, direction=1.0,
            progress=None, branch=0, first_tangent=None, detect=True, time_budget_s=900.0,
            home=None, switch_at_turns=False, range_start=None):
        """Trace the path from the equilibrium (state, lam0) towards ``stop``.

        The path leaves ``lam0`` towards ``stop`` (``direction``, if given, only breaks the tie
        of ``stop == lam0``) and ends where it lands on ``stop`` (status ``completed``) or
        where, having turned back at a fold, it leaves the range through its start side
        ``range_start`` (default ``lam0``; status ``left_range``, ending on the start value).
        ``first_tangent``: the tangent to leave along (default: solved for, oriented by
        ``direction``); ``branch``: the number its points carry; ``home``: the branch point a
        followed branch starts from (a return to it ends the branch, ``returned``);
        ``detect``: locate folds and branch points.

        ``switch_at_turns``: at a turning branch point leave along the other branch through it
        (:func:`der.solvers.continuation.branching.other_tangent`), on its half of lower index,
        instead of going straight on into the followed branch's own mirror image. This is what
        an imperfection that unfolds the pitchfork does (the paper's path 2 on the perfect
        square: the unstable middle part meets the stable lower part at such a point);
        :func:`switch_branch` sets it."""
        from der.linalg import single_thread

        with single_thread():
            t_start = time.perf_counter()
            walk = self._start(state, lam0, stop, steps, direction, first_tangent, branch,
                               range_start)
            while self._step(walk, steps, max_points, t_start, time_budget_s, home, detect,
                             switch_at_turns, progress):
                pass
            return PathResult(walk.pts, walk.status, walk.message,
                              time.perf_counter() - t_start, self.newton_total, self.p.param,
                              self.factorizations)

    def _start(self, state, lam0, stop, steps, direction, first_tangent, branch, range_start):
        if self.p.loads is None and self.gauge is None:
            self.gauge = Gauge.of(state)
        if stop != lam0:
            direction = 1.0 if stop > lam0 else -1.0
        if first_tangent is None:
            tq, tl = self.tangent(state, lam0, (np.zeros(self.p.nd), direction))
        else:
            tq, tl = first_tangent
        pts = [self.point(state, lam0, tq, tl, branch=branch)]
        lo = lam0 if range_start is None else range_start
        lo = min(lo, stop) if direction > 0 else max(lo, stop)
        return _Walk(pts=pts, stop=stop, sgn=direction, lo=lo, ds=steps.ds, tq=tq, tl=tl,
                     branch=branch, message=f"reached {self.p.param} = {stop}")

    def _step(self, walk, steps, max_points, t_start, time_budget_s, home, detect,
              switch_at_turns, progress):
        """One accepted step of the walk (with its events); False when the walk ends."""
        if len(walk.pts) >= max_points:
            walk.status, walk.message = "max_points", f"{max_points} points"
            return False
        if time.perf_counter() - t_start > time_budget_s:
            walk.status, walk.message = "time_budget", f"time budget {time_budget_s} s spent"
            return False
        leaving = walk.base is not None
        if leaving:
            walk.curv = None  # no curvature known when leaving a turning branch point
        prev, walk.base = (walk.base if leaving else walk.pts[-1]), None
        ds0 = walk.ds
        found = self._predict_correct(walk, prev, steps, leaving)
        if found is None and not leaving and switch_at_turns and detect \
                and self._leave_double_point(walk, prev, ds0, progress):
            return True
        if found is None and not leaving:
            found = self._jump(walk, prev, steps)
        if found is None:
            walk.status = "step_too_small"
            walk.message = (f"corrector failed at {self.p.param} = {prev.lam:.6g} with ds < "
                            f"{steps.ds_min:g}")
            return False
        res, nt, landed = found
        if self._ended(walk, res, nt, landed):
            return False
        pt = self.point(res[0], res[1], nt[0], nt[1], res[2], walk.branch)
        if home is not None and branching.returned(self, home, pt, walk.pts, walk.ds):
            walk.pts.append(pt)
            walk.status, walk.message = "returned", (
                f"the branch came back to where it started ({self.p.param} = {pt.lam:.6g}): "
                "a closed loop")
            return False
        ev = []
        if detect:
            ev = events.between(self, prev, pt, walk.tq, walk.tl, walk.ds)
            walk.pts.extend(ev)
            if switch_at_turns and self._leave_turning_point(walk, ev, nt, progress):
                return True
        walk.pts.append(pt)
        # the predictor's second-order term, unless the step was split by its events or
        # crossed a kink (where the tangent's jump is not the path's curvature)
        walk.curv = None if ev or walk.kinked else ((nt[0] - walk.tq) / walk.ds,
                                                    (nt[1] - walk.tl) / walk.ds)
        walk.tq, walk.tl = nt
        walk.ds = steps.next_ds(walk.ds, res[2])
        if progress is not None:
            progress(pt)
        return True

    def _leave_double_point(self, walk, prev, ds, progress):
        """After the step failed down to ``ds_min`` from ``prev``: if ``prev`` is itself a
        double branch point (two eigenvalues at zero together, :func:`events.null_dim`), the
        step ran into it head on, before any step could pass its turn of ``t_lam`` (which
        round-off decides: pentagon-I's branch reached 0.2398154 with eigenvalues -1.2e-7 and
        -1.5e-11 and no turn seen): mark it a turning branch point and leave it as one, with
        the step ``ds`` that was tried first (not the failed ones' ``ds_min``)."""
        import dataclasses

        if prev.eigs is None or events.null_dim(prev.eigs) < 2 or prev.turning:
            return False
        turn = dataclasses.replace(prev, event="branch", turning=True)
        walk.ds = ds
        i = len(walk.pts) - 1  # prev, the walk's last point (the leaving may append a start)
        if not self._leave_turning_point(walk, [turn], (walk.tq, walk.tl), progress):
            return False
        walk.pts[i] = turn
        return True

    def _leave_turning_point(self, walk, ev, nt, progress):
        """After a turning branch point among the step's events ``ev``: set the walk to leave it
        along the other branch through it; False when there is none to leave along."""
        turn = next((e for e in ev if e.turning), None)
        got = branching.leave_turn(self, turn, nt[1], walk.ds) if turn is not None else None
        if got is None:
            return False
        t2, start = got
        if start is not None:
            # entered at an equilibrium of the other branch beside the branch point: go on from
            # there along its own tangent
            walk.pts.append(start)
            walk.tq, walk.tl, walk.curv = start.tangent, start.t_lam, None
            if progress is not None:
                progress(turn)
                progress(start)
            return True
        # the next step leaves the branch point along the other branch; the events of that step
        # are measured from a copy carrying its tangent (the branch point's own index is
        # marginal, one eigenvalue being zero there)
        import dataclasses

        walk.base = dataclasses.replace(turn, tangent=t2[0], t_lam=t2[1], index=None,
                                        det_sign=None, eigs=None, event="")
        walk.tq, walk.tl = t2
        if progress is not None:
            progress(turn)
        return True

    def _predict_correct(self, walk, prev, steps, leaving):
        """Predictor and corrector from ``prev``, halving the step until one is accepted (or
        ds < ds_min: None). Returns (res, new tangent, the landing on an end of the range or
        None)."""
        min_cos = steps.min_cos_leaving if leaving else steps.min_cos
        max_drift = steps.max_drift_leaving if leaving else steps.max_drift
        tq, tl = walk.tq, walk.tl
        walk.kinked = False
        while walk.ds >= steps.ds_min:
            ds = walk.ds
            walk.kinked = False
            qp, lp = prev.state.q, prev.lam + ds * tl
            if walk.curv is None:
                pred, lc = prev.state.retracted(ds * tq), lp
            else:
                # second order: the path's curvature from the last two tangents, a Taylor step
                # in the dofs (the retraction's own second-order term would add to it)
                pred = prev.state.moved(ds * tq + (0.5 * ds * ds) * walk.curv[0])
                lc = lp + 0.5 * ds * ds * walk.curv[1]
            res = self.correct(pred, lc, tq, tl, anchor=(qp + ds * tq, lp))
            if res is not None:
                dq = res[0].q - pred.q
                drift = math.sqrt(self.w * dq @ dq + (res[1] - lc) ** 2)
                nt = self.tangent(res[0], res[1], (tq, tl))
                # orient the new tangent by the secant from the last point, and refuse a step
                # whose secant turns back against the previous tangent
                sq, sl = res[0].q - qp, res[1] - prev.lam
                if self.w * nt[0] @ sq + nt[1] * sl < 0:
                    nt = (-nt[0], -nt[1])
                forward = self.w * tq @ sq + tl * sl > 0
                cosang = self.w * nt[0] @ tq + nt[1] * tl
                ok = forward and cosang > min_cos and drift < max_drift * ds
                if (forward and cosang <= min_cos and not leaving and drift < ds
                        and ds <= kinks.MAX_DS):
                    # refused by the tangent test: across a kink of the contact barrier, whose
                    # tangent jumps (kinks.py), it is taken
                    ok = walk.kinked = kinks.crossed(self, prev, res[0], res[1], (tq, tl), nt,
                                                     min_cos)
                if ok:
                    end = self._end_passed(walk, res[1])
                    if end is None:
                        return res, nt, None
                    # passed an end of the range: land on it exactly (or retry shorter)
                    landed = self.correct(res[0], res[1], *nt, fixed_lam=end)
                    if landed is not None:
                        return res, nt, landed
            walk.ds = 0.5 * ds
        return None

    def _jump(self, walk, prev, steps):
        """After the step failed down to ``ds_min``: first-order steps of growing length (from
        ``ds / 100`` to ``ds``), each with the usual checks. The corrector fails beside a
        singular point the path runs into, e.g. a branch point reached along a branch that
        bifurcates there (``t_lam`` -> 0 with one eigenvalue ~ ``t_lam^2``) that is not taken
        as a turning or double branch point (a path without stability, or without
        ``switch_at_turns``), where halving the step only brings the next point nearer to it;
        a step that lands beyond it converges. (No shipped scene's path from 0 to 2 at its own
        mesh needs it.) Returns what :meth:`_predict_correct` does, or None."""
        import dataclasses

        for f in (0.01, 0.03, 0.1, 0.3, 1.0):
            ds = f * steps.ds
            walk.ds, walk.curv = ds, None
            found = self._predict_correct(walk, prev, dataclasses.replace(steps, ds_min=ds),
                                          False)
            if found is not None:
                return found
        return None

    def _end_passed(self, walk, lam):
        if (lam - walk.stop) * walk.sgn >= 0:
            return walk.stop
        if (lam - walk.lo) * walk.sgn < 0:
            return walk.lo
        return None

    def _ended(self, walk, res, nt, landed):
        """Has the accepted step passed an end of the range? Then the landing on it is the
        walk's last point."""
        end = self._end_passed(walk, res[1])
        if end is None:
            return False
        walk.pts.append(self.point(landed[0], end, *nt, landed[2], walk.branch))
        walk.pts[-1].event = "end"
        if (res[1] - walk.stop) * walk.sgn < 0:  # out through the start side, not at the stop
            folds = [f"{q.lam:.6g}" for q in walk.pts if q.event == "fold"]
            param = self.p.param
            walk.status = "left_range"
            walk.message = (f"the path turned back (fold at {param} = {', '.join(folds) or '?'}) "
                            f"and left the range through its start {param} = {walk.lo:.6g} "
                            f"without reaching {walk.stop}")
        return True
