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
from planner.model.kinematics import PlanarGoalIK, inverse_kinematics, point_positions_xy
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
        q_start: ``(n,)`` start configuration [rad]: the scenario's, or the
            inverse kinematics of its start pose.
        goal: ``(2,)`` goal position of E in the paper plane [m].
        goal_ik: The map from posture genes to goal configurations.
    """

    scenario: Scenario
    robot: Robot
    collision: CollisionModel
    dynamics: Dynamics
    chromosome: Chromosome
    q_start: np.ndarray
    goal: np.ndarray
    goal_ik: PlanarGoalIK

    @property
    def elbow(self) -> str:
        """Inverse-kinematics branch."""
        return self.scenario.robot.elbow

    def goal_configurations(self, posture: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Goal configurations ``(B, n)`` and reachability ``(B,)`` of posture genes.

        Args:
            posture: ``(B, P)`` posture genes (``(B,)`` theta_g [rad] when P = 1,
                as for the paper's arm).
        """
        sol = self.goal_ik.solve(self.goal, posture)
        return sol.q, sol.reachable

    def trajectory(self, genes: np.ndarray) -> Trajectory:
        """The trajectory of ``(B, size)`` (or ``(size,)``) genes.

        Unreachable goals give NaN angles; check :meth:`goal_configurations`.
        """
        g = self.chromosome.check(genes)
        d = self.chromosome.decode(g)
        q_goal, _ = self.goal_configurations(d.posture)
        return Trajectory.through_vias(self.q_start, d.q_via, d.v_via, q_goal, d.durations)


@lru_cache(maxsize=16)
def _build(scenario: Scenario, num_threads: int | None) -> Problem:
    robot = Robot.from_urdf(scenario.urdf_path(), scenario.robot.end_effector)
    robot.require_planar()  # the task (a goal in the plane, circles) is planar
    if scenario.constraints.velocity_limits:
        robot.require_velocity_limits()
    goal_ik = _goal_ik(scenario, robot)
    q_start = _start_configuration(scenario, robot)
    if np.any(q_start < robot.lower_limits) or np.any(q_start > robot.upper_limits):
        raise ScenarioError(
            "start", f"start configuration {np.round(q_start, 4)} rad is outside the joint limits"
        )
    collision = CollisionModel(robot, scenario.obstacles, scenario.robot.link_radius, num_threads)
    goal = np.asarray(scenario.goal.position, dtype=float)
    chromosome = Chromosome(
        robot.nq,
        scenario.trajectory.via_points,
        scenario.bounds,
        fixed_orientation=scenario.goal.orientation is not None,
    )
    _check_task(scenario, robot, collision, q_start, goal_ik, chromosome)
    return Problem(
        scenario=scenario,
        robot=robot,
        collision=collision,
        dynamics=Dynamics(robot, num_threads),
        chromosome=chromosome,
        q_start=q_start,
        goal=goal,
        goal_ik=goal_ik,
    )


def _goal_ik(scenario: Scenario, robot: Robot) -> PlanarGoalIK:
    if scenario.goal.orientation is not None and robot.nq < 3:
        raise ScenarioError(
            "goal.orientation",
            f"a {robot.nq}-joint arm cannot reach a position at a fixed orientation; leave it out",
            scenario.goal.orientation,
        )
    return PlanarGoalIK(robot, scenario.robot.elbow, scenario.goal.orientation)


def _start_configuration(scenario: Scenario, robot: Robot) -> np.ndarray:
    """The start configuration [rad] from either form of ``[start]``."""
    start = scenario.start
    n = robot.nq
    if start.configuration is not None:
        if len(start.configuration) != n:
            raise ScenarioError(
                "start.configuration",
                f"needs {n} joint angles, one per joint of '{robot.urdf_path.name}' "
                f"({', '.join(robot.joint_names)}), got {len(start.configuration)}",
                start.configuration,
            )
        return np.asarray(start.configuration, dtype=float)
    assert start.position is not None
    position = np.asarray(start.position, dtype=float)
    if n == 3:
        if start.orientation is None:
            raise ScenarioError(
                "start.orientation",
                "a 3-joint arm's start pose needs the end effector's orientation [rad] "
                "(or give start.configuration)",
            )
        return inverse_kinematics(
            robot, position, start.orientation, scenario.robot.elbow, what="start"
        )
    if n == 2:
        if start.orientation is not None:
            raise ScenarioError(
                "start.orientation",
                "a 2-joint arm cannot reach a position at a given orientation; leave it out "
                "(or give start.configuration)",
                start.orientation,
            )
        ik = PlanarGoalIK(robot, scenario.robot.elbow)
        sol = ik.solve(position, np.empty((1, 0)))
        if not sol.reachable[0]:
            wrist, lo, hi = ik.reach(position, np.empty(0))
            raise UnreachableError("start", wrist, float(np.hypot(*wrist)), (lo, hi))
        return np.asarray(sol.q[0])
    raise ScenarioError(
        "start",
        f"a {n}-joint arm's start pose does not fix its configuration: give "
        f"start.configuration ({n} joint angles [rad]) instead of start.position",
    )


#: Posture genes drawn to test that some posture reaches the goal.
_REACH_SAMPLES = 4096


def _check_task(
    scenario: Scenario,
    robot: Robot,
    collision: CollisionModel,
    q_start: np.ndarray,
    goal_ik: PlanarGoalIK,
    chromosome: Chromosome,
) -> None:
    """Reject tasks that no plan can solve, naming the reason.

    The base and goal checks grow the obstacles by the links' capsule radius
    where the links are capsules, else by nothing (URDF geometry: the exact
    checks are Coal's, at the start here and along the plan in the search).
    """
    r = collision.analytic_capsules or 0.0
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
                tuple(scenario.start.position or scenario.start.configuration or ()),
            )
    # some posture within the gene bounds must reach the goal
    names = chromosome.posture_names
    cols = chromosome.posture_columns
    lo, hi = chromosome.lower[cols], chromosome.upper[cols]
    if len(names) == 0:
        posture = np.empty((1, 0))
    elif len(names) == 1:  # a dense grid, as the paper's theta_g
        posture = np.linspace(lo, hi, 3601)
    else:  # a fixed quasi-random draw (deterministic)
        posture = lo + (hi - lo) * np.random.default_rng(0).random((_REACH_SAMPLES, len(names)))
    if not goal_ik.solve(goal, posture).reachable.any():
        wrist, rlo, rhi = goal_ik.reach(goal, posture[0])
        where = f"goal (for every {' '.join(names)} within the gene bounds)" if names else "goal"
        if scenario.goal.orientation is not None:
            where += f" at orientation {scenario.goal.orientation:g} rad"
        raise UnreachableError(where, wrist, float(np.hypot(*wrist)), (rlo, rhi))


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
