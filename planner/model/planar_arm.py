"""Planar n-link arm URDFs, written with yourdfpy.

An arm is described by a :class:`PlanarArm` (link lengths, tip masses, effort
limits, joint limits) and turned into a URDF by :func:`planar_arm_urdf` or
:func:`write_planar_arm`.  The URDF follows the package's frame convention
(:mod:`planner.model.robot`, models/planar3r.urdf):

* the paper's plane (x, y) is the model's (X, Z); every joint turns about
  model -Y (``<axis xyz="0 -1 0"/>``), so positive angles are counter-clockwise
  in the paper's plane; gravity is Pinocchio's default (0, 0, -9.81) m/s^2;
* link i runs from joint i along its own +X axis; joint i+1 sits at
  ``xyz="l_i 0 0"`` in link i; the fixed joint ``tool_joint`` puts the frame
  ``tool`` at the tip of the last link;
* each link carries a point mass at its distal end (zero rotational inertia);
* with a collision radius, each link has one ``<collision>`` cylinder of that
  radius along its axis, from its joint to the next (URDF has no capsule);
* visuals as in models/planar3r.urdf: a cylinder along each link, a disc at
  each joint, a sphere at each mass.

``paper_arm()`` gives the seed paper's 3R arm; written out, it loads in
Pinocchio with the same joint placements, inertias and limits as
models/planar3r.urdf.

Units: m, kg, rad, rad/s, N·m.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yourdfpy
from lxml import etree

from planner.files import write_text_atomic

__all__ = ["PlanarArm", "paper_arm", "planar_arm_urdf", "write_planar_arm"]

#: The paper's arm (section 5): link lengths [m], tip masses [kg], torque limits [N·m].
PAPER_LENGTHS = (1.2, 0.9, 0.7)
PAPER_MASSES = (1.1, 0.8, 0.6)
PAPER_EFFORTS = (50.0, 30.0, 10.0)

#: Model-frame axis of every joint: the paper's out-of-plane axis, model -Y.
JOINT_AXIS = (0.0, -1.0, 0.0)

_TWO_PI = 2.0 * math.pi
_HALF_PI = 0.5 * math.pi
#: Mean link length of the paper's arm [m]: visuals of shorter arms shrink with it.
_PAPER_MEAN_LENGTH = sum(PAPER_LENGTHS) / len(PAPER_LENGTHS)

_MATERIALS = {
    "base_grey": (0.35, 0.35, 0.38, 1.0),
    "link_blue": (0.20, 0.45, 0.80, 1.0),
    "joint_dark": (0.15, 0.15, 0.15, 1.0),
    "mass_orange": (0.95, 0.55, 0.10, 1.0),
}


def _as_float(field: str, value: object, index: int | None = None) -> float:
    where = field if index is None else f"{field}[{index}]"
    if isinstance(value, bool):
        raise ValueError(f"PlanarArm.{where} must be a number, got {value!r}")
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"PlanarArm.{where} must be a number, got {value!r}") from None


def _as_tuple(field: str, value: object, n: int | None) -> tuple[float, ...]:
    if isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray):
        raise ValueError(f"PlanarArm.{field} must be a sequence of numbers, got {value!r}")
    out = tuple(_as_float(field, v, i) for i, v in enumerate(value))
    if n is not None and len(out) != n:
        raise ValueError(f"PlanarArm.{field} has {len(out)} value(s), expected {n} (one per link)")
    return out


def _per_joint(field: str, value: object, n: int) -> tuple[float, ...] | float:
    if isinstance(value, Sequence | np.ndarray) and not isinstance(value, str | bytes):
        return _as_tuple(field, value, n)
    return _as_float(field, value)


def _expand(value: tuple[float, ...] | float, n: int) -> tuple[float, ...]:
    return value if isinstance(value, tuple) else (float(value),) * n


@dataclass(frozen=True)
class PlanarArm:
    """A planar serial arm of n revolute joints with a point mass at each link's tip.

    Sequences are stored as tuples of floats (lists and arrays are accepted);
    a scalar ``lower``, ``upper`` or ``velocities`` applies to every joint.

    Attributes:
        lengths: Length of each link, joint i to joint i+1 (the last one to the
            tool) [m]; n = len(lengths) >= 2.
        tip_masses: Point mass at the distal end of each link [kg]; no
            rotational inertia.
        efforts: Effort (torque) limit of each joint [N·m].
        lower: Lower position limit of each joint, or one for all [rad].
        upper: Upper position limit of each joint, or one for all [rad].
        velocities: Velocity limit of each joint, or one for all [rad/s]
            (required by URDF; the planner does not use it).
        collision_radius: Radius of each link's ``<collision>`` cylinder,
            along the link from its joint to the next [m]; ``None`` (the
            default) writes no collision geometry, so the links are the
            scenario's capsules of ``robot.link_radius`` (what the compiled
            planar fast path computes).  URDF has no capsule: a radius writes
            flat-ended cylinders, which Coal checks exactly on the general
            path.
        name: Robot name; empty (the default) gives ``"planar{n}r"``.

    Raises:
        ValueError: Fewer than two links, a tuple of the wrong length, a
            length, mass or effort that is not finite and positive, a limit
            that is not finite, ``lower >= upper`` for some joint, a velocity
            limit or collision radius that is not finite and positive; the
            message names the field, the index and the value.
    """

    lengths: tuple[float, ...]
    tip_masses: tuple[float, ...]
    efforts: tuple[float, ...]
    lower: tuple[float, ...] | float = -_TWO_PI
    upper: tuple[float, ...] | float = _TWO_PI
    velocities: tuple[float, ...] | float = 100.0
    collision_radius: float | None = None
    name: str = ""

    def __post_init__(self) -> None:
        lengths = _as_tuple("lengths", self.lengths, None)
        n = len(lengths)
        if n < 2:
            raise ValueError(f"PlanarArm.lengths needs at least 2 links, got {n}")
        tip_masses = _as_tuple("tip_masses", self.tip_masses, n)
        efforts = _as_tuple("efforts", self.efforts, n)
        lower = _per_joint("lower", self.lower, n)
        upper = _per_joint("upper", self.upper, n)
        velocities = _per_joint("velocities", self.velocities, n)
        for field, seq in (("lengths", lengths), ("tip_masses", tip_masses), ("efforts", efforts)):
            for i, v in enumerate(seq):
                if not (math.isfinite(v) and v > 0):
                    raise ValueError(f"PlanarArm.{field}[{i}] must be finite and > 0, got {v}")
        for field, seq in (("lower", _expand(lower, n)), ("upper", _expand(upper, n))):
            for i, v in enumerate(seq):
                if not math.isfinite(v):
                    raise ValueError(f"PlanarArm.{field}[{i}] must be finite, got {v}")
        for i, (lo, hi) in enumerate(zip(_expand(lower, n), _expand(upper, n), strict=True)):
            if not lo < hi:
                raise ValueError(
                    f"PlanarArm.lower[{i}] must be < upper[{i}], got lower {lo} >= upper {hi}"
                )
        for i, v in enumerate(_expand(velocities, n)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"PlanarArm.velocities[{i}] must be finite and > 0, got {v}")
        radius = self.collision_radius
        if radius is not None:
            radius = _as_float("collision_radius", radius)
            if not (math.isfinite(radius) and radius > 0):
                raise ValueError(
                    f"PlanarArm.collision_radius must be finite and > 0 (or None), got {radius}"
                )
        if not isinstance(self.name, str):
            raise ValueError(f"PlanarArm.name must be a string, got {self.name!r}")
        values = {
            "lengths": lengths,
            "tip_masses": tip_masses,
            "efforts": efforts,
            "lower": lower,
            "upper": upper,
            "velocities": velocities,
            "collision_radius": radius,
            "name": self.name.strip() or f"planar{n}r",
        }
        for field, value in values.items():
            object.__setattr__(self, field, value)

    @property
    def n(self) -> int:
        """Number of links (and joints)."""
        return len(self.lengths)

    @property
    def lower_limits(self) -> tuple[float, ...]:
        """Lower position limit of each joint [rad]."""
        return _expand(self.lower, self.n)

    @property
    def upper_limits(self) -> tuple[float, ...]:
        """Upper position limit of each joint [rad]."""
        return _expand(self.upper, self.n)

    @property
    def velocity_limits(self) -> tuple[float, ...]:
        """Velocity limit of each joint [rad/s]."""
        return _expand(self.velocities, self.n)


def paper_arm(scale: float = 1.0) -> PlanarArm:
    """The seed paper's 3-link arm (models/planar3r.urdf), its lengths scaled.

    Args:
        scale: Factor on every link length (masses and efforts unchanged) [-];
            finite and > 0.

    Returns:
        Lengths 1.2/0.9/0.7 m times ``scale``, tip masses 1.1/0.8/0.6 kg,
        efforts 50/30/10 N·m, limits ±2π rad, velocity limits 100 rad/s,
        collision radius 0.05 m, name ``"planar3r"``.

    Raises:
        ValueError: ``scale`` is not finite and positive.
    """
    s = _as_float("scale", scale)
    if not (math.isfinite(s) and s > 0):
        raise ValueError(f"paper_arm scale must be finite and > 0, got {s}")
    lengths = tuple(length * s for length in PAPER_LENGTHS) if s != 1.0 else PAPER_LENGTHS
    return PlanarArm(lengths=lengths, tip_masses=PAPER_MASSES, efforts=PAPER_EFFORTS)


def _origin(
    xyz: Sequence[float] = (0.0, 0.0, 0.0), rpy: Sequence[float] = (0.0, 0.0, 0.0)
) -> np.ndarray:
    """Homogeneous 4x4 transform (yourdfpy's origin) from xyz [m] and rpy [rad]."""
    roll, pitch, yaw = rpy
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    T[:3, 3] = xyz
    return T


def _visual(geometry: yourdfpy.Geometry, material: str, origin: np.ndarray) -> yourdfpy.Visual:
    return yourdfpy.Visual(
        origin=origin, geometry=geometry, material=yourdfpy.Material(name=material)
    )


def _link(arm: PlanarArm, i: int) -> yourdfpy.Link:
    """Link i (0-based): tip mass, visuals, collision cylinder."""
    length, mass = arm.lengths[i], arm.tip_masses[i]
    # visual sizes of models/planar3r.urdf, thinner down the chain, smaller for short arms
    size = min(1.0, sum(arm.lengths) / arm.n / _PAPER_MEAN_LENGTH)
    link_r = round(size * max(0.04 - 0.005 * i, 0.015), 6)
    disc_r = round(size * max(0.07 - 0.01 * i, 0.03), 6)
    disc_len = round(size * max(0.12 - 0.01 * i, 0.06), 6)
    mass_r = round(size * max(0.08 - 0.01 * i, 0.03), 6)
    tip = (length, 0.0, 0.0)
    along_x = _origin((0.5 * length, 0.0, 0.0), (0.0, _HALF_PI, 0.0))
    visuals = [
        _visual(
            yourdfpy.Geometry(cylinder=yourdfpy.Cylinder(radius=link_r, length=length)),
            "link_blue",
            along_x,
        ),
        _visual(
            yourdfpy.Geometry(cylinder=yourdfpy.Cylinder(radius=disc_r, length=disc_len)),
            "joint_dark",
            _origin(rpy=(_HALF_PI, 0.0, 0.0)),
        ),
        _visual(
            yourdfpy.Geometry(sphere=yourdfpy.Sphere(radius=mass_r)), "mass_orange", _origin(tip)
        ),
    ]
    collisions = []
    if arm.collision_radius is not None:
        collisions.append(
            yourdfpy.Collision(
                name=f"link{i + 1}_collision",
                origin=along_x,
                geometry=yourdfpy.Geometry(
                    cylinder=yourdfpy.Cylinder(radius=arm.collision_radius, length=length)
                ),
            )
        )
    return yourdfpy.Link(
        name=f"link{i + 1}",
        inertial=yourdfpy.Inertial(origin=_origin(tip), mass=mass, inertia=np.zeros((3, 3))),
        visuals=visuals,
        collisions=collisions,
    )


def _robot(arm: PlanarArm) -> yourdfpy.Robot:
    """The arm as a yourdfpy ``Robot``."""
    base = yourdfpy.Link(
        name="base_link",
        visuals=[
            _visual(
                yourdfpy.Geometry(box=yourdfpy.Box(size=np.array([0.3, 0.3, 0.1]))),
                "base_grey",
                _origin((0.0, 0.0, -0.05)),
            )
        ],
    )
    links = [base] + [_link(arm, i) for i in range(arm.n)] + [yourdfpy.Link(name="tool")]
    joints = []
    parent = "base_link"
    lower, upper, velocity = arm.lower_limits, arm.upper_limits, arm.velocity_limits
    for i in range(arm.n):
        joints.append(
            yourdfpy.Joint(
                name=f"joint{i + 1}",
                type="revolute",
                parent=parent,
                child=f"link{i + 1}",
                origin=_origin((arm.lengths[i - 1], 0.0, 0.0) if i else (0.0, 0.0, 0.0)),
                axis=np.array(JOINT_AXIS),
                limit=yourdfpy.Limit(
                    effort=arm.efforts[i], velocity=velocity[i], lower=lower[i], upper=upper[i]
                ),
            )
        )
        parent = f"link{i + 1}"
    joints.append(
        yourdfpy.Joint(
            name="tool_joint",
            type="fixed",
            parent=parent,
            child="tool",
            origin=_origin((arm.lengths[-1], 0.0, 0.0)),
        )
    )
    materials = [
        yourdfpy.Material(name=name, color=yourdfpy.Color(rgba=np.array(rgba)))
        for name, rgba in _MATERIALS.items()
    ]
    return yourdfpy.Robot(name=arm.name, links=links, joints=joints, materials=materials)


def _comment(arm: PlanarArm) -> str:
    def fmt(values: Sequence[float]) -> str:
        return " / ".join(f"{v:g}" for v in values)

    collision = (
        f"a <collision> cylinder of radius {arm.collision_radius:g} m along each link"
        if arm.collision_radius is not None
        else "no collision geometry"
    )
    return (
        f"\n  {arm.name}: a {arm.n}-link planar arm, written by planner.model.planar_arm.\n"
        "  The paper's plane (x, y) is the model's (X, Z); every joint turns about -Y\n"
        "  (positive = counter-clockwise); gravity (0, 0, -9.81) m/s^2 is the paper's -y.\n"
        f"  Link lengths [m]: {fmt(arm.lengths)}.\n"
        f"  Tip point masses [kg] (no rotational inertia): {fmt(arm.tip_masses)}.\n"
        f"  Effort limits [N.m]: {fmt(arm.efforts)}.\n"
        f"  Frame 'tool' is at the tip of link {arm.n}; {collision}.\n  "
    )


def planar_arm_urdf(arm: PlanarArm) -> str:
    """The arm's URDF, as an XML string.

    The document is built from yourdfpy's dataclasses and serialized by
    ``yourdfpy.URDF.write_xml``, with a leading comment stating the frame
    convention and the arm's numbers.

    Args:
        arm: The arm.

    Returns:
        The URDF document (UTF-8 XML declaration, pretty-printed).
    """
    urdf = yourdfpy.URDF(robot=_robot(arm), build_scene_graph=False, load_meshes=False)
    tree = urdf.write_xml()
    root = tree.getroot()
    root.insert(0, etree.Comment(_comment(arm).replace("--", "- -")))
    for origin in root.iter("origin"):  # yourdfpy writes the rpy of a zero roll as "-0.0"
        for key in ("xyz", "rpy"):
            values = origin.get(key, "").split()
            origin.set(key, " ".join("0.0" if v == "-0.0" else v for v in values))
    text: bytes = etree.tostring(tree, xml_declaration=True, encoding="UTF-8", pretty_print=True)
    return text.decode("utf-8")


def write_planar_arm(arm: PlanarArm, path: str | Path) -> Path:
    """Write the arm's URDF atomically (a temporary file in the same folder, then a rename).

    Args:
        arm: The arm.
        path: Output file; missing parent folders are created.

    Returns:
        The path written.
    """
    return write_text_atomic(path, planar_arm_urdf(arm))
