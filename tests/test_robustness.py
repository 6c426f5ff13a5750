"""Bad input gets the package's own error, naming the problem; valid input never crashes."""

from __future__ import annotations

import contextlib
import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import planner
from planner.task.scenario import Obstacle, scenario_from_dict

URDF = Path(__file__).resolve().parents[1] / "models" / "planar3r.urdf"
FAST = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _urdf_variant(tmp_path: Path, old: str, new: str) -> Path:
    text = URDF.read_text()
    assert old in text
    path = tmp_path / "variant.urdf"
    path.write_text(text.replace(old, new))
    return path


def _with_urdf(path: Path) -> planner.Scenario:
    sc = planner.load_scenario()
    return sc.replace(robot=dataclasses.replace(sc.robot, urdf=str(path)))


# --- URDF problems -----------------------------------------------------------------------


def test_missing_urdf(tmp_path):
    with pytest.raises(planner.ModelError, match="no such file") as err:
        planner.build_problem(_with_urdf(tmp_path / "nope.urdf"))
    assert err.value.path.endswith("nope.urdf")


def test_malformed_urdf(tmp_path, capfd):
    """Not XML: rejected before urdfdom, which would print its own lines to stderr."""
    bad = tmp_path / "bad.urdf"
    for content in (b"<robot name='x'><link name='a'>", b"\xff\xfe<robot>"):
        bad.write_bytes(content)
        with pytest.raises(planner.ModelError, match="cannot be parsed: not well-formed XML"):
            planner.build_problem(_with_urdf(bad))
    assert capfd.readouterr().err == ""  # nothing from the C++ side
    bad.write_text(  # XML, not a URDF: urdfdom's own reason, in the one line
        "<robot name='x'><link name='base'/><joint name='j1' type='revolute'>"
        "<parent link='base'/><child link='nolink'/><axis xyz='0 0 1'/>"
        "<limit lower='-1' upper='1' effort='1' velocity='1'/></joint></robot>"
    )
    with pytest.raises(planner.ModelError) as err:
        planner.build_problem(_with_urdf(bad))
    assert str(err.value).endswith(
        "cannot be parsed: Failed to build tree: child link [nolink] of joint [j1] not found"
    )
    assert capfd.readouterr().err == ""
    with pytest.raises(planner.ModelError, match="is not a file") as err:
        planner.build_problem(_with_urdf(tmp_path))  # a folder
    assert err.value.path == str(tmp_path)


def test_urdf_without_a_mass(tmp_path):
    path = _urdf_variant(tmp_path, '<mass value="0.8"/>', '<mass value="0.0"/>')
    with pytest.raises(planner.ModelError, match=r"joint2.*no mass"):
        planner.build_problem(_with_urdf(path))


def test_urdf_without_a_torque_limit(tmp_path):
    path = _urdf_variant(tmp_path, 'effort="10"', 'effort="0"')
    with pytest.raises(planner.ModelError, match=r"joint3.*effort"):
        planner.build_problem(_with_urdf(path))


def test_urdf_with_a_continuous_joint(tmp_path):
    path = _urdf_variant(
        tmp_path,
        '<joint name="joint2" type="revolute">',
        '<joint name="joint2" type="continuous">',
    )
    with pytest.raises(planner.ModelError):
        planner.build_problem(_with_urdf(path))


def test_unknown_end_effector_lists_the_frames():
    sc = planner.load_scenario()
    sc = sc.replace(robot=dataclasses.replace(sc.robot, end_effector="hand"))
    with pytest.raises(planner.FrameNotFound) as err:
        planner.build_problem(sc)
    assert err.value.name == "hand"
    assert "tool" in err.value.frames and "link3" in err.value.frames


# --- tasks no plan can solve ---------------------------------------------------------------


def test_start_out_of_reach():
    sc = planner.load_scenario()
    sc = sc.replace(start=dataclasses.replace(sc.start, position=(3.0, 1.0)))
    with pytest.raises(planner.UnreachableError) as err:
        planner.build_problem(sc)
    assert err.value.what == "start"
    assert err.value.distance > err.value.reach[1]


def test_goal_out_of_reach_for_every_orientation():
    sc = planner.load_scenario()
    sc = sc.replace(goal=dataclasses.replace(sc.goal, position=(2.9, 0.0)))
    with pytest.raises(planner.UnreachableError, match="goal"):
        planner.build_problem(sc)


def test_obstacle_covering_the_base():
    sc = planner.load_scenario().replace(obstacles=(Obstacle((0.05, 0.0), 0.1),))
    with pytest.raises(planner.ScenarioError, match="covers the arm's base") as err:
        planner.build_problem(sc)
    assert err.value.key == "obstacles[0]"


def test_goal_inside_an_obstacle():
    sc = planner.load_scenario().replace(obstacles=(Obstacle((-2.0, -0.45), 0.1),))
    with pytest.raises(planner.ScenarioError, match="goal lies inside obstacle 1"):
        planner.build_problem(sc)


@pytest.mark.parametrize(
    ("section", "field", "value"),
    [
        ("robot", "link_radius", -0.01),
        ("bounds", "segment_time", (0.0, 2.0)),
        ("bounds", "segment_time", (-1.0, 2.0)),
        ("ga", "crossover_probability", 1.5),
        ("ga", "mutation_probability", -0.1),
        ("ga", "population", 1),
        ("ga", "generations", 0),
        ("weights", "time", math.nan),
        ("start", "orientation", math.inf),
    ],
)
def test_invalid_values_are_rejected_by_name(section, field, value):
    sc = planner.load_scenario()
    with pytest.raises(planner.ScenarioError) as err:
        sc.replace(**{section: dataclasses.replace(getattr(sc, section), **{field: value})})
    assert err.value.key == f"{section}.{field}"


def test_obstacle_radius_must_be_positive():
    for r in (0.0, -0.2):
        with pytest.raises(planner.ScenarioError, match="radius"):
            Obstacle((1.0, 1.0), r)


# --- genes --------------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("index", [0, 4, 6, 8])
def test_non_finite_genes_are_rejected(bad, index):
    sc = planner.load_scenario()
    genes = np.array([0.1, 2.6, 0.0, 0.8, 0.7, 0.6, 2.0, 1.7, 3.0])
    genes[index] = bad
    names = planner.build_problem(sc).chromosome.names
    with pytest.raises(planner.GeneError) as err:
        planner.evaluate(sc, genes)
    assert err.value.name == names[index]


def test_wrong_gene_count_and_non_positive_times():
    sc = planner.load_scenario()
    with pytest.raises(planner.GeneError, match="expected 9 genes"):
        planner.evaluate(sc, np.zeros(8))
    with pytest.raises(planner.GeneError, match="t2"):
        planner.evaluate(sc, np.array([0.1, 2.6, 0.0, 0.8, 0.7, 0.6, 2.0, 0.0, 3.0]))


# --- properties ---------------------------------------------------------------------------

finite = st.floats(-10, 10, allow_nan=False, allow_infinity=False)


@st.composite
def valid_scenarios(draw):
    """Scenarios the loader must accept: random obstacles, weights and GA settings."""
    obstacles = draw(
        st.lists(
            st.tuples(st.floats(-2.5, 2.5), st.floats(-2.5, 2.5), st.floats(0.01, 0.4)),
            max_size=5,
        )
    )
    population = draw(st.integers(2, 30))
    return {
        "obstacles": [{"center": [x, y], "radius": r} for x, y, r in obstacles],
        "weights": {
            "torque": draw(st.floats(0, 10)),
            "joint_distance": draw(st.floats(0.1, 10)),
            "path_length": draw(st.floats(0, 10)),
            "time": draw(st.floats(0, 10)),
        },
        "ga": {
            "population": population,
            "generations": draw(st.integers(1, 5)),
            "crossover_probability": draw(st.floats(0, 1)),
            "mutation_probability": draw(st.floats(0, 1)),
            "elitism": draw(st.integers(0, population - 1)),
            "seed": draw(st.integers(0, 2**31)),
        },
        "trajectory": {"samples_per_segment": draw(st.integers(2, 60))},
    }


@FAST
@given(data=valid_scenarios(), genes=st.lists(finite, min_size=9, max_size=9))
def test_valid_scenarios_never_crash_the_loader_or_the_evaluator(data, genes):
    sc = scenario_from_dict(data)
    assert scenario_from_dict(sc.to_dict()) == sc
    try:
        problem = planner.build_problem(sc)
    except planner.PlannerError:
        return  # a task no plan can solve is rejected, by the package's own error
    g = np.array(genes)
    g[6:8] = np.abs(g[6:8]) + 0.1  # durations must be > 0
    ev = planner.evaluate(problem, g)
    assert ev.fitness >= 0
    assert (ev.fitness > 0) == ev.feasible
    if ev.feasible:
        assert math.isclose(ev.fitness, 1.0 / ev.penalty)


garbage = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda children: (
        st.lists(children, max_size=3) | st.dictionaries(st.text(max_size=8), children, max_size=3)
    ),
    max_leaves=10,
)


@FAST
@given(
    section=st.sampled_from(
        ["robot", "start", "goal", "trajectory", "bounds", "weights", "ga", "obstacles", "extra"]
    ),
    key=st.text(max_size=12),
    value=garbage,
)
def test_garbage_is_rejected_with_the_packages_error(section, key, value):
    data = {section: {key: value}} if section != "obstacles" else {section: value}
    try:
        scenario_from_dict(data)
    except planner.ScenarioError as err:
        assert err.key  # the message names where
    # anything accepted must be a valid scenario (e.g. an empty section)


@FAST
@given(text=st.text(max_size=200))
def test_garbage_toml_files_are_rejected(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("toml") / "s.toml"
    path.write_text(text, encoding="utf-8")
    try:
        tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        with pytest.raises(planner.ScenarioError, match="not valid TOML"):
            planner.load_scenario(path)
        return
    with contextlib.suppress(planner.ScenarioError):  # accepted, or rejected by name
        planner.load_scenario(path)


def test_urdf_without_joints(tmp_path):
    path = tmp_path / "base_only.urdf"
    path.write_text(
        "<robot name='x'><link name='base_link'/><link name='tool'/>"
        "<joint name='j' type='fixed'><parent link='base_link'/>"
        "<child link='tool'/></joint></robot>"
    )
    with pytest.raises(planner.ModelError, match="at least one revolute joint"):
        planner.build_problem(_with_urdf(path))


def test_urdf_with_a_zero_length_link(tmp_path):
    old = '<origin xyz="0.9 0 0" rpy="0 0 0"/>\n    <axis xyz="0 -1 0"/>'
    path = _urdf_variant(tmp_path, old, old.replace("0.9 0 0", "0 0 0"))
    with pytest.raises(planner.ModelError, match=r"joint2.*zero length"):
        planner.build_problem(_with_urdf(path))


@pytest.mark.parametrize(
    ("field", "value"), [("via_points", 0), ("via_points", 21), ("samples_per_segment", 10**6)]
)
def test_sampling_limits_keep_runs_within_memory(field, value):
    sc = planner.load_scenario()
    with pytest.raises(planner.ScenarioError) as err:
        dataclasses.replace(sc.trajectory, **{field: value})
    assert err.value.key == f"trajectory.{field}"


@pytest.mark.parametrize(("field", "value"), [("population", 10**9), ("generations", 10**9)])
def test_ga_size_limits(field, value):
    sc = planner.load_scenario()
    with pytest.raises(planner.ScenarioError) as err:
        dataclasses.replace(sc.ga, **{field: value})
    assert err.value.key == f"ga.{field}"


def _small_plan_penalty(seed: int) -> float:
    sc = planner.load_scenario()
    sc = sc.replace(ga=dataclasses.replace(sc.ga, population=10, generations=4))
    return float(planner.plan(sc, seed=seed).evaluation.penalty)


def test_plans_in_forked_workers_after_a_plan_in_the_parent():
    """Sweeps fork workers after planning in the parent: the OpenMP and compiled parts
    must survive fork (numba's OpenMP threading layer, for one, kills such a child)."""
    import multiprocessing

    here = _small_plan_penalty(3)
    with multiprocessing.get_context("fork").Pool(2) as pool:
        there = pool.map(_small_plan_penalty, [3, 3])
    assert there == [here, here]


def test_plans_in_threads_at_once():
    """Two plans in two threads at the same time: the same results as one by one."""
    from concurrent.futures import ThreadPoolExecutor

    alone = [_small_plan_penalty(s) for s in (1, 2)]
    with ThreadPoolExecutor(2) as pool:
        together = list(pool.map(_small_plan_penalty, [1, 2]))
    assert together == alone
