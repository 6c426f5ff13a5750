"""``trajectory.retime`` / ``planner plan --retime``: the retimed plan through the pipeline.

The scenario key and the CLI flag, :func:`planner.plan`'s choice between the
search's plan and its retiming, result.json (the retimed trajectory and a
``"retiming"`` block; byte for byte the same as before without retiming),
Tables 1 and 2, the figures and the replay of a retimed plan.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import re
import tomllib

import numpy as np
import pytest

import planner
from planner.cli import main
from planner.exceptions import ResultError, ScenarioError
from planner.model.kinematics import point_positions_xy
from planner.model.planar_arm import PlanarArm, write_planar_arm
from planner.output.figures import FIGURE_NAMES, render_figures
from planner.output.replay import load_result, result_from_dict
from planner.output.report import (
    format_tables,
    plan_key_states,
    result_dict,
    result_text,
    timing_dict,
)
from planner.output.viewer import ReplayScene
from planner.planning import Retiming, matching_density
from planner.task import retiming as retiming_module
from planner.task.objective import evaluate_plan_trajectory
from planner.task.retiming import Retimed
from planner.task.scenario import load_scenario, scenario_from_dict, scenario_toml
from planner.task.trajectory import Trajectory

pytest.importorskip("toppra")


def _toppra(sc: planner.Scenario) -> planner.Scenario:
    return sc.replace(trajectory=dataclasses.replace(sc.trajectory, retime="toppra"))


def _plan_cli(out, *extra: str) -> int:
    return main(["plan", "--out", str(out), "--quiet", "--no-figures", *extra])


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """``planner plan`` on the paper's default scenario (seed 0, its full budget, about
    1 s a run): without --retime, with --retime none and with --retime toppra (and its
    HTML replay)."""
    tmp = tmp_path_factory.mktemp("retime-cli")
    codes = {
        "default": _plan_cli(tmp / "default"),
        "none": _plan_cli(tmp / "none", "--retime", "none"),
        "toppra": _plan_cli(
            tmp / "toppra", "--retime", "toppra", "--html", str(tmp / "toppra.html")
        ),
    }
    return tmp, codes


def _data(runs, name: str) -> dict:
    tmp, _ = runs
    return json.loads((tmp / name / "result.json").read_text("utf-8"))


@pytest.fixture(scope="module")
def retimed_plan():
    """The same plan as the CLI's --retime toppra run, through the API."""
    return planner.plan(_toppra(planner.load_scenario()), seed=0)


# ------------------------------------------------------------------ the scenario key


@pytest.mark.parametrize("bad", ["topra", "TOPPRA", "", "yes"])
def test_a_bad_retime_value_is_rejected_naming_it_and_the_valid_ones(bad):
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict({"trajectory": {"retime": bad}})
    assert err.value.key == "trajectory.retime"
    message = str(err.value)
    assert f"{bad!r} is not valid" in message
    assert "'none', 'toppra'" in message
    with pytest.raises(ScenarioError, match=r"trajectory\.retime.*must be a string"):
        scenario_from_dict({"trajectory": {"retime": True}})


def test_a_bad_retime_in_a_scenario_file_exits_2_before_any_work(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[trajectory]\nretime = "topra"\n')
    assert main(["plan", "--scenario", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "trajectory.retime" in err[0] and "'topra'" in err[0] and "'toppra'" in err[0]
    assert not (tmp_path / "o" / "result.json").exists()
    with pytest.raises(SystemExit) as info:  # the flag takes only the methods
        main(["plan", "--retime", "topra"])
    assert info.value.code == 2


def test_the_default_retime_is_left_out_of_the_scenario_data():
    """Without retiming the scenario's data (result.json, sweep hashes) is as before the key."""
    sc = planner.load_scenario()
    assert sc.trajectory.retime == "none"
    assert "retime" not in sc.to_dict()["trajectory"]
    assert "retime" not in scenario_toml(sc)
    toppra = _toppra(sc)
    assert toppra.to_dict()["trajectory"]["retime"] == "toppra"
    assert scenario_from_dict(toppra.to_dict()) == toppra
    text = scenario_toml(toppra)  # and through TOML text
    assert 'retime = "toppra"' in text
    assert scenario_from_dict(tomllib.loads(text)) == toppra
    assert scenario_from_dict(tomllib.loads(scenario_toml(sc))) == sc


def test_sweep_grid_forwards_the_key(tmp_path):
    from planner.sweep.spec import spec_from_dict

    base = {"scenarios": ["builtin:paper.toml"], "seeds": [0], "optimizers": ["default"]}
    plain = spec_from_dict(base)
    grid = spec_from_dict({**base, "grid": {"trajectory.retime": ["none", "toppra"]}})
    none, toppra = grid.tasks
    assert none.variant_hash == plain.tasks[0].variant_hash  # "none" is the scenario as it was
    assert toppra.variant_hash != none.variant_hash
    assert toppra.scenario.trajectory.retime == "toppra"


def test_a_retimed_sweep_task_stores_the_retimed_plan(retimed_plan):
    from planner.sweep.engine import run_task
    from planner.sweep.spec import spec_from_dict

    spec = spec_from_dict(
        {
            "scenarios": ["builtin:paper.toml"],
            "seeds": [0],
            "optimizers": ["default"],
            "grid": {"trajectory.retime": ["toppra"]},
        }
    )
    (task,) = spec.tasks
    row = run_task(task, spec.spec_hash)
    assert row["status"] == "ok" and row["verified"] == 1, row.get("error")
    assert row["penalty"] == retimed_plan.evaluation.penalty
    assert row["t_total"] == retimed_plan.retiming.duration
    assert row["result_json"] == result_text(result_dict(retimed_plan))


def test_toppra_missing_is_a_bad_input_before_the_search(tmp_path, capsys, monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "toppra" else real(name, *a)
    )
    assert _plan_cli(tmp_path / "o", "--retime", "toppra") == 2
    err = capsys.readouterr().err
    assert "trajectory.retime" in err and "pip install 'planner[baselines]'" in err
    assert not (tmp_path / "o" / "result.json").exists()
    with pytest.raises(ScenarioError, match="toppra"):
        planner.plan(_toppra(planner.load_scenario()), seed=0)


def test_matching_density_samples_as_densely_as_the_plan():
    sc = planner.load_scenario()  # one via point: plans of 2 segments
    two = Trajectory(coefficients=np.zeros((1, 2, 3, 6)), durations=np.ones((1, 2)))
    many = Trajectory(coefficients=np.zeros((1, 999, 3, 6)), durations=np.ones((1, 999)))
    assert matching_density(sc, two, 500) == 500  # a plan's own density, unchanged
    assert matching_density(sc, many, 500) == 2  # 999 x 2 >= 2 x 500
    assert matching_density(sc, many, 50) == 1
    assert all(matching_density(sc, many, k) * 999 >= 2 * k for k in range(1, 2000))


# ------------------------------------------------------------------ the CLI's result.json


def test_retime_none_is_byte_for_byte_the_plan_without_the_flag(runs):
    tmp, codes = runs
    assert codes["default"] == codes["none"] == 0
    default = (tmp / "default" / "result.json").read_bytes()
    assert (tmp / "none" / "result.json").read_bytes() == default
    data = json.loads(default)
    assert "retiming" not in data and "retime" not in data["scenario"]["trajectory"]
    assert "retime_seconds" not in json.loads((tmp / "none" / "timing.json").read_text())


def test_retime_toppra_writes_the_retimed_plan(runs):
    tmp, codes = runs
    assert codes["toppra"] == 0
    plain, data = _data(runs, "none"), _data(runs, "toppra")
    assert data["scenario"]["trajectory"]["retime"] == "toppra"
    r = data["retiming"]
    assert r["status"] == "retimed" and r["reason"] == "" and r["verified"]
    assert "seconds" not in r  # a wall time: timing.json's, so result.json stays reproducible
    assert json.loads((tmp / "toppra" / "timing.json").read_text())["retime_seconds"] > 0
    # the trajectory block is the retimed one: many more, shorter segments
    before, after = plain["trajectory"], data["trajectory"]
    assert len(before["durations"]) == 2
    assert len(after["durations"]) == r["segments"] > 500
    t_before, t_after = sum(before["durations"]), sum(after["durations"])
    assert r["original_duration"] == pytest.approx(t_before, abs=1e-12)
    assert t_after == pytest.approx(r["duration"], abs=1e-12)
    assert t_after < 0.7 * t_before  # 1.80 s -> 1.15 s
    # the same start and goal, at rest at both ends
    retimed = result_from_dict(data).trajectory
    searched = result_from_dict(plain).trajectory
    ends = retimed.at(np.array([0.0, t_after]))
    goal = searched.at(np.array([0.0, t_before]))
    np.testing.assert_allclose(ends.q, goal.q, atol=1e-9)
    np.testing.assert_allclose(ends.qd, 0.0, atol=1e-9)
    robot = planner.build_problem(load_scenario()).robot
    tip = point_positions_xy(robot, ends.q[0, 1])[-1]
    np.testing.assert_allclose(tip, load_scenario().goal.position, atol=1e-9)  # E at the goal
    # every index, the verification and Table 1 are the retimed trajectory's
    assert data["verification"]["passed"] and data["feasible"]
    assert data["verification"]["n_samples"] >= plain["verification"]["n_samples"]
    assert data["indices"]["t_total"] == pytest.approx(t_after, abs=1e-12)
    assert data["indices"]["penalty"] == r["penalty"] < r["original_penalty"]
    assert r["original_penalty"] == plain["indices"]["penalty"]
    assert plain["indices"]["penalty"] - data["indices"]["penalty"] > 2.0  # 24.24 -> 21.64
    assert data["key_states"]["times"] == [0.0, *r["via_times"], t_after]
    # time-optimal: joint 1 at its limit (less TOPP-RA's margin) somewhere, where it was not
    assert data["key_states"]["max_abs_tau"][0] == pytest.approx(50.0 * (1 - r["margin"]))
    assert plain["key_states"]["max_abs_tau"][1] < 29.0 < data["key_states"]["max_abs_tau"][1]
    # the price of time-optimality: torque steps at TOPP-RA's switches, where the plan had none
    assert max(plain["key_states"]["max_abs_tau_jump"]) < 1e-9
    assert max(data["key_states"]["max_abs_tau_jump"]) > 10.0
    rates = data["key_states"]["max_abs_tau_rate"], plain["key_states"]["max_abs_tau_rate"]
    assert max(rates[0]) > max(rates[1])
    # the search is the same: its genes, history and rank
    for key in ("genes", "history", "evaluations", "candidate_rank", "seed"):
        assert data[key] == plain[key], key


def test_retimed_result_reads_back_and_evaluates_to_its_indices(runs):
    tmp, _ = runs
    data = _data(runs, "toppra")
    loaded = load_result(tmp / "toppra" / "result.json")
    assert loaded.scenario.trajectory.retime == "toppra"
    assert loaded.duration == pytest.approx(data["retiming"]["duration"], abs=1e-12)
    problem = planner.build_problem(loaded.scenario)
    genes = np.array(list(loaded.genes.values()))
    # the genes are the search's: planner.evaluate gives the unretimed plan's indices
    assert planner.evaluate(loaded.scenario, genes).penalty == pytest.approx(
        data["retiming"]["original_penalty"], rel=1e-12
    )
    # and the stored trajectory gives the stored indices
    k = matching_density(loaded.scenario, loaded.trajectory, 50)
    e = evaluate_plan_trajectory(problem, genes, loaded.trajectory, k)
    assert e.penalty == pytest.approx(data["indices"]["penalty"], rel=1e-12)
    assert e.t_total == pytest.approx(data["indices"]["t_total"], rel=1e-12)
    # the via point is where the retimed motion passes the plan's via configuration
    (via,) = loaded.via_times
    q_via = [loaded.genes[f"theta{i}"] for i in (1, 2, 3)]
    np.testing.assert_allclose(loaded.trajectory.at(np.array([via])).q[0, 0], q_via, atol=1e-9)


def test_retimed_result_is_reproducible_and_the_api_s(runs, retimed_plan):
    """planner.plan gives the CLI's result.json byte for byte (so a rerun does too)."""
    tmp, _ = runs
    text = (tmp / "toppra" / "result.json").read_text("utf-8")
    assert result_text(result_dict(retimed_plan)) == text
    assert "retime_seconds" in timing_dict(retimed_plan)


def test_a_bad_retiming_block_is_a_clear_error(runs):
    data = _data(runs, "toppra")
    data["retiming"]["via_times"] = [5.0]
    with pytest.raises(ResultError, match="via_times"):
        result_from_dict(data)
    data["retiming"] = "yes"
    with pytest.raises(ResultError, match="'retiming' must be an object"):
        result_from_dict(data)


def test_the_retimed_replay_builds(runs):
    tmp, _ = runs
    page = (tmp / "toppra.html").read_text("utf-8")
    loaded = load_result(tmp / "toppra" / "result.json")
    block = re.search(
        r'<script id="planner-replay-data" type="application/json">(.*?)</script>', page, re.S
    )
    assert block, "the replay data block is missing"
    assert json.loads(block.group(1))["duration"] == pytest.approx(loaded.duration)
    scene = ReplayScene(loaded)
    assert scene.frames.times[-1] == pytest.approx(loaded.duration)
    assert scene.via_markers.shape == (1, 3)  # one via point, not one per segment
    assert not scene.frames.contact.any()
    out = tmp / "again.html"
    assert main(["replay", str(tmp / "toppra" / "result.json"), "--html", str(out)]) == 0
    assert out.stat().st_size > 100_000


# ------------------------------------------------------------------ the Plan and its report


def test_the_plan_is_the_retimed_trajectory(retimed_plan):
    p = retimed_plan
    r = p.retiming
    assert isinstance(r, Retiming) and r.retimed and p.retimed and p.feasible
    assert p.trajectory.durations.shape[1] == r.segments
    assert float(p.trajectory.total_time[0]) == r.duration == p.evaluation.t_total
    assert p.verification.passed and p.verification.n_samples >= 1001
    assert r.max_torque_ratio <= 1.0 and r.margin > 0 and r.grid_points > 500
    # the genes stay the search's: their trajectory is the one before retiming
    genes_traj = planner.build_problem(p.scenario).trajectory(p.genes)
    assert float(genes_traj.total_time[0]) == r.original_duration > r.duration
    np.testing.assert_allclose(p.key_times, [0.0, *r.via_times, r.duration])


def test_tables_say_it_was_retimed_only_when_it_was(retimed_plan):
    retimed = dict(retimed_plan.table2())
    assert retimed["F_penalty"] == f"{retimed_plan.evaluation.penalty:.3f}"
    assert retimed["path traveling time [s]"] == f"{retimed_plan.retiming.duration:.3f}"
    assert retimed["retimed (toppra) from time [s]"] == (
        f"{retimed_plan.retiming.original_duration:.3f}"
    )
    ks = plan_key_states(retimed_plan)
    assert retimed["max torque rate [N·m/s]"] == f"{ks.max_abs_tau_rate.max():.3f}"
    assert retimed["max torque step at a knot [N·m]"] == f"{ks.max_abs_tau_jump.max():.3f}"
    text = format_tables(retimed_plan)
    assert "retimed (toppra) from time [s]" in text
    assert f"via (t={retimed_plan.retiming.via_times[0]:.3f} s)" in text
    plain = dataclasses.replace(retimed_plan, retiming=None, trajectory=None)
    assert not any("retimed" in label for label, _ in plain.table2())
    assert "retimed" not in format_tables(plain)


def test_figures_show_the_retimed_motion(retimed_plan):
    p = retimed_plan
    figs = render_figures(p)
    (via,) = p.retiming.via_times
    for name in FIGURE_NAMES[1:5]:
        ax = figs[name].axes[0]
        assert ax.get_title().endswith("(retimed)")
        assert ax.get_xlim()[1] == pytest.approx(p.retiming.duration)
        curves = [ln for ln in ax.lines if ln.get_label() == "joint 1"]
        assert curves[0].get_xdata()[-1] == pytest.approx(p.retiming.duration)
        dots = [ln for ln in ax.lines if ln.get_label().startswith("via point")]
        assert np.allclose(dots[0].get_xdata(), via)
    # the torque curves are TOPP-RA's: at (the margin below) joint 1's limit
    torques = next(
        ln for ln in figs["fig10_torques.png"].axes[0].lines if ln.get_label() == "joint 1"
    )
    assert np.abs(torques.get_ydata()).max() == pytest.approx(
        50.0 * (1 - p.retiming.margin), rel=1e-4
    )
    assert "(retimed)" in figs["fig06_path.png"].axes[0].get_title()


# ------------------------------------------------------- when the retiming is not the plan


def _weak_elbow(tmp_path) -> planner.Scenario:
    """The paper's arm with a 2 N·m joint 2, too weak to hold it at the start: no retiming."""
    urdf = write_planar_arm(
        PlanarArm(lengths=(1.2, 0.9, 0.7), tip_masses=(1.1, 0.8, 0.6), efforts=(50.0, 2.0, 10.0)),
        tmp_path / "weak.urdf",
    )
    sc = planner.load_scenario()
    return _toppra(
        sc.replace(
            robot=dataclasses.replace(sc.robot, urdf=str(urdf)),
            ga=dataclasses.replace(sc.ga, population=12, generations=6),
        )
    )


def test_a_retime_error_is_recorded_and_the_search_s_plan_kept(tmp_path):
    sc = _weak_elbow(tmp_path)
    p = planner.plan(sc, seed=0)  # does not raise
    r = p.retiming
    assert r is not None and r.status == "failed" and not p.retimed
    assert "no retiming" in r.reason and r.toppra_status and r.duration is None
    problem = planner.build_problem(sc)
    np.testing.assert_array_equal(
        p.trajectory.coefficients, problem.trajectory(p.genes).coefficients
    )
    assert p.evaluation == planner.evaluate(problem, p.genes)
    data = result_dict(p)
    assert data["retiming"]["status"] == "failed" and len(data["trajectory"]["durations"]) == 2
    assert result_from_dict(data).via_times.shape == (1,)  # the segment end, as ever


def test_a_worse_retiming_is_rejected(monkeypatch):
    """A retimed trajectory with a higher F_penalty (the plan, twice as slow) is not taken."""

    def slow(problem, trajectory, **kw):
        c = trajectory.coefficients.copy()
        c *= 0.5 ** np.arange(6)  # q(t / 2)
        slowed = Trajectory(coefficients=c, durations=2 * trajectory.durations)
        return Retimed(slowed, float(trajectory.total_time[0]), 0.002, 2, 0.5, "Ok", 0.0, (1.0,))

    monkeypatch.setattr(retiming_module, "retime", slow)
    p = planner.plan(_toppra(planner.load_scenario()), seed=0)  # a verified plan
    assert p.verification.passed
    r = p.retiming
    assert r.status == "rejected" and r.verified and "worse" in r.reason
    assert r.penalty > r.original_penalty and r.duration == pytest.approx(2 * r.original_duration)
    assert p.evaluation.penalty == r.original_penalty  # the search's plan
    assert p.trajectory.durations.shape == (1, 2)
    assert "retimed" not in format_tables(p)


def test_a_retiming_that_fails_verification_is_rejected(monkeypatch):
    """A retimed trajectory that touches an obstacle is not taken, and the reason names it."""
    from plans import COLLIDING_GENES

    def colliding(problem, trajectory, **kw):
        bad = problem.trajectory(COLLIDING_GENES)
        return Retimed(bad, float(trajectory.total_time[0]), 0.002, 2, 0.5, "Ok", 0.0, (1.0,))

    monkeypatch.setattr(retiming_module, "retime", colliding)
    p = planner.plan(_toppra(planner.load_scenario()), seed=0)  # a verified plan
    assert p.verification.passed
    r = p.retiming
    assert r.status == "rejected" and not r.verified
    assert "failed the dense verification" in r.reason and "touches obstacle" in r.reason
    assert p.trajectory.durations.shape == (1, 2)


def test_a_retiming_status_is_one_of_the_four():
    with pytest.raises(ValueError, match="retimed, rejected, failed, skipped"):
        Retiming(
            method="toppra", status="ok", reason="", original_duration=1.0, original_penalty=1.0
        )
