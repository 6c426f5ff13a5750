"""The search's two backends agree: the planar kernels are a specialization of the general path.

``general`` (Pinocchio's RNEA, Coal's collision and distance queries after the
compiled broad phase of :mod:`planner.model.distance`) serves any arm;
``planar`` (closed-form planar kinematics, clearances and gravity, compiled)
the planar arms among circles.  On the same genes they must give the same
exact evaluation and the same search values where those are defined the same
way, and the same default plan per seed.
"""

from __future__ import annotations

import dataclasses
import types
from pathlib import Path

import numpy as np
import pytest

import planner
from planner.model.collision import CollisionModel
from planner.model.distance import PairBounds
from planner.model.kinematics import forward_kinematics
from planner.model.robot import Robot
from planner.search import backend as backend_module
from planner.search.backend import ENV_VAR, select_backend
from planner.search.evaluator import SearchEvaluator, SearchSettings

PAPER_URDF = Path(__file__).resolve().parents[1] / "models" / "planar3r.urdf"

URDF = Path(__file__).resolve().parents[1] / "models" / "planar3r.urdf"
#: The indices that must agree to 1e-9 (the issue's list).
INDICES = (
    "t_total",
    "f_theta",
    "f_traj",
    "f_torque",
    "penalty",
    "fitness",
    "collision_free",
    "within_joint_limits",
    "max_abs_torque",
)


@pytest.fixture(autouse=True)
def _no_backend_from_the_environment(monkeypatch):
    monkeypatch.delenv(ENV_VAR, raising=False)


@pytest.fixture(scope="module")
def default_plan(problem):
    """The default run's plan on the paper's scenario, seed 0 (planar backend)."""
    return planner.plan(problem, seed=0)


def _genes(problem, plan, rng: np.random.Generator) -> np.ndarray:
    """Random chromosomes, perturbations of the default plan, and the plan itself."""
    ch = problem.chromosome
    near = plan.genes + 0.01 * (ch.upper - ch.lower) * rng.standard_normal((200, ch.size))
    return np.concatenate(
        [ch.random(rng, 200), np.clip(near, ch.lower, ch.upper), plan.genes[None]]
    )


def _same(got: np.ndarray, want: np.ndarray, key: str, tol: float = 1e-9) -> None:
    if want.dtype == bool:
        assert np.array_equal(got, want), key
        return
    assert np.array_equal(np.isfinite(got), np.isfinite(want)), key
    ok = np.isfinite(want)
    np.testing.assert_allclose(got[ok], want[ok], rtol=tol, atol=tol, err_msg=key)


def _near_nonplanar_urdf(tmp_path: Path) -> Path:
    """The paper's arm with joint 3 tilted out of the plane."""
    src = URDF.read_text()
    old = '<axis xyz="0 -1 0"/>'
    i = src.rfind(old)
    path = tmp_path / "tilted.urdf"
    path.write_text(src[:i] + '<axis xyz="0 -0.8 0.6"/>' + src[i + len(old) :])
    return path


def test_same_evaluation_and_search_values(problem, default_plan):
    """Planar and general paths on the same genes (random, seeded; perturbations of
    the default plan; the plan itself).

    Equal to 1e-9: every index of the issue's list, the repaired genes, the
    search penalty, the search and screening violations of every plan with no
    sample in contact, the screening penalty; and exactly which plans are
    feasible for the search (violation 0), before and after the between-sample
    check, and which ones the check looks at.

    Not defined the same way, so compared to 1e-5 m only:

    * ``BatchEvaluation.violation`` and the search violation of plans with a
      sample in contact, which sum penetration depths: the planar path's are
      closed-form capsule-circle depths, the general path's Coal's (GJK/EPA),
      which differ by up to ~1e-6 m per sample;
    * the between-sample violation: where a distance is at least delta the
      general path's check uses the broad phase's lower bound instead (the
      distance less 1e-7 m for these shapes; conservative in general), the
      planar one the distance itself, and a plan's violation sums up to a few
      dozen such pieces.
    """
    genes = _genes(problem, default_plan, np.random.default_rng(7))
    planar = SearchEvaluator(problem, SearchSettings(backend="planar"))
    general = SearchEvaluator(problem, SearchSettings(backend="general"))
    assert (planar.backend, general.backend) == ("planar", "general")
    a, b = planar(genes), general(genes)
    for key in INDICES:
        _same(getattr(b, key), getattr(a, key), key)
    assert (a.fitness > 0).sum() > 20 and (~a.collision_free).sum() > 20  # both kinds tested
    np.testing.assert_allclose(b.violation, a.violation, rtol=0, atol=1e-5)
    assert np.array_equal(a.violation == 0, b.violation == 0)
    sa, sb = planar.search(genes), general.search(genes)
    _same(sb.genes, sa.genes, "repaired genes")
    _same(sb.penalty, sa.penalty, "search penalty")
    free = a.collision_free
    _same(sb.violation[free], sa.violation[free], "search violation, no contact")
    np.testing.assert_allclose(sb.violation, sa.violation, rtol=0, atol=1e-5)
    assert np.array_equal(sa.violation == 0, sb.violation == 0)
    ra, rb = planar.refine(sa.rows), general.refine(sb.rows)
    assert planar.refined == general.refined > 20
    np.testing.assert_allclose(rb, ra, rtol=0, atol=1e-5)
    assert np.array_equal(ra == 0, rb == 0)
    assert (ra[free] > sa.violation[free]).any()  # the check found something to add
    ca, cb = planar.screen(genes), general.screen(genes)
    _same(cb.penalty, ca.penalty, "screening penalty")
    clean = np.isfinite(ca.violation) & (ca.violation < 1e-6)
    _same(cb.violation[clean], ca.violation[clean], "screening violation")
    np.testing.assert_allclose(cb.violation, ca.violation, rtol=0, atol=1e-5)
    assert np.array_equal(ca.violation == 0, cb.violation == 0)


def test_general_default_run_is_the_planar_plan(problem, default_plan, monkeypatch):
    """``PLANNER_BACKEND=general``: the default run on the paper's scenario, seed 0,
    passes the dense, certified verification with the planar run's plan.

    Measured: F_penalty 24.241283054409404 (general) against 24.241283054409358
    (planar), genes equal to 1e-12; the same on seeds 1-4.  The runs are the
    same plan because every decision agrees (the contacts are Coal's in both,
    the clearances below the margin agree to ~1e-9 m), but the numbers are
    not bit for bit: the repair's gravity is RNEA's instead of the closed
    form and some sums run in another order, which moves the last bits.
    Allowed: F_penalty to 1e-9 relative and genes to 1e-6 (a few ulps carried
    through 200 generations of differential evolution, with margin).
    """
    monkeypatch.setenv(ENV_VAR, "general")
    assert SearchEvaluator(problem).backend == "general"
    plan = planner.plan(problem, seed=0)
    assert plan.feasible
    general, planar = plan.evaluation.penalty, default_plan.evaluation.penalty
    print(f"F_penalty seed 0: general {general!r}, planar {planar!r}")
    assert planar == pytest.approx(24.241, abs=5e-4)
    assert general == pytest.approx(planar, rel=1e-9)
    np.testing.assert_allclose(plan.genes, default_plan.genes, rtol=0, atol=1e-6)


def test_planar_where_it_does_not_apply_is_a_clear_error(tmp_path, paper_scenario, problem):
    robot = Robot.from_urdf(_near_nonplanar_urdf(tmp_path))
    assert not robot.planar
    tilted = types.SimpleNamespace(
        robot=robot, collision=CollisionModel(robot, paper_scenario.obstacles, 0.05), spatial=False
    )
    with pytest.raises(ValueError, match="planar backend does not apply: the arm is not planar"):
        select_backend(tilted, "planar")  # type: ignore[arg-type]
    assert select_backend(tilted, "auto") == "general"  # type: ignore[arg-type]
    assert select_backend(tilted, "general") == "general"  # type: ignore[arg-type]
    # links that are not the analytic capsules
    mesh = types.SimpleNamespace(
        robot=problem.robot,
        spatial=False,
        collision=types.SimpleNamespace(
            n_obstacles=4, obstacles=problem.collision.obstacles, analytic_capsules=None
        ),
    )
    with pytest.raises(ValueError, match="links are not the analytic capsules"):
        select_backend(mesh, "planar")  # type: ignore[arg-type]
    assert select_backend(mesh) == "general"  # type: ignore[arg-type]
    assert select_backend(problem) == "planar"
    spatial = planner.build_problem(planner.load_scenario("builtin:so100_desk.toml"))
    with pytest.raises(ValueError, match="planar backend does not apply: the task is spatial"):
        select_backend(spatial, "planar")


def test_backend_names_are_checked(problem, monkeypatch):
    with pytest.raises(ValueError, match=r"SearchSettings\.backend must be one of"):
        SearchSettings(backend="fast")
    monkeypatch.setenv(ENV_VAR, "gpu")
    with pytest.raises(ValueError, match=f"{ENV_VAR} must be one of 'auto', 'planar', 'general'"):
        SearchEvaluator(problem)
    # the environment variable wins over the settings
    monkeypatch.setenv(ENV_VAR, "general")
    assert SearchEvaluator(problem, SearchSettings(backend="planar")).backend == "general"
    monkeypatch.setenv(ENV_VAR, "planar")
    assert SearchEvaluator(problem, SearchSettings(backend="general")).backend == "planar"
    assert backend_module.requested_backend("general") == "planar"


def test_broad_phase_bounds_coal_on_a_non_planar_arm(tmp_path, paper_scenario):
    """The general broad phase on an arm out of the plane: every bound is below
    Coal's distance, the pairs below the margin get Coal's distance exactly,
    the others a lower bound of at least the margin, and the end effector is
    forward_kinematics'."""
    robot = Robot.from_urdf(_near_nonplanar_urdf(tmp_path))
    collision = CollisionModel(robot, paper_scenario.obstacles, 0.05)
    bounds = PairBounds(collision)
    q = np.random.default_rng(5).uniform(-np.pi, np.pi, (1500, 3))
    coal = collision.distances(q)
    ee, low = bounds.bounds(q)
    assert (low <= coal).all()
    assert (coal - low).min() >= 0.9e-7  # the slack, never less
    np.testing.assert_allclose(ee, forward_kinematics(robot, q)[:, -1], atol=1e-12)
    _, d, queried = bounds.distances(q, 1e-2)
    below = low < 1e-2
    assert below.any() and (~below).any()
    np.testing.assert_array_equal(d[below], coal[below])
    # elsewhere a lower bound, at least delta (a bound of the pair's bounding spheres far away)
    assert (d[~below] >= 1e-2).all() and (d[~below] <= coal[~below]).all()
    assert np.array_equal(queried, below.any(axis=(1, 2)))


def _boxed_urdf(tmp_path: Path) -> Path:
    """The paper's arm with a <collision> box along each link (URDF geometry, no capsules)."""
    text = PAPER_URDF.read_text()
    for i, length in enumerate((1.2, 0.9, 0.7), start=1):
        box = (
            f'<collision><origin xyz="{length / 2} 0 0" rpy="0 0 0"/>'
            f'<geometry><box size="{length} 0.08 0.08"/></geometry></collision>'
        )
        text = text.replace(f'<link name="link{i}">', f'<link name="link{i}">{box}', 1)
    path = tmp_path / "boxed3r.urdf"
    path.write_text(text)
    return path


def test_general_evaluation_of_urdf_geometry_is_evaluate_batch(tmp_path, paper_scenario):
    """Links with URDF boxes are not the planar path's capsules: ``auto`` takes the
    general path, and its evaluation is evaluate_batch's (Coal on the boxes)."""
    sc = paper_scenario.replace(
        robot=dataclasses.replace(paper_scenario.robot, urdf=str(_boxed_urdf(tmp_path)))
    )
    problem = planner.build_problem(sc)
    assert problem.collision.analytic_capsules is None
    ev = SearchEvaluator(problem)
    assert ev.backend == "general"
    genes = problem.chromosome.random(np.random.default_rng(3), 200)
    a, b = ev(genes), planner.evaluate_batch(problem, genes)
    assert (~b.collision_free).any() and b.collision_free.any()
    for key in (*INDICES, "reachable"):
        _same(getattr(a, key), getattr(b, key), key)


def test_cli_rejects_a_bad_backend_before_the_search(monkeypatch, tmp_path, capsys):
    """An unknown PLANNER_BACKEND is bad input: exit 2, one line, no search, nothing written."""
    import planner.planning
    from planner.cli import main

    def refuse(*args, **kwargs):
        raise AssertionError("the search ran")

    monkeypatch.setattr(planner.planning, "plan", refuse)
    monkeypatch.setenv(ENV_VAR, "bogus")
    out = tmp_path / "out"
    assert main(["plan", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "PLANNER_BACKEND" in err[0] and "'bogus'" in err[0]
    assert not out.exists()


def test_cli_planar_where_it_does_not_apply_is_exit_2(monkeypatch, tmp_path, capsys):
    scenario = tmp_path / "boxed.toml"
    scenario.write_text(
        f'[robot]\nurdf = "{_boxed_urdf(tmp_path)}"\n'
        "[[obstacles]]\ncenter = [-0.4, 1.5]\nradius = 0.2\n[ga]\npopulation = 4\n"
    )
    from planner.cli import main

    monkeypatch.setenv(ENV_VAR, "planar")
    assert main(["plan", "--scenario", str(scenario), "--out", str(tmp_path / "o"), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not the analytic capsules" in err[0]
