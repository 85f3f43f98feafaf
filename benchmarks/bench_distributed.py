"""Benchmark of the genetic search and of batches on dask.distributed (issue 15) against local processes.

Four tables, all from the same run (compare ratios within it, not across machines):

1. **Per-generation overhead**: a fitness that costs nothing, ``--population`` individuals a
   generation, ``--overhead-gens`` generations (the first, which starts the workers and
   sends the fitness, left out): milliseconds per generation in this process, on the local
   process pool (``jobs=2``, the default path of ``--jobs``), and on a dask LocalCluster
   with 1 and 2 worker processes (:class:`nurbsfit.fit.distributed.DaskExecutor`).
2. **Evaluation cost** of the real fitness (:class:`nurbsfit.fit.hybrid.LSQFitness`, scan
   objective) against the problem size: the same random population on stratified
   subsamples of a scan (default the terrain, 25,600 points) of ``--sizes`` points; mean
   milliseconds per evaluation (empty-span individuals included, as in a search), and the
   line ``c(n) = a + b n`` through them.
3. **Speed-up of a search**: ``erasmus`` with that fitness on ``--search-points`` points,
   ``--population`` × ``--generations`` (no early stop), in this process, on the process
   pool (2), on dask with 1 and 2 workers (the problem scattered once), and on dask with
   the fitness sent with every task (``client.get_executor()``, what a plain
   ``concurrent.futures`` executor over dask does); seconds, speed-up against this
   process, and whether the run is the same (best Φ history identical).
4. **A batch of the shared open meshes** (``data/open/*.stl``; a fixed fit, ``--degrees 3 3
   --knots 8 8``, no interchange formats, unless ``--batch-hybrid``): wall seconds in this
   process, on 2 local processes and on dask local:2; meshes done / failed.

Then the estimate: per generation, N workers take ``P c(n) / N + o_N`` against ``P c(n)``
in one process (``o_N``: the measured overhead of table 1 less this process's), so they pay
off once ``c(n) > o_N / (P (1 − 1/N))``, i.e. from ``n* = (c* − a) / b`` points.  For N
beyond 2 the overhead is extrapolated linearly from N = 1 and 2 (an assumption: the
scheduler's cost per task is roughly constant, there are 2 tasks per worker).

This machine has 2 cores shared with other jobs: speed-ups above 1 need both cores free,
and the figures move from run to run; the ratios inside one run are what to compare.

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_distributed.py
    python benchmarks/bench_distributed.py --population 40 --generations 3 --skip-batch
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

DATA = Path(os.environ.get("NURBSFIT_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"))


class Free:
    """A fitness that costs nothing (per-generation overhead)."""

    def __call__(self, g):
        return float(sum(g.degrees) + sum(g.n_knots)), True, {}


def _population(n, seed, deg=(2, 6), kn=(1, 30)):
    from nurbsfit.fit.search import _Ops

    ops = _Ops(np.random.default_rng(seed), [deg, deg], [kn, kn], (0.001, 0.999), 0.85, 0.01, 0.5, (0.1, 0.1), 0.2)
    return [ops.random_individual() for _ in range(n)]


def _problem(rel):
    from nurbsfit.fit import LeastSquaresProblem
    from nurbsfit.fit.objectives import scan_problem
    from nurbsfit.mesh import normalise, read_mesh
    from nurbsfit.param import parametrize

    par = parametrize(read_mesh(DATA / rel))
    pts, _, _ = normalise(np.asarray(par.points, float))
    uv = np.clip(np.asarray(par.uv, float), 0, 1)
    return scan_problem(LeastSquaresProblem(pts, uv, faces=np.asarray(par.mesh.faces)))


def _sub(problem, n, seed=0):
    from nurbsfit.fit import LeastSquaresProblem
    from nurbsfit.fit.search import stratified_subsample

    idx = stratified_subsample(problem.uv, n, seed=seed) if n < problem.n_points else np.arange(problem.n_points)
    return LeastSquaresProblem(problem.points[idx], problem.uv[idx], l_max=problem.l_max, k_max=problem.k_max)


def _fitness(problem, n):
    from nurbsfit.fit.hybrid import LSQFitness
    from nurbsfit.fit.objectives import default_smoothing

    sub = _sub(problem, n)
    return LSQFitness(sub, default_smoothing("scan", sub.n_points), objective="scan")


def _executors():
    """(label, context manager yielding (jobs, executor)) of the four ways to evaluate a population."""
    import contextlib

    from nurbsfit.fit.distributed import dask_executor

    @contextlib.contextmanager
    def plain(jobs):
        yield jobs, None

    @contextlib.contextmanager
    def dask(n):
        with dask_executor(f"local:{n}") as ex:
            ex.n_workers()
            yield None, ex

    return [("this process", lambda: plain(1)), ("process pool, 2", lambda: plain(2)),
            ("dask local:1", lambda: dask(1)), ("dask local:2", lambda: dask(2))]


def overhead(population, gens):
    from nurbsfit.fit.search import _Evaluator, _Levels

    pops = [_population(population, 100 + k) for k in range(gens + 1)]
    out = {}
    print(f"\n1. per-generation overhead: a free fitness, {population} individuals, {gens} generations "
          "(the first left out)")
    print(f"{'where':18s} {'ms/gen mean':>12s} {'median':>8s} {'tasks/gen':>10s}")
    for label, cm in _executors():
        with cm() as (jobs, ex):
            ev = _Evaluator(_Levels((Free(),)), jobs, ex)
            try:
                times = []
                for k, pop in enumerate(pops):
                    t0 = time.perf_counter()
                    ev(pop, 0)
                    if k:
                        times.append(time.perf_counter() - t0)
            finally:
                ev.close()
            tasks = (ex.stats["tasks"] / max(ex.stats["maps"], 1)) if ex is not None else float("nan")
        out[label] = float(np.mean(times))
        print(f"{label:18s} {1e3 * np.mean(times):12.2f} {1e3 * np.median(times):8.2f} {tasks:10.1f}")
    return out


def eval_cost(problem, sizes, population):
    from nurbsfit.fit.objectives import search_defaults

    print(f"\n2. evaluation cost of the fitness (LSQFitness, scan objective), {population} random individuals "
          "of the search's default ranges for the size (degrees 2-6, knots up to N/CP >= 8), one process")
    print(f"{'points':>8s} {'knots':>6s} {'ms/eval':>9s} {'feasible':>9s}")
    rows = []
    for n in sizes:
        fit = _fitness(problem, n)
        kn = search_defaults("scan", fit.problem.n_points)["knot_range"]
        pop = _population(population, 7, kn=tuple(kn))
        fit(pop[0])  # compiled kernels loaded
        t0 = time.perf_counter()
        res = [fit(g) for g in pop]
        c = (time.perf_counter() - t0) / len(pop)
        rows.append((fit.problem.n_points, c))
        print(f"{fit.problem.n_points:8d} {f'{kn[0]}-{kn[1]}':>6s} {1e3 * c:9.2f} {sum(r[1] for r in res):9d}")
    n = np.array([r[0] for r in rows], float)
    c = np.array([r[1] for r in rows])
    b, a = np.polyfit(n, c, 1)
    print(f"   c(n) ≈ {1e3 * a:.3f} ms + {1e6 * b:.4f} µs × n")
    return a, b


def speedup(problem, n_points, population, generations):
    import contextlib

    import distributed

    from nurbsfit.fit.search import erasmus

    fit = _fitness(problem, n_points)
    from nurbsfit.fit.objectives import search_defaults

    kw = dict(**search_defaults("scan", fit.problem.n_points), population=population, generations=generations,
              seed=3, quiet=True)

    @contextlib.contextmanager
    def naive():
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None,
                                      silence_logs=50) as cl, distributed.Client(cl, set_as_default=False) as cli:
            cli.wait_for_workers(2)
            yield None, cli.get_executor(pure=False)

    import pickle

    print(f"\n3. a search: {fit.problem.n_points} points, population {population}, {generations} generations "
          f"(fitness pickled: {len(pickle.dumps(fit)) / 1e6:.2f} MB)")
    print("   cold: the first run on fresh workers (they import nurbsfit and load the compiled kernels; a forked "
          "pool inherits them); warm: a second run on the same workers; speed-up of the warm run")
    print(f"{'where':36s} {'cold s':>7s} {'warm s':>7s} {'speed-up':>9s} {'evals':>6s} {'same run':>9s}")
    ref, t_ref = None, None
    for label, cm in _executors() + [("dask local:2, fitness in every task", naive)]:
        with cm() as (jobs, ex):
            secs = []
            for _ in range(2):
                t0 = time.perf_counter()
                res = erasmus(fit, jobs=jobs, executor=ex, **kw)
                secs.append(time.perf_counter() - t0)
        if ref is None:
            ref, t_ref = res, secs[1]
        same = res.history["best_phi"] == ref.history["best_phi"] and res.best.key() == ref.best.key()
        print(f"{label:36s} {secs[0]:7.2f} {secs[1]:7.2f} {t_ref / secs[1]:9.2f} {res.evaluations:6d} "
              f"{str(same):>9s}")
    return ref.evaluations / (generations + 1)


def batch(hybrid):
    from nurbsfit.pipeline.batch import run_batch

    meshes = sorted((DATA / "open").glob("*.stl"))
    opts = dict(degrees=(3, 3), knots=(8, 8), formats="", seed=0)
    if hybrid:
        opts = dict(generations=10, population=20, dop_iterations=50, formats="", seed=0)
    print(f"\n4. batch of {len(meshes)} shared open meshes ({', '.join(m.stem for m in meshes)}), "
          f"{'small hybrid fits' if hybrid else 'fixed fit: degrees 3 3, knots 8 8'}, no interchange formats")
    from nurbsfit.fit.distributed import dask_executor

    print("   dask: the cluster's start (~5 s here) left out; cold = fresh workers, warm = the same batch again "
          "(--force) on them")
    print(f"{'where':24s} {'seconds':>8s} {'speed-up':>9s} {'done':>5s} {'failed':>7s}")
    t_ref = None
    runs = [("this process", dict(jobs=1)), ("2 processes (fork)", dict(jobs=2))]
    with dask_executor("local:2") as ex:
        ex.n_workers()
        runs += [("dask local:2, cold", dict(executor=ex)), ("dask local:2, warm", dict(executor=ex))]
        for label, kw in runs:
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                t = run_batch(meshes, tmp, opts, force=True, **kw)
                sec = time.perf_counter() - t0
            t_ref = t_ref or sec
            print(f"{label:24s} {sec:8.2f} {t_ref / sec:9.2f} {t['n_done']:5d} {t['n_failed']:7d}")
            for r in t["meshes"]:
                if r["status"] == "failed" and label == "this process":
                    print(f"   failed: {r['error'][:120]}")


def estimate(over, a, b, population):
    base = over["this process"]
    o1, o2 = over["dask local:1"] - base, over["dask local:2"] - base
    slope = max(o2 - o1, 0.0)  # noise can make it negative; the overhead does not fall with more workers
    o2 = max(o1, o2)
    print(f"\n5. estimate: N dask workers pay off (per generation of {population}) once "
          "P·c(n)·(1 − 1/N) > o_N")
    print(f"   o_1 = {1e3 * o1:.2f} ms, o_2 = {1e3 * o2:.2f} ms per generation (measured); "
          f"o_N ≈ o_2 + (N − 2)·{1e3 * slope:.2f} ms beyond (extrapolated)")
    print(f"{'N':>4s} {'o_N ms':>8s} {'c* ms/eval':>11s} {'n* points':>10s}")
    for n in (2, 4, 8, 16):
        o = o2 + (n - 2) * slope
        c_star = o / (population * (1 - 1 / n))
        n_star = max(0.0, (c_star - a) / b) if b > 0 else float("nan")
        print(f"{n:4d} {1e3 * o:8.2f} {1e3 * c_star:11.3f} {n_star:10.0f}")
    print("   (a problem of n* points costs c* per evaluation; above n*, N workers beat one process — on "
          "N free cores; on this 2-core shared machine, N = 2 is the most that can pay)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--population", type=int, default=60)
    ap.add_argument("--generations", type=int, default=4)
    ap.add_argument("--overhead-gens", type=int, default=15)
    ap.add_argument("--mesh", default="open/terrain_mountain.stl")
    ap.add_argument("--sizes", type=int, nargs="+", default=[2000, 8000, 25600])
    ap.add_argument("--search-points", type=int, default=8000)
    ap.add_argument("--skip-batch", action="store_true")
    ap.add_argument("--batch-hybrid", action="store_true", help="small hybrid fits in the batch, not fixed fits")
    args = ap.parse_args(argv)
    print(f"bench_distributed: {os.cpu_count()} cores (shared with other jobs), python {sys.version.split()[0]}")
    over = overhead(args.population, args.overhead_gens)
    problem = _problem(args.mesh)
    a, b = eval_cost(problem, args.sizes, args.population)
    speedup(problem, args.search_points, args.population, args.generations)
    if not args.skip_batch:
        batch(args.batch_hybrid)
    estimate(over, a, b, args.population)


if __name__ == "__main__":
    main()
