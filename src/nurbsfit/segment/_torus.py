"""Genus-1 surfaces -> a 2 x 2 grid of disk patches (private helper of :mod:`nurbsfit.segment`).

Method:

1. A hole (one boundary loop) is closed with a cone: a virtual vertex at the loop's
   centroid joined to every loop edge; its faces are dropped again at the end.
2. Two closed, non-exact 1-forms from a tree–cotree decomposition (Eppstein): a primal
   spanning tree, a dual spanning tree of the edges not in it; the 2g = 2 edges left each
   close one dual cycle, and the 1-form is ±1 on the edges that cycle crosses.  Its period
   over the primal loop of the other edge is 0, over its own 1: a basis of the cohomology.
3. Each 1-form is made harmonic (add ``dθ``, one symmetric positive definite solve with the
   cotangent weights clamped positive), which gives the *Abel–Jacobi map* of the torus onto a
   flat torus R²/Z², a diffeomorphism for the smooth surface.
4. The basis is Gauss-reduced (an integer unimodular change) under the Dirichlet inner
   product, so that the two families of grid lines cross as nearly at right angles as the
   lattice allows.
5. Faces are labelled by ``(floor(2 φ₁), floor(2 φ₂))`` of their centroid: four cells.
   With a hole, the grid is shifted so that the hole is at the centre of its cell, and that
   cell is cut into four patches along shortest edge paths from its four corners to the hole
   vertices in the corners' directions (:func:`_cut_hole_cell`): each has one side on the
   hole, and five patches meet exactly at each of the cell's corners.
"""

from __future__ import annotations

import numpy as np

from ..errors import MeshTopologyError
from ._meshgraph import EdgeGraph, clean_labels, cotan_weights

__all__ = ["torus_segmentation", "harmonic_one_forms"]


def _tree_cotree(x, graph: EdgeGraph):
    """Undirected edge ids of the 2g generator edges (not in the tree, dual not in the cotree)."""
    from scipy.sparse import coo_array
    from scipy.sparse.csgraph import breadth_first_order, minimum_spanning_tree

    n = len(x)
    e = graph.edges
    ne = len(e)
    # primal tree: BFS tree from vertex 0 (short loops)
    A = coo_array((np.ones(2 * ne), (np.concatenate([e[:, 0], e[:, 1]]), np.concatenate([e[:, 1], e[:, 0]]))),
                  shape=(n, n)).tocsr()
    _, pred = breadth_first_order(A, 0, directed=False, return_predecessors=True)
    v = np.flatnonzero(pred >= 0)
    lo, hi = np.minimum(v, pred[v]), np.maximum(v, pred[v])
    key = lo * n + hi
    ekey = e[:, 0] * n + e[:, 1]
    in_tree = np.isin(ekey, key)
    # dual tree over edges not in the primal tree
    t = graph.he_twin
    m = len(graph.faces)
    he = np.flatnonzero((t >= 0) & (np.arange(len(t)) < t))
    eid = graph.edge_of_he[he]
    ok = ~in_tree[eid]
    fa, fb = graph.he_face[he[ok]], graph.he_face[t[he[ok]]]
    D = coo_array((np.ones(int(ok.sum())), (fa, fb)), shape=(m, m))
    T = minimum_spanning_tree(D).tocoo()
    cot = set(zip(np.minimum(T.row, T.col).tolist(), np.maximum(T.row, T.col).tolist()))
    gens = [int(k) for k, a, b in zip(eid[ok].tolist(), fa.tolist(), fb.tolist()) if (min(a, b), max(a, b)) not in cot]
    return gens, T


def harmonic_one_forms(x, graph: EdgeGraph):
    """Harmonic 1-forms (per half-edge, (k, 3m)) of a closed mesh, one per generator, and ``W``."""
    from scipy.sparse import coo_array, diags_array
    from scipy.sparse.csgraph import breadth_first_order

    m = len(graph.faces)
    n = len(x)
    gens, T = _tree_cotree(x, graph)
    # dual tree as parent pointers
    Tm = coo_array((np.ones(len(T.row) * 2), (np.concatenate([T.row, T.col]), np.concatenate([T.col, T.row]))),
                   shape=(m, m)).tocsr()
    order, parent = breadth_first_order(Tm, 0, directed=False, return_predecessors=True)
    depth = np.zeros(m, np.int64)
    for fo in order[1:]:
        depth[fo] = depth[parent[fo]] + 1
    t = graph.he_twin
    W = cotan_weights(x, graph.faces)
    d = np.asarray(W.sum(axis=1)).ravel()
    L = (diags_array(d) - W).tocsc()
    keep = np.arange(n) != 0
    from ._cube import splu_ordered

    lu = splu_ordered(L[keep][:, keep])
    src, dst = graph.he_src, graph.he_dst
    w_he = np.asarray(W[src, dst]).ravel()
    forms = []
    # half-edge between two faces (to cross from F1 into F2)
    for g in gens:
        h0 = int(np.flatnonzero(graph.edge_of_he == g)[0])
        F1, F2 = int(graph.he_face[h0]), int(graph.he_face[t[h0]])
        c = np.zeros(3 * m)
        c[h0] += 1.0
        c[t[h0]] -= 1.0
        # tree path from F2 back to F1
        a, b = F2, F1
        up_a, up_b = [a], [b]
        while a != b:
            if depth[a] >= depth[b]:
                a = int(parent[a])
                up_a.append(a)
            else:
                b = int(parent[b])
                up_b.append(b)
        path = up_a + up_b[-2::-1]
        for P1, P2 in zip(path[:-1], path[1:]):
            hs = 3 * P1 + np.arange(3)
            h = hs[(t[hs] >= 0) & (graph.he_face[np.maximum(t[hs], 0)] == P2)][0]
            c[h] += 1.0
            c[t[h]] -= 1.0
        rhs = np.bincount(src, weights=w_he * c, minlength=n)
        th = np.zeros(n)
        th[keep] = lu.solve(rhs[keep])
        forms.append(th[dst] - th[src] + c)
    return np.array(forms), w_he


def _gauss_reduce(G):
    """Integer unimodular M (2x2) with the rows of M an almost-orthogonal basis under the Gram matrix G."""
    M = np.eye(2, dtype=np.int64)

    def ip(a, b):
        return float(a @ G @ b)

    for _ in range(100):
        b1, b2 = M[0].astype(float), M[1].astype(float)
        if ip(b2, b2) < ip(b1, b1):
            M = M[::-1].copy()
            continue
        mu = int(np.round(ip(b1, b2) / ip(b1, b1)))
        if mu == 0:
            break
        M[1] = M[1] - mu * M[0]
    return M


def torus_segmentation(mesh, graph: EdgeGraph, *, hole=None, offsets: int = 3, max_short: int = 8):
    """Labels and corners of a 2 x 2 layout of a genus-1 mesh (with at most one hole; module docstring)."""
    from ._cube import _worst_aspect, checked_corners, fix_short_runs
    from ._meshgraph import EdgeGraph as _EG

    x0 = np.asarray(mesh.vertices, np.float64)
    f0 = np.asarray(mesh.faces, np.int64)
    m0 = len(f0)
    if hole is not None:
        hole = np.asarray(hole, np.int64)
        apex = len(x0)
        x = np.concatenate([x0, x0[hole].mean(axis=0)[None]])
        # the loop runs with the surface on its left; the cone faces run the other way
        cone = np.stack([np.roll(hole, -1), hole, np.full(len(hole), apex)], axis=1)
        f = np.concatenate([f0, cone])
        g = _EG(f, len(x))
    else:
        x, f, g = x0, f0, graph
    forms, w_he = harmonic_one_forms(x, g)
    if len(forms) != 2:
        raise MeshTopologyError(f"{mesh.name}: found {len(forms)} independent loops, expected 2 for genus 1; the "
                                "mesh may be damaged: repair it")
    # Dirichlet inner products (each undirected edge twice: once per half-edge), reduce the basis
    G = (forms * w_he) @ forms.T
    M = _gauss_reduce(G)
    forms = M @ forms
    m = len(f)
    # unwrapped values at the corners of every face, relative to corner 0 and a per-face base value
    # (integrate the forms along a BFS tree of the faces: the base value of each face)
    from scipy.sparse import coo_array
    from scipy.sparse.csgraph import breadth_first_order

    t = g.he_twin
    he = np.flatnonzero(t >= 0)
    D = coo_array((np.ones(len(he)), (g.he_face[he], g.he_face[t[he]])), shape=(m, m)).tocsr()
    order, parent = breadth_first_order(D, 0, directed=True, return_predecessors=True)
    phi0 = np.zeros((m, 2))          # φ at corner 0 of every face
    fr = forms.T.reshape(m, 3, 2)    # per face, per local half-edge k (corner k -> k+1)
    corner_off = np.zeros((m, 3, 2))
    corner_off[:, 1] = fr[:, 0]
    corner_off[:, 2] = fr[:, 0] + fr[:, 1]
    # vertex -> local corner index lookup
    for fo in order[1:]:
        p = int(parent[fo])
        # a vertex shared by p and fo
        vp = f[p]
        vf = f[fo]
        common = np.intersect1d(vp, vf)[0]
        kp = int(np.flatnonzero(vp == common)[0])
        kf = int(np.flatnonzero(vf == common)[0])
        phi0[fo] = phi0[p] + corner_off[p, kp] - corner_off[fo, kf]
    phic = phi0[:, None, :] + corner_off               # (m, 3, 2)
    cen = phic.mean(axis=1)
    real = np.arange(m) < m0
    best, fails = None, []
    if hole is not None:
        # the cone apex: its value from a cone face
        fa_ = m0
        ka = int(np.flatnonzero(f[fa_] == apex)[0])
        pa = phic[fa_, ka]
        shifts = [pa - 0.25]
    else:
        shifts = [np.array([a, b]) / (2.0 * offsets) for a in range(offsets) for b in range(offsets)]
    for o in shifts:
        q = np.floor(2.0 * ((cen - o) % 1.0)).astype(np.int64) % 2
        lab = 2 * q[:, 0] + q[:, 1]
        n_lab = 4
        if hole is not None:
            cell = int(lab[fa_])
            lab = clean_labels(graph, lab[real])
            lab = fix_short_runs(graph, lab, 4, max_len=max_short)
            try:
                lab = _cut_hole_cell(mesh, graph, lab, cell, hole, cen[real], pa, phic[real])
            except MeshTopologyError as exc:
                fails.append(str(exc))
                continue
            n_lab = 7
            gg = graph
        else:
            gg = g
            lab = clean_labels(gg, lab)
        lab = fix_short_runs(gg, lab, n_lab, max_len=max_short)
        corners, problems = checked_corners(gg, lab, n_lab)
        if len(np.unique(lab)) != n_lab:
            problems.append(f"{len(np.unique(lab))} patches instead of {n_lab}")
        if problems:
            fails.append("; ".join(problems))
            continue
        ar = _worst_aspect(x0, gg, lab, corners)
        if best is None or ar < best[0]:
            best = (ar, lab, corners)
    if best is None:
        what = ("a 2 x 2 grid of patches with the cell around the hole cut in four" if hole is not None
                else "a 2 x 2 grid of patches")
        raise MeshTopologyError(
            f"{mesh.name}: could not cut the genus-1 surface into {what} ({fails[0]}); remesh it (e.g. "
            "isotropic remeshing), or cut it into disks yourself and fit them with nurbsfit patches --labels")
    _, lab, corners = best
    info = {"basis_change": M.tolist(), "dirichlet_gram": (M @ G @ M.T).tolist(),
            "placements_tried": len(shifts), "placements_valid": len(shifts) - len(fails)}
    return lab, np.array(corners, np.int64), info



def _cut_hole_cell(mesh, graph, lab, cell, hole, cen, pa, phic):
    """Cut the annulus ``cell`` around the hole into four disks along shortest edge paths.

    Each path runs from one of the cell's four corners (the junctions on its outer loop) to
    the hole vertex whose direction from the hole's centre (in the flat coordinates φ) is
    nearest that corner's, through the cell's interior, avoiding the earlier paths: the cuts
    end exactly at the corners, so five patches meet there in one vertex.
    """
    from scipy.sparse import coo_array
    from scipy.sparse.csgraph import dijkstra

    from ._meshgraph import patch_boundary

    hole_set = set(np.asarray(hole).tolist())
    f = graph.faces
    lab = lab.copy()
    for _ in range(8):
        loops = patch_boundary(graph, lab, cell)
        outer = [lp for lp in loops if not set(lp[0].tolist()) <= hole_set]
        if len(loops) != 2 or len(outer) != 1:
            raise MeshTopologyError(f"the cell around the hole has {len(loops)} boundary loops, expected 2")
        loop, nl = outer[0]
        starts = [i for i in range(len(nl)) if nl[i] != nl[i - 1]]
        if len(starts) != 4:
            raise MeshTopologyError(f"the cell around the hole has {len(starts)} corners, expected 4")
        corners = loop[starts]
        # a corner whose cell faces all lie on the boundary (a corner triangle) cannot start a cut
        # along edges: that triangle goes to the neighbour before the corner, the corner moves on
        bnd = set(loop.tolist()) | hole_set
        moved = False
        for si, c in zip(starts, corners):
            fc_ = np.flatnonzero((lab == cell) & (f == c).any(axis=1))
            if set(f[fc_].reshape(-1).tolist()) <= bnd:
                lab[fc_] = int(nl[si - 1])
                moved = True
        if not moved:
            break
    x = np.asarray(mesh.vertices)
    n = len(x)
    infc = lab == cell
    # φ of every vertex of the cell (from any face holding it), relative to the hole centre
    vphi = np.full((n, 2), np.nan)
    fk = np.flatnonzero(infc)
    vphi[f[fk].reshape(-1)] = phic[fk].reshape(-1, 2)
    rel = vphi - pa
    rel -= np.round(rel)
    ang = np.arctan2(rel[:, 1], rel[:, 0])
    hole = np.asarray(hole)
    # edges of the cell
    he = np.flatnonzero(infc[graph.he_face])
    e = np.unique(graph.edge_of_he[he])
    ev = graph.edges[e]
    outer_set = set(loop.tolist())
    used = set()
    cut_edges = set()
    for c in corners:
        target = hole[int(np.argmin(np.abs(np.angle(np.exp(1j * (ang[hole] - ang[c]))))))]
        bad = (set(outer_set) | hole_set | used) - {int(c), int(target)}
        ok = np.array([(a not in bad and b not in bad) for a, b in ev.tolist()], bool)
        w = np.linalg.norm(x[ev[ok, 0]] - x[ev[ok, 1]], axis=1) + 1e-300
        A = coo_array((np.concatenate([w, w]), (np.concatenate([ev[ok, 0], ev[ok, 1]]),
                                                np.concatenate([ev[ok, 1], ev[ok, 0]]))), shape=(n, n)).tocsr()
        dist, pred = dijkstra(A, directed=False, indices=int(c), return_predecessors=True)
        if not np.isfinite(dist[target]):
            nbr = set(ev[(ev[:, 0] == c)][:, 1].tolist()) | set(ev[(ev[:, 1] == c)][:, 0].tolist())
            raise MeshTopologyError(f"no free path from a corner of the cell around the hole to the hole "
                                    f"(corner {int(c)}: {len(nbr - set(outer_set))} interior neighbours, "
                                    f"{len(used)} vertices on earlier cuts; target interior nbrs "
                                    f"{len((set(ev[ev[:, 0] == target][:, 1].tolist()) | set(ev[ev[:, 1] == target][:, 0].tolist())) - hole_set - set(outer_set))})")
        v = int(target)
        path = [v]
        while v != int(c):
            v = int(pred[v])
            path.append(v)
        used |= set(path)
        for a, b in zip(path[:-1], path[1:]):
            cut_edges.add((min(a, b), max(a, b)))
    # faces of the cell joined across edges that are not cut
    from ._meshgraph import cut_components

    ncomp, comp = cut_components(graph, infc, cut_edges)
    if ncomp != 4:
        raise MeshTopologyError(f"the cuts split the cell around the hole into {ncomp} pieces, expected 4")
    new = lab.copy()
    new[fk] = np.array([cell, 4, 5, 6])[comp]
    return new
