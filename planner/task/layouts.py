"""Random obstacle layouts for planar scenarios: studies, benches and property tests.

:func:`random_circles` replaces a planar scenario's obstacles by circles drawn
uniformly in the disc the arm can reach, keeping only layouts the planner
accepts (the start configuration clear, the goal outside every obstacle grown
by the link radius): each draw is checked by building the problem, so the
rule is the planner's own.
"""

from __future__ import annotations

import math

import numpy as np

from planner.exceptions import ScenarioError, UnreachableError
from planner.task.problem import build_problem, load_robot
from planner.task.scenario import Obstacle, Scenario

__all__ = ["random_circles"]


def random_circles(
    scenario: Scenario,
    rng: np.random.Generator,
    count: int,
    radius: tuple[float, float] = (0.1, 0.3),
    tries: int = 1000,
) -> Scenario:
    """A copy of a planar scenario with ``count`` random circular obstacles.

    Centres are uniform over the disc of the arm's reach (the sum of its link
    lengths) around joint 1; radii uniform in ``radius`` [m].  A draw the
    planner rejects (the start collides, the goal lies in an obstacle) is
    drawn again.

    Args:
        scenario: A planar scenario (its obstacles are replaced).
        rng: The random generator.
        count: Number of circles, >= 1.
        radius: ``(lowest, highest)`` radius [m], 0 < lowest <= highest.
        tries: Draws before giving up.

    Returns:
        The scenario with the new obstacles.

    Raises:
        ValueError: A bad argument, a spatial scenario, or no accepted layout
            in ``tries`` draws.
    """
    if scenario.spatial:
        raise ValueError("random_circles needs a planar scenario")
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise ValueError(f"count must be an integer >= 1, got {count!r}")
    lo, hi = (float(v) for v in radius)
    if not (0 < lo <= hi and math.isfinite(hi)):
        raise ValueError(
            f"radius must be (lowest, highest) with 0 < lowest <= highest, got {radius}"
        )
    robot = load_robot(scenario)
    reach = float(np.sum(robot.link_lengths))
    for _ in range(tries):
        r = reach * np.sqrt(rng.uniform(0.0, 1.0, count))
        a = rng.uniform(-math.pi, math.pi, count)
        radii = rng.uniform(lo, hi, count)
        obstacles = tuple(
            Obstacle(center=(float(x), float(y)), radius=float(rr))
            for x, y, rr in zip(r * np.cos(a), r * np.sin(a), radii, strict=True)
        )
        candidate = scenario.replace(obstacles=obstacles)
        try:
            build_problem(candidate)
        except (ScenarioError, UnreachableError):
            continue
        return candidate
    raise ValueError(f"no layout of {count} circles was accepted in {tries} draws")
