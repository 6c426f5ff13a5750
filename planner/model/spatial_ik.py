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

The solver is compiled (:mod:`planner.model.spatial_ik_kernels`, numba):
:func:`~planner.model.spatial_ik_kernels.ik_rows` solves one batch row at a
time, with scalar loops and a few scratch arrays.  Per row it composes the
chain cut at the solved joints once (the posture joints are fixed within a
row: the frame's pose is ``S_0 Rz(q_1) S_1 ... Rz(q_k) S_k`` with fixed
3x4 segments ``S_i``), then runs the seeds in order; each DLS iteration is
3k 3x4 products for the pose and the Jacobian columns ``[z_i x (p - p_i);
z_i]``, a 3x3 or 6x6 Gauss-Jordan solve and the projection onto the limits.
The rows are taken as ``range(first, stop, step)`` and dealt to threads by
:func:`planner.parallel.run_parts` (the kernel releases the GIL; batches of
fewer than 64 rows stay on the calling thread).  A row reads and writes only
its own data, and every product and sum is written out in a fixed order
(no BLAS, no fast-math), so its result does not depend on the other rows or
on the thread count, to the bit.  :func:`frame_kinematics` and :meth:`task_errors` use
the same kinematics (:func:`~planner.model.spatial_ik_kernels.frame_rows`),
cross-checked against ``pinocchio.framesForwardKinematics`` and
``pinocchio.computeFrameJacobian`` in tests/test_spatial_ik.py (the whole
chain and the chain cut at the solved joints), and the solver against a
step-by-step numpy and Pinocchio reference of its algorithm there.

Why compiled: the earlier numpy form ran the same algorithm over the whole
batch, elementwise, but the search's batches are small (about 40 rows, and
nearly all converge from the first seed within about 7 iterations), so each
iteration's dozens of numpy calls on ~40 columns were all overhead:
``planner.plan`` on ``builtin:ur5_shelf.toml`` spent 3.2 s of ~15 s in it
(374 calls, ~14,000 rows, ~230 us per row).  Measured side by side on this
project's 2-core VM (medians of 5; its speed moves by tens of percent from
one hour to the next): the 403 calls (14,776 rows) of that plan replayed,
180 -> 8.8 us per row (20x); batches of 40 random genes, 330 -> 10 us per
row (30x); one batch of 10,000 random genes (many unreachable rows, which
try every seed), 35 -> 9.7 us per row on one thread, 7.3 on two; the warm
``planner.plan`` (seed 0, the same plan), 8.1 -> 5.4 s and, in a slower
hour, 13.3 -> 9.7 s.  The results are the numpy form's to the bit for
position goals; for pose goals they differ by rounding only (numba's
``math.atan2`` and numpy's ``arctan2`` differ in the last bit for some
arguments), with the same rows reachable.  The price is the first use's
compile with an empty numba cache, 9-12 s here (as long as the broad phase's
:func:`planner.model.distance.pair_bounds_into`, measured alongside; most of
it numba's per-statement typing and lowering, a quarter LLVM), then a load
from the cache of under a second.  Building a solver compiles nothing
(:func:`choose_solved_joints` takes Pinocchio's Jacobian);
:func:`frame_kinematics` compiles its own small entry (about 1.2 s more).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import pinocchio as pin

from planner.exceptions import ModelError
from planner.lazy import lazy_import
from planner.model.kinematics import IKSolution, posture_rows
from planner.model.robot import joint_axes
from planner.parallel import default_num_threads, parallel_kernels, run_parts

if TYPE_CHECKING:
    from planner.model import spatial_ik_kernels as kernels
else:  # numba loads when a kernel first runs (planner.lazy)
    kernels = lazy_import("planner.model.spatial_ik_kernels")

__all__ = [
    "IKSolution",
    "SpatialGoalIK",
    "choose_solved_joints",
    "frame_kinematics",
    "pose_from_spec",
]

#: Pinocchio joint models accepted as 1-DoF revolute joints.
_REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")

#: Fewest rows per thread of a solve (:func:`planner.parallel.run_parts`).
_ROWS_PER_PART = 32


# ---------------------------------------------------------------------------
# The serial chain


@dataclass(frozen=True, eq=False)
class _Chain:
    """A serial chain of revolute joints up to a frame, as the kernels take it.

    Attributes:
        n: Number of joints of the model.
        m: Number of joints moving the frame (the frame hangs on joint m).
        place: ``(m + 1, 3, 4)`` each joint's placement ``[R | t]`` in its parent
            joint's frame (t [m]), then the frame's placement in joint m's frame.
        turn: ``(m, 3, 3, 3)`` for each joint's unit axis ``a`` (in its own frame):
            a rotation ``Q`` with ``Q e_z = a`` (``Q = I`` for Z joints), ``K``
            (the cross-product matrix of ``a``) and ``K @ K``.
    """

    n: int
    m: int
    place: np.ndarray
    turn: np.ndarray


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
    place = np.empty((m + 1, 3, 4))
    for j in range(m):
        placement = model.jointPlacements[j + 1]
        place[j, :, :3], place[j, :, 3] = placement.rotation, placement.translation
    place[m, :, :3], place[m, :, 3] = frame.placement.rotation, frame.placement.translation
    turn = np.empty((m, 3, 3, 3))
    for j, a in enumerate(axes):
        k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
        turn[j] = _z_alignment(a), k, k @ k
    return _Chain(n=n, m=m, place=place, turn=turn)


def frame_kinematics(
    model: pin.Model, frame_id: int, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World pose and ``LOCAL_WORLD_ALIGNED`` Jacobian of a frame, for a batch of configurations.

    The IK solver's own computation (its compiled kernel, with every joint
    that moves the frame solved); it agrees with
    ``pinocchio.framesForwardKinematics`` and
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
    qb = np.array(qa.reshape(-1, chain.n), order="C")  # a writable copy: one kernel variant
    T, Jm, _ = _frames(chain, tuple(range(chain.m)), qb, np.zeros((1, 3, 4)), 3)
    J = np.zeros((qb.shape[0], 6, chain.n))
    J[:, :, : chain.m] = Jm
    Rb, pb = T[:, :, :3], T[:, :, 3]
    if qa.ndim == 1:
        return Rb[0], pb[0], J[0]
    return Rb, pb, J


def _frames(
    chain: _Chain, solved: tuple[int, ...], q: np.ndarray, goal: np.ndarray, task_dim: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pose, Jacobian and task error of the chain's frame at ``(B, n)`` configurations.

    The solver's computation (:func:`planner.model.spatial_ik_kernels.frame_rows`):
    the chain cut at the ``solved`` joints, the other joints fixed at ``q``.

    Args:
        chain: The chain.
        solved: The solved joints, ascending (among the m joints moving the frame).
        q: ``(B, n)`` joint angles [rad], C-contiguous and writable.
        goal: ``(1, 3, 4)`` (or ``(B, 3, 4)``) the goal ``[R_goal | p_goal]`` (p [m]).
        task_dim: 3 (position goal: R_goal unread) or 6 (pose goal).

    Returns:
        ``(B, 3, 4)`` poses ``[R | p]`` (p [m]), ``(B, 6, k)`` Jacobians in the
        solved joints and ``(B, 2)`` position [m] and rotation [rad] errors.
    """
    b, k = q.shape[0], len(solved)
    gene_of = np.arange(chain.n, dtype=np.int64)
    gene_of[list(solved)] = -1
    T, J, err = np.empty((b, 3, 4)), np.empty((b, 6, k)), np.empty((b, 2))
    args = (q, gene_of, np.array(solved, dtype=np.int64), chain.place, chain.turn, goal, task_dim)
    kernels.frame_rows(*args, T, J, err, 0, b, 1)
    return T, J, err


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
        ValueError: ``task_dim`` is not 3 or 6, fewer than ``task_dim``
            joints move the frame, or ``q_ref`` has the wrong shape.
    """
    if task_dim not in (3, 6):
        raise ValueError(f"task_dim must be 3 (position) or 6 (pose), got {task_dim}")
    chain = _chain(model, frame_id)
    if chain.m < task_dim:
        raise ValueError(
            f"a {'pose' if task_dim == 6 else 'position'} goal needs {task_dim} joints moving "
            f"the frame, but only {chain.m} do"
        )
    # Pinocchio's Jacobian (frame_kinematics' to 1e-12): a solver's construction
    # then compiles no kernel of its own (frame_kinematics would compile frame_rows)
    q = np.asarray(q_ref, dtype=float)
    if q.shape != (chain.n,):
        raise ValueError(f"expected q_ref of shape ({chain.n},), got {q.shape}")
    J = pin.computeFrameJacobian(model, model.createData(), q, frame_id, pin.LOCAL_WORLD_ALIGNED)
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


class _SolverArrays(NamedTuple):
    """A solver's constant arguments of :func:`planner.model.spatial_ik_kernels.ik_rows`.

    Writable copies (numba types a read-only array apart: a second compile).
    """

    gene_limits: np.ndarray  # (2, P) the posture joints' lower and upper limits [rad]
    gene_of: np.ndarray  # (n,) int64: each joint's gene column, -1 for a solved joint
    solved: np.ndarray  # (k,) int64: the solved joints, ascending
    seeds: np.ndarray  # (S, k) the seeds [rad], in order
    limits: np.ndarray  # (2, k) the solved joints' lower and upper limits [rad]
    goal: np.ndarray  # (1, 3, 4) the goal [R_goal | p_goal] (R_goal zero for a position goal)
    settings: np.ndarray  # (kernels.SETTINGS,) step, damping, tolerances, damping bounds, caps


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
    that converges.  All of this is per row (one compiled loop per row, the
    rows dealt to threads), so a row's result does not depend on the rest of
    the batch or on the thread count.

    For an unreachable row, :meth:`reasons` reports the best residual: the
    position [m] and rotation [rad] errors at the end of the ``q_ref``
    attempt, or of the later attempt with the least sum of the two if that
    is less.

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
    _solver: _SolverArrays = field(init=False, repr=False)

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
        halton = [
            [_halton(i, _HALTON_PRIMES[d]) for d in range(s.size)]
            for i in range(1, (self.extra_seeds or 0) + 1)
        ]
        seeds = np.array(
            [np.clip(self.q_ref[s], lo, hi), 0.5 * (lo + hi)]
            + [lo + np.array(u) * (hi - lo) for u in halton]
        )
        gene_of = np.full(n, -1, dtype=np.int64)
        posture = [j for j in range(n) if j not in solved]
        gene_of[posture] = np.arange(len(posture))
        settings = np.empty(kernels.SETTINGS)
        settings[kernels.MAX_STEP] = self.max_step
        settings[kernels.DAMPING] = self.damping
        settings[kernels.TOL_POSITION] = self.position_tolerance
        settings[kernels.TOL_ROTATION] = self.rotation_tolerance
        settings[kernels.LAMBDA_MIN] = self._LAMBDA_MIN
        settings[kernels.LAMBDA_MAX] = self._LAMBDA_MAX
        settings[kernels.MAX_ITERATIONS] = self.max_iterations
        settings[kernels.STALL_WINDOW] = self._STALL_WINDOW
        solver = _SolverArrays(
            gene_limits=np.array([self.lower[posture], self.upper[posture]]).reshape(2, -1),
            gene_of=gene_of,
            solved=s.astype(np.int64),
            seeds=seeds.copy(),
            limits=np.array([lo, hi]),
            goal=_goal_array(p, self.rotation)[None],
            settings=settings,
        )
        setattr_(self, "_solver", solver)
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
        qa = np.atleast_2d(np.asarray(q, dtype=float))
        n = self._chain.n
        if qa.ndim != 2 or qa.shape[1] != n:
            raise ValueError(f"expected q of shape (B, {n}), got {np.shape(q)}")
        q_rows = np.array(qa, order="C")  # a writable copy
        moving = tuple(range(self._chain.m))
        _, _, err = _frames(self._chain, moving, q_rows, self._solver.goal, self.task_dim)
        return err[:, 0], err[:, 1]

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
        names = " ".join(self.posture_names) or "none"
        return posture_rows(posture, p, f"(B, {p}) posture genes (joints: {names})")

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
        if (rotations is None) != (self.rotation is None):
            raise ValueError("rotations must be given exactly when this goal is a pose")
        gp = np.array(positions, dtype=float).reshape(b, 3)
        gR = None if rotations is None else np.array(rotations, dtype=float).reshape(b, 3, 3)
        goal = np.zeros((b, 3, 4))
        goal[:, :, 3] = gp
        if gR is not None:
            goal[:, :, :3] = gR
        run = self._run(g, goal)
        return IKSolution(q=run.q, reachable=run.reachable)

    def _run(self, g: np.ndarray, goal: np.ndarray | None = None) -> _Attempts:
        """Solve a batch of ``(B, P)`` genes, keeping what :meth:`reasons` needs.

        Every row runs alone in :func:`planner.model.spatial_ik_kernels.ik_rows`
        (the rows dealt to threads by :func:`planner.parallel.run_parts`).

        Args:
            g: ``(B, P)`` posture genes [rad].
            goal: ``(B, 3, 4)`` each row's goal ``[R_goal | p_goal]`` (p [m];
                R_goal unread for a position goal); default: this object's
                goal for every row.
        """
        b, n = g.shape[0], self._chain.n
        sol = self._solver
        q = np.empty((b, n))
        status = np.empty(b, dtype=np.int64)
        best = np.empty((b, 2))
        args = (
            np.array(g, dtype=float, order="C"), sol.gene_limits, sol.gene_of, sol.solved,
            self._chain.place, self._chain.turn, sol.seeds, sol.limits,
            sol.goal if goal is None else goal, self.task_dim, sol.settings, q, status, best,
        )  # fmt: skip
        # a thread's hand-off costs more than a part of fewer rows (planner.parallel)
        threads = parallel_kernels(default_num_threads()) if b >= 2 * _ROWS_PER_PART else 1
        run_parts(kernels.ik_rows, args, b, threads, min_rows=_ROWS_PER_PART)
        return _Attempts(
            q, status == kernels.REACHED, status != kernels.OUTSIDE_LIMITS, best[:, 0], best[:, 1]
        )


def _goal_array(position: np.ndarray, rotation: np.ndarray | None) -> np.ndarray:
    """The goal ``[R_goal | p_goal]`` ``(3, 4)`` (p [m]; R_goal zero for a position goal)."""
    goal = np.zeros((3, 4))
    goal[:, 3] = position
    if rotation is not None:
        goal[:, :3] = rotation
    return goal
