"""Trivariate B-spline solids from six boundary surfaces (paper 2).

* :mod:`~nurbsfit.solid.boundary` -- match, orient and make compatible the six faces
  (:func:`box_from_faces`);
* :mod:`~nurbsfit.solid.init` -- initial solids: Coons, elasticity, Poisson, Laplace
  (:func:`initialise`, §3.2.1);
* :mod:`~nurbsfit.solid.jacobian` -- det J in Bernstein / B-spline form (§2);
* :mod:`~nurbsfit.solid.validity` -- make a solid valid (§3);
* :mod:`~nurbsfit.solid.quality` -- quality metrics and improvement (§4);
* :mod:`~nurbsfit.solid.faces` -- six compatible faces fitted to a closed triangulation
  (:func:`fit_box_faces`, §5) with convex edges;
* :mod:`~nurbsfit.solid.build` -- the whole chain on values (:func:`build_solid`); files in
  and out are :mod:`nurbsfit.pipeline.solid`'s.
"""

from .boundary import SIDES, BoxFaces, box_from_faces
from .init import METHODS, coons_net, deformation_net, initialise
from .jacobian import (
    coefficients_and_gradient,
    invalid_elements,
    jacobian_bezier_coefficients,
    min_bezier_coefficient,
    sampled_min_det_j,
)
from .build import SolidResult, build_solid
from .quality import (
    METRICS,
    ImproveResult,
    energies,
    energy_matrices,
    improve_quality,
    improve_quality_result,
    quality_metrics,
    quality_table,
)
from .validity import ValidityResult, make_valid
from .faces import BoxFacesFit, edge_dihedrals, fit_box_faces

__all__ = [
    "SIDES", "BoxFaces", "box_from_faces",
    "METHODS", "initialise", "coons_net", "deformation_net",
    "jacobian_bezier_coefficients", "min_bezier_coefficient", "sampled_min_det_j", "coefficients_and_gradient",
    "invalid_elements", "ValidityResult", "make_valid",
    "METRICS", "quality_metrics", "quality_table", "energy_matrices", "energies", "ImproveResult",
    "improve_quality", "improve_quality_result",
    "SolidResult", "build_solid",
    "BoxFacesFit", "fit_box_faces", "edge_dihedrals",
]
