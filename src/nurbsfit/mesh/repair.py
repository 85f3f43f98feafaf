"""Small repairs: consistent face orientation, splitting into connected components; the unwelded-file check.

The first two are vectorised over faces with ``scipy.sparse.csgraph`` (no Python loop over faces).
:func:`require_welded` refuses a "triangle soup" (most triangles share no vertex with any other: an STL
whose copies of a vertex differ by round-off above the weld tolerance) with a message that names the
``--weld-tol`` that would join it; the segmentation's own check would call it "3512 separate components
(triangles: 1, 1, 1, ...)", which does not say what to do (robustness sweep, benchmarks/bench_unseen.py).
:func:`drop_specks` removes scanner debris (components under 1 % of the triangles beside one that holds
at least 95 %): a real scan with a 4-triangle speck was refused by every command ("2 separate components")
with advice (``nurbsfit.mesh.split_components``) that the command line cannot follow.  Two surfaces of
similar size are still refused: which one is meant is not a guess to make.
:func:`close_pinholes` closes boundary loops of three or four edges (one or two missing triangles: an
exporter's dropped facet, not a hole anyone measured) with one or two triangles: a closed scan with a
missing facet is a disk whose "boundary" is that facet, and its layout then runs from the facet to the
far side (the tooth with five holes punched of 1 % of the diagonal, two of them single triangles: no
frame of four can be cut around a rim of three vertices, so the general layout's 20 patches).
"""

from __future__ import annotations

import numpy as np

from ..errors import MeshTopologyError
from ._types import TriMesh
from .topology import _edge_structure

__all__ = ["orient_faces", "split_components", "require_welded", "drop_specks", "close_pinholes", "clean_scan"]

#: a component with fewer than this share of the triangles, beside one that has at least
#: ``1 - SPECK_SHARE * 5`` of them, is a speck (scanner debris) and is dropped by :func:`drop_specks`
SPECK_SHARE = 0.01

#: share of the triangles that share no vertex with another above which a mesh is taken for an unwelded file
SOUP_SHARE = 0.5


def _face_components(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Component label of each face (faces joined through shared vertices)."""
    from scipy.sparse import coo_array
    from scipy.sparse.csgraph import connected_components

    m = len(faces)
    rows = np.repeat(np.arange(m), 3)
    n = m + n_vertices
    g = coo_array((np.ones(3 * m, np.int8), (rows, faces.ravel() + m)), shape=(n, n))
    _, label = connected_components(g, directed=False)
    return label[:m]


def orient_faces(mesh: TriMesh, *, outward: bool = True) -> TriMesh:
    """Flip faces so that every edge shared by two faces is traversed in opposite directions.

    Parity propagation on the *orientation double cover*: each face ``f`` has two
    states ``(f, kept)`` and ``(f, flipped)``; two faces on a manifold edge are joined
    state-to-same-state when they already agree and crosswise when they do not.  A
    face whose two states land in one connected component lies on a non-orientable
    surface (a Moebius strip).  Per component the state set that keeps more faces
    unchanged is chosen; with ``outward=True`` a closed component is then turned so
    that its signed volume is positive (normals point outward).

    Parameters
    ----------
    mesh : TriMesh
    outward : bool, keyword-only
        Orient closed components outward.

    Returns
    -------
    TriMesh
        Same vertices, faces with consistent orientation (reordered corners only).

    Raises
    ------
    MeshTopologyError
        The surface is not orientable.
    """
    from scipy.sparse import coo_array
    from scipy.sparse.csgraph import connected_components

    f = np.asarray(mesh.faces, dtype=np.int64)
    m = len(f)
    if m == 0:
        return mesh
    e = _edge_structure(f, mesh.n_vertices)
    order = np.argsort(e.edge_of, kind="stable")
    starts = np.concatenate([[0], np.cumsum(e.counts)[:-1]])
    two = np.nonzero(e.counts == 2)[0]
    h1, h2 = order[starts[two]], order[starts[two] + 1]
    f1, f2 = h1 // 3, h2 // 3
    agree = e.src[h1] != e.src[h2]          # opposite directions: consistent already
    a = np.concatenate([f1, f1 + m])
    b = np.concatenate([np.where(agree, f2, f2 + m), np.where(agree, f2 + m, f2)])
    g = coo_array((np.ones(len(a), np.int8), (a, b)), shape=(2 * m, 2 * m))
    _, label = connected_components(g, directed=False)
    keep_lab, flip_lab = label[:m], label[m:]
    if np.any(keep_lab == flip_lab):
        bad = int(np.nonzero(keep_lab == flip_lab)[0][0])
        raise MeshTopologyError(
            f"{mesh.name}: the surface is not orientable (a Moebius-like band through face {bad}); "
            "no consistent orientation exists: cut the mesh or fit it in patches")
    # per component of the double cover, count faces kept in that state
    n_lab = label.max() + 1
    kept_count = np.bincount(keep_lab, minlength=n_lab)
    # the state "kept" of face f is chosen if its label keeps at least as many faces as the other
    flip = kept_count[keep_lab] < kept_count[flip_lab]
    tie = kept_count[keep_lab] == kept_count[flip_lab]
    flip |= tie & (keep_lab > flip_lab)
    out = np.where(flip[:, None], f[:, ::-1], f)
    if outward:
        comp = _face_components(out, mesh.n_vertices)
        e2 = _edge_structure(out, mesh.n_vertices)
        open_edge = e2.counts[e2.edge_of] == 1
        open_comp = np.zeros(comp.max() + 1, dtype=bool)
        open_comp[comp[np.nonzero(open_edge)[0] // 3]] = True
        v = mesh.vertices
        p0, p1, p2 = v[out[:, 0]], v[out[:, 1]], v[out[:, 2]]
        vol = np.bincount(comp, weights=np.einsum("ij,ij->i", p0, np.cross(p1, p2)), minlength=len(open_comp))
        turn = (~open_comp) & (vol < 0)
        out = np.where(turn[comp][:, None], out[:, ::-1], out)
    return TriMesh._unchecked(mesh.vertices, _ro(np.ascontiguousarray(out)), mesh.name)


def _ro(a):
    a.setflags(write=False)
    return a


def split_components(mesh: TriMesh) -> list[TriMesh]:
    """Split a mesh into its connected components (joined through shared vertices).

    Parameters
    ----------
    mesh : TriMesh

    Returns
    -------
    list of TriMesh
        Largest first (by face count); each with only its own vertices (order kept)
        and the name ``"<name>[k]"``.
    """
    f = np.asarray(mesh.faces, dtype=np.int64)
    if len(f) == 0:
        return []
    comp = _face_components(f, mesh.n_vertices)
    labels, counts = np.unique(comp, return_counts=True)
    order = labels[np.lexsort((labels, -counts))]
    out = []
    for k, lab in enumerate(order):  # one iteration per component
        fk = f[comp == lab]
        used = np.zeros(mesh.n_vertices, dtype=bool)
        used[fk.ravel()] = True
        remap = np.cumsum(used) - 1
        out.append(TriMesh._unchecked(_ro(np.ascontiguousarray(mesh.vertices[used])),
                                      _ro(np.ascontiguousarray(remap[fk])), f"{mesh.name}[{k}]"))
    return out


def require_welded(mesh: TriMesh, *, weld_tol: float | None = None) -> None:
    """Refuse a mesh most of whose triangles share no vertex with another (an unwelded file).

    Parameters
    ----------
    mesh : TriMesh, as read (:func:`nurbsfit.mesh.read_mesh` welded it with ``weld_tol``)
    weld_tol : float, optional: the tolerance it was read with (named in the message)

    Raises
    ------
    MeshTopologyError
        More than :data:`SOUP_SHARE` of the triangles are isolated.  The message gives the weld tolerance
        that joins the copies (ten times the median distance from a vertex of an isolated triangle to the
        nearest vertex of another triangle, relative to the bounding-box diagonal, rounded up to a power of
        ten) when that is below 1e-3; otherwise it says the triangles lie apart.
    """
    f = np.asarray(mesh.faces, dtype=np.int64)
    if len(f) < 2:
        return
    valence = np.bincount(f.ravel(), minlength=mesh.n_vertices)
    isolated = np.all(valence[f] == 1, axis=1)
    share = float(isolated.mean())
    if share <= SOUP_SHARE:
        return
    from scipy.spatial import cKDTree

    from .normalise import bbox_diagonal

    v = np.asarray(mesh.vertices, dtype=np.float64)
    diag = bbox_diagonal(v)
    rng = np.random.default_rng(0)
    idx = np.nonzero(isolated)[0]
    idx = idx[rng.permutation(len(idx))[:2000]]
    q = f[idx, 0]
    d, j = cKDTree(v).query(v[q], k=4)
    owner = np.full(mesh.n_vertices, -1)
    owner[f.ravel()] = np.repeat(np.arange(len(f)), 3)
    other = np.where(owner[np.minimum(j, mesh.n_vertices - 1)] != idx[:, None], d, np.inf)
    near = float(np.median(other.min(axis=1))) / diag if diag > 0 else np.inf
    given = "" if weld_tol is None else f" (read with weld tolerance {weld_tol:g})"
    head = (f"{mesh.name}: {int(isolated.sum())} of {len(f)} triangles share no vertex with another triangle"
            f"{given}")
    if np.isfinite(near) and 0 < near < 1e-3:
        tol = 10.0 ** np.ceil(np.log10(10 * near))
        raise MeshTopologyError(
            f"{head}, but their corners lie about {near:.2g} of the bounding-box diagonal from another "
            f"triangle's: the file's copies of each vertex differ by round-off; read it with --weld-tol {tol:g} "
            "(or weld it in the exporter)")
    raise MeshTopologyError(f"{head}: it is a set of separate triangles, not a surface; export the scan as a "
                            "connected triangle mesh")


def drop_specks(mesh: TriMesh):
    """The mesh without its specks: components under :data:`SPECK_SHARE` of the triangles, when the largest
    component holds at least ``1 - 5 * SPECK_SHARE`` (95 %) of them.

    Parameters
    ----------
    mesh : TriMesh

    Returns
    -------
    (TriMesh, int, int)
        The mesh (the same object when nothing is dropped; else the kept faces with their vertices, order
        kept, and the same name), the number of components dropped and of their triangles.
    """
    f = np.asarray(mesh.faces, dtype=np.int64)
    if len(f) == 0:
        return mesh, 0, 0
    comp = _face_components(f, mesh.n_vertices)
    counts = np.bincount(comp)
    counts = counts[counts > 0]
    if len(counts) < 2:
        return mesh, 0, 0
    labels_count = np.bincount(comp)
    big = int(np.argmax(labels_count))
    small = labels_count < SPECK_SHARE * len(f)
    small[big] = False
    kept = ~small[comp]
    n_faces_dropped = int(len(f) - kept.sum())
    if labels_count[big] < (1 - 5 * SPECK_SHARE) * len(f) or n_faces_dropped == 0:
        return mesh, 0, 0
    fk = f[kept]
    used = np.zeros(mesh.n_vertices, dtype=bool)
    used[fk.ravel()] = True
    remap = np.cumsum(used) - 1
    out = TriMesh._unchecked(_ro(np.ascontiguousarray(mesh.vertices[used])), _ro(np.ascontiguousarray(remap[fk])),
                             mesh.name)
    n_comp = int(np.count_nonzero(small & (labels_count > 0)))
    return out, n_comp, n_faces_dropped


def speck_note(n_components: int, n_faces: int) -> str:
    """The one-line note of :func:`drop_specks`' work."""
    return (f"{n_components} small separate component(s) ({n_faces} triangles, under "
            f"{100 * SPECK_SHARE:g} % of the mesh each) dropped as scanner debris; delete them in the file to "
            "silence this note")


#: a boundary loop with at most this many edges is a pinhole (one or two missing triangles)
PINHOLE_EDGES = 4
#: meshes with fewer faces are left as they are (a lone triangle or a quad is a surface, not a pinhole)
PINHOLE_MIN_FACES = 100


def close_pinholes(mesh: TriMesh):
    """The mesh with every pinhole closed: boundary loops of at most :data:`PINHOLE_EDGES` edges.

    A loop of three edges gets one triangle, of four two (split along the shorter diagonal that is not an
    edge of the mesh already); the new faces are oriented against the loop's boundary half-edges (so they
    agree with the faces beside them) and come after the mesh's faces.  Meshes under
    :data:`PINHOLE_MIN_FACES` faces are not touched.

    Returns
    -------
    (TriMesh, int, int)
        The mesh (the same object when nothing is closed), the number of pinholes closed and of faces added.
    """
    from .topology import boundary_loops

    f = np.asarray(mesh.faces, dtype=np.int64)
    if len(f) < PINHOLE_MIN_FACES:
        return mesh, 0, 0
    loops = [lp for lp in boundary_loops(mesh) if 3 <= len(lp) <= PINHOLE_EDGES and len(set(lp.tolist())) == len(lp)]
    if not loops:
        return mesh, 0, 0
    x = np.asarray(mesh.vertices, dtype=np.float64)
    edges = set(map(tuple, np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1).tolist()))
    faces = set(map(tuple, np.sort(f, axis=1).tolist()))
    new, n = [], 0
    for lp in loops:
        r = [int(v) for v in lp[::-1]]          # against the boundary half-edges loop[i] -> loop[i + 1]
        if len(r) == 3:
            if tuple(sorted(r)) in faces:        # the three vertices are a face already (a tetrahedron's)
                continue
            new.append(r)
            n += 1
            continue
        a, b, c, d = r
        diag = sorted([(np.linalg.norm(x[a] - x[c]), (a, c)), (np.linalg.norm(x[b] - x[d]), (b, d))])
        for _, (p, q) in diag:
            if tuple(sorted((p, q))) in edges:
                continue
            new += [[a, b, c], [a, c, d]] if (p, q) == (a, c) else [[b, c, d], [b, d, a]]
            n += 1
            break
    if not new:
        return mesh, 0, 0
    f2 = np.concatenate([f, np.array(new, np.int64)])
    out = TriMesh._unchecked(mesh.vertices, _ro(np.ascontiguousarray(f2)), mesh.name)
    return out, n, len(new)


def pinhole_note(n_holes: int, n_faces: int) -> str:
    """The one-line note of :func:`close_pinholes`' work."""
    return (f"{n_holes} pinhole(s) (boundary loops of at most {PINHOLE_EDGES} edges: missing triangles) closed "
            f"with {n_faces} triangle(s); close them in the file to silence this note")


def clean_scan(mesh: TriMesh):
    """What every command does to a scan before its work: :func:`drop_specks`, then :func:`close_pinholes`.

    Returns
    -------
    (TriMesh, dict, list of str)
        The mesh; the counts of what was done, only those that are not zero (``speck_components_removed``,
        ``speck_faces_removed``, ``pinholes_closed``, ``pinhole_faces_added``: for ``summary.json``); and
        the one-line note of each repair.
    """
    mesh, n_specks, n_speck_faces = drop_specks(mesh)   # scanner debris beside the scan
    mesh, n_pin, n_pin_faces = close_pinholes(mesh)     # missing facets, closed after the mesh's faces
    repairs, notes = {}, []
    if n_specks:
        repairs.update(speck_components_removed=n_specks, speck_faces_removed=n_speck_faces)
        notes.append(speck_note(n_specks, n_speck_faces))
    if n_pin:
        repairs.update(pinholes_closed=n_pin, pinhole_faces_added=n_pin_faces)
        notes.append(pinhole_note(n_pin, n_pin_faces))
    return mesh, repairs, notes
