"""The ``planner`` command: plan, check, replay, scenario, sweep, sweep-report.

Exit status: 0 a plan was found and passed the dense verification; 1 the run
finished but its plan failed verification (no feasible plan found), or the
feasibility check proved before the search that no plan exists; 2 bad
input (the message names the problem; ``--debug`` shows the traceback); 130
interrupted (Ctrl-C or SIGTERM; every file is written atomically, and the
message lists the ones this run completed).
``planner replay`` exits 0 when its file is written or its viewer is stopped
with Ctrl-C, 2 on a bad result file.  ``planner check`` exits 0 feasible, 1
infeasible, 3 unknown.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from planner.exceptions import PlannerError, ResultError

if TYPE_CHECKING:
    from planner.output.replay import LoadedResult
    from planner.planning import Plan
    from planner.search import GenerationStats
    from planner.sweep.database import ResultsDB
    from planner.sweep.spec import SweepSpec
    from planner.task.feasibility import Feasibility
    from planner.task.problem import Problem

__all__ = ["build_parser", "main"]

EXIT_OK = 0
EXIT_INFEASIBLE = 1
EXIT_BAD_INPUT = 2
EXIT_UNKNOWN = 3
EXIT_INTERRUPTED = 130


def _at_least(lowest: int) -> Callable[[str], int]:
    """argparse type: an integer >= ``lowest``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if value < lowest:
            raise argparse.ArgumentTypeError(f"must be >= {lowest}, got {value}")
        return value

    return parse


#: argparse types: a seed (an integer >= 0), a count (an integer >= 1).
_seed, _count = _at_least(0), _at_least(1)


def _speed(text: str) -> float:
    """argparse type: a finite playback speed factor > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text}")
    return value


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Every option's default in its help, descriptions and epilogs as written.

    A help string that states its default itself (``(default: ...)``, for a
    default of None that means "take the scenario's value") is left alone.
    """

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.help and "(default: " in action.help:
            return action.help
        return super()._get_help_string(action)


_EXIT_STATUS = """\
exit status: 0 a plan passed the dense verification; 1 the run finished but no
plan passed (result.json says which constraint breaks), or the check before
the search proved that none exists (result.json holds the proof); 2 bad input
(one line on stderr; --debug shows the traceback); 130 interrupted (Ctrl-C or
SIGTERM)."""

_ENVIRONMENT = """\
environment: PLANNER_NUM_THREADS threads (default: the CPUs this process may
use; results do not depend on it); PLANNER_BACKEND auto, general or planar
(default: auto, the compiled planar path where it applies)."""


_PLAN_DESCRIPTION = """\
Plan a motion: build the problem, check that a plan can exist ('planner check'
without its search: when a proof shows none does, say why, write result.json
and check.png, and stop), run the search (with a progress bar), re-check the
best plans densely (certified between samples), with --retime toppra retime
the plan time-optimally and re-check it, print Tables 1 and 2, and write
result.json, timing.json and Figures 6-13 to --out."""

_CHECK_DESCRIPTION = """\
Check whether a plan can exist, before searching: look for a proof that none
does (statics at the start and the goal, the first joint's blocked arcs, the
blocked cells of the first joints' angles), and when there is none, run the
search (unless --no-search). The answer is "infeasible" (with the proof in
words, in check.json and in check.png), "feasible" (the search found a plan
that passed the dense verification) or "unknown"."""

_CHECK_EXIT_STATUS = """\
exit status: 0 feasible; 1 infeasible (proven); 3 unknown; 2 bad input (one
line on stderr); 130 interrupted (Ctrl-C or SIGTERM)."""

_REPLAY_DESCRIPTION = """\
Replay a plan: a live meshcat viewer on localhost (Ctrl-C quits), or with
--html one self-contained HTML file that plays offline; open it with
?t=SECONDS to show that moment, paused."""

_REPLAY_EXIT_STATUS = """\
exit status: 0 the file is written, or the viewer stopped with Ctrl-C; 2 bad
input (an unreadable or invalid result file, an unwritable --html)."""

_SWEEP_DESCRIPTION = """\
Run a sweep: every scenario variant of SPEC.toml (its scenarios x [grid]
values x [[variants]]) with every optimizer and seed, one plan per task, on a
Dask cluster (a local one of --workers processes by default, or --scheduler's).
Each result is a row of the SQLite file --db, written as it arrives; a rerun
of the same spec skips the rows already done. Spec format: docs/sweeps.md."""

_SWEEP_EXIT_STATUS = """\
exit status: 0 every task ran (its plan feasible or not); 1 some tasks failed
(their rows hold the error); 2 a bad spec or option (one line naming the key);
130 interrupted (Ctrl-C or SIGTERM: the rows received are kept; rerun to resume)."""

_SWEEP_REPORT_DESCRIPTION = """\
Summarize a sweep database: per scenario variant and optimizer, the share of
verified plans, the median and IQR of F_penalty (a run without a verified plan
counts as +inf), the best, and the time per run; with --out also report.md,
report.json and plots (box plots per cell, F_penalty against each grid key,
the median convergence curve)."""

_SCENARIO_DESCRIPTION = """\
Print a packaged scenario as TOML, with its comments: copy it, edit it, plan
it with 'planner plan --scenario FILE' (a packaged one as it is: --scenario
builtin:NAME.toml). Every key, its unit, default and bounds: docs/scenario.md."""


def _scenario_and_seed(parser: argparse.ArgumentParser) -> None:
    """The ``--scenario FILE`` and ``--seed N`` options of ``plan`` and ``check``."""
    from planner.task.scenario import BUILTIN_PREFIX

    parser.add_argument(
        "--scenario",
        type=Path,
        default=Path(BUILTIN_PREFIX + "paper.toml"),
        metavar="FILE",
        help="scenario TOML file, or builtin:NAME.toml for a packaged one",
    )
    parser.add_argument(
        "--seed",
        type=_seed,
        default=None,
        metavar="N",
        help="search seed, an integer >= 0 (default: the scenario's ga.seed)",
    )


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``planner`` command.

    Every option has a help string, and the help shows its default
    (:class:`argparse.ArgumentDefaultsHelpFormatter`); tests/test_cli.py holds it so.
    """
    from planner.task.scenario import RETIME_METHODS, builtin_scenario_names

    parser = argparse.ArgumentParser(
        prog="planner",
        description="GA motion planning for robot arms (Pinocchio + Coal + meshcat).\n"
        "'planner COMMAND --help' shows a command's options.",
        epilog=_EXIT_STATUS + "\n\n" + _ENVIRONMENT,
        formatter_class=_HelpFormatter,
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser(
        "plan",
        help="plan a motion and write result.json and figures",
        description=_PLAN_DESCRIPTION,
        epilog=_EXIT_STATUS + "\n\n" + _ENVIRONMENT,
        formatter_class=_HelpFormatter,
    )
    _scenario_and_seed(p)
    p.add_argument(
        "--out",
        type=Path,
        default=Path("planner-out"),
        metavar="DIR",
        help="output folder, made if missing",
    )
    p.add_argument(
        "--population",
        type=int,
        default=None,
        metavar="N",
        help="individuals per generation (default: the scenario's ga.population)",
    )
    p.add_argument(
        "--generations",
        type=int,
        default=None,
        metavar="N",
        help="populations evaluated (default: the scenario's ga.generations)",
    )
    p.add_argument(
        "--optimizer",
        default=None,
        metavar="NAME",
        help="default, paper (the paper's GA as printed), cmaes or de "
        "(default: the scenario's ga.optimizer)",
    )
    p.add_argument(
        "--retime",
        choices=RETIME_METHODS,
        default=None,
        help="retime the verified plan time-optimally under the torque (and velocity) "
        "limits: toppra (TOPP-RA, docs/retiming.md), or none "
        "(default: the scenario's trajectory.retime, none unless it says so)",
    )
    p.add_argument(
        "--refine-paths",
        type=int,
        default=None,
        metavar="N",
        help="with --retime toppra: estimate N candidate paths moved from the plan's "
        "and retime the best, kept when it verifies and scores lower "
        "(docs/retiming.md; 1200 add about 0.4 s on the paper's scenario; default: the "
        "scenario's trajectory.refine_paths, 0 = none)",
    )
    p.add_argument(
        "--max-torque-rate",
        type=float,
        default=None,
        metavar="N_M_PER_S",
        help="bound every joint's torque rate |dtau/dt| [N·m/s]: the search, the "
        "retiming and the verification keep it (default: the scenario's "
        "constraints.max_torque_rate, none unless it says so)",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument(
        "--no-check",
        action="store_true",
        help="skip the feasibility check before the search ('planner check')",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar and no tables")
    p.add_argument(
        "--view",
        action="store_true",
        help="replay the plan in a live meshcat viewer afterwards (Ctrl-C quits)",
    )
    p.add_argument(
        "--html",
        type=Path,
        default=None,
        metavar="FILE",
        help="also write the replay as one self-contained HTML file (default: none)",
    )

    c = sub.add_parser(
        "check",
        help="prove that no plan exists, or find one: infeasible, feasible or unknown",
        description=_CHECK_DESCRIPTION,
        epilog=_CHECK_EXIT_STATUS + "\n\n" + _ENVIRONMENT,
        formatter_class=_HelpFormatter,
    )
    _scenario_and_seed(c)
    c.add_argument(
        "--no-search",
        action="store_true",
        help="only the proofs: without one the answer is 'unknown'",
    )
    c.add_argument(
        "--budget",
        type=_count,
        default=None,
        metavar="N",
        help="most configurations the proofs may query distances at (default: "
        "planner.task.feasibility.DEFAULT_BUDGET)",
    )
    c.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help="write check.json and check.png here (default: print only)",
    )

    r = sub.add_parser(
        "replay",
        help="replay a result.json in a meshcat viewer, live or as one HTML file",
        description=_REPLAY_DESCRIPTION,
        epilog=_REPLAY_EXIT_STATUS,
        formatter_class=_HelpFormatter,
    )
    r.add_argument("result", type=Path, help="result.json written by 'planner plan'")
    r.add_argument(
        "--speed",
        type=_speed,
        default=1.0,
        metavar="FACTOR",
        help="playback speed, 1 = real time",
    )
    r.add_argument("--loop", action="store_true", help="repeat the motion forever")
    r.add_argument(
        "--html",
        type=Path,
        default=None,
        metavar="FILE",
        help="write one self-contained HTML file instead of serving (default: none, serve)",
    )
    r.add_argument(
        "--no-wait",
        action="store_true",
        help="start playing at once, without waiting for a browser to connect",
    )

    w = sub.add_parser(
        "sweep",
        help="run a sweep of plans on Dask into an SQLite database",
        description=_SWEEP_DESCRIPTION,
        epilog=_SWEEP_EXIT_STATUS + "\n\n" + _ENVIRONMENT,
        formatter_class=_HelpFormatter,
    )
    w.add_argument("spec", type=Path, help="the sweep spec (TOML)")
    w.add_argument(
        "--db",
        type=Path,
        required=True,
        metavar="FILE",
        help="the results database, an SQLite file: created if new, resumed if not "
        "(default: none, required)",
    )
    where = w.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=_count,
        default=None,
        metavar="N",
        help="worker processes of the local cluster (default: one per core)",
    )
    where.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="an existing Dask scheduler, e.g. tcp://host:8786 (default: a local cluster)",
    )
    w.add_argument("-q", "--quiet", action="store_true", help="no progress bar")

    wr = sub.add_parser(
        "sweep-report",
        help="summarize a sweep database: a table, and with --out plots",
        description=_SWEEP_REPORT_DESCRIPTION,
        formatter_class=_HelpFormatter,
    )
    wr.add_argument("db", type=Path, help="the results database of 'planner sweep'")
    wr.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help="write report.md, report.json and the plots here (default: print only)",
    )

    names = [n.removesuffix(".toml") for n in builtin_scenario_names()]
    s = sub.add_parser(
        "scenario",
        help="print a packaged scenario (the paper's) as TOML",
        description=_SCENARIO_DESCRIPTION,
        formatter_class=_HelpFormatter,
    )
    s.add_argument(
        "name",
        nargs="?",
        default="paper",
        help=f"packaged scenario: {', '.join(names)}",
    )
    return parser


def _processes() -> int:
    """Processes the first run's compile and the figures may use: 2 where this
    process may use 2 threads or more (``PLANNER_NUM_THREADS``, the CPUs), else 1."""
    from planner.parallel import default_num_threads

    return 2 if default_num_threads() > 1 else 1


def _cmd_plan(args: argparse.Namespace) -> int:
    # light imports only until the input is checked: a bad path or scenario fails
    # fast, without loading numba, Pinocchio, matplotlib or meshcat
    from planner.files import check_output_file, check_output_folder
    from planner.task.scenario import load_scenario

    # settings and outputs first: nothing long runs for a plan that could not be saved
    check_output_folder(args.out)
    if args.html is not None:
        check_output_file(args.html)
    scenario = load_scenario(args.scenario)
    overrides = {}
    if args.population is not None:
        overrides["population"] = args.population
    if args.generations is not None:
        overrides["generations"] = args.generations
    if args.optimizer is not None:
        overrides["optimizer"] = args.optimizer
    if overrides:
        scenario = scenario.replace(ga=dataclasses.replace(scenario.ga, **overrides))
    if args.retime is not None or args.refine_paths is not None:
        retime = scenario.trajectory.retime if args.retime is None else args.retime
        refine = (
            scenario.trajectory.refine_paths if args.refine_paths is None else args.refine_paths
        )
        if args.retime == "none" and args.refine_paths is None:
            refine = 0  # no retiming, so nothing to refine
        sampling = dataclasses.replace(scenario.trajectory, retime=retime, refine_paths=refine)
        scenario = scenario.replace(trajectory=sampling)
    if args.max_torque_rate is not None:
        bounded = dataclasses.replace(scenario.constraints, max_torque_rate=args.max_torque_rate)
        scenario = scenario.replace(constraints=bounded)

    from planner.search.backend import requested_backend

    requested_backend()  # PLANNER_BACKEND, if set, names a backend

    from tqdm import tqdm

    from planner.output.report import format_tables, retiming_text
    from planner.planar import kernels
    from planner.planning import check_retime_method, plan
    from planner.search.evaluator import general_kernels_cached
    from planner.task.problem import build_problem
    from planner.task.verification import violations

    check_retime_method(scenario)  # toppra installed, before the compile and the search
    if not kernels.cached():  # a first run: compile on two cores at once where there are two
        if not args.quiet:
            print(
                "planner: compiling the kernels for this machine (once, 10-40 s) ...",
                file=sys.stderr,
            )
        kernels.compile_kernels(processes=_processes())
    bar = tqdm(
        total=scenario.ga.generations,
        desc="GA",
        unit="gen",
        file=sys.stderr,
        disable=args.quiet or None,
        leave=False,
    )

    def progress(stats: GenerationStats) -> None:
        bar.update(1)
        pen = stats.best_penalty
        bar.set_postfix_str(f"best F_penalty {pen:.3f}" if pen != float("inf") else "no feasible")

    problem = build_problem(scenario)
    if not args.quiet and not general_kernels_cached(problem):
        bar.clear()
        print(
            "planner: compiling the kernels of this arm's search for this machine "
            "(once, 20-60 s) ...",
            file=sys.stderr,
        )
    if not args.quiet and scenario.trajectory.refine_paths:
        from planner.task.refinement import refinement_kernels_cached

        if not refinement_kernels_cached():
            bar.clear()
            print(
                "planner: the path refinement compiles its kernels for this machine "
                "after the search (once, 10-20 s) ...",
                file=sys.stderr,
            )
    if not args.no_check:
        from planner.task.feasibility import check

        answer = check(problem)
        if answer.infeasible:
            bar.close()
            return _report_infeasible(args, problem, answer)
    try:
        result = plan(problem, seed=args.seed, progress=progress)
    finally:
        bar.close()
    out: Path = args.out
    written: list[Path] = []
    try:
        replay = _write_outputs(args, result, out, written)
    except KeyboardInterrupt:
        saved = ", ".join(str(p) for p in written) if written else "nothing"
        print(f"\nplanner: interrupted; saved: {saved}", file=sys.stderr)
        return EXIT_INTERRUPTED
    if not args.quiet:
        print(format_tables(result))
        print()
    print(
        f"seed {result.seed}: F_penalty {result.evaluation.penalty:.3f}, "
        f"{result.evaluations} evaluations, {result.search_seconds:.2f} s search"
    )
    if result.retiming is not None:
        line = f"{retiming_text(result.retiming)} ({result.retiming.seconds:.2f} s)"
        if result.retimed:
            print(line)
        else:  # the search's plan stands: say why, where warnings go
            print("planner: " + line, file=sys.stderr)
    print("wrote " + ", ".join(str(p) for p in written))
    status = EXIT_OK
    if not result.feasible:
        print(
            "no plan passed the dense verification: "
            + "; ".join(violations(result.verification))
            + " (see result.json 'verification')",
            file=sys.stderr,
        )
        status = EXIT_INFEASIBLE
    if args.view and replay is not None:
        _view(replay, speed=1.0, loop=False, wait=True)
    return status


def _report_infeasible(args: argparse.Namespace, problem: Problem, answer: Feasibility) -> int:
    """``planner plan`` when the check proved that no plan exists: say why, write, exit 1."""
    from planner.output.report import infeasible_dict, write_json

    out: Path = args.out
    written: list[Path] = []
    try:
        out.mkdir(parents=True, exist_ok=True)
        seed = problem.scenario.ga.seed if args.seed is None else args.seed
        written.append(write_json(infeasible_dict(problem, answer, seed), out / "result.json"))
        if not args.no_figures:
            from planner.output.check_figure import write_check_figure

            written.append(write_check_figure(problem, answer, out / "check.png"))
    except KeyboardInterrupt:
        saved = ", ".join(str(p) for p in written) if written else "nothing"
        print(f"\nplanner: interrupted; saved: {saved}", file=sys.stderr)
        return EXIT_INTERRUPTED
    print("wrote " + ", ".join(str(p) for p in written))
    print(
        f"planner: {answer.words()} No search was run (see result.json 'check').",
        file=sys.stderr,
    )
    if args.html is not None or args.view:
        print("planner: nothing to replay: no plan exists", file=sys.stderr)
    return EXIT_INFEASIBLE


def _write_outputs(
    args: argparse.Namespace, result: Plan, out: Path, written: list[Path]
) -> LoadedResult | None:
    """Write result.json, timing.json, the figures and the HTML replay, atomically each.

    Every completed file is appended to ``written`` as soon as it is in place,
    so an interrupted run can say what it saved.  Returns the replay, when
    ``--view`` or ``--html`` asked for one and the plan can be replayed.
    """
    from planner.output.report import result_dict, timing_dict, write_json

    out.mkdir(parents=True, exist_ok=True)
    data = result_dict(result)
    written.append(write_json(data, out / "result.json"))
    written.append(write_json(timing_dict(result), out / "timing.json"))
    if not args.no_figures:
        from planner.output.figures import write_figures

        first = len(written)  # every other figure drawn in a child process, where 2 may run
        write_figures(result, out, processes=_processes(), on_written=written.append)
        written[first:] = sorted(written[first:])  # in figure order (their names sort so)
    replay = None
    if args.html is not None or args.view:
        from planner.output.replay import result_from_dict

        try:
            replay = result_from_dict(data, str(out / "result.json"))
        except ResultError as exc:
            print(f"planner: cannot replay this plan: {exc}", file=sys.stderr)
    if args.html is not None and replay is not None:
        from planner.output.viewer import write_html

        written.append(write_html(replay, args.html))
    return replay


def _view(replay: object, speed: float, loop: bool, wait: bool) -> None:
    """Serve a live replay until Ctrl-C (or SIGTERM); the server is stopped after."""
    import signal

    from planner.output.viewer import serve

    def terminate(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        serve(replay, speed=speed, loop=loop, wait=wait, hold=True)  # type: ignore[arg-type]
    except KeyboardInterrupt:
        print("\nviewer stopped", file=sys.stderr)
    finally:
        signal.signal(signal.SIGTERM, previous)


def _cmd_check(args: argparse.Namespace) -> int:
    from planner.files import check_output_folder
    from planner.task.scenario import load_scenario

    if args.out is not None:
        check_output_folder(args.out)
    scenario = load_scenario(args.scenario)

    from planner.planar import kernels
    from planner.search.evaluator import general_kernels_cached
    from planner.task.feasibility import DEFAULT_BUDGET, check
    from planner.task.problem import build_problem

    if not kernels.cached():
        print(
            "planner: compiling the kernels for this machine (once, 10-40 s) ...", file=sys.stderr
        )
        kernels.compile_kernels(processes=_processes())
    problem = build_problem(scenario)
    if not general_kernels_cached(problem):
        print(
            "planner: compiling the kernels of this arm's search for this machine "
            "(once, 20-60 s) ...",
            file=sys.stderr,
        )
    budget = DEFAULT_BUDGET if args.budget is None else args.budget
    answer = check(problem, budget=budget)
    if not answer.infeasible and not args.no_search:
        print(
            f"planner: no proof of infeasibility ({answer.seconds:.2f} s); "
            "searching for a plan ...",
            file=sys.stderr,
        )
        answer = check(problem, search=True, seed=args.seed, budget=budget)
    print(answer.words())
    if answer.plan is not None:
        p = answer.plan
        state = "passed" if p.feasible else "failed"
        print(
            f"search: seed {p.seed}, F_penalty {p.evaluation.penalty:.3f}, dense verification "
            f"{state}, {p.search_seconds:.2f} s"
        )
    if args.out is not None:
        from planner.output.check_figure import write_check_figure
        from planner.output.report import check_dict, write_json

        args.out.mkdir(parents=True, exist_ok=True)
        written = [write_json(check_dict(problem, answer), args.out / "check.json")]
        written.append(write_check_figure(problem, answer, args.out / "check.png"))
        print("wrote " + ", ".join(str(p) for p in written))
    return {"feasible": EXIT_OK, "infeasible": EXIT_INFEASIBLE}.get(answer.status, EXIT_UNKNOWN)


def _cmd_replay(args: argparse.Namespace) -> int:
    from planner.files import check_output_file

    if args.html is not None:
        check_output_file(args.html)
    try:  # an unreadable file fails before the replay's (heavy) imports
        with open(args.result, "rb"):
            pass
    except OSError as exc:  # the message load_result gives
        raise ResultError(str(args.result), f"cannot be read: {exc.strerror or exc}") from exc

    from planner.output.replay import load_result

    replay = load_result(args.result)
    if args.html is not None:
        from planner.output.viewer import write_html

        path = write_html(replay, args.html, speed=args.speed, loop=args.loop)
        print(
            f"wrote {path} ({replay.duration:.3f} s of motion; open it in a browser, "
            f"add ?t=SECONDS to the URL to show a moment)"
        )
        return EXIT_OK
    _view(replay, speed=args.speed, loop=args.loop, wait=not args.no_wait)
    return EXIT_OK


def _cmd_scenario(args: argparse.Namespace) -> int:
    from planner.task.scenario import BUILTIN_PREFIX, default_scenario_text

    name = args.name.removeprefix(BUILTIN_PREFIX)
    sys.stdout.write(default_scenario_text(name if name.endswith(".toml") else name + ".toml"))
    return EXIT_OK


#: Set once Ctrl-C or SIGTERM arrived: an error raised while unwinding is still an interrupt.
def _cmd_sweep(args: argparse.Namespace) -> int:
    from planner.files import check_output_file
    from planner.sweep.spec import load_spec

    check_output_file(args.db)
    spec = load_spec(args.spec)  # every variant validated before a cluster starts

    import sqlite3

    from planner.sweep.database import ResultsDB

    new = not args.db.exists()
    try:
        db = ResultsDB(args.db)
    except sqlite3.DatabaseError as exc:
        raise ResultError(str(args.db), str(exc)) from exc
    try:
        return _sweep_into(args, spec, db)
    except PlannerError:  # a cluster that cannot be reached, say
        if new and db.count() == 0:  # leave no empty database behind
            db.close()
            for suffix in ("", "-wal", "-shm"):
                Path(f"{args.db}{suffix}").unlink(missing_ok=True)
        raise
    finally:
        db.close()


def _sweep_into(args: argparse.Namespace, spec: SweepSpec, db: ResultsDB) -> int:
    """:func:`_cmd_sweep` once the spec is read and the database open."""
    from tqdm import tqdm

    from planner.planar import kernels
    from planner.sweep.engine import run_sweep

    todo = len({t.key for t in spec.tasks} - db.done())
    if not args.quiet:
        print(
            f"planner: {len(spec.tasks)} tasks, {len(spec.tasks) - todo} already in {args.db}",
            file=sys.stderr,
        )
    if todo and args.scheduler is None and not kernels.cached():
        if not args.quiet:  # once here, not in every worker at once
            print("planner: compiling the kernels (once, 10-40 s) ...", file=sys.stderr)
        kernels.compile_kernels(processes=_processes())
    quiet = args.quiet or None
    bar = tqdm(total=todo, desc="sweep", unit="plan", file=sys.stderr, disable=quiet)

    def progress(ran: int, failed: int, total: int) -> None:
        bar.update(1)
        bar.set_postfix_str(f"failed {failed}")

    try:
        outcome = run_sweep(spec, db, args.workers, args.scheduler, progress)
    finally:
        bar.close()
    print(
        f"sweep: {outcome.ran} ran ({outcome.failed} failed), {outcome.skipped} already done, "
        f"{outcome.total} tasks; {args.db} holds every finished row"
    )
    if outcome.interrupted or _INTERRUPTED:
        left = outcome.total - outcome.skipped - outcome.ran
        print(
            f"\nplanner: interrupted; {outcome.ran} rows written, {left} tasks left: "
            "run the same command again to resume",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    if outcome.failed:
        print(
            f"planner: {outcome.failed} of {outcome.ran} tasks failed: "
            f"'planner sweep-report {args.db}' lists them",
            file=sys.stderr,
        )
        return EXIT_INFEASIBLE
    return EXIT_OK


def _cmd_sweep_report(args: argparse.Namespace) -> int:
    import sqlite3

    from planner.files import check_output_folder

    if args.out is not None:
        check_output_folder(args.out)
    if not args.db.is_file():
        raise ResultError(str(args.db), "no such sweep database")
    from planner.output.sweep_report import sweep_report
    from planner.sweep.database import ResultsDB

    try:
        db = ResultsDB(args.db)
    except sqlite3.DatabaseError as exc:
        raise ResultError(str(args.db), str(exc)) from exc
    with db:
        report = sweep_report(db.rows())
    print(report.text())
    if args.out is not None:
        written = report.write(args.out)
        print("wrote " + ", ".join(str(p) for p in written))
    return EXIT_OK


_INTERRUPTED: list[int] = []


def _sigterm(signum: int, frame: object) -> None:
    _INTERRUPTED.append(signum)
    raise KeyboardInterrupt


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``planner`` command; returns the exit status."""
    import signal

    parser = build_parser()
    args = parser.parse_args(argv)
    commands = {
        "plan": _cmd_plan,
        "check": _cmd_check,
        "replay": _cmd_replay,
        "scenario": _cmd_scenario,
        "sweep": _cmd_sweep,
        "sweep-report": _cmd_sweep_report,
    }
    _INTERRUPTED.clear()
    # SIGTERM ends a run like Ctrl-C; both are noted, so that an error raised while
    # unwinding an interrupt (numba cut off while compiling, say) still counts as one
    previous = {sig: signal.signal(sig, _sigterm) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        return commands[args.command](args)
    except PlannerError as exc:
        if args.debug:
            raise
        print(f"planner: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("\nplanner: interrupted; nothing was written", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception:
        if not _INTERRUPTED or args.debug:
            raise
        print("\nplanner: interrupted; nothing was written", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def run() -> None:
    """The ``planner`` command's entry point: :func:`main`, then exit without teardown.

    Once the command has written and flushed everything, the process exits
    at once (``os._exit``): the interpreter's teardown would add about 0.4 s
    to every command, most of it LLVM's for the loaded kernels, and has
    nothing left to do (the files are complete, the viewer's server stopped).
    """
    import os

    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":  # pragma: no cover
    run()
