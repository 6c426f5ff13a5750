"""Time-optimal retiming (planner.task.retiming): the same path, faster, within the limits."""

from __future__ import annotations

import numpy as np
import pytest

import planner
from planner.task.objective import evaluate_trajectory
from planner.task.retiming import (
    DEFAULT_MARGIN,
    RetimeError,
    _PlanPath,
    hermite_segments,
    retime,
)
from planner.task.trajectory import Trajectory
from planner.task.verification import verify, verify_trajectory

pytest.importorskip("toppra")


@pytest.fixture(scope="module")
def paper():
    """The paper's problem, its default plan (seed 0) and that plan's trajectory."""
    problem = planner.build_problem(planner.load_scenario())
    plan = planner.plan(problem, seed=0)
    assert plan.feasible
    return problem, plan, problem.trajectory(plan.genes)


@pytest.fixture(scope="module")
def retimed(paper):
    problem, _, trajectory = paper
    return retime(problem, trajectory)


def test_hermite_segments_reproduce_a_quintic_and_join_at_the_knots():
    rng = np.random.default_rng(0)
    c = rng.normal(size=(2, 6))  # two joints' quintics in global time
    t = np.array([0.0, 0.3, 0.45, 1.0])

    def d(k, x):
        return np.stack([np.polynomial.Polynomial(ci).deriv(k)(x) for ci in c], axis=-1)

    traj = hermite_segments(t, d(0, t), d(1, t), d(2, t[:-1]), d(2, t[1:]))
    x = np.linspace(0.0, 1.0, 37)
    s = traj.at(x)
    np.testing.assert_allclose(s.q[0], d(0, x), atol=1e-10)
    np.testing.assert_allclose(s.qd[0], d(1, x), atol=1e-9)
    np.testing.assert_allclose(s.qdd[0], d(2, x), atol=1e-8)
    # one-sided accelerations: the jump is where it was asked for, positions and speeds join
    a0 = rng.normal(size=(3, 2))
    a1 = rng.normal(size=(3, 2))
    jumpy = hermite_segments(t, d(0, t), d(1, t), a0, a1)
    left = jumpy.at(t[1:-1] - 1e-9)
    right = jumpy.at(t[1:-1] + 1e-9)
    np.testing.assert_allclose(left.q, right.q, atol=1e-8)
    np.testing.assert_allclose(left.qd, right.qd, atol=1e-6)
    np.testing.assert_allclose(right.qdd[0], a0[1:], atol=1e-5)
    np.testing.assert_allclose(left.qdd[0], a1[:-1], atol=1e-5)
    with pytest.raises(ValueError, match="increasing"):
        hermite_segments(t[::-1], d(0, t), d(1, t), d(2, t[:-1]), d(2, t[1:]))


def test_the_path_parameter_has_the_plan_s_derivatives(paper):
    """dq/dσ and d²q/dσ² match finite differences; σ runs from the start to the goal."""
    _, _, trajectory = paper
    path = _PlanPath(trajectory)
    sigma = np.linspace(0.01, 0.99, 50)
    h = 1e-6
    q, dq, ddq = path.derivatives(sigma)
    qp, qm = path(sigma + h), path(sigma - h)
    np.testing.assert_allclose(dq, (qp - qm) / (2 * h), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(ddq, (qp - 2 * q + qm) / h**2, rtol=1e-3, atol=1e-2)
    np.testing.assert_allclose(path.time_of(path.parameter_of(sigma * 1.8)), sigma * 1.8)
    assert np.isfinite(path.derivatives(np.array([0.0, 1.0]))[2]).all()  # no 0 / 0 at the ends
    # the paper's plan rests with zero acceleration at both ends: the path is regular in σ
    assert path.order == 3
    tangent = np.linalg.norm(path(np.array([0.0, 1e-4, 1 - 1e-4, 1.0]), 1), axis=1)
    assert (tangent > 0.1).all()
    np.testing.assert_allclose(tangent[[0, 3]], tangent[[1, 2]], rtol=0.05)  # continuous
    np.testing.assert_allclose(
        path(np.array([0.0, 1.0])), trajectory.at(np.array([0.0, 10.0])).q[0]
    )


def test_retimed_plan_is_the_same_path_faster_and_within_the_torque_limits(paper, retimed):
    problem, _, trajectory = paper
    r = retimed
    assert r.status == "Ok"
    assert r.margin == DEFAULT_MARGIN  # in the plan's own time it needed 2.3 % (3 % over at 0.2 %)
    assert r.duration < 0.7 * r.original_duration  # the plan's 1.80 s becomes about 1.15 s
    traj = r.trajectory
    ends = traj.at(np.array([0.0, r.duration]))
    np.testing.assert_allclose(ends.q[0], trajectory.at(np.array([0.0, 10.0])).q[0], atol=1e-12)
    np.testing.assert_allclose(ends.qd[0], 0.0, atol=1e-12)  # at rest at both ends
    # every knot lies on the plan's path: the plan's angles at its own times
    knots = np.concatenate([[0.0], np.cumsum(traj.durations[0])])
    on = traj.at(knots).q[0]
    far = np.min(
        np.linalg.norm(on[:, None, :] - trajectory.sample(2000).q[0][None], axis=-1), axis=1
    )
    assert far.max() < 5e-3  # within a dense sampling's spacing of the path
    # the torques: within the limits at dense samples, at them somewhere (time-optimal)
    s = traj.sample(10)
    ratio = np.abs(problem.dynamics.torques(s.q, s.qd, s.qdd)[0]) / problem.robot.torque_limits
    assert ratio.max() <= 1.0
    assert r.max_torque_ratio == pytest.approx(ratio.max())
    # time-optimal: on almost every grid interval a torque sits at its (margin's) limit at
    # one end, where TOPP-RA holds it (each segment's own acceleration, from its coefficients)
    c, h = traj.coefficients[0], traj.durations[0][:, None, None]
    k = np.arange(6)
    start = (c[..., 0], c[..., 1], 2 * c[..., 2])
    end = (
        (c * h**k).sum(-1),
        (c[..., 1:] * k[1:] * h ** (k[1:] - 1)).sum(-1),
        (c[..., 2:] * k[2:] * (k[2:] - 1) * h ** (k[2:] - 2)).sum(-1),
    )
    at = [
        (
            np.abs(problem.dynamics.torques(*(x[None] for x in e))[0])
            / problem.robot.torque_limits
        ).max(axis=1)
        for e in (start, end)
    ]
    saturated = np.maximum(*at) >= (1 - r.margin) * (1 - 1e-6)
    assert saturated.mean() > 0.9


def test_retimed_plan_passes_the_verification_and_scores_lower(paper, retimed):
    problem, plan, trajectory = paper
    traj = retimed.trajectory
    per_segment = int(np.ceil(1001 / traj.durations.shape[1]))
    v = verify_trajectory(problem, traj, per_segment)
    assert v.passed, v
    before = evaluate_trajectory(problem, trajectory, 500)
    after = evaluate_trajectory(problem, traj, per_segment)
    assert after.f_torque[0] == 0.0
    np.testing.assert_allclose(after.f_theta, before.f_theta, rtol=1e-3)  # the same path
    np.testing.assert_allclose(after.f_traj, before.f_traj, rtol=1e-3)
    gain = before.penalty[0] - after.penalty[0]
    assert gain == pytest.approx(4.0 * (trajectory.total_time[0] - retimed.duration), rel=0.01)
    assert after.penalty[0] < 22.0 < plan.evaluation.penalty


def test_verify_is_verify_trajectory_of_the_genes(paper):
    """The genes' check and the trajectory's check are one: the same verdict and figures."""
    problem, plan, _ = paper
    k = problem.scenario.trajectory.samples_per_segment * problem.scenario.trajectory.verify_factor
    a = verify(problem, plan.genes)
    b = verify_trajectory(problem, problem.trajectory(plan.genes), k)
    assert a == b


def test_retime_rejects_bad_arguments_before_any_work(paper):
    problem, _, trajectory = paper
    two = Trajectory(
        coefficients=np.repeat(trajectory.coefficients, 2, axis=0),
        durations=np.repeat(trajectory.durations, 2, axis=0),
    )
    with pytest.raises(ValueError, match="one trajectory"):
        retime(problem, two)
    with pytest.raises(ValueError, match="margin"):
        retime(problem, trajectory, margin=0.2, max_margin=0.1)
    with pytest.raises(ValueError, match="grid_points"):
        retime(problem, trajectory, grid_points=1)
    with pytest.raises(ValueError, match="one trajectory"):
        verify_trajectory(problem, two, 10)


def test_retime_refuses_when_gravity_alone_breaks_a_limit(paper):
    """A path through a pose joint 2 cannot hold at rest has no retiming within the limits."""
    problem, _, trajectory = paper
    robot = problem.robot
    limits = robot.torque_limits.copy()
    try:
        robot.torque_limits[:] = limits * [1.0, 0.1, 1.0]  # joint 2's 30 N.m becomes 3 N.m
        with pytest.raises(RetimeError, match="no retiming"):
            retime(problem, trajectory)
    finally:
        robot.torque_limits[:] = limits
