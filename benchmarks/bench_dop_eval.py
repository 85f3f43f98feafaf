"""Seconds per DOP-II evaluation (f̃ and its gradient w.r.t. the weights, paper 1 Eq. 38):
compiled path vs the plain-numpy reference, same run, same model.

    OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/bench_dop_eval.py
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

from nurbsfit.fit.lsq import LeastSquaresProblem
from nurbsfit.fit.refine import model_for
from nurbsfit.mesh import read_mesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from _oracles import weights_numpy  # noqa: E402  (the plain-numpy reference is a test oracle)
from nurbsfit.param import parametrize

DATA = Path(os.environ.get("NURBSFIT_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
CASES = [("open/ear_nefertiti.stl", 6, 4, 38, 22), ("open/face_fran_cut.stl", 6, 5, 15, 17)]


def main():
    print(f"{'mesh':<24} {'N':>6} {'degrees':>8} {'interior':>9} {'weights':>8} {'numpy s':>8} {'ours s':>8} "
          f"{'speed-up':>8} {'rel diff f':>10} {'rel diff grad':>13}")
    for rel, p, q, ru, rv in CASES:
        path = DATA / rel
        if not path.exists():
            print(f"{rel}: skipped, {path} not found", file=sys.stderr)
            continue
        mesh = read_mesh(path)
        par = parametrize(mesh)
        prob = LeastSquaresProblem(par.mesh.vertices, np.clip(par.uv, 0, 1), faces=par.mesh.faces)
        m = model_for(prob, (p, q))
        iu = np.linspace(0, 1, ru + 2)[1:-1]
        iv = np.linspace(0, 1, rv + 2)[1:-1]
        w = np.random.default_rng(0).uniform(1, 3, (p + 1 + ru, q + 1 + rv))
        m.weights(iu, iv, w)  # compile / load the cache
        tn, tr = [], []
        for _ in range(3):
            t = time.perf_counter()
            new = m.weights(iu, iv, w)
            tn.append(time.perf_counter() - t)
            t = time.perf_counter()
            ref = weights_numpy(m, iu, iv, w)
            tr.append(time.perf_counter() - t)
        df = abs(new.f_tilde - ref.f_tilde) / abs(ref.f_tilde)
        dg = np.abs(new.grad - ref.grad).max() / np.abs(ref.grad).max()
        print(f"{Path(rel).stem:<24} {len(prob.points):>6} {f'{p},{q}':>8} {f'{ru},{rv}':>9} {w.size:>8} "
              f"{min(tr):>8.3f} {min(tn):>8.3f} {min(tr) / min(tn):>7.1f}x {df:>10.1e} {dg:>13.1e}")


if __name__ == "__main__":
    main()
