"""Variants of scans the defaults had not seen (benchmarks/bench_unseen.py): each fix with the case it fixes.

* Part of the faces wound the other way: ``surface`` refused the mesh ("edges whose faces are oriented
  inconsistently") although ``segment`` and ``solid`` orient it; now the surface pipeline orients it too
  and counts the flipped faces in ``summary.json["repairs"]["reoriented_faces"]``.  Oracle: the fit of the
  consistently oriented mesh (the same points and parameters up to the map's orientation, so the same RMS).
"""

from __future__ import annotations

import json

import numpy as np
import pytest


def _sheet():
    from nurbsfit.examples import carpet_sheet

    return carpet_sheet(12, seed=0)


def _flip_part(mesh, share=0.3):
    from nurbsfit.mesh import TriMesh

    f = np.array(mesh.faces)
    c = np.asarray(mesh.vertices)[f].mean(axis=1)
    d = np.linalg.norm(c - c[0], axis=1)
    sel = d <= np.quantile(d, share)
    f[sel] = f[sel][:, ::-1]
    return TriMesh(vertices=np.array(mesh.vertices), faces=f, name="flipped"), int(sel.sum())


def test_surface_orients_partly_flipped_disk(tmp_path):
    from nurbsfit.mesh import topology
    from nurbsfit.pipeline.surface import reconstruct

    mesh = _sheet()
    bad, n_flipped = _flip_part(mesh)
    assert not topology(bad).oriented and n_flipped > 10
    ref = reconstruct(mesh, tmp_path / "ref", degrees=(3, 3), knots=(2, 2), formats="")
    run = reconstruct(bad, tmp_path / "bad", degrees=(3, 3), knots=(2, 2), formats="")
    s = json.loads((tmp_path / "bad" / "summary.json").read_text())
    # the smaller set is flipped back (the majority orientation is kept)
    assert s["repairs"]["reoriented_faces"] == min(n_flipped, mesh.n_faces - n_flipped)
    assert run.summary["rms_distance"] == pytest.approx(ref.summary["rms_distance"], rel=1e-6)
    assert run.summary["max_distance"] == pytest.approx(ref.summary["max_distance"], rel=1e-6)


def test_surface_still_refuses_two_components(tmp_path):
    from nurbsfit.errors import NurbsfitError
    from nurbsfit.mesh import TriMesh
    from nurbsfit.pipeline.surface import reconstruct

    mesh = _sheet()
    v = np.asarray(mesh.vertices)
    two = TriMesh(vertices=np.vstack([v, v + [5.0, 0, 0]]),
                  faces=np.vstack([mesh.faces, np.asarray(mesh.faces) + len(v)]), name="two")
    with pytest.raises(NurbsfitError, match="components"):
        reconstruct(two, tmp_path / "two", degrees=(3, 3), knots=(2, 2), formats="")
    assert not (tmp_path / "two").exists() or not any((tmp_path / "two").iterdir())
