"""Forward kinematics against Pinocchio and an analytic model; IK round trips."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import PAPER_LENGTHS, ref_points, ref_tip
from hypothesis import given, settings
from hypothesis import strategies as st

import planner
from planner.model.kinematics import (
    end_effector_xy,
    forward_kinematics,
    inverse_kinematics,
    inverse_kinematics_batch,
    pinocchio_end_effector_xy,
    point_positions_xy,
)
from planner.model.robot import to_model_point, to_plane_point

L1, L2, L3 = PAPER_LENGTHS
angle = st.floats(-2 * np.pi, 2 * np.pi, allow_nan=False)


def reachable_targets(rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Targets E and orientations phi whose wrist point lies strictly inside the annulus."""
    r = rng.uniform(abs(L1 - L2) + 1e-3, L1 + L2 - 1e-3, count)
    a = rng.uniform(-np.pi, np.pi, count)
    phi = rng.uniform(-np.pi, np.pi, count)
    p = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
    e = p + L3 * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    return e, phi


def wrap(a: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * np.asarray(a)))


def test_plane_model_mapping_round_trip():
    rng = np.random.default_rng(0)
    xy = rng.normal(size=(10, 2))
    m = to_model_point(xy)
    np.testing.assert_array_equal(m[:, 1], 0.0)  # the plane is model Y = 0
    np.testing.assert_array_equal(m[:, 2], xy[:, 1])  # paper y is model Z (up)
    np.testing.assert_array_equal(to_plane_point(m), xy)


def test_fk_matches_analytic_planar_chain(robot):
    rng = np.random.default_rng(1)
    q = rng.uniform(-2 * np.pi, 2 * np.pi, (100, 3))
    np.testing.assert_allclose(point_positions_xy(robot, q), ref_points(q), atol=1e-12)
    fk = forward_kinematics(robot, q)
    assert fk.shape == (100, 4, 3)
    np.testing.assert_allclose(fk[..., 1], 0.0, atol=1e-12)


def test_fk_matches_pinocchio(robot):
    rng = np.random.default_rng(2)
    data = robot.model.createData()
    q = rng.uniform(-2 * np.pi, 2 * np.pi, (25, 3))
    fk = forward_kinematics(robot, q)
    for i, qi in enumerate(q):
        np.testing.assert_allclose(
            end_effector_xy(robot, qi), pinocchio_end_effector_xy(robot, qi), atol=1e-12
        )
        pin.framesForwardKinematics(robot.model, data, qi)
        for j in range(1, robot.model.njoints):
            np.testing.assert_allclose(fk[i, j - 1], data.oMi[j].translation, atol=1e-12)
        np.testing.assert_allclose(fk[i, -1], data.oMf[robot.ee_frame_id].translation, atol=1e-12)


def test_fk_keeps_leading_shape(robot):
    q = np.random.default_rng(3).uniform(-3, 3, (2, 5, 3))
    assert end_effector_xy(robot, q).shape == (2, 5, 2)
    np.testing.assert_allclose(end_effector_xy(robot, q), ref_tip(q), atol=1e-12)


def test_positive_angle_is_counter_clockwise(robot):
    """A small positive joint-1 angle lifts the stretched arm's tip (+y)."""
    tip = end_effector_xy(robot, np.array([0.1, 0.0, 0.0]))
    np.testing.assert_allclose(
        tip, PAPER_LENGTHS.sum() * np.array([np.cos(0.1), np.sin(0.1)]), atol=1e-12
    )
    assert tip[1] > 0


@pytest.mark.parametrize("elbow", ["up", "down"])
def test_ik_batch_round_trip(robot, elbow):
    rng = np.random.default_rng(4 if elbow == "up" else 5)
    e, phi = reachable_targets(rng, 500)
    sol = inverse_kinematics_batch(robot, e, phi, elbow)
    assert sol.reachable.all()
    q = sol.q
    np.testing.assert_allclose(ref_tip(q), e, atol=1e-9)
    np.testing.assert_allclose(end_effector_xy(robot, q), e, atol=1e-9)
    np.testing.assert_allclose(q.sum(axis=1), phi, atol=1e-12)  # last-link orientation
    if elbow == "up":
        assert np.all(q[:, 1] >= 0)
    else:
        assert np.all(q[:, 1] <= 0)
    assert np.all((q[:, 0] > -np.pi - 1e-12) & (q[:, 0] <= np.pi + 1e-12))


def test_ik_branches_are_mirror_solutions(robot):
    rng = np.random.default_rng(6)
    e, phi = reachable_targets(rng, 100)
    up = inverse_kinematics_batch(robot, e, phi, "up").q
    down = inverse_kinematics_batch(robot, e, phi, "down").q
    np.testing.assert_allclose(up[:, 1], -down[:, 1], atol=1e-12)
    # same wrist point P from both
    np.testing.assert_allclose(ref_points(up)[:, 2], ref_points(down)[:, 2], atol=1e-9)


@settings(max_examples=150, deadline=None)
@given(t1=angle, t2=angle, t3=angle)
def test_fk_ik_recovers_configuration(robot, t1, t2, t3):
    """FK of any configuration, then IK on the branch of its theta2, gives it back (mod 2 pi)."""
    q = np.array([t1, t2, t3])
    s2 = np.sin(q[1])
    if abs(s2) < 1e-4:  # elbow singular: the branches meet, nothing to choose
        return
    elbow = "up" if s2 > 0 else "down"
    e = end_effector_xy(robot, q)
    phi = q.sum()
    got = inverse_kinematics(robot, e, phi, elbow)
    np.testing.assert_allclose(ref_tip(got), e, atol=1e-9)
    np.testing.assert_allclose(wrap(got[:2] - q[:2]), 0.0, atol=1e-6)
    np.testing.assert_allclose(got.sum(), phi, atol=1e-12)


def test_ik_recovers_negative_theta1(robot):
    """Eq. 8's arccos gives theta1 in [0, pi]; the package must return theta1 < 0 where needed."""
    rng = np.random.default_rng(8)
    q = np.column_stack(
        [
            rng.uniform(-np.pi + 0.05, -0.05, 200),
            rng.uniform(0.2, 2.9, 200),
            rng.uniform(-np.pi, np.pi, 200),
        ]
    )
    e, phi = ref_tip(q), q.sum(axis=1)
    sol = inverse_kinematics_batch(robot, e, phi, "up")
    assert sol.reachable.all()
    np.testing.assert_allclose(sol.q, q, atol=1e-9)
    assert np.all(sol.q[:, 0] < 0)
    # the paper's eq. 8 would indeed fail here: arccos(...) >= 0 != theta1
    p = ref_points(q)[:, 2]
    c = (p[:, 0] * (L1 + L2 * np.cos(q[:, 1])) + p[:, 1] * L2 * np.sin(q[:, 1])) / np.sum(
        p**2, axis=1
    )
    eq8 = np.arccos(np.clip(c, -1, 1))
    np.testing.assert_allclose(eq8, -q[:, 0], atol=1e-9)


def test_unreachable_targets(robot):
    phi = np.array([0.0, 0.5, 1.0, 2.0])
    # wrist points beyond l1 + l2 or inside |l1 - l2|
    p = np.array([[L1 + L2 + 0.01, 0.0], [0.0, 5.0], [0.1, 0.1], [0.0, 0.0]])
    e = p + L3 * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    sol = inverse_kinematics_batch(robot, e, phi, "up")
    assert not sol.reachable.any()
    assert np.isnan(sol.q).all()
    for ei, fi in zip(e, phi, strict=True):
        with pytest.raises(planner.UnreachableError) as info:
            inverse_kinematics(robot, ei, fi, "up", what="goal")
        assert info.value.what == "goal"
        assert info.value.reach == pytest.approx((abs(L1 - L2), L1 + L2))
        assert not (L1 - L2 <= info.value.distance <= L1 + L2)
    # a mixed batch flags exactly the unreachable ones
    good_e, good_phi = reachable_targets(np.random.default_rng(9), 4)
    mix = inverse_kinematics_batch(robot, np.vstack([e, good_e]), np.concatenate([phi, good_phi]))
    np.testing.assert_array_equal(mix.reachable, [False] * 4 + [True] * 4)


def test_ik_at_the_reach_boundary(robot):
    """Fully stretched (theta2 = 0) is reachable and exact."""
    phi = 0.3
    e = (L1 + L2) * np.array([np.cos(1.0), np.sin(1.0)]) + L3 * np.array(
        [np.cos(phi), np.sin(phi)]
    )
    q = inverse_kinematics(robot, e, phi, "up")
    np.testing.assert_allclose(q, [1.0, 0.0, phi - 1.0], atol=1e-6)
