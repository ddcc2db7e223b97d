"""Matplotlib plots of results: energy paths, bending sweeps, convergence, energy histories.

Figures are built with ``matplotlib.figure.Figure`` and saved through the Agg canvas, so pyplot and
the global backend are never touched (safe inside notebooks and threads). matplotlib is imported
inside the functions.

Inputs are CSV paths or dicts of arrays with the columns named below. Stability columns may be
empty: missing values count as unknown and are drawn solid, like stable parts.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

PARAM_COLUMNS = ("kappa_n_L_2pi", "kappa_0_L_2pi", "kappa0_L_2pi", "param", "parameter")

# the path parameters in the paper's symbols (plots, renders, progress bars)
PARAM_SYMBOLS = {"curvature.out_of_plane": "κ_n L/2π", "curvature.in_plane": "κ_0 L/2π",
                 "bending": "Θ", "time": "t"}


def param_symbol(key: str) -> str:
    """A path parameter's symbol (``"curvature.out_of_plane"`` -> ``κ_n L/2π``), else its key."""
    return PARAM_SYMBOLS.get(key, key)


# ----------------------------------------------------------------------------- data

def read_csv(path):
    """A CSV file as a dict of column arrays: numeric columns as float (empty -> nan), else str."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return {}
    out = {}
    for name in rows[0]:
        col = [(r.get(name) or "").strip() for r in rows]
        try:
            out[name] = np.array([float(v) if v else np.nan for v in col])
        except ValueError:
            out[name] = np.array(col, dtype=object)
    return out


def _table(data):
    if isinstance(data, (str, Path)):
        return read_csv(data)
    if isinstance(data, dict):
        return {k: np.asarray(v) for k, v in data.items()}
    x, y = data                                     # (parameter, U L/GJ) pair
    return {"param": np.asarray(x, float), "U_L_GJ": np.asarray(y, float)}


def _param(table, param_col=None):
    if param_col is not None:
        return np.asarray(table[param_col], float)
    for name in PARAM_COLUMNS:
        if name in table:
            return np.asarray(table[name], float)
    return np.asarray(next(iter(table.values())), float)


def _stable(table, n):
    """Stability per point as 1 (stable), 0 (unstable) or nan (unknown)."""
    raw = table.get("stable")
    if raw is None:
        return np.full(n, np.nan)
    out = np.full(n, np.nan)
    for i, v in enumerate(raw):
        s = str(v).strip().lower()
        if s in ("1", "1.0", "true", "yes", "stable"):
            out[i] = 1.0
        elif s in ("0", "0.0", "false", "no", "unstable"):
            out[i] = 0.0
    return out


def _events(table, n):
    raw = table.get("event")
    if raw is None:
        return np.array([""] * n, dtype=object)
    return np.array(["" if (isinstance(v, float) and np.isnan(v)) else str(v).strip().lower()
                     for v in raw], dtype=object)


def stability_runs(stable):
    """Split a path into runs of equal stability: list of (start, stop, is_unstable).

    ``stop`` is exclusive but each run (except the last) reaches one point into the next run,
    so the drawn pieces join up. Unknown (nan) counts as stable.
    """
    unstable = np.asarray(stable) == 0
    n = len(unstable)
    runs, start = [], 0
    for i in range(1, n + 1):
        if i == n or unstable[i] != unstable[start]:
            runs.append((start, min(i + 1, n), bool(unstable[start])))
            start = i
    return runs


def local_minima(y):
    """Indices of strict interior local minima of ``y`` along the path (nan ignored)."""
    y = np.asarray(y, float)
    i = np.arange(1, len(y) - 1)
    return i[(y[i] < y[i - 1]) & (y[i] < y[i + 1])]


# ----------------------------------------------------------------------------- figures

def _figure(nrows=1, figsize=(7.0, 4.8), sharex=False):
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    axes = fig.subplots(nrows, 1, sharex=sharex, squeeze=False)[:, 0]
    for ax in axes:
        ax.grid(True, alpha=0.3)
    return fig, axes


def _save(fig, path_png, dpi=150):
    path = Path(path_png)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


def _draw_path(ax, x, y, stable, color, label):
    """Stable (or unknown) parts solid, unstable parts dashed, one legend entry."""
    for a, b, unstable in stability_runs(stable):
        ax.plot(x[a:b], y[a:b], color=color, lw=1.6, ls="--" if unstable else "-")
    if label is None:
        return
    ax.plot([], [], color=color, lw=1.6, ls="-", label=label)          # legend proxies
    if np.any(stable == 0):
        ax.plot([], [], color=color, lw=1.6, ls="--", label=f"{label}, unstable")


def _draw_events(ax, x, y, events):
    for name, marker, color, label in (("fold", "o", "crimson", "fold"),
                                       ("branch", "D", "darkorange", "branch point")):
        sel = events == name
        if np.any(sel):
            ax.plot(x[sel], y[sel], ls="none", marker=marker, ms=6, mfc="none", mew=1.6,
                    color=color, label=label, zorder=5)


def reference_path():
    """The bundled reference path (the paper's rod model, type-I square, path 2) as a dict of
    columns, or None if the package was installed without its data."""
    from der.data import SQUARE_I_PATH2

    return read_csv(SQUARE_I_PATH2) if SQUARE_I_PATH2.is_file() else None


def draw_energy_path(ax, table, param_label="κ_n L/2π", reference=None, bvp=None, title=None,
                     param_col=None, label="der"):
    """Draw U L/GJ along an equilibrium path on ``ax``: stable solid, unstable dashed, folds and
    branch points marked. ``table``: a CSV path, a dict of columns (parameter column:
    ``param_col`` or the first of :data:`PARAM_COLUMNS` present; ``U_L_GJ``; optional
    ``stable``, ``event``, and ``segment``: rows of one path or followed branch share a value
    and are drawn as one curve) or a pair ``(parameter, U_L_GJ)``. ``reference`` and ``bvp``
    are overlays in the same forms (e.g. :func:`reference_path`). Returns ``ax``."""
    t = _table(table)
    x, y = _param(t, param_col), np.asarray(t["U_L_GJ"], float)
    if reference is not None:
        r = _table(reference)
        ax.plot(_param(r), np.asarray(r["U_L_GJ"], float), color="0.6", lw=3.0, alpha=0.6,
                label="reference", zorder=1)
    if bvp is not None:
        b = _table(bvp)
        ax.plot(_param(b), np.asarray(b["U_L_GJ"], float), color="tab:green", lw=1.2, ls=":",
                label="BVP", zorder=2)
    stable, events = _stable(t, len(x)), _events(t, len(x))
    seg = np.asarray(t["segment"], float) if "segment" in t else np.zeros(len(x))
    colors = ["tab:blue", "tab:purple"]
    for k, sid in enumerate(dict.fromkeys(seg.tolist())):  # each path or followed branch alone
        sel = seg == sid
        name = label if k == 0 else (f"{label}, followed branches" if k == 1 else None)
        _draw_path(ax, x[sel], y[sel], stable[sel], colors[min(k, 1)], name)
    _draw_events(ax, x, y, events)
    ax.set_xlabel(param_label)
    ax.set_ylabel("U L/GJ")
    if title:
        ax.set_title(title)
    ax.legend(fontsize=9)
    return ax


def plot_energy_path(csv_or_arrays, path_png, **kw):
    """:func:`draw_energy_path` on a new figure saved to ``path_png``; returns the PNG path."""
    fig, (ax,) = _figure()
    draw_energy_path(ax, csv_or_arrays, **kw)
    return _save(fig, path_png)


def free_equilibria(theta, moment):
    """Where the reaction moment crosses zero along a bending path, interpolated: returns
    (theta at each crossing, whether U has a minimum there along the load path, i.e. the
    moment rises through zero). Only these are free equilibria; a fold of the path is not."""
    x, m = np.asarray(theta, float), np.asarray(moment, float)
    out, rising = [], []
    for i in range(len(x) - 1):
        a, b = m[i], m[i + 1]
        if not (np.isfinite(a) and np.isfinite(b)) or a == b or a * b > 0 or b == 0:
            continue
        f = a / (a - b)
        out.append(x[i] + f * (x[i + 1] - x[i]))
        rising.append((b - a) * (x[i + 1] - x[i]) > 0)
    return np.array(out), np.array(rising, dtype=bool)


def draw_bending(ax_m, ax_u, table, title=None):
    """Draw the reaction moment M L/GJ on ``ax_m`` and U L/GJ on ``ax_u`` (either may be None)
    against Theta/pi, with the free equilibria (M = 0) marked: minima of U along the load path
    as filled triangles, maxima as open ones. Columns: ``theta`` (radians; or ``theta_pi``),
    ``M_L_GJ``, ``U_L_GJ``, optional ``stable``, ``event``."""
    t = _table(table)
    x = (np.asarray(t["theta_pi"], float) if "theta_pi" in t
         else np.asarray(t["theta"], float) / np.pi)
    m, u = np.asarray(t["M_L_GJ"], float), np.asarray(t["U_L_GJ"], float)
    stable, events = _stable(t, len(x)), _events(t, len(x))
    xs, rising = free_equilibria(x, m)
    us = np.interp(xs, x, u) if len(x) and np.all(np.diff(x) > 0) else np.array(
        [u[np.argmin(np.abs(x - v))] for v in xs])
    for ax, yy, name in ((ax_m, m, "M L/GJ"), (ax_u, u, "U L/GJ")):
        if ax is None:
            continue
        _draw_path(ax, x, yy, stable, "tab:blue", name)
        _draw_events(ax, x, yy, events)
        ys = np.zeros(len(xs)) if ax is ax_m else us
        for sel, fill, label in ((rising, "tab:red", "free equilibrium, U minimum"),
                                 (~rising, "none", "free equilibrium, U maximum")):
            if np.any(sel):
                ax.plot(xs[sel], ys[sel], ls="none", marker="v", ms=8, color="tab:red",
                        mfc=fill, label=label, zorder=6)
        ax.set_ylabel(name)
        ax.set_xlabel("Θ/π")
    if ax_m is not None:
        ax_m.axhline(0.0, color="0.3", lw=0.8)
    if ax_u is not None:
        for v, w in zip(xs[rising], us[rising]):
            ax_u.annotate(f"{w:.4g}", (v, w), textcoords="offset points", xytext=(7, 4),
                          ha="left", fontsize=8, color="tab:red")
    top = ax_m if ax_m is not None else ax_u
    if title and top is not None:
        top.set_title(title)
    (ax_u if ax_u is not None else ax_m).legend(fontsize=9)


def plot_bending(csv, path_png, title=None):
    """M L/GJ and U L/GJ against Theta/pi (:func:`draw_bending`); returns the PNG path."""
    fig, (ax_m, ax_u) = _figure(2, figsize=(7.0, 6.4), sharex=True)
    draw_bending(ax_m, ax_u, csv, title)
    ax_m.set_xlabel("")
    return _save(fig, path_png)


def fit_order(x, y, empty=np.nan):
    """Slope of log y against log x (least squares): the observed order; ``empty`` with fewer
    than two usable (finite, positive) points."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = (x > 0) & (y > 0) & np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 2:
        return empty
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


def _row_value(row, names):
    for name in names:
        if name in row and row[name] not in (None, ""):
            return float(row[name])
    raise KeyError(f"row has none of {names}: {sorted(row)}")


def plot_convergence(rows, path_png, title=None, x_label="run time (s)", y_label="error"):
    """:func:`draw_convergence` on a new figure saved to ``path_png``; returns the PNG path."""
    fig, (ax,) = _figure()
    draw_convergence(ax, rows, title, x_label, y_label)
    return _save(fig, path_png)


def draw_convergence(ax, rows, title=None, x_label="run time (s)", y_label="error"):
    """Log-log error against run time, one line per ``method`` (or ``label``), fitted slopes noted.

    ``rows``: dicts with ``error`` and ``time`` (or ``run_time``/``seconds``) and optionally
    ``method``/``label``, or ``(time, error)`` pairs.
    """
    groups = {}
    for row in rows:
        if isinstance(row, dict):
            key = str(row.get("method", row.get("label", "")))
            tx = _row_value(row, ("time", "run_time", "seconds", "wall_time"))
            ey = _row_value(row, ("error", "err", "rel_error"))
        else:
            key, (tx, ey) = "", row
        groups.setdefault(key, []).append((tx, ey))
    for key, pts in groups.items():
        tx, ey = np.array(sorted(pts)).T
        p = fit_order(tx, ey)
        name = f"{key}: " if key else ""
        line, = ax.loglog(tx, ey, marker="o", label=f"{name}slope {p:.2f}")
        if np.isfinite(p):
            ok = (tx > 0) & (ey > 0)
            c = np.polyfit(np.log(tx[ok]), np.log(ey[ok]), 1)
            xs = np.geomspace(tx[ok].min(), tx[ok].max(), 20)
            ax.loglog(xs, np.exp(np.polyval(c, np.log(xs))), ls=":", color=line.get_color())
    ax.set_xlabel(x_label)
    ax.set_ylabel(y_label)
    ax.grid(True, which="minor", alpha=0.15)
    ax.legend(fontsize=9, title="fitted order")
    if title:
        ax.set_title(title)
    return ax


def plot_energy_history(times, elastic, kinetic, dissipated, path_png, title=None):
    """:func:`draw_energy_history` on a new figure saved to ``path_png``."""
    fig, (ax,) = _figure()
    draw_energy_history(ax, times, elastic, kinetic, dissipated, title)
    return _save(fig, path_png)


def draw_energy_history(ax, times, elastic, kinetic, dissipated, title=None):
    """Elastic, kinetic and dissipated energy (J) against time (s), with their sum."""
    t = np.asarray(times, float)
    e, k, d = (np.asarray(a, float) for a in (elastic, kinetic, dissipated))
    ax.plot(t, e, label="elastic")
    ax.plot(t, k, label="kinetic")
    ax.plot(t, d, label="dissipated")
    ax.plot(t, e + k + d, color="k", lw=1.0, ls="--", label="sum")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("energy (J)")
    ax.legend(fontsize=9)
    if title:
        ax.set_title(title)
    return ax


# ----------------------------------------------------------------------------- sweeps

def plot_on_new_figure(draw, path_png, figsize=(7.0, 4.8)):
    """``draw(ax)`` on a new figure saved to ``path_png``; returns the PNG path."""
    fig, (ax,) = _figure(figsize=figsize)
    draw(ax)
    return _save(fig, path_png)


def _cell_edges(v):
    """Cell edges around sorted unique values (midpoints; the ends mirrored)."""
    if len(v) == 1:
        d = abs(v[0]) * 0.1 or 0.5
        return np.array([v[0] - d, v[0] + d])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def _positions(values):
    """Sweep-axis values as numbers: numeric as they are, others (patterns, slot angles) as
    0, 1, ... in order of appearance; returns (numbers, tick labels or None)."""
    try:
        return np.asarray(values, float), None
    except (TypeError, ValueError):
        labels = list(dict.fromkeys(str(v) for v in values))
        return np.array([labels.index(str(v)) for v in values], float), labels


def _ticks(ax, which, labels):
    if labels is not None:
        getattr(ax, f"set_{which}ticks")(range(len(labels)), labels)


def draw_sweep_map(ax, x, y, c, xlabel, ylabel, clabel, title=None, integer=False):
    """A two-axis phase diagram on ``ax``: one cell per (x, y) grid point coloured by ``c``
    (NaN: no value, left blank); ``integer``: a discrete colour per whole number, each cell
    labelled with it. Returns ``ax``."""
    from matplotlib.colors import BoundaryNorm
    import matplotlib as mpl

    (x, xl), (y, yl) = _positions(x), _positions(y)
    c = np.asarray(c, float)
    xs, ys = np.unique(x), np.unique(y)
    grid = np.full((len(ys), len(xs)), np.nan)
    grid[np.searchsorted(ys, y), np.searchsorted(xs, x)] = c
    kw = {"cmap": "viridis"}
    if integer and np.isfinite(grid).any():
        lo, hi = int(np.nanmin(grid)), int(np.nanmax(grid))
        kw["cmap"] = mpl.colormaps["viridis"].resampled(hi - lo + 1)
        kw["norm"] = BoundaryNorm(np.arange(lo - 0.5, hi + 1.5), hi - lo + 1)
    mesh = ax.pcolormesh(_cell_edges(xs), _cell_edges(ys), grid, shading="flat", **kw)
    bar = ax.figure.colorbar(mesh, ax=ax, label=clabel)
    if integer:
        bar.set_ticks(np.arange(int(np.nanmin(grid)), int(np.nanmax(grid)) + 1)
                      if np.isfinite(grid).any() else [])
        if grid.size <= 400:
            for (i, j), v in np.ndenumerate(grid):
                if np.isfinite(v):
                    ax.text(xs[j], ys[i], f"{int(v)}", ha="center", va="center", fontsize=7,
                            color="w" if v <= np.nanmean(grid) else "k")
    _ticks(ax, "x", xl)
    _ticks(ax, "y", yl)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(False)
    if title:
        ax.set_title(title)
    return ax


def draw_sweep_series(ax, x, y, xlabel, ylabel, groups=None, group_label=None, stable=None,
                      title=None):
    """``y`` against ``x`` on ``ax``, one series per value of ``groups`` (None: one series);
    ``stable`` (1, 0, or -1 unknown): stable points filled, unstable hollow. Returns ``ax``."""
    (x, xl), y = _positions(x), np.asarray(y, float)
    _ticks(ax, "x", xl)
    groups = np.zeros(len(x)) if groups is None else np.asarray(groups, dtype=object)
    st = np.ones(len(x)) if stable is None else np.asarray(stable)
    for k, g in enumerate(dict.fromkeys(groups.tolist())):
        sel = groups == g
        color = f"C{k % 10}"
        order = np.argsort(x[sel], kind="stable")
        label = None if group_label is None else f"{group_label} = {g}"
        xs, ys, ss = x[sel][order], y[sel][order], st[sel][order]
        ax.plot(xs, ys, ls="none", marker="o", ms=5, color=color, mfc=color, label=label)
        un = ss == 0
        if np.any(un):
            ax.plot(xs[un], ys[un], ls="none", marker="o", ms=5, color=color, mfc="w")
    if stable is not None and np.any(st == 0):
        ax.plot([], [], ls="none", marker="o", color="0.3", mfc="w", label="unstable")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    if group_label is not None or (stable is not None and np.any(st == 0)):
        ax.legend(fontsize=8)
    return ax


def draw_sweep_windows(ax, x, windows, xlabel, ylabel, title=None, folds=None, ylim=None):
    """Multistability windows against a sweep axis on ``ax``: at each ``x[i]`` the intervals
    ``windows[i]`` (a list of (lo, hi) in the path parameter) as shaded bars, and the folds
    ``folds[i]`` (path parameter values) as dots; ``ylim`` the path's range. Returns ``ax``."""
    x = np.asarray(x, float)
    xs = np.unique(x)
    width = 0.8 * (np.min(np.diff(xs)) if len(xs) > 1 else (abs(xs[0]) * 0.2 or 1.0))
    first = True
    for xi, ws in zip(x, windows):
        for lo, hi in ws:
            ax.bar(xi, max(hi - lo, 1e-3 * (ylim[1] - ylim[0]) if ylim else 0.0), bottom=lo,
                   width=width, color="tab:blue", alpha=0.45, edgecolor="tab:blue",
                   label="multistable" if first else None)
            first = False
    if folds is not None:
        fx = [xi for xi, fs in zip(x, folds) for _ in fs]
        fy = [f for fs in folds for f in fs]
        if fx:
            ax.plot(fx, fy, ls="none", marker="o", ms=4, color="crimson", label="fold")
            first = False
    if ylim is not None:
        ax.set_ylim(*ylim)
    ax.set_xlim(xs[0] - width, xs[-1] + width)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    if not first:
        ax.legend(fontsize=8)
    return ax
