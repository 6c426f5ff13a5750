"""RNEA torques against an independent closed-form Lagrangian, and Table 1's gravity torques."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import (
    GRAVITY,
    PAPER_LENGTHS,
    PAPER_MASSES,
    PAPER_TORQUE_LIMITS,
    ref_gravity,
    ref_mass_matrix,
    ref_tip,
    ref_torque,
)

import planner
from planner.model.dynamics import Dynamics
from planner.model.kinematics import inverse_kinematics
from planner.model.robot import Robot
from planner.planar.dynamics import PlanarDynamics


def random_states(rng: np.random.Generator, count: int) -> tuple[np.ndarray, ...]:
    q = rng.uniform(-2 * np.pi, 2 * np.pi, (count, 3))
    qd = rng.uniform(-4.0, 4.0, (count, 3))
    qdd = rng.uniform(-10.0, 10.0, (count, 3))
    return q, qd, qdd


def test_robot_reads_the_paper_arm_from_the_urdf(robot):
    np.testing.assert_allclose(robot.link_lengths, PAPER_LENGTHS, atol=1e-12)
    np.testing.assert_allclose(robot.masses, PAPER_MASSES, atol=1e-12)
    np.testing.assert_allclose(robot.torque_limits, PAPER_TORQUE_LIMITS, atol=1e-12)
    assert robot.nq == 3 and robot.planar
    assert np.all(robot.upper_limits >= 2 * np.pi - 1e-9)
    assert np.all(robot.lower_limits <= -2 * np.pi + 1e-9)


def test_reference_mass_matrix_derivative_matches_finite_differences():
    """Self-check of the test's own Lagrangian: analytic dM/dq vs central differences."""
    rng = np.random.default_rng(11)
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, 3)
        _, dM = ref_mass_matrix(q)
        h = 1e-6
        for i in range(3):
            e = np.zeros(3)
            e[i] = h
            fd = (ref_mass_matrix(q + e)[0] - ref_mass_matrix(q - e)[0]) / (2 * h)
            np.testing.assert_allclose(dM[i], fd, atol=1e-7)


def test_reference_gravity_is_gradient_of_potential():
    """Self-check: G = dV/dq with V = g sum m_k y_k, by central differences."""
    rng = np.random.default_rng(12)

    def potential(q):
        from conftest import ref_points

        return GRAVITY * float(PAPER_MASSES @ ref_points(q)[1:, 1])

    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, 3)
        h = 1e-6
        fd = [(potential(q + h * e) - potential(q - h * e)) / (2 * h) for e in np.eye(3)]
        np.testing.assert_allclose(ref_gravity(q), fd, atol=1e-7)


def test_batched_rnea_matches_lagrangian(problem):
    rng = np.random.default_rng(2024)
    q, qd, qdd = random_states(rng, 200)
    tau = problem.dynamics.torques(q, qd, qdd)
    ref = np.array([ref_torque(*s) for s in zip(q, qd, qdd, strict=True)])
    np.testing.assert_allclose(tau, ref, rtol=0, atol=1e-9)


def test_single_rnea_matches_lagrangian_and_batch(problem):
    rng = np.random.default_rng(7)
    q, qd, qdd = random_states(rng, 30)
    batch = problem.dynamics.torques(q, qd, qdd)
    for i in range(len(q)):
        single = problem.dynamics.torque(q[i], qd[i], qdd[i])
        np.testing.assert_allclose(single, ref_torque(q[i], qd[i], qdd[i]), rtol=0, atol=1e-9)
        np.testing.assert_allclose(batch[i], single, rtol=0, atol=1e-12)


def test_batched_rnea_keeps_leading_shape(problem):
    rng = np.random.default_rng(3)
    q, qd, qdd = (a.reshape(4, 5, 3) for a in random_states(rng, 20))
    tau = problem.dynamics.torques(q, qd, qdd)
    assert tau.shape == (4, 5, 3)
    flat = problem.dynamics.torques(q.reshape(-1, 3), qd.reshape(-1, 3), qdd.reshape(-1, 3))
    np.testing.assert_array_equal(tau.reshape(-1, 3), flat)
    assert problem.dynamics.torques(
        np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3))
    ).shape == (0, 3)


def test_gravity_matches_lagrangian_and_rnea_at_rest(problem):
    rng = np.random.default_rng(5)
    for q in rng.uniform(-np.pi, np.pi, (20, 3)):
        g = problem.dynamics.gravity(q)
        np.testing.assert_allclose(g, ref_gravity(q), atol=1e-9)
        np.testing.assert_allclose(
            problem.dynamics.torque(q, np.zeros(3), np.zeros(3)), g, atol=1e-12
        )


def test_gravity_sign_horizontal_arm(problem):
    """Arm stretched along +x: joint 1 must push counter-clockwise (positive) to hold it."""
    g = problem.dynamics.gravity(np.zeros(3))
    x = np.cumsum(PAPER_LENGTHS)
    expected = [GRAVITY * PAPER_MASSES[k:] @ (x[k:] - (x[k - 1] if k else 0.0)) for k in range(3)]
    np.testing.assert_allclose(g, expected, atol=1e-12)
    assert g[0] > 0


def test_torques_independent_of_thread_count(robot):
    rng = np.random.default_rng(9)
    q, qd, qdd = random_states(rng, 500)
    one = Dynamics(robot, num_threads=1).torques(q, qd, qdd)
    two = Dynamics(robot, num_threads=2).torques(q, qd, qdd)
    np.testing.assert_array_equal(one, two)


# --- Table 1 (paper section 5): torques at rest are gravity torques --------------------


def test_table1_start_torques(problem):
    """theta = 60, 60, -80 deg exactly gives Table 1's t = 0 torques 11.691, -3.024, 3.156."""
    q = np.radians([60.0, 60.0, -80.0])
    tau = problem.dynamics.torque(q, np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(tau, [11.691, -3.024, 3.156], atol=0.01)


def test_table1_start_configuration_from_start_pose(problem):
    """The scenario's start pose (0.686, 2.268, 40 deg) is the 60/60/-80 deg configuration
    up to the 3-decimal rounding of the printed position, and gives the same torques."""
    np.testing.assert_allclose(np.degrees(problem.q_start), [60.0, 60.0, -80.0], atol=0.1)
    tau = problem.dynamics.torque(problem.q_start, np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(tau, [11.691, -3.024, 3.156], atol=0.01)


TABLE1_FINAL_Q = np.array([-3.125, 1.306, 4.364])
TABLE1_FINAL_TAU = np.array([-35.868, -6.442, -3.411])


def test_table1_final_torques_at_printed_angles(problem):
    """The printed (3-decimal) final angles already give the final torques within 0.01."""
    tau = problem.dynamics.torque(TABLE1_FINAL_Q, np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(tau, TABLE1_FINAL_TAU, atol=0.01)


def test_table1_final_torques_from_goal_ik(problem, robot):
    """Rebuild the final configuration from the paper's goal (-2, -0.5) by IK.

    theta_g is fitted to the printed angles (least squares over a fine grid around
    their sum), which removes their rounding: the IK configuration must reproduce the
    printed angles to rounding accuracy and the torques within 0.01 N·m.
    """
    goal = np.array([-2.0, -0.5])
    # the printed angles put E at the goal to rounding accuracy
    np.testing.assert_allclose(ref_tip(TABLE1_FINAL_Q), goal, atol=5e-3)
    grid = TABLE1_FINAL_Q.sum() + np.linspace(-0.01, 0.01, 2001)
    sols = np.array([inverse_kinematics(robot, goal, th, "up") for th in grid])
    theta_g = grid[np.argmin(np.sum((sols - TABLE1_FINAL_Q) ** 2, axis=1))]
    q = inverse_kinematics(robot, goal, theta_g, "up")
    np.testing.assert_allclose(q, TABLE1_FINAL_Q, atol=2e-3)
    np.testing.assert_allclose(ref_tip(q), goal, atol=1e-12)
    tau = problem.dynamics.torque(q, np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(tau, TABLE1_FINAL_TAU, atol=0.01)


@pytest.mark.parametrize("q", [np.radians([60.0, 60.0, -80.0]), TABLE1_FINAL_Q])
def test_table1_configurations_against_lagrangian(problem, q):
    np.testing.assert_allclose(problem.dynamics.gravity(q), ref_gravity(q), atol=1e-9)


# --- the closed-form planar dynamics the search uses for predictions ---------------------------


def _distributed_mass_robot(tmp_path):
    """The paper arm with centres of mass off the link axes and rotational inertia."""
    text = planner.load_scenario().urdf_path().read_text()
    for i, (xyz, iyy) in enumerate(
        [("0.5 0.03 -0.04", "0.13"), ("0.4 -0.02 0.05", "0.07"), ("0.3 0.01 0.02", "0.02")]
    ):
        length = ("1.2", "0.9", "0.7")[i]
        text = text.replace(
            f'<origin xyz="{length} 0 0" rpy="0 0 0"/>\n      <mass',
            f'<origin xyz="{xyz}" rpy="0 0 0"/>\n      <mass',
            1,
        )
        text = text.replace(
            'ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"',
            f'ixx="0.01" ixy="0.002" ixz="0.001" iyy="{iyy}" iyz="0.003" izz="0.02"',
            1,
        )
    path = tmp_path / "distributed.urdf"
    path.write_text(text)
    return Robot.from_urdf(path)


def test_planar_dynamics_is_rnea_and_the_lagrangian(robot):
    rng = np.random.default_rng(21)
    q, qd, qdd = random_states(rng, 400)
    planar = PlanarDynamics(robot).torques(q, qd, qdd)
    np.testing.assert_allclose(planar, Dynamics(robot).torques(q, qd, qdd), atol=1e-10)
    ref = np.array([ref_torque(*x) for x in zip(q[:20], qd[:20], qdd[:20], strict=True)])
    np.testing.assert_allclose(planar[:20], ref, atol=1e-9)


def test_planar_dynamics_handles_offset_centres_of_mass_and_inertia(tmp_path):
    robot = _distributed_mass_robot(tmp_path)
    inertias = [robot.model.inertias[j] for j in range(1, 4)]
    assert all(abs(i.lever[1]) > 0 and i.inertia[1, 1] > 0 for i in inertias)  # really off-axis
    rng = np.random.default_rng(22)
    q, qd, qdd = random_states(rng, 300)
    q, qd, qdd = (x.reshape(30, 10, 3) for x in (q, qd, qdd))  # any batch shape
    planar = PlanarDynamics(robot)
    rnea = Dynamics(robot, num_threads=1)
    np.testing.assert_allclose(planar.torques(q, qd, qdd), rnea.torques(q, qd, qdd), atol=1e-10)
    zero = np.zeros_like(q)
    np.testing.assert_allclose(planar.gravity(q), rnea.torques(q, zero, zero), atol=1e-10)


def test_planar_dynamics_needs_gravity_along_minus_z(tmp_path):
    robot = _distributed_mass_robot(tmp_path)  # a fresh model of its own
    robot.model.gravity.linear = np.array([0.0, -9.81, 0.0])
    with pytest.raises(ValueError, match="gravity along -Z"):
        PlanarDynamics(robot)
