"""The command line: exit codes, one-line errors, atomic outputs, byte-identical results."""

from __future__ import annotations

import fcntl
import json
import os
import pty
import re
import select
import signal
import struct
import subprocess
import sys
import termios
from pathlib import Path

import pytest
from waiting import CAP, until

import planner
from planner.cli import main
from planner.output import report

# a reduced budget on a one-obstacle variant of the paper's scenario (feasible plans exist)
EASY = """
[[obstacles]]
center = [-0.4, 1.5]
radius = 0.2
[ga]
population = 12
generations = 6
"""


def _run(args, env=None, **kw):
    full_env = {**os.environ, **(env or {})}
    return subprocess.run(
        [sys.executable, "-m", "planner", *args],
        capture_output=True,
        text=True,
        env=full_env,
        **kw,
    )


@pytest.fixture
def easy(tmp_path):
    path = tmp_path / "easy.toml"
    path.write_text(EASY)
    return path


def test_same_seed_same_bytes_across_runs_and_thread_counts(tmp_path, easy):
    outs = []
    for i, threads in enumerate(["1", "2", "2"]):
        out = tmp_path / f"run{i}"
        r = _run(
            [
                "plan",
                "--scenario",
                str(easy),
                "--seed",
                "3",
                "--out",
                str(out),
                "-q",
                "--no-figures",
            ],
            env={"PLANNER_NUM_THREADS": threads},
        )
        assert r.returncode in (0, 1), r.stderr
        outs.append((out / "result.json").read_bytes())
        assert json.loads((out / "timing.json").read_text())["search_seconds"] > 0
    assert outs[0] == outs[1] == outs[2]
    assert b"search_seconds" not in outs[0]  # timings live apart


def test_bad_input_is_one_line_and_status_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[ga]\npopulaton = 50\n")
    r = _run(["plan", "--scenario", str(bad), "--out", str(tmp_path / "o")])
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1
    assert "ga.populaton" in lines[0] and "population" in lines[0]
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()  # nothing half-written
    r = _run(["--debug", "plan", "--scenario", str(bad)])
    assert r.returncode != 0 and "Traceback" in r.stderr
    binary = tmp_path / "binary.toml"  # not text at all: one line too, no traceback
    binary.write_bytes(b"\xff\xfe[ga]\n")
    r = _run(["plan", "--scenario", str(binary), "--out", str(tmp_path / "o")])
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines() == [r.stderr.strip()] and "not UTF-8" in r.stderr


@pytest.mark.parametrize(
    "args",
    [
        ["plan", "--seed", "-1"],
        ["plan", "--population", "1"],
        ["plan", "--generations", "0"],
        ["plan", "--scenario", "/nonexistent/s.toml"],
        ["replay", "/nonexistent/result.json"],
        ["plan", "--optimizer", "papr"],
    ],
)
def test_bad_arguments_exit_2_without_traceback(args, capsys):
    with pytest.raises(SystemExit) as ex:
        status = main(args)
        raise SystemExit(status)
    assert ex.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.strip()


def test_infeasible_is_status_1_and_says_why(tmp_path):
    # two individuals, one generation: the paper's scenario has no feasible plan there
    out = tmp_path / "o"
    r = _run(
        [
            "plan",
            "--population",
            "2",
            "--generations",
            "1",
            "--seed",
            "0",
            "--out",
            str(out),
            "-q",
            "--no-figures",
        ]
    )
    data = json.loads((out / "result.json").read_text())
    assert data["feasible"] is False
    assert r.returncode == 1
    assert "no plan passed" in r.stderr
    v = data["verification"]
    assert v["passed"] is False
    assert (
        (not v["reachable"])
        or v["first_contact"]
        or v["worst_torque"]
        or (not v["within_joint_limits"])
    )


def test_sigterm_leaves_previous_files_whole(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    previous = b'{"previous": true}\n'
    (out / "result.json").write_bytes(previous)
    # the kernels compiled and cached first (a whole default run, every code path): the
    # signal should land in the search, not in numba's compiler
    planner.plan(planner.load_scenario(), seed=0)
    # stderr on a terminal (120 columns), so that the progress bar shows the search
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))
    proc = subprocess.Popen(
        [sys.executable, "-m", "planner", "plan", "--generations", "1000000", "--out", str(out)],
        stderr=slave,
        stdout=subprocess.PIPE,
        text=True,
    )
    os.close(slave)
    err = b""

    def read() -> bytes:
        if select.select([master], [], [], 0.5)[0]:
            try:
                return os.read(master, 4096)
            except OSError:  # the process closed the terminal
                return b""
        return b""

    def searching() -> bool:
        nonlocal err
        err += read()
        if proc.poll() is not None:
            pytest.fail(f"planner plan ended before its search: {err!r}", pytrace=False)
        return re.search(rb"\| [1-9]\d*/1000000", err) is not None

    try:
        until(searching, "the first generation on the progress bar")
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=CAP)
        while chunk := read():
            err += chunk
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        os.close(master)
    text = err.decode("utf-8", "replace")
    assert proc.returncode == 130, text
    assert "interrupted" in text and "Traceback" not in text
    assert (out / "result.json").read_bytes() == previous
    assert sorted(p.name for p in out.iterdir()) == ["result.json"]  # no temporary left


def test_interrupted_write_keeps_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "result.json"
    path.write_text('{"old": 1}\n')

    def explode(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(report.json, "dumps", explode)  # while the temporary file is open
    with pytest.raises(KeyboardInterrupt):
        report.write_json({"new": 2}, path)
    assert path.read_text() == '{"old": 1}\n'
    assert [p.name for p in tmp_path.iterdir()] == ["result.json"]


def test_written_files_are_world_readable(tmp_path, easy):
    out = tmp_path / "o"
    assert main(["plan", "--scenario", str(easy), "--out", str(out), "-q", "--no-figures"]) in (
        0,
        1,
    )
    mode = (out / "result.json").stat().st_mode & 0o777
    umask = os.umask(0)
    os.umask(umask)
    assert mode == 0o666 & ~umask


def test_exit_codes_are_documented():
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    for code in ("**0**", "**1**", "**2**", "**130**"):
        assert code in readme


def test_violations_name_link_obstacle_joint_and_time():
    import numpy as np

    import planner
    from planner.task.verification import violations

    # the paper's reported plan, rebuilt (REPRODUCTION.md): it collides and
    # exceeds joint 3's torque limit between the paper's samples
    genes = np.array([-0.336, 1.714, 1.048, -0.39629, 0.39352, 0.30168, 1.537, 1.588, 2.545])
    problem = planner.build_problem(planner.load_scenario())
    v = planner.verify(problem, genes)
    text = violations(v)
    c, w = v.first_contact, v.worst_torque
    assert c is not None and w is not None
    assert any(f"link {c.link} touches obstacle {c.obstacle}" in t for t in text)
    assert any(f"joint {w.joint} exceeds its torque limit by" in t for t in text)
    assert w.joint == 3 and w.excess > 0
    assert violations(planner.verify(problem, genes)) == text  # repeatable


# ---------------------------------------------------------------------------
# help: every option, with its default
# ---------------------------------------------------------------------------


def _parsers():
    """The ``planner`` parser and each subcommand's, as (argv prefix, parser)."""
    import argparse

    from planner.cli import build_parser

    parser = build_parser()
    found = [([], parser)]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            found += [([name], sub) for name, sub in action.choices.items()]
    return found


def _help_text(argv, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "100")
    with pytest.raises(SystemExit) as ex:
        main([*argv, "--help"])
    assert ex.value.code == 0
    return " ".join(capsys.readouterr().out.split())  # wrapping undone


@pytest.mark.parametrize("argv", [argv for argv, _ in _parsers()], ids=lambda a: " ".join(a))
def test_help_shows_every_option_with_its_default(argv, capsys, monkeypatch):
    import argparse

    parser = dict((tuple(a), p) for a, p in _parsers())[tuple(argv)]
    text = _help_text(argv, capsys, monkeypatch)
    formatter = parser._get_formatter()
    actions = [
        a
        for a in parser._actions
        if not isinstance(a, argparse._HelpAction | argparse._SubParsersAction)
    ]
    assert actions or argv == [], "a subcommand without options"
    # each action's entry runs from its invocation to the next one's
    starts = []
    for action in actions:
        assert action.help and action.help != argparse.SUPPRESS, f"{action.dest} has no help"
        invocation = formatter._format_action_invocation(action)
        at = text.find(invocation + " ", starts[-1] + 1 if starts else 0)
        assert at >= 0, f"{invocation!r} missing from 'planner {' '.join(argv)} --help'"
        starts.append(at)
    for k, action in enumerate(actions):
        entry = text[starts[k] : starts[k + 1] if k + 1 < len(starts) else len(text)]
        required_positional = not action.option_strings and action.nargs is None
        if required_positional:
            continue  # no default to show
        assert "(default: " in entry, f"{entry!r}: no default shown"
        if action.default is not None:
            assert f"(default: {action.default}" in entry, entry
    for sub in [p for a, p in _parsers() if a]:  # the commands are listed in the main help
        if argv == []:
            assert sub.prog.split()[-1] in text


def test_help_and_early_failures_load_no_heavy_module(tmp_path):
    """``--help`` and the paths that fail on bad input import no numba, matplotlib, meshcat.

    ``planner/__init__.py`` is bypassed (an empty package stands in), so that
    this holds the command line's own imports to it whatever the package imports.
    """
    bad = tmp_path / "bad.toml"
    bad.write_text("[ga]\npopulaton = 50\n")
    cases = [
        ["--help"],
        ["plan", "--help"],
        ["replay", "--help"],
        ["scenario"],
        ["plan", "--scenario", str(bad), "--out", str(tmp_path / "o")],
        ["plan", "--scenario", "/nonexistent/s.toml"],
        ["plan", "--population", "1"],
        ["plan", "--optimizer", "papr"],
        ["plan", "--seed", "-1"],
        ["replay", "/nonexistent/result.json"],
    ]
    package = Path(planner.__file__).parent
    script = (
        "import contextlib, io, json, sys, types\n"
        "stub = types.ModuleType('planner')\n"
        f"stub.__path__ = [{str(package)!r}]\n"
        "sys.modules['planner'] = stub\n"
        "from planner.cli import main\n"
        "out = io.StringIO()\n"
        "with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):\n"
        "    try:\n"
        "        status = main(json.loads(sys.argv[1]))\n"
        "    except SystemExit as exc:\n"
        "        status = exc.code\n"
        "heavy = sorted({m.split('.')[0] for m in sys.modules} "
        "& {'numba', 'matplotlib', 'meshcat'})\n"
        "print(json.dumps([status, heavy, out.getvalue()]))\n"
    )
    for argv in cases:
        r = subprocess.run(
            [sys.executable, "-c", script, json.dumps(argv)],
            capture_output=True,
            text=True,
            cwd=tmp_path,
        )
        assert r.returncode == 0, r.stderr
        status, heavy, output = json.loads(r.stdout)
        expected = 0 if "--help" in argv or argv == ["scenario"] else 2
        assert status == expected, (argv, output)
        assert heavy == [], (argv, heavy)
