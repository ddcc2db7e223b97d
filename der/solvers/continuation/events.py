"""Events between two path points: folds and branch points, located by regula falsi.

- ``t_lam`` changes sign and so does ``det K`` (``(-1)^index``, exact from the LU where the
  eigenvalue count needs a tolerance): a **fold**;
- ``t_lam`` changes sign and ``det K`` does not: a **turning branch point** (the followed
  branch passes through a pitchfork of a more symmetric branch, its tangent there being the
  null eigenvector and ``t_lam = 0``; going straight on it traces its own mirror image, which
  looks like a retrace in (lam, U)); labelled "branch", ``turning=True``;
- ``t_lam`` changes sign where two (or more) eigenvalues are at zero together
  (:func:`null_dim`), whatever ``det K`` does: a **double branch point**, the followed branch
  arriving at a branch point of a more symmetric path where a degenerate pair of eigenvalues
  (a symmetric ring's) goes through zero, e.g. pentagon-I's branch at 0.2398; labelled
  "branch", ``turning=True`` too (not a fold: there the kernel is one-dimensional);
- ``t_lam`` keeps its sign and the index changes: one **branch** point (a symmetry-breaking
  pitchfork) per eigenvalue that crosses zero, each located on its own monitor. An eigenvalue
  that jumps over zero instead (:func:`_jumped`: the bracket narrowed to a few ``xtol`` with the
  monitor still far from zero on both sides; the contact barrier's Hessian jumps where a pair
  changes piece, der.solvers.continuation.kinks, and a corrector may land on a nearby
  equilibrium of another curve) crosses nothing there: no event.

Events are refined in arclength and inserted into the path.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

NULL_GAP = 1e3   # the gap in magnitude that sets eigenvalues at zero apart from the rest
JUMP = 0.1       # a monitor still this share of its step's change from zero at a narrow
JUMP_WIDTH = 4   # bracket (this many xtol) jumped over zero (_jumped)


def null_dim(eigs):
    """How many of the lowest eigenvalues ``eigs`` are at zero together: the size of the
    cluster nearest zero, set apart from the next eigenvalue by the largest ratio of
    consecutive magnitudes when that ratio is at least :data:`NULL_GAP`; else (and without
    eigenvalues) 1. pentagon-I's branch at 0.2398 (50 nodes per edge): ``[-7.5e-7, -1.7e-10,
    0.0801, 0.0803]``, two; a simple branch point has one."""
    if eigs is None or len(eigs) < 2:
        return 1
    a = np.sort(np.abs(np.asarray(eigs, float)))
    ratio = a[1:] / np.maximum(a[:-1], np.finfo(float).tiny)
    k = int(np.argmax(ratio))
    return k + 1 if ratio[k] >= NULL_GAP else 1


def between(cont, a, b, tq, tl, ds, depth=0, b_on_plane=True):
    """The events between the path points ``a`` and ``b`` (``b`` at arclength ``ds`` from
    ``a`` along (tq, tl)), refined and in path order. ``b_on_plane``: ``b`` solves the
    arclength equation of (a, tq, tl, ds) itself, so the refinement starts from it instead of
    solving for it again. An index jump of two records two events (the ``k``-th lowest
    eigenvalue is the monitor of the ``k``-th, ``k`` from ``min(ia, ib)`` to ``max(ia, ib) -
    1``), also when two eigenvalues cross together. A step that holds a fold and further
    crossings is split in two (up to three times) so that each is located."""
    fold = a.t_lam * b.t_lam < 0
    known = a.index is not None and b.index is not None
    cross = abs(a.index - b.index) if known else 0
    if a.det_sign is not None and b.det_sign is not None:
        parity = a.det_sign != b.det_sign
    else:
        parity = True  # no determinant (no stability): every turn is taken for a fold
    if fold and cross >= 2 and depth < 3:
        m = sub(cont, a, tq, tl, 0.5 * ds)
        if m is not None:
            dq = b.state.q - m.state.q
            ds2 = math.sqrt(cont.w * dq @ dq + (b.lam - m.lam) ** 2)
            return (between(cont, a, m, tq, tl, 0.5 * ds, depth + 1)
                    + between(cont, m, b, m.tangent, m.t_lam, ds2, depth + 1, b_on_plane=False))
    far = b if b_on_plane else None
    out = []
    if fold:
        r = refine(cont, a, tq, tl, ds, lambda pt: pt.t_lam, "fold", b=far)
        if r is not None:
            if not parity or null_dim(r[1].eigs) >= 2:
                # the index parity is unchanged (an index that differs by one here is one
                # eigenvalue within the tolerance of zero, at the branch point itself), or two
                # eigenvalues are at zero together (a double branch point: one of them may
                # change sign, the other not)
                r[1].event, r[1].turning = "branch", True
            out.append(r)
    elif known and cross:
        lo = min(a.index, b.index)
        for k in range(lo, lo + cross):
            def eig_k(pt, k=k):
                e = pt.eigs
                return float(e[k]) if e is not None and len(e) > k else None
            r = refine(cont, a, tq, tl, ds, eig_k, "branch", b=far)
            if r is not None:
                out.append(r)
    out.sort(key=lambda r: r[0])
    return [r[1] for r in out]


def _on_plane(cont, a, tq, tl, sig, stability=True, twist_turns_edges=True):
    """The corrected point at arclength ``sig`` from ``a`` along (tq, tl), or None.
    ``twist_turns_edges``: the retraction of the predictor and the corrector
    (:meth:`der.model.rod.RodState.retracted`)."""
    pred = a.state.retracted(sig * tq, twist_turns_edges)
    res = cont.correct(pred, a.lam + sig * tl, tq, tl,
                       anchor=(a.state.q + sig * tq, a.lam + sig * tl),
                       twist_turns_edges=twist_turns_edges)
    if res is None:
        return None
    ntq, ntl = cont.tangent(res[0], res[1], (tq, tl))
    return cont.point(res[0], res[1], ntq, ntl, res[2], a.branch, stability=stability)


def sub(cont, a, tq, tl, sig):
    """The path point at arclength ``sig`` from ``a`` along (tq, tl), with its stability."""
    return _on_plane(cont, a, tq, tl, sig)


def refine(cont, a, tq, tl, ds, f, kind, iters=12, xtol=1e-5, b=None):
    """Locate a zero of the monitor ``f`` between point ``a`` (arclength 0) and ``ds`` along
    the tangent (tq, tl): ``t_lam`` for a fold, an eigenvalue for a branch point. Regula
    falsi with the Illinois modification, each trial point a corrector solve; stability is
    computed only where the monitor needs it and at the refined point. Stops when the
    bracket is narrower than ``xtol`` (arclength) or a trial's monitor value, over the
    bracket's secant slope, puts it within ``xtol`` of the zero (the monitor is known only
    to the corrector's accuracy, ~1e-7, and iterating on below that buys nothing). ``b``: the
    path point at ``ds`` when it is on this arclength plane. Returns (arclength, point) or
    None."""
    def at(sig):
        stab = kind != "fold"
        pt = _on_plane(cont, a, tq, tl, sig, stability=stab)
        if pt is None:  # beside a nearly double crossing: without the twist's cross term
            pt = _on_plane(cont, a, tq, tl, sig, stability=stab, twist_turns_edges=False)
        return (None, None) if pt is None else (pt, f(pt))

    flo = f(a)
    # the far end: the path point ``b`` (a copy, so that the event never relabels the path
    # point itself)
    ptb, fhi = at(ds) if b is None else (dataclasses.replace(b), f(b))
    if ptb is None or flo is None or fhi is None or flo * fhi > 0:
        return None
    best_sig, best, unrefined, bracket, jumped = _regula_falsi(at, flo, fhi, ds, ptb, iters,
                                                               xtol)
    if jumped and kind == "branch":
        return None  # the eigenvalue jumped over zero: no eigenvalue crossing to refine
    if kind == "fold" and cont.stability_fn is not None:
        cont.add_stability(best)
    best.event, best.unrefined = kind, unrefined
    if bracket is not None:
        _put_estimate(best, a, bracket)
    return best_sig, best


def _put_estimate(best, a, bracket):
    """For an event whose refinement ended with its correctors failing round the zero: the
    parameter and energy there by the secant between the bracket's last two solved points
    (``a`` for its start), and the parameter interval between them
    (:attr:`PathPoint.event_bracket`). Near a branch point the bordered matrix is singular
    and the corrector fails within ~1e-4 (arclength) of it, so the iteration can end with a
    bracket that wide; its ends are equilibria, and the zero between them is located by the
    secant to second order in the bracket's width (the nearer end, the event's point, is off
    by up to the width)."""
    (_, plo, flo), (_, phi, fhi) = bracket
    plo = a if plo is None else plo
    w = flo / (flo - fhi) if flo != fhi else 0.5
    w = min(max(w, 0.0), 1.0)
    best.event_lam = float(plo.lam + w * (phi.lam - plo.lam))
    best.event_energy = float(plo.energy + w * (phi.energy - plo.energy))
    best.event_bracket = (float(min(plo.lam, phi.lam)), float(max(plo.lam, phi.lam)))


def _regula_falsi(at, flo, fhi, hi, ptb, iters, xtol):
    """The Illinois iteration on [0, hi] from the monitor's values ``flo``, ``fhi`` at its ends
    (``ptb`` the point at ``hi``). Returns (arclength, point) of the bracket's end nearer the
    zero (never the start itself, which is on the path), whether the iteration ended because
    its correctors failed with no trial solved (the event is then the far end, located only to
    the step), when it ended because its correctors failed after some trial solved the
    bracket's ends ((arclength, point or None for the start, monitor value), the lower end
    first), else None, and whether the monitor jumped over zero (:func:`_jumped`)."""
    lo, f0, hi0 = 0.0, (flo, fhi), hi
    ends = {"hi": (hi, ptb, abs(fhi)), "lo": None}
    raw = {"lo": flo, "hi": fhi}  # the monitor's values at the bracket's ends
    side, failed, solved = 0, 0, False
    for _ in range(iters):
        mid = (lo * fhi - hi * flo) / (fhi - flo)
        if not (lo < mid < hi):
            mid = 0.5 * (lo + hi)
        if failed:
            # the corrector failed at the last trial: at a branch point the bordered matrix is
            # singular and regula falsi lands on it; try beside it
            mid = mid + (0.02 if failed % 2 else -0.02) * (hi - lo)
        pt, fm = at(mid)
        if pt is None or fm is None:
            failed += 1
            if failed > 2:
                break
            continue
        solved = True
        failed = 0
        if fm * flo > 0:
            lo, flo = mid, fm
            ends["lo"], raw["lo"] = (mid, pt, abs(fm)), fm
            if side == -1:
                fhi *= 0.5
            side = -1
        else:
            hi, fhi = mid, fm
            ends["hi"], raw["hi"] = (mid, pt, abs(fm)), fm
            if side == 1:
                flo *= 0.5
            side = 1
        slope = abs(raw["hi"] - raw["lo"]) / (hi - lo)
        if hi - lo < xtol or abs(fm) <= xtol * slope:
            break
    best_sig, best, _ = min((e for e in ends.values() if e is not None), key=lambda e: e[2])
    cut = failed > 2 and solved and hi - lo >= xtol  # ended by failures, not by its tests
    bracket = ((lo, None if ends["lo"] is None else ends["lo"][1], raw["lo"]),
               (hi, ends["hi"][1], raw["hi"])) if cut else None
    return (best_sig, best, failed > 2 and not solved, bracket,
            _jumped(raw, lo, hi, f0, hi0, xtol))


def _jumped(raw, lo, hi, f0, hi0, xtol):
    """Did the monitor jump over zero instead of passing through it? The bracket was narrowed
    to within ``JUMP_WIDTH`` xtol (and to at most 1/16 of the step ``hi0``) while the monitor at
    both its ends stayed more than ``JUMP`` of its change over the whole step ``|f0[1] - f0[0]|``
    away from zero: a monitor that passes through zero is within its slope times the bracket's
    width of it, a jump stays about its size away however narrow the bracket."""
    width = hi - lo
    if not (width < JUMP_WIDTH * xtol and width < hi0 / 16):
        return False
    return min(abs(raw["lo"]), abs(raw["hi"])) > JUMP * abs(f0[1] - f0[0])
