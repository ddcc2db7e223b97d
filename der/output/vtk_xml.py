"""VTK XML UnstructuredGrid files (``.vtu``) written and read with numpy, xml, zlib and base64.

Arrays are inline zlib-compressed base64 (``format="binary"``, ``UInt64`` headers, zlib's level
``ZLIB_LEVEL``), field data values stored by type (strings as UTF-8 bytes in ``UInt8``, booleans
``Int8``, integers ``Int64``, floats ``Float64``: :mod:`der.output.vtk`, Field data); the reader
takes inline ascii or binary arrays, compressed or not. Files are written as text built
directly (ElementTree only reads) to a temporary name and renamed.
"""
from __future__ import annotations

import base64
import os
import xml.etree.ElementTree as ET
import zlib
from xml.sax.saxutils import quoteattr
from pathlib import Path

import numpy as np

from der.output.vtk_blocks import Block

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


ZLIB_LEVEL = 1  # zlib's fastest: half the time of its default (6) on a frame, 3 % larger files


def xml_attr(value):
    """An XML attribute value, quoted and escaped."""
    return quoteattr(str(value))


def data_array(name, array, extra=""):
    """One ``<DataArray>`` element as text: inline zlib-compressed base64 (``UInt64``
    headers), ascii if empty. ``extra``: more attributes, already formatted."""
    a = np.asarray(array)
    if a.dtype == bool:
        a = a.astype(np.int8)
    a = np.ascontiguousarray(a, dtype=a.dtype.newbyteorder("<"))
    vtype = _NUMPY_TO_VTK.get(a.dtype.newbyteorder("="))
    if vtype is None:
        raise ValueError(f"array {name!r}: dtype {a.dtype} cannot be written to VTK")
    head = f'<DataArray type="{vtype}"'
    if name is not None:
        head += f" Name={xml_attr(name)}"
    if a.ndim == 2:
        head += f' NumberOfComponents="{a.shape[1]}"'
    elif a.ndim != 1:
        raise ValueError(f"array {name!r} must have 1 or 2 axes, got shape {a.shape}")
    raw = a.tobytes()
    if not raw:                      # an empty array (an empty string): ascii, no blocks
        return f'{head} format="ascii"{extra}> </DataArray>'
    packed = zlib.compress(raw, ZLIB_LEVEL)
    header = np.array([1, len(raw), len(raw), len(packed)], dtype="<u8").tobytes()
    text = (base64.b64encode(header) + base64.b64encode(packed)).decode("ascii")
    return f'{head} format="binary"{extra}>{text}</DataArray>'


def atomic_write(path, text):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    return path


XML_HEAD = '<?xml version="1.0"?>\n'


def write_vtu(path, block: Block, fields: dict):
    """Write one :class:`Block` with field data ``fields`` to the ``.vtu`` file ``path``."""
    parts = [XML_HEAD, '<VTKFile type="UnstructuredGrid" version="1.0" '
             'byte_order="LittleEndian" header_type="UInt64" compressor="vtkZLibDataCompressor">'
             "<UnstructuredGrid><FieldData>"]
    for k, v in fields.items():
        a = _field_array(v)
        parts.append(data_array(k, a, f' NumberOfTuples="{len(a)}"'))
    cells = np.asarray(block.cells, dtype=np.int64)
    parts.append(f'</FieldData><Piece NumberOfPoints="{len(block.points)}" '
                 f'NumberOfCells="{len(cells)}">')
    for tag, data in (("PointData", block.point_data), ("CellData", block.cell_data)):
        parts.append(f"<{tag}>" + "".join(data_array(k, v) for k, v in data.items())
                     + f"</{tag}>")
    parts += ["<Points>", data_array("Points", np.asarray(block.points, float)), "</Points>",
              "<Cells>", data_array("connectivity", cells.ravel()),
              data_array("offsets", cells.shape[1] * np.arange(1, len(cells) + 1,
                                                              dtype=np.int64)),
              data_array("types", np.full(len(cells), block.cell_type, dtype=np.uint8)),
              "</Cells></Piece></UnstructuredGrid></VTKFile>\n"]
    return atomic_write(path, "".join(parts))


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
