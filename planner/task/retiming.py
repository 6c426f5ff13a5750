"""Time-optimal retiming of a plan's path under the torque limits, by TOPP-RA.

A plan of the paper's family moves along a geometric path at the speed its
polynomials give.  :func:`retime` keeps the path and changes the speed:
TOPP-RA (``toppra``) finds the fastest rest-to-rest motion along it with

* ``JointTorqueConstraint``: |RNEA(q, q̇, q̈)| ≤ (1 − margin) τ_max, with
  Pinocchio's RNEA on the arm's model (gravity included) as the inverse
  dynamics, discretized by toppra's ``Interpolation`` scheme (each grid
  interval's constant path acceleration within the limits at both its ends);
* ``JointVelocityConstraint``: |q̇| ≤ (1 − margin) q̇_max, when the scenario
  constrains joint velocities (``constraints.velocity_limits``).

The path is the plan's own polynomials, exactly, in a parameter σ ∈ [0, 1]
of the plan's time s ∈ [0, T] (:class:`_PlanPath`).  In s itself the path's
tangent vanishes at both ends, where the plan is at rest, and the fastest
path speed grows without bound there; TOPP-RA's torques and speeds between
its grid points then overshoot the limits (torques 3 % over on the paper's
default plan, at a 0.2 % margin).  The paper's segments start and end at
rest with zero acceleration, so their angles move as s³ at the ends; with
σ = 10 x³ - 15 x⁴ + 6 x⁵ (x = s / T) they move as σ, and the path is
regular in σ: the plans of every shipped scenario retime within the limits
at the first margin (docs/retiming.md).

The result is a :class:`~planner.task.trajectory.Trajectory` like any other
(segment durations, power-basis coefficients in local time, degree ≤ 5):
one quintic Hermite segment per TOPP-RA grid interval, matching q, q̇ and
q̈ of TOPP-RA's parameterization at both ends (:func:`hermite_segments`).
So the retimed motion rests at both ends, passes through the plan's path at
every grid point, and has the accelerations at which TOPP-RA held the
torques within the limits; every function that takes a trajectory
(:func:`planner.task.verification.verify_trajectory`,
:func:`planner.task.objective.evaluate_trajectory`) reads it.

:func:`retime` checks the result at ``check_samples`` points per segment
with the batched RNEA and, while a torque or speed still exceeds its limit,
retimes again with a margin :data:`MARGIN_GROWTH` times larger, up to
``max_margin``; the margin that held is reported.

With a torque-rate bound (``constraints.max_torque_rate``,
:attr:`~planner.task.problem.Problem.torque_rate_limits`: |dτ_i/dt| ≤ R_i
[N·m/s]) TOPP-RA's time law is not the result, since its path acceleration u
is piecewise constant: the torque steps at the grid points where u jumps
(by up to 70 N·m on the paper's plan), and at both ends, where the motion
starts and stops at full acceleration (τ(0) ≠ G(q(0))).  :func:`retime`
then smooths it (:func:`_rate_bounded`); the path, the grid and the knots
on the path stay:

1. TOPP-RA's path speed σ̇, as a function of TOPP-RA's own time t, is
   averaged over a window of w seconds, twice (each time exactly, as the
   mean of the piecewise-linear σ̇(t) over [t - w/2, t + w/2], continued
   oddly past both ends, so that the speed is zero at both ends and a
   constant acceleration there is kept).  Read back at the same path
   points it is a path speed x_s(σ) = σ̇_s² whose path acceleration
   u_s = x_s' / 2 is continuous: a switch of TOPP-RA's u from one limit to
   the other becomes an S-shaped ramp over about 2 w.
2. Jerk-limited ends: near each end x_s is multiplied by the profile of a
   start from rest at constant path jerk until u reaches u_s(0),
   ψ(σ / σ_b) with ψ(r) = ¾ r^(1/3) for r ≤ 1 (x ∝ σ^(4/3): σ = j t³ / 6,
   u = 0 at rest) and 1 - 1 / (4 r) beyond (the constant acceleration that
   follows, C¹ at r = 1).  σ_b = u_s(0) t_b² / 6 with t_b the time the
   bound needs for the torque step of u_s(0), max_i |M P' u_s(0)|_i / R_i
   (at least one grid interval); the same at the goal.
3. The time law on the grid: q = P(σ), q̇ = P' σ̇, q̈ = P'' x + P' u with u
   at the knot itself (the same on both sides, so the torque is continuous
   and no knot steps); the first and last intervals last exactly
   3 Δσ / σ̇ (x ∝ σ^(4/3) there), the others ∫ dσ / σ̇ by 4-point
   Gauss-Legendre quadrature on the cubic Hermite x(σ) through the knots'
   x and x' = 2 u.  (The segments are a millisecond long, so the knots'
   q, q̇, q̈ and durations must agree to far better than the trapezoid
   rule's O(Δσ²): with it the quintics' jerk oscillates, and the rates
   inside a segment swing by over 5000 N·m/s on the paper's plan.)
4. The speed scale: x → λ x, u → λ u (the same path, every duration / √λ,
   the same Hermite segments in a slower or faster time).  At the same
   path points τ - G scales by λ and dτ/dt by λ^(3/2), but for its gravity
   part dG/dt, by √λ
   (:meth:`~planner.model.dynamics.Dynamics.torque_rate_parts`): the
   largest λ with every sampled torque within (1 - margin) τ_max, speed
   within (1 - margin) q̇_max (when constrained) and rate within
   (1 - margin) R follows in closed form for the torques and speeds and by
   :data:`SCALE_STEPS` bisection steps for the rates, from one sampling.
5. The candidates: windows w of :data:`RATE_WINDOWS` times the swing time
   max_i (max τ_i - min τ_i) / R_i over TOPP-RA's torques (each at most
   TOPP-RA's duration), and the plan's own time law when it rests with
   zero acceleration (its Hermite segments on the grid are the plan
   itself), each at its largest λ at :data:`SEARCH_SAMPLES` samples per
   segment; the shortest motion wins and runs at its largest λ at
   ``check_samples``.  None down to λ = :data:`MIN_SPEED_SCALE`:
   :class:`RetimeError`, naming the bound.

The result is checked as without a bound, and by
:func:`~planner.task.smoothness.torque_smoothness` and
:func:`~planner.task.smoothness.rate_excess` at ``check_samples`` (at least
:data:`~planner.task.smoothness.MIN_SAMPLES_PER_SEGMENT`): every rate within
the bound, no torque step at a knot or at either end; if not, the margin
grows as above.  It is not time-optimal under the bound, only the fastest
candidate.  On the paper's default plan (TOPP-RA 1.153 s, the plan 1.803 s)
1000 N·m/s gives 1.258 s, 500 N·m/s 1.373 s and 250 N·m/s 1.761 s, in about
0.5 s (TOPP-RA's 0.12 s included; 2-core VM).  Without a bound nothing of
this runs: the result is TOPP-RA's, as before the key existed.

Install ``toppra`` with ``pip install 'planner[baselines]'``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from planner.model.dynamics import rnea_function
from planner.task.problem import Problem
from planner.task.refinement import PathPerturbation
from planner.task.smoothness import MIN_SAMPLES_PER_SEGMENT, rate_excess, torque_smoothness
from planner.task.time_optimal import (
    DEFAULT_MARGIN,
    SMOOTHSTEP,
    fraction_of,
    path_derivatives,
    path_order,
    sigma_of,
)
from planner.task.trajectory import Trajectory

__all__ = [
    "DEFAULT_GRID_POINTS",
    "DEFAULT_MARGIN",
    "MARGIN_GROWTH",
    "MAX_MARGIN",
    "MAX_SPEED_SCALE",
    "MIN_SPEED_SCALE",
    "RATE_WINDOWS",
    "SCALE_STEPS",
    "SEARCH_SAMPLES",
    "RetimeError",
    "Retimed",
    "hermite_segments",
    "retime",
]

#: Largest margin :func:`retime` tries before it gives up.
MAX_MARGIN = 0.1
#: Each retry's margin, a multiple of the last.
MARGIN_GROWTH = 1.5
#: TOPP-RA's grid points, uniform in the path parameter (plus the plan's segment ends).
DEFAULT_GRID_POINTS = 1000
#: Under a torque-rate bound R: the moving-average windows tried, as multiples of the
#: swing time max_i (max τ_i - min τ_i) / R_i over TOPP-RA's torques (a joint's torque
#: across the range TOPP-RA uses, at the bound).  The best is 0.85-1.4 on the paper's
#: plan at 150-10000 N·m/s, 0.3 on the UR5's; no one window fits every motion.
RATE_WINDOWS = (0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.85, 1.0, 1.2, 1.4)
#: Under a torque-rate bound: samples per segment at which the candidates' speed scales
#: are found to rank them (the chosen one's is found again at ``check_samples``).
SEARCH_SAMPLES = 4
#: Under a torque-rate bound: the smallest speed scale λ accepted (σ̇² → λ σ̇²,
#: every duration / √λ; 0.01: ten times slower than the smoothed time law).
MIN_SPEED_SCALE = 0.01
#: Under a torque-rate bound: the largest speed scale λ tried (a guard: the torque
#: limits bound λ first on any motion that accelerates).
MAX_SPEED_SCALE = 1e4
#: Under a torque-rate bound: bisection steps for the speed scale λ of the rates.
SCALE_STEPS = 30
#: 4-point Gauss-Legendre nodes and weights on [0, 1]: a grid interval's duration.
_LEGENDRE = np.polynomial.legendre.leggauss(4)
_GAUSS_NODES = (_LEGENDRE[0] + 1.0) / 2.0
_GAUSS_WEIGHTS = _LEGENDRE[1] / 2.0


class RetimeError(RuntimeError):
    """No retiming within the limits: toppra failed, or the margins ran out.

    Attributes:
        margin: The last margin tried.
        status: toppra's return code, or why the check failed.
    """

    def __init__(self, message: str, margin: float, status: str) -> None:
        super().__init__(message)
        self.margin = margin
        self.status = status


@dataclass(frozen=True)
class Retimed:
    """A retimed plan.

    Attributes:
        trajectory: The retimed trajectory (batch of 1, quintic Hermite segments).
        original_duration: The plan's duration before [s].
        margin: The torque and speed margin that held (fraction of the limits).
        grid_points: TOPP-RA's grid points.
        max_torque_ratio: Largest |τ_i| / τ_i,max over the check's samples.
        status: toppra's return code (``"Ok"``).
        seconds: Wall time of the retiming, every margin tried [s].
        via_times: When the retimed motion passes the plan's via points (the
            ends of its segments but the last) [s]: knots of the retimed
            trajectory, since the grid holds them.
        max_torque_rate: Under a torque-rate bound, the largest |dτ_i/dt| of
            any joint over the check's samples [N·m/s]; None without a bound.
        torque_rate_ratio: Under a bound, the largest |dτ_i/dt| / R_i over
            the check's samples (at most 1); None without a bound.
        time_law: Under a bound, the time law that gave the shortest motion:
            ``"smoothed"`` (TOPP-RA's, smoothed over ``rate_window``) or
            ``"plan"`` (the plan's own, run at ``speed_scale``); None without
            a bound.
        rate_window: Under a bound, the moving-average window of the
            smoothed law, in TOPP-RA's time [s]; None for the plan's law or
            without a bound.
        speed_scale: Under a bound, the speed scale λ the time law runs at
            (σ̇² → λ σ̇², every duration / √λ); None without a bound.
        time_optimal_duration: Under a bound, the duration of TOPP-RA's own
            time law, which steps the torques [s]; None without a bound.
    """

    trajectory: Trajectory
    original_duration: float
    margin: float
    grid_points: int
    max_torque_ratio: float
    status: str
    seconds: float
    via_times: tuple[float, ...] = ()
    max_torque_rate: float | None = None
    torque_rate_ratio: float | None = None
    time_law: str | None = None
    rate_window: float | None = None
    speed_scale: float | None = None
    time_optimal_duration: float | None = None

    @property
    def duration(self) -> float:
        """The retimed duration [s]."""
        return float(self.trajectory.total_time[0])


def hermite_segments(
    t: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    qdd_start: np.ndarray,
    qdd_end: np.ndarray,
) -> Trajectory:
    """The piecewise quintic through knots with given angles, speeds and accelerations.

    Args:
        t: ``(K,)`` increasing knot times [s].
        q: ``(K, n)`` angles [rad] and ``qd`` ``(K, n)`` speeds [rad/s] at the knots.
        qdd_start: ``(K - 1, n)`` acceleration at the start of each segment [rad/s²].
        qdd_end: ``(K - 1, n)`` acceleration at the end of each segment [rad/s²]
            (the acceleration may jump at a knot; pass ``qdd[:-1]``,
            ``qdd[1:]`` for a C² motion).

    Returns:
        A trajectory of ``K - 1`` segments, each the quintic matching q, q̇ and
        those accelerations at both its ends (power basis in local time).
    """
    t = np.asarray(t, dtype=float)
    h = np.diff(t)
    if t.ndim != 1 or len(t) < 2 or not (h > 0).all():
        raise ValueError("knot times must be a 1-D increasing array of at least 2 times")
    h = h[:, None]
    p0, v0, a0 = q[:-1], qd[:-1], qdd_start
    p1, v1, a1 = q[1:], qd[1:], qdd_end
    # the remaining three coefficients solve the end conditions at tau = h
    d = p1 - (p0 + v0 * h + 0.5 * a0 * h**2)
    e = v1 - (v0 + a0 * h)
    f = a1 - a0
    c3 = (10 * d - 4 * e * h + 0.5 * f * h**2) / h**3
    c4 = (-15 * d + 7 * e * h - f * h**2) / h**4
    c5 = (6 * d - 3 * e * h + 0.5 * f * h**2) / h**5
    coefficients = np.stack([p0, v0, 0.5 * a0, c3, c4, c5], axis=-1)  # (K - 1, n, 6)
    return Trajectory(coefficients=coefficients[None], durations=h.T.copy())


class _PlanPath:
    """A plan's path as toppra's geometric path, in a parameter σ ∈ [0, 1] regular at its ends.

    σ = σ(x), x = s / T the plan's time s as a fraction of its duration T:

    * the plan at rest with zero acceleration at both ends (the paper's
      family): σ = 10 x³ - 15 x⁴ + 6 x⁵, which grows as x³ there, as the
      plan's angles do, so dq/dσ tends to a nonzero limit: the path is
      regular in σ;
    * otherwise σ = (1 - cos(π x)) / 2, which grows as x², as a plan at
      rest with a nonzero acceleration does.

    dq/dσ = P'(s) / σ'(s) and d²q/dσ² = (P''(s) - (dq/dσ) σ''(s)) / σ'(s)²,
    P the plan's polynomials; at the very ends (0 / 0) their values a
    millionth of T inside.
    """

    def __init__(
        self, trajectory: Trajectory, perturbation: PathPerturbation | None = None
    ) -> None:
        self.trajectory = trajectory
        #: added to the plan's path (:func:`planner.task.refinement.refine_path`), or None
        self.perturbation = perturbation
        self.end = float(trajectory.total_time[0])
        #: SMOOTHSTEP (zero accelerations at both ends) or COSINE (:func:`path_order`)
        self.order = int(path_order(trajectory)[0])

    def parameter_of(self, s: np.ndarray) -> np.ndarray:
        """The parameter σ at the plan's times s [s]."""
        return sigma_of(self.order, np.asarray(s, dtype=float) / self.end)[0]

    def time_of(self, sigma: np.ndarray) -> np.ndarray:
        """The plan's time s [s] at parameters σ (:func:`fraction_of`)."""
        return self.end * fraction_of(self.order, sigma)

    def derivatives(self, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, dq/dσ and d²q/dσ² at ``(K,)`` parameters, ``(K, n)`` each."""
        sigma = np.asarray(sigma, dtype=float)
        q, qs, qss = path_derivatives(self.trajectory, sigma, self.order)
        if self.perturbation is None:
            return q[0], qs[0], qss[0]
        d, ds, dss = self.perturbation.at(sigma)
        return q[0] + d, qs[0] + ds, qss[0] + dss

    def __call__(self, s: Any, order: int = 0) -> np.ndarray:
        scalar = np.ndim(s) == 0
        out = self.derivatives(np.atleast_1d(np.asarray(s, dtype=float)))[order]
        return out[0] if scalar else out

    @property
    def dof(self) -> int:
        return int(self.trajectory.coefficients.shape[2])

    @property
    def path_interval(self) -> np.ndarray:
        return np.array([0.0, 1.0])


def _toppra_path(trajectory: Trajectory, perturbation: PathPerturbation | None = None) -> Any:
    """:class:`_PlanPath` as a ``toppra.interpolator.AbstractGeometricPath``."""
    import toppra as ta

    class PlanPath(_PlanPath, ta.interpolator.AbstractGeometricPath):
        pass

    return PlanPath(trajectory, perturbation)


def retime(
    problem: Problem,
    trajectory: Trajectory,
    *,
    margin: float = DEFAULT_MARGIN,
    max_margin: float = MAX_MARGIN,
    grid_points: int = DEFAULT_GRID_POINTS,
    check_samples: int = 10,
    perturbation: PathPerturbation | None = None,
) -> Retimed:
    """The time-optimal rest-to-rest retiming of one plan's path, within the limits.

    Without a torque-rate bound the result is TOPP-RA's time law, whose
    torques step where its path acceleration switches.  With one
    (``problem.torque_rate_limits``, from ``constraints.max_torque_rate``)
    it is that time law smoothed and slowed until every sampled |dτ_i/dt|
    is within (1 - margin) R_i, with no torque step at a knot or at either
    end (τ = G(q) at rest): the fastest of the module's smoothings
    (:data:`RATE_WINDOWS`), not a time-optimal motion under the bound.

    Args:
        problem: The built problem (the arm's model and limits, and the
            torque-rate bound if its scenario sets one).
        trajectory: The plan's trajectory (batch of 1), at rest at both ends.
        margin: The first margin (fraction of the limits given to TOPP-RA,
            and of the torque, speed and rate limits the smoothing keeps).
        max_margin: The largest margin tried, growing by :data:`MARGIN_GROWTH` from
            ``margin``.
        grid_points: TOPP-RA's grid points, uniform in the path parameter σ
            (the plan's segment ends are added); at least 4 under a bound.
        check_samples: Samples per retimed segment of the torque and speed
            check (and of the rate check under a bound: at least
            :data:`~planner.task.smoothness.MIN_SAMPLES_PER_SEGMENT`).
        perturbation: Retime the plan's path moved by it
            (:func:`planner.task.refinement.refine_path`), not the path itself;
            its joint count must be the arm's.

    Returns:
        The retimed plan.

    Raises:
        ValueError: Bad arguments (before any work).
        RetimeError: toppra found no parameterization (for example gravity
            alone exceeds a limit on the path), no margin up to
            ``max_margin`` kept the retimed trajectory within the limits,
            or no smoothing kept the torque-rate bound down to a speed
            scale of :data:`MIN_SPEED_SCALE`.
        ImportError: toppra is not installed.
    """
    if trajectory.batch != 1:
        raise ValueError(f"retime takes one trajectory, not a batch of {trajectory.batch}")
    if not 0.0 < margin <= max_margin < 1.0:
        raise ValueError(f"need 0 < margin <= max_margin < 1, got {margin} and {max_margin}")
    if grid_points < 2 or check_samples < 1:
        raise ValueError("grid_points must be at least 2 and check_samples at least 1")
    if perturbation is not None and perturbation.coefficients.shape[1] != problem.robot.nq:
        raise ValueError(
            f"the perturbation moves {perturbation.coefficients.shape[1]} joints; "
            f"the arm has {problem.robot.nq}"
        )
    rate_limits = problem.torque_rate_limits
    if rate_limits is not None and grid_points < 4:
        raise ValueError("grid_points must be at least 4 under a torque-rate bound")
    try:
        import toppra as ta
        import toppra.algorithm as algo
        import toppra.constraint as constraint
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError(
            "retiming needs the 'toppra' package: pip install 'planner[baselines]'"
        ) from exc
    ta.setup_logging("WARNING")
    robot = problem.robot
    n = robot.nq
    velocity = bool(problem.scenario.constraints.velocity_limits)
    t0 = time.perf_counter()
    path = _toppra_path(trajectory, perturbation)
    grid = _grid(path, grid_points)
    inverse_dynamics = rnea_function(robot.model)
    m = margin
    while True:
        tau = robot.torque_limits * (1.0 - m)
        constraints: list[Any] = [
            constraint.JointTorqueConstraint(
                inverse_dynamics,
                np.column_stack([-tau, tau]),
                np.zeros(n),
                discretization_scheme=constraint.DiscretizationType.Interpolation,
            )
        ]
        if velocity:
            v = robot.velocity_limits * (1.0 - m)
            constraints.append(constraint.JointVelocityConstraint(np.column_stack([-v, v])))
        instance = algo.TOPPRA(
            constraints,
            path,
            gridpoints=grid,
            solver_wrapper="seidel",
            parametrizer="ParametrizeConstAccel",
        )
        instance.compute_parameterization(0.0, 0.0)
        speed = instance.problem_data.sd_vec
        status = str(instance.problem_data.return_code.name)
        if speed is None or status != "Ok":
            raise RetimeError(
                f"TOPP-RA found no retiming within the limits (status {status})", m, status
            )
        speed = np.maximum(np.asarray(speed, dtype=float), 0.0)
        if rate_limits is None:
            retimed = _hermite_of(path, grid, speed)
        else:
            smoothed = _rate_bounded(problem, path, grid, speed, rate_limits, m, check_samples)
            retimed = smoothed.trajectory
        s = retimed.sample(check_samples)
        torque = np.abs(problem.dynamics.torques(s.q, s.qd, s.qdd)[0]) / robot.torque_limits
        ratio = float(torque.max())
        fast = velocity and bool((np.abs(s.qd[0]) > robot.velocity_limits).any())
        rate: dict[str, Any] = {}
        steep = False
        if rate_limits is not None:
            smooth = torque_smoothness(problem, retimed, check_samples)
            over, steps = rate_excess(smooth, rate_limits, robot.torque_limits)
            steep = bool(over.any() or steps.any())
            rate = {
                "max_torque_rate": smooth.max_rate,
                "torque_rate_ratio": float((smooth.max_abs_rate / rate_limits).max()),
                "time_law": smoothed.law,
                "rate_window": smoothed.window,
                "speed_scale": smoothed.scale,
                "time_optimal_duration": smoothed.time_optimal_duration,
            }
        if ratio <= 1.0 and not fast and not steep:
            return Retimed(
                trajectory=retimed,
                original_duration=float(trajectory.total_time[0]),
                margin=m,
                grid_points=len(grid),
                max_torque_ratio=ratio,
                status=status,
                seconds=time.perf_counter() - t0,
                via_times=_via_times(path, grid, retimed),
                **rate,
            )
        if m * MARGIN_GROWTH > max_margin:
            if ratio > 1.0:
                why = f"torque {ratio:.4f} x a limit"
            elif fast:
                why = "a joint speed"
            else:
                why = (
                    f"torque rate {rate['torque_rate_ratio']:.4f} x the bound "
                    f"constraints.max_torque_rate, or a torque step"
                )
            raise RetimeError(
                f"the retimed trajectory exceeds the limits ({why}) at margin {m:g}; "
                f"max_margin is {max_margin:g}",
                m,
                "over the limits",
            )
        m *= MARGIN_GROWTH


def _grid(path: _PlanPath, points: int) -> np.ndarray:
    """TOPP-RA's grid of parameters: uniform in σ, plus every segment's end.

    At a via point the plan's acceleration may jump; with a grid point
    there, no grid interval straddles the jump.
    """
    ends = path.parameter_of(np.cumsum(path.trajectory.durations[0]))
    grid = np.unique(np.concatenate([np.linspace(0.0, 1.0, points), [0.0, 1.0], ends[:-1]]))
    keep = np.concatenate([[True], np.diff(grid) > 1e-12])
    return np.clip(grid[keep], 0.0, 1.0)


def _via_times(path: _PlanPath, grid: np.ndarray, retimed: Trajectory) -> tuple[float, ...]:
    """The retimed trajectory's times [s] at the plan's via points: its knots at their σ."""
    vias = path.parameter_of(np.cumsum(path.trajectory.durations[0])[:-1])
    index = np.abs(grid[None, :] - vias[:, None]).argmin(axis=1)
    knots = np.concatenate([[0.0], np.cumsum(retimed.durations[0])])
    return tuple(float(knots[i]) for i in index)


def _hermite_of(path: _PlanPath, grid: np.ndarray, speed: np.ndarray) -> Trajectory:
    """One quintic Hermite segment per TOPP-RA grid interval, from the parameterization's formulas.

    Between grid points σ_i and σ_(i+1) the path acceleration is constant,
    u_i = (σ̇_(i+1)² - σ̇_i²) / (2 (σ_(i+1) - σ_i)), and the interval lasts
    2 (σ_(i+1) - σ_i) / (σ̇_i + σ̇_(i+1)).  At its ends q = P(σ), q̇ = P'(σ) σ̇
    and q̈ = P''(σ) σ̇² + P'(σ) u_i (P the path), the values at which
    TOPP-RA held the torques within the limits; the acceleration jumps at a
    grid point where u does, as TOPP-RA's own trajectory's.
    """
    ds = np.diff(grid)
    if not (speed[:-1] + speed[1:] > 0).all():
        raise RetimeError("TOPP-RA's path speed is zero on a grid interval", 0.0, "stalled")
    u = (speed[1:] ** 2 - speed[:-1] ** 2) / (2 * ds)
    times = np.concatenate([[0.0], np.cumsum(2 * ds / (speed[:-1] + speed[1:]))])
    p, dp, ddp = path.derivatives(grid)
    qd = dp * speed[:, None]
    qd[0] = 0.0
    qd[-1] = 0.0  # rest, exactly
    curve = ddp * speed[:, None] ** 2
    start = curve[:-1] + dp[:-1] * u[:, None]
    end = curve[1:] + dp[1:] * u[:, None]
    return hermite_segments(times, p, qd, start, end)


@dataclass(frozen=True)
class _Smoothed:
    """The rate-bounded time law :func:`_rate_bounded` chose.

    Attributes:
        trajectory: Its Hermite segments, one per grid interval.
        law: ``"smoothed"`` (TOPP-RA's, smoothed) or ``"plan"`` (the plan's own, scaled).
        window: The moving-average window, in TOPP-RA's time [s] (None for the plan's law).
        scale: The speed scale λ (σ̇² → λ σ̇²).
        time_optimal_duration: TOPP-RA's own duration [s].
    """

    trajectory: Trajectory
    law: str
    window: float | None
    scale: float
    time_optimal_duration: float


def _rate_bounded(
    problem: Problem,
    path: _PlanPath,
    grid: np.ndarray,
    speed: np.ndarray,
    rate_limits: np.ndarray,
    margin: float,
    check_samples: int,
) -> _Smoothed:
    """TOPP-RA's time law smoothed and scaled to keep a torque-rate bound (module docstring).

    The candidates: for every window of :data:`RATE_WINDOWS` (times the
    swing time, max_i (max τ_i - min τ_i) / R_i over TOPP-RA's torques at
    its knots, each window at most TOPP-RA's duration) the smoothed law
    with jerk-limited ends, and the plan's own time law when it rests with
    zero acceleration.  Each runs at its largest speed scale λ
    (:func:`_largest_scale`) at :data:`SEARCH_SAMPLES` samples per segment;
    the shortest motion wins (the first of equals), and runs at its largest
    λ at ``check_samples`` (at least
    :data:`~planner.task.smoothness.MIN_SAMPLES_PER_SEGMENT`).

    Raises:
        RetimeError: TOPP-RA's speed vanishes inside the path, or no
            candidate keeps the bound with λ ≥ :data:`MIN_SPEED_SCALE`.
    """
    if not (speed[1:-1] > 0.0).all():
        raise RetimeError("TOPP-RA's path speed is zero inside the path", margin, "stalled")
    ds = np.diff(grid)
    t = np.concatenate([[0.0], np.cumsum(2.0 * ds / (speed[:-1] + speed[1:]))])
    topp = float(t[-1])
    p, dp, ddp = path.derivatives(grid)
    swing = _swing_time(problem, grid, p, dp, ddp, speed, rate_limits)
    k = max(int(check_samples), MIN_SAMPLES_PER_SEGMENT)
    candidates: list[tuple[str, float | None, np.ndarray | None, np.ndarray, np.ndarray]] = []
    for width in sorted({min(f * swing, topp) for f in RATE_WINDOWS}):
        x, u = _smoothed_speed(t, grid, speed, width)
        x, u = _jerk_limited_ends(problem, grid, p, dp, x, u, rate_limits)
        candidates.append(("smoothed", width, None, x, u))
    if path.order == SMOOTHSTEP:
        plan_time = path.time_of(grid)
        plan_time[[0, -1]] = 0.0, path.end  # σ(x) rounds to 1 within 2e-6 of x = 1
        _, first, second = sigma_of(path.order, plan_time / path.end)
        rate_of = first / path.end  # dσ/ds and d²σ/ds² of the plan's own law
        candidates.append(("plan", None, plan_time, rate_of**2, second / path.end**2))
    best: tuple[float, int, Trajectory] | None = None
    for index, (_, _, times, x, u) in enumerate(candidates):
        law = _time_law(grid, p, dp, ddp, x, u, times)
        fit = None
        if law is not None:
            fit = _largest_scale(problem, law, rate_limits, margin, SEARCH_SAMPLES)
        if law is None or fit is None:
            continue
        duration = float(law.total_time[0]) / np.sqrt(fit)
        if best is None or duration < best[0]:
            best = (duration, index, law)
    scale = None if best is None else _largest_scale(problem, best[2], rate_limits, margin, k)
    if best is None or scale is None:
        values = np.unique(rate_limits)
        bound = ", ".join(f"{r:g}" for r in (values if len(values) == 1 else rate_limits))
        raise RetimeError(
            f"no smoothing of TOPP-RA's time law keeps the torque-rate bound "
            f"(constraints.max_torque_rate: {bound} N·m/s) and the torque limits at a "
            f"speed scale of at least {MIN_SPEED_SCALE:g}",
            margin,
            "over the rate bound",
        )
    name, window, times, x, u = candidates[best[1]]
    slower = None if times is None else times / np.sqrt(scale)
    law = _time_law(grid, p, dp, ddp, scale * x, scale * u, slower)
    assert law is not None  # the chosen law, in a slower (or faster) time
    return _Smoothed(
        trajectory=law, law=name, window=window, scale=scale, time_optimal_duration=topp
    )


def _swing_time(
    problem: Problem,
    grid: np.ndarray,
    p: np.ndarray,
    dp: np.ndarray,
    ddp: np.ndarray,
    speed: np.ndarray,
    rate_limits: np.ndarray,
) -> float:
    """max_i (max τ_i - min τ_i) / R_i [s] over TOPP-RA's torques at its knots (both sides).

    The time the bound needs to take a joint's torque across the range
    TOPP-RA uses: the scale of the smoothing windows.
    """
    x = speed**2
    u = np.diff(x) / (2.0 * np.diff(grid))  # each interval's constant path acceleration
    qd = dp * speed[:, None]
    curve = ddp * x[:, None]
    tau = problem.dynamics.torques(
        np.concatenate([p[:-1], p[1:]]),
        np.concatenate([qd[:-1], qd[1:]]),
        np.concatenate([curve[:-1] + dp[:-1] * u[:, None], curve[1:] + dp[1:] * u[:, None]]),
    )
    return float(((tau.max(axis=0) - tau.min(axis=0)) / rate_limits).max())


def _moving_average(t: np.ndarray, y: np.ndarray, width: float) -> np.ndarray:
    """The mean of the piecewise-linear y(t) through (t_i, y_i) over [t_i - w/2, t_i + w/2].

    Exact (the integral of the interpolant); y is continued oddly past both
    ends, y(-t) = -y(t) and y(L + t) = -y(L - t), so a y that vanishes at
    the ends keeps zero there and a straight line through an end stays
    straight.  ``width`` at most 2 L.
    """
    area = np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))])

    def integral(at: np.ndarray) -> np.ndarray:
        # ∫_0^at y: even about both ends for the odd continuation
        r = _reflect(t, at)
        j = np.clip(np.searchsorted(t, r, side="right") - 1, 0, len(t) - 2)
        d = r - t[j]
        return area[j] + d * (y[j] + 0.5 * d * (y[j + 1] - y[j]) / (t[j + 1] - t[j]))

    return (integral(t + width / 2) - integral(t - width / 2)) / width


def _reflect(t: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Times past either end of ``t`` mirrored into it."""
    end = t[-1]
    return np.where(at < 0.0, -at, np.where(at > end, 2.0 * end - at, at))


def _smoothed_speed(
    t: np.ndarray, grid: np.ndarray, speed: np.ndarray, width: float
) -> tuple[np.ndarray, np.ndarray]:
    """x_s = σ̇_s² and u_s = x_s' / 2 at the grid: TOPP-RA's σ̇(t) averaged twice over ``width``.

    σ̇_s = A(A(σ̇)) (:func:`_moving_average`), its time derivative
    (A(σ̇)(t + w/2) - A(σ̇)(t - w/2)) / w exactly, and u_s = σ̇_s σ̇_s' / σ̇
    (σ̇ TOPP-RA's speed at the same path point: dt/dσ = 1 / σ̇); at the ends,
    where σ̇ and σ̇_s vanish, the limit σ̇_s'² / u with u TOPP-RA's first
    (last) path acceleration.
    """
    once = _moving_average(t, speed, width)
    once[[0, -1]] = 0.0
    twice = _moving_average(t, once, width)
    twice[[0, -1]] = 0.0

    def odd(at: np.ndarray) -> np.ndarray:
        value = np.interp(_reflect(t, at), t, once)
        return np.where((at < 0.0) | (at > t[-1]), -value, value)

    slope = (odd(t + width / 2) - odd(t - width / 2)) / width
    u = np.empty_like(speed)
    u[1:-1] = twice[1:-1] * slope[1:-1] / speed[1:-1]
    first = speed[1] ** 2 / (2.0 * (grid[1] - grid[0]))
    last = -(speed[-2] ** 2) / (2.0 * (grid[-1] - grid[-2]))
    u[0] = slope[0] ** 2 / first
    u[-1] = slope[-1] ** 2 / last
    return twice**2, u


def _ramp(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ψ(r) and ψ'(r): a start from rest at constant path jerk, then at constant acceleration.

    x = 2 a σ ψ(σ / σ_b) is the path speed of σ = j t³ / 6 until σ_b (where
    the path acceleration reaches a = j t_b), ψ = ¾ r^(1/3), then of the
    constant acceleration a, ψ = 1 - 1 / (4 r): C¹ at r = 1.  ``r`` > 0.
    """
    inside = r <= 1.0
    low = np.cbrt(np.where(inside, r, 1.0))
    high = np.where(inside, 1.0, r)
    value = np.where(inside, 0.75 * low, 1.0 - 0.25 / high)
    slope = np.where(inside, 0.25 / low**2, 0.25 / high**2)
    return value, slope


def _jerk_limited_ends(
    problem: Problem,
    grid: np.ndarray,
    p: np.ndarray,
    dp: np.ndarray,
    x: np.ndarray,
    u: np.ndarray,
    rate_limits: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """x and u with both ends' path acceleration ramped from zero (:func:`_ramp`).

    The ramp to u(0) takes t_b = max_i |M(q) P' u(0)|_i / R_i, the time the
    bound needs for that torque step (RNEA at rest), over
    σ_b = |u(0)| t_b² / 6, at least the first grid interval; the same
    backwards from the goal.  x ψ(σ / σ_b0) ψ((1 - σ) / σ_b1), and its
    derivative for u.
    """
    ends = p[[0, -1]]
    zero = np.zeros_like(ends)
    moving, holding = problem.dynamics.torque_sets(
        (ends, zero, dp[[0, -1]] * u[[0, -1], None]), (ends, zero, zero)
    )
    step = moving - holding
    ramp_time = (np.abs(step) / rate_limits).max(axis=1)
    length = np.maximum(np.abs(u[[0, -1]]) * ramp_time**2 / 6.0, np.diff(grid)[[0, -1]])
    out_x, out_u = np.zeros_like(x), np.zeros_like(u)
    inner = slice(1, -1)
    a, da = _ramp(grid[inner] / length[0])
    b, db = _ramp((1.0 - grid[inner]) / length[1])
    out_x[inner] = x[inner] * a * b
    out_u[inner] = u[inner] * a * b + x[inner] * (da * b / length[0] - a * db / length[1]) / 2.0
    return out_x, out_u


def _time_law(
    grid: np.ndarray,
    p: np.ndarray,
    dp: np.ndarray,
    ddp: np.ndarray,
    x: np.ndarray,
    u: np.ndarray,
    times: np.ndarray | None = None,
) -> Trajectory | None:
    """The Hermite segments of a C¹ path-speed profile x (u = x' / 2); None if x ≤ 0 inside.

    q = P(σ), q̇ = P' σ̇ and q̈ = P'' x + P' u at every knot, the same on
    both sides, at rest with zero acceleration at both ends.  The knots'
    ``times`` [s] if given (a law known in closed form); else x ∝ σ^(4/3) on
    the first and last intervals (u there set to ± (2/3) x / Δσ, and the
    interval lasts 3 Δσ / σ̇), the cubic Hermite through the knots' x and
    2 u elsewhere, its duration ∫ dσ / √x by 4-point Gauss-Legendre.
    """
    ds = np.diff(grid)
    if not (x[1:-1] > 0.0).all():
        return None
    u = u.copy()
    u[0] = u[-1] = 0.0
    if times is None:
        u[1] = 2.0 * x[1] / (3.0 * ds[0])
        u[-2] = -2.0 * x[-2] / (3.0 * ds[-1])
        r = _GAUSS_NODES
        inner = slice(1, -1)  # the intervals but the first and the last
        at = (
            (1 + 2 * r) * (1 - r) ** 2 * x[1:-2, None]
            + r * (1 - r) ** 2 * (2.0 * u[1:-2] * ds[inner])[:, None]
            + r**2 * (3 - 2 * r) * x[2:-1, None]
            + r**2 * (r - 1) * (2.0 * u[2:-1] * ds[inner])[:, None]
        )
        if not (at > 0.0).all():
            return None
        h = np.empty_like(ds)
        h[inner] = ds[inner] * (_GAUSS_WEIGHTS / np.sqrt(at)).sum(axis=1)
        h[0] = 3.0 * ds[0] / np.sqrt(x[1])
        h[-1] = 3.0 * ds[-1] / np.sqrt(x[-2])
        times = np.concatenate([[0.0], np.cumsum(h)])
    sd = np.sqrt(np.maximum(x, 0.0))
    qd = dp * sd[:, None]
    qdd = ddp * x[:, None] + dp * u[:, None]
    qd[[0, -1]] = 0.0
    qdd[[0, -1]] = 0.0  # rest at zero acceleration, exactly
    return hermite_segments(times, p, qd, qdd[:-1], qdd[1:])


def _largest_scale(
    problem: Problem,
    law: Trajectory,
    rate_limits: np.ndarray,
    margin: float,
    samples_per_segment: int,
) -> float | None:
    """The largest speed scale λ keeping the sampled torques, speeds and rates in the limits.

    The law run at λ (x → λ x: every duration / √λ) passes the same path
    points with q̇ √λ, q̈ λ, q⃛ λ^(3/2): τ = G + λ (τ₁ - G) and
    dτ/dt = λ^(3/2) (ρ₁ - γ₁) + √λ γ₁ (ρ₁ the rate, γ₁ = dG/dt of the law
    itself, :meth:`~planner.model.dynamics.Dynamics.torque_rate_parts`).
    Torques within (1 - margin) τ_max and speeds within (1 - margin) q̇_max
    (when constrained) bound λ in closed form (and
    :data:`MAX_SPEED_SCALE`); the rates within (1 - margin) R by
    :data:`SCALE_STEPS` bisection steps down to :data:`MIN_SPEED_SCALE`,
    keeping the lower end feasible.  None: not even that.
    """
    robot = problem.robot
    dyn = problem.dynamics
    s = law.sample_segments(samples_per_segment)
    q, qd, qdd, qddd = s.q[0], s.qd[0], s.qdd[0], s.qddd[0]
    rate, gravity_rate = dyn.torque_rate_parts(q, qd, qdd, qddd)
    zero = np.zeros_like(q)
    tau, gravity = dyn.torque_sets((q, qd, qdd), (q, zero, zero))
    limit = (1.0 - margin) * robot.torque_limits
    if (np.abs(gravity) > limit).any():
        return None
    push = tau - gravity
    with np.errstate(divide="ignore", invalid="ignore"):
        room = np.where(push > 0, (limit - gravity) / push, (limit + gravity) / -push)
    scale = min(MAX_SPEED_SCALE, float(room[push != 0.0].min(initial=np.inf)))
    if problem.scenario.constraints.velocity_limits:
        fastest = (np.abs(qd) / ((1.0 - margin) * robot.velocity_limits)).max()
        if fastest > 0.0:
            scale = min(scale, float(fastest**-2.0))
    inertial = rate - gravity_rate
    bound = (1.0 - margin) * rate_limits

    def keeps(lam: float) -> bool:
        return bool((np.abs(lam**1.5 * inertial + lam**0.5 * gravity_rate) <= bound).all())

    if scale < MIN_SPEED_SCALE:
        return None
    if keeps(scale):
        return scale
    low, high = MIN_SPEED_SCALE, scale
    if not keeps(low):
        return None
    for _ in range(SCALE_STEPS):
        middle = 0.5 * (low + high)
        if keeps(middle):
            low = middle
        else:
            high = middle
    return low
