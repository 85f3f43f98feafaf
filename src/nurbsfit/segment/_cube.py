"""Closed genus-0 mesh -> six patches in a cube layout (private helper of :mod:`nurbsfit.segment`).

Method (see the package docstring for why):

1. Poles ``S``, ``N``: the two vertices farthest apart along the first principal axis.
2. ``f``: the discrete harmonic function with ``f(S) = 0``, ``f(N) = 1`` (cotangent
   weights clamped positive).  Positive weights give the maximum principle: no interior
   extremum, so on a sphere (Euler: #min - #saddle + #max = 2) no saddle either, and every
   level set of ``f`` is one loop.  The sub-level set ``{f < a}`` is a disk (the bottom cap),
   ``{f > b}`` another (the top cap), ``{a < f < b}`` an annulus (the band).
3. ``θ``: the harmonic conjugate of ``f`` up to scale, the multi-valued harmonic function
   with period 1 around the poles (natural boundary condition at the poles): solved as one
   symmetric positive definite system with a jump of 1 across a dual path from a face at
   ``S`` to a face at ``N``.  ``(f, θ)`` maps the mesh onto a cylinder; level sets of ``θ``
   in the band run from one cap to the other without crossing.
4. Cap levels ``a`` and ``b``: the smallest caps around the poles whose area reaches
   1.5 × (perimeter / 4)² (a square-like patch; on a sphere this is one sixth of the
   area, as on a cube), bounded by 2 % and 1/6 of the total area.
5. The band is cut into four quarters by ``θ``; the first cut is placed so that the
   quarters are centred on the second and third principal directions.
6. Face labels from the face centroids' ``(f, θ)``; then cleaned
   (:func:`~nurbsfit.segment._meshgraph.clean_labels`) and checked: six disks, four
   junctions each, eight corners with three patches each.
"""

from __future__ import annotations

import numpy as np

from ..errors import MeshTopologyError
from ._meshgraph import EdgeGraph, clean_labels, cotan_weights, laplacian, patch_boundary, patch_is_disk

__all__ = ["cube_segmentation", "harmonic_cylinder", "layout_corners"]


def _solve_spd(A, b):
    from scipy.sparse.linalg import splu

    lu = splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A")
    return lu.solve(b)


def harmonic_cylinder(x, graph: EdgeGraph, S: int, N: int):
    """``f`` (n,) and unwrapped per-face ``θ`` (m, 3 corners) of the map onto a cylinder (steps 2-3)."""
    from scipy.sparse import coo_array
    from scipy.sparse.csgraph import dijkstra

    n = len(x)
    f = graph.faces
    m = len(f)
    W = cotan_weights(x, f)
    L = laplacian(W)
    # ---- f: Dirichlet at the poles
    free = np.ones(n, bool)
    free[[S, N]] = False
    idx = np.flatnonzero(free)
    Lff = L[idx][:, idx]
    rhs = -(L[idx][:, [N]].toarray().ravel())
    fv = np.zeros(n)
    fv[N] = 1.0
    fv[idx] = _solve_spd(Lff, rhs)
    # ---- dual path from a face at S to a face at N
    cen = x[f].mean(axis=1)
    t = graph.he_twin
    he = np.flatnonzero(t >= 0)
    fa, fb = graph.he_face[he], graph.he_face[t[he]]
    wd = np.linalg.norm(cen[fa] - cen[fb], axis=1) + 1e-300
    D = coo_array((wd, (fa, fb)), shape=(m, m)).tocsr()
    fS = int(np.flatnonzero((f == S).any(axis=1))[0])
    fN = set(np.flatnonzero((f == N).any(axis=1)).tolist())
    dist, pred = dijkstra(D, directed=True, indices=fS, return_predecessors=True)
    end = min(fN, key=lambda k: dist[k])
    path = [end]
    while path[-1] != fS:
        path.append(int(pred[path[-1]]))
    path = path[::-1]
    c = np.zeros(3 * m)
    for F1, F2 in zip(path[:-1], path[1:]):
        hs = 3 * F1 + np.arange(3)
        h = hs[(t[hs] >= 0) & (graph.he_face[np.maximum(t[hs], 0)] == F2)][0]
        c[h] = 1.0
        c[t[h]] = -1.0
    # ---- θ: unknowns all but the poles and one pinned vertex
    src, dst = graph.he_src, graph.he_dst
    ok = free[src] & free[dst]
    w_he = np.asarray(W[src[ok], dst[ok]]).ravel()
    rhs_t = np.bincount(src[ok], weights=w_he * c[ok], minlength=n)
    Wp = W[idx][:, idx]
    from scipy.sparse import diags_array

    Lp = (diags_array(np.asarray(Wp.sum(axis=1)).ravel()) - Wp).tocsr()
    pin = 0
    keep = np.arange(len(idx)) != pin
    th = np.zeros(n)
    th_idx = np.zeros(len(idx))
    th_idx[keep] = _solve_spd(Lp[keep][:, keep], rhs_t[idx][keep])
    th[idx] = th_idx
    # ---- unwrapped θ at the three corners of every face
    c3 = c.reshape(-1, 3)
    T = np.zeros((m, 3))
    T[:, 0] = th[f[:, 0]]
    T[:, 1] = T[:, 0] + th[f[:, 1]] - th[f[:, 0]] + c3[:, 0]
    T[:, 2] = T[:, 1] + th[f[:, 2]] - th[f[:, 1]] + c3[:, 1]
    return fv, T


def _cap_size(graph: EdgeGraph, x, order, area, *, ratio=1.5, lo=0.02, hi=1.0 / 6.0):
    """Number of faces (in ``order``) of the smallest square-like cap (step 4)."""
    m = len(order)
    rank = np.empty(m, np.int64)
    rank[order] = np.arange(m)
    f = graph.faces
    elen = np.linalg.norm(x[graph.he_dst] - x[graph.he_src], axis=1)
    t = graph.he_twin
    other = np.where(t >= 0, rank[graph.he_face[np.maximum(t, 0)]], m + 1)
    mine = rank[graph.he_face]
    delta = np.where(other > mine, elen, -elen)
    dper = np.bincount(mine, weights=delta, minlength=m)
    per = np.cumsum(dper)
    ar = np.cumsum(area[order])
    frac = ar / ar[-1]
    good = (ar >= ratio * (per / 4.0) ** 2) & (frac >= lo)
    k = int(np.argmax(good)) if good.any() else m
    kmax = int(np.searchsorted(frac, hi))
    kmin = int(np.searchsorted(frac, lo))
    return max(min(k, kmax), kmin, 1)


def layout_corners(graph: EdgeGraph, labels, n_patches: int):
    """Corners (vertex ids at the junctions, counter-clockwise) and neighbour lists per patch.

    Returns ``(corners list of lists, neighbours list of lists, problems list of str)``.
    """
    corners, nbrs, problems = [], [], []
    for k in range(n_patches):
        ok, why = patch_is_disk(graph, labels, k)
        if not ok:
            problems.append(f"patch {k} is not a disk ({why})")
            corners.append([])
            nbrs.append([])
            continue
        loop, nl = patch_boundary(graph, labels, k)[0]
        starts = [i for i in range(len(nl)) if nl[i] != nl[i - 1]]
        corners.append([int(loop[i]) for i in starts])
        nbrs.append([int(nl[i]) for i in starts] if starts else [int(nl[0])])
    return corners, nbrs, problems


def cube_segmentation(mesh, graph: EdgeGraph, *, seed: int = 0, offsets: int = 4):
    """Labels (m,) and corners (6, 4) of a cube layout of a closed genus-0 mesh (module docstring).

    Several placements of the first quarter cut (``offsets``, a quarter period apart / offsets)
    are tried; the one whose worst side-length aspect ratio is smallest is kept.

    Raises
    ------
    MeshTopologyError
        No placement gives a valid cube layout (the message says what failed).
    """
    x = np.asarray(mesh.vertices, np.float64)
    f = graph.faces
    m = len(f)
    c0 = x.mean(axis=0)
    _, _, vt = np.linalg.svd(x - c0, full_matrices=False)
    p0 = (x - c0) @ vt[0]
    S, N = int(np.argmin(p0)), int(np.argmax(p0))
    fv, T = harmonic_cylinder(x, graph, S, N)
    fc = fv[f].mean(axis=1)
    area = 0.5 * np.linalg.norm(np.cross(x[f[:, 1]] - x[f[:, 0]], x[f[:, 2]] - x[f[:, 0]]), axis=1)
    order = np.argsort(fc, kind="stable")
    kS = _cap_size(graph, x, order, area)
    kN = _cap_size(graph, x, order[::-1], area)
    base = np.full(m, -1, np.int64)
    base[order[:kS]] = 0
    base[order[::-1][:kN]] = 5
    base[(f == S).any(axis=1)] = 0
    base[(f == N).any(axis=1)] = 5
    tc = T.mean(axis=1) % 1.0
    # the quarter centred on the second principal direction: θ at the band vertex farthest along it
    band_v = np.unique(f[base < 0])
    p1 = (x[band_v] - c0) @ vt[1]
    vb = band_v[int(np.argmax(p1))]
    fvb = int(np.flatnonzero((f == vb).any(axis=1) & (base < 0))[0]) if np.any((f == vb).any(axis=1) & (base < 0)) \
        else int(np.flatnonzero(base < 0)[0])
    theta_ref = tc[fvb]
    best = None
    fails = []
    for q in range(offsets):
        th0 = theta_ref - 0.125 + 0.25 * q / offsets
        lab = base.copy()
        band = lab < 0
        lab[band] = 1 + (np.floor(4.0 * ((tc[band] - th0) % 1.0)).astype(np.int64) % 4)
        lab = clean_labels(graph, lab)
        corners, nbrs, problems = layout_corners(graph, lab, 6)
        if not problems:
            for k in range(6):
                if len(corners[k]) != 4 or len(set(nbrs[k])) != 4 or -1 in nbrs[k]:
                    problems.append(f"patch {k} has {len(corners[k])} junctions with neighbours {nbrs[k]}")
        if not problems:
            allc = np.concatenate([np.asarray(c) for c in corners])
            u, cnt = np.unique(allc, return_counts=True)
            if len(u) != 8 or np.any(cnt != 3):
                problems.append(f"{len(u)} corner points, patches per corner {sorted(cnt.tolist())}")
        if problems:
            fails.append("; ".join(problems))
            continue
        ar = _worst_aspect(x, graph, lab, corners)
        if best is None or ar < best[0]:
            best = (ar, lab, corners)
    if best is None:
        raise MeshTopologyError(
            f"{mesh.name}: could not cut the closed surface into six patches in a cube layout ({fails[0]}); "
            "the mesh may have very thin parts or badly shaped triangles: remesh it (e.g. isotropic "
            "remeshing) or give the patches yourself (nurbsfit patches --labels)")
    _, lab, corners = best
    info = {"poles": [S, N], "cap_faces": [int(kS), int(kN)],
            "placements_tried": offsets, "placements_valid": offsets - len(fails)}
    return lab, np.array(corners, np.int64), info


def side_lengths(x, graph, labels, k, corners_k):
    """Lengths of the four sides of patch ``k`` between its corners (counter-clockwise)."""
    loop, _ = patch_boundary(graph, labels, k)[0]
    seg = np.linalg.norm(x[np.roll(loop, -1)] - x[loop], axis=1)
    pos = {int(v): i for i, v in enumerate(loop)}
    ks = [pos[int(c)] for c in corners_k]
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    L = cum[-1]
    out = []
    for a in range(len(ks)):
        s, e = ks[a], ks[(a + 1) % len(ks)]
        out.append((cum[e] - cum[s]) % L if e != s else L)
    return np.array(out)


def aspect_ratio(sides) -> float:
    """``max(r, 1/r)`` with ``r`` = (side 0 + side 2) / (side 1 + side 3)."""
    a = sides[0] + sides[2]
    b = sides[1] + sides[3]
    r = a / max(b, 1e-300)
    return float(max(r, 1.0 / max(r, 1e-300)))


def _worst_aspect(x, graph, labels, corners):
    return max(aspect_ratio(side_lengths(x, graph, labels, k, corners[k])) for k in range(len(corners)))
