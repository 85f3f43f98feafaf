"""Small holes in a scan: filled, the filled surface laid out, a frame of four cut around each hole
(private helper of :mod:`nurbsfit.segment`).

Why: a closed scan with a hole (a scanner's blind spot, a vent, a cut base) is topologically a
disk, an annulus or worse, and the layouts for those put the hole at the *end* of a cylinder map:
the quarters run from the tiny hole to the far side, so they are long, thin and squeezed (the
penguin with one hole of 3 % of the diagonal: worst aspect ratio 5.8, a patch of 21 vertices, mean
area distortion 3e4, default fit RMS 1.5 % / max 8.3 %), and several holes take the general
layout, slow and with many patches (the duck with five 1 % holes: 134 s to segment).  But the
hole hardly changes the shape: the surface with the hole closed is the closed scan, whose layout
(the cube layout with its rings and insets for protrusions) is known to fit.  So:

1. every *small* boundary loop (its fan from the loop's centroid holds at most
   ``HOLE_FILL_SHARE`` of the mesh's area: a hole, not the rim of an open scan, whose fan is
   30-400 % of the area) is closed by that fan (one new vertex, one triangle per loop edge);
2. the filled surface is segmented as any surface of its topology (:func:`nurbsfit.segment`);
3. each hole is brought inside one patch (:func:`hole_in_one_patch`: the faces around it are
   given to the patch that holds most of them, when no patch's corners or junctions move) and
   that patch is split into a *frame of four* around the hole: the fan is the cap of
   :func:`nurbsfit.segment._inset.inset_split`, and cuts from the patch's four corners to four
   points of the hole's rim make the frame;
4. the fans are dropped: the frame patches' inner sides lie on the hole's rim.

A corner of the hole's patch held by one of its triangles (every vertex of that triangle on the
patch's boundary, common on coarse scans: a junction of valence 6 shared by four patches) cannot
start a cut, and the patch cannot grow there without taking a neighbour's only triangle; such a
corner is moved one edge along a seam for all its patches together (:func:`corner_slides`) before
the frame is cut.  The tooth with three holes of 2 % of the diagonal: its framed layout could not
be cut before (23 patches of its own layout, aspect ratio 5.9, 23 s), with the slides it is
(19 patches, aspect 2.1, 1.7 s).  A junction of five or more patches cannot slide (a third patch
keeps the old junction and gains the new one), so there the frame still fails.

Every patch stays a disk with four corners and the layout conforming (the frame's outer sides
are the old patch's sides, so no neighbour changes).  Where a step cannot be done (a hole at a
corner of the layout, a frame patch under the size rule) the caller falls back to the topology's
own layout and says why in the notes.  A fan is enough for a fill: the fill is only a scaffold for
the layout's harmonic maps and is never fitted; hole-filling libraries (``trimesh``'s
``fill_holes``, libigl's ``topological_hole_fill``) do the same fan or refuse non-planar loops.
"""

from __future__ import annotations

import numpy as np

from ..mesh.facets import triangle_areas
from ..errors import MeshTopologyError

#: a boundary loop whose fan from its centroid holds at most this share of the mesh's area is a hole.
#: Measured: the open scans' rims 0.77-0.81 (face, ear, terrain), femur4's patches 3.8-3.9, the
#: powerplant annulus 0.20 / 0.36; holes: femur_sack 0.011, torus_open_genus1 0.034, punched holes of
#: 1-4 % of the diagonal 0.0003-0.0093
HOLE_FILL_SHARE = 0.05
#: a hole holding less than this share of its patch's area is framed inside a cap around it (an inset
#: with the hole's centre as the tip: the cap holds 2-25 % of the patch), the cap then framed
HOLE_CAP_SHARE = 0.02


def fan_shares(x, f, loops) -> list:
    """Area of each loop's fan from its centroid over the mesh's area."""
    total = float(triangle_areas(x, f).sum())
    out = []
    for lp in loops:
        lp = np.asarray(lp, np.int64)
        c = x[lp].mean(axis=0)
        p, q = x[lp], x[np.roll(lp, -1)]
        out.append(float(0.5 * np.linalg.norm(np.cross(p - c, q - c), axis=1).sum()) / max(total, 1e-300))
    return out


def fill_holes(x, f, loops):
    """The mesh with every loop closed by a fan from a new vertex at its centroid.

    The fans are oriented with the mesh (a boundary edge a -> b of a face gets the fan face
    (b, a, centre)).  Returns ``(x2, f2, holes)``; the new vertices and faces come after the old
    ones, and ``holes[i]`` is a dict with the loop, its centre vertex and its fan's face ids.
    """
    x = np.asarray(x, np.float64)
    f = np.asarray(f, np.int64)
    directed = set(zip(f[:, 0].tolist(), f[:, 1].tolist())) | set(zip(f[:, 1].tolist(), f[:, 2].tolist())) \
        | set(zip(f[:, 2].tolist(), f[:, 0].tolist()))
    xs, fs, holes = [x], [f], []
    nv, nf = len(x), len(f)
    for lp in loops:
        lp = np.asarray(lp, np.int64)
        c = nv
        xs.append(x[lp].mean(axis=0)[None, :])
        nv += 1
        a, b = lp, np.roll(lp, -1)
        fwd = (int(a[0]), int(b[0])) in directed
        fan = np.stack([b, a, np.full(len(lp), c)], axis=1) if fwd else np.stack([a, b, np.full(len(lp), c)], axis=1)
        fs.append(fan)
        holes.append({"loop": lp, "centre": c, "faces": np.arange(nf, nf + len(lp))})
        nf += len(lp)
    return np.concatenate(xs), np.concatenate(fs), holes


def _faces_at(f, verts_mask):
    return np.flatnonzero(verts_mask[f].any(axis=1))


def _junction_list(graph, lab, q):
    """The junction vertices of patch ``q`` in loop order (counter-clockwise), or None when not a disk."""
    from ._cube import patch_junctions

    return patch_junctions(graph, lab, q)[0]


def _junctions_of(graph, lab, q):
    """The junction vertices of patch ``q`` (sorted), or None when it is not a disk."""
    j = _junction_list(graph, lab, q)
    return None if j is None else sorted(j)


def _bare_corners(graph, lab, k, corners_k):
    """The corners of patch ``k`` among ``corners_k`` whose faces in ``k`` have no vertex off its boundary
    (all of them when ``k`` has not one boundary loop)."""
    from ._meshgraph import patch_boundary

    f = graph.faces
    loops = patch_boundary(graph, lab, k)
    if len(loops) != 1:
        return list(corners_k)
    on_b = np.zeros(graph.n_vertices, bool)
    on_b[loops[0][0]] = True
    fk = f[lab == k]
    out = []
    for c in corners_k:
        fan = fk[(fk == c).any(axis=1)].reshape(-1)
        if not len(fan) or on_b[fan].all():
            out.append(c)
    return out


def _slides_at(graph, lab, corners, k, c, avoid, nbr):
    """The single slides of corner ``c`` (see :func:`corner_slides`): ``(labels, corners)`` each."""
    f = graph.faces
    at = np.flatnonzero((f == c).any(axis=1))
    if avoid is not None and avoid[f[at]].any():
        return
    here = sorted(set(lab[at].tolist()))
    old_j = {}           # the junctions before the slide, per patch (the same for every w)
    for w in sorted(set(f[at].reshape(-1).tolist()) - {int(c)}):
        two = at[(f[at] == w).any(axis=1)]
        if len(two) != 2 or lab[two[0]] == lab[two[1]]:
            continue
        ab = {int(lab[two[0]]), int(lab[two[1]])}
        # each of the two patches' faces at c go to its other neighbour around c (one patch, the
        # third, at a junction of three; at a junction of four, the patch after each)
        to = {}
        for q in ab:
            cq = at[lab[at] == q]
            nb = nbr[cq][nbr[cq] >= 0]
            nb = nb[np.isin(nb, at)]
            other = set(lab[nb].tolist()) - ab
            if len(other) == 1:
                to[q] = (cq, other.pop())
        if len(to) != 2:
            continue
        lab2 = lab.copy()
        for cq, q3 in to.values():
            lab2[cq] = q3
        moved = at[np.isin(lab[at], list(ab))]
        touched = set(here) | set(lab[nbr[moved][nbr[moved] >= 0]].tolist())
        cor2, ok = [list(map(int, cc)) for cc in corners], True
        for q in sorted(touched):
            if q not in old_j:
                old_j[q] = _junction_list(graph, lab, q)
            old, new = old_j[q], _junction_list(graph, lab2, q)
            if (new is None or old is None or len(new) != len(old)
                    or sorted(old) != sorted(map(int, corners[q]))):
                ok = False
                break
            cor2[q] = [int(v) for v in new]
        if ok and not _bare_corners(graph, lab2, k, [int(w)]):
            yield lab2, cor2


def corner_slides(graph, labels, corners, k, *, avoid=None, branch=2, depth=6, _nbr=None):
    """Layouts with every corner of patch ``k`` that has no vertex inside ``k`` moved along a seam.

    A layout corner held by one triangle of a patch (all that triangle's vertices on the patch's
    boundary: a junction of a coarse scan where every patch holds one or two triangles) cannot
    start a frame's cut, and the patch cannot grow there without taking another patch's only
    triangle.  So the junction moves for all its patches together: the faces at the corner ``c``
    on either side of a seam edge ``c``--``w`` go to a third patch at ``c``, which puts ``c``
    inside that patch and makes ``w`` the junction of the same patches.  A slide is kept when
    every patch whose faces or neighbours change stays a disk with as many junctions as before
    (its corners being its junctions) and ``k`` has a vertex inside at ``w``; the corners of ``k``
    are fixed one after another (``branch`` slides tried per corner, ``depth`` in all).  Yields
    ``(labels, corners)`` with no such corner left (the changed patches' corners renewed, in
    loop order), nothing when ``k`` has none.  ``avoid``: vertices (a mask) whose faces must not
    change (the other holes' fans).
    """
    lab = np.asarray(labels, np.int64)
    jl = _junction_list(graph, lab, k)
    if jl is None or depth <= 0:
        return
    bad = _bare_corners(graph, lab, k, jl)
    if not bad:
        return
    nbr = graph.face_neighbours() if _nbr is None else _nbr
    for n, (lab2, cor2) in enumerate(_slides_at(graph, lab, corners, k, bad[0], avoid, nbr)):
        if n >= branch:
            break
        if not _bare_corners(graph, lab2, k, _junction_list(graph, lab2, k)):
            yield lab2, cor2
        else:
            yield from corner_slides(graph, lab2, cor2, k, avoid=avoid, branch=branch, depth=depth - 1, _nbr=nbr)


def hole_in_one_patch(graph, labels, corners, hole, *, rings=(4, 3, 2, 5, 6, 1)):
    """Labelings with the hole (its fan and the faces around it) inside one patch, and that patch.

    Yields ``(labels, k)`` candidates, best first: the faces within ``r`` rings of the hole's rim
    go to a patch (the one that holds most of them first), kept only when every patch that
    changes stays a disk with the same junctions (so no corner and no neighbour of any patch
    moves) and no layout corner is touched; ``(None, why)`` last when none is left.
    """
    f = graph.faces
    lab = np.asarray(labels, np.int64)
    nv = graph.n_vertices
    v0 = np.zeros(nv, bool)
    v0[hole["loop"]] = True
    v0[hole["centre"]] = True
    around = _faces_at(f, v0)
    present = lab[around]
    if len(np.unique(present)) == 1:
        yield lab, int(present[0])
    corner_v = np.zeros(nv, bool)
    for c in corners:
        corner_v[np.asarray(c, np.int64)] = True
    cand, cnt = np.unique(present, return_counts=True)
    why = "no patch can take it"
    for p in cand[np.argsort(-cnt, kind="stable")]:
        for r in rings:
            vm = v0.copy()
            R = around
            for _ in range(r - 1):
                vm[f[R].reshape(-1)] = True
                R = _faces_at(f, vm)
            changed = R[lab[R] != p]
            if corner_v[f[changed].reshape(-1)].any():
                why = "a layout corner is next to the hole"
                continue
            lab2 = lab.copy()
            lab2[R] = p
            ks = sorted(set(lab[changed].tolist()) | {int(p)})
            after = {q: _junctions_of(graph, lab2, q) for q in ks}
            if any(a is None for a in after.values()):
                why = "a patch would not stay a disk"
                continue
            if any(after[q] != _junctions_of(graph, lab, q) for q in ks):
                why = "a junction would move"
                continue
            yield lab2, int(p)
    yield None, why


#: corner slides tried per placement of a hole, and placements whose slides are tried (each try cuts a
#: frame, ~0.3 s on the penguin: unbounded, the penguin with three 2 % holes spent 150 s in 470 tries)
SLIDES_PER_PLACEMENT = 2
PLACEMENTS_SLID = 3


def _with_slides(graph, cands, corners, avoid):
    """``hole_in_one_patch``'s candidates as ``((labels, corners), k)``, each of the first
    ``PLACEMENTS_SLID`` followed by up to ``SLIDES_PER_PLACEMENT`` corner slides (the hole's best
    placement with corners moved before a worse placement), ``(None, why)`` last."""
    from itertools import islice

    for i, (lab2, k) in enumerate(cands):
        if lab2 is None:
            yield None, k
            return
        yield (lab2, corners), k
        if i < PLACEMENTS_SLID:
            for got in islice(corner_slides(graph, lab2, corners, k, avoid=avoid), SLIDES_PER_PLACEMENT):
                yield got, k


def frame_holes(xf, ff, graph, labels, corners, holes, *, min_vertices=0):
    """Split the patch around every hole into a frame of four; drop the fans.

    ``xf, ff, graph``: the filled mesh (:func:`fill_holes`) and its edge graph; ``labels, corners``:
    its layout.  Returns ``(labels of the original faces, corners, record)``; raises
    :class:`MeshTopologyError` (with the reason) where a hole cannot be framed.
    """
    from ._inset import inset_split

    lab = np.asarray(labels, np.int64).copy()
    cor = [list(map(int, c)) for c in corners]
    n0f = int(min(int(h["faces"][0]) for h in holes))
    fan_v = np.zeros(graph.n_vertices, bool)
    for h in holes:
        fan_v[h["loop"]] = True
        fan_v[h["centre"]] = True
    caps, rec = [], []

    def split(lab0, lab1, cor0, k, new_ids, **kw):
        """``inset_split`` of patch ``k`` checked: ``(labels, corners)`` or ``(None, why)``."""
        out, why = inset_split(xf, graph, lab1, k, cor0[k], new_ids, avoid=avoid, min_vertices=min_vertices, **kw)
        if out is None:
            return None, f"patch {k}: {why}"
        mine = [k] + list(new_ids)
        others = set(np.unique(lab0[out != lab0]).tolist()) - set(mine)
        jc = {q: _junction_list(graph, out, q) for q in mine}
        bad = [q for q in mine if jc[q] is None or len(jc[q]) != 4]
        # a neighbour that gave faces keeps its corners: it must stay a disk with the same junctions
        bad += [q for q in sorted(others) if _junctions_of(graph, out, q) != _junctions_of(graph, lab0, q)]
        if bad:
            return None, f"patch {k}: patches {bad} would not be disks with four corners"
        cor1 = cor0 + [None] * 4
        for q in mine:
            cor1[q] = jc[q]
        return out, cor1

    area = triangle_areas(np.asarray(xf, np.float64), np.asarray(ff, np.int64))
    for i, h in enumerate(holes):
        cap = np.zeros(len(ff), bool)
        cap[h["faces"]] = True
        avoid = fan_v.copy()
        avoid[h["loop"]] = False
        avoid[h["centre"]] = False
        whys, out = [], None
        for lab2, k in _with_slides(graph, hole_in_one_patch(graph, lab, cor, h), cor, fan_v):
            if lab2 is None:
                whys.append(k)
                break
            lab2, cor_h = lab2
            # a hole small in its patch is framed inside a cap around it first (an inset with the hole's
            # centre as its tip): a frame from the patch's corners to a tiny rim tapers to slivers; the
            # frame in the patch itself where that cannot be cut
            share = float(area[h["faces"]].sum() / max(area[lab2 == k].sum(), 1e-300))
            ways = [True, False] if share < HOLE_CAP_SHARE else [False]
            for with_cap in ways:
                lab3, cor2, k2, pre = lab2, cor_h, k, None
                if with_cap:
                    n = len(cor2)
                    got, c2 = split(lab2, lab2, cor2, k, [n, n + 1, n + 2, n + 3], tip=h["centre"], contain=cap)
                    if got is None:
                        whys.append(f"cap around the hole: {c2}")
                        continue
                    lab3, cor2, k2, pre = got, c2, n + 3, [int(k), n, n + 1, n + 2]
                n = len(cor2)
                new_ids = [n, n + 1, n + 2, n + 3]
                out, c3 = split(lab3, lab3, cor2, k2, new_ids, cap=cap)
                if out is not None and with_cap and min_vertices:
                    nv = min(len(np.unique(ff[out == q].reshape(-1))) for q in [k2] + new_ids[:3] + pre)
                    if nv < min_vertices:
                        out, c3 = None, f"the frame inside the cap would have a patch of {nv} < {min_vertices} vertices"
                if out is not None:
                    break
                whys.append(c3)
            if out is not None:
                break
        else:
            out = None
        if out is None or lab2 is None:
            raise MeshTopologyError(f"hole {i} ({len(h['loop'])} rim vertices): no frame around it could be cut ("
                                    + "; ".join(dict.fromkeys(whys))[:200] + ")")
        cor = c3
        lab = out
        caps.append(n + 3)
        rec.append({"hole": i, "rim_vertices": int(len(h["loop"])), "patch": int(k), "share_of_patch": round(share, 5),
                    "frame": [int(k2)] + new_ids[:3], **({"cap_inset": pre} if pre else {})})
    # drop the fans (the caps) and renumber the patches
    keep = [q for q in range(len(cor)) if q not in set(caps)]
    new_of = -np.ones(len(cor), np.int64)
    new_of[keep] = np.arange(len(keep))
    out_lab = new_of[lab[:n0f]]
    if (out_lab < 0).any():
        raise MeshTopologyError("a hole's fan took faces of the scan")
    return out_lab, np.array([cor[q] for q in keep], np.int64), rec
