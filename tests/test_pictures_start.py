"""Pictures.start (pipeline/_common.py): a picture drawn by a forked child process, so that it overlaps
the caller's next steps; same file, same skip-and-warn and error behaviour as Pictures.draw."""

from __future__ import annotations

import os
import time
import warnings

import pytest

from nurbsfit.errors import MissingDependencyError, NurbsfitWarning
from nurbsfit.pipeline._common import Pictures


def _write_pid(text, path):
    from nurbsfit._atomic import atomic_path

    with atomic_path(path) as tmp:
        with open(tmp, "w") as f:
            f.write(f"{text} {os.getpid()}")
    return path


def _missing(path):
    raise MissingDependencyError("matplotlib", "viz", "the PNG pictures")


def _fails(path):
    raise ValueError(f"cannot draw {path}")


def _slow(path):
    time.sleep(30)
    return _write_pid("late", path)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_start_draws_in_a_child_and_returns_what_draw_returns(tmp_path):
    with Pictures() as pics:
        h = pics.start(_write_pid, "drawn", tmp_path / "a.png")
        inline = pics.draw(_write_pid, "drawn", tmp_path / "b.png")
        got = h.result()
    assert got == tmp_path / "a.png" and inline == tmp_path / "b.png"
    text, pid = (tmp_path / "a.png").read_text().split()
    assert text == "drawn" and int(pid) != os.getpid()  # drawn by another process
    assert (tmp_path / "b.png").read_text().split()[1] == str(os.getpid())


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_start_skips_a_missing_extra_with_one_warning_and_reraises_errors(tmp_path):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with Pictures() as pics:
            assert pics.start(_missing, tmp_path / "m.png").result() is None
            assert pics.skipped == ["m.png"] and "nurbsfit[viz]" in str(pics.error)
            h = pics.start(_fails, tmp_path / "e.png")
            with pytest.raises(ValueError, match="cannot draw"):
                h.result()
    msgs = [str(w.message) for w in caught if issubclass(w.category, NurbsfitWarning)]
    assert len(msgs) == 1 and "m.png" in msgs[0] and "nurbsfit[viz]" in msgs[0]
    assert not (tmp_path / "m.png").exists() and not (tmp_path / "e.png").exists()


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_an_uncollected_child_is_stopped_when_the_context_is_left(tmp_path):
    t0 = time.perf_counter()
    with pytest.raises(RuntimeError):
        with Pictures() as pics:
            h = pics.start(_slow, tmp_path / "s.png")
            pid = h._pid
            raise RuntimeError("the caller failed")
    assert time.perf_counter() - t0 < 10
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, os.WNOHANG)  # killed and reaped
    assert not (tmp_path / "s.png").exists()


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_a_later_draw_of_the_same_picture_collects_the_started_child(tmp_path):
    """Code that draws a picture (draw(func, ..., path)) gets the child's result when the caller
    started the same func for the same path earlier: drawn once, by the child."""
    from nurbsfit.pipeline._common import draw

    with Pictures() as pics:
        pics.start(_write_pid, "early", tmp_path / "c.png")
        got = draw(_write_pid, "early", tmp_path / "c.png")  # the module function, as write_hybrid_outputs
        assert got == tmp_path / "c.png"
        assert int((tmp_path / "c.png").read_text().split()[1]) != os.getpid()
        again = draw(_write_pid, "late", tmp_path / "c.png")  # collected: a new draw is inline
    assert again == tmp_path / "c.png" and (tmp_path / "c.png").read_text() == f"late {os.getpid()}"
