"""The arms of the installed example-robot-data package, by name.

``robot.urdf = "example-robot-data:ur5"`` names one of :data:`EXAMPLE_ROBOTS`.
example-robot-data 6 ships no Python module, only its data (a cmeel
package), so the files are found through the installed distribution's file
list (``importlib.metadata``).  Its URDFs name meshes as
``package://example-robot-data/robots/...``: the package folder is the
``share`` folder above ``example-robot-data``.

Each entry also says which frame is the end effector, which SRDF lists the
link pairs never to check for self-collision, and which joints are locked by
default (grippers: the planner moves the arm, not the fingers).
"""

from __future__ import annotations

import importlib.metadata
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from planner.exceptions import ScenarioError

__all__ = ["EXAMPLE_ROBOTS", "ExampleRobot", "example_robot", "example_robot_names"]

#: Distribution name of example-robot-data on PyPI.
DISTRIBUTION = "example-robot-data"
#: Where its robots lie inside the distribution.
_ROBOTS = "cmeel.prefix/share/example-robot-data/robots"


@dataclass(frozen=True)
class _Entry:
    urdf: str
    srdf: str | None
    end_effector: str
    locked_joints: tuple[tuple[str, float], ...] = ()
    description: str = ""


#: The arms by name: URDF and SRDF (relative to the robots folder), end-effector
#: frame, joints locked by default [rad or m].
EXAMPLE_ROBOTS: dict[str, _Entry] = {
    "ur5": _Entry(
        "ur_description/urdf/ur5_robot.urdf",
        "ur_description/srdf/ur5.srdf",
        "tool0",
        description="Universal Robots UR5, 6 revolute joints",
    ),
    "ur5_limited": _Entry(
        "ur_description/urdf/ur5_joint_limited_robot.urdf",
        "ur_description/srdf/ur5_joint_limited_robot.srdf",
        "tool0",
        description="UR5 with joint limits of +-pi",
    ),
    "panda": _Entry(
        "panda_description/urdf/panda.urdf",
        "panda_description/srdf/panda.srdf",
        "panda_hand_tcp",
        (("panda_finger_joint1", 0.02), ("panda_finger_joint2", 0.02)),
        description="Franka Emika Panda, 7 revolute joints (fingers locked)",
    ),
    "so100": _Entry(
        "so_arm_description/urdf/so100.urdf",
        None,
        "gripper",
        (("gripper", 0.0),),
        description="SO-100 (SO-ARM100), 5 revolute joints (gripper locked)",
    ),
}


@dataclass(frozen=True)
class ExampleRobot:
    """One arm of example-robot-data, resolved to files.

    Attributes:
        name: Its name here (``ur5``).
        urdf: The URDF file.
        srdf: The SRDF file, or None (then no pair is disabled by an SRDF).
        package_dirs: Folders that resolve its ``package://`` URIs.
        end_effector: Default end-effector frame.
        locked_joints: Joints locked by default, with their values.
    """

    name: str
    urdf: Path
    srdf: Path | None
    package_dirs: tuple[Path, ...]
    end_effector: str
    locked_joints: tuple[tuple[str, float], ...]


def example_robot_names() -> tuple[str, ...]:
    """The names ``example-robot-data:NAME`` accepts."""
    return tuple(EXAMPLE_ROBOTS)


@cache
def _robots_folder() -> Path:
    try:
        dist = importlib.metadata.distribution(DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError as exc:
        raise ScenarioError(
            "robot.urdf",
            f"the {DISTRIBUTION} package is not installed (pip install {DISTRIBUTION})",
        ) from exc
    return Path(str(dist.locate_file(_ROBOTS)))


def example_robot(name: str) -> ExampleRobot:
    """The files of ``example-robot-data:NAME``.

    Raises:
        ScenarioError: Unknown name (the message lists the valid ones), or
            the package or the URDF is missing.
    """
    entry = EXAMPLE_ROBOTS.get(name)
    if entry is None:
        raise ScenarioError(
            "robot.urdf",
            f"unknown example-robot-data arm '{name}' (known: "
            + ", ".join(f"example-robot-data:{n}" for n in EXAMPLE_ROBOTS)
            + ")",
            f"example-robot-data:{name}",
            valid=EXAMPLE_ROBOTS,
        )
    root = _robots_folder()
    urdf = root / entry.urdf
    if not urdf.is_file():
        raise ScenarioError(
            "robot.urdf", f"the installed {DISTRIBUTION} has no {entry.urdf}", str(urdf)
        )
    srdf = root / entry.srdf if entry.srdf is not None else None
    return ExampleRobot(
        name=name,
        urdf=urdf,
        srdf=srdf,
        package_dirs=(root.parent.parent,),
        end_effector=entry.end_effector,
        locked_joints=entry.locked_joints,
    )
