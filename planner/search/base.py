"""What every optimizer shares: its result, its progress, the feasibility-first order.

Feasibility-first order (Deb's rules, K. Deb, "An efficient constraint handling
method for genetic algorithms", 2000), on pairs (violation v, penalty p):

* a feasible individual (v == 0) beats an infeasible one (v > 0);
* of two feasible individuals the one with the lower penalty wins;
* of two infeasible individuals the one with the lower violation wins
  (their penalties are not compared).

It gives a selection pressure where a flat zero fitness leaves roulette
selection blind (almost every random plan of the paper's scenario collides).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from planner.lazy import lazy_import
from planner.task.objective import BatchEvaluation

if TYPE_CHECKING:
    from planner.planar import kernels
else:
    kernels = lazy_import("planner.planar.kernels")

__all__ = [
    "GenerationStats",
    "OptimizerResult",
    "Progress",
    "as_infeasible",
    "beats",
    "feasibility_first_order",
    "stats_of",
]


@dataclass(frozen=True)
class GenerationStats:
    """Progress after one generation; indices are those of the best so far.

    While no feasible individual has been found, ``best_penalty`` is inf and
    the indices are NaN.

    Attributes:
        generation: 1-based generation number.
        evaluations: Chromosomes evaluated so far.
        best_fitness: F_fit of the best individual so far.
        best_penalty: Its F_penalty (inf while none is feasible).
        t_total: Its travel time [s].
        f_theta: Its joint travel [rad].
        f_traj: Its path length [m].
        f_torque: Its torque excess [N·m].
        mean_fitness: Mean F_fit of this generation.
        feasible_fraction: Share of this generation with F_fit > 0.
    """

    generation: int
    evaluations: int
    best_fitness: float
    best_penalty: float
    t_total: float
    f_theta: float
    f_traj: float
    f_torque: float
    mean_fitness: float
    feasible_fraction: float


@dataclass(frozen=True, eq=False)
class OptimizerResult:
    """Outcome of an optimizer run.

    Attributes:
        genes: ``(size,)`` best individual found.
        fitness: Its F_fit (0 when nothing feasible was found).
        candidates: ``(K, size)`` best distinct individuals, best first (the
            hall of fame that :func:`planner.plan` verifies densely; ``genes``
            is the first).  When nothing feasible was found, the least
            violating individual alone.
        candidate_fitness: ``(K,)`` their F_fit.
        history: One entry per generation.
        evaluations: Chromosomes evaluated (the budget count: every chromosome
            the optimizer asked for, copies answered from memory included).
        unique_evaluations: Distinct chromosomes, the ones actually computed.
        optimizer: Name of the optimizer (``ga.optimizer``).
        violation: :attr:`BatchEvaluation.violation` of ``genes``: 0 when it is
            feasible at the search's samples, else how far it is from that
            (:func:`planner.verify` then says which link touches which obstacle
            and when, and which joint exceeds its torque limit).
    """

    genes: np.ndarray
    fitness: float
    candidates: np.ndarray
    candidate_fitness: np.ndarray
    history: tuple[GenerationStats, ...]
    evaluations: int
    unique_evaluations: int
    optimizer: str
    violation: float

    def __post_init__(self) -> None:
        c = np.asarray(self.candidates)
        if c.ndim != 2 or c.shape[0] < 1:
            raise ValueError(f"candidates must be a non-empty (K, size) array, got {c.shape}")
        if np.shape(self.candidate_fitness) != (c.shape[0],):
            raise ValueError("candidate_fitness must have one value per candidate")
        if not np.array_equal(np.asarray(self.genes), c[0]):
            raise ValueError("genes must be the first candidate")
        if self.evaluations < self.unique_evaluations or self.unique_evaluations < 0:
            raise ValueError("need 0 <= unique_evaluations <= evaluations")
        if not self.violation >= 0:
            raise ValueError(f"violation must be >= 0, got {self.violation}")

    @property
    def feasible(self) -> bool:
        """The best individual is feasible at the search's samples (F_fit > 0)."""
        return self.fitness > 0


def _key(violation: np.ndarray, penalty: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(violation, dtype=float)
    p = np.asarray(penalty, dtype=float)
    p = np.where(v == 0, np.where(np.isnan(p), np.inf, p), 0.0)
    return v, p


def feasibility_first_order(violation: np.ndarray, penalty: np.ndarray) -> np.ndarray:
    """Indices that sort individuals best first by Deb's rules (stable).

    Args:
        violation: ``(B,)`` violations (0: feasible), inf allowed.
        penalty: ``(B,)`` penalties; only compared between feasible individuals.
    """
    v, p = _key(violation, penalty)
    return np.lexsort((p, v))


def beats(
    v1: np.ndarray, p1: np.ndarray, v2: np.ndarray, p2: np.ndarray, ties: bool = False
) -> np.ndarray:
    """Whether individual 1 beats individual 2 by Deb's rules, elementwise.

    Args:
        v1: Violations of the first individuals.
        p1: Their penalties.
        v2: Violations of the second individuals.
        p2: Their penalties.
        ties: Also True where neither beats the other (equal rank).
    """
    a, b = np.asarray(v1, dtype=float), np.asarray(v2, dtype=float)
    x, y = np.asarray(p1, dtype=float), np.asarray(p2, dtype=float)
    if a.ndim == b.ndim == x.ndim == y.ndim == 1 and a.size == b.size == x.size == y.size:
        out = np.empty(a.shape, dtype=bool)
        kernels.beats_into(a, x, b, y, ties, out)  # the search's case: no broadcasting
        return out
    a, b, x, y = np.broadcast_arrays(a, b, x, y)
    out = np.empty(a.shape, dtype=bool)
    kernels.beats_into(
        a.reshape(-1), x.reshape(-1), b.reshape(-1), y.reshape(-1), ties, out.reshape(-1)
    )
    return out


def as_infeasible(best: BatchEvaluation) -> BatchEvaluation:
    """The same evaluation with F_fit 0: a plan the search does not count as feasible."""
    return dataclasses.replace(best, fitness=np.zeros(len(best)))


def stats_of(
    generation: int, evaluations: int, best: BatchEvaluation, fitness: np.ndarray
) -> GenerationStats:
    """Statistics of one generation.

    Args:
        generation: 1-based generation number.
        evaluations: Chromosomes evaluated so far.
        best: Evaluation of the best individual so far (one row).
        fitness: F_fit of this generation's individuals.
    """
    feasible = best.fitness[0] > 0
    fitness = np.asarray(fitness, dtype=float)
    return GenerationStats(
        generation=generation,
        evaluations=evaluations,
        best_fitness=float(best.fitness[0]),
        best_penalty=float(best.penalty[0]) if feasible else float("inf"),
        t_total=float(best.t_total[0]) if feasible else float("nan"),
        f_theta=float(best.f_theta[0]) if feasible else float("nan"),
        f_traj=float(best.f_traj[0]) if feasible else float("nan"),
        f_torque=float(best.f_torque[0]) if feasible else float("nan"),
        mean_fitness=float(fitness.sum() / len(fitness)),
        feasible_fraction=np.count_nonzero(fitness > 0) / len(fitness),
    )


class Progress:
    """Collects the per-generation history and calls the user's callback.

    Args:
        callback: Called with each new entry.
    """

    def __init__(self, callback: Callable[[GenerationStats], None] | None) -> None:
        self.callback = callback
        self.history: list[GenerationStats] = []

    def record(self, evaluations: int, best: BatchEvaluation, fitness: np.ndarray) -> None:
        """Append one generation's entry."""
        stats = stats_of(len(self.history) + 1, evaluations, best, fitness)
        self.history.append(stats)
        if self.callback is not None:
            self.callback(stats)
