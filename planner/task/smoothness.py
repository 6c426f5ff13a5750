"""How smoothly a motion's torques change: the torque rate dτ/dt and the jumps at knots.

Time-optimal torques switch between their limits, and a real actuator cares
how fast (issue 16).  For a piecewise-polynomial trajectory, dτ/dt exists
inside every segment: dτ/dt = ∂τ/∂q q̇ + ∂τ/∂q̇ q̈ + M(q) q⃛
(:meth:`planner.model.dynamics.Dynamics.torque_rates`, Pinocchio's RNEA).
At a knot where the acceleration jumps, so does the torque, by
M(q) Δq̈: a step, whose rate is unbounded.  :func:`torque_smoothness`
reports both, per joint:

* the largest |dτ/dt| over each segment, sampled on its own with both ends
  (:meth:`planner.task.trajectory.Trajectory.sample_segments`, one-sided at
  the knots), at least :data:`MIN_SAMPLES_PER_SEGMENT` intervals a segment;
* the largest |τ(knot⁺) - τ(knot⁻)| [N·m] over the knots: zero to rounding
  for the paper's family (C²: the acceleration is carried over at every via
  point), and for a retimed plan the steps of TOPP-RA's piecewise-constant
  path acceleration;
* the largest |τ(0) - G(q(0))| and |τ(T) - G(q(T))| [N·m]: the step from the
  torque that holds the arm at rest before the motion to the motion's first
  torque, and back at its end.  Zero to rounding for the paper's family
  (it starts and ends with zero acceleration); a time-optimal retiming
  starts at full acceleration, a step as large as a torque limit.

:func:`rate_excess` tells whether a motion keeps a torque-rate bound
(``constraints.max_torque_rate``): every rate within it, and no step at a
knot or at either end beyond rounding (:data:`STEP_TOLERANCE`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.task.problem import Problem
from planner.task.trajectory import SegmentSamples, Trajectory, TrajectorySamples

__all__ = [
    "MIN_SAMPLES_PER_SEGMENT",
    "STEP_TOLERANCE",
    "TorqueSmoothness",
    "rate_excess",
    "sample_states",
    "sampled_rate_violation",
    "torque_smoothness",
]

#: Fewest sampling intervals per segment for the torque rate: dτ/dt is smooth
#: inside a segment but not linear (the jerk of a quintic is quadratic in time).
MIN_SAMPLES_PER_SEGMENT = 10

#: A torque step [N·m] at a knot or an end at most this fraction of the
#: joint's torque limit is rounding, not a step (a step's rate is unbounded).
STEP_TOLERANCE = 1e-6


@dataclass(frozen=True)
class TorqueSmoothness:
    """The torque rates and steps of one motion, per joint.

    Attributes:
        max_abs_rate: ``(n,)`` largest |dτ_i/dt| inside the segments [N·m/s].
        max_abs_jump: ``(n,)`` largest |Δτ_i| at a knot [N·m] (zeros for one segment).
        rate_time: When the largest |dτ_i/dt| of any joint occurs [s].
        samples_per_segment: Sampling intervals per segment used.
        max_abs_end_step: ``(n,)`` largest |τ_i - G_i(q)| at the start and
            the end [N·m]: the step from the holding torque at rest.
        max_rate_time: ``(n,)`` when each joint's largest |dτ_i/dt| occurs [s].
        max_step_time: ``(n,)`` where each joint's largest step (at a knot or
            an end) is [s].
    """

    max_abs_rate: np.ndarray
    max_abs_jump: np.ndarray
    rate_time: float
    samples_per_segment: int
    max_abs_end_step: np.ndarray
    max_rate_time: np.ndarray
    max_step_time: np.ndarray

    @property
    def max_rate(self) -> float:
        """The largest |dτ/dt| of any joint [N·m/s]."""
        return float(self.max_abs_rate.max())

    @property
    def max_jump(self) -> float:
        """The largest |Δτ| of any joint at a knot [N·m]."""
        return float(self.max_abs_jump.max())


def torque_smoothness(
    problem: Problem, trajectory: Trajectory, samples_per_segment: int
) -> TorqueSmoothness:
    """The torque rates and knot steps of one trajectory of the problem's arm.

    Args:
        problem: The built problem (its dynamics).
        trajectory: The motion (batch of 1).
        samples_per_segment: Sampling intervals per segment (at least
            :data:`MIN_SAMPLES_PER_SEGMENT` are used).

    Raises:
        ValueError: A batch of more than one, or ``samples_per_segment`` < 1.
    """
    if trajectory.batch != 1:
        raise ValueError(f"torque_smoothness takes one trajectory, not {trajectory.batch}")
    if int(samples_per_segment) < 1:
        raise ValueError(f"samples_per_segment must be at least 1, got {samples_per_segment!r}")
    k = max(int(samples_per_segment), MIN_SAMPLES_PER_SEGMENT)
    s = trajectory.sample_segments(k)
    q, qd, qdd, qddd = s.q[0], s.qd[0], s.qdd[0], s.qddd[0]  # (S, K + 1, n)
    dyn = problem.dynamics
    rate = np.abs(dyn.torque_rates(q, qd, qdd, qddd))
    worst = np.unravel_index(int(np.argmax(rate)), rate.shape)
    n = q.shape[-1]
    edge = [0, -1]  # each segment's two ends
    every = _torque_steps(problem, s.q[:, :, edge], s.qd[:, :, edge], s.qdd[:, :, edge])[0]
    end_steps, steps = every[:2], every[2:]  # (2, n): start, end; (S - 1, n): the knots
    jump = steps.max(axis=0) if len(steps) else np.zeros(n)
    times = np.concatenate([[s.t[0, 0, 0], s.t[0, -1, -1]], s.t[0, 1:, 0]])
    return TorqueSmoothness(
        max_abs_rate=rate.reshape(-1, n).max(axis=0),
        max_abs_jump=jump,
        rate_time=float(s.t[0][worst[:2]]),
        samples_per_segment=k,
        max_abs_end_step=end_steps.max(axis=0),
        max_rate_time=s.t[0].reshape(-1)[np.argmax(rate.reshape(-1, n), axis=0)],
        max_step_time=times[np.argmax(every, axis=0)],
    )


def rate_excess(
    smooth: TorqueSmoothness, limits: np.ndarray, torque_limits: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """How a motion misses a torque-rate bound, per joint.

    Args:
        smooth: The motion's rates and steps (:func:`torque_smoothness`).
        limits: ``(n,)`` the bound on |dτ_i/dt| [N·m/s].
        torque_limits: ``(n,)`` the torque limits [N·m] (the steps' tolerance:
            :data:`STEP_TOLERANCE` of them).

    Returns:
        ``(n,)`` max(0, |dτ_i/dt| - bound) [N·m/s], and ``(n,)`` the largest
        step of each joint beyond the tolerance (at a knot or an end) [N·m],
        else 0.  Both zero: the bound holds at the samples.
    """
    limits = np.asarray(limits, dtype=float)
    over = np.maximum(smooth.max_abs_rate - limits, 0.0)
    step = np.maximum(smooth.max_abs_jump, smooth.max_abs_end_step)
    tol = STEP_TOLERANCE * np.asarray(torque_limits, dtype=float)
    return over, np.where(step > tol, step, 0.0)


def sampled_rate_violation(
    problem: Problem,
    trajectory: Trajectory,
    samples_per_segment: int,
    samples: TrajectorySamples | None = None,
) -> np.ndarray:
    """``(B,)`` how far B trajectories miss ``constraints.max_torque_rate`` at their samples.

    Sums max(0, |dτ_i/dt| / bound_i - 1) over the samples of
    :meth:`~planner.task.trajectory.Trajectory.sample` and the joints, plus
    step_i / τ_i,max for every torque step beyond :data:`STEP_TOLERANCE` at
    a knot or an end (a step's rate is unbounded).  Zero: the bound holds at
    the samples.  The paper's polynomials have no steps (C², at rest with
    zero acceleration at both ends).

    Args:
        problem: The built problem; its scenario must set the bound.
        trajectory: B trajectories.
        samples_per_segment: Sampling intervals per segment.
        samples: Their samples at that density (:meth:`Trajectory.sample`), if taken.

    Raises:
        ValueError: The scenario sets no bound.
    """
    limits = problem.torque_rate_limits
    if limits is None:
        raise ValueError("the scenario sets no constraints.max_torque_rate")
    k = int(samples_per_segment)
    s = trajectory.sample(k) if samples is None else samples
    ends = trajectory.sample_segments(1)  # (B, S, 2, ...): each segment's two ends
    q, qd, qdd, qddd = sample_states(trajectory, k, s, ends)
    rate = problem.dynamics.torque_rates(q, qd, qdd, qddd)
    total = np.maximum(np.abs(rate) / limits - 1.0, 0.0).sum(axis=(1, 2))
    step = _torque_steps(problem, ends.q, ends.qd, ends.qdd)  # (B, S + 1, n)
    limit = problem.robot.torque_limits
    big = step > STEP_TOLERANCE * limit
    return total + np.where(big, step / limit, 0.0).sum(axis=(1, 2))


def sample_states(
    trajectory: Trajectory,
    samples_per_segment: int,
    samples: TrajectorySamples,
    ends: SegmentSamples | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """q, q̇, q̈ and q⃛ at the samples of :meth:`Trajectory.sample`, then at each inner knot's left.

    ``(B, N + S - 1, n)`` each: the samples (a knot's values those of the
    segment that starts there), then the end of every segment but the last,
    where the jerk (and so the torque rate) of the segment that ends there
    differs.  ``ends``: ``trajectory.sample_segments(1)``, if taken.
    """
    left = trajectory.sample_segments(1) if ends is None else ends
    jerk = trajectory.sample_jerk(int(samples_per_segment))
    parts = (samples.q, samples.qd, samples.qdd, jerk)
    last = (left.q, left.qd, left.qdd, left.qddd)
    return tuple(  # type: ignore[return-value]
        np.concatenate([x, e[:, :-1, -1]], axis=1) for x, e in zip(parts, last, strict=True)
    )


def _torque_steps(problem: Problem, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """``(B, S + 1, n)`` |Δτ| [N·m] at the start, the end, then each inner knot.

    From the states ``(B, S, 2, n)`` at each segment's two ends: the start's
    and the end's against the holding torque G(q) at rest, a knot's between
    the segments on its two sides.
    """
    dyn = problem.dynamics
    tau = dyn.torques(q, qd, qdd)
    rest = q[:, [0, -1], [0, -1]]  # (B, 2, n): the first and the last configuration
    holding = dyn.torques(rest, np.zeros_like(rest), np.zeros_like(rest))
    at_rest = np.abs(tau[:, [0, -1], [0, -1]] - holding)
    return np.concatenate([at_rest, np.abs(tau[:, 1:, 0] - tau[:, :-1, -1])], axis=1)
