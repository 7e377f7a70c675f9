"""Worker processes that never outlive their parent, and how many of them a machine can hold.

``mtrmap terrain`` and ``mtrmap simulate`` fan their work out over a process pool. A bare
:class:`~concurrent.futures.ProcessPoolExecutor` leaves its workers running when the parent is
killed (``kill -9``, an out-of-memory kill, a closed terminal): they go on writing into the
output folder and then wait forever. :func:`worker_pool` gives a pool whose workers

- get ``SIGKILL`` from the kernel when their parent dies (Linux ``PR_SET_PDEATHSIG``), and
- poll ``os.getppid()`` from a daemon thread and exit when it changes (everywhere else, and as a
  second line on Linux), and
- are cancelled and terminated on every exit path of the parent: an exception in one job,
  ``KeyboardInterrupt``, or a consumer that stops early.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, wait

from mtrmap.errors import MtrmapError

_PR_SET_PDEATHSIG = 1  # from <linux/prctl.h>
_PARENT_POLL_S = 0.5
_TERMINATE_WAIT_S = 5.0
_RESULT_POLL_S = 0.25


def resolve_workers(workers: int, option: str = "--workers") -> int:
    """The number of processes to use: ``workers``, or every core for 0.

    Raises MtrmapError, naming ``option``, for anything but an integer >= 0.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
        raise MtrmapError(
            f"{option} must be a whole number >= 0 (0 = all cores, 1 = no worker processes); "
            f"got {workers!r}"
        )
    return workers or os.cpu_count() or 1


@contextlib.contextmanager
def worker_pool(workers: int) -> Iterator[ProcessPoolExecutor]:
    """A process pool of ``workers`` processes that die with this one.

    Use it from the thread that will consume the results: Python 3.11 forks the workers in the
    thread that first submits work (``ProcessPoolExecutor.submit``), and the kernel's
    parent-death signal fires when that *thread* ends, not the process. The pool is not given
    ``max_tasks_per_child``, which would make the pool's manager thread fork replacements.
    """
    pool = ProcessPoolExecutor(
        workers,
        mp_context=_context(),
        initializer=_init_worker,
        initargs=(os.getpid(),),
    )
    try:
        yield pool
    except BaseException:  # an exception in a job, KeyboardInterrupt, GeneratorExit
        stop_pool(pool)
        raise
    pool.shutdown(wait=True)


def interruptible_map(pool: ProcessPoolExecutor, fn, items: Iterable) -> Iterator:
    """``pool.map(fn, items)``: the results in order, waiting for each in short slices.

    ``pool.map`` waits on a lock with no timeout, and only the signal's own thread is woken by
    it: when the kernel hands a Ctrl-C to one of the pool's threads (its manager or its queue's
    feeder) rather than to the main thread, Python notes it but the main thread sleeps on until
    the job ends, and the workers run on. A slice's end lets the main thread raise the
    KeyboardInterrupt within ``_RESULT_POLL_S``. Jobs not yet started are cancelled when the
    consumer stops early or an exception leaves.
    """
    futures = [pool.submit(fn, item) for item in items]
    try:
        for future in futures:
            while not wait([future], timeout=_RESULT_POLL_S).done:
                pass
            yield future.result()
    finally:
        for future in futures:
            future.cancel()


def _context():
    """Fork on Linux (the workers' parent is then this process, which the parent-death checks
    rely on; it is also Python 3.11's default there), the platform's default elsewhere."""
    return multiprocessing.get_context("fork") if sys.platform == "linux" else None


def stop_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel the pool's queued jobs and end its workers now, without waiting for running ones.

    Python 3.11 has no public way to terminate a pool's workers (3.14 adds
    ``terminate_workers``), so this reads the pool's process table.
    """
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        with contextlib.suppress(Exception):
            process.terminate()
    deadline = time.monotonic() + _TERMINATE_WAIT_S
    for process in processes:
        with contextlib.suppress(Exception):
            process.join(max(deadline - time.monotonic(), 0.0))
            if process.is_alive():
                process.kill()
                process.join()


def _init_worker(parent_pid: int) -> None:
    """Runs first in every worker: die with the parent, leave Ctrl-C to the parent."""
    # Ctrl-C reaches the whole process group; the parent handles it and ends the workers, so
    # a worker printing its own KeyboardInterrupt traceback would only be noise.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _set_parent_death_signal(signal.SIGKILL)
    if os.getppid() != parent_pid:  # the parent died before the signal was armed
        os._exit(1)
    threading.Thread(
        target=_watch_parent, args=(parent_pid,), name="mtrmap-parent-watch", daemon=True
    ).start()


def _set_parent_death_signal(signum: int) -> bool:
    """Ask the Linux kernel to send ``signum`` to this process when its parent dies."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signum), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent_pid: int) -> None:
    """Exit the worker once it has been re-parented (its parent died)."""
    while os.getppid() == parent_pid:
        time.sleep(_PARENT_POLL_S)
    os._exit(1)
