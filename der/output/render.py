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

Here: the rendering check, the two plotters of a picture and the public functions. What is drawn
and the camera are in :mod:`der.output.render_scene`, the labels and the colour bar in
:mod:`der.output.annotate`, the GIF palette in :mod:`der.output.gif`.
"""
from __future__ import annotations

import functools
import logging
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from der.output.annotate import CMAP, LOAD_COLOUR, annotate, frame_labels, paste_inset
from der.output.gif import write_gif
from der.output.render_scene import (INSET, apply_camera, centred, colour_range, fit_view,
                                     frames_of, loaded_mesh, strip_mesh)

log = logging.getLogger(__name__)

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
        side = round(INSET * self.size[1])
        self.top = _plotter((side, side)) if inset else None
        n = view.normal
        disc = pv.Disc(center=view.floor * n, inner=0.0, outer=1.1 * view.radius, normal=n,
                       r_res=1, c_res=120)
        self.main.add_mesh(disc, color=(0.93, 0.93, 0.92), ambient=0.9, diffuse=0.1,
                           specular=0.0, name="floor")
        self.shadow_offset = (view.floor + 1e-3 * view.radius) * n

    def _draw(self, pl, frame, size, shadow):
        strip = strip_mesh(frame, size, tube=not shadow)
        pl.add_mesh(strip, name="strip", scalars="energy_density", preference="cell",
                    cmap=CMAP, clim=self.clim, show_scalar_bar=False, **_SURFACE)
        loaded = loaded_mesh(frame, size)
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
        apply_camera(self.main, self.view.camera())
        img = _screenshot(self.main)
        if self.top is not None:
            self._draw(self.top, frame, size, shadow=False)
            apply_camera(self.top, self.view.top_camera())
            img = paste_inset(img, _screenshot(self.top))
        return annotate(img, labels, self.clim, bool(np.any(frame.loaded)))

    def close(self):
        self.main.close()
        if self.top is not None:
            self.top.close()


def _screenshot(pl):
    img = pl.screenshot(return_img=True)
    if img is None or float(np.std(img)) < 1.0:
        raise RuntimeError("off-screen rendering produced a blank image")
    return np.ascontiguousarray(img[:, :, :3])


def _sequence(items, window_size, title, clim, section_scale, inset):
    """Yield one RGB image per frame, camera, scale and colour range fixed over all frames."""
    frames = [centred(f, section_scale) for f in frames_of(items)]
    if not frames:
        raise ValueError("no frames to render")
    from der.output.vtk_blocks import strip_corners

    pts = np.vstack([strip_corners(f).reshape(-1, 3) if f.width > 0 else f.nodes
                     for f in frames])
    view = fit_view(pts, window_size)
    r = _Renderer(view, window_size, colour_range(frames, clim), inset)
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
    return write_gif(_sequence(pvd, window_size, title, clim, section_scale, inset), gif, fps)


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
