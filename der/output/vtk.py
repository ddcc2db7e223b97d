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
frame, so it always lists exactly the frames written (inside a results folder, itself written
atomically, it is written once at the end).

Here: the ``.pvd`` collections, states, animations and :func:`read_frame`; the blocks' arrays
are built in :mod:`der.output.vtk_blocks`, the ``.vtu`` files written and parsed in
:mod:`der.output.vtk_xml`.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from der.output.frames import RingFrame
from der.output.vtk_blocks import (EDGE_ARRAYS, NODE_ARRAYS, RESERVED_FIELDS, centreline_block,
                                   frame_fields, strip_block)
from der.output.vtk_xml import XML_HEAD, atomic_write, read_vtu_arrays, write_vtu, xml_attr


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


def _pvd_line(time, part, name, file):
    """One ``<DataSet>`` line of a ``.pvd``."""
    line = (f'    <DataSet timestep={xml_attr(repr(float(time)))} group="" part="{int(part)}" '
            f"file={xml_attr(Path(file).as_posix())}")
    return line + (f" name={xml_attr(name)} />" if name else " />")


def _write_pvd_lines(path, lines):
    return atomic_write(path, XML_HEAD + '<VTKFile type="Collection" version="0.1" '
                        'byte_order="LittleEndian">\n  <Collection>\n'
                        + "".join(line + "\n" for line in lines)
                        + "  </Collection>\n</VTKFile>\n")


def write_pvd(path, entries):
    """Write a ParaView collection; returns its path.

    ``entries`` are ``(time, file)`` or ``(time, part, name, file)`` with ``file`` relative to
    the ``.pvd``. Entries of one timestep (its parts) are consecutive; timesteps increase
    strictly (ValueError otherwise).
    """
    lines = []
    previous = None
    for entry in entries:
        time, part, name, file = entry if len(entry) == 4 else (entry[0], 0, None, entry[1])
        time = float(time)
        if part == 0:
            _check_time(time, previous)
            previous = time
        elif time != previous:
            raise ValueError(f"part {part} at timestep {time!r} does not follow its part 0")
        lines.append(_pvd_line(time, part, name, file))
    return _write_pvd_lines(path, lines)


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

    The ``.pvd`` is rewritten (atomically) after every frame (unless ``live`` is off), so an
    interrupted run leaves a valid collection listing exactly the frames written. Frame times
    must increase strictly (:meth:`add` raises ValueError and writes nothing otherwise). Use as
    a context manager or call :meth:`close`.

    Parameters
    ----------
    folder : path
        where ``<name>.pvd`` goes (created if missing).
    name : str
        the ``.pvd``'s stem; the frames go to ``frames/`` for ``"animation"``, else to
        ``<name>_frames/``.
    strip : bool
        also write the strip block of every frame.
    live : bool
        rewrite the ``.pvd`` after every frame (default); False: only at :meth:`close`, for a
        folder that is itself written atomically (a results folder).
    """

    def __init__(self, folder, name="animation", strip=True, live=True):
        self.folder = Path(folder)
        self.name = name
        self.strip = strip
        self.live = live
        self.frames_dir = "frames" if name == "animation" else f"{name}_frames"
        self.path = self.folder / f"{name}.pvd"
        self._lines = []                      # the .pvd's lines, one per frame and block
        self.n_frames = 0
        self.last_time = None
        self.closed = False
        (self.folder / self.frames_dir).mkdir(parents=True, exist_ok=True)

    def add(self, frame: RingFrame) -> Path:
        """Write the next frame (and, ``live``, rewrite the ``.pvd``); returns the frame's
        centreline file."""
        if self.closed:
            raise RuntimeError(f"AnimationWriter for {self.path} is closed")
        _check_time(frame.time, self.last_time)
        stem = f"frame_{self.n_frames:04d}"
        parts = _write_blocks(self.folder / self.frames_dir, stem, frame, self.strip)
        for i, (b, p) in enumerate(parts):
            self._lines.append(_pvd_line(frame.time, i, b, f"{self.frames_dir}/{p.name}"))
        self.n_frames += 1
        self.last_time = frame.time
        if self.live:
            _write_pvd_lines(self.path, self._lines)
        return parts[0][1]

    def __len__(self):
        return self.n_frames

    def close(self):
        """Write the ``.pvd`` a last time (also when no frame was added)."""
        if not self.closed:
            _write_pvd_lines(self.path, self._lines)
            self.closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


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
        point_data={k: v for k, v in pd.items() if k not in NODE_ARRAYS},
        cell_data={k: v for k, v in cd.items() if k not in EDGE_ARRAYS},
        kappa=np.column_stack([pd["kappa_1"], pd["kappa_2"]]),
        kappa_bar=np.column_stack([pd["kappa_bar_1"], pd["kappa_bar_2"]]),
        arclength=pd["arclength"], loaded=cd["loaded"],
        fields={k: v for k, v in f.items() if k not in RESERVED_FIELDS},
    )
