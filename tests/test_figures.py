"""Figures 6-13: eight valid, non-blank PNG files, written atomically, with labels that fit."""

from __future__ import annotations

import dataclasses
import io
import itertools
import math
import subprocess
import sys
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from conftest import load_script
from PIL import Image

import planner
from planner.model.planar_arm import PlanarArm, write_planar_arm
from planner.output.figures import (
    DPI,
    FIGURE_NAMES,
    _fit,
    _new_figure,
    _png,
    _title,
    figure_names,
    render_figures,
    write_figures,
)
from planner.search import GenerationStats
from planner.task.scenario import scenario_from_dict

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _small_scenario(via_points: int = 1, source: str | None = None) -> planner.Scenario:
    sc = planner.load_scenario(source)
    return sc.replace(
        ga=dataclasses.replace(sc.ga, population=10, generations=4),
        trajectory=dataclasses.replace(sc.trajectory, via_points=via_points),
    )


@pytest.fixture(scope="module")
def small_plan() -> planner.Plan:
    return planner.plan(_small_scenario(), seed=0)


def _stats(generation: int, penalty: float, t_total: float) -> GenerationStats:
    return GenerationStats(
        generation=generation,
        evaluations=10 * generation,
        best_fitness=0.0 if math.isinf(penalty) else 1.0 / penalty,
        best_penalty=penalty,
        t_total=t_total,
        f_theta=2.0 * t_total,
        f_traj=t_total / 2.0,
        f_torque=0.0,
        mean_fitness=0.0,
        feasible_fraction=0.0 if math.isinf(penalty) else 0.5,
    )


def _check_png(path: Path) -> None:
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 300
    assert float(np.var(img[..., :3])) > 0.0, f"{path.name} is blank"


def test_names() -> None:
    assert figure_names() == FIGURE_NAMES
    assert len(FIGURE_NAMES) == 8
    assert [n[:5] for n in FIGURE_NAMES] == [f"fig{k:02d}" for k in range(6, 14)]
    assert all(n.endswith(".png") for n in FIGURE_NAMES)


def test_write_figures(small_plan: planner.Plan, tmp_path: Path) -> None:
    out = tmp_path / "new" / "dir"
    written = write_figures(small_plan, out)
    assert written == [out / n for n in FIGURE_NAMES]
    assert sorted(p.name for p in out.iterdir()) == sorted(FIGURE_NAMES)  # no temp files left
    for path in written:
        _check_png(path)
    # Writing again replaces the files in place.
    assert write_figures(small_plan, out) == written
    assert sorted(p.name for p in out.iterdir()) == sorted(FIGURE_NAMES)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork: Linux only")
def test_two_processes_write_the_same_files(small_plan: planner.Plan, tmp_path: Path) -> None:
    """Every other figure drawn in a forked child: the same bytes, each file reported once."""
    one, two = tmp_path / "one", tmp_path / "two"
    write_figures(small_plan, one)
    seen: list[Path] = []
    assert write_figures(small_plan, two, processes=2, on_written=seen.append) == [
        two / n for n in FIGURE_NAMES
    ]
    assert sorted(seen) == sorted(two / n for n in FIGURE_NAMES)  # each once
    assert sorted(p.name for p in two.iterdir()) == sorted(FIGURE_NAMES)  # no temp files
    for name in FIGURE_NAMES:
        assert (two / name).read_bytes() == (one / name).read_bytes(), name
    with pytest.raises(ValueError, match="processes must be 1 or 2"):
        write_figures(small_plan, two, processes=3)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork: Linux only")
def test_what_the_child_fails_to_draw_is_drawn_here(
    small_plan: planner.Plan, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import os

    from planner.output import figures

    parent = os.getpid()
    makers = figures._makers

    def failing_in_child(plan: planner.Plan) -> dict:
        made = makers(plan)
        draw = made[FIGURE_NAMES[3]]

        def fail() -> object:
            if os.getpid() != parent:
                raise RuntimeError("the child fails")
            return draw()

        made[FIGURE_NAMES[3]] = fail  # the child's second figure (it draws 1, 3, 5, 7)
        return made

    monkeypatch.setattr(figures, "_makers", failing_in_child)
    seen: list[Path] = []
    write_figures(small_plan, tmp_path, processes=2, on_written=seen.append)
    assert sorted(seen) == sorted(tmp_path / n for n in FIGURE_NAMES)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(FIGURE_NAMES)
    for name in FIGURE_NAMES:
        _check_png(tmp_path / name)


def test_subset_and_unknown_name(small_plan: planner.Plan, tmp_path: Path) -> None:
    assert write_figures(small_plan, tmp_path, names=["fig10_torques.png"]) == [
        tmp_path / "fig10_torques.png"
    ]
    with pytest.raises(ValueError, match="unknown figure"):
        write_figures(small_plan, tmp_path, names=["fig99.png"])


def test_no_pyplot_state(small_plan: planner.Plan, tmp_path: Path) -> None:
    import matplotlib.pyplot as plt

    before = plt.get_fignums()
    write_figures(small_plan, tmp_path)
    assert plt.get_fignums() == before


def test_time_figures_content(small_plan: planner.Plan) -> None:
    figs = render_figures(small_plan)
    problem = planner.build_problem(small_plan.scenario)
    n = problem.robot.nq
    via_t = float(np.cumsum(problem.trajectory(small_plan.genes).durations[0])[0])
    colours = ["tab:green", "tab:blue", "black"]
    for name in FIGURE_NAMES[1:5]:
        ax = figs[name].axes[0]
        assert ax.get_xlabel() == "time [s]" and "[" in ax.get_ylabel()
        curves = [
            ln
            for ln in ax.lines
            if ln.get_label().startswith("joint ") and "limit" not in ln.get_label()
        ]
        assert [c.get_color() for c in curves] == colours[:n]
        dots = [ln for ln in ax.lines if ln.get_label().startswith("via point")]
        assert len(dots) == 1 and len(dots[0].get_xdata()) == n
        assert np.allclose(dots[0].get_xdata(), via_t)
    torque_ax = figs["fig10_torques.png"].axes[0]
    limits = sorted(
        abs(float(ln.get_ydata()[0]))
        for ln in torque_ax.lines
        if ln.get_linestyle() == "--" and np.ptp(ln.get_ydata()) == 0
    )
    assert limits == sorted(np.repeat(problem.robot.torque_limits, 2).tolist())


def test_convergence_masks_infeasible_generations(small_plan: planner.Plan) -> None:
    history = (
        _stats(1, math.inf, 99.0),
        _stats(2, math.inf, 98.0),
        _stats(3, 40.0, 5.0),
        _stats(4, 38.0, 4.0),
    )
    figs = render_figures(dataclasses.replace(small_plan, history=history))
    for name, scale in zip(FIGURE_NAMES[5:], (1.0, 2.0, 0.5), strict=True):
        ax = figs[name].axes[0]
        assert ax.get_xlabel() == "generation"
        best = next(ln for ln in ax.lines if ln.get_label().startswith("best"))
        assert list(best.get_xdata()) == [3.0, 4.0]
        assert np.allclose(best.get_ydata(), [5.0 * scale, 4.0 * scale])


def test_all_infeasible_history(small_plan: planner.Plan, tmp_path: Path) -> None:
    history = (_stats(1, math.inf, 1.0), _stats(2, math.inf, 2.0))
    p = dataclasses.replace(small_plan, history=history)
    for path in write_figures(p, tmp_path, names=FIGURE_NAMES[5:]):
        _check_png(path)


def test_two_via_points(tmp_path: Path) -> None:
    p = planner.plan(_small_scenario(via_points=2), seed=0)
    figs = render_figures(p)
    dots = [
        ln
        for ln in figs["fig07_angles.png"].axes[0].lines
        if ln.get_label().startswith("via points")
    ]
    n = planner.build_problem(p.scenario).robot.nq
    assert len(dots) == 1 and len(dots[0].get_xdata()) == 2 * n
    assert len(np.unique(dots[0].get_xdata())) == 2
    written = write_figures(p, tmp_path)
    for path in written:
        _check_png(path)


def test_import_leaves_matplotlib_alone() -> None:
    code = "import sys, planner.output.figures; print('matplotlib' in sys.modules)"
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert run.stdout.strip() == "False"


def test_png_is_the_canvas(small_plan: planner.Plan) -> None:
    fig = render_figures(small_plan)["fig07_angles.png"]
    img = Image.open(io.BytesIO(_png(fig)))
    img.load()  # decompresses and checks every chunk's CRC
    canvas = np.asarray(fig.canvas.buffer_rgba())
    assert img.mode == "RGB" and img.size == (840, 576)  # 7 x 4.8 in at 120 dpi
    assert np.allclose(img.info["dpi"], DPI, atol=0.01)
    assert img.info["Software"].startswith("Matplotlib version")
    assert np.array_equal(np.asarray(img), canvas[..., :3])
    fig.patch.set_alpha(0.5)  # not opaque: the alpha channel is kept
    img = Image.open(io.BytesIO(_png(fig)))
    assert img.mode == "RGBA"
    assert np.array_equal(np.asarray(img), np.asarray(fig.canvas.buffer_rgba()))


def _in_view(ticks: np.ndarray, labels: list, lim: tuple[float, float]) -> list:
    lo, hi = sorted(lim)
    tol = 1e-9 * max(1.0, hi - lo)
    return [lab for t, lab in zip(ticks, labels, strict=True) if lo - tol <= t <= hi + tol]


def _check_layout(name: str, fig, draw: bool = True) -> None:
    """Everything is on the canvas, nothing overlaps, and the margins are tight."""
    if draw:
        fig.canvas.draw()
    r = fig.canvas.get_renderer()
    ax = fig.axes[0]
    width, height = fig.bbox.width, fig.bbox.height
    pad = 3 / 72 * fig.dpi
    labelpad = ax.xaxis.labelpad * fig.dpi / 72
    # The whole drawing is on the canvas, and comes to within two pads of the
    # left and top edges (no margin wasted there).
    whole = fig.get_tightbbox(r).transformed(fig.dpi_scale_trans)
    assert whole.x0 >= -0.5 and whole.y0 >= -0.5, name
    assert whole.x1 <= width + 0.5 and whole.y1 <= height + 0.5, name
    assert whole.x0 <= 2 * pad and height - whole.y1 <= 2 * pad, name
    # Axis labels a label pad beyond their tick labels, title above the axes.
    xticks = _in_view(ax.get_xticks(), ax.get_xticklabels(), ax.get_xlim())
    yticks = _in_view(ax.get_yticks(), ax.get_yticklabels(), ax.get_ylim())
    assert len(xticks) >= 3 and len(yticks) >= 3, name
    xlabel = ax.xaxis.label.get_window_extent(r)
    ylabel = ax.yaxis.label.get_window_extent(r)
    below = min(min(t.get_window_extent(r).y0 for t in xticks), ax.bbox.y0)
    beside = min(min(t.get_window_extent(r).x0 for t in yticks), ax.bbox.x0)
    assert below - xlabel.y1 == pytest.approx(labelpad, abs=1.0), name
    assert beside - ylabel.x1 == pytest.approx(labelpad, abs=1.0), name
    assert xlabel.y0 >= 0 and ylabel.x0 >= 0, name
    title = ax.title.get_window_extent(r)
    assert title.y0 > ax.bbox.y1 and title.y1 <= height, name
    # A figure legend is outside the axes and clear of all their labels.
    decorations = ax.get_tightbbox(r)
    for legend in fig.legends:
        box = legend.get_window_extent(r)
        assert not box.overlaps(decorations), name
        assert box.x0 >= 0 and box.y0 >= 0 and box.x1 <= width and box.y1 <= height, name


def _two_link_plan(tmp_path: Path) -> planner.Plan:
    arm = PlanarArm(lengths=(1.0, 1.6), tip_masses=(1.2, 0.8), efforts=(80.0, 30.0))
    urdf = write_planar_arm(arm, tmp_path / "planar2r.urdf")
    data = _small_scenario().to_dict()
    data["robot"]["urdf"] = urdf.name
    data["start"] = {"configuration": [1.2, 0.6]}
    return planner.plan(scenario_from_dict(data, base_dir=str(tmp_path)), seed=0)


@pytest.mark.parametrize("arm", ["paper", "planar5r", "two links"])
def test_layout_fits(arm: str, small_plan: planner.Plan, tmp_path: Path) -> None:
    if arm == "paper":
        p = small_plan
    elif arm == "planar5r":
        p = planner.plan(_small_scenario(source="builtin:planar5r.toml"), seed=0)
    else:
        p = _two_link_plan(tmp_path)
    n = planner.build_problem(p.scenario).robot.nq
    assert n == {"paper": 3, "planar5r": 5, "two links": 2}[arm]
    for name, fig in render_figures(p).items():
        _check_layout(name, fig)


def test_title_clears_offset_text() -> None:
    fig, ax = _new_figure((4.0, 3.0))
    ax.plot([0.0, 1.0], [1e6 + 1.0, 1e6 + 2.0])  # y ticks with an offset text, "+1e6"
    _title(ax, "Fig. 99: a title as wide as the axes, over the offset")
    _fit(fig, ax)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    offset = ax.yaxis.offsetText
    assert offset.get_text()
    title, box = ax.title.get_window_extent(r), offset.get_window_extent(r)
    assert title.x0 < box.x1  # side by side they would overlap ...
    assert title.y0 >= box.y1 - 0.5  # ... but the title is lifted above it
    assert title.y1 <= fig.bbox.height


def test_bench_script(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bench = load_script("bench_figures")
    assert bench.main(["--quick", "--repeat", "1", "--out", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(FIGURE_NAMES)
    out = capsys.readouterr().out
    assert "one call: wall" in out and "per name: wall" in out and "PNG bytes" in out


# -- spatial plans ------------------------------------------------------------

#: Fig. 6 of a spatial plan (three views), and the other figures [px].
VIEWS_PNG_SIZE = (1440, 600)  # 12 x 5 in at 120 dpi
TIME_PNG_SIZE = (840, 576)  # 7 x 4.8 in

#: Solids and halfspaces added to the UR5 shelf, clear of its motion: a box, a
#: capsule and a cylinder turned (rpy, quaternion), a sphere, and a halfspace
#: tilted so that no view sees its plane edge-on.  Obstacles 7-11.
UR5_EXTRA = (
    {
        "shape": "box",
        "position": [-0.5, -0.55, 0.45],
        "size": [0.3, 0.12, 0.2],
        "rpy": [0.4, -0.5, 0.7],
    },
    {
        "shape": "capsule",
        "position": [-0.45, 0.6, 0.3],
        "radius": 0.05,
        "length": 0.3,
        "rpy": [0.6, 0.3, 0.0],
    },
    {
        "shape": "cylinder",
        "position": [0.3, -0.65, 0.55],
        "radius": 0.06,
        "length": 0.25,
        "quaternion": [0.2, 0.3, 0.1, 0.9],
    },
    {"shape": "sphere", "position": [-0.3, 0.0, 0.9], "radius": 0.08},
    {"shape": "halfspace", "position": [0.0, 0.0, -0.4], "rpy": [0.3, 0.2, 0.0]},
)
ROTATED_BOX = 6  # index of the turned box in the UR5 scenario (gid "O7")
TILTED_HALFSPACE = 10  # "O11"


def _quick(source: str, via_points: int = 1, extra: tuple = ()) -> planner.Plan:
    """A plan of a spatial scenario with a tiny search budget (possibly infeasible)."""
    data = planner.load_scenario(source).to_dict()
    data["obstacles"] = [*data["obstacles"], *extra]
    data["ga"].update(population=8, generations=2)
    data["trajectory"]["via_points"] = via_points
    return planner.plan(scenario_from_dict(data), seed=0)


@pytest.fixture(scope="module")
def ur5_plan() -> planner.Plan:
    return _quick("builtin:ur5_shelf.toml", extra=UR5_EXTRA)


@pytest.fixture(scope="module")
def panda_plan() -> planner.Plan:
    return _quick("builtin:panda_table.toml", via_points=2)


@pytest.fixture(scope="module")
def spatial_figures(ur5_plan: planner.Plan, panda_plan: planner.Plan) -> dict[str, dict]:
    return {"ur5": render_figures(ur5_plan), "panda": render_figures(panda_plan)}


@pytest.fixture(params=["ur5", "panda"])
def arm(request: pytest.FixtureRequest) -> str:
    return request.param


def _spatial_plan(arm: str, ur5_plan: planner.Plan, panda_plan: planner.Plan) -> planner.Plan:
    return {"ur5": ur5_plan, "panda": panda_plan}[arm]


def _rotation(ob: dict) -> np.ndarray:
    """World rotation of a scenario obstacle table, from first principles."""
    if "quaternion" in ob:
        x, y, z, w = np.asarray(ob["quaternion"], dtype=float) / np.linalg.norm(ob["quaternion"])
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
    r, p, y = ob.get("rpy", (0.0, 0.0, 0.0))
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _box_corners(ob: dict) -> np.ndarray:
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    half = np.asarray(ob["size"], dtype=float) / 2
    return np.asarray(ob["position"], dtype=float) + (signs * half) @ _rotation(ob).T


def _extent(ob: dict) -> tuple[np.ndarray, np.ndarray]:
    """World bounding box of a solid obstacle (exact), ``(lo, hi)``."""
    c = np.asarray(ob["position"], dtype=float)
    if ob["shape"] == "sphere":
        e = np.full(3, ob["radius"])
    elif ob["shape"] == "box":
        pts = _box_corners(ob)
        return pts.min(axis=0), pts.max(axis=0)
    else:
        a = _rotation(ob)[:, 2]
        r, half = ob["radius"], ob["length"] / 2
        side = np.sqrt(1 - a**2) if ob["shape"] == "cylinder" else np.ones(3)
        e = np.abs(a) * half + r * side
    return c - e, c + e


def _views(fig) -> list:
    axes = fig.axes
    assert len(axes) == 3
    return axes


def _ee_path(plan: planner.Plan) -> np.ndarray:
    """The end effector along the densely sampled motion, from pinocchio's frame placements."""
    import pinocchio as pin

    problem = planner.build_problem(plan.scenario)
    spec = plan.scenario.trajectory
    dense = problem.trajectory(plan.genes).sample(spec.samples_per_segment * spec.verify_factor)
    model = problem.robot.model
    data = model.createData()
    out = []
    for q in dense.q[0]:
        pin.framesForwardKinematics(model, data, q)
        out.append(data.oMf[problem.robot.ee_frame_id].translation.copy())
    return np.array(out)


def _polygons(ax, gid: str) -> list[np.ndarray]:
    return [a.get_xy() for a in ax.get_children() if a.get_gid() == gid]


def test_spatial_figures_write(ur5_plan: planner.Plan, tmp_path: Path) -> None:
    assert planner.build_problem(ur5_plan.scenario).spatial
    written = write_figures(ur5_plan, tmp_path)
    assert written == [tmp_path / n for n in FIGURE_NAMES]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(FIGURE_NAMES)
    for path in written:
        _check_png(path)
        with Image.open(path) as img:
            want = VIEWS_PNG_SIZE if path.name == FIGURE_NAMES[0] else TIME_PNG_SIZE
            assert img.size == want, path.name


def test_spatial_views_contain_everything(
    arm: str, ur5_plan: planner.Plan, panda_plan: planner.Plan, spatial_figures: dict
) -> None:
    """One scale, equal aspect, and every view shows the whole path and every solid."""
    p = _spatial_plan(arm, ur5_plan, panda_plan)
    axes = _views(spatial_figures[arm][FIGURE_NAMES[0]])
    ee = _ee_path(p)
    solids = [ob for ob in p.scenario.to_dict()["obstacles"] if ob["shape"] != "halfspace"]
    assert solids
    spans = []
    views = ((0, 1), (0, 2), (1, 2))
    for ax, (h, v), name in zip(axes, views, ("top", "front", "side"), strict=True):
        assert ax.get_title().startswith(name)
        assert ax.get_xlabel() == f"{'xyz'[h]} [m]" and ax.get_ylabel() == f"{'xyz'[v]} [m]"
        lims = [sorted(ax.get_xlim()), sorted(ax.get_ylim())]
        spans += [lims[0][1] - lims[0][0], lims[1][1] - lims[1][0]]
        for k, (lo, hi) in zip((h, v), lims, strict=True):
            assert lo < ee[:, k].min() and ee[:, k].max() < hi, (name, k)
            for ob in solids:
                o_lo, o_hi = _extent(ob)
                assert lo < o_lo[k] and o_hi[k] < hi, (name, k, ob)
            goal = p.scenario.goal.position[k]
            assert lo < goal < hi
        # The drawn path is the end effector's, projected; the goal star at the goal.
        path = next(ln for ln in ax.lines if ln.get_color() == "tab:orange")
        assert np.allclose(path.get_xydata(), ee[:, [h, v]], atol=1e-9)
        star = next(ln for ln in ax.lines if ln.get_marker() == "*")
        assert np.allclose(star.get_xydata(), [np.asarray(p.scenario.goal.position)[[h, v]]])
        box = ax.get_position()  # square on the canvas: equal aspect with equal spans
        fig = ax.figure
        assert box.width * fig.bbox.width == pytest.approx(box.height * fig.bbox.height)
        assert ax.get_aspect() == 1.0
    assert np.allclose(spans, spans[0])  # one scale for all three views
    sizes = [ax.get_position().width for ax in axes]
    assert np.allclose(sizes, sizes[0])


def test_rotated_box_projects_to_its_corners_hull(spatial_figures: dict) -> None:
    """The turned box's polygon in each view is the hull of its 8 corners, projected."""
    from scipy.spatial import ConvexHull

    ob = UR5_EXTRA[0]
    corners = _box_corners(ob)
    axes = _views(spatial_figures["ur5"][FIGURE_NAMES[0]])
    for ax, (h, v) in zip(axes, ((0, 1), (0, 2), (1, 2)), strict=True):
        (drawn,) = _polygons(ax, f"O{ROTATED_BOX + 1}")
        drawn = drawn[:-1] if np.allclose(drawn[0], drawn[-1]) else drawn
        pts = corners[:, [h, v]]
        want = pts[ConvexHull(pts).vertices]
        assert len(drawn) == len(want)
        key = lambda a: sorted(map(tuple, np.round(a, 9)))  # noqa: E731
        assert key(drawn) == key(want)
        x, y = drawn.T  # counter-clockwise, as the hull
        assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0
        # The box is genuinely turned in every view: a hexagon, not a rectangle.
        assert len(drawn) == 6


def test_obstacle_projections() -> None:
    """Each solid's outline against its exact projection."""
    from planner.output.figures import obstacle_projection
    from planner.task.scenario import Obstacle

    # An upright cylinder: a disc from above, a rectangle from the front.
    cyl = Obstacle(shape="cylinder", position=(0.3, 0.25, 0.15), radius=0.04, length=0.3)
    top = obstacle_projection(cyl, 0, 1)
    assert isinstance(top, np.ndarray)
    assert np.allclose(np.linalg.norm(top - [0.3, 0.25], axis=1), 0.04)
    front = obstacle_projection(cyl, 0, 2)
    assert isinstance(front, np.ndarray)
    assert np.allclose(front.min(axis=0), [0.26, 0.0]) and np.allclose(
        front.max(axis=0), [0.34, 0.3]
    )
    # A capsule lying along x: a stadium from above, a disc from its end.
    cap = Obstacle(
        shape="capsule", position=(0.0, 0.0, 0.5), radius=0.1, length=0.4, rpy=(0, np.pi / 2, 0)
    )
    top = obstacle_projection(cap, 0, 1)
    side = obstacle_projection(cap, 1, 2)
    assert isinstance(top, np.ndarray) and isinstance(side, np.ndarray)
    assert np.allclose(top.min(axis=0), [-0.3, -0.1]) and np.allclose(top.max(axis=0), [0.3, 0.1])
    assert np.allclose(np.linalg.norm(side - [0.0, 0.5], axis=1), 0.1)
    # Turned cylinders and capsules: inside their exact bounding boxes, and within
    # the sampling's sagitta of them.
    for table in UR5_EXTRA[1:3]:
        ob = Obstacle(**{k: tuple(v) if isinstance(v, list) else v for k, v in table.items()})
        lo, hi = _extent(table)
        for h, v in ((0, 1), (0, 2), (1, 2)):
            out = obstacle_projection(ob, h, v)
            assert isinstance(out, np.ndarray)
            assert np.all(out.min(axis=0) >= lo[[h, v]] - 1e-12)
            assert np.all(out.max(axis=0) <= hi[[h, v]] + 1e-12)
            assert np.allclose(out.min(axis=0), lo[[h, v]], atol=2e-3 * table["radius"])
            assert np.allclose(out.max(axis=0), hi[[h, v]], atol=2e-3 * table["radius"])
    sphere = Obstacle(shape="sphere", position=(1.0, 2.0, 3.0), radius=0.2)
    c, r = obstacle_projection(sphere, 1, 2)
    assert np.allclose(c, [2.0, 3.0]) and r == 0.2
    with pytest.raises(ValueError, match="no bounded projection"):
        obstacle_projection(Obstacle(shape="halfspace", position=(0.0, 0.0, 0.0)), 0, 2)


def test_convex_hull_matches_scipy() -> None:
    from scipy.spatial import ConvexHull

    from planner.output.figures import convex_hull

    rng = np.random.default_rng(0)
    for _ in range(20):
        pts = rng.normal(size=(30, 2))
        pts = np.concatenate([pts, pts[:3], [[0.0, 0.0]]])  # duplicates, an inner point
        hull = convex_hull(pts)
        want = pts[ConvexHull(pts).vertices]
        assert sorted(map(tuple, hull)) == sorted(map(tuple, want))
        x, y = hull.T
        assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0], [0.5, 0.5]], dtype=float)
    assert sorted(map(tuple, convex_hull(square))) == [(0, 0), (0, 1), (1, 0), (1, 1)]


def test_halfspace_region() -> None:
    from planner.output.figures import halfspace_region
    from planner.task.scenario import Obstacle

    table = Obstacle(shape="halfspace", position=(0.0, 0.0, -0.01))
    assert halfspace_region(table, 0, 1, (-1, 1), (-1, 1)) is None  # seen from above
    front = halfspace_region(table, 0, 2, (-1.0, 1.0), (-0.5, 1.0))
    assert front is not None
    assert sorted(map(tuple, np.round(front, 12))) == [
        (-1, -0.5),
        (-1, -0.01),
        (1, -0.5),
        (1, -0.01),
    ]
    above = Obstacle(shape="halfspace", position=(0.0, 0.0, -2.0))
    empty = halfspace_region(above, 1, 2, (-1.0, 1.0), (-0.5, 1.0))
    assert empty is not None and len(empty) == 0  # below the view
    # A wall x >= 0.3 (normal -x): edge-on from the top and the front, not the side.
    wall = Obstacle(shape="halfspace", position=(0.3, 0.0, 0.0), rpy=(0.0, -np.pi / 2, 0.0))
    assert halfspace_region(wall, 1, 2, (-1, 1), (-1, 1)) is None
    top = halfspace_region(wall, 0, 1, (-1.0, 1.0), (-1.0, 1.0))
    assert (
        top is not None
        and np.allclose(top.min(axis=0), [0.3, -1])
        and np.allclose(top.max(axis=0), 1)
    )
    # Tilted within the front view's plane: the part of the rectangle below the line.
    tilted = Obstacle(shape="halfspace", position=(0.0, 0.0, 0.1), rpy=(0.0, 0.5, 0.0))
    region = halfspace_region(tilted, 0, 2, (-1.0, 1.0), (-1.0, 1.0))
    assert region is not None
    n = np.array([np.sin(0.5), np.cos(0.5)])
    assert np.all(region @ n <= n @ [0.0, 0.1] + 1e-12)
    x, y = region.T
    area = 0.5 * abs(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    g = np.linspace(-1, 1, 801)
    gx, gy = np.meshgrid(g, g)
    inside = (gx * n[0] + gy * n[1] <= n @ [0.0, 0.1]).mean() * 4.0
    assert area == pytest.approx(inside, abs=0.01)


def test_spatial_halfspaces(spatial_figures: dict) -> None:
    """The table is shaded below z = -0.01 in the front and side views only; the tilted
    halfspace nowhere, with a note in the legend."""
    fig = spatial_figures["ur5"][FIGURE_NAMES[0]]
    top, front, side = _views(fig)
    assert not _polygons(top, "O1")
    for ax in (front, side):
        (shade,) = _polygons(ax, "O1")
        (x0, x1), (y0, _) = sorted(ax.get_xlim()), sorted(ax.get_ylim())
        assert np.allclose(shade.min(axis=0), [x0, y0])
        assert np.allclose(shade.max(axis=0), [x1, -0.01])
    for ax in (top, front, side):
        assert not _polygons(ax, f"O{TILTED_HALFSPACE + 1}")
    texts = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "O1: halfspace z ≤ -0.01 m, shaded in the front and side views" in texts
    assert (
        f"O{TILTED_HALFSPACE + 1}: tilted halfspace, not drawn (no view sees it edge-on)" in texts
    )


def test_spatial_path_markers(arm: str, ur5_plan, panda_plan, spatial_figures: dict) -> None:
    """The arm at the start, each via point and the goal, with the legend entries."""
    p = _spatial_plan(arm, ur5_plan, panda_plan)
    fig = spatial_figures[arm][FIGURE_NAMES[0]]
    problem = planner.build_problem(p.scenario)
    traj = problem.trajectory(p.genes)
    ends = np.concatenate([[0.0], np.cumsum(traj.durations[0])])
    m = p.scenario.trajectory.via_points
    texts = [t.get_text() for t in fig.legends[0].get_texts()]
    arms = [t for t in texts if t.startswith("arm at ")]
    assert (
        len(arms) == m + 2
        and arms[0].startswith("arm at start")
        and arms[-1].startswith("arm at goal")
    )
    assert texts[0].startswith("end-effector path") and "base" in texts
    tips = _tip_positions(problem, traj.at(ends).q[0])
    for ax in _views(fig):
        h, v = _axes_of(ax)
        skeletons = [ln for ln in ax.lines if ln.get_linestyle() == "-" and ln.get_alpha() == 0.55]
        assert len(skeletons) == m + 2
        for sk, tip in zip(skeletons, tips, strict=True):
            xy = sk.get_xydata()
            assert np.allclose(xy[0], 0.0)  # from the base ...
            assert len(xy) == problem.robot.nq + 2  # ... through every joint origin ...
            assert np.allclose(xy[-1], tip[[h, v]], atol=1e-9)  # ... to the end effector


def _axes_of(ax) -> tuple[int, int]:
    return "xyz".index(ax.get_xlabel()[0]), "xyz".index(ax.get_ylabel()[0])


def _tip_positions(problem, q: np.ndarray) -> np.ndarray:
    import pinocchio as pin

    model = problem.robot.model
    data = model.createData()
    out = []
    for qk in q:
        pin.framesForwardKinematics(model, data, qk)
        out.append(data.oMf[problem.robot.ee_frame_id].translation.copy())
    return np.array(out)


def test_spatial_time_figures(arm: str, ur5_plan, panda_plan, spatial_figures: dict) -> None:
    """One curve per joint, named after the robot's joints; torque limits shared per value."""
    p = _spatial_plan(arm, ur5_plan, panda_plan)
    problem = planner.build_problem(p.scenario)
    robot = problem.robot
    n, m = robot.nq, p.scenario.trajectory.via_points
    assert n == {"ur5": 6, "panda": 7}[arm]
    figs = spatial_figures[arm]
    for name in FIGURE_NAMES[1:5]:
        ax = figs[name].axes[0]
        curves = [ln for ln in ax.lines if ln.get_label().startswith("joint ")]
        assert [c.get_label() for c in curves] == [
            f"joint {i + 1}: {robot.joint_names[i]}" for i in range(n)
        ]
        colours = [c.get_color() for c in curves]
        assert len(set(colours)) == n and "red" not in colours
        dots = [ln for ln in ax.lines if ln.get_label().startswith("via point")]
        assert len(dots) == 1 and len(dots[0].get_xdata()) == n * m
    ax = figs["fig10_torques.png"].axes[0]
    limit_lines = [ln for ln in ax.lines if "limit" in ln.get_label()]
    distinct = sorted(set(robot.torque_limits.tolist()))
    assert sorted(abs(float(ln.get_ydata()[0])) for ln in limit_lines) == distinct
    levels = sorted(
        abs(float(ln.get_ydata()[0]))
        for ln in ax.lines
        if ln.get_linestyle() != "-" and len(ln.get_ydata()) == 2 and np.ptp(ln.get_ydata()) == 0
    )
    assert levels == sorted(np.repeat(distinct, 2).tolist())
    styles = {ln.get_linestyle() for ln in limit_lines}
    assert len(styles) == len(distinct)  # each shared limit its own dashes


def test_spatial_layout(arm: str, spatial_figures: dict) -> None:
    """Every figure's PNG (the canvas, drawn once here); Figs 7-13 laid out as for planar
    arms; Fig. 6: the views, titles and legend all fit, apart."""
    figs = spatial_figures[arm]
    for name, fig in figs.items():
        img = Image.open(io.BytesIO(_png(fig)))
        img.load()
        assert img.size == (VIEWS_PNG_SIZE if name == FIGURE_NAMES[0] else TIME_PNG_SIZE), name
        assert float(np.var(np.asarray(img, dtype=float))) > 0.0, name
        if name != FIGURE_NAMES[0]:
            _check_layout(name, fig, draw=False)
    fig = figs[FIGURE_NAMES[0]]
    r = fig.canvas.get_renderer()
    width, height = fig.bbox.width, fig.bbox.height
    pad = 3 / 72 * fig.dpi
    whole = fig.get_tightbbox(r).transformed(fig.dpi_scale_trans)
    assert whole.x0 >= -0.5 and whole.y0 >= -0.5
    assert whole.x1 <= width + 0.5 and whole.y1 <= height + 0.5
    assert whole.x0 <= 2 * pad and width - whole.x1 <= 2 * pad and height - whole.y1 <= 2 * pad
    axes = _views(fig)
    boxes = [ax.get_tightbbox(r) for ax in axes]
    for a, b in itertools.pairwise(boxes):
        assert a.x1 < b.x0  # side by side, decorations apart
    (title,) = fig.texts
    tbox = title.get_window_extent(r)
    assert tbox.y1 <= height and title.get_text().startswith("Fig. 6")
    labelpad = axes[0].xaxis.labelpad * fig.dpi / 72
    for ax, box in zip(axes, boxes, strict=True):
        assert not tbox.overlaps(box)
        view = ax.title.get_window_extent(r)
        assert view.y0 > ax.bbox.y1
        xticks = _in_view(ax.get_xticks(), ax.get_xticklabels(), ax.get_xlim())
        assert len(xticks) >= 3
        xlabel = ax.xaxis.label.get_window_extent(r)
        below = min(min(t.get_window_extent(r).y0 for t in xticks), ax.bbox.y0)
        assert below - xlabel.y1 == pytest.approx(labelpad, abs=1.0)
        for legend in fig.legends:
            assert not legend.get_window_extent(r).overlaps(box)
    (legend,) = fig.legends
    lbox = legend.get_window_extent(r)
    assert lbox.x0 >= 0 and lbox.y0 >= 0 and lbox.x1 <= width and lbox.y1 <= height
