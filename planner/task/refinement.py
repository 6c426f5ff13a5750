"""Path refinement for the retimed objective: move a plan's path where its retiming scores lower.

A retimed plan (:func:`planner.task.retiming.retime`) keeps the search's path
and takes TOPP-RA's time law, so its F_penalty depends on the path alone:
f_θ + w3 f_traj + w4 T*(path) (weights of the scenario; T* the time-optimal
duration).  The search chose the path for the paper's polynomial time law,
not for T*.  :func:`refine_path` moves it for the retimed score:

* **The moved path.** q(σ) + δ(σ), σ ∈ [0, 1] the retiming's path parameter
  (:class:`planner.task.retiming._PlanPath`), with
  δ_j(σ) = Σ_k c_kj sin(k π σ), k = 1..K (:class:`PathPerturbation`): zero at
  both ends, so the path still starts at the start and ends at the goal
  configuration, smooth, and as regular as the plan's path where δ is small.
* **The estimate.** For a batch of candidates at once, on a grid of
  ``grid_points`` parameters: T* by the compiled TOPP-RA reachability pass
  (:func:`planner.task.time_optimal.path_durations`, the same limits and
  margin as the retiming; a planar arm's torques from its closed form,
  :class:`~planner.planar.dynamics.PlanarDynamics`, RNEA's to rounding, as in
  the search's screen), and on a grid twice as fine f_θ and f_traj
  (:func:`planner.task.objective.path_indices`) and, as constraints, the
  search geometry's clearance (:func:`planner.model.distance.pair_bounds` of
  ``problem.search_collision``: at least ``clearance`` at every point; its
  compiled pass gives the end effector too, as in the search) and the joint
  limits.
* **The search.** CMA-ES (the ``cma`` package), from δ = 0, with a step of
  ``step`` [rad]; a candidate that breaks a constraint scores worse than the
  unmoved path.  The best candidate within the constraints is the result;
  the unmoved path when none beat it.

The estimate is an estimate: the caller retimes the moved path with toppra
(``retime(..., perturbation=...)``), verifies it densely and keeps it only if
it passes and scores lower (:func:`planner.plan` does, with
``trajectory.refine_paths``; docs/retiming.md has the numbers).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from planner.model.distance import pair_bounds
from planner.model.robot import to_plane_point
from planner.planar.dynamics import PlanarDynamics
from planner.task.objective import path_indices
from planner.task.problem import Problem
from planner.task.time_optimal import (
    DEFAULT_MARGIN,
    TorqueModel,
    path_derivatives,
    path_durations,
    path_order,
)
from planner.task.trajectory import Trajectory

__all__ = [
    "DEFAULT_BASIS",
    "DEFAULT_GRID_POINTS",
    "DEFAULT_POPULATION",
    "PathPerturbation",
    "Refinement",
    "refine_path",
    "refinement_kernels_cached",
]

#: Sine terms per joint of the perturbation (the best of 3 to 8 measured on
#: the paper's scenario, docs/retiming.md).
DEFAULT_BASIS = 4

#: Grid points of the estimate's T* (its indices and clearance: twice as many).
DEFAULT_GRID_POINTS = 100

#: CMA-ES population (candidates estimated per batch).
DEFAULT_POPULATION = 16


@dataclass(frozen=True)
class PathPerturbation:
    """δ(σ) added to a path: δ_j(σ) = Σ_k c_kj sin(k π σ) [rad], zero at σ = 0 and 1.

    Attributes:
        coefficients: ``(K, n)`` c_kj [rad]: term k = 1..K (rows), joint j (columns).
    """

    coefficients: np.ndarray

    def __post_init__(self) -> None:
        c = np.array(self.coefficients, dtype=float)
        if c.ndim != 2 or c.shape[0] < 1 or c.shape[1] < 1:
            raise ValueError(f"coefficients must be a (K, n) array, got shape {c.shape}")
        if not np.isfinite(c).all():
            raise ValueError("coefficients must be finite")
        c.setflags(write=False)
        object.__setattr__(self, "coefficients", c)

    @property
    def terms(self) -> int:
        """K, the sine terms per joint."""
        return int(self.coefficients.shape[0])

    def at(self, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """δ, dδ/dσ and d²δ/dσ² at parameters ``(G,)``: ``(G, n)`` each [rad]."""
        phi, phi1, phi2 = sine_basis(np.asarray(sigma, dtype=float), self.terms)
        c = self.coefficients
        return phi @ c, phi1 @ c, phi2 @ c


def sine_basis(sigma: np.ndarray, terms: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """sin(k π σ) and its first two derivatives in σ, k = 1..terms: ``(G, terms)`` each."""
    k = np.pi * np.arange(1, terms + 1)
    angle = np.outer(sigma, k)
    s, c = np.sin(angle), np.cos(angle)
    return s, c * k, -s * k**2


@dataclass(frozen=True)
class Refinement:
    """What :func:`refine_path` found.

    Attributes:
        perturbation: The best moved path's δ (zero: nothing beat the plan's path).
        estimate_before: The estimated retimed F_penalty of the plan's own path.
        estimate_after: That of the moved path (at most ``estimate_before``).
        evaluations: Moved candidate paths estimated.
        seconds: Wall time [s].
    """

    perturbation: PathPerturbation
    estimate_before: float
    estimate_after: float
    evaluations: int
    seconds: float

    @property
    def improved(self) -> bool:
        """A moved path was estimated lower than the plan's own."""
        return self.estimate_after < self.estimate_before


def refinement_kernels_cached() -> bool:
    """Whether numba's cache holds the estimate's compiled kernels.

    False: the first refinement compiles them (the search geometry's
    distance pass and the reachability pass: about 12 s on a 2-core VM, once),
    which the command line announces.
    """
    from planner.model import distance
    from planner.search.evaluator import kernels_cached
    from planner.task import time_optimal

    return kernels_cached([distance.pair_values_into, time_optimal.controllable_into])


class _Estimate:
    """Estimated retimed F_penalty and constraint violation of moved paths (module docstring)."""

    def __init__(
        self, problem: Problem, trajectory: Trajectory, terms: int, points: int, clearance: float
    ) -> None:
        self.problem = problem
        order = int(path_order(trajectory)[0])
        # T* on the grid; the indices and the clearance on a grid twice as fine,
        # whose even points are the grid's
        self.grid = np.linspace(0.0, 1.0, points)
        self.fine = np.linspace(0.0, 1.0, 2 * points - 1)
        q, q1, q2 = path_derivatives(trajectory, self.grid, order)
        self.path = (q[0], q1[0], q2[0])
        self.basis = sine_basis(self.grid, terms)
        self.fine_path = path_derivatives(trajectory, self.fine, order)[0][0]
        self.fine_basis = sine_basis(self.fine, terms)[0]
        self.bounds = pair_bounds(problem.search_collision)
        self.clearance = clearance
        # planar arms: RNEA's torques in closed form (to rounding), as the search's screen
        try:
            self.dynamics: TorqueModel = PlanarDynamics(problem.robot)
        except ValueError:
            self.dynamics = problem.dynamics
        w = problem.scenario.weights
        self.weights = (w.joint_distance, w.path_length, w.time)

    def __call__(self, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(B, K, n)`` coefficients -> ``(B,)`` estimated F_penalty and violation (0: within)."""
        robot = self.problem.robot
        q, q1, q2 = (base + phi @ c for base, phi in zip(self.path, self.basis, strict=True))
        duration = path_durations(
            self.problem, self.grid, q, q1, q2, DEFAULT_MARGIN, self.dynamics
        )
        q = self.fine_path + self.fine_basis @ c
        # the end effector from the same compiled pass as the distances (the search's)
        ee, dist, _ = self.bounds.distances(q, self.clearance)
        f_theta, f_traj = path_indices(q, to_plane_point(ee) if robot.planar else ee)
        w_theta, w_traj, w_time = self.weights
        penalty = w_theta * f_theta + w_traj * f_traj + w_time * duration
        least = dist.reshape(len(c), len(self.fine), -1).min(axis=2)
        short = np.maximum(self.clearance - least, 0.0).sum(axis=1)
        over = np.maximum(q - robot.upper_limits, 0.0) + np.maximum(robot.lower_limits - q, 0.0)
        violation = short + over.sum(axis=(1, 2)) + np.where(np.isfinite(duration), 0.0, 1.0)
        return penalty, violation


def refine_path(
    problem: Problem,
    trajectory: Trajectory,
    *,
    evaluations: int,
    seed: int,
    terms: int = DEFAULT_BASIS,
    grid_points: int = DEFAULT_GRID_POINTS,
    population: int = DEFAULT_POPULATION,
    step: float = 0.01,
    clearance: float = 1e-3,
) -> Refinement:
    """The moved path (module docstring) whose estimated retimed F_penalty is lowest.

    Args:
        problem: The built problem.
        trajectory: The plan's trajectory (batch of 1), at rest at both ends.
        evaluations: Moved candidate paths to estimate, at most: whole CMA-ES
            generations of ``population`` (at least one); the unmoved path
            is estimated besides, as the reference.
        seed: Seed of the CMA-ES run (the same seed, the same result).
        terms: K, sine terms per joint.
        grid_points: Grid points of the estimate (at least 10).
        population: CMA-ES population (at least 4).
        step: CMA-ES's initial step [rad] (> 0).
        clearance: Least clearance of the search geometry at the grid points [m] (>= 0).

    Returns:
        The best moved path and its estimate.

    Raises:
        ValueError: Bad arguments (before any work).
        ImportError: ``cma`` is not installed.
    """
    if trajectory.batch != 1:
        raise ValueError(f"refine_path takes one trajectory, not a batch of {trajectory.batch}")
    if population < 4 or evaluations < population:
        raise ValueError(
            f"need population >= 4 and evaluations >= population, got {population} and "
            f"{evaluations}"
        )
    if terms < 1 or grid_points < 10:
        raise ValueError(f"need terms >= 1 and grid_points >= 10, got {terms} and {grid_points}")
    if not (math.isfinite(step) and step > 0) or not (math.isfinite(clearance) and clearance >= 0):
        raise ValueError(f"need step > 0 and clearance >= 0, got {step} and {clearance}")
    try:
        import cma
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError(
            "path refinement needs the 'cma' package: pip install 'planner[baselines]'"
        ) from exc
    t0 = time.perf_counter()
    n = problem.robot.nq
    estimate = _Estimate(problem, trajectory, terms, grid_points, clearance)
    zero = np.zeros((1, terms, n))
    start, start_violation = estimate(zero)
    before = float(start[0]) if start_violation[0] == 0 else math.inf
    best, best_x = before, np.zeros(terms * n)
    used = 0  # moved candidates estimated (the unmoved path is the reference)
    # cma seeds numpy's global generator: keep the caller's state as it was
    state = np.random.get_state()
    try:
        options = {"popsize": population, "seed": int(seed) % (2**31 - 2) + 1, "verbose": -9}
        es = cma.CMAEvolutionStrategy(np.zeros(terms * n), step, options)
        worse = (before if math.isfinite(before) else float(start[0])) + 1.0
        while used + population <= evaluations:
            x = np.asarray(es.ask())
            penalty, violation = estimate(x.reshape(-1, terms, n))
            used += len(x)
            ok = (violation == 0) & np.isfinite(penalty)
            score = np.where(ok, penalty, worse + 1e3 * violation)
            es.tell(list(x), score.tolist())
            if ok.any():
                i = int(np.argmin(np.where(ok, penalty, np.inf)))
                if penalty[i] < best:
                    best, best_x = float(penalty[i]), x[i].copy()
    finally:
        np.random.set_state(state)
    return Refinement(
        perturbation=PathPerturbation(best_x.reshape(terms, n)),
        estimate_before=before,
        estimate_after=best,
        evaluations=used,
        seconds=time.perf_counter() - t0,
    )
