"""Joint velocity limits (``constraints.velocity_limits``) and the two start forms."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import planner
from planner.exceptions import ScenarioError
from planner.task.objective import evaluate_batch, sample_genes
from planner.task.problem import build_problem
from planner.task.scenario import scenario_from_dict
from planner.task.verification import verify, violations

PAPER_URDF = Path(__file__).resolve().parents[1] / "models" / "planar3r.urdf"
#: A collision-free plan of the paper's scenario (any plan would do: only its speeds matter).
GENES = np.array(
    [0.72513, 2.54816, -1.41076, 0.99532, 2.89213, 0.01859, 0.64476, 1.15841, 3.13855]
)
LIMIT = 1.5  # [rad/s], below the plan's peak joint speeds


def scenario_with(tmp_path: Path, velocity_limits: bool, limit: float = LIMIT):
    urdf = tmp_path / "slow3r.urdf"
    urdf.write_text(PAPER_URDF.read_text().replace('velocity="100"', f'velocity="{limit}"'))
    data = planner.load_scenario().to_dict()
    data["robot"]["urdf"] = str(urdf)
    data["constraints"] = {"velocity_limits": velocity_limits}
    return scenario_from_dict(data)


def test_velocity_excess_enters_feasibility_and_violation(tmp_path):
    off = build_problem(scenario_with(tmp_path, False))
    on = build_problem(scenario_with(tmp_path, True))
    np.testing.assert_array_equal(on.robot.velocity_limits, [LIMIT] * 3)
    free = evaluate_batch(off, GENES[None], prune=False)
    assert free.within_joint_limits[0] and free.fitness[0] > 0 and free.violation[0] == 0
    s, _, _ = sample_genes(on, GENES[None], on.scenario.trajectory.samples_per_segment)
    excess = np.maximum(np.abs(s.qd[0]) - LIMIT, 0.0).sum()
    assert excess > 0.1  # the plan is too fast for these limits
    slow = evaluate_batch(on, GENES[None], prune=False)
    assert not slow.within_joint_limits[0]
    assert slow.fitness[0] == 0
    assert slow.violation[0] == pytest.approx(excess, rel=1e-12)
    # the paper's indices themselves do not change
    assert slow.f_theta[0] == free.f_theta[0] and slow.f_traj[0] == free.f_traj[0]


def test_verification_names_the_fastest_joint(tmp_path):
    on = build_problem(scenario_with(tmp_path, True))
    v = verify(on, GENES)
    k = on.scenario.trajectory.samples_per_segment * on.scenario.trajectory.verify_factor
    s, _, _ = sample_genes(on, GENES[None], k)
    over = np.abs(s.qd[0]) - LIMIT
    j, i = np.unravel_index(np.argmax(over), over.shape)
    assert v.velocity_checked and not v.within_velocity_limits and not v.passed
    assert v.worst_velocity is not None
    assert v.worst_velocity.joint == i + 1
    assert v.worst_velocity.time == pytest.approx(s.t[0, j])
    assert v.worst_velocity.excess == pytest.approx(over[j, i])
    assert any(f"joint {i + 1} exceeds its velocity limit" in p for p in violations(v))
    # without the constraint the same plan passes as far as speeds go
    off = verify(build_problem(scenario_with(tmp_path, False)), GENES)
    assert not off.velocity_checked and off.within_velocity_limits and off.worst_velocity is None


def test_generous_limits_change_nothing(tmp_path):
    on = build_problem(scenario_with(tmp_path, True, limit=100.0))
    off = build_problem(scenario_with(tmp_path, False, limit=100.0))
    a = evaluate_batch(on, GENES[None], prune=False)
    b = evaluate_batch(off, GENES[None], prune=False)
    for key in ("penalty", "fitness", "violation", "within_joint_limits"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))


def test_velocity_limits_key_takes_a_boolean():
    with pytest.raises(ScenarioError, match=r"constraints\.velocity_limits.*true or false"):
        scenario_from_dict({"constraints": {"velocity_limits": 1}})


@pytest.mark.parametrize(
    ("start", "message"),
    [
        ({"configuration": [0.1, 0.2, 0.3], "position": [1.0, 1.0]}, "not both"),
        ({}, "needs 'configuration'"),
        ({"orientation": 0.5}, "needs 'configuration'"),
        ({"configuration": []}, "must not be empty"),
    ],
)
def test_start_takes_exactly_one_form(start, message):
    with pytest.raises(ScenarioError, match=message):
        scenario_from_dict({"start": start})


def test_start_configuration_round_trips_and_is_used(tmp_path):
    q0 = planner.build_problem(planner.load_scenario()).q_start
    sc = scenario_from_dict({"start": {"configuration": [float(v) for v in q0]}})
    assert scenario_from_dict(sc.to_dict()) == sc
    np.testing.assert_array_equal(build_problem(sc).q_start, q0)
    bad = scenario_from_dict({"start": {"configuration": [0.1, 0.2]}})
    with pytest.raises(ScenarioError, match="needs 3 joint angles"):
        build_problem(bad)


@pytest.mark.parametrize("backend", ["planar", "general"])
def test_search_plans_within_velocity_limits(tmp_path, monkeypatch, backend):
    """With the constraint on, the search's repair slows plans to the velocity limits:
    the plan passes the dense check, its peak speed sits at the limit (it binds),
    and never above it at the verification's samples."""
    monkeypatch.setenv("PLANNER_BACKEND", backend)
    sc = scenario_with(tmp_path, True)
    plan = planner.plan(sc, seed=0)
    assert plan.feasible and plan.verification.velocity_checked
    problem = build_problem(sc)
    k = sc.trajectory.samples_per_segment * sc.trajectory.verify_factor
    s, _, _ = sample_genes(problem, plan.genes[None], k)
    peak = np.abs(s.qd).max()
    assert peak <= LIMIT
    assert peak > 0.99 * LIMIT  # the limit binds: without it the plan is faster
