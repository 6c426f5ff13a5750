"""Analytic link-obstacle clearances of planar arms.

For a planar arm (:attr:`planner.model.robot.Robot.planar`) every link capsule lies
in the paper's plane and every obstacle is a cylinder across that plane, so
the Coal distance between link i and obstacle k is the plane distance from
the obstacle's centre to the link's segment, minus the obstacle's radius and
the capsule radius.  Computed in closed form for whole batches of samples, it
agrees with Coal to ~1e-6 m (tests/test_optimizers.py) at a fraction of the
cost, and, unlike a collision query, it says how deep a contact is and how
close a near miss comes.

The search of :mod:`planner.search` uses it for its violation measures
and clearance margins, and to send only near-contact samples to Coal;
:func:`planner.task.objective.indices` uses it for the depth of contacts.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from planner.lazy import lazy_import
from planner.task.problem import Problem

if TYPE_CHECKING:
    from planner.planar import kernels
else:
    kernels = lazy_import("planner.planar.kernels")

__all__ = ["PlanarClearance"]


class PlanarClearance:
    """Closed-form capsule-cylinder clearances of a planar arm.

    Args:
        problem: A built problem whose robot is planar.

    Raises:
        ValueError: The robot is not planar.
    """

    def __init__(self, problem: Problem) -> None:
        if not problem.robot.planar:
            raise ValueError("analytic clearances need a planar arm")
        obstacles = problem.collision.obstacles
        centers = np.array([o.center for o in obstacles], dtype=float).reshape(-1, 2)
        self._cx = centers[:, 0]
        self._cy = centers[:, 1]
        self._reach = np.array([o.radius for o in obstacles], dtype=float)
        radius = problem.collision.analytic_capsules
        if radius is None:
            raise ValueError("analytic clearances need every link to be one capsule on its axis")
        self._reach = self._reach + radius
        lengths = np.asarray(problem.robot.link_lengths, dtype=float)
        self._inv_len2 = (1.0 / np.maximum(lengths, 1e-300) ** 2)[:, None]
        self.n_obstacles = len(obstacles)
        #: ``(cx, cy, reach, inv_len2)``: what the kernels take
        self.arrays = (
            np.ascontiguousarray(self._cx),
            np.ascontiguousarray(self._cy),
            np.ascontiguousarray(self._reach),
            np.ascontiguousarray(self._inv_len2[:, 0]),
        )

    def pairs(self, points_xy: np.ndarray, links: int | None = None) -> np.ndarray:
        """Signed clearance of every link to every obstacle [m].

        Args:
            points_xy: ``(..., n + 1, 2)`` joint origins and end effector in the
                paper plane [m] (:func:`planner.model.kinematics.point_positions_xy`).
            links: Only the first ``links`` links (default: all n).

        Returns:
            ``(..., n, K)`` distances (``links`` rows); negative values are
            penetration depths.
        """
        m = self._inv_len2.shape[0] if links is None else links
        ax = points_xy[..., :m, 0, None]
        ay = points_xy[..., :m, 1, None]
        ux = points_xy[..., 1 : m + 1, 0, None] - ax
        uy = points_xy[..., 1 : m + 1, 1, None] - ay
        return self._clearance(ax, ay, ux, uy, self._inv_len2[:m])

    def segment(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Signed clearance of capsules of the links' radius on segments ``a`` to ``b`` [m].

        Args:
            a: ``(..., 2)`` one end of each segment in the paper plane [m].
            b: ``(..., 2)`` the other end [m].

        Returns:
            ``(..., K)`` distances to every obstacle; negative values are
            penetration depths.
        """
        ax, ay = a[..., 0, None], a[..., 1, None]
        ux, uy = b[..., 0, None] - ax, b[..., 1, None] - ay
        inv = 1.0 / np.maximum(ux * ux + uy * uy, 1e-300)
        return self._clearance(ax, ay, ux, uy, inv)

    def _clearance(
        self, ax: np.ndarray, ay: np.ndarray, ux: np.ndarray, uy: np.ndarray, inv: np.ndarray
    ) -> np.ndarray:
        """Segments from (ax, ay) along (ux, uy), ``inv`` = 1 / |u|^2: distance less the radii."""
        dx = self._cx - ax
        dy = self._cy - ay
        t = (dx * ux + dy * uy) * inv
        np.clip(t, 0.0, 1.0, out=t)
        dx -= t * ux
        dy -= t * uy
        return np.sqrt(dx * dx + dy * dy) - self._reach

    def links(self, points_xy: np.ndarray) -> np.ndarray:
        """Clearance of every link to its nearest obstacle, ``(..., n)`` [m] (inf if none).

        The same distances as :meth:`pairs`, reduced over the obstacles
        (:func:`planner.planar.kernels.link_clearances_into`).
        """
        pts = np.asarray(points_xy, dtype=float)
        n = pts.shape[-2] - 1
        flat = np.ascontiguousarray(pts.reshape(-1, 1, n + 1, 2))
        out = np.empty((flat.shape[0], 1, n))
        kernels.link_clearances_into(flat, self.arrays, out)
        return out.reshape(pts.shape[:-2] + (n,))
