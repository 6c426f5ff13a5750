"""Torque rates and knot steps (planner.task.smoothness) against Pinocchio and the Lagrangian."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import ref_mass_matrix, ref_torque
from plans import FREE_GENES

import planner
from planner.task.retiming import hermite_segments
from planner.task.smoothness import MIN_SAMPLES_PER_SEGMENT, torque_smoothness
from planner.task.trajectory import Trajectory


def _states(rng, count, n):
    return tuple(rng.uniform(-2.0, 2.0, (count, n)) for _ in range(4))


@pytest.mark.parametrize("name", ["paper", "ur5_shelf", "panda_table"])
def test_torque_rates_are_pinocchios_analytic_derivatives(name):
    """dτ/dt = ∂τ/∂q q̇ + ∂τ/∂v q̈ + M q⃛ with computeRNEADerivatives' ∂τ/∂q, ∂τ/∂v and M."""
    problem = planner.build_problem(planner.load_scenario(f"builtin:{name}.toml"))
    model = problem.robot.model
    data = model.createData()
    q, qd, qdd, qddd = _states(np.random.default_rng(3), 40, model.nq)
    rates = problem.dynamics.torque_rates(q, qd, qdd, qddd)
    for i in range(len(q)):
        dq, dv, mass = pin.computeRNEADerivatives(model, data, q[i], qd[i], qdd[i])
        mass = np.triu(mass) + np.triu(mass, 1).T  # Pinocchio fills the upper triangle
        ref = dq @ qd[i] + dv @ qdd[i] + mass @ qddd[i]
        np.testing.assert_allclose(rates[i], ref, rtol=0, atol=1e-8 * (1 + np.abs(ref).max()))


def test_torque_rate_is_the_time_derivative_of_the_lagrangian_torque(problem):
    """Along q(t) = a random quintic, dτ/dt equals d/dt of the closed-form τ (Richardson)."""
    rng = np.random.default_rng(5)
    c = rng.uniform(-1.0, 1.0, (3, 6))

    def state(t, d):  # d-th time derivative of the quintic
        p = np.polynomial.polynomial
        return np.array([p.polyval(t, p.polyder(ci, d)) if d else p.polyval(t, ci) for ci in c])

    def tau(t):
        return ref_torque(state(t, 0), state(t, 1), state(t, 2))

    for t in (0.1, 0.6, 1.3):
        h = 1e-3  # two central differences, Richardson-extrapolated: O(h^4)
        d1 = (tau(t + h) - tau(t - h)) / (2 * h)
        d2 = (tau(t + h / 2) - tau(t - h / 2)) / h
        ref = (4 * d2 - d1) / 3
        s = [state(t, d)[None] for d in range(4)]
        rate = problem.dynamics.torque_rates(*s)[0]
        np.testing.assert_allclose(rate, ref, rtol=0, atol=1e-7 * (1 + np.abs(ref).max()))


def test_the_rate_is_zero_at_rest_and_the_mass_matrix_times_the_jerk_from_rest(problem):
    rng = np.random.default_rng(8)
    q = rng.uniform(-np.pi, np.pi, (20, 3))
    zero = np.zeros_like(q)
    np.testing.assert_array_equal(problem.dynamics.torque_rates(q, zero, zero, zero), 0.0)
    jerk = rng.uniform(-5, 5, (20, 3))
    rates = problem.dynamics.torque_rates(q, zero, zero, jerk)
    ref = np.array([ref_mass_matrix(qi)[0] @ ji for qi, ji in zip(q, jerk, strict=True)])
    # the central difference's rounding: ~1e-15 of the gravity torque over the step
    np.testing.assert_allclose(rates, ref, rtol=0, atol=1e-8)


def test_segment_samples_are_the_trajectory_with_both_ends_and_its_jerk(problem):
    traj = problem.trajectory(np.stack([FREE_GENES, FREE_GENES * 0.9]))
    k = 7
    s = traj.sample_segments(k)
    b, segments = traj.durations.shape
    assert s.q.shape == (b, segments, k + 1, 3) and s.t.shape == (b, segments, k + 1)
    ends = np.cumsum(traj.durations, axis=1)
    np.testing.assert_allclose(s.t[:, :, 0], ends - traj.durations, atol=1e-15)
    np.testing.assert_allclose(s.t[:, :, -1], ends, atol=1e-12)
    inner = s.t[:, :, 1:-1].reshape(b, -1)
    at = traj.at(inner)
    for mine, ref in ((s.q, at.q), (s.qd, at.qd), (s.qdd, at.qdd)):
        np.testing.assert_allclose(mine[:, :, 1:-1].reshape(b, -1, 3), ref, atol=1e-12)
    # the jerk: 6 c3 + 24 c4 tau + 60 c5 tau^2 in local time
    tau = s.t - (ends - traj.durations)[:, :, None]
    c = traj.coefficients  # (B, S, n, 6)
    ref = (
        6 * c[..., None, :, 3]
        + 24 * c[..., None, :, 4] * tau[..., None]
        + 60 * c[..., None, :, 5] * tau[..., None] ** 2
    )
    np.testing.assert_allclose(s.qddd, ref, atol=1e-9)
    with pytest.raises(ValueError, match="samples_per_segment"):
        traj.sample_segments(0)


def test_the_paper_family_has_no_torque_steps_and_its_rate_converges(problem):
    """The quartic-quintic plan is C² (acceleration carried over at the via point)."""
    traj = problem.trajectory(FREE_GENES)
    coarse = torque_smoothness(problem, traj, 50)
    fine = torque_smoothness(problem, traj, 5000)
    assert coarse.max_jump < 1e-9 and fine.max_jump < 1e-9
    assert np.all(coarse.max_abs_rate <= fine.max_abs_rate * (1 + 1e-12))
    np.testing.assert_allclose(coarse.max_abs_rate, fine.max_abs_rate, rtol=2e-3)
    assert coarse.samples_per_segment == 50
    assert torque_smoothness(problem, traj, 1).samples_per_segment == MIN_SAMPLES_PER_SEGMENT
    # the rate's time is where the fine sampling's largest rate is, to its sampling
    assert 0.0 <= fine.rate_time <= float(traj.total_time[0])
    s = traj.sample_segments(5000)
    worst = np.abs(problem.dynamics.torque_rates(s.q[0], s.qd[0], s.qdd[0], s.qddd[0]))
    at = s.t[0].reshape(-1)[np.argmax(worst.reshape(-1, 3).max(axis=1))]
    assert fine.rate_time == pytest.approx(at)


def test_an_acceleration_step_at_a_knot_is_a_torque_step_of_m_times_it(problem):
    """At rest at a knot, τ⁺ - τ⁻ = M(q) (q̈⁺ - q̈⁻) exactly (the Lagrangian's M)."""
    q0 = np.array([0.4, -0.8, 1.1])
    knots = np.array([0.0, 0.5, 1.2])
    q = np.stack([q0 - 0.01, q0, q0 + 0.02])
    qd = np.zeros((3, 3))
    before, after = np.array([0.3, -1.0, 2.0]), np.array([-1.5, 0.5, 0.7])
    start = np.stack([np.zeros(3), after])
    end = np.stack([before, np.zeros(3)])
    traj = hermite_segments(knots, q, qd, start, end)
    smooth = torque_smoothness(problem, traj, 20)
    np.testing.assert_allclose(
        smooth.max_abs_jump, np.abs(ref_mass_matrix(q0)[0] @ (after - before)), atol=1e-10
    )
    one = Trajectory(coefficients=traj.coefficients[:, :1], durations=traj.durations[:, :1])
    np.testing.assert_array_equal(torque_smoothness(problem, one, 20).max_abs_jump, 0.0)


def test_bad_arguments_are_rejected(problem):
    two = problem.trajectory(np.stack([FREE_GENES, FREE_GENES]))
    with pytest.raises(ValueError, match="one trajectory"):
        torque_smoothness(problem, two, 10)
    with pytest.raises(ValueError, match="samples_per_segment"):
        torque_smoothness(problem, two.select(0), 0)
