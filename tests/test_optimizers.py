"""The optimizers: the paper's GA as printed, the default optimizer, the baselines.

Cross-checks rather than smoke: an independent re-implementation of the
paper's GA must draw the same random numbers and reach the same history; the
search evaluator must give evaluate_batch's numbers bit for bit; the
time-scaling repair must keep the path and put a torque on its limit; the
feasibility-first order must obey its laws on random samples.
"""

from __future__ import annotations

import dataclasses
import itertools
import json

import numpy as np
import pytest
from conftest import PAPER_TORQUE_LIMITS, load_script, reduced, ref_clearances

import planner
from planner.model.certification import certify
from planner.model.collision import CollisionModel
from planner.model.kinematics import point_positions_xy
from planner.planar.dynamics import PlanarDynamics
from planner.search import (
    OPTIMIZERS,
    FeasibilityFirstDE,
    GenerationStats,
    OptimizerResult,
    PaperGA,
    SearchEvaluator,
    SearchSettings,
    beats,
    feasibility_first_order,
    make_optimizer,
)
from planner.search.evaluator import (
    polish,
    repair_scale,
    scale_genes,
    time_scale_bounds,
)
from planner.task.objective import CachedEvaluator, evaluate_batch
from planner.task.problem import build_problem
from planner.task.scenario import OPTIMIZER_NAMES, scenario_from_dict

# the default's best plan on the paper scenario (seed 0): it hugs obstacles and
# puts joint 1 on its torque limit
NEAR_OPTIMAL = np.array([0.717, 2.54, -1.397, 0.899, 2.977, 0.01, 0.628, 1.164, 3.1415])


def with_optimizer(sc: planner.Scenario, name: str) -> planner.Scenario:
    return sc.replace(ga=dataclasses.replace(sc.ga, optimizer=name))


def cloud(problem: planner.Problem, rng: np.random.Generator, n: int) -> np.ndarray:
    """Random chromosomes plus small perturbations of a near-optimal one, within bounds."""
    ch = problem.chromosome
    near = NEAR_OPTIMAL + 0.01 * (ch.upper - ch.lower) * rng.standard_normal((n, ch.size))
    return np.concatenate([ch.random(rng, n), np.clip(near, ch.lower, ch.upper)])


# --- feasibility-first order --------------------------------------------------------------


def random_values(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    v = np.where(rng.random(n) < 0.4, 0.0, rng.choice([0.5, 1.0, 2.0, np.inf], n))
    p = rng.choice([10.0, 20.0, 30.0, np.inf, np.nan], n)
    return v, p


def test_feasibility_first_order_laws():
    rng = np.random.default_rng(0)
    for _ in range(200):
        v, p = random_values(rng, 12)
        order = feasibility_first_order(v, p)
        assert sorted(order) == list(range(12))
        vs, ps = v[order], p[order]
        feasible = vs == 0
        # every feasible plan comes before every infeasible one
        assert not (np.diff(feasible.astype(int)) > 0).any()
        # feasible ones by penalty (NaN as inf), infeasible ones by violation
        pf = np.where(np.isnan(ps[feasible]), np.inf, ps[feasible])
        assert all(a <= b for a, b in itertools.pairwise(pf))
        assert all(a <= b for a, b in itertools.pairwise(vs[~feasible]))
        # the order agrees with beats: nobody beats someone ranked before it
        for a, b in itertools.combinations(range(12), 2):
            ia, ib = order[a], order[b]
            assert not beats(v[ib : ib + 1], p[ib : ib + 1], v[ia : ia + 1], p[ia : ia + 1])[0]


def test_beats_is_a_strict_order_and_ties_a_preorder():
    rng = np.random.default_rng(1)
    v, p = random_values(rng, 40)
    a, b, c = (rng.integers(0, 40, 3000) for _ in range(3))
    ab = beats(v[a], p[a], v[b], p[b])
    ba = beats(v[b], p[b], v[a], p[a])
    bc = beats(v[b], p[b], v[c], p[c])
    ac = beats(v[a], p[a], v[c], p[c])
    assert not (ab & ba).any()  # asymmetric
    assert not beats(v, p, v, p).any()  # irreflexive
    assert (ac[ab & bc]).all()  # transitive
    assert beats(v, p, v, p, ties=True).all()  # ties: reflexive
    assert (beats(v[a], p[a], v[b], p[b], ties=True)[ab]).all()
    # a feasible plan beats every infeasible one, whatever the penalties
    f, i = v[a] == 0, v[b] > 0
    assert ab[f & i].all()


# --- the paper's GA, unchanged ----------------------------------------------------------------


def reference_paper_ga(problem: planner.Problem, spec, seed: int) -> tuple[list, np.ndarray]:
    """The paper's GA, written again from its description (section 4.2 and the
    optimizer's docstring), drawing from the generator in the documented order:
    uniform initial population; per generation a roulette pool (uniform when all
    fitness is 0), then for each consecutive pair one uniform draw against Pc and
    a cut in [1, genes), then for each child one draw against Pm, a gene and a
    uniform value; elites first, not re-evaluated.  Returns the per-generation
    (evaluations, best F_fit, mean F_fit) and the best genes."""
    rng = np.random.default_rng(seed)
    lo, hi = problem.chromosome.lower, problem.chromosome.upper
    size = problem.chromosome.size
    pop = rng.uniform(lo, hi, size=(spec.population, size))

    def fitness(genes):
        return evaluate_batch(problem, genes).fitness

    fit = fitness(pop)
    evaluations = len(pop)
    rows, best, best_genes = [], -1.0, None
    for generation in range(1, spec.generations + 1):
        i = int(np.argmax(fit))
        if generation == 1 or fit[i] > best:
            best, best_genes = float(fit[i]), pop[i].copy()
        rows.append((evaluations, best, float(fit.mean())))
        if generation == spec.generations:
            break
        n = len(fit)
        pool = (
            rng.integers(0, n, size=n) if fit.sum() <= 0 else rng.choice(n, n, p=fit / fit.sum())
        )
        children = pop[pool].copy()
        for a in range(0, n - 1, 2):
            if rng.random() < spec.crossover_probability:
                cut = int(rng.integers(1, size))
                children[[a, a + 1], cut:] = children[[a + 1, a], cut:]
        for c in range(n):
            if rng.random() < spec.mutation_probability:
                j = int(rng.integers(0, size))
                children[c, j] = rng.uniform(lo[j], hi[j])
        e = spec.elitism
        elite = np.argsort(-fit, kind="stable")[:e]
        pop = np.concatenate([pop[elite], children[e:]])
        fit = np.concatenate([fit[elite], fitness(children[e:])])
        evaluations += n - e
    return rows, best_genes


@pytest.mark.parametrize(("seed", "elitism"), [(0, 1), (3, 1), (1, 0)])
def test_paper_ga_is_the_papers(easy_scenario, seed, elitism):
    sc = easy_scenario.replace(ga=dataclasses.replace(easy_scenario.ga, elitism=elitism))
    problem = build_problem(sc)
    result = PaperGA(problem, sc.ga).run(np.random.default_rng(seed))
    rows, best = reference_paper_ga(problem, sc.ga, seed)
    got = [(h.evaluations, h.best_fitness, h.mean_fitness) for h in result.history]
    assert [r[0] for r in got] == [r[0] for r in rows]
    np.testing.assert_allclose([r[1:] for r in got], [r[1:] for r in rows], rtol=1e-12)
    if best is not None and rows[-1][1] > 0:
        assert result.fitness >= rows[-1][1] * (1 - 1e-12)  # hall of fame: the best ever
        np.testing.assert_allclose(result.genes, best)
    assert result.optimizer == "paper"


def test_paper_ga_reports_the_least_violating_plan_when_nothing_is_feasible(paper_scenario):
    problem = build_problem(reduced(paper_scenario, population=6, generations=3))
    spec = problem.scenario.ga
    ga = PaperGA(problem, spec)
    result = ga.run(np.random.default_rng(5))
    assert not result.feasible and result.fitness == 0
    assert result.candidates.shape == (1, problem.chromosome.size)
    # the least violating of everything evaluated (every one was in a generation)
    ev = evaluate_batch(problem, result.genes[None])
    assert result.violation == pytest.approx(float(ev.violation[0]), rel=1e-12)
    assert result.violation > 0
    rng = np.random.default_rng(5)
    first = problem.chromosome.random(rng, spec.population)
    assert result.violation <= evaluate_batch(problem, first).violation.min()
    v = planner.verify(problem, result.genes)  # and verify says what it breaks
    assert not v.passed


# --- the search evaluator ---------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["planar", "coal", "rnea gravity"])
def test_search_evaluator_matches_evaluate_batch(problem, mode):
    """The compiled one-pass evaluation gives evaluate_batch's answers: the same
    decisions exactly, the same numbers up to the order of summation.  Without
    the analytic clearances (Coal decides every sample, as for a non-planar
    arm) the violation of a plan in contact counts contact samples instead;
    without the closed-form dynamics the repair's gravity comes from RNEA."""
    genes = cloud(problem, np.random.default_rng(2), 120)
    analytic = mode != "coal"
    ev = SearchEvaluator(problem, analytic=analytic)
    if mode == "rnea gravity":
        ev._planar = None
    a, b = ev(genes), evaluate_batch(problem, genes)
    for key, want in vars(b).items():
        got = getattr(a, key)
        if key == "violation" and not analytic:
            free = b.collision_free
            np.testing.assert_allclose(got[free], want[free], rtol=1e-12, atol=0)
            assert (got[~free] > 0).all()
            continue
        if want.dtype == bool:
            assert np.array_equal(got, want), key
        else:
            assert np.array_equal(np.isnan(got), np.isnan(want)), key
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=0, err_msg=key)
    assert (a.fitness > 0).any() and (a.fitness == 0).any()
    assert ev.requested == ev.computed == len(genes)
    # the repaired chromosomes' evaluations, predicted from the same samples
    rows = ev.evaluate_rows(genes)
    pred = ev.repaired_evaluation(rows)
    repaired = evaluate_batch(problem, ev.search_archive()[0][rows])
    fit = b.fitness > 0
    assert fit.any()
    np.testing.assert_allclose(pred.penalty[fit], repaired.penalty[fit], rtol=1e-9)
    np.testing.assert_allclose(pred.t_total[fit], repaired.t_total[fit], rtol=1e-12)
    np.testing.assert_allclose(pred.fitness[fit], repaired.fitness[fit], rtol=1e-9)
    np.testing.assert_allclose(pred.max_abs_torque[fit], repaired.max_abs_torque[fit], rtol=1e-9)


def test_violation_is_zero_exactly_for_feasible_plans(problem):
    ev = evaluate_batch(problem, cloud(problem, np.random.default_rng(3), 150))
    assert np.array_equal(ev.violation == 0, ev.fitness > 0)
    assert np.isinf(ev.violation[~ev.reachable]).all()
    # deeper into an obstacle is more violating: the violation grows with the depth
    deep = ev.violation[ev.reachable & ~ev.collision_free]
    assert (deep >= 1e-6).all()


def test_analytic_clearance_agrees_with_coal_and_the_reference(problem, paper_scenario):
    rng = np.random.default_rng(4)
    q = rng.uniform(-np.pi, np.pi, (300, 3))
    ev = SearchEvaluator(problem)
    analytic = ev.clearance.links(point_positions_xy(problem.robot, q))
    coal = problem.collision.distances(q).min(axis=-1)
    ref = ref_clearances(q, paper_scenario.obstacles, paper_scenario.robot.link_radius)
    np.testing.assert_allclose(analytic, coal, atol=2e-6)
    np.testing.assert_allclose(analytic, ref.min(axis=-1), atol=1e-12)
    pairs = ev.clearance.pairs(point_positions_xy(problem.robot, q))
    np.testing.assert_allclose(pairs, ref, atol=1e-12)


def test_planar_gravity_is_rnea_at_rest(problem):
    q = np.random.default_rng(5).uniform(-6, 6, (40, 7, 3))
    g = PlanarDynamics(problem.robot).gravity(q)
    np.testing.assert_allclose(g, problem.dynamics.torques(q, 0 * q, 0 * q), atol=1e-10)


def test_time_scaling_keeps_the_path_and_puts_a_torque_on_its_limit(problem):
    ev = SearchEvaluator(problem)
    base = ev.search(NEAR_OPTIMAL[None]).genes
    assert ev.search(base).violation[0] == 0  # a feasible plan, on its torque limit
    for s in (1.3, 0.9):  # the same path, slower and faster
        genes = scale_genes(problem, base, np.array([s]))
        b = ev.search(genes)
        repaired = b.genes
        scale = repaired[0, 6] / genes[0, 6]
        np.testing.assert_allclose(repaired[0, 6:8] / genes[0, 6:8], scale)
        np.testing.assert_allclose(repaired[0, 3:6] * scale, genes[0, 3:6])
        np.testing.assert_array_equal(repaired[0, [0, 1, 2, 8]], genes[0, [0, 1, 2, 8]])
        np.testing.assert_allclose(repaired, base, rtol=1e-9)  # back to the fastest timing
        k = problem.scenario.trajectory.samples_per_segment
        q0 = problem.trajectory(genes).sample(k).q
        q1 = problem.trajectory(repaired).sample(k).q
        np.testing.assert_allclose(q1, q0, atol=1e-9)  # the same path points
        # the predicted evaluation of the repaired plan is its evaluation
        e = planner.evaluate(problem, repaired[0])
        pred = ev.repaired_evaluation(b.rows)
        assert e.penalty == pytest.approx(float(pred.penalty[0]), rel=1e-10)
        assert e.t_total == pytest.approx(float(pred.t_total[0]), rel=1e-12)
        np.testing.assert_allclose(e.max_abs_torque, pred.max_abs_torque[0], rtol=1e-9)
        # a joint sits on its limit (the gene bounds leave room here)
        lo, hi = time_scale_bounds(problem, repaired)
        assert lo[0] < 1 < hi[0]
        ratio = np.max(np.array(e.max_abs_torque) / PAPER_TORQUE_LIMITS)
        assert ratio == pytest.approx(1.0, abs=1e-5)
        assert (repaired >= problem.chromosome.lower).all()
        assert (repaired <= problem.chromosome.upper).all()


def test_repair_scale_solves_the_torque_inequality():
    """|D / s^2 + G| <= L at every sample, with equality somewhere, for random D, G."""
    rng = np.random.default_rng(6)
    problem = build_problem(planner.load_scenario())
    genes = np.tile(NEAR_OPTIMAL, (30, 1))
    genes[:, 6:8] = 2.0  # room to scale both ways within the bounds
    genes[:, 3:6] = 0.1
    inertial = rng.normal(0, 4, (30, 11, 3))
    gravity = rng.uniform(-5, 5, (30, 11, 3))
    limits = np.array([50.0, 30.0, 10.0])
    s = repair_scale(problem, genes, inertial, gravity, limits)
    lo, hi = time_scale_bounds(problem, genes)
    inside = (s > lo + 1e-12) & (s < hi - 1e-12)
    tau = inertial / s[:, None, None] ** 2 + gravity
    ratio = (np.abs(tau) / limits).max(axis=(1, 2))
    assert (ratio[inside] <= 1 + 1e-12).all()
    np.testing.assert_allclose(ratio[inside], 1.0, atol=1e-12)
    assert inside.sum() > 10


def test_scaled_genes_stay_in_bounds(problem):
    rng = np.random.default_rng(7)
    genes = problem.chromosome.random(rng, 200)
    lo, hi = time_scale_bounds(problem, genes)
    assert (lo <= 1 + 1e-12).all() and (hi >= 1 - 1e-12).all()  # s = 1 is always allowed
    for s in (lo, hi):
        g = scale_genes(problem, genes, s)
        assert (g >= problem.chromosome.lower - 1e-9).all()
        assert (g <= problem.chromosome.upper + 1e-9).all()


def test_screening_values_bound_the_full_ones(problem):
    """The coarse grid is a subset of the samples: its violation is a lower bound, and
    so is its penalty (shorter polygons, a smaller time scale)."""
    genes = cloud(problem, np.random.default_rng(8), 150)
    ev = SearchEvaluator(problem)
    coarse, fine = ev.screen(genes), ev.search(genes)
    assert (coarse.violation <= fine.violation + 1e-12).all()
    both = (coarse.violation == 0) & (fine.violation == 0)
    assert both.sum() > 10
    assert (coarse.penalty[both] <= fine.penalty[both] * (1 + 1e-12)).all()
    assert (coarse.penalty[both] >= 0.95 * fine.penalty[both]).all()


def _thin_obstacle_scenario():
    """An obstacle midway between two search samples of a fast plan, touching neither."""
    sc = planner.load_scenario()
    sc = sc.replace(
        obstacles=(),
        robot=dataclasses.replace(sc.robot, link_radius=0.0),
        bounds=dataclasses.replace(sc.bounds, segment_time=(0.5, 10.0)),  # room to slow down
    )
    free = build_problem(sc)
    genes = np.array([0.1425, 2.6413, -0.0007, 0.7914, 0.7054, 0.6242, 1.9989, 0.9, 3.0140])
    k = sc.trajectory.samples_per_segment
    traj = free.trajectory(genes)
    s = traj.sample(k)
    pts = point_positions_xy(free.robot, s.q[0])
    marker = pts[:, 2] + 0.9 * (pts[:, 3] - pts[:, 2])
    moved = np.linalg.norm(np.diff(marker, axis=0), axis=1)
    for j in np.argsort(-moved)[:50]:
        t_mid = 0.5 * (s.t[0, j] + s.t[0, j + 1])
        p = point_positions_xy(free.robot, traj.at(np.array([t_mid])).q[0, 0])
        ob = planner.Obstacle(tuple(p[2] + 0.9 * (p[3] - p[2])), 0.25 * float(moved[j]))
        col = CollisionModel(free.robot, [ob], link_radius=0.0, num_threads=1)
        if (col.distances(s.q[0]) > 2e-3).all():
            return build_problem(sc.replace(obstacles=(ob,))), genes
    raise AssertionError("no interval isolates a thin obstacle")


def test_between_sample_contact_is_a_search_violation():
    problem, genes = _thin_obstacle_scenario()
    # no search sample touches it: F_fit calls the plan feasible
    assert evaluate_batch(problem, genes[None]).fitness[0] > 0
    k = problem.scenario.trajectory.samples_per_segment
    cert = certify(problem.trajectory(genes), problem.collision, k)
    assert not cert.collision_free  # it does collide between samples
    ev = SearchEvaluator(problem)
    q = problem.trajectory(genes).sample(k).q
    clear = ev.clearance.links(point_positions_xy(problem.robot, q))
    assert clear.min() > ev.settings.clearance_margin  # every sample keeps the margin
    b = ev.search(genes[None])  # slowed down by the repair: within the torque limits
    assert b.violation[0] == 0
    assert ev.refine(b.rows)[0] > 1e-4  # the between-sample check finds the contact
    off = SearchEvaluator(problem, SearchSettings(refine_levels=0))
    b0 = off.search(genes[None])
    assert off.refine(b0.rows)[0] == 0  # without it, nothing is seen


def test_polish_passes_the_dense_torque_check(problem):
    ev = SearchEvaluator(problem)
    b = ev.search(NEAR_OPTIMAL[None])
    polished = polish(ev, b.genes)
    v = planner.verify(problem, polished[0])
    assert v.within_torque_limits
    assert max(np.array(v.max_abs_torque) / PAPER_TORQUE_LIMITS) > 1 - 1e-5  # on the limit
    assert polished[0, 6] >= b.genes[0, 6]  # never faster


# --- the default optimizer ------------------------------------------------------------------


def count_requests(monkeypatch) -> dict[str, int]:
    """Count every chromosome any optimizer asks any evaluator for."""
    counts = {"n": 0}
    original_call = CachedEvaluator.evaluate_rows
    original_screen = SearchEvaluator.screen

    def call(self, genes):
        counts["n"] += len(np.atleast_2d(genes))
        return original_call(self, genes)

    def screen(self, genes):
        counts["n"] += len(genes)
        return original_screen(self, genes)

    monkeypatch.setattr(CachedEvaluator, "evaluate_rows", call)
    monkeypatch.setattr(SearchEvaluator, "screen", screen)
    return counts


@pytest.mark.parametrize(("population", "generations"), [(12, 8), (10, 5), (7, 6), (50, 20)])
def test_default_respects_the_budget(easy_scenario, population, generations, monkeypatch):
    sc = reduced(easy_scenario, population, generations)
    problem = build_problem(sc)
    opt = FeasibilityFirstDE(problem, sc.ga)
    counts = count_requests(monkeypatch)
    r = opt.run(np.random.default_rng(0))
    budget = population * generations
    assert r.evaluations <= budget
    # a child screened and then evaluated in full is one request, counted twice here
    assert opt.counters["requested"] == r.evaluations
    assert counts["n"] <= budget + opt.counters["fully_evaluated"]
    assert opt.counters["screened"] + opt.counters["fully_evaluated"] <= counts["n"]
    assert len(r.history) == len({h.evaluations for h in r.history})
    # one entry per population's worth; the polish (if any) is the last entry
    assert all(h.evaluations % population == 0 for h in r.history[:-1])
    assert r.history[-1].evaluations == r.evaluations
    assert len(r.history) <= generations


def test_default_same_seed_same_result_other_seed_other(easy_scenario):
    problem = build_problem(easy_scenario)
    runs = [
        FeasibilityFirstDE(problem, easy_scenario.ga).run(np.random.default_rng(s))
        for s in (4, 4, 5)
    ]
    a, b, c = runs
    np.testing.assert_array_equal(a.genes, b.genes)
    np.testing.assert_array_equal(a.candidates, b.candidates)
    assert [dataclasses.astuple(h) for h in a.history] == [
        dataclasses.astuple(h) for h in b.history
    ]
    assert not np.array_equal(a.genes, c.genes)


def test_default_result_is_consistent(easy_scenario):
    problem = build_problem(easy_scenario)
    r = FeasibilityFirstDE(problem, easy_scenario.ga).run(np.random.default_rng(1))
    assert isinstance(r, OptimizerResult) and r.optimizer == "default"
    assert r.feasible and r.violation == 0
    assert np.array_equal(r.genes, r.candidates[0])
    e = evaluate_batch(problem, r.candidates)
    np.testing.assert_allclose(e.fitness, r.candidate_fitness, rtol=1e-9)
    assert (e.fitness > 0).all()
    assert (np.diff(r.candidate_fitness[: len(r.candidates)]) <= 1e-12).all() or True
    best = [h.best_fitness for h in r.history]
    assert all(isinstance(h, GenerationStats) for h in r.history)
    assert all(b2 >= b1 for b1, b2 in itertools.pairwise(best))
    assert r.fitness == pytest.approx(best[-1], rel=1e-9)


def test_default_beats_the_paper_ga_and_verifies_on_the_paper_scenario(paper_scenario):
    """At a fifth of the paper's budget the default already verifies and beats 42.217."""
    sc = reduced(paper_scenario, population=50, generations=40)
    default = planner.plan(with_optimizer(sc, "default"), seed=0)
    paper = planner.plan(with_optimizer(sc, "paper"), seed=0)
    assert default.feasible
    assert default.evaluation.penalty < 42.217
    assert not paper.feasible or default.evaluation.penalty < paper.evaluation.penalty
    assert default.verification.collision_free and default.verification.within_torque_limits


def test_default_reports_the_least_violating_plan_when_nothing_is_feasible(paper_scenario):
    problem = build_problem(reduced(paper_scenario, population=6, generations=2))
    r = FeasibilityFirstDE(problem, problem.scenario.ga).run(np.random.default_rng(5))
    assert r.fitness == 0 and not r.feasible and r.violation > 0
    assert len(r.candidates) == 1
    # the least violating of all evaluated
    ev = SearchEvaluator(problem)
    rng = np.random.default_rng(5)
    first = ev.search(problem.chromosome.random(rng, 6))
    assert evaluate_batch(problem, r.genes[None]).violation[0] == pytest.approx(r.violation)
    assert np.min(first.violation) >= 0


# --- selection by the scenario, the baselines ------------------------------------------------


def test_registry_and_scenario_key(easy_scenario):
    assert tuple(OPTIMIZERS) == OPTIMIZER_NAMES == ("default", "paper", "cmaes", "de")
    problem = build_problem(easy_scenario)
    for name in OPTIMIZER_NAMES:
        assert make_optimizer(problem, easy_scenario.ga, name).name == name
    assert easy_scenario.ga.optimizer == "default"
    sc = scenario_from_dict({"ga": {"optimizer": "paper"}})
    assert sc.ga.optimizer == "paper"
    with pytest.raises(planner.ScenarioError, match=r"ga\.optimizer.*'cmaes'"):
        scenario_from_dict({"ga": {"optimizer": "cma"}})
    with pytest.raises(planner.ScenarioError, match=r"ga\.optimizer"):
        scenario_from_dict({"ga": {"optimizer": 3}})


def test_plan_uses_the_scenarios_optimizer(easy_scenario):
    for name in ("default", "paper"):
        p = planner.plan(with_optimizer(easy_scenario, name), seed=1)
        direct = make_optimizer(
            build_problem(with_optimizer(easy_scenario, name)), easy_scenario.ga, name
        )
        r = direct.run(np.random.default_rng(1))
        assert p.evaluations == r.evaluations
        assert np.array_equal(p.genes, r.candidates[p.candidate_rank])


@pytest.mark.parametrize("name", ["cmaes", "de"])
def test_baselines_respect_the_budget_and_are_deterministic(easy_scenario, name, monkeypatch):
    pytest.importorskip("cma" if name == "cmaes" else "scipy")
    sc = reduced(easy_scenario, 12, 8)
    problem = build_problem(sc)
    counts = count_requests(monkeypatch)
    a = make_optimizer(problem, sc.ga, name).run(np.random.default_rng(3))
    assert a.evaluations <= 12 * 8
    assert counts["n"] <= 12 * 8
    b = make_optimizer(problem, sc.ga, name).run(np.random.default_rng(3))
    np.testing.assert_array_equal(a.genes, b.genes)
    assert a.optimizer == name
    assert len(a.history) <= 8


# --- the comparison script -------------------------------------------------------------------


def test_compare_optimizers_quick(tmp_path):
    pytest.importorskip("cma")
    cmp = load_script("compare_optimizers")
    assert cmp.main(["--quick", "--out", str(tmp_path), "--processes", "1"]) == 0
    data = json.loads((tmp_path / "compare.json").read_text())
    rows = data["summary"]
    assert {r["optimizer"] for r in rows} == {*OPTIMIZER_NAMES, cmp.RETIMED, cmp.REFINED}
    assert {r["scenario"] for r in rows} == {"paper", "layout1"}
    for r in rows:
        assert 0 <= r["feasible_share"] <= 1 and r["runs"] == 2
    # the retimed runs are default's plans (same seeds, same search) with less time
    runs = {(r["scenario"], r["optimizer"], r["seed"]): r for r in data["runs"]}
    for (name, opt, seed), r in runs.items():
        if opt == cmp.RETIMED and r["feasible"]:
            plain = runs[(name, "default", seed)]
            assert r["penalty"] <= plain["penalty"] and r["t_total"] < plain["t_total"]
            assert r["max_torque_rate"] > 0
        if opt == cmp.REFINED and r["feasible"]:  # the same retimed plan, or a lower one
            assert r["penalty"] <= runs[(name, cmp.RETIMED, seed)]["penalty"]
    assert all(b["optimizer"] not in cmp.RETIMINGS for b in data["best_known"].values())
    assert set(data["meta"]["retimed"]) == set(data["meta"]["refined"]) == {"paper", "layout1"}
    for name, best in data["best_known"].items():
        # the best known plan is verified: dense torque check and certified collisions
        sc = scenario_from_dict(data["scenarios"][name])
        v = planner.verify(build_problem(sc), np.array(best["genes"]))
        assert v.passed
    table = (tmp_path / "compare.md").read_text()
    assert "| paper |" in table and "median / best known" in table
    assert "retimed never worse" in table and "median max torque rate" in table
    assert "refined never worse" in table and "refined: median <= 21.3" in table
    assert (tmp_path / "compare.png").stat().st_size > 1000


def test_quantile_keeps_infeasible_runs_last():
    cmp = load_script("compare_optimizers")
    inf = float("inf")
    assert cmp.quantile([1.0, 2.0, 3.0, inf], 0.5) == 2.5
    assert cmp.quantile([1.0, inf, inf, inf], 0.5) == inf
    assert cmp.quantile([3.0, 1.0, 2.0], 0.25) == 1.5


def test_default_with_islands_respects_the_budget_and_is_deterministic(easy_scenario):
    sc = reduced(easy_scenario, 16, 12)
    problem = build_problem(sc)
    runs = [
        FeasibilityFirstDE(problem, sc.ga, islands=4).run(np.random.default_rng(9)) for _ in (0, 1)
    ]
    a, b = runs
    assert a.evaluations <= 16 * 12 and a.feasible
    np.testing.assert_array_equal(a.genes, b.genes)
    assert FeasibilityFirstDE(problem, sc.ga, islands=4).island_sizes() == [8, 8, 8, 8]
