"""The incremental sweep folder (:class:`SweepFolder`: ``summary.json`` first, one
``points/<hash>-<study>.json`` per finished point) and its final files (the table as
``sweep.csv`` and ``sweep.parquet``, ``sweep.png``, ``summary.json`` last)."""
from __future__ import annotations

import json
import os
from pathlib import Path

from der.studies._base import cells, log, provenance


# ------------------------------------------------------------------------------ the folder

def _atomic_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def _json_text(obj) -> str:
    from der.output.results import _jsonable

    return json.dumps(_jsonable(obj, "", []), indent=1, allow_nan=False) + "\n"


class SweepFolder:
    """The incremental sweep folder: ``summary.json`` (``complete`` false until the end),
    ``points/<hash>-<study>.json`` one per finished point, then the table files."""

    FINAL = ("sweep.csv", "sweep.parquet", "sweep.png")

    def __init__(self, path, resume=False):
        self.path = Path(path)
        self.points = self.path / "points"
        self.resume = resume

    def open(self, head: dict) -> None:
        """Start (or, with resume, continue) the sweep: ``summary.json`` says incomplete before
        any point is written; a fresh start empties a previous sweep folder."""
        import shutil

        from der.output.results import check_replaceable

        check_replaceable(self.path)
        if self.path.exists() and not self.resume:
            old = self.path.with_name(f".{self.path.name}.old-{os.getpid()}")
            os.replace(self.path, old)
            shutil.rmtree(old, ignore_errors=True)
        self.points.mkdir(parents=True, exist_ok=True)
        for tmp in self.points.glob(".*.tmp-*"):  # a point being written when it was killed
            tmp.unlink(missing_ok=True)
        self.write_summary({**head, "complete": False})
        for name in self.FINAL:
            (self.path / name).unlink(missing_ok=True)

    def write_summary(self, summary: dict) -> None:
        _atomic_text(self.path / "summary.json", _json_text(summary))

    def _file(self, h, study):
        return self.points / f"{h}-{study}.json"

    def load(self, h, study):
        """The committed record of point ``h`` or None."""
        f = self._file(h, study)
        if not f.is_file():
            return None
        try:
            return json.loads(f.read_text())
        except (OSError, json.JSONDecodeError):  # pragma: no cover - replaced whole, never torn
            return None

    def commit(self, record: dict) -> None:
        """One finished point, atomically (temp file + os.replace)."""
        _atomic_text(self._file(record["hash"], record["study"]), _json_text(record))


def commit_points(sweep, folder: SweepFolder) -> None:
    """Every computed point of ``sweep`` into ``folder`` (grid order, each point once)."""
    for h in dict.fromkeys(sweep.hashes):
        if h in sweep.records:
            folder.commit(sweep.records[h])


def summary_head(sweep) -> dict:
    return {**provenance(), "study": "sweep", "point_study": sweep.point_study,
            "scene_name": sweep.scene.name, "scene": sweep.scene.data,
            "axes": sweep.axes, "n_points": len(sweep.points),
            "n_distinct_scenes": len(set(sweep.hashes))}


def finish(sweep, out: SweepFolder) -> dict:
    """The table files and the final summary.json (written last) of ``sweep`` in ``out``;
    an incomplete sweep (interrupted, points lost) gets its summary only, ``complete: false``:
    its points are in ``points/``, and the table files are written when it is completed."""
    cols, files = sweep.columns, []
    if sweep.completed:
        files = _table_files(sweep, out)
    summary = {**summary_head(sweep), "complete": sweep.completed, "status": sweep.status,
               "message": sweep.message, "computed": sweep.computed, "resumed": sweep.resumed,
               "failed": sweep.failed, "lost": len(sweep.lost), "wall_time_s": sweep.wall_time_s,
               "columns": cols, "files": files}
    out.write_summary(summary)
    return summary


def _table_files(sweep, out):
    t = sweep.table()
    cols = list(t)
    files = ["sweep.csv"]
    tmp = out.path / ".sweep.csv.tmp"
    from der.output.results import Folder

    Folder(out.path).write_csv(tmp.name, cols, zip(*(cells(t[c]) for c in cols)))
    os.replace(tmp, out.path / "sweep.csv")
    try:
        import pandas  # noqa: F401
        import pyarrow  # noqa: F401
    except ImportError:
        log.info("sweep.parquet not written: pandas and pyarrow are needed (pip install "
                 "'der[tables]')")
    else:
        tmp = out.path / ".sweep.parquet.tmp"
        sweep.to_pandas().to_parquet(tmp, index=False)
        os.replace(tmp, out.path / "sweep.parquet")
        files.append("sweep.parquet")
    try:
        from der.output.plots import plot_on_new_figure

        plot_on_new_figure(lambda ax: sweep.plot(ax), out.path / "sweep.png")
        files.append("sweep.png")
    except ValueError as e:  # nothing to draw (e.g. every point failed)
        log.info("sweep.png not drawn: %s", e)
    return files
