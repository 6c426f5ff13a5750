"""Planning: build the problem, run the optimizer, verify, report.

:func:`plan` is the package's main entry point.  After the search, the hall of
fame (the best distinct feasible individuals) is re-checked densely, best
first, and the first that passes is the plan; when none passes, the best one
is reported with its failed verification.

In Jupyter a :class:`Plan` shows itself: its HTML repr is the paper's Table 2
with the verification's verdict, and :meth:`Plan.show` embeds the
self-contained meshcat replay in the cell.
"""

from __future__ import annotations

import html
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from planner.search import GenerationStats, make_optimizer
from planner.task.objective import Evaluation, evaluate
from planner.task.problem import Problem, build_problem
from planner.task.scenario import Scenario
from planner.task.verification import Verification, verify, violations

if TYPE_CHECKING:
    from IPython.display import HTML

__all__ = ["Plan", "plan"]

#: Height of :meth:`Plan.show`'s frame: default and accepted range [px].
SHOW_HEIGHT = 480
SHOW_HEIGHT_RANGE = (120, 4000)

_TABLE_STYLE = "border-collapse:collapse;margin:0.2em 0;font-variant-numeric:tabular-nums"
_CELL = "padding:2px 10px;border-bottom:1px solid #d8dbe0"


@dataclass(frozen=True, eq=False)
class Plan:
    """A planned motion.

    In Jupyter it displays as the paper's Table 2 and the dense verification's
    verdict; :meth:`show` replays it in the cell.

    Attributes:
        scenario: The scenario planned for.
        seed: The GA seed used.
        genes: ``(size,)`` the chosen individual's genes.
        evaluation: Its indices at the search's density.
        verification: Its dense re-check.
        history: GA progress, one entry per generation.
        evaluations: Chromosomes evaluated by the GA.
        candidate_rank: Rank (0 = best) in the hall of fame of the chosen individual.
        search_seconds: Wall time of the GA and the verification [s].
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

    @property
    def feasible(self) -> bool:
        """The plan passed the dense verification."""
        return self.verification.passed and self.evaluation.feasible

    def table2(self) -> list[tuple[str, str]]:
        """The paper's Table 2 for this plan: ``(quantity, value)`` rows, as in the report.

        The values are those of :func:`planner.output.report.format_tables`:
        the indices of :attr:`evaluation` and the via-point times of
        :func:`planner.output.report.key_states`, to three decimals.
        """
        from planner.output.report import key_states, table2_rows

        times = key_states(build_problem(self.scenario), self.genes).times
        return table2_rows(self, times)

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


def plan(
    scenario: Scenario | Problem,
    seed: int | None = None,
    progress: Callable[[GenerationStats], None] | None = None,
) -> Plan:
    """Plan a motion with the scenario's optimizer (``ga.optimizer``).

    Args:
        scenario: The scenario (or an already built problem).
        seed: Seed of the ``numpy.random.Generator`` (default: ``ga.seed``).
        progress: Called after each generation with its statistics.

    Returns:
        The plan; check :attr:`Plan.feasible`.
    """
    problem = scenario if isinstance(scenario, Problem) else build_problem(scenario)
    sc = problem.scenario
    seed = sc.ga.seed if seed is None else int(seed)
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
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
    return Plan(
        scenario=sc,
        seed=seed,
        genes=genes,
        evaluation=evaluate(problem, genes),
        verification=check,
        history=result.history,
        evaluations=result.evaluations,
        candidate_rank=chosen,
        search_seconds=elapsed,
    )
