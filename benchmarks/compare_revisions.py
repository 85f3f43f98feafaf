"""Run one benchmark on two source trees, interleaved, and compare every figure it prints.

The same benchmark script name is run from each tree (``BASE/benchmarks/NAME`` with
``BASE/src`` first on the path, then this tree's) ``--runs`` times, alternating, so that both
sides see the same machine load.  Every line that holds numbers is matched across runs by its
position and its words; the median of each number over the runs is printed for both sides with
the ratio new / base.  Lines whose words differ between the sides (a renamed row) are listed
apart.  Cells that moved by more than ``--flag`` (default 5 %) are marked ``*``: for times
lower is better, for speed-ups (e.g. ``scipy/ours``) higher is.

Usage (issue 16: "every benchmark figure within 5 % or faster, median of 5 runs")::

    git worktree add /tmp/base <old-commit>
    python benchmarks/compare_revisions.py --base /tmp/base --runs 5 bench_fit_eval.py -- --quick
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
from pathlib import Path

_NUM = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


def _parse(text):
    rows = []
    for line in text.splitlines():
        nums = _NUM.findall(line)
        if not nums:
            continue
        words = _NUM.sub("#", line).split()
        rows.append((" ".join(words), [float(x) for x in nums]))
    return rows


def _run(tree: Path, script: str, args, env_extra):
    env = dict(os.environ, PYTHONPATH=str(tree / "src"), OPENBLAS_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
    env.update(env_extra)
    out = subprocess.run([sys.executable, str(tree / "benchmarks" / script), *args], capture_output=True,
                         text=True, env=env, cwd=str(tree))
    if out.returncode != 0:
        raise SystemExit(f"{tree}: {script} failed ({out.returncode}):\n{out.stderr[-2000:]}")
    return _parse(out.stdout)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--base", type=Path, required=True, help="the other source tree (a git worktree)")
    ap.add_argument("--new", type=Path, default=Path(__file__).resolve().parents[1])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--flag", type=float, default=0.05)
    ap.add_argument("script")
    ap.add_argument("args", nargs=argparse.REMAINDER)
    a = ap.parse_args(argv)
    args = a.args[1:] if a.args[:1] == ["--"] else a.args
    runs = {"base": [], "new": []}
    for i in range(a.runs):
        for side, tree in (("base", a.base), ("new", a.new)) if i % 2 == 0 else (("new", a.new), ("base", a.base)):
            runs[side].append(_run(tree, a.script, args, {}))
            print(f"run {i + 1}/{a.runs} {side} done", file=sys.stderr, flush=True)

    def medians(rs):
        keyed = {}
        for r in rs:
            seen = {}
            for words, nums in r:
                k = (words, seen.get(words, 0))
                seen[words] = k[1] + 1
                keyed.setdefault(k, []).append(nums)
        return {k: [statistics.median(col) for col in zip(*v)] for k, v in keyed.items()
                if len({len(x) for x in v}) == 1}

    mb, mn = medians(runs["base"]), medians(runs["new"])
    print(f"# {a.script} {' '.join(args)}: median of {a.runs} runs each, interleaved; ratio = new / base")
    flagged = 0
    for k, new in mn.items():
        base = mb.get(k)
        if base is None or len(base) != len(new):
            continue
        cells = []
        for b, n in zip(base, new):
            if b == n:
                cells.append(f"{n:g}")
                continue
            ratio = n / b if b else float("inf")
            mark = "*" if abs(ratio - 1) > a.flag else ""
            flagged += bool(mark)
            cells.append(f"{b:g}->{n:g} ({ratio:.3f}{mark})")
        print(f"{k[0][:60]:<60} | " + " | ".join(cells))
    only_new = [k[0] for k in mn if k not in mb]
    only_base = [k[0] for k in mb if k not in mn]
    if only_new or only_base:
        print(f"# rows only in new: {len(only_new)}, only in base: {len(only_base)}")
        for w in only_base[:20]:
            print(f"#   base: {w[:100]}")
        for w in only_new[:20]:
            print(f"#   new:  {w[:100]}")
    print(f"# cells moved by more than {a.flag:.0%}: {flagged}")


if __name__ == "__main__":
    main()
