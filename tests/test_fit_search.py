"""Tests of the ERASMUS GA (nurbsfit.fit.search) against a cheap synthetic fitness."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nurbsfit.errors import InputError
from nurbsfit.fit import search
from nurbsfit.fit.search import Genotype, beta_from_knots, erasmus, knots_from_beta, knots_from_beta_jacobian

betas_st = st.lists(st.floats(0.01, 0.99), min_size=1, max_size=12)


@given(betas_st)
@settings(max_examples=40, deadline=None)
def test_knots_from_beta_solve_eq31(beta):
    """Oracle: the r equations v_i = β_i v_{i-1} + (1-β_i) v_{i+1}, v_0 = 0, v_{r+1} = 1, solved densely."""
    b = np.array(beta)
    r = b.size
    A = np.zeros((r, r))
    rhs = np.zeros(r)
    for i in range(r):
        A[i, i] = 1.0
        if i > 0:
            A[i, i - 1] = -b[i]
        if i < r - 1:
            A[i, i + 1] = -(1 - b[i])
        else:
            rhs[i] = 1 - b[i]
    v_ref = np.linalg.solve(A, rhs)
    v = knots_from_beta(b)
    np.testing.assert_allclose(v, v_ref, rtol=1e-10, atol=1e-12)
    assert np.all(np.diff(np.concatenate([[0], v, [1]])) > 0)
    gaps = np.diff(np.concatenate([[0], v, [1]]))
    if gaps.min() > 1e-6:  # the inverse works on knot differences: exact only while gaps are not tiny
        np.testing.assert_allclose(beta_from_knots(v), b, rtol=1e-6)


def test_half_betas_give_uniform_knots():
    np.testing.assert_allclose(knots_from_beta(np.full(4, 0.5)), [0.2, 0.4, 0.6, 0.8], rtol=1e-14)


@given(betas_st)
@settings(max_examples=25, deadline=None)
def test_knot_jacobian_central_differences(beta):
    b = np.array(beta)
    _, J = knots_from_beta_jacobian(b)
    h = 1e-6
    for l in range(b.size):
        bp, bm = b.copy(), b.copy()
        bp[l] += h
        bm[l] -= h
        fd = (knots_from_beta(bp) - knots_from_beta(bm)) / (2 * h)
        np.testing.assert_allclose(J[:, l], fd, rtol=1e-6, atol=1e-9)


# ------------------------------------------------------------------ synthetic fitness
TARGET_DEG = (3, 2)
TARGET_KNOTS = (np.array([0.1, 0.3, 0.35, 0.7]), np.array([0.25, 0.5, 0.8]))


class Synthetic:
    """Φ = knot misfit + species and degree terms; infeasible when a gap < 0.01 (optimum is feasible)."""

    def __call__(self, g: Genotype):
        u, v = g.interior_knots()
        phi = 0.0
        for x, t in zip((u, v), TARGET_KNOTS):
            m = min(len(x), len(t))
            phi += np.sum((x[:m] - t[:m]) ** 2) + 0.05 * abs(len(x) - len(t))
        phi += 0.02 * ((g.degrees[0] - TARGET_DEG[0]) ** 2 + (g.degrees[1] - TARGET_DEG[1]) ** 2)
        gaps = np.concatenate([np.diff(np.concatenate([[0], u, [1]])), np.diff(np.concatenate([[0], v, [1]]))])
        viol = int(np.sum(gaps < 0.01))
        return float(phi), viol == 0, {"violation": viol}


class Counting(Synthetic):
    def __init__(self):
        self.keys = []

    def __call__(self, g):
        self.keys.append(g.key())
        return super().__call__(g)


def test_ga_finds_known_optimum():
    res = erasmus(Synthetic(), degree_range=(1, 5), knot_range=(1, 6), population=60, generations=60, seed=3)
    assert res.feasible
    assert res.best.degrees == TARGET_DEG
    assert res.best.n_knots == (4, 3)
    u, v = res.best.interior_knots()
    # the GA is the exploration phase: knot values close, not exact (the DOP refines them)
    assert np.max(np.abs(u - TARGET_KNOTS[0])) < 0.1
    assert np.max(np.abs(v - TARGET_KNOTS[1])) < 0.1
    assert res.history["best_phi"][-1] < 0.25 * res.history["best_phi"][0]
    # elitism: best Φ never increases
    assert np.all(np.diff(res.history["best_phi"]) <= 0)
    assert len(res.history["best_phi"]) == 61


def test_cache_evaluates_identical_genotypes_once():
    fit = Counting()
    res = erasmus(fit, degree_range=(2, 3), knot_range=(1, 3), population=30, generations=10, seed=1)
    assert len(fit.keys) == len(set(fit.keys)) == res.evaluations
    assert res.requests == 30 * 11
    assert res.evaluations < res.requests  # elites at least are cache hits


def test_same_seed_same_result_any_jobs():
    kw = dict(degree_range=(1, 4), knot_range=(1, 5), population=24, generations=6, seed=11)
    a = erasmus(Synthetic(), jobs=1, **kw)
    b = erasmus(Synthetic(), jobs=2, **kw)
    assert a.best.key() == b.best.key()
    assert a.history == b.history
    c = erasmus(Synthetic(), jobs=1, **{**kw, "seed": 12})
    assert c.history != a.history


def test_executor_argument_used():
    from concurrent.futures import ThreadPoolExecutor

    kw = dict(degree_range=(1, 4), knot_range=(1, 5), population=20, generations=4, seed=5)
    a = erasmus(Synthetic(), **kw)
    with ThreadPoolExecutor(2) as ex:
        b = erasmus(Synthetic(), executor=ex, **kw)
    assert a.history == b.history


def test_adp_ranks_infeasible_behind_best_feasible_but_keeps_them():
    phis = np.array([0.5, 0.2, 0.1, 0.9])
    feas = np.array([True, False, False, True])
    viol = np.array([0, 1, 3, 0])
    pen, p = search._penalise(phis, feas, viol)
    assert np.all(pen[~feas] > phis[feas].min())
    np.testing.assert_allclose(pen[feas], phis[feas])
    # smallest coefficient that does it, plus 1 % of the spread
    p_min = max((0.5 - 0.2) / 1, (0.5 - 0.1) / 3)
    np.testing.assert_allclose(p, p_min + 0.01 * (0.9 - 0.1))
    # no feasible: still finite, ordered by violation among equal Φ
    pen2, _ = search._penalise(np.array([1.0, 1.0]), np.array([False, False]), np.array([1, 2]))
    assert pen2[0] < pen2[1]


def _parent_pairs():
    return st.tuples(
        st.lists(st.floats(0.01, 0.99), min_size=1, max_size=8),
        st.lists(st.floats(0.01, 0.99), min_size=1, max_size=8),
        st.integers(0, 2**31 - 1),
    )


@given(_parent_pairs())
@settings(max_examples=50, deadline=None)
def test_crossover_conserves_genes_and_species_lengths(args):
    a_b, b_b, s = args
    rng = np.random.default_rng(s)
    ops = search._Ops(rng, [(1, 6)] * 2, [(1, 8)] * 2, (0.001, 0.999), 1.0, 0.0, 0.5, (0.0, 0.0), 0.2)
    a = Genotype((2, 3), (np.array(a_b), np.array(a_b[::-1])))
    b = Genotype((4, 5), (np.array(b_b), np.array(b_b[::-1])))
    c1, c2 = ops.crossover(a, b)
    for j in range(2):
        # the two children hold exactly the parents' genes of section j
        got = np.sort(np.concatenate([c1.betas[j], c2.betas[j]]))
        want_lens = sorted([len(a.betas[j]), len(b.betas[j])])
        assert sorted([len(c1.betas[j]), len(c2.betas[j])]) == want_lens
        if len(a.betas[j]) == len(b.betas[j]):
            np.testing.assert_array_equal(got, np.sort(np.concatenate([a.betas[j], b.betas[j]])))
        # degree genes come from the parents
        assert {c1.degrees[j], c2.degrees[j]} == {a.degrees[j], b.degrees[j]}


def test_chromosome_number_mutation_respects_bounds():
    rng = np.random.default_rng(0)
    ops = search._Ops(rng, [(1, 6)] * 2, [(2, 4), (3, 3)], (0.001, 0.999), 1.0, 0.0, 0.5, (1.0, 1.0), 0.2)
    g = Genotype((2, 2), (np.full(3, 0.5), np.full(3, 0.5)))
    lens = set()
    for _ in range(200):
        g = ops.mutate(g)
        lens.add(g.n_knots)
        assert 2 <= g.n_knots[0] <= 4 and g.n_knots[1] == 3
    assert {n[0] for n in lens} == {2, 3, 4}


def test_bad_bounds_raise():
    with pytest.raises(InputError, match="lower bound 5 is above upper bound 2"):
        erasmus(Synthetic(), degree_range=(5, 2), population=4, generations=0)
    with pytest.raises(InputError, match="population must be at least 2"):
        erasmus(Synthetic(), population=1)


def test_default_knot_range_three_points_per_control_point():
    lo, hi = search.default_knot_range(5630)
    assert lo == 1
    assert 5630 >= 3 * (hi + 2) ** 2 and 5630 < 3 * (hi + 3) ** 2


def test_simplest_within_takes_the_conventional_smallest_species_among_near_ties():
    from nurbsfit.fit.search import Genotype, simplest_within

    def g(p, q, r1, r2):
        return Genotype((p, q), (np.full(r1, 0.5), np.full(r2, 0.5)))

    best = {(4, 3, 14, 14): (1.00, g(4, 3, 14, 14)), (3, 3, 14, 13): (1.05, g(3, 3, 14, 13)),
            (3, 3, 20, 20): (1.02, g(3, 3, 20, 20)), (2, 2, 5, 5): (1.30, g(2, 2, 5, 5))}
    assert simplest_within(best, 0.0)[1].degrees == (4, 3)  # no margin: the best itself
    assert simplest_within(best, 0.03)[1].n_knots == (20, 20)  # bicubic first
    assert simplest_within(best, 0.08)[1].n_knots == (14, 13)  # then the fewest control points
    assert simplest_within(best, 0.5)[1].n_knots == (14, 13)  # degree 2 is not "simpler" than bicubic
    assert simplest_within({}, 0.1) is None


def test_search_simpler_finds_an_unvisited_simpler_species_within_the_tolerance():
    """A simpler species the GA never saw, within 8 % only with its own knot search, is found."""
    from nurbsfit.fit.search import Genotype, search_simpler, simplest_within

    base = {(2, 3, 1, 1): 1.05, (2, 3, 1, 2): 1.04, (2, 3, 1, 4): 1.00}
    calls = []

    def fitness(g):  # Φ = species base + squared distance of the genes from 0.8 (0.09 per gene at uniform)
        k = g.degrees + g.n_knots
        calls.append(k)
        phi = base.get(k, 2.0) + sum(float(np.sum((b - 0.8) ** 2)) for b in g.betas)
        return phi, True, {}

    def g(k, beta):
        return Genotype(k[:2], (np.full(k[2], beta), np.full(k[3], beta)))

    seen = {(2, 3, 1, 4): (1.0, g((2, 3, 1, 4), 0.8))}  # all the GA visited
    assert simplest_within(seen, 0.08)[1].n_knots == (1, 4)
    calls.clear()
    out, n = search_simpler(fitness, seen, 0.08, (2, 3), (1, 4))
    assert n == len(calls) and n > 0
    phi, pick = simplest_within(out, 0.08)
    assert pick.n_knots == (1, 1) and pick.degrees == (2, 3)  # the simplest within 8 %, after its search
    assert phi <= 1.08 and phi == pytest.approx(fitness(pick)[0])
    assert (3, 3, 1, 1) in out and out[(3, 3, 1, 1)][0] > 1.08  # bicubic came first, is out of reach
    # deterministic, and nothing to do without a tolerance
    assert search_simpler(fitness, seen, 0.08, (2, 3), (1, 4))[0].keys() == out.keys()
    assert search_simpler(fitness, seen, 0.0, (2, 3), (1, 4)) == (seen, 0)

def test_species_sweep_same_seeds_any_jobs():
    """The sweep's batches in the pool: the same seeds, in the same order, and the same count as serially."""
    from nurbsfit.fit.search import species_sweep

    a, na = species_sweep(Synthetic(), (1, 4), (1, 8), keep=6, jobs=1)
    b, nb = species_sweep(Synthetic(), (1, 4), (1, 8), keep=6, jobs=2)
    assert na == nb > 20
    assert [g.key() for g in a] == [g.key() for g in b]
    # the serial sweep's best is the best of every uniform species it saw: brute force over the box
    brute = min((Synthetic()(Genotype((p, q), (np.full(r1, 0.5), np.full(r2, 0.5))))[0], (p, q, r1, r2))
                for p in range(1, 5) for q in range(1, 5) for r1 in range(1, 9) for r2 in range(1, 9))
    assert Synthetic()(a[0])[0] <= brute[0] + 1e-12


def test_lpt_order_keeps_results_in_item_order():
    """Cost-ordered dispatch: the pool's results come back in the order of the genotypes asked for."""
    gs = [Genotype((p, 1), (np.full(r, 0.5), np.full(1, 0.3))) for p, r in [(1, 1), (4, 7), (2, 3), (4, 1), (1, 7)]]
    ev = search._Evaluator(search._Levels((Synthetic(),)), 2, None)
    try:
        got = ev(gs)
    finally:
        ev.close()
    assert [r[0] for r in got] == [Synthetic()(g)[0] for g in gs]
    assert search._cost(gs[1]) > search._cost(gs[0])


def test_idle_task_runs_during_pool_and_fork_waits_for_it():
    """A registered idle task runs once the search's pool is busy; a fork waits for it (no held import lock)."""
    import os
    import time

    from nurbsfit import _idle

    done = []

    def task():
        time.sleep(0.3)
        done.append(time.perf_counter())

    _idle.when_idle(task)
    kw = dict(degree_range=(1, 3), knot_range=(1, 3), population=10, generations=1, seed=2)
    erasmus(Synthetic(), jobs=2, **kw)
    pid = os.fork()
    if pid == 0:
        os._exit(0)
    t_fork = time.perf_counter()
    os.waitpid(pid, 0)
    assert len(done) == 1 and done[0] <= t_fork  # finished before the fork went ahead
    _idle.clear()
    # no pool (jobs=1): the task is not started
    _idle.when_idle(lambda: done.append(0))
    erasmus(Synthetic(), jobs=1, **kw)
    assert len(done) == 1
    _idle.clear()
