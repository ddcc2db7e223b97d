"""GIF encoding of rendered frames with one exact palette for the whole animation (Pillow).

One palette for all frames (no flicker): colours of the first frame and of the colour map at
several shading levels, plus the exact colours of background, text, floor and load marks; every
pixel is mapped to its nearest palette colour exactly.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from der.output.annotate import LOAD_COLOUR, colour_table


def write_gif(images, path, fps):
    """Write the RGB images (an iterable of (H, W, 3) arrays) as a looping GIF; returns the path."""
    frames, pal = [], None
    for img in images:
        if pal is None:
            pal = palette(img)
        frames.append(to_palette(img, pal))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    frames[0].save(path, save_all=True, append_images=frames[1:],
                   duration=max(round(1000 / fps), 20), loop=0)
    return path


def palette(img):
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


def to_palette(img, palette):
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
    rgb = colour_table().astype(float)
    rgb = rgb[np.linspace(0, len(rgb) - 1, width).astype(int)]
    rows = [np.clip(rgb * lev, 0, 255) for lev in levels for _ in range(4)]
    return np.stack(rows).astype(np.uint8)
