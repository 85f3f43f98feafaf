"""Tensor-product B-spline and NURBS curves, surfaces and volumes.

One class chain for every parametric dimension k = 1, 2, 3 (like splipy), with
evaluation as basis matrices contracted with control points:

* evaluation and partial derivatives of any order, rational ones by the quotient
  rule in homogeneous form (The NURBS Book, A4.4 generalised to k directions);
* knot insertion with multiplicity (A5.1, applied along one direction to the
  homogeneous control net), refinement, exact degree elevation;
* Bézier extraction (insert every interior knot up to multiplicity p).

Control points are stored Cartesian, weights separately (``docs/design.md``, "Data types"); the
homogeneous form ``(w P, w)`` exists only inside the kernels.  All objects are
immutable; every operation returns a new object.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from math import comb

import numpy as np

from ..errors import InputError
from .basis import basis_functions, tensor_design_matrix
from .knots import find_spans, greville, validate_knots

__all__ = [
    "BSplineCurve",
    "NurbsCurve",
    "BSplineSurface",
    "NurbsSurface",
    "BSplineVolume",
    "NurbsVolume",
    "insert_knot_1d",
]

_SIDES = ("u0", "u1", "v0", "v1", "w0", "w1")


def _readonly(a):
    a = np.array(a, dtype=np.float64)  # a copy: inputs are never shared or mutated
    a.setflags(write=False)
    return a


def insert_knot_1d(knots, degree: int, cpw: np.ndarray, value: float, times: int = 1):
    """Insert ``value`` ``times`` times into a curve (The NURBS Book, A5.1).

    Parameters
    ----------
    knots : (m,) float array
    degree : int
    cpw : (n, ...) float array
        Homogeneous control points along the first axis (any trailing shape).
    value : float, strictly inside the domain
    times : int

    Returns
    -------
    (new_knots (m + times,), new_cpw (n + times, ...))
    """
    U = np.asarray(knots, dtype=np.float64)
    p = int(degree)
    u = float(value)
    r = int(times)
    if r <= 0:
        return U.copy(), np.array(cpw)
    a, b = U[p], U[U.size - p - 1]
    if not (a < u < b):
        raise InputError(f"knot value {u} must lie strictly inside the domain ({a}, {b})")
    s = int(np.count_nonzero(U == u))
    if s + r > p:
        raise InputError(
            f"inserting knot {u} {r} time(s) would give multiplicity {s + r} > degree {p}; "
            f"insert at most {max(p - s, 0)} more time(s)")
    Pw = np.asarray(cpw, dtype=np.float64)
    n = Pw.shape[0] - 1
    k = int(find_spans(U, p, np.array([u]))[0])
    UQ = np.concatenate([U[: k + 1], np.full(r, u), U[k + 1:]])
    Qw = np.empty((n + 1 + r,) + Pw.shape[1:])
    Qw[: k - p + 1] = Pw[: k - p + 1]
    Qw[k - s + r: n + r + 1] = Pw[k - s: n + 1]
    Rw = Pw[k - p: k - s + 1].copy()
    L = k - p
    for j in range(1, r + 1):
        L = k - p + j
        for i in range(p - j - s + 1):
            alpha = (u - U[L + i]) / (U[i + k + 1] - U[L + i])
            Rw[i] = alpha * Rw[i + 1] + (1.0 - alpha) * Rw[i]
        Qw[L] = Rw[0]
        Qw[k + r - j - s] = Rw[p - j - s]
    for i in range(L + 1, k - s):
        Qw[i] = Rw[i - L]
    return UQ, Qw


def _elevated_knots(U, p, t):
    """Knot vector of the degree-(p+t) space containing the degree-p space of ``U``."""
    vals, counts = np.unique(U, return_counts=True)
    return np.repeat(vals, counts + t)


class _TensorSpline:
    """Shared implementation; subclasses fix the parametric dimension and rationality."""

    _k: int = 0
    _rational: bool = False
    _kind: str = ""

    # -- construction -------------------------------------------------------------
    def _check(self, knots, degrees, control_points, weights):
        k = self._k
        name = type(self).__name__
        if len(knots) != k or len(degrees) != k:
            raise InputError(f"{name} needs {k} knot vector(s) and {k} degree(s), got {len(knots)} and {len(degrees)}")
        cp = np.asarray(control_points, dtype=np.float64)
        if cp.ndim != k + 1:
            raise InputError(f"{name}: control_points must have {k + 1} dimensions (n_1, ..., n_{k}, d), got shape {cp.shape}")
        if not np.all(np.isfinite(cp)):
            i = tuple(int(j) for j in np.argwhere(~np.isfinite(cp))[0][:-1])
            raise InputError(f"{name}: control point {list(i)} is not finite")
        kv = []
        for d in range(k):
            p = degrees[d]
            if int(p) != p or p < 0:
                raise InputError(f"{name}: degree in direction {'uvw'[d]} must be a non-negative integer, got {p!r}")
            kv.append(validate_knots(knots[d], int(p), cp.shape[d], name=f"{name} knots in direction {'uvw'[d]}"))
        w = None
        if weights is not None:
            w = np.asarray(weights, dtype=np.float64)
            if w.shape != cp.shape[:-1]:
                raise InputError(f"{name}: weights must have shape {cp.shape[:-1]}, got {w.shape}")
            if not np.all(np.isfinite(w)) or np.any(w <= 0):
                i = [int(j) for j in np.argwhere(~(np.isfinite(w) & (w > 0)))[0]]
                raise InputError(f"{name}: weights must be finite and positive; weight {i} is {w[tuple(i)]}")
        return tuple(kv), tuple(int(p) for p in degrees), cp, w

    # -- basic properties ---------------------------------------------------------
    @property
    def _kv(self) -> tuple:
        return self.knots if self._k > 1 else (self.knots,)

    @property
    def _deg(self) -> tuple:
        return self.degrees if self._k > 1 else (self.degree,)

    @property
    def n_control(self) -> tuple:
        """Number of control points per direction."""
        return tuple(self.control_points.shape[:-1])

    @property
    def dimension(self) -> int:
        """Dimension of the space the control points live in (usually 3)."""
        return self.control_points.shape[-1]

    @property
    def domain(self) -> tuple:
        """Parameter domain per direction, ``((a_u, b_u), ...)``."""
        return tuple((float(t[p]), float(t[t.size - p - 1])) for t, p in zip(self._kv, self._deg))

    @property
    def is_rational(self) -> bool:
        return self._rational

    def _weights_or_ones(self) -> np.ndarray:
        w = getattr(self, "weights_", None)
        return np.ones(self.n_control) if w is None else w

    def greville(self) -> tuple:
        """Greville abscissae per direction (1-D arrays)."""
        return tuple(greville(t, p) for t, p in zip(self._kv, self._deg))

    def homogeneous(self) -> np.ndarray:
        """Control points in homogeneous form ``(w x, w y, w z, w)``, shape ``(*n_control, d + 1)``."""
        w = self._weights_or_ones()
        return np.concatenate([self.control_points * w[..., None], w[..., None]], axis=-1)

    def _from_homogeneous(self, knots, degrees, Hw):
        w = Hw[..., -1]
        cp = Hw[..., :-1] / w[..., None]
        return self._make(knots, degrees, cp, w if self._rational else None)

    # -- evaluation -----------------------------------------------------------------
    def _params(self, params) -> np.ndarray:
        x = np.asarray(params, dtype=np.float64)
        if self._k == 1:
            x = x.reshape(-1, 1)
        if x.ndim == 1 and x.shape[0] == self._k:
            x = x[None, :]
        if x.ndim != 2 or x.shape[1] != self._k:
            raise InputError(f"{type(self).__name__}: parameters must have shape (N, {self._k}), got {np.shape(params)}")
        return x

    def _homogeneous_derivatives(self, x: np.ndarray, order: int) -> np.ndarray:
        """(N, order+1, ..., order+1, d+1) partial derivatives of the homogeneous map."""
        k = self._k
        N = x.shape[0]
        Pw = self.homogeneous()
        bases = []
        gather = []
        for d in range(k):
            t, p = self._kv[d], self._deg[d]
            s, v = basis_functions(t, p, x[:, d], derivatives=order)
            bases.append(v)  # (N, order+1, p+1)
            gather.append((s - p)[:, None] + np.arange(p + 1))
        # local control points (N, p1+1, ..., pk+1, d+1)
        idx = []
        for d in range(k):
            shape = [N] + [1] * k
            shape[d + 1] = self._deg[d] + 1
            idx.append(gather[d].reshape(shape))
        local = Pw[tuple(idx)]
        letters = "abc"[:k]
        derivs = "xyz"[:k]
        spec = ",".join(f"n{derivs[d]}{letters[d]}" for d in range(k))
        spec += f",n{letters}e->n{derivs}e"
        return np.einsum(spec, *bases, local, optimize=True)

    def derivatives(self, params, order: int = 1) -> np.ndarray:
        """Partial derivatives up to ``order`` in each direction.

        The NURBS Book A3.6 / A4.4, vectorised and generalised to k directions.

        Parameters
        ----------
        params : (N, k) float array
        order : int

        Returns
        -------
        (N, order+1, ..., order+1, d) float array; entry ``[i, a, b, c]`` is
        ``d^(a+b+c) S / du^a dv^b dw^c`` at parameter ``i``.
        """
        x = self._params(params)
        H = self._homogeneous_derivatives(x, int(order))
        if not self._rational:
            return H[..., :-1]
        A = H[..., :-1]
        w = H[..., -1]
        S = np.empty_like(A)
        k = self._k
        multi = sorted(itertools.product(range(order + 1), repeat=k), key=sum)
        w0 = w[(slice(None),) + (0,) * k]
        for alpha in multi:
            v = A[(slice(None),) + alpha].copy()
            for beta in itertools.product(*[range(a + 1) for a in alpha]):
                if sum(beta) == 0:
                    continue
                c = 1
                for a, b in zip(alpha, beta):
                    c *= comb(a, b)
                rest = tuple(a - b for a, b in zip(alpha, beta))
                v -= c * w[(slice(None),) + beta][:, None] * S[(slice(None),) + rest]
            S[(slice(None),) + alpha] = v / w0[:, None]
        return S

    def evaluate(self, params) -> np.ndarray:
        """Points of the spline at parameters.

        Parameters
        ----------
        params : (N, k) float array (for curves also (N,))

        Returns
        -------
        (N, d) float array
        """
        x = self._params(params)
        H = self._homogeneous_derivatives(x, 0)
        H = H.reshape(x.shape[0], -1)
        return H[:, :-1] / H[:, -1:]

    __call__ = evaluate

    def design_matrix(self, params, *, derivatives=None):
        """Sparse B-spline basis matrix at ``params`` (non-rational basis; see ``nurbsfit.spline.basis``)."""
        return tensor_design_matrix(self._kv, self._deg, self._params(params), derivatives=derivatives)

    # -- modification ---------------------------------------------------------------
    def _direction(self, direction) -> int:
        if isinstance(direction, str):
            if direction not in "uvw"[: self._k] or len(direction) != 1:
                raise InputError(f"direction must be one of {list('uvw'[: self._k])}, got {direction!r}")
            return "uvw".index(direction)
        d = int(direction)
        if not 0 <= d < self._k:
            raise InputError(f"direction must be in 0..{self._k - 1}, got {direction!r}")
        return d

    def insert_knot(self, direction, value: float, times: int = 1):
        """Insert a knot ``times`` times in one direction (The NURBS Book, A5.1); geometry unchanged."""
        d = self._direction(direction)
        Hw = np.moveaxis(self.homogeneous(), d, 0)
        U, Qw = insert_knot_1d(self._kv[d], self._deg[d], Hw, value, times)
        kv = list(self._kv)
        kv[d] = U
        return self._from_homogeneous(tuple(kv), self._deg, np.moveaxis(Qw, 0, d))

    def refine(self, direction, values):
        """Insert several knot values (repetitions allowed) in one direction."""
        d = self._direction(direction)
        vals, counts = np.unique(np.asarray(values, dtype=np.float64).ravel(), return_counts=True)
        Hw = np.moveaxis(self.homogeneous(), d, 0)
        U = self._kv[d]
        for v, c in zip(vals, counts):
            U, Hw = insert_knot_1d(U, self._deg[d], Hw, v, int(c))
        kv = list(self._kv)
        kv[d] = U
        return self._from_homogeneous(tuple(kv), self._deg, np.moveaxis(Hw, 0, d))

    def elevate_degree(self, direction, times: int = 1):
        """Raise the degree in one direction by ``times``; the geometry is unchanged.

        Every distinct knot gains multiplicity ``times`` (so the continuity is kept) and
        the new homogeneous control points solve the collocation system at the new
        Greville abscissae exactly (the old space is contained in the new one).
        """
        d = self._direction(direction)
        t = int(times)
        if t < 0:
            raise InputError(f"times must be >= 0, got {times}")
        if t == 0:
            return self
        U, p = self._kv[d], self._deg[d]
        V = _elevated_knots(U, p, t)
        x = greville(V, p + t)
        from .basis import design_matrix as _dm

        B_old = _dm(U, p, x).toarray()
        B_new = _dm(V, p + t, x).toarray()
        Hw = np.moveaxis(self.homogeneous(), d, 0)
        shape = Hw.shape
        vals = B_old @ Hw.reshape(shape[0], -1)
        Q = np.linalg.solve(B_new, vals).reshape((B_new.shape[1],) + shape[1:])
        kv = list(self._kv)
        kv[d] = V
        deg = list(self._deg)
        deg[d] = p + t
        return self._from_homogeneous(tuple(kv), tuple(deg), np.moveaxis(Q, 0, d))

    def bezier_extraction(self):
        """Bézier elements of the spline.

        Returns
        -------
        control_points : (n_el_1, ..., n_el_k, p_1+1, ..., p_k+1, d) float array
        weights : same shape without the last axis, or None for a B-spline
        breaks : tuple of k 1-D arrays, the distinct knots (element boundaries)
        """
        obj = self
        breaks = []
        for d in range(self._k):
            t, p = self._kv[d], self._deg[d]
            vals, counts = np.unique(t[p + 1: t.size - p - 1], return_counts=True)
            ins = np.repeat(vals, np.maximum(p - counts, 0))
            if ins.size:
                obj = obj.refine(d, ins)
            a, b = self.domain[d]
            breaks.append(np.concatenate([[a], vals, [b]]))
        Hw = obj.homogeneous()
        k = self._k
        # gather element-wise: axis d index e*p + a
        for d in range(k):
            p = self._deg[d]
            n_el = breaks[d].size - 1
            idx = (np.arange(n_el)[:, None] * p + np.arange(p + 1)[None, :])
            Hw = np.take(Hw, idx, axis=2 * d)  # axis 2d becomes (n_el, p+1)
        # now axes: (el_1, a_1, el_2, a_2, ..., d+1) -> (el_1..el_k, a_1..a_k, d+1)
        perm = [2 * d for d in range(k)] + [2 * d + 1 for d in range(k)] + [2 * k]
        Hw = np.transpose(Hw, perm)
        w = Hw[..., -1]
        cp = Hw[..., :-1] / w[..., None]
        return cp, (w if self._rational else None), tuple(breaks)

    def with_control_points(self, control_points):
        """The same spline with other control points (same shape)."""
        cp = np.asarray(control_points, dtype=np.float64)
        if cp.shape[:-1] != self.n_control:
            raise InputError(f"control points must have shape {self.n_control + (self.dimension,)}, got {cp.shape}")
        return self._make(self._kv, self._deg, cp, getattr(self, "weights_", None))

    def with_weights(self, weights):
        """The rational spline with the same control points and new weights."""
        return self._rational_class()._make(self._kv, self._deg, self.control_points, weights)

    def to_rational(self):
        """This spline as a NURBS object (unit weights for a B-spline)."""
        if self._rational:
            return self
        return self._rational_class()._make(self._kv, self._deg, self.control_points, np.ones(self.n_control))

    def boundary(self, side: str):
        """The boundary of a surface (a curve) or a volume (a surface) on ``side``.

        ``side`` is one of ``u0, u1, v0, v1, w0, w1`` (parameter at its lower / upper end);
        the boundary keeps the remaining directions in their order (for ``v0`` of a volume:
        directions u, w).
        """
        if self._k < 2 or side not in _SIDES[: 2 * self._k]:
            raise InputError(f"side must be one of {list(_SIDES[: 2 * self._k])}, got {side!r}")
        d = "uvw".index(side[0])
        end = 0 if side[1] == "0" else -1
        cp = np.take(self.control_points, end, axis=d)
        w = getattr(self, "weights_", None)
        w = None if w is None else np.take(w, end, axis=d)
        kv = tuple(t for i, t in enumerate(self._kv) if i != d)
        deg = tuple(p for i, p in enumerate(self._deg) if i != d)
        cls = _CLASSES[(self._k - 1, self._rational)]
        return cls._make(kv, deg, cp, w)

    # -- (de)serialisation ---------------------------------------------------------
    def to_dict(self) -> dict:
        """The ``nurbsfit/1`` JSON object of this spline (docs/format.md)."""
        out = {
            "format": "nurbsfit/1",
            "kind": self._kind,
            "degrees": list(self._deg),
            "knots": [t.tolist() for t in self._kv],
            "control_points": self.control_points.tolist(),
        }
        if self._rational:
            out["weights"] = self.weights_.tolist()
        return out

    @classmethod
    def _rational_class(cls):
        return _CLASSES[(cls._k, True)]

    @classmethod
    def _make(cls, knots, degrees, control_points, weights=None):
        k = cls._k
        rat = weights is not None
        target = _CLASSES[(k, rat)]
        if k == 1:
            args = (knots[0], degrees[0], control_points)
        else:
            args = (tuple(knots), tuple(degrees), control_points)
        return target(*args, weights) if rat else target(*args)

    def __repr__(self):
        return (f"{type(self).__name__}(degrees={self._deg}, n_control={self.n_control}, "
                f"dimension={self.dimension})")


def _init_common(self, knots_t, degrees_t, control_points, weights):
    kv, deg, cp, w = self._check(knots_t, degrees_t, control_points, weights)
    if self._k == 1:
        object.__setattr__(self, "knots", kv[0])
        object.__setattr__(self, "degree", deg[0])
    else:
        object.__setattr__(self, "knots", kv)
        object.__setattr__(self, "degrees", deg)
    object.__setattr__(self, "control_points", _readonly(cp))
    if self._rational:
        object.__setattr__(self, "weights_", _readonly(w if w is not None else np.ones(cp.shape[:-1])))


@dataclass(frozen=True, eq=False, repr=False)
class BSplineCurve(_TensorSpline):
    """A B-spline curve.

    Parameters
    ----------
    knots : (n + degree + 1,) clamped knot vector
    degree : int
    control_points : (n, d) float array
    """

    knots: np.ndarray
    degree: int
    control_points: np.ndarray
    _k = 1
    _kind = "curve"

    def __post_init__(self):
        _init_common(self, (self.knots,), (self.degree,), self.control_points, None)

    @property
    def weights(self):
        return np.ones(self.n_control)


@dataclass(frozen=True, eq=False, repr=False)
class NurbsCurve(_TensorSpline):
    """A NURBS curve: ``control_points (n, d)`` Cartesian and ``weights (n,)`` positive."""

    knots: np.ndarray
    degree: int
    control_points: np.ndarray
    weights: np.ndarray = None
    _k = 1
    _rational = True
    _kind = "curve"

    def __post_init__(self):
        _init_common(self, (self.knots,), (self.degree,), self.control_points, self.weights)
        object.__setattr__(self, "weights", self.weights_)


@dataclass(frozen=True, eq=False, repr=False)
class BSplineSurface(_TensorSpline):
    """A tensor-product B-spline surface.

    Parameters
    ----------
    knots : (tu, tv) clamped knot vectors
    degrees : (p, q)
    control_points : (nu, nv, d) float array, indexed ``[iu, iv]``
    """

    knots: tuple
    degrees: tuple
    control_points: np.ndarray
    _k = 2
    _kind = "surface"

    def __post_init__(self):
        _init_common(self, self.knots, self.degrees, self.control_points, None)

    @property
    def weights(self):
        return np.ones(self.n_control)


@dataclass(frozen=True, eq=False, repr=False)
class NurbsSurface(_TensorSpline):
    """A NURBS surface: ``control_points (nu, nv, d)`` Cartesian, ``weights (nu, nv)`` positive."""

    knots: tuple
    degrees: tuple
    control_points: np.ndarray
    weights: np.ndarray = None
    _k = 2
    _rational = True
    _kind = "surface"

    def __post_init__(self):
        _init_common(self, self.knots, self.degrees, self.control_points, self.weights)
        object.__setattr__(self, "weights", self.weights_)


@dataclass(frozen=True, eq=False, repr=False)
class BSplineVolume(_TensorSpline):
    """A trivariate B-spline volume.

    Parameters
    ----------
    knots : (tu, tv, tw) clamped knot vectors
    degrees : (p, q, r)
    control_points : (nu, nv, nw, d) float array, indexed ``[iu, iv, iw]``
    """

    knots: tuple
    degrees: tuple
    control_points: np.ndarray
    _k = 3
    _kind = "volume"

    def __post_init__(self):
        _init_common(self, self.knots, self.degrees, self.control_points, None)

    @property
    def weights(self):
        return np.ones(self.n_control)


@dataclass(frozen=True, eq=False, repr=False)
class NurbsVolume(_TensorSpline):
    """A NURBS volume: ``control_points (nu, nv, nw, d)``, ``weights (nu, nv, nw)``."""

    knots: tuple
    degrees: tuple
    control_points: np.ndarray
    weights: np.ndarray = None
    _k = 3
    _rational = True
    _kind = "volume"

    def __post_init__(self):
        _init_common(self, self.knots, self.degrees, self.control_points, self.weights)
        object.__setattr__(self, "weights", self.weights_)


_CLASSES = {
    (1, False): BSplineCurve, (1, True): NurbsCurve,
    (2, False): BSplineSurface, (2, True): NurbsSurface,
    (3, False): BSplineVolume, (3, True): NurbsVolume,
}


def spline_from_dict(d: dict, *, where: str = "spline"):
    """Build a spline object from its ``nurbsfit/1`` dictionary (validated)."""
    kinds = {"curve": 1, "surface": 2, "volume": 3}
    kind = d.get("kind")
    if kind not in kinds:
        raise InputError(f"{where}: 'kind' must be one of {sorted(kinds)}, got {kind!r}")
    k = kinds[kind]
    for key in ("degrees", "knots", "control_points"):
        if key not in d:
            raise InputError(f"{where}: missing key '{key}' for kind '{kind}'")
    degrees, knots = d["degrees"], d["knots"]
    if not isinstance(degrees, list) or len(degrees) != k or not isinstance(knots, list) or len(knots) != k:
        raise InputError(f"{where}: a {kind} needs 'degrees' and 'knots' lists of length {k}")
    try:
        cp = np.asarray(d["control_points"], dtype=np.float64)
    except (ValueError, TypeError) as exc:
        raise InputError(f"{where}: 'control_points' is not a rectangular array of numbers ({exc})") from None
    w = d.get("weights")
    if w is not None:
        try:
            w = np.asarray(w, dtype=np.float64)
        except (ValueError, TypeError) as exc:
            raise InputError(f"{where}: 'weights' is not a rectangular array of numbers ({exc})") from None
        if np.all(w == 1.0):
            w = None
    try:
        return _CLASSES[(k, w is not None)]._make([np.asarray(t, dtype=np.float64) for t in knots],
                                                  [int(p) for p in degrees], cp, w)
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None
