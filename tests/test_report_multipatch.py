"""report.multipatch_deviation_png: the poly-NURBS deviation picture (3-D views, seams drawn where visible)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("matplotlib")


def _box(size=(1.0, 1.0, 1.0)):
    """The six faces of a box as bilinear patches (u x v pointing outwards)."""
    from nurbsfit.spline import Surface

    sx, sy, sz = (0.5 * np.asarray(size, float))
    faces = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            a, b = (axis + 1) % 3, (axis + 2) % 3
            if sign < 0:
                a, b = b, a
            cp = np.zeros((2, 2, 3))
            for i in range(2):
                for j in range(2):
                    p = np.zeros(3)
                    p[axis] = sign
                    p[a] = -1.0 + 2.0 * i
                    p[b] = -1.0 + 2.0 * j
                    cp[i, j] = p * np.array([sx, sy, sz])
            t = np.array([0.0, 0.0, 1.0, 1.0])
            faces.append(Surface((t, t), (1, 1), cp))
    return faces


def test_visible_points_front_hemisphere_only():
    """On a sampled sphere seen along +z, points of the near half are visible (but near the rim), those of the
    far half not."""
    from nurbsfit.report import visible_points

    rng = np.random.default_rng(0)
    # the surface sampled on a regular grid, as the picture samples its patches
    th, ph = np.meshgrid(np.linspace(0.0, np.pi, 200), np.linspace(0.0, 2 * np.pi, 400), indexing="ij")
    s = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=-1).reshape(-1, 3)
    q = rng.normal(size=(400, 3))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    vis = visible_points(q[:, :2], q[:, 2], s[:, :2], s[:, 2])
    assert np.all(vis[q[:, 2] > 0.5]) and not np.any(vis[q[:, 2] < -0.2])
    assert vis[q[:, 2] > 0].mean() > 0.6        # near the silhouette some are lost (the buffer is coarse)


def test_box_outward_and_seams_drawn(tmp_path):
    """A box of six patches: the picture is written (four views side by side), red seam pixels are drawn, and
    a long box gets one view per row."""
    import matplotlib.image as mpimg

    from nurbsfit.report import SEAM_COLOUR, multipatch_deviation_png
    from nurbsfit.spline import MultiPatch

    faces = _box()
    for s in faces:        # u x v points outwards
        d = s.derivatives(np.array([[0.5, 0.5]]), 1)[0]
        n = np.cross(d[1, 0], d[0, 1])
        assert n @ s.evaluate(np.array([[0.5, 0.5]]))[0] > 0
    rng = np.random.default_rng(1)
    pts = np.concatenate([s.evaluate(rng.random((300, 2))) for s in faces])
    dist = rng.random(len(pts)) * 0.01
    out = multipatch_deviation_png(MultiPatch(patches=tuple(faces)), pts, dist, tmp_path / "d.png", title="box")
    img = mpimg.imread(out)
    h, w = img.shape[:2]
    assert w > 3 * h
    r, g, b = SEAM_COLOUR[:3]
    red = (np.abs(img[..., 0] - r) < 0.12) & (np.abs(img[..., 1] - g) < 0.12) & (np.abs(img[..., 2] - b) < 0.12)
    assert red.sum() > 200
    # no seams asked for: no red (the seam colour is not in viridis or the grey)
    plain = multipatch_deviation_png([_box()[0]], pts[:300], dist[:300], tmp_path / "one.png")
    img1 = mpimg.imread(plain)
    red1 = (np.abs(img1[..., 0] - r) < 0.12) & (np.abs(img1[..., 1] - g) < 0.12) & (np.abs(img1[..., 2] - b) < 0.12)
    assert red1.sum() > 0      # one patch still has its four boundary curves
    long_ = multipatch_deviation_png(_box((8.0, 1.0, 1.0)), pts, dist, tmp_path / "long.png")
    hl, wl = mpimg.imread(long_).shape[:2]
    assert hl > wl * 0.5
