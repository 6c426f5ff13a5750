#!/usr/bin/env python3
"""Measure sweeps: scaling over workers, scheduling and storage overhead, kill and resume.

On a sweep of the paper's scenario (``--tasks`` seeds, 40 by default, the
default optimizer at the paper's budget), run side by side in one process:

1. **1 worker**: a local cluster of one worker process; the overhead is the
   wall time from the first task submitted to the last row written, less the
   tasks' own times on the worker (summed), relative to those times.  With one
   worker the tasks run one after another, so the difference is what the
   scheduling and the database cost.
2. **2 workers**: the same sweep into a new database; its wall time against
   the 1-worker run's (target: at most 0.6).
3. **kill and resume**: ``planner sweep --workers 2`` in a subprocess; once
   half the rows are in its database, SIGKILL to one of its worker
   processes, then SIGINT to the client (Ctrl-C); then the same command
   again, to the end.  The final database must have exactly ``--tasks`` rows,
   each with the same indices and result.json as the uninterrupted 2-worker
   run's.

Cluster start and worker warm-up are timed apart (``startup_seconds``).

Usage:
    python scripts/bench_sweep.py [--tasks 40] [--json docs/bench_sweep.json]
    python scripts/bench_sweep.py --quick      # 6 small tasks, for the tests
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

#: Targets of the issue.
SCALING_TARGET = 0.6
OVERHEAD_TARGET = 0.05
#: Columns that must agree between the resumed and the uninterrupted run.
SAME = ("status", "verified", "feasible", "t_total", "f_theta", "f_traj", "f_torque", "penalty")


def spec_text(tasks: int, quick: bool) -> str:
    grid = '\n[grid]\n"ga.population" = [10]\n"ga.generations" = [4]\n' if quick else ""
    return (
        'scenarios = ["builtin:paper.toml"]\n'
        f"seeds = {{start = 0, count = {tasks}}}\n"
        'optimizers = ["default"]\n' + grid
    )


def timed_sweep(spec_path: Path, db_path: Path, workers: int) -> dict[str, Any]:
    """One sweep in this process; its outcome's times [s]."""
    from planner.sweep import ResultsDB, load_spec, run_sweep

    spec = load_spec(spec_path)
    with ResultsDB(db_path) as db:
        t0 = time.perf_counter()
        out = run_sweep(spec, db, workers=workers)
        wall = time.perf_counter() - t0
    assert out.ran == len(spec.tasks) and out.failed == 0, out
    return {
        "workers": workers,
        "seconds": out.seconds,
        "startup_seconds": out.startup_seconds,
        "wall_seconds": wall,
        "task_seconds": out.task_seconds,
        "write_seconds": out.write_seconds,
        "overhead": (out.seconds * workers - out.task_seconds) / out.task_seconds,
    }


def _rows(db_path: Path) -> dict[str, dict[str, Any]]:
    from planner.sweep import ResultsDB

    with ResultsDB(db_path) as db:
        return {r["task"]: r for r in db.rows()}


def _count(db_path: Path) -> int:
    import sqlite3

    if not db_path.exists():
        return 0
    con = sqlite3.connect(db_path, timeout=30)
    try:
        return int(con.execute("SELECT COUNT(*) FROM runs").fetchone()[0])
    except sqlite3.OperationalError:  # the table is not made yet
        return 0
    finally:
        con.close()


def kill_and_resume(spec_path: Path, db_path: Path, tasks: int) -> dict[str, Any]:
    """Kill a worker and interrupt the client half-way, then resume (module docstring)."""
    import psutil

    cmd = [sys.executable, "-m", "planner", "sweep", str(spec_path), "--db", str(db_path)]
    cmd += ["--workers", "2", "-q"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    while _count(db_path) < tasks // 2:
        if proc.poll() is not None:
            raise RuntimeError(f"the sweep ended before half-way: {proc.communicate()}")
        time.sleep(0.05)
    at_kill = _count(db_path)
    workers = [
        p
        for p in psutil.Process(proc.pid).children(recursive=True)
        if "spawn_main" in " ".join(p.cmdline())  # not multiprocessing's resource tracker
    ]
    if not workers:
        raise RuntimeError("found no worker process of the sweep to kill")
    workers[0].send_signal(signal.SIGKILL)
    time.sleep(0.5)  # the scheduler notices the loss and reschedules
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=600)
    interrupted_code = proc.returncode
    after_interrupt = _count(db_path)
    rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    return {
        "rows_at_kill": at_kill,
        "rows_after_interrupt": after_interrupt,
        "interrupt_exit_code": interrupted_code,
        "interrupt_stderr": err.strip().splitlines()[-1:] if err.strip() else [],
        "rerun_exit_code": rerun.returncode,
        "rerun_stdout": rerun.stdout.strip(),
        "final_rows": _count(db_path),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", type=int, default=40, help="seeds of the paper's scenario")
    parser.add_argument("--json", type=Path, default=None, help="write the numbers here")
    parser.add_argument("--quick", action="store_true", help="a small budget, 6 tasks")
    args = parser.parse_args(argv)
    tasks = 6 if args.quick else args.tasks
    if tasks < 2:
        parser.error("--tasks must be >= 2")
    from planner.planar import kernels

    if not kernels.cached():
        kernels.compile_kernels()
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        folder = Path(tmp)
        spec = folder / "spec.toml"
        spec.write_text(spec_text(tasks, args.quick))
        one = timed_sweep(spec, folder / "one.db", 1)
        two = timed_sweep(spec, folder / "two.db", 2)
        kill = kill_and_resume(spec, folder / "killed.db", tasks)
        reference, resumed = _rows(folder / "two.db"), _rows(folder / "killed.db")
    same = set(reference) == set(resumed) and all(
        all(reference[k][c] == resumed[k][c] for c in SAME)
        and reference[k]["result_json"] == resumed[k]["result_json"]
        for k in reference
    )
    ratio = two["seconds"] / one["seconds"]
    result = {
        "tasks": tasks,
        "quick": args.quick,
        "machine": f"{os.cpu_count()} cores, {platform.processor() or platform.machine()}",
        "one_worker": one,
        "two_workers": two,
        "two_over_one": ratio,
        "kill_and_resume": kill,
        "resumed_equals_uninterrupted": same,
        "targets": {
            f"2 workers <= {SCALING_TARGET} x 1 worker": ratio <= SCALING_TARGET,
            f"overhead < {OVERHEAD_TARGET:.0%} of the plan time": one["overhead"]
            < OVERHEAD_TARGET,
            f"killed and resumed: exactly {tasks} rows, equal to an uninterrupted run": (
                kill["final_rows"] == tasks and same and kill["rerun_exit_code"] == 0
            ),
        },
    }
    print(
        f"{tasks} tasks: 1 worker {one['seconds']:.1f} s "
        f"(overhead {100 * one['overhead']:.1f} %), "
        f"2 workers {two['seconds']:.1f} s: ratio {ratio:.2f}; startup "
        f"{one['startup_seconds']:.1f} / {two['startup_seconds']:.1f} s"
    )
    print(
        f"kill at {kill['rows_at_kill']} rows, {kill['rows_after_interrupt']} after Ctrl-C "
        f"(exit {kill['interrupt_exit_code']}), {kill['final_rows']} after the rerun; "
        f"equal to the uninterrupted run: {same}"
    )
    for name, ok in result["targets"].items():
        print(f"  {name}: {'met' if ok else 'NOT met'}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
