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

Install ``toppra`` with ``pip install 'planner[baselines]'``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from planner.model.dynamics import rnea_function
from planner.task.problem import Problem
from planner.task.time_optimal import fraction_of, path_derivatives, path_order, sigma_of
from planner.task.trajectory import Trajectory

__all__ = [
    "DEFAULT_GRID_POINTS",
    "DEFAULT_MARGIN",
    "MARGIN_GROWTH",
    "MAX_MARGIN",
    "RetimeError",
    "Retimed",
    "hermite_segments",
    "retime",
]

#: First torque (and speed) margin given to TOPP-RA, a fraction of the limits.
DEFAULT_MARGIN = 0.002
#: Largest margin :func:`retime` tries before it gives up.
MAX_MARGIN = 0.1
#: Each retry's margin, a multiple of the last.
MARGIN_GROWTH = 1.5
#: TOPP-RA's grid points, uniform in the path parameter (plus the plan's segment ends).
DEFAULT_GRID_POINTS = 1000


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
    """

    trajectory: Trajectory
    original_duration: float
    margin: float
    grid_points: int
    max_torque_ratio: float
    status: str
    seconds: float
    via_times: tuple[float, ...] = ()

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

    def __init__(self, trajectory: Trajectory) -> None:
        self.trajectory = trajectory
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
        q, qs, qss = path_derivatives(self.trajectory, np.asarray(sigma, dtype=float), self.order)
        return q[0], qs[0], qss[0]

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


def _toppra_path(trajectory: Trajectory) -> Any:
    """:class:`_PlanPath` as a ``toppra.interpolator.AbstractGeometricPath``."""
    import toppra as ta

    class PlanPath(_PlanPath, ta.interpolator.AbstractGeometricPath):
        pass

    return PlanPath(trajectory)


def retime(
    problem: Problem,
    trajectory: Trajectory,
    *,
    margin: float = DEFAULT_MARGIN,
    max_margin: float = MAX_MARGIN,
    grid_points: int = DEFAULT_GRID_POINTS,
    check_samples: int = 10,
) -> Retimed:
    """The time-optimal rest-to-rest retiming of one plan's path, within the limits.

    Args:
        problem: The built problem (the arm's model and limits).
        trajectory: The plan's trajectory (batch of 1), at rest at both ends.
        margin: The first margin (fraction of the limits given to TOPP-RA).
        max_margin: The largest margin tried, growing by :data:`MARGIN_GROWTH` from
            ``margin``.
        grid_points: TOPP-RA's grid points, uniform in the path parameter σ
            (the plan's segment ends are added).
        check_samples: Samples per retimed segment of the torque and speed check.

    Returns:
        The retimed plan.

    Raises:
        ValueError: Bad arguments (before any work).
        RetimeError: toppra found no parameterization (for example gravity
            alone exceeds a limit on the path), or no margin up to
            ``max_margin`` kept the retimed trajectory within the limits.
        ImportError: toppra is not installed.
    """
    if trajectory.batch != 1:
        raise ValueError(f"retime takes one trajectory, not a batch of {trajectory.batch}")
    if not 0.0 < margin <= max_margin < 1.0:
        raise ValueError(f"need 0 < margin <= max_margin < 1, got {margin} and {max_margin}")
    if grid_points < 2 or check_samples < 1:
        raise ValueError("grid_points must be at least 2 and check_samples at least 1")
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
    path = _toppra_path(trajectory)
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
        retimed = _hermite_of(path, grid, speed)
        s = retimed.sample(check_samples)
        torque = np.abs(problem.dynamics.torques(s.q, s.qd, s.qdd)[0]) / robot.torque_limits
        ratio = float(torque.max())
        fast = velocity and bool((np.abs(s.qd[0]) > robot.velocity_limits).any())
        if ratio <= 1.0 and not fast:
            return Retimed(
                trajectory=retimed,
                original_duration=float(trajectory.total_time[0]),
                margin=m,
                grid_points=len(grid),
                max_torque_ratio=ratio,
                status=status,
                seconds=time.perf_counter() - t0,
                via_times=_via_times(path, grid, retimed),
            )
        if m * MARGIN_GROWTH > max_margin:
            why = "a joint speed" if fast and ratio <= 1.0 else f"torque {ratio:.4f} x a limit"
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
