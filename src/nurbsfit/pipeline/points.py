"""A point cloud to a fitted surface and its output files (issue 17).

:func:`cloud_parametrization` gives a :class:`~nurbsfit.io.points.PointSet` its parameters:

* **given** (G+Smo XML, ``u v x y z`` tables, ``.npz`` with ``uv``): used as they are when they
  lie in [0, 1]²; otherwise mapped affinely onto it, u and v each by its own range
  (``(u - u_min) / (u_max - u_min)``), which changes neither the fitted surface's shape nor its
  errors (a B-spline space on [a, b] with uniform knots is the affine image of that on [0, 1]);
  the summary says so (``cloud["uv_scaled_from"]``);
* **raw** (``x y z`` only): :func:`nurbsfit.param.cloud.parametrize_cloud` (outliers dropped and
  counted, a disk mesh on the rest, the shape-preserving map).

:func:`reconstruct_points` then runs :func:`nurbsfit.pipeline.surface.reconstruct`, so a cloud
gets the same fits (fixed, hybrid, tolerance, parameter correction) and the same files as a
mesh; ``parametrization.json`` of a cloud with given parameters holds no faces.  For a raw
cloud a fixed fit (``degrees`` and ``knots`` given) is followed by the foot-point parameter
correction unless ``correction=False``: the map of a triangulation built from points has
parameters that are locally off where the triangulation folded, and the correction removes
that (``benchmarks/bench_points.py``).  It runs the hybrid fit's rule (rounds until one lowers
the RMS residual by less than :data:`~nurbsfit.fit.correction.CORRECTION_TOL`, at most
:data:`~nurbsfit.fit.correction.CORRECTION_MAX_ROUNDS`), no longer a fixed 3 rounds: since the
rounds are continuous Gauss–Newton steps (two per round), 3 rounds stop far from the foot
points.  Measured (bench_points part 1, bicubic fixed knots, RMS / diagonal of the mesh
vertices to the surface): clean cloud face 0.4812 % -> 0.3641 %, ear 0.6128 % -> 0.4788 %,
femur4_patch0 0.3028 % -> 0.2647 %, terrain 0.2209 % -> 0.2030 %; noisy 0.4775 -> 0.3667,
0.5324 -> 0.4404, 0.3427 -> 0.2931, 0.2243 -> 0.2047 (the noisy ear's max 2.65 -> 2.92 %, the
others' max lower); the fit with its correction takes 0.4-1.3 s instead of 0.1-0.8 s (10-30
rounds), the terrain's 25.6k points 6.5-14 s instead of 0.5-0.9 s.  With the earlier Newton
rounds the 3 rounds gave 0.4796, 0.6114, 0.3047, 0.2207 (clean).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError

__all__ = ["cloud_parametrization", "reconstruct_points"]


def cloud_parametrization(cloud, *, outliers="auto", seed: int = 0):
    """Parameters on [0, 1]² for a point cloud (module docstring).

    Parameters
    ----------
    cloud : PointSet (or anything with ``points``, ``uv`` (None for raw) and ``name``)
    outliers : "auto", "none" or a ratio > 1, for raw clouds (:func:`nurbsfit.param.cloud.remove_outliers`)
    seed : int

    Returns
    -------
    param : Parametrization
    info : dict, JSON-ready: ``kind`` ("parametrized" or "raw"), ``n_input``, and for given
        parameters ``uv_scaled_from`` ([[u_min, u_max], [v_min, v_max]] or None); for raw clouds the
        counts of :func:`~nurbsfit.param.cloud.parametrize_cloud` (``outliers``, ``duplicates``,
        ``disconnected``, ``rim``, ``dropped``: their sum) and ``kept`` as a count.
    """
    from ..param import Parametrization
    from ..param.cloud import parametrize_cloud

    name = str(getattr(cloud, "name", "<points>"))
    pts = np.asarray(cloud.points, dtype=np.float64)
    if cloud.uv is not None:
        uv = np.asarray(cloud.uv, dtype=np.float64)
        lo, hi = uv.min(axis=0), uv.max(axis=0)
        scaled = None
        if lo.min() < 0.0 or hi.max() > 1.0:
            span = hi - lo
            if np.any(span <= 0):
                raise InputError(f"{name}: all parameters share one {'uv'[int(np.argmin(span))]} value; "
                                 "the parameters do not span a surface", parameter="uv")
            uv = (uv - lo) / span
            uv = np.clip(uv, 0.0, 1.0)
            scaled = [[float(lo[0]), float(hi[0])], [float(lo[1]), float(hi[1])]]
        param = Parametrization.from_points(pts, uv)
        param.info["name"] = name
        return param, {"kind": "parametrized", "n_input": int(len(pts)), "uv_scaled_from": scaled}
    param, info = parametrize_cloud(pts, outliers=outliers, seed=seed, name=name)
    out = {"kind": "raw", **{k: v for k, v in info.items() if k != "kept"}, "kept": int(len(info["kept"]))}
    out["dropped"] = int(info["duplicates"] + info["outliers"] + info["disconnected"] + info["rim"])
    return param, out


def reconstruct_points(cloud, out, *, outliers="auto", correction=None, degrees=None, knots=None, seed: int = 0,
                       quiet: bool = True, **options):
    """Parametrize a point cloud, fit and write every output into ``out`` (module docstring).

    Parameters
    ----------
    cloud : PointSet
    out : folder
    outliers : raw clouds only: "auto", "none" or a ratio > 1
    correction : bool or None; None: the objective's default, and for a raw cloud's fixed fit on
    degrees, knots, seed, quiet, **options : as :func:`nurbsfit.pipeline.surface.reconstruct`

    Returns
    -------
    SurfaceRun, whose ``summary["cloud"]`` holds the counts of :func:`cloud_parametrization`.
    """
    import time

    from .surface import reconstruct

    from ..param.cloud import parse_outliers

    parse_outliers(outliers)   # a bad value is refused before any work, for every kind of cloud
    t0 = time.perf_counter()
    param, info = cloud_parametrization(cloud, outliers=outliers, seed=seed)
    info["seconds"] = time.perf_counter() - t0
    fixed = degrees is not None and knots is not None and options.get("tolerance") is None
    run = reconstruct(None, out, param=param, input_name=str(cloud.name), degrees=degrees, knots=knots, seed=seed,
                      quiet=quiet, correction=correction, cloud=info, **options)
    if fixed and info["kind"] == "raw" and correction is not False:
        run = _fixed_with_correction(run, param, out, degrees, knots, seed=seed, quiet=quiet, info=info,
                                     options=options, name=str(cloud.name))
    # the whole job's time: reading aside, the cloud's parametrization (and the first fit) included
    from pathlib import Path

    from .._atomic import write_json

    run.summary["seconds"] = time.perf_counter() - t0
    write_json(Path(out) / "summary.json", run.summary)
    return run


def _fixed_with_correction(run, param, out, degrees, knots, *, seed, quiet, info, options, name):
    """Refit a raw cloud's fixed fit after the foot-point parameter correction (the hybrid fit's stopping rule)."""
    from ..fit.correction import CORRECTION_MAX_ROUNDS, CORRECTION_TOL, correct_parameters
    from ..mesh import normalise
    from ..param import Parametrization
    from .surface import reconstruct

    pts_user = np.asarray(param.points, dtype=np.float64)
    pts, centre, scale = normalise(pts_user, name=name)
    surf = run.surface.with_control_points((np.asarray(run.surface.control_points) - centre) / scale)
    lam = run.summary.get("lambda", 0.0) or 0.0
    cres = correct_parameters(surf, pts, np.clip(param.uv, 0, 1), faces=np.asarray(param.mesh.faces),
                              rounds=CORRECTION_MAX_ROUNDS, tol=CORRECTION_TOL, smoothing=float(lam))
    p2 = Parametrization(mesh=param.mesh, uv=cres.uv, boundary=param.boundary, corners=param.corners,
                         method=param.method + "+corrected", quality=param.quality, n_collapsed=param.n_collapsed,
                         n_split=param.n_split, info=param.info)
    info = dict(info)
    info["correction"] = {"rounds": len(cres.history) - 1, "rms_before": float(run.summary["rms_distance"]),
                          "seconds": float(cres.seconds)}
    return reconstruct(None, out, param=p2, input_name=name, degrees=degrees, knots=knots, seed=seed, quiet=quiet,
                       correction=False, cloud=info, **options)
