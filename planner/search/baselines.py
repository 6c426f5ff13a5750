"""Baselines from well-kept libraries, on the default optimizer's search values.

* ``"cmaes"``: :class:`CMAES`, the ``cma`` package's CMA-ES (N. Hansen) in
  the gene box scaled to [0, 1]^n, with its bound handling, started from a
  uniform random point with sigma0 = 0.3 and restarted with a doubled
  population (IPOP) until the budget is spent.
* ``"de"``: :class:`ScipyDE`, ``scipy.optimize.differential_evolution``
  (best1bin, dithered F in [0.5, 1), CR 0.7: SciPy's defaults) with a
  population of ``ga.population`` drawn uniformly, no early stop, no polish.

Both minimise the same function of the genes: the search penalty after
time-scaling repair when the plan is feasible for the search (margins and the
between-sample check included), else ``INFEASIBLE + VIOLATION_WEIGHT x``
the search violation (a static penalty: every infeasible plan ranks behind
every feasible one, less violation first).  The libraries keep their own
genes (the repair is Baldwinian: it changes the value, not the genes); the
archive keeps the repaired plans, and the hall of fame and the final polish
are the default optimizer's.  Install them with ``pip install
'planner[compare]'``.

``cma`` draws from NumPy's legacy global generator, which it seeds from the
``seed`` option; the option is drawn from the run's ``numpy.random.Generator``,
so runs are reproducible.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from planner.exceptions import ScenarioError
from planner.search.base import GenerationStats, OptimizerResult, Progress, as_infeasible
from planner.search.evaluator import SearchEvaluator, SearchSettings, budget_plan, finalize
from planner.task.problem import Problem
from planner.task.scenario import GASpec

__all__ = ["CMAES", "INFEASIBLE", "VIOLATION_WEIGHT", "ScipyDE"]

#: Value of an infeasible plan before its violation is added.
INFEASIBLE = 1e4
#: Weight of the search violation in an infeasible plan's value.
VIOLATION_WEIGHT = 1e3
_VIOLATION_CAP = 1e6


class _PenaltyObjective:
    """Genes -> penalised search value, counting evaluations and recording history."""

    def __init__(self, evaluator: SearchEvaluator, population: int, track: Progress) -> None:
        self.ev = evaluator
        self.population = population
        self.track = track
        self.used = 0
        self.best_row = -1
        self.best = (np.inf, np.inf)  # (violation, penalty)
        self._next_record = population
        self._last_fitness = np.zeros(1)

    def __call__(self, genes: np.ndarray) -> np.ndarray:
        b = self.ev.search(np.atleast_2d(genes))
        assert b.rows is not None
        v = self.ev.refine(b.rows)
        p = b.penalty
        self.used += len(v)
        for r, vi, pi in zip(b.rows, v, p, strict=True):
            bv, bp = self.best
            if vi < bv or (vi == bv == 0 and pi < bp):
                self.best, self.best_row = (float(vi), float(pi)), int(r)
        fit = self.ev.repaired_evaluation(b.rows).fitness
        self._last_fitness = np.where(v == 0, fit, 0.0)
        while self.used >= self._next_record:
            self.record()
            self._next_record += self.population
        return np.where(v == 0, p, INFEASIBLE + VIOLATION_WEIGHT * np.minimum(v, _VIOLATION_CAP))

    def record(self) -> None:
        best = self.ev.repaired_evaluation(np.array([self.best_row]))
        if self.best[0] > 0:
            best = as_infeasible(best)
        self.track.record(self.used, best, self._last_fitness)


class _Baseline:
    name = ""

    def __init__(
        self,
        problem: Problem,
        spec: GASpec,
        hall_of_fame: int = 10,
        settings: SearchSettings | None = None,
    ) -> None:
        self.problem = problem
        self.spec = spec
        self.hall_of_fame = hall_of_fame
        self.settings = settings or SearchSettings()

    def _search(self, rng: np.random.Generator, f: _PenaltyObjective, budget: int) -> None:
        raise NotImplementedError

    def run(
        self,
        rng: np.random.Generator,
        progress: Callable[[GenerationStats], None] | None = None,
    ) -> OptimizerResult:
        """Run the library's search, then the shared hall of fame and polish.

        Args:
            rng: The random generator (seeded by the caller).
            progress: Called after each ``population`` evaluations.

        Raises:
            ScenarioError: The library is not installed.
        """
        generations, n_polish = budget_plan(self.problem, self.spec, self.hall_of_fame)
        ev = SearchEvaluator(self.problem, self.settings)
        track = Progress(progress)
        f = _PenaltyObjective(ev, self.spec.population, track)
        self._search(rng, f, self.spec.population * generations)
        if f.used % self.spec.population:  # a last, partial generation
            f.record()
        final = finalize(ev, self.hall_of_fame, n_polish)
        return final.result(track, f.used, ev, self.name)


def _missing(package: str, name: str) -> ScenarioError:
    return ScenarioError(
        "ga.optimizer",
        f"optimizer '{name}' needs the '{package}' package: pip install 'planner[compare]'",
        name,
    )


class CMAES(_Baseline):
    """CMA-ES with IPOP restarts from the ``cma`` package (module docstring).

    Args:
        problem: The problem.
        spec: Search settings (``population x generations`` is the budget).
        hall_of_fame: Distinct best plans offered to the dense verification.
        settings: Search evaluator settings.
        sigma0: Initial step size in the [0, 1]-scaled gene box.
    """

    name = "cmaes"

    def __init__(
        self,
        problem: Problem,
        spec: GASpec,
        hall_of_fame: int = 10,
        settings: SearchSettings | None = None,
        sigma0: float = 0.3,
    ) -> None:
        super().__init__(problem, spec, hall_of_fame, settings)
        if not 0 < sigma0 <= 1:
            raise ValueError(f"sigma0 must lie in (0, 1], got {sigma0}")
        self.sigma0 = sigma0

    def _search(self, rng: np.random.Generator, f: _PenaltyObjective, budget: int) -> None:
        try:
            import cma
        except ImportError as exc:  # pragma: no cover - depends on the installation
            raise _missing("cma", self.name) from exc
        ch = self.problem.chromosome
        lo, span = ch.lower, ch.upper - ch.lower
        dim = ch.size
        lam = 4 + int(3 * np.log(dim))
        while budget - f.used >= lam:
            opts = {
                "bounds": [0.0, 1.0],
                "popsize": lam,
                "seed": int(rng.integers(1, 2**31 - 1)),
                "verbose": -9,
                "maxfevals": budget - f.used,
            }
            es = cma.CMAEvolutionStrategy(rng.uniform(0.0, 1.0, dim), self.sigma0, opts)
            while not es.stop():
                z = np.asarray(es.ask())
                if f.used + len(z) > budget:
                    return
                es.tell(list(z), list(f(lo + z * span)))
            lam *= 2


class ScipyDE(_Baseline):
    """SciPy's ``differential_evolution`` (module docstring).

    Args:
        problem: The problem.
        spec: Search settings: ``population`` individuals, the budget is
            ``population x generations``.
        hall_of_fame: Distinct best plans offered to the dense verification.
        settings: Search evaluator settings.
    """

    name = "de"

    def _search(self, rng: np.random.Generator, f: _PenaltyObjective, budget: int) -> None:
        try:
            from scipy.optimize import differential_evolution
        except ImportError as exc:  # pragma: no cover - depends on the installation
            raise _missing("scipy", self.name) from exc
        ch = self.problem.chromosome
        n_pop = max(self.spec.population, 5)  # SciPy's smallest population
        iterations = max(budget // n_pop - 1, 0)
        init = rng.uniform(ch.lower, ch.upper, (n_pop, ch.size))
        differential_evolution(
            lambda x: f(np.asarray(x).T),
            bounds=list(zip(ch.lower, ch.upper, strict=True)),
            maxiter=iterations,
            init=init,
            tol=0.0,
            atol=0.0,
            polish=False,
            vectorized=True,
            updating="deferred",
            rng=np.random.default_rng(int(rng.integers(0, 2**63 - 1))),
        )
