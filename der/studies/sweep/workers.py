"""Running a sweep's points: the per-point function :func:`run_point` (picklable, plain
dicts in and out), the warm-up of the kernels, and execution in the calling process, any
``concurrent.futures.Executor``, a warmed local process pool or a Dask cluster."""
from __future__ import annotations

import importlib
import math
import os
import time
import warnings

from der.studies.sweep.points import relax_rows


def _resolve(target: str):
    mod, _, fn = target.partition(":")
    return getattr(importlib.import_module(mod), fn)


def run_point(task: dict) -> dict:
    """Compute one point (the function a worker runs): ``task`` holds the point's resolved
    scene ``data``, its ``name`` and ``source``, ``hash``, ``study`` and ``target``. Returns the
    point's record (plain values): hash, study, status, message, rows, warnings, seconds. A
    study's exception is a record with status ``"error"``, never an exception."""
    t0 = time.perf_counter()
    caught = []
    try:
        from der.scene.parse import scene_from_dict

        scene = scene_from_dict(task["data"], task["name"], task["source"])
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            status, message, rows = _resolve(task["target"])(scene)
    except Exception as e:  # noqa: BLE001 - a failed point is a row, not the end of the sweep
        status, message, rows = "error", f"{type(e).__name__}: {' '.join(str(e).split())}", []
    return {"hash": task["hash"], "study": task["study"], "status": status,
            "message": message, "rows": [_plain(r) for r in rows],
            "warnings": [" ".join(str(w.message).split()) for w in caught],
            "seconds": time.perf_counter() - t0}


def _plain(row):
    out = {}
    for k, v in row.items():
        if hasattr(v, "item"):
            v = v.item()
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        out[k] = v
    return out


def warm(study="relax"):
    """Compile (or load from numba's cache) the kernels a point of ``study`` uses: a tiny
    relaxation, and for paths a tiny continuation. Run in the parent before the pool starts
    (so the cache is written once) and in each worker as it starts."""
    from der.scene import load_scene

    text = ("[ring]\nsides = 4\nedge_length = 0.2\n[section]\nwidth = 2e-3\nheight = 5e-4\n"
            "[material]\nE = 2e11\nnu = 0.3\n[curvature]\nout_of_plane = 0.3\n[mesh]\n"
            "nodes_per_edge = 12\n[output]\nvtk = false\n")
    scene = load_scene(text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        relax_rows(scene)
        if study in ("path", "bend"):
            from der.studies import path

            path.compute(scene, progress=False, start=0.0, stop=0.02)


_BLAS_LIMIT = []  # a worker's one-thread BLAS limit, kept for the worker's life


def _worker_init(study):
    import signal

    from threadpoolctl import threadpool_limits

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    # the pool already has a process per core: a BLAS pool per worker would oversubscribe them
    _BLAS_LIMIT.append(threadpool_limits(1))
    warm(study)


# ------------------------------------------------------------------------------ execution

def _local_pool(workers, study):
    """A process pool on ``workers`` (default all) cores, each worker warmed by
    :func:`warm`. Workers are forked where the platform allows it (Linux: they start with the
    parent's compiled kernels), spawned elsewhere (they load numba's cache)."""
    import multiprocessing as mp
    import sys
    from concurrent.futures import ProcessPoolExecutor

    method = "fork" if sys.platform.startswith("linux") else "spawn"
    return ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1,
                               mp_context=mp.get_context(method), initializer=_worker_init,
                               initargs=(study,))


def _collect(futures, as_completed, on_record, on_lost):
    """Every finished future's record to ``on_record``; an infrastructure failure (a killed
    worker, a lost connection: the future raises) to ``on_lost`` (the point stays missing)."""
    for fut in as_completed(list(futures)):
        try:
            rec = fut.result()
        except Exception as e:  # noqa: BLE001 - the point is not computed, the sweep goes on
            on_lost(futures[fut], e)
            continue
        on_record(rec)


def connect(address):
    """A ``dask.distributed.Client`` of the scheduler at ``address`` (SceneError naming
    ``--scheduler`` when Dask is missing or the scheduler cannot be reached)."""
    from der.scene import SceneError

    try:
        from dask.distributed import Client
    except ImportError:
        raise SceneError("needs Dask: pip install -e '.[dask]'", "--scheduler", None,
                         address) from None
    try:
        return Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as e:
        raise SceneError(f"cannot reach the Dask scheduler: {' '.join(str(e).split())}",
                         "--scheduler", None, address) from None


def _run_dask(client, tasks, study, on_record, on_lost):
    from dask.distributed import as_completed

    futures = {}
    try:
        client.run(warm, study.name)
        token = os.urandom(4).hex()
        futures = {client.submit(run_point, t, key=f"der-{study.name}-{t['hash']}-{token}",
                                 pure=False): t["hash"] for t in tasks}
        _collect(futures, as_completed, on_record, on_lost)
    except BaseException:
        for f in futures:
            f.cancel()
        raise
    finally:
        client.close()


def execute(tasks, study, on_record, on_lost, executor=None, workers=None, scheduler=None):
    """Run ``tasks`` (see :func:`run_point`) in the calling process (``workers=1``), in
    ``executor`` (any ``concurrent.futures.Executor``), on the Dask scheduler at ``scheduler``
    (an address, or a client from :func:`connect`, closed at the end), or in a warmed local
    process pool (default, all cores)."""
    if scheduler is not None:
        client = connect(scheduler) if isinstance(scheduler, str) else scheduler
        if not tasks:
            return client.close()
        return _run_dask(client, tasks, study, on_record, on_lost)
    if not tasks:
        return
    if executor is None and workers == 1:
        warm(study.name)
        for t in tasks:
            on_record(run_point(t))
        return
    from concurrent.futures import as_completed

    warm(study.name)  # compile once in the parent: the workers inherit or load the cache
    own = executor is None
    pool = _local_pool(workers, study.name) if own else executor
    futures = {}
    try:
        futures = {pool.submit(run_point, t): t["hash"] for t in tasks}
        _collect(futures, as_completed, on_record, on_lost)
    except BaseException:
        for f in futures:
            f.cancel()
        if own:
            pool.shutdown(wait=False, cancel_futures=True)
        raise
    if own:
        pool.shutdown()
