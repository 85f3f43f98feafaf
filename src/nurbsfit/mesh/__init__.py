"""Mesh input, welding and topology checks.

``read_mesh`` reads STL (ASCII/binary), OBJ, PLY and OFF files into a
:class:`TriMesh`, welding duplicate vertices; ``topology`` reports components,
boundary loops, genus and defects; ``require_disk`` checks that a mesh can be mapped
onto the unit square; ``vertex_rings`` gives ordered one-rings for the mapping.
"""

from ._types import TriMesh  # noqa: F401
from .read import SUPPORTED_EXTENSIONS, MeshReadInfo, clean_faces, read_mesh, weld_vertices  # noqa: F401
from .write import write_mesh  # noqa: F401
from .normalise import bbox_diagonal, denormalise, normalise  # noqa: F401
from .memory import estimate_fit_memory, require_memory, require_memory_for_file  # noqa: F401
from .repair import close_pinholes, drop_specks, orient_faces, require_welded, split_components  # noqa: F401
from .topology import (  # noqa: F401
    ComponentTopology,
    TopologyReport,
    VertexRings,
    boundary_loops,
    mesh_edges,
    require_disk,
    topology,
    vertex_neighbors,
    vertex_rings,
)

__all__ = [
    "TriMesh",
    "read_mesh",
    "write_mesh",
    "MeshReadInfo",
    "SUPPORTED_EXTENSIONS",
    "weld_vertices",
    "clean_faces",
    "topology",
    "TopologyReport",
    "ComponentTopology",
    "boundary_loops",
    "mesh_edges",
    "vertex_neighbors",
    "vertex_rings",
    "VertexRings",
    "require_disk",
    "normalise",
    "denormalise",
    "bbox_diagonal",
    "estimate_fit_memory",
    "require_memory",
    "require_memory_for_file",
    "orient_faces",
    "require_welded",
    "drop_specks",
    "split_components",
]
