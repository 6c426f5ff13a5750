"""The GA, planning, dense verification and the command line, on reduced budgets."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import subprocess
import sys
import tomllib

import numpy as np
import pytest
from conftest import PAPER_TORQUE_LIMITS, reduced, ref_clearances, ref_points, ref_torque
from waiting import CAP

import planner
from planner import parallel
from planner.cli import main
from planner.model.kinematics import inverse_kinematics
from planner.parallel import (
    OPENMP_WAIT_VARIABLES,
    default_num_threads,
    gnu_openmp_loaded,
    quiet_openmp,
)
from planner.search import PaperGA
from planner.task.problem import build_problem
from planner.task.scenario import (
    Obstacle,
    builtin_scenario_names,
    scenario_from_dict,
    scenario_toml,
)

REACHABLE_GENES = np.array([0.5, 1.0, 0.5, 0.2, -0.2, 0.1, 1.5, 1.5, 2.5])


def history_rows(plan: planner.Plan) -> list[tuple]:
    return [dataclasses.astuple(h) for h in plan.history]


def assert_same_plan(a: planner.Plan, b: planner.Plan) -> None:
    np.testing.assert_array_equal(a.genes, b.genes)
    np.testing.assert_array_equal(np.array(history_rows(a)), np.array(history_rows(b)))
    assert a.evaluations == b.evaluations
    assert a.candidate_rank == b.candidate_rank
    assert a.seed == b.seed


# --- determinism ------------------------------------------------------------------------


@pytest.mark.parametrize("which", ["small", "easy"])
def test_same_seed_same_plan(which, small_scenario, easy_scenario):
    sc = small_scenario if which == "small" else easy_scenario
    for seed in (0, 2):
        assert_same_plan(planner.plan(sc, seed=seed), planner.plan(sc, seed=seed))


def test_different_seeds_differ(easy_scenario):
    a, b = planner.plan(easy_scenario, seed=0), planner.plan(easy_scenario, seed=1)
    assert not np.array_equal(a.genes, b.genes)
    assert history_rows(a) != history_rows(b)


def test_default_seed_is_the_scenarios(easy_scenario):
    sc = easy_scenario.with_seed(5)
    assert_same_plan(planner.plan(sc), planner.plan(sc, seed=5))
    with pytest.raises(ValueError, match="seed"):
        planner.plan(sc, seed=-1)


def test_thread_count_does_not_change_the_plan(easy_scenario):
    one = build_problem(easy_scenario, num_threads=1)
    two = build_problem(easy_scenario, num_threads=2)
    assert one is not two
    assert one.dynamics.num_threads == 1 and two.collision.num_threads == 2
    for seed in (0, 3):
        assert_same_plan(planner.plan(one, seed=seed), planner.plan(two, seed=seed))


def test_thread_count_from_environment(monkeypatch):
    monkeypatch.setenv("PLANNER_NUM_THREADS", "3")
    assert default_num_threads() == 3
    for bad in ("0", "-2", "many"):
        monkeypatch.setenv("PLANNER_NUM_THREADS", bad)
        with pytest.raises(ValueError, match="PLANNER_NUM_THREADS"):
            default_num_threads()
    monkeypatch.delenv("PLANNER_NUM_THREADS")
    assert default_num_threads() >= 1


def test_quiet_openmp_keeps_a_users_wait_policy(monkeypatch):
    """A wait policy in the environment is the user's; none is set once OpenMP is loaded."""
    for var, value in (("OMP_WAIT_POLICY", "ACTIVE"), ("GOMP_SPINCOUNT", "5000")):
        for other in OPENMP_WAIT_VARIABLES:
            monkeypatch.delenv(other, raising=False)
        monkeypatch.setenv(var, value)
        assert quiet_openmp() == "user"
        assert os.environ[var] == value
        assert [v for v in OPENMP_WAIT_VARIABLES if v in os.environ] == [var]
    monkeypatch.delenv("GOMP_SPINCOUNT")
    assert gnu_openmp_loaded()  # Pinocchio is imported in this process
    loaded = parallel._gnu_openmp_path()  # the mapped file itself, whatever its name
    assert loaded is not None and os.path.isfile(loaded) and "libgomp" in os.path.basename(loaded)
    saved = parallel._PAUSE
    try:
        assert quiet_openmp() == "pause"  # too late for the variable: the pause
        assert parallel._PAUSE is not None
    finally:
        parallel._PAUSE = saved
    assert not [v for v in OPENMP_WAIT_VARIABLES if v in os.environ]


_OPENMP_WORKERS = """
import os, sys
import {first}, {second}
import numpy as np
import planner
from planner.parallel import OPENMP_MODE, run_parts

def threads():
    return len(os.listdir("/proc/self/task"))

def kernel(start, stop, step):
    pass

dynamics = planner.build_problem(planner.load_scenario(), num_threads=2).dynamics
run_parts(kernel, (), 2, 2, min_rows=1)  # the kernels' thread pool, started
q = np.zeros((400, 3))
dynamics.torques(q, q, q)  # GNU OpenMP's worker, started
with_worker = threads()
run_parts(kernel, (), 2, 2, min_rows=1)  # a two-thread kernel pass
print(OPENMP_MODE, with_worker, threads())
"""


@pytest.mark.parametrize("first", ["pinocchio", "planner"])
def test_two_thread_kernels_end_spinning_openmp_workers(first):
    """Pinocchio imported first: before dealing a kernel to two threads,
    ``run_parts`` ends GNU OpenMP's idle worker (one thread fewer); planner
    first: PASSIVE, the worker stays, asleep."""
    env = {k: v for k, v in os.environ.items() if k not in OPENMP_WAIT_VARIABLES}
    second = "pinocchio" if first == "planner" else "planner"
    out = subprocess.run(
        [sys.executable, "-c", _OPENMP_WORKERS.format(first=first, second=second)],
        env=env, capture_output=True, text=True, check=True, timeout=CAP,
    )  # fmt: skip
    mode, with_worker, after = out.stdout.split()
    assert mode == {"pinocchio": "pause", "planner": "passive"}[first]
    assert int(after) == int(with_worker) - (1 if mode == "pause" else 0), out.stdout


@pytest.mark.parametrize(
    ("first", "user", "mode", "spin"),
    [
        ("planner", None, "passive", "0"),  # GNU OpenMP loads with PASSIVE: no spin
        ("pinocchio", None, "pause", "300000"),  # too late for it: the pause instead
        ("planner", "ACTIVE", "user", "30000000000"),  # the user's choice is kept
    ],
)
def test_openmp_wait_policy_reaches_gnu_openmp(first, user, mode, spin):
    """The spin count GNU OpenMP reports (``OMP_DISPLAY_ENV``) as it loads with Pinocchio."""
    env = {k: v for k, v in os.environ.items() if k not in OPENMP_WAIT_VARIABLES}
    env["OMP_DISPLAY_ENV"] = "VERBOSE"
    if user is not None:
        env["OMP_WAIT_POLICY"] = user
    second = "pinocchio" if first == "planner" else "planner"
    code = f"import {first}, {second}; print(planner.parallel.OPENMP_MODE)"
    out = subprocess.run(
        [sys.executable, "-c", code],
        env=env, capture_output=True, text=True, check=True, timeout=CAP,
    )  # fmt: skip
    line = next(x for x in out.stderr.splitlines() if "GOMP_SPINCOUNT" in x)
    assert line.split("=")[1].strip() == f"'{spin}'", line
    assert out.stdout.split() == [mode]


_CHILD = """
import json, sys, planner
sc = planner.load_scenario(sys.argv[1])
p = planner.plan(sc, seed=4)
history = [[repr(v) for v in vars(h).values()] for h in p.history]
threads = planner.build_problem(sc).dynamics.num_threads
print(json.dumps({"genes": p.genes.tolist(), "history": history, "threads": threads}))
"""


def test_thread_count_env_in_subprocesses(tmp_path, easy_scenario):
    """PLANNER_NUM_THREADS=1 and =2 in fresh processes give the same plan, bit for bit."""
    path = tmp_path / "easy.toml"
    path.write_text(scenario_toml(easy_scenario))
    out = {}
    for n in ("1", "2"):
        env = {**os.environ, "PLANNER_NUM_THREADS": n}
        res = subprocess.run(
            [sys.executable, "-c", _CHILD, str(path)],
            env=env,
            capture_output=True,
            text=True,
            timeout=CAP,
            check=True,
        )
        out[n] = json.loads(res.stdout)
    assert out["1"]["threads"] == 1 and out["2"]["threads"] == 2
    assert out["1"]["genes"] == out["2"]["genes"]
    assert out["1"]["history"] == out["2"]["history"]


@pytest.mark.parametrize("name", builtin_scenario_names())
def test_scenario_toml_round_trip(name):
    """scenario_toml writes what load_scenario reads back, for every packaged scenario."""
    sc = planner.load_scenario(f"builtin:{name}")
    assert scenario_from_dict(tomllib.loads(scenario_toml(sc))) == sc


def test_scenario_toml_round_trip_with_paths_and_locked_joints(tmp_path, easy_scenario):
    robot = dataclasses.replace(
        easy_scenario.robot, package_dirs=("meshes",), locked_joints=(("j", 0.25),)
    )
    sc = easy_scenario.replace(robot=robot)
    path = tmp_path / "s.toml"
    path.write_text(scenario_toml(sc))
    back = planner.load_scenario(path)  # the relative folder now relative to the file's
    assert dataclasses.replace(back, base_dir=None) == dataclasses.replace(sc, base_dir=None)
    assert back.package_dirs() == (tmp_path / "meshes",)
    assert back.locked_joints() == {"j": 0.25}


# --- the GA's bookkeeping ---------------------------------------------------------------


@pytest.mark.parametrize("optimizer", ["paper", "default"])
def test_plan_history_and_result(easy_scenario, optimizer):
    sc = easy_scenario.replace(ga=dataclasses.replace(easy_scenario.ga, optimizer=optimizer))
    problem = build_problem(sc)
    p = planner.plan(problem, seed=2)
    ga = sc.ga
    assert len(p.history) == ga.generations
    assert [h.generation for h in p.history] == list(range(1, ga.generations + 1))
    best = [h.best_fitness for h in p.history]
    assert all(b2 >= b1 for b1, b2 in itertools.pairwise(best))  # best so far
    evals = [h.evaluations for h in p.history]
    assert evals[0] == ga.population
    if optimizer == "paper":  # elites are not evaluated again
        assert np.all(np.diff(evals) == ga.population - ga.elitism)
        assert (
            p.evaluations
            == evals[-1]
            == ga.population + (ga.generations - 1) * (ga.population - ga.elitism)
        )
    else:  # one entry per population's worth of evaluations, the whole budget
        assert np.all(np.diff(evals) == ga.population)
        assert p.evaluations == evals[-1] == ga.population * ga.generations
    for h in p.history:
        assert 0.0 <= h.feasible_fraction <= 1.0
        if h.best_fitness > 0:
            assert h.best_penalty == pytest.approx(1.0 / h.best_fitness, rel=1e-12)
    # the reported evaluation is the package's evaluation of the reported genes
    e = planner.evaluate(problem, p.genes)
    assert dataclasses.replace(e, min_clearance=()) == dataclasses.replace(
        p.evaluation, min_clearance=()
    )
    np.testing.assert_allclose(e.min_clearance, p.evaluation.min_clearance, atol=1e-8)
    assert p.feasible == (p.verification.passed and p.evaluation.feasible)
    assert p.evaluation.feasible, "this seed finds a feasible plan on the easy scenario"
    if p.candidate_rank == 0:
        assert p.evaluation.fitness == pytest.approx(p.history[-1].best_fitness, rel=1e-12)
    assert p.evaluation.fitness <= p.history[-1].best_fitness * (1 + 1e-12)


def test_crossover_is_single_point(easy_scenario):
    problem = build_problem(easy_scenario)
    spec = dataclasses.replace(easy_scenario.ga, crossover_probability=1.0)
    ga = PaperGA(problem, spec)
    rng = np.random.default_rng(0)
    pool = problem.chromosome.random(rng, 10)
    children = ga.crossover(rng, pool.copy())
    for a in range(0, 10, 2):
        pa, pb, ca, cb = pool[a], pool[a + 1], children[a], children[a + 1]
        swapped = ca != pa
        cut = int(np.argmax(swapped))
        assert 1 <= cut < pool.shape[1]
        np.testing.assert_array_equal(ca, np.concatenate([pa[:cut], pb[cut:]]))
        np.testing.assert_array_equal(cb, np.concatenate([pb[:cut], pa[cut:]]))
    none = PaperGA(problem, dataclasses.replace(spec, crossover_probability=0.0))
    np.testing.assert_array_equal(none.crossover(rng, pool.copy()), pool)


def test_mutation_resets_one_gene_within_bounds(easy_scenario):
    problem = build_problem(easy_scenario)
    ch = problem.chromosome
    ga = PaperGA(problem, dataclasses.replace(easy_scenario.ga, mutation_probability=1.0))
    rng = np.random.default_rng(1)
    parents = ch.random(rng, 40)
    children = ga.mutate(rng, parents.copy())
    changed = (children != parents).sum(axis=1)
    assert np.all(changed == 1)
    assert np.all((children >= ch.lower) & (children <= ch.upper))
    never = PaperGA(problem, dataclasses.replace(easy_scenario.ga, mutation_probability=0.0))
    np.testing.assert_array_equal(never.mutate(rng, parents.copy()), parents)


def test_roulette_selection(easy_scenario):
    ga = PaperGA(build_problem(easy_scenario), easy_scenario.ga)
    rng = np.random.default_rng(2)
    fit = np.zeros(8)
    fit[5] = 0.3
    np.testing.assert_array_equal(ga.select(rng, fit), np.full(8, 5))
    pool = ga.select(rng, np.zeros(8))  # nobody feasible: uniform
    assert pool.shape == (8,) and pool.min() >= 0 and pool.max() < 8
    # expected copies proportional to fitness
    fit = np.array([1.0, 3.0])
    counts = np.bincount(np.concatenate([ga.select(rng, fit) for _ in range(4000)]), minlength=2)
    assert counts[1] / counts.sum() == pytest.approx(0.75, abs=0.02)


# --- dense verification -----------------------------------------------------------------


def test_verification_density_and_invariants(easy_scenario):
    problem = build_problem(easy_scenario)
    p = planner.plan(problem, seed=2)
    k = easy_scenario.trajectory.samples_per_segment
    s = easy_scenario.trajectory.via_points + 1
    v = planner.verify(problem, p.genes, factor=10)
    assert v.samples_per_segment == 10 * k
    assert v.n_samples - 1 == 10 * (s * k)  # 10x the intervals of the search's S*k+1 samples
    assert v.reachable
    # the dense grid contains the search's grid: peaks can only grow, clearances only shrink
    e = p.evaluation
    assert np.all(np.array(v.max_abs_torque) >= np.array(e.max_abs_torque) - 1e-9)
    assert np.all(np.array(v.min_clearance) <= np.array(e.min_clearance) + 1e-6)
    # against the independent references on the dense samples
    dense = problem.trajectory(p.genes).sample(10 * k)
    q, qd, qdd = dense.q[0], dense.qd[0], dense.qdd[0]
    tau = np.array([ref_torque(*x) for x in zip(q, qd, qdd, strict=True)])
    np.testing.assert_allclose(v.max_abs_torque, np.abs(tau).max(axis=0), atol=1e-8)
    clear = ref_clearances(q, easy_scenario.obstacles, easy_scenario.robot.link_radius)
    np.testing.assert_allclose(v.min_clearance, clear.min(axis=(0, 1)), atol=1e-5)
    assert v.within_torque_limits == bool(np.all(np.abs(tau) <= PAPER_TORQUE_LIMITS))
    assert v.collision_free == bool(np.all(clear > 0))
    assert v.passed == (
        v.reachable and v.collision_free and v.within_torque_limits and v.within_joint_limits
    )
    default = planner.verify(problem, p.genes)
    assert default.samples_per_segment == k * easy_scenario.trajectory.verify_factor
    with pytest.raises(ValueError, match="10"):
        planner.verify(problem, p.genes, factor=9)


def test_start_in_collision_is_rejected(paper_scenario):
    """An obstacle on link 2's middle at the start configuration: no plan can exist."""
    base = build_problem(paper_scenario)
    pts = ref_points(base.q_start)
    extra = Obstacle(center=tuple(0.5 * (pts[1] + pts[2])), radius=0.1)
    sc = paper_scenario.replace(obstacles=(*paper_scenario.obstacles, extra))
    with pytest.raises(planner.ScenarioError, match="link 2 touches obstacle 5") as err:
        build_problem(sc)
    assert err.value.key == "start"
    assert "-0.15" in str(err.value)


def test_first_contact_mid_motion(problem, paper_scenario):
    """The tip at obstacle 1's centre at the via: the first contact matches the analytic one."""
    ob = paper_scenario.obstacles[0]
    q_via = inverse_kinematics(problem.robot, np.array(ob.center), 1.0, "up")
    genes = np.concatenate([q_via, [0.0, 0.0, 0.0], [1.5, 1.5], [2.5]])
    v = planner.verify(problem, genes, factor=10)
    assert not v.collision_free and not v.passed
    dense = problem.trajectory(genes).sample(v.samples_per_segment)
    t, q = dense.t[0], dense.q[0]
    clear = ref_clearances(q, paper_scenario.obstacles, paper_scenario.robot.link_radius)
    hit = (clear < 0).any(axis=(1, 2))
    j = int(np.argmax(hit))
    assert hit[j] and j > 0
    assert clear[j - 1].min() > 1e-6 and clear[j].min() < -1e-6  # a clean first crossing
    link, obst = np.unravel_index(int(np.argmin(clear[j])), clear[j].shape)
    c = v.first_contact
    assert c is not None
    assert c.time == pytest.approx(t[j], abs=1e-12)
    assert (c.link, c.obstacle) == (link + 1, obst + 1)
    assert c.distance == pytest.approx(clear[j, link, obst], abs=1e-5)
    assert 0 < c.time < 1.5  # before the via, where the tip is at the centre


def test_worst_torque(problem):
    genes = np.array([0.5, 1.0, 0.5, 3.0, -3.0, 3.0, 0.5, 0.5, 2.5])  # fast: over the limits
    v = planner.verify(problem, genes, factor=10)
    dense = problem.trajectory(genes).sample(v.samples_per_segment)
    tau = np.array(
        [ref_torque(*x) for x in zip(dense.q[0], dense.qd[0], dense.qdd[0], strict=True)]
    )
    excess = np.abs(tau) - PAPER_TORQUE_LIMITS
    j, i = np.unravel_index(int(np.argmax(excess)), excess.shape)
    w = v.worst_torque
    assert not v.within_torque_limits and w is not None
    assert w.joint == i + 1
    assert w.time == pytest.approx(dense.t[0, j], abs=1e-12)
    assert w.torque == pytest.approx(tau[j, i], abs=1e-8)
    assert w.limit == PAPER_TORQUE_LIMITS[i]
    assert w.excess == pytest.approx(excess.max(), abs=1e-8)


def test_verification_of_unreachable_goal(problem):
    phi = float(np.arctan2(-problem.goal[1], -problem.goal[0]))
    genes = np.concatenate([REACHABLE_GENES[:-1], [phi]])
    v = planner.verify(problem, genes)
    assert not v.reachable and not v.passed
    assert v.first_contact is None


def test_verification_is_repeatable(problem):
    """Verifying the same genes twice gives the same result, whatever ran in between."""
    first = planner.verify(problem, REACHABLE_GENES)
    rng = np.random.default_rng(0)
    problem.collision.distances(rng.uniform(-3, 3, (50, 3)))
    again = planner.verify(problem, REACHABLE_GENES)
    assert again == first


# --- command line -----------------------------------------------------------------------


def json_value(x):
    """What result.json stores for an index: non-finite floats are null."""
    if isinstance(x, tuple):
        return [json_value(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def check_result_file(path, scenario: planner.Scenario, generations: int) -> dict:
    data = json.loads(path.read_text())
    sc = scenario_from_dict(data["scenario"], base_dir=data["scenario_base_dir"])
    assert sc == scenario
    problem = build_problem(sc)
    names = problem.chromosome.names
    assert list(data["genes"]) == list(names)
    genes = np.array([data["genes"][n] for n in names])
    e = planner.evaluate(problem, genes)
    for key, value in data["indices"].items():
        expected = json_value(getattr(e, key))
        if key == "min_clearance":
            np.testing.assert_allclose(
                np.array(value, dtype=float), np.array(expected, dtype=float), atol=1e-8
            )
        elif isinstance(expected, float):
            assert value == pytest.approx(expected, rel=1e-12), key
        else:
            assert value == expected, key
    assert len(data["history"]) == generations
    assert [h["generation"] for h in data["history"]] == list(range(1, generations + 1))
    v = planner.verify(problem, genes)
    assert data["verification"]["passed"] == v.passed
    assert data["verification"]["n_samples"] == v.n_samples
    assert data["feasible"] == (v.passed and e.feasible)
    return data


def test_cli_plan_on_reduced_budget(tmp_path, paper_scenario):
    code = main(
        [
            "plan",
            "--out",
            str(tmp_path),
            "--population",
            "10",
            "--generations",
            "5",
            "--no-figures",
            "--quiet",
        ]
    )
    data = check_result_file(tmp_path / "result.json", reduced(paper_scenario, 10, 5), 5)
    assert data["seed"] == paper_scenario.ga.seed
    assert code == (0 if data["feasible"] else 1)
    assert not list(tmp_path.glob("*.png"))


def test_cli_plan_with_scenario_file(tmp_path, easy_scenario, capsys):
    path = tmp_path / "easy.toml"
    path.write_text(scenario_toml(easy_scenario))
    out = tmp_path / "out"
    code = main(
        [
            "plan",
            "--scenario",
            str(path),
            "--seed",
            "2",
            "--out",
            str(out),
            "--no-figures",
            "--quiet",
        ]
    )
    sc = dataclasses.replace(easy_scenario, base_dir=str(tmp_path.resolve()))
    data = check_result_file(out / "result.json", sc, easy_scenario.ga.generations)
    assert data["seed"] == 2
    assert data["indices"]["collision_free"] and data["indices"]["fitness"] > 0
    assert code == (0 if data["feasible"] else 1)
    assert "F_penalty" in capsys.readouterr().out
    # the same run through the API gives the same genes
    p = planner.plan(build_problem(sc), seed=2)
    assert [data["genes"][n] for n in p.evaluation.genes] == p.genes.tolist()


def test_cli_bad_input_exit_code(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[ga]\npopulaton = 5\n")
    assert main(["plan", "--scenario", str(bad), "--out", str(tmp_path), "--quiet"]) == 2
    assert "populaton" in capsys.readouterr().err


def test_python_m_planner_scenario_prints_the_scenario(paper_scenario):
    res = subprocess.run(
        [sys.executable, "-m", "planner", "scenario"],
        capture_output=True,
        text=True,
        timeout=CAP,
        check=True,
    )
    assert scenario_from_dict(tomllib.loads(res.stdout)) == paper_scenario
