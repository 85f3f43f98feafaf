"""Interruption, orphaned workers and concurrent runs (issue 14): ``nurbsfit surface`` in subprocesses.

* SIGINT / SIGTERM a few seconds into a hybrid optimisation: exit 130 within 2 s, the best surface
  so far written (``summary.json`` with ``"status": "interrupted"``, a readable ``surface.json``),
  no temporary file left.
* SIGKILL of the main process: its pool workers are gone within ~2 s (they die with the parent).
* Two runs writing one ``-o`` folder: the second is refused while the first holds the folder, and
  the folder ends with one consistent set of files.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc (Linux)")

SRC = Path(__file__).resolve().parents[1] / "src"
CLI = "from nurbsfit.cli import main; main()"  # as the installed `nurbsfit` script runs it


@pytest.fixture(scope="module")
def mesh_file(tmp_path_factory):
    from nurbsfit.examples import carpet_sheet
    from nurbsfit.mesh import write_mesh

    path = tmp_path_factory.mktemp("interrupt") / "carpet.stl"
    write_mesh(carpet_sheet(30, seed=1), path)
    return path


def _start(mesh, out, *extra):
    env = dict(os.environ, PYTHONPATH=str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               OPENBLAS_NUM_THREADS="1")
    # the paper objective has no early stopping: the search runs until it is stopped
    args = ["surface", str(mesh), "-o", str(out), "--quiet", *extra]
    # SIGINT as a terminal sends it (a background job may have inherited it ignored)
    return subprocess.Popen([sys.executable, "-c", CLI, *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


LONG = ("--objective", "paper", "--generations", "100000", "--population", "24", "--jobs", "2")


def _children(pid: int) -> list:
    """Pids whose parent is ``pid`` (from /proc/*/stat), zombies left out."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                stat = fh.read()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(entry))
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("State:"):
                    return "Z" not in line.split()[1]
    except OSError:
        return False
    return True


def _wait_for_workers(proc, n=2, timeout=120.0) -> list:
    """The pool workers of ``proc`` once they exist and the search has run a moment."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        assert proc.poll() is None, proc.communicate()
        kids = _children(proc.pid)
        if len(kids) >= n:
            time.sleep(2.0)  # a few generations: a best individual exists
            return kids
        time.sleep(0.1)
    proc.kill()
    pytest.fail("the pool workers did not start")
    return []


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupt_writes_best_so_far(mesh_file, tmp_path, sig):
    out = tmp_path / "out"
    proc = _start(mesh_file, out, *LONG)
    workers = _wait_for_workers(proc)
    t0 = time.monotonic()
    proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail("still running 10 s after the signal")
    elapsed = time.monotonic() - t0
    assert proc.returncode == 130, err
    assert elapsed < 2.0, f"stopped {elapsed:.2f} s after the signal"
    assert "interrupted" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted"
    from nurbsfit.spline.io import read_nurbsfit

    surf = read_nurbsfit(out / "surface.json")
    assert tuple(surf.degrees) == tuple(summary["degrees"])
    assert not list(tmp_path.rglob("*.tmp*")), list(tmp_path.rglob("*.tmp*"))
    assert not (out / ".nurbsfit.lock").exists()
    assert not [w for w in workers if _alive(w)]


@pytest.mark.slow
def test_workers_die_with_a_killed_parent(mesh_file, tmp_path):
    proc = _start(mesh_file, tmp_path / "out", *LONG)
    workers = _wait_for_workers(proc)
    proc.kill()
    proc.wait(timeout=10)
    t_end = time.monotonic() + 2.0
    while time.monotonic() < t_end and any(_alive(w) for w in workers):
        time.sleep(0.05)
    assert not [w for w in workers if _alive(w)], "pool workers outlived their killed parent"


@pytest.mark.slow
def test_second_run_on_a_busy_folder_is_refused(mesh_file, tmp_path, capsys):
    from nurbsfit.cli import main

    out = tmp_path / "out"
    first = _start(mesh_file, out, *LONG)
    _wait_for_workers(first)
    assert (out / ".nurbsfit.lock").exists()
    code = main(["surface", str(mesh_file), "-o", str(out), "--degrees", "2", "2", "--knots", "3", "3",
                 "--quiet", "--formats", ""])
    err = capsys.readouterr().err
    assert code == 2
    assert "being written by another nurbsfit run" in err and "-o/--output" in err
    first.send_signal(signal.SIGINT)
    first.communicate(timeout=10)
    assert first.returncode == 130
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["mode"] == "hybrid optimisation"


@pytest.mark.slow
def test_two_concurrent_runs_leave_one_set(mesh_file, tmp_path):
    out = tmp_path / "out"
    runs = [_start(mesh_file, out, "--degrees", str(p), str(p), "--knots", str(r), str(r), "--formats", "")
            for p, r in ((3, 4), (2, 6))]
    results = [(r.wait(timeout=300), r.communicate()[1]) for r in runs]
    codes = [c for c, _ in results]
    assert 0 in codes, results
    for code, err in results:
        assert code == 0 or (code == 2 and "being written by another nurbsfit run" in err), results
    summary = json.loads((out / "summary.json").read_text())
    from nurbsfit.spline.io import read_nurbsfit

    surf = read_nurbsfit(out / "surface.json")
    assert tuple(surf.degrees) == tuple(summary["degrees"])
    n_cp = 1
    for t, p in zip(surf.knots, surf.degrees):
        n_cp *= len(t) - p - 1
    assert n_cp == summary["n_control_points"]
    assert not list(tmp_path.rglob("*.tmp*"))
