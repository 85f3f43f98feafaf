"""Whole ``nurbsfit solid`` command on the G+Smo duck: this tree against a base tree, interleaved.

Issue 13 item 5: ``nurbsfit solid duck_brep_gismo.xml -o OUT`` (initialisation, validity,
improvement, outputs) took 24-32 s on 2 cores; the aim is <= 10 s without losing the
certified minimum Bézier coefficient of det J or the quality figures.

Each run is a fresh ``python -m nurbsfit solid INPUT -o TMP --quiet`` process (imports and
outputs included), alternating between the base tree and this one so both see the same
machine load.  Printed per side: median wall seconds, median CPU seconds of the process
(user + sys; on a shared machine wall time follows the load, CPU time much less), the
median wall (and, where reported, CPU) seconds per stage from ``summary.json``, and the figures that must not get worse:
the certified minimum Bézier coefficient, sampled min det J and the Table 5 quality row of
the final volume (they are deterministic, printed once per side).

Run::

    git archive 7ef8fbb src | tar -x -C /tmp/base     # the base revision's sources
    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_solid_command.py --base /tmp/base --runs 3

(``--input`` another faces file or ``example:KIND``; without ``--base`` only this tree.)
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("NURBSFIT_DATA", HERE.parent / "shared" / "data"))
DUCK = DATA / "splines" / "duck_brep_gismo.xml"


def _one(tree: Path, source: str, extra) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree / "src"), OPENBLAS_NUM_THREADS="1", NUMBA_NUM_THREADS="1",
               OMP_NUM_THREADS="1")
    with tempfile.TemporaryDirectory() as tmp:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t = time.perf_counter()
        out = subprocess.run([sys.executable, "-m", "nurbsfit", "solid", source, "-o", tmp, "--quiet", *extra],
                             capture_output=True, text=True, env=env, cwd=tmp)
        wall = time.perf_counter() - t
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if out.returncode != 0:
            raise SystemExit(f"{tree}: nurbsfit solid failed ({out.returncode}):\n{out.stderr[-2000:]}")
        s = json.loads((Path(tmp) / "summary.json").read_text())
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    fin = s.get("improved") or s.get("valid")
    return {"wall": wall, "cpu": cpu, "seconds": s["seconds"], "cpu_seconds": s.get("cpu_seconds", {}), "final": fin, "certified": s.get("certified"),
            "energy": (s.get("improvement") or {}).get("energy_after"), "n_control": s.get("n_control")}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--base", type=Path, default=None, help="a source tree of the base revision (holds src/)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--input", default=str(DUCK))
    ap.add_argument("extra", nargs=argparse.REMAINDER, help="more options of nurbsfit solid (after --)")
    a = ap.parse_args(argv)
    extra = a.extra[1:] if a.extra[:1] == ["--"] else a.extra
    sides = [("base", a.base)] if a.base is not None else []
    sides.append(("new", HERE))
    runs = {name: [] for name, _ in sides}
    for _ in range(a.runs):
        for name, tree in sides:
            runs[name].append(_one(tree, a.input, extra))
    med = {name: {"wall": statistics.median(r["wall"] for r in rs), "cpu": statistics.median(r["cpu"] for r in rs),
                  **{k: statistics.median(r["seconds"].get(k, 0.0) for r in rs) for k in rs[0]["seconds"]}}
           for name, rs in runs.items()}
    keys = ["wall", "cpu"] + [k for k in runs[sides[0][0]][0]["seconds"]]
    print(f"nurbsfit solid {a.input} ({a.runs} runs each, median seconds; cpu = user + sys of the process)")
    print(f"{'side':6s} " + " ".join(f"{k:>10s}" for k in keys))
    for name in runs:
        print(f"{name:6s} " + " ".join(f"{med[name].get(k, 0.0):10.2f}" for k in keys))
    if "base" in med:
        print(f"{'new/base':6s} " + " ".join(f"{med['new'].get(k, 0.0) / max(med['base'].get(k, 0.0), 1e-9):10.3f}"
                                            for k in keys))
    stage_cpu = {name: {k: statistics.median(r["cpu_seconds"].get(k, float("nan")) for r in rs)
                        for k in rs[0]["seconds"]} for name, rs in runs.items()}
    print("CPU seconds per stage (summary.json cpu_seconds; nan: not reported by that revision)")
    for name in runs:
        print(f"{name:6s} " + " ".join(f"{stage_cpu[name].get(k, float('nan')):10.2f}" for k in keys[2:]))
    print("figures of the final volume (deterministic)")
    for name, rs in runs.items():
        r = rs[0]
        f, q = r["final"], r["final"]["quality"]
        print(f"{name:6s} certified {r['certified']} min Bezier coefficient {f['min_bezier_coefficient']:.6g} "
              f"sampled min det J {f['sampled_min_det_j']:.6g} energy {r['energy']:.6g} net {r['n_control']}")
        print(f"{name:6s} det J [{q['det_j_min']:.5g}, {q['det_j_max']:.5g}] condition {q['condition_mean']:.4f}"
              f"+-{q['condition_std']:.4f} Oddy {q['oddy_mean']:.4f}+-{q['oddy_std']:.4f} orthogonality "
              f"{q['orthogonality_mean']:.4f}+-{q['orthogonality_std']:.4f}")


if __name__ == "__main__":
    main()
