"""Stability of an equilibrium: the lowest eigenvalues of the Hessian, rigid-body modes removed.

The Hessian is of ``U L / (G J)`` with respect to the dofs ``(x / L, theta)``; eigenvalues are
reported in those dimensionless units. How the six rigid-body modes of a free ring are removed: the
lowest ``k`` eigenpairs of the Hessian on the orthogonal complement of the rigid-motion subspace
``Q`` (translations, and rotations ``dx = w x x``, ``dtheta = w . t``) are computed by sparse
shift-invert (``scipy.sparse.linalg.eigsh`` on ``P (H - sigma I)^-1 P``, ``P = I - Q Q^T``, the
banded Cholesky solve by LAPACK's ``dpbtrs``), with the shift ``sigma`` placed below the lowest
eigenvalue, which a successful banded Cholesky factorisation of ``H - sigma I`` proves. At an
equilibrium ``H Q = 0``, so these are exactly the physical eigenvalues; the Hessian on ``Q`` is
reported as ``rigid_eigenvalues`` and ``max |H Q|`` as ``rigid_coupling`` (both zero to round-off
there). ``index`` counts the eigenvalues below ``-neg_tol``. ``stable`` also requires the state to
be an equilibrium (``equilibrium``: the gradient, rigid modes and constraint forces projected out,
below 1e-4 or the round-off floor): away from one the rotations are not zero modes, and projecting
them out would hide real negative curvature.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from der.model.assembly import add_penalty_rows, dense_rows
from der.model.rod import RigidModes


@dataclass
class StabilityResult:
    stable: bool
    index: int                     # number of negative eigenvalues (rigid modes removed)
    eigenvalues: np.ndarray        # lowest physical eigenvalues, ascending
    rigid_eigenvalues: np.ndarray  # of the Hessian on the rigid subspace (0 at an equilibrium)
    rigid_coupling: float          # max |H q| over the rigid modes q (0 at an equilibrium)
    modes: np.ndarray | None       # (4N, k) eigenvectors of ``eigenvalues``
    index_is_lower_bound: bool     # every computed physical eigenvalue was negative
    grad_norm: float = 0.0         # max |gradient| with rigid modes projected out
    equilibrium: bool = True       # grad_norm small enough for a stability verdict
    status: str = "ok"             # "ok" | "no_convergence" | "time_budget" | "not_finite"
    message: str = ""              # what was tried, when status is not "ok"
    wall_time_s: float = 0.0

    @property
    def ok(self):
        """The eigenvalues were computed (otherwise ``stable`` is False and ``index`` -1: no
        verdict; callers report ``converged: false`` with ``message``)."""
        return self.status == "ok"


class _Timeout(Exception):
    pass


DENSE_MAX_DOFS = 6000  # the dense fallback's size limit (eigh of 6000 dofs: ~1 min, 290 MB)


def _failed(status, message, nd, n_rigid, t0):
    import time

    return StabilityResult(stable=False, index=-1, eigenvalues=np.zeros(0),
                           rigid_eigenvalues=np.zeros(0), rigid_coupling=float("nan"),
                           modes=np.zeros((nd, 0)), index_is_lower_bound=False,
                           grad_norm=float("nan"), equilibrium=False, status=status,
                           message=message, wall_time_s=time.perf_counter() - t0)


def stability(model, state, n_eigs=8, want_vectors=False, neg_tol=1e-7, constraints=None,
              n_rigid=6, equilibrium_known=False, shift_hint=None, start_modes=None,
              local_hessians=None, time_budget_s=600.0) -> StabilityResult:
    """Lowest eigenvalues of the Hessian at ``state``. With ``constraints`` (a list of local
    rows, :class:`der.model.assembly.ConstraintRow`, e.g. bending loads), the Hessian restricted to
    their null space is approximated by adding ``sigma r r^T`` for each row with sigma 1e4 times
    the largest diagonal entry (error O(1 / sigma)); ``n_rigid`` zero modes (3 translations under
    loads) are then projected out. ``equilibrium_known``: the caller has just converged the state
    to an equilibrium (a path point), so the gradient check is skipped (``grad_norm`` is then
    nan). ``shift_hint``: the lowest eigenvalue of a nearby state (the previous path point), where
    the search for the shift starts; only a starting guess, the shift is proven either way.
    ``start_modes``: the modes (4N, m) of a nearby state, which ARPACK's start vector leans on
    (:meth:`_ShiftedHessian.lowest`); again only a start, the eigenpairs are ARPACK's converged
    ones. ``local_hessians``: (hv, hs) at ``state`` if the caller has them (a path point's
    corrector does), so that they are not evaluated again.

    Never raises on numerical trouble. When ARPACK does not converge it is retried with a
    larger Krylov space and more iterations, then (up to 6000 dofs) by a dense eigensolver;
    a Hessian that is not finite, a last failure or ``time_budget_s`` (seconds, checked at every
    operator application) spent returns a result with ``status`` "not_finite",
    "no_convergence" or "time_budget", ``stable = False``, ``index = -1`` and a ``message``."""
    import time

    from der.linalg import single_thread

    t0 = time.perf_counter()
    with single_thread():
        try:
            op = _ShiftedHessian.at(model, state, constraints, n_rigid, shift_hint,
                                    t0 + time_budget_s, local_hessians)
            st = _stability(op, model, state, n_eigs, want_vectors, neg_tol, constraints,
                            n_rigid, equilibrium_known, start_modes)
        except _Timeout:
            return _failed("time_budget", f"stability: time budget {time_budget_s:g} s spent",
                           4 * model.n, n_rigid, t0)
        except _NoConvergence as e:
            return _failed("no_convergence", f"stability: {e}", 4 * model.n, n_rigid, t0)
        except FloatingPointError as e:
            return _failed("not_finite", f"stability: {e}", 4 * model.n, n_rigid, t0)
    st.wall_time_s = time.perf_counter() - t0
    return st


class _NoConvergence(Exception):
    pass


def hmv_dense(hmv, nd):
    """The dense matrix of the operator ``hmv`` (for the rare dense fallback)."""
    return np.column_stack([hmv(e) for e in np.eye(nd)])


def _stability(op, model, state, n_eigs, want_vectors, neg_tol, constraints, n_rigid,
               equilibrium_known, start_modes):
    lam, V = op.lowest(min(n_eigs, op.nd - n_rigid - 2), start_modes)
    HQ = op.hmv_rigid()
    index = int(np.sum(lam < -neg_tol))
    common = dict(index=index, eigenvalues=lam[:n_eigs],
                  rigid_eigenvalues=np.linalg.eigvalsh(op.Qbt @ HQ),
                  rigid_coupling=float(np.abs(HQ).max()) if n_rigid else 0.0,
                  modes=V[:, :n_eigs] if want_vectors else None,
                  index_is_lower_bound=bool(len(lam) and lam[-1] < -neg_tol))
    if equilibrium_known:
        return StabilityResult(stable=index == 0, grad_norm=float("nan"), equilibrium=True,
                               **common)
    # away from an equilibrium rotations are not zero modes and the verdict means nothing
    g = model.energy_grad(state)[1]
    if constraints:
        C = dense_rows(constraints, op.nd)
        g = g - C.T @ np.linalg.lstsq(C.T, g, rcond=None)[0]
    gn = float(np.abs(RigidModes(op.Q).project(g)).max())
    eq = gn < max(1e-4, 1e3 * 8 * np.finfo(float).eps * float(np.abs(op.ab[-1]).max()))
    return StabilityResult(stable=(index == 0) and eq, grad_norm=gn, equilibrium=eq, **common)


def _chol(ab, sig):
    """The upper banded Cholesky factor of ``H - sig I``, or None if it is not positive
    definite."""
    from scipy.linalg import LinAlgError, cholesky_banded

    m = ab.copy(order="F")  # LAPACK's layout: factored in place, no second copy
    m[-1] -= sig
    try:
        return cholesky_banded(m, overwrite_ab=True, lower=False, check_finite=False)
    except LinAlgError:
        return None


def proven_shift(ab, shift_hint=None):
    """(sigma, factor): a shift below every eigenvalue of the banded ``H``, proven by a
    successful Cholesky of ``H - sigma I``; the rigid modes' zeros put it below 0.
    ``shift_hint`` (the lowest eigenvalue of a nearby state, e.g. the previous path point)
    starts the search close below the lowest eigenvalue. FloatingPointError if none is found."""
    scale = max(1.0, float(np.abs(ab[-1]).max()) * 1e-9)
    sigma = -1e-3 * scale
    if shift_hint is not None and shift_hint < 0:
        sigma = min(sigma, shift_hint - 0.1 * abs(shift_hint))
    c = _chol(ab, sigma)
    if c is not None:
        return sigma, c
    # geometric search down, then bisection back up between the last failure and the first
    # success, so that the shift ends close below the lowest eigenvalue (a shift far below it
    # leaves the wanted eigenvalues poorly separated and ARPACK slow)
    fail = sigma
    for _ in range(40):
        sigma = (2 if shift_hint is not None else 10) * sigma
        c = _chol(ab, sigma)
        if c is not None:
            break
        fail = sigma
    for _ in range(12):
        if fail - sigma < 0.1 * abs(sigma):
            break
        mid = 0.5 * (sigma + fail)
        cm = _chol(ab, mid)
        if cm is None:
            fail = mid
        else:
            sigma, c = mid, cm
    if c is None:
        raise FloatingPointError("no shift below the spectrum found (Cholesky of H - sigma I "
                                 f"failed down to sigma = {sigma:.3g})")
    return sigma, c


class _ShiftedHessian:
    """The banded Hessian at a state (constraint penalties added), its rigid modes ``Q`` and a
    proven shift ``sigma`` with the factor of ``H - sigma I``. The eigensolver works in the
    band's row order (``Qb``: the rigid modes in it); vectors leave in the natural dof order."""

    def __init__(self, ab, layout, Q, sigma, c, deadline):
        self.ab, self.layout, self.Q, self.sigma, self.c = ab, layout, Q, sigma, c
        self.nd = ab.shape[1]
        self.deadline = deadline
        self.Qb = np.empty_like(Q)
        self.Qb[layout.pos] = Q  # row order: Qb = to_band(Q)
        self.Qbt = np.ascontiguousarray(self.Qb.T)

    @classmethod
    def at(cls, model, state, constraints, n_rigid, shift_hint, deadline, local_hessians=None):
        if local_hessians is None:
            local_hessians = model.local_hessians(state)[2:]
        ab, lay = model.hessian(state, *local_hessians)  # with contact: its blocks, their layout
        if not np.all(np.isfinite(ab)):
            raise FloatingPointError("the Hessian is not finite")
        if constraints:
            add_penalty_rows(lay, ab, constraints, 1e4 * float(np.abs(ab[-1]).max()))
        Q = np.ascontiguousarray(model.rigid_modes(state)[:, :n_rigid])
        sigma, c = proven_shift(ab, shift_hint)
        return cls(ab, lay, Q, sigma, c, deadline)

    def hmv(self, v):
        """H v from the band, in the natural dof order."""
        from der.kernels.banded import matvec

        return self.layout.from_band(matvec(self.ab, self.layout.to_band(np.ravel(v))))

    def op_band(self, v):
        """``P (H - sigma I)^-1 P v``, ``P = I - Q Q^T``, in the band's row order: shift-invert
        on the complement of the rigid modes. At an equilibrium H Q = 0, so H maps that
        complement into itself and the eigenvalues found are exactly the physical ones; the
        rigid modes are the zeros of the operator, never wanted."""
        import time

        from scipy.linalg.lapack import dpbtrs

        if time.perf_counter() > self.deadline:
            raise _Timeout
        Qb, Qbt = self.Qb, self.Qbt
        v = np.ravel(v)
        y = dpbtrs(self.c, v - Qb @ (Qbt @ v), lower=0, overwrite_b=1)[0]
        return y - Qb @ (Qbt @ y)

    def op(self, v):
        """:meth:`op_band` in the natural dof order."""
        lay = self.layout
        return lay.from_band(self.op_band(lay.to_band(np.ravel(v))))

    def start_vector(self, start_modes=None):
        """ARPACK's start vector (row order), fixed so that results are reproducible: the
        operator applied to a fixed vector, plus, with ``start_modes`` (a nearby state's modes,
        natural order), their sum at twice its weight. The fixed part keeps every mode of the
        spectrum in the start (a new mode may enter the lowest ones between two points)."""
        nd = self.nd
        f = np.cos(np.arange(nd) * 0.7) + 0.5
        if start_modes is not None and start_modes.shape[0] == nd and start_modes.shape[1]:
            s = self.layout.to_band(start_modes.sum(axis=1))
            ns = np.linalg.norm(s)
            if np.isfinite(ns) and ns > 0:
                f = f / np.linalg.norm(f) + 2.0 * s / ns
        return self.op_band(f)

    def lowest(self, k, start_modes=None):
        """The ``k`` lowest eigenpairs off the rigid modes, ascending, each mode's largest
        component positive: ARPACK (relative tolerance 1e-12 on the shift-inverted operator's
        Ritz values: each eigenvalue to ~1e-12 |lambda - sigma|; from
        :meth:`start_vector`), retried with a larger Krylov space, then (up to
        DENSE_MAX_DOFS) a dense eigensolver."""
        from scipy.sparse.linalg import ArpackNoConvergence, LinearOperator, eigsh

        nd, n_rigid = self.nd, self.Q.shape[1]
        OP = LinearOperator((nd, nd), matvec=self.op_band, dtype=float)
        # (shift-invert mode with OPinv given: ARPACK never applies H itself)
        H = LinearOperator((nd, nd), matvec=self._hmv_band, dtype=float)
        v0 = self.start_vector(start_modes)
        w, errors = None, []
        for extra in (dict(), dict(maxiter=50 * nd, ncv=min(nd - n_rigid - 1, max(4 * k, 40)))):
            try:
                w, V = eigsh(H, k=k, sigma=self.sigma, which="LM", OPinv=OP, v0=v0, tol=1e-12,
                             **extra)
                V = self.layout.from_band(V)
                break
            except ArpackNoConvergence as e:
                errors.append(str(e))
        if w is None:
            w, V = self._dense(k, errors[-1])
        big = np.argmax(np.abs(V), axis=0)
        V = V * np.sign(V[big, np.arange(V.shape[1])])
        order = np.argsort(w)
        return w[order], V[:, order]

    def hmv_rigid(self):
        """H Q in the band's row order (Q's columns: the rigid modes)."""
        from der.kernels.banded import matmat

        if not self.Qb.shape[1]:
            return np.zeros((self.nd, 0))
        return matmat(self.ab, self.Qbt)

    def _hmv_band(self, v):
        from der.kernels.banded import matvec

        return matvec(self.ab, np.ravel(v))

    def _dense(self, k, error):
        if self.nd > DENSE_MAX_DOFS:
            raise _NoConvergence(f"ARPACK did not converge ({error}; shift {self.sigma:.3g}, "
                                 f"also with a larger Krylov space); {self.nd} dofs is too many "
                                 f"for the dense fallback (<= {DENSE_MAX_DOFS})")
        from scipy.linalg import eigh  # dense fallback: exact, O(nd^3), rare

        Q = self.Q
        Hd = hmv_dense(self.hmv, self.nd)
        Hd = Hd + (abs(self.sigma) + np.abs(Hd).sum(1).max()) * (Q @ Q.T)  # rigid modes on top
        return eigh(Hd, subset_by_index=(0, k - 1))
