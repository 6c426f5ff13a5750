"""Write docs/scenario.md, the scenario file format, from planner/task/scenario.py.

Sections, keys, TOML types, defaults, units and meanings come from the
scenario dataclasses: their fields, their defaults and their docstrings
(``Attributes:``, a unit in brackets such as ``[m]``).  The bounds live in the
dataclasses' validation code, so they are written down here, in
:data:`BOUNDS` and :data:`SECTION_RULES`, with the values just outside each
bound (and on it): tests/test_docs.py feeds those to the scenario loader and
expects every "reject" value rejected and every "accept" value accepted, and
regenerates the document to check that docs/scenario.md is up to date.

Usage:
    python scripts/make_scenario_doc.py             # (re)write docs/scenario.md
    python scripts/make_scenario_doc.py --check     # exit 1 if it is out of date
"""

from __future__ import annotations

import argparse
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
class Bound:
    """The bounds of one key, as the document prints them, with probes for the tests.

    Attributes:
        text: The bounds as printed ("" for none beyond the type).
        reject: Values (or whole section :class:`Table` s) the loader must reject.
        accept: Values (or tables) on the bounds, which it must accept.
        build: Checks made only when the problem is built (against the robot).
        build_reject: Values the loader accepts but building the problem rejects.
    """

    text: str = ""
    reject: tuple[Any, ...] = ()
    accept: tuple[Any, ...] = ()
    build: str = ""
    build_reject: tuple[Any, ...] = ()


@dataclass(frozen=True)
class Rule:
    """A constraint between the keys of one section (or on the section as a whole)."""

    text: str
    reject: tuple[Table, ...] = ()
    accept: tuple[Table, ...] = ()


def _obstacle_half_depth() -> float:
    from planner.model.collision import OBSTACLE_HALF_DEPTH

    return float(OBSTACLE_HALF_DEPTH)


_EPS = 1e-9
_PI = (-math.pi, math.pi)
_INTERVAL = Bound(
    "lower < upper",
    reject=([1.0, 1.0], [1.0, 0.0]),
    accept=([-1.0, -1.0 + _EPS],),
)

#: The bounds of every key, ``section.key`` (``obstacles.key`` for an obstacle's).
#: Every key has an entry (``Bound()`` when only the type is checked), so that a
#: new key cannot go undocumented: :func:`render` refuses to run without it.
BOUNDS: dict[str, Bound] = {
    "robot.urdf": Bound(
        "not empty",
        reject=("",),
        accept=("builtin:planar3r.urdf",),
        build="a readable URDF of a planar serial chain of n ≥ 2 revolute joints (see below)",
    ),
    "robot.end_effector": Bound(
        "not empty", reject=("",), accept=("tool",), build="a frame of the URDF"
    ),
    "robot.link_radius": Bound(
        "≥ 0",
        reject=(-_EPS,),
        accept=(0.0,),
        build=f"< {_obstacle_half_depth():g} (half the obstacles' depth across the plane)",
        build_reject=(_obstacle_half_depth(),),
    ),
    "robot.elbow": Bound('"up" or "down"', reject=("upp", "Up"), accept=("up", "down")),
    "start.position": Bound(
        "", accept=([0.686, 2.268],), build="reachable on the `robot.elbow` branch"
    ),
    "start.orientation": Bound(
        "", accept=(0.0,), build="needed for a 3-joint arm, refused for a 2-joint arm"
    ),
    "start.configuration": Bound(
        "not empty",
        reject=([],),
        accept=([0.0],),
        build="one angle per joint, within the joint limits",
    ),
    "goal.position": Bound(
        "",
        accept=([1e6, -1e6],),
        build="outside every obstacle grown by `robot.link_radius`; some posture "
        "within `[bounds]` reaches it",
    ),
    "goal.orientation": Bound("", accept=(-10.0, 10.0), build="needs an arm of 3 joints or more"),
    "obstacles.center": Bound("", accept=([0.0, 0.0],), build="the obstacle clear of the base"),
    "obstacles.radius": Bound("> 0", reject=(0.0, -1.0), accept=(_EPS,)),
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
        ", ".join(f'"{n}"' for n in sc.OPTIMIZER_NAMES[:-1]) + f' or "{sc.OPTIMIZER_NAMES[-1]}"',
        reject=("papr", "Default", ""),
        accept=sc.OPTIMIZER_NAMES,
        build='"cmaes" and "de" need `pip install -e ".[compare]"`',
    ),
    "constraints.velocity_limits": Bound(
        "", accept=(True, False), build="true needs velocity limits in the URDF"
    ),
}

#: Constraints between keys, per section.
SECTION_RULES: dict[str, tuple[Rule, ...]] = {
    "start": (
        Rule(
            "Both forms at once, or neither, is rejected. Checked at run time: an arm of "
            "4 joints or more needs `configuration`; the start must lie within the joint "
            "limits and be collision-free.",
            reject=(
                Table(),
                Table(orientation=0.5),
                Table(configuration=[0.0, 0.0, 0.0], position=[1.0, 1.0]),
                Table(configuration=[0.0, 0.0, 0.0], orientation=0.5),
            ),
            accept=(Table(position=[1.0, 1.0]), Table(configuration=[0.0, 0.0, 0.0])),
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


def probe_data(key: str, probe: Any) -> dict[str, Any]:
    """Scenario data (parsed TOML) that sets ``key`` (``section.key``) to ``probe``.

    A :class:`Table` probe is the whole section.  Otherwise the key is set in a
    section that is valid without it: an obstacle gets the other key, a start
    position or orientation comes with a position.
    """
    section, name = key.split(".")
    if isinstance(probe, Table):
        table = dict(probe)
    elif section == "obstacles":
        table = {"center": [0.0, 0.0], "radius": 1.0, name: probe}
    elif section == "start" and name != "configuration":
        table = {"position": [1.0, 1.0], name: probe}
    else:
        table = {name: probe}
    return {section: [table] if section == "obstacles" else table}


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
    return text.replace("``", "`")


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
    paragraphs = [" ".join(p.split()) for p in head.strip().split("\n\n")]
    return _rst_to_md("\n\n".join(paragraphs)), {
        k: _rst_to_md(" ".join(v.split())) for k, v in attrs.items()
    }


_UNIT = re.compile(r"\s*\[([A-Za-z/·]+)\]")
_PER_UNIT = re.compile(r"\bper (N·m|rad|m|s)\b")


def _unit(description: str, annotation: str) -> tuple[str, str]:
    """The unit a number's description names (``[m]``, or ``per m`` for a weight), and the rest."""
    if "float" not in annotation:
        return "", description
    found = list(_UNIT.finditer(description))
    if found:
        m = found[-1]
        rest = description[: m.start()] + description[m.end() :]
        return m.group(1), re.sub(r"\s+([.,;)])", r"\1", rest).strip()
    per = _PER_UNIT.search(description)
    if per:
        unit = per.group(1)
        return (f"1/({unit})" if "·" in unit else f"1/{unit}"), description
    return "", description


def _toml_type(annotation: str) -> str:
    optional = annotation.endswith(" | None")
    base = annotation.removesuffix(" | None")
    name = {
        "str": "string",
        "int": "integer",
        "float": "number",
        "bool": "boolean",
        "tuple[float, float]": "[number, number]",
        "tuple[float, ...]": "[number, …]",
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
* Relative paths (`robot.urdf`) are relative to the scenario file's folder.
* The checks under "checked at run time" need the robot's model (or an
  optional package): they run when the problem is built (`planner plan`,
  `planner.build_problem`), before the search. Every error exits `planner
  plan` with status 2 and one line naming the key.
* Units: lengths m, angles rad, times s, torques N·m. The plane (x, y) is the
  paper's: x right, y up, angles counter-clockwise, gravity along −y (the
  URDF model's (X, Z) plane; every joint turns about model −Y).
"""


_ROBOTS = """\
## Which arms, and their genes

Any serial chain of n ≥ 2 revolute joints in the plane of the frame
convention plans the same way, from its URDF: base offsets, joint offsets and
fixed tool frames are fine; a prismatic, spherical, planar, floating or
continuous joint, a tree, or a joint that does not turn about model −Y is
rejected with exit 2 and one line naming the joint. Effort and position
limits come from the URDF, and so do velocity limits with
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
    out = [_INTRO]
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
            out.append("One table per obstacle, each with both keys.\n")
        left_out = _section_default(name)
        if left_out:
            out.append(left_out + "\n")
        out.append("| key | type | unit | default | bounds | meaning | checked at run time |")
        out.append("|---|---|---|---|---|---|---|")
        for f in dataclasses.fields(cls):
            bound = BOUNDS[f"{name}.{f.name}"]
            unit, meaning = _unit(attrs.get(f.name, ""), str(f.type))
            row = [
                f"`{f.name}`",
                _toml_type(str(f.type)),
                unit or "—",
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
