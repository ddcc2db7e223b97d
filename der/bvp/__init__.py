"""Bundled multi-segment Kirchhoff rod boundary-value solver (the cross-check of ``der``).

Problems are plain dataclasses (``BvpProblem`` of ``Segment``/``Interface``); builders make the
paper's symmetry-reduced models and full rings; ``problem_from_scene`` reads a ``der`` scene.
``solve`` converges one point, ``trace`` runs pseudo-arclength continuation in kappa_n L / 2 pi
or in the bending angle, ``write_path_csv``/``write_bend_csv`` write the results.
See docs/bvp.md.
"""
from der.bvp.problem import (BvpProblem, Interface, Segment, flat_state, hexagon_quarter,
                             ring_bending, ring_full, square_quarter)
from der.bvp.solution import BvpPath, BvpSolution, solve
from der.bvp.continuation import trace, trace_bending
from der.bvp.io import write_bend_csv, write_path_csv
from der.bvp.scene import problem_from_scene
from der.bvp.from_shape import ReconvergeResult, reconverge

__all__ = ["BvpProblem", "Interface", "Segment", "flat_state", "hexagon_quarter", "ring_bending",
           "ring_full",
           "square_quarter", "BvpPath", "BvpSolution", "solve", "trace", "trace_bending",
           "write_bend_csv", "write_path_csv", "problem_from_scene", "reconverge",
           "ReconvergeResult"]
