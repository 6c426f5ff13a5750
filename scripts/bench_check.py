#!/usr/bin/env python3
"""Measure the feasibility check on random layouts: proofs, soundness, time.

For each arm (the paper's 3R, and the 5R of ``builtin:planar5r.toml``) it
draws random layouts of 3 to 6 circles (:func:`planner.task.layouts.random_circles`:
centres uniform over the arm's reach disc, radii uniform in 0.1-0.4 m; the
layout's rng is seeded by the arm and the layout's index), and for each:

1. ``check`` (:func:`planner.task.feasibility.check`, the proofs only, the
   default budget), timed;
2. a default plan (``planner.plan``, seed 0), timed: the reference of the
   check's time, in the same process, just after it;
3. when that plan is not verified, a search at ``--budget-factor`` (20) times
   the default budget (seed 1);
4. when neither search found a plan, or the check said "infeasible": OMPL's
   RRT-Connect (:func:`planner.search.sampling_baseline.rrt_connect`, 1 s
   per goal) from the start to collision-free goal configurations (the 24
   nearest the start among those of 4000 random posture genes on both elbow
   branches), until one path is found whose straight segments the
   verification's continuous-time certificate proves collision-free (OMPL
   checks states along them only, and can step over a thin obstacle).  On these two arms
   gravity alone never exceeds a torque limit (sampled: at most 92 % and 96 %
   of a limit), so a collision-free path, slowly timed, is a feasible motion:
   a layout with such a path admits a plan, whatever the search found.

Then it reports:

* the share proven infeasible among the layouts where no search found a
  verified plan (the issue's aim: at least 90 %);
* false "infeasible" claims: layouts proven infeasible where a search found a
  verified plan or RRT-Connect a collision-free path (must be 0);
* the same share among the layouts where RRT-Connect found no path either:
  the layouts that may have no plan at all;
* the check's time as a share of the default plan's (target: at most 10 %),
  median and worst, and the proofs by kind.

Layouts run in ``--processes`` worker processes (one thread each,
``PLANNER_NUM_THREADS=1``), each warmed by one check and one small plan before
its first layout; the check and its reference plan share one.

Usage:
    python scripts/bench_check.py [--layouts 200,100] [--json docs/bench_check.json]
    python scripts/bench_check.py --quick      # 3 + 2 layouts at a small budget, for the tests
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

#: The arms: name and scenario.
ARMS = (("paper 3R", "builtin:paper.toml"), ("5R", "builtin:planar5r.toml"))
#: Radii of the random circles [m].
RADIUS = (0.1, 0.4)
#: Targets of the issue.
SHARE_AIM = 0.9
TIME_TARGET = 0.10


def geometric_path(problem: object, goals: int = 24, timeout: float = 1.0) -> bool:
    """Whether RRT-Connect finds a collision-free path to some goal configuration.

    Goals: the collision-free goal configurations of 4000 random posture genes
    on both elbow branches, the ``goals`` nearest the start (joint travel).
    """
    import numpy as np

    from planner.model.kinematics import PlanarGoalIK, point_positions_xy
    from planner.search.sampling_baseline import BaselineError, rrt_connect

    p: Any = problem
    robot, col = p.robot, p.collision

    def is_valid(q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        return ~col.collides(q, point_positions_xy(robot, q))

    rng = np.random.default_rng(0)
    posture = rng.uniform(-np.pi, np.pi, (4000, p.goal_ik.n_posture))
    candidates = []
    for elbow in ("up", "down"):
        ik = PlanarGoalIK(robot, elbow=elbow, orientation=p.goal_ik.orientation)
        q, ok = ik.solve(p.goal, posture)
        q = q[ok]
        candidates.append(q[is_valid(q)])
    pool = np.concatenate(candidates)
    pool = pool[np.argsort(np.abs(pool - p.q_start).sum(axis=1))][:goals]
    for i, goal in enumerate(pool):
        try:
            path = rrt_connect(
                is_valid,
                robot.lower_limits,
                robot.upper_limits,
                p.q_start,
                goal,
                seed=i,
                timeout=timeout,
                resolution=0.002,
                simplify=False,
            )
        except BaselineError:
            continue
        if certified_free(p, path):
            return True
    return False


def certified_free(problem: Any, path: Any) -> bool:
    """Whether the straight joint-space segments of ``path`` are collision-free, proven.

    OMPL checks its segments at sampled states only; here the polyline is a
    trajectory of linear segments (1 s each), and the continuous-time
    certificate of the verification (:func:`planner.model.certification.certify`)
    proves it clear or finds a contact.
    """
    import numpy as np

    from planner.model.certification import certify
    from planner.task.trajectory import Trajectory

    w = np.asarray(path, dtype=float)
    coefficients = np.zeros((1, len(w) - 1, w.shape[1], 6))
    coefficients[0, :, :, 0] = w[:-1]
    coefficients[0, :, :, 1] = w[1:] - w[:-1]
    line = Trajectory(coefficients=coefficients, durations=np.ones((1, len(w) - 1)))
    return bool(certify(line, problem.collision, 20).collision_free)


def warm() -> None:
    """Each worker, before its first layout: import and run the check and a small plan once."""
    import planner
    from planner.task.feasibility import check

    sc = planner.load_scenario()
    check(sc)
    planner.plan(sc.replace(ga=dataclasses.replace(sc.ga, population=10, generations=5)), seed=0)


def run_layout(job: tuple[int, str, int, int, bool]) -> dict[str, Any]:
    """One layout: check, default plan, and the long search when the plan failed."""
    arm, scenario_name, index, factor, quick = job
    import numpy as np

    import planner
    from planner.task.feasibility import check
    from planner.task.layouts import random_circles

    base = planner.load_scenario(scenario_name)
    if quick:
        base = base.replace(ga=dataclasses.replace(base.ga, population=20, generations=20))
    rng = np.random.default_rng([arm, index])
    count = int(rng.integers(3, 7))
    scenario = random_circles(base, rng, count, radius=RADIUS)
    problem = planner.build_problem(scenario)
    answer = check(problem)
    t0 = time.perf_counter()
    result = planner.plan(problem, seed=0)
    plan_seconds = time.perf_counter() - t0
    long_found = None
    if not result.feasible:
        ga = scenario.ga
        long = scenario.replace(ga=dataclasses.replace(ga, generations=ga.generations * factor))
        long_found = bool(planner.plan(long, seed=1).feasible)
    found = bool(result.feasible) or bool(long_found)
    path_found = None
    if not found or answer.infeasible:
        path_found = geometric_path(problem)
    c = answer.certificate
    return {
        "arm": arm,
        "index": index,
        "circles": [[*o.center, o.radius] for o in scenario.obstacles],  # type: ignore[misc]
        "status": answer.status,
        "kind": None if c is None else c.kind,
        "words": answer.words(),
        "check_seconds": answer.seconds,
        "distance_queries": answer.distance_queries,
        "plan_seconds": plan_seconds,
        "plan_found": bool(result.feasible),
        "long_search_found": long_found,
        "found": found,
        "path_found": path_found,
        "false_claim": answer.infeasible and (found or bool(path_found)),
    }


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The figures of one arm's layouts."""
    import numpy as np

    none_found = [r for r in rows if not r["found"]]
    proven = [r for r in none_found if r["status"] == "infeasible"]
    no_path = [r for r in none_found if not r["path_found"]]
    proven_no_path = [r for r in no_path if r["status"] == "infeasible"]
    ratio = np.array([r["check_seconds"] / r["plan_seconds"] for r in rows])
    kinds: dict[str, int] = {}
    for r in rows:
        if r["kind"]:
            kinds[r["kind"]] = kinds.get(r["kind"], 0) + 1
    return {
        "layouts": len(rows),
        "found": sum(r["found"] for r in rows),
        "none_found": len(none_found),
        "proven_infeasible": len(proven),
        "share_proven": len(proven) / len(none_found) if none_found else None,
        "none_found_with_a_path": len(none_found) - len(no_path),
        "no_path": len(no_path),
        "share_proven_of_no_path": len(proven_no_path) / len(no_path) if no_path else None,
        "false_claims": sum(r["false_claim"] for r in rows),
        "proofs_by_kind": kinds,
        "check_seconds_median": float(np.median([r["check_seconds"] for r in rows])),
        "plan_seconds_median": float(np.median([r["plan_seconds"] for r in rows])),
        "time_share_median": float(np.median(ratio)),
        "time_share_p90": float(np.quantile(ratio, 0.9)),
        "time_share_max": float(ratio.max()),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--layouts", default="200,100", help="layouts per arm: 3R,5R")
    parser.add_argument("--budget-factor", type=int, default=20, help="the long search's budget")
    parser.add_argument("--processes", type=int, default=2, help="worker processes")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    parser.add_argument("--quick", action="store_true", help="3 + 2 layouts, small budgets")
    args = parser.parse_args(argv)
    counts = [3, 2] if args.quick else [int(x) for x in args.layouts.split(",")]
    factor = 2 if args.quick else args.budget_factor
    os.environ["PLANNER_NUM_THREADS"] = "1"  # the workers inherit it
    jobs = [
        (arm, ARMS[arm][1], i, factor, args.quick)
        for arm, count in enumerate(counts)
        for i in range(count)
    ]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.processes, initializer=warm) as pool:
        rows = list(pool.map(run_layout, jobs))
    total = time.perf_counter() - t0
    arms = {}
    for arm, (name, scenario) in enumerate(ARMS[: len(counts)]):
        s = summarize([r for r in rows if r["arm"] == arm])
        s["scenario"] = scenario
        arms[name] = s
        share = "n/a" if s["share_proven"] is None else f"{100 * s['share_proven']:.0f} %"
        strict = s["share_proven_of_no_path"]
        strict_text = "n/a" if strict is None else f"{100 * strict:.0f} %"
        print(
            f"{name}: {s['layouts']} layouts, {s['found']} with a verified plan, "
            f"{s['none_found']} without; proven infeasible {s['proven_infeasible']} of those "
            f"({share}); of those {s['none_found_with_a_path']} have an RRT path, "
            f"{s['no_path']} none: proven {strict_text} of these; "
            f"false claims {s['false_claims']}; check time / plan time median "
            f"{100 * s['time_share_median']:.1f} % (p90 {100 * s['time_share_p90']:.1f} %, "
            f"max {100 * s['time_share_max']:.1f} %); proofs {s['proofs_by_kind']}"
        )
    false_claims = sum(a["false_claims"] for a in arms.values())
    data = {
        "command": "python scripts/bench_check.py " + " ".join(argv or sys.argv[1:]),
        "quick": args.quick,
        "radius": list(RADIUS),
        "budget_factor": factor,
        "processes": args.processes,
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "processor": platform.processor(),
            "python": platform.python_version(),
        },
        "total_seconds": total,
        "arms": arms,
        "false_claims": false_claims,
        "time_target_met": all(a["time_share_median"] <= TIME_TARGET for a in arms.values()),
        "rows": rows,
    }
    if args.json is not None:
        args.json.write_text(json.dumps(data, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 1 if false_claims else 0


if __name__ == "__main__":
    sys.exit(main())
