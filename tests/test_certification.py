"""The certified collision check cannot miss a contact between samples."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import planner
from planner.model.certification import _travel_bound, certify, chain_reach
from planner.model.collision import CollisionModel
from planner.model.kinematics import point_positions_xy
from planner.task.scenario import Obstacle

# A fast, collision-free motion of the paper's arm (plan genes of seed 0,
# with the second segment shortened to make the swing faster).
GENES = np.array([0.1425, 2.6413, -0.0007, 0.7914, 0.7054, 0.6242, 1.9989, 0.9, 3.0140])


@pytest.fixture(scope="module")
def free_problem() -> planner.Problem:
    sc = planner.load_scenario()
    sc = sc.replace(
        obstacles=(),
        robot=dataclasses.replace(sc.robot, link_radius=0.0),
    )
    return planner.build_problem(sc)


def _thin_obstacle_between_samples(problem, k):
    """A thin obstacle on link 3, midway in time between two samples.

    Its radius is a quarter of how far that point of the link moves between
    the two samples, so neither of them touches it; among the fastest
    intervals, the first whose obstacle no other sample touches either.
    """
    traj = problem.trajectory(GENES)
    s = traj.sample(k)
    pts = point_positions_xy(problem.robot, s.q[0])
    marker = pts[:, 2] + 0.9 * (pts[:, 3] - pts[:, 2])  # 90 % along link 3
    moved = np.linalg.norm(np.diff(marker, axis=0), axis=1)
    for j in np.argsort(-moved)[:50]:
        t_mid = 0.5 * (s.t[0, j] + s.t[0, j + 1])
        p = point_positions_xy(problem.robot, traj.at(np.array([t_mid])).q[0, 0])
        obstacle = Obstacle(tuple(p[2] + 0.9 * (p[3] - p[2])), 0.25 * float(moved[j]))
        col = CollisionModel(problem.robot, [obstacle], link_radius=0.0, num_threads=1)
        if (col.distances(s.q[0]) > 0).all():
            return traj, s, int(j), obstacle
    raise AssertionError("no interval isolates a thin obstacle")


@pytest.mark.parametrize("k", [5, 50, 500])
def test_contact_strictly_between_samples_is_found(free_problem, k):
    traj, s, j, obstacle = _thin_obstacle_between_samples(free_problem, k)
    col = CollisionModel(free_problem.robot, [obstacle], link_radius=0.0, num_threads=1)
    # plain sampling misses it: every sample is clear, and Coal agrees
    d = col.distances(s.q[0])
    assert (d > 0).all()
    assert not col.collides(s.q[0]).any()
    cert = certify(traj, col, k, d)
    assert not cert.collision_free
    assert cert.contact_time is not None
    assert s.t[0, j] < cert.contact_time < s.t[0, j + 1]
    at = traj.at(np.array([cert.contact_time])).q[0, 0]
    assert col.distances(at).min() <= 0


def test_verify_reports_the_contact_the_samples_miss():
    sc = planner.load_scenario()
    sc0 = sc.replace(obstacles=(), robot=dataclasses.replace(sc.robot, link_radius=0.0))
    p0 = planner.build_problem(sc0)
    dense = sc.trajectory.samples_per_segment * sc.trajectory.verify_factor
    _, s, j, obstacle = _thin_obstacle_between_samples(p0, dense)
    p = planner.build_problem(sc0.replace(obstacles=(obstacle,)))
    v = planner.verify(p, GENES)
    assert v.samples_collision_free  # no dense sample touches it
    assert not v.collision_free and not v.passed
    assert v.first_contact is not None
    assert s.t[0, j] < v.first_contact.time < s.t[0, j + 1]
    assert v.first_contact.link == 3 and v.first_contact.obstacle == 1


def test_free_motion_is_certified_with_a_valid_lower_bound():
    sc = planner.load_scenario()
    p = planner.build_problem(sc)
    rng = np.random.default_rng(3)
    genes = None
    for _ in range(2000):  # a random collision-free individual
        g = p.chromosome.random(rng, 1)[0]
        if planner.evaluate(p, g, samples_per_segment=200).feasible:
            genes = g
            break
    assert genes is not None
    traj = p.trajectory(genes)
    cert = certify(traj, p.collision, 50)
    assert cert.collision_free
    # the bound is below the clearance found on a far finer grid
    fine = traj.sample(5000).q[0]
    true_min = p.collision.distances(fine).min()
    assert 0 < cert.clearance_lower_bound <= true_min + 1e-9


def test_travel_bound_bounds_total_variation():
    rng = np.random.default_rng(0)
    coeffs = rng.normal(size=(20, 3, 6))
    tau0 = rng.uniform(0, 1, 20)
    h = rng.uniform(0.01, 0.5, 20)
    bound = _travel_bound(coeffs, tau0, h)
    for m in range(20):
        ts = np.linspace(tau0[m], tau0[m] + h[m], 20001)
        qd = sum(coeffs[m][:, p][:, None] * p * ts ** (p - 1) for p in range(1, 6))
        tv = np.trapezoid(np.abs(qd), ts, axis=1)
        assert np.all(tv <= bound[m] * (1 + 1e-7))


def test_chain_reach():
    rho = chain_reach(np.array([[1.2, 0, 0], [0.9, 0, 0], [0.7, 0, 0]]))
    assert np.allclose(rho, [[1.2, 2.1, 2.8], [0, 0.9, 1.6], [0, 0, 0.7]])


@pytest.mark.parametrize("stride", [1, 3, 8, 200])
def test_coarse_to_fine_answers_like_every_sample(stride):
    sc = planner.load_scenario()
    p = planner.build_problem(sc.replace(obstacles=sc.obstacles[:1]))  # some free, some not
    rng = np.random.default_rng(stride)
    g = p.chromosome.random(rng, 120)
    s = p.trajectory(g).sample(20)
    ok = np.isfinite(s.q).all(axis=(1, 2))  # drop unreachable goals
    q = s.q[ok]
    pts = point_positions_xy(p.robot, q)
    every = p.collision.collides(q).any(axis=1)
    assert every.any() and not every.all()
    np.testing.assert_array_equal(p.collision.trajectories_collide(q, pts, stride), every)
    np.testing.assert_array_equal(p.collision.trajectories_collide(q, None, stride), every)
