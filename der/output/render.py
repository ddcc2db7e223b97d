"""Off-screen renders of ring frames: PNG stills, GIF (and, if ffmpeg is present, MP4) animations.

What a picture shows
--------------------
- the ``t x h`` strip (the cross-section swept along the centreline, as in the VTK output),
  coloured by strain-energy density (J/m) on one colour range per image or animation, with a
  colour bar;
- seen in parallel projection from the isometric elevation (35.3 deg) above the ring's best-fit
  plane, lit by VTK's light kit with smooth shading on each face of the strip, over a pale floor
  below the ring that carries the ring's shadow (its orthogonal projection): the height of each
  part of the ring above its shadow is what the eye reads as depth;
- a small top view (looking down the plane's normal) in the upper right corner;
- the loaded cross-sections of a bending frame (cell data ``loaded`` = 1) as red frames round the
  strip;
- labels in the paper's quantities, from the frame's field data (:class:`RingFrame.fields`): the
  scene name, the path parameter (``κ_n L/2π = 0.500``, ``κ_0 L/2π``, ``Θ/π = 0.250`` or
  ``t = 0.0125 s``, from ``param_name`` and ``param``), ``U L/GJ = 5.2869`` and ``stable`` or
  ``unstable, index 2``.

Over an animation the camera, the scale and the colour range are fixed, and every frame is moved
so that its centroid (of the centreline, by length) sits at the same place: the ring does not
drift across the picture, and sizes compare between frames. Labels and colour bar are drawn with
Pillow on the rendered image (crisp text, Greek letters and subscripts with DejaVu Sans).

Rendering is off screen through VTK's EGL window (Mesa) when there is no X display; the first call
checks in a subprocess that a tiny scene renders to a non-blank image, and raises
:class:`RuntimeError` with the reason if it does not (so a broken GL stack never crashes the run).
pyvista and Pillow are imported inside the functions.
"""
from __future__ import annotations

import functools
import logging
import math
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from der.output.frames import RingFrame

log = logging.getLogger(__name__)

ENERGY_LABEL = "strain-energy density (J/m)"
CMAP = "viridis"
LOAD_COLOUR = (214, 39, 40)
_ELEVATION_DEG = math.degrees(math.atan(1 / math.sqrt(2)))      # isometric: 35.26 deg
_AZIMUTH_DEG = -55.0

# layout, as fractions of the window height (top band: labels, bottom band: colour bar)
_TOP, _BOTTOM, _INSET = 0.17, 0.15, 0.30

_CHECK = """
import pyvista as pv
p = pv.Plotter(off_screen=True, window_size=(64, 64))
p.add_mesh(pv.Sphere(), color="red")
img = p.screenshot(return_img=True)
name = p.ren_win.GetClassName()
p.close()
print(name, float(img.std()))
"""


def _prepare_environment():
    """Prefer VTK's EGL window when there is no X display (avoids the X probe and its warning)."""
    if not os.environ.get("DISPLAY") and sys.platform.startswith("linux"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")


@functools.lru_cache(maxsize=1)
def check_rendering() -> str:
    """Check once per process, in a subprocess, that off-screen rendering works.

    Returns a one-line description of the working backend; raises RuntimeError otherwise.
    """
    _prepare_environment()
    try:
        res = subprocess.run([sys.executable, "-c", _CHECK], capture_output=True, text=True,
                             timeout=120, env=os.environ.copy(), check=False)
    except subprocess.TimeoutExpired as exc:
        raise RuntimeError("off-screen rendering check timed out after 120 s") from exc
    words = res.stdout.split()
    if res.returncode != 0 or len(words) < 2 or float(words[-1]) < 1.0:
        tail = (res.stderr.strip().splitlines() or ["(no message)"])[-1]
        raise RuntimeError(
            "off-screen rendering is not available here (VTK could not render a test scene: "
            f"exit code {res.returncode}, {tail}). Install an EGL or OSMesa capable VTK/Mesa, "
            "or run with an X display / xvfb."
        )
    return f"{words[0]} (VTK off-screen)"


# ----------------------------------------------------------------------------- labels

def param_label(fields: dict) -> str | None:
    """The path parameter of a frame in the paper's quantities, or None without one.

    ``param_name`` ``"curvature.out_of_plane"`` / ``"curvature.in_plane"``: ``param`` is
    ``κ_n L/2π`` / ``κ_0 L/2π``; ``"bending"``: ``param`` is Θ in radians, shown as ``Θ/π``;
    ``"time"``: seconds; anything else is shown by its name.
    """
    name, value = fields.get("param_name"), fields.get("param")
    if name is None or value is None or isinstance(value, str):
        return None
    if name in ("curvature.out_of_plane", "curvature.in_plane"):
        from der.output.plots import param_symbol

        return f"{param_symbol(name)} = {value:.3f}"
    if name == "bending":
        return f"Θ/π = {value / math.pi:.3f}"
    if name == "time":
        return f"t = {value:.4g} s"
    return f"{name} = {value:.4g}"


def frame_labels(fields: dict, title=None) -> list[str]:
    """The text lines of a picture: title (default: the scene name), parameter, energy,
    stability; lines without data are left out."""
    lines = []
    head = title if title is not None else fields.get("scene")
    if head:
        lines.append(str(head))
    p = param_label(fields)
    if p:
        lines.append(p)
    if isinstance(fields.get("U_L_GJ"), (int, float)):
        lines.append(f"U L/GJ = {fields['U_L_GJ']:.4f}")
    stable, index = fields.get("stable"), fields.get("index")
    if stable is True:
        lines.append("stable")
    elif stable is False:
        lines.append("unstable" + (f", index {index}" if index is not None else ""))
    elif index is not None:
        lines.append(f"index {index}")
    return lines


@functools.lru_cache(maxsize=4)
def _font(size, bold=False):
    """DejaVu Sans (Greek letters, subscripts) at ``size`` px, from the system or matplotlib."""
    from PIL import ImageFont

    name = "DejaVuSans-Bold.ttf" if bold else "DejaVuSans.ttf"
    candidates = [Path("/usr/share/fonts/truetype/dejavu") / name]
    try:
        import matplotlib

        candidates.append(Path(matplotlib.get_data_path()) / "fonts" / "ttf" / name)
    except ImportError:
        pass
    for c in candidates:
        if c.exists():
            return ImageFont.truetype(str(c), size)
    return ImageFont.load_default(size)


def _draw_text(draw, xy, text, size, bold=False, fill=(0, 0, 0)):
    """Draw ``text`` at ``xy`` (top left); ``_x`` sets the one character x as a subscript.
    Returns the width drawn."""
    x, y = xy
    font, small = _font(size, bold), _font(max(int(size * 0.7), 6), bold)
    parts = text.split("_")
    for i, part in enumerate(parts):
        if i > 0 and part:
            draw.text((x, y + 0.42 * size), part[0], font=small, fill=fill)
            x += draw.textlength(part[0], font=small)
            part = part[1:]
        draw.text((x, y), part, font=font, fill=fill)
        x += draw.textlength(part, font=font)
    return x - xy[0]


# ----------------------------------------------------------------------------- data

def _frames_of(item) -> list[RingFrame]:
    """RingFrame(s) of a frame, a state or block file, a ``.pvd`` (all timesteps) or a list."""
    from der.output.vtk import read_frame, read_pvd

    if isinstance(item, RingFrame):
        return [item]
    if isinstance(item, (str, Path)):
        path = Path(item)
        if path.suffix == ".pvd":
            return [read_frame(p) for _, p in read_pvd(path)]
        return [read_frame(path)]
    return [f for it in item for f in _frames_of(it)]


def _centroid(nodes):
    """The centreline's centroid by length (mean of edge midpoints weighted by edge length)."""
    e = np.roll(nodes, -1, axis=0) - nodes
    w = np.linalg.norm(e, axis=1)
    return ((nodes + 0.5 * e) * w[:, None]).sum(0) / w.sum()


def _prepared(frame, section_scale):
    """The frame moved to its centroid, its section scaled by ``section_scale``."""
    return replace(frame, nodes=frame.nodes - _centroid(frame.nodes),
                   width=frame.width * section_scale, height=frame.height * section_scale)


def _strip_mesh(frame, size, tube=False):
    """The strip quads (cell data energy_density), or a tube round the centreline (without a
    section, or with ``tube``: the top view, where a strip seen edge-on would be a hairline)."""
    import pyvista as pv

    from der.output.vtk import centreline_block, strip_block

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


def _loaded_mesh(frame, size):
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


def _clim(frames, clim=None):
    if clim is not None:
        return tuple(clim)
    lo = min(float(f.energy_density.min()) for f in frames)
    hi = max(float(f.energy_density.max()) for f in frames)
    if not hi > lo:
        pad = max(abs(hi), 1e-12) * 1e-3
        lo, hi = lo - pad, hi + pad
    return (lo, hi)


# ----------------------------------------------------------------------------- camera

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


def _apply(pl, camera):
    pos, focal, up, scale = camera
    pl.enable_parallel_projection()
    pl.camera.position = tuple(pos)
    pl.camera.focal_point = tuple(focal)
    pl.camera.up = tuple(up)
    pl.camera.parallel_scale = scale
    pl.reset_camera_clipping_range()


# ----------------------------------------------------------------------------- drawing

def _plotter(window_size):
    check_rendering()
    import pyvista as pv

    pl = pv.Plotter(off_screen=True, window_size=list(window_size), lighting="light_kit")
    pl.set_background("white")
    pl.enable_anti_aliasing("ssaa")
    return pl


_SURFACE = {"smooth_shading": True, "split_sharp_edges": True, "ambient": 0.22, "diffuse": 0.8,
            "specular": 0.25, "specular_power": 20.0}


class _Renderer:
    """Two plotters (the isometric picture and the top view) drawing frames in a fixed View."""

    def __init__(self, view, window_size, clim, inset=True):
        import pyvista as pv

        self.view, self.size, self.clim = view, tuple(window_size), clim
        self.main = _plotter(self.size)
        side = round(_INSET * self.size[1])
        self.top = _plotter((side, side)) if inset else None
        n = view.normal
        disc = pv.Disc(center=view.floor * n, inner=0.0, outer=1.1 * view.radius, normal=n,
                       r_res=1, c_res=120)
        self.main.add_mesh(disc, color=(0.93, 0.93, 0.92), ambient=0.9, diffuse=0.1,
                           specular=0.0, name="floor")
        self.shadow_offset = (view.floor + 1e-3 * view.radius) * n

    def _draw(self, pl, frame, size, shadow):
        strip = _strip_mesh(frame, size, tube=not shadow)
        pl.add_mesh(strip, name="strip", scalars="energy_density", preference="cell",
                    cmap=CMAP, clim=self.clim, show_scalar_bar=False, **_SURFACE)
        loaded = _loaded_mesh(frame, size)
        if loaded is not None:
            pl.add_mesh(loaded, name="loaded", color=np.array(LOAD_COLOUR) / 255,
                        smooth_shading=True, ambient=0.3)
        else:
            pl.remove_actor("loaded")
        if shadow:
            n = self.view.normal
            flat = strip.copy()
            flat.points = flat.points - np.outer(flat.points @ n, n) + self.shadow_offset
            pl.add_mesh(flat, name="shadow", color=(0.62, 0.62, 0.62), ambient=1.0,
                        diffuse=0.0, specular=0.0, lighting=False)

    def image(self, frame, labels):
        """The RGB image (H, W, 3) of one (centred) frame with its labels."""
        size = self.view.radius
        self._draw(self.main, frame, size, shadow=True)
        _apply(self.main, self.view.camera())
        img = _screenshot(self.main)
        if self.top is not None:
            self._draw(self.top, frame, size, shadow=False)
            _apply(self.top, self.view.top_camera())
            img = _paste_inset(img, _screenshot(self.top))
        return _annotate(img, labels, self.clim, bool(np.any(frame.loaded)))

    def close(self):
        self.main.close()
        if self.top is not None:
            self.top.close()


def _screenshot(pl):
    img = pl.screenshot(return_img=True)
    if img is None or float(np.std(img)) < 1.0:
        raise RuntimeError("off-screen rendering produced a blank image")
    return np.ascontiguousarray(img[:, :, :3])


def _paste_inset(img, inset):
    """The top view in the upper right corner, framed, captioned "top view" below."""
    from PIL import Image, ImageDraw

    h, w = img.shape[:2]
    pad = max(int(0.015 * h), 2)
    canvas = Image.fromarray(img)
    s = inset.shape[0]
    x0, y0 = w - s - pad, pad
    canvas.paste(Image.fromarray(inset), (x0, y0))
    d = ImageDraw.Draw(canvas)
    d.rectangle([x0 - 1, y0 - 1, x0 + s, y0 + s], outline=(150, 150, 150), width=1)
    fs = max(int(0.026 * h), 8)
    d.text((x0 + 0.5 * s, y0 + s + 0.3 * fs), "top view", font=_font(fs), fill=(90, 90, 90),
           anchor="ma")
    return np.asarray(canvas)


def _colour_table(n=256):
    import pyvista as pv

    lut = pv.LookupTable(cmap=CMAP, n_values=n)
    return np.asarray(lut.values[:, :3], dtype=np.uint8)


def _ticks(lo, hi, n=5):
    """Round tick values inside [lo, hi]."""
    span = hi - lo
    step = 10 ** math.floor(math.log10(span / n))
    for m in (1, 2, 2.5, 5, 10):
        if span / (m * step) <= n:
            step *= m
            break
    first = math.ceil(lo / step - 1e-9) * step
    return [first + i * step for i in range(int((hi - first) / step + 1e-9) + 1)]


def _annotate(img, labels, clim, loaded):
    """Labels (upper left), colour bar (bottom), legend of the loaded sections."""
    from PIL import Image, ImageDraw

    h, w = img.shape[:2]
    canvas = Image.fromarray(img)
    d = ImageDraw.Draw(canvas)
    fs = max(round(0.036 * h), 8)
    x, y = int(0.025 * w), int(0.022 * h)
    for i, line in enumerate(labels):
        size = round(fs * 1.15) if i == 0 else fs
        _draw_text(d, (x, y), line, size, bold=(i == 0))
        y += int(1.3 * size)
    if loaded:
        s = int(0.7 * fs)
        d.rectangle([x, y + 0.25 * fs, x + s, y + 0.25 * fs + s], outline=LOAD_COLOUR,
                    width=max(s // 4, 2))
        _draw_text(d, (x + 1.6 * s, y), "loaded cross-sections", fs, fill=LOAD_COLOUR)
    # colour bar
    bw, bh = int(0.5 * w), max(int(0.028 * h), 4)
    bx, by = (w - bw) // 2, h - int(0.085 * h) - bh
    table = _colour_table()
    bar = table[np.linspace(0, len(table) - 1, bw).astype(int)]
    canvas.paste(Image.fromarray(np.repeat(bar[None], bh, axis=0)), (bx, by))
    d.rectangle([bx - 1, by - 1, bx + bw, by + bh], outline=(60, 60, 60), width=1)
    tfs = max(round(0.028 * h), 7)
    d.text((w // 2, by - 0.35 * tfs), ENERGY_LABEL, font=_font(tfs), fill=(0, 0, 0),
           anchor="md")
    lo, hi = clim
    for t in _ticks(lo, hi):
        tx = bx + (t - lo) / (hi - lo) * (bw - 1)
        d.line([tx, by + bh, tx, by + bh + 0.25 * tfs], fill=(60, 60, 60), width=1)
        d.text((tx, by + bh + 0.35 * tfs), f"{t:.3g}", font=_font(tfs), fill=(0, 0, 0),
               anchor="ma")
    return np.asarray(canvas)


# ----------------------------------------------------------------------------- public

def _sequence(items, window_size, title, clim, section_scale, inset):
    """Yield one RGB image per frame, camera, scale and colour range fixed over all frames."""
    frames = [_prepared(f, section_scale) for f in _frames_of(items)]
    if not frames:
        raise ValueError("no frames to render")
    from der.output.vtk import strip_corners

    pts = np.vstack([strip_corners(f).reshape(-1, 3) if f.width > 0 else f.nodes
                     for f in frames])
    view = fit_view(pts, window_size)
    r = _Renderer(view, window_size, _clim(frames, clim), inset)
    try:
        for f in frames:
            yield r.image(f, frame_labels(f.fields, title))
    finally:
        r.close()


def render_png(state_file, png, title=None, window_size=(1200, 900), clim=None,
               section_scale=1.0, inset=True):
    """Render one state to the PNG ``png``; returns its path.

    Parameters
    ----------
    state_file : path or RingFrame
        a state's ``.pvd`` (its first timestep), one of its ``.vtu`` blocks, or a frame.
    title : str, optional
        the first label line instead of the scene name.
    clim : (float, float), optional
        the colour range of the energy density (J/m); default: the frame's range.
    section_scale : float
        draw the cross-section this much enlarged (thin strips on big rings).
    inset : bool
        draw the top view.
    """
    from PIL import Image

    items = state_file
    if isinstance(state_file, (str, Path)) and Path(state_file).suffix == ".pvd":
        from der.output.vtk import read_pvd

        items = read_pvd(state_file)[0][1]
    img = next(_sequence(items, window_size, title, clim, section_scale, inset))
    path = Path(png)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img).save(path)
    return path


def render_gif(pvd, gif, fps=15, window_size=(800, 600), title=None, clim=None,
               section_scale=1.0, inset=True):
    """Render an animation (a ``.pvd``, or a list of frames / state files) to a GIF (Pillow).

    Camera, scale and colour range are fixed over all frames; each frame is labelled from its
    own field data. Other parameters as in :func:`render_png`. Returns the path.
    """

    frames, palette = [], None
    for img in _sequence(pvd, window_size, title, clim, section_scale, inset):
        if palette is None:
            palette = _palette(img)
        frames.append(_to_palette(img, palette))
    path = Path(gif)
    path.parent.mkdir(parents=True, exist_ok=True)
    frames[0].save(path, save_all=True, append_images=frames[1:],
                   duration=max(round(1000 / fps), 20), loop=0)
    return path


def _palette(img):
    """One GIF palette (K, 3) for all frames (no flicker): 250 colours of the first frame and of the
    colour map at several shading levels (colours later frames may reach), plus the exact
    white, black, greys and red of background, text, floor and load marks."""
    from PIL import Image

    source = np.vstack([img, _colormap_swatch(img.shape[1])])
    pal = Image.fromarray(source).quantize(colors=250, method=Image.Quantize.MEDIANCUT)
    exact = [(255, 255, 255), (0, 0, 0), (60, 60, 60), (90, 90, 90), (150, 150, 150),
             LOAD_COLOUR]
    return np.array(pal.getpalette()[:3 * 250] + [c for rgb in exact for c in rgb],
                    dtype=np.int32).reshape(-1, 3)


def _to_palette(img, palette):
    """``img`` as a "P" image of ``palette`` (K, 3), each pixel its nearest colour (exactly;
    Pillow's own mapping is approximate and greys the white background)."""
    from PIL import Image

    h, w = img.shape[:2]
    flat = img.reshape(-1, 3).astype(np.int32)
    codes = (flat[:, 0] << 16) | (flat[:, 1] << 8) | flat[:, 2]
    uniq, inverse = np.unique(codes, return_inverse=True)
    rgb = np.stack([uniq >> 16, (uniq >> 8) & 255, uniq & 255], axis=1)
    nearest = np.empty(len(uniq), dtype=np.uint8)
    for a in range(0, len(uniq), 4096):
        d = ((rgb[a:a + 4096, None, :] - palette[None, :, :]) ** 2).sum(-1)
        nearest[a:a + 4096] = d.argmin(1)
    out = Image.fromarray(nearest[inverse.ravel()].reshape(h, w), mode="P")
    out.putpalette(palette.astype(np.uint8).ravel().tolist())
    return out


def _colormap_swatch(width, levels=(0.3, 0.45, 0.6, 0.75, 0.9, 1.0, 1.1)):
    """An RGB image of the colour map at several brightness levels, ``width`` pixels wide."""
    rgb = _colour_table().astype(float)
    rgb = rgb[np.linspace(0, len(rgb) - 1, width).astype(int)]
    rows = [np.clip(rgb * lev, 0, 255) for lev in levels for _ in range(4)]
    return np.stack(rows).astype(np.uint8)


def render_mp4(pvd, path, fps=30, window_size=(1200, 900), title=None, clim=None,
               section_scale=1.0, inset=True):
    """Render an MP4 through the ``ffmpeg`` executable; returns None (and logs why) without it."""
    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg is None:
        log.warning("render_mp4: no ffmpeg executable found, %s not written", path)
        return None
    w, h = (int(s) // 2 * 2 for s in window_size)      # yuv420p needs even sizes
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cmd = [ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
           "-s", f"{w}x{h}", "-r", str(fps), "-i", "-", "-pix_fmt", "yuv420p",
           "-vcodec", "libx264", str(path)]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE)
    try:
        for img in _sequence(pvd, (w, h), title, clim, section_scale, inset):
            proc.stdin.write(np.ascontiguousarray(img[:h, :w, :3]).tobytes())
    finally:
        proc.stdin.close()
        rc = proc.wait()
    if rc != 0:
        raise RuntimeError(f"ffmpeg failed with exit code {rc} writing {path}")
    return path


STATE_NAMES = ("final.pvd", "last_iterate.pvd", "dynamics_final.pvd", "stable_state_*.pvd",
               "state_*.pvd")


def render_results(results_dir, window_size=(1200, 900), fps=15, section_scale=1.0,
                   gif_size=(800, 600)) -> list[Path]:
    """Render what a results folder holds; returns the files written.

    Each state (``final.pvd``, ``last_iterate.pvd``, ``dynamics_final.pvd``,
    ``stable_state_*.pvd``, ``state_*.pvd``)
    becomes a PNG of the same stem, every other ``.pvd`` (``animation``, ``path_animation``,
    ``bend_animation``, ...) a GIF of ``gif_size``.
    """
    results_dir = Path(results_dir)
    states = []
    for pattern in STATE_NAMES:
        states += sorted(results_dir.glob(pattern))
    written = [render_png(s, s.with_suffix(".png"), window_size=window_size,
                          section_scale=section_scale) for s in states]
    for pvd in sorted(set(results_dir.glob("*.pvd")) - set(states)):
        written.append(render_gif(pvd, pvd.with_suffix(".gif"), fps=fps, window_size=gif_size,
                                  section_scale=section_scale))
    return written
