"""nurbsfit.io: interchange formats.

G+Smo XML (:func:`read_gismo`, :func:`write_gismo`), VTK through meshio
(:func:`write_surface_vtk`, :func:`write_volume_vtu`, :func:`write_mesh_vtk`), STEP and
IGES through OpenCascade (extra ``cad``: :func:`write_step`, :func:`write_iges`,
:func:`read_step`, :func:`read_iges`), :func:`write_formats` for ``--formats``,
:func:`read_any`/:func:`write_any` by file suffix, and :func:`match_interfaces`
(multipatch topology from the geometry), and the ``parametrization.json`` file
(:func:`read_parametrization`, :func:`write_parametrization`).  Optional dependencies (OCP, meshio) are
imported inside the functions that need them.
"""

from ._geom import PointCloud
from .cad import read_iges, read_step, write_iges, write_step
from .formats import FORMATS, add_formats_argument, read_any, write_any, write_formats
from .gismo import read_gismo, write_gismo
from .parametrization import parametrization_to_dict, read_parametrization, write_parametrization
from .topology import match_interfaces
from .vtk import write_mesh_vtk, write_surface_vtk, write_volume_vtu

__all__ = [
    "PointCloud", "read_gismo", "write_gismo",
    "write_surface_vtk", "write_volume_vtu", "write_mesh_vtk",
    "write_step", "write_iges", "read_step", "read_iges",
    "FORMATS", "write_formats", "add_formats_argument", "read_any", "write_any",
    "match_interfaces", "read_parametrization", "write_parametrization", "parametrization_to_dict",
]
