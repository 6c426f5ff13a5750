"""Time-optimal retiming (planner.task.retiming): the same path, faster, within the limits."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import planner
from planner.task.objective import evaluate_trajectory
from planner.task.retiming import (
    DEFAULT_GRID_POINTS,
    DEFAULT_MARGIN,
    MIN_SPEED_SCALE,
    RetimeError,
    _grid,
    _moving_average,
    _PlanPath,
    _ramp,
    _time_law,
    hermite_segments,
    retime,
)
from planner.task.smoothness import STEP_TOLERANCE, rate_excess, torque_smoothness
from planner.task.time_optimal import sigma_of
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


def bounded(problem, rate):
    """The problem's scenario with ``constraints.max_torque_rate = rate`` [N·m/s], built."""
    sc = problem.scenario
    return planner.build_problem(
        sc.replace(constraints=dataclasses.replace(sc.constraints, max_torque_rate=rate))
    )


@pytest.fixture(scope="module")
def rate_bounded(paper):
    """The paper's plan retimed under |dτ_i/dt| <= 1000 N·m/s, and that problem."""
    problem, _, trajectory = paper
    tight = bounded(problem, 1000.0)
    return tight, retime(tight, trajectory)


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


def test_the_rate_bounded_retiming_keeps_the_bound_the_limits_and_the_path(
    paper, retimed, rate_bounded
):
    """1000 N·m/s on the paper's plan: rates within it at 4x the check's density, no steps."""
    _, _, trajectory = paper
    tight, r = rate_bounded
    limit = tight.torque_rate_limits
    np.testing.assert_array_equal(limit, [1000.0] * 3)
    tau_max = tight.robot.torque_limits
    # TOPP-RA's own law breaks the bound: steps at knots and at both ends, rates over it
    steppy = torque_smoothness(tight, retimed.trajectory, 10)
    assert steppy.max_jump > 10.0 and (steppy.max_abs_end_step > 0.1 * tau_max).any()
    assert steppy.max_rate > 2 * 1000.0
    assert r.status == "Ok" and r.time_law == "smoothed" and r.margin == DEFAULT_MARGIN
    traj = r.trajectory
    dense = torque_smoothness(tight, traj, 40)  # the retiming checked 10 a segment
    assert (dense.max_abs_rate <= limit).all()
    assert (dense.max_abs_jump <= STEP_TOLERANCE * tau_max).all()  # no step at a knot
    assert (dense.max_abs_end_step <= STEP_TOLERANCE * tau_max).all()  # τ = G(q) at rest
    over, steps = rate_excess(dense, limit, tau_max)
    assert not over.any() and not steps.any()
    assert r.max_torque_rate == pytest.approx(dense.max_rate, rel=1e-3)
    assert r.torque_rate_ratio == pytest.approx(r.max_torque_rate / 1000.0)
    assert r.torque_rate_ratio <= 1.0 - DEFAULT_MARGIN + 1e-9
    # the torques within the limits at dense samples
    s = traj.sample(40)
    ratio = np.abs(tight.dynamics.torques(s.q, s.qd, s.qdd)[0]) / tau_max
    assert ratio.max() <= 1.0
    assert r.max_torque_ratio <= 1.0
    # at rest, with zero acceleration, on the plan's start and goal
    ends = traj.at(np.array([0.0, r.duration]))
    np.testing.assert_allclose(ends.q[0], trajectory.at(np.array([0.0, 10.0])).q[0], atol=1e-12)
    np.testing.assert_allclose(ends.qd[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(ends.qdd[0], 0.0, atol=1e-12)
    # every knot on the plan's path: the plan's angles at TOPP-RA's grid, exactly
    path = _PlanPath(trajectory)
    grid = _grid(path, DEFAULT_GRID_POINTS)
    knots = np.concatenate([[0.0], np.cumsum(traj.durations[0])])
    assert len(knots) == len(grid) == r.grid_points
    np.testing.assert_allclose(traj.at(knots).q[0], path(grid), atol=1e-12)
    # slower than TOPP-RA's torque steps, faster than the plan itself
    assert retimed.duration < r.duration < trajectory.total_time[0]
    assert r.duration < 1.3  # 1.258 s (TOPP-RA 1.153 s, the plan 1.803 s)
    assert r.time_optimal_duration == pytest.approx(retimed.duration, rel=1e-12)
    assert r.rate_window > 0.0 and r.speed_scale >= MIN_SPEED_SCALE
    # the via point: a knot of the retimed motion, later than TOPP-RA passes it
    assert len(r.via_times) == 1 and r.via_times[0] > retimed.via_times[0]
    assert r.via_times[0] == pytest.approx(knots[np.abs(knots - r.via_times[0]).argmin()])
    # the verification of the bounded problem (dense and certified) passes it
    per_segment = int(np.ceil(1001 / traj.durations.shape[1]))
    assert verify_trajectory(tight, traj, per_segment).passed


def test_a_tighter_rate_bound_gives_a_longer_retiming(paper, rate_bounded):
    """1000, 600, 300 N·m/s: longer each time; at 600 and 300 the rates set the speed scale."""
    problem, _, trajectory = paper
    _, loose = rate_bounded  # 1000 N·m/s: the torque limits set its speed scale
    durations = [loose.duration]
    for rate in (600.0, 300.0, (1000.0, 300.0, 300.0)):
        tight = bounded(problem, rate)
        r = retime(tight, trajectory)
        limit = tight.torque_rate_limits
        smooth = torque_smoothness(tight, r.trajectory, 40)
        assert (smooth.max_abs_rate <= limit).all()
        over, steps = rate_excess(smooth, limit, tight.robot.torque_limits)
        assert not over.any() and not steps.any()
        # the bound binds at the check's samples, with the first margin: λ's rate part
        assert r.torque_rate_ratio == pytest.approx(1.0 - DEFAULT_MARGIN, abs=1e-6)
        assert r.margin == DEFAULT_MARGIN and r.max_torque_ratio <= 1.0
        durations.append(r.duration)
    # 1.258 s < 1.337 s < 1.619 s (< the plan's 1.803 s); a bound per joint, joint 2's and
    # 3's at 300 N·m/s, in between (1.492 s)
    assert durations[0] < durations[1] < durations[2] < trajectory.total_time[0]
    assert durations[1] < durations[3] < durations[2]


def test_without_a_rate_bound_the_retiming_is_toppra_s_unchanged(paper, retimed):
    """No bound: the same numbers as before the key existed, whatever the key's spelling."""
    problem, _, trajectory = paper
    assert problem.torque_rate_limits is None
    assert retimed.duration == pytest.approx(1.1528222815888884, rel=1e-9)
    unset = bounded(problem, None)
    again = retime(unset, trajectory)
    np.testing.assert_array_equal(again.trajectory.coefficients, retimed.trajectory.coefficients)
    np.testing.assert_array_equal(again.trajectory.durations, retimed.trajectory.durations)
    assert again.duration == retimed.duration and again.via_times == retimed.via_times
    for r in (retimed, again):
        assert r.max_torque_rate is None and r.torque_rate_ratio is None
        assert r.time_law is None and r.rate_window is None
        assert r.speed_scale is None and r.time_optimal_duration is None


def test_an_impossible_rate_bound_is_refused_naming_the_bound(paper):
    problem, _, trajectory = paper
    tight = bounded(problem, 1.0)  # 1 N·m/s: a thousandth of a torque limit a second
    with pytest.raises(RetimeError, match=r"max_torque_rate: 1 N·m/s") as caught:
        retime(tight, trajectory)
    assert caught.value.status == "over the rate bound"
    assert "speed scale of at least" in str(caught.value)
    with pytest.raises(ValueError, match="at least 4 under a torque-rate bound"):
        retime(tight, trajectory, grid_points=3)


def test_the_smoothing_s_pieces():
    """The moving average is exact with odd ends; the ramp is C¹; a line stays a line."""
    t = np.array([0.0, 0.1, 0.35, 0.5, 0.8, 1.0])
    np.testing.assert_allclose(_moving_average(t, 2.0 * t, 0.3)[:-1], 2.0 * t[:-1], atol=1e-12)
    # a hat y = t (1 - t) sampled finely: its mean, by quadrature, with y(-t) = -y(t)
    fine = np.linspace(0.0, 1.0, 2001)
    hat = fine * (1 - fine)
    got = _moving_average(fine, hat, 0.2)
    for i in (0, 50, 1000, 1990, 2000):
        z = np.linspace(fine[i] - 0.1, fine[i] + 0.1, 20001)
        odd = np.where(z < 0, z * (1 + z), np.where(z > 1, (z - 2) * (z - 1), z * (1 - z)))
        assert got[i] == pytest.approx(odd.mean(), abs=1e-6)
    assert got[0] == 0.0 and abs(got[-1]) < 1e-15  # at rest at both ends
    r = np.array([1e-3, 0.5, 1.0 - 1e-9, 1.0, 1.0 + 1e-9, 2.0, 100.0])
    value, slope = _ramp(r)
    np.testing.assert_allclose(value[[2, 3, 4]], 0.75, atol=1e-8)  # continuous at r = 1
    np.testing.assert_allclose(slope[[2, 3, 4]], 0.25, atol=1e-8)  # and so is its slope
    h = 1e-7
    np.testing.assert_allclose(slope, (_ramp(r + h)[0] - _ramp(r - h)[0]) / (2 * h), rtol=1e-4)
    np.testing.assert_allclose(value[0], 0.75 * 0.1)  # x ∝ σ^(4/3): constant path jerk
    assert value[-1] == pytest.approx(1 - 0.25 / 100)


def test_the_time_law_s_segments_are_the_plan_itself_at_its_own_law(paper):
    """The plan's law on the grid, at its own times: Hermite segments that are the plan.

    Quadrature instead of the plan's times: the same durations, to 1e-9 away from the ends.
    """
    _, _, trajectory = paper
    path = _PlanPath(trajectory)
    grid = np.linspace(0.0, 1.0, 301)
    vias = path.parameter_of(np.cumsum(trajectory.durations[0])[:-1])
    grid = np.unique(np.concatenate([grid, vias]))
    p, dp, ddp = path.derivatives(grid)
    s = path.time_of(grid)
    s[[0, -1]] = 0.0, path.end
    _, first, second = sigma_of(path.order, s / path.end)
    x, u = (first / path.end) ** 2, second / path.end**2
    law = _time_law(grid, p, dp, ddp, x, u, s)
    assert law is not None
    t = np.linspace(0.0, path.end, 777)
    a, b = law.at(t), trajectory.at(t)
    np.testing.assert_allclose(a.q, b.q, atol=1e-10)
    np.testing.assert_allclose(a.qd, b.qd, atol=1e-8)
    np.testing.assert_allclose(a.qdd, b.qdd, atol=1e-5)
    quadrature = _time_law(grid, p, dp, ddp, x, u)
    assert quadrature is not None
    got, exact = quadrature.durations[0], np.diff(s)
    np.testing.assert_allclose(got[30:-30], exact[30:-30], rtol=1e-9)  # 4e-12
    # near the ends x ∝ σ^(4/3) is no cubic (and the first and last intervals are
    # modelled as that power law, as the smoothed laws' ramps are)
    np.testing.assert_allclose(got[2:-2], exact[2:-2], rtol=1e-4)
    np.testing.assert_allclose(got[[0, -1]], exact[[0, -1]], rtol=0.05)
    assert _time_law(grid, p, dp, ddp, -x, u) is None  # no speed inside: no law
