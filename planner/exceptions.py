"""Errors raised by the planner.

Every error the package raises on purpose derives from :class:`PlannerError`,
and carries the data a caller needs to act on it (the key, the value, the
joint, the obstacle) as attributes, besides a one-line message.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from difflib import get_close_matches

import numpy as np

__all__ = [
    "BackendError",
    "FrameNotFound",
    "GeneError",
    "ModelError",
    "OutputError",
    "PlannerError",
    "ResultError",
    "ScenarioError",
    "UnreachableError",
    "ViewerError",
]


class PlannerError(Exception):
    """Base class of every error raised on purpose by :mod:`planner`."""


class ScenarioError(PlannerError, ValueError):
    """A scenario key is unknown, missing, of the wrong type or out of range.

    Attributes:
        key: Dotted path of the offending key, e.g. ``"ga.population"``.
        value: The value found there (``None`` when the key is missing).
        reason: What is wrong with it.
        suggestion: Closest valid key, for an unknown key.
    """

    def __init__(
        self,
        key: str,
        reason: str,
        value: object = None,
        valid: Iterable[str] | None = None,
    ) -> None:
        self.key = key
        self.value = value
        self.reason = reason
        self.suggestion: str | None = None
        if valid is not None:
            leaf = key.rsplit(".", 1)[-1]
            close = get_close_matches(leaf, list(valid), n=1)
            self.suggestion = close[0] if close else None
        message = f"scenario key '{key}': {reason}"
        if self.suggestion:
            message += f" (did you mean '{self.suggestion}'?)"
        super().__init__(message)


class ModelError(PlannerError, ValueError):
    """A robot model (URDF) is missing, malformed or unsuitable for the planner.

    Attributes:
        path: The URDF path (or reference) involved.
        reason: What is wrong with it.
    """

    def __init__(self, path: str, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(f"robot model '{path}': {reason}")


class FrameNotFound(ModelError):
    """A frame named in a scenario does not exist in the robot model.

    Attributes:
        name: The frame asked for.
        frames: The names of the frames that do exist.
    """

    def __init__(self, path: str, name: str, frames: Sequence[str]) -> None:
        self.name = name
        self.frames = list(frames)
        super().__init__(path, f"no frame '{name}'; frames are: {', '.join(self.frames)}")


class UnreachableError(PlannerError, ValueError):
    """A Cartesian target cannot be reached by the arm.

    Attributes:
        what: Which target (``"start"``, ``"goal"``, ...).
        point: The wrist point P that inverse kinematics had to reach [m].
        distance: Distance of P from the base [m].
        reach: The annulus ``(inner, outer)`` that the first two links reach [m].
    """

    def __init__(
        self,
        what: str,
        point: Sequence[float] | np.ndarray,
        distance: float,
        reach: tuple[float, float],
    ) -> None:
        self.what = what
        self.point = tuple(float(x) for x in point)
        self.distance = float(distance)
        self.reach = reach
        super().__init__(
            f"{what} is out of reach: wrist point ({self.point[0]:.4g}, "
            f"{self.point[1]:.4g}) m is {self.distance:.4g} m from the base, "
            f"the arm reaches [{reach[0]:.4g}, {reach[1]:.4g}] m"
        )


class GeneError(PlannerError, ValueError):
    """A gene vector has the wrong shape or a non-finite or impossible value.

    Attributes:
        name: The gene's name (or ``None`` for a shape error).
        value: The offending value.
        reason: What is wrong with it.
    """

    def __init__(self, reason: str, name: str | None = None, value: object = None):
        self.name = name
        self.value = value
        self.reason = reason
        where = f"gene '{name}': " if name else "genes: "
        super().__init__(where + reason)


class ResultError(PlannerError, ValueError):
    """A result file cannot be read back.

    Attributes:
        path: The file.
        reason: What is wrong with it.
    """

    def __init__(self, path: str, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(f"result '{path}': {reason}")


class BackendError(PlannerError, ValueError):
    """An unknown evaluation backend, or one that does not apply to the problem.

    Attributes:
        reason: What is wrong, naming the setting or why the backend does not apply.
    """

    def __init__(self, reason: str) -> None:
        self.reason = reason
        super().__init__(f"backend: {reason}")


class OutputError(PlannerError, ValueError):
    """An output path cannot be written (checked before any long work starts).

    Attributes:
        path: The path asked for.
        reason: Why it cannot be written.
    """

    def __init__(self, path: str, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(f"output '{path}': {reason}")


class ViewerError(PlannerError, RuntimeError):
    """The viewer cannot be started or the replay cannot be written.

    Attributes:
        reason: What went wrong.
    """

    def __init__(self, reason: str) -> None:
        self.reason = reason
        super().__init__(f"viewer: {reason}")
