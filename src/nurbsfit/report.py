"""PNG pictures of the results (matplotlib, Agg backend, optional extra ``viz``).

Every function takes values (arrays, results) and a path, draws one figure and
writes it atomically (:func:`nurbsfit._atomic.atomic_path`).  matplotlib is
imported inside the functions; without it they raise
:class:`~nurbsfit.errors.MissingDependencyError` (extra ``viz``), which the
orchestration layer (:mod:`nurbsfit.pipeline`) turns into one warning and a
skipped picture, so that a bare install runs every command.  See
``docs/design.md``, "Files and pictures at the edge".

* :func:`surface_deviation_png` -- the fitted surface in 3-D from three views, coloured by the
  distance of the points to it, with its knot lines (``nurbsfit surface``'s deviation.png);
* :func:`multipatch_deviation_png` -- a poly-NURBS from four views, coloured by the distance of the
  points to it, its seams and knot lines drawn where they face the viewer (``nurbsfit surface`` on a
  closed / genus-g mesh, ``nurbsfit patches``);
* :func:`deviation_png` -- a mesh coloured by the point-to-surface distance (a mesh, no surface);
* :func:`convergence_png` -- the hybrid optimisation's history (paper 1 §3.2, Eq. 45);
* :func:`quality_png` -- histograms of the solid quality metrics (paper 2 §4.1);
* :func:`parametrization_png` -- a 3-D mesh beside its uv mesh (paper 1 §2.2);
* :func:`segments_png` -- a mesh coloured by patch from three views, corners marked (``nurbsfit segment``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import MissingDependencyError

__all__ = ["deviation_png", "surface_deviation_png", "multipatch_deviation_png", "visible_points", "convergence_png",
           "quality_png", "parametrization_png", "segments_png",
           "pyplot", "preload"]


def pyplot(what: str = "the PNG pictures"):
    """``matplotlib.pyplot`` with the non-interactive Agg backend.

    Raises
    ------
    MissingDependencyError
        matplotlib is not installed (extra ``viz``).
    """
    try:
        import matplotlib
    except ImportError:
        raise MissingDependencyError("matplotlib", "viz", what) from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def preload() -> None:
    """Import ``matplotlib.pyplot`` (Agg) now, if installed; for a background thread (``nurbsfit._idle``).

    The import takes ~1 s (of the ear command's ~2 s of pictures); done while the search's
    workers compute, it is off the command's critical path.  Nothing else is drawn or set.
    """
    try:
        pyplot()
    except MissingDependencyError:
        pass


def _save(fig, path, **kwargs) -> Path:
    from ._atomic import atomic_path

    plt = pyplot()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", **kwargs)
    plt.close(fig)
    return Path(path)


def deviation_png(points, faces, distances, path, *, title: str = "") -> Path:
    """The mesh viewed along its least-variance axis, coloured by distance (colour bar in model units).

    Parameters
    ----------
    points : (n, 3) float array, mesh vertices
    faces : (m, 3) int array, triangles
    distances : (n,) float array, distance of each vertex to the fitted surface
    path : str or os.PathLike, the PNG to write
    title : str, first title line (the RMS and max distance are added below)

    Returns
    -------
    pathlib.Path
    """
    plt = pyplot("deviation.png")
    import matplotlib.tri as mtri

    P = np.asarray(points, dtype=np.float64)
    dist = np.asarray(distances, dtype=np.float64)
    c = P - P.mean(axis=0)
    # principal axes of (at most ~20k of) the points: view along the one of least variance
    _, _, vt = np.linalg.svd(c[:: max(1, len(c) // 20000)], full_matrices=False)
    xy = c @ vt[:2].T
    fig, ax = plt.subplots(figsize=(7.0, 6.0), dpi=110)
    tri = mtri.Triangulation(xy[:, 0], xy[:, 1], np.asarray(faces))
    tp = ax.tripcolor(tri, dist, shading="gouraud", cmap="viridis")
    cb = fig.colorbar(tp, ax=ax)
    cb.set_label("distance to the fitted surface (model units)")
    ax.set_aspect("equal")
    ax.set_xlabel("first principal direction")
    ax.set_ylabel("second principal direction")
    ax.set_title(f"{title}\nRMS {np.sqrt(np.mean(np.square(dist))):.3g}, max {np.max(dist):.3g}", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def surface_deviation_png(surface, uv, dist, path, *, title: str = "", grid: int = 72,
                          views=((25, -60), (25, 30), (70, -90))) -> Path:
    """The fitted surface in 3-D from three views, coloured by the distance of the points to it.

    Each facet of a ``grid x grid`` sampling of the surface gets the largest distance of the
    data points whose (u, v) fall into it (grey where none do); the interior knot lines are
    drawn in black, so creases, wiggles and the knot layout are visible together.

    Parameters
    ----------
    surface : Surface (any dimension of control points: 3-D)
    uv : (N, 2) parameters of the data points
    dist : (N,) point-to-surface distances (model units)
    path : output PNG path (written atomically)
    """
    plt = pyplot("deviation.png")
    import matplotlib
    from matplotlib import cm, colors
    from scipy.spatial import cKDTree
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    uv = np.asarray(uv, dtype=np.float64)
    dist = np.asarray(dist, dtype=np.float64)
    (u0, u1), (v0, v1) = surface.domain
    S, quads = _surface_quads(surface, grid)
    # each facet: the largest distance among the data points whose (u, v) fall into it, or
    # the nearest point's where none do; grey where no point lies within two facets
    iu = np.clip(((uv[:, 0] - u0) / (u1 - u0) * grid).astype(np.int64), 0, grid - 1)
    iv = np.clip(((uv[:, 1] - v0) / (v1 - v0) * grid).astype(np.int64), 0, grid - 1)
    cell = np.full(grid * grid, -1.0)
    np.maximum.at(cell, iu * grid + iv, dist)
    empty = cell < 0
    if empty.any() and len(uv):
        cu, cv = np.meshgrid(u0 + (np.arange(grid) + 0.5) * (u1 - u0) / grid,
                             v0 + (np.arange(grid) + 0.5) * (v1 - v0) / grid, indexing="ij")
        centres = np.column_stack([cu.ravel(), cv.ravel()])[empty]
        scale = np.array([u1 - u0, v1 - v0])
        gap, nearest = cKDTree(uv / scale).query(centres / scale)
        cell[empty] = np.where(gap <= 2.0 / grid, dist[nearest], np.nan)
    vmax = float(np.max(dist)) if dist.size and np.max(dist) > 0 else 1.0
    norm = colors.Normalize(0.0, vmax)
    cmap = matplotlib.colormaps["viridis"]
    face = cmap(norm(np.nan_to_num(cell)))
    face[np.isnan(cell)] = (0.8, 0.8, 0.8, 1.0)
    nrm = np.cross(quads[:, 2] - quads[:, 0], quads[:, 3] - quads[:, 1])
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
    light = np.array([0.3, -0.4, 0.87])
    face[:, :3] *= (0.55 + 0.45 * np.abs(nrm @ light))[:, None]
    knot_lines = []
    for d, t in enumerate(surface.knots):
        p = surface.degrees[d]
        for k in np.unique(np.asarray(t)[p + 1:len(t) - p - 1]):
            s = np.linspace((v0, u0)[d], (v1, u1)[d], 200)
            pts = np.column_stack([np.full_like(s, k), s]) if d == 0 else np.column_stack([s, np.full_like(s, k)])
            knot_lines.append(surface.evaluate(pts))
    lo, hi = S.reshape(-1, 3).min(0), S.reshape(-1, 3).max(0)
    # the box fits the surface with one scale on all axes (no cube around a long, thin part);
    # a flat axis keeps 5 % of the longest so that the view stays three-dimensional
    ext = np.maximum(hi - lo, 0.05 * (hi - lo).max())
    mid, half = (lo + hi) / 2, ext / 2
    fig = plt.figure(figsize=(4.6 * len(views) + 1.0, 5.0), dpi=100)
    for i, (elev, azim) in enumerate(views):
        ax = fig.add_axes((i / (len(views) + 0.25), 0.0, 1.0 / (len(views) + 0.25), 0.88), projection="3d")
        ax.computed_zorder = False  # knot lines over the facets (mplot3d has no hidden-line removal)
        ax.add_collection3d(Poly3DCollection(quads, facecolors=face, edgecolors="none", linewidths=0, zorder=1))
        for line in knot_lines:
            ax.plot(line[:, 0], line[:, 1], line[:, 2], color="k", linewidth=0.5, alpha=0.7, zorder=2)
        ax.set_xlim(mid[0] - half[0], mid[0] + half[0])
        ax.set_ylim(mid[1] - half[1], mid[1] + half[1])
        ax.set_zlim(mid[2] - half[2], mid[2] + half[2])
        ax.set_box_aspect(tuple(ext / ext.max()))  # ratios only: matplotlib squares these
        ax.view_init(elev=elev, azim=azim)
        ax.set_axis_off()
    sm = cm.ScalarMappable(norm=norm, cmap=cmap)
    cax = fig.add_axes((len(views) / (len(views) + 0.25) + 0.01, 0.15, 0.012, 0.6))
    cb = fig.colorbar(sm, cax=cax)
    cb.set_label("largest point distance per facet (model units); grey: no points")
    rms = float(np.sqrt(np.mean(dist ** 2))) if dist.size else 0.0
    fig.suptitle(f"{title}\ndegrees {tuple(surface.degrees)}, {len(knot_lines)} interior knot lines, "
                 f"RMS {rms:.3g}, max {vmax:.3g}", fontsize=10)
    return _save(fig, path)


def convergence_png(history: dict, path) -> Path:
    """Best and mean Φ per generation of the MEP; f̃ per DOP iteration relative to its start (Eq. 45).

    Parameters
    ----------
    history : dict
        ``mep``: ``{"best_phi": [...], "mean_phi": [...]}`` per generation (optional);
        ``dop1``, ``dop2``: f̃ per iteration, the start first (optional).
    path : str or os.PathLike

    Returns
    -------
    pathlib.Path
    """
    plt = pyplot("convergence.png")
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    ax = axes[0]
    mep = history.get("mep")
    if mep:
        g = np.arange(len(mep["best_phi"]))
        ax.plot(g, mep["best_phi"], label="best Φ")
        ax.plot(g, mep["mean_phi"], label="mean Φ (feasible)", alpha=0.7)
        ax.set_xlabel("generation")
        ax.set_ylabel("Φ (Eq. 34)")
        ax.legend()
    else:
        ax.text(0.5, 0.5, "no genetic search (fixed degrees and knots)", ha="center", va="center")
    ax.set_title("MEP (ERASMUS)")
    ax = axes[1]
    for key, lab in (("dop1", "DOP-I (knots)"), ("dop2", "DOP-II (weights)")):
        h = history.get(key)
        if h:
            ax.plot(np.arange(len(h)), np.asarray(h) / h[0], marker=".", label=lab)
    ax.set_xlabel("iteration")
    ax.set_ylabel("f̃ / f̃ at stage start (Eq. 45)")
    ax.set_title("DOP")
    if history.get("dop1") or history.get("dop2"):
        ax.legend()
    fig.tight_layout()
    return _save(fig, path, dpi=110)


def quality_png(metrics: dict, path) -> Path:
    """Histograms of det J and the quality metrics at the Gauss points, one curve per stage (paper 2 §4.1).

    Parameters
    ----------
    metrics : dict stage name -> metrics dict
        Stage names from ``initial``, ``valid``, ``improved`` (in that order, those
        present are drawn); each metrics dict holds arrays ``det_j``, ``condition``,
        ``oddy``, ``orthogonality`` of one shape (per element and Gauss point, see
        :func:`nurbsfit.solid.quality_metrics`).  The quality metrics are shown where
        det J > 0.
    path : str or os.PathLike

    Returns
    -------
    pathlib.Path
    """
    plt = pyplot("quality.png")
    fig, axes = plt.subplots(2, 2, figsize=(9, 7))
    names = {"det_j": "det J", "condition": "condition number f_cond", "oddy": "Oddy metric f_Oddy",
             "orthogonality": "orthogonality f_perp"}
    colors = {"initial": "tab:gray", "valid": "tab:blue", "improved": "tab:orange"}
    for ax, key in zip(axes.ravel(), names):
        data = {}
        for st in ("initial", "valid", "improved"):
            m = metrics.get(st)
            if m is None:
                continue
            raw = np.asarray(m[key]).ravel()
            finite = np.isfinite(raw)
            v = raw[finite]
            if key != "det_j":
                v = v[np.asarray(m["det_j"]).ravel()[finite] > 0]
            data[st] = v
        if not data:
            continue
        allv = np.concatenate(list(data.values()))
        lo, hi = np.percentile(allv, [0, 99.5]) if allv.size else (0, 1)
        if key == "orthogonality":
            lo, hi = 0.0, 1.0
        if not hi > lo:
            hi = lo + 1.0
        bins = np.linspace(lo, hi, 41)
        for st, v in data.items():
            ax.hist(np.clip(v, lo, hi), bins=bins, histtype="step", linewidth=1.6, label=st, color=colors[st],
                    density=True)
        ax.set_title(names[key])
        ax.set_ylabel("density (Gauss points)")
        ax.legend(fontsize=8)
    fig.suptitle("paper 2 §4.1 metrics at the Gauss points, before / after improvement")
    # fixed margins: tight_layout measured every tick label (~0.3 s of the solid command)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.06, top=0.9, wspace=0.28, hspace=0.32)
    return _save(fig, path, dpi=110)


def parametrization_png(param, path, *, title: str | None = None, max_edges: int = 20_000,
                        dpi: int = 130) -> Path:
    """Left the 3-D mesh, right the uv mesh on [0, 1]².

    Triangles are coloured by their angle distortion (mean |angle change| in
    degrees, see :mod:`nurbsfit.param.quality`); flipped uv triangles are red; the
    boundary is drawn with its four sides in different colours and the corners numbered.

    Parameters
    ----------
    param : Parametrization
    path : str or os.PathLike, the PNG to write (atomically)
    title : str, optional
    max_edges : int, keyword-only
        Above this many triangles the uv wireframe is left out (colours only).
    dpi : int, keyword-only

    Returns
    -------
    pathlib.Path
    """
    plt = pyplot("parametrization.png")
    from matplotlib.collections import PolyCollection
    from matplotlib.colors import Normalize
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from .param.boundary import boundary_sides
    from .param.quality import _corner_angles, uv_signed_areas

    x = np.asarray(param.mesh.vertices)
    f = np.asarray(param.mesh.faces)
    uv = np.asarray(param.uv)
    auv = uv_signed_areas(uv, f)
    eps = 1e-12 * max(float(np.abs(auv).mean()), 1e-300)
    flipped = auv <= eps
    dist = np.degrees(np.abs(_corner_angles(x, f) - _corner_angles(uv, f))).mean(axis=1)
    vmax = max(float(np.percentile(dist[~flipped], 99)) if (~flipped).any() else 1.0, 1.0)
    norm = Normalize(vmin=0.0, vmax=vmax)
    cmap = plt.get_cmap("viridis")
    colors = cmap(norm(np.clip(dist, 0.0, vmax)))
    colors[flipped] = (0.85, 0.1, 0.1, 1.0)

    fig = plt.figure(figsize=(12, 5.6))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    # simple Lambert shading of the 3-D view
    n = np.cross(x[f[:, 1]] - x[f[:, 0]], x[f[:, 2]] - x[f[:, 0]])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    light = np.array([0.3, -0.5, 0.8])
    light /= np.linalg.norm(light)
    shade = 0.45 + 0.55 * np.abs(n @ light)
    c3 = colors.copy()
    c3[:, :3] *= shade[:, None]
    ax3.add_collection3d(Poly3DCollection(x[f], facecolors=c3, edgecolors="none", linewidths=0))
    lo, hi = x.min(axis=0), x.max(axis=0)
    mid = 0.5 * (lo + hi)
    r = 0.5 * float((hi - lo).max())
    ax3.set_xlim(mid[0] - r, mid[0] + r)
    ax3.set_ylim(mid[1] - r, mid[1] + r)
    ax3.set_zlim(mid[2] - r, mid[2] + r)
    ax3.set_box_aspect((1, 1, 1))
    ax3.set_xlabel("x")
    ax3.set_ylabel("y")
    ax3.set_zlabel("z")
    ax3.set_title(f"3-D mesh ({len(x)} vertices, {len(f)} triangles)")

    ax2 = fig.add_subplot(1, 2, 2)
    ax2.add_collection(PolyCollection(uv[f], facecolors=colors,
                                      edgecolors=(0, 0, 0, 0.25) if len(f) <= max_edges else "none",
                                      linewidths=0.2))
    bnd, side = boundary_sides(param.boundary, param.corners)
    side_colors = ["tab:red", "tab:blue", "tab:orange", "tab:green"]
    for k in range(4):
        idx = np.flatnonzero(side == k)
        seg = np.r_[idx, (idx[-1] + 1) % len(bnd)] if len(idx) else idx
        pts = x[bnd[seg]]
        ax3.plot(pts[:, 0], pts[:, 1], pts[:, 2], color=side_colors[k], lw=2)
        ax2.plot(uv[bnd[seg], 0], uv[bnd[seg], 1], color=side_colors[k], lw=2)
    for k, c in enumerate(param.corners):
        ax3.scatter(*x[c], color="k", s=20)
        ax3.text(*x[c], f" {k}", color="k")
        ax2.scatter(*uv[c], color="k", s=20, zorder=5)
        ax2.annotate(str(k), uv[c], textcoords="offset points", xytext=(4, 4))
    ax2.set_xlim(-0.03, 1.03)
    ax2.set_ylim(-0.03, 1.03)
    ax2.set_aspect("equal")
    ax2.set_xlabel("u")
    ax2.set_ylabel("v")
    q = param.quality
    ax2.set_title(f"uv ({param.method}): {q.flipped} flipped, angle distortion mean "
                  f"{q.angle_distortion_mean:.3g}°, max {q.angle_distortion_max:.3g}°")
    sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    fig.colorbar(sm, ax=ax2, fraction=0.046, pad=0.04, label="angle distortion (degrees)")
    fig.suptitle(title or f"{param.mesh.name}: parametrization onto the unit square")
    fig.tight_layout()
    return _save(fig, path, dpi=dpi)


def segments_png(vertices, faces, labels, corners, path, *, title: str = "", max_faces: int = 60_000) -> Path:
    """A mesh coloured by patch, seen from three directions, with the patch corners marked.

    The views look along the mesh's third principal axis from both sides and along its
    second; triangles are drawn back to front (painter's order) with Lambert shading, so
    hidden patches stay hidden; corners are black dots where they face the viewer.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array, oriented (counter-clockwise seen from outside)
    labels : (m,) int array, the patch of every triangle
    corners : (k, 4) int array, corner vertex ids per patch
    path : str or os.PathLike, the PNG to write
    title : str

    Returns
    -------
    pathlib.Path
    """
    plt = pyplot("segments.png")
    from matplotlib.collections import PolyCollection

    x = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    lab = np.asarray(labels, dtype=np.int64)
    if len(f) > max_faces:
        keep = np.linspace(0, len(f) - 1, max_faces).astype(np.int64)
        f, lab = f[keep], lab[keep]
    c = x - x.mean(axis=0)
    _, _, vt = np.linalg.svd(c[:: max(1, len(c) // 20000)], full_matrices=False)
    n_lab = int(lab.max()) + 1 if lab.size else 1
    cmap = plt.get_cmap("tab10" if n_lab <= 10 else "tab20")
    base = np.array([cmap(k % cmap.N)[:3] for k in range(n_lab)])
    tri = c[f]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
    views = [("front", vt[0], vt[1], vt[2]), ("back", -vt[0], vt[1], -vt[2]), ("side", vt[2], vt[0], vt[1])]
    fig, axes = plt.subplots(1, 3, figsize=(13.0, 4.8), dpi=100)
    cid = np.unique(np.asarray(corners, dtype=np.int64).ravel()) if np.size(corners) else np.zeros(0, np.int64)
    for ax, (name, ex, ey, ez) in zip(axes, views):
        depth = tri @ ez
        xy = np.stack([tri @ ex, tri @ ey], axis=-1)
        order = np.argsort(depth.mean(axis=1))
        shade = 0.35 + 0.65 * np.abs(nrm @ ez)
        col = base[lab] * shade[:, None]
        ax.add_collection(PolyCollection(xy[order], facecolors=col[order], edgecolors="none"))
        if len(cid):
            # a corner faces the viewer when it is (nearly) the frontmost point around it
            zc = c[cid] @ ez
            pc = np.stack([c[cid] @ ex, c[cid] @ ey], axis=1)
            front = np.ones(len(cid), bool)
            allxy = np.stack([c @ ex, c @ ey], axis=1)
            allz = c @ ez
            rad = 0.02 * float(np.ptp(allxy, axis=0).max() or 1.0)
            for i, (p, z) in enumerate(zip(pc, zc)):
                near = np.linalg.norm(allxy - p, axis=1) < rad
                front[i] = z >= allz[near].max() - 2 * rad
            ax.scatter(pc[front, 0], pc[front, 1], s=18, c="k", zorder=3)
        ax.autoscale_view()
        ax.set_aspect("equal")
        ax.set_axis_off()
        ax.set_title(name, fontsize=9)
    fig.suptitle(title or f"{n_lab} patches", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def _surface_quads(surface, grid: int):
    """The surface on a ``(grid + 1) x (grid + 1)`` uniform parameter grid (array (g+1, g+1, 3))
    and its ``grid²`` quads (array (g², 4, 3), corners counter-clockwise in (u, v))."""
    (u0, u1), (v0, v1) = surface.domain
    U, V = np.meshgrid(np.linspace(u0, u1, grid + 1), np.linspace(v0, v1, grid + 1), indexing="ij")
    S = surface.evaluate(np.column_stack([U.ravel(), V.ravel()])).reshape(grid + 1, grid + 1, 3)
    quads = np.stack([S[:-1, :-1], S[1:, :-1], S[1:, 1:], S[:-1, 1:]], axis=2).reshape(-1, 4, 3)
    return S, quads


def _patch_samples(surface, grid: int):
    """A ``grid x grid`` sampling of one patch: quads (g², 4, 3), their outward-ish normals (g², 3),
    the four boundary curves (list of (g + 1, 3) arrays: v = v0, u = u1, v = v1, u = u0) and the
    interior knot lines (list of (m, 3) arrays)."""
    (u0, u1), (v0, v1) = surface.domain
    S, quads = _surface_quads(surface, grid)
    nrm = np.cross(quads[:, 2] - quads[:, 0], quads[:, 3] - quads[:, 1])
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
    sides = [S[:, 0], S[-1, :], S[::-1, -1], S[0, ::-1]]
    knot_lines = []
    for d, t in enumerate(surface.knots):
        p = surface.degrees[d]
        for k in np.unique(np.asarray(t)[p + 1:len(t) - p - 1]):
            s = np.linspace((v0, u0)[d], (v1, u1)[d], 4 * grid + 1)
            pts = np.column_stack([np.full_like(s, k), s]) if d == 0 else np.column_stack([s, np.full_like(s, k)])
            knot_lines.append(surface.evaluate(pts))
    return quads, nrm, sides, knot_lines


#: colour of the patch boundaries in :func:`multipatch_deviation_png` (red: apart from viridis)
SEAM_COLOUR = (0.85, 0.1, 0.1, 1.0)


def visible_points(points_xy, depth, surface_xy, surface_depth, *, bins: int = 120, tol: float = 0.03):
    """Which points face the viewer: not behind the sampled surface (a coarse depth buffer).

    The surface samples' largest depth (towards the viewer) is kept per cell of a ``bins x bins``
    grid over the picture (``bins`` across); a point is visible when its depth is at least the
    largest over its cell and the eight around it, less ``tol`` times the picture's extent (visible
    where none holds a sample).  Near a silhouette, where the surface turns away steeply, a
    visible point may be taken for hidden.  matplotlib has no hidden-line removal: seams and knot lines on
    the far side of a closed surface would show through.

    Parameters
    ----------
    points_xy : (n, 2), depth : (n,) -- the points, projected, depth growing towards the viewer
    surface_xy : (m, 2), surface_depth : (m,) -- the surface samples, projected the same way

    Returns
    -------
    (n,) bool
    """
    pxy = np.asarray(points_xy, np.float64).reshape(-1, 2)
    sxy = np.asarray(surface_xy, np.float64).reshape(-1, 2)
    pts = np.concatenate([sxy, pxy])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    ext = float(max((hi - lo).max(), 1e-300))

    def cells(xy):
        c = np.clip(((xy - lo) / ext * bins).astype(np.int64), 0, bins - 1)
        return c[:, 0] * bins + c[:, 1]

    zb = np.full(bins * bins, -np.inf)
    np.maximum.at(zb, cells(sxy), np.asarray(surface_depth, np.float64).ravel())
    # the largest depth over each cell and the eight around it (a sample just across a border counts)
    pad = np.pad(zb.reshape(bins, bins), 1, constant_values=-np.inf)
    zb = np.max([pad[1 + di:bins + 1 + di, 1 + dj:bins + 1 + dj] for di in (-1, 0, 1) for dj in (-1, 0, 1)],
                axis=0).ravel()
    return np.asarray(depth, np.float64).ravel() >= zb[cells(pxy)] - tol * ext


def multipatch_deviation_png(patches, points, distances, path, *, title: str = "", max_quads: int = 10_000,
                             interfaces=None) -> Path:
    """A poly-NURBS seen from four directions, coloured by the distance of the points to it.

    Every patch is sampled on a grid (about ``max_quads`` facets in all) and drawn back to front
    (painter's order, Lambert shading) in an orthographic view along the principal axes of the
    surface, the first axis across: front and back (along the third axis), and both sides (along
    the second); one row of four, or four rows for a long shape (first extent > 2 x the second).  Each
    facet gets the largest distance of the data points nearest to it (grey where no point lies
    within two facet sizes); the patch boundaries (seams) are drawn in red, the interior knot
    lines thin and white, both only where they face the viewer (:func:`visible_points`).

    Parameters
    ----------
    patches : sequence of Surface (or a MultiPatch: its ``patches``)
    points : (N, 3) data points
    distances : (N,) their distances to the surface (model units)
    path : output PNG path (written atomically)
    title : str, first title line
    interfaces : optional, the seams (``MultiPatch.interfaces``): counted in the title

    Returns
    -------
    pathlib.Path
    """
    plt = pyplot("deviation.png")
    import matplotlib
    from matplotlib import cm, colors
    from matplotlib.collections import LineCollection, PolyCollection
    from scipy.spatial import cKDTree

    if interfaces is None and hasattr(patches, "interfaces"):
        interfaces = patches.interfaces
    patches = list(getattr(patches, "patches", patches))
    P = np.asarray(points, np.float64).reshape(-1, 3)
    dist = np.asarray(distances, np.float64).ravel()
    grid = int(np.clip(np.sqrt(max_quads / max(len(patches), 1)), 4, 48))
    quads, nrms, seams, knots = [], [], [], []
    for s in patches:
        q, n, sides, kl = _patch_samples(s, grid)
        quads.append(q)
        nrms.append(n)
        seams.extend(sides)
        knots.extend(kl)
    quads = np.concatenate(quads)
    nrm = np.concatenate(nrms)
    cen = quads.mean(axis=1)
    # each facet: the largest distance among the points nearest to it; else the nearest point's, if near
    cell = np.full(len(quads), -1.0)
    tree = cKDTree(cen)
    if len(P):
        _, near = tree.query(P)
        np.maximum.at(cell, near, dist)
        empty = cell < 0
        if empty.any():
            size = float(np.median(np.linalg.norm(quads[:, 2] - quads[:, 0], axis=1)))
            gap, nearest = cKDTree(P).query(cen[empty])
            cell[empty] = np.where(gap <= 2.0 * size, dist[nearest], np.nan)
    else:
        cell[:] = np.nan
    vmax = float(np.max(dist)) if dist.size and np.max(dist) > 0 else 1.0
    norm = colors.Normalize(0.0, vmax)
    cmap = matplotlib.colormaps["viridis"]
    face = cmap(norm(np.nan_to_num(cell)))
    face[np.isnan(cell)] = (0.8, 0.8, 0.8, 1.0)
    allpts = quads.reshape(-1, 3)
    c0 = allpts.mean(axis=0)
    _, _, vt = np.linalg.svd(allpts[:: max(1, len(allpts) // 20000)] - c0, full_matrices=False)
    # the first principal axis across every view; a long shape gets one view per row
    views = [("front", vt[0], vt[1], vt[2]), ("back", -vt[0], vt[1], -vt[2]),
             ("side", vt[0], vt[2], -vt[1]), ("other side", -vt[0], vt[2], vt[1])]
    ext = np.ptp((allpts - c0) @ vt.T, axis=0)
    elong = float(ext[0] / max(ext[1], 1e-300))
    if elong > 2.0:
        row_h = float(np.clip(12.0 / elong, 1.4, 4.0))
        fig, axes = plt.subplots(4, 1, figsize=(13.0, 4 * (row_h + 0.35) + 0.9), dpi=100)
        fig.subplots_adjust(left=0.01, right=0.9, bottom=0.01, top=1.0 - 0.9 / (4 * (row_h + 0.35) + 0.9),
                            hspace=0.15)
    else:
        fig, axes = plt.subplots(1, 4, figsize=(17.0, 4.9), dpi=100)
        fig.subplots_adjust(left=0.01, right=0.92, bottom=0.02, top=0.84, wspace=0.02)
    qc = quads - c0
    seam_c = [s - c0 for s in seams]
    knot_c = [k - c0 for k in knots]

    def lines(curves, ex, ey, ez, sxy, sdep):
        """The visible segments of these polylines (one depth buffer for all of them)."""
        if not curves:
            return []
        allc = np.concatenate(curves)
        xy = np.stack([allc @ ex, allc @ ey], axis=1)
        ok = visible_points(xy, allc @ ez, sxy, sdep)
        ends = np.cumsum([len(cv) for cv in curves])
        # a segment joins two consecutive points of one curve, both visible
        both = ok[:-1] & ok[1:]
        both[ends[:-1] - 1] = False
        return list(np.stack([xy[:-1][both], xy[1:][both]], axis=1))

    for ax, (name, ex, ey, ez) in zip(axes, views):
        depth = qc @ ez                                   # (g², 4), towards the viewer
        xy = np.stack([qc @ ex, qc @ ey], axis=-1)
        order = np.argsort(depth.mean(axis=1))
        shade = 0.4 + 0.6 * np.abs(nrm @ ez)
        col = face.copy()
        col[:, :3] *= shade[:, None]
        ax.add_collection(PolyCollection(xy[order], facecolors=col[order], edgecolors=col[order], linewidths=0.2))
        sxy, sdep = xy.reshape(-1, 2), depth.ravel()
        ks = lines(knot_c, ex, ey, ez, sxy, sdep)
        if ks:
            ax.add_collection(LineCollection(ks, colors=(1.0, 1.0, 1.0, 0.45), linewidths=0.4))
        ss = lines(seam_c, ex, ey, ez, sxy, sdep)
        if ss:
            ax.add_collection(LineCollection(ss, colors=SEAM_COLOUR, linewidths=1.3))
        # limits from the samples (autoscaling over the collections costs more than the drawing)
        lo, hi = sxy.min(axis=0), sxy.max(axis=0)
        pad = 0.02 * float((hi - lo).max() or 1.0)
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal")
        ax.set_axis_off()
        ax.set_title(name, fontsize=9)
    sm = cm.ScalarMappable(norm=norm, cmap=cmap)
    cax = fig.add_axes((0.93 if elong <= 2.0 else 0.92, 0.15, 0.012, 0.6))
    cb = fig.colorbar(sm, cax=cax)
    cb.set_label("largest point distance per facet (model units); grey: no points", fontsize=8)
    rms = float(np.sqrt(np.mean(dist ** 2))) if dist.size else 0.0
    n_seams = f", {len(interfaces)} seams" if interfaces is not None else ""
    fig.suptitle(f"{title}\n{len(patches)} patches{n_seams} (red: patch boundaries, white: knot lines), "
                 f"RMS {rms:.3g}, max {vmax:.3g}", fontsize=10)
    return _save(fig, path)
