"""Bad input across the commands: exit code 2, one line naming the problem, no output left behind."""

import pytest

from conftest import data_path
from nurbsfit.cli import main


@pytest.fixture
def garbage(tmp_path):
    p = tmp_path / "bad.stl"
    p.write_text("solid nothing here\n")
    return p


@pytest.mark.parametrize("argv", [
    ["inspect", "{bad}"],
    ["parametrize", "{bad}", "-o", "{out}"],
    ["surface", "{bad}", "-o", "{out}", "--degrees", "3", "3", "--knots", "4", "4"],
    ["patches", "{bad}", "-o", "{out}", "--degrees", "3", "3", "--knots", "4", "4"],
    ["solid", "{bad}", "-o", "{out}"],
    ["convert", "{bad}", "{out}/x.json"],
])
def test_bad_file_exits_2_with_one_line_and_no_output(argv, garbage, tmp_path, capsys):
    out = tmp_path / "out"
    rc = main([a.format(bad=garbage, out=out) for a in argv])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and "bad.stl" in err and "error" in err
    assert not out.exists()


def test_too_many_control_points_is_refused(tmp_path, capsys):
    mesh = data_path("open/face_fran_cut.stl")
    out = tmp_path / "o"
    rc = main(["surface", str(mesh), "-o", str(out), "--degrees", "3", "3", "--knots", "100", "100"])
    err = capsys.readouterr().err
    assert rc == 2 and "10816 control points for only 2205 points" in err
    assert not out.exists()


def test_annulus_is_fitted_as_patches_not_refused(tmp_path, capsys):
    """Issue 12: an annulus (2 boundary loops) is no longer refused: segmented into 4 C1 patches."""
    import json

    mesh = data_path("open/powerplant_annulus_gismo.stl")
    out = tmp_path / "o"
    rc = main(["surface", str(mesh), "-o", str(out), "--degrees", "3", "3", "--knots", "4", "4", "--formats", "json",
               "--quiet"])
    assert rc == 0, capsys.readouterr().err
    s = json.loads((out / "summary.json").read_text())
    assert s["topology"]["boundary_loops"] == 2 and s["n_patches"] == 4
    assert s["max_seam_gap"] <= 1e-9 * s["bbox_diagonal"]


def test_library_parameter_names_become_flags():
    """A library error naming a parameter (``exc.parameter``) is shown with the command's flag."""
    from nurbsfit import cli
    from nurbsfit.errors import InputError

    parser = cli.build_parser()
    args = parser.parse_args(["surface", "x.stl", "-o", "out"])
    flags = cli._dest_flags(parser, "surface")
    assert flags["degree_range"] == "--degree-range"
    args._flags = flags
    exc = InputError("degree_range must hold two pairs; degree_range_extra stays", parameter="degree_range")
    msg = cli._flag_names(str(exc), exc, args)
    assert msg == "--degree-range must hold two pairs; degree_range_extra stays"
    plain = InputError("degree_range is wrong")
    assert cli._flag_names(str(plain), plain, args) == "degree_range is wrong"


def test_output_that_is_a_file_is_refused(tmp_path, capsys):
    from nurbsfit.examples import carpet_sheet
    from nurbsfit.mesh import write_mesh

    mesh = write_mesh(carpet_sheet(8), tmp_path / "sheet.stl")
    target = tmp_path / "taken"
    target.write_text("keep me\n")
    rc = main(["surface", str(mesh), "-o", str(target), "--degrees", "2", "2", "--knots", "1", "1", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "exists and is not a folder" in err and "-o/--output" in err
    assert target.read_text() == "keep me\n"


def test_a_bug_exits_1_with_one_line_and_debug_shows_it(tmp_path, capsys, monkeypatch):
    import nurbsfit.mesh
    from nurbsfit.examples import carpet_sheet
    from nurbsfit.mesh import write_mesh

    mesh = write_mesh(carpet_sheet(8), tmp_path / "sheet.stl")

    def broken(*a, **k):
        raise ZeroDivisionError("simulated bug")

    monkeypatch.setattr(nurbsfit.mesh, "read_mesh", broken)
    argv = ["inspect", str(mesh)]
    assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "internal error (ZeroDivisionError: simulated bug)" in err
    assert "--debug" in err
    with pytest.raises(ZeroDivisionError):
        main(argv + ["--debug"])
