"""Sweeps: the spec, the results database, a real 2-worker Dask LocalCluster, the report.

The cluster tests plan the paper's scenario at a small budget (population 8,
2 generations: well under a second per plan) so that a sweep of a handful of
tasks exercises every path: results arriving, resuming, a killed worker, a
failing task, a bad spec.
"""

from __future__ import annotations

import json
import math
import os
import signal
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from waiting import until

import planner
from planner.cli import main
from planner.output.sweep_report import quantile, sweep_report
from planner.sweep import ResultsDB, SweepSpecError, load_spec, run_sweep, spec_from_dict

SMALL = {"ga.population": [8], "ga.generations": [2]}


def small_spec(**extra) -> dict:
    data = {
        "scenarios": ["builtin:paper.toml"],
        "seeds": {"start": 0, "count": 2},
        "optimizers": ["default", "paper"],
        "grid": dict(SMALL),
    }
    data.update(extra)
    return data


def write_spec(path, data: dict) -> None:
    """The spec as TOML (the tests' specs hold lists, tables and strings only)."""

    def value(v):
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + "}"
        return repr(v)

    lines = [f"{k} = {value(v)}" for k, v in data.items() if k not in ("grid", "variants")]
    if "grid" in data:
        lines.append("[grid]")
        lines += [f"{json.dumps(k)} = {value(v)}" for k, v in data["grid"].items()]
    for variant in data.get("variants", []):
        lines.append("[[variants]]")
        lines += [f"{k} = {value(v)}" for k, v in variant.items()]
    path.write_text("\n".join(lines) + "\n")


# -- the spec ------------------------------------------------------------------------------


def test_spec_is_the_cross_product_in_order():
    spec = spec_from_dict(small_spec(grid={**SMALL, "robot.link_radius": [0.03, 0.05]}))
    tasks = spec.tasks
    assert len(tasks) == 2 * 2 * 2  # radii x optimizers x seeds
    assert [(t.values["robot.link_radius"], t.optimizer, t.seed) for t in tasks] == [
        (r, o, s) for r in (0.03, 0.05) for o in ("default", "paper") for s in (0, 1)
    ]
    assert {t.scenario.robot.link_radius for t in tasks} == {0.03, 0.05}
    assert all(t.scenario.ga.population == 8 and t.scenario.ga.generations == 2 for t in tasks)
    # a task's identity is its content: variant, seed, optimizer
    assert len({t.key for t in tasks}) == len(tasks)
    assert len({t.variant_hash for t in tasks}) == 2
    # single-valued grid keys stay out of the label, the varied one is in it
    assert tasks[0].label == "paper robot.link_radius=0.03"
    again = spec_from_dict(small_spec(grid={**SMALL, "robot.link_radius": [0.03, 0.05]}))
    assert [t.key for t in again.tasks] == [t.key for t in tasks]
    assert again.spec_hash == spec.spec_hash
    other = spec_from_dict(small_spec(seeds=[0, 1, 2]))
    assert other.spec_hash != spec.spec_hash


def test_spec_variant_hash_follows_the_urdf_bytes(tmp_path):
    urdf = planner.load_scenario().urdf_path().read_text()
    (tmp_path / "arm.urdf").write_text(urdf)
    data = small_spec(variants=[{"urdf": "arm.urdf"}])
    first = spec_from_dict(data, tmp_path)
    assert first.tasks[0].values["variant"] == "arm"
    assert first.tasks[0].urdf_hash is not None
    assert list(first.urdfs.values()) == [urdf.encode()]
    (tmp_path / "arm.urdf").write_text(urdf.replace("<robot", "<!-- edited -->\n<robot", 1))
    second = spec_from_dict(data, tmp_path)
    assert first.tasks[0].variant_hash != second.tasks[0].variant_hash


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"extra": 1}, "extra"),
        ({"seeds": {"start": 0}}, "seeds.count"),
        ({"seeds": [0, 0]}, "seeds"),
        ({"seeds": [-1]}, "seeds"),
        ({"optimizers": ["fast"]}, "optimizers"),
        ({"scenarios": ["nowhere.toml"]}, "scenarios[0]"),
        ({"grid": {"robot.link_radius": [-0.1]}}, "grid.robot.link_radius"),
        ({"grid": {"ga.seed": [1]}}, "grid.ga.seed"),
        ({"grid": {"robot": [1]}}, "grid.robot"),
        ({"grid": {"robot.link_radius": []}}, "grid.robot.link_radius"),
        ({"variants": [{"urdf": "missing.urdf"}]}, "variants[0].urdf"),
        ({"variants": [{"file": "x"}]}, "variants[0].file"),
    ],
)
def test_bad_spec_names_the_key(tmp_path, change, key):
    with pytest.raises(SweepSpecError) as err:
        spec_from_dict({**small_spec(), **change}, tmp_path)
    assert err.value.key == key
    assert f"sweep spec key '{key}'" in str(err.value)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "cannot read"),
        (b"seeds = [0", "not valid TOML"),
        (b"\r", "not valid TOML"),  # a lone CR, as tomllib reads the bytes
        (
            b"seeds = [0] # \xe9t\xe9\n",
            "not UTF-8 text, as TOML files are: byte 0xe9 at offset 14",
        ),
    ],
)
def test_spec_file_errors_name_the_file(tmp_path, content, message):
    path = tmp_path / "spec.toml"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(SweepSpecError, match=message) as err:
        load_spec(path)
    assert str(path) in str(err.value)


def test_a_variant_that_is_no_robot_is_rejected_before_any_task(tmp_path, capsys):
    """A malformed variant URDF, or a spatial arm for the planar paper task: the
    spec key in one line, no task run, no database; each robot loaded once."""
    bad = tmp_path / "broken.urdf"
    bad.write_text("<robot name='x'><link name='base'/></robot>")  # no joint
    path = tmp_path / "spec.toml"
    for urdf, reason in (
        (str(bad), "at least one revolute joint"),
        ("example-robot-data:ur5", ""),
    ):
        variants = [{"urdf": "builtin:planar3r.urdf", "name": "ok"}, {"urdf": urdf, "name": "x"}]
        data = small_spec(variants=variants)
        with pytest.raises(SweepSpecError) as err:
            spec_from_dict(data, tmp_path)
        assert err.value.key == "variants[1].urdf" and reason in str(err.value)
        write_spec(path, data)
        db = tmp_path / "runs.db"
        assert main(["sweep", str(path), "--db", str(db)]) == 2
        assert len(capsys.readouterr().err.strip().splitlines()) == 1
        assert not db.exists()
    # a task's own check of the robot, up front too: two torque-rate bounds for three joints
    with pytest.raises(SweepSpecError, match=r"max_torque_rate.*2 values for an arm of 3"):
        spec_from_dict(
            small_spec(grid={"constraints.max_torque_rate": [[100.0, 200.0]]}), tmp_path
        )


def test_bad_spec_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys):
    path = tmp_path / "spec.toml"
    write_spec(path, small_spec(optimizers=["default", "fastest"]))
    db = tmp_path / "runs.db"
    assert main(["sweep", str(path), "--db", str(db)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'optimizers'" in err and "fastest" in err, err
    assert not db.exists()


# -- the database --------------------------------------------------------------------------


def _row(task: str, status: str = "ok", **values) -> dict:
    row = {
        "task": task,
        "spec_hash": "s",
        "variant_hash": "v",
        "label": "paper",
        "key_values": json.dumps({"scenario": "p", "variant": None}),
        "seed": 0,
        "optimizer": "default",
        "status": status,
        "finished_at": "2026-12-17T00:00:00+00:00",
    }
    row.update(values)
    return row


def test_database_keeps_rows_across_connections_and_replaces_failed_ones(tmp_path):
    path = tmp_path / "runs.db"
    with ResultsDB(path) as db:
        db.write(_row("a", penalty=25.0, verified=1))
        db.write(_row("b", status="failed", error="boom"))
        assert db.done() == {"a"}
    with ResultsDB(path) as db:  # a new connection sees every committed row
        assert db.count() == 2 and db.done({"a", "b", "c"}) == {"a"}
        db.write(_row("b", penalty=24.5, verified=1))
        rows = {r["task"]: r for r in db.rows()}
        assert rows["b"]["status"] == "ok" and rows["b"]["error"] is None
        assert db.count() == 2
        with pytest.raises(ValueError, match="no column colour"):
            db.write(_row("c", colour="red"))
    other = tmp_path / "other.db"
    con = sqlite3.connect(other)
    con.execute("CREATE TABLE runs (task TEXT)")
    con.commit()
    con.close()
    with pytest.raises(sqlite3.DatabaseError, match="not a sweep database"):
        ResultsDB(other)


# -- the report ----------------------------------------------------------------------------


def test_quantile_keeps_infinite_runs_in_order():
    assert quantile([3.0, 1.0, 2.0], 0.5) == 2.0
    assert quantile([1.0, 2.0, 3.0, 4.0], 0.25) == pytest.approx(1.75)
    assert quantile([1.0, math.inf, math.inf], 0.5) == math.inf
    assert quantile([1.0, 2.0, math.inf], 0.25) == pytest.approx(1.5)
    assert math.isnan(quantile([], 0.5))


def test_report_cells_by_hand(tmp_path):
    rows = [
        _row("1", penalty=30.0, verified=1, task_seconds=1.0),
        _row("2", penalty=20.0, verified=1, task_seconds=3.0),
        _row("3", penalty=10.0, verified=0, task_seconds=2.0),  # not verified: +inf
        _row("4", status="failed", error="boom", task_seconds=None),
    ]
    for r in rows:
        r["key_values"] = json.loads(r["key_values"])
        r.setdefault("result_json", None)
    (cell,) = sweep_report(rows).cells
    assert (cell.runs, cell.failed, cell.verified_share) == (4, 1, 0.5)
    # scores 20, 30, inf, inf: median between 30 and inf, q1 = 20 + 0.75 * 10
    assert cell.median == math.inf and cell.q1 == pytest.approx(27.5)
    assert cell.best == 20.0 and cell.seconds == 2.0
    rep = sweep_report(rows)
    assert "paper" in rep.text() and "50 %" in rep.markdown()


# -- a real 2-worker LocalCluster ------------------------------------------------------------


@pytest.fixture(scope="module")
def cluster():
    """Two worker processes; each test's sweep is this process's only client of it."""
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",  # a free port: no clash with another cluster
        env={"PLANNER_NUM_THREADS": "1"},
    ) as c:
        yield c, None


def _worker_pids(c) -> list[int]:
    return [nanny.process.pid for nanny in c.workers.values() if nanny.process is not None]


def test_sweep_plans_as_planner_plan_does_and_resumes(cluster, tmp_path):
    c, _ = cluster
    spec = spec_from_dict(small_spec())
    path = tmp_path / "runs.db"
    with ResultsDB(path) as db:
        first = run_sweep(spec, db, scheduler=c.scheduler_address)
        assert (first.ran, first.failed, first.skipped, first.total) == (4, 0, 0, 4)
        rows = db.rows()
    assert [(r["optimizer"], r["seed"]) for r in rows] == [
        ("default", 0),
        ("default", 1),
        ("paper", 0),
        ("paper", 1),
    ]
    assert all(r["status"] == "ok" and r["spec_hash"] == spec.spec_hash for r in rows)
    # byte for byte what planner plan writes for the same scenario, seed and optimizer
    r = rows[3]
    out = tmp_path / "plan"
    args = ["plan", "--population", "8", "--generations", "2", "--seed", "1"]
    code = main([*args, "--optimizer", "paper", "--out", str(out), "-q", "--no-figures"])
    assert code in (0, 1)
    assert r["result_json"] == (out / "result.json").read_text()
    data = json.loads(r["result_json"])
    assert r["penalty"] == data["indices"]["penalty"] or r["penalty"] is None
    assert r["verified"] == int(data["verification"]["passed"])
    assert r["feasible"] == int(data["feasible"]) and r["seed"] == data["seed"] == 1
    # a rerun skips every finished row; a lost row is planned again, the same
    with ResultsDB(path) as db:
        again = run_sweep(spec, db, scheduler=c.scheduler_address)
        assert (again.ran, again.skipped) == (0, 4)
    con = sqlite3.connect(path)
    con.execute("DELETE FROM runs WHERE task = ?", (rows[1]["task"],))
    con.commit()
    con.close()
    with ResultsDB(path) as db:
        resumed = run_sweep(spec, db, scheduler=c.scheduler_address)
        assert (resumed.ran, resumed.skipped) == (1, 3)
        after = db.rows()
    keep = ("task", "penalty", "t_total", "f_theta", "f_traj", "verified", "result_json")
    assert [{k: x[k] for k in keep} for x in after] == [{k: x[k] for k in keep} for x in rows]


def test_a_killed_worker_loses_no_task_and_writes_each_once(cluster, tmp_path):
    c, _ = cluster
    spec = spec_from_dict(small_spec(seeds={"start": 10, "count": 4}))
    writes: list[int] = []
    killed: list[int] = []
    pids = _worker_pids(c)  # the worker processes (not this one)
    assert len(pids) == 2 and os.getpid() not in pids

    def progress(ran: int, failed: int, total: int) -> None:
        writes.append(ran)
        if not killed:  # the other tasks are on the workers now: kill one of them
            killed.append(pids[0])
            os.kill(pids[0], signal.SIGKILL)

    with ResultsDB(tmp_path / "runs.db") as db:
        out = run_sweep(spec, db, scheduler=c.scheduler_address, progress=progress)
        rows = db.rows()
    errors = [r["error"] for r in rows if r["status"] != "ok"]
    assert killed and out.ran == len(spec.tasks) == 8 and out.failed == 0, errors
    assert writes == list(range(1, 9))  # one write per task, none twice
    assert sorted(r["task"] for r in rows) == sorted(t.key for t in spec.tasks)
    assert all(r["status"] == "ok" for r in rows)
    # the nanny brings the worker back: two worker processes again, a new one among them
    until(lambda: len(set(_worker_pids(c)) - {killed[0]}) == 2, "the killed worker's restart")


def test_a_failing_task_is_recorded_and_the_sweep_goes_on(cluster, tmp_path):
    c, _ = cluster
    # a goal beyond the arm's reach (1.2 + 0.9 + 0.7 = 2.8 m) passes the scenario's
    # checks and fails when its problem is built
    spec = spec_from_dict(
        small_spec(
            optimizers=["default"], grid={**SMALL, "goal.position": [[1.0, 2.0], [4.0, 0.0]]}
        )
    )
    with ResultsDB(tmp_path / "runs.db") as db:
        out = run_sweep(spec, db, scheduler=c.scheduler_address)
        rows = db.rows()
    assert (out.ran, out.failed) == (4, 2)
    bad = [r for r in rows if r["status"] == "failed"]
    assert len(bad) == 2
    assert all(r["key_values"]["goal.position"] == [4.0, 0.0] for r in bad)
    assert all("Error" in r["error"] and r["result_json"] is None for r in bad)
    report = sweep_report(rows)
    assert sorted(c.failed for c in report.cells) == [0, 2]


def test_cli_sweep_on_its_own_local_cluster_then_report(tmp_path, capsys):
    path = tmp_path / "spec.toml"
    write_spec(
        path, small_spec(optimizers=["default"], grid={**SMALL, "robot.link_radius": [0.03, 0.05]})
    )
    db = tmp_path / "runs.db"
    assert main(["sweep", str(path), "--db", str(db), "--workers", "2", "-q"]) == 0
    assert "4 ran (0 failed)" in capsys.readouterr().out
    assert main(["sweep", str(path), "--db", str(db), "--workers", "2", "-q"]) == 0
    assert "0 ran (0 failed), 4 already done" in capsys.readouterr().out
    out = tmp_path / "report"
    assert main(["sweep-report", str(db), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "paper robot.link_radius=0.03" in text and "paper robot.link_radius=0.05" in text
    names = {p.name for p in out.iterdir()}
    assert names == {
        "report.md",
        "report.json",
        "box.png",
        "grid_robot_link_radius.png",
        "convergence.png",
    }
    cells = json.loads((out / "report.json").read_text())["cells"]
    with ResultsDB(db) as d:
        rows = d.rows()
    for cell in cells:
        mine = [r for r in rows if r["label"] == cell["label"]]
        scores = [r["penalty"] if r["verified"] else math.inf for r in mine]
        median = quantile(scores, 0.5)
        assert cell["median"] == (median if math.isfinite(median) else None)
    assert main(["sweep-report", str(tmp_path / "none.db")]) == 2


def test_interrupt_keeps_the_rows_received(cluster, tmp_path):
    c, _ = cluster
    spec = spec_from_dict(small_spec(seeds={"start": 20, "count": 6}))

    def progress(ran: int, failed: int, total: int) -> None:
        if ran == 3:
            raise KeyboardInterrupt  # what Ctrl-C raises in the client

    path = tmp_path / "runs.db"
    with ResultsDB(path) as db:
        out = run_sweep(spec, db, scheduler=c.scheduler_address, progress=progress)
        assert out.interrupted and out.ran == 3 and db.count() == 3
    with ResultsDB(path) as db:
        rest = run_sweep(spec, db, scheduler=c.scheduler_address)
        assert (rest.ran, rest.skipped) == (len(spec.tasks) - 3, 3) and not rest.interrupted
        assert db.count() == len(spec.tasks)
    assert np.isfinite([r["t_total"] for r in ResultsDB(path).rows()]).all()


def test_a_worker_without_the_urdf_file_plans_from_the_shipped_copy(cluster, tmp_path):
    """A URDF variant travels to the workers: here the client's file is gone once the
    spec is read, as on a worker of another machine, and the plan is the same."""
    c, _ = cluster
    source = planner.load_scenario().urdf_path().read_bytes()
    (tmp_path / "arm.urdf").write_bytes(source)
    data = small_spec(optimizers=["default"], seeds=[3], variants=[{"urdf": "arm.urdf"}])
    spec = spec_from_dict(data, tmp_path)
    (tmp_path / "arm.urdf").unlink()
    with ResultsDB(tmp_path / "runs.db") as db:
        out = run_sweep(spec, db, scheduler=c.scheduler_address)
        (row,) = db.rows()
    assert out.failed == 0, row["error"]
    result = json.loads(row["result_json"])
    copy = result["urdf_path"]
    assert copy.endswith(f"{spec.tasks[0].urdf_hash}.urdf")
    assert Path(copy).read_bytes() == source
    # the same plan as the packaged URDF's (the same bytes), seed 3
    packaged = spec.tasks[0].scenario.replace(robot=planner.load_scenario().robot)
    reference = planner.plan(packaged, seed=3)
    np.testing.assert_array_equal(list(result["genes"].values()), reference.genes)
    assert result["indices"]["t_total"] == reference.evaluation.t_total


def test_an_unreachable_scheduler_exits_2_naming_it(tmp_path, capsys):
    import dask

    path = tmp_path / "spec.toml"
    write_spec(path, small_spec())
    address = "tcp://127.0.0.1:9"  # the discard port: nothing listens there
    with dask.config.set({"distributed.comm.timeouts.connect": "2s"}):
        db = tmp_path / "r.db"
        code = main(["sweep", str(path), "--db", str(db), "--scheduler", address, "-q"])
    assert code == 2
    assert list(tmp_path.iterdir()) == [path]  # no empty database left behind
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"planner: error: cannot reach the Dask scheduler at {address}"), err
    assert len(err.splitlines()) == 1


def test_a_task_proven_infeasible_is_a_row_without_a_search(tmp_path):
    """As planner plan: the check's proof, byte for byte its result.json, no search, no indices."""
    import math as m

    from planner.output.sweep_report import sweep_report as report
    from planner.sweep.engine import run_task
    from planner.task.scenario import Obstacle, scenario_toml

    sc = planner.load_scenario()
    th = planner.build_problem(sc).q_start[0]
    extra = tuple(
        Obstacle(center=(0.8 * m.cos(th + a), 0.8 * m.sin(th + a)), radius=0.2) for a in (1, -1)
    )
    path = tmp_path / "blocked.toml"
    path.write_text(scenario_toml(sc.replace(obstacles=extra + sc.obstacles)))
    spec = spec_from_dict(
        {"scenarios": [str(path)], "seeds": [3], "optimizers": ["default"]},
        base_dir=tmp_path,
    )
    row = run_task(spec.tasks[0], spec.spec_hash)
    assert row["status"] == "ok" and row["feasible"] == 0 and row["verified"] == 0
    assert row["evaluations"] == 0 and row.get("penalty") is None
    out = tmp_path / "plan"
    assert main(["plan", "--scenario", str(path), "--seed", "3", "--out", str(out), "-q"]) == 1
    assert row["result_json"] == (out / "result.json").read_text()
    assert json.loads(row["result_json"])["check"]["certificate"]["kind"] == "first_joint"
    with ResultsDB(tmp_path / "runs.db") as db:
        db.write(row)
        rep = report(db.rows())  # a proof counts as a run without a verified plan
    assert rep.cells[0].verified_share == 0 and rep.cells[0].median == m.inf
    assert rep.write(tmp_path / "report")  # its plots skip the run without a history
