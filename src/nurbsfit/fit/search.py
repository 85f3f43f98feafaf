"""The ERASMUS genetic algorithm of the meta-heuristic exploration phase (paper 1, §3.2.1, Eq. 36).

The search runs over a space of changing dimension: an individual codes the degrees and
the numbers of interior knots of a B-spline surface, plus one knot gene per interior knot.
The fitness is pluggable: ``fitness(genotype) -> (phi, feasible, info)`` (for the surface
fitting problem: Φ of paper 1 Eq. 34 and the rank condition Eq. 35; see
:func:`nurbsfit.fit.hybrid.hybrid_fit`), so the algorithm is tested with cheap synthetic
functions and can later be driven by any evaluator.

Genotype (paper 1, Fig. 4)
--------------------------
* Standard section: two chromosomes ``(p1, r1)`` and ``(p2, r2)`` of integer genes
  (degree and number of interior knots in u and v).
* Two modular sections with ``r1`` and ``r2`` chromosomes of one real gene each, the knot
  genes ``β^(j)_i``.  Individuals with different ``(r1, r2)`` are different *species*.

Knots from β (Eq. 31).  The paper writes ``v_i = β_i v_{i-1} + (1 − β_i) v_{i+1}`` for the
interior knots with ``v_0 = 0`` and ``v_{r+1} = 1`` and is silent on how this implicit
relation is decoded.  We read it literally, as the ``r`` equations it is: each interior
knot is the β-weighted convex combination of its two neighbours.  Its unique solution has
gaps ``d_i = v_i − v_{i−1}`` with ``d_{i+1} / d_i = β_i / (1 − β_i)``, so every ``β`` in
]0, 1[ gives a strictly increasing knot vector (no extra constraint, as the paper wants)
and ``β = 0.5`` everywhere gives uniform knots.  See :func:`knots_from_beta` (and
:func:`knots_from_beta_jacobian` for the DOP gradients).  The genes are bounded by
``beta_range`` (default [0.001, 0.999], paper Table 2).

Operators (defaults of Table 3; where the paper, which refers to Montemurro's HDR thesis
for ERASMUS, is silent, the choice made here is marked *choice*)
---------------------------------------------------------------------------------------------
* Initial population (*choice*): degrees and knot counts uniform over their bounds; knot
  genes ``β = 0.5 + U(−s/2, s/2)`` with ``s = init_spread`` (0.2), i.e. near-uniform knots:
  β uniform over ]0, 1[ would give gap ratios up to 1:1000 per knot and mostly empty spans.
  The first individual of each drawn species is not special; nothing is seeded.
* Fitness and constraint: the rank constraint Eq. 35 is handled by automatic dynamic
  penalisation (ADP, the paper's ref. [42]): infeasible individuals stay in the population
  with a penalised fitness ``Φ + p_t · g`` where ``g > 0`` is the violation (the fitness's
  ``info["violation"]``, e.g. the number of knot spans holding no parameters; 1 when not
  given) and the coefficient ``p_t`` is recomputed every generation from the population
  alone, with no user parameter: the smallest value that ranks every infeasible individual
  behind the best feasible one, ``p_t = max_i (Φ_F − Φ_i)_+ / g_i`` over infeasible ``i``
  (``Φ_F`` the best feasible Φ), plus a margin of 1 % of the population's Φ spread
  (*choice*: the ADP paper's rule adapted to a single equality constraint).  Where no
  individual is feasible, ``p_t`` is the population's Φ spread per unit violation, so the
  selection pressure drives towards feasibility.  A non-finite Φ is replaced by the
  largest finite Φ of the population before penalising.
* Selection: roulette wheel on the penalised Φ (minimised); the wheel's slot of
  individual ``i`` is ``Φ̃_max − Φ̃_i + δ``, ``δ = 0.01 (Φ̃_max − Φ̃_min)`` (*choice*:
  the classic linear "windowing" of a minimisation objective; δ keeps the worst alive).
* Elitism: the ``n_elite`` best individuals (default 1, *choice*) pass unchanged.
* Crossover, probability ``p_cross`` per pair of parents (0.85), two children per pair.
  Standard section: each of the four integer genes is swapped with probability 1/2
  (uniform crossover, *choice*).  Modular section ``j``: the child whose ``r_j`` gene came
  from parent A is built on A's section, the other on B's.  Sections of the same length
  (same species in direction ``j``) are aligned position by position; sections of
  different lengths (crossover between species) are aligned with the *chromosome shift* of
  Table 3: with probability ``p_shift`` (0.5) the shorter section is shifted by an offset
  drawn uniformly in ``0 .. |r_A − r_B|``, otherwise aligned at the start.  A one-point
  crossover then exchanges the genes of the overlapping positions after a cut drawn
  uniformly in the overlap (*choice*).  Crossover within and between species therefore
  share one operator, and children may belong to a species neither parent had.
* Gene mutation, probability ``p_mut`` per gene (``1/N_ind``): a degree gene takes a new
  value uniform over its other admissible values; a knot gene moves in logit space by
  ``N(0, 0.5²)`` (*choice*: a local move; a fresh uniform value would make a 1:1000 gap
  ratio), clipped to ``beta_range``.
* Chromosome-number mutation, probability ``p_mut_ch`` per modular section
  (``(n_ch_ub − n_ch_lb)/N_ind``, the knot-count range of that direction): one chromosome
  (an interior knot) is removed at a random position, or a new one with ``β = 0.5`` is
  inserted at a random position, with equal probability within the bounds (*choice*).
  The ``r_j`` gene follows.
* Identical genotypes (same integers and bitwise same knot genes) are evaluated once per
  run (a cache).
* Replacement: generational (elites + children fill the new population).

Speed-ups (*choice*, not in the paper; used by default for the scan objective of
:func:`nurbsfit.fit.hybrid.hybrid_fit`, off for its ``objective="paper"`` reproduction mode)
---------------------------------------------------------------------------------------------
* Early stopping (``patience``): the run ends when the best Φ has not fallen by more than a
  relative ``stop_tol`` (1e-4) for ``patience`` generations; ``SearchResult.stop_reason``
  and ``generations_run`` record it.  Up to the stop the run is the one without it (the
  same draws).
* Multi-fidelity screening (``screen_fitness``): the population is evaluated on a cheap
  estimate of Φ (the size-free objective on a fixed stratified subsample of the points,
  :func:`stratified_subsample`), and the best ``elite_fraction`` of each generation on Φ
  itself.  Selection and breeding use the estimate; the best individual, the elite carried
  over and the stopping test use full values only, so the result is always a full-data Φ.
* Population (:func:`default_population`): a few individuals per admissible value of each
  integer gene, at most Table 3's 200.

Reproducibility: all random draws happen in the parent process from
``numpy.random.default_rng(seed)``; the fitness is deterministic and results come back
in submission order, so the same seed gives the same run for any number of ``jobs``.
The population is evaluated through a :class:`concurrent.futures.Executor`: a process pool
of ``jobs`` workers (default ``os.cpu_count()``; forked where the platform allows), each
receiving the fitness once (an initializer) and limiting its BLAS to one thread; any other
executor can be passed in.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import math
import multiprocessing as mp
import os
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from ..errors import InputError

__all__ = [
    "Genotype",
    "SearchResult",
    "knots_from_beta",
    "knots_from_beta_jacobian",
    "beta_from_knots",
    "erasmus",
    "species_sweep",
    "simplest_within",
    "default_knot_range",
    "default_population",
    "stratified_subsample",
]


# ----------------------------------------------------------------------------- genotype
@dataclass(frozen=True, eq=False)
class Genotype:
    """One individual (paper 1, Fig. 4).

    Attributes
    ----------
    degrees : tuple of int
        ``(p1, p2)``.
    betas : tuple of ndarray
        ``(β^(1) (r1,), β^(2) (r2,))`` knot genes in ]0, 1[; ``r_j = len(betas[j])``.
    """

    degrees: tuple
    betas: tuple

    def __post_init__(self):
        b = tuple(np.array(x, dtype=np.float64).reshape(-1) for x in self.betas)
        for x in b:
            x.setflags(write=False)
        object.__setattr__(self, "betas", b)
        object.__setattr__(self, "degrees", (int(self.degrees[0]), int(self.degrees[1])))

    @property
    def n_knots(self) -> tuple:
        """``(r1, r2)``: the species."""
        return (len(self.betas[0]), len(self.betas[1]))

    def key(self) -> bytes:
        """A hashable key identifying the genotype bit for bit."""
        r1, r2 = self.n_knots
        head = np.array([self.degrees[0], self.degrees[1], r1, r2], dtype=np.int64).tobytes()
        return head + self.betas[0].tobytes() + self.betas[1].tobytes()

    def interior_knots(self) -> tuple:
        """Interior knot values ``(v^(1) (r1,), v^(2) (r2,))`` by Eq. 31."""
        return (knots_from_beta(self.betas[0]), knots_from_beta(self.betas[1]))

    def to_dict(self) -> dict:
        u, v = self.interior_knots()
        return {
            "degrees": list(self.degrees),
            "n_interior_knots": list(self.n_knots),
            "betas": [self.betas[0].tolist(), self.betas[1].tolist()],
            "interior_knots": [u.tolist(), v.tolist()],
        }


def knots_from_beta(beta) -> np.ndarray:
    """Interior knots from knot genes by paper 1 Eq. 31, read as a linear system.

    ``v_i = β_i v_{i−1} + (1 − β_i) v_{i+1}``, ``i = 1..r``, ``v_0 = 0``, ``v_{r+1} = 1``,
    solved exactly through the gaps ``d_{i+1}/d_i = β_i/(1 − β_i)`` (in log space).

    Parameters
    ----------
    beta : array_like (r,)
        Knot genes in ]0, 1[.

    Returns
    -------
    ndarray (r,)
        Strictly increasing interior knots in ]0, 1[.
    """
    beta = np.asarray(beta, dtype=np.float64).reshape(-1)
    if beta.size == 0:
        return np.zeros(0)
    logd = np.concatenate([[0.0], np.cumsum(np.log(beta) - np.log1p(-beta))])  # (r+1,)
    d = np.exp(logd - logd.max())
    c = np.cumsum(d)
    return c[:-1] / c[-1]


def knots_from_beta_jacobian(beta) -> tuple:
    """Knots and their Jacobian ``∂v_i/∂β_l`` for :func:`knots_from_beta`.

    Returns
    -------
    v : ndarray (r,)
    jac : ndarray (r, r)
        ``jac[i, l] = ∂v_i / ∂β_l``.
    """
    beta = np.asarray(beta, dtype=np.float64).reshape(-1)
    r = beta.size
    if r == 0:
        return np.zeros(0), np.zeros((0, 0))
    logd = np.concatenate([[0.0], np.cumsum(np.log(beta) - np.log1p(-beta))])
    d = np.exp(logd - logd.max())
    s = d.sum()
    c = np.cumsum(d)
    v = c[:-1] / s
    # ∂v_i/∂d_j = ([j<=i] - v_i)/s ; ∂d_j/∂β_l = d_j [l < j] / (β_l (1-β_l))   (j = 0..r, l = 0..r-1)
    j = np.arange(r + 1)
    ind = (j[None, :] <= np.arange(r)[:, None]).astype(float)  # (r, r+1)
    dv_dd = (ind - v[:, None]) / s  # (r, r+1)
    mask = (np.arange(r)[:, None] < j[None, :]).astype(float)  # (r_l, r+1)
    dd_db = mask * d[None, :] / (beta * (1.0 - beta))[:, None]  # (l, j)
    return v, dv_dd @ dd_db.T


def beta_from_knots(interior) -> np.ndarray:
    """Inverse of :func:`knots_from_beta`: ``β_i = d_{i+1}/(d_i + d_{i+1})``.

    Parameters
    ----------
    interior : array_like (r,)
        Strictly increasing interior knots in ]0, 1[.
    """
    v = np.concatenate([[0.0], np.asarray(interior, dtype=np.float64).reshape(-1), [1.0]])
    d = np.diff(v)
    if np.any(d <= 0):
        raise InputError("interior knots must be strictly increasing inside ]0, 1[ to be coded by β (paper 1 Eq. 31)")
    return d[1:] / (d[:-1] + d[1:])


def default_knot_range(n_points: int, degrees_hi: int = 6, *, points_per_cp: float = 3.0, p_lb: int = 1) -> tuple:
    """Knot-count bounds from the rules of paper 1 §5 ("Discussion on the design variables bounds").

    From 1 interior knot up to where the number of target points is still at least
    ``points_per_cp`` times the number of control points, ``N ≥ k (r + p_lb + 1)²`` with the
    smallest degree ``p_lb`` (square nets), and at least 1.  The paper: ``k = 3``,
    ``p_lb = 1``; the scan objective (:func:`nurbsfit.fit.objectives.search_defaults`):
    ``k = 8``, ``p_lb = 2``.

    Parameters
    ----------
    n_points : int
    degrees_hi : int
        Unused except for documenting the bound's meaning; kept for a future per-degree rule.
    points_per_cp : float, keyword-only
    p_lb : int, keyword-only

    Returns
    -------
    (lo, hi) : tuple of int
    """
    hi = int(math.floor(math.sqrt(n_points / float(points_per_cp)))) - int(p_lb) - 1
    return (1, max(1, hi))


def default_population(degree_range, knot_range, *, lo: int = 40, hi: int = 200, per_gene_value: int = 4) -> int:
    """Default ``N_ind`` from the size of the species space, within ``[lo, hi]``.

    ``per_gene_value`` individuals per admissible value of each integer gene of the standard
    section (degrees and knot counts of both directions: the uniform crossover recombines
    them gene by gene, so the population must hold each value a few times, not each of the
    ``Π`` combinations): ``clip(k Σ_j (hi_j − lo_j + 1), lo, hi)``.  Table 3's 200 where the
    space is large (the default knot bounds of a scan of a few thousand points); fewer for
    fixed degrees or narrow knot ranges (e.g. 40 for degrees fixed and 1–8 knots).

    Parameters
    ----------
    degree_range, knot_range : (lo, hi) or ((lo1, hi1), (lo2, hi2))
        As for :func:`erasmus`.
    lo, hi : int, keyword-only
        Bounds of the result.
    per_gene_value : int, keyword-only

    Returns
    -------
    int
    """
    values = sum(b - a + 1 for a, b in _ranges(degree_range, "degree_range") + _ranges(knot_range, "knot_range"))
    return int(min(max(per_gene_value * values, lo), hi))


def stratified_subsample(uv, n: int, *, seed: int | None = 0, cells: int | None = None) -> np.ndarray:
    """Indices of a stratified random subsample of about ``n`` parameter points.

    The unit square is cut into ``g × g`` cells (``g = cells`` or ``⌊√(n/4)⌋``, about four
    points a cell); each non-empty cell keeps ``c · n/N`` of its ``c`` points, rounded up or
    down at random (unbiased) but at least one, drawn with ``numpy.random.default_rng(seed)``:
    every non-empty cell is represented and the density of the sample follows the data's
    (proportional allocation).  The size is ``n`` in expectation, plus the sparse cells
    raised to one point; at most ``n`` + the number of cells.

    Parameters
    ----------
    uv : (N, 2) array
        Parameters in [0, 1]².
    n : int
        Target size; ``n >= N`` returns every index.
    seed : int or None, keyword-only
    cells : int, optional, keyword-only
        Cells per direction.

    Returns
    -------
    ndarray of int (m,)
        Sorted indices into ``uv``.
    """
    U = np.asarray(uv, dtype=np.float64)
    if U.ndim != 2 or U.shape[1] != 2:
        raise InputError(f"uv must have shape (N, 2), got {U.shape}", parameter="uv")
    N = len(U)
    n = int(n)
    if n < 1:
        raise InputError(f"the subsample size must be >= 1, got {n}", parameter="n")
    if n >= N:
        return np.arange(N)
    g = int(cells) if cells is not None else max(1, int(math.isqrt(max(n // 4, 1))))
    ij = np.clip((np.clip(U, 0.0, 1.0) * g).astype(np.int64), 0, g - 1)
    cell = ij[:, 0] * g + ij[:, 1]
    rng = np.random.default_rng(seed)
    perm = rng.permutation(N)
    order = perm[np.argsort(cell[perm], kind="stable")]  # grouped by cell, random inside a cell
    counts = np.bincount(cell, minlength=g * g)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    # c·n/N rounded at random (unbiased: the sample's density follows the data's), at least 1
    quota = np.maximum(np.floor(counts * (n / N) + rng.random(g * g)), counts > 0).astype(np.int64)
    rank = np.arange(N) - starts[cell[order]]
    return np.sort(order[rank < quota[cell[order]]])


# ----------------------------------------------------------------------------- evaluation
_WORKER_FITNESS = None


def _openblas_controls() -> list:
    """``(set_num_threads, get_num_threads)`` of every OpenBLAS loaded in this process (numpy's, scipy's)."""
    import ctypes

    try:
        with open("/proc/self/maps") as fh:
            paths = {ln.split()[-1] for ln in fh if "openblas" in ln.lower() and ln.split()[-1].startswith("/")}
    except OSError:
        return []
    out = []
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for suffix in ("openblas_%s_num_threads", "scipy_openblas_%s_num_threads",
                       "scipy_openblas_%s_num_threads64_", "openblas_%s_num_threads64_"):
            set_fn, get_fn = getattr(lib, suffix % "set", None), getattr(lib, suffix % "get", None)
            if set_fn is not None:
                out.append((set_fn, get_fn))
                break
    return out


def _limit_blas_threads(n: int = 1) -> int:
    """Set the thread count of every loaded OpenBLAS (best effort, no threadpoolctl); returns how many."""
    controls = _openblas_controls()
    for set_fn, _ in controls:
        set_fn(int(n))
    return len(controls)


@contextlib.contextmanager
def _blas_threads(n: int = 1):
    """Run a block with every loaded OpenBLAS at ``n`` threads, then restore their counts.

    What ``OPENBLAS_NUM_THREADS=n`` does at start-up, for a process whose numpy is already
    loaded (best effort: a BLAS other than OpenBLAS is left alone).  The same bits as that
    setting (OpenBLAS at one thread takes its single-threaded paths either way).  scipy.linalg is
    imported first, so that scipy's own OpenBLAS is loaded (and limited) too.
    """
    with contextlib.suppress(ImportError):
        import scipy.linalg  # noqa: F401  (loads scipy's OpenBLAS)
    controls = _openblas_controls()
    old = [get_fn() if get_fn is not None else None for _, get_fn in controls]
    for set_fn, _ in controls:
        set_fn(int(n))
    try:
        yield len(controls)
    finally:
        for (set_fn, _), k in zip(controls, old):
            if k is not None and int(k) > 0:
                set_fn(int(k))


def _init_worker(fitness, env, parent_pid=None):
    global _WORKER_FITNESS
    from .._signals import init_pool_worker

    init_pool_worker(parent_pid)  # SIGINT ignored (the parent stops us), dies with the parent
    os.environ.update(env)
    _limit_blas_threads(1)
    _WORKER_FITNESS = fitness


def _call_worker(genotype):
    return _WORKER_FITNESS(genotype)


class _Levels:
    """Picklable dispatcher over fitness levels: ``(level, genotype) -> fitnesses[level](genotype)``."""

    def __init__(self, fitnesses):
        self.fitnesses = tuple(fitnesses)

    def __call__(self, item):
        level, genotype = item
        return self.fitnesses[level](genotype)


_SINGLE_THREAD_ENV = {
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMBA_NUM_THREADS": "1",
}


@contextlib.contextmanager
def _env(vars_):
    old = {k: os.environ.get(k) for k in vars_}
    os.environ.update(vars_)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


_CHUNKS_PER_WORKER = 12  # chunks per worker and batch: balance (many) against the per-task overhead (few)


def _cost(g) -> float:
    """Relative cost estimate of a least-squares fitness: control points times the basis support.

    The collocation block has ``(p + 1)(q + 1)`` nonzeros per point row and the normal equations
    ``n_cp`` unknowns; only the order of the tasks depends on it, never a result.
    """
    (p, q), (r1, r2) = g.degrees, g.n_knots
    return float((p + 1) * (q + 1) * (p + 1 + r1) * (q + 1 + r2))


class _Evaluator:
    """Evaluate genotypes with a cache, serially or through an Executor."""

    def __init__(self, fitness, jobs, executor, idle: bool = False):
        # ``fitness`` is a _Levels dispatcher: items are (level, genotype), cached per level
        self.fitness = fitness
        self.cache: dict = {}
        self.evaluations = 0
        self.level_evaluations: dict = {}
        self.requests = 0
        self.profile: dict = {}  # max degree -> [evaluations, seconds, control points] (info "seconds", "n_cp")
        self._own = None
        self._stack = contextlib.ExitStack()
        if executor is not None:
            self.executor = executor
            self._map = lambda items: list(executor.map(fitness, items))
        elif jobs is not None and jobs > 1:
            # fork where the platform has it (no re-import of the caller's main module, fast
            # start); each worker limits its BLAS to one thread in the initializer.  The
            # environment is also set so that spawned workers start single-threaded.
            self._stack.enter_context(_env(_SINGLE_THREAD_ENV))
            ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
            self._own = cf.ProcessPoolExecutor(
                max_workers=jobs, mp_context=ctx, initializer=_init_worker,
                initargs=(fitness, _SINGLE_THREAD_ENV, os.getpid()))
            self.executor = self._own
            n = jobs

            def _m(items):
                # longest first (LPT): the tasks go out in order of an estimated cost, in small
                # chunks, so that the generation's barrier waits on a short, cheap tail only;
                # the results are put back into the order of ``items`` (same values, same order)
                order = sorted(range(len(items)), key=lambda i: -_cost(items[i][1]))
                chunk = max(1, len(items) // (_CHUNKS_PER_WORKER * n))
                out = [None] * len(items)
                results = self._own.map(_call_worker, [items[i] for i in order], chunksize=chunk)
                if idle:  # the workers are forked now (at the first submit): the parent's idle tasks
                    from .. import _idle

                    _idle.start()
                for i, res in zip(order, results):
                    out[i] = res
                return out

            self._map = _m
        else:
            self.executor = None
            self._map = lambda items: [fitness(g) for g in items]

    def close(self, terminate: bool = False):
        """Shut the own pool down; ``terminate``: at once (interrupt), killing the running tasks."""
        if self._own is not None:
            if terminate:
                procs = list((getattr(self._own, "_processes", None) or {}).values())
                for proc in procs:
                    with contextlib.suppress(Exception):
                        proc.terminate()
                self._own.shutdown(wait=False, cancel_futures=True)
                for proc in procs:
                    with contextlib.suppress(Exception):
                        proc.join(1.0)
            else:
                self._own.shutdown(wait=True, cancel_futures=True)
            self._own = None
        self._stack.close()

    def __call__(self, genotypes: Sequence[Genotype], level: int = 0) -> list:
        keys = [(level, g.key()) for g in genotypes]
        self.requests += len(keys)
        todo, todo_keys, seen = [], [], set()
        for g, k in zip(genotypes, keys):
            if k not in self.cache and k not in seen:
                seen.add(k)
                todo.append((level, g))
                todo_keys.append(k)
        if todo:
            results = self._map(todo)
            self.evaluations += len(todo)
            self.level_evaluations[level] = self.level_evaluations.get(level, 0) + len(todo)
            for (_, g), k, res in zip(todo, todo_keys, results):
                phi, feas, info = res
                info = dict(info or {})
                self.cache[k] = (float(phi), bool(feas), info)
                row = self.profile.setdefault(max(g.degrees), [0, 0.0, 0])
                row[0] += 1
                row[1] += float(info.get("seconds", 0.0))
                row[2] += int(info.get("n_cp", 0))
        return [self.cache[k] for k in keys]


# ----------------------------------------------------------------------------- result
@dataclass
class SearchResult:
    """Outcome of :func:`erasmus`.

    Attributes
    ----------
    best : Genotype
        Best feasible individual (the best penalised one if none was feasible).
    phi : float
    feasible : bool
    info : dict
        The fitness's info for ``best``.
    history : dict
        ``best_phi``, ``mean_phi`` (over finite feasible Φ), ``n_feasible``, ``n_species``,
        ``penalty``, ``evaluations`` per generation (generation 0 = initial population),
        each a list of length ``generations + 1``.
    evaluations : int
        Number of fitness evaluations (cache hits not counted).
    requests : int
        Number of individuals evaluated including cache hits.
    seconds : float
    profile : dict
        Where the evaluations went: per larger degree ``max(p1, p2)``, ``evaluations``,
        ``seconds`` (the fitness's ``info["seconds"]``, summed over workers) and mean
        ``n_cp`` (``info["n_cp"]``; 0 when the fitness does not report them).
    generations_run : int
        Generations after the initial population (``generations`` unless stopped early).
    stop_reason : str
        ``"generations"`` (the limit) or ``"stalled"`` (early stopping, ``patience``);
        ``"interrupted"`` in the partial result of :class:`~nurbsfit.errors.FitInterrupted`.
    full_evaluations : int
        Evaluations of ``fitness`` itself (the rest went to ``screen_fitness``).
    species_best : dict
        ``(p1, p2, r1, r2) -> (phi, Genotype)``: the best feasible ``fitness`` value found in
        each species visited (for a choice among nearly equal species, see
        :func:`simplest_within`).
    """

    best: Genotype
    phi: float
    feasible: bool
    info: dict
    history: dict = field(default_factory=dict)
    evaluations: int = 0
    requests: int = 0
    seconds: float = 0.0
    profile: dict = field(default_factory=dict)
    generations_run: int = 0
    stop_reason: str = "generations"
    full_evaluations: int = 0
    species_best: dict = field(default_factory=dict)


def _species_key(k) -> tuple:
    """Simplicity order of :func:`simplest_within` and :func:`search_simpler` for a species ``(p1, p2, r1, r2)``."""
    return (abs(k[0] - 3) + abs(k[1] - 3), (k[0] + k[2] + 1) * (k[1] + k[3] + 1), tuple(k))


def simplest_within(species_best: dict, rel: float):
    """The simplest species whose best Φ is within ``rel`` (relative) of the best of all.

    Simplest: degrees closest to bicubic (``|p1 − 3| + |p2 − 3|``, CAD's standard degree, C2 at
    simple knots), then the fewest control points, then the lowest degrees and knot counts —
    the one-standard-error rule of model selection: where the objective cannot tell nets
    apart (on real scans many species lie within a few per cent, and which of them wins moves
    when the same shape is sampled differently), take the conventional, smallest one.

    Parameters
    ----------
    species_best : dict, :attr:`SearchResult.species_best`
    rel : float >= 0

    Returns
    -------
    (phi, Genotype) of the chosen species, or None when ``species_best`` is empty
    """
    items = [(k, v) for k, v in species_best.items() if np.isfinite(v[0])]
    if not items:
        return None
    best = min(v[0] for _, v in items)
    near = [(k, v) for k, v in items if v[0] <= best * (1.0 + float(rel)) or v[0] == best]
    _, v = min(near, key=lambda kv: _species_key(kv[0]))  # keys are distinct: no tie
    return v


def search_simpler(fitness, species_best: dict, rel: float, degree_range, knot_range, *,
                   steps=(0.2, 0.1, 0.05), max_species: int = 24, max_searched: int = 4):
    """Give the species simpler than :func:`simplest_within`'s pick a search of their own.

    :func:`simplest_within` compares the best individual *seen* of each species; the genetic
    search spends its evaluations near the best Φ, so a simpler species within the tolerance
    may never be visited, or only with poor knots, and which one is depends on the sampling
    (on femur4_patch0 subdivided 4×, the GA never visited the (2, 3) species with 1 × 1 or
    1 × 2 knots that it had found within 8 % on the original).  Here every species of the
    box that is simpler than the pick (order of :func:`simplest_within`) and has fewer
    control points gets, simplest first, a deterministic search: its uniform-knot individual
    (all genes 0.5) and, from the better of that and its best seen, a coordinate search of
    the knot genes (each gene ± each of ``steps``, first improvement kept; one pass per
    step).  The coordinate search is run only where it can reach the tolerance: where the
    uniform Φ divided by the gain the knot search gave the best species (its uniform Φ over
    its best Φ) is within ``rel`` of the best.  The first species that reaches the tolerance
    ends the search (it is the simplest within it, the one :func:`simplest_within` picks).

    Deterministic (no random draws), so the choice depends only on the data and the box.

    Parameters
    ----------
    fitness : callable, ``fitness(genotype) -> (phi, feasible, info)`` (the one that
        produced ``species_best``)
    species_best : dict, :attr:`SearchResult.species_best`
    rel : float >= 0, the tolerance of :func:`simplest_within`
    degree_range, knot_range : (lo, hi) or ((lo1, hi1), (lo2, hi2))
    steps : sequence of float, the gene steps of the coordinate search
    max_species : int, at most this many species get their uniform individual (the simplest)
    max_searched : int, at most this many of them get the coordinate search

    Returns
    -------
    (dict, int)
        ``species_best`` with the values found (a copy), and the evaluations made.
    """
    out = dict(species_best)
    pick = simplest_within(out, rel)
    if pick is None or rel <= 0:
        return out, 0
    deg = _ranges(degree_range, "degree_range")
    kn = _ranges(knot_range, "knot_range")
    best_phi = min(v[0] for v in out.values() if np.isfinite(v[0]))
    target = best_phi * (1.0 + float(rel))
    pk = pick[1].degrees + pick[1].n_knots
    n_eval, n_searched = 0, 0

    def ev(g):
        nonlocal n_eval
        n_eval += 1
        phi, ok, _ = fitness(g)
        return float(phi) if ok and np.isfinite(phi) else float("inf")

    def uniform(k):
        return Genotype(k[:2], (np.full(k[2], 0.5), np.full(k[3], 0.5)))

    bk = min(out, key=lambda k: out[k][0])
    gain = max(1.0, ev(uniform(bk)) / best_phi) if np.isfinite(best_phi) and best_phi > 0 else 1.0
    cands = [(p1, p2, r1, r2) for p1 in range(deg[0][0], deg[0][1] + 1) for p2 in range(deg[1][0], deg[1][1] + 1)
             for r1 in range(kn[0][0], kn[0][1] + 1) for r2 in range(kn[1][0], kn[1][1] + 1)]
    cands = sorted((k for k in cands if _species_key(k) < _species_key(pk)
                    and _species_key(k)[1] < _species_key(pk)[1]), key=_species_key)[:max(0, int(max_species))]
    for k in cands:
        gu = uniform(k)
        phi_u = ev(gu)
        cur = (phi_u, gu)
        if k in out and out[k][0] < cur[0]:
            cur = out[k]
        if np.isfinite(cur[0]) and cur[0] > target and phi_u / gain <= target and n_searched < max_searched:
            n_searched += 1
            for h in steps:  # coordinate search of the knot genes
                for j in (0, 1):
                    for i in range(k[2 + j]):
                        for sgn in (1.0, -1.0):
                            b = [np.array(x) for x in cur[1].betas]
                            b[j][i] = float(np.clip(b[j][i] + sgn * h, 0.02, 0.98))
                            g = Genotype(k[:2], tuple(b))
                            phi = ev(g)
                            if phi < cur[0]:
                                cur = (phi, g)
                                break
                if cur[0] <= target:
                    break
        if np.isfinite(cur[0]) and (k not in out or cur[0] < out[k][0]):
            out[k] = cur
        if cur[0] <= target:
            break
    return out, n_eval


def _in_ranges(g: Genotype, deg, kn) -> bool:
    return all(lo <= d <= hi for d, (lo, hi) in zip(g.degrees, deg)) and \
        all(lo <= r <= hi for r, (lo, hi) in zip(g.n_knots, kn))


def _knot_grid(lo: int, hi: int, n: int = 9) -> list:
    """About ``n`` interior-knot counts from ``lo`` to ``hi``, denser at the low end (geometric)."""
    g = np.unique(np.round(np.geomspace(lo + 1, hi + 1, n)).astype(int) - 1)
    return sorted(set(int(x) for x in g) | {int(lo), int(hi)})


def species_sweep(fitness, degree_range, knot_range, *, keep: int = 8, rounds: int = 3,
                  jobs: int | None = None, executor: cf.Executor | None = None):
    """The best uniform-knot species by a deterministic coordinate search (seeds for :func:`erasmus`).

    Every candidate is a genotype with all knot genes 0.5 (uniform interior knots, Eq. 31).
    First the square species ``(p, p), (r, r)`` on a geometric grid of knot counts; then, from
    the best, each direction in turn: every degree of its range times the grid and the
    neighbours ``r ± 1, ± 2`` of the current count, the other direction fixed, until nothing
    improves (at most ``rounds`` times).  A few hundred least-squares solves on the screening
    subsample: cheap next to the search, and what makes the search's outcome stable where
    many species have nearly the same Φ (the genetic search alone may settle on any of them,
    depending on sampling and seed; seeded, it starts from the best uniform species and can
    only improve on it by its knot values).

    Parameters
    ----------
    fitness : callable, ``fitness(genotype) -> (phi, feasible, info)``
    degree_range, knot_range : (lo, hi) or ((lo1, hi1), (lo2, hi2))
    keep : int, how many of the best distinct feasible species to return
    rounds : int, passes of the coordinate search
    jobs : int, optional
        Worker processes (as in :func:`erasmus`); each batch of candidates (the square species,
        then each direction's) is evaluated at once.  The outcome does not depend on it: the
        minimum is taken over the same values in the same order.
    executor : concurrent.futures.Executor, optional
        Use this executor instead.

    Returns
    -------
    (list of Genotype, best first; int, the evaluations made)
    """
    deg = _ranges(degree_range, "degree_range")
    kn = _ranges(knot_range, "knot_range")
    grids = [_knot_grid(lo, hi) for lo, hi in kn]
    seen = {}
    evaluate = _Evaluator(_Levels((fitness,)), jobs, executor)

    def batch(keys):  # evaluate the new ones of ``keys`` together (in the pool where there is one)
        new = [k for k in dict.fromkeys(keys) if k not in seen]
        gs = [Genotype((p, q), (np.full(r1, 0.5), np.full(r2, 0.5))) for p, q, r1, r2 in new]
        for key, g, (phi, ok, _) in zip(new, gs, evaluate(gs) if gs else []):
            seen[key] = (float(phi) if ok and np.isfinite(phi) else float("inf"), g)

    def ev(p, q, r1, r2):
        return seen[(p, q, r1, r2)][0]

    lo_d, hi_d = max(deg[0][0], deg[1][0]), min(deg[0][1], deg[1][1])
    sq = [(p, p, r, r) for p in range(lo_d, hi_d + 1) for r in sorted(set(grids[0]) & set(grids[1]))]
    if not sq:  # no common square species: the lower corner of the box
        sq = [(deg[0][0], deg[1][0], kn[0][0], kn[1][0])]
    try:
        batch(sq)
        best = min(sq, key=lambda k: ev(*k))
        best = _sweep_rounds(best, batch, ev, deg, kn, grids, rounds)
    finally:
        evaluate.close()
    ranked = sorted((v for v in seen.values() if np.isfinite(v[0])), key=lambda v: v[0])
    return [g for _, g in ranked[:max(0, int(keep))]], len(seen)


def _sweep_rounds(best, batch, ev, deg, kn, grids, rounds):
    """The coordinate passes of :func:`species_sweep` from ``best``; returns the best key."""
    for _ in range(int(rounds)):
        start = best
        for j in (0, 1):
            lo, hi = kn[j]
            rj = best[2 + j]
            rs = sorted({r for r in grids[j] + [rj - 2, rj - 1, rj + 1, rj + 2] if lo <= r <= hi})
            cands = []
            for d in range(deg[j][0], deg[j][1] + 1):
                for r in rs:
                    k = list(best)
                    k[j], k[2 + j] = d, r
                    cands.append(tuple(k))
            batch(cands)
            best = min([best] + cands, key=lambda k: ev(*k))
        if best == start:
            break
    return best


# ----------------------------------------------------------------------------- operators
def _logit(x):
    return np.log(x) - np.log1p(-x)


class _Ops:
    def __init__(self, rng, deg_rng, knot_rng, beta_rng, p_cross, p_mut, p_shift, p_mut_ch, init_spread):
        self.rng = rng
        self.deg = deg_rng
        self.kn = knot_rng
        self.beta = beta_rng
        self.p_cross = p_cross
        self.p_mut = p_mut
        self.p_shift = p_shift
        self.p_mut_ch = p_mut_ch
        self.init_spread = init_spread

    def random_individual(self) -> Genotype:
        rng = self.rng
        degs = tuple(int(rng.integers(lo, hi + 1)) for lo, hi in self.deg)
        rs = [int(rng.integers(lo, hi + 1)) for lo, hi in self.kn]
        betas = tuple(np.clip(0.5 + self.init_spread * (rng.random(r) - 0.5), *self.beta) for r in rs)
        return Genotype(degs, betas)

    def crossover(self, a: Genotype, b: Genotype) -> tuple:
        rng = self.rng
        if rng.random() >= self.p_cross:
            return a, b
        swap = rng.random(4) < 0.5  # genes p1, r1, p2, r2
        da = [a.degrees[0], a.degrees[1]]
        db = [b.degrees[0], b.degrees[1]]
        for j, gi in ((0, 0), (1, 2)):
            if swap[gi]:
                da[j], db[j] = db[j], da[j]
        ca, cb = [], []
        for j, gi in ((0, 1), (1, 3)):
            sa, sb = a.betas[j], b.betas[j]
            na, nb = self._cross_section(sa, sb)
            if swap[gi]:  # the r_j gene is exchanged: children take the other frame
                na, nb = nb, na
            ca.append(na)
            cb.append(nb)
        return Genotype(tuple(da), tuple(ca)), Genotype(tuple(db), tuple(cb))

    def _cross_section(self, sa, sb):
        """One-point crossover of two modular sections, aligned with the chromosome shift.

        Returns the child built on ``sa`` (length of ``sa``) and the one built on ``sb``.
        """
        rng = self.rng
        la, lb = len(sa), len(sb)
        long_is_a = la >= lb
        ll, ls = (la, lb) if long_is_a else (lb, la)
        off = 0
        if ll != ls and rng.random() < self.p_shift:
            off = int(rng.integers(0, ll - ls + 1))
        if ls == 0:
            return sa.copy(), sb.copy()
        cut = int(rng.integers(0, ls))  # overlap positions >= cut (short-section index) exchanged
        ca, cb = sa.copy(), sb.copy()
        if long_is_a:
            ia = np.arange(off + cut, off + ls)
            ib = np.arange(cut, ls)
        else:
            ia = np.arange(cut, ls)
            ib = np.arange(off + cut, off + ls)
        ca[ia] = sb[ib]
        cb[ib] = sa[ia]
        return ca, cb

    def mutate(self, g: Genotype) -> Genotype:
        rng = self.rng
        degs = list(g.degrees)
        for j in range(2):
            lo, hi = self.deg[j]
            if rng.random() < self.p_mut and hi > lo:
                choices = [d for d in range(lo, hi + 1) if d != degs[j]]
                degs[j] = int(choices[int(rng.integers(0, len(choices)))])
        betas = []
        for j in range(2):
            b = g.betas[j].copy()
            if b.size:
                hit = rng.random(b.size) < self.p_mut
                steps = rng.normal(0.0, 0.5, size=b.size)
                if hit.any():
                    z = _logit(b[hit]) + steps[hit]
                    b[hit] = np.clip(1.0 / (1.0 + np.exp(-z)), *self.beta)
            lo, hi = self.kn[j]
            if rng.random() < self.p_mut_ch[j]:
                add = rng.random() < 0.5
                pos_draw = rng.random()
                if add and b.size >= hi:
                    add = False
                elif not add and b.size <= lo:
                    add = True
                if add and b.size < hi:
                    pos = int(pos_draw * (b.size + 1))
                    b = np.insert(b, pos, 0.5)
                elif not add and b.size > lo:
                    pos = min(int(pos_draw * b.size), b.size - 1)
                    b = np.delete(b, pos)
            betas.append(b)
        return Genotype(tuple(degs), tuple(betas))


def _penalise(phis, feas, viol):
    """ADP: penalised Φ and the penalty coefficient of this generation (module docstring)."""
    phis = np.array(phis, dtype=float)
    feas = np.asarray(feas, dtype=bool)
    viol = np.maximum(np.asarray(viol, dtype=float), 1e-12)
    finite = np.isfinite(phis)
    if not finite.any():
        return np.ones_like(phis) + viol, 1.0
    phis[~finite] = phis[finite].max()
    spread = phis.max() - phis.min()
    scale = spread if spread > 0 else max(abs(phis.max()), 1.0)
    inf = ~feas
    if not inf.any():
        return phis, 0.0
    if feas.any():
        best_f = phis[feas].min()
        p = np.max(np.maximum(best_f - phis[inf], 0.0) / viol[inf]) + 0.01 * scale
    else:
        p = scale
    out = phis.copy()
    out[inf] += p * viol[inf]
    return out, float(p)


def _roulette(rng, penal, k):
    hi, lo = penal.max(), penal.min()
    delta = 0.01 * (hi - lo) if hi > lo else 1.0
    w = hi - penal + delta
    w = w / w.sum()
    return rng.choice(len(penal), size=k, p=w)


def _ranges(value, name, n=2):
    arr = np.asarray(value, dtype=object)
    if arr.ndim == 1 and len(arr) == 2 and not isinstance(value[0], (tuple, list, np.ndarray)):
        pairs = [(int(value[0]), int(value[1]))] * n
    else:
        pairs = [(int(a), int(b)) for a, b in value]
    for lo, hi in pairs:
        if lo > hi:
            raise InputError(f"{name}: lower bound {lo} is above upper bound {hi}; pass LO <= HI")
    return pairs


def erasmus(
    fitness: Callable[[Genotype], tuple],
    *,
    degree_range=(1, 6),
    knot_range=(1, 10),
    beta_range=(0.001, 0.999),
    population: int = 200,
    generations: int = 150,
    p_cross: float = 0.85,
    p_mut: float | None = None,
    p_shift: float = 0.5,
    p_mut_ch=None,
    n_elite: int = 1,
    init_spread: float = 0.2,
    seed: int | None = 0,
    jobs: int | None = 1,
    executor: cf.Executor | None = None,
    quiet: bool = True,
    desc: str = "MEP",
    callback: Callable[[int, dict], None] | None = None,
    patience: int | None = None,
    stop_tol: float = 1e-4,
    screen_fitness: Callable[[Genotype], tuple] | None = None,
    elite_fraction: float = 0.1,
    initial=None,
) -> SearchResult:
    """Minimise ``Φ`` over genotypes with the ERASMUS genetic algorithm (paper 1 Eq. 36, Table 3).

    Parameters
    ----------
    fitness : callable
        ``fitness(genotype) -> (phi, feasible, info)``; deterministic; picklable when
        ``jobs > 1`` (it is sent once to each worker).  ``info["violation"]`` (> 0) may
        give the size of the constraint violation of an infeasible individual.
    degree_range : (lo, hi) or ((lo1, hi1), (lo2, hi2))
        Degree bounds (paper §5: [1, 6]).
    knot_range : (lo, hi) or ((lo1, hi1), (lo2, hi2))
        Bounds on the number of interior knots ``r_j`` (= chromosome-number bounds).
    beta_range : (lo, hi)
        Knot-gene bounds (Table 2: [0.001, 0.999]).
    population, generations : int
        ``N_ind`` (200) and ``N_gen`` (150).
    p_cross, p_mut, p_shift, p_mut_ch : float
        Table 3; ``p_mut`` defaults to ``1/N_ind``, ``p_mut_ch`` to
        ``(n_ch_ub − n_ch_lb)/N_ind`` per direction (a float or a pair).
    n_elite : int
        Individuals copied unchanged into the next generation.
    init_spread : float
        Width of the initial knot genes around 0.5.
    seed : int or None
        Seed of ``numpy.random.default_rng``.
    jobs : int or None
        Worker processes (None: ``os.cpu_count()``; 1: in-process).
    executor : concurrent.futures.Executor, optional
        Use this executor instead (``fitness`` is then submitted with every task).
    quiet : bool
        No progress bar.
    callback : callable, optional
        ``callback(generation, stats)`` after each generation.
    patience : int, optional
        Early stopping: end the search when the best Φ has not improved by more than
        ``stop_tol`` (relative) for ``patience`` generations (``None``: run all
        ``generations``).  ``SearchResult.stop_reason`` says which happened.
    stop_tol : float
        Relative improvement of the best Φ that counts as progress (1e-4).
    screen_fitness : callable, optional
        Multi-fidelity search: a cheaper estimate of ``fitness`` on the same scale (e.g. the
        size-free objective on a stratified subsample of the points,
        :func:`stratified_subsample`).  Every individual is ranked, selected and bred on
        ``screen_fitness``; each generation the best ``elite_fraction`` of the population
        (by the screened, penalised Φ; at least one) is re-evaluated with ``fitness``, and
        only those full values make the best individual, the elite carried to the next
        generation and the early-stopping test: the result's Φ is always a ``fitness``
        value.
    elite_fraction : float
        Share of each generation re-evaluated with ``fitness`` (0.1) under ``screen_fitness``.
    initial : sequence of Genotype, optional
        Individuals that take the first places of the initial population (e.g. the best
        uniform-knot species of :func:`species_sweep`); those outside ``degree_range`` /
        ``knot_range`` are left out.  The random individuals are drawn as without them, so the
        random stream is the same.

    Returns
    -------
    SearchResult
    """
    from .._progress import progress

    t0 = time.perf_counter()
    if population < 2:
        raise InputError(f"population must be at least 2 individuals, got {population}")
    if generations < 0:
        raise InputError(f"generations must be >= 0, got {generations}")
    deg = _ranges(degree_range, "degree_range")
    kn = _ranges(knot_range, "knot_range")
    for lo, hi in deg:
        if lo < 1:
            raise InputError(f"degree_range: degrees must be >= 1, got lower bound {lo}")
    for lo, hi in kn:
        if lo < 0:
            raise InputError(f"knot_range: interior-knot counts must be >= 0, got lower bound {lo}")
    blo, bhi = float(beta_range[0]), float(beta_range[1])
    if not (0.0 < blo <= 0.5 <= bhi < 1.0):
        raise InputError(f"beta_range must satisfy 0 < lo <= 0.5 <= hi < 1, got ({blo}, {bhi})")
    if p_mut is None:
        p_mut = 1.0 / population
    if p_mut_ch is None:
        p_mut_ch = tuple((hi - lo) / population for lo, hi in kn)
    elif np.isscalar(p_mut_ch):
        p_mut_ch = (float(p_mut_ch), float(p_mut_ch))
    if jobs is None:
        jobs = os.cpu_count() or 1
    n_elite = max(0, min(int(n_elite), population))

    if patience is not None and int(patience) < 1:
        raise InputError(f"patience must be >= 1 generation (or None: no early stopping), got {patience}",
                         parameter="patience")
    if not (0.0 < float(elite_fraction) <= 1.0):
        raise InputError(f"elite_fraction must lie in ]0, 1], got {elite_fraction}", parameter="elite_fraction")
    multi = screen_fitness is not None
    n_full = max(1, int(math.ceil(float(elite_fraction) * population))) if multi else population

    rng = np.random.default_rng(seed)
    ops = _Ops(rng, deg, kn, (blo, bhi), p_cross, p_mut, p_shift, p_mut_ch, init_spread)
    # level 0: the fitness; level 1: the screening estimate
    evaluate = _Evaluator(_Levels((fitness, screen_fitness) if multi else (fitness,)), jobs, executor, idle=True)
    hist = {k: [] for k in ("best_phi", "mean_phi", "n_feasible", "n_species", "penalty", "evaluations")}
    best = None  # (phi, feasible, genotype, info), from `fitness` values only
    species = {}  # (p1, p2, r1, r2) -> (phi, genotype): the best full value per species
    ref_phi, stall, stop_reason, gens_run = None, 0, "generations", 0

    def better(cand, cur):
        if cur is None:
            return True
        if cand[1] != cur[1]:
            return cand[1]
        return cand[0] < cur[0]

    try:
        pop = [ops.random_individual() for _ in range(population)]
        seeded = [g for g in (initial or ()) if _in_ranges(g, deg, kn)][:population]
        pop[:len(seeded)] = seeded
        with progress(generations + 1, desc=desc, quiet=quiet, unit="gen") as bar:
            for gen in range(generations + 1):
                gens_run = gen
                res = evaluate(pop, 1 if multi else 0)
                phis = np.array([r[0] for r in res])
                feas = np.array([r[1] for r in res])
                viol = np.array([(r[2].get("violation", 1.0) if not r[1] else 0.0) for r in res], dtype=float)
                viol[~feas & (viol <= 0)] = 1.0
                penal, pen = _penalise(phis, feas, viol)
                if multi:  # re-evaluate the screened elite on the fitness itself
                    top = np.argsort(penal, kind="stable")[:n_full]
                    full = evaluate([pop[i] for i in top], 0)
                    cands = [(full[k][0], full[k][1], pop[i], full[k][2]) for k, i in enumerate(top)]
                else:
                    cands = [(phis[i], bool(feas[i]), pop[i], res[i][2]) for i in range(population)]
                for cand in cands:
                    if np.isfinite(cand[0]) and better((float(cand[0]), bool(cand[1])) + cand[2:], best):
                        best = (float(cand[0]), bool(cand[1])) + cand[2:]
                    if cand[1] and np.isfinite(cand[0]):
                        sk = cand[2].degrees + cand[2].n_knots
                        if sk not in species or float(cand[0]) < species[sk][0]:
                            species[sk] = (float(cand[0]), cand[2])
                if best is not None and best[1]:  # early stopping on the best feasible Φ
                    if ref_phi is None or ref_phi - best[0] > float(stop_tol) * abs(ref_phi):
                        ref_phi, stall = best[0], 0
                    else:
                        stall += 1
                ok = feas & np.isfinite(phis)
                stats = {
                    "best_phi": float(best[0]) if best is not None else float("nan"),
                    "mean_phi": float(phis[ok].mean()) if ok.any() else float("nan"),
                    "n_feasible": int(ok.sum()),
                    "n_species": len({g.n_knots for g in pop}),
                    "penalty": pen,
                    "evaluations": evaluate.evaluations,
                }
                for k, v in stats.items():
                    hist[k].append(v)
                if callback is not None:
                    callback(gen, stats)
                bar.update(1)
                bar.set_postfix_str(f"best Φ={stats['best_phi']:.6g}")
                if gen == generations:
                    break
                if patience is not None and stall >= int(patience):
                    stop_reason = "stalled"
                    break
                order = np.argsort(penal, kind="stable")
                if multi:  # the elite: the best full-data individual, then the best screened ones
                    new = [best[2]] if (best is not None and n_elite) else []
                    keys = {g.key() for g in new}
                    for i in order:
                        if len(new) >= n_elite:
                            break
                        if pop[i].key() not in keys:
                            new.append(pop[i])
                            keys.add(pop[i].key())
                else:
                    new = [pop[i] for i in order[:n_elite]]
                n_child = population - len(new)
                parents = _roulette(rng, penal, 2 * ((n_child + 1) // 2))
                for k in range(0, len(parents), 2):
                    c1, c2 = ops.crossover(pop[parents[k]], pop[parents[k + 1]])
                    new.append(ops.mutate(c1))
                    if len(new) < population:
                        new.append(ops.mutate(c2))
                pop = new
    except KeyboardInterrupt as exc:  # Ctrl-C / SIGTERM: stop the workers now, hand back the best so far
        evaluate.close(terminate=True)
        if best is None:
            raise
        from ..errors import FitInterrupted

        raise FitInterrupted("search interrupted", partial=SearchResult(
            best=best[2], phi=float(best[0]), feasible=bool(best[1]), info=best[3], history=hist,
            evaluations=evaluate.evaluations, requests=evaluate.requests, seconds=time.perf_counter() - t0,
            generations_run=gens_run, stop_reason="interrupted",
            full_evaluations=evaluate.level_evaluations.get(0, 0))) from exc
    finally:
        evaluate.close()
    if best is None:  # nothing finite at all
        best = (float("nan"), False, pop[0], {})
    return SearchResult(
        best=best[2], phi=float(best[0]), feasible=bool(best[1]), info=best[3], history=hist,
        evaluations=evaluate.evaluations, requests=evaluate.requests, seconds=time.perf_counter() - t0,
        generations_run=gens_run, stop_reason=stop_reason,
        full_evaluations=evaluate.level_evaluations.get(0, 0), species_best=species,
        profile={int(d): {"evaluations": n, "seconds": sec, "mean_n_cp": (ncp / n if n else 0.0)}
                 for d, (n, sec, ncp) in sorted(evaluate.profile.items())})
