"""The search evaluator of the constraint-handling optimizers.

:class:`SearchEvaluator` answers, for a batch of chromosomes, both

* their exact :class:`~planner.task.objective.BatchEvaluation` at the scenario's
  sampling density (the same numbers as :func:`planner.task.objective.evaluate_batch`;
  it is a :class:`~planner.task.objective.CachedEvaluator`), and
* search values for feasibility-first selection: a *search violation* and a
  *search penalty*, of the chromosome after **time-scaling repair**.

Time-scaling repair.  Scaling every segment duration by s and every via
velocity by 1/s gives the same path in joint space, run s times slower (the
quartic/quintic segments are unique given their boundary conditions, and
scaled conditions are met by the scaled polynomials).  The samples fall on the
same path points, so collisions, f_theta and f_traj do not change, t_total
becomes s t_total and every torque becomes tau(s) = D / s^2 + G, with G the
gravity torque and D = tau - G the inertial part.  The smallest s with
|tau_i(s)| <= tau_i,max at every sample follows in closed form from one RNEA
pass and the gravity torques (:class:`~planner.planar.dynamics.PlanarDynamics`,
or a second RNEA pass for other arms): plans that are too fast are slowed just enough,
plans with torque to spare are sped up until a joint reaches its limit (within
the gene bounds).  The optimizer writes the repaired genes back (Lamarckian).

Search violation (0: the plan counts as feasible for selection), summed over
the samples:

* clearance margin: sum over samples and links of max(0, delta - d) [m], with
  d the clearance of the link to its nearest obstacle (closed form or Coal's,
  by backend: below) and delta = ``clearance_margin``;
* between samples: the sampled check sees nothing between two samples, and
  good plans pass within millimetres of obstacles at speed.  A link whose
  points move at most B between two samples (B from the joint increments and
  the chain lengths, as in :mod:`planner.model.certification`) keeps a clearance of
  at least (d_a + d_b - B) / 2 there.  Intervals where that bound falls below
  delta are cut into ``2 ** refine_levels`` pieces with new clearances;
  what remains below delta is a violation (computed lazily, for the
  individuals that could enter the population: :meth:`SearchEvaluator.refine`);
* joint-limit excess [rad]; torque excess after repair, relative to the limit;
  inf for an unreachable goal.

Search penalty: F_penalty of the repaired chromosome (inf where torques were
not computed), with the torques of Pinocchio's RNEA at every sample.

Two backends compute all of this (:mod:`planner.search.backend`: the
``PLANNER_BACKEND`` environment variable or :attr:`SearchSettings.backend`;
``auto`` takes ``planar`` where it applies):

* **general**, any arm the package accepts: the samples of
  :meth:`~planner.task.trajectory.Trajectory.sample`; one compiled pass
  (:mod:`planner.model.distance`: forward kinematics, the closed-form
  distance of every pair of shapes that has one - capsules and spheres
  against each other, a halfspace or a box - and a lower bound of the
  others, the least per (link, target) column and per link, and the gravity
  torques); Coal's distance for the pairs without a closed form whose bound
  is below delta, so every clearance below delta (each margin term, each
  penetration depth) is exact; contacts from Coal (a distance below
  ``-coal_band``, Coal's batched collision query
  ``computeCollisionsInParallel`` within ``coal_band`` of 0); torques from
  ``rneaInParallel``; each trajectory's sums (excess, margins, contacts,
  f_theta, f_traj) in one compiled pass (:mod:`planner.search.sums`, numpy's
  own sums to the bit); the between-sample check compiled, one pass per row
  (:func:`planner.search.between.between_violation`), with the reach of each
  joint over each column (:meth:`~planner.model.collision.CollisionModel.target_reach`).
  Measured on the paper's scenario (seed 0, the 322,000 samples of its 3,192
  full evaluations): 2.9 % of the samples have a pair within the bound;
  numpy for the bounds was several times slower than the whole planar run,
  a Coal ``security_margin`` query after an axis-aligned box test had to
  query 18 % of the samples.
* **planar**, its specialization for planar arms among circles whose links
  are the analytic capsules: one compiled pass
  (:func:`planner.planar.kernels.search_samples`) samples a batch and
  computes its kinematics, closed-form clearances (:mod:`planner.planar.clearance`,
  equal to Coal's to ~1e-6 m), closed-form gravity torques and sums; Coal
  decides the samples within ``coal_band`` of contact; the between-sample
  check is compiled (:func:`planner.planar.kernels.between_samples`).

For every arm, once RNEA has given the torques, one more compiled pass
(:func:`planner.planar.kernels.search_values_into`, shape-agnostic) does the
repair and computes every index and search value.  Both backends give the same
exact evaluation and search values (tests/test_backends.py: to 1e-9 where they
are defined the same way, penetration depths and between-sample sums to
1e-5 m) and the same default plan per seed; the general one takes about
three times as long.

Coarse screening (:meth:`SearchEvaluator.screen`) evaluates the same values on
a sub-grid (every ``samples_per_segment / coarse_samples_per_segment``-th
sample, no refinement, not cached; contact where a clearance is below 0): a
cheap predictor that lets the optimizer skip the full evaluation of children
that cannot win.  On the planar backend in one compiled pass with the
closed-form torques (:class:`~planner.planar.dynamics.PlanarDynamics`), on the
general one with Coal's distances and RNEA.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from planner.lazy import lazy_import
from planner.model.kinematics import planar_chain
from planner.model.robot import to_plane_point
from planner.parallel import parallel_kernels, run_parts
from planner.planar.dynamics import PlanarDynamics
from planner.search.backend import check_backend, select_backend
from planner.search.base import OptimizerResult, Progress, feasibility_first_order
from planner.task import smoothness
from planner.task.chromosome import Chromosome
from planner.task.objective import (
    CONTACT_VIOLATION,
    BatchEvaluation,
    CachedEvaluator,
    genes_trajectory,
    planar_clearance,
)
from planner.task.problem import Problem
from planner.task.scenario import GASpec
from planner.task.trajectory import Trajectory, TrajectorySamples

if TYPE_CHECKING:
    from planner.model import distance
    from planner.planar import kernels
    from planner.search import between, sums
else:
    distance = lazy_import("planner.model.distance")
    kernels = lazy_import("planner.planar.kernels")
    between = lazy_import("planner.search.between")
    sums = lazy_import("planner.search.sums")

__all__ = [
    "Finalized",
    "SearchBatch",
    "SearchEvaluator",
    "SearchSettings",
    "budget_plan",
    "finalize",
    "general_kernels_cached",
    "hall_of_fame",
    "polish",
    "repair_scale",
    "scale_genes",
    "time_scale_bounds",
]

#: Violation (in clearance margins) up to which :meth:`SearchEvaluator.refine` checks
#: between the samples of an infeasible plan too.
NEAR_FEASIBLE = 10.0
#: Relative tolerance of the repaired torque against its target (rounding).
_TORQUE_ROUNDING = 1e-9


@dataclass(frozen=True)
class SearchSettings:
    """How the search evaluates plans.

    Attributes:
        clearance_margin: delta, the clearance every sample and every
            between-sample bound must keep [m].
        torque_margin: Repair targets (1 - margin) x the torque limits.
        refine_levels: Bisections of an interval whose clearance bound is
            below delta.
        coarse_samples_per_segment: Density of :meth:`SearchEvaluator.screen`
            (a divisor of the scenario's density keeps its samples a subset).
        coal_band: Clearances within this distance of 0 go to Coal's collision
            query [m].
        repair: Apply the time-scaling repair.
        backend: ``"auto"``, ``"planar"`` or ``"general"``
            (:mod:`planner.search.backend`); the environment variable
            ``PLANNER_BACKEND``, when set, wins over it.
    """

    clearance_margin: float = 1e-3
    torque_margin: float = 1e-6
    refine_levels: int = 5
    coarse_samples_per_segment: int = 5
    coal_band: float = 1e-4
    repair: bool = True
    backend: str = "auto"

    def __post_init__(self) -> None:
        if not 0 <= self.clearance_margin < 0.1:
            raise ValueError(
                f"clearance_margin must lie in [0, 0.1) m, got {self.clearance_margin}"
            )
        if not 0 <= self.torque_margin < 0.5:
            raise ValueError(f"torque_margin must lie in [0, 0.5), got {self.torque_margin}")
        if self.refine_levels < 0:
            raise ValueError(f"refine_levels must be >= 0, got {self.refine_levels}")
        if self.coarse_samples_per_segment < 1:
            raise ValueError("coarse_samples_per_segment must be >= 1")
        if not self.coal_band > 0:
            raise ValueError(f"coal_band must be > 0, got {self.coal_band}")
        check_backend(self.backend, "SearchSettings.backend")


@dataclass(frozen=True, eq=False)
class SearchBatch:
    """Search values of a batch of B chromosomes.

    Attributes:
        genes: ``(B, size)`` the chromosomes after time-scaling repair.
        violation: ``(B,)`` search violation (0: feasible for selection).
        penalty: ``(B,)`` F_penalty after repair (inf where not computed).
        rows: ``(B,)`` rows of the evaluator's archive (None for screening).
    """

    genes: np.ndarray
    violation: np.ndarray
    penalty: np.ndarray
    rows: np.ndarray | None = None


def time_scale_bounds(problem: Problem, genes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Range of time scales s that keep scaled genes within the gene bounds.

    Durations T s and via velocities v / s must stay within their bounds.

    Returns:
        ``(B,)`` lower and upper s; lower > upper where the genes themselves
        are out of bounds and no scale helps.
    """
    ch = problem.chromosome
    g = np.asarray(genes, dtype=float)
    lo, hi = np.empty(len(g)), np.empty(len(g))
    velocity, duration = _scale_bounds_of(ch)
    kernels.time_scale_bounds_into(
        np.ascontiguousarray(g[:, ch.velocity_columns]),
        np.ascontiguousarray(g[:, ch.time_columns]),
        velocity,
        duration,
        lo,
        hi,
    )
    return lo, hi


def _scale_bounds_of(ch: Chromosome) -> tuple[tuple[float, float], tuple[float, float]]:
    """(via velocity, segment time) gene bounds as the kernels take them."""
    b = ch.bounds
    return (
        (float(b.via_velocity[0]), float(b.via_velocity[1])),
        (float(b.segment_time[0]), float(b.segment_time[1])),
    )


def repair_scale(
    problem: Problem,
    genes: np.ndarray,
    inertial: np.ndarray,
    gravity: np.ndarray,
    limits: np.ndarray,
) -> np.ndarray:
    """Time scale of each chromosome that puts its peak torque on the limits.

    Args:
        problem: The problem (gene bounds).
        genes: ``(B, size)`` chromosomes.
        inertial: ``(B, N, n)`` D = tau - G at the samples [N·m].
        gravity: ``(B, N, n)`` G at the samples [N·m].
        limits: ``(n,)`` torque targets [N·m].

    Returns:
        ``(B,)`` s within :func:`time_scale_bounds` (1 where those are empty):
        the smallest s with |D / s^2 + G| <= limits at every sample, clipped.
    """
    a = np.abs(inertial)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(a > 0, (limits - np.sign(inertial) * gravity) / a, np.inf)
    u_max = u.min(axis=(1, 2))
    with np.errstate(divide="ignore"):
        s = np.where(u_max > 0, 1.0 / np.sqrt(np.maximum(u_max, 0.0)), np.inf)
    lo, hi = time_scale_bounds(problem, genes)
    ok = lo <= hi
    return np.where(ok, np.clip(s, np.where(ok, lo, 1.0), np.where(ok, hi, 1.0)), 1.0)


def scale_genes(problem: Problem, genes: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Chromosomes with durations times s and via velocities divided by s."""
    ch = problem.chromosome
    out = np.array(genes, dtype=float, copy=True)
    out[:, ch.velocity_columns] /= s[:, None]
    out[:, ch.time_columns] *= s[:, None]
    return out


class SearchEvaluator(CachedEvaluator):
    """Exact evaluations plus search values (module docstring), with memory.

    Calling it returns exact :class:`BatchEvaluation` like its base class;
    :meth:`search` returns the search values as well, :meth:`screen` coarse
    search values, :meth:`refine` adds the between-sample check.

    Args:
        problem: The built problem.
        settings: Margins, densities, switches and the backend.
        analytic: False forces the general backend whatever the settings
            and ``PLANNER_BACKEND`` say.

    Attributes:
        backend: ``"planar"`` or ``"general"``, the one it runs
            (:func:`planner.search.backend.select_backend`).
        screened: Chromosomes passed to :meth:`screen`.
        refined: Individuals given the between-sample check.
    """

    def __init__(
        self, problem: Problem, settings: SearchSettings | None = None, analytic: bool = True
    ) -> None:
        super().__init__(problem)
        self.settings = settings or SearchSettings()
        self.backend = select_backend(problem, self.settings.backend) if analytic else "general"
        planar = self.backend == "planar"
        self.clearance = planar_clearance(problem) if planar else None
        self._bounds = None if planar else distance.pair_bounds(problem.search_collision)
        robot = problem.robot
        self._limits = robot.torque_limits
        self._target = robot.torque_limits * (1.0 - self.settings.torque_margin)
        # how far link points reach from each joint axis (the capsule chain for planar)
        collision = problem.search_collision
        self._rho = collision.link_reach()
        #: the same per (link, target) column with pairs (self-collision has its own
        #: reach), for the general backend's between-sample check
        self._target_rho = (
            None
            if self._bounds is None
            else collision.target_reach()[:, self._bounds.column_groups]
        )
        try:
            self._planar: PlanarDynamics | None = PlanarDynamics(robot)
        except ValueError:
            self._planar = None
        zero = np.zeros(robot.nq)
        self._body = self._planar.body if self._planar else (zero, zero, zero, zero, 0.0)
        #: joint speed limits [rad/s] with ``constraints.velocity_limits``, else None
        self._speed = velocity_limits_of(problem)
        #: the bound on |dτ_i/dt| [N·m/s] with ``constraints.max_torque_rate``, else None
        self._rate = problem.torque_rate_limits
        self._no_tau = np.empty((0, 0, robot.nq))
        ch = problem.chromosome
        self._velocities, self._durations = ch.velocity_columns, ch.time_columns
        w = problem.scenario.weights
        self._weights = (
            float(w.torque),
            float(w.joint_distance),
            float(w.path_length),
            float(w.time),
        )
        self._gene_bounds = _scale_bounds_of(ch)
        #: what the kernels' repair takes: gene bounds, torque limits, targets, rounding, switch
        self._repair_args = (
            self._gene_bounds,
            self._limits,
            self._target,
            _TORQUE_ROUNDING,
            self.settings.repair,
        )
        v, t = ch.velocity_columns, ch.time_columns
        self._columns = (v.start, v.stop, t.start, t.stop)
        # the between-sample check's cuts: 8 pieces, then the rest of 2 ** refine_levels
        pieces = 2**self.settings.refine_levels
        first = min(pieces, 8)
        self._levels = np.array([m for m in (first, pieces // first) if m >= 2], dtype=np.int64)
        #: the last batch's trajectories, samples and link clearances, for :meth:`refine`
        self._stash: tuple[int, Trajectory, np.ndarray, np.ndarray] | None = None
        k = problem.scenario.trajectory.samples_per_segment
        self.samples_per_segment = k
        self.coarse_samples_per_segment = min(k, self.settings.coarse_samples_per_segment)
        self.screened = 0
        self.refined = 0
        size = problem.chromosome.size
        self._x_genes = np.empty((0, size))
        self._x_violation = np.empty(0)
        self._x_penalty = np.empty(0)
        self._x_refined = np.empty(0, dtype=bool)
        self._x_ev: dict[str, np.ndarray] = {}
        self._pending: tuple[np.ndarray, np.ndarray, np.ndarray, BatchEvaluation] | None = None
        #: the last screen's genes (bytes -> row), trajectories and reachability
        self._screen_memo: tuple[dict[bytes, int], Trajectory, np.ndarray] | None = None

    # -- the archive of search values, aligned with the base class's --------------------

    def _append(self, genes: np.ndarray, ev: BatchEvaluation) -> None:
        assert self._pending is not None
        rg, rv, rp, rev = self._pending
        self._pending = None
        n, m = self.computed, len(genes)
        if n + m > len(self._x_violation):
            cap = max(2 * len(self._x_violation), n + m, 64)

            def grow(old: np.ndarray) -> np.ndarray:
                new = np.empty((cap,) + old.shape[1:], dtype=old.dtype)
                new[:n] = old[:n]
                return new

            self._x_genes = grow(self._x_genes)
            self._x_violation = grow(self._x_violation)
            self._x_penalty = grow(self._x_penalty)
            self._x_refined = grow(self._x_refined)
            for key, value in vars(rev).items():
                old = self._x_ev.get(key)
                if old is None:
                    old = np.empty((0,) + value.shape[1:], dtype=value.dtype)
                self._x_ev[key] = grow(old)
        self._x_genes[n : n + m] = rg
        self._x_violation[n : n + m] = rv
        self._x_penalty[n : n + m] = rp
        self._x_refined[n : n + m] = False
        for key, value in vars(rev).items():
            self._x_ev[key][n : n + m] = value
        super()._append(genes, ev)

    def search(self, genes: np.ndarray) -> SearchBatch:
        """Search values of ``(B, size)`` chromosomes (evaluated if new)."""
        rows = self.evaluate_rows(genes)
        return SearchBatch(
            genes=self._x_genes[rows],
            violation=self._x_violation[rows],
            penalty=self._x_penalty[rows],
            rows=rows,
        )

    def repaired_evaluation(self, rows: np.ndarray) -> BatchEvaluation:
        """Evaluation of the repaired chromosomes of archive ``rows``.

        Predicted from the samples of the unrepaired ones (the same path
        points): t_total and the torques rescaled, the rest unchanged.
        """
        return BatchEvaluation(**{k: v[rows] for k, v in self._x_ev.items()})

    def repaired_fitness(self, rows: np.ndarray) -> np.ndarray:
        """F_fit of the repaired chromosomes of archive ``rows``."""
        return self._x_ev["fitness"][rows]

    def search_archive(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Repaired genes, search violation, penalty and refined flag of every row."""
        n = self.computed
        return (
            self._x_genes[:n],
            self._x_violation[:n],
            self._x_penalty[:n],
            self._x_refined[:n],
        )

    # -- evaluation ------------------------------------------------------------------------

    def _trajectories(self, genes: np.ndarray, screen: bool) -> tuple[Trajectory, np.ndarray]:
        """:func:`genes_trajectory` of ``(B, size)`` genes, the last screen's where it had them.

        A screen keeps its batch's trajectories; any other pass whose genes
        all were in it (a full evaluation of the children the screen let
        through) takes theirs, since the goal map and the segments are per
        row (the same to the bit); else it computes its own.
        """
        g = np.ascontiguousarray(genes, dtype=float)
        if not screen and self._screen_memo is not None:
            keys, traj, reachable = self._screen_memo
            rows = [keys.get(row.tobytes(), -1) for row in g]
            if len(rows) and min(rows) >= 0:
                at = np.array(rows, dtype=np.intp)
                return traj.take(at), reachable[at]
        traj, reachable = genes_trajectory(self.problem, g)
        if screen:
            self._screen_memo = ({row.tobytes(): i for i, row in enumerate(g)}, traj, reachable)
        return traj, reachable

    def _pass(self, genes: np.ndarray, k: int, exact: bool, screen: bool = False) -> _Pass:
        """Sample, check and reduce ``(B, size)`` chromosomes at k intervals per segment.

        The planar backend takes one :func:`planner.planar.kernels.search_samples`
        pass (Coal decides the samples within ``coal_band`` of contact when
        ``exact``); the general one :meth:`_general_pass`.  ``screen``: the
        coarse screen's pass, whose trajectories later passes may take
        (:meth:`_trajectories`).
        """
        if self.clearance is None:
            return self._general_pass(genes, k, exact, screen)
        problem = self.problem
        robot = problem.robot
        traj, reachable = self._trajectories(genes, screen)
        durations = traj.durations
        b, n = len(genes), robot.nq
        shape = (b, durations.shape[1] * k + 1, n)
        t = np.empty(shape[:2])
        q, qd, qdd, gravity, link = (np.empty(shape) for _ in range(5))
        nearest = np.empty(shape[:2])
        sums = np.empty((b, kernels.ROW_SUMS))
        band = self.settings.coal_band if exact else 0.0
        run_parts(
            kernels.search_samples,
            (
                traj.coefficients,
                durations,
                k,
                planar_chain(robot),
                self.clearance.arrays,
                self._body,
                robot.lower_limits,
                robot.upper_limits,
                self.settings.clearance_margin,
                band,
                CONTACT_VIOLATION,
                t,
                q,
                qd,
                qdd,
                gravity,
                link,
                nearest,
                sums,
                self._no_tau,  # no torques: RNEA gives them
            ),
            b,
            parallel_kernels(problem.dynamics.num_threads),
        )
        count = sums[:, kernels.HIT].astype(int)
        if exact and sums[:, kernels.NEAR].any():  # near contact: Coal decides
            rows, cols = np.nonzero(np.abs(nearest) <= band)
            hit = problem.collision.collides(q[rows, cols])
            np.add.at(count, rows[hit], 1)
        excess = sums[:, kernels.EXCESS]
        touching = sums[:, kernels.TOUCHING] > 0
        graze = CONTACT_VIOLATION  # Coal's contact without analytic penetration
        contact = np.where(count > 0, np.where(touching, sums[:, kernels.DEPTH], graze), 0.0)
        search = excess + sums[:, kernels.MARGIN] + CONTACT_VIOLATION * count
        return _Pass(
            traj,
            TrajectorySamples(t=t, q=q, qd=qd, qdd=qdd),
            reachable,
            excess,
            sums[:, kernels.F_THETA],
            sums[:, kernels.F_TRAJ],
            count,
            search,
            excess + contact,
            gravity if self._planar is not None else None,
            link,
        )

    def _general_pass(self, genes: np.ndarray, k: int, exact: bool, screen: bool = False) -> _Pass:
        """:meth:`_pass` of the general backend: Pinocchio, Coal and the compiled distances.

        The samples of :meth:`Trajectory.sample`; the end effector and every
        (link, target) distance from one compiled pass, closed forms where the
        shapes have one, Coal's distances for the other pairs whose bound is
        below delta (:meth:`planner.model.distance.PairBounds.columns`), so
        every clearance below delta is exact.  Contacts, where ``exact``: a Coal
        distance below ``-coal_band``, and Coal's collision query
        (``computeCollisionsInParallel``) at the samples whose distance is
        within ``coal_band`` of 0; else (the screening) a Coal distance below
        0.  The gravity torques come from the same compiled pass (the closed
        form of :meth:`planner.model.distance.PairBounds.gravity`, Pinocchio's
        to rounding), the other torques from RNEA.
        """
        problem, robot = self.problem, self.problem.robot
        traj, reachable = self._trajectories(genes, screen)
        s = traj.sample(k)
        delta = self.settings.clearance_margin
        assert self._bounds is not None
        # (B, N, C): the (link, target) columns with pairs, for the between-sample check
        gravity = np.empty(s.q.shape)
        ee, columns, link, _ = self._bounds.columns(s.q, delta, gravity)
        band = self.settings.coal_band
        # the sums of every row in one compiled pass (numpy's own to the bit)
        nearest = np.empty(s.q.shape[:2])
        table = np.empty((len(genes), sums.SUMS))
        args = (
            s.q,
            np.ascontiguousarray(to_plane_point(ee)) if robot.planar else ee,
            link,
            robot.lower_limits,
            robot.upper_limits,
            delta,
            -band if exact else 0.0,
            band,
            CONTACT_VIOLATION,
            nearest,
            table,
        )
        sums.trajectory_sums_into(*args, 0, len(genes), 1)
        count = table[:, sums.COUNT].astype(np.int64)
        if exact and table[:, sums.NEAR].any():  # within the band about 0: Coal decides
            rows, cols = np.nonzero(np.abs(nearest) <= band)
            hit = problem.search_collision.collides(s.q[rows, cols])
            np.add.at(count, rows[hit], 1)
        excess = table[:, sums.EXCESS]
        graze = CONTACT_VIOLATION  # Coal's contact without a negative distance
        touching = table[:, sums.TOUCHING] > 0
        contact = np.where(count > 0, np.where(touching, table[:, sums.DEPTH], graze), 0.0)
        return _Pass(
            traj,
            s,
            reachable,
            excess,
            table[:, sums.F_THETA],
            table[:, sums.F_TRAJ],
            count,
            excess + table[:, sums.MARGIN] + CONTACT_VIOLATION * count,
            excess + contact,
            gravity,
            link,
            columns,
        )

    def _search_values(
        self, genes: np.ndarray, p: _Pass, need: np.ndarray
    ) -> tuple[
        np.ndarray, np.ndarray, np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray] | None
    ]:
        """Torques of rows ``need`` of a pass, their repair, every index and search value.

        The torques are RNEA's, the gravity torques the pass's (closed form),
        or RNEA's where it has none.

        Returns:
            ``(SEARCH_VALUES, B)`` table, ``(B, n)`` peak |tau| before and after
            the repair, ``(B, size)`` repaired genes
            (:func:`planner.planar.kernels.search_values_into`), and with
            ``constraints.velocity_limits`` the ``(B,)`` velocity excess before
            and after the repair [rad/s] (:func:`_speed_values`), else None.
        """
        dyn = self.problem.dynamics
        s = p.samples
        b, n = len(genes), s.q.shape[-1]
        rows = np.flatnonzero(need)
        tau_at = np.zeros(b, dtype=np.int64)
        tau_at[rows] = np.arange(len(rows))
        q = s.q[rows]
        tau = np.ascontiguousarray(dyn.torques(q, s.qd[rows], s.qdd[rows]))
        if p.gravity is not None:
            gravity, gravity_at = p.gravity, np.arange(b)
        else:
            zero = np.zeros_like(q)
            gravity, gravity_at = np.ascontiguousarray(dyn.torques(q, zero, zero)), tau_at
        table = np.empty((kernels.SEARCH_VALUES, b))
        max_abs, max_abs_r, scaled = np.empty((b, n)), np.empty((b, n)), np.empty_like(genes)
        raw_speed = None
        if self._speed is None:
            floor = np.zeros(b)
        else:  # the slowest time scale that keeps every sampled speed within its limit
            floor, raw_speed = np.empty(b), np.empty(b)
            sums.speed_sums_into(s.qd, self._speed, np.ones(b), floor, raw_speed)
            floor *= _SPEED_ROUNDING
        rates = None
        if self._rate is not None and rows.size:  # and every sampled torque rate
            rates = _rate_parts(dyn, p.traj, s, rows)
            floor[rows] = np.maximum(floor[rows], rate_floor(*rates, self._rate))
        kernels.search_values_into(
            np.ascontiguousarray(p.search),
            np.ascontiguousarray(p.fit),
            need,
            np.ascontiguousarray(p.f_theta),
            np.ascontiguousarray(p.f_traj),
            p.reachable,
            p.traj.durations,
            tau,
            tau_at,
            gravity,
            gravity_at,
            genes,
            self._columns,
            *self._repair_args,
            floor,
            self._weights,
            table,
            max_abs,
            max_abs_r,
            scaled,
        )
        speeding = None
        if self._speed is not None and raw_speed is not None:
            speeding = _speed_values(
                self._speed, table, s.qd, raw_speed, genes, scaled, self._durations
            )
        if rates is not None and self._rate is not None:
            _rate_values(table, rates, rows, self._rate, genes, scaled, self._durations)
        return table, max_abs, max_abs_r, scaled, speeding

    def _evaluate_new(self, genes: np.ndarray) -> BatchEvaluation:
        p = self._pass(genes, self.samples_per_segment, exact=True)
        reachable = p.reachable
        free = p.contacts == 0
        within = p.excess == 0
        # torques (and the repair) for every plan within the position limits
        table, max_abs, max_abs_r, scaled, speeding = self._search_values(
            genes, p, reachable & free & within
        )
        within_r = within
        if speeding is not None:  # as objective.indices: speeding zeroes the fitness
            raw, repaired_excess = speeding
            within = within & (raw == 0)
            within_r = within_r & (repaired_excess == 0)
        ev = BatchEvaluation(
            t_total=table[kernels.EV_T_TOTAL],
            f_theta=table[kernels.EV_F_THETA],
            f_traj=table[kernels.EV_F_TRAJ],
            f_torque=table[kernels.EV_F_TORQUE],
            penalty=table[kernels.EV_PENALTY],
            fitness=table[kernels.EV_FITNESS],
            collision_free=free & reachable,
            reachable=reachable,
            within_joint_limits=within & reachable,
            max_abs_torque=max_abs,
            violation=table[kernels.EV_VIOLATION],
        )
        # the repaired chromosome's evaluation, predicted from the same samples
        repaired = BatchEvaluation(
            t_total=table[kernels.R_T_TOTAL],
            f_theta=ev.f_theta,
            f_traj=ev.f_traj,
            f_torque=table[kernels.R_F_TORQUE],
            penalty=table[kernels.R_PENALTY],
            fitness=table[kernels.R_FITNESS],
            collision_free=ev.collision_free,
            reachable=reachable,
            within_joint_limits=within_r & reachable,
            max_abs_torque=max_abs_r,
            violation=ev.violation,
        )
        self._pending = (
            scaled,
            table[kernels.S_VIOLATION],
            table[kernels.S_PENALTY],
            repaired,
        )
        if p.link is not None:
            clear = p.columns if p.columns is not None else p.link
            self._stash = (self.computed, p.traj, p.samples.q, clear)
        return ev

    def screen(self, genes: np.ndarray) -> SearchBatch:
        """Coarse search values (sub-grid, no Coal, no refinement, not cached).

        The genes returned are the given ones (not repaired).
        """
        g = np.asarray(genes, dtype=float)
        self.screened += len(g)
        if self.clearance is not None and self._planar is not None:  # one compiled pass
            problem, robot = self.problem, self.problem.robot
            traj, reachable = self._trajectories(g, screen=True)
            violation, penalty = np.empty(len(g)), np.empty(len(g))
            args = (
                traj.coefficients,
                traj.durations,
                self.coarse_samples_per_segment,
                reachable,
                planar_chain(robot),
                self.clearance.arrays,
                self._body,
                robot.lower_limits,
                robot.upper_limits,
                self.settings.clearance_margin,
                CONTACT_VIOLATION,
                g[:, self._velocities],
                g[:, self._durations],
                *self._repair_args,
                self._weights,
                violation,
                penalty,
            )
            run_parts(
                kernels.screen_into, args, len(g), parallel_kernels(problem.dynamics.num_threads)
            )
            return SearchBatch(genes=g, violation=violation, penalty=penalty)
        p = self._pass(g, self.coarse_samples_per_segment, exact=False, screen=True)
        # torques only for plans clean at the samples (margins too), as in the compiled screen
        table, _, _, _, _ = self._search_values(g, p, p.reachable & (p.search == 0))
        return SearchBatch(
            genes=g, violation=table[kernels.S_VIOLATION], penalty=table[kernels.S_PENALTY]
        )

    # -- between samples ---------------------------------------------------------------------

    def refine(self, rows: np.ndarray) -> np.ndarray:
        """Add the between-sample clearance check to archive ``rows``.

        Rows not yet refined whose samples are all free of contact and whose
        violation is at most ``NEAR_FEASIBLE`` margins are computed, feasible
        or not (a plan that misses the margin at one sample by a hair may pass
        through an obstacle between two others); the others are left as they
        are (their violation already ranks them).

        Returns:
            ``(len(rows),)`` updated search violations.
        """
        rows = np.asarray(rows, dtype=int)
        near = self._x_violation[rows] <= NEAR_FEASIBLE * self.settings.clearance_margin
        free = self._x_ev["collision_free"][rows] & near
        todo = np.unique(rows[~self._x_refined[rows] & free])
        if todo.size and self.settings.refine_levels > 0:
            between = (
                self._between_samples if self.clearance is not None else self._between_general
            )
            self._x_violation[todo] += between(todo)
            self.refined += todo.size
        self._x_refined[rows] = True
        return self._x_violation[rows].copy()

    def _between_samples(self, rows: np.ndarray) -> np.ndarray:
        """Violation of the clearance margin between the samples of archive ``rows`` [m].

        See :func:`planner.planar.kernels.between_samples`: intervals whose bound
        is below delta are cut into 8 pieces, then the pieces still below it
        into ``2 ** refine_levels / 8`` more (``2 ** refine_levels`` in all).
        """
        assert self.clearance is not None
        k = self.samples_per_segment
        coefficients, durations, q, link, at = self._samples_of(rows)
        coefficients, durations, q, link = coefficients[at], durations[at], q[at], link[at]
        out = np.zeros(len(rows))
        args = (
            np.ascontiguousarray(coefficients),
            np.ascontiguousarray(durations),
            k,
            np.ascontiguousarray(q),
            np.ascontiguousarray(link),
            self._rho,
            planar_chain(self.problem.robot),
            self.clearance.arrays,
            self.settings.clearance_margin,
            self._levels,
            out,
        )
        threads = parallel_kernels(self.problem.dynamics.num_threads)
        run_parts(kernels.between_samples, args, len(rows), threads)
        return out

    def _samples_of(self, rows: np.ndarray) -> tuple[np.ndarray, ...]:
        """Coefficients, durations, samples and link clearances holding archive ``rows``.

        The last batch's if they are its rows, else sampled again; and where
        in them each row is.
        """
        if self._stash is not None:
            base, traj, sq, sl = self._stash
            local = rows - base
            if local.min() >= 0 and local.max() < len(sq):
                return traj.coefficients, traj.durations, sq, sl, local
        p = self._pass(self._genes[rows], self.samples_per_segment, exact=False)
        assert p.link is not None
        clear = p.columns if p.columns is not None else p.link
        return p.traj.coefficients, p.traj.durations, p.samples.q, clear, np.arange(len(rows))

    def _between_general(self, rows: np.ndarray) -> np.ndarray:
        """:meth:`_between_samples` of the general backend [m].

        The same cuts and sums (:func:`planner.search.between.between_violation`),
        per (link, target) column, one compiled pass per row (level by level
        for the rows whose cuts need Coal), with the column clearances of
        :meth:`planner.model.distance.PairBounds.columns` at the samples and at
        the cuts: exact below delta (closed forms, or Coal's), elsewhere the
        closed form or a lower bound of at least delta.
        """
        assert self._bounds is not None and self._target_rho is not None
        coefficients, durations, q, cols, at = self._samples_of(rows)
        return between.between_violation(
            self._bounds,
            coefficients,
            durations,
            self.samples_per_segment,
            q,
            cols,
            self._target_rho,
            self.settings.clearance_margin,
            self._levels,
            self.problem.dynamics.num_threads,
            rows=at,
        )


@dataclass(frozen=True, eq=False)
class _Pass:
    """What one sampling pass of :class:`SearchEvaluator` found, per chromosome ``(B,)``.

    Attributes:
        traj: The trajectories (unreachable goals replaced by the start).
        samples: Their samples.
        reachable: Goal reachable.
        excess: Joint-limit excess [rad].
        f_theta: Joint travel [rad]; f_traj: path length [m].
        contacts: Samples in contact.
        search: Search violation before torques (margins, contacts, excess).
        fit: :attr:`BatchEvaluation.violation` (for reachable rows).
        gravity: ``(B, N, n)`` gravity torques, or None (RNEA computes them).
        link: ``(B, N, n)`` link clearances [m]: analytic (planar backend), or
            Coal's below delta and lower bounds of at least delta elsewhere
            (general backend).
        columns: General backend: ``(B, N, n * T)`` the same per (link,
            target) (:meth:`planner.model.collision.CollisionModel.distances`),
            for the between-sample check; None on the planar backend.
    """

    traj: Trajectory
    samples: TrajectorySamples
    reachable: np.ndarray
    excess: np.ndarray
    f_theta: np.ndarray
    f_traj: np.ndarray
    contacts: np.ndarray
    search: np.ndarray
    fit: np.ndarray
    gravity: np.ndarray | None
    link: np.ndarray | None
    columns: np.ndarray | None = None


#: The velocity floor of the repair sits this far above the peak speed ratio.
_SPEED_ROUNDING = 1.0 + 1e-9


def velocity_limits_of(problem: Problem) -> np.ndarray | None:
    """``(n,)`` URDF velocity limits [rad/s] when the scenario constrains them, else None."""
    if not problem.scenario.constraints.velocity_limits:
        return None
    return np.asarray(problem.robot.velocity_limits, dtype=float)


def _chosen_scale(genes: np.ndarray, scaled: np.ndarray, times: slice) -> np.ndarray:
    """``(B,)`` the time scale s of each row's repair: a repaired duration over its own."""
    return scaled[:, times.start] / genes[:, times.start]


def _speed_values(
    limits: np.ndarray,
    table: np.ndarray,
    qd: np.ndarray,
    raw: np.ndarray,
    genes: np.ndarray,
    scaled: np.ndarray,
    times: slice,
) -> tuple[np.ndarray, np.ndarray]:
    """Add the joint-velocity limits to a :func:`~planner.planar.kernels.search_values_into` table.

    A time scale s divides every sampled joint speed by s.  The exact
    evaluation's excess (:func:`planner.task.objective.velocity_excess` at
    s = 1) zeroes its fitness and adds to its violation, as
    :func:`planner.task.objective.indices` does; the repaired chromosome's (s
    from the repair, whose velocity floor keeps it at or above the peak speed
    ratio where the gene bounds allow) zeroes the repaired fitness and adds to
    the search violation.

    Args:
        limits: ``(n,)`` joint speed limits [rad/s].
        table: The table, updated in place.
        qd: ``(B, N, n)`` sampled joint velocities at s = 1 [rad/s].
        raw: ``(B,)`` their excess (:func:`planner.search.sums.speed_sums_into`).
        genes, scaled: ``(B, size)`` the chromosomes and their repaired form.
        times: The duration columns.

    Returns:
        ``(B,)`` velocity excess [rad/s] at s = 1 and after the repair.
    """
    s = _chosen_scale(genes, scaled, times)
    ex_rep = np.empty(len(s))
    sums.speed_sums_into(qd, limits, s, np.empty(len(s)), ex_rep)
    table[kernels.EV_VIOLATION] += raw
    table[kernels.EV_FITNESS] = np.where(raw > 0, 0.0, table[kernels.EV_FITNESS])
    table[kernels.R_FITNESS] = np.where(ex_rep > 0, 0.0, table[kernels.R_FITNESS])
    table[kernels.S_VIOLATION] += ex_rep
    return raw, ex_rep


def _rate_parts(
    dyn: Any, traj: Trajectory, s: TrajectorySamples, rows: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Inertial and gravity parts of dτ/dt [N·m/s] at the samples of ``rows``.

    ``(R, N + S - 1, n)``: the samples, then both sides of each inner knot
    (:func:`planner.task.smoothness.sample_states`).

    A time scale s turns them into inertial / s³ + gravity / s
    (:meth:`planner.model.dynamics.Dynamics.torque_rate_parts`).
    """
    k = (s.q.shape[1] - 1) // traj.durations.shape[1]
    states = smoothness.sample_states(traj.take(rows), k, s.take(rows))
    rate, gravity = dyn.torque_rate_parts(*states)
    return rate - gravity, gravity


def rate_floor(inertial: np.ndarray, gravity: np.ndarray, bound: np.ndarray) -> np.ndarray:
    """``(R,)`` a time scale at and above which every sampled |dτ_i/dt| keeps its bound.

    At scale s a sample's rate is inertial / s³ + gravity / s, at most
    a / s³ + g / s in units of the bound (a = |inertial| / bound, g =
    |gravity| / bound), which falls with s: the scale is the largest over
    the samples and joints of the one positive root of s³ - g s² - a = 0
    (Cardano's formula, then two Newton steps), :data:`_SPEED_ROUNDING`
    above; 0 where every rate is 0.

    Args:
        inertial, gravity: ``(R, N, n)`` the parts at s = 1 [N·m/s].
        bound: ``(n,)`` the bound [N·m/s].
    """
    rows = len(inertial)
    a = (np.abs(inertial) / bound).reshape(rows, -1)
    g = (np.abs(gravity) / bound).reshape(rows, -1)
    # each root lies in [max(a^(1/3), g), max((2 a)^(1/3), 2 g)]: only the samples whose
    # upper end passes the row's largest lower end can hold the row's largest root
    low = np.maximum(np.cbrt(a.max(axis=1)), g.max(axis=1))[:, None]  # (rows, 1)
    row, col = np.nonzero((2.0 * a >= low**3) | (2.0 * g >= low))
    a, g = a[row, col], g[row, col]
    # s = y + g / 3: y³ + p y + c = 0, p = -g² / 3, c = -(2 g³ / 27 + a), one real root
    half = g**3 / 27.0 + a / 2.0  # -c / 2 >= 0
    root = np.sqrt(np.maximum(half**2 - g**6 / 729.0, 0.0))
    s = np.cbrt(half + root) + np.cbrt(half - root) + g / 3.0
    for _ in range(2):  # Newton on s³ - g s² - a, convex beyond its root
        slope = s * (3.0 * s - 2.0 * g)
        safe = slope > 0.0
        s = np.where(safe, s - (s**3 - g * s**2 - a) / np.where(safe, slope, 1.0), s)
    out = np.zeros(rows)
    if row.size:  # np.nonzero lists the rows in order: the largest root of each run
        first = np.flatnonzero(np.diff(row, prepend=-1))
        out[row[first]] = np.maximum.reduceat(s, first)
    return out * _SPEED_ROUNDING


def _rate_values(
    table: np.ndarray,
    rates: tuple[np.ndarray, np.ndarray],
    rows: np.ndarray,
    bound: np.ndarray,
    genes: np.ndarray,
    scaled: np.ndarray,
    times: slice,
) -> None:
    """Add ``constraints.max_torque_rate`` to a search-values table, as :func:`_speed_values`.

    The exact evaluation's violation (s = 1: the sum of max(0, |dτ_i/dt| /
    bound_i - 1) over the samples, :func:`planner.task.smoothness.sampled_rate_violation`
    of the paper's C² polynomials, which have no torque steps) zeroes its
    fitness and adds to its violation; the repaired chromosome's (rates
    inertial / s³ + gravity / s at its scale s, whose floor keeps them within
    the bound where the gene bounds allow) zeroes the repaired fitness and
    adds to the search violation.
    """
    inertial, gravity = rates
    s = _chosen_scale(genes, scaled, times)[rows, None, None]
    raw = np.maximum(np.abs(inertial + gravity) / bound - 1.0, 0.0).sum(axis=(1, 2))
    rep = np.maximum(np.abs(inertial / s**3 + gravity / s) / bound - 1.0, 0.0).sum(axis=(1, 2))
    table[kernels.EV_VIOLATION, rows] += raw
    table[kernels.EV_FITNESS, rows] = np.where(raw > 0, 0.0, table[kernels.EV_FITNESS, rows])
    table[kernels.R_FITNESS, rows] = np.where(rep > 0, 0.0, table[kernels.R_FITNESS, rows])
    table[kernels.S_VIOLATION, rows] += rep


def general_kernels_cached(problem: Problem) -> bool:
    """Whether numba's cache holds the general backend's kernels for ``problem``.

    False: the next plan compiles them (on this 2-core VM about 15 s for the
    distance pass, 25 s for the between-sample check's one-pass kernel, which
    inlines the distance code again, and 10 s for a spatial arm's goal map),
    which the command line announces.  The kernels of the planar backend and the
    search's shared ones are :func:`planner.planar.kernels.cached`'s.  True
    when that cannot be told, and for a problem the planar backend serves.
    """
    if select_backend(problem) == "planar":
        return True
    from planner.model import spatial_ik_kernels

    used: list[Any] = [
        distance.pair_values_into,
        between.between_rows_into,
        between.interval_flags_into,
        between.cuts_into,
        between.level_into,
        between.leftover_into,
        sums.trajectory_sums_into,
        sums.speed_sums_into,
    ]
    if problem.spatial:
        used.append(spatial_ik_kernels.ik_rows)
    return kernels_cached(used)


def kernels_cached(used: list[Any]) -> bool:
    """Whether numba's cache holds every one of these compiled kernels (True if it cannot tell)."""
    try:
        return all(os.path.exists(_cache_index(k)) for k in used)
    except AttributeError:  # pragma: no cover - another numba's private layout
        return True


def _cache_index(kernel: Any) -> str:
    """The path of a numba kernel's cache index (numba's private layout)."""
    return str(kernel._cache._cache_file._index_path)


def budget_plan(problem: Problem, spec: GASpec, hall_of_fame: int) -> tuple[int, int]:
    """Generations of search (the first population included) and plans to polish.

    The polish (:func:`finalize`) takes the last generation's share of the
    budget when there are at least 20 generations and one plan fits in it
    (``verify_factor + 1`` evaluations per plan).
    """
    per_plan = problem.scenario.trajectory.verify_factor + 1
    polish_count = min(hall_of_fame, spec.population // per_plan)
    if spec.generations >= 20 and polish_count >= 1:
        return spec.generations - 1, polish_count
    return spec.generations, 0


#: Relative margin below the torque limits of the dense time-scale polish.
DENSE_TORQUE_MARGIN = 1e-6


def hall_of_fame(evaluator: SearchEvaluator, size: int) -> np.ndarray:
    """Archive rows of the best distinct individuals, best first.

    Ranked by the search values (feasibility first); the between-sample check
    is completed for every row before it can enter.  When no row is feasible
    for the search, the rows feasible at the samples (F_fit > 0) are offered
    (the dense verification is the judge), else the least violating row alone.
    """
    while True:
        genes, violation, penalty, refined = evaluator.search_archive()
        order = feasibility_first_order(violation, penalty)
        top = _distinct(genes, order, size)
        todo = top[~refined[top]]
        if todo.size == 0:
            break
        evaluator.refine(todo)
    good = top[violation[top] == 0]
    if good.size:
        return good
    fitness = evaluator.repaired_evaluation(order).fitness
    sample_feasible = _distinct(genes, order[fitness > 0], size)
    return sample_feasible if sample_feasible.size else top[:1]


def _distinct(genes: np.ndarray, order: np.ndarray, size: int) -> np.ndarray:
    """The first ``size`` rows of ``order`` whose genes differ (beyond rounding)."""
    out: list[int] = []
    keys: set[bytes] = set()
    for r in order:
        key = np.round(genes[r], 9).tobytes()
        if key not in keys:
            keys.add(key)
            out.append(int(r))
            if len(out) == size:
                break
    return np.array(out, dtype=int)


def polish(evaluator: SearchEvaluator, genes: np.ndarray) -> np.ndarray:
    """Time-scale repair at the verification density.

    The search puts peak torques on the limits at its own samples; between
    them they can exceed the limits slightly.  Rescaled with the torques at
    ``verify_factor`` times the density (the samples :func:`planner.verify`
    checks), the plans keep every joint within (1 - DENSE_TORQUE_MARGIN) of
    its limit there, and of its speed limit and torque-rate bound
    (:func:`rate_floor`, both sides of each via point) where the scenario sets
    them.  Collisions are untouched: the path is the same.

    Args:
        evaluator: The search evaluator (problem, settings).
        genes: ``(B, size)`` plans.

    Returns:
        ``(B, size)`` rescaled plans (never faster than before).
    """
    problem = evaluator.problem
    g = problem.chromosome.check(genes)
    sc = problem.scenario.trajectory
    k = sc.samples_per_segment * sc.verify_factor
    traj, reachable = genes_trajectory(problem, g)
    s = traj.sample(k)
    dyn = problem.dynamics
    zero = np.zeros_like(s.q)
    tau = dyn.torques(s.q, s.qd, s.qdd)
    gravity = dyn.torques(s.q, zero, zero)
    limits = problem.robot.torque_limits * (1.0 - DENSE_TORQUE_MARGIN)
    scale = repair_scale(problem, g, tau - gravity, gravity, limits)
    scale = np.where(reachable, np.maximum(scale, 1.0), 1.0)
    speed = velocity_limits_of(problem)
    if speed is not None:  # and no joint faster than its limit at the dense samples
        peak = (np.abs(s.qd) / speed).max(axis=(1, 2)) * (1.0 + DENSE_TORQUE_MARGIN)
        scale = np.where(reachable, np.maximum(scale, peak), scale)
    bound = problem.torque_rate_limits
    rows = np.flatnonzero(reachable)
    if bound is not None and rows.size:  # and every dense torque rate within its bound
        floor = rate_floor(*_rate_parts(dyn, traj, s, rows), bound * (1.0 - DENSE_TORQUE_MARGIN))
        scale[rows] = np.maximum(scale[rows], floor)
    return scale_genes(problem, g, scale)


@dataclass(frozen=True, eq=False)
class Finalized:
    """The hall of fame after the polish.

    Attributes:
        candidates: ``(K, size)`` best first.
        fitness: ``(K,)`` their F_fit.
        best: Exact or predicted evaluation of the first (one row).
        evaluations: Budget spent by the polish (chromosome evaluations).
        polished: How many candidates were polished.
    """

    candidates: np.ndarray
    fitness: np.ndarray
    best: BatchEvaluation
    evaluations: int
    polished: int

    def result(
        self, track: Progress, used: int, evaluator: SearchEvaluator, name: str
    ) -> OptimizerResult:
        """The optimizer's result, after ``used`` evaluations before the polish.

        The polish is the last generation's share of the budget: its
        evaluations are added and recorded as a last history entry.
        """
        if self.polished:
            used += self.evaluations
            track.record(used, self.best, self.fitness[: self.polished])
        best = self.best
        return OptimizerResult(
            genes=self.candidates[0].copy(),
            fitness=float(self.fitness[0]),
            candidates=self.candidates,
            candidate_fitness=self.fitness,
            history=tuple(track.history),
            evaluations=used,
            unique_evaluations=evaluator.computed,
            optimizer=name,
            violation=float(best.violation[0]) if not best.fitness[0] > 0 else 0.0,
        )


def finalize(evaluator: SearchEvaluator, size: int, polish_count: int) -> Finalized:
    """Hall of fame, the first ``polish_count`` of it polished and evaluated exactly.

    The polish of one plan costs ``verify_factor`` evaluations' worth of
    torques plus one exact evaluation: ``verify_factor + 1`` from the budget.
    """
    rows = hall_of_fame(evaluator, size)
    genes, _, _, _ = evaluator.search_archive()
    genes = genes[rows].copy()
    predicted = evaluator.repaired_evaluation(rows)
    # polishing changes the timing only: feasibility at the samples is kept
    feasible = predicted.fitness > 0
    n = int(min(polish_count, feasible.sum())) if feasible[0] else 0
    if n == 0:
        return Finalized(genes, predicted.fitness.copy(), predicted.take(np.array([0])), 0, 0)
    polished = polish(evaluator, genes[:n])
    exact = evaluator(polished)
    spent = n * (evaluator.problem.scenario.trajectory.verify_factor + 1)
    order = np.argsort(-exact.fitness, kind="stable")
    head, head_ev = polished[order], exact.take(order)
    candidates = np.concatenate([head, genes[n:]])
    fitness = np.concatenate([head_ev.fitness, predicted.fitness[n:]])
    return Finalized(candidates, fitness, head_ev.take(np.array([0])), spent, n)
