"""nurbsfit: triangulated surfaces to NURBS surfaces and trivariate B-spline solids.

The public API is flat (``nurbsfit.parametrize``, ``nurbsfit.fit_surface``, ...) and
loaded lazily, so that ``import nurbsfit`` and the CLI start fast.  Sub-packages:
``spline`` (knots, bases, Gram matrices, curves, surfaces and volumes), ``mesh`` (input and topology),
``param`` (maps onto the unit square), ``fit`` (least squares, the genetic
algorithm, refinement, multi-patch), ``solid`` (trivariate solids), ``io``
(interchange formats), ``examples`` (generated example data), ``pipeline`` (files in,
stages, files and pictures out: what the commands run) and ``report`` (the PNGs).
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

from .errors import (  # noqa: F401
    ConvergenceWarning,
    InputError,
    InvalidGeometryError,
    KnotVectorError,
    MeshFileError,
    MeshTopologyError,
    MissingDependencyError,
    NurbsfitError,
    NurbsfitWarning,
    RankDeficientFitError,
)

#: public name -> sub-module that defines it (imported on first access)
_LAZY = {
    # spline kernel
    **{name: "nurbsfit.spline" for name in (
        "Curve", "Surface", "Volume", "SIDES", "MultiPatch", "uniform_knots", "knots_from_interior", "validate_knots", "design_matrix",
        "surface_design_matrix", "volume_design_matrix", "basis_functions", "read_nurbsfit",
        "write_nurbsfit")},
    # meshes
    **{name: "nurbsfit.mesh" for name in (
        "TriMesh", "read_mesh", "write_mesh", "topology", "TopologyReport", "require_disk", "boundary_loops")},
    # mapping
    **{name: "nurbsfit.param" for name in (
        "parametrize", "Parametrization", "choose_corners")},
    # fitting
    **{name: "nurbsfit.fit" for name in (
        "fit_surface", "LeastSquaresProblem", "LSQSolution", "FitResult", "StageRecord", "point_distances",
        "hybrid_fit", "fit_to_tolerance", "fit_multipatch", "fit_patches", "find_layout")},
    # segmentation
    **{name: "nurbsfit.segment" for name in ("segment", "Segmentation")},
    # solids
    **{name: "nurbsfit.solid" for name in (
        "initialise", "make_valid", "improve_quality", "quality_metrics", "jacobian_bezier_coefficients",
        "min_bezier_coefficient", "sampled_min_det_j", "box_from_faces", "build_solid", "coefficients_and_gradient",
        "fit_box_faces", "edge_dihedrals")},
    # generated examples
    **{name: "nurbsfit.examples" for name in ("carpet_sheet", "scan_sheet", "deformed_box")},
    # interchange
    **{name: "nurbsfit.io" for name in (
        "read_gismo", "write_gismo", "write_step", "write_iges", "read_step", "read_iges",
        "write_surface_vtk", "write_volume_vtu", "write_mesh_vtk", "write_formats", "read_parametrization",
        "write_parametrization")},
    # point clouds (issue 17)
    **{name: "nurbsfit.io.points" for name in ("read_points", "PointSet")},
    **{name: "nurbsfit.param.cloud" for name in ("parametrize_cloud",)},
}

_ERRORS = [
    "NurbsfitError", "InputError", "MeshFileError", "MeshTopologyError", "KnotVectorError",
    "RankDeficientFitError", "InvalidGeometryError", "MissingDependencyError", "NurbsfitWarning",
    "ConvergenceWarning",
]

__all__ = ["__version__", *_ERRORS, *_LAZY]


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'nurbsfit' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
