"""Process life cycle: SIGTERM handled like Ctrl-C, pool workers that die with their parent.

* :func:`sigterm_as_interrupt` (used by the command line): SIGTERM raises
  :class:`KeyboardInterrupt` in the main thread, exactly as SIGINT does, so that both
  stop the work the same way (README, "Errors and exit codes": exit 130).
* :func:`init_pool_worker` (the initializer of every local process pool): the worker
  ignores SIGINT (its parent decides when to stop it and terminates it), takes the default
  SIGTERM action, and dies with its parent however the parent ends, SIGKILL included:
  Linux ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` through ctypes, elsewhere (or when prctl is
  unavailable) a daemon thread that polls ``os.getppid()`` twice a second.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading

__all__ = ["sigterm_as_interrupt", "init_pool_worker", "die_with_parent"]

_PR_SET_PDEATHSIG = 1


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


@contextlib.contextmanager
def sigterm_as_interrupt():
    """Within the block, SIGTERM raises :class:`KeyboardInterrupt` (main thread only; else a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def die_with_parent(parent_pid: int | None = None, *, poll: float = 0.5) -> str:
    """Make the calling process end when its parent ends; returns the mechanism used.

    Parameters
    ----------
    parent_pid : int, optional
        The expected parent (default ``os.getppid()`` now); if the parent is already gone
        (the pid changed), the process exits at once.
    poll : float
        Seconds between checks of the fallback thread.

    Returns
    -------
    "prctl" or "poll"
    """
    parent = os.getppid() if parent_pid is None else int(parent_pid)
    how = "poll"
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            if libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0:
                how = "prctl"
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)
    if how == "poll":
        def watch():
            import time

            while True:
                time.sleep(poll)
                if os.getppid() != parent:
                    os._exit(1)

        threading.Thread(target=watch, name="nurbsfit-parent-watch", daemon=True).start()
    return how


def init_pool_worker(parent_pid: int | None = None) -> None:
    """Set up a local pool worker: SIGINT ignored, SIGTERM default, dies with its parent."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    die_with_parent(parent_pid)
