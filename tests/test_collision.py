"""Coal capsule-cylinder clearances against an analytic 2D segment-circle distance."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ref_clearances, ref_points, ref_segment_point_distance
from hypothesis import given, settings
from hypothesis import strategies as st

import planner
from planner.model.collision import OBSTACLE_HALF_DEPTH, CollisionModel
from planner.model.kinematics import point_positions_xy
from planner.task.scenario import Obstacle

angle = st.floats(-np.pi, np.pi, allow_nan=False)


def test_reference_segment_distance_cases():
    """Self-check of the analytic distance: interior projection and both end caps."""
    a, b = np.array([0.0, 0.0]), np.array([2.0, 0.0])
    assert ref_segment_point_distance(a, b, np.array([1.0, 0.5])) == pytest.approx(0.5)
    assert ref_segment_point_distance(a, b, np.array([-3.0, 4.0])) == pytest.approx(5.0)
    assert ref_segment_point_distance(a, b, np.array([5.0, -4.0])) == pytest.approx(5.0)


def test_geometry_model_layout(problem, paper_scenario):
    cm = problem.collision
    n, k = problem.robot.nq, len(paper_scenario.obstacles)
    assert cm.n_obstacles == k
    assert cm.pair_index.shape == (n, k)
    assert sorted(cm.pair_index.ravel()) == list(range(n * k))
    gm = cm.geometry_model
    names = [o.name for o in gm.geometryObjects]
    assert names == [f"link{i + 1}" for i in range(n)] + [f"obstacle{j + 1}" for j in range(k)]


@pytest.mark.parametrize("link_radius", [0.0, 0.05, 0.15])
def test_distances_match_analytic(robot, paper_scenario, link_radius):
    rng = np.random.default_rng(int(link_radius * 100))
    cm = CollisionModel(robot, paper_scenario.obstacles, link_radius, num_threads=1)
    q = rng.uniform(-np.pi, np.pi, (400, 3))
    d = cm.distances(q)
    ref = ref_clearances(q, paper_scenario.obstacles, link_radius)
    assert d.shape == (400, 3, 4)
    assert (ref < 0).any() and (ref > 0).any()  # both regimes are exercised
    np.testing.assert_allclose(d, ref, rtol=0, atol=1e-5)


@settings(max_examples=200, deadline=None)
@given(
    t1=angle,
    t2=angle,
    t3=angle,
    cx=st.floats(-2.5, 2.5),
    cy=st.floats(-2.5, 2.5),
    r=st.floats(0.05, 0.6),
)
def test_single_obstacle_distance_and_contact(robot, t1, t2, t3, cx, cy, r):
    """Separated: GJK distance equals the analytic one.  Penetrating: negative, and EPA's
    depth equals the in-plane depth while that is shallower than escaping across the
    plane (r_link + OBSTACLE_HALF_DEPTH)."""
    ob = Obstacle(center=(cx, cy), radius=r)
    cm = CollisionModel(robot, [ob], 0.05, num_threads=1)
    q = np.array([t1, t2, t3])
    d = cm.distances(q)[:, 0]
    ref = ref_clearances(q, [ob], 0.05)[:, 0]
    sep = ref >= 0
    np.testing.assert_allclose(d[sep], ref[sep], rtol=0, atol=1e-5)
    # Penetration.  Skipped in the degenerate poses that the tests below show separately
    # (a link axis exactly tangent to the circle, a joint on the cylinder's axis).
    core = np.abs(ref + 0.05)
    joint_to_axis = np.linalg.norm(ref_points(q) - np.array([cx, cy]), axis=1)
    if np.all(core > 1e-4) and np.all(joint_to_axis > 1e-4):
        assert np.all(d[~sep] < 0)
        shallow = (ref < 0) & (ref > -0.5)
        np.testing.assert_allclose(d[shallow], ref[shallow], rtol=0, atol=1e-3)
        margin = np.min(ref)
        if abs(margin) > 1e-4:  # away from the contact boundary
            assert bool(cm.collides(q)) == (margin < 0)


def test_collides_agrees_with_analytic_sign(problem, paper_scenario):
    rng = np.random.default_rng(1)
    q = rng.uniform(-np.pi, np.pi, (3000, 3))
    ref = ref_clearances(q, paper_scenario.obstacles, paper_scenario.robot.link_radius)
    ref = ref.reshape(len(q), -1)
    clear = np.abs(ref).min(axis=1) > 1e-4  # away from the contact boundary
    got = problem.collision.collides(q)
    assert got.shape == (3000,)
    expected = (ref < 0).any(axis=1)
    assert expected[clear].any() and (~expected[clear]).any()
    np.testing.assert_array_equal(got[clear], expected[clear])


def test_collides_batched_shape_and_threads(robot, paper_scenario):
    rng = np.random.default_rng(2)
    q = rng.uniform(-np.pi, np.pi, (6, 50, 3))
    one = CollisionModel(robot, paper_scenario.obstacles, 0.05, num_threads=1).collides(q)
    two = CollisionModel(robot, paper_scenario.obstacles, 0.05, num_threads=2).collides(q)
    assert one.shape == (6, 50)
    np.testing.assert_array_equal(one, two)
    np.testing.assert_array_equal(one.reshape(-1), two.reshape(-1))


def test_obstacle_on_a_link_collides_only_with_that_link(robot, problem):
    """An obstacle centred on link 2's midpoint at the start is in contact with link 2."""
    q = problem.q_start
    pts = ref_points(q)
    center = tuple(0.5 * (pts[1] + pts[2]))
    cm = CollisionModel(robot, [Obstacle(center=center, radius=0.1)], 0.05, num_threads=1)
    d = cm.distances(q)[:, 0]
    assert cm.collides(q)
    np.testing.assert_allclose(d[1], -0.15, atol=1e-5)  # full penetration: r_obs + r_link
    assert d[0] > 0 and d[2] > 0


def test_no_obstacles(robot):
    cm = CollisionModel(robot, [], 0.05)
    q = np.zeros((4, 3))
    assert not cm.collides(q).any()
    assert cm.distances(q).shape == (4, 3, 0)


@pytest.mark.parametrize("radius", [-0.01, OBSTACLE_HALF_DEPTH, float("nan")])
def test_bad_link_radius_rejected(robot, radius):
    with pytest.raises(planner.ScenarioError, match="link_radius"):
        CollisionModel(robot, [], radius)


def tangent_case(a: float) -> tuple[float, tuple[float, float], float]:
    """Link 1 along angle a; a circle of radius 0.5 tangent to its axis at its middle."""
    u = np.array([np.cos(a), np.sin(a)])
    n = np.array([-np.sin(a), np.cos(a)])
    return a, tuple(0.6 * u + 0.5 * n), 0.5


def check_contact(robot, angle, center, radius):
    cm = CollisionModel(robot, [Obstacle(center=center, radius=radius)], 0.05, num_threads=1)
    q = np.array([angle, 0.0, 0.0])
    ref = ref_clearances(q, cm.obstacles, 0.05)[0, 0]
    assert ref <= -0.05 + 1e-9
    assert cm.distances(q)[0, 0] < -0.04
    assert cm.collides(q), f"link 1 penetrates by {-ref:.3f} m but collides() is False"
    assert cm.collides(q[None], point_positions_xy(robot, q[None]))[0]


@pytest.mark.parametrize(
    ("angle", "center", "radius"), [(0.0, (0.0, 1e-7), 0.3), (0.0, (0.0, 5.6e-8), 0.2)]
)
def test_contact_with_a_joint_on_the_obstacle_axis(robot, angle, center, radius):
    """Regression: with Coal's default GJK tolerance (1e-6) these contacts were missed."""
    check_contact(robot, angle, center, radius)


@pytest.mark.parametrize("angle", [0.0, 0.3, 1.0])
def test_contact_when_link_axis_is_tangent_to_obstacle(robot, angle):
    """Link 1's axis exactly tangent to the circle: it penetrates by the capsule radius.

    Regression: Coal's distance sees the -0.05 m penetration, but with Pinocchio's
    default collision requests (enable_contact=False) collides() reported no contact;
    planner.model.collision sets enable_contact=True.
    """
    check_contact(robot, *tangent_case(angle))


def test_broad_phase_never_discards_a_contact(robot, paper_scenario):
    rng = np.random.default_rng(3)
    cm = CollisionModel(robot, paper_scenario.obstacles, 0.05, num_threads=1)
    q = rng.uniform(-np.pi, np.pi, (3000, 3))
    pts = point_positions_xy(robot, q)
    near = cm.broad_phase(pts)
    ref = ref_clearances(q, paper_scenario.obstacles, 0.05).reshape(len(q), -1)
    assert near.any() and (~near).any()
    assert np.all(near[(ref <= 0).any(axis=1)])
    np.testing.assert_array_equal(cm.collides(q, pts), cm.collides(q))
