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

from ..mesh.facets import triangle_areas
from ..errors import MeshTopologyError
from ._meshgraph import EdgeGraph, clean_labels, cotan_weights, laplacian, patch_boundary, patch_is_disk

__all__ = ["cube_segmentation", "harmonic_cylinder", "layout_corners"]


#: above this many unknowns the harmonic maps' SuperLU takes the COLAMD column ordering: the minimum
#: degree ordering on A^T + A, a little less fill on small meshes (and kept there, so their layouts stay
#: bit for bit), ran past 185 s and 3.6 GB on the duck subdivided twice (146k vertices), COLAMD 8.5 s /
#: 547 MB there (as ``nurbsfit.param.core`` found for the shape-preserving map)
MMD_LIMIT = 50_000


def splu_ordered(A):
    """SuperLU of a sparse SPD system with the column ordering for its size (``MMD_LIMIT``)."""
    from scipy.sparse.linalg import splu

    A = A.tocsc()
    return splu(A, permc_spec="MMD_AT_PLUS_A" if A.shape[0] <= MMD_LIMIT else "COLAMD")


def _solve_spd(A, b):
    return splu_ordered(A).solve(b)


def harmonic_cylinder(x, graph: EdgeGraph, S, N):
    """``f`` (n,) and unwrapped per-face ``θ`` (m, 3 corners) of the map onto a cylinder (steps 2-3).

    ``S`` and ``N`` are vertex id arrays: one vertex (a point pole, left out of ``θ``'s
    unknowns) or a whole boundary loop (Dirichlet for ``f``, natural boundary for ``θ``).
    """
    from scipy.sparse import coo_array, diags_array
    from scipy.sparse.csgraph import dijkstra

    S = np.atleast_1d(np.asarray(S, np.int64))
    N = np.atleast_1d(np.asarray(N, np.int64))
    n = len(x)
    f = graph.faces
    m = len(f)
    W = cotan_weights(x, f)
    L = laplacian(W)
    # ---- f: Dirichlet at the poles
    fixed = np.zeros(n, bool)
    fixed[S] = True
    fixed[N] = True
    idx = np.flatnonzero(~fixed)
    fv = np.zeros(n)
    fv[N] = 1.0
    rhs = -(L[idx][:, N] @ np.ones(len(N)))
    fv[idx] = _solve_spd(L[idx][:, idx], np.asarray(rhs).ravel())
    # ---- dual path from a face at S to a face at N
    cen = x[f].mean(axis=1)
    t = graph.he_twin
    he = np.flatnonzero(t >= 0)
    fa, fb = graph.he_face[he], graph.he_face[t[he]]
    wd = np.linalg.norm(cen[fa] - cen[fb], axis=1) + 1e-300
    D = coo_array((wd, (fa, fb)), shape=(m, m)).tocsr()

    def pole_faces(P):
        inP = np.zeros(n, bool)
        inP[P] = True
        if len(P) == 1:
            return np.flatnonzero(inP[f].any(axis=1)), None
        hb = np.flatnonzero((t < 0) & inP[graph.he_src] & inP[graph.he_dst])
        return graph.he_face[hb], hb

    fS, hS = pole_faces(S)
    fN, hN = pole_faces(N)
    dist, pred = dijkstra(D, directed=True, indices=int(fS[0]), return_predecessors=True)
    kN = int(np.argmin(dist[fN]))
    end = int(fN[kN])
    path = [end]
    while path[-1] != int(fS[0]):
        path.append(int(pred[path[-1]]))
    path = path[::-1]
    c = np.zeros(3 * m)
    for F1, F2 in zip(path[:-1], path[1:]):
        hs = 3 * F1 + np.arange(3)
        h = hs[(t[hs] >= 0) & (graph.he_face[np.maximum(t[hs], 0)] == F2)][0]
        c[h] = 1.0
        c[t[h]] = -1.0
    if hS is not None:      # the path enters from the hole S through a boundary edge
        c[hS[0]] -= 1.0
    if hN is not None:      # ... and leaves into the hole N
        c[hN[kN]] += 1.0
    # ---- θ: unknowns all but point poles and one pinned vertex
    free = np.ones(n, bool)
    for P in (S, N):
        if len(P) == 1:
            free[P] = False
    tidx = np.flatnonzero(free)
    src, dst = graph.he_src, graph.he_dst
    ok = free[src] & free[dst]
    w_he = np.asarray(W[src[ok], dst[ok]]).ravel()
    rhs_t = np.bincount(src[ok], weights=w_he * c[ok], minlength=n)
    Wp = W[tidx][:, tidx]
    Lp = (diags_array(np.asarray(Wp.sum(axis=1)).ravel()) - Wp).tocsr()
    keep = np.arange(len(tidx)) != 0
    th = np.zeros(n)
    th_idx = np.zeros(len(tidx))
    th_idx[keep] = _solve_spd(Lp[keep][:, keep], rhs_t[tidx][keep])
    th[tidx] = th_idx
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
        c, nb, why = patch_junctions(graph, labels, k)
        if c is None:
            problems.append(f"patch {k} is not a disk ({why})")
        corners.append(c or [])
        nbrs.append(nb or [])
    return corners, nbrs, problems


def patch_junctions(graph: EdgeGraph, labels, k):
    """Junctions of patch ``k`` (the vertices where its neighbour changes, counter-clockwise) and the
    neighbour after each: ``(corners, neighbours, "")``, or ``(None, None, why)`` when it is no disk."""
    ok, why = patch_is_disk(graph, labels, k)
    if not ok:
        return None, None, why
    loop, nl = patch_boundary(graph, labels, k)[0]
    starts = [i for i in range(len(nl)) if nl[i] != nl[i - 1]]
    return [int(loop[i]) for i in starts], ([int(nl[i]) for i in starts] if starts else [int(nl[0])]), ""


def cube_segmentation(mesh, graph: EdgeGraph, *, seed: int = 0, offsets: int = 4, rings: int = 1, only=None,
                      ratios=(1.5, 2.5), cache=None):
    """Labels (m,) and corners (6, 4) of a cube layout of a closed genus-0 mesh (module docstring).

    Several placements of the first quarter cut (``offsets``, a quarter period apart / offsets)
    and two cap shapes are tried; the one whose worst side-length aspect ratio is smallest is kept
    (``only=(ratio, q)``: just that one, ``ratios``: these cap shapes, ``cache``: a dict that keeps
    the harmonic map between calls on the same mesh, as :func:`cylinder_segmentation`).

    Raises
    ------
    MeshTopologyError
        No placement gives a valid cube layout (the message says what failed).
    """
    x = np.asarray(mesh.vertices, np.float64)
    c0 = x.mean(axis=0)
    _, _, vt = np.linalg.svd(x - c0, full_matrices=False)
    p0 = (x - c0) @ vt[0]
    S, N = int(np.argmin(p0)), int(np.argmax(p0))
    return cylinder_segmentation(mesh, graph, [S], [N], caps=(True, True), offsets=offsets, rings=rings, only=only,
                                 ratios=ratios, cache=cache, what="a cube layout" if rings == 1 else f"two caps and {rings} rings of four")


def disk_poles(mesh, graph: EdgeGraph, loop):
    """The vertex farthest (along edges) from the boundary loop ``loop``."""
    from scipy.sparse import coo_array
    from scipy.sparse.csgraph import dijkstra

    x = np.asarray(mesh.vertices)
    e = graph.edges
    w = np.linalg.norm(x[e[:, 0]] - x[e[:, 1]], axis=1) + 1e-300
    n = len(x)
    A = coo_array((np.concatenate([w, w]), (np.concatenate([e[:, 0], e[:, 1]]), np.concatenate([e[:, 1], e[:, 0]]))),
                  shape=(n, n)).tocsr()
    d = dijkstra(A, directed=False, indices=np.asarray(loop), min_only=True)
    return int(np.argmax(d))


def cylinder_segmentation(mesh, graph: EdgeGraph, S, N, *, caps=(True, True), offsets: int = 4,
                          what: str = "patches", ratios=(1.5, 2.5), rings: int = 1, only=None, cache=None):
    """Caps at the poles (where asked) and the band between them cut into ``rings`` rings of four quarters.

    ``S``, ``N``: a point pole (one vertex id) or a boundary loop each.  The rings are
    equal intervals of ``f`` over the band (level sets of ``f``: loops).  Labels: ring j,
    quarter q -> 4 j + q, then the caps (S first).  Returns ``(labels, corners (k, 4), info)``.
    ``only=(ratio, q)`` tries just that cap shape and quarter placement (``info["choice"]`` of a run).
    ``cache``: a dict (one per mesh and graph) that keeps the harmonic map of these poles between calls.
    """
    x = np.asarray(mesh.vertices, np.float64)
    f = graph.faces
    m = len(f)
    S = np.atleast_1d(np.asarray(S, np.int64))
    N = np.atleast_1d(np.asarray(N, np.int64))
    c0 = x.mean(axis=0)
    _, _, vt = np.linalg.svd(x - c0, full_matrices=False)
    key = ("cylinder", tuple(S.tolist()), tuple(N.tolist()))
    if cache is not None and key in cache:
        fv, T = cache[key]
    else:
        fv, T = harmonic_cylinder(x, graph, S, N)
        if cache is not None:
            cache[key] = (fv, T)
    fc = fv[f].mean(axis=1)
    area = triangle_areas(x, f)
    order = np.argsort(fc, kind="stable")
    tc = T.mean(axis=1) % 1.0
    n_caps = int(caps[0]) + int(caps[1])
    rings = max(1, int(rings))
    n_lab = 4 * rings + n_caps
    best = None
    fails = []
    tried = 0
    for ratio in ((only[0],) if only else ratios if n_caps else ratios[:1]):
        base = np.full(m, -1, np.int64)
        lab_S, lab_N = 4 * rings, 4 * rings + int(caps[0])
        kS = kN = 0
        if caps[0]:
            kS = _cap_size(graph, x, order, area, ratio=ratio)
            base[order[:kS]] = lab_S
            if len(S) == 1:
                base[(f == S[0]).any(axis=1)] = lab_S
        if caps[1]:
            kN = _cap_size(graph, x, order[::-1], area, ratio=ratio)
            base[order[::-1][:kN]] = lab_N
            if len(N) == 1:
                base[(f == N[0]).any(axis=1)] = lab_N
        if not np.any(base < 0):
            fails.append("the caps cover the whole surface")
            continue
        # the quarter centred on the second principal direction: θ at the band face farthest along it
        bf = np.flatnonzero(base < 0)
        theta_ref = tc[bf[int(np.argmax((x[f[bf]].mean(axis=1) - c0) @ vt[1]))]]
        for q in ((only[1],) if only else range(offsets)):
            tried += 1
            th0 = theta_ref - 0.125 + 0.25 * q / offsets
            lab = base.copy()
            band = lab < 0
            lab[band] = np.floor(4.0 * ((tc[band] - th0) % 1.0)).astype(np.int64) % 4
            if rings > 1:
                fb = fc[band]
                lo_, hi_ = float(fb.min()), float(fb.max())
                ring = np.clip(np.floor(rings * (fb - lo_) / max(hi_ - lo_, 1e-300)), 0, rings - 1).astype(np.int64)
                lab[band] += 4 * ring
            lab = clean_labels(graph, lab)
            lab = fix_short_runs(graph, lab, n_lab)
            corners, problems = checked_corners(graph, lab, n_lab)
            if problems:
                fails.append("; ".join(problems))
                continue
            ar = _worst_aspect(x, graph, lab, corners)
            if best is None or ar < best[0]:
                best = (ar, lab, corners, ratio, kS, kN, q)
    if best is None:
        raise MeshTopologyError(
            f"{mesh.name}: could not cut the surface into {what} ({fails[0] if fails else 'no placement'}); "
            "the mesh may have very thin parts or badly shaped triangles: remesh it (e.g. isotropic "
            "remeshing) or give the patches yourself (nurbsfit patches --labels)")
    _, lab, corners, ratio, kS, kN, qbest = best
    info = {"poles": [S.tolist() if len(S) > 1 else int(S[0]), N.tolist() if len(N) > 1 else int(N[0])],
            "cap_faces": [int(kS), int(kN)], "cap_ratio": ratio, "rings": rings, "choice": [ratio, int(qbest)],
            "placements_tried": tried, "placements_valid": tried - len(fails)}
    return lab, np.array(corners, np.int64), info


def checked_corners(graph: EdgeGraph, labels, n_patches: int, *, cube: bool = False):
    """Corners of every patch (run starts of its boundary), or the problems found.

    Every patch must be a disk whose boundary has exactly four runs (maximal stretches with
    one neighbour, or free), so that its four corners are the junctions.
    """
    corners, nbrs, problems = layout_corners(graph, labels, n_patches)
    if not problems:
        for k in range(n_patches):
            if len(corners[k]) != 4:
                problems.append(f"patch {k} has {len(corners[k])} junctions with neighbours {nbrs[k]}")
    return corners, problems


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


def fix_short_runs(graph: EdgeGraph, labels, n_patches: int, *, max_len: int = 3, passes: int = 20,
                   tiebreak=None):
    """Remove short seams where four patches nearly meet at one point.

    A patch with more than four boundary runs whose shortest run is at most ``max_len``
    edges (two diagonal patches touching along a few edges at a junction of four) gives the
    faces along that run to the patch of the preceding run, so that the four patches meet at
    one vertex.  ``tiebreak``: a per-vertex number; runs of equal length are then taken in its
    order (by the run's first vertex) instead of the loop's, which starts at a vertex-order
    dependent place.
    """
    lab = np.array(labels, np.int64)
    n = graph.n_vertices
    for _ in range(passes):
        changed = False
        for k in range(n_patches):
            loops = patch_boundary(graph, lab, k)
            if len(loops) != 1:
                continue
            loop, nl = loops[0]
            b = len(nl)
            starts = [i for i in range(b) if nl[i] != nl[i - 1]]
            if len(starts) <= 4:
                continue
            runs = [(s, (starts[(j + 1) % len(starts)] - s) % b or b, int(nl[s])) for j, s in enumerate(starts)]
            seams = [q for q in range(len(runs)) if runs[q][2] >= 0]      # free runs are kept
            if not seams:
                continue
            if tiebreak is None:
                j = min(seams, key=lambda q: runs[q][1])
            else:
                j = min(seams, key=lambda q: (runs[q][1], tiebreak[loop[runs[q][0]]]))
            s, ln, r = runs[j]
            if ln > max_len:
                continue
            verts = loop[(s + np.arange(ln + 1)) % b]        # the run's vertices, in loop order
            in_k = lab == k
            trial = None
            now = _excess(graph, lab, n_patches)
            # give the patch's faces at the run's vertices (but its first / last) to the patch of the
            # run after / before, so that the short seam ends in one junction of four; keep the
            # choice that leaves the fewest junctions beyond four per patch
            near = np.isin(graph.faces, verts).any(axis=1)
            around = sorted(set(np.unique(lab[near]).tolist()) - {k, r})
            cands = [(vs, to) for vs in (verts[1:], verts[:-1], verts) for to in around]
            for vs, to in cands:
                faces = np.flatnonzero(in_k & np.isin(graph.faces, vs).any(axis=1))
                cand = lab.copy()
                cand[faces] = to
                if patch_is_disk(graph, cand, k)[0] and patch_is_disk(graph, cand, to)[0]:
                    sc = _excess(graph, cand, n_patches)
                    if sc < now:
                        trial, now = cand, sc
            if trial is None:
                continue
            lab = trial
            changed = True
        if not changed:
            break
    return lab


def _excess(graph, lab, n_patches) -> int:
    """Junctions beyond four, summed over the patches (a patch that is not one loop counts 100)."""
    tot = 0
    for k in range(n_patches):
        loops = patch_boundary(graph, lab, k)
        if len(loops) != 1:
            tot += 100
            continue
        nl = loops[0][1]
        tot += max(0, int(np.count_nonzero(nl != np.roll(nl, 1))) - 4)
    return tot
