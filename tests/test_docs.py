"""The documentation stays true: docs/scenario.md is generated from the code and
up to date, its bounds are the loader's, and the README's links and commands hold."""

from __future__ import annotations

import math
import re
import tomllib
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
    for key in gen.BOUNDS:
        for probe in gen.probes(key, kind):
            yield pytest.param(key, probe, id=f"{key}={probe!r}")


def _rejected_at(data) -> str:
    """The key (as the document names it) that the loader rejects ``data`` at."""
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(data)
    return gen.doc_key(err.value.key)


@pytest.mark.parametrize(("key", "probe"), list(_cases("reject")))
def test_values_just_outside_the_bounds_are_rejected(key, probe):
    assert _rejected_at(gen.probe_data(key, probe)) == key


@pytest.mark.parametrize(("key", "probe"), list(_cases("accept")))
def test_values_on_the_bounds_are_accepted(key, probe):
    scenario_from_dict(gen.probe_data(key, probe))


def test_probe_contexts_are_valid_scenarios():
    for name, data in gen.CONTEXTS.items():
        scenario = scenario_from_dict(data)
        assert scenario.spatial == ("goal" in data and len(data["goal"]["position"]) == 3), name


def test_doc_key():
    assert gen.doc_key("obstacles[12].radius") == "obstacles.radius"
    assert gen.doc_key("obstacles[0]") == "obstacles"
    assert gen.doc_key("robot.locked_joints.panda_finger_joint1") == "robot.locked_joints"
    assert gen.doc_key("ga.seed") == "ga.seed"


def _rule_cases(kind):
    for section, rules in gen.SECTION_RULES.items():
        for rule in rules:
            for probe in getattr(rule, kind):
                yield pytest.param(section, probe, id=f"{section}:{probe!r}")


@pytest.mark.parametrize(("section", "probe"), list(_rule_cases("reject")))
def test_section_rules_reject(section, probe):
    assert _rejected_at(gen.probe_data(section, probe)).split(".")[0] == section


@pytest.mark.parametrize(("section", "probe"), list(_rule_cases("accept")))
def test_section_rules_accept(section, probe):
    scenario_from_dict(gen.probe_data(section, probe))


@pytest.mark.parametrize(("key", "probe"), list(_cases("build_reject")))
def test_run_time_bounds_are_checked_when_the_problem_is_built(key, probe):
    scenario = scenario_from_dict(gen.probe_data(key, probe))  # the loader lets it pass
    with pytest.raises(ScenarioError) as err:
        planner.build_problem(scenario)
    assert err.value.key == key, err.value


def _with_number(value, number):
    """``value`` (a number, a list or a table of numbers) with its first number ``number``."""
    if isinstance(value, dict):
        name = next(iter(value))
        return {**value, name: _with_number(value[name], number)}
    if isinstance(value, list):
        return [number, *value[1:]]
    return number


def _number_keys():
    for key in gen.BOUNDS:
        if "float" in gen.annotation(key):
            # the first value accepted in the key's own context that holds a number
            example = next(
                v
                for v in gen.BOUNDS[key].accept
                if not isinstance(v, (gen.In, gen.Table, bool, str)) and v not in ([], {})
            )
            yield pytest.param(key, example, id=key)


@pytest.mark.parametrize(("key", "example"), list(_number_keys()))
@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan])
def test_every_number_must_be_finite(key, example, bad):
    scenario_from_dict(gen.probe_data(key, example))
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(gen.probe_data(key, _with_number(example, bad)))
    assert gen.doc_key(err.value.key) == key
    assert "finite" in err.value.reason


def _wrong_type(annotation: str):
    """A TOML value that is not of the type ``annotation`` (a field's) names."""
    base = annotation.removesuffix(" | None")
    if base.startswith("tuple[tuple[str"):
        return ["a", "b"]  # a table, not a list
    if base == "tuple[str, ...]":
        return [1]
    if "tuple" in base:
        return "1.0"
    return {"str": 1, "int": 1.5, "float": "1.0", "bool": "true"}[base]


@pytest.mark.parametrize("key", list(gen.BOUNDS))
def test_the_type_column_is_the_loaders(key):
    """A value of another TOML type than the document says is rejected, naming the key."""
    assert _rejected_at(gen.probe_data(key, _wrong_type(gen.annotation(key)))) == key


@pytest.mark.parametrize("key", [k for k in gen.BOUNDS if gen.items(k)])
def test_every_list_length_in_the_doc_is_accepted(key):
    """A list of numbers of each length the type column names is among the accepted probes
    (the lengths next to them are among the rejected ones: :func:`probes`)."""
    lengths = set()
    for probe in gen.probes(key, "accept"):
        value = probe.value if isinstance(probe, gen.In) else probe
        if isinstance(value, list):
            lengths.add(len(value))
    assert lengths >= set(gen.items(key))


@pytest.mark.parametrize("shape", sc.OBSTACLE_SHAPES)
def test_the_shape_table_is_the_loaders(shape):
    """Each shape takes the keys the document's table says, and no other."""
    context = "planar" if shape == "circle" else "spatial"
    table = gen.obstacle_table(shape)
    scenario_from_dict(gen.probe_data("obstacles", gen.In(context, gen.Table(table))))
    needs, may = gen.obstacle_keys(shape)
    for key in needs:
        less = {k: v for k, v in table.items() if k != key}
        data = gen.probe_data("obstacles", gen.In(context, gen.Table(less)))
        assert _rejected_at(data) == f"obstacles.{key}"
    for key in may:
        value = [0.0, 0.0, 0.0, 1.0] if key == "quaternion" else [0.0, 0.0, 1.0]
        data = gen.probe_data("obstacles", gen.In(context, gen.Table(table, **{key: value})))
        scenario_from_dict(data)
    for key in set(gen.OBSTACLE_EXAMPLE) - {*needs, *may}:
        more = gen.Table(table, **{key: gen.OBSTACLE_EXAMPLE[key]})
        data = gen.probe_data("obstacles", gen.In(context, more))
        assert _rejected_at(data) == f"obstacles.{key}"


def test_velocity_limits_left_out_follow_the_task():
    """The document: unset, velocity limits are on for spatial tasks, off for planar ones."""
    for context, on in (("planar", False), ("spatial", True)):
        assert scenario_from_dict(gen.CONTEXTS[context]).constraints.velocity_limits is on


def test_the_docs_toml_examples_load():
    import tomllib

    blocks = re.findall(r"```toml\n(.*?)```", gen.render(), re.S)
    assert len(blocks) >= 3
    for block in blocks:
        scenario_from_dict(tomllib.loads(block))


@pytest.mark.parametrize("section", [s for s, _ in gen.sections() if s != "obstacles"])
def test_a_section_left_out_is_the_papers(section):
    """docs/scenario.md: a section left out takes the paper's values."""
    import tomllib

    data = tomllib.loads(sc.default_scenario_text())
    paper = scenario_from_dict(data)
    del data[section]
    bare = scenario_from_dict(data)
    # what is left unset resolves as the planner resolves it (robot.end_effector)
    assert bare.end_effector() == paper.end_effector()
    assert bare.replace(robot=paper.robot) == paper


def test_defaults_in_the_doc_are_the_dataclasses():
    doc = gen.render()
    assert "| `population` | integer | — | `50` | 2 … 100,000 |" in doc
    assert "| `link_radius` | number | m | `0.05` | ≥ 0 |" in doc
    assert "| `segment_time` | list of 2 numbers | s | `[0.5, 4.0]` | 0 < lower < upper |" in doc
    assert "| `torque` | number | 1/(N·m) | `2.0` | ≥ 0 |" in doc
    assert "| `radius` | number, optional | m | unset | > 0 |" in doc
    assert "| `package_dirs` | list of strings | — | `[]` |" in doc
    assert "| `locked_joints` | table {name = number} | rad | `{}` |" in doc
    assert (
        "| `orientation` | number or list of 4 numbers, optional | rad (planar) | unset |" in doc
    )
    assert "| `velocity_limits` | boolean, optional | — | unset |" in doc
    for name in sc.OBSTACLE_SHAPES:
        assert f'| `"{name}"`' in doc, name
    from planner.model.catalog import example_robot_names

    for name in example_robot_names():
        assert f"| `{name}` |" in doc, name


# ---------------------------------------------------------------------------
# README and docs/performance.md
# ---------------------------------------------------------------------------

_LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")


@pytest.mark.parametrize(
    "doc",
    [
        "README.md",
        "docs/performance.md",
        "docs/scenario.md",
        "docs/sweeps.md",
        "docs/testing.md",
        "docs/feasibility.md",
        "docs/retiming.md",
    ],
)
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
        "docs/sweeps.md",
        "docs/testing.md",
    ):
        assert f"]({doc})" in readme, doc


def test_readme_sweep_spec_is_a_valid_spec():
    """The README's example spec loads: 20 seeds x 2 optimizers x 2 radii."""
    from planner.sweep import spec_from_dict

    readme = (ROOT / "README.md").read_text("utf-8")
    (text,) = [b for b in re.findall(r"```toml\n(.*?)```", readme, re.S) if "# spec.toml" in b]
    spec = spec_from_dict(tomllib.loads(text))
    assert len(spec.tasks) == 80
    assert {t.scenario.robot.link_radius for t in spec.tasks} == {0.03, 0.05}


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


def _python_block(doc: str, heading: str) -> str:
    """The first python code block after ``heading`` in ``doc``."""
    text = (ROOT / doc).read_text("utf-8")
    after = text[text.index(heading) :]
    start = after.index("```python\n") + len("```python\n")
    return after[start : after.index("```", start)]


@pytest.mark.parametrize(
    ("doc", "heading"),
    [("README.md", "## Python API"), ("docs/retiming.md", "# Time-optimal retiming")],
)
def test_python_examples_run(doc, heading):
    """The README's API example and docs/retiming.md's run as written, so they cannot rot."""
    pytest.importorskip("toppra")
    exec(compile(_python_block(doc, heading), doc, "exec"), {})
