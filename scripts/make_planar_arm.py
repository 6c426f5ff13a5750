#!/usr/bin/env python3
"""Write the URDF of a planar n-link arm (planner.model.planar_arm).

Each link carries a point mass at its tip; every joint turns about model -Y
(the package's frame convention, README "Frame convention").  Prints the path
written.  Bad input exits with status 2 and one line on stderr.

Usage:
    python scripts/make_planar_arm.py OUT.urdf --lengths 1.0 0.8 0.6 0.4 \\
        --masses 1 0.8 0.6 0.4 --efforts 60 40 20 10 [--lower -6.28] [--upper 6.28] \\
        [--velocities 100] [--collision-radius R | --no-collision] [--name NAME]
    python scripts/make_planar_arm.py OUT.urdf --paper [--scale S]

Lengths in m, masses in kg, efforts in N·m, limits in rad, velocities in rad/s.
``--lower``, ``--upper`` and ``--velocities`` take one value for every joint or
one per joint.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from planner.model.planar_arm import PlanarArm, paper_arm, write_planar_arm

PROG = "make_planar_arm.py"


class _UsageError(Exception):
    """Bad command-line input: exit status 2, one line on stderr."""


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (no usage block)."""

    def error(self, message: str) -> NoReturn:
        raise _UsageError(message)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog=PROG,
        description="Write the URDF of a planar n-link arm with point masses at the link tips.",
    )
    p.add_argument("out", type=Path, metavar="OUT.urdf", help="output file")
    p.add_argument("--lengths", type=float, nargs="+", metavar="L", help="link lengths [m]")
    p.add_argument("--masses", type=float, nargs="+", metavar="M", help="tip masses [kg]")
    p.add_argument("--efforts", type=float, nargs="+", metavar="E", help="torque limits [N·m]")
    p.add_argument("--lower", type=float, nargs="+", help="lower joint limit(s) [rad]")
    p.add_argument("--upper", type=float, nargs="+", help="upper joint limit(s) [rad]")
    p.add_argument("--velocities", type=float, nargs="+", help="velocity limit(s) [rad/s]")
    collision = p.add_mutually_exclusive_group()
    collision.add_argument(
        "--collision-radius",
        type=float,
        metavar="R",
        help="write <collision> cylinders of radius R [m] (default: none; the scenario's "
        "robot.link_radius capsules are the links)",
    )
    collision.add_argument(
        "--no-collision", action="store_true", help="write no <collision> geometry (the default)"
    )
    p.add_argument("--name", help="robot name (default planar{n}r)")
    p.add_argument(
        "--paper", action="store_true", help="the paper's 3R arm (1.2/0.9/0.7 m, 1.1/0.8/0.6 kg)"
    )
    p.add_argument("--scale", type=float, help="with --paper: factor on the link lengths")
    return p


def _one_or_all(values: list[float] | None) -> tuple[float, ...] | float | None:
    if values is None:
        return None
    return values[0] if len(values) == 1 else tuple(values)


def _arm(args: argparse.Namespace) -> PlanarArm:
    """The arm the arguments describe; ``ValueError`` or ``_UsageError`` if they do not."""
    options: dict[str, Any] = {}
    for field in ("lower", "upper", "velocities"):
        value = _one_or_all(getattr(args, field))
        if value is not None:
            options[field] = value
    if args.no_collision:
        options["collision_radius"] = None
    elif args.collision_radius is not None:
        options["collision_radius"] = args.collision_radius
    if args.name is not None:
        options["name"] = args.name
    if args.paper:
        given = [f"--{f}" for f in ("lengths", "masses", "efforts") if getattr(args, f)]
        if given:
            raise _UsageError(f"--paper sets the arm: do not pass {', '.join(given)}")
        arm = paper_arm(1.0 if args.scale is None else args.scale)
        return dataclasses.replace(arm, **options)
    if args.scale is not None:
        raise _UsageError("--scale needs --paper")
    missing = [f"--{f}" for f in ("lengths", "masses", "efforts") if getattr(args, f) is None]
    if missing:
        raise _UsageError(f"missing {', '.join(missing)} (or pass --paper)")
    return PlanarArm(
        lengths=tuple(args.lengths),
        tip_masses=tuple(args.masses),
        efforts=tuple(args.efforts),
        **options,
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line.

    Args:
        argv: Arguments (default ``sys.argv[1:]``).

    Returns:
        0 when the URDF was written, 2 on bad input (one line on stderr).
    """
    try:
        args = _parser().parse_args(argv)
        if args.out.is_dir():
            raise _UsageError(f"{args.out} is a folder, not a file")
        path = write_planar_arm(_arm(args), args.out)
    except (_UsageError, ValueError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"{PROG}: error: cannot write {args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
