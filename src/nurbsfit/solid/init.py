"""Initial B-spline solids from six boundary surfaces (paper 2, §3.2.1).

Four ways to place the interior control points of a volume whose boundary
control points are those of the six faces:

``"coons"``
    the Coons volume of the six surfaces (Eq. 6, the Boolean sum of linear blends
    in u, v and w) evaluated at the node parameters; its value at interior node
    ``(i, j, k)`` is the interior control point.  At the Greville abscissae (the
    default) it reproduces every trilinear map exactly (so every affine box); at
    ``(i/m, j/n, k/l)`` (``parameters="uniform"``) it is the paper's literal recipe.
``"elasticity"``
    a reference cuboid, discretised by the control grid as trilinear hexahedra,
    is deformed by linear elasticity (Eq. 8; Young's modulus 1, Poisson ratio
    ``nu = 0.3``) with the boundary displacement Eq. 7 imposed; interior nodes
    follow the elastic solution (FEM, Q1 hexahedra, 2x2x2 Gauss; sparse solve).
``"poisson"``
    the same with the vector Laplace operator (Eq. 9, FEM).
``"laplace"``
    the finite-difference Laplace equation on the reference grid (Eq. 10), with the
    grid's own spacing (3-point second differences per direction): exactly Eq. 10 when
    the spacing is the same everywhere and in every direction, and exact for affine
    maps on any rectilinear grid.

The reference cuboid has the edge lengths of Fig. 4 (average distance between
the control nets of opposite faces), its nodes at the (scaled) Greville
abscissae (or uniformly spaced, ``parameters="uniform"``, as in Fig. 4), and it is
rotated onto the target's boundary by the best rigid fit
(Kabsch), which only matters for elasticity (Laplace and Poisson act per
coordinate).  With Greville nodes all three deformation methods reproduce affine
boxes exactly (the FEM patch test / linear exactness of the finite differences).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import InputError
from .boundary import BoxFaces, box_from_faces

__all__ = ["METHODS", "PARAMETERS", "initialise", "coons_net", "deformation_net", "reference_grid"]

METHODS = ("elasticity", "coons", "poisson", "laplace")


def _box(faces) -> BoxFaces:
    return faces if isinstance(faces, BoxFaces) else box_from_faces(faces)


PARAMETERS = ("greville", "uniform")


def _params01(box: BoxFaces, parameters: str = "greville"):
    """Parameters of the control-grid nodes per direction on [0, 1]."""
    if parameters == "greville":
        g = box.greville()
        return [(x - x[0]) / (x[-1] - x[0]) for x in g]
    if parameters == "uniform":
        return [np.linspace(0.0, 1.0, n) for n in box.n_control]
    raise InputError(f"parameters must be 'greville' or 'uniform', got {parameters!r}")


def _boundary_values(box: BoxFaces, a) -> np.ndarray:
    """(nu, nv, nw, 3) array holding the six faces evaluated on the parameter grid ``a`` (NaN inside)."""
    from .boundary import SIDE_AXES, SIDES

    X = np.full(box.n_control + (3,), np.nan)
    for side in SIDES:
        d = "uvw".index(side[0])
        a1, a2 = SIDE_AXES[side]
        S, T = np.meshgrid(a[a1], a[a2], indexing="ij")
        vals = box.face(side).evaluate(np.stack([S.ravel(), T.ravel()], axis=1)).reshape(S.shape + (3,))
        idx = [slice(None)] * 3
        idx[d] = 0 if side[1] == "0" else -1
        X[tuple(idx)] = vals
    return X


def coons_net(faces, *, parameters: str = "greville") -> np.ndarray:
    """Interior control points from the Coons volume (paper 2, Eq. 6).

    The Coons volume ``T = P_u + P_v + P_w - P_u P_v - P_v P_w - P_w P_u + P_u P_v P_w``
    (``P_u X = (1 - u) X(0, v, w) + u X(1, v, w)`` blends the two u-faces linearly, likewise
    v, w; the products are the edge and corner terms of Eq. 6) is evaluated at the grid
    of node parameters, and its values at the interior nodes become the interior control
    points (§3.2.1).  ``parameters="uniform"`` is the paper's choice ``(i/m, j/n, k/l)``;
    ``"greville"`` (default) evaluates at the Greville abscissae, which reproduces every
    trilinear map (so every affine box) exactly.

    Parameters
    ----------
    faces : BoxFaces or six surfaces (see :func:`~nurbsfit.solid.box_from_faces`)
    parameters : "greville" | "uniform"

    Returns
    -------
    (nu, nv, nw, 3) float array (boundary entries = the faces' control points)
    """
    box = _box(faces)
    a = _params01(box, parameters)
    X = _boundary_values(box, a)
    X[np.isnan(X)] = 0.0  # interior entries are never read by the projectors

    def P(d, Y):
        s = [1, 1, 1, 1]
        s[d] = -1
        w = a[d].reshape(s)
        lo = np.take(Y, [0], axis=d)
        hi = np.take(Y, [-1], axis=d)
        return (1.0 - w) * lo + w * hi

    Pu, Pv, Pw = (lambda Y: P(0, Y)), (lambda Y: P(1, Y)), (lambda Y: P(2, Y))
    T = (Pu(X) + Pv(X) + Pw(X) - Pu(Pv(X)) - Pv(Pw(X)) - Pw(Pu(X)) + Pu(Pv(Pw(X))))
    mask = box.boundary_mask()
    T[mask] = box.net[mask]
    return T


def reference_grid(faces, *, parameters: str = "greville") -> np.ndarray:
    """Nodes of the undeformed cuboid (paper 2, Fig. 4), axis-aligned, origin at node 0.

    Edge lengths: the average distance between the control nets of the two
    opposite faces in each direction; node ``(i, j, k)`` sits at the scaled,
    normalised Greville abscissae ``(L_u a_i, L_v b_j, L_w c_k)`` (``parameters="greville"``,
    exact for affine boxes) or uniformly (``"uniform"``, the paper's Fig. 4).

    Returns
    -------
    (nu, nv, nw, 3) float array
    """
    box = _box(faces)
    net = box.net
    L = [
        float(np.linalg.norm(net[-1] - net[0], axis=-1).mean()),
        float(np.linalg.norm(net[:, -1] - net[:, 0], axis=-1).mean()),
        float(np.linalg.norm(net[:, :, -1] - net[:, :, 0], axis=-1).mean()),
    ]
    for d in range(3):
        if not L[d] > 0:
            raise InputError(f"the two {'uvw'[d]}-faces coincide on average (distance 0); the box is flat")
    a = _params01(box, parameters)
    X = np.stack(np.meshgrid(L[0] * a[0], L[1] * a[1], L[2] * a[2], indexing="ij"), axis=-1)
    return X


# ----------------------------------------------------------------------------------------
# Q1 finite elements on a rectilinear grid

_CORNERS = np.array([(i, j, k) for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=np.int64)


def _q1_reference_gram() -> np.ndarray:
    """R[a, b, i, j] = integral over [0,1]^3 of dN_a/dx_i dN_b/dx_j (2x2x2 Gauss, exact)."""
    g = 0.5 + np.array([-1.0, 1.0]) / (2.0 * np.sqrt(3.0))
    R = np.zeros((8, 8, 3, 3))
    for x in g:
        for y in g:
            for z in g:
                q = np.array([x, y, z])
                val = np.where(_CORNERS == 1, q, 1.0 - q)  # (8, 3) 1-D factors
                sgn = np.where(_CORNERS == 1, 1.0, -1.0)
                grad = np.empty((8, 3))
                for i in range(3):
                    f = val.copy()
                    f[:, i] = sgn[:, i]
                    grad[:, i] = f.prod(axis=1)
                R += 0.125 * np.einsum("ai,bj->abij", grad, grad)
    return R


def _grid_elements(shape):
    nu, nv, nw = shape
    ei, ej, ek = np.meshgrid(np.arange(nu - 1), np.arange(nv - 1), np.arange(nw - 1), indexing="ij")
    base = np.stack([ei.ravel(), ej.ravel(), ek.ravel()], axis=1)  # (ne, 3)
    nodes = base[:, None, :] + _CORNERS[None, :, :]  # (ne, 8, 3)
    flat = (nodes[..., 0] * nv + nodes[..., 1]) * nw + nodes[..., 2]
    return base, flat


def _element_gram(X: np.ndarray):
    """Per-element G[e, a, b, i, j] = integral of dN_a/dx_i dN_b/dx_j and the node ids."""
    shape = X.shape[:3]
    base, flat = _grid_elements(shape)
    h = np.stack([np.diff(X[:, 0, 0, 0])[base[:, 0]], np.diff(X[0, :, 0, 1])[base[:, 1]],
                  np.diff(X[0, 0, :, 2])[base[:, 2]]], axis=1)  # (ne, 3)
    if np.any(h <= 0):
        raise InputError("the reference grid has empty cells (repeated Greville abscissae); "
                         "check the knot vectors of the faces")
    vol = h.prod(axis=1)
    scale = vol[:, None, None] / (h[:, :, None] * h[:, None, :])  # (ne, 3, 3)
    G = _q1_reference_gram()[None] * scale[:, None, None, :, :]
    return G, flat


def _assemble(Ke: np.ndarray, flat: np.ndarray, n_nodes: int, dofs: int) -> sp.csr_array:
    """Assemble element matrices Ke (ne, 8*dofs, 8*dofs) with node ids flat (ne, 8)."""
    ld = (flat[:, :, None] * dofs + np.arange(dofs)[None, None, :]).reshape(flat.shape[0], -1)
    rows = np.broadcast_to(ld[:, :, None], Ke.shape).ravel()
    cols = np.broadcast_to(ld[:, None, :], Ke.shape).ravel()
    N = n_nodes * dofs
    return sp.csr_array(sp.coo_array((Ke.ravel(), (rows, cols)), shape=(N, N)))


def _elasticity_matrix(X, poisson_ratio):
    nu = float(poisson_ratio)
    if not (-1.0 < nu < 0.5):
        raise InputError(f"poisson_ratio must lie in (-1, 0.5), got {poisson_ratio}; the paper uses 0.3 "
                         "(0.4 for large concave regions)")
    lam = nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    mu = 1.0 / (2.0 * (1.0 + nu))
    G, flat = _element_gram(X)
    tr = np.einsum("eabkk->eab", G)
    eye = np.eye(3)
    # K[a i, b j] = lam dN_a/dx_i dN_b/dx_j + mu dN_a/dx_j dN_b/dx_i + mu delta_ij grad N_a . grad N_b
    Ke = lam * G + mu * G.transpose(0, 1, 2, 4, 3) + mu * tr[..., None, None] * eye
    Ke = Ke.transpose(0, 1, 3, 2, 4).reshape(G.shape[0], 24, 24)
    return _assemble(Ke, flat, int(np.prod(X.shape[:3])), 3)


def _laplace_fem_matrix(X):
    G, flat = _element_gram(X)
    Ke = np.einsum("eabkk->eab", G)
    return _assemble(Ke, flat, int(np.prod(X.shape[:3])), 1)


def _laplace_fd_matrix(X):
    """Finite-difference Laplacian on the rectilinear grid (paper 2, Eq. 10 for uniform spacing)."""
    shape = X.shape[:3]
    n = int(np.prod(shape))
    idx = np.arange(n).reshape(shape)
    rows, cols, vals = [], [], []
    for d in range(3):
        x = np.moveaxis(X[..., d], d, 0)[:, 0, 0]
        hm = np.diff(x)[:-1]  # spacing to the lower neighbour of nodes 1..n-2
        hp = np.diff(x)[1:]
        c = 2.0 / (hm + hp)
        s = [1, 1, 1]
        s[d] = -1
        inner = [slice(None)] * 3
        inner[d] = slice(1, -1)
        lo = [slice(None)] * 3
        lo[d] = slice(0, -2)
        hi = [slice(None)] * 3
        hi[d] = slice(2, None)
        me = idx[tuple(inner)]
        wm = np.broadcast_to((c / hm).reshape(s), me.shape)
        wp = np.broadcast_to((c / hp).reshape(s), me.shape)
        rows += [me.ravel()] * 3
        cols += [idx[tuple(lo)].ravel(), idx[tuple(hi)].ravel(), me.ravel()]
        vals += [wm.ravel(), wp.ravel(), -(wm + wp).ravel()]
    A = sp.coo_array((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
    return sp.csr_array(-A)


def _solve_interior(K: sp.csr_array, dofs: int, interior: np.ndarray, U_b: np.ndarray, n_nodes: int):
    """Solve K u = 0 on the interior dofs with u given on the boundary; returns u (n_nodes, 3)."""
    u = np.zeros((n_nodes, 3))
    bnd = ~interior
    u[bnd] = U_b
    if dofs == 3:
        I = np.nonzero(np.repeat(interior, 3))[0]
        B = np.nonzero(np.repeat(bnd, 3))[0]
        rhs = -(K[I][:, B] @ u[bnd].ravel())
        x = spla.spsolve(sp.csc_array(K[I][:, I]), rhs)
        u[interior] = x.reshape(-1, 3)
    else:
        I = np.nonzero(interior)[0]
        B = np.nonzero(bnd)[0]
        rhs = -(K[I][:, B] @ u[bnd])
        lu = spla.splu(sp.csc_array(K[I][:, I]))
        u[interior] = lu.solve(np.ascontiguousarray(rhs))
    return u


def _kabsch(A: np.ndarray, B: np.ndarray):
    """Rotation R (det +1) and centroids minimising sum |R (a - ca) + cb - b|^2."""
    ca, cb = A.mean(axis=0), B.mean(axis=0)
    H = (A - ca).T @ (B - cb)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    D = np.diag([1.0, 1.0, d if d != 0 else 1.0])
    R = Vt.T @ D @ U.T
    return R, ca, cb


def deformation_net(faces, method: str = "elasticity", *, poisson_ratio: float = 0.3,
                    parameters: str = "greville") -> np.ndarray:
    """Control net from deforming the reference cuboid onto the faces (paper 2, Eqs. 7-10).

    Parameters
    ----------
    faces : BoxFaces or six surfaces
    method : "elasticity" (Eq. 8, FEM) | "poisson" (Eq. 9, FEM) | "laplace" (Eq. 10, finite differences)
    poisson_ratio : float in (-1, 0.5), elasticity only
    parameters : "greville" (default, exact for affine boxes) | "uniform" (the paper's
        uniformly sized elements, Fig. 4); see :func:`reference_grid`

    Returns
    -------
    (nu, nv, nw, 3) float array
    """
    box = _box(faces)
    X = reference_grid(box, parameters=parameters)
    shape = X.shape[:3]
    n = int(np.prod(shape))
    mask = box.boundary_mask().ravel()
    Y_b = box.net.reshape(-1, 3)[mask]
    # bring the target into the cuboid's frame (best rigid fit of the boundaries)
    R, cx, cy = _kabsch(X.reshape(-1, 3)[mask], Y_b)
    Yr_b = (Y_b - cy) @ R + cx  # R^T (y - cy) + cx
    Xf = X.reshape(-1, 3)
    U_b = Yr_b - Xf[mask]  # Eq. 7: boundary displacement
    if method == "elasticity":
        K, dofs = _elasticity_matrix(X, poisson_ratio), 3
    elif method == "poisson":
        K, dofs = _laplace_fem_matrix(X), 1
    elif method == "laplace":
        K, dofs = _laplace_fd_matrix(X), 1
    else:
        raise InputError(f"unknown deformation method {method!r}; choose one of 'elasticity', 'poisson', 'laplace'")
    if (~mask).sum() == 0:
        Yr = Xf + np.zeros_like(Xf)
        Yr[mask] = Yr_b
    else:
        U = _solve_interior(K, dofs, ~mask, U_b, n)
        Yr = Xf + U
    Y = (Yr - cx) @ R.T + cy
    Y = Y.reshape(shape + (3,))
    m3 = box.boundary_mask()
    Y[m3] = box.net[m3]
    return Y


def initialise(faces, method: str = "elasticity", *, poisson_ratio: float = 0.3, parameters: str = "greville",
               tol: float = 1e-6):
    """An initial B-spline solid from six boundary surfaces (paper 2, §3.2.1).

    Parameters
    ----------
    faces : MultiPatch, sequence of six surfaces, or BoxFaces
    method : "elasticity" (default, the paper's choice) | "coons" | "poisson" | "laplace"
    poisson_ratio : float, elasticity only (default 0.3; try 0.4 for large concave regions)
    parameters : "greville" (default; every method then reproduces affine boxes exactly) or
        "uniform" (the paper's literal choice: Coons evaluated at ``i/m``, uniformly sized
        reference elements)
    tol : float, relative matching tolerance passed to :func:`box_from_faces`

    Returns
    -------
    Volume whose boundary control points are those of the faces
    """
    box = faces if isinstance(faces, BoxFaces) else box_from_faces(faces, tol=tol)
    if method == "coons":
        net = coons_net(box, parameters=parameters)
    elif method in ("elasticity", "poisson", "laplace"):
        net = deformation_net(box, method, poisson_ratio=poisson_ratio, parameters=parameters)
    else:
        raise InputError(f"unknown initialisation {method!r}; choose one of {', '.join(METHODS)}")
    return box.volume_with_interior(net)
