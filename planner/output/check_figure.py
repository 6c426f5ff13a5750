"""The figure of a feasibility check: the certificate, drawn where it lives.

* A first-joint certificate (:class:`planner.task.feasibility.ArcCertificate`)
  is a set of joint-1 angles.  For a planar arm they are drawn over the
  workspace, as sectors of the circle link 1 sweeps about joint 1: red where
  link 1 is proven to hit an obstacle, green the start's stretch between the
  two walls, blue the angles from which the rest of the arm could reach the
  goal.  A spatial arm gets the same sectors on a dial of joint 1's angle.
* A prefix certificate (:class:`planner.task.feasibility.PrefixCertificate`)
  is a grid of joint angles: blocked cells dark, the start's region green
  (for k = 3, seen along joint 3: a cell is blocked when every joint-3 angle
  is, in the region when one is).
* A statics certificate is one number; its figure shows the arm's task (the
  start, the goal, the obstacles) and the certificate's sentence.

Angles are drawn in degrees; lengths in metres, in the paper plane (x, y).
"""

from __future__ import annotations

import math
import textwrap
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from planner.model.kinematics import point_positions_xy
from planner.output.figures import _draw_arm, _new_figure, _save_atomic
from planner.task.feasibility import (
    ArcCertificate,
    Feasibility,
    GoalCertificate,
    PrefixCertificate,
)
from planner.task.problem import Problem

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["check_figure", "write_check_figure"]

_BLOCKED = "#c0392b"
_STRETCH = "#27ae60"
_GOAL = "#2e86c1"


def _sectors(
    ax: Axes,
    arcs: np.ndarray,
    offset: float,
    r0: float,
    r1: float,
    center: tuple[float, float] = (0.0, 0.0),
    **look: Any,
) -> None:
    """Annular sectors about ``center`` of angles ``arcs`` [rad], turned by ``offset`` [rad]."""
    from matplotlib.patches import Wedge

    for a, b in np.asarray(arcs, dtype=float).reshape(-1, 2):
        if b - a >= 2 * math.pi:
            a, b = 0.0, 2 * math.pi
        t0, t1 = math.degrees(a + offset), math.degrees(b + offset)
        ax.add_patch(Wedge(center, r1, t0, t1, width=r1 - r0, **look))


def _runs(mask: np.ndarray) -> np.ndarray:
    """``(R, 2)`` angles [rad] of the runs of True cells of a 1-D grid over [-pi, pi)."""
    width = 2 * math.pi / len(mask)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    return (-math.pi + edges.reshape(-1, 2) * width).astype(float)


def _angle_grid(ax: Axes, image: np.ndarray, colours: list[str]) -> None:
    """A grid of two angles over [-180, 180) deg, cell value i drawn in ``colours[i]``."""
    from matplotlib.colors import ListedColormap

    ax.imshow(
        image.T,
        origin="lower",
        extent=(-180, 180, -180, 180),
        cmap=ListedColormap(colours),
        vmin=0,
        vmax=len(colours) - 1,
        interpolation="nearest",
    )
    ax.set_xticks(range(-180, 181, 90))
    ax.set_yticks(range(-180, 181, 90))


def _goal_panel(ax: Axes, problem: Problem, c: GoalCertificate) -> None:
    """The goal certificate: the last link's directions about the goal, or the grid of two."""
    from matplotlib.patches import Patch

    if c.k == 1:
        _workspace(ax, problem)
        goal = (float(problem.goal[0]), float(problem.goal[1]))
        r1 = float(problem.robot.link_lengths[-1])
        # a direction psi of the last link puts its base end at goal - r1 (cos psi, sin psi)
        look: dict[str, Any] = {"alpha": 0.3, "lw": 0, "zorder": 1, "center": goal}
        _sectors(ax, _runs(c.blocked), math.pi, 0.0, r1, fc=_BLOCKED, **look)
        _sectors(ax, _runs(c.reachable), math.pi, 0.85 * r1, r1, fc=_GOAL, **look)
        handles = [
            Patch(fc=_BLOCKED, alpha=0.5, label="last link: hits an obstacle"),
            Patch(fc=_GOAL, alpha=0.5, label="last link: the rest of the arm reaches"),
        ]
        h, _ = ax.get_legend_handles_labels()
        ax.legend(handles=h + handles, loc="upper right", fontsize=7, framealpha=0.9)
        return

    blocked2 = np.asarray(c.blocked.all(axis=tuple(range(2, c.k))))
    reach2 = np.asarray(c.reachable.any(axis=tuple(range(2, c.k))))
    image = np.where(reach2, 2, 0) + np.where(blocked2, 1, 0)
    _angle_grid(ax, image, ["white", "0.75", _GOAL, "0.35"])
    n = problem.robot.nq
    ax.set_xlabel(f"direction of link {n} [deg]")
    ax.set_ylabel(f"direction of link {n - 1} [deg]")
    handles = [
        Patch(fc="0.35", label="reachable, and blocked: a link hits an obstacle"),
        Patch(fc=_GOAL, label="reachable and free (none: the proof)"),
        Patch(fc="0.75", label="blocked, out of reach"),
    ]
    ax.legend(handles=handles, loc="upper right", fontsize=7, framealpha=0.9)


def _workspace(ax: Axes, problem: Problem) -> None:
    """Obstacles, the arm at the start and the goal, in the paper plane."""
    from matplotlib.patches import Circle

    for k, ob in enumerate(problem.scenario.obstacles):
        assert ob.center is not None and ob.radius is not None
        center = (float(ob.center[0]), float(ob.center[1]))
        ax.add_patch(Circle(center, ob.radius, fc="0.55", ec="0.25", lw=1.0, zorder=2))
        ax.annotate(
            f"O{k + 1}", center, ha="center", va="center", fontsize=7, color="white", zorder=3
        )
    pts = point_positions_xy(problem.robot, problem.q_start)
    _draw_arm(ax, pts, "black", 2.0, 1.0, 4.0, label="start")
    goal = np.asarray(problem.goal, dtype=float)
    ax.plot(*goal, marker="*", ms=14, color="gold", mec="black", zorder=5, ls="none", label="goal")
    reach = float(problem.robot.link_lengths.sum()) * 1.05
    ax.set_xlim(-reach, reach)
    ax.set_ylim(-reach, reach)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def _arc_panel(ax: Axes, problem: Problem, c: ArcCertificate) -> None:
    """The first-joint certificate: sectors over the workspace, or on a dial."""
    from matplotlib.patches import Patch

    stretch = np.array([[c.below.edge, c.above.edge]])
    if problem.spatial:
        offset, r0, r1 = 0.0, 0.7, 1.0
        ax.set_xlim(-1.1, 1.1)
        ax.set_ylim(-1.1, 1.1)
        ax.set_aspect("equal")
        ax.axis("off")
        t = c.start
        ax.plot([0, math.cos(t)], [0, math.sin(t)], color="black", lw=2, label="start angle")
    else:
        _workspace(ax, problem)
        q0 = np.zeros(problem.robot.nq)
        pts = point_positions_xy(problem.robot, q0)
        d = pts[1] - pts[0]
        offset = math.atan2(d[1], d[0])  # direction of link 1 at joint 1's zero
        r1 = float(problem.robot.link_lengths[0])
        r0 = 0.0
    look: dict[str, Any] = {"alpha": 0.28, "lw": 0, "zorder": 1}
    _sectors(ax, stretch, offset, r0, r1, fc=_STRETCH, **look)
    _sectors(ax, c.blocked, offset, r0, r1, fc=_BLOCKED, **look)
    _sectors(ax, c.goal_arcs, offset, r0 + 0.6 * (r1 - r0), r1, fc=_GOAL, **look)
    handles = [
        Patch(fc=_BLOCKED, alpha=0.5, label="joint 1: link 1 hits an obstacle"),
        Patch(fc=_STRETCH, alpha=0.5, label="joint 1: the start's stretch"),
        Patch(fc=_GOAL, alpha=0.5, label="joint 1: the goal reachable"),
    ]
    h, _ = ax.get_legend_handles_labels()
    ax.legend(handles=h + handles, loc="upper right", fontsize=7, framealpha=0.9)


def _prefix_panel(ax: Axes, c: PrefixCertificate) -> None:
    """The prefix certificate's grid of joints 1 and 2 (along joint 3 for k = 3)."""
    from matplotlib.patches import Patch

    blocked, region = c.blocked, c.region
    if c.k > 2:
        blocked = np.asarray(blocked.all(axis=tuple(range(2, c.k))))
        region = np.asarray(region.any(axis=tuple(range(2, c.k))))
    image = np.where(region, 2, np.where(blocked, 1, 0))
    _angle_grid(ax, image, ["white", "0.35", _STRETCH])
    ax.plot(*np.degrees(c.start[:2]), marker="o", color="black", ms=6, ls="none")
    ax.set_xlabel("joint 1 [deg]")
    ax.set_ylabel("joint 2 [deg]")
    handles = [
        Patch(fc="0.35", label="blocked: every configuration collides"),
        Patch(fc=_STRETCH, label="the start's region (no goal in reach)"),
        Patch(fc="white", ec="0.6", label="free or undecided"),
    ]
    ax.plot([], [], marker="o", color="black", ls="none", label="start")
    h, _ = ax.get_legend_handles_labels()
    ax.legend(handles=handles + h, loc="upper right", fontsize=7, framealpha=0.9)


def check_figure(problem: Problem, feasibility: Feasibility) -> Figure:
    """The figure of a check's answer (see the module docstring).

    Args:
        problem: The built problem that was checked.
        feasibility: :func:`planner.task.feasibility.check`'s answer.

    Returns:
        A matplotlib figure on its own Agg canvas.
    """
    c = feasibility.certificate
    fig, ax = _new_figure((7.6, 7.0))
    if isinstance(c, ArcCertificate):
        _arc_panel(ax, problem, c)
    elif isinstance(c, PrefixCertificate):
        _prefix_panel(ax, c)
    elif isinstance(c, GoalCertificate):
        _goal_panel(ax, problem, c)
    elif not problem.spatial:
        _workspace(ax, problem)
        ax.legend(loc="upper right", fontsize=7)
    else:
        ax.axis("off")
    words = "\n".join(textwrap.wrap(feasibility.words(), 95))
    fig.suptitle(f"Feasibility check: {feasibility.status}", fontsize=11, y=0.985)
    fig.text(0.5, 0.015, words, ha="center", va="bottom", fontsize=7.5)
    fig.subplots_adjust(left=0.1, right=0.97, top=0.93, bottom=0.17)
    return fig


def write_check_figure(problem: Problem, feasibility: Feasibility, path: str | Path) -> Path:
    """Draw :func:`check_figure` and write it as PNG, atomically.

    Returns:
        The path written.
    """
    path = Path(path)
    _save_atomic(check_figure(problem, feasibility), path)
    return path
