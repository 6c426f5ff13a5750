"""Thread settings: the batched Pinocchio calls and the compiled kernels.

The batched calls (``rneaInParallel``, ``computeCollisionsInParallel``) take
an explicit thread count: :func:`default_num_threads`, the
``PLANNER_NUM_THREADS`` environment variable when set, else the number of CPUs
this process may run on (a problem built with ``num_threads`` uses that).
The search's main compiled kernels (:mod:`planner.planar.kernels`,
:mod:`planner.model.distance`) release the GIL and take their rows as
``range(start, stop, step)``; :func:`run_parts` deals a batch to as many
Python threads (:func:`parallel_kernels`).  Results do not depend on the
thread count, and one compiled variant serves every count.  When many plans
run at once in separate processes (a sweep over seeds or scenarios), set
``PLANNER_NUM_THREADS=1`` in each: processes scale better than threads over
batches this small (scripts/compare_optimizers.py does so).

Fork: GNU OpenMP's thread pool (Pinocchio's batched calls) does not survive
``fork()``, nor does a Python thread pool.  So in a forked child (the default
``multiprocessing`` start method on Linux) the default is one thread,
problems built before the fork run their batched calls on one thread
(:func:`threads_here`), and the kernels run on the calling thread.

OpenMP's wait policy: after each batched call, GNU OpenMP's idle worker
threads spin for about 3 ms (its default ``GOMP_SPINCOUNT``, 300,000)
waiting for the next parallel region, on the cores where the kernels'
threads run next.  Importing this module, the first thing ``import planner``
does, stops that unless ``OMP_WAIT_POLICY`` or ``GOMP_SPINCOUNT`` is set
(the user's choice, kept): :func:`quiet_openmp`.

* GNU OpenMP not loaded yet (``planner`` imported before ``pinocchio``, as
  the ``planner`` command does): it sets ``OMP_WAIT_POLICY=PASSIVE``, which
  GNU OpenMP reads when it loads with Pinocchio: idle workers sleep at once.
* Already loaded (``pinocchio`` first, the order isort gives): too late for
  the variable, so :func:`run_parts` ends the calling thread's idle OpenMP
  workers (``omp_pause_resource_all``, OpenMP 5.0) before it deals a kernel
  to more than one thread; the next batched call starts them again.

Measured on the UR5 shelf scenario (2-core VM, seed 0, medians of runs
interleaved with the paper's scenario; the search's 400 ``rneaInParallel``
calls between the kernels' two-thread passes): ``planner.plan`` 1.58 s with
PASSIVE against 2.15 s with the default spin, the paper's scenario 0.35 s in
both (its kernels' batches are mostly too small for a second thread).
Ending the workers after every batched call instead gave the UR5 1.62-1.66
s but the paper's run about 10 % more time (its workers started again 400
times); before a two-thread kernel only, the paper's run is untouched.
"""

from __future__ import annotations

import ctypes
import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

__all__ = [
    "OPENMP_MODE",
    "default_num_threads",
    "gnu_openmp_loaded",
    "parallel_kernels",
    "quiet_openmp",
    "run_parts",
    "threads_here",
]

#: The process that imported the planner; a different pid means a forked child.
_PARENT = os.getpid()


#: Environment variables that choose GNU OpenMP's wait policy.
OPENMP_WAIT_VARIABLES = ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")


def _gnu_openmp_path() -> str | None:
    """The file of the GNU OpenMP loaded in this process (Linux: its memory map), or None.

    Its own file, whatever its name (a wheel's vendored ``libgomp-<hash>.so.1`` too).
    """
    try:
        with open("/proc/self/maps") as f:
            for line in f:  # address, perms, offset, device, inode, [path]
                fields = line.split(maxsplit=5)
                path = fields[5].strip() if len(fields) == 6 else ""
                if "libgomp" in os.path.basename(path):
                    return path
    except OSError:  # pragma: no cover - not Linux
        pass
    return None


def gnu_openmp_loaded() -> bool:
    """Whether GNU OpenMP is loaded in this process (Linux: its memory map; else False)."""
    return _gnu_openmp_path() is not None


def quiet_openmp() -> str:
    """Keep GNU OpenMP's idle workers from spinning against the kernels (module docstring).

    Returns:
        What it found and did: ``"user"`` (a wait policy is set: left
        alone), ``"passive"`` (set ``OMP_WAIT_POLICY=PASSIVE`` for GNU OpenMP
        to read when it loads), ``"pause"`` (GNU OpenMP already loaded: idle
        workers ended before each multi-thread kernel pass) or ``"loaded"``
        (already loaded, without ``omp_pause_resource_all``: nothing done).
    """
    global _PAUSE
    _PAUSE = None
    if any(v in os.environ for v in OPENMP_WAIT_VARIABLES):
        return "user"
    path = _gnu_openmp_path()
    if path is None:
        os.environ["OMP_WAIT_POLICY"] = "PASSIVE"
        return "passive"
    try:
        pause = ctypes.CDLL(path).omp_pause_resource_all  # the loaded one: the same handle
    except (OSError, AttributeError):  # pragma: no cover - GNU OpenMP before OpenMP 5.0
        return "loaded"
    pause.argtypes, pause.restype = [ctypes.c_int], ctypes.c_int
    _PAUSE = pause
    return "pause"


#: ``omp_pause_resource_all`` where :func:`quiet_openmp` chose the pause, else None.
_PAUSE: Any = None
#: OpenMP 5.0's ``omp_pause_soft``.
_PAUSE_SOFT = 1


OPENMP_MODE = quiet_openmp()
"""What :func:`quiet_openmp` did when the planner was imported."""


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


def parallel_kernels(num_threads: int) -> int:
    """Threads :func:`run_parts` deals a kernel's rows to: ``num_threads``, 1 in a forked child."""
    return max(1, int(num_threads)) if os.getpid() == _PARENT else 1


#: (pid, workers) -> the thread pool of :func:`run_parts` in that process.
_POOLS: dict[tuple[int, int], ThreadPoolExecutor] = {}
_POOLS_LOCK = threading.Lock()


def _pool(workers: int) -> ThreadPoolExecutor:
    key = (os.getpid(), workers)
    with _POOLS_LOCK:
        pool = _POOLS.get(key)
        if pool is None:
            pool = _POOLS[key] = ThreadPoolExecutor(workers, thread_name_prefix="planner-kernel")
        return pool


#: Fewest rows a part of :func:`run_parts` gets: a thread's hand-off and the
#: kernel's second dispatch cost more than a smaller part's work (the default
#: run's batches, 8 to 50 trajectories, ran slower on two threads than on one).
ROWS_PER_PART = 32


def run_parts(
    kernel: Callable[..., None],
    args: tuple[Any, ...],
    rows: int,
    threads: int,
    min_rows: int = ROWS_PER_PART,
) -> None:
    """Run ``kernel(*args, start, stop, step)`` over ``rows`` rows on up to ``threads`` threads.

    Part p computes rows ``p, p + parts, ...`` (``kernel(*args, p, rows,
    parts)``), so every part gets rows from the whole batch; the calling
    thread runs part 0 and a pool of ``parts - 1`` threads the others.  The
    kernel must release the GIL and write only its own rows, so the result
    is the one of ``kernel(*args, 0, rows, 1)``.  An exception in a part is
    raised here, after every part has finished.

    Args:
        kernel: A compiled kernel taking ``start, stop, step`` last.
        args: Its other arguments.
        rows: Rows in the batch.
        threads: Threads to use (:func:`parallel_kernels`); at most one per
            ``min_rows`` rows.
        min_rows: Fewest rows per part (:data:`ROWS_PER_PART`).
    """
    parts = max(1, min(int(threads), int(rows) // max(1, int(min_rows))))
    if parts == 1:
        kernel(*args, 0, rows, 1)
        return
    if _PAUSE is not None and os.getpid() == _PARENT:  # idle OpenMP workers spin: end them
        _PAUSE(_PAUSE_SOFT)
    futures = [_pool(parts - 1).submit(kernel, *args, p, rows, parts) for p in range(1, parts)]
    try:
        kernel(*args, 0, rows, parts)
    finally:
        for f in futures:
            f.exception()  # wait for every part before raising
    for f in futures:
        f.result()
