"""Thread settings: the batched Pinocchio calls and the compiled kernels.

The batched calls (``rneaInParallel``, ``computeCollisionsInParallel``) take
an explicit thread count: :func:`default_num_threads`, the
``PLANNER_NUM_THREADS`` environment variable when set, else the number of CPUs
this process may run on (a problem built with ``num_threads`` uses that).
The search's two main compiled kernels (:mod:`planner.planar.kernels`) use as many of
numba's threads (:func:`parallel_kernels`), one batch at a time
(:data:`KERNEL_LOCK`: numba's fallback threading layer, workqueue, must not
run two at once).  Results do not depend on the thread count.  When many plans run at once in
separate processes (a sweep over seeds or scenarios), set
``PLANNER_NUM_THREADS=1`` in each: processes scale better than threads over
batches this small (scripts/compare_optimizers.py does so).

Fork: GNU OpenMP's thread pool does not survive ``fork()``; a parallel region
in a child forked after the parent ran one hangs, and numba's OpenMP layer
kills such a child.  So in a forked child (the default ``multiprocessing``
start method on Linux) the default is one thread, problems built before the
fork run their batched calls on one thread (:func:`threads_here`), and the
kernels run serially.
"""

from __future__ import annotations

import os
import threading

__all__ = ["KERNEL_LOCK", "default_num_threads", "parallel_kernels", "threads_here"]

#: Held while a parallel kernel runs.
KERNEL_LOCK = threading.Lock()

#: The process that imported the planner; a different pid means a forked child.
_PARENT = os.getpid()


def threads_here(num_threads: int, owner: int) -> int:
    """Threads a batched call may use: ``num_threads`` in process ``owner``, else 1.

    Args:
        num_threads: The threads its pool was built for.
        owner: Pid of the process that built the pool.
    """
    return num_threads if os.getpid() == owner else 1


def default_num_threads() -> int:
    """Threads for batched Pinocchio calls (``PLANNER_NUM_THREADS`` or CPU count; 1 after fork)."""
    env = os.environ.get("PLANNER_NUM_THREADS")
    if not env and os.getpid() != _PARENT:
        return 1  # a forked child: see the module docstring
    if env:
        try:
            n = int(env)
        except ValueError:
            n = 0
        if n < 1:
            raise ValueError(f"PLANNER_NUM_THREADS must be a positive integer, got {env!r}")
        return n
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


#: Per calling thread: (threads asked, numba threads set) of the last :func:`parallel_kernels`.
_NUMBA_THREADS = threading.local()


def parallel_kernels(num_threads: int) -> int:
    """Threads for the parallel kernel variants; 1 means: run the serial ones.

    1 for one thread and in a forked child (see the module docstring); else
    ``num_threads`` (at most numba's pool), set for the calling thread (numba's
    thread count is per thread; it is set again only when the count asked
    for changes, since reading it back costs microseconds per call, and
    results do not depend on it).
    """
    if num_threads <= 1 or os.getpid() != _PARENT:
        return 1
    last = getattr(_NUMBA_THREADS, "last", None)
    if last is not None and last[0] == num_threads:
        return int(last[1])
    import numba

    pool = int(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]
    n = max(1, min(int(num_threads), pool))
    if n > 1 and numba.get_num_threads() != n:
        numba.set_num_threads(n)
    _NUMBA_THREADS.last = (num_threads, n)
    return n
