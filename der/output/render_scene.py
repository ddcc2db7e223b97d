"""What a render shows and from where: the frames, their meshes and the fixed camera.

Every frame is moved so that its centreline's centroid (by length) is at the origin
(``centred``); the strip (or a tube round the centreline) and the loaded cross-sections become
pyvista meshes (``strip_mesh``, ``loaded_mesh``, pyvista imported inside them); one colour range
(``colour_range``) and one camera (``fit_view`` -> ``View``) serve all frames of an animation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from der.output.frames import RingFrame

_ELEVATION_DEG = math.degrees(math.atan(1 / math.sqrt(2)))      # isometric: 35.26 deg
_AZIMUTH_DEG = -55.0

# layout, as fractions of the window height (top band: labels, bottom band: colour bar)
_TOP, _BOTTOM, INSET = 0.17, 0.15, 0.30


def frames_of(item) -> list[RingFrame]:
    """RingFrame(s) of a frame, a state or block file, a ``.pvd`` (all timesteps) or a list."""
    from der.output.vtk import read_frame, read_pvd

    if isinstance(item, RingFrame):
        return [item]
    if isinstance(item, (str, Path)):
        path = Path(item)
        if path.suffix == ".pvd":
            return [read_frame(p) for _, p in read_pvd(path)]
        return [read_frame(path)]
    return [f for it in item for f in frames_of(it)]


def _centroid(nodes):
    """The centreline's centroid by length (mean of edge midpoints weighted by edge length)."""
    e = np.roll(nodes, -1, axis=0) - nodes
    w = np.linalg.norm(e, axis=1)
    return ((nodes + 0.5 * e) * w[:, None]).sum(0) / w.sum()


def centred(frame, section_scale):
    """The frame moved to its centroid, its section scaled by ``section_scale``."""
    return replace(frame, nodes=frame.nodes - _centroid(frame.nodes),
                   width=frame.width * section_scale, height=frame.height * section_scale)


def strip_mesh(frame, size, tube=False):
    """The strip quads (cell data energy_density), or a tube round the centreline (without a
    section, or with ``tube``: the top view, where a strip seen edge-on would be a hairline)."""
    import pyvista as pv

    from der.output.vtk_blocks import centreline_block, strip_block

    if frame.width > 0 and frame.height > 0 and not tube:
        b = strip_block(frame)
        mesh = pv.PolyData(b.points, faces=np.hstack([np.full((len(b.cells), 1), 4),
                                                      b.cells]).ravel())
        mesh.cell_data["energy_density"] = b.cell_data["energy_density"]
        return mesh
    b = centreline_block(frame)
    lines = pv.PolyData(b.points, lines=np.hstack([np.full((len(b.cells), 1), 2),
                                                   b.cells]).ravel())
    lines.cell_data["energy_density"] = b.cell_data["energy_density"]
    return lines.tube(radius=(0.014 if tube else 0.008) * size, n_sides=16)


def loaded_mesh(frame, size):
    """Red frames round the loaded cross-sections (at the loaded edges' midpoints), or None."""
    import pyvista as pv

    edges = np.flatnonzero(frame.loaded)
    if not len(edges):
        return None
    a = 0.5 * max(2.5 * frame.height, 0.07 * size)        # half sizes of the drawn frame
    b = 0.5 * max(2.5 * frame.width, 0.07 * size)
    signs = np.array([[-1, -1], [-1, 1], [1, 1], [1, -1]], dtype=float)
    nxt = np.roll(frame.nodes, -1, axis=0)
    pts, lines = [], []
    for k, j in enumerate(edges):
        mid = 0.5 * (frame.nodes[j] + nxt[j])
        pts.append(mid + a * signs[:, :1] * frame.d1[j] + b * signs[:, 1:] * frame.d2[j])
        lines.append([5, 4 * k, 4 * k + 1, 4 * k + 2, 4 * k + 3, 4 * k])
    mesh = pv.PolyData(np.vstack(pts), lines=np.hstack(lines))
    return mesh.tube(radius=0.006 * size, n_sides=10)


def colour_range(frames, clim=None):
    if clim is not None:
        return tuple(clim)
    lo = min(float(f.energy_density.min()) for f in frames)
    hi = max(float(f.energy_density.max()) for f in frames)
    if not hi > lo:
        pad = max(abs(hi), 1e-12) * 1e-3
        lo, hi = lo - pad, hi + pad
    return (lo, hi)


@dataclass
class View:
    """A camera fixed over an animation (every frame centred on its centroid at the origin).

    ``normal`` is the best-fit plane's normal (up in the picture), ``view`` the unit vector
    towards the camera, ``up`` and ``right`` the picture's axes, ``focal`` the focal point,
    ``parallel_scale`` half the picture's height (m), ``floor`` the floor's height along
    ``normal``, ``radius`` the largest distance of the ring from its centroid in the plane,
    ``top_up`` the up axis of the top view.
    """

    normal: np.ndarray
    view: np.ndarray
    up: np.ndarray
    right: np.ndarray
    focal: np.ndarray
    parallel_scale: float
    floor: float
    radius: float
    top_up: np.ndarray

    def camera(self):
        """Position, focal point, up and parallel scale of the main camera."""
        d = 10.0 * (self.parallel_scale + self.radius)
        return self.focal + d * self.view, self.focal, self.up, self.parallel_scale

    def top_camera(self):
        """The top view's camera: down the normal, fitted to the ring's in-plane extent."""
        d = 10.0 * self.radius
        return d * self.normal, np.zeros(3), self.top_up, 1.08 * self.radius


def fit_view(points, window_size, margin=1.04) -> View:
    """The fixed camera of :mod:`der.output.render` for ``points`` (all frames, centred).

    The plane's normal is the principal axis of least spread, signed so that its largest
    component is positive (a ring in the x-y plane is seen from +z); the in-plane axes come from
    the global axis least aligned with it (so a square or a circle is seen from the same side in
    every render). The ring and its floor fill the band between the labels (top) and the colour
    bar (bottom); the centroid stays on the band's vertical centre line.
    """
    p = np.asarray(points, dtype=float)
    _, _, vt = np.linalg.svd(p - p.mean(0), full_matrices=False)
    n = vt[2]
    if n[np.argmax(np.abs(n))] < 0:
        n = -n
    g = np.eye(3)[np.argmin(np.abs(n))]
    a1 = g - (g @ n) * n
    a1 /= np.linalg.norm(a1)
    a2 = np.cross(n, a1)
    el, az = np.radians(_ELEVATION_DEG), np.radians(_AZIMUTH_DEG)
    view = np.cos(el) * (np.cos(az) * a1 + np.sin(az) * a2) + np.sin(el) * n
    up = n - (n @ view) * view
    up /= np.linalg.norm(up)
    right = np.cross(up, view)
    h = p @ n
    inplane = p - h[:, None] * n
    radius = float(np.linalg.norm(inplane, axis=1).max())
    floor = float(h.min()) - 0.15 * radius
    # what must fit: the ring and its floor disc (a circle of 1.1 radius at the floor height)
    phi = np.linspace(0, 2 * np.pi, 73)
    disc = 1.1 * radius * (np.cos(phi)[:, None] * a1 + np.sin(phi)[:, None] * a2) + floor * n
    allp = np.vstack([p, disc])
    px, py = allp @ right, allp @ up
    w, hgt = window_size
    band = 1.0 - _TOP - _BOTTOM
    half = margin * max((py.max() - py.min()) / (2 * band), np.abs(px).max() * hgt / w, 1e-9)
    # vertical: the drawing's middle on the band's middle; horizontal: centroid in the middle
    mid_band = 0.5 * (_BOTTOM - _TOP)                # band centre relative to window centre
    cy = 0.5 * (py.max() + py.min()) - mid_band * 2 * half
    # the top view as the main camera would see it from straight above: far side up
    back = view - (view @ n) * n
    return View(normal=n, view=view, up=up, right=right, focal=cy * up, parallel_scale=half,
                floor=floor, radius=radius, top_up=-back / np.linalg.norm(back))


def apply_camera(pl, camera):
    pos, focal, up, scale = camera
    pl.enable_parallel_projection()
    pl.camera.position = tuple(pos)
    pl.camera.focal_point = tuple(focal)
    pl.camera.up = tuple(up)
    pl.camera.parallel_scale = scale
    pl.reset_camera_clipping_range()
