"""Is the produced solid analysis-suitable?  IGA Poisson convergence rates (issue 13 item 4).

For each case the solid is built as ``nurbsfit solid`` builds it
(:func:`nurbsfit.solid.build_solid`, elasticity initialisation, D+C+H, improvement), then
:func:`nurbsfit.solid.iga.poisson_convergence` solves ``-Δu = f`` with the smooth
manufactured solution by nutils (extra ``iga``) on the volume and on ``--levels - 1``
uniform h-refinements of it, and prints the L2 and H1 errors per level and the rates
(``log2`` of successive error ratios; optimal for degree p: L2 p+1, H1 p; the aim is
within 0.3 at the finest pair).

Cases: ``box`` = ``example:bulge:5`` (a deformed box, 3 x 3 x 3 elements), ``duck`` =
``../shared/data/splines/duck_brep_gismo.xml`` (17 x 11 x 7 elements after the edge
refinement; its third level has 84k elements and takes ~15 minutes in nutils here),
``tooth`` = a volume *produced from a mesh*, ``../shared/data/closed/tooth_molar_t8.stl``
through the whole mesh pipeline as ``nurbsfit solid tooth_molar_t8.stl --check-iga`` runs it
(:func:`nurbsfit.pipeline.solid.solid_from_mesh`: faces fitted with the accuracy ladder,
elasticity, D+C+H, improvement).

Measured (degree 2, the smooth solution; rates of successive levels; a 2-core machine shared
by 4 engineers, load 3-6, so the CPU seconds are the comparable figures):

    case   net       elements (levels)               L2 rates          H1 seminorm       H1 full           IGA s CPU (wall)
    box    5x5x5     27 / 216 / 1728                 2.86, 3.13        2.05, 2.06        2.05, 2.06        9 (27)
    duck   19x13x9   1309 / 10472 / 83776            3.38, 3.18        2.44, 2.16        2.44, 2.16        290 (1068)
    tooth  8x9x9     294 / 2352 / 18816 / 150528     3.23, 3.16, 3.10  2.25, 2.09, 2.04  2.76, 2.32, 2.11  497 (1554)

The tooth (a volume produced from a mesh, 135 mm across) and the duck meet the 0.3 aim at the
finest pair in L2 and in the H1 seminorm (the energy norm, ``rates["h1"]``) with three levels.
The tooth's *full* H1 norm (L2 and seminorm summed in mm units) was 2.32 at three levels
because its L2 part, 74 % of the seminorm at level 1 and converging at rate 3, is not yet
negligible; the fourth level (150k elements, 168k unknowns, 433 s CPU, 1378 s wall, 6.3 GB)
brings it to 2.11.  (The duck and tooth rows ran with ``--preconditioner amg``, then the
default: 19 and 28 CG iterations, 13 and 32 s at the finest levels; the diagonal, now the
default, took 1.8 s on the duck's, see :mod:`nurbsfit.solid.iga`.)  The same with
``--solution sines`` (three levels): L2 3.10, 3.16, seminorm 2.11, 2.09, full 2.66, 2.35.  ``--where`` (per element, tooth, four
levels): the coarse edge layer (12 % of the volume) holds 31 % of the seminorm error; the
error density follows the condition number (log correlation 0.66-0.74); the layer rates are
2.15-2.57 at the first pair, 2.06-2.10 at the second, 2.03-2.05 at the third (the edge and
corner layers pre-asymptotic at the first pair only); the duck's near-180° edges hold more
(worst 1 % of elements: 38-49 % of the error), layer rates 2.13-2.23 at its finest pair.
Per-level seconds (boundary / assembly+solve / errors) are printed; see the
:mod:`nurbsfit.solid.iga` docstring for the cost analysis (no speed-up found: nutils' time is
its per-element numpy kernels; fork parallelism needs idle cores).

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/bench_solid_iga.py --cases box,duck,tooth --levels 3 [--where]``
(the tooth's fourth level: ``--cases tooth --levels 4``, ~25 min on the loaded machine)
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

HERE = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("NURBSFIT_DATA", HERE.parent / "shared" / "data"))
CASES = {"box": "example:bulge:5", "duck": str(DATA / "splines" / "duck_brep_gismo.xml"),
         "tooth": str(DATA / "closed" / "tooth_molar_t8.stl")}


_LAYERS = ("interior", "face", "edge", "corner")


def _layer(shape, k):
    """Per element of level k: 0 interior, 1 face, 2 edge, 3 corner layer of the *coarse* net
    (the 2^k elements of level k nearest to each side of the parameter cube)."""
    f = 2 ** k
    idx = np.indices(shape)
    return sum(((idx[i] < f) | (idx[i] >= shape[i] - f)).astype(int) for i in range(3))


def _parents(a):
    s = a.shape
    return a.reshape(s[0] // 2, 2, s[1] // 2, 2, s[2] // 2, 2).sum(axis=(1, 3, 5))


def where_the_error_is(volume, r):
    """Print where the H1-seminorm error lies per level and the rates restricted to each layer."""
    from nurbsfit.solid.iga import _refined
    from nurbsfit.solid.quality import quality_metrics

    V = volume
    print("where the H1 seminorm error lies (layers of the coarse net: interior / face / edge / corner), "
          "and the rates restricted to each layer:")
    prev, vols = None, []
    for k, lv in enumerate(r["levels"]):
        if k:
            V = _refined(V)
        h1, l2 = lv["element_h1_seminorm_sq"], lv["element_l2_sq"]
        m = quality_metrics(V, n_gauss=3)
        vol = (m["det_j"] * m["weights"]).sum(axis=(3, 4, 5))
        vols.append(vol)
        cond = m["condition"].max(axis=(3, 4, 5))
        lay = _layer(h1.shape, k)
        worst = np.argsort(h1.ravel())[::-1][: max(1, h1.size // 100)]
        corr = np.corrcoef(np.log(cond.ravel()), np.log((h1 / vol).ravel()))[0, 1]
        print(f"  level {k}: worst 1% of elements hold {h1.ravel()[worst].sum() / h1.sum():.0%} of the H1^2 error "
              f"(their median condition number {np.median(cond.ravel()[worst]):.1f}, all {np.median(cond):.1f}; "
              f"corr(log cond, log error density) {corr:.2f})")
        shares = ", ".join(f"{_LAYERS[j]} {vol[lay == j].sum() / vol.sum():.0%} -> {h1[lay == j].sum() / h1.sum():.0%}"
                           for j in range(4))
        print(f"    share of volume -> of H1^2 error: {shares}")
        if prev is not None:
            ph1, pl2, play = prev
            c1, c2 = _parents(h1), _parents(l2)
            rates = ", ".join(f"{_LAYERS[j]} {0.5 * np.log2(ph1[play == j].sum() / c1[play == j].sum()):.2f}"
                              f"/{0.5 * np.log2(pl2[play == j].sum() / c2[play == j].sum()):.2f}" for j in range(4))
            print(f"    rates {k - 1}->{k} by layer (H1 seminorm/L2): {rates}")
        prev = (h1, l2, lay)
    edges_table(volume, r, vols)


def _edge_dihedral(volume, a, sb, sc, n=201):
    """Largest and median interior dihedral angle (degrees) along the parameter-cube edge of
    direction ``a`` at sides ``(sb, sc)`` of the other two directions (180 = a degenerate edge)."""
    b, c = [x for x in range(3) if x != a]
    P = np.zeros((n, 3))
    P[:, a] = np.linspace(0.0, 1.0, n)
    P[:, b], P[:, c] = sb, sc
    D = volume.derivatives(P, 1)

    def d(i):
        return D[(slice(None),) + tuple(1 if j == i else 0 for j in range(3))]

    ta = d(a) / np.linalg.norm(d(a), axis=1, keepdims=True)
    pb = (d(b) - (d(b) * ta).sum(1, keepdims=True) * ta) * (1 if sb == 0 else -1)  # inward, across the edge
    pc = (d(c) - (d(c) * ta).sum(1, keepdims=True) * ta) * (1 if sc == 0 else -1)
    ang = np.degrees(np.arccos(np.clip((pb * pc).sum(1) / np.linalg.norm(pb, axis=1) / np.linalg.norm(pc, axis=1),
                                       -1.0, 1.0)))
    return float(ang.max()), float(np.median(ang))


def _edge_mask(shape, k, a, sb, sc):
    b, c = [x for x in range(3) if x != a]
    f, idx = 2 ** k, np.indices(shape)
    mb = idx[b] < f if sb == 0 else idx[b] >= shape[b] - f
    mc = idx[c] < f if sc == 0 else idx[c] >= shape[c] - f
    return mb & mc


def edges_table(volume, r, vols):
    """Per cube edge: its dihedral angle and the H1-seminorm error density of the coarse elements along it."""
    import itertools

    L = len(r["levels"])
    print("  per edge of the cube (sorted by the largest dihedral): dihedral max/median, H1^2 error density "
          "relative to the mean per level, local H1 seminorm rates")
    rows = []
    for a in range(3):
        for sb, sc in itertools.product((0, 1), (0, 1)):
            mx, md = _edge_dihedral(volume, a, sb, sc)
            dens, err = [], []
            for k, lv in enumerate(r["levels"]):
                h1 = lv["element_h1_seminorm_sq"]
                m = _edge_mask(h1.shape, k, a, sb, sc)
                dens.append((h1[m].sum() / h1.sum()) / (vols[k][m].sum() / vols[k].sum()))
                err.append(h1[m].sum())
            rows.append((mx, md, a, sb, sc, dens, [0.5 * np.log2(err[k - 1] / err[k]) for k in range(1, L)]))
    for mx, md, a, sb, sc, dens, rates in sorted(rows, reverse=True):
        print(f"    dir {a} sides ({sb},{sc}): {mx:6.1f} / {md:6.1f} deg   density "
              + " ".join(f"{x:5.2f}" for x in dens) + "   rates " + " ".join(f"{x:.2f}" for x in rates))


def main(argv=None):
    from nurbsfit.pipeline.solid import MESH_SUFFIXES, load_faces, solid_from_mesh
    from nurbsfit.solid import build_solid
    from nurbsfit.solid.iga import SOLUTIONS, poisson_convergence

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", default="box,duck,tooth")
    ap.add_argument("--levels", type=int, default=3)
    ap.add_argument("--solution", default="smooth", choices=SOLUTIONS)
    ap.add_argument("--nprocs", type=int, default=1, help="nutils' element loops forked over N processes")
    ap.add_argument("--preconditioner", default="jacobi", choices=("jacobi", "amg"))
    ap.add_argument("--where", action="store_true", help="also print where the H1 error lies (per element)")
    a = ap.parse_args(argv)
    for case in a.cases.split(","):
        t = time.perf_counter()
        if not Path(CASES[case]).exists() and not CASES[case].startswith("example:"):
            print(f"{case}: {CASES[case]} not found; skipped")
            continue
        if Path(CASES[case]).suffix.lower() in MESH_SUFFIXES:   # produced from a mesh, as the command does
            with tempfile.TemporaryDirectory() as tmp:
                res, _, _ = solid_from_mesh(CASES[case], tmp, quiet=True)
        else:
            res = build_solid(load_faces(CASES[case]))
        if not res.success:
            print(f"{case}: no valid volume ({res.summary['validity']['message']})")
            continue
        r = poisson_convergence(res.volume, levels=a.levels, solution=a.solution, nprocs=a.nprocs,
                                preconditioner=a.preconditioner, element_errors=a.where)
        print(f"{case}: net {tuple(res.volume.n_control)}, degree {r['degree']}, {r['solution']} "
              f"(solid {time.perf_counter() - t - r['seconds']:.1f} s, IGA {r['seconds']:.1f} s)")
        print(f"{'level':>5s} {'elements':>9s} {'dofs':>8s} {'L2 error':>10s} {'H1semi err':>10s} {'H1 error':>10s} "
              f"{'rate L2':>7s} {'H1semi':>6s} {'H1full':>6s}   seconds: boundary solve (CG) errors = wall (cpu)")
        for k, lv in enumerate(r["levels"]):
            rr = (f"{r['rates']['l2'][k - 1]:7.2f} {r['rates']['h1'][k - 1]:6.2f} {r['rates']['h1_full'][k - 1]:6.2f}"
                  if k else f"{'':7s} {'':6s} {'':6s}")
            ph = lv["seconds_by_phase"]
            cg = f"({lv['cg_seconds']:.1f}, {lv['cg_iterations']} it)" if lv["cg_iterations"] else "(direct)"
            print(f"{k:5d} {lv['n_elements']:9d} {lv['n_dofs']:8d} {lv['l2_error']:10.3e} "
                  f"{lv['h1_seminorm_error']:10.3e} {lv['h1_error']:10.3e} {rr}   {ph['boundary']:.1f} "
                  f"{ph['solve']:.1f} {cg} {ph['errors']:.1f} = {lv['seconds']:.1f} ({lv['cpu_seconds']:.1f})")
        print(f"optimal rates L2 {r['expected_rates']['l2']}, H1 {r['expected_rates']['h1']}; "
              f"finest pair within 0.3 (L2, H1 seminorm): {r['within_0.3']}")
        if a.where:
            where_the_error_is(res.volume, r)


if __name__ == "__main__":
    main()
