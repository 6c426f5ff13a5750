"""The built planning problem: everything a scenario turns into before a search.

Building is separate from solving, so a built :class:`Problem` can be
inspected and tested: the start configuration from inverse kinematics, the
Pinocchio model, the Coal geometry, the chromosome layout.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import pinocchio as pin

from planner.exceptions import ModelError, ScenarioError, UnreachableError
from planner.model import fitting
from planner.model.collision import CollisionModel, self_collision_pairs, srdf_disabled_pairs
from planner.model.dynamics import Dynamics
from planner.model.kinematics import PlanarGoalIK, inverse_kinematics, point_positions_xy
from planner.model.robot import Robot, mesh_dirs
from planner.model.spatial_ik import SpatialGoalIK, pose_from_spec
from planner.task.chromosome import Chromosome
from planner.task.scenario import Scenario
from planner.task.trajectory import Trajectory

__all__ = [
    "Problem",
    "build_problem",
    "collision_geometry",
    "load_robot",
    "spatial_collision",
    "task_robot",
    "torque_rate_limits",
]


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
        goal: Goal position of E [m]: ``(2,)`` in the paper plane, or
            ``(3,)`` in the world frame (spatial tasks).
        goal_ik: The map from posture genes to goal configurations: closed
            form for planar arms, damped least squares for spatial ones.
        search_geometry: Spatial tasks: the collision model of the search
            (capsules fitted to the meshes); None: the search checks
            :attr:`collision` itself.
    """

    scenario: Scenario
    robot: Robot
    collision: CollisionModel
    dynamics: Dynamics
    chromosome: Chromosome
    q_start: np.ndarray
    goal: np.ndarray
    goal_ik: PlanarGoalIK | SpatialGoalIK
    search_geometry: CollisionModel | None = None

    @property
    def spatial(self) -> bool:
        """A spatial task (goal in space among solids), not a planar one."""
        return isinstance(self.goal_ik, SpatialGoalIK)

    @property
    def search_collision(self) -> CollisionModel:
        """The geometry the search checks: fitted capsules for meshes, else :attr:`collision`.

        Every mesh vertex lies inside its body's capsule, so a motion clear
        for it is clear for :attr:`collision` (the meshes' convex hulls),
        which the verification checks.
        """
        return self.search_geometry if self.search_geometry is not None else self.collision

    @property
    def elbow(self) -> str:
        """Inverse-kinematics branch."""
        return self.scenario.robot.elbow

    @property
    def torque_rate_limits(self) -> np.ndarray | None:
        """``(n,)`` the bound on each joint's |dτ_i/dt| [N·m/s], or None (no bound).

        From ``constraints.max_torque_rate`` (one number for every joint, or
        one per joint).
        """
        return torque_rate_limits(self.scenario, self.robot.nq)

    def goal_configurations(self, posture: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Goal configurations ``(B, n)`` and reachability ``(B,)`` of posture genes.

        Args:
            posture: ``(B, P)`` posture genes (``(B,)`` theta_g [rad] when P = 1,
                as for the paper's arm).
        """
        if isinstance(self.goal_ik, SpatialGoalIK):
            g = np.asarray(posture, dtype=float)
            spatial = self.goal_ik.solve(g.reshape(g.shape[0], self.goal_ik.n_posture))
            return spatial.q, spatial.reachable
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


def torque_rate_limits(scenario: Scenario, n: int) -> np.ndarray | None:
    """``(n,)`` the scenario's torque-rate bound per joint [N·m/s], or None.

    Raises:
        ScenarioError: A list of bounds whose length is not the arm's joint count.
    """
    rate = scenario.constraints.max_torque_rate
    if rate is None:
        return None
    if isinstance(rate, tuple):
        if len(rate) != n:
            raise ScenarioError(
                "constraints.max_torque_rate",
                f"has {len(rate)} values for an arm of {n} joints (give one, or one per joint)",
                list(rate),
            )
        return np.asarray(rate, dtype=float)
    return np.full(n, float(rate))


def load_robot(scenario: Scenario) -> Robot:
    """The scenario's robot: its URDF, end effector, mesh folders and locked joints.

    Raises:
        ModelError: The URDF is missing or unsuitable, or a locked joint is unknown.
        FrameNotFound: No frame is the end effector.
    """
    return Robot.from_urdf(
        scenario.urdf_path(),
        scenario.end_effector(),
        scenario.package_dirs(),
        scenario.locked_joints(),
    )


def task_robot(scenario: Scenario) -> Robot:
    """:func:`load_robot`, checked for what the task asks of the robot alone.

    Planar for a planar task (a goal in the plane, circles), URDF velocity
    limits for ``constraints.velocity_limits``, and as many torque-rate
    bounds as joints for a list in ``constraints.max_torque_rate``: what
    fails before any geometry is built (a sweep checks each of its robots so).

    Raises:
        ModelError: As :func:`load_robot`, or the robot is not planar or has no
            velocity limits where the task needs them.
        FrameNotFound: No frame is the end effector.
        ScenarioError: The torque-rate bounds do not match the joints.
    """
    robot = load_robot(scenario)
    if not scenario.spatial:
        robot.require_planar()
    if scenario.constraints.velocity_limits:
        robot.require_velocity_limits()
    torque_rate_limits(scenario, robot.nq)  # a bound per joint: as many as joints
    return robot


@lru_cache(maxsize=16)
def _build(scenario: Scenario, num_threads: int | None) -> Problem:
    robot = task_robot(scenario)
    if scenario.spatial:
        return _build_spatial(scenario, robot, num_threads)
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


def collision_geometry(robot: Robot) -> pin.GeometryModel:
    """The URDF's ``<collision>`` geometry, meshes loaded (``pinocchio.buildGeomFromUrdf``).

    A moving body with no ``<collision>`` at all (the SO-100's gripper) takes
    its ``<visual>`` meshes instead: a link without geometry would pass
    through obstacles unseen.

    Raises:
        ModelError: A mesh cannot be found or read (the message names it), or
            the URDF has no collision geometry on any moving link.
    """
    path = str(robot.urdf_path)
    for mesh in _mesh_uris(path):
        if _resolve_mesh(mesh, robot) is None:
            raise ModelError(
                path,
                f"collision mesh '{mesh}' not found (searched robot.package_dirs and the "
                "URDF's folder and its parents)",
            )
    try:
        gm = pin.buildGeomFromUrdf(
            robot.model, path, pin.GeometryType.COLLISION, None, mesh_dirs(robot)
        )
    except Exception as exc:  # Pinocchio raises ValueError/RuntimeError
        raise ModelError(path, f"cannot load its <collision> geometry: {exc}") from exc
    moving = {int(obj.parentJoint) for obj in gm.geometryObjects}
    bare = set(range(1, robot.nq + 1)) - moving
    if bare:  # links without <collision> (the SO-100's gripper): their <visual> meshes
        try:
            visual = pin.buildGeomFromUrdf(
                robot.model, path, pin.GeometryType.VISUAL, None, mesh_dirs(robot)
            )
        except Exception as exc:  # Pinocchio raises ValueError/RuntimeError
            raise ModelError(path, f"cannot load its <visual> geometry: {exc}") from exc
        for obj in visual.geometryObjects:
            if int(obj.parentJoint) in bare:
                gm.addGeometryObject(pin.GeometryObject(obj))
    missing = set(range(1, robot.nq + 1)) - {int(o.parentJoint) for o in gm.geometryObjects}
    if missing:
        names = ", ".join(f"'{robot.joint_names[j - 1]}'" for j in sorted(missing))
        raise ModelError(
            path, f"the links moved by joint(s) {names} have neither <collision> nor <visual>"
        )
    return gm


def _mesh_uris(path: str) -> list[str]:
    """The mesh file names of the URDF's ``<collision>`` elements."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError):
        return []
    return [
        el.get("filename", "")
        for link in root.findall("link")
        for col in link.findall("collision")
        for el in col.iter("mesh")
    ]


def _resolve_mesh(uri: str, robot: Robot) -> Path | None:
    """The file a mesh URI names, or None where it is found nowhere."""
    if uri.startswith("package://"):
        rel = uri[len("package://") :]
        for d in mesh_dirs(robot):
            if (Path(d) / rel).is_file():
                return Path(d) / rel
        return None
    if uri.startswith("file://"):
        uri = uri[len("file://") :]
    p = Path(uri)
    if not p.is_absolute():
        p = robot.urdf_path.parent / p
    return p if p.is_file() else None


def spatial_collision(
    scenario: Scenario, robot: Robot, num_threads: int | None = None, search: bool = True
) -> tuple[CollisionModel, CollisionModel | None]:
    """The collision models of a spatial task: the verification's and the search's.

    Both check the scenario's obstacles and the self-collision pairs (every
    pair of bodies but adjacent ones and those the SRDF disables,
    :func:`planner.model.collision.self_collision_pairs`).  The verification's
    links are the convex hulls of the URDF's collision meshes; the search's
    (with ``search``; else None) one capsule per body containing every vertex
    of them (:mod:`planner.model.fitting`).
    """
    urdf_geometry = collision_geometry(robot)
    srdf = scenario.srdf_path()
    disabled = srdf_disabled_pairs(srdf) if srdf is not None else set()
    links = {f.name for f in robot.model.frames if f.type == pin.FrameType.BODY}
    unknown = sorted({name for pair in disabled for name in pair} - links)
    if unknown and srdf is not None:  # a typo would silently keep the pair checked
        raise ModelError(
            str(srdf),
            f"<disable_collisions> names link '{unknown[0]}', which {robot.urdf_path.name} "
            f"does not have (its links: {', '.join(sorted(links))})",
        )
    pairs = self_collision_pairs(robot, urdf_geometry, disabled)
    radius, obstacles = scenario.robot.link_radius, scenario.obstacles
    hulls = fitting.convex_geometry_model(urdf_geometry)
    exact = CollisionModel(robot, obstacles, radius, num_threads, hulls, pairs)
    if not search:
        return exact, None
    capsules, _ = fitting.capsule_geometry_model(robot.model, urdf_geometry)
    return exact, CollisionModel(robot, obstacles, radius, num_threads, capsules, pairs)


def _joint_indices(robot: Robot, key: str, names: tuple[str, ...]) -> tuple[int, ...]:
    """Indices of named joints (errors name the key and list the joints)."""
    out = []
    for name in names:
        if name not in robot.joint_names:
            raise ScenarioError(
                key,
                f"no joint '{name}' (joints: {', '.join(robot.joint_names)})",
                name,
            )
        out.append(robot.joint_names.index(name))
    return tuple(out)


def _build_spatial(scenario: Scenario, robot: Robot, num_threads: int | None) -> Problem:
    """:func:`build_problem` of a spatial task: capsules for the search, hulls to verify."""
    q_start = _start_configuration(scenario, robot)
    _check_start_limits(robot, q_start)
    exact, search = spatial_collision(scenario, robot, num_threads)
    assert search is not None
    goal = scenario.goal
    quaternion = goal.orientation if isinstance(goal.orientation, tuple) else None
    position, rotation = pose_from_spec(
        np.asarray(goal.position, dtype=float),
        None if quaternion is None else np.asarray(quaternion, dtype=float),
        None if goal.rpy is None else np.asarray(goal.rpy, dtype=float),
    )
    task = 6 if rotation is not None else 3
    if robot.nq < task:
        raise ScenarioError(
            "goal.orientation" if rotation is not None else "goal.position",
            f"a {'pose' if task == 6 else 'position'} goal needs an arm of {task} joints or "
            f"more; '{robot.urdf_path.name}' has {robot.nq} ({', '.join(robot.joint_names)})",
        )
    solved = None
    if scenario.robot.ik_joints:
        solved = _joint_indices(robot, "robot.ik_joints", scenario.robot.ik_joints)
        if len(solved) != task:
            raise ScenarioError(
                "robot.ik_joints",
                f"a {'pose' if task == 6 else 'position'} goal solves {task} joints, "
                f"got {len(solved)}",
                scenario.robot.ik_joints,
            )
    ik = SpatialGoalIK(
        model=robot.model,
        frame_id=robot.ee_frame_id,
        position=position,
        rotation=rotation,
        lower=robot.lower_limits,
        upper=robot.upper_limits,
        q_ref=q_start,
        solved=solved,
    )
    posture = ik.posture_joints
    b = scenario.bounds
    chromosome = Chromosome(
        robot.nq,
        scenario.trajectory.via_points,
        b,
        fixed_orientation=rotation is not None,
        posture_joints=tuple(posture),
        joint_limits=(tuple(robot.lower_limits), tuple(robot.upper_limits)),
    )
    for model, what in ((exact, ""), (search, "the search's capsule of ")):
        _check_start_clear(scenario, model, q_start, what)
    _check_spatial_goal(scenario, ik, chromosome)
    return Problem(
        scenario=scenario,
        robot=robot,
        collision=exact,
        dynamics=Dynamics(robot, num_threads),
        chromosome=chromosome,
        q_start=q_start,
        goal=position,
        goal_ik=ik,
        search_geometry=search,
    )


def _check_start_limits(robot: Robot, q_start: np.ndarray) -> None:
    bad = np.flatnonzero((q_start < robot.lower_limits) | (q_start > robot.upper_limits))
    if bad.size:
        i = int(bad[0])
        raise ScenarioError(
            "start.configuration",
            f"joint '{robot.joint_names[i]}' starts at {q_start[i]:g} rad, outside its limits "
            f"[{robot.lower_limits[i]:g}, {robot.upper_limits[i]:g}]",
            tuple(q_start),
        )


def _check_start_clear(
    scenario: Scenario, collision: CollisionModel, q_start: np.ndarray, what: str = ""
) -> None:
    """Reject a start configuration in contact, naming the link and what it touches."""
    if not collision.pair_link.size:
        return
    d = collision.distances(q_start)
    if d.min() > 0:
        return
    link, target = np.unravel_index(int(np.argmin(d)), d.shape)
    name = collision.robot.joint_names[link]
    hint = ""
    if what:
        hint = (
            " (the meshes are clear: the capsule fitted around them is not; move the start "
            "or the obstacle a little)"
        )
    raise ScenarioError(
        "start",
        f"the start configuration collides: {what}link {link + 1} ('{name}') touches "
        f"{collision.target_names[target]} (distance {d[link, target]:.4g} m){hint}",
        tuple(scenario.start.configuration or ()),
    )


#: Posture genes drawn to test that some posture reaches a spatial goal.
_SPATIAL_REACH_SAMPLES = 256


def _check_spatial_goal(scenario: Scenario, ik: SpatialGoalIK, chromosome: Chromosome) -> None:
    """Reject a spatial goal that no posture within the gene bounds reaches."""
    cols = chromosome.posture_columns
    lo, hi = chromosome.lower[cols], chromosome.upper[cols]
    rng = np.random.default_rng(0)
    posture = lo + (hi - lo) * rng.random((_SPATIAL_REACH_SAMPLES, len(lo)))
    if ik.n_posture == 0:
        posture = np.empty((1, 0))
    sol = ik.solve(posture)
    if sol.reachable.any():
        return
    what = "pose" if ik.rotation is not None else "position"
    raise ScenarioError(
        "goal.position",
        f"no configuration within the joint limits reaches the goal {what} "
        f"(inverse kinematics from {len(posture)} postures within the gene bounds: "
        f"{ik.reason(posture[0])})",
        tuple(scenario.goal.position),
    )


def _goal_ik(scenario: Scenario, robot: Robot) -> PlanarGoalIK:
    if scenario.goal.orientation is not None and robot.nq < 3:
        raise ScenarioError(
            "goal.orientation",
            f"a {robot.nq}-joint arm cannot reach a position at a fixed orientation; leave it out",
            scenario.goal.orientation,
        )
    o = scenario.goal.orientation
    assert not isinstance(o, tuple)  # a planar goal's orientation is one angle
    return PlanarGoalIK(robot, scenario.robot.elbow, o)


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
        assert ob.center is not None and ob.radius is not None  # circles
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
