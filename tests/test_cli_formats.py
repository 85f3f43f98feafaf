"""``--formats`` on ``nurbsfit surface``: the interchange files hold the fitted surface."""

import numpy as np
import pytest

from nurbsfit.cli import main
from nurbsfit.examples import carpet_sheet
from nurbsfit.mesh import write_mesh
from nurbsfit.spline import read_nurbsfit


@pytest.fixture
def sheet(tmp_path):
    path = tmp_path / "sheet.stl"
    write_mesh(carpet_sheet(), path)
    return path


def test_surface_formats_agree_with_the_native_file(sheet, tmp_path):
    from nurbsfit.io import read_gismo

    out = tmp_path / "out"
    fmts = "xml,step" if _have_ocp() else "xml"
    assert main(["surface", str(sheet), "-o", str(out), "--quiet", "--degrees", "3", "2",
                 "--knots", "3", "4", "--formats", fmts]) == 0
    ref = read_nurbsfit(out / "surface.json")
    uv = np.random.default_rng(0).uniform(0, 1, (500, 2))
    xml = read_gismo(out / "surface.xml")
    assert np.max(np.abs(xml.evaluate(uv) - ref.evaluate(uv))) <= 1e-12
    if _have_ocp():
        from nurbsfit.io import read_step

        (step,) = read_step(out / "surface.step")
        # OpenCascade may reparametrise nothing here: same knots, same degrees
        assert step.degrees == ref.degrees
        assert np.max(np.abs(step.evaluate(uv) - ref.evaluate(uv))) <= 1e-9 * np.abs(ref.control_points).max()
    assert not (out / "surface.iges").exists()  # only what was asked for


def test_unknown_format_is_bad_input(sheet, tmp_path, capsys):
    rc = main(["surface", str(sheet), "-o", str(tmp_path / "o"), "--quiet", "--degrees", "3", "3",
               "--knots", "2", "2", "--formats", "dwg"])
    assert rc == 2 and "dwg" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def _have_ocp():
    from nurbsfit.io.cad import have_ocp

    return have_ocp()


@pytest.mark.parametrize("command", ["surface", "patches"])
def test_step_without_the_cad_extra_is_refused_before_any_work(sheet, tmp_path, capsys, monkeypatch, command):
    """Without OpenCascade, ``--formats step`` is refused at once, naming the extra; nothing is written."""
    import sys

    import nurbsfit.mesh

    monkeypatch.setitem(sys.modules, "OCP", None)  # as on the bare install

    def no_read(*a, **k):
        raise AssertionError("the mesh was read before the formats were checked")

    monkeypatch.setattr(nurbsfit.mesh, "read_mesh", no_read)
    out = tmp_path / "o"
    rc = main([command, str(sheet), "-o", str(out), "--quiet", "--degrees", "3", "3", "--knots", "2", "2",
               "--formats", "xml,step"])
    err = capsys.readouterr().err
    assert rc == 2 and "nurbsfit[cad]" in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_interchange_written_by_the_forked_child_equals_inline(tmp_path):
    """pipeline._common.start_interchange (a child process writes STEP/IGES while the pictures are
    drawn): the same files, byte for byte, as write_interchange inline; its errors reach the caller."""
    if not _have_ocp():
        pytest.skip("OpenCascade (extra cad) not installed")
    from nurbsfit.examples import saddle_bspline
    from nurbsfit.pipeline._common import _Forked, start_interchange, write_interchange

    surf = saddle_bspline()
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    job = start_interchange(surf, a, "surface", "iges,xml")
    assert isinstance(job, _Forked)
    got, notes = job.result()
    want, notes2 = write_interchange(surf, b, "surface", "iges,xml")
    assert [p.name for p in got] == [p.name for p in want] == ["surface.iges", "surface.xml"]
    assert notes == notes2
    for p, q in zip(got, want):
        ta, tb = p.read_bytes(), q.read_bytes()
        if p.suffix == ".iges":  # IGES holds the date and the file name in its start/global sections
            # (column 73 of each line names its section; the date line is the global section's 4th)
            ta, tb = ([ln for ln in t.split(b"\n") if ln[72:73] not in (b"S", b"G")] for t in (ta, tb))
        assert ta == tb
    blocker = tmp_path / "file"
    blocker.write_text("x")
    job = start_interchange(surf, blocker, "surface", "iges")
    with pytest.raises(Exception) as forked:
        job.result()
    with pytest.raises(Exception) as inline:
        write_interchange(surf, blocker, "surface", "iges")
    assert type(forked.value) is type(inline.value)


def test_interchange_is_written_inline_beside_other_threads(tmp_path):
    """No fork while another (non-daemon) thread runs: a forked child could wait for its locks."""
    import threading

    pytest.importorskip("OCP", reason="IGES output needs the 'cad' extra (cadquery-ocp-novtk)")

    from nurbsfit.examples import saddle_bspline
    from nurbsfit.pipeline._common import _Inline, start_interchange

    stop = threading.Event()
    t = threading.Thread(target=stop.wait)
    t.start()
    try:
        job = start_interchange(saddle_bspline(), tmp_path, "surface", "iges,xml")
        assert isinstance(job, _Inline)
        written, _ = job.result()
    finally:
        stop.set()
        t.join()
    assert sorted(p.name for p in written) == ["surface.iges", "surface.xml"]
