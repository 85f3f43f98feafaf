"""Exception and warning classes of nurbsfit.

One hierarchy (``docs/design.md``, "Errors"). Every message says what is wrong, what was
expected, what was found and how to fix it.  The CLI maps any
:class:`NurbsfitError` to a one-line message and exit code 2 (3 for an
:class:`InvalidGeometryError` of a solid that could not be made valid); anything
else is a bug (exit code 1).
"""

from __future__ import annotations

__all__ = [
    "NurbsfitError",
    "InputError",
    "MeshFileError",
    "MeshTopologyError",
    "KnotVectorError",
    "RankDeficientFitError",
    "InvalidGeometryError",
    "MissingDependencyError",
    "NurbsfitWarning",
    "ConvergenceWarning",
    "FitInterrupted",
]


class NurbsfitError(Exception):
    """Base class of every error nurbsfit raises on purpose.

    ``parameter`` names the keyword argument (or argument) of the library function
    that was wrong, e.g. ``degree_range``.  Library messages speak of parameters
    only; the command line rewrites the name into its flag (``--degree-range``),
    so that the library never knows the CLI.
    """

    exit_code = 2

    def __init__(self, *args, parameter: str | None = None):
        super().__init__(*args)
        self.parameter = parameter


class InputError(NurbsfitError, ValueError):
    """Bad input data or parameters (also a ``ValueError``)."""


class MeshFileError(InputError):
    """A mesh file that cannot be read: empty, truncated, not a mesh, bad values."""


class MeshTopologyError(InputError):
    """A mesh whose topology does not suit the requested operation."""


class KnotVectorError(InputError):
    """A knot vector that is not a valid clamped knot vector."""


class RankDeficientFitError(NurbsfitError):
    """A least-squares system that is singular (paper 1, Eq. 35)."""


class InvalidGeometryError(NurbsfitError):
    """A geometry that is invalid, e.g. a solid whose Jacobian stays non-positive."""

    exit_code = 3


class MissingDependencyError(NurbsfitError, ImportError):
    """An optional dependency is missing; the message names the extra to install."""

    def __init__(self, package: str, extra: str, what: str = ""):
        self.package = package
        self.extra = extra
        purpose = f" for {what}" if what else ""
        super().__init__(
            f"the optional dependency '{package}' is needed{purpose} but is not installed; "
            f"install it with: pip install 'nurbsfit[{extra}]'"
        )


class NurbsfitWarning(UserWarning):
    """Base class of nurbsfit's warnings."""


class ConvergenceWarning(NurbsfitWarning):
    """An optimiser stopped without meeting its convergence criterion."""


class FitInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM during a search or fit, carrying the best result found so far.

    A :class:`KeyboardInterrupt`, so that code which does not know it stops as on any
    Ctrl-C.  ``partial`` is the best so far: a :class:`~nurbsfit.fit.search.SearchResult`
    (``stop_reason="interrupted"``) from :func:`~nurbsfit.fit.search.erasmus`, a
    :class:`~nurbsfit.fit.lsq.FitResult` (``metrics["status"] == "interrupted"``) from
    :func:`~nurbsfit.fit.hybrid.hybrid_fit`.
    """

    def __init__(self, message: str = "interrupted", *, partial=None):
        super().__init__(message)
        self.partial = partial
