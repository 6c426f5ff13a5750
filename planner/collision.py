"""Collision geometry and checks, by Coal through Pinocchio.

Each link is a capsule around its axis (from its joint to the next joint, or
to the end effector) and each obstacle a cylinder whose axis is the paper's
plane normal (model Y): the paper's circle, extruded across the plane by
``OBSTACLE_HALF_DEPTH`` on each side.  Only link-obstacle pairs are checked
(the paper has no self-collision).
"""

from __future__ import annotations

from collections.abc import Sequence

import coal
import numpy as np
import pinocchio as pin

from .exceptions import ScenarioError
from .parallel import default_num_threads
from .robot import Robot, to_model_point
from .scenario import Obstacle

__all__ = ["CollisionModel", "OBSTACLE_HALF_DEPTH"]

#: Half of each obstacle cylinder's extent across the plane [m].
OBSTACLE_HALF_DEPTH = 0.5

_Z = np.array([0.0, 0.0, 1.0])


def _align_z(direction: np.ndarray) -> np.ndarray:
    """Rotation matrix taking +Z to ``direction``."""
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    return np.array(pin.Quaternion.FromTwoVectors(_Z, d).matrix())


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
            placement = pin.SE3(_align_z(np.array([0.0, 1.0, 0.0])), to_model_point(ob.center))
            obj = pin.GeometryObject(f"obstacle{k + 1}", 0, placement, shape)
            obst_ids.append(gm.addGeometryObject(obj))
        self.pair_index = np.zeros((n, len(obst_ids)), dtype=int)
        for i, li in enumerate(link_ids):
            for k, oi in enumerate(obst_ids):
                self.pair_index[i, k] = len(gm.collisionPairs)
                gm.addCollisionPair(pin.CollisionPair(li, oi))
        self.geometry_model = gm
        self._data = robot.model.createData()
        self._gdata = pin.GeometryData(gm)
        self._pool = pin.GeometryPool(robot.model, gm, self.num_threads) if obst_ids else None

    @property
    def n_obstacles(self) -> int:
        """Number of obstacles."""
        return len(self.obstacles)

    def collides(self, q: np.ndarray) -> np.ndarray:
        """Whether any link touches any obstacle, per configuration.

        Args:
            q: ``(..., n)`` joint angles [rad].

        Returns:
            ``(...)`` booleans.
        """
        q = np.asarray(q, dtype=float)
        shape = q.shape[:-1]
        if self._pool is None:
            return np.zeros(shape, dtype=bool)
        Q = np.ascontiguousarray(q.reshape(-1, self.robot.nq).T)
        if Q.shape[1] == 0:
            return np.zeros(shape, dtype=bool)
        res = pin.computeCollisionsInParallel(self.num_threads, self._pool, Q, True)
        return np.asarray(res, dtype=bool).reshape(shape)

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
        for s, qs in enumerate(flat):
            pin.computeDistances(model, data, gm, gd, qs)
            d = np.fromiter((r.min_distance for r in gd.distanceResults), float, len(order))
            out[s] = d[order]
        return out.reshape(q.shape[:-1] + (n, m))
