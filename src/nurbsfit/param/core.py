"""``parametrize``: map a disk-like triangle mesh onto the unit square (paper 1, §2.2)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from . import _meshops
from .boundary import resolve_corners, square_boundary_map, boundary_sides
from .collapse import split_collapsed_triangles
from .quality import MapQuality, map_quality
from .weights import METHODS, ring_weights

__all__ = ["Parametrization", "parametrize", "solve_interior", "DIRECT_MAX"]


@dataclass(frozen=True, eq=False)
class Parametrization:
    """Points (a mesh's vertices, or a point cloud) with a (u, v) each in [0, 1]².

    Attributes
    ----------
    mesh : TriMesh or None
        The mesh the uv belong to: the input mesh, or a copy with extra vertices
        where collapsing boundary triangles were split (``n_split > 0``; new
        vertices are appended, so the input's vertex ids stay valid).  None for a
        point cloud (:meth:`from_points`).
    uv : (n, 2) float64, read-only
    boundary : (b,) int64, read-only
        Boundary loop, counter-clockwise w.r.t. the surface normal, starting at
        ``corners[0]``.
    corners : (4,) int64, read-only
        Vertex ids mapped to (0, 0), (1, 0), (1, 1), (0, 1).
    method : str
    quality : MapQuality
        Flips and distortion (``nurbsfit.param.quality``).
    n_collapsed : int
        Triangles of the input with all three vertices on one side of the square.
    n_split : int
        Edges split to repair them.
    info : dict
        Extra numbers: ``fallback_vertices`` (shape-preserving rows replaced by
        mean-value weights), ``clamped_weights`` (harmonic), ``solver`` (``"direct"``
        or ``"amg"``, see :func:`solve_interior`), ``seconds`` (dict with ``check``,
        ``weights``, ``factorisation``, ``solves``, ``quality``).
    points : (n, 3) float64, read-only
        The points the uv belong to (default: ``mesh.vertices``).
    """

    mesh: object
    uv: np.ndarray
    boundary: np.ndarray
    corners: np.ndarray
    method: str
    quality: MapQuality
    n_collapsed: int = 0
    n_split: int = 0
    info: dict = field(default_factory=dict)
    points: np.ndarray | None = None

    def __post_init__(self):
        if self.points is None:
            if self.mesh is None:
                raise InputError("a Parametrization needs a mesh or points", parameter="points")
            object.__setattr__(self, "points", self.mesh.vertices)
        for name in ("uv", "boundary", "corners", "points"):
            a = getattr(self, name)
            a = np.array(a, dtype=np.int64 if name in ("boundary", "corners") else np.float64)
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        n = len(self.points) if self.mesh is None else self.mesh.n_vertices
        if self.points.shape != (n, 3):
            raise InputError(f"points must have shape ({n}, 3) (the mesh's vertices), got {self.points.shape}",
                             parameter="points")
        if self.uv.shape != (n, 2):
            raise InputError(f"uv must have shape ({n}, 2), got {self.uv.shape}")
        if self.corners.shape != (4,):
            raise InputError(f"corners must have shape (4,), got {self.corners.shape}")

    @property
    def flipped(self) -> int:
        """Number of flipped or degenerate uv triangles (0 for a point cloud)."""
        return 0 if self.quality is None else self.quality.flipped

    @classmethod
    def from_points(cls, points, uv, *, method="given") -> "Parametrization":
        """A point cloud with known parameters: points (n, 3), uv (n, 2); no mesh, boundary or corners."""
        return cls(mesh=None, uv=uv, boundary=np.zeros(0, np.int64), corners=np.full(4, -1), method=method,
                   quality=None, points=points)


#: interior vertices up to which Eq. 11 is solved directly (SuperLU); larger systems use
#: algebraic multigrid (see :func:`solve_interior`)
DIRECT_MAX = 20_000

#: relative residual ||b - A x||_2 / ||b||_2 the iterative solve must reach
_AMG_TOL = 1e-14

SOLVERS = ("auto", "direct", "amg")


def _assemble(n_vertices, interior, rows, cols, vals, boundary, uv_boundary):
    """``A = I - Lambda_II`` (CSR) and ``b = Lambda_IB u_B`` (n_I, 2) of Eq. 11."""
    from scipy.sparse import coo_array, csr_array, identity

    n_i = len(interior)
    uv = np.zeros((n_vertices, 2))
    uv[boundary] = uv_boundary
    index = np.full(n_vertices, -1, np.int64)
    index[interior] = np.arange(n_i)
    ri = index[rows]
    ci = index[cols]
    inner = ci >= 0
    a = coo_array((-vals[inner], (ri[inner], ci[inner])), shape=(n_i, n_i))
    a = csr_array(identity(n_i, format="csr") + a)
    outer = ~inner
    rhs = np.zeros((n_i, 2))
    for k in range(2):
        rhs[:, k] = np.bincount(ri[outer], weights=vals[outer] * uv[cols[outer], k], minlength=n_i)
    return a, rhs, uv


def _solve_direct(a, rhs):
    """One SuperLU factorisation (COLAMD column ordering), both right-hand sides at once."""
    from scipy.sparse import csc_array
    from scipy.sparse.linalg import splu

    # COLAMD: MMD on A^T + A (with SymmetricMode) gave less fill on small meshes but its
    # ordering time explodes on some meshes of 10^4 - 10^5 vertices (minutes)
    t0 = time.perf_counter()
    lu = splu(csc_array(a), permc_spec="COLAMD")
    t1 = time.perf_counter()
    return lu.solve(rhs), t1 - t0, time.perf_counter() - t1


def _solve_amg(a, rhs):
    """Classical (Ruge-Stueben) AMG as preconditioner of BiCGStab, one hierarchy for u and v.

    Returns ``(x, setup_seconds, solve_seconds)``; ``x`` is ``None`` when a column did
    not reach the tolerance (the caller then solves directly).
    """
    import pyamg

    t0 = time.perf_counter()
    # I - Lambda_II is an M-matrix (unit diagonal, non-positive off-diagonals, weakly
    # diagonally dominant rows): the case classical AMG is built for.  It is not
    # symmetric, so the hierarchy accelerates BiCGStab (GMRES if BiCGStab stalls).
    ml = pyamg.ruge_stuben_solver(a, max_coarse=500)
    t1 = time.perf_counter()
    x = np.empty_like(rhs)
    for k in range(rhs.shape[1]):
        b = rhs[:, k]
        nb = float(np.linalg.norm(b))
        if nb == 0.0:
            x[:, k] = 0.0
            continue
        for accel in ("bicgstab", "gmres"):
            xk = ml.solve(b, x0=b.copy(), tol=_AMG_TOL, accel=accel, maxiter=300)
            rel = float(np.linalg.norm(b - a @ xk)) / nb
            if np.isfinite(rel) and rel <= 100 * _AMG_TOL:
                break
        else:
            return None, t1 - t0, time.perf_counter() - t1
        x[:, k] = xk
    return x, t1 - t0, time.perf_counter() - t1


def solve_interior(n_vertices, interior, rows, cols, vals, boundary, uv_boundary, *, timings=None,
                   solver: str = "auto"):
    """Solve Eq. 11, ``(I - Lambda_II) u_I = Lambda_IB u_B``, for both coordinates.

    Up to :data:`DIRECT_MAX` interior vertices: one sparse LU factorisation (SuperLU,
    COLAMD ordering) and one solve with the two right-hand sides.  Larger systems: one
    classical algebraic-multigrid hierarchy (Ruge-Stueben, ``pyamg``) preconditioning
    BiCGStab for u and for v, to a relative residual of 1e-14 (the uv then agree with
    the direct solve to about 1e-11).  Time and memory grow about linearly with the
    mesh, the factorisation's fill faster (1M triangles: about 11 s against 30 s for
    COLAMD-ordered SuperLU, minutes for the minimum-degree ordering used before).
    Should the iteration fail to converge, the direct solve is used.

    Parameters
    ----------
    n_vertices : int
    interior : (n_I,) int64 interior vertex ids
    rows, cols, vals : (nnz,) weights lambda_{rows, cols} (rows are interior ids)
    boundary : (b,) int64 ;  uv_boundary : (b, 2) float64
    timings : dict or None
        Filled with ``factorisation`` (LU factorisation or AMG set-up) and ``solves``
        seconds and ``solver`` (``"direct"`` or ``"amg"``, what was used).
    solver : {"auto", "direct", "amg"}, keyword-only
        ``"auto"`` picks by size as above.

    Returns
    -------
    (n_vertices, 2) float64 uv of all vertices
    """
    if solver not in SOLVERS:
        raise InputError(f"solver must be one of {', '.join(SOLVERS)}, got {solver!r}", parameter="solver")
    n_i = len(interior)
    if n_i == 0:
        uv = np.zeros((n_vertices, 2))
        uv[boundary] = uv_boundary
        return uv
    t0 = time.perf_counter()
    a, rhs, uv = _assemble(n_vertices, interior, rows, cols, vals, boundary, uv_boundary)
    t_asm = time.perf_counter() - t0
    use = solver if solver != "auto" else ("direct" if n_i <= DIRECT_MAX else "amg")
    sol = None
    if use == "amg":
        sol, t_f, t_s = _solve_amg(a, rhs)
    if sol is None:
        use = "direct"
        sol, t_f, t_s = _solve_direct(a, rhs)
    uv[interior] = np.clip(sol, 0.0, 1.0)   # convex combinations: only rounding can leave [0, 1]
    if timings is not None:
        timings["factorisation"] = t_asm + t_f
        timings["solves"] = t_s
        timings["solver"] = use
    return uv


def _require_disk(mesh) -> None:
    """The mesh engineer's disk check (uniform messages across nurbsfit); ``analyse`` re-checks."""
    from ..mesh import require_disk

    require_disk(mesh, what="the map onto the unit square")


def parametrize(mesh, *, method: str = "shape-preserving", corners=None, fix_collapsed: bool = True,
                name: str | None = None) -> Parametrization:
    """Map a triangulated disk onto the unit square (paper 1, §2.2, Eq. 9-17).

    1. Check the mesh is one manifold, oriented disk (one component, one boundary
       loop, genus 0); otherwise raise :class:`~nurbsfit.errors.MeshTopologyError`
       with the numbers found.
    2. Order the boundary counter-clockwise w.r.t. the surface normal, choose the
       four corners (``corners``, see below) and map the boundary onto the square's
       edges by chord length (Eq. 9): corner 0 -> (0,0), 1 -> (1,0), 2 -> (1,1),
       3 -> (0,1).
    3. Split the interior edge of every triangle whose three vertices lie on one
       side of the square (it would collapse to zero area); counted in
       ``n_collapsed`` / ``n_split``.
    4. Weights of each interior vertex as a convex combination of its neighbours
       (Eq. 10; ``method``, see :mod:`nurbsfit.param.weights`).
    5. Solve the two sparse systems of Eq. 11 (one LU factorisation, or algebraic
       multigrid for large meshes: :func:`solve_interior`).
    6. Measure flips and distortion (:mod:`nurbsfit.param.quality`).

    With convex-combination weights and a convex boundary the map is one-to-one
    (Tutte, Floater), so ``quality.flipped == 0`` and all uv lie in [0, 1]².  The
    shape-preserving map of a planar mesh whose boundary is mapped affinely
    reproduces the affine map exactly (linear precision).

    Parameters
    ----------
    mesh : TriMesh
        Welded, consistently oriented triangle mesh of a disk.
    method : {"shape-preserving", "mean-value", "uniform", "harmonic"}, keyword-only
    corners : None, 4 ints or (4, 3) floats, keyword-only
        ``None`` chooses them automatically (:func:`~nurbsfit.param.choose_corners`:
        the sharpest boundary turns that split the boundary into four arcs of similar
        length).  Four boundary vertex ids in counter-clockwise order, or four 3-D
        points (each replaced by the nearest boundary vertex).
    fix_collapsed : bool, keyword-only
        Split collapsing boundary triangles (default) or leave them (they are then
        reported as flipped).
    name : str, optional
        Name for messages (default ``mesh.name``).

    Returns
    -------
    Parametrization
    """
    from ..mesh import TriMesh

    if method not in METHODS:
        raise InputError(f"unknown parametrization method {method!r}; expected one of {', '.join(METHODS)}")
    if not isinstance(mesh, TriMesh):
        raise InputError(f"parametrize expects a nurbsfit.mesh.TriMesh, got {type(mesh).__name__}; "
                         "read files with nurbsfit.mesh.read_mesh")
    from ..mesh import denormalise, normalise

    name = name or mesh.name
    seconds = {}
    t0 = time.perf_counter()
    # the map is invariant under similarities: compute on coordinates in [-1, 1]^3 so that
    # meshes at 1e-300 or 1e300, or far from the origin, map like the same mesh at unit size
    xn, centre, scale = normalise(mesh.vertices, name=name)
    nmesh = TriMesh._unchecked(xn, mesh.faces, mesh.name)
    try:
        info = _meshops.analyse(nmesh)
    except InputError:
        # the mesh package's full report gives the uniform message; it costs as much as
        # analyse itself, so it runs only for meshes analyse refuses
        _require_disk(mesh)
        raise
    if corners is not None:
        cc = np.asarray(corners)
        if cc.shape == (4, 3) and np.issubdtype(cc.dtype, np.floating) and np.all(np.isfinite(cc)):
            corners = (cc - centre) / scale
    c = resolve_corners(nmesh, info.boundary, corners)
    bnd, side = boundary_sides(info.boundary, c)
    t1 = time.perf_counter()
    n_collapsed = n_split = 0
    work = mesh
    if fix_collapsed:
        x2, f2, n_collapsed, n_split = split_collapsed_triangles(
            xn, mesh.faces, bnd, side, c, name=name)
        if n_split:
            n0 = mesh.n_vertices
            xu = np.concatenate([mesh.vertices, denormalise(x2[n0:], centre, scale)])
            work = TriMesh(xu, f2, name=mesh.name)
            nmesh = TriMesh._unchecked(x2, work.faces, mesh.name)
            info = _meshops.analyse(nmesh)
    t2 = time.perf_counter()
    seconds["check"] = (t1 - t0) + (t2 - t1)
    bnd, uv_b = square_boundary_map(nmesh.vertices, bnd, c)
    rows, cols, vals, winfo = ring_weights(nmesh.vertices, info.rings, method=method)
    t3 = time.perf_counter()
    seconds["weights"] = t3 - t2
    uv = solve_interior(work.n_vertices, info.interior, rows, cols, vals, bnd, uv_b, timings=seconds)
    t4 = time.perf_counter()
    # distortion is scale-invariant: user units (as read_parametrization recomputes it)
    # unless squares of the coordinates would over- or underflow
    qx = work.vertices if 1e-100 < scale < 1e100 else nmesh.vertices
    q = map_quality(qx, work.faces, uv)
    seconds["quality"] = time.perf_counter() - t4
    extra = dict(winfo)
    extra["solver"] = seconds.pop("solver", "direct")
    extra["seconds"] = seconds
    return Parametrization(mesh=work, uv=uv, boundary=bnd, corners=c, method=method, quality=q,
                           n_collapsed=n_collapsed, n_split=n_split, info=extra)
