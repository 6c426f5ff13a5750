#!/usr/bin/env python3
"""Compare the retimed plans with optimal control (Crocoddyl Box-FDDP), on the paper's score.

For each seed, on the paper's scenario (or ``--scenario``, a planar one):

1. the package's plan with ``trajectory.retime = "toppra"`` (``planner.plan``),
   its path first refined with ``--refine-paths N`` (``trajectory.refine_paths``);
2. optimal control warm-started from that plan: Crocoddyl's Box-FDDP under
   the torque limits, obstacles as barriers on spheres along the links, for
   each duration of ``--durations`` (scripts/optimal_control_baseline.py,
   run by ``--oc-python``: an environment of its own with pin 4.0.0 and
   crocoddyl 3.2.1, see that script);
3. every optimal-control answer made a trajectory of the package (one
   quintic Hermite segment per interval, matching the solver's q, q̇ and
   the accelerations of its controls at both ends) and scored like every
   plan: F_penalty at the plan's density, the dense, certified verification
   (collisions, torque and joint limits, the goal, rest), the torque rate;
   the best verified answer over the durations is the baseline's plan.

Reports, per seed and as medians: F_penalty, T, the maximum torque rate and
the time of each, as Markdown (``compare_oc.md``) and JSON
(``compare_oc.json``).

Usage:
    python scripts/compare_optimal_control.py --oc-python .venv-oc/bin/python --out docs
    python scripts/compare_optimal_control.py --seeds 1 --durations 1.1,1.2   # quick
    python scripts/compare_optimal_control.py --scenario builtin:planar5r.toml --refine-paths 1200
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

SCRIPTS = Path(__file__).resolve().parent
#: Durations [s] of the fixed-time problems (the retimed plans take about 1.15 s).
DURATIONS = tuple(round(1.0 + 0.02 * k, 2) for k in range(13))


def job_of(plan: Any, durations: list[float], intervals: int, iterations: int) -> dict[str, Any]:
    """The optimal-control job of a planar plan: arm, limits, obstacles, warm start."""
    import planner
    from planner.model.robot import to_model_point

    sc = plan.scenario
    problem = planner.build_problem(sc)
    traj = plan.trajectory
    samples = traj.sample(max(1, 2000 // traj.durations.shape[1]))
    total = float(traj.total_time[0])
    w = sc.weights
    return {
        "urdf": str(sc.urdf_path()),
        "ee_frame": problem.robot.model.frames[problem.robot.ee_frame_id].name,
        "link_radius": sc.robot.link_radius,
        "clearance": 0.02,
        "sphere_spacing": 0.025,
        "torque_limits": problem.robot.torque_limits.tolist(),
        "torque_margin": 0.005,
        "q_start": problem.q_start.tolist(),
        "q_goal": traj.at(np.array([total])).q[0, 0].tolist(),
        "obstacles": [
            (to_model_point(np.asarray(o.center, dtype=float)).tolist(), o.radius)
            for o in sc.obstacles
        ],
        "eps": 1e-4,
        "weights": {
            "joint": w.joint_distance,
            "path": w.path_length,
            "effort": 1e-5,
            "obstacle": 1e4,
            "goal": 1e5,
        },
        "intervals": intervals,
        "iterations": iterations,
        "durations": durations,
        "warm_start": {
            "duration": total,
            "fraction": (samples.t[0] / total).tolist(),
            "q": samples.q[0].tolist(),
            "qd": samples.qd[0].tolist(),
            "qdd": samples.qdd[0].tolist(),
        },
    }


def score(plan: Any, solve: dict[str, Any]) -> dict[str, Any]:
    """An optimal-control answer as a trajectory of the package, scored and verified."""
    import planner
    from planner.planning import matching_density
    from planner.task.objective import evaluate_trajectory
    from planner.task.retiming import hermite_segments
    from planner.task.smoothness import torque_smoothness
    from planner.task.verification import verify_trajectory, violations

    sc = plan.scenario
    problem = planner.build_problem(sc)
    traj = hermite_segments(
        np.asarray(solve["times"]),
        np.asarray(solve["q"]),
        np.asarray(solve["qd"]),
        np.asarray(solve["qdd_start"]),
        np.asarray(solve["qdd_end"]),
    )
    spec = sc.trajectory
    dense = matching_density(sc, traj, spec.samples_per_segment * spec.verify_factor)
    check = verify_trajectory(problem, traj, dense)
    e = evaluate_trajectory(problem, traj, matching_density(sc, traj, spec.samples_per_segment))
    return {
        "duration": solve["duration"],
        "verified": bool(check.passed),
        "violations": violations(check),
        "penalty": float(e.penalty[0]),
        "f_theta": float(e.f_theta[0]),
        "f_traj": float(e.f_traj[0]),
        "max_torque_rate": torque_smoothness(problem, traj, dense).max_rate,
        "solver_seconds": solve["seconds"],
        "converged": solve["converged"],
        "iterations": solve["iterations"],
    }


def run(seed: int, args: argparse.Namespace) -> dict[str, Any]:
    """One seed: the retimed plan, optimal control from it, both scored."""
    import planner
    from planner.task.smoothness import torque_smoothness

    sc = planner.load_scenario(args.scenario)
    spec = dataclasses.replace(sc.trajectory, retime="toppra", refine_paths=args.refine_paths)
    sc = sc.replace(trajectory=spec)
    t0 = time.perf_counter()
    plan = planner.plan(sc, seed=seed)
    plan_seconds = time.perf_counter() - t0
    problem = planner.build_problem(sc)
    row: dict[str, Any] = {
        "seed": seed,
        "plan": {
            "verified": bool(plan.feasible),
            "retimed": plan.retimed,
            "penalty": plan.evaluation.penalty,
            "t_total": plan.evaluation.t_total,
            "f_theta": plan.evaluation.f_theta,
            "f_traj": plan.evaluation.f_traj,
            "max_torque_rate": torque_smoothness(
                problem, plan.trajectory, plan.dense_samples_per_segment
            ).max_rate,
            "seconds": plan_seconds,
        },
    }
    job = job_of(plan, list(args.durations), args.intervals, args.iterations)
    with tempfile.TemporaryDirectory(prefix="oc-") as tmp:
        job_path, out_path = Path(tmp) / "job.json", Path(tmp) / "out.json"
        job_path.write_text(json.dumps(job))
        t0 = time.perf_counter()
        done = subprocess.run(
            [args.oc_python, str(SCRIPTS / "optimal_control_baseline.py"), job_path, out_path],
            capture_output=True,
            text=True,
        )
        oc_seconds = time.perf_counter() - t0
        if done.returncode != 0:
            row["oc"] = {"error": done.stderr.strip()[-2000:] or f"exit {done.returncode}"}
            return row
        solves = json.loads(out_path.read_text())["solves"]
    scored = [score(plan, s) for s in solves]
    verified = [s for s in scored if s["verified"]]
    best = min(verified, key=lambda s: s["penalty"]) if verified else None
    row["oc"] = {
        "solves": scored,
        "best": best,
        "seconds": oc_seconds,
        "verified_share": len(verified) / len(scored),
    }
    return row


def markdown(rows: list[dict[str, Any]], meta: dict[str, Any]) -> str:
    """The comparison as Markdown."""

    def med(values: list[float]) -> str:
        return f"{statistics.median(values):.3f}" if values else "—"

    plans = [r["plan"] for r in rows]
    best = [r["oc"]["best"] for r in rows if r["oc"].get("best")]
    lines = [
        f"Made by `{meta['command']}` ({meta['machine']}, {meta['total_seconds'] / 60:.1f} min).",
        "",
        "| method | verified | median F_penalty | median T [s] | median max torque rate "
        "[N·m/s] | median time per run [s] |",
        "|---|---|---|---|---|---|",
        f"| package, {meta['method']} | {sum(p['verified'] for p in plans)} / "
        f"{len(plans)} | {med([p['penalty'] for p in plans])} "
        f"| {med([p['t_total'] for p in plans])} "
        f"| {med([p['max_torque_rate'] for p in plans])} "
        f"| {med([p['seconds'] for p in plans])} |",
        f"| optimal control (Box-FDDP, warm-started from it; best verified of "
        f"{len(meta['durations'])} durations) | {len(best)} / {len(rows)} "
        f"| {med([b['penalty'] for b in best])} | {med([b['duration'] for b in best])} "
        f"| {med([b['max_torque_rate'] for b in best])} "
        f"| {med([r['oc']['seconds'] for r in rows if 'seconds' in r['oc']])} |",
        "",
        "| seed | package plan F (T) | optimal control F (T) | its solves verified |",
        "|---|---|---|---|",
    ]
    for r in rows:
        p, oc = r["plan"], r["oc"]
        b = oc.get("best")
        ocs = f"{b['penalty']:.3f} ({b['duration']:.2f} s)" if b else oc.get("error", "none")[:80]
        share = f"{100 * oc['verified_share']:.0f} %" if "verified_share" in oc else "—"
        lines.append(
            f"| {r['seed']} | {p['penalty']:.3f} ({p['t_total']:.3f} s) | {ocs} | {share} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=5, help="seeds 0 .. N-1")
    parser.add_argument(
        "--oc-python", default=".venv-oc/bin/python", help="python of the Crocoddyl environment"
    )
    parser.add_argument(
        "--durations",
        type=lambda s: tuple(float(x) for x in s.split(",")),
        default=DURATIONS,
        help="comma-separated durations [s] of the fixed-time problems",
    )
    parser.add_argument("--intervals", type=int, default=100, help="shooting intervals")
    parser.add_argument("--iterations", type=int, default=200, help="Box-FDDP iterations")
    parser.add_argument("--out", type=Path, default=None, help="write compare_oc.md/.json here")
    parser.add_argument(
        "--scenario", default=None, help="a planar scenario file (default: the paper's)"
    )
    parser.add_argument(
        "--refine-paths",
        type=int,
        default=0,
        metavar="N",
        help="refine the plan's path first (trajectory.refine_paths; default 0: none)",
    )
    args = parser.parse_args(argv)
    if not Path(args.oc_python).exists():
        parser.error(f"--oc-python {args.oc_python} does not exist (see the docstring)")
    os.environ.setdefault("PLANNER_NUM_THREADS", "1")
    t0 = time.perf_counter()
    rows = [run(seed, args) for seed in range(args.seeds)]
    meta = {
        "command": "python scripts/compare_optimal_control.py " + " ".join(argv or sys.argv[1:]),
        "machine": f"{os.cpu_count()} CPUs, {platform.platform()}",
        "durations": list(args.durations),
        "intervals": args.intervals,
        "iterations": args.iterations,
        "total_seconds": time.perf_counter() - t0,
        "scenario": args.scenario or "builtin:paper.toml",
        "method": (
            f"retimed and refined (`--retime toppra --refine-paths {args.refine_paths}`)"
            if args.refine_paths
            else "retimed (`--retime toppra`)"
        ),
    }
    text = markdown(rows, meta)
    print(text)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "compare_oc.md").write_text(text)
        data = {"meta": meta, "rows": rows}
        (args.out / "compare_oc.json").write_text(json.dumps(data, indent=1) + "\n")
        print(f"wrote {args.out / 'compare_oc.md'}, {args.out / 'compare_oc.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
