"""Any genus, any number of boundary loops -> disk patches with four corners each.

Private helper of :mod:`nurbsfit.segment`, used for the topologies that the cube, cylinder and
torus layouts do not cover (genus >= 2, genus 1 with two or more holes, genus 0 with three or
more boundary loops).  The method is the classic route from a cell decomposition to a quad
layout, in three steps, each of which is guaranteed on a manifold mesh:

1. **Disk regions** (a geodesic Voronoi partition).  Seeds by farthest-point sampling on the
   edge graph (``scipy.sparse.csgraph.dijkstra``, ``min_only``), every vertex to its nearest
   seed, every triangle to the majority of its vertices, the labels cleaned
   (:func:`~nurbsfit.segment._meshgraph.clean_labels`).  Every region must be a topological
   disk (one component, one simple boundary loop, Euler characteristic 1) with at least two
   corners (vertices where its neighbour changes, the junctions).  A region that is not --
   it wraps around a handle or a hole -- gets a new seed at its vertex farthest from its own
   seed (across the handle), and the partition is redone.  This always ends: regions smaller
   than the shortest non-contractible loop are disks.
   Then neighbouring regions that share one side are merged, roundest union first, while the
   union's isoperimetric quotient ``P^2 / (4 pi A)`` stays at most a level of ``MERGE_LEVELS``
   (2, 3, 4, 6; each level continues the one before): removing a side removes its two junctions,
   and a closed layout of trivalent regions has ``V_junctions - chi`` quads, so each merge saves
   two.  The layouts of every level and of the unmerged partition are tried, the most merged
   first; the first within the rules below is kept (measured on the generated plates: genus 2 at
   7.8k vertices 41 -> 17 patches, a pair of pants 21 -> 4, genus 1 with two holes 33 -> 12; a
   single level of 2 gave 32, 18 and 18).  Merging stops where two neighbours share two sides (the
   union would be an annulus), so a genus-2 surface keeps about six regions.
2. **Even corners** (a T-join).  A polygon with an even number of corners splits into quads, an
   odd one does not; a midpoint (a new corner in the middle of a side) changes the parity of
   the two regions that share the side.  The sides with midpoints are a T-join of the odd
   regions in the dual graph (regions as nodes, sides as edges; free sides on the mesh
   boundary lead to one extra node with no parity), found on a spanning tree that prefers
   long sides.  Regions with two corners get midpoints on both sides first (a digon is no quad).
3. **Quads** (rungs).  A region with ``2 j > 4`` corners is cut by a *rung* -- a shortest edge
   path through its interior between two of its corners with an odd number of sides between
   them, so that both parts keep an even count -- and the parts are cut again until every part
   has four corners (``j - 1`` quads).  Of the possible rungs the one is taken that is shortest
   relative to the boundary arc it cuts off (fat parts), whose two corners reach the region's
   interior (a corner held by one triangle cannot start a path: such *bare* corners are first
   widened by moving the triangle to a neighbour, :func:`_widen_corners`), that gives two disks,
   and after which each part with more than four corners can still be cut (a one-step look-ahead).
   Twelve partitions at most are tried (another farthest-point start and two more seeds each);
   of the valid ones with every patch of >= 50 vertices and aspect ratio <= 4, the one with the
   fewest patches among the first three is kept.

The layout does not depend on the order of the mesh's vertices and faces (a test shuffles them):
each partition starts at the extreme vertex in a seeded random direction, and the ties that a
regular mesh is full of (equal graph distances, two vertices equally near a side's middle, rungs
of equal length, corners waiting to be widened, seams of equal length) are broken by a hash of
the position (:func:`_geo_hash`), never by vertex number.

Why not the special layouts' maps: a cut graph of a genus-g surface needs 2 g generator
loops and a pants or polygon-schema decomposition whose corners must then be matched
across the cuts; the Voronoi route needs only shortest paths and gives conforming corners
by construction (a vertex where three regions meet is a junction of all three, a midpoint is
a corner of both neighbours).  Why not libigl / gpytoolbox: the operations are Dijkstra and
connected components, which ``scipy.sparse.csgraph`` already has.  The patches are more
than the minimum (a closed genus-g surface with ``F`` trivalent regions gives about
``2 F + 6 (g - 1)`` quads; merging lowers ``F``); the special layouts stay in use where they apply.
"""

from __future__ import annotations

import numpy as np

from ..mesh.facets import triangle_areas
from ..errors import MeshTopologyError
from ._meshgraph import (EdgeGraph, clean_labels, cut_components, edge_length_graph, patch_boundary,
                         patch_is_disk)

__all__ = ["general_segmentation"]

#: at most this many seeds are tried before giving up
MAX_REGIONS = 400


def _geo_hash(x):
    """A pseudo-random number in [0, 1) per point of ``x``, from its position relative to the bounding
    box of ``x`` (so the same for any vertex order, scale or translation)."""
    lo = x.min(axis=0)
    span = max(float(np.ptp(x, axis=0).max()), 1e-300)
    u = (x - lo) / span
    v = np.sin(u @ np.array([127.1, 311.7, 74.7]) + 0.5) * 43758.5453
    return v - np.floor(v)


def _tie_broken_graph(x, edges, keep=None):
    """:func:`edge_length_graph` with every length stretched by a relative 1e-7 times a hash of the
    edge's midpoint: equal distances (common on regular meshes) are then ordered by position, not by
    vertex number, so the layout does not depend on the order of the mesh's vertices and faces."""
    A = edge_length_graph(x, edges, keep).tocoo()
    A.data = A.data * (1.0 + 1e-7 * _geo_hash(np.vstack([x, 0.5 * (x[A.row] + x[A.col])]))[len(x):])
    return A.tocsr()


def _fps(A, start, k, hv):
    """Farthest-point seeds from ``start``; ties go to the larger ``hv`` (a per-vertex hash)."""
    from scipy.sparse.csgraph import dijkstra

    seeds = [int(start)]
    d = dijkstra(A, indices=int(start))
    for _ in range(k - 1):
        dm = float(np.max(d))
        if not np.isfinite(dm) or dm <= 0:
            break
        near = np.flatnonzero(d >= dm * (1.0 - 1e-12))
        v = int(near[np.argmax(hv[near])])
        seeds.append(v)
        d = np.minimum(d, dijkstra(A, indices=v))
    return seeds


def _voronoi(graph: EdgeGraph, A, seeds):
    """Face labels (0 .. len(seeds)-1, cleaned, renumbered) and the vertices' seed distances."""
    from scipy.sparse.csgraph import dijkstra

    dist, _, src = dijkstra(A, indices=np.asarray(seeds), min_only=True, return_predecessors=True)
    sid = np.full(A.shape[0], -1, np.int64)
    sid[np.asarray(seeds)] = np.arange(len(seeds))
    vl = sid[src]
    f = graph.faces
    fl = vl[f]
    lab = np.where(fl[:, 1] == fl[:, 2], fl[:, 1], fl[:, 0])
    alldiff = (fl[:, 0] != fl[:, 1]) & (fl[:, 1] != fl[:, 2]) & (fl[:, 0] != fl[:, 2])
    if alldiff.any():
        j = np.argmin(dist[f[alldiff]], axis=1)
        lab[alldiff] = fl[alldiff][np.arange(int(alldiff.sum())), j]
    lab = _smooth_labels(graph, clean_labels(graph, lab))
    lab = clean_labels(graph, lab)
    _, lab = np.unique(lab, return_inverse=True)
    return lab.astype(np.int64), dist


def _smooth_labels(graph: EdgeGraph, lab, rounds: int = 3):
    """A majority filter over two rings: each triangle takes the label most triangles around its
    vertices carry (ties keep their label), which straightens zigzag seams and removes the thin
    wedges a graph-distance partition leaves on a regular grid."""
    from scipy.sparse import coo_array

    f = graph.faces
    m = len(f)
    n = graph.n_vertices
    VF = coo_array((np.ones(3 * m), (f.reshape(-1), np.repeat(np.arange(m), 3))), shape=(n, m)).tocsr()
    R = int(lab.max()) + 1
    for _ in range(rounds):
        H = coo_array((np.ones(m), (np.arange(m), lab)), shape=(m, R)).tocsr()
        vc = VF @ H                              # (n, R) label counts around each vertex
        fc = (VF.T @ vc).toarray()               # (m, R) counts over the triangles around the face's vertices
        own = fc[np.arange(m), lab]
        new = np.argmax(fc, axis=1)
        lab = np.where(fc[np.arange(m), new] > own, new, lab)
    return lab


def _tidy(graph, x, lab):
    """Short seams between close junctions merged, lone corner triangles moved (regions stay disks)."""
    from ._cube import fix_short_runs

    lab = fix_short_runs(graph, lab, int(lab.max()) + 1, max_len=3, tiebreak=_geo_hash(x))
    return _widen_corners(graph, x, lab)


def _main_interior(graph: EdgeGraph, lab, k, on):
    """Mask of the vertices in the largest connected piece of region ``k``'s interior (off its loop)."""
    from scipy.sparse import coo_array
    from scipy.sparse.csgraph import connected_components

    n = graph.n_vertices
    fk = graph.faces[lab == k]
    e = np.concatenate([fk[:, [0, 1]], fk[:, [1, 2]], fk[:, [2, 0]]])
    e = e[~on[e[:, 0]] & ~on[e[:, 1]]]
    out = np.zeros(n, bool)
    inner = np.unique(fk.reshape(-1))
    inner = inner[~on[inner]]
    if not len(inner):
        return out
    # components on the region's own vertices (local ids), not on the whole mesh
    loc = np.full(n, -1, np.int64)
    loc[inner] = np.arange(len(inner))
    ni = len(inner)
    _, comp = connected_components(coo_array((np.ones(len(e)), (loc[e[:, 0]], loc[e[:, 1]])), shape=(ni, ni)),
                                   directed=False)
    c = np.bincount(comp).argmax()
    out[inner[comp == c]] = True
    return out


def _bare_corners(graph: EdgeGraph, lab, k, hv=None):
    """Corners of region ``k`` that touch no vertex of its main interior: ``[(loop index, corner,
    its triangles)]``, ordered by the per-vertex hash ``hv`` when given."""
    loops = patch_boundary(graph, lab, k)
    if len(loops) != 1:
        return [], None
    loop, nl = loops[0]
    on = np.zeros(graph.n_vertices, bool)
    on[loop] = True
    main = _main_interior(graph, lab, k, on)
    ft = np.flatnonzero(lab == k)
    fkf = graph.faces[ft]
    out = []
    for i in [i for i in range(len(nl)) if nl[i] != nl[i - 1]]:
        c = int(loop[i])
        sel = (fkf == c).any(axis=1)
        if not main[fkf[sel]].any():
            out.append((i, c, ft[sel]))
    if hv is not None:              # by position, not by where the loop happens to start
        out.sort(key=lambda r: hv[r[1]])
    return out, nl


def _widen_corners(graph: EdgeGraph, x, lab, *, max_moves: int = 400):
    """Give a region's corner wedge to a neighbour, so that every corner reaches the region's interior.

    A rung (and a side's midpoint) must leave a corner through the region's interior; a corner
    whose triangles touch only the region's boundary or a thin neck of it has no such edge.
    Those triangles go to one of the two regions across the corner's sides: one that keeps both
    regions disks, preferring one where the moved triangles do not make a bare corner in the
    receiver, never back to a region they came from.  Repeated until no corner is bare (or
    ``max_moves``).
    """
    lab = lab.copy()
    R = int(lab.max()) + 1
    hv = _geo_hash(x)
    history = {}
    dirty = list(range(R))
    moves = 0
    while dirty and moves < max_moves:
        k = dirty.pop(0)
        bare, nl = _bare_corners(graph, lab, k, hv)
        for i, c, fc in bare:
            if (lab == k).sum() <= len(fc):
                continue
            options = []
            for to in (int(nl[i]), int(nl[i - 1])):
                if to < 0 or any(to in history.get(int(t), ()) for t in fc):
                    continue
                cand = lab.copy()
                cand[fc] = to
                if patch_is_disk(graph, cand, k)[0] and patch_is_disk(graph, cand, to)[0]:
                    before = len(bare) + len(_bare_corners(graph, lab, to)[0])
                    after = len(_bare_corners(graph, cand, k)[0]) + len(_bare_corners(graph, cand, to)[0])
                    if after < before:
                        options.append((after, to, cand))
            if not options:
                continue
            options.sort(key=lambda o: o[0])
            _, to, lab = options[0]
            for t in fc:
                history.setdefault(int(t), set()).add(k)
            moves += 1
            dirty += [k] + [to] * (to not in dirty)
            break
    return lab


#: merge levels: neighbouring regions are merged while their union's isoperimetric quotient
#: P^2 / (4 pi A) is at most the level (a disk: 1, a square: 1.27, a 2:1 rectangle: 1.43, a 4:1 one:
#: 2.0); each level continues the merges of the one before, and the layouts of all levels are compared
MERGE_LEVELS = (2.0, 3.0, 4.0, 6.0)


def _merge_regions(graph: EdgeGraph, x, lab, roundness: float):
    """Merge neighbouring regions that share one side while the union stays a disk with
    ``P^2 / (4 pi A) <= roundness``.

    Removing a side between two regions removes its two junctions (where three regions met, two
    remain), and every junction removed saves a quad: a closed layout of trivalent regions has
    ``V_junctions - chi`` quads.  Greedy, the roundest union first.
    """
    lab = lab.copy()
    f = graph.faces
    fa = triangle_areas(x, f)
    while True:
        regions = _regions(graph, lab)
        if not all(r[0] for r in regions):
            return lab
        R = len(regions)
        area = np.bincount(lab, weights=fa, minlength=R)
        perim = np.array([float(np.linalg.norm(x[np.roll(r[2], -1)] - x[r[2]], axis=1).sum()) for r in regions])
        sides = _sides(regions)
        between = {}
        for sd in sides:
            ks = [k for k, _ in sd["regions"]]
            if len(ks) == 2 and ks[0] != ks[1]:
                key = (min(ks), max(ks))
                length = float(np.linalg.norm(np.diff(x[sd["verts"]], axis=0), axis=1).sum())
                between.setdefault(key, []).append(length)
        cands = []
        for (a, b), ls in between.items():
            if len(ls) != 1:
                continue              # two sides in common: the union would be an annulus
            P = perim[a] + perim[b] - 2.0 * ls[0]
            q = P * P / (4.0 * np.pi * (area[a] + area[b]))
            if q <= roundness:
                cands.append((q, a, b))
        done = False
        for q, a, b in sorted(cands):
            cand = np.where(lab == b, a, lab)
            if patch_is_disk(graph, cand, a)[0]:
                _, lab = np.unique(cand, return_inverse=True)
                lab = lab.astype(np.int64)
                done = True
                break
        if not done:
            return lab


def _regions(graph, lab):
    """Per region: (ok, why, loop, neighbour labels, run starts)."""
    out = []
    for k in range(int(lab.max()) + 1):
        ok, why = patch_is_disk(graph, lab, k)
        if not ok:
            out.append((False, why, None, None, None))
            continue
        loop, nl = patch_boundary(graph, lab, k)[0]
        starts = [i for i in range(len(nl)) if nl[i] != nl[i - 1]]
        if len(starts) < 2:
            out.append((False, f"{len(starts)} corner(s)", loop, nl, starts))
            continue
        out.append((True, "disk", loop, nl, starts))
    return out


def _sides(regions):
    """Sides (runs between consecutive corners) of all regions, matched between the two regions.

    Returns ``sides``: list of dicts with ``verts`` (the run's vertices in the first region's loop
    order, corners included), ``regions`` [(region, run index), ...] (one or two), ``nbr``.
    """
    sides, key_of = [], {}
    for k, (ok, _, loop, nl, starts) in enumerate(regions):
        b = len(loop)
        for j, s in enumerate(starts):
            e = starts[(j + 1) % len(starts)]
            cnt = (e - s) % b or b
            verts = loop[(s + np.arange(cnt + 1)) % b]
            key = (frozenset(zip(np.minimum(verts[:-1], verts[1:]).tolist(),
                                 np.maximum(verts[:-1], verts[1:]).tolist())))
            if key in key_of:
                sides[key_of[key]]["regions"].append((k, j))
            else:
                key_of[key] = len(sides)
                sides.append({"verts": verts, "regions": [(k, j)], "nbr": int(nl[s])})
    return sides


def _midpoint(x, verts, ok=None, hv=None):
    """The inner vertex of a side nearest half its length (among ``ok``; None if there is none; ties
    broken by the per-vertex hash ``hv``)."""
    if len(verts) < 3:
        return None
    seg = np.linalg.norm(np.diff(x[verts], axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    gap = np.abs(cum[1:-1] - 0.5 * cum[-1]) + 1e-9 * cum[-1] * (hv[verts[1:-1]] if hv is not None else 0.0)
    if ok is not None:
        gap = np.where(ok[verts[1:-1]], gap, np.inf)
    i = int(np.argmin(gap))
    if not np.isfinite(gap[i]):
        return None
    return int(verts[1 + i])


def _side_midpoints(graph, lab, regions, sides, x):
    """For every side, its midpoint vertex: an inner vertex with an inner edge into both regions."""
    f = graph.faces
    n = graph.n_vertices
    free = {}
    for k, r in enumerate(regions):
        on = np.zeros(n, bool)
        on[r[2]] = True
        fk = f[lab == k]
        has_in = (~on[fk]).any(axis=1)
        g = np.zeros(n, bool)
        g[fk[has_in].reshape(-1)] = True
        free[k] = g & on
    out = []
    hv = _geo_hash(x)
    for sd in sides:
        ok = np.ones(n, bool)
        for k, _ in sd["regions"]:
            ok &= free[k]
        out.append(_midpoint(x, sd["verts"], ok, hv))
    return out


def _t_join(regions, sides, x, mids):
    """Sides that get a midpoint so that every region has an even number (>= 4) of corners."""
    from scipy.sparse import coo_array
    from scipy.sparse.csgraph import breadth_first_order, minimum_spanning_tree

    R = len(regions)
    ncorner = np.array([len(r[4]) for r in regions])
    mid = np.zeros(len(sides), bool)
    long_ = np.array([m_ is not None for m_ in mids])
    # digons: midpoints on both sides
    for si, s in enumerate(sides):
        if any(ncorner[k] == 2 for k, _ in s["regions"]):
            if not long_[si]:
                return None, "a region with two corners has a one-edge side"
            mid[si] = True
    par = ncorner.copy()
    for si in np.flatnonzero(mid):
        for k, _ in sides[si]["regions"]:
            par[k] += 1
    par %= 2
    OUT = R
    if not par.any():
        return mid, "even"
    side_of = {}             # region pair -> (1 / length, side): the longest side between the two
    for si, s in enumerate(sides):
        if mid[si] or not long_[si]:
            continue
        ks = [k for k, _ in s["regions"]]
        a, b = (ks[0], ks[1]) if len(ks) == 2 else (ks[0], OUT)
        if a == b:
            continue
        length = float(np.linalg.norm(np.diff(x[s["verts"]], axis=0), axis=1).sum())
        key = (min(a, b), max(a, b))
        wt = 1.0 / max(length, 1e-300)       # long sides first in the spanning tree
        if key not in side_of or wt < side_of[key][0]:
            side_of[key] = (wt, si)
    n = R + 1
    if not side_of:
        return None, "no side long enough for a midpoint"
    pairs = np.array(list(side_of.keys()), np.int64)
    G = coo_array((np.array([v[0] for v in side_of.values()]), (pairs[:, 0], pairs[:, 1])), shape=(n, n)).tocsr()
    T = minimum_spanning_tree(G).tocoo()
    side_of = {k: v[1] for k, v in side_of.items()}
    Tsym = coo_array((np.ones(2 * T.nnz), (np.concatenate([T.row, T.col]), np.concatenate([T.col, T.row]))),
                     shape=(n, n)).tocsr()
    has_out = bool(Tsym[[OUT], :].nnz)
    p = np.concatenate([par, [0]])
    seen = np.zeros(n, bool)
    for root in ([OUT] if has_out else []) + list(range(R)):
        if seen[root]:
            continue
        order, pred = breadth_first_order(Tsym, root, directed=False, return_predecessors=True)
        seen[order] = True
        for v in order[::-1][:-1]:
            if p[v] and v != OUT:
                u = int(pred[v])
                si = side_of[(min(u, v), max(u, v))]
                mid[si] = ~mid[si]
                p[v] ^= 1
                p[u] ^= 1
        if p[root] and root != OUT:
            return None, "odd number of odd-cornered regions with no free side to absorb one"
    return mid, "t-join"


def _rung(A_free, a, b):
    """Shortest path a -> b in the graph ``A_free`` (vertex list) or None."""
    from scipy.sparse.csgraph import dijkstra

    d, pred = dijkstra(A_free, directed=False, indices=int(a), return_predecessors=True)
    if not np.isfinite(d[b]):
        return None
    path = [int(b)]
    while path[-1] != int(a):
        path.append(int(pred[path[-1]]))
    return path[::-1]


def _piece_state(x, graph, lab, t, corners):
    """Loop, loop mask and bare corners of the piece labelled ``t``."""
    loop, nl = patch_boundary(graph, lab, t)[0]
    n = graph.n_vertices
    on = np.zeros(n, bool)
    on[loop] = True
    main = _main_interior(graph, lab, t, on)
    fkf = graph.faces[lab == t]
    bare = set()
    for c in corners:
        if not main[fkf[(fkf == c).any(axis=1)]].any():
            bare.add(int(c))
    return loop, on, bare


def _middle_spoke(graph: EdgeGraph, lab, t, h, on):
    """The interior neighbour of loop vertex ``c`` that splits its fan in piece ``t`` most evenly.

    ``h``: the piece's boundary half-edge leaving ``c`` (along its loop).  The fan is walked from
    that triangle around ``c`` to the one on the loop edge arriving at it; the spokes between
    consecutive triangles are the candidates.
    """
    f = graph.faces
    spokes = []
    for _ in range(64):
        fc = int(graph.he_face[h])
        k = h - 3 * fc
        inc = 3 * fc + (k + 2) % 3                 # the half-edge (v -> c) of this face
        v = int(f[fc, (k + 2) % 3])
        tw = int(graph.he_twin[inc])
        if tw < 0 or lab[graph.he_face[tw]] != t:
            break                                   # reached the loop edge arriving at c
        spokes.append(v)
        h = tw                                      # c -> v in the next face around c
    inner = [i for i, v in enumerate(spokes) if not on[v]]
    if not inner:
        return None
    mid = (len(spokes) - 1) / 2.0
    return spokes[min(inner, key=lambda i: abs(i - mid))]


def _cut_piece(x, graph, lab, t, path, new_label):
    """Split piece ``t`` along ``path`` (an edge path between two loop vertices); the second part
    gets ``new_label``.  Returns the new labels or None when the cut does not give two pieces."""
    ft = np.flatnonzero(lab == t)
    cut = {(min(a, b), max(a, b)) for a, b in zip(path[:-1], path[1:])}
    ncomp, comp = cut_components(graph, lab == t, cut)
    if ncomp != 2:
        return None
    out = lab.copy()
    out[ft[comp == 1]] = new_label
    if not (patch_is_disk(graph, out, t)[0] and patch_is_disk(graph, out, new_label)[0]):
        return None
    return out


#: candidate rungs tried per cut (best first)
RUNG_CANDIDATES = 12


#: rung cuts tried per region in all (the search backtracks when a part cannot be cut further)
CUT_BUDGET = 80


def _rung_candidates(x, graph, lt, t, cs):
    """Rungs of piece ``t`` (corners ``cs``), best first: ``([(score, path, i, j)], bare count, out_he)``;
    ``out_he``: the piece's boundary half-edge leaving each loop vertex."""
    m = len(cs)
    lp, on, bare = _piece_state(x, graph, lt, t, cs)
    he = np.flatnonzero(lt[graph.he_face] == t)
    tw = graph.he_twin[he]
    bh = he[(tw < 0) | (lt[graph.he_face[np.maximum(tw, 0)]] != t)]
    out_he = dict(zip(graph.he_src[bh].tolist(), bh.tolist()))
    ev = graph.edges[np.unique(graph.edge_of_he[he])]
    lpp = np.stack([lp, np.roll(lp, -1)], 1)
    bkey = set(zip(np.minimum(lpp[:, 0], lpp[:, 1]).tolist(), np.maximum(lpp[:, 0], lpp[:, 1]).tolist()))
    inner_edge = np.array([(a, b) not in bkey for a, b in ev.tolist()], bool)
    pos = {int(v): i for i, v in enumerate(lp)}
    seg = np.linalg.norm(x[np.roll(lp, -1)] - x[lp], axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    L = cum[-1]
    hv = _geo_hash(x)                                # ties between equal rungs broken by position
    okv0 = ~on
    keep0 = inner_edge & okv0[ev[:, 0]] & okv0[ev[:, 1]]
    A_in = _tie_broken_graph(x, ev, keep0)           # the piece's interior
    trial = []
    for i in range(m):
        for j in range(i + 3, m, 2):
            if m - (j - i) < 3:
                continue
            a, b = cs[i], cs[j]
            if a in bare or b in bare:
                continue
            arc = (cum[pos[b]] - cum[pos[a]]) % L
            arc = min(arc, L - arc)
            # leave each corner through the middle spoke of its fan, so that both parts keep
            # about half of it (a corner held by one triangle cannot start the next rung)
            va = _middle_spoke(graph, lt, t, out_he[a], on)
            vb = _middle_spoke(graph, lt, t, out_he[b], on)
            path = None
            if va is not None and vb is not None:
                mid_path = [va] if va == vb else _rung(A_in, va, vb)
                if mid_path is not None:
                    path = [a] + mid_path + [b]
            if path is None:
                okv = okv0.copy()
                okv[[a, b]] = True
                keep = inner_edge & okv[ev[:, 0]] & okv[ev[:, 1]]
                path = _rung(_tie_broken_graph(x, ev, keep), a, b)
            if path is None:
                continue
            length = float(np.linalg.norm(np.diff(x[path], axis=0), axis=1).sum())
            trial.append((length / max(arc, 1e-300) * (1.0 + 1e-9 * (hv[a] + hv[b])), path, i, j))
    trial.sort(key=lambda r: r[0])
    return trial, len(bare), out_he


def _split_region(x, graph, lab, k, corners, is_mid):
    """Cut region ``k`` (corners in loop order, even count) into quads; ``(pieces, junction ends, why)``.

    Recursive, with backtracking: a polygon with ``2 j > 4`` corners is cut by one rung between
    two of its corners with an odd number of sides between them (both parts keep an even count),
    an edge path through its interior that leaves each corner through the middle of its fan; the
    rungs are tried shortest first relative to the shorter boundary arc they cut off (fat parts),
    each cut must give two disks, and the parts are cut again until all have four corners.  When
    a part cannot be cut, the search returns to the last choice (at most ``CUT_BUDGET`` cuts).  A
    split whose quads have an aspect ratio above ``MAX_ASPECT`` (long thin strips, which a big
    merged region gives when its first rungs cut off slivers) is not taken at once: the other rungs
    are tried too while the budget lasts, and the split with the smallest worst aspect is kept.
    """
    from ._cube import aspect_ratio, side_lengths

    state = {"next": int(lab.max()) + 1, "cuts": 0, "why": ""}

    def split(lt, t, cs):
        """-> (labels, [(label, corners) of its quads], junction ends, worst aspect) or None."""
        if len(cs) == 4:
            return lt, [(t, cs)], 0, aspect_ratio(side_lengths(x, graph, lt, t, cs))
        trial, n_bare, out_he = _rung_candidates(x, graph, lt, t, cs)
        if not trial:
            state["why"] = f"{len(cs)} corners, {n_bare} bare: no rung"
        best = None
        for _, path, i, j in trial[:RUNG_CANDIDATES]:
            if state["cuts"] >= CUT_BUDGET:
                if best is None:
                    state["why"] = f"cut budget ({CUT_BUDGET}) spent"
                return best
            state["cuts"] += 1
            new = state["next"]
            out = _cut_piece(x, graph, lt, t, path, new)
            if out is None:
                continue
            state["next"] += 1
            part_a = cs[i:j + 1]                    # corners i .. j: the loop stretch leaving corner i
            part_b = cs[j:] + cs[:i + 1]
            if cs[i] not in out_he:
                continue
            fa = int(graph.he_face[out_he[cs[i]]])
            la, lb = (t, new) if out[fa] == t else (new, t)
            ra = split(out, la, part_a)
            if ra is None:
                continue
            rb = split(ra[0], lb, part_b)
            if rb is None:
                continue
            ends = int(not is_mid.get(cs[i], False)) + int(not is_mid.get(cs[j], False))
            res = (rb[0], ra[1] + rb[1], ra[2] + rb[2] + ends, max(ra[3], rb[3]))
            if res[3] <= MAX_ASPECT:
                return res
            # too long and thin: other rungs are tried while the budget lasts, the best kept
            if best is None or res[3] < best[3]:
                best = res
        if best is None and trial and not state["why"]:
            state["why"] = f"{len(cs)} corners, {n_bare} bare, {len(trial)} rungs: none cuts"
        return best

    res = split(lab.copy(), k, [int(c) for c in corners])
    if res is None:
        return None, None, state["why"]
    lt, done, junction_ends, _ = res
    return [(np.flatnonzero(lt == t), cs) for t, cs in done], junction_ends, ""


def _layout(x, graph, lab, regions, mid, mids):
    """Quads of every region: ``(labels, corners, midpoints, junction rung ends), None``, or
    ``None, (failed region, why)``."""
    midv = {mids[si]: si for si in np.flatnonzero(mid)}
    labels = np.full(len(lab), -1, np.int64)
    corners_out = []
    junction_cuts = 0
    for k, (ok, _, loop, nl, starts) in enumerate(regions):
        on = set(loop.tolist())
        mids_k = [v for v in midv if v in on]
        pos = {int(v): i for i, v in enumerate(loop)}
        allc = sorted([int(loop[i]) for i in starts] + mids_k, key=lambda v: pos[v])
        pieces, jc, why = _split_region(x, graph, lab, k, allc, {v: True for v in mids_k})
        if pieces is None:
            return None, (k, why)
        junction_cuts += jc
        for faces, qd in pieces:
            labels[faces] = len(corners_out)
            corners_out.append([int(c) for c in qd])
    return (labels, np.array(corners_out, np.int64), len(midv), junction_cuts), None


#: partitions tried (each from another farthest-point start and two more seeds) until one is valid with
#: every patch of at least MIN_VERTICES vertices (on a mesh of >= 2000) and aspect ratio <= MAX_ASPECT;
#: else the best valid one (fewest rule breaks, then fewest patches)
ATTEMPTS = 12
#: valid partitions within both rules compared (the fewest patches kept) before the search stops
GOOD_ENOUGH = 3
MIN_VERTICES = 50
MAX_ASPECT = 4.0


def general_segmentation(mesh, graph: EdgeGraph, *, seed: int = 0, genus: int = 0, n_loops: int = 0):
    """Labels, corners and a record of the general layout (module docstring)."""
    x = np.asarray(mesh.vertices, np.float64)
    n = len(x)
    A = _tie_broken_graph(x, graph.edges)
    hv = _geo_hash(x)
    rng = np.random.default_rng(seed)
    centre = 0.5 * (x.min(axis=0) + x.max(axis=0))
    k0 = max(6, 4 * int(genus) + 2 * int(n_loops) + 2)
    cap = min(MAX_REGIONS, max(8, n // 40))
    tries = []
    best = None
    good = 0
    for attempt in range(ATTEMPTS):
        # the start: the extreme vertex in a random direction (a position, not a vertex number)
        direction = rng.normal(size=3)
        start = int(np.argmax((x - centre) @ direction + 1e-9 * hv))
        seeds = _fps(A, start, min(cap, k0 + 2 * attempt), hv)
        # seeds added until every region is a disk
        while True:
            lab, dist = _voronoi(graph, A, seeds)
            regions = _regions(graph, lab)
            bad = [k for k, r in enumerate(regions) if not r[0]]
            if not bad or len(seeds) >= cap:
                break
            for k in bad[:4]:
                vk = np.unique(graph.faces[lab == k].reshape(-1))
                v = int(vk[np.argmax(dist[vk])])
                if v not in seeds:
                    seeds.append(v)
        if bad:
            tries.append(f"{len(seeds)} seeds: region {bad[0]} {regions[bad[0]][1]}")
            continue
        plain = _tidy(graph, x, lab)
        variants, merged = [], plain
        for level in MERGE_LEVELS:
            nxt = _merge_regions(graph, x, merged, level)
            if int(nxt.max()) < int(merged.max()):
                merged = nxt
                variants.append((f"merged at roundness {level:g}", merged))
        # the most merged first: its layout has the fewest patches when it is within the rules (each
        # variant tidied only when it is tried: most attempts stop at the first or second)
        for variant, lab in variants[::-1] + [("voronoi", None)]:
            lab = plain if lab is None else _tidy(graph, x, lab)
            res = _try_layout(x, graph, lab, n, seeds, attempt, tries, variant)
            if res is None:
                continue
            score, labels, corners, info = res
            if best is None or score < best[0]:
                best = (score, labels, corners, info)
            if not score[0] and not score[1]:
                good += 1
                break                     # the less merged variants of this partition give more patches
        if good >= GOOD_ENOUGH:
            break
    if best is not None:
        _, labels, corners, info = best
        info["partitions_tried"] = len(tries)
        info["partitions"] = tries
        return labels, corners, info
    raise MeshTopologyError(
        f"{mesh.name}: no partition into disk regions that cut into quads found in {ATTEMPTS} tries (last: "
        f"{tries[-1]}); remesh it (e.g. isotropic remeshing, a few thousand vertices or more) or give the patches "
        "yourself (nurbsfit patches --labels)")


def _try_layout(x, graph, lab, n, seeds, attempt, tries, variant):
    """The quads of one partition: ``(score, labels, corners, info)`` or None (the reason in ``tries``)."""
    regions = _regions(graph, lab)
    bad = [k for k, r in enumerate(regions) if not r[0]]
    if bad:
        tries.append(f"{len(seeds)} seeds, {variant}: after tidying region {bad[0]} {regions[bad[0]][1]}")
        return None
    sides = _sides(regions)
    mids = _side_midpoints(graph, lab, regions, sides, x)
    mid, how = _t_join(regions, sides, x, mids)
    if mid is None:
        tries.append(f"{len(seeds)} seeds, {variant}: {how}")
        return None
    out, failed = _layout(x, graph, lab, regions, mid, mids)
    if out is None:
        k, why = failed
        tries.append(f"{len(seeds)} seeds, {variant}: region {k} ({len(regions[k][4])} corners) could "
                     f"not be cut into quads ({why})")
        return None
    labels, corners, n_mid, jc = out
    sizes = np.array([len(np.unique(graph.faces[labels == q].reshape(-1))) for q in range(len(corners))])
    from ._cube import _worst_aspect

    worst = _worst_aspect(x, graph, labels, corners)
    small = n >= 2000 and sizes.min() < MIN_VERTICES
    score = (bool(small), bool(worst > MAX_ASPECT), len(corners), worst)
    tries.append(f"{len(seeds)} seeds, {variant}: valid, {len(regions)} regions, {len(corners)} patches, "
                 f"smallest {sizes.min()} vertices, worst aspect {worst:.2f}")
    return score, labels, corners, {
        "method": "geodesic Voronoi regions (round neighbours merged), T-join midpoints, recursive rungs",
        "regions": len(regions), "seeds": len(seeds), "variant": variant, "midpoints": int(n_mid),
        "rungs_at_junctions": int(jc), "partition": attempt + 1,
        "smallest_patch_vertices": int(sizes.min()), "worst_aspect_ratio": float(worst)}
