"""The compiled kernels against independent numpy and Pinocchio computations."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PAPER_LENGTHS, ref_clearances, ref_points

import planner
from planner.model.certification import chain_reach
from planner.model.kinematics import planar_chain
from planner.parallel import run_parts
from planner.planar import kernels
from planner.planar.dynamics import PlanarDynamics
from planner.search.evaluator import SearchEvaluator, repair_scale, time_scale_bounds
from planner.task.objective import CONTACT_VIOLATION, genes_trajectory
from planner.task.trajectory import Trajectory

# a near-optimal plan of the paper scenario: it passes within millimetres of obstacles
NEAR_OPTIMAL = np.array([0.717, 2.54, -1.397, 0.899, 2.977, 0.01, 0.628, 1.164, 3.1415])


def plans(problem: planner.Problem, rng: np.random.Generator, n: int) -> np.ndarray:
    """Random chromosomes and perturbations of the near-optimal one, within bounds."""
    ch = problem.chromosome
    near = NEAR_OPTIMAL + 0.01 * (ch.upper - ch.lower) * rng.standard_normal((n, ch.size))
    return np.concatenate([ch.random(rng, n), np.clip(near, ch.lower, ch.upper)])


def run_search_samples(problem, traj, k, delta=1e-3, band=1e-4, dynamics=True, threads=1):
    b, s = traj.durations.shape
    shape = (b, s * k + 1, problem.robot.nq)
    out = {name: np.empty(shape) for name in ("q", "qd", "qdd", "gravity", "link")}
    out["t"], out["nearest"] = np.empty(shape[:2]), np.empty(shape[:2])
    out["sums"] = np.empty((b, kernels.ROW_SUMS))
    out["tau"] = np.empty(shape) if dynamics else np.empty((0, 0, shape[2]))
    clearance = SearchEvaluator(problem).clearance
    args = (
        traj.coefficients,
        traj.durations,
        k,
        planar_chain(problem.robot),
        clearance.arrays,
        PlanarDynamics(problem.robot).body,
        problem.robot.lower_limits,
        problem.robot.upper_limits,
        delta,
        band,
        CONTACT_VIOLATION,
        out["t"],
        out["q"],
        out["qd"],
        out["qdd"],
        out["gravity"],
        out["link"],
        out["nearest"],
        out["sums"],
        out["tau"],
    )
    run_parts(kernels.search_samples, args, b, threads, min_rows=1)
    return out


@pytest.mark.parametrize("k", [5, 50])
def test_search_samples_against_numpy_and_pinocchio(problem, paper_scenario, k):
    rng = np.random.default_rng(31)
    genes = plans(problem, rng, 40)
    traj, reachable = genes_trajectory(problem, genes)
    delta, band = 2e-2, 1e-4
    out = run_search_samples(problem, traj, k, delta, band)
    # samples: the polynomials evaluated at global times by the generic path
    at = traj.at(out["t"])
    for name in ("q", "qd", "qdd"):
        np.testing.assert_allclose(out[name], getattr(at, name), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(out["t"][:, -1], traj.total_time, rtol=1e-14)
    q = out["q"]
    # clearances: the tests' own geometry
    ref = ref_clearances(q, paper_scenario.obstacles, paper_scenario.robot.link_radius)
    link = ref.min(axis=-1)
    np.testing.assert_allclose(out["link"], link, atol=1e-12)
    np.testing.assert_allclose(out["nearest"], link.min(axis=-1), atol=1e-12)
    # torques: Pinocchio's RNEA
    zero = np.zeros_like(q)
    dyn = problem.dynamics
    np.testing.assert_allclose(out["gravity"], dyn.torques(q, zero, zero), atol=1e-9)
    clean = out["sums"][:, kernels.MARGIN] == 0
    clean &= out["sums"][:, kernels.EXCESS] == 0
    assert clean.any() and not clean.all()
    rnea = dyn.torques(q[clean], out["qd"][clean], out["qdd"][clean])
    np.testing.assert_allclose(out["tau"][clean], rnea, atol=1e-9)
    assert np.isnan(out["tau"][~clean]).all()
    # the sums
    sums = out["sums"]
    lo, hi = problem.robot.lower_limits, problem.robot.upper_limits
    excess = (np.maximum(lo - q, 0) + np.maximum(q - hi, 0)).sum(axis=(1, 2))
    depth = np.maximum(-link, 0).sum(axis=-1)
    touching = depth > 0
    ee = ref_points(q, PAPER_LENGTHS)[..., -1, :]
    expected = {
        kernels.EXCESS: excess,
        kernels.MARGIN: np.maximum(delta - link, 0).sum(axis=(1, 2)),
        kernels.DEPTH: (touching * (CONTACT_VIOLATION + depth)).sum(axis=1),
        kernels.TOUCHING: touching.sum(axis=1),
        kernels.F_THETA: np.abs(np.diff(q, axis=1)).sum(axis=(1, 2)),
        kernels.F_TRAJ: np.linalg.norm(np.diff(ee, axis=1), axis=-1).sum(axis=1),
        kernels.HIT: (link.min(axis=-1) < -band).sum(axis=1),
        kernels.NEAR: (np.abs(link.min(axis=-1)) <= band).sum(axis=1),
    }
    for column, want in expected.items():
        np.testing.assert_allclose(sums[:, column], want, rtol=1e-12, atol=1e-12, err_msg=column)
    assert (sums[:, kernels.HIT] > 0).any() and (sums[:, kernels.MARGIN] > 0).any()
    assert reachable.any()


def test_repair_against_numpy(problem):
    rng = np.random.default_rng(32)
    genes = plans(problem, rng, 30)
    traj, _ = genes_trajectory(problem, genes)
    s = traj.sample(10)
    tau = problem.dynamics.torques(s.q, s.qd, s.qdd)
    gravity = PlanarDynamics(problem.robot).gravity(s.q)
    limits = problem.robot.torque_limits
    target = limits * (1 - 1e-6)
    b = len(genes)
    need = np.arange(b) % 2 == 0  # every other trajectory, in place
    rows = np.flatnonzero(need)
    ch = problem.chromosome
    bounds = (tuple(ch.bounds.via_velocity), tuple(ch.bounds.segment_time))
    zero, at = np.zeros(b), np.arange(b)
    table = np.empty((kernels.SEARCH_VALUES, b))
    max_abs, max_r, scaled = np.empty((b, 3)), np.empty((b, 3)), np.empty_like(genes)
    kernels.search_values_into(
        zero, zero, need, zero, zero, np.ones(b, dtype=bool), traj.durations, tau, at,
        gravity, at, genes, (3, 6, 6, 8), bounds, limits, target, 1e-9, True, zero,
        (1.0, 0.0, 0.0, 0.0), table, max_abs, max_r, scaled,
    )  # fmt: skip
    assert np.isnan(max_abs[~need]).all() and (scaled[~need] == genes[~need]).all()
    max_abs, max_r = max_abs[rows], max_r[rows]
    scale = repair_scale(problem, genes[rows], tau[rows] - gravity[rows], gravity[rows], target)
    np.testing.assert_allclose(scaled[rows, 6] / genes[rows, 6], scale, rtol=1e-13)
    np.testing.assert_allclose(genes[rows, 3] / scaled[rows, 3], scale, rtol=1e-13)
    s2 = scale[:, None, None] ** 2
    repaired = (tau[rows] - gravity[rows]) / s2 + gravity[rows]
    np.testing.assert_allclose(max_abs, np.abs(tau[rows]).max(axis=1), rtol=1e-14)
    np.testing.assert_allclose(max_r, np.abs(repaired).max(axis=1), rtol=1e-12)
    f1 = np.maximum(np.abs(tau[rows]) - limits, 0).sum(axis=(1, 2))
    f2 = np.maximum(np.abs(repaired) - limits, 0).sum(axis=(1, 2))
    np.testing.assert_allclose(table[kernels.EV_F_TORQUE, rows], f1, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(table[kernels.R_F_TORQUE, rows], f2, rtol=1e-9, atol=1e-9)
    lo, hi = time_scale_bounds(problem, genes[rows])
    inside = (scale > lo) & (scale < hi)
    torque_violation = table[kernels.S_VIOLATION, rows]  # the search violation was 0
    assert inside.any() and (torque_violation[inside] == 0).all()
    assert (f1 > 0).any()  # some plans were too fast before the repair
    # a floor (the velocity limits') raises the scale, within the gene bounds
    floor = np.zeros(b)
    floor[rows] = 1.5 * scale
    slow = np.empty_like(genes)
    kernels.search_values_into(
        zero, zero, need, zero, zero, np.ones(b, dtype=bool), traj.durations, tau, at,
        gravity, at, genes, (3, 6, 6, 8), bounds, limits, target, 1e-9, True, floor,
        (1.0, 0.0, 0.0, 0.0), np.empty_like(table), np.empty((b, 3)), np.empty((b, 3)), slow,
    )  # fmt: skip
    expected = np.where(lo <= hi, np.clip(1.5 * scale, lo, hi), 1.0)
    np.testing.assert_allclose(slow[rows, 6] / genes[rows, 6], expected, rtol=1e-13)
    assert (expected > scale).any()


def _ref_between(problem, traj, k, q, link, delta, levels):
    """The between-sample check's specification, recursively, in numpy."""
    sc = problem.scenario
    rho = chain_reach(problem.collision.robot.segments)

    def bound(qa, qb, da, db):
        return np.minimum(np.minimum(da, db), 0.5 * (da + db - np.abs(qb - qa) @ rho))

    def clearance(qs):
        return ref_clearances(qs, sc.obstacles, sc.robot.link_radius).min(axis=-1)

    def split(c, lo, hi, qa, qb, da, db, level):
        if level == len(levels):
            return np.maximum(delta - bound(qa, qb, da, db), 0).sum()
        m = levels[level]
        ts = lo + (hi - lo) * np.arange(1, m) / m
        q_in = np.stack([np.polynomial.polynomial.polyval(ts, cj) for cj in c], axis=-1)
        d_in = clearance(q_in)
        total = np.maximum(delta - d_in, 0).sum()
        qs, ds = [qa, *q_in, qb], [da, *d_in, db]
        w = (hi - lo) / m
        for p in range(m):
            ends_ok = (ds[p] >= delta).all() and (ds[p + 1] >= delta).all()
            if ends_ok and (bound(qs[p], qs[p + 1], ds[p], ds[p + 1]) < delta).any():
                a = lo + p * w
                total += split(c, a, a + w, qs[p], qs[p + 1], ds[p], ds[p + 1], level + 1)
        return total

    out = np.zeros(len(q))
    for b in range(len(q)):
        for r in range(q.shape[1] - 1):
            if (bound(q[b, r], q[b, r + 1], link[b, r], link[b, r + 1]) < delta).any():
                seg, h = r // k, traj.durations[b, r // k] / k
                c = traj.coefficients[b, seg]
                lo = (r % k) * h
                out[b] += split(c, lo, lo + h, q[b, r], q[b, r + 1], link[b, r], link[b, r + 1], 0)
    return out


@pytest.mark.parametrize("levels", [(8, 4), (8,), (4, 2, 2)])
def test_between_samples_follows_its_specification(problem, levels):
    rng = np.random.default_rng(33)
    ch = problem.chromosome
    near = NEAR_OPTIMAL + 0.003 * (ch.upper - ch.lower) * rng.standard_normal((12, ch.size))
    genes = np.clip(near, ch.lower, ch.upper)
    genes[:4, 6:8] *= 1.5  # slower: fewer intervals flagged
    traj, _ = genes_trajectory(problem, genes)
    k, delta = 50, 1e-3
    out = run_search_samples(problem, traj, k, delta, dynamics=False)
    args = (
        traj.coefficients,
        traj.durations,
        k,
        out["q"],
        out["link"],
        chain_reach(problem.collision.robot.segments),
        planar_chain(problem.robot),
        SearchEvaluator(problem).clearance.arrays,
        delta,
        np.array(levels, dtype=np.int64),
    )
    got = np.full(len(genes), np.nan)
    kernels.between_samples(*args, got, 0, len(genes), 1)
    want = _ref_between(problem, traj, k, out["q"], out["link"], delta, levels)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-15)
    assert (want > 0).any() and (want == 0).any(), want
    for parts in (1, 2, 5):  # dealt to threads: the same numbers, for any split
        parallel = np.full(len(genes), np.nan)
        run_parts(kernels.between_samples, (*args, parallel), len(genes), parts, min_rows=1)
        np.testing.assert_array_equal(parallel, got)


def test_de_trials_follow_current_to_pbest_with_bounce_back(problem):
    rng = np.random.default_rng(34)
    ch = problem.chromosome
    m, d = 20, ch.size
    x = ch.random(rng, m)
    f, cr = rng.uniform(0.1, 1.0, m), rng.uniform(0, 1, m)
    r1, r2, guide = (rng.integers(0, m, m) for _ in range(3))
    u, forced = rng.random((m, d)), rng.integers(0, d, m)
    out = np.empty_like(x)
    kernels.de_trials_into(x, f, cr, r1, r2, guide, u, forced, ch.lower, ch.upper, out)
    mutant = x + f[:, None] * (x[guide] - x) + f[:, None] * (x[r1] - x[r2])
    cross = (u < cr[:, None]) | (np.arange(d) == forced[:, None])
    want = np.where(cross, mutant, x)
    want = np.where(want < ch.lower, 0.5 * (ch.lower + x), want)
    want = np.where(want > ch.upper, 0.5 * (ch.upper + x), want)
    np.testing.assert_array_equal(out, want)
    assert ((out >= ch.lower) & (out <= ch.upper)).all()
    assert (mutant < ch.lower).any() or (mutant > ch.upper).any()  # the bounce was exercised


def test_genes_trajectory_is_decode_ik_and_through_vias(problem):
    rng = np.random.default_rng(35)
    genes = plans(problem, rng, 50)
    genes[:5, -1] = np.pi / 2  # the wrist point out of reach: the start stands in
    traj, reachable = genes_trajectory(problem, genes)
    d = problem.chromosome.decode(genes)
    q_goal, ok = problem.goal_configurations(d.theta_g)
    np.testing.assert_array_equal(reachable, ok)
    assert not ok[:5].any() and ok[5:].any()
    q_goal = np.where(ok[:, None], q_goal, problem.q_start)
    ref = Trajectory.through_vias(problem.q_start, d.q_via, d.v_via, q_goal, d.durations)
    np.testing.assert_array_equal(traj.coefficients, ref.coefficients)
    np.testing.assert_array_equal(traj.durations, d.durations)


def test_screen_in_one_pass_is_the_composed_screen(problem):
    """The fused screening kernel gives the values of sampling, checking and repairing
    step by step (here with Pinocchio's torques instead of the closed form)."""
    genes = plans(problem, np.random.default_rng(36), 60)
    ev = SearchEvaluator(problem)
    fused = ev.screen(genes)
    ev._planar = None  # the step-by-step path
    composed = ev.screen(genes)
    np.testing.assert_array_equal(fused.violation == 0, composed.violation == 0)
    np.testing.assert_allclose(fused.violation, composed.violation, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fused.penalty, composed.penalty, rtol=1e-9)
    assert np.isfinite(fused.penalty).any() and np.isinf(fused.penalty).any()


@pytest.mark.parametrize("dynamics", [True, False])
def test_parallel_search_samples_is_the_serial_one(problem, dynamics):
    genes = plans(problem, np.random.default_rng(37), 30)
    traj, _ = genes_trajectory(problem, genes)
    serial = run_search_samples(problem, traj, 50, dynamics=dynamics)
    parallel = run_search_samples(problem, traj, 50, dynamics=dynamics, threads=3)
    for name, value in serial.items():
        np.testing.assert_array_equal(parallel[name], value, err_msg=name)


def test_parallel_screen_is_the_serial_one(problem):
    genes = plans(problem, np.random.default_rng(38), 40)
    ev = SearchEvaluator(problem)
    traj, reachable = genes_trajectory(problem, genes)
    robot = problem.robot
    args = (
        traj.coefficients, traj.durations, 5, reachable, planar_chain(robot),
        ev.clearance.arrays, ev._body, robot.lower_limits, robot.upper_limits,
        ev.settings.clearance_margin, CONTACT_VIOLATION, genes[:, 3:6], genes[:, 6:8],
        ev._gene_bounds, ev._limits, ev._target, 1e-9, True, ev._weights,
    )  # fmt: skip
    serial = np.empty(len(genes)), np.empty(len(genes))
    kernels.screen_into(*args, *serial, 0, len(genes), 1)
    for parts in (2, 3):
        parallel = np.empty(len(genes)), np.empty(len(genes))
        run_parts(kernels.screen_into, (*args, *parallel), len(genes), parts, min_rows=1)
        np.testing.assert_array_equal(parallel[0], serial[0])
        np.testing.assert_array_equal(parallel[1], serial[1])
    assert np.isfinite(serial[1]).any() and np.isinf(serial[1]).any()


@pytest.mark.parametrize("threads", ["1", "2"])
def test_cache_check_names_the_kernels_a_plan_runs(threads):
    """kernels.cached() looks for exactly what a plan compiles: each listed kernel
    runs in a plan, in a fresh process, with one compiled variant for any thread count,
    the one compile_kernels() compiles (in one or two processes) ahead of it."""
    import json
    import os
    import subprocess
    import sys

    code = (
        "import json, planner; from planner.planar import kernels as k; "
        f"k.compile_kernels(processes={2 if threads == '2' else 1}); "
        "planner.plan(planner.load_scenario(), seed=0); "
        "print(json.dumps({n: len(getattr(k, n).signatures) for n in dir(k) "
        "if hasattr(getattr(k, n), 'signatures')}))"
    )
    env = dict(os.environ, PLANNER_NUM_THREADS=threads)
    out = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True, env=env
    )
    compiled = json.loads(out.stdout.strip().splitlines()[-1])
    for name in kernels.PLAN_KERNELS:
        assert compiled[name] == 1, name
    assert kernels.cached()


def test_compile_kernels_names_the_unknown_kernel():
    with pytest.raises(ValueError, match="unknown kernel 'nope'"):
        kernels.compile_kernels(["nope"])
    with pytest.raises(ValueError, match="processes must be 1 or 2"):
        kernels.compile_kernels([], processes=3)


def test_run_parts_raises_a_parts_error_after_every_part():
    """An exception in a part reaches the caller, once every part has finished."""
    done = []

    def kernel(out, start, stop, step):
        for i in range(start, stop, step):
            out[i] = i
        done.append(start)
        if start == 1:
            raise ValueError("part 1 failed")

    out = np.zeros(7)
    with pytest.raises(ValueError, match="part 1 failed"):
        run_parts(kernel, (out,), 7, 3, min_rows=1)
    assert sorted(done) == [0, 1, 2]
    np.testing.assert_array_equal(out, np.arange(7))


def test_import_planner_loads_no_numba_matplotlib_or_meshcat():
    """numba (and the plotting and viewer stacks) load when a command first needs them."""
    import subprocess
    import sys

    code = (
        "import sys, planner; "
        "sc = planner.load_scenario(); "
        "print(sorted(m for m in ('numba', 'matplotlib', 'meshcat') if m in sys.modules)); "
        "p = planner.build_problem(sc); "
        "import numpy as np; "
        "planner.evaluate(p, p.chromosome.random(np.random.default_rng(0), 1)[0]); "
        "print('numba' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    first, second = out.stdout.strip().splitlines()[-2:]
    assert first == "[]", first
    assert second == "True"  # and the kernels do load on first use
