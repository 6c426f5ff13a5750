"""The feasibility check: its proofs are sound, each one confirmed by brute force.

* every certified blocked arc of joint 1, and every blocked cell of joints
  1-2, really collides: Coal (the general path, one configuration at a
  time) at dense samples of it finds a link of the prefix in contact;
* the first-joint proof's claim itself: no joint-1 angle of the start's
  stretch lets the rest of the arm reach the goal (dense samples, the
  triangle inequality of the chain written out);
* soundness over random layouts and two arms: wherever a search finds a
  verified plan, the check never said "infeasible";
* the statics bound is a lower bound of Pinocchio's gravity torque at goal
  configurations of every posture gene and both elbow branches;
* the planar closed forms and the general compiled path + Coal classify the
  same cells the same way;
* the command line: ``planner check``, ``planner plan``'s early exit with
  result.json and check.png, and ``planner replay`` refusing such a file.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pinocchio as pin
import pytest

import planner
from planner.cli import main
from planner.model.kinematics import PlanarGoalIK, point_positions_xy
from planner.model.planar_arm import (
    PAPER_EFFORTS,
    PAPER_LENGTHS,
    PAPER_MASSES,
    PlanarArm,
    write_planar_arm,
)
from planner.task import feasibility as feas
from planner.task.feasibility import Feasibility, StaticsCertificate, check
from planner.task.layouts import random_circles
from planner.task.scenario import Obstacle, RobotSpec, scenario_toml


def _flanked(scale: float = 0.8, spread: float = 1.0) -> planner.Scenario:
    """The paper's scenario plus two circles on either side of link 1's start angle."""
    sc = planner.load_scenario()
    th = planner.build_problem(sc).q_start[0]
    extra = [
        Obstacle(center=(scale * math.cos(th + a), scale * math.sin(th + a)), radius=0.2)
        for a in (spread, -spread)
    ]
    return sc.replace(obstacles=tuple(extra) + sc.obstacles)


@pytest.fixture(scope="module")
def flanked() -> planner.Scenario:
    return _flanked()


def _link_contact(problem: planner.Problem, q: np.ndarray, links: int) -> np.ndarray:
    """Whether Coal finds one of links 1..``links`` touching an obstacle, per row of ``q``."""
    d = problem.collision.distances(q)[:, :links, : problem.collision.n_obstacles]
    return (d <= 0).any(axis=(1, 2))


def test_first_joint_proof_words_and_data(flanked):
    answer = check(flanked)
    assert answer.status == "infeasible" and answer.infeasible
    c = answer.certificate
    assert isinstance(c, feas.ArcCertificate)
    # the walls are the two added circles (obstacles 1 and 2), on their sides of the start
    assert c.below.obstacles == (2,) and c.above.obstacles == (1,)
    assert c.below.edge < c.start < c.above.edge
    words = answer.words()
    assert words.startswith("No plan exists: joint 1 would have to pass")
    assert "link 1 hits obstacle 1" in words and "link 1 hits obstacle 2" in words
    data = answer.to_dict()
    json.dumps(data, allow_nan=False)  # JSON as it is
    assert data["certificate"]["kind"] == "first_joint"
    assert data["certificate"]["below"]["edge"] == c.below.edge


def test_blocked_arcs_collide_at_dense_samples(flanked):
    """Each certified blocked arc: link 1 touches its obstacle at 2000 angles across it."""
    problem = planner.build_problem(flanked)
    c = check(problem).certificate
    assert isinstance(c, feas.ArcCertificate) and len(c.blocked) >= 2
    n_obs = problem.collision.n_obstacles
    for (a, b), obstacles in zip(c.blocked, c.blocked_obstacles, strict=True):
        q = np.zeros((2000, problem.robot.nq))
        q[:, 0] = np.linspace(a, b, 2000)
        d = problem.collision.distances(q)[:, 0, :n_obs]  # link 1, Coal
        hit = d[:, [o - 1 for o in obstacles]].min(axis=1)
        assert (hit <= 0).all(), (a, b, obstacles, hit.max())


def test_no_angle_of_the_stretch_reaches_the_goal(flanked):
    """The proof's claim by the chain's reach: |goal - joint 2| > l2 + l3 across the stretch."""
    problem = planner.build_problem(flanked)
    c = check(problem).certificate
    assert isinstance(c, feas.ArcCertificate)
    q = np.zeros((5000, 3))
    q[:, 0] = np.linspace(c.below.edge, c.above.edge, 5000)
    joint2 = point_positions_xy(problem.robot, q)[:, 1]
    far = np.linalg.norm(joint2 - np.asarray(problem.goal), axis=1)
    assert far.min() > PAPER_LENGTHS[1] + PAPER_LENGTHS[2]


def _ringed_goal() -> planner.Scenario:
    """The paper's arm and goal, eight circles in a closed ring of radius 0.45 m about it."""
    sc = planner.load_scenario()
    gx, gy = sc.goal.position
    ring = tuple(
        Obstacle(center=(gx + 0.45 * math.cos(a), gy + 0.45 * math.sin(a)), radius=0.2)
        for a in np.linspace(0, 2 * math.pi, 8, endpoint=False)
    )
    return sc.replace(obstacles=ring)


def test_goal_proof_every_goal_configuration_collides():
    """The last link must cross the ring: proven, and Coal agrees at 14400 goal configurations."""
    problem = planner.build_problem(_ringed_goal())
    answer = check(problem)
    c = answer.certificate
    assert isinstance(c, feas.GoalCertificate) and c.k == 1 and c.links == (3,)
    assert answer.words().startswith("No plan exists: no configuration that puts the end")
    assert c.reachable.any() and (c.blocked | ~c.reachable).all()
    phi = np.linspace(-math.pi, math.pi, 7200)
    for elbow in ("up", "down"):
        q, ok = PlanarGoalIK(problem.robot, elbow=elbow).solve(problem.goal, phi)
        assert ok.sum() > 1000
        assert _link_contact(problem, q[ok], 3).all()


def test_goal_tests_hold_every_goal_configuration():
    """Property: a cell of joints 1..k around a goal configuration is never ruled out.

    For k = 1, 2, 3 and random cells of any size that contain a goal
    configuration of the 3R (the k = 3 test fixes the last link's direction,
    the k = 2 test its collision), ``may_reach`` keeps the cell.
    """
    problem = planner.build_problem(planner.load_scenario())
    chain = feas._Chain(problem)
    rng = np.random.default_rng(5)
    phi = rng.uniform(-math.pi, math.pi, 400)
    q, ok = PlanarGoalIK(problem.robot, elbow="up").solve(problem.goal, phi)
    goals = q[ok]
    clear = ~problem.collision.collides(goals, point_positions_xy(problem.robot, goals))
    assert clear.sum() > 50
    for k in (1, 2, 3):
        for g in goals[clear]:
            half = rng.uniform(1e-4, 0.2, k)
            centre = g.copy()
            centre[:k] += rng.uniform(-1, 1, k) * half  # the goal lies inside the cell
            assert chain.may_reach(centre[None], half, k)[0], (k, g, half)
    # and it rules out: small cells at random configurations hardly ever hold a goal
    anywhere = rng.uniform(-math.pi, math.pi, (2000, 3))
    kept = [chain.may_reach(anywhere, np.full(k, 0.01), k).mean() for k in (1, 2, 3)]
    assert kept[0] < 0.6 and kept[1] < 0.1 and kept[2] < 0.01, kept


def test_a_fixed_goal_orientation_fixes_the_wrist(flanked):
    """With the goal's orientation given, joint 3's origin is the target: joint 2 must reach it."""
    from planner.model.kinematics import last_link_tip
    from planner.task.scenario import GoalSpec

    sc = flanked.replace(goal=GoalSpec(position=flanked.goal.position, orientation=2.5))
    problem = planner.build_problem(sc)
    c = check(problem).certificate
    assert isinstance(c, feas.ArcCertificate)
    wrist = np.asarray(problem.goal) - last_link_tip(problem.robot, 2.5)
    q = np.zeros((5000, 3))
    q[:, 0] = np.linspace(c.below.edge, c.above.edge, 5000)
    joint2 = point_positions_xy(problem.robot, q)[:, 1]
    assert np.linalg.norm(joint2 - wrist, axis=1).min() > PAPER_LENGTHS[1]
    ik = PlanarGoalIK(problem.robot, orientation=2.5)
    q_goal, ok = ik.solve(problem.goal, np.zeros((1, 0)))
    assert ok[0] and np.allclose(point_positions_xy(problem.robot, q_goal)[0, 2], wrist)


def test_a_limit_can_be_the_wall(tmp_path):
    """Joint 1 limited to [0, 2.5] rad: the limit closes the stretch below, a circle above."""
    arm = PlanarArm(
        lengths=PAPER_LENGTHS,
        tip_masses=PAPER_MASSES,
        efforts=PAPER_EFFORTS,
        lower=(0.0, -6.2, -6.2),
        upper=(2.5, 6.2, 6.2),
    )
    urdf = write_planar_arm(arm, tmp_path / "limited.urdf")
    sc = planner.load_scenario()
    th = planner.build_problem(sc).q_start[0]
    ob = Obstacle(center=(0.8 * math.cos(th + 1.0), 0.8 * math.sin(th + 1.0)), radius=0.2)
    sc = sc.replace(robot=RobotSpec(urdf=str(urdf)), obstacles=(ob,))
    answer = check(sc)
    c = answer.certificate
    assert isinstance(c, feas.ArcCertificate)
    assert c.below.limit and c.below.edge == 0.0 and not c.above.limit
    assert "its limit 0°" in answer.words()


def test_blocked_cells_of_joints_1_2_collide(flanked):
    """Blocked cells of joints 1-2: Coal finds link 1 or 2 touching at random points of each."""
    problem = planner.build_problem(flanked)
    chain = feas._Chain(problem)
    feas._first_joint(chain, 10**6)
    feas._prefix(chain, 2, 10**6)
    blocked, _ = chain.grids[2]
    cells = blocked.shape[0]
    width = 2 * math.pi / cells
    idx = np.argwhere(blocked)
    assert len(idx) > 1000
    rng = np.random.default_rng(0)
    pick = idx[rng.choice(len(idx), 600, replace=False)]
    corners = np.repeat(pick, 4, axis=0)
    q = np.zeros((len(corners), problem.robot.nq))
    q[:, :2] = -math.pi + (corners + rng.uniform(0, 1, corners.shape)) * width
    q[:, 2] = rng.uniform(-math.pi, math.pi, len(q))  # joint 3 cannot matter
    assert _link_contact(problem, q, 2).all()


def test_blocked_cells_of_a_spatial_arm_collide():
    """The UR5's blocked cells of joints 1-2 (the upper arm in the table): Coal confirms them."""
    problem = planner.build_problem(planner.load_scenario("builtin:ur5_shelf.toml"))
    chain = feas._Chain(problem)
    feas._first_joint(chain, 10**6)
    feas._prefix(chain, 2, 10**6)
    blocked, _ = chain.grids[2]
    width = 2 * math.pi / blocked.shape[0]
    idx = np.argwhere(blocked)
    assert len(idx) > 1000
    rng = np.random.default_rng(1)
    pick = idx[rng.choice(len(idx), 500, replace=False)]
    q = np.tile(problem.q_start, (len(pick), 1))
    q[:, :2] = -math.pi + (pick + rng.uniform(0, 1, pick.shape)) * width
    q[:, 2:] = rng.uniform(-math.pi, math.pi, (len(q), problem.robot.nq - 2))
    assert _link_contact(problem, q, 2).all()
    start = (problem.q_start[:2] + math.pi) % (2 * math.pi) - math.pi
    assert not blocked[
        tuple(np.minimum((start + math.pi) // width, blocked.shape[0] - 1).astype(int))
    ]


def test_planar_closed_forms_agree_with_the_general_path():
    """Same layouts: the same blocked arcs of joint 1 and the same blocked cells of joints 1-2.

    The general path asks Coal only in fine cells (``EXACT_MOVE``), so it
    proves coarse blocked cells through their children: the same union.
    """
    sc = planner.load_scenario()
    for i in range(4):
        rng = np.random.default_rng([11, i])
        problem = planner.build_problem(random_circles(sc, rng, 5, radius=(0.15, 0.4)))
        out = []
        for general in (False, True):
            chain = feas._Chain(problem, general=general)
            feas._first_joint(chain, 10**6)
            feas._prefix(chain, 2, 10**6)
            assert chain.arcs is not None
            arcs, _ = feas._merge([(a, b, "", ()) for a, b, _ in chain.arcs])
            out.append((arcs, chain.grids[2][0]))
        (arcs_p, grid_p), (arcs_g, grid_g) = out
        assert arcs_p.shape == arcs_g.shape and np.array_equal(arcs_p, arcs_g)
        assert np.array_equal(grid_p, grid_g)


@pytest.mark.parametrize("scenario_name", ["builtin:paper.toml", "builtin:planar5r.toml"])
def test_never_infeasible_where_a_search_finds_a_plan(scenario_name):
    """Property over random layouts: a verified plan and an "infeasible" answer never meet."""
    base = planner.load_scenario(scenario_name)
    base = base.replace(ga=dataclasses.replace(base.ga, population=30, generations=60))
    claims = found = 0
    for i in range(10 if scenario_name.endswith("paper.toml") else 5):
        rng = np.random.default_rng([23, i])
        sc = random_circles(base, rng, int(rng.integers(3, 7)), radius=(0.1, 0.4))
        answer = check(sc)
        result = planner.plan(sc, seed=0)
        found += result.feasible
        claims += answer.infeasible
        assert not (answer.infeasible and result.feasible), i
    assert found >= 2  # the property was exercised


def test_shipped_scenarios_are_not_claimed_infeasible():
    """Each shipped scenario has verified plans (docs/compare.md): never "infeasible"."""
    from planner.task.scenario import builtin_scenario_names

    for name in builtin_scenario_names():
        answer = check(planner.load_scenario("builtin:" + name))
        assert answer.status == "unknown", (name, answer.words())


def test_statics_at_the_start(tmp_path):
    """Joint 2's limit below its gravity torque at the start: proven, with Pinocchio's value."""
    sc = planner.load_scenario()
    q0 = planner.build_problem(sc).q_start
    robot = planner.build_problem(sc).robot
    g = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), q0)
    limit = 0.5 * abs(float(g[1]))
    arm = PlanarArm(lengths=PAPER_LENGTHS, tip_masses=PAPER_MASSES, efforts=(50.0, limit, 10.0))
    urdf = write_planar_arm(arm, tmp_path / "weak.urdf")
    answer = check(sc.replace(robot=RobotSpec(urdf=str(urdf))))
    c = answer.certificate
    assert isinstance(c, StaticsCertificate) and c.where == "start" and c.joint == 2
    assert c.torque == pytest.approx(float(g[1]), rel=1e-12)
    assert c.excess == pytest.approx(abs(float(g[1])) - limit)
    assert "at rest at the start, joint 2 must hold" in answer.words()


def test_statics_goal_bound_holds_at_every_goal_posture(tmp_path):
    """The closed-form bound of |G1| at the goal is below Pinocchio's |G1| at every IK solution."""
    arm = PlanarArm(lengths=PAPER_LENGTHS, tip_masses=(1.1, 0.8, 6.0), efforts=(50.0, 300, 300))
    urdf = write_planar_arm(arm, tmp_path / "heavy.urdf")
    sc = planner.load_scenario()
    sc = sc.replace(robot=RobotSpec(urdf=str(urdf)))
    problem = planner.build_problem(sc)
    cert = feas._statics(problem)
    assert isinstance(cert, StaticsCertificate) and cert.where == "goal" and cert.joint == 1
    model = problem.robot.model
    data = model.createData()
    phi = np.linspace(-math.pi, math.pi, 3601)
    least = math.inf
    for elbow in ("up", "down"):
        q, ok = PlanarGoalIK(problem.robot, elbow=elbow).solve(problem.goal, phi)
        assert ok.any()
        for row in q[ok]:
            least = min(least, abs(float(pin.computeGeneralizedGravity(model, data, row)[0])))
    assert cert.torque <= least
    assert cert.torque > 50.0  # and it proves the limit of 50 N·m too small
    assert least - cert.torque < 0.6 * least  # not a vacuous bound


def test_no_statics_proof_for_a_vertical_first_axis():
    """The UR5's joint 1 turns about the vertical: gravity puts no torque on it, no goal proof."""
    problem = planner.build_problem(planner.load_scenario("builtin:ur5_shelf.toml"))
    assert feas._statics(problem) is None


def test_feasibility_validates_itself():
    with pytest.raises(ValueError, match="status must be one of"):
        Feasibility("maybe", None, (), (), 0, 0.0)
    with pytest.raises(ValueError, match="needs a certificate"):
        Feasibility("infeasible", None, (), (), 0, 0.0)
    with pytest.raises(ValueError, match="budget must be a positive integer"):
        check(planner.load_scenario(), budget=0)


def test_budget_bounds_the_work(flanked):
    """A budget too small for a stage skips it (and says so): never a wrong answer."""
    answer = check(planner.load_scenario(), budget=50)
    assert answer.status == "unknown" and answer.distance_queries <= 50
    assert any("budget" in s for s in answer.skipped)


def test_cli_check_plan_and_replay(flanked, tmp_path, capsys):
    path = tmp_path / "flanked.toml"
    path.write_text(scenario_toml(flanked))
    # planner check, proofs only
    assert (
        main(["check", "--scenario", str(path), "--no-search", "--out", str(tmp_path / "c")]) == 1
    )
    out = capsys.readouterr().out
    assert "No plan exists: joint 1 would have to pass" in out
    data = json.loads((tmp_path / "c" / "check.json").read_text())
    assert data["format"] == "planner.result.check" and data["status"] == "infeasible"
    assert (tmp_path / "c" / "check.png").stat().st_size > 10_000
    # planner plan stops before the search, with the proof in result.json
    assert main(["plan", "--scenario", str(path), "--out", str(tmp_path / "p")]) == 1
    captured = capsys.readouterr()
    assert "No plan exists" in captured.err and "No search was run" in captured.err
    result = json.loads((tmp_path / "p" / "result.json").read_text())
    assert result["status"] == "infeasible" and result["feasible"] is False
    assert result["check"]["certificate"]["kind"] == "first_joint"
    assert "history" not in result and "trajectory" not in result
    assert sorted(p.name for p in (tmp_path / "p").iterdir()) == ["check.png", "result.json"]
    # the replay refuses it in one line
    assert (
        main(["replay", str(tmp_path / "p" / "result.json"), "--html", str(tmp_path / "r.html")])
        == 2
    )
    assert "holds no plan" in capsys.readouterr().err
    assert not (tmp_path / "r.html").exists()
    # --no-check runs the search, which finds nothing verified
    args = ["plan", "--scenario", str(path), "--out", str(tmp_path / "n"), "--no-check", "-q"]
    assert main([*args, "--population", "10", "--generations", "3", "--no-figures"]) == 1
    result = json.loads((tmp_path / "n" / "result.json").read_text())
    assert "history" in result and "status" not in result


def test_cli_check_finds_a_plan_for_the_paper(tmp_path, capsys):
    path = tmp_path / "small.toml"
    sc = planner.load_scenario()
    path.write_text(scenario_toml(sc.replace(ga=dataclasses.replace(sc.ga, generations=60))))
    assert main(["check", "--scenario", str(path), "--out", str(tmp_path / "c")]) == 0
    out = capsys.readouterr().out
    assert out.startswith("A plan exists") and "dense verification passed" in out
    data = json.loads((tmp_path / "c" / "check.json").read_text())
    assert data["status"] == "feasible" and data["plan"]["feasible"] is True
    assert main(["check", "--scenario", str(path), "--no-search"]) == 3
    assert capsys.readouterr().out.startswith("Unknown:")


#: A layout of the 5R arm (scripts/bench_check.py's 5R layout 31) closed off in joints 1-2.
FIVE_R_CLOSED = (
    (0.9398060820662759, 1.327354482647826, 0.298263257902882),
    (1.9712394410791243, 0.7194563941997453, 0.28116251626638666),
    (0.687238885607958, -0.39367752946343465, 0.20849029904791586),
    (-0.3948622697056025, -0.7612235426331541, 0.3235693851318663),
    (-2.20264306495574, -1.0919973083986583, 0.10317188424986709),
)


def test_prefix_proof_no_goal_configuration_in_the_start_region(tmp_path):
    """The 5R layout: no goal configuration of 60000 postures has joints 1-2 in the region."""
    sc = planner.load_scenario("builtin:planar5r.toml")
    sc = sc.replace(
        obstacles=tuple(Obstacle(center=(x, y), radius=r) for x, y, r in FIVE_R_CLOSED)
    )
    problem = planner.build_problem(sc)
    answer = check(problem)
    c = answer.certificate
    assert isinstance(c, feas.PrefixCertificate) and c.k == 2
    assert "in the angles of joints 1-2" in answer.words()
    assert 0 < c.region.mean() < 1 and not (c.region & c.blocked).any()
    width = 2 * math.pi / c.cells
    rng = np.random.default_rng(2)
    posture = rng.uniform(-math.pi, math.pi, (30000, problem.goal_ik.n_posture))
    seen = 0
    for elbow in ("up", "down"):
        q, ok = PlanarGoalIK(problem.robot, elbow=elbow).solve(problem.goal, posture)
        prefix = (q[ok][:, :2] + math.pi) % (2 * math.pi)
        cell = np.minimum(prefix // width, c.cells - 1).astype(int)
        assert not c.region[cell[:, 0], cell[:, 1]].any()
        seen += int(ok.sum())
    assert seen > 1000
    from planner.output.check_figure import write_check_figure

    assert write_check_figure(problem, answer, tmp_path / "p.png").stat().st_size > 10_000
    ring = planner.build_problem(_ringed_goal())
    out = write_check_figure(ring, check(ring), tmp_path / "g.png")
    assert out.stat().st_size > 10_000
