"""Tensor-product splines: one class per parametric dimension, :class:`Curve`,
:class:`Surface`, :class:`Volume`, polynomial (B-spline) or rational (NURBS).

Every spline is ``(knots, degrees, control_points, weights=None)`` on every dimension
(like scipy's ``BSpline``/``NdBSpline`` ``(t, c, k)`` and splipy's one class chain):
``knots`` a tuple of clamped 1-D knot vectors, ``degrees`` a tuple of ints, Cartesian
``control_points`` and ``weights=None`` for a polynomial spline or an array for a
rational one.  A rational spline stays rational even when all its weights are 1
(:attr:`rational`).  Evaluation is basis matrices contracted with control points:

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

__all__ = ["Curve", "Surface", "Volume", "SIDES", "insert_knot_1d", "spline_from_dict"]

#: side names of a surface (the first four) or a volume: the parameter of direction
#: u, v or w at its lower (``0``) or upper (``1``) end; also G+Smo's side order 1..6
#: (west, east, south, north, front, back).
SIDES = ("u0", "u1", "v0", "v1", "w0", "w1")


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


_KINDS = {1: "curve", 2: "surface", 3: "volume"}


@dataclass(frozen=True, eq=False, repr=False)
class _TensorSpline:
    """A tensor-product spline of parametric dimension ``k`` (1, 2 or 3); see :class:`Curve`.

    Parameters
    ----------
    knots : tuple of k 1-D float arrays
        Clamped knot vectors, direction u first; ``knots[d]`` has ``n_d + p_d + 1`` entries.
    degrees : tuple of k ints
    control_points : (n_1, ..., n_k, dim) float array, Cartesian, indexed ``[iu, iv, iw]``
    weights : (n_1, ..., n_k) float array or None
        Positive weights of a rational spline; ``None`` for a polynomial one.
    """

    knots: tuple
    degrees: tuple
    control_points: np.ndarray
    weights: np.ndarray | None = None
    _k = 0
    _kind = ""

    # -- construction -------------------------------------------------------------
    def __post_init__(self):
        k = self._k
        name = type(self).__name__
        knots, degrees = self.knots, self.degrees
        if isinstance(knots, np.ndarray) or not isinstance(knots, (tuple, list)) or len(knots) != k \
                or any(np.ndim(t) != 1 for t in knots):
            raise InputError(f"{name}: knots must be a tuple of {k} 1-D knot vector(s) (one per direction "
                             f"{', '.join('uvw'[:k])}), got {_describe(knots)}"
                             + ("; for a curve pass knots=(t,)" if k == 1 else ""), parameter="knots")
        if np.ndim(degrees) != 1 or len(degrees) != k:
            raise InputError(f"{name}: degrees must be a tuple of {k} int(s), got {degrees!r}"
                             + ("; for a curve pass degrees=(p,)" if k == 1 else ""), parameter="degrees")
        cp = np.asarray(self.control_points, dtype=np.float64)
        if cp.ndim != k + 1:
            raise InputError(f"{name}: control_points must have {k + 1} dimensions (n_1, ..., n_{k}, dim), "
                             f"got shape {cp.shape}", parameter="control_points")
        if not np.all(np.isfinite(cp)):
            i = tuple(int(j) for j in np.argwhere(~np.isfinite(cp))[0][:-1])
            raise InputError(f"{name}: control point {list(i)} is not finite", parameter="control_points")
        kv = []
        deg = []
        for d in range(k):
            p = degrees[d]
            if isinstance(p, bool) or int(p) != p or p < 0:
                raise InputError(f"{name}: degree in direction {'uvw'[d]} must be a non-negative integer, "
                                 f"got {p!r}", parameter="degrees")
            deg.append(int(p))
            kv.append(validate_knots(knots[d], int(p), cp.shape[d], name=f"{name} knots in direction {'uvw'[d]}"))
        w = None
        if self.weights is not None:
            w = np.asarray(self.weights, dtype=np.float64)
            if w.shape != cp.shape[:-1]:
                raise InputError(f"{name}: weights must have shape {cp.shape[:-1]} (the control net), "
                                 f"got {w.shape}", parameter="weights")
            if not np.all(np.isfinite(w) & (w > 0)):
                i = [int(j) for j in np.argwhere(~(np.isfinite(w) & (w > 0)))[0]]
                raise InputError(f"{name}: weights must be finite and positive; weight {i} is {w[tuple(i)]}",
                                 parameter="weights")
            w = _readonly(w)
        object.__setattr__(self, "knots", tuple(kv))
        object.__setattr__(self, "degrees", tuple(deg))
        object.__setattr__(self, "control_points", _readonly(cp))
        object.__setattr__(self, "weights", w)

    # -- basic properties ---------------------------------------------------------
    @property
    def rational(self) -> bool:
        """True for a rational spline (it has weights, even if they are all 1)."""
        return self.weights is not None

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
        return tuple((float(t[p]), float(t[t.size - p - 1])) for t, p in zip(self.knots, self.degrees))

    def _weights_or_ones(self) -> np.ndarray:
        return np.ones(self.n_control) if self.weights is None else self.weights

    def greville(self) -> tuple:
        """Greville abscissae per direction (1-D arrays)."""
        return tuple(greville(t, p) for t, p in zip(self.knots, self.degrees))

    def homogeneous(self) -> np.ndarray:
        """Control points in homogeneous form ``(w x, w y, w z, w)``, shape ``(*n_control, dim + 1)``."""
        w = self._weights_or_ones()
        return np.concatenate([self.control_points * w[..., None], w[..., None]], axis=-1)

    def _from_homogeneous(self, knots, degrees, Hw):
        w = Hw[..., -1]
        cp = Hw[..., :-1] / w[..., None]
        return type(self)(tuple(knots), tuple(degrees), cp, w if self.rational else None)

    # -- evaluation -----------------------------------------------------------------
    def _params(self, params) -> np.ndarray:
        x = np.asarray(params, dtype=np.float64)
        if self._k == 1:
            x = x.reshape(-1, 1)
        if x.ndim == 1 and x.shape[0] == self._k:
            x = x[None, :]
        if x.ndim != 2 or x.shape[1] != self._k:
            raise InputError(f"{type(self).__name__}: parameters must have shape (N, {self._k}), "
                             f"got {np.shape(params)}", parameter="params")
        return x

    def _homogeneous_derivatives(self, x: np.ndarray, order: int) -> np.ndarray:
        """(N, order+1, ..., order+1, dim+1) partial derivatives of the homogeneous map."""
        k = self._k
        N = x.shape[0]
        Pw = self.homogeneous()
        bases = []
        idx = []
        for d in range(k):
            t, p = self.knots[d], self.degrees[d]
            s, v = basis_functions(t, p, x[:, d], derivatives=order)
            bases.append(v)  # (N, order+1, p+1)
            shape = [N] + [1] * k
            shape[d + 1] = p + 1
            idx.append(((s - p)[:, None] + np.arange(p + 1)).reshape(shape))
        local = Pw[tuple(idx)]  # (N, p1+1, ..., pk+1, dim+1)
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
        (N, order+1, ..., order+1, dim) float array; entry ``[i, a, b, c]`` is
        ``d^(a+b+c) S / du^a dv^b dw^c`` at parameter ``i``.
        """
        x = self._params(params)
        H = self._homogeneous_derivatives(x, int(order))
        if not self.rational:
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
        (N, dim) float array
        """
        x = self._params(params)
        H = self._homogeneous_derivatives(x, 0)
        H = H.reshape(x.shape[0], -1)
        return H[:, :-1] / H[:, -1:]

    __call__ = evaluate

    def design_matrix(self, params, *, derivatives=None):
        """Sparse B-spline basis matrix at ``params`` (non-rational basis; see ``nurbsfit.spline.basis``)."""
        return tensor_design_matrix(self.knots, self.degrees, self._params(params), derivatives=derivatives)

    # -- modification ---------------------------------------------------------------
    def _direction(self, direction) -> int:
        if isinstance(direction, str):
            if direction not in "uvw"[: self._k] or len(direction) != 1:
                raise InputError(f"direction must be one of {list('uvw'[: self._k])}, got {direction!r}",
                                 parameter="direction")
            return "uvw".index(direction)
        d = int(direction)
        if not 0 <= d < self._k:
            raise InputError(f"direction must be in 0..{self._k - 1}, got {direction!r}", parameter="direction")
        return d

    def insert_knot(self, direction, value: float, times: int = 1):
        """Insert a knot ``times`` times in one direction (The NURBS Book, A5.1); geometry unchanged."""
        d = self._direction(direction)
        Hw = np.moveaxis(self.homogeneous(), d, 0)
        U, Qw = insert_knot_1d(self.knots[d], self.degrees[d], Hw, value, times)
        kv = list(self.knots)
        kv[d] = U
        return self._from_homogeneous(kv, self.degrees, np.moveaxis(Qw, 0, d))

    def refine(self, direction, values):
        """Insert several knot values (repetitions allowed) in one direction."""
        d = self._direction(direction)
        vals, counts = np.unique(np.asarray(values, dtype=np.float64).ravel(), return_counts=True)
        Hw = np.moveaxis(self.homogeneous(), d, 0)
        U = self.knots[d]
        for v, c in zip(vals, counts):
            U, Hw = insert_knot_1d(U, self.degrees[d], Hw, v, int(c))
        kv = list(self.knots)
        kv[d] = U
        return self._from_homogeneous(kv, self.degrees, np.moveaxis(Hw, 0, d))

    def elevate_degree(self, direction, times: int = 1):
        """Raise the degree in one direction by ``times``; the geometry is unchanged.

        Every distinct knot gains multiplicity ``times`` (so the continuity is kept) and
        the new homogeneous control points solve the collocation system at the new
        Greville abscissae exactly (the old space is contained in the new one).
        """
        d = self._direction(direction)
        t = int(times)
        if t < 0:
            raise InputError(f"times must be >= 0, got {times}", parameter="times")
        if t == 0:
            return self
        U, p = self.knots[d], self.degrees[d]
        V = _elevated_knots(U, p, t)
        x = greville(V, p + t)
        from .basis import design_matrix as _dm

        B_old = _dm(U, p, x).toarray()
        B_new = _dm(V, p + t, x).toarray()
        Hw = np.moveaxis(self.homogeneous(), d, 0)
        shape = Hw.shape
        vals = B_old @ Hw.reshape(shape[0], -1)
        Q = np.linalg.solve(B_new, vals).reshape((B_new.shape[1],) + shape[1:])
        kv = list(self.knots)
        kv[d] = V
        deg = list(self.degrees)
        deg[d] = p + t
        return self._from_homogeneous(kv, deg, np.moveaxis(Q, 0, d))

    def bezier_extraction(self):
        """Bézier elements of the spline.

        Returns
        -------
        control_points : (n_el_1, ..., n_el_k, p_1+1, ..., p_k+1, dim) float array
        weights : same shape without the last axis, or None for a polynomial spline
        breaks : tuple of k 1-D arrays, the distinct knots (element boundaries)
        """
        obj = self
        breaks = []
        for d in range(self._k):
            t, p = self.knots[d], self.degrees[d]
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
            p = self.degrees[d]
            n_el = breaks[d].size - 1
            idx = (np.arange(n_el)[:, None] * p + np.arange(p + 1)[None, :])
            Hw = np.take(Hw, idx, axis=2 * d)  # axis 2d becomes (n_el, p+1)
        # now axes: (el_1, a_1, el_2, a_2, ..., dim+1) -> (el_1..el_k, a_1..a_k, dim+1)
        perm = [2 * d for d in range(k)] + [2 * d + 1 for d in range(k)] + [2 * k]
        Hw = np.transpose(Hw, perm)
        w = Hw[..., -1]
        cp = Hw[..., :-1] / w[..., None]
        return cp, (w if self.rational else None), tuple(breaks)

    def with_control_points(self, control_points):
        """The same spline (same knots, degrees, weights) with other control points of the same net shape."""
        cp = np.asarray(control_points, dtype=np.float64)
        if cp.shape[:-1] != self.n_control:
            raise InputError(f"control points must have shape {self.n_control + (self.dimension,)}, "
                             f"got {cp.shape}", parameter="control_points")
        return type(self)(self.knots, self.degrees, cp, self.weights)

    def with_weights(self, weights):
        """The same control net with other weights: rational for an array, polynomial for ``None``."""
        return type(self)(self.knots, self.degrees, self.control_points, weights)

    def to_rational(self):
        """This spline as a rational one (unit weights for a polynomial spline)."""
        if self.rational:
            return self
        return self.with_weights(np.ones(self.n_control))

    def boundary(self, side: str):
        """The boundary of a surface (a curve) or a volume (a surface) on ``side``.

        ``side`` is one of :data:`SIDES` (``u0, u1, v0, v1, w0, w1``: parameter at its lower /
        upper end); the boundary keeps the remaining directions in their order (for ``v0`` of a
        volume: directions u, w) and the rationality of this spline.
        """
        if self._k < 2 or side not in SIDES[: 2 * self._k]:
            raise InputError(f"side must be one of {list(SIDES[: 2 * self._k])}, got {side!r}", parameter="side")
        d = "uvw".index(side[0])
        end = 0 if side[1] == "0" else -1
        cp = np.take(self.control_points, end, axis=d)
        w = None if self.weights is None else np.take(self.weights, end, axis=d)
        kv = tuple(t for i, t in enumerate(self.knots) if i != d)
        deg = tuple(p for i, p in enumerate(self.degrees) if i != d)
        return _CLASSES[self._k - 1](kv, deg, cp, w)

    # -- (de)serialisation ---------------------------------------------------------
    def to_dict(self) -> dict:
        """The ``nurbsfit/1`` JSON object of this spline (docs/format.md); ``weights`` iff rational."""
        out = {
            "format": "nurbsfit/1",
            "kind": self._kind,
            "degrees": list(self.degrees),
            "knots": [t.tolist() for t in self.knots],
            "control_points": self.control_points.tolist(),
        }
        if self.rational:
            out["weights"] = self.weights.tolist()
        return out

    def __repr__(self):
        return (f"{type(self).__name__}(degrees={self.degrees}, n_control={self.n_control}, "
                f"dimension={self.dimension}, rational={self.rational})")


def _describe(x) -> str:
    if isinstance(x, np.ndarray):
        return f"an array of shape {x.shape}"
    if isinstance(x, (tuple, list)):
        return f"a {type(x).__name__} of length {len(x)}"
    return f"{type(x).__name__}"


class Curve(_TensorSpline):
    """A spline curve ``(knots=(t,), degrees=(p,), control_points (n, dim), weights (n,) or None)``.

    Examples
    --------
    >>> c = Curve((np.array([0, 0, 0, 1, 1, 1.]),), (2,), np.eye(3))
    >>> c.evaluate([0.5]).round(3).tolist()
    [[0.25, 0.5, 0.25]]
    """

    _k = 1
    _kind = "curve"


class Surface(_TensorSpline):
    """A tensor-product spline surface ``(knots=(tu, tv), degrees=(p, q), control_points (nu, nv, dim),
    weights (nu, nv) or None)``; control points indexed ``[iu, iv]``."""

    _k = 2
    _kind = "surface"


class Volume(_TensorSpline):
    """A trivariate spline volume ``(knots=(tu, tv, tw), degrees=(p, q, r), control_points (nu, nv, nw, dim),
    weights (nu, nv, nw) or None)``; control points indexed ``[iu, iv, iw]``."""

    _k = 3
    _kind = "volume"


_CLASSES = {1: Curve, 2: Surface, 3: Volume}


def spline_from_dict(d: dict, *, where: str = "spline"):
    """Build a spline from its ``nurbsfit/1`` dictionary (validated).

    A dictionary with ``weights`` gives a rational spline (even if every weight is 1),
    one without a polynomial spline (docs/format.md).
    """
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
    try:
        kv = tuple(np.asarray(t, dtype=np.float64) for t in knots)
        return _CLASSES[k](kv, tuple(int(p) for p in degrees), cp, w)
    except (InputError, ValueError, TypeError) as exc:
        raise InputError(f"{where}: {exc}") from None
