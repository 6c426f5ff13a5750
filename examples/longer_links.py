#!/usr/bin/env python3
"""The paper's arm with every link 20 % longer, planned on the paper's scenario.

Writes each arm's URDF (``paper_arm(scale)``) and plan (result.json, for
``planner replay``) into OUT (default: a temporary folder) and prints
F_penalty and whether the plan passed the dense, certified verification, for
the paper's arm (scale 1.0) and the longer one (scale 1.2).

What it finds: the longer arm has no verified plan.  Its first link (1.44 m)
reaches into the ring of obstacles (grown by the 0.05 m link radius, each
obstacle begins 1.17-1.41 m from the base), so link 1 cannot swing past any of
them, and from the sector it starts in (between obstacles 2 and 1) the other
two links (1.92 m together) cannot reach the goal at (-2, -0.5).  The printed
reason names the contact the best plan found.

Usage:
    python examples/longer_links.py [OUT] [--quick]

``--quick`` halves the search budget (for the tests); about 10 s.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import planner
from planner.model.planar_arm import paper_arm, write_planar_arm
from planner.output.report import result_dict, write_json
from planner.task.scenario import scenario_from_dict
from planner.task.verification import violations


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", nargs="?", type=Path, help="output folder (default: a temp dir)")
    parser.add_argument("--quick", action="store_true", help="half the search budget")
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="longer_links-"))

    verified = {}
    for scale in (1.0, 1.2):
        # The paper's arm (1.2/0.9/0.7 m) with its lengths scaled; same masses and
        # torque limits.  No <collision> cylinders: the links are the scenario's
        # capsules of radius robot.link_radius.
        arm = dataclasses.replace(paper_arm(scale), collision_radius=None)
        folder = out / f"scale{scale:.1f}"
        urdf = write_planar_arm(arm, folder / "planar3r.urdf")

        # The paper's scenario (start pose, goal, four obstacles) with this URDF.
        data = planner.load_scenario().to_dict()
        data["robot"]["urdf"] = urdf.name  # relative to base_dir
        if args.quick:
            data["ga"]["generations"] = 100
        scenario = scenario_from_dict(data, base_dir=str(folder))

        result = planner.plan(scenario, seed=0)
        write_json(result_dict(result), folder / "result.json")
        ev = result.evaluation
        why = "" if result.feasible else " (" + "; ".join(violations(result.verification)) + ")"
        print(
            f"scale {scale:.1f}: links {' / '.join(f'{x:.2f}' for x in arm.lengths)} m, "
            f"F_penalty {ev.penalty:.3f}, t_total {ev.t_total:.3f} s, "
            f"verified {result.feasible}{why}"
        )
        verified[scale] = result.feasible
    print(f"wrote {out}")
    return 0 if verified[1.0] else 1  # the paper's own arm must plan


if __name__ == "__main__":
    raise SystemExit(main())
