"""Milliseconds per DOP evaluation on the demo's scan (24,336 points, bicubic, 8 x 12 interior knots):
DOP-I (f̃ and its knot gradient, Eq. 37) and DOP-II (f̃ and its weight gradient, Eq. 38), the
median CPU and wall time of ``--evals`` evaluations each, and a hash of every f̃ and gradient
(the same hash on two revisions: the same bits).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_demo_dop.py
    python benchmarks/compare_revisions.py --base /tmp/base --runs 5 bench_demo_dop.py

(the base tree needs this file in its benchmarks/ folder).
"""

from __future__ import annotations

import argparse
import hashlib
import statistics
import time

import numpy as np


def _timed(fn, n):
    wall, cpu = [], []
    for k in range(n):
        t0, c0 = time.perf_counter(), time.process_time()
        fn(k)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return 1e3 * statistics.median(cpu), 1e3 * statistics.median(wall)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--evals", type=int, default=30)
    a = ap.parse_args(argv)
    from nurbsfit.examples import scan_sheet
    from nurbsfit.fit._gradients import SurfaceModel
    from nurbsfit.mesh import normalise
    from nurbsfit.param import parametrize

    par = parametrize(scan_sheet(n_u=156, n_v=156, seed=0))
    P, _, _ = normalise(np.asarray(par.points, dtype=float))
    uv = np.clip(np.asarray(par.uv, dtype=float), 0.0, 1.0)
    m = SurfaceModel(P, uv, (3, 3), L_max=1.0, K_max=0.5, smoothing=2.4e-3)
    iu, iv = np.linspace(0, 1, 10)[1:-1], np.linspace(0, 1, 14)[1:-1]
    w0 = np.ones((iu.size + 4, iv.size + 4))
    h = hashlib.sha256()
    t0 = time.perf_counter()
    m.knots(iu, iv, grad=True)
    first = time.perf_counter() - t0

    def knots(k):
        ev = m.knots(iu + 1e-3 * np.sin(k + np.arange(iu.size)), iv, grad=True)
        h.update(np.float64(ev.f_tilde).tobytes() + ev.grad[0].tobytes() + ev.grad[1].tobytes())

    def weights(k):
        ev = m.weights(iu, iv, w0 * (1.0 + 0.01 * k), grad=True)
        h.update(np.float64(ev.f_tilde).tobytes() + ev.grad.tobytes())

    k_cpu, k_wall = _timed(knots, a.evals)
    w_cpu, w_wall = _timed(weights, a.evals)
    print(f"{'evaluation':<10} {'cpu ms':>8} {'wall ms':>8}")
    print(f"{'DOP-I':<10} {k_cpu:>8.2f} {k_wall:>8.2f}")
    print(f"{'DOP-II':<10} {w_cpu:>8.2f} {w_wall:>8.2f}")
    print(f"first DOP-I evaluation (kernels loaded) {first:.2f} s")
    print(f"result hash {h.hexdigest()[:16]}")


if __name__ == "__main__":
    main()
