"""Closed-form inverse dynamics of planar arms: the specialization of RNEA.

:class:`PlanarDynamics` is the physics of :class:`planner.model.dynamics.Dynamics`
(Pinocchio's RNEA) in closed form for planar arms, compiled
(:mod:`planner.planar.kernels`); it agrees with RNEA to rounding
(tests/test_dynamics.py).  The search uses it where a prediction is enough:
gravity torques for the time-scaling repair, and the coarse screening of
children (:mod:`planner.search.evaluator`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from planner.lazy import lazy_import
from planner.model.kinematics import planar_chain
from planner.model.robot import Robot

if TYPE_CHECKING:
    from planner.planar import kernels
else:
    kernels = lazy_import("planner.planar.kernels")

__all__ = ["PlanarDynamics"]


class PlanarDynamics:
    """Closed-form inverse dynamics of a planar arm, compiled, for whole batches.

    With gravity along the paper's -y and every joint turning about the plane
    normal, gravity is G_i = g sum_{k >= i} m_k (x_k - x_i) (x_k the
    paper-plane x of body k's centre of mass, x_i that of joint i: V = g sum
    m_k y_k and a counter-clockwise turn dq_i moves y_k by (x_k - x_i) dq_i),
    and the full torques come from a planar Newton-Euler recursion
    (:func:`planner.planar.kernels.planar_torques_into`).  Masses, centres of mass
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
        kernels.planar_gravity_into(flat, planar_chain(self.robot), self.body, out)
        return out.reshape(q.shape)

    def torques(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """``(..., n)`` joint torques [N·m] for states of shape ``(..., n)``."""
        q = np.asarray(q, dtype=float)
        shape = (-1, 1, q.shape[-1])
        Q, V, A = (
            np.ascontiguousarray(np.asarray(x, dtype=float).reshape(shape)) for x in (q, qd, qdd)
        )
        out = np.empty(Q.shape)
        kernels.planar_torques_into(Q, V, A, planar_chain(self.robot), self.body, out)
        return out.reshape(q.shape)
