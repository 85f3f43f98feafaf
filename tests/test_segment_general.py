"""The general layout (segment/_general.py): any genus, any number of boundary loops.

Oracles: the Euler characteristic of the generated plates (genus and loops from V - E + F and the
boundary), and properties of a conforming quad layout that do not depend on how it was found:
every face labelled, every patch a disk whose boundary passes its four corners in order, and every
corner of one patch that lies on another patch's boundary is a corner of that patch too (no
T-junction), so that the poly-NURBS seams can be shared.
"""

import numpy as np
import pytest

from nurbsfit.errors import InputError
from nurbsfit.examples.handles import holed_plate
from nurbsfit.mesh import orient_faces, topology
from nurbsfit.mesh.facets import mesh_volume
from nurbsfit.segment import segment
from nurbsfit.segment._meshgraph import edge_graph, patch_boundary, patch_is_disk


@pytest.mark.parametrize("kw, genus, loops", [
    (dict(holes=2), 2, 0), (dict(holes=3), 3, 0), (dict(holes=2, closed=False), 0, 3),
    (dict(holes=1, punched=2), 1, 2), (dict(holes=2, punched=1), 2, 1)])
def test_holed_plate_topology(kw, genus, loops):
    m = holed_plate(**kw)
    rep = topology(m)
    assert (rep.genus, len(rep.boundary_loops), rep.n_components) == (genus, loops, 1)
    assert len(rep.nonmanifold_edges) == 0 and len(rep.nonmanifold_vertices) == 0
    # Euler characteristic from the counts, independent of topology()
    e = np.unique(np.sort(np.concatenate([m.faces[:, [0, 1]], m.faces[:, [1, 2]], m.faces[:, [2, 0]]]), axis=1), axis=0)
    assert m.n_vertices - len(e) + m.n_faces == 2 - 2 * genus - loops
    if kw.get("closed", True) and not kw.get("punched"):
        assert mesh_volume(m.vertices, m.faces) > 0          # outward


def _check_layout(mesh, seg):
    mesh = orient_faces(mesh, outward=True)
    g = edge_graph(mesh)
    lab = np.asarray(seg.labels)
    assert lab.min() == 0 and lab.max() == seg.n_patches - 1
    corner_set = {}
    loops = []
    for k in range(seg.n_patches):
        ok, why = patch_is_disk(g, lab, k)
        assert ok, f"patch {k}: {why}"
        loop, _ = patch_boundary(g, lab, k)[0]
        pos = {int(v): i for i, v in enumerate(loop)}
        cs = [int(c) for c in seg.corners[k]]
        assert len(set(cs)) == 4 and all(c in pos for c in cs)
        idx = [pos[c] for c in cs]
        # the four corners in loop order (one cyclic rotation is increasing), either orientation
        d = np.diff(idx + idx[:1]) % len(loop)
        dr = np.diff(idx[::-1] + idx[-1:]) % len(loop)
        assert d.sum() == len(loop) or dr.sum() == len(loop)
        loops.append(set(pos))
        for c in cs:
            corner_set.setdefault(c, set()).add(k)
    for c, ks in corner_set.items():
        for k in range(seg.n_patches):
            if c in loops[k]:
                assert k in ks, f"vertex {c} is a corner of patches {sorted(ks)} and on the side of patch {k}"


@pytest.mark.parametrize("kw", [dict(holes=2, resolution=16), dict(holes=2, closed=False, resolution=16)],
                         ids=["genus2", "pants"])
def test_general_layout_is_conforming(kw):
    m = holed_plate(**kw)
    seg = segment(m, patches="fit")
    assert seg.method.startswith("general")
    assert seg.info["genus"] == (2 if kw.get("closed", True) else 0)
    _check_layout(m, seg)
    assert seg.n_vertices.min() >= 50                      # the rule for meshes of >= 2000 vertices
    assert np.isfinite(seg.aspect_ratio).all() and seg.aspect_ratio.max() <= 4.0


def test_general_layout_refuses_a_patch_count():
    with pytest.raises(InputError, match="cannot be asked for"):
        segment(holed_plate(holes=2, closed=False), patches=12)


def test_closed_pipeline_subdivides_a_mesh_too_coarse_for_the_general_layout(tmp_path, monkeypatch):
    """A mesh the general layout cannot cut (here: made so below 3000 vertices) is segmented and fitted as
    its midpoint subdivision by the closed pipeline (the same triangles), which says so; the result is
    watertight.  (Few partition tries, so that the coarse mesh fails fast.)"""
    import nurbsfit.segment._general as gen
    from nurbsfit.errors import MeshTopologyError
    from nurbsfit.pipeline.closed import reconstruct_closed

    # the layout found on this plate since regions are merged; a region split that fails below 3000
    # vertices stands for a mesh the layout cannot cut
    split = gen._split_region

    def coarse_fails(x, *a, **k):
        return (None, None, None) if len(x) < 3000 else split(x, *a, **k)

    monkeypatch.setattr(gen, "_split_region", coarse_fails)
    monkeypatch.setattr(gen, "ATTEMPTS", 3)
    m = holed_plate(holes=2)
    with pytest.raises(MeshTopologyError, match="no partition"):
        segment(m, patches="fit")
    run = reconstruct_closed(m, tmp_path, degrees=(3, 3), knots=(3, 3), formats="json")
    s = run.summary
    assert any("midpoint subdivision" in n for n in s["notes"])
    assert s["topology"]["genus"] == 2
    assert s["max_seam_gap_rel"] <= 1e-9
    assert s["max_distance_rel"] < 0.02


def _corner_positions(mesh, seg):
    x = np.asarray(mesh.vertices)
    return sorted(tuple(np.round(np.sort(x[c], axis=0).ravel(), 9)) for c in seg.corners)


def test_general_layout_does_not_depend_on_vertex_or_face_order():
    """The same surface with its vertices and faces shuffled (and each face's vertices rotated) gets the
    same layout: the same patch corners at the same positions and the same triangles per patch.  Seeds
    start at an extreme point in a seeded direction, and equal distances on the regular plate are ordered
    by a hash of the position, not by vertex number."""
    from nurbsfit.mesh import TriMesh

    m = holed_plate(holes=2, closed=False)
    rng = np.random.default_rng(7)
    pv = rng.permutation(m.n_vertices)
    fp = rng.permutation(m.n_faces)
    inv = np.argsort(pv)
    m2 = TriMesh(vertices=m.vertices[pv], faces=np.roll(inv[m.faces][fp], 1, axis=1), name="shuffled")
    s1, s2 = segment(m, patches="fit"), segment(m2, patches="fit")
    assert s1.n_patches == s2.n_patches
    assert _corner_positions(m, s1) == _corner_positions(m2, s2)
    # the same triangles together: face fp[i] of m is face i of m2
    pairs = set(zip(np.asarray(s1.labels)[fp].tolist(), np.asarray(s2.labels).tolist()))
    assert len(pairs) == s1.n_patches


def test_merging_round_regions_gives_fewer_patches(monkeypatch):
    """Every merge of two regions removes two junctions and so two quads: the layout with the merge levels
    has fewer patches than the plain Voronoi partition's (merging switched off), and stays conforming."""
    import nurbsfit.segment._general as gen

    m = holed_plate(holes=2, closed=False)
    merged = segment(m, patches="fit")
    _check_layout(m, merged)
    monkeypatch.setattr(gen, "MERGE_LEVELS", ())
    plain = segment(m, patches="fit")
    assert merged.info["regions"] < plain.info["regions"]
    assert merged.n_patches < plain.n_patches
