#!/usr/bin/env python3
"""Benchmark the default planning run against two baselines, side by side.

(a) ``planner.plan`` on the default scenario at the paper's budget (50 x 200
    = 10,000 chromosome evaluations), as shipped (the planar backend of the
    search evaluator, ``PLANNER_BACKEND=auto``): the default optimizer (coarse
    screening of every child, full evaluation of the promising ones with
    Pinocchio's ``rneaInParallel`` at every search sample, the between-sample
    clearance check for the children that enter the population, compiled
    kernels for sampling, kinematics and clearances), then the final plan's
    dense (10x) and certified verification; and (a') the same with the
    paper's GA (``ga.optimizer = "paper"``: broad phase, pruning, evaluation
    memory, batched Pinocchio); and (a-general) the default run on the general
    backend (``PLANNER_BACKEND=general``: RNEA for the gravity too, Coal for
    every clearance below the margin after the compiled broad phase of
    ``planner.model.distance``, the general between-sample check), whose plan
    is compared with (a)'s.
(b) The paper GA's 10,000 requested chromosome evaluations, in its order, by a
    straightforward per-sample Python loop: ``pinocchio.rnea`` and
    ``pinocchio.computeCollisions`` one configuration at a time.
(c) The same evaluations by brute-force batching: every sample of every
    requested chromosome through one ``rneaInParallel`` and one
    ``computeCollisionsInParallel`` call per generation, no broad phase, no
    pruning, no memory.

All three give the same collision answer at every search sample (checked);
the planner's final plan is moreover certified between samples.  Reports the
median of ``--runs`` runs each, the ratios (``planar / (c)`` and
``general / (c)`` among them), evaluations per second, the default
optimizer's work counts, where the default run's time goes on each backend
(a timer around each compiled kernel, RNEA, the Coal calls and the
verification), the peak memory
(RSS) of the default run in a fresh process and the wall time of the whole
``planner plan`` command (figures included), and writes JSON.

``--fresh`` instead measures a first use: a new virtual environment with
this tree installed, then the whole first ``planner plan`` command with a
cold numba cache and a later one, side by side with (c) (issue 12's targets:
at most 3x and 1x (c)).

Usage:
    python scripts/bench.py [--runs 5] [--json docs/bench.json] [--quick]
    python scripts/bench.py --fresh [--runs 3] [--json docs/bench_fresh.json]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import planner  # first, as the planner command does: OpenMP PASSIVE (planner.parallel)

# isort: split
import pinocchio as pin

from planner.model.kinematics import end_effector_xy
from planner.parallel import run_parts
from planner.task.objective import BatchEvaluation, CachedEvaluator, indices, sample_genes
from planner.task.problem import Problem

TARGETS = {
    "plan_seconds": 1.0,
    "command_over_brute_force": 1.0,
    "ratio_loop": 20.0,
    "ratio_brute": 2.0,
    "peak_rss_mb": 300.0,
    "general_over_brute_force": 0.5,
    "planar5r_over_paper": 2.0,
}
#: Targets of ``--fresh`` (issue 12): the whole command, figures included, / (c).
FRESH_TARGETS = {
    "first_command_over_brute_force": 3.0,
    "later_command_over_brute_force": 1.0,
}


@contextlib.contextmanager
def backend(name: str):  # type: ignore[no-untyped-def]
    """Run the search evaluator on backend ``name`` (``PLANNER_BACKEND``) inside."""
    from planner.search.backend import ENV_VAR

    old = os.environ.get(ENV_VAR)
    os.environ[ENV_VAR] = name
    try:
        yield
    finally:
        if old is None:
            del os.environ[ENV_VAR]
        else:
            os.environ[ENV_VAR] = old


def record_batches(problem: Problem, seed: int) -> tuple[float, list[np.ndarray]]:
    """Run (a) once, recording every batch of chromosomes the GA asks for."""
    batches: list[np.ndarray] = []
    original = CachedEvaluator.__call__

    def spy(self: CachedEvaluator, genes: np.ndarray) -> BatchEvaluation:
        batches.append(np.array(genes, copy=True))
        return original(self, genes)

    CachedEvaluator.__call__ = spy  # type: ignore[method-assign]
    try:
        t0 = time.perf_counter()
        planner.plan(problem, seed=seed)
        elapsed = time.perf_counter() - t0
    finally:
        CachedEvaluator.__call__ = original  # type: ignore[method-assign]
    return elapsed, batches


def default_work(problem: Problem, seed: int) -> dict[str, int]:
    """One default run; what its optimizer did (chromosomes requested, screened, ...)."""
    from planner.search.default import FeasibilityFirstDE

    seen: dict[str, int] = {}
    original = FeasibilityFirstDE.run

    def run(self: FeasibilityFirstDE, *a, **k):  # type: ignore[no-untyped-def]
        out = original(self, *a, **k)
        seen.update(self.counters)
        return out

    FeasibilityFirstDE.run = run  # type: ignore[method-assign]
    try:
        planner.plan(problem, seed=seed)
    finally:
        FeasibilityFirstDE.run = original  # type: ignore[method-assign]
    return seen


#: Parts of the default run timed by :func:`profile_default_run`: label, and
#: (module or class, attribute) of each function counted in it; ("run_parts",
#: kernel) counts the kernel's calls through :func:`planner.parallel.run_parts`
#: (all of its threads' parts).
PROFILE_PARTS = {
    "rnea": [("planner.model.dynamics:Dynamics", "torques")],
    "full_evaluation_pass": [("run_parts", "search_samples")],
    "repair_and_indices": [("planner.planar.kernels", "search_values_into")],
    "screening": [("run_parts", "screen_into")],
    "between_samples": [("run_parts", "between_samples")],
    "verification": [("planner.planning", "verify")],
}
#: The same for the general backend's default run.
PROFILE_PARTS_GENERAL = {
    "rnea": [("planner.model.dynamics:Dynamics", "torques")],
    "broad_phase": [("run_parts", "pair_values_into")],
    "coal_distances": [("planner.model.collision:CollisionModel", "pair_distances")],
    "coal_collisions": [("planner.model.collision:CollisionModel", "collides")],
    "repair_and_indices": [("planner.planar.kernels", "search_values_into")],
    "between_samples": [("planner.search.evaluator:SearchEvaluator", "_between_general")],
    "verification": [("planner.planning", "verify")],
}
#: Modules that call :func:`planner.parallel.run_parts` (patched by the profile).
RUN_PARTS_CALLERS = ("planner.search.evaluator", "planner.model.distance")


def profile_default_run(
    problem: Problem, seed: int, runs: int, parts: dict | None = None
) -> dict[str, float]:
    """Where the default run's time goes [ms]: each of ``parts`` in the median run.

    Of ``runs`` runs, the one whose total is the median (the lower one of
    the middle two for an even count) is reported, part by part.

    ``parts`` is ``PROFILE_PARTS`` (the default) or ``PROFILE_PARTS_GENERAL``.
    A timer wraps each function; a call inside another timed one counts in
    the outer one only (RNEA inside the verification counts as verification,
    the final polish's as RNEA, the Coal calls of the general between-sample
    check as between samples).  ``rest`` is the run's time outside them: the
    optimizer's and the evaluator's Python and numpy, the rest of the polish.
    """
    import importlib

    parts = PROFILE_PARTS if parts is None else parts
    spent = dict.fromkeys(parts, 0.0)
    depth = [0]
    patched = []
    by_kernel = {
        name: part for part, t in parts.items() for where, name in t if where == "run_parts"
    }

    def timed_parts(kernel, *a, _f=run_parts, **k):  # type: ignore[no-untyped-def]
        part = by_kernel.get(getattr(kernel, "__name__", ""))
        if part is None or depth[0]:
            return _f(kernel, *a, **k)
        depth[0] += 1
        t0 = time.perf_counter()
        try:
            return _f(kernel, *a, **k)
        finally:
            spent[part] += time.perf_counter() - t0
            depth[0] -= 1

    for module in RUN_PARTS_CALLERS:
        owner = importlib.import_module(module)
        patched.append((owner, "run_parts", owner.run_parts))
        owner.run_parts = timed_parts
    for part, targets in parts.items():
        for where, name in targets:
            if where == "run_parts":
                continue
            module, _, cls = where.partition(":")
            owner = importlib.import_module(module)
            owner = getattr(owner, cls) if cls else owner
            original = getattr(owner, name)

            def timed(*a, _f=original, _part=part, **k):  # type: ignore[no-untyped-def]
                if depth[0]:
                    return _f(*a, **k)
                depth[0] += 1
                t0 = time.perf_counter()
                try:
                    return _f(*a, **k)
                finally:
                    spent[_part] += time.perf_counter() - t0
                    depth[0] -= 1

            setattr(owner, name, timed)
            patched.append((owner, name, original))
    per_run: dict[str, list[float]] = {part: [] for part in [*parts, "rest", "total"]}
    try:
        for _ in range(runs):
            for part in spent:
                spent[part] = 0.0
            t0 = time.perf_counter()
            planner.plan(problem, seed=seed)
            total = time.perf_counter() - t0
            for part, t in spent.items():
                per_run[part].append(1e3 * t)
            per_run["rest"].append(1e3 * (total - sum(spent.values())))
            per_run["total"].append(1e3 * total)
    finally:
        for owner, name, original in reversed(patched):
            setattr(owner, name, original)
    # the parts of one run, the one with the median total: they add up to its total
    # (medians taken part by part do not)
    totals = per_run["total"]
    middle = sorted(range(len(totals)), key=totals.__getitem__)[(len(totals) - 1) // 2]
    return {part: v[middle] for part, v in per_run.items()}


def brute_force(problem: Problem, genes: np.ndarray) -> BatchEvaluation:
    """(c): every sample and every pair, batched, nothing skipped."""
    g = problem.chromosome.check(genes)
    k = problem.scenario.trajectory.samples_per_segment
    s, durations, reachable = sample_genes(problem, g, k)
    n = problem.robot.nq
    Q = np.ascontiguousarray(s.q.reshape(-1, n).T)
    V = np.ascontiguousarray(s.qd.reshape(-1, n).T)
    A = np.ascontiguousarray(s.qdd.reshape(-1, n).T)
    dyn, col = problem.dynamics, problem.collision
    tau = np.asarray(pin.rneaInParallel(dyn.num_threads, dyn._pool, Q, V, A)).T
    hit = np.asarray(pin.computeCollisionsInParallel(col.num_threads, col._pool, Q, True))
    return indices(
        problem, s, tau.reshape(s.q.shape), durations, hit.reshape(s.q.shape[:2]), reachable
    )


def per_sample_loop(problem: Problem, genes: np.ndarray) -> BatchEvaluation:
    """(b): one Pinocchio call per sample, in Python."""
    g = problem.chromosome.check(genes)
    k = problem.scenario.trajectory.samples_per_segment
    s, durations, reachable = sample_genes(problem, g, k)
    robot = problem.robot
    model, data = robot.model, robot.model.createData()
    gm = problem.collision.geometry_model
    gd = pin.GeometryData(gm)
    for req in gd.collisionRequests:
        req.gjk_tolerance = planner.model.collision.GJK_TOLERANCE
    tau = np.empty(s.q.shape)
    hit = np.zeros(s.q.shape[:2], dtype=bool)
    ee = np.empty(s.q.shape[:2] + (3,))
    for b in range(s.q.shape[0]):
        for j in range(s.q.shape[1]):
            q = s.q[b, j]
            tau[b, j] = pin.rnea(model, data, q, s.qd[b, j], s.qdd[b, j])
            hit[b, j] = pin.computeCollisions(model, data, gm, gd, q, True)
            ee[b, j] = pin.updateFramePlacement(model, data, robot.ee_frame_id).translation
    ev = indices(problem, s, tau, durations, hit, reachable)
    # the path length from Pinocchio's frames must match the package's FK
    assert np.allclose(
        np.stack([ee[..., 0], ee[..., 2]], -1)[reachable], end_effector_xy(robot, s.q)[reachable]
    )
    return ev


def time_replay(fn, problem: Problem, batches: list[np.ndarray]) -> tuple[float, list]:
    t0 = time.perf_counter()
    out = [fn(problem, b) for b in batches]
    return time.perf_counter() - t0, out


def peak_rss_of_default_run(seed: int) -> dict[str, float]:
    """Peak memory [MB] of a fresh process that imports planner and runs plan().

    Returns the peak RSS after the imports (library code and data: Python,
    NumPy, Pinocchio, Coal, numba/llvmlite), after a first ``plan`` call
    (numba's compiler state and the cached kernels join it) and the peak of
    the Python and NumPy allocations the ``plan`` call itself makes
    (``tracemalloc``, a second call), which is the planner's own share.

    The peak is the process's ``VmHWM`` (Linux): ``ru_maxrss`` of a child
    started by fork and exec also counts the parent's pages at the fork, so
    it reports this big benchmark process's size, not the child's.
    """
    code = (
        "import tracemalloc, planner\n"
        "def peak():\n"
        "    for line in open('/proc/self/status'):\n"
        "        if line.startswith('VmHWM:'): return int(line.split()[1]) / 1024\n"
        "imports = peak()\n"
        f"planner.plan(planner.load_scenario(), seed={seed})\n"
        "run = peak()\n"
        "tracemalloc.start()\n"
        f"planner.plan(planner.load_scenario(), seed={seed})\n"
        "own = tracemalloc.get_traced_memory()[1] / 2**20\n"
        "print(imports, run, own)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    imports, run, own = (float(v) for v in out.stdout.strip().splitlines()[-1].split())
    return {"after_imports": imports, "peak": run, "plan_allocations": own}


def command_seconds(runs: int) -> list[float]:
    """Wall time of the whole ``planner plan`` command, figures included."""
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(runs):
            t0 = time.perf_counter()
            subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "planner",
                    "plan",
                    "--quiet",
                    "--out",
                    str(Path(tmp) / str(r)),
                ],
                check=True,
                capture_output=True,
            )
            times.append(time.perf_counter() - t0)
    return times


#: Run in the fresh environment with an empty numba cache: each plan kernel's
#: compile time [s] in one process (inner functions count in the first kernel
#: that compiles them), as JSON.
COMPILE_COSTS = """
import json, time
from numba.core import event
from planner.planar import kernels
spent, stack = {}, []
class Timer(event.Listener):
    def on_start(self, ev):
        stack.append(time.perf_counter())
    def on_end(self, ev):
        t = time.perf_counter() - stack.pop()
        if not stack:
            name = ev.data["dispatcher"].py_func.__name__
            spent[name] = spent.get(name, 0.0) + t
event.register("numba:compile", Timer())
t0 = time.perf_counter()
kernels.compile_kernels()
spent["all"] = time.perf_counter() - t0
print(json.dumps(spent))
"""


def fresh_install(runs: int, seed: int, json_path: Path | None) -> int:
    """``--fresh``: the first and a later ``planner plan`` after a fresh install, and (c).

    Copies this working tree (its tracked and untracked, not ignored files)
    to a temporary folder, installs it with ``pip install -e .`` into a new
    virtual environment (pip's download cache is reused: the install's time
    is reported, not benched), then ``runs`` times: the whole ``planner
    plan`` command with a new, empty numba cache and none of the package's
    bytecode (a first run, as on a fresh clone), and again
    with that cache (a later run).  (c), the brute-force batched reference,
    is timed in this process between them.  Every run's result.json must be
    byte for byte the same.
    """
    root = Path(__file__).resolve().parents[1]
    listed = subprocess.run(
        ["git", "-C", str(root), "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        check=True,
        capture_output=True,
    ).stdout.decode()
    scenario = planner.load_scenario()
    problem = planner.build_problem(
        scenario.replace(ga=dataclasses.replace(scenario.ga, optimizer="paper"))
    )
    _, batches = record_batches(problem, seed)  # (c)'s workload, and its warm-up
    time_replay(brute_force, problem, batches)
    first, later, brute, results = [], [], [], []
    with tempfile.TemporaryDirectory(prefix="planner-fresh-") as tmp:
        src, venv = Path(tmp) / "src", Path(tmp) / "venv"
        for name in filter(None, listed.split("\0")):
            if (root / name).is_file():
                (src / name).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(root / name, src / name)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run(
            [str(venv / "bin" / "python"), "-m", "pip", "install", "-q", "-e", "."],
            cwd=src,
            check=True,
        )
        install = time.perf_counter() - t0
        command = [str(venv / "bin" / "planner"), "plan", "--seed", str(seed), "--out"]
        for r in range(runs):
            env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(tmp) / f"numba-{r}"))
            env.pop("PYTHONPATH", None)
            for cache in src.rglob("__pycache__"):  # the package's bytecode cold too
                shutil.rmtree(cache, ignore_errors=True)
            for label, times in (("first", first), ("later", later)):
                out = Path(tmp) / f"{label}-{r}"
                t0 = time.perf_counter()
                subprocess.run([*command, str(out)], cwd=tmp, env=env, check=True,
                               capture_output=True)  # fmt: skip
                times.append(time.perf_counter() - t0)
                results.append((out / "result.json").read_bytes())
            brute.append(time_replay(brute_force, problem, batches)[0])
        env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(tmp) / "numba-costs"))
        env.pop("PYTHONPATH", None)
        costs = json.loads(
            subprocess.run(
                [str(venv / "bin" / "python"), "-c", COMPILE_COSTS],
                cwd=tmp,
                env=env,
                check=True,
                capture_output=True,
                text=True,
            ).stdout.splitlines()[-1]
        )
    same = all(r == results[0] for r in results)
    med = {
        k: statistics.median(v) for k, v in (("first", first), ("later", later), ("brute", brute))
    }
    result = {
        "machine": machine(problem),
        "runs": runs,
        "install_seconds": install,
        "seconds": {"first_command": first, "later_command": later, "brute_force_batched": brute},
        "median_seconds": {
            "first_command": med["first"],
            "later_command": med["later"],
            "brute_force_batched": med["brute"],
        },
        "ratio": {
            "first_command_over_brute_force": med["first"] / med["brute"],
            "later_command_over_brute_force": med["later"] / med["brute"],
        },
        "same_result_json": same,
        "compile_seconds_one_process": costs,
        "targets": FRESH_TARGETS,
    }
    result["targets_met"] = {k: result["ratio"][k] <= v for k, v in FRESH_TARGETS.items()}
    print(f"fresh install (pip install -e ., a new venv): {install:.1f} s, not benched")
    print(f"{'':36}{'median [s]':>12}{'/ (c)':>9}{'target':>9}")
    for label, key, target in (
        (
            "first planner plan (cold caches)",
            "first",
            FRESH_TARGETS["first_command_over_brute_force"],
        ),
        ("later planner plan", "later", FRESH_TARGETS["later_command_over_brute_force"]),
        ("(c) brute-force batched", "brute", None),
    ):
        goal = f"{target:9.1f}" if target else ""
        print(f"{label:36}{med[key]:12.3f}{med[key] / med['brute']:9.3f}{goal}")
    print(f"every result.json the same: {same}")
    print(
        "compile [s] in one process, each kernel with the inner functions it compiled first: "
        + ", ".join(f"{k} {v:.1f}" for k, v in sorted(costs.items(), key=lambda kv: -kv[1]))
    )
    if json_path is not None:
        json_path.write_text(json.dumps(result, indent=1) + "\n")
        print(f"wrote {json_path}")
    return 0 if same and all(result["targets_met"].values()) else 1


def machine(problem: Problem) -> dict[str, object]:
    """The machine, for every absolute figure."""
    return {
        "cpus": os.cpu_count(),
        "affinity": len(os.sched_getaffinity(0)),
        "cpu": _cpu_name(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "pinocchio": pin.__version__,
        "numpy": np.__version__,
        "planner_threads": problem.dynamics.num_threads,
    }


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


#: The issue's target: a UR5 shelf plan at most this many times the paper's, same run.
SPATIAL_RATIO_TARGET = 3.0


def spatial(runs: int, seed: int, json_path: Path | None, quick: bool = False) -> int:
    """``planner.plan`` on each shipped spatial scenario against the paper's, interleaved.

    Medians of ``runs`` runs each, at the paper's budget (``--quick``: population
    10, 6 generations), after one warm-up run of each (imports, compiled kernels).
    """
    import dataclasses

    names = ("paper", "ur5_shelf", "panda_table", "so100_desk")
    problems = {}
    for name in names:
        sc = planner.load_scenario(None if name == "paper" else f"builtin:{name}.toml")
        if quick:
            sc = sc.replace(ga=dataclasses.replace(sc.ga, population=10, generations=6))
        problems[name] = planner.build_problem(sc)
    seconds: dict[str, list[float]] = {n: [] for n in names}
    feasible: dict[str, bool] = {}
    for name in names:  # warm-up
        feasible[name] = planner.plan(problems[name], seed=seed).feasible
    for _ in range(runs):
        for name in names:
            t0 = time.perf_counter()
            planner.plan(problems[name], seed=seed)
            seconds[name].append(time.perf_counter() - t0)
    med = {n: statistics.median(v) for n, v in seconds.items()}
    ratio = {n: med[n] / med["paper"] for n in names}
    for n in names:
        print(f"{n:12s} {med[n]:8.3f} s  {ratio[n]:6.2f} x paper  verified: {feasible[n]}")
    met = ratio["ur5_shelf"] <= SPATIAL_RATIO_TARGET
    print(f"target ur5_shelf <= {SPATIAL_RATIO_TARGET:g} x paper: {'met' if met else 'NOT met'}")
    if json_path is not None:
        data = {
            "machine": machine(problems["paper"]),
            "runs": runs,
            "quick": quick,
            "seconds": seconds,
            "median_seconds": med,
            "ratio_to_paper": ratio,
            "verified_seed": feasible,
            "target_met": met,
        }
        json_path.write_text(json.dumps(data, indent=2) + "\n")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=5, help="runs per measurement (>= 1)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="reduced budget (population 10, 10 generations), for tests",
    )
    parser.add_argument(
        "--fresh",
        action="store_true",
        help="a new virtual environment and a cold compile cache: the first and a later "
        "planner plan command, against (c)",
    )
    parser.add_argument(
        "--spatial",
        action="store_true",
        help="instead: planner.plan on the shipped spatial scenarios against the paper's",
    )
    args = parser.parse_args(argv)
    if args.runs < 1:
        parser.error("--runs must be >= 1")
    if args.spatial:
        return spatial(args.runs, args.seed, args.json, args.quick)
    if args.fresh:
        return fresh_install(args.runs, args.seed, args.json)
    scenario = planner.load_scenario()
    if args.quick:
        import dataclasses

        scenario = scenario.replace(
            ga=dataclasses.replace(scenario.ga, population=10, generations=10)
        )
    default = planner.build_problem(scenario)
    with backend("auto"):
        work = default_work(default, args.seed)  # also the warm-up (imports, caches, threads)
    with backend("general"):
        work_general = default_work(default, args.seed)  # and the general backend's
        general_plan = planner.plan(default, seed=args.seed)
    with backend("auto"):
        planar_plan = planner.plan(default, seed=args.seed)
    # the shipped 5R scenario at the same budget (issue: at most 2x the paper's time)
    five = planner.load_scenario("builtin:planar5r.toml")
    five = five.replace(ga=scenario.ga)
    five_problem = planner.build_problem(five)
    five_plan = planner.plan(five_problem, seed=args.seed)
    default_scenario = scenario
    import dataclasses as _dc

    scenario = scenario.replace(ga=_dc.replace(scenario.ga, optimizer="paper"))
    problem = planner.build_problem(scenario)
    planner.plan(problem, seed=args.seed)

    plan_times, general_times, paper_times, loop_times, brute_times = [], [], [], [], []
    five_times: list[float] = []
    batches: list[np.ndarray] = []
    for _ in range(args.runs):
        with backend("auto"):
            t0 = time.perf_counter()
            planner.plan(default, seed=args.seed)
            plan_times.append(time.perf_counter() - t0)
        with backend("general"):
            t0 = time.perf_counter()
            planner.plan(default, seed=args.seed)
            general_times.append(time.perf_counter() - t0)
        with backend("auto"):
            t0 = time.perf_counter()
            planner.plan(five_problem, seed=args.seed)
            five_times.append(time.perf_counter() - t0)
        t_paper, batches = record_batches(problem, args.seed)
        paper_times.append(t_paper)
        t_b, ev_b = time_replay(brute_force, problem, batches)
        brute_times.append(t_b)
        t_l, ev_l = time_replay(per_sample_loop, problem, batches)
        loop_times.append(t_l)
    # same collision answers at every sample, three ways
    fast = CachedEvaluator(problem)
    for b, eb, el in zip(batches, ev_b, ev_l, strict=True):
        ef = fast(b)
        assert np.array_equal(ef.collision_free, eb.collision_free)
        assert np.array_equal(ef.collision_free, el.collision_free)
        # equal up to rounding: batch shapes change numpy's summation order
        assert np.allclose(ef.fitness, eb.fitness, rtol=1e-12, atol=0.0)
    # the default run on one thread, side by side (results do not depend on it)
    single = planner.build_problem(default_scenario, num_threads=1)
    planner.plan(single, seed=args.seed)
    one_thread = []
    for _ in range(args.runs):
        t0 = time.perf_counter()
        planner.plan(single, seed=args.seed)
        one_thread.append(time.perf_counter() - t0)
    evaluations = int(sum(len(b) for b in batches))
    med = {
        k: statistics.median(v)
        for k, v in (
            ("plan", plan_times),
            ("general", general_times),
            ("planar5r", five_times),
            ("paper", paper_times),
            ("loop", loop_times),
            ("brute", brute_times),
        )
    }
    with backend("auto"):
        profile = profile_default_run(default, args.seed, max(args.runs, 5))
    with backend("general"):
        profile_general = profile_default_run(
            default, args.seed, max(args.runs, 5), PROFILE_PARTS_GENERAL
        )
    cmd = [] if args.quick else command_seconds(max(3, min(args.runs, 5)))
    rss = peak_rss_of_default_run(args.seed)
    result = {
        "machine": machine(problem),
        "budget": {
            "population": scenario.ga.population,
            "generations": scenario.ga.generations,
            "chromosome_evaluations": evaluations,
            "samples_per_chromosome": 2 * scenario.trajectory.samples_per_segment + 1,
        },
        "runs": args.runs,
        "seconds": {
            "plan": plan_times,
            "plan_general_backend": general_times,
            "plan_planar5r": five_times,
            "plan_paper_optimizer": paper_times,
            "per_sample_loop": loop_times,
            "brute_force_batched": brute_times,
            "planner_plan_command": cmd,
            "plan_one_thread": one_thread,
        },
        "median_seconds": {
            "plan": med["plan"],
            "plan_general_backend": med["general"],
            "plan_planar5r": med["planar5r"],
            "plan_paper_optimizer": med["paper"],
            "per_sample_loop": med["loop"],
            "brute_force_batched": med["brute"],
            "planner_plan_command": statistics.median(cmd) if cmd else None,
            "plan_one_thread": statistics.median(one_thread),
        },
        "ratio": {
            "per_sample_loop_over_plan": med["loop"] / med["plan"],
            "brute_force_over_plan": med["brute"] / med["plan"],
            "planar_over_brute_force": med["plan"] / med["brute"],
            "general_over_brute_force": med["general"] / med["brute"],
            "general_over_planar": med["general"] / med["plan"],
            "planar5r_over_paper": med["planar5r"] / med["plan"],
        },
        "plans": {
            "planar_penalty": planar_plan.evaluation.penalty,
            "general_penalty": general_plan.evaluation.penalty,
            "planar_feasible": planar_plan.feasible,
            "general_feasible": general_plan.feasible,
            "planar5r_penalty": five_plan.evaluation.penalty,
            "planar5r_feasible": five_plan.feasible,
            "max_gene_difference": float(np.abs(planar_plan.genes - general_plan.genes).max()),
        },
        "evaluations_per_second": {
            "plan": evaluations / med["plan"],
            "per_sample_loop": evaluations / med["loop"],
            "brute_force_batched": evaluations / med["brute"],
        },
        "default_optimizer_work": work,
        "default_optimizer_work_general_backend": work_general,
        "default_run_profile_ms": profile,
        "default_run_profile_ms_general_backend": profile_general,
        "peak_rss_mb_default_run": rss["peak"],
        "peak_rss_mb_after_imports": rss["after_imports"],
        "plan_allocations_peak_mb": rss["plan_allocations"],
        "peak_rss_mb_this_process": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "targets": TARGETS,
    }
    checks = {
        "plan_seconds": med["plan"] <= TARGETS["plan_seconds"],
        "ratio_loop": result["ratio"]["per_sample_loop_over_plan"] >= TARGETS["ratio_loop"],
        "ratio_brute": result["ratio"]["brute_force_over_plan"] >= TARGETS["ratio_brute"],
        "peak_rss_mb": rss["peak"] <= TARGETS["peak_rss_mb"],
        "general_over_brute_force": result["ratio"]["general_over_brute_force"]
        <= TARGETS["general_over_brute_force"],
        "planar5r_over_paper": result["ratio"]["planar5r_over_paper"]
        <= TARGETS["planar5r_over_paper"],
    }
    if cmd:
        checks["command_over_brute_force"] = (
            statistics.median(cmd) / med["brute"] <= TARGETS["command_over_brute_force"]
        )
    result["targets_met"] = checks
    print(
        f"budget: {evaluations} chromosome evaluations x "
        f"{result['budget']['samples_per_chromosome']} samples, {args.runs} runs, "
        f"{result['machine']['affinity']} CPUs, {problem.dynamics.num_threads} threads"
    )
    print(f"{'':36}{'median [s]':>12}{'evals/s':>12}{'x plan':>9}{'/ (c)':>9}")
    for label, key in (
        ("(a) planner.plan (default, planar)", "plan"),
        ("(a-general) the same, general", "general"),
        ("(a-5R) default, shipped planar5r", "planar5r"),
        ("(a') planner.plan, paper GA", "paper"),
        ("(b) per-sample Python loop", "loop"),
        ("(c) brute-force batched", "brute"),
    ):
        print(
            f"{label:36}{med[key]:12.3f}{evaluations / med[key]:12.0f}"
            f"{med[key] / med['plan']:9.1f}{med[key] / med['brute']:9.3f}"
        )
    label = "(a) on 1 thread"
    print(f"{label:36}{statistics.median(one_thread):12.3f}")
    if cmd:
        c_cmd = statistics.median(cmd)
        print(
            f"{'planner plan command (figures)':36}{c_cmd:12.3f}{'':21}{c_cmd / med['brute']:9.3f}"
        )
    plans = result["plans"]
    print(
        f"plans, seed {args.seed}: F_penalty planar {plans['planar_penalty']!r} "
        f"(feasible {plans['planar_feasible']}), general {plans['general_penalty']!r} "
        f"(feasible {plans['general_feasible']}), genes differ by at most "
        f"{plans['max_gene_difference']:.1e}"
    )
    print("default optimizer: " + ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in work.items()))
    print(
        "where the default run's time goes [ms, the run of median total]: "
        + ", ".join(f"{k.replace('_', ' ')} {v:.1f}" for k, v in profile.items())
    )
    print(
        "the same on the general backend: "
        + ", ".join(f"{k.replace('_', ' ')} {v:.1f}" for k, v in profile_general.items())
    )
    print(
        f"peak RSS of the default run: {rss['peak']:.0f} MB ({rss['after_imports']:.0f} MB "
        f"after the imports; the plan call's own allocations peak at "
        f"{rss['plan_allocations']:.1f} MB)"
    )
    print("targets: " + ", ".join(f"{k} {'met' if v else 'MISSED'}" for k, v in checks.items()))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
