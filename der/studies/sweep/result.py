"""The :class:`Sweep` result: the grid's points and records as one tidy table (rows, columns,
pandas), its phase diagram and its folder."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from der.studies._base import Result, column, new_axes
from der.studies.sweep.diagram import draw
from der.studies.sweep.folder import SweepFolder, commit_points, finish, summary_head
from der.studies.sweep.points import KEY_COLUMNS, OK, point_study


@dataclass(repr=False)
class Sweep(Result):
    """A sweep: ``axes`` ({key: values}), ``points`` (dicts, grid order), ``hashes`` (each
    point's resolved-scene hash), ``records`` (hash -> the point's record, see
    :func:`run_point`; absent for a point not computed). ``status``: ``"completed"`` (every
    point has its record, failed ones included) or ``"incomplete"``."""

    scene: object
    point_study: str
    axes: dict
    points: list
    hashes: list
    records: dict
    status: str
    message: str
    folder: object = None
    wall_time_s: float = 0.0
    computed: int = 0
    resumed: int = 0
    lost: list = field(default_factory=list)
    finish_s: float = 0.0     # writing the table files and sweep.png at the end
    study = "sweep"

    @property
    def ok(self) -> bool:
        return self.status == "completed"

    @property
    def completed(self) -> bool:
        return self.status == "completed"

    @property
    def failed(self) -> int:
        """Points with a record whose status is not a success (invalid, error, not converged)."""
        return sum(1 for h in set(self.hashes) if h in self.records
                   and self.records[h]["status"] not in OK)

    @property
    def columns(self) -> list:
        return [*self.axes, *KEY_COLUMNS, *(c for c, _ in point_study(self.point_study).columns)]

    def _line(self):
        n = len(self.points)
        return (f"{self.point_study} at {n} points over {', '.join(self.axes)}: {self.status}, "
                f"{self.computed} computed, {self.resumed} resumed, {self.failed} failed, "
                f"{self.wall_time_s:.1f} s")

    def rows(self) -> list:
        """The table as a list of row dicts, grid order (several rows per point for a study
        with one row per state); a point not computed is a row with status ``"missing"``."""
        out = []
        for p, h in zip(self.points, self.hashes):
            rec = self.records.get(h) or {"status": "missing", "message": "not computed",
                                         "rows": []}
            head = {**{k: _cell_value(v) for k, v in p.items()}, "hash": h,
                    "status": rec["status"], "message": rec["message"]}
            for r in rec["rows"] or [{}]:
                out.append({**head, **r})
        return out

    def table(self) -> dict:
        rows = self.rows()
        out = {}
        for k in self.axes:
            out[k] = _axis_column([r[k] for r in rows])
        for k in KEY_COLUMNS:
            out[k] = np.array([r[k] for r in rows], dtype=object)
        for name, dtype in point_study(self.point_study).columns:
            vals = [r.get(name) for r in rows]
            out[name] = (np.array(["" if v is None else v for v in vals], dtype=object)
                         if dtype is str else column(vals, dtype))
        return out

    def plot(self, ax=None, x=None, y=None, color=None):
        """A phase diagram on ``ax``: ``x`` an axis; ``y`` another axis (a map coloured by the
        output ``color``) or an output (against ``x``, one series per value of the axis
        ``color`` if given). Outputs: the study's columns, ``n_stable`` (distinct stable
        states among the points that differ only in ``relax.seed`` or the axes not drawn) and,
        for paths, ``windows`` (the multistability windows in the path parameter against
        ``x``). Defaults: the first axes that vary (``relax.seed`` aside), the study's output."""
        return draw(self, new_axes(ax), x=x, y=y, color=color)

    def save(self, folder) -> Path:
        """Write the sweep folder: every point's file, the table files, summary.json last."""
        out = SweepFolder(folder)
        out.open(summary_head(self))
        commit_points(self, out)
        finish(self, out)
        return Path(folder)


def _cell_value(v):
    """A point's value as a table cell: numbers and strings as they are, lists as JSON."""
    if isinstance(v, (list, tuple, dict)):
        return json.dumps(v)
    return v


def _axis_column(values):
    if all(isinstance(v, bool) for v in values):
        return np.array(values, dtype=int)
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return np.array(values, dtype=int)
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return np.array(values, dtype=float)
    return np.array([str(v) for v in values], dtype=object)
