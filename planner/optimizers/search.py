"""The search evaluator of the constraint-handling optimizers.

:class:`SearchEvaluator` answers, for a batch of chromosomes, both

* their exact :class:`~planner.objective.BatchEvaluation` at the scenario's
  sampling density (the same numbers as :func:`planner.objective.evaluate_batch`;
  it is a :class:`~planner.objective.CachedEvaluator`), and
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
pass and the gravity torques (:class:`PlanarGravity`, or a second RNEA pass
for other arms): plans that are too fast are slowed just enough,
plans with torque to spare are sped up until a joint reaches its limit (within
the gene bounds).  The optimizer writes the repaired genes back (Lamarckian).

Search violation (0: the plan counts as feasible for selection), summed over
the samples:

* clearance margin: sum over samples and links of max(0, delta - d) [m], with
  d the analytic clearance of the link to its nearest obstacle
  (:mod:`planner.clearance`) and delta = ``clearance_margin``;
* between samples: the sampled check sees nothing between two samples, and
  good plans pass within millimetres of obstacles at speed.  A link whose
  points move at most B between two samples (B from the joint increments and
  the chain lengths, as in :mod:`planner.certification`) keeps a clearance of
  at least (d_a + d_b - B) / 2 there.  Intervals where that bound falls below
  delta are cut into ``2 ** refine_levels`` pieces with analytic clearances;
  what remains below delta is a violation (computed lazily, for the
  individuals that could enter the population: :meth:`SearchEvaluator.refine`);
* joint-limit excess [rad]; torque excess after repair, relative to the limit;
  inf for an unreachable goal.

Search penalty: F_penalty of the repaired chromosome (inf where torques were
not computed).  Contacts are decided exactly as by Coal: for planar arms the
analytic clearances decide samples farther than ``coal_band`` from contact
(they agree with Coal to ~1e-6 m) and Coal decides the others; other arms go
to Coal with the bounding-box broad phase.

Coarse screening (:meth:`SearchEvaluator.screen`) evaluates the same values on
a sub-grid (every ``samples_per_segment / coarse_samples_per_segment``-th
sample, no Coal, no refinement, not cached): a cheap predictor that lets the
optimizer skip the full evaluation of children that cannot win.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..certification import chain_reach
from ..kinematics import _planar_chain, point_positions_xy
from ..objective import (
    CONTACT_VIOLATION,
    UNKNOWN_DEPTH_VIOLATION,
    BatchEvaluation,
    CachedEvaluator,
    indices,
    planar_clearance,
    sample_genes,
)
from ..problem import Problem
from ..robot import Robot
from ..scenario import GASpec
from ..trajectory import Trajectory
from .base import OptimizerResult, Progress, feasibility_first_order

__all__ = [
    "Finalized",
    "SearchBatch",
    "SearchEvaluator",
    "SearchSettings",
    "budget_plan",
    "finalize",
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
        coal_band: Analytic clearances within this distance of 0 go to Coal [m].
        repair: Apply the time-scaling repair.
    """

    clearance_margin: float = 1e-3
    torque_margin: float = 1e-6
    refine_levels: int = 5
    coarse_samples_per_segment: int = 5
    coal_band: float = 1e-4
    repair: bool = True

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
    mn = ch.n_via * ch.n_joints
    b = ch.bounds
    v = genes[:, mn : 2 * mn]
    T = genes[:, 2 * mn : 2 * mn + ch.n_via + 1]
    lo = (b.segment_time[0] / T).max(axis=1)
    hi = (b.segment_time[1] / T).min(axis=1)
    vlo, vhi = b.via_velocity
    with np.errstate(divide="ignore", invalid="ignore"):
        pos, neg = v > 0, v < 0
        # v > 0: v / s <= vhi  ->  s >= v / vhi;   v / s >= vlo (vlo > 0)  ->  s <= v / vlo
        lo = np.maximum(lo, np.where(pos, np.where(vhi > 0, v / vhi, np.inf), 0.0).max(axis=1))
        hi = np.minimum(hi, np.where(pos & (vlo > 0), v / vlo, np.inf).min(axis=1))
        # v < 0: v / s >= vlo  ->  s >= v / vlo;   v / s <= vhi (vhi < 0)  ->  s <= v / vhi
        lo = np.maximum(lo, np.where(neg, np.where(vlo < 0, v / vlo, np.inf), 0.0).max(axis=1))
        hi = np.minimum(hi, np.where(neg & (vhi < 0), v / vhi, np.inf).min(axis=1))
        zero = (v == 0) & ((vlo > 0) | (vhi < 0))
    lo = np.where(zero.any(axis=1), np.inf, lo)
    return lo, hi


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
    mn = ch.n_via * ch.n_joints
    out = np.array(genes, dtype=float, copy=True)
    out[:, mn : 2 * mn] /= s[:, None]
    out[:, 2 * mn : 2 * mn + ch.n_via + 1] *= s[:, None]
    return out


class PlanarGravity:
    """Gravity torques G(q) of a planar arm in closed form, for whole batches.

    With gravity along the paper's -y and every joint turning about the plane
    normal, G_i = g sum_{k >= i} m_k (x_k - x_i): x_k the paper-plane x of
    body k's centre of mass, x_i that of joint i (V = g sum m_k y_k and a
    counter-clockwise turn dq_i moves y_k by (x_k - x_i) dq_i).  Masses and
    centres of mass come from the Pinocchio model; tests check it against
    RNEA.  Used by the repair instead of a second RNEA pass.

    Args:
        robot: A planar robot whose model's gravity lies along model -Z.

    Raises:
        ValueError: The robot is not planar or gravity is not along -Z.
    """

    def __init__(self, robot: Robot) -> None:
        g = np.asarray(robot.model.gravity.linear, dtype=float)
        if not robot.planar or abs(g[0]) > 0 or abs(g[1]) > 0 or not g[2] < 0:
            raise ValueError("closed-form gravity needs a planar arm with gravity along -Z")
        self.g = float(-g[2])
        self.robot = robot
        model = robot.model
        self.mass = np.array([model.inertias[j].mass for j in range(1, model.njoints)])
        self.lever = np.array(
            [
                complex(model.inertias[j].lever[0], model.inertias[j].lever[2])
                for j in range(1, model.njoints)
            ]
        )
        self._t, self._beta = _planar_chain(robot)

    def __call__(self, q: np.ndarray, points_xy: np.ndarray) -> np.ndarray:
        """``(..., n)`` gravity torques [N·m] at ``q``, joint points ``(..., n + 1, 2)``."""
        theta = np.cumsum(q + self._beta, axis=-1)
        joint_x = points_xy[..., :-1, 0]
        com_x = joint_x + (np.exp(1j * theta) * self.lever).real
        moment = np.cumsum((self.mass * com_x)[..., ::-1], axis=-1)[..., ::-1]
        mass_out = np.cumsum(self.mass[::-1])[::-1]
        return self.g * (moment - joint_x * mass_out)


class SearchEvaluator(CachedEvaluator):
    """Exact evaluations plus search values (module docstring), with memory.

    Calling it returns exact :class:`BatchEvaluation` like its base class;
    :meth:`search` returns the search values as well, :meth:`screen` coarse
    search values, :meth:`refine` adds the between-sample check.

    Args:
        problem: The built problem.
        settings: Margins, densities and switches.
        analytic: Use analytic clearances (planar arms only); False falls back
            to Coal with the bounding-box broad phase and a contact-count
            violation, as for non-planar arms.

    Attributes:
        screened: Chromosomes passed to :meth:`screen`.
        refined: Individuals given the between-sample check.
    """

    def __init__(
        self, problem: Problem, settings: SearchSettings | None = None, analytic: bool = True
    ) -> None:
        super().__init__(problem)
        self.settings = settings or SearchSettings()
        self.clearance = planar_clearance(problem) if analytic else None
        if self.clearance is not None and self.clearance.n_obstacles == 0:
            self.clearance = None
        robot = problem.robot
        self._limits = robot.torque_limits
        self._target = robot.torque_limits * (1.0 - self.settings.torque_margin)
        self._rho = chain_reach(problem.collision.robot.segments)
        try:
            self._gravity: PlanarGravity | None = PlanarGravity(robot)
        except ValueError:
            self._gravity = None
        #: the last batch's samples and link clearances, for :meth:`refine`
        self._stash: tuple[int, np.ndarray, np.ndarray] | None = None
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
        self(genes)
        rows = self.rows(genes)
        return SearchBatch(
            genes=self._x_genes[rows].copy(),
            violation=self._x_violation[rows].copy(),
            penalty=self._x_penalty[rows].copy(),
            rows=rows,
        )

    def repaired_evaluation(self, rows: np.ndarray) -> BatchEvaluation:
        """Evaluation of the repaired chromosomes of archive ``rows``.

        Predicted from the samples of the unrepaired ones (the same path
        points): t_total and the torques rescaled, the rest unchanged.
        """
        return BatchEvaluation(**{k: v[rows] for k, v in self._x_ev.items()})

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

    def _geometry(
        self, genes: np.ndarray, k: int, exact: bool
    ) -> tuple[object, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """Samples, segment durations, reachability, points, contacts, link clearances."""
        problem = self.problem
        s, durations, reachable = sample_genes(problem, genes, k)
        points = point_positions_xy(problem.robot, s.q)
        if self.clearance is None:
            collides = problem.collision.collides(s.q, points)
            return s, durations, reachable, points, collides, None
        link = self.clearance.links(points)  # (B, N, n)
        nearest = np.minimum.reduce([link[..., i] for i in range(link.shape[-1])])
        if not exact:
            return s, durations, reachable, points, nearest < 0.0, link
        band = self.settings.coal_band
        collides = nearest < -band
        near = np.abs(nearest) <= band
        if near.any():
            collides[near] = problem.collision.collides(s.q[near])
        return s, durations, reachable, points, collides, link

    def _joint_excess(self, q: np.ndarray) -> np.ndarray:
        """``(B,)`` joint-limit excess summed over samples [rad]."""
        robot = self.problem.robot
        excess = np.maximum(robot.lower_limits - q, 0.0)
        excess += np.maximum(q - robot.upper_limits, 0.0)
        return excess.sum(axis=(1, 2))

    def _violations(
        self,
        excess: np.ndarray,
        reachable: np.ndarray,
        collides: np.ndarray,
        link: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Search violation before torques, and :attr:`BatchEvaluation.violation`."""
        if link is None:
            contact = UNKNOWN_DEPTH_VIOLATION * collides.sum(axis=1)
            search = excess + contact
        else:
            depth = np.maximum(-link, 0.0).sum(axis=-1)  # (B, N)
            touching = depth > 0
            contact = (CONTACT_VIOLATION * touching + depth).sum(axis=1)
            hit = collides.any(axis=1)
            graze = CONTACT_VIOLATION  # Coal's contact without analytic penetration
            contact = np.where(hit, np.where(touching.any(axis=1), contact, graze), 0.0)
            margin = np.maximum(self.settings.clearance_margin - link, 0.0).sum(axis=(1, 2))
            search = excess + margin + CONTACT_VIOLATION * collides.sum(axis=1)
        fit = np.where(reachable, excess + contact, np.inf)
        return np.where(reachable, search, np.inf), fit

    def _torque_values(
        self,
        genes: np.ndarray,
        samples: object,
        points: np.ndarray,
        need: np.ndarray,
        limits: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Torques at s = 1, repair scales and repaired torques of rows ``need``."""
        dyn = self.problem.dynamics
        q, qd, qdd = samples.q[need], samples.qd[need], samples.qdd[need]
        tau = dyn.torques(q, qd, qdd)
        if not self.settings.repair:
            return tau, np.ones(len(q)), tau
        if self._gravity is not None:
            gravity = self._gravity(q, points[need])
        else:
            zero = np.zeros_like(q)
            gravity = dyn.torques(q, zero, zero)
        inertial = tau - gravity
        s = repair_scale(self.problem, genes[need], inertial, gravity, limits)
        return tau, s, inertial / (s * s)[:, None, None] + gravity

    def _torque_violation(self, tau: np.ndarray) -> np.ndarray:
        """``(B,)`` torque excess over the repair's target, relative to the limits."""
        excess = np.maximum(np.abs(tau) - self._target * (1 + _TORQUE_ROUNDING), 0.0)
        return (excess / self._limits).sum(axis=(1, 2))

    def _evaluate_new(self, genes: np.ndarray) -> BatchEvaluation:
        problem = self.problem
        k = self.samples_per_segment
        s, durations, reachable, points, collides, link = self._geometry(genes, k, exact=True)
        q = s.q
        excess = self._joint_excess(q)
        violation, fit_violation = self._violations(excess, reachable, collides, link)
        need = reachable & ~collides.any(axis=1) & (excess == 0)
        tau = np.full(q.shape, np.nan)
        scale = np.ones(len(genes))
        penalty = np.full(len(genes), np.inf)
        ev = None
        if need.any():
            tau_n, scale_n, repaired_n = self._torque_values(genes, s, points, need, self._target)
            tau[need] = tau_n
            scale[need] = scale_n
        ev = indices(
            problem, s, tau, durations, collides, reachable, points, violation=fit_violation
        )
        # the repaired chromosome's evaluation, predicted from the same samples
        f_torque = ev.f_torque.copy()
        max_abs = ev.max_abs_torque.copy()
        if need.any():
            violation[need] += self._torque_violation(repaired_n)
            abs_r = np.abs(repaired_n)
            f_torque[need] = np.maximum(abs_r - self._limits, 0.0).sum(axis=(1, 2))
            max_abs[need] = abs_r.max(axis=1)
            w = problem.scenario.weights
            penalty[need] = (
                w.torque * f_torque[need]
                + w.joint_distance * ev.f_theta[need]
                + w.path_length * ev.f_traj[need]
                + w.time * ev.t_total[need] * scale_n
            )
        ok = ev.fitness > 0
        repaired = dataclasses.replace(
            ev,
            t_total=ev.t_total * scale,
            f_torque=f_torque,
            penalty=np.where(need, penalty, ev.penalty),
            fitness=np.where(ok, 1.0 / np.where(ok, penalty, 1.0), 0.0),
            max_abs_torque=max_abs,
        )
        self._pending = (scale_genes(problem, genes, scale), violation, penalty, repaired)
        if link is not None:
            self._stash = (self.computed, q, link)
        return ev

    def screen(self, genes: np.ndarray) -> SearchBatch:
        """Coarse search values (sub-grid, no Coal, no refinement, not cached).

        The genes returned are the given ones (not repaired).
        """
        g = np.asarray(genes, dtype=float)
        self.screened += len(g)
        k = self.coarse_samples_per_segment
        s, durations, reachable, points, collides, link = self._geometry(g, k, exact=False)
        q = s.q
        violation, _ = self._violations(self._joint_excess(q), reachable, collides, link)
        need = violation == 0
        penalty = np.full(len(g), np.inf)
        if need.any():
            _, scale, tau = self._torque_values(g, s, points, need, self._target)
            w = self.problem.scenario.weights
            qn = q[need]
            f_theta = np.abs(np.diff(qn, axis=1)).sum(axis=(1, 2))
            ee = points[need][:, :, -1, :]
            step = np.diff(ee, axis=1)
            f_traj = np.hypot(step[..., 0], step[..., 1]).sum(axis=1)
            f_torque = np.maximum(np.abs(tau) - self._limits, 0.0).sum(axis=(1, 2))
            violation[need] += self._torque_violation(tau)
            penalty[need] = (
                w.torque * f_torque
                + w.joint_distance * f_theta
                + w.path_length * f_traj
                + w.time * durations[need].sum(axis=1) * scale
            )
        return SearchBatch(genes=g, violation=violation, penalty=penalty)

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
        if todo.size and self.clearance is not None and self.settings.refine_levels > 0:
            q = link = None
            if self._stash is not None:
                base, sq, sl = self._stash
                local = todo - base
                if local.min() >= 0 and local.max() < len(sq):
                    q, link = sq[local], sl[local]
            self._x_violation[todo] += self._between_samples(self._genes[todo], q, link)
            self.refined += todo.size
        self._x_refined[rows] = True
        return self._x_violation[rows].copy()

    def _between_samples(
        self, genes: np.ndarray, q: np.ndarray | None = None, link: np.ndarray | None = None
    ) -> np.ndarray:
        """Violation of the clearance margin between samples, ``(B,)`` [m].

        An interval whose clearance bound is below delta is cut into
        ``2 ** refine_levels`` pieces, in at most two passes (eight pieces
        first, then the rest where still needed); pieces whose bound stays
        below delta count, as do new points closer than delta.

        Args:
            genes: ``(B, size)`` chromosomes.
            q: ``(B, N, n)`` their samples, if at hand.
            link: ``(B, N, n)`` their link clearances there, if at hand.
        """
        assert self.clearance is not None
        problem = self.problem
        delta = self.settings.clearance_margin
        k = self.samples_per_segment
        if q is None or link is None:
            q = sample_genes(problem, genes, k)[0].q
            link = self.clearance.links(point_positions_xy(problem.robot, q))  # (B, N, n)
        trajectory = problem.trajectory(genes)
        out = np.zeros(len(genes))
        d_a, d_b = link[:, :-1], link[:, 1:]
        low = _interval_bound(d_a, d_b, np.abs(np.diff(q, axis=1)) @ self._rho)
        b, j = np.nonzero((low < delta).any(axis=-1))
        if b.size == 0:
            return out
        seg = j // k
        h = trajectory.durations[b, seg] / k
        iv = _Intervals(b, seg, (j % k) * h, (j % k + 1) * h, q[b, j], q[b, j + 1])
        iv.d_a, iv.d_b, iv.low = d_a[b, j], d_b[b, j], low[b, j]
        pieces = 2**self.settings.refine_levels
        first = min(pieces, 8)
        for m in (first, pieces // first):
            if m < 2 or iv.b.size == 0:
                continue
            iv = self._split(trajectory, iv, m, out)
        if iv.b.size:
            np.add.at(out, iv.b, np.maximum(delta - iv.low, 0.0).sum(axis=-1))
        return out

    def _split(
        self, trajectory: Trajectory, iv: _Intervals, m: int, out: np.ndarray
    ) -> _Intervals:
        """Cut intervals into m pieces; add the violations of the new points to ``out``.

        Returns:
            The pieces whose bound is still below delta (between points that
            keep delta).
        """
        assert self.clearance is not None
        delta = self.settings.clearance_margin
        u = np.arange(1, m) / m
        t = iv.lo[:, None] + (iv.hi - iv.lo)[:, None] * u  # (F, m - 1)
        coeffs = trajectory.coefficients[iv.b, iv.seg]  # (F, n, 6)
        powers = t[..., None] ** np.arange(coeffs.shape[-1])  # (F, m - 1, 6)
        q_in = np.einsum("fnp,fkp->fkn", coeffs, powers)
        d_in = self.clearance.links(point_positions_xy(self.problem.robot, q_in))  # (F, m-1, n)
        np.add.at(out, iv.b, np.maximum(delta - d_in, 0.0).sum(axis=(1, 2)))
        qs = np.concatenate([iv.q_a[:, None], q_in, iv.q_b[:, None]], axis=1)  # (F, m + 1, n)
        ds = np.concatenate([iv.d_a[:, None], d_in, iv.d_b[:, None]], axis=1)
        low = _interval_bound(ds[:, :-1], ds[:, 1:], np.abs(np.diff(qs, axis=1)) @ self._rho)
        ends_ok = (ds[:, :-1] >= delta).all(axis=-1) & (ds[:, 1:] >= delta).all(axis=-1)
        fi, pi = np.nonzero((low < delta).any(axis=-1) & ends_ok)
        width = (iv.hi - iv.lo)[fi] / m
        lo = iv.lo[fi] + pi * width
        nxt = _Intervals(iv.b[fi], iv.seg[fi], lo, lo + width, qs[fi, pi], qs[fi, pi + 1])
        nxt.d_a, nxt.d_b, nxt.low = ds[fi, pi], ds[fi, pi + 1], low[fi, pi]
        return nxt


class _Intervals:
    """Time intervals of sampled trajectories, with their end samples."""

    def __init__(
        self,
        b: np.ndarray,
        seg: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        q_a: np.ndarray,
        q_b: np.ndarray,
    ) -> None:
        self.b, self.seg, self.lo, self.hi, self.q_a, self.q_b = b, seg, lo, hi, q_a, q_b
        self.d_a = self.d_b = self.low = np.empty((0,))


def _interval_bound(d_a: np.ndarray, d_b: np.ndarray, travel: np.ndarray) -> np.ndarray:
    """Lower bound of a link's clearance over an interval [m].

    With d_a, d_b the clearances at its ends and ``travel`` a bound of how
    far the link's points move within it, d(t) >= max(d_a - B(a, t),
    d_b - B(t, b)) >= (d_a + d_b - B) / 2; never more than the ends'.
    """
    return np.minimum(np.minimum(d_a, d_b), 0.5 * (d_a + d_b - travel))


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
    its limit there.  Collisions are untouched: the path is the same.

    Args:
        evaluator: The search evaluator (problem, settings).
        genes: ``(B, size)`` plans.

    Returns:
        ``(B, size)`` rescaled plans (never faster than before).
    """
    problem = evaluator.problem
    g = problem.chromosome.check(genes)
    sc = problem.scenario.trajectory
    s, _, reachable = sample_genes(problem, g, sc.samples_per_segment * sc.verify_factor)
    dyn = problem.dynamics
    zero = np.zeros_like(s.q)
    tau = dyn.torques(s.q, s.qd, s.qdd)
    gravity = dyn.torques(s.q, zero, zero)
    limits = problem.robot.torque_limits * (1.0 - DENSE_TORQUE_MARGIN)
    scale = repair_scale(problem, g, tau - gravity, gravity, limits)
    scale = np.where(reachable, np.maximum(scale, 1.0), 1.0)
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
