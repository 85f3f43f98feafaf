"""The genetic search (and batches of scans) on a dask.distributed cluster (optional extra ``dist``).

:class:`DaskExecutor` is a :class:`concurrent.futures.Executor` over a
:class:`distributed.Client`, so :func:`nurbsfit.fit.search.erasmus` (and
:func:`nurbsfit.fit.hybrid.hybrid_fit`, ``executor=``) run on it unchanged;
:func:`dask_executor` opens one from a ``--scheduler`` value: ``local:N`` starts a
:class:`distributed.LocalCluster` of ``N`` single-threaded worker processes, anything
else is the address of a running scheduler (``tcp://host:8786``; see the README,
"Running on several machines").  ``NURBSFIT_SCHEDULER`` is the default of ``--scheduler``
(:func:`resolve_scheduler`).

Method choices
--------------
* **The problem travels once per run.**  ``erasmus`` calls ``executor.map(fitness, items)``
  every generation with the same fitness object (a dispatcher over the full and the
  screening :class:`~nurbsfit.fit.hybrid.LSQFitness`, each holding its prepared
  least-squares problem).  :meth:`DaskExecutor.map` scatters that object to every worker
  once (``broadcast=True``: each worker holds a replica, so losing a worker loses no data;
  a worker that joins later fetches it from a peer) and each task refers to the scattered
  future, so a generation sends only the genotypes (a few hundred bytes each) instead of
  the problem (``N`` points, uv and the prepared structures) per task.  If every replica
  is lost (all workers gone at once), the object is scattered again from the client's
  copy before the batches are resubmitted.
* **Batches per generation.**  A generation's individuals are cut into
  ``batches_per_worker`` (2) contiguous batches per worker, one dask task each: a task
  costs a round trip through the scheduler (about 45 ms measured on the loaded 2-core
  development machine, docs/distributed.md; dask documents ~1 ms on an idle one), an
  evaluation 1–50 ms, so one task per individual would be dominated by overhead, and two
  batches per worker still balance individuals of unequal cost (degree 6 vs 2).  A
  generation costs one ``wait`` and one ``gather`` round trip, whatever its size.
* **A lost worker does not lose the generation.**  The scheduler re-runs the batch that
  was running on a worker that died (its ``allowed-failures``); a batch that still fails
  for a lost worker (``KilledWorker``, cancelled, lost scattered data) is resubmitted here
  up to ``retries`` times, after re-scattering the problem where needed.  An exception
  raised by the fitness itself is not retried: it is a bug or bad input, re-raised.
* **Same results as the local run.**  All random draws stay in the parent
  (:func:`~nurbsfit.fit.search.erasmus`), the fitness is deterministic, each worker limits
  its BLAS to one thread (as the local pool does) and results are put back in submission
  order, so a seed gives the same surface on one process, a process pool or a cluster
  (tests/test_fit_distributed.py compares FitResult numbers, tests/test_cli_batch.py surface.json bytes).
* **Workers.**  ``local:N`` workers are processes with one thread each (the least-squares
  core holds the GIL in parts; threads would serialise), BLAS single-threaded, no
  dashboard.  Remote workers must have the same nurbsfit version installed (the fitness
  is pickled by reference); :func:`dask_executor` checks this up front.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import itertools
import os
import time
import uuid

from ..errors import InputError, MissingDependencyError

__all__ = ["DaskExecutor", "dask_executor", "parse_scheduler", "resolve_scheduler", "require_dask",
           "SCHEDULER_ENV"]

#: environment variable giving the default of ``--scheduler``
SCHEDULER_ENV = "NURBSFIT_SCHEDULER"


def require_dask(what: str = "--scheduler (the search or a batch on dask.distributed)"):
    """Import and return :mod:`distributed`, or raise :class:`MissingDependencyError` naming the extra ``dist``."""
    try:
        import distributed
    except ImportError:
        raise MissingDependencyError("dask[distributed]", "dist", what) from None
    return distributed


def resolve_scheduler(value: str | None) -> str | None:
    """``value``, else ``$NURBSFIT_SCHEDULER``, else None (run locally); blanks count as unset."""
    if value is not None and str(value).strip():
        return str(value).strip()
    env = os.environ.get(SCHEDULER_ENV, "").strip()
    return env or None


def parse_scheduler(text: str) -> tuple:
    """``("local", N)`` for ``local:N`` (``local`` alone: 2 workers), else ``("address", text)``.

    Raises
    ------
    InputError
        ``local:`` followed by anything but a positive integer, or an empty value.
    """
    text = str(text).strip()
    if not text:
        raise InputError("scheduler is empty; pass local:N or the address of a running dask cluster "
                         "(tcp://HOST:8786)", parameter="scheduler")
    if text == "local" or text.startswith("local:"):
        n = text.partition(":")[2] or "2"
        try:
            k = int(n)
        except ValueError:
            k = 0
        if k < 1:
            raise InputError(f"scheduler {text!r}: local:N takes a number of workers N >= 1, e.g. local:2",
                             parameter="scheduler")
        return ("local", k)
    return ("address", text)


# ----------------------------------------------------------------------------- worker side
_BLAS_DONE = False


def _worker_setup():
    global _BLAS_DONE
    if not _BLAS_DONE:
        from .search import _limit_blas_threads

        _limit_blas_threads(1)
        _BLAS_DONE = True


def _run_batch(fn, items):
    """One task: ``[fn(x) for x in items]`` on a worker (``fn`` arrives as the scattered replica)."""
    _worker_setup()
    return [fn(x) for x in items]


def _call(fn, args, kwargs):
    _worker_setup()
    return fn(*args, **kwargs)


def _worker_version():
    from .. import __version__

    return __version__


def _is_loss(exc) -> bool:
    """Whether a task's exception means a lost worker or lost data (retry) rather than a fitness error."""
    try:
        from distributed.scheduler import KilledWorker
    except ImportError:  # pragma: no cover
        KilledWorker = ()  # noqa: N806
    if isinstance(exc, (cf.CancelledError, KilledWorker)):
        return True
    name = type(exc).__name__
    text = str(exc).lower()
    return (name in {"CancelledError", "FutureCancelledError", "FuturesCancelledError", "KilledWorker",
                     "CommClosedError"}
            or ("lost" in text and "scatter" in text))


# ----------------------------------------------------------------------------- executor
class DaskExecutor(cf.Executor):
    """A :class:`concurrent.futures.Executor` over a :class:`distributed.Client`.

    ``map(fn, items)`` sends ``fn`` once (scattered to every worker and kept while the
    same object is mapped again), evaluates ``items`` in batches and returns the results
    in order; lost workers are survived (module docstring).

    Parameters
    ----------
    client : distributed.Client
    batches_per_worker : int
        Tasks per worker and ``map`` call (2).
    retries : int
        Resubmissions of a batch lost with its worker, beyond the scheduler's own (3).
    wait_workers : float
        Seconds to wait for a first worker before failing (60).
    timeout : float, optional
        Seconds a ``map`` call may take when it is given none (default: no limit).

    Attributes
    ----------
    stats : dict
        ``scatters`` (times a function was sent), ``tasks``, ``resubmitted`` (batches
        resubmitted after a loss), ``maps``.
    """

    def __init__(self, client, *, batches_per_worker: int = 2, retries: int = 3, wait_workers: float = 60.0,
                 timeout: float | None = None):
        self.client = client
        self.timeout = timeout
        self.batches_per_worker = max(1, int(batches_per_worker))
        self.retries = int(retries)
        self.wait_workers = float(wait_workers)
        self._fn = None  # the object last scattered (kept alive, so that identity is a valid key)
        self._fn_future = None
        self._token = uuid.uuid4().hex[:8]
        self._count = itertools.count()
        self.stats = {"scatters": 0, "tasks": 0, "resubmitted": 0, "maps": 0}
        self._n_workers = None  # (time, count)

    # -- helpers
    def n_workers(self, max_age: float = 0.0) -> int:
        """Workers now connected (waits up to ``wait_workers`` for the first); a count at most
        ``max_age`` seconds old is reused (a round trip to the scheduler saved)."""
        if self._n_workers is not None and time.monotonic() - self._n_workers[0] <= max_age:
            return self._n_workers[1]
        info = self.client.scheduler_info()
        n = len(info.get("workers", {}))
        if n == 0:
            try:
                self.client.wait_for_workers(1, timeout=self.wait_workers)
            except Exception as exc:  # distributed raises TimeoutError
                raise InputError(f"the dask scheduler at {self.client.scheduler.address} has no workers after "
                                 f"{self.wait_workers:g} s; start some with: dask worker "
                                 f"{self.client.scheduler.address}") from exc
            n = len(self.client.scheduler_info().get("workers", {}))
        self._n_workers = (time.monotonic(), max(1, n))
        return max(1, n)

    def _scattered(self, fn, force: bool = False):
        fut = self._fn_future
        if force or fn is not self._fn or fut is None or fut.status != "finished":
            if fut is not None:
                with contextlib.suppress(Exception):
                    fut.release()
            [fut] = self.client.scatter([fn], broadcast=True, hash=False)
            self._fn, self._fn_future = fn, fut
            self.stats["scatters"] += 1
        return self._fn_future

    def _submit_batch(self, fn_future, items, tag):
        self.stats["tasks"] += 1
        return self.client.submit(_run_batch, fn_future, items, pure=False,
                                  key=f"nurbsfit-batch-{self._token}-{tag}")

    # -- Executor API
    def submit(self, fn, /, *args, **kwargs):
        """One call on the cluster; returns a :class:`distributed.Future` (``result()``, ``done()``)."""
        self.stats["tasks"] += 1
        return self.client.submit(_call, fn, args, kwargs, pure=False)

    def map(self, fn, *iterables, timeout=None, chunksize=None):
        """``[fn(*args) for args in zip(*iterables)]`` on the cluster, in order (a list).

        ``chunksize`` is ignored (batches follow the number of workers); ``timeout``: seconds
        for the whole call.
        """
        if len(iterables) == 1:
            items = list(iterables[0])
            target = fn
        else:
            items = list(zip(*iterables))
            target = _Star(fn)
        if not items:
            return []
        self.stats["maps"] += 1
        gen = next(self._count)
        n_batches = min(len(items), self.batches_per_worker * self.n_workers(max_age=2.0))
        bounds = [round(k * len(items) / n_batches) for k in range(n_batches + 1)]
        batches = [items[a:b] for a, b in zip(bounds[:-1], bounds[1:])]
        fut_fn = self._scattered(target)
        futures = [self._submit_batch(fut_fn, b, f"{gen}-{k}-0") for k, b in enumerate(batches)]
        results = [None] * n_batches
        attempts = [0] * n_batches
        timeout = self.timeout if timeout is None else timeout
        deadline = None if timeout is None else time.monotonic() + float(timeout)
        pending = set(range(n_batches))
        try:
            from distributed import wait

            while pending:
                left = None if deadline is None else max(0.0, deadline - time.monotonic())
                try:  # one round trip for the whole generation (a lost worker's batch is re-run meanwhile)
                    with self.client.as_current():
                        wait([futures[k] for k in pending], timeout=left, return_when="ALL_COMPLETED")
                except Exception as exc:  # wait raises on cancelled futures (lost scattered data): see below
                    if not _is_loss(exc):
                        raise
                lost = []
                ready = [k for k in sorted(pending) if futures[k].status == "finished"]
                if ready:  # and one more for the results
                    for k, res in zip(ready, self.client.gather([futures[k] for k in ready])):
                        results[k] = res
                        pending.discard(k)
                for k in sorted(pending):
                    f = futures[k]
                    if f.status in ("error", "cancelled", "lost"):
                        exc = f.exception() if f.status == "error" else cf.CancelledError(f.status)
                        if not _is_loss(exc) or attempts[k] >= self.retries:
                            raise exc
                        lost.append(k)
                if lost:  # a worker (and maybe every replica of the problem) is gone: send it again if so
                    gone = any(futures[k].status != "error" for k in lost) or self._fn_future.status != "finished"
                    fut_fn = self._scattered(target, force=gone)
                    for k in lost:
                        attempts[k] += 1
                        self.stats["resubmitted"] += 1
                        futures[k] = self._submit_batch(fut_fn, batches[k], f"{gen}-{k}-{attempts[k]}")
                if deadline is not None and time.monotonic() >= deadline and pending:
                    raise TimeoutError(f"dask map: {len(pending)} of {n_batches} batches not done in {timeout} s")
        except BaseException:  # an interrupt or an error: nothing of this call keeps running
            with contextlib.suppress(Exception):
                self.client.cancel([futures[k] for k in pending])
            raise
        return [r for batch in results for r in batch]

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False):
        """Release the scattered function (the client and cluster belong to whoever opened them)."""
        if self._fn_future is not None:
            with contextlib.suppress(Exception):
                self._fn_future.release()
        self._fn = self._fn_future = None


class _Star:
    """``fn(*args)`` as a one-argument callable (``map`` over several iterables)."""

    def __init__(self, fn):
        self.fn = fn

    def __call__(self, args):
        return self.fn(*args)


@contextlib.contextmanager
def dask_executor(scheduler: str, *, processes: bool = True, check_version: bool = True,
                  connect_timeout: float = 10.0, **executor_options):
    """Open a :class:`DaskExecutor` for a ``--scheduler`` value; closes what it started.

    Parameters
    ----------
    scheduler : str
        ``local:N`` (a LocalCluster of N single-threaded workers, closed on exit) or the
        address of a running scheduler (``tcp://host:8786``; the cluster is left running).
    processes : bool
        ``local:N`` only: worker processes (default) or threads in this process (tests).
    check_version : bool
        Refuse workers that run another nurbsfit version (or none).
    connect_timeout : float
        Seconds to reach a scheduler address (10).
    **executor_options
        Passed to :class:`DaskExecutor`.

    Yields
    ------
    DaskExecutor

    Raises
    ------
    MissingDependencyError
        dask.distributed is not installed (extra ``dist``).
    InputError
        A bad value, an unreachable scheduler, workers with another nurbsfit version.
    """
    distributed = require_dask()
    kind, value = parse_scheduler(scheduler)
    import logging

    with contextlib.ExitStack() as stack:
        if kind == "local":
            from .search import _SINGLE_THREAD_ENV, _env

            with _env(_SINGLE_THREAD_ENV):  # spawned workers start with one BLAS thread
                cluster = stack.enter_context(distributed.LocalCluster(
                    n_workers=value, threads_per_worker=1, processes=processes, dashboard_address=None,
                    silence_logs=logging.ERROR))
            client = stack.enter_context(distributed.Client(cluster, set_as_default=False))
        else:
            try:
                client = stack.enter_context(distributed.Client(value, timeout=f"{float(connect_timeout)}s",
                                                                 set_as_default=False))
            except (OSError, TimeoutError, ValueError) as exc:
                raise InputError(f"cannot reach the dask scheduler at {value!r} ({type(exc).__name__}: {exc}); "
                                 "start one with `dask scheduler` and workers with `dask worker ADDRESS`, or pass "
                                 "local:N to start workers on this machine") from None
        if check_version and kind == "address":
            from .. import __version__

            try:
                versions = client.run(_worker_version)
            except Exception as exc:  # nurbsfit missing on a worker
                raise InputError(f"the workers of {value} cannot import nurbsfit ({type(exc).__name__}: {exc}); "
                                 f"install nurbsfit {__version__} on every worker", parameter="scheduler") from None
            bad = {w: v for w, v in versions.items() if v != __version__}
            if bad:
                raise InputError(f"workers of {value} run another nurbsfit version ({bad}); install nurbsfit "
                                 f"{__version__} on every worker", parameter="scheduler")
        ex = DaskExecutor(client, **executor_options)
        try:
            yield ex
        finally:
            ex.shutdown()
