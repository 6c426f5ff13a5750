"""The paper's Figures 6-13 for a plan, as PNG files.

:func:`write_figures` draws, for one :class:`~planner.planning.Plan`:

* ``fig06_path.png``: the end effector's Cartesian path in the paper's (x, y)
  plane with the obstacles (and their outlines grown by the link capsule
  radius, the boundary a link axis must stay outside), arm snapshots along the
  motion, and the start, via point(s), goal and base.
* ``fig07_angles.png`` .. ``fig10_torques.png``: joint angles, velocities,
  accelerations and RNEA torques against time, one curve per joint in the
  paper's colours (joint 1 green, joint 2 blue, joint 3 black), the via
  point(s) as red dots, and on the torque figure each joint's +-limit.
* ``fig11_time.png`` .. ``fig13_path_length.png``: convergence of the best
  individual's travel time, joint distance and path length over the
  generations (generations before the first feasible individual are left out).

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
from typing import TYPE_CHECKING, Any

import numpy as np

from planner.files import write_atomic
from planner.model.kinematics import point_positions_xy
from planner.task.problem import Problem, build_problem

if TYPE_CHECKING:  # matplotlib is imported when a figure is drawn, not with this module
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from matplotlib.legend import Legend
    from matplotlib.lines import Line2D

    from planner.planning import Plan
    from planner.task.trajectory import TrajectorySamples

__all__ = [
    "DPI",
    "FIGURE_NAMES",
    "figure_names",
    "joint_colour",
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


def _motion(plan: Plan) -> _Motion:
    problem = build_problem(plan.scenario)
    traj = problem.trajectory(plan.genes)
    spec = plan.scenario.trajectory
    dense = traj.sample(spec.samples_per_segment * spec.verify_factor)
    tau = problem.dynamics.torques(dense.q[0], dense.qd[0], dense.qdd[0])
    ends = np.concatenate([[0.0], np.cumsum(traj.durations[0])])
    via_times = ends[1:-1]
    via = traj.at(via_times)
    via_tau = problem.dynamics.torques(via.q[0], via.qd[0], via.qdd[0])
    return _Motion(
        problem=problem,
        dense=dense,
        tau=tau,
        via_times=via_times,
        via=via,
        via_tau=via_tau,
        ends=ends,
        ends_xy=point_positions_xy(problem.robot, traj.at(ends).q[0]),
        xy=point_positions_xy(problem.robot, dense.q[0]),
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
        ax.add_artist(Circle(ob.center, ob.radius, fc="0.55", ec="0.25", lw=1.0, zorder=2))
        if radius > 0:
            ax.add_artist(
                Circle(
                    ob.center, ob.radius + radius, fill=False, ec="0.25", ls="--", lw=0.9, zorder=2
                )
            )
        ax.annotate(
            f"O{k + 1}", ob.center, ha="center", va="center", fontsize=7, color="white", zorder=3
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
        f"{ok}, min clearance {clear:.3f} m, t_total {plan.evaluation.t_total:.3f} s",
    )
    ax.grid(True, alpha=0.3)
    legend = fig.legend(handles=handles, loc="outside right upper", fontsize=8)
    _fit(fig, ax, legend, "right")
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
    for i in range(n):
        c = joint_colour(i)
        ax.plot(t, values[:, i], color=c, lw=1.6, label=f"joint {i + 1}")
        if limits is not None:
            lim = float(limits[i])
            ax.axhline(lim, color=c, ls="--", lw=0.9, alpha=0.8)
            ax.axhline(
                -lim, color=c, ls="--", lw=0.9, alpha=0.8, label=f"joint {i + 1} limit ±{lim:g}"
            )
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
    _title(ax, f"Fig. {number}: {title}")
    ax.grid(True, alpha=0.3)
    legend = fig.legend(loc="outside lower center", fontsize=8, ncols=min(n + 1, 4))
    _fit(fig, ax, legend, "bottom")
    return fig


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
        FIGURE_NAMES[0]: lambda: _fig_path(plan, mo),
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
