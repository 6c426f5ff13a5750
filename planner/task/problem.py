"""The built planning problem: everything a scenario turns into before a search.

Building is separate from solving, so a built :class:`Problem` can be
inspected and tested: the start configuration from inverse kinematics, the
Pinocchio model, the Coal geometry, the chromosome layout.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from planner.exceptions import ScenarioError, UnreachableError
from planner.model.collision import CollisionModel
from planner.model.dynamics import Dynamics
from planner.model.kinematics import (
    inverse_kinematics,
    inverse_kinematics_batch,
    point_positions_xy,
)
from planner.model.robot import Robot
from planner.task.chromosome import Chromosome
from planner.task.scenario import Scenario
from planner.task.trajectory import Trajectory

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
    _check_task(scenario, robot, collision, q_start)
    return Problem(
        scenario=scenario,
        robot=robot,
        collision=collision,
        dynamics=Dynamics(robot, num_threads),
        chromosome=Chromosome(robot.nq, scenario.trajectory.via_points, scenario.bounds),
        q_start=q_start,
        goal=np.asarray(scenario.goal.position, dtype=float),
    )


def _check_task(
    scenario: Scenario, robot: Robot, collision: CollisionModel, q_start: np.ndarray
) -> None:
    """Reject tasks that no plan can solve, naming the reason."""
    r = scenario.robot.link_radius
    base = point_positions_xy(robot, q_start)[0]
    goal = np.asarray(scenario.goal.position, dtype=float)
    for k, ob in enumerate(scenario.obstacles):
        c = np.asarray(ob.center)
        if np.hypot(*(c - base)) <= ob.radius + r:
            raise ScenarioError(
                f"obstacles[{k}]",
                f"obstacle {k + 1} covers the arm's base at ({base[0]:g}, {base[1]:g})",
                ob,
            )
        if np.hypot(*(c - goal)) <= ob.radius + r:
            raise ScenarioError(
                "goal.position",
                f"the goal lies inside obstacle {k + 1} (grown by the link radius {r} m)",
                tuple(goal),
            )
    if collision.n_obstacles:
        d = collision.distances(q_start)
        if d.min() <= 0:
            link, obst = np.unravel_index(int(np.argmin(d)), d.shape)
            raise ScenarioError(
                "start",
                f"the start configuration collides: link {link + 1} touches obstacle "
                f"{obst + 1} (distance {d[link, obst]:.4g} m)",
                tuple(scenario.start.position),
            )
    if robot.planar and robot.nq == 3:
        lo, hi = scenario.bounds.final_orientation
        phi = np.linspace(lo, hi, 3601)
        reach = inverse_kinematics_batch(robot, goal, phi, scenario.robot.elbow).reachable
        if not reach.any():
            l1, l2, l3 = robot.link_lengths
            wrist = goal - l3 * np.array([np.cos(phi[0]), np.sin(phi[0])])
            raise UnreachableError(
                f"goal (for every theta_g in bounds.final_orientation [{lo:g}, {hi:g}] rad)",
                wrist,
                float(np.hypot(*wrist)),
                (float(abs(l1 - l2)), float(l1 + l2)),
            )


def build_problem(scenario: Scenario, num_threads: int | None = None) -> Problem:
    """Build (or fetch from a small cache) the problem of a scenario.

    Args:
        scenario: The scenario.
        num_threads: OpenMP threads for the batched Pinocchio calls.

    Raises:
        ModelError: The URDF is missing or unsuitable.
        UnreachableError: The start pose is out of reach, or the goal is out of
            reach for every final orientation within the gene bounds.
        ScenarioError: The start configuration breaks the joint limits or
            collides, an obstacle covers the base, or the goal lies inside an
            obstacle.
    """
    return _build(scenario, num_threads)
