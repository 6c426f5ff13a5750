"""The paper's objective (section 4.3): indices, penalty and fitness.

For a trajectory sampled at b time samples (j = 1..b) with a joints:

* f_torque = sum_j sum_i max(0, |tau_i^j| - tau_i,max)   (eqs 38-39) [N·m]
* f_theta  = sum_i sum_{j>=2} |theta_i^j - theta_i^{j-1}|  (eq. 40) [rad]
* f_traj   = sum_{j>=2} |E^j - E^{j-1}|                   (eq. 41) [m]
* t_total  = t_1 + ... + t_{m+1}                        (eq. 42) [s]
* F_penalty = w1 f_torque + w2 f_theta + w3 f_traj + w4 t_total  (eq. 37)
* f_ob = 1 if no link touches an obstacle at any sample, else 0  (eq. 44)
* F_fit = f_ob / F_penalty                               (eq. 43)

Two more conditions zero the fitness like a collision does: posture genes
for which the goal is out of reach (no configuration exists), and a joint
leaving its URDF position limits at a sample; with
``constraints.velocity_limits``, so does a joint faster than its URDF
velocity limit (its excess [rad/s] adds to the violation); with
``constraints.max_torque_rate``, so does a torque rate |dτ_i/dt| above the
bound at a sample, or a torque step (its relative excess adds to the
violation: :func:`planner.task.smoothness.sampled_rate_violation`).

How far an infeasible individual is from feasibility is its *violation*
(:attr:`BatchEvaluation.violation`, 0 exactly when F_fit > 0): summed over
the samples, 1e-6 per sample in contact plus each link's penetration depth
into its nearest obstacle [m] (closed form for planar arms among circles,
:mod:`planner.planar.clearance`; Coal's for any other geometry); plus the
joint-limit excess [rad] (and the velocity excess [rad/s] with
``constraints.velocity_limits``);
infinite when the goal is unreachable.  Torque excess is not a violation
here: the paper prices it in F_penalty (w1 f_torque).  Constraint-handling optimizers rank by it
(:mod:`planner.search`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from planner.lazy import lazy_import
from planner.model.kinematics import PlanarGoalIK, end_effector_path_points, point_positions_xy
from planner.planar.clearance import PlanarClearance
from planner.task.problem import Problem, build_problem
from planner.task.scenario import Scenario
from planner.task.smoothness import sampled_rate_violation
from planner.task.trajectory import Trajectory, TrajectorySamples

if TYPE_CHECKING:
    from planner.model import distance
    from planner.planar import kernels
else:
    distance = lazy_import("planner.model.distance")
    kernels = lazy_import("planner.planar.kernels")

__all__ = [
    "BatchEvaluation",
    "Evaluation",
    "evaluate",
    "evaluate_batch",
    "evaluate_plan_trajectory",
    "evaluate_trajectory",
    "indices",
]


@dataclass(frozen=True, eq=False)
class BatchEvaluation:
    """Indices of a batch of B individuals (arrays of shape ``(B,)`` unless noted).

    Attributes:
        t_total: Travel time [s].
        f_theta: Joint travel [rad].
        f_traj: End-effector path length [m].
        f_torque: Torque excess summed over samples and joints [N·m].
        penalty: F_penalty (inf where the goal is unreachable).
        fitness: F_fit = f_ob / F_penalty (0 where infeasible).
        collision_free: f_ob == 1.
        reachable: The goal orientation admits a configuration.
        within_joint_limits: Every sample within the URDF position limits
            (and velocity limits, with ``constraints.velocity_limits``).
        max_abs_torque: ``(B, n)`` peak |tau| per joint [N·m].
        violation: How far from feasible (0 where F_fit > 0; see the module
            docstring): contact samples and depths [m] plus joint-limit
            excess [rad], summed over samples; inf where the goal is
            unreachable.
    """

    t_total: np.ndarray
    f_theta: np.ndarray
    f_traj: np.ndarray
    f_torque: np.ndarray
    penalty: np.ndarray
    fitness: np.ndarray
    collision_free: np.ndarray
    reachable: np.ndarray
    within_joint_limits: np.ndarray
    max_abs_torque: np.ndarray
    violation: np.ndarray

    def __len__(self) -> int:
        return int(self.fitness.shape[0])

    def take(self, index: np.ndarray) -> BatchEvaluation:
        """The individuals at ``index`` (an index array or mask)."""
        return BatchEvaluation(**{k: v[index] for k, v in vars(self).items()})

    @staticmethod
    def concatenate(parts: list[BatchEvaluation]) -> BatchEvaluation:
        """Stack batches."""
        keys = vars(parts[0]).keys()
        return BatchEvaluation(**{k: np.concatenate([vars(p)[k] for p in parts]) for k in keys})


@dataclass(frozen=True)
class Evaluation:
    """The indices of one individual, at the search's sampling density.

    Attributes:
        genes: Genes by name.
        t_total: Travel time [s].
        f_theta: Joint travel [rad].
        f_traj: End-effector path length [m].
        f_torque: Torque excess summed over samples and joints [N·m].
        penalty: F_penalty.
        fitness: F_fit.
        collision_free: No contact at any sample.
        reachable: The goal orientation admits a configuration.
        within_joint_limits: Every sample within the URDF position limits.
        max_abs_torque: Peak |tau| per joint [N·m].
        min_clearance: Smallest link distance to each obstacle over the
            samples [m] (negative: penetration depth).
    """

    genes: dict[str, float]
    t_total: float
    f_theta: float
    f_traj: float
    f_torque: float
    penalty: float
    fitness: float
    collision_free: bool
    reachable: bool
    within_joint_limits: bool
    max_abs_torque: tuple[float, ...]
    min_clearance: tuple[float, ...]

    @property
    def feasible(self) -> bool:
        """Reachable, collision-free and within joint limits at the samples."""
        return self.reachable and self.collision_free and self.within_joint_limits


def indices(
    problem: Problem,
    samples: TrajectorySamples,
    tau: np.ndarray,
    durations: np.ndarray,
    collides: np.ndarray,
    reachable: np.ndarray,
    points_xy: np.ndarray | None = None,
    violation: np.ndarray | None = None,
    rate_violation: np.ndarray | None = None,
) -> BatchEvaluation:
    """Combine sampled quantities into the paper's indices.

    Args:
        problem: The problem (weights, limits).
        samples: Sampled trajectories, ``(B, N, ...)``.
        tau: ``(B, N, n)`` torques [N·m].
        durations: ``(B, S)`` segment durations [s].
        collides: ``(B, N)`` contact at each sample (or ``(B, 1)``: contact
            at any sample).
        reachable: ``(B,)`` goal reachable.
        points_xy: ``(B, N, n + 1, 2)`` joint origins and end effector, if
            already computed.
        violation: ``(B,)`` the violation measure, if already computed (it
            must be the module docstring's).
        rate_violation: ``(B,)`` the torque-rate violation
            (:func:`planner.task.smoothness.sampled_rate_violation`), needed
            when the scenario sets ``constraints.max_torque_rate``.

    Raises:
        ValueError: The scenario bounds the torque rate and ``rate_violation`` is missing.
    """
    if problem.torque_rate_limits is not None and rate_violation is None:
        raise ValueError("constraints.max_torque_rate is set: indices needs rate_violation")
    robot = problem.robot
    w = problem.scenario.weights
    q = samples.q
    ee = end_effector_path_points(robot, q) if points_xy is None else points_xy[..., -1, :]
    f_theta, f_traj = path_indices(q, ee)
    abs_tau = np.abs(tau)
    f_torque = np.maximum(abs_tau - robot.torque_limits, 0.0).sum(axis=(1, 2))
    t_total = durations.sum(axis=1)
    penalty = (
        w.torque * f_torque
        + w.joint_distance * f_theta
        + w.path_length * f_traj
        + w.time * t_total
    )
    collision_free = ~collides.any(axis=1)
    within = ((q >= robot.lower_limits) & (q <= robot.upper_limits)).all(axis=(1, 2))
    speeding = velocity_excess(problem, samples.qd)
    if speeding is not None:
        within &= speeding == 0
    if rate_violation is not None:
        within &= rate_violation == 0
    ok = reachable & collision_free & within
    if violation is None:
        violation = _violation(problem, q, collides, reachable, points_xy)
    if speeding is not None:
        violation = violation + speeding
    if rate_violation is not None:
        violation = violation + rate_violation
    penalty = np.where(reachable, penalty, np.inf)
    fitness = np.where(ok, 1.0 / np.where(ok, penalty, 1.0), 0.0)
    return BatchEvaluation(
        t_total=t_total,
        f_theta=np.where(reachable, f_theta, np.nan),
        f_traj=np.where(reachable, f_traj, np.nan),
        f_torque=np.where(reachable, f_torque, np.nan),
        penalty=penalty,
        fitness=fitness,
        collision_free=collision_free & reachable,
        reachable=reachable,
        within_joint_limits=within & reachable,
        max_abs_torque=np.where(reachable[:, None], abs_tau.max(axis=1), np.nan),
        violation=violation,
    )


def velocity_excess(problem: Problem, qd: np.ndarray) -> np.ndarray | None:
    """``(B,)`` joint speed above the URDF velocity limits, summed over samples [rad/s].

    None when the scenario does not constrain velocities
    (``constraints.velocity_limits = false``, the paper's case).

    Args:
        problem: The problem.
        qd: ``(B, N, n)`` sampled joint velocities [rad/s].
    """
    if not problem.scenario.constraints.velocity_limits:
        return None
    over = np.abs(qd) - problem.robot.velocity_limits
    return np.asarray(np.maximum(over, 0.0).sum(axis=(1, 2)))


#: Violation of one sample in contact, on top of its penetration depth [m].
CONTACT_VIOLATION = 1e-6


@lru_cache(maxsize=16)
def planar_clearance(problem: Problem) -> PlanarClearance | None:
    """The analytic clearance of a problem's arm, or None where it does not apply.

    It applies to planar arms whose links are capsules along their segments
    (:attr:`planner.model.collision.CollisionModel.analytic_capsules`).
    """
    if not problem.robot.planar or problem.collision.analytic_capsules is None:
        return None
    return PlanarClearance(problem)


def _violation(
    problem: Problem,
    q: np.ndarray,
    collides: np.ndarray,
    reachable: np.ndarray,
    points_xy: np.ndarray | None,
) -> np.ndarray:
    """``(B,)`` violation measure (module docstring) from sampled quantities.

    The same whether ``collides`` is per sample or per trajectory: the depths
    of colliding trajectories are measured at every sample, for planar arms
    among circles in closed form (:mod:`planner.planar.clearance`), for any
    other arm by Coal after the broad phase of :mod:`planner.model.distance`
    (only pairs that may penetrate are queried).
    """
    robot = problem.robot
    excess = np.maximum(robot.lower_limits - q, 0.0) + np.maximum(q - robot.upper_limits, 0.0)
    total = excess.sum(axis=(1, 2))
    hit = np.flatnonzero(collides.any(axis=1))
    if hit.size:
        clearance = planar_clearance(problem)
        if clearance is None or clearance.n_obstacles == 0:
            # Coal's distances where the broad phase cannot rule a penetration out
            _, pairs, _ = distance.pair_bounds(problem.collision).distances(q[hit], 0.0)
            links = pairs.min(axis=-1) if pairs.shape[-1] else np.full(q[hit].shape, np.inf)
        else:
            pts = points_xy[hit] if points_xy is not None else point_positions_xy(robot, q[hit])
            links = clearance.links(pts)
        depth = np.maximum(-links, 0.0).sum(axis=-1)  # (H, N)
        touching = depth > 0
        contact = (CONTACT_VIOLATION * touching + depth).sum(axis=1)
        # Coal's contact with no penetration measured (a graze at rounding level)
        total[hit] += np.where(touching.any(axis=1), contact, CONTACT_VIOLATION)
    return np.where(reachable, total, np.inf)


def genes_trajectory(problem: Problem, genes: np.ndarray) -> tuple[Trajectory, np.ndarray]:
    """The trajectories of checked genes, and goal reachability ``(B,)``.

    The goal configuration is :meth:`Problem.goal_configurations` of the posture genes
    and the segments are :meth:`Trajectory.through_vias`, in one compiled pass
    (:func:`planner.planar.kernels.genes_trajectory_into`).  Unreachable goals are
    replaced by the start configuration so that the trajectories stay finite;
    such individuals must be masked by the caller.
    """
    ch = problem.chromosome
    g = np.ascontiguousarray(genes, dtype=float)
    b, m, n = len(g), ch.n_via, ch.n_joints
    if problem.spatial:  # the goal from damped least squares, then the segments
        d = ch.decode(g)
        q_goal, reachable = problem.goal_configurations(d.posture)
        q_goal = np.where(reachable[:, None], q_goal, problem.q_start)
        traj = Trajectory.through_vias(problem.q_start, d.q_via, d.v_via, q_goal, d.durations)
        return traj, reachable
    ik = problem.goal_ik
    assert isinstance(ik, PlanarGoalIK)
    coeffs, durations = np.empty((b, m + 1, n, 6)), np.empty((b, m + 1))
    reachable = np.empty(b, dtype=bool)
    kernels.genes_trajectory_into(
        g,
        m,
        problem.q_start,
        problem.goal,
        *ik.kernel_args,
        coeffs,
        durations,
        reachable,
    )
    return Trajectory(coefficients=coeffs, durations=durations), reachable


def sample_genes(
    problem: Problem, genes: np.ndarray, samples_per_segment: int
) -> tuple[TrajectorySamples, np.ndarray, np.ndarray]:
    """Sample the trajectories of checked genes (:func:`genes_trajectory`).

    Returns:
        Samples, segment durations ``(B, S)`` and goal reachability ``(B,)``.
    """
    traj, reachable = genes_trajectory(problem, genes)
    return traj.sample(samples_per_segment), traj.durations, reachable


def path_indices(q: np.ndarray, ee_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """f_theta [rad] and f_traj [m] of ``(B, N, n)`` samples with end effector ``(B, N, 2)``.

    f_theta sums |dq| over consecutive samples and joints (paper eq. 40);
    f_traj is the length of the end effector's polygon (eq. 41).
    """
    f_theta = np.abs(np.diff(q, axis=1)).sum(axis=(1, 2))
    f_traj = np.linalg.norm(np.diff(ee_xy, axis=1), axis=-1).sum(axis=1)
    return f_theta, f_traj


def evaluate_batch(
    problem: Problem,
    genes: np.ndarray,
    samples_per_segment: int | None = None,
    prune: bool = True,
) -> BatchEvaluation:
    """Evaluate a batch of individuals at once.

    Kinematics is one numpy pass over all B x N samples, collisions one
    ``computeCollisionsInParallel`` call on the samples that survive the broad
    phase, and torques one ``rneaInParallel`` call.

    Args:
        problem: The built problem.
        genes: ``(B, size)`` genes.
        samples_per_segment: Sampling density (default: the scenario's).
        prune: Skip the torques of individuals whose fitness is zero anyway
            (unreachable goal, collision, joint limits): their ``f_torque``,
            ``penalty`` and ``max_abs_torque`` are NaN.  The fitness, and so
            the search, is the same either way.

    Raises:
        GeneError: Genes of the wrong shape, non-finite, or with a duration <= 0.
    """
    g = problem.chromosome.check(genes)
    k = samples_per_segment or problem.scenario.trajectory.samples_per_segment
    traj, reachable = genes_trajectory(problem, g)
    s, durations = traj.sample(k), traj.durations
    points = point_positions_xy(problem.robot, s.q) if problem.robot.planar else None
    if prune:  # coarse to fine: a trajectory is done at its first colliding sample found
        collides = problem.collision.trajectories_collide(s.q, points)[:, None]
    else:
        collides = problem.collision.collides(s.q, points)
    if prune:
        robot = problem.robot
        within = ((s.q >= robot.lower_limits) & (s.q <= robot.upper_limits)).all(axis=(1, 2))
        need = reachable & ~collides.any(axis=1) & within
        tau = np.full(s.q.shape, np.nan)
        if need.any():
            tau[need] = problem.dynamics.torques(s.q[need], s.qd[need], s.qdd[need])
    else:
        need = reachable
        tau = problem.dynamics.torques(s.q, s.qd, s.qdd)
    rates = _rate_violation(problem, traj, k, s, need)
    return indices(problem, s, tau, durations, collides, reachable, points, rate_violation=rates)


def _rate_violation(
    problem: Problem, traj: Trajectory, k: int, s: TrajectorySamples, rows: np.ndarray
) -> np.ndarray | None:
    """The torque-rate violation of trajectories ``rows`` (0 elsewhere), or None (no bound)."""
    if problem.torque_rate_limits is None:
        return None
    out = np.zeros(traj.batch)
    if rows.any():
        out[rows] = sampled_rate_violation(problem, traj.take(rows), k, s.take(rows))
    return out


def evaluate_trajectory(
    problem: Problem, trajectory: Trajectory, samples_per_segment: int
) -> BatchEvaluation:
    """The paper's indices of trajectories given as such (a retimed plan, say), not as genes.

    The same sums as :func:`evaluate_batch` (eqs. 37-41), over
    ``samples_per_segment`` samples per segment of each trajectory; the goal
    counts as reached (the trajectory ends where it ends).

    Args:
        problem: The built problem (weights, limits, geometry).
        trajectory: B trajectories, any segment count.
        samples_per_segment: Sampling density.
    """
    s = trajectory.sample(samples_per_segment)
    reachable = np.ones(trajectory.batch, dtype=bool)
    return _every_sample(problem, trajectory, s, samples_per_segment, reachable)


def _every_sample(
    problem: Problem,
    trajectory: Trajectory,
    s: TrajectorySamples,
    k: int,
    reachable: np.ndarray,
) -> BatchEvaluation:
    """The indices of sampled trajectories, torques and contacts at every sample (no pruning)."""
    tau = problem.dynamics.torques(s.q, s.qd, s.qdd)
    points = point_positions_xy(problem.robot, s.q) if problem.robot.planar else None
    collides = problem.collision.collides(s.q, points)
    rates = _rate_violation(problem, trajectory, k, s, reachable)
    return indices(
        problem, s, tau, trajectory.durations, collides, reachable, points, rate_violation=rates
    )


def evaluate(
    scenario: Scenario | Problem, genes: np.ndarray, samples_per_segment: int | None = None
) -> Evaluation:
    """Evaluate one individual, with its clearance to each obstacle.

    Args:
        scenario: A scenario (built and cached on first use) or a built problem.
        genes: The genes, in chromosome order (see :mod:`planner.task.chromosome`).
        samples_per_segment: Sampling density (default: the scenario's).

    Returns:
        The individual's indices at that sampling density.
    """
    problem = scenario if isinstance(scenario, Problem) else build_problem(scenario)
    g = problem.chromosome.check(genes)
    if g.shape[0] != 1:
        raise ValueError("evaluate takes one individual; use evaluate_batch for more")
    k = samples_per_segment or problem.scenario.trajectory.samples_per_segment
    traj, reachable = genes_trajectory(problem, g)
    return _evaluation(problem, g[0], traj, traj.sample(k), k, reachable)


def evaluate_plan_trajectory(
    problem: Problem, genes: np.ndarray, trajectory: Trajectory, samples_per_segment: int
) -> Evaluation:
    """The :class:`Evaluation` of a plan that moves along ``trajectory`` (a retimed one).

    The indices of :func:`evaluate_trajectory` (the goal counts as reached)
    and the clearances of :func:`evaluate`, at ``samples_per_segment``
    samples per segment of the trajectory; :attr:`Evaluation.genes` are
    ``genes`` (the search's, which no longer time the motion).

    Args:
        problem: The built problem.
        genes: ``(size,)`` the plan's genes, in chromosome order.
        trajectory: Its motion (batch of 1), any segment count.
        samples_per_segment: Sampling density (>= 1).
    """
    g = problem.chromosome.check(genes)
    if g.shape[0] != 1 or trajectory.batch != 1:
        raise ValueError("evaluate_plan_trajectory takes one individual and one trajectory")
    if int(samples_per_segment) < 1:
        raise ValueError(f"samples_per_segment must be at least 1, got {samples_per_segment!r}")
    k = int(samples_per_segment)
    return _evaluation(problem, g[0], trajectory, trajectory.sample(k), k, np.ones(1, dtype=bool))


def _evaluation(
    problem: Problem,
    genes: np.ndarray,
    trajectory: Trajectory,
    s: TrajectorySamples,
    k: int,
    reachable: np.ndarray,
) -> Evaluation:
    """The :class:`Evaluation` of one individual's samples (batch of one)."""
    e = _every_sample(problem, trajectory, s, k, reachable)
    k_obs = problem.collision.n_obstacles
    if reachable[0]:
        clearance = problem.collision.distances(s.q[0])[..., :k_obs].min(axis=(0, 1))
    else:
        clearance = np.full(k_obs, np.nan)
    return Evaluation(
        genes=problem.chromosome.as_dict(genes),
        t_total=float(e.t_total[0]),
        f_theta=float(e.f_theta[0]),
        f_traj=float(e.f_traj[0]),
        f_torque=float(e.f_torque[0]),
        penalty=float(e.penalty[0]),
        fitness=float(e.fitness[0]),
        collision_free=bool(e.collision_free[0]),
        reachable=bool(e.reachable[0]),
        within_joint_limits=bool(e.within_joint_limits[0]),
        max_abs_torque=tuple(float(v) for v in e.max_abs_torque[0]),
        min_clearance=tuple(float(v) for v in clearance),
    )


class CachedEvaluator:
    """:func:`evaluate_batch` with memory: a chromosome seen before is not re-evaluated.

    A GA's mating pool holds many exact copies (fitness-proportionate
    selection copies good chromosomes; crossover of two copies, and pairs
    that do not cross, give copies again): on the paper's scenario only about
    one evaluation in ten is of a chromosome never seen before.  Evaluation
    is deterministic, so answering copies from memory changes nothing.

    Args:
        problem: The built problem.
        prune: Passed to :func:`evaluate_batch`.

    Attributes:
        requested: Chromosomes asked for.
        computed: Chromosomes actually evaluated (distinct ones).
    """

    def __init__(self, problem: Problem, prune: bool = True) -> None:
        self.problem = problem
        self.prune = prune
        self.requested = 0
        self.computed = 0
        self._index: dict[bytes, int] = {}
        self._genes = np.empty((0, problem.chromosome.size))
        self._fields: dict[str, np.ndarray] = {}

    def _append(self, genes: np.ndarray, ev: BatchEvaluation) -> None:
        """Store new rows, growing the archive by doubling."""
        n, m = self.computed, len(genes)
        if n + m > len(self._genes):
            cap = max(2 * len(self._genes), n + m, 64)
            grown = np.empty((cap, genes.shape[1]))
            grown[:n] = self._genes[:n]
            self._genes = grown
            for key, value in vars(ev).items():
                old = self._fields.get(key)
                new = np.empty((cap,) + value.shape[1:], dtype=value.dtype)
                if old is not None:
                    new[:n] = old[:n]
                self._fields[key] = new
        self._genes[n : n + m] = genes
        for key, value in vars(ev).items():
            self._fields[key][n : n + m] = value
        self.computed += m

    def _evaluate_new(self, genes: np.ndarray) -> BatchEvaluation:
        """Evaluate chromosomes not seen before (subclasses may add work here)."""
        return evaluate_batch(self.problem, genes, prune=self.prune)

    def rows(self, genes: np.ndarray) -> np.ndarray:
        """Archive rows of genes already evaluated (KeyError for others)."""
        g = np.asarray(genes, dtype=float).reshape(-1, self.problem.chromosome.size)
        return np.fromiter((self._index[r.tobytes()] for r in g), dtype=int, count=len(g))

    def archive(self) -> tuple[np.ndarray, BatchEvaluation]:
        """Every distinct chromosome evaluated so far, with its evaluation."""
        n = self.computed
        return self._genes[:n], BatchEvaluation(**{k: v[:n] for k, v in self._fields.items()})

    def evaluate_rows(self, genes: np.ndarray) -> np.ndarray:
        """Archive rows of ``(B, size)`` genes, evaluating those not seen before."""
        g = self.problem.chromosome.check(genes)
        keys = [row.tobytes() for row in g]
        self.requested += len(keys)
        index = self._index
        new: dict[bytes, int] = {}
        for i, key in enumerate(keys):
            if key not in index and key not in new:
                new[key] = i
        if new:
            rows = np.fromiter(new.values(), dtype=int, count=len(new))
            base = self.computed
            fresh = g[rows]
            self._append(fresh, self._evaluate_new(fresh))
            for j, key in enumerate(new):
                index[key] = base + j
        return np.fromiter((index[k] for k in keys), dtype=int, count=len(keys))

    def __call__(self, genes: np.ndarray) -> BatchEvaluation:
        """Evaluate ``(B, size)`` genes, reusing earlier results."""
        where = self.evaluate_rows(genes)
        return BatchEvaluation(**{k: v[where] for k, v in self._fields.items()})
