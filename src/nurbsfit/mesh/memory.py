"""Up-front memory estimate for a surface fit, refusing meshes the machine cannot hold.

The estimate is linear in the triangle count: :data:`BYTES_PER_TRIANGLE` is the peak
resident memory of ``nurbsfit surface --degrees 3 3 --knots 30 30`` per input
triangle, measured with ``benchmarks/bench_scale.py`` (welded binary STL, 1M
triangles), with a margin.  Available memory comes from ``/proc/meminfo``
(``MemAvailable``) or, elsewhere, ``os.sysconf``.
"""

from __future__ import annotations

import os

from ..errors import InputError

__all__ = ["BYTES_PER_TRIANGLE", "available_memory", "estimate_fit_memory", "require_memory",
           "triangles_in_file", "require_memory_for_file"]

#: peak bytes per input triangle of a fixed surface fit (see the module docstring; measured:
#: 1.1 GiB at 1.08M triangles, so about 2x margin)
BYTES_PER_TRIANGLE = 2500
_BASE_BYTES = 300 * 2**20   # interpreter, numpy, scipy, numba


def available_memory() -> int | None:
    """Bytes of memory available to a new process, or ``None`` when unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def estimate_fit_memory(n_triangles: int) -> int:
    """Estimated peak bytes of a fixed surface fit of a mesh with ``n_triangles``."""
    return _BASE_BYTES + BYTES_PER_TRIANGLE * int(n_triangles)


def require_memory(n_triangles: int, *, name: str = "<mesh>", available: int | None = None) -> int:
    """Refuse a mesh whose fit would not fit in memory; return the estimate (bytes).

    Parameters
    ----------
    n_triangles : int
    name : str, keyword-only
        For the message.
    available : int or None, keyword-only
        Bytes available (default :func:`available_memory`; unknown: no check).

    Raises
    ------
    InputError
        The estimate exceeds the available memory; the message gives both.
    """
    est = estimate_fit_memory(n_triangles)
    avail = available_memory() if available is None else int(available)
    if avail is not None and est > avail:
        raise InputError(
            f"{name}: {n_triangles:,} triangles need an estimated {est / 2**30:.1f} GiB of memory "
            f"({BYTES_PER_TRIANGLE} bytes per triangle), but only {avail / 2**30:.1f} GiB are available; "
            "decimate the mesh (e.g. to 5M triangles or fewer) or run on a machine with more memory")
    return est


#: fewest bytes a triangle takes in each format (for counts estimated from the file size)
_MIN_BYTES = {".stl": 50, ".obj": 30, ".off": 30, ".ply": 15}


def triangles_in_file(path) -> int:
    """Triangle count of a mesh file without reading it: exact for binary STL (header),
    a lower bound from the file size otherwise."""
    from pathlib import Path

    p = Path(os.fspath(path))
    size = p.stat().st_size
    ext = p.suffix.lower()
    if ext == ".stl" and size >= 84:
        with open(p, "rb") as fh:
            head = fh.read(84)
        count = int.from_bytes(head[80:84], "little")
        if 84 + 50 * count == size:
            return count
        return size // 250          # ASCII STL: about 250 bytes per facet
    return size // _MIN_BYTES.get(ext, 15)


def require_memory_for_file(path, *, available: int | None = None) -> int:
    """:func:`require_memory` for a file, before reading it (see :func:`triangles_in_file`)."""
    return require_memory(triangles_in_file(path), name=str(path), available=available)
