"""Small combinatorial helpers for segmentation: edges, face adjacency, patch boundaries.

Private helper of :mod:`nurbsfit.segment`.  Everything is vectorised numpy plus
``scipy.sparse.csgraph``; the mesh is a closed or open, manifold, consistently oriented
triangle mesh (checked by :func:`nurbsfit.segment.segment` before these run).
"""

from __future__ import annotations

import numpy as np

__all__ = ["EdgeGraph", "edge_graph", "cotan_weights", "label_components", "patch_boundary",
           "clean_labels", "cut_components", "edge_length_graph"]


class EdgeGraph:
    """Half-edges of a triangle mesh.

    Attributes
    ----------
    faces : (m, 3) int64
    he_src, he_dst : (3m,) int64, half-edge ``3 f + k`` runs from corner k to corner k+1 of face f
    he_twin : (3m,) int64, the opposite half-edge (-1 on a boundary)
    he_face : (3m,) int64
    edge_of_he : (3m,) int64, undirected edge id of each half-edge
    edges : (e, 2) int64, undirected edges (sorted vertex pair)
    """

    def __init__(self, faces, n_vertices):
        f = np.asarray(faces, np.int64)
        m = len(f)
        self.faces = f
        self.n_vertices = int(n_vertices)
        self.he_src = f.reshape(-1)
        self.he_dst = np.roll(f, -1, axis=1).reshape(-1)
        self.he_face = np.repeat(np.arange(m), 3)
        lo = np.minimum(self.he_src, self.he_dst)
        hi = np.maximum(self.he_src, self.he_dst)
        key = lo * np.int64(n_vertices) + hi
        uniq, inv = np.unique(key, return_inverse=True)
        self.edge_of_he = inv
        self.edges = np.stack([uniq // n_vertices, uniq % n_vertices], axis=1)
        # twins: the two half-edges of one undirected edge
        order = np.argsort(inv, kind="stable")
        twin = np.full(3 * m, -1, np.int64)
        inv_s = inv[order]
        same = inv_s[1:] == inv_s[:-1]
        a, b = order[:-1][same], order[1:][same]
        twin[a] = b
        twin[b] = a
        self.he_twin = twin

    def face_neighbours(self) -> np.ndarray:
        """(m, 3) face across each half-edge of every face (-1 on a boundary)."""
        t = self.he_twin
        nb = np.where(t >= 0, self.he_face[np.maximum(t, 0)], -1)
        return nb.reshape(-1, 3)


def edge_graph(mesh) -> EdgeGraph:
    return EdgeGraph(mesh.faces, mesh.n_vertices)


def edge_length_graph(x, edges, keep=None):
    """Symmetric (n, n) csr graph of the ``edges`` (those with ``keep``) weighted by their length, n = len(x)."""
    from scipy.sparse import coo_array

    e = edges if keep is None else edges[keep]
    n = len(x)
    w = np.linalg.norm(x[e[:, 0]] - x[e[:, 1]], axis=1) + 1e-300
    return coo_array((np.concatenate([w, w]), (np.concatenate([e[:, 0], e[:, 1]]),
                                              np.concatenate([e[:, 1], e[:, 0]]))), shape=(n, n)).tocsr()


def cotan_matrix(vertices, faces):
    """Symmetric cotangent edge weights ``(cot α + cot β) / 2``, unclamped (may be <= 0 on obtuse triangles).

    Returns
    -------
    scipy.sparse.csr_array (n, n) with the weights off the diagonal (zero diagonal)
    """
    from scipy.sparse import coo_array

    x = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    n = len(x)
    rows, cols, vals = [], [], []
    for k in range(3):
        i, j, o = f[:, (k + 1) % 3], f[:, (k + 2) % 3], f[:, k]
        a, b = x[i] - x[o], x[j] - x[o]
        cr = np.linalg.norm(np.cross(a, b), axis=1)
        cot = np.einsum("ij,ij->i", a, b) / np.maximum(cr, 1e-300)
        rows += [i, j]
        cols += [j, i]
        vals += [0.5 * cot, 0.5 * cot]
    W = coo_array((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()
    W.sum_duplicates()
    return W


def cotan_weights(vertices, faces, *, floor: float = 1e-3):
    """Symmetric edge weights ``(cot α + cot β) / 2`` clamped below at ``floor`` times their mean.

    Clamping keeps every weight positive, so that the discrete maximum principle holds
    (a harmonic function has no interior extremum, hence on a sphere with two poles no
    saddle and every level set is one loop) while keeping the cotangent Laplacian's
    near-conformality on well-shaped triangles.

    Returns
    -------
    scipy.sparse.csr_array (n, n) with the weights off the diagonal (zero diagonal)
    """
    W = cotan_matrix(vertices, faces)
    pos = W.data[W.data > 0]
    lo = floor * (float(pos.mean()) if pos.size else 1.0)
    W.data = np.maximum(W.data, lo)
    return W


def laplacian(W):
    """``L = D - W`` (csr)."""
    from scipy.sparse import diags_array

    d = np.asarray(W.sum(axis=1)).ravel()
    return (diags_array(d) - W).tocsr()


def label_components(graph: EdgeGraph, labels) -> np.ndarray:
    """Component id of every face among the faces of its own label (joined across edges)."""
    from scipy.sparse import coo_array
    from scipy.sparse.csgraph import connected_components

    lab = np.asarray(labels)
    m = len(lab)
    t = graph.he_twin
    he = np.flatnonzero(t >= 0)
    fa, fb = graph.he_face[he], graph.he_face[t[he]]
    keep = lab[fa] == lab[fb]
    A = coo_array((np.ones(int(keep.sum())), (fa[keep], fb[keep])), shape=(m, m))
    _, comp = connected_components(A, directed=False)
    return comp


def cut_components(graph: EdgeGraph, inside, cut) -> tuple[int, np.ndarray]:
    """Pieces of the faces ``inside`` (bool mask), joined across the edges that are not in ``cut``.

    ``cut``: a set of sorted vertex pairs ``(a, b)``, ``a < b``.  Returns ``(number of pieces, piece
    of every face of np.flatnonzero(inside), in that order)``.
    """
    from scipy.sparse import coo_array
    from scipy.sparse.csgraph import connected_components

    inside = np.asarray(inside, bool)
    fk = np.flatnonzero(inside)
    he = np.flatnonzero(inside[graph.he_face])
    t = graph.he_twin
    hh = he[t[he] >= 0]
    hh = hh[inside[graph.he_face[t[hh]]]]
    a, b = graph.he_src[hh], graph.he_dst[hh]
    n = np.int64(graph.n_vertices)
    key = np.minimum(a, b) * n + np.maximum(a, b)
    cut_key = np.array([int(p) * int(n) + int(q) for p, q in cut], np.int64)
    keep = ~np.isin(key, cut_key)
    loc = np.full(len(inside), -1, np.int64)
    loc[fk] = np.arange(len(fk))
    A = coo_array((np.ones(int(keep.sum())), (loc[graph.he_face[hh[keep]]], loc[graph.he_face[t[hh[keep]]]])),
                  shape=(len(fk), len(fk)))
    return connected_components(A, directed=False)


def clean_labels(graph: EdgeGraph, labels, *, passes: int = 50) -> np.ndarray:
    """Make every label one face-connected region and remove spikes.

    1. A face whose neighbours across two or three edges carry one other label takes that
       label (removes teeth and one-face spikes; straightens seams).
    2. Every face-connected component of a label except its largest is given the label that
       most of its boundary edges border.
    Repeated until nothing changes (at most ``passes`` times).
    """
    lab = np.array(labels, np.int64)
    nb = graph.face_neighbours()
    history = []
    for _ in range(passes):
        changed = False
        history = (history + [lab.copy()])[-2:]
        # spikes
        for _inner in range(5):
            nl = np.where(nb >= 0, lab[np.maximum(nb, 0)], -1)
            diff = (nl != lab[:, None]) & (nl >= 0)
            two = np.zeros(len(lab), bool)
            new = lab.copy()
            for a, b in ((0, 1), (1, 2), (0, 2)):
                hit = diff[:, a] & diff[:, b] & (nl[:, a] == nl[:, b])
                new[hit] = nl[hit, a]
                two |= hit
            if not two.any():
                break
            lab = new
            changed = True
        # components: all but the largest of every label take the label most of their border has
        comp = label_components(graph, lab)
        nc = int(comp.max()) + 1
        sizes = np.bincount(comp, minlength=nc)
        clab = np.zeros(nc, np.int64)
        clab[comp] = lab
        order = np.lexsort((-sizes, clab))                 # by label, largest first
        first = np.ones(nc, bool)
        first[1:] = clab[order][1:] != clab[order][:-1]
        small = np.zeros(nc, bool)
        small[order[~first]] = True
        if small.any():
            fs = np.flatnonzero(small[comp])
            nbf = nb[fs]
            ok = nbf >= 0
            fsr = np.repeat(fs, 3).reshape(-1, 3)[ok]
            other = nbf[ok]
            diff = comp[other] != comp[fsr]
            cc, ll = comp[fsr][diff], lab[other][diff]
            if cc.size:
                nl_ = int(lab.max()) + 1
                key = cc * nl_ + ll
                cnt = np.bincount(key, minlength=nc * nl_).reshape(nc, nl_)
                has = cnt.sum(axis=1) > 0
                target = cnt.argmax(axis=1)
                move = small & has
                lab = np.where(move[comp], target[comp], lab)
                changed = changed or bool(move.any())
        if not changed or any(np.array_equal(lab, h) for h in history):
            break        # settled, or oscillating between two states (a checkerboard of spikes)
    return lab


def patch_boundary(graph: EdgeGraph, labels, k) -> list:
    """Boundary loops of the faces labelled ``k``, each counter-clockwise (patch on the left).

    Returns
    -------
    list of (loop vertices (b,) int64, neighbour label of each loop edge (b,) int64: the
    label across the edge from ``loop[i]`` to ``loop[i+1]``, -1 on a free boundary)
    """
    lab = np.asarray(labels)
    t = graph.he_twin
    he = np.flatnonzero(lab[graph.he_face] == k)
    other = np.where(t[he] >= 0, lab[graph.he_face[np.maximum(t[he], 0)]], -1)
    bd = he[(t[he] < 0) | (other != k)]
    nlab = np.where(t[bd] >= 0, lab[graph.he_face[np.maximum(t[bd], 0)]], -1)
    src, dst = graph.he_src[bd], graph.he_dst[bd]
    nxt = {}
    for s, d, n in zip(src.tolist(), dst.tolist(), nlab.tolist()):
        nxt.setdefault(s, []).append((d, n))
    loops = []
    used = set()
    for s0 in src.tolist():
        if s0 in used:
            continue
        loop, nl = [], []
        v = s0
        while v not in used and v in nxt:
            used.add(v)
            d, n = nxt[v][0]
            loop.append(v)
            nl.append(n)
            v = d
        loops.append((np.array(loop, np.int64), np.array(nl, np.int64)))
    return loops


def patch_is_disk(graph: EdgeGraph, labels, k) -> tuple[bool, str]:
    """Whether the faces labelled ``k`` form a disk (one component, one simple boundary loop, χ = 1)."""
    lab = np.asarray(labels)
    fs = graph.faces[lab == k]
    if len(fs) == 0:
        return False, "empty"
    from scipy.sparse import coo_array
    from scipy.sparse.csgraph import connected_components

    he = np.flatnonzero(lab[graph.he_face] == k)
    fidx = np.flatnonzero(lab == k)
    loc = np.full(len(lab), -1, np.int64)
    loc[fidx] = np.arange(len(fidx))
    tw = graph.he_twin[he]
    inner = (tw >= 0) & (lab[graph.he_face[np.maximum(tw, 0)]] == k)
    a, b = loc[graph.he_face[he[inner]]], loc[graph.he_face[tw[inner]]]
    ncomp, _ = connected_components(coo_array((np.ones(len(a)), (a, b)), shape=(len(fidx), len(fidx))),
                                    directed=False)
    if ncomp != 1:
        return False, f"{ncomp} components"
    # boundary half-edges: vertex with two outgoing boundary half-edges = pinched
    bd = he[~inner]
    V = int(np.count_nonzero(np.bincount(fs.reshape(-1), minlength=graph.n_vertices)))
    E = (3 * len(fs) + len(bd)) // 2          # an inner edge has two of the faces' half-edges, a boundary one one
    chi = V - E + len(fs)
    src = graph.he_src[bd]
    if len(src) and np.bincount(src).max() > 1:
        return False, "boundary touches itself at a vertex"
    loops = patch_boundary(graph, lab, k)
    if chi != 1 or len(loops) != 1:
        return False, f"Euler characteristic {chi}, {len(loops)} boundary loops"
    return True, "disk"
