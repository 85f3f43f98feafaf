"""Matching, orienting and making compatible the six faces of a box (nurbsfit.solid.boundary)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from nurbsfit.errors import InputError
from nurbsfit.solid.boundary import SIDES, box_from_faces, signed_volume_of_net
from nurbsfit.spline import Surface, Volume, greville, knots_from_interior


def _volume(seed=0, degrees=(2, 3, 2), interior=((0.3, 0.6), (0.5,), (0.25, 0.5, 0.75))):
    rng = np.random.default_rng(seed)
    knots = tuple(knots_from_interior(p, np.array(i)) for p, i in zip(degrees, interior))
    g = [greville(t, p) for t, p in zip(knots, degrees)]
    G = np.stack(np.meshgrid(*g, indexing="ij"), axis=-1)
    A = np.diag([2.0, 1.0, 1.5]) + 0.2 * rng.standard_normal((3, 3))
    if np.linalg.det(A) < 0:
        A[:, 0] *= -1
    P = G @ A.T + 0.05 * rng.standard_normal(G.shape)
    return Volume(knots, degrees, P)


def _transpose(s):
    return Surface(s.knots[::-1], s.degrees[::-1], np.transpose(s.control_points, (1, 0, 2)))


def _reverse(s, k):
    kn = list(s.knots)
    t = kn[k]
    kn[k] = t[0] + t[-1] - t[::-1]
    return Surface(tuple(kn), s.degrees, np.flip(s.control_points, axis=k))


def test_canonical_faces_give_the_volume_boundary_back():
    V = _volume()
    box = box_from_faces([V.boundary(s) for s in SIDES])
    assert box.n_control == V.n_control
    mask = box.boundary_mask()
    np.testing.assert_allclose(box.net[mask], V.control_points[mask], atol=1e-14)
    for t0, t1 in zip(box.knots, V.knots):
        np.testing.assert_allclose(t0, t1, atol=1e-14)
    assert all(s["input"] == i and not s["transposed"] for i, s in enumerate(box.sources))
    # the BoxFaces behaves as the six oriented faces, u0 .. w1
    assert len(box) == 6
    x = np.random.default_rng(0).random((50, 2))
    for side, f in zip(SIDES, box):
        np.testing.assert_allclose(f.evaluate(x), V.boundary(side).evaluate(x), atol=1e-14)
    assert box_from_faces(box) is box


@pytest.mark.parametrize("seed", range(6))
def test_shuffled_transposed_reversed_faces_are_recovered(seed):
    """Faces in random order, each randomly transposed/reversed (the w0 face stays the base)."""
    rng = np.random.default_rng(seed)
    V = _volume(seed)
    faces = {s: V.boundary(s) for s in SIDES}
    ops = {}
    for s in SIDES:
        if s == "w0":
            continue
        f = faces[s]
        tr = bool(rng.integers(2))
        rv = [bool(rng.integers(2)), bool(rng.integers(2))]
        if rv[0]:
            f = _reverse(f, 0)
        if rv[1]:
            f = _reverse(f, 1)
        if tr:
            f = _transpose(f)
        faces[s] = f
        ops[s] = (tr, rv)
    others = [s for s in SIDES if s != "w0"]
    order = list(rng.permutation(others))
    order.insert(4, "w0")
    box = box_from_faces([faces[s] for s in order])
    mask = box.boundary_mask()
    np.testing.assert_allclose(box.net[mask], V.control_points[mask], atol=1e-13)
    for src in box.sources:  # which input face went where, and how
        assert order[src["input"]] == src["side"]
        if src["side"] in ops:
            assert src["transposed"] == ops[src["side"]][0]


def _cube_symmetries():
    for perm in itertools.permutations(range(3)):
        for flips in itertools.product((False, True), repeat=3):
            yield perm, flips


def _apply(P, perm, flips):
    Q = np.transpose(P, perm + (3,))
    for d in range(3):
        if flips[d]:
            Q = np.flip(Q, axis=d)
    return Q


@pytest.mark.parametrize("seed", range(4))
def test_any_cube_symmetry_is_undone_up_to_a_rotation_and_is_right_handed(seed):
    rng = np.random.default_rng(100 + seed)
    V = _volume(seed, degrees=(2, 2, 2), interior=((0.5,), (0.3, 0.7), ()))
    syms = list(_cube_symmetries())
    perm, flips = syms[int(rng.integers(len(syms)))]
    P = _apply(np.array(V.control_points), perm, flips)
    knots = [V.knots[perm[d]] for d in range(3)]
    knots = [1.0 - t[::-1] if flips[d] else t for d, t in enumerate(knots)]
    W = Volume(tuple(knots), tuple(V.degrees[perm[d]] for d in range(3)), P)
    faces = [W.boundary(s) for s in SIDES]
    faces = [faces[i] for i in rng.permutation(6)]
    box = box_from_faces(faces)
    assert signed_volume_of_net(box.net) > 0
    mask = box.boundary_mask()
    ref = np.array(V.control_points)
    hits = 0
    for pm, fl in syms:
        Q = _apply(ref, pm, fl)
        if Q.shape == box.net.shape and np.allclose(Q[mask], box.net[mask], atol=1e-12):
            hits += 1
            # a proper (orientation-preserving) symmetry of the original, right-handed volume
            sign = np.linalg.det(np.eye(3)[list(pm)]) * (-1) ** sum(fl)
            assert sign > 0
    assert hits >= 1


def test_signed_volume_of_a_box_net():
    V = Volume(tuple(knots_from_interior(1, np.array([0.5])) for _ in range(3)), (1, 1, 1),
                      np.stack(np.meshgrid(*[np.array([0, 0.5, 1.0])] * 3, indexing="ij"), -1)
                      * np.array([2.0, 3.0, 0.5]))
    assert signed_volume_of_net(np.array(V.control_points)) == pytest.approx(3.0, rel=1e-14)
    assert signed_volume_of_net(np.array(V.control_points)[:, :, ::-1]) == pytest.approx(-3.0, rel=1e-14)


def test_incompatible_faces_are_made_compatible_without_changing_them():
    V = _volume(3, degrees=(2, 2, 2), interior=((0.5,), (0.5,), (0.5,)))
    faces = [V.boundary(s) for s in SIDES]
    rng = np.random.default_rng(0)
    # u0: elevate in its first direction (v) and insert a knot in w; u1: insert another knot in v;
    # w1: shift its domain to [2, 5] x [-1, 0]
    faces[0] = faces[0].elevate_degree(0, 1).insert_knot(1, 0.3)
    faces[1] = faces[1].insert_knot(0, 0.8)
    s = faces[5]
    faces[5] = Surface((2.0 + 3.0 * s.knots[0], s.knots[1] - 1.0), s.degrees, s.control_points)
    box = box_from_faces(faces)
    assert box.degrees == (2, 3, 2)
    for side, f in zip(SIDES, [V.boundary(s) for s in SIDES]):
        g = box.face(side)
        x = rng.random((200, 2))
        np.testing.assert_allclose(g.evaluate(x), f.evaluate(x), atol=1e-12)
    np.testing.assert_allclose(np.unique(box.knots[1]), [0.0, 0.5, 0.8, 1.0], atol=1e-14)
    np.testing.assert_allclose(np.unique(box.knots[2]), [0.0, 0.3, 0.5, 1.0], atol=1e-14)


def test_errors_say_what_is_wrong():
    V = _volume(1)
    faces = [V.boundary(s) for s in SIDES]
    with pytest.raises(InputError, match="exactly six"):
        box_from_faces(faces[:5])
    moved = list(faces)
    moved[2] = moved[2].with_control_points(np.array(moved[2].control_points) + [0.0, 0.0, 0.25])
    with pytest.raises(InputError, match=r"do not meet.*away from the nearest corner"):
        box_from_faces(moved)
    bent = list(faces)
    cp = np.array(bent[4].control_points)
    cp[2, 0] += [0.0, 0.0, 0.1]  # an edge control point of w0 (edge v = 0), not a corner
    bent[4] = bent[4].with_control_points(cp)
    with pytest.raises(InputError, match=r"do not meet along their common edge.*up to 0\.\d+ apart"):
        box_from_faces(bent)
    w = np.ones(faces[0].n_control)
    w[1, 1] = 2.0
    rational = list(faces)
    rational[0] = Surface(faces[0].knots, faces[0].degrees, faces[0].control_points, w)
    with pytest.raises(InputError, match="non-constant weights"):
        box_from_faces(rational)
    with pytest.raises(InputError, match="B-spline surface"):
        box_from_faces(faces[:5] + [V])
