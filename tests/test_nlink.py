"""`planner plan` on planar arms of 2, 4 and 5 joints written by scripts/make_planar_arm.py.

The command runs in-process (``planner.cli.main``), as tests/test_cli.py does:
exit 0 with a verified plan, result.json's gene names, Table 1's joint
columns and the figures; bad input exits 2 with one line on stderr naming
the problem.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from conftest import load_script

from planner.cli import main
from planner.output.figures import FIGURE_NAMES

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "make_planar_arm.py"

#: n -> (make_planar_arm.py arguments, [start] and [goal] TOML); all reach about 2.6-2.8 m.
ARMS = {
    2: (
        ["--lengths", "1.0", "1.6", "--masses", "1.2", "0.8", "--efforts", "80", "30"],
        "[start]\nconfiguration = [1.2, 0.6]\n[goal]\nposition = [-2.0, -0.5]\n",
    ),
    4: (
        [
            *("--lengths", "0.9", "0.8", "0.6", "0.5"),
            *("--masses", "1.0", "0.8", "0.6", "0.5"),
            *("--efforts", "60", "35", "15", "8"),
        ],
        "[start]\nconfiguration = [1.047, 0.7, 0.2, -0.8]\n[goal]\nposition = [-2.0, -0.5]\n",
    ),
    5: (
        [
            *("--lengths", "0.8", "0.65", "0.55", "0.45", "0.35"),
            *("--masses", "1.0", "0.8", "0.6", "0.5", "0.4"),
            *("--efforts", "60", "40", "20", "12", "6"),
        ],
        "[robot]\nurdf = 'arm.urdf'\nelbow = 'down'\n"
        "[start]\nconfiguration = [1.047, 0.6, 0.3, -0.6, -0.6]\n[goal]\nposition = [0.3, -2.0]\n",
    ),
}


def _make_arm(path: Path, args: list[str]) -> Path:
    module = load_script("make_planar_arm")
    # --no-collision: the links are the scenario's capsules (robot.link_radius)
    assert module.main([str(path), *args, "--no-collision"]) == 0
    return path


def _scenario(tmp_path: Path, n: int, extra: str = "", start_goal: str | None = None) -> Path:
    """A scenario for the n-joint arm (the paper's obstacles), written into tmp_path."""
    args, default = ARMS[n]
    urdf = _make_arm(tmp_path / "arm.urdf", args)
    text = start_goal if start_goal is not None else default
    if "[robot]" not in text:
        text = f"[robot]\nurdf = '{urdf.name}'\n" + text
    path = tmp_path / "scenario.toml"
    path.write_text(text + extra)
    return path


def _gene_names(n: int) -> list[str]:
    posture = [f"theta{i}_goal" for i in range(1, n - 2)] + (["theta_g"] if n >= 3 else [])
    return [
        *(f"theta{i}" for i in range(1, n + 1)),
        *(f"theta_dot{i}" for i in range(1, n + 1)),
        "t1",
        "t2",
        *posture,
    ]


@pytest.mark.parametrize("n", sorted(ARMS))
def test_plan_n_joints(n, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["plan", "--scenario", str(_scenario(tmp_path, n)), "--out", str(out)]) == 0
    stdout = capsys.readouterr().out
    data = json.loads((out / "result.json").read_text())
    assert data["feasible"] is True and data["verification"]["passed"] is True
    assert list(data["genes"]) == _gene_names(n)
    assert all(
        re.fullmatch(r"theta\d+|theta_dot\d+|t\d+|theta\d+_goal|theta_g", g) for g in data["genes"]
    )
    # Table 1: one column per joint
    header = next(line for line in stdout.splitlines() if "joint1" in line)
    assert header.split() == [f"joint{i}" for i in range(1, n + 1)]
    assert "Dense verification" in stdout and "PASSED" in stdout
    for name in FIGURE_NAMES:
        assert (out / name).stat().st_size > 1000, name


BAD = {
    "wrong-length configuration": (
        5,
        "[start]\nconfiguration = [1.0, 0.5, 0.2]\n[goal]\nposition = [0.3, -2.0]\n",
        "start.configuration",
    ),
    "both start forms": (
        4,
        "[start]\nconfiguration = [1.0, 0.7, 0.2, -0.8]\nposition = [0.3, 2.0]\n",
        "not both",
    ),
    "empty start table": (4, "[start]\n", "configuration"),
    "zero via points": (2, None, "trajectory.via_points"),
    "21 via points": (2, None, "trajectory.via_points"),
    "goal orientation on 2R": (
        2,
        "[start]\nconfiguration = [1.2, 0.6]\n"
        "[goal]\nposition = [-2.0, -0.5]\norientation = 1.0\n",
        "goal.orientation",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_exits_2_with_one_line(case, tmp_path, capsys):
    n, start_goal, needle = BAD[case]
    extra = ""
    if case == "zero via points":
        extra = "[trajectory]\nvia_points = 0\n"
    elif case == "21 via points":
        extra = "[trajectory]\nvia_points = 21\n"
    path = _scenario(tmp_path, n, extra, start_goal)
    assert main(["plan", "--scenario", str(path), "--out", str(tmp_path / "o"), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert needle in err[0], err[0]
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("case", "edit", "needles"),
    [
        ("joint axis along Z", ('<axis xyz="0.0 -1.0 0.0"/>', '<axis xyz="0 0 1"/>'), ["planar"]),
        ("prismatic joint", ('type="revolute"', 'type="prismatic"'), ["prismatic"]),
    ],
)
def test_unsuitable_urdf_exits_2_with_one_line(case, edit, needles, tmp_path, capsys):
    path = _scenario(tmp_path, 4)
    urdf = tmp_path / "arm.urdf"
    text = urdf.read_text()
    old, new = edit
    assert old in text
    # the second joint only: joint 1 stays the paper's
    first = text.index(old)
    second = text.index(old, first + len(old))
    urdf.write_text(text[:second] + new + text[second + len(old) :])
    assert main(["plan", "--scenario", str(path), "--out", str(tmp_path / "o"), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    for needle in needles:
        assert needle in err[0].lower(), err[0]
