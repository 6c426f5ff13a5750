"""Joint torques by Pinocchio's recursive Newton-Euler algorithm (RNEA).

tau = M(q) q'' + C(q, q') q' + G(q)  (paper eq. 10), for whole batches of
samples at once through ``pinocchio.rneaInParallel`` and a ``ModelPool``.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .parallel import default_num_threads
from .robot import Robot

__all__ = ["Dynamics"]


class Dynamics:
    """Batched inverse dynamics of one robot.

    Args:
        robot: The robot.
        num_threads: OpenMP threads (default: :func:`default_num_threads`).
    """

    def __init__(self, robot: Robot, num_threads: int | None = None) -> None:
        self.robot = robot
        self.num_threads = num_threads or default_num_threads()
        self._pool = pin.ModelPool(robot.model, self.num_threads)
        self._data = robot.model.createData()

    def torques(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Joint torques [N·m] for arrays of shape ``(..., n)`` [rad, rad/s, rad/s^2]."""
        q = np.asarray(q, dtype=float)
        n = self.robot.nq
        shape = q.shape
        Q = np.ascontiguousarray(q.reshape(-1, n).T)
        V = np.ascontiguousarray(np.asarray(qd, dtype=float).reshape(-1, n).T)
        A = np.ascontiguousarray(np.asarray(qdd, dtype=float).reshape(-1, n).T)
        if Q.shape[1] == 0:
            return np.zeros(shape)
        tau = pin.rneaInParallel(self.num_threads, self._pool, Q, V, A)
        return np.asarray(tau).T.reshape(shape)

    def torque(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Joint torques [N·m] of a single state by ``pinocchio.rnea``."""
        return np.array(pin.rnea(self.robot.model, self._data, q, qd, qdd))

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Gravity torques G(q) [N·m] of a single configuration."""
        return np.array(pin.computeGeneralizedGravity(self.robot.model, self._data, q))
