"""The robot: a Pinocchio model of a serial revolute arm, loaded from URDF.

Frame convention (documented once, here, and used by every module):

* The paper's plane coordinates (x, y) are the model's world (X, Z): paper x is
  model X, paper y is model Z (up).  The paper's out-of-plane axis is model -Y.
* Gravity is Pinocchio's default, (0, 0, -9.81) m/s^2: the paper's -y.
* Planar arms turn every joint about -Y, so a positive joint angle turns +X
  towards +Z: the paper's counter-clockwise positive angle.

The :class:`Robot` reads everything the planner needs from the URDF (link
geometry, masses, torque and velocity limits); nothing assumes three links.

What :meth:`Robot.from_urdf` accepts: a single serial chain of ``revolute``
joints (``fixed`` joints anywhere).  Every other joint type is rejected with a
:class:`~planner.exceptions.ModelError` naming the joint.  How Pinocchio 4.1
(urdfdom) reads the other URDF joint types, for the record:

* ``continuous`` becomes an unbounded revolute joint (``JointModelRUBX`` ...,
  ``JointModelRevoluteUnboundedUnaligned``) with nq = 2 (cos, sin), nv = 1;
* ``prismatic`` becomes ``JointModelPX`` ... / ``JointModelPrismaticUnaligned``;
* ``floating`` is kept, as a ``JointModelFreeFlyer`` (nq = 7, nv = 6), even
  without ``root_joint``; ``planar`` becomes ``JointModelPlanar`` (nq = 4);
* ``spherical`` is no URDF type: urdfdom refuses the whole file;
* a ``revolute`` joint without ``<limit>``, or a ``<limit>`` without
  ``effort`` or ``velocity``, makes urdfdom refuse the whole file too.

The file is therefore read twice: first as plain XML, to name the offending
joint where urdfdom would only say "not a valid URDF model", then by Pinocchio.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from planner.exceptions import FrameNotFound, ModelError

__all__ = ["Robot", "joint_axes", "mesh_dirs", "to_model_point", "to_plane_point"]

#: Model-frame direction of the paper's out-of-plane axis (joint axis of planar arms).
PLANE_NORMAL = np.array([0.0, -1.0, 0.0])


def to_model_point(xy: np.ndarray) -> np.ndarray:
    """Paper plane (x, y) [m] -> model (X, Y, Z) [m]; works on (..., 2) arrays."""
    xy = np.asarray(xy, dtype=float)
    out = np.zeros(xy.shape[:-1] + (3,))
    out[..., 0] = xy[..., 0]
    out[..., 2] = xy[..., 1]
    return out


def to_plane_point(xyz: np.ndarray) -> np.ndarray:
    """Model (X, Y, Z) [m] -> paper plane (x, y) [m]; works on (..., 3) arrays."""
    xyz = np.asarray(xyz, dtype=float)
    return np.stack([xyz[..., 0], xyz[..., 2]], axis=-1)


@dataclass(frozen=True, eq=False)
class Robot:
    """A serial chain of revolute joints, with a point of interest at its tip.

    Attributes:
        model: The Pinocchio model.
        axes: ``(n, 3)`` unit axis of each joint in its own frame.
        urdf_path: The URDF it was built from.
        end_effector: Name of the end-effector frame.
        ee_frame_id: Its Pinocchio frame index.
        joint_names: Names of the actuated joints, base to tip.
        segments: ``(n, 3)`` vector from joint i's origin to the next joint's
            origin (or to the end effector, for the last joint), in joint i's
            frame [m]: the axis of link i.
        link_lengths: ``(n,)`` norms of ``segments`` [m].
        masses: ``(n,)`` mass carried by each joint's body [kg].
        torque_limits: ``(n,)`` URDF effort limits [N·m].
        velocity_limits: ``(n,)`` URDF velocity limits [rad/s], as read
            (``model.velocityLimit``).  URDF requires the attribute, but 0 or a
            negative value loads: a constraint that uses these limits must call
            :meth:`require_velocity_limits` first.
        lower_limits: ``(n,)`` lower position limits [rad].
        upper_limits: ``(n,)`` upper position limits [rad].
        planar: Every joint turns about the paper's plane normal (model -Y)
            and every link lies in the plane Y = 0 (:meth:`require_planar`
            says why not).
        package_dirs: Folders that resolve ``package://`` mesh URIs.
        locked_joints: The joints locked out of the URDF's model, with values.
    """

    model: pin.Model
    axes: np.ndarray
    urdf_path: Path
    end_effector: str
    ee_frame_id: int
    joint_names: tuple[str, ...]
    segments: np.ndarray
    link_lengths: np.ndarray
    masses: np.ndarray
    torque_limits: np.ndarray
    velocity_limits: np.ndarray
    lower_limits: np.ndarray
    upper_limits: np.ndarray
    planar: bool
    package_dirs: tuple[Path, ...] = ()
    locked_joints: tuple[tuple[str, float], ...] = ()

    @property
    def nq(self) -> int:
        """Number of joints."""
        return int(self.model.nq)

    def require_planar(self) -> None:
        """Check that the arm suits the planar planner.

        Raises:
            ModelError: The arm has fewer than 2 joints, or is not planar
                (:attr:`planar`): the message names the first joint whose axis
                is not model -Y in the world at q = 0 (and gives the axis it
                has), or the first joint or link that leaves the plane Y = 0.
        """
        if self.nq < 2:
            raise ModelError(
                str(self.urdf_path),
                f"a planar arm needs at least 2 revolute joints, got {self.nq}",
            )
        if not self.planar:
            reason = _planar_violation(self.model, self.axes, self.segments, self.joint_names)
            raise ModelError(str(self.urdf_path), reason or "the arm is not planar")

    def require_velocity_limits(self) -> None:
        """Check that every joint has a positive, finite velocity limit.

        Raises:
            ModelError: Naming the first joint whose ``<limit velocity=...>``
                is not a positive finite number [rad/s].
        """
        for name, v in zip(self.joint_names, self.velocity_limits, strict=True):
            if not (np.isfinite(v) and v > 0):
                raise ModelError(
                    str(self.urdf_path),
                    f"joint '{name}' needs a positive finite velocity limit "
                    f'(<limit velocity="..."/>, rad/s), got {float(v):g}',
                )

    @classmethod
    def from_urdf(
        cls,
        path: str | Path,
        end_effector: str = "tool",
        package_dirs: Sequence[str | Path] = (),
        locked_joints: Mapping[str, float] | None = None,
    ) -> Robot:
        """Load and check a URDF.

        Args:
            path: URDF file.
            end_effector: Name of the end-effector frame (a link or joint name).
            package_dirs: Folders that resolve ``package://`` mesh URIs (the
                URDF's folder and its parents are searched after them).
            locked_joints: Joints to freeze, by name, at a value [rad] ([m] for
                a prismatic joint): ``pinocchio.buildReducedModel`` removes
                them, their bodies joining their parents'.  Any joint type
                may be locked (the Panda's prismatic fingers).

        Raises:
            ModelError: The file is missing or malformed, a locked joint is
                unknown or locked outside its limits, or the model (after
                locking) is not a serial chain of revolute joints with
                positive masses and torque limits (the message names the
                joint: a prismatic, continuous, floating, planar or spherical
                joint, a link where the chain branches); planar arms need
                positive link lengths too.
            FrameNotFound: No frame is called ``end_effector``.
        """
        path = Path(path)
        if not path.exists():
            raise ModelError(str(path), "no such file")
        if not path.is_file():
            raise ModelError(str(path), "is not a file")
        locked = dict(locked_joints or {})
        tree = _UrdfTree.read(path)
        tree.check_joints(str(path), skip=locked)
        failure: Exception | None = None
        with _native_stderr() as said:  # urdfdom prints its reasons there
            try:
                model = pin.buildModelFromUrdf(str(path))
            except Exception as exc:  # Pinocchio raises ValueError/RuntimeError
                failure = exc
        if failure is not None:  # urdfdom's "Error:" lines, not their C++ source lines
            errors = [x.strip() for x in said if x.lstrip().startswith("Error:")]
            why = [x.removeprefix("Error:").strip() for x in errors]
            reason = "; ".join(w for w in why if w) or str(failure)
            raise ModelError(str(path), f"cannot be parsed: {reason}") from failure
        if said:  # warnings of a model that loaded: passed on
            print("\n".join(said), file=sys.stderr)
        if locked:
            model = _lock(str(path), model, locked)
        _check_joint_types(str(path), model)
        _check_chain(str(path), model, tree)
        n = model.nq
        if n < 1 or model.nv != n or model.njoints != n + 1:
            raise ModelError(str(path), "needs at least one revolute joint")
        names = tuple(model.names[1:])
        if not model.existFrame(end_effector):
            raise FrameNotFound(str(path), end_effector, [f.name for f in model.frames])
        ee_id = _frame_id(model, end_effector)
        ee_frame = model.frames[ee_id]
        if ee_frame.parentJoint != n:
            raise ModelError(
                str(path), f"end-effector frame '{end_effector}' must be on the last joint"
            )
        segments = np.zeros((n, 3))
        for j in range(1, n):
            segments[j - 1] = model.jointPlacements[j + 1].translation
        segments[n - 1] = ee_frame.placement.translation
        lengths = np.linalg.norm(segments, axis=1)
        masses = np.array([model.inertias[j].mass for j in range(1, n + 1)])
        limits = np.array(model.effortLimit, dtype=float)
        axes = joint_axes(model)
        planar = _planar_violation(model, axes, segments, names) is None
        for i, name in enumerate(names):
            if planar and not lengths[i] > 0:
                raise ModelError(str(path), f"link after joint '{name}' has zero length")
            if not masses[i] > 0:
                raise ModelError(str(path), f"link after joint '{name}' has no mass")
            if not (np.isfinite(limits[i]) and limits[i] > 0):
                raise ModelError(
                    str(path), f"joint '{name}' needs a positive effort (torque) limit"
                )
        robot = cls(
            model=model,
            axes=axes,
            urdf_path=path,
            end_effector=end_effector,
            ee_frame_id=ee_id,
            joint_names=names,
            segments=segments,
            link_lengths=lengths,
            masses=masses,
            torque_limits=limits,
            velocity_limits=np.array(model.velocityLimit, dtype=float),
            lower_limits=np.array(model.lowerPositionLimit, dtype=float),
            upper_limits=np.array(model.upperPositionLimit, dtype=float),
            planar=planar,
            package_dirs=tuple(Path(d) for d in package_dirs),
            locked_joints=tuple(locked.items()),
        )
        return robot


def mesh_dirs(robot: Robot) -> list[str]:
    """Where ``package://`` URIs of the robot's meshes are looked up, in order.

    The robot's :attr:`Robot.package_dirs`, then the URDF's folder and each of
    its parents (``package://NAME/...`` then resolves when the URDF sits in
    ``.../NAME/urdf/``).
    """
    here = robot.urdf_path.resolve().parent
    return [str(d) for d in robot.package_dirs] + [str(p) for p in (here, *here.parents)]


def _lock(path: str, model: pin.Model, locked: dict[str, float]) -> pin.Model:
    """``model`` with the ``locked`` joints frozen (``pinocchio.buildReducedModel``).

    Raises:
        ModelError: A locked joint is not in the model, is not a 1-DoF joint,
            or its value lies outside its position limits.
    """
    names = list(model.names)[1:]
    q = pin.neutral(model)
    ids = []
    for name, value in locked.items():
        if not model.existJointName(name):
            raise ModelError(
                path,
                f"robot.locked_joints: no joint '{name}' (joints: {', '.join(names)})",
            )
        j = model.getJointId(name)
        if model.joints[j].nq != 1:
            raise ModelError(path, f"robot.locked_joints: joint '{name}' is not a 1-DoF joint")
        i = model.joints[j].idx_q
        lo, hi = model.lowerPositionLimit[i], model.upperPositionLimit[i]
        if not lo <= value <= hi:
            raise ModelError(
                path,
                f"robot.locked_joints: {name} = {value:g} lies outside its limits "
                f"[{lo:g}, {hi:g}]",
            )
        q[i] = value
        ids.append(j)
    # buildReducedModel looks each locked joint's frame up by name alone, which fails
    # where a link shares the joint's name (the SO-100's "gripper"): rename such frames
    # for the call, then give their names back
    clash = {
        f: model.frames[f].name
        for f in range(len(model.frames))
        if model.frames[f].name in locked and model.frames[f].type != pin.FrameType.JOINT
    }
    for f in clash:
        model.frames[f].name += "\x00link"
    reduced = pin.buildReducedModel(model, ids, q)
    for f in range(len(reduced.frames)):
        name = reduced.frames[f].name
        if name.endswith("\x00link"):
            reduced.frames[f].name = name[: -len("\x00link")]
    return reduced


def _frame_id(model: pin.Model, name: str) -> int:
    """The frame called ``name``; where a link and a joint share it, the link's (BODY)."""
    ids = [f for f in range(len(model.frames)) if model.frames[f].name == name]
    bodies = [f for f in ids if model.frames[f].type == pin.FrameType.BODY]
    return (bodies or ids)[0]


#: Why each non-revolute joint type is refused (completes "joint 'NAME' ...").
_REFUSED = {
    "prismatic": "is prismatic; only revolute joints are supported",
    "continuous": (
        "is continuous (an unbounded revolute joint); only revolute joints with "
        'position limits are supported: make it type="revolute" with '
        '<limit lower="..." upper="..." effort="..." velocity="..."/>'
    ),
    "floating": (
        "is floating (a free-flying 6-DoF base); only revolute joints are "
        "supported: fix the arm to the world with a 'fixed' joint, or remove "
        "the joint and make its child the root link"
    ),
    "planar": (
        "is planar (a 3-DoF joint: two translations and a rotation); only "
        "revolute joints are supported"
    ),
    "spherical": (
        "is spherical (a 3-DoF ball joint, not a URDF joint type); only "
        "revolute joints are supported"
    ),
}

#: The joint types of the URDF specification.
_URDF_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")


def _joint_kind(shortname: str) -> str:
    """URDF-like kind of a Pinocchio joint model, from its ``shortname()``."""
    if shortname in ("JointModelRX", "JointModelRY", "JointModelRZ"):
        return "revolute"
    if shortname == "JointModelRevoluteUnaligned":
        return "revolute"
    if shortname.startswith("JointModelRUB") or shortname.startswith(
        "JointModelRevoluteUnbounded"
    ):
        return "continuous"
    if shortname == "JointModelFreeFlyer":
        return "floating"
    if shortname == "JointModelPlanar":
        return "planar"
    if shortname.startswith("JointModelSpherical"):
        return "spherical"
    if shortname in ("JointModelPX", "JointModelPY", "JointModelPZ"):
        return "prismatic"
    if shortname == "JointModelPrismaticUnaligned":
        return "prismatic"
    return shortname


def _check_joint_types(path: str, model: pin.Model) -> None:
    """Refuse every joint of ``model`` that is not a bounded revolute joint.

    Raises:
        ModelError: Naming the first such joint and what it is.
    """
    for j in range(1, model.njoints):
        kind = _joint_kind(model.joints[j].shortname())
        if kind == "revolute":
            continue
        why = _REFUSED.get(kind, f"is a {kind}; only revolute joints are supported")
        raise ModelError(path, f"joint '{model.names[j]}' {why}")


def _check_chain(path: str, model: pin.Model, tree: _UrdfTree) -> None:
    """Refuse a kinematic tree: the moving joints must form one serial chain.

    Args:
        path: The URDF (for the message).
        model: Its Pinocchio model.
        tree: Its XML, to name the link where the chain branches (through
            fixed joints; where it names none, the link moved by the common
            parent joint).

    Raises:
        ModelError: Naming the branching link and two joints hanging from it.
    """
    for j in range(1, model.njoints):
        p = model.parents[j]
        if p == j - 1:
            continue
        # depth-first numbering: the first child of joint p is joint p + 1
        a, b = model.names[p + 1], model.names[j]
        link = tree.branch_link(a, b)
        if link is None:
            link = "the base" if p == 0 else f"the link of joint '{model.names[p]}'"
        else:
            link = f"link '{link}'"
        raise ModelError(
            path,
            f"{link} branches: joints '{a}' and '{b}' both hang from it; the planner "
            "needs a single serial chain (remove one branch or make its joints fixed)",
        )


@contextlib.contextmanager
def _native_stderr() -> Iterator[list[str]]:
    """Hold what native code writes to stderr (file descriptor 2) inside the block.

    The yielded list holds those lines once the block is left.  The
    descriptor is the process's: another thread's output meanwhile is held too.
    """
    sys.stderr.flush()
    saved = os.dup(2)
    lines: list[str] = []
    with tempfile.TemporaryFile() as held:
        os.dup2(held.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            held.seek(0)
            lines.extend(held.read().decode("utf-8", "replace").splitlines())


@dataclass(frozen=True)
class _UrdfJoint:
    name: str
    type: str
    parent: str
    child: str
    limit: dict[str, str] | None


@dataclass(frozen=True)
class _UrdfTree:
    """The joints of a URDF, read as plain XML (names where urdfdom has none)."""

    joints: tuple[_UrdfJoint, ...]

    @classmethod
    def read(cls, path: Path) -> _UrdfTree:
        """The file's joints.

        Raises:
            ModelError: It cannot be read or is not well-formed XML (before
                urdfdom, which would print its own complaint to stderr).
        """
        try:
            root = ET.parse(path).getroot()
        except (ET.ParseError, ValueError, LookupError) as exc:  # LookupError: an encoding
            raise ModelError(str(path), f"cannot be parsed: not well-formed XML ({exc})") from exc
        except OSError as exc:
            raise ModelError(str(path), f"cannot be read: {exc.strerror or exc}") from exc
        joints = []
        for el in root.findall("joint"):  # direct children: not <transmission><joint>
            parent = el.find("parent")
            child = el.find("child")
            limit = el.find("limit")
            joints.append(
                _UrdfJoint(
                    name=el.get("name", "?"),
                    type=el.get("type", ""),
                    parent="" if parent is None else parent.get("link", ""),
                    child="" if child is None else child.get("link", ""),
                    limit=None if limit is None else dict(limit.attrib),
                )
            )
        return cls(tuple(joints))

    def check_joints(self, path: str, skip: Mapping[str, float] | None = None) -> None:
        """Refuse non-revolute joints and revolute joints without full limits, by name.

        Joints named in ``skip`` (locked ones) are not checked.
        """
        for jt in self.joints:
            if jt.type == "fixed" or (skip is not None and jt.name in skip):
                continue
            if jt.type != "revolute":
                why = _REFUSED.get(
                    jt.type,
                    f"has the unknown type '{jt.type}' (URDF joint types are "
                    f"{', '.join(_URDF_TYPES)}); only revolute joints are supported",
                )
                raise ModelError(path, f"joint '{jt.name}' {why}")
            if jt.limit is None:
                raise ModelError(
                    path,
                    f"joint '{jt.name}' is revolute but has no <limit>; URDF requires "
                    '<limit lower="..." upper="..." effort="..." velocity="..."/>',
                )
            for attr, unit in (("effort", "N·m"), ("velocity", "rad/s")):
                if attr not in jt.limit:
                    raise ModelError(
                        path,
                        f"joint '{jt.name}': its <limit> has no {attr} attribute "
                        f"({unit}), which URDF requires",
                    )
                try:
                    value = float(jt.limit[attr])
                except ValueError:
                    value = float("nan")
                if not value >= 0:  # Pinocchio refuses negative limits without a name
                    raise ModelError(
                        path,
                        f"joint '{jt.name}': <limit {attr}=\"{jt.limit[attr]}\"> must be "
                        f"a number >= 0 ({unit})",
                    )

    def branch_link(self, a: str, b: str) -> str | None:
        """The link where the paths from the root to joints ``a`` and ``b`` part."""
        by_child = {jt.child: jt for jt in self.joints}
        by_name = {jt.name: jt for jt in self.joints}

        def ancestors(joint: str) -> list[str]:
            out: list[str] = []
            jt = by_name.get(joint)
            while jt is not None and jt.parent not in out:
                out.append(jt.parent)
                jt = by_child.get(jt.parent)
            return out

        above_a = ancestors(a)
        for link in ancestors(b):
            if link in above_a:
                return link
        return None


def joint_axes(model: pin.Model) -> np.ndarray:
    """Unit axis of each revolute joint in its own joint frame, ``(n, 3)``."""
    data = model.createData()
    q = pin.neutral(model)
    # (6, nv); the binding hands a one-joint model's Jacobian back as a (6,) vector
    J = np.asarray(pin.computeJointJacobians(model, data, q)).reshape(6, model.nv)
    axes = np.zeros((model.nq, 3))
    for j in range(1, model.njoints):
        axes[j - 1] = data.oMi[j].rotation.T @ J[3:, j - 1]
    return axes


def _fmt(v: np.ndarray) -> str:
    """A 3-vector as "(x, y, z)", rounded, without negative zeros."""
    r = np.round(np.asarray(v, dtype=float), 6) + 0.0
    return "(" + ", ".join(f"{x:g}" for x in r) + ")"


def _planar_violation(
    model: pin.Model, axes: np.ndarray, segments: np.ndarray, names: tuple[str, ...]
) -> str | None:
    """Why the arm is not planar (None if it is).

    Planar: every joint turns about the plane normal (model -Y) and every joint
    and link lies in Y = 0.  Checked at q = 0 (which suffices: turning about -Y
    through points of Y = 0 keeps both properties), then at three random
    configurations.
    """
    data = model.createData()
    rng = np.random.default_rng(0)
    configs = [np.zeros(model.nq)] + [rng.uniform(-np.pi, np.pi, model.nq) for _ in range(3)]
    fix = (
        "; planar arms turn every joint about the paper's plane normal, model -Y "
        '(axis xyz="0 -1 0"), and keep every joint and link in the plane Y = 0'
    )
    for c, q in enumerate(configs):
        at = "" if c == 0 else f" at q = {np.round(q, 4).tolist()}"
        pin.forwardKinematics(model, data, q)
        for j in range(1, model.njoints):
            name = names[j - 1]
            R = data.oMi[j].rotation
            axis = R @ axes[j - 1]
            if not np.allclose(axis, PLANE_NORMAL, atol=1e-9):
                return (
                    f"joint '{name}' turns about {_fmt(axis)} in the world{at}; planar "
                    "arms turn every joint about the paper's plane normal, model -Y "
                    '(axis xyz="0 -1 0")'
                )
            y = data.oMi[j].translation[1]
            if abs(y) > 1e-9:
                return f"joint '{name}' sits at Y = {y:.6g} m{at}, off the paper's plane" + fix
            dy = (R @ segments[j - 1])[1]
            if abs(dy) > 1e-9:
                return (
                    f"the link after joint '{name}' leaves the paper's plane{at}: it "
                    f"runs from Y = {y:.6g} m to Y = {y + dy:.6g} m" + fix
                )
    return None
