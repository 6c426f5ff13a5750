"""The robot: a Pinocchio model of a serial revolute arm, loaded from URDF.

Frame convention (documented once, here, and used by every module):

* The paper's plane coordinates (x, y) are the model's world (X, Z): paper x is
  model X, paper y is model Z (up).  The paper's out-of-plane axis is model -Y.
* Gravity is Pinocchio's default, (0, 0, -9.81) m/s^2: the paper's -y.
* Planar arms turn every joint about -Y, so a positive joint angle turns +X
  towards +Z: the paper's counter-clockwise positive angle.

The :class:`Robot` reads everything the planner needs from the URDF (link
geometry, masses, torque limits); nothing assumes three links.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from planner.exceptions import FrameNotFound, ModelError

__all__ = ["Robot", "to_model_point", "to_plane_point"]

#: Model-frame direction of the paper's out-of-plane axis (joint axis of planar arms).
PLANE_NORMAL = np.array([0.0, -1.0, 0.0])


def to_model_point(xy: np.ndarray) -> np.ndarray:
    """Paper plane (x, y) [m] -> model (X, Y, Z) [m]; works on (..., 2) arrays."""
    xy = np.asarray(xy, dtype=float)
    out = np.zeros(xy.shape[:-1] + (3,))
    out[..., 0] = xy[..., 0]
    out[..., 2] = xy[..., 1]
    return out


def to_plane_point(xyz: np.ndarray) -> np.ndarray:
    """Model (X, Y, Z) [m] -> paper plane (x, y) [m]; works on (..., 3) arrays."""
    xyz = np.asarray(xyz, dtype=float)
    return np.stack([xyz[..., 0], xyz[..., 2]], axis=-1)


@dataclass(frozen=True, eq=False)
class Robot:
    """A serial chain of revolute joints, with a point of interest at its tip.

    Attributes:
        model: The Pinocchio model.
        axes: ``(n, 3)`` unit axis of each joint in its own frame.
        urdf_path: The URDF it was built from.
        end_effector: Name of the end-effector frame.
        ee_frame_id: Its Pinocchio frame index.
        joint_names: Names of the actuated joints, base to tip.
        segments: ``(n, 3)`` vector from joint i's origin to the next joint's
            origin (or to the end effector, for the last joint), in joint i's
            frame [m]: the axis of link i.
        link_lengths: ``(n,)`` norms of ``segments`` [m].
        masses: ``(n,)`` mass carried by each joint's body [kg].
        torque_limits: ``(n,)`` URDF effort limits [N·m].
        lower_limits: ``(n,)`` lower position limits [rad].
        upper_limits: ``(n,)`` upper position limits [rad].
        planar: Every joint turns about the paper's plane normal (model -Y)
            and every link lies in the plane Y = 0.
    """

    model: pin.Model
    axes: np.ndarray
    urdf_path: Path
    end_effector: str
    ee_frame_id: int
    joint_names: tuple[str, ...]
    segments: np.ndarray
    link_lengths: np.ndarray
    masses: np.ndarray
    torque_limits: np.ndarray
    lower_limits: np.ndarray
    upper_limits: np.ndarray
    planar: bool

    @property
    def nq(self) -> int:
        """Number of joints."""
        return int(self.model.nq)

    @classmethod
    def from_urdf(cls, path: str | Path, end_effector: str = "tool") -> Robot:
        """Load and check a URDF.

        Args:
            path: URDF file.
            end_effector: Name of the end-effector frame (a link or joint name).

        Raises:
            ModelError: The file is missing or malformed, or the model is not a
                serial revolute chain with positive link lengths, masses and
                torque limits.
            FrameNotFound: No frame is called ``end_effector``.
        """
        path = Path(path)
        if not path.is_file():
            raise ModelError(str(path), "no such file")
        try:
            model = pin.buildModelFromUrdf(str(path))
        except Exception as exc:  # Pinocchio raises ValueError/RuntimeError
            raise ModelError(str(path), f"cannot be parsed: {exc}") from exc
        n = model.nq
        if n < 1 or model.nv != n or model.njoints != n + 1:
            raise ModelError(str(path), "needs at least one joint and only 1-DoF joints")
        names = tuple(model.names[1:])
        for j in range(1, model.njoints):
            short = model.joints[j].shortname()
            if not short.startswith("JointModelR"):
                raise ModelError(
                    str(path),
                    f"joint '{model.names[j]}' is {short}; only revolute joints are "
                    "supported (a 'continuous' joint must be 'revolute' with limits)",
                )
            if model.parents[j] != j - 1:
                raise ModelError(str(path), "the joints must form a single serial chain")
        if not model.existFrame(end_effector):
            raise FrameNotFound(str(path), end_effector, [f.name for f in model.frames])
        ee_id = model.getFrameId(end_effector)
        ee_frame = model.frames[ee_id]
        if ee_frame.parentJoint != n:
            raise ModelError(
                str(path), f"end-effector frame '{end_effector}' must be on the last joint"
            )
        segments = np.zeros((n, 3))
        for j in range(1, n):
            segments[j - 1] = model.jointPlacements[j + 1].translation
        segments[n - 1] = ee_frame.placement.translation
        lengths = np.linalg.norm(segments, axis=1)
        masses = np.array([model.inertias[j].mass for j in range(1, n + 1)])
        limits = np.array(model.effortLimit, dtype=float)
        for i, name in enumerate(names):
            if not lengths[i] > 0:
                raise ModelError(str(path), f"link after joint '{name}' has zero length")
            if not masses[i] > 0:
                raise ModelError(str(path), f"link after joint '{name}' has no mass")
            if not (np.isfinite(limits[i]) and limits[i] > 0):
                raise ModelError(
                    str(path), f"joint '{name}' needs a positive effort (torque) limit"
                )
        axes = _joint_axes(model)
        robot = cls(
            model=model,
            axes=axes,
            urdf_path=path,
            end_effector=end_effector,
            ee_frame_id=ee_id,
            joint_names=names,
            segments=segments,
            link_lengths=lengths,
            masses=masses,
            torque_limits=limits,
            lower_limits=np.array(model.lowerPositionLimit, dtype=float),
            upper_limits=np.array(model.upperPositionLimit, dtype=float),
            planar=_is_planar(model, axes, segments),
        )
        return robot


def _joint_axes(model: pin.Model) -> np.ndarray:
    """Unit axis of each revolute joint in its own joint frame, ``(n, 3)``."""
    data = model.createData()
    q = pin.neutral(model)
    J = pin.computeJointJacobians(model, data, q)
    axes = np.zeros((model.nq, 3))
    for j in range(1, model.njoints):
        axes[j - 1] = data.oMi[j].rotation.T @ J[3:, j - 1]
    return axes


def _is_planar(model: pin.Model, axes: np.ndarray, segments: np.ndarray) -> bool:
    """Every joint turns about the plane normal and every link lies in Y = 0."""
    data = model.createData()
    rng = np.random.default_rng(0)
    for _ in range(3):
        q = rng.uniform(-np.pi, np.pi, model.nq)
        pin.forwardKinematics(model, data, q)
        for j in range(1, model.njoints):
            R = data.oMi[j].rotation
            if not np.allclose(R @ axes[j - 1], PLANE_NORMAL, atol=1e-9):
                return False
            if abs(data.oMi[j].translation[1]) > 1e-9 or abs((R @ segments[j - 1])[1]) > 1e-9:
                return False
    return True
