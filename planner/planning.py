"""Planning: build the problem, run the optimizer, verify, retime, report.

:func:`plan` is the package's main entry point.  After the search, the hall of
fame (the best distinct feasible individuals) is re-checked densely, best
first, and the first that passes is the plan; when none passes, the best one
is reported with its failed verification.  With ``trajectory.retime =
"toppra"`` the plan's path is then retimed time-optimally
(:func:`planner.task.retiming.retime`) and verified again; the retimed
trajectory becomes the plan when it passes and its F_penalty is not worse
(:class:`Retiming` records what happened).

In Jupyter a :class:`Plan` shows itself: its HTML repr is the paper's Table 2
with the verification's verdict, and :meth:`Plan.show` embeds the
self-contained meshcat replay in the cell.
"""

from __future__ import annotations

import html
import importlib.util
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from planner.exceptions import ScenarioError
from planner.search import GenerationStats, make_optimizer
from planner.task.objective import Evaluation, evaluate, evaluate_plan_trajectory
from planner.task.problem import Problem, build_problem
from planner.task.scenario import Scenario
from planner.task.trajectory import Trajectory
from planner.task.verification import Verification, verify, verify_trajectory, violations

if TYPE_CHECKING:
    from IPython.display import HTML

__all__ = ["Plan", "Retiming", "check_retime_method", "matching_density", "plan"]

#: :attr:`Retiming.status` values.
RETIMING_STATUSES = ("retimed", "rejected", "failed", "skipped")

#: :attr:`Retiming.refinement` values (None: no refinement).
REFINEMENT_STATUSES = ("refined", "kept")

#: Height of :meth:`Plan.show`'s frame: default and accepted range [px].
SHOW_HEIGHT = 480
SHOW_HEIGHT_RANGE = (120, 4000)

_TABLE_STYLE = "border-collapse:collapse;margin:0.2em 0;font-variant-numeric:tabular-nums"
_CELL = "padding:2px 10px;border-bottom:1px solid #d8dbe0"


def matching_density(scenario: Scenario, trajectory: Trajectory, per_plan_segment: int) -> int:
    """Samples per segment of ``trajectory`` that sample it as densely as a plan is sampled.

    A plan of the scenario's family has ``via_points + 1`` segments; at
    ``per_plan_segment`` samples each it has ``per_plan_segment (via_points +
    1) + 1`` samples.  The answer gives ``trajectory`` at least as many
    (a retimed plan has one segment per TOPP-RA grid interval), and is
    ``per_plan_segment`` itself for a trajectory of the plan's segment count.

    Args:
        scenario: The scenario (its ``trajectory.via_points``).
        trajectory: The trajectory to sample (batch of 1).
        per_plan_segment: Samples per segment of a plan of the family (>= 1).
    """
    plan_segments = scenario.trajectory.via_points + 1
    segments = int(trajectory.durations.shape[1])
    return max(1, -(-int(per_plan_segment) * plan_segments // segments))


@dataclass(frozen=True)
class Retiming:
    """What ``trajectory.retime`` made of a plan (:func:`plan`).

    Attributes:
        method: The scenario's ``trajectory.retime`` (``"toppra"``).
        status: ``"retimed"``: the retimed trajectory is the plan;
            ``"rejected"``: it was made but failed the dense verification or
            scored a higher F_penalty, and the search's trajectory stays the
            plan; ``"failed"``: no retiming within the limits
            (:class:`~planner.task.retiming.RetimeError`); ``"skipped"``:
            nothing to retime (the plan's goal is out of reach).
        reason: Why it is not the plan (empty when ``"retimed"``).
        original_duration: The search's plan's duration [s].
        original_penalty: Its F_penalty at the search's density.
        duration: The retimed duration [s] (None: no retiming).
        penalty: The retimed trajectory's F_penalty, sampled at least as
            densely as the plan (:func:`matching_density`); None: no retiming.
        verified: The retimed trajectory passed the dense verification.
        margin: The torque and speed margin that held, a fraction of the
            limits (the last one tried when ``"failed"``; None when skipped).
        grid_points: TOPP-RA's grid points (0: no retiming).
        segments: Segments of the retimed trajectory (0: no retiming).
        max_torque_ratio: Largest |τ_i| / τ_i,max at the retiming's own check
            samples (None: no retiming).
        via_times: When the retimed motion passes the plan's via points [s].
        toppra_status: toppra's return code, or why the retiming failed.
        seconds: Wall time of the retiming, its verification and evaluation [s].
        max_torque_rate: Under ``constraints.max_torque_rate``: the retimed
            motion's largest |dτ_i/dt| at the retiming's check [N·m/s]
            (None without a bound, or no retiming); the next four likewise.
        time_law: ``"smoothed"`` (TOPP-RA's, smoothed over ``rate_window``)
            or ``"plan"`` (the plan's own, scaled): :class:`~planner.task.retiming.Retimed`.
        rate_window: The smoothing window, in TOPP-RA's time [s].
        speed_scale: The speed scale λ the time law runs at.
        time_optimal_duration: TOPP-RA's own duration, whose torques step [s].
        refinement: With ``trajectory.refine_paths``: ``"refined"`` (the
            moved path's retiming is the plan: :attr:`penalty`,
            :attr:`duration` and the rest are its) or ``"kept"`` (the
            unmoved path's is, :attr:`refine_reason` says why); None: no
            refinement (not asked, or the unmoved retiming was not the plan).
        refine_reason: Why the moved path is not the plan (empty when refined).
        refine_evaluations: Moved candidate paths the refinement estimated.
        unrefined_penalty: The unmoved path's retimed F_penalty.
        refined_penalty: The moved path's retimed F_penalty (None: not retimed).
    """

    method: str
    status: str
    reason: str
    original_duration: float
    original_penalty: float
    duration: float | None = None
    penalty: float | None = None
    verified: bool = False
    margin: float | None = None
    grid_points: int = 0
    segments: int = 0
    max_torque_ratio: float | None = None
    via_times: tuple[float, ...] = ()
    toppra_status: str = ""
    seconds: float = 0.0
    max_torque_rate: float | None = None
    time_law: str | None = None
    rate_window: float | None = None
    speed_scale: float | None = None
    time_optimal_duration: float | None = None
    refinement: str | None = None
    refine_reason: str = ""
    refine_evaluations: int = 0
    unrefined_penalty: float | None = None
    refined_penalty: float | None = None

    def __post_init__(self) -> None:
        if self.refinement not in (None, *REFINEMENT_STATUSES):
            raise ValueError(
                f"Retiming.refinement must be None or one of {', '.join(REFINEMENT_STATUSES)}, "
                f"got {self.refinement!r}"
            )
        if self.status not in RETIMING_STATUSES:
            raise ValueError(
                f"Retiming.status must be one of {', '.join(RETIMING_STATUSES)}, "
                f"got {self.status!r}"
            )

    @property
    def retimed(self) -> bool:
        """The retimed trajectory is the plan."""
        return self.status == "retimed"


@dataclass(frozen=True, eq=False)
class Plan:
    """A planned motion.

    In Jupyter it displays as the paper's Table 2 and the dense verification's
    verdict; :meth:`show` replays it in the cell.

    Attributes:
        scenario: The scenario planned for.
        seed: The GA seed used.
        genes: ``(size,)`` the chosen individual's genes (the search's, also
            when the plan was retimed).
        evaluation: The indices of the plan's :attr:`trajectory`: the genes'
            at the search's density, a retimed one sampled at least as
            densely (:func:`matching_density`).
        verification: The dense re-check of :attr:`trajectory`.
        history: GA progress, one entry per generation.
        evaluations: Chromosomes evaluated by the GA.
        candidate_rank: Rank (0 = best) in the hall of fame of the chosen individual.
        search_seconds: Wall time of the GA and the verification [s] (the
            retiming's is :attr:`Retiming.seconds`).
        trajectory: The motion that is the plan (batch of 1): the genes'
            trajectory, or the retimed one.  Left out (None), the genes'.
        retiming: What ``trajectory.retime`` did, or None (``"none"``).
    """

    scenario: Scenario
    seed: int
    genes: np.ndarray
    evaluation: Evaluation
    verification: Verification
    history: tuple[GenerationStats, ...]
    evaluations: int
    candidate_rank: int
    search_seconds: float
    trajectory: Trajectory = None  # type: ignore[assignment]  # None: the genes', set below
    retiming: Retiming | None = None

    def __post_init__(self) -> None:
        if self.trajectory is None:
            genes_trajectory = build_problem(self.scenario).trajectory(self.genes)
            object.__setattr__(self, "trajectory", genes_trajectory)

    @property
    def feasible(self) -> bool:
        """The plan passed the dense verification."""
        return self.verification.passed and self.evaluation.feasible

    @property
    def retimed(self) -> bool:
        """The plan is the retimed trajectory (``trajectory.retime``), not the genes'."""
        return self.retiming is not None and self.retiming.retimed

    @property
    def key_times(self) -> np.ndarray:
        """``(m + 2,)`` when the plan starts, passes each via point, and ends [s]."""
        ends = np.concatenate([[0.0], np.cumsum(self.trajectory.durations[0])])
        if not self.retimed:
            return ends
        assert self.retiming is not None
        return np.concatenate([[0.0], self.retiming.via_times, ends[-1:]])

    @property
    def dense_samples_per_segment(self) -> int:
        """Samples per segment of :attr:`trajectory` at the verification's density.

        ``trajectory.samples_per_segment`` x ``verify_factor`` for the genes'
        trajectory; a retimed one gets at least as many samples in all
        (:func:`matching_density`).
        """
        spec = self.scenario.trajectory
        k = spec.samples_per_segment * spec.verify_factor
        return matching_density(self.scenario, self.trajectory, k)

    def table2(self) -> list[tuple[str, str]]:
        """The paper's Table 2 for this plan: ``(quantity, value)`` rows, as in the report.

        The values are those of :func:`planner.output.report.format_tables`:
        the indices of :attr:`evaluation`, the via-point times
        :attr:`key_times` and the torque rate and steps, to three decimals.
        """
        from planner.output.report import plan_key_states, table2_rows

        return table2_rows(self, plan_key_states(self))

    def _repr_html_(self) -> str:
        """Jupyter's view of the plan: Table 2 and the dense verification's verdict."""
        esc = html.escape
        v = self.verification
        rows = "".join(
            f'<tr><td style="{_CELL}">{esc(label)}</td>'
            f'<td style="{_CELL};text-align:right">{esc(value)}</td></tr>'
            for label, value in self.table2()
        )
        if v.passed:
            verdict = '<b style="color:#1a7f37">passed</b>'
            reasons = ""
        else:
            verdict = '<b style="color:#c01010">failed</b>'
            items = "".join(f"<li>{esc(r)}</li>" for r in violations(v)) or (
                "<li>a check failed</li>"
            )
            reasons = f'<ul style="margin:0.2em 0">{items}</ul>'
        head = (
            f"Plan for {esc(self.scenario.robot.urdf)}: seed {self.seed}, "
            f"{self.evaluations} evaluations, {self.search_seconds:.1f} s"
        )
        return (
            '<div class="planner-plan" style="font:13px/1.4 system-ui,sans-serif">'
            f'<div style="font-weight:600">{head}</div>'
            f'<table style="{_TABLE_STYLE}">'
            '<caption style="text-align:left;font-weight:600;padding:2px 0">'
            "Table 2: values of the plan</caption>"
            f'<thead><tr><th style="{_CELL};text-align:left">quantity</th>'
            f'<th style="{_CELL};text-align:right">value</th></tr></thead>'
            f"<tbody>{rows}</tbody></table>"
            f'<div class="planner-verdict">Dense verification ({v.n_samples} samples, '
            f"{v.samples_per_segment} per segment): {verdict}</div>{reasons}</div>"
        )

    def replay_html(self, speed: float = 1.0, loop: bool = False) -> str:
        """The self-contained HTML page of the replay, as ``planner replay --html`` writes it.

        Args:
            speed: Initial playback speed factor (> 0).
            loop: Repeat the animation forever.

        Raises:
            ResultError: The plan cannot be replayed (its goal is out of reach).
            ValueError: ``speed`` is not > 0.
        """
        from planner.output.replay import result_from_dict
        from planner.output.report import result_dict
        from planner.output.viewer import replay_html

        result = result_from_dict(result_dict(self), source="plan")
        return replay_html(result, speed=speed, loop=loop)

    def show(self, height: int = SHOW_HEIGHT, speed: float = 1.0, loop: bool = False) -> HTML:
        """The replay, for a notebook cell: display the returned object (or end a cell with it).

        The page of :meth:`replay_html` (the same that ``planner replay --html``
        writes) sits in an ``<iframe srcdoc>``: it plays offline, and its
        scripts run apart from the notebook's.

        Args:
            height: Height of the frame [px], 120 to 4000 (its width is the cell's).
            speed: Initial playback speed factor (> 0).
            loop: Repeat the animation forever.

        Returns:
            An ``IPython.display.HTML`` object.

        Raises:
            ImportError: IPython is not installed.
            ValueError: A bad ``height``, ``speed`` or ``loop``.
            ResultError: The plan cannot be replayed (its goal is out of reach).
        """
        lo, hi = SHOW_HEIGHT_RANGE
        if isinstance(height, bool) or not isinstance(height, (int, np.integer)):
            raise ValueError(f"height must be an integer number of pixels, got {height!r}")
        if not lo <= height <= hi:
            raise ValueError(f"height must be {lo} to {hi} px, got {height}")
        if isinstance(speed, bool) or not isinstance(speed, (int, float, np.integer, np.floating)):
            raise ValueError(f"speed must be a number > 0, got {speed!r}")
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed must be > 0, got {speed}")
        if not isinstance(loop, (bool, np.bool_)):
            raise ValueError(f"loop must be True or False, got {loop!r}")
        try:
            from IPython.display import HTML
        except ImportError as exc:
            raise ImportError(
                "Plan.show() needs IPython (pip install ipython, or run it in Jupyter); "
                "without it, write the replay with `planner replay --html`"
            ) from exc
        page = self.replay_html(speed=float(speed), loop=bool(loop))
        frame = (
            f'<div class="planner-replay"><iframe srcdoc="{html.escape(page, quote=True)}" '
            f'title="planner replay" style="width:100%;height:{int(height)}px;'
            'border:1px solid #c8ccd2;border-radius:4px;box-sizing:border-box" '
            'sandbox="allow-scripts"></iframe></div>'
        )
        return HTML(frame)


def check_retime_method(scenario: Scenario) -> None:
    """Fail at once when the scenario's ``trajectory.retime`` cannot run here.

    Raises:
        ScenarioError: ``"toppra"`` without the ``toppra`` package installed,
            or ``trajectory.refine_paths`` without the ``cma`` package.
    """
    method = scenario.trajectory.retime
    if method == "toppra" and importlib.util.find_spec("toppra") is None:
        raise ScenarioError(
            "trajectory.retime",
            "'toppra' needs the 'toppra' package: pip install 'planner[baselines]' "
            '(or retime = "none")',
            method,
        )
    refine = scenario.trajectory.refine_paths
    if refine and importlib.util.find_spec("cma") is None:
        raise ScenarioError(
            "trajectory.refine_paths",
            "the path refinement needs the 'cma' package: pip install 'planner[baselines]' "
            "(or refine_paths = 0)",
            refine,
        )


def plan(
    scenario: Scenario | Problem,
    seed: int | None = None,
    progress: Callable[[GenerationStats], None] | None = None,
) -> Plan:
    """Plan a motion with the scenario's optimizer (``ga.optimizer``).

    With ``trajectory.retime = "toppra"``, the verified plan's path is then
    retimed (:func:`planner.task.retiming.retime`) and the retimed trajectory
    verified at the plan's sample count (:func:`matching_density`); it becomes
    the plan (:attr:`Plan.trajectory`, :attr:`Plan.evaluation`,
    :attr:`Plan.verification`) when it passes and its F_penalty is not
    worse.  :attr:`Plan.retiming` says what happened; a retiming that fails
    leaves the search's plan, and says why.

    Args:
        scenario: The scenario (or an already built problem).
        seed: Seed of the ``numpy.random.Generator`` (default: ``ga.seed``).
        progress: Called after each generation with its statistics.

    Returns:
        The plan; check :attr:`Plan.feasible`.

    Raises:
        ScenarioError: ``trajectory.retime = "toppra"`` without toppra
            installed (before the search).
    """
    problem = scenario if isinstance(scenario, Problem) else build_problem(scenario)
    sc = problem.scenario
    seed = sc.ga.seed if seed is None else int(seed)
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    check_retime_method(sc)
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    result = make_optimizer(problem, sc.ga).run(rng, progress)
    chosen, check = 0, None
    for rank, genes in enumerate(result.candidates):
        v = verify(problem, genes)
        if check is None:
            check = v
        if v.passed:
            chosen, check = rank, v
            break
    assert check is not None
    genes = result.candidates[chosen].copy()
    elapsed = time.perf_counter() - t0
    evaluation = evaluate(problem, genes)
    trajectory = problem.trajectory(genes)
    retiming = None
    if sc.trajectory.retime != "none":
        trajectory, evaluation, check, retiming = _retime(
            problem, genes, trajectory, evaluation, check, seed
        )
    return Plan(
        scenario=sc,
        seed=seed,
        genes=genes,
        evaluation=evaluation,
        verification=check,
        history=result.history,
        evaluations=result.evaluations,
        candidate_rank=chosen,
        search_seconds=elapsed,
        trajectory=trajectory,
        retiming=retiming,
    )


def _retime(
    problem: Problem,
    genes: np.ndarray,
    trajectory: Trajectory,
    evaluation: Evaluation,
    verification: Verification,
    seed: int,
) -> tuple[Trajectory, Evaluation, Verification, Retiming]:
    """The plan after ``trajectory.retime``: the retimed one if it passes and is not worse.

    With ``trajectory.refine_paths``, the path refinement then moves the
    path (:func:`planner.task.refinement.refine_path`, seeded by ``seed``),
    and the moved path's retiming replaces the unmoved one's when it passes
    and scores lower.

    Returns:
        The plan's trajectory, evaluation and verification (the retimed
        trajectory's, or the arguments unchanged), and the record.
    """
    from planner.task.refinement import PathPerturbation, refine_path
    from planner.task.retiming import Retimed, RetimeError, retime

    sc = problem.scenario
    spec = sc.trajectory
    t0 = time.perf_counter()

    def record(status: str, reason: str = "", **done: Any) -> Retiming:
        return Retiming(
            method=spec.retime,
            status=status,
            reason=reason,
            original_duration=float(trajectory.total_time[0]),
            original_penalty=float(evaluation.penalty),
            seconds=time.perf_counter() - t0,
            **done,
        )

    def attempt(
        moved: PathPerturbation | None,
    ) -> tuple[Retimed, Trajectory, Verification, Evaluation]:
        """Retime the (moved) path, verify and evaluate it as densely as the plan."""
        r = retime(problem, trajectory, perturbation=moved)
        new = r.trajectory
        k_verify = matching_density(sc, new, spec.samples_per_segment * spec.verify_factor)
        v = verify_trajectory(problem, new, k_verify)
        e = evaluate_plan_trajectory(
            problem, genes, new, matching_density(sc, new, spec.samples_per_segment)
        )
        return r, new, v, e

    keep = (trajectory, evaluation, verification)
    if not evaluation.reachable:
        return *keep, record("skipped", "the plan's goal is out of reach: no motion to retime")
    try:
        r, new, v, e = attempt(None)
    except RetimeError as exc:
        return *keep, record("failed", str(exc), margin=exc.margin, toppra_status=exc.status)
    if not v.passed:
        status = "rejected"
        reason = "the retimed trajectory failed the dense verification: " + _failures(v)
    elif not e.penalty <= evaluation.penalty:
        status = "rejected"
        reason = (
            f"the retimed trajectory's F_penalty {e.penalty:.3f} is worse than "
            f"the plan's {evaluation.penalty:.3f}"
        )
    else:
        status, reason = "retimed", ""
    refined: dict[str, Any] = {}
    if spec.refine_paths and status == "retimed":
        ref = refine_path(problem, trajectory, evaluations=spec.refine_paths, seed=seed)
        refined = {
            "refinement": "kept",
            "refine_evaluations": ref.evaluations,
            "unrefined_penalty": float(e.penalty),
        }
        if not ref.improved:
            refined["refine_reason"] = "no moved path was estimated lower"
        else:
            try:
                r2, new2, v2, e2 = attempt(ref.perturbation)
            except RetimeError as exc:
                refined["refine_reason"] = f"the moved path's retiming failed: {exc}"
            else:
                refined["refined_penalty"] = float(e2.penalty)
                if not v2.passed:
                    refined["refine_reason"] = (
                        "the moved path's retiming failed the dense verification: " + _failures(v2)
                    )
                elif not e2.penalty < e.penalty:
                    refined["refine_reason"] = (
                        f"the moved path's F_penalty {e2.penalty:.3f} is not below "
                        f"the unmoved path's {e.penalty:.3f}"
                    )
                else:
                    refined["refinement"] = "refined"
                    r, new, v, e = r2, new2, v2, e2
    done = record(
        status,
        reason,
        duration=r.duration,
        penalty=float(e.penalty),
        verified=v.passed,
        margin=r.margin,
        grid_points=r.grid_points,
        segments=int(new.durations.shape[1]),
        max_torque_ratio=r.max_torque_ratio,
        via_times=r.via_times,
        toppra_status=r.status,
        max_torque_rate=r.max_torque_rate,
        time_law=r.time_law,
        rate_window=r.rate_window,
        speed_scale=r.speed_scale,
        time_optimal_duration=r.time_optimal_duration,
        **refined,
    )
    if status == "retimed":
        return new, e, v, done
    return *keep, done


def _failures(v: Verification) -> str:
    """What a failed verification found, in one line."""
    return "; ".join(violations(v)) or "a check failed"
