"""Wall and CPU time of the whole ``nurbsfit demo`` command, this tree against a base tree, interleaved.

Issue 11 item 6: ``make demo`` within 30 s (numba cache warm) with the same result.  Each run is a
fresh process timed from outside like ``/usr/bin/time``: wall, and the CPU time (user + sys) of the
command and all its children (the search's workers, the forked pictures) from ``wait4``.  The two
trees alternate run by run, so both see the same machine load; the first run of each is a warm-up
(numba compiles into its cache once per tree) unless ``--no-warmup``.

The environment is the user's: ``OPENBLAS_NUM_THREADS`` is removed for both trees (``--blas N``
sets it for both instead), so a tree that limits the parent's BLAS itself shows it.  Every run's
``surface.json`` is compared with its own tree's first run (``same``: the tree is reproducible) and
the last column says whether the two trees wrote the same bytes.  OpenBLAS rounds differently at
one and at two threads, so a base run with two BLAS threads and a new one with one differ in their
last bits; ``--blas 1`` compares the code alone.

Usage::

    git archive <old-commit> | tar -x -C /tmp/demobase      # or a git worktree
    python benchmarks/bench_demo_command.py --base /tmp/demobase --runs 3
    python benchmarks/bench_demo_command.py --base /tmp/demobase --runs 3 --blas 1
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]


def run_once(tree: Path, out: Path, blas, extra) -> tuple:
    """One ``nurbsfit demo`` from ``tree``; returns (wall s, CPU s incl. children, surface.json bytes, stages)."""
    env = dict(os.environ, PYTHONPATH=str(tree / "src"))
    env.pop("OPENBLAS_NUM_THREADS", None)
    if blas is not None:
        env["OPENBLAS_NUM_THREADS"] = str(blas)
    cmd = [sys.executable, "-m", "nurbsfit", "demo", "-o", str(out), "--quiet", *extra]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL)
    _, status, ru = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{' '.join(cmd)} failed with exit {os.waitstatus_to_exitcode(status)}")
    stages = {st.get("stage", st.get("name")): st["seconds"] for st in
              json.loads((out / "summary.json").read_text())["stages"]}
    return wall, ru.ru_utime + ru.ru_stime, (out / "surface.json").read_bytes(), stages


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", type=Path, required=True, help="the base source tree (its src/ is used)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--blas", type=int, default=None, help="OPENBLAS_NUM_THREADS for both trees (default: unset)")
    ap.add_argument("--no-warmup", action="store_true")
    ap.add_argument("extra", nargs="*", help="more options for the command (after --)")
    a = ap.parse_args(argv)
    trees = {"base": a.base.resolve(), "new": HERE}
    rows = {k: [] for k in trees}
    first = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(a.runs + (0 if a.no_warmup else 1)):
            for name, tree in trees.items():
                load = os.getloadavg()[0]
                wall, cpu, data, stages = run_once(tree, Path(tmp) / f"{name}{i}", a.blas, a.extra)
                first.setdefault(name, data)
                same = data == first[name]
                counted = a.no_warmup or i > 0
                print(f"{name:4s} run {i}: load {load:4.1f} {wall:7.2f} s wall {cpu:7.2f} s CPU "
                      f"{'same' if same else 'DIFFERENT'}{'' if counted else ' (warm-up)'}; stages s: "
                      + " ".join(f"{k} {v:.2f}" for k, v in stages.items()), flush=True)
                if counted:
                    rows[name].append((wall, cpu, same))
    print(f"{'tree':4s} {'median wall s':>14s} {'median CPU s':>13s} {'min wall s':>11s} {'max wall s':>11s} reproducible")
    for name, r in rows.items():
        w = [x[0] for x in r]
        c = [x[1] for x in r]
        print(f"{name:4s} {statistics.median(w):14.2f} {statistics.median(c):13.2f} {min(w):11.2f} {max(w):11.2f} "
              f"{all(x[2] for x in r)}")
    (wb, cb), (wn, cn) = ((statistics.median(x[0] for x in rows[k]), statistics.median(x[1] for x in rows[k]))
                          for k in ("base", "new"))
    print(f"new / base median wall: {wn / wb:.3f}, CPU: {cn / cb:.3f}; "
          f"the trees' surface.json {'identical' if first['base'] == first['new'] else 'differ (see the docstring)'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
