"""Poly-NURBS fitting of several disk patches with C0/C1 continuity (paper 1 §4, Eq. 39–44).

The procedure of paper 1 §4, as functions:

1. :func:`find_layout` — adjacency of the patches from their shared boundary vertices
   (by position), the four corners of every patch so that corners of adjacent patches
   coincide, the shared sides (``interfaces``) and the connectivity matrix ``M_conn``.
2. :func:`parametrize_patches` — the shape-preserving map of each patch onto the unit
   square (§2.2) with the same chord-length parameters of the shared boundary vertices
   on both sides of every seam (§4 step 2b).
3. :func:`continuity_map` — the master–slave elimination (Fig. 6) as one sparse linear
   map ``x_all = T x_free`` from the independent control points to the control points of
   all patches: C0 makes the control points of a shared side coincide; C1 also puts the
   first inner rows on both sides on straight lines through the shared row (Eq. 39).
4. :func:`fit_multipatch` — ONE least-squares problem with thin-plate smoothing over all
   patches (Eq. 20/27 summed over the patches) with the constraints eliminated:
   ``(Tᵀ (G + Λ E) T) y = Tᵀ Dᵀ b`` (sparse, one LU factorisation with a symmetric
   minimum-degree ordering and diagonal pivots, :func:`spd_factor`, three right-hand sides).
5. :func:`seam_defects` — gap and normal angle across every seam, sampled.

:func:`fit_patches` runs them all.  :func:`count_design_variables` is Eq. 40 (with the
arrays of Eq. 41–44); :func:`count_independent_design_variables` counts by equivalence
classes of coupled directions (equal to Eq. 40 when the coupling graph has no cycle).

For the genetic algorithm (paper 1 §4, Fig. 7): :func:`direction_classes` gives the
classes of directions that inherit one degree and one knot vector; a poly-NURBS
genotype holds ``(p_c, β_c)`` per class, :func:`expand_class_genes` turns them into the
per-patch degrees and knot vectors that :func:`fit_multipatch` takes, and the fitness is
the total objective of that one constrained least-squares solve.

Speed (issue 12: the closed pipeline re-solves the coupled system some 300 times per run: search, DOP-I,
the correction rounds, DOP-II, the two-sided fit, and a layout of a genus-2 surface has 18-32 patches).
Measured on pretzel2 (32 patches, 31k points) the cost of one solve was mostly per patch and per seam row,
not per point: the thin-plate matrices (70 % of a small solve), the elimination in Python, SuperLU with
partial pivoting (the symmetric order lost: 3.4x the fill) and SciPy's two-pass DᵀD.  So:
:func:`spd_factor` (diagonal pivots), :func:`patch_energy_matrix` (memoised on the knots, with the 1-D
Gram matrices), :func:`cached_continuity_map` (memoised on the shapes, seams and the C1 ratios of the end
spans, which a DOP-I move of an inner knot keeps; the C0 rows by a union-find), :func:`_normal_matrix`
(the banded numba kernel).  All give the same fit to rounding (the caches and the union-find bit for bit);
a coupled solve of pretzel2 at the search's size went from 0.35-0.65 to 0.11-0.13 s.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError, RankDeficientFitError
from ._multipatch_layout import SIDE_NAMES, PatchLayout, find_layout

__all__ = [
    "PatchLayout", "find_layout", "parametrize_patches", "split_by_labels", "continuity_map",
    "ContinuityMap", "fit_multipatch", "MultiPatchFit", "seam_defects", "fit_patches",
    "PatchesResult", "count_design_variables", "count_independent_design_variables",
    "side_indices", "direction_classes", "expand_class_genes", "patch_metrics", "union_distances", "squeeze_share",
]

_ALONG = (0, 1, 0, 1)        # parameter direction along side k
_HIGH = (False, True, True, False)   # side k at the upper end of its cross direction


# --------------------------------------------------------------------------- inputs

def split_by_labels(mesh, labels):
    """Split one mesh into patches by a per-face label.

    Parameters
    ----------
    mesh : TriMesh
    labels : (m,) int array, one label per face (any integers; patches are ordered by label)

    Returns
    -------
    list of TriMesh, one per distinct label, vertices renumbered (shared seam vertices are
    copied into every patch that uses them)
    """
    from ..mesh import TriMesh

    lab = np.asarray(labels).ravel()
    if lab.shape != (mesh.n_faces,):
        raise InputError(f"{mesh.name}: the label file gives {lab.size} labels but the mesh has "
                         f"{mesh.n_faces} faces; give one integer label per face, in face order")
    if not np.issubdtype(lab.dtype, np.integer):
        if not np.all(np.isfinite(lab)) or np.any(lab != np.round(lab)):
            bad = int(np.flatnonzero(~np.isfinite(lab) | (lab != np.round(lab)))[0])
            raise InputError(f"{mesh.name}: face label {bad} is {lab[bad]!r}, expected an integer")
        lab = lab.astype(np.int64)
    out = []
    for k in np.unique(lab):
        f = np.asarray(mesh.faces)[lab == k]
        used, inv = np.unique(f.reshape(-1), return_inverse=True)
        out.append(TriMesh(np.asarray(mesh.vertices)[used], inv.reshape(-1, 3), name=f"{mesh.name}[label {k}]"))
    return out


# --------------------------------------------------------------------------- step 2: maps

def parametrize_patches(meshes, layout: PatchLayout, *, method: str = "shape-preserving"):
    """Map every patch onto the unit square with consistent seam parameters (paper 1 §4 step 2).

    Each patch is mapped as :func:`nurbsfit.param.parametrize` does (chord-length
    boundary, Eq. 9; convex-combination weights, Eq. 10–17; one sparse solve, Eq. 11)
    with the corners of ``layout``.  Before the interior solve, the boundary parameters
    of the slave side of every seam are replaced by those of the master side (the same
    chord-length parameters, reversed where the sides run in opposite directions), where
    both sides have the same seam vertices (step 2b).

    Returns
    -------
    params : list of Parametrization
    info : dict with ``seam_parameter_mismatch`` (largest difference of the two sides'
        own chord-length parameters before the replacement) and ``seams_matched``
        (seams whose parameters were made identical)
    """
    from ..mesh import TriMesh
    from ..param import Parametrization, map_quality, ring_weights, square_boundary_map
    from ..param import _meshops
    from ..param.boundary import boundary_sides
    from ..param.collapse import split_collapsed_triangles
    from ..param.core import solve_interior
    from ..param.weights import METHODS

    if method not in METHODS:
        raise InputError(f"unknown parametrization method {method!r}; expected one of {', '.join(METHODS)}")
    work, bnd, uvb, ncol, nspl = [], [], [], [], []
    for i, m in enumerate(meshes):
        c = layout.corners[i]
        b, side = boundary_sides(layout.boundaries[i], c)
        x2, f2, n_collapsed, n_split = split_collapsed_triangles(m.vertices, m.faces, b, side, c, name=m.name)
        w = TriMesh(x2, f2, name=m.name) if n_split else m
        b, u = square_boundary_map(w.vertices, b, c)
        work.append(w)
        bnd.append(b)
        uvb.append(np.array(u))
        ncol.append(n_collapsed)
        nspl.append(n_split)
    mismatch = 0.0
    matched = 0
    for itf in layout.interfaces:
        i, j = itf["patches"]
        ki, kj = itf["edges"]
        gi, ti = _side_params(layout, bnd[i], uvb[i], i, ki)
        gj, tj = _side_params(layout, bnd[j], uvb[j], j, kj)
        common = np.intersect1d(gi, gj)
        if len(common) == 0:
            continue
        mi = dict(zip(gi.tolist(), ti.tolist()))
        want = np.array([mi[g] for g in gj.tolist() if g in mi])
        have_mask = np.isin(gj, gi)
        if itf["flip"]:
            want = 1.0 - want
        mismatch = max(mismatch, float(np.max(np.abs(tj[have_mask] - want))))
        if len(gi) == len(gj) and have_mask.all():
            pos = _side_positions(layout, bnd[j], j, kj)
            a = _ALONG[kj]
            uvb[j][pos, a] = want
            matched += 1
    params = []
    for i, w in enumerate(work):
        info = _meshops.analyse(w, purpose=f"patch {i} of the patch layout")
        rows, cols, vals, winfo = ring_weights(w.vertices, info.rings, method=method)
        uv = solve_interior(w.n_vertices, info.interior, rows, cols, vals, bnd[i], uvb[i])
        q = map_quality(w.vertices, w.faces, uv)
        params.append(Parametrization(mesh=w, uv=uv, boundary=bnd[i], corners=layout.corners[i],
                                      method=method, quality=q, n_collapsed=ncol[i], n_split=nspl[i],
                                      info=dict(winfo)))
    return params, {"seam_parameter_mismatch": mismatch, "seams_matched": matched}


def _side_positions(layout, bnd, i, k):
    """Positions in ``bnd`` (rotated loop) of the vertices of side k, corner k to corner k+1."""
    c = layout.corners[i]
    where = {int(v): n for n, v in enumerate(bnd)}
    s, e = where[int(c[k])], where[int(c[(k + 1) % 4])]
    if e == 0:
        e = len(bnd)
    return np.arange(s, e + 1) % len(bnd)


def _side_params(layout, bnd, uvb, i, k):
    pos = _side_positions(layout, bnd, i, k)
    return layout.gids[i][bnd[pos]], uvb[pos, _ALONG[k]]


# --------------------------------------------------------------------------- step 5: constraints

def side_indices(shape, k) -> tuple[np.ndarray, np.ndarray]:
    """Control-point indices (flat, ``iu * nv + iv``) of side k and of its first inner row.

    Parameters
    ----------
    shape : (nu, nv)
    k : int, side 0..3 = v0, u1, v1, u0

    Returns
    -------
    boundary, inner : (n_along,) int64 arrays, ordered by increasing along-side parameter
    """
    nu, nv = shape
    iu, iv = np.arange(nu), np.arange(nv)
    if k == 0:
        return iu * nv, iu * nv + 1
    if k == 1:
        return (nu - 1) * nv + iv, (nu - 2) * nv + iv
    if k == 2:
        return iu * nv + nv - 1, iu * nv + nv - 2
    if k == 3:
        return iv, nv + iv
    raise InputError(f"side must be 0..3 (v0, u1, v1, u0), got {k!r}")


def _cross_factor(knots, degree, high):
    """|d/dn| factor of the cross-boundary derivative: c (P_boundary - P_inner) (The NURBS Book Eq. 3.7)."""
    t = np.asarray(knots, dtype=np.float64)
    p = int(degree)
    n = len(t) - p - 1
    return p / (t[-1] - t[n - 1]) if high else p / (t[p + 1] - t[0])


@dataclass(frozen=True, eq=False)
class ContinuityMap:
    """The master–slave elimination ``x_all = T x_free`` (paper 1 §4, Fig. 6, Eq. 39).

    Attributes
    ----------
    T : scipy.sparse.csr_array (n_all, n_free)
    offsets : (n_patches + 1,) int64, first global index of each patch's control points
    free : (n_free,) int64, the global index of each independent control point
    constraints : scipy.sparse.csr_array (n_constraints, n_all)
        Every constraint as a row ``C x = 0`` (redundant ones included), for oracles.
    n_redundant : int, constraints implied by earlier ones
    """

    T: object
    offsets: np.ndarray
    free: np.ndarray
    constraints: object
    n_redundant: int

    @property
    def n_free(self) -> int:
        return self.T.shape[1]


def continuity_map(shapes, degrees, knots, interfaces, *, continuity: str = "C0") -> ContinuityMap:
    """Build the sparse map from independent to all control points (paper 1 §4, Eq. 39).

    C0: the control points of the slave's shared side equal the master's (the lower
    patch index is the master).  C1: also ``s_1 = b + rho (b - m_1)`` for the first inner
    rows ``m_1`` (master) and ``s_1`` (slave) through the shared row ``b``, with
    ``rho = c_m / c_s`` the ratio of the cross-derivative factors of the two end knot
    spans (``rho = 1`` — Eq. 39, ``s_1 = 2 b - m_1`` — for equal knots), so that the
    cross-boundary derivatives match.  Constraints are eliminated in turn (sparse
    Gauss–Jordan on the dependency lists): a constraint implied by earlier ones is skipped,
    one that meets an already eliminated slave (e.g. the corner rows where four patches
    meet) eliminates another independent point instead.

    Parameters
    ----------
    shapes : list of (nu, nv) per patch
    degrees : list of (p, q);  knots : list of (tu, tv)
    interfaces : sequence of dict with ``patches`` [i, j], ``edges`` [k_i, k_j] (or ``sides``)
        and ``flip`` (bool or a list whose entry of the along-side direction is used)
    continuity : {"C0", "C1"}

    Returns
    -------
    ContinuityMap
    """
    return _eliminate(shapes, interfaces, _seam_ratios(shapes, degrees, knots, interfaces, continuity=continuity),
                      continuity=continuity)


def _seam_ratios(shapes, degrees, knots, interfaces, *, continuity: str = "C0") -> list:
    """Check that both sides of every seam have the same degree and knots along it; per interface the C1
    ratio ``rho = c_m / c_s`` of the cross-derivative factors (None for C0).

    The elimination (:func:`_eliminate`) depends on the shapes, the seams and these ratios only, not on the
    other knot values (:func:`cached_continuity_map` keys on them).
    """
    if continuity not in ("C0", "C1"):
        raise InputError(f"continuity must be 'C0' or 'C1', got {continuity!r}")
    rhos = []
    for n, itf in enumerate(interfaces):
        i, j = (int(v) for v in itf["patches"])
        ki, kj = _edges_of(itf)
        flip = _flip_of(itf, ki)
        ai, aj = _ALONG[ki], _ALONG[kj]
        ti, tj = np.asarray(knots[i][ai], float), np.asarray(knots[j][aj], float)
        pi_, pj = int(degrees[i][ai]), int(degrees[j][aj])
        tj_cmp = (1.0 - tj[::-1]) if flip else tj
        if pi_ != pj or ti.shape != tj.shape or not np.allclose(ti, tj_cmp, rtol=0, atol=1e-12):
            raise InputError(
                f"interface {n}: side {SIDE_NAMES[ki]} of patch {i} (degree {pi_}, {len(ti) - 2 * pi_ - 2} interior "
                f"knots) and side {SIDE_NAMES[kj]} of patch {j} (degree {pj}, {len(tj) - 2 * pj - 2} interior knots) "
                "must have the same degree and knot vector along the shared side for C0 continuity; give "
                "the same knots (and degrees) in both directions (P = Q, R1 = R2) when the layout couples "
                "u with v", parameter="knots")
        if continuity == "C1":
            ci = _cross_factor(knots[i][1 - ai], degrees[i][1 - ai], _HIGH[ki])
            cj = _cross_factor(knots[j][1 - aj], degrees[j][1 - aj], _HIGH[kj])
            rhos.append(float(ci / cj))
        else:
            rhos.append(None)
    return rhos


def _eliminate(shapes, interfaces, rhos, *, continuity: str = "C0") -> ContinuityMap:
    """The master–slave elimination of :func:`continuity_map` for the seam ratios ``rhos`` (:func:`_seam_ratios`)."""
    import scipy.sparse as sp

    sizes = [int(a) * int(b) for a, b in shapes]
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    n_all = int(offsets[-1])
    cons0, cons1 = [], []
    for itf, rho in zip(interfaces, rhos):
        i, j = (int(v) for v in itf["patches"])
        ki, kj = _edges_of(itf)
        flip = _flip_of(itf, ki)
        bi, ii = side_indices(shapes[i], ki)
        bj, ij = side_indices(shapes[j], kj)
        if flip:
            bj, ij = bj[::-1], ij[::-1]
        bi, ii = bi + offsets[i], ii + offsets[i]
        bj, ij = bj + offsets[j], ij + offsets[j]
        for s, m in zip(bj, bi):
            cons0.append((int(s), {int(m): 1.0}))
        if continuity == "C1":
            for s1, b, m1 in zip(ij, bi, ii):
                cons1.append((int(s1), {int(b): 1.0 + rho, int(m1): -rho}))
    rows, cols, vals = [], [], []
    for r_i, (s, rhs) in enumerate(cons0 + cons1):
        rows.append(r_i), cols.append(s), vals.append(1.0)
        for u, cu in rhs.items():
            rows.append(r_i), cols.append(u), vals.append(-cu)
    # C0 rows first, as a union-find: every expression is then one point with coefficient 1, and the
    # Gauss-Jordan rule below picks (its cases: the slave s still free -> s = root(m); else the larger of the
    # two roots goes) the same points as the general loop would, at a fraction of its cost (measured: the
    # elimination was a third of a coupled solve of 32 patches in the search)
    parent: dict = {}

    def find(v):
        root = v
        while root in parent:
            root = parent[root]
        while v != root:
            parent[v], v = root, parent[v]
        return root

    n_red = 0
    for s, rhs in cons0:
        (m,) = rhs
        ra, rb = find(s), find(m)
        if ra == rb:
            n_red += 1
        elif ra == s:
            parent[s] = rb
        else:
            parent[max(ra, rb)] = min(ra, rb)
    expr: dict = {}
    users: dict = {}
    for v in parent:
        root = find(v)
        expr[v] = {root: 1.0}
        users.setdefault(root, set()).add(v)

    def sub(v):
        return expr[v] if v in expr else {v: 1.0}

    for s, rhs in cons1:
        r: dict = {}
        for v, c in sub(s).items():
            r[v] = r.get(v, 0.0) + c
        for u, cu in rhs.items():
            for v, c in sub(u).items():
                r[v] = r.get(v, 0.0) - cu * c
        big = max((abs(c) for c in r.values()), default=0.0)
        r = {v: c for v, c in r.items() if abs(c) > 1e-12 * max(big, 1.0)}
        if not r:
            n_red += 1
            continue
        big = max(abs(c) for c in r.values())
        if s in r and abs(r[s]) >= 0.1 * big:
            piv = s
        else:
            piv = max(r, key=lambda v: (abs(r[v]), v))
        cp = r.pop(piv)
        new = {v: -c / cp for v, c in r.items()}
        for d in users.pop(piv, set()):
            e = expr.get(d)
            if e is None or piv not in e:
                continue
            cd = e.pop(piv)
            for v, c in new.items():
                val = e.get(v, 0.0) + cd * c
                if abs(val) > 1e-14:
                    e[v] = val
                    users.setdefault(v, set()).add(d)
                else:
                    e.pop(v, None)
        expr[piv] = new
        for v in new:
            users.setdefault(v, set()).add(piv)
    free = np.array([v for v in range(n_all) if v not in expr], np.int64)
    col = np.full(n_all, -1, np.int64)
    col[free] = np.arange(len(free))
    tr, tc, tv = list(free), list(range(len(free))), [1.0] * len(free)
    for d, e in expr.items():
        for v, c in e.items():
            tr.append(d), tc.append(int(col[v])), tv.append(c)
    T = sp.csr_array((np.asarray(tv, float), (np.asarray(tr, np.int64), np.asarray(tc, np.int64))),
                     shape=(n_all, len(free)))
    C = sp.csr_array((np.asarray(vals, float), (np.asarray(rows, np.int64), np.asarray(cols, np.int64))),
                     shape=(len(cons0) + len(cons1), n_all))
    return ContinuityMap(T=T, offsets=offsets, free=free, constraints=C, n_redundant=n_red)


def _edges_of(itf):
    if "edges" in itf:
        return int(itf["edges"][0]), int(itf["edges"][1])
    return SIDE_NAMES.index(itf["sides"][0]), SIDE_NAMES.index(itf["sides"][1])


def _flip_of(itf, ki):
    f = itf.get("flip", False)
    if isinstance(f, (list, tuple, np.ndarray)):
        return bool(f[_ALONG[ki]])
    return bool(f)


# --------------------------------------------------------------------------- step 6: the fit

@dataclass(frozen=True, eq=False)
class MultiPatchFit:
    """Result of :func:`fit_multipatch`.

    Attributes
    ----------
    multipatch : MultiPatch of Surface, with the interfaces (``continuity`` set)
    control_points : list of (nu, nv, 3) arrays
    lambdas : (n_patches,) smoothing weight of each patch
    f : float, Σ over patches of the data term ``Σ |S(u_k) - Q_k|²`` (Eq. 20 without λJ)
    n_free, n_all : ints, independent and all control points
    continuity : str
    seconds : dict, ``assemble``, ``eliminate``, ``solve``
    cmap : ContinuityMap
    """

    multipatch: object
    control_points: list
    lambdas: np.ndarray
    f: float
    n_free: int
    n_all: int
    continuity: str
    seconds: dict
    cmap: object


def _public_interfaces(interfaces, continuity):
    out = []
    for itf in interfaces:
        ki, kj = _edges_of(itf)
        ai, aj = _ALONG[ki], _ALONG[kj]
        flip = _flip_of(itf, ki)
        orient = [0, 0]
        orient[ai] = aj
        orient[1 - ai] = 1 - aj
        fl = [False, False]
        fl[ai] = flip
        fl[1 - ai] = SIDE_NAMES[ki][1] == SIDE_NAMES[kj][1]
        out.append({"patches": [int(itf["patches"][0]), int(itf["patches"][1])],
                    "sides": [SIDE_NAMES[ki], SIDE_NAMES[kj]], "orientation": orient, "flip": fl,
                    "continuity": continuity})
    return out


def spd_factor(A):
    """Sparse LU of a symmetric positive (semi-)definite matrix with diagonal pivots (SuperLU).

    Minimum degree on ``A^T + A`` (``MMD_AT_PLUS_A``, 3.6x faster than the default COLAMD for the femur
    with 4 x 33 x 33 control points) *and* ``DiagPivotThresh = 0``: the pivots stay on the diagonal, so the
    symmetric fill-reducing order is kept.  With SuperLU's default threshold of 1 (partial pivoting)
    off-diagonal pivots are taken whenever a column holds a larger entry, which destroys the order:
    measured on pretzel2 (32 patches, 3138 independent control points) 1.87 M against 0.56 M factor
    entries, 0.26 s against 0.027 s.  Diagonal pivots are stable for an SPD matrix (no growth); the
    solution agrees to ~1e-14 relative.  A zero pivot (a singular system) still raises RuntimeError.
    """
    from scipy.sparse.linalg import splu

    return splu(A, permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True, "DiagPivotThresh": 0.0})


def _normal_matrix(D):
    """``G = DᵀD`` (csr) of a design matrix with the same number of entries in every row.

    The numba kernel of DOP-II (:func:`nurbsfit.fit._gradients_kernels.gram_band`: the upper band, one pass over
    the points) and one symmetric csr of it, instead of SciPy's two passes of the sparse product (which were
    18 % of the closed pipeline's time on pretzel2, 32 patches, 31k points).  The same sums in another order
    (rounding).  A matrix whose rows differ in length (a general sparse one) takes the SciPy product.
    """
    import scipy.sparse as sp

    D = sp.csr_array(D)
    N, n = D.shape
    L = int(D.indptr[1] - D.indptr[0]) if N else 0
    if N == 0 or L == 0 or not np.all(np.diff(D.indptr) == L):
        return (D.T @ D).tocsr()
    if not D.has_sorted_indices:
        D = D.copy()
        D.sort_indices()
    from ._gradients_kernels import gram_band

    cols = np.ascontiguousarray(D.indices.reshape(N, L), dtype=np.int64)
    kd = int((cols[:, -1] - cols[:, 0]).max())
    B = gram_band(cols, np.ascontiguousarray(D.data.reshape(N, L), dtype=np.float64), n, kd)
    r = np.repeat(np.arange(n), kd + 1)
    d = np.tile(np.arange(kd + 1), n)
    c = r + d
    v = B.ravel()
    ok = (c < n) & (v != 0)
    r, c, d, v = r[ok], c[ok], d[ok], v[ok]
    off = d > 0
    return sp.csr_array((np.concatenate([v, v[off]]), (np.concatenate([r, c[off]]), np.concatenate([c, r[off]]))),
                        shape=(n, n))


_ENERGY_CACHE: dict = {}
_ENERGY_CACHE_SIZE = 128
_CMAP_CACHE: dict = {}
_CMAP_CACHE_SIZE = 32


def _knot_key(knots, degrees):
    """A hashable key of one patch's (tu, tv) and (p, q): the exact bytes of the knot values."""
    return (int(degrees[0]), int(degrees[1]), np.asarray(knots[0], np.float64).tobytes(),
            np.asarray(knots[1], np.float64).tobytes())


def patch_energy_matrix(knots, degrees):
    """The B-spline thin-plate matrix of one patch (:func:`nurbsfit.fit.lsq.energy_matrix`), memoised.

    The matrix depends on the degrees and the knot values only, and the patches of a layout share a
    few knot vectors (one per class of coupled directions), so that a fit of 32 patches needs a handful
    of distinct matrices, and the rounds of the search, DOP-I, the correction, DOP-II and the two-sided
    fit repeat them.  Measured (pretzel2, 32 patches): the energy matrices were 70 % of a coupled solve.
    The 1-D Gram matrices are memoised too (a search's genotypes pair a few knot vectors in many ways), and
    a small net's matrix is summed from dense Kronecker products (the same products and sums as the sparse
    ones).  The key is the exact bytes of the knots (the same matrix bit for bit); at most
    ``_ENERGY_CACHE_SIZE`` are kept (the oldest dropped).  The matrix returned is shared: do not modify it.
    """
    import scipy.sparse as sp

    key = _knot_key(knots, degrees)
    E = _ENERGY_CACHE.get(key)
    if E is None:
        ga, gb = _gram_cached(knots[0], degrees[0]), _gram_cached(knots[1], degrees[1])
        if len(ga[0]) * len(gb[0]) <= _DENSE_KRON_MAX:
            # the same products and sums as the sparse Kronecker products of energy_matrix, in one dense pass
            E = sp.csr_array(np.kron(ga[2], gb[0]) + 2 * np.kron(ga[1], gb[1]) + np.kron(ga[0], gb[2]))
        else:
            Ua = [sp.csr_array(ga[r]) for r in range(3)]
            Vb = [sp.csr_array(gb[r]) for r in range(3)]
            E = sp.csr_array(sp.kron(Ua[2], Vb[0]) + 2 * sp.kron(Ua[1], Vb[1]) + sp.kron(Ua[0], Vb[2]))
        if len(_ENERGY_CACHE) >= _ENERGY_CACHE_SIZE:
            _ENERGY_CACHE.pop(next(iter(_ENERGY_CACHE)))
        _ENERGY_CACHE[key] = E
    return E


_GRAM_CACHE: dict = {}
_DENSE_KRON_MAX = 600


def _gram_cached(t, p):
    """The 1-D Gram matrices of the basis and its first two derivatives (``gram_1d``), memoised on the knots."""
    from ..spline.gram import gram_1d

    t = np.asarray(t, np.float64)
    key = (int(p), t.tobytes())
    g = _GRAM_CACHE.get(key)
    if g is None:
        g = gram_1d(t, int(p))[0]
        if len(_GRAM_CACHE) >= 4 * _ENERGY_CACHE_SIZE:
            _GRAM_CACHE.pop(next(iter(_GRAM_CACHE)))
        _GRAM_CACHE[key] = g
    return g


def _interfaces_key(interfaces):
    return tuple((tuple(int(v) for v in itf["patches"]), _edges_of(itf), repr(itf.get("flip", False)))
                 for itf in interfaces)


def cached_continuity_map(shapes, degrees, knots, interfaces, *, continuity: str = "C0") -> ContinuityMap:
    """:func:`continuity_map`, memoised on what the elimination depends on: the shapes, the seams and the
    C1 ratios of the end knot spans across every seam (:func:`_seam_ratios`; the seams' knots are checked
    on every call).

    The elimination is plain Python over every seam row (0.04-0.06 s for 32 patches, once per solve); the
    parameter correction, DOP-II and the two-sided fit re-solve with the same knots round after round, and
    a DOP-I move of a knot that is not next to an end keeps every ratio: the map is then the same, bit
    for bit.  The map returned is shared: do not modify it.
    """
    rhos = _seam_ratios(shapes, degrees, knots, interfaces, continuity=continuity)
    key = (continuity, tuple((int(a), int(b)) for a, b in shapes), _interfaces_key(interfaces),
           np.asarray([np.nan if r is None else r for r in rhos], np.float64).tobytes())
    cm = _CMAP_CACHE.get(key)
    if cm is None:
        cm = _eliminate(shapes, interfaces, rhos, continuity=continuity)
        if len(_CMAP_CACHE) >= _CMAP_CACHE_SIZE:
            _CMAP_CACHE.pop(next(iter(_CMAP_CACHE)))
        _CMAP_CACHE[key] = cm
    return cm


def fit_multipatch(points, uv, *, degrees, knots, interfaces, continuity: str = "C0",
                   smoothing="paper", boundaries=(), linear_constraints=None, weights=None,
                   point_weights=None) -> MultiPatchFit:
    """Fit all patches at once: least squares with thin-plate smoothing under C0/C1 constraints.

    Minimises ``Σ_i ( |D_i x_i - b_i|² + λ_i x_iᵀ E_i x_i )`` (paper 1 Eq. 20, 24, 27 per
    patch) over ``x = T y`` (:func:`continuity_map`), i.e. solves the sparse normal
    equations ``Tᵀ (G + Λ E) T y = Tᵀ Dᵀ b`` with one LU factorisation (SuperLU) and three
    right-hand sides (x, y, z).

    Parameters
    ----------
    points : list of (N_i, 3) arrays;  uv : list of (N_i, 2) arrays in [0, 1]²
    degrees : tuple (p, q) for all patches, or a list of (p, q) per patch, keyword-only
    knots : tuple (r1, r2) of uniform interior knot counts or (tu, tv) of knot vectors for all
        patches, or a list of those per patch
    interfaces : as for :func:`continuity_map`
    continuity : {"C0", "C1"}
    smoothing : "paper" (λ_i = ‖G_i‖_F / ‖E_i‖_F, Eq. 30, per patch) or a number ≥ 0 (all patches)
    boundaries : free sides, passed on to the MultiPatch
    linear_constraints : optional ``(C, d)``: extra affine constraints ``C x = d`` that may
        couple the coordinates, ``C`` sparse ``(n_c, 3 n_all)`` on all control points
        flattened in C order (index ``3 i + coordinate`` of control point ``i`` in the
        order of ``offsets``), ``d (n_c,)``.  Independent rows are required (no duplicates).
        The system is then one Lagrange (KKT) solve in the ``3 n_free`` unknowns instead of
        three right-hand sides (used by :func:`nurbsfit.solid.faces.fit_box_faces` to keep
        the faces of a solid meeting at convex angles).
    weights : optional list of (nu, nv) arrays or None per patch: rational patches (the design
        matrix and the thin-plate matrix of the rational basis,
        :func:`nurbsfit.fit.multipatch_weights.rational_patch_matrices`).  The seam constraints are
        those of the control points, so the weights of the shared rows and of the first inner rows
        next to every seam must be 1 for the seams to stay C0/C1 (DOP-II keeps them so).
    point_weights : optional list of (N_i,) arrays >= 0 or None per patch: data weights, the data
        term becomes ``Σ_k w_k |D_k x - b_k|²`` (0: the point is left to the smoothing term;
        :func:`nurbsfit.solid.faces.fit_box_faces` lowers them next to a fold of a face).
        ``MultiPatchFit.f`` is then the weighted residual.

    Returns
    -------
    MultiPatchFit

    Raises
    ------
    RankDeficientFitError
        When the reduced normal equations are singular (too many knots for the data and no
        smoothing).
    """
    import scipy.sparse as sp

    from ..spline import MultiPatch, Surface, surface_design_matrix
    from .lsq import resolve_knots

    n_p = len(points)
    if len(uv) != n_p or n_p == 0:
        raise InputError(f"points and uv must be lists of the same non-zero length, got {n_p} and {len(uv)}")
    degs = _per_patch(degrees, n_p, "degrees")
    kn = _per_patch(knots, n_p, "knots")
    degs = [(int(d[0]), int(d[1])) for d in degs]
    kn = [tuple(np.asarray(t, float) for t in resolve_knots(k, d)) for k, d in zip(kn, degs)]
    if weights is not None and len(weights) != n_p:
        raise InputError(f"weights must be a list of one (nu, nv) array or None per patch ({n_p}), got {len(weights)}",
                         parameter="weights")
    if point_weights is not None and len(point_weights) != n_p:
        raise InputError(f"point_weights must be a list of one (N_i,) array or None per patch ({n_p}), got "
                         f"{len(point_weights)}", parameter="point_weights")
    if isinstance(smoothing, str) and smoothing != "paper":
        raise InputError(f"smoothing must be 'paper' or a number >= 0, got {smoothing!r}")
    if not isinstance(smoothing, str) and not float(smoothing) >= 0:
        raise InputError(f"smoothing must be 'paper' or a number >= 0, got {smoothing!r}")
    t0 = time.perf_counter()
    shapes = [(len(t[0]) - d[0] - 1, len(t[1]) - d[1] - 1) for t, d in zip(kn, degs)]
    H, R, lams, Ds = [], [], [], []
    for i in range(n_p):
        P = np.asarray(points[i], float)
        U = np.asarray(uv[i], float)
        if P.ndim != 2 or P.shape[1] != 3 or U.shape != (len(P), 2):
            raise InputError(f"patch {i}: points must be (N, 3) and uv (N, 2), got {P.shape} and {U.shape}")
        w_i = None if weights is None else weights[i]
        if w_i is not None and np.all(np.asarray(w_i) == 1.0):
            w_i = None
        if w_i is None:
            D = surface_design_matrix(kn[i], degs[i], np.clip(U, 0.0, 1.0))
            E = patch_energy_matrix(kn[i], degs[i])
        else:
            from .multipatch_weights import rational_patch_matrices

            w_i = np.asarray(w_i, float).reshape(shapes[i])
            if not np.all(w_i > 0):
                raise InputError(f"patch {i}: weights must be > 0, got a smallest of {float(w_i.min())}",
                                 parameter="weights")
            D, E = rational_patch_matrices(P, U, degs[i], kn[i], w_i)
        if point_weights is not None and point_weights[i] is not None:
            pw = np.asarray(point_weights[i], float).ravel()
            if pw.shape != (len(P),) or not np.all(np.isfinite(pw)) or np.any(pw < 0):
                raise InputError(f"patch {i}: point_weights must be {len(P)} finite numbers >= 0, one per point",
                                 parameter="point_weights")
            sw = np.sqrt(pw)
            D = (sp.diags_array(sw) @ D).tocsr()
            P = P * sw[:, None]
        G = _normal_matrix(D)
        if isinstance(smoothing, str):
            ne = float(sp.linalg.norm(E, "fro"))
            lam = float(sp.linalg.norm(G, "fro")) / ne if ne > 0 else 0.0
        else:
            lam = float(smoothing)
        lams.append(lam)
        H.append(G + lam * E)
        R.append(D.T @ P)
        Ds.append(D)
    Hb = sp.block_diag(H, format="csr")
    Rb = np.vstack(R)
    t1 = time.perf_counter()
    cmap = cached_continuity_map(shapes, degs, kn, interfaces, continuity=continuity)
    T = cmap.T
    t2 = time.perf_counter()
    A = (T.T @ Hb @ T).tocsc()
    rhs = T.T @ Rb
    try:
        lu = spd_factor(A)
    except RuntimeError as exc:
        raise RankDeficientFitError(
            f"the multi-patch least-squares system ({A.shape[0]} independent control points) is singular "
            f"({exc}): some knot spans hold no parameters; use fewer knots or a smoothing > 0",
            parameter="knots") from None
    if linear_constraints is None:
        y = lu.solve(np.ascontiguousarray(rhs))
    else:
        y = _solve_with_constraints(A, rhs, T, linear_constraints)
    if not np.all(np.isfinite(y)):
        raise RankDeficientFitError("the multi-patch least-squares solution is not finite; use fewer knots "
                                    "or a smoothing > 0", parameter="knots")
    x = T @ y
    t3 = time.perf_counter()
    cps = []
    f = 0.0
    surfaces = []
    for i in range(n_p):
        X = x[cmap.offsets[i]:cmap.offsets[i + 1]]
        cps.append(X.reshape(shapes[i][0], shapes[i][1], 3))
        b = np.asarray(points[i], float)
        if point_weights is not None and point_weights[i] is not None:
            b = b * np.sqrt(np.asarray(point_weights[i], float).ravel())[:, None]
        f += float(np.sum((Ds[i] @ X - b) ** 2))
        w_i = None if weights is None or weights[i] is None else np.asarray(weights[i], float).reshape(shapes[i])
        surfaces.append(Surface(knots=kn[i], degrees=degs[i], control_points=cps[i],
                                weights=None if w_i is None or np.all(w_i == 1.0) else w_i))
    bnds = tuple({"patch": int(a), "side": SIDE_NAMES[int(k)] if not isinstance(k, str) else k}
                 for (a, k) in boundaries)
    mp = MultiPatch(patches=tuple(surfaces), interfaces=tuple(_public_interfaces(interfaces, continuity)),
                    boundaries=bnds)
    return MultiPatchFit(multipatch=mp, control_points=cps, lambdas=np.asarray(lams), f=f,
                         n_free=cmap.n_free, n_all=int(cmap.offsets[-1]), continuity=continuity,
                         seconds={"assemble": t1 - t0, "eliminate": t2 - t1, "solve": t3 - t2}, cmap=cmap)


def _solve_with_constraints(A, rhs, T, linear_constraints):
    """min ``Σ_c (y_cᵀ A y_c - 2 rhs_cᵀ y_c)`` s.t. ``C (T ⊗ I3) y = d``: the KKT system, one sparse LU."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    C, d = linear_constraints
    C = sp.csr_array(C)
    d = np.asarray(d, float).ravel()
    n_free = A.shape[0]
    if C.shape[1] != 3 * T.shape[0] or C.shape[0] != d.size:
        raise InputError(f"linear_constraints: C must be (n_c, {3 * T.shape[0]}) and d (n_c,), got {C.shape} and "
                         f"{d.shape}", parameter="linear_constraints")
    A3 = sp.kron(A, sp.identity(3), format="csr")
    B = (C @ sp.kron(T, sp.identity(3), format="csr")).tocsr()
    K = sp.block_array([[A3, B.T], [B, None]], format="csc")
    r = np.concatenate([np.asarray(rhs, float).reshape(-1), d])
    try:
        sol = splu(K).solve(r)
    except RuntimeError as exc:
        raise RankDeficientFitError(
            f"the constrained multi-patch system ({K.shape[0]} unknowns) is singular ({exc}): the extra linear "
            "constraints are dependent or the knot spans hold no parameters", parameter="linear_constraints") from None
    return sol[:3 * n_free].reshape(n_free, 3)


def _per_patch(value, n_p, name):
    """A ``list`` gives one entry per patch; anything else (a tuple) is used for all patches."""
    if isinstance(value, list):
        if len(value) != n_p:
            raise InputError(f"{name} given as a list must have one entry per patch ({n_p}), got {len(value)}")
        return list(value)
    return [value] * n_p


# --------------------------------------------------------------------------- seam measures

def _side_params_uv(k, t):
    t = np.asarray(t, float)
    z, o = np.zeros_like(t), np.ones_like(t)
    return np.column_stack([(t, z), (o, t), (t, o), (z, t)][k])


def seam_defects(multipatch, interfaces, *, samples: int = 201, degenerate: float = 1e-3) -> list:
    """Gap and normal angle across every shared side, sampled at ``samples`` points.

    Parameters
    ----------
    multipatch : MultiPatch of surfaces
    interfaces : as for :func:`continuity_map`
    samples : int, points per side (uniform in the along-side parameter)
    degenerate : float, sample points where ``|S_u × S_v| < degenerate |S_u| |S_v|`` on either
        side (a collapsed side) have no normal and are skipped for the angle.  The two end
        samples (the corners: where three or more patches meet, the normal of a patch whose
        corner is a 180° turn is not defined) are reported apart.

    Returns
    -------
    list of dict per interface: ``patches``, ``sides``, ``max_gap``, ``max_normal_angle_deg``
    ``mean_normal_angle_deg`` and ``p95_normal_angle_deg`` (inner samples),
    ``max_normal_angle_deg_at_corners``, ``n_skipped``,
    ``max_cross_derivative_mismatch`` (|outward
    derivative of one side + outward derivative of the other|, 0 for parametric C1)
    """
    out = []
    t = np.linspace(0.0, 1.0, int(samples))
    for itf in interfaces:
        i, j = (int(v) for v in itf["patches"])
        ki, kj = _edges_of(itf)
        flip = _flip_of(itf, ki)
        Si, Sj = multipatch.patches[i], multipatch.patches[j]
        ui = _side_params_uv(ki, t)
        uj = _side_params_uv(kj, 1.0 - t if flip else t)
        di = Si.derivatives(ui, order=1)
        dj = Sj.derivatives(uj, order=1)
        gap = float(np.max(np.linalg.norm(di[:, 0, 0] - dj[:, 0, 0], axis=1)))
        ni = np.cross(di[:, 1, 0], di[:, 0, 1])
        nj = np.cross(dj[:, 1, 0], dj[:, 0, 1])
        si = np.linalg.norm(di[:, 1, 0], axis=1) * np.linalg.norm(di[:, 0, 1], axis=1)
        sj = np.linalg.norm(dj[:, 1, 0], axis=1) * np.linalg.norm(dj[:, 0, 1], axis=1)
        li, lj = np.linalg.norm(ni, axis=1), np.linalg.norm(nj, axis=1)
        ok = (li > degenerate * si) & (lj > degenerate * sj)
        ends = np.zeros(len(t), bool)
        ends[[0, -1]] = True
        # atan2(|n_i x n_j|, n_i . n_j): accurate for tiny angles too
        angle = np.degrees(np.arctan2(np.linalg.norm(np.cross(ni, nj), axis=1), np.einsum("ij,ij->i", ni, nj)))
        ang = angle[ok & ~ends]
        corner_ang = angle[ends]
        # outward cross derivatives: -d/du at u0, +d/du at u1, ...
        ci = (di[:, 0, 1] if _ALONG[ki] == 0 else di[:, 1, 0]) * (1.0 if _HIGH[ki] else -1.0)
        cj = (dj[:, 0, 1] if _ALONG[kj] == 0 else dj[:, 1, 0]) * (1.0 if _HIGH[kj] else -1.0)
        out.append({"patches": [i, j], "sides": [SIDE_NAMES[ki], SIDE_NAMES[kj]], "max_gap": gap,
                    "max_normal_angle_deg": float(ang.max()) if len(ang) else float("nan"),
                    "mean_normal_angle_deg": float(ang.mean()) if len(ang) else float("nan"),
                    "p95_normal_angle_deg": float(np.percentile(ang, 95)) if len(ang) else float("nan"),
                    "max_normal_angle_deg_at_corners": float(corner_ang.max()),
                    "n_skipped": int((~ok & ~ends).sum()),
                    "max_cross_derivative_mismatch": float(np.max(np.linalg.norm(ci + cj, axis=1)))})
    return out


# --------------------------------------------------------------------------- Eq. 40

def count_design_variables(M, r) -> int:
    """Independent design variables of the poly-NURBS exploration phase, paper 1 Eq. 40.

    ``N = 4 n_p - 2 Σ_kl Z_kl + Σ_k (r_k - a_k)``, ``Z = (M + M̄)/2`` (Eq. 42), ``a = Z r``,
    with ``M̄`` the antisymmetric copy of M (Eq. 44: ``M̄_kl = M_kl`` for ``l > k``,
    ``M̄_lk = -M_kl``), so ``Z`` is the strict upper triangle of M: each coupled pair of
    directions is counted once; the later direction inherits the degree, the knot count and
    the ``r`` knot values of the earlier one.

    Parameters
    ----------
    M : (2 n_p, 2 n_p) 0/1 symmetric array (Eq. 43; :meth:`PatchLayout.direction_coupling`):
        index ``k < n_p`` is the u direction of patch k, ``n_p + k`` its v direction
    r : (2 n_p,) numbers of interior knots (Eq. 41): ``r_1`` of every patch, then ``r_2``

    Returns
    -------
    int
    """
    M = np.asarray(M, dtype=np.int64)
    r = np.asarray(r, dtype=np.int64).ravel()
    n2 = M.shape[0]
    if M.shape != (n2, n2) or n2 % 2 or r.shape != (n2,):
        raise InputError(f"M must be (2 n_p, 2 n_p) and r (2 n_p,), got {M.shape} and {r.shape}")
    if not np.array_equal(M, M.T):
        raise InputError("M must be symmetric (Eq. 44: M_lk = M_kl)")
    Mbar = np.triu(M, 1) - np.triu(M, 1).T          # Eq. 44, zero diagonal
    Z = (M - np.diag(np.diag(M)) + Mbar) // 2        # Eq. 42: strict upper triangle
    a = Z @ r
    return int(4 * (n2 // 2) - 2 * Z.sum() + (r - a).sum())


def count_independent_design_variables(M, r) -> int:
    """Independent design variables counted by classes of coupled directions.

    Each class of directions linked (transitively) by M shares one degree, one knot count
    and its knot values: ``N = Σ_classes (2 + r_class)``.  Equals :func:`count_design_variables`
    when the graph of M has no cycle; with a cycle (e.g. patches around a tube) Eq. 40
    subtracts one coupling too many per cycle.

    Raises
    ------
    InputError when coupled directions have different ``r``.
    """
    from scipy.sparse.csgraph import connected_components

    M = np.asarray(M, dtype=np.int64)
    r = np.asarray(r, dtype=np.int64).ravel()
    n_c, lab = connected_components(M != 0, directed=False)
    total = 0
    for c in range(n_c):
        rc = np.unique(r[lab == c])
        if len(rc) != 1:
            raise InputError(f"coupled directions {np.flatnonzero(lab == c).tolist()} have different numbers "
                             f"of interior knots {rc.tolist()}; directions along a shared side need equal knots")
        total += 2 + int(rc[0])
    return int(total)


# --------------------------------------------------------------------------- GA genes per class

def direction_classes(layout_or_interfaces, n_patches=None) -> list:
    """Classes of parameter directions that must share one degree and one knot vector.

    Directions are linked by the shared sides (Eq. 43); within a class each member runs
    either with the class's reference direction or against it (``reversed``: its knot
    vector is the mirror ``1 - t[::-1]`` of the class's).  These classes are the species
    of a poly-NURBS genotype: one degree and one set of knot genes β (Eq. 31) per class
    (:func:`count_independent_design_variables` counts them).

    Parameters
    ----------
    layout_or_interfaces : PatchLayout, or a sequence of interface dicts (then give n_patches)

    Returns
    -------
    list of dict ``{"members": [(patch, direction, reversed), ...], "symmetric": bool}``;
    ``symmetric`` is True when a cycle of shared sides reverses the class onto itself (its
    knot vector must then be symmetric).  Every (patch, direction) is in exactly one class,
    classes ordered by their first member.
    """
    if isinstance(layout_or_interfaces, PatchLayout):
        interfaces, n_p = layout_or_interfaces.interfaces, layout_or_interfaces.n_patches
    else:
        interfaces, n_p = layout_or_interfaces, int(n_patches)
    adj: dict = {}
    for itf in interfaces:
        i, j = (int(v) for v in itf["patches"])
        ki, kj = _edges_of(itf)
        a, b = (i, _ALONG[ki]), (j, _ALONG[kj])
        f = _flip_of(itf, ki)
        adj.setdefault(a, []).append((b, f))
        adj.setdefault(b, []).append((a, f))
    seen: dict = {}
    out = []
    for i in range(n_p):
        for d in (0, 1):
            if (i, d) in seen:
                continue
            seen[(i, d)] = False
            members, stack, sym = [], [(i, d)], False
            while stack:
                node = stack.pop()
                members.append((node[0], node[1], seen[node]))
                for (nb, f) in adj.get(node, []):
                    want = seen[node] ^ f
                    if nb not in seen:
                        seen[nb] = want
                        stack.append(nb)
                    elif seen[nb] != want:
                        sym = True
            out.append({"members": sorted(members), "symmetric": sym})
    return out


def expand_class_genes(classes, n_patches, degrees, interior_knots):
    """Per-patch degrees and knot vectors from one degree and interior knots per class.

    Parameters
    ----------
    classes : output of :func:`direction_classes`
    n_patches : int
    degrees : (n_classes,) ints;  interior_knots : list of (r_c,) arrays in (0, 1), increasing
        (e.g. from the GA's knot genes by Eq. 31, ``nurbsfit.fit.search.knots_from_beta``)

    Returns
    -------
    degrees : list of (p, q) per patch;  knots : list of (tu, tv) full clamped knot vectors
    """
    from ..spline import knots_from_interior

    if len(degrees) != len(classes) or len(interior_knots) != len(classes):
        raise InputError(f"give one degree and one interior knot array per class ({len(classes)}), got "
                         f"{len(degrees)} and {len(interior_knots)}")
    deg = [[0, 0] for _ in range(n_patches)]
    kn = [[None, None] for _ in range(n_patches)]
    for c, (cls, p, ik) in enumerate(zip(classes, degrees, interior_knots)):
        ik = np.sort(np.asarray(ik, dtype=np.float64).ravel())
        if cls["symmetric"] and not np.allclose(ik, 1.0 - ik[::-1], atol=1e-12):
            raise InputError(f"direction class {c} is reversed onto itself by a cycle of shared sides; its "
                             "interior knots must be symmetric (t -> 1 - t)")
        for (i, d, rev) in cls["members"]:
            deg[i][d] = int(p)
            kn[i][d] = np.asarray(knots_from_interior(int(p), (1.0 - ik[::-1]) if rev else ik), dtype=np.float64)
    return [tuple(d) for d in deg], [tuple(k) for k in kn]


# --------------------------------------------------------------------------- everything

@dataclass(frozen=True, eq=False)
class PatchesResult:
    """Result of :func:`fit_patches`: layout, maps, fit and measures."""

    layout: PatchLayout
    params: list
    fit: MultiPatchFit
    patch_metrics: list
    total_metrics: dict
    seams: list
    distances: list
    info: dict = field(default_factory=dict)

    @property
    def multipatch(self):
        return self.fit.multipatch


def fit_patches(meshes, *, degrees=(3, 3), knots=(4, 4), continuity: str = "C0", smoothing="paper",
                tol: float = 1e-6, collapse: float = 0.02, method: str = "shape-preserving",
                samples: int = 201, names=None, corners=None, bar=None, distances: str = "own",
                reweight_squeezed=None, reweight_rounds: int = 2) -> PatchesResult:
    """Paper 1 §4 end to end: layout, maps, one constrained fit, distances and seam measures.

    Parameters
    ----------
    meshes : list of TriMesh disks sharing their seam vertices by position
    degrees : (p, q);  knots : (r1, r2) interior knot counts (uniform) or (tu, tv) for all patches
    continuity : {"C0", "C1"};  smoothing : "paper" or a number ≥ 0
    tol, collapse, corners : see :func:`find_layout`;  method : parametrization weights
    samples : points per side for :func:`seam_defects`
    distances : "own" (each point to its own patch) or "union" (to the poly-NURBS), see :func:`patch_metrics`
    bar : optional progress bar (``update(1)`` after each of 4 stages)
    reweight_squeezed : None or float, a patch whose map puts more than this share of its area under
        1/10 of its fair share of the square (:func:`squeeze_share`) gets its map stretch-reweighted
        (:func:`nurbsfit.solid.faces._stretch_reweight`, ``reweight_rounds`` rounds, the round with
        the least squeezed area kept; boundary parameters fixed, so the seams keep theirs); the
        patches changed and their shares before/after are in ``info["reweighted"]``

    Returns
    -------
    PatchesResult
    """

    t0 = time.perf_counter()
    seconds = {}
    layout = find_layout(meshes, tol=tol, collapse=collapse, corners=corners, names=names)
    seconds["layout"] = time.perf_counter() - t0
    _tick(bar)
    t = time.perf_counter()
    params, pinfo = parametrize_patches(meshes, layout, method=method)
    reweighted = []
    if reweight_squeezed is not None:
        from ..solid.faces import _stretch_reweight

        for i, q in enumerate(params):
            sh = squeeze_share(q)
            if sh > float(reweight_squeezed):
                q2 = _stretch_reweight(q, int(reweight_rounds), keep_best=True)
                sh2 = squeeze_share(q2)
                if sh2 < sh:
                    params[i] = q2
                reweighted.append({"patch": i, "squeeze_share": round(sh, 4), "after": round(sh2, 4),
                                   "kept": bool(sh2 < sh)})
    seconds["parametrize"] = time.perf_counter() - t
    _tick(bar)
    t = time.perf_counter()
    pts = [np.asarray(p.mesh.vertices, float) for p in params]
    uvs = [np.clip(np.asarray(p.uv, float), 0.0, 1.0) for p in params]
    fit = fit_multipatch(pts, uvs, degrees=degrees, knots=knots, interfaces=layout.interfaces,
                         continuity=continuity, smoothing=smoothing, boundaries=layout.free_sides)
    seconds["fit"] = time.perf_counter() - t
    _tick(bar)
    t = time.perf_counter()
    allp = np.concatenate(pts)
    diag = float(np.linalg.norm(allp.max(axis=0) - allp.min(axis=0)))
    pm, total, dists = patch_metrics(fit, pts, uvs, params, diag, interfaces=layout.interfaces,
                                     distances=distances)
    seams = seam_defects(fit.multipatch, layout.interfaces, samples=samples)
    seconds["measure"] = time.perf_counter() - t
    _tick(bar)
    seconds["total"] = time.perf_counter() - t0
    info = dict(pinfo)
    info["seconds"] = seconds
    info["reweighted"] = reweighted
    return PatchesResult(layout=layout, params=params, fit=fit, patch_metrics=pm, total_metrics=total,
                         seams=seams, distances=dists, info=info)


def squeeze_share(q, factor: float = 0.1, flat: float = 1e-3) -> float:
    """Share of a patch's 3-D area that its map puts under ``factor`` of its fair share of the square.

    A *concentrated* squeeze (a protrusion mapped into a sliver) that the map's mean area
    distortion hides; faces mapped to (almost) no area (ratio below ``flat``: a corner triangle
    with its three vertices on the square's sides) are left out, they are the corners' shape.
    The same measure as :func:`nurbsfit.segment._squeeze_share` (the segmentation's split rule).

    Parameters
    ----------
    q : Parametrization (``mesh``, ``uv``)
    factor, flat : floats, see above

    Returns
    -------
    float in [0, 1]
    """
    from ..param.quality import squeezed_area_share

    return squeezed_area_share(q.mesh.vertices, q.mesh.faces, q.uv, factor, flat)


def union_distances(multipatch, pts, uvs, *, interfaces=None, samples: int = 48):
    """Distance of every patch's points to the poly-NURBS: its own patch and the patches across its seams.

    Per point the smallest of: the closest point on its own patch by Newton from its parameters
    (:func:`nurbsfit.fit.distance.closest_points`), and the closest point on the patch (its own or
    one that shares a seam with it) holding the nearest of ``samples x samples`` samples per
    patch, by Newton from that sample.  Why: the own patch alone over-reports at the seams.  A
    seam point's parameter across the seam is 0 or 1 (the two sides share its chord-length
    parameter), and where the fitted seam curve runs a little beside the mesh's seam (the
    segmentation's seam is a mesh path, the fitted one a smooth curve) the point's foot point
    lies inside its own patch or on the neighbour's side.  The Newton from the seam parameter is
    clamped to the domain and stops at the side: measured on tooth_molar_t8, its worst seam
    vertices were 2.1 % of the diagonal from their own patch's seam curve and 0.04-0.5 % from the
    surface.  Only the patches across the seams are searched, not all: a thin part's other side
    (a flipper, a thin wall) does not stand in for a badly fitted side.  The same definition as
    the solid faces' deviation (:mod:`nurbsfit.solid.faces`, the distance to the union of the faces).

    Parameters
    ----------
    multipatch : MultiPatch of surfaces
    pts, uvs : lists of (N_i, 3) points and (N_i, 2) parameters per patch
    interfaces : the layout's interfaces (``patches`` pairs); default ``multipatch.interfaces``
    samples : int, samples per direction and patch for the start points

    Returns
    -------
    (list of (N_i,) union distances, list of (N_i,) own-patch distances)
    """
    from scipy.spatial import cKDTree

    from .distance import closest_points

    surfs = multipatch.patches
    n_p = len(surfs)
    itfs = multipatch.interfaces if interfaces is None else interfaces
    nbrs = [{i} for i in range(n_p)]
    for itf in itfs:
        a, b = (int(v) for v in itf["patches"])
        nbrs[a].add(b)
        nbrs[b].add(a)
    t = np.linspace(0.0, 1.0, int(samples))
    U, V = np.meshgrid(t, t, indexing="ij")
    grid = np.column_stack([U.ravel(), V.ravel()])
    trees, reach = [], []
    for s in surfs:
        X = np.asarray(s.evaluate(grid), float).reshape(len(t), len(t), 3)
        trees.append(cKDTree(X.reshape(-1, 3)))
        # the longest sample spacing: a point nearer to the patch than ``best`` has a sample within best + reach
        reach.append(float(max(np.linalg.norm(np.diff(X, axis=0), axis=2).max(),
                               np.linalg.norm(np.diff(X, axis=1), axis=2).max())))
    union, own = [], []
    for i, (P, uv) in enumerate(zip(pts, uvs)):
        P = np.asarray(P, float)
        d_own, _ = closest_points(surfs[i], P, np.asarray(uv, float))
        own.append(d_own)
        best = d_own.copy()
        for j in sorted(nbrs[i]):
            if not len(P):
                break
            # only the points within best + reach of a sample can take patch j (``sel`` below): the query's
            # upper bound prunes the rest early (the same result; most points lie far from a neighbour's
            # samples, and the full query of a dense mesh's points cost 1.9 s of a 145k-point measure)
            bound = float(best.max()) + reach[j]
            dn, k = trees[j].query(P, distance_upper_bound=bound * (1.0 + 1e-12) + 1e-300)
            # a sample within reach of the best so far: Newton on patch j from it (a seam's samples lie on
            # both patches, so every candidate patch is tried from its own nearest sample)
            sel = np.flatnonzero(dn < best + reach[j])      # dn = inf beyond the bound: never selected
            if sel.size:
                dj, _ = closest_points(surfs[j], P[sel], grid[k[sel]])
                best[sel] = np.minimum(best[sel], np.minimum(dj, dn[sel]))
        union.append(best)
    return union, own


def patch_metrics(fit, pts, uvs, params, diag, *, interfaces=None, distances: str = "own"):
    """Per-patch and total point-to-surface figures of a multipatch fit.

    ``distances="own"`` (default): each point's distance to its own patch, Newton from its
    parameters.  ``"union"`` (the closed-surface pipeline): the distance to the poly-NURBS
    (:func:`union_distances`: the own patch and the patches across its seams), with
    ``max_distance_own_patch`` (per patch and in the totals) keeping the own-patch figure (an
    upper bound, larger at the seams).

    Parameters
    ----------
    fit : MultiPatchFit (``multipatch``, ``lambdas``)
    pts, uvs : lists of (N_i, 3) points and their (N_i, 2) parameters per patch
    params : per-patch parametrizations (their ``flipped`` counts are reported)
    diag : float, the bounding-box diagonal the relative figures divide by
    interfaces : the layout's interfaces (default ``fit.multipatch.interfaces``)
    distances : "own" or "union"

    Returns
    -------
    (list of dict per patch, dict of the totals, list of (N_i,) distance arrays)
    """
    from .distance import distance_metrics, point_distances

    if distances == "union":
        union, own = union_distances(fit.multipatch, pts, uvs, interfaces=interfaces)
    elif distances == "own":
        own = [point_distances(s, pts[i], uvs[i]) for i, s in enumerate(fit.multipatch.patches)]
        union = own
    else:
        raise InputError(f"distances must be 'own' or 'union', got {distances!r}", parameter="distances")
    pm = []
    for i, s in enumerate(fit.multipatch.patches):
        m = distance_metrics(s, pts[i], uvs[i], bbox_diagonal=diag, distances=own[i])
        d = union[i]
        m["max_distance_own_patch"] = m["max_distance"]
        m["max_distance_own_patch_rel"] = m["max_distance_rel"]
        if len(d):
            m["rms_distance"] = float(np.sqrt(np.mean(d * d)))
            m["max_distance"] = float(d.max())
            m["rms_distance_rel"] = m["rms_distance"] / diag
            m["max_distance_rel"] = m["max_distance"] / diag
        m["n_points"] = len(pts[i])
        m["flipped_triangles"] = int(params[i].flipped)
        m["lambda"] = float(fit.lambdas[i])
        pm.append(m)
    d = np.concatenate(union)
    do = np.concatenate(own)
    total = {"n_points": int(len(d)), "rms_distance": float(np.sqrt(np.mean(d * d))),
             "max_distance": float(d.max()), "bbox_diagonal": diag,
             "max_distance_own_patch": float(do.max()), "rms_distance_own_patch": float(np.sqrt(np.mean(do * do)))}
    total["rms_distance_rel"] = total["rms_distance"] / diag
    total["max_distance_rel"] = total["max_distance"] / diag
    total["max_distance_own_patch_rel"] = total["max_distance_own_patch"] / diag
    total["rms_distance_own_patch_rel"] = total["rms_distance_own_patch"] / diag
    return pm, total, union


def _tick(bar):
    if bar is not None:
        bar.update(1)
