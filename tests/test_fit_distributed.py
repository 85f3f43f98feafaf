"""The genetic search on dask.distributed (nurbsfit.fit.distributed): same results as the local run,
the problem sent once per run, lost workers survived.  Needs the extra ``dist``."""

from __future__ import annotations

import os
import sys
import time

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

import cloudpickle  # noqa: E402  (a dependency of distributed)

from nurbsfit.errors import InputError  # noqa: E402
from nurbsfit.fit.distributed import dask_executor, parse_scheduler, resolve_scheduler  # noqa: E402
from nurbsfit.fit.search import erasmus  # noqa: E402

# the worker processes unpickle this module's fitness classes by value (tests/ is not importable there)
cloudpickle.register_pickle_by_value(sys.modules[__name__])


class Synthetic:
    """Cheap deterministic fitness; with ``marker_dir``, the first ``deaths`` calls that find fewer
    markers there make one each and kill their worker process (os._exit): a worker lost mid-batch."""

    def __init__(self, marker_dir=None, deaths=0):
        self.marker_dir, self.deaths = marker_dir, deaths

    def __call__(self, g):
        if self.marker_dir is not None:
            n = len(os.listdir(self.marker_dir))
            if n < self.deaths:
                try:
                    os.close(os.open(os.path.join(self.marker_dir, f"m{n}"), os.O_CREAT | os.O_EXCL))
                    os._exit(1)
                except FileExistsError:
                    pass
        p, r = sum(g.degrees), sum(g.n_knots)
        phi = (p - 5) ** 2 + (r - 4) ** 2 + sum(float(np.sum((b - 0.3) ** 2)) for b in g.betas)
        return float(phi), r <= 8, {"violation": float(max(r - 8, 0))}


KW = dict(degree_range=(1, 4), knot_range=(1, 5), population=24, generations=6, seed=11)


@pytest.fixture(scope="module")
def ex():
    with dask_executor("local:2", timeout=120) as e:  # two worker processes, as `--scheduler local:2`
        yield e


def test_parse_and_resolve_scheduler(monkeypatch):
    assert parse_scheduler("local:3") == ("local", 3)
    assert parse_scheduler("local") == ("local", 2)
    assert parse_scheduler(" tcp://10.0.0.5:8786 ") == ("address", "tcp://10.0.0.5:8786")
    for bad in ("local:0", "local:x", ""):
        with pytest.raises(InputError, match="scheduler"):
            parse_scheduler(bad)
    monkeypatch.setenv("NURBSFIT_SCHEDULER", "local:4")
    assert resolve_scheduler(None) == "local:4" and resolve_scheduler("tcp://h:1") == "tcp://h:1"
    monkeypatch.setenv("NURBSFIT_SCHEDULER", " ")
    assert resolve_scheduler(None) is None


def test_search_same_as_serial_and_fitness_sent_once(ex):
    a = erasmus(Synthetic(), jobs=1, **KW)
    s0 = dict(ex.stats)
    b = erasmus(Synthetic(), executor=ex, **KW)
    assert b.best.key() == a.best.key() and b.history == a.history and b.evaluations == a.evaluations
    maps = ex.stats["maps"] - s0["maps"]
    assert maps == KW["generations"] + 1
    assert ex.stats["scatters"] - s0["scatters"] == 1  # the fitness travelled once for the whole run
    # batches per generation: at most 2 per worker, never one per individual
    assert maps <= ex.stats["tasks"] - s0["tasks"] <= 4 * maps
    assert ex.stats["resubmitted"] == s0["resubmitted"]


def test_hybrid_fit_same_fitresult_numbers(ex):
    from nurbsfit.fit.hybrid import hybrid_fit
    from nurbsfit.fit.lsq import LeastSquaresProblem

    rng = np.random.default_rng(0)
    uv = rng.random((500, 2))
    z = np.exp(-((uv[:, 0] - 0.25) / 0.08) ** 2) * np.cos(2 * uv[:, 1])
    prob = LeastSquaresProblem(np.c_[uv[:, 0] * 3, uv[:, 1] * 2, z], uv)
    kw = dict(degree_range=(2, 3), knot_range=(1, 4), population=16, generations=3, seed=4, quiet=True,
              dop_max_iter=10, screen_points=200, correction=False)  # screening: two fitness levels scattered
    a = hybrid_fit(prob, jobs=1, **kw)
    s0 = dict(ex.stats)
    b = hybrid_fit(prob, executor=ex, **kw)
    assert ex.stats["scatters"] - s0["scatters"] == 1
    assert a.metrics == b.metrics or {k: v for k, v in a.metrics.items() if k != "seconds"} == \
        {k: v for k, v in b.metrics.items() if k != "seconds"}
    assert [s.f_tilde for s in a.stages] == [s.f_tilde for s in b.stages]
    assert a.history["mep"]["best_phi"] == b.history["mep"]["best_phi"]
    np.testing.assert_array_equal(a.surface.control_points, b.surface.control_points)
    np.testing.assert_array_equal(a.surface.knots[0], b.surface.knots[0])


def test_worker_killed_mid_batch_loses_nothing(ex, tmp_path):
    """A worker process dies inside a batch: the batch is recomputed, the run is the serial one."""
    a = erasmus(Synthetic(), jobs=1, **KW)
    b = erasmus(Synthetic(str(tmp_path), deaths=1), executor=ex, **KW)
    assert os.listdir(tmp_path) == ["m0"]  # a worker did die
    assert b.best.key() == a.best.key() and b.history == a.history


def test_every_worker_lost_problem_scattered_again(ex):
    """Both workers killed between generations: every replica of the problem is gone; it is sent again."""
    import signal

    ex.client.wait_for_workers(2, timeout=60)  # the worker killed by the test before is back
    pids = list(ex.client.run(os.getpid).values())
    assert len(pids) == 2

    def kill_all(gen, stats):
        if gen == 1:
            for pid in pids:
                os.kill(pid, signal.SIGKILL)
            time.sleep(0.5)  # let the scheduler notice before the next generation is submitted

    a = erasmus(Synthetic(), jobs=1, **KW)
    s0 = dict(ex.stats)
    b = erasmus(Synthetic(), executor=ex, callback=kill_all, **KW)
    assert b.history == a.history and b.best.key() == a.best.key()
    assert ex.stats["scatters"] - s0["scatters"] == 2
    ex.client.wait_for_workers(2, timeout=60)  # the nannies restart the workers


def test_a_fitness_error_is_raised_not_retried(ex):
    class Broken:
        def __call__(self, g):
            raise ValueError("bad genotype")

    s0 = dict(ex.stats)
    with pytest.raises(ValueError, match="bad genotype"):
        erasmus(Broken(), executor=ex, **{**KW, "generations": 1})
    assert ex.stats["resubmitted"] == s0["resubmitted"]


def test_unreachable_scheduler_is_a_clear_error():
    with pytest.raises(InputError, match="cannot reach the dask scheduler"):
        with dask_executor("tcp://127.0.0.1:9", connect_timeout=1):
            pass


def test_a_running_cluster_by_address_same_run():
    """--scheduler ADDRESS: connect to a cluster someone else started (here an in-process one), check the
    workers' nurbsfit version, leave the cluster running."""
    with distributed.LocalCluster(n_workers=2, processes=False, threads_per_worker=1, dashboard_address=None) as cl:
        with dask_executor(cl.scheduler_address) as e:
            assert e.n_workers() == 2
            b = erasmus(Synthetic(), executor=e, **KW)
        assert len(cl.scheduler_info["workers"]) == 2  # not closed by us
    assert b.history == erasmus(Synthetic(), jobs=1, **KW).history


def test_workers_without_nurbsfit_or_another_version_are_refused(monkeypatch):
    import nurbsfit.fit.distributed as d

    monkeypatch.setattr(d, "_worker_version", lambda: "0.0.0-other")
    with distributed.LocalCluster(n_workers=1, processes=False, dashboard_address=None) as cl:
        with pytest.raises(InputError, match="another nurbsfit version"):
            with dask_executor(cl.scheduler_address):
                pass
