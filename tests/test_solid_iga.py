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
    assert iga["solver"] == "nutils" and len(iga["levels"]) == 1 and iga["rates"] == {"l2": [], "h1": [], "h1_full": []}
    assert 0 < iga["levels"][0]["l2_error"] < iga["levels"][0]["h1_error"]
    assert "iga" in s["seconds"]


@pytest.mark.parametrize("preconditioner", ["amg", "jacobi"])
def test_conjugate_gradients_path_matches_the_direct_solve(monkeypatch, preconditioner):
    """Large levels are solved by CG (the sparse LU fills in): same errors as nutils' direct solve."""
    pytest.importorskip("nutils")
    import nurbsfit.solid.iga as iga

    kn, g = _box(1, deform=0.06)
    V = Volume(kn, (2, 2, 2), g)
    direct = iga.poisson_convergence(V, levels=2)
    assert [lv["solver"] for lv in direct["levels"]] == ["direct", "direct"]
    monkeypatch.setattr(iga, "_DIRECT_MAX_DOFS", 100)  # level 1 (216 unknowns) by CG
    cg = iga.poisson_convergence(V, levels=2, preconditioner=preconditioner)
    assert cg["levels"][1]["solver"] == f"conjugate gradients ({preconditioner})"
    assert cg["levels"][1]["cg_iterations"] > 0
    for a, b in zip(direct["levels"], cg["levels"]):
        assert b["l2_error"] == pytest.approx(a["l2_error"], rel=1e-7)
        assert b["h1_error"] == pytest.approx(a["h1_error"], rel=1e-7)


def test_rates_do_not_depend_on_the_units_but_the_full_h1_norms_do():
    """Scaling the volume by s (same u* in the normalised coordinates) scales the L2 error by
    s^(3/2) and the H1 seminorm error by s^(1/2): their rates are unchanged, the full H1 norm's
    (L2 and seminorm summed in the volume's units) are not -- why "h1" is the seminorm's rate."""
    pytest.importorskip("nutils")
    from nurbsfit.solid.iga import poisson_convergence

    kn, g = _box(0, deform=0.06)
    a = poisson_convergence(Volume(kn, (2, 2, 2), g), levels=2)
    s = 100.0
    b = poisson_convergence(Volume(kn, (2, 2, 2), s * g + 3.0), levels=2)
    for la, lb in zip(a["levels"], b["levels"]):
        assert lb["l2_error"] == pytest.approx(s ** 1.5 * la["l2_error"], rel=1e-8)
        assert lb["h1_seminorm_error"] == pytest.approx(s ** 0.5 * la["h1_seminorm_error"], rel=1e-8)
    assert b["rates"]["l2"] == pytest.approx(a["rates"]["l2"], abs=1e-8)
    assert b["rates"]["h1"] == pytest.approx(a["rates"]["h1"], abs=1e-8)
    # at size 100 the full H1 norm is the L2 error's (rate ~3), at size 1 it is mostly the seminorm's
    assert b["rates"]["h1_full"][0] == pytest.approx(b["rates"]["l2"][0], abs=0.05)
    assert abs(b["rates"]["h1_full"][0] - a["rates"]["h1_full"][0]) > 0.3


def test_element_errors_sum_to_the_global_errors_and_parallel_agrees():
    pytest.importorskip("nutils")
    from nurbsfit.solid.iga import poisson_convergence

    kn, g = _box(1, deform=0.06)
    V = Volume(kn, (2, 2, 2), g * np.array([2.0, 1.0, 1.5]))
    r = poisson_convergence(V, levels=2, element_errors=True)
    for lv, shape in zip(r["levels"], [(2, 2, 2), (4, 4, 4)]):
        el2, eh1 = lv["element_l2_sq"], lv["element_h1_seminorm_sq"]
        assert el2.shape == shape and eh1.shape == shape and np.all(el2 > 0) and np.all(eh1 > 0)
        assert np.sqrt(el2.sum()) == pytest.approx(lv["l2_error"], rel=1e-12)
        assert np.sqrt(eh1.sum()) == pytest.approx(lv["h1_seminorm_error"], rel=1e-12)
    p2 = poisson_convergence(V, levels=2, nprocs=2)  # nutils' element loops forked in two
    for a, b in zip(r["levels"], p2["levels"]):
        assert b["l2_error"] == pytest.approx(a["l2_error"], rel=1e-10)
        assert b["h1_error"] == pytest.approx(a["h1_error"], rel=1e-10)
        assert "element_l2_sq" not in b


def test_sines_solution_converges_at_the_optimal_rates():
    pytest.importorskip("nutils")
    from nurbsfit.solid.iga import poisson_convergence

    kn, g = _box(1, deform=0.06)
    r = poisson_convergence(Volume(kn, (2, 2, 2), g * np.array([2.0, 1.0, 1.5])), levels=3, solution="sines")
    assert [lv["n_elements"] for lv in r["levels"]] == [8, 64, 512]
    assert r["solution"].startswith("sin(pi y0) sin(pi y1) sin(pi y2)")
    assert abs(r["rates"]["l2"][-1] - 3) <= 0.3 and abs(r["rates"]["h1"][-1] - 2) <= 0.3


@pytest.mark.parametrize("kwargs, parameter", [({"nprocs": 0}, "nprocs"), ({"nprocs": 1.5}, "nprocs"),
                                               ({"preconditioner": "ilu"}, "preconditioner"),
                                               ({"solution": "cubic"}, "solution"), ({"levels": 0}, "levels")])
def test_bad_options_are_refused_naming_the_keyword(kwargs, parameter):
    pytest.importorskip("nutils")
    from nurbsfit.errors import InputError
    from nurbsfit.solid.iga import poisson_convergence

    kn, g = _box(0)
    with pytest.raises(InputError) as e:
        poisson_convergence(Volume(kn, (2, 2, 2), g), **kwargs)
    assert e.value.parameter == parameter


@pytest.mark.parametrize("solution", ["smooth", "sines", "quadratic"])
def test_manufactured_sources_are_minus_the_laplacian(solution):
    """The closed-form f of each manufactured solution equals -Δu* (nutils' own second derivatives)."""
    pytest.importorskip("nutils")
    from nutils import function

    from nurbsfit.solid import iga

    kn, g = _box(0, deform=0.06)
    V = Volume(kn, (2, 2, 2), 7.0 * g + 2.0)
    topo, basis, geom = iga._space(V)
    lo, d = np.full(3, 1.5), 9.0
    u, f = iga._manufactured(solution, geom, lo, d)
    smp = topo.sample("gauss", 3)
    lap, fv = smp.eval([function.laplace(u, geom), f])
    assert np.max(np.abs(fv)) > 0
    np.testing.assert_allclose(-lap, fv, rtol=1e-9, atol=1e-12 * np.max(np.abs(fv)))
