#!/usr/bin/env python3
"""Sweep the payload at the paper's arm's tip: 0.6 (the paper's) to 3 kg in 5 steps.

For each tip mass of link 3 it writes the arm's URDF into OUT (default: a
temporary folder), plans on the paper's scenario and prints a table: mass,
F_penalty, whether the plan passed the dense, certified verification, and if
not, why.  The torque limits (50/30/10 N·m) decide: at the start pose the last
link is 40 degrees above horizontal, where a mass m at its 0.7 m length needs
m * 9.81 * 0.7 * cos(40 deg) = 5.3 m N·m from joint 3 just to stay put, and
joint 1 carries the payload on the whole 2.8 m arm.  The paper's 0.6 kg and
1.2 kg plan and verify; from 1.8 kg on, the best plan found breaks joint 1's
limit (and the heaviest ones touch an obstacle too).

Usage:
    python examples/tip_mass_sweep.py [OUT] [--quick]

``--quick`` halves the search budget (for the tests); about 10 s in all.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import numpy as np

import planner
from planner.model.planar_arm import paper_arm, write_planar_arm
from planner.task.scenario import scenario_from_dict
from planner.task.verification import violations


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", nargs="?", type=Path, help="output folder (default: a temp dir)")
    parser.add_argument("--quick", action="store_true", help="half the search budget")
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="tip_mass_sweep-"))

    base = planner.load_scenario().to_dict()  # the paper's scenario
    if args.quick:
        base["ga"]["generations"] = 100
    paper = dataclasses.replace(paper_arm(), collision_radius=None)  # links: the capsules

    print(f"{'tip mass [kg]':>13}  {'F_penalty':>9}  {'max |tau3| [N·m]':>16}  verified")
    verified = []
    for mass in np.linspace(0.6, 3.0, 5):
        arm = dataclasses.replace(paper, tip_masses=(*paper.tip_masses[:2], float(mass)))
        urdf = write_planar_arm(arm, out / f"planar3r_tip{mass:.1f}kg.urdf")
        data = {**base, "robot": {**base["robot"], "urdf": urdf.name}}
        result = planner.plan(scenario_from_dict(data, base_dir=str(out)), seed=0)
        ev = result.evaluation
        why = "" if result.feasible else "  (" + "; ".join(violations(result.verification)) + ")"
        print(
            f"{mass:13.1f}  {ev.penalty:9.3f}  {ev.max_abs_torque[2]:16.2f}  "
            f"{result.feasible}{why}"
        )
        verified.append((mass, result.feasible))
    ok = [m for m, f in verified if f]
    print(f"heaviest tip mass with a verified plan: {max(ok):.1f} kg" if ok else "none verified")
    return 0 if verified[0][1] else 1  # the paper's own payload must plan


if __name__ == "__main__":
    raise SystemExit(main())
