"""Wall time of the whole ``nurbsfit surface`` command, this tree against a base tree, interleaved.

Issue 11 item 5: ``nurbsfit surface open/ear_nefertiti.stl -o OUT --quiet`` within 20 s on the
2-core machine, with the same result.  Each run is a fresh process (imports, numba cache loading,
pool start, pictures and all), timed from outside like ``/usr/bin/time`` (wall, and the CPU time of
the command and its children from ``wait4``).  The two trees alternate run by run, so both see
the same machine load; the first run of each is a warm-up (numba compiles into its cache once per
tree) and is not counted unless ``--no-warmup``.  Every run's ``surface.json`` must be
byte-identical to the base tree's first one (else the run is marked ``DIFFERENT``).

Usage::

    git worktree add --detach /tmp/base <old-commit>
    python benchmarks/bench_ear_command.py --base /tmp/base --runs 3
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]


def run_once(tree: Path, mesh: Path, out: Path, extra) -> tuple:
    """One command run from ``tree``; returns (wall s, CPU s incl. children, surface.json bytes)."""
    env = dict(os.environ, PYTHONPATH=str(tree / "src"), OPENBLAS_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "nurbsfit", "surface", str(mesh), "-o", str(out), "--quiet", *extra]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL)
    _, status, ru = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed with exit {proc.returncode}")
    import json

    stages = {st.get("stage", st.get("name")): st["seconds"] for st in
              json.loads((out / "summary.json").read_text())["stages"]}
    return wall, ru.ru_utime + ru.ru_stime, (out / "surface.json").read_bytes(), stages


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", type=Path, required=True, help="the base source tree (a git worktree)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--mesh", type=Path, default=HERE.parent / "shared/data/open/ear_nefertiti.stl")
    ap.add_argument("--no-warmup", action="store_true")
    ap.add_argument("extra", nargs="*", help="more options for the command (after --)")
    a = ap.parse_args(argv)
    trees = {"base": a.base.resolve(), "new": HERE}
    rows = {k: [] for k in trees}
    ref = None
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(a.runs + (0 if a.no_warmup else 1)):
            for name, tree in trees.items():
                wall, cpu, data, stages = run_once(tree, a.mesh, Path(tmp) / f"{name}{i}", a.extra)
                ref = data if ref is None else ref
                same = data == ref
                counted = a.no_warmup or i > 0
                print(f"{name:4s} run {i}: {wall:7.2f} s wall {cpu:7.2f} s CPU "
                      f"{'same' if same else 'DIFFERENT'}{'' if counted else ' (warm-up)'}; stages s: "
                      + " ".join(f"{k} {v:.2f}" for k, v in stages.items()), flush=True)
                if counted:
                    rows[name].append((wall, cpu, same))
    print(f"{'tree':4s} {'median wall s':>14s} {'median CPU s':>13s} {'min wall s':>11s} {'max wall s':>11s} identical")
    for name, r in rows.items():
        w = [x[0] for x in r]
        c = [x[1] for x in r]
        print(f"{name:4s} {statistics.median(w):14.2f} {statistics.median(c):13.2f} {min(w):11.2f} {max(w):11.2f} "
              f"{all(x[2] for x in r)}")
    mb, mn = (statistics.median(x[0] for x in rows[k]) for k in ("base", "new"))
    print(f"new / base median wall: {mn / mb:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
