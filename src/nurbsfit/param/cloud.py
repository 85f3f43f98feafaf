"""A raw point cloud (no triangles, no parameters) onto the unit square.

:func:`parametrize_cloud` builds a disk mesh on the points and maps it with the
shape-preserving map of paper 1 §2.2 (:func:`nurbsfit.param.parametrize`), so that a cloud
gets the same parametrization a mesh of it would:

1. **Duplicates** (bit-identical points) are merged.
2. **Outliers** (``outliers="auto"``) are found from the mean distance ``d_k`` of each point to
   its ``k = 8`` nearest neighbours, as PCL's statistical outlier removal does, but made robust
   to uneven density: a point is dropped when ``d_k`` exceeds ``ratio`` (default 3) times the
   median ``d_k`` of its own neighbours (a point far from a dense patch), or 10 times the
   median of the whole cloud (a point far from everything, in a cluster of outliers).  A
   sparse region has large ``d_k`` with neighbours just as sparse, so it stays.  Points cut
   off from the largest component of the neighbour graph are dropped too.  Each count is
   reported (``info["outliers"]``, ``info["disconnected"]``).  Where the largest component holds
   less than 90 % of the points (scan lines farther apart than the spacing along them), the
   neighbourhood is doubled until it joins them (up to 64), and that ``k`` is the least used below.
3. **An embedding into the plane** without connectivity: landmark Isomap (de Silva &
   Tenenbaum 2003) -- geodesic distances on the symmetric ``k``-nearest-neighbour graph from
   64 farthest-point landmarks (``scipy.sparse.csgraph.dijkstra``), classical MDS of the
   landmarks, the other points placed by distance triangulation.  A projection onto the best
   plane (PCA) folds curved sheets: on the shared scans it flips 8 % (ear), 2 % (face) and
   19 % (femur patch) of the true triangles against 1.4 %, 0.05 % and 4.6 % with Isomap
   (0 % on the terrain either way).  Isomap is tried with ``k`` = 10, 16 and 24 neighbours and
   the embedding whose triangulation folds least (share of edges where the 3-D normals of the
   two triangles turn by more than 120°) is kept; a share <= 0.1 % stops the search.
4. **Triangulation**: the 2-D Delaunay triangulation of the embedding, with the **rim peeled**:
   triangles on the boundary with an edge longer (in 3-D) than ``rim`` (default 5) times the
   local spacing ``d_k`` of its end points are removed repeatedly, so the boundary follows the
   cloud's own rim (the convex hull of the embedding bridges every concave bay); vertices
   where the rim pinches (two fans touching at one vertex) keep their largest fan, and the
   largest edge-connected part is kept.  The result is a disk; points left without a
   triangle are reported as ``info["rim"]``.
5. The **shape-preserving map** of that mesh (corners chosen automatically).

Measured (``benchmarks/bench_points.py``; bicubic, fixed uniform knots, distances of the
original mesh vertices to the surface as % of the bbox diagonal, RMS; 2 shared cores):

=================  ========  ============  ============  ============  ==========
scan (knots)       mesh      mesh + corr.  clean cloud   noisy cloud   cloud map s
=================  ========  ============  ============  ============  ==========
face (8 x 8)       0.572     0.467         0.480 (0.84)  0.476 (0.83)  0.9 / 0.8
ear (10 x 10)      0.832     0.734         0.611 (0.73)  0.533 (0.64)  2.3 / 2.0
femur patch (8x8)  1.117     1.014         0.305 (0.27)  0.344 (0.31)  1.3 / 1.4
terrain (16 x 16)  0.242     0.227         0.221 (0.91)  0.224 (0.93)  7.5 / 16
=================  ========  ============  ============  ============  ==========

(in brackets: over the mesh-based RMS; the cloud fits include three correction rounds, the
"mesh" column does not, "mesh + corr." does).  Noisy: Gaussian noise of 0.1 % of the diagonal
and 0.5 % outliers; the outlier test dropped 6, 15, 12 and 107 points against 11, 26, 14 and
128 planted (uniform in the box, so some land within a few spacings of the sheet, where they
pass as noise).  The clouds' triangulations and hence corners differ from the meshes': on the
femur patch the mesh's boundary runs 436 vertices deep into the bone, the cloud's rim (96
points) bridges those inlets, and its map is far less distorted (mean area distortion 18
against 5100), which is the whole gain; it is not a claim that points beat triangles.
The default job (hybrid search, ``--defaults``; RMS % / ratio): face 0.222 mesh, 0.237
(1.07) clean, 0.251 (1.13) noisy; ear 0.385, 0.362 (0.94), 0.381 (0.99); femur patch 1.075
(the search keeps 32 control points on the distorted mesh map), 0.225 (0.21), 0.237 (0.22).  The rim factor 5 (not 3) is measured too: on a sheet sampled 20x
more densely on one side than the other (``tests/test_points.py``), factor 3 peels the sparse
side into a jagged rim and the fit's RMS is 2.0x that of the same points meshed by their true
parameters; factor 5 gives 0.86x, and the four scans above keep every rim point.  Parameters from this map are as good as the
triangulation; where the embedding folded, neighbouring points come in the wrong order, which
the foot-point parameter correction (:func:`nurbsfit.fit.correction.correct_parameters`)
repairs after the first fit; :func:`nurbsfit.pipeline.points.reconstruct_points` runs it by
default for raw clouds.
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import InputError

__all__ = ["parametrize_cloud", "remove_outliers", "embed_isomap", "rim_triangulation", "parse_outliers"]

_K = 8


def parse_outliers(spec):
    """``"auto"`` (ratio 3), ``"none"`` or a ratio > 1 (a number or its text); InputError otherwise."""
    if spec is None or spec == "auto":
        return 3.0
    if isinstance(spec, str):
        if spec.lower() in ("none", "off", "no", "0"):
            return None
        try:
            spec = float(spec)
        except ValueError:
            raise InputError(f"outliers must be 'auto', 'none' or a ratio > 1, got {spec!r}",
                             parameter="outliers") from None
    r = float(spec)
    if r == 0:
        return None
    if not np.isfinite(r) or r <= 1:
        raise InputError(f"outliers must be 'auto', 'none' or a ratio > 1, got {spec!r}", parameter="outliers")
    return r


def remove_outliers(points, *, ratio=3.0, k: int = _K):
    """Indices of the points kept and the mean neighbour distances (module docstring, step 2).

    Parameters
    ----------
    points : (n, 3) array
    ratio : float > 1 or None (keep all)
    k : int, neighbours

    Returns
    -------
    keep : (m,) int64 indices into ``points``
    dk : (n,) mean distance of each point to its ``k`` nearest neighbours
    """
    from scipy.spatial import cKDTree

    X = np.asarray(points, dtype=np.float64)
    k = min(k, len(X) - 1)
    d, idx = cKDTree(X).query(X, k + 1)
    dk = d[:, 1:].mean(axis=1)
    if ratio is None:
        return np.arange(len(X)), dk
    local = np.median(dk[idx[:, 1:]], axis=1)
    glob = float(np.median(dk))
    bad = (dk > ratio * np.maximum(local, 1e-300)) | (dk > max(10.0, ratio) * glob)
    return np.flatnonzero(~bad), dk


def _knn_graph(X, k):
    from scipy.sparse import coo_array
    from scipy.spatial import cKDTree

    n = len(X)
    k = min(k, n - 1)
    d, idx = cKDTree(X).query(X, k + 1)
    r = np.repeat(np.arange(n), k)
    g = coo_array((np.maximum(d[:, 1:].ravel(), 1e-300), (r, idx[:, 1:].ravel())), shape=(n, n)).tocsr()
    return g.maximum(g.T)


def largest_component(X, k: int = 10, *, share: float = 0.9, k_max: int = 64):
    """The points of the largest connected component of the ``k``-NN graph, and the ``k`` used.

    While the largest component holds less than ``share`` of the points, ``k`` is doubled (up to
    ``k_max``): scan lines farther apart than the spacing along them give a graph of separate
    lines at small ``k``, which a larger neighbourhood joins; a clump of outliers stays apart.

    Returns
    -------
    idx : (m,) int64 indices of the points kept
    k : int, the neighbours that joined them
    """
    from scipy.sparse.csgraph import connected_components

    while True:
        _, lab = connected_components(_knn_graph(X, k), directed=False)
        cnt = np.bincount(lab)
        big = int(np.argmax(cnt))
        if cnt[big] >= share * len(X) or 2 * k > min(k_max, len(X) - 1):
            return np.flatnonzero(lab == big), k
        k *= 2


def embed_isomap(points, *, k: int = 10, landmarks: int = 64, seed: int = 0) -> np.ndarray:
    """(n, 2) landmark-Isomap coordinates of ``points`` (module docstring, step 3).

    The points must form one component of the ``k``-NN graph (:func:`largest_component`).
    """
    from scipy.sparse.csgraph import dijkstra

    X = np.asarray(points, dtype=np.float64)
    n = len(X)
    g = _knn_graph(X, k)
    L = int(min(landmarks, n))
    rng = np.random.default_rng(seed)
    lm = [int(rng.integers(n))]
    md = np.linalg.norm(X - X[lm[0]], axis=1)
    for _ in range(L - 1):                     # farthest-point landmarks
        j = int(np.argmax(md))
        lm.append(j)
        md = np.minimum(md, np.linalg.norm(X - X[j], axis=1))
    D = dijkstra(g, directed=False, indices=lm)
    if not np.all(np.isfinite(D)):
        raise InputError("the neighbour graph of the points is not connected; drop the detached points first")
    D2 = D * D
    Dl = D2[:, lm]
    J = np.eye(L) - 1.0 / L
    B = -0.5 * J @ Dl @ J
    ev, V = np.linalg.eigh(B)
    ev, V = ev[::-1][:2], V[:, ::-1][:, :2]
    ev = np.maximum(ev, 1e-300)
    return -0.5 * (D2 - Dl.mean(axis=1, keepdims=True)).T @ (V / np.sqrt(ev))


def _edges_of(F):
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    return np.sort(e, axis=1)


def _face_components(F, n):
    """Label of each face by edge-connected component."""
    from scipy.sparse import coo_array
    from scipy.sparse.csgraph import connected_components

    m = len(F)
    e = _edges_of(F)
    key = e[:, 0] * np.int64(n) + e[:, 1]
    fid = np.tile(np.arange(m), 3)
    order = np.argsort(key, kind="stable")
    ks, fs = key[order], fid[order]
    same = ks[1:] == ks[:-1]
    a, b = fs[:-1][same], fs[1:][same]
    g = coo_array((np.ones(len(a)), (a, b)), shape=(m, m))
    _, lab = connected_components(g, directed=False)
    return lab


def _fix_pinches(F, n, max_rounds: int = 50):
    """Faces of the largest edge-connected part, without vertices where two fans touch."""
    for _ in range(max_rounds):
        lab = _face_components(F, n)
        F = F[lab == np.argmax(np.bincount(lab))]
        # vertices with more than two boundary edges are pinches
        e = _edges_of(F)
        key = e[:, 0] * np.int64(n) + e[:, 1]
        uk, cnt = np.unique(key, return_counts=True)
        be = uk[cnt == 1]
        bv = np.concatenate([be // n, be % n])
        nb = np.bincount(bv, minlength=n)
        pinch = np.flatnonzero(nb > 2)
        if not len(pinch):
            return F
        drop = np.zeros(len(F), bool)
        for v in pinch:
            inc = np.flatnonzero((F == v).any(axis=1))
            sub = F[inc]
            # fans around v: faces sharing an edge through v
            lab_v = _fan_labels(sub, v)
            big = np.argmax(np.bincount(lab_v))
            drop[inc[lab_v != big]] = True
        F = F[~drop]
    return F


def _fan_labels(sub, v):
    """Fans of the faces ``sub`` around vertex ``v`` (faces sharing an edge through ``v``)."""
    m = len(sub)
    others = [set(int(x) for x in f if x != v) for f in sub]
    lab = -np.ones(m, np.int64)
    cur = 0
    for s in range(m):
        if lab[s] >= 0:
            continue
        stack = [s]
        lab[s] = cur
        while stack:
            a = stack.pop()
            for b in range(m):
                if lab[b] < 0 and others[a] & others[b]:
                    lab[b] = cur
                    stack.append(b)
        cur += 1
    return lab


def rim_triangulation(points, Y, spacing, *, rim: float = 5.0):
    """Delaunay triangles of the embedding ``Y`` with the rim peeled (module docstring, step 4).

    Parameters
    ----------
    points : (n, 3) array, the 3-D points
    Y : (n, 2) array, their embedding
    spacing : (n,) local spacing of each point (mean neighbour distance)
    rim : float, an edge longer than ``rim`` times the larger spacing of its ends is too long

    Returns
    -------
    faces : (m, 3) int64, counter-clockwise in the embedding
    folds : float, share of interior edges whose two triangles' 3-D normals turn by more than 120°
    """
    from scipy.spatial import Delaunay

    X = np.asarray(points, dtype=np.float64)
    n = len(X)
    ext = np.ptp(Y, axis=0)
    if not np.all(np.isfinite(Y)) or ext.min() <= 1e-9 * max(ext.max(), 1e-300):
        raise InputError("the points lie along a curve, not on a surface (their embedding into the plane is flat); "
                         "a surface needs a two-dimensional spread of points", parameter="points")
    try:
        F = np.asarray(Delaunay(Y).simplices, dtype=np.int64)
    except Exception as exc:  # scipy's QhullError: a degenerate point set
        raise InputError(f"the points cannot be triangulated ({type(exc).__name__}); they lie along a curve "
                         "or coincide", parameter="points") from None
    a, b = Y[F[:, 1]] - Y[F[:, 0]], Y[F[:, 2]] - Y[F[:, 0]]
    ccw = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    F = np.where((ccw < 0)[:, None], F[:, [0, 2, 1]], F)
    ln = np.stack([np.linalg.norm(X[F[:, i]] - X[F[:, (i + 1) % 3]], axis=1) for i in range(3)], axis=1)
    lim = np.stack([np.maximum(spacing[F[:, i]], spacing[F[:, (i + 1) % 3]]) for i in range(3)], axis=1) * rim
    long_ = (ln > lim).any(axis=1)
    e = _edges_of(F)
    _, eid = np.unique(e[:, 0] * np.int64(n) + e[:, 1], return_inverse=True)
    eid = eid.reshape(3, -1).T                          # (m, 3) edge ids of each face
    alive = np.ones(len(F), bool)
    while True:                                          # peel long boundary triangles, outside in
        cnt = np.bincount(eid[alive].ravel(), minlength=int(eid.max()) + 1)
        peel = alive & long_ & (cnt[eid] == 1).any(axis=1)
        if not peel.any():
            break
        alive &= ~peel
    F = F[alive]
    F = _fix_pinches(F, n)
    nrm = np.cross(X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]])
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
    e = _edges_of(F)
    key = e[:, 0] * np.int64(n) + e[:, 1]
    fid = np.tile(np.arange(len(F)), 3)
    order = np.argsort(key, kind="stable")
    ks, fs = key[order], fid[order]
    same = ks[1:] == ks[:-1]
    cos = np.einsum("ij,ij->i", nrm[fs[:-1][same]], nrm[fs[1:][same]])
    folds = float(np.mean(cos < -0.5)) if cos.size else 0.0
    return F, folds


def _require_sheet(X, name, ks=(12, 48)):
    """Refuse points that lie along a curve: the local spread (second over first principal axis of
    each point's ``k`` neighbours, median) is then near 0; on a sampled surface it is about 1.
    The larger ``k`` serves scan lines far apart (each point's 12 neighbours on its own line)."""
    from scipy.spatial import cKDTree

    tree = cKDTree(X)
    spread = 0.0
    for k in ks:
        k = min(k, len(X) - 1)
        _, idx = tree.query(X, k + 1)
        nb = X[idx] - X[idx].mean(axis=1, keepdims=True)
        ev = np.linalg.eigvalsh(np.einsum("nki,nkj->nij", nb, nb))
        spread = max(spread, float(np.median(np.sqrt(np.maximum(ev[:, 1], 0) / np.maximum(ev[:, 2], 1e-300)))))
        if spread >= 0.1:
            return
    raise InputError(f"{name}: the points lie along a curve, not on a surface (local spread {spread:.2g}; "
                     "a sampled surface has about 1); a surface needs points spread in two directions",
                     parameter="points")


def parametrize_cloud(points, *, outliers="auto", rim: float = 5.0, neighbours=(10, 16, 24), seed: int = 0,
                      name: str = "<points>"):
    """Map a raw point cloud onto the unit square (module docstring).

    Parameters
    ----------
    points : (n, 3) array_like
    outliers : "auto" (ratio 3), "none", or a ratio > 1 (:func:`remove_outliers`)
    rim : float, the rim-peeling length factor (:func:`rim_triangulation`)
    neighbours : ints, the ``k`` of the Isomap graphs tried (the least folded is kept)
    seed : int, seed of the landmark choice
    name : str, for messages

    Returns
    -------
    param : Parametrization
        Its ``mesh`` is the disk mesh built on the kept points (vertex ``i`` is input point
        ``info["kept"][i]``); ``method`` is ``"cloud+shape-preserving"``.
    info : dict
        ``n_input``, ``duplicates``, ``outliers``, ``disconnected``, ``rim`` (points dropped by
        each step), ``kept`` ((m,) int64 input index of each vertex), ``neighbours`` (the k
        used), ``folds``, ``triangles``, ``seconds``.

    Raises
    ------
    InputError
        Fewer than 10 points, or fewer than 10 left after the outliers.
    """
    from ..mesh import TriMesh, normalise
    from . import parametrize

    t0 = time.perf_counter()
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise InputError(f"points must have shape (n, 3), got {P.shape}", parameter="points")
    if len(P) < 10:
        raise InputError(f"{name}: {len(P)} points; a raw cloud needs at least 10", parameter="points")
    if not np.all(np.isfinite(P)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(P), axis=1))[0])
        raise InputError(f"{name}: point {bad} is not finite; remove or repair it", parameter="points")
    ratio = parse_outliers(outliers)
    Xn, _, _ = normalise(P, name=name)
    _, first = np.unique(Xn, axis=0, return_index=True)
    idx = np.sort(first)
    n_dup = len(P) - len(idx)
    keep, dk = remove_outliers(Xn[idx], ratio=ratio)
    n_out = len(idx) - len(keep)
    idx = idx[keep]
    comp, k_join = largest_component(Xn[idx])
    n_disc = len(idx) - len(comp)
    idx = idx[comp]
    if len(idx) < 10:
        raise InputError(f"{name}: only {len(idx)} of {len(P)} points are left after dropping outliers; "
                         "pass outliers='none' or a larger ratio", parameter="outliers")
    X = Xn[idx]
    _require_sheet(X, name)
    # the local spacing over as many neighbours as joined the graph (scan lines: across the lines too)
    _, spacing = remove_outliers(X, ratio=None, k=max(_K, k_join))
    best = None
    for k in sorted({max(int(k), k_join) for k in neighbours}):
        Y = embed_isomap(X, k=k, seed=seed)
        F, folds = rim_triangulation(X, Y, spacing, rim=rim)
        if best is None or folds < best[2] - 1e-12:
            best = (k, F, folds)
        if folds <= 1e-3:   # as good as it gets on scans: skip the other graphs
            break
    k, F, folds = best
    used = np.zeros(len(X), bool)
    used[F.ravel()] = True
    remap = np.cumsum(used) - 1
    n_rim = int(len(X) - used.sum())
    idx = idx[used]
    mesh = TriMesh(P[idx], remap[F], name=name)
    param = parametrize(mesh)
    object.__setattr__(param, "method", "cloud+" + param.method)
    info = {"n_input": int(len(P)), "duplicates": int(n_dup), "outliers": int(n_out), "disconnected": int(n_disc),
            "rim": n_rim, "kept": idx, "neighbours": int(k), "folds": folds, "triangles": int(len(F)),
            "outlier_ratio": ratio, "seconds": time.perf_counter() - t0}
    return param, info
