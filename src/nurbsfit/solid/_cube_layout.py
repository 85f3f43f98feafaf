"""Six-patch cube layout of a closed genus-0 triangulation (paper 2 §5, "boundary partition").

Private helper of :mod:`nurbsfit.solid.faces`.

How the six areas are found, and why
------------------------------------
A cube's surface is two caps (bottom, top) and a belt of four faces between them.  The
same structure is found on the mesh with two harmonic functions, which need no
assumption on the shape (no star shape, no convexity):

1. ``f``: harmonic (positive clamped cotangent weights, so that the discrete maximum
   principle holds) with ``f = 0`` on a small set of vertices at one end of the longest
   principal axis and ``f = 1`` at the other end.  On a genus-0 surface such a function
   has no interior extremum and (on the annulus between the two sets, Euler
   characteristic 0) no saddle, so its sub- and super-level sets are disks and the
   region between two levels is an annulus.  The caps are ``{f < a}`` and ``{f > b}``
   with ``a, b`` chosen so that each cap holds ``cap_fraction`` of the area.
2. ``g``: the angular coordinate of the belt: the belt is cut open along a steepest
   ascent path of ``f`` (bottom loop to top loop) and a harmonic function is solved on
   the cut disk with ``g = 0`` on one side of the cut, ``g = 1`` on the other and
   natural (Neumann) conditions on the two loops.  Its level lines run from the bottom
   loop to the top loop without crossing, so four quarters ``g in [k/4, (k+1)/4)`` are
   four disks -- the four side faces.  The phase of the quarters puts the four vertical
   edges at the diagonals of the cross-section (between the second and third principal
   axes), where a box-like shape has its vertical ridges.

3. Optionally (``cap_fraction="dihedral"``, ``cuts="dihedral"``) the two cap levels and
   the four cut positions are chosen where the surface is most convex across them: the
   fitted faces meet at about ``180° - bend`` where the mesh bends by ``bend`` across a
   cube edge, so a cube edge in a groove (a neck, the base of a flipper) is reflex before
   any fit.  :func:`predicted_bends` measures the bend across a curve as the signed angle
   between the two sides' area-weighted mean normals within a radius (~ one control-point
   spacing, because the fit does not follow finer detail); each candidate level line is
   scored by its smallest bend, and the cap fractions (4-30 %) and the four cuts (48
   candidates, gaps 0.15-0.40 turns) with the largest smallest score are kept.

Triangles get the label of the mean of their vertices' values; small disconnected
fragments (from a zig-zag along a level line) are merged into the neighbour that shares
most of their boundary.  The result is one label per triangle in ``0..5`` (bottom, top,
four sides); :func:`nurbsfit.fit.find_layout` then finds the eight corners (where three
labels meet) and the twelve shared sides.
"""

from __future__ import annotations

import numpy as np

from ..mesh.facets import triangle_areas
from ..errors import InputError, MeshTopologyError

__all__ = ["cube_labels", "require_closed_genus0", "harmonic_weights", "predicted_bends", "layout_bends"]


def require_closed_genus0(mesh):
    """Raise :class:`MeshTopologyError` unless the mesh is one closed, orientable genus-0 surface.

    Returns the mesh oriented outward (:func:`nurbsfit.mesh.repair.orient_faces`).
    """
    from ..mesh import topology
    from ..mesh.repair import orient_faces

    rep = topology(mesh)
    name = mesh.name
    if rep.n_components != 1:
        raise MeshTopologyError(f"{name}: the mesh has {rep.n_components} connected components; a solid needs one "
                                "closed surface (split it or keep the largest component)")
    if len(rep.boundary_loops):
        raise MeshTopologyError(f"{name}: the mesh is not closed ({len(rep.boundary_loops)} boundary loop(s), "
                                f"{sum(len(b) for b in rep.boundary_loops)} boundary vertices); a solid needs a "
                                "closed (watertight) triangulation: fill the holes first")
    if len(rep.nonmanifold_edges) or len(rep.nonmanifold_vertices):
        raise MeshTopologyError(f"{name}: the mesh is non-manifold ({len(rep.nonmanifold_edges)} edge(s) on more than "
                                f"two faces, {len(rep.nonmanifold_vertices)} pinched vertices); repair it first")
    if rep.genus != 0:
        raise MeshTopologyError(f"{name}: the closed mesh has genus {rep.genus} (Euler characteristic {rep.euler}); "
                                "a six-faced solid (topological cube) needs genus 0, i.e. no handles or tunnels")
    return orient_faces(mesh, outward=True)


def harmonic_weights(vertices, faces, *, floor: float = 1e-2):
    """Symmetric sparse cotangent weights, each clamped to ``>= floor * mean weight`` (positive).

    Returns
    -------
    W : scipy.sparse.csr_array (n, n), zero diagonal
    """
    from ..segment._meshgraph import cotan_matrix

    W = cotan_matrix(vertices, faces)
    d = W.data
    mean = float(np.mean(np.abs(d))) if d.size else 1.0
    W.data = np.maximum(d, floor * mean)
    return W


def _solve_dirichlet(W, fixed, values):
    """Harmonic extension: ``(D - W) f = 0`` on the free vertices, ``f = values`` on ``fixed``."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import spsolve

    n = W.shape[0]
    L = (sp.diags_array(np.asarray(W.sum(axis=1)).ravel()) - W).tocsr()
    free = np.setdiff1d(np.arange(n), fixed)
    out = np.zeros(n)
    out[fixed] = values
    rhs = -L[free][:, fixed] @ out[fixed]
    out[free] = spsolve(L[free][:, free].tocsc(), rhs)
    return out


def _face_adjacency(faces):
    """Pairs of faces sharing an edge, and the edge: ``(fa, fb, va, vb)`` arrays."""
    f = np.asarray(faces, np.int64)
    m = len(f)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    owner = np.tile(np.arange(m), 3)
    key = np.sort(e, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    ks = key[order]
    same = np.all(ks[1:] == ks[:-1], axis=1)
    a = order[:-1][same]
    b = order[1:][same]
    return owner[a], owner[b], key[a, 0], key[a, 1]


def _clean(labels, fa, fb, n_labels, areas):
    """Keep the largest connected piece of each label; merge the other pieces into neighbours."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    lab = labels.copy()
    m = len(lab)
    for _ in range(20):
        same = lab[fa] == lab[fb]
        G = sp.coo_array((np.ones(int(same.sum())), (fa[same], fb[same])), shape=(m, m))
        nc, comp = connected_components(G, directed=False)
        area = np.bincount(comp, weights=areas, minlength=nc)
        comp_lab = np.zeros(nc, np.int64)
        comp_lab[comp] = lab
        keep = np.zeros(nc, bool)
        for k in range(n_labels):
            cs = np.flatnonzero(comp_lab == k)
            if cs.size:
                keep[cs[np.argmax(area[cs])]] = True
        if keep.all():
            return lab
        # each dropped piece takes the label it shares most boundary edges with (a kept piece's)
        changed = False
        for c in np.flatnonzero(~keep):
            inside = comp[fa] == c
            other = np.concatenate([lab[fb][inside & (comp[fb] != c)], lab[fa][(comp[fb] == c) & (comp[fa] != c)]])
            if other.size == 0:
                continue
            lab[comp == c] = np.bincount(other, minlength=n_labels).argmax()
            changed = True
        if not changed:
            break
    return lab


#: the caps, the belt and its angular coordinate of the last two (mesh, axis, poles, caps) of
#: :func:`cube_labels`: its layouts differ in the corner turn and the phase of the four cuts only
#: (the harmonic solves are most of its cost: the layout search makes up to four per axis)
_BELT_CACHE: dict = {}


def _caps_and_belt(mesh, x, f, n, m, tri_area, c, e1, h, span, cap_fraction, poles, pole_fraction, bend_radius):
    """:func:`cube_labels` up to the belt's angular coordinate (independent of the corner turn and the phase)."""
    if poles == "ray":
        rad = np.linalg.norm((x - c) - np.outer(h, e1), axis=1)
        ends = []
        for side in (-1.0, 1.0):
            r0 = 0.02 * span
            while True:
                cand = np.flatnonzero((rad <= r0) & (side * h > 0))
                if cand.size >= 3 or r0 > span:
                    break
                r0 *= 2.0
            ends.append(int(cand[np.argmax(side * h[cand])]))
        lo = np.flatnonzero(np.linalg.norm(x - x[ends[0]], axis=1) <= 3 * pole_fraction * span)
        hi = np.flatnonzero(np.linalg.norm(x - x[ends[1]], axis=1) <= 3 * pole_fraction * span)
    elif poles == "extreme":
        lo = np.flatnonzero(h <= h.min() + pole_fraction * span)
        hi = np.flatnonzero(h >= h.max() - pole_fraction * span)
    else:
        raise InputError(f"poles must be 'extreme' or 'ray', got {poles!r}", parameter="poles")
    W = harmonic_weights(x, f)
    fv = _solve_dirichlet(W, np.concatenate([lo, hi]), np.concatenate([np.zeros(len(lo)), np.ones(len(hi))]))
    ft = fv[f].mean(axis=1)
    order = np.argsort(ft)
    cum = np.cumsum(tri_area[order]) / tri_area.sum()
    fa, fb, va, vb = _face_adjacency(f)
    elen = np.linalg.norm(x[va] - x[vb], axis=1)
    fracs = []
    if cap_fraction == "convex":
        bend = _signed_bending(x, f, fa, fb, va, vb)
    for end in (0, 1):
        if cap_fraction == "dihedral":
            fracs.append(_dihedral_fraction(x, f, ft, order, cum, fa, fb, end, radius=bend_radius * span))
            continue
        if cap_fraction == "convex":
            fracs.append(_convex_fraction(ft, order, cum, fa, fb, elen * bend, elen, end))
            continue
        if cap_fraction != "auto":
            fracs.append(float(cap_fraction))
            continue
        # the most disk-like cap (largest L^2 / (4 pi A), 1 for a flat disk) among 4 % .. 1/6 of the area
        best, best_fr = -1.0, 1.0 / 6.0
        for fr in np.linspace(0.04, 1.0 / 6.0, 13):
            lev = ft[order][np.searchsorted(cum, fr if end == 0 else 1.0 - fr)]
            inside = ft < lev if end == 0 else ft > lev
            L = float(elen[inside[fa] != inside[fb]].sum())
            A = float(tri_area[inside].sum())
            score = L * L / (4 * np.pi * A) if A > 0 else 0.0
            if score > best * 1.02:
                best, best_fr = score, fr
        fracs.append(best_fr)
    a = ft[order][np.searchsorted(cum, fracs[0])]
    b = ft[order][np.searchsorted(cum, 1.0 - fracs[1])]
    labels = np.full(m, -1, np.int64)
    labels[ft < a] = 0
    labels[ft > b] = 1
    labels = _caps_clean(labels, fa, fb, tri_area)
    belt = np.flatnonzero(labels < 0)
    if belt.size == 0:
        raise MeshTopologyError(f"{mesh.name}: no belt between the two caps; use a smaller cap_fraction")
    g = _angular(x, f, belt, labels, fv, W)
    return fv, ft, fa, fb, fracs, a, b, labels, belt, g, W


def cube_labels(mesh, *, cap_fraction=1.0 / 6.0, axis=None, phase: float = 0.125, pole_fraction=0.01,
                corner_angle: float = 30.0, poles: str = "extreme", balance: bool = False, cuts=None,
                bend_radius: float = 0.03):
    """One label per triangle in ``0..5``: bottom cap, top cap and four side faces.

    Parameters
    ----------
    mesh : TriMesh, closed genus 0, oriented outward
    cap_fraction : area fraction of each cap (0 < cap_fraction < 0.4), "dihedral": per cap the
        fraction between 4 % and 30 % whose rim's smallest :func:`predicted_bends` bend
        is largest, or "auto": per cap the
        most disk-like one (largest ``L² / (4 π A)`` of its boundary length L and area A)
        between 4 % and 1/6 of the area (a cap that is most of a ball on a neck maps onto
        the square with a large distortion; the tip of the ball is flatter), or "convex": per
        cap the fraction between 6 % and 30 % whose boundary loop crosses the most convex band
        of the surface (largest length-weighted mean signed bending of the mesh edges the
        level lines of a +-2 % area band cross).  A cap of fixed area that holds a
        protrusion (a head on a neck, feet on legs) ends at the neck, a concave groove, and
        the cap and belt faces then meet at a reflex angle all along that edge (no valid
        volume); the shoulders or the round bottom of the body above the legs are convex.
    axis : (3,) direction from the bottom to the top cap (default: the longest principal axis)
    phase : offset of the four quarters of the angular coordinate, in turns
    pole_fraction : fraction of the axis extent held at f = 0 / f = 1 at each end
    corner_angle : degrees; the caps' boundaries turn by twice this at the corners (0: the caps are
        level sets of f and meet the side seams at 180°)
    poles : "extreme": f = 0 / 1 on the vertices within ``pole_fraction`` of the axis extent of
        either end (the extremal points along the axis: on a shape with protrusions, their
        tips); "ray": on the vertices within ``3 pole_fraction`` of the axis extent of the
        outermost vertex near the axis line through the centroid, on either side (the
        middle of the shape's end, not the tip of a protrusion)
    balance : the four side faces are quarters of the belt's *area* (the angular coordinate
        reparametrized by its cumulative area, which keeps its level lines) instead of
        quarters of the angular coordinate's range (uneven where the belt has protrusions)
    cuts : where the four side faces meet (the vertical edges), in turns of the angular
        coordinate from ``phase``: None (quarters), four numbers, or "dihedral": the four
        level lines, from 48 candidates with gaps of 0.15 .. 0.40 turns, whose smallest
        :func:`predicted_bends` bend is largest (the vertical edges on the convex parts of
        the belt, away from a protrusion's grooves, e.g. a penguin's flippers)
    bend_radius : of the "dihedral" choices (caps and cuts), times the axis extent

    Returns
    -------
    labels : (m,) int64;  info : dict (axis, levels, per-label areas)
    """
    import scipy.sparse as sp

    if cap_fraction not in ("auto", "convex", "dihedral") and not 0.0 < float(cap_fraction) < 0.4:
        raise InputError(f"cap_fraction must be in (0, 0.4), got {cap_fraction!r}", parameter="cap_fraction")
    x = np.asarray(mesh.vertices, float)
    f = np.asarray(mesh.faces, np.int64)
    n, m = len(x), len(f)
    tri_area = triangle_areas(x, f)
    # area-weighted principal axes
    vw = np.zeros(n)
    np.add.at(vw, f.ravel(), np.repeat(tri_area / 3.0, 3))
    c = (vw[:, None] * x).sum(0) / vw.sum()
    C = ((x - c) * vw[:, None]).T @ (x - c)
    evals, evecs = np.linalg.eigh(C)
    e1, e2, e3 = evecs[:, 2], evecs[:, 1], evecs[:, 0]
    if axis is not None:
        e1 = np.asarray(axis, float) / np.linalg.norm(axis)
        e2 = np.cross(e1, e3 if abs(e1 @ e3) < 0.9 else e2)
        e2 /= np.linalg.norm(e2)
        e3 = np.cross(e1, e2)
    h = (x - c) @ e1
    span = h.max() - h.min()
    import hashlib

    hk = hashlib.sha1(np.ascontiguousarray(x).tobytes())
    hk.update(np.ascontiguousarray(f).tobytes())
    key = (hk.hexdigest(), tuple(np.round(e1, 15).tolist()), str(poles), float(pole_fraction), str(cap_fraction),
           float(bend_radius))
    if key not in _BELT_CACHE:
        _BELT_CACHE[key] = _caps_and_belt(mesh, x, f, n, m, tri_area, c, e1, h, span, cap_fraction, poles,
                                          pole_fraction, bend_radius)
        while len(_BELT_CACHE) > 2:
            _BELT_CACHE.pop(next(iter(_BELT_CACHE)))
    fv, ft, fa, fb, fracs, a, b, labels0, belt, g, W = _BELT_CACHE[key]
    labels = labels0.copy()
    g = g.copy()
    if balance:
        # G(g): the belt's area fraction below g (periodic, monotone): same level lines, even quarters
        gm = np.mod(g.mean(axis=1), 1.0)
        o = np.argsort(gm)
        ba = tri_area[belt][o]
        cumb = (np.cumsum(ba) - 0.5 * ba) / ba.sum()
        xp = np.concatenate([[0.0], gm[o], [1.0]])
        fp = np.concatenate([[0.0], cumb, [1.0]])
        fl = np.floor(g)
        g = fl + np.interp(g - fl, xp, fp)
    # phase: the first quarter starts at the direction e2 + e3 (a diagonal of the cross-section)
    gt = g.mean(axis=1)
    cen = x[f[belt]].mean(axis=1) - c
    ang = np.arctan2(cen @ e3, cen @ e2) / (2 * np.pi)
    # the belt's g and the geometric angle agree up to a shift and maybe a sign
    sgn = 1.0 if np.mean(np.cos(2 * np.pi * (gt - ang))) ** 2 + np.mean(np.sin(2 * np.pi * (gt - ang))) ** 2 >= \
        np.mean(np.cos(2 * np.pi * (gt + ang))) ** 2 + np.mean(np.sin(2 * np.pi * (gt + ang))) ** 2 else -1.0
    d = gt - sgn * ang
    shift = np.angle(np.mean(np.exp(2j * np.pi * d))) / (2 * np.pi)
    gq = np.mod(gt - shift - sgn * phase, 1.0)
    if cuts is None:
        cut_at = np.arange(4) / 4.0
    elif isinstance(cuts, str) and cuts == "dihedral":
        cut_at, cut_scores = _dihedral_cuts(x, f, belt, gq, fa, fb, radius=bend_radius * span)
    else:
        cut_at = np.sort(np.mod(np.asarray(cuts, float).ravel(), 1.0))
        if cut_at.size != 4:
            raise InputError(f"cuts must be four positions in turns or 'dihedral', got {cuts!r}", parameter="cuts")
    q = np.mod(np.searchsorted(cut_at, gq, side="right") - 1, 4)
    labels[belt] = 2 + q
    if corner_angle > 0:
        # corners with convex sectors: the caps grow towards the four corners of each loop
        # (f < a + c (1 - |sin(4 pi g)|)), so that the cap's boundary turns there by about
        # 2 * corner_angle and the cap and both side faces get ~(180 - 2 corner_angle, 90 + corner_angle)
        # of the tangent plane each, instead of a flat cap corner (180 deg: det J ~ 0 at the corner)
        gf = _grad_norm(x, f[belt], fv[f[belt]])
        gg = _grad_norm(x, f[belt], g)
        dcut = np.abs(np.mod(gq[:, None] - cut_at[None, :] + 0.5, 1.0) - 0.5).min(axis=1)
        psi = 1.0 - np.sin(4.0 * np.pi * np.minimum(dcut, 0.125))   # 1 at a cut, 0 from 1/8 turn away
        tanb = np.tan(np.radians(corner_angle))
        for k, lev, sgn_k in ((0, a, 1.0), (1, b, -1.0)):
            near = (ft[belt] - lev) * sgn_k < 0.5 * (b - a)
            ratio = float(np.median((gf / np.maximum(gg, 1e-300))[near])) if near.any() else 1.0
            c_k = tanb * ratio / (4.0 * np.pi)   # slope of the threshold in f per unit g, in true angle
            grow = sgn_k * (ft[belt] - lev) < c_k * psi
            labels[belt[grow]] = k
    labels = _clean(labels, fa, fb, 6, tri_area)
    counts = np.bincount(labels, minlength=6)
    if np.any(counts == 0):
        raise MeshTopologyError(f"{mesh.name}: the cube layout lost a face (triangles per face {counts.tolist()}); "
                                "the mesh is too coarse for six faces: refine it")
    info = {"axis": e1.tolist(), "poles": poles, "cuts": [float(v) for v in cut_at], "balance": bool(balance), "levels": [float(a), float(b)], "cap_fractions": [float(v) for v in fracs],
            "face_area_fractions": (np.bincount(labels, weights=tri_area, minlength=6) / tri_area.sum()).tolist()}
    return labels, info


def _signed_bending(x, f, fa, fb, va, vb):
    """Signed angle between the normals of the two triangles at every interior edge (> 0: convex)."""
    p0, p1, p2 = x[f[:, 0]], x[f[:, 1]], x[f[:, 2]]
    nrm = np.cross(p1 - p0, p2 - p0)
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
    ang = np.arccos(np.clip(np.einsum("ij,ij->i", nrm[fa], nrm[fb]), -1.0, 1.0))
    # the vertex of fb off the edge: below fa's plane for a convex edge (outward normals)
    opp = f[fb].sum(axis=1) - va - vb
    side = np.einsum("ij,ij->i", x[opp] - x[va], nrm[fa])
    return np.where(side <= 0, ang, -ang)


def _convex_fraction(ft, order, cum, fa, fb, wbend, elen, end, lo=0.06, hi=0.30, band=0.02):
    """Cap area fraction in [lo, hi] whose boundary band is the most convex (see ``cube_labels``)."""
    best, best_fr = -np.inf, 1.0 / 6.0
    for fr in np.linspace(lo, hi, 25):
        a = ft[order][np.searchsorted(cum, max(fr - band, 1e-6) if end == 0 else 1.0 - fr - band)]
        b = ft[order][np.minimum(np.searchsorted(cum, fr + band if end == 0 else 1.0 - fr + band), len(cum) - 1)]
        # mesh edges between a triangle below and one above some level in [a, b]
        lo_t, hi_t = np.minimum(ft[fa], ft[fb]), np.maximum(ft[fa], ft[fb])
        cross = (hi_t >= a) & (lo_t <= b) & (hi_t > lo_t)
        if not cross.any():
            continue
        score = float(wbend[cross].sum() / elen[cross].sum())
        if score > best:
            best, best_fr = score, float(fr)
    return best_fr


def _grad_norm(x, F, vals):
    """|gradient| per triangle of the piecewise linear function with corner values ``vals (m, 3)``."""
    p0, p1, p2 = x[F[:, 0]], x[F[:, 1]], x[F[:, 2]]
    e1, e2 = p1 - p0, p2 - p0
    nrm = np.cross(e1, e2)
    A2 = np.einsum("ij,ij->i", nrm, nrm)
    d1, d2 = vals[:, 1] - vals[:, 0], vals[:, 2] - vals[:, 0]
    # gradient = (d1 (e2 x n) + d2 (n x e1)) / |n|^2
    gvec = (d1[:, None] * np.cross(e2, nrm) + d2[:, None] * np.cross(nrm, e1)) / np.maximum(A2, 1e-300)[:, None]
    return np.linalg.norm(gvec, axis=1)


def _caps_clean(labels, fa, fb, areas):
    """Caps: keep their largest piece, the rest of them goes back to the belt; fill holes in caps."""
    lab = labels.copy()
    tmp = lab.copy()
    tmp[tmp < 0] = 2
    tmp = _clean(tmp, fa, fb, 3, areas)
    lab = np.where(tmp == 2, -1, tmp)
    return lab


def _angular(x, f, belt, labels, fv, W):
    """Angular coordinate on the belt (harmonic with a unit jump across a cut), per belt triangle corner.

    Returns
    -------
    (len(belt), 3) float array: g at the three corners of each belt triangle (continuous
    inside every triangle; the jump sits on the cut)
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    F = f[belt]
    n = len(x)
    used = np.unique(F)
    # belt vertices on the bottom / top loops: those also used by a cap triangle
    in_cap = np.zeros((2, n), bool)
    for k in (0, 1):
        in_cap[k, f[labels == k].ravel()] = True
    bottom = np.flatnonzero(in_cap[0] & np.isin(np.arange(n), used))
    top_set = in_cap[1]
    # shortest path (edge lengths) through the belt's inner vertices from a bottom-loop vertex to the top loop
    from scipy.sparse.csgraph import dijkstra

    e = np.unique(np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1), axis=0)
    loop = in_cap[0] | top_set
    keep = ~(loop[e[:, 0]] & loop[e[:, 1]])          # no step along (or between) the loops
    e = e[keep]
    w = np.linalg.norm(x[e[:, 0]] - x[e[:, 1]], axis=1)
    # directed: out of the bottom loop, into the top loop, both ways between inner vertices
    src, dst, ww = [], [], []
    for (u, v), wt in zip(e.tolist(), w.tolist()):
        for (p, q) in ((u, v), (v, u)):
            if in_cap[0, q] or top_set[p]:
                continue
            src.append(p), dst.append(q), ww.append(wt)
    # a virtual source joined to every bottom-loop vertex: the shortest cut from the bottom to the top loop
    src += [n] * len(bottom)
    dst += bottom.tolist()
    ww += [1e-30] * len(bottom)
    G = sp.csr_array((np.asarray(ww), (np.asarray(src), np.asarray(dst))), shape=(n + 1, n + 1))
    start = n
    dist, pred = dijkstra(G, directed=True, indices=int(start), return_predecessors=True)
    dist = dist[:n]
    tops = np.flatnonzero(top_set & np.isfinite(dist))
    if tops.size == 0:
        raise MeshTopologyError("the belt of the cube layout could not be cut open (no path from the bottom to the "
                                "top loop); the mesh may be too coarse or not genus 0")
    end = int(tops[np.argmin(dist[tops])])
    path = [end]
    while int(pred[path[-1]]) != int(start):
        path.append(int(pred[path[-1]]))
    path = path[::-1]
    path = np.array(path)
    on_path = np.zeros(n, bool)
    on_path[path] = True
    # triangles on the right of each path edge (those traversing it backwards, b -> a)
    right = np.zeros(len(F), bool)
    pe = set()
    for a, b in zip(path[:-1], path[1:]):
        pe.add((int(a), int(b)))
    for k in range(3):
        s, t = F[:, k], F[:, (k + 1) % 3]
        for idx in np.flatnonzero(on_path[s] & on_path[t]):
            if (int(t[idx]), int(s[idx])) in pe:
                right[idx] = True
    # for each path vertex: its fan split by path edges; the part holding a 'right' triangle is right
    Fd = F.copy()
    dup = {}
    nxt = n
    tri_of = {}
    for ti in np.flatnonzero(on_path[F].any(axis=1)):
        for v in F[ti]:
            if on_path[v]:
                tri_of.setdefault(int(v), []).append(int(ti))
    path_edges = {tuple(sorted(p)) for p in pe}
    for v in path.tolist():
        ts = tri_of.get(v, [])
        if not ts:
            continue
        # adjacency within the fan through edges (v, w) that are not path edges
        by_edge = {}
        for ti in ts:
            for w in F[ti]:
                w = int(w)
                if w != v and tuple(sorted((v, w))) not in path_edges:
                    by_edge.setdefault(w, []).append(ti)
        idx = {t: i for i, t in enumerate(ts)}
        r, cc = [], []
        for w, lst in by_edge.items():
            if len(lst) == 2:
                r.append(idx[lst[0]]), cc.append(idx[lst[1]])
        G = sp.coo_array((np.ones(len(r)), (r, cc)), shape=(len(ts), len(ts)))
        _, comp = connected_components(G, directed=False)
        rcomp = {comp[idx[t]] for t in ts if right[t]}
        if not rcomp:
            continue
        dup[v] = nxt
        for t in ts:
            if comp[idx[t]] in rcomp:
                Fd[t][Fd[t] == v] = nxt
        nxt += 1
    if not dup:
        raise MeshTopologyError("the belt of the cube layout could not be cut open; the mesh may be too coarse")
    # periodic harmonic function: on the cut-open belt g_dup = g + 1 across the cut, g free on both
    # sides (no condition along the cut, so its level lines do not depend on where the cut runs):
    # minimise sum w_ab (g^_a - g^_b)^2 with g^ = P g + off, i.e. P^T L P g = -P^T L off, g(first) = 0
    from scipy.sparse.linalg import spsolve

    keys = np.array(list(dup.keys()), np.int64)
    xd = np.vstack([x, x[keys]])
    Wd = harmonic_weights(xd, Fd)
    Ld = (sp.diags_array(np.asarray(Wd.sum(axis=1)).ravel()) - Wd).tocsr()
    nd = len(xd)
    orig = np.concatenate([np.arange(n), keys])
    off = np.concatenate([np.zeros(n), np.ones(len(keys))])
    ud = np.unique(Fd)
    ub = np.unique(orig[ud])
    col = np.full(n, -1, np.int64)
    col[ub] = np.arange(len(ub))
    P = sp.csr_array((np.ones(len(ud)), (ud, col[orig[ud]])), shape=(nd, len(ub)))
    A = (P.T @ Ld @ P).tocsr()
    rhs = -(P.T @ (Ld @ off))
    gs = np.zeros(len(ub))
    gs[1:] = spsolve(A[1:][:, 1:].tocsc(), rhs[1:])
    gh = gs[col[orig]] + off
    return gh[Fd]



def _tri_geometry(x, f):
    """Per triangle: centroid (m, 3), unit outward normal (m, 3), area (m,)."""
    p0, p1, p2 = x[f[:, 0]], x[f[:, 1]], x[f[:, 2]]
    nrm = np.cross(p1 - p0, p2 - p0)
    area = 0.5 * np.linalg.norm(nrm, axis=1)
    return (p0 + p1 + p2) / 3.0, nrm / np.maximum(2.0 * area, 1e-300)[:, None], area


def predicted_bends(x, f, side, fa, fb, *, radius, geometry=None, tree=None):
    """Signed bend (degrees, > 0 convex) across the curve between two triangle sets, per mesh edge on it.

    ``side`` (m,) is 0 / 1 for the triangles of the two sides and -1 for the others; the
    curve is made of the mesh edges ``(fa, fb)`` between a side-0 and a side-1 triangle.
    At each such edge the two sides' area-weighted mean normals over the triangles
    within ``radius`` (Gaussian weights, ``exp(-(d / radius)^2)`` out to ``2 radius``)
    give the bend: the angle between the normals, positive where the mean centroids
    move apart in the direction the normals do (a ridge), negative in a groove.  Two
    faces fitted to the mesh on either side meet at about ``180° - bend`` (before the
    convex-edge tilt), so the smallest bend along a cube edge predicts its smallest
    fitted dihedral without a fit (radius ~ one control-point spacing: the fit does not
    follow finer detail).

    Returns
    -------
    (k,) float bends, (k,) int indices into ``fa`` / ``fb`` of the edges on the curve
    """
    from scipy.spatial import cKDTree

    cen, nrm, area = geometry if geometry is not None else _tri_geometry(x, f)
    on = np.flatnonzero((side[fa] >= 0) & (side[fb] >= 0) & (side[fa] != side[fb]))
    if on.size == 0:
        return np.zeros(0), on
    if tree is None:
        tree = cKDTree(cen)
    va = x[f[fa[on]]].mean(axis=1)
    vb = x[f[fb[on]]].mean(axis=1)
    mid = 0.5 * (va + vb)
    nb = tree.query_ball_point(mid, 2.0 * radius)
    lens = np.fromiter((len(v) for v in nb), np.int64, count=len(nb))
    cols = np.fromiter((j for v in nb for j in v), np.int64, count=int(lens.sum()))
    rows = np.repeat(np.arange(on.size), lens)
    w = area[cols] * np.exp(-np.sum((cen[cols] - mid[rows]) ** 2, axis=1) / radius ** 2)
    s = side[cols]
    acc = {}
    for k in (0, 1):
        wk = np.where(s == k, w, 0.0)
        W = np.bincount(rows, weights=wk, minlength=on.size)
        N = np.stack([np.bincount(rows, weights=wk * nrm[cols, c], minlength=on.size) for c in range(3)], axis=1)
        C = np.stack([np.bincount(rows, weights=wk * cen[cols, c], minlength=on.size) for c in range(3)], axis=1)
        acc[k] = (W, N / np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-300),
                  C / np.maximum(W, 1e-300)[:, None])
    (w0, n0, c0), (w1, n1, c1) = acc[0], acc[1]
    ang = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", n0, n1), -1.0, 1.0)))
    convex = np.einsum("ij,ij->i", c1 - c0, n1 - n0) >= 0
    out = np.where(convex, ang, -ang)
    out[(w0 <= 0) | (w1 <= 0)] = 0.0
    return out, on


def layout_bends(mesh, labels, *, radius=None) -> dict:
    """Smallest :func:`predicted_bends` bend (degrees) along each of the shared sides of a labelling.

    Returns
    -------
    dict ``{(a, b): min bend}`` over the label pairs that share mesh edges (a < b), and
    ``"min"``: the smallest of them
    """
    x = np.asarray(mesh.vertices, float)
    f = np.asarray(mesh.faces, np.int64)
    fa, fb, _, _ = _face_adjacency(f)
    if radius is None:
        radius = 0.04 * float(np.linalg.norm(x.max(axis=0) - x.min(axis=0)))
    geo = _tri_geometry(x, f)
    from scipy.spatial import cKDTree

    tree = cKDTree(geo[0])
    lab = np.asarray(labels, np.int64)
    out = {}
    for a in range(int(lab.max()) + 1):
        for b in range(a + 1, int(lab.max()) + 1):
            if not np.any(((lab[fa] == a) & (lab[fb] == b)) | ((lab[fa] == b) & (lab[fb] == a))):
                continue
            side = np.where(lab == a, 0, np.where(lab == b, 1, -1))
            bends, _ = predicted_bends(x, f, side, fa, fb, radius=radius, geometry=geo, tree=tree)
            out[(a, b)] = float(bends.min()) if bends.size else 0.0
    out["min"] = min(v for v in out.values()) if out else 0.0
    return out


def _dihedral_fraction(x, f, ft, order, cum, fa, fb, end, *, radius, lo=0.04, hi=0.30, n=14):
    """Cap area fraction in [lo, hi] whose rim (a level line of f) has the largest smallest bend."""
    geo = _tri_geometry(x, f)
    from scipy.spatial import cKDTree

    tree = cKDTree(geo[0])
    best, best_fr = -np.inf, 1.0 / 6.0
    for fr in np.linspace(lo, hi, n):
        lev = ft[order][np.searchsorted(cum, fr if end == 0 else 1.0 - fr)]
        side = (ft < lev if end == 0 else ft > lev).astype(np.int64)
        bends, _ = predicted_bends(x, f, side, fa, fb, radius=radius, geometry=geo, tree=tree)
        score = float(bends.min()) if bends.size else -np.inf
        if score > best + 0.5:          # ties (half a degree): the smaller cap
            best, best_fr = score, float(fr)
    return best_fr


def _dihedral_cuts(x, f, belt, gq, fa, fb, *, radius, n=48, min_gap=0.15, max_gap=0.40, half=0.12):
    """Four cut positions of the belt's angular coordinate ``gq`` (turns) on its most convex level lines.

    Each of ``n`` candidate positions ``c`` is scored by the smallest :func:`predicted_bends`
    bend along the level line ``gq = c`` (the belt triangles within ``half`` a turn on
    either side are the two sides); the four positions with gaps in ``[min_gap, max_gap]``
    whose smallest score is largest are kept (ties: the gaps closest to quarters).

    Returns
    -------
    (4,) sorted cut positions in [0, 1), (n,) candidate scores
    """
    import itertools

    from scipy.spatial import cKDTree

    geo = _tri_geometry(x, f)
    tree = cKDTree(geo[0])
    m = len(f)
    cand = np.arange(n) / n
    score = np.full(n, -np.inf)
    for k, c in enumerate(cand):
        d = np.mod(gq - c + 0.5, 1.0) - 0.5
        side = np.full(m, -1, np.int64)
        side[belt[(d < 0) & (d > -half)]] = 0
        side[belt[(d >= 0) & (d < half)]] = 1
        bends, _ = predicted_bends(x, f, side, fa, fb, radius=radius, geometry=geo, tree=tree)
        if bends.size:
            score[k] = float(bends.min())
    lo, hi = int(np.ceil(min_gap * n - 1e-9)), int(np.floor(max_gap * n + 1e-9))
    best, best_key = None, None
    for i0 in range(int(np.ceil(n / 4))):          # the first cut in the first quarter (rotations alike)
        for g1, g2, g3 in itertools.product(range(lo, hi + 1), repeat=3):
            g4 = n - g1 - g2 - g3
            if not lo <= g4 <= hi:
                continue
            idx = np.array([i0, i0 + g1, i0 + g1 + g2, i0 + g1 + g2 + g3]) % n
            key = (float(score[idx].min()), -float(np.abs(np.array([g1, g2, g3, g4]) - n / 4).sum()))
            if best_key is None or key > best_key:
                best, best_key = idx, key
    return np.sort(cand[best]), score
