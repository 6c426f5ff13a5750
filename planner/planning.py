"""Planning: build the problem, run the optimizer, verify, report.

:func:`plan` is the package's main entry point.  After the search, the hall of
fame (the best distinct feasible individuals) is re-checked densely, best
first, and the first that passes is the plan; when none passes, the best one
is reported with its failed verification.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from planner.search import GenerationStats, make_optimizer
from planner.task.objective import Evaluation, evaluate
from planner.task.problem import Problem, build_problem
from planner.task.scenario import Scenario
from planner.task.verification import Verification, verify

__all__ = ["Plan", "plan"]


@dataclass(frozen=True, eq=False)
class Plan:
    """A planned motion.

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
