"""Generated surfaces of any genus and any number of holes: plates with handles.

:func:`holed_plate` builds a rounded plate with ``g`` through-holes: closed, it is a closed
surface of genus ``g`` (g = 2: a "double torus", a pretzel for g = 3); open (its top sheet
only), a genus-0 surface with ``g + 1`` boundary loops (g = 2: a pair of pants); with
``punched`` holes cut into its top, a genus-``g`` surface with that many boundary loops.
These are the topologies that the cube, cylinder and torus layouts of
:mod:`nurbsfit.segment` do not cover, generated here so that the general layout can be
tested and demonstrated without a data file.

Construction: a square grid of ``resolution`` cells per unit over ``[0, 2 g + 1] x [0, 3]``
with the unit squares ``[2 i + 1, 2 i + 2] x [1, 2]`` left out (the holes), two triangles per
cell; a bottom copy; walls of ``wall_layers`` rows of quads joining the two along every
boundary loop; then ``smooth`` steps of uniform Laplacian smoothing, which rounds the
plate's edges into a smooth surface (and shrinks it a little), and optional normal noise.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError

__all__ = ["holed_plate"]


def _grid_sheet(holes: int, res: int):
    """Nodes (x, y) and triangles (counter-clockwise from +z) of the holed plate's top sheet."""
    nx, ny = (2 * holes + 1) * res, 3 * res
    keep = np.ones((nx, ny), bool)
    for i in range(holes):
        keep[(2 * i + 1) * res:(2 * i + 2) * res, res:2 * res] = False
    # round the plate's four outer corners off (a cell is dropped outside a quarter circle)
    r = res
    ci, cj = np.meshgrid(np.arange(nx) + 0.5, np.arange(ny) + 0.5, indexing="ij")
    for cx, cy in ((r, r), (nx - r, r), (r, ny - r), (nx - r, ny - r)):
        out = ((ci - cx) * np.sign(cx - nx / 2) > 0) & ((cj - cy) * np.sign(cy - ny / 2) > 0) & \
              (np.hypot(ci - cx, cj - cy) > r)
        keep &= ~out
    node = lambda i, j: i * (ny + 1) + j  # noqa: E731
    I, J = np.nonzero(keep)
    a, b, c, d = node(I, J), node(I + 1, J), node(I + 1, J + 1), node(I, J + 1)
    # chequerboard diagonals
    alt = ((I + J) % 2).astype(bool)
    t1 = np.where(alt[:, None], np.stack([a, b, c], 1), np.stack([a, b, d], 1))
    t2 = np.where(alt[:, None], np.stack([a, c, d], 1), np.stack([b, c, d], 1))
    tri = np.concatenate([t1, t2])
    used, inv = np.unique(tri.reshape(-1), return_inverse=True)
    xy = np.stack([used // (ny + 1), used % (ny + 1)], 1).astype(np.float64) / res
    return xy, inv.reshape(-1, 3)


def _boundary_half_edges(faces):
    he = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = {(int(s), int(t)) for s, t in he}
    return np.array([(s, t) for s, t in he.tolist() if (t, s) not in key], np.int64).reshape(-1, 2)


def holed_plate(holes: int = 2, *, resolution: int = 8, closed: bool = True, punched: int = 0,
                thickness: float = 0.6, wall_layers: int = 4, smooth: int = 30, noise: float = 0.0,
                seed: int = 0, name: str | None = None):
    """A rounded plate with ``holes`` through-holes, closed (genus ``holes``) or open.

    Parameters
    ----------
    holes : int
        Number of through-holes (the genus of the closed plate), ≥ 1.
    resolution : int, keyword-only
        Grid cells per unit length (the plate is ``2 holes + 1`` by 3 units); the closed plate
        with 2 holes has about ``31 resolution²`` vertices.
    closed : bool, keyword-only
        The whole plate (a closed surface of genus ``holes``), or its top sheet only (genus 0,
        ``holes + 1`` boundary loops).
    punched : int, keyword-only
        Small holes cut into the top of a closed plate (each removes the triangles around one
        grid vertex and its neighbours): genus ``holes`` with ``punched`` boundary loops.
    thickness, wall_layers, smooth : keyword-only
        Plate thickness (units), rows of wall quads, uniform Laplacian smoothing steps (λ = 0.5).
    noise : float, keyword-only
        Standard deviation of a random offset along each vertex normal (units), seeded.
    seed : int, keyword-only
        Seed of the noise and of the punched holes' places.

    Returns
    -------
    nurbsfit.mesh.TriMesh, outward-oriented when closed.
    """
    from ..mesh import TriMesh

    for nm, v, lo in (("holes", holes, 1), ("resolution", resolution, 2), ("wall_layers", wall_layers, 1),
                      ("punched", punched, 0), ("smooth", smooth, 0)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise InputError(f"holed_plate: {nm} must be an integer >= {lo}, got {v!r}", parameter=nm)
    if punched and not closed:
        raise InputError("holed_plate: punched holes need closed=True (the open plate has its loops already)",
                         parameter="punched")
    rng = np.random.default_rng(seed)
    xy, tri = _grid_sheet(int(holes), int(resolution))
    n = len(xy)
    h = 0.5 * float(thickness)
    if not closed:
        x = np.column_stack([xy, np.zeros(n)])
        f = tri
    else:
        bnd = _boundary_half_edges(tri)
        L = int(wall_layers)
        # layer 0 = top sheet, layer L = bottom sheet; the wall rows 1 .. L-1 only on boundary nodes
        bverts = np.unique(bnd.reshape(-1))
        ring_id = np.full(n, -1, np.int64)
        ring_id[bverts] = np.arange(len(bverts))
        nb = len(bverts)
        top = np.column_stack([xy, np.full(n, h)])
        bot = np.column_stack([xy, np.full(n, -h)])
        mids = [np.column_stack([xy[bverts], np.full(nb, h - 2 * h * k / L)]) for k in range(1, L)]
        x = np.concatenate([top, bot] + mids)

        def lid(k, v):
            if k == 0:
                return v
            if k == L:
                return n + v
            return 2 * n + (k - 1) * nb + ring_id[v]

        faces = [tri, tri[:, ::-1] + n]
        for s, t in bnd.tolist():
            for k in range(L):
                a0, b0, a1, b1 = lid(k, s), lid(k, t), lid(k + 1, s), lid(k + 1, t)
                # the top sheet has this half-edge s -> t; the wall runs t -> s on its top row
                faces.append(np.array([[b0, a0, a1], [b0, a1, b1]]))
        f = np.concatenate(faces)
        if punched:
            # interior top vertices away from the boundary and from each other
            from scipy.spatial import cKDTree

            tb = cKDTree(xy[bverts])
            far = np.flatnonzero(tb.query(xy)[0] > 0.45)
            picks = []
            for v in rng.permutation(far):
                if all(np.hypot(*(xy[v] - xy[p])) > 1.0 for p in picks):
                    picks.append(int(v))
                if len(picks) == punched:
                    break
            if len(picks) < punched:
                raise InputError(f"holed_plate: room for {len(picks)} punched holes only; raise holes or "
                                 "resolution", parameter="punched")
            top_f = np.arange(len(tri))
            drop = np.zeros(len(f), bool)
            for p in picks:
                near = np.flatnonzero(np.hypot(*(xy - xy[p]).T) < 0.26)
                drop[top_f[np.isin(tri, near).any(axis=1)]] = True
            f = f[~drop]
            used, inv = np.unique(f.reshape(-1), return_inverse=True)
            x, f = x[used], inv.reshape(-1, 3)
    # uniform Laplacian smoothing (boundary vertices of an open surface smoothed along themselves too)
    nv = len(x)
    from scipy.sparse import coo_array

    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    A = coo_array((np.ones(2 * len(e)), (np.concatenate([e[:, 0], e[:, 1]]), np.concatenate([e[:, 1], e[:, 0]]))),
                  shape=(nv, nv)).tocsr()
    A.data[:] = 1.0
    deg = np.asarray(A.sum(axis=1)).ravel()
    for _ in range(int(smooth)):
        x = x + 0.5 * (A @ x / deg[:, None] - x)
    if noise > 0:
        nrm = _vertex_normals(x, f)
        x = x + rng.normal(0.0, float(noise), nv)[:, None] * nrm
    nm = name or (f"holed_plate(holes={holes}{'' if closed else ', open'}"
                  f"{f', punched={punched}' if punched else ''})")
    return TriMesh(x, f, name=nm)


def _vertex_normals(x, f):
    fn = np.cross(x[f[:, 1]] - x[f[:, 0]], x[f[:, 2]] - x[f[:, 0]])
    vn = np.zeros_like(x)
    for k in range(3):
        np.add.at(vn, f[:, k], fn)
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)
