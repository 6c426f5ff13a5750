"""The default optimizer: feasibility-first adaptive differential evolution.

Optimizer ``"default"``.  At the paper's budget (population x generations
chromosome evaluations) it finds plans far better than the paper's GA that
pass the dense, certified verification (docs/optimizers.md has the numbers,
and what was tried and dropped).  Its parts:

* **Search values** from :class:`~planner.search.evaluator.SearchEvaluator`:
  time-scaling repair (every plan is rescaled in closed form until a joint
  reaches its torque limit, and written back), a clearance margin at and
  between the samples, a violation measure for infeasible plans.
* **Feasibility-first selection** (Deb's rules, :mod:`planner.search.base`).
* **Differential evolution**, JADE's current-to-pbest/1/bin (J. Zhang and
  A. C. Sanderson, IEEE TEC 13(5), 2009) with its adaptation of the scale
  factor F and crossover rate CR from successful children, one-to-one
  survivor selection (elitist), bounce-back into the gene bounds.
* **Restarts with sequential niching** (the task is multimodal: routes
  around the obstacles differ by up to 50 % in F_penalty): a population that
  has converged (``stall_generations``) while 40 % of the budget is left, or
  that has found nothing feasible for 30 generations, starts again from a
  fresh random population that treats plans near the converged optimum as
  infeasible; later, a converged population stops the search early.
* **Islands** (``islands``, default 1): several populations of half
  ``ga.population``, evaluated in shared batches, each with its own
  restarts.  Four islands of 25 did not pay against one population of 50
  with restarts (docs/optimizers.md), so the default has one.
* **Coarse screening**: each child is first evaluated on a 10x coarser grid
  (a subset of the samples); it gets its full evaluation only if that beats
  its parent's coarse values, or, for an infeasible parent, if its coarse
  violation (a lower bound of its full one) is below the parent's.  Same
  budget count, about 40 % of the full evaluations.
* **Final polish**: the best plans are rescaled against the torques at the
  verification's density and evaluated exactly (the last generation's share
  of the budget).

The run is deterministic for a given ``numpy.random.Generator`` seed.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from planner.lazy import lazy_import
from planner.search.base import (
    GenerationStats,
    OptimizerResult,
    Progress,
    as_infeasible,
    beats,
    feasibility_first_order,
)
from planner.search.evaluator import SearchEvaluator, SearchSettings, budget_plan, finalize
from planner.task.objective import BatchEvaluation
from planner.task.problem import Problem
from planner.task.scenario import GASpec

if TYPE_CHECKING:
    from planner.planar import kernels
else:
    kernels = lazy_import("planner.planar.kernels")

__all__ = ["FeasibilityFirstDE"]


class FeasibilityFirstDE:
    """Feasibility-first adaptive DE with time-scaling repair (module docstring).

    Args:
        problem: The problem.
        spec: Search settings: ``population`` and ``generations`` (the budget
            is their product); Pc, Pm and elitism are not used.
        hall_of_fame: Distinct best plans offered to the dense verification.
        settings: Search evaluator settings.
        screen: Use coarse screening.
        p_best: Share of the population the pbest parent is drawn from.
        adaptation: JADE's learning rate c of mu_F and mu_CR.
        initial_f: Starting mu_F.
        initial_cr: Starting mu_CR.
        stall_generations: Window W of the convergence test: an island whose
            best improved by less than ``stall_tolerance`` (relative) over W
            generations has converged; it is restarted from a fresh random
            population while ``restart_fraction`` of the budget is left, else
            it stops (past half the budget); the search stops when every
            island has.  0 turns all of this off.
        stall_tolerance: Relative penalty improvement of the convergence test.
        infeasible_stall_tolerance: The same, on the violation, while no
            island member is feasible: an island stalled so, or without a
            feasible member after 1.2 windows, is restarted while 1.2 windows
            of the budget are left.
        restart_fraction: Share of the budget that must be left for a restart.
        niche_radius: A restarted population treats plans this close to an
            earlier population's best (genes scaled to [0, 1]) as infeasible.
        islands: Number of islands of half ``ga.population`` (rounded down
            to an even number); 1: one population of ``ga.population`` (also
            for populations under 8).
    """

    name = "default"

    def __init__(
        self,
        problem: Problem,
        spec: GASpec,
        hall_of_fame: int = 10,
        settings: SearchSettings | None = None,
        screen: bool = True,
        p_best: float = 0.2,
        adaptation: float = 0.1,
        initial_f: float = 0.6,
        initial_cr: float = 0.9,
        stall_generations: int = 25,
        stall_tolerance: float = 1e-3,
        infeasible_stall_tolerance: float = 1e-2,
        restart_fraction: float = 0.4,
        niche_radius: float = 0.3,
        islands: int = 1,
    ) -> None:
        if not 0 < p_best <= 1:
            raise ValueError(f"p_best must lie in (0, 1], got {p_best}")
        if not 0 < adaptation <= 1:
            raise ValueError(f"adaptation must lie in (0, 1], got {adaptation}")
        self.problem = problem
        self.spec = spec
        self.hall_of_fame = hall_of_fame
        self.settings = settings or SearchSettings()
        self.screen = screen
        self.p_best = p_best
        self.adaptation = adaptation
        self.initial_f = initial_f
        self.initial_cr = initial_cr
        self.stall_generations = stall_generations
        self.stall_tolerance = stall_tolerance
        self.infeasible_stall_tolerance = infeasible_stall_tolerance
        self.restart_fraction = restart_fraction
        self.niche_radius = niche_radius
        self.islands = islands
        #: Restarts in the last run.
        self.restarts = 0
        #: Work done by the last run: chromosomes requested (the budget count),
        #: screened, fully evaluated and given the between-sample check.
        self.counters: dict[str, int] = {}

    def island_sizes(self, generations: int | None = None) -> list[int]:
        """Sizes of the islands: ``islands`` of half the population each.

        Pairs of islands hold ``ga.population`` individuals, so that the
        budget (a multiple of it) is used exactly.  One island of
        ``ga.population`` when ``islands`` is 1, the population is under 8 or
        fewer than 4 generations are searched.
        """
        p = self.spec.population
        g = self.budget_plan()[0] if generations is None else generations
        if self.islands <= 1 or p < 8 or g < 4:
            return [p]
        half = [p // 2, p - p // 2]
        return [half[i % 2] for i in range(2 * max(1, self.islands // 2))]

    def budget_plan(self) -> tuple[int, int]:
        """Generations of search and plans to polish (:func:`~.search.budget_plan`)."""
        return budget_plan(self.problem, self.spec, self.hall_of_fame)

    def run(
        self,
        rng: np.random.Generator,
        progress: Callable[[GenerationStats], None] | None = None,
    ) -> OptimizerResult:
        """Run the search.

        Args:
            rng: The random generator (seeded by the caller).
            progress: Called after each generation.
        """
        problem, spec = self.problem, self.spec
        chrom = problem.chromosome
        generations, n_polish = self.budget_plan()
        budget = generations * spec.population  # the search's share; the polish has the rest
        sizes = self.island_sizes(generations)
        n_pop = sum(sizes)
        rounds = max(1, -(-budget // n_pop))  # the last round may be partial
        ev = SearchEvaluator(problem, self.settings)
        track = Progress(progress)
        best = _Best()
        tabu = _Tabu(chrom.lower, chrom.upper, self.niche_radius)
        self.restarts = 0
        islands = [_Island(self, ev, tabu, chrom.random(rng, m)) for m in sizes]
        used = n_pop
        for isl in islands:
            best.update(isl)
        self._record(track, ev, used, best, islands, spec.population)
        for r in range(1, rounds):
            for i, isl in enumerate(islands):
                action = isl.stall_action(r, rounds) if isl.active else "stop"
                if action == "restart" and used + isl.size <= budget:
                    self.restarts += 1
                    tabu.add(isl)
                    islands[i] = isl = _Island(self, ev, tabu, chrom.random(rng, isl.size))
                    used += isl.size
                    best.update(isl)
                elif action == "stop" and r >= rounds // 2:
                    isl.active = False
            active: list[_Island] = []
            for isl in islands:  # the islands whose children fit in the budget
                if isl.active and used + sum(a.size for a in active) + isl.size <= budget:
                    active.append(isl)
            need = sum(isl.size for isl in active)
            if not active:
                break
            trials = [isl.trial(rng) for isl in active]
            used += need
            _offer(ev, active, trials)
            for isl in active:
                isl.adapt()
                best.update(isl)
                isl.trace.append(isl.best_key())
            self._record(track, ev, used, best, islands, spec.population)

        final = finalize(ev, self.hall_of_fame, n_polish)
        result = final.result(track, used, ev, self.name)
        self.counters = {
            "restarts": self.restarts,
            "requested": result.evaluations,
            "screened": ev.screened,
            "fully_evaluated": ev.computed,
            "refined": ev.refined,
        }
        return result

    @staticmethod
    def _record(
        track: Progress,
        ev: SearchEvaluator,
        used: int,
        best: _Best,
        islands: list[_Island],
        per_entry: int,
    ) -> None:
        """History entries up to ``used`` evaluations, one per ``per_entry`` of them.

        Each holds the best so far and the current population (every island).
        """
        if (len(track.history) + 1) * per_entry > used:
            return
        rows = np.concatenate([isl.rows for isl in islands])
        violation = np.concatenate([isl.violation for isl in islands])
        fitness = np.where(violation == 0, ev.repaired_fitness(rows), 0.0)
        entry = best.entry(ev)
        while (len(track.history) + 1) * per_entry <= used:
            n = (len(track.history) + 1) * per_entry
            track.record(n, entry, fitness)


class _Best:
    """The best individual so far (feasibility first), as an archive row."""

    def __init__(self) -> None:
        self.row = -1
        self.violation = np.inf
        self.penalty = np.inf
        self._entry: tuple[int, BatchEvaluation] | None = None

    def update(self, pop: _Island) -> None:
        b = pop.best_index()
        v, p = pop.violation[b : b + 1], pop.penalty[b : b + 1]
        if self.row < 0 or beats(v, p, np.array([self.violation]), np.array([self.penalty]))[0]:
            self.row, self.violation, self.penalty = int(pop.rows[b]), float(v[0]), float(p[0])

    def entry(self, ev: SearchEvaluator) -> BatchEvaluation:
        """The best's evaluation for the history (infeasible for the search: F_fit 0)."""
        if self._entry is None or self._entry[0] != self.row:
            entry = ev.repaired_evaluation(np.array([self.row]))
            if self.violation > 0:  # not feasible for the search: reported as infeasible
                entry = as_infeasible(entry)
            self._entry = (self.row, entry)
        return self._entry[1]


class _Tabu:
    """Optima of earlier populations: a restarted population must look elsewhere.

    Sequential niching (D. Beasley, D. Bull and R. Martin, Evolutionary
    Computation 1(2), 1993): a plan within ``radius`` (Euclidean, genes
    scaled to [0, 1]) of a converged population's best counts as infeasible
    for the later populations (violation ``TABU_VIOLATION``); the best itself
    stays in the archive and the hall of fame.
    """

    def __init__(self, lower: np.ndarray, upper: np.ndarray, radius: float) -> None:
        self.lower, self.span, self.radius = lower, upper - lower, radius
        self.centers = np.empty((0, len(lower)))

    def add(self, pop: _Island) -> None:
        b = pop.best_index()
        if pop.violation[b] == 0 and self.radius > 0:
            self.centers = np.vstack([self.centers, (pop.x[b] - self.lower) / self.span])

    def violation(self, genes: np.ndarray) -> np.ndarray:
        if not len(self.centers):
            return np.zeros(len(genes))
        z = (genes - self.lower) / self.span
        d2 = ((z[:, None, :] - self.centers[None]) ** 2).sum(axis=-1)
        return np.where((d2 < self.radius**2).any(axis=1), TABU_VIOLATION, 0.0)


#: Violation of a plan in the niche of an earlier population's optimum.
TABU_VIOLATION = 1.0


class _Island:
    """One DE population with its own JADE state, convergence test and restarts.

    Args:
        opt: The optimizer (settings).
        ev: The search evaluator.
        tabu: Optima of converged populations.
        genes: ``(m, size)`` initial genes.
    """

    def __init__(
        self, opt: FeasibilityFirstDE, ev: SearchEvaluator, tabu: _Tabu, genes: np.ndarray
    ) -> None:
        self.opt, self.ev, self.tabu = opt, ev, tabu
        self.size = len(genes)
        first = ev.search(genes)
        assert first.rows is not None
        self.x, self.rows, self.penalty = first.genes, first.rows, first.penalty
        self.violation = ev.refine(first.rows) + tabu.violation(self.x)
        self._order: np.ndarray | None = None
        self.coarse = ev.screen(self.x) if opt.screen else None
        self.mu_f, self.mu_cr = opt.initial_f, opt.initial_cr
        self.n_top = max(2, round(opt.p_best * self.size))
        self.active = True
        self.trace = [self.best_key()]
        self._f = self._cr = np.empty(0)
        self.win = np.zeros(self.size, dtype=bool)

    def order(self) -> np.ndarray:
        """Members best first (Deb's rules); recomputed after each selection."""
        if self._order is None:
            self._order = feasibility_first_order(self.violation, self.penalty)
        return self._order

    def best_index(self) -> int:
        """Index of this island's best member."""
        return int(self.order()[0])

    def best_key(self) -> tuple[float, float]:
        """(violation, penalty) of this island's best."""
        b = self.best_index()
        return float(self.violation[b]), float(self.penalty[b])

    def best_genes(self) -> np.ndarray:
        """Genes of this island's best."""
        return self.x[self.best_index()]

    def stall_action(self, r: int, rounds: int) -> str:
        """``"go"``, ``"restart"`` or ``"stop"`` (see ``stall_generations``)."""
        opt = self.opt
        w = opt.stall_generations
        if w <= 0 or len(self.trace) <= w:
            return "go"
        (v_now, p_now), (v_then, p_then) = self.trace[-1], self.trace[-1 - w]
        left = rounds - r
        if v_now > 0:  # stalled, or nothing feasible for a while: start afresh
            stalled = v_then - v_now <= opt.infeasible_stall_tolerance * v_now
            hopeless = len(self.trace) > 1.2 * w
            return "restart" if (stalled or hopeless) and left >= 1.2 * w else "go"
        if v_then > 0 or p_then - p_now >= opt.stall_tolerance * p_now:
            return "go"
        return "restart" if left >= opt.restart_fraction * rounds else "stop"

    def trial(self, rng: np.random.Generator) -> np.ndarray:
        """Trial vectors: JADE's current-to-pbest/1/bin, bounce-back into the bounds."""
        x, m = self.x, self.size
        lo, hi = self.opt.problem.chromosome.lower, self.opt.problem.chromosome.upper
        self._f = f = _cauchy_scale(rng, self.mu_f, m)
        self._cr = cr = np.clip(rng.normal(self.mu_cr, 0.1, m), 0.0, 1.0)
        r1, r2 = _two_others(rng, m)
        top = self.order()[: self.n_top]
        guide = top[rng.integers(0, len(top), m)]
        u = rng.random(x.shape)
        forced = rng.integers(0, x.shape[1], m)
        trial = np.empty_like(x)
        kernels.de_trials_into(x, f, cr, r1, r2, guide, u, forced, lo, hi, trial)
        return trial

    def adapt(self) -> None:
        """JADE: mu_F to the Lehmer mean of successful F, mu_CR to their mean CR."""
        win = self.win
        if win.any():
            c = self.opt.adaptation
            f, cr = self._f[win], self._cr[win]
            self.mu_f = (1 - c) * self.mu_f + c * float((f * f).sum() / f.sum())
            self.mu_cr = (1 - c) * self.mu_cr + c * float(cr.sum() / len(cr))


def _offer(ev: SearchEvaluator, islands: list[_Island], trials: list[np.ndarray]) -> None:
    """One-to-one selection of every island's trials, evaluated in shared batches.

    A trial is screened on the coarse grid first (unless its parent is
    infeasible) and fully evaluated only if it beats its parent there; a
    child that beats its parent at the samples gets the between-sample check
    before it replaces it.  Sets each island's ``win``.
    """
    trial = _joined(trials)
    owner = _joined([np.full(isl.size, k) for k, isl in enumerate(islands)])
    slot = _joined([np.arange(isl.size) for isl in islands])
    # the parents' values (views for one island: they change only at the end)
    parent_v = _joined([isl.violation for isl in islands])
    parent_p = _joined([isl.penalty for isl in islands])
    go = np.ones(len(trial), dtype=bool)
    screened = islands[0].coarse is not None
    if screened:
        tc = ev.screen(trial)
        cv_par = _joined([isl.coarse.violation for isl in islands])  # type: ignore[union-attr]
        cp_par = _joined([isl.coarse.penalty for isl in islands])  # type: ignore[union-attr]
        go = beats(tc.violation, tc.penalty, cv_par, cp_par, ties=True)
        # An infeasible parent: the coarse violation is a sum over a subset of the
        # samples, a lower bound of the full one, so a child whose coarse violation
        # reaches the parent's full violation cannot win (never evaluated in full);
        # of the others, those with less coarse violation than the parent's are
        # evaluated (all clean ones if the parent's trouble is between coarse samples).
        infeasible = parent_v > 0
        go[infeasible] = tc.violation[infeasible] < parent_v[infeasible]
        go &= ~infeasible | (tc.violation < cv_par) | (cv_par == 0) & (tc.violation == 0)
    for isl in islands:
        isl.win = np.zeros(isl.size, dtype=bool)
    if not go.any():
        return
    i = np.flatnonzero(go)
    child = ev.search(trial[i])
    assert child.rows is not None
    tabu = islands[0].tabu
    cv = child.violation + tabu.violation(child.genes)
    w = beats(cv, child.penalty, parent_v[i], parent_p[i], ties=True)
    if w.any():  # the between-sample check, for the children that could enter
        cv[w] = ev.refine(child.rows[w]) + tabu.violation(child.genes[w])
        w &= beats(cv, child.penalty, parent_v[i], parent_p[i], ties=True)
    won = np.flatnonzero(w)
    for k, isl in enumerate(islands):  # the winners replace their parents, island by island
        t = won[owner[i[won]] == k]
        if t.size == 0:
            continue
        j = i[t]
        s = slot[j]
        isl.x[s], isl.rows[s] = child.genes[t], child.rows[t]
        isl.violation[s], isl.penalty[s] = cv[t], child.penalty[t]
        if isl.coarse is not None:
            isl.coarse.violation[s] = tc.violation[j]
            isl.coarse.penalty[s] = tc.penalty[j]
        isl.win[s] = True
        isl._order = None


def _joined(parts: list[np.ndarray]) -> np.ndarray:
    """The islands' arrays end to end (the array itself for one island)."""
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


def _cauchy_scale(rng: np.random.Generator, mu: float, n: int) -> np.ndarray:
    """JADE's F: Cauchy(mu, 0.1), redrawn while <= 0, truncated to 1."""
    f = mu + 0.1 * rng.standard_cauchy(n)
    bad = f <= 0
    while bad.any():
        f[bad] = mu + 0.1 * rng.standard_cauchy(int(bad.sum()))
        bad = f <= 0
    return np.minimum(f, 1.0)


def _two_others(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """r1 != i and r2 != i, r1 (when the population allows it), uniformly."""
    i = np.arange(n)
    if n < 3:
        return (i + 1) % n, (i + 1) % n
    r1 = (i + 1 + rng.integers(0, n - 1, n)) % n
    r2 = rng.integers(0, n - 2, n)
    # skip i and r1: map r2 onto the n - 2 other indices in order
    a, b = np.minimum(i, r1), np.maximum(i, r1)
    r2 = r2 + (r2 >= a)
    r2 = r2 + (r2 >= b)
    return r1, r2
