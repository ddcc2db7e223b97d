"""Pictures of a state atlas: the gallery of its states and the graph of its transitions.

Both take plain data (node positions / L, labels), never solver objects. The gallery draws each
centreline in 3D with matplotlib (``gallery_png``) or tiles renders made by
:func:`der.output.render.render_png` (``tile_pngs``, Pillow); the transition graph is drawn with
matplotlib alone (states on a circle in order of energy, each with a top-view thumbnail of its
centreline, arrows labelled with the load and the barrier).
"""
from __future__ import annotations

import math

import numpy as np


def _grid(n):
    cols = min(4, max(1, n))
    return cols, max(1, math.ceil(n / cols))


def _view_frame(x):
    """Centroid and principal axes (largest spread first) of a centreline."""
    c = x.mean(0)
    w, V = np.linalg.eigh((x - c).T @ (x - c))
    return c, V[:, ::-1]


SIDE_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
                "tab:pink", "tab:olive")


def _by_side(y, labels, sides):
    """(points, colour) runs of a closed polyline, one per labelled part (corners grey)."""
    n = len(labels)
    out, start = [], 0
    for i in range(1, n + 1):
        if i == n or labels[i] != labels[start]:
            k = labels[start]
            idx = np.arange(start, i + 1) % n
            out.append((y[idx], SIDE_COLOURS[k % len(SIDE_COLOURS)] if k < sides else "0.5"))
            start = i
    return out


def draw_centreline(ax, x, joints=(), labels=None, sides=0):
    """A closed centreline on a 3D Axes, equal aspect, each side in its own colour (side k
    always the same colour: labelled states compare), joints marked."""
    c, _ = _view_frame(x)
    y = x - c
    labels = np.zeros(len(x), int) if labels is None else labels
    for pts, col in _by_side(y, labels, max(sides, 1)):
        ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], color=col, lw=1.6)
    if len(joints):
        j = x[np.asarray(joints)] - c
        ax.scatter(j[:, 0], j[:, 1], j[:, 2], color="k", s=6)
    r = max(np.abs(y).max(), 1e-9)
    ax.set_xlim(-r, r), ax.set_ylim(-r, r), ax.set_zlim(-r, r)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xticks([]), ax.set_yticks([]), ax.set_zticks([])
    ax.view_init(elev=30, azim=-55)


def gallery_png(positions, labels, path_png, title=None, joints=(), edge_label=None, sides=0):
    """A grid of 3D centrelines (matplotlib), one per state, each titled by its label; side k
    drawn in the colour ``SIDE_COLOURS[k]`` (``edge_label``: the part of each edge)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    n = len(positions)
    cols, rows = _grid(n)
    fig = plt.figure(figsize=(3.2 * cols, 3.2 * rows + (0.5 if title else 0)))
    for i, (x, lab) in enumerate(zip(positions, labels)):
        ax = fig.add_subplot(rows, cols, i + 1, projection="3d")
        draw_centreline(ax, x, joints, edge_label, sides)
        ax.set_title(lab, fontsize=9)
    if not n:
        fig.text(0.5, 0.5, "no stable state found", ha="center")
    if title:
        import textwrap

        # wrapped to the figure's width (a one-state gallery is one tile wide)
        fig.suptitle("\n".join(textwrap.wrap(title, max(40, int(16 * 3.2 * cols)))),
                     fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.88 if title and cols == 1 else (0.92 if title else 1)))
    fig.savefig(path_png, dpi=110)
    plt.close(fig)


def tile_pngs(pngs, labels, path_png, title=None, tile=(480, 360)):
    """The PNG renders ``pngs`` tiled in a grid with Pillow, each captioned by its label."""
    from PIL import Image, ImageDraw

    cols, rows = _grid(len(pngs))
    top = 30 if title else 0
    out = Image.new("RGB", (cols * tile[0], rows * (tile[1] + 24) + top), "white")
    draw = ImageDraw.Draw(out)
    if title:
        draw.text((10, 8), title, fill=(0, 0, 0))
    for i, (p, lab) in enumerate(zip(pngs, labels)):
        im = Image.open(p).convert("RGB")
        im.thumbnail(tile)
        x0, y0 = (i % cols) * tile[0], top + (i // cols) * (tile[1] + 24)
        out.paste(im, (x0, y0 + 24))
        draw.text((x0 + 6, y0 + 4), lab, fill=(0, 0, 0))
    out.save(path_png)


def tiles_or_none(folder, files, labels, title):
    """Render each state file of ``folder`` (:func:`der.output.render.render_png`) and tile the
    renders into ``states.png``; None (nothing written) if rendering is not available."""
    import logging
    from pathlib import Path

    from der.output.render import check_rendering, render_png

    try:
        check_rendering()
    except RuntimeError as e:
        logging.getLogger("der").warning("states.png: rendering unavailable (%s); drawing the "
                                         "centrelines with matplotlib instead", e)
        return None
    folder = Path(folder)
    pngs = []
    for f, lab in zip(files, labels):
        if f is None:
            return None
        png = folder / (Path(f).stem + ".png")
        render_png(folder / f, png, title=lab.split("\n")[0])
        pngs.append(png)
    tile_pngs(pngs, [lab.replace("\n", ", ") for lab in labels], folder / "states.png", title)
    return folder / "states.png"


def _top_view(x):
    c, V = _view_frame(x)
    p = (x - c) @ V[:, :2]
    return np.vstack([p, p[:1]])


LABELLED_ARROWS = 12  # up to this many arrows carry their labels; more are coloured by barrier


def transitions_png(positions, labels, energies, edges, path_png, title=None, edge_label=None,
                    sides=0, barriers=None):
    """The transition graph. ``edges``: (start, landing, label) per arrow (one per pair of
    states: the caller picks the label, e.g. the lowest barrier). With more than
    ``LABELLED_ARROWS`` arrows the labels would cover each other: the arrows are then coloured
    by ``barriers`` (one per edge, with a colour bar) and the labels left to transitions.csv."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    n = len(positions)
    order = np.argsort(energies) if n else []
    ang = {int(k): math.pi / 2 - 2 * math.pi * i / max(n, 1) for i, k in enumerate(order)}
    xy = {k: (math.cos(a), math.sin(a)) for k, a in ang.items()}
    size = max(9.0, 0.9 * n)
    fig = plt.figure(figsize=(size, size))
    th = min(0.11, 0.8 / max(n, 1))  # thumbnails' half size (figure fraction): apart
    top = 0.94 if title else 1
    ax = fig.add_axes([0, 0, 1, top])  # the arrows, drawn over the thumbnails
    ax.set_xlim(-1.6, 1.6), ax.set_ylim(-1.6, 1.6), ax.set_aspect("equal"), ax.axis("off")
    ax.patch.set_alpha(0.0)
    ax.set_zorder(10)
    ax.apply_aspect()
    to_fig = fig.transFigure.inverted()
    for k, pk in xy.items():
        fx, fy = to_fig.transform(ax.transData.transform(pk))
        sub = fig.add_axes([fx - th, fy - th, 2 * th, 2 * th])
        p = _top_view(positions[k])
        lab = np.zeros(len(p) - 1, int) if edge_label is None else edge_label
        for pts, col in _by_side(p[:-1], lab, max(sides, 1)):
            sub.plot(pts[:, 0], pts[:, 1], color=col, lw=1.2)
        sub.set_aspect("equal"), sub.set_xticks([]), sub.set_yticks([])
        sub.set_title(labels[k], fontsize=8)
    # the arrows end at the thumbnails' edges (their half size in points)
    _arrows(fig, ax, xy, edges, barriers, shrink=0.95 * th * 72 * size)
    if not edges:
        ax.text(0, -1.5, "no transition found", ha="center")
    if title:
        fig.suptitle(title)
    fig.savefig(path_png, dpi=110)
    plt.close(fig)


def _arrows(fig, ax, xy, edges, barriers, shrink):
    from matplotlib.patches import FancyArrowPatch

    coloured = len(edges) > LABELLED_ARROWS and barriers is not None
    if coloured:
        import matplotlib.pyplot as plt
        from matplotlib.colors import Normalize

        norm = Normalize(min(barriers), max(barriers))
        cmap = plt.get_cmap("viridis")
    for e, (a, b, text) in enumerate(edges):
        if a == b:
            continue
        pa, pb = np.array(xy[a]), np.array(xy[b])
        col = cmap(norm(barriers[e])) if coloured else "0.25"
        ax.add_patch(FancyArrowPatch(pa, pb, arrowstyle="-|>", mutation_scale=14, lw=1.0,
                                     color=col, connectionstyle="arc3,rad=0.18",
                                     shrinkA=shrink, shrinkB=shrink))
        if not coloured:
            # the middle of the arc (matplotlib's arc3 bends towards rad * (dy, -dx))
            mid = 0.5 * (pa + pb) + 0.5 * 0.18 * np.array([pb[1] - pa[1], pa[0] - pb[0]])
            ax.text(mid[0], mid[1], text, fontsize=7, ha="center", va="center",
                    bbox=dict(fc="white", ec="none", alpha=0.8, pad=0.5))
    if coloured:
        from matplotlib.cm import ScalarMappable

        # in an Axes of its own: taking room from ``ax`` would move the arrows off the tiles
        cb = fig.colorbar(ScalarMappable(norm=norm, cmap=cmap),
                          cax=fig.add_axes([0.25, 0.06, 0.5, 0.015]), orientation="horizontal")
        cb.set_label("lowest barrier ΔU L/GJ of the arrow's transitions (loads: transitions.csv)")
