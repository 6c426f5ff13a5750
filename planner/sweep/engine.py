"""Run a sweep on Dask distributed: one task one plan, every result in the database.

:func:`run_sweep` takes a :class:`~planner.sweep.spec.SweepSpec` and a
:class:`~planner.sweep.database.ResultsDB`:

* the tasks whose row is ``ok`` are skipped (a rerun resumes);
* the others go to a Dask cluster: by default a ``LocalCluster`` of worker
  processes (one per core, or ``workers``), each planning on one thread
  (``PLANNER_NUM_THREADS=1``); with ``scheduler`` an existing cluster
  (``dask scheduler`` and ``dask worker ... --nthreads 1``);
* each worker imports the planner and loads its compiled kernels once, when it
  joins (:class:`WarmPlanner`, a worker plugin), not once per task;
* a URDF file the tasks read travels to the workers once (``Client.scatter``
  with ``broadcast``), not with every task; a worker on another machine
  plans from its own copy (result.json's ``urdf_path`` then names it);
* the client writes each row as its result arrives, in its own transaction.
  A task that raises is a ``failed`` row with its error, and the sweep goes
  on.  A task whose worker died is run again by Dask on another worker (up
  to ``distributed.scheduler.allowed-failures`` times) and written once.
  Ctrl-C stops the sweep after the rows already received are written.

A task plans exactly as ``planner plan --scenario S --seed N --optimizer O``
does: :func:`run_task` calls :func:`planner.plan` and stores
:func:`planner.output.report.result_text`, the bytes ``planner plan`` writes
to result.json.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import socket
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from planner.exceptions import PlannerError
from planner.sweep.database import INDEX_COLUMNS, ResultsDB
from planner.sweep.spec import SweepSpec, SweepTask, _sha

if TYPE_CHECKING:
    from planner.task.problem import Problem

__all__ = ["SchedulerError", "SweepOutcome", "WarmPlanner", "run_sweep", "run_task"]

#: The environment every local worker plans in: one thread per plan.
WORKER_ENV = {"PLANNER_NUM_THREADS": "1"}


class SchedulerError(PlannerError, OSError):
    """The Dask scheduler given to a sweep cannot be reached.

    Attributes:
        address: The scheduler's address.
        reason: What the connection attempt said.
    """

    def __init__(self, address: str, reason: str) -> None:
        self.address = address
        self.reason = reason
        super().__init__(f"cannot reach the Dask scheduler at {address}: {reason}")


@dataclass(frozen=True)
class SweepOutcome:
    """What a sweep did.

    Attributes:
        total: Tasks in the spec.
        skipped: Tasks already ``ok`` in the database (not run again).
        ran: Tasks run and written (ok or failed).
        failed: Of those, the failed ones.
        interrupted: The sweep was stopped (Ctrl-C) before every task ran.
        seconds: Wall time from the first task submitted to the last row
            written [s] (the cluster's start and the workers' warm-up apart).
        startup_seconds: Time to start (or reach) the cluster and warm its
            workers [s].
        task_seconds: Sum of the tasks' own times on the workers [s].
        write_seconds: Time the client spent writing rows [s].
    """

    total: int
    skipped: int
    ran: int
    failed: int
    interrupted: bool
    seconds: float
    startup_seconds: float
    task_seconds: float
    write_seconds: float


def _urdf_cache(urdf_hash: str, data: bytes) -> Path:
    """A worker's own copy of a URDF the tasks read, by the hash of its bytes."""
    folder = Path(tempfile.gettempdir()) / "planner-sweep-urdf"
    folder.mkdir(exist_ok=True)
    path = folder / f"{urdf_hash}.urdf"
    if not path.is_file():
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_bytes(data)
        tmp.replace(path)
    return path


def _worker_scenario(task: SweepTask, urdf: bytes | None) -> Any:
    """The task's scenario, reading the URDF where this worker has it."""
    sc = task.planned_scenario()
    if task.urdf_hash is None or urdf is None:
        return sc
    path = sc.urdf_path()
    try:
        same = _sha(path.read_bytes()) == task.urdf_hash
    except OSError:
        same = False
    if same:  # the client's own file (a shared filesystem, a LocalCluster)
        return sc
    copy = _urdf_cache(task.urdf_hash, urdf)
    return sc.replace(robot=dataclasses.replace(sc.robot, urdf=str(copy)))


def task_row(task: SweepTask, spec_hash: str) -> dict[str, Any]:
    """The columns of a task's row that the task itself gives."""
    return {
        "task": task.key,
        "spec_hash": spec_hash,
        "variant_hash": task.variant_hash,
        "label": task.label,
        "key_values": json.dumps(dict(task.values), sort_keys=True),
        "seed": task.seed,
        "optimizer": task.optimizer,
    }


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def _outcome(problem: Problem, seed: int) -> dict[str, Any]:
    """The columns of a task's row that its check and plan fill in."""
    from planner.output.report import infeasible_dict, result_dict, result_text
    from planner.planning import plan
    from planner.task.feasibility import check

    answer = check(problem)
    if answer.infeasible:  # no search: the row holds the proof, and no indices
        return {
            "status": "ok",
            "feasible": 0,
            "verified": 0,
            "evaluations": 0,
            "search_seconds": float(answer.seconds),
            "result_json": result_text(infeasible_dict(problem, answer, seed)),
        }
    result = plan(problem, seed=seed)
    data = result_dict(result)
    out = {
        "status": "ok",
        "feasible": int(result.feasible),
        "verified": int(bool(data["verification"]["passed"])),
        "evaluations": int(result.evaluations),
        # the plan's own time: the search, its verification and any retiming
        "search_seconds": float(result.search_seconds)
        + (result.retiming.seconds if result.retiming is not None else 0.0),
        "result_json": result_text(data),
    }
    out.update({k: data["indices"][k] for k in INDEX_COLUMNS})
    return out


def run_task(task: SweepTask, spec_hash: str, urdf: bytes | None = None) -> dict[str, Any]:
    """Plan one task (on a worker) and return its database row.

    As ``planner plan``, it checks first that a plan can exist
    (:func:`planner.task.feasibility.check`): a task proven infeasible is an
    ``ok`` row, neither feasible nor verified, whose result.json holds the
    proof (and no indices), without a search.  An exception of the plan
    becomes a ``failed`` row with the error; it is not raised.
    """
    from planner import __version__

    t0 = time.perf_counter()
    row = task_row(task, spec_hash)
    try:
        from planner.task.problem import build_problem

        row.update(_outcome(build_problem(_worker_scenario(task, urdf)), task.seed))
    except Exception as exc:  # recorded, and the sweep goes on
        row.update(status="failed", error=f"{type(exc).__name__}: {exc}")
    row.update(
        task_seconds=time.perf_counter() - t0,
        host=socket.gethostname(),
        planner_version=__version__,
        finished_at=_now(),
    )
    return row


def _failed_row(task: SweepTask, spec_hash: str, exc: BaseException) -> dict[str, Any]:
    """The row of a task that did not return (its workers died, say)."""
    row = task_row(task, spec_hash)
    row.update(status="failed", error=f"{type(exc).__name__}: {exc}", finished_at=_now())
    return row


class WarmPlanner:
    """Worker plugin: import the planner and load its compiled kernels when a worker joins.

    A small plan of the paper's scenario (10 x 20 evaluations) loads (or, on a
    new machine, compiles into numba's cache) every kernel the planar
    search uses, so the first task of each worker does not pay for it.
    ``PLANNER_NUM_THREADS`` is set to 1 where the worker's environment does
    not set it.
    """

    name = "planner-warm"

    def setup(self, worker: Any = None) -> None:
        os.environ.setdefault("PLANNER_NUM_THREADS", "1")
        import planner

        sc = planner.load_scenario()
        planner.plan(sc.replace(ga=dataclasses.replace(sc.ga, population=10, generations=20)))

    def teardown(self, worker: Any = None) -> None:
        pass


def _worker_plugin() -> Any:
    """:class:`WarmPlanner` as a ``distributed`` WorkerPlugin."""
    from distributed.diagnostics.plugin import WorkerPlugin

    class _Plugin(WarmPlanner, WorkerPlugin):
        pass

    return _Plugin()


def _client(workers: int | None, scheduler: str | None) -> tuple[Any, Any]:
    """A Dask client, and the LocalCluster it owns (None with ``scheduler``)."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            return Client(scheduler), None
        except (OSError, TimeoutError) as exc:  # refused, unknown host, no answer
            raise SchedulerError(scheduler, str(exc) or type(exc).__name__) from exc
    cluster = LocalCluster(
        n_workers=workers or os.cpu_count() or 1,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",  # a free port: no clash with another cluster
        env=WORKER_ENV,
        silence_logs=logging.ERROR,
    )
    return Client(cluster), cluster


def run_sweep(
    spec: SweepSpec,
    db: ResultsDB,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[int, int, int], None] | None = None,
) -> SweepOutcome:
    """Run the spec's tasks not yet ``ok`` in ``db`` on a Dask cluster (module docstring).

    Args:
        spec: The validated spec.
        db: The results database.
        workers: Worker processes of the local cluster (default: one per core).
        scheduler: Address of an existing cluster's scheduler
            (``tcp://host:8786``); no local cluster then.
        progress: Called after each row with (rows written, failed, tasks to run).

    Returns:
        What ran.  A KeyboardInterrupt (Ctrl-C) is not raised: the outcome
        says ``interrupted``, after the rows received so far are written.
    """
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    tasks: dict[str, SweepTask] = {}
    for t in spec.tasks:
        tasks.setdefault(t.key, t)
    done = db.done(tasks)
    todo = [t for k, t in tasks.items() if k not in done]
    ran = failed = 0
    task_seconds = write_seconds = seconds = startup = 0.0
    interrupted = False
    if todo:
        t_start = time.perf_counter()
        client, cluster = None, None
        try:
            client, cluster = _client(workers, scheduler)
            client.register_plugin(_worker_plugin())
            blobs = {h: spec.urdfs[h] for h in {t.urdf_hash for t in todo} if h}
            shipped = client.scatter(blobs, broadcast=True) if blobs else {}
            startup = time.perf_counter() - t_start
            t0 = time.perf_counter()
            futures = {
                client.submit(
                    run_task,
                    t,
                    spec.spec_hash,
                    shipped.get(t.urdf_hash) if t.urdf_hash else None,
                    key=f"planner-plan-{t.key}",
                    pure=False,
                ): t
                for t in todo
            }
            from distributed import as_completed

            for future in as_completed(futures):
                task = futures[future]
                try:
                    row = future.result()
                except Exception as exc:  # the task's workers died, say
                    row = _failed_row(task, spec.spec_hash, exc)
                w0 = time.perf_counter()
                db.write(row)
                write_seconds += time.perf_counter() - w0
                ran += 1
                failed += row["status"] != "ok"
                task_seconds += float(row.get("task_seconds") or 0.0)
                if progress is not None:
                    progress(ran, failed, len(todo))
            seconds = time.perf_counter() - t0
        except KeyboardInterrupt:
            interrupted = True
        finally:
            if client is not None:
                client.close()
            if cluster is not None:
                cluster.close()
    return SweepOutcome(
        total=len(tasks),
        skipped=len(done),
        ran=ran,
        failed=failed,
        interrupted=interrupted,
        seconds=seconds,
        startup_seconds=startup,
        task_seconds=task_seconds,
        write_seconds=write_seconds,
    )
