"""Many scans, one surface each: ``nurbsfit batch`` (:func:`run_batch`).

Every mesh is one independent task, :func:`fit_mesh`: the mesh file's bytes go in, the
output files' bytes and one table row come out, so that the task runs the same in a local
process or on a dask worker of another machine that shares no file system with the client
(the meshes are read and the outputs written by the client, atomically).  The fit is the
``surface`` command's (:func:`nurbsfit.pipeline.surface.reconstruct`, the same keyword
options), with its genetic search in the task's own process (``jobs=1``): a batch is
parallel over meshes, which scales without communication, not inside one search.

* Where: ``scheduler`` (``local:N`` or a scheduler address,
  :func:`nurbsfit.fit.distributed.dask_executor`) runs the meshes as dask tasks (the
  scheduler re-runs a task whose worker died; after its ``allowed-failures`` the mesh is
  marked failed); without it, ``jobs`` local processes (forked, dying with the parent; a
  pool broken by a dead worker is left, and each of its unfinished meshes tried again
  alone in a fresh process, where a second death marks that mesh failed), or this
  process for ``jobs=1``.
* ``OUT/NAME/`` per mesh (``NAME`` the file's stem; stems that repeat get their folder's
  name, then a number), replaced as a whole when the mesh finishes (the new files are
  written into a hidden folder beside it, then swapped in), so a folder holds one
  complete run.
* ``OUT/batch.json`` (:data:`ROW_KEYS` per mesh) is written atomically at the start
  (every mesh ``pending``) and after each mesh, so that it always tells where a running
  or stopped batch stands.
* A failed mesh (an error while reading or fitting it, a dead worker) is a row with
  ``status: "failed"`` and its ``error``; it never stops the others.
* A rerun skips the meshes whose ``OUT/NAME/summary.json`` says ``complete`` (their row
  is taken from it, ``reused: true``); ``force`` fits them again.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import shutil
import tempfile
import time
import uuid
from pathlib import Path

from ..errors import InputError

__all__ = ["collect_meshes", "output_names", "fit_mesh", "run_batch", "ROW_KEYS", "BATCH_FILE", "MAX_ATTEMPTS"]

#: keys of every row of batch.json
ROW_KEYS = ("mesh", "output", "status", "seconds", "n_control_points", "degrees", "rms_distance", "max_distance",
            "error", "reused")
BATCH_FILE = "batch.json"
#: tries of a mesh whose local worker process died: in the pool, then alone in a fresh process
MAX_ATTEMPTS = 2
_SUFFIXES = (".stl", ".obj", ".off", ".ply")


def collect_meshes(inputs) -> list:
    """The mesh files of ``inputs``: files as given, folders expanded to their mesh files (sorted, not recursive).

    Raises
    ------
    InputError
        A path that does not exist, a folder without mesh files, no input at all.
    """
    out, seen = [], set()
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.is_file() and q.suffix.lower() in _SUFFIXES)
            if not found:
                raise InputError(f"folder '{p}' holds no mesh files ({', '.join(_SUFFIXES)}); pass mesh files "
                                 "or folders that hold some")
        elif p.is_file():
            found = [p]
        else:
            raise InputError(f"input '{p}' does not exist; pass mesh files or folders of meshes")
        for q in found:
            key = q.resolve()
            if key not in seen:
                seen.add(key)
                out.append(q)
    if not out:
        raise InputError("no input meshes; pass mesh files or folders of meshes")
    return out


def output_names(paths) -> list:
    """One folder name per mesh: its stem; a stem seen before gets ``PARENT_STEM``, then ``-2``, ``-3``...

    The first mesh of a stem keeps it, so that adding inputs to a rerun does not rename the
    folders of the meshes already done.
    """
    out, used = [], set()
    for p in (Path(q) for q in paths):
        n = p.stem.lstrip(".") or "mesh"
        if n in used or n == BATCH_FILE:
            n = f"{p.parent.name.lstrip('.') or 'mesh'}_{n}"
        base, k = n, 1
        while n in used or n == BATCH_FILE:
            k += 1
            n = f"{base}-{k}"
        used.add(n)
        out.append(n)
    return out


def _row(mesh, name, **kw) -> dict:
    row = dict.fromkeys(ROW_KEYS)
    row.update(mesh=str(mesh), output=name, status="pending", reused=False)
    row.update(kw)
    return row


def _row_from_summary(mesh, name, s, seconds=None) -> dict:
    return _row(mesh, name, status="done", seconds=s.get("seconds") if seconds is None else seconds,
                n_control_points=s.get("n_control_points"), degrees=s.get("degrees"),
                rms_distance=s.get("rms_distance"), max_distance=s.get("max_distance"))


def fit_mesh(mesh_name: str, data: bytes, options: dict, weld_tol: float = 1e-9) -> dict:
    """Fit one mesh given as bytes (the task of a batch; runs in any process).

    Parameters
    ----------
    mesh_name : str
        The input's path as given (its suffix picks the reader; shown in the summary).
    data : bytes
        The file's contents.
    options : dict
        Keyword options of :func:`nurbsfit.pipeline.surface.reconstruct`
        (:func:`nurbsfit.commands.surface.fit_options`).
    weld_tol : float

    Returns
    -------
    dict
        ``row`` (:data:`ROW_KEYS`, ``status`` "done" or "failed" with ``error``),
        ``files`` ({name: bytes} of the output folder), ``warnings`` (distinct messages).
    """
    import warnings

    from ..errors import NurbsfitError

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="nurbsfit-batch-") as tmp, warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        src = Path(tmp) / (Path(mesh_name).name or "input")  # the reader's messages name the input's file
        try:
            from ..commands._common import check_memory
            from ..mesh import read_mesh
            from .surface import reconstruct

            from ..io.points import is_point_file

            src.write_bytes(data)
            check_memory(src)
            out = Path(tmp) / "out"
            opts = dict(options)
            outliers = opts.pop("outliers", "auto")  # of a raw point cloud only
            if is_point_file(src):  # a point cloud given as a file: as `surface CLOUD` does (issue 17)
                from ..io.points import read_points
                from .points import reconstruct_points

                run = reconstruct_points(read_points(src), out, outliers=outliers, **opts)
            else:
                mesh, info = read_mesh(src, weld_tol=weld_tol, return_info=True)
                repairs = {"welded_vertices": info.welded_vertices, "duplicate_faces_removed": info.duplicate_faces,
                           "collapsed_faces_removed": info.collapsed_faces,
                           "unreferenced_vertices_removed": info.unreferenced_vertices}
                run = reconstruct(mesh, out, input_name=mesh_name, repairs=repairs, **opts)
            files = {p.name: p.read_bytes() for p in sorted(out.iterdir()) if p.is_file() and
                     not p.name.startswith(".")}
            row = _row_from_summary(mesh_name, None, run.summary, seconds=time.perf_counter() - t0)
        except KeyboardInterrupt:
            raise
        except NurbsfitError as exc:
            files, row = {}, _row(mesh_name, None, status="failed", seconds=time.perf_counter() - t0,
                                  error=" ".join(str(exc).replace(str(src), mesh_name).split()))
        except Exception as exc:  # noqa: BLE001 - a bug or a crash on this mesh; the batch goes on
            files, row = {}, _row(mesh_name, None, status="failed", seconds=time.perf_counter() - t0,
                                  error=f"internal error ({type(exc).__name__}: {exc})")
        msgs = list(dict.fromkeys(str(w.message) for w in rec))
    return {"row": row, "files": files, "warnings": msgs}


def _install(out: Path, name: str, files: dict) -> None:
    """Make ``out/name`` hold exactly ``files``: written into a hidden folder, then swapped in."""
    tmp = out / f".{name}.{uuid.uuid4().hex[:8]}.tmp"
    tmp.mkdir(parents=True)
    try:
        for fname, data in files.items():
            with open(tmp / fname, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
        dest = out / name
        old = None
        if dest.exists():
            old = out / f".{name}.{uuid.uuid4().hex[:8]}.old"
            os.replace(dest, old)
        os.replace(tmp, dest)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def _done_before(out: Path, name: str):
    import json

    try:
        s = json.loads((out / name / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    return s if isinstance(s, dict) and s.get("status") == "complete" else None


def run_batch(meshes, out, options: dict, *, scheduler: str | None = None, jobs: int | None = None,
              force: bool = False, quiet: bool = True, weld_tol: float = 1e-9, on_row=None,
              executor=None) -> dict:
    """Fit every mesh of ``meshes`` into ``out/NAME/`` and keep ``out/batch.json`` (module docstring).

    Parameters
    ----------
    meshes : list of path
        Mesh files (:func:`collect_meshes`).
    out : path
        The batch folder.
    options : dict
        Keyword options of :func:`~nurbsfit.pipeline.surface.reconstruct` (``jobs`` and
        ``quiet`` are replaced: each mesh's search runs in its task's process, silently).
    scheduler : str, optional
        ``local:N`` or a dask scheduler address: the meshes are dask tasks.
    jobs : int, optional
        Without ``scheduler``: meshes fitted at once in local processes (default: the
        cores; 1: in this process).
    force : bool
        Fit the meshes already done by an earlier run again.
    quiet : bool
        No progress bar.
    weld_tol : float
        As for :func:`nurbsfit.mesh.read_mesh`.
    on_row : callable, optional
        ``on_row(row)`` after each mesh (e.g. to print failures).
    executor : DaskExecutor, optional
        An open :class:`~nurbsfit.fit.distributed.DaskExecutor` to run the meshes on (instead of
        ``scheduler``; left open).

    Returns
    -------
    dict
        The contents of ``batch.json``: ``meshes`` (rows), ``n_done``, ``n_failed``, ...
    """
    from .. import __version__
    from .._atomic import write_json
    from .._progress import progress

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    meshes = [Path(m) for m in meshes]
    names = output_names(meshes)
    opts = {**options, "jobs": 1, "quiet": True}
    rows, todo = [], []
    for i, (m, n) in enumerate(zip(meshes, names)):
        prev = None if force else _done_before(out, n)
        if prev is not None:
            rows.append({**_row_from_summary(m, n, prev), "reused": True})
        else:
            rows.append(_row(m, n))
            todo.append(i)
    if executor is not None and scheduler is None:
        scheduler = getattr(executor.client.scheduler, "address", "dask")
    where = (f"dask {scheduler}" if scheduler else
             f"{max(1, min(jobs or os.cpu_count() or 1, len(todo) or 1))} local process(es)")
    table = {"version": __version__, "where": where, "options": {k: v for k, v in opts.items() if k != "quiet"},
             "meshes": rows}

    def save():
        table["n_meshes"] = len(rows)
        table["n_done"] = sum(r["status"] == "done" for r in rows)
        table["n_failed"] = sum(r["status"] == "failed" for r in rows)
        table["n_pending"] = sum(r["status"] == "pending" for r in rows)
        write_json(out / BATCH_FILE, table)

    save()

    def finish(i, result):
        row = dict(result["row"])
        row.update(mesh=str(meshes[i]), output=names[i])
        if row["status"] == "done":
            try:
                _install(out, names[i], result["files"])
            except OSError as exc:
                row.update(status="failed", error=f"cannot write {out / names[i]}: {exc}")
        if result.get("warnings"):
            row["warnings"] = result["warnings"]
        rows[i] = row
        save()
        bar.update(1)
        bar.set_postfix_str(f"failed {table['n_failed']}")
        if on_row is not None:
            on_row(row)

    def failed(i, msg):
        finish(i, {"row": _row(meshes[i], names[i], status="failed", error=msg), "files": {}})

    with progress(len(todo), desc="batch", quiet=quiet, unit="mesh") as bar:
        if todo and scheduler:
            _on_dask(executor or scheduler, todo, meshes, opts, weld_tol, finish, failed)
        elif todo:
            n = max(1, min(jobs or os.cpu_count() or 1, len(todo)))
            if n == 1:
                for i in todo:
                    finish(i, fit_mesh(str(meshes[i]), meshes[i].read_bytes(), opts, weld_tol))
            else:
                _on_processes(n, todo, meshes, opts, weld_tol, finish, failed)
    return table


def _on_processes(n, todo, meshes, opts, weld_tol, finish, failed):
    """Fit ``todo`` on ``n`` forked processes; a pool broken by a dead worker: its unfinished meshes again, alone."""
    import multiprocessing as mp

    from .._signals import init_pool_worker
    from ..fit.search import _SINGLE_THREAD_ENV, _env

    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")

    def run_pool(indices, workers):
        with _env(_SINGLE_THREAD_ENV):
            pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=init_pool_worker,
                                          initargs=(os.getpid(),))
        broken = []
        try:
            futs = {}
            for i in indices:
                try:
                    futs[pool.submit(fit_mesh, str(meshes[i]), meshes[i].read_bytes(), opts, weld_tol)] = i
                except cf.process.BrokenProcessPool:
                    # a worker died while the rest were being submitted: those get their second try
                    broken.append(i)
            for f in cf.as_completed(futs):
                try:
                    res = f.result()
                except cf.process.BrokenProcessPool:
                    broken.append(futs[f])
                    continue
                finish(futs[f], res)
        except BaseException:
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                proc.terminate()
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown(wait=True)
        return sorted(broken)

    # a dead worker breaks the whole pool: which mesh killed it is unknown, so each unfinished
    # mesh gets a second try alone in a fresh process, where a death is its own
    for i in run_pool(todo, min(n, len(todo))):
        if run_pool([i], 1):
            failed(i, f"the worker process fitting this mesh died ({MAX_ATTEMPTS} tries, the last alone; out of "
                      "memory?); fit it alone with `nurbsfit surface` to see why")


def _on_dask(scheduler, todo, meshes, opts, weld_tol, finish, failed):
    import contextlib

    from ..fit.distributed import dask_executor

    with (dask_executor(scheduler) if isinstance(scheduler, str) else contextlib.nullcontext(scheduler)) as ex:
        from distributed import as_completed

        client = ex.client
        token = uuid.uuid4().hex[:8]
        futs = {}
        for i in todo:
            f = client.submit(fit_mesh, str(meshes[i]), meshes[i].read_bytes(), opts, weld_tol, pure=False,
                              key=f"nurbsfit-mesh-{token}-{i}")
            futs[f.key] = (i, f)
        try:
            with client.as_current():
                for f in as_completed([f for _, f in futs.values()]):
                    i = futs[f.key][0]
                    if f.status == "finished":
                        finish(i, f.result())
                    else:
                        exc = f.exception() if f.status == "error" else None
                        failed(i, f"the dask task failed ({type(exc).__name__ if exc else f.status}: {exc}); "
                                  "the worker may have died (out of memory?)")
        except BaseException:
            client.cancel([f for _, f in futs.values()])
            raise
