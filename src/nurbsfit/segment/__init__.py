"""Automatic segmentation of a mesh into disk patches with four corners each (paper 1 §4, §6).

:func:`segment` gives what :func:`nurbsfit.pipeline.patches.reconstruct_patches` consumes:
a patch label per triangle (split with :func:`nurbsfit.fit.multipatch.split_by_labels`) and
the four corners of every patch (vertex ids of the input mesh, counter-clockwise seen from
the normal side, i.e. from outside for a closed mesh), plus the adjacency / ``M_conn`` as
:func:`nurbsfit.fit.find_layout` defines it and the quality of each patch's shape-preserving
map (paper 1 §2.2).

Closed genus 0: six patches in a cube layout
--------------------------------------------
(:mod:`nurbsfit.segment._cube`.)  A harmonic function ``f`` between two poles (the ends of
the first principal axis) and its harmonic conjugate ``θ`` map the surface onto a cylinder;
two caps ``{f < a}``, ``{f > b}`` and four quarters of the band between them by ``θ`` are
the six faces of a cube.  Why this method rather than normal-based polycube labelling with
graph cuts: the *topology is guaranteed by construction* — with positive edge weights the
discrete maximum principle leaves ``f`` without interior extrema, so on a sphere it has no
saddle either (Morse: #min − #saddle + #max = 2) and every level set is a single loop;
``θ`` level lines run from cap to cap without crossing.  Normal labelling needs a topology
repair whose success depends on the shape (a femur's shaft has no axis-aligned faces at
its ends, a mushroom's cap overhangs its stem).  Everything is two sparse symmetric
positive definite solves (``scipy.sparse.linalg.splu``) and a Dijkstra on the dual graph
(``scipy.sparse.csgraph``): no new dependency; libigl/gpytoolbox offer the same Laplacian
but would add a compiled wheel for ~20 lines of numpy.  The cap size makes the caps
square-like (area ≈ 1.5 (perimeter/4)², one sixth of a sphere), so long thin shapes get
small end caps and four long sides, with the aspect ratio reported.  The face labels are
cleaned (spikes, stray components) and the result is checked (six disks, four junctions
each, eight corners shared by three patches); several placements of the quarter cuts are
tried and the one with the smallest worst aspect ratio kept.

Other topologies
----------------
* **Open disk** (one boundary loop, genus 0): mapped as one patch (``nurbsfit.param``); when
  that map is too distorted (mean area distortion > ``SPLIT_AREA_DISTORTION`` = 1e5: a part of
  the surface squeezed into a corner of the square, where no knot vector reaches it — femur_sack:
  8e8; or more than ``SPLIT_SQUEEZED_SHARE`` = half of the surface area mapped to under a tenth
  of its share of the square — a closed scan with one small hole, whose body the map puts into a
  corner: the duck with a hole of 4 % of the diagonal has a mean of only 2.6e3 but 94 % of its
  area squeezed, and fitted as one patch (3,3/20,20) it missed by RMS 8.5 % / max 23 %, split into
  9 patches 0.10 % / 1.1 %; the figures, angle distortion included, are in ``info["one_patch_map"]``; angle
  distortion alone is no reason: the least-squares fit tolerates shear, and paper 1's own femur
  patches, 52–64° of mean angle distortion and area distortion up to 5e3, fit to about 1 % of the
  diagonal as one patch each, better than split)
  it is split with the same cylinder map, the boundary loop as one pole (Dirichlet for ``f``,
  natural for ``θ``) and the vertex farthest from it as the other: four quarters around the
  boundary and a cap, and rings of four (equal ``f`` intervals) until the worst aspect ratio is
  at most ``RING_ASPECT`` = 4.  A face scan (5.6°), an ear (10.8°) or a terrain (4.7°) stay one
  patch; the femur with a small hole (28°, area distortion 8e8) is split.
* **Annulus** (two loops, genus 0): the cylinder map between the two loops, four quarters.
* **Genus 1** (closed): the Abel–Jacobi map onto a flat torus from two harmonic 1-forms
  (tree–cotree generators, :mod:`nurbsfit.segment._torus`), Gauss-reduced, cut 2 × 2: four
  patches, as few as disks with four corners allow; each shares two seams with each of its two
  neighbours (``find_layout`` handles it).  Genus 1 with one hole: the same grid, shifted so
  that the hole is at the centre of its cell, and that cell (an annulus) cut in four along
  shortest edge paths from its corners to the hole (7 patches; each of the four has one free
  side on the hole).  The cuts end exactly at the corners, so five patches meet there at one
  vertex; a straight cut in the flat coordinates left a thin wedge there that face labels
  could not resolve.  Fewer is not possible with a small hole: four patches would need the
  hole at a grid vertex, which turns every cell into a pentagon.
* **Any other topology** (genus >= 2, genus 1 with two or more holes, genus 0 with three or more
  boundary loops): the general layout of :mod:`nurbsfit.segment._general` -- geodesic Voronoi
  regions (seeds added until every region is a disk, round neighbours merged), midpoints on a
  T-join of sides so that every region has an even number of corners, each region cut into quads
  along shortest interior edge paths between its corners.  More patches than the minimum (a
  generated genus-2 plate of 7.8k vertices: 17; a pair of pants of 3.3k: 4), but conforming by
  construction and independent of the vertex order; the
  figures of the partitions tried are in ``info``.  ``patches=N`` is refused there.
* **Closed genus 0, number of patches chosen** (``patches="auto"``, what ``nurbsfit surface``
  uses; the default ``patches=None`` keeps the six of the cube layout, which the solid
  needs): rings of four are added between the caps (6, 10, 14, ... patches) one at a time
  while the worst patch aspect ratio is above ``CLOSED_RING_ASPECT`` = 4 (the bound of the
  open-disk rule), at most ``MAX_CLOSED_RINGS`` = 8 rings, and only while every patch keeps
  at least ``MIN_PATCH_VERTICES`` = 50 vertices; the candidate with the smallest worst aspect
  ratio is kept (the first one at or under the bound).  Why the aspect ratio and not the
  angle distortion: the aspect ratio is what rings cure (a quarter of the band is cut
  across, its length divided), it costs no map, and it predicts the squeeze of the map; the
  angle distortion also comes from curvature that no ring removes (femur_gfx: 64° at 6
  patches, still 43° at 18 with aspect 3.6), so a rule on it would add rings without end.
  The figures of every candidate and the decision are in ``info["patch_count"]``.
* **Squeezed patches** (``patches="fit"``, what ``nurbsfit surface`` uses, and ``"auto"``): a
  protrusion inside a patch (the penguin's flippers and feet) is squeezed by the patch's map into a
  tiny part of the square (mean area distortion 3e3-3e4, single triangles 2e5; the fit then misses
  it: RMS 3.1 %, max 15 % of the diagonal), and no choice of poles or rings alone removes it (tried:
  the three principal axes, 1-3 rings).  Such a patch (mean area distortion >
  ``INSET_AREA_DISTORTION`` = 50; the well-mapped meshes stay below 7) is split by an *inset*
  (:mod:`nurbsfit.segment._inset`): a cap around the protrusion's tip and a frame of four
  four-sided patches between it and the patch's sides, so that the layout stays conforming (every
  neighbour keeps its corners, no T-junction).  Splits are greedy, worst patch first, at most
  ``MAX_INSETS``, and kept only when the layout stays valid and the worst mean area distortion (or
  the squeezed area: faces whose share of the square is below 1/100 of their share of the surface)
  falls; of the states passed, the one with the least squeezed area in all is kept.  A cut cannot always be placed (a corner whose patch holds one
  triangle there that no fan can widen, two corners sharing their only inner neighbour), so the
  ring count is chosen with the insets: ``"fit"`` tries 1, 2, ... rings (up to ``AREA_EXTRA_RINGS``
  = 2 more than the first) and takes the first whose patches are all at most 50 after insets
  (penguin: 3 rings + 3 insets = 26 patches, worst 4.8; every other mesh of bench_closed keeps its
  six, label for label, since none exceeds 50); ``"auto"`` does the same among the ring counts
  within the aspect bound.  The decision and every split are in ``info["patch_count"]`` and
  ``info["inset"]`` (in summary.json and segments.json).
  A *concentrated* squeeze is a candidate too: the mean hides a protrusion mapped into a sliver of
  an otherwise fair map (penguin patch 7, the 26-patch layout: 9 % of its area in 0.4 % of the
  square, up to 145x locally, mean 4.8; the fit bulged 3.2 % of the diagonal from the mesh there).
  The measure is the share of the patch's area mapped under 1/10 of its fair share of the square
  (:func:`_squeeze_share`, as ``pipeline.solid.CRUSHED_AREA_LIMIT`` for solid faces; faces mapped
  flat, the corner triangles, left out), above ``CONCENTRATED_SQUEEZE_SHARE`` = 0.06 (measured:
  penguin patch 7 0.090, mushroom's cap 0.23; duck, femur, tooth, tori <= 0.042).  Such patches are
  tried after the large means; a split is kept as above or when the squeeze share falls by a third.
  Penguin patch 7 is still refused: its corner where the cube corner and two earlier insets meet
  holds six faces of six patches, and any conforming split adds a patch at each of its corners (a
  *saturated* corner, said so in the record; splitting it first refuses the flipper's split there
  instead, far worse).  Such a patch gets a stretch-reweighted map in the fit instead
  (:func:`nurbsfit.fit.multipatch.fit_patches` ``reweight_squeezed``, :mod:`nurbsfit.pipeline.closed`).
* **Small holes** (``patches`` unset, "fit" or "auto"; :mod:`nurbsfit.segment._holes`): a
  boundary loop whose fan from its centroid holds at most ``HOLE_FILL_SHARE`` = 5 % of the area
  (a scanner's hole, a vent, femur_sack's end; an open scan's rim holds 77-81 %) is filled for
  the layout, the filled surface is laid out as its topology says (the closed penguin's rings
  and insets, a torus), and each hole is cut out of the patch around it with a frame of four.
  Where the surface is a disk this is done only when its one-patch map is too distorted (a
  well-shaped disk stays one patch).  The surface's own layout comes first; the framed layout is
  made where the own one breaks a layout rule (a patch under 50 vertices on a mesh of >= 2000, worst
  aspect ratio above ``RING_ASPECT``, a mean area distortion above ``INSET_AREA_DISTORTION``) or is
  the general layout of a surface whose every loop is a hole (then the framed one is made first and
  the general one only where the framed breaks a rule); the one breaking fewer rules (then less
  squeezed) is kept, a general layout losing ties when every loop is a hole (its holes are free
  sides of Voronoi regions: the tooth with three 4 % holes bulged 9 % of the diagonal on it).
  Measured (``nurbsfit segment --patches fit``): the penguin with one hole of 3 % of the diagonal 29
  patches, one of 21 vertices, aspect 5.8, a patch at mean area distortion 3e4 -> 25 patches,
  smallest 60 vertices, aspect 3.87 (one flipper patch still squeezed: its corner is held by one
  triangle); the duck with three 4 % holes 15 patches in 2 s (was the general layout in 6 s).
  Framing fails where a corner of the hole's patch is held by one triangle (the duck with five
  1 % holes, the tooth with five) or the hole is large in its patch (the femur with four 4 %
  holes): those keep the surface's own layout (the general layout, slow with many holes).
* ``patches=N`` asks for a number: 4 k + 2 (closed genus 0, k rings), 1 or 4 k + 1 (disks),
  4 k (annuli).
* After labelling, :func:`nurbsfit.fit.find_layout` is run on the patches with the corners
  found (as the poly-NURBS fit will): a layout it refuses is an error here, and its corner
  order (quarter turns) and ``M_conn`` are what :class:`Segmentation` reports.

Quality figures per patch
-------------------------
* ``aspect_ratio``: ``max(r, 1/r)``, ``r`` = (side 0 + side 2) / (side 1 + side 3), the side
  lengths measured along the boundary between consecutive corners (1 for a square-like
  patch; the square's map stretches a patch by about this much in one direction).
* ``angle_distortion``: the area-weighted mean over the triangles of the mean absolute
  change of their corner angles (degrees) in the shape-preserving map onto the unit
  square with these corners (:mod:`nurbsfit.param.quality`); ``angle_distortion_max`` the
  worst triangle.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..mesh.facets import triangle_areas
from ..errors import InputError, MeshTopologyError

__all__ = ["Segmentation", "segment", "check_segmentable", "patch_meshes", "patch_corners_local",
           "takes_general_layout"]

#: side k of a patch runs from corner k to corner k+1 (as in nurbsfit.fit.find_layout)
SIDE_NAMES = ("v0", "u1", "v1", "u0")


@dataclass(frozen=True, eq=False)
class Segmentation:
    """Disk patches with four corners each, as :func:`segment` finds them.

    Attributes
    ----------
    labels : (m,) int64, read-only
        Patch of every triangle (0 .. n_patches - 1).  Cube layout: 0-3 the four patches around
        the band (q borders q ± 1), 4 and 5 the caps; ``info["opposite"]`` pairs the opposite
        faces of the cube, [[0, 2], [1, 3], [4, 5]].
    corners : (n_patches, 4) int64, read-only
        Vertex ids (of the segmented mesh) of each patch's corners, counter-clockwise seen
        from the normal side (outside): corner k maps to (0,0), (1,0), (1,1), (0,1).
    side_neighbours : (n_patches, 4) int64, read-only
        The patch across side k (from corner k to corner k+1), -1 for a free boundary.
    m_conn : (n_patches, n_patches) int64, read-only
        Paper 1 §4: entry ij = 1 + the side index of patch i shared with patch j (the first
        one when they share several), 0 when not adjacent: the ``m_conn`` of
        :func:`nurbsfit.fit.find_layout` for these patches and corners (whose corner order,
        up to quarter turns that make u run along u across the seams, ``corners`` adopts).
    aspect_ratio, angle_distortion, angle_distortion_max : (n_patches,) float64
        See the module docstring.
    n_vertices, n_faces : (n_patches,) int64
    method : str
    notes : list of str
    info : dict
        Method details (poles, cap sizes, seconds, ...).
    """

    labels: np.ndarray
    corners: np.ndarray
    side_neighbours: np.ndarray
    m_conn: np.ndarray
    aspect_ratio: np.ndarray
    angle_distortion: np.ndarray
    angle_distortion_max: np.ndarray
    n_vertices: np.ndarray
    n_faces: np.ndarray
    method: str
    notes: list = field(default_factory=list)
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        for name, dt in (("labels", np.int64), ("corners", np.int64), ("side_neighbours", np.int64),
                         ("m_conn", np.int64), ("aspect_ratio", np.float64), ("angle_distortion", np.float64),
                         ("angle_distortion_max", np.float64), ("n_vertices", np.int64), ("n_faces", np.int64)):
            a = np.array(getattr(self, name), dtype=dt)
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def n_patches(self) -> int:
        return int(len(self.corners))

    @property
    def adjacency(self) -> list:
        """Sorted ``[i, j]`` pairs (i < j) of patches that share at least one side."""
        n = self.n_patches
        return [[i, j] for i in range(n) for j in range(i + 1, n) if self.m_conn[i, j] or self.m_conn[j, i]]

    def as_dict(self) -> dict:
        """JSON-ready dictionary (labels and corners as lists of ints)."""
        return {
            "method": self.method,
            "n_patches": self.n_patches,
            "labels": self.labels.tolist(),
            "corners": self.corners.tolist(),
            "side_names": list(SIDE_NAMES),
            "side_neighbours": self.side_neighbours.tolist(),
            "adjacency": self.adjacency,
            "m_conn": self.m_conn.tolist(),
            "patches": [
                {"patch": k, "vertices": int(self.n_vertices[k]), "faces": int(self.n_faces[k]),
                 "corners": self.corners[k].tolist(), "neighbours": self.side_neighbours[k].tolist(),
                 "aspect_ratio": float(self.aspect_ratio[k]),
                 "angle_distortion_deg": {"mean": float(self.angle_distortion[k]),
                                          "max": float(self.angle_distortion_max[k])}}
                for k in range(self.n_patches)],
            "worst": {"aspect_ratio": float(self.aspect_ratio.max()),
                      "angle_distortion_deg": float(self.angle_distortion.max()),
                      "min_vertices": int(self.n_vertices.min())},
            "notes": list(self.notes),
            "info": _jsonable(self.info),
        }


def _jsonable(v):
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    return v


def _fmt(p) -> str:
    return "(" + ", ".join(f"{float(c):.6g}" for c in p) + ")"


def check_segmentable(mesh):
    """Refuse meshes that cannot be segmented; return the topology report.

    Raises
    ------
    MeshTopologyError
        Non-manifold edges or vertices (which vertices, where), several components (how
        many, their sizes), a non-orientable surface, an empty mesh.
    """
    from ..mesh import topology

    if mesh.n_faces == 0:
        raise MeshTopologyError(f"{mesh.name}: the mesh has no triangles; give a triangle mesh")
    rep = topology(mesh)
    if len(rep.nonmanifold_edges):
        e = rep.nonmanifold_edges[:5]
        raise MeshTopologyError(
            f"{mesh.name}: {len(rep.nonmanifold_edges)} non-manifold edge(s) (shared by three or more "
            f"triangles), e.g. between vertices {', '.join(f'{a}-{b}' for a, b in e.tolist())} at "
            f"{_fmt(rep.nonmanifold_edge_positions[0])}; a segmentation needs a manifold surface: repair "
            "the mesh (remove duplicate or dangling triangles)")
    if len(rep.nonmanifold_vertices):
        v = rep.nonmanifold_vertices[:5]
        raise MeshTopologyError(
            f"{mesh.name}: {len(rep.nonmanifold_vertices)} non-manifold vertex/vertices (where separate fans "
            f"of triangles touch), e.g. vertex {', '.join(str(int(a)) for a in v)} at "
            f"{_fmt(rep.nonmanifold_vertex_positions[0])}; split these vertices or remove the touching parts")
    if rep.n_components != 1:
        sizes = sorted((int(c.faces) for c in rep.components), reverse=True)
        shown = ", ".join(str(s) for s in sizes[:8]) + (", ..." if len(sizes) > 8 else "")
        raise MeshTopologyError(
            f"{mesh.name}: the mesh has {rep.n_components} separate components (triangles: {shown}); "
            "segment one surface at a time: split it (nurbsfit.mesh.split_components) or delete the "
            "small pieces")
    return rep


def patch_meshes(mesh, seg: Segmentation):
    """The patches as separate meshes (``split_by_labels``) and their corners as local vertex ids."""
    from ..fit.multipatch import split_by_labels

    meshes = split_by_labels(mesh, seg.labels)
    return meshes, patch_corners_local(mesh, seg)


def patch_corners_local(mesh, seg: Segmentation) -> list:
    """Corners of every patch as vertex ids of the patch mesh that ``split_by_labels`` makes."""
    out = []
    f = np.asarray(mesh.faces)
    for k in range(seg.n_patches):
        used = np.unique(f[seg.labels == k].reshape(-1))
        out.append([int(np.searchsorted(used, c)) for c in seg.corners[k]])
    return out


def _measure(mesh, graph, labels, corners, method, notes, info, *, maps=None) -> Segmentation:
    """Side neighbours, M_conn, aspect ratios and the maps' angle distortion (``maps``: the map cache of
    :func:`nurbsfit.segment._inset.patch_area_distortion`, maps already made)."""
    from ..mesh import TriMesh
    from ..param import parametrize
    from ._inset import map_key
    from ._cube import aspect_ratio, side_lengths
    from ._meshgraph import patch_boundary

    x = np.asarray(mesh.vertices)
    f = np.asarray(mesh.faces)
    n = len(corners)
    corners = np.array(corners, np.int64)
    # the layout the poly-NURBS fit builds from these patches (nurbsfit.fit.find_layout): its
    # corner order (quarter turns so that u runs along u across the seams) and M_conn are adopted
    from ..fit.multipatch import split_by_labels
    from ..fit import find_layout

    meshes = split_by_labels(mesh, labels)
    useds = [np.unique(f[labels == k].reshape(-1)) for k in range(n)]
    loc = [[int(np.searchsorted(useds[k], c)) for c in corners[k]] for k in range(n)]
    try:
        lay = find_layout(meshes, corners=loc)
    except MeshTopologyError as exc:
        raise MeshTopologyError(f"{mesh.name}: the patches found are not a valid patch layout ({exc}); "
                                "please report this mesh") from None
    corners = np.array([useds[k][lay.corners[k]] for k in range(n)], np.int64)
    notes.extend(lay.notes)
    sn = np.full((n, 4), -1, np.int64)
    ar = np.zeros(n)
    ad = np.zeros(n)
    adm = np.zeros(n)
    nv = np.zeros(n, np.int64)
    nf = np.zeros(n, np.int64)
    for k in range(n):
        loop, nl = patch_boundary(graph, labels, k)[0]
        pos = {int(v): i for i, v in enumerate(loop)}
        for s in range(4):
            i0 = pos[int(corners[k][s])]
            i1 = pos[int(corners[k][(s + 1) % 4])]
            cnt = (i1 - i0) % len(loop) or len(loop)
            vals = nl[(i0 + np.arange(cnt)) % len(loop)]
            u, c = np.unique(vals, return_counts=True)
            sn[k, s] = int(u[np.argmax(c)])
        ar[k] = aspect_ratio(side_lengths(x, graph, labels, k, corners[k]))
        fk = f[labels == k]
        used, inv = np.unique(fk.reshape(-1), return_inverse=True)
        sub = TriMesh(x[used], inv.reshape(-1, 3), name=f"{mesh.name}[patch {k}]")
        loc = [int(np.searchsorted(used, c)) for c in corners[k]]
        q = (maps or {}).get(map_key(f, labels, k, corners[k]))
        if q is None:
            q = parametrize(sub, corners=np.array(loc)).quality
        ad[k] = q.angle_distortion_mean
        adm[k] = q.angle_distortion_max
        nv[k] = len(used)
        nf[k] = len(fk)
    m_conn = np.asarray(lay.m_conn, np.int64)
    return Segmentation(labels=labels, corners=np.asarray(corners, np.int64), side_neighbours=sn, m_conn=m_conn,
                        aspect_ratio=ar, angle_distortion=ad, angle_distortion_max=adm, n_vertices=nv,
                        n_faces=nf, method=method, notes=notes, info=info)


#: a disk is split when the mean area distortion of its one-patch map (max(r, 1/r) of the triangle
#: area shares) exceeds this; see the module docstring for why the angle distortion is not a reason
SPLIT_AREA_DISTORTION = 1e5
#: ... or when more than this share of its surface area is mapped to under 1/10 of its fair share of
#: the square (the bulk of the surface squeezed: a closed scan with one small hole, whose map puts the
#: whole body into a corner; the mean is dominated by a few extreme triangles and misses it).
#: Measured (one-patch maps): face 0.000, terrain 0.000, ear 0.010, femur4 patches 0.07-0.33 (they
#: fit to about 1 % as one patch); the duck with a hole of 1-10 % of the diagonal 0.85-0.97 (a fixed
#: 3,3/20,20 fit as one patch: RMS 5.4-12 %, max 19-30 % of the diagonal), femur_sack 0.80, the
#: femur with a hole 0.80-0.92, the tooth with a hole of 2 % 0.86
SPLIT_SQUEEZED_SHARE = 0.5


def one_patch_map_too_distorted(mesh, param, share: float | None = None) -> str | None:
    """Why the one-patch map ``param`` of the disk ``mesh`` is too distorted to fit (the rule of
    ``SPLIT_AREA_DISTORTION`` and ``SPLIT_SQUEEZED_SHARE``), or None when it is fine; ``share``: its
    :func:`squeezed_share` when the caller has it already."""
    q = param.quality
    if q.area_distortion_mean > SPLIT_AREA_DISTORTION:
        return (f"the one-patch map of this disk is too distorted (area distortion mean "
                f"{q.area_distortion_mean:.3g} > {SPLIT_AREA_DISTORTION:g}: part of the surface is squeezed "
                "into a corner of the square)")
    share = squeezed_share(mesh, param) if share is None else share
    if share > SPLIT_SQUEEZED_SHARE:
        return (f"the one-patch map of this disk is too distorted ({100 * share:.0f} % of the surface area "
                f"mapped to under a tenth of its share of the square, > {100 * SPLIT_SQUEEZED_SHARE:.0f} %: the "
                "bulk of the surface is squeezed into part of the square, e.g. a closed scan with one small hole)")
    return None


def squeezed_share(mesh, param) -> float:
    """Share of the surface area that the map ``param`` puts under a tenth of its fair share of the square."""
    from ..param.quality import area_share_ratios, share_below

    pm = param.mesh if getattr(param, "mesh", None) is not None else mesh
    if pm is None:
        return 0.0
    a3, ratio = area_share_ratios(pm.vertices, pm.faces, param.uv)
    return 0.0 if ratio is None else float(share_below(a3, ratio, 0.1))


def _RINGS(extra):
    """Patch counts 4 k + extra for k = 1 .. 25 rings."""
    return tuple(4 * k + extra for k in range(1, 26))


#: a split disk gets rings until its worst aspect ratio is at most this (at most MAX_RINGS rings)
RING_ASPECT = 4.0
MAX_RINGS = 8

#: ``patches="auto"`` on a closed genus-0 surface: rings while the worst aspect ratio is above this ...
CLOSED_RING_ASPECT = RING_ASPECT
#: ... at most this many rings (4 * 8 + 2 = 34 patches) ...
MAX_CLOSED_RINGS = 8
#: ... and only while every patch keeps at least this many vertices
MIN_PATCH_VERTICES = 50


def _closed_auto(mesh, graph, seed, notes, *, aspect_bound=None, maps=None):
    """Rings of a closed genus-0 surface chosen by the worst aspect ratio, insets for squeezed patches.

    ``patches="auto"`` (module docstring): ring counts 1, 2, ... are tried; a candidate whose worst
    aspect ratio is at most ``aspect_bound`` (default ``CLOSED_RING_ASPECT``; ``patches="fit"``:
    infinite, rings only for the area distortion) gets its squeezed patches split by insets
    (:func:`_inset_squeezed`) and is taken when no patch is left above ``INSET_AREA_DISTORTION``;
    otherwise rings go on (at most ``AREA_EXTRA_RINGS`` beyond the first candidate within the
    aspect bound), and the candidate with the smallest worst mean area distortion is kept.
    """
    from ._cube import _worst_aspect, cube_segmentation

    bound = CLOSED_RING_ASPECT if aspect_bound is None else float(aspect_bound)
    x = np.asarray(mesh.vertices)
    f = np.asarray(mesh.faces)
    tried = []
    best = None          # (worst aspect, rings, labels, corners, info): the aspect rule's choice
    best_area = None     # (worst area distortion, rings, labels, corners, info, inset record, aspect)
    first_ok = None      # rings of the first candidate within the aspect bound
    stop = f"rings {MAX_CLOSED_RINGS} reached (the cap)"
    ratios = (1.5, 2.5)
    cache = {}           # the harmonic map is the same for every ring count
    for rings in range(1, MAX_CLOSED_RINGS + 1):
        try:
            try:
                # the cap shape of the six-patch layout (the caps do not change with the rings), every
                # quarter placement; then (if none is valid) every cap shape
                labels, corners, info = cube_segmentation(mesh, graph, seed=seed, rings=rings, ratios=ratios,
                                                          cache=cache)
            except MeshTopologyError:
                if len(ratios) == 2:
                    raise
                labels, corners, info = cube_segmentation(mesh, graph, seed=seed, rings=rings, cache=cache)
        except MeshTopologyError as exc:
            if best is None:
                raise
            tried.append({"patches": 4 * rings + 2, "failed": str(exc)[:200]})
            stop = f"{4 * rings + 2} patches could not be cut"
            break
        ar = float(_worst_aspect(x, graph, labels, corners))
        nv = min(len(np.unique(f[labels == k].reshape(-1))) for k in range(4 * rings + 2))
        tried.append({"patches": 4 * rings + 2, "worst_aspect_ratio": ar, "min_vertices": int(nv)})
        if nv < MIN_PATCH_VERTICES and best is not None:
            stop = f"{4 * rings + 2} patches would leave a patch with {nv} < {MIN_PATCH_VERTICES} vertices"
            break
        if best is None or ar < best[0]:
            best = (ar, rings, labels, corners, info)
        if rings == 1:
            ratios = (info["choice"][0],)
        if ar <= bound:
            first_ok = rings if first_ok is None else first_ok
            lab_i, cor_i, inset = _inset_squeezed(mesh, graph, labels, corners, [], maps=maps)
            worst = max(inset["area_distortion_mean_after"])
            tried[-1].update(worst_area_distortion_mean=worst, inset_splits=inset["splits"],
                             patches_after_insets=len(cor_i))
            if best_area is None or worst < best_area[0]:
                best_area = (worst, rings, lab_i, cor_i, info, inset, ar)
            if worst <= INSET_AREA_DISTORTION:
                stop = ((f"worst aspect ratio {ar:.3g} <= {bound:g}, " if np.isfinite(bound) else "")
                        + f"worst mean area distortion {worst:.3g} <= {INSET_AREA_DISTORTION:g}")
                break
            if rings >= first_ok + AREA_EXTRA_RINGS:
                stop = (f"worst mean area distortion still {best_area[0]:.3g} > {INSET_AREA_DISTORTION:g} after "
                        f"{AREA_EXTRA_RINGS} more ring(s)")
                break
    if best_area is not None:
        worst, rings, labels, corners, info, inset, ar = best_area
    else:
        ar, rings, labels, corners, info = best
        labels, corners, inset = _inset_squeezed(mesh, graph, labels, corners, [], maps=maps)
        worst = max(inset["area_distortion_mean_after"])
    if inset["splits"]:
        ar = float(_worst_aspect(x, graph, labels, corners))
    within = f" the worst aspect ratio > {bound:g} or" if np.isfinite(bound) else ""
    rule = (f"rings of four between the caps (6, 10, 14, ... patches) while{within} (after inset splits of the "
            f"squeezed patches) the worst mean area distortion > {INSET_AREA_DISTORTION:g}, at most "
            f"{MAX_CLOSED_RINGS} rings and {AREA_EXTRA_RINGS} more for the area, every patch >= "
            f"{MIN_PATCH_VERTICES} vertices; kept: the smallest worst area distortion among those within the "
            "aspect bound, else the smallest worst aspect ratio")
    n_p = len(corners)
    decision = (f"{n_p} patches ({rings} ring(s)" + (f", {inset['splits']} inset split(s)" if inset["splits"] else "")
                + f"): worst aspect ratio {ar:.3g}, worst mean area distortion {worst:.3g}; stopped: {stop}")
    notes.append(f"number of patches chosen: {decision}")
    if inset["tried"]:
        notes.append(f"squeezed patches: {inset['splits']} inset split(s) of {len(inset['tried'])} tried; worst "
                     f"mean area distortion {max(inset['area_distortion_mean_before']):.3g} -> {worst:.3g}")
    info = dict(info)
    info["patch_count"] = {"rule": rule, "tried": tried, "decision": decision, "patches": n_p, "rings": rings,
                           "inset_splits": inset["splits"]}
    info["inset"] = inset
    return labels, corners, info, rings


#: ``patches="auto"``: a patch whose map's mean area distortion exceeds this is split by an inset
#: (:mod:`nurbsfit.segment._inset`: a cap around the squeezed protrusion and a frame of four) ...
INSET_AREA_DISTORTION = 50.0
#: ... at most this many times (each split adds four patches); rings go on for the area distortion at
#: most this many beyond the first ring count within the aspect bound
MAX_INSETS = 6
AREA_EXTRA_RINGS = 2


#: ... or when the squeezed area (faces whose share of the square is below 1/100 of their share of the
#: surface) falls to this fraction
SQUEEZE_GAIN = 0.67


#: ... or when its map puts more than this share of the patch's surface area under 1/10 of its fair share
#: of the square (a *concentrated* squeeze: the mean hides it; the same measure as
#: ``pipeline.solid.CRUSHED_AREA_LIMIT`` for solid faces, with its 1/10).  Faces mapped to (almost) no
#: area (ratio < ``FLAT_RATIO``: a corner triangle whose three vertices lie on the square's sides) are
#: not counted: they are the corners' shape, not a squeezed protrusion.  Measured (patches="fit"):
#: penguin patch 7 (a protrusion, 9 % of its area in 0.4 % of the square, mean 4.8) 0.087; every
#: other patch of penguin, duck, femur, tooth <= 0.045
CONCENTRATED_SQUEEZE_SHARE = 0.06
FLAT_RATIO = 1e-3


def _squeeze_share(x, f, labels, k, ratio) -> float:
    """Share of patch ``k``'s surface area mapped below 1/10 of its fair share (flat corner faces left out)."""
    from ..param.quality import share_below

    fk = f[labels == k]
    a3 = triangle_areas(x, fk)
    return share_below(a3, ratio, 0.1, FLAT_RATIO)


def _squeezed_area(x, f, labels, patches, dists) -> float:
    """Surface area of the faces of ``patches`` squeezed by their maps (ratio < 1e-2, see ``_inset``)."""
    tot = 0.0
    for k in patches:
        fk = f[labels == k]
        a3 = triangle_areas(x, fk)
        tot += float(a3[dists[k][4] < 1e-2].sum())
    return tot


def _layout_ok(mesh, labels, corners) -> bool:
    from ..fit import find_layout
    from ..fit.multipatch import split_by_labels

    f = np.asarray(mesh.faces)
    n = len(corners)
    try:
        meshes = split_by_labels(mesh, labels)
        loc = [[int(np.searchsorted(np.unique(f[labels == k].reshape(-1)), c)) for c in corners[k]] for k in range(n)]
        find_layout(meshes, corners=loc)
    except MeshTopologyError:
        return False
    return True


def _inset_squeezed(mesh, graph, labels, corners, notes, *, maps=None):
    """Split the patches whose map squeezes a protrusion (mean area distortion > ``INSET_AREA_DISTORTION``).

    The worst patch first, one inset at a time (:func:`nurbsfit.segment._inset.inset_split`);
    a split is kept when the layout stays valid (disks, four corners each, ``find_layout``
    accepts it), every new patch keeps ``MIN_PATCH_VERTICES`` vertices and the worst new mean
    area distortion is below the split patch's.  Returns ``(labels, corners, record)``.
    """
    from ._cube import checked_corners
    from ._inset import inset_split, patch_area_distortion

    x = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces)
    labels = np.asarray(labels, np.int64)
    corners = [list(map(int, c)) for c in corners]
    n = len(corners)
    dist = {k: patch_area_distortion(x, f, labels, k, corners[k], cache=maps) for k in range(n)}
    before = [dist[k][0] for k in range(n)]
    tried, failed, splits = [], set(), 0
    # the state with the least squeezed area in all (a split kept for the squeezed area of its patch
    # may leave a patch that cannot be split further: then the splits after that state are undone)

    def squeezed_total():
        return _squeezed_area(x, f, labels, range(n), dist)

    best = (squeezed_total(), labels, corners, dict(dist), 0)
    share = {}

    def squeeze_share(j):
        key = (j, id(dist[j]))
        if key not in share:
            share[key] = _squeeze_share(x, f, labels, j, dist[j][4])
        return share[key]

    def squeezed(j):
        return dist[j][0] > INSET_AREA_DISTORTION or squeeze_share(j) > CONCENTRATED_SQUEEZE_SHARE

    while splits < MAX_INSETS:
        cand = [k for k in range(n) if k not in failed and squeezed(k)]
        if not cand:
            break
        # the largest mean first; a concentrated squeeze (mean below the bound) after those
        k = max(cand, key=lambda j: (dist[j][0] > INSET_AREA_DISTORTION, dist[j][0], squeeze_share(j)))
        rec = {"patch": int(k), "area_distortion_mean": round(dist[k][0], 4),
               "squeeze_share": round(squeeze_share(k), 4)}
        tried.append(rec)
        new_ids = [n, n + 1, n + 2, n + 3]
        lab2, why = inset_split(x, graph, labels, k, corners[k], new_ids, uv=dist[k][3], ratio=dist[k][4],
                                 min_vertices=MIN_PATCH_VERTICES + 10)
        if lab2 is not None:
            cor2, problems = checked_corners(graph, lab2, n + 4)
            if problems:
                lab2, why = None, "; ".join(problems)[:160]
        if lab2 is not None:
            nv = [len(np.unique(f[lab2 == j].reshape(-1))) for j in [k] + new_ids]
            if min(nv) < MIN_PATCH_VERTICES:
                lab2, why = None, f"a new patch would have {min(nv)} < {MIN_PATCH_VERTICES} vertices"
        if lab2 is not None:
            new = {j: patch_area_distortion(x, f, lab2, j, cor2[j], cache=maps) for j in [k] + new_ids}
            worst = max(d[0] for d in new.values())
            rec["new_area_distortion_mean"] = [round(new[j][0], 4) for j in [k] + new_ids]
            # a gain: a smaller worst mean area distortion, or (a patch with two protrusions: the cap
            # takes one, a frame patch keeps the other and is split next) a third less squeezed area
            sq_old = _squeezed_area(x, f, labels, [k], {k: dist[k]})
            sq_new = _squeezed_area(x, f, lab2, [k] + new_ids, new)
            rec["squeezed_area"] = [round(sq_old, 6), round(sq_new, 6)]
            sh_old = squeeze_share(k)
            sh_new = max(_squeeze_share(x, f, lab2, j, new[j][4]) for j in [k] + new_ids)
            rec["squeeze_share_new"] = round(sh_new, 4)
            if worst >= dist[k][0] and not sq_new <= SQUEEZE_GAIN * sq_old and not sh_new <= SQUEEZE_GAIN * sh_old:
                lab2, why = None, (f"no gain (worst new mean area distortion {worst:.3g}, squeezed area "
                                   f"{sq_old:.3g} -> {sq_new:.3g})")
            elif not _layout_ok(mesh, lab2, cor2):
                lab2, why = None, "the layout would not be valid"
        if lab2 is None:
            rec["rejected"] = why
            failed.add(k)
            continue
        rec["new_patches"] = [int(k)] + new_ids
        # a neighbour that gave a corner fan to the split patch has a new map
        grew = sorted(set(np.unique(labels[lab2 != labels]).tolist()) - {int(k)})
        if grew:
            rec["neighbours_changed"] = grew
        labels, corners = lab2, [list(map(int, c)) for c in cor2]
        dist.update(new)
        for j in grew:
            dist[j] = patch_area_distortion(x, f, labels, j, corners[j], cache=maps)
            failed.discard(j)          # a changed patch may split now
        n += 4
        splits += 1
        sq = squeezed_total()
        if sq < best[0]:
            best = (sq, labels, corners, dict(dist), splits)
    if best[4] < splits:
        tried.append({"undone": f"the last {splits - best[4]} split(s): the squeezed area was smallest "
                                f"({best[0]:.3g}) after {best[4]}"})
        _, labels, corners, dist, splits = best
        n = len(corners)
    record = {"rule": f"split a patch whose mean area distortion > {INSET_AREA_DISTORTION:g} into a cap around "
                      f"the squeezed protrusion and a frame of four (at most {MAX_INSETS} splits, each patch >= "
                      f"{MIN_PATCH_VERTICES} vertices, kept only if the worst new mean area distortion or the squeezed area "
                      f"falls; the state with the least squeezed area kept)",
              "area_distortion_mean_before": [round(a, 4) for a in before],
              "area_distortion_mean_after": [round(dist[k][0], 4) for k in range(n)],
              "tried": tried, "splits": splits}
    return labels, np.array(corners, np.int64), record


def _annulus(mesh, graph, loops, notes, seed):
    """Four patches around an annulus; rings of four while the quarters are long (worst aspect ratio above
    ``RING_ASPECT``: two small holes in a closed scan give a tube whose quarters run from hole to hole,
    e.g. the duck with two holes of 1 % of the diagonal: 114 with one ring, 4.2 with two); the general
    layout where no ring count can be cut."""
    from ._cube import _worst_aspect, cylinder_segmentation

    x = np.asarray(mesh.vertices)
    what = "four patches around the annulus"
    try:
        best = cylinder_segmentation(mesh, graph, loops[0], loops[1], caps=(False, False), what=what, rings=1)
    except MeshTopologyError as exc:
        from ._general import general_segmentation

        notes.append(f"the annulus' cylinder map could not be cut ({exc}); the general layout instead")
        return general_segmentation(mesh, graph, seed=seed, genus=0, n_loops=2)
    ar = _worst_aspect(x, graph, best[0], best[1])
    tried = [(1, float(ar))]
    for rings in range(2, MAX_RINGS + 1):
        if ar <= RING_ASPECT:
            break
        try:
            cand = cylinder_segmentation(mesh, graph, loops[0], loops[1], caps=(False, False), what=what,
                                         rings=rings)
        except MeshTopologyError:
            tried.append((rings, None))
            break
        a = _worst_aspect(x, graph, cand[0], cand[1])
        tried.append((rings, float(a)))
        if a < ar:
            best, ar = cand, a
    if len(tried) > 1:
        notes.append("annulus rings (worst aspect ratio): " + ", ".join(
            f"{r}: {'not cut' if a is None else f'{a:.3g}'}" for r, a in tried))
    # a small hole in a big disk: the quarters meet at the hole and can be slivers (the face with a
    # 2 % hole: 12 and 28 of 2199 vertices); then the general layout, when it keeps the rules
    from ._general import MAX_ASPECT, MIN_VERTICES, general_segmentation

    f = np.asarray(mesh.faces)
    smallest = min(len(np.unique(f[best[0] == k])) for k in range(len(best[1])))
    if mesh.n_vertices >= 2000 and smallest < MIN_VERTICES:
        try:
            gen = general_segmentation(mesh, graph, seed=seed, genus=0, n_loops=2)
        except MeshTopologyError as exc:
            notes.append(f"annulus patch of {smallest} vertices; the general layout failed too ({exc})")
            return best
        if gen[2]["smallest_patch_vertices"] >= MIN_VERTICES and gen[2]["worst_aspect_ratio"] <= MAX_ASPECT:
            notes.append(f"the annulus' cylinder map left a patch of {smallest} vertices; the general layout instead")
            return gen
    return best


def _allowed(mesh, patches, allowed, what):
    if patches is not None and int(patches) not in allowed:
        shown = ", ".join(str(a) for a in allowed[:6]) + (", ..." if len(allowed) > 6 else "")
        raise InputError(f"{mesh.name}: {what}; {patches} is not a supported number for patches: leave patches "
                         f"unset or give one of {shown}", parameter="patches")


def _oriented_loops(mesh):
    from ..mesh import boundary_loops

    return boundary_loops(mesh)


def _disk(mesh, graph, rep, patches, notes):
    """One patch, or five when the one-patch map is too distorted (or ``patches == 5``)."""
    from ..param import parametrize
    from ._cube import cylinder_segmentation, disk_poles

    par = parametrize(mesh)
    q = par.quality
    share = squeezed_share(mesh, par)
    too = one_patch_map_too_distorted(mesh, par, share) is not None
    one = {"angle_distortion_mean_deg": float(q.angle_distortion_mean),
           "angle_distortion_max_deg": float(q.angle_distortion_max),
           "area_distortion_mean": float(q.area_distortion_mean), "area_distortion_max": float(q.area_distortion_max),
           "squeezed_area_share": share,
           "split_if": (f"area distortion mean > {SPLIT_AREA_DISTORTION:g} or squeezed area share > "
                        f"{SPLIT_SQUEEZED_SHARE:g}")}
    split = too if patches is None else patches != 1
    one["decision"] = ("split" if split else "one patch") + (" (asked)" if patches is not None else "")
    notes.append(f"one-patch map: angle distortion mean {q.angle_distortion_mean:.3g} deg, area distortion mean "
                 f"{q.area_distortion_mean:.3g}, {100 * share:.0f} % of the area squeezed to under a tenth "
                 f"-> {one['decision']}")
    if not split:
        # (parametrize may have split collapsing boundary triangles; its corners are input vertex ids)
        labels = np.zeros(mesh.n_faces, np.int64)
        return labels, np.asarray(par.corners, np.int64)[None, :], {"one_patch_map": one}, \
            "disk (one patch, shape-preserving map)"
    from ._cube import _worst_aspect

    loop = _oriented_loops(mesh)[0]
    N = disk_poles(mesh, graph, loop)
    what = "patches (rings of four around the boundary and a cap)"
    if patches is not None and patches != 1:
        rings = (int(patches) - 1) // 4
        labels, corners, info = cylinder_segmentation(mesh, graph, loop, [N], caps=(False, True), what=what,
                                                      rings=rings)
    else:
        # rings until the worst aspect ratio is at most RING_ASPECT (the long quarters of a deep
        # sack are cut across; each ring divides their length)
        labels, corners, info = cylinder_segmentation(mesh, graph, loop, [N], caps=(False, True), what=what)
        ar = _worst_aspect(np.asarray(mesh.vertices), graph, labels, corners)
        one["aspect_ratio_one_ring"] = float(ar)
        if ar > RING_ASPECT:
            rings = int(min(MAX_RINGS, np.ceil(ar / RING_ASPECT)))
            try:
                labels, corners, info = cylinder_segmentation(mesh, graph, loop, [N], caps=(False, True), what=what,
                                                              rings=rings, only=info["choice"])
            except MeshTopologyError as exc:
                notes.append(f"{rings} rings failed ({exc}); kept one ring")
    info["one_patch_map"] = one
    rings = info.get("rings", 1)
    method = (f"disk split (harmonic cylinder map from the boundary to a cap: {rings} ring(s) of four and a cap, "
              f"{4 * rings + 1} patches)")
    if patches is None:
        labels, corners, info, method = _with_insets(mesh, graph, labels, corners, info, method, notes)
    return labels, corners, info, method


def _with_insets(mesh, graph, labels, corners, info, method, notes):
    """The layout with its squeezed patches split by insets (:func:`_inset_squeezed`), as the closed
    genus-0 layout does: the rings of a split disk or annulus squeeze a protrusion (a closed scan with a
    hole whose flippers or feet stick out, e.g. the penguin with one hole of 3 % of the diagonal) as
    much as the cube layout's caps do."""
    lab_i, cor_i, inset = _inset_squeezed(mesh, graph, labels, corners, notes)
    info = dict(info)
    info["insets"] = inset
    if not inset["splits"]:
        return labels, corners, info, method
    return lab_i, cor_i, info, (method + f", {inset['splits']} squeezed patch(es) split into a cap and a frame of "
                                f"four ({len(cor_i)} patches)")


def _layout(mesh, graph, rep, patches, mode, seed, notes, maps):
    """Labels, corners, info and method of the layout for this topology (:func:`segment`'s cases)."""
    n_b = len(rep.boundary_loops)
    genus = rep.genus
    auto = mode is not None
    if n_b == 0 and genus == 0:
        _allowed(mesh, patches, _RINGS(2), "a closed genus-0 surface is cut into six pieces (a cube layout), or "
                 "4 k + 2 (k rings of four between two caps)")
        from ._cube import cube_segmentation

        if auto:
            labels, corners, info, rings = _closed_auto(mesh, graph, seed, notes,
                                                        aspect_bound=np.inf if mode == "fit" else None, maps=maps)
        else:
            rings = 1 if patches is None else (int(patches) - 2) // 4
            labels, corners, info = cube_segmentation(mesh, graph, seed=seed, rings=rings)
        method = ("cube (harmonic cylinder map, 6 patches)" if rings == 1 else
                  f"harmonic cylinder map, two caps and {rings} rings of four ({4 * rings + 2} patches)")
        if len(corners) != 4 * rings + 2:
            n_in = (len(corners) - 4 * rings - 2) // 4
            method = (f"harmonic cylinder map, two caps and {rings} ring(s) of four, {n_in} squeezed patch(es) "
                      f"split into a cap and a frame of four ({len(corners)} patches)")
    elif n_b == 1 and genus == 0:
        _allowed(mesh, patches, (1,) + _RINGS(1), "a disk stays one piece or is cut into 4 k + 1 (k rings of "
                 "four from its boundary, and a cap)")
        labels, corners, info, method = _disk(mesh, graph, rep, patches, notes)
    elif n_b == 2 and genus == 0:
        _allowed(mesh, patches, _RINGS(0), "an annulus is cut into 4 k pieces (k rings of four)")
        from ._cube import cylinder_segmentation

        loops = _oriented_loops(mesh)
        if patches is not None:
            labels, corners, info = cylinder_segmentation(mesh, graph, loops[0], loops[1], caps=(False, False),
                                                          what="four patches around the annulus",
                                                          rings=int(patches) // 4)
        else:
            labels, corners, info = _annulus(mesh, graph, loops, notes, seed)
        method = (f"annulus (harmonic cylinder map between the two boundary loops, {len(corners)} patches)"
                  if "regions" not in info else
                  f"general (geodesic Voronoi regions cut into quads: {info['regions']} regions, {len(corners)} "
                  "patches; the annulus' cylinder map not used, see the notes)")
        if patches is None and "regions" not in info:
            labels, corners, info, method = _with_insets(mesh, graph, labels, corners, info, method, notes)
    elif not takes_general_layout(genus, n_b):      # genus 1, closed or with one hole
        from ._torus import torus_segmentation

        _allowed(mesh, patches, (4,) if n_b == 0 else (7,),
                 "a closed genus-1 surface is cut into 4 pieces (2 x 2)" if n_b == 0 else
                 "a genus-1 surface with one hole is cut into 7 pieces (2 x 2, the one with the hole in 4)")
        labels, corners, info = torus_segmentation(mesh, graph, hole=_oriented_loops(mesh)[0] if n_b else None)
        method = ("torus (harmonic 1-forms, 2 x 2 patches)" if n_b == 0 else
                  "torus with a hole (harmonic 1-forms, 2 x 2 patches, the one with the hole cut in 4)")
    else:
        from ._general import general_segmentation

        if patches is not None:
            raise InputError(f"{mesh.name}: a surface of genus {genus} with {n_b} boundary loop(s) is cut by the "
                             "general layout (Voronoi regions cut into quads), whose number of patches follows from "
                             f"the shape; {patches} cannot be asked for: leave patches out", parameter="patches")
        labels, corners, info = general_segmentation(mesh, graph, seed=seed, genus=genus, n_loops=n_b)
        method = (f"general (geodesic Voronoi regions cut into quads: {info['regions']} regions, "
                  f"{len(corners)} patches)")
    return labels, corners, info, method


def _layout_quality(mesh, graph, labels, corners, maps):
    """``(rules broken, worst mean area distortion, what)`` of a layout: a patch under
    ``MIN_PATCH_VERTICES`` vertices on a mesh of >= 2000, a worst aspect ratio above ``RING_ASPECT``,
    a patch whose map's mean area distortion is above ``INSET_AREA_DISTORTION`` (squeezed)."""
    from ._cube import _worst_aspect
    from ._inset import patch_area_distortion

    x = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces)
    n = len(corners)
    nv = min(len(np.unique(f[labels == k].reshape(-1))) for k in range(n))
    ar = float(_worst_aspect(x, graph, labels, corners))
    ad = max(patch_area_distortion(x, f, labels, k, corners[k], cache=maps)[0] for k in range(n))
    broken = [w for w, bad in ((f"a patch of {nv} vertices", mesh.n_vertices >= 2000 and nv < MIN_PATCH_VERTICES),
                               (f"aspect ratio {ar:.3g}", ar > RING_ASPECT),
                               (f"mean area distortion {ad:.3g}", ad > INSET_AREA_DISTORTION)) if bad]
    return len(broken), float(ad), ", ".join(broken) or "none"


def _with_holes_filled(mesh, graph, loops, shares, seed, mode, notes, maps=None):
    """The layout of the mesh with its small holes filled, a frame of four around each hole
    (:mod:`nurbsfit.segment._holes`), or None (with a note) when there are none or it fails.
    ``loops``, ``shares``: the mesh's boundary loops and their fan shares (:func:`_holes.fan_shares`);
    ``maps``: :func:`segment`'s cache of the mesh's patch maps (:func:`_layout_quality`)."""
    from ..mesh import TriMesh
    from ._holes import HOLE_FILL_SHARE, fill_holes, frame_holes
    from ._meshgraph import edge_graph

    x = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces, np.int64)
    small = [lp for lp, a in zip(loops, shares) if a <= HOLE_FILL_SHARE]
    if not small:
        return None
    xf, ff, holes = fill_holes(x, f, small)
    filled = TriMesh(xf, ff, name=mesh.name)
    sub = []
    min_v = MIN_PATCH_VERTICES if mesh.n_vertices >= 2000 else 0

    # framed layouts whose only fault is a patch under the size rule, with the rings of the cube layout
    # they were framed in (None: the first layout): where no layout of the fill keeps the rule, one of them
    # is still made, and segment() weighs it against the surface's own layout by the layout rules (the
    # penguin with two 1 % holes after its pinholes: frame patches of 28-39 vertices in every layout of
    # the fill, against an own layout squeezing both flippers, mean area distortion 8.8e3, whose fit
    # misses by RMS 1.8 % / max 10 %)
    undersized = []

    def framed(lab, cor, rings=None):
        labels, corners, rec = frame_holes(xf, ff, graph_f, lab, cor, holes, min_vertices=min_v)
        nv = min(len(np.unique(f[labels == k].reshape(-1))) for k in range(len(corners)))
        if not _layout_ok(mesh, labels, corners):
            raise MeshTopologyError("the framed layout is not a valid patch layout")
        if min_v and nv < min_v:
            undersized.append((nv, (labels, corners, rec), rings))
            raise MeshTopologyError(f"a frame patch would have {nv} < {min_v} vertices")
        return labels, corners, rec

    try:
        rep_f = check_segmentable(filled)
        graph_f = edge_graph(filled)
        lab, cor, info, method = _layout(filled, graph_f, rep_f, None, mode, seed, sub, {})
        try:
            labels, corners, rec = framed(lab, cor)
        except MeshTopologyError as exc:
            # a closed genus-0 fill: other layouts of it.  The protrusions' insets raise the valence of
            # the corners they share (a corner held by one triangle of each of six patches cannot start
            # a cut), and a corner held by one triangle of the hole's patch cannot either: the rings
            # without the insets, other cap shapes and ring counts; the holes framed in the first that
            # takes them, then (patches "fit" / "auto") the insets on the scan itself
            closed0 = rep_f.genus == 0 and not rep_f.boundary_loops
            errs, got, rings = [str(exc)[:120]], None, None
            if closed0:
                from ._cube import cube_segmentation

                first = int(info.get("patch_count", {}).get("rings", 1))
                tries = [(first, (1.5, 2.5))] + [(r, (q,)) for r in dict.fromkeys((first, 1, 2)) for q in (1.5, 2.5)]
                for rings, ratios in tries:
                    try:
                        lab, cor, _ = cube_segmentation(filled, graph_f, seed=seed, rings=rings, ratios=ratios)
                        got = framed(lab, cor, rings)
                        break
                    except MeshTopologyError as exc2:
                        errs.append(str(exc2)[:120])
            if got is None and undersized:
                # weighed: the first layout's (with its insets) and the one whose smallest patch is largest
                # (each weighing makes every patch's map: all of them cost the penguin with three holes 80 s)
                pick = {max(range(len(undersized)), key=lambda i: (undersized[i][0], -i))}
                pick |= {i for i, u in enumerate(undersized) if u[2] is None}
                qual = {i: _layout_quality(mesh, graph, *undersized[i][1][:2], maps)[:2] for i in sorted(pick)}
                best = min(qual, key=lambda i: (qual[i][0], qual[i][1], -undersized[i][0], i))
                nv, got, rings = undersized[best]
                sub.append(f"no layout of the filled surface keeps every frame patch at {min_v} vertices; the "
                           f"framed layout breaking fewer layout rules ({qual[best][0]}; smallest patch {nv} "
                           "vertices) of the first one and the one with the largest smallest patch is weighed "
                           "against the surface's own layout")
            if got is None:
                if not closed0:
                    raise
                raise MeshTopologyError("; ".join(dict.fromkeys(errs))[:300]) from None
            labels, corners, rec = got
            if rings is not None:      # framed in a cube layout of the fill without its insets
                sub.append(f"the holes framed in a {len(corners)}-patch layout of {rings} ring(s) without insets "
                           f"(the first layout: {errs[0]})"[:300])
                info = {"patch_count": {"rings": rings}}
                method = ("cube (harmonic cylinder map, 6 patches)" if rings == 1 else
                          f"harmonic cylinder map, two caps and {rings} ring(s) of four")
                if mode is not None:
                    labels, corners, ins = _inset_squeezed(mesh, graph, labels, corners, sub)
                    info["inset"] = ins
                    if ins["splits"]:
                        method += f", {ins['splits']} squeezed patch(es) split into a cap and a frame of four"
    except MeshTopologyError as exc:
        notes.append(f"{len(small)} small hole(s) (fans of {', '.join(f'{100 * a:.2g}' for a in shares if a <= HOLE_FILL_SHARE)} "
                     f"% of the area): filling them did not give a layout ({str(exc)[:160]}); the layout of the "
                     "surface with its holes instead")
        return None
    notes.extend(sub)
    notes.append(f"{len(small)} small hole(s) filled for the layout (fans of at most {100 * HOLE_FILL_SHARE:g} % of the "
                 f"area), then cut out with a frame of four patches around each")
    info = dict(info)
    info["holes"] = {"rule": f"a boundary loop whose fan from its centroid holds at most {HOLE_FILL_SHARE:g} of the "
                             "area is filled for the layout; the patch around it becomes a frame of four",
                     "fan_area_shares": [round(a, 5) for a in shares], "framed": rec}
    n_p = len(corners)
    pc = dict(info.get("patch_count") or {})
    pc.setdefault("rings", 1)
    pc["inset_splits"] = int((info.get("inset") or {}).get("splits", pc.get("inset_splits", 0)) or 0)
    pc["patches"] = n_p
    pc["decision"] = (f"{n_p} patches: the layout of the surface with its {len(small)} small hole(s) filled "
                      f"({method}), each hole cut out with a frame of four")
    info["patch_count"] = pc
    method = f"{method}; {len(small)} small hole(s) filled for it, each cut out with a frame of four ({n_p} patches)"
    return labels, corners, info, method


def takes_general_layout(genus: int, n_loops: int) -> bool:
    """Whether :func:`segment` cuts a surface of this genus and number of boundary loops with the general
    layout (:mod:`nurbsfit.segment._general`) rather than a cube, cylinder or torus layout."""
    return not ((genus == 0 and n_loops <= 2) or (genus == 1 and n_loops <= 1))


def segment(mesh, *, patches: int | None = None, seed: int = 0) -> Segmentation:
    """Cut a mesh into disk patches with four corners each (see the module docstring).

    Parameters
    ----------
    mesh : TriMesh (or a path, read with :func:`nurbsfit.mesh.read_mesh`)
        One manifold component, closed or with boundary loops.  Its faces are oriented
        consistently (outward for a closed mesh) first; the labels refer to its faces in
        their order.
    patches : int, "fit" or "auto", optional, keyword-only
        Number of patches asked for (default: as few as the topology and the map's
        distortion allow; six for a closed genus-0 surface, the cube layout the solid needs).
        ``"fit"`` (the surface pipeline's choice): as the default, except that a closed genus-0
        surface whose patch maps squeeze a protrusion gets rings and inset splits (module
        docstring).  ``"auto"``: ``"fit"`` plus rings of four while the worst aspect ratio is
        above ``CLOSED_RING_ASPECT``.
    seed : int, keyword-only
        Seed of every random choice (the methods are deterministic; recorded).

    Returns
    -------
    Segmentation

    Raises
    ------
    MeshTopologyError
        Non-manifold, several components, a topology not handled, or no valid layout found.
    InputError
        ``patches`` not supported for this surface.
    """
    from ..mesh import TriMesh, orient_faces, read_mesh
    from ._meshgraph import edge_graph

    t0 = time.perf_counter()
    if not isinstance(mesh, TriMesh):
        if isinstance(mesh, (str, bytes)) or hasattr(mesh, "__fspath__"):
            mesh = read_mesh(mesh)
        else:
            raise InputError(f"segment expects a nurbsfit.mesh.TriMesh or a mesh file path, got "
                             f"{type(mesh).__name__}", parameter="mesh")
    mode = patches if isinstance(patches, str) and patches in ("auto", "fit") else None
    auto = mode is not None
    if auto:
        patches = None
    if patches is not None and (isinstance(patches, (bool, np.bool_)) or not isinstance(patches, (int, np.integer))
                                or patches < 1):
        raise InputError(f"patches must be a positive integer, 'auto' or 'fit', got {patches!r}", parameter="patches")
    rep = check_segmentable(mesh)
    mesh = orient_faces(mesh, outward=True)
    graph = edge_graph(mesh)
    n_b = len(rep.boundary_loops)
    genus = rep.genus
    notes = []
    maps = {}            # the maps made while choosing the patches (their quality), for _measure
    # the surface's own layout; where it breaks a layout rule (a sliver, a long patch, a squeezed map)
    # and the surface has small holes, also the layout of the surface with its holes filled, each cut
    # out with a frame of four (segment._holes); the one breaking fewer rules (then less squeezed) is kept
    own_notes, own, own_err = [], None, None
    got = q_f = None
    fill_notes = []
    holes_first = False
    if patches is None and n_b:
        from ._holes import HOLE_FILL_SHARE, fan_shares

        loops = _oriented_loops(mesh)
        shares = fan_shares(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces), loops)
        all_holes = max(shares) <= HOLE_FILL_SHARE
        if all_holes and takes_general_layout(genus, n_b):
            # every loop a hole on a surface whose own layout is the general one (which loses ties, below,
            # and is the slow one: the duck with three 2 % holes 25 s): the framed layout first, the own
            # one only where the framed breaks a rule
            holes_first = True
            got = _with_holes_filled(mesh, graph, loops, shares, seed, mode, fill_notes, maps)
            q_f = None if got is None else _layout_quality(mesh, graph, got[0], got[1], maps)
    if q_f is not None and q_f[0] == 0:
        notes.extend(fill_notes)
        notes.append("every boundary loop is a small hole and the layout with them framed breaks no layout "
                     "rule: kept (the general layout not made)")
    else:
        try:
            own = _layout(mesh, graph, rep, patches, mode, seed, own_notes, maps)
        except MeshTopologyError as exc:
            own_err = exc
    if own is not None or own_err is not None:
        if patches is None and n_b:
            q_o = None if own is None else _layout_quality(mesh, graph, own[0], own[1], maps)
            # the general layout's holes are free sides of its Voronoi regions: measured (bench_closed --holed,
            # default runs) the tooth with three 4 % holes RMS 0.38 / max 1.85 / surface-to-mesh 9.1 % of the
            # diagonal on it, 0.12 / 0.84 / 0.76 % framed; the duck with three 0.133 / 1.15 / 1.64 against
            # 0.106 / 0.92 / 3.1: framed where it keeps as many rules, when every loop is a hole (the face scan
            # with three 2 % holes, its rim kept: 0.384 / 2.21 / 2.39 on the general layout, 0.296 / 1.42 /
            # 8.55 framed, a bulge: the general layout kept there)
            general = own is not None and str(own[3]).startswith("general") and all_holes
            if not holes_first and (q_o is None or q_o[0] or general):
                got = _with_holes_filled(mesh, graph, loops, shares, seed, mode, fill_notes, maps)
                q_f = None if got is None else _layout_quality(mesh, graph, got[0], got[1], maps)
            if got is not None:
                # a squeezed map first (it is what ruins a fit: the penguin's flippers), then the rules broken,
                # then how squeezed
                def rank(q):
                    return (q[1] > INSET_AREA_DISTORTION, q[0], q[1])

                keep = (q_o is None or rank(q_f) < rank(q_o)
                        or (general and (rank(q_f)[0], q_f[0]) <= (rank(q_o)[0], q_o[0])))
                if keep:
                    notes.extend(fill_notes)
                notes.append("the surface's own layout " + (f"could not be made ({str(own_err)[:120]})" if q_o is None
                                                            else f"breaks {q_o[0]} layout rule(s) ({q_o[2]})")
                             + f"; the layout with its small holes framed breaks {q_f[0]} ({q_f[2]}): the "
                             + ("framed" if keep else "own") + " layout is kept")
                if not keep:
                    got = None
            else:
                own_notes.extend(fill_notes)
        else:
            got = None
    if got is not None:
        labels, corners, info, method = got
        if own is not None and "one_patch_map" in own[2]:
            info["one_patch_map"] = {**own[2]["one_patch_map"], "decision": "split (its small holes framed)"}
    elif own is not None:
        notes.extend(own_notes)
        labels, corners, info, method = own
    else:
        raise own_err
    info = dict(info)
    if method.startswith("cube") and "holes" not in info:
        # labels 0-3 run around the band (quarter q borders q - 1 and q + 1), 4 and 5 are the caps
        info["opposite"] = [[0, 2], [1, 3], [4, 5]]
    info["genus"] = genus
    info["boundary_loops"] = n_b
    info["seed"] = int(seed)
    seg = _measure(mesh, graph, labels, corners, method, notes, info, maps=maps)
    seg.info["seconds"] = round(time.perf_counter() - t0, 3)
    return seg


# ``nurbsfit.segment`` is both this package and the function: once the package is imported the
# import system sets the attribute ``nurbsfit.segment`` to the package, so the package is made
# callable (``nurbsfit.segment(mesh)`` == ``nurbsfit.segment.segment(mesh)``) whichever it is.
import sys as _sys
import types as _types


class _CallablePackage(_types.ModuleType):
    def __call__(self, *args, **kwargs):
        return segment(*args, **kwargs)


_sys.modules[__name__].__class__ = _CallablePackage
