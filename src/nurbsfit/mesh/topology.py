"""Topology of triangle meshes: edges, components, boundary loops, genus, manifoldness.

Everything is vectorised numpy/scipy (edges as sorted vertex pairs through
``np.unique``; components with ``scipy.sparse.csgraph``); the only Python loops walk
boundary loops (over boundary edges, never over faces) and step around one-rings
(one numpy step per ring position, over all vertices at once).

Conventions: half-edge ``h = 3*f + k`` of face ``f`` runs from ``faces[f, k]`` to
``faces[f, (k + 1) % 3]``; a face is counter-clockwise with respect to the surface
normal.  Genus per connected component from ``V - E + F = 2 - 2g - b`` (b boundary
loops); the report gives the sum over components.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import MeshTopologyError
from ._types import TriMesh
from .normalise import normalise

__all__ = [
    "TopologyReport",
    "ComponentTopology",
    "VertexRings",
    "topology",
    "boundary_loops",
    "mesh_edges",
    "vertex_neighbors",
    "vertex_rings",
    "require_disk",
]

#: A face is degenerate when twice its area is below this times its longest edge squared
#: (its smallest angle is below ~1e-10 rad): numerically zero area.
DEGENERATE_RTOL = 1e-10


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


# --------------------------------------------------------------------------- edges

@dataclass(frozen=True)
class _Edges:
    src: np.ndarray        # (3m,) start vertex of half-edge h
    dst: np.ndarray        # (3m,) end vertex
    edge_of: np.ndarray    # (3m,) edge index of half-edge h
    edges: np.ndarray      # (E, 2) sorted vertex pairs, lexicographic order
    counts: np.ndarray     # (E,) faces per edge
    forward: np.ndarray    # (E,) half-edges with src < dst per edge


def _edge_structure(faces: np.ndarray, n_vertices: int) -> _Edges:
    f = np.asarray(faces, dtype=np.int64)
    src = f.ravel()
    dst = f[:, [1, 2, 0]].ravel()
    lo = np.minimum(src, dst)
    hi = np.maximum(src, dst)
    n = max(int(n_vertices), 1)
    key = lo * n + hi
    uniq, edge_of, counts = np.unique(key, return_inverse=True, return_counts=True)
    edge_of = edge_of.ravel()
    edges = np.stack([uniq // n, uniq % n], axis=1)
    forward = np.bincount(edge_of, weights=(src < dst), minlength=len(uniq)).astype(np.int64)
    return _Edges(src, dst, edge_of, edges, counts, forward)


def mesh_edges(mesh: TriMesh) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges and how many faces share each.

    Parameters
    ----------
    mesh : TriMesh

    Returns
    -------
    edges : (E, 2) int64 array
        Vertex pairs ``(i, j)`` with ``i < j``, sorted lexicographically.
    face_counts : (E,) int64 array
        Faces per edge: 1 on the boundary, 2 inside, > 2 non-manifold.
    """
    e = _edge_structure(mesh.faces, mesh.n_vertices)
    return e.edges, e.counts


# --------------------------------------------------------------------------- loops

def _walk_loops(src: np.ndarray, dst: np.ndarray, n_vertices: int) -> list[np.ndarray]:
    """Decompose directed arcs ``src[i] -> dst[i]`` into closed walks (each arc used once).

    A walk starts at the unused arc of smallest start vertex and closes when it returns
    to its start vertex; at a vertex with several unused outgoing arcs the first is
    taken.  Returns ``None`` when a walk gets stuck (in-degree != out-degree).
    """
    order = np.lexsort((dst, src))
    s_sorted = src[order]
    ptr = np.searchsorted(s_sorted, np.arange(n_vertices + 1))
    nxt_free = ptr[:-1].copy()
    used = np.zeros(len(src), dtype=bool)
    loops = []
    d = dst[order].tolist()
    s = s_sorted.tolist()
    ptr_l = ptr.tolist()
    nf = nxt_free.tolist()
    used_l = used.tolist()
    for start_pos in range(len(s)):
        if used_l[start_pos]:
            continue
        start = s[start_pos]
        used_l[start_pos] = True
        loop = [start]
        v = d[start_pos]
        guard = 0
        while v != start:
            j = nf[v]
            end = ptr_l[v + 1]
            while j < end and used_l[j]:
                j += 1
            nf[v] = j
            if j >= end:
                return None
            used_l[j] = True
            loop.append(v)
            v = d[j]
            guard += 1
            if guard > len(s):  # pragma: no cover - cannot happen with finite arcs
                return None
        loops.append(np.asarray(loop, dtype=np.int64))
    return loops


def _boundary_loops_from(e: _Edges, n_vertices: int) -> list[np.ndarray]:
    bnd = e.counts[e.edge_of] == 1
    src, dst = e.src[bnd], e.dst[bnd]
    if len(src) == 0:
        return []
    loops = None
    if np.array_equal(np.bincount(src, minlength=n_vertices), np.bincount(dst, minlength=n_vertices)):
        loops = _walk_loops(src, dst, n_vertices)
    if loops is None:
        # inconsistent orientation along the boundary: walk undirected, then orient each
        # loop so that most of its steps follow a boundary half-edge
        both_s = np.concatenate([src, dst])
        both_d = np.concatenate([dst, src])
        loops = _walk_loops_undirected(both_s, both_d, len(src), n_vertices)
        keys = set(zip(src.tolist(), dst.tolist()))
        out = []
        for lp in loops:
            nxt = np.roll(lp, -1)
            agree = sum((a, b) in keys for a, b in zip(lp.tolist(), nxt.tolist()))
            out.append(lp if 2 * agree >= len(lp) else np.concatenate([lp[:1], lp[1:][::-1]]))
        loops = out
    loops.sort(key=lambda lp: (-len(lp), int(lp.min())))
    return loops


def _walk_loops_undirected(src, dst, n_edges, n_vertices):
    """Like :func:`_walk_loops` for undirected edges given as both arcs (arc i and i+n_edges)."""
    edge_id = np.concatenate([np.arange(n_edges), np.arange(n_edges)])
    order = np.lexsort((dst, src))
    s = src[order].tolist()
    d = dst[order].tolist()
    eid = edge_id[order].tolist()
    ptr = np.searchsorted(src[order], np.arange(n_vertices + 1)).tolist()
    used = [False] * n_edges
    loops = []
    for start_pos in range(len(s)):
        if used[eid[start_pos]]:
            continue
        start = s[start_pos]
        used[eid[start_pos]] = True
        loop = [start]
        v = d[start_pos]
        while v != start:
            for j in range(ptr[v], ptr[v + 1]):
                if not used[eid[j]]:
                    break
            else:  # odd boundary degree: an open chain; stop the walk here
                break
            used[eid[j]] = True
            loop.append(v)
            v = d[j]
        loops.append(np.asarray(loop, dtype=np.int64))
    return loops


def boundary_loops(mesh: TriMesh) -> list[np.ndarray]:
    """Ordered boundary loops of a mesh.

    Parameters
    ----------
    mesh : TriMesh

    Returns
    -------
    list of (k_i,) int64 arrays
        Vertex indices of each loop, in the direction of the face orientation: the
        step ``loop[i] -> loop[i+1]`` (cyclically) is a half-edge of its boundary
        face, so for counter-clockwise faces the surface lies to the left.  Longest
        loop first; each loop starts at its smallest vertex index.  A closed mesh
        has none.
    """
    return _boundary_loops_from(_edge_structure(mesh.faces, mesh.n_vertices), mesh.n_vertices)


# --------------------------------------------------------------------------- report

@dataclass(frozen=True)
class ComponentTopology:
    """Counts of one connected component (``V - E + F = 2 - 2 genus - boundary_loops``)."""

    vertices: int
    faces: int
    edges: int
    boundary_loops: int
    euler: int
    genus: int | float

    def to_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass(frozen=True, eq=False)
class TopologyReport:
    """Topology of a triangle mesh (see :func:`topology`).

    Attributes
    ----------
    name : str
        The mesh name (file name).
    n_vertices, n_faces, n_edges : int
        Counts (vertices: all of the mesh, including any no face uses).
    n_components : int
        Connected components (vertices joined by edges) that hold faces.
    boundary_loops : tuple of (k_i,) int64 arrays
        Ordered boundary loops (see :func:`boundary_loops`).
    euler : int
        ``V - E + F`` over the vertices that faces use.
    genus : int or float
        Sum over components of ``(2 - b - chi) / 2``; a float only when a
        component gives a non-integer (possible for non-manifold meshes).
    components : tuple of ComponentTopology
    nonmanifold_edges : (k, 2) int64 array
        Edges shared by more than two faces; ``nonmanifold_edge_positions`` (k, 3)
        their midpoints.
    nonmanifold_vertices : (j,) int64 array
        Vertices whose faces form more than one fan (joined through manifold
        edges), e.g. two cones touching at a tip; ``nonmanifold_vertex_positions``
        (j, 3).
    degenerate_faces : (d,) int64 array
        Faces of (numerically) zero area: twice the area <= ``DEGENERATE_RTOL``
        times the longest edge squared.
    inconsistent_edges : (i, 2) int64 array
        Interior edges whose two faces traverse them in the same direction
        (faces not consistently oriented).
    unreferenced_vertices : (u,) int64 array
        Vertices no face uses.
    watertight : bool
        Every edge is shared by exactly two faces.
    oriented : bool
        No inconsistent edges.
    bbox : (2, 3) float64 array
        Minimum and maximum corner.
    """

    name: str
    n_vertices: int
    n_faces: int
    n_edges: int
    n_components: int
    boundary_loops: tuple
    euler: int
    genus: int | float
    components: tuple
    nonmanifold_edges: np.ndarray
    nonmanifold_edge_positions: np.ndarray
    nonmanifold_vertices: np.ndarray
    nonmanifold_vertex_positions: np.ndarray
    degenerate_faces: np.ndarray
    inconsistent_edges: np.ndarray
    unreferenced_vertices: np.ndarray
    watertight: bool
    oriented: bool
    bbox: np.ndarray = field(repr=False)

    @property
    def n_boundary_loops(self) -> int:
        return len(self.boundary_loops)

    @property
    def manifold(self) -> bool:
        """No non-manifold edges and no non-manifold vertices."""
        return len(self.nonmanifold_edges) == 0 and len(self.nonmanifold_vertices) == 0

    @property
    def is_disk(self) -> bool:
        """One oriented manifold component with one boundary loop and genus 0 (and no
        vertex outside it)."""
        return (self.n_components == 1 and len(self.boundary_loops) == 1 and self.genus == 0
                and self.manifold and self.oriented and len(self.unreferenced_vertices) == 0)

    def to_dict(self, *, max_positions: int = 10) -> dict:
        """A JSON-ready summary: counts, loop lengths, the first few bad positions.

        Keys: ``name, vertices, faces, edges, components, boundary_loops`` (count),
        ``boundary_loop_lengths, euler, genus, watertight, oriented, manifold, disk,
        nonmanifold_edges, nonmanifold_vertices, degenerate_faces,
        inconsistent_edges, unreferenced_vertices`` (counts), ``bbox``
        (``min, max, diagonal``), ``component_details`` (list of dicts) and, where
        any, ``nonmanifold_edge_positions``, ``nonmanifold_vertex_positions``,
        ``degenerate_face_ids`` (at most ``max_positions`` each).
        """
        lo, hi = self.bbox
        d = {
            "name": self.name,
            "vertices": int(self.n_vertices),
            "faces": int(self.n_faces),
            "edges": int(self.n_edges),
            "components": int(self.n_components),
            "boundary_loops": len(self.boundary_loops),
            "boundary_loop_lengths": [int(len(lp)) for lp in self.boundary_loops],
            "euler": int(self.euler),
            "genus": self.genus,
            "watertight": bool(self.watertight),
            "oriented": bool(self.oriented),
            "manifold": bool(self.manifold),
            "disk": bool(self.is_disk),
            "nonmanifold_edges": int(len(self.nonmanifold_edges)),
            "nonmanifold_vertices": int(len(self.nonmanifold_vertices)),
            "degenerate_faces": int(len(self.degenerate_faces)),
            "inconsistent_edges": int(len(self.inconsistent_edges)),
            "unreferenced_vertices": int(len(self.unreferenced_vertices)),
            "bbox": {"min": lo.tolist(), "max": hi.tolist(), "diagonal": float(np.linalg.norm(hi - lo))},
            "component_details": [c.to_dict() for c in self.components],
        }
        k = max_positions
        if len(self.nonmanifold_edges):
            d["nonmanifold_edge_positions"] = self.nonmanifold_edge_positions[:k].tolist()
        if len(self.nonmanifold_vertices):
            d["nonmanifold_vertex_positions"] = self.nonmanifold_vertex_positions[:k].tolist()
        if len(self.degenerate_faces):
            d["degenerate_face_ids"] = self.degenerate_faces[:k].tolist()
        return d


def _genus(chi: int, b: int) -> int | float:
    twice = 2 - b - chi
    return twice // 2 if twice % 2 == 0 else twice / 2


def _nonmanifold_vertices(faces: np.ndarray, e: _Edges, n_vertices: int) -> np.ndarray:
    """Vertices whose corners fall into more than one fan (connected via 2-face edges)."""
    from scipy.sparse import coo_array
    from scipy.sparse.csgraph import connected_components

    m3 = len(e.src)
    if m3 == 0:
        return np.zeros(0, np.int64)
    order = np.argsort(e.edge_of, kind="stable")
    starts = np.concatenate([[0], np.cumsum(e.counts)[:-1]])
    two = np.nonzero(e.counts == 2)[0]
    h1 = order[starts[two]]
    h2 = order[starts[two] + 1]
    lo = e.edges[two, 0]

    def corner_of(h, vert):
        # corner h is the start vertex of half-edge h; the end vertex's corner is the next in its face
        end_corner = 3 * (h // 3) + (h % 3 + 1) % 3
        return np.where(e.src[h] == vert, h, end_corner)

    hi = e.edges[two, 1]
    a = np.concatenate([corner_of(h1, lo), corner_of(h1, hi)])
    b = np.concatenate([corner_of(h2, lo), corner_of(h2, hi)])
    g = coo_array((np.ones(len(a), np.int8), (a, b)), shape=(m3, m3))
    _, comp = connected_components(g, directed=False)
    corner_vertex = np.asarray(faces, dtype=np.int64).ravel()
    pairs = np.unique(corner_vertex * m3 + comp)
    fans = np.bincount(pairs // m3, minlength=n_vertices)
    return np.nonzero(fans > 1)[0].astype(np.int64)


def topology(mesh: TriMesh) -> TopologyReport:
    """Topology report of a triangle mesh.

    Parameters
    ----------
    mesh : TriMesh
        Vertices (n, 3), faces (m, 3).

    Returns
    -------
    TopologyReport
        Counts, ordered boundary loops, Euler characteristic, genus (per component
        from ``V - E + F = 2 - 2g - b``, summed), non-manifold edges and vertices with
        positions, degenerate faces, orientation consistency and watertightness.
    """
    from scipy.sparse import coo_array
    from scipy.sparse.csgraph import connected_components

    v = mesh.vertices
    f = np.asarray(mesh.faces, dtype=np.int64)
    n = len(v)
    e = _edge_structure(f, n)
    loops = _boundary_loops_from(e, n)

    used = np.zeros(n, dtype=bool)
    used[f.ravel()] = True
    unreferenced = np.nonzero(~used)[0].astype(np.int64)

    # connected components of the vertex graph, restricted to those with faces
    if len(e.edges):
        g = coo_array((np.ones(len(e.edges), np.int8), (e.edges[:, 0], e.edges[:, 1])), shape=(n, n))
        _, label = connected_components(g, directed=False)
    else:
        label = np.arange(n)
    face_label = label[f[:, 0]] if len(f) else np.zeros(0, np.int64)
    comps = np.unique(face_label)
    remap = np.full(label.max() + 1 if n else 1, -1, dtype=np.int64)
    remap[comps] = np.arange(len(comps))
    c_of_v = remap[label]
    k = len(comps)
    cv = np.bincount(c_of_v[used], minlength=k)
    cf = np.bincount(remap[face_label], minlength=k)
    ce = np.bincount(c_of_v[e.edges[:, 0]], minlength=k) if len(e.edges) else np.zeros(k, np.int64)
    cb = np.bincount(np.array([c_of_v[lp[0]] for lp in loops], dtype=np.int64), minlength=k)
    components = []
    for i in range(k):  # one entry per component (not per face)
        chi = int(cv[i] - ce[i] + cf[i])
        components.append(ComponentTopology(int(cv[i]), int(cf[i]), int(ce[i]), int(cb[i]), chi,
                                            _genus(chi, int(cb[i]))))
    genus_total = sum(c.genus for c in components)
    if isinstance(genus_total, float) and genus_total.is_integer() and all(
            isinstance(c.genus, int) for c in components):
        genus_total = int(genus_total)
    euler = int(used.sum() - len(e.edges) + len(f))

    nm = np.nonzero(e.counts > 2)[0]
    nm_edges = e.edges[nm]
    nm_pos = 0.5 * (v[nm_edges[:, 0]] + v[nm_edges[:, 1]]) if len(nm) else np.zeros((0, 3))
    nm_verts = _nonmanifold_vertices(f, e, n)
    inconsistent = e.edges[(e.counts == 2) & (e.forward != 1)]

    if len(f):
        # relative test in normalised coordinates (no over/underflow at 1e+-300)
        vn = normalise(v)[0] if n and (v.max(axis=0) != v.min(axis=0)).any() else v
        p0, p1, p2 = vn[f[:, 0]], vn[f[:, 1]], vn[f[:, 2]]
        area2 = np.linalg.norm(np.cross(p1 - p0, p2 - p0), axis=1)
        longest2 = np.max(np.stack([((p1 - p0) ** 2).sum(1), ((p2 - p1) ** 2).sum(1),
                                    ((p0 - p2) ** 2).sum(1)]), axis=0)
        degenerate = np.nonzero((area2 <= DEGENERATE_RTOL * longest2) | (longest2 == 0))[0]
    else:
        degenerate = np.zeros(0, np.int64)
    bbox = np.stack([v.min(axis=0), v.max(axis=0)]) if n else np.zeros((2, 3))
    watertight = bool(len(f) > 0 and np.all(e.counts == 2))
    for lp in loops:
        lp.setflags(write=False)
    return TopologyReport(
        name=mesh.name, n_vertices=n, n_faces=len(f), n_edges=len(e.edges), n_components=k,
        boundary_loops=tuple(loops), euler=euler, genus=genus_total, components=tuple(components),
        nonmanifold_edges=_ro(nm_edges.astype(np.int64)), nonmanifold_edge_positions=_ro(nm_pos),
        nonmanifold_vertices=_ro(nm_verts), nonmanifold_vertex_positions=_ro(v[nm_verts]),
        degenerate_faces=_ro(degenerate.astype(np.int64)),
        inconsistent_edges=_ro(inconsistent.astype(np.int64)),
        unreferenced_vertices=_ro(unreferenced), watertight=watertight,
        oriented=bool(len(inconsistent) == 0), bbox=_ro(bbox),
    )


def require_disk(mesh: TriMesh, *, what: str = "this step",
                 report: TopologyReport | None = None) -> TopologyReport:
    """Check that a mesh is a topological disk; return its report.

    A disk: one connected component, one boundary loop, genus 0, no non-manifold
    edges or vertices, consistently oriented faces, no vertex that no face uses.
    (Degenerate faces are not checked here: they are geometry, see
    ``TopologyReport.degenerate_faces``.)

    Parameters
    ----------
    mesh : TriMesh
    what : str, keyword-only
        The operation that needs a disk, for the message.
    report : TopologyReport, optional, keyword-only
        A report of ``mesh`` already computed.

    Raises
    ------
    MeshTopologyError
        Naming the components, loops, genus and non-manifold edges found (with the
        position of the first), and how to proceed.
    """
    t = report if report is not None else topology(mesh)
    if t.is_disk:
        return t
    parts = [f"{t.n_components} component{'s' if t.n_components != 1 else ''}",
             f"{len(t.boundary_loops)} boundary loop{'s' if len(t.boundary_loops) != 1 else ''}",
             f"genus {t.genus}"]
    if len(t.nonmanifold_edges):
        x, y, z = t.nonmanifold_edge_positions[0]
        parts.append(f"{len(t.nonmanifold_edges)} non-manifold edge(s), the first "
                     f"{t.nonmanifold_edges[0].tolist()} at ({x:.6g}, {y:.6g}, {z:.6g})")
    else:
        parts.append("0 non-manifold edges")
    if len(t.nonmanifold_vertices):
        x, y, z = t.nonmanifold_vertex_positions[0]
        parts.append(f"{len(t.nonmanifold_vertices)} non-manifold vertex(es), the first "
                     f"{int(t.nonmanifold_vertices[0])} at ({x:.6g}, {y:.6g}, {z:.6g})")
    if len(t.inconsistent_edges):
        parts.append(f"{len(t.inconsistent_edges)} edge(s) whose faces are oriented inconsistently")
    if len(t.unreferenced_vertices):
        parts.append(f"{len(t.unreferenced_vertices)} vertices that no face uses (the first "
                     f"{int(t.unreferenced_vertices[0])})")
    if t.n_faces == 0:
        hint = "the mesh has no faces: pass a triangle mesh"
    elif len(t.unreferenced_vertices) and t.n_components == 1 and len(t.boundary_loops) == 1 \
            and t.genus == 0 and t.manifold and t.oriented:
        hint = "drop the unused vertices (read_mesh does so)"
    elif t.n_components == 1 and len(t.boundary_loops) == 0:
        hint = "a closed surface must be cut into disk patches: use `nurbsfit patches`"
    elif t.manifold and t.oriented and t.n_components > 1:
        hint = "split it into its components, or use `nurbsfit patches` to fit one patch per disk"
    elif not t.manifold or not t.oriented:
        hint = "repair the mesh (remove duplicate/overlapping faces, make the orientation consistent)"
    else:
        hint = "cut it into disk patches: use `nurbsfit patches`"
    raise MeshTopologyError(
        f"{t.name}: {what} needs a disk (1 component, 1 boundary loop, genus 0, manifold and "
        f"consistently oriented) but the mesh has {', '.join(parts)}; {hint}")


# --------------------------------------------------------------------------- adjacency

def vertex_neighbors(mesh: TriMesh) -> tuple[np.ndarray, np.ndarray]:
    """Vertex adjacency in compressed sparse row form (neighbours sorted by index).

    Parameters
    ----------
    mesh : TriMesh

    Returns
    -------
    indptr : (n + 1,) int64 array
    indices : (2E,) int64 array
        The neighbours of vertex ``i`` are ``indices[indptr[i]:indptr[i + 1]]``.
    """
    e = _edge_structure(mesh.faces, mesh.n_vertices)
    n = mesh.n_vertices
    a = np.concatenate([e.edges[:, 0], e.edges[:, 1]])
    b = np.concatenate([e.edges[:, 1], e.edges[:, 0]])
    order = np.lexsort((b, a))
    indptr = np.searchsorted(a[order], np.arange(n + 1)).astype(np.int64)
    return _ro(indptr), _ro(b[order].astype(np.int64))


@dataclass(frozen=True, eq=False)
class VertexRings:
    """Ordered one-rings of all vertices, in compressed sparse row form.

    Attributes
    ----------
    indptr : (n + 1,) int64 array
    indices : (L,) int64 array
        Ring of vertex ``i``: ``indices[indptr[i]:indptr[i + 1]]`` = ``a_0, ..., a_k``
        with faces ``(i, a_j, a_{j+1})`` in the mesh's orientation (counter-clockwise
        around ``i`` seen along the normal).  Interior vertex (``closed[i]``): a cycle,
        faces ``(i, a_j, a_{(j+1) mod (k+1)})``, ``k+1`` = valence.  Boundary vertex: a
        path from one boundary neighbour to the other (``a_0`` is the next vertex
        along the boundary loop, ``a_k`` the previous), ``k`` = number of faces.
    closed : (n,) bool array
        Interior vertex (closed fan).
    faces : (L,) int64 array
        ``faces[indptr[i] + j]`` is the face ``(i, a_j, a_{j+1})``; -1 at the last
        position of an open (boundary) ring.
    """

    indptr: np.ndarray
    indices: np.ndarray
    closed: np.ndarray
    faces: np.ndarray

    def ring(self, i: int) -> np.ndarray:
        """Ordered neighbours of vertex ``i``."""
        return self.indices[self.indptr[i]:self.indptr[i + 1]]

    @property
    def valence(self) -> np.ndarray:
        """(n,) number of neighbours of each vertex."""
        return np.diff(self.indptr)


def vertex_rings(mesh: TriMesh) -> VertexRings:
    """Ordered one-ring of every vertex, following the face orientation.

    For the shape-preserving map (paper 1 §3; Floater 1997), which needs the
    neighbours of an interior vertex in cyclic order.  Vectorised: the successor of
    corner ``(i, a, b)`` around ``i`` is the corner ``(i, b, c)``, found by a sorted
    key lookup; the rings are then walked one position per numpy step.

    Parameters
    ----------
    mesh : TriMesh
        Manifold, consistently oriented (each directed edge in at most one face;
        every vertex a single fan).  Unreferenced vertices get an empty ring.

    Returns
    -------
    VertexRings

    Raises
    ------
    MeshTopologyError
        Non-manifold edges or vertices, or inconsistent orientation.
    """
    f = np.asarray(mesh.faces, dtype=np.int64)
    n = mesh.n_vertices
    m3 = 3 * len(f)
    cv = f.ravel()                      # corner c = 3*face + k sits at vertex cv[c]
    ca = f[:, [1, 2, 0]].ravel()        # next vertex of the face
    cb = f[:, [2, 0, 1]].ravel()        # previous vertex of the face
    key = cv * max(n, 1) + ca
    order = np.argsort(key, kind="stable")
    skey = key[order]
    if m3 and np.any(skey[1:] == skey[:-1]):
        j = int(np.nonzero(skey[1:] == skey[:-1])[0][0])
        a, b = divmod(int(skey[j]), max(n, 1))
        raise MeshTopologyError(
            f"{mesh.name}: ordered one-rings need a manifold, consistently oriented mesh, but the "
            f"directed edge ({a}, {b}) occurs in more than one face (a non-manifold edge or faces "
            f"with opposite orientation); run `nurbsfit inspect` and repair the mesh")
    want = cv * max(n, 1) + cb
    pos = np.searchsorted(skey, want)
    pos_c = np.minimum(pos, max(m3 - 1, 0))
    found = (pos < m3) & (skey[pos_c] == want) if m3 else np.zeros(0, bool)
    succ = np.where(found, order[pos_c], -1)
    has_pred = np.zeros(m3, dtype=bool)
    has_pred[succ[succ >= 0]] = True

    count = np.bincount(cv, minlength=n)
    open_start = np.nonzero(~has_pred)[0]
    n_open = np.bincount(cv[open_start], minlength=n)
    if np.any(n_open > 1):
        bad = int(np.nonzero(n_open > 1)[0][0])
        raise MeshTopologyError(
            f"{mesh.name}: ordered one-rings need every vertex to be a single fan, but vertex {bad} "
            f"at {mesh.vertices[bad].tolist()} joins {int(n_open[bad])} separate fans (a non-manifold "
            f"vertex); run `nurbsfit inspect` and repair the mesh")
    closed = (n_open == 0) & (count > 0)
    # start corner: the open fan's first corner, else the vertex's first corner
    start = np.full(n, -1, dtype=np.int64)
    firsts = np.full(n, m3, dtype=np.int64)
    np.minimum.at(firsts, cv, np.arange(m3))
    start[closed] = firsts[closed]
    start[cv[open_start]] = open_start
    length = count + (~closed & (count > 0))
    indptr = np.concatenate([[0], np.cumsum(length)]).astype(np.int64)
    indices = np.full(indptr[-1], -1, dtype=np.int64)
    ring_faces = np.full(indptr[-1], -1, dtype=np.int64)
    verts = np.nonzero(count > 0)[0]
    cur = start[verts]
    visited = np.zeros(m3, dtype=bool)
    step = 0
    last = cur.copy()
    while len(verts):
        if np.any(cur < 0):
            bad = int(verts[np.nonzero(cur < 0)[0][0]])
            raise MeshTopologyError(
                f"{mesh.name}: vertex {bad} at {mesh.vertices[bad].tolist()} has faces in more than one "
                f"fan (a non-manifold vertex); ordered one-rings need a manifold mesh: repair it")
        out = indptr[verts] + step
        indices[out] = ca[cur]
        ring_faces[out] = cur // 3
        if np.any(visited[cur]):
            bad = int(verts[np.nonzero(visited[cur])[0][0]])
            raise MeshTopologyError(
                f"{mesh.name}: vertex {bad} at {mesh.vertices[bad].tolist()} has faces in more than one "
                f"fan (a non-manifold vertex); ordered one-rings need a manifold mesh: repair it")
        visited[cur] = True
        last = cur
        step += 1
        more = step < count[verts]
        # vertices finished: open ones append the previous vertex of their last face
        done = ~more
        dv = verts[done]
        opn = ~closed[dv]
        if np.any(opn):
            indices[indptr[dv[opn]] + step] = cb[last[done][opn]]
        verts = verts[more]
        cur = succ[last[more]]
    if not np.all(visited):
        bad = int(cv[np.nonzero(~visited)[0][0]])
        raise MeshTopologyError(
            f"{mesh.name}: vertex {bad} at {mesh.vertices[bad].tolist()} has faces in more than one fan "
            f"(a non-manifold vertex); ordered one-rings need a manifold mesh: repair it")
    return VertexRings(_ro(indptr), _ro(indices), _ro(closed), _ro(ring_faces))
