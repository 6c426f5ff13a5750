#!/usr/bin/env python3
"""The optimal-control baseline: Crocoddyl's Box-FDDP on a planner job, in its own environment.

Run by scripts/compare_optimal_control.py, which writes the job (the arm's
URDF, its limits, start and goal, the obstacles, a warm start) and scores what
comes back with the planner's own F_penalty and dense, certified
verification.  This script imports numpy, pinocchio and crocoddyl only, so
it runs in an environment of its own: Crocoddyl 3.2.1's wheels segfault next
to pin 4.1.0 (the planner's) in frame-based costs, and work with pin 4.0.0::

    python3 -m venv .venv-oc
    .venv-oc/bin/pip install "pin==4.0.0" "crocoddyl==3.2.1"

The problem, for each duration T of the job (a fixed-time problem each):

* state x = (q, q̇), control u = τ, forward dynamics (ABA) of the URDF, RK4
  over N equal intervals;
* torque bounds (the limits less a margin) held by Box-FDDP;
* running costs: w1 Σ|q̇_i| (joint travel) and w3 |ṗ_E| (path length),
  smoothed (``eps``), so that with the fixed 4 T they are the paper's
  F_penalty; a small τ regularization; and for every obstacle and every sphere along the links
  a barrier on the distance of the sphere's centre to the obstacle's
  (``ActivationModel2NormBarrier``: zero beyond obstacle radius + link
  radius + clearance);
* terminal cost: the goal state (q_goal, 0), heavily weighted;
* warm start: the job's trajectory, time-scaled to T, its torques by RNEA.

Usage (the job and the answer are JSON):
    .venv-oc/bin/python scripts/optimal_control_baseline.py JOB.json OUT.json
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np


def _smooth_norm(weights: np.ndarray, eps: float, order: int) -> Any:
    """A crocoddyl activation: Σ w_i sqrt(r_i² + ε) (order 1) or sqrt(Σ w_i r_i² + ε) (order 2).

    The smooth L1 of the joint speeds is the integrand of f_θ, the smooth 2-norm
    of the tool's linear velocity that of f_traj: with them the running cost is
    the paper's F_penalty less its time term (fixed here).
    """
    import crocoddyl

    w = np.asarray(weights, dtype=float)

    class SmoothNorm(crocoddyl.ActivationModelAbstract):  # type: ignore[misc]
        def __init__(self) -> None:
            crocoddyl.ActivationModelAbstract.__init__(self, len(w))

        def calc(self, data: Any, r: np.ndarray) -> None:
            if order == 1:
                data.a_value = float(np.sum(w * np.sqrt(r * r + eps)))
            else:
                data.a_value = float(np.sqrt(np.sum(w * r * r) + eps))

        def calcDiff(self, data: Any, r: np.ndarray) -> None:  # noqa: N802 - crocoddyl's name
            if order == 1:
                root = np.sqrt(r * r + eps)
                data.Ar = w * r / root
                data.Arr = np.diag(w * eps / root**3)
            else:
                root = np.sqrt(np.sum(w * r * r) + eps)
                wr = w * r
                data.Ar = wr / root
                data.Arr = np.diag(w) / root - np.outer(wr, wr) / root**3

    return SmoothNorm()


def _link_points(model: Any, ee_frame: str, spacing: float) -> list[int]:
    """Frames of sphere centres along every link, joint origin to the next (or the tool) [m]."""
    import pinocchio as pin

    ids = []
    ee = model.frames[model.getFrameId(ee_frame)]
    for joint in range(1, model.njoints):
        child = joint + 1
        if child < model.njoints:
            end = model.jointPlacements[child].translation
        else:
            end = ee.placement.translation if ee.parentJoint == joint else np.zeros(3)
        count = max(1, int(np.ceil(np.linalg.norm(end) / spacing)))
        for k in range(count + 1):
            placement = pin.SE3(np.eye(3), end * (k / count))
            frame = pin.Frame(f"oc_point_{joint}_{k}", joint, placement, pin.OP_FRAME)
            ids.append(model.addFrame(frame))
    return ids


def solve(job: dict[str, Any], duration: float) -> dict[str, Any]:
    """One fixed-time problem: Box-FDDP from the warm start, and its knots."""
    import crocoddyl
    import pinocchio as pin

    model = pin.buildModelFromUrdf(job["urdf"])
    points = _link_points(model, job["ee_frame"], job["sphere_spacing"])
    ee = model.getFrameId(job["ee_frame"])
    state = crocoddyl.StateMultibody(model)
    actuation = crocoddyl.ActuationModelFull(state)
    nu = actuation.nu
    n = model.nv
    w = job["weights"]
    steps = int(job["intervals"])
    dt = duration / steps
    q_goal = np.asarray(job["q_goal"], dtype=float)
    x_goal = np.concatenate([q_goal, np.zeros(n)])

    def costs(terminal: bool) -> Any:
        total = crocoddyl.CostModelSum(state, nu)
        if terminal:
            goal = crocoddyl.ResidualModelState(state, x_goal, nu)
            total.addCost("goal", crocoddyl.CostModelResidual(state, goal), w["goal"])
            return total
        velocity = _smooth_norm(np.concatenate([np.zeros(n), np.ones(n)]), job["eps"], 1)
        travel = crocoddyl.ResidualModelState(state, np.zeros(2 * n), nu)
        total.addCost(
            "joint_travel", crocoddyl.CostModelResidual(state, velocity, travel), w["joint"]
        )
        linear = _smooth_norm(np.array([1.0, 1, 1, 0, 0, 0]), job["eps"], 2)
        speed = crocoddyl.ResidualModelFrameVelocity(
            state, ee, pin.Motion.Zero(), pin.LOCAL_WORLD_ALIGNED, nu
        )
        total.addCost("path", crocoddyl.CostModelResidual(state, linear, speed), w["path"])
        effort = crocoddyl.ResidualModelControl(state, nu)
        total.addCost("effort", crocoddyl.CostModelResidual(state, effort), w["effort"])
        for o, (centre, radius) in enumerate(job["obstacles"]):
            reach = radius + job["link_radius"] + job["clearance"]
            for p in points:
                near = crocoddyl.ResidualModelFrameTranslation(state, p, np.asarray(centre), nu)
                barrier = crocoddyl.ActivationModel2NormBarrier(3, reach)
                total.addCost(
                    f"obstacle_{o}_{p}",
                    crocoddyl.CostModelResidual(state, barrier, near),
                    w["obstacle"],
                )
        return total

    limit = np.asarray(job["torque_limits"], dtype=float) * (1.0 - job["torque_margin"])

    def action(terminal: bool) -> Any:
        dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs(terminal))
        iam = crocoddyl.IntegratedActionModelRK(
            dam, crocoddyl.RKType.four, 0.0 if terminal else dt
        )
        iam.u_lb, iam.u_ub = -limit, limit
        return iam

    x0 = np.concatenate([np.asarray(job["q_start"], dtype=float), np.zeros(n)])
    problem = crocoddyl.ShootingProblem(x0, [action(False)] * steps, action(True))
    # the warm start, time-scaled to T: q(s T0 / T), q̇ T0 / T, q̈ (T0 / T)^2
    warm = job["warm_start"]
    s = np.asarray(warm["fraction"], dtype=float)  # fractions of the motion's time
    scale = float(warm["duration"]) / duration
    grid = np.linspace(0.0, 1.0, steps + 1)
    q = np.stack([np.interp(grid, s, col) for col in np.asarray(warm["q"]).T], axis=1)
    qd = np.stack([np.interp(grid, s, col) for col in np.asarray(warm["qd"]).T], axis=1) * scale
    qdd = (
        np.stack([np.interp(grid, s, col) for col in np.asarray(warm["qdd"]).T], axis=1) * scale**2
    )
    data = model.createData()
    xs = [np.concatenate([q[k], qd[k]]) for k in range(steps + 1)]
    us = [np.clip(pin.rnea(model, data, q[k], qd[k], qdd[k]), -limit, limit) for k in range(steps)]
    solver = crocoddyl.SolverBoxFDDP(problem)
    t0 = time.perf_counter()
    converged = solver.solve(xs, us, int(job["iterations"]), False)
    seconds = time.perf_counter() - t0
    xs_out = np.array(solver.xs)
    us_out = np.array(solver.us)
    # accelerations at both ends of every interval under its control (ABA)
    start = np.array(
        [pin.aba(model, data, xs_out[k, :n], xs_out[k, n:], us_out[k]) for k in range(steps)]
    )
    end = np.array(
        [
            pin.aba(model, data, xs_out[k + 1, :n], xs_out[k + 1, n:], us_out[k])
            for k in range(steps)
        ]
    )
    return {
        "duration": duration,
        "converged": bool(converged),
        "iterations": int(solver.iter),
        "cost": float(solver.cost),
        "seconds": seconds,
        "times": (grid * duration).tolist(),
        "q": xs_out[:, :n].tolist(),
        "qd": xs_out[:, n:].tolist(),
        "qdd_start": start.tolist(),
        "qdd_end": end.tolist(),
        "tau": us_out.tolist(),
        "goal_error": float(np.abs(xs_out[-1] - x_goal).max()),
    }


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: optimal_control_baseline.py JOB.json OUT.json", file=sys.stderr)
        return 2
    job = json.loads(Path(args[0]).read_text())
    answers = [solve(job, float(t)) for t in job["durations"]]
    Path(args[1]).write_text(json.dumps({"solves": answers}) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
