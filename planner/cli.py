"""Command line: ``planner plan``, ``planner scenario``.

Exit status: 0 a plan was found and passed the dense verification; 1 the run
finished but its plan failed verification (no feasible plan found); 2 bad
input (the message names the problem; ``--debug`` shows the traceback).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path

from .exceptions import PlannerError

__all__ = ["main", "build_parser"]

EXIT_OK = 0
EXIT_INFEASIBLE = 1
EXIT_BAD_INPUT = 2


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``planner`` command."""
    parser = argparse.ArgumentParser(
        prog="planner",
        description="GA motion planning for robot arms (Pinocchio + Coal + meshcat).",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("plan", help="plan a motion and write result.json and figures")
    p.add_argument("--scenario", type=Path, default=None,
                   help="scenario TOML (default: the paper's, see 'planner scenario')")
    p.add_argument("--seed", type=int, default=None, help="GA seed (default: ga.seed)")
    p.add_argument("--out", type=Path, default=Path("planner-out"),
                   help="output folder (default: ./planner-out)")
    p.add_argument("--population", type=int, default=None, help="override ga.population")
    p.add_argument("--generations", type=int, default=None, help="override ga.generations")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no tables")

    sub.add_parser("scenario", help="print the paper's scenario as TOML")
    return parser


def _cmd_plan(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from .planning import plan
    from .report import format_tables, result_dict, write_json
    from .scenario import load_scenario

    scenario = load_scenario(args.scenario)
    overrides = {}
    if args.population is not None:
        overrides["population"] = args.population
    if args.generations is not None:
        overrides["generations"] = args.generations
    if overrides:
        ga = dataclasses.replace(scenario.ga, **overrides)
        elitism = min(ga.elitism, ga.population - 1)
        scenario = scenario.replace(ga=dataclasses.replace(ga, elitism=elitism))
    bar = tqdm(total=scenario.ga.generations, desc="GA", unit="gen", file=sys.stderr,
               disable=args.quiet or None, leave=False)

    def progress(stats: object) -> None:
        bar.update(1)
        pen = getattr(stats, "best_penalty")
        bar.set_postfix_str(f"best F_penalty {pen:.3f}" if pen != float("inf") else "no feasible")

    try:
        result = plan(scenario, seed=args.seed, progress=progress)
    finally:
        bar.close()
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    written = [write_json(result_dict(result), out / "result.json")]
    if not args.no_figures:
        from .figures import write_figures

        written += write_figures(result, out)
    if not args.quiet:
        print(format_tables(result))
        print()
    print(f"seed {result.seed}: F_penalty {result.evaluation.penalty:.3f}, "
          f"{result.evaluations} evaluations, {result.search_seconds:.2f} s search")
    print("wrote " + ", ".join(str(p) for p in written))
    if not result.feasible:
        print("no plan passed the dense verification (see result.json 'verification')",
              file=sys.stderr)
        return EXIT_INFEASIBLE
    return EXIT_OK


def _cmd_scenario(args: argparse.Namespace) -> int:
    from .scenario import default_scenario_text

    sys.stdout.write(default_scenario_text())
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``planner`` command; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    commands = {"plan": _cmd_plan, "scenario": _cmd_scenario}
    try:
        return commands[args.command](args)
    except PlannerError as exc:
        if args.debug:
            raise
        print(f"planner: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
