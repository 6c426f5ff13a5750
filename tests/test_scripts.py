"""The scripts in scripts/ run as tests, so they cannot rot."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import load_script

import planner


def test_reproduce_paper(tmp_path):
    assert load_script("reproduce_paper").main(["--out", str(tmp_path), "--quiet"]) == 0
    rep = json.loads((tmp_path / "reproduction.json").read_text())
    sc = planner.load_scenario()
    problem = planner.build_problem(sc)
    genes = np.array(list(rep["genes"].values()))
    # the recovered via velocities reproduce the paper's via torques (by RNEA)
    traj = problem.trajectory(genes)
    t1 = rep["genes"]["t1"]
    s = traj.at(np.array([t1]))
    tau = problem.dynamics.torque(s.q[0, 0], s.qd[0, 0], s.qdd[0, 0])
    np.testing.assert_allclose(tau, rep["paper"]["tau_via"], atol=1e-6)
    # the paper's own penalty from its Table 2
    p = rep["paper"]
    assert abs(p["f_theta"] + 3 * p["f_traj"] + 4 * p["t_total"] - p["penalty"]) < 1e-9
    # the reconstruction collides, as REPRODUCTION.md states
    v = planner.verify(problem, genes)
    assert not v.collision_free
    assert rep["reconstruction"]["collisions"]["r_default"]["verify"]["collision_free"] is False
    assert (tmp_path / "paper_result.json").is_file()


def test_bench_quick(tmp_path):
    out = tmp_path / "bench.json"
    assert load_script("bench").main(["--quick", "--runs", "1", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["budget"]["chromosome_evaluations"] > 0
    for key in ("plan", "per_sample_loop", "brute_force_batched"):
        assert data["median_seconds"][key] > 0
    assert data["peak_rss_mb_default_run"] >= data["peak_rss_mb_after_imports"] > 0
    assert 0 < data["plan_allocations_peak_mb"] < data["peak_rss_mb_default_run"]
    profile = data["default_run_profile_ms"]
    parts = [v for k, v in profile.items() if k not in ("rest", "total")]
    assert all(v > 0 for v in parts), profile  # every part timed ran
    assert sum(parts) + profile["rest"] == pytest.approx(profile["total"], rel=0.05)


def test_bench_spatial_quick(tmp_path):
    out = tmp_path / "bench_spatial.json"
    bench = load_script("bench")
    assert bench.main(["--spatial", "--quick", "--runs", "1", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    names = ("paper", "ur5_shelf", "panda_table", "so100_desk")
    assert set(data["median_seconds"]) == set(names) and data["quick"] is True
    for name in names:
        assert data["median_seconds"][name] > 0
        ratio = data["median_seconds"][name] / data["median_seconds"]["paper"]
        assert data["ratio_to_paper"][name] == pytest.approx(ratio)
    target = bench.SPATIAL_RATIO_TARGET
    assert data["target_met"] == (data["ratio_to_paper"]["ur5_shelf"] <= target)


def test_bench_sweep_quick(tmp_path):
    """The sweep bench on 6 small tasks: the kill-and-resume ends with every row, the same."""
    out = tmp_path / "bench_sweep.json"
    assert load_script("bench_sweep").main(["--quick", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["tasks"] == 6 and data["quick"] is True
    for run in ("one_worker", "two_workers"):
        r = data[run]
        assert r["seconds"] > 0 and r["task_seconds"] > 0 and r["startup_seconds"] > 0
    kill = data["kill_and_resume"]
    assert kill["final_rows"] == 6 and kill["rerun_exit_code"] == 0
    assert kill["interrupt_exit_code"] in (0, 130)  # 0: it had finished before the Ctrl-C
    assert data["resumed_equals_uninterrupted"] is True


def test_bench_check_quick(tmp_path):
    """The check bench on 3 + 2 layouts: every figure there, and no false "infeasible"."""
    out = tmp_path / "bench_check.json"
    assert load_script("bench_check").main(["--quick", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["quick"] is True and data["false_claims"] == 0
    assert [a["layouts"] for a in data["arms"].values()] == [3, 2]
    for row in data["rows"]:
        assert row["check_seconds"] > 0 and row["plan_seconds"] > 0
        assert not (row["status"] == "infeasible" and row["found"])
        assert (row["long_search_found"] is None) == row["plan_found"]


def test_bench_check_shipped(tmp_path):
    """The shipped-scenario mode: scenarios with plans, so the check never says no."""
    out = tmp_path / "shipped.json"
    bench = load_script("bench_check")
    args = ["--shipped", "--runs", "1", "--scenarios", "paper,planar5r", "--json", str(out)]
    assert bench.main(args) == 0
    rows = json.loads(out.read_text())["scenarios"]
    assert [r["scenario"] for r in rows] == ["paper", "planar5r"]
    for r in rows:
        assert r["status"] == "unknown" and "first_joint" in r["checked"]
        assert r["time_share"] == r["check_seconds_median"] / r["plan_seconds_median"]
    assert {"ur5_shelf", "panda_table", "so100_desk"} <= set(bench.SHIPPED)


def test_bench_check_goal_pool_holds_goal_configurations_turned_both_ways():
    """Each pool configuration reaches the goal, clear and within limits; some turn past pi."""
    from planner.model.kinematics import end_effector_xy, point_positions_xy

    bench = load_script("bench_check")
    problem = planner.build_problem(planner.load_scenario())
    pool = bench.goal_pool(problem, count=200)
    robot = problem.robot
    np.testing.assert_allclose(
        end_effector_xy(robot, pool), np.broadcast_to(problem.goal, (len(pool), 2)), atol=1e-9
    )
    assert not problem.collision.collides(pool, point_positions_xy(robot, pool)).any()
    assert ((pool >= robot.lower_limits) & (pool <= robot.upper_limits)).all()
    assert (np.abs(pool[:, 0]) > np.pi).any()  # joint 1 a turn up or down
    travel = np.abs(pool - problem.q_start).sum(axis=1)
    assert (np.diff(travel) >= 0).all()


def test_bench_check_grid_path_is_a_certified_path_to_the_goal():
    """The grid search's polyline starts at the start, ends at the goal, and is proven clear."""
    from planner.model.kinematics import end_effector_xy

    bench = load_script("bench_check")
    problem = planner.build_problem(planner.load_scenario())
    path = bench.grid_path(problem, bench.goal_pool(problem, count=200), cells=64)
    assert path is not None
    np.testing.assert_array_equal(path[0], problem.q_start)
    np.testing.assert_allclose(
        end_effector_xy(problem.robot, path[-1:])[0], problem.goal, atol=1e-9
    )
    assert np.abs(np.diff(path, axis=0)).max() <= np.pi  # each step the short way
    assert bench.certified_free(problem, path)


def test_bench_check_certifies_the_rrt_evidence():
    """A polyline through an obstacle is refused, one clear of it proven free."""
    bench = load_script("bench_check")
    problem = planner.build_problem(planner.load_scenario())
    q0 = problem.q_start
    # joint 1 back by 0.3 rad from the start: the arm stays clear of the paper's circles
    assert bench.certified_free(problem, np.array([q0, q0 - [0.15, 0, 0], q0 - [0.3, 0, 0]]))
    # a full turn of joint 3 sweeps link 3 through obstacle 3
    turn = np.array([q0 + [0, 0, a] for a in np.linspace(0, 2 * np.pi, 9)])
    assert not bench.certified_free(problem, turn)


def test_bench_retime_quick(tmp_path):
    """The retiming bench on 2 scenarios x 2 seeds: every retimed plan verified, none worse."""
    out = tmp_path / "bench_retime.json"
    assert load_script("bench_retime").main(["--quick", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert list(data["scenarios"]) == ["paper", "planar5r"]
    done = [r for r in data["rows"] if r.get("retimed")]
    assert done
    for r in done:
        assert r["retimed_verified"] and r["t_after"] < r["t_before"]
        assert r["penalty_after"] < r["penalty_before"]
        # the torque steps of time-optimality, and the hall-of-fame pick's own retimed plans
        assert r["step_after"] > 1.0 and r["rate_after"] > r["rate_before"]
        if r["hof_penalty"] is not None:  # verified, from the same hall of fame
            assert r["hof_rank"] < r["hof_size"] and r["hof_penalty"] < r["penalty_before"]


def test_compare_optimal_control_scores_its_answers_like_plans():
    """The optimal-control job is the plan's, and an answer of its knots scores as the plan.

    Crocoddyl runs in an environment of its own (scripts/optimal_control_baseline.py);
    here the main environment's half: the job, and the scoring of an answer, fed
    the retimed plan's own knots.
    """
    pytest.importorskip("toppra")
    import dataclasses

    from planner.model.robot import to_plane_point

    cmp = load_script("compare_optimal_control")
    sc = planner.load_scenario()
    sc = sc.replace(trajectory=dataclasses.replace(sc.trajectory, retime="toppra"))
    plan = planner.plan(sc, seed=0)
    assert plan.retimed and plan.feasible
    job = cmp.job_of(plan, [1.1], 100, 50)
    problem = planner.build_problem(sc)
    centres = np.array([c for c, _ in job["obstacles"]])
    np.testing.assert_allclose(to_plane_point(centres), [o.center for o in sc.obstacles])
    goal = plan.trajectory.at(np.array([plan.evaluation.t_total])).q[0, 0]
    np.testing.assert_allclose(job["q_goal"], goal)
    assert job["torque_limits"] == problem.robot.torque_limits.tolist()
    assert job["weights"]["joint"] == sc.weights.joint_distance
    # an "answer" that is the plan's own knots (q, q̇, and q̈ at both ends of each segment)
    traj = plan.trajectory
    ends = np.concatenate([[0.0], np.cumsum(traj.durations[0])])
    s = traj.sample_segments(1)
    answer = {
        "duration": float(ends[-1]),
        "times": ends.tolist(),
        "q": np.concatenate([s.q[0, :, 0], s.q[0, -1:, 1]]).tolist(),
        "qd": np.concatenate([s.qd[0, :, 0], s.qd[0, -1:, 1]]).tolist(),
        "qdd_start": s.qdd[0, :, 0].tolist(),
        "qdd_end": s.qdd[0, :, 1].tolist(),
        "seconds": 0.0,
        "converged": True,
        "iterations": 0,
    }
    scored = cmp.score(plan, answer)
    assert scored["verified"], scored["violations"]
    assert scored["penalty"] == pytest.approx(plan.evaluation.penalty, rel=1e-9)
    assert scored["f_theta"] == pytest.approx(plan.evaluation.f_theta, rel=1e-9)


def test_bench_rate_bound_quick(tmp_path):
    """The torque-rate bench: every verified bounded plan keeps its bound, with no torque step."""
    out = tmp_path / "bench_rate_bound.json"
    assert load_script("bench_rate_bound").main(["--quick", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    bounded = [r for r in data["rows"] if r["bound"] is not None and r["verified"]]
    assert {r["retime"] for r in bounded} == {"none", "toppra"}
    for r in bounded:
        assert r["within_bound"] and r["max_rate"] <= r["bound"] and r["max_step"] < 1e-6
    assert any(
        r["max_step"] > 1.0 for r in data["rows"] if r["bound"] is None and r["retime"] == "toppra"
    )
