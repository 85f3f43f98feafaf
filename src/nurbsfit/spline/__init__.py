"""The spline kernel: knots, bases and derivatives, design matrices, 1-D Gram matrices,
one spline type per parametric dimension (:class:`Curve`, :class:`Surface`,
:class:`Volume`, polynomial or rational), knot insertion, degree elevation, Bézier
extraction, and the native ``nurbsfit/1`` JSON format."""

from .basis import (
    basis_functions,
    basis_jet,
    design_matrix,
    surface_design_matrix,
    tensor_design_matrix,
    volume_design_matrix,
)
from .gram import gram_1d
from .io import from_dict, read_nurbsfit, to_dict, write_nurbsfit
from .knots import (
    clamped_knots,
    find_spans,
    greville,
    interior_knots,
    knots_from_interior,
    multiplicity,
    resolve_knots,
    uniform_knots,
    validate_knots,
)
from .multipatch import MultiPatch
from .tensor import SIDES, Curve, Surface, Volume, insert_knot_1d

__all__ = [
    "basis_functions", "basis_jet", "design_matrix", "surface_design_matrix", "tensor_design_matrix",
    "volume_design_matrix", "gram_1d", "from_dict", "read_nurbsfit", "to_dict", "write_nurbsfit",
    "clamped_knots", "find_spans", "greville", "interior_knots", "knots_from_interior", "multiplicity",
    "resolve_knots", "uniform_knots", "validate_knots", "MultiPatch", "Curve", "Surface", "Volume", "SIDES",
    "insert_knot_1d",
]
