#!/usr/bin/env python3
"""A 4R and a 5R planar arm through the paper's four obstacles.

Each arm's URDF is written with ``write_planar_arm`` into OUT (default: a
temporary folder), a scenario is made from the packaged one (the paper's four
obstacles; the start given as a joint configuration, since a pose does not fix
a redundant arm's), and the plan is checked densely and certified; one line
per arm, and OUT/<arm>/result.json for ``planner replay``.

The goal is a position: the search picks the posture there (genes
``theta1_goal`` .. ``theta{n-3}_goal`` and ``theta_g``).

Usage:
    python examples/four_and_five_links.py [OUT] [--quick]

``--quick`` halves the search budget (for the tests); about 10 s in all.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import planner
from planner.model.planar_arm import PlanarArm, write_planar_arm
from planner.output.report import result_dict, write_json
from planner.task.scenario import scenario_from_dict

# Both reach 2.8 m, as the paper's arm; point masses at the link tips [kg];
# torque limits [N·m] low enough to bind, as joint 3's 10 N·m in the paper.
ARMS = {
    "planar4r": (
        PlanarArm(
            lengths=(0.9, 0.8, 0.6, 0.5),
            tip_masses=(1.0, 0.8, 0.6, 0.5),
            efforts=(60.0, 35.0, 15.0, 8.0),
            collision_radius=None,  # links: the scenario's capsules (robot.link_radius)
        ),
        {"configuration": [1.047, 0.7, 0.2, -0.8]},  # start [rad]
        {"position": [-2.0, -0.5]},  # the paper's goal [m]
    ),
    "planar5r": (
        PlanarArm(  # the arm of models/planar5r.urdf
            lengths=(0.8, 0.65, 0.55, 0.45, 0.35),
            tip_masses=(1.0, 0.8, 0.6, 0.5, 0.4),
            efforts=(60.0, 40.0, 20.0, 12.0, 6.0),
            collision_radius=None,
        ),
        {"configuration": [1.047, 0.6, 0.3, -0.6, -0.6]},
        {"position": [0.3, -2.0]},
    ),
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", nargs="?", type=Path, help="output folder (default: a temp dir)")
    parser.add_argument("--quick", action="store_true", help="half the search budget")
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="four_and_five_links-"))

    status = 0
    for name, (arm, start, goal) in ARMS.items():
        folder = out / name
        urdf = write_planar_arm(arm, folder / f"{name}.urdf")
        # the packaged 5R scenario's obstacles, weights and bounds; this arm, start and goal
        data = planner.load_scenario("builtin:planar5r.toml").to_dict()
        data["robot"]["urdf"] = urdf.name  # relative to base_dir
        data["robot"]["elbow"] = "up" if arm.n == 4 else "down"
        data["start"], data["goal"] = start, goal
        if args.quick:
            data["ga"]["generations"] = 100
        scenario = scenario_from_dict(data, base_dir=str(folder))

        result = planner.plan(scenario, seed=0)
        write_json(result_dict(result), folder / "result.json")
        problem = planner.build_problem(scenario)
        ev = result.evaluation
        print(
            f"{name}: {problem.chromosome.size} genes (posture: "
            f"{' '.join(problem.chromosome.posture_names)}), F_penalty {ev.penalty:.3f}, "
            f"t_total {ev.t_total:.3f} s, max |torque| "
            f"{' '.join(f'{t:.1f}' for t in ev.max_abs_torque)} N·m, "
            f"verified {result.feasible}"
        )
        status |= 0 if result.feasible else 1
    print(f"wrote {out}")
    return status


if __name__ == "__main__":
    raise SystemExit(main())
