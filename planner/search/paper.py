"""The paper's genetic algorithm (section 4.2), optimizer ``"paper"``.

* Real-coded chromosome (:mod:`planner.task.chromosome`); the initial population is
  drawn uniformly within the gene bounds.
* Reproduction: fitness-proportionate ("roulette") selection of a mating pool
  as large as the population; a chromosome's expected copies are its fitness
  over the mean fitness.  When no individual is feasible (all fitness 0) the
  pool is drawn uniformly.
* Crossover: consecutive pool members are paired; with probability Pc a pair
  swaps the genes after one cut point drawn uniformly among the gene
  boundaries (single-point crossover; real genes are never split).
* Mutation: with probability Pm a child has one gene, drawn uniformly, reset
  to a uniform value within that gene's bounds.
* Elitism (not stated by the paper; ``ga.elitism``, default 1): the best
  individuals of a generation replace the first children of the next, unchanged
  and not evaluated again.  With 0 the GA is purely generational.

``ga.generations`` counts evaluated populations, the random first one
included, so the paper's budget is 50 x 200 = 10,000 chromosomes (fewer with
elitism, whose copies are not re-evaluated).

The search is exactly the paper's; only the *report* of a run that finds
nothing feasible differs from a plain "first individual": the best individual
is then the least violating one (:attr:`planner.task.objective.BatchEvaluation.violation`),
so that :func:`planner.verify` can say which constraint it breaks.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from planner.search.base import GenerationStats, OptimizerResult, stats_of
from planner.task.objective import BatchEvaluation, CachedEvaluator
from planner.task.problem import Problem
from planner.task.scenario import GASpec

__all__ = ["PaperGA"]


class PaperGA:
    """The paper's GA on a built problem.

    Args:
        problem: The problem.
        spec: GA settings (population, generations, Pc, Pm, elitism).
        hall_of_fame: How many distinct best individuals to keep for the
            final dense verification.
    """

    name = "paper"

    def __init__(self, problem: Problem, spec: GASpec, hall_of_fame: int = 10) -> None:
        self.problem = problem
        self.spec = spec
        self.hall_of_fame = hall_of_fame
        self.chromosome = problem.chromosome

    def select(self, rng: np.random.Generator, fitness: np.ndarray) -> np.ndarray:
        """Roulette-wheel mating pool: indices, as many as the population."""
        p = len(fitness)
        total = fitness.sum()
        if total <= 0:
            return rng.integers(0, p, size=p)
        return rng.choice(p, size=p, p=fitness / total)

    def crossover(self, rng: np.random.Generator, pool: np.ndarray) -> np.ndarray:
        """Single-point crossover of consecutive pairs with probability Pc."""
        children = pool.copy()
        g = children.shape[1]
        for a in range(0, len(children) - 1, 2):
            if rng.random() < self.spec.crossover_probability:
                cut = int(rng.integers(1, g))
                tail = children[a, cut:].copy()
                children[a, cut:] = children[a + 1, cut:]
                children[a + 1, cut:] = tail
        return children

    def mutate(self, rng: np.random.Generator, children: np.ndarray) -> np.ndarray:
        """One-gene random reset with probability Pm per child."""
        lo, hi = self.chromosome.lower, self.chromosome.upper
        for c in range(len(children)):
            if rng.random() < self.spec.mutation_probability:
                j = int(rng.integers(0, children.shape[1]))
                children[c, j] = rng.uniform(lo[j], hi[j])
        return children

    def run(
        self,
        rng: np.random.Generator,
        progress: Callable[[GenerationStats], None] | None = None,
    ) -> OptimizerResult:
        """Run the GA.

        Args:
            rng: The random generator (seeded by the caller).
            progress: Called after each generation.
        """
        spec = self.spec
        evaluate = CachedEvaluator(self.problem)
        pop = self.chromosome.random(rng, spec.population)
        ev = evaluate(pop)
        evaluations = len(pop)
        best_genes, best_eval = pop[0], ev.take(np.array([0]))
        history: list[GenerationStats] = []
        for generation in range(1, spec.generations + 1):
            i = _best_index(ev)
            if generation == 1 or _better(ev, i, best_eval):
                best_genes, best_eval = pop[i].copy(), ev.take(np.array([i]))
            stats = stats_of(generation, evaluations, best_eval, ev.fitness)
            history.append(stats)
            if progress is not None:
                progress(stats)
            if generation == spec.generations:
                break
            pool = pop[self.select(rng, ev.fitness)]
            children = self.mutate(rng, self.crossover(rng, pool))
            e = spec.elitism
            if e:
                elite = np.argsort(-ev.fitness, kind="stable")[:e]
                child_ev = evaluate(children[e:])
                pop = np.concatenate([pop[elite], children[e:]])
                ev = BatchEvaluation.concatenate([ev.take(elite), child_ev])
                evaluations += len(children) - e
            else:
                pop = children
                ev = evaluate(pop)
                evaluations += len(pop)
        # hall of fame: the best distinct feasible chromosomes ever evaluated
        seen, seen_ev = evaluate.archive()
        order = np.argsort(-seen_ev.fitness, kind="stable")[: self.hall_of_fame]
        order = order[seen_ev.fitness[order] > 0]
        hof_genes, hof_fit = seen[order], seen_ev.fitness[order]
        violation = 0.0
        if hof_fit.size == 0:  # nothing feasible: the least violating individual stands alone
            hof_genes, hof_fit = best_genes[None], best_eval.fitness
            violation = float(best_eval.violation[0])
        return OptimizerResult(
            genes=hof_genes[0].copy(),
            fitness=float(hof_fit[0]),
            candidates=hof_genes,
            candidate_fitness=hof_fit,
            history=tuple(history),
            evaluations=evaluations,
            unique_evaluations=evaluate.computed,
            optimizer=self.name,
            violation=violation,
        )


def _best_index(ev: BatchEvaluation) -> int:
    """The fittest individual, or the least violating one when none is feasible."""
    if (ev.fitness > 0).any():
        return int(np.argmax(ev.fitness))
    return int(np.argmin(ev.violation))


def _better(ev: BatchEvaluation, i: int, best: BatchEvaluation) -> bool:
    """Individual ``i`` of ``ev`` is better than the best so far."""
    if ev.fitness[i] > 0 or best.fitness[0] > 0:
        return bool(ev.fitness[i] > best.fitness[0])
    return bool(ev.violation[i] < best.violation[0])
