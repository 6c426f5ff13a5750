"""planner.model.planar_arm and scripts/make_planar_arm.py: planar n-link arm URDFs.

The written URDFs are read back by Pinocchio (the model the planner uses) and
by yourdfpy (the document itself), and the paper's arm is compared number by
number with the hand-written models/planar3r.urdf.
"""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy
from conftest import load_script
from waiting import CAP

from planner.model.planar_arm import PlanarArm, paper_arm, planar_arm_urdf, write_planar_arm
from planner.model.robot import Robot

ROOT = Path(__file__).resolve().parents[1]
PLANAR3R = ROOT / "models" / "planar3r.urdf"
SCRIPT = ROOT / "scripts" / "make_planar_arm.py"
TWO_PI = 2 * math.pi


def _world_axes(model: pin.Model, q: np.ndarray) -> np.ndarray:
    """World direction of each joint's axis at q, ``(n, 3)``."""
    data = model.createData()
    J = pin.computeJointJacobians(model, data, q)
    return J[3:, :].T.copy()


def _check_pinocchio(arm: PlanarArm, path: Path) -> None:
    """Pinocchio's model of the file has exactly the arm's numbers."""
    n = arm.n
    model = pin.buildModelFromUrdf(str(path))
    assert model.nq == model.nv == n and model.njoints == n + 1
    assert list(model.names) == ["universe"] + [f"joint{i + 1}" for i in range(n)]
    assert list(model.parents) == [0, *range(n)]  # a serial chain on the universe
    for i in range(n):
        j = i + 1
        assert model.joints[j].shortname().startswith("JointModelR")
        placement = model.jointPlacements[j]
        np.testing.assert_array_equal(placement.rotation, np.eye(3))
        np.testing.assert_array_equal(
            placement.translation, [arm.lengths[i - 1] if i else 0.0, 0.0, 0.0]
        )
        inertia = model.inertias[j]
        assert inertia.mass == arm.tip_masses[i]
        # Pinocchio adds the link's inertia to the joint's (zero) one: (m c) / m, 1 ulp off
        np.testing.assert_allclose(inertia.lever, [arm.lengths[i], 0.0, 0.0], rtol=1e-15, atol=0)
        np.testing.assert_array_equal(inertia.inertia, np.zeros((3, 3)))
    np.testing.assert_array_equal(model.effortLimit, arm.efforts)
    np.testing.assert_array_equal(model.velocityLimit, arm.velocity_limits)
    np.testing.assert_array_equal(model.lowerPositionLimit, arm.lower_limits)
    np.testing.assert_array_equal(model.upperPositionLimit, arm.upper_limits)
    np.testing.assert_array_equal(model.gravity.linear, [0.0, 0.0, -9.81])
    # every joint turns about world -Y, at any configuration
    rng = np.random.default_rng(n)
    for q in (np.zeros(n), rng.uniform(-np.pi, np.pi, n)):
        np.testing.assert_allclose(_world_axes(model, q), np.tile([0, -1, 0], (n, 1)), atol=1e-15)
    # the tool frame sits at the tip of the last link
    tool = model.frames[model.getFrameId("tool")]
    assert tool.parentJoint == n
    np.testing.assert_array_equal(tool.placement.translation, [arm.lengths[-1], 0.0, 0.0])
    # the planner reads it as a planar arm with these lengths, masses and limits
    robot = Robot.from_urdf(path)
    assert robot.planar and robot.nq == n
    np.testing.assert_allclose(robot.axes, np.tile([0, -1, 0], (n, 1)), atol=1e-15)
    np.testing.assert_array_equal(robot.link_lengths, arm.lengths)
    np.testing.assert_array_equal(robot.masses, arm.tip_masses)
    np.testing.assert_array_equal(robot.torque_limits, arm.efforts)


def _check_yourdfpy(arm: PlanarArm, path: Path) -> None:
    """The document, read back by yourdfpy, has the arm's elements."""
    urdf = yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False)
    assert urdf.robot.name == arm.name
    assert urdf.validate()
    n = arm.n
    assert urdf.actuated_joint_names == [f"joint{i + 1}" for i in range(n)]
    for i in range(n):
        joint = urdf.joint_map[f"joint{i + 1}"]
        assert joint.type == "revolute"
        assert joint.parent == ("base_link" if i == 0 else f"link{i}")
        assert joint.child == f"link{i + 1}"
        np.testing.assert_array_equal(joint.axis, [0.0, -1.0, 0.0])
        np.testing.assert_allclose(joint.origin[:3, 3], [arm.lengths[i - 1] if i else 0, 0, 0])
        np.testing.assert_allclose(joint.origin[:3, :3], np.eye(3), atol=1e-15)
        assert joint.limit.effort == arm.efforts[i]
        assert joint.limit.velocity == arm.velocity_limits[i]
        assert joint.limit.lower == arm.lower_limits[i]
        assert joint.limit.upper == arm.upper_limits[i]
        link = urdf.link_map[f"link{i + 1}"]
        assert link.inertial.mass == arm.tip_masses[i]
        np.testing.assert_array_equal(link.inertial.origin[:3, 3], [arm.lengths[i], 0, 0])
        np.testing.assert_array_equal(link.inertial.inertia, np.zeros((3, 3)))
        kinds = [
            next(k for k in ("box", "cylinder", "sphere") if getattr(v.geometry, k) is not None)
            for v in link.visuals
        ]
        assert kinds == ["cylinder", "cylinder", "sphere"]  # link, joint disc, mass
        assert link.visuals[0].geometry.cylinder.length == arm.lengths[i]
        if arm.collision_radius is None:
            assert link.collisions == []
        else:
            (col,) = link.collisions
            cyl = col.geometry.cylinder
            assert (cyl.radius, cyl.length) == (arm.collision_radius, arm.lengths[i])
            np.testing.assert_allclose(col.origin[:3, 3], [arm.lengths[i] / 2, 0, 0])
            # the cylinder's axis (its local Z) along the link's X
            np.testing.assert_allclose(col.origin[:3, 2], [1, 0, 0], atol=1e-15)
    tool = urdf.joint_map["tool_joint"]
    assert tool.type == "fixed" and tool.parent == f"link{n}" and tool.child == "tool"
    np.testing.assert_allclose(tool.origin[:3, 3], [arm.lengths[-1], 0, 0])
    assert {m.name for m in urdf.robot.materials} >= {"link_blue", "joint_dark", "mass_orange"}


def _check_collision_geometry(arm: PlanarArm, path: Path) -> None:
    """Pinocchio's collision cylinders run from each joint to the next, at any q."""
    model = pin.buildModelFromUrdf(str(path))
    gmodel = pin.buildGeomFromUrdf(model, str(path), pin.GeometryType.COLLISION)
    if arm.collision_radius is None:
        assert gmodel.ngeoms == 0
        return
    assert gmodel.ngeoms == arm.n
    data, gdata = model.createData(), pin.GeometryData(gmodel)
    q = np.random.default_rng(arm.n).uniform(-np.pi, np.pi, arm.n)
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    pin.updateGeometryPlacements(model, data, gmodel, gdata)
    points = [data.oMi[j].translation for j in range(1, arm.n + 1)]
    points.append(data.oMf[model.getFrameId("tool")].translation)
    for i, obj in enumerate(gmodel.geometryObjects):
        assert obj.parentJoint == i + 1
        assert obj.geometry.radius == arm.collision_radius
        assert 2 * obj.geometry.halfLength == pytest.approx(arm.lengths[i], abs=1e-15)
        M = gdata.oMg[i]
        axis = M.rotation[:, 2] * obj.geometry.halfLength
        np.testing.assert_allclose(M.translation - axis, points[i], atol=1e-12)
        np.testing.assert_allclose(M.translation + axis, points[i + 1], atol=1e-12)


# ---------------------------------------------------------------------------
# round trip
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_round_trip_random_arms(tmp_path, n):
    rng = np.random.default_rng(n)
    lower = tuple(rng.uniform(-6.0, -0.5, n))
    arm = PlanarArm(
        lengths=tuple(rng.uniform(0.1, 2.0, n)),
        tip_masses=tuple(rng.uniform(0.05, 5.0, n)),
        efforts=tuple(rng.uniform(1.0, 200.0, n)),
        lower=lower,
        upper=tuple(rng.uniform(0.5, 6.0, n)),
        velocities=tuple(rng.uniform(1.0, 50.0, n)),
        collision_radius=None if n == 3 else float(rng.uniform(0.01, 0.1)),
    )
    path = write_planar_arm(arm, tmp_path / f"arm{n}.urdf")
    assert path == tmp_path / f"arm{n}.urdf"
    assert path.read_text(encoding="utf-8") == planar_arm_urdf(arm)
    _check_pinocchio(arm, path)
    _check_yourdfpy(arm, path)
    _check_collision_geometry(arm, path)


def test_round_trip_defaults(tmp_path):
    arm = PlanarArm(lengths=[1.0, 0.8, 0.6, 0.4], tip_masses=[1, 0.8, 0.6, 0.4], efforts=[60] * 4)
    assert arm.name == "planar4r"
    assert arm.lengths == (1.0, 0.8, 0.6, 0.4) and isinstance(arm.tip_masses, tuple)
    assert arm.lower_limits == (-TWO_PI,) * 4 and arm.upper_limits == (TWO_PI,) * 4
    assert arm.velocity_limits == (100.0,) * 4 and arm.collision_radius is None
    path = write_planar_arm(arm, tmp_path / "deep" / "er" / "arm.urdf")  # parents created
    _check_pinocchio(arm, path)
    _check_yourdfpy(arm, path)
    _check_collision_geometry(arm, path)
    visuals = pin.buildGeomFromUrdf(pin.buildModelFromUrdf(str(path)), str(path), pin.VISUAL)
    assert visuals.ngeoms == 1 + 3 * 4  # base box, and per link: cylinder, disc, sphere


def test_named_arm_and_frozen():
    arm = PlanarArm(lengths=(1, 1), tip_masses=(1, 1), efforts=(1, 1), name="my_arm")
    assert arm.name == "my_arm" and '<robot name="my_arm">' in planar_arm_urdf(arm)
    with pytest.raises(dataclasses.FrozenInstanceError):
        arm.lengths = (2.0, 2.0)  # type: ignore[misc]
    assert arm == PlanarArm(
        lengths=(1.0, 1.0), tip_masses=(1.0, 1.0), efforts=(1.0, 1.0), name="my_arm"
    )
    assert hash(arm) == hash(dataclasses.replace(arm))


# ---------------------------------------------------------------------------
# the paper's arm == models/planar3r.urdf
# ---------------------------------------------------------------------------


def test_paper_arm_equals_planar3r(tmp_path):
    arm = paper_arm()
    assert arm.lengths == (1.2, 0.9, 0.7) and arm.tip_masses == (1.1, 0.8, 0.6)
    assert arm.efforts == (50.0, 30.0, 10.0) and arm.name == "planar3r"
    path = write_planar_arm(arm, tmp_path / "paper.urdf")
    ours, ref = pin.buildModelFromUrdf(str(path)), pin.buildModelFromUrdf(str(PLANAR3R))
    assert ours.name == ref.name == "planar3r"
    assert (ours.nq, ours.njoints) == (ref.nq, ref.njoints) == (3, 4)
    assert list(ours.names) == list(ref.names)
    for j in range(ref.njoints):
        assert ours.joints[j].shortname() == ref.joints[j].shortname()
        assert ours.jointPlacements[j] == ref.jointPlacements[j]
        assert ours.inertias[j].mass == ref.inertias[j].mass
        np.testing.assert_array_equal(ours.inertias[j].lever, ref.inertias[j].lever)
        np.testing.assert_array_equal(ours.inertias[j].inertia, ref.inertias[j].inertia)
    for name in ("effortLimit", "velocityLimit", "lowerPositionLimit", "upperPositionLimit"):
        np.testing.assert_array_equal(getattr(ours, name), getattr(ref, name), err_msg=name)
    np.testing.assert_array_equal(ours.gravity.linear, ref.gravity.linear)
    assert [f.name for f in ours.frames] == [f.name for f in ref.frames]
    for fo, fr in zip(ours.frames, ref.frames, strict=True):
        assert fo.parentJoint == fr.parentJoint and fo.placement == fr.placement, fo.name
    # same torques and same visuals (the replay draws the same arm)
    rng = np.random.default_rng(3)
    q, qd, qdd = (rng.uniform(-3, 3, 3) for _ in range(3))
    np.testing.assert_array_equal(
        pin.rnea(ours, ours.createData(), q, qd, qdd), pin.rnea(ref, ref.createData(), q, qd, qdd)
    )
    vo = pin.buildGeomFromUrdf(ours, str(path), pin.VISUAL)
    vr = pin.buildGeomFromUrdf(ref, str(PLANAR3R), pin.VISUAL)
    assert vo.ngeoms == vr.ngeoms
    for a, b in zip(vo.geometryObjects, vr.geometryObjects, strict=True):
        assert a.name == b.name and a.parentJoint == b.parentJoint
        assert type(a.geometry) is type(b.geometry)
        assert a.placement.isApprox(b.placement, 1e-15), a.name
        np.testing.assert_allclose(a.meshColor, b.meshColor)


def test_paper_arm_scaled(tmp_path):
    arm = paper_arm(scale=2.0)
    np.testing.assert_allclose(arm.lengths, [2.4, 1.8, 1.4], rtol=1e-15)
    assert arm.tip_masses == paper_arm().tip_masses and arm.efforts == paper_arm().efforts
    _check_pinocchio(arm, write_planar_arm(arm, tmp_path / "paper2.urdf"))
    with pytest.raises(ValueError, match="scale"):
        paper_arm(scale=0.0)
    with pytest.raises(ValueError, match="scale"):
        paper_arm(scale=float("nan"))


# ---------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------

GOOD = {"lengths": (1.0, 0.5, 0.25), "tip_masses": (1.0, 1.0, 1.0), "efforts": (5.0, 5.0, 5.0)}


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"lengths": (1.0,), "tip_masses": (1.0,), "efforts": (1.0,)}, r"lengths.*at least 2.*1"),
        ({"lengths": ()}, r"lengths.*at least 2.*0"),
        ({"tip_masses": (1.0, 1.0)}, r"tip_masses has 2 value.*expected 3"),
        ({"efforts": (1.0, 1.0, 1.0, 1.0)}, r"efforts has 4 value.*expected 3"),
        ({"lengths": (1.0, -0.5, 0.25)}, r"lengths\[1\].*> 0.*-0\.5"),
        ({"lengths": (1.0, 0.5, 0.0)}, r"lengths\[2\].*> 0.*0\.0"),
        ({"lengths": (math.inf, 0.5, 0.25)}, r"lengths\[0\].*finite.*inf"),
        ({"tip_masses": (1.0, math.nan, 1.0)}, r"tip_masses\[1\].*nan"),
        ({"tip_masses": (1.0, 1.0, -2.0)}, r"tip_masses\[2\].*-2\.0"),
        ({"efforts": (0.0, 5.0, 5.0)}, r"efforts\[0\].*0\.0"),
        ({"lengths": (1.0, "a", 0.25)}, r"lengths\[1\].*number.*'a'"),
        ({"lengths": 1.0}, r"lengths.*sequence"),
        ({"lower": 1.0, "upper": 1.0}, r"lower\[0\] must be < upper\[0\].*1\.0 >= upper 1\.0"),
        ({"lower": (-1.0, -1.0, 2.0), "upper": 1.5}, r"lower\[2\] must be < upper\[2\].*2\.0"),
        ({"lower": (-1.0, -1.0)}, r"lower has 2 value.*expected 3"),
        ({"upper": (1.0, math.inf, 1.0)}, r"upper\[1\].*finite.*inf"),
        ({"lower": math.nan}, r"lower\[0\].*finite.*nan"),
        ({"velocities": 0.0}, r"velocities\[0\].*> 0.*0\.0"),
        ({"velocities": (1.0, 1.0, -1.0)}, r"velocities\[2\].*-1\.0"),
        ({"collision_radius": 0.0}, r"collision_radius.*> 0.*0\.0"),
        ({"collision_radius": -0.1}, r"collision_radius.*-0\.1"),
        ({"collision_radius": math.nan}, r"collision_radius.*nan"),
        ({"name": 3}, r"name must be a string"),
        ({"efforts": (True, 1.0, 1.0)}, r"efforts\[0\].*number.*True"),
    ],
)
def test_validation(changes, message):
    with pytest.raises(ValueError, match=message):
        PlanarArm(**(GOOD | changes))


# ---------------------------------------------------------------------------
# atomic write
# ---------------------------------------------------------------------------


def test_write_is_atomic(tmp_path, monkeypatch):
    target = tmp_path / "arm.urdf"
    write_planar_arm(paper_arm(), target)
    first = target.read_text(encoding="utf-8")
    assert sorted(os.listdir(tmp_path)) == ["arm.urdf"]  # no temporary file left
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's owner-only 0600
    # overwriting replaces the file whole
    four = PlanarArm(lengths=(1, 1, 1, 1), tip_masses=(1, 1, 1, 1), efforts=(1, 1, 1, 1))
    write_planar_arm(four, target)
    assert pin.buildModelFromUrdf(str(target)).nq == 4
    assert sorted(os.listdir(tmp_path)) == ["arm.urdf"]

    # a failure at the rename leaves the old file untouched and no temporary file
    def broken_replace(src, dst):
        assert Path(src).parent == Path(dst).parent  # the temporary file is in the same folder
        assert Path(src).read_text(encoding="utf-8") == planar_arm_urdf(paper_arm())
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk full"):
        write_planar_arm(paper_arm(), target)
    assert sorted(os.listdir(tmp_path)) == ["arm.urdf"]
    assert target.read_text(encoding="utf-8") != first
    assert pin.buildModelFromUrdf(str(target)).nq == 4


# ---------------------------------------------------------------------------
# scripts/make_planar_arm.py
# ---------------------------------------------------------------------------


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=CAP
    )


def test_script_writes_a_4r_arm(tmp_path):
    out = tmp_path / "sub" / "arm4.urdf"
    proc = _run(
        str(out),
        *("--lengths", "1.0", "0.8", "0.6", "0.4"),
        *("--masses", "1", "0.8", "0.6", "0.4"),
        *("--efforts", "60", "40", "20", "10"),
        *("--lower", "-3"),
        *("--upper", "3", "2.5", "2", "1.5"),
        *("--velocities", "10"),
        *("--collision-radius", "0.03"),
        *("--name", "four"),
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == str(out) and proc.stderr == ""
    arm = PlanarArm(
        lengths=(1.0, 0.8, 0.6, 0.4),
        tip_masses=(1.0, 0.8, 0.6, 0.4),
        efforts=(60.0, 40.0, 20.0, 10.0),
        lower=-3.0,
        upper=(3.0, 2.5, 2.0, 1.5),
        velocities=10.0,
        collision_radius=0.03,
        name="four",
    )
    assert out.read_text(encoding="utf-8") == planar_arm_urdf(arm)
    _check_pinocchio(arm, out)
    _check_yourdfpy(arm, out)
    _check_collision_geometry(arm, out)


def test_script_bad_input_exits_2_with_one_line():
    proc = _run("/nonexistent-dir-x/arm.urdf", "--lengths", "1", "-1", "--masses", "1", "1")
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert "efforts" in proc.stderr  # the missing option is named


@pytest.mark.parametrize(
    ("args", "word"),
    [
        (["--lengths", "1", "-1", "--masses", "1", "1", "--efforts", "1", "1"], "lengths[1]"),
        (["--lengths", "1", "1", "--masses", "1", "--efforts", "1", "1"], "tip_masses"),
        (["--lengths", "1", "x", "--masses", "1", "1", "--efforts", "1", "1"], "'x'"),
        (["--lengths", "1", "1", "--masses", "1", "1", "--efforts", "1", "nan"], "efforts[1]"),
        (
            ["--lengths", "1", "1", "--masses", "1", "1", "--efforts", "1", "1", "--lower", "7"],
            "lower[0]",
        ),
        (
            ["--lengths", "1", "1", "--masses", "1", "1", "--efforts", "1", "1", "--scale", "2"],
            "--paper",
        ),
        (["--paper", "--lengths", "1", "1"], "--lengths"),
        (["--paper", "--scale", "-1"], "scale"),
        (["--paper", "--no-collision", "--collision-radius", "0.1"], "--no-collision"),
        (["--paper", "--collision-radius", "0"], "collision_radius"),
        (["--paper", "--bogus"], "--bogus"),
        ([], "--lengths"),
    ],
)
def test_script_bad_input_in_process(tmp_path, capsys, args, word):
    out = tmp_path / "arm.urdf"
    assert load_script("make_planar_arm").main([str(out), *args]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.count("\n") == 1 and word in captured.err, captured.err
    assert not out.exists() and os.listdir(tmp_path) == []


def test_script_paper_scaled_and_no_collision(tmp_path, capsys):
    script = load_script("make_planar_arm")
    out = tmp_path / "paper.urdf"
    assert script.main([str(out), "--paper", "--scale", "0.5", "--no-collision"]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    arm = dataclasses.replace(paper_arm(0.5), collision_radius=None)
    assert out.read_text(encoding="utf-8") == planar_arm_urdf(arm)
    _check_pinocchio(arm, out)
    _check_collision_geometry(arm, out)
    assert script.main([str(tmp_path), "--paper"]) == 2  # a folder is not a file
    assert "folder" in capsys.readouterr().err
