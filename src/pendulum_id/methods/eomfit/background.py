"""Calls made away from the stream: the provisional identifications of a live session run in
one worker process, so that a fit of a second or two neither holds the interpreter lock
the stream's reader and filter need nor falls behind by sharing a core with them.

One worker process serves every method in the process (their calls queue, in order, instead
of competing for the cores). Where no process can be started (no ``fork``/``spawn``
support, a sandbox without semaphores) or the worker died, the calls run in a thread.
"""

from __future__ import annotations

import atexit
import concurrent.futures as cf
import multiprocessing
import os
import signal
import sys
import threading
import time
import types
from collections.abc import Callable
from contextlib import contextmanager
from typing import Any

__all__ = ["Job", "submit", "run_here"]


class Job:
    """A call made in the worker (:func:`submit`) or at once (:func:`run_here`): whether it
    is done, its value or its exception."""

    def __init__(self, future: cf.Future) -> None:
        self._future = future

    def done(self) -> bool:
        """Whether the call has ended (with a value, an exception, or cancelled)."""
        return self._future.done()

    def wait(self) -> None:
        """Wait for the call to end (at once if it was cancelled before it started)."""
        cf.wait([self._future])

    def cancel(self) -> None:
        """Do not make the call if it has not started (it then ends as cancelled)."""
        self._future.cancel()

    @property
    def error(self) -> BaseException | None:
        """The exception the call raised (a cancelled call: :class:`RuntimeError`), None
        if it returned; only once :meth:`done`."""
        if self._future.cancelled():
            return RuntimeError("cancelled")
        return self._future.exception()

    @property
    def value(self) -> Any:
        """The call's value; only once :meth:`done` without :attr:`error`."""
        return self._future.result()


def run_here(fn: Callable[..., Any], *args: Any) -> Job:
    """Make the call ``fn(*args)`` now, in this thread."""
    future: cf.Future = cf.Future()
    try:
        future.set_result(fn(*args))
    except Exception as exc:        # noqa: BLE001 - the caller reads it from the job
        future.set_exception(exc)
    return Job(future)


_lock = threading.Lock()
_pool: cf.Executor | None = None


#: How often (s) the worker looks whether the process that started it is still there.
PARENT_POLL_S = 1.0


def _worker_start(parent: int) -> None:
    """The worker's initializer. Ctrl-C in the terminal reaches the whole process group: the
    session that owns the worker decides what an interruption ends, so the worker ignores
    it. A parent that ends without shutting the worker down (killed, or ended by a signal
    it does not handle) leaves it waiting on a queue nobody writes to: it ends itself."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(0)
    threading.Thread(target=watch, daemon=True, name="pendulum-id parent watch").start()


@contextmanager
def _main_not_imported():
    """While the worker starts: a ``__main__`` without a file. A worker started by "spawn"
    imports the parent's main script first, and a script without an ``if __name__ ==
    "__main__"`` guard would run again there (open the serial port, start a session); the
    worker needs only this package's functions."""
    main = sys.modules.get("__main__")
    sys.modules["__main__"] = types.ModuleType("__main__")
    try:
        yield
    finally:
        if main is not None:
            sys.modules["__main__"] = main


def _thread_pool() -> cf.Executor:
    return cf.ThreadPoolExecutor(max_workers=1, thread_name_prefix="pendulum-id background")


@atexit.register
def _shutdown() -> None:
    # the worker ends with the interpreter: the calls not started are dropped (their
    # results would go nowhere), the one under way is waited for
    global _pool
    with _lock:
        pool, _pool = _pool, None
    if pool is not None:
        pool.shutdown(wait=True, cancel_futures=True)


def submit(fn: Callable[..., Any], *args: Any) -> Job:
    """Queue the call ``fn(*args)`` (a module-level function and arguments that pickle) in
    the worker process; its :class:`Job`. The worker starts with the first call."""
    global _pool
    with _lock:
        for attempt in range(2):
            if _pool is None:
                try:
                    _pool = cf.ProcessPoolExecutor(
                        max_workers=1, mp_context=multiprocessing.get_context("spawn"),
                        initializer=_worker_start, initargs=(os.getpid(),))
                except (OSError, ImportError, NotImplementedError):
                    _pool = _thread_pool()     # no process here: a thread
            try:
                with _main_not_imported():
                    return Job(_pool.submit(fn, *args))
            except (cf.BrokenExecutor, RuntimeError, OSError):
                # the worker died (killed, out of memory) or could not start: a thread
                # from now on (one more failure there is the caller's error)
                _pool = _thread_pool()
        raise RuntimeError("no worker for the background call")
