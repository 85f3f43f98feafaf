"""Split a squeezed patch into five four-sided patches: a cap and a frame (private helper of :mod:`nurbsfit.segment`).

Why: a protrusion inside a patch (a penguin's flipper or foot inside a face of the cube
layout) is squeezed by the patch's shape-preserving map into a tiny part of the square
(mean area distortion 1e3-1e4, single triangles 1e5): no knot vector reaches it, and no
choice of poles or rings removes it (the protrusion stays inside some face).  Splitting
only that patch must keep the layout conforming: every patch a disk with four corners and
no T-junction on a neighbour.  The *inset* does so: the patch ``P`` becomes

* a **cap** around the protrusion's tip: the superlevel set ``{g > c}`` of the harmonic
  function ``g`` with ``g = 0`` on ``P``'s boundary and ``g = 1`` at the tip (a disk by the
  maximum principle), its size by the square-like rule of the cube caps
  (area ≈ 1.5 (perimeter / 4)²);
* four **frame** patches between ``P``'s sides and the cap: the annulus ``P \\ cap`` cut
  along shortest edge paths from ``P``'s four corners to four points of the cap's boundary
  (equal arc length apart, turned to match the corners' directions in ``P``'s map).

``P``'s four sides stay whole (each is the outer side of one frame patch), so every
neighbour keeps its corners; ``P``'s corners gain one patch each, the cap's corners are
shared by three.  The tip is the point of the squeezed region (triangles whose share of
the square is below 1/100 of their share of the surface) farthest (along edges) from
``P``'s boundary.  A split is kept only when every new patch is a disk with four corners,
has at least ``min_vertices`` vertices and a smaller mean area distortion than ``P``.
"""

from __future__ import annotations

import numpy as np

from ..mesh.facets import triangle_areas
from ._meshgraph import EdgeGraph, cotan_weights, edge_length_graph, laplacian, patch_boundary, patch_is_disk

__all__ = ["patch_area_distortion", "inset_split", "map_key"]


def _sub(x, f, lab, k):
    from ..mesh import TriMesh

    fk = f[lab == k]
    used, inv = np.unique(fk.reshape(-1), return_inverse=True)
    return TriMesh(x[used], inv.reshape(-1, 3), name=f"patch {k}"), used


def map_key(f, lab, k, corners_k):
    """Key of patch ``k``'s map in a cache: its faces and its corners (any turn of them: the same map)."""
    return (hash(np.flatnonzero(np.asarray(lab) == k).tobytes()), frozenset(int(c) for c in corners_k))


def patch_area_distortion(x, f, lab, k, corners_k, *, cache=None):
    """Mean and max area distortion of patch ``k``'s map onto the square, and the map itself.

    Returns ``(mean, max, used (vertex ids), uv of those vertices, per-face ratio uv share /
    surface share)`` (the ratio of the patch's faces in the order of ``f[lab == k]``).  ``cache``:
    a dict (one per mesh) that keeps each map's quality (:class:`nurbsfit.param.MapQuality`) under
    :func:`map_key`, for the segmentation's own figures later.
    """
    from ..param import parametrize

    sub, used = _sub(x, f, lab, k)
    loc = np.array([int(np.searchsorted(used, c)) for c in corners_k])
    par = parametrize(sub, corners=loc)
    q = par.quality
    if cache is not None:
        cache[map_key(f, lab, k, corners_k)] = q
    uv = np.asarray(par.uv)[: len(used)]
    fl = np.asarray(sub.faces)
    a3 = triangle_areas(sub.vertices, fl)
    d1, d2 = uv[fl[:, 1]] - uv[fl[:, 0]], uv[fl[:, 2]] - uv[fl[:, 0]]
    auv = np.abs(0.5 * (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]))
    ratio = (auv / max(auv.sum(), 1e-300)) / np.maximum(a3 / max(a3.sum(), 1e-300), 1e-300)
    return float(q.area_distortion_mean), float(q.area_distortion_max), used, uv, ratio


def _junctions(graph, lab, k) -> int:
    loops = patch_boundary(graph, lab, k)
    if len(loops) != 1:
        return -1
    nl = loops[0][1]
    return int(np.count_nonzero(nl != np.roll(nl, 1)))


def inset_split(x, graph: EdgeGraph, lab, k, corners_k, new_ids, *, uv=None, ratio=None, squeeze=1e-2,
                min_vertices: int = 0, cap=None, avoid=None, tip=None, contain=None):
    """Labels with patch ``k`` split into a frame of four (``k`` and ``new_ids[:3]``) and a cap (``new_ids[3]``).

    Returns ``(labels, why)``: the new labels (None when the split is not possible) and a short
    reason when it is not.  At a corner of ``k`` without a neighbour inside ``k`` (a corner
    triangle) ``k`` first grows by the fan of a seam vertex next to it (see the comment), so that
    a cut can start there; the neighbour that gives the fan changes too.  ``cap``: a mask over
    all faces giving the cap (inside ``k``, off its boundary: a filled hole,
    :mod:`nurbsfit.segment._holes`) instead of the superlevel set around the squeezed tip;
    ``avoid``: a mask over the vertices the frame's cuts must not pass (other holes); ``tip``: the
    cap's tip (a vertex id) instead of the squeezed one, ``contain``: faces (a mask) the cap must hold.
    """
    f = graph.faces
    lab = np.array(lab, np.int64)
    # a corner without a neighbour inside the patch (a corner triangle: all its faces' vertices on the
    # boundary) cannot start a cut along edges; giving the corner away would move it and break the
    # layout at a corner of four patches, so the patch grows instead: it takes the fan of one of the
    # corner's neighbours on a seam (all that vertex's faces of the one patch across that seam),
    # which puts that vertex inside the patch; kept when both patches stay disks with four corners
    for _ in range(8):
        loops = patch_boundary(graph, lab, k)
        if len(loops) != 1:
            return None, "not one boundary loop"
        loop, nbl = loops[0]
        starts = [i for i in range(len(nbl)) if nbl[i] != nbl[i - 1]]
        if len(starts) != 4:
            # corners that are not junctions (a one-patch disk: its whole boundary is free)
            pos = {int(v): i for i, v in enumerate(loop)}
            if len(corners_k) == 4 and all(int(c) in pos for c in corners_k):
                starts = sorted(pos[int(c)] for c in corners_k)
            else:
                return None, f"{len(starts)} corners"
        bset = np.zeros(graph.n_vertices, bool)
        bset[loop] = True
        cset = {int(loop[i]) for i in starts}
        changed = False
        fans = {int(loop[si]): sorted(set(f[(lab == k) & (f == loop[si]).any(axis=1)].reshape(-1).tolist())
                                      - {int(loop[si])}) for si in starts}
        inner_of = {c: {v for v in fan if not bset[v]} for c, fan in fans.items()}
        for si in starts:
            c = int(loop[si])
            fan = fans[c]
            # no neighbour inside, or one that another corner needs as its only one too
            shared = len(inner_of[c]) == 1 and any(inner_of[c] == inner_of[c2] for c2 in inner_of if c2 != c)
            if inner_of[c] and not shared:
                continue
            fixed_c = False
            for v in fan:
                if v in cset or not bset[v]:
                    continue
                nf = np.flatnonzero((lab != k) & (f == v).any(axis=1))
                other = np.unique(lab[nf])
                if len(nf) == 0 or len(other) != 1:
                    continue
                cand = lab.copy()
                cand[nf] = k
                o = int(other[0])
                if (patch_is_disk(graph, cand, k)[0] and patch_is_disk(graph, cand, o)[0]
                        and _junctions(graph, cand, k) == 4 and _junctions(graph, cand, o) == 4):
                    lab = cand
                    fixed_c = changed = True
                    break
            if not fixed_c:
                at_c = lab[(f == c).any(axis=1)]
                if len(np.unique(at_c)) == len(at_c):
                    # a layout vertex whose every face is another patch's: a split adds one more patch
                    # there, which the mesh's faces at that vertex cannot hold
                    return None, (f"corner {c} is saturated: its {len(at_c)} faces belong to {len(at_c)} different "
                                  "patches, a split would need one more")
                return None, f"corner {c} has no neighbour inside the patch and the patch cannot grow there"
            break        # the boundary changed: look again
        if not changed:
            break
        uv = ratio = None
    corners_k = [int(loop[i]) for i in starts]
    fidx = np.flatnonzero(lab == k)
    fk = f[fidx]
    used, inv = np.unique(fk.reshape(-1), return_inverse=True)
    fl = inv.reshape(-1, 3)
    xl = x[used]
    nl = len(used)
    gl = EdgeGraph(fl, nl)
    loops = patch_boundary(graph, lab, k)
    if len(loops) != 1:
        return None, "not one boundary loop"
    outer = np.searchsorted(used, loops[0][0])
    on_b = np.zeros(nl, bool)
    on_b[outer] = True
    cl = np.array([int(np.searchsorted(used, c)) for c in corners_k])
    if uv is None or ratio is None:
        _, _, _, uv, ratio = patch_area_distortion(x, f, lab, k, corners_k)
    if cap is not None:
        loc = np.asarray(cap, bool)[fidx].astype(np.int64)
        if not loc.any() or int(np.count_nonzero(cap)) != int(loc.sum()):
            return None, "the cap is not inside the patch"
    else:
        tl = None if tip is None else int(np.searchsorted(used, int(tip)))
        if tl is not None and (tl >= len(used) or used[tl] != int(tip)):
            return None, "the tip is not in the patch"
        loc = _cap_around_tip(x, xl, fl, gl, outer, on_b, ratio, squeeze, min_vertices, tip=tl)
        if isinstance(loc, str):
            return None, loc
        if contain is not None and not loc[np.asarray(contain, bool)[fidx]].all():
            return None, "the cap does not hold the faces it must"
    # the cuts: shortest in the patch's map for a given cap (a hole: it can sit near a side, where
    # shortest paths on the surface hug the side and wall a corner off; in the map, paths from
    # corners to targets in the same cyclic order do not cross), on the surface around a tip
    return _frame(graph, lab, k, fidx, used, xl if cap is None else uv, fl, gl, on_b, cl, uv, loc, new_ids,
                  None if avoid is None else np.asarray(avoid, bool)[used], mid_fans=cap is not None)


def _cap_around_tip(x, xl, fl, gl, outer, on_b, ratio, squeeze, min_vertices, tip=None):
    """The cap (a 0/1 mask over the patch's faces) around the squeezed tip, or why there is none."""
    from scipy.sparse.csgraph import dijkstra

    from ._cube import _cap_size

    nl = len(xl)
    # ---- the tip: the squeezed vertex farthest from the boundary
    A = edge_length_graph(xl, gl.edges)
    dist = dijkstra(A, directed=False, indices=outer, min_only=True)
    if tip is None:
        sq = fl[ratio < squeeze].reshape(-1)
        if sq.size == 0:
            sq = fl[int(np.argmin(ratio))]
        tip = int(sq[np.argmax(dist[sq])])
    if on_b[tip]:
        return "the squeezed region touches the patch boundary"
    # ---- g: harmonic, 0 on the boundary, 1 at the tip; the cap {g > c}
    from scipy.sparse.linalg import splu

    L = laplacian(cotan_weights(xl, fl))
    fixed = on_b.copy()
    fixed[tip] = True
    idx = np.flatnonzero(~fixed)
    g = np.zeros(nl)
    g[tip] = 1.0
    if idx.size:
        rhs = -np.asarray(L[idx][:, [tip]] @ np.ones(1)).ravel()
        g[idx] = splu(L[idx][:, idx].tocsc()).solve(rhs)
    fg = g[fl].mean(axis=1)
    order = np.argsort(-fg, kind="stable")
    area = triangle_areas(xl, fl)
    kc = _cap_size(gl, xl, order, area, ratio=1.5, lo=0.02, hi=0.25)
    # ... and at least min_vertices vertices (the vertex count grows about half as fast as the faces)
    while kc < len(order) // 2 and len(np.unique(fl[order[:kc]].reshape(-1))) < min_vertices:
        kc += max(1, (min_vertices - len(np.unique(fl[order[:kc]].reshape(-1)))))
    loc = np.zeros(len(fl), np.int64)      # 0 annulus, 1 cap
    loc[order[:kc]] = 1
    loc[(fl == tip).any(axis=1)] = 1
    return loc


def _frame(graph, lab, k, fidx, used, xl, fl, gl, on_b, cl, uv, loc, new_ids, avoid, mid_fans=False):
    """The frame of four between patch ``k``'s sides and the cap ``loc`` (module docstring); ``xl``:
    the patch's vertices in the space where the cuts are shortest (the surface or the map)."""
    from scipy.sparse.csgraph import dijkstra

    nl = len(xl)
    if not patch_is_disk(gl, loc, 1)[0]:
        return None, "the cap is not a disk"
    capv = np.unique(fl[loc == 1].reshape(-1))
    if on_b[capv].any():
        return None, "the cap reaches the patch boundary"
    ann = patch_boundary(gl, loc, 0)
    inner = [lp for lp in ann if not on_b[lp[0]].all()]
    if len(ann) != 2 or len(inner) != 1:
        return None, f"the frame has {len(ann)} boundary loops, expected 2"
    iloop = inner[0][0]
    # ---- four targets on the cap boundary: equal arc length, turned to the corners' directions in uv
    seg = np.linalg.norm(xl[np.roll(iloop, -1)] - xl[iloop], axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])[:-1] / seg.sum()
    c_uv = uv[iloop].mean(axis=0)
    ang_c = np.arctan2(*(uv[cl] - c_uv).T[::-1])
    ang_l = np.arctan2(*(uv[iloop] - c_uv).T[::-1])
    # edges of the frame; a target needs a neighbour inside the frame (off both loops) to end a cut
    ann_f = loc == 0
    he = np.flatnonzero(ann_f[gl.he_face])
    e = np.unique(gl.edge_of_he[he])
    ev = gl.edges[e]
    on_i = np.zeros(nl, bool)
    on_i[iloop] = True
    inside = ~on_b & ~on_i
    n_in = (np.bincount(ev[:, 0], weights=inside[ev[:, 1]], minlength=nl)
            + np.bincount(ev[:, 1], weights=inside[ev[:, 0]], minlength=nl))
    good = np.flatnonzero(n_in[iloop] > 0)
    if len(good) < 4:
        return None, "the cap boundary is too short for four corners"
    best = None
    for sign in (1.0, -1.0):
        for i0 in good:
            pos = [int(good[np.argmin(np.abs(((s[good] - s[i0]) - sign * j / 4.0 + 0.5) % 1.0 - 0.5))])
                   for j in range(4)]
            err = float(np.sum(np.abs(np.angle(np.exp(1j * (ang_l[pos] - ang_c))))))
            if len(set(pos)) == 4 and (best is None or err < best[0]):
                best = (err, pos)
    if best is None:
        return None, "the cap boundary is too short for four corners"
    choices = [iloop[best[1]]]
    # ... or the rim points nearest each corner's direction (a cap off the patch's centre: a hole
    # near a side), when they are four, in the corners' cyclic order
    near = [int(good[np.argmin(np.abs(np.angle(np.exp(1j * (ang_l[good] - a)))))]) for a in ang_c]
    if len(set(near)) == 4:
        order = np.argsort(np.asarray(near))
        if any(np.array_equal(np.roll(order, r), np.arange(4)) or np.array_equal(np.roll(order[::-1], r), np.arange(4))
               for r in range(4)) and not np.array_equal(iloop[near], choices[0]):
            choices.append(iloop[near])
    # ---- shortest paths from the corners to the targets through the frame, not touching each other
    def inner_nbrs(v):
        return (set(ev[ev[:, 0] == v][:, 1].tolist()) | set(ev[ev[:, 1] == v][:, 0].tolist())) & \
            set(np.flatnonzero(inside).tolist())

    def shortest(ok, a, b):
        """The shortest path over the edges ``ok`` from ``b`` back to ``a`` (vertex list), or None."""
        d, pred = dijkstra(edge_length_graph(xl, ev, ok), directed=False, indices=int(a), return_predecessors=True)
        if not np.isfinite(d[b]):
            return None
        v = int(b)
        path = [v]
        while v != int(a):
            v = int(pred[v])
            path.append(v)
        return path

    def cuts(todo, reserve):
        """The four paths in this order (None if one has no way); each keeps off the inner
        neighbours of the ends still to come that have at most ``reserve`` of them, and one
        (not its own) of each other end still to come."""
        blocked = on_b | on_i
        if avoid is not None:
            blocked = blocked | avoid
        cut = set()
        for jj, j in enumerate(todo):
            c, t = cl[j], targets[j]
            bad = blocked.copy()
            mine = nb_ends[j][0] | nb_ends[j][1]
            for j2 in todo[jj + 1:]:
                for nb in nb_ends[j2]:
                    if len(nb) <= reserve:
                        bad[list(nb)] = True
                    elif nb - mine:
                        bad[min(nb - mine)] = True      # one way in kept free for that end
            bad[c] = bad[t] = False
            ok = ~bad[ev[:, 0]] & ~bad[ev[:, 1]]
            # an edge along either loop is no cut through the frame
            ok &= ~((on_b[ev[:, 0]] & on_b[ev[:, 1]]) | (on_i[ev[:, 0]] & on_i[ev[:, 1]]))
            path = shortest(ok, c, t)
            if path is None:
                return None
            blocked[path] = True
            cut |= {(min(a, b), max(a, b)) for a, b in zip(path[:-1], path[1:])}
        return cut

    fr = fl[ann_f]

    def fan_middle(v):
        """The inner neighbour of loop vertex ``v`` in the middle of its fan in the frame (a cut that
        leaves there gives both frame patches an inner neighbour at ``v``), or None."""
        link = fr[(fr == v).any(axis=1)]
        if not len(link):
            return None
        nxt = {}
        for row in link.tolist():
            i = row.index(int(v))
            a, b = row[(i + 1) % 3], row[(i + 2) % 3]
            nxt[a] = b
        starts = set(nxt) - set(nxt.values())
        if len(starts) != 1:
            return None
        w, order = starts.pop(), []
        while w is not None and len(order) <= len(link) + 1:
            order.append(w)
            w = nxt.get(w)
        ins = [j for j, u in enumerate(order) if inside[u]]
        if not ins:
            return None
        mid = (len(order) - 1) / 2.0
        return int(order[min(ins, key=lambda j: (abs(j - mid), j))])

    def cuts_mid(todo):
        """The four paths in this order, each leaving its corner and reaching its target through the
        middle of their fans (kept free for the paths still to come), or None."""
        ends = [(fan_middle(c), fan_middle(t)) for c, t in zip(cl, targets)]
        if any(a is None or b is None for a, b in ends) or len({u for e in ends for u in e}) != 8:
            return None
        blocked = on_b | on_i
        if avoid is not None:
            blocked = blocked | avoid
        cut = set()
        for jj, j in enumerate(todo):
            bad = blocked.copy()
            for j2 in todo[jj + 1:]:
                bad[list(ends[j2])] = True
            a, b = ends[j]
            if blocked[a] or blocked[b]:
                return None
            ok = ~bad[ev[:, 0]] & ~bad[ev[:, 1]]
            inner = shortest(ok, a, b)
            if inner is None:
                return None
            path = [int(targets[j])] + inner + [int(cl[j])]
            blocked[path[1:-1]] = True
            cut |= {(min(p, q), max(p, q)) for p, q in zip(path[:-1], path[1:])}
        return cut

    # the most constrained ends first; then the other orders until one gives four free paths
    from itertools import permutations

    cut = None
    for targets in (choices if mid_fans else []):
        for todo in permutations(range(4)):
            cut = cuts_mid(list(todo))
            if cut is not None:
                break
        if cut is not None:
            break
    for targets in (choices if cut is None else []):
        nb_ends = [(inner_nbrs(c), inner_nbrs(t)) for c, t in zip(cl, targets)]
        first = sorted(range(4), key=lambda j: min(len(nb_ends[j][0]), len(nb_ends[j][1])))
        for reserve in (2, 1, 0):
            for todo in [first] + [list(q) for q in permutations(range(4)) if list(q) != first]:
                cut = cuts(todo, reserve)
                if cut is not None:
                    break
            if cut is not None:
                break
        if cut is not None:
            break
    if cut is None:
        return None, "no four separate paths from the corners to the cap"
    # ---- the frame's pieces
    from ._meshgraph import cut_components

    fa = np.flatnonzero(ann_f)
    ncomp, comp = cut_components(gl, ann_f, cut)
    if ncomp != 4:
        return None, f"the cuts split the frame into {ncomp} pieces, expected 4"
    ids = np.array([k] + list(new_ids[:3]), np.int64)
    out = np.array(lab, np.int64).copy()
    out[fidx[fa]] = ids[comp]
    out[fidx[loc == 1]] = int(new_ids[3])
    return out, ""
