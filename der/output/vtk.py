"""VTK output of ring frames: plain VTK XML written with numpy, xml, zlib and base64 only.

Files
-----
Every frame is two XML UnstructuredGrid files (``.vtu``), grouped by a ParaView collection
(``.pvd``) as two parts of one timestep:

- ``<name>.pvd`` lists, per timestep, part 0 ``name="centreline"`` and part 1 ``name="strip"``;
- a state (:func:`write_state`): ``<name>.pvd``, ``<name>_centreline.vtu``, ``<name>_strip.vtu``;
- an animation (:class:`AnimationWriter`): ``<name>.pvd`` and, per frame ``NNNN``,
  ``<frames>/frame_NNNN_centreline.vtu`` and ``<frames>/frame_NNNN_strip.vtu``, where
  ``<frames>`` is ``frames`` for ``name="animation"`` and ``<name>_frames`` otherwise.

With ``strip=False`` the strip files and parts are left out. Why ``.vtu`` parts of a ``.pvd``:
stock ``meshio.read`` opens ``.vtu`` (it has no ``.vtp`` reader, and no reader of ``.vtm``
multiblock files), so every file holding data opens in meshio, pyvista and ParaView alike;
ParaView's PVD reader turns the parts of a timestep into the blocks of a multiblock data set,
named by the ``name`` attribute, so the centreline and the strip are separate blocks that can be
coloured, filtered (Integrate Variables on the centreline) and hidden independently; and one
``.pvd`` format serves both a single state and an animation (the timesteps are the ``.pvd``'s).
Every ``.pvd`` has strictly increasing timesteps (:class:`ValueError` otherwise), so the
playback order is the order of the file.

Centreline block
----------------
Points ``0 .. N-1`` are the nodes; cell ``j`` is the two-point line (VTK_LINE) of edge ``j``,
from node ``j`` to node ``(j + 1) % N`` (lines rather than one polyline so that each edge
carries its own cell data). Point data (per node): ``node``, ``arclength`` (m), ``curvature``
(``|kb| / l``, 1/m), ``kappa_1``, ``kappa_2`` (material curvatures, 1/m, the convention of
:mod:`der.kernels.rod`), ``kappa_bar_1``, ``kappa_bar_2`` (natural curvatures, 1/m), ``twist``
(1/m, away from the natural twist) and the frame's extra point data. The curvatures and the
twist of a discrete rod live at its vertices, so they are point data: as cell data they would
have to be averaged over a rigid joint, smearing the joint's concentrated curvature. Cell data
(per edge): ``energy_density`` (J/m: the edge's strain energy over its current length, so that
ParaView's Integrate Variables on this block gives the energy in J), ``edge_index`` (polygon side
or corner), ``loaded`` (1 on the edges carrying the loads of a bending path, else 0), ``d1``,
``d2`` (directors) and the frame's extra cell data.

Strip block
-----------
The ``t x h`` cross-section swept along the centreline. Points ``4 i + c`` are the four corners
``c`` of the section at node ``i``, round the rectangle ``(s1, s2) = (-,-), (-,+), (+,+), (+,-)``
with offset ``s1 h/2 d1 + s2 t/2 d2``; cell ``4 j + k`` is the quad (VTK_QUAD) of side ``k`` along
edge ``j`` (side 0 the ``-d1`` face, 1 the ``+d2``, 2 the ``+d1``, 3 the ``-d2``), oriented
outwards when (d1, d2, tangent) is right-handed. Point data: the node's values (as on the
centreline) and ``corner``; cell data: the edge's values, ``edge`` (the discrete edge ``j``) and
``face`` (``k``). Its ``energy_density`` is for colouring: integrate on the centreline.

The section at a node is the mitre of the two adjacent edges' sections: each edge's corner
offsets (from its own directors) are projected along its tangent onto the plane bisecting the two
tangents, and the two projections averaged. At a sharp rigid-joint corner this keeps the strip's
full width on both edges; along a smooth or twisted rod it is the plain average.

Field data (every block)
------------------------
``TimeValue`` (the timestep), ``block`` (``"centreline"`` or ``"strip"``), ``units``,
``der_version``, ``width``, ``height`` (m), ``n_nodes`` and the frame's ``fields``
(:class:`~der.output.frames.RingFrame`). Stock meshio reads no string arrays (VTK's
``type="String"``), so strings are stored as their UTF-8 bytes in a ``UInt8`` array, booleans as
``Int8`` (0/1), integers as ``Int64`` and floats as ``Float64``: :func:`read_frame` and
:func:`field_values` decode them by that type (``bytes(a).decode()`` by hand).

Arrays are inline zlib-compressed base64 (``format="binary"``, ``UInt64`` headers), which VTK,
ParaView and meshio read. Files are written to a temporary name and renamed, so an interrupted
run never leaves a half-written file, and the ``.pvd`` of an animation is rewritten after every
frame, so it always lists exactly the frames written.
"""
from __future__ import annotations

import base64
import os
import xml.etree.ElementTree as ET
import zlib
from dataclasses import dataclass
from pathlib import Path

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

_NODE_ARRAYS = ("node", "arclength", "curvature", "kappa_1", "kappa_2", "kappa_bar_1",
                "kappa_bar_2", "twist")
_EDGE_ARRAYS = ("energy_density", "edge_index", "loaded", "d1", "d2")


# ----------------------------------------------------------------------------- geometry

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


# ----------------------------------------------------------------------------- XML writing

_NUMPY_TO_VTK = {
    np.dtype(np.int8): "Int8", np.dtype(np.uint8): "UInt8", np.dtype(np.int16): "Int16",
    np.dtype(np.uint16): "UInt16", np.dtype(np.int32): "Int32", np.dtype(np.uint32): "UInt32",
    np.dtype(np.int64): "Int64", np.dtype(np.uint64): "UInt64",
    np.dtype(np.float32): "Float32", np.dtype(np.float64): "Float64",
}
_VTK_TYPES = {v: k for k, v in _NUMPY_TO_VTK.items()}


def _field_array(value):
    """A field value as the 1-d array it is stored as (module docstring: Field data)."""
    if isinstance(value, str):
        return np.frombuffer(value.encode("utf-8"), dtype=np.uint8)
    if isinstance(value, (bool, np.bool_)):
        return np.array([int(value)], dtype=np.int8)
    if isinstance(value, (int, np.integer)):
        return np.array([value], dtype=np.int64)
    return np.array([value], dtype=np.float64)


def field_values(arrays: dict) -> dict:
    """Decode field data arrays (as meshio returns them) to python values by their dtype."""
    out = {}
    for k, a in arrays.items():
        a = np.asarray(a).ravel()
        if a.dtype == np.uint8:
            out[k] = bytes(a).decode("utf-8")
        elif a.dtype == np.int8 and a.size == 1:
            out[k] = bool(a[0])
        elif a.size == 1:
            out[k] = a[0].item()
        else:
            out[k] = a
    return out


def _data_array(parent, name, array, tag="DataArray"):
    a = np.asarray(array)
    if a.dtype == bool:
        a = a.astype(np.int8)
    a = np.ascontiguousarray(a, dtype=a.dtype.newbyteorder("<"))
    vtype = _NUMPY_TO_VTK.get(a.dtype.newbyteorder("="))
    if vtype is None:
        raise ValueError(f"array {name!r}: dtype {a.dtype} cannot be written to VTK")
    el = ET.SubElement(parent, tag, type=vtype)
    if name is not None:
        el.set("Name", name)
    if a.ndim == 2:
        el.set("NumberOfComponents", str(a.shape[1]))
    elif a.ndim != 1:
        raise ValueError(f"array {name!r} must have 1 or 2 axes, got shape {a.shape}")
    raw = a.tobytes()
    if not raw:                      # an empty array (an empty string): ascii, no blocks
        el.set("format", "ascii")
        el.text = " "
        return el
    el.set("format", "binary")
    packed = zlib.compress(raw)
    header = np.array([1, len(raw), len(raw), len(packed)], dtype="<u8").tobytes()
    el.text = (base64.b64encode(header) + base64.b64encode(packed)).decode("ascii")
    return el


def _atomic_write(path, text):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    return path


def _xml(root):
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def write_vtu(path, block: Block, fields: dict):
    """Write one :class:`Block` with field data ``fields`` to the ``.vtu`` file ``path``."""
    root = ET.Element("VTKFile", type="UnstructuredGrid", version="1.0",
                      byte_order="LittleEndian", header_type="UInt64",
                      compressor="vtkZLibDataCompressor")
    grid = ET.SubElement(root, "UnstructuredGrid")
    fd = ET.SubElement(grid, "FieldData")
    for k, v in fields.items():
        el = _data_array(fd, k, _field_array(v))
        el.set("NumberOfTuples", str(len(_field_array(v))))
    cells = np.asarray(block.cells, dtype=np.int64)
    piece = ET.SubElement(grid, "Piece", NumberOfPoints=str(len(block.points)),
                          NumberOfCells=str(len(cells)))
    for tag, data in (("PointData", block.point_data), ("CellData", block.cell_data)):
        el = ET.SubElement(piece, tag)
        for k, v in data.items():
            _data_array(el, k, v)
    _data_array(ET.SubElement(piece, "Points"), "Points", np.asarray(block.points, float))
    cel = ET.SubElement(piece, "Cells")
    _data_array(cel, "connectivity", cells.ravel())
    _data_array(cel, "offsets", cells.shape[1] * np.arange(1, len(cells) + 1, dtype=np.int64))
    _data_array(cel, "types", np.full(len(cells), block.cell_type, dtype=np.uint8))
    return _atomic_write(path, _xml(root))


def _write_blocks(folder, stem, frame, strip):
    """Write the block files ``folder/<stem>_<block>.vtu``; returns [(block name, path)]."""
    blocks = [centreline_block(frame)] + ([strip_block(frame)] if strip else [])
    return [(b.name, write_vtu(Path(folder) / f"{stem}_{b.name}.vtu", b,
                               frame_fields(frame, b.name)))
            for b in blocks]


def _check_time(time, previous):
    if not np.isfinite(time):
        raise ValueError(f"pvd timestep must be finite, got {time}")
    if previous is not None and not time > previous:
        raise ValueError(f"pvd timesteps must increase strictly: {time!r} after {previous!r}")


def write_pvd(path, entries):
    """Write a ParaView collection; returns its path.

    ``entries`` are ``(time, file)`` or ``(time, part, name, file)`` with ``file`` relative to
    the ``.pvd``. Entries of one timestep (its parts) are consecutive; timesteps increase
    strictly (ValueError otherwise).
    """
    root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
    coll = ET.SubElement(root, "Collection")
    previous = None
    for entry in entries:
        time, part, name, file = entry if len(entry) == 4 else (entry[0], 0, None, entry[1])
        time = float(time)
        if part == 0:
            _check_time(time, previous)
            previous = time
        elif time != previous:
            raise ValueError(f"part {part} at timestep {time!r} does not follow its part 0")
        el = ET.SubElement(coll, "DataSet", timestep=repr(time), group="", part=str(part),
                           file=Path(file).as_posix())
        if name:
            el.set("name", name)
    ET.indent(root)
    return _atomic_write(path, _xml(root))


def write_state(folder, name, frame: RingFrame, strip=True) -> Path:
    """Write one state into ``folder`` (module docstring: Files); returns ``<name>.pvd``.

    The ``.pvd`` is what a user opens in ParaView; ``<name>_centreline.vtu`` (and
    ``<name>_strip.vtu``) are its blocks, each readable on its own (meshio, pyvista).
    """
    folder = Path(folder)
    parts = _write_blocks(folder, name, frame, strip)
    return write_pvd(folder / f"{name}.pvd",
                     [(frame.time, i, b, p.name) for i, (b, p) in enumerate(parts)])


class AnimationWriter:
    """Writes the frames of an animation and keeps its ``.pvd`` (module docstring: Files).

    The ``.pvd`` is rewritten (atomically) after every frame, so an interrupted run leaves a
    valid collection listing exactly the frames written. Frame times must increase strictly
    (:meth:`add` raises ValueError and writes nothing otherwise). Use as a context manager or
    call :meth:`close`.

    Parameters
    ----------
    folder : path
        where ``<name>.pvd`` goes (created if missing).
    name : str
        the ``.pvd``'s stem; the frames go to ``frames/`` for ``"animation"``, else to
        ``<name>_frames/``.
    strip : bool
        also write the strip block of every frame.
    """

    def __init__(self, folder, name="animation", strip=True):
        self.folder = Path(folder)
        self.name = name
        self.strip = strip
        self.frames_dir = "frames" if name == "animation" else f"{name}_frames"
        self.path = self.folder / f"{name}.pvd"
        self.entries = []                     # (time, part, block name, relative file)
        self.n_frames = 0
        self.last_time = None
        self.closed = False
        (self.folder / self.frames_dir).mkdir(parents=True, exist_ok=True)

    def add(self, frame: RingFrame) -> Path:
        """Write the next frame and rewrite the ``.pvd``; returns the frame's centreline file."""
        if self.closed:
            raise RuntimeError(f"AnimationWriter for {self.path} is closed")
        _check_time(frame.time, self.last_time)
        stem = f"frame_{self.n_frames:04d}"
        parts = _write_blocks(self.folder / self.frames_dir, stem, frame, self.strip)
        for i, (b, p) in enumerate(parts):
            self.entries.append((frame.time, i, b, f"{self.frames_dir}/{p.name}"))
        self.n_frames += 1
        self.last_time = frame.time
        write_pvd(self.path, self.entries)
        return parts[0][1]

    def __len__(self):
        return self.n_frames

    def close(self):
        """Write the ``.pvd`` a last time (also when no frame was added)."""
        if not self.closed:
            write_pvd(self.path, self.entries)
            self.closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


# ----------------------------------------------------------------------------- reading (no VTK)

def _b64_chars(nbytes):
    return -(-nbytes // 3) * 4


def _decode(el, header_dtype, compressed):
    """Decode one inline DataArray element to a flat numpy array."""
    dtype = np.dtype(_VTK_TYPES[el.get("type")])
    fmt = el.get("format", "ascii")
    text = (el.text or "").strip()
    if fmt == "ascii":
        return np.array(text.split(), dtype=dtype)
    if fmt != "binary":
        raise ValueError(f"DataArray format {fmt!r} not supported (write with inline binary)")
    dtype = dtype.newbyteorder(header_dtype.byteorder)
    hsize = header_dtype.itemsize
    if not compressed:
        raw = base64.b64decode(text)
        nbytes = int(np.frombuffer(raw[:hsize], header_dtype)[0])
        if len(raw) == hsize:  # header encoded separately from the data
            raw = raw + base64.b64decode(text[_b64_chars(hsize):])
        return np.frombuffer(raw[hsize:hsize + nbytes], dtype)
    first = base64.b64decode(text[:_b64_chars(hsize)])[:hsize]
    nblocks = int(np.frombuffer(first, header_dtype)[0])
    hchars = _b64_chars(hsize * (3 + nblocks))
    header = np.frombuffer(base64.b64decode(text[:hchars])[:hsize * (3 + nblocks)], header_dtype)
    blob = base64.b64decode(text[hchars:])
    ends = np.cumsum(header[3:])
    starts = ends - header[3:]
    data = b"".join(zlib.decompress(blob[a:b]) for a, b in zip(starts, ends))
    return np.frombuffer(data, dtype)


def read_vtu_arrays(path):
    """Parse an XML UnstructuredGrid file (inline ascii or binary arrays) without VTK.

    Returns a dict with ``points`` (P, 3), ``cells`` (C, k) (one cell size only), ``types``
    (C,), ``point_data``, ``cell_data``, ``field_data`` (raw arrays) and ``fields`` (the field
    data decoded by :func:`field_values`).
    """
    root = ET.parse(path).getroot()
    if root.get("type") != "UnstructuredGrid":
        raise ValueError(f"{path}: not a VTK UnstructuredGrid (.vtu) file")
    order = "<" if root.get("byte_order", "LittleEndian") == "LittleEndian" else ">"
    header_dtype = np.dtype(_VTK_TYPES[root.get("header_type", "UInt32")]).newbyteorder(order)
    compressor = root.get("compressor")
    if compressor not in (None, "vtkZLibDataCompressor"):
        raise ValueError(f"{path}: compressor {compressor} not supported")

    def arrays(parent):
        out = {}
        if parent is None:
            return out
        for el in parent:
            a = _decode(el, header_dtype, compressor is not None)
            a = a.astype(a.dtype.newbyteorder("="))
            nc = int(el.get("NumberOfComponents", 1))
            out[el.get("Name")] = a.reshape(-1, nc) if nc > 1 else a
        return out

    grid = root.find("UnstructuredGrid")
    piece = grid.find("Piece")
    cells = arrays(piece.find("Cells"))
    points = list(arrays(piece.find("Points")).values())
    offsets = cells["offsets"].astype(np.int64)
    sizes = np.diff(np.concatenate([[0], offsets]))
    if sizes.size and np.any(sizes != sizes[0]):
        raise ValueError(f"{path}: cells of different sizes not supported")
    k = int(sizes[0]) if sizes.size else 0
    field_data = arrays(grid.find("FieldData"))
    return {
        "points": points[0].reshape(-1, 3) if points else np.empty((0, 3)),
        "cells": cells["connectivity"].astype(np.int64).reshape(-1, k) if k else
        np.empty((0, 0), dtype=np.int64),
        "types": cells["types"],
        "point_data": arrays(piece.find("PointData")),
        "cell_data": arrays(piece.find("CellData")),
        "field_data": field_data,
        "fields": field_values(field_data),
    }


def _read_pvd_entries(path):
    path = Path(path)
    root = ET.parse(path).getroot()
    steps = []                                   # [(time, {name: path})] in file order
    for d in root.iter("DataSet"):
        time = float(d.get("timestep", 0.0))
        part = int(d.get("part", 0))
        name = d.get("name") or f"part{part}"
        if not steps or steps[-1][0] != time:
            steps.append((time, {}))
        steps[-1][1][name] = path.parent / d.get("file")
    return steps


def read_pvd_blocks(path):
    """The timesteps of a ``.pvd`` in file order: ``[(time, {block name: absolute path})]``."""
    return _read_pvd_entries(path)


def read_pvd(path):
    """The ``(time, absolute path)`` of each timestep of a ``.pvd``, in file order.

    The path is the timestep's centreline block (or its first part, for a foreign ``.pvd``),
    the file :func:`read_frame` rebuilds the frame from.
    """
    return [(t, blocks.get("centreline", next(iter(blocks.values()))))
            for t, blocks in _read_pvd_entries(path)]


def read_frame(path) -> RingFrame:
    """Rebuild a :class:`RingFrame` from what :func:`write_state` / :class:`AnimationWriter`
    wrote (no VTK): a ``.pvd`` (its first timestep), a ``*_centreline.vtu`` or a ``*_strip.vtu``
    (then its sibling centreline file)."""
    path = Path(path)
    if path.suffix == ".pvd":
        path = read_pvd(path)[0][1]
    elif path.name.endswith("_strip.vtu"):
        path = path.with_name(path.name[:-len("_strip.vtu")] + "_centreline.vtu")
    d = read_vtu_arrays(path)
    f = d["fields"]
    if f.get("block") != "centreline":
        raise ValueError(f"{path}: not a der centreline block")
    pd, cd = d["point_data"], d["cell_data"]
    return RingFrame(
        time=float(f["TimeValue"]), nodes=d["points"], d1=cd["d1"], d2=cd["d2"],
        edge_index=cd["edge_index"], energy_density=cd["energy_density"],
        curvature=pd["curvature"], twist=pd["twist"],
        width=float(f["width"]), height=float(f["height"]),
        point_data={k: v for k, v in pd.items() if k not in _NODE_ARRAYS},
        cell_data={k: v for k, v in cd.items() if k not in _EDGE_ARRAYS},
        kappa=np.column_stack([pd["kappa_1"], pd["kappa_2"]]),
        kappa_bar=np.column_stack([pd["kappa_bar_1"], pd["kappa_bar_2"]]),
        arclength=pd["arclength"], loaded=cd["loaded"],
        fields={k: v for k, v in f.items() if k not in RESERVED_FIELDS},
    )
