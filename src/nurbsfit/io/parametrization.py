"""The parametrization file ``parametrization.json`` (format ``nurbsfit/1``).

Written by ``nurbsfit parametrize`` and ``nurbsfit surface``::

    {"format": "nurbsfit/1", "kind": "parametrization", "method": ..., "name": ...,
     "vertices": [[x, y, z], ...], "faces": [[i, j, k], ...], "uv": [[u, v], ...],
     "boundary": [...], "corners": [i0, i1, i2, i3], "flipped": n,
     "angle_distortion": {"mean": ..., "max": ...}, "area_distortion": {...},
     "collapsed_triangles": n, "split_edges": n}

``vertices``/``faces`` are the (welded, possibly edge-split) mesh the uv belong to.
Floats are written with full precision (``repr``), so reading gives back the
same arrays bit for bit.  One key per line keeps the file greppable.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ..errors import InputError, MeshFileError

__all__ = ["parametrization_to_dict", "write_parametrization", "read_parametrization"]

FORMAT = "nurbsfit/1"
KIND = "parametrization"


def parametrization_to_dict(param) -> dict:
    """The JSON object of a :class:`~nurbsfit.param.Parametrization` (plain lists).

    A point cloud with given parameters (no mesh) is written with its points as ``vertices``,
    no ``faces`` and no distortion figures.
    """
    if param.mesh is None:
        return {"format": FORMAT, "kind": KIND, "method": param.method, "name": str(param.info.get("name", "")),
                "vertices": np.asarray(param.points).tolist(), "faces": [], "uv": np.asarray(param.uv).tolist(),
                "boundary": [], "corners": np.asarray(param.corners).tolist(), "flipped": 0,
                "collapsed_triangles": 0, "split_edges": 0}
    d = {
        "format": FORMAT,
        "kind": KIND,
        "method": param.method,
        "name": str(param.mesh.name),
        "vertices": np.asarray(param.mesh.vertices).tolist(),
        "faces": np.asarray(param.mesh.faces).tolist(),
        "uv": np.asarray(param.uv).tolist(),
        "boundary": np.asarray(param.boundary).tolist(),
        "corners": np.asarray(param.corners).tolist(),
    }
    d.update(param.quality.to_dict())
    d["collapsed_triangles"] = int(param.n_collapsed)
    d["split_edges"] = int(param.n_split)
    return d


def write_parametrization(param, path) -> Path:
    """Write ``param`` to ``path`` (JSON, atomically); return the path."""
    from .._atomic import write_text

    d = parametrization_to_dict(param)
    body = ",\n".join(f"{json.dumps(k)}: {json.dumps(v, allow_nan=False)}" for k, v in d.items())
    return write_text(path, "{\n" + body + "\n}\n")


def read_parametrization(path):
    """Read a ``parametrization.json`` back into a :class:`~nurbsfit.param.Parametrization`.

    The quality numbers are recomputed from the arrays (they are a function of them).

    Raises
    ------
    MeshFileError
        Missing file, not JSON, wrong ``format``/``kind``, missing keys or arrays of
        the wrong shape.
    """
    from ..mesh import TriMesh
    from ..param.core import Parametrization
    from ..param.quality import map_quality

    p = Path(os.fspath(path))
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise MeshFileError(f"{p}: no such file; expected a parametrization.json written by "
                            "`nurbsfit parametrize`") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MeshFileError(f"{p}: not a readable JSON file ({exc})") from None
    if not isinstance(d, dict) or d.get("format") != FORMAT or d.get("kind") != KIND:
        got = (d.get("format"), d.get("kind")) if isinstance(d, dict) else type(d).__name__
        raise MeshFileError(f"{p}: expected a JSON object with format {FORMAT!r} and kind {KIND!r}, "
                            f"found {got}")
    missing = [k for k in ("method", "vertices", "faces", "uv", "boundary", "corners") if k not in d]
    if missing:
        raise MeshFileError(f"{p}: missing key(s) {', '.join(missing)} in the parametrization file")
    try:
        v = np.asarray(d["vertices"], dtype=np.float64).reshape(-1, 3)
        f = np.asarray(d["faces"], dtype=np.int64).reshape(-1, 3)
        uv = np.asarray(d["uv"], dtype=np.float64).reshape(-1, 2)
        bnd = np.asarray(d["boundary"], dtype=np.int64).reshape(-1)
        corners = np.asarray(d["corners"], dtype=np.int64).reshape(-1)
    except (ValueError, TypeError) as exc:
        raise MeshFileError(f"{p}: malformed arrays in the parametrization file ({exc})") from None
    if len(uv) != len(v) or corners.shape != (4,):
        raise MeshFileError(f"{p}: {len(uv)} uv rows for {len(v)} vertices and {len(corners)} corners; "
                            "expected one uv row per vertex and 4 corners")
    if len(f) == 0:   # a point cloud with given parameters: no mesh
        param = Parametrization.from_points(v, uv, method=str(d["method"]))
        param.info["name"] = str(d.get("name", p.name))
        return param
    try:
        mesh = TriMesh(v, f, name=str(d.get("name", p.name)))
    except InputError as exc:
        raise MeshFileError(f"{p}: {exc}") from None
    q = map_quality(v, f, uv)
    return Parametrization(mesh=mesh, uv=uv, boundary=bnd, corners=corners, method=str(d["method"]),
                           quality=q, n_collapsed=int(d.get("collapsed_triangles", 0)),
                           n_split=int(d.get("split_edges", 0)))
