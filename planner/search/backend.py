"""Which evaluation backend the search runs on: ``planar`` or ``general``.

The search evaluator (:class:`planner.search.evaluator.SearchEvaluator`) has
one general path, for every arm the package accepts (Pinocchio's RNEA,
Coal's collision and distance queries after a compiled broad phase,
:mod:`planner.model.distance`), and a specialization of it for planar arms
among circles (:mod:`planner.planar`: closed-form planar kinematics,
capsule-circle clearances and dynamics, compiled).  Both give the same
exact evaluation (tests/test_backends.py); the planar one is about
three times faster (scripts/bench.py: 2.8x).

The backend is chosen by, in this order:

1. the environment variable ``PLANNER_BACKEND``, when set;
2. :attr:`planner.search.evaluator.SearchSettings.backend`;

each one of ``auto`` (the default), ``planar`` or ``general``.  ``auto`` is
``planar`` where the planar fast path applies (:func:`planar_unavailable`),
else ``general``; ``planar`` where it does not apply is a
:class:`~planner.exceptions.BackendError` (a ValueError) saying why.
"""

from __future__ import annotations

import os

from planner.exceptions import BackendError
from planner.task.problem import Problem

__all__ = ["BACKENDS", "ENV_VAR", "planar_unavailable", "requested_backend", "select_backend"]

#: The environment variable that chooses the backend (it wins over the settings).
ENV_VAR = "PLANNER_BACKEND"
#: Valid backend names.
BACKENDS = ("auto", "planar", "general")


def check_backend(value: str, where: str) -> str:
    """``value`` if it names a backend, else a BackendError naming ``where``."""
    if value not in BACKENDS:
        valid = ", ".join(repr(b) for b in BACKENDS)
        raise BackendError(f"{where} must be one of {valid}, got {value!r}")
    return value


def requested_backend(setting: str = "auto") -> str:
    """The backend asked for: ``PLANNER_BACKEND`` if set (and not empty), else ``setting``."""
    env = os.environ.get(ENV_VAR, "").strip()
    if env:
        return check_backend(env.lower(), ENV_VAR)
    return check_backend(setting, "SearchSettings.backend")


def planar_unavailable(problem: Problem) -> str | None:
    """Why the planar fast path does not apply to ``problem``, or None if it does.

    It needs a planar arm (:attr:`planner.model.robot.Robot.planar`), at least
    one obstacle (every obstacle is a circle, a cylinder across the plane), and
    the collision model's links the analytic capsules
    (:attr:`planner.model.collision.CollisionModel.analytic_capsules`).  (Without the
    closed-form dynamics, gravity not along -y, the planar path takes the
    repair's gravity from RNEA.)
    """
    robot, collision = problem.robot, problem.collision
    if problem.spatial:
        return "the task is spatial (a goal in space among solids)"
    if not robot.planar:
        return (
            "the arm is not planar (every joint about the plane normal, every link in the plane)"
        )
    if collision.n_obstacles == 0:
        return "there are no obstacles"
    if collision.analytic_capsules is None:
        return "the collision model's links are not the analytic capsules"
    return None


def select_backend(problem: Problem, setting: str = "auto") -> str:
    """``"planar"`` or ``"general"`` for ``problem`` (module docstring).

    Raises:
        BackendError: An unknown backend name, or ``planar`` where it does not
            apply (the message says why).
    """
    want = requested_backend(setting)
    why = planar_unavailable(problem)
    if want == "planar" and why is not None:
        raise BackendError(f"the planar backend does not apply: {why}; use 'general' or 'auto'")
    if want == "auto":
        return "planar" if why is None else "general"
    return want
