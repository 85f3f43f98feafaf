"""Clamped knot vectors: validation, construction and span lookup.

The one place of the package that builds (:func:`clamped_knots`, :func:`knots_from_interior`,
:func:`uniform_knots`, :func:`resolve_knots`), validates (:func:`validate_knots`) and
searches (:func:`find_spans`) knot vectors; compiled per-knot-vector span tables for
hot loops live in ``nurbsfit.fit._kernels`` and are tested against :func:`find_spans`.

Conventions (The NURBS Book, §2.2): a B-spline of degree ``p`` with ``n`` control
points has ``n + p + 1`` knots ``t_0 <= ... <= t_{n+p}``; *clamped* means the first
and the last ``p + 1`` knots are equal (the domain is ``[t_p, t_n]``).  Interior knots
may repeat at most ``p`` times.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError, KnotVectorError

__all__ = [
    "validate_knots",
    "clamped_knots",
    "uniform_knots",
    "knots_from_interior",
    "resolve_knots",
    "interior_knots",
    "find_spans",
    "multiplicity",
    "greville",
]


def validate_knots(knots, degree: int, n_control: int | None = None, *, name: str = "knots",
                   domain=None) -> np.ndarray:
    """Check that ``knots`` is a valid clamped knot vector of ``degree``.

    Parameters
    ----------
    knots : (m,) array_like
        The full knot vector.
    degree : int
        Polynomial degree ``p >= 0``.
    n_control : int, optional
        Number of control points ``n``; then ``m`` must equal ``n + p + 1``.
    name : str
        Name used in error messages.
    domain : (a, b), optional
        The parameter domain ``[t_p, t_{m-p-1}]`` the vector must span exactly.

    Returns
    -------
    (m,) float64 array (a new, read-only array).

    Raises
    ------
    KnotVectorError
        naming the first bad position: not finite, decreasing, not clamped, an
        interior knot repeated more than ``degree`` times, or a wrong length.
    """
    if int(degree) != degree or degree < 0:
        raise KnotVectorError(f"{name}: degree must be a non-negative integer, got {degree!r}")
    p = int(degree)
    t = np.array(knots, dtype=np.float64).ravel()
    m = t.size
    if m < 2 * (p + 1):
        raise KnotVectorError(
            f"{name}: a clamped knot vector of degree {p} needs at least {2 * (p + 1)} knots, got {m}")
    if n_control is not None and m != n_control + p + 1:
        raise KnotVectorError(
            f"{name}: expected {n_control + p + 1} knots (n_control {n_control} + degree {p} + 1), got {m}; "
            "pass the full clamped knot vector")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise KnotVectorError(f"{name}: knot {bad[0]} is not finite ({t[bad[0]]})")
    dec = np.flatnonzero(np.diff(t) < 0)
    if dec.size:
        i = int(dec[0]) + 1
        raise KnotVectorError(
            f"{name}: knots must be non-decreasing, but knot {i} ({t[i]!r}) < knot {i - 1} ({t[i - 1]!r})")
    if domain is not None and (t[p] != float(domain[0]) or t[m - p - 1] != float(domain[1])):
        raise KnotVectorError(
            f"{name} must span the parameter domain [{float(domain[0])}, {float(domain[1])}], "
            f"got [{t[p]}, {t[m - p - 1]}]")
    if t[p] >= t[m - p - 1]:
        raise KnotVectorError(f"{name}: the domain [t_{p}, t_{m - p - 1}] = [{t[p]}, {t[m - p - 1]}] is empty")
    if np.any(t[: p + 1] != t[0]):
        i = int(np.flatnonzero(t[: p + 1] != t[0])[0])
        raise KnotVectorError(
            f"{name}: not clamped: the first {p + 1} knots must be equal, knot {i} is {t[i]} != {t[0]}")
    if np.any(t[m - p - 1:] != t[-1]):
        i = m - p - 1 + int(np.flatnonzero(t[m - p - 1:] != t[-1])[0])
        raise KnotVectorError(
            f"{name}: not clamped: the last {p + 1} knots must be equal, knot {i} is {t[i]} != {t[-1]}")
    inner = t[p + 1: m - p - 1]
    if inner.size:
        # run lengths of equal values
        starts = np.flatnonzero(np.r_[True, inner[1:] != inner[:-1]])
        counts = np.diff(np.r_[starts, inner.size])
        # an interior knot equal to an end knot makes the end multiplicity > p + 1
        if inner[0] == t[0] or inner[-1] == t[-1]:
            i = p + 1 if inner[0] == t[0] else m - p - 2
            raise KnotVectorError(
                f"{name}: knot {i} ({t[i]}) repeats an end knot: end knots may appear at most {p + 1} times")
        over = np.flatnonzero(counts > max(p, 1))
        if over.size:
            j = int(starts[over[0]]) + p + 1
            raise KnotVectorError(
                f"{name}: interior knot {t[j]} at position {j} repeats {int(counts[over[0]])} times; "
                f"at most max(degree, 1) = {max(p, 1)} times is allowed")
    t.setflags(write=False)
    return t


def clamped_knots(degree: int, interior, domain=(0.0, 1.0)) -> np.ndarray:
    """Clamped knot vector ``[a]*(p+1) + interior + [b]*(p+1)``, unchecked and unsorted.

    The fast builder for hot paths whose callers check the result themselves (the knot
    optimisation tests monotonicity and returns a failed evaluation instead of raising);
    use :func:`knots_from_interior` for a validated vector.

    Parameters
    ----------
    degree : int
    interior : (r,) array_like
    domain : (a, b)

    Returns
    -------
    (r + 2 degree + 2,) float64 array (a new, writable array)
    """
    p = int(degree)
    return np.concatenate([np.full(p + 1, float(domain[0])), np.asarray(interior, dtype=np.float64).ravel(),
                           np.full(p + 1, float(domain[1]))])


def knots_from_interior(degree: int, interior, domain=(0.0, 1.0)) -> np.ndarray:
    """Clamped knot vector ``[a]*(p+1) + sorted(interior) + [b]*(p+1)``, validated.

    Parameters
    ----------
    degree : int
    interior : (r,) array_like
        Interior knot values, strictly inside ``domain`` (they are sorted).
    domain : (a, b)
    """
    a, b = float(domain[0]), float(domain[1])
    inner = np.sort(np.asarray(interior, dtype=np.float64).ravel())
    if inner.size and (inner[0] <= a or inner[-1] >= b):
        raise KnotVectorError(
            f"interior knots must lie strictly inside the domain ({a}, {b}); got range [{inner[0]}, {inner[-1]}]")
    return validate_knots(clamped_knots(degree, inner, (a, b)), degree)


def uniform_knots(degree: int, n_interior: int, domain=(0.0, 1.0)) -> np.ndarray:
    """Clamped knot vector of ``degree`` with ``n_interior`` uniformly spaced interior knots."""
    if int(n_interior) != n_interior or n_interior < 0:
        raise InputError(f"n_interior must be a non-negative integer, got {n_interior!r}")
    a, b = float(domain[0]), float(domain[1])
    inner = np.linspace(a, b, int(n_interior) + 2)[1:-1]
    return knots_from_interior(degree, inner, domain)


def resolve_knots(knots, degrees) -> tuple:
    """Full clamped knot vectors on ``[0, 1]`` from a knot specification per direction.

    Parameters
    ----------
    knots : int, or one entry per direction, each an int (that many uniform interior
        knots), an array of interior values, or a full clamped knot vector on [0, 1]
        (detected by its clamped ends)
    degrees : tuple of ints, one per direction

    Returns
    -------
    tuple of 1-D float64 arrays (new, writable), one per direction
    """
    k = len(degrees)
    if np.isscalar(knots):
        knots = (knots,) * k
    if len(knots) != k:
        raise InputError(f"knots must give one entry per direction ({', '.join('uvw'[:k])}), got {len(knots)}",
                         parameter="knots")
    out = []
    for spec, p, d in zip(knots, degrees, "uvw"):
        p = int(p)
        if np.isscalar(spec):
            if isinstance(spec, bool) or int(spec) != spec or spec < 0:
                raise InputError(f"number of interior knots in {d} must be a non-negative integer, got {spec!r}",
                                 parameter="knots")
            out.append(np.array(uniform_knots(p, int(spec)), dtype=np.float64))
            continue
        arr = np.asarray(spec, dtype=np.float64).ravel()
        if arr.size >= 2 * (p + 1) and np.all(arr[: p + 1] == 0.0) and np.all(arr[-p - 1:] == 1.0):
            out.append(arr.copy())
        else:
            out.append(np.array(knots_from_interior(p, arr), dtype=np.float64))
    return tuple(out)


def interior_knots(knots, degree: int) -> np.ndarray:
    """The interior knots (with repetitions) of a clamped knot vector."""
    t = np.asarray(knots, dtype=np.float64)
    return t[degree + 1: t.size - degree - 1].copy()


def multiplicity(knots, value: float) -> int:
    """How many times ``value`` occurs in ``knots`` (exact comparison)."""
    return int(np.count_nonzero(np.asarray(knots) == value))


def find_spans(knots, degree: int, x) -> np.ndarray:
    """Knot-span indices ``i`` with ``t_i <= x < t_{i+1}`` (The NURBS Book, A2.1, vectorised).

    The right end of the domain belongs to the last non-empty span.  Parameters
    outside the domain are clamped to the first or the last span (callers that need
    a check do it themselves).

    Parameters
    ----------
    knots : (m,) float array, clamped
    degree : int
    x : (N,) float array

    Returns
    -------
    (N,) int64 array of values in ``[degree, m - degree - 2]``.
    """
    t = np.asarray(knots)
    n = t.size - degree - 1
    s = np.searchsorted(t, x, side="right") - 1
    np.clip(s, degree, n - 1, out=s)
    # for a clamped vector, t_s < t_{s+1} always holds here (also at the right end).
    return s.astype(np.int64, copy=False)


def greville(knots, degree: int) -> np.ndarray:
    """Greville abscissae ``(t_{i+1} + ... + t_{i+p}) / p`` (node i of control point i)."""
    t = np.asarray(knots, dtype=np.float64)
    n = t.size - degree - 1
    if degree == 0:
        return 0.5 * (t[:n] + t[1: n + 1])
    c = np.cumsum(np.r_[0.0, t])
    return (c[degree + 1: degree + 1 + n] - c[1: 1 + n]) / degree
