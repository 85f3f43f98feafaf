"""The IGA check (issue 13 item 4): a Poisson problem solved by nutils on a B-spline volume."""

from __future__ import annotations

import builtins
import json

import numpy as np
import pytest

from nurbsfit.cli import main
from nurbsfit.errors import MissingDependencyError
from nurbsfit.spline import Volume, greville, uniform_knots


def _box(n_interior, deform=0.0):
    kn = tuple(uniform_knots(2, n_interior) for _ in range(3))
    g = np.stack(np.meshgrid(*[greville(k, 2) for k in kn], indexing="ij"), axis=-1)
    if deform:
        g = g + deform * np.stack([np.sin(2 * g[..., 1]), np.sin(2 * g[..., 2] + g[..., 0]),
                                   np.cos(2 * g[..., 0])], axis=-1)
    return kn, g


def _hide_nutils(monkeypatch):
    real = builtins.__import__

    def fake(name, *args, **kwargs):
        if name == "nutils" or name.startswith("nutils."):
            raise ImportError("No module named 'nutils'")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake)


def test_refused_without_the_iga_extra(monkeypatch, tmp_path, capsys):
    from nurbsfit.solid.iga import poisson_convergence

    _hide_nutils(monkeypatch)
    kn, g = _box(0)
    with pytest.raises(MissingDependencyError, match=r"nurbsfit\[iga\]"):
        poisson_convergence(Volume(kn, (2, 2, 2), g))
    out = tmp_path / "out"
    rc = main(["solid", "example:plain:3", "-o", str(out), "--check-iga"])
    assert rc == 2
    assert "nurbsfit[iga]" in capsys.readouterr().err
    assert not out.exists()  # refused before any work: no output folder


def test_affine_box_solves_a_quadratic_solution_exactly():
    """On an affine map a quadratic u* lies in the degree-2 space: the Galerkin solution is u* itself."""
    pytest.importorskip("nutils")
    from nurbsfit.solid.iga import poisson_convergence

    kn, g = _box(1)
    A = np.array([[2.0, 0.3, 0.1], [0.0, 1.0, 0.2], [0.1, 0.0, 1.5]])
    r = poisson_convergence(Volume(kn, (2, 2, 2), g @ A.T + 1.0), levels=1, solution="quadratic")
    lv = r["levels"][0]
    assert lv["n_elements"] == 8 and lv["n_dofs"] == 64
    assert lv["l2_error"] < 1e-11 and lv["h1_error"] < 1e-10


def test_rates_on_a_deformed_box_are_optimal():
    """L2 ~ h^3, H1 ~ h^2 for degree 2 (within 0.3) under two h-refinements of a curved box."""
    pytest.importorskip("nutils")
    from nurbsfit.solid.iga import poisson_convergence

    kn, g = _box(0, deform=0.06)
    r = poisson_convergence(Volume(kn, (2, 2, 2), g * np.array([2.0, 1.0, 1.5])), levels=3)
    assert [lv["n_elements"] for lv in r["levels"]] == [1, 8, 64]
    e = [lv["l2_error"] for lv in r["levels"]]
    assert e[0] > e[1] > e[2]
    assert r["expected_rates"] == {"l2": 3, "h1": 2}
    assert abs(r["rates"]["l2"][-1] - 3) <= 0.3 and abs(r["rates"]["h1"][-1] - 2) <= 0.3
    assert r["within_0.3"] is True


def test_cli_check_iga_reports_in_the_summary(tmp_path):
    pytest.importorskip("nutils")
    out = tmp_path / "out"
    assert main(["solid", "example:plain:3", "-o", str(out), "--quiet", "--check-iga", "--iga-levels", "1"]) == 0
    s = json.loads((out / "summary.json").read_text())
    iga = s["iga"]
    assert iga["solver"] == "nutils" and len(iga["levels"]) == 1 and iga["rates"] == {"l2": [], "h1": []}
    assert 0 < iga["levels"][0]["l2_error"] < iga["levels"][0]["h1_error"]
    assert "iga" in s["seconds"]


def test_conjugate_gradients_path_matches_the_direct_solve(monkeypatch):
    """Large levels are solved by CG (the sparse LU fills in): same errors as nutils' direct solve."""
    pytest.importorskip("nutils")
    import nurbsfit.solid.iga as iga

    kn, g = _box(0, deform=0.06)
    V = Volume(kn, (2, 2, 2), g)
    direct = iga.poisson_convergence(V, levels=2)
    monkeypatch.setattr(iga, "_DIRECT_MAX_DOFS", 30)  # level 1 (64 unknowns) by CG
    cg = iga.poisson_convergence(V, levels=2)
    for a, b in zip(direct["levels"], cg["levels"]):
        assert b["l2_error"] == pytest.approx(a["l2_error"], rel=1e-7)
        assert b["h1_error"] == pytest.approx(a["h1_error"], rel=1e-7)
