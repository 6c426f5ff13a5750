"""Figures 6-13: eight valid, non-blank PNG files, written atomically."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

import planner
from planner.output.figures import FIGURE_NAMES, figure_names, render_figures, write_figures
from planner.search import GenerationStats

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _small_scenario(via_points: int = 1) -> planner.Scenario:
    sc = planner.load_scenario()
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
