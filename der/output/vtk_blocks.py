"""The blocks of a ring frame as plain arrays: the centreline and the mitred ``t x h`` strip.

What goes into each ``.vtu`` of a frame (``Block``: points, cells of one VTK type, point and cell
data) and the field data of each block, as described in :mod:`der.output.vtk` (Centreline block,
Strip block, Field data); numpy only.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from der._version import __version__
from der.output.frames import RingFrame

# corner signs (s1 along d1 / height, s2 along d2 / width), going round the rectangle
_CORNER_SIGNS = np.array([[-1, -1], [-1, 1], [1, 1], [1, -1]], dtype=float)

VTK_LINE, VTK_QUAD = 3, 9

UNITS = ("SI. m: points, arclength, width, height; J/m: energy_density; J: energy_J; "
         "1/m: curvature, kappa_1, kappa_2, kappa_bar_1, kappa_bar_2, twist; m/s: velocity; "
         "U_L_GJ: energy / (GJ/L); TimeValue: s for dynamics, else the frame index "
         "(param_name, param give the path parameter)")

# field data written by this module, not taken from RingFrame.fields
RESERVED_FIELDS = ("TimeValue", "block", "units", "der_version", "width", "height", "n_nodes")

NODE_ARRAYS = ("node", "arclength", "curvature", "kappa_1", "kappa_2", "kappa_bar_1",
                "kappa_bar_2", "twist")
EDGE_ARRAYS = ("energy_density", "edge_index", "loaded", "d1", "d2")


def edge_tangents(nodes):
    """Unit tangents of a closed ring's edges, shape (N, 3): edge j from node j to node j+1."""
    e = np.roll(nodes, -1, axis=0) - nodes
    return e / np.linalg.norm(e, axis=1, keepdims=True)


def strip_corners(frame: RingFrame, min_cos=0.25):
    """Corner positions of the cross-section at each node, shape (N, 4, 3).

    Mitred at each node between edge ``i-1`` and edge ``i`` (see the module docstring);
    ``min_cos`` bounds the mitre's stretch at hairpin turns.
    """
    x = frame.nodes
    tb = edge_tangents(x)                   # edge i leaves node i
    ta = np.roll(tb, 1, axis=0)             # edge i-1 arrives at node i
    bis = ta + tb
    norm = np.linalg.norm(bis, axis=1, keepdims=True)
    bis = np.where(norm > 1e-9, bis / np.maximum(norm, 1e-300), ta)
    half = np.array([frame.height / 2, frame.width / 2])
    s = _CORNER_SIGNS * half                # (4, 2)

    def projected(d1, d2, t):
        v = s[None, :, 0, None] * d1[:, None, :] + s[None, :, 1, None] * d2[:, None, :]
        cos = np.maximum(np.einsum("ij,ij->i", t, bis), min_cos)
        lam = np.einsum("ikj,ij->ik", v, bis) / cos[:, None]
        return v - lam[:, :, None] * t[:, None, :]

    va = projected(np.roll(frame.d1, 1, axis=0), np.roll(frame.d2, 1, axis=0), ta)
    vb = projected(frame.d1, frame.d2, tb)
    return x[:, None, :] + 0.5 * (va + vb)


@dataclass
class Block:
    """One block of a frame as plain arrays: what goes into one ``.vtu``.

    ``cells`` (C, k) point indices of cells all of VTK type ``cell_type``; ``point_data`` and
    ``cell_data`` map names to arrays with first axis P and C.
    """

    name: str
    points: np.ndarray
    cells: np.ndarray
    cell_type: int
    point_data: dict
    cell_data: dict


def _node_data(frame):
    n = frame.n_nodes
    data = {"node": np.arange(n), "arclength": frame.arclength, "curvature": frame.curvature,
            "kappa_1": frame.kappa[:, 0], "kappa_2": frame.kappa[:, 1],
            "kappa_bar_1": frame.kappa_bar[:, 0], "kappa_bar_2": frame.kappa_bar[:, 1],
            "twist": frame.twist}
    _add_extras(data, frame.point_data, "point")
    return data


def _edge_data(frame):
    data = {"energy_density": frame.energy_density, "edge_index": frame.edge_index,
            "loaded": frame.loaded, "d1": frame.d1, "d2": frame.d2}
    _add_extras(data, frame.cell_data, "cell")
    return data


def _add_extras(data, extras, kind):
    for k, v in extras.items():
        if k in data or k in ("corner", "edge", "face"):
            raise ValueError(f"extra {kind} data {k!r} clashes with a standard array")
        data[k] = v


def centreline_block(frame: RingFrame) -> Block:
    """The centreline of ``frame``: N points, N two-point lines (module docstring)."""
    j = np.arange(frame.n_nodes)
    return Block("centreline", frame.nodes, np.stack([j, (j + 1) % frame.n_nodes], axis=1),
                 VTK_LINE, _node_data(frame), _edge_data(frame))


def strip_block(frame: RingFrame) -> Block:
    """The ``t x h`` strip of ``frame``: 4N corner points, 4N outward quads (module docstring)."""
    n = frame.n_nodes
    jj, kk = np.meshgrid(np.arange(n), np.arange(4), indexing="ij")   # quad 4j + k
    jn, kn = (jj + 1) % n, (kk + 1) % 4
    quads = np.stack([4 * jj + kk, 4 * jn + kk, 4 * jn + kn, 4 * jj + kn], axis=-1).reshape(-1, 4)
    point_data = {k: np.repeat(v, 4, axis=0) for k, v in _node_data(frame).items()}
    point_data["corner"] = np.tile(np.arange(4), n)
    cell_data = {k: np.repeat(v, 4, axis=0) for k, v in _edge_data(frame).items()}
    cell_data["edge"] = np.repeat(np.arange(n), 4)
    cell_data["face"] = np.tile(np.arange(4), n)
    return Block("strip", strip_corners(frame).reshape(-1, 3), quads, VTK_QUAD, point_data,
                 cell_data)


def frame_fields(frame: RingFrame, block: str) -> dict:
    """The field data of one block of ``frame`` (name -> float | int | str | bool)."""
    clash = sorted(set(frame.fields) & set(RESERVED_FIELDS))
    if clash:
        raise ValueError(f"frame fields {clash} clash with the field data der.output.vtk writes")
    out = {"TimeValue": frame.time, "block": block, "units": UNITS,
           "der_version": __version__, "width": frame.width, "height": frame.height,
           "n_nodes": frame.n_nodes}
    out.update(frame.fields)
    return out
