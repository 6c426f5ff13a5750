"""Thread settings of the batched Pinocchio calls.

The batched calls (``rneaInParallel``, ``computeCollisionsInParallel``) take
an explicit thread count: :func:`default_num_threads`, the
``PLANNER_NUM_THREADS`` environment variable when set, else the number of CPUs
this process may run on (a problem built with ``num_threads`` uses that).
The compiled kernels (:mod:`planner.kernels`) run on the calling thread.
Results do not depend on the thread count.  When many plans run at once in
separate processes (a sweep over seeds or scenarios), set
``PLANNER_NUM_THREADS=1`` in each: processes scale better than threads over
batches this small (scripts/compare_optimizers.py does so).

Fork: GNU OpenMP's thread pool does not survive ``fork()``; a parallel region
in a child forked after the parent ran one hangs.  So in a forked child (the
default ``multiprocessing`` start method on Linux) the default is one thread,
and problems built before the fork run their batched calls on one thread
(:func:`threads_here`).
"""

from __future__ import annotations

import os

__all__ = ["default_num_threads", "threads_here"]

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
