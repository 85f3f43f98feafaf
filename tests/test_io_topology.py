"""Multipatch topology recomputed from the geometry, against G+Smo's computeTopology."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import data_path

from nurbsfit.errors import InputError
from nurbsfit.io import match_interfaces, read_gismo
from nurbsfit.spline import SIDES

gs = pytest.importorskip("pygismo", reason="pygismo (extra 'gismo') is the topology oracle")


def _key(a, sa, b, sb):
    return (a, sa, b, sb) if (a, sa) < (b, sb) else (b, sb, a, sa)


def _gismo_topology(path):
    mp = gs.core.gsMultiPatch()
    for g in gs.io.gsFileData(str(path)).getAll():
        mp.addPatch(g)
    assert mp.computeTopology(1e-6, False, False)
    itfs = {_key(i.first().patchIndex(), SIDES[i.first().side().index() - 1],
                 i.second().patchIndex(), SIDES[i.second().side().index() - 1]) for i in mp.interfaces()}
    return itfs, len(mp.boundaries())


@pytest.mark.parametrize("name", ["duck_brep_gismo.xml", "fichera.xml", "twisted_fichera.xml"])
def test_matched_sides_equal_gismo_compute_topology(name):
    path = data_path(f"splines/{name}")
    m = match_interfaces(read_gismo(path))
    ours = {_key(i["patches"][0], i["sides"][0], i["patches"][1], i["sides"][1]) for i in m.interfaces}
    theirs, n_bnd = _gismo_topology(path)
    assert ours == theirs
    assert len(m.boundaries) == n_bnd


@pytest.mark.parametrize("name", ["fichera.xml", "twisted_fichera.xml"])
def test_orientation_and_flip_equal_the_files(name):
    """These files' stored interfaces are consistent with their geometry: same maps and flips."""
    mp = read_gismo(data_path(f"splines/{name}"))
    m = match_interfaces(mp)

    def table(itfs):
        out = {}
        for i in itfs:
            (a, b), (sa, sb) = i["patches"], i["sides"]
            if (a, sa) > (b, sb):  # express from the other patch: invert the map
                inv = [0] * len(i["orientation"])
                flip = [False] * len(inv)
                for d, e in enumerate(i["orientation"]):
                    inv[e], flip[e] = d, i["flip"][d]
                out[(b, sb, a, sa)] = (inv, flip)
            else:
                out[(a, sa, b, sb)] = (list(i["orientation"]), list(i["flip"]))
        return out

    assert table(m.interfaces) == table(mp.interfaces)


def test_matched_interfaces_glue_coinciding_sides():
    m = match_interfaces(read_gismo(data_path("splines/duck_brep_gismo.xml")))
    assert len(m.interfaces) == 12 and not m.boundaries  # a closed surface
    for itf in m.interfaces:
        (a, b), (sa, sb) = itf["patches"], itf["sides"]
        ta = "uv".index(sa[0]) ^ 1  # tangential direction of side a
        t = np.linspace(0.0, 1.0, 17)
        pa = m.patches[a].boundary(sa).evaluate(t)
        pb = m.patches[b].boundary(sb).evaluate(1.0 - t if itf["flip"][ta] else t)
        assert np.abs(pa - pb).max() < 1e-6 * np.abs(pa).max()


def test_match_interfaces_needs_surfaces_or_volumes():
    from nurbsfit.spline import Curve, uniform_knots

    c = Curve((uniform_knots(1, 0),), (1,), np.eye(2, 3))
    with pytest.raises(InputError, match="all surfaces or all volumes"):
        match_interfaces([c, c])
