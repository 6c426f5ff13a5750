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
4. when neither search found a plan, or the check said "infeasible", a
   collision-free path by other means (:func:`geometric_path`): OMPL's
   RRT-Connect (:func:`planner.search.sampling_baseline.rrt_connect`, 1 s
   per goal) to the 24 collision-free goal configurations nearest the start
   (:func:`goal_pool`: 4000 random posture genes on both elbow branches, each
   also turned past +-pi, the way the search's goal genes in [-pi, pi] never
   go), then, for the 3R arm, a breadth-first search through the free
   centres of a 128^3 grid (:func:`grid_path`).  A path counts only when the
   verification's continuous-time certificate proves its straight segments
   collision-free (OMPL checks states along them only, and can step over a
   thin obstacle).  On these two arms gravity alone never exceeds a torque
   limit (sampled: at most 92 % and 96 % of a limit), so a collision-free
   path, slowly timed, is a feasible motion: a layout with such a path
   admits a plan, whatever the search found.

Then it reports:

* the share proven infeasible among the layouts where no search found a
  verified plan (the issue's aim: at least 90 %);
* false "infeasible" claims: layouts proven infeasible where a search found a
  verified plan or a certified collision-free path was found (must be 0);
* the same share among the layouts where no certified path was found either:
  the layouts that may have no plan at all;
* the check's time as a share of the default plan's (target: at most 10 %),
  median and worst, and the proofs by kind.

Layouts run in ``--processes`` worker processes (one thread each,
``PLANNER_NUM_THREADS=1``), each warmed by one check and one small plan before
its first layout; the check and its reference plan share one.

Usage:
    python scripts/bench_check.py [--layouts 200,100] [--json docs/bench_check.json]
    python scripts/bench_check.py --quick      # 3 + 2 layouts at a small budget, for the tests
    python scripts/bench_check.py --shipped --json docs/bench_check_shipped.json
        # the shipped scenarios: the check's time against a default plan's, in one process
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
#: The shipped scenarios of ``--shipped``.
SHIPPED = ("paper", "planar5r", "ur5_shelf", "panda_table", "so100_desk")
#: Targets of the issue.
SHARE_AIM = 0.9
TIME_TARGET = 0.10


def goal_pool(problem: Any, count: int = 4000) -> Any:
    """Collision-free goal configurations [rad], with their turns past +-pi.

    The goal configurations of ``count`` random posture genes on both elbow
    branches (angles in (-pi, pi]), each also as the representative nearest
    the start (every joint shifted by a multiple of 2 pi) and with joint 1
    one turn up or down: the same pose reached by turning the other way,
    within the joint limits.
    """
    import numpy as np

    from planner.model.kinematics import PlanarGoalIK, point_positions_xy

    robot, col = problem.robot, problem.collision
    rng = np.random.default_rng(0)
    posture = rng.uniform(-np.pi, np.pi, (count, problem.goal_ik.n_posture))
    found = []
    for elbow in ("up", "down"):
        ik = PlanarGoalIK(robot, elbow=elbow, orientation=problem.goal_ik.orientation)
        q, ok = ik.solve(problem.goal, posture)
        q = q[ok]
        found.append(q[~col.collides(q, point_positions_xy(robot, q))])
    pool = np.concatenate(found)
    start = problem.q_start
    nearest = start + (pool - start + np.pi) % (2 * np.pi) - np.pi
    turns = [
        pool + np.where(np.arange(pool.shape[1]) == 0, s, 0.0) for s in (2 * np.pi, -2 * np.pi)
    ]
    pool = np.concatenate([pool, nearest, *turns])
    inside = ((pool >= robot.lower_limits) & (pool <= robot.upper_limits)).all(axis=1)
    pool = pool[inside]
    _, first = np.unique(np.round(pool, 9), axis=0, return_index=True)
    pool = pool[np.sort(first)]
    return pool[np.argsort(np.abs(pool - start).sum(axis=1), kind="stable")]


def geometric_path(problem: object, goals: int = 24, timeout: float = 1.0) -> str | None:
    """A certified collision-free path to some goal configuration, by how it was found.

    First OMPL's RRT-Connect (``timeout`` [s] each) to the ``goals``
    configurations of :func:`goal_pool` nearest the start (joint travel);
    then, for a 3-joint arm, a breadth-first search over the free centres of
    a 128^3 grid of the torus (:func:`grid_path`).  A path counts only when
    :func:`certified_free` proves its straight segments collision-free.

    Returns:
        "rrt", "grid", or None when neither found a certified path.
    """
    import numpy as np

    from planner.model.kinematics import point_positions_xy
    from planner.search.sampling_baseline import BaselineError, rrt_connect

    p: Any = problem
    robot, col = p.robot, p.collision

    def is_valid(q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        return ~col.collides(q, point_positions_xy(robot, q))

    pool = goal_pool(p)
    for i, goal in enumerate(pool[:goals]):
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
            return "rrt"
    if robot.nq == 3:
        path = grid_path(p, pool)
        if path is not None and certified_free(p, path):
            return "grid"
    return None


def grid_path(problem: Any, pool: Any, cells: int = 128) -> Any:
    """A joint-space polyline from the start to a goal configuration through free grid centres.

    The torus [-pi, pi)^3 in ``cells`` per axis; a cell is free when its
    centre is (the planar closed-form distances); neighbours across faces and
    across the seam at +-pi.  Breadth-first from the start's cell to the
    nearest cell holding a configuration of ``pool``; the path runs start ->
    cell centres -> that goal configuration, unwrapped so that each step
    turns the short way, and must then pass :func:`certified_free` (samples
    alone prove nothing).  None when no such cell is reachable, or when the
    unwrapped path leaves the joint limits.
    """
    import numpy as np
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import breadth_first_order

    from planner.model.kinematics import point_positions_xy
    from planner.planar.clearance import PlanarClearance

    robot = problem.robot
    clearance = PlanarClearance(problem)
    width = 2 * np.pi / cells
    axis = -np.pi + (np.arange(cells) + 0.5) * width
    free = np.zeros((cells,) * 3, dtype=bool)
    for i in range(cells):  # one slab of joint 1 at a time: memory stays small
        q = np.stack(np.meshgrid([axis[i]], axis, axis, indexing="ij"), -1).reshape(-1, 3)
        d = clearance.pairs(point_positions_xy(robot, q))
        free[i] = (d > 0).all(axis=(1, 2)).reshape(cells, cells)

    def cell(q: Any) -> Any:
        wrapped = (np.asarray(q) + np.pi) % (2 * np.pi)
        return np.minimum(wrapped // width, cells - 1).astype(int)

    flat = np.arange(free.size).reshape(free.shape)
    rows, cols = [], []
    for ax in range(3):
        ok = free & np.roll(free, -1, axis=ax)
        rows.append(flat[ok])
        cols.append(np.roll(flat, -1, axis=ax)[ok])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(r.size), (r, c)), shape=(free.size, free.size)).tocsr()
    source = int(flat[tuple(cell(problem.q_start))])
    if not free.flat[source]:
        return None
    order, parent = breadth_first_order(graph, source, directed=False)
    reached = np.zeros(free.size, dtype=bool)
    reached[order] = True
    goal_cells = flat[tuple(cell(pool).T)]
    hit = np.flatnonzero(reached[goal_cells])
    if hit.size == 0:
        return None
    goal = pool[hit[0]]
    chain = [int(goal_cells[hit[0]])]
    while chain[-1] != source:
        chain.append(int(parent[chain[-1]]))
    centres = axis[np.stack(np.unravel_index(chain[::-1], free.shape), axis=1)]
    path = np.vstack([problem.q_start, centres[1:-1], goal])
    steps = (np.diff(path, axis=0) + np.pi) % (2 * np.pi) - np.pi  # the short way
    path = problem.q_start + np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])
    if ((path < robot.lower_limits) | (path > robot.upper_limits)).any():
        return None
    return path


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
    paths: dict[str, int] = {}
    for r in rows:
        if r["kind"]:
            kinds[r["kind"]] = kinds.get(r["kind"], 0) + 1
        if r["path_found"] and not r["found"]:
            paths[r["path_found"]] = paths.get(r["path_found"], 0) + 1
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
        "paths_without_a_plan": paths,
        "check_seconds_median": float(np.median([r["check_seconds"] for r in rows])),
        "plan_seconds_median": float(np.median([r["plan_seconds"] for r in rows])),
        "time_share_median": float(np.median(ratio)),
        "time_share_p90": float(np.quantile(ratio, 0.9)),
        "time_share_max": float(ratio.max()),
        "over_time_target": int((ratio > TIME_TARGET).sum()),
    }


def shipped(names: tuple[str, ...] = SHIPPED, runs: int = 5) -> list[dict[str, Any]]:
    """The check on each shipped scenario: its answer, and its time against a default plan's.

    In this process, one thread: a first check (which builds what the
    certificates use), then the medians of ``runs`` checks and of ``runs``
    default plans (seed 0), alternating.
    """
    import numpy as np

    import planner
    from planner.task.feasibility import check

    out = []
    for name in names:
        problem = planner.build_problem(planner.load_scenario(f"builtin:{name}.toml"))
        first = check(problem)
        checks, plans = [], []
        for _ in range(runs):
            checks.append(check(problem).seconds)
            t0 = time.perf_counter()
            planner.plan(problem, seed=0)
            plans.append(time.perf_counter() - t0)
        c, p = float(np.median(checks)), float(np.median(plans))
        out.append(
            {
                "scenario": name,
                "status": first.status,
                "checked": list(first.checked),
                "skipped": list(first.skipped),
                "distance_queries": first.distance_queries,
                "first_check_seconds": first.seconds,
                "check_seconds_median": c,
                "plan_seconds_median": p,
                "time_share": c / p,
            }
        )
        print(
            f"{name}: {first.status}; check {1000 * c:.0f} ms "
            f"(first {1000 * first.seconds:.0f} ms), plan {p:.2f} s: {100 * c / p:.1f} %"
        )
    return out


def machine() -> dict[str, Any]:
    """What the figures were measured on."""
    return {
        "cpus": os.cpu_count(),
        "platform": platform.platform(),
        "processor": platform.processor(),
        "python": platform.python_version(),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--layouts", default="200,100", help="layouts per arm: 3R,5R")
    parser.add_argument("--budget-factor", type=int, default=20, help="the long search's budget")
    parser.add_argument("--processes", type=int, default=2, help="worker processes")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    parser.add_argument("--quick", action="store_true", help="3 + 2 layouts, small budgets")
    parser.add_argument("--shipped", action="store_true", help="the shipped scenarios instead")
    parser.add_argument("--runs", type=int, default=5, help="runs per median (--shipped)")
    parser.add_argument(
        "--scenarios", default=",".join(SHIPPED), help="shipped scenarios (--shipped), by name"
    )
    args = parser.parse_args(argv)
    command = "python scripts/bench_check.py " + " ".join(argv or sys.argv[1:])
    if args.shipped:
        os.environ["PLANNER_NUM_THREADS"] = "1"
        rows_shipped = shipped(tuple(args.scenarios.split(",")), runs=args.runs)
        if args.json is not None:
            record = {"command": command, "machine": machine(), "runs": args.runs}
            record["scenarios"] = rows_shipped
            args.json.write_text(json.dumps(record, indent=2) + "\n")
            print(f"wrote {args.json}")
        return 0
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
            f"({share}); of those {s['none_found_with_a_path']} have a certified path "
            f"{s['paths_without_a_plan']}, "
            f"{s['no_path']} none: proven {strict_text} of these; "
            f"false claims {s['false_claims']}; check time / plan time median "
            f"{100 * s['time_share_median']:.1f} % (p90 {100 * s['time_share_p90']:.1f} %, "
            f"max {100 * s['time_share_max']:.1f} %); proofs {s['proofs_by_kind']}"
        )
    false_claims = sum(a["false_claims"] for a in arms.values())
    data = {
        "command": command,
        "quick": args.quick,
        "radius": list(RADIUS),
        "budget_factor": factor,
        "processes": args.processes,
        "machine": machine(),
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
