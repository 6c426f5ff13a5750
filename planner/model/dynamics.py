"""Joint torques: Pinocchio's recursive Newton-Euler algorithm (RNEA).

tau = M(q) q'' + C(q, q') q' + G(q)  (paper eq. 10).  :class:`Dynamics` gives
it for whole batches of samples at once through ``pinocchio.rneaInParallel``
and a ``ModelPool``: every torque the planner reports or checks a plan
against comes from there.  :class:`PlanarDynamics` is the same physics in
closed form for planar arms, compiled (:mod:`planner.planar.kernels`), and agrees
with RNEA to rounding (tests/test_dynamics.py); the search uses it where a
prediction is enough: gravity torques for the time-scaling repair, and the
coarse screening of children (:mod:`planner.search.evaluator`).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import pinocchio as pin

from planner.model.robot import Robot
from planner.parallel import default_num_threads, threads_here

__all__ = ["RATE_STEP", "Dynamics", "rnea_function"]

#: Step [rad] of the fastest joint in :meth:`Dynamics.torque_rates`' central
#: difference along q̇: truncation (step² |q̇| ∂³τ) and rounding (1e-16 τ /
#: step) both near 1e-9 of the rate.
RATE_STEP = 1e-5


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

    def torque_sets(
        self, *states: tuple[np.ndarray, np.ndarray, np.ndarray]
    ) -> tuple[np.ndarray, ...]:
        """Torques [N·m] of several ``(q, qd, qdd)`` sets of one shape, in one batched RNEA call.

        The same values as :meth:`torques` of each set (RNEA is per state), for
        one ``rneaInParallel`` call instead of one a set.
        """
        if not states:
            return ()
        q, qd, qdd = (np.stack([np.asarray(s[j], dtype=float) for s in states]) for j in range(3))
        return tuple(self.torques(q, qd, qdd))

    def torque_rates(
        self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, qddd: np.ndarray
    ) -> np.ndarray:
        """dτ/dt [N·m/s] along motions, for arrays of shape ``(..., n)`` [rad, rad/s, ...].

        dτ/dt = ∂τ/∂q q̇ + ∂τ/∂q̇ q̈ + M(q) q⃛, from RNEA at six states a
        sample, in one batched call (:meth:`torque_sets`):

        * M(q) q⃛ = RNEA(q, 0, q⃛) - G(q), exactly;
        * ∂τ/∂q̇ q̈ = (RNEA(q, q̇ + q̈, 0) - RNEA(q, q̇ - q̈, 0)) / 2, exactly:
          the velocity terms are a quadratic form in q̇;
        * ∂τ/∂q q̇ by a central difference along q̇, a step of
          :data:`RATE_STEP` rad for the fastest joint: about 1e-9 relative
          (tests/test_smoothness.py holds it to Pinocchio's analytic
          ``computeRNEADerivatives``).

        Revolute and prismatic joints only (q and q̇ of the same size).
        """
        q = np.asarray(q, dtype=float)
        qd = np.asarray(qd, dtype=float)
        qdd = np.asarray(qdd, dtype=float)
        qddd = np.asarray(qddd, dtype=float)
        zero = np.zeros_like(q)
        speed = np.abs(qd).max(axis=-1, keepdims=True)
        eps = np.where(speed > 0.0, RATE_STEP / np.where(speed > 0.0, speed, 1.0), 0.0)
        plus, minus, faster, slower, jerk, gravity = self.torque_sets(
            (q + eps * qd, qd, qdd),
            (q - eps * qd, qd, qdd),
            (q, qd + qdd, zero),
            (q, qd - qdd, zero),
            (q, zero, qddd),
            (q, zero, zero),
        )
        with np.errstate(invalid="ignore", divide="ignore"):
            by_q = np.where(eps > 0.0, (plus - minus) / (2.0 * eps), 0.0)
        return by_q + 0.5 * (faster - slower) + (jerk - gravity)

    def torque(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Joint torques [N·m] of a single state by ``pinocchio.rnea``."""
        return np.array(pin.rnea(self.robot.model, self._data, q, qd, qdd))

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Gravity torques G(q) [N·m] of a single configuration."""
        return np.array(pin.computeGeneralizedGravity(self.robot.model, self._data, q))


def rnea_function(model: pin.Model) -> Any:
    """``tau = f(q, qd, qdd)`` for one state, by ``pin.rnea`` on its own data [N·m].

    For callers that take an inverse-dynamics function of one state, such as
    toppra's ``JointTorqueConstraint``; batches go through :class:`Dynamics`.
    """
    data = model.createData()

    def inverse_dynamics(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        # pin.rnea returns a view of data.tau: copy before the next call overwrites it
        return np.array(pin.rnea(model, data, q, qd, qdd), dtype=float)

    return inverse_dynamics
