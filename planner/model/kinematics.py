"""Forward and inverse kinematics.

Forward kinematics runs on the Pinocchio model: :func:`forward_kinematics`
composes the model's joint placements and joint rotations for a whole batch of
configurations at once (numpy), and is cross-checked against
``pinocchio.framesForwardKinematics`` in the tests.

Inverse kinematics is the paper's geometric solution (eqs 3-9) for a planar
3R arm, done robustly: ``atan2`` instead of eq. 8's ``arccos`` (which cannot
give theta1 < 0, so it loses half the plane), both elbow branches, and a clear
error where the wrist point is out of reach.
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from planner.exceptions import ModelError, UnreachableError
from planner.model.robot import Robot, to_plane_point
from planner.planar.kernels import ik_3r_into, planar_points_into

__all__ = [
    "IKSolution",
    "PlanarChain",
    "end_effector_xy",
    "forward_kinematics",
    "ik_lengths",
    "inverse_kinematics",
    "inverse_kinematics_batch",
    "planar_chain",
    "point_positions_xy",
]


def _rotations(axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rotation matrices about a unit ``axis`` by ``angles`` [rad]: ``(B, 3, 3)``."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    s = np.sin(angles)[:, None, None]
    c = np.cos(angles)[:, None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def forward_kinematics(robot: Robot, q: np.ndarray) -> np.ndarray:
    """World positions of every joint origin and of the end effector.

    Args:
        robot: The robot.
        q: ``(..., n)`` joint angles [rad].

    Returns:
        ``(..., n + 1, 3)`` positions [m] in the model frame: joint 1 .. joint n
        origins, then the end effector.
    """
    q = np.asarray(q, dtype=float)
    qb = q.reshape(-1, robot.nq)
    b = qb.shape[0]
    model = robot.model
    R = np.broadcast_to(np.eye(3), (b, 3, 3))
    p = np.zeros((b, 3))
    out = np.empty((b, robot.nq + 1, 3))
    for j in range(1, model.njoints):
        M = model.jointPlacements[j]
        p = p + R @ M.translation
        R = R @ M.rotation
        out[:, j - 1] = p
        R = R @ _rotations(robot.axes[j - 1], qb[:, j - 1])
    ee = model.frames[robot.ee_frame_id].placement.translation
    out[:, -1] = p + R @ ee
    return out.reshape(q.shape[:-1] + (robot.nq + 1, 3))


class PlanarChain(NamedTuple):
    """A planar chain in the paper plane.

    Joint j's placement in its parent's frame is a translation
    ``t_re[j] + i t_im[j]`` and a turn ``beta[j]`` about the plane normal; the
    end effector's translation in the last link's frame is appended to ``t``.

    Attributes:
        t_re: ``(n + 1,)`` x of the translations [m].
        t_im: ``(n + 1,)`` y of the translations [m].
        beta: ``(n,)`` turns [rad].
    """

    t_re: np.ndarray
    t_im: np.ndarray
    beta: np.ndarray


@lru_cache(maxsize=32)
def planar_chain(robot: Robot) -> PlanarChain:
    """The :class:`PlanarChain` of a planar robot (model frame (X, Z) = paper (x, y))."""
    model = robot.model
    n = robot.nq
    t_re, t_im, beta = np.empty(n + 1), np.empty(n + 1), np.empty(n)
    for j in range(1, model.njoints):
        M = model.jointPlacements[j]
        t_re[j - 1], t_im[j - 1] = M.translation[0], M.translation[2]
        beta[j - 1] = np.arctan2(M.rotation[2, 0], M.rotation[0, 0])
    ee = model.frames[robot.ee_frame_id].placement.translation
    t_re[-1], t_im[-1] = ee[0], ee[2]
    for a in (t_re, t_im, beta):
        a.setflags(write=False)
    return PlanarChain(t_re, t_im, beta)


def point_positions_xy(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Joint origins and end effector in the paper plane, ``(..., n + 1, 2)`` [m].

    Planar arms take a closed form (p_1 = t_1, p_{j+1} = p_j + e^{i theta_j}
    t_{j+1} with theta_j the cumulative angle, the same composition as
    :func:`forward_kinematics`; :func:`planner.planar.kernels.planar_points_into`);
    other arms go through :func:`forward_kinematics`.
    """
    if not robot.planar:
        return to_plane_point(forward_kinematics(robot, q))
    q = np.asarray(q, dtype=float)
    n = robot.nq
    flat = np.ascontiguousarray(q.reshape(-1, 1, n))
    out = np.empty((flat.shape[0], 1, n + 1, 2))
    planar_points_into(flat, planar_chain(robot), out)
    return out.reshape(q.shape[:-1] + (n + 1, 2))


def end_effector_xy(robot: Robot, q: np.ndarray) -> np.ndarray:
    """End-effector position E in the paper plane, ``(..., 2)`` [m]."""
    return point_positions_xy(robot, q)[..., -1, :]


def pinocchio_end_effector_xy(robot: Robot, q: np.ndarray) -> np.ndarray:
    """E for one configuration, by ``pinocchio.framesForwardKinematics`` [m]."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, np.asarray(q, dtype=float))
    return to_plane_point(data.oMf[robot.ee_frame_id].translation)


class IKSolution(NamedTuple):
    """Batched inverse-kinematics result.

    Attributes:
        q: ``(B, 3)`` joint angles [rad]; NaN where unreachable.
        reachable: ``(B,)`` whether the wrist point is within reach.
    """

    q: np.ndarray
    reachable: np.ndarray


@lru_cache(maxsize=32)
def ik_lengths(robot: Robot) -> tuple[float, float, float]:
    """Link lengths (l1, l2, l3) [m] of a robot the geometric inverse kinematics can solve.

    Raises:
        ModelError: The robot is not a planar 3R arm whose links lie along
            each joint's +X axis.
    """
    ok = robot.planar and robot.nq == 3
    if ok:
        for j in range(1, robot.model.njoints):
            if not np.allclose(robot.model.jointPlacements[j].rotation, np.eye(3)):
                ok = False
        seg = robot.segments
        ok = ok and np.allclose(seg[:, 1:], 0.0) and bool(np.all(seg[:, 0] > 0))
    if not ok:
        raise ModelError(
            str(robot.urdf_path),
            "the geometric inverse kinematics needs a planar 3R arm whose links "
            "lie along each joint's +X axis",
        )
    l1, l2, l3 = (float(v) for v in robot.link_lengths)
    return l1, l2, l3


def inverse_kinematics_batch(
    robot: Robot, position: np.ndarray, orientation: np.ndarray, elbow: str = "up"
) -> IKSolution:
    """Joint angles that put E at ``position`` with the last link at ``orientation``.

    Paper eqs 3-9, with theta1 from ``atan2``:

    * P = E - l3 (cos phi, sin phi)
    * cos theta2 = (|P|^2 - l1^2 - l2^2) / (2 l1 l2), theta2 = +-arccos(...)
    * theta1 = atan2(Py, Px) - atan2(l2 sin theta2, l1 + l2 cos theta2),
      wrapped to (-pi, pi]
    * theta3 = phi - theta1 - theta2 (not wrapped: phi is absolute)

    Args:
        robot: A planar 3R robot.
        position: ``(2,)`` or ``(B, 2)`` E in the paper plane [m].
        orientation: ``()`` or ``(B,)`` absolute angle phi of the last link [rad].
        elbow: ``"up"`` for theta2 >= 0, ``"down"`` for theta2 <= 0.

    Returns:
        Angles and a reachability mask.
    """
    lengths = ik_lengths(robot)
    if elbow not in ("up", "down"):
        raise ValueError(f"elbow must be 'up' or 'down', got {elbow!r}")
    phi = np.atleast_1d(np.asarray(orientation, dtype=float))
    flat_phi = np.ascontiguousarray(phi).reshape(-1)
    m = flat_phi.size
    e = np.asarray(position, dtype=float)
    if e.shape == (2,):  # one position for all orientations
        x, y = np.full(m, e[0]), np.full(m, e[1])
    else:
        e = np.broadcast_to(e, phi.shape + (2,))
        x, y = (
            np.ascontiguousarray(e[..., 0]).reshape(-1),
            np.ascontiguousarray(e[..., 1]).reshape(-1),
        )
    q = np.empty((m, 3))
    reachable = np.empty(m, dtype=bool)
    ik_3r_into(
        x,
        y,
        flat_phi,
        lengths,
        1.0 if elbow == "up" else -1.0,
        q,
        reachable,
    )
    return IKSolution(q=q.reshape(phi.shape + (3,)), reachable=reachable.reshape(phi.shape))


def inverse_kinematics(
    robot: Robot,
    position: np.ndarray,
    orientation: float,
    elbow: str = "up",
    what: str = "target",
) -> np.ndarray:
    """Single-pose inverse kinematics; see :func:`inverse_kinematics_batch`.

    Raises:
        UnreachableError: The wrist point is out of the first two links' reach.
    """
    sol = inverse_kinematics_batch(robot, position, np.asarray([orientation]), elbow)
    if not sol.reachable[0]:
        l1, l2, l3 = (float(v) for v in robot.link_lengths)
        e = np.asarray(position, dtype=float)
        p = e - l3 * np.array([np.cos(orientation), np.sin(orientation)])
        raise UnreachableError(what, p, float(np.hypot(*p)), (abs(l1 - l2), l1 + l2))
    return sol.q[0]
