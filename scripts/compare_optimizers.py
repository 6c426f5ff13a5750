#!/usr/bin/env python3
"""Compare the optimizers on the paper's scenario, random obstacle layouts and more.

For every scenario (the packaged paper scenario, ``--layouts`` random ones
drawn reproducibly from ``--layout-seed``, each with a start and a goal that
admit a plan: one is found and verified before the layout is kept, the
packaged 5R arm's scenario ``planar5r``, and the paper's scenario with 2 and 3
via points, ``paper_mp2`` and ``paper_mp3``; ``--scenarios`` picks some) it runs
every optimizer for ``--seeds`` seeds at the scenario's budget (population x
generations = 10,000 chromosome evaluations) through :func:`planner.plan`, and
finds a best known plan with a budget ``--best-factor`` times larger (every
optimizer once, plus every run above; only plans that pass the dense,
certified verification count).  It reports per scenario and optimizer: the
share of runs whose plan is verified feasible, the median and interquartile
range of F_penalty (a run without a verified plan counts as +inf), the median
ratio to the best known, and the time per run; as a Markdown table
(``compare.md``), a box plot (``compare.png``) and JSON (``compare.json``).

The GA runs are one sweep (:mod:`planner.sweep`): every scenario written as
a TOML file, one sweep spec per scenario and budget, run on a local Dask
cluster of ``--processes`` workers (``PLANNER_NUM_THREADS=1``) into the SQLite
database ``--db`` (a rerun of the same command resumes it); each run is the
plan ``planner plan --scenario FILE --seed N --optimizer NAME`` makes.  The
sampling pipeline's runs (OMPL RRT-Connect + TOPP-RA) run in this process.
``--merge OLD.json`` keeps the runs of an earlier compare.json for every
(scenario, optimizer) pair this run does not redo, so a run restricted with
``--scenarios`` and ``--optimizers`` still reports every row (best known is
then the best of old and new runs).

Usage:
    python scripts/compare_optimizers.py [--out docs] [--seeds 20] [--layouts 5]
    python scripts/compare_optimizers.py --optimizers default \
        --scenarios paper,planar5r,paper_mp2,paper_mp3 --merge docs/compare.json --out docs
    python scripts/compare_optimizers.py --quick --out /tmp/cmp   # seconds, for tests
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

OPTIMIZERS = ("default", "paper", "cmaes", "de", "rrt_toppra", "retimed", "refined")
#: The default optimizer with ``trajectory.retime = "toppra"``: the search's plan retimed
#: time-optimally (docs/retiming.md).  Not the paper's family: left out of the best known.
RETIMED = "retimed"
#: :data:`RETIMED` with the path refinement (``trajectory.refine_paths`` =
#: :data:`REFINE_PATHS`): the plan's path moved where its retiming scores lower.
REFINED = "refined"
REFINE_PATHS = 1200
#: The sweep's (retime, refine_paths) of each optimizer that is the default one retimed.
RETIMINGS = {RETIMED: ("toppra", 0), REFINED: ("toppra", REFINE_PATHS)}
#: The standard pipeline of spatial arms (OMPL's RRT-Connect, then TOPP-RA), run on
#: the spatial scenarios only; the GA optimizers other than "default" on the planar ones.
PIPELINE = "rrt_toppra"
SPATIAL_SCENARIOS = ("ur5_shelf", "panda_table", "so100_desk")
PAPER_PENALTY = 42.217  # the paper's Table 2: 2*0 + 11.177 + 3*6.180 + 4*3.125
#: Scenarios beyond the paper's and the random layouts (``--scenarios``).
EXTRA_SCENARIOS = ("planar5r", "paper_mp2", "paper_mp3", *SPATIAL_SCENARIOS)
#: Targets of the issue for the default optimizer beyond the general ones.
PAPER_MEDIAN_TARGET = 24.30
PLANAR5R_RATIO_TARGET = 1.02
TIME_RATIO_TARGET = 2.0
#: Issue 16: the retimed and refined plan's median F_penalty on the paper's scenario,
#: below optimal control's 21.37 (Crocoddyl Box-FDDP, warm-started by hand).
RETIMED_PAPER_TARGET = 21.3


# -- scenarios -----------------------------------------------------------------------------


def random_layout(rng: np.random.Generator, base: Any, n_obstacles: int = 4) -> Any:
    """A random task on the paper's arm: start, goal and circular obstacles.

    Start and goal end-effector positions lie 1.2-2.4 m from the base, 90-180
    degrees apart around it; obstacles have radii 0.15-0.25 m and centres
    0.8-2.5 m from the base, two of them between the start's and the goal's
    directions (across the short way round), the others anywhere.  Returns a
    scenario; :func:`planner.build_problem` rejects the ones no plan can solve
    (start colliding, goal in an obstacle, out of reach).
    """
    import planner

    def point(r_lo: float, r_hi: float, phi: float) -> tuple[float, float]:
        r = rng.uniform(r_lo, r_hi)
        return (round(r * math.cos(phi), 3), round(r * math.sin(phi), 3))

    phi_start = rng.uniform(-math.pi, math.pi)
    phi_goal = phi_start + rng.choice([-1, 1]) * rng.uniform(math.pi / 2, math.pi)
    # two obstacles across the direct way round, two anywhere
    phis = [phi_start + rng.uniform(0.2, 0.8) * (phi_goal - phi_start) for _ in range(2)]
    phis += [rng.uniform(-math.pi, math.pi) for _ in range(n_obstacles - 2)]
    obstacles = tuple(
        planner.Obstacle(
            center=point(0.8, 2.5, phi), radius=round(float(rng.uniform(0.15, 0.25)), 3)
        )
        for phi in phis[:n_obstacles]
    )
    return base.replace(
        start=dataclasses.replace(
            base.start,
            position=point(1.2, 2.4, phi_start),
            orientation=round(float(rng.uniform(-math.pi, math.pi)), 4),
        ),
        goal=dataclasses.replace(base.goal, position=point(1.2, 2.4, phi_goal)),
        obstacles=obstacles,
    )


def with_optimizer(scenario: Any, name: str, budget_factor: int = 1) -> Any:
    """The scenario with ``ga.optimizer = name`` and ``budget_factor`` x the generations."""
    ga = dataclasses.replace(
        scenario.ga, optimizer=name, generations=scenario.ga.generations * budget_factor
    )
    return scenario.replace(ga=ga)


def extra_scenario(name: str, paper: Any, quick: bool) -> Any:
    """One of :data:`EXTRA_SCENARIOS`: the packaged 5R scenario, or the paper's with m_p vias."""
    import planner

    if name in SPATIAL_SCENARIOS:
        sc = planner.load_scenario(f"builtin:{name}.toml")
        if quick:
            ga = dataclasses.replace(sc.ga, population=10, generations=6)
            sc = sc.replace(ga=ga)
        return sc
    if name == "planar5r":
        sc = planner.load_scenario("builtin:planar5r.toml")
        if quick:  # the budget of --quick, as the paper's scenario gets
            sc = sc.replace(ga=paper.ga, trajectory=paper.trajectory)
        return sc
    via_points = int(name.removeprefix("paper_mp"))
    return paper.replace(trajectory=dataclasses.replace(paper.trajectory, via_points=via_points))


def make_layouts(count: int, seed: int, base: Any, quick: bool) -> list[tuple[str, Any]]:
    """``count`` random layouts that admit a verified plan (found by the default optimizer)."""
    import planner
    from planner.exceptions import PlannerError

    out: list[tuple[str, Any]] = []
    attempt = 0
    while len(out) < count:
        if attempt > 1000:  # pragma: no cover - a layout is found in a few attempts
            raise RuntimeError("no layout admitting a plan in 1000 attempts")
        rng = np.random.default_rng([seed, len(out), attempt])
        attempt += 1
        sc = random_layout(rng, base, n_obstacles=1 if quick else 4)
        try:
            problem = planner.build_problem(sc)
        except PlannerError:
            continue
        found = any(planner.plan(problem, seed=s).feasible for s in range(1 if quick else 2))
        if found:
            out.append((f"layout{len(out) + 1}", sc))
    return out


# -- runs ----------------------------------------------------------------------------------


def _run_pipeline(job: tuple[str, dict, str, int, int]) -> dict:
    """One run of RRT-Connect + TOPP-RA, scored with F_penalty and the dense check."""
    import planner
    from planner.search.sampling_baseline import BaselineError, plan_problem
    from planner.task.scenario import scenario_from_dict

    name, data, optimizer, seed, factor = job
    problem = planner.build_problem(scenario_from_dict(data))
    t0 = time.perf_counter()
    t_total = rate = math.nan
    try:
        r = plan_problem(problem, seed)
        feasible, penalty = r.verified, r.penalty
        t_total = float(r.t_total)
        # its motion is sampled (a spline's samples), not a polynomial: the rate between samples
        dt = np.diff(r.plan.times)[:, None]
        rate = float(np.abs(np.diff(r.plan.tau, axis=0) / np.where(dt > 0, dt, np.inf)).max())
    except BaselineError:
        feasible, penalty = False, math.inf
    return {
        "scenario": name,
        "optimizer": optimizer,
        "seed": seed,
        "budget_factor": factor,
        "feasible": bool(feasible),
        "penalty": float(penalty) if feasible else math.inf,
        "search_penalty": float(penalty),
        "evaluations": 0,
        "seconds": time.perf_counter() - t0,
        "t_total": t_total,
        "max_torque_rate": rate,
        "genes": [],
    }


def _applies(scenario: str, optimizer: str) -> bool:
    """Spatial scenarios: the default optimizer and the pipeline; planar: the GA optimizers.

    The default optimizer retimed (:data:`RETIMED`, :data:`REFINED`) runs on every scenario.
    """
    if scenario in SPATIAL_SCENARIOS:
        return optimizer in ("default", PIPELINE, *RETIMINGS)
    return optimizer != PIPELINE


#: Ablations of the default optimizer: name -> (FeasibilityFirstDE kwargs, SearchSettings kwargs).
VARIANTS: dict[str, tuple[dict, dict]] = {
    "default": ({}, {}),
    "no time-scaling repair": ({}, {"repair": False}),
    "no between-sample check": ({}, {"refine_levels": 0}),
    "no coarse screening": ({"screen": False}, {}),
    "four islands of half the population": ({"islands": 4}, {}),
    "no restarts or early stop": ({"stall_generations": 0}, {}),
    "coarse grid 10/segment": ({}, {"coarse_samples_per_segment": 10}),
}


def _run_variant(job: tuple[str, dict, str, int]) -> dict:
    """One run of a variant of the default optimizer, verified as :func:`planner.plan` does."""
    import planner
    from planner.search import FeasibilityFirstDE, SearchSettings
    from planner.task.scenario import scenario_from_dict

    name, data, variant, seed = job
    kwargs, settings = VARIANTS[variant]
    sc = scenario_from_dict(data)
    problem = planner.build_problem(sc)
    t0 = time.perf_counter()
    opt = FeasibilityFirstDE(problem, sc.ga, settings=SearchSettings(**settings), **kwargs)
    result = opt.run(np.random.default_rng(seed))
    feasible, penalty = False, math.inf
    for genes in result.candidates:
        if planner.verify(problem, genes).passed and planner.evaluate(problem, genes).feasible:
            feasible, penalty = True, planner.evaluate(problem, genes).penalty
            break
    return {
        "scenario": name,
        "optimizer": variant,
        "seed": seed,
        "feasible": feasible,
        "penalty": float(penalty),
        "seconds": time.perf_counter() - t0,
        "fully_evaluated": opt.counters["fully_evaluated"],
    }


def ablation(scenarios: list[tuple[str, Any]], seeds: int, processes: int, out: Path) -> None:
    """Run every variant of :data:`VARIANTS` and write ablation.md and ablation.json."""
    data = {n: sc.to_dict() for n, sc in scenarios}
    jobs = [(n, data[n], v, s) for n, _ in scenarios for v in VARIANTS for s in range(seeds)]
    if processes <= 1:
        _init_worker()
        runs = [_run_variant(j) for j in jobs]
    else:
        with ProcessPoolExecutor(processes, initializer=_init_worker) as pool:
            runs = list(pool.map(_run_variant, jobs))
    lines = [
        "| scenario | variant | verified feasible | median F_penalty | IQR "
        "| full evaluations | time per run [s] |",
        "|---|---|---|---|---|---|---|",
    ]
    for n, _ in scenarios:
        for v in VARIANTS:
            rs = [r for r in runs if r["scenario"] == n and r["optimizer"] == v]
            pen = [r["penalty"] for r in rs]
            lines.append(
                f"| {n} | {v} | {100 * sum(r['feasible'] for r in rs) / len(rs):.0f} % "
                f"| {_fmt(quantile(pen, 0.5))} | {_fmt(quantile(pen, 0.25))} – "
                f"{_fmt(quantile(pen, 0.75))} "
                f"| {statistics.median(r['fully_evaluated'] for r in rs):.0f} "
                f"| {statistics.median(r['seconds'] for r in rs):.2f} |"
            )
    text = "\n".join(lines) + "\n"
    out.mkdir(parents=True, exist_ok=True)
    (out / "ablation.md").write_text(text)
    safe = [{k: ("inf" if v == math.inf else v) for k, v in r.items()} for r in runs]
    (out / "ablation.json").write_text(json.dumps({"seeds": seeds, "runs": safe}, indent=1))
    print(text)


def _init_worker() -> None:
    os.environ["PLANNER_NUM_THREADS"] = "1"


def _sweep_spec(
    folder: Path,
    name: str,
    optimizers: list[str],
    seeds: list[int],
    factor: int,
    retime: tuple[str, int] = ("none", 0),
):
    """The sweep spec of one scenario's GA runs at ``factor`` x its budget.

    ``retime``: the runs' ``trajectory.retime`` and ``trajectory.refine_paths``.
    """
    from planner.sweep import spec_from_dict

    data: dict[str, Any] = {
        "scenarios": [f"{name}.toml"],
        "seeds": seeds,
        "optimizers": optimizers,
    }
    grid: dict[str, list[Any]] = {}
    if factor > 1:
        import planner

        generations = planner.load_scenario(folder / f"{name}.toml").ga.generations
        grid["ga.generations"] = [generations * factor]
    if retime[0] != "none":
        grid["trajectory.retime"] = [retime[0]]
    if retime[1]:
        grid["trajectory.refine_paths"] = [retime[1]]
    if grid:
        data["grid"] = grid
    return spec_from_dict(data, folder)


def _run_of(row: dict, name: str, factor: int, label: str | None = None) -> dict:
    """A sweep row as a run of this comparison (a plan not verified scores +inf).

    ``label``: the optimizer's name in the comparison (default: the row's).
    """
    result = json.loads(row["result_json"]) if row["result_json"] else None
    if row["status"] != "ok" or result is None:
        raise RuntimeError(f"{name}/{row['optimizer']} seed {row['seed']}: {row['error']}")
    penalty = math.inf if row["penalty"] is None else float(row["penalty"])
    return {
        "scenario": name,
        "optimizer": label or row["optimizer"],
        "seed": row["seed"],
        "budget_factor": factor,
        "feasible": bool(row["feasible"]),
        "penalty": penalty if row["feasible"] else math.inf,
        "search_penalty": penalty,
        "evaluations": int(row["evaluations"]),
        "seconds": float(row["search_seconds"]),
        "t_total": float(result["indices"]["t_total"]),
        "max_torque_rate": float(max(result["key_states"]["max_abs_tau_rate"])),
        "genes": [float(v) for v in result["genes"].values()],
    }


def run_all(jobs: list[tuple], processes: int, folder: Path, db: Path) -> list[dict]:
    """Run jobs: the GA optimizers' as one sweep, the sampling pipeline's in this process.

    Every scenario is written to ``folder`` as NAME.toml; the GA runs of each
    (scenario, budget factor) are a sweep spec (:mod:`planner.sweep`) over
    its optimizers and seeds, all run on one local Dask cluster of
    ``processes`` workers into the SQLite file ``db``, which a rerun of the
    same command resumes.  Returns the runs in the order of ``jobs``.
    """
    from planner.sweep import ResultsDB, combine, run_sweep
    from planner.task.scenario import scenario_from_dict, scenario_toml

    folder.mkdir(parents=True, exist_ok=True)
    for name, data, *_ in jobs:
        path = folder / f"{name}.toml"
        text = scenario_toml(scenario_from_dict(data))
        if not path.is_file() or path.read_text() != text:
            path.write_text(text)
    groups: dict[tuple[str, int, str | None], tuple[list[str], list[int]]] = {}
    for name, _, optimizer, seed, factor in jobs:
        if optimizer != PIPELINE:
            label = optimizer if optimizer in RETIMINGS else None
            real = "default" if label else optimizer
            opts, seeds = groups.setdefault((name, factor, label), ([], []))
            opts.extend([real] if real not in opts else [])
            seeds.extend([seed] if seed not in seeds else [])
    specs, where = [], {}
    for (name, factor, label), (opts, seeds) in groups.items():
        retime = RETIMINGS.get(label or "", ("none", 0))
        spec = _sweep_spec(folder, name, opts, seeds, factor, retime)
        specs.append(spec)
        where.update({t.key: (name, factor, label) for t in spec.tasks})
    rows: dict[tuple[str, str, int, int], dict] = {}
    if specs:
        spec = combine(specs)
        with ResultsDB(db) as results:
            outcome = run_sweep(spec, results, workers=processes)
            if outcome.interrupted:
                raise KeyboardInterrupt
            for row in results.rows():
                if row["task"] in where:
                    name, factor, label = where[row["task"]]
                    run = _run_of(row, name, factor, label)
                    rows[(name, run["optimizer"], row["seed"], factor)] = run
    out = []
    for job in jobs:
        name, _, optimizer, seed, factor = job
        out.append(rows[(name, optimizer, seed, factor)] if optimizer != PIPELINE else None)
    for k, job in enumerate(jobs):
        if job[2] == PIPELINE:
            os.environ["PLANNER_NUM_THREADS"] = "1"
            out[k] = _run_pipeline(job)
    return out


# -- statistics ----------------------------------------------------------------------------


def quantile(values: Sequence[float], q: float) -> float:
    """Linear-interpolated quantile that keeps +inf (infeasible runs) in order
    (:func:`planner.output.sweep_report.quantile`)."""
    from planner.output.sweep_report import quantile as sweep_quantile

    return sweep_quantile(values, q)


def _optimizer_order(runs: list[dict]) -> list[str]:
    """The optimizers of ``runs``, in :data:`OPTIMIZERS` order (then any others)."""
    names = dict.fromkeys(r["optimizer"] for r in runs)
    rank = {o: i for i, o in enumerate(OPTIMIZERS)}
    return sorted(names, key=lambda o: rank.get(o, len(rank)))


def summarize(runs: list[dict], best: dict[str, float]) -> list[dict]:
    """Per scenario and optimizer: feasible share, median/IQR, ratio, time."""
    rows = []
    scenarios = list(dict.fromkeys(r["scenario"] for r in runs))
    for sc in scenarios:
        for opt in _optimizer_order(runs):
            rs = [r for r in runs if r["scenario"] == sc and r["optimizer"] == opt]
            if not rs:
                continue
            pen = [r["penalty"] for r in rs]
            ratio = [p / best[sc] for p in pen]
            ok = [r for r in rs if r["feasible"]]  # T and the torque rate of verified plans
            rows.append(
                {
                    "scenario": sc,
                    "optimizer": opt,
                    "runs": len(rs),
                    "feasible_share": sum(r["feasible"] for r in rs) / len(rs),
                    "median": quantile(pen, 0.5),
                    "q1": quantile(pen, 0.25),
                    "q3": quantile(pen, 0.75),
                    "median_ratio": quantile(ratio, 0.5),
                    "seconds": statistics.median(r["seconds"] for r in rs),
                    "t_total": _median_of(ok, "t_total"),
                    "max_torque_rate": _median_of(ok, "max_torque_rate"),
                    "best_known": best[sc],
                }
            )
    return rows


def _median_of(runs: list[dict], key: str) -> float:
    """The median of ``key`` over ``runs`` that have it (runs of older comparisons may not)."""
    values = [r[key] for r in runs if r.get(key) is not None and not math.isnan(r[key])]
    return statistics.median(values) if values else math.nan


def _fmt(x: float, digits: int = 3) -> str:
    if math.isnan(x):
        return "—"
    return "inf" if math.isinf(x) else f"{x:.{digits}f}"


def per_seed_gains(
    runs: list[dict], optimizer: str = RETIMED, base: str = "default"
) -> dict[str, dict[str, Any]]:
    """Per scenario, ``optimizer``'s plan of each seed against ``base``'s of the same seed.

    Both come from the same search (the default optimizer's, retimed or not).
    Returns, for every scenario with both: the seeds compared, whether
    ``optimizer``'s plan was never worse, and the median and least gain in
    F_penalty.
    """
    default = {(r["scenario"], r["seed"]): r for r in runs if r["optimizer"] == base}
    out: dict[str, dict[str, Any]] = {}
    for r in runs:
        d = default.get((r["scenario"], r["seed"]))
        if r["optimizer"] != optimizer or d is None:
            continue
        entry = out.setdefault(r["scenario"], {"gains": []})
        entry["gains"].append(d["penalty"] - r["penalty"])
    for entry in out.values():
        gains = [g for g in entry.pop("gains") if not math.isnan(g)]
        entry["seeds"] = len(gains)
        entry["never_worse"] = all(g >= 0 for g in gains)
        entry["gain_median"] = quantile(gains, 0.5) if gains else math.nan
        entry["gain_min"] = min(gains) if gains else math.nan
    return out


def markdown(rows: list[dict], meta: dict) -> str:
    """The comparison as a Markdown table, with the targets checked."""
    lines = []
    if meta.get("command"):
        lines += [f"Made by `{meta['command']}`.", ""]
    lines += [
        "| scenario | best known | optimizer | verified feasible | median F_penalty "
        "| IQR | median / best known | median T [s] | median max torque rate [N·m/s] "
        "| time per run [s] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['scenario']} | {_fmt(r['best_known'])} | {r['optimizer']} "
            f"| {100 * r['feasible_share']:.0f} % | {_fmt(r['median'])} "
            f"| {_fmt(r['q1'])} – {_fmt(r['q3'])} | {_fmt(r['median_ratio'])} "
            f"| {_fmt(r.get('t_total', math.nan))} "
            f"| {_fmt(r.get('max_torque_rate', math.nan), 0)} | {r['seconds']:.2f} |"
        )
    lines.append("")
    lines.append(
        f"{meta['seeds']} seeds per optimizer and scenario at {meta['budget']} chromosome "
        f"evaluations; best known from every run plus one run per optimizer at "
        f"{meta['best_factor']}x that budget (verified: dense torque check and certified "
        f"collision check). Runs without a verified plan count as +inf. "
        f"{meta['processes']} processes, PLANNER_NUM_THREADS=1, {meta['machine']}; "
        f"total {meta['total_seconds'] / 60:.1f} min."
    )
    if meta.get("kept"):
        lines.append("")
        lines.append(
            f"Rerun in this run: {', '.join(meta['rerun'])}. Kept from the earlier "
            f"{meta['merged_from']} (same settings; its times come from that run): "
            f"{', '.join(meta['kept'])}."
        )
    ratio = meta.get("time_ratio_planar5r_paper")
    if ratio is not None:
        lines.append("")
        lines.append(
            f"Search time of `default`, median per run in this run: planar5r "
            f"{meta['seconds_default']['planar5r']:.2f} s, paper "
            f"{meta['seconds_default']['paper']:.2f} s: ratio {ratio:.2f}."
        )
    lines += _per_seed_table(
        meta.get("retimed") or {},
        RETIMED,
        f'`{RETIMED}` is `default` with `trajectory.retime = "toppra"`: the same search '
        "and plan, its path then retimed time-optimally (docs/retiming.md). It is not "
        "in the paper's family, so it is left out of the best known, and its "
        "'median / best known' is against the family's best. Per seed, against "
        "`default`'s plan of the same seed:",
    )
    lines += _per_seed_table(
        meta.get("refined") or {},
        REFINED,
        f"`{REFINED}` is `{RETIMED}` with `trajectory.refine_paths = {REFINE_PATHS}`: "
        "the same search and plan, its path then moved where its retiming scores lower "
        "(CMA-ES over sine terms, estimated by the compiled TOPP-RA; docs/retiming.md), "
        "the moved path's retiming kept when it verifies and scores lower. Per seed, "
        f"against `{RETIMED}`'s plan of the same seed:",
    )
    lines.append("")
    lines.append("Targets for `default`:")
    for name, ok in meta["targets"].items():
        lines.append(f"- {name}: {'met' if ok else 'NOT met'}")
    return "\n".join(lines) + "\n"


def _per_seed_table(gains: dict[str, dict[str, Any]], name: str, intro: str) -> list[str]:
    """The Markdown lines of :func:`per_seed_gains`' table for ``name`` (none without gains)."""
    if not gains:
        return []
    lines = [
        "",
        intro,
        "",
        f"| scenario | seeds | {name} never worse | median gain in F_penalty | least gain |",
        "|---|---|---|---|---|",
    ]
    for scenario, e in gains.items():
        lines.append(
            f"| {scenario} | {e['seeds']} | {'yes' if e['never_worse'] else 'NO'} "
            f"| {_fmt(e['gain_median'])} | {_fmt(e['gain_min'])} |"
        )
    return lines


def targets(
    rows: list[dict],
    time_ratio: float | None = None,
    retimed: dict[str, dict[str, Any]] | None = None,
    refined: dict[str, dict[str, Any]] | None = None,
) -> dict[str, bool]:
    """The issues' targets for the default optimizer, and for it retimed and refined (issue 16).

    Issue 16's targets on the paper's scenario are checked for each of
    :data:`RETIMED` and :data:`REFINED` that ran (the issue's are those of the
    retiming plus refinement).
    """
    by = {(r["scenario"], r["optimizer"]): r for r in rows}
    scen = list(dict.fromkeys(r["scenario"] for r in rows))
    d = {s: by[(s, "default")] for s in scen if (s, "default") in by}
    out = {
        "100 % of runs verified feasible on every scenario": all(
            r["feasible_share"] == 1.0 for r in d.values()
        ),
        "median F_penalty <= 1.05 x best known on every scenario": all(
            r["median_ratio"] <= 1.05 for r in d.values()
        ),
        "median below the paper optimizer's on every scenario": all(
            r["median"] < by[(s, "paper")]["median"] for s, r in d.items() if (s, "paper") in by
        ),
    }
    if "paper" in d:
        out[f"median below the paper's own {PAPER_PENALTY} on the paper's scenario"] = (
            d["paper"]["median"] < PAPER_PENALTY
        )
        out[f"median <= {PAPER_MEDIAN_TARGET} on the paper's scenario"] = (
            d["paper"]["median"] <= PAPER_MEDIAN_TARGET
        )
    if "planar5r" in d:
        out["planar5r: 100 % of runs verified feasible"] = d["planar5r"]["feasible_share"] == 1
        out[f"planar5r: median F_penalty <= {PLANAR5R_RATIO_TARGET} x best known"] = (
            d["planar5r"]["median_ratio"] <= PLANAR5R_RATIO_TARGET
        )
    spatial = [s for s in d if (s, PIPELINE) in by]
    if spatial:
        out[f"spatial: median below the {PIPELINE} pipeline's on every spatial scenario"] = all(
            d[s]["median"] < by[(s, PIPELINE)]["median"] for s in spatial
        )
    if time_ratio is not None:
        out[f"planar5r's search time <= {TIME_RATIO_TARGET:g} x the paper scenario's"] = (
            time_ratio <= TIME_RATIO_TARGET
        )
    for name in (RETIMED, REFINED):
        if ("paper", name) in by and "paper" in d:
            r = by[("paper", name)]
            out[f"{name}: median <= {RETIMED_PAPER_TARGET} on the paper's scenario"] = (
                r["median"] <= RETIMED_PAPER_TARGET
            )
            out[f"{name}: every run verified on the paper's scenario"] = r["feasible_share"] == 1
            out[f"{name}: time per run <= 3 x default's on the paper's scenario"] = (
                r["seconds"] <= 3 * d["paper"]["seconds"]
            )
    if retimed:
        out[f"{RETIMED}: never worse than default's plan, per seed, on every scenario"] = all(
            e["never_worse"] for e in retimed.values()
        )
    if refined:
        out[f"{REFINED}: never worse than {RETIMED}'s plan, per seed, on every scenario"] = all(
            e["never_worse"] for e in refined.values()
        )
    return out


def box_plot(runs: list[dict], best: dict[str, float], path: Path) -> None:
    """Box plots of F_penalty / best known per scenario and optimizer (Agg)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    scenarios = list(dict.fromkeys(r["scenario"] for r in runs))
    fig = Figure(figsize=(2.6 * len(scenarios) + 1, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(scenarios), sharey=True, squeeze=False)[0]
    top = 2.0
    for ax, sc in zip(axes, scenarios, strict=True):
        data, labels, failed = [], [], []
        for opt in _optimizer_order(runs):
            rs = [r for r in runs if r["scenario"] == sc and r["optimizer"] == opt]
            if not rs:
                continue
            ratio = np.array([r["penalty"] / best[sc] for r in rs])
            data.append(np.minimum(ratio[np.isfinite(ratio)], top))
            labels.append(opt)
            failed.append(int((~np.isfinite(ratio)).sum()))
        ax.boxplot(data, tick_labels=labels, whis=(0, 100))
        for i, f in enumerate(failed):
            if f:
                ax.text(i + 1, top * 0.985, f"{f}\nfailed", ha="center", va="top", fontsize=6.5)
        ax.axhline(1.05, color="tab:red", lw=0.8, ls="--")
        if sc == "planar5r":
            ax.axhline(PLANAR5R_RATIO_TARGET, color="tab:orange", lw=0.8, ls=":")
        ax.set_title(f"{sc}\nbest known {best[sc]:.3f}", fontsize=9)
        ax.tick_params(axis="x", labelrotation=45, labelsize=8)
        ax.set_ylim(0.98, top)
    axes[0].set_ylabel("F_penalty / best known (clipped at 2)")
    fig.suptitle(
        "Verified plans per optimizer and scenario; runs without one counted above the boxes "
        "(dashed: 1.05 x best known; dotted: planar5r's 1.02)",
        fontsize=10,
    )
    fig.savefig(path, dpi=120)


# -- main ----------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("docs"), help="output folder")
    parser.add_argument("--seeds", type=int, default=20, help="seeds per optimizer (>= 1)")
    parser.add_argument("--layouts", type=int, default=5, help="random layouts (>= 0)")
    parser.add_argument("--layout-seed", type=int, default=2025)
    parser.add_argument("--best-factor", type=int, default=20, help="best known budget factor")
    parser.add_argument("--processes", type=int, default=2)
    parser.add_argument(
        "--optimizers", default=",".join(OPTIMIZERS), help="comma-separated subset to run"
    )
    parser.add_argument(
        "--scenarios",
        default=None,
        metavar="NAMES",
        help="comma-separated subset: paper, layouts (all random ones) or layout1, ..., "
        f"{', '.join(EXTRA_SCENARIOS)} (default: all; with --quick: paper,layouts)",
    )
    parser.add_argument(
        "--merge",
        type=Path,
        default=None,
        metavar="OLD.json",
        help="keep this earlier compare.json's runs of the (scenario, optimizer) pairs not rerun",
    )
    parser.add_argument(
        "--ablation",
        default=None,
        metavar="SCENARIOS",
        help="instead: run the default optimizer's ablations on these comma-separated "
        "scenarios (paper, layout1, ...), writing ablation.md and ablation.json",
    )
    parser.add_argument(
        "--db",
        type=Path,
        default=None,
        metavar="FILE",
        help="the sweep database of the GA runs (SQLite; a rerun resumes it; the scenario "
        "files go to FILE's folder, compare-scenarios/) (default: a temporary one)",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="tiny budgets (population 10, 6 generations, 2 seeds, 1 layout), for tests",
    )
    args = parser.parse_args(argv)
    command = " ".join(
        ["python scripts/compare_optimizers.py", *(sys.argv[1:] if argv is None else argv)]
    )
    if args.seeds < 1 or args.layouts < 0 or args.best_factor < 1 or args.processes < 1:
        parser.error("--seeds, --best-factor and --processes must be >= 1, --layouts >= 0")
    os.environ["PLANNER_NUM_THREADS"] = "1"
    import planner

    t_start = time.perf_counter()
    base = planner.load_scenario()
    if args.quick:
        ga = dataclasses.replace(base.ga, population=10, generations=6)
        tr = dataclasses.replace(base.trajectory, samples_per_segment=20)
        base = base.replace(ga=ga, trajectory=tr)
        args.seeds, args.layouts, args.best_factor = min(args.seeds, 2), min(args.layouts, 1), 2
    chosen = {o for o in args.optimizers.split(",") if o}
    optimizers = tuple(o for o in OPTIMIZERS if o in chosen)
    if not optimizers:
        parser.error(f"--optimizers: choose among {', '.join(OPTIMIZERS)}")
    # the paper's scenario with the obstacle layouts' easy version in --quick
    paper = base if not args.quick else base.replace(obstacles=base.obstacles[:1])
    if args.scenarios is None:
        wanted = ["paper", "layouts"] + ([] if args.quick else list(EXTRA_SCENARIOS))
    else:
        wanted = [n for n in args.scenarios.split(",") if n]
    known = {"paper", "layouts", *EXTRA_SCENARIOS}
    bad = [n for n in wanted if n not in known and not n.startswith("layout")]
    if bad:
        parser.error(f"--scenarios: unknown {', '.join(bad)}")
    layouts = []
    if args.ablation or any(n.startswith("layout") for n in wanted):
        layouts = make_layouts(args.layouts, args.layout_seed, paper, args.quick)
    scenarios = [("paper", paper), *layouts]
    if not args.ablation:
        scenarios = [
            (n, sc) for n, sc in scenarios if n in wanted or (n != "paper" and "layouts" in wanted)
        ]
        scenarios += [
            (n, extra_scenario(n, paper, args.quick)) for n in wanted if n in EXTRA_SCENARIOS
        ]
    if args.ablation:
        wanted = args.ablation.split(",")
        chosen_sc = [(n, sc) for n, sc in scenarios if n in wanted]
        ablation(chosen_sc, args.seeds, args.processes, args.out)
        return 0
    data = {name: sc.to_dict() for name, sc in scenarios}
    scenario_of = dict(scenarios)

    jobs = [
        (n, data[n], o, s, 1)
        for n, _ in scenarios
        for o in optimizers
        if _applies(n, o)
        for s in range(args.seeds)
    ]
    jobs += [
        (n, data[n], o, 1000, args.best_factor)
        for n, _ in scenarios
        for o in optimizers
        if _applies(n, o) and o != PIPELINE and o not in RETIMINGS
    ]
    with tempfile.TemporaryDirectory(prefix="compare-") as tmp:
        db = args.db if args.db is not None else Path(tmp) / "compare.db"
        results = run_all(jobs, args.processes, db.parent / "compare-scenarios", db)
    rerun = [f"{n}/{o}" for n, _ in scenarios for o in optimizers if _applies(n, o)]
    kept: list[str] = []
    if args.merge is not None:
        old = json.loads(args.merge.read_text())
        new_pairs = {(n, o) for n, _ in scenarios for o in optimizers}

        def restore(r: dict) -> dict:
            return {k: (math.inf if v == "inf" else v) for k, v in r.items()}

        old_runs = [restore(r) for r in old["runs"] + old["best_known_runs"]]
        old_runs = [r for r in old_runs if (r["scenario"], r["optimizer"]) not in new_pairs]
        kept = list(dict.fromkeys(f"{r['scenario']}/{r['optimizer']}" for r in old_runs))
        # old scenarios first, in their order, then the new ones
        names = list(old["scenarios"]) + [n for n, _ in scenarios if n not in old["scenarios"]]
        for n, sc in scenarios:
            old["scenarios"][n] = sc.to_dict()
        data = {n: old["scenarios"][n] for n in names}
        scenarios = [(n, scenario_of.get(n)) for n in names]
        rank = {n: i for i, n in enumerate(names)}
        results = sorted(old_runs + results, key=lambda r: rank[r["scenario"]])
    runs = [r for r in results if r["budget_factor"] == 1]
    long_runs = [r for r in results if r["budget_factor"] > 1]
    best: dict[str, float] = {}
    best_run: dict[str, dict] = {}
    for r in results:  # the paper's family: retimed plans are not in it
        if r["optimizer"] in RETIMINGS:
            continue
        if r["feasible"] and r["penalty"] < best.get(r["scenario"], math.inf):
            best[r["scenario"]], best_run[r["scenario"]] = r["penalty"], r
    for name, _ in scenarios:
        if name not in best:  # pragma: no cover - every layout admits a verified plan
            best[name] = math.nan
    rows = summarize(runs, best)
    # the time per run of the default optimizer, from this run only (not merged)
    seconds_default = {
        n: statistics.median(
            r["seconds"]
            for r in results
            if r["scenario"] == n and r["optimizer"] == "default" and r["budget_factor"] == 1
        )
        for n in ("paper", "planar5r")
        if f"{n}/default" in rerun
    }
    time_ratio = (
        seconds_default["planar5r"] / seconds_default["paper"]
        if len(seconds_default) == 2
        else None
    )
    total = time.perf_counter() - t_start
    budget = base.ga.population * base.ga.generations
    meta = {
        "seeds": args.seeds,
        "budget": budget,
        "best_factor": args.best_factor,
        "processes": args.processes,
        "layout_seed": args.layout_seed,
        "machine": f"{os.cpu_count()} CPUs, {platform.platform()}",
        "total_seconds": total,
        "quick": args.quick,
        "command": command,
        "rerun": rerun,
        "kept": kept,
        "merged_from": str(args.merge) if args.merge is not None else None,
        "seconds_default": seconds_default,
        "time_ratio_planar5r_paper": time_ratio,
    }
    meta["retimed"] = per_seed_gains(runs)
    meta["refined"] = per_seed_gains(runs, REFINED, RETIMED)
    meta["targets"] = targets(rows, time_ratio, meta["retimed"] or None, meta["refined"] or None)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "compare.md").write_text(markdown(rows, meta))
    box_plot(runs, best, args.out / "compare.png")

    def clean(x: Any) -> Any:
        if isinstance(x, float) and not math.isfinite(x):
            return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, list):
            return [clean(v) for v in x]
        return x

    report = {
        "meta": meta,
        "scenarios": data,
        "best_known": {
            n: {
                "penalty": best[n],
                "optimizer": best_run[n]["optimizer"] if n in best_run else None,
                "budget_factor": best_run[n]["budget_factor"] if n in best_run else None,
                "seed": best_run[n]["seed"] if n in best_run else None,
                "genes": best_run[n]["genes"] if n in best_run else None,
            }
            for n, _ in scenarios
        },
        "summary": rows,
        "runs": runs,
        "best_known_runs": long_runs,
    }
    (args.out / "compare.json").write_text(json.dumps(clean(report), indent=1) + "\n")
    print(markdown(rows, meta))
    print(
        f"wrote {args.out / 'compare.md'}, {args.out / 'compare.png'}, {args.out / 'compare.json'}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
