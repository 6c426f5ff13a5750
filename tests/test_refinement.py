"""Path refinement for the retimed score (planner.task.refinement, ``trajectory.refine_paths``).

The moved path's algebra (the sine terms, their derivatives, zero at both
ends), the unmoved path retimed to the bit as before, the estimate against
an independent evaluation of the same moved path, the CMA-ES run's
determinism and its effect (a moved path that retimes lower and verifies),
the pipeline's choice and record, and bad input.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json

import numpy as np
import pytest

import planner
from planner.cli import main
from planner.exceptions import ScenarioError
from planner.model.kinematics import end_effector_path_points
from planner.output.report import REFINE_FIELDS, result_dict
from planner.planar.dynamics import PlanarDynamics
from planner.planning import Retiming
from planner.task import refinement as refinement_module
from planner.task.objective import evaluate_trajectory, path_indices
from planner.task.refinement import (
    PathPerturbation,
    Refinement,
    _Estimate,
    refine_path,
    sine_basis,
)
from planner.task.retiming import _PlanPath, retime
from planner.task.scenario import scenario_from_dict, scenario_toml
from planner.task.time_optimal import (
    path_derivatives,
    path_durations,
    path_order,
    time_optimal_durations,
)
from planner.task.verification import verify_trajectory

pytest.importorskip("toppra")
pytest.importorskip("cma")

#: A small budget: a few CMA-ES generations, enough to move the paper's path.
BUDGET = 320


def _refining(sc: planner.Scenario, paths: int = BUDGET) -> planner.Scenario:
    spec = dataclasses.replace(sc.trajectory, retime="toppra", refine_paths=paths)
    return sc.replace(trajectory=spec)


@pytest.fixture(scope="module")
def paper():
    """The paper's problem and its default plan's trajectory (seed 0)."""
    problem = planner.build_problem(planner.load_scenario())
    plan = planner.plan(problem, seed=0)
    assert plan.feasible
    return problem, problem.trajectory(plan.genes)


@pytest.fixture(scope="module")
def refined(paper):
    problem, trajectory = paper
    return refine_path(problem, trajectory, evaluations=BUDGET, seed=0)


# ------------------------------------------------------------------ the moved path


def test_the_sine_terms_have_their_derivatives_and_vanish_at_both_ends():
    sigma = np.linspace(0.0, 1.0, 41)
    h = 1e-5
    phi, phi1, phi2 = sine_basis(sigma, 5)
    up, down = sine_basis(sigma + h, 5)[0], sine_basis(sigma - h, 5)[0]
    np.testing.assert_allclose(phi1, (up - down) / (2 * h), atol=1e-7)
    np.testing.assert_allclose(phi2, (up - 2 * phi + down) / h**2, atol=2e-3 * 25 * np.pi**2)
    np.testing.assert_allclose(phi[[0, -1]], 0.0, atol=1e-14)
    # term k is sin(k π σ): its value at σ = 1 / (2k) is 1
    for k in range(1, 6):
        assert sine_basis(np.array([0.5 / k]), 5)[0][0, k - 1] == pytest.approx(1.0)


def test_a_perturbation_is_its_sum_of_terms_and_checks_its_coefficients():
    c = np.array([[0.1, -0.2], [0.03, 0.0], [0.0, 0.05]])
    p = PathPerturbation(c)
    sigma = np.array([0.0, 0.25, 0.7, 1.0])
    d, d1, d2 = p.at(sigma)
    expected = sum(c[k] * np.sin((k + 1) * np.pi * sigma)[:, None] for k in range(3))
    np.testing.assert_allclose(d, expected, atol=1e-15)
    np.testing.assert_allclose(d[[0, -1]], 0.0, atol=1e-15)
    assert d1.shape == d2.shape == (4, 2) and p.terms == 3
    c[0, 0] = 9.0  # the perturbation holds its own, read-only copy
    assert p.coefficients[0, 0] == 0.1 and not p.coefficients.flags.writeable
    for bad in (np.zeros(3), np.zeros((0, 2)), np.array([[np.nan, 0.0]])):
        with pytest.raises(ValueError, match="coefficients"):
            PathPerturbation(bad)


def test_the_moved_path_keeps_its_ends_and_adds_the_perturbation(paper):
    _, trajectory = paper
    moved = PathPerturbation(np.array([[0.05, -0.02, 0.01], [0.0, 0.03, -0.04]]))
    plain, path = _PlanPath(trajectory), _PlanPath(trajectory, moved)
    sigma = np.linspace(0.0, 1.0, 33)
    parts = zip(path.derivatives(sigma), plain.derivatives(sigma), moved.at(sigma), strict=True)
    for got, base, delta in parts:
        np.testing.assert_allclose(got, base + delta, atol=1e-15)
    np.testing.assert_array_equal(path(np.array([0.0, 1.0])), plain(np.array([0.0, 1.0])))
    h = 1e-6  # and its derivatives are the derivatives of its angles
    inner = sigma[1:-1]
    _, dq, _ = path.derivatives(inner)
    np.testing.assert_allclose(dq, (path(inner + h) - path(inner - h)) / (2 * h), atol=1e-6)


def test_the_unmoved_path_retimes_to_the_bit_as_before(paper):
    problem, trajectory = paper
    plain = retime(problem, trajectory)
    zero = retime(problem, trajectory, perturbation=PathPerturbation(np.zeros((4, 3))))
    np.testing.assert_array_equal(zero.trajectory.coefficients, plain.trajectory.coefficients)
    np.testing.assert_array_equal(zero.trajectory.durations, plain.trajectory.durations)
    with pytest.raises(ValueError, match="moves 2 joints; the arm has 3"):
        retime(problem, trajectory, perturbation=PathPerturbation(np.zeros((4, 2))))


def test_path_durations_are_time_optimal_durations_of_the_same_path(paper):
    problem, trajectory = paper
    grid = np.linspace(0.0, 1.0, 80)
    q, q1, q2 = path_derivatives(trajectory, grid, int(path_order(trajectory)[0]))
    assert (
        path_durations(problem, grid, q, q1, q2)[0]
        == (time_optimal_durations(problem, trajectory, points=80)[0])
    )


# ------------------------------------------------------------------ the estimate


def test_the_estimate_is_the_moved_path_s_indices_and_time(paper):
    """Batched sums of sine terms against the moved path evaluated on its own."""
    problem, trajectory = paper
    rng = np.random.default_rng(3)
    c = rng.normal(0.0, 0.01, (3, 4, 3))
    estimate = _Estimate(problem, trajectory, 4, 60, 1e-3)
    penalty, violation = estimate(c)
    w = problem.scenario.weights
    for b in range(3):
        path = _PlanPath(trajectory, PathPerturbation(c[b]))
        q, q1, q2 = path.derivatives(estimate.grid)
        duration = path_durations(problem, estimate.grid, q[None], q1[None], q2[None])[0]
        fine = path.derivatives(estimate.fine)[0][None]
        f_theta, f_traj = path_indices(fine, end_effector_path_points(problem.robot, fine))
        expected = w.joint_distance * f_theta[0] + w.path_length * f_traj[0] + w.time * duration
        assert penalty[b] == pytest.approx(expected, rel=1e-12)
    assert violation.shape == (3,) and (violation >= 0).all()
    # the plan's own path is clear by more than 1 mm; a path pushed through an
    # obstacle is not, and says by how much
    assert estimate(np.zeros((1, 4, 3)))[1][0] == 0.0
    assert estimate(np.full((1, 4, 3), 0.8))[1][0] > 0.0


def test_the_estimate_s_closed_form_torques_are_rnea_s(paper):
    """A planar arm's estimate takes PlanarDynamics: the same T* as with Pinocchio's RNEA."""
    problem, trajectory = paper
    estimate = _Estimate(problem, trajectory, 4, 60, 1e-3)
    assert isinstance(estimate.dynamics, PlanarDynamics)
    c = np.random.default_rng(5).normal(0.0, 0.01, (4, 4, 3))
    fast = estimate(c)[0]
    estimate.dynamics = problem.dynamics
    np.testing.assert_allclose(estimate(c)[0], fast, rtol=1e-12)


def test_the_unmoved_estimate_is_near_the_retimed_score(paper):
    """T* on 100 grid points and the indices on 199: within 1 % of the retimed plan's F."""
    problem, trajectory = paper
    plain = retime(problem, trajectory).trajectory
    score = float(evaluate_trajectory(problem, plain, 1).penalty[0])
    estimate = _Estimate(problem, trajectory, 4, 100, 1e-3)
    assert estimate(np.zeros((1, 4, 3)))[0][0] == pytest.approx(score, rel=0.01)


# ------------------------------------------------------------------ the search


def test_refinement_finds_a_lower_estimate_deterministically(paper, refined):
    problem, trajectory = paper
    assert isinstance(refined, Refinement) and refined.improved
    assert refined.estimate_after < refined.estimate_before - 0.01
    assert refined.evaluations == BUDGET  # whole generations of 16
    state = np.random.get_state()
    again = refine_path(problem, trajectory, evaluations=BUDGET, seed=0)
    np.testing.assert_array_equal(
        again.perturbation.coefficients, refined.perturbation.coefficients
    )
    assert again.estimate_after == refined.estimate_after
    after = np.random.get_state()  # cma seeds numpy's global generator: restored
    assert after[0] == state[0] and np.array_equal(after[1], state[1]) and after[2] == state[2]
    other = refine_path(problem, trajectory, evaluations=BUDGET, seed=1)
    assert not np.array_equal(other.perturbation.coefficients, refined.perturbation.coefficients)


def test_the_moved_path_retimes_lower_and_passes_the_verification(paper, refined):
    problem, trajectory = paper
    plain = retime(problem, trajectory).trajectory
    moved = retime(problem, trajectory, perturbation=refined.perturbation).trajectory
    before = float(evaluate_trajectory(problem, plain, 1).penalty[0])
    after = float(evaluate_trajectory(problem, moved, 1).penalty[0])
    assert after < before - 0.01
    assert moved.total_time[0] < plain.total_time[0]
    assert verify_trajectory(problem, moved, 2).passed
    ends = np.array([0.0, float(moved.total_time[0])])
    np.testing.assert_allclose(
        moved.at(ends[None]).q[0], trajectory.at(np.array([[0.0, 10.0]])).q[0], atol=1e-12
    )


def test_refine_path_rejects_bad_arguments_before_any_work(paper):
    problem, trajectory = paper
    cases = [
        ({"evaluations": 8}, "evaluations >= population"),
        ({"evaluations": 100, "population": 2}, "population >= 4"),
        ({"evaluations": 100, "terms": 0}, "terms >= 1"),
        ({"evaluations": 100, "grid_points": 5}, "grid_points >= 10"),
        ({"evaluations": 100, "step": 0.0}, "step > 0"),
        ({"evaluations": 100, "clearance": -1.0}, "clearance >= 0"),
    ]
    for kwargs, message in cases:
        with pytest.raises(ValueError, match=message):
            refine_path(problem, trajectory, seed=0, **kwargs)
    with pytest.raises(ValueError, match="one trajectory"):
        refine_path(problem, trajectory.take(np.array([0, 0])), evaluations=100, seed=0)


# ------------------------------------------------------------------ the pipeline


@pytest.fixture(scope="module")
def refined_plan():
    return planner.plan(_refining(planner.load_scenario()), seed=0)


def test_the_plan_is_the_moved_path_s_retiming_when_it_scores_lower(refined_plan):
    p = refined_plan
    r = p.retiming
    assert p.feasible and p.retimed and r.refinement == "refined" and r.refine_reason == ""
    assert r.refined_penalty == r.penalty == p.evaluation.penalty
    assert r.penalty < r.unrefined_penalty - 0.01
    assert r.refine_evaluations == BUDGET
    assert r.duration == pytest.approx(float(p.trajectory.total_time[0]))
    data = result_dict(p)
    block = data["retiming"]
    assert block["refinement"] == "refined" and block["refined_penalty"] == r.penalty
    assert data["scenario"]["trajectory"]["refine_paths"] == BUDGET
    again = planner.plan(_refining(planner.load_scenario()), seed=0)
    assert json.dumps(result_dict(again)) == json.dumps(data)  # the same seed, the same plan


def test_without_refinement_the_record_and_result_json_are_as_before():
    p = planner.plan(_refining(planner.load_scenario(), 0), seed=0)  # retimed, not refined
    assert p.retiming.refinement is None and p.retiming.refine_evaluations == 0
    block = result_dict(p)["retiming"]
    assert not set(REFINE_FIELDS) & set(block)
    assert "refine_paths" not in result_dict(p)["scenario"]["trajectory"]


def test_a_moved_path_that_fails_the_verification_is_not_taken(monkeypatch):
    def through_obstacles(problem, trajectory, **kw):
        big = PathPerturbation(np.full((4, problem.robot.nq), 0.6))
        return Refinement(big, 30.0, 1.0, 16, 0.0)

    monkeypatch.setattr(refinement_module, "refine_path", through_obstacles)
    p = planner.plan(_refining(planner.load_scenario()), seed=0)
    r = p.retiming
    assert p.feasible and p.retimed and r.refinement == "kept"
    assert r.penalty == r.unrefined_penalty == p.evaluation.penalty
    assert "failed the dense verification" in r.refine_reason or "retiming failed" in (
        r.refine_reason
    )


def test_a_refinement_status_is_one_of_the_two():
    with pytest.raises(ValueError, match="refined, kept"):
        Retiming(
            method="toppra",
            status="retimed",
            reason="",
            original_duration=1.0,
            original_penalty=1.0,
            refinement="yes",
        )


# ------------------------------------------------------------------ the scenario key, bad input


def test_refine_paths_round_trips_and_is_left_out_when_zero():
    sc = planner.load_scenario()
    assert sc.trajectory.refine_paths == 0
    assert "refine_paths" not in sc.to_dict()["trajectory"]
    refining = _refining(sc, 1600)
    assert refining.to_dict()["trajectory"]["refine_paths"] == 1600
    import tomllib

    assert scenario_from_dict(tomllib.loads(scenario_toml(refining))) == refining
    assert "refine_paths" not in scenario_toml(sc)


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"retime": "toppra", "refine_paths": 8}, "must be 0 \\(none\\) or 16 to 100000"),
        ({"retime": "toppra", "refine_paths": -1}, "must be 0 \\(none\\) or 16 to 100000"),
        ({"refine_paths": 1600}, 'it needs retime = "toppra"'),
    ],
)
def test_a_bad_refine_paths_is_rejected_naming_it(table, message):
    with pytest.raises(ScenarioError, match=message) as err:
        scenario_from_dict({"trajectory": table})
    assert err.value.key == "trajectory.refine_paths"


def test_the_cli_flag_and_its_bad_values_exit_2_before_any_work(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["plan", "--out", str(out), "--quiet", "--refine-paths", "1600"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "trajectory.refine_paths" in err[0] and "toppra" in err[0]
    assert not (out / "result.json").exists()
    args = ["plan", "--out", str(out), "--quiet", "--retime", "toppra", "--refine-paths", "3"]
    assert main(args) == 2
    assert "16 to 100000" in capsys.readouterr().err
    assert not (out / "result.json").exists()


def test_cma_missing_is_a_bad_input_before_the_search(tmp_path, capsys, monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "cma" else real(name, *a)
    )
    args = ["plan", "--out", str(tmp_path / "o"), "--quiet", "--retime", "toppra"]
    assert main([*args, "--refine-paths", "1600"]) == 2
    err = capsys.readouterr().err
    assert "trajectory.refine_paths" in err and "pip install 'planner[baselines]'" in err
    assert not (tmp_path / "o" / "result.json").exists()


def test_a_first_refinement_s_compile_is_announced(tmp_path, capsys, monkeypatch):
    """Without the estimate's kernels in numba's cache, ``planner plan`` says it compiles them."""
    from planner.search import evaluator
    from planner.task.refinement import refinement_kernels_cached

    assert isinstance(refinement_kernels_cached(), bool)
    monkeypatch.setattr(evaluator, "_cache_index", lambda kernel: str(tmp_path / "missing"))
    assert not refinement_kernels_cached()
    args = ["plan", "--out", str(tmp_path / "o"), "--no-figures", "--retime", "toppra"]
    small = ["--population", "10", "--generations", "4", "--no-check"]
    # a small budget: the plan may not verify (exit 1), the notice comes before the search
    assert main([*args, *small, "--refine-paths", "16"]) in (0, 1)
    assert "path refinement compiles its kernels" in capsys.readouterr().err
    assert main([*args, *small]) in (0, 1)  # no refinement: not announced
    assert "path refinement" not in capsys.readouterr().err


def test_a_perturbation_is_linear_in_its_coefficients():
    """δ of a sum of coefficient sets is the sum of their δ, and scales with them (any σ)."""
    rng = np.random.default_rng(11)
    sigma = rng.uniform(0.0, 1.0, 25)
    for _ in range(20):
        a, b = rng.normal(0.0, 0.1, (2, 5, 3))
        k = float(rng.normal())
        for da, db, dab, dk in zip(
            PathPerturbation(a).at(sigma),
            PathPerturbation(b).at(sigma),
            PathPerturbation(a + b).at(sigma),
            PathPerturbation(k * a).at(sigma),
            strict=True,
        ):
            np.testing.assert_allclose(dab, da + db, atol=1e-12)
            np.testing.assert_allclose(dk, k * da, atol=1e-12)
