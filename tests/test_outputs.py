"""Output paths are checked before the search: exit 2, one line naming the path and why."""

from __future__ import annotations

from pathlib import Path

import pytest

import planner.planning
from planner.cli import main
from planner.exceptions import OutputError
from planner.files import check_output_file, check_output_folder


@pytest.fixture
def no_search(monkeypatch):
    """Fail the test if a search starts: the checks must come first."""

    def refuse(*args, **kwargs):
        raise AssertionError("the search ran before the output paths were checked")

    monkeypatch.setattr(planner.planning, "plan", refuse)


def _one_line_error(capsys, *needles: str) -> None:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    for needle in needles:
        assert needle in err[0], err[0]


def test_out_is_an_existing_file(tmp_path, capsys, no_search):
    target = tmp_path / "taken"
    target.write_text("keep me")
    assert main(["plan", "--out", str(target), "--quiet"]) == 2
    _one_line_error(capsys, str(target), "existing file")
    assert target.read_text() == "keep me"


def test_out_below_a_file(tmp_path, capsys, no_search):
    blocker = tmp_path / "file"
    blocker.write_text("")
    out = blocker / "sub" / "dir"
    assert main(["plan", "--out", str(out), "--quiet"]) == 2
    _one_line_error(capsys, str(out), "is a file, not a folder")
    assert not out.exists()


def test_out_on_a_read_only_filesystem(capsys, no_search):
    """/proc takes no new files, not even from root (where permission bits say nothing)."""
    out = Path("/proc/planner-out")
    assert main(["plan", "--out", str(out), "--quiet"]) == 2
    _one_line_error(capsys, str(out), "cannot write in '/proc'")


def test_html_is_a_folder(tmp_path, capsys, no_search):
    assert main(["plan", "--out", str(tmp_path / "o"), "--html", str(tmp_path), "--quiet"]) == 2
    _one_line_error(capsys, str(tmp_path), "is a folder")
    assert not (tmp_path / "o").exists()


def test_replay_html_is_checked_before_reading_the_result(tmp_path, capsys):
    # the result does not even exist: the output check comes first
    assert main(["replay", str(tmp_path / "missing.json"), "--html", str(tmp_path)]) == 2
    _one_line_error(capsys, str(tmp_path), "is a folder")


def test_good_paths_pass_and_create_nothing(tmp_path):
    out = tmp_path / "new" / "deeper"
    assert check_output_folder(out) == out
    assert check_output_file(tmp_path / "x" / "replay.html") == tmp_path / "x" / "replay.html"
    assert list(tmp_path.iterdir()) == []  # checked, not made: the probes are gone
    existing = tmp_path / "replay.html"
    existing.write_text("old")
    check_output_file(existing)
    assert existing.read_text() == "old"


def test_output_error_carries_path_and_reason(tmp_path):
    with pytest.raises(OutputError) as err:
        check_output_file(tmp_path)
    assert err.value.path == str(tmp_path) and "folder" in err.value.reason
