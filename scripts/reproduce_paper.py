#!/usr/bin/env python
"""Rebuild the seed paper's reported plan from its Tables 1 and 2 and evaluate it.

The paper prints the via angles, the via time t1, the total time, the final
angles and the torques at t = 0, at the via time and at the final time, but not
the via velocities.  They are recovered here: the torques at the via time are
RNEA(q_via, qd_via, qdd_via), where qdd_via is the acceleration at the end of
the first quartic (eq. 22), itself linear in qd_via, so three equations fix the
three unknown velocities.  They are solved by ``scipy.optimize.least_squares``
from many seeded starting points; every distinct root is listed and the one
that best reproduces the paper's other printed numbers (peak torques, peak
angles, joint distance, path length) is chosen.

The same is done with the paper's printed (wrong) coefficient formulas, eqs
20-21 and 33-35, implemented locally, to see which version the paper's numbers
come from.  The chosen genes are then evaluated with :func:`planner.evaluate`
and :func:`planner.verify` on the packaged paper scenario, with the default
link capsule radius and with radius 0 (links as line segments).

Usage::

    python scripts/reproduce_paper.py [--out DIR] [--quiet]

Writes ``DIR/reproduction.json`` (everything below, machine-readable) and
``DIR/paper_result.json`` (a result.json-compatible file of the reconstructed
plan, for the viewer), and prints a side-by-side table unless ``--quiet``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from scipy.optimize import least_squares, minimize_scalar

import planner
from planner.model.kinematics import end_effector_xy, inverse_kinematics, point_positions_xy
from planner.output.report import key_states, result_dict, write_json
from planner.planning import Plan
from planner.task.problem import Problem
from planner.task.scenario import Scenario
from planner.task.trajectory import Trajectory

# ---------------------------------------------------------------------------
# The paper's printed numbers (section 5, Tables 1 and 2).
# ---------------------------------------------------------------------------

#: Table 1: joint angles [rad] at t = 0, the via time and the final time.
PAPER_Q_START = (1.047, 1.047, -1.396)
PAPER_Q_VIA = (-0.336, 1.714, 1.048)
PAPER_Q_FINAL = (-3.125, 1.306, 4.364)
#: Table 1: maximum absolute angle [rad].
PAPER_MAX_ABS_Q = (3.125, 1.754, 4.364)
#: Table 1: joint torques [N·m] at t = 0, the via time and the final time.
PAPER_TAU_START = (11.691, -3.024, 3.156)
PAPER_TAU_VIA = (47.143, -3.121, -7.196)
PAPER_TAU_FINAL = (-35.868, -6.442, -3.411)
#: Table 1: "maximum absolute torque" (the paper prints -9.998 for joint 3).
PAPER_MAX_ABS_TAU = (47.143, 27.262, 9.998)
#: Table 2.
PAPER_T_TOTAL = 3.125
PAPER_F_THETA = 11.177
PAPER_F_TRAJ = 6.180
PAPER_T1 = 1.537
#: Section 5: the weights of eq. 37.
PAPER_WEIGHTS = (2.0, 1.0, 3.0, 4.0)
#: Half a unit of the last printed digit: the rounding of every printed number.
ROUNDING = 5e-4
#: The start configuration that Table 1 prints: (60°, 60°, -80°).  Its end effector is at
#: (0.68623, 2.26860) m, which section 5 prints truncated as (0.686, 2.268).
EXACT_START_DEG = (60.0, 60.0, -80.0)


def paper_penalty(f_torque: float = 0.0) -> float:
    """F_penalty (eq. 37) from the paper's own Table 2, with f_torque assumed 0."""
    w1, w2, w3, w4 = PAPER_WEIGHTS
    return w1 * f_torque + w2 * PAPER_F_THETA + w3 * PAPER_F_TRAJ + w4 * PAPER_T_TOTAL


# ---------------------------------------------------------------------------
# Trajectories: the package's derived coefficients and the paper's printed ones.
# ---------------------------------------------------------------------------


def printed_quartic(
    q0: np.ndarray, v0: np.ndarray, a0: np.ndarray, q1: np.ndarray, v1: np.ndarray, dt: float
) -> np.ndarray:
    """Quartic coefficients ``(n, 6)`` exactly as printed in eqs 17-21 (a5 = 0).

    Eq. 20 has ``-3 A0 T^2`` and no V0 term, eq. 21 has ``2 A0 T`` where
    ``2 V0 T`` belongs; with V0 = A0 = 0 (the paper's single quartic, which
    starts at rest) they agree with the derived formulas.

    Args:
        q0: Initial angles E_i [rad].
        v0: Initial velocities [rad/s].
        a0: Initial accelerations [rad/s^2].
        q1: Final angles E_{i+1} [rad].
        v1: Final velocities [rad/s].
        dt: Duration T_i [s].
    """
    a3 = (4 * q1 - v1 * dt - 4 * q0 - 3 * a0 * dt**2) / dt**3
    a4 = (v1 * dt - 3 * q1 + 3 * q0 + 2 * a0 * dt + a0 * dt**2 / 2) / dt**4
    return np.stack([q0, v0, a0 / 2, a3, a4, np.zeros_like(q0)], axis=-1)


def printed_quintic(
    q0: np.ndarray,
    v0: np.ndarray,
    a0: np.ndarray,
    q1: np.ndarray,
    v1: np.ndarray,
    a1: np.ndarray,
    dt: float,
) -> np.ndarray:
    """Quintic coefficients ``(n, 6)`` exactly as printed in eqs 30-35.

    Eqs 33-35 have the initial acceleration A0 where the initial velocity V0
    belongs (``12 A0 T``, ``16 A0 T``, ``6 A0 T``).

    Args:
        q0: Initial angles [rad].
        v0: Initial velocities [rad/s].
        a0: Initial accelerations [rad/s^2].
        q1: Final angles [rad].
        v1: Final velocities [rad/s].
        a1: Final accelerations [rad/s^2].
        dt: Duration [s].
    """
    b3 = (20 * q1 - 20 * q0 - (8 * v1 + 12 * a0) * dt - (3 * a0 - a1) * dt**2) / (2 * dt**3)
    b4 = (30 * q0 - 30 * q1 + (14 * v1 + 16 * a0) * dt + (3 * a0 - 2 * a1) * dt**2) / (2 * dt**4)
    b5 = (12 * q1 - 12 * q0 - (6 * v1 + 6 * a0) * dt - (a0 - a1) * dt**2) / (2 * dt**5)
    return np.stack([q0, v0, a0 / 2, b3, b4, b5], axis=-1)


def end_acceleration(coefficients: np.ndarray, dt: float) -> np.ndarray:
    """Acceleration at the end of a quartic segment (eq. 22), ``(n,)``."""
    c = coefficients
    return 2 * c[:, 2] + 6 * c[:, 3] * dt + 12 * c[:, 4] * dt**2


def build_trajectory(
    formulas: str,
    q_start: np.ndarray,
    q_via: np.ndarray,
    v_via: np.ndarray,
    q_goal: np.ndarray,
    t1: float,
    t2: float,
) -> Trajectory:
    """The one-via trajectory, a batch of one.

    Args:
        formulas: ``"derived"`` (the package's :meth:`Trajectory.through_vias`)
            or ``"printed"`` (the paper's eqs 20-21 and 33-35 as printed).
        q_start: Start angles [rad].
        q_via: Via angles [rad].
        v_via: Via velocities [rad/s].
        q_goal: Goal angles [rad].
        t1: Duration of the quartic [s].
        t2: Duration of the quintic [s].
    """
    if formulas == "derived":
        return Trajectory.through_vias(
            q_start, q_via[None, None], v_via[None, None], q_goal[None], np.array([[t1, t2]])
        )
    if formulas != "printed":
        raise ValueError(f"unknown formulas {formulas!r}")
    z = np.zeros_like(q_start)
    c1 = printed_quartic(q_start, z, z, q_via, v_via, t1)
    a_via = end_acceleration(c1, t1)
    c2 = printed_quintic(q_via, v_via, a_via, q_goal, z, z, t2)
    return Trajectory(coefficients=np.stack([c1, c2])[None], durations=np.array([[t1, t2]]))


# ---------------------------------------------------------------------------
# Recovering the via velocities.
# ---------------------------------------------------------------------------


class Root(NamedTuple):
    """One solution of the via-torque equations.

    Attributes:
        v_via: Via velocities [rad/s].
        residual: Largest |torque residual| at the via time [N·m].
        starts: Number of multistart runs that converged to it.
    """

    v_via: tuple[float, ...]
    residual: float
    starts: int


def via_torque_residual(
    problem: Problem,
    formulas: str,
    q_start: np.ndarray,
    q_via: np.ndarray,
    q_goal: np.ndarray,
    t1: float,
    t2: float,
    tau_via: np.ndarray,
) -> Callable[[np.ndarray], np.ndarray]:
    """``v -> RNEA(q_via, v, qdd_via(v)) - tau_via`` with qdd_via from eq. 22."""

    def residual(v: np.ndarray) -> np.ndarray:
        traj = build_trajectory(formulas, q_start, q_via, v, q_goal, t1, t2)
        a_via = end_acceleration(traj.coefficients[0, 0], t1)
        return problem.dynamics.torque(q_via, v, a_via) - tau_via

    return residual


def solve_roots(
    residual: Callable[[np.ndarray], np.ndarray],
    rng: np.random.Generator,
    starts: int,
    n: int,
    tol: float = 1e-8,
) -> list[Root]:
    """All distinct roots found by least squares from ``starts`` random points.

    Starting points are drawn in three boxes: a third within the GA's gene
    bounds (|v| <= 3 rad/s), a third within 10 rad/s and a third within 50.
    """
    scales = np.repeat([3.0, 10.0, 50.0], -(-starts // 3))[:starts]
    x0s = rng.uniform(-1.0, 1.0, size=(starts, n)) * scales[:, None]
    found: list[list[Any]] = []  # [v, residual, count]
    for x0 in x0s:
        r = least_squares(residual, x0, xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=200)
        res = float(np.max(np.abs(r.fun)))
        if res > tol:
            continue
        for f in found:
            if np.max(np.abs(f[0] - r.x)) < 1e-6 * (1.0 + np.max(np.abs(r.x))):
                f[2] += 1
                break
        else:
            found.append([r.x, res, 1])
    found.sort(key=lambda f: float(np.linalg.norm(f[0])))
    return [Root(tuple(float(x) for x in f[0]), f[1], f[2]) for f in found]


# ---------------------------------------------------------------------------
# Metrics of a trajectory, as the paper prints them.
# ---------------------------------------------------------------------------


def trajectory_metrics(problem: Problem, traj: Trajectory, per_segment: int) -> dict[str, Any]:
    """Table 1 and Table 2 quantities of one trajectory.

    Args:
        problem: The built problem (robot, dynamics).
        traj: A batch-of-one trajectory.
        per_segment: Samples per segment for the maxima and the sums.
    """
    robot = problem.robot
    ends = np.concatenate([[0.0], np.cumsum(traj.durations[0])])
    key = traj.at(ends)
    tau_key = problem.dynamics.torques(key.q[0], key.qd[0], key.qdd[0])
    s = traj.sample(per_segment)
    q = s.q[0]
    tau = problem.dynamics.torques(q, s.qd[0], s.qdd[0])
    ee = end_effector_xy(robot, q)
    excess = np.maximum(np.abs(tau) - robot.torque_limits, 0.0)
    return {
        "q_key": key.q[0],
        "qd_final": key.qd[0, -1],
        "qdd_final": key.qdd[0, -1],
        "tau_key": tau_key,
        "max_abs_q": np.abs(q).max(axis=0),
        "max_abs_tau": np.abs(tau).max(axis=0),
        "time_of_max_abs_tau": s.t[0][np.abs(tau).argmax(axis=0)],
        "f_theta": float(np.abs(np.diff(q, axis=0)).sum()),
        "f_traj": float(np.linalg.norm(np.diff(ee, axis=0), axis=1).sum()),
        "f_torque": float(excess.sum()),
        "final_ee": ee[-1],
        "goal_miss": float(np.linalg.norm(ee[-1] - problem.goal)),
    }


#: The printed numbers a candidate is scored against (name, paper value, metric getter).
_SCORED: tuple[tuple[str, float, Callable[[dict[str, Any]], float]], ...] = (
    *(
        (f"max|tau{i + 1}|", PAPER_MAX_ABS_TAU[i], lambda m, i=i: m["max_abs_tau"][i])
        for i in range(3)
    ),
    *(
        (f"max|theta{i + 1}|", PAPER_MAX_ABS_Q[i], lambda m, i=i: m["max_abs_q"][i])
        for i in range(3)
    ),
    *(
        (f"theta{i + 1}(final)", PAPER_Q_FINAL[i], lambda m, i=i: m["q_key"][-1][i])
        for i in range(3)
    ),
    *(
        (f"tau{i + 1}(final)", PAPER_TAU_FINAL[i], lambda m, i=i: m["tau_key"][-1][i])
        for i in range(3)
    ),
    ("f_theta", PAPER_F_THETA, lambda m: m["f_theta"]),
    ("f_traj", PAPER_F_TRAJ, lambda m: m["f_traj"]),
)


def score(metrics: dict[str, Any]) -> tuple[float, dict[str, float]]:
    """RMS relative error against the paper's printed numbers, and each error."""
    errors = {}
    for name, paper, get in _SCORED:
        errors[name] = (float(get(metrics)) - paper) / max(abs(paper), 1.0)
    return float(np.sqrt(np.mean(np.square(list(errors.values()))))), errors


# ---------------------------------------------------------------------------
# Collisions and the package's own evaluation.
# ---------------------------------------------------------------------------


def segment_circle_clearance(
    points: np.ndarray, centers: np.ndarray, radii: np.ndarray
) -> np.ndarray:
    """Analytic distance of each link segment to each circle, minus its radius.

    Args:
        points: ``(N, n + 1, 2)`` joint origins and end effector [m].
        centers: ``(K, 2)`` circle centres [m].
        radii: ``(K,)`` circle radii [m].

    Returns:
        ``(N, n, K)`` clearances [m] (negative inside).
    """
    a = points[:, :-1, None, :]
    b = points[:, 1:, None, :]
    c = centers[None, None]
    ab = b - a
    u = np.clip(np.sum((c - a) * ab, -1) / np.sum(ab * ab, -1), 0.0, 1.0)
    closest = a + u[..., None] * ab
    return np.linalg.norm(c - closest, axis=-1) - radii


def collision_report(scenario: Scenario, genes: np.ndarray) -> dict[str, Any]:
    """:func:`planner.evaluate` and :func:`planner.verify` of the genes on a scenario."""
    problem = planner.build_problem(scenario)
    ev = planner.evaluate(problem, genes)
    ver = planner.verify(problem, genes)
    k = ver.samples_per_segment
    s = problem.trajectory(genes).sample(k)
    dist = problem.collision.distances(s.q[0])  # (N, links, obstacles)
    t = s.t[0]
    contacts = []
    for o in range(dist.shape[2]):
        for link in range(dist.shape[1]):
            inside = dist[:, link, o] < 0
            if inside.any():
                j = int(np.argmin(dist[:, link, o]))
                contacts.append(
                    {
                        "obstacle": o + 1,
                        "link": link + 1,
                        "t_from": float(t[inside].min()),
                        "t_to": float(t[inside].max()),
                        "deepest": float(dist[j, link, o]),
                        "t_deepest": float(t[j]),
                    }
                )
    pts = point_positions_xy(problem.robot, s.q[0])
    centers = np.array([o.center for o in scenario.obstacles], dtype=float)
    radii = np.array([o.radius for o in scenario.obstacles], dtype=float)
    analytic = segment_circle_clearance(pts, centers, radii) - scenario.robot.link_radius
    point_names = ("elbow", "wrist", "end_effector")
    points_clearance = {
        name: (np.linalg.norm(pts[:, i + 1, None, :] - centers[None], axis=-1) - radii).min(0)
        for i, name in enumerate(point_names)
    }
    return {
        "link_radius": scenario.robot.link_radius,
        "evaluate": ev,
        "verify": ver,
        "verify_passed": ver.passed,
        "contacts": contacts,
        "min_clearance_analytic": analytic.min(axis=(0, 1)),
        "min_clearance_per_link": dist.min(axis=0),
        "point_clearance": points_clearance,
    }


# ---------------------------------------------------------------------------
# Sensitivity to the rounding of the printed inputs, and to the sampling.
# ---------------------------------------------------------------------------


def rounding_sensitivity(
    problem: Problem,
    problem0: Problem,
    v0: np.ndarray,
    rng: np.random.Generator,
    samples: int,
    per_segment: int,
    coarse: int,
) -> dict[str, Any]:
    """Ranges of the reconstruction's numbers when every printed input moves by ±rounding.

    Via angles, t1, the total time, the final angles (hence theta_g) and the
    via torques are each drawn uniformly within ±5e-4 of their printed value;
    the via velocities are solved again from ``v0``.

    Args:
        problem: The paper scenario, built (default link radius).
        problem0: The same with link radius 0 (for the clearances).
        v0: The chosen via velocities (starting point).
        rng: Generator.
        samples: Number of draws.
        per_segment: Samples per segment (dense).
        coarse: A coarser sampling (the paper's, as estimated) for the sums and maxima.
    """
    rows = []
    qv0, qf0 = np.array(PAPER_Q_VIA), np.array(PAPER_Q_FINAL)

    def d(k: int) -> np.ndarray:
        return rng.uniform(-ROUNDING, ROUNDING, k)

    for _ in range(samples):
        qv = qv0 + d(3)
        t1 = PAPER_T1 + d(1)[0]
        t2 = PAPER_T_TOTAL + d(1)[0] - t1
        theta_g = float(np.sum(qf0 + d(3)))
        tau_via = np.array(PAPER_TAU_VIA) + d(3)
        q_goal = problem.goal_configurations(np.array([theta_g]))[0][0]
        res = via_torque_residual(problem, "derived", problem.q_start, qv, q_goal, t1, t2, tau_via)
        r = least_squares(res, v0, xtol=1e-14, ftol=1e-14, gtol=1e-14)
        traj = build_trajectory("derived", problem.q_start, qv, r.x, q_goal, t1, t2)
        m = trajectory_metrics(problem, traj, per_segment)
        s = traj.sample(per_segment)
        clear0 = problem0.collision.distances(s.q[0]).min(axis=(0, 1))
        mc = trajectory_metrics(problem, traj, coarse)
        rows.append(
            np.concatenate(
                [
                    r.x,
                    m["max_abs_tau"],
                    m["max_abs_q"],
                    [m["f_theta"], m["f_traj"]],
                    mc["max_abs_tau"],
                    [mc["f_theta"], mc["f_traj"]],
                    clear0,
                ]
            )
        )
    a = np.array(rows)
    names = [
        "theta_dot1",
        "theta_dot2",
        "theta_dot3",
        "max|tau1|",
        "max|tau2|",
        "max|tau3|",
        "max|theta1|",
        "max|theta2|",
        "max|theta3|",
        "f_theta",
        "f_traj",
        *(f"max|tau{j + 1}| @{coarse}" for j in range(3)),
        f"f_theta @{coarse}",
        f"f_traj @{coarse}",
        *(f"clearance_r0_obstacle{k + 1}" for k in range(a.shape[1] - 16)),
    ]
    return {
        "samples": samples,
        "per_segment": per_segment,
        "coarse": coarse,
        "ranges": {n: (float(a[:, i].min()), float(a[:, i].max())) for i, n in enumerate(names)},
    }


def sampling_scan(problem: Problem, traj: Trajectory, counts: Sequence[int]) -> dict[str, Any]:
    """Which uniform per-segment sampling reproduces the paper's sampled numbers best.

    The paper's f_theta, f_traj and peak torques are sums and maxima over its
    (unstated) samples; a coarse sampling lowers all of them.
    """
    keys = ("f_theta", "f_traj", "max|tau2|", "max|tau3|", "max|theta2|")
    paper = np.array(
        [
            PAPER_F_THETA,
            PAPER_F_TRAJ,
            PAPER_MAX_ABS_TAU[1],
            PAPER_MAX_ABS_TAU[2],
            PAPER_MAX_ABS_Q[1],
        ]
    )
    rows = {}
    for k in counts:
        m = trajectory_metrics(problem, traj, k)
        vals = np.array(
            [
                m["f_theta"],
                m["f_traj"],
                m["max_abs_tau"][1],
                m["max_abs_tau"][2],
                m["max_abs_q"][1],
            ]
        )
        err = float(np.sqrt(np.mean(((vals - paper) / paper) ** 2)))
        rows[int(k)] = {"values": dict(zip(keys, vals.tolist(), strict=True)), "rms_rel": err}
    best = min(rows, key=lambda k: rows[k]["rms_rel"])
    return {"keys": keys, "paper": paper, "rows": rows, "best": best}


# ---------------------------------------------------------------------------
# The whole reproduction.
# ---------------------------------------------------------------------------


def reproduce(starts: int = 240, rounding_samples: int = 60) -> dict[str, Any]:
    """Run every step; returns plain data (numpy arrays inside).

    Args:
        starts: Multistart runs per coefficient version.
        rounding_samples: Draws of the rounding-sensitivity study.
    """
    rng = np.random.default_rng(0)
    scenario = planner.load_scenario()
    problem = planner.build_problem(scenario)
    scenario0 = scenario.replace(robot=dataclasses.replace(scenario.robot, link_radius=0.0))
    problem0 = planner.build_problem(scenario0)
    robot = problem.robot
    n = robot.nq
    dense = scenario.trajectory.samples_per_segment * scenario.trajectory.verify_factor

    # Start configuration.
    q_exact = np.radians(EXACT_START_DEG)
    start = {
        "package_q": problem.q_start,
        "package_tau": problem.dynamics.gravity(problem.q_start),
        "exact_q": q_exact,
        "exact_tau": problem.dynamics.gravity(q_exact),
        "exact_fk": end_effector_xy(robot, q_exact),
        "paper_q": PAPER_Q_START,
        "paper_tau": PAPER_TAU_START,
    }

    # Final configuration: theta_g = sum of the final angles, IK elbow "up".
    theta_g = float(np.sum(PAPER_Q_FINAL))
    q_goal = inverse_kinematics(robot, problem.goal, theta_g, scenario.robot.elbow)
    fit = minimize_scalar(
        lambda g: float(
            np.sum(
                (inverse_kinematics(robot, problem.goal, g, "up") - np.array(PAPER_Q_FINAL)) ** 2
            )
        ),
        bounds=(theta_g - 0.01, theta_g + 0.01),
        method="bounded",
        options={"xatol": 1e-10},
    )
    q_goal_fit = inverse_kinematics(robot, problem.goal, float(fit.x), "up")
    final = {
        "theta_g": theta_g,
        "ik_q": q_goal,
        "ik_residual": q_goal - np.array(PAPER_Q_FINAL),
        "ik_other_branch": inverse_kinematics(robot, problem.goal, theta_g, "down"),
        "best_fit_theta_g": float(fit.x),
        "best_fit_q": q_goal_fit,
        "best_fit_residual": q_goal_fit - np.array(PAPER_Q_FINAL),
        "paper_q_fk": end_effector_xy(robot, np.array(PAPER_Q_FINAL)),
        "gravity_at_paper_q": problem.dynamics.gravity(np.array(PAPER_Q_FINAL)),
        "gravity_at_ik_q": problem.dynamics.gravity(q_goal),
        "eq8_arccos_theta1": _eq8_theta1(robot.link_lengths, problem.goal, theta_g),
    }

    # Via velocities, with each coefficient version.
    q_via = np.array(PAPER_Q_VIA)
    t1, t2 = PAPER_T1, PAPER_T_TOTAL - PAPER_T1
    tau_via = np.array(PAPER_TAU_VIA)
    versions: dict[str, Any] = {}
    for formulas in ("derived", "printed"):
        res = via_torque_residual(
            problem, formulas, problem.q_start, q_via, q_goal, t1, t2, tau_via
        )
        roots = solve_roots(res, rng, starts, n)
        cands = []
        for root in roots:
            traj = build_trajectory(
                formulas, problem.q_start, q_via, np.array(root.v_via), q_goal, t1, t2
            )
            m = trajectory_metrics(problem, traj, dense)
            rms, errors = score(m)
            cands.append({"root": root, "metrics": m, "rms_rel_error": rms, "errors": errors})
        best = int(np.argmin([c["rms_rel_error"] for c in cands])) if cands else None
        versions[formulas] = {"starts": starts, "candidates": cands, "chosen": best}
    chosen = versions["derived"]["candidates"][versions["derived"]["chosen"]]
    v_via = np.array(chosen["root"].v_via)
    genes = np.concatenate([q_via, v_via, [t1, t2, theta_g]])

    # The package's evaluation of the reconstructed genes, and of a variant
    # with the exact start (60, 60, -80) deg and the best-fit theta_g.
    traj = build_trajectory("derived", problem.q_start, q_via, v_via, q_goal, t1, t2)
    scan = sampling_scan(problem, traj, range(2, 61))
    densities = {
        "dense": dense,
        "search": scenario.trajectory.samples_per_segment,
        "paper": scan["best"],
    }
    reconstruction = assess(scenario, genes, densities)

    sc_exact = scenario.replace(
        start=dataclasses.replace(
            scenario.start, position=tuple(float(x) for x in start["exact_fk"])
        )
    )
    p_exact = planner.build_problem(sc_exact)
    res = via_torque_residual(
        p_exact, "derived", p_exact.q_start, q_via, q_goal_fit, t1, t2, tau_via
    )
    r = least_squares(res, v_via, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    genes_exact = np.concatenate([q_via, r.x, [t1, t2, float(fit.x)]])
    variant = assess(sc_exact, genes_exact, densities)
    variant["q_start"] = p_exact.q_start

    sens = rounding_sensitivity(
        problem, problem0, v_via, rng, rounding_samples, dense, densities["paper"]
    )
    plan = Plan(
        scenario=scenario,
        seed=0,
        genes=genes,
        evaluation=reconstruction["sampled"]["search"],
        verification=reconstruction["collisions"]["r_default"]["verify"],
        history=(),
        evaluations=0,
        candidate_rank=0,
        search_seconds=0.0,
    )
    return {
        "paper": {
            "q_start": PAPER_Q_START,
            "q_via": PAPER_Q_VIA,
            "q_final": PAPER_Q_FINAL,
            "max_abs_q": PAPER_MAX_ABS_Q,
            "tau_start": PAPER_TAU_START,
            "tau_via": PAPER_TAU_VIA,
            "tau_final": PAPER_TAU_FINAL,
            "max_abs_tau": PAPER_MAX_ABS_TAU,
            "t_total": PAPER_T_TOTAL,
            "t1": PAPER_T1,
            "f_theta": PAPER_F_THETA,
            "f_traj": PAPER_F_TRAJ,
            "weights": PAPER_WEIGHTS,
            "f_torque_assumed": 0.0,
            "penalty": paper_penalty(),
        },
        "start": start,
        "final": final,
        "versions": versions,
        "genes": dict(zip(problem.chromosome.names, genes.tolist(), strict=True)),
        "v_via": v_via,
        "densities": densities,
        "reconstruction": reconstruction,
        "variant_exact_start": variant,
        "sampling_scan": scan,
        "rounding_sensitivity": sens,
        "plan": plan,
    }


def assess(scenario: Scenario, genes: np.ndarray, densities: dict[str, int]) -> dict[str, Any]:
    """The package's view of one plan: key states, indices at each density, collisions.

    Args:
        scenario: The scenario (its link radius is the default one).
        genes: The genes.
        densities: Label -> samples per segment for :func:`planner.evaluate`.
    """
    problem = planner.build_problem(scenario)
    traj = problem.trajectory(genes)
    sampled: dict[str, Any] = {}
    max_abs_q = {}
    for label, k in densities.items():
        sampled[label] = planner.evaluate(problem, genes, k)
        max_abs_q[label] = np.abs(traj.sample(k).q[0]).max(axis=0)
    scenario0 = scenario.replace(robot=dataclasses.replace(scenario.robot, link_radius=0.0))
    w = scenario.weights
    ev = sampled["search"]
    return {
        "genes": dict(zip(problem.chromosome.names, np.asarray(genes).tolist(), strict=True)),
        "key_states": key_states(problem, genes)._asdict(),
        "sampled": sampled,
        "max_abs_q": max_abs_q,
        "penalty_without_torque_term": w.joint_distance * ev.f_theta
        + w.path_length * ev.f_traj
        + w.time * ev.t_total,
        "collisions": {
            "r_default": collision_report(scenario, genes),
            "r0": collision_report(scenario0, genes),
        },
    }


def _eq8_theta1(lengths: np.ndarray, goal: np.ndarray, theta_g: float) -> float:
    """theta1 from the paper's eq. 8 as printed (arccos, range [0, pi])."""
    l1, l2, l3 = (float(x) for x in lengths)
    px = goal[0] - l3 * math.cos(theta_g)
    py = goal[1] - l3 * math.sin(theta_g)
    t2 = math.acos((px**2 + py**2 - l1**2 - l2**2) / (2 * l1 * l2))
    c1 = (px * (l1 + l2 * math.cos(t2)) + py * l2 * math.sin(t2)) / (px**2 + py**2)
    return math.acos(max(-1.0, min(1.0, c1)))


# ---------------------------------------------------------------------------
# Output.
# ---------------------------------------------------------------------------


def _fmt(v: Any) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, str):
        return v
    if v is None or not math.isfinite(float(v)):
        return "-"
    return f"{float(v):.3f}"


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]], first: int = 26) -> list[str]:
    out = ["  " + f"{header[0]:<{first}}" + "".join(f"{h:>12}" for h in header[1:])]
    for r in rows:
        out.append("  " + f"{r[0]:<{first}}" + "".join(f"{_fmt(x):>12}" for x in r[1:]))
    return out


def format_report(d: dict[str, Any]) -> str:
    """The side-by-side tables, as text."""
    p = d["paper"]
    rec, var = d["reconstruction"], d["variant_exact_start"]
    dens = d["densities"]
    f = d["final"]
    lines = [
        "Seed paper (Tables 1-2) vs this package: the paper's plan, reconstructed",
        "",
        "Genes: " + ", ".join(f"{k}={v:.6g}" for k, v in d["genes"].items()),
        f"theta_g = sum of the printed final angles = {f['theta_g']:.3f} rad; "
        f"IK(elbow up) - printed = {np.array2string(f['ik_residual'], precision=5)} rad",
        f"best-fit theta_g = {f['best_fit_theta_g']:.5f} rad leaves "
        f"{np.array2string(f['best_fit_residual'], precision=5)} rad (within the rounding)",
        f"eq. 8 as printed (arccos) gives theta1 = {f['eq8_arccos_theta1']:.4f} rad, not "
        f"{p['q_final'][0]}",
        "",
    ]
    for name, ver in d["versions"].items():
        label = "derived (package)" if name == "derived" else "printed eqs 20-21, 33-35"
        lines.append(f"Via-velocity roots, {label} coefficients ({ver['starts']} starts):")
        for i, c in enumerate(ver["candidates"]):
            r, m = c["root"], c["metrics"]
            mark = "  <- chosen" if i == ver["chosen"] else ""
            lines.append(
                f"  #{i + 1} v = ({', '.join(f'{x:.5f}' for x in r.v_via)}) rad/s, "
                f"{r.starts} starts, max|res| {r.residual:.1e} N·m; rms rel. error "
                f"{c['rms_rel_error']:.4f}; final angles "
                f"({', '.join(f'{x:.3f}' for x in m['q_key'][-1])}), goal missed by "
                f"{m['goal_miss']:.3f} m{mark}"
            )
    lines.append("")
    lines.append(
        "Key states (independent of sampling); variant = exact start (60, 60, -80) "
        "deg and best-fit theta_g"
    )
    rows = []
    for label, pk, i in (
        ("theta(t=0)", "q_start", 0),
        ("theta(t1)", "q_via", 1),
        ("theta(final)", "q_final", 2),
    ):
        for j in range(3):
            rows.append(
                [
                    f"{label} j{j + 1} [rad]",
                    p[pk][j],
                    rec["key_states"]["q"][i][j],
                    var["key_states"]["q"][i][j],
                ]
            )
    for label, pk, i in (
        ("tau(t=0)", "tau_start", 0),
        ("tau(t1)", "tau_via", 1),
        ("tau(final)", "tau_final", 2),
    ):
        for j in range(3):
            rows.append(
                [
                    f"{label} j{j + 1} [N·m]",
                    p[pk][j],
                    rec["key_states"]["tau"][i][j],
                    var["key_states"]["tau"][i][j],
                ]
            )
    rows.append(["t1 [s]", p["t1"], d["genes"]["t1"], var["genes"]["t1"]])
    rows.append(
        [
            "t_total [s]",
            p["t_total"],
            d["genes"]["t1"] + d["genes"]["t2"],
            var["genes"]["t1"] + var["genes"]["t2"],
        ]
    )
    lines += _table(["quantity", "paper", "package", "variant"], rows)
    lines.append("")
    kd, ks, kp = dens["dense"], dens["search"], dens["paper"]
    lines.append(
        f"Sampled quantities (samples per segment: dense {kd}, search {ks}, "
        f"best match to the paper {kp})"
    )
    cols = [("dense", rec), ("search", rec), ("paper", rec), ("paper", var)]
    header = ["quantity", "paper", f"pkg {kd}", f"pkg {ks}", f"pkg {kp}", f"var {kp}"]
    rows = []
    for j in range(3):
        rows.append(
            [
                f"max|theta{j + 1}| [rad]",
                p["max_abs_q"][j],
                *(a["max_abs_q"][k][j] for k, a in cols),
            ]
        )
    for j in range(3):
        rows.append(
            [
                f"max|tau{j + 1}| [N·m]",
                p["max_abs_tau"][j],
                *(a["sampled"][k].max_abs_torque[j] for k, a in cols),
            ]
        )
    for name, label in (
        ("f_theta", "f_theta [rad]"),
        ("f_traj", "f_traj [m]"),
        ("f_torque", "f_torque [N·m]"),
        ("penalty", "F_penalty"),
    ):
        paper = p["f_torque_assumed"] if name == "f_torque" else p[name]
        rows.append([label, paper, *(getattr(a["sampled"][k], name) for k, a in cols)])
    rows.append(
        ["collision-free (r 0.05)", True, *(a["sampled"][k].collision_free for k, a in cols)]
    )
    lines += _table(header, rows)
    lines.append(
        f"  F_penalty without the torque term at {ks}/segment: "
        f"{rec['penalty_without_torque_term']:.3f} (paper 1*{p['f_theta']} + "
        f"3*{p['f_traj']} + 4*{p['t_total']} = {p['penalty']:.3f})"
    )
    lines.append("")
    for key in ("r_default", "r0"):
        c = rec["collisions"][key]
        v = c["verify"]
        lines.append(
            f"Dense verify, link radius {c['link_radius']:g} m ({v.n_samples} samples): "
            f"collision-free {_fmt(v.collision_free)}, within torque limits "
            f"{_fmt(v.within_torque_limits)}, passed {_fmt(v.passed)}"
        )
        lines.append(
            "  min clearance per obstacle [m]: "
            + ", ".join(f"{x:.4f}" for x in v.min_clearance)
            + "  (analytic segment-circle: "
            + ", ".join(f"{x:.4f}" for x in c["min_clearance_analytic"])
            + ")"
        )
        if v.first_contact is not None:
            fc = v.first_contact
            lines.append(
                f"  first contact: link {fc.link} with obstacle {fc.obstacle} at "
                f"t = {fc.time:.3f} s"
            )
        for ct in c["contacts"]:
            lines.append(
                f"  link {ct['link']} in obstacle {ct['obstacle']}: t = {ct['t_from']:.3f}.."
                f"{ct['t_to']:.3f} s, deepest {ct['deepest']:.4f} m at {ct['t_deepest']:.3f} s"
            )
        if v.worst_torque is not None:
            wt = v.worst_torque
            lines.append(
                f"  worst torque: joint {wt.joint} {wt.torque:.3f} N·m at "
                f"t = {wt.time:.3f} s (limit {wt.limit:g})"
            )
    pc = rec["collisions"]["r0"]["point_clearance"]
    lines.append(
        "  clearance of points to obstacles 1-4 [m]: "
        + "; ".join(f"{k} " + ", ".join(f"{x:.3f}" for x in v) for k, v in pc.items())
    )
    vr = var["collisions"]
    lines.append(
        "  variant: min clearance [m] r 0.05: "
        + ", ".join(f"{x:.4f}" for x in vr["r_default"]["verify"].min_clearance)
        + "; r 0: "
        + ", ".join(f"{x:.4f}" for x in vr["r0"]["verify"].min_clearance)
    )
    lines.append("")
    rs = d["rounding_sensitivity"]
    lines.append(
        f"Rounding sensitivity (each printed input ±{ROUNDING:g}, {rs['samples']} "
        f"draws, {rs['per_segment']} samples/segment):"
    )
    for k, (lo, hi) in rs["ranges"].items():
        lines.append(f"  {k:<26}{lo:10.4f} .. {hi:10.4f}")
    return "\n".join(lines)


def _plain(value: Any) -> Any:
    """JSON-ready data: dataclasses and named tuples as objects, arrays as lists, NaN as None."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, tuple) and hasattr(value, "_asdict"):
        return _plain(value._asdict())
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def to_json(d: dict[str, Any], seconds: float) -> dict[str, Any]:
    """The machine-readable form of :func:`reproduce`'s output."""
    out = {k: v for k, v in d.items() if k != "plan"}
    for ver in out["versions"].values():
        for c in ver["candidates"]:
            c["v_via"] = c["root"].v_via
    for a in (out["reconstruction"], out["variant_exact_start"]):
        for c in a["collisions"].values():
            c["verify_passed"] = c["verify"].passed
    out["runtime_seconds"] = seconds
    return _plain(out)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line entry point.

    Args:
        argv: Arguments (default: ``sys.argv[1:]``).

    Returns:
        0 on success.
    """
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument(
        "--out", type=Path, default=Path("."), help="output folder (default: current directory)"
    )
    ap.add_argument("--quiet", action="store_true", help="print nothing")
    ap.add_argument(
        "--starts",
        type=int,
        default=240,
        help="least-squares starting points per coefficient version",
    )
    ap.add_argument(
        "--rounding-samples", type=int, default=60, help="draws of the rounding-sensitivity study"
    )
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    d = reproduce(starts=args.starts, rounding_samples=args.rounding_samples)
    seconds = time.perf_counter() - t0
    data = to_json(d, seconds)
    path = write_json(data, args.out / "reproduction.json")
    plan_path = write_json(result_dict(d["plan"]), args.out / "paper_result.json")
    if not args.quiet:
        print(format_report(d))
        print(f"\nwrote {path} and {plan_path} ({seconds:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
