"""Spatial goal IK (planner/model/spatial_ik.py and its kernels) on the UR5, the Panda, the SO-100.

The kernels' forward kinematics, Jacobians and task errors (the whole chain
and the chain cut at the solved joints) against Pinocchio; the solver against
a step-by-step reference of its documented algorithm on Pinocchio's
kinematics; goals made as the forward kinematics of random in-limit
configurations (so a solution with the same posture genes exists) are
reached, within the limits, with the posture joints equal to the genes;
determinism across batches and thread counts, to the bit; one compiled
variant of each kernel; the failure modes and their reasons.
"""

from __future__ import annotations

import importlib.metadata as md
from functools import cache
from itertools import combinations
from typing import NamedTuple

import numpy as np
import pinocchio as pin
import pytest

from planner.model import spatial_ik_kernels as kernels
from planner.model.spatial_ik import (
    SpatialGoalIK,
    _chain,
    _frames,
    choose_solved_joints,
    frame_kinematics,
    pose_from_spec,
)
from planner.parallel import run_parts

ROBOTS = md.distribution("example-robot-data").locate_file(
    "cmeel.prefix/share/example-robot-data/robots"
)
#: Goals per success-rate test, and the rate the tests demand.
GOALS = 200
MIN_RATE = 0.95


class Arm(NamedTuple):
    model: pin.Model
    frame_id: int
    q_ref: np.ndarray  # a typical start configuration [rad]

    @property
    def lower(self) -> np.ndarray:
        return self.model.lowerPositionLimit

    @property
    def upper(self) -> np.ndarray:
        return self.model.upperPositionLimit


def _locked(model: pin.Model, names: list[str]) -> pin.Model:
    return pin.buildReducedModel(model, [model.getJointId(n) for n in names], pin.neutral(model))


@cache
def arm(name: str) -> Arm:
    if name == "ur5":
        model = pin.buildModelFromUrdf(str(ROBOTS / "ur_description/urdf/ur5_robot.urdf"))
        q_ref = np.array([0.0, -1.2, 1.5, -1.9, -1.57, 0.0])
        return Arm(model, model.getFrameId("tool0"), q_ref)
    if name == "panda":
        full = pin.buildModelFromUrdf(str(ROBOTS / "panda_description/urdf/panda.urdf"))
        model = _locked(full, ["panda_finger_joint1", "panda_finger_joint2"])
        q_ref = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
        return Arm(model, model.getFrameId("panda_hand_tcp"), q_ref)
    if name == "so100":
        full = pin.buildModelFromUrdf(str(ROBOTS / "so_arm_description/urdf/so100.urdf"))
        # The joint "gripper" and its child link "gripper" share a name, which
        # pinocchio.buildReducedModel (4.1) refuses ("Several frames match"):
        # rename the joint (and its frame) first.
        jid = full.getJointId("gripper")
        full.names[jid] = "gripper_joint"
        for i, f in enumerate(full.frames):
            if f.name == "gripper" and f.type == pin.JOINT:
                f.name = "gripper_joint"
                full.frames[i] = f
        model = _locked(full, ["gripper_joint"])
        q_ref = 0.5 * (model.lowerPositionLimit + model.upperPositionLimit)
        return Arm(model, model.getFrameId("gripper", pin.BODY), q_ref)
    raise KeyError(name)


def random_configurations(a: Arm, count: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(a.lower, a.upper, (count, a.model.nq))


def pinocchio_pose(a: Arm, q: np.ndarray) -> pin.SE3:
    data = a.model.createData()
    pin.framesForwardKinematics(a.model, data, q)
    return data.oMf[a.frame_id].copy()


# ---------------------------------------------------------------------------
# Forward kinematics and Jacobian


@pytest.mark.parametrize("name", ["ur5", "panda", "so100"])
def test_frame_kinematics_matches_pinocchio(name):
    a = arm(name)
    # in-limit configurations and far outside them (the map is defined everywhere)
    q = np.vstack(
        [random_configurations(a, 25, 1), np.random.default_rng(2).normal(0, 4, (5, a.model.nq))]
    )
    R, p, J = frame_kinematics(a.model, a.frame_id, q)
    assert R.shape == (30, 3, 3) and p.shape == (30, 3) and J.shape == (30, 6, a.model.nq)
    data = a.model.createData()
    for i, qi in enumerate(q):
        pin.framesForwardKinematics(a.model, data, qi)
        Jp = pin.computeFrameJacobian(a.model, data, qi, a.frame_id, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(p[i], data.oMf[a.frame_id].translation, rtol=0, atol=1e-12)
        np.testing.assert_allclose(R[i], data.oMf[a.frame_id].rotation, rtol=0, atol=1e-12)
        np.testing.assert_allclose(J[i], Jp, rtol=0, atol=1e-12)
    # a single configuration keeps its shape
    R1, p1, J1 = frame_kinematics(a.model, a.frame_id, q[0])
    assert R1.shape == (3, 3) and p1.shape == (3,) and J1.shape == (6, a.model.nq)
    np.testing.assert_array_equal(p1, p[0])


def test_frame_kinematics_rejects_non_serial_models():
    full = pin.buildModelFromUrdf(str(ROBOTS / "panda_description/urdf/panda.urdf"))
    with pytest.raises(ValueError, match=r"(serial chain|revolute)"):
        frame_kinematics(full, full.getFrameId("panda_hand"), pin.neutral(full))
    a = arm("ur5")
    with pytest.raises(ValueError, match="shape"):
        frame_kinematics(a.model, a.frame_id, np.zeros(5))


def unaligned_arm() -> Arm:
    """A 6-joint arm of RevoluteUnaligned joints (axes -z, -x, y and oblique ones)."""
    rng = np.random.default_rng(3)
    model = pin.Model()
    parent = 0
    axes = [[0, 0, -1.0], [-1.0, 0, 0], [0, 1.0, 0], [0.3, -0.5, 0.8], [1, 1, 0], [0, 0.2, 1]]
    for i, axis in enumerate(axes):
        placement = pin.SE3(pin.exp3(rng.normal(0, 0.5, 3)), np.array([0.0, 0.0, 0.15]))
        parent = model.addJoint(
            parent,
            pin.JointModelRevoluteUnaligned(np.array(axis) / np.linalg.norm(axis)),
            placement,
            f"j{i}",
        )
    tip = pin.SE3(pin.exp3(np.array([0.3, 0.0, 0.1])), np.array([0.02, 0.0, 0.1]))
    fid = model.addFrame(pin.Frame("tip", parent, tip, pin.FrameType.OP_FRAME))
    model.lowerPositionLimit = np.full(6, -np.pi)
    model.upperPositionLimit = np.full(6, np.pi)
    return Arm(model, fid, np.full(6, 0.2))


def test_frame_kinematics_unaligned_axes_and_inner_frames():
    a = unaligned_arm()
    assert {a.model.joints[j].shortname() for j in range(1, 7)} == {"JointModelRevoluteUnaligned"}
    ur5 = arm("ur5")
    inner = ur5.model.getFrameId("forearm_link")  # on the elbow: joints 3..5 do not move it
    data = a.model.createData()
    data_ur5 = ur5.model.createData()
    for q in random_configurations(a, 10, 4):
        for model, d, fid in [(a.model, data, a.frame_id), (ur5.model, data_ur5, inner)]:
            R, p, J = frame_kinematics(model, fid, q)
            pin.framesForwardKinematics(model, d, q)
            Jp = pin.computeFrameJacobian(model, d, q, fid, pin.LOCAL_WORLD_ALIGNED)
            np.testing.assert_allclose(p, d.oMf[fid].translation, rtol=0, atol=1e-12)
            np.testing.assert_allclose(R, d.oMf[fid].rotation, rtol=0, atol=1e-12)
            np.testing.assert_allclose(J, Jp, rtol=0, atol=1e-12)
    # an inner frame: only the joints that move it can be solved
    assert choose_solved_joints(ur5.model, inner, ur5.q_ref, 3) == (0, 1, 2)
    with pytest.raises(ValueError, match="only 3 do"):
        choose_solved_joints(ur5.model, inner, ur5.q_ref, 6)


def test_pose_goal_on_an_unaligned_arm():
    a = unaligned_arm()
    truth = random_configurations(a, 40, 5)
    goals = [pinocchio_pose(a, q) for q in truth]
    ik = SpatialGoalIK(
        a.model, a.frame_id, goals[0].translation, goals[0].rotation, a.lower, a.upper, a.q_ref
    )
    assert ik.n_posture == 0
    sol = ik._solve_goals(
        np.array([g.translation for g in goals]),
        np.array([g.rotation for g in goals]),
        np.zeros((40, 0)),
    )
    print(f"unaligned 6R arm, pose: {sol.reachable.mean():.1%} of 40 goals reached")
    assert sol.reachable.mean() >= 0.9
    for i in np.flatnonzero(sol.reachable):
        q, g = sol.q[i], goals[i]
        assert np.all((q >= a.lower) & (q <= a.upper))
        reached = pinocchio_pose(a, q)
        assert np.linalg.norm(reached.translation - g.translation) < 1e-6
        assert np.linalg.norm(pin.log3(g.rotation @ reached.rotation.T)) < 1e-6


def test_log3_matches_pinocchio_at_every_angle():
    rng = np.random.default_rng(6)
    axes = rng.normal(size=(40, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = [0.0, 1e-12, 1e-7, 0.3, 2.0, 2.69, 2.7, 3.0, np.pi - 1e-6, np.pi - 1e-10, np.pi]
    ws = np.array([a * t for a in axes for t in angles])
    R = np.array([pin.exp3(w) for w in ws])
    out = np.empty((len(ws), 3))
    kernels.log3_rows(R, out)
    for i, w in enumerate(ws):
        ref = pin.log3(R[i])
        if np.linalg.norm(w) > np.pi - 1e-6:  # +-axis pi are the same rotation
            err = min(np.linalg.norm(out[i] - ref), np.linalg.norm(out[i] + ref))
        else:
            err = np.linalg.norm(out[i] - ref)
        assert err < 1e-9, (w, out[i], ref)


@pytest.mark.parametrize("name", ["ur5", "panda", "so100", "unaligned"])
def test_solver_kinematics_on_the_cut_chain_match_pinocchio(name):
    """What the solver iterates on: the chain cut at the solved joints, the other joints
    composed into fixed segments, gives Pinocchio's pose, Jacobian columns and task errors."""
    a = unaligned_arm() if name == "unaligned" else arm(name)
    n = a.model.nq
    chain = _chain(a.model, a.frame_id)
    q = np.vstack(
        [random_configurations(a, 12, 41), np.random.default_rng(42).normal(0, 4, (3, n))]
    )
    goal_q = random_configurations(a, 1, 43)[0]
    goal_pose = pinocchio_pose(a, goal_q)
    goal = np.zeros((1, 3, 4))
    goal[0, :, :3], goal[0, :, 3] = goal_pose.rotation, goal_pose.translation
    subsets = [choose_solved_joints(a.model, a.frame_id, a.q_ref, 3), (0, 2, n - 1)]
    if n >= 6:
        subsets += [choose_solved_joints(a.model, a.frame_id, a.q_ref, 6), tuple(range(n - 6, n))]
    data = a.model.createData()
    for solved in subsets:
        d = 3 if len(solved) == 3 else 6
        T, J, err = _frames(chain, solved, np.array(q), goal, d)
        assert J.shape == (len(q), 6, len(solved))
        for i, qi in enumerate(q):
            pin.framesForwardKinematics(a.model, data, qi)
            Jp = pin.computeFrameJacobian(a.model, data, qi, a.frame_id, pin.LOCAL_WORLD_ALIGNED)
            M = data.oMf[a.frame_id]
            np.testing.assert_allclose(T[i, :, 3], M.translation, rtol=0, atol=1e-12)
            np.testing.assert_allclose(T[i, :, :3], M.rotation, rtol=0, atol=1e-12)
            np.testing.assert_allclose(J[i], Jp[:, list(solved)], rtol=0, atol=1e-12)
            position_error = np.linalg.norm(goal_pose.translation - M.translation)
            assert abs(err[i, 0] - position_error) < 1e-12
            if d == 6:
                rotation_error = np.linalg.norm(pin.log3(goal_pose.rotation @ M.rotation.T))
                assert abs(err[i, 1] - rotation_error) < 1e-9
            else:
                assert err[i, 1] == 0.0


# ---------------------------------------------------------------------------
# The solved joints


def test_choose_solved_joints():
    ur5, panda, so100 = arm("ur5"), arm("panda"), arm("so100")
    # the UR5's positioning joints (pan, shoulder, elbow); a 6-joint pose solves all
    assert choose_solved_joints(ur5.model, ur5.frame_id, ur5.q_ref, 3) == (0, 1, 2)
    assert choose_solved_joints(ur5.model, ur5.frame_id, ur5.q_ref, 6) == tuple(range(6))
    # the Panda at its ready pose (in the x-z plane): base yaw, shoulder pitch and
    # wrist pitch (panda_joint1, 2, 6) for a position -- (1, 2, 5) ties with it
    # (joints 0 and 2 both only move the TCP along y there) and the lexicographic
    # tie-break keeps the base; everything but the base yaw for a pose
    assert choose_solved_joints(panda.model, panda.frame_id, panda.q_ref, 3) == (0, 1, 5)
    assert choose_solved_joints(panda.model, panda.frame_id, panda.q_ref, 6) == (1, 2, 3, 4, 5, 6)
    assert choose_solved_joints(so100.model, so100.frame_id, so100.q_ref, 3) == (0, 1, 2)
    # the criterion, by brute force: no subset has a larger smallest singular value
    for a, task_dim in [(ur5, 3), (panda, 3), (panda, 6), (so100, 3)]:
        _, _, J = frame_kinematics(a.model, a.frame_id, a.q_ref)
        rows = J[:3] if task_dim == 3 else J
        sigma = {
            c: np.linalg.svd(rows[:, list(c)], compute_uv=False)[-1]
            for c in combinations(range(a.model.nq), task_dim)
        }
        pick = choose_solved_joints(a.model, a.frame_id, a.q_ref, task_dim)
        assert sigma[pick] >= max(sigma.values()) - 1e-12
        assert sigma[pick] > 0.05
    with pytest.raises(ValueError, match="task_dim"):
        choose_solved_joints(ur5.model, ur5.frame_id, ur5.q_ref, 4)


def test_explicit_solved_joints_are_used():
    a = arm("panda")
    q = random_configurations(a, 1, 7)[0]
    goal = pinocchio_pose(a, q)
    ik = SpatialGoalIK(
        a.model, a.frame_id, goal.translation, None, a.lower, a.upper, a.q_ref, solved=(3, 1, 0)
    )
    assert ik.solved_joints == (0, 1, 3)
    assert ik.posture_joints == (2, 4, 5, 6) and ik.n_posture == 4
    assert ik.posture_names == ("panda_joint3", "panda_joint5", "panda_joint6", "panda_joint7")
    sol = ik.solve(q[None, [2, 4, 5, 6]])
    assert sol.reachable[0]
    np.testing.assert_array_equal(sol.q[0, [2, 4, 5, 6]], q[[2, 4, 5, 6]])
    for bad in [(0, 1), (0, 1, 1), (0, 1, 7)]:
        with pytest.raises(ValueError, match="solved joints"):
            SpatialGoalIK(
                a.model, a.frame_id, goal.translation, None, a.lower, a.upper, a.q_ref, bad
            )


# ---------------------------------------------------------------------------
# Goals that have a solution with the given posture genes


class Trial(NamedTuple):
    a: Arm
    pose: bool
    truth: np.ndarray  # (GOALS, n): the configurations the goals were made from
    goals: list[pin.SE3]
    ik: SpatialGoalIK  # for the first goal
    q: np.ndarray  # (GOALS, n) solutions
    reachable: np.ndarray

    def ik_for(self, i: int) -> SpatialGoalIK:
        """The solver of goal i."""
        g = self.goals[i]
        a = self.a
        rotation = g.rotation if self.pose else None
        return SpatialGoalIK(
            a.model, a.frame_id, g.translation, rotation, a.lower, a.upper, a.q_ref
        )


@cache
def trial(name: str, pose: bool) -> Trial:
    """GOALS goals at the forward kinematics of random in-limit configurations, solved at once.

    All goals go through one batch (``SpatialGoalIK._solve_goals``, the
    computation of ``solve`` with a goal per row); the test below checks that
    the per-goal public ``solve`` gives the same rows, to the bit.
    """
    a = arm(name)
    truth = random_configurations(a, GOALS, 11 + pose)
    goals = [pinocchio_pose(a, q) for q in truth]
    positions = np.array([g.translation for g in goals])
    rotations = np.array([g.rotation for g in goals]) if pose else None
    t = Trial(a, pose, truth, goals, None, None, None)  # type: ignore[arg-type]
    ik = t.ik_for(0)
    sol = ik._solve_goals(positions, rotations, truth[:, list(ik.posture_joints)])
    return t._replace(ik=ik, q=sol.q, reachable=sol.reachable)


CASES = [("ur5", False), ("ur5", True), ("panda", False), ("panda", True), ("so100", False)]


@pytest.mark.parametrize(("name", "pose"), CASES)
def test_goals_are_reached_within_limits(name, pose):
    t = trial(name, pose)
    rate = t.reachable.mean()
    print(f"{name} {'pose' if pose else 'position'}: {rate:.1%} of {GOALS} goals reached")
    assert rate >= MIN_RATE
    post = list(t.ik.posture_joints)
    for i, (q, ok, goal, truth) in enumerate(zip(t.q, t.reachable, t.goals, t.truth, strict=True)):
        if not ok:
            assert np.all(np.isnan(q))
            assert t.ik_for(i).reason(truth[post]).startswith("did not converge")
            continue
        np.testing.assert_array_equal(q[post], truth[post])  # the genes, exactly
        assert np.all((q >= t.a.lower) & (q <= t.a.upper))
        reached = pinocchio_pose(t.a, q)
        assert np.linalg.norm(reached.translation - goal.translation) < 1e-6
        if pose:
            assert np.linalg.norm(pin.log3(goal.rotation @ reached.rotation.T)) < 1e-6
    # the public per-goal API gives the batch's rows, bit for bit (failures included)
    some = list(range(12)) + list(np.flatnonzero(~t.reachable)[:3])
    for i in some:
        ik = t.ik_for(i)
        sol = ik.solve(t.truth[i : i + 1, post])
        assert sol.q.tobytes() == t.q[i].tobytes()
        assert sol.reachable[0] == t.reachable[i]
        if sol.reachable[0]:
            assert ik.residual(sol.q)[0] < 1.5e-6
            assert ik.reason(t.truth[i, post]) == ""


def test_start_configuration_is_its_own_goal_configuration():
    """With the goal at q_ref's pose and q_ref's posture genes, the first seed has converged."""
    for name in ("ur5", "panda"):
        a = arm(name)
        goal = pinocchio_pose(a, a.q_ref)
        ik = SpatialGoalIK(
            a.model, a.frame_id, goal.translation, goal.rotation, a.lower, a.upper, a.q_ref
        )
        sol = ik.solve(a.q_ref[None, list(ik.posture_joints)])
        assert sol.reachable[0]
        np.testing.assert_allclose(sol.q[0], a.q_ref, rtol=0, atol=1e-9)


def test_random_posture_genes_keep_the_solution_valid():
    """A GA generation: random genes over the limits; reachable rows are exact."""
    a = arm("ur5")
    goal = pinocchio_pose(a, a.q_ref)
    ik = SpatialGoalIK(a.model, a.frame_id, goal.translation, None, a.lower, a.upper, a.q_ref)
    genes = np.random.default_rng(5).uniform(a.lower[3:], a.upper[3:], (300, 3))
    sol = ik.solve(genes)
    assert sol.q.shape == (300, 6) and sol.reachable.shape == (300,)
    assert sol.reachable.mean() > 0.5
    assert np.all(np.isnan(sol.q[~sol.reachable]))
    good = sol.q[sol.reachable]
    np.testing.assert_array_equal(good[:, 3:], genes[sol.reachable])
    ep, _ = ik.task_errors(good)
    assert ep.max() < 1e-6


# ---------------------------------------------------------------------------
# Determinism


@pytest.mark.parametrize(("name", "pose"), [("ur5", False), ("panda", True), ("so100", False)])
def test_a_row_does_not_depend_on_its_batch(name, pose):
    a = arm(name)
    truth = random_configurations(a, 1, 21)[0]
    goal = pinocchio_pose(a, truth)
    ik = SpatialGoalIK(
        a.model, a.frame_id, goal.translation, goal.rotation if pose else None,
        a.lower, a.upper, a.q_ref,
    )  # fmt: skip
    post = list(ik.posture_joints)
    rng = np.random.default_rng(22)
    genes = rng.uniform(a.lower[post], a.upper[post], (24, len(post)))
    genes[0] = truth[post]  # surely reachable
    genes[1, 0] = a.upper[post[0]] + 0.1  # out of limits
    batch = ik.solve(genes)
    assert batch.reachable[0] and not batch.reachable[1]
    assert 0 < batch.reachable.sum() < 24
    other = ik.solve(np.vstack([genes[::-1], genes[:5]]))  # other neighbours, other positions
    for i in range(len(genes)):
        alone = ik.solve(genes[i : i + 1])
        assert alone.q.tobytes() == batch.q[i].tobytes()
        assert alone.reachable[0] == batch.reachable[i]
        assert other.q[len(genes) - 1 - i].tobytes() == batch.q[i].tobytes()
    again = ik.solve(genes)
    assert again.q.tobytes() == batch.q.tobytes()


def test_rows_do_not_depend_on_the_thread_count(monkeypatch):
    """Rows dealt to 1, 2 or 3 threads, or to any number of parts, give the same bits."""
    a = arm("ur5")
    goal = pinocchio_pose(a, random_configurations(a, 1, 51)[0])
    ik = SpatialGoalIK(a.model, a.frame_id, goal.translation, None, a.lower, a.upper, a.q_ref)
    genes = np.random.default_rng(52).uniform(a.lower[3:] - 0.2, a.upper[3:] + 0.2, (200, 3))
    runs = {}
    for threads in ("1", "2", "3"):
        monkeypatch.setenv("PLANNER_NUM_THREADS", threads)
        runs[threads] = ik._run(genes)
    monkeypatch.delenv("PLANNER_NUM_THREADS")
    serial = runs["1"]
    assert 0 < serial.reachable.sum() < 200 and not serial.in_limits.all()
    for run in runs.values():
        assert run.q.tobytes() == serial.q.tobytes()
        assert run.best_position.tobytes() == serial.best_position.tobytes()
        np.testing.assert_array_equal(run.reachable, serial.reachable)
    # the kernel itself, its rows dealt to up to 5 parts (each part every 5th row, ...)
    sol = ik._solver
    for parts in (1, 2, 5):
        q, status, best = np.empty((200, 6)), np.empty(200, dtype=np.int64), np.empty((200, 2))
        args = (
            np.array(genes), sol.gene_limits, sol.gene_of, sol.solved, ik._chain.place,
            ik._chain.turn, sol.seeds, sol.limits, sol.goal, 3, sol.settings, q, status, best,
        )  # fmt: skip
        run_parts(kernels.ik_rows, args, 200, parts, min_rows=1)
        assert q.tobytes() == serial.q.tobytes()
        np.testing.assert_array_equal(status == kernels.REACHED, serial.reachable)


def test_one_compiled_variant_of_each_kernel():
    """Whatever the caller passes (read-only or list genes, one row or many, goals per row),
    each kernel and inner function is compiled once (a second variant is a second compile)."""
    a = arm("panda")
    goal = pinocchio_pose(a, a.q_ref)
    for rotation in (None, goal.rotation):
        ik = SpatialGoalIK(
            a.model, a.frame_id, goal.translation, rotation, a.lower, a.upper, a.q_ref
        )
        post = list(ik.posture_joints)
        genes = np.tile(a.q_ref[post], (3, 1))
        genes.setflags(write=False)
        ik.solve(genes)
        ik.solve(genes.tolist())
        ik.solve_one(genes[0])
        ik.reasons(genes[:1])
        rotations = None if rotation is None else np.array([goal.rotation] * 3)
        ik._solve_goals(np.array([goal.translation] * 3), rotations, genes)
        ik.residual(np.array([a.q_ref]))
    q = random_configurations(a, 2, 3)
    q.setflags(write=False)
    frame_kinematics(a.model, a.frame_id, q)
    frame_kinematics(a.model, a.frame_id, q[0])
    for name in ("ik_rows", "frame_rows"):
        assert len(getattr(kernels, name).signatures) == 1, name
    # inner functions: compiled once, with their first caller (none when loaded from the cache)
    for name in ("_segments", "_pose_error", "_log3", "_step", "_descend"):
        assert len(getattr(kernels, name).signatures) <= 1, name


def reference_solve(
    ik: SpatialGoalIK, genes: np.ndarray
) -> tuple[np.ndarray | None, float, float]:
    """One row by the algorithm of ``SpatialGoalIK``'s docstring, step by step, on Pinocchio.

    Returns:
        The configuration (None if unreachable), and the position [m] and
        rotation [rad] errors of the winning or else the best attempt.
    """
    model, data = ik.model, ik.model.createData()
    s, post = list(ik.solved_joints), list(ik.posture_joints)
    lo, hi, d = ik.lower[s], ik.upper[s], ik.task_dim
    if not np.all((genes >= ik.lower[post]) & (genes <= ik.upper[post])):
        return None, np.inf, np.inf if d == 6 else 0.0

    def error(q: np.ndarray) -> np.ndarray:
        pin.framesForwardKinematics(model, data, q)
        M = data.oMf[ik.frame_id]
        e = ik.position - M.translation
        return e if d == 3 else np.concatenate([e, pin.log3(ik.rotation @ M.rotation.T)])

    def errors(e: np.ndarray) -> tuple[float, float]:
        return float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))

    def done(e: np.ndarray) -> bool:
        ep, er = errors(e)
        return ep < ik.position_tolerance and er < ik.rotation_tolerance

    attempts = []
    for seed in ik.seeds:
        q = np.zeros(model.nq)
        q[post], q[s] = genes, seed
        e, lam = error(q), ik.damping
        norms = [np.linalg.norm(e)]
        ok = done(e)
        for it in range(1, ik.max_iterations + 1):
            if ok:
                break
            J = pin.computeFrameJacobian(model, data, q, ik.frame_id, pin.LOCAL_WORLD_ALIGNED)
            J = J[:d, s]
            g = J.T @ e
            Jb = J * ~(((q[s] <= lo) & (g < 0.0)) | ((q[s] >= hi) & (g > 0.0)))
            dq = Jb.T @ np.linalg.solve(Jb @ Jb.T + lam**2 * np.eye(d), e)
            if np.abs(dq).max() > ik.max_step:
                dq *= ik.max_step / np.abs(dq).max()
            x = q[s] + dq
            outside = (x < lo) | (x > hi)
            x = np.where((hi - lo >= 2 * np.pi) & outside, lo + np.mod(x - lo, 2 * np.pi), x)
            qt = q.copy()
            qt[s] = np.clip(x, lo, hi)
            et = error(qt)
            ok = done(et)
            take = ok or np.linalg.norm(et) < np.linalg.norm(e)
            stuck = not take and lam >= 10.0  # a local minimum
            if take:
                q, e = qt, et
            lam = max(lam / 3.0, 1e-3) if take else min(lam * 4.0, 10.0)
            stuck |= it >= 10 and np.linalg.norm(e) > 0.5 * norms[it - 10]  # a stall
            norms.append(np.linalg.norm(e))
            if stuck:
                break
        if ok:
            return q, *errors(e)
        attempts.append(errors(e))
    later = [p + r for p, r in attempts[1:]]
    pick = int(np.argmin(later)) + 1
    if later[pick - 1] < sum(attempts[0]):
        return None, *attempts[pick]
    return None, *attempts[0]


@pytest.mark.parametrize(
    ("name", "pose", "stretch"), [("ur5", False, 1.0), ("panda", True, 1.0), ("so100", False, 1.8)]
)
def test_solver_is_its_documented_algorithm(name, pose, stretch):
    """The kernel against :func:`reference_solve` (numpy and Pinocchio, one step at a time):
    the same rows reachable, the same solution (the same seed and steps, up to rounding),
    the same best residuals of the rows that fail.  (The SO-100's goal is moved away from
    its base, out of reach for some genes.)"""
    a = arm(name)
    truth = random_configurations(a, 1, 61)[0]
    goal = pinocchio_pose(a, truth)
    ik = SpatialGoalIK(
        a.model, a.frame_id, stretch * goal.translation, goal.rotation if pose else None,
        a.lower, a.upper, a.q_ref,
    )  # fmt: skip
    post = list(ik.posture_joints)
    span = a.upper[post] - a.lower[post]
    genes = np.random.default_rng(62).uniform(
        a.lower[post] - 0.05 * span, a.upper[post] + 0.05 * span, (30, len(post))
    )
    genes[0] = truth[post]
    run = ik._run(genes)
    for i, g in enumerate(genes):
        q, ep, er = reference_solve(ik, g)
        assert run.reachable[i] == (q is not None), i
        if q is not None:
            np.testing.assert_allclose(run.q[i], q, rtol=0, atol=1e-9)
            np.testing.assert_array_equal(run.q[i, post], g)
        else:
            np.testing.assert_allclose(run.best_position[i], ep, rtol=1e-6, atol=1e-12)
            np.testing.assert_allclose(run.best_rotation[i], er, rtol=1e-6, atol=1e-12)
    # the rows cover the cases: solved, unreachable, genes outside the limits
    assert run.reachable.any() and not run.reachable[run.in_limits].all()
    assert not run.in_limits.all()


# ---------------------------------------------------------------------------
# Failures


def test_out_of_reach_goal_is_unreachable():
    a = arm("ur5")
    far = pinocchio_pose(a, a.q_ref).translation + np.array([10.0, 0.0, 0.0])
    ik = SpatialGoalIK(a.model, a.frame_id, far, None, a.lower, a.upper, a.q_ref)
    genes = np.array([[-1.9, -1.57, 0.0], [0.0, 0.0, 0.0]])
    sol = ik.solve(genes)
    assert not sol.reachable.any()
    assert np.all(np.isnan(sol.q)) and sol.q.shape == (2, 6)
    reason = ik.reason(genes[0])
    assert reason.startswith("did not converge within 60 iterations from any of 10 seeds")
    # the best attempt stretches the arm towards the goal: ~10 m - the reach remain
    best = float(reason.split("best residual ")[1].split(" m")[0])
    assert 8.5 < best < 10.0


def test_out_of_reach_pose_goal_reports_both_residuals():
    a = arm("panda")
    far = pinocchio_pose(a, a.q_ref)
    ik = SpatialGoalIK(
        a.model, a.frame_id, far.translation + [0.0, 0.0, 5.0], far.rotation,
        a.lower, a.upper, a.q_ref,
    )  # fmt: skip
    genes = np.array([[0.0], [0.5]])
    sol = ik.solve(genes)
    assert not sol.reachable.any() and np.all(np.isnan(sol.q))
    run = ik._run(genes)
    reasons = ik.reasons(genes)
    for i, reason in enumerate(reasons):
        assert reason == (
            "did not converge within 60 iterations from any of 26 seeds "
            f"(best residual {run.best_position[i]:.3g} m, {run.best_rotation[i]:.3g} rad)"
        )
        assert 3.5 < run.best_position[i] < 5.0  # ~5 m less the reach
        assert 0.0 <= run.best_rotation[i] <= np.pi


def test_posture_gene_outside_the_limits_is_unreachable():
    a = arm("panda")
    truth = random_configurations(a, 1, 31)[0]
    goal = pinocchio_pose(a, truth)
    ik = SpatialGoalIK(a.model, a.frame_id, goal.translation, None, a.lower, a.upper, a.q_ref)
    post = list(ik.posture_joints)
    genes = np.tile(truth[post], (4, 1))
    j = post[1]
    genes[1, 1] = a.upper[j] + 1e-9  # just outside: not clamped
    genes[2, 1] = a.lower[j] - 1.0
    genes[3, 0] = np.nan
    sol = ik.solve(genes)
    np.testing.assert_array_equal(sol.reachable, [True, False, False, False])
    assert np.all(np.isnan(sol.q[1:]))
    reasons = ik.reasons(genes)
    assert reasons[0] == ""
    for r in reasons[1:]:
        assert r.startswith("posture gene outside the joint limits")
    assert f"'{a.model.names[j + 1]}'" in reasons[1]


def test_pose_goal_needs_six_joints():
    a = arm("so100")
    assert a.model.nq == 5
    p, R = pose_from_spec([0.2, 0.0, 0.1], rpy=[0.0, 0.5, 0.0])
    with pytest.raises(ValueError, match="at least 6 joints, this one has 5"):
        SpatialGoalIK(a.model, a.frame_id, p, R, a.lower, a.upper, a.q_ref)
    # a position goal is fine and has 2 posture genes
    ik = SpatialGoalIK(a.model, a.frame_id, p, None, a.lower, a.upper, a.q_ref)
    assert ik.n_posture == 2


def test_bad_inputs():
    a = arm("ur5")
    p = pinocchio_pose(a, a.q_ref).translation
    ik = SpatialGoalIK(a.model, a.frame_id, p, None, a.lower, a.upper, a.q_ref)
    with pytest.raises(ValueError, match=r"\(B, 3\) posture genes"):
        ik.solve(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="rotation matrix"):
        SpatialGoalIK(a.model, a.frame_id, p, 2 * np.eye(3), a.lower, a.upper, a.q_ref)
    with pytest.raises(ValueError, match="lower > upper"):
        SpatialGoalIK(a.model, a.frame_id, p, None, a.upper, a.lower, a.q_ref)
    with pytest.raises(ValueError, match="q_ref"):
        SpatialGoalIK(a.model, a.frame_id, p, None, a.lower, a.upper, a.q_ref[:5])
    # a pose goal on the 6-joint UR5 has no posture genes
    pose = SpatialGoalIK(a.model, a.frame_id, p, np.eye(3), a.lower, a.upper, a.q_ref)
    assert pose.n_posture == 0
    assert pose.solve(np.zeros((3, 0))).q.shape == (3, 6)
    assert pose.solve(np.zeros(0)).q.shape == (1, 6)
    empty = ik.solve(np.zeros((0, 3)))
    assert empty.q.shape == (0, 6) and empty.reachable.shape == (0,)


# ---------------------------------------------------------------------------
# Goal specifications


def test_pose_from_spec():
    p, R = pose_from_spec([0.1, 0.2, 0.3])
    assert R is None
    np.testing.assert_array_equal(p, [0.1, 0.2, 0.3])
    # a turn by 90 degrees about z: (x, y, z, w) = (0, 0, sin 45, cos 45), scaled
    _, R = pose_from_spec([0, 0, 0], quaternion_xyzw=[0.0, 0.0, 3.0, 3.0])
    assert R is not None
    np.testing.assert_allclose(R, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    # against Pinocchio's quaternion (w first) for a generic one
    xyzw = np.array([0.1, -0.4, 0.3, 0.8])
    _, R = pose_from_spec([0, 0, 0], quaternion_xyzw=xyzw)
    x, y, z, w = xyzw / np.linalg.norm(xyzw)
    np.testing.assert_allclose(R, pin.Quaternion(w, x, y, z).toRotationMatrix(), atol=1e-15)
    _, R = pose_from_spec([0, 0, 0], rpy=[0.3, -0.2, 1.1])
    np.testing.assert_allclose(R, pin.rpy.rpyToMatrix(0.3, -0.2, 1.1), atol=1e-15)
    with pytest.raises(ValueError, match="zero"):
        pose_from_spec([0, 0, 0], quaternion_xyzw=[0, 0, 0, 0])
    with pytest.raises(ValueError, match="not both"):
        pose_from_spec([0, 0, 0], quaternion_xyzw=[0, 0, 0, 1], rpy=[0, 0, 0])
    with pytest.raises(ValueError, match="position"):
        pose_from_spec([0, 0])
