"""The compiled distances of :mod:`planner.model.distance` against Coal and brute force.

The closed forms (a capsule's core segment against a box, capsules against
each other and a halfspace) must be Coal's distance wherever they claim to
be; every other value a lower bound of it; the columns and links the least
of their pairs; and the pairs the closed form cannot decide (a core segment
meeting a box, shapes without a closed form within the margin) Coal's.
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest

import planner
from planner.model import distance
from planner.model.collision import GJK_TOLERANCE


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    return pin.Quaternion(*rng.normal(size=4)).normalized().toRotationMatrix()


def _brute_segment_box(a: np.ndarray, u: np.ndarray, h: np.ndarray) -> float:
    """Least distance of a + s u to the box |x_i| <= h_i over a fine grid of s, refined."""

    def dist(s: np.ndarray) -> np.ndarray:
        x = a + s[:, None] * u
        e = np.maximum(np.abs(x) - h, 0.0)
        return np.sqrt((e * e).sum(axis=1))

    s = np.linspace(0.0, 1.0, 2001)
    d = dist(s)
    i = int(np.argmin(d))
    lo, hi = s[max(i - 1, 0)], s[min(i + 1, len(s) - 1)]
    for _ in range(100):  # golden section on the bracket (the function is convex)
        m1, m2 = lo + 0.382 * (hi - lo), lo + 0.618 * (hi - lo)
        if dist(np.array([m1]))[0] < dist(np.array([m2]))[0]:
            hi = m2
        else:
            lo = m1
    return float(min(d.min(), dist(np.array([0.5 * (lo + hi)]))[0]))


def test_segment_box_distance_is_the_least_over_the_segment():
    rng = np.random.default_rng(0)
    for _ in range(400):
        h = rng.uniform(0.01, 0.5, 3)
        a = rng.uniform(-1.0, 1.0, 3)
        u = rng.normal(0.0, 0.8, 3)
        if rng.random() < 0.2:  # parallel to a face: a zero component
            u[rng.integers(3)] = 0.0
        got = distance._segment_box(*a, *u, *h)
        want = _brute_segment_box(a, u, h)
        assert got <= want + 1e-12  # the least, never more than a sampled point
        assert got == pytest.approx(want, abs=1e-9)
    # a point (a sphere's core) and a segment through the box
    assert distance._segment_box(2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0) == 1.0
    assert distance._segment_box(-2.0, 0.0, 0.0, 4.0, 0.0, 0.0, 1.0, 1.0, 1.0) == 0.0


def test_capsule_box_closed_form_is_coals_distance():
    """A capsule against a box: the core segment's distance less the radius is
    Coal's signed distance whenever the core misses the box, penetrating or not."""
    rng = np.random.default_rng(1)
    request, result = coal.DistanceRequest(), coal.DistanceResult()
    request.gjk_tolerance = GJK_TOLERANCE
    checked = penetrating = 0
    for _ in range(300):
        radius, half_length = rng.uniform(0.01, 0.1), rng.uniform(0.0, 0.4)
        half = rng.uniform(0.01, 0.3, 3)
        Rc, pc = _random_rotation(rng), rng.uniform(-0.6, 0.6, 3)
        Rb, pb = _random_rotation(rng), rng.uniform(-0.1, 0.1, 3)
        axis = Rc[:, 2] * half_length
        a = Rb.T @ (pc - axis - pb)
        u = Rb.T @ (2.0 * axis)
        core = distance._segment_box(*a, *u, *half)
        if core <= distance.CORE_CONTACT:
            continue
        result.clear()
        d = coal.distance(
            coal.Capsule(radius, 2.0 * half_length),
            coal.Transform3s(Rc, pc),
            coal.Box(*(2.0 * half)),
            coal.Transform3s(Rb, pb),
            request,
            result,
        )
        assert core - radius == pytest.approx(d, abs=1e-7)
        checked += 1
        penetrating += core < radius
    assert checked > 150 and penetrating > 10


@pytest.fixture(scope="module")
def ur5():
    return planner.build_problem(planner.load_scenario("builtin:ur5_shelf.toml"))


def _coal_pairs(collision, q: np.ndarray) -> np.ndarray:
    n_pairs = len(collision.geometry_model.collisionPairs)
    return np.array(
        [
            collision.pair_distances(q, np.full(n_pairs, s), np.arange(n_pairs))
            for s in range(len(q))
        ]
    )


def test_pair_values_are_coals_where_exact_and_lower_bounds_elsewhere(ur5):
    search = ur5.search_collision
    pb = distance.pair_bounds(search)
    rng = np.random.default_rng(2)
    q = ur5.q_start + rng.normal(0.0, 0.6, (60, ur5.robot.nq))
    _, values = pb.pair_bounds(q)
    want = _coal_pairs(search, q)
    assert (values <= want + 1e-9).all()  # a lower bound everywhere
    kinds = np.array([type(search.geometry_model.geometryObjects[p.second].geometry)
                      for p in search.geometry_model.collisionPairs])  # fmt: skip
    box = kinds == coal.Box
    assert box.any() and pb.exact[box].all() and pb.exact.all()  # capsules: all closed forms
    close = np.abs(values - want) <= 1e-7
    assert close[:, ~box].all()  # capsules against capsules and the table
    assert close[:, box].mean() > 0.95  # boxes: all but the cores that meet a box
    np.testing.assert_array_equal(values[~close] < 0.0, True)  # those are in contact


def test_columns_are_the_least_pairs_and_coal_below_the_margin(ur5):
    search = ur5.search_collision
    pb = distance.pair_bounds(search)
    rng = np.random.default_rng(3)
    q = ur5.q_start + rng.normal(0.0, 0.6, (80, ur5.robot.nq))
    delta = 0.05
    ee, cols, link, queried = pb.columns(q, delta)
    want_pairs = _coal_pairs(search, q)
    want_cols = np.minimum.reduceat(want_pairs, pb._column_start[:-1], axis=1)
    below = want_cols < delta
    assert below.any() and (~below).any() and queried.any()
    np.testing.assert_allclose(cols[below], want_cols[below], rtol=0, atol=1e-7)
    assert (cols[~below] >= delta - 1e-7).all() and (cols <= want_cols + 1e-9).all()
    # links: the least of their columns; the end effector: Pinocchio's
    for j in range(ur5.robot.nq):
        mine = pb.column_link == j
        want = cols[:, mine].min(axis=1) if mine.any() else np.full(len(q), np.inf)
        np.testing.assert_array_equal(link[:, j], want)
    data = ur5.robot.model.createData()
    for s in range(0, len(q), 9):
        pin.framesForwardKinematics(ur5.robot.model, data, q[s])
        np.testing.assert_allclose(ee[s], data.oMf[ur5.robot.ee_frame_id].translation, atol=1e-12)
    # the table of distances() scatters the columns, +inf where a link has no pair
    _, table, _ = pb.distances(q, delta)
    flat = table.reshape(len(q), -1)
    np.testing.assert_array_equal(flat[:, pb.column_groups], cols)
    rest = np.setdiff1d(np.arange(flat.shape[1]), pb.column_groups)
    assert np.isinf(flat[:, rest]).all()


@pytest.mark.parametrize("name", ["ur5_shelf", "panda_table", "so100_desk", "paper"])
def test_gravity_torques_are_pinocchios(name):
    """The compiled pass's gravity torques against ``computeGeneralizedGravity``
    (the Panda with its fingers locked: the reduced model's merged inertias)."""
    problem = planner.build_problem(planner.load_scenario(f"builtin:{name}.toml"))
    pb = distance.pair_bounds(problem.search_collision)
    model = problem.robot.model
    data = model.createData()
    rng = np.random.default_rng(5)
    lo, hi = problem.robot.lower_limits, problem.robot.upper_limits
    q = rng.uniform(np.maximum(lo, -np.pi), np.minimum(hi, np.pi), (50, model.nq))
    got = pb.gravity(q)
    want = np.array([pin.computeGeneralizedGravity(model, data, row) for row in q])
    assert np.abs(want).max() > 0.1  # the arm has weight
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    # the same numbers from the distance pass itself
    out = np.empty(q.shape)
    pb.columns(q, 1e-3, out)
    np.testing.assert_array_equal(out, got)
