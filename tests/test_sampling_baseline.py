"""The sampling baseline (OMPL RRT-Connect + toppra) on the UR5 around a box.

The validity checker is built here from Coal capsules on the UR5's links and a
box in front of the robot, between the start (arm pointing to one side) and
the goal (to the other side), so that the straight joint-space line collides.
The planner gets the capsules padded by PAD; the results are checked densely
against the unpadded ones (OMPL checks segments at discrete points only).
"""

from __future__ import annotations

import importlib.metadata as md
import itertools

import numpy as np
import pytest
from waiting import CAP

pytest.importorskip("ompl")
pytest.importorskip("toppra")

import coal
import pinocchio as pin
from scipy.spatial import cKDTree

from planner.search import sampling_baseline as sb

SEED = 1
RESOLUTION = 0.005  # of the +-pi box's diagonal 15.4 rad: 0.077 rad
LOWER = np.full(6, -np.pi)
UPPER = np.full(6, np.pi)
Q_START = np.array([-1.2, 0.0, 0.0, 0.0, 0.0, 0.0])
Q_GOAL = np.array([1.2, 0.0, 0.0, 0.0, 0.0, 0.0])
SAMPLES = 1500
TOL = 1e-6  # relative tolerance on the limits, beyond the module's margin
PAD = 0.02  # capsule padding for planning [m]


def ur5_model() -> pin.Model:
    root = md.distribution("example-robot-data").locate_file(
        "cmeel.prefix/share/example-robot-data/robots"
    )
    return pin.buildModelFromUrdf(str(root / "ur_description/urdf/ur5_robot.urdf"))


def capsule_between(a: np.ndarray, b: np.ndarray) -> tuple[pin.SE3, float]:
    """Placement (z along a->b, centred) and half-length of a capsule from a to b [m]."""
    d = np.asarray(b, float) - np.asarray(a, float)
    rotation = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), d).matrix()
    return pin.SE3(rotation, 0.5 * (np.asarray(a) + np.asarray(b))), 0.5 * float(np.linalg.norm(d))


def ur5_checker(model: pin.Model, pad: float = 0.0):
    """(M, 6) -> (M,) True where no link capsule, padded by ``pad`` [m], touches the box."""
    gm = pin.GeometryModel()
    links = [  # parent joint, segment end in its frame [m], radius [m]
        (2, (0.0, -0.1197, 0.425), 0.06),  # upper arm
        (3, (0.0, 0.0, 0.39225), 0.05),  # forearm
        (4, (0.0, 0.093, 0.0), 0.045),  # wrist 1
        (5, (0.0, 0.0, 0.09465), 0.045),  # wrist 2
        (6, (0.0, 0.0823, 0.0), 0.04),  # wrist 3 to tool0
    ]
    ids = []
    for k, (joint, end, radius) in enumerate(links):
        placement, half = capsule_between(np.zeros(3), np.array(end))
        geometry = coal.Capsule(radius + pad, 2.0 * half)
        ids.append(
            gm.addGeometryObject(pin.GeometryObject(f"link{k}", joint, placement, geometry))
        )
    box = pin.GeometryObject(
        "box", 0, pin.SE3(np.eye(3), np.array([0.55, 0.0, 0.05])), coal.Box(0.2, 0.3, 0.7)
    )
    box_id = gm.addGeometryObject(box)
    for i in ids:
        gm.addCollisionPair(pin.CollisionPair(i, box_id))
    data, gdata = model.createData(), pin.GeometryData(gm)

    def is_valid(Q: np.ndarray) -> np.ndarray:
        Q = np.atleast_2d(Q)
        return np.array(
            [not pin.computeCollisions(model, data, gm, gdata, q, True) for q in Q], dtype=bool
        )

    return is_valid


def densify(path: np.ndarray, step: float) -> np.ndarray:
    """The straight segments between waypoints, sampled at most ``step`` apart [rad]."""
    pieces = []
    for a, b in itertools.pairwise(path):
        m = max(2, int(np.ceil(np.linalg.norm(b - a) / step)) + 1)
        pieces.append(a + np.linspace(0.0, 1.0, m)[:, None] * (b - a))
    return np.concatenate(pieces)


@pytest.fixture(scope="module")
def ur5():
    """The model, the exact checker and the padded one the planner gets."""
    model = ur5_model()
    return model, ur5_checker(model), ur5_checker(model, PAD)


@pytest.fixture(scope="module")
def plan(ur5) -> sb.BaselinePlan:
    model, _, padded = ur5
    return sb.plan_baseline(
        padded,
        model,
        Q_START,
        Q_GOAL,
        seed=SEED,
        lower=LOWER,
        upper=UPPER,
        samples=SAMPLES,
        resolution=RESOLUTION,
        timeout=CAP,  # a cap only: the seeded search finds its path long before
    )


def test_the_straight_line_is_blocked(ur5):
    _, is_valid, padded = ur5
    assert padded(Q_START)[0] and padded(Q_GOAL)[0]
    assert not is_valid(densify(np.array([Q_START, Q_GOAL]), 0.01)).all()


def test_path_is_collision_free_from_start_to_goal(ur5, plan):
    _, is_valid, padded = ur5
    path = plan.path
    assert path.shape[1] == 6 and len(path) >= 3  # it had to turn somewhere
    np.testing.assert_array_equal(path[0], Q_START)
    np.testing.assert_array_equal(path[-1], Q_GOAL)
    assert padded(path).all()
    assert is_valid(densify(path, 0.002)).all()
    assert np.all(path >= LOWER) and np.all(path <= UPPER)
    assert plan.raw_waypoints >= 2
    assert plan.planner_states >= 2


def test_retimed_trajectory_starts_and_ends_at_rest(plan):
    assert plan.times.shape == (SAMPLES,)
    assert plan.q.shape == plan.qd.shape == plan.qdd.shape == plan.tau.shape == (SAMPLES, 6)
    assert plan.times[0] == 0.0
    assert plan.times[-1] == pytest.approx(plan.duration)
    np.testing.assert_allclose(np.diff(plan.times), plan.duration / (SAMPLES - 1))
    np.testing.assert_allclose(plan.q[0], Q_START, atol=1e-9)
    np.testing.assert_allclose(plan.q[-1], Q_GOAL, atol=1e-9)
    np.testing.assert_allclose(plan.qd[0], 0.0, atol=1e-9)
    np.testing.assert_allclose(plan.qd[-1], 0.0, atol=1e-6)
    assert plan.toppra_status == "Ok"
    assert 0.1 < plan.duration < 30.0


def test_retimed_samples_follow_the_spline_and_stay_collision_free(ur5, plan):
    _, is_valid, _ = ur5
    spline = sb.path_spline(plan.knots)
    length = spline.path_interval[1]
    s = np.linspace(0.0, length, 40001)
    dense = spline(s)
    spacing = float(np.max(np.linalg.norm(np.diff(dense, axis=0), axis=1)))
    # every sample is on the spline (up to the dense grid's spacing)
    gaps, _ = cKDTree(dense).query(plan.q)
    assert np.max(gaps) <= spacing
    # the spline itself (hence every sample) is collision-free
    assert plan.spline_valid
    assert is_valid(dense[::4]).all()
    assert is_valid(plan.q).all()


def test_retimed_samples_respect_torque_and_velocity_limits(ur5, plan):
    model, _, _ = ur5
    data = model.createData()
    tau = np.array(
        [
            pin.rnea(model, data, q, v, a).copy()
            for q, v, a in zip(plan.q, plan.qd, plan.qdd, strict=True)
        ]
    )
    np.testing.assert_allclose(tau, plan.tau, atol=1e-9)
    assert np.all(np.abs(tau) <= model.effortLimit * (1.0 + TOL))
    assert np.all(np.abs(plan.qd) <= model.velocityLimit * (1.0 + TOL))
    assert plan.torque_ratio <= 1.0 + TOL and plan.velocity_ratio <= 1.0 + TOL
    # time-optimal: some limit is (nearly) active
    assert max(plan.torque_ratio, plan.velocity_ratio) > 0.95


def test_retime_alone(ur5, plan):
    model, _, _ = ur5
    times, q, qd, qdd = sb.retime(
        plan.path, model, model.effortLimit, model.velocityLimit, samples=50
    )
    assert times.shape == (50,) and q.shape == qd.shape == qdd.shape == (50, 6)
    np.testing.assert_allclose(q[[0, -1]], plan.path[[0, -1]], atol=1e-9)
    tau = sb.joint_torques(model, q, qd, qdd)
    assert np.all(np.abs(tau) <= model.effortLimit * (1.0 + TOL))
    assert np.all(np.abs(qd) <= model.velocityLimit * (1.0 + TOL))


def test_same_seed_same_path(ur5, plan):
    _, _, padded = ur5
    kwargs = {"resolution": RESOLUTION}
    first = sb.rrt_connect(padded, LOWER, UPPER, Q_START, Q_GOAL, seed=SEED, **kwargs)
    second = sb.rrt_connect(padded, LOWER, UPPER, Q_START, Q_GOAL, seed=SEED, **kwargs)
    np.testing.assert_array_equal(first, second)
    np.testing.assert_array_equal(first, plan.path)
    other = sb.rrt_connect(padded, LOWER, UPPER, Q_START, Q_GOAL, seed=SEED + 1, **kwargs)
    assert other.shape != first.shape or not np.array_equal(other, first)


def test_no_path_raises_within_the_timeout():
    # a joint-space wall across the whole box between start and goal
    def wall(Q: np.ndarray) -> np.ndarray:
        return np.abs(np.atleast_2d(Q)[:, 0]) > 0.3

    lo, hi = np.full(2, -1.0), np.full(2, 1.0)
    with pytest.raises(sb.BaselineError, match="no collision-free path"):
        sb.rrt_connect(
            wall, lo, hi, np.array([-0.8, 0.0]), np.array([0.8, 0.0]), seed=0, timeout=0.2
        )
    with pytest.raises(sb.BaselineError, match="not valid"):
        sb.rrt_connect(wall, lo, hi, np.array([0.0, 0.0]), np.array([0.8, 0.0]), seed=0)


def two_link_arm() -> pin.Model:
    """A planar 2R arm (0.5 m and 0.4 m rods, 1 kg and 0.5 kg) in a vertical plane."""
    model = pin.Model()
    j1 = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "j1")
    model.appendBodyToJoint(
        j1, pin.Inertia.FromCylinder(1.0, 0.03, 0.5), pin.SE3(np.eye(3), np.array([0.25, 0, 0]))
    )
    j2 = model.addJoint(j1, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([0.5, 0, 0])), "j2")
    model.appendBodyToJoint(
        j2, pin.Inertia.FromCylinder(0.5, 0.03, 0.4), pin.SE3(np.eye(3), np.array([0.2, 0, 0]))
    )
    model.gravity = pin.Motion(np.array([0.0, -9.81, 0.0, 0.0, 0.0, 0.0]))
    return model


def joint_boxes(pad: float):
    """(M, 2) -> (M,) True outside two joint-space boxes padded by ``pad`` [rad]."""
    boxes = [(-0.5, 0.5, -2.0, 1.0), (0.7, 1.7, -1.0, 2.0)]

    def is_valid(Q: np.ndarray) -> np.ndarray:
        Q = np.atleast_2d(Q)
        ok = np.ones(len(Q), bool)
        for x0, x1, y0, y1 in boxes:
            inside_x = (Q[:, 0] > x0 - pad) & (Q[:, 0] < x1 + pad)
            ok &= ~(inside_x & (Q[:, 1] > y0 - pad) & (Q[:, 1] < y1 + pad))
        return ok

    return is_valid


def test_a_colliding_spline_is_refined_onto_the_path():
    # the path weaves between two boxes; some seed's spline cuts a corner
    exact, padded = joint_boxes(0.0), joint_boxes(0.02)
    model = two_link_arm()
    lo, hi = np.full(2, -np.pi), np.full(2, np.pi)
    for seed in range(10):
        plan = sb.plan_baseline(
            padded,
            model,
            np.array([-1.5, 0.0]),
            np.array([2.5, 0.0]),
            seed=seed,
            lower=lo,
            upper=hi,
            torque_limits=[60.0, 20.0],
            velocity_limits=3.0,
            resolution=0.002,
        )
        if plan.refinements > 0 and plan.spline_valid:
            break
    else:
        pytest.fail("no seed in 0..9 needed a refinement")
    unrefined = sb.path_spline(plan.path)
    assert not padded(unrefined(np.linspace(0.0, unrefined.path_interval[1], 20000))).all()
    assert len(plan.knots) > len(plan.path)
    refined = sb.path_spline(plan.knots)
    assert exact(refined(np.linspace(0.0, refined.path_interval[1], 20000))).all()
    assert exact(plan.q).all()
    assert plan.torque_ratio <= 1.0 + TOL and plan.velocity_ratio <= 1.0 + TOL
