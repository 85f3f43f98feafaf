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
   cell is cut along its diagonals (in φ) into four patches from the hole to the cell's
   corners: each has one side on the hole.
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
    from scipy.sparse.linalg import splu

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
    lu = splu(L[keep][:, keep].tocsc(), permc_spec="MMD_AT_PLUS_A")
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
            cell = lab[fa_]
            inc = lab == cell
            # position relative to the apex in φ, unwrapped to the nearest copy; the cell is cut
            # along its diagonals (in φ) into four patches from the hole to the cell's corners
            dd = cen - pa
            dd -= np.round(dd)
            s1, s2 = dd[:, 0] + dd[:, 1], dd[:, 0] - dd[:, 1]
            sub = np.where(s1 >= 0, np.where(s2 >= 0, 0, 1), np.where(s2 >= 0, 3, 2))
            lab = np.where(inc & (sub > 0), 3 + sub, lab)[real]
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

