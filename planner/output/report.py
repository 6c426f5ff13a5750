"""Reports of a plan: the paper's Tables 1 and 2, and result.json.

result.json (``FORMAT``, version ``FORMAT_VERSION``) holds the scenario, the
seed, the genes by name, every index, the dense verification, the trajectory
(durations and polynomial coefficients, enough to replay it without the
optimizer) and the per-generation history.  The indices, the verification,
the key states and the trajectory are those of the plan's
:attr:`~planner.planning.Plan.trajectory`: the retimed one when the
scenario's ``trajectory.retime`` made it the plan, and then a ``"retiming"``
block (:class:`~planner.planning.Retiming`) says so.  Timings are kept
apart, in timing.json (:func:`timing_dict`), so that the same scenario and
seed give a byte-identical result.json.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, NamedTuple

import numpy as np

from planner.files import write_atomic
from planner.planning import Plan, Retiming
from planner.task.objective import Evaluation
from planner.task.problem import Problem, build_problem
from planner.task.smoothness import torque_smoothness
from planner.task.trajectory import Trajectory
from planner.task.verification import violations

if TYPE_CHECKING:
    from planner.task.feasibility import Feasibility

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "KeyStates",
    "check_dict",
    "format_tables",
    "indices_dict",
    "infeasible_dict",
    "key_states",
    "plan_key_states",
    "result_dict",
    "result_text",
    "retiming_text",
    "timing_dict",
    "trajectory_key_states",
    "write_json",
]

FORMAT = "planner.result"
FORMAT_VERSION = 1


class KeyStates(NamedTuple):
    """Angles and torques at the paper's key instants.

    Attributes:
        labels: ``"t=0"``, ``"via 1"``, ..., ``"final"``.
        times: Their times [s].
        q: ``(K, n)`` joint angles [rad].
        tau: ``(K, n)`` joint torques [N·m].
        max_abs_q: ``(n,)`` peak |theta| over the densely sampled motion [rad].
        max_abs_tau: ``(n,)`` peak |tau| over the densely sampled motion [N·m].
        max_abs_tau_rate: ``(n,)`` peak |dtau/dt| inside the segments [N·m/s]
            (:func:`planner.task.smoothness.torque_smoothness`).
        max_abs_tau_jump: ``(n,)`` largest torque step at a knot [N·m]: zero
            (to rounding) for the paper's family, TOPP-RA's switches for a
            retimed plan.
    """

    labels: tuple[str, ...]
    times: np.ndarray
    q: np.ndarray
    tau: np.ndarray
    max_abs_q: np.ndarray
    max_abs_tau: np.ndarray
    max_abs_tau_rate: np.ndarray
    max_abs_tau_jump: np.ndarray


def key_states(problem: Problem, genes: np.ndarray) -> KeyStates:
    """Table 1's states of the genes' trajectory: start, each via point, goal, and dense maxima."""
    traj = problem.trajectory(genes)
    ends = np.concatenate([[0.0], np.cumsum(traj.durations[0])])
    k = problem.scenario.trajectory.samples_per_segment * problem.scenario.trajectory.verify_factor
    return trajectory_key_states(problem, traj, ends, k)


def plan_key_states(plan: Plan, problem: Problem | None = None) -> KeyStates:
    """Table 1's states of a plan's :attr:`~planner.planning.Plan.trajectory` (retimed or not).

    At :attr:`~planner.planning.Plan.key_times`, the dense maxima at
    :attr:`~planner.planning.Plan.dense_samples_per_segment`; for a plan
    that was not retimed, :func:`key_states` of its genes.
    """
    problem = build_problem(plan.scenario) if problem is None else problem
    return trajectory_key_states(
        problem, plan.trajectory, plan.key_times, plan.dense_samples_per_segment
    )


def trajectory_key_states(
    problem: Problem, trajectory: Trajectory, times: np.ndarray, samples_per_segment: int
) -> KeyStates:
    """Table 1's states of any trajectory of the problem's arm.

    Args:
        problem: The built problem.
        trajectory: The motion (batch of 1).
        times: ``(m + 2,)`` its start, via point and final times [s].
        samples_per_segment: Density of the maxima over the motion.
    """
    m = len(times) - 2
    labels = ("t=0", *(f"via {k + 1}" if m > 1 else "via" for k in range(m)), "final")
    s = trajectory.at(times)
    tau = problem.dynamics.torques(s.q[0], s.qd[0], s.qdd[0])
    dense = trajectory.sample(samples_per_segment)
    dense_tau = problem.dynamics.torques(dense.q[0], dense.qd[0], dense.qdd[0])
    smooth = torque_smoothness(problem, trajectory, samples_per_segment)
    return KeyStates(
        labels=labels,
        times=times,
        q=s.q[0],
        tau=tau,
        max_abs_q=np.abs(dense.q[0]).max(axis=0),
        max_abs_tau=np.abs(dense_tau).max(axis=0),
        max_abs_tau_rate=smooth.max_abs_rate,
        max_abs_tau_jump=smooth.max_abs_jump,
    )


def _row(label: str, values: np.ndarray, width: int = 10) -> str:
    return f"  {label:<22}" + "".join(f"{v:>{width}.3f}" for v in values)


def table2_rows(plan: Plan, ks: KeyStates) -> list[tuple[str, str]]:
    """The paper's Table 2: ``(quantity, value)`` rows, values to three decimals.

    The paper's six rows, then the largest torque rate and torque step of
    any joint (:class:`KeyStates`), then, for a retimed plan, its duration
    before the retiming.

    Args:
        plan: The plan.
        ks: Its key states (:func:`plan_key_states`).
    """
    e = plan.evaluation
    times = ks.times
    rows = [
        ("path traveling time [s]", f"{e.t_total:.3f}"),
        ("total joints moving distance [rad]", f"{e.f_theta:.3f}"),
        ("path length [m]", f"{e.f_traj:.3f}"),
        ("intermediate time [s]", ", ".join(f"{t:.3f}" for t in times[1:-1])),
        ("torque excess f_torque [N·m]", f"{e.f_torque:.3f}"),
        ("F_penalty", f"{e.penalty:.3f}"),
        ("max torque rate [N·m/s]", f"{float(ks.max_abs_tau_rate.max()):.3f}"),
        ("max torque step at a knot [N·m]", f"{float(ks.max_abs_tau_jump.max()):.3f}"),
    ]
    r = plan.retiming
    if r is not None and r.retimed:
        rows.append((f"retimed ({r.method}) from time [s]", f"{r.original_duration:.3f}"))
    return rows


def format_tables(plan: Plan) -> str:
    """The paper's Table 1 and Table 2 for a plan, as text."""
    problem = build_problem(plan.scenario)
    ks = plan_key_states(plan, problem)
    n = problem.robot.nq
    head = "  " + " " * 22 + "".join(f"{'joint' + str(i + 1):>10}" for i in range(n))
    lines = ["Table 1: joint angles and torques", head, " joint angle [rad]"]
    for label, t, q in zip(ks.labels, ks.times, ks.q, strict=True):
        lines.append(_row(f"{label} (t={t:.3f} s)", q))
    lines.append(_row("maximum |angle|", ks.max_abs_q))
    lines.append(" joint torque [N·m]")
    for label, t, tau in zip(ks.labels, ks.times, ks.tau, strict=True):
        lines.append(_row(f"{label} (t={t:.3f} s)", tau))
    lines.append(_row("maximum |torque|", ks.max_abs_tau))
    lines.append(_row("torque limit", problem.robot.torque_limits))
    lines.append(_row("max |rate| [N·m/s]", ks.max_abs_tau_rate))
    lines += ["", "Table 2: values of the plan"]
    lines += [f"  {label:<36}{value:>10}" for label, value in table2_rows(plan, ks)]
    v = plan.verification
    verdict = "PASSED" if v.passed else "FAILED"
    lines += [
        "",
        f"Dense verification ({v.n_samples} samples, {v.samples_per_segment} per segment): "
        f"{verdict}",
        f"  certified collision-free (continuous time): {v.collision_free} "
        f"(clearance >= {v.clearance_lower_bound:.4f} m); within torque limits: "
        f"{v.within_torque_limits}; within joint limits: {v.within_joint_limits}",
        "  min clearance per obstacle [m]: " + ", ".join(f"{c:.4f}" for c in v.min_clearance),
    ]
    if v.min_self_clearance is not None:
        lines.append(f"  min self-collision clearance [m]: {v.min_self_clearance:.4f}")
    if v.first_contact is not None:
        c = v.first_contact
        lines.append(f"  first contact: link {c.link} with {c.what} at t={c.time:.3f} s")
    if v.worst_torque is not None:
        w = v.worst_torque
        lines.append(
            f"  worst torque: joint {w.joint} {w.torque:.3f} N·m (limit {w.limit:g}) "
            f"at t={w.time:.3f} s"
        )
    if v.rate_checked:
        bound = problem.torque_rate_limits
        assert bound is not None
        lines.append(
            f"  within max_torque_rate ({', '.join(f'{b:g}' for b in bound)} N·m/s, "
            f"no torque steps): {v.within_torque_rate}"
        )
    return "\n".join(lines)


def retiming_text(r: Retiming) -> str:
    """What the retiming did, in one line."""
    head = f"Retiming ({r.method}): "
    if r.retimed:
        bounded = ""
        if r.time_law is not None:
            bounded = (
                f"; within max_torque_rate: the {r.time_law} time law, largest rate "
                f"{r.max_torque_rate:.1f} N·m/s, TOPP-RA's own {r.time_optimal_duration:.3f} s"
            )
        refined = ""
        if r.refinement == "refined":
            refined = (
                f"; path refined ({r.refine_evaluations} candidates): F_penalty "
                f"{r.unrefined_penalty:.3f} unmoved"
            )
        elif r.refinement == "kept":
            refined = f"; path not refined: {r.refine_reason}"
        return (
            head + f"retimed, T {r.original_duration:.3f} -> {r.duration:.3f} s, F_penalty "
            f"{r.original_penalty:.3f} -> {r.penalty:.3f} (margin {r.margin:g}, "
            f"{r.segments} segments{bounded}){refined}"
        )
    return head + f"{r.status}; the search's plan is kept: {r.reason}"


#: The fields of a :class:`~planner.planning.Retiming` set only under a torque-rate bound.
RATE_BOUND_FIELDS = (
    "max_torque_rate",
    "time_law",
    "rate_window",
    "speed_scale",
    "time_optimal_duration",
)

#: The fields of a :class:`~planner.planning.Retiming` set only with ``trajectory.refine_paths``.
REFINE_FIELDS = (
    "refinement",
    "refine_reason",
    "refine_evaluations",
    "unrefined_penalty",
    "refined_penalty",
)


def _jsonable(value: Any) -> Any:
    """Plain JSON data; non-finite floats become None."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    return value


#: The indices of an :class:`~planner.task.objective.Evaluation` stored in result.json.
INDEX_FIELDS = (
    "t_total",
    "f_theta",
    "f_traj",
    "f_torque",
    "penalty",
    "fitness",
    "collision_free",
    "reachable",
    "within_joint_limits",
    "max_abs_torque",
    "min_clearance",
)


def indices_dict(evaluation: Evaluation) -> dict[str, Any]:
    """The ``"indices"`` section of result.json for one evaluation."""
    return {k: getattr(evaluation, k) for k in INDEX_FIELDS}


def result_dict(plan: Plan) -> dict[str, Any]:
    """Everything about a plan, as JSON-ready data."""
    problem = build_problem(plan.scenario)
    traj = plan.trajectory
    ks = plan_key_states(plan, problem)
    e = plan.evaluation
    indices = indices_dict(e)
    v = plan.verification
    verification = _jsonable(v)
    verification["passed"] = v.passed
    verification["violations"] = violations(v)
    if v.worst_torque is not None:
        verification["worst_torque"]["excess"] = v.worst_torque.excess
    if not v.rate_checked:  # no torque-rate bound: result.json as it always was
        for key in ("rate_checked", "within_torque_rate", "worst_rate"):
            del verification[key]
    retiming: dict[str, Any] = {}
    if plan.retiming is not None:
        retiming["retiming"] = _jsonable(plan.retiming)
        del retiming["retiming"]["seconds"]  # a wall time: timing.json's
        if not v.rate_checked:  # no torque-rate bound: the block as it always was
            for key in RATE_BOUND_FIELDS:
                del retiming["retiming"][key]
        if not plan.scenario.trajectory.refine_paths:  # no refinement: likewise
            for key in REFINE_FIELDS:
                del retiming["retiming"][key]
    return _jsonable(
        {
            **_header(problem),
            "seed": plan.seed,
            "feasible": plan.feasible,
            "genes": e.genes,
            "indices": indices,
            "verification": verification,
            "key_states": {
                "labels": list(ks.labels),
                "times": ks.times,
                "q": ks.q,
                "tau": ks.tau,
                "max_abs_q": ks.max_abs_q,
                "max_abs_tau": ks.max_abs_tau,
                "max_abs_tau_rate": ks.max_abs_tau_rate,
                "max_abs_tau_jump": ks.max_abs_tau_jump,
            },
            "trajectory": {
                "joint_names": list(problem.robot.joint_names),
                "q_start": problem.q_start,
                "durations": traj.durations[0],
                "coefficients": traj.coefficients[0],
            },
            **retiming,
            "evaluations": plan.evaluations,
            "candidate_rank": plan.candidate_rank,
            "history": [dataclasses.asdict(h) for h in plan.history],
        }
    )


def _header(problem: Problem) -> dict[str, Any]:
    """What every file of a run starts with: format, versions, the scenario, its URDF."""
    from planner import __version__

    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "planner_version": __version__,
        "scenario": problem.scenario.to_dict(),
        "scenario_base_dir": problem.scenario.base_dir,
        "urdf_path": str(Path(problem.robot.urdf_path).resolve()),
    }


def infeasible_dict(problem: Problem, feasibility: Feasibility, seed: int) -> dict[str, Any]:
    """result.json of a ``planner plan`` that the check stopped: no plan exists.

    The header of :func:`result_dict`, ``"feasible": false``, ``"status":
    "infeasible"`` and the check's answer (``"check"``: its words and
    certificate); no trajectory.
    """
    data = _header(problem)
    data.update(
        {
            "seed": seed,
            "feasible": False,
            "status": "infeasible",
            "check": feasibility.to_dict(),
        }
    )
    return _jsonable(data)


def check_dict(problem: Problem, feasibility: Feasibility) -> dict[str, Any]:
    """check.json of ``planner check``: the header, the answer, and the search's plan if any."""
    data = _header(problem)
    data["format"] = FORMAT + ".check"
    data.update(feasibility.to_dict())
    data["certificate_seconds"] = feasibility.seconds
    p = feasibility.plan
    if p is not None:
        data["plan"] = {
            "seed": p.seed,
            "feasible": p.feasible,
            "penalty": p.evaluation.penalty,
            "violations": violations(p.verification),
            "search_seconds": p.search_seconds,
        }
    return _jsonable(data)


def timing_dict(plan: Plan) -> dict[str, Any]:
    """The run's timings (timing.json), kept apart from the reproducible result."""
    data: dict[str, Any] = {"format": FORMAT + ".timing", "search_seconds": plan.search_seconds}
    if plan.retiming is not None:
        data["retime_seconds"] = plan.retiming.seconds
    return _jsonable(data)


def result_text(data: dict[str, Any]) -> str:
    """JSON text as result.json holds it (what :func:`write_json` writes, byte for byte)."""
    return json.dumps(data, indent=2, allow_nan=False) + "\n"


def write_json(data: dict[str, Any], path: str | Path) -> Path:
    """Write JSON atomically (temporary file in the same folder, then rename)."""

    def dump(f: IO[Any]) -> None:
        f.write(result_text(data))

    return write_atomic(path, dump)
