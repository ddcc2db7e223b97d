"""What a render says in words and colours, drawn with Pillow on the rendered image.

The text lines of a picture (``frame_labels``: title, path parameter in the paper's quantities,
energy, stability), the colour bar of the energy density with round ticks, the legend of the
loaded cross-sections and the framed top-view inset (``annotate``, ``paste_inset``); DejaVu Sans
for Greek letters and subscripts. Pillow is imported inside the functions.
"""
from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np

ENERGY_LABEL = "strain-energy density (J/m)"
CMAP = "viridis"
LOAD_COLOUR = (214, 39, 40)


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


def paste_inset(img, inset):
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


def colour_table(n=256):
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


def annotate(img, labels, clim, loaded):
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
    table = colour_table()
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
