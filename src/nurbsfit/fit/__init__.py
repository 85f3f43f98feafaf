"""Surface fitting (paper 1): least squares with thin-plate smoothing (§3.1), objectives,
point-to-surface distances, the hybrid optimisation (ERASMUS genetic search, then
knot and weight refinement with exact gradients; §3.2) and poly-NURBS multi-patch
fitting with C0/C1 continuity (§4).

Public names (flat): :class:`LeastSquaresProblem`, :class:`LSQSolution`,
:class:`FitResult`, :class:`StageRecord`, :func:`fit_surface`, :func:`point_distances`,
:func:`closest_points`, :func:`distance_metrics`, :func:`hybrid_fit`,
:func:`fit_to_tolerance`, :func:`fit_patches`,
:func:`fit_multipatch`, :func:`find_layout`, :func:`count_design_variables`,
:func:`count_independent_design_variables`.
"""

from .distance import closest_points, distance_metrics, param_residuals, point_distances  # noqa: F401
from .hybrid import hybrid_fit  # noqa: F401
from .tolerance import fit_to_tolerance, parse_tolerance  # noqa: F401
from .lsq import FitResult, LeastSquaresProblem, LSQSolution, StageRecord, fit_surface, resolve_knots  # noqa: F401
from .multipatch import (  # noqa: F401
    count_design_variables,
    count_independent_design_variables,
    find_layout,
    fit_multipatch,
    fit_patches,
)

__all__ = [
    "LeastSquaresProblem", "LSQSolution", "FitResult", "StageRecord", "fit_surface", "resolve_knots",
    "point_distances", "closest_points", "param_residuals", "distance_metrics",
    "hybrid_fit", "fit_to_tolerance", "parse_tolerance",
    "fit_patches", "fit_multipatch", "find_layout", "count_design_variables",
    "count_independent_design_variables",
]
