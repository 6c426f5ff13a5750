"""Goal inverse kinematics of planar n-link arms (PlanarGoalIK) against Pinocchio.

The arms here are general planar chains: a base offset, joint origins off
the previous link's axis, fixed turns between joint frames, an end-effector
frame with an offset and a turn of its own.  Pinocchio's forward kinematics
is the judge: a solution must put the end-effector frame on the goal, at the
goal's orientation, with the leading joints at their posture genes; and a
configuration built by hand must be recovered from its own goal.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from planner.exceptions import ModelError
from planner.model.kinematics import PlanarGoalIK, posture_gene_names
from planner.model.robot import Robot, to_plane_point

PAPER_URDF = Path(__file__).resolve().parents[1] / "models" / "planar3r.urdf"


def chain_urdf(offsets: np.ndarray, turns: np.ndarray, tool: tuple[float, float, float]) -> str:
    """A planar chain: joint j at ``offsets[j]`` (x, z) in its parent, turned by ``turns[j]``.

    ``offsets[0]`` is the base offset; ``tool`` is (x, z, turn) of the end-effector frame
    in the last link.  A turn t about the plane normal -Y is URDF rpy (0, -t, 0).
    """
    n = len(turns)
    parts = ['<?xml version="1.0"?>\n<robot name="chain">\n<link name="base_link"/>']
    parent = "base_link"
    for j in range(n):
        x, z = (float(v) for v in offsets[j])
        parts.append(
            f'<joint name="j{j + 1}" type="revolute"><parent link="{parent}"/>'
            f'<child link="l{j + 1}"/><origin xyz="{x!r} 0 {z!r}" rpy="0 {-float(turns[j])!r} 0"/>'
            '<axis xyz="0 -1 0"/><limit lower="-20" upper="20" effort="10" velocity="5"/>'
            "</joint>"
        )
        parts.append(
            f'<link name="l{j + 1}"><inertial><origin xyz="0.3 0 0"/><mass value="1"/>'
            '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>'
        )
        parent = f"l{j + 1}"
    x, z, t = tool
    parts.append(
        f'<joint name="tool_joint" type="fixed"><parent link="{parent}"/><child link="tool"/>'
        f'<origin xyz="{x!r} 0 {z!r}" rpy="0 {-t!r} 0"/></joint><link name="tool"/></robot>'
    )
    return "\n".join(parts)


def random_chain(rng: np.random.Generator, n: int, tmp_path: Path) -> Robot:
    offsets = np.column_stack([rng.uniform(0.3, 1.0, n), rng.uniform(-0.2, 0.2, n)])
    offsets[0] = rng.uniform(-0.3, 0.3, 2)  # the base offset
    turns = rng.uniform(-0.4, 0.4, n)
    tool = (float(rng.uniform(0.3, 0.8)), float(rng.uniform(-0.1, 0.1)), float(rng.uniform(-1, 1)))
    path = tmp_path / f"chain{n}.urdf"
    path.write_text(chain_urdf(offsets, turns, tool))
    return Robot.from_urdf(path)


def pin_pose(robot: Robot, q: np.ndarray) -> tuple[np.ndarray, float]:
    """End-effector position (paper plane) [m] and frame angle [rad], by Pinocchio."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    M = data.oMf[robot.ee_frame_id]
    return to_plane_point(M.translation), float(np.arctan2(M.rotation[2, 0], M.rotation[0, 0]))


def wrap(a: float) -> float:
    return float(np.angle(np.exp(1j * a)))


@pytest.mark.parametrize(
    ("n", "fixed"), [(n, f) for n in (2, 3, 4, 5, 6) for f in (False, True) if n > 2 or not f]
)
def test_solutions_reach_the_goal_in_pinocchio(n, fixed, tmp_path):
    rng = np.random.default_rng(100 + n)
    robot = random_chain(rng, n, tmp_path)
    assert robot.planar
    checked = 0
    for elbow in ("up", "down"):
        for _ in range(40):
            q_true = rng.uniform(-np.pi, np.pi, n)
            goal, phi = pin_pose(robot, q_true)
            ik = PlanarGoalIK(robot, elbow, phi if fixed else None)
            posture = list(q_true[: max(n - 3, 0)]) + ([] if fixed or n == 2 else [phi])
            assert len(posture) == ik.n_posture == len(ik.posture_names)
            sol = ik.solve(goal, np.array([posture]))
            # the goal came from a configuration with these leading joints: reachable
            assert sol.reachable[0]
            q = sol.q[0]
            e, angle = pin_pose(robot, q)
            np.testing.assert_allclose(e, goal, atol=1e-9)
            if n >= 3:
                assert abs(wrap(angle - phi)) < 1e-9
            np.testing.assert_allclose(q[: max(n - 3, 0)], q_true[: max(n - 3, 0)], atol=0)
            checked += 1
    assert checked == 80


@pytest.mark.parametrize("n", [2, 3, 4, 5])
def test_both_branches_recover_a_configuration(n, tmp_path):
    """The configuration a goal came from is one of the two elbow solutions."""
    rng = np.random.default_rng(7 + n)
    robot = random_chain(rng, n, tmp_path)
    for _ in range(30):
        q_true = rng.uniform(-np.pi, np.pi, n)
        goal, phi = pin_pose(robot, q_true)
        posture = np.array([list(q_true[: max(n - 3, 0)]) + ([phi] if n >= 3 else [])])
        diffs = []
        for elbow in ("up", "down"):
            q = PlanarGoalIK(robot, elbow).solve(goal, posture).q[0]
            diffs.append(np.abs(np.angle(np.exp(1j * (q - q_true)))).max())
        assert min(diffs) < 1e-8


def test_unreachable_goal_is_reported_not_solved(tmp_path):
    rng = np.random.default_rng(3)
    robot = random_chain(rng, 4, tmp_path)
    ik = PlanarGoalIK(robot)
    far = np.array([50.0, 0.0])
    sol = ik.solve(far, np.zeros((3, ik.n_posture)))
    assert not sol.reachable.any()
    assert np.isnan(sol.q).all()
    wrist, _, hi = ik.reach(far, np.zeros(ik.n_posture))
    assert np.hypot(*wrist) > hi


def test_paper_arm_is_the_paper_ik():
    """For the paper's 3R arm the map is eqs 3-9 (theta1 by atan2), by hand at one pose."""
    robot = Robot.from_urdf(PAPER_URDF)
    l1, l2, l3 = 1.2, 0.9, 0.7
    e, phi = np.array([-2.0, -0.5]), 2.5
    px, py = e[0] - l3 * np.cos(phi), e[1] - l3 * np.sin(phi)
    t2 = np.arccos((px**2 + py**2 - l1**2 - l2**2) / (2 * l1 * l2))
    t1 = np.arctan2(py, px) - np.arctan2(l2 * np.sin(t2), l1 + l2 * np.cos(t2))
    t1 = np.pi - (np.pi - t1) % (2 * np.pi)
    q = PlanarGoalIK(robot, "up").solve(e, np.array([phi])).q[0]
    np.testing.assert_array_equal(q, [t1, t2, phi - t1 - t2])


def test_posture_gene_names():
    assert posture_gene_names(2, False) == ()
    assert posture_gene_names(3, False) == ("theta_g",)
    assert posture_gene_names(3, True) == ()
    assert posture_gene_names(5, False) == ("theta1_goal", "theta2_goal", "theta_g")
    assert posture_gene_names(5, True) == ("theta1_goal", "theta2_goal")


def test_two_joints_take_no_orientation(tmp_path):
    robot = random_chain(np.random.default_rng(1), 2, tmp_path)
    with pytest.raises(ModelError, match="fixed orientation"):
        PlanarGoalIK(robot, "up", 0.3)


def test_wrong_posture_shape_is_named(tmp_path):
    robot = random_chain(np.random.default_rng(2), 4, tmp_path)
    with pytest.raises(ValueError, match="theta1_goal theta_g"):
        PlanarGoalIK(robot).solve(np.zeros(2), np.zeros((1, 3)))
