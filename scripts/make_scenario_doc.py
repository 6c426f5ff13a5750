"""Write docs/scenario.md, the scenario file format, from planner/task/scenario.py.

Sections, keys, TOML types, defaults, units and meanings come from the
scenario dataclasses: their fields, their defaults and their docstrings
(``Attributes:``, a unit in brackets such as ``[m]``).  The bounds live in the
dataclasses' validation code, so they are written down here, in
:data:`BOUNDS` and :data:`SECTION_RULES`, with the values just outside each
bound (and on it): tests/test_docs.py feeds those to the scenario loader and
expects every "reject" value rejected and every "accept" value accepted, and
regenerates the document to check that docs/scenario.md is up to date.

A probe is set in a scenario of its key's kind (:attr:`Bound.context`, one of
:data:`CONTEXTS`): a planar one, a spatial one (a UR5, a goal (x, y, z), a
start configuration), or one holding an obstacle of the right shape; an
:class:`In` sets one probe in another (a circle in a spatial task).

Usage:
    python scripts/make_scenario_doc.py             # (re)write docs/scenario.md
    python scripts/make_scenario_doc.py --check     # exit 1 if it is out of date
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import inspect
import math
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from planner.task import scenario as sc

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "scenario.md"


class Table(dict[str, Any]):
    """A probe that is a whole section table (for bounds that involve several keys)."""


@dataclass(frozen=True)
class In:
    """A probe set in another scenario than its key's (:attr:`Bound.context`).

    Attributes:
        context: A name of :data:`CONTEXTS`.
        value: The key's value, or a whole section :class:`Table`.
    """

    context: str
    value: Any

    def __repr__(self) -> str:
        return f"{self.context}:{self.value!r}"


@dataclass(frozen=True)
class Bound:
    """The bounds of one key, as the document prints them, with probes for the tests.

    Attributes:
        text: The bounds as printed ("" for none beyond the type).
        reject: Values (or whole section :class:`Table` s, or :class:`In` s) the
            loader must reject.
        accept: Values (or tables) on the bounds, which it must accept.
        build: Checks made only when the problem is built (against the robot).
        build_reject: Values the loader accepts but building the problem rejects.
        context: The scenario (a name of :data:`CONTEXTS`) the probes are set in.
        items: The lengths a list of numbers may have (printed in the type;
            lists of the lengths next to them are probed as rejected).
        unit: The unit printed, where it is not the first ``[unit]`` of the
            key's description.
    """

    text: str = ""
    reject: tuple[Any, ...] = ()
    accept: tuple[Any, ...] = ()
    build: str = ""
    build_reject: tuple[Any, ...] = ()
    context: str = "planar"
    items: tuple[int, ...] = ()
    unit: str = ""


@dataclass(frozen=True)
class Rule:
    """A constraint between the keys of one section (or on the section as a whole).

    Its probes are :class:`Table` s (or :class:`In` s of tables) of the section,
    set in the "planar" context unless an :class:`In` says otherwise.
    """

    text: str
    reject: tuple[Table | In, ...] = ()
    accept: tuple[Table | In, ...] = ()


def _obstacle_half_depth() -> float:
    from planner.model.collision import OBSTACLE_HALF_DEPTH

    return float(OBSTACLE_HALF_DEPTH)


def _example_robots() -> dict[str, Any]:
    from planner.model.catalog import EXAMPLE_ROBOTS

    return EXAMPLE_ROBOTS


_EPS = 1e-9
_PI = (-math.pi, math.pi)
_INTERVAL = Bound(
    "lower < upper",
    reject=([1.0, 1.0], [1.0, 0.0]),
    accept=([-1.0, -1.0 + _EPS],),
)
_LIBRARY = sc.ROBOT_LIBRARY_PREFIX
_SOLIDS = sc.OBSTACLE_SHAPES[1:]


def _or(names: Sequence[str], quote: str = '"') -> str:
    q = [f"{quote}{n}{quote}" for n in names]
    return q[0] if len(q) == 1 else ", ".join(q[:-1]) + " or " + q[-1]


#: A value of each dimension and placement key of an obstacle (:func:`obstacle_table`).
OBSTACLE_EXAMPLE: dict[str, Any] = {
    "center": [0.0, 0.0],
    "radius": 0.1,
    "size": [0.1, 0.2, 0.3],
    "length": 0.2,
    "position": [0.5, 0.0, 0.2],
}


def obstacle_keys(shape: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The keys an obstacle of ``shape`` needs, and those it may have, besides ``shape``."""
    needs = tuple(sc._DIMENSIONS[shape])
    if shape == "circle":
        return needs, ()
    return ("position", *needs), ("rpy", "quaternion")


def obstacle_table(shape: str) -> dict[str, Any]:
    """An obstacle of ``shape`` with the keys it needs (from :data:`OBSTACLE_EXAMPLE`)."""
    needs, _ = obstacle_keys(shape)
    table: dict[str, Any] = {} if shape == "circle" else {"shape": shape}
    return table | {k: OBSTACLE_EXAMPLE[k] for k in needs}


_SPATIAL: dict[str, Any] = {
    "robot": {"urdf": f"{_LIBRARY}ur5"},
    "start": {"configuration": [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]},
    "goal": {"position": [0.4, 0.3, 0.4]},
}

#: The scenarios (parsed TOML; sections left out are the paper's) that probes
#: are set in: a probe replaces its key (or a :class:`Table` its section) there.
#: An obstacle context holds one obstacle; "planar" and "spatial" none.
CONTEXTS: dict[str, dict[str, Any]] = {
    "planar": {},
    "start pose": {"start": {"position": [1.0, 1.0]}},
    "spatial": _SPATIAL,
    "panda": {
        "robot": {"urdf": f"{_LIBRARY}panda"},
        "start": {"configuration": [0.0, -0.8, 0.0, -2.4, 0.0, 1.6, 0.8]},
        "goal": {"position": [0.5, 0.0, 0.4]},
    },
    "circle": {"obstacles": [obstacle_table("circle")]},
    **{s: {**_SPATIAL, "obstacles": [obstacle_table(s)]} for s in _SOLIDS},
}


def _quaternion(context: str) -> Bound:
    return Bound(
        "not all zero (it is normalized)",
        reject=([0.0, 0.0, 0.0, 0.0],),
        accept=([0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 2.0], [0.5, -0.5, 0.5, -0.5]),
        context=context,
        items=(4,),
    )


#: The bounds of every key, ``section.key`` (``obstacles.key`` for an obstacle's).
#: Every key has an entry (``Bound()`` when only the type is checked), so that a
#: new key cannot go undocumented: :func:`render` refuses to run without it.
BOUNDS: dict[str, Bound] = {
    "robot.urdf": Bound(
        f'not empty; `"{_LIBRARY}NAME"`: NAME one of {_or(list(_example_robots()), "`")}',
        reject=("", f"{_LIBRARY}ur6", f"{_LIBRARY}UR5", _LIBRARY),
        accept=("builtin:planar3r.urdf", *(f"{_LIBRARY}{n}" for n in _example_robots())),
        build="a readable URDF: a planar serial chain of n ≥ 2 revolute joints for a planar "
        "task, a serial chain of revolute joints with `<collision>` geometry for a "
        "spatial one (see below)",
    ),
    "robot.end_effector": Bound(
        "not empty", reject=("",), accept=("tool",), build="a frame of the URDF"
    ),
    "robot.link_radius": Bound(
        "≥ 0",
        reject=(-_EPS,),
        accept=(0.0,),
        build=f"< {_obstacle_half_depth():g} (half the circles' depth across the plane)",
        build_reject=(_obstacle_half_depth(),),
    ),
    "robot.elbow": Bound('"up" or "down"', reject=("upp", "Up"), accept=("up", "down")),
    "robot.package_dirs": Bound(
        "",
        accept=([], ["meshes", "/opt/ros/humble/share"]),
        build="every `package://` mesh of the URDF's `<collision>` found in them, the "
        "URDF's folder or its parents",
    ),
    "robot.locked_joints": Bound(
        "",
        accept=({"panda_finger_joint1": 0.04}, {}),
        build="1-DoF joints of the URDF, each value within its limits; they add to (and "
        "override) the example-robot-data arm's",
        context="panda",
    ),
    "robot.srdf": Bound(
        "",
        accept=("ur5.srdf",),
        build="a readable SRDF (spatial tasks)",
        context="spatial",
    ),
    "robot.ik_joints": Bound(
        "no joint twice",
        reject=(["elbow_joint", "elbow_joint"],),
        accept=([], ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint"]),
        build="spatial tasks: joints of the arm, 3 for a position goal, 6 for a pose",
        build_reject=(["shoulder_pan_joint"],),
        context="spatial",
    ),
    "start.position": Bound(
        "planar tasks only",
        reject=(In("spatial", Table(position=[1.0, 1.0])),),
        accept=([0.686, 2.268],),
        build="reachable on the `robot.elbow` branch",
    ),
    "start.orientation": Bound(
        "",
        accept=(0.0,),
        build="needed for a 3-joint arm, refused for a 2-joint arm",
        context="start pose",
    ),
    "start.configuration": Bound(
        "not empty",
        reject=([],),
        accept=([0.0],),
        build="one angle per joint (locked ones left out), within the joint limits",
    ),
    "goal.position": Bound(
        "(x, y): a planar task; (x, y, z): a spatial one",
        accept=([1e6, -1e6], In("spatial", [0.4, 0.3, 0.4])),
        build="outside every circle grown by `robot.link_radius` (planar); some posture "
        "within `[bounds]` and the joint limits reaches it",
        items=(2, 3),
    ),
    "goal.orientation": Bound(
        "planar: a number; spatial: a quaternion, not all zero (it is normalized)",
        reject=(
            [0.0, 0.0, 0.0, 0.0],
            0.5,
            In("planar", [0.0, 0.0, 0.0, 1.0]),
        ),
        accept=(
            [0.0, 0.0, 0.0, 1.0],
            [0.0, 0.0, 0.0, 2.0],
            In("planar", -10.0),
            In("planar", 10.0),
        ),
        build="an arm of 3 joints or more (planar), 6 or more (spatial)",
        context="spatial",
        items=(4,),
        unit="rad (planar)",
    ),
    "goal.rpy": Bound(
        "spatial tasks only",
        reject=(In("planar", [0.0, 0.0, 0.0]),),
        accept=([0.0, 0.0, 0.0], [math.pi, -1.0, 10.0]),
        build="an arm of 6 joints or more",
        context="spatial",
        items=(3,),
    ),
    "obstacles.center": Bound(
        "",
        reject=(In("sphere", Table(obstacle_table("sphere"), center=[0.0, 0.0])),),
        accept=([0.0, 0.0],),
        build="clear of the arm's base",
        context="circle",
        items=(2,),
    ),
    "obstacles.radius": Bound(
        "> 0",
        reject=(
            0.0,
            -1.0,
            Table(center=[0.0, 0.0]),
            In("sphere", Table(shape="sphere", position=[0.5, 0.0, 0.2])),
            In("sphere", Table(obstacle_table("sphere"), radius=0.0)),
            In("box", Table(obstacle_table("box"), radius=0.1)),
        ),
        accept=(_EPS, In("capsule", Table(obstacle_table("capsule"), radius=_EPS))),
        context="circle",
    ),
    "obstacles.shape": Bound(
        f'"circle" (planar tasks); {_or(_SOLIDS)} (spatial tasks)',
        reject=(
            "cube",
            "Sphere",
            "",
            In("sphere", Table(obstacle_table("circle"))),
            Table(obstacle_table("sphere")),
        ),
        accept=(
            "circle",
            *(In(s, Table(obstacle_table(s))) for s in _SOLIDS),
        ),
        context="circle",
    ),
    "obstacles.position": Bound(
        "solids",
        reject=(
            In("sphere", Table(shape="sphere", radius=0.1)),
            Table(obstacle_table("circle"), position=[0.0, 0.0, 0.0]),
        ),
        accept=([0.5, 0.0, 0.2], [-1e6, 1e6, 0.0]),
        context="sphere",
        items=(3,),
    ),
    "obstacles.size": Bound(
        "boxes; each > 0",
        reject=(
            [0.1, 0.0, 0.1],
            [-0.1, 0.1, 0.1],
            In("box", Table(shape="box", position=[0.5, 0.0, 0.2])),
        ),
        accept=([_EPS, _EPS, _EPS],),
        context="box",
        items=(3,),
    ),
    "obstacles.length": Bound(
        "> 0; cylinders and capsules",
        reject=(
            0.0,
            -1.0,
            In("capsule", Table(shape="capsule", position=[0.5, 0.0, 0.2], radius=0.1)),
            In("sphere", Table(obstacle_table("sphere"), length=0.2)),
        ),
        accept=(_EPS,),
        context="cylinder",
    ),
    "obstacles.rpy": Bound(
        "solids",
        reject=(Table(obstacle_table("circle"), rpy=[0.0, 0.0, 0.0]),),
        accept=([0.0, 0.0, 0.0], [0.1, -0.2, 10.0]),
        context="box",
        items=(3,),
    ),
    "obstacles.quaternion": _quaternion("box"),
    "trajectory.via_points": Bound(
        f"1 … {sc.MAX_VIA_POINTS}",
        reject=(0, sc.MAX_VIA_POINTS + 1),
        accept=(1, sc.MAX_VIA_POINTS),
    ),
    "trajectory.samples_per_segment": Bound(
        "≥ 2 (and the rule below)",
        reject=(1,),
        accept=(2,),
    ),
    "trajectory.verify_factor": Bound("≥ 10", reject=(9, 0), accept=(10,)),
    "trajectory.retime": Bound(
        _or(sc.RETIME_METHODS),
        reject=("topra", "TOPPRA", "", "true"),
        accept=sc.RETIME_METHODS,
        build='"toppra" needs `pip install -e ".[baselines]"` (checked before the search)',
    ),
    "trajectory.refine_paths": Bound(
        f"0, or {sc.REFINE_PATHS_RANGE[0]} … {sc.REFINE_PATHS_RANGE[1]:,} with "
        '`retime = "toppra"`',
        reject=(
            -1,
            Table(retime="toppra", refine_paths=sc.REFINE_PATHS_RANGE[0] - 1),
            Table(retime="toppra", refine_paths=sc.REFINE_PATHS_RANGE[1] + 1),
            Table(retime="none", refine_paths=sc.REFINE_PATHS_RANGE[0]),
            Table(refine_paths=1600),
        ),
        accept=(
            0,
            Table(retime="toppra", refine_paths=sc.REFINE_PATHS_RANGE[0]),
            Table(retime="toppra", refine_paths=sc.REFINE_PATHS_RANGE[1]),
        ),
        build='not 0 needs `pip install -e ".[baselines]"` (cma; checked before the search)',
    ),
    "bounds.via_angle": _INTERVAL,
    "bounds.via_velocity": _INTERVAL,
    "bounds.segment_time": Bound(
        "0 < lower < upper",
        reject=([0.0, 1.0], [-1.0, 1.0], [1.0, 1.0]),
        accept=([_EPS, 2 * _EPS],),
    ),
    "bounds.final_orientation": _INTERVAL,
    "bounds.goal_angle": _INTERVAL,
    "weights.torque": Bound("≥ 0", reject=(-_EPS,), accept=(0.0,)),
    "weights.joint_distance": Bound("≥ 0", reject=(-_EPS,), accept=(0.0,)),
    "weights.path_length": Bound("≥ 0", reject=(-_EPS,), accept=(0.0,)),
    "weights.time": Bound("≥ 0", reject=(-_EPS,), accept=(0.0,)),
    "ga.population": Bound(
        f"2 … {sc.MAX_POPULATION:,}",
        reject=(1, sc.MAX_POPULATION + 1),
        accept=(2, sc.MAX_POPULATION),
    ),
    "ga.generations": Bound(
        f"1 … {sc.MAX_GENERATIONS:,}",
        reject=(0, sc.MAX_GENERATIONS + 1),
        accept=(1, sc.MAX_GENERATIONS),
    ),
    "ga.crossover_probability": Bound("0 … 1", reject=(-_EPS, 1 + _EPS), accept=(0.0, 1.0)),
    "ga.mutation_probability": Bound("0 … 1", reject=(-_EPS, 1 + _EPS), accept=(0.0, 1.0)),
    "ga.elitism": Bound(
        "0 … `population` − 1",
        reject=(-1, Table(population=2, elitism=2), Table(population=50, elitism=50)),
        accept=(0, Table(population=2, elitism=1), Table(population=50, elitism=49)),
    ),
    "ga.seed": Bound("≥ 0", reject=(-1,), accept=(0, 2**63 - 1)),
    "ga.optimizer": Bound(
        _or(sc.OPTIMIZER_NAMES),
        reject=("papr", "Default", ""),
        accept=sc.OPTIMIZER_NAMES,
        build='"cmaes" and "de" need `pip install -e ".[compare]"`',
    ),
    "constraints.velocity_limits": Bound(
        "",
        accept=(True, False, In("spatial", False)),
        build="true needs velocity limits in the URDF",
    ),
    "constraints.max_torque_rate": Bound(
        "> 0, finite",
        reject=(0.0, -_EPS, [], [1.0, 0.0, 1.0], "fast"),
        accept=(_EPS, 1e6, [100.0, 200.0, 50.0]),
        build="a list: one bound per joint",
        build_reject=([100.0, 200.0],),
    ),
}

#: Constraints between keys, per section.
SECTION_RULES: dict[str, tuple[Rule, ...]] = {
    "start": (
        Rule(
            "Both forms at once, or neither, is rejected; a spatial task takes "
            "`configuration` only. Checked at run time: an arm of 4 joints or more needs "
            "`configuration`; the start must lie within the joint limits and be "
            "collision-free.",
            reject=(
                Table(),
                Table(orientation=0.5),
                Table(configuration=[0.0, 0.0, 0.0], position=[1.0, 1.0]),
                Table(configuration=[0.0, 0.0, 0.0], orientation=0.5),
                In("spatial", Table(position=[1.0, 1.0], orientation=0.5)),
            ),
            accept=(
                Table(position=[1.0, 1.0]),
                Table(configuration=[0.0, 0.0, 0.0]),
                In("spatial", Table(configuration=[0.0] * 6)),
            ),
        ),
    ),
    "goal": (
        Rule(
            "A planar goal takes `orientation` as one angle, and no `rpy`; a spatial goal "
            "takes `orientation` as a quaternion `[x, y, z, w]` or `rpy`, not both. "
            "Without either the orientation at the goal is free: the posture genes "
            "choose it.",
            reject=(
                In(
                    "spatial",
                    Table(position=[0.4, 0.3, 0.4], orientation=[0, 0, 0, 1], rpy=[0, 0, 0]),
                ),
                Table(position=[1.0, 1.0], rpy=[0.0, 0.0, 0.0]),
                Table(position=[1.0, 1.0], orientation=[0.0, 0.0, 0.0, 1.0]),
            ),
            accept=(
                Table(position=[1.0, 1.0], orientation=0.5),
                In("spatial", Table(position=[0.4, 0.3, 0.4], rpy=[math.pi, 0.0, 0.0])),
                In("spatial", Table(position=[0.4, 0.3, 0.4], orientation=[1, 0, 0, 0])),
            ),
        ),
    ),
    "obstacles": (
        Rule(
            "A planar task (goal (x, y)) takes circles only, a spatial task (goal "
            "(x, y, z)) solids only (the error names `obstacles[i].shape`). A key the "
            "shape does not take is rejected, and so is a key it needs left out; so are "
            "`rpy` and `quaternion` together (neither: the solid's axes are the world's). "
            "An error names the obstacle by its index from 0: `obstacles[0].radius`.",
            reject=(
                In(
                    "box",
                    Table(obstacle_table("box"), rpy=[0, 0, 0], quaternion=[0, 0, 0, 1]),
                ),
                In("halfspace", Table(obstacle_table("halfspace"), size=[1.0, 1.0, 1.0])),
            ),
            accept=(
                In("box", Table(obstacle_table("box"), rpy=[0.0, 0.0, 1.0])),
                In("halfspace", Table(obstacle_table("halfspace"), quaternion=[1, 0, 0, 0])),
            ),
        ),
    ),
    "trajectory": (
        Rule(
            f"`samples_per_segment` × `verify_factor` ≤ {sc.MAX_DENSE_SAMPLES:,} "
            "(the verification's samples per segment).",
            reject=(
                Table(samples_per_segment=sc.MAX_DENSE_SAMPLES // 10 + 1, verify_factor=10),
                Table(samples_per_segment=2, verify_factor=sc.MAX_DENSE_SAMPLES // 2 + 1),
            ),
            accept=(
                Table(samples_per_segment=sc.MAX_DENSE_SAMPLES // 10, verify_factor=10),
                Table(samples_per_segment=2, verify_factor=sc.MAX_DENSE_SAMPLES // 2),
            ),
        ),
    ),
    "weights": (
        Rule(
            "At least one of `joint_distance`, `path_length`, `time` > 0.",
            reject=(Table(joint_distance=0.0, path_length=0.0, time=0.0),),
            accept=(Table(joint_distance=0.0, path_length=0.0, time=_EPS),),
        ),
    ),
}


def annotation(key: str) -> str:
    """The annotation of ``key``'s field (``section.key``), as a string."""
    section, name = key.split(".")
    cls = dict(sections())[section]
    return str({f.name: f.type for f in dataclasses.fields(cls)}[name])


def items(key: str) -> tuple[int, ...]:
    """The lengths a list of numbers at ``key`` may have (() where any or none)."""
    if BOUNDS[key].items:
        return BOUNDS[key].items
    return (2,) if annotation(key).startswith("tuple[float, float]") else ()


def probes(key: str, kind: str) -> tuple[Any, ...]:
    """The ``kind`` ("reject", "accept", "build_reject") probes of ``key``.

    The rejected ones include lists of numbers of the lengths next to
    :func:`items` (a quaternion of 3 or 5 numbers).
    """
    out = tuple(getattr(BOUNDS[key], kind))
    n = items(key)
    if kind == "reject" and n:
        out += tuple([0.5] * k for k in sorted({min(n) - 1, max(n) + 1} - set(n)) if k > 0)
    return out


def probe_data(key: str, probe: Any) -> dict[str, Any]:
    """Scenario data (parsed TOML) that sets ``key`` (``section.key``) to ``probe``.

    The probe is set in its key's :attr:`Bound.context` (an :class:`In` names
    another); a :class:`Table` probe is the whole section (of a rule when
    ``key`` is a section).  An obstacle probe replaces its key in the
    context's obstacle.
    """
    section, _, name = key.partition(".")
    context = BOUNDS[key].context if name else "planar"
    if isinstance(probe, In):
        context, probe = probe.context, probe.value
    data = copy.deepcopy(CONTEXTS[context])
    if isinstance(probe, Table):
        table = dict(probe)
    else:
        around = data.get(section, [{}] if section == "obstacles" else {})
        table = {**(around[0] if section == "obstacles" else around), name: probe}
    data[section] = [table] if section == "obstacles" else table
    return data


def doc_key(error_key: str) -> str:
    """The key an error names, as the document does: ``section.key`` or ``section``.

    ``obstacles[2].radius`` is ``obstacles.radius`` and
    ``robot.locked_joints.NAME`` is ``robot.locked_joints``.
    """
    key = re.sub(r"^obstacles\[\d+\]", "obstacles", error_key)
    return ".".join(key.split(".")[:2])


# ---------------------------------------------------------------------------
# introspection
# ---------------------------------------------------------------------------


def sections() -> list[tuple[str, type]]:
    """TOML sections in the scenario's order, ``obstacles`` (an array of tables) included."""
    classes = {**sc._SECTIONS, "obstacles": sc.Obstacle}
    return [
        (f.name, classes[f.name]) for f in dataclasses.fields(sc.Scenario) if f.name in classes
    ]


def keys() -> list[str]:
    """Every key, ``section.key``."""
    return [f"{name}.{f.name}" for name, cls in sections() for f in dataclasses.fields(cls)]


def _rst_to_md(text: str) -> str:
    text = re.sub(r":(?:mod|class|func|attr|data|meth):`~?([^`]+)`", r"`\1`", text)
    text = re.sub(r"\bNone\b", "unset", text)  # a key left out of the TOML is None
    return text.replace("``", "`")


def _paragraph(text: str) -> str:
    """A docstring paragraph on one line, or a bullet list one item a line."""
    lines = text.strip().splitlines()
    if not lines[0].lstrip().startswith("* "):
        return " ".join(text.split())
    bullets: list[str] = []
    for line in lines:
        if line.lstrip().startswith("* "):
            bullets.append(line.strip())
        else:
            bullets[-1] += " " + line.strip()
    return "\n".join(" ".join(b.split()) for b in bullets)


def _docstring(cls: type) -> tuple[str, dict[str, str]]:
    """The class docstring's text before ``Attributes:``, and each attribute's description."""
    doc = inspect.cleandoc(cls.__doc__ or "")
    head, _, tail = doc.partition("Attributes:")
    attrs: dict[str, str] = {}
    name = None
    for line in tail.splitlines():
        m = re.match(r"^    (\w+): (.*)$", line)
        if m:
            name = m.group(1)
            attrs[name] = m.group(2)
        elif name and line.strip():
            attrs[name] += " " + line.strip()
    paragraphs = [_paragraph(p) for p in head.strip().split("\n\n")]
    return _rst_to_md("\n\n".join(paragraphs)), {
        k: _rst_to_md(" ".join(v.split())) for k, v in attrs.items()
    }


_UNIT = re.compile(r"\s*\[([A-Za-z/·]+)\]")
_PER_UNIT = re.compile(r"\bper (N·m|rad|m|s)\b")


def _unit(description: str, annotation: str) -> tuple[str, str]:
    """The unit a number's description names first (``[m]``, or ``per m`` for a weight),
    and the description without it."""
    if "float" not in annotation:
        return "", description
    found = list(_UNIT.finditer(description))
    if found:
        m = found[0]
        return m.group(1), (description[: m.start()] + description[m.end() :]).strip()
    per = _PER_UNIT.search(description)
    if per:
        unit = per.group(1)
        return (f"1/({unit})" if "·" in unit else f"1/{unit}"), description
    return "", description


_TABLE = "tuple[tuple[str, float], ...]"


def _toml_type(annotation: str, lengths: tuple[int, ...] = ()) -> str:
    """The TOML type of a field annotation; ``lengths``: those a list of numbers may have."""
    optional = annotation.endswith(" | None")
    base = annotation.removesuffix(" | None")
    numbers = "list of " + (" or ".join(map(str, lengths)) + " " if lengths else "") + "numbers"
    name = {
        "str": "string",
        "int": "integer",
        "float": "number",
        "bool": "boolean",
        "tuple[float, float]": numbers,
        "tuple[float, ...]": numbers,
        "float | tuple[float, ...]": f"number or {numbers}",
        "tuple[str, ...]": "list of strings",
        _TABLE: "table {name = number}",
    }[base]
    return name + (", optional" if optional else "")


def toml_value(value: Any) -> str:
    """A value as TOML writes it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, tuple | list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"no TOML form for {value!r}")  # pragma: no cover


def _default(f: dataclasses.Field[Any]) -> str:
    if f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
    else:
        return "required"
    if value is None:
        return "unset"
    if str(f.type) == _TABLE:
        value = dict(value)
    text = f"`{toml_value(value)}`"
    if isinstance(value, tuple) and tuple(value) == _PI:
        text += " (±π)"
    return text


def _section_default(name: str) -> str | None:
    """What a section left out is, where that is not its keys' defaults."""
    f = {f.name: f for f in dataclasses.fields(sc.Scenario)}[name]
    if f.default is dataclasses.MISSING:  # a default_factory: the class's own defaults
        return None
    if f.default == ():
        return f"Left out, there are no {name}."
    set_keys = {k: v for k, v in dataclasses.asdict(f.default).items() if v is not None}
    listed = ", ".join(f"`{k} = {toml_value(v)}`" for k, v in set_keys.items())
    return f"Left out, the section is the paper's: {listed}."


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


# ---------------------------------------------------------------------------
# the document
# ---------------------------------------------------------------------------

_INTRO = """\
# Scenario files

<!-- Generated by scripts/make_scenario_doc.py from planner/task/scenario.py: do not
edit; run `python scripts/make_scenario_doc.py` (tests/test_docs.py checks it). -->

A scenario is a TOML file: the robot, the start and the goal, the obstacles,
the trajectory's structure, the gene bounds, the penalty weights and the
search settings. `planner scenario` prints the paper's (the default) with
comments, `planner scenario planar5r` a 5-joint arm; copy one, edit it, run
`planner plan --scenario FILE.toml` (a packaged one as it is:
`--scenario builtin:NAME.toml`). From Python: `planner.load_scenario(path)`,
or `scenario_from_dict(data)` on parsed TOML.

* A section left out takes its defaults below, which are the paper's values;
  a key left out of a section takes its default. `[[obstacles]]` left out
  means no obstacles.
* Unknown keys and wrong types are rejected with a message naming the key
  (and the closest valid one); so is every value outside its bounds. A
  "number" may be written as an integer; every number must be finite.
* Relative paths (`robot.urdf`, `robot.srdf`, `robot.package_dirs`) are
  relative to the scenario file's folder.
* The checks under "checked at run time" need the robot's model (or an
  optional package): they run when the problem is built (`planner plan`,
  `planner.build_problem`), before the search. Every error exits `planner
  plan` with status 2 and one line naming the key.
* Units: lengths m, angles rad, times s, torques N·m. A planar task's plane
  (x, y) is the paper's: x right, y up, angles counter-clockwise, gravity
  along −y (the URDF model's (X, Z) plane; every joint turns about model
  −Y). A spatial task's (x, y, z) is the URDF's world frame (its root
  link's), gravity along −z.
"""


def _tasks() -> str:
    """The section on the two kinds of task and the example-robot-data arms."""
    out = [
        f"""\
## Planar and spatial tasks

The goal's `position` makes the task planar or spatial:

* **planar** (the paper's): `goal.position = [x, y]` in the paper's plane,
  with an optional `goal.orientation` angle [rad]. Obstacles are circles
  (`center`, `radius`); the start is the end effector's pose
  (`start.position`, with `orientation` for a 3-joint arm) or
  `start.configuration`; the arm is a planar chain (below). Velocity limits
  are off unless `constraints.velocity_limits = true`.
* **spatial**: `goal.position = [x, y, z]` in the URDF's world frame, with an
  optional orientation: `goal.orientation = [x, y, z, w]` (a quaternion) or
  `goal.rpy = [roll, pitch, yaw]` [rad]. Obstacles are solids, `shape` =
  {_or(_SOLIDS)},
  at a `position`, turned by `rpy` or `quaternion`; the start is
  `start.configuration`; the arm is a serial chain of revolute joints with
  collision geometry, such as `robot.urdf = "{_LIBRARY}ur5"`. Velocity
  limits are on unless `constraints.velocity_limits = false`.

A circle in a spatial task, a solid in a planar one and a `start.position` in
a spatial one are rejected.

`robot.urdf = "{_LIBRARY}NAME"` is an arm of the installed
example-robot-data package (a dependency of the planner): its URDF, its
meshes (no `package_dirs` needed), its SRDF, its end-effector frame and the
joints it locks. `robot.end_effector` and `robot.srdf` replace the arm's,
`robot.locked_joints` adds to (or overrides) its, `robot.package_dirs` are
searched before its. An unknown NAME is rejected with the valid ones listed.
""",
        "| NAME | arm | `end_effector` | `locked_joints` | `srdf` |",
        "|---|---|---|---|---|",
    ]
    for name, entry in _example_robots().items():
        locked = ", ".join(f"`{k} = {toml_value(v)}`" for k, v in entry.locked_joints)
        srdf = f"`{entry.srdf}`" if entry.srdf else "none"
        row = [f"`{name}`", entry.description, f"`{entry.end_effector}`", locked or "—", srdf]
        out.append("| " + " | ".join(_cell(c) for c in row) + " |")
    return "\n".join(out) + "\n"


def _shapes() -> list[str]:
    """The table of obstacle shapes and their keys."""
    out = ["| `shape` | task | needs | may have |", "|---|---|---|---|"]
    for shape in sc.OBSTACLE_SHAPES:
        needs, may = obstacle_keys(shape)
        row = [
            f'`"{shape}"`' + (" (the default)" if shape == sc.OBSTACLE_SHAPES[0] else ""),
            "planar" if shape == "circle" else "spatial",
            ", ".join(f"`{k}`" for k in needs) or "—",
            " or ".join(f"`{k}`" for k in may) or "—",
        ]
        out.append("| " + " | ".join(row) + " |")
    return [*out, ""]


_ROBOTS = """\
## Which arms, and their genes

**Planar tasks.** Any serial chain of n ≥ 2 revolute joints in the plane of
the frame convention plans the same way, from its URDF: base offsets, joint
offsets and fixed tool frames are fine; a prismatic, spherical, planar,
floating or continuous joint, a tree, or a joint that does not turn about
model −Y is rejected with exit 2 and one line naming the joint. Effort and
position limits come from the URDF, and so do velocity limits with
`[constraints] velocity_limits = true`. Link geometry comes from the URDF's
`<collision>` elements where present (boxes, cylinders, spheres, meshes; Coal
checks them exactly), else capsules of `robot.link_radius`.

The chromosome follows the arm: m_p·n via angles `theta{i}`, m_p·n via
velocities `theta_dot{i}`, m_p + 1 segment times `t{k}`, then the posture
genes that fix the goal configuration: `theta{i}_goal` for joints 1 … n − 3
and `theta_g`, the end effector's orientation at the goal (n − 2 genes for a
position goal, n − 3 with `[goal] orientation`, none for n = 2). The last
joints follow in closed form on the `robot.elbow` branch, exactly
(`planner.model.kinematics.PlanarGoalIK`). `[bounds]` gives each kind of
gene its range.

**Spatial tasks.** Any serial chain of revolute joints, once
`robot.locked_joints` has frozen the rest (a gripper's fingers), with
`<collision>` geometry on its moving links; `package://` meshes are looked up
in `robot.package_dirs`, then in the URDF's folder and its parents. The search
checks one capsule per link fitted around its geometry
(`planner.model.fitting`), the final verification the meshes' convex hulls,
which the capsules contain. Links are checked against each other too, except
adjacent ones and the pairs the SRDF's `<disable_collisions>` lists. The via
and time genes are the planar arms'; the via angles' range is cut to the
joint limits. At the goal, the `robot.ik_joints` (3 for a position goal, 6 for
a pose; left empty, `planner.model.spatial_ik.choose_solved_joints` picks
them) follow from damped least squares
(`planner.model.spatial_ik.SpatialGoalIK`), and every other joint's goal
angle is a posture gene `theta{i}_goal`, within `bounds.goal_angle` and the
joint limits.

## Example: a 4R arm

Write the arm's URDF (lengths [m], tip masses [kg], torque limits [N·m];
without `--collision-radius` the links are the scenario's capsules of radius
`robot.link_radius`):

```bash
python scripts/make_planar_arm.py planar4r.urdf --lengths 0.9 0.8 0.6 0.5 \\
    --masses 1.0 0.8 0.6 0.5 --efforts 60 35 15 8
```

`planar4r.toml`, next to it (sections left out take the paper's values; a
redundant arm's start is a joint configuration):

```toml
[robot]
urdf = "planar4r.urdf"          # relative to this file's folder
link_radius = 0.05              # links are capsules of this radius [m]

[start]
configuration = [1.047, 0.7, 0.2, -0.8]   # joint angles at t = 0 [rad]

[goal]
position = [-2.0, -0.5]         # the paper's goal [m]; theta1_goal and theta_g are genes

[[obstacles]]
center = [-0.4, 1.5]
radius = 0.2
[[obstacles]]
center = [1.5, 0.7]
radius = 0.2
[[obstacles]]
center = [1.1, -0.9]
radius = 0.2
[[obstacles]]
center = [-1.4, 0.5]
radius = 0.2
```

```bash
planner plan --scenario planar4r.toml --out planar4r-out
```

It prints Table 1 with four joint columns (peak |torque| 55.5 / 35.0 / 10.2 /
8.0 N·m against the limits 60 / 35 / 15 / 8), Table 2 (travel time 1.656 s,
F_penalty 40.501), `Dense verification (1001 samples, 500 per segment): PASSED`,
and writes result.json (12 genes: theta1‥4, theta_dot1‥4, t1, t2,
theta1_goal, theta_g) and Figures 6–13. The shipped 5R scenario runs as
`planner plan --scenario builtin:planar5r.toml` (`planner scenario planar5r`
prints it). `examples/` has more to copy: the paper's arm with longer links,
4R and 5R arms through the paper's obstacles, a sweep over tip masses, a 2R
arm. From Python, `planner.model.planar_arm.PlanarArm` and `write_planar_arm`
write such URDFs; `scenario_from_dict` (or editing `scenario.to_dict()`)
builds scenario variants.

## Example: a UR5 among solids

`ur5.toml` (a spatial task: the goal has a z; no URDF to write):

```toml
[robot]
urdf = "example-robot-data:ur5"   # end effector tool0, the UR5's SRDF

[start]
configuration = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]   # one angle per joint [rad]

[goal]
position = [0.4, 0.3, 0.4]        # tool0 at the final time, world frame [m]
# rpy = [3.14159, 0.0, 0.0]       # optional: the tool pointing down (a pose goal)

[[obstacles]]
shape = "box"
position = [0.5, -0.2, 0.2]       # its centre [m]
size = [0.1, 0.1, 0.4]            # full extents [m]

[[obstacles]]
shape = "halfspace"               # the floor: z <= -0.01 m
position = [0.0, 0.0, -0.01]
```

```bash
planner plan --scenario ur5.toml --out ur5-out
```

Velocity limits apply (a spatial task's default); the three posture genes
are the goal angles of the joints that `robot.ik_joints` leaves free.
"""


def render() -> str:
    """The whole of docs/scenario.md."""
    missing = [k for k in keys() if k not in BOUNDS]
    stale = [k for k in BOUNDS if k not in keys()]
    if missing or stale:
        raise SystemExit(
            f"make_scenario_doc.py: BOUNDS out of date: add {missing}, remove {stale}"
        )
    _, top_attrs = _docstring(sc.Scenario)
    out = [_INTRO, _tasks()]
    out.append("## Sections\n")
    out.append("| section | what |")
    out.append("|---|---|")
    for name, _ in sections():
        header = f"`[[{name}]]`" if name == "obstacles" else f"`[{name}]`"
        out.append(f"| {header} | {_cell(top_attrs[name])} |")
    out.append("")
    for name, cls in sections():
        doc, attrs = _docstring(cls)
        header = f"[[{name}]]" if name == "obstacles" else f"[{name}]"
        out.append(f"## `{header}`\n")
        out.append(doc + "\n")
        if name == "obstacles":
            out.append("One table per obstacle, with the keys its `shape` takes:\n")
            out.extend(_shapes())
        left_out = _section_default(name)
        if left_out:
            out.append(left_out + "\n")
        out.append("| key | type | unit | default | bounds | meaning | checked at run time |")
        out.append("|---|---|---|---|---|---|---|")
        for f in dataclasses.fields(cls):
            key = f"{name}.{f.name}"
            bound = BOUNDS[key]
            unit, meaning = _unit(attrs.get(f.name, ""), str(f.type))
            row = [
                f"`{f.name}`",
                _toml_type(str(f.type), items(key)),
                bound.unit or unit or "—",
                _default(f),
                bound.text or "—",
                meaning,
                bound.build or "—",
            ]
            out.append("| " + " | ".join(_cell(c) for c in row) + " |")
        out.append("")
        for rule in SECTION_RULES.get(name, ()):
            out.append(f"* {rule.text}")
        if name in SECTION_RULES:
            out.append("")
    out.append(_ROBOTS)
    out.append("## The paper's scenario\n")
    out.append("As `planner scenario` prints it (`planner/scenarios/paper.toml`):\n")
    out.append("```toml")
    out.append(sc.default_scenario_text().rstrip("\n"))
    out.append("```")
    return "\n".join(out) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="Write docs/scenario.md from the scenario dataclasses.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--out", type=Path, default=DOC, help="the document to write")
    parser.add_argument(
        "--check", action="store_true", help="only check that the document is up to date"
    )
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        current = args.out.read_text("utf-8") if args.out.exists() else None
        if current != text:
            print(f"{args.out} is out of date: run python scripts/make_scenario_doc.py")
            return 1
        print(f"{args.out} is up to date")
        return 0
    args.out.write_text(text, "utf-8")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
