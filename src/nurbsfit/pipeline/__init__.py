"""The orchestration layer: read the inputs, run the stages on values, write files and pictures.

The stages (:mod:`nurbsfit.param`, :mod:`nurbsfit.fit`, :mod:`nurbsfit.solid`) take
arrays and values and return values; they neither read nor write files nor draw.
This package is the edge where files come in and results go out, so that the
commands (:mod:`nurbsfit.commands`) only translate their flags into keyword options:

* :mod:`~nurbsfit.pipeline.surface` -- a disk mesh to a surface and its outputs
  (:func:`reconstruct`, ``nurbsfit surface`` and ``nurbsfit demo``);
* :mod:`~nurbsfit.pipeline.patches` -- disk patches to a C0/C1 multipatch and its
  outputs (:func:`reconstruct_patches`, ``nurbsfit patches``);
* :mod:`~nurbsfit.pipeline.batch` -- one surface per mesh for many meshes, on local
  processes or dask (:func:`run_batch`, ``nurbsfit batch``);
* :mod:`~nurbsfit.pipeline.solid` -- six faces from a file to a solid and its outputs
  (:func:`load_faces`, :func:`write_solid_outputs`, :func:`solid_from_source`,
  ``nurbsfit solid``).

Pictures come from :mod:`nurbsfit.report`; without matplotlib they are skipped with
one warning per run (``docs/design.md``, "Files and pictures at the edge").
"""

from .patches import PatchesRun, reconstruct_patches
from .solid import element_means, load_faces, solid_from_source, write_solid_outputs
from .surface import SurfaceRun, reconstruct, write_hybrid_outputs

__all__ = [
    "SurfaceRun", "reconstruct", "write_hybrid_outputs",
    "PatchesRun", "reconstruct_patches",
    "load_faces", "write_solid_outputs", "solid_from_source", "element_means",
]
