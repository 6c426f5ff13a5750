"""The sweep spec: which plans a sweep makes, read from TOML and checked before any runs.

A spec names scenarios, seeds and optimizers, and optionally a ``[grid]`` of
scenario keys and a list of ``[[variants]]`` (URDFs).  Its tasks are the
cross product: every scenario, under every combination of grid values and
every variant, planned with every optimizer for every seed; one task is one
plan, as ``planner plan --scenario S --seed N --optimizer O`` makes it::

    scenarios = ["builtin:paper.toml", "my_layout.toml"]
    seeds = {start = 0, count = 20}            # or a list: [0, 1, 5]
    optimizers = ["default", "paper"]

    [grid]                                      # dotted scenario keys -> values
    "robot.link_radius" = [0.03, 0.05]
    "trajectory.via_points" = [1, 2]

    [[variants]]                                # URDFs replacing robot.urdf
    urdf = "arms/planar4r.urdf"                 # relative to the spec's folder
    name = "4R"                                 # optional; default: the file's stem

Every scenario variant is built and validated when the spec is loaded, so a
bad key or value fails at once (:class:`SweepSpecError`, naming the key),
before a cluster starts.

A **variant** is a scenario with the grid values and the URDF applied; its
hash (:attr:`SweepTask.variant_hash`) covers the whole scenario and the bytes
of a URDF file it reads, so a task's identity, (variant hash, seed,
optimizer), is its content: a rerun of a spec, or a bigger spec that
contains it, finds the tasks already done in the results database.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from planner.exceptions import PlannerError, ScenarioError
from planner.files import load_toml
from planner.task.scenario import (
    BUILTIN_PREFIX,
    OPTIMIZER_NAMES,
    ROBOT_LIBRARY_PREFIX,
    Scenario,
    load_scenario,
    scenario_from_dict,
)

__all__ = [
    "SweepSpec",
    "SweepSpecError",
    "SweepTask",
    "Variant",
    "combine",
    "load_spec",
    "spec_from_dict",
]

#: The keys of a spec.
SPEC_KEYS = ("scenarios", "seeds", "optimizers", "grid", "variants")
#: The largest number of tasks one spec may make.
MAX_TASKS = 1_000_000


class SweepSpecError(PlannerError, ValueError):
    """A sweep spec key is missing, unknown, of the wrong type or out of range.

    Attributes:
        key: The offending key, e.g. ``"seeds.count"`` or ``"grid.robot.link_radius"``.
        reason: What is wrong with it.
    """

    def __init__(self, key: str, reason: str) -> None:
        self.key = key
        self.reason = reason
        super().__init__(f"sweep spec key '{key}': {reason}")


@dataclass(frozen=True)
class Variant:
    """A URDF that replaces every scenario's ``robot.urdf``.

    Attributes:
        urdf: Absolute path of the file, or ``example-robot-data:NAME`` /
            ``builtin:NAME``.
        name: Its label in the results (default: the file's stem).
    """

    urdf: str
    name: str


@dataclass(frozen=True)
class SweepTask:
    """One plan of a sweep.

    Attributes:
        variant_hash: SHA-256 of the scenario variant (its data and the bytes
            of the URDF file it reads), hex.
        label: The variant in words: scenario, variant name and grid values.
        values: The variant's key values: ``scenario``, ``variant`` (None
            without ``[[variants]]``) and each grid key.
        scenario: The variant (validated); ``ga.seed`` and ``ga.optimizer``
            as in its file: the seed and optimizer are the task's.
        seed: Seed of the plan.
        optimizer: Optimizer of the plan.
        urdf_hash: SHA-256 of the URDF file's bytes the variant reads, or
            None (a packaged or example-robot-data model): the URDF travels
            to the workers once per hash (:mod:`planner.sweep.engine`).
    """

    variant_hash: str
    label: str
    values: Mapping[str, Any]
    scenario: Scenario = field(repr=False)
    seed: int
    optimizer: str
    urdf_hash: str | None

    @property
    def key(self) -> str:
        """The task's identity in the results database: variant, seed and optimizer."""
        return f"{self.variant_hash[:16]}:{self.seed}:{self.optimizer}"

    def planned_scenario(self) -> Scenario:
        """The scenario ``planner plan --optimizer`` would plan: the variant, this optimizer."""
        sc = self.scenario
        if sc.ga.optimizer == self.optimizer:
            return sc
        return sc.replace(ga=dataclasses.replace(sc.ga, optimizer=self.optimizer))


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep spec (:func:`load_spec`).

    Attributes:
        scenarios: ``(reference, scenario)`` pairs, the reference as the spec gives it.
        seeds: The seeds.
        optimizers: The optimizers.
        grid: ``(dotted key, values)`` pairs.
        variants: The URDF variants (empty: each scenario's own robot).
        spec_hash: SHA-256 of the spec's content (hex): its scenarios'
            data, seeds, optimizers, grid and variants' URDF bytes.
        urdfs: The bytes of every URDF file the tasks read, by their hash,
            as they were when the spec was read (they travel to the workers).
    """

    scenarios: tuple[tuple[str, Scenario], ...]
    seeds: tuple[int, ...]
    optimizers: tuple[str, ...]
    grid: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    variants: tuple[Variant, ...] = ()
    spec_hash: str = ""
    urdfs: Mapping[str, bytes] = field(default_factory=dict, repr=False, compare=False)
    _tasks: tuple[SweepTask, ...] = field(default=(), repr=False, compare=False)

    @property
    def tasks(self) -> tuple[SweepTask, ...]:
        """Every task: scenario x grid values x variant x optimizer x seed, in that order."""
        return self._tasks


def combine(specs: Sequence[SweepSpec]) -> SweepSpec:
    """One spec whose tasks are those of ``specs``, in order (a task named twice runs once).

    For sweeps whose parts are not one cross product (an optimizer that
    applies to some scenarios only, a second budget for a few runs): one
    cluster and one database serve them all.

    Raises:
        ValueError: ``specs`` is empty.
    """
    if not specs:
        raise ValueError("combine needs at least one spec")
    parts = "".join(s.spec_hash for s in specs).encode()
    urdfs: dict[str, bytes] = {}
    for s in specs:
        urdfs.update(s.urdfs)
    return SweepSpec(
        scenarios=tuple(x for s in specs for x in s.scenarios),
        seeds=tuple(dict.fromkeys(x for s in specs for x in s.seeds)),
        optimizers=tuple(dict.fromkeys(x for s in specs for x in s.optimizers)),
        grid=tuple(x for s in specs for x in s.grid),
        variants=tuple(x for s in specs for x in s.variants),
        spec_hash=_sha(parts),
        urdfs=urdfs,
        _tasks=tuple(t for s in specs for t in s.tasks),
    )


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _urdf_file(scenario: Scenario) -> bytes | None:
    """The bytes of the URDF file the scenario reads, None for a packaged or library model."""
    ref = scenario.robot.urdf
    if ref.startswith((BUILTIN_PREFIX, ROBOT_LIBRARY_PREFIX)):
        return None
    path = scenario.urdf_path()
    try:
        return path.read_bytes()
    except OSError as exc:
        raise ScenarioError("robot.urdf", f"cannot read {path}: {exc.strerror}", ref) from exc


def _variant_hash(scenario: Scenario, urdf_hash: str | None) -> str:
    data = {"scenario": scenario.to_dict(), "urdf": urdf_hash or scenario.robot.urdf}
    return _sha(json.dumps(data, sort_keys=True, separators=(",", ":")).encode())


def _seeds(value: Any) -> tuple[int, ...]:
    if isinstance(value, Mapping):
        unknown = set(value) - {"start", "count"}
        if unknown:
            raise SweepSpecError(f"seeds.{sorted(unknown)[0]}", "unknown key (start, count)")
        start, count = value.get("start", 0), value.get("count")
        if count is None:
            raise SweepSpecError("seeds.count", "missing: how many seeds from seeds.start")
        for k, v in (("start", start), ("count", count)):
            if not isinstance(v, int) or isinstance(v, bool) or v < (0 if k == "start" else 1):
                raise SweepSpecError(f"seeds.{k}", f"must be an integer >= {int(k == 'count')}")
        return tuple(range(start, start + count))
    if not isinstance(value, list) or not value:
        raise SweepSpecError("seeds", "must be a non-empty list or {start = S, count = N}")
    for v in value:
        if not isinstance(v, int) or isinstance(v, bool) or v < 0:
            raise SweepSpecError("seeds", f"seeds are integers >= 0, got {v!r}")
    if len(set(value)) != len(value):
        raise SweepSpecError("seeds", "lists a seed twice")
    return tuple(value)


def _strings(key: str, value: Any) -> list[str]:
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise SweepSpecError(key, "must be a non-empty list of strings")
    if len(set(value)) != len(value):
        raise SweepSpecError(key, "lists an entry twice")
    return list(value)


def _path(ref: str, base: Path) -> str:
    if ref.startswith((BUILTIN_PREFIX, ROBOT_LIBRARY_PREFIX)):
        return ref
    p = Path(ref).expanduser()
    return str(p if p.is_absolute() else (base / p).resolve())


def _variants(value: Any, base: Path) -> tuple[Variant, ...]:
    if not isinstance(value, list) or not all(isinstance(v, Mapping) for v in value):
        raise SweepSpecError("variants", "must be an array of tables ([[variants]])")
    out = []
    for k, table in enumerate(value):
        unknown = set(table) - {"urdf", "name"}
        if unknown:
            raise SweepSpecError(f"variants[{k}].{sorted(unknown)[0]}", "unknown key (urdf, name)")
        ref = table.get("urdf")
        if not isinstance(ref, str) or not ref:
            raise SweepSpecError(f"variants[{k}].urdf", "missing: a URDF file")
        urdf = _path(ref, base)
        named = urdf.startswith((BUILTIN_PREFIX, ROBOT_LIBRARY_PREFIX))
        if not named and not Path(urdf).is_file():
            raise SweepSpecError(f"variants[{k}].urdf", f"no such file: {urdf}")
        name = table.get("name", Path(ref).stem if ":" not in ref else ref.split(":", 1)[1])
        if not isinstance(name, str) or not name:
            raise SweepSpecError(f"variants[{k}].name", "must be a non-empty string")
        out.append(Variant(urdf=urdf, name=name))
    names = [v.name for v in out]
    if len(set(names)) != len(names):
        raise SweepSpecError("variants", f"two variants share a name: {names}")
    return tuple(out)


def _grid(value: Any) -> tuple[tuple[str, tuple[Any, ...]], ...]:
    if not isinstance(value, Mapping):
        raise SweepSpecError("grid", "must be a table of dotted scenario keys")
    out = []
    for key, values in value.items():
        parts = key.split(".")
        if len(parts) != 2 or not all(parts):
            raise SweepSpecError(f"grid.{key}", "must be a dotted key SECTION.KEY")
        if parts[0] == "obstacles":
            raise SweepSpecError(f"grid.{key}", "obstacles are lists: give scenario files")
        if key in ("ga.seed", "ga.optimizer"):
            raise SweepSpecError(f"grid.{key}", f"set {parts[1]}s with the spec's '{parts[1]}s'")
        if key == "robot.urdf":
            raise SweepSpecError(f"grid.{key}", "give URDFs as [[variants]]")
        if not isinstance(values, list) or not values:
            raise SweepSpecError(f"grid.{key}", "must be a non-empty list of values")
        out.append((key, tuple(values)))
    return tuple(out)


def _apply(scenario: Scenario, setting: Sequence[tuple[str, Any]], urdf: str | None) -> Scenario:
    """The scenario with grid values (dotted keys) and a URDF, validated again."""
    data = scenario.to_dict()
    for key, value in setting:
        section, leaf = key.split(".")
        table = data.get(section)
        if not isinstance(table, dict):
            raise SweepSpecError(f"grid.{key}", f"'{section}' is not a scenario section")
        table[leaf] = value
    if urdf is not None:
        data["robot"]["urdf"] = urdf
    try:
        return scenario_from_dict(data, base_dir=scenario.base_dir)
    except ScenarioError as exc:
        where = f"grid.{exc.key}" if any(exc.key == k for k, _ in setting) else exc.key
        raise SweepSpecError(where, exc.reason) from exc


def _check_robot(scenario: Scenario, seen: set[tuple[Any, ...]], where: str) -> None:
    """Check each distinct robot of the sweep once, before any task runs.

    A robot the task cannot have (:func:`planner.task.problem.task_robot`: a
    malformed URDF, no end effector, an unknown locked joint, not planar for a
    planar task, no velocity limits where asked, torque-rate bounds for
    another joint count) would fail every task of its variant; its error
    names the spec key instead.  What only a plan can tell (a start in
    collision, an unreachable goal) stays the task's.
    """
    from planner.task.problem import task_robot

    c = scenario.constraints
    key = (
        str(scenario.urdf_path()),
        scenario.end_effector(),
        tuple(scenario.package_dirs()),
        tuple(sorted(scenario.locked_joints().items())),
        scenario.spatial,
        c.velocity_limits,
        c.max_torque_rate,
    )
    if key in seen:
        return
    seen.add(key)
    try:
        task_robot(scenario)
    except PlannerError as exc:
        raise SweepSpecError(where, str(exc)) from exc


def _label(ref: str, variant: Variant | None, setting: Sequence[tuple[str, Any]]) -> str:
    """Scenario file stem, variant name, and the grid keys with more than one value."""
    name = Path(ref.split(":", 1)[1] if ref.startswith(BUILTIN_PREFIX) else ref).stem
    parts = [name] + ([variant.name] if variant else []) + [f"{k}={v}" for k, v in setting]
    return " ".join(parts)


def spec_from_dict(data: Mapping[str, Any], base_dir: str | Path = ".") -> SweepSpec:
    """Build and validate a spec from plain data (parsed TOML).

    Args:
        data: The spec's keys (module docstring).
        base_dir: Folder that relative scenario and URDF paths are read from.

    Raises:
        SweepSpecError: A key is missing, unknown or invalid, or a scenario
            variant is not a valid scenario (the key is named).
    """
    base = Path(base_dir)
    if not isinstance(data, Mapping):
        raise SweepSpecError("<root>", "must be a table")
    for key in data:
        if key not in SPEC_KEYS:
            raise SweepSpecError(key, f"unknown key (valid: {', '.join(SPEC_KEYS)})")
    for key in ("scenarios", "seeds", "optimizers"):
        if key not in data:
            raise SweepSpecError(key, "missing")
    refs = _strings("scenarios", data["scenarios"])
    seeds = _seeds(data["seeds"])
    optimizers = _strings("optimizers", data["optimizers"])
    for name in optimizers:
        if name not in OPTIMIZER_NAMES:
            raise SweepSpecError(
                "optimizers", f"unknown optimizer '{name}' (valid: {', '.join(OPTIMIZER_NAMES)})"
            )
    grid = _grid(data.get("grid", {}))
    variants = _variants(data.get("variants", []), base)
    scenarios = []
    for k, ref in enumerate(refs):
        where = ref if ref.startswith(BUILTIN_PREFIX) else _path(ref, base)
        try:
            scenarios.append((ref, load_scenario(where)))
        except ScenarioError as exc:
            raise SweepSpecError(f"scenarios[{k}]", f"{ref}: {exc}") from exc
    count = len(scenarios) * len(seeds) * len(optimizers) * max(1, len(variants))
    for _, values in grid:
        count *= len(values)
    if count > MAX_TASKS:
        raise SweepSpecError("<root>", f"makes {count} tasks, more than {MAX_TASKS}")
    tasks: list[SweepTask] = []
    keys = [k for k, _ in grid]
    varied = {k for k, values in grid if len(values) > 1}
    urdfs: dict[str, bytes] = {}
    robots: set[tuple[Any, ...]] = set()
    for k, (ref, base_scenario) in enumerate(scenarios):
        for combo in itertools.product(*(values for _, values in grid)):
            setting = list(zip(keys, combo, strict=True))
            for variant in variants or (None,):
                sc = _apply(base_scenario, setting, variant.urdf if variant else None)
                try:
                    urdf = _urdf_file(sc)
                except ScenarioError as exc:
                    raise SweepSpecError(exc.key, exc.reason) from exc
                at = f"variants[{variants.index(variant)}].urdf" if variant else f"scenarios[{k}]"
                _check_robot(sc, robots, at)
                urdf_hash = None if urdf is None else _sha(urdf)
                if urdf is not None and urdf_hash is not None:
                    urdfs[urdf_hash] = urdf
                v_hash = _variant_hash(sc, urdf_hash)
                key_values: dict[str, Any] = {
                    "scenario": ref,
                    "variant": variant.name if variant else None,
                }
                key_values.update(setting)
                label = _label(ref, variant, [(k, v) for k, v in setting if k in varied])
                for optimizer in optimizers:
                    for seed in seeds:
                        tasks.append(
                            SweepTask(v_hash, label, key_values, sc, seed, optimizer, urdf_hash)
                        )
    content = {
        "variants": sorted({t.variant_hash for t in tasks}),
        "seeds": list(seeds),
        "optimizers": optimizers,
    }
    spec_hash = _sha(json.dumps(content, sort_keys=True).encode())
    return SweepSpec(
        scenarios=tuple(scenarios),
        seeds=seeds,
        optimizers=tuple(optimizers),
        grid=grid,
        variants=variants,
        spec_hash=spec_hash,
        urdfs=urdfs,
        _tasks=tuple(tasks),
    )


def load_spec(path: str | Path) -> SweepSpec:
    """Load and validate a sweep spec from a TOML file (module docstring).

    Raises:
        SweepSpecError: The file is missing or not TOML, or a key is bad.
    """
    p = Path(path)
    try:
        data = load_toml(p)
    except ValueError as exc:
        raise SweepSpecError("<file>", str(exc)) from exc
    return spec_from_dict(data, p.resolve().parent)
