"""The rest state of a ring as values: its rest geometry (built once) and the rest curvatures,
twists and stiffnesses at given natural curvatures.

:class:`RestGeometry` is what the discretisation fixes: rest edge lengths and Voronoi lengths,
each edge's natural curvature as a linear function of the scene's two dimensionless
curvatures, the rigid joints' vertices and rest rotations (:mod:`der.model.joints`), and the
section stiffness. :meth:`RestGeometry.rest` gives the :class:`RestState` (``kbar``, ``mbar``,
``S``) at ``curvature.out_of_plane`` and ``curvature.in_plane`` values; a continuation in a
natural curvature calls it at each parameter value. Both are frozen: a model holds one rest
state and a new value of the parameter is a new model (:meth:`der.model.rod.RodModel.with_rest`).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RestState:
    """Rest curvature ``kbar`` (N, 2) and twist ``mbar`` (N,) of each vertex (integrated over
    its Voronoi cell), and its stiffness ``S`` (N, 3, 3) of (kappa_1, kappa_2, twist), over
    G J."""

    kbar: np.ndarray
    mbar: np.ndarray
    S: np.ndarray


@dataclass(frozen=True)
class RestGeometry:
    """The rest geometry of a discretised ring, dimensionless (lengths / L, curvatures in 1/L).

    Edge ``j``'s natural curvature is ``(k1c_j + in_plane k1i_j, out_of_plane k2o_j)`` for the
    scene's ``curvature.in_plane`` and ``curvature.out_of_plane``; ``joints`` are the vertices
    of the rigid joints and ``joint_rot`` their rest rotations (der.model.joints)."""

    lbar: np.ndarray       # (N,) rest edge lengths
    vlen: np.ndarray       # (N,) Voronoi length of each vertex
    k1c: np.ndarray        # (N,) in-plane curvature of the edge that does not scale (corners)
    k1i: np.ndarray        # (N,) in-plane curvature per unit of curvature.in_plane
    k2o: np.ndarray        # (N,) out-of-plane curvature per unit of curvature.out_of_plane
    joints: np.ndarray     # (J,) vertex index of each rigid joint
    joint_rot: np.ndarray  # (J, 3, 3) rest rotation of each joint
    Kmat: np.ndarray       # (3, 3) section stiffness diag(alpha, beta, 1)

    @property
    def n(self) -> int:
        return len(self.lbar)

    def curvatures(self, out_of_plane, in_plane):
        """Each edge's natural curvature (k1, k2), (N,) each, in 1/L."""
        return self.k1c + in_plane * self.k1i, out_of_plane * self.k2o

    def joint_of(self):
        """(N,) the joint index at each vertex, -1 where there is none."""
        jo = np.full(self.n, -1, dtype=np.int64)
        jo[self.joints] = np.arange(len(self.joints))
        return jo

    @functools.cached_property
    def _joint_arrays(self):
        """:meth:`joint_of` and the joints' rest rotations as the rest kernel takes them (made
        once: a continuation in a curvature calls :meth:`rest` at every parameter value)."""
        jr = self.joint_rot if len(self.joints) else np.zeros((1, 3, 3))
        return self.joint_of(), np.ascontiguousarray(jr)

    def rest(self, out_of_plane, in_plane) -> RestState:
        """The rest state at the dimensionless natural curvatures ``out_of_plane`` = kappa_n L /
        (2 pi) and ``in_plane`` = kappa_0 L / (2 pi) (numba kernel
        :func:`der.kernels.rest.rest_state`; :meth:`rest_numpy` is its twin). ValueError when a
        discrete edge would turn by half a turn or more."""
        from der.kernels.rest import rest_state

        k1, k2 = self.curvatures(out_of_plane, in_plane)
        check_turns(self.lbar, k1, k2, out_of_plane, in_plane)
        jo, jr = self._joint_arrays
        try:
            return RestState(*rest_state(self.lbar, self.vlen, k1, k2, jo, jr, self.Kmat, 1e-6))
        except ZeroDivisionError:
            raise ValueError(_TURN_MSG.format(out_of_plane, in_plane, "a vertex's rest rotation "
                                              "turns the tangent by pi")) from None

    def rest_numpy(self, out_of_plane, in_plane) -> RestState:
        """Numpy twin of :meth:`rest` (:func:`der.kernels.reference.rest_state`)."""
        from der.kernels.reference import rest_state

        k1, k2 = self.curvatures(out_of_plane, in_plane)
        check_turns(self.lbar, k1, k2, out_of_plane, in_plane)
        return RestState(*rest_state(self.lbar, self.vlen, k1, k2, self.joints, self.joint_rot,
                                     self.Kmat))

    def turn_on_straight_edges(self, out_of_plane, in_plane):
        """The largest angle (rad) a straight (non-corner) discrete edge turns by at these
        curvatures (0 when there is none)."""
        straight = self.k1c == 0.0
        if not straight.any():
            return 0.0
        k = np.hypot(self.k1i * in_plane, self.k2o * out_of_plane)[straight]
        return float(np.max(self.lbar[straight] * k))


_TURN_MSG = ("the mesh cannot represent the natural curvature (curvature.out_of_plane = {:g}, "
             "curvature.in_plane = {:g}): {}; refine mesh.nodes_per_edge (docs/scenes.md, mesh "
             "resolution)")


def check_turns(lbar, k1, k2, out_of_plane, in_plane):
    """Refuse a rest state where a discrete edge turns by a half turn or more (its two halves
    then turn the tangent by pi at a vertex, where the rest curvature is undefined: the kernel
    would divide by zero). The scene check (der.scene.parse.mesh_problem) refuses far coarser
    meshes first; this is the second line of defence for direct callers."""
    turn = float(np.max(lbar * np.hypot(k1, k2))) if len(lbar) else 0.0
    if not np.isfinite(turn) or turn >= 0.99 * math.pi:
        raise ValueError(_TURN_MSG.format(out_of_plane, in_plane,
                                          f"a discrete edge turns by {turn:.3g} rad, at least "
                                          "half a turn"))
