"""Example meshes and the analytic surfaces behind them.

Each generator samples an analytic surface ``S(u, v)``, ``(u, v)`` in ``[0, 1]^2``, on a
structured grid and triangulates it into a :class:`~nurbsfit.mesh.TriMesh` that is a
topological disk (one component, one boundary loop, genus 0) with faces oriented
counter-clockwise with respect to the surface normal ``S_u x S_v``.  The analytic
functions are public so that a fit can be compared with the exact surface; with
``return_params=True`` a generator also returns the ``(u, v)`` of every vertex.

Vertex ``i * n_v + j`` sits at grid node ``(u_i, v_j)``; every grid cell is split into
two triangles along alternating diagonals (a chequerboard, so no direction is
preferred).

============================  ====================================  =================
generator                     surface                               vertices (default)
============================  ====================================  =================
``carpet_sheet(n=12)``        wavy sheet over the unit square,      144
                              jittered grid (like paper 1's BK1,
                              N = 142 points)
``scan_sheet()``              a scanned car-body-like panel in mm   24,336
                              (cylindrical crown, a boss, a soft
                              groove), uneven jittered sampling,
                              scanner noise along the normal
``hemisphere_cap(n=12)``      spherical cap (default: hemisphere)   144
``saddle(n=12)``              hyperbolic paraboloid z = h(x²-y²)    144
``quarter_torus_strip(n=12)`` a quarter turn of the outer half of   288
                              a torus
============================  ====================================  =================

Exact spline versions, for oracles: :func:`saddle_bspline` (degree (2, 2), the same
parametrisation) and :func:`quarter_torus_nurbs` (rational, the same geometry).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..mesh._types import TriMesh

__all__ = [
    "carpet_sheet",
    "carpet_surface",
    "scan_sheet",
    "scan_surface",
    "hemisphere_cap",
    "hemisphere_surface",
    "saddle",
    "saddle_surface",
    "quarter_torus_strip",
    "quarter_torus_surface",
    "saddle_bspline",
    "quarter_torus_nurbs",
    "grid_triangles",
    "SURFACE_EXAMPLES",
]


# --------------------------------------------------------------------------- helpers

def _check_res(name: str, value, minimum: int = 2) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InputError(f"{name} must be an integer >= {minimum} (grid nodes per direction), got {value!r}")
    return int(value)


def _uv(uv) -> np.ndarray:
    a = np.asarray(uv, dtype=np.float64)
    if a.ndim == 1 and a.shape[0] == 2:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 2:
        raise InputError(f"uv must have shape (N, 2), got {a.shape}")
    return a


def grid_triangles(n_u: int, n_v: int) -> np.ndarray:
    """Triangles of an ``n_u x n_v`` node grid, chequerboard diagonals.

    Parameters
    ----------
    n_u, n_v : int
        Nodes per direction (>= 2); node ``(i, j)`` has index ``i * n_v + j``.

    Returns
    -------
    (2 (n_u - 1)(n_v - 1), 3) int64 array
        Counter-clockwise in the (u, v) plane.
    """
    n_u = _check_res("n_u", n_u)
    n_v = _check_res("n_v", n_v)
    i, j = np.meshgrid(np.arange(n_u - 1), np.arange(n_v - 1), indexing="ij")
    i, j = i.ravel(), j.ravel()
    a = i * n_v + j            # (i, j)
    b = (i + 1) * n_v + j      # (i+1, j)
    c = (i + 1) * n_v + j + 1  # (i+1, j+1)
    d = i * n_v + j + 1        # (i, j+1)
    even = (i + j) % 2 == 0
    # even cells: diagonal a-c; odd cells: diagonal b-d (both counter-clockwise in uv)
    t1 = np.where(even[:, None], np.stack([a, b, c], 1), np.stack([a, b, d], 1))
    t2 = np.where(even[:, None], np.stack([a, c, d], 1), np.stack([b, c, d], 1))
    return np.concatenate([t1, t2]).astype(np.int64)


def _grid_uv(n_u: int, n_v: int) -> np.ndarray:
    u, v = np.meshgrid(np.linspace(0.0, 1.0, n_u), np.linspace(0.0, 1.0, n_v), indexing="ij")
    return np.stack([u.ravel(), v.ravel()], axis=1)


def _finish(surface, uv, n_u, n_v, name, return_params, **kw):
    mesh = TriMesh(surface(uv, **kw), grid_triangles(n_u, n_v), name)
    if return_params:
        uv = np.ascontiguousarray(uv)
        uv.setflags(write=False)
        return mesh, uv
    return mesh


# --------------------------------------------------------------------------- carpet

def carpet_surface(uv, *, amplitude: float = 0.12) -> np.ndarray:
    """The wavy carpet sheet over the unit square.

    ``S(u, v) = (u, v, a (sin(3 pi u)(1 + v/2) / 1.5 + 0.4 cos(2 pi v) + 0.3 sin(pi (u + v))))``
    with ``a = amplitude``: folds along u that grow with v, a gentle wave along v.

    Parameters
    ----------
    uv : (N, 2) array
    amplitude : float

    Returns
    -------
    (N, 3) float64 array
    """
    uv = _uv(uv)
    u, v = uv[:, 0], uv[:, 1]
    z = amplitude * (np.sin(3 * np.pi * u) * (1 + 0.5 * v) / 1.5 + 0.4 * np.cos(2 * np.pi * v)
                     + 0.3 * np.sin(np.pi * (u + v)))
    return np.stack([u, v, z], axis=1)


def carpet_sheet(n: int = 12, seed: int = 0, *, jitter: float = 0.2, amplitude: float = 0.12,
                 return_params: bool = False):
    """A carpet-like wavy sheet, like the BK1 benchmark of paper 1 (§5, N = 142 points).

    An ``n x n`` grid over the unit square (144 vertices, 242 faces for ``n = 12``)
    whose interior nodes are moved at random by up to ``jitter`` times the grid
    spacing in u and v (boundary nodes stay, so the boundary is the unit square's),
    lifted onto :func:`carpet_surface`.

    Parameters
    ----------
    n : int
        Nodes per direction (>= 2).
    seed : int
        Seed of the jitter (``numpy.random.default_rng(seed)``).
    jitter : float, keyword-only
        In ``[0, 0.25)`` (then no triangle can flip): 0 gives the regular grid.
    amplitude : float, keyword-only
        Height of the waves (see :func:`carpet_surface`).
    return_params : bool, keyword-only
        Also return the (n*n, 2) parameters of the vertices.

    Returns
    -------
    TriMesh, or (TriMesh, (n*n, 2) array)
    """
    n = _check_res("n", n)
    if not (0.0 <= jitter < 0.25):
        raise InputError(f"jitter must be in [0, 0.25) (a fraction of the grid spacing; below 1/4 no "
                         f"triangle can flip), got {jitter!r}")
    uv = _grid_uv(n, n)
    rng = np.random.default_rng(seed)
    h = 1.0 / (n - 1)
    interior = (uv > 0).all(axis=1) & (uv < 1).all(axis=1)
    uv[interior] += rng.uniform(-jitter * h, jitter * h, size=(int(interior.sum()), 2))
    return _finish(carpet_surface, uv, n, n, f"carpet_sheet(n={n}, seed={seed})", return_params,
                   amplitude=amplitude)


# --------------------------------------------------------------------------- scan-like panel

def scan_surface(uv) -> np.ndarray:
    """The smooth panel behind :func:`scan_sheet`, in millimetres.

    A 120 x 80 mm sheet with a cylindrical crown (12 mm), a Gaussian boss (7 mm high,
    radius ~10 mm) and a soft groove (1.5 mm deep, ~3 mm wide) running across it:
    features that a fit must resolve with a few knot lines, not everywhere.

    Parameters
    ----------
    uv : (N, 2) array in [0, 1]²

    Returns
    -------
    (N, 3) float64 array
    """
    uv = _uv(uv)
    u, v = uv[:, 0], uv[:, 1]
    x = 120.0 * u
    y = 80.0 * v
    crown = 12.0 * np.sin(np.pi * u) * (1.0 - 0.3 * v)
    boss = 7.0 * np.exp(-((x - 42.0) ** 2 + (y - 50.0) ** 2) / (2 * 10.0 ** 2))
    d = (0.45 * x - y + 20.0) / np.hypot(0.45, 1.0)  # signed distance to the groove's centre line
    groove = -1.5 * np.exp(-(d / 3.0) ** 2)
    return np.stack([x, y, crown + boss + groove], axis=1)


def _normals(f, uv, h=1e-6):
    du = (f(uv + [h, 0.0]) - f(uv - [h, 0.0]))
    dv = (f(uv + [0.0, h]) - f(uv - [0.0, h]))
    n = np.cross(du, dv)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def scan_sheet(n_u: int = 156, n_v: int = 156, seed: int = 0, *, noise: float = 0.03,
               jitter: float = 0.2, return_params: bool = False):
    """A generated scan of :func:`scan_surface`: what a structured-light scanner gives.

    ``n_u x n_v`` samples (24,336 by default) on a grid that is denser towards one
    corner (a monotone warp of the parameter axes, like a scan taken at an angle),
    interior nodes jittered by up to ``jitter`` of the local spacing, then moved
    along the surface normal by Gaussian noise of standard deviation ``noise`` (mm;
    0.03 mm is 0.02 % of the 145 mm diagonal, a good structured-light scanner).

    Parameters
    ----------
    n_u, n_v : int
        Nodes per direction (>= 2).
    seed : int
        Seed of the jitter and the noise (``numpy.random.default_rng(seed)``).
    noise : float, keyword-only
        Standard deviation of the normal noise in mm (>= 0).
    jitter : float, keyword-only
        In ``[0, 0.25)``.
    return_params : bool, keyword-only
        Also return the (n_u*n_v, 2) parameters of the vertices (of the noise-free
        surface points).

    Returns
    -------
    TriMesh, or (TriMesh, (n_u*n_v, 2) array)
    """
    n_u = _check_res("n_u", n_u)
    n_v = _check_res("n_v", n_v)
    if not (0.0 <= jitter < 0.25):
        raise InputError(f"jitter must be in [0, 0.25) (a fraction of the grid spacing), got {jitter!r}")
    if not (np.isfinite(noise) and noise >= 0):
        raise InputError(f"noise must be a finite standard deviation >= 0 (mm), got {noise!r}")
    rng = np.random.default_rng(seed)
    # jitter on the regular grid (no flips below 1/4 of the spacing), then a monotone warp
    uv = _grid_uv(n_u, n_v)
    interior = (uv > 0).all(axis=1) & (uv < 1).all(axis=1)
    h = np.array([1.0 / (n_u - 1), 1.0 / (n_v - 1)])
    uv[interior] += rng.uniform(-jitter, jitter, size=(int(interior.sum()), 2)) * h
    uv = (uv + 0.6 * uv ** 2) / 1.6  # twice as dense at (0, 0) as at (1, 1)
    pts = scan_surface(uv)
    if noise > 0:
        pts = pts + rng.normal(0.0, noise, size=(pts.shape[0], 1)) * _normals(scan_surface, uv)
    mesh = TriMesh(pts, grid_triangles(n_u, n_v), f"scan_sheet(seed={seed}, noise={noise})")
    if return_params:
        uv = np.ascontiguousarray(uv)
        uv.setflags(write=False)
        return mesh, uv
    return mesh


# --------------------------------------------------------------------------- hemisphere

def hemisphere_surface(uv, *, radius: float = 1.0, polar_angle: float = np.pi / 2) -> np.ndarray:
    """A spherical cap around the +z axis, parametrised over the unit square.

    The square is mapped onto the unit disk by the elliptical grid mapping
    ``x = s sqrt(1 - t²/2)``, ``y = t sqrt(1 - s²/2)`` with ``s = 2u - 1``,
    ``t = 2v - 1``; the disk point at radius ``rho`` and angle ``phi`` goes to polar
    angle ``theta = rho * polar_angle`` on the sphere:
    ``S = radius (sin theta cos phi, sin theta sin phi, cos theta)``.  The square's
    boundary maps onto the cap's rim; the normal points outward.

    Parameters
    ----------
    uv : (N, 2) array
    radius : float
    polar_angle : float
        Half opening angle of the cap in radians, in ``(0, pi)``; ``pi/2`` is a hemisphere.

    Returns
    -------
    (N, 3) float64 array
    """
    uv = _uv(uv)
    if not (0 < polar_angle < np.pi):
        raise InputError(f"polar_angle must be in (0, pi) radians, got {polar_angle!r}")
    s = 2 * uv[:, 0] - 1
    t = 2 * uv[:, 1] - 1
    x = s * np.sqrt(np.maximum(1 - 0.5 * t * t, 0.0))
    y = t * np.sqrt(np.maximum(1 - 0.5 * s * s, 0.0))
    rho = np.minimum(np.hypot(x, y), 1.0)
    phi = np.arctan2(y, x)
    theta = rho * polar_angle
    st = np.sin(theta)
    return radius * np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=1)


def hemisphere_cap(n: int = 12, *, radius: float = 1.0, polar_angle: float = np.pi / 2,
                   return_params: bool = False):
    """A hemispherical (or smaller spherical) cap as an ``n x n`` grid mesh.

    Parameters
    ----------
    n : int
        Nodes per direction (>= 3).
    radius, polar_angle : float, keyword-only
        See :func:`hemisphere_surface`.
    return_params : bool, keyword-only
        Also return the (n*n, 2) vertex parameters.

    Returns
    -------
    TriMesh (n*n vertices, 2 (n-1)² faces), or (TriMesh, uv)
    """
    n = _check_res("n", n, 3)
    return _finish(hemisphere_surface, _grid_uv(n, n), n, n, f"hemisphere_cap(n={n})", return_params,
                   radius=radius, polar_angle=polar_angle)


# --------------------------------------------------------------------------- saddle

def saddle_surface(uv, *, size: float = 1.0, height: float = 0.5) -> np.ndarray:
    """The hyperbolic paraboloid ``z = height (x² - y²) / size²`` over ``[-size, size]²``.

    ``x = size (2u - 1)``, ``y = size (2v - 1)``; a polynomial of degree 2 in each of
    u and v, so a B-spline surface of degrees (2, 2) reproduces it exactly.

    Parameters
    ----------
    uv : (N, 2) array
    size, height : float

    Returns
    -------
    (N, 3) float64 array
    """
    uv = _uv(uv)
    x = size * (2 * uv[:, 0] - 1)
    y = size * (2 * uv[:, 1] - 1)
    return np.stack([x, y, height * (x * x - y * y) / (size * size)], axis=1)


def saddle(n: int = 12, *, size: float = 1.0, height: float = 0.5, return_params: bool = False):
    """A saddle (hyperbolic paraboloid) as an ``n x n`` grid mesh.

    Parameters
    ----------
    n : int
        Nodes per direction (>= 2).
    size, height : float, keyword-only
        See :func:`saddle_surface`.
    return_params : bool, keyword-only
        Also return the (n*n, 2) vertex parameters.

    Returns
    -------
    TriMesh (n*n vertices, 2 (n-1)² faces), or (TriMesh, uv)
    """
    n = _check_res("n", n)
    return _finish(saddle_surface, _grid_uv(n, n), n, n, f"saddle(n={n})", return_params,
                   size=size, height=height)


# --------------------------------------------------------------------------- torus strip

def quarter_torus_surface(uv, *, major_radius: float = 2.0, minor_radius: float = 0.5,
                          tube_angle: float = np.pi) -> np.ndarray:
    """A quarter turn of a torus strip.

    ``phi = u pi/2`` around the z axis and ``theta = (v - 1/2) tube_angle`` around the
    tube (default: its outer half):
    ``S = ((R + r cos theta) cos phi, (R + r cos theta) sin phi, r sin theta)``; the
    normal points away from the tube's centre circle.

    Parameters
    ----------
    uv : (N, 2) array
    major_radius, minor_radius : float
        ``R > r > 0``.
    tube_angle : float
        Angle around the tube covered by v, in ``(0, 2 pi)``.

    Returns
    -------
    (N, 3) float64 array
    """
    uv = _uv(uv)
    if not (0 < minor_radius < major_radius):
        raise InputError(f"need 0 < minor_radius < major_radius, got {minor_radius!r} and {major_radius!r}")
    if not (0 < tube_angle < 2 * np.pi):
        raise InputError(f"tube_angle must be in (0, 2 pi) radians, got {tube_angle!r}")
    phi = 0.5 * np.pi * uv[:, 0]
    theta = (uv[:, 1] - 0.5) * tube_angle
    ring = major_radius + minor_radius * np.cos(theta)
    return np.stack([ring * np.cos(phi), ring * np.sin(phi), minor_radius * np.sin(theta)], axis=1)


def quarter_torus_strip(n: int = 12, m: int | None = None, *, major_radius: float = 2.0,
                        minor_radius: float = 0.5, tube_angle: float = np.pi,
                        return_params: bool = False):
    """A strip on a quarter of a torus as an ``m x n`` grid mesh.

    Parameters
    ----------
    n : int
        Nodes across the strip (around the tube, v), >= 2.
    m : int, optional
        Nodes along the strip (around the z axis, u); default ``2 n``.
    major_radius, minor_radius, tube_angle : float, keyword-only
        See :func:`quarter_torus_surface`.
    return_params : bool, keyword-only
        Also return the (m*n, 2) vertex parameters.

    Returns
    -------
    TriMesh (m*n vertices, 2 (m-1)(n-1) faces), or (TriMesh, uv)
    """
    n = _check_res("n", n)
    m = 2 * n if m is None else _check_res("m", m)
    return _finish(quarter_torus_surface, _grid_uv(m, n), m, n, f"quarter_torus_strip(n={n}, m={m})",
                   return_params, major_radius=major_radius, minor_radius=minor_radius,
                   tube_angle=tube_angle)


# --------------------------------------------------------------------------- exact splines

def saddle_bspline(*, size: float = 1.0, height: float = 0.5):
    """The saddle of :func:`saddle_surface` as an exact B-spline (a degree (2, 2) Bézier patch).

    Same parametrisation: ``saddle_bspline().evaluate(uv) == saddle_surface(uv)``.
    Bernstein coefficients of ``2u - 1`` are ``(-1, 0, 1)`` and of ``(2u - 1)²`` are
    ``(1, -1, 1)`` (degree 2).

    Returns
    -------
    nurbsfit.spline.Surface
        3 x 3 control points.
    """
    from ..spline import Surface

    c = np.array([-1.0, 0.0, 1.0])
    q = np.array([1.0, -1.0, 1.0])
    cp = np.empty((3, 3, 3))
    cp[..., 0] = size * c[:, None]
    cp[..., 1] = size * c[None, :]
    cp[..., 2] = height * (q[:, None] - q[None, :])
    t = np.array([0.0, 0, 0, 1, 1, 1])
    return Surface(knots=(t, t.copy()), degrees=(2, 2), control_points=cp)


def quarter_torus_nurbs(*, major_radius: float = 2.0, minor_radius: float = 0.5):
    """The surface of :func:`quarter_torus_surface` (``tube_angle = pi``) as an exact NURBS.

    A surface of revolution (The NURBS Book, §8.5): the half circle of the tube
    (two 90° rational quadratic arcs, weights ``1, sqrt(2)/2, 1``) swept through a
    90° arc around the z axis.  The geometry is exact; the parametrisation is the
    rational one, not the angle-linear one of :func:`quarter_torus_surface`; by
    symmetry of each arc they agree at ``u in {0, 1/2, 1}``, ``v in {0, 1/4, 1/2, 3/4, 1}``.

    Returns
    -------
    nurbsfit.spline.Surface (rational)
        Degrees (2, 2), 3 x 5 control points, u around the z axis, v around the tube.
    """
    from ..spline import Surface

    if not (0 < minor_radius < major_radius):
        raise InputError(f"need 0 < minor_radius < major_radius, got {minor_radius!r} and {major_radius!r}")
    big, r = major_radius, minor_radius
    h = np.sqrt(0.5)
    # tube section in the xz half plane: (rho, z) and weights, from theta = -pi/2 to pi/2
    sec = np.array([[big, -r], [big + r, -r], [big + r, 0.0], [big + r, r], [big, r]])
    w_sec = np.array([1.0, h, 1.0, h, 1.0])
    # 90 degree arc around z of a point at radius rho: (rho, 0), (rho, rho), (0, rho)
    arc_xy = np.array([[1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    w_arc = np.array([1.0, h, 1.0])
    cp = np.empty((3, 5, 3))
    cp[..., 0] = arc_xy[:, None, 0] * sec[None, :, 0]
    cp[..., 1] = arc_xy[:, None, 1] * sec[None, :, 0]
    cp[..., 2] = sec[None, :, 1]
    w = w_arc[:, None] * w_sec[None, :]
    tu = np.array([0.0, 0, 0, 1, 1, 1])
    tv = np.array([0.0, 0, 0, 0.5, 0.5, 1, 1, 1])
    return Surface(knots=(tu, tv), degrees=(2, 2), control_points=cp, weights=w)


#: Name -> (mesh generator, analytic surface), for the demo and the CLI.
SURFACE_EXAMPLES = {
    "carpet": (carpet_sheet, carpet_surface),
    "hemisphere": (hemisphere_cap, hemisphere_surface),
    "saddle": (saddle, saddle_surface),
    "quarter-torus": (quarter_torus_strip, quarter_torus_surface),
}
