"""Pseudo-arclength continuation of DER equilibria: in a natural curvature, a section, material
or ring key, or a bending angle.

The package, top to bottom:

- :mod:`~der.solvers.continuation.tracer`: :class:`Continuation`, the predictor-corrector on
  the bordered system and the stepping loop; :class:`StepControl` its step rules;
- :mod:`~der.solvers.continuation.events`: folds and branch points between two points,
  located by regula falsi in arclength;
- :mod:`~der.solvers.continuation.branching`: leaving a turning branch point along the other
  branch, entering a bifurcating branch (:func:`switch_branch`), closed loops;
- :mod:`~der.solvers.continuation.bordered`: the banded LU of ``[[H, C^T], [C, 0]]`` and the
  border's block elimination;
- :mod:`~der.solvers.continuation.constraints`: the gauge of a free ring and the bending loads
  as constraint rows, and the :class:`Problem` (a parameter with its loads);
- :mod:`~der.solvers.continuation.parameters`: what ``lam`` is and the model at each value;
- :mod:`~der.solvers.continuation.records`: :class:`PathPoint`, :class:`PathResult`.

The BVP's continuation (der.bvp.continuation) is separate on purpose, an independent check.
"""
from der.solvers.continuation.branching import switch_branch
from der.solvers.continuation.constraints import Gauge, Loads, Problem
from der.solvers.continuation.parameters import (CURVATURE_PARAMS, MODEL_PARAMS,
                                                 BendingParameter, CurvatureParameter,
                                                 ModelParameter)
from der.solvers.continuation.records import PathPoint, PathResult, StepControl
from der.solvers.continuation.tracer import Continuation

__all__ = ["BendingParameter", "CURVATURE_PARAMS", "Continuation", "CurvatureParameter",
           "Gauge", "Loads", "MODEL_PARAMS", "ModelParameter", "PathPoint", "PathResult",
           "Problem", "StepControl", "switch_branch"]
