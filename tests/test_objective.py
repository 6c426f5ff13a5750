"""The paper's objective (eqs 37-44) against a hand computation at the search's samples."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import (
    PAPER_TORQUE_LIMITS,
    poly_eval,
    ref_clearances,
    ref_tip,
    ref_torque,
    solve_polynomial,
)

import planner
from planner.model.kinematics import inverse_kinematics
from planner.task.problem import build_problem


def goal_configuration(problem, theta_g: float) -> np.ndarray:
    """The package's goal IK, pinned down independently: E at the goal, last link at
    theta_g, the scenario's elbow branch, theta1 wrapped to (-pi, pi]."""
    q = problem.goal_configurations(np.array([theta_g]))[0][0]
    np.testing.assert_allclose(ref_tip(q), problem.goal, atol=1e-9)
    assert q.sum() == pytest.approx(theta_g, abs=1e-12)
    assert q[1] >= 0 and -np.pi < q[0] <= np.pi
    return q


def hand_samples(problem, genes: np.ndarray, k: int) -> tuple[np.ndarray, ...]:
    """Sample the one-via trajectory from per-joint linear solves: t, q, qd, qdd."""
    n = 3
    q_via, v_via = genes[:n], genes[n : 2 * n]
    T = genes[2 * n : 2 * n + 2]
    q_goal = goal_configuration(problem, genes[-1])
    seg1 = [
        solve_polynomial([problem.q_start[j], 0, 0], [q_via[j], v_via[j]], T[0]) for j in range(n)
    ]
    a_via = [poly_eval(c, T[0])[2] for c in seg1]
    seg2 = [
        solve_polynomial([q_via[j], v_via[j], a_via[j]], [q_goal[j], 0, 0], T[1]) for j in range(n)
    ]
    rows = []
    for s, (segment, Ts) in enumerate([(seg1, T[0]), (seg2, T[1])]):
        taus = Ts * np.arange(k + (s == 1)) / k  # shared boundary sample, then the goal
        for tau in taus:
            vals = np.array([poly_eval(c, tau) for c in segment])  # (n, 3)
            rows.append((s * T[0] + tau, vals[:, 0], vals[:, 1], vals[:, 2]))
    t, q, qd, qdd = (np.array(x) for x in zip(*rows, strict=True))
    return t, q, qd, qdd


def hand_indices(problem, genes: np.ndarray, k: int) -> dict:
    sc = problem.scenario
    t, q, qd, qdd = hand_samples(problem, genes, k)
    assert len(t) == 2 * k + 1
    tau = np.array([ref_torque(*s) for s in zip(q, qd, qdd, strict=True)])
    f_torque = np.maximum(np.abs(tau) - PAPER_TORQUE_LIMITS, 0).sum()
    f_theta = np.abs(np.diff(q, axis=0)).sum()  # eq. 40
    f_traj = np.linalg.norm(np.diff(ref_tip(q), axis=0), axis=1).sum()  # eq. 41
    t_total = genes[6] + genes[7]  # eq. 42
    w = sc.weights
    penalty = (
        w.torque * f_torque
        + w.joint_distance * f_theta
        + w.path_length * f_traj
        + w.time * t_total
    )  # eq. 37
    clear = ref_clearances(q, sc.obstacles, sc.robot.link_radius)  # (N, links, obstacles)
    within = bool(np.all(np.abs(q) <= 2 * np.pi))
    return dict(
        t_total=t_total,
        f_theta=f_theta,
        f_traj=f_traj,
        f_torque=f_torque,
        penalty=penalty,
        collision_free=bool((clear > 0).all()),
        within=within,
        boundary=float(np.abs(clear).min()),
        max_abs_torque=np.abs(tau).max(axis=0),
        min_clearance=clear.min(axis=(0, 1)),
    )


def find_individual(problem, rng, want_free: bool) -> tuple[np.ndarray, dict]:
    """A random reachable individual within the joint limits, collision-free or not by the
    hand computation (candidates are pre-screened with the package, then checked by hand)."""
    k = problem.scenario.trajectory.samples_per_segment
    pop = problem.chromosome.random(rng, 4000)
    b = planner.evaluate_batch(problem, pop)
    screen = b.reachable & b.within_joint_limits & (b.collision_free == want_free)
    for g in pop[screen][:20]:
        h = hand_indices(problem, g, k)
        if h["collision_free"] == want_free and h["boundary"] > 1e-4 and h["within"]:
            return g, h
    raise AssertionError("no suitable random individual found")


def test_paper_chromosome_layout(problem):
    ch = problem.chromosome
    assert ch.size == 9
    assert ch.names == (
        "theta1",
        "theta2",
        "theta3",
        "theta_dot1",
        "theta_dot2",
        "theta_dot3",
        "t1",
        "t2",
        "theta_g",
    )
    g = np.arange(1.0, 10.0)
    d = ch.decode(g[None])
    np.testing.assert_array_equal(d.q_via[0, 0], [1, 2, 3])
    np.testing.assert_array_equal(d.v_via[0, 0], [4, 5, 6])
    np.testing.assert_array_equal(d.durations[0], [7, 8])
    assert d.theta_g[0] == 9
    assert ch.as_dict(g) == dict(zip(ch.names, g, strict=True))
    rng = np.random.default_rng(0)
    pop = ch.random(rng, 200)
    assert np.all((pop >= ch.lower) & (pop <= ch.upper))


def test_evaluate_matches_hand_computation_collision_free(problem):
    rng = np.random.default_rng(123)
    genes, h = find_individual(problem, rng, want_free=True)
    e = planner.evaluate(problem, genes)
    assert e.collision_free and e.reachable and e.within_joint_limits and e.feasible
    for key in ("t_total", "f_theta", "f_traj", "f_torque", "penalty"):
        assert getattr(e, key) == pytest.approx(h[key], rel=1e-9, abs=1e-9), key
    assert e.fitness == pytest.approx(1.0 / h["penalty"], rel=1e-9)  # eq. 43, f_ob = 1
    np.testing.assert_allclose(e.max_abs_torque, h["max_abs_torque"], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(e.min_clearance, h["min_clearance"], atol=1e-5)
    assert min(e.min_clearance) > 0
    assert e.genes == problem.chromosome.as_dict(genes)


def test_evaluate_matches_hand_computation_colliding(problem):
    rng = np.random.default_rng(321)
    genes, h = find_individual(problem, rng, want_free=False)
    e = planner.evaluate(problem, genes)
    assert not e.collision_free and not e.feasible
    assert e.fitness == 0.0  # eq. 44: f_ob = 0
    assert e.penalty == pytest.approx(h["penalty"], rel=1e-9)
    assert min(e.min_clearance) < 0


def test_torque_excess_counts_only_above_the_limits(problem):
    """A fast individual exceeds the limits; f_torque equals the hand sum of the excess."""
    genes = np.array([0.5, 1.0, 0.5, 3.0, -3.0, 3.0, 0.5, 0.5, 2.5])
    h = hand_indices(problem, genes, problem.scenario.trajectory.samples_per_segment)
    assert h["f_torque"] > 1.0
    e = planner.evaluate(problem, genes)
    assert e.f_torque == pytest.approx(h["f_torque"], rel=1e-9)
    assert e.penalty == pytest.approx(h["penalty"], rel=1e-9)


def test_via_point_through_an_obstacle(problem, paper_scenario):
    """E at obstacle 1's centre at the via time: no fitness, whatever the penalty."""
    ob = paper_scenario.obstacles[0]
    q_via = inverse_kinematics(problem.robot, np.array(ob.center), 1.0, "up")
    genes = np.concatenate([q_via, [0.0, 0.0, 0.0], [1.5, 1.5], [2.5]])
    e = planner.evaluate(problem, genes)
    assert e.reachable and not e.collision_free
    assert e.fitness == 0.0
    assert e.min_clearance[0] < -ob.radius + 1e-3  # E (the tip) is at the centre
    assert np.isfinite(e.penalty) and e.penalty > 0


def test_unreachable_goal_orientation(problem):
    """theta_g with the last link pointing at the base puts the wrist out of reach."""
    phi = float(np.arctan2(-problem.goal[1], -problem.goal[0]))  # link 3 points at the base
    wrist = problem.goal - 0.7 * np.array([np.cos(phi), np.sin(phi)])
    assert np.linalg.norm(wrist) > 1.2 + 0.9  # |P| = |E| + l3
    genes = np.array([0.5, 0.5, 0.5, 0.0, 0.0, 0.0, 1.0, 1.0, phi])
    e = planner.evaluate(problem, genes)
    assert not e.reachable and not e.feasible
    assert e.fitness == 0.0 and e.penalty == np.inf


def test_joint_limit_violation_zeroes_fitness(problem):
    genes = np.array([7.0, 0.5, 0.5, 0.0, 0.0, 0.0, 1.0, 1.0, 2.5])  # theta1 > 2 pi at the via
    e = planner.evaluate(problem, genes)
    assert e.reachable and not e.within_joint_limits
    assert e.fitness == 0.0


FIELDS = ("t_total", "f_theta", "f_traj", "f_torque", "penalty", "fitness")
FLAGS = ("collision_free", "reachable", "within_joint_limits")


def mixed_population(problem, rng) -> np.ndarray:
    """Random individuals plus some feasible and some colliding ones."""
    pop = problem.chromosome.random(rng, 300)
    b = planner.evaluate_batch(problem, pop)
    feasible = pop[b.fitness > 0][:3]
    colliding = pop[b.reachable & ~b.collision_free][:3]
    assert len(feasible) == 3 and len(colliding) == 3
    return np.concatenate([pop[:8], feasible, colliding])


def test_evaluate_batch_unpruned_equals_evaluate_each(easy_scenario):
    problem = build_problem(easy_scenario)
    rng = np.random.default_rng(99)
    pop = mixed_population(problem, rng)
    batch = planner.evaluate_batch(problem, pop, prune=False)
    assert len(batch) == len(pop)
    assert batch.reachable.any() and not batch.reachable.all()
    for i, g in enumerate(pop):
        e = planner.evaluate(problem, g)
        for key in FIELDS:
            np.testing.assert_allclose(
                getattr(batch, key)[i], getattr(e, key), rtol=1e-12, equal_nan=True, err_msg=key
            )
        for key in FLAGS:
            assert bool(getattr(batch, key)[i]) == getattr(e, key), key
        np.testing.assert_allclose(
            batch.max_abs_torque[i], e.max_abs_torque, rtol=1e-12, equal_nan=True
        )
    # take / concatenate keep individuals aligned
    idx = np.array([3, 0, 7])
    part = batch.take(idx)
    np.testing.assert_array_equal(part.penalty, batch.penalty[idx])
    both = planner.BatchEvaluation.concatenate([batch.take(idx[:1]), batch.take(idx[1:])])
    np.testing.assert_array_equal(both.fitness, part.fitness)


def test_evaluate_batch_pruned_keeps_fitness(easy_scenario):
    """Pruning skips torques of infeasible individuals: same fitness, flags and geometry."""
    problem = build_problem(easy_scenario)
    rng = np.random.default_rng(98)
    pop = mixed_population(problem, rng)
    full = planner.evaluate_batch(problem, pop, prune=False)
    pruned = planner.evaluate_batch(problem, pop)
    np.testing.assert_array_equal(pruned.fitness, full.fitness)
    for key in FLAGS:
        np.testing.assert_array_equal(getattr(pruned, key), getattr(full, key))
    for key in ("t_total", "f_theta", "f_traj"):
        np.testing.assert_array_equal(getattr(pruned, key), getattr(full, key))
    ok = full.fitness > 0
    assert ok.any() and (~ok).any()
    for key in ("f_torque", "penalty"):
        np.testing.assert_array_equal(getattr(pruned, key)[ok], getattr(full, key)[ok])
    np.testing.assert_array_equal(pruned.max_abs_torque[ok], full.max_abs_torque[ok])


def test_sampling_density_argument(problem):
    """A denser sampling keeps t_total and converges f_theta/f_traj (they are arc lengths)."""
    rng = np.random.default_rng(5)
    genes, _ = find_individual(problem, rng, want_free=True)
    coarse = planner.evaluate(problem, genes, samples_per_segment=10)
    fine = planner.evaluate(problem, genes, samples_per_segment=400)
    h = hand_indices(problem, genes, 10)
    assert coarse.f_traj == pytest.approx(h["f_traj"], rel=1e-9)
    assert coarse.t_total == fine.t_total
    # inscribed polylines are never longer than the curve they sample more finely
    assert coarse.f_traj <= fine.f_traj + 1e-12
    assert coarse.f_theta <= fine.f_theta + 1e-12


def test_evaluate_accepts_scenario_or_problem(paper_scenario, problem):
    genes = np.array([0.5, 1.0, 0.5, 0.2, -0.2, 0.1, 1.5, 1.5, 2.5])
    a = planner.evaluate(paper_scenario, genes)
    b = planner.evaluate(problem, genes)
    assert dataclasses.replace(a, min_clearance=()) == dataclasses.replace(b, min_clearance=())
    np.testing.assert_allclose(a.min_clearance, b.min_clearance, atol=1e-8)


@pytest.mark.parametrize(
    ("genes", "match"),
    [
        (np.zeros(8), "expected 9 genes"),
        (np.zeros((2, 3, 9)), "expected 9 genes"),
        (np.array([0, 0, 0, 0, 0, 0, 1.0, np.nan, 0]), "t2"),
        (np.array([0, 0, 0, 0, 0, 0, 0.0, 1.0, 0]), "t1"),
        (np.array([0, 0, 0, 0, 0, 0, 1.0, -1.0, 0]), "t2"),
    ],
)
def test_bad_genes_rejected(problem, genes, match):
    with pytest.raises(planner.GeneError, match=match):
        planner.evaluate(problem, genes)


def test_evaluate_rejects_a_batch(problem):
    with pytest.raises(ValueError, match="evaluate_batch"):
        planner.evaluate(problem, np.ones((2, 9)))
