"""Thread settings for Pinocchio's OpenMP batch calls.

The batched calls (``rneaInParallel``, ``computeCollisionsInParallel``) take an
explicit thread count.  The planner uses :func:`default_num_threads`: the
``PLANNER_NUM_THREADS`` environment variable when set, else the number of
CPUs this process may run on.  Results do not depend on the thread count.
"""

from __future__ import annotations

import os

__all__ = ["default_num_threads"]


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
