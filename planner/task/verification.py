"""Dense re-check of a plan, at ``verify_factor`` times the search's density.

The search samples each trajectory at ``samples_per_segment`` points per
segment; a plan that is fine at those samples may still touch an obstacle or
exceed a torque limit between them.  :func:`verify` samples it again, at
least ten times denser, and reports torque-limit and joint-limit violations
there, and the minimum clearance to each obstacle.  Collisions are not only
sampled but certified in continuous time (:mod:`planner.model.certification`):
``collision_free`` is a proof that no link touches an obstacle at any time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.model.certification import certify
from planner.task.objective import sample_genes
from planner.task.problem import Problem
from planner.task.smoothness import rate_excess, torque_smoothness
from planner.task.trajectory import Trajectory, TrajectorySamples

__all__ = [
    "Contact",
    "RateExcess",
    "TorqueExcess",
    "VelocityExcess",
    "Verification",
    "verify",
    "verify_trajectory",
    "violations",
]


@dataclass(frozen=True)
class Contact:
    """The first sample at which a link touches an obstacle.

    Attributes:
        time: Time from the start [s].
        link: Link index, 1-based.
        obstacle: Target index, 1-based: an obstacle (scenario order), or
            beyond the obstacles a body of the arm (self-collision).
        distance: Coal distance there [m] (<= 0: penetration).
        target: What the link touches, in words (``obstacle 2``, ``link 2
            ('shoulder_lift_joint')``).
    """

    time: float
    link: int
    obstacle: int
    distance: float
    target: str = ""

    @property
    def what(self) -> str:
        """What the link touches: ``obstacle 2``, or a body of the arm (self-collision)."""
        return self.target or f"obstacle {self.obstacle}"


@dataclass(frozen=True)
class TorqueExcess:
    """The worst torque-limit violation.

    Attributes:
        joint: Joint index, 1-based.
        time: Time from the start [s].
        torque: The torque there [N·m].
        limit: The joint's limit [N·m].
    """

    joint: int
    time: float
    torque: float
    limit: float

    @property
    def excess(self) -> float:
        """|torque| - limit [N·m]."""
        return abs(self.torque) - self.limit


@dataclass(frozen=True)
class VelocityExcess:
    """The worst joint-velocity-limit violation.

    Attributes:
        joint: Joint index, 1-based.
        time: Time from the start [s].
        velocity: The joint velocity there [rad/s].
        limit: The joint's URDF velocity limit [rad/s].
    """

    joint: int
    time: float
    velocity: float
    limit: float

    @property
    def excess(self) -> float:
        """|velocity| - limit [rad/s]."""
        return abs(self.velocity) - self.limit


@dataclass(frozen=True)
class RateExcess:
    """The worst miss of the torque-rate bound (``constraints.max_torque_rate``).

    Attributes:
        joint: Joint index, 1-based.
        time: When [s].
        rate: |dτ/dt| there [N·m/s]; inf for a torque step.
        limit: The joint's bound [N·m/s].
        step: The torque step there [N·m] (at a knot, or from the holding
            torque at an end), or 0 when the miss is a rate.
    """

    joint: int
    time: float
    rate: float
    limit: float
    step: float = 0.0

    @property
    def excess(self) -> float:
        """|dτ/dt| - bound [N·m/s] (inf for a step)."""
        return self.rate - self.limit


@dataclass(frozen=True)
class Verification:
    """Outcome of the dense check.

    Attributes:
        samples_per_segment: Density used.
        n_samples: Number of samples checked.
        reachable: The goal orientation admits a configuration.
        collision_free: Certified: no contact at any time, between samples
            included (conservative advancement from Coal distances).
        samples_collision_free: No contact at any dense sample.
        clearance_lower_bound: Certified lower bound of the clearance over
            the continuous motion [m] (-inf unless ``collision_free``).
        certificate_queries: Distance queries the certificate added between
            the dense samples.
        within_torque_limits: |tau_i| <= tau_i,max at every dense sample.
        within_joint_limits: Angles within the URDF limits at every sample.
        min_clearance: Smallest distance of any link to each obstacle [m].
        max_abs_torque: Peak |tau| per joint [N·m].
        torque_limits: The limits [N·m].
        first_contact: Earliest contact, if any.
        worst_torque: Largest torque excess, if any.
        velocity_checked: The scenario constrains joint velocities
            (``constraints.velocity_limits``).
        within_velocity_limits: |dq_i/dt| <= the URDF velocity limit at every
            dense sample (True when not checked).
        worst_velocity: Largest velocity excess, if any (checked only).
        min_self_clearance: Smallest distance between two bodies of the arm
            checked for self-collision [m], or None (no self-collision check).
        unreachable_reason: Spatial arms whose goal map failed: why (a posture
            gene outside its joint's limits, or no convergence).
        rate_checked: The scenario bounds the torque rate
            (``constraints.max_torque_rate``).
        within_torque_rate: |dτ_i/dt| <= the bound inside every segment, at
            every dense sample, and no torque step at a knot or an end
            (True when not checked).
        worst_rate: The worst miss, if any (checked only).
    """

    samples_per_segment: int
    n_samples: int
    reachable: bool
    collision_free: bool
    samples_collision_free: bool
    clearance_lower_bound: float
    certificate_queries: int
    within_torque_limits: bool
    within_joint_limits: bool
    min_clearance: tuple[float, ...]
    max_abs_torque: tuple[float, ...]
    torque_limits: tuple[float, ...]
    first_contact: Contact | None
    worst_torque: TorqueExcess | None
    velocity_checked: bool = False
    within_velocity_limits: bool = True
    worst_velocity: VelocityExcess | None = None
    min_self_clearance: float | None = None
    unreachable_reason: str = ""
    rate_checked: bool = False
    within_torque_rate: bool = True
    worst_rate: RateExcess | None = None

    @property
    def passed(self) -> bool:
        """Every check holds."""
        return (
            self.reachable
            and self.collision_free
            and self.within_torque_limits
            and self.within_joint_limits
            and self.within_velocity_limits
            and self.within_torque_rate
        )


def verify(problem: Problem, genes: np.ndarray, factor: int | None = None) -> Verification:
    """Re-check one plan at ``factor`` times the search's sampling density.

    Args:
        problem: The built problem.
        genes: One individual's genes.
        factor: Density multiplier (default: the scenario's ``verify_factor``);
            must be at least 10.
    """
    sc = problem.scenario.trajectory
    factor = sc.verify_factor if factor is None else int(factor)
    if factor < 10:
        raise ValueError(f"verification needs a density factor >= 10, got {factor}")
    k = sc.samples_per_segment * factor
    g = problem.chromosome.check(genes)[:1]
    s, _, reachable = sample_genes(problem, g, k)
    n_obs = problem.collision.n_obstacles
    limits = problem.robot.torque_limits
    if not reachable[0]:
        nan = tuple([float("nan")] * n_obs)
        why = ""
        if problem.spatial:  # the goal map's own words: a gene out of limits, no convergence
            posture = problem.chromosome.decode(g).posture[0]
            why = problem.goal_ik.reason(posture)  # type: ignore[union-attr]
        return Verification(
            unreachable_reason=why,
            samples_per_segment=k,
            n_samples=s.t.shape[1],
            reachable=False,
            collision_free=False,
            samples_collision_free=False,
            clearance_lower_bound=float("-inf"),
            certificate_queries=0,
            within_torque_limits=False,
            within_joint_limits=False,
            min_clearance=nan,
            max_abs_torque=tuple([float("nan")] * problem.robot.nq),
            torque_limits=tuple(float(v) for v in limits),
            first_contact=None,
            worst_torque=None,
            velocity_checked=bool(problem.scenario.constraints.velocity_limits),
            within_velocity_limits=False,
            rate_checked=problem.torque_rate_limits is not None,
            within_torque_rate=problem.torque_rate_limits is None,
        )
    return verify_trajectory(problem, problem.trajectory(g), k, samples=s)


def verify_trajectory(
    problem: Problem,
    trajectory: Trajectory,
    samples_per_segment: int,
    samples: TrajectorySamples | None = None,
) -> Verification:
    """The dense check of any one trajectory of the problem's arm: a plan's, or a retimed one.

    Args:
        problem: The built problem (geometry, limits).
        trajectory: One trajectory (batch of 1), of any segment count and
            degree up to 5, ending wherever it ends (the goal is not
            re-checked here: a plan's end is its goal configuration).
        samples_per_segment: Samples per segment, both ends included once;
            the continuous-time certificate runs between them.
        samples: The trajectory's samples at that density, if already taken.
    """
    if trajectory.batch != 1:
        raise ValueError(f"verify_trajectory takes one trajectory, not {trajectory.batch}")
    k = int(samples_per_segment)
    if k < 1:
        raise ValueError(f"samples_per_segment must be at least 1, got {samples_per_segment!r}")
    s = trajectory.sample(k) if samples is None else samples
    n_obs = problem.collision.n_obstacles
    limits = problem.robot.torque_limits
    t, q = s.t[0], s.q[0]
    tau = problem.dynamics.torques(s.q, s.qd, s.qdd)[0]
    dist = problem.collision.distances(q)  # (N, links, obstacles)
    collides = (dist <= 0).any(axis=(1, 2))
    cert = certify(trajectory, problem.collision, k, dist)
    first_contact = None
    if cert.contact_time is not None:
        tc = cert.contact_time
        dc = problem.collision.distances(trajectory.at(np.array([tc])).q[0, 0])
        link, obst = np.unravel_index(int(np.argmin(dc)), dc.shape)
        first_contact = Contact(
            tc,
            int(link) + 1,
            int(obst) + 1,
            float(dc[link, obst]),
            problem.collision.target_names[obst],
        )
    excess = np.abs(tau) - limits
    worst = None
    if (excess > 0).any():
        j, i = np.unravel_index(int(np.argmax(excess)), excess.shape)
        worst = TorqueExcess(int(i) + 1, float(t[j]), float(tau[j, i]), float(limits[i]))
    robot = problem.robot
    within_q = bool(((q >= robot.lower_limits) & (q <= robot.upper_limits)).all())
    checked = bool(problem.scenario.constraints.velocity_limits)
    worst_v = None
    if checked:
        over = np.abs(s.qd[0]) - robot.velocity_limits
        if (over > 0).any():
            j, i = np.unravel_index(int(np.argmax(over)), over.shape)
            worst_v = VelocityExcess(
                int(i) + 1, float(t[j]), float(s.qd[0, j, i]), float(robot.velocity_limits[i])
            )
    rate_limits = problem.torque_rate_limits
    worst_r = None if rate_limits is None else _worst_rate(problem, trajectory, k, rate_limits)
    return Verification(
        samples_per_segment=k,
        n_samples=int(t.shape[0]),
        reachable=True,
        collision_free=cert.collision_free,
        samples_collision_free=not bool(collides.any()),
        clearance_lower_bound=cert.clearance_lower_bound,
        certificate_queries=cert.distance_queries,
        within_torque_limits=worst is None,
        within_joint_limits=within_q,
        min_clearance=tuple(float(v) for v in dist[..., :n_obs].min(axis=(0, 1))) if n_obs else (),
        min_self_clearance=(
            float(dist[..., n_obs:].min()) if problem.collision.self_collision else None
        ),
        max_abs_torque=tuple(float(v) for v in np.abs(tau).max(axis=0)),
        torque_limits=tuple(float(v) for v in limits),
        first_contact=first_contact,
        worst_torque=worst,
        velocity_checked=checked,
        within_velocity_limits=worst_v is None,
        worst_velocity=worst_v,
        rate_checked=rate_limits is not None,
        within_torque_rate=worst_r is None,
        worst_rate=worst_r,
    )


def _worst_rate(
    problem: Problem, trajectory: Trajectory, k: int, limits: np.ndarray
) -> RateExcess | None:
    """The worst miss of the torque-rate bound at ``k`` samples a segment (at least 10), or None.

    A torque step (at a knot or an end: :func:`planner.task.smoothness.rate_excess`)
    comes before a rate above the bound.
    """
    smooth = torque_smoothness(problem, trajectory, k)
    over, steps = rate_excess(smooth, limits, problem.robot.torque_limits)
    if steps.any():
        i = int(np.argmax(steps))
        return RateExcess(
            i + 1, float(smooth.max_step_time[i]), math.inf, float(limits[i]), float(steps[i])
        )
    if over.any():
        i = int(np.argmax(over / limits))
        return RateExcess(
            i + 1, float(smooth.max_rate_time[i]), float(smooth.max_abs_rate[i]), float(limits[i])
        )
    return None


def violations(v: Verification) -> list[str]:
    """What a failed verification breaks, one phrase each (empty when it passed)."""
    out = []
    if not v.reachable:
        why = f": {v.unreachable_reason}" if v.unreachable_reason else ""
        out.append(
            f"the goal is out of reach for the plan's posture genes (no configuration){why}"
        )
        return out
    if v.first_contact is not None:
        c = v.first_contact
        out.append(
            f"link {c.link} touches {c.what} at t = {c.time:.3f} s (distance {c.distance:.4f} m)"
        )
    elif not v.collision_free:
        out.append("a contact cannot be ruled out (grazing at the certificate's resolution)")
    if v.worst_torque is not None:
        w = v.worst_torque
        out.append(
            f"joint {w.joint} exceeds its torque limit by {w.excess:.3f} N·m "
            f"({w.torque:.3f} N·m, limit {w.limit:g}) at t = {w.time:.3f} s"
        )
    if not v.within_joint_limits:
        out.append("a joint leaves its position limits")
    if v.worst_velocity is not None:
        w2 = v.worst_velocity
        out.append(
            f"joint {w2.joint} exceeds its velocity limit by {w2.excess:.3f} rad/s "
            f"({w2.velocity:.3f} rad/s, limit {w2.limit:g}) at t = {w2.time:.3f} s"
        )
    if v.worst_rate is not None:
        w3 = v.worst_rate
        if w3.step > 0:
            out.append(
                f"joint {w3.joint}'s torque steps by {w3.step:.3f} N·m at t = {w3.time:.3f} s "
                f"(an unbounded rate; max_torque_rate {w3.limit:g} N·m/s)"
            )
        else:
            out.append(
                f"joint {w3.joint} exceeds max_torque_rate by {w3.excess:.3f} N·m/s "
                f"({w3.rate:.3f} N·m/s, bound {w3.limit:g}) at t = {w3.time:.3f} s"
            )
    return out
