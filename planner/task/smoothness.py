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
  path acceleration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.task.problem import Problem
from planner.task.trajectory import Trajectory

__all__ = ["MIN_SAMPLES_PER_SEGMENT", "TorqueSmoothness", "torque_smoothness"]

#: Fewest sampling intervals per segment for the torque rate: dτ/dt is smooth
#: inside a segment but not linear (the jerk of a quintic is quadratic in time).
MIN_SAMPLES_PER_SEGMENT = 10


@dataclass(frozen=True)
class TorqueSmoothness:
    """The torque rates and steps of one motion, per joint.

    Attributes:
        max_abs_rate: ``(n,)`` largest |dτ_i/dt| inside the segments [N·m/s].
        max_abs_jump: ``(n,)`` largest |Δτ_i| at a knot [N·m] (zeros for one segment).
        rate_time: When the largest |dτ_i/dt| of any joint occurs [s].
        samples_per_segment: Sampling intervals per segment used.
    """

    max_abs_rate: np.ndarray
    max_abs_jump: np.ndarray
    rate_time: float
    samples_per_segment: int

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
    if q.shape[0] > 1:
        ends = dyn.torques(q[:-1, -1], qd[:-1, -1], qdd[:-1, -1])
        starts = dyn.torques(q[1:, 0], qd[1:, 0], qdd[1:, 0])
        jump = np.abs(starts - ends).max(axis=0)
    else:
        jump = np.zeros(n)
    return TorqueSmoothness(
        max_abs_rate=rate.reshape(-1, n).max(axis=0),
        max_abs_jump=jump,
        rate_time=float(s.t[0][worst[:2]]),
        samples_per_segment=k,
    )
