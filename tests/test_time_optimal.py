"""planner.task.time_optimal, the compiled TOPP-RA, against closed forms and toppra."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import planner
from planner.model.dynamics import rnea_function
from planner.task.retiming import _PlanPath, _toppra_path
from planner.task.time_optimal import (
    COSINE,
    SMOOTHSTEP,
    controllable_into,
    fraction_of,
    path_derivatives,
    path_order,
    sigma_of,
    time_optimal_durations,
)
from planner.task.trajectory import Trajectory


def _run(grid, a, b, g, limit, speed_x=None):
    rows, points, _ = a.shape
    if speed_x is None:
        speed_x = np.full((rows, points), np.inf)
    x, duration = np.empty((rows, points)), np.empty(rows)
    controllable_into(
        np.ascontiguousarray(np.broadcast_to(grid, (rows, points))),
        a, b, g, -limit, limit, speed_x, x, duration, 0, rows, 1,
    )  # fmt: skip
    return x, duration


def test_a_double_integrator_takes_the_bang_bang_time():
    # tau = I q'' along q = L sigma without gravity:
    # |u| <= tau_max / (I L), T = 2 sqrt(I L / tau_max)
    inertia, length, tau_max = 0.7, 1.3, 2.0
    grid = np.linspace(0.0, 1.0, 101)
    a = np.full((1, 101, 1), inertia * length)
    zero = np.zeros_like(a)
    x, duration = _run(grid, a, zero, zero, np.array([tau_max]))
    assert duration[0] == pytest.approx(2.0 * math.sqrt(inertia * length / tau_max), rel=1e-12)
    u = tau_max / (inertia * length)
    np.testing.assert_allclose(x[0], 2.0 * u * np.minimum(grid, 1.0 - grid), atol=1e-12)


def test_a_speed_limit_makes_the_profile_a_trapezoid():
    # u_max = 2.5, sigma_dot <= 1: accelerate over [0, 0.2], cruise, brake: T = 1 / 1 + 1 / 2.5
    grid = np.linspace(0.0, 1.0, 101)
    a = np.full((1, 101, 1), 1.0)
    zero = np.zeros_like(a)
    x, duration = _run(grid, a, zero, zero, np.array([2.5]), np.ones((1, 101)))
    assert duration[0] == pytest.approx(1.4, rel=1e-12)
    assert x[0].max() == pytest.approx(1.0)


def test_gravity_over_a_limit_leaves_no_parameterization():
    grid = np.linspace(0.0, 1.0, 11)
    a = np.ones((2, 11, 1))
    g = np.zeros_like(a)
    # row 1 stops on the path (q' = 0, so a = 0) where gravity needs 3 N·m: limit 2
    a[1, 5] = 0.0
    g[1, 5] = 3.0
    x, duration = _run(grid, a, np.zeros_like(a), g, np.array([2.0]))
    assert np.isfinite(duration[0])
    assert duration[1] == math.inf
    assert np.isnan(x[1]).all()


def test_parameter_maps_invert_and_differentiate():
    x = np.linspace(0.0, 1.0, 41)
    for order in (SMOOTHSTEP, COSINE):
        sigma, d1, d2 = sigma_of(order, x)
        back = fraction_of(order, sigma)
        # sigma is flat (as (1 - x)^3) at the end: x to 2e-6 there, sigma to rounding
        np.testing.assert_allclose(back, x, atol=2e-6)
        np.testing.assert_allclose(sigma_of(order, back)[0], sigma, rtol=0, atol=4e-15)
        h = 1e-6
        inner = x[1:-1]
        num1 = (sigma_of(order, inner + h)[0] - sigma_of(order, inner - h)[0]) / (2 * h)
        num2 = (sigma_of(order, inner + h)[1] - sigma_of(order, inner - h)[1]) / (2 * h)
        np.testing.assert_allclose(d1[1:-1], num1, atol=1e-7)
        np.testing.assert_allclose(d2[1:-1], num2, atol=1e-6)
    with pytest.raises(ValueError, match="order"):
        sigma_of(4, x)


def _random_plans(problem, seed, count):
    """``count`` random chromosomes' trajectories, goal reachable (collisions do not matter)."""
    genes = problem.chromosome.random(np.random.default_rng(seed), 8 * count)
    traj = problem.trajectory(genes)
    ok = np.flatnonzero(np.isfinite(traj.coefficients).all(axis=(1, 2, 3)))[:count]
    assert len(ok) == count
    return Trajectory(coefficients=traj.coefficients[ok], durations=traj.durations[ok])


@pytest.fixture(scope="module")
def paper_plans():
    """The paper's problem and 6 random plans of it."""
    problem = planner.build_problem(planner.load_scenario())
    return problem, _random_plans(problem, 3, 6)


def test_batched_path_derivatives_are_the_single_path_ones(paper_plans):
    _, traj = paper_plans
    sigma = np.linspace(0.0, 1.0, 57)
    order = int(path_order(traj)[0])
    assert (path_order(traj) == SMOOTHSTEP).all()  # the paper's family: zero end accelerations
    q, q1, q2 = path_derivatives(traj, sigma, order)
    for r in range(traj.batch):
        one = _PlanPath(traj.select(r))
        assert one.order == order
        p, p1, p2 = one.derivatives(sigma)
        np.testing.assert_allclose(q[r], p, rtol=0, atol=1e-12)
        np.testing.assert_allclose(q1[r], p1, rtol=1e-9, atol=1e-9)
        # d2q/dsigma2 grows as sigma^(-2/3) at the ends (q has a sigma^(4/3) term there);
        # where it is read a millionth of T inside, x(sigma) is known to 2e-6 only
        np.testing.assert_allclose(q2[r, 1:-1], p2[1:-1], rtol=1e-9, atol=1e-6)
        np.testing.assert_allclose(q2[r, [0, -1]], p2[[0, -1]], rtol=1e-4)


def _toppra(problem, traj, grid, margin):
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    robot = problem.robot
    n = robot.nq
    tau = robot.torque_limits * (1.0 - margin)
    cons = [
        constraint.JointTorqueConstraint(
            rnea_function(robot.model),
            np.column_stack([-tau, tau]),
            np.zeros(n),
            discretization_scheme=constraint.DiscretizationType.Interpolation,
        )
    ]
    if problem.scenario.constraints.velocity_limits:
        v = robot.velocity_limits * (1.0 - margin)
        cons.append(constraint.JointVelocityConstraint(np.column_stack([-v, v])))
    instance = algo.TOPPRA(
        cons, _toppra_path(traj), gridpoints=grid, solver_wrapper="seidel",
        parametrizer="ParametrizeConstAccel",
    )  # fmt: skip
    instance.compute_parameterization(0.0, 0.0)
    sd = instance.problem_data.sd_vec
    if sd is None:
        return None, math.inf
    sd = np.maximum(np.asarray(sd, dtype=float), 0.0)
    return sd**2, float((2 * np.diff(grid) / (sd[:-1] + sd[1:])).sum())


@pytest.mark.parametrize("scenario", ["paper", "so100_desk"])
def test_durations_equal_toppras_on_the_same_grid(scenario):
    pytest.importorskip("toppra")
    problem = planner.build_problem(planner.load_scenario(f"builtin:{scenario}.toml"))
    traj = _random_plans(problem, 5, 5)
    points, margin = 60, 0.002
    durations = time_optimal_durations(problem, traj, points, margin)
    grid = np.linspace(0.0, 1.0, points)
    finite = 0
    for r in range(traj.batch):
        _, d_ref = _toppra(problem, traj.select(r), grid, margin)
        if math.isinf(d_ref):
            assert durations[r] == math.inf
            continue
        finite += 1
        # toppra's forward pass lowers each x_(i+1) by 1e-8 (its TINY) against rounding:
        # it is longer, by 0.4-6 ppm on these paths; nowhere shorter
        assert durations[r] <= d_ref * (1 + 1e-12)
        assert durations[r] == pytest.approx(d_ref, rel=2e-5)
    assert finite >= 3
    if problem.scenario.constraints.velocity_limits:  # and they bind: faster without them
        sc = problem.scenario
        free = dataclasses.replace(
            sc, constraints=dataclasses.replace(sc.constraints, velocity_limits=False)
        )
        faster = time_optimal_durations(planner.build_problem(free), traj, points, margin)
        assert (faster < durations * 0.99).any()


def test_a_batch_is_its_rows_and_the_thread_count_does_not_matter(paper_plans):
    problem, traj = paper_plans
    whole = time_optimal_durations(problem, traj, 40)
    for r in range(traj.batch):
        one = time_optimal_durations(problem, traj.select(r), 40)
        assert one[0] == whole[r]
    assert np.isfinite(whole).sum() >= 3


def test_bad_arguments_are_rejected(paper_plans):
    problem, traj = paper_plans
    with pytest.raises(ValueError, match="points"):
        time_optimal_durations(problem, traj, 1)
    with pytest.raises(ValueError, match="margin"):
        time_optimal_durations(problem, traj, 10, margin=1.0)
