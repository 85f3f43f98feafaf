"""Six-face deformed boxes (boundary surfaces of topological cubes) for solids.

:func:`deformed_box` maps the unit cube by an analytic deformation ``F`` and returns
the six boundary surfaces as B-spline surfaces (control points = ``F`` at the
Greville abscissae of the faces' knot vectors, a quasi-interpolant), so the faces
are compatible and share their edges exactly.  The kinds, by rising difficulty
for the initialisations of paper 2 (§3.2.1):

``"plain"``  a 2 x 1 x 1.5 box (affine: every initialisation is exact);
``"bulge"``  every face bulges outwards (convex: every initialisation is valid);
``"dent"``   a deep, slanted pit pressed into the top face (``amount`` = depth as a
             fraction of the height, default 0.5); the top face's parametrisation
             follows the steep walls (radial arc length), as a fitted surface would,
             and the slant makes one wall overhang;
``"twist"``  a column with a rounded cross-section twisted by 90 degrees whose top face
             turns further inside its rim (a swirl of ``amount`` degrees at the centre,
             default 225): opposite faces then disagree strongly in parametrisation;
``"neck"``   a column with a four-lobed (non-convex) cross-section pinched to ``amount``
             (default 0.2) of its width in a short neck that also turns the section by
             90 degrees; the side faces are parametrised by arc length along the profile.

With the default resolution (10 x 10 x 10 control points, degree 2) the Coons volume
folds for dent, twist and neck, and so does the elasticity initialisation, with a
rising number of invalid Bézier elements (10, 12, 32 of 512); every default case can
be made valid.  Larger ``amount`` makes them harder (and eventually impossible).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError

__all__ = ["BOX_KINDS", "deformed_box", "box_map"]

BOX_KINDS = ("plain", "bulge", "dent", "twist", "neck")
_DEFAULT_AMOUNT = {"plain": 0.0, "bulge": 0.25, "twist": 225.0, "dent": 0.5, "neck": 0.2}
# shape constants of the generated boxes
DENT_RADIUS = 0.35
DENT_SLANT = 0.6
NECK_TURN = 90.0
NECK_LOBES = 0.45
_SIDE_AXES = {"u0": (1, 2), "u1": (1, 2), "v0": (0, 2), "v1": (0, 2), "w0": (0, 1), "w1": (0, 1)}


def _disk(u, v, k=1.0):
    """Square [0,1]^2 -> disk of radius 1 (elliptical grid map), blended with the square by k."""
    x, y = 2.0 * u - 1.0, 2.0 * v - 1.0
    dx = x * np.sqrt(1.0 - 0.5 * y * y)
    dy = y * np.sqrt(1.0 - 0.5 * x * x)
    return (1 - k) * x + k * dx, (1 - k) * y + k * dy


def _arc_reparam(profile, n=4001):
    """Arc-length reparametrisation s -> x of the graph curve (x, profile(x)), x in [0, 1]."""
    x = np.linspace(0.0, 1.0, n)
    z = profile(x)
    ds = np.hypot(np.diff(x), np.diff(z))
    s = np.concatenate([[0.0], np.cumsum(ds)])
    s /= s[-1]
    return lambda q: np.interp(q, s, x)


def _smoothstep(t):
    t = np.clip(t, 0.0, 1.0)
    return t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)


def box_map(kind: str = "bulge", *, amount: float | None = None, face: str | None = None):
    """The deformation ``F(u, v, w) -> (x, y, z)`` of :func:`deformed_box`.

    Parameters
    ----------
    kind : one of :data:`BOX_KINDS`
    amount : the kind's strength (see the module docstring); default per kind
    face : for ``"dent"`` and ``"neck"`` the map differs on the faces whose
        parametrisation follows the surface (``"w1"`` for the dent, the u/v sides for
        the neck); pass the side name to get that face's map

    Returns
    -------
    callable taking (N, 3) parameters and returning (N, 3) points
    """
    if kind not in BOX_KINDS:
        raise InputError(f"unknown box kind {kind!r}; choose one of {', '.join(BOX_KINDS)}")
    a = _DEFAULT_AMOUNT[kind] if amount is None else float(amount)

    if kind == "plain":
        return lambda X: X * np.array([2.0, 1.0, 1.5])

    if kind == "bulge":
        def F(X):
            u, v, w = X.T
            b = [16 * v * (1 - v) * w * (1 - w), 16 * u * (1 - u) * w * (1 - w), 16 * u * (1 - u) * v * (1 - v)]
            Y = X - 0.5
            out = np.stack([Y[:, i] * (1.0 + a * b[i]) for i in range(3)], axis=1)
            return out * np.array([2.0, 1.5, 1.0]) + 0.5
        return F

    if kind == "dent":
        if not 0.0 <= a < 1.0:
            raise InputError(f"dent amount (depth / height) must lie in [0, 1), got {a}")
        R, H, slant = DENT_RADIUS, 1.0, DENT_SLANT  # pit radius (unit square of the top face), height, slant of the pit

        def pit(r):
            return 1.0 - _smoothstep((r - 0.3 * R) / (0.7 * R))  # 1 at the bottom, 0 outside R

        # radial arc-length reparametrisation of the pit profile on [0, R]
        rr = np.linspace(0.0, 1.0, 4001) * R
        zz = -a * H * pit(rr)
        sl = np.concatenate([[0.0], np.cumsum(np.hypot(2.0 * np.diff(rr), np.diff(zz)))])
        sl *= R / sl[-1]

        def F(X):
            u, v, w = X.T
            x, y, z = 2.0 * u, 2.0 * v, H * w
            if face == "w1":
                dx, dy = u - 0.5, v - 0.5
                rho = np.hypot(dx, dy)
                r = np.where(rho < R, np.interp(rho, sl, rr), rho)
                f = np.where(rho > 0, r / np.maximum(rho, 1e-300), 1.0)
                depth = a * H * pit(r)
                x = 2.0 * (0.5 + f * dx) + slant * depth
                y = 2.0 * (0.5 + f * dy)
                z = H - depth
            return np.stack([x, y, z], axis=1)
        return F

    if kind == "twist":
        def F(X):
            u, v, w = X.T
            x, y = _disk(u, v, 0.5)
            th = np.deg2rad(90.0) * w
            if face == "w1":  # the top's interior turns further than its rim (a swirl)
                r = np.hypot(u - 0.5, v - 0.5)
                th = th + np.deg2rad(a - 90.0) * (1.0 - _smoothstep(r / 0.5))
            c, s = np.cos(th), np.sin(th)
            return np.stack([0.6 * (c * x - s * y), 0.6 * (s * x + c * y), 2.0 * w], axis=1)
        return F

    # neck
    if not 0.0 < a <= 1.0:
        raise InputError(f"neck amount (narrowest width / full width) must lie in (0, 1], got {a}")

    def radius(t):
        return 1.0 - (1.0 - a) * np.exp(-((t - 0.5) / 0.1) ** 2)

    L = 2.5
    reparam = _arc_reparam(lambda t: 0.5 * radius(t) / L)

    def F(X):
        u, v, w = X.T
        x, y = _disk(u, v, 0.7)
        th0 = np.arctan2(y, x)
        lobe = 1.0 - NECK_LOBES * np.cos(4.0 * th0)  # a four-lobed (non-convex) cross-section
        x, y = x * lobe, y * lobe
        t = reparam(w) if face in ("u0", "u1", "v0", "v1") else w
        s = radius(t)
        th = np.deg2rad(NECK_TURN) * _smoothstep((t - 0.3) / 0.4)  # the neck turns the cross-section
        c, sn = np.cos(th), np.sin(th)
        x, y = c * x - sn * y, sn * x + c * y
        return np.stack([0.5 * s * x, 0.5 * s * y, L * t], axis=1)
    return F


def deformed_box(kind: str = "bulge", *, n_control=10, degree=2, amount: float | None = None):
    """Six B-spline faces of a deformed box (see the module docstring for the kinds).

    Parameters
    ----------
    kind : "plain" | "bulge" | "twist" | "dent" | "neck"
    n_control : int or (nu, nv, nw), control points per direction of the volume
        (the faces' control nets are the corresponding slices); at least degree + 1
    degree : int or (p, q, r)
    amount : strength of the deformation (default per kind)

    Returns
    -------
    MultiPatch of six Surface, in side order ``u0, u1, v0, v1, w0, w1``
    (``u0``/``u1`` parametrised by (v, w), ``v0``/``v1`` by (u, w), ``w0``/``w1`` by (u, v)).
    """
    from ..spline import SIDES, MultiPatch, Surface, greville, uniform_knots

    n = (int(n_control),) * 3 if np.ndim(n_control) == 0 else tuple(int(x) for x in n_control)
    p = (int(degree),) * 3 if np.ndim(degree) == 0 else tuple(int(x) for x in degree)
    if len(n) != 3 or len(p) != 3:
        raise InputError(f"n_control and degree need one value or three, got {n_control!r}, {degree!r}")
    for d in range(3):
        if p[d] < 1 or n[d] < p[d] + 1:
            raise InputError(f"direction {'uvw'[d]}: need degree >= 1 and n_control >= degree + 1, "
                             f"got degree {p[d]}, n_control {n[d]}")
    knots = [uniform_knots(p[d], n[d] - p[d] - 1) for d in range(3)]
    g = [greville(knots[d], p[d]) for d in range(3)]
    patches = []
    for side in SIDES:
        d = "uvw".index(side[0])
        a1, a2 = _SIDE_AXES[side]
        F = box_map(kind, amount=amount, face=side)
        S, T = np.meshgrid(g[a1], g[a2], indexing="ij")
        X = np.empty(S.shape + (3,))
        X[..., d] = 0.0 if side[1] == "0" else 1.0
        X[..., a1] = S
        X[..., a2] = T
        cp = F(X.reshape(-1, 3)).reshape(S.shape + (3,))
        patches.append(Surface((knots[a1], knots[a2]), (p[a1], p[a2]), cp))
    return MultiPatch(tuple(patches))
