"""Run the test suite while busy loops occupy every core, several times in a row.

A timing-sensitive test (a browser, a server, a subprocess, a cluster) that
passes on an idle machine can still fail on a busy one.  This script is the
way to test a change to such a test (docs/testing.md): it starts one busy
loop per core (plain Python ``while True`` processes at the normal priority,
so they compete with the suite for every core), runs the README's test
command ``python -m pytest -q`` in a fresh process, and repeats.  It reports
pass or fail, pytest's summary and the wall time of each run, and exits 0
only if every run passed.  It is not part of CI.

Usage::

    python scripts/check_under_load.py                      # 3 runs, every core busy
    python scripts/check_under_load.py --runs 1 -- tests/test_browser.py
    python scripts/check_under_load.py --json load.json     # the runs, machine-readable

Everything after ``--`` goes to pytest (default: the whole suite, ``-q``).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import re
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: pytest's last line, e.g. "1060 passed, 2 warnings in 444.12s (0:07:24)".
_SUMMARY = re.compile(r"^=*\s*(\d+ \w+.*? in [\d.]+s.*?)\s*=*$")


@dataclass(frozen=True)
class Run:
    """One run of the suite under load.

    Attributes:
        passed: pytest exited 0.
        exit_code: pytest's exit code.
        summary: pytest's summary line (counts and its own time).
        seconds: Wall time of the run [s].
        failures: The ids of the tests that failed or errored.
    """

    passed: bool
    exit_code: int
    summary: str
    seconds: float
    failures: list[str]


def _busy() -> None:  # pragma: no cover - runs in the busy processes until killed
    x = 0
    while True:
        x += 1


def start_busy(count: int) -> list[mp.Process]:
    """Start ``count`` busy-loop processes (daemons: they die with this script)."""
    procs = [mp.Process(target=_busy, daemon=True, name=f"busy-{k}") for k in range(count)]
    for p in procs:
        p.start()
    return procs


def stop_busy(procs: Sequence[mp.Process]) -> None:
    """Stop the busy loops and reap them."""
    for p in procs:
        p.kill()
    for p in procs:
        p.join()


def run_suite(pytest_args: Sequence[str]) -> Run:
    """Run ``python -m pytest`` with ``pytest_args`` in ROOT, output to this terminal."""
    cmd = [sys.executable, "-m", "pytest", *pytest_args]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, text=True, errors="replace")
    assert proc.stdout is not None
    lines: list[str] = []
    for line in proc.stdout:
        sys.stdout.write(line)
        lines.append(line.rstrip("\n"))
    code = proc.wait()
    seconds = time.perf_counter() - t0
    summary = next((m.group(1) for ln in reversed(lines) if (m := _SUMMARY.match(ln))), "")
    failed = [ln for ln in lines if ln.startswith(("FAILED ", "ERROR "))]
    failures = [ln.split(" ", 1)[1].split(" - ")[0] for ln in failed]
    return Run(code == 0, code, summary, seconds, failures)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the suite under load; 0 when every run passed, 1 otherwise."""
    argv = list(sys.argv[1:] if argv is None else argv)
    extra: list[str] = []
    if "--" in argv:
        k = argv.index("--")
        argv, extra = argv[:k], argv[k + 1 :]
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=3, help="runs in a row (default 3)")
    parser.add_argument(
        "--busy",
        type=int,
        default=os.cpu_count() or 1,
        help="busy-loop processes (default: one per core, %(default)s here)",
    )
    parser.add_argument("--json", type=Path, help="write the runs to this JSON file")
    args = parser.parse_args(argv)
    if args.runs < 1:
        parser.error(f"--runs must be >= 1, got {args.runs}")
    if args.busy < 0:
        parser.error(f"--busy must be >= 0, got {args.busy}")
    pytest_args = ["-q", *extra] if extra else ["-q"]
    runs: list[Run] = []
    busy = start_busy(args.busy)
    try:
        for k in range(args.runs):
            print(f"--- run {k + 1} of {args.runs}, {args.busy} busy loops ---", flush=True)
            runs.append(run_suite(pytest_args))
    finally:
        stop_busy(busy)
    cpu = platform.processor() or platform.machine()
    print(f"\n{args.busy} busy loops on {os.cpu_count()} cores ({cpu})")
    for k, r in enumerate(runs, 1):
        state = "pass" if r.passed else f"FAIL (exit {r.exit_code})"
        print(f"run {k}: {state}, {r.seconds:.0f} s: {r.summary}")
        for f in r.failures:
            print(f"    {f}")
    if args.json:
        data = {
            "busy_loops": args.busy,
            "cores": os.cpu_count(),
            "pytest_args": pytest_args,
            "runs": [asdict(r) for r in runs],
        }
        args.json.write_text(json.dumps(data, indent=2) + "\n")
    return 0 if all(r.passed for r in runs) else 1


if __name__ == "__main__":
    sys.exit(main())
