#!/usr/bin/env python3
"""Measure time-optimal retiming: what it takes out of each shipped scenario's plans.

For each scenario and seed, in one process (one thread):

1. a plan with ``trajectory.retime = "toppra"`` (``planner.plan``, the
   paper's budget): the search, its verification, then the retiming of the
   plan's path by :func:`planner.task.retiming.retime` (TOPP-RA under the
   torque limits, and the velocity limits where the scenario turns them on)
   and the retimed trajectory's dense, certified verification, timed apart;
2. F_penalty of the plan before and after at the same density (500 samples
   per plan segment; at least 1001 in all for the retimed one, whose
   segments are TOPP-RA's grid intervals), so the difference is the
   retiming's alone, and the largest torque rate of both
   (:func:`planner.task.smoothness.torque_smoothness`);
3. what a retime-aware pick from the hall of fame would add
   (:func:`hall_of_fame_pick`): the same search's candidates ranked by their
   estimated retimed F_penalty, the best three retimed and verified.

Reports per scenario: plans verified, retimed plans verified, the median and
worst F_penalty before and after, the median gain, T before and after, the
margin the retiming needed, the retiming's time against the plan's, the
torque rates, and the hall-of-fame pick's gain and time.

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
#: Samples per plan segment of the unretimed plan's F_penalty and torque rate.
PER_PLAN_SEGMENT = 500
#: Hall-of-fame candidates retimed by :func:`hall_of_fame_pick`.
HOF_RETIMINGS = 3


def run(name: str, seed: int, quick: bool) -> dict[str, Any]:
    """One plan with ``trajectory.retime = "toppra"``, and what a hall-of-fame pick would add."""
    import numpy as np

    import planner
    from planner.task.objective import evaluate_trajectory
    from planner.task.smoothness import torque_smoothness

    sc = planner.load_scenario(f"builtin:{name}.toml")
    sc = sc.replace(trajectory=dataclasses.replace(sc.trajectory, retime="toppra"))
    if quick:
        sc = sc.replace(ga=dataclasses.replace(sc.ga, population=20, generations=20))
    problem = planner.build_problem(sc)
    plan = planner.plan(problem, seed=seed)
    r = plan.retiming
    assert r is not None
    row: dict[str, Any] = {
        "scenario": name,
        "seed": seed,
        "verified": bool(plan.feasible),
        "plan_seconds": plan.search_seconds,
        "retimed": plan.retimed,
        "retiming_status": r.status,
    }
    if r.status in ("skipped", "failed"):
        row["error"] = r.reason
        return row
    trajectory = problem.trajectory(plan.genes)
    before = evaluate_trajectory(problem, trajectory, PER_PLAN_SEGMENT)
    smooth_before = torque_smoothness(problem, trajectory, PER_PLAN_SEGMENT)
    row.update(
        penalty_before=float(before.penalty[0]),
        t_before=float(trajectory.total_time[0]),
        rate_before=smooth_before.max_rate,
        retime_seconds=r.seconds,
    )
    if not plan.retimed:
        row.update(retimed_verified=bool(r.verified), error=r.reason)
        return row
    per_segment = int(np.ceil(DENSE / plan.trajectory.durations.shape[1]))
    after = evaluate_trajectory(problem, plan.trajectory, per_segment)
    smooth_after = torque_smoothness(problem, plan.trajectory, per_segment)
    row.update(
        retimed_verified=bool(plan.verification.passed),
        penalty_after=float(after.penalty[0]),
        t_after=r.duration,
        f_theta_change=float(after.f_theta[0] / before.f_theta[0] - 1),
        margin=r.margin,
        max_torque_ratio=r.max_torque_ratio,
        segments=r.segments,
        rate_after=smooth_after.max_rate,
        step_after=smooth_after.max_jump,
        **hall_of_fame_pick(problem, seed, per_segment),
    )
    return row


def hall_of_fame_pick(problem: Any, seed: int, per_segment: int) -> dict[str, Any]:
    """What ranking the hall of fame by its retimed F_penalty would buy over the plan's pick.

    The same search again (same seed: the same hall of fame), its candidates
    ranked by an estimate of their retimed F_penalty (f_θ and f_traj at the
    search's density, the time-optimal duration from
    :func:`planner.task.time_optimal.time_optimal_durations` on 100 grid
    points), and the best :data:`HOF_RETIMINGS` verified ones retimed by
    toppra and verified: the lowest verified retimed F_penalty.
    """
    import numpy as np

    from planner.planning import matching_density
    from planner.search import make_optimizer
    from planner.task.objective import evaluate_batch, evaluate_trajectory
    from planner.task.retiming import RetimeError, retime
    from planner.task.time_optimal import time_optimal_durations
    from planner.task.verification import verify, verify_trajectory

    sc = problem.scenario
    w = sc.weights
    t0 = time.perf_counter()
    result = make_optimizer(problem, sc.ga).run(np.random.default_rng(seed), None)
    genes = np.asarray(result.candidates)
    t0 = time.perf_counter()
    e = evaluate_batch(problem, genes)
    duration = time_optimal_durations(problem, problem.trajectory(genes), points=100)
    estimate = w.joint_distance * e.f_theta + w.path_length * e.f_traj + w.time * duration
    estimate_seconds = time.perf_counter() - t0
    best: tuple[float, int] | None = None
    tried = 0
    spec = sc.trajectory
    for rank in np.argsort(estimate, kind="stable"):
        if tried == HOF_RETIMINGS:
            break
        if not np.isfinite(estimate[rank]) or not verify(problem, genes[rank]).passed:
            continue
        tried += 1
        try:
            r = retime(problem, problem.trajectory(genes[rank]))
        except RetimeError:
            continue
        k = matching_density(sc, r.trajectory, spec.samples_per_segment * spec.verify_factor)
        if not verify_trajectory(problem, r.trajectory, k).passed:
            continue
        f = float(evaluate_trajectory(problem, r.trajectory, per_segment).penalty[0])
        if best is None or f < best[0]:
            best = (f, int(rank))
    return {
        "hof_size": len(genes),
        "hof_penalty": None if best is None else best[0],
        "hof_rank": None if best is None else best[1],
        "hof_seconds": time.perf_counter() - t0,
        "hof_estimate_seconds": estimate_seconds,
    }


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """One scenario's figures."""
    import numpy as np

    done = [r for r in rows if r.get("retimed")]
    out: dict[str, Any] = {
        "runs": len(rows),
        "verified": sum(r["verified"] for r in rows),
        "retimed": len(done),
        "retimed_verified": sum(r["retimed_verified"] for r in done),
        "not_retimed": {f"{r['seed']}": r.get("error", "") for r in rows if not r.get("retimed")},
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
        rate_before_median=float(np.median([r["rate_before"] for r in done])),
        rate_after_median=float(np.median([r["rate_after"] for r in done])),
        step_after_median=float(np.median([r["step_after"] for r in done])),
    )
    picked = [r for r in done if r["hof_penalty"] is not None]
    if picked:
        gain = np.array([r["penalty_after"] - r["hof_penalty"] for r in picked])
        out.update(
            hof_penalty_median=float(np.median([r["hof_penalty"] for r in picked])),
            hof_gain_median=float(np.median(gain)),
            hof_gain_max=float(gain.max()),
            hof_gain_min=float(gain.min()),
            hof_seconds_median=float(np.median([r["hof_seconds"] for r in picked])),
        )
    return out


def record(
    script: str, argv: list[str] | None, quick: bool, t0: float, **parts: Any
) -> dict[str, Any]:
    """A bench's JSON record: its command, the machine, its total time, then ``parts``."""
    return {
        "command": f"python scripts/{script} " + " ".join(argv or sys.argv[1:]),
        "quick": quick,
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "processor": platform.processor(),
            "python": platform.python_version(),
        },
        "total_seconds": time.perf_counter() - t0,
        **parts,
    }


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
                f"{100 * s['retime_share_median']:.1f} % of a plan; max torque rate median "
                f"{s['rate_before_median']:.4g} -> {s['rate_after_median']:.4g} N·m/s, "
                f"steps up to {s['step_after_median']:.1f} N·m"
            )
            if "hof_gain_median" in s:
                print(
                    f"  hall-of-fame pick (best of {HOF_RETIMINGS} by estimated retimed F): "
                    f"median {s['hof_penalty_median']:.3f}, gain median "
                    f"{s['hof_gain_median']:.4f} (range {s['hof_gain_min']:.4f} .. "
                    f"{s['hof_gain_max']:.4f}), {1000 * s['hof_seconds_median']:.0f} ms"
                )
        else:
            print(f"{name}: {s['verified']}/{s['runs']} plans verified, none retimed")
    data = record("bench_retime.py", argv, args.quick, t0, scenarios=summary, rows=rows)
    if args.json is not None:
        args.json.write_text(json.dumps(data, indent=2) + "\n")
        print(f"wrote {args.json}")
    bad = sum(s["retimed"] - s["retimed_verified"] for s in summary.values())
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
