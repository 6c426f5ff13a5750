"""Robot.from_urdf: which URDFs load, and the error (naming the joint) for those that don't."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import planner
from planner.exceptions import ModelError
from planner.model.robot import (
    Robot,
    _check_chain,
    _check_joint_types,
    _joint_kind,
    _UrdfTree,
)

LIMIT = 'lower="-3" upper="3" effort="{effort}" velocity="{velocity}"'


def link_xml(name: str, mass: float = 1.0) -> str:
    return (
        f'<link name="{name}"><inertial><origin xyz="0.5 0 0"/><mass value="{mass}"/>'
        '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>'
    )


def joint_xml(
    name: str,
    parent: str,
    child: str,
    type: str = "revolute",
    xyz: str = "0 0 0",
    rpy: str = "0 0 0",
    axis: str = "0 -1 0",
    limit: str | None = LIMIT.format(effort=10, velocity=2),
) -> str:
    lim = "" if limit is None else f"<limit {limit}/>"
    ax = "" if type == "fixed" else f'<axis xyz="{axis}"/>'
    return (
        f'<joint name="{name}" type="{type}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{xyz}" rpy="{rpy}"/>{ax}{lim}</joint>'
    )


def arm_urdf(
    n: int = 2,
    length: float = 1.0,
    joints: dict[int, dict] | None = None,
    masses: dict[int, float] | None = None,
    tool_xyz: str | None = None,
    extra: str = "",
) -> str:
    """A planar n-link arm: joint i+1 (``j{i+1}``) moves link ``l{i+1}``; ``tool`` at the tip.

    ``joints[i]`` overrides keyword arguments of :func:`joint_xml` for joint i (0-based).
    """
    joints = joints or {}
    masses = masses or {}
    parts = ['<robot name="arm">', '<link name="base"/>']
    for i in range(n):
        kw = {
            "name": f"j{i + 1}",
            "parent": "base" if i == 0 else f"l{i}",
            "child": f"l{i + 1}",
            "xyz": "0 0 0" if i == 0 else f"{length} 0 0",
        }
        kw.update(joints.get(i, {}))
        parts.append(joint_xml(**kw))
        parts.append(link_xml(f"l{i + 1}", masses.get(i, 1.0)))
    tool = tool_xyz or f"{length} 0 0"
    parts.append(joint_xml("tool_joint", f"l{n}", "tool", type="fixed", xyz=tool, limit=None))
    parts.append('<link name="tool"/>')
    parts.append(extra)
    parts.append("</robot>")
    return "\n".join(parts)


def write(tmp_path: Path, text: str, name: str = "arm.urdf") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def load(tmp_path: Path, text: str) -> Robot:
    return Robot.from_urdf(write(tmp_path, text), "tool")


# --- a good arm ---------------------------------------------------------------------------


def test_valid_arm_loads_with_its_velocity_limits(tmp_path):
    text = arm_urdf(
        3,
        joints={
            0: {"limit": LIMIT.format(effort=50, velocity=1.5)},
            1: {"limit": LIMIT.format(effort=30, velocity=2.5)},
            2: {"limit": LIMIT.format(effort=10, velocity=0.75)},
        },
    )
    robot = load(tmp_path, text)
    assert robot.joint_names == ("j1", "j2", "j3")
    np.testing.assert_array_equal(robot.velocity_limits, [1.5, 2.5, 0.75])
    np.testing.assert_array_equal(robot.torque_limits, [50.0, 30.0, 10.0])
    assert robot.velocity_limits.shape == (3,)
    assert robot.planar
    robot.require_planar()
    robot.require_velocity_limits()


def test_paper_arm_velocity_limits(robot):
    np.testing.assert_array_equal(robot.velocity_limits, [100.0, 100.0, 100.0])
    robot.require_planar()
    robot.require_velocity_limits()


def test_a_fixed_side_branch_is_not_a_tree(tmp_path):
    """A sensor link fixed to a link does not branch the chain of moving joints."""
    extra = joint_xml("cam_joint", "l1", "camera", type="fixed", xyz="0.5 0 0.1", limit=None)
    robot = load(tmp_path, arm_urdf(2, extra=extra + '<link name="camera"/>'))
    assert robot.nq == 2


# --- joint types ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("index", "override", "expected"),
    [
        (
            1,
            {"name": "slider", "type": "prismatic"},
            "joint 'slider' is prismatic; only revolute joints are supported",
        ),
        (
            1,
            {"type": "continuous", "limit": 'effort="10" velocity="2"'},
            "joint 'j2' is continuous",
        ),
        (0, {"name": "float", "type": "floating", "limit": None}, "joint 'float' is floating"),
        (0, {"type": "planar", "limit": None}, "joint 'j1' is planar"),
        (1, {"name": "ball", "type": "spherical", "limit": None}, "joint 'ball' is spherical"),
        (1, {"type": "hinge"}, "joint 'j2' has the unknown type 'hinge'"),
    ],
)
def test_non_revolute_joint_is_named(tmp_path, index, override, expected):
    path = write(tmp_path, arm_urdf(2, joints={index: override}))
    with pytest.raises(ModelError) as err:
        Robot.from_urdf(path, "tool")
    assert expected in str(err.value)
    assert err.value.path == str(path)


def test_continuous_joint_message_says_how_to_fix(tmp_path):
    text = arm_urdf(2, joints={1: {"type": "continuous", "limit": None}})
    with pytest.raises(ModelError, match=r'make it type="revolute" with <limit lower='):
        load(tmp_path, text)


@pytest.mark.parametrize(
    ("index", "override", "name", "kind"),
    [
        (1, {"name": "slider", "type": "prismatic"}, "slider", "prismatic"),
        (1, {"type": "continuous", "limit": 'effort="10" velocity="2"'}, "j2", "continuous"),
        (0, {"name": "float", "type": "floating", "limit": None}, "float", "floating"),
        (0, {"type": "planar", "limit": None}, "j1", "planar"),
    ],
)
def test_pinocchio_level_check_names_the_joint_too(tmp_path, index, override, name, kind):
    """Pinocchio 4.1 builds these joint types (a floating joint as a free-flyer, even
    without root_joint); the check on its joint models refuses each, by name."""
    path = write(tmp_path, arm_urdf(2, joints={index: override}))
    model = pin.buildModelFromUrdf(str(path))
    with pytest.raises(ModelError, match=f"joint '{name}' is {kind}"):
        _check_joint_types(str(path), model)


def test_pinocchio_refuses_a_spherical_joint(tmp_path):
    path = write(tmp_path, arm_urdf(2, joints={1: {"type": "spherical", "limit": None}}))
    with pytest.raises(ValueError):
        pin.buildModelFromUrdf(str(path))


def test_joint_kinds_of_pinocchio_joint_models():
    y = np.array([0.0, -1.0, 0.0])
    cases = {
        pin.JointModelRX(): "revolute",
        pin.JointModelRY(): "revolute",
        pin.JointModelRZ(): "revolute",
        pin.JointModelRevoluteUnaligned(y): "revolute",
        pin.JointModelRUBX(): "continuous",
        pin.JointModelRUBY(): "continuous",
        pin.JointModelRevoluteUnboundedUnaligned(): "continuous",
        pin.JointModelPX(): "prismatic",
        pin.JointModelPrismaticUnaligned(y): "prismatic",
        pin.JointModelFreeFlyer(): "floating",
        pin.JointModelPlanar(): "planar",
        pin.JointModelSpherical(): "spherical",
        pin.JointModelSphericalZYX(): "spherical",
    }
    for jm, kind in cases.items():
        assert _joint_kind(jm.shortname()) == kind, jm.shortname()
    assert _joint_kind(pin.JointModelHX(0.1).shortname()) != "revolute"


def test_one_dof_non_revolute_joint_models_are_refused():
    """The old check (shortname starts with 'JointModelR', nq == nv) let an unbounded
    revolute through when its nq/nv check came later; a helical joint has nq = nv = 1."""
    for jm, name in ((pin.JointModelRUBZ(), "wheel"), (pin.JointModelHX(0.1), "screw")):
        model = pin.Model()
        model.addJoint(0, pin.JointModelRY(), pin.SE3.Identity(), "ok")
        model.addJoint(1, jm, pin.SE3.Identity(), name)
        with pytest.raises(ModelError, match=f"joint '{name}' is"):
            _check_joint_types("x.urdf", model)


# --- limits -------------------------------------------------------------------------------


def test_revolute_without_limit(tmp_path):
    with pytest.raises(ModelError, match=r"joint 'j2' is revolute but has no <limit>"):
        load(tmp_path, arm_urdf(2, joints={1: {"limit": None}}))


@pytest.mark.parametrize("attr", ["velocity", "effort"])
def test_limit_without_velocity_or_effort(tmp_path, attr):
    limit = (
        'lower="-3" upper="3" effort="10"'
        if attr == "velocity"
        else 'lower="-3" upper="3" velocity="2"'
    )
    with pytest.raises(ModelError, match=f"joint 'j2': its <limit> has no {attr} attribute"):
        load(tmp_path, arm_urdf(2, joints={1: {"limit": limit}}))


def test_negative_velocity_limit_is_named(tmp_path):
    with pytest.raises(ModelError, match=r"joint 'j1': <limit velocity=\"-1\"> must be"):
        load(tmp_path, arm_urdf(2, joints={0: {"limit": LIMIT.format(effort=10, velocity=-1)}}))


def test_zero_velocity_limit_loads_but_fails_the_check(tmp_path):
    robot = load(tmp_path, arm_urdf(2, joints={1: {"limit": LIMIT.format(effort=10, velocity=0)}}))
    np.testing.assert_array_equal(robot.velocity_limits, [2.0, 0.0])
    with pytest.raises(ModelError, match=r"joint 'j2' needs a positive finite velocity limit"):
        robot.require_velocity_limits()


def test_existing_checks_still_name_the_joint(tmp_path):
    with pytest.raises(ModelError, match=r"link after joint 'j2' has no mass"):
        load(tmp_path, arm_urdf(2, masses={1: 0.0}))
    with pytest.raises(ModelError, match=r"joint 'j1' needs a positive effort"):
        load(tmp_path, arm_urdf(2, joints={0: {"limit": LIMIT.format(effort=0, velocity=2)}}))
    with pytest.raises(ModelError, match=r"link after joint 'j1' has zero length"):
        load(tmp_path, arm_urdf(2, joints={1: {"xyz": "0 0 0"}}))


def test_malformed_file_cannot_be_parsed(tmp_path):
    with pytest.raises(ModelError, match="cannot be parsed"):
        load(tmp_path, "<robot name='x'><link name='a'>")


# --- trees ----------------------------------------------------------------------------------


def test_tree_names_the_branching_link_and_joints(tmp_path):
    extra = joint_xml("j3", "l1", "l3", xyz="1 0 0") + link_xml("l3")
    with pytest.raises(ModelError, match=r"link 'l1' branches: joints 'j2' and 'j3'"):
        load(tmp_path, arm_urdf(2, extra=extra))


def test_tree_through_a_fixed_joint(tmp_path):
    """A second chain hangs from l1 through a fixed mount: the branch is at l1."""
    extra = (
        joint_xml("mount_joint", "l1", "mount", type="fixed", xyz="0.5 0 0", limit=None)
        + '<link name="mount"/>'
        + joint_xml("arm2_j1", "mount", "m1")
        + link_xml("m1")
    )
    with pytest.raises(ModelError, match=r"link 'l1' branches: joints '\w+' and '\w+'") as err:
        load(tmp_path, arm_urdf(2, extra=extra))
    assert "j2" in str(err.value) and "arm2_j1" in str(err.value)


def test_tree_at_the_base(tmp_path):
    extra = joint_xml("other", "base", "o1") + link_xml("o1")
    with pytest.raises(ModelError, match=r"link 'base' branches: joints 'j1' and 'other'"):
        load(tmp_path, arm_urdf(2, extra=extra))


def test_branch_the_xml_names_no_link_for_names_the_parent_joint(tmp_path):
    extra = joint_xml("j3", "l1", "l3", xyz="1 0 0") + link_xml("l3")
    path = write(tmp_path, arm_urdf(2, extra=extra))
    model = pin.buildModelFromUrdf(str(path))
    with pytest.raises(ModelError, match=r"the link of joint 'j1' branches: joints 'j2' and 'j3'"):
        _check_chain(str(path), model, _UrdfTree(()))  # a tree that names no link


# --- planar or not ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("override", "expected"),
    [
        ({"axis": "0 0 1"}, "joint 'j2' turns about (0, 0, 1) in the world"),
        ({"axis": "0 1 0"}, "joint 'j2' turns about (0, 1, 0) in the world"),
        # the local axis is -Y, but the joint frame is turned: in the world it is -Z
        ({"rpy": "1.5707963267948966 0 0"}, "joint 'j2' turns about (0, 0, -1) in the world"),
    ],
)
def test_require_planar_names_a_joint_with_the_wrong_axis(tmp_path, override, expected):
    robot = load(tmp_path, arm_urdf(3, joints={1: override}))
    assert not robot.planar
    with pytest.raises(ModelError) as err:
        robot.require_planar()
    assert expected in str(err.value)
    assert 'model -Y (axis xyz="0 -1 0")' in str(err.value)


def test_require_planar_names_a_link_leaving_the_plane(tmp_path):
    robot = load(tmp_path, arm_urdf(3, joints={1: {"xyz": "1 0.2 0"}}))
    assert not robot.planar
    with pytest.raises(ModelError, match=r"the link after joint 'j1' leaves the paper's plane"):
        robot.require_planar()


def test_require_planar_names_the_last_link_leaving_the_plane(tmp_path):
    robot = load(tmp_path, arm_urdf(2, tool_xyz="1 0.1 0"))
    assert not robot.planar
    with pytest.raises(ModelError, match=r"the link after joint 'j2' leaves .*Y = 0\.1 m"):
        robot.require_planar()


def test_require_planar_sees_a_turned_base(tmp_path):
    """A fixed joint before j1 turns the whole arm: every axis is (0, 0, -1) in the world."""
    text = arm_urdf(2, joints={0: {"parent": "mount"}}).replace(
        '<link name="base"/>',
        '<link name="base"/>'
        + joint_xml(
            "mount_joint", "base", "mount", type="fixed", rpy="1.5707963267948966 0 0", limit=None
        )
        + '<link name="mount"/>',
    )
    robot = load(tmp_path, text)
    with pytest.raises(ModelError, match=r"joint 'j1' turns about \(0, 0, -1\)"):
        robot.require_planar()


def test_require_planar_needs_two_joints(tmp_path):
    robot = load(tmp_path, arm_urdf(1))
    assert robot.planar  # geometrically planar, but one joint cannot plan
    with pytest.raises(ModelError, match="a planar arm needs at least 2 revolute joints, got 1"):
        robot.require_planar()


def test_planar_errors_are_model_errors():
    assert issubclass(ModelError, planner.PlannerError)
