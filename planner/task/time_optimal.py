"""Time-optimal path parameterization of a batch of plans, compiled: TOPP-RA's reachability.

:func:`planner.task.retiming.retime` retimes one plan with toppra (TOPP-RA,
H. Pham and Q.-C. Pham, IEEE T-RO 34(3), 2018).  A search that ranks its
plans by their retimed F_penalty needs the retimed duration of many plans
at once, and toppra's Python layers cost about 12 ms a plan for a 100-point
grid on this project's 2-core VM.  This module is the same algorithm on the
same inputs, one compiled pass per plan (about 80 us): a specialization of
toppra, tested equal to it (tests/test_time_optimal.py: the path velocities
to 1e-6 relative and the durations to 1e-7, torque and velocity limits).

The problem, for a path q(σ), σ ∈ [0, 1], on a grid σ_0 < ... < σ_N with
x = σ̇² and a constant path acceleration u_i on each grid interval
(x_(i+1) = x_i + 2 (σ_(i+1) - σ_i) u_i):

* torques τ = a(σ) u + b(σ) x + g(σ) within their limits, with a = M q',
  b = M q'' + C(q, q') q' and g the gravity torques (from Pinocchio's RNEA:
  a = RNEA(q, 0, q') - g, b = RNEA(q, q', q'') - g), at both ends of each
  interval (toppra's ``Interpolation`` discretization: at σ_(i+1) the
  interval's u and x_(i+1) = x_i + 2 Δ u_i);
* joint speeds |q' σ̇| within their limits (``x <= speed_x``) at the grid points;
* rest at both ends: x_0 = x_N = 0.

Backward pass: the controllable sets K_i = [lo_i, hi_i] of x_i, from K_N =
{0}: x_i is in K_i if some u keeps interval i's constraints and puts x_(i+1)
in K_(i+1).  The constraints are linear in (x, u), so with u eliminated
(each lower bound of u at most each upper bound, Fourier-Motzkin: (n + 1)²
inequalities in x for n joints) K_i is an interval, exactly.  Forward pass:
from x_0 = 0 the greatest u each interval allows.  The duration is
Σ 2 Δ_i / (√x_i + √x_(i+1)) (each interval at its constant u), +inf where
no parameterization exists (a K_i empty, or x_0 = 0 not in K_0: gravity
alone over a limit, for instance).

The path: the plan's own polynomials in σ = σ(x), x = s / T the plan's time
as a fraction of its duration (:func:`sigma_of`; :mod:`planner.task.retiming`
says why), :func:`path_derivatives` for a batch.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from planner.compiled import inner as _inner
from planner.compiled import jit as _jit
from planner.parallel import parallel_kernels, run_parts
from planner.task.problem import Problem
from planner.task.trajectory import Trajectory

__all__ = [
    "COSINE",
    "DEFAULT_MARGIN",
    "SMOOTHSTEP",
    "TorqueModel",
    "controllable_into",
    "fraction_of",
    "path_derivatives",
    "path_durations",
    "path_order",
    "sigma_of",
    "time_optimal_durations",
]


class TorqueModel(Protocol):
    """Batched inverse dynamics: :class:`~planner.model.dynamics.Dynamics`, or a specialization."""

    def torques(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """``(..., n)`` torques [N·m] of states ``(..., n)`` [rad, rad/s, rad/s²]."""
        ...


#: The torque (and speed) margin, a fraction of the limits, that TOPP-RA is
#: given first: the retiming's (:func:`planner.task.retiming.retime`) and its estimates'.
DEFAULT_MARGIN = 0.002

#: The parameter maps σ(x): the smoothstep 10 x³ - 15 x⁴ + 6 x⁵ (a plan at rest
#: with zero acceleration at both ends), and (1 - cos πx) / 2 (any other plan at rest).
SMOOTHSTEP, COSINE = 3, 2

#: Fraction of the plan's time inside each end where dq/dσ and d²q/dσ² are
#: evaluated for the ends themselves (0 / 0 there).
_END = 1e-6

#: |coefficient| below which a constraint's u or x term counts as zero.
_TINY = 1e-12


def sigma_of(order: int, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """σ, dσ/dx and d²σ/dx² at fractions ``x`` of a plan's time, for map ``order``."""
    x = np.asarray(x, dtype=float)
    if order == SMOOTHSTEP:
        return (
            x**3 * (10.0 - 15.0 * x + 6.0 * x**2),
            30.0 * x**2 * (1.0 - x) ** 2,
            60.0 * x * (1.0 - x) * (1.0 - 2.0 * x),
        )
    if order == COSINE:
        return (
            0.5 * (1.0 - np.cos(np.pi * x)),
            0.5 * np.pi * np.sin(np.pi * x),
            0.5 * np.pi**2 * np.cos(np.pi * x),
        )
    raise ValueError(f"order must be {SMOOTHSTEP} or {COSINE}, got {order}")


def fraction_of(order: int, sigma: np.ndarray) -> np.ndarray:
    """The fractions x of a plan's time at parameters σ (the inverse of :func:`sigma_of`).

    σ is increasing in x: the cosine map in closed form, the smoothstep by
    60 bisections (to rounding).
    """
    target = np.clip(np.asarray(sigma, dtype=float), 0.0, 1.0)
    if order == COSINE:
        return np.arccos(1.0 - 2.0 * target) / np.pi
    lo, hi = np.zeros_like(target), np.ones_like(target)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        below = sigma_of(order, mid)[0] < target
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return 0.5 * (lo + hi)


def path_order(trajectory: Trajectory) -> np.ndarray:
    """``(B,)`` the parameter map of each plan: :data:`SMOOTHSTEP` if its end accelerations vanish.

    Zero to 1e-9 of the plan's largest sampled acceleration (plus 1), else
    :data:`COSINE`.
    """
    ends = trajectory.at(np.stack([np.zeros(trajectory.batch), trajectory.total_time], axis=1))
    scale = 1.0 + np.abs(trajectory.sample(20).qdd).max(axis=(1, 2))
    flat = np.abs(ends.qdd).max(axis=(1, 2)) <= 1e-9 * scale
    return np.where(flat, SMOOTHSTEP, COSINE)


def path_derivatives(
    trajectory: Trajectory, sigma: np.ndarray, order: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """q, dq/dσ and d²q/dσ² of a batch of plans at parameters σ.

    dq/dσ = P'(s) / σ'(s) and d²q/dσ² = (P''(s) - (dq/dσ) σ''(s)) / σ'(s)²
    with P the plan's polynomials and s its time; at the very ends their
    values a millionth of T inside.

    Args:
        trajectory: ``B`` plans, at rest at both ends.
        sigma: ``(K,)`` parameters in [0, 1], or ``(B, K)``.
        order: The parameter map (:func:`path_order`), the same for every plan.

    Returns:
        ``(B, K, n)`` each: q [rad], dq/dσ and d²q/dσ² [rad].
    """
    T = trajectory.total_time[:, None]
    sig = np.broadcast_to(np.asarray(sigma, dtype=float), (trajectory.batch, np.shape(sigma)[-1]))
    x = fraction_of(order, sig)
    inner = np.clip(x, _END, 1.0 - _END)
    k = x.shape[1]
    both = trajectory.at(np.concatenate([x, inner], axis=1) * T)  # angles at x, rates inside
    _, d1, d2 = sigma_of(order, inner)
    d1 = (d1 / T)[..., None]  # dσ/ds
    d2 = (d2 / T**2)[..., None]  # d²σ/ds²
    qs = both.qd[:, k:] / d1
    qss = (both.qdd[:, k:] - qs * d2) / d1**2
    return both.q[:, :k], qs, qss


@_inner
def _interval_rows(
    a: np.ndarray,
    b: np.ndarray,
    g: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    r: int,
    i: int,
    d2: float,
    cu: np.ndarray,
    cx: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
) -> None:
    """Interval i's 2n constraints lo <= cu u + cx x_i <= hi: τ at σ_i, then at σ_(i+1)."""
    n = lower.shape[0]
    for j in range(n):
        cu[j] = a[r, i, j]
        cx[j] = b[r, i, j]
        lo[j] = lower[j] - g[r, i, j]
        hi[j] = upper[j] - g[r, i, j]
        # at σ_(i+1): a u + b (x_i + d2 u) + g
        cu[n + j] = a[r, i + 1, j] + d2 * b[r, i + 1, j]
        cx[n + j] = b[r, i + 1, j]
        lo[n + j] = lower[j] - g[r, i + 1, j]
        hi[n + j] = upper[j] - g[r, i + 1, j]


@_inner
def _x_interval(
    cu: np.ndarray,
    cx: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    x_max: float,
    next_lo: float,
    next_hi: float,
    d2: float,
    work: np.ndarray,
    out: np.ndarray,
) -> bool:
    """The x_i from which some u keeps the constraints and reaches [next_lo, next_hi].

    Each constraint with a u term bounds u below and above by lines in x
    (p + r x); x-only constraints bound x directly.  u exists iff every
    lower line is at most every upper line: (r_k - r_l) x <= p_l - p_k.
    ``work`` is ``(4, 2n + 1)`` scratch.  Writes [lo, hi] to ``out``.
    """
    lp, lr, up, ur = work[0], work[1], work[2], work[3]
    count = 0
    x_lo, x_hi = 0.0, x_max
    for j in range(cu.shape[0]):
        c, e = cu[j], cx[j]
        if abs(c) < _TINY:  # lo <= e x <= hi
            if e > _TINY:
                x_hi = min(x_hi, hi[j] / e)
                x_lo = max(x_lo, lo[j] / e)
            elif e < -_TINY:
                x_hi = min(x_hi, lo[j] / e)
                x_lo = max(x_lo, hi[j] / e)
            elif lo[j] > 0.0 or hi[j] < 0.0:
                return False
            continue
        if c > 0.0:
            lp[count], up[count] = lo[j] / c, hi[j] / c
        else:
            lp[count], up[count] = hi[j] / c, lo[j] / c
        lr[count] = ur[count] = -e / c
        count += 1
    # reaching K_(i+1): next_lo <= x + d2 u <= next_hi
    lp[count], lr[count] = next_lo / d2, -1.0 / d2
    up[count], ur[count] = next_hi / d2, -1.0 / d2
    count += 1
    for k in range(count):
        for m in range(count):
            c = lr[k] - ur[m]
            rest = up[m] - lp[k]
            if c > 1e-15:
                x_hi = min(x_hi, rest / c)
            elif c < -1e-15:
                x_lo = max(x_lo, rest / c)
            elif rest < 0.0:
                return False
    out[0], out[1] = x_lo, x_hi
    return x_lo <= x_hi


@_jit
def controllable_into(
    grid: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    g: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    speed_x: np.ndarray,
    x: np.ndarray,
    duration: np.ndarray,
    start: int,
    stop: int,
    step: int,
) -> None:
    """The time-optimal rest-to-rest parameterization of rows ``range(start, stop, step)``.

    Args:
        grid: ``(B, N + 1)`` increasing path parameters.
        a: ``(B, N + 1, n)`` M(q) q' at the grid points [N·m].
        b: ``(B, N + 1, n)`` M(q) q'' + C(q, q') q' [N·m].
        g: ``(B, N + 1, n)`` gravity torques [N·m].
        lower: ``(n,)`` least torques [N·m].
        upper: ``(n,)`` greatest torques [N·m].
        speed_x: ``(B, N + 1)`` the greatest x = σ̇² the speed limits allow
            (+inf: none) [1/s²].
        x: Output ``(B, N + 1)``: σ̇² at the grid points [1/s²] (NaN where none).
        duration: Output ``(B,)``: the duration [s], +inf where no
            parameterization exists.
        start: First row.
        stop: Row bound.
        step: Row step.
    """
    _, points, n = a.shape
    m = 2 * n
    cu, cx, lo, hi = np.empty(m), np.empty(m), np.empty(m), np.empty(m)
    work = np.empty((4, m + 1))
    span = np.empty(2)
    k_lo, k_hi = np.empty(points), np.empty(points)
    for r in range(start, stop, step):
        k_lo[points - 1] = k_hi[points - 1] = 0.0
        ok = True
        for i in range(points - 2, -1, -1):
            d2 = 2.0 * (grid[r, i + 1] - grid[r, i])
            _interval_rows(a, b, g, lower, upper, r, i, d2, cu, cx, lo, hi)
            if not _x_interval(
                cu, cx, lo, hi, speed_x[r, i], k_lo[i + 1], k_hi[i + 1], d2, work, span
            ):
                ok = False
                break
            k_lo[i], k_hi[i] = span[0], span[1]
        if not ok or k_lo[0] > 0.0:
            for i in range(points):
                x[r, i] = np.nan
            duration[r] = np.inf
            continue
        xi = 0.0
        x[r, 0] = 0.0
        total = 0.0
        for i in range(points - 1):
            d2 = 2.0 * (grid[r, i + 1] - grid[r, i])
            _interval_rows(a, b, g, lower, upper, r, i, d2, cu, cx, lo, hi)
            u_hi = (k_hi[i + 1] - xi) / d2
            u_lo = (k_lo[i + 1] - xi) / d2
            for j in range(m):
                c, rest = cu[j], cx[j] * xi
                if c > _TINY:
                    u_hi = min(u_hi, (hi[j] - rest) / c)
                    u_lo = max(u_lo, (lo[j] - rest) / c)
                elif c < -_TINY:
                    u_hi = min(u_hi, (lo[j] - rest) / c)
                    u_lo = max(u_lo, (hi[j] - rest) / c)
            u = max(u_hi, u_lo)  # u_lo <= u_hi but for rounding: x_i is in K_i
            x_next = 0.0 if i == points - 2 else max(xi + d2 * u, 0.0)
            root = np.sqrt(xi) + np.sqrt(x_next)
            total += d2 / root if root > 0.0 else np.inf
            xi = x_next
            x[r, i + 1] = xi
        duration[r] = total


def time_optimal_durations(
    problem: Problem,
    trajectory: Trajectory,
    points: int = 100,
    margin: float = DEFAULT_MARGIN,
) -> np.ndarray:
    """The time-optimal rest-to-rest duration of each plan's path, within the limits [s].

    The same problem as :func:`planner.task.retiming.retime` solves for one
    plan with toppra (torque limits scaled by 1 - ``margin``, the speed
    limits with ``constraints.velocity_limits``), on a grid of ``points``
    parameters uniform in σ, batched: one ``rneaInParallel`` call and
    one compiled pass per plan.  Every plan must have the same parameter map
    (:func:`path_order`; the plans of one chromosome family do).

    Args:
        problem: The built problem.
        trajectory: ``B`` plans at rest at both ends.
        points: Grid points (at least 2).
        margin: Fraction of the limits held back, in [0, 1).

    Returns:
        ``(B,)`` durations [s]; +inf where no parameterization exists.

    Raises:
        ValueError: Bad ``points`` or ``margin``, or plans of different maps.
    """
    if points < 2:
        raise ValueError(f"points must be at least 2, got {points}")
    if not 0.0 <= margin < 1.0:
        raise ValueError(f"margin must be in [0, 1), got {margin}")
    orders = np.unique(path_order(trajectory))
    if len(orders) != 1:
        raise ValueError("the plans have different parameter maps (end accelerations)")
    grid = np.linspace(0.0, 1.0, points)
    q, q1, q2 = path_derivatives(trajectory, grid, int(orders[0]))
    return path_durations(problem, grid, q, q1, q2, margin)


def path_durations(
    problem: Problem,
    grid: np.ndarray,
    q: np.ndarray,
    q1: np.ndarray,
    q2: np.ndarray,
    margin: float = DEFAULT_MARGIN,
    dynamics: TorqueModel | None = None,
) -> np.ndarray:
    """The time-optimal rest-to-rest duration of paths given by their derivatives on a grid [s].

    :func:`time_optimal_durations` of paths that need not be plans (a plan's
    path moved by :class:`planner.task.refinement.PathPerturbation`, say).

    Args:
        problem: The built problem (limits, dynamics).
        grid: ``(K,)`` increasing parameters σ from 0 to 1.
        q: ``(B, K, n)`` the paths' angles at the grid [rad].
        q1: ``(B, K, n)`` dq/dσ [rad].
        q2: ``(B, K, n)`` d²q/dσ² [rad].
        margin: Fraction of the limits held back, in [0, 1).
        dynamics: The inverse dynamics (default: the problem's, Pinocchio's
            RNEA); a planar arm's :class:`~planner.planar.dynamics.PlanarDynamics`
            gives RNEA's torques to rounding, faster.

    Returns:
        ``(B,)`` durations [s]; +inf where no parameterization exists.
    """
    robot = problem.robot
    torques = (problem.dynamics if dynamics is None else dynamics).torques
    rows, points = q.shape[:2]
    zero = np.zeros_like(q)
    # G, RNEA(q, 0, q') and RNEA(q, q', q''): one batched call (RNEA is per state)
    g, a, b = torques(np.stack([q, q, q]), np.stack([zero, zero, q1]), np.stack([zero, q1, q2]))
    a = a - g
    b = b - g
    limit = robot.torque_limits * (1.0 - margin)
    speed_x = np.full((rows, points), np.inf)
    if problem.scenario.constraints.velocity_limits:
        v = robot.velocity_limits * (1.0 - margin)
        with np.errstate(divide="ignore"):
            speed_x = ((v / np.abs(q1)) ** 2).min(axis=-1)
    x = np.empty((rows, points))
    duration = np.empty(rows)
    args = (
        np.ascontiguousarray(np.broadcast_to(grid, (rows, points))),
        np.ascontiguousarray(a),
        np.ascontiguousarray(b),
        np.ascontiguousarray(g),
        np.ascontiguousarray(-limit),
        np.ascontiguousarray(limit),
        np.ascontiguousarray(speed_x),
        x,
        duration,
    )
    run_parts(controllable_into, args, rows, parallel_kernels(problem.dynamics.num_threads))
    return duration
