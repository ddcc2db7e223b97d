"""Design-space sweeps: one study at every point of a grid of scene keys, into one tidy table.

A grid is the product of its axes (``{key: [values]}``); each point is the scene
``scene.with_values(point)`` with VTK and renders off. The points run in a process pool on all
cores (:class:`concurrent.futures.ProcessPoolExecutor`, warmed: numba compiled in the parent
first, loaded in each worker), in any ``concurrent.futures.Executor`` given, or on a Dask
cluster (``scheduler="tcp://HOST:PORT"``). The per-point function :func:`run_point` is a plain
module-level function of the point's resolved scene data (a dict), returning a plain record.

The sweep folder (default ``results/<scene>-sweep/``) is written incrementally, not by the
atomic ResultsWriter: ``summary.json`` first (``"complete": false``), then one
``points/<hash>-<study>.json`` per finished point (temp file + ``os.replace``, so a point is
there whole or not at all), and at the end ``sweep.csv``, ``sweep.parquet`` (with pyarrow),
``sweep.png`` and ``summary.json`` again with ``"complete": true``, written last. An
interrupted sweep keeps every finished point and its summary says ``complete: false``;
``resume=True`` computes only the points that have no file.

The point studies are a registry (:data:`STUDIES`, :func:`register`): ``relax``, ``path`` and
``bend`` here; a study module ``der.studies.NAME`` that defines ``SWEEP`` (a
:class:`PointStudy`) is registered when first asked for (one row per stable state for
``states``).
"""
from __future__ import annotations

import time
from pathlib import Path

from der.studies._base import counter, log
from der.studies.sweep.diagram import DEFAULT_COLOR, count_distinct, draw
from der.studies.sweep.workers import connect, execute, run_point, warm
from der.studies.sweep.folder import SweepFolder, commit_points, finish, summary_head
from der.studies.sweep.grid import (SWEEP_OFF, grid_axes, parse_grid, parse_values, points_of,
                                    scene_hash)
from der.studies.sweep.grid import _base_scene, _task
from der.studies.sweep.points import (KEY_COLUMNS, OK, STUDIES, PointStudy, bend_rows,
                                      multistability_windows, path_rows, point_study, register,
                                      relax_rows)
from der.studies.sweep.result import Sweep

__all__ = ["DEFAULT_COLOR", "FOLDER", "KEY_COLUMNS", "OK", "STUDIES", "SWEEP_OFF", "PointStudy",
           "Sweep", "SweepFolder", "bend_rows", "compute", "connect", "count_distinct", "draw",
           "execute", "finish", "grid_axes", "line", "multistability_windows", "parse_grid",
           "parse_values", "path_rows", "point_study", "points_of", "register", "relax_rows",
           "run_point", "scene_hash", "summary_head", "warm", "write"]

TABLES = ()          # never run by ``der run``: ``der sweep`` / ``der.sweep``
FOLDER = "sweep"


# ------------------------------------------------------------------------------ the study

def compute(scene, grid, study="relax", executor=None, workers=None, scheduler=None,
            progress=None, out=None, resume=False) -> Sweep:
    """Run ``study`` at every point of ``grid`` (see the module docstring). ``out``: the sweep
    folder, written point by point (None: nothing is written until ``save``); ``resume``: keep
    the points already in ``out`` and compute only the missing ones."""
    st = point_study(study)
    axes = grid_axes(grid)
    t0 = time.perf_counter()
    base = _base_scene(scene, axes)
    pts = points_of(axes)
    prepared = [_task(base, p, st) for p in pts]
    sw = Sweep(scene=base, point_study=st.name, axes=axes, points=pts,
               hashes=[h for h, _, _ in prepared], records={}, status="incomplete", message="",
               folder=None if out is None else Path(out))
    if isinstance(scheduler, str):
        scheduler = connect(scheduler)  # before anything is written: a bad address writes nothing
    folder = None if out is None else SweepFolder(out, resume)
    if folder is not None:
        folder.open(summary_head(sw))
    todo = _queue(sw, folder, prepared, resume)
    bar = counter(progress, len(todo), f"{scene.name} sweep ({st.name})", "point")

    def on_record(rec):
        _record(sw, folder, rec)
        sw.computed += 1
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"{sw.failed} failed", refresh=False)

    def on_lost(h, e):
        sw.lost.append((h, f"{type(e).__name__}: {e}"))
        (log.info if len(sw.lost) > 1 else log.warning)(
            "%s: point %s not computed (%s: %s)", scene.name, h, type(e).__name__, e)

    try:
        execute(todo, st, on_record, on_lost, executor, workers, scheduler)
    except BaseException:
        sw.message = "interrupted"
        sw.wall_time_s = time.perf_counter() - t0
        if folder is not None:
            finish(sw, folder)
        raise
    finally:
        if bar is not None:
            bar.close()
    _conclude(sw, folder, t0)
    log.info("%s: sweep %s", scene.name, sw._line())
    return sw


def _queue(sw, folder, prepared, resume) -> list:
    """The tasks still to run: each distinct point once, those already in the folder (with
    ``resume``) and the invalid ones recorded instead."""
    todo, queued = [], set()
    for h, task, bad in prepared:
        if h in sw.records or h in queued:
            continue
        rec = folder.load(h, sw.point_study) if folder is not None and resume else None
        if rec is not None:
            sw.records[h] = rec
            sw.resumed += 1
        elif bad is not None:
            _record(sw, folder, bad)
        else:
            todo.append(task)
            queued.add(h)
    return todo


def _conclude(sw, folder, t0) -> None:
    """The sweep's status, message and times once its points have run; its final files."""
    missing = len(set(sw.hashes) - set(sw.records))
    sw.status = "completed" if not missing else "incomplete"
    sw.message = (f"{sw.failed} of {len(set(sw.hashes))} points failed" if not missing else
                  f"{missing} points not computed ({sw.lost[0][1] if sw.lost else 'lost'}); "
                  "run again with resume (--resume) to compute them")
    sw.wall_time_s = time.perf_counter() - t0
    if folder is not None:
        t1 = time.perf_counter()
        finish(sw, folder)
        sw.finish_s = time.perf_counter() - t1
        sw.wall_time_s += sw.finish_s


def _record(sw, folder, rec):
    sw.records[rec["hash"]] = rec
    if folder is not None:
        folder.commit(rec)


def write(sweep, out) -> dict:
    """The sweep's files into the open folder ``out`` (its points, the table, the plot)."""
    folder = SweepFolder(out.path, resume=True)
    folder.points.mkdir(parents=True, exist_ok=True)
    commit_points(sweep, folder)
    return finish(sweep, folder)


def line(sweep) -> str:
    where = f", {sweep.folder}" if sweep.folder is not None else ""
    return f"{sweep.scene.name}: sweep {sweep._line()}{where}"
