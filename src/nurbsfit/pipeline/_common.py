"""Helpers of the orchestration layer: pictures that may be skipped, format writing."""

from __future__ import annotations

import warnings
from contextvars import ContextVar
from pathlib import Path

from ..errors import MissingDependencyError, NurbsfitWarning

__all__ = ["Pictures", "draw", "write_interchange", "start_interchange"]

#: the Pictures contexts entered (innermost last)
_ACTIVE: ContextVar[tuple] = ContextVar("nurbsfit_pictures", default=())


class Pictures:
    """Draw the PNGs of one run; without matplotlib skip them and warn once.

    Use as a context manager; :meth:`draw` (or the module function :func:`draw`
    inside the context) calls a :mod:`nurbsfit.report` function and returns its path,
    or ``None`` when the picture was skipped because an optional dependency is
    missing.  On leaving the context one :class:`NurbsfitWarning` names every skipped
    picture and the extra to install.
    """

    def __init__(self):
        self.skipped: list[str] = []
        self.error: MissingDependencyError | None = None
        self._token = None
        self._started: list = []  # the handles of :meth:`start`, stopped on leaving if not collected
        self._pending: dict = {}  # (func, path) -> handle of :meth:`start`, collected by :meth:`draw`

    def __enter__(self):
        self._token = _ACTIVE.set(_ACTIVE.get() + (self,))
        return self

    def draw(self, func, *args, **kwargs):
        """``func(*args, **kwargs)``: a :mod:`nurbsfit.report` function, the path its last positional argument.

        Where :meth:`start` began the same ``func`` for the same path, its result is collected
        instead (the caller started it with the same arguments).
        """
        handle = self._pending.pop((func, str(args[-1])), None) if args else None
        if handle is not None:
            return handle.result()
        try:
            return func(*args, **kwargs)
        except MissingDependencyError as exc:
            self.skipped.append(Path(str(args[-1])).name)
            self.error = exc
            return None

    def start(self, func, *args, **kwargs):
        """:meth:`draw` in a forked child process, so that the picture overlaps the caller's next
        steps (one core each); ``.result()`` of the handle returned gives what :meth:`draw`
        returns (the path, or None where it was skipped) and re-raises the drawing's error,
        ``.cancel()`` stops it.  Inline at ``.result()`` where :func:`start_interchange` would
        not fork (no ``os.fork``, other non-daemon threads running).  The PNG is the same bytes
        either way (same code, same input; written atomically by the child).  A later
        :meth:`draw` (or module :func:`draw`) of the same ``func`` and path collects it, so that
        code that draws a picture needs no change to have it started earlier.  A child whose
        result was not collected when the context is left (an error, an interrupt) is stopped."""
        handle = _ForkedDraw(self, func, args, kwargs) if _can_fork() else _InlineDraw(self, func, args, kwargs)
        self._started.append(handle)
        self._pending[(func, str(args[-1]))] = handle
        return handle

    def __exit__(self, exc_type, exc, tb):
        for handle in self._started:
            handle.cancel()
        self._started.clear()
        self._pending.clear()
        _ACTIVE.reset(self._token)
        if self.skipped and exc_type is None:
            warnings.warn(f"skipped {', '.join(self.skipped)}: {self.error}", NurbsfitWarning, stacklevel=2)
        return False


def draw(func, *args, **kwargs):
    """Draw a picture in the innermost :class:`Pictures` context (skipped there without matplotlib).

    Outside any context this is ``func(*args, **kwargs)``: a missing matplotlib raises
    :class:`~nurbsfit.errors.MissingDependencyError`.
    """
    active = _ACTIVE.get()
    return active[-1].draw(func, *args, **kwargs) if active else func(*args, **kwargs)


def write_interchange(obj, out, stem: str, formats, *, skip=("json", "vtk")):
    """The interchange formats asked for (``--formats``) beside the native outputs.

    Parameters
    ----------
    obj : surface, multipatch or volume
    out : folder
    stem : file stem (``surface``, ``volume``)
    formats : None (the default set: what is installed, saying what is not), "" (none)
        or a comma-separated list / sequence of format names (:data:`nurbsfit.io.FORMATS`)
    skip : names already written by the caller

    Returns
    -------
    (list of written paths, list of notes)
    """
    if formats == "":
        return [], []
    from ..io import write_formats
    from ..io.cad import have_ocp
    from ..io.formats import _CAD_NOTE, parse_formats

    notes = []
    names = [n for n in parse_formats(formats) if n not in skip]
    if formats is None and not have_ocp():  # default: what is installed, and say what is not
        names = [n for n in names if n not in ("step", "iges")]
        notes.append(_CAD_NOTE)
    if not names:
        return [], notes
    written, more = write_formats(obj, out, stem, names)
    return list(written), notes + list(more)


class _Inline:
    """:func:`start_interchange` without a child process: the formats are written at :meth:`result`."""

    def __init__(self, *args, **kwargs):
        self._call = (args, kwargs)

    def result(self):
        args, kwargs = self._call
        return write_interchange(*args, **kwargs)

    def cancel(self):
        pass


class _ForkedChild:
    """A forked child process that pickles one answer ``(kind, value, warnings)`` into a pipe.

    ``child(fd, *args)`` runs in the child, which then leaves; :meth:`_answer` reads the pipe in the
    parent, reaps the child and issues its recorded warnings; :meth:`cancel` kills and reaps it.
    """

    def __init__(self, child, *args):
        import os

        r, w = os.pipe()
        self._pid = os.fork()
        if self._pid == 0:  # the child: compute, send the answer, leave
            os.close(r)
            try:
                child(w, *args)
            finally:
                os._exit(0)
        os.close(w)
        self._fd = r

    def _answer(self):
        """``(kind, value)`` the child sent, or None where it died without an answer (killed)."""
        import os
        import pickle

        chunks = []
        with os.fdopen(self._fd, "rb") as f:
            while True:
                b = f.read(1 << 16)
                if not b:
                    break
                chunks.append(b)
        os.waitpid(self._pid, 0)
        self._pid = None
        if not chunks:
            return None
        kind, value, caught = pickle.loads(b"".join(chunks))
        for category, message in caught:
            warnings.warn(message, category, stacklevel=3)
        return kind, value

    def cancel(self):
        """Stop the child (an interrupt in the parent): killed and reaped."""
        import os
        import signal

        if self._pid is not None:
            try:
                os.kill(self._pid, signal.SIGKILL)
                os.waitpid(self._pid, 0)
            except OSError:
                pass
            self._pid = None
            try:
                os.close(self._fd)
            except OSError:
                pass


class _Forked(_ForkedChild):
    """The interchange formats written by a forked child process (:func:`start_interchange`)."""

    def __init__(self, obj, out, stem, formats, skip):
        self._call = ((obj, out, stem, formats), {"skip": skip})
        super().__init__(_child_write, *self._call)

    def result(self):
        """(written paths, notes) as :func:`write_interchange` returns them; its error re-raised.

        The warnings the child recorded are issued here; a child that died without an answer
        (killed) is replaced by writing inline.
        """
        answer = self._answer()
        if answer is None:
            args, kwargs = self._call
            return write_interchange(*args, **kwargs)
        kind, value = answer
        if kind == "error":
            raise value
        return value


def _child_write(fd, args, kwargs):
    """In the forked child: :func:`write_interchange`, its answer pickled to ``fd``."""
    import os
    import pickle

    from .._signals import init_pool_worker

    init_pool_worker()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            answer = ("ok", write_interchange(*args, **kwargs))
        except Exception as exc:  # re-raised in the parent
            answer = ("error", exc)
    rec = [(w.category, str(w.message)) for w in caught]
    try:
        data = pickle.dumps(answer + (rec,))
    except Exception as exc:  # an error that cannot be pickled: its text
        data = pickle.dumps(("error", RuntimeError(f"writing the interchange formats failed: {exc}"), rec))
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def start_interchange(obj, out, stem: str, formats, *, skip=("json", "vtk")):
    """:func:`write_interchange` started in a forked child process, so that its OpenCascade
    import and STEP/IGES writing (~1.5 s for one surface, most of it the import) overlap
    with what the caller does meanwhile (the pictures); ``.result()`` returns what
    :func:`write_interchange` returns (or raises its error), ``.cancel()`` stops it.

    Without ``os.fork`` (Windows), when no STEP/IGES would be written (OpenCascade not
    installed or not asked for), or when other non-daemon threads run (a thread pool), the
    formats are written inline at ``.result()``.
    The child writes every file atomically (:mod:`nurbsfit._atomic`), as inline.
    """
    import importlib.util

    if formats == "":
        return _Inline(obj, out, stem, formats, skip=skip)
    from ..io.formats import parse_formats

    cad = {"step", "iges"} & set(parse_formats(formats))
    try:
        ocp = importlib.util.find_spec("OCP") is not None
    except (ImportError, ValueError):  # e.g. sys.modules["OCP"] = None
        ocp = False
    # fork only where no other non-daemon thread runs (a thread pool, a dask worker): _can_fork
    if not cad or not ocp or not _can_fork():
        return _Inline(obj, out, stem, formats, skip=skip)
    return _Forked(obj, out, stem, formats, skip)


def _can_fork() -> bool:
    """``os.fork`` exists and no other non-daemon thread runs (a child forked while another thread
    holds an import or I/O lock could wait for it for ever)."""
    import os
    import threading

    others = [t for t in threading.enumerate() if t is not threading.current_thread() and not t.daemon]
    return hasattr(os, "fork") and not others


class _InlineDraw:
    """:meth:`Pictures.start` without a child: drawn at :meth:`result`."""

    def __init__(self, pictures, func, args, kwargs):
        self._call = (pictures, func, args, kwargs)

    def result(self):
        pictures, func, args, kwargs = self._call
        return pictures.draw(func, *args, **kwargs)

    def cancel(self):
        pass


class _ForkedDraw(_ForkedChild):
    """A picture drawn by a forked child process (:meth:`Pictures.start`)."""

    def __init__(self, pictures, func, args, kwargs):
        self._call = (pictures, func, args, kwargs)
        super().__init__(_child_draw, func, args, kwargs)

    def result(self):
        """The path (None: skipped for a missing extra, as :meth:`Pictures.draw`); the drawing's error
        re-raised; a child that died without an answer is replaced by drawing inline."""
        pictures, func, args, kwargs = self._call
        answer = self._answer()
        if answer is None:
            return pictures.draw(func, *args, **kwargs)
        kind, value = answer
        if kind == "missing":  # (package, extra, message): the error's __init__ takes the first two
            err = MissingDependencyError(value[0], value[1])
            err.args = (value[2],)
            pictures.skipped.append(Path(str(args[-1])).name)
            pictures.error = err
            return None
        if kind == "error":
            raise value
        return value


def _child_draw(fd, func, args, kwargs):
    """In the forked child: ``func(*args, **kwargs)``, its answer pickled to ``fd``."""
    import os
    import pickle

    from .._signals import init_pool_worker

    init_pool_worker()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            answer = ("ok", func(*args, **kwargs))
        except MissingDependencyError as exc:
            answer = ("missing", (exc.package, exc.extra, str(exc)))
        except Exception as exc:  # re-raised in the parent
            answer = ("error", exc)
    rec = [(w.category, str(w.message)) for w in caught]
    try:
        data = pickle.dumps(answer + (rec,))
        pickle.loads(data)  # an error whose __init__ does not take its args back fails here, not in the parent
    except Exception as exc:  # an error that cannot be pickled: its text
        data = pickle.dumps(("error", RuntimeError(f"drawing {Path(str(args[-1])).name} failed: {exc}"), rec))
    with os.fdopen(fd, "wb") as f:
        f.write(data)
