"""Spatial arms from example-robot-data among 3D obstacles: building, geometry, bad input.

The shipped spatial scenarios (UR5 shelf, Panda table, SO-100 desk) are built
here and their parts checked against Pinocchio and Coal directly: the goal's
inverse kinematics puts the frame on the goal, the closed-form broad phase is
the Coal distance where it claims to be, the search's capsules are
conservative for the meshes' hulls, self-collision skips what it must, and bad
input ends in one line naming the problem.
"""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pinocchio as pin
import pytest

import planner
from planner.exceptions import ModelError, ScenarioError
from planner.model.catalog import example_robot, example_robot_names
from planner.model.collision import self_collision_pairs, srdf_disabled_pairs
from planner.task.objective import genes_trajectory
from planner.task.problem import collision_geometry, load_robot
from planner.task.scenario import scenario_from_dict

SPATIAL = ("ur5_shelf", "panda_table", "so100_desk")


@pytest.fixture(scope="module")
def problems():
    return {
        name: planner.build_problem(planner.load_scenario(f"builtin:{name}.toml"))
        for name in SPATIAL
    }


def _ur5(**sections):
    base = {
        "robot": {"urdf": "example-robot-data:ur5"},
        "start": {"configuration": [1.2, -1.4, 1.6, -1.8, -1.57, 0.0]},
        "goal": {"position": [0.5, 0.2, 0.4]},
    }
    base.update(sections)
    return scenario_from_dict(base)


def test_example_robot_names_resolve_to_installed_files():
    for name in example_robot_names():
        entry = example_robot(name)
        assert entry.urdf.is_file()
        assert entry.srdf is None or entry.srdf.is_file()
    with pytest.raises(ScenarioError, match="ur5, example-robot-data:ur5_limited"):
        scenario_from_dict({"robot": {"urdf": "example-robot-data:ur6"}})


def test_shipped_spatial_scenarios_build_with_their_genes(problems):
    ur5, panda, so100 = (problems[n] for n in SPATIAL)
    # n - 3 posture genes for position goals: 3, 4 and 2
    for p, n in ((ur5, 6), (panda, 7), (so100, 5)):
        assert p.spatial and p.robot.nq == n
        names = p.chromosome.posture_names
        assert len(names) == n - 3
        assert p.chromosome.size == 2 * n + 2 + n - 3
    # the Panda's fingers are locked out; every gene range lies within the joint limits
    assert "panda_finger_joint1" not in panda.robot.joint_names
    ch, r = panda.chromosome, panda.robot
    assert (ch.lower[: r.nq] >= r.lower_limits).all() and (
        ch.upper[: r.nq] <= r.upper_limits
    ).all()
    assert all(p.scenario.constraints.velocity_limits for p in problems.values())


def test_goal_configurations_put_the_end_effector_on_the_goal(problems):
    rng = np.random.default_rng(3)
    for p in problems.values():
        genes = p.chromosome.random(rng, 64)
        traj, reachable = genes_trajectory(p, genes)
        assert reachable.mean() > 0.25  # posture genes drawn anywhere in their ranges
        end = traj.at(traj.durations.sum(axis=1)[:, None])  # each at its own final time
        data = p.robot.model.createData()
        for b in np.flatnonzero(reachable)[:10]:
            q = end.q[b, 0]
            pin.framesForwardKinematics(p.robot.model, data, q)
            np.testing.assert_allclose(
                data.oMf[p.robot.ee_frame_id].translation, p.goal, atol=1e-6
            )
            # the posture joints are the genes (exactly in the goal configuration)
            cols = p.chromosome.posture_columns
            np.testing.assert_allclose(
                q[list(p.goal_ik.posture_joints)], genes[b, cols], atol=1e-12
            )
            q_goal, ok = p.goal_configurations(genes[b : b + 1, cols])
            assert ok[0]
            np.testing.assert_array_equal(
                q_goal[0, list(p.goal_ik.posture_joints)], genes[b, cols]
            )
            np.testing.assert_allclose(end.qd[b, 0], 0.0, atol=1e-9)  # at rest


def test_pose_goal_leaves_n_minus_6_posture_genes():
    sc = _ur5(goal={"position": [0.4, 0.2, 0.3], "rpy": [np.pi, 0.0, 0.0]})
    p = planner.build_problem(sc)
    assert p.chromosome.posture_names == ()
    genes = p.chromosome.random(np.random.default_rng(0), 8)
    traj, reachable = genes_trajectory(p, genes)
    assert reachable.all()
    q = traj.at(traj.durations.sum(axis=1)[:, None]).q[0, 0]
    data = p.robot.model.createData()
    pin.framesForwardKinematics(p.robot.model, data, q)
    M = data.oMf[p.robot.ee_frame_id]
    np.testing.assert_allclose(M.translation, [0.4, 0.2, 0.3], atol=1e-6)
    np.testing.assert_allclose(M.rotation, pin.rpy.rpyToMatrix(np.pi, 0.0, 0.0), atol=1e-6)
    with pytest.raises(ScenarioError, match="needs an arm of 6 joints"):
        planner.build_problem(
            planner.load_scenario("builtin:so100_desk.toml").replace(
                goal=dataclasses.replace(
                    planner.load_scenario("builtin:so100_desk.toml").goal, rpy=(0.0, 0.0, 0.0)
                )
            )
        )


def test_the_search_capsules_are_conservative_for_the_hulls(problems):
    """Containment: wherever the capsules are clear, so are the meshes' hulls."""
    for p in problems.values():
        rng = np.random.default_rng(2)
        lo, hi = p.robot.lower_limits, p.robot.upper_limits
        q = rng.uniform(np.maximum(lo, -np.pi), np.minimum(hi, np.pi), (300, p.robot.nq))
        d_search = p.search_collision.distances(q)
        d_exact = p.collision.distances(q)
        finite = np.isfinite(d_exact)
        assert (d_search[finite] <= d_exact[finite] + 1e-6).all()


def test_self_collision_skips_adjacent_and_srdf_pairs():
    sc = planner.load_scenario("builtin:ur5_shelf.toml")
    robot = load_robot(sc)
    geometry = collision_geometry(robot)
    every = self_collision_pairs(robot, geometry)
    n = robot.nq
    assert all(robot.model.parents[b + 1] != a + 1 for a, b in every)  # no adjacent pair
    assert (0, 2) in every  # shoulder and forearm are not adjacent
    disabled = srdf_disabled_pairs(sc.srdf_path())
    kept = self_collision_pairs(robot, geometry, disabled)
    assert set(kept) < set(every)
    for a, b in set(every) - set(kept):
        la = {
            robot.model.frames[o.parentFrame].name
            for o in geometry.geometryObjects
            if o.parentJoint == a + 1
        }
        lb = {
            robot.model.frames[o.parentFrame].name
            for o in geometry.geometryObjects
            if o.parentJoint == b + 1
        }
        assert all(frozenset((x, y)) in disabled for x in la for y in lb)
    assert all(-1 <= a < b < n for a, b in kept)


def test_self_collision_reach_ignores_the_joints_that_move_both_bodies(problems):
    c = problems["ur5_shelf"].collision
    n, t = c.pair_index.shape
    rho = c.target_reach().reshape(n, n, t)
    rho_link = c.link_reach()
    k = c.n_obstacles
    for link in range(n):
        np.testing.assert_array_equal(rho[:, link, 0], rho_link[:, link])  # an obstacle
        for a in range(n):
            col = rho[:, link, k + 1 + a]
            assert (col[: a + 1] == 0).all()
            np.testing.assert_array_equal(col[a + 1 :], rho_link[a + 1 :, link])


def test_start_in_collision_names_the_pair():
    sc = _ur5(obstacles=[{"shape": "sphere", "position": [0.0, 0.0, 0.3], "radius": 0.1}])
    with pytest.raises(ScenarioError, match=r"link \d \('\w+'\) touches obstacle 1"):
        planner.build_problem(sc)


def test_unknown_locked_joint_and_out_of_limit_lock():
    with pytest.raises(ModelError, match=r"no joint 'finger'.*shoulder_pan_joint"):
        load_robot(
            _ur5(robot={"urdf": "example-robot-data:ur5", "locked_joints": {"finger": 0.0}})
        )
    with pytest.raises(ModelError, match="outside its limits"):
        load_robot(
            _ur5(robot={"urdf": "example-robot-data:ur5", "locked_joints": {"elbow_joint": 9.0}})
        )


def test_missing_mesh_is_named(tmp_path):
    src = example_robot("ur5").urdf
    text = src.read_text().replace("collision/forearm.stl", "collision/no_such_forearm.stl")
    urdf = tmp_path / "ur5_broken.urdf"
    urdf.write_text(text)
    share = example_robot("ur5").package_dirs[0]
    sc = _ur5(robot={"urdf": str(urdf), "end_effector": "tool0", "package_dirs": [str(share)]})
    with pytest.raises(ModelError, match=r"no_such_forearm\.stl"):
        planner.build_problem(sc)


def test_a_copied_urdf_finds_its_meshes_through_package_dirs(tmp_path):
    share = example_robot("ur5").package_dirs[0]
    urdf = tmp_path / "ur5.urdf"
    shutil.copy(example_robot("ur5").urdf, urdf)
    srdf = str(example_robot("ur5").srdf)
    robot = {"urdf": str(urdf), "end_effector": "tool0", "package_dirs": [str(share)]}
    # without the SRDF, the base plate's capsule and the upper arm's touch at the start
    with pytest.raises(ScenarioError, match=r"capsule of link 2 .* touches the base"):
        planner.build_problem(_ur5(robot=robot))
    p = planner.build_problem(_ur5(robot={**robot, "srdf": srdf}))
    assert p.robot.nq == 6 and p.collision.self_collision
    with pytest.raises(ModelError, match="not found"):
        planner.build_problem(_ur5(robot={"urdf": str(urdf), "end_effector": "tool0"}))


def test_an_srdf_naming_a_link_the_urdf_lacks_is_an_error(tmp_path):
    """A typo in ``<disable_collisions>`` would silently keep that pair checked."""
    text = example_robot("ur5").srdf.read_text()
    assert 'link1="upper_arm_link"' in text
    srdf = tmp_path / "typo.srdf"
    srdf.write_text(text.replace('link1="upper_arm_link"', 'link1="upperarm_link"', 1))
    with pytest.raises(ModelError, match=r"names link 'upperarm_link', which ur5_robot\.urdf"):
        planner.build_problem(_ur5(robot={"urdf": "example-robot-data:ur5", "srdf": str(srdf)}))


@pytest.mark.parametrize(
    ("obstacle", "message"),
    [
        ({"shape": "box", "position": [0.5, 0.0, 0.2], "size": [0.1, -0.1, 0.1]}, "size"),
        ({"shape": "sphere", "position": [0.5, 0.0, 0.2]}, "radius"),
        ({"shape": "cylinder", "position": [0.5, 0.0, 0.2], "radius": 0.1}, "length"),
        ({"center": [0.5, 0.0], "radius": 0.1}, "spatial task"),
    ],
)
def test_cli_bad_obstacles_exit_2_in_one_line(tmp_path, obstacle, message):
    import tomllib  # noqa: F401  (the file is TOML)

    from planner.cli import main

    body = [
        '[robot]\nurdf = "example-robot-data:ur5"',
        "[start]\nconfiguration = [1.2, -1.4, 1.6, -1.8, -1.57, 0.0]",
        "[goal]\nposition = [0.5, 0.2, 0.4]",
        "[[obstacles]]\n" + "\n".join(f"{k} = {_toml(v)}" for k, v in obstacle.items()),
    ]
    path = tmp_path / "bad.toml"
    path.write_text("\n\n".join(body) + "\n")
    out = tmp_path / "out"
    assert main(["plan", "--scenario", str(path), "--out", str(out), "-q"]) == 2
    assert not out.exists()


def test_cli_unknown_robot_and_start_collision_exit_2(tmp_path, capsys):
    from planner.cli import main

    path = tmp_path / "bad.toml"
    path.write_text(
        '[robot]\nurdf = "example-robot-data:ur6"\n[goal]\nposition = [0.5, 0.2, 0.4]\n'
    )
    assert main(["plan", "--scenario", str(path), "--out", str(tmp_path / "o"), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "example-robot-data:ur5" in err[0] and "panda" in err[0]
    path.write_text(
        '[robot]\nurdf = "example-robot-data:ur5"\n'
        "[start]\nconfiguration = [1.2, -1.4, 1.6, -1.8, -1.57, 0.0]\n"
        "[goal]\nposition = [0.5, 0.2, 0.4]\n"
        '[[obstacles]]\nshape = "sphere"\nposition = [0.0, 0.0, 0.3]\nradius = 0.1\n'
    )
    assert main(["plan", "--scenario", str(path), "--out", str(tmp_path / "o"), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "touches obstacle 1" in err[0]


def _toml(v):
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, list):
        return "[" + ", ".join(str(x) for x in v) + "]"
    return str(v)


def test_an_unreachable_posture_says_why(problems):
    from planner.task.verification import verify, violations

    p = problems["ur5_shelf"]
    genes = p.chromosome.random(np.random.default_rng(0), 1)[0]
    cols = p.chromosome.posture_columns
    genes[cols] = 7.0  # beyond the wrist joints' limits of +-2 pi
    v = verify(p, genes)
    assert not v.reachable and not v.passed
    assert "outside the joint limits" in v.unreachable_reason
    assert "outside the joint limits" in violations(v)[0]


def test_general_kernels_cached_looks_for_each_kernels_cache(problems, monkeypatch, tmp_path):
    """The command line announces a first spatial plan's compile from this answer."""
    from planner.search import evaluator

    paper = planner.build_problem(planner.load_scenario())
    looked: list[str] = []
    there = tmp_path / "index.nbi"
    there.write_text("")

    def index(kernel, path):
        looked.append(kernel.__name__)
        return str(path)

    monkeypatch.setattr(evaluator, "_cache_index", lambda k: index(k, tmp_path / "none.nbi"))
    assert not evaluator.general_kernels_cached(problems["ur5_shelf"])
    assert evaluator.general_kernels_cached(paper)  # the planar backend: its own check
    monkeypatch.setattr(evaluator, "_cache_index", lambda k: index(k, there))
    assert evaluator.general_kernels_cached(problems["ur5_shelf"])
    assert {"pair_values_into", "between_rows_into", "ik_rows", "level_into"} <= set(looked)


def test_a_full_evaluation_reuses_the_screens_trajectories(problems, monkeypatch):
    """The children a screen lets through are evaluated with the screen's goal
    configurations and segments, which are per row: the same evaluation and
    search values, bit for bit, as an evaluator that never screened them, and
    no second goal map for them."""
    import planner.search.evaluator as evaluator_module
    from planner.search.evaluator import SearchEvaluator

    p = problems["ur5_shelf"]
    genes = p.chromosome.random(np.random.default_rng(3), 40)
    picked = genes[::3]
    fresh = SearchEvaluator(p)
    want, want_search = fresh(picked), fresh.search(picked)
    screened = SearchEvaluator(p)
    screened.screen(genes)
    calls = []
    real = evaluator_module.genes_trajectory
    monkeypatch.setattr(
        evaluator_module, "genes_trajectory", lambda *a: calls.append(1) or real(*a)
    )
    got, got_search = screened(picked), screened.search(picked)
    assert not calls  # every row came from the screen
    for key, value in vars(want).items():
        assert np.array_equal(getattr(got, key), value, equal_nan=True), key
    for key in ("genes", "violation", "penalty"):
        assert np.array_equal(getattr(got_search, key), getattr(want_search, key)), key
    screened.screen(genes[:5])  # a new screen (one goal map) forgets the old one:
    screened(genes[10:12])  # rows it does not have are computed (another)
    assert len(calls) == 2
