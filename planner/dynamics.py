"""Joint torques: Pinocchio's recursive Newton-Euler algorithm (RNEA), and a planar closed form.

tau = M(q) q'' + C(q, q') q' + G(q)  (paper eq. 10).  :class:`Dynamics` gives
it for whole batches of samples at once through ``pinocchio.rneaInParallel``
and a ``ModelPool``: every torque the planner reports or checks a plan
against comes from there.  :class:`PlanarDynamics` is the same physics in
closed form for planar arms, compiled (:mod:`planner.kernels`), and agrees
with RNEA to rounding (tests/test_dynamics.py); the search uses it where a
prediction is enough: gravity torques for the time-scaling repair, and the
coarse screening of children (:mod:`planner.optimizers.search`).
"""

from __future__ import annotations

import os

import numpy as np
import pinocchio as pin

from .kernels import planar_gravity_into, planar_torques_into
from .kinematics import planar_chain
from .parallel import default_num_threads, threads_here
from .robot import Robot

__all__ = ["Dynamics", "PlanarDynamics"]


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
        self._owner = os.getpid()
        self._data = robot.model.createData()

    def torques(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Joint torques [N·m] for arrays of shape ``(..., n)`` [rad, rad/s, rad/s^2]."""
        q = np.asarray(q, dtype=float)
        n = self.robot.nq
        shape = q.shape
        # (n, N) column-major views of the row-major samples: Eigen's own
        # layout, so eigenpy copies nothing (a copy only where they are not)
        Q = np.asfortranarray(q.reshape(-1, n).T)
        V = np.asfortranarray(np.asarray(qd, dtype=float).reshape(-1, n).T)
        A = np.asfortranarray(np.asarray(qdd, dtype=float).reshape(-1, n).T)
        if Q.shape[1] == 0:
            return np.zeros(shape)
        tau = pin.rneaInParallel(threads_here(self.num_threads, self._owner), self._pool, Q, V, A)
        return np.asarray(tau).T.reshape(shape)

    def torque(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Joint torques [N·m] of a single state by ``pinocchio.rnea``."""
        return np.array(pin.rnea(self.robot.model, self._data, q, qd, qdd))

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Gravity torques G(q) [N·m] of a single configuration."""
        return np.array(pin.computeGeneralizedGravity(self.robot.model, self._data, q))


class PlanarDynamics:
    """Closed-form inverse dynamics of a planar arm, compiled, for whole batches.

    With gravity along the paper's -y and every joint turning about the plane
    normal, gravity is G_i = g sum_{k >= i} m_k (x_k - x_i) (x_k the
    paper-plane x of body k's centre of mass, x_i that of joint i: V = g sum
    m_k y_k and a counter-clockwise turn dq_i moves y_k by (x_k - x_i) dq_i),
    and the full torques come from a planar Newton-Euler recursion
    (:func:`planner.kernels.planar_torques_into`).  Masses, centres of mass
    and the rotational inertias about the plane normal come from the
    Pinocchio model.

    Args:
        robot: A planar robot whose model's gravity lies along model -Z.

    Raises:
        ValueError: The robot is not planar or gravity is not along -Z.
    """

    def __init__(self, robot: Robot) -> None:
        g = np.asarray(robot.model.gravity.linear, dtype=float)
        if not robot.planar or abs(g[0]) > 0 or abs(g[1]) > 0 or not g[2] < 0:
            raise ValueError("closed-form dynamics needs a planar arm with gravity along -Z")
        self.robot = robot
        model = robot.model
        bodies = range(1, model.njoints)
        mass = np.array([model.inertias[j].mass for j in bodies])
        lever_re = np.array([model.inertias[j].lever[0] for j in bodies])
        lever_im = np.array([model.inertias[j].lever[2] for j in bodies])
        inertia = np.array([model.inertias[j].inertia[1, 1] for j in bodies])
        #: ``(mass, lever_re, lever_im, inertia, g)``: what the kernels take
        self.body = (mass, lever_re, lever_im, inertia, float(-g[2]))

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """``(..., n)`` gravity torques [N·m] at configurations ``(..., n)`` [rad]."""
        q = np.asarray(q, dtype=float)
        flat = np.ascontiguousarray(q.reshape(-1, 1, q.shape[-1]))
        out = np.empty(flat.shape)
        planar_gravity_into(flat, planar_chain(self.robot), self.body, out)
        return out.reshape(q.shape)

    def torques(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """``(..., n)`` joint torques [N·m] for states of shape ``(..., n)``."""
        q = np.asarray(q, dtype=float)
        shape = (-1, 1, q.shape[-1])
        Q, V, A = (
            np.ascontiguousarray(np.asarray(x, dtype=float).reshape(shape)) for x in (q, qd, qdd)
        )
        out = np.empty(Q.shape)
        planar_torques_into(Q, V, A, planar_chain(self.robot), self.body, out)
        return out.reshape(q.shape)
