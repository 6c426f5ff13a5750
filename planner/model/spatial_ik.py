"""Deterministic goal inverse kinematics of spatial serial arms, batched over posture genes.

A goal is a position [m] of an end-effector frame (3 task dimensions) or a full
pose (position and orientation, 6 task dimensions).  An arm of n revolute
joints has n - task_dim redundant joints; the planner's *posture genes* are
their goal angles.  :class:`SpatialGoalIK` maps a batch of posture genes to
goal configurations:

* the joints split into ``task_dim`` *solved* joints and n - task_dim
  *posture* joints (:func:`choose_solved_joints` picks the solved ones, or the
  caller does);
* the posture joints are set to the genes, exactly;
* the solved joints follow from damped least squares (DLS) on the columns of
  the frame Jacobian of the solved joints, ``dq = J^T (J J^T + lambda^2 I)^-1 e``,
  from a fixed list of seeds, each for at most a fixed number of iterations.

Conventions: the Jacobian is Pinocchio's ``LOCAL_WORLD_ALIGNED`` frame
Jacobian (the linear rows are the velocity of the frame origin, the angular
rows the angular velocity, both in world coordinates), so the task error is
``e = p_goal - p`` for a position goal and
``e = [p_goal - p; log3(R_goal R^T)]`` (world frame) for a pose goal.

Forward kinematics and the Jacobian are numpy over the whole batch
(:func:`frame_kinematics`), cross-checked against
``pinocchio.framesForwardKinematics`` and ``pinocchio.computeFrameJacobian``
in tests/test_spatial_ik.py.  Every operation is elementwise over the batch
rows (no BLAS, no batch-global quantity), and converged rows are frozen, so a
row's result does not depend on the other rows of the batch, to the bit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from planner.exceptions import ModelError
from planner.model.kinematics import IKSolution
from planner.model.robot import joint_axes

__all__ = [
    "IKSolution",
    "SpatialGoalIK",
    "choose_solved_joints",
    "frame_kinematics",
    "pose_from_spec",
]

#: Pinocchio joint models accepted as 1-DoF revolute joints.
_REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")


# ---------------------------------------------------------------------------
# Elementwise algebra over a batch.  Internally the batch axis is LAST: a
# rotation stack is (3, 3, N), a vector stack (3, N), so that every operation
# runs over contiguous rows of N numbers.  Products are written as explicit
# multiplications and additions (no BLAS, no reductions), so each batch row's
# result is bit-reproducible whatever the other rows are.


def _mm(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A @ B`` for ``(3, 3, N)`` stacks (either may be ``(3, 3, 1)``)."""
    return A[:, 0:1] * B[0:1] + A[:, 1:2] * B[1:2] + A[:, 2:3] * B[2:3]


def _mv(A: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``A @ v`` for a ``(3, 3, N)`` stack and a ``(3, N)`` (or ``(3, 1)``) stack."""
    return A[:, 0] * v[0] + A[:, 1] * v[1] + A[:, 2] * v[2]


def _norm3(v: np.ndarray) -> np.ndarray:
    """Euclidean norms ``(N,)`` of a ``(3, N)`` stack."""
    return np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def _norm(v: np.ndarray) -> np.ndarray:
    """Euclidean norms ``(N,)`` of a ``(d, N)`` stack (summed in a fixed order)."""
    total = v[0] * v[0]
    for i in range(1, v.shape[0]):
        total += v[i] * v[i]
    return np.sqrt(total)


def _axis_rotations(axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rotations ``(3, 3, N)`` about the unit ``axis`` by ``angles`` ``(N,)`` [rad] (Rodrigues)."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    a = np.ascontiguousarray(angles)
    s, c = np.sin(a), np.cos(a)
    return np.eye(3)[:, :, None] + k[:, :, None] * s + (k @ k)[:, :, None] * (1.0 - c)


def _log3(R: np.ndarray) -> np.ndarray:
    """Rotation vectors ``log3(R)`` ``(3, N)`` of ``(3, 3, N)`` rotations.

    ``theta = atan2(|v|, tr R - 1)`` with ``v = vee(R - R^T) = 2 sin(theta) axis``
    is accurate at every angle; the axis is ``v / |v|`` except near pi (cos
    theta < -0.95), where ``v`` vanishes and the axis comes from the
    symmetric part ``(R + R^T) / 2 - cos(theta) I = (1 - cos(theta)) axis axis^T``.
    """
    v = np.empty((3, R.shape[2]))
    np.subtract(R[2, 1], R[1, 2], out=v[0])
    np.subtract(R[0, 2], R[2, 0], out=v[1])
    np.subtract(R[1, 0], R[0, 1], out=v[2])
    c = R[0, 0] + R[1, 1] + R[2, 2] - 1.0  # 2 cos(theta)
    s = _norm3(v)  # 2 sin(theta)
    theta = np.arctan2(s, c)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = v * np.where(s > 0.0, theta / s, 0.5)
    far = np.flatnonzero(c < -1.9)
    if far.size:
        Rf = R[..., far]
        S = 0.5 * (Rf + Rf.transpose(1, 0, 2))
        for i in range(3):
            S[i, i] -= 0.5 * c[far]
        best = np.argmax(np.stack([S[0, 0], S[1, 1], S[2, 2]]), axis=0)
        axis = np.take_along_axis(S, best[None, None, :], axis=1)[:, 0]  # that column
        n = _norm3(axis)
        dot = axis[0] * v[0, far] + axis[1] * v[1, far] + axis[2] * v[2, far]
        w[:, far] = axis * (np.where(dot < 0.0, -theta[far], theta[far]) / n)
    return w


def _spd_solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``A x = b`` for ``(d, d, N)`` symmetric positive definite ``A`` and ``(d, N)`` ``b``.

    Gauss-Jordan elimination without pivoting (``A`` is positive definite),
    written as elementwise operations over the batch.
    """
    d = A.shape[0]
    M = np.concatenate([A, b[:, None]], axis=1)  # (d, d + 1, N)
    for j in range(d):
        r = M[j, j:] / M[j, j]
        M[:, j:] -= M[:, j : j + 1] * r[None]
        M[j, j:] = r
    return M[:, d]


# ---------------------------------------------------------------------------
# The serial chain


@dataclass(frozen=True, eq=False)
class _Chain:
    """The kinematic data of a serial chain of revolute joints up to a frame.

    Attributes:
        n: Number of joints of the model.
        m: Number of joints moving the frame (the frame hangs on joint m).
        rot: ``(m, 3, 3)`` rotation of each joint placement in its parent joint frame.
        trans: ``(m, 3)`` translation of each joint placement [m].
        axes: ``(m, 3)`` unit rotation axis of each joint, in its own frame.
        to_z: ``(m, 3, 3)`` rotations ``Q`` with ``Q e_z = axis`` (``Q = I`` for Z joints).
        frame_rot: ``(3, 3)`` the frame's rotation in joint m's frame.
        frame_trans: ``(3,)`` the frame's translation in joint m's frame [m].
    """

    n: int
    m: int
    rot: np.ndarray
    trans: np.ndarray
    axes: np.ndarray
    to_z: np.ndarray
    frame_rot: np.ndarray
    frame_trans: np.ndarray


def _z_alignment(axis: np.ndarray) -> np.ndarray:
    """A rotation ``Q`` with ``Q @ [0, 0, 1] = axis`` (exact permutations for x, y, z axes)."""
    for i, Q in enumerate(
        (
            np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),  # z -> x
            np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),  # z -> y
            np.eye(3),
        )
    ):
        e = np.zeros(3)
        e[i] = 1.0
        if np.array_equal(axis, e):
            return Q
        if np.array_equal(axis, -e):
            return Q @ np.diag([1.0, -1.0, -1.0])  # a turn by pi about x flips z
    z = axis / np.linalg.norm(axis)
    helper = np.eye(3)[int(np.argmin(np.abs(z)))]
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _chain(model: pin.Model, frame_id: int) -> _Chain:
    """Read the chain of ``model`` up to frame ``frame_id``.

    Raises:
        ModelError: The model is not a serial chain of 1-DoF revolute joints
            (nq == nv == njoints - 1, parents[j] == j - 1), or there is no
            frame ``frame_id``.
    """
    name = model.name or "model"
    n = model.njoints - 1
    if not (model.nq == model.nv == n):
        raise ModelError(
            name,
            f"spatial IK needs 1-DoF joints (nq == nv == njoints - 1), got nq = {model.nq}, "
            f"nv = {model.nv}, njoints = {model.njoints}",
        )
    for j in range(1, model.njoints):
        if model.parents[j] != j - 1:
            raise ModelError(
                name,
                f"spatial IK needs a serial chain, but joint '{model.names[j]}' hangs on "
                f"'{model.names[model.parents[j]]}' rather than on the joint before it",
            )
        kind = model.joints[j].shortname()
        if kind not in _REVOLUTE:
            raise ModelError(
                name,
                f"spatial IK needs revolute joints, but joint '{model.names[j]}' is {kind}",
            )
    if not 0 <= frame_id < model.nframes:
        raise ModelError(name, f"no frame {frame_id} (the model has {model.nframes} frames)")
    frame = model.frames[frame_id]
    m = int(frame.parentJoint)
    # the joint axes in each joint's own frame (robot.joint_axes), unit length
    axes = joint_axes(model)[:m]
    axes = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    axes = np.where(np.abs(axes) < 1e-15, 0.0, axes)  # exact 0 / +-1 for aligned axes
    rot = np.array([model.jointPlacements[j].rotation for j in range(1, m + 1)]).reshape(m, 3, 3)
    trans = np.array([model.jointPlacements[j].translation for j in range(1, m + 1)]).reshape(m, 3)
    to_z = np.array([_z_alignment(a) for a in axes]).reshape(m, 3, 3)
    return _Chain(
        n=n,
        m=m,
        rot=rot,
        trans=trans,
        axes=axes,
        to_z=to_z,
        frame_rot=np.array(frame.placement.rotation),
        frame_trans=np.array(frame.placement.translation),
    )


class _Segments(NamedTuple):
    """The chain cut at the solved joints, for a batch of fixed posture-joint angles.

    With solved joints s_1 < ... < s_k, the frame's world pose is
    ``S_0 Rz(q_s1) S_1 Rz(q_s2) ... Rz(q_sk) S_k``: every solved joint turns
    about the z axis of its (realigned) frame, and the fixed parts between
    them (joint placements, posture-joint rotations, axis realignments and
    the frame placement) are composed once per solve.

    Attributes:
        frames: ``k + 1`` arrays ``(3, 4, N)``, the transforms ``[R | t]`` of
            S_0 .. S_k (translations [m]).
        goal_pos: ``(3, N)`` each row's goal position [m] (None: no goal).
        goal_rot: ``(3, 3, N)`` each row's goal orientation (None: a position goal).
    """

    frames: list[np.ndarray]
    goal_pos: np.ndarray | None = None
    goal_rot: np.ndarray | None = None

    def take(self, rows: np.ndarray) -> _Segments:
        """The segments of the batch rows ``rows``."""
        return _Segments(
            [f[..., rows] for f in self.frames],
            None if self.goal_pos is None else self.goal_pos[:, rows],
            None if self.goal_rot is None else self.goal_rot[..., rows],
        )


def _segments(chain: _Chain, solved: tuple[int, ...], q: np.ndarray) -> _Segments:
    """Cut the chain at ``solved`` (sorted), with the other joints at ``q``'s ``(N, n)`` angles."""
    b = q.shape[0]
    R = np.broadcast_to(np.eye(3)[:, :, None], (3, 3, b))
    p = np.zeros((3, b))
    frames = []

    def close(R: np.ndarray, p: np.ndarray) -> None:
        f = np.empty((3, 4, b))
        f[:, :3], f[:, 3] = R, p
        frames.append(f)

    for j in range(chain.m):
        p = p + _mv(R, chain.trans[j][:, None])
        R = _mm(R, chain.rot[j][:, :, None])
        if j in solved:
            close(_mm(R, chain.to_z[j][:, :, None]), p)
            R = np.broadcast_to(chain.to_z[j].T[:, :, None], (3, 3, b))
            p = np.zeros((3, b))
        else:
            R = _mm(R, _axis_rotations(chain.axes[j], q[:, j]))
    close(_mm(R, chain.frame_rot[:, :, None]), p + _mv(R, chain.frame_trans[:, None]))
    return _Segments(frames)


def _evaluate(
    seg: _Segments, qs: np.ndarray, jacobian: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """World pose of the frame and its Jacobian in the solved joints.

    Args:
        seg: The segments (:func:`_segments`) of N rows.
        qs: ``(k, N)`` angles of the solved joints [rad].
        jacobian: Whether to compute the Jacobian.

    Returns:
        ``(3, 3, N)`` rotation, ``(3, N)`` position [m] and (if asked for) the
        ``(6, k, N)`` ``LOCAL_WORLD_ALIGNED`` Jacobian: column i is
        ``[z_i x (p - p_i); z_i]`` with z_i, p_i the world axis and origin of
        solved joint i.
    """
    k, b = qs.shape
    angles = np.ascontiguousarray(qs)  # one memory layout whatever the batch: same sin / cos
    cos, sin = np.cos(angles), np.sin(angles)
    T = seg.frames[0]
    J = np.empty((6, k, b))
    origins = np.empty((3, k, b))
    for i in range(k):
        x, y, z, p = T[:, 0], T[:, 1], T[:, 2], T[:, 3]
        J[3:, i] = z
        origins[:, i] = p
        c, s = cos[i], sin[i]
        xq = x * c + y * s  # the columns of R @ Rz(q)
        yq = y * c - x * s
        S = seg.frames[i + 1]
        T = xq[:, None] * S[0][None] + yq[:, None] * S[1][None] + z[:, None] * S[2][None]
        T[:, 3] += p
    R, p = T[:, :3], T[:, 3]
    if not jacobian:
        return R, p, None
    z = J[3:]
    lever = p[:, None] - origins  # (3, k, N)
    J[0] = z[1] * lever[2] - z[2] * lever[1]
    J[1] = z[2] * lever[0] - z[0] * lever[2]
    J[2] = z[0] * lever[1] - z[1] * lever[0]
    return R, p, J


def frame_kinematics(
    model: pin.Model, frame_id: int, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World pose and ``LOCAL_WORLD_ALIGNED`` Jacobian of a frame, for a batch of configurations.

    The IK solver's own computation (with every joint solved), numpy over
    the batch; it agrees with ``pinocchio.framesForwardKinematics`` and
    ``pinocchio.computeFrameJacobian(..., pinocchio.LOCAL_WORLD_ALIGNED)``.

    Args:
        model: A serial chain of 1-DoF revolute joints.
        frame_id: The frame.
        q: ``(B, n)`` or ``(n,)`` joint angles [rad].

    Returns:
        ``(B, 3, 3)`` rotations, ``(B, 3)`` positions [m] and ``(B, 6, n)``
        Jacobians (linear rows first; zero columns for joints after the
        frame's parent joint); without the batch axis for a ``(n,)`` input.

    Raises:
        ModelError: The model is not a serial chain of revolute joints.
        ValueError: ``q`` has the wrong shape.
    """
    chain = _chain(model, frame_id)
    qa = np.asarray(q, dtype=float)
    if qa.ndim not in (1, 2) or qa.shape[-1] != chain.n:
        raise ValueError(f"expected q of shape (B, {chain.n}) or ({chain.n},), got {qa.shape}")
    qb = qa.reshape(-1, chain.n)
    moving = tuple(range(chain.m))
    R, p, Jm = _evaluate(_segments(chain, moving, qb), qb[:, : chain.m].T)
    assert Jm is not None
    J = np.zeros((qb.shape[0], 6, chain.n))
    J[:, :, : chain.m] = Jm.transpose(2, 0, 1)
    Rb, pb = R.transpose(2, 0, 1), p.T
    if qa.ndim == 1:
        return Rb[0], pb[0], J[0]
    return Rb, pb, J


def choose_solved_joints(
    model: pin.Model, frame_id: int, q_ref: np.ndarray, task_dim: int
) -> tuple[int, ...]:
    """The default solved joints: the best conditioned ``task_dim`` joints at ``q_ref``.

    Among all subsets of ``task_dim`` joints (indices 0 .. n - 1; C(7, 3) = 35
    for a 7-joint arm), the one whose Jacobian sub-matrix (the linear-velocity
    rows only for a position goal, all six rows for a pose goal) has the
    largest smallest singular value.  The smallest singular value is the
    distance to the nearest singular sub-matrix, so it measures how well these
    joints alone can move the frame in its *worst* direction; ``|det|`` (the
    product of all singular values) would let one large value hide a tiny one.
    Ties (within 1e-12) go to the lexicographically first subset.

    Args:
        model: A serial chain of 1-DoF revolute joints.
        frame_id: The end-effector frame.
        q_ref: ``(n,)`` configuration [rad] (the plan's start).
        task_dim: 3 (position goal) or 6 (pose goal).

    Returns:
        The solved joints' indices, ascending.

    Raises:
        ValueError: ``task_dim`` is not 3 or 6, or fewer than ``task_dim``
            joints move the frame.
    """
    if task_dim not in (3, 6):
        raise ValueError(f"task_dim must be 3 (position) or 6 (pose), got {task_dim}")
    chain = _chain(model, frame_id)
    if chain.m < task_dim:
        raise ValueError(
            f"a {'pose' if task_dim == 6 else 'position'} goal needs {task_dim} joints moving "
            f"the frame, but only {chain.m} do"
        )
    _, _, J = frame_kinematics(model, frame_id, np.asarray(q_ref, dtype=float))
    rows = J[:3] if task_dim == 3 else J
    best: tuple[int, ...] = tuple(range(task_dim))
    best_sigma = -1.0
    for subset in combinations(range(chain.m), task_dim):
        sigma = float(np.linalg.svd(rows[:, list(subset)], compute_uv=False)[-1])
        if sigma > best_sigma + 1e-12:
            best, best_sigma = subset, sigma
    return best


def pose_from_spec(
    position: np.ndarray,
    quaternion_xyzw: np.ndarray | None = None,
    rpy: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Build a goal from a position and an optional orientation.

    Args:
        position: ``(3,)`` goal position [m], world frame.
        quaternion_xyzw: Orientation as a quaternion ``(x, y, z, w)`` (the
            scalar LAST, as in ROS and scipy); normalized here.
        rpy: Orientation as roll, pitch, yaw [rad] (``R = Rz(yaw) Ry(pitch) Rx(roll)``,
            ``pinocchio.rpy.rpyToMatrix``).

    Returns:
        ``(position, rotation)``: the ``(3,)`` position and the ``(3, 3)``
        rotation, or None when no orientation is given (a position goal).

    Raises:
        ValueError: Wrong shapes, non-finite values, both orientations given,
            or a zero quaternion.
    """
    p = np.array(position, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"goal position must be 3 finite numbers [m], got {position!r}")
    if quaternion_xyzw is not None and rpy is not None:
        raise ValueError("give the goal orientation as a quaternion or as rpy, not both")
    if quaternion_xyzw is not None:
        xyzw = np.array(quaternion_xyzw, dtype=float)
        if xyzw.shape != (4,) or not np.all(np.isfinite(xyzw)):
            raise ValueError(
                f"goal quaternion must be 4 finite numbers (x, y, z, w), got {quaternion_xyzw!r}"
            )
        norm = float(np.linalg.norm(xyzw))
        if norm < 1e-12:
            raise ValueError("goal quaternion (x, y, z, w) is zero: it is no orientation")
        x, y, z, w = xyzw / norm
        return p, np.array(pin.Quaternion(w, x, y, z).toRotationMatrix())
    if rpy is not None:
        r = np.array(rpy, dtype=float)
        if r.shape != (3,) or not np.all(np.isfinite(r)):
            raise ValueError(f"goal rpy must be 3 finite angles [rad], got {rpy!r}")
        return p, np.array(pin.rpy.rpyToMatrix(r))
    return p, None


# ---------------------------------------------------------------------------
# The solver

#: Primes of the Halton sequence behind the extra seeds (one per solved joint).
_HALTON_PRIMES = (2, 3, 5, 7, 11, 13)


def _halton(i: int, base: int) -> float:
    """The i-th element (i >= 1) of the van der Corput sequence in ``base``, in (0, 1)."""
    f, r = 1.0, 0.0
    while i > 0:
        f /= base
        r += f * (i % base)
        i //= base
    return r


class _Descent(NamedTuple):
    """What :meth:`SpatialGoalIK._descend` returns for each (row, seed) pair."""

    qs: np.ndarray  # (k, N) the solved joints at the end [rad]
    converged: np.ndarray  # (N,)
    position_error: np.ndarray  # (N,) at the end [m]
    rotation_error: np.ndarray  # (N,) at the end [rad]


class _Attempts(NamedTuple):
    """Everything :meth:`SpatialGoalIK._run` finds out about a batch."""

    q: np.ndarray  # (B, n): the solution, NaN rows where unreachable
    reachable: np.ndarray  # (B,)
    in_limits: np.ndarray  # (B,) whether the genes are finite and within the limits
    best_position: np.ndarray  # (B,) position error of the best failed attempt [m]
    best_rotation: np.ndarray  # (B,) its rotation error [rad] (0 for position goals)


@dataclass(frozen=True, eq=False)
class SpatialGoalIK:
    """The deterministic map from posture genes to a goal configuration of a spatial arm.

    The posture genes are the goal angles [rad] of the posture joints
    (:attr:`posture_joints`, ascending), set exactly; the solved joints
    follow from damped least squares on their columns ``J`` of the frame's
    ``LOCAL_WORLD_ALIGNED`` Jacobian (task error ``e`` as in the module
    docstring):

    * step ``dq = J^T (J J^T + lambda^2 I)^-1 e``, scaled as a whole so that
      ``max |dq| <= max_step`` [rad];
    * joint limits by projection: the solved joints are clipped onto
      ``[lower, upper]`` after every step (a joint whose range spans a full
      turn is first wrapped into it by whole turns), and a joint sitting on a limit
      that the gradient ``J^T e`` pushes out of the range gets its column
      zeroed for that step (so the other joints do the work rather than the
      clipping swallowing the step);
    * lambda adapts per row, Levenberg-Marquardt style: it starts at
      ``damping``, a step that lowers ``|e|`` is taken and divides lambda by
      3 (down to 1e-3), a step that does not is refused and multiplies it by
      4 (up to 10);
    * convergence: position error below ``position_tolerance`` [m] and (pose
      goals) rotation angle of ``R_goal R^T`` below ``rotation_tolerance``
      [rad];
    * at most ``max_iterations`` steps (taken or refused) per seed; a seed
      is given up earlier when even lambda = 10 cannot lower ``|e|`` (a
      local minimum), or when ``|e|`` did not halve over the last 10 steps
      (a stall).

    Seeds (:attr:`seeds`), in order: ``q_ref`` (clipped to the limits), the
    midpoint of the limits, then ``extra_seeds`` points of a Halton sequence
    over the solved joints' limit box.  A row goes on to the later seeds
    only when ``q_ref`` fails, and takes the first of them (in that order)
    that converges; the later seeds run side by side, which gives the same
    result as trying them one after the other.  All of this is per row, so a
    row's result does not depend on the rest of the batch.

    A row whose genes are not finite or lie outside their joints' limits is
    unreachable (genes are not clamped); so is a row that converges from no
    seed.  :meth:`reason` says which.

    Attributes:
        model: A serial chain of 1-DoF revolute joints.
        frame_id: The end-effector frame.
        position: ``(3,)`` goal position [m], world frame.
        rotation: ``(3, 3)`` goal orientation (world frame), or None for a position goal.
        lower: ``(n,)`` lower joint limits [rad].
        upper: ``(n,)`` upper joint limits [rad].
        q_ref: ``(n,)`` reference configuration [rad] (the first seed; the plan's start).
        solved: The solved joints (indices 0 .. n - 1); default
            :func:`choose_solved_joints` at ``q_ref``.
        max_iterations: Iteration cap per seed.
        max_step: Largest joint step per iteration [rad].
        damping: The initial DLS damping lambda (task units: [m], [rad]).
        position_tolerance: Convergence tolerance on the position [m].
        rotation_tolerance: Convergence tolerance on the orientation [rad].
        extra_seeds: Number of Halton seeds after ``q_ref`` and the midpoint;
            default 8 for a position goal, 24 for a pose goal (a 6-joint
            pose problem has up to 16 solution branches, a 3-joint position
            problem up to 4, and tight joint limits leave few basins that
            reach an in-limit branch).

    Raises:
        ModelError: The model is not a serial chain of revolute joints.
        ValueError: A pose goal for an arm of fewer than 6 joints; wrong
            shapes; a rotation that is not a rotation matrix; limits with
            lower > upper or not finite; a bad ``solved`` tuple or parameter.
    """

    model: pin.Model
    frame_id: int
    position: np.ndarray
    rotation: np.ndarray | None
    lower: np.ndarray
    upper: np.ndarray
    q_ref: np.ndarray
    solved: tuple[int, ...] | None = None
    max_iterations: int = 60
    max_step: float = 0.5
    damping: float = 1e-2
    position_tolerance: float = 1e-6
    rotation_tolerance: float = 1e-6
    extra_seeds: int | None = None
    _chain: _Chain = field(init=False, repr=False)
    _seeds: np.ndarray = field(init=False, repr=False)
    _solved_lower: np.ndarray = field(init=False, repr=False)  # (k, 1)
    _solved_upper: np.ndarray = field(init=False, repr=False)  # (k, 1)
    _solved_wraps: np.ndarray = field(init=False, repr=False)  # solved joints spanning a turn

    #: Bounds of the adaptive damping lambda.
    _LAMBDA_MIN = 1e-3
    _LAMBDA_MAX = 10.0
    #: A seed is given up when |e| did not halve over this many steps.
    _STALL_WINDOW = 10

    def __post_init__(self) -> None:
        chain = _chain(self.model, self.frame_id)
        n = chain.n
        setattr_ = object.__setattr__  # the dataclass is frozen
        setattr_(self, "_chain", chain)
        task_dim = 3 if self.rotation is None else 6
        if n < task_dim:
            what = "position" if task_dim == 3 else "pose (position and orientation)"
            raise ValueError(
                f"a {what} goal needs an arm of at least {task_dim} joints, this one has {n}"
                + ("; give a position goal only" if task_dim == 6 and n >= 3 else "")
            )
        p = np.array(self.position, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"goal position must be 3 finite numbers [m], got {self.position!r}")
        p.setflags(write=False)
        setattr_(self, "position", p)
        if self.rotation is not None:
            R = np.array(self.rotation, dtype=float)
            if R.shape != (3, 3) or not np.all(np.isfinite(R)):
                raise ValueError(f"goal rotation must be a finite 3x3 matrix, got {R.shape}")
            if not (np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0.0):
                raise ValueError("goal rotation is not a rotation matrix (R^T R = I, det R = 1)")
            R.setflags(write=False)
            setattr_(self, "rotation", R)
        for name in ("lower", "upper", "q_ref"):
            a = np.array(getattr(self, name), dtype=float)
            if a.shape != (n,) or not np.all(np.isfinite(a)):
                raise ValueError(f"{name} must be {n} finite angles [rad], got shape {a.shape}")
            a.setflags(write=False)
            setattr_(self, name, a)
        bad = np.flatnonzero(self.lower > self.upper)
        if bad.size:
            raise ValueError(f"lower > upper for joint(s) {bad.tolist()}")
        if self.extra_seeds is None:
            setattr_(self, "extra_seeds", 8 if task_dim == 3 else 24)
        for name, least in (("max_iterations", 1), ("extra_seeds", 0)):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= least):
                raise ValueError(f"{name} must be an int >= {least}, got {v!r}")
        for name in ("max_step", "damping", "position_tolerance", "rotation_tolerance"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be > 0, got {v!r}")
        if self.solved is None:
            solved = choose_solved_joints(self.model, self.frame_id, self.q_ref, task_dim)
        else:
            solved = tuple(sorted(int(j) for j in self.solved))
            if len(solved) != task_dim or len(set(solved)) != task_dim:
                raise ValueError(
                    f"a {'pose' if task_dim == 6 else 'position'} goal needs {task_dim} distinct "
                    f"solved joints, got {self.solved!r}"
                )
            if not all(0 <= j < chain.m for j in solved):
                raise ValueError(
                    f"solved joints must be among 0 .. {chain.m - 1} (the joints moving the "
                    f"frame), got {self.solved!r}"
                )
        setattr_(self, "solved", solved)
        s = np.array(solved)
        lo, hi = self.lower[s], self.upper[s]
        setattr_(self, "_solved_lower", lo[:, None])
        setattr_(self, "_solved_upper", hi[:, None])
        setattr_(self, "_solved_wraps", np.flatnonzero(hi - lo >= 2.0 * np.pi))
        halton = [
            [_halton(i, _HALTON_PRIMES[d]) for d in range(s.size)]
            for i in range(1, (self.extra_seeds or 0) + 1)
        ]
        seeds = np.array(
            [np.clip(self.q_ref[s], lo, hi), 0.5 * (lo + hi)]
            + [lo + np.array(u) * (hi - lo) for u in halton]
        )
        seeds.setflags(write=False)
        setattr_(self, "_seeds", seeds)

    # -- properties --------------------------------------------------------

    @property
    def task_dim(self) -> int:
        """3 for a position goal, 6 for a pose goal."""
        return 3 if self.rotation is None else 6

    @property
    def solved_joints(self) -> tuple[int, ...]:
        """The solved joints (indices, ascending)."""
        assert self.solved is not None
        return self.solved

    @property
    def posture_joints(self) -> tuple[int, ...]:
        """The joints set by the posture genes (indices, ascending)."""
        return tuple(j for j in range(self._chain.n) if j not in self.solved_joints)

    @property
    def n_posture(self) -> int:
        """Number of posture genes: n - 3 (position goal) or n - 6 (pose goal)."""
        return self._chain.n - self.task_dim

    @property
    def posture_names(self) -> tuple[str, ...]:
        """Names of the posture joints (the model's joint names)."""
        return tuple(self.model.names[j + 1] for j in self.posture_joints)

    @property
    def seeds(self) -> np.ndarray:
        """``(2 + extra_seeds, task_dim)`` seeds of the solved joints [rad], in order."""
        return self._seeds

    # -- public API --------------------------------------------------------

    def solve(self, posture: np.ndarray) -> IKSolution:
        """Goal configurations of a batch of posture genes.

        Args:
            posture: ``(B, P)`` posture genes [rad] (P = :attr:`n_posture`;
                ``(B,)`` is accepted when P = 1).

        Returns:
            ``(B, n)`` configurations (NaN rows where unreachable) and the
            ``(B,)`` reachability mask.

        Raises:
            ValueError: ``posture`` has the wrong shape.
        """
        run = self._run(self._genes(posture))
        return IKSolution(q=run.q, reachable=run.reachable)

    def solve_one(self, posture_row: np.ndarray) -> np.ndarray | None:
        """The goal configuration ``(n,)`` [rad] of one row of posture genes, or None."""
        row = np.asarray(posture_row, dtype=float).reshape(1, self.n_posture)
        sol = self.solve(row)
        return sol.q[0] if sol.reachable[0] else None

    def reasons(self, posture: np.ndarray) -> list[str]:
        """Why each row of ``posture`` is unreachable (``""`` for reachable rows).

        Solves the batch again (the same result as :meth:`solve`).

        Returns:
            One message per row: ``"posture gene outside the joint limits: ..."``
            or ``"did not converge within N iterations from any of S seeds
            (best residual X m[, Y rad])"``.
        """
        g = self._genes(posture)
        run = self._run(g)
        out = []
        for i in range(g.shape[0]):
            if run.reachable[i]:
                out.append("")
            elif not run.in_limits[i]:
                out.append(self._limits_reason(g[i]))
            else:
                rot = f", {run.best_rotation[i]:.3g} rad" if self.rotation is not None else ""
                out.append(
                    f"did not converge within {self.max_iterations} iterations from any of "
                    f"{len(self.seeds)} seeds (best residual {run.best_position[i]:.3g} m{rot})"
                )
        return out

    def reason(self, posture_row: np.ndarray) -> str:
        """Why one row of posture genes ``(P,)`` is unreachable (``""`` if it is reachable)."""
        row = np.asarray(posture_row, dtype=float).reshape(1, self.n_posture)
        return self.reasons(row)[0]

    def task_errors(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position error [m] and rotation error [rad] of configurations ``(B, n)``.

        Returns:
            ``(B,)`` ``|p_goal - p|`` and ``(B,)`` ``|log3(R_goal R^T)|`` (zeros
            for a position goal).
        """
        R, p, _ = frame_kinematics(self.model, self.frame_id, np.atleast_2d(q))
        b = p.shape[0]
        goal = _Segments([], *self._goal_columns(b))
        _, ep, er = self._error(R.transpose(1, 2, 0), p.T, goal)
        return ep, er

    def residual(self, q: np.ndarray) -> np.ndarray:
        """Norm of the task error ``e`` of configurations ``(B, n)``: ``(B,)``.

        For a pose goal, the norm of the 6-vector ``[p_goal - p [m]; log3(R_goal R^T) [rad]]``.
        """
        ep, er = self.task_errors(q)
        return np.sqrt(ep * ep + er * er)

    # -- internals ---------------------------------------------------------

    def _genes(self, posture: np.ndarray) -> np.ndarray:
        """``posture`` as a ``(B, P)`` float array."""
        p = self.n_posture
        g = np.asarray(posture, dtype=float)
        if p == 1 and g.ndim == 1:
            g = g[:, None]
        if p == 0 and g.ndim == 1 and g.size == 0:
            g = g.reshape(1, 0)
        if g.ndim != 2 or g.shape[1] != p:
            names = " ".join(self.posture_names) or "none"
            raise ValueError(
                f"expected (B, {p}) posture genes (joints: {names}), got shape {np.shape(posture)}"
            )
        return g

    def _limits_reason(self, genes: np.ndarray) -> str:
        """The message for a row whose genes are not all within their joints' limits."""
        parts = []
        for g, j in zip(genes, self.posture_joints, strict=True):
            lo, hi = self.lower[j], self.upper[j]
            if not lo <= g <= hi:
                parts.append(
                    f"joint '{self.model.names[j + 1]}' = {g:.6g} rad, limits [{lo:.6g}, {hi:.6g}]"
                )
        return "posture gene outside the joint limits: " + "; ".join(parts)

    def _goal_columns(self, b: int) -> tuple[np.ndarray, np.ndarray | None]:
        """This goal for ``b`` rows: ``(3, b)`` position, ``(3, 3, b)`` orientation (or None)."""
        gp = np.repeat(self.position[:, None], b, axis=1)
        if self.rotation is None:
            return gp, None
        return gp, np.repeat(self.rotation[:, :, None], b, axis=2)

    def _error(
        self, R: np.ndarray, p: np.ndarray, seg: _Segments
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Task error ``(task_dim, N)`` of frame poses, its position [m] and angle [rad] norms.

        The goals are the rows' ``seg.goal_pos`` and ``seg.goal_rot``.
        """
        assert seg.goal_pos is not None
        e = seg.goal_pos - p
        ep = _norm3(e)
        if seg.goal_rot is None:
            return e, ep, np.zeros_like(ep)
        w = _log3(_mm(seg.goal_rot, R.transpose(1, 0, 2)))
        return np.concatenate([e, w]), ep, _norm3(w)

    def _step(self, J: np.ndarray, e: np.ndarray, lam: np.ndarray, qs: np.ndarray) -> np.ndarray:
        """The DLS steps ``(k, N)``, limit-aware and step-limited (see the class docstring).

        Args:
            J: ``(d, k, N)`` Jacobians (d = task_dim rows).
            e: ``(d, N)`` task errors.
            lam: ``(N,)`` damping.
            qs: ``(k, N)`` solved joints [rad].
        """
        lo, hi = self._solved_lower, self._solved_upper
        d, k = J.shape[:2]

        def dls(J: np.ndarray, e: np.ndarray, lam2: np.ndarray) -> np.ndarray:
            A = J[:, None, 0] * J[None, :, 0]
            for c in range(1, k):
                A += J[:, None, c] * J[None, :, c]
            A.reshape(d * d, -1)[:: d + 1] += lam2  # the diagonal
            y = _spd_solve(A, e)
            dq = J[0] * y[0]
            for r in range(1, d):
                dq += J[r] * y[r]
            return dq

        # joints on a limit that the gradient J^T e pushes outwards sit this step out
        g = J[0] * e[0]
        for r in range(1, d):
            g += J[r] * e[r]
        blocked = ((qs <= lo) & (g < 0.0)) | ((qs >= hi) & (g > 0.0))
        dq = dls(J * ~blocked if blocked.any() else J, e, lam * lam)
        big = np.max(np.abs(dq), axis=0)
        scale = np.where(big > self.max_step, self.max_step / np.maximum(big, 1e-300), 1.0)
        return dq * scale

    def _project(self, qs: np.ndarray) -> np.ndarray:
        """Solved joints ``(k, N)`` brought onto their limits.

        A joint whose range spans a full turn or more is first wrapped by
        whole turns into it (the same rotation); then every joint is clipped.
        """
        lo, hi = self._solved_lower, self._solved_upper
        wrap = self._solved_wraps
        if wrap.size:
            a = qs[wrap]
            out = (a < lo[wrap]) | (a > hi[wrap])
            qs[wrap] = np.where(out, lo[wrap] + np.mod(a - lo[wrap], 2.0 * np.pi), a)
        return np.clip(qs, lo, hi)

    def _descend(self, seg: _Segments, qs: np.ndarray, seeds_per_row: int = 1) -> _Descent:
        """Run the adaptive DLS from ``(k, N)`` seeds ``qs`` on the chains ``seg`` (N rows).

        With ``seeds_per_row`` m > 1, the N runs are m seeds (in their order)
        for each of N / m batch rows, row-major; a run stops as soon as an
        earlier seed of its row has converged, since only the first
        converged seed of a row counts.  That changes no row's result.
        """
        d = self.task_dim
        tol_p, tol_r = self.position_tolerance, self.rotation_tolerance
        qs = np.array(qs, dtype=float)
        R, p, J = _evaluate(seg, qs)
        assert J is not None
        e, ep, er = self._error(R, p, seg)
        out_ep, out_er = ep.copy(), er.copy()
        converged = (ep < tol_p) & (er < tol_r)
        m = seeds_per_row
        winner = np.full(qs.shape[1] // m, m)  # each row's first converged seed so far
        if m > 1:
            hit = np.flatnonzero(converged)
            np.minimum.at(winner, hit // m, hit % m)
        # the state of the rows still descending
        act = np.flatnonzero(~converged & (np.arange(qs.shape[1]) % m < winner.repeat(m)))
        seg = seg.take(act)
        qa, ea, Ja = qs[:, act], e[:, act], J[:d, :, act]
        na = _norm(ea)
        lam = np.full(act.size, self.damping)
        window = self._STALL_WINDOW
        past = np.empty((window, act.size))  # |e| of the last `window` iterations, cyclically
        past[0] = na
        for it in range(1, self.max_iterations + 1):
            if act.size == 0:
                break
            qt = self._project(qa + self._step(Ja, ea, lam, qa))
            R, p, Jt = _evaluate(seg, qt)
            assert Jt is not None
            et, ept, ert = self._error(R, p, seg)
            nt = _norm(et)
            ok = (ept < tol_p) & (ert < tol_r)
            take = ok | (nt < na)
            qa = np.where(take, qt, qa)
            ea = np.where(take, et, ea)
            Ja = np.where(take, Jt[:d], Ja)
            na = np.where(take, nt, na)
            idx = act[take]
            out_ep[idx], out_er[idx] = ept[take], ert[take]
            stuck = ~take & (lam >= self._LAMBDA_MAX)
            lam = np.where(
                take,
                np.maximum(lam / 3.0, self._LAMBDA_MIN),
                np.minimum(lam * 4.0, self._LAMBDA_MAX),
            )
            slot = it % window
            if it >= window:
                stuck |= na > 0.5 * past[slot]  # |e| did not halve in `window` iterations
            past[slot] = na
            end = ok | stuck
            if m > 1 and ok.any():
                hit = act[ok]
                np.minimum.at(winner, hit // m, hit % m)
                end |= act % m > winner[act // m]
            if end.any():
                qs[:, act[end]] = qa[:, end]
                converged[act[ok]] = True
                keep = np.flatnonzero(~end)
                act, seg, lam, past, na = (
                    act[keep],
                    seg.take(keep),
                    lam[keep],
                    past[:, keep],
                    na[keep],
                )
                qa, ea, Ja = qa[:, keep], ea[:, keep], Ja[..., keep]
        qs[:, act] = qa
        return _Descent(qs, converged, out_ep, out_er)

    def _solve_goals(
        self, positions: np.ndarray, rotations: np.ndarray | None, posture: np.ndarray
    ) -> IKSolution:
        """:meth:`solve` with a goal of its own for each row (tests, diagnostics).

        The same computation as :meth:`solve` (which gives every row this
        object's goal), so row i's result is the one a :class:`SpatialGoalIK`
        with goal ``(positions[i], rotations[i])`` gives for ``posture[i]``.

        Args:
            positions: ``(B, 3)`` goal positions [m].
            rotations: ``(B, 3, 3)`` goal orientations, or None (position goals);
                None exactly when this object's goal is a position.
            posture: ``(B, P)`` posture genes [rad].
        """
        g = self._genes(posture)
        b = g.shape[0]
        gp = np.array(positions, dtype=float).reshape(b, 3).T.copy()
        if (rotations is None) != (self.rotation is None):
            raise ValueError("rotations must be given exactly when this goal is a pose")
        gR = None
        if rotations is not None:
            gR = np.array(rotations, dtype=float).reshape(b, 3, 3).transpose(1, 2, 0).copy()
        run = self._run(g, (gp, gR))
        return IKSolution(q=run.q, reachable=run.reachable)

    def _run(
        self, g: np.ndarray, goal: tuple[np.ndarray, np.ndarray | None] | None = None
    ) -> _Attempts:
        """Solve a batch of ``(B, P)`` genes, keeping what :meth:`reasons` needs.

        ``goal``: each row's ``(3, B)`` position and ``(3, 3, B)`` orientation
        (default: this object's goal for every row).
        """
        b, n = g.shape[0], self._chain.n
        gp, gR = self._goal_columns(b) if goal is None else goal
        s = np.array(self.solved_joints)
        post = np.array(self.posture_joints, dtype=int)
        in_limits = np.all((g >= self.lower[post]) & (g <= self.upper[post]), axis=1)  # NaN: False
        q = np.full((b, n), np.nan)
        reachable = np.zeros(b, dtype=bool)
        best_p = np.full(b, np.inf)
        best_r = np.full(b, np.inf)
        rows = np.flatnonzero(in_limits)
        if rows.size == 0:
            return _Attempts(q, reachable, in_limits, best_p, best_r)
        qfix = np.zeros((rows.size, n))
        qfix[:, post] = g[rows]
        seg = _segments(self._chain, self.solved_joints, qfix)._replace(
            goal_pos=gp[:, rows], goal_rot=None if gR is None else gR[..., rows]
        )
        seeds = self.seeds
        # stage 1: q_ref for every row
        d = self._descend(seg, np.repeat(seeds[0][:, None], rows.size, axis=1))
        best_p[rows], best_r[rows] = d.position_error, d.rotation_error
        ok = d.converged
        q[rows[ok][:, None], s] = d.qs[:, ok].T
        q[rows[ok][:, None], post] = g[rows[ok]]
        reachable[rows[ok]] = True
        # stage 2: the other seeds side by side for the rows q_ref did not solve
        left = np.flatnonzero(~ok)
        m = seeds.shape[0] - 1
        if left.size and m:
            pairs = np.repeat(left, m)  # row-major: (row, seed 1), (row, seed 2), ...
            d = self._descend(seg.take(pairs), np.tile(seeds[1:].T, (1, left.size)), m)
            conv = d.converged.reshape(left.size, m)
            err = (d.position_error + d.rotation_error).reshape(left.size, m)
            first = np.argmax(conv, axis=1)  # the first converged seed (0 if none)
            hit = conv.any(axis=1)
            pick = np.where(hit, first, np.argmin(err, axis=1))
            flat = np.arange(left.size) * m + pick
            r = rows[left]
            better = hit | (err[np.arange(left.size), pick] < best_p[r] + best_r[r])
            best_p[r] = np.where(better, d.position_error[flat], best_p[r])
            best_r[r] = np.where(better, d.rotation_error[flat], best_r[r])
            rh = r[hit]
            q[rh[:, None], s] = d.qs[:, flat[hit]].T
            q[rh[:, None], post] = g[rh]
            reachable[rh] = True
        if self.rotation is None:
            best_r = np.zeros(b)
        return _Attempts(q, reachable, in_limits, best_p, best_r)
