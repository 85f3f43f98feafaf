"""Helpers of the orchestration layer: pictures that may be skipped, format writing."""

from __future__ import annotations

import warnings
from contextvars import ContextVar
from pathlib import Path

from ..errors import MissingDependencyError, NurbsfitWarning

__all__ = ["Pictures", "draw", "write_interchange"]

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

    def __enter__(self):
        self._token = _ACTIVE.set(_ACTIVE.get() + (self,))
        return self

    def draw(self, func, *args, **kwargs):
        """``func(*args, **kwargs)``: a :mod:`nurbsfit.report` function, the path its last positional argument."""
        try:
            return func(*args, **kwargs)
        except MissingDependencyError as exc:
            self.skipped.append(Path(str(args[-1])).name)
            self.error = exc
            return None

    def __exit__(self, exc_type, exc, tb):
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
