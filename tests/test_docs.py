"""The documentation stays true: docs/scenario.md is generated from the code and
up to date, its bounds are the loader's, and the README's links and commands hold."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import pytest
from conftest import load_script

import planner
from planner.exceptions import ScenarioError
from planner.task import scenario as sc
from planner.task.scenario import scenario_from_dict

ROOT = Path(__file__).resolve().parents[1]


gen = load_script("make_scenario_doc")


def test_scenario_doc_is_up_to_date():
    """Regenerated, docs/scenario.md is the same: run scripts/make_scenario_doc.py if not."""
    assert (ROOT / "docs" / "scenario.md").read_text("utf-8") == gen.render()


def test_generator_check_mode(tmp_path, capsys):
    out = tmp_path / "scenario.md"
    assert gen.main(["--out", str(out), "--check"]) == 1
    assert gen.main(["--out", str(out)]) == 0
    assert gen.main(["--out", str(out), "--check"]) == 0
    assert out.read_text("utf-8") == gen.render()


def test_every_key_is_documented_once():
    keys = gen.keys()
    assert sorted(gen.BOUNDS) == sorted(keys)
    doc = gen.render()
    for key in keys:
        section, name = key.split(".")
        part = doc.split(f"## `[{section}]`")[-1].split(f"## `[[{section}]]`")[-1]
        assert f"| `{name}` |" in part.split("\n## ")[0], key
    # every TOML section of the loader, and nothing else
    assert {s for s, _ in gen.sections()} == {*sc._SECTIONS, "obstacles"}


def _cases(kind):
    for key, bound in gen.BOUNDS.items():
        for probe in getattr(bound, kind):
            yield pytest.param(key, probe, id=f"{key}={probe!r}")


@pytest.mark.parametrize(("key", "probe"), list(_cases("reject")))
def test_values_just_outside_the_bounds_are_rejected(key, probe):
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(gen.probe_data(key, probe))
    assert err.value.key == key, err.value


@pytest.mark.parametrize(("key", "probe"), list(_cases("accept")))
def test_values_on_the_bounds_are_accepted(key, probe):
    scenario_from_dict(gen.probe_data(key, probe))


def _rule_cases(kind):
    for section, rules in gen.SECTION_RULES.items():
        for rule in rules:
            for probe in getattr(rule, kind):
                yield pytest.param(section, probe, id=f"{section}:{dict(probe)!r}")


@pytest.mark.parametrize(("section", "probe"), list(_rule_cases("reject")))
def test_section_rules_reject(section, probe):
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict({section: dict(probe)})
    assert err.value.key.split(".")[0] == section, err.value


@pytest.mark.parametrize(("section", "probe"), list(_rule_cases("accept")))
def test_section_rules_accept(section, probe):
    scenario_from_dict({section: dict(probe)})


@pytest.mark.parametrize(("key", "probe"), list(_cases("build_reject")))
def test_run_time_bounds_are_checked_when_the_problem_is_built(key, probe):
    scenario = scenario_from_dict(gen.probe_data(key, probe))  # the loader lets it pass
    with pytest.raises(ScenarioError) as err:
        planner.build_problem(scenario)
    assert err.value.key == key, err.value


def _number_keys():
    for section, cls in gen.sections():
        for f in dataclasses.fields(cls):
            if "float" in str(f.type):
                yield f"{section}.{f.name}", str(f.type)


@pytest.mark.parametrize(("key", "annotation"), list(_number_keys()))
@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan])
def test_every_number_must_be_finite(key, annotation, bad):
    value = [bad, 0.0] if annotation.startswith("tuple") else bad
    if key.startswith("bounds."):
        value = [0.1, bad]  # lower < upper holds for +inf: finiteness must reject it
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(gen.probe_data(key, value))
    assert err.value.key == key


@pytest.mark.parametrize("section", [s for s, _ in gen.sections() if s != "obstacles"])
def test_a_section_left_out_is_the_papers(section):
    """docs/scenario.md: a section left out takes the paper's values."""
    import tomllib

    data = tomllib.loads(sc.default_scenario_text())
    paper = scenario_from_dict(data)
    del data[section]
    assert scenario_from_dict(data) == paper


def test_defaults_in_the_doc_are_the_dataclasses():
    doc = gen.render()
    assert "| `population` | integer | — | `50` | 2 … 100,000 |" in doc
    assert "| `link_radius` | number | m | `0.05` | ≥ 0 |" in doc
    assert "| `segment_time` | [number, number] | s | `[0.5, 4.0]` | 0 < lower < upper |" in doc
    assert "| `torque` | number | 1/(N·m) | `2.0` | ≥ 0 |" in doc
    assert "| `radius` | number | m | required | > 0 |" in doc


# ---------------------------------------------------------------------------
# README and docs/performance.md
# ---------------------------------------------------------------------------

_LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")


@pytest.mark.parametrize("doc", ["README.md", "docs/performance.md", "docs/scenario.md"])
def test_relative_links_resolve(doc):
    path = ROOT / doc
    for target in _LINK.findall(path.read_text("utf-8")):
        if "://" in target:
            continue
        assert (path.parent / target).exists(), f"{doc}: broken link {target}"


def test_readme_links_the_docs():
    readme = (ROOT / "README.md").read_text("utf-8")
    for doc in (
        "REPRODUCTION.md",
        "docs/optimizers.md",
        "docs/compare.md",
        "docs/performance.md",
        "docs/scenario.md",
    ):
        assert f"]({doc})" in readme, doc


def test_readme_commands_are_the_contract():
    """The install, run and test commands; .ci/run runs the README's test command."""
    readme = (ROOT / "README.md").read_text("utf-8")
    blocks = re.findall(r"```(?:bash|sh)\n(.*?)```", readme, re.S)
    commands = [line.strip() for block in blocks for line in block.splitlines()]
    assert any(c.endswith('pip install -e ".[test]"') for c in commands)
    assert "planner plan" in commands
    assert "python -m pytest -q" in commands
    ci = (ROOT / ".ci" / "run").read_text("utf-8")
    assert "\npython -m pytest -q\n" in ci


def test_readme_names_every_subcommand():
    import argparse

    from planner.cli import build_parser

    readme = (ROOT / "README.md").read_text("utf-8")
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for name, parser in sub.choices.items():
        assert f"planner {name}" in readme, name
        for action in parser._actions:
            for option in action.option_strings:
                if option.startswith("--") and option != "--help":
                    assert option in readme, f"planner {name} {option}"
