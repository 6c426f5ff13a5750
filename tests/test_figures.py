"""Figures 6-13: eight valid, non-blank PNG files, written atomically, with labels that fit."""

from __future__ import annotations

import dataclasses
import io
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


def _check_layout(name: str, fig) -> None:
    """Everything is on the canvas, nothing overlaps, and the margins are tight."""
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
