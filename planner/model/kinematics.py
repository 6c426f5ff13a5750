"""Forward and inverse kinematics.

Forward kinematics runs on the Pinocchio model: :func:`forward_kinematics`
composes the model's joint placements and joint rotations for a whole batch of
configurations at once (numpy), and is cross-checked against
``pinocchio.framesForwardKinematics`` in the tests.

Inverse kinematics (:class:`PlanarGoalIK`) maps posture genes to a goal
configuration of any planar chain in closed form; for the paper's 3R arm it
is the paper's geometric solution (eqs 3-9) done robustly: ``atan2`` instead
of eq. 8's ``arccos`` (which cannot give theta1 < 0, so it loses half the
plane), both elbow branches, and a clear error where the wrist point is out
of reach.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import pinocchio as pin

from planner.exceptions import ModelError, UnreachableError
from planner.lazy import lazy_import
from planner.model.robot import Robot, to_plane_point

if TYPE_CHECKING:
    from planner.planar import kernels
else:
    kernels = lazy_import("planner.planar.kernels")

__all__ = [
    "IKSolution",
    "PlanarChain",
    "PlanarGoalIK",
    "end_effector_angle",
    "end_effector_path_points",
    "end_effector_xy",
    "forward_kinematics",
    "inverse_kinematics",
    "inverse_kinematics_batch",
    "last_link_tip",
    "planar_chain",
    "point_positions_xy",
    "posture_gene_names",
    "posture_rows",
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
    kernels.planar_points_into(flat, planar_chain(robot), out)
    return out.reshape(q.shape[:-1] + (n + 1, 2))


def end_effector_xy(robot: Robot, q: np.ndarray) -> np.ndarray:
    """End-effector position E in the paper plane, ``(..., 2)`` [m]."""
    return point_positions_xy(robot, q)[..., -1, :]


def end_effector_path_points(robot: Robot, q: np.ndarray) -> np.ndarray:
    """E along a motion, in the coordinates its path length is measured in [m].

    Planar arms: the paper plane, ``(..., 2)`` (:func:`end_effector_xy`);
    other arms: the world frame, ``(..., 3)``.
    """
    if robot.planar:
        return end_effector_xy(robot, q)
    return forward_kinematics(robot, q)[..., -1, :]


def pinocchio_end_effector_xy(robot: Robot, q: np.ndarray) -> np.ndarray:
    """E for one configuration, by ``pinocchio.framesForwardKinematics`` [m]."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, np.asarray(q, dtype=float))
    return to_plane_point(data.oMf[robot.ee_frame_id].translation)


class IKSolution(NamedTuple):
    """Batched inverse-kinematics result.

    Attributes:
        q: ``(B, n)`` joint angles [rad]; NaN where unreachable.
        reachable: ``(B,)`` whether the goal is within reach.
    """

    q: np.ndarray
    reachable: np.ndarray


@lru_cache(maxsize=32)
def end_effector_angle(robot: Robot) -> float:
    """Angle of the end-effector frame's X axis in the last joint's frame [rad] (planar arms)."""
    R = robot.model.frames[robot.ee_frame_id].placement.rotation
    return float(np.arctan2(R[2, 0], R[0, 0]))


def posture_rows(posture: np.ndarray, n_posture: int, expected: str) -> np.ndarray:
    """Posture genes as a ``(B, P)`` float array (P = ``n_posture``).

    ``(B,)`` is accepted when P = 1, and an empty ``(0,)`` as one row when P = 0.

    Raises:
        ValueError: Another shape: "expected ``expected``, got shape ...".
    """
    g = np.asarray(posture, dtype=float)
    if n_posture == 1 and g.ndim == 1:
        g = g[:, None]
    if n_posture == 0 and g.ndim == 1 and g.size == 0:
        g = g.reshape(1, 0)
    if g.ndim != 2 or g.shape[1] != n_posture:
        raise ValueError(f"expected {expected}, got shape {np.shape(posture)}")
    return g


@dataclass(frozen=True, eq=False)
class PlanarGoalIK:
    """The deterministic map from posture genes to a goal configuration of a planar arm.

    Closed form for every planar chain of n >= 2 revolute joints
    (:func:`planner.planar.kernels.planar_ik_into`): the posture genes fix the
    first n - 3 joints (none for n <= 3) and, unless the goal fixes it, the
    absolute orientation phi [rad] of the end-effector frame (the paper's
    theta_g, for n = 3 the only posture gene); the last joints then follow
    from the two-link law of cosines on the elbow branch ``elbow``.  For
    n = 2 there are no posture genes (position goals only).  The result is
    exact: Pinocchio's forward kinematics of the configuration puts the end
    effector on the goal (tests/test_kinematics.py).

    Args:
        robot: A planar robot with n >= 2 joints.
        elbow: ``"up"`` (the second solved joint's relative angle psi >= 0) or ``"down"``.
        orientation: The goal's fixed orientation phi [rad], or None (a posture gene).

    Raises:
        ModelError: The robot is not planar, has fewer than 2 joints, or an
            orientation is fixed for a 2-joint arm (two joints cannot reach a
            position at a given orientation).
        ValueError: ``elbow`` is neither ``"up"`` nor ``"down"``.
    """

    robot: Robot
    elbow: str = "up"
    orientation: float | None = None

    def __post_init__(self) -> None:
        robot = self.robot
        robot.require_planar()
        if self.elbow not in ("up", "down"):
            raise ValueError(f"elbow must be 'up' or 'down', got {self.elbow!r}")
        if self.orientation is not None and robot.nq < 3:
            raise ModelError(
                str(robot.urdf_path),
                "a 2-joint arm cannot reach a position at a fixed orientation: "
                "leave the goal's orientation out",
            )

    @property
    def posture_names(self) -> tuple[str, ...]:
        """Names of the posture genes (:func:`posture_gene_names`)."""
        return posture_gene_names(self.robot.nq, self.orientation is not None)

    @property
    def n_posture(self) -> int:
        """Number of posture genes: n - 2 (n - 3 with a fixed orientation; 0 for n = 2)."""
        return len(self.posture_names)

    @property
    def kernel_args(self) -> tuple[PlanarChain, float, float, float]:
        """``(chain, ee_beta, phi_fixed, sign)``: what the kernels take."""
        phi = np.nan if self.orientation is None else float(self.orientation)
        sign = 1.0 if self.elbow == "up" else -1.0
        return planar_chain(self.robot), end_effector_angle(self.robot), phi, sign

    def solve(self, position: np.ndarray, posture: np.ndarray) -> IKSolution:
        """Goal configurations of ``(B, P)`` posture genes (``(B,)`` when P = 1).

        Args:
            position: ``(2,)`` or ``(B, 2)`` end effector in the paper plane [m].
            posture: The posture genes.

        Returns:
            ``(B, n)`` angles (NaN where unreachable) and the reachability mask.
        """
        p = self.n_posture
        g = posture_rows(posture, p, f"{p} posture genes ({' '.join(self.posture_names)})")
        g = np.ascontiguousarray(g)
        b = g.shape[0]
        e = np.asarray(position, dtype=float)
        if e.shape == (2,):
            x, y = np.full(b, e[0]), np.full(b, e[1])
        else:
            e = np.broadcast_to(e, (b, 2))
            x, y = np.ascontiguousarray(e[:, 0]), np.ascontiguousarray(e[:, 1])
        q = np.empty((b, self.robot.nq))
        reachable = np.empty(b, dtype=bool)
        kernels.planar_ik_into(x, y, g, *self.kernel_args, q, reachable)
        return IKSolution(q=q, reachable=reachable)

    def reach(self, position: np.ndarray, posture: np.ndarray) -> tuple[np.ndarray, float, float]:
        """What :class:`planner.exceptions.UnreachableError` reports for one goal and posture.

        Returns:
            The wrist point the last two solved joints must reach, measured
            from the origin of the first of them, in the paper plane [m], and
            that pair's reach ``(|u| - |v|, |u| + |v|)`` [m].
        """
        n = self.robot.nq
        chain = planar_chain(self.robot)
        g = np.atleast_1d(np.asarray(posture, dtype=float))
        k = max(n - 3, 0)
        q = np.zeros(n)
        q[:k] = g[:k]  # joint k's origin depends on the k fixed joints only
        p = point_positions_xy(self.robot, q)[k]
        if n >= 3:
            phi = self.orientation if self.orientation is not None else g[k]
            tip = last_link_tip(self.robot, float(phi))
        else:
            tip = np.zeros(2)
        lu = float(np.hypot(chain.t_re[k + 1], chain.t_im[k + 1]))
        lv = float(np.hypot(chain.t_re[k + 2], chain.t_im[k + 2]))
        return np.asarray(position, dtype=float) - tip - p, abs(lu - lv), lu + lv


def last_link_tip(robot: Robot, phi: float) -> np.ndarray:
    """``(2,)`` from the last joint's origin to the end effector when E's orientation is ``phi``.

    Planar arms: the end effector's translation in the last link's frame,
    turned by that link's absolute angle ``phi - end_effector_angle(robot)``
    [m]; the last joint's origin is then the goal less this.
    """
    chain = planar_chain(robot)
    theta = phi - end_effector_angle(robot)
    c, s = np.cos(theta), np.sin(theta)
    t_re, t_im = chain.t_re[robot.nq], chain.t_im[robot.nq]
    return np.array([c * t_re - s * t_im, s * t_re + c * t_im])


def posture_gene_names(n: int, fixed_orientation: bool) -> tuple[str, ...]:
    """Posture genes of an n-joint planar arm: ``theta{i}_goal`` for i <= n - 3, then ``theta_g``.

    ``theta_g`` (the end effector's orientation at the goal [rad]) is left out
    when the goal fixes the orientation, and for n = 2 (no freedom left).
    """
    joints = tuple(f"theta{i + 1}_goal" for i in range(max(n - 3, 0)))
    return joints + (("theta_g",) if not fixed_orientation and n >= 3 else ())


def inverse_kinematics_batch(
    robot: Robot, position: np.ndarray, orientation: np.ndarray, elbow: str = "up"
) -> IKSolution:
    """Angles of a planar 3R arm putting E at ``position``, the last link at ``orientation``.

    The paper's eqs 3-9, with theta1 from ``atan2`` (:class:`PlanarGoalIK`
    with theta_g as its posture gene):

    * P = E - l3 (cos phi, sin phi)
    * cos theta2 = (|P|^2 - l1^2 - l2^2) / (2 l1 l2), theta2 = +-arccos(...)
    * theta1 = atan2(Py, Px) - atan2(l2 sin theta2, l1 + l2 cos theta2),
      wrapped to (-pi, pi]
    * theta3 = phi - theta1 - theta2 (not wrapped: phi is absolute)

    Args:
        robot: A planar 3R robot.
        position: ``(2,)`` or ``(..., 2)`` E in the paper plane [m].
        orientation: ``()`` or ``(...)`` absolute angle phi of the last link [rad].
        elbow: ``"up"`` for theta2 >= 0, ``"down"`` for theta2 <= 0.

    Returns:
        Angles ``(..., 3)`` and a reachability mask ``(...)``.

    Raises:
        ModelError: The robot is not a planar 3R arm.
    """
    if not (robot.planar and robot.nq == 3):
        raise ModelError(
            str(robot.urdf_path),
            "the position-and-orientation inverse kinematics needs a planar 3R arm",
        )
    phi = np.atleast_1d(np.asarray(orientation, dtype=float))
    e = np.asarray(position, dtype=float)
    flat_e = e if e.shape == (2,) else np.broadcast_to(e, phi.shape + (2,)).reshape(-1, 2)
    sol = PlanarGoalIK(robot, elbow).solve(flat_e, phi.reshape(-1))
    return IKSolution(
        q=sol.q.reshape(phi.shape + (3,)), reachable=sol.reachable.reshape(phi.shape)
    )


def inverse_kinematics(
    robot: Robot,
    position: np.ndarray,
    orientation: float,
    elbow: str = "up",
    what: str = "target",
) -> np.ndarray:
    """Single-pose inverse kinematics of a planar 3R arm; see :func:`inverse_kinematics_batch`.

    Raises:
        UnreachableError: The wrist point is out of the first two links' reach.
    """
    sol = inverse_kinematics_batch(robot, position, np.asarray([orientation]), elbow)
    if not sol.reachable[0]:
        wrist, lo, hi = PlanarGoalIK(robot, elbow).reach(position, np.array([orientation]))
        raise UnreachableError(what, wrist, float(np.hypot(*wrist)), (lo, hi))
    return sol.q[0]
