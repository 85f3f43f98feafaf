"""The Jacobian determinant of a B-spline volume in Bernstein and B-spline form.

Paper 2, §2.  A B-spline volume ``T`` of degrees ``(p, q, r)`` is split into Bézier
elements by knot insertion (§2.2, the extraction operator of each direction is the
knot-insertion matrix of an identity control polygon, The NURBS Book A5.1).  On one
element the partial derivatives are Bézier volumes of degrees ``(p-1, q, r)``,
``(p, q-1, r)`` and ``(p, q, r-1)`` whose control nets are scaled control-point
differences (paper 2, derivative formulas before Eq. 1), and

    det J = T_u . (T_v x T_w)

is a trivariate Bernstein polynomial of degrees ``(3p-1, 3q-1, 3r-1)`` (paper 2,
Eq. 3).  Its coefficients are computed *exactly* with the Bernstein product formula

    B_{i,m} B_{j,n} = C(m,i) C(n,j) / C(m+n,i+j) B_{i+j,m+n}:

coefficients multiplied by their binomial become *scaled* coefficients whose
product is a plain discrete convolution; dividing the result by ``C(3p-1, s)``
returns to the Bernstein basis.  Everything is vectorised over the elements.

By the convex-hull property the smallest coefficient is a lower bound of
``min det J`` (paper 2, Lemma 3).  Where ``det J`` is continuous across an element
face (degree >= 2 and interior knot multiplicity <= degree - 1 in that direction)
the coefficients on the shared face coincide, and the per-element Bézier forms
recompose into a C0 B-spline of degrees ``(3p-1, 3q-1, 3r-1)`` (§2.2) with
``(n_eu (3p-1) + 1) x ...`` coefficients: the same bound with fewer constraints.

The coefficients are trilinear in the control points, so their gradient with
respect to the control points is exact and sparse (each coefficient depends on the
``(p+1)(q+1)(r+1)`` control points of its element only).

The two convolutions of the product formula and the gradient run in compiled kernels
(:mod:`nurbsfit.solid._kernels`, numba): the numpy loops over the terms cost ~0.1 s per
evaluation of the duck's 1309 elements (the quality improvement needs dozens, the
validity sub-problems hundreds), the kernels ~12 ms.  The gradient exploits that each
derivative net's extraction kernel is a Kronecker product of 1-D matrices (three 1-D
convolutions instead of one 3-D one).  The numpy versions (``_conv_cross``,
``_conv_dot``, ``_JacobianModel._gradient``) stay as the tests' reference.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import comb

import numpy as np
import scipy.sparse as sp

from ..errors import InputError

__all__ = [
    "jacobian_bezier_coefficients",
    "jacobian_bspline_coefficients",
    "min_bezier_coefficient",
    "sampled_min_det_j",
    "sampled_det_j",
    "coefficients_and_gradient",
    "invalid_elements",
    "certified_min_det_j",
]


# ----------------------------------------------------------------------------------
# input checks
# ----------------------------------------------------------------------------------
def _volume_data(volume):
    """(knots tuple, degrees tuple, control points (nu, nv, nw, 3)) of a B-spline volume."""
    try:
        knots = tuple(np.asarray(t, dtype=np.float64) for t in volume.knots)
        degrees = tuple(int(p) for p in volume.degrees)
        cp = np.asarray(volume.control_points, dtype=np.float64)
    except AttributeError as exc:
        raise InputError(
            f"expected a Volume (knots, degrees, control_points), got {type(volume).__name__}; "
            "build one with nurbsfit.spline.Volume") from exc
    if len(knots) != 3 or len(degrees) != 3 or cp.ndim != 4 or cp.shape[-1] != 3:
        raise InputError(
            f"expected a trivariate volume in 3-D (control points (nu, nv, nw, 3)), got "
            f"{len(degrees)} degree(s) and control points of shape {cp.shape}")
    if min(degrees) < 1:
        raise InputError(
            f"det J needs degree >= 1 in every direction, got degrees {degrees}; "
            "elevate the degree (volume.elevate_degree) first")
    w = getattr(volume, "weights", None)
    if w is not None and getattr(volume, "rational", False):
        w = np.asarray(w, dtype=np.float64)
        if np.ptp(w) > 1e-12 * np.abs(w).max():
            raise InputError(
                "det J of a NURBS volume with non-constant weights is a rational function, not a "
                "Bernstein polynomial; the Jacobian bound needs a B-spline volume (all weights equal)")
    return knots, degrees, cp


# ----------------------------------------------------------------------------------
# Bézier extraction operators (per direction)
# ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Extraction1D:
    """Bézier extraction of one direction.

    C : (n_el, p+1, p+1)  Bézier control point a of element e = sum_i C[e, a, i] P[first[e] + i]
    first : (n_el,) int   index of the first control point of each element
    h : (n_el,)           element lengths in the parameter
    breaks : (n_el+1,)    element boundaries
    p : degree;  n : number of control points
    c0 : bool             det J is continuous across every interior break in this direction
    """

    C: np.ndarray
    first: np.ndarray
    h: np.ndarray
    breaks: np.ndarray
    p: int
    n: int
    c0: bool

    @property
    def n_el(self) -> int:
        return self.first.size

    @property
    def stride(self) -> int:
        """Step of the recomposed coefficient index from one element to the next."""
        return 3 * self.p - 1 if self.c0 else 3 * self.p

    @property
    def n_global(self) -> int:
        """Number of recomposed coefficients in this direction."""
        return self.n_el * self.stride + (1 if self.c0 else 0)


def _extraction_1d(knots: np.ndarray, p: int) -> _Extraction1D:
    """Extraction operator by knot insertion into an identity polygon (The NURBS Book A5.1)."""
    from ..spline import find_spans, insert_knot_1d

    t = np.asarray(knots, dtype=np.float64)
    n = t.size - p - 1
    a, b = t[p], t[n]
    inner = t[p + 1: n]
    vals, counts = np.unique(inner, return_counts=True)
    keep = (vals > a) & (vals < b)
    vals, counts = vals[keep], counts[keep]
    U, Q = t, np.eye(n)
    for v, c in zip(vals, counts):
        if p - c > 0:
            U, Q = insert_knot_1d(U, p, Q, float(v), int(p - c))
    breaks = np.concatenate([[a], vals, [b]])
    n_el = breaks.size - 1
    first = find_spans(t, p, breaks[:-1]) - p
    rows = np.arange(n_el)[:, None] * p + np.arange(p + 1)[None, :]
    cols = first[:, None] + np.arange(p + 1)[None, :]
    C = Q[rows[:, :, None], cols[:, None, :]]
    c0 = p >= 2 and (counts.size == 0 or int(counts.max()) <= p - 1)
    return _Extraction1D(C=np.ascontiguousarray(C), first=first.astype(np.int64), h=np.diff(breaks),
                         breaks=breaks, p=p, n=n, c0=c0)


def _binomials(n: int) -> np.ndarray:
    return np.array([comb(n, i) for i in range(n + 1)], dtype=np.float64)



# ----------------------------------------------------------------------------------
# the model: extraction + Bernstein product machinery for one knot/degree layout
# ----------------------------------------------------------------------------------
class _JacobianModel:
    """Bézier-extraction and Jacobian-coefficient machinery of one knot layout.

    Elements are numbered in C order over ``(n_el_u, n_el_v, n_el_w)``; the local
    coefficient index ``s = (s1, s2, s3)`` runs over ``(3p, 3q, 3r)``.
    """

    def __init__(self, knots, degrees):
        self.degrees = tuple(int(d) for d in degrees)
        self.ext = tuple(_extraction_1d(t, d) for t, d in zip(knots, self.degrees))
        p, q, r = self.degrees
        self.n_el = tuple(e.n_el for e in self.ext)
        self.n_elements = int(np.prod(self.n_el))
        self.n_control = tuple(e.n for e in self.ext)
        self.coef_shape = (3 * p, 3 * q, 3 * r)
        self.n_coef_el = int(np.prod(self.coef_shape))
        self.local_shape = (p + 1, q + 1, r + 1)
        self.n_local = int(np.prod(self.local_shape))
        o = np.multiply.outer
        # scaled-Bernstein weights of the derivative nets and of det J
        self._wu = o(o(_binomials(p - 1), _binomials(q)), _binomials(r))
        self._wv = o(o(_binomials(p), _binomials(q - 1)), _binomials(r))
        self._ww = o(o(_binomials(p), _binomials(q)), _binomials(r - 1))
        self._wJ = o(o(_binomials(3 * p - 1), _binomials(3 * q - 1)), _binomials(3 * r - 1))
        self._loc = [np.arange(d + 1) for d in self.degrees]

    # -- indices ---------------------------------------------------------------------
    def element_ijk(self, elements) -> tuple:
        return np.unravel_index(np.asarray(elements, dtype=np.int64), self.n_el)

    def local_control_indices(self, elements) -> np.ndarray:
        """(ne, (p+1)(q+1)(r+1)) flat indices of the control points of each element."""
        eu, ev, ew = self.element_ijk(elements)
        iu = self.ext[0].first[eu][:, None] + self._loc[0]
        iv = self.ext[1].first[ev][:, None] + self._loc[1]
        iw = self.ext[2].first[ew][:, None] + self._loc[2]
        nu, nv, nw = self.n_control
        flat = (iu[:, :, None, None] * nv + iv[:, None, :, None]) * nw + iw[:, None, None, :]
        return flat.reshape(len(eu), -1)

    def global_coefficient_index(self, elements) -> np.ndarray:
        """(ne, 3p*3q*3r) flat index of each element coefficient in the recomposed (C0) array."""
        eu, ev, ew = self.element_ijk(elements)
        g = []
        for e, ei in zip(self.ext, (eu, ev, ew)):
            g.append(ei[:, None] * e.stride + np.arange(3 * e.p)[None, :])
        Nu, Nv, Nw = (e.n_global for e in self.ext)
        flat = (g[0][:, :, None, None] * Nv + g[1][:, None, :, None]) * Nw + g[2][:, None, None, :]
        return flat.reshape(len(eu), -1)

    @property
    def global_shape(self) -> tuple:
        return tuple(e.n_global for e in self.ext)

    def edge_mask(self, elements) -> np.ndarray:
        """(ne, n_coef_el) bool: coefficient lies on one of the 12 edges of the volume.

        These coefficients depend on boundary control points only (paper 2, §3.1), so the
        interior control points cannot change them.
        """
        eu, ev, ew = self.element_ijk(elements)
        flags = []
        for e, ei in zip(self.ext, (eu, ev, ew)):
            s = np.arange(3 * e.p)[None, :]
            flags.append(((ei[:, None] == 0) & (s == 0)) | ((ei[:, None] == e.n_el - 1) & (s == 3 * e.p - 1)))
        fu = flags[0][:, :, None, None]
        fv = flags[1][:, None, :, None]
        fw = flags[2][:, None, None, :]
        count = fu.astype(np.int8) + fv + fw
        return (count >= 2).reshape(len(eu), -1)

    # -- Bézier nets -------------------------------------------------------------------
    def bezier_nets(self, cp: np.ndarray, elements) -> np.ndarray:
        """(ne, p+1, q+1, r+1, 3) Bézier control nets of the given elements."""
        eu, ev, ew = self.element_ijk(elements)
        loc = cp.reshape(-1, 3)[self.local_control_indices(elements)].reshape((len(eu),) + self.local_shape + (3,))
        Cu, Cv, Cw = self.ext[0].C[eu], self.ext[1].C[ev], self.ext[2].C[ew]
        B = np.einsum("eai,eijkd->eajkd", Cu, loc)
        B = np.einsum("ebj,eajkd->eabkd", Cv, B)
        return np.einsum("eck,eabkd->eabcd", Cw, B)

    def _scaled_derivative_nets(self, B, elements):
        eu, ev, ew = self.element_ijk(elements)
        p, q, r = self.degrees
        hu = self.ext[0].h[eu][:, None, None, None, None]
        hv = self.ext[1].h[ev][:, None, None, None, None]
        hw = self.ext[2].h[ew][:, None, None, None, None]
        Du = (p / hu) * np.diff(B, axis=1) * self._wu[None, :, :, :, None]
        Dv = (q / hv) * np.diff(B, axis=2) * self._wv[None, :, :, :, None]
        Dw = (r / hw) * np.diff(B, axis=3) * self._ww[None, :, :, :, None]
        return Du, Dv, Dw

    # -- coefficients --------------------------------------------------------------------
    def coefficients(self, cp: np.ndarray, elements=None, *, gradient: bool = False):
        """Bernstein coefficients of det J (paper 2, Eq. 3) of the given elements.

        Returns
        -------
        J : (ne, 3p, 3q, 3r)
        G : (ne, 3p*3q*3r, 3, (p+1)(q+1)(r+1)), only with ``gradient=True``:
            ``G[e, s, d, l]`` = dJ[e, s] / d(coordinate d of local control point l), local
            control points in the order of :meth:`local_control_indices`.
        """
        if elements is None:
            elements = np.arange(self.n_elements)
        elements = np.asarray(elements, dtype=np.int64)
        from ._kernels import conv_cross, conv_dot  # compiled _conv_cross / _conv_dot

        B = self.bezier_nets(cp, elements)
        Du, Dv, Dw = (np.ascontiguousarray(D) for D in self._scaled_derivative_nets(B, elements))
        X = conv_cross(Dv, Dw)                  # (ne, 2p+1, 2q, 2r, 3)
        Jt = conv_dot(Du, X)                    # (ne, 3p, 3q, 3r) scaled
        J = Jt / self._wJ
        if not gradient:
            return J
        Y = conv_cross(Dw, Du)                  # (ne, 2p, 2q+1, 2r, 3)
        Z = conv_cross(Du, Dv)                  # (ne, 2p, 2q, 2r+1, 3)
        G = self._gradient_separable(elements, X, Y, Z)   # (ne, S, 3, L) of the scaled J
        G /= self._wJ.reshape(1, -1, 1, 1)
        return J, G

    def _gradient_separable(self, elements, X, Y, Z):
        """d(scaled J) / d(element control points), as :meth:`_gradient`, by the compiled kernel.

        The extraction kernel of each derivative net is a Kronecker product of 1-D matrices
        (binomial weights and ``p / h`` folded into them), so the convolution runs as three
        1-D convolutions (:func:`nurbsfit.solid._kernels.separable_gradient`).
        """
        from ._kernels import separable_gradient

        eu, ev, ew = self.element_ijk(elements)
        ne = elements.size
        C = [self.ext[0].C[eu], self.ext[1].C[ev], self.ext[2].C[ew]]
        idx = (eu, ev, ew)
        plain = [C[d] * _binomials(self.degrees[d])[None, :, None] for d in range(3)]
        S1, S2, S3 = self.coef_shape
        G = np.zeros((ne, S1, S2, S3, 3) + self.local_shape)
        for axis, F in enumerate((X, Y, Z)):
            ks = list(plain)
            pd = self.degrees[axis]
            fac = pd / self.ext[axis].h[idx[axis]]
            ks[axis] = np.diff(C[axis], axis=1) * _binomials(pd - 1)[None, :, None] * fac[:, None, None]
            separable_gradient(np.ascontiguousarray(F), *(np.ascontiguousarray(k) for k in ks), G)
        return G.reshape(ne, self.n_coef_el, 3, self.n_local)

    def _gradient(self, elements, X, Y, Z):
        """d(scaled J) / d(element control points): (ne, 3p*3q*3r, 3, (p+1)(q+1)(r+1)).

        ``J~[s] = sum_t D~_u[t] . X~[s - t]`` with ``X~ = D~_v x D~_w`` (and cyclically), and
        ``D~_u[t]`` is linear in the control points through the differenced extraction
        operator ``(C_u[t+1] - C_u[t]) (x) C_v[t] (x) C_w[t]``; the shift ``s - t`` is a
        sliding window over the zero-padded ``X~``, the sum over ``t`` one batched matmul.
        """
        from numpy.lib.stride_tricks import sliding_window_view

        eu, ev, ew = self.element_ijk(elements)
        p, q, r = self.degrees
        ne = elements.size
        S = self.n_coef_el
        Cu, Cv, Cw = self.ext[0].C[eu], self.ext[1].C[ev], self.ext[2].C[ew]
        parts = (
            (X, self._wu, p / self.ext[0].h[eu], 0),
            (Y, self._wv, q / self.ext[1].h[ev], 1),
            (Z, self._ww, r / self.ext[2].h[ew], 2),
        )
        G = None
        for F, w, fac, axis in parts:
            T = w.shape
            nT = int(np.prod(T))
            mats = [Cu, Cv, Cw]
            mats[axis] = np.diff(mats[axis], axis=1)
            D = np.einsum("eai,ebj,eck->eabcijk", *mats) * w[None, :, :, :, None, None, None]
            D *= fac[:, None, None, None, None, None, None]
            D = D[:, ::-1, ::-1, ::-1].reshape(ne, nT, self.n_local)
            pad = [(0, 0)] + [(t - 1, t - 1) for t in T] + [(0, 0)]
            P = np.pad(F, pad)
            W = sliding_window_view(P, T, axis=(1, 2, 3))       # (ne, S1, S2, S3, 3, T1, T2, T3)
            W = W.reshape(ne, S * 3, nT)
            part = np.matmul(W, D)                               # (ne, S*3, L)
            G = part if G is None else G + part
        return G.reshape(ne, S, 3, self.n_local)


def _conv_cross(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Scaled-Bernstein product of two vector-valued nets with the cross product.

    ``out[s] = sum_{t + t' = s} A[t] x B[t']`` for ``A (ne, a1, a2, a3, 3)``,
    ``B (ne, b1, b2, b3, 3)``; returns ``(ne, a1+b1-1, a2+b2-1, a3+b3-1, 3)``.
    """
    ne = A.shape[0]
    a, b = A.shape[1:4], B.shape[1:4]
    out = np.zeros((ne, a[0] + b[0] - 1, a[1] + b[1] - 1, a[2] + b[2] - 1, 3))
    B0, B1, B2 = B[..., 0], B[..., 1], B[..., 2]
    for t in np.ndindex(*a):
        At = A[:, t[0], t[1], t[2], :]
        x0 = At[:, 0, None, None, None]
        x1 = At[:, 1, None, None, None]
        x2 = At[:, 2, None, None, None]
        o = out[:, t[0]: t[0] + b[0], t[1]: t[1] + b[1], t[2]: t[2] + b[2], :]
        o[..., 0] += x1 * B2 - x2 * B1
        o[..., 1] += x2 * B0 - x0 * B2
        o[..., 2] += x0 * B1 - x1 * B0
    return out


def _conv_dot(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``out[s] = sum_{t + t' = s} A[t] . B[t']``: (ne, a1+b1-1, a2+b2-1, a3+b3-1)."""
    ne = A.shape[0]
    a, b = A.shape[1:4], B.shape[1:4]
    out = np.zeros((ne, a[0] + b[0] - 1, a[1] + b[1] - 1, a[2] + b[2] - 1))
    for t in np.ndindex(*a):
        At = A[:, t[0], t[1], t[2], :]
        out[:, t[0]: t[0] + b[0], t[1]: t[1] + b[1], t[2]: t[2] + b[2]] += np.einsum("ed,eabcd->eabc", At, B)
    return out


_MODEL_CACHE: dict = {}


def _model(knots, degrees) -> _JacobianModel:
    """A (small) cache of models keyed by the knot layout."""
    key = (tuple(int(d) for d in degrees),) + tuple(np.asarray(t, dtype=np.float64).tobytes() for t in knots)
    m = _MODEL_CACHE.get(key)
    if m is None:
        if len(_MODEL_CACHE) > 32:
            _MODEL_CACHE.clear()
        m = _MODEL_CACHE[key] = _JacobianModel(knots, degrees)
    return m


# ----------------------------------------------------------------------------------
# public functions
# ----------------------------------------------------------------------------------
def jacobian_bezier_coefficients(volume) -> np.ndarray:
    """Bernstein coefficients of det J on every Bézier element (paper 2, Eq. 3).

    Parameters
    ----------
    volume : Volume of degrees (p, q, r), control points (nu, nv, nw, 3)

    Returns
    -------
    (n_el_u, n_el_v, n_el_w, 3p, 3q, 3r) float array.  ``[eu, ev, ew, s1, s2, s3]`` is the
    coefficient of ``B_{s1,3p-1}(u') B_{s2,3q-1}(v') B_{s3,3r-1}(w')`` of element
    ``(eu, ev, ew)`` (local parameters ``u'`` in [0, 1] on the element).  Its minimum bounds
    ``min det J`` from below (Lemma 3).
    """
    knots, degrees, cp = _volume_data(volume)
    m = _model(knots, degrees)
    J = m.coefficients(cp)
    return J.reshape(m.n_el + m.coef_shape)


def jacobian_bspline_coefficients(volume):
    """det J recomposed into one B-spline of degrees (3p-1, 3q-1, 3r-1) (paper 2, §2.2).

    In a direction where det J is continuous across the element faces (degree >= 2 and
    every interior knot of multiplicity <= degree - 1), coefficients on shared faces are
    merged and each interior break gets multiplicity ``3p - 1`` (C0); otherwise the
    Bézier pieces stay separate (multiplicity ``3p``, a discontinuous B-spline).

    Returns
    -------
    coefficients : (Nu, Nv, Nw) float array, ``Nu = n_el_u (3p - 1) + 1`` when C0 in u
    knots : tuple of three clamped knot vectors of the degrees (3p-1, 3q-1, 3r-1)
    """
    knots, degrees, cp = _volume_data(volume)
    m = _model(knots, degrees)
    J = m.coefficients(cp).reshape(m.n_elements, -1)
    g = m.global_coefficient_index(np.arange(m.n_elements))
    out = np.empty(int(np.prod(m.global_shape)))
    out[g.ravel()] = J.ravel()
    kv = []
    for e in m.ext:
        d = 3 * e.p - 1
        mult = d if e.c0 else d + 1
        inner = np.repeat(e.breaks[1:-1], mult)
        kv.append(np.concatenate([np.full(d + 1, e.breaks[0]), inner, np.full(d + 1, e.breaks[-1])]))
    return out.reshape(m.global_shape), tuple(kv)


def min_bezier_coefficient(volume) -> float:
    """Smallest Bernstein coefficient of det J over all Bézier elements (paper 2, Lemma 3).

    A lower bound of ``min det J``: the volume is valid (no fold) if it is positive.
    """
    return float(jacobian_bezier_coefficients(volume).min())


def _grid_params(breaks: np.ndarray, n: int) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)
    x = breaks[:-1, None] + np.diff(breaks)[:, None] * t[None, :]
    return np.unique(x.ravel())


def sampled_det_j(volume, *, n_per_element: int = 5):
    """det J on a tensor grid of ``n_per_element`` points per element and direction.

    The grid includes every element corner.  Evaluated with the B-spline basis and its
    derivative (The NURBS Book A2.3), independently of the Bézier coefficients.

    Returns
    -------
    det : (Gu, Gv, Gw) float array
    params : tuple of the three 1-D parameter arrays of the grid
    """
    from ..spline import basis_functions

    knots, degrees, cp = _volume_data(volume)
    if int(n_per_element) < 2:
        raise InputError(f"n_per_element must be >= 2 (element corners are always sampled), got {n_per_element}")
    mats, dmats, params = [], [], []
    for t, p, n in zip(knots, degrees, cp.shape[:3]):
        inner = np.unique(t[p + 1: t.size - p - 1])
        inner = inner[(inner > t[p]) & (inner < t[t.size - p - 1])]
        breaks = np.concatenate([[t[p]], inner, [t[t.size - p - 1]]])
        x = _grid_params(breaks, int(n_per_element))
        spans, vals = basis_functions(t, p, x, derivatives=1)
        cols = spans[:, None] - p + np.arange(p + 1)
        M = np.zeros((x.size, n))
        D = np.zeros((x.size, n))
        rows = np.repeat(np.arange(x.size), p + 1)
        M[rows, cols.ravel()] = vals[:, 0, :].ravel()
        D[rows, cols.ravel()] = vals[:, 1, :].ravel()
        mats.append(M)
        dmats.append(D)
        params.append(x)

    def contract(A, B, C):
        T = np.tensordot(A, cp, axes=(1, 0))                   # (Gu, nv, nw, 3)
        T = np.tensordot(B, T, axes=(1, 1))                    # (Gv, Gu, nw, 3)
        T = np.tensordot(C, T, axes=(1, 2))                    # (Gw, Gv, Gu, 3)
        return np.transpose(T, (2, 1, 0, 3))

    Tu = contract(dmats[0], mats[1], mats[2])
    Tv = contract(mats[0], dmats[1], mats[2])
    Tw = contract(mats[0], mats[1], dmats[2])
    det = np.einsum("...i,...i->...", Tu, np.cross(Tv, Tw))
    return det, tuple(params)


def sampled_min_det_j(volume, *, n_per_element: int = 5) -> float:
    """Minimum of det J over a dense grid (element corners included), for checking.

    Parameters
    ----------
    volume : Volume
    n_per_element : int >= 2, grid points per element and direction

    Returns
    -------
    float, ``>=`` :func:`min_bezier_coefficient` (Lemma 3).
    """
    det, _ = sampled_det_j(volume, n_per_element=n_per_element)
    return float(det.min())


def invalid_elements(volume, *, margin: float = 0.0) -> np.ndarray:
    """Bézier elements with a det J coefficient ``<= margin`` (paper 2, "invalid Bézier patch").

    Coefficients on the 12 edges of the volume are fixed by the boundary surfaces; an
    element counts for them only when one is negative *and* subdividing the element's
    Bernstein form (:func:`certified_min_det_j`) does not certify ``det J >= 0`` there
    (zero edge coefficients of degenerate boundary edges are allowed, as in the paper's
    Fig. 1(d)).

    Parameters
    ----------
    volume : Volume
    margin : float, absolute threshold for the coefficients off the edges

    Returns
    -------
    (n_el_u, n_el_v, n_el_w) bool array
    """
    knots, degrees, cp = _volume_data(volume)
    m = _model(knots, degrees)
    J = m.coefficients(cp).reshape(m.n_elements, -1)
    edge = m.edge_mask(np.arange(m.n_elements))
    tol = _edge_tolerance(J)
    bad = (np.where(edge, np.inf, J) <= margin).any(axis=1)
    neg = np.flatnonzero((np.where(edge, J, np.inf) < -tol).any(axis=1))
    if neg.size:
        bad[neg] |= _edge_negative(m, neg, J[neg], tol)
        rest = neg[~bad[neg]]
        if rest.size:
            lower, _ = _subdivided_bounds(J[rest].reshape((-1,) + m.coef_shape), 4, 0.0)
            bad[rest] = lower < -tol
    return bad.reshape(m.n_el)


def _split_half(c: np.ndarray, axis: int) -> np.ndarray:
    """de Casteljau subdivision at 1/2 along ``axis``: returns the halves stacked on a new axis 0."""
    c = np.moveaxis(c, axis, -1)
    n = c.shape[-1] - 1
    left = np.empty_like(c)
    right = np.empty_like(c)
    left[..., 0] = c[..., 0]
    right[..., n] = c[..., n]
    cur = c
    for k in range(1, n + 1):
        cur = 0.5 * (cur[..., :-1] + cur[..., 1:])
        left[..., k] = cur[..., 0]
        right[..., n - k] = cur[..., -1]
    return np.stack([np.moveaxis(left, -1, axis), np.moveaxis(right, -1, axis)])


def _subdivided_bounds(C: np.ndarray, depth: int, threshold: float):
    """Lower and upper bounds of Bernstein polynomials refined by subdivision.

    ``C (ne, a, b, c)``: coefficients per element.  Pieces whose smallest coefficient is
    ``<= threshold`` are split at the midpoint in all three directions (de Casteljau),
    up to ``depth`` times.  Returns ``(lower (ne,), corner_min (ne,))``: a certified lower
    bound of each polynomial, and the smallest corner value seen (an actual value).
    """
    ne = C.shape[0]
    lower = np.full(ne, np.inf)
    corner = C[:, [0, -1]][:, :, [0, -1]][:, :, :, [0, -1]].reshape(ne, -1).min(axis=1)
    owner = np.arange(ne)
    pieces = C
    for _ in range(int(depth) + 1):
        mins = pieces.reshape(pieces.shape[0], -1).min(axis=1)
        cmin = pieces[:, [0, -1]][:, :, [0, -1]][:, :, :, [0, -1]].reshape(pieces.shape[0], -1).min(axis=1)
        np.minimum.at(corner, owner, cmin)
        # certified (all coefficients above threshold), or hopeless: a corner coefficient is a
        # value of the polynomial, so a negative one proves the minimum is negative
        done = (mins > threshold) | (cmin < min(threshold, 0.0))
        np.minimum.at(lower, owner[done], mins[done])
        if _ == depth:
            np.minimum.at(lower, owner[~done], mins[~done])
            break
        pieces, owner = pieces[~done], owner[~done]
        if pieces.shape[0] == 0:
            break
        for ax in (1, 2, 3):
            pieces = _split_half(pieces, ax)                     # (2, n, ...)
            pieces = pieces.reshape((-1,) + pieces.shape[2:])
            owner = np.concatenate([owner, owner])
    return lower, corner


def _edge_lines(m: "_JacobianModel", elements: np.ndarray, J: np.ndarray):
    """Coefficient lines of det J along the volume's edges inside the given elements.

    On an edge of the volume det J restricts to a univariate Bernstein polynomial whose
    coefficients are the element coefficients along that edge.

    Returns
    -------
    lines : list of (k, n) arrays (one list entry per direction with n = 3p, 3q, 3r)
    owner : list of (k,) arrays, the position in ``elements`` of each line
    """
    eu, ev, ew = m.element_ijk(elements)
    J = J.reshape((len(elements),) + m.coef_shape)
    ends = []
    for e, ei in zip(m.ext, (eu, ev, ew)):
        ends.append([(ei == 0, 0), (ei == e.n_el - 1, -1)])
    lines, owner = [], []
    for d in range(3):
        a, b = [x for x in range(3) if x != d]
        for fa, sa in ends[a]:
            for fb, sb in ends[b]:
                sel = np.flatnonzero(fa & fb)
                if sel.size == 0:
                    continue
                idx = [slice(None)] * 3
                idx[a], idx[b] = sa, sb
                lines.append(J[sel][(slice(None),) + tuple(idx)])
                owner.append(sel)
    return lines, owner


def _edge_negative(m: "_JacobianModel", elements: np.ndarray, J: np.ndarray, tol: float, depth: int = 6):
    """(len(elements),) bool: det J restricted to a volume edge is not certified >= -tol."""
    bad = np.zeros(len(elements), dtype=bool)
    lines, owner = _edge_lines(m, elements, J)
    for L, own in zip(lines, owner):
        neg = L.min(axis=1) < -tol
        if not neg.any():
            continue
        lower, _ = _subdivided_bounds(L[neg][:, :, None, None], depth, 0.0)
        bad[own[neg][lower < -tol]] = True
    return bad


def certified_min_det_j(volume, *, depth: int = 4) -> float:
    """A lower bound of ``min det J`` tighter than :func:`min_bezier_coefficient`.

    The Bernstein form of det J on each element whose smallest coefficient is not positive
    is subdivided (de Casteljau at the midpoints, up to ``depth`` times, only pieces that
    still have a non-positive coefficient); the bound is the smallest coefficient over
    all pieces (Lemma 3 applied to the pieces).  The geometry is not changed.

    Returns
    -------
    float, ``min_bezier_coefficient(volume) <= result <= min det J``
    """
    knots, degrees, cp = _volume_data(volume)
    m = _model(knots, degrees)
    J = m.coefficients(cp)
    lower, _ = _subdivided_bounds(J, depth, 0.0)
    return float(lower.min())


def _edge_tolerance(J: np.ndarray) -> float:
    """Round-off tolerance for coefficients that are zero on degenerate edges."""
    return 1e-9 * float(np.abs(J).max()) if J.size else 0.0


def coefficients_and_gradient(volume, free, *, form: str = "bezier"):
    """det J coefficients and their exact sparse gradient w.r.t. the free control points.

    The coefficients are trilinear in control-point differences (paper 2, Eq. 3), so the
    gradient is exact; each coefficient depends on its element's control points only.

    Parameters
    ----------
    volume : Volume, control points (nu, nv, nw, 3)
    free : (nu, nv, nw) bool array, the movable control points
    form : "bezier" (rows = ``jacobian_bezier_coefficients(volume).ravel()``) or
        "bspline" (rows = ``jacobian_bspline_coefficients(volume)[0].ravel()``)

    Returns
    -------
    c : (M,) coefficients
    dc : (M, 3 * n_free) scipy.sparse.csr_array; column ``3 j + d`` is coordinate ``d``
        (x, y, z) of the ``j``-th free control point in C order (``np.argwhere(free)``).
    """
    knots, degrees, cp = _volume_data(volume)
    m = _model(knots, degrees)
    free = np.asarray(free)
    if free.shape != cp.shape[:3] or free.dtype != bool:
        raise InputError(f"free must be a bool array of shape {cp.shape[:3]}, got {free.dtype} {free.shape}")
    if form not in ("bezier", "bspline"):
        raise InputError(f"form must be 'bezier' or 'bspline', got {form!r}")
    col_of = np.full(free.size, -1, dtype=np.int64)
    fidx = np.flatnonzero(free.ravel())
    col_of[fidx] = np.arange(fidx.size)
    n_cols = 3 * fidx.size
    all_el = np.arange(m.n_elements)
    loc = m.local_control_indices(all_el)
    touched = np.flatnonzero((col_of[loc] >= 0).any(axis=1))
    J = m.coefficients(cp).reshape(m.n_elements, -1)
    S = m.n_coef_el
    if form == "bezier":
        c = J.ravel()
        nrows = c.size
    else:
        g = m.global_coefficient_index(all_el)
        c = np.empty(int(np.prod(m.global_shape)))
        c[g.ravel()] = J.ravel()
        # representative (element, s) per recomposed coefficient: the first element holding it
        flat_g = g.ravel()
        first_pos = np.full(c.size, -1, dtype=np.int64)
        first_pos[flat_g[::-1]] = np.arange(flat_g.size)[::-1]
        keep_rows = first_pos
        nrows = c.size
    if touched.size == 0 or n_cols == 0:
        return c, sp.csr_array((nrows, n_cols))
    _, G = m.coefficients(cp, touched, gradient=True)          # (nt, S, 3, L)
    cols = col_of[loc[touched]]                                 # (nt, L)
    ti, li = np.nonzero(cols >= 0)
    vals = G[ti, :, :, li]                                      # (K, S, 3)
    if form == "bezier":
        rows = (touched[ti] * S)[:, None] + np.arange(S)[None, :]           # (K, S)
    else:
        pos = (touched[ti] * S)[:, None] + np.arange(S)[None, :]            # flat (element, s)
        gi = g.ravel()[pos]
        rep = keep_rows[gi] == pos
        rows = np.where(rep, gi, -1)
    cc = 3 * cols[ti, li]
    rr = np.repeat(rows[:, :, None], 3, axis=2)
    cc = np.broadcast_to((cc[:, None, None] + np.arange(3)[None, None, :]), rr.shape)
    ok = rr >= 0
    mat = sp.coo_array((vals[ok], (rr[ok], cc[ok])), shape=(nrows, n_cols)).tocsr()
    return c, mat
