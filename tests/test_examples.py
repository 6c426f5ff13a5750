"""The scripts in examples/ run as tests (in a subprocess, as a user runs them).

Every example takes an output folder and ``--quick`` (a smaller search budget)
and prints ``verified True`` for each plan that passed the dense, certified
verification (the sweep: a table with a ``verified`` column).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from waiting import CAP

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SCRIPTS = sorted(p.name for p in EXAMPLES.glob("*.py"))

#: What each example must print, beyond exit 0 and one "verified True" at least.
EXPECTED = {
    "longer_links.py": ["scale 1.0:", "scale 1.2:"],
    "four_and_five_links.py": ["planar4r:", "planar5r:", "theta1_goal theta2_goal theta_g"],
    "tip_mass_sweep.py": ["tip mass [kg]", "heaviest tip mass with a verified plan"],
    "two_links.py": ["genes: theta1 theta2 theta_dot1 theta_dot2 t1 t2\n"],
}


def test_every_example_is_covered():
    assert set(SCRIPTS) == set(EXPECTED)


@pytest.mark.parametrize("name", SCRIPTS)
def test_example_runs_and_verifies(name, tmp_path):
    out = tmp_path / "out"
    r = subprocess.run(
        [sys.executable, str(EXAMPLES / name), str(out), "--quick"],
        capture_output=True,
        text=True,
        env={**os.environ, "PLANNER_NUM_THREADS": "1"},
        cwd=tmp_path,
        timeout=CAP,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    if name != "tip_mass_sweep.py":  # the sweep prints a table, checked below
        assert "verified True" in r.stdout, r.stdout
    for text in EXPECTED[name]:
        assert text in r.stdout, (text, r.stdout)
    # it wrote only into the folder it was given
    assert {p.name for p in tmp_path.iterdir()} == {"out"}
    assert any(out.rglob("*.urdf"))
    if name == "tip_mass_sweep.py":  # five masses, the paper's 0.6 kg verified
        rows = [line.split() for line in r.stdout.splitlines() if line[:1] == " "]
        rows = [row for row in rows if row[0][0].isdigit()]
        assert [float(row[0]) for row in rows] == [0.6, 1.2, 1.8, 2.4, 3.0]
        assert rows[0][3] == "True"
