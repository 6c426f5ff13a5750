"""Scenario: the paper's values, validation with messages that name the key, round trips."""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib

import pytest

import planner
from planner.task.scenario import default_scenario_text, scenario_from_dict


def paper_dict() -> dict:
    return tomllib.loads(default_scenario_text())


def test_packaged_scenario_has_the_papers_section5_values(paper_scenario):
    sc = paper_scenario
    # "initial point (x=0.686m, y=2.268m, theta_g=40 deg) and final point (x=-2m, y=-0.5m)"
    assert sc.start.position == (0.686, 2.268)
    assert sc.start.orientation == pytest.approx(math.radians(40.0), abs=1e-15)
    assert sc.goal.position == (-2.0, -0.5)
    # "4 obstacles ... radius 0.2m ... centers (-0.4, 1.5), (1.5, 0.7), (1.1, -0.9), (-1.4, 0.5)"
    assert [o.center for o in sc.obstacles] == [(-0.4, 1.5), (1.5, 0.7), (1.1, -0.9), (-1.4, 0.5)]
    assert [o.radius for o in sc.obstacles] == [0.2] * 4
    # "Pc=0.85, Pm=0.07, generationMax=200 and populationSize=50"
    assert sc.ga.crossover_probability == 0.85
    assert sc.ga.mutation_probability == 0.07
    assert sc.ga.generations == 200
    assert sc.ga.population == 50
    # "[w1, w2, w3, w4] = [2, 1, 3, 4]"
    w = sc.weights
    assert (w.torque, w.joint_distance, w.path_length, w.time) == (2.0, 1.0, 3.0, 4.0)
    # one via point: the paper's nine-gene chromosome
    assert sc.trajectory.via_points == 1
    assert sc.trajectory.verify_factor >= 10
    assert sc.urdf_path().is_file()


def test_default_scenario_equals_dataclass_defaults_for_paper_values(paper_scenario):
    """The TOML and the dataclass defaults agree (both claim to be the paper's)."""
    bare = planner.Scenario(obstacles=paper_scenario.obstacles)
    # the TOML names the end effector; the default (None) resolves to the same frame
    assert bare.end_effector() == paper_scenario.end_effector() == "tool"
    assert bare.replace(robot=paper_scenario.robot) == paper_scenario


def test_round_trip_to_dict(paper_scenario):
    assert scenario_from_dict(paper_scenario.to_dict()) == paper_scenario
    changed = paper_scenario.with_seed(17)
    assert changed != paper_scenario
    assert scenario_from_dict(changed.to_dict()) == changed


def test_round_trip_through_a_toml_file(tmp_path, paper_scenario):
    path = tmp_path / "copy.toml"
    path.write_text(default_scenario_text())
    sc = planner.load_scenario(path)
    assert sc.base_dir == str(tmp_path.resolve())
    assert dataclasses.replace(sc, base_dir=None) == paper_scenario


def test_relative_urdf_resolves_against_the_scenario_folder(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('[robot]\nurdf = "models/arm.urdf"\n')
    sc = planner.load_scenario(path)
    assert sc.urdf_path() == tmp_path.resolve() / "models" / "arm.urdf"


def test_missing_sections_take_paper_values():
    sc = scenario_from_dict({"ga": {"population": 10}})
    assert sc.ga.population == 10
    assert sc.ga.generations == 200
    assert sc.weights == planner.Scenario().weights


@pytest.mark.parametrize(
    ("section", "bad", "key", "suggestion"),
    [
        ("ga", "populaton", "ga.populaton", "population"),
        ("ga", "generation", "ga.generation", "generations"),
        ("weights", "tme", "weights.tme", "time"),
        (
            "trajectory",
            "samples_per_segmnt",
            "trajectory.samples_per_segmnt",
            "samples_per_segment",
        ),
    ],
)
def test_unknown_key_named_with_suggestion(section, bad, key, suggestion):
    data = paper_dict()
    data[section][bad] = data[section].get(suggestion, 1)
    with pytest.raises(planner.ScenarioError) as info:
        scenario_from_dict(data)
    assert info.value.key == key
    assert info.value.suggestion == suggestion
    assert key in str(info.value) and f"'{suggestion}'" in str(info.value)


def test_unknown_top_level_key_and_obstacle_key():
    data = paper_dict()
    data["obstacle"] = data.pop("obstacles")
    with pytest.raises(planner.ScenarioError) as info:
        scenario_from_dict(data)
    assert info.value.key == "obstacle" and info.value.suggestion == "obstacles"
    data = paper_dict()
    data["obstacles"][2]["radiu"] = 0.2
    with pytest.raises(planner.ScenarioError) as info:
        scenario_from_dict(data)
    assert info.value.key == "obstacles[2].radiu"
    assert info.value.suggestion == "radius"


def test_unknown_key_in_a_file_is_rejected(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(default_scenario_text().replace("population = 50", "populaton = 50"))
    with pytest.raises(planner.ScenarioError, match=r"ga\.populaton.*'population'"):
        planner.load_scenario(path)


@pytest.mark.parametrize(
    ("section", "key", "value"),
    [
        ("ga", "population", "50"),
        ("ga", "population", 50.0),
        ("ga", "population", True),
        ("ga", "crossover_probability", "high"),
        ("weights", "time", [4.0]),
        ("start", "position", [0.686]),
        ("start", "position", [0.686, "2.268"]),
        ("robot", "urdf", 3),
        ("trajectory", "via_points", 1.5),
        ("bounds", "segment_time", 2.0),
    ],
)
def test_wrong_type_names_the_key(section, key, value):
    data = paper_dict()
    data[section][key] = value
    with pytest.raises(planner.ScenarioError) as info:
        scenario_from_dict(data)
    assert info.value.key == f"{section}.{key}"
    assert f"{section}.{key}" in str(info.value)


def test_wrong_table_types():
    data = paper_dict()
    data["ga"] = 5
    with pytest.raises(planner.ScenarioError, match="'ga'"):
        scenario_from_dict(data)
    data = paper_dict()
    data["obstacles"] = {"center": [0, 0], "radius": 0.1}
    with pytest.raises(planner.ScenarioError, match="obstacles"):
        scenario_from_dict(data)


def test_missing_required_obstacle_key():
    data = paper_dict()
    del data["obstacles"][1]["radius"]
    with pytest.raises(planner.ScenarioError) as info:
        scenario_from_dict(data)
    assert info.value.key == "obstacles[1].radius"


@pytest.mark.parametrize(
    ("section", "key", "value"),
    [
        ("ga", "crossover_probability", 1.2),
        ("ga", "crossover_probability", -0.1),
        ("ga", "mutation_probability", 1.01),
        ("ga", "mutation_probability", math.nan),
        ("ga", "population", 1),
        ("ga", "population", 0),
        ("ga", "generations", 0),
        ("ga", "elitism", 50),
        ("ga", "seed", -1),
        ("weights", "torque", -1.0),
        ("weights", "time", math.nan),
        ("weights", "path_length", math.inf),
        ("start", "orientation", math.nan),
        ("goal", "position", [math.nan, 0.0]),
        ("robot", "link_radius", -0.1),
        ("robot", "elbow", "sideways"),
        ("trajectory", "via_points", 0),
        ("trajectory", "samples_per_segment", 1),
        ("trajectory", "verify_factor", 9),
        ("bounds", "segment_time", [0.0, 4.0]),
        ("bounds", "via_angle", [1.0, -1.0]),
        ("bounds", "via_velocity", [math.nan, 1.0]),
    ],
)
def test_invalid_values_rejected(section, key, value):
    data = paper_dict()
    data[section][key] = value
    with pytest.raises(planner.ScenarioError) as info:
        scenario_from_dict(data)
    assert info.value.key == f"{section}.{key}"


def test_invalid_obstacle_values():
    for value in (0.0, -0.2, math.nan):
        data = paper_dict()
        data["obstacles"][0]["radius"] = value
        with pytest.raises(planner.ScenarioError, match="radius"):
            scenario_from_dict(data)


def test_all_zero_objective_weights_rejected():
    with pytest.raises(planner.ScenarioError, match="weights"):
        scenario_from_dict({"weights": {"joint_distance": 0.0, "path_length": 0.0, "time": 0.0}})


def test_replace_validates_again(paper_scenario):
    with pytest.raises(planner.ScenarioError, match=r"ga\.population"):
        paper_scenario.replace(ga=dataclasses.replace(paper_scenario.ga, population=1))
    with pytest.raises(planner.ScenarioError, match=r"ga\.generations"):
        dataclasses.replace(paper_scenario.ga, generations=0)


def test_nan_in_toml_file_rejected(tmp_path):
    path = tmp_path / "nan.toml"
    path.write_text(
        default_scenario_text().replace(
            "crossover_probability = 0.85", "crossover_probability = nan"
        )
    )
    with pytest.raises(planner.ScenarioError, match=r"ga\.crossover_probability"):
        planner.load_scenario(path)


def test_file_errors(tmp_path):
    with pytest.raises(planner.ScenarioError, match="cannot read"):
        planner.load_scenario(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[ga\npopulation = ")
    with pytest.raises(planner.ScenarioError, match="not valid TOML"):
        planner.load_scenario(bad)
    latin = tmp_path / "latin1.toml"  # "é" in Latin-1: TOML files are UTF-8
    latin.write_bytes(b"# caf\xe9\n" + default_scenario_text().encode())
    with pytest.raises(planner.ScenarioError, match=r"not UTF-8 text.*0xe9 at offset 5"):
        planner.load_scenario(latin)
    lone_cr = tmp_path / "cr.toml"  # tomllib rejects a bare CR: no newline translation first
    lone_cr.write_bytes(b"\r")
    with pytest.raises(planner.ScenarioError, match="not valid TOML"):
        planner.load_scenario(lone_cr)
    crlf = tmp_path / "crlf.toml"  # CRLF line ends are TOML: the same scenario
    crlf.write_bytes(default_scenario_text().replace("\n", "\r\n").encode())
    lf = tmp_path / "lf.toml"
    lf.write_text(default_scenario_text())
    assert planner.load_scenario(crlf) == planner.load_scenario(lf)


def test_scenario_is_hashable_and_immutable(paper_scenario):
    other = copy.deepcopy(paper_scenario)
    assert hash(other) == hash(paper_scenario)
    with pytest.raises(dataclasses.FrozenInstanceError):
        paper_scenario.ga.population = 3  # type: ignore[misc]
