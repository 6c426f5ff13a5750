"""Polynomial segments: boundary conditions, via-point continuity, the paper's misprints."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import poly_eval, solve_polynomial
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.task.trajectory import Trajectory, quartic_coefficients, quintic_coefficients

value = st.floats(-5.0, 5.0, allow_nan=False)
duration = st.floats(0.2, 5.0, allow_nan=False)


def paper_quartic(e0, v0, a0, e1, v1, T):
    """The paper's printed eqs 17-21, verbatim."""
    a3 = (4 * e1 - v1 * T - 4 * e0 - 3 * a0 * T**2) / T**3
    a4 = (v1 * T - 3 * e1 + 3 * e0 + 2 * a0 * T + a0 * T**2 / 2) / T**4
    return np.array([e0, v0, a0 / 2, a3, a4])


def paper_quintic(e0, v0, a0, e1, v1, a1, T):
    """The paper's printed eqs 30-35, verbatim."""
    b3 = (20 * e1 - 20 * e0 - (8 * v1 + 12 * a0) * T - (3 * a0 - a1) * T**2) / (2 * T**3)
    b4 = (30 * e0 - 30 * e1 + (14 * v1 + 16 * a0) * T + (3 * a0 - 2 * a1) * T**2) / (2 * T**4)
    b5 = (12 * e1 - 12 * e0 - (6 * v1 + 6 * a0) * T - (a0 - a1) * T**2) / (2 * T**5)
    return np.array([e0, v0, a0 / 2, b3, b4, b5])


def scale(*values: float) -> float:
    return 1.0 + max(abs(v) for v in values)


# --- single segments --------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(q0=value, v0=value, a0=value, q1=value, v1=value, T=duration)
def test_quartic_boundary_conditions(q0, v0, a0, q1, v1, T):
    c = quartic_coefficients(
        np.array(q0), np.array(v0), np.array(a0), np.array(q1), np.array(v1), np.array(T)
    )
    assert c.shape == (5,)
    tol = 1e-9 * scale(q0, v0, a0, q1, v1) / min(T, 1.0) ** 2
    np.testing.assert_allclose(poly_eval(c, 0.0), [q0, v0, a0], rtol=0, atol=tol)
    np.testing.assert_allclose(poly_eval(c, T)[:2], [q1, v1], rtol=0, atol=tol)
    # and it is the unique solution of the 5x5 constraint system
    np.testing.assert_allclose(
        c, solve_polynomial([q0, v0, a0], [q1, v1], T), rtol=1e-7, atol=tol / min(T, 1.0) ** 2
    )


@settings(max_examples=200, deadline=None)
@given(q0=value, v0=value, a0=value, q1=value, v1=value, a1=value, T=duration)
def test_quintic_boundary_conditions(q0, v0, a0, q1, v1, a1, T):
    args = [np.array(x) for x in (q0, v0, a0, q1, v1, a1, T)]
    c = quintic_coefficients(*args)
    assert c.shape == (6,)
    tol = 1e-9 * scale(q0, v0, a0, q1, v1, a1) / min(T, 1.0) ** 2
    np.testing.assert_allclose(poly_eval(c, 0.0), [q0, v0, a0], rtol=0, atol=tol)
    np.testing.assert_allclose(poly_eval(c, T), [q1, v1, a1], rtol=0, atol=tol)
    np.testing.assert_allclose(
        c, solve_polynomial([q0, v0, a0], [q1, v1, a1], T), rtol=1e-7, atol=tol / min(T, 1.0) ** 3
    )


def test_coefficients_are_batched_elementwise():
    rng = np.random.default_rng(0)
    q0, v0, a0, q1, v1, a1 = rng.normal(size=(6, 4, 3))
    T = rng.uniform(0.5, 3.0, (4, 1))
    c4 = quartic_coefficients(q0, v0, a0, q1, v1, T)
    c5 = quintic_coefficients(q0, v0, a0, q1, v1, a1, T)
    assert c4.shape == (4, 3, 5) and c5.shape == (4, 3, 6)
    for b in range(4):
        for j in range(3):
            np.testing.assert_allclose(
                c4[b, j],
                solve_polynomial([q0[b, j], v0[b, j], a0[b, j]], [q1[b, j], v1[b, j]], T[b, 0]),
                atol=1e-10,
            )
            np.testing.assert_allclose(
                c5[b, j],
                solve_polynomial(
                    [q0[b, j], v0[b, j], a0[b, j]], [q1[b, j], v1[b, j], a1[b, j]], T[b, 0]
                ),
                atol=1e-10,
            )


def test_paper_eq20_21_wrong_with_initial_velocity_or_acceleration():
    """Printed eqs 20/21 miss the end conditions when V0 or A0 != 0, and agree when both are 0."""
    rng = np.random.default_rng(1)
    for _ in range(20):
        e0, e1, v1 = rng.uniform(-2, 2, 3)
        T = rng.uniform(0.5, 3.0)
        # V0 = A0 = 0: the paper's formulas are right (this is the first segment)
        ok = paper_quartic(e0, 0.0, 0.0, e1, v1, T)
        np.testing.assert_allclose(ok, quartic_coefficients(e0, 0.0, 0.0, e1, v1, T), atol=1e-12)
        np.testing.assert_allclose(poly_eval(ok, T)[:2], [e1, v1], atol=1e-10)
        for v0, a0 in [
            (rng.uniform(0.5, 2), 0.0),
            (0.0, rng.uniform(0.5, 2)),
            (rng.uniform(0.5, 2), rng.uniform(0.5, 2)),
        ]:
            bad = paper_quartic(e0, v0, a0, e1, v1, T)
            end = poly_eval(bad, T)[:2]
            assert np.max(np.abs(end - [e1, v1])) > 1e-3, (v0, a0)


def test_paper_eq33_35_wrong_with_initial_velocity():
    """Printed eqs 33-35 (A0 where V0 belongs) miss the goal when V0 != A0."""
    rng = np.random.default_rng(2)
    for _ in range(20):
        e0, e1, v1, a1 = rng.uniform(-2, 2, 4)
        T = rng.uniform(0.5, 3.0)
        same = rng.uniform(-2, 2)  # V0 == A0: the misprint is harmless
        np.testing.assert_allclose(
            paper_quintic(e0, same, same, e1, v1, a1, T),
            quintic_coefficients(e0, same, same, e1, v1, a1, T),
            atol=1e-10,
        )
        v0, a0 = rng.uniform(0.5, 2), -rng.uniform(0.5, 2)
        end = poly_eval(paper_quintic(e0, v0, a0, e1, v1, a1, T), T)
        assert np.max(np.abs(end - [e1, v1, a1])) > 1e-3


# --- whole trajectories -----------------------------------------------------------------


def random_trajectory_data(rng: np.random.Generator, b: int, m: int, n: int = 3):
    q_start = rng.uniform(-np.pi, np.pi, n)
    q_via = rng.uniform(-np.pi, np.pi, (b, m, n))
    v_via = rng.uniform(-3, 3, (b, m, n))
    q_goal = rng.uniform(-np.pi, np.pi, (b, n))
    durations = rng.uniform(0.5, 3.0, (b, m + 1))
    return q_start, q_via, v_via, q_goal, durations


@pytest.mark.parametrize("m", [1, 2, 3])
def test_through_vias_conditions(m):
    rng = np.random.default_rng(10 + m)
    b, n = 5, 3
    q_start, q_via, v_via, q_goal, T = random_trajectory_data(rng, b, m, n)
    traj = Trajectory.through_vias(q_start, q_via, v_via, q_goal, T)
    c = traj.coefficients
    assert c.shape == (b, m + 1, n, 6)
    np.testing.assert_array_equal(c[:, :m, :, 5], 0.0)  # the first m segments are quartic
    tol = 1e-9
    for i in range(b):
        # start at rest at q_start
        np.testing.assert_allclose(
            poly_eval(c[i, 0], 0.0).T, [q_start, 0 * q_start, 0 * q_start], atol=tol
        )
        for k in range(m):
            left = poly_eval(c[i, k], T[i, k])  # (n, 3): end of segment k
            right = poly_eval(c[i, k + 1], 0.0)  # start of segment k + 1
            np.testing.assert_allclose(left[:, 0], q_via[i, k], atol=tol)
            np.testing.assert_allclose(left[:, 1], v_via[i, k], atol=tol)
            np.testing.assert_allclose(right[:, 0], q_via[i, k], atol=tol)
            np.testing.assert_allclose(right[:, 1], v_via[i, k], atol=tol)
            np.testing.assert_allclose(left[:, 2], right[:, 2], atol=1e-8)  # acceleration C2
        goal = poly_eval(c[i, m], T[i, m])
        np.testing.assert_allclose(goal.T, [q_goal[i], 0 * q_goal[i], 0 * q_goal[i]], atol=tol)


@pytest.mark.parametrize("m", [1, 2, 3])
def test_through_vias_matches_generic_linear_solve(m):
    """Chain the segments by solving each constraint system with numpy.linalg.solve."""
    rng = np.random.default_rng(20 + m)
    q_start, q_via, v_via, q_goal, T = random_trajectory_data(rng, 3, m)
    traj = Trajectory.through_vias(q_start, q_via, v_via, q_goal, T)
    for i in range(3):
        for j in range(3):
            q0, v0, a0 = q_start[j], 0.0, 0.0
            for k in range(m):
                ref = solve_polynomial([q0, v0, a0], [q_via[i, k, j], v_via[i, k, j]], T[i, k])
                np.testing.assert_allclose(traj.coefficients[i, k, j, :5], ref, atol=1e-9)
                q0, v0 = q_via[i, k, j], v_via[i, k, j]
                a0 = poly_eval(ref, T[i, k])[2]
            ref = solve_polynomial([q0, v0, a0], [q_goal[i, j], 0.0, 0.0], T[i, m])
            np.testing.assert_allclose(traj.coefficients[i, m, j], ref, atol=1e-8)


def test_via_acceleration_is_eq22():
    rng = np.random.default_rng(30)
    q_start, q_via, v_via, q_goal, T = random_trajectory_data(rng, 4, 1)
    traj = Trajectory.through_vias(q_start, q_via, v_via, q_goal, T)
    a = traj.coefficients[:, 0]
    eq22 = 2 * a[..., 2] + 6 * a[..., 3] * T[:, :1] + 12 * a[..., 4] * T[:, :1] ** 2
    np.testing.assert_allclose(2 * traj.coefficients[:, 1, :, 2], eq22, atol=1e-10)


def test_durations_shape_is_checked():
    rng = np.random.default_rng(31)
    q_start, q_via, v_via, q_goal, T = random_trajectory_data(rng, 2, 2)
    with pytest.raises(ValueError, match="durations"):
        Trajectory.through_vias(q_start, q_via, v_via, q_goal, T[:, :2])


@pytest.mark.parametrize("m", [1, 3])
@pytest.mark.parametrize("k", [1, 7, 50])
def test_sample_count_times_and_agreement_with_at(m, k):
    rng = np.random.default_rng(40 + m + k)
    b = 4
    q_start, q_via, v_via, q_goal, T = random_trajectory_data(rng, b, m)
    traj = Trajectory.through_vias(q_start, q_via, v_via, q_goal, T)
    s = traj.sample(k)
    n_samples = (m + 1) * k + 1
    assert s.t.shape == (b, n_samples)
    assert s.q.shape == s.qd.shape == s.qdd.shape == (b, n_samples, 3)
    np.testing.assert_allclose(s.t[:, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(s.t[:, -1], T.sum(axis=1), atol=1e-12)
    assert np.all(np.diff(s.t, axis=1) > 0)
    # uniform within each segment: k intervals of T_seg / k
    for i in range(b):
        for seg in range(m + 1):
            dt = np.diff(s.t[i, seg * k : (seg + 1) * k + 1])
            np.testing.assert_allclose(dt, T[i, seg] / k, atol=1e-12)
    a = traj.at(s.t)
    np.testing.assert_allclose(a.q, s.q, atol=1e-9)
    np.testing.assert_allclose(a.qd, s.qd, atol=1e-9)
    np.testing.assert_allclose(a.qdd, s.qdd, atol=1e-7)
    np.testing.assert_allclose(s.q[:, 0], np.broadcast_to(q_start, (b, 3)), atol=1e-12)
    np.testing.assert_allclose(s.q[:, -1], q_goal, atol=1e-9)


def test_at_hits_vias_and_holds_outside():
    rng = np.random.default_rng(50)
    m = 2
    q_start, q_via, v_via, q_goal, T = random_trajectory_data(rng, 1, m)
    traj = Trajectory.through_vias(q_start, q_via, v_via, q_goal, T)
    ends = np.cumsum(T[0])
    s = traj.at(np.concatenate([[-1.0, 0.0], ends, [ends[-1] + 2.0]]))
    np.testing.assert_allclose(s.q[0, 0], q_start, atol=1e-12)
    np.testing.assert_allclose(s.q[0, 1], q_start, atol=1e-12)
    np.testing.assert_allclose(s.q[0, 2 : 2 + m], q_via[0], atol=1e-9)
    np.testing.assert_allclose(s.qd[0, 2 : 2 + m], v_via[0], atol=1e-9)
    np.testing.assert_allclose(s.q[0, -2:], np.stack([q_goal[0]] * 2), atol=1e-9)
    for i in (0, 1, -2, -1):
        np.testing.assert_allclose(s.qd[0, i], 0.0, atol=1e-9)
        np.testing.assert_allclose(s.qdd[0, i], 0.0, atol=1e-8)
    np.testing.assert_allclose(traj.total_time, T.sum(axis=1))
    np.testing.assert_allclose(traj.segment_starts[0], np.concatenate([[0.0], ends[:-1]]))


def test_derivatives_consistent_with_finite_differences():
    rng = np.random.default_rng(60)
    q_start, q_via, v_via, q_goal, T = random_trajectory_data(rng, 2, 2)
    traj = Trajectory.through_vias(q_start, q_via, v_via, q_goal, T)
    t = rng.uniform(0.01, T.sum(axis=1).min() - 0.01, 30)
    h = 1e-5
    mid, lo, hi = traj.at(t), traj.at(t - h), traj.at(t + h)
    np.testing.assert_allclose(mid.qd, (hi.q - lo.q) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(mid.qdd, (hi.qd - lo.qd) / (2 * h), atol=1e-5)


def test_select_returns_one_trajectory():
    rng = np.random.default_rng(70)
    data = random_trajectory_data(rng, 3, 1)
    traj = Trajectory.through_vias(*data)
    one = traj.select(1)
    assert one.batch == 1
    np.testing.assert_array_equal(one.sample(5).q[0], traj.sample(5).q[1])


def test_take_is_sampling_then_taking():
    """Taking rows (indices or a mask) commutes with sampling."""
    rng = np.random.default_rng(71)
    traj = Trajectory.through_vias(*random_trajectory_data(rng, 4, 2))
    s = traj.sample(7)
    for rows in (np.array([3, 0]), np.array([False, True, True, False])):
        sub = traj.take(rows)
        assert sub.batch == len(s.q[rows])
        for got, want in zip(sub.sample(7), s.take(rows), strict=True):
            np.testing.assert_array_equal(got, want)
