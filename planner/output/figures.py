"""The paper's Figures 6-13 for a plan, as PNG files.

:func:`write_figures` draws, for one :class:`~planner.planning.Plan`:

* ``fig06_path.png``: the end effector's Cartesian path in the paper's (x, y)
  plane with the obstacles (and their outlines grown by the link capsule
  radius, the boundary a link axis must stay outside), arm snapshots along the
  motion, and the start, via point(s), goal and base.  For a spatial plan:
  the path in three orthogonal views side by side (top x-y, front x-z, side
  y-z; equal aspect, one scale), the obstacles as their projections (a
  halfspace shaded below its plane where a view sees it edge-on), the arm's
  skeleton (base, joint origins, end effector) at the start, via point(s)
  and goal, and the start, via, goal and base markers.
* ``fig07_angles.png`` .. ``fig10_torques.png``: joint angles, velocities,
  accelerations and RNEA torques against time, one curve per joint in the
  paper's colours (joint 1 green, joint 2 blue, joint 3 black), the via
  point(s) as red dots, and on the torque figure each joint's +-limit.  For a
  spatial plan the curves carry the robot's joint names, and joints that
  share a torque limit share its pair of lines.
* ``fig11_time.png`` .. ``fig13_path_length.png``: convergence of the best
  individual's travel time, joint distance and path length over the
  generations (generations before the first feasible individual are left out).

Figures 6-10 show the plan's :attr:`~planner.planning.Plan.trajectory`: the
retimed one when ``trajectory.retime`` made it the plan, with its via points
where the retimed motion passes them, sampled as densely as the plan's
verification samples it.

Every figure is a standalone :class:`matplotlib.figure.Figure` on the Agg
canvas (no pyplot state), and every file is written atomically.  Matplotlib is
imported when a figure is first drawn, not with this module.  The axes are
placed once, when the figure is made (:func:`_fit`: what constrained layout
would give, without its layout passes at every draw), and the PNG bytes are
written straight from the canvas (:func:`_png`), not through ``savefig``.
What remains of the time is matplotlib drawing the artists, the text above all.

Example:
    >>> import planner
    >>> from planner.output.figures import write_figures
    >>> p = planner.plan(planner.load_scenario(), seed=0)  # doctest: +SKIP
    >>> write_figures(p, Path("out"))  # doctest: +SKIP
"""

from __future__ import annotations

import math
import os
import signal
import struct
import sys
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from planner.files import write_atomic
from planner.model.collision import obstacle_geometry
from planner.model.kinematics import forward_kinematics, point_positions_xy
from planner.task.problem import Problem, build_problem

if TYPE_CHECKING:  # matplotlib is imported when a figure is drawn, not with this module
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from matplotlib.legend import Legend
    from matplotlib.lines import Line2D

    from planner.planning import Plan
    from planner.task.scenario import Obstacle
    from planner.task.trajectory import TrajectorySamples

__all__ = [
    "DPI",
    "FIGURE_NAMES",
    "convex_hull",
    "figure_names",
    "halfspace_region",
    "joint_colour",
    "obstacle_projection",
    "render_figures",
    "write_figures",
]

#: File names of the eight figures, in the paper's order (Figs 6-13).
FIGURE_NAMES: tuple[str, ...] = (
    "fig06_path.png",
    "fig07_angles.png",
    "fig08_velocities.png",
    "fig09_accelerations.png",
    "fig10_torques.png",
    "fig11_time.png",
    "fig12_joint_distance.png",
    "fig13_path_length.png",
)

#: Resolution of the PNG files [dots per inch].
DPI = 120

#: Joint colours of the paper (joint 1 green, joint 2 blue, joint 3 black);
#: further joints take the remaining colours (never red, kept for via points).
_JOINT_COLOURS = ("tab:green", "tab:blue", "black")
_EXTRA_COLOURS = ("tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
_VIA_COLOUR = "red"
_SIZE = (7.0, 4.8)  # inches
_SNAPSHOTS = 9  # arm configurations drawn in Fig. 6, evenly spaced in time
_PAD = 3 / 72  # space around the axes' decorations and a figure legend [in]
_LIMIT_STYLES: tuple[Any, ...] = ("--", ":", "-.", (0, (6, 2, 1, 2, 1, 2)))  # shared limits
_PNG_LEVEL = 3  # zlib level of the PNG files; 6 would save ~12 % of the bytes for 2x the time


def figure_names() -> tuple[str, ...]:
    """The eight figure file names, in the paper's order (Figs 6-13)."""
    return FIGURE_NAMES


def joint_colour(i: int) -> str:
    """Colour of joint ``i`` (0-based): the paper's for the first three."""
    if i < len(_JOINT_COLOURS):
        return _JOINT_COLOURS[i]
    return _EXTRA_COLOURS[(i - len(_JOINT_COLOURS)) % len(_EXTRA_COLOURS)]


@dataclass(frozen=True)
class _Motion:
    """What the time figures need of a plan, computed once.

    Attributes:
        problem: The built problem.
        dense: The trajectory sampled densely (batch of one).
        tau: ``(N, n)`` RNEA torques at the dense samples [N·m].
        via_times: ``(m,)`` times of the via points [s].
        via: The trajectory at the via times (batch of one).
        via_tau: ``(m, n)`` torques at the via points [N·m].
        ends: ``(m + 2,)`` start, via and final times [s].
        ends_xy: ``(m + 2, n + 1, 2)`` arm points at those times [m].
        xy: ``(N, n + 1, 2)`` arm points at the dense samples [m].
        ends_xyz: Spatial plans: ``(m + 2, n + 2, 3)`` the world origin (the
            base), the joint origins and the end effector at the start, via
            and final times [m]; None for planar plans.
        xyz: Spatial plans: ``(N, n + 2, 3)`` the same at the dense samples.
        note: What the titles add: ``" (retimed)"`` for a retimed plan, else "".
    """

    problem: Problem
    dense: TrajectorySamples
    tau: np.ndarray
    via_times: np.ndarray
    via: TrajectorySamples
    via_tau: np.ndarray
    ends: np.ndarray
    ends_xy: np.ndarray
    xy: np.ndarray
    ends_xyz: np.ndarray | None = None
    xyz: np.ndarray | None = None
    note: str = ""


def _skeleton(problem: Problem, q: np.ndarray) -> np.ndarray:
    """``(..., n + 2, 3)``: the world origin, then :func:`forward_kinematics`'s points."""
    pts = forward_kinematics(problem.robot, q)
    origin = np.zeros(pts.shape[:-2] + (1, 3))
    return np.concatenate([origin, pts], axis=-2)


def _motion(plan: Plan) -> _Motion:
    """The plan's :attr:`~planner.planning.Plan.trajectory` (retimed or not), sampled."""
    problem = build_problem(plan.scenario)
    traj = plan.trajectory
    dense = traj.sample(plan.dense_samples_per_segment)
    tau = problem.dynamics.torques(dense.q[0], dense.qd[0], dense.qdd[0])
    ends = plan.key_times
    via_times = ends[1:-1]
    via = traj.at(via_times)
    via_tau = problem.dynamics.torques(via.q[0], via.qd[0], via.qdd[0])
    q_ends = traj.at(ends).q[0]
    spatial: dict[str, np.ndarray] = {}
    if problem.spatial:
        spatial = {"ends_xyz": _skeleton(problem, q_ends), "xyz": _skeleton(problem, dense.q[0])}
    return _Motion(
        problem=problem,
        dense=dense,
        tau=tau,
        via_times=via_times,
        via=via,
        via_tau=via_tau,
        ends=ends,
        ends_xy=point_positions_xy(problem.robot, q_ends),
        xy=point_positions_xy(problem.robot, dense.q[0]),
        **spatial,
        note=" (retimed)" if plan.retimed else "",
    )


def _new_figure(size: tuple[float, float] = _SIZE) -> tuple[Figure, Axes]:
    """A figure on its own Agg canvas, with one axes; :func:`_fit` places it."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    # layout="none" (which the stubs omit): no layout engine, whatever rcParams say.
    fig = Figure(figsize=size, dpi=DPI, layout="none")  # type: ignore[arg-type]
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot()


def _title(ax: Axes, text: str) -> None:
    """The axes title, at the top of the axes.

    ``y=1.0`` places it where matplotlib's automatic placement does when the
    title clears the y axis's offset text (which :func:`_fit` checks), without
    that placement's costly pass over the y axis at every draw.
    """
    ax.set_title(text, fontsize=10, y=1.0)


def _fit(
    fig: Figure,
    ax: Axes,
    legend: Legend | None = None,
    side: str = "bottom",
) -> None:
    """Place ``ax`` so its labels and the figure ``legend`` fit, as constrained layout would.

    Constrained layout gives each side of the axes its decorations' overhang
    (tick labels, axis label, title, any unclipped artist) plus a pad of 3 pt,
    and a figure legend outside the axes on ``side`` its size plus two pads;
    but it lays the figure out (measuring twice) at every draw, and savefig
    draws twice.  This measures once, at the default position, and places the
    axes for good.  Moving the edges leaves the ticks as they are (at these
    sizes the locators already use their most bins; checked, and measured
    again if not), so the overhangs measured hold.  The axis labels are then
    fixed at their measured distance from the axes, which spares the draw a
    pass over the tick labels; the text sizes measured stay cached in the
    canvas's renderer for the draw.
    """
    from matplotlib.transforms import ScaledTranslation

    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    width, height, dpi = fig.bbox.width, fig.bbox.height, fig.dpi
    pad = _PAD * dpi
    room = {"left": 0.0, "right": 0.0, "bottom": 0.0, "top": 0.0}
    if legend is not None:
        box = legend.get_window_extent(renderer)
        room[side] = (box.width if side in ("left", "right") else box.height) + 2 * pad

    def ticks() -> list[np.ndarray]:
        return [ax.xaxis.get_majorticklocs(), ax.yaxis.get_majorticklocs()]

    for _ in range(2):
        before = ticks()
        tight = ax.get_tightbbox(renderer, for_layout_only=True)
        at = ax.bbox.frozen()  # the active position (after the aspect, if any, is applied)
        if tight is None:  # pragma: no cover - an axes always has a frame
            tight = at
        # Lift the title above the y axis's offset text ("1e3") should the
        # two overlap, as the automatic title placement would.
        lift = 0.0
        offset = ax.yaxis.offsetText
        if offset.get_visible() and offset.get_text():
            ob, tb = offset.get_window_extent(renderer), ax.title.get_window_extent(renderer)
            if ob.overlaps(tb):
                lift = ob.y1 - tb.y0
        x0 = room["left"] + (at.x0 - tight.x0) + pad
        x1 = width - room["right"] - (tight.x1 - at.x1) - pad
        y0 = room["bottom"] + (at.y0 - tight.y0) + pad
        y1 = height - room["top"] - (tight.y1 + lift - at.y1) - pad
        ax.set_position((x0 / width, y0 / height, (x1 - x0) / width, (y1 - y0) / height))
        if lift:
            ax.apply_aspect()
            ax.title.set_y(1.0 + lift / ax.bbox.height)
        if all(np.array_equal(a, b) for a, b in zip(before, ticks(), strict=True)):
            break
    else:
        return  # the ticks moved again: leave the labels to the automatic placement
    # The tick labels beside the axis labels are unchanged, so each label
    # keeps its distance from the axes: x label below, y label to the left.
    below = (at.y0 - ax.xaxis.label.get_position()[1]) / dpi  # [in]; the positions are pixels
    left = (at.x0 - ax.yaxis.label.get_position()[0]) / dpi
    inches = fig.dpi_scale_trans
    ax.xaxis.set_label_coords(0.5, 0.0, ax.transAxes + ScaledTranslation(0, -below, inches))
    ax.yaxis.set_label_coords(0.0, 0.5, ax.transAxes + ScaledTranslation(-left, 0, inches))


def _png(fig: Figure) -> bytes:
    """``fig`` drawn on its Agg canvas, as a PNG file's bytes.

    8-bit RGB (RGBA if a pixel is not opaque), unfiltered and deflated at
    level :data:`_PNG_LEVEL`, with the resolution and the ``Software`` text
    savefig writes.  For these figures (large flat areas) this is about five
    times faster than savefig's Pillow encoder (adaptive filters, level 6), for
    about as many bytes: the RGB pixels are a quarter fewer than its RGBA.
    """
    import matplotlib

    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())  # type: ignore[attr-defined]
    img = rgba[..., :3] if bool(rgba[..., 3].min() == 255) else rgba
    h, w, c = img.shape
    rows = np.zeros((h, 1 + w * c), dtype=np.uint8)  # each row: filter type 0, then pixels
    rows[:, 1:] = img.reshape(h, w * c)

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    ppm = round(fig.dpi / 0.0254)  # pixels per metre
    software = f"Matplotlib version{matplotlib.__version__}, https://matplotlib.org/"
    return b"".join(
        (
            b"\x89PNG\r\n\x1a\n",
            chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2 if c == 3 else 6, 0, 0, 0)),
            chunk(b"pHYs", struct.pack(">IIB", ppm, ppm, 1)),
            chunk(b"tEXt", b"Software\0" + software.encode("latin-1")),
            chunk(b"IDAT", zlib.compress(rows.data, _PNG_LEVEL)),
            chunk(b"IEND", b""),
        )
    )


def _via_label(times: np.ndarray) -> str:
    word = "via point" if len(times) == 1 else "via points"
    return f"{word} (t = {', '.join(f'{t:.3f}' for t in times)} s)"


# -- Fig. 6 -------------------------------------------------------------------


def _draw_arm(
    ax: Axes,
    pts: np.ndarray,
    colour: str,
    lw: float,
    alpha: float,
    z: float,
    label: str | None = None,
) -> Line2D:
    """Links as a polyline from the base to E, joints as open circles."""
    (links,) = ax.plot(
        pts[:, 0],
        pts[:, 1],
        "-",
        color=colour,
        lw=lw,
        alpha=alpha,
        zorder=z,
        solid_capstyle="round",
        label=label,
    )
    ax.plot(
        pts[:-1, 0],
        pts[:-1, 1],
        "o",
        color=colour,
        ms=3.5 + lw,
        mfc="white",
        mew=1.2,
        alpha=alpha,
        zorder=z + 0.1,
    )
    return links


def _fig_path(plan: Plan, mo: _Motion) -> Figure:
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle

    sc = plan.scenario
    robot = mo.problem.robot
    radius = sc.robot.link_radius
    fig, ax = _new_figure((9.2, 6.4))
    handles: list[Any] = []

    # The circles are added as plain artists: the limits are set below, and
    # add_patch's update of the data limits (exact Bezier extents) costs.
    for k, ob in enumerate(sc.obstacles):
        assert ob.center is not None and ob.radius is not None  # circles (a planar task)
        center = cast("tuple[float, float]", ob.center)
        ax.add_artist(Circle(center, ob.radius, fc="0.55", ec="0.25", lw=1.0, zorder=2))
        if radius > 0:
            ax.add_artist(
                Circle(
                    center, ob.radius + radius, fill=False, ec="0.25", ls="--", lw=0.9, zorder=2
                )
            )
        ax.annotate(
            f"O{k + 1}", center, ha="center", va="center", fontsize=7, color="white", zorder=3
        )
    if sc.obstacles:
        handles.append(
            Line2D(
                [],
                [],
                ls="none",
                marker="o",
                ms=10,
                mfc="0.55",
                mec="0.25",
                label=f"obstacle (radius {sc.obstacles[0].radius:g} m)"
                if len({o.radius for o in sc.obstacles}) == 1
                else "obstacle",
            )
        )
        if radius > 0:
            handles.append(
                Line2D(
                    [],
                    [],
                    ls="--",
                    color="0.25",
                    lw=0.9,
                    label=f"obstacle grown by link radius {radius:g} m",
                )
            )

    reach = float(robot.link_lengths.sum())
    base = mo.ends_xy[0, 0]
    ax.add_artist(Circle(base, reach, fill=False, ec="0.7", ls=":", lw=0.8, zorder=1))
    handles.append(Line2D([], [], ls=":", color="0.7", lw=0.8, label=f"reach {reach:.2f} m"))

    # Intermediate snapshots, evenly spaced in time, light (one artist for
    # all their links, one for all their joints, as _draw_arm draws one arm);
    # key ones bold.
    idx = np.linspace(0, len(mo.xy) - 1, _SNAPSHOTS).round().astype(int)[1:-1]
    look: dict[str, Any] = {"color": "0.45", "alpha": 0.45, "zorder": 3}
    ax.add_collection(
        LineCollection(list(mo.xy[idx]), linewidths=1.2, capstyle="round", **look),
        autolim=False,
    )
    joints = mo.xy[idx, :-1].reshape(-1, 2)
    ax.plot(*joints.T, "o", ms=4.7, mfc="white", mew=1.2, **{**look, "zorder": 3.1})
    handles.append(
        Line2D(
            [],
            [],
            lw=1.2,
            solid_capstyle="round",
            label=f"arm, {len(idx)} snapshots evenly in time",
            **look,
        )
    )
    m = len(mo.via_times)
    keys = [
        ("start", "tab:green"),
        *[(f"via {k + 1}" if m > 1 else "via", _VIA_COLOUR) for k in range(m)],
        ("goal", "tab:blue"),
    ]
    for k, (name, colour) in enumerate(keys):
        handles.append(
            _draw_arm(
                ax,
                mo.ends_xy[k],
                colour,
                2.2,
                0.9,
                5,
                label=f"arm at {name} (t = {mo.ends[k]:.3f} s)",
            )
        )

    ee = mo.xy[:, -1]
    (path,) = ax.plot(
        ee[:, 0],
        ee[:, 1],
        "-",
        color="tab:orange",
        lw=2.0,
        zorder=6,
        label=f"end-effector path ({plan.evaluation.f_traj:.3f} m)",
    )
    handles.insert(0, path)
    e_start = mo.ends_xy[0, -1]
    handles.append(
        ax.plot(
            *e_start,
            "o",
            color="tab:green",
            ms=9,
            mec="black",
            zorder=7,
            label=f"start E ({e_start[0]:.3f}, {e_start[1]:.3f})",
        )[0]
    )
    vias = mo.ends_xy[1:-1, -1]
    handles.append(
        ax.plot(
            vias[:, 0],
            vias[:, 1],
            "o",
            color=_VIA_COLOUR,
            ms=8,
            mec="black",
            zorder=7,
            label=_via_label(mo.via_times),
        )[0]
    )
    target = np.asarray(sc.goal.position)
    handles.append(
        ax.plot(
            *target,
            "*",
            color="tab:blue",
            ms=15,
            mec="black",
            zorder=7,
            label=f"goal ({target[0]:g}, {target[1]:g})",
        )[0]
    )
    handles.append(ax.plot(*base, "s", color="black", ms=9, zorder=7, label="base")[0])

    # Equal scales shrink the axes inside the room it is given: keep it at the
    # left, the legend beside it (about where constrained layout put it).
    ax.set_aspect("equal", adjustable="box", anchor="W")
    # Show the whole reach circle, every obstacle and the goal.
    pad = 0.25
    lo, hi = base - reach, base + reach
    for ob in sc.obstacles:
        lo = np.minimum(lo, np.asarray(ob.center) - ob.radius - radius)
        hi = np.maximum(hi, np.asarray(ob.center) + ob.radius + radius)
    lo, hi = np.minimum(lo, target), np.maximum(hi, target)
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ok = "collision-free" if plan.verification.collision_free else "COLLIDES"
    clear = min(plan.verification.min_clearance, default=math.nan)
    _title(
        ax,
        f"Fig. 6: Cartesian path with obstacle avoidance\n"
        f"{ok}, min clearance {clear:.3f} m, t_total {plan.evaluation.t_total:.3f} s{mo.note}",
    )
    ax.grid(True, alpha=0.3)
    legend = fig.legend(handles=handles, loc="outside right upper", fontsize=8)
    _fit(fig, ax, legend, "right")
    return fig


# -- Fig. 6, spatial plans -----------------------------------------------------

#: The views of a spatial Fig. 6: name, then the world axes (0 x, 1 y, 2 z)
#: along the view's horizontal and vertical.
_VIEWS = (("top", 0, 1), ("front", 0, 2), ("side", 1, 2))
_AXIS_NAMES = "xyz"
_VIEWS_SIZE = (12.0, 5.0)  # inches
_CIRCLE_POINTS = 72  # points on each circle of a cylinder's or capsule's outline
_EDGE_ON = 1e-3  # a halfspace's normal within this of a view's plane: seen edge-on
_OBSTACLE_LOOK: dict[str, Any] = {"fc": "0.55", "ec": "0.25", "lw": 1.0, "alpha": 0.5}
_HALFSPACE_LOOK: dict[str, Any] = {"fc": "#d8c7a4", "ec": "none", "alpha": 0.7}


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Vertices of the convex hull of 2D points, counter-clockwise (monotone chain).

    Args:
        points: ``(k, 2)`` points.

    Returns:
        ``(h, 2)`` the hull's vertices, counter-clockwise from the lowest-x
        (then lowest-y) point, without collinear points.
    """
    pts = np.unique(np.asarray(points, dtype=float).reshape(-1, 2), axis=0)  # sorted by x, y
    if len(pts) < 3:
        return pts

    def half(seq: np.ndarray) -> list[np.ndarray]:
        chain: list[np.ndarray] = []
        for p in seq:
            while len(chain) >= 2:
                (ax_, ay), (bx, by) = chain[-2], chain[-1]
                if (bx - ax_) * (p[1] - ay) - (by - ay) * (p[0] - ax_) > 0:
                    break
                chain.pop()
            chain.append(p)
        return chain

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _circle(center: np.ndarray, u: np.ndarray, v: np.ndarray, r: float) -> np.ndarray:
    """``(_CIRCLE_POINTS, d)`` points of the circle ``center + r (cos a u + sin a v)``."""
    a = np.linspace(0.0, 2.0 * np.pi, _CIRCLE_POINTS, endpoint=False)
    return center + r * (np.cos(a)[:, None] * u + np.sin(a)[:, None] * v)


def obstacle_projection(ob: Obstacle, h: int, v: int) -> np.ndarray | tuple[np.ndarray, float]:
    """A solid obstacle's orthogonal projection on the world axes ``h``, ``v`` (0 x, 1 y, 2 z).

    Args:
        ob: A sphere, box, cylinder or capsule (placed and turned as
            :func:`planner.model.collision.obstacle_geometry` places it).
        h: World axis along the view's horizontal.
        v: World axis along the view's vertical.

    Returns:
        A sphere: its projected centre ``(2,)`` and radius [m].  Else the
        projection's outline, ``(k, 2)`` counter-clockwise [m]: the convex
        hull of a box's 8 projected corners (exact), of the projections of a
        cylinder's two rims (:data:`_CIRCLE_POINTS` points each, inscribed in
        the exact outline), or of two discs about a capsule's projected axis
        ends (its exact outline, likewise inscribed).

    Raises:
        ValueError: ``ob`` is a halfspace or a circle (no bounded solid).
    """
    if ob.planar or ob.shape == "halfspace":
        raise ValueError(f"a {ob.shape} has no bounded projection")
    _, placement = obstacle_geometry(ob)
    R, c = np.asarray(placement.rotation), np.asarray(placement.translation)
    if ob.shape == "sphere":
        assert ob.radius is not None
        return c[[h, v]], float(ob.radius)
    if ob.shape == "box":
        assert ob.size is not None
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        pts = c + (signs * np.asarray(ob.size, dtype=float) / 2.0) @ R.T
        return convex_hull(pts[:, [h, v]])
    assert ob.radius is not None and ob.length is not None
    r, half = float(ob.radius), float(ob.length) / 2.0
    axis = R[:, 2]
    ends = (c - half * axis, c + half * axis)
    if ob.shape == "cylinder":
        rims = [_circle(e, R[:, 0], R[:, 1], r) for e in ends]
        return convex_hull(np.concatenate(rims)[:, [h, v]])
    e2 = np.eye(2)
    discs = [_circle(e[[h, v]], e2[0], e2[1], r) for e in ends]  # capsule
    return convex_hull(np.concatenate(discs))


def _halfspace_normal(ob: Obstacle) -> tuple[np.ndarray, float]:
    """A halfspace's unit normal (world) and offset: it is ``{p : n . p <= d}``."""
    _, placement = obstacle_geometry(ob)
    n = np.asarray(placement.rotation)[:, 2]
    return n, float(n @ np.asarray(placement.translation))


def _halfspace_text(ob: Obstacle) -> str:
    """``"halfspace z ≤ -0.01 m"`` for an axis-aligned halfspace, else ``"tilted halfspace"``."""
    n, d = _halfspace_normal(ob)
    k = int(np.argmax(np.abs(n)))
    if 1.0 - abs(n[k]) < _EDGE_ON**2:
        return f"halfspace {_AXIS_NAMES[k]} {'≤' if n[k] > 0 else '≥'} {d * np.sign(n[k]):.3g} m"
    return "tilted halfspace"


def halfspace_region(
    ob: Obstacle,
    h: int,
    v: int,
    xlim: tuple[float, float],
    ylim: tuple[float, float],
) -> np.ndarray | None:
    """The part of the view rectangle a halfspace covers, if the view sees its plane edge-on.

    Args:
        ob: A halfspace.
        h: World axis along the view's horizontal (0 x, 1 y, 2 z).
        v: World axis along the view's vertical.
        xlim: The view's horizontal limits [m].
        ylim: The view's vertical limits [m].

    Returns:
        ``(k, 2)`` the polygon of the rectangle on the halfspace's side of
        its plane (empty if none of it is), or None when the plane is not
        seen edge-on (its normal has a component along the view direction).
    """
    n, d = _halfspace_normal(ob)
    depth = 3 - h - v  # the axis the view looks along
    if abs(n[depth]) > _EDGE_ON:
        return None
    m = n[[h, v]] / np.linalg.norm(n[[h, v]])
    d = d / float(np.linalg.norm(n[[h, v]]))
    (x0, x1), (y0, y1) = sorted(xlim), sorted(ylim)
    rect = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    s = rect @ m - d  # <= 0 inside
    out: list[np.ndarray] = []
    for k in range(4):  # Sutherland-Hodgman against the one line
        p, q, sp, sq = rect[k], rect[(k + 1) % 4], s[k], s[(k + 1) % 4]
        if sp <= 0:
            out.append(p)
        if (sp < 0 < sq) or (sq < 0 < sp):
            out.append(p + (q - p) * (sp / (sp - sq)))
    return np.array(out).reshape(-1, 2)


def _views_figure() -> tuple[Figure, list[Axes]]:
    """A figure on its own Agg canvas with the views' axes (:func:`_fit_views` places them)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=_VIEWS_SIZE, dpi=DPI, layout="none")  # type: ignore[arg-type]
    FigureCanvasAgg(fig)
    return fig, [fig.add_subplot(1, len(_VIEWS), k + 1) for k in range(len(_VIEWS))]


def _fit_views(fig: Figure, axes: Sequence[Axes], legend: Legend, title: Any) -> None:
    """Place the square ``axes`` side by side between the ``title`` text and the ``legend`` below.

    :func:`_fit` for a row of equal-aspect views of equal limits: each square
    as large as the room allows, the rows of decorations aligned, the room
    left over shared between the gaps; measured once, at the default
    positions (again if the ticks moved), and the axis labels then fixed.
    """
    from matplotlib.transforms import ScaledTranslation

    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    width, height, dpi = fig.bbox.width, fig.bbox.height, fig.dpi
    pad = _PAD * dpi
    bottom = legend.get_window_extent(renderer).height + 2 * pad
    top = title.get_window_extent(renderer).height + pad

    def ticks() -> list[np.ndarray]:
        return [
            t for ax in axes for t in (ax.xaxis.get_majorticklocs(), ax.yaxis.get_majorticklocs())
        ]

    for _ in range(2):
        before = ticks()
        measured = []
        for ax in axes:
            tight = ax.get_tightbbox(renderer, for_layout_only=True)
            at = ax.bbox.frozen()
            if tight is None:  # pragma: no cover - an axes always has a frame
                tight = at
            measured.append(
                (at, at.x0 - tight.x0, tight.x1 - at.x1, at.y0 - tight.y0, tight.y1 - at.y1)
            )
        sides = sum(m[1] + m[2] for m in measured)
        y0 = bottom + max(m[3] for m in measured) + pad
        y1 = height - top - max(m[4] for m in measured) - pad
        side = min(y1 - y0, (width - 2 * pad - sides - 4 * pad * (len(axes) - 1)) / len(axes))
        gap = (width - 2 * pad - sides - len(axes) * side) / (len(axes) - 1)
        x = pad
        for ax, (_, left, right, _, _) in zip(axes, measured, strict=True):
            ax.set_position(
                (
                    (x + left) / width,
                    (y1 - side) / height,
                    side / width,
                    side / height,
                )
            )
            x += left + side + right + gap
        if all(np.array_equal(a, b) for a, b in zip(before, ticks(), strict=True)):
            break
    else:
        return  # the ticks moved again: leave the labels to the automatic placement
    inches = fig.dpi_scale_trans
    for ax, (at, *_) in zip(axes, measured, strict=True):
        below = (at.y0 - ax.xaxis.label.get_position()[1]) / dpi
        left = (at.x0 - ax.yaxis.label.get_position()[0]) / dpi
        ax.xaxis.set_label_coords(0.5, 0.0, ax.transAxes + ScaledTranslation(0, -below, inches))
        ax.yaxis.set_label_coords(0.0, 0.5, ax.transAxes + ScaledTranslation(-left, 0, inches))


def _fig_path_spatial(plan: Plan, mo: _Motion) -> Figure:
    """Fig. 6 of a spatial plan: the top, front and side views of the motion."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Patch, Polygon

    assert mo.xyz is not None and mo.ends_xyz is not None
    sc = plan.scenario
    fig, axes = _views_figure()
    solids = [(k, ob) for k, ob in enumerate(sc.obstacles) if ob.shape != "halfspace"]
    planes = [(k, ob) for k, ob in enumerate(sc.obstacles) if ob.shape == "halfspace"]
    outlines = {(k, h, v): obstacle_projection(ob, h, v) for k, ob in solids for _, h, v in _VIEWS}

    # One scale for all three views: a cube about everything but the
    # halfspaces (the path, the arm at the key times, the goal, the base and
    # the obstacles' projections), the limits set before the halfspaces are cut.
    target = np.asarray(sc.goal.position, dtype=float)
    pts = np.concatenate(
        [mo.xyz[:, -1], mo.ends_xyz.reshape(-1, 3), target[None], np.zeros((1, 3))]
    )
    pts = pts[np.isfinite(pts).all(axis=1)]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    for (_, h, v), out in outlines.items():
        if isinstance(out, tuple):
            c, r = out
            o_lo, o_hi = c - r, c + r
        else:
            o_lo, o_hi = out.min(axis=0), out.max(axis=0)
        lo[[h, v]] = np.minimum(lo[[h, v]], o_lo)
        hi[[h, v]] = np.maximum(hi[[h, v]], o_hi)
    span = float(np.max(hi - lo))
    span = 1.1 * span + 0.02 if span > 0 else 1.0
    mid = (lo + hi) / 2.0
    lims = [(float(mid[k] - span / 2), float(mid[k] + span / 2)) for k in range(3)]

    m = len(mo.via_times)
    keys = [
        ("start", "tab:green"),
        *[(f"via {k + 1}" if m > 1 else "via", _VIA_COLOUR) for k in range(m)],
        ("goal", "tab:blue"),
    ]
    ee = mo.xyz[:, -1]
    e_start = mo.ends_xyz[0, -1]
    vias = mo.ends_xyz[1:-1, -1]
    handles: list[Any] = []
    for i, (name, h, v) in enumerate(_VIEWS):
        ax = axes[i]
        first = i == 0

        def lab(text: str, first: bool = first) -> str | None:
            return text if first else None

        for k, _ in solids:
            out = outlines[(k, h, v)]
            if isinstance(out, tuple):
                (x, y), r = out
                patch: Any = Circle((float(x), float(y)), r, zorder=2, **_OBSTACLE_LOOK)
            else:
                patch = Polygon(out, closed=True, zorder=2, **_OBSTACLE_LOOK)
            patch.set_gid(f"O{k + 1}")
            ax.add_artist(patch)  # not add_patch: the limits are set here
        ax.set_xlim(*lims[h])
        ax.set_ylim(*lims[v])
        for k, ob in planes:
            region = halfspace_region(ob, h, v, lims[h], lims[v])
            if region is None or len(region) < 3:
                continue
            shade = Polygon(region, closed=True, zorder=1, **_HALFSPACE_LOOK)
            shade.set_gid(f"O{k + 1}")
            ax.add_artist(shade)
            n, d = _halfspace_normal(ob)
            hv = n[[h, v]]
            edge = region[np.abs(region @ hv - d) <= 1e-9 * max(1.0, span)]
            if len(edge) >= 2:
                ax.plot(*edge[[0, -1]].T, "-", color="0.35", lw=1.0, zorder=1.5)

        for k, (key, colour) in enumerate(keys):
            arm = mo.ends_xyz[k]
            (line,) = ax.plot(
                arm[:, h],
                arm[:, v],
                "-",
                color=colour,
                lw=1.5,
                alpha=0.55,
                zorder=4,
                solid_capstyle="round",
                label=lab(f"arm at {key} (t = {mo.ends[k]:.3f} s)"),
            )
            ax.plot(
                arm[1:-1, h],
                arm[1:-1, v],
                "o",
                color=colour,
                ms=3.5,
                mfc="white",
                mew=1.0,
                alpha=0.55,
                zorder=4.1,
            )
            if first:
                handles.append(line)
        (path,) = ax.plot(
            ee[:, h],
            ee[:, v],
            "-",
            color="tab:orange",
            lw=2.0,
            zorder=6,
            label=lab(f"end-effector path ({plan.evaluation.f_traj:.3f} m)"),
        )
        start = ax.plot(
            e_start[h],
            e_start[v],
            "o",
            color="tab:green",
            ms=8,
            mec="black",
            zorder=7,
            label=lab("start E ({:.3f}, {:.3f}, {:.3f})".format(*e_start)),
        )[0]
        via = ax.plot(
            vias[:, h],
            vias[:, v],
            "o",
            color=_VIA_COLOUR,
            ms=7,
            mec="black",
            zorder=7,
            label=lab(_via_label(mo.via_times)),
        )[0]
        goal = ax.plot(
            target[h],
            target[v],
            "*",
            color="tab:blue",
            ms=13,
            mec="black",
            zorder=7,
            label=lab("goal ({:g}, {:g}, {:g})".format(*target)),
        )[0]
        base = ax.plot(0.0, 0.0, "s", color="black", ms=7, zorder=7, label=lab("base"))[0]
        if first:
            handles[:0] = [path]
            handles += [start, via, goal, base]
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel(f"{_AXIS_NAMES[h]} [m]")
        ax.set_ylabel(f"{_AXIS_NAMES[v]} [m]")
        _title(ax, f"{name} view ({_AXIS_NAMES[h]}–{_AXIS_NAMES[v]})")
        ax.grid(True, alpha=0.3)

    if solids:
        handles.insert(1, Patch(label="obstacle (its projection)", **_OBSTACLE_LOOK))
    at = 1 + bool(solids)
    for k, ob in planes:
        normal = _halfspace_normal(ob)[0]
        seen = [name for name, h, v in _VIEWS if abs(normal[3 - h - v]) <= _EDGE_ON]
        text = f"O{k + 1}: {_halfspace_text(ob)}"
        if seen:
            views = " and ".join(seen) + (" views" if len(seen) > 1 else " view")
            handles.insert(at, Patch(label=f"{text}, shaded in the {views}", **_HALFSPACE_LOOK))
        else:
            note = f"{text}, not drawn (no view sees it edge-on)"
            handles.insert(at, Line2D([], [], ls="none", label=note))
        at += 1
    ok = "collision-free" if plan.verification.collision_free else "COLLIDES"
    clearances = plan.verification.min_clearance
    clear = f"min clearance {min(clearances):.3f} m" if clearances else "no obstacles"
    title = fig.text(
        0.5,
        1.0 - _PAD * fig.dpi / fig.bbox.height,
        f"Fig. 6: Cartesian path with obstacle avoidance, in three views\n"
        f"{ok}, {clear}, t_total {plan.evaluation.t_total:.3f} s{mo.note}",
        ha="center",
        va="top",
        fontsize=10,
    )
    legend = fig.legend(handles=handles, loc="outside lower center", fontsize=8, ncols=4)
    _fit_views(fig, axes, legend, title)
    return fig


# -- Figs 7-10 ----------------------------------------------------------------


def _fig_time(
    mo: _Motion,
    values: np.ndarray,
    via_values: np.ndarray,
    number: int,
    title: str,
    ylabel: str,
    limits: np.ndarray | None = None,
) -> Figure:
    fig, ax = _new_figure()
    t = mo.dense.t[0]
    n = values.shape[1]
    spatial = mo.problem.spatial
    names = mo.problem.robot.joint_names
    for i in range(n):
        c = joint_colour(i)
        label = f"joint {i + 1}: {names[i]}" if spatial else f"joint {i + 1}"
        ax.plot(t, values[:, i], color=c, lw=1.6, label=label)
        if limits is not None and not spatial:
            lim = float(limits[i])
            ax.axhline(lim, color=c, ls="--", lw=0.9, alpha=0.8)
            ax.axhline(
                -lim, color=c, ls="--", lw=0.9, alpha=0.8, label=f"joint {i + 1} limit ±{lim:g}"
            )
    if limits is not None and spatial:
        _shared_limits(ax, limits)
    for tv in mo.via_times:
        ax.axvline(tv, color="0.4", ls="--", lw=0.9)
    ax.plot(
        np.repeat(mo.via_times, n),
        via_values.reshape(-1),
        "o",
        color=_VIA_COLOUR,
        ms=6,
        mec="darkred",
        zorder=5,
        ls="none",
        label=_via_label(mo.via_times),
    )
    ax.set_xlim(0.0, float(mo.ends[-1]))
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ylabel)
    _title(ax, f"Fig. {number}: {title}{mo.note}")
    ax.grid(True, alpha=0.3)
    ncols = 3 if spatial else min(n + 1, 4)  # the joint names are wider than "joint i"
    legend = fig.legend(loc="outside lower center", fontsize=8, ncols=ncols)
    _fit(fig, ax, legend, "bottom")
    return fig


def _joint_list(idx: Sequence[int]) -> str:
    """``"joint 5"``, ``"joints 1-4"`` or ``"joints 1, 3"`` (0-based ``idx``, ascending)."""
    k = [i + 1 for i in idx]
    if len(k) == 1:
        return f"joint {k[0]}"
    if k == list(range(k[0], k[-1] + 1)):
        return f"joints {k[0]}–{k[-1]}"
    return "joints " + ", ".join(str(i) for i in k)


def _shared_limits(ax: Axes, limits: np.ndarray) -> None:
    """One pair of +-limit lines per distinct limit: the joint's colour, grey if shared.

    The pairs take turns at the dash patterns, so that two grey pairs differ.
    """
    groups: dict[float, list[int]] = {}
    for i, lim in enumerate(np.asarray(limits, dtype=float)):
        groups.setdefault(float(lim), []).append(i)
    for k, (lim, idx) in enumerate(groups.items()):
        look: dict[str, Any] = {
            "color": joint_colour(idx[0]) if len(idx) == 1 else "0.35",
            "ls": _LIMIT_STYLES[k % len(_LIMIT_STYLES)],
            "lw": 0.9,
            "alpha": 0.8,
        }
        ax.axhline(lim, **look)
        ax.axhline(-lim, label=f"±{lim:g} limit, {_joint_list(idx)}", **look)


# -- Figs 11-13 ---------------------------------------------------------------


def _fig_convergence(
    plan: Plan, attr: str, number: int, title: str, ylabel: str, unit: str
) -> Figure:
    fig, ax = _new_figure()
    gens = np.array([h.generation for h in plan.history], dtype=float)
    vals = np.array([getattr(h, attr) for h in plan.history], dtype=float)
    ok = np.array([math.isfinite(h.best_penalty) for h in plan.history], dtype=bool)
    ok &= np.isfinite(vals)
    if ok.any():
        ax.plot(
            gens[ok],
            vals[ok],
            "-",
            drawstyle="steps-post",
            color="tab:blue",
            lw=1.6,
            label="best individual so far (lowest F_penalty)",
        )
        first = int(np.argmax(ok))
        if first > 0:
            ax.axvline(
                gens[first],
                color="0.5",
                ls=":",
                lw=0.9,
                label=f"first feasible (generation {int(gens[first])})",
            )
        last = int(np.flatnonzero(ok)[-1])
        ax.plot(
            gens[last],
            vals[last],
            "o",
            color=_VIA_COLOUR,
            ms=6,
            zorder=5,
            clip_on=False,
            label=f"final {vals[last]:.3f} {unit}",
        )
        ax.legend(fontsize=8, framealpha=0.85)
    else:
        ax.text(
            0.5,
            0.5,
            "no feasible individual in any generation",
            ha="center",
            va="center",
            transform=ax.transAxes,
        )
    if len(gens):
        ax.set_xlim(min(1.0, gens.min()), max(gens.max(), 2.0))
    ax.set_xlabel("generation")
    ax.set_ylabel(ylabel)
    _title(ax, f"Fig. {number}: {title}")
    ax.grid(True, alpha=0.3)
    _fit(fig, ax)
    return fig


# -- Writing ------------------------------------------------------------------


def _makers(plan: Plan) -> dict[str, Callable[[], Figure]]:
    """A drawing function per figure name (the shared motion computed once)."""
    mo = _motion(plan)
    d, v = mo.dense, mo.via
    limits = mo.problem.robot.torque_limits
    makers: dict[str, Callable[[], Figure]] = {
        FIGURE_NAMES[0]: lambda: (_fig_path_spatial if mo.problem.spatial else _fig_path)(
            plan, mo
        ),
        FIGURE_NAMES[1]: lambda: _fig_time(
            mo, d.q[0], v.q[0], 7, "Joint angles versus traveling time", "joint angle [rad]"
        ),
        FIGURE_NAMES[2]: lambda: _fig_time(
            mo,
            d.qd[0],
            v.qd[0],
            8,
            "Joint velocities versus traveling time",
            "joint velocity [rad/s]",
        ),
        FIGURE_NAMES[3]: lambda: _fig_time(
            mo,
            d.qdd[0],
            v.qdd[0],
            9,
            "Joint accelerations versus traveling time",
            "joint acceleration [rad/s²]",
        ),
        FIGURE_NAMES[4]: lambda: _fig_time(
            mo,
            mo.tau,
            mo.via_tau,
            10,
            "Joint torques versus traveling time",
            "joint torque [N·m]",
            limits,
        ),
        FIGURE_NAMES[5]: lambda: _fig_convergence(
            plan,
            "t_total",
            11,
            "Path traveling time versus generation",
            "travel time t_total [s]",
            "s",
        ),
        FIGURE_NAMES[6]: lambda: _fig_convergence(
            plan,
            "f_theta",
            12,
            "Total joints moving distance versus generation",
            "joint distance f_θ [rad]",
            "rad",
        ),
        FIGURE_NAMES[7]: lambda: _fig_convergence(
            plan, "f_traj", 13, "Path length versus generation", "path length f_traj [m]", "m"
        ),
    }
    return makers


def render_figures(plan: Plan) -> dict[str, Figure]:
    """Draw the eight figures without writing them.

    Args:
        plan: The plan to draw.

    Returns:
        Figures by file name, in the order of :data:`FIGURE_NAMES`.
    """
    return {name: make() for name, make in _makers(plan).items()}


def _save_atomic(fig: Figure, path: Path) -> None:
    """Write ``fig`` as PNG to a temporary file beside ``path``, then rename."""
    data = _png(fig)
    write_atomic(path, lambda f: f.write(data), binary=True)


def write_figures(
    plan: Plan,
    out_dir: Path,
    names: Sequence[str] | None = None,
    processes: int = 1,
    on_written: Callable[[Path], None] | None = None,
) -> list[Path]:
    """Write the paper's Figures 6-13 as PNG files into ``out_dir``.

    Args:
        plan: The plan to draw.
        out_dir: Folder for the files (created if missing).
        names: Only these of :data:`FIGURE_NAMES` (default: all eight).
        processes: 2 draws every other figure in a forked child process (on
            Linux; elsewhere, and for 1, all here).  The files are the same.
        on_written: Called with each path once its file is complete.

    Returns:
        The paths written, in the order of :data:`FIGURE_NAMES`.

    Raises:
        ValueError: A name in ``names`` is not one of :data:`FIGURE_NAMES`,
            or ``processes`` is not 1 or 2.
    """
    wanted = FIGURE_NAMES if names is None else tuple(names)
    unknown = [n for n in wanted if n not in FIGURE_NAMES]
    if unknown:
        raise ValueError(f"unknown figure name(s) {unknown}; choose from {FIGURE_NAMES}")
    if processes not in (1, 2):
        raise ValueError(f"processes must be 1 or 2, got {processes!r}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    makers = _makers(plan)
    order = [n for n in FIGURE_NAMES if n in wanted]
    forked = processes == 2 and len(order) > 1 and sys.platform.startswith("linux")
    theirs = order[1::2] if forked else []
    child = _fork_writer(makers, theirs, out_dir) if theirs else None
    if child is None:
        theirs = []
    done: list[str] = []

    def finished(name: str) -> None:
        done.append(name)
        if on_written is not None:
            on_written(out_dir / name)

    try:
        for name in order:
            if name not in theirs:
                _save_atomic(makers[name](), out_dir / name)  # not registered with pyplot
                finished(name)
    except BaseException:
        if child is not None:
            os.kill(child[0], signal.SIGTERM)  # the child removes its temporary file
        raise
    finally:
        if child is not None:
            for name in _child_results(*child):
                finished(name)
    for name in theirs:  # what the child did not write (it failed): here
        if name not in done:
            _save_atomic(makers[name](), out_dir / name)
            finished(name)
    return [out_dir / n for n in order]


def _fork_writer(
    makers: dict[str, Callable[[], Figure]], names: Sequence[str], out_dir: Path
) -> tuple[int, int] | None:
    """Fork a child that writes ``names``, reporting each on a pipe: (pid, read end)."""
    read, write = os.pipe()
    try:
        pid = os.fork()
    except OSError:
        os.close(read)
        os.close(write)
        return None
    if pid:
        os.close(write)
        return pid, read
    code = 1
    try:  # the child: draws (matplotlib, numpy), writes, reports; no other library work
        os.close(read)

        def stop(signum: int, frame: object) -> None:
            raise KeyboardInterrupt

        signal.signal(signal.SIGTERM, stop)
        for name in names:
            _save_atomic(makers[name](), out_dir / name)
            os.write(write, name.encode() + b"\n")
        code = 0
    except BaseException:  # the parent draws what is missing
        pass
    finally:
        os._exit(code)


def _child_results(pid: int, read: int) -> list[str]:
    """Names the child reported written, once it has exited."""
    data = b""
    with os.fdopen(read, "rb") as pipe:
        while chunk := pipe.read():
            data += chunk
    os.waitpid(pid, 0)
    return [n for n in data.decode().split("\n") if n]
