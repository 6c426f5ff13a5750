"""The tests' waiting helpers (tests/waiting.py) and the load check that exercises them."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from conftest import load_script
from waiting import line_of, until


def test_until_returns_the_first_true_value():
    calls = iter([0, None, "", [3]])
    assert until(lambda: next(calls), "a list", poll=0.0) == [3]


def test_until_fails_naming_what_it_waited_for():
    with pytest.raises(pytest.fail.Exception, match="gave up after 0 s waiting for the moon"):
        until(lambda: False, "the moon", cap=0.01, poll=0.001)


def test_line_of_reads_a_line_and_fails_when_the_pipe_closes():
    proc = subprocess.Popen(
        [sys.executable, "-c", "print('ready', flush=True)"], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    assert line_of(proc.stdout, "ready") == "ready\n"
    with pytest.raises(pytest.fail.Exception, match="closed its output before the second line"):
        line_of(proc.stdout, "the second line")
    proc.wait()


def test_check_under_load_reports_each_run(tmp_path, capsys):
    good = tmp_path / "test_good.py"
    good.write_text("def test_one():\n    assert 1 + 1 == 2\n")
    bad = tmp_path / "test_bad.py"
    bad.write_text("def test_fails():\n    assert 1 + 1 == 3\n")
    script = load_script("check_under_load")
    out = tmp_path / "load.json"
    args = ["--busy", "1", "--json", str(out), "--", "-p", "no:cacheprovider"]
    assert script.main(["--runs", "2", *args, str(good)]) == 0
    data = json.loads(out.read_text())
    assert data["busy_loops"] == 1 and len(data["runs"]) == 2
    for run in data["runs"]:
        assert run["passed"] and run["exit_code"] == 0 and run["failures"] == []
        assert run["summary"].startswith("1 passed") and run["seconds"] > 0
    assert script.main(["--runs", "1", *args, str(good), str(bad)]) == 1
    runs = json.loads(out.read_text())["runs"]
    assert [r["passed"] for r in runs] == [False]
    for run in runs:  # pytest names the test relative to the suite's folder
        (failure,) = run["failures"]
        assert failure.endswith("test_bad.py::test_fails"), failure
    assert "FAIL (exit 1)" in capsys.readouterr().out
