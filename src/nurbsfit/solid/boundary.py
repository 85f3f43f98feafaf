"""Six boundary surfaces of a topological box: matching, orientation, compatibility.

The inputs of paper 2 (§3.2.1) are six *valid and compatible* B-spline surfaces
``S_1 .. S_6`` bounding a topological cube.  Files rarely deliver them in the
order and orientation a volume needs, so :func:`box_from_faces`

1. finds the eight corners of the box by clustering the 24 corner control points
   of the faces (a clamped surface interpolates its corner control points),
2. labels the corners with cube coordinates ``(i, j, k)`` in ``{0, 1}^3`` from the
   face/edge incidences, which tells which faces are opposite and, for each face,
   whether its parameters must be swapped and/or reversed,
3. maps every face onto its side ``u0, u1, v0, v1, w0, w1`` of the volume (the
   side's surface keeps the remaining volume directions in order: ``u0``/``u1``
   are parametrised by ``(v, w)``, ``v0``/``v1`` by ``(u, w)``, ``w0``/``w1`` by
   ``(u, v)``; the same convention as ``Volume.boundary``),
4. makes the four faces that carry each volume direction compatible: common
   degree (exact degree elevation) and common knot vector (knot insertion,
   The NURBS Book A5.1) after mapping every domain onto ``[0, 1]``,
5. checks that faces sharing an edge have the same edge curve, and
6. makes the box right-handed (positive signed volume of the control net), so
   that a valid volume has ``det J > 0`` (paper 2, §2.1, after Lemma 1).

Whatever cannot be done raises :class:`~nurbsfit.errors.InputError` saying why
(corners that do not meet, with the distance; edges that differ, with the
distance; a rational face; ...).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..spline.tensor import SIDES  # side names in volume order (re-exported)

__all__ = ["SIDES", "SIDE_AXES", "BoxFaces", "box_from_faces", "signed_volume_of_net"]

#: the two volume directions (axis indices) parametrising each side, in order
SIDE_AXES = {"u0": (1, 2), "u1": (1, 2), "v0": (0, 2), "v1": (0, 2), "w0": (0, 1), "w1": (0, 1)}
#: sign turning (S_s x S_t) into the outward normal of a right-handed box
_OUTWARD = {"u0": -1.0, "u1": 1.0, "v0": 1.0, "v1": -1.0, "w0": -1.0, "w1": 1.0}


@dataclass(frozen=True, eq=False)
class BoxFaces:
    """Six oriented, compatible boundary surfaces of a topological box.

    Attributes
    ----------
    knots : (tu, tv, tw) common knot vectors of the volume, each on ``[0, 1]``
    degrees : (p, q, r)
    net : (nu, nv, nw, 3) float array; the boundary control points of the volume
        (interior entries are NaN)
    sources : tuple of six dicts, in :data:`SIDES` order: which input face became the
        side and how (``{"side", "input", "transposed", "reversed"}``)
    """

    knots: tuple
    degrees: tuple
    net: np.ndarray
    sources: tuple = ()

    @property
    def n_control(self) -> tuple:
        return tuple(self.net.shape[:3])

    def boundary_mask(self) -> np.ndarray:
        """(nu, nv, nw) bool array, True on the boundary control points."""
        m = np.zeros(self.n_control, dtype=bool)
        m[[0, -1]] = True
        m[:, [0, -1]] = True
        m[:, :, [0, -1]] = True
        return m

    def face(self, side: str):
        """The boundary surface on ``side`` (a polynomial Surface)."""
        from ..spline import Surface

        if side not in SIDES:
            raise InputError(f"side must be one of {list(SIDES)}, got {side!r}")
        d = "uvw".index(side[0])
        cp = np.take(self.net, 0 if side[1] == "0" else -1, axis=d)
        a, b = SIDE_AXES[side]
        return Surface((self.knots[a], self.knots[b]), (self.degrees[a], self.degrees[b]), cp)

    def faces(self) -> tuple:
        """The six boundary surfaces in :data:`SIDES` order."""
        return tuple(self.face(s) for s in SIDES)

    def __len__(self):
        return 6

    def __iter__(self):
        return iter(self.faces())

    def __getitem__(self, i):
        return self.face(SIDES[i] if isinstance(i, int) else i)

    def greville(self) -> tuple:
        """Greville abscissae of the volume's control points per direction (on [0, 1])."""
        from ..spline import greville

        return tuple(greville(t, p) for t, p in zip(self.knots, self.degrees))

    def volume_with_interior(self, interior_net: np.ndarray):
        """A polynomial Volume with this boundary and the interior of ``interior_net``.

        Parameters
        ----------
        interior_net : (nu, nv, nw, 3) float array (its boundary entries are ignored)
        """
        from ..spline import Volume

        cp = np.array(interior_net, dtype=np.float64)
        mask = self.boundary_mask()
        cp[mask] = self.net[mask]
        return Volume(tuple(self.knots), tuple(self.degrees), cp)


# ----------------------------------------------------------------------------------------
# small array-level helpers on faces  (knots (t0, t1), degrees (p0, p1), cp (n0, n1, 3))

class _Face:
    __slots__ = ("knots", "degrees", "cp", "index", "transposed", "reversed")

    def __init__(self, knots, degrees, cp, index):
        self.knots = [np.asarray(t, dtype=np.float64).copy() for t in knots]
        self.degrees = [int(p) for p in degrees]
        self.cp = np.array(cp, dtype=np.float64)
        self.index = index
        self.transposed = False
        self.reversed = [False, False]

    def corner(self, s: int, t: int) -> np.ndarray:
        return self.cp[-s if s else 0, -t if t else 0]

    def transpose(self):
        self.knots = self.knots[::-1]
        self.degrees = self.degrees[::-1]
        self.cp = np.ascontiguousarray(self.cp.transpose(1, 0, 2))
        self.transposed = not self.transposed
        self.reversed = self.reversed[::-1]

    def reverse(self, k: int):
        t = self.knots[k]
        self.knots[k] = (t[0] + t[-1]) - t[::-1]
        self.cp = np.ascontiguousarray(np.flip(self.cp, axis=k))
        self.reversed[k] = not self.reversed[k]

    def normalise_domain(self):
        for k in range(2):
            t = self.knots[k]
            a, b = t[0], t[-1]
            if not b > a:
                raise InputError(f"face {self.index}: empty parameter domain [{a}, {b}] in its direction {k}")
            self.knots[k] = np.clip((t - a) / (b - a), 0.0, 1.0)

    def surface(self):
        from ..spline import Surface

        return Surface(tuple(self.knots), tuple(self.degrees), self.cp)

    def set_from(self, surf):
        self.knots = [np.asarray(t, dtype=np.float64).copy() for t in surf.knots]
        self.degrees = [int(p) for p in surf.degrees]
        self.cp = np.array(surf.control_points, dtype=np.float64)


def _as_faces(faces) -> list:
    patches = getattr(faces, "patches", faces)
    try:
        patches = list(patches)
    except TypeError:
        raise InputError("expected six B-spline surfaces (a MultiPatch or a sequence), "
                         f"got {type(faces).__name__}") from None
    if len(patches) != 6:
        raise InputError(f"a box needs exactly six boundary surfaces, got {len(patches)}; "
                         "pass the six faces of a topological cube")
    out = []
    for i, s in enumerate(patches):
        if getattr(s, "_kind", None) != "surface":
            raise InputError(f"face {i} is a {getattr(s, '_kind', type(s).__name__)}, expected a B-spline surface")
        if getattr(s, "weights", None) is not None:
            w = np.asarray(s.weights)
            if not np.allclose(w, w.flat[0], rtol=1e-12, atol=0.0):
                raise InputError(
                    f"face {i} is a NURBS surface with non-constant weights (from {w.min():.6g} to {w.max():.6g}); "
                    "solids are B-spline volumes, so give polynomial (B-spline) faces")
        cp = np.asarray(s.control_points, dtype=np.float64)
        if cp.shape[-1] != 3:
            raise InputError(f"face {i} has {cp.shape[-1]}-D control points, expected 3-D")
        if min(s.degrees) < 1:
            raise InputError(f"face {i} has degrees {tuple(s.degrees)}; each degree must be at least 1")
        out.append(_Face(s.knots, s.degrees, cp, i))
    return out


def _cluster_corners(faces, tol_abs):
    """Cluster the 24 corner points into vertices; returns ids (6, 2, 2) and the vertex points."""
    pts = []
    ids = np.empty((6, 2, 2), dtype=np.int64)
    for f in faces:
        for s in (0, 1):
            for t in (0, 1):
                x = f.corner(s, t)
                d = [np.linalg.norm(x - p) for p in pts]
                j = int(np.argmin(d)) if d else -1
                if j >= 0 and d[j] <= tol_abs:
                    ids[f.index, s, t] = j
                else:
                    pts.append(x)
                    ids[f.index, s, t] = len(pts) - 1
    return ids, np.array(pts)


def _corner_error(faces, ids, pts, tol_abs):
    counts = np.bincount(ids.ravel(), minlength=len(pts))
    lonely = [v for v in range(len(pts)) if counts[v] != 3]
    # the smallest distance from a corner of a wrongly shared vertex to a corner of another face
    best = (np.inf, None)
    for v in lonely:
        for f, s, t in zip(*np.nonzero(ids == v)):
            x = faces[f].corner(s, t)
            for g in faces:
                if g.index == f:
                    continue
                for a in (0, 1):
                    for b in (0, 1):
                        if ids[g.index, a, b] == v:
                            continue
                        d = float(np.linalg.norm(x - g.corner(a, b)))
                        if d < best[0]:
                            best = (d, (int(f), int(g.index)))
    msg = (f"the faces' corners do not meet in the 8 corners of a box: found {len(pts)} distinct corner points "
           f"(tolerance {tol_abs:.3g})")
    if best[1] is not None:
        msg += (f"; a corner of face {best[1][0]} is {best[0]:.6g} away from the nearest corner of face "
                f"{best[1][1]}")
    msg += ("; the six faces must share their corners and edges (increase tol if the gaps are "
            "only numerical noise)")
    return InputError(msg)


def _label_corners(faces, ids, base: int):
    """Cube coordinates (8, 3) of the vertices from the incidences; base face gets k = 0."""
    edges = {}
    for f in faces:
        c = ids[f.index]
        if len({int(c[0, 0]), int(c[1, 0]), int(c[0, 1]), int(c[1, 1])}) != 4:
            raise InputError(f"face {f.index} has two coinciding corners; each face of a box needs four "
                             "distinct corners")
        for a, b in ((c[0, 0], c[1, 0]), (c[1, 0], c[1, 1]), (c[1, 1], c[0, 1]), (c[0, 1], c[0, 0])):
            key = (min(int(a), int(b)), max(int(a), int(b)))
            edges.setdefault(key, []).append(f.index)
    bad = [(k, v) for k, v in edges.items() if len(v) != 2]
    if len(edges) != 12 or bad:
        k, v = bad[0] if bad else (None, None)
        extra = f"; e.g. the edge between corners {k} belongs to faces {v}" if k else ""
        raise InputError(f"the faces do not form a box: {len(edges)} distinct edges (expected 12, each shared by two "
                         f"faces){extra}")
    nbrs = {v: set() for v in range(8)}
    for a, b in edges:
        nbrs[a].add(b)
        nbrs[b].add(a)
    labels = -np.ones((8, 3), dtype=np.int64)
    c = ids[base]
    in_base = {int(x) for x in c.ravel()}
    for s in (0, 1):
        for t in (0, 1):
            labels[c[s, t]] = (s, t, 0)
    for s in (0, 1):
        for t in (0, 1):
            x = int(c[s, t])
            up = [y for y in nbrs[x] if y not in in_base]
            if len(up) != 1:
                raise InputError("the faces do not form a box: a corner of the base face has "
                                 f"{len(up)} edges leaving the face (expected 1)")
            labels[up[0]] = (s, t, 1)
    if np.any(labels < 0) or len({tuple(x) for x in labels}) != 8:
        raise InputError("the faces do not form a box: the corner incidences are not those of a cube")
    return labels


def _orient(face, labels, ids):
    """Assign the face its side and transpose/reverse it into the side's orientation."""
    L = np.array([[labels[ids[face.index, s, t]] for t in (0, 1)] for s in (0, 1)])  # (2, 2, 3)
    const = [d for d in range(3) if np.all(L[..., d] == L[0, 0, d])]
    if len(const) != 1:
        raise InputError(f"face {face.index} does not lie on one side of the box (its corners span cube axes {const})")
    c = const[0]
    side = "uvw"[c] + str(int(L[0, 0, c]))
    a1, a2 = SIDE_AXES[side]
    d0 = int(np.argmax(np.abs(L[1, 0] - L[0, 0])))
    if d0 == a2:
        face.transpose()
        L = L.transpose(1, 0, 2)
    if not (np.abs(L[1, 0] - L[0, 0]).sum() == 1 and np.abs(L[0, 1] - L[0, 0]).sum() == 1
            and np.array_equal(L[1, 1], L[1, 0] + L[0, 1] - L[0, 0])):
        raise InputError(f"face {face.index}: its corners are not those of a quadrilateral face of the box")
    if L[0, 0, a1] == 1:
        face.reverse(0)
    if L[0, 0, a2] == 1:
        face.reverse(1)
    return side


def _snap_knots(values, tol=1e-9):
    """Cluster sorted knot values closer than ``tol``; returns the representatives."""
    v = np.sort(np.asarray(values, dtype=np.float64))
    reps = []
    for x in v:
        if not reps or x - reps[-1] > tol:
            reps.append(x)
    return np.array(reps)


def _make_compatible(by_side):
    """Common degree and knot vector per volume direction (in place); returns (knots, degrees)."""
    knots, degrees = [], []
    for d in range(3):
        users = [(side, SIDE_AXES[side].index(d)) for side in SIDES if d in SIDE_AXES[side]]
        p = max(by_side[s].degrees[k] for s, k in users)
        for s, k in users:
            f = by_side[s]
            if f.degrees[k] < p:
                f.set_from(f.surface().elevate_degree(k, p - f.degrees[k]))
        reps = _snap_knots(np.concatenate([by_side[s].knots[k] for s, k in users]))
        mult = np.zeros(reps.size, dtype=np.int64)
        snapped = {}
        for s, k in users:
            t = by_side[s].knots[k]
            j = np.abs(t[:, None] - reps[None, :]).argmin(axis=1)
            snapped[(s, k)] = j
            mult = np.maximum(mult, np.bincount(j, minlength=reps.size))
        for s, k in users:
            f = by_side[s]
            j = snapped[(s, k)]
            f.knots[k] = reps[j]
            have = np.bincount(j, minlength=reps.size)
            missing = np.repeat(reps, mult - have)
            if missing.size:
                f.set_from(f.surface().refine(k, missing))
        t = np.repeat(reps, mult)
        knots.append(t)
        degrees.append(p)
    return knots, degrees


def _place(net, side, cp):
    d = "uvw".index(side[0])
    idx = [slice(None)] * 3
    idx[d] = 0 if side[1] == "0" else -1
    net[tuple(idx)] = cp


def _check_edges(by_side, net_shape, knots, degrees, tol_abs):
    """Assemble the boundary net; every edge must be the same curve on its two faces."""
    from ..spline import Curve

    net = np.full(tuple(net_shape) + (3,), np.nan)
    count = np.zeros(net_shape)
    acc = np.zeros(tuple(net_shape) + (3,))
    for side in SIDES:
        f = by_side[side]
        tmp = np.full(tuple(net_shape) + (3,), np.nan)
        _place(tmp, side, f.cp)
        both = ~np.isnan(tmp[..., 0]) & (count > 0)
        if np.any(both):
            prev = acc[both] / count[both][:, None]
            gap = np.linalg.norm(tmp[both] - prev, axis=1)
            if gap.max() > tol_abs:
                # which edge, and how far apart are the curves (sampled)?
                where = np.argwhere(both)[int(np.argmax(gap))]
                dirs = [k for k in range(3) if 0 < where[k] < net_shape[k] - 1]
                d = dirs[0] if dirs else int(np.argmax(net_shape))
                sl = [int(x) for x in where]
                sl[d] = slice(None)
                c_new = Curve((knots[d],), (degrees[d],), tmp[tuple(sl)])
                c_old = Curve((knots[d],), (degrees[d],), (acc[tuple(sl)] / np.maximum(count[tuple(sl)], 1)[:, None]))
                s = np.linspace(0.0, 1.0, 201)
                dist = float(np.linalg.norm(c_new.evaluate(s) - c_old.evaluate(s), axis=1).max())
                fixed = [("uvw"[k] + ("0" if sl[k] == 0 else "1")) for k in range(3) if k != d]
                others = [by_side[o].index for o in fixed if o != side]
                raise InputError(
                    f"faces {f.index} and {others[0] if others else '?'} do not meet along their common edge "
                    f"(the {'uvw'[d]}-edge on sides {'/'.join(fixed)}): the edge curves are up to {dist:.6g} apart "
                    f"(control points up to {gap.max():.6g}; tolerance {tol_abs:.3g}); the six faces must share "
                    "their boundary curves with the same parametrisation")
        m = ~np.isnan(tmp[..., 0])
        acc[m] += tmp[m]
        count[m] += 1
    m = count > 0
    net[m] = acc[m] / count[m][:, None]
    return net


def signed_volume_of_net(net: np.ndarray) -> float:
    """Signed volume enclosed by the boundary control net of a box (divergence theorem).

    Each boundary quad of the control net is split into two triangles, oriented by
    the side's outward normal in a right-handed box, and ``V = (1/6) sum det(a, b, c)``.

    Parameters
    ----------
    net : (nu, nv, nw, 3) float array (only the boundary entries are read)

    Returns
    -------
    float, positive for a right-handed box
    """
    total = 0.0
    for side in SIDES:
        d = "uvw".index(side[0])
        P = np.take(net, 0 if side[1] == "0" else -1, axis=d)
        a, b, c, e = P[:-1, :-1], P[1:, :-1], P[1:, 1:], P[:-1, 1:]
        v = (np.einsum("...i,...i", a, np.cross(b, c)) + np.einsum("...i,...i", a, np.cross(c, e))).sum()
        total += _OUTWARD[side] * v / 6.0
    return float(total)


def box_from_faces(faces, *, tol: float = 1e-6) -> BoxFaces:
    """Match, orient and make compatible six boundary surfaces of a topological box.

    Parameters
    ----------
    faces : MultiPatch or sequence of six Surface (any order and orientation),
        or a :class:`BoxFaces` (returned unchanged)
    tol : float
        Distance (relative to the diagonal of the faces' control-point bounding box)
        within which corners and edge control points count as the same point.

    Returns
    -------
    BoxFaces
        knot vectors on ``[0, 1]``, common degrees, the boundary control net of the
        volume (right-handed) and which input face became which side.

    Raises
    ------
    InputError
        not six 3-D polynomial surfaces; corners or edges that do not meet (with the
        distance); faces that are not arranged like the faces of a cube.
    """
    if isinstance(faces, BoxFaces):
        return faces
    fs = _as_faces(faces)
    allp = np.concatenate([f.cp.reshape(-1, 3) for f in fs])
    diag = float(np.linalg.norm(allp.max(axis=0) - allp.min(axis=0)))
    if not diag > 0:
        raise InputError("the six faces are degenerate: all control points coincide")
    tol_abs = float(tol) * diag
    ids, pts = _cluster_corners(fs, tol_abs)
    if len(pts) != 8 or np.any(np.bincount(ids.ravel(), minlength=len(pts)) != 3):
        raise _corner_error(fs, ids, pts, tol_abs)
    labels = _label_corners(fs, ids, base=4)
    by_side = {}
    for f in fs:
        side = _orient(f, labels, ids)
        if side in by_side:
            raise InputError(f"faces {by_side[side].index} and {f.index} both lie on side {side} of the box")
        by_side[side] = f
    for f in fs:
        f.normalise_domain()
    knots, degrees = _make_compatible(by_side)
    shape = tuple(t.size - p - 1 for t, p in zip(knots, degrees))
    for side in SIDES:
        a, b = SIDE_AXES[side]
        if by_side[side].cp.shape[:2] != (shape[a], shape[b]):  # pragma: no cover - guarded by compatibility
            raise InputError(f"side {side}: control net {by_side[side].cp.shape[:2]} after compatibility, "
                             f"expected {(shape[a], shape[b])}")
    net = _check_edges(by_side, shape, knots, degrees, tol_abs)
    flipped = False
    if signed_volume_of_net(net) < 0:
        net = np.ascontiguousarray(net[:, :, ::-1])
        knots[2] = 1.0 - knots[2][::-1]
        flipped = True
    sources = []
    for side in SIDES:
        f = by_side[side]
        sources.append({"side": side, "input": int(f.index), "transposed": bool(f.transposed),
                        "reversed": [bool(r) for r in f.reversed]})
    if flipped:  # w reversed: sides w0 <-> w1 swap, and the w parameter of u/v sides is reversed
        sources = [dict(s) for s in sources]
        for s in sources:
            if s["side"] in ("w0", "w1"):
                s["side"] = "w1" if s["side"] == "w0" else "w0"
            else:
                s["reversed"][1] = not s["reversed"][1]
        sources.sort(key=lambda s: SIDES.index(s["side"]))
    net.setflags(write=False)
    return BoxFaces(tuple(np.asarray(t) for t in knots), tuple(int(p) for p in degrees), net, tuple(sources))
