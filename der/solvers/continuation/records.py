"""The records of a continuation: its points, its result and its step control."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class PathPoint:
    lam: float
    energy: float           # U L / (G J)
    state: object           # RodState
    t_lam: float            # parameter component of the unit tangent
    tangent: np.ndarray | None = None
    stable: bool | None = None
    index: int | None = None
    min_eig: float | None = None
    event: str = ""         # "", "fold", "branch", "end"
    moment: float | None = None         # bending: reaction moment per load, M L / (G J)
    moment_twist: float | None = None   # bending: from the internal twisting moment
    newton: int = 0
    branch: int = 0
    det_sign: int | None = None         # sign of det K = [[H, C^T], [C, 0]]: (-1)^(nc + index)
    eigs: np.ndarray | None = None      # the lowest few eigenvalues (rigid modes set aside)
    turning: bool = False               # a branch point where t_lam changes sign
    unrefined: bool = False             # an event kept at its step's end: the refinement's
    #                                     correctors failed beside it (located to the step only)
    event_lam: float | None = None      # an event whose refinement ended with its correctors
    #                                     failing round the zero: the parameter at the zero
    event_energy: float | None = None   # ... and the energy there (secant between the bracket's
    #                                     ends, events._put_estimate; this point is the nearer)
    event_bracket: tuple | None = None  # ... and the parameter interval of those two ends

    @property
    def param(self):
        """The parameter's value: the name the BVP's continuation uses (``BvpSolution.param``)."""
        return self.lam

    def set_stability(self, st):
        """Record a :class:`der.analysis.stability.StabilityResult` (no verdict when it is not
        ``ok``: index and eigenvalues None)."""
        if not getattr(st, "ok", True):
            self.stable = self.index = self.eigs = self.min_eig = None
            return
        self.stable, self.index = st.stable, st.index
        self.eigs = np.asarray(st.eigenvalues, float)
        self.min_eig = float(st.eigenvalues[0]) if len(st.eigenvalues) else None


@dataclass
class PathResult:
    points: list
    status: str              # "completed" | "step_too_small" | "max_points" | "time_budget"
    #                          | "returned" (a followed branch closed on itself)
    #                          | "left_range" (turned back at a fold and left the range
    #                            through its start side)
    #                          | "under_resolved" (refused before any step: the mesh cannot
    #                            resolve the path's largest curvature; der.solvers.paths)
    #                          | "start_not_equilibrium" (der.solvers.paths)
    message: str
    wall_time_s: float = 0.0
    newton_iterations: int = 0     # of the continuation so far (all its runs)
    param: str = ""
    factorizations: int = 0        # bordered LU factorisations, likewise

    @property
    def completed(self):
        return self.status == "completed"


@dataclass(frozen=True)
class StepControl:
    """How the arclength step adapts. ``ds`` is the first step, halved on a failed corrector
    down to ``ds_min`` (below which the path stops, ``step_too_small``) and grown up to
    ``ds_max``: by ``grow`` after a corrector of at most ``fast`` iterations, kept after at most
    ``slow``, else scaled by ``shrink``. A step is accepted when the new tangent is within
    ``min_cos`` (cosine) of the last and the corrector moved at most ``max_drift`` ds from the
    predictor; the step that leaves a turning branch point along the other branch, whose
    tangent is only as good as the located point (regula falsi stops short of a branch point
    where the corrector fails beside it), gets ``min_cos_leaving`` and ``max_drift_leaving``
    (the shipped scenes' paths from 0 to 2 leave with cosines 0.9956-0.9997 to the tangent a
    step on)."""

    ds: float = 0.02
    ds_min: float = 1e-5
    ds_max: float = 0.1
    min_cos: float = 0.97
    max_drift: float = 0.25
    min_cos_leaving: float = 0.9
    max_drift_leaving: float = 0.5
    grow: float = 1.6
    shrink: float = 0.6
    fast: int = 3
    slow: int = 6

    def next_ds(self, ds, iterations):
        """The step after an accepted one of ``ds`` whose corrector took ``iterations``."""
        f = self.grow if iterations <= self.fast else (1.0 if iterations <= self.slow
                                                       else self.shrink)
        return min(self.ds_max, ds * f)
