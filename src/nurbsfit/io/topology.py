"""Multipatch topology from the geometry: which patch sides coincide, and how.

G+Smo files store interfaces, but a stored topology can disagree with the patches
(G+Smo's own ``duck_BRep.xml`` does); :func:`match_interfaces` recomputes it, as
G+Smo's ``gsMultiPatch::computeTopology`` does, by comparing the sides' corners and
then sample points.
"""

from __future__ import annotations

import itertools

import numpy as np

from ..errors import InputError
from ._geom import SIDES, as_spline, evaluate, multipatch, patches_of

__all__ = ["match_interfaces"]


def _side_params(domain, side, counts):
    """Parameters on ``side`` of a box ``domain``: a grid over the tangential directions.

    Returns (params (prod(counts), k), tangential directions (k-1,)).
    """
    k = len(domain)
    d, hi = "uvw".index(side[0]), side[1] == "1"
    tang = [i for i in range(k) if i != d]
    axes = [np.linspace(domain[i][0], domain[i][1], c) for i, c in zip(tang, counts)]
    grid = np.meshgrid(*axes, indexing="ij")
    prm = np.empty((grid[0].size, k))
    prm[:, d] = domain[d][1] if hi else domain[d][0]
    for i, g in zip(tang, grid):
        prm[:, i] = g.ravel()
    return prm, tang


def match_interfaces(obj, *, tol=1e-6, samples=5):
    """A MultiPatch whose interfaces and boundaries are found from the geometry.

    Parameters
    ----------
    obj : MultiPatch or list of surfaces or volumes
    tol : float
        Two sides match when every sample of one lies within ``tol`` times the
        bounding-box diagonal of the other side's dense samples, corners included.
    samples : int
        Samples per tangential direction of a side (corners and interior).

    Returns
    -------
    MultiPatch
        Same patches; interfaces ``{"patches", "sides", "orientation", "flip"}`` in the
        G+Smo convention (see :mod:`nurbsfit.io.gismo`), boundaries the unmatched sides.
    """
    patches = patches_of(obj)
    sds = [as_spline(p) for p in patches]
    k = {len(s.degrees) for s in sds}
    if len(k) != 1 or k.pop() not in (2, 3):
        raise InputError("match_interfaces needs patches that are all surfaces or all volumes")
    k = len(sds[0].degrees)
    size = np.ptp(np.concatenate([s.control_points.reshape(-1, s.control_points.shape[-1])
                                  for s in sds]), axis=0)
    eps = tol * float(np.linalg.norm(size))
    dense_n = 41 if k == 2 else 21
    info = {}
    for a, (p, sd) in enumerate(zip(patches, sds)):
        dom = tuple((float(t[q]), float(t[-q - 1])) for t, q in zip(sd.knots, sd.degrees))
        for side in SIDES[: 2 * k]:
            prm, tang = _side_params(dom, side, [2] * (k - 1))
            corners = evaluate(p, prm).reshape((2,) * (k - 1) + (-1,))
            pts = evaluate(p, _side_params(dom, side, [samples] * (k - 1))[0])
            dense = evaluate(p, _side_params(dom, side, [dense_n] * (k - 1))[0])
            info[a, side] = (corners, pts, dense, tang)
    interfaces, used = [], set()
    keys = list(info)
    for i, ka in enumerate(keys):
        if ka in used:
            continue
        ca, pa, _, ta = info[ka]
        for kb in keys[i + 1:]:
            if kb in used or kb[0] == ka[0] and kb[1] == ka[1]:
                continue
            cb, _, db, tb = info[kb]
            match = _corner_map(ca, cb, eps)
            if match is None:
                continue
            dist = np.linalg.norm(pa[:, None, :] - db[None], axis=2).min(axis=1).max()
            if dist > max(eps, 0.5 * _spacing(db, k)):
                continue
            perm, flips = match
            (a, sa), (b, sb) = ka, kb
            da, db_ = "uvw".index(sa[0]), "uvw".index(sb[0])
            dmap = [0] * k
            flip = [False] * k
            dmap[da] = db_
            flip[da] = sa[1] == sb[1]  # u1 -> u0 continues; u0 -> u0 runs backwards
            for j, t in enumerate(ta):
                dmap[t] = tb[perm[j]]
                flip[t] = bool(flips[j])
            interfaces.append({"patches": [a, b], "sides": [sa, sb], "orientation": dmap, "flip": flip})
            used |= {ka, kb}
            break
    boundaries = [{"patch": a, "side": s} for (a, s) in keys if (a, s) not in used]
    return multipatch(list(patches), interfaces, boundaries)


def _spacing(dense, k):
    n = 41 if k == 2 else 21
    g = dense.reshape((n,) * (k - 1) + (-1,))
    steps = [np.linalg.norm(np.diff(g, axis=ax), axis=-1).max() for ax in range(k - 1)]
    return max(steps)


def _corner_map(ca, cb, eps):
    """Permutation and flips of b's tangential axes that carry b's corners onto a's."""
    m = ca.ndim - 1
    for perm in itertools.permutations(range(m)):
        g = np.transpose(cb, tuple(perm) + (m,))
        for flips in itertools.product((False, True), repeat=m):
            h = g
            for ax, f in enumerate(flips):
                if f:
                    h = np.flip(h, axis=ax)
            if np.abs(h - ca).max() <= eps:
                return perm, flips
    return None
