"""``constraints.max_torque_rate``: a bound on |dτ_i/dt| in the search, evaluation and check.

The scenario key and its errors; the torque rate's split into an inertial
part (1 / s³ under a time scale s) and a gravity part (1 / s) against a
time-scaled trajectory; the repair's floor; the sampled violation against a
direct sum; the exact evaluation of both search backends against
:func:`planner.task.objective.evaluate_batch`; the dense verification; and
:func:`planner.plan` / ``planner plan --max-torque-rate`` end to end.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from plans import FREE_GENES

import planner
from planner.cli import main
from planner.exceptions import ScenarioError
from planner.output.report import result_dict
from planner.search.evaluator import SearchEvaluator, rate_floor
from planner.task.objective import evaluate, evaluate_batch
from planner.task.scenario import load_scenario, scenario_from_dict, scenario_toml
from planner.task.smoothness import (
    STEP_TOLERANCE,
    sample_states,
    sampled_rate_violation,
    torque_smoothness,
)
from planner.task.trajectory import Trajectory
from planner.task.verification import verify, verify_trajectory, violations


def bounded(rate: float | tuple[float, ...] | None, name: str | None = None) -> planner.Problem:
    sc = load_scenario(name)
    return planner.build_problem(
        sc.replace(constraints=dataclasses.replace(sc.constraints, max_torque_rate=rate))
    )


@pytest.fixture(scope="module")
def paper() -> planner.Problem:
    return planner.build_problem(load_scenario())


def slowed(traj: Trajectory, s: float) -> Trajectory:
    """The same motion s times slower: q(t) = Q(t / s)."""
    powers = s ** -np.arange(traj.coefficients.shape[-1])
    return Trajectory(coefficients=traj.coefficients * powers, durations=traj.durations * s)


# -- the scenario key ----------------------------------------------------------------------


@pytest.mark.parametrize("bad", [0.0, -3.0, float("inf"), float("nan")])
def test_a_bound_that_is_not_positive_and_finite_is_rejected(bad):
    with pytest.raises(ScenarioError, match=r"constraints\.max_torque_rate"):
        bounded(bad)


def test_a_list_of_bounds_needs_one_per_joint():
    with pytest.raises(ScenarioError, match="2 values for an arm of 3 joints"):
        bounded((100.0, 200.0))
    np.testing.assert_array_equal(bounded((100.0, 200.0, 50.0)).torque_rate_limits, [100, 200, 50])
    np.testing.assert_array_equal(bounded(250.0).torque_rate_limits, [250.0] * 3)
    assert bounded(None).torque_rate_limits is None


def test_the_key_round_trips_through_toml_and_is_left_out_when_unset(tmp_path):
    plain = load_scenario()
    assert "max_torque_rate" not in plain.to_dict()["constraints"]
    for rate in (250.0, (100.0, 200.0, 50.0)):
        sc = plain.replace(
            constraints=dataclasses.replace(plain.constraints, max_torque_rate=rate)
        )
        path = tmp_path / "s.toml"
        path.write_text(scenario_toml(sc))
        assert load_scenario(path).constraints.max_torque_rate == rate
    with pytest.raises(ScenarioError, match="max_torque_rate"):
        scenario_from_dict({"constraints": {"max_torque_rate": "fast"}})


# -- rates under a time scale ----------------------------------------------------------------


def test_rates_split_into_an_inertial_part_over_s_cubed_and_gravity_over_s(paper):
    traj = paper.trajectory(FREE_GENES)
    k = 20
    q, qd, qdd, qddd = sample_states(traj, k, traj.sample(k))
    rate, gravity = paper.dynamics.torque_rate_parts(q, qd, qdd, qddd)
    np.testing.assert_allclose(rate, paper.dynamics.torque_rates(q, qd, qdd, qddd), atol=1e-9)
    for s in (0.6, 1.7):
        slow = slowed(traj, s)
        got = paper.dynamics.torque_rates(*sample_states(slow, k, slow.sample(k)))
        scale = np.abs(rate).max()
        np.testing.assert_allclose(got, (rate - gravity) / s**3 + gravity / s, atol=1e-8 * scale)


def test_the_floor_is_the_slowest_scale_that_keeps_the_bound_tight():
    rng = np.random.default_rng(3)
    bound = np.array([2.0, 3.0, 1.0])
    for spread in (1e-4, 1.0, 1e3):
        inertial = rng.normal(0.0, spread, (6, 40, 3))
        gravity = rng.normal(0.0, 1.0, (6, 40, 3))
        s = rate_floor(inertial, gravity, bound)[:, None, None]
        worst = ((np.abs(inertial) / s**3 + np.abs(gravity) / s) / bound).max(axis=(1, 2))
        assert (worst <= 1.0).all() and (worst > 1.0 - 1e-8).all()
    assert rate_floor(np.zeros((1, 2, 3)), np.zeros((1, 2, 3)), bound)[0] == 0.0


# -- the sampled violation -----------------------------------------------------------------


def test_sample_states_add_each_inner_knots_left_side(paper):
    traj = paper.trajectory(FREE_GENES)
    k = 10
    s = traj.sample(k)
    q, _, qdd, qddd = sample_states(traj, k, s)
    n_samples = s.q.shape[1]
    assert q.shape == (1, n_samples + 1, 3)  # two segments: one inner knot
    ends = traj.sample_segments(k)
    np.testing.assert_allclose(qddd[0, : n_samples - 1 : k], ends.qddd[0, :, 0], atol=1e-12)
    np.testing.assert_allclose(qddd[0, -1], ends.qddd[0, 0, -1], atol=1e-12)  # the left side
    np.testing.assert_allclose(q[0, -1], s.q[0, k], atol=1e-12)  # C²: the same state
    np.testing.assert_allclose(qdd[0, -1], s.qdd[0, k], atol=1e-9)
    assert not np.allclose(qddd[0, -1], qddd[0, k])  # the jerk jumps at the via point


def test_the_sampled_violation_is_the_sum_of_relative_excess(paper):
    traj = paper.trajectory(FREE_GENES)
    k = 25
    rates = np.abs(paper.dynamics.torque_rates(*sample_states(traj, k, traj.sample(k))))
    peak = rates.max(axis=(0, 1))
    assert sampled_rate_violation(bounded(tuple(peak * 1.001)), traj, k)[0] == 0.0
    bound = peak * 0.8
    expected = np.maximum(rates / bound - 1.0, 0.0).sum()
    got = sampled_rate_violation(bounded(tuple(bound)), traj, k)[0]
    assert got == pytest.approx(expected, rel=1e-12) and got > 0
    with pytest.raises(ValueError, match="sets no"):
        sampled_rate_violation(paper, traj, k)


def test_a_torque_step_breaks_any_bound(paper):
    """A motion that starts at full acceleration steps from the holding torque."""
    traj = paper.trajectory(FREE_GENES)
    c = traj.coefficients.copy()
    c[0, 0, 0, 2] += 0.5  # q̈(0) = 1 rad/s² on joint 1: τ(0) = G + M q̈
    c[0, 0, 0, 3] -= 0.5 / traj.durations[0, 0]  # (and not at rest at the knot: no matter)
    stepped = Trajectory(coefficients=c, durations=traj.durations)
    huge = bounded(1e12)
    smooth = torque_smoothness(huge, stepped, 20)
    assert smooth.max_abs_end_step.max() > 0.1
    assert smooth.max_step_time[int(np.argmax(smooth.max_abs_end_step))] == 0.0
    v = sampled_rate_violation(huge, stepped, 20)[0]
    limits = huge.robot.torque_limits
    big = smooth.max_abs_end_step > STEP_TOLERANCE * limits
    assert v >= (smooth.max_abs_end_step[big] / limits[big]).sum() * (1 - 1e-9)
    assert sampled_rate_violation(huge, traj, 20)[0] == 0.0  # the paper's family: no step
    check = verify_trajectory(huge, stepped, 20)
    assert not check.passed and check.worst_rate is not None and check.worst_rate.step > 0.1
    assert "torque steps" in violations(check)[-1]


# -- the evaluation, the search and the check --------------------------------------------


def test_a_rate_over_the_bound_zeroes_the_fitness_like_a_collision(paper):
    free = evaluate_batch(paper, FREE_GENES[None])
    tight = bounded(50.0)
    ev = evaluate_batch(tight, FREE_GENES[None])
    traj = tight.trajectory(FREE_GENES)
    k = tight.scenario.trajectory.samples_per_segment
    excess = sampled_rate_violation(tight, traj, k)[0]
    assert excess > 0 and ev.fitness[0] == 0.0 and free.fitness[0] > 0
    assert ev.violation[0] == pytest.approx(free.violation[0] + excess, rel=1e-12)
    assert ev.penalty[0] == free.penalty[0]  # priced the same: only feasibility changes
    assert evaluate(tight, FREE_GENES).fitness == 0.0
    loose = evaluate_batch(bounded(1e6), FREE_GENES[None])
    assert loose.fitness[0] == free.fitness[0] and loose.violation[0] == free.violation[0]


@pytest.mark.parametrize("analytic", [True, False], ids=["planar", "general"])
def test_both_search_backends_evaluate_the_bound_as_evaluate_batch(analytic):
    tight = bounded(50.0)
    rng = np.random.default_rng(5)
    genes = FREE_GENES * rng.uniform(0.97, 1.03, (6, FREE_GENES.size))
    genes[0] = FREE_GENES
    ref = evaluate_batch(tight, genes)  # rates where the torques are needed, as the search
    ev = SearchEvaluator(tight, analytic=analytic)(genes)
    # (penetration depths: closed form against Coal, to ~1e-9 m)
    np.testing.assert_allclose(ev.violation, ref.violation, rtol=1e-7, atol=1e-12)
    np.testing.assert_array_equal(ev.fitness > 0, ref.fitness > 0)
    assert (ref.violation > 0).any()


def test_the_repair_slows_a_plan_until_its_rates_keep_the_bound():
    tight = bounded(50.0)
    ev = SearchEvaluator(tight)
    out = ev.search(FREE_GENES[None])
    repaired = tight.trajectory(out.genes[0])
    assert out.violation[0] == 0.0  # within the gene bounds
    k = tight.scenario.trajectory.samples_per_segment
    assert sampled_rate_violation(tight, repaired, k)[0] == 0.0
    rates = np.abs(tight.dynamics.torque_rates(*sample_states(repaired, k, repaired.sample(k))))
    assert rates.max() == pytest.approx(50.0, rel=1e-6)  # slowed just enough
    assert repaired.total_time[0] > tight.trajectory(FREE_GENES).total_time[0]


def test_the_dense_check_reports_the_worst_rate(paper):
    v = verify(bounded(50.0), FREE_GENES)
    assert v.rate_checked and not v.within_torque_rate and not v.passed
    w = v.worst_rate
    assert w is not None and w.joint == 1 and w.rate > 50.0 and w.step == 0.0
    dense = torque_smoothness(paper, paper.trajectory(FREE_GENES), 500)
    assert w.rate == pytest.approx(dense.max_abs_rate[0], rel=1e-12)
    assert "exceeds max_torque_rate" in violations(v)[-1]
    plain = verify(paper, FREE_GENES)
    assert not plain.rate_checked and plain.passed and plain.worst_rate is None


@pytest.fixture(scope="module")
def bounded_plan() -> planner.Plan:
    problem = bounded(250.0)
    sc = problem.scenario
    small = sc.replace(ga=dataclasses.replace(sc.ga, population=20, generations=40))
    return planner.plan(planner.build_problem(small), seed=0)


def test_a_bounded_plan_keeps_the_bound_at_the_dense_samples(bounded_plan):
    plan = bounded_plan
    assert plan.feasible and plan.verification.passed and plan.verification.within_torque_rate
    problem = planner.build_problem(plan.scenario)
    dense = torque_smoothness(problem, plan.trajectory, 500)
    assert dense.max_abs_rate.max() <= 250.0
    data = result_dict(plan)
    assert data["verification"]["within_torque_rate"] is True
    assert data["verification"]["rate_checked"] is True
    assert data["scenario"]["constraints"]["max_torque_rate"] == 250.0


def test_result_json_has_no_rate_keys_without_a_bound(tmp_path):
    assert main(["plan", "--population", "8", "--generations", "4", "--no-figures",
                 "--no-check", "--out", str(tmp_path / "a"), "--quiet"]) in (0, 1)  # fmt: skip
    data = json.loads((tmp_path / "a" / "result.json").read_text())
    assert not {"rate_checked", "within_torque_rate", "worst_rate"} & set(data["verification"])


def test_the_cli_flag_sets_the_bound_and_rejects_a_bad_one(tmp_path, capsys):
    assert main(["plan", "--max-torque-rate", "-3", "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "constraints.max_torque_rate" in err[0]
    assert not (tmp_path / "bad").exists()
    assert main(["plan", "--max-torque-rate", "250", "--population", "8", "--generations",
                 "4", "--no-figures", "--no-check", "--out", str(tmp_path / "b"),
                 "--quiet"]) in (0, 1)  # fmt: skip
    data = json.loads((tmp_path / "b" / "result.json").read_text())
    assert data["scenario"]["constraints"]["max_torque_rate"] == 250.0
    assert data["verification"]["rate_checked"] is True


def test_a_bounded_retimed_plan_keeps_the_bound_and_says_how(bounded_plan):
    pytest.importorskip("toppra")
    sc = bounded_plan.scenario
    sc = sc.replace(trajectory=dataclasses.replace(sc.trajectory, retime="toppra"))
    plan = planner.plan(planner.build_problem(sc), seed=0)
    r = plan.retiming
    assert r is not None and r.retimed and r.time_law in ("smoothed", "plan")
    assert r.duration < r.original_duration and r.max_torque_rate <= 250.0
    problem = planner.build_problem(sc)
    dense = torque_smoothness(problem, plan.trajectory, 20)
    limits = problem.robot.torque_limits
    assert dense.max_abs_rate.max() <= 250.0
    assert (np.maximum(dense.max_abs_jump, dense.max_abs_end_step) < STEP_TOLERANCE * limits).all()
    block = result_dict(plan)["retiming"]
    assert block["time_law"] == r.time_law and block["max_torque_rate"] == r.max_torque_rate
    unbounded = plan.scenario.replace(
        constraints=dataclasses.replace(plan.scenario.constraints, max_torque_rate=None)
    )
    plain = planner.plan(planner.build_problem(unbounded), seed=0)
    assert "time_law" not in result_dict(plain)["retiming"]  # the block as it always was


def test_the_dense_polish_slows_a_plan_into_the_bound(paper):
    from planner.search.evaluator import polish

    traj = paper.trajectory(FREE_GENES)
    dense_k = (
        paper.scenario.trajectory.samples_per_segment * paper.scenario.trajectory.verify_factor
    )
    rates = np.abs(
        paper.dynamics.torque_rates(*sample_states(traj, dense_k, traj.sample(dense_k)))
    )
    bound = tuple(rates.max(axis=(0, 1)) * 0.99)  # just below the plan's own dense rates
    tight = bounded(bound)
    assert sampled_rate_violation(tight, traj, dense_k)[0] > 0
    slowed_genes = polish(SearchEvaluator(tight), FREE_GENES[None])[0]
    after = tight.trajectory(slowed_genes)
    assert sampled_rate_violation(tight, after, dense_k)[0] == 0.0
    assert after.total_time[0] > traj.total_time[0]
    same = polish(SearchEvaluator(paper), FREE_GENES[None])[0]  # no bound: no slower than torques
    assert tight.trajectory(same).total_time[0] < after.total_time[0]
