#!/usr/bin/env python3
"""Measure ``constraints.max_torque_rate``: what a torque-rate bound costs a plan.

For each scenario, seed and bound, in one process (one thread), a plan by
:func:`planner.plan` at the paper's budget, side by side with the same seed
unbounded (the reference, timed in the same run):

* ``trajectory.retime = "none"``: the search's plan, which the time-scaling
  repair keeps within the bound at its samples;
* ``trajectory.retime = "toppra"``: that plan retimed, TOPP-RA's time law
  smoothed until it keeps the bound (:func:`planner.task.retiming.retime`).

Each plan's dense, certified verification checks the bound too; the script
reads back, at 20 samples a segment, the largest |dτ/dt| and the largest
torque step (at a knot or from the holding torque at an end:
:func:`planner.task.smoothness.torque_smoothness`).  Reports per scenario
and bound: plans verified, the median F_penalty and T, the median largest
rate and step, and the median time per plan over the unbounded one's (seed
by seed, the unbounded plan first, then each bound).

Usage:
    python scripts/bench_rate_bound.py [--seeds 10] [--json docs/bench_rate_bound.json]
    python scripts/bench_rate_bound.py --bounds paper=1000,500 --bounds ur5_shelf=1000,300
    python scripts/bench_rate_bound.py --quick       # the paper's scenario, seed 0, small budget
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_retime import record  # a sibling script: the record's format

#: Bounds [N·m/s] measured by default, per shipped scenario: below the unbounded
#: retimed plan's largest rate (paper ~2500, UR5 ~4800 N·m/s), and below the
#: unbounded search plan's own (paper ~310, UR5 ~265 N·m/s), where the bound binds
#: the search's plans too.
DEFAULT_BOUNDS = {"paper": (1000.0, 500.0, 250.0), "ur5_shelf": (1000.0, 300.0, 150.0)}
#: Samples per segment of the read-back rates and steps.
READ_BACK = 20


def run(name: str, seed: int, bound: float | None, retime: str, quick: bool) -> dict[str, Any]:
    """One plan: verified, F_penalty, T, largest rate and step, seconds."""
    import planner
    from planner.task.smoothness import torque_smoothness

    sc = planner.load_scenario(f"builtin:{name}.toml")
    sc = sc.replace(
        constraints=dataclasses.replace(sc.constraints, max_torque_rate=bound),
        trajectory=dataclasses.replace(sc.trajectory, retime=retime),
    )
    if quick:
        sc = sc.replace(ga=dataclasses.replace(sc.ga, population=20, generations=40))
    problem = planner.build_problem(sc, num_threads=1)
    t0 = time.perf_counter()
    plan = planner.plan(problem, seed=seed)
    seconds = time.perf_counter() - t0
    smooth = torque_smoothness(problem, plan.trajectory, READ_BACK)
    return {
        "scenario": name,
        "seed": seed,
        "bound": bound,
        "retime": retime,
        "verified": bool(plan.feasible),
        "within_bound": bool(plan.verification.within_torque_rate),
        "retiming": None if plan.retiming is None else plan.retiming.status,
        "penalty": float(plan.evaluation.penalty),
        "t_total": float(plan.evaluation.t_total),
        "max_rate": smooth.max_rate,
        "max_step": float(max(smooth.max_jump, float(smooth.max_abs_end_step.max()))),
        "seconds": seconds,
    }


def summarize(rows: list[dict[str, Any]], reference: list[dict[str, Any]]) -> dict[str, Any]:
    """Medians of one (scenario, bound, retime) over its seeds, against the unbounded runs."""
    by_seed = {r["seed"]: r for r in reference}
    ratio = [r["seconds"] / by_seed[r["seed"]]["seconds"] for r in rows]
    return {
        "runs": len(rows),
        "verified": sum(r["verified"] for r in rows),
        "within_bound": sum(r["within_bound"] for r in rows),
        "penalty_median": statistics.median(r["penalty"] for r in rows),
        "t_total_median": statistics.median(r["t_total"] for r in rows),
        "max_rate_median": statistics.median(r["max_rate"] for r in rows),
        "max_rate_max": max(r["max_rate"] for r in rows),
        "max_step_median": statistics.median(r["max_step"] for r in rows),
        "seconds_median": statistics.median(r["seconds"] for r in rows),
        "seconds_over_unbounded": statistics.median(ratio),
    }


def parse_bounds(items: list[str] | None) -> dict[str, tuple[float, ...]]:
    """``NAME=R1,R2`` items [N·m/s]."""
    if not items:
        return dict(DEFAULT_BOUNDS)
    out = {}
    for item in items:
        name, _, values = item.partition("=")
        if not values:
            raise SystemExit(f"--bounds takes NAME=R1,R2,..., got {item!r}")
        out[name] = tuple(float(v) for v in values.split(","))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=10, help="seeds per scenario and bound")
    parser.add_argument(
        "--bounds", action="append", help="NAME=R1,R2 [N·m/s] (repeatable; default: built in)"
    )
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    parser.add_argument("--quick", action="store_true", help="paper, seed 0, small budget")
    args = parser.parse_args(argv)
    os.environ["PLANNER_NUM_THREADS"] = "1"
    bounds = {"paper": (500.0,)} if args.quick else parse_bounds(args.bounds)
    seeds = 1 if args.quick else args.seeds
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    summary: dict[str, Any] = {}
    for name, values in bounds.items():
        for retime in ("none", "toppra"):
            # seed by seed, the unbounded plan then each bound: the ratios of the same spell
            runs = [
                [run(name, seed, bound, retime, args.quick) for bound in (None, *values)]
                for seed in range(seeds)
            ]
            rows += [r for seed_runs in runs for r in seed_runs]
            ref = [seed_runs[0] for seed_runs in runs]
            summary[f"{name} retime={retime} unbounded"] = summarize(ref, ref)
            for i, bound in enumerate(values, start=1):
                got = [seed_runs[i] for seed_runs in runs]
                key = f"{name} retime={retime} bound={bound:g}"
                summary[key] = s = summarize(got, ref)
                print(
                    f"{key}: {s['verified']}/{s['runs']} verified, F_penalty median "
                    f"{s['penalty_median']:.3f} (unbounded "
                    f"{summary[f'{name} retime={retime} unbounded']['penalty_median']:.3f}), "
                    f"T {s['t_total_median']:.3f} s, max rate median "
                    f"{s['max_rate_median']:.1f} (at most {s['max_rate_max']:.1f}) N·m/s, "
                    f"step {s['max_step_median']:.2e} N·m, "
                    f"{s['seconds_over_unbounded']:.2f}x the unbounded plan's time"
                )
    data = record("bench_rate_bound.py", argv, args.quick, t0, summary=summary, rows=rows)
    if args.json is not None:
        args.json.write_text(json.dumps(data, indent=2) + "\n")
    bad = [k for k, s in summary.items() if "bound=" in k and s["within_bound"] < s["verified"]]
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
