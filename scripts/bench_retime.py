#!/usr/bin/env python3
"""Measure time-optimal retiming: what it takes out of each shipped scenario's plans.

For each scenario and seed, in one process (one thread):

1. a default plan (``planner.plan``, the paper's budget), timed;
2. its trajectory retimed by :func:`planner.task.retiming.retime` (TOPP-RA
   under the torque limits, and the velocity limits where the scenario
   turns them on), timed;
3. the retimed trajectory's dense verification
   (:func:`planner.task.verification.verify_trajectory`, at least 1001
   samples, the certified collision check included);
4. F_penalty of both at the same density (500 samples per plan segment; at
   least 1001 in all for the retimed one, whose segments are TOPP-RA's grid
   intervals), so the difference is the retiming's alone.

Reports per scenario: plans verified, retimed plans verified, the median and
worst F_penalty before and after, the median gain, T before and after, the
margin the retiming needed, and the retiming's time against the plan's.

Usage:
    python scripts/bench_retime.py [--seeds 20] [--json docs/bench_retime.json]
    python scripts/bench_retime.py --quick      # two scenarios, two seeds, small budgets
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

#: The shipped scenarios.
SCENARIOS = ("paper", "planar5r", "ur5_shelf", "panda_table", "so100_desk")
#: Least dense samples of a retimed trajectory (the plans' verification takes 1001).
DENSE = 1001


def run(name: str, seed: int, quick: bool) -> dict[str, Any]:
    """One plan and its retiming."""
    import numpy as np

    import planner
    from planner.task.objective import evaluate_trajectory
    from planner.task.retiming import RetimeError, retime
    from planner.task.verification import verify_trajectory

    sc = planner.load_scenario(f"builtin:{name}.toml")
    if quick:
        sc = sc.replace(ga=dataclasses.replace(sc.ga, population=20, generations=20))
    problem = planner.build_problem(sc)
    t0 = time.perf_counter()
    plan = planner.plan(problem, seed=seed)
    plan_seconds = time.perf_counter() - t0
    row: dict[str, Any] = {
        "scenario": name,
        "seed": seed,
        "verified": bool(plan.feasible),
        "plan_seconds": plan_seconds,
    }
    if not plan.feasible:
        return row
    trajectory = problem.trajectory(plan.genes)
    per_plan_segment = 500
    before = evaluate_trajectory(problem, trajectory, per_plan_segment)
    try:
        t1 = time.perf_counter()
        r = retime(problem, trajectory)
        retime_seconds = time.perf_counter() - t1
    except RetimeError as exc:
        row.update(retimed=False, error=str(exc))
        return row
    per_segment = int(np.ceil(DENSE / r.trajectory.durations.shape[1]))
    after = evaluate_trajectory(problem, r.trajectory, per_segment)
    check = verify_trajectory(problem, r.trajectory, per_segment)
    row.update(
        retimed=True,
        retimed_verified=bool(check.passed),
        penalty_before=float(before.penalty[0]),
        penalty_after=float(after.penalty[0]),
        t_before=float(trajectory.total_time[0]),
        t_after=r.duration,
        f_theta_change=float(after.f_theta[0] / before.f_theta[0] - 1),
        margin=r.margin,
        max_torque_ratio=r.max_torque_ratio,
        retime_seconds=retime_seconds,
        segments=int(r.trajectory.durations.shape[1]),
    )
    return row


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """One scenario's figures."""
    import numpy as np

    done = [r for r in rows if r.get("retimed")]
    out: dict[str, Any] = {
        "runs": len(rows),
        "verified": sum(r["verified"] for r in rows),
        "retimed": len(done),
        "retimed_verified": sum(r["retimed_verified"] for r in done),
    }
    if not done:
        return out
    before = np.array([r["penalty_before"] for r in done])
    after = np.array([r["penalty_after"] for r in done])
    share = np.array([r["retime_seconds"] / r["plan_seconds"] for r in done])
    out.update(
        penalty_before_median=float(np.median(before)),
        penalty_after_median=float(np.median(after)),
        gain_median=float(np.median(before - after)),
        gain_min=float((before - after).min()),
        never_worse=bool((after <= before).all()),
        t_before_median=float(np.median([r["t_before"] for r in done])),
        t_after_median=float(np.median([r["t_after"] for r in done])),
        margin_max=float(max(r["margin"] for r in done)),
        retime_seconds_median=float(np.median([r["retime_seconds"] for r in done])),
        retime_share_median=float(np.median(share)),
    )
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=20, help="seeds per scenario")
    parser.add_argument("--scenarios", default=",".join(SCENARIOS), help="by name")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    parser.add_argument(
        "--quick", action="store_true", help="2 scenarios x 2 seeds, small budgets"
    )
    args = parser.parse_args(argv)
    os.environ["PLANNER_NUM_THREADS"] = "1"
    names = ("paper", "planar5r") if args.quick else tuple(args.scenarios.split(","))
    seeds = 2 if args.quick else args.seeds
    t0 = time.perf_counter()
    rows = [run(name, seed, args.quick) for name in names for seed in range(seeds)]
    summary = {}
    for name in names:
        s = summarize([r for r in rows if r["scenario"] == name])
        summary[name] = s
        if "gain_median" in s:
            print(
                f"{name}: {s['retimed_verified']}/{s['runs']} retimed plans verified; "
                f"F_penalty median {s['penalty_before_median']:.3f} -> "
                f"{s['penalty_after_median']:.3f} (gain median {s['gain_median']:.3f}, "
                f"least {s['gain_min']:.3f}); T median {s['t_before_median']:.3f} -> "
                f"{s['t_after_median']:.3f} s; margin at most {s['margin_max']:.4f}; "
                f"retiming {1000 * s['retime_seconds_median']:.0f} ms, "
                f"{100 * s['retime_share_median']:.1f} % of a plan"
            )
        else:
            print(f"{name}: {s['verified']}/{s['runs']} plans verified, none retimed")
    data = {
        "command": "python scripts/bench_retime.py " + " ".join(argv or sys.argv[1:]),
        "quick": args.quick,
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "processor": platform.processor(),
            "python": platform.python_version(),
        },
        "total_seconds": time.perf_counter() - t0,
        "scenarios": summary,
        "rows": rows,
    }
    if args.json is not None:
        args.json.write_text(json.dumps(data, indent=2) + "\n")
        print(f"wrote {args.json}")
    bad = sum(s["retimed"] - s["retimed_verified"] for s in summary.values())
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
