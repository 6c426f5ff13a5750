"""Dense re-check of a plan, at ``verify_factor`` times the search's density.

The search samples each trajectory at ``samples_per_segment`` points per
segment; a plan that is fine at those samples may still touch an obstacle or
exceed a torque limit between them.  :func:`verify` samples it again, at
least ten times denser, and reports collisions, torque-limit and joint-limit
violations, and the minimum clearance to each obstacle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .objective import sample_genes
from .problem import Problem

__all__ = ["Contact", "TorqueExcess", "Verification", "verify"]


@dataclass(frozen=True)
class Contact:
    """The first sample at which a link touches an obstacle.

    Attributes:
        time: Time from the start [s].
        link: Link index, 1-based.
        obstacle: Obstacle index, 1-based (scenario order).
        distance: Coal distance there [m] (<= 0: penetration).
    """

    time: float
    link: int
    obstacle: int
    distance: float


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
class Verification:
    """Outcome of the dense check.

    Attributes:
        samples_per_segment: Density used.
        n_samples: Number of samples checked.
        reachable: The goal orientation admits a configuration.
        collision_free: No contact at any dense sample.
        within_torque_limits: |tau_i| <= tau_i,max at every dense sample.
        within_joint_limits: Angles within the URDF limits at every sample.
        min_clearance: Smallest distance of any link to each obstacle [m].
        max_abs_torque: Peak |tau| per joint [N·m].
        torque_limits: The limits [N·m].
        first_contact: Earliest contact, if any.
        worst_torque: Largest torque excess, if any.
    """

    samples_per_segment: int
    n_samples: int
    reachable: bool
    collision_free: bool
    within_torque_limits: bool
    within_joint_limits: bool
    min_clearance: tuple[float, ...]
    max_abs_torque: tuple[float, ...]
    torque_limits: tuple[float, ...]
    first_contact: Contact | None
    worst_torque: TorqueExcess | None

    @property
    def passed(self) -> bool:
        """Every check holds."""
        return (
            self.reachable
            and self.collision_free
            and self.within_torque_limits
            and self.within_joint_limits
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
        return Verification(k, s.t.shape[1], False, False, False, False, nan,
                            tuple([float("nan")] * problem.robot.nq),
                            tuple(float(v) for v in limits), None, None)
    t, q = s.t[0], s.q[0]
    tau = problem.dynamics.torques(s.q, s.qd, s.qdd)[0]
    collides = problem.collision.collides(q)
    dist = problem.collision.distances(q)  # (N, links, obstacles)
    first_contact = None
    if collides.any():
        j = int(np.argmax(collides))
        link, obst = np.unravel_index(int(np.argmin(dist[j])), dist[j].shape)
        first_contact = Contact(float(t[j]), int(link) + 1, int(obst) + 1,
                                float(dist[j, link, obst]))
    excess = np.abs(tau) - limits
    worst = None
    if (excess > 0).any():
        j, i = np.unravel_index(int(np.argmax(excess)), excess.shape)
        worst = TorqueExcess(int(i) + 1, float(t[j]), float(tau[j, i]), float(limits[i]))
    robot = problem.robot
    within_q = bool(((q >= robot.lower_limits) & (q <= robot.upper_limits)).all())
    return Verification(
        samples_per_segment=k,
        n_samples=int(t.shape[0]),
        reachable=True,
        collision_free=not bool(collides.any()),
        within_torque_limits=worst is None,
        within_joint_limits=within_q,
        min_clearance=tuple(float(v) for v in dist.min(axis=(0, 1))) if n_obs else (),
        max_abs_torque=tuple(float(v) for v in np.abs(tau).max(axis=0)),
        torque_limits=tuple(float(v) for v in limits),
        first_contact=first_contact,
        worst_torque=worst,
    )
