"""Thread settings of the batched calls: Pinocchio's OpenMP and the numba kernels.

The batched Pinocchio calls (``rneaInParallel``, ``computeCollisionsInParallel``)
take an explicit thread count, and the numba kernels that loop over
trajectories (:mod:`planner.kernels`) run on up to as many of numba's
threads.  Both use one number, :func:`default_num_threads`: the
``PLANNER_NUM_THREADS`` environment variable when set, else the number of CPUs
this process may run on (a problem built with ``num_threads`` uses that).
Results do not depend on the thread count.  When many plans run at once in
separate processes (a sweep over seeds or scenarios), set
``PLANNER_NUM_THREADS=1`` in each: processes scale better than threads over
batches this small (scripts/compare_optimizers.py does so).
"""

from __future__ import annotations

import os

__all__ = ["default_num_threads", "kernel_threads"]


def default_num_threads() -> int:
    """Threads for batched Pinocchio calls (``PLANNER_NUM_THREADS`` or CPU count)."""
    env = os.environ.get("PLANNER_NUM_THREADS")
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


def kernel_threads(num_threads: int) -> int:
    """Threads for the numba kernels: ``num_threads``, at most numba's pool size.

    Sets it for the calling thread (``numba.set_num_threads``) and returns it.
    """
    import numba

    pool = int(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]
    n = max(1, min(int(num_threads), pool))
    if numba.get_num_threads() != n:
        numba.set_num_threads(n)
    return n
