"""The phase diagrams of a sweep (:meth:`Sweep.plot`): a map over two axes coloured by an
output, an output against one axis, the multistability windows of a path sweep."""
from __future__ import annotations

import json

import numpy as np

from der.studies.sweep.points import OK, distinct, point_study

DEFAULT_COLOR = {"relax": "U_L_GJ", "path": "max_stable", "bend": "n_stable_states"}


def _stable_energies(study, row):
    """The energies of the stable states of one table row."""
    if study == "relax":
        return [row["U_L_GJ"]] if row.get("stable") == 1 else []
    if row.get("stable_energies"):
        return json.loads(row["stable_energies"])
    return []


def count_distinct(energies, rtol=1e-6):
    """Distinct values of ``energies`` (within ``rtol``, relative to max(1, |U|))."""
    return len(distinct((e for e in energies if e is not None), rtol))


def _aggregate(sweep, rows, keys, output):
    """One value of ``output`` per distinct value of the axes ``keys`` over ``rows``:
    ``n_stable`` the distinct stable states, energies the lowest, counts the largest."""
    groups = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in keys), []).append(r)
    dtype = dict(point_study(sweep.point_study).columns).get(output, int)
    vals = {}
    for g, rs in groups.items():
        if output == "n_stable":
            vals[g] = count_distinct([e for r in rs for e in _stable_energies(sweep.point_study,
                                                                              r)])
            continue
        v = [r.get(output) for r in rs if r.get(output) is not None]
        vals[g] = np.nan if not v else (min(v) if dtype is float else max(v))
    return vals


def _label(key):
    from der.studies._base import param_label

    units = {"section.height": " (m)", "section.width": " (m)", "ring.edge_length": " (m)"}
    return param_label(key) + units.get(key, "")


def draw(sweep, ax, x=None, y=None, color=None):
    """:meth:`Sweep.plot`: a map of two axes or an output against one axis."""
    study = sweep.point_study
    shown = [k for k, v in sweep.axes.items() if len(v) > 1 and k != "relax.seed"]
    shown = shown or [k for k in sweep.axes if k != "relax.seed"] or list(sweep.axes)
    x = x or shown[0]
    if y is None:
        rest = [k for k in shown if k != x]
        y = rest[0] if rest else point_study(study).plot
    for k in (x, y, color):
        if k is not None and k in ("hash", "status", "message"):
            raise ValueError(f"{k!r} cannot be drawn")
    if x not in sweep.axes:
        raise ValueError(f"x = {x!r} is not an axis of the sweep ({', '.join(sweep.axes)})")
    rows = [r for r in sweep.rows() if r["status"] in OK]
    if not rows:
        raise ValueError("no point succeeded")
    title = f"{sweep.scene.name}, {study} sweep"
    if y in sweep.axes:
        return _draw_map(sweep, ax, rows, x, y, color, title)
    if y == "windows":
        from der.output.plots import draw_sweep_windows

        param = rows[0].get("path_param", "")
        spec = sweep.scene.with_table("path").path
        ylim = None if {"path.from", "path.to"} & set(sweep.axes) else (
            min(spec.start, spec.stop), max(spec.start, spec.stop))
        return draw_sweep_windows(ax, [r[x] for r in rows],
                                  [json.loads(r["windows"]) for r in rows], _label(x),
                                  f"{_label(param)}: multistability windows, folds",
                                  f"{title}: where two stable states coexist", ylim=ylim,
                                  folds=[json.loads(r["folds"]) for r in rows])
    if y == "n_stable":
        from der.output.plots import draw_sweep_series

        keys = [x] + ([color] if color else [])
        vals = _aggregate(sweep, rows, keys, "n_stable")
        return draw_sweep_series(ax, [g[0] for g in vals], list(vals.values()), _label(x),
                                 "distinct stable states",
                                 [g[1] for g in vals] if color else None, color, title=title)
    from der.output.plots import draw_sweep_series

    return draw_sweep_series(ax, [r[x] for r in rows], [_num(r.get(y)) for r in rows],
                             _label(x), y, [r[color] for r in rows] if color else None, color,
                             [r.get("stable", -1) for r in rows] if study == "relax" else None,
                             title=title)


def _num(v):
    return np.nan if v is None else v


def _draw_map(sweep, ax, rows, x, y, color, title):
    from der.output.plots import draw_sweep_map

    color = color or ("n_stable" if "relax.seed" in sweep.axes and sweep.point_study == "relax"
                      else DEFAULT_COLOR.get(sweep.point_study, "n_stable"))
    vals = _aggregate(sweep, rows, [x, y], color)
    dtype = dict(point_study(sweep.point_study).columns).get(color, int)
    label = {"n_stable": "distinct stable states", "max_stable": "most coexisting stable states",
             "U_L_GJ": "lowest U L/GJ"}.get(color, color)
    return draw_sweep_map(ax, [g[0] for g in vals], [g[1] for g in vals], list(vals.values()),
                          _label(x), _label(y), label, title, integer=dtype is int)
