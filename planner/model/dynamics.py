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

#: How far [rad, rad/s, rad/s²] :meth:`Dynamics.torque_rates`' central
#: difference moves q, q̇ and q̈: truncation and rounding both near 1e-10 of
#: the rate.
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

        dτ/dt = ∂τ/∂q q̇ + ∂τ/∂q̇ q̈ + M(q) q⃛: the derivative of τ along the
        curve c(h) = (q + h q̇ + h² q̈ / 2 + h³ q⃛ / 6, q̇ + h q̈ + h² q⃛ / 2,
        q̈ + h q⃛), whose tangent at h = 0 is (q̇, q̈, q⃛), by a central
        difference of RNEA at c(h) and c(-h), two states a sample in one
        batched call (:meth:`torque_sets`).  The step h moves q, q̇ and q̈ by
        at most about :data:`RATE_STEP`: truncation (h²) and rounding (1e-16
        τ / h) near 1e-10 of the rate, 1e-9 N·m/s where the rate is small beside
        the gravity torque (tests/test_smoothness.py holds it to
        Pinocchio's analytic ``computeRNEADerivatives``).

        Revolute and prismatic joints only (q and q̇ of the same size).
        """
        return self._rates(q, qd, qdd, qddd, False)[0]

    def torque_rate_parts(
        self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, qddd: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """dτ/dt [N·m/s] (:meth:`torque_rates`) and its gravity part dG/dt = ∂G/∂q q̇.

        A motion run s times slower has dτ/dt = (dτ/dt - dG/dt) / s³ + (dG/dt) / s
        at the same path points (the inertial torque scales as 1 / s², and
        time runs s times slower): what the search's time-scaling repair needs.
        dG/dt by the same central difference along q̇ (two more RNEA states, in
        the same batched call).
        """
        rate, gravity_rate = self._rates(q, qd, qdd, qddd, True)
        assert gravity_rate is not None
        return rate, gravity_rate

    def _rates(
        self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, qddd: np.ndarray, split: bool
    ) -> tuple[np.ndarray, np.ndarray | None]:
        q = np.asarray(q, dtype=float)
        qd = np.asarray(qd, dtype=float)
        qdd = np.asarray(qdd, dtype=float)
        qddd = np.asarray(qddd, dtype=float)
        # the step: each of q, q̇, q̈ moves by at most about RATE_STEP [rad, rad/s, rad/s²]
        pace = np.maximum(
            np.abs(qd).max(axis=-1, keepdims=True),
            np.maximum(
                np.sqrt(np.abs(qdd).max(axis=-1, keepdims=True)),
                np.cbrt(np.abs(qddd).max(axis=-1, keepdims=True)),
            ),
        )
        moving = pace > 0.0
        h = np.where(moving, RATE_STEP / np.where(moving, pace, 1.0), 0.0)
        ahead = (
            q + h * (qd + h * (qdd / 2 + h * qddd / 6)),
            qd + h * (qdd + h * qddd / 2),
            qdd + h * qddd,
        )
        behind = (
            q - h * (qd - h * (qdd / 2 - h * qddd / 6)),
            qd - h * (qdd - h * qddd / 2),
            qdd - h * qddd,
        )
        states = [ahead, behind]
        if split:
            zero = np.zeros_like(q)
            states += [(ahead[0], zero, zero), (behind[0], zero, zero)]
        out = self.torque_sets(*states)
        with np.errstate(invalid="ignore", divide="ignore"):
            rate = np.where(moving, (out[0] - out[1]) / (2.0 * h), 0.0)
            g_rate = np.where(moving, (out[2] - out[3]) / (2.0 * h), 0.0) if split else None
        return rate, g_rate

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
