"""Collision geometry and checks, by Coal through Pinocchio.

Each obstacle is a cylinder whose axis is the paper's plane normal (model Y):
the paper's circle, extruded across the plane by ``OBSTACLE_HALF_DEPTH`` on
each side.  Only link-obstacle pairs are checked (the paper has no
self-collision).

Link geometry, link i being everything joint i moves (its child link and the
links fixed to it):

* **URDF collisions win where present**: the ``<collision>`` elements (boxes,
  cylinders, spheres, meshes) of the links joint i moves, read by
  ``pinocchio.buildGeomFromUrdf``, each attached to joint i with its placement.
  A link may have several.  ``<collision>`` on the fixed base is ignored (it
  never moves; :func:`planner.task.problem.build_problem` checks the base
  against the obstacles).
* **``robot.link_radius`` applies to links with none**: a capsule of that
  radius around the link's axis, from joint i to the next joint (or to the end
  effector), :attr:`Robot.segments <planner.model.robot.Robot.segments>`.
  This is the whole geometry of a URDF without ``<collision>`` (the paper's arm).

URDF has no capsule: urdfdom (Pinocchio 4.1) drops a ``<collision>`` holding
a ``<capsule>`` with a message on stderr and loads the rest, so such a file is
refused here, naming the link.  A ``<cylinder>`` along a link is not a capsule
(flat ends): the closed-form planar clearances
(:mod:`planner.planar.clearance`) hold only when :attr:`CollisionModel.analytic_capsules`
is not None.
"""

from __future__ import annotations

import os
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from collections.abc import Set as AbstractSet
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from planner.exceptions import ModelError, ScenarioError
from planner.model.robot import Robot, to_model_point
from planner.parallel import default_num_threads, threads_here
from planner.task.scenario import Obstacle

__all__ = [
    "OBSTACLE_HALF_DEPTH",
    "CollisionModel",
    "obstacle_geometry",
    "self_collision_pairs",
    "srdf_disabled_pairs",
]

#: Half of each obstacle cylinder's extent across the plane [m].
OBSTACLE_HALF_DEPTH = 0.5

_Z = np.array([0.0, 0.0, 1.0])


def _align_z(direction: np.ndarray) -> np.ndarray:
    """Rotation matrix taking +Z to ``direction``."""
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    return np.array(pin.Quaternion.FromTwoVectors(_Z, d).matrix())


#: GJK tolerance of every Coal query.  Coal's default (1e-6) lets the
#: capsule-cylinder collision query miss real contacts, rarely but deeply: on
#: 900,000 sampled configurations of the paper's scenario it missed 5, with
#: penetrations up to 0.18 m, while the distance query found them; with 1e-9 it
#: missed none, at the same speed (tests/test_collision.py).
GJK_TOLERANCE = 1e-9


def _configure(gdata: pin.GeometryData) -> pin.GeometryData:
    """Make every Coal query exact and history-free.

    * GJK tolerance ``GJK_TOLERANCE`` (see above).
    * ``enable_contact`` on collision requests: without it, a link whose axis
      just touches an obstacle circle (penetrating by its whole radius) was
      reported free (tests/test_collision.py).
    * No GJK warm start from the previous query: answers must not depend on
      what was asked before (repeatable clearances in result.json).
    """
    requests = [*gdata.collisionRequests, *gdata.distanceRequests]
    for req in requests:
        req.gjk_tolerance = GJK_TOLERANCE
        req.gjk_initial_guess = coal.GJKInitialGuess.DefaultGuess
        with warnings.catch_warnings():  # deprecated, but still read by Coal 3.0
            warnings.simplefilter("ignore", DeprecationWarning)
            req.enable_cached_gjk_guess = False
    for req in gdata.collisionRequests:
        req.enable_contact = True
    return gdata


#: Geometry tags that urdfdom reads inside ``<collision><geometry>``.
_URDF_GEOMETRIES = ("box", "cylinder", "sphere", "mesh")


def _urdf_collision_tags(path: str) -> dict[str, list[str]] | None:
    """Geometry tag of each ``<collision>`` of each link, from the XML (None: unreadable)."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError, ValueError):
        return None
    out: dict[str, list[str]] = {}
    for link in root.findall("link"):
        tags = []
        for col in link.findall("collision"):
            geom = col.find("geometry")
            kids = [] if geom is None else [el.tag for el in geom]
            tags.append(kids[0] if kids else "")
        out[link.get("name", "")] = tags
    return out


def _urdf_link_geometries(robot: Robot) -> list[list[pin.GeometryObject]]:
    """The URDF's ``<collision>`` objects of each link (by moving joint), ``n`` lists.

    Raises:
        ModelError: A ``<collision>`` that urdfdom would drop (a ``<capsule>``,
            an empty ``<geometry>``), or one that Pinocchio cannot load (a
            missing mesh file).
    """
    path = str(robot.urdf_path)
    out: list[list[pin.GeometryObject]] = [[] for _ in range(robot.nq)]
    tags = _urdf_collision_tags(path)
    if tags is None or not any(tags.values()):
        return out
    for link, kinds in tags.items():
        for kind in kinds:
            if kind not in _URDF_GEOMETRIES:
                what = f"a <{kind}>" if kind else "no shape"
                raise ModelError(
                    path,
                    f"link '{link}' has a <collision> with {what}, which is not URDF "
                    f"(urdfdom drops it): use {', '.join(f'<{g}>' for g in _URDF_GEOMETRIES)}, "
                    "or give the link no <collision> to get a capsule of robot.link_radius",
                )
    model = robot.model
    try:
        gm = pin.buildGeomFromUrdf(
            model, path, pin.GeometryType.COLLISION, package_dirs=[str(robot.urdf_path.parent)]
        )
    except Exception as exc:  # Pinocchio raises ValueError/RuntimeError
        raise ModelError(path, f"cannot load its <collision> geometry: {exc}") from exc
    found: dict[str, int] = {}
    for obj in gm.geometryObjects:
        link = model.frames[obj.parentFrame].name
        found[link] = found.get(link, 0) + 1
        if obj.parentJoint > 0:
            out[obj.parentJoint - 1].append(obj)
    for link, kinds in tags.items():
        if found.get(link, 0) != len(kinds):
            raise ModelError(
                path,
                f"link '{link}' has {len(kinds)} <collision> elements but Pinocchio "
                f"loaded {found.get(link, 0)}",
            )
    return out


@dataclass(frozen=True)
class _Bound:
    """Extent of one link geometry, in its joint's frame.

    Attributes:
        origin: Max distance from the joint's origin to the geometry's core [m].
        swept: Radius swept around the core (capsule, sphere; 0 otherwise) [m].
        segment: Max distance from the link's segment to any point of the
            geometry, swept radius included [m].
    """

    origin: float
    swept: float
    segment: float


def _segment_distance(points: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Distance of ``(m, 3)`` points from the segment [0, seg]."""
    L2 = float(seg @ seg)
    t = np.clip(points @ seg / L2, 0.0, 1.0) if L2 > 0 else np.zeros(len(points))
    return np.linalg.norm(points - t[:, None] * seg, axis=1)


def _geometry_bound(obj: pin.GeometryObject, seg: np.ndarray) -> _Bound:
    """The :class:`_Bound` of a geometry object attached to the joint whose link is ``seg``.

    Distances from a point or a segment are convex functions, so their maximum
    over a box is at a corner and over a segment at an end.  A capsule is its
    axis segment swept by a ball, a sphere its centre swept by a ball; a
    cylinder's farthest points from a point lie on its rim circles; any other
    shape (mesh, convex) is bounded by the corners of its local AABB.
    """
    shape = obj.geometry
    M = obj.placement
    R, p = np.asarray(M.rotation), np.asarray(M.translation)
    if isinstance(shape, coal.Capsule | coal.Cylinder):
        ends = p + np.outer([-1.0, 1.0], R[:, 2] * shape.halfLength)
        r = float(shape.radius)
        to_seg = float(_segment_distance(ends, seg).max()) + r  # the capsule contains it
        if isinstance(shape, coal.Capsule):
            return _Bound(float(np.linalg.norm(ends, axis=1).max()), r, to_seg)
        # cylinder: max over each rim of |e + r w| = sqrt(|e|^2 + r^2 + 2 r |e_perp|)
        axial = ends @ R[:, 2]
        perp = np.sqrt(np.maximum((ends * ends).sum(axis=1) - axial**2, 0.0))
        far = np.sqrt((ends * ends).sum(axis=1) + r * r + 2.0 * r * perp).max()
        return _Bound(float(far), 0.0, to_seg)
    if isinstance(shape, coal.Sphere):
        r = float(shape.radius)
        d = float(_segment_distance(p[None], seg)[0]) + r
        return _Bound(float(np.linalg.norm(p)), r, d)
    if isinstance(shape, coal.Box):
        lo, hi = -np.asarray(shape.halfSide), np.asarray(shape.halfSide)
    else:
        shape.computeLocalAABB()
        lo, hi = np.asarray(shape.aabb_local.min_), np.asarray(shape.aabb_local.max_)
    corners = np.array([[(lo, hi)[b >> k & 1][k] for k in range(3)] for b in range(8)])
    pts = corners @ R.T + p
    return _Bound(
        float(np.linalg.norm(pts, axis=1).max()), 0.0, float(_segment_distance(pts, seg).max())
    )


def obstacle_geometry(ob: Obstacle) -> tuple[coal.CollisionGeometry, pin.SE3]:
    """The Coal shape of an obstacle and its placement in the world.

    A circle is a cylinder across the paper's plane (axis model Y, half depth
    ``OBSTACLE_HALF_DEPTH``); a halfspace is Coal's ``Halfspace`` of normal
    +z through the origin, placed at the obstacle's position and rotation.
    """
    if ob.planar:
        assert ob.center is not None and ob.radius is not None
        center = to_model_point(np.asarray(ob.center, dtype=float))
        shape: coal.CollisionGeometry = coal.Cylinder(float(ob.radius), 2.0 * OBSTACLE_HALF_DEPTH)
        return shape, pin.SE3(_align_z(np.array([0.0, 1.0, 0.0])), center)
    assert ob.position is not None
    if ob.quaternion is not None:
        x, y, z, w = ob.quaternion
        R = pin.Quaternion(w, x, y, z).normalized().matrix()
    elif ob.rpy is not None:
        R = pin.rpy.rpyToMatrix(*ob.rpy)
    else:
        R = np.eye(3)
    radius, length = float(ob.radius or 0.0), float(ob.length or 0.0)  # validated > 0
    if ob.shape == "sphere":
        shape = coal.Sphere(radius)
    elif ob.shape == "box":
        assert ob.size is not None
        shape = coal.Box(*(float(v) for v in ob.size))
    elif ob.shape == "cylinder":
        shape = coal.Cylinder(radius, length)
    elif ob.shape == "capsule":
        shape = coal.Capsule(radius, length)
    else:
        shape = coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0)
    return shape, pin.SE3(np.asarray(R), np.asarray(ob.position, dtype=float))


def _given_geometry(
    robot: Robot, geometry: pin.GeometryModel
) -> tuple[pin.GeometryModel, list[tuple[int, ...]], tuple[int, ...], list[list[_Bound]]]:
    """A copy of ``geometry`` with its objects grouped by moving joint (link), base apart.

    Raises:
        ModelError: A link has no geometry.
    """
    gm = pin.GeometryModel()
    n = robot.nq
    by_link: list[list[int]] = [[] for _ in range(n)]
    base: list[int] = []
    bounds: list[list[_Bound]] = [[] for _ in range(n)]
    for obj in geometry.geometryObjects:
        copy = pin.GeometryObject(obj)
        gid = gm.addGeometryObject(copy)
        j = int(obj.parentJoint)
        if j == 0:
            base.append(gid)
        else:
            by_link[j - 1].append(gid)
            bounds[j - 1].append(_geometry_bound(copy, robot.segments[j - 1]))
    for i, ids in enumerate(by_link):
        if not ids:
            raise ModelError(
                str(robot.urdf_path), f"the link of joint '{robot.joint_names[i]}' has no geometry"
            )
    return gm, [tuple(ids) for ids in by_link], tuple(base), bounds


def srdf_disabled_pairs(path: str | os.PathLike[str]) -> set[frozenset[str]]:
    """The link pairs an SRDF's ``<disable_collisions>`` elements exclude.

    Raises:
        ModelError: The file is missing or not XML.
    """
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise ModelError(str(path), f"cannot read the SRDF: {exc}") from exc
    return {
        frozenset((el.get("link1", ""), el.get("link2", "")))
        for el in root.iter("disable_collisions")
    }


def self_collision_pairs(
    robot: Robot,
    geometry: pin.GeometryModel,
    disabled: AbstractSet[frozenset[str]] = frozenset(),
) -> list[tuple[int, int]]:
    """Pairs of bodies to check for self-collision: ``(a, b)``, a < b, -1 the fixed base.

    Body i (0-based) is everything joint i + 1 moves rigidly (its links and
    those fixed to them); the base is what no joint moves.  A pair of bodies
    is checked unless

    * they are adjacent (one hangs from the other's joint: their geometry
      meets at that joint), or
    * every pair of their links that have geometry is in ``disabled`` (the
      SRDF's ``<disable_collisions>``: pairs that never or always touch).

    Args:
        robot: The robot.
        geometry: Its collision geometry (one object per URDF ``<collision>``;
            each object's parent frame is its link).
        disabled: Link-name pairs not to check (:func:`srdf_disabled_pairs`).
    """
    model = robot.model
    links: dict[int, set[str]] = {}
    for obj in geometry.geometryObjects:
        body = int(obj.parentJoint) - 1
        links.setdefault(body, set()).add(model.frames[obj.parentFrame].name)
    out = []
    bodies = sorted(links)
    for ia, a in enumerate(bodies):
        for b in bodies[ia + 1 :]:
            if model.parents[b + 1] == a + 1:  # joint b + 1 hangs from body a
                continue
            if all(frozenset((x, y)) in disabled for x in links[a] for y in links[b]):
                continue
            out.append((a, b))
    return out


class CollisionModel:
    """Link geometry against obstacle cylinders.

    Args:
        robot: The robot.
        obstacles: The obstacles.
        link_radius: Capsule radius of every link without URDF ``<collision>``
            [m]; 0 makes those links segments.
        num_threads: OpenMP threads of the batched check.

    Raises:
        ScenarioError: ``link_radius`` is out of range.
        ModelError: The URDF's ``<collision>`` elements cannot be used (see
            the module docstring).

    Attributes:
        geometry_model: The ``pinocchio.GeometryModel``: the link geometries
            first, link by link (``link{i}`` for link i's first,
            ``link{i}_{g}`` for its g-th, g >= 2), then the obstacles
            ``obstacle{k}``.
        link_geometries: Geometry object ids of each link, ``n`` tuples.
        geometry_link: Link index (0-based; joint ``i + 1`` moves it) of each
            link geometry object id.
        urdf_links: Whether each link's geometry comes from the URDF
            (False: the capsule of ``link_radius``).
        pair_index: ``(n_links, n_obstacles)`` index of the collision pair of
            each link's first geometry and each obstacle.  The pairs are
            ordered by link, then obstacle, then geometry, so the pairs of
            link i and obstacle k are ``pair_index[i, k]`` and the next
            ``len(link_geometries[i]) - 1``.
        pair_link: ``(n_pairs,)`` link index of each pair.
        pair_obstacle: ``(n_pairs,)`` obstacle index of each pair.
    """

    def __init__(
        self,
        robot: Robot,
        obstacles: Sequence[Obstacle],
        link_radius: float,
        num_threads: int | None = None,
        geometry: pin.GeometryModel | None = None,
        self_pairs: Sequence[tuple[int, int]] = (),
    ) -> None:
        if not 0 <= link_radius < OBSTACLE_HALF_DEPTH:
            raise ScenarioError(
                "robot.link_radius", f"must lie in [0, {OBSTACLE_HALF_DEPTH}) m", link_radius
            )
        self.robot = robot
        self.obstacles = tuple(obstacles)
        self.link_radius = float(link_radius)
        self.num_threads = num_threads or default_num_threads()
        n = robot.nq
        if geometry is None:
            gm, link_ids, bounds, urdf = self._link_geometry(robot)
            base_ids: tuple[int, ...] = ()
        else:
            gm, link_ids, base_ids, bounds = _given_geometry(robot, geometry)
            urdf = [True] * n
        self.link_geometries = tuple(link_ids)
        #: geometry ids of the fixed base (self-collision partners only)
        self.base_geometries = base_ids
        self.geometry_link = {g: i for i, ids in enumerate(link_ids) for g in ids}
        self.urdf_links = tuple(urdf)
        self._bounds = bounds
        obst_ids = []
        for k, ob in enumerate(self.obstacles):
            shape, placement = obstacle_geometry(ob)
            obj = pin.GeometryObject(f"obstacle{k + 1}", 0, placement, shape)
            obst_ids.append(gm.addGeometryObject(obj))
        self.obstacle_geometries = tuple(obst_ids)
        # collision targets: the obstacles, then (with self-collision) the base and the links
        self.self_collision = bool(self_pairs)
        k_obs = len(obst_ids)
        names = [f"obstacle {k + 1}" for k in range(k_obs)]
        if self.self_collision:
            base = (
                robot.model.frames[gm.geometryObjects[base_ids[0]].parentFrame].name
                if base_ids
                else robot.model.frames[0].name
            )
            names += [f"the base ('{base}')"] + [
                f"link {i + 1} ('{robot.joint_names[i]}')" for i in range(n)
            ]
        #: what each target column of :meth:`distances` is, for messages
        self.target_names = tuple(names)
        entries: list[tuple[int, int, int, int]] = []  # (link, target, geometry a, geometry b)
        for i, geoms in enumerate(link_ids):
            for k, oi in enumerate(obst_ids):
                entries.extend((i, k, li, oi) for li in geoms)
        for a, b in self_pairs:  # body a < b, -1: the base; the pair belongs to link b
            if not -1 <= a < b < n:
                raise ValueError(f"self-collision pair ({a}, {b}) is not a pair of bodies a < b")
            ga = base_ids if a < 0 else link_ids[a]
            entries.extend((b, k_obs + 1 + a, x, y) for x in ga for y in link_ids[b])
        entries.sort(key=lambda e: (e[0], e[1]))
        targets = len(names)
        self.pair_index = np.full((n, targets), -1, dtype=int)
        pair_link, pair_obstacle = [], []
        for p, (i, k, x, y) in enumerate(entries):
            if self.pair_index[i, k] < 0:
                self.pair_index[i, k] = p
            gm.addCollisionPair(pin.CollisionPair(x, y))
            pair_link.append(i)
            pair_obstacle.append(k)
        self.pair_link = np.array(pair_link, dtype=int)
        self.pair_obstacle = np.array(pair_obstacle, dtype=int)
        groups = self.pair_index.reshape(-1)
        #: flat (link, target) groups that have pairs, and their first pair
        self._group_ids = np.flatnonzero(groups >= 0)
        self._group_starts = np.ascontiguousarray(groups[self._group_ids])
        self._one_per_link = len(entries) == groups.size and bool((groups >= 0).all())
        self.geometry_model = gm
        # broad phase: every point of link i lies within _margins[i] of its segment
        self._margins = np.array([max(b.segment for b in bs) for bs in bounds]).reshape(n, 1)
        if geometry is None and self.analytic_capsules is not None:
            self._margins = np.full((n, 1), self.analytic_capsules)
        circles = [o for o in self.obstacles if o.planar]
        centers = np.array([o.center for o in circles], dtype=float).reshape(-1, 2)
        radii = np.array([o.radius for o in circles], dtype=float)
        # inflated by a hair so that rounding never discards a touching pair
        self._obstacle_circles = (centers[:, 0], centers[:, 1], (radii * (1 + 1e-9)) ** 2)
        self._data = robot.model.createData()
        self._gdata = _configure(pin.GeometryData(gm))
        # the results live in the GeometryData and are overwritten in place by each query
        self._distance_results = list(self._gdata.distanceResults)
        self._pool = None
        if entries:
            self._pool = pin.GeometryPool(robot.model, gm, self.num_threads)
            self._owner = os.getpid()
            for i in range(self._pool.size()):
                _configure(self._pool.getGeometryData(i))

    def _link_geometry(
        self, robot: Robot
    ) -> tuple[pin.GeometryModel, list[tuple[int, ...]], list[list[_Bound]], list[bool]]:
        """Planar arms' link geometry: URDF ``<collision>`` where present, else capsules."""
        gm = pin.GeometryModel()
        from_urdf = _urdf_link_geometries(robot)
        link_ids: list[tuple[int, ...]] = []
        bounds: list[list[_Bound]] = []
        for i in range(robot.nq):
            seg = robot.segments[i]
            if from_urdf[i]:
                added = []
                for g, obj in enumerate(from_urdf[i]):
                    obj.name = f"link{i + 1}" if g == 0 else f"link{i + 1}_{g + 1}"
                    added.append(gm.addGeometryObject(obj))
                link_ids.append(tuple(added))
                bounds.append([_geometry_bound(obj, seg) for obj in from_urdf[i]])
                continue
            shape = coal.Capsule(self.link_radius, float(np.linalg.norm(seg)))
            placement = pin.SE3(_align_z(seg), 0.5 * seg)
            obj = pin.GeometryObject(f"link{i + 1}", i + 1, placement, shape)
            link_ids.append((gm.addGeometryObject(obj),))
            # its core is the segment itself: exactly the chain's link length
            length = float(np.linalg.norm(seg))
            bounds.append([_Bound(length, self.link_radius, self.link_radius)])
        return gm, link_ids, bounds, [bool(objs) for objs in from_urdf]

    @property
    def n_targets(self) -> int:
        """Columns of :meth:`distances`: the obstacles, then (self-collision) base and links."""
        return len(self.target_names)

    def reduce_pairs(self, values: np.ndarray) -> np.ndarray:
        """``(M, n_pairs)`` pair values -> ``(M, n_links * n_targets)``, least per group.

        Groups without a pair (a link and a body it is never checked
        against) are +inf.
        """
        if self._one_per_link:
            return values
        out = np.full((values.shape[0], self.pair_index.size), np.inf)
        if self._group_starts.size:
            out[:, self._group_ids] = np.minimum.reduceat(values, self._group_starts, axis=1)
        return out

    @property
    def n_obstacles(self) -> int:
        """Number of obstacles."""
        return len(self.obstacles)

    @property
    def analytic_capsules(self) -> float | None:
        """The common capsule radius [m] if the closed-form planar clearances apply.

        That is when every link's geometry is exactly one capsule, all of one
        radius, whose axis runs from its joint to the next joint (or the end
        effector): what :mod:`planner.planar.clearance` computes.  None
        otherwise (URDF boxes, cylinders, spheres, meshes, several geometries
        on a link).  Without URDF ``<collision>`` it is ``link_radius``.
        """
        gm = self.geometry_model
        radii = set()
        for i, ids in enumerate(self.link_geometries):
            if not self.urdf_links[i]:
                radii.add(self.link_radius)
                continue
            if len(ids) != 1:
                return None
            obj = gm.geometryObjects[ids[0]]
            if not isinstance(obj.geometry, coal.Capsule):
                return None
            seg = self.robot.segments[i]
            M = obj.placement
            ends = np.asarray(M.translation) + np.outer(
                [-1.0, 1.0], np.asarray(M.rotation)[:, 2] * obj.geometry.halfLength
            )
            tol = 1e-9 * max(1.0, float(np.linalg.norm(seg)))
            along = np.abs(ends - np.array([np.zeros(3), seg])).max()
            against = np.abs(ends - np.array([seg, np.zeros(3)])).max()
            if min(along, against) > tol:
                return None
            radii.add(float(obj.geometry.radius))
        if len(radii) != 1:
            return None
        return radii.pop()

    def link_reach(self, surface: bool = False) -> np.ndarray:
        """``(n, n)`` rho[i, k]: how far link k's geometry reaches from joint i's axis [m].

        rho[i, k] (0 for i > k: joint i does not move link k) bounds the
        distance from joint i's axis of every point of link k's geometry
        *core*: the geometry less the radius swept around it (a capsule's
        axis segment, a sphere's centre; boxes, cylinders and meshes are their
        own core).  Through the chain,

            rho[i, k] = |seg_i| + ... + |seg_(k-1)| + max_{p in core of link k} |p - o_k|

        (o_k: joint k's origin; a distance from the origin bounds the distance
        from the axis through it).  For a rigid body moving by joint rates
        dq_i, every core point moves at most sum_i rho[i, k] |dq_i|, so the
        Coal distance of link k to an obstacle changes no faster: for a
        sphere-swept shape the Coal distance (when positive) *is* the core's
        distance minus the swept radius.  This is the bound of
        :mod:`planner.model.certification`; for the default capsules it equals
        :func:`planner.model.certification.chain_reach` of the segments, bit
        for bit.

        Args:
            surface: Add the swept radius: then rho bounds the distance of
                every point of the geometry (its surface included), not only
                of its core.
        """
        n = self.robot.nq
        lengths = np.linalg.norm(np.asarray(self.robot.segments, dtype=float), axis=1)
        tail = np.array(
            [max(b.origin + (b.swept if surface else 0.0) for b in bs) for bs in self._bounds]
        )
        rho = np.zeros((n, n))
        for i in range(n):
            for k in range(i, n):
                rho[i, k] = np.concatenate([lengths[i:k], tail[k : k + 1]]).sum()
        return rho

    def target_reach(self, surface: bool = False) -> np.ndarray:
        """``(n, n_links * n_targets)`` rho of each (link, target) column of :meth:`distances`.

        The distance of link k to an obstacle changes, between two times, by
        at most sum_i rho[i, k] |dq_i| (:meth:`link_reach`).  Its distance to
        body a of the arm (self-collision) does not change with the joints
        that move both rigidly, joints 1 .. a + 1 (the base: none): their
        rows are 0 in that column.
        """
        rho = self.link_reach(surface)
        n, t = self.pair_index.shape
        k_obs = self.n_obstacles
        out = np.repeat(rho[:, :, None], t, axis=2)  # (joints, links, targets)
        for a in range(-1, n if self.self_collision else -1):
            out[: a + 1, :, k_obs + 1 + a] = 0.0
        return out.reshape(n, n * t)

    def collides(self, q: np.ndarray, points_xy: np.ndarray | None = None) -> np.ndarray:
        """Whether any link touches any obstacle, per configuration.

        With ``points_xy`` (the joint origins and end effector of a planar arm,
        from :func:`planner.model.kinematics.point_positions_xy`), a broad phase
        first discards the configurations in which no link's bounding box
        overlaps an obstacle's; only the others go to Coal.  Bounding boxes
        contain their shapes, so the answer is the same as Coal's on every
        configuration.

        Args:
            q: ``(..., n)`` joint angles [rad].
            points_xy: ``(..., n + 1, 2)`` joint origins and end effector in the
                paper plane [m], optional.

        Returns:
            ``(...)`` booleans.
        """
        q = np.asarray(q, dtype=float)
        shape = q.shape[:-1]
        flat = q.reshape(-1, self.robot.nq)
        out = np.zeros(flat.shape[0], dtype=bool)
        if self._pool is None or flat.shape[0] == 0:
            return out.reshape(shape)
        if points_xy is not None and self.robot.planar:
            near = self.broad_phase(points_xy).reshape(-1)
        else:
            near = np.ones(flat.shape[0], dtype=bool)
        if near.any():
            Q = np.ascontiguousarray(flat[near].T)
            threads = threads_here(self.num_threads, self._owner)
            res = pin.computeCollisionsInParallel(threads, self._pool, Q, True)
            out[near] = np.asarray(res, dtype=bool)
        return out.reshape(shape)

    def trajectories_collide(
        self, q: np.ndarray, points_xy: np.ndarray | None = None, stride: int = 8
    ) -> np.ndarray:
        """Whether each trajectory touches an obstacle at any of its samples.

        Coarse to fine: every ``stride``-th sample first; only trajectories
        still free are checked at their other samples.  The answer is the same
        as :meth:`collides` on every sample, with less work for trajectories
        that collide.

        Args:
            q: ``(B, N, n)`` sampled joint angles [rad].
            points_xy: ``(B, N, n + 1, 2)`` their joint origins and end effector
                (enables the broad phase), optional.
            stride: Spacing of the first pass.

        Returns:
            ``(B,)`` booleans.
        """
        coarse = np.zeros(q.shape[1], dtype=bool)
        coarse[::stride] = True
        coarse[-1] = True
        pts = points_xy
        hit = np.asarray(
            self.collides(q[:, coarse], None if pts is None else pts[:, coarse]).any(axis=1)
        )
        rest = np.flatnonzero(~hit)
        if rest.size:
            fine = ~coarse
            sub_q = q[rest][:, fine]
            sub_p = None if pts is None else pts[rest][:, fine]
            hit[rest] = self.collides(sub_q, sub_p).any(axis=1)
        return hit

    def broad_phase(self, points_xy: np.ndarray) -> np.ndarray:
        """Configurations where some link's bounding box reaches some obstacle.

        Each link's geometry lies in its axis-aligned bounding box (the
        segment's box grown by the capsule radius, or, for URDF geometry, by
        the farthest any of its points lies from the segment); a
        configuration is discarded when every obstacle circle is farther than
        its radius from every link's box.

        Args:
            points_xy: ``(..., n + 1, 2)`` joint origins and end effector of a
                planar arm in the paper plane [m].

        Returns:
            ``(...)`` booleans: False means no link can touch any obstacle.
        """
        x = points_xy[..., 0]
        y = points_xy[..., 1]
        r = self._margins  # (n, 1)
        lox = np.minimum(x[..., :-1], x[..., 1:])[..., None] - r  # (..., n, 1)
        hix = np.maximum(x[..., :-1], x[..., 1:])[..., None] + r
        loy = np.minimum(y[..., :-1], y[..., 1:])[..., None] - r
        hiy = np.maximum(y[..., :-1], y[..., 1:])[..., None] + r
        cx, cy, rad2 = self._obstacle_circles  # (K,)
        dx = np.maximum(np.maximum(lox - cx, cx - hix), 0.0)  # (..., n, K)
        dy = np.maximum(np.maximum(loy - cy, cy - hiy), 0.0)
        return (dx * dx + dy * dy <= rad2).any(axis=(-2, -1))

    def distances(self, q: np.ndarray) -> np.ndarray:
        """Signed link-obstacle distances [m] (negative: penetration depth).

        Args:
            q: ``(..., n)`` joint angles [rad].

        Returns:
            ``(..., n_links, n_targets)`` Coal distances between each link
            and each obstacle (then, with self-collision, each body it is
            checked against: :attr:`target_names`): the least over the
            link's geometries; +inf where a link and a body are not checked.
        """
        q = np.asarray(q, dtype=float)
        flat = q.reshape(-1, self.robot.nq)
        n, m = self.pair_index.shape
        model, data, gm, gd = self.robot.model, self._data, self.geometry_model, self._gdata
        results = self._distance_results
        raw = np.empty((flat.shape[0], len(results)))
        for s, qs in enumerate(flat):
            pin.computeDistances(model, data, gm, gd, qs)
            raw[s] = [r.min_distance for r in results]
        out = self.reduce_pairs(raw)
        return out.reshape(q.shape[:-1] + (n, m))

    def pair_distances(self, q: np.ndarray, sample: np.ndarray, pair: np.ndarray) -> np.ndarray:
        """Coal distances of chosen (configuration, collision pair) entries [m].

        One placement update per configuration, then one ``computeDistance``
        per entry (Pinocchio has no batched distance query): for the few
        pairs a broad phase leaves (:mod:`planner.model.distance`).

        Args:
            q: ``(M, n)`` joint angles [rad].
            sample: ``(E,)`` row of ``q`` of each entry (entries of one row together).
            pair: ``(E,)`` collision pair of each entry.

        Returns:
            ``(E,)`` signed distances (negative: penetration depth).
        """
        model, data, gm, gd = self.robot.model, self._data, self.geometry_model, self._gdata
        out = np.empty(len(sample))
        last = -1
        for e, (s, p) in enumerate(zip(sample.tolist(), pair.tolist(), strict=True)):
            if s != last:
                pin.updateGeometryPlacements(model, data, gm, gd, q[s])
                last = s
            out[e] = pin.computeDistance(gm, gd, p).min_distance
        return out
