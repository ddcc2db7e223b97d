"""The rigid joint: slot-angle frames, the joint's rest rotation and its stiffness.

A joint of the ring clamps the end of one rod segment and the start of the next in two slots.
In the flat ring the material frame of an edge is ``(d1, d2, t)``: ``d1`` the height direction
(the ring normal for the standard 90-degree slots), ``d2`` the width direction, ``t = d1 x d2``
along the edge. A slot angle ``theta`` rolls the cross-section about the edge axis by
``theta - 90 deg`` (:func:`flat_frame`): at joint ``k`` the incoming edge (side ``k - 1``) is held
at ``theta_1`` and the outgoing edge (side ``k``) at ``theta_2``.

**The joint as a rest rotation.** A rigid joint keeps the two frames it clamps at a fixed
relative rotation ``R_joint = F_in^T F_out`` (:func:`joint_rotation`), whatever the rods do. In
the discrete rod the joint sits at a vertex, between the last discrete edge ``a`` of one side
and the first edge ``b`` of the next; the vertex's rest rotation is then
``exp(l_a kbar_a / 2) R_joint exp(l_b kbar_b / 2)``: half of each edge's natural curvature
with the joint's rotation between them, read through the same discrete curvature and twist
that the energy uses, so a stress-free rest shape has exactly zero energy (the rest kernel,
:func:`der.kernels.rest.rest_state`).

**The joint's stiffness.** The joint itself has no compliance: the relative rotation across the
vertex departs from its rest value only by the bending and twist of the rod over the vertex's
Voronoi cell, half of edge ``a`` and half of edge ``b``. The two half-cells act in series, each
with the section stiffness ``Kmat = diag(alpha, beta, 1)`` in its own frame:

    K_eff = (l_a / 2 Kmat^-1 + l_b / 2 Rb Kmat^-1 Rb^T)^-1

for a small extra rotation ``dw`` of ``b`` relative to ``a`` (in a's frame; ``Rb`` = b's frame
in a's coordinates). The vertex measures that rotation through its discrete curvature and twist
``r = J dw`` (``J`` by central differences of the map from a rotation to (kappa_1, kappa_2,
twist)), so its stiffness is ``S = J^-T K_eff J^-1``. On a smooth rod (``Rb = I``) this reduces
to ``Kmat / l``, the usual DER vertex stiffness; at a joint that turns the section (slots other
than 90 degrees, or any corner) ``S`` couples bending and twist.
"""
from __future__ import annotations

import math

import numpy as np


def section_stiffness(alpha, beta):
    """``Kmat``: the stiffness of (kappa_1, kappa_2, twist) per unit length, over G J."""
    return np.diag([alpha, beta, 1.0])


def slot_roll(slot_angle):
    """The roll of the cross-section about the edge axis that a slot at ``slot_angle`` (rad)
    holds it at: ``slot_angle - 90 deg``."""
    return slot_angle - math.pi / 2


def flat_frame(psi, roll):
    """The flat-ring frame (columns d1, d2, t) of an edge at in-plane angle ``psi``, rolled
    about its axis by ``roll``."""
    c, s = math.cos(psi), math.sin(psi)
    cr, sr = math.cos(roll), math.sin(roll)
    # columns: t = (c, s, 0), d1 = cos(roll) z + sin(roll) t x z, d2 = t x d1
    return np.array([[sr * s, cr * s, c], [-sr * c, -cr * c, s], [cr, -sr, 0.0]])


def flat_directors(psi, roll):
    """``d1`` of :func:`flat_frame` for arrays of edges: (M,) angles -> (M, 3)."""
    return np.column_stack([np.sin(roll) * np.sin(psi), -np.sin(roll) * np.cos(psi),
                            np.cos(roll)])


def joint_rotation(psi_in, roll_in, psi_out, roll_out):
    """``R_joint``: the outgoing edge's flat frame in the incoming edge's coordinates."""
    return flat_frame(psi_in, roll_in).T @ flat_frame(psi_out, roll_out)


def polygon_joint_rotations(sides, slot_angles):
    """The rest rotation of each joint of a rigid-joint polygon: joint ``k`` turns side
    ``k - 1`` (at in-plane angle ``(k - 1) 2 pi / n``, rolled by its end slot) into side ``k``
    (rolled by its start slot). ``slot_angles``: (n, 2) radians, (theta_1, theta_2) per joint.
    Returns (n, 3, 3)."""
    ext = 2 * math.pi / sides
    return np.array([joint_rotation(((k - 1) % sides) * ext, slot_roll(slot_angles[k][0]),
                                    k * ext, slot_roll(slot_angles[k][1]))
                     for k in range(sides)]).reshape(-1, 3, 3)
