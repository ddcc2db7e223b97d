"""Rotations from vectors: the cross-product matrix and the rotation taking one unit vector
to another (Rodrigues' formula). Stacks of rotation vectors: der.kernels.reference
``rotation_matrices``; the rest kernel has its own numba copy."""
from __future__ import annotations

import numpy as np


def skew(k):
    """The matrix of ``v -> k x v``."""
    return np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])


def rotation_between(a, b):
    """The rotation about ``a x b`` taking the unit vector ``a`` to the unit vector ``b``, or
    None when they are parallel (no rotation needed, or none defined)."""
    v = np.cross(a, b)
    s, c = np.linalg.norm(v), float(a @ b)
    if s < 1e-15:
        return None
    K = skew(v / s)
    return np.eye(3) + s * K + (1 - c) * K @ K
