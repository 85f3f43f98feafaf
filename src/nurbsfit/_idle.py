"""Work for the parent process while its worker pool computes (issue 11 item 5).

During the genetic search (:func:`nurbsfit.fit.search.erasmus` with ``jobs > 1``) the parent
process only waits for its workers' results; on the ear it waits ~10 s.  A pipeline that will
need a slow import afterwards (``matplotlib.pyplot``, ~1 s, for the pictures) registers it with
:func:`when_idle`; the search starts the registered tasks in a background thread as soon as its
pool's workers are forked (:func:`start`), so that the import overlaps the search instead of
following it.  Nothing registered, or no pool (``jobs=1``): nothing happens, the import is done
where it is needed, as before.  The tasks must not change any result (imports only).

Fork safety: a child forked while the background thread holds an import lock could wait for
it for ever, so every ``os.fork`` of this process first waits for the thread to finish
(``os.register_at_fork(before=...)``); the search's own workers are forked before the thread
starts, so it is never waited for there.
"""

from __future__ import annotations

import os
import threading

_pending: list = []
_threads: list = []
_lock = threading.Lock()


def when_idle(task) -> None:
    """Run ``task()`` (no arguments, result ignored, errors swallowed) when a worker pool is busy."""
    with _lock:
        _pending.append(task)


def clear() -> None:
    """Forget the tasks not started yet (a started one goes on; an interrupted run does not wait for it)."""
    with _lock:
        _pending.clear()


def _run(tasks):
    for task in tasks:
        try:
            task()
        except BaseException:  # noqa: BLE001 - best effort: the task is done again where needed
            pass


def start() -> None:
    """Start the pending tasks in one daemon thread (called once the pool's workers exist)."""
    with _lock:
        tasks = list(_pending)
        _pending.clear()
    if tasks:
        t = threading.Thread(target=_run, args=(tasks,), name="nurbsfit-idle", daemon=True)
        _threads.append(t)
        t.start()


def join() -> None:
    """Wait for the started tasks (before a fork; safe to call from any thread)."""
    me = threading.current_thread()
    for t in list(_threads):
        if t is not me:
            t.join()
    _threads[:] = [t for t in _threads if t.is_alive()]


if hasattr(os, "register_at_fork"):
    os.register_at_fork(before=join)
