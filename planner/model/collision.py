"""Collision geometry and checks, by Coal through Pinocchio.

Each link is a capsule around its axis (from its joint to the next joint, or
to the end effector) and each obstacle a cylinder whose axis is the paper's
plane normal (model Y): the paper's circle, extruded across the plane by
``OBSTACLE_HALF_DEPTH`` on each side.  Only link-obstacle pairs are checked
(the paper has no self-collision).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence

import coal
import numpy as np
import pinocchio as pin

from planner.exceptions import ScenarioError
from planner.model.robot import Robot, to_model_point
from planner.parallel import default_num_threads, threads_here
from planner.task.scenario import Obstacle

__all__ = ["OBSTACLE_HALF_DEPTH", "CollisionModel"]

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
#: missed none, at the same speed (tests/test_coal_regression.py).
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


class CollisionModel:
    """Link capsules against obstacle cylinders.

    Args:
        robot: The robot.
        obstacles: The obstacles.
        link_radius: Capsule radius of every link [m]; 0 makes the links segments.
        num_threads: OpenMP threads of the batched check.

    Attributes:
        geometry_model: The ``pinocchio.GeometryModel``: link capsules
            ``link{i}`` first, then obstacles ``obstacle{k}``.
        pair_index: ``(n_links, n_obstacles)`` index of each collision pair.
    """

    def __init__(
        self,
        robot: Robot,
        obstacles: Sequence[Obstacle],
        link_radius: float,
        num_threads: int | None = None,
    ) -> None:
        if not 0 <= link_radius < OBSTACLE_HALF_DEPTH:
            raise ScenarioError(
                "robot.link_radius", f"must lie in [0, {OBSTACLE_HALF_DEPTH}) m", link_radius
            )
        self.robot = robot
        self.obstacles = tuple(obstacles)
        self.link_radius = float(link_radius)
        self.num_threads = num_threads or default_num_threads()
        gm = pin.GeometryModel()
        n = robot.nq
        link_ids = []
        for i in range(n):
            seg = robot.segments[i]
            shape = coal.Capsule(self.link_radius, float(np.linalg.norm(seg)))
            placement = pin.SE3(_align_z(seg), 0.5 * seg)
            obj = pin.GeometryObject(f"link{i + 1}", i + 1, placement, shape)
            link_ids.append(gm.addGeometryObject(obj))
        obst_ids = []
        for k, ob in enumerate(self.obstacles):
            shape = coal.Cylinder(float(ob.radius), 2.0 * OBSTACLE_HALF_DEPTH)
            center = to_model_point(np.asarray(ob.center, dtype=float))
            placement = pin.SE3(_align_z(np.array([0.0, 1.0, 0.0])), center)
            obj = pin.GeometryObject(f"obstacle{k + 1}", 0, placement, shape)
            obst_ids.append(gm.addGeometryObject(obj))
        self.pair_index = np.zeros((n, len(obst_ids)), dtype=int)
        for i, li in enumerate(link_ids):
            for k, oi in enumerate(obst_ids):
                self.pair_index[i, k] = len(gm.collisionPairs)
                gm.addCollisionPair(pin.CollisionPair(li, oi))
        self.geometry_model = gm
        centers = np.array([o.center for o in self.obstacles], dtype=float).reshape(-1, 2)
        radii = np.array([o.radius for o in self.obstacles], dtype=float)
        # inflated by a hair so that rounding never discards a touching pair
        self._obstacle_circles = (centers[:, 0], centers[:, 1], (radii * (1 + 1e-9)) ** 2)
        self._data = robot.model.createData()
        self._gdata = _configure(pin.GeometryData(gm))
        # the results live in the GeometryData and are overwritten in place by each query
        self._distance_results = list(self._gdata.distanceResults)
        self._pool = None
        if obst_ids:
            self._pool = pin.GeometryPool(robot.model, gm, self.num_threads)
            self._owner = os.getpid()
            for i in range(self._pool.size()):
                _configure(self._pool.getGeometryData(i))

    @property
    def n_obstacles(self) -> int:
        """Number of obstacles."""
        return len(self.obstacles)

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

        Each link's capsule lies in its axis-aligned bounding box (the
        segment's box grown by the capsule radius); a configuration is
        discarded when every obstacle circle is farther than its radius from
        every link's box.

        Args:
            points_xy: ``(..., n + 1, 2)`` joint origins and end effector of a
                planar arm in the paper plane [m].

        Returns:
            ``(...)`` booleans: False means no link can touch any obstacle.
        """
        x = points_xy[..., 0]
        y = points_xy[..., 1]
        r = self.link_radius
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
            ``(..., n_links, n_obstacles)`` Coal distances between each capsule
            and each cylinder.
        """
        q = np.asarray(q, dtype=float)
        flat = q.reshape(-1, self.robot.nq)
        n, m = self.pair_index.shape
        out = np.empty((flat.shape[0], n * m))
        model, data, gm, gd = self.robot.model, self._data, self.geometry_model, self._gdata
        order = self.pair_index.reshape(-1)
        results = self._distance_results
        d = np.empty(len(results))
        for s, qs in enumerate(flat):
            pin.computeDistances(model, data, gm, gd, qs)
            d[:] = [r.min_distance for r in results]
            out[s] = d[order]
        return out.reshape(q.shape[:-1] + (n, m))
