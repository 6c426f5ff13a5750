"""Reading a result.json back for replay.

:func:`load_result` checks a result file written by ``planner plan`` (format
``"planner.result"``, see :mod:`planner.output.report`) and rebuilds what a viewer
needs without running the optimizer again: the scenario, the URDF, and the
joint trajectory from its stored durations and polynomial coefficients.

Example:
    >>> from planner.output.replay import load_result
    >>> res = load_result("planner-out/result.json")  # doctest: +SKIP
    >>> res.trajectory.at([0.0, res.duration]).q  # doctest: +SKIP
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from planner.exceptions import PlannerError, ResultError
from planner.output.report import FORMAT, FORMAT_VERSION
from planner.task.scenario import Scenario, scenario_from_dict
from planner.task.trajectory import Trajectory

if TYPE_CHECKING:
    from planner.model.robot import Robot

__all__ = ["LoadedResult", "load_result", "replay_data", "result_from_dict"]

_N_COEFFS = 6  # power-basis coefficients per joint and segment (quintic)


@dataclass(frozen=True, eq=False)
class LoadedResult:
    """A result file, checked and rebuilt.

    Attributes:
        source: Where it was read from (a file path, or ``"<dict>"``).
        data: The raw JSON data.
        scenario: The scenario the plan was made for.
        urdf_path: The robot's URDF: the path recorded in the result if that
            file exists, else the scenario's URDF reference resolved here.
        genes: Genes by name (θ at the via points [rad], θ̇ [rad/s], segment
            times [s], θg [rad]); empty if the result has none.
        joint_names: Names of the joints, base to tip.
        q_start: ``(n,)`` start configuration [rad].
        trajectory: The joint trajectory, a batch of one.
        feasible: Whether the plan passed the dense verification (``None`` if
            the result does not say).
        retimed_via_times: A retimed plan's via-point times [s] (its
            ``"retiming"`` block's), or None: the segment ends are the via
            points.
    """

    source: str
    data: dict[str, Any]
    scenario: Scenario
    urdf_path: Path
    genes: dict[str, float]
    joint_names: tuple[str, ...]
    q_start: np.ndarray
    trajectory: Trajectory
    feasible: bool | None
    retimed_via_times: np.ndarray | None = None

    @property
    def duration(self) -> float:
        """Total travel time [s]."""
        return float(self.trajectory.total_time[0])

    @property
    def segment_ends(self) -> np.ndarray:
        """``(S + 1,)`` times of the start, each via point and the goal [s]."""
        return np.concatenate([[0.0], np.cumsum(self.trajectory.durations[0])])

    @property
    def via_times(self) -> np.ndarray:
        """``(m,)`` times at which the arm passes the via points [s].

        The ends of the trajectory's segments but the last; for a retimed
        plan (one segment per TOPP-RA grid interval), the times its
        ``"retiming"`` block records.
        """
        if self.retimed_via_times is not None:
            return self.retimed_via_times
        return self.segment_ends[1:-1]

    @property
    def spatial(self) -> bool:
        """The plan is for a spatial task (an arm among solids), not a planar one."""
        return self.scenario.spatial

    def robot(self) -> Robot:
        """The robot of the plan, loaded from :attr:`urdf_path`.

        As :func:`planner.task.problem.load_robot` loads the scenario's robot:
        the scenario's end-effector frame (:meth:`Scenario.end_effector
        <planner.task.scenario.Scenario.end_effector>`), its ``package://``
        mesh folders and its locked joints, resolved the same way; only the
        URDF file is the result's (the recorded one when it still exists).

        Raises:
            ResultError: The URDF does not match the trajectory (another
                number of joints).
            ModelError: The URDF is unusable.
            FrameNotFound: It has no end-effector frame of that name.
        """
        from planner.model.robot import Robot

        sc = self.scenario
        robot = Robot.from_urdf(
            self.urdf_path, sc.end_effector(), sc.package_dirs(), sc.locked_joints()
        )
        if robot.nq != self.q_start.shape[0]:
            raise ResultError(
                self.source,
                f"the trajectory has {self.q_start.shape[0]} joints but "
                f"'{self.urdf_path}' has {robot.nq}",
            )
        return robot


def _array(source: str, key: str, value: Any, ndim: int) -> np.ndarray:
    """A finite float array of ``ndim`` dimensions, or a :class:`ResultError`."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ResultError(source, f"'{key}' is not an array of numbers") from exc
    if arr.ndim != ndim:
        raise ResultError(source, f"'{key}' must be a {ndim}-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ResultError(source, f"'{key}' holds non-finite numbers")
    return arr


def _section(source: str, data: Mapping[str, Any], key: str) -> Mapping[str, Any]:
    value = data.get(key)
    if not isinstance(value, Mapping):
        what = "missing" if value is None else f"a {type(value).__name__}, not an object"
        raise ResultError(source, f"'{key}' is {what}")
    return value


def result_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> LoadedResult:
    """Check result data (parsed result.json) and rebuild its trajectory.

    Args:
        data: The parsed JSON.
        source: Name used in error messages (usually the file path).

    Returns:
        The checked result.

    Raises:
        ResultError: Not a planner result, a newer format version, a bad
            scenario, an inconsistent trajectory, or no URDF file to be found.
    """
    if not isinstance(data, Mapping):
        raise ResultError(source, "is not a JSON object")
    fmt = data.get("format")
    if fmt != FORMAT:
        raise ResultError(source, f"'format' is {fmt!r}, expected {FORMAT!r}")
    version = data.get("format_version")
    if isinstance(version, bool) or not isinstance(version, int):
        raise ResultError(source, f"'format_version' must be an integer, got {version!r}")
    if version > FORMAT_VERSION:
        raise ResultError(
            source,
            f"format_version {version} is newer than this planner reads ({FORMAT_VERSION}); "
            "upgrade the planner",
        )
    if version < 1:
        raise ResultError(source, f"'format_version' {version} is not valid")
    if data.get("status") == "infeasible":
        check = data.get("check")
        words = check.get("words") if isinstance(check, Mapping) else None
        raise ResultError(
            source,
            "holds no plan: the feasibility check proved that none exists"
            + (f" ({words})" if isinstance(words, str) else ""),
        )

    base_dir = data.get("scenario_base_dir")
    if base_dir is not None and not isinstance(base_dir, str):
        raise ResultError(source, "'scenario_base_dir' must be a string or null")
    try:
        scenario = scenario_from_dict(_section(source, data, "scenario"), base_dir=base_dir)
    except PlannerError as exc:
        if isinstance(exc, ResultError):
            raise
        raise ResultError(source, f"bad scenario: {exc}") from exc

    traj = _section(source, data, "trajectory")
    indices = data.get("indices")
    if isinstance(indices, Mapping) and indices.get("reachable") is False:
        raise ResultError(
            source,
            "the plan's goal orientation theta_g is out of reach: there is no motion to replay",
        )
    q_start = _array(source, "trajectory.q_start", traj.get("q_start"), 1)
    durations = _array(source, "trajectory.durations", traj.get("durations"), 1)
    coeffs = _array(source, "trajectory.coefficients", traj.get("coefficients"), 3)
    n, s = q_start.shape[0], durations.shape[0]
    if n < 1 or s < 1:
        raise ResultError(source, "the trajectory has no joints or no segments")
    if coeffs.shape != (s, n, _N_COEFFS):
        raise ResultError(
            source,
            f"'trajectory.coefficients' has shape {coeffs.shape}, expected {(s, n, _N_COEFFS)} "
            "(segments, joints, coefficients)",
        )
    if np.any(durations <= 0):
        raise ResultError(source, "'trajectory.durations' must all be > 0 s")
    if not np.allclose(coeffs[0, :, 0], q_start, atol=1e-9):
        raise ResultError(source, "the first segment does not start at 'trajectory.q_start'")
    names = traj.get("joint_names", [f"joint{i + 1}" for i in range(n)])
    if not (
        isinstance(names, list) and len(names) == n and all(isinstance(x, str) for x in names)
    ):
        raise ResultError(source, f"'trajectory.joint_names' must be a list of {n} strings")

    genes_raw = data.get("genes", {})
    if not isinstance(genes_raw, Mapping) or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in genes_raw.values()
    ):
        raise ResultError(source, "'genes' must map gene names to numbers")
    genes = {str(k): float(v) for k, v in genes_raw.items()}

    via_times = _retimed_via_times(source, data, float(durations.sum()))
    urdf_path = _find_urdf(source, data, scenario)
    feasible = data.get("feasible")
    return LoadedResult(
        source=source,
        data=dict(data),
        scenario=scenario,
        urdf_path=urdf_path,
        genes=genes,
        joint_names=tuple(names),
        q_start=q_start,
        trajectory=Trajectory(coefficients=coeffs[None], durations=durations[None]),
        feasible=bool(feasible) if isinstance(feasible, bool) else None,
        retimed_via_times=via_times,
    )


def _retimed_via_times(source: str, data: Mapping[str, Any], duration: float) -> np.ndarray | None:
    """The via-point times of a retimed plan's ``"retiming"`` block, checked; else None."""
    block = data.get("retiming")
    if block is None:
        return None
    if not isinstance(block, Mapping):
        raise ResultError(source, "'retiming' must be an object")
    if block.get("status") != "retimed":  # the trajectory is the search's
        return None
    times = _array(source, "retiming.via_times", block.get("via_times"), 1)
    if not ((times > 0).all() and (times < duration).all() and (np.diff(times) > 0).all()):
        raise ResultError(source, f"'retiming.via_times' must increase within (0, {duration:g}) s")
    return times


def _find_urdf(source: str, data: Mapping[str, Any], scenario: Scenario) -> Path:
    """The recorded URDF if it exists, else the scenario's reference resolved now."""
    recorded = data.get("urdf_path")
    if recorded is not None and not isinstance(recorded, str):
        raise ResultError(source, "'urdf_path' must be a string")
    candidates = []
    if recorded:
        candidates.append(Path(recorded))
    candidates.append(scenario.urdf_path())
    for path in candidates:
        if path.is_file():
            return path
    tried = ", ".join(f"'{p}'" for p in dict.fromkeys(str(c) for c in candidates))
    raise ResultError(source, f"robot URDF not found (looked for {tried})")


def load_result(path: str | Path) -> LoadedResult:
    """Read and check a result.json written by ``planner plan``.

    Args:
        path: The result file.

    Returns:
        The checked result, with its trajectory rebuilt.

    Raises:
        ResultError: The file cannot be read, is not (complete) JSON, or is not
            a valid planner result (see :func:`result_from_dict`).
    """
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text("utf-8")
    except OSError as exc:
        raise ResultError(source, f"cannot be read: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise ResultError(source, "is not UTF-8 text") from exc
    try:
        data = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        end = text.rstrip()
        hint = " (truncated?)" if not end.endswith("}") or exc.pos >= len(end) else ""
        raise ResultError(
            source, f"is not valid JSON{hint}: {exc.msg} at line {exc.lineno} column {exc.colno}"
        ) from exc
    except ValueError as exc:
        raise ResultError(source, str(exc)) from exc
    return result_from_dict(data, source)


def _reject_constant(name: str) -> float:
    """JSON has no NaN/Infinity; result files never hold them."""
    raise ValueError(f"holds the non-JSON constant {name}")


def replay_data(scenario: Scenario, genes: np.ndarray) -> dict[str, Any]:
    """Minimal result data for any genes, e.g. a hand-made or reconstructed plan.

    Holds what :func:`result_from_dict` needs (format, scenario, URDF, genes,
    trajectory) and the evaluation's indices; write it with
    :func:`planner.output.report.write_json` to replay it.  No search is run and the
    plan need not be feasible.

    Args:
        scenario: The scenario.
        genes: ``(size,)`` genes in chromosome order (see :func:`planner.evaluate`).

    Returns:
        JSON-ready data in the result.json layout.

    Raises:
        GeneError: Wrong number of genes or impossible values.
    """
    from planner import __version__
    from planner.output.report import indices_dict
    from planner.task.objective import evaluate
    from planner.task.problem import build_problem

    problem = build_problem(scenario)
    g = problem.chromosome.check(np.asarray(genes, dtype=float))[0]
    traj = problem.trajectory(g)
    e = evaluate(scenario, g)
    indices = indices_dict(e)
    data = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "planner_version": __version__,
        "scenario": scenario.to_dict(),
        "scenario_base_dir": scenario.base_dir,
        "urdf_path": str(Path(problem.robot.urdf_path).resolve()),
        "feasible": None,
        "genes": dict(zip(problem.chromosome.names, g.tolist(), strict=True)),
        "reachable": bool(e.reachable),
        "indices": indices,
        "trajectory": {
            "joint_names": list(problem.robot.joint_names),
            "q_start": problem.q_start,
            "durations": traj.durations[0],
            "coefficients": traj.coefficients[0],
        },
    }
    return json.loads(json.dumps(data, default=_plain))


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON data: {type(value).__name__}")
