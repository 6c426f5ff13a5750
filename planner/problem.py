"""The built planning problem: everything a scenario turns into before a search.

Building is separate from solving, so a built :class:`Problem` can be
inspected and tested: the start configuration from inverse kinematics, the
Pinocchio model, the Coal geometry, the chromosome layout.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .chromosome import Chromosome
from .collision import CollisionModel
from .dynamics import Dynamics
from .exceptions import ScenarioError
from .kinematics import inverse_kinematics, inverse_kinematics_batch
from .robot import Robot
from .scenario import Scenario
from .trajectory import Trajectory

__all__ = ["Problem", "build_problem"]


@dataclass(frozen=True, eq=False)
class Problem:
    """A scenario, built.

    Attributes:
        scenario: The scenario it was built from.
        robot: The robot model.
        collision: Link and obstacle geometry.
        dynamics: Batched RNEA.
        chromosome: Gene layout and bounds.
        q_start: ``(n,)`` start configuration [rad], by IK of the start pose.
        goal: ``(2,)`` goal position of E in the paper plane [m].
    """

    scenario: Scenario
    robot: Robot
    collision: CollisionModel
    dynamics: Dynamics
    chromosome: Chromosome
    q_start: np.ndarray
    goal: np.ndarray

    @property
    def elbow(self) -> str:
        """Inverse-kinematics branch."""
        return self.scenario.robot.elbow

    def goal_configurations(self, theta_g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Goal configurations ``(B, n)`` and reachability ``(B,)`` for theta_g [rad]."""
        sol = inverse_kinematics_batch(self.robot, self.goal, theta_g, self.elbow)
        return sol.q, sol.reachable

    def trajectory(self, genes: np.ndarray) -> Trajectory:
        """The trajectory of ``(B, size)`` (or ``(size,)``) genes.

        Unreachable goals give NaN angles; check :meth:`goal_configurations`.
        """
        g = self.chromosome.check(genes)
        d = self.chromosome.decode(g)
        q_goal, _ = self.goal_configurations(d.theta_g)
        return Trajectory.through_vias(self.q_start, d.q_via, d.v_via, q_goal, d.durations)


@lru_cache(maxsize=16)
def _build(scenario: Scenario, num_threads: int | None) -> Problem:
    robot = Robot.from_urdf(scenario.urdf_path(), scenario.robot.end_effector)
    collision = CollisionModel(robot, scenario.obstacles, scenario.robot.link_radius, num_threads)
    q_start = inverse_kinematics(
        robot,
        np.asarray(scenario.start.position),
        scenario.start.orientation,
        scenario.robot.elbow,
        what="start",
    )
    if np.any(q_start < robot.lower_limits) or np.any(q_start > robot.upper_limits):
        raise ScenarioError(
            "start", f"start configuration {np.round(q_start, 4)} rad is outside the joint limits"
        )
    return Problem(
        scenario=scenario,
        robot=robot,
        collision=collision,
        dynamics=Dynamics(robot, num_threads),
        chromosome=Chromosome(robot.nq, scenario.trajectory.via_points, scenario.bounds),
        q_start=q_start,
        goal=np.asarray(scenario.goal.position, dtype=float),
    )


def build_problem(scenario: Scenario, num_threads: int | None = None) -> Problem:
    """Build (or fetch from a small cache) the problem of a scenario.

    Args:
        scenario: The scenario.
        num_threads: OpenMP threads for the batched Pinocchio calls.

    Raises:
        ModelError: The URDF is missing or unsuitable.
        UnreachableError: The start pose is out of reach.
        ScenarioError: The start configuration breaks the joint limits.
    """
    return _build(scenario, num_threads)
