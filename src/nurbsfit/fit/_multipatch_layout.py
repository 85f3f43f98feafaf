"""Patch layout of several disk meshes (paper 1 §4, steps 1 and 3): adjacency, corners, M_conn.

Private helper of :mod:`nurbsfit.fit.multipatch`.

How the layout is found
-----------------------
1. Every patch must be a disk (``nurbsfit.mesh.require_disk``).  Its boundary loop is
   ordered counter-clockwise w.r.t. the surface normal (as the map onto the square needs).
2. Boundary vertices of all patches are identified by position (tolerance ``tol`` times
   the bounding-box diagonal of all patches).  A boundary edge of patch i is a *seam
   edge* with patch j when its two end points are a boundary edge of patch j too; an
   edge found on three or more patches is an error.  Two consistently oriented patches
   run along a seam in opposite directions; the same direction is an error.
3. Each boundary loop is cut into *runs* of edges with the same neighbour (a patch, or
   none for a free boundary).  Run ends are *junctions*.  Runs shorter than
   ``collapse`` times the patch's boundary length (e.g. a seam of one mesh edge where
   four patches meet at almost one point) are collapsed: their end junctions become one
   layout node, represented by one vertex.
4. Corners: every node of a patch is a corner.  More than four -> error.  Patches with
   fewer get more: first the sharpest turn (over 30°) inside a free run (affects this
   patch only), then equal arc-length divisions of the longest free run, then the
   arc-length midpoint of the longest seam whose neighbour also needs a corner (a corner
   of both).
   Two patches glued along their whole boundaries (a closed surface cut in two) share the
   corners :func:`~nurbsfit.param.choose_corners` picks on the first.  A patch with no
   junction at all (a lone free disk) uses :func:`nurbsfit.param.choose_corners`.
5. The sides between consecutive corners are matched between neighbours (by their shared
   vertices); matched sides must start and end at the same points (within the collapse
   length).  Each patch may be rotated by a quarter turn (which corner is (0, 0)) so that
   the along-side directions of matched sides agree (u with u, v with v) where possible
   (needed when the degrees or knots differ between u and v).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError, MeshTopologyError

__all__ = ["PatchLayout", "find_layout", "SIDE_NAMES"]

#: Side k of the unit square runs from corner k to corner k + 1 (counter-clockwise).
SIDE_NAMES = ("v0", "u1", "v1", "u0")
#: parameter direction along side k (0 = u, 1 = v) and whether it decreases along the loop
_ALONG = (0, 1, 0, 1)
_SIGN = (1, 1, -1, -1)


def _fmt(p) -> str:
    return "(" + ", ".join(f"{float(c):.6g}" for c in p) + ")"


@dataclass(frozen=True, eq=False)
class PatchLayout:
    """The combinatorial layout of a set of disk patches.

    Attributes
    ----------
    n_patches : int
    boundaries : tuple of (b_i,) int64 arrays
        Counter-clockwise boundary loop of each patch, rotated to start at corner 0.
    corners : (n_patches, 4) int64
        Vertex ids (per patch) mapped to (0,0), (1,0), (1,1), (0,1).
    interfaces : tuple of dict
        ``{"patches": [i, j], "sides": [side_i, side_j], "edges": [k_i, k_j], "flip": bool,
        "n_shared": int, "corner_mismatch": float}`` for every side shared by two patches
        (``k`` = side index 0..3 = v0, u1, v1, u0; ``flip``: the along-side parameters run
        in opposite directions).  Patch i < j: i is the master.
    free_sides : tuple of (patch, side index)
    m_conn : (n_patches, n_patches) int64
        Paper 1 §4: entry ij = 1 + index of the side of patch i shared with j (first one
        when two patches share several sides), 0 when not adjacent.
    gids : tuple of (n_i,) int64 arrays
        Global id of each boundary vertex (equal for vertices at the same position; -1
        for interior vertices).
    tolerance : float
        The absolute distance below which two boundary vertices are the same point.
    notes : list of str
    """

    n_patches: int
    boundaries: tuple
    corners: np.ndarray
    interfaces: tuple
    free_sides: tuple
    m_conn: np.ndarray
    gids: tuple
    tolerance: float
    notes: list = field(default_factory=list)

    def direction_coupling(self) -> np.ndarray:
        """The matrix M of paper 1 Eq. 43, (2 n_p, 2 n_p) int64.

        Row/column ``k`` is the u direction of patch ``k`` (``k < n_p``) or the v
        direction of patch ``k - n_p``; ``M_kl = 1`` when the knot vectors of the two
        directions must be equal (they run along a shared side), symmetric, zero diagonal.
        """
        n = self.n_patches
        M = np.zeros((2 * n, 2 * n), np.int64)
        for itf in self.interfaces:
            i, j = itf["patches"]
            ki, kj = itf["edges"]
            a = i + n * _ALONG[ki]
            b = j + n * _ALONG[kj]
            if a != b:
                M[a, b] = M[b, a] = 1
        return M


class _UnionFind:
    def __init__(self, n):
        self.p = np.arange(n)

    def find(self, a):
        p = self.p
        while p[a] != a:
            p[a] = p[p[a]]
            a = p[a]
        return a

    def union(self, a, b):
        ra, rb = self.find(a), self.find(b)
        if ra != rb:
            self.p[max(ra, rb)] = min(ra, rb)


def _loop_lengths(x, loop):
    seg = np.linalg.norm(x[np.roll(loop, -1)] - x[loop], axis=1)
    return seg


def find_layout(meshes, *, tol: float = 1e-6, collapse: float = 0.02, corners=None, names=None) -> PatchLayout:
    """Find adjacency, corners, sides and M_conn of disk patches (see module docstring).

    Parameters
    ----------
    meshes : sequence of TriMesh (n_p >= 1), each a disk
    tol : float, keyword-only
        Vertices closer than ``tol`` times the bounding-box diagonal of all patches are
        the same point.
    collapse : float, keyword-only
        Runs of a boundary shorter than this fraction of the patch's boundary length are
        collapsed into a junction.
    corners : None, or a list with one entry per patch: None (automatic) or the patch's four
        corners as boundary vertex ids or (4, 3) points, counter-clockwise
        (:func:`nurbsfit.param.resolve_corners`), as the user's segmentation defines them
        (paper 1 §4 step 1); they must coincide with the neighbours' corners
    names : list of str, optional, for messages

    Returns
    -------
    PatchLayout

    Raises
    ------
    MeshTopologyError
        A patch that is not a disk, an edge on three or more patches, patches oriented
        inconsistently, a patch with more than four junctions, or sides whose corners do
        not match; the message names the patch, the edge/side and a position and says how
        to fix it.
    """
    from scipy.spatial import cKDTree

    from ..mesh import require_disk
    from ..param import boundary_turning, choose_corners
    from ..param import _meshops

    n_p = len(meshes)
    names = list(names) if names is not None else [getattr(m, "name", f"patch {i}") for i, m in enumerate(meshes)]

    def who(i):
        return f"patch {i} ({names[i]})"

    if corners is not None and len(corners) != n_p:
        raise InputError(f"corners must give one entry (None or four corners) per patch ({n_p}), "
                         f"got {len(corners)}")

    loops, xs = [], []
    for i, m in enumerate(meshes):
        try:
            require_disk(m, what=f"patch {i} of the patch layout")
        except MeshTopologyError as exc:
            msg = str(exc).replace(
                "use `nurbsfit patches`",
                "give the patches as separate files that share their seam vertices, or one mesh with a "
                "patch label per face (--labels)")
            raise MeshTopologyError(f"{who(i)}: {msg}; every patch must be a disk: cut this patch "
                                    "further or repair it") from None
        info = _meshops.analyse(m, purpose=f"patch {i} of the patch layout")
        loops.append(np.asarray(info.boundary, np.int64))
        xs.append(np.asarray(m.vertices, np.float64))
    allv = np.concatenate(xs)
    diag = float(np.linalg.norm(allv.max(axis=0) - allv.min(axis=0))) or 1.0
    eps = tol * diag

    # ---- global ids of boundary vertices by position
    pos = np.concatenate([xs[i][l] for i, l in enumerate(loops)])
    uf = _UnionFind(len(pos))
    for a, b in cKDTree(pos).query_pairs(eps, output_type="ndarray"):
        uf.union(int(a), int(b))
    root = np.array([uf.find(k) for k in range(len(pos))])
    _, gflat = np.unique(root, return_inverse=True)
    offs = np.concatenate([[0], np.cumsum([len(l) for l in loops])])
    gloop = [gflat[offs[i]:offs[i + 1]] for i in range(n_p)]
    for i in range(n_p):
        if len(np.unique(gloop[i])) != len(gloop[i]):
            k = int(np.flatnonzero(np.bincount(gloop[i]) > 1)[0])
            p = pos[np.flatnonzero(gflat == k)[0]]
            raise MeshTopologyError(f"{who(i)}: two of its boundary vertices are closer than the tolerance "
                                    f"{eps:.3g} near {_fmt(p)}; weld the mesh or pass a smaller tolerance")
    gpos = np.zeros((int(gflat.max()) + 1, 3))
    gpos[gflat] = pos

    # ---- seam edges
    edge_owner: dict = {}
    for i in range(n_p):
        g = gloop[i]
        for k in range(len(g)):
            a, b = int(g[k]), int(g[(k + 1) % len(g)])
            edge_owner.setdefault((min(a, b), max(a, b)), []).append((i, k, a < b))
    labels = [np.full(len(l), -1, np.int64) for l in loops]
    for (a, b), own in edge_owner.items():
        if len(own) > 2:
            ps = sorted({o[0] for o in own})
            raise MeshTopologyError(
                f"the boundary edge at {_fmt(gpos[a])}-{_fmt(gpos[b])} belongs to {len(own)} patches "
                f"({', '.join(who(p) for p in ps)}); a seam joins exactly two patches: split the "
                "layout so that every seam edge is shared by two patches")
    for (a, b), own in edge_owner.items():
        if len(own) == 2:
            (i, ki, di), (j, kj, dj) = own
            if i == j:
                raise MeshTopologyError(f"{who(i)}: the boundary touches itself at {_fmt(gpos[a])}; "
                                        "a patch must be a disk with a simple boundary")
            if di == dj:
                raise MeshTopologyError(
                    f"{who(i)} and {who(j)} run along their shared seam in the same direction (at "
                    f"{_fmt(gpos[a])}): their faces are oriented inconsistently; flip the faces of one "
                    "of them (nurbsfit.mesh.orient_faces) so that all normals point to the same side")
            labels[i][ki] = j
            labels[j][kj] = i

    # ---- runs and junctions per patch
    def runs_of(lab):
        b = len(lab)
        starts = [k for k in range(b) if lab[k] != lab[k - 1]]
        if not starts:
            return []
        out = []
        for n, s in enumerate(starts):
            e = starts[(n + 1) % len(starts)]
            out.append((s, (e - s) % b or b, int(lab[s])))   # (first edge, n edges, label)
        return out

    seglen = [_loop_lengths(xs[i], loops[i]) for i in range(n_p)]
    nodes = _UnionFind(len(gpos))
    junction = set()
    for i in range(n_p):
        L = seglen[i].sum()
        for (s, n, lab) in runs_of(labels[i]):
            g0 = int(gloop[i][s])
            junction.add(g0)
            idx = (s + np.arange(n)) % len(loops[i])
            if seglen[i][idx].sum() < collapse * L:
                g1 = int(gloop[i][(s + n) % len(loops[i])])
                nodes.union(g0, g1)
    notes = []
    # corners per patch: loop positions
    corner_pos = []
    for i in range(n_p):
        g = gloop[i]
        jpos = [k for k in range(len(g)) if int(g[k]) in junction]
        # group consecutive junctions of one node
        groups: dict = {}
        for k in jpos:
            groups.setdefault(nodes.find(int(g[k])), []).append(k)
        cps = []
        for r, ks in groups.items():
            if len(ks) > 1:
                # representative: the vertex that is the root's own position if present, else the first
                pick = next((k for k in ks if int(g[k]) == r), min(ks))
                cps.append(pick)
            else:
                cps.append(ks[0])
        corner_pos.append(sorted(cps))
    n_collapsed = sum(1 for r in set(nodes.find(int(j)) for j in junction)
                      if sum(nodes.find(int(j)) == r for j in junction) > 1)
    if n_collapsed:
        notes.append(f"{n_collapsed} short seam(s) (below {collapse:g} of a patch's boundary length) "
                     "collapsed into junction points")
    for i in range(n_p):
        if corners is not None and corners[i] is not None:
            continue
        if len(corner_pos[i]) > 4:
            pts = "; ".join(_fmt(xs[i][loops[i][k]]) for k in corner_pos[i][:6])
            raise MeshTopologyError(
                f"{who(i)} meets its neighbours at {len(corner_pos[i])} junctions ({pts}), but a patch "
                "mapped onto the unit square has four corners; split it into patches with at most four "
                "neighbouring sides, or merge some neighbours")

    # ---- add corners where fewer than four
    turning = [boundary_turning(meshes[i], loops[i]) for i in range(n_p)]

    def side_segments(i):
        """(start pos, end pos, edge positions, label) of the sides between consecutive corners."""
        c = corner_pos[i]
        b = len(loops[i])
        out = []
        for n, s in enumerate(c):
            e = c[(n + 1) % len(c)]
            cnt = (e - s) % b or b
            idx = (s + np.arange(cnt)) % b
            lab = labels[i][idx]
            vals, counts = np.unique(lab, return_counts=True)
            out.append((s, e, idx, int(vals[np.argmax(counts)])))
        return out

    def add_corner(i, k):
        if k not in corner_pos[i]:
            corner_pos[i] = sorted(corner_pos[i] + [k])

    start_pref = [None] * n_p
    if corners is not None:
        from ..param import resolve_corners

        for i, c in enumerate(corners):
            if c is None:
                continue
            ids = resolve_corners(meshes[i], loops[i], np.asarray(c))
            where = {int(v): k for k, v in enumerate(loops[i])}
            corner_pos[i] = sorted(where[int(v)] for v in ids)
            start_pref[i] = where[int(ids[0])]
    for i in range(n_p):
        if len(corner_pos[i]) == 0 and np.all(labels[i] < 0):
            ids = choose_corners(meshes[i], loops[i])
            where = {int(v): k for k, v in enumerate(loops[i])}
            corner_pos[i] = sorted(where[int(v)] for v in ids)
            start_pref[i] = where[int(ids[0])]      # keep choose_corners' first corner at (0, 0)
        elif len(corner_pos[i]) == 0 and len(np.unique(labels[i])) == 1:
            # two disks glued along their whole boundaries (a closed surface cut in two): the
            # corners chosen on the first are the corners of the second too
            j = int(labels[i][0])
            if corner_pos[j] or not np.all(labels[j] == i) or j < i:
                continue
            ids = choose_corners(meshes[i], loops[i])
            where = {int(v): k for k, v in enumerate(loops[i])}
            corner_pos[i] = sorted(where[int(v)] for v in ids)
            start_pref[i] = where[int(ids[0])]
            gw = {int(g): k for k, g in enumerate(gloop[j])}
            corner_pos[j] = sorted(gw[int(gloop[i][where[int(v)]])] for v in ids)
    for _ in range(8 * n_p + 8):
        need = [i for i in range(n_p) if len(corner_pos[i]) < 4]
        if not need:
            break
        done = False
        # (a) the sharpest turn inside a free side
        best = None
        for i in need:
            if not corner_pos[i]:
                continue
            for (s, e, idx, lab) in side_segments(i):
                if lab >= 0 or len(idx) < 3:
                    continue
                inner = (idx[1:] % len(loops[i]))
                cum = np.cumsum(seglen[i][idx])[:-1]
                keep = (cum > 0.1 * cum[-1]) & (cum < 0.9 * cum[-1]) if len(cum) else np.zeros(0, bool)
                if not keep.any():
                    continue
                cand = inner[keep]
                t = turning[i][cand]
                k = int(np.argmax(t))
                if t[k] > np.radians(30) and (best is None or t[k] > best[0]):
                    best = (float(t[k]), i, int(cand[k]))
        if best is not None:
            add_corner(best[1], best[2])
            continue
        # (c) equal arc-length divisions of the longest free side (all missing corners at once)
        best = None
        for i in need:
            for (s_, e_, idx, lab) in side_segments(i) if corner_pos[i] else []:
                if lab >= 0 or len(idx) < 2:
                    continue
                L = float(seglen[i][idx].sum())
                if best is None or L > best[0]:
                    best = (L, i, idx)
        if best is not None:
            _, i, idx = best
            d = 4 - len(corner_pos[i])
            cum = np.cumsum(seglen[i][idx])
            before = len(corner_pos[i])
            for q in range(1, d + 1):
                k = int(np.searchsorted(cum, q / (d + 1) * cum[-1]))
                k = min(k, len(idx) - 2) if len(idx) >= 2 else k
                add_corner(i, int((idx[k] + 1) % len(loops[i])))
            if len(corner_pos[i]) > before:
                continue
        # (b) the arc-length midpoint of the longest seam side whose neighbour needs a corner
        #     too (a corner of both).  A two-sided strip between two junctions so gets a corner
        #     in the middle of each seam and lies along the diagonal of the square; putting both
        #     on one seam (the other seam one whole side) maps it worse: on the femur patches the
        #     RMS distance rises by 40 % (C0, 10 interior knots).
        best = None
        for i in need:
            di = 4 - len(corner_pos[i])
            for (s_, e_, idx, lab) in side_segments(i) if corner_pos[i] else []:
                if lab < 0 or lab not in need:
                    continue
                k = min(di, 4 - len(corner_pos[lab]), 1)
                L = float(seglen[i][idx].sum())
                if best is None or (k, L) > (best[0], best[1]):
                    best = (k, L, i, lab, idx)
        if best is not None:
            k, _, i, j, idx = best
            cum = np.cumsum(seglen[i][idx])
            for q in range(1, k + 1):
                m = int(np.searchsorted(cum, q / (k + 1) * cum[-1]))
                m = min(m, len(idx) - 2) if len(idx) >= 2 else m
                kk = int((idx[m] + 1) % len(loops[i]))
                kj = np.flatnonzero(gloop[j] == int(gloop[i][kk]))
                if len(kj):
                    before = (len(corner_pos[i]), len(corner_pos[j]))
                    add_corner(i, kk)
                    add_corner(j, int(kj[0]))
                    done = done or (len(corner_pos[i]), len(corner_pos[j])) != before
        if done:
            continue
        break
    for i in range(n_p):
        if len(corner_pos[i]) != 4:
            raise MeshTopologyError(
                f"{who(i)}: cannot choose four corners that agree with its neighbours (found "
                f"{len(corner_pos[i])} corner(s)"
                + (f", the first at {_fmt(xs[i][loops[i][corner_pos[i][0]]])}" if corner_pos[i] else "")
                + "); its neighbours already have four corners each: cut the layout so that every patch "
                "has (up to) four sides, each shared with one neighbour or free")

    # ---- sides and their matching
    sides = []   # per patch: list of 4 (gid set, idx, label, start gid, end gid)
    for i in range(n_p):
        segs = side_segments(i)
        out = []
        for (s, e, idx, lab) in segs:
            verts = np.concatenate([idx, [(idx[-1] + 1) % len(loops[i])]])
            out.append({"gids": gloop[i][verts], "label": lab, "start": int(gloop[i][s]),
                        "end": int(gloop[i][e]), "pos": verts})
        sides.append(out)
    pairs = []
    used = set()
    for i in range(n_p):
        for a, sa in enumerate(sides[i]):
            j = sa["label"]
            if j < 0:
                continue
            if (i, a) in used:
                continue
            setA = set(sa["gids"].tolist())
            best, bestn = None, 0
            for b, sb in enumerate(sides[j]):
                if sb["label"] != i or (j, b) in used:
                    continue
                nshared = len(setA & set(sb["gids"].tolist()))
                if nshared > bestn:
                    best, bestn = b, nshared
            if best is None:
                p = xs[i][loops[i][sa["pos"][len(sa["pos"]) // 2]]]
                raise MeshTopologyError(
                    f"{who(i)}: side {SIDE_NAMES[a]} (near {_fmt(p)}) runs along {who(j)}, but no side of "
                    f"{who(j)} matches it; the corners of the two patches do not coincide there: give both "
                    "patches corners at the ends of their shared seam")
            sb = sides[j][best]
            # ends must coincide (A.start ~ B.end, A.end ~ B.start; opposite directions)
            mism = max(float(np.linalg.norm(gpos[sa["start"]] - gpos[sb["end"]])),
                       float(np.linalg.norm(gpos[sa["end"]] - gpos[sb["start"]])))
            Lside = float(seglen[i][sa["pos"][:-1]].sum())
            if mism > max(2 * collapse * Lside, 10 * eps):
                bad = sa["start"] if np.linalg.norm(gpos[sa["start"]] - gpos[sb["end"]]) > \
                    np.linalg.norm(gpos[sa["end"]] - gpos[sb["start"]]) else sa["end"]
                raise MeshTopologyError(
                    f"{who(i)} side {SIDE_NAMES[a]} and {who(j)} side {SIDE_NAMES[best]} share a seam but their "
                    f"corners do not coincide (off by {mism:.4g} at {_fmt(gpos[bad])}); corners of adjacent "
                    "patches must coincide: put a corner of both patches at each end of the shared seam")
            used |= {(i, a), (j, best)}
            pairs.append((i, a, j, best, bestn, mism))
    # any seam side left unmatched?
    for i in range(n_p):
        for a, sa in enumerate(sides[i]):
            if sa["label"] >= 0 and (i, a) not in used:
                j = sa["label"]
                p = xs[i][loops[i][sa["pos"][len(sa["pos"]) // 2]]]
                raise MeshTopologyError(
                    f"{who(i)}: side {SIDE_NAMES[a]} (near {_fmt(p)}) lies on the seam with {who(j)} but has no "
                    f"matching side there; the corners of the two patches do not coincide: put corners of "
                    "both patches at the ends of their shared seam")

    # ---- quarter-turn rotations so that along-side directions agree (2-colouring)
    rot = [-1] * n_p
    conflict = False
    adj: dict = {}
    # side indices so far count from the first corner in loop order; a preferred first corner
    # (given corners, choose_corners) shifts them by its position among the corners
    shift = [corner_pos[i].index(start_pref[i]) if start_pref[i] is not None else 0 for i in range(n_p)]
    for (i, a, j, b, _, _) in pairs:
        par = (_ALONG[(a - shift[i]) % 4] ^ _ALONG[(b - shift[j]) % 4])
        adj.setdefault(i, []).append((j, par))
        adj.setdefault(j, []).append((i, par))
    for s in range(n_p):
        if rot[s] >= 0:
            continue
        rot[s] = 0
        stack = [s]
        while stack:
            i = stack.pop()
            for (j, par) in adj.get(i, []):
                want = rot[i] ^ par
                if rot[j] < 0:
                    rot[j] = want
                    stack.append(j)
                elif rot[j] != want:
                    conflict = True
    if conflict:
        notes.append("the layout couples some u directions with v directions (no quarter turns make them "
                     "agree); the degrees and knot counts must then be equal in u and v")

    # ---- final corners (rotated), boundaries, interfaces
    corners = np.zeros((n_p, 4), np.int64)
    bnds = []
    remap = []
    for i in range(n_p):
        c = corner_pos[i]
        if start_pref[i] is not None:
            k = c.index(start_pref[i])
            c = c[k:] + c[:k]
        r = rot[i]
        c = c[r:] + c[:r]
        corners[i] = loops[i][c]
        k0 = c[0]
        bnds.append(np.roll(loops[i], -k0))
        remap.append(lambda a, r=r + shift[i]: (a - r) % 4)
    interfaces = []
    m_conn = np.zeros((n_p, n_p), np.int64)
    for (i, a, j, b, nshared, mism) in pairs:
        ai, bj = remap[i](a), remap[j](b)
        flip = bool(_SIGN[ai] == _SIGN[bj])
        interfaces.append({"patches": [i, j], "sides": [SIDE_NAMES[ai], SIDE_NAMES[bj]], "edges": [ai, bj],
                           "flip": flip, "n_shared": int(nshared), "corner_mismatch": float(mism)})
        if m_conn[i, j] == 0:
            m_conn[i, j] = ai + 1
        if m_conn[j, i] == 0:
            m_conn[j, i] = bj + 1
    interfaces.sort(key=lambda d: (d["patches"][0], d["edges"][0]))
    free = []
    for i in range(n_p):
        for a, sa in enumerate(sides[i]):
            if sa["label"] < 0:
                free.append((i, remap[i](a)))
    gids_out = []
    for i in range(n_p):
        g = np.full(meshes[i].n_vertices, -1, np.int64)
        g[loops[i]] = gloop[i]
        gids_out.append(g)
    return PatchLayout(n_patches=n_p, boundaries=tuple(bnds), corners=corners, interfaces=tuple(interfaces),
                       free_sides=tuple(sorted(free)), m_conn=m_conn, gids=tuple(gids_out), tolerance=eps,
                       notes=notes)
