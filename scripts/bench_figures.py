#!/usr/bin/env python3
"""Time :func:`planner.output.figures.write_figures` on a real plan.

Plans the scenario once (untimed), writes the eight figures once (that first
call imports matplotlib and loads its fonts), then ``--repeat`` times more into
a temporary folder, printing each run's wall and CPU seconds and their
medians: as one call for all eight, and the way ``planner plan --out`` calls
it, once per figure name.  CPU seconds are the steadier measure on a shared
machine.

Usage:
    python scripts/bench_figures.py [--scenario builtin:paper.toml] [--repeat 3]
        [--out DIR] [--profile] [--quick]

``--quick`` plans with a tiny GA (10 individuals, 4 generations; for the tests).
``--out DIR`` keeps the PNG files there; ``--profile`` prints the 30 most
expensive functions (cumulative) of one more call for all eight.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path


def _timed(run: Callable[[], object]) -> tuple[float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    run()
    return time.perf_counter() - wall, time.process_time() - cpu


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="builtin:paper.toml")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--out", type=Path, default=None, help="keep the PNG files here")
    parser.add_argument("--profile", action="store_true", help="cProfile one more call")
    parser.add_argument("--quick", action="store_true", help="plan with a tiny GA")
    args = parser.parse_args(argv)

    import dataclasses

    import planner

    scenario = planner.load_scenario(args.scenario)
    if args.quick:
        scenario = scenario.replace(
            ga=dataclasses.replace(scenario.ga, population=10, generations=4)
        )
    plan = planner.plan(scenario, seed=0)
    t0 = time.perf_counter()
    from planner.output.figures import FIGURE_NAMES, write_figures

    print(f"import planner.output.figures: {time.perf_counter() - t0:.3f} s")
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        wall, cpu = _timed(lambda: write_figures(plan, out))
        print(f"first call (imports matplotlib): {wall:.3f} s wall, {cpu:.3f} s CPU")

        def per_name() -> None:
            for name in FIGURE_NAMES:
                write_figures(plan, out, names=[name])

        for label, run in (("one call", lambda: write_figures(plan, out)), ("per name", per_name)):
            runs = [_timed(run) for _ in range(args.repeat)]
            walls, cpus = (" ".join(f"{r[k]:.3f}" for r in runs) for k in (0, 1))
            print(
                f"{label:>8}: wall {walls} (median {statistics.median(r[0] for r in runs):.3f})"
                f" s; CPU {cpus} (median {statistics.median(r[1] for r in runs):.3f}) s"
            )
        if args.profile:
            prof = cProfile.Profile()
            prof.runcall(write_figures, plan, out)
            pstats.Stats(prof, stream=sys.stdout).sort_stats("cumulative").print_stats(30)
        size = sum((out / n).stat().st_size for n in FIGURE_NAMES)
        print(f"PNG bytes, all eight: {size}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
