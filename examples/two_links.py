#!/usr/bin/env python3
"""A 2R planar arm: no posture genes, the goal fixes the final configuration.

A two-link arm reaches a goal position in exactly two configurations (the
elbow branches; ``robot.elbow`` picks one), so its chromosome is only the via
point and the segment times: 2 m n + m + 1 = 7 genes for one via point.  Its
URDF is written into OUT (default: a temporary folder) with
``write_planar_arm``; the scenario is the paper's (four obstacles, the paper's
goal) with the start as a joint configuration.  A short first link (1.0 m)
keeps the elbow inside the ring of obstacles, which the long second link
(1.6 m) swings past.

Usage:
    python examples/two_links.py [OUT] [--quick]

``--quick`` halves the search budget (for the tests); a few seconds.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import planner
from planner.model.planar_arm import PlanarArm, write_planar_arm
from planner.output.report import result_dict, write_json
from planner.task.scenario import scenario_from_dict


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", nargs="?", type=Path, help="output folder (default: a temp dir)")
    parser.add_argument("--quick", action="store_true", help="half the search budget")
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="two_links-"))

    arm = PlanarArm(
        lengths=(1.0, 1.6),  # [m], reach 2.6 m
        tip_masses=(1.2, 0.8),  # [kg]
        efforts=(80.0, 30.0),  # [N·m]
        collision_radius=None,  # links: the scenario's capsules (robot.link_radius)
    )
    urdf = write_planar_arm(arm, out / "planar2r.urdf")

    data = planner.load_scenario().to_dict()  # the paper's obstacles and goal (-2, -0.5)
    data["robot"]["urdf"] = urdf.name  # relative to base_dir
    data["start"] = {"configuration": [1.2, 0.6]}  # [rad]; E at (0.25, 2.67) m
    if args.quick:
        data["ga"]["generations"] = 100
    scenario = scenario_from_dict(data, base_dir=str(out))

    problem = planner.build_problem(scenario)
    result = planner.plan(problem, seed=0)
    write_json(result_dict(result), out / "result.json")
    ev = result.evaluation
    print(f"genes: {' '.join(problem.chromosome.names)}")
    print(
        f"F_penalty {ev.penalty:.3f}, t_total {ev.t_total:.3f} s, max |torque| "
        f"{' '.join(f'{t:.1f}' for t in ev.max_abs_torque)} N·m, verified {result.feasible}"
    )
    print(
        "min clearance per obstacle [m]: "
        + ", ".join(f"{c:.3f}" for c in result.verification.min_clearance)
    )
    print(f"wrote {out / 'result.json'}")
    return 0 if result.feasible else 1


if __name__ == "__main__":
    raise SystemExit(main())
