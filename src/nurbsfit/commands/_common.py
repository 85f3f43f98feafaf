"""Helpers shared by the sub-commands."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from ..errors import InputError


def output_dir(args, default: str) -> Path:
    """The output folder of a command (``-o``).

    It is created here, for its lock (:func:`lock_output`), and removed again if the run
    fails before writing anything, so that bad input leaves nothing behind, not even an
    empty folder.  The folder is locked for the command's run (:func:`lock_output`): a second run writing
    the same folder at once is refused, so the folder ends with one complete set of files.
    """
    out = Path(args.output or default)
    if out.exists() and not out.is_dir():
        raise InputError(f"output '{out}' exists and is not a folder; pass another -o/--output DIR")
    release = lock_output(out)
    if hasattr(args, "_cleanup"):
        args._cleanup.append(release)
    else:
        args._cleanup = [release]
    return out


LOCK_NAME = ".nurbsfit.lock"


def lock_output(out: Path):
    """Lock the output folder ``out`` for this process; return the function that releases it.

    ``out/.nurbsfit.lock`` is held with ``flock`` (released by the kernel however the process
    ends, SIGKILL included) and removed on release; a folder created here and left empty
    (the run failed before writing) is removed too.  Without ``fcntl`` (Windows): no lock.

    Raises
    ------
    InputError
        Another process holds the lock (exit 2; the message says what to do).
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        return lambda: None
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    path = out / LOCK_NAME
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            if created:
                _remove_if_empty(out)
            raise InputError(f"output folder '{out}' is being written by another nurbsfit run; wait for it to "
                             "finish or pass another -o/--output DIR") from None
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:  # the other run removed it between our open and flock
            same = False
        if same:
            break
        os.close(fd)
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())

    def release():
        try:
            os.unlink(path)
        except FileNotFoundError:
            pass
        os.close(fd)
        if created:
            _remove_if_empty(out)

    return release


def _remove_if_empty(folder: Path) -> None:
    try:
        folder.rmdir()
    except OSError:
        pass


def say(args, *lines: str) -> None:
    """Print a summary line unless ``--quiet``."""
    if not getattr(args, "quiet", False):
        for line in lines:
            print(line, file=sys.stdout)


def smoothing_option(text):
    """``--smoothing``: 'paper', 'uniform' or a number >= 0 (argparse type of ``surface``, ``demo``, ``patches``)."""
    if text in ("paper", "uniform"):
        return text
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'paper', 'uniform' or a number >= 0, got {text!r}") from None
    if not v >= 0:
        raise argparse.ArgumentTypeError(f"expected 'paper', 'uniform' or a number >= 0, got {text!r}")
    return v



#: mesh files whose size bounds the triangle count (:func:`nurbsfit.mesh.memory.triangles_in_file`)
MESH_SUFFIXES = (".stl", ".obj", ".off", ".ply")


def check_memory(path) -> None:
    """Refuse up front, before reading, a mesh file whose fit would not fit in memory.

    :func:`nurbsfit.mesh.memory.require_memory_for_file` (an :class:`InputError` with the
    estimate and the memory available); other files and missing ones are left to the reader.
    """
    from ..mesh.memory import require_memory_for_file

    p = Path(path)
    if p.suffix.lower() in MESH_SUFFIXES and p.is_file():
        require_memory_for_file(p)


def add_weld_option(p, *, what: str = "vertices") -> None:
    """``--weld-tol TOL`` of every command that reads meshes (:func:`nurbsfit.mesh.read_mesh`'s ``weld_tol``)."""
    p.add_argument("--weld-tol", type=float, default=1e-9, metavar="TOL",
                   help=f"weld {what} closer than TOL times the bounding-box diagonal (default 1e-9)")


def add_scheduler_option(p, *, what: str = "evaluate the genetic search's population") -> None:
    """``--scheduler ADDRESS|local:N`` (default ``$NURBSFIT_SCHEDULER``): ``what`` on dask.distributed."""
    p.add_argument("--scheduler", default=None, metavar="ADDRESS|local:N",
                   help=f"{what} on a dask.distributed cluster: the address of a running scheduler "
                        "(tcp://HOST:8786) or local:N (start N local worker processes); default "
                        "$NURBSFIT_SCHEDULER, else local processes (needs the extra: pip install 'nurbsfit[dist]')")


def scheduler_of(args):
    """The ``--scheduler`` value (or ``$NURBSFIT_SCHEDULER``), checked up front: None to run locally.

    Raises
    ------
    MissingDependencyError
        dask.distributed is not installed (extra ``dist``).
    InputError
        A malformed ``local:N``.
    """
    from ..fit.distributed import parse_scheduler, require_dask, resolve_scheduler

    sched = resolve_scheduler(getattr(args, "scheduler", None))
    if sched is not None:
        require_dask()
        parse_scheduler(sched)
    return sched
