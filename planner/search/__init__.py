"""Optimizers of the planning problem, selected by the scenario's ``ga.optimizer``.

========== ==================================================================
name       what it is
========== ==================================================================
default    :class:`FeasibilityFirstDE`: feasibility-first adaptive
           differential evolution with time-scaling repair, between-sample
           clearance check, coarse screening and a final dense polish.
paper      :class:`PaperGA`: the paper's GA exactly as printed (roulette
           selection on F_fit, single-point crossover, one-gene reset).
cmaes      :class:`CMAES`: CMA-ES with restarts from the ``cma`` package, on
           the default's search values with a penalty for infeasibility.
de         :class:`ScipyDE`: SciPy's ``differential_evolution`` on the same
           values and penalty.
========== ==================================================================

Every optimizer gets the same budget, ``population x generations``
chromosome evaluations, and returns an :class:`OptimizerResult` whose
``candidates`` :func:`planner.plan` verifies densely.  docs/optimizers.md
compares them.
"""

from __future__ import annotations

from planner.search.base import (
    GenerationStats,
    OptimizerResult,
    beats,
    feasibility_first_order,
)
from planner.search.baselines import CMAES, ScipyDE
from planner.search.default import FeasibilityFirstDE
from planner.search.evaluator import SearchEvaluator, SearchSettings
from planner.search.paper import PaperGA
from planner.task.problem import Problem
from planner.task.scenario import OPTIMIZER_NAMES, GASpec

__all__ = [
    "CMAES",
    "OPTIMIZERS",
    "FeasibilityFirstDE",
    "GenerationStats",
    "OptimizerResult",
    "PaperGA",
    "ScipyDE",
    "SearchEvaluator",
    "SearchSettings",
    "beats",
    "feasibility_first_order",
    "make_optimizer",
]

#: ``ga.optimizer`` name -> optimizer class.
OPTIMIZERS: dict[str, type] = {
    "default": FeasibilityFirstDE,
    "paper": PaperGA,
    "cmaes": CMAES,
    "de": ScipyDE,
}
assert tuple(OPTIMIZERS) == OPTIMIZER_NAMES


def make_optimizer(
    problem: Problem, spec: GASpec, name: str | None = None, hall_of_fame: int = 10
) -> FeasibilityFirstDE | PaperGA | CMAES | ScipyDE:
    """The optimizer named ``name`` (default: ``spec.optimizer``) for a problem.

    Raises:
        KeyError: Unknown name (scenarios are validated before this).
    """
    cls = OPTIMIZERS[name or spec.optimizer]
    return cls(problem, spec, hall_of_fame=hall_of_fame)
