"""Maps of disk-like triangle meshes onto the unit square (paper 1, §2.2).

``parametrize(mesh, method="shape-preserving")`` is the entry point; the pieces
(corner choice, chord-length boundary map, convex-combination weights, collapse
repair, distortion measures) are public for reuse by the patch and fitting stages.
The stages take and return values: the file ``parametrization.json`` is read and
written by :mod:`nurbsfit.io.parametrization`, the picture drawn by
:func:`nurbsfit.report.parametrization_png`.
"""

from .boundary import boundary_turning, choose_corners, resolve_corners, square_boundary_map  # noqa: F401
from .collapse import collapsed_triangles, split_collapsed_triangles  # noqa: F401
from .core import Parametrization, parametrize  # noqa: F401
from .quality import MapQuality, map_quality  # noqa: F401
from .weights import METHODS, ring_weights  # noqa: F401

__all__ = [
    "parametrize",
    "Parametrization",
    "METHODS",
    "choose_corners",
    "resolve_corners",
    "boundary_turning",
    "square_boundary_map",
    "collapsed_triangles",
    "split_collapsed_triangles",
    "ring_weights",
    "map_quality",
    "MapQuality",
]
