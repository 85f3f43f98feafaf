"""How far a smooth surface through a mesh's vertices stands off its flat triangles.

A triangulation of a curved surface lies inside its own vertices' smooth interpolant on convex
parts (each triangle is a chord), by the sagitta ``κ h² / 8`` of its edges.  On a coarse mesh
of a curved object this is not small: ``torus_oded`` (24 triangles around its tube) encloses
1.21 % less volume than the torus its vertices lie on.  A spline fitted to the vertices follows
that torus (RMS 0.013 % of the diagonal) and so encloses 1.22 % more than the mesh.
:func:`facet_bulge` estimates this before any fit, from the mesh alone, so that the closed
pipeline can fit points on the triangles instead of the vertices where the mesh's own facets
would decide the volume (:data:`nurbsfit.pipeline.closed.FACET_VOLUME_LIMIT`).

Method: Vlachos et al.'s point-normal (PN) triangles (2001).  They give every triangle the cubic
Bézier patch that interpolates its three vertices and their normals, the local smooth
interpolant a fit through the vertices follows.  The volume between that patch and the flat
triangle is ``A_f`` times the mean normal offset of the patch.  The ten cubic Bernstein
polynomials of a triangle all integrate to ``A_f / 10``, so this mean is the mean of the ten
control points' offsets.
- The three vertices have offset 0.
- The six edge points ``b_ij = (2 P_i + P_j - w_ij N_i) / 3``, with ``w_ij = (P_j - P_i) · N_i``,
  have offset ``-w_ij (N_i · n_f) / 3``.
- The centre point is ``E + (E - V) / 2``, with ``E`` and ``V`` the means of the six edge and
  the three corner points. Its offset is 1.5 times the edge points' mean.
- Together: ``ΔV_f = -A_f / 24 · Σ_ij w_ij (N_i · n_f)``.

On a circle of radius r cut into chords of half-angle α this is ``r α² / 3`` per unit of chord,
exactly the arc's mean bulge ``(2/3) r (1 - cos α)`` to leading order.  Measured against the
vertex fits of ``bench_closed`` (volume of the sewn STEP solid against the mesh's):
| mesh | estimate | vertex fit |
|---|---|---|
| torus_oded | 1.206 % | 1.224 % |
| duck | 0.215 % | 0.198 % |
| tooth | 0.441 % | 0.496 % |
| femur | 0.212 % | 0.377 % |

The estimate is plain numpy, with no library call. trimesh, libigl and gpytoolbox have vertex
normals, but none has a PN-triangle volume; the angle-weighted vertex normals (Thürmer and
Wüthrich), the ones that do not depend on how a fan is triangulated, are ten lines here.
"""

from __future__ import annotations

import numpy as np

__all__ = ["facet_bulge", "mesh_volume", "triangle_areas"]


def triangle_areas(vertices, faces) -> np.ndarray:
    """Area of every triangle, ``|(b - a) x (c - a)| / 2`` (the one formula the segmentation, the maps'
    quality figures and the solid's faces all use)."""
    return 0.5 * np.linalg.norm(np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]],
                                         vertices[faces[:, 2]] - vertices[faces[:, 0]]), axis=1)


def mesh_volume(vertices, faces) -> float:
    """Enclosed volume of a closed triangle mesh (divergence theorem, as trimesh's ``mesh.volume``),
    signed by the faces' orientation (positive for outward faces)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    c = v.mean(axis=0)
    a, b, d = (v[f[:, k]] - c for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, d)).sum() / 6.0)


def _angle_weighted_normals(v, f, nf):
    N = np.zeros_like(v)
    P = v[f]
    for k in range(3):
        a = P[:, (k + 1) % 3] - P[:, k]
        b = P[:, (k + 2) % 3] - P[:, k]
        ang = np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.einsum("ij,ij->i", a, b))
        np.add.at(N, f[:, k], nf * ang[:, None])
    ln = np.linalg.norm(N, axis=1)
    return N / np.where(ln > 0, ln, 1.0)[:, None]


def facet_bulge(mesh) -> dict:
    """Volume between a mesh's triangles and the smooth PN-triangle surface through its vertices.

    Parameters
    ----------
    mesh : TriMesh (closed and consistently oriented, for the relative figure)

    Returns
    -------
    dict with
    - ``volume``: the mesh's enclosed volume;
    - ``bulge``: the volume the smooth interpolant adds, positive outward along the faces'
      normals (for outward faces: the interpolant encloses more);
    - ``relative``: ``bulge / volume``, the same for either orientation (``nan`` for a zero
      volume; meaningless on an open mesh);
    - ``max_offset``: the largest mean offset of one triangle's patch from the triangle, in the
      mesh's units.
    """
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    P = v[f]
    n = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    a2 = np.linalg.norm(n, axis=1)
    nf = n / np.where(a2 > 0, a2, 1.0)[:, None]
    N = _angle_weighted_normals(v, f, nf)
    s = np.zeros(len(f))
    for i in range(3):
        Ni = N[f[:, i]]
        ni = np.einsum("ij,ij->i", Ni, nf)
        for j in range(3):
            if i != j:
                s -= np.einsum("ij,ij->i", P[:, j] - P[:, i], Ni) * ni
    # ΔV_f = A_f * (0.75 * mean of the six edge offsets) = A_f * (0.75 / 6) * Σ (-w (N.n) / 3)
    #      = A_f * Σ (-w (N.n)) / 24, A_f = a2 / 2
    mean_offset = s / 24.0
    bulge = float(np.sum(a2 / 2.0 * mean_offset))
    vol = mesh_volume(v, f)
    return {"volume": vol, "bulge": bulge, "relative": bulge / vol if vol else float("nan"),
            "max_offset": float(np.abs(mean_offset).max()) if len(f) else 0.0}
