"""Scenarios: everything that defines one planning problem, read from TOML.

A scenario is a tree of frozen dataclasses, validated when constructed.  The
paper's scenario (section 5) ships with the package and is the default; print
it with ``planner scenario`` and edit a copy.

Example:
    >>> import planner
    >>> sc = planner.load_scenario()          # the paper's scenario
    >>> sc.ga.population
    50
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from difflib import get_close_matches
from importlib import resources
from pathlib import Path
from typing import Any

from planner.exceptions import ScenarioError
from planner.files import load_toml

__all__ = [
    "ConstraintsSpec",
    "GASpec",
    "GeneBounds",
    "GoalSpec",
    "Obstacle",
    "RobotSpec",
    "SamplingSpec",
    "Scenario",
    "StartSpec",
    "Weights",
    "builtin_scenario_names",
    "default_scenario_text",
    "load_scenario",
    "scenario_from_dict",
    "scenario_toml",
]

BUILTIN_PREFIX = "builtin:"
#: Prefix of the arms of the installed example-robot-data package.
ROBOT_LIBRARY_PREFIX = "example-robot-data:"

#: Limits that keep a run within memory: via points per trajectory, and
#: verification samples per segment (samples_per_segment * verify_factor).
MAX_VIA_POINTS = 20
MAX_DENSE_SAMPLES = 100_000
#: GA sizes beyond which a run cannot fit in memory or time on one machine.
MAX_POPULATION = 100_000
MAX_GENERATIONS = 1_000_000


def _finite(key: str, value: float) -> None:
    if not math.isfinite(value):
        raise ScenarioError(key, "must be a finite number", value)


def _positive(key: str, value: float) -> None:
    _finite(key, value)
    if value <= 0:
        raise ScenarioError(key, "must be > 0", value)


def _probability(key: str, value: float) -> None:
    _finite(key, value)
    if not 0.0 <= value <= 1.0:
        raise ScenarioError(key, "must lie in [0, 1]", value)


def _interval(key: str, value: tuple[float, float], positive: bool = False) -> None:
    for v in value:
        _finite(key, v)
    lo, hi = value
    if not lo < hi:
        raise ScenarioError(key, "needs lower < upper", value)
    if positive and lo <= 0:
        raise ScenarioError(key, "lower bound must be > 0", value)


@dataclass(frozen=True)
class RobotSpec:
    """The robot and how its links are modelled for collisions.

    Attributes:
        urdf: ``"builtin:NAME"`` for a packaged model,
            ``"example-robot-data:NAME"`` for an arm of the installed
            example-robot-data package (:func:`planner.model.catalog.example_robot_names`:
            ``ur5``, ``panda``, ``so100``, ...), else a filesystem path.
        end_effector: Name of the end-effector frame E; None: ``tool``, or
            the example-robot-data arm's (``tool0``, ``panda_hand_tcp``, ...).
        link_radius: Capsule radius of every link without collision geometry
            [m] (planar arms).
        elbow: Inverse-kinematics branch of planar arms, ``"up"`` (theta2 >= 0)
            or ``"down"``.
        package_dirs: Folders that ``package://`` mesh URIs are resolved in
            (relative ones against the scenario's folder); the URDF's folder
            and its parents are always searched.
        locked_joints: Joints frozen at a value [rad] (or [m] for a
            prismatic joint), TOML ``{name = value, ...}``: the Panda's
            fingers.  ``pinocchio.buildReducedModel`` removes them.
        srdf: SRDF file whose ``<disable_collisions>`` pairs are not checked
            for self-collision (found automatically for example-robot-data).
        ik_joints: Spatial arms: the joints the goal's inverse kinematics
            solves (3 for a position goal, 6 for a pose); the others take the
            posture genes.  Empty: chosen automatically
            (:func:`planner.model.spatial_ik.choose_solved_joints`).
    """

    urdf: str = "builtin:planar3r.urdf"
    end_effector: str | None = None
    link_radius: float = 0.05
    elbow: str = "up"
    package_dirs: tuple[str, ...] = ()
    locked_joints: tuple[tuple[str, float], ...] = ()
    srdf: str | None = None
    ik_joints: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not self.urdf:
            raise ScenarioError("robot.urdf", "must not be empty", self.urdf)
        if self.urdf.startswith(ROBOT_LIBRARY_PREFIX):
            from planner.model.catalog import example_robot

            example_robot(self.urdf[len(ROBOT_LIBRARY_PREFIX) :])  # an unknown name fails here
        names = [name for name, _ in self.locked_joints]
        for name, value in self.locked_joints:
            _finite(f"robot.locked_joints.{name}", value)
        if len(set(names)) != len(names):
            raise ScenarioError("robot.locked_joints", "names a joint twice", names)
        if len(set(self.ik_joints)) != len(self.ik_joints):
            raise ScenarioError("robot.ik_joints", "names a joint twice", self.ik_joints)
        if self.end_effector is not None and not self.end_effector:
            raise ScenarioError("robot.end_effector", "must not be empty")
        _finite("robot.link_radius", self.link_radius)
        if self.link_radius < 0:
            raise ScenarioError("robot.link_radius", "must be >= 0", self.link_radius)
        if self.elbow not in ("up", "down"):
            raise ScenarioError("robot.elbow", "must be 'up' or 'down'", self.elbow)


@dataclass(frozen=True)
class StartSpec:
    """Start of the motion: a configuration, or an end-effector pose.

    Exactly one of the two forms: ``configuration`` (any arm), or
    ``position`` with ``orientation`` for a 3-joint arm (the paper's form,
    solved by inverse kinematics on the elbow branch ``robot.elbow``), or
    ``position`` alone for a 2-joint arm.

    Attributes:
        position: E at t = 0, paper plane (x, y) [m].
        orientation: theta_g, absolute angle of the end-effector frame at t = 0 [rad].
        configuration: Joint angles at t = 0, one per joint [rad].
    """

    position: tuple[float, float] | None = None
    orientation: float | None = None
    configuration: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.configuration is not None:
            if self.position is not None or self.orientation is not None:
                raise ScenarioError(
                    "start",
                    "give either 'configuration' or 'position' (with 'orientation'), not both",
                )
            if len(self.configuration) == 0:
                raise ScenarioError("start.configuration", "must not be empty")
            for v in self.configuration:
                _finite("start.configuration", v)
            return
        if self.position is None:
            raise ScenarioError(
                "start",
                "needs 'configuration' (joint angles [rad]) or 'position' [m] "
                "(with 'orientation' [rad] for a 3-joint arm)",
            )
        for v in self.position:
            _finite("start.position", v)
        if self.orientation is not None:
            _finite("start.orientation", self.orientation)


#: The paper's start: E at (0.686, 2.268) m, the last link at 40 degrees.
PAPER_START = StartSpec(position=(0.686, 2.268), orientation=math.radians(40.0))


@dataclass(frozen=True)
class GoalSpec:
    """Goal of the end effector: a position, and optionally its orientation.

    Planar arms take a position in the paper plane (x, y) and an optional
    angle; spatial arms a position (x, y, z) in the world frame and an
    optional orientation, a quaternion ``orientation = [x, y, z, w]`` or
    ``rpy = [roll, pitch, yaw]`` [rad] (the frame's rotation is
    Rz(yaw) Ry(pitch) Rx(roll), as URDF's).

    Attributes:
        position: E at the final time [m]: ``(x, y)`` in the paper plane, or
            ``(x, y, z)`` in the world frame (a spatial task).
        orientation: Planar: absolute angle of the end-effector frame at the
            final time [rad]; None (the default) leaves it to the search (the
            paper's theta_g gene), and needs an arm of 3 joints or more.
            Spatial: a quaternion ``(x, y, z, w)`` of the end-effector frame
            (normalized when the problem is built), or None.
        rpy: Spatial only: the orientation as roll, pitch, yaw [rad].
    """

    position: tuple[float, ...] = (-2.0, -0.5)
    orientation: float | tuple[float, ...] | None = None
    rpy: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if len(self.position) not in (2, 3):
            raise ScenarioError(
                "goal.position",
                "must be (x, y) in the paper plane or (x, y, z) in space [m]",
                self.position,
            )
        for v in self.position:
            _finite("goal.position", v)
        o = self.orientation
        if len(self.position) == 2:
            if isinstance(o, tuple):
                raise ScenarioError(
                    "goal.orientation",
                    "a planar goal's orientation is one angle [rad]; a quaternion needs "
                    "a spatial goal (x, y, z)",
                    o,
                )
            if self.rpy is not None:
                raise ScenarioError("goal.rpy", "needs a spatial goal (x, y, z)", self.rpy)
            if o is not None:
                _finite("goal.orientation", o)
            return
        if o is not None and not isinstance(o, tuple):
            raise ScenarioError(
                "goal.orientation",
                "a spatial goal's orientation is a quaternion [x, y, z, w] (or give rpy)",
                o,
            )
        if o is not None and self.rpy is not None:
            raise ScenarioError("goal", "give either 'orientation' or 'rpy', not both")
        if o is not None:
            _quaternion("goal.orientation", o)
        if self.rpy is not None:
            _vector("goal.rpy", self.rpy, 3)

    @property
    def spatial(self) -> bool:
        """The goal is a point (x, y, z) in space."""
        return len(self.position) == 3

    @property
    def oriented(self) -> bool:
        """The goal fixes the end effector's orientation."""
        return self.orientation is not None or self.rpy is not None


def _vector(key: str, value: tuple[float, ...], size: int) -> None:
    if len(value) != size:
        raise ScenarioError(key, f"must be a list of {size} numbers", value)
    for v in value:
        _finite(key, v)


def _quaternion(key: str, value: tuple[float, ...]) -> None:
    _vector(key, value, 4)
    if not math.hypot(*value) > 1e-9:
        raise ScenarioError(key, "must be a non-zero quaternion [x, y, z, w]", value)


@dataclass(frozen=True)
class ConstraintsSpec:
    """Constraints beyond the paper's (which prices torques and checks joint positions).

    Attributes:
        velocity_limits: Every sample's joint speed must stay within the
            URDF's velocity limits [rad/s] (a sample above zeroes the fitness,
            like a collision).  Unset: on for spatial tasks, off for planar
            ones (the paper's scenario).
        max_torque_rate: A bound on every joint's torque rate |dτ_i/dt|
            [N·m/s]: one number for every joint, or one per joint.  Unset
            (the default): no bound.  With a bound, the search's time-scaling
            repair slows a plan until its sampled torque rates keep it (a
            sample above zeroes the fitness, like a collision), the retiming
            (``trajectory.retime = "toppra"``) smooths TOPP-RA's time law
            until they do, with no torque step at a knot or at either end,
            and the verification checks it (docs/retiming.md).
    """

    velocity_limits: bool | None = None
    max_torque_rate: float | tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        rate = self.max_torque_rate
        if rate is None:
            return
        values = rate if isinstance(rate, tuple) else (rate,)
        if not values:
            raise ScenarioError(
                "constraints.max_torque_rate", "must be a number or a non-empty list", rate
            )
        for v in values:
            if not (math.isfinite(v) and v > 0):
                raise ScenarioError(
                    "constraints.max_torque_rate", "must be positive and finite [N·m/s]", rate
                )


#: Obstacle shapes: the paper's circle (planar tasks), then the solids of space.
OBSTACLE_SHAPES = ("circle", "sphere", "box", "cylinder", "capsule", "halfspace")


def _one_of(key: str, value: object, choices: tuple[str, ...], name_value: bool = False) -> None:
    """Raise a :class:`ScenarioError` for ``key`` unless ``value`` is one of ``choices``.

    The message lists the choices and names the closest one; with
    ``name_value`` it starts with the bad value itself.
    """
    if value in choices:
        return
    close = get_close_matches(str(value), choices, n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else ""
    head = f"{value!r} is not valid: " if name_value else ""
    raise ScenarioError(
        key, f"{head}must be one of {', '.join(repr(n) for n in choices)}{hint}", value
    )


#: The dimensions [m] each shape needs (besides its placement).
_DIMENSIONS = {
    "circle": ("center", "radius"),
    "sphere": ("radius",),
    "box": ("size",),
    "cylinder": ("radius", "length"),
    "capsule": ("radius", "length"),
    "halfspace": (),
}
_OPTIONAL = ("center", "radius", "size", "length", "position", "rpy", "quaternion")


@dataclass(frozen=True)
class Obstacle:
    """An obstacle: a circle of the paper's plane, or a solid in space.

    A circle (the default shape, planar tasks) is a cylinder across the
    plane.  The solids (spatial tasks) sit at ``position`` in the world frame,
    turned by ``rpy`` (Rz(yaw) Ry(pitch) Rx(roll)) or ``quaternion``:

    * ``sphere``: ``radius``;
    * ``box``: ``size`` = full extents along its x, y, z [m];
    * ``cylinder``, ``capsule``: ``radius`` and ``length`` along its z axis
      (a capsule's length is that of its axis segment, without the caps);
    * ``halfspace``: everything below the plane through ``position`` normal
      to its z axis (a floor or a table top: with no rotation, z <= position z).

    Attributes:
        center: Circle: centre (x, y) [m].
        radius: Circle, sphere, cylinder, capsule: radius [m].
        shape: ``circle``, ``sphere``, ``box``, ``cylinder``, ``capsule`` or
            ``halfspace``.
        position: Solids: position (x, y, z) of the centre (a point of a
            halfspace's surface) [m].
        size: Box: full extents [m].
        length: Cylinder, capsule: length along z [m].
        rpy: Solids: orientation, roll pitch yaw [rad].
        quaternion: Solids: orientation, ``(x, y, z, w)``.
    """

    center: tuple[float, ...] | None = None
    radius: float | None = None
    shape: str = "circle"
    position: tuple[float, ...] | None = None
    size: tuple[float, ...] | None = None
    length: float | None = None
    rpy: tuple[float, ...] | None = None
    quaternion: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        _one_of("obstacles.shape", self.shape, OBSTACLE_SHAPES)
        needs = _DIMENSIONS[self.shape]
        allowed = set(needs) if self.planar else {*needs, "position", "rpy", "quaternion"}
        for name in _OPTIONAL:
            value = getattr(self, name)
            if value is not None and name not in allowed:
                raise ScenarioError(
                    f"obstacles.{name}", f"does not apply to a {self.shape}", value
                )
        for name in needs:
            if getattr(self, name) is None:
                raise ScenarioError(f"obstacles.{name}", f"is required for a {self.shape}")
        if self.center is not None:
            _vector("obstacles.center", self.center, 2)
        if self.radius is not None:
            _positive("obstacles.radius", self.radius)
        if self.length is not None:
            _positive("obstacles.length", self.length)
        if self.size is not None:
            _vector("obstacles.size", self.size, 3)
            for v in self.size:
                _positive("obstacles.size", v)
        if self.planar:
            return
        if self.position is None:
            raise ScenarioError("obstacles.position", f"is required for a {self.shape} [m]")
        _vector("obstacles.position", self.position, 3)
        if self.rpy is not None and self.quaternion is not None:
            raise ScenarioError("obstacles.rpy", "give either 'rpy' or 'quaternion', not both")
        if self.rpy is not None:
            _vector("obstacles.rpy", self.rpy, 3)
        if self.quaternion is not None:
            _quaternion("obstacles.quaternion", self.quaternion)

    @property
    def planar(self) -> bool:
        """A circle of the paper's plane (not a solid in space)."""
        return self.shape == "circle"


#: Values of ``trajectory.retime``: none (the paper's family as searched), or
#: TOPP-RA's time-optimal retiming of the plan (:mod:`planner.task.retiming`).
RETIME_METHODS = ("none", "toppra")

#: ``trajectory.refine_paths`` other than 0: the fewest candidate paths (one
#: CMA-ES population, :data:`planner.task.refinement.DEFAULT_POPULATION`) and the most.
REFINE_PATHS_RANGE = (16, 100_000)


@dataclass(frozen=True)
class SamplingSpec:
    """Trajectory structure and how densely it is checked.

    Attributes:
        via_points: Number m_p of via points (>= 1).
        samples_per_segment: Time samples per segment in the search.
        verify_factor: Density multiplier of the final check (>= 10).
        retime: ``"none"`` (the default: the plan is the search's polynomials,
            as the paper's) or ``"toppra"``: the verified plan's path is
            retimed time-optimally under the torque (and velocity) limits,
            verified again, and becomes the plan when it passes and its
            F_penalty is not worse (:func:`planner.plan`, docs/retiming.md).
        refine_paths: With ``retime = "toppra"``: candidate paths the path
            refinement estimates (:func:`planner.task.refinement.refine_path`:
            the plan's path moved where its retimed F_penalty is lower): 0
            (the default) for none, else 16 to 100,000.  The moved path's
            retiming becomes the plan when it passes the dense verification
            and scores lower than the unmoved path's (docs/retiming.md).
    """

    via_points: int = 1
    samples_per_segment: int = 50
    verify_factor: int = 10
    retime: str = "none"
    refine_paths: int = 0

    def __post_init__(self) -> None:
        _one_of("trajectory.retime", self.retime, RETIME_METHODS, name_value=True)
        lo, hi = REFINE_PATHS_RANGE
        if self.refine_paths != 0 and not lo <= self.refine_paths <= hi:
            raise ScenarioError(
                "trajectory.refine_paths",
                f"must be 0 (none) or {lo} to {hi} candidate paths",
                self.refine_paths,
            )
        if self.refine_paths and self.retime != "toppra":
            raise ScenarioError(
                "trajectory.refine_paths",
                'refines the retimed path: it needs retime = "toppra"',
                self.refine_paths,
            )
        if not 1 <= self.via_points <= MAX_VIA_POINTS:
            raise ScenarioError(
                "trajectory.via_points", f"must lie in [1, {MAX_VIA_POINTS}]", self.via_points
            )
        if self.samples_per_segment * self.verify_factor > MAX_DENSE_SAMPLES:
            raise ScenarioError(
                "trajectory.samples_per_segment",
                f"times verify_factor must be <= {MAX_DENSE_SAMPLES} samples per segment",
                self.samples_per_segment,
            )
        if self.samples_per_segment < 2:
            raise ScenarioError(
                "trajectory.samples_per_segment", "must be >= 2", self.samples_per_segment
            )
        if self.verify_factor < 10:
            raise ScenarioError("trajectory.verify_factor", "must be >= 10", self.verify_factor)


@dataclass(frozen=True)
class GeneBounds:
    """Ranges of the genes: initial population and mutation draw from them.

    Attributes:
        via_angle: Joint angle at a via point [rad].
        via_velocity: Joint velocity at a via point [rad/s].
        segment_time: Duration of each segment [s].
        final_orientation: theta_g, the end effector's orientation at the goal [rad].
        goal_angle: The posture genes ``theta{i}_goal`` of arms with more
            than 3 joints: joint i's angle at the goal, for the first n - 3
            joints [rad]. Widen it up to the URDF limits (for example
            +-2 pi) when the route may turn a joint past +-pi: with +-pi the
            search cannot end there (docs/feasibility.md).
    """

    via_angle: tuple[float, float] = (-math.pi, math.pi)
    via_velocity: tuple[float, float] = (-3.0, 3.0)
    segment_time: tuple[float, float] = (0.5, 4.0)
    final_orientation: tuple[float, float] = (-math.pi, math.pi)
    goal_angle: tuple[float, float] = (-math.pi, math.pi)

    def __post_init__(self) -> None:
        _interval("bounds.via_angle", self.via_angle)
        _interval("bounds.via_velocity", self.via_velocity)
        _interval("bounds.segment_time", self.segment_time, positive=True)
        _interval("bounds.final_orientation", self.final_orientation)
        _interval("bounds.goal_angle", self.goal_angle)


@dataclass(frozen=True)
class Weights:
    """Weights of F_penalty (eq. 37).

    Attributes:
        torque: w1, per N·m of torque excess summed over samples and joints.
        joint_distance: w2, per rad of joint travel.
        path_length: w3, per m of end-effector path.
        time: w4, per s of travel time.
    """

    torque: float = 2.0
    joint_distance: float = 1.0
    path_length: float = 3.0
    time: float = 4.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            _finite(f"weights.{f.name}", v)
            if v < 0:
                raise ScenarioError(f"weights.{f.name}", "must be >= 0", v)
        if self.joint_distance + self.path_length + self.time <= 0:
            raise ScenarioError(
                "weights", "at least one of joint_distance, path_length, time must be > 0"
            )


#: Names accepted by ``ga.optimizer`` (see :mod:`planner.search`).
OPTIMIZER_NAMES = ("default", "paper", "cmaes", "de")


@dataclass(frozen=True)
class GASpec:
    """Search settings.

    The budget of every optimizer is ``population x generations`` chromosome
    evaluations (the paper's 50 x 200 = 10,000).

    Attributes:
        population: Individuals per generation (>= 2).
        generations: Populations evaluated, the random first one included (>= 1).
        crossover_probability: Pc (the "paper" optimizer only).
        mutation_probability: Pm (the "paper" optimizer only).
        elitism: Best individuals copied unchanged into the next generation
            (the "paper" optimizer only).
        seed: Seed of the ``numpy.random.Generator``.
        optimizer: ``"default"`` (feasibility-first differential evolution with
            time-scaling repair), ``"paper"`` (the paper's GA as printed),
            ``"cmaes"`` (the ``cma`` package) or ``"de"`` (SciPy's
            ``differential_evolution``); see :mod:`planner.search`.
    """

    population: int = 50
    generations: int = 200
    crossover_probability: float = 0.85
    mutation_probability: float = 0.07
    elitism: int = 1
    seed: int = 0
    optimizer: str = "default"

    def __post_init__(self) -> None:
        _one_of("ga.optimizer", self.optimizer, OPTIMIZER_NAMES)
        if not 2 <= self.population <= MAX_POPULATION:
            raise ScenarioError(
                "ga.population", f"must lie in [2, {MAX_POPULATION}]", self.population
            )
        if not 1 <= self.generations <= MAX_GENERATIONS:
            raise ScenarioError(
                "ga.generations", f"must lie in [1, {MAX_GENERATIONS}]", self.generations
            )
        _probability("ga.crossover_probability", self.crossover_probability)
        _probability("ga.mutation_probability", self.mutation_probability)
        if not 0 <= self.elitism < self.population:
            raise ScenarioError(
                "ga.elitism",
                f"must lie in [0, population - 1 = {self.population - 1}]",
                self.elitism,
            )
        if self.seed < 0:
            raise ScenarioError("ga.seed", "must be >= 0", self.seed)


@dataclass(frozen=True)
class Scenario:
    """One planning problem: robot, task, obstacles, search settings.

    Attributes:
        robot: Robot model and collision geometry.
        start: Start configuration, or pose of the end effector.
        goal: Goal position (and optional orientation) of the end effector.
        obstacles: Circles (planar tasks) or solids (spatial tasks).
        trajectory: Trajectory structure and sampling.
        bounds: Gene ranges.
        weights: Penalty weights.
        ga: GA settings.
        constraints: Constraints beyond the paper's.
        base_dir: Folder that relative paths (URDF, SRDF, package_dirs) are
            resolved against.
    """

    robot: RobotSpec = field(default_factory=RobotSpec)
    start: StartSpec = PAPER_START
    goal: GoalSpec = field(default_factory=GoalSpec)
    obstacles: tuple[Obstacle, ...] = ()
    trajectory: SamplingSpec = field(default_factory=SamplingSpec)
    bounds: GeneBounds = field(default_factory=GeneBounds)
    weights: Weights = field(default_factory=Weights)
    ga: GASpec = field(default_factory=GASpec)
    constraints: ConstraintsSpec = field(default_factory=ConstraintsSpec)
    base_dir: str | None = None

    def __post_init__(self) -> None:
        spatial = self.goal.spatial
        if self.constraints.velocity_limits is None:  # on by default for spatial arms
            resolved = dataclasses.replace(self.constraints, velocity_limits=spatial)
            object.__setattr__(self, "constraints", resolved)
        for k, ob in enumerate(self.obstacles):
            if ob.planar == spatial:
                task = "a spatial task (goal (x, y, z))" if spatial else "a planar task"
                want = "solids (" + ", ".join(OBSTACLE_SHAPES[1:]) + ")" if spatial else "circles"
                raise ScenarioError(f"obstacles[{k}].shape", f"{task} takes {want}", ob.shape)
        if spatial and self.start.position is not None:
            raise ScenarioError(
                "start.position",
                "a spatial arm starts from a configuration: give start.configuration "
                "(one angle per joint [rad])",
                self.start.position,
            )

    @property
    def spatial(self) -> bool:
        """The task is in space (a goal (x, y, z) among solids), not in the paper's plane."""
        return self.goal.spatial

    def _path(self, ref: str) -> Path:
        path = Path(ref).expanduser()
        if not path.is_absolute() and self.base_dir is not None:
            path = Path(self.base_dir) / path
        return path

    def urdf_path(self) -> Path:
        """Resolve :attr:`RobotSpec.urdf` to a file path (it may not exist)."""
        ref = self.robot.urdf
        if ref.startswith(BUILTIN_PREFIX):
            name = ref[len(BUILTIN_PREFIX) :]
            return Path(str(resources.files("planner.models").joinpath(name)))
        if ref.startswith(ROBOT_LIBRARY_PREFIX):
            from planner.model.catalog import example_robot

            return example_robot(ref[len(ROBOT_LIBRARY_PREFIX) :]).urdf
        return self._path(ref)

    def srdf_path(self) -> Path | None:
        """The SRDF of self-collision pairs to skip: :attr:`RobotSpec.srdf`, or the library's."""
        if self.robot.srdf is not None:
            return self._path(self.robot.srdf)
        ref = self.robot.urdf
        if ref.startswith(ROBOT_LIBRARY_PREFIX):
            from planner.model.catalog import example_robot

            return example_robot(ref[len(ROBOT_LIBRARY_PREFIX) :]).srdf
        return None

    def _library(self) -> Any:
        """The example-robot-data entry of the robot, or None."""
        ref = self.robot.urdf
        if not ref.startswith(ROBOT_LIBRARY_PREFIX):
            return None
        from planner.model.catalog import example_robot

        return example_robot(ref[len(ROBOT_LIBRARY_PREFIX) :])

    def end_effector(self) -> str:
        """The end-effector frame: :attr:`RobotSpec.end_effector`, the library's, or ``tool``."""
        if self.robot.end_effector is not None:
            return self.robot.end_effector
        lib = self._library()
        return "tool" if lib is None else str(lib.end_effector)

    def locked_joints(self) -> dict[str, float]:
        """Joints to lock [rad]: the library's defaults, then :attr:`RobotSpec.locked_joints`."""
        lib = self._library()
        out = dict(lib.locked_joints) if lib is not None else {}
        out.update(self.robot.locked_joints)
        return out

    def package_dirs(self) -> tuple[Path, ...]:
        """Folders for ``package://`` URIs: :attr:`RobotSpec.package_dirs`, then the library's."""
        dirs = [self._path(d) for d in self.robot.package_dirs]
        ref = self.robot.urdf
        if ref.startswith(ROBOT_LIBRARY_PREFIX):
            from planner.model.catalog import example_robot

            dirs.extend(example_robot(ref[len(ROBOT_LIBRARY_PREFIX) :]).package_dirs)
        return tuple(dirs)

    def replace(self, **sections: Any) -> Scenario:
        """Return a copy with whole sections replaced (validated again)."""
        return dataclasses.replace(self, **sections)

    def with_seed(self, seed: int) -> Scenario:
        """Return a copy whose GA seed is ``seed``."""
        return self.replace(ga=dataclasses.replace(self.ga, seed=seed))

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (the TOML layout), e.g. for result.json."""
        out: dict[str, Any] = {}
        for name in _SECTIONS:
            out[name] = _plain(dataclasses.asdict(getattr(self, name)))
        robot = out["robot"]
        for key in ("package_dirs", "locked_joints", "ik_joints"):
            if not robot[key]:
                del robot[key]
        if "locked_joints" in robot:
            robot["locked_joints"] = dict(self.robot.locked_joints)
        if self.trajectory.retime == "none":
            # the default is left out: result.json and a sweep's variant hashes stay those
            # of the scenario as it was before the key existed
            del out["trajectory"]["retime"]
        if not self.trajectory.refine_paths:  # likewise
            del out["trajectory"]["refine_paths"]
        out["obstacles"] = []
        for o in self.obstacles:
            d = _plain(dataclasses.asdict(o))
            if o.planar:
                del d["shape"]
            out["obstacles"].append(d)
        return out


def _plain(d: dict[str, Any]) -> dict[str, Any]:
    """TOML-able form: tuples as lists, unset (None) keys left out."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items() if v is not None}


# TOML section name -> dataclass (obstacles are an array of tables).
_SECTIONS: dict[str, type] = {
    "robot": RobotSpec,
    "start": StartSpec,
    "goal": GoalSpec,
    "trajectory": SamplingSpec,
    "bounds": GeneBounds,
    "weights": Weights,
    "ga": GASpec,
    "constraints": ConstraintsSpec,
}
_TOP_KEYS = [*_SECTIONS, "obstacles"]


def _convert(key: str, value: Any, annotation: str) -> Any:
    """Check ``value`` against a field annotation and convert it."""
    if annotation == "str":
        if not isinstance(value, str):
            raise ScenarioError(key, f"must be a string, got {type(value).__name__}", value)
        return value
    if annotation == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(key, f"must be an integer, got {type(value).__name__}", value)
        return value
    if annotation == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(key, f"must be a number, got {type(value).__name__}", value)
        return float(value)
    if annotation.endswith(" | None"):
        return _convert(key, value, annotation[: -len(" | None")])
    if annotation == "bool":
        if not isinstance(value, bool):
            raise ScenarioError(key, f"must be true or false, got {type(value).__name__}", value)
        return value
    if annotation == "tuple[float, float]":
        if not isinstance(value, list) or len(value) != 2:
            raise ScenarioError(key, "must be a list of two numbers", value)
        return tuple(_convert(key, v, "float") for v in value)
    if annotation == "tuple[float, ...]":
        if not isinstance(value, list):
            raise ScenarioError(key, "must be a list of numbers", value)
        return tuple(_convert(key, v, "float") for v in value)
    if annotation == "float | tuple[float, ...]":
        if isinstance(value, list):
            return _convert(key, value, "tuple[float, ...]")
        return _convert(key, value, "float")
    if annotation == "tuple[str, ...]":
        if not isinstance(value, list):
            raise ScenarioError(key, "must be a list of strings", value)
        return tuple(_convert(key, v, "str") for v in value)
    if annotation == "tuple[tuple[str, float], ...]":  # a TOML table {name = number, ...}
        if not isinstance(value, Mapping):
            raise ScenarioError(key, "must be a table {name = value, ...}", value)
        return tuple((str(k), _convert(f"{key}.{k}", v, "float")) for k, v in value.items())
    raise AssertionError(f"unhandled annotation {annotation}")  # pragma: no cover


def _build(cls: type, key: str, table: Any) -> Any:
    if not isinstance(table, Mapping):
        raise ScenarioError(key, f"must be a table, got {type(table).__name__}", table)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for name, value in table.items():
        if name not in fields:
            raise ScenarioError(f"{key}.{name}", "unknown key", value, valid=fields)
        kwargs[name] = _convert(f"{key}.{name}", value, str(fields[name].type))
    try:
        return cls(**kwargs)
    except TypeError as exc:  # a required field is missing
        missing = [
            n for n, f in fields.items() if n not in kwargs and f.default is dataclasses.MISSING
        ]
        raise ScenarioError(f"{key}.{missing[0] if missing else '?'}", "is required") from exc


def _obstacle(index: int, table: Any) -> Obstacle:
    """``obstacles[index]``, its errors keyed by its index (``obstacles[2].radius``)."""
    key = f"obstacles[{index}]"
    try:
        return _build(Obstacle, key, table)
    except ScenarioError as exc:
        if not exc.key.startswith("obstacles."):
            raise
        fixed = ScenarioError(key + exc.key[len("obstacles") :], exc.reason, exc.value)
        raise fixed from None


def scenario_from_dict(data: Mapping[str, Any], base_dir: str | None = None) -> Scenario:
    """Build a :class:`Scenario` from plain data (parsed TOML).

    Sections left out take the paper's values.

    Raises:
        ScenarioError: On an unknown key, a wrong type or an invalid value.
    """
    if not isinstance(data, Mapping):
        raise ScenarioError("<root>", "must be a table", data)
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        if name == "obstacles":
            if not isinstance(value, list):
                raise ScenarioError("obstacles", "must be an array of tables", value)
            kwargs["obstacles"] = tuple(_obstacle(i, v) for i, v in enumerate(value))
        elif name in _SECTIONS:
            kwargs[name] = _build(_SECTIONS[name], name, value)
        else:
            raise ScenarioError(name, "unknown key", value, valid=_TOP_KEYS)
    return Scenario(**kwargs, base_dir=base_dir)


def _toml_value(key: str, v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a TOML basic string
    if isinstance(v, (int, float)):
        if not math.isfinite(v):
            raise ScenarioError(key, "is not finite: TOML has no such number", v)
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(key, x) for x in v) + "]"
    if isinstance(v, Mapping):
        items = ", ".join(f"{json.dumps(str(k))} = {_toml_value(key, x)}" for k, x in v.items())
        return "{" + items + "}"
    raise ScenarioError(key, f"cannot be written as TOML ({type(v).__name__})", v)


def scenario_toml(scenario: Scenario) -> str:
    """The scenario as TOML text that :func:`load_scenario` reads back to the same scenario.

    Every key of :meth:`Scenario.to_dict` is written (defaults included;
    unset keys, empty lists, ``trajectory.retime = "none"`` and
    ``trajectory.refine_paths = 0`` are left out); relative paths stay
    relative to :attr:`Scenario.base_dir`.
    """
    data = scenario.to_dict()
    lines: list[str] = []
    for name, table in data.items():
        if name == "obstacles":
            continue
        lines.append(f"[{name}]")
        for k, v in table.items():
            if v is not None:
                lines.append(f"{k} = {_toml_value(f'{name}.{k}', v)}")
        lines.append("")
    for i, ob in enumerate(data["obstacles"]):
        lines.append("[[obstacles]]")
        for k, v in ob.items():
            if v is not None:
                lines.append(f"{k} = {_toml_value(f'obstacles[{i}].{k}', v)}")
        lines.append("")
    return "\n".join(lines)


def builtin_scenario_names() -> tuple[str, ...]:
    """File names of the packaged scenarios (``paper.toml``, ...), for ``builtin:NAME``."""
    files = resources.files("planner.scenarios").iterdir()
    return tuple(sorted(f.name for f in files if f.name.endswith(".toml")))


def default_scenario_text(name: str = "paper.toml") -> str:
    """A packaged scenario (the paper's by default), as TOML text with its comments.

    Raises:
        ScenarioError: No packaged scenario has that name.
    """
    names = builtin_scenario_names()
    if name not in names:
        raise ScenarioError(
            "<file>",
            f"no packaged scenario '{BUILTIN_PREFIX}{name}' "
            f"(packaged: {', '.join(BUILTIN_PREFIX + n for n in names)})",
            name,
        )
    return resources.files("planner.scenarios").joinpath(name).read_text("utf-8")


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Load a scenario from a TOML file, or the packaged paper scenario.

    Args:
        path: TOML file; ``"builtin:NAME"`` for a packaged scenario
            (``builtin:planar5r.toml``); ``None`` for the paper's scenario.

    Returns:
        The validated scenario.

    Raises:
        ScenarioError: The file is missing, is not TOML, or holds a bad key.
    """
    if path is None:
        data, base = tomllib.loads(default_scenario_text()), None
    elif str(path).startswith(BUILTIN_PREFIX):
        data = tomllib.loads(default_scenario_text(str(path)[len(BUILTIN_PREFIX) :]))
        base = None
    else:
        p = Path(path)
        try:
            data = load_toml(p)
        except ValueError as exc:
            raise ScenarioError("<file>", str(exc), str(p)) from exc
        base = str(p.resolve().parent)
    return scenario_from_dict(data, base_dir=base)
