"""The "what users do today" baseline for spatial arms: sample a path, then retime it.

Stage 1, :func:`rrt_connect`: OMPL's RRT-Connect in the joint box finds a
collision-free piecewise-linear path (waypoints joined by straight joint-space
segments), which OMPL's path simplifier then shortens.

Stage 2, :func:`retime`: a cubic spline through the waypoints
(:func:`path_spline`, parameterized by cumulative chord length [rad]) is
time-parameterized by TOPP-RA (``toppra``) under the joint torque limits
(inverse dynamics by ``pin.rnea``, gravity included, no friction) and the
joint velocity limits, rest to rest.

:func:`plan_baseline` runs both stages and, because a spline through
collision-free waypoints need not be collision-free between them, checks the
spline at the planner's resolution and, where it collides, inserts the
midpoints of the offending straight segments as extra knots (pulling the
spline onto the checked polyline) until it is free or its knots are as close
as OMPL's check points (OMPL's straight path can itself graze an obstacle
between its check points; plan with a padded checker to leave room).

Install the extra with ``pip install 'planner[baselines]'`` (``ompl`` 2.x, the
official nanobind wheels, and ``toppra``).

Determinism.  OMPL draws every random number from ``ompl::RNG`` instances
whose seeds come from one process-wide seed generator.  :func:`rrt_connect`
re-seeds that generator with ``seed`` before it builds any OMPL object (OMPL
logs "Random number generation already started. Changing seed now will not
lead to deterministic sampling." when it is re-seeded; the log is silenced:
re-seeding does reset the generator, and every RNG this call uses is created
after it).  Path simplification runs to convergence (``simplifyMax``), not
for a wall-clock budget, so that its result does not depend on the machine's
speed.  The same seed therefore gives the same path in any process, provided
no other thread creates OMPL objects meanwhile.

Limits.  TOPP-RA enforces the constraints at its grid points only.  Here the
torque constraint uses toppra's ``Interpolation`` discretization (each grid
interval's constant path acceleration must satisfy the limits at both of its
ends) and the output is :class:`toppra.parametrizer.ParametrizeConstAccel`
(that same piecewise-constant path acceleration, so the samples lie exactly on
the spline and their torques are the ones TOPP-RA reasoned about).  Checked by
``pin.rnea`` at 5000 samples on UR5 paths, this leaves the torques within
1e-8 of the limits and overshoots the velocity limits by up to 7e-4 (relative,
with 100 grid points; 2e-4 with 200): the velocity bound holds at the grid
points while ``dq/ds`` changes between them.  TOPP-RA is therefore given the
limits scaled by ``1 - margin`` (:data:`DEFAULT_MARGIN` = 0.2 %).  toppra's
defaults are worse: ``Collocation`` (constraint at each grid point with the
acceleration of the interval after it) overshoots the torque limits by 1-8 %,
and the default ``ParametrizeSpline`` output (a cubic spline in time through the
grid points) by 5-12 %.  The overshoot left over is reported in
:attr:`BaselinePlan.torque_ratio` and :attr:`BaselinePlan.velocity_ratio`
(the largest ``|tau| / limit`` and ``|qd| / limit`` over the samples, 1 at the
limit).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from planner.model.dynamics import rnea_function

__all__ = [
    "DEFAULT_MARGIN",
    "BaselineError",
    "BaselinePlan",
    "ScoredBaseline",
    "baseline_goal",
    "chord_lengths",
    "joint_torques",
    "max_extent",
    "path_spline",
    "plan_baseline",
    "plan_problem",
    "retime",
    "rrt_connect",
]

#: Fraction by which the torque and velocity limits given to TOPP-RA are
#: tightened, to absorb its discretization error (see the module docstring).
DEFAULT_MARGIN = 0.002

#: Default minimum number of TOPP-RA grid points.
DEFAULT_GRID_POINTS = 200

#: Most knot-insertion rounds :func:`plan_baseline` tries on a colliding spline.
MAX_REFINEMENTS = 12

ValidityFn = Callable[[np.ndarray], np.ndarray]


class BaselineError(RuntimeError):
    """The baseline found no path or no time parameterization."""


@dataclass(frozen=True)
class BaselinePlan:
    """A sampled, simplified and retimed plan.

    Attributes:
        path: ``(K, n)`` collision-free waypoints from RRT-Connect after OMPL's path
            simplification, ``path[0] = q_start``, ``path[-1] = q_goal`` [rad].
        knots: ``(K', n)`` the waypoints the retimed spline interpolates: ``path`` plus
            any midpoints inserted to keep the spline collision-free, ``K' >= K`` [rad].
        times: ``(N,)`` uniformly spaced sample times, from 0 to ``duration`` [s].
        q: ``(N, n)`` joint positions at ``times`` [rad].
        qd: ``(N, n)`` joint velocities [rad/s].
        qdd: ``(N, n)`` joint accelerations [rad/s²].
        tau: ``(N, n)`` joint torques by ``pin.rnea`` at the samples [N·m].
        duration: Duration of the retimed trajectory [s].
        plan_seconds: Wall time of RRT-Connect and path simplification [s].
        check_seconds: Wall time of checking (and refining) the spline [s].
        retime_seconds: Wall time of TOPP-RA and sampling its trajectory [s].
        planner_states: States in RRT-Connect's two trees when it stopped.
        raw_waypoints: Waypoints of RRT-Connect's path before simplification.
        refinements: Knot-insertion rounds run on the spline (0 if it was free at once).
        spline_valid: Whether the retimed spline passed ``is_valid`` at the check
            spacing.  False when OMPL's straight path itself grazes an obstacle
            between its check points (then the spline, pulled onto it, does too)
            or after :data:`MAX_REFINEMENTS` rounds; plan with a padded checker
            to leave room for both discretizations.
        torque_ratio: Largest ``|tau_i| / torque_limit_i`` over the samples (<= 1 within
            the limits).
        velocity_ratio: Largest ``|qd_i| / velocity_limit_i`` over the samples.
        toppra_status: TOPP-RA's return code (``"Ok"`` on success).
    """

    path: np.ndarray
    knots: np.ndarray
    times: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    duration: float
    plan_seconds: float
    check_seconds: float
    retime_seconds: float
    planner_states: int
    raw_waypoints: int
    refinements: int
    spline_valid: bool
    torque_ratio: float
    velocity_ratio: float
    toppra_status: str


@dataclass(frozen=True)
class _Search:
    path: np.ndarray
    raw_waypoints: int
    planner_states: int


@dataclass(frozen=True)
class _Retimed:
    times: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    status: str


# ---------------------------------------------------------------------------
# stage 1: OMPL
# ---------------------------------------------------------------------------


def max_extent(lower: np.ndarray, upper: np.ndarray) -> float:
    """Diagonal of the joint box, OMPL's ``getMaximumExtent`` of the space [rad].

    Args:
        lower: ``(n,)`` lower joint bounds [rad].
        upper: ``(n,)`` upper joint bounds [rad].

    Returns:
        ``||upper - lower||`` [rad].
    """
    return float(np.linalg.norm(np.asarray(upper, float) - np.asarray(lower, float)))


@contextlib.contextmanager
def _ompl_log_level(level: Any) -> Iterator[None]:
    from ompl import util as ou

    before = ou.getLogLevel()
    ou.setLogLevel(level)
    try:
        yield
    finally:
        ou.setLogLevel(before)


def _ompl_seed(seed: int) -> int:
    """A Python int -> OMPL's seed, in [1, 2^32 - 1] (0 is not allowed)."""
    return int(seed) % (2**32 - 1) + 1


def _search(
    is_valid: ValidityFn,
    lower: np.ndarray,
    upper: np.ndarray,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    *,
    seed: int,
    timeout: float,
    resolution: float,
    simplify: bool,
) -> _Search:
    try:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou
    except ImportError as err:  # pragma: no cover - exercised without the extra
        raise ImportError(
            "the sampling baseline needs OMPL: pip install 'planner[baselines]'"
        ) from err

    lower = np.asarray(lower, float)
    upper = np.asarray(upper, float)
    q_start = np.asarray(q_start, float)
    q_goal = np.asarray(q_goal, float)
    n = lower.shape[0]
    if not (upper.shape == q_start.shape == q_goal.shape == (n,)):
        raise ValueError("lower, upper, q_start and q_goal must all have shape (n,)")
    if np.any(upper <= lower):
        raise ValueError("every upper bound must exceed its lower bound")
    if not 0.0 < resolution <= 1.0:
        raise ValueError(f"resolution must be in (0, 1], got {resolution}")
    for name, q in (("q_start", q_start), ("q_goal", q_goal)):
        if np.any(q < lower) or np.any(q > upper):
            raise BaselineError(f"{name} {q} is outside the joint bounds")
        if not bool(np.asarray(is_valid(q[None, :]))[0]):
            raise BaselineError(f"{name} {q} is not valid (in collision)")

    with _ompl_log_level(ou.LOG_NONE):
        ou.RNG.setSeed(_ompl_seed(seed))
    with _ompl_log_level(ou.LOG_WARN):
        space = ob.RealVectorStateSpace(n)
        bounds = ob.RealVectorBounds(n)
        for i in range(n):
            bounds.setLow(i, float(lower[i]))
            bounds.setHigh(i, float(upper[i]))
        space.setBounds(bounds)
        ss = og.SimpleSetup(space)

        def state_valid(state: Any) -> bool:
            q = np.array(state[0:n], dtype=float)
            return bool(np.asarray(is_valid(q[None, :]))[0])

        ss.setStateValidityChecker(state_valid)
        si = ss.getSpaceInformation()
        si.setStateValidityCheckingResolution(resolution)
        start = space.allocState()
        goal = space.allocState()
        start[0:n] = [float(x) for x in q_start]
        goal[0:n] = [float(x) for x in q_goal]
        ss.setStartAndGoalStates(start, goal)
        ss.setPlanner(og.RRTConnect(si))
        status = ss.solve(float(timeout))
        if status.getStatus() != ob.PlannerStatus.EXACT_SOLUTION:
            raise BaselineError(
                f"RRT-Connect found no collision-free path within {timeout} s "
                f"(OMPL status: {status.asString()})"
            )
        data = ob.PlannerData(si)
        ss.getPlannerData(data)
        planner_states = int(data.numVertices())
        raw_waypoints = int(ss.getSolutionPath().getStateCount())
        if simplify:
            ss.simplifySolution()  # duration 0: simplifyMax, run to convergence
        solution = ss.getSolutionPath()
        if not solution.check():
            raise BaselineError("OMPL's solution path failed its own validity check")
        path = np.array([state[0:n] for state in solution.getStates()], dtype=float)
    # OMPL stores the exact start and goal; make the end points bit-exact anyway.
    path[0], path[-1] = q_start, q_goal
    return _Search(path=path, raw_waypoints=raw_waypoints, planner_states=planner_states)


def rrt_connect(
    is_valid: ValidityFn,
    lower: np.ndarray,
    upper: np.ndarray,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    *,
    seed: int,
    timeout: float = 10.0,
    resolution: float = 0.01,
    simplify: bool = True,
) -> np.ndarray:
    """A collision-free joint-space path by OMPL's RRT-Connect.

    OMPL asks ``is_valid`` about one state at a time.  Its default motion
    validator (``DiscreteMotionValidator``) accepts a straight segment when
    the states along it spaced at most ``resolution * max_extent(lower, upper)``
    apart are valid (``SpaceInformation.setStateValidityCheckingResolution``,
    a fraction of the joint box's diagonal).  The planner's range (step) is
    OMPL's default, a fifth of that diagonal.

    Args:
        is_valid: ``(M, n)`` configurations [rad] -> ``(M,)`` booleans, True where
            collision-free.
        lower: ``(n,)`` lower joint bounds of the sampled box [rad].
        upper: ``(n,)`` upper joint bounds [rad].
        q_start: ``(n,)`` start configuration [rad].
        q_goal: ``(n,)`` goal configuration [rad].
        seed: Seed of OMPL's random numbers; the same seed gives the same path.
        timeout: Planning time limit [s] (simplification is not counted in it).
        resolution: Segment checking step as a fraction of the joint box's
            diagonal (e.g. 0.01 of a 6-joint box of +-pi is 0.154 rad).
        simplify: Run OMPL's path simplifier to convergence (shortcutting, vertex
            reduction, B-spline smoothing) on the found path.

    Returns:
        ``(K, n)`` waypoints [rad], from ``q_start`` to ``q_goal``, whose straight
        segments passed OMPL's motion check.

    Raises:
        BaselineError: ``q_start`` or ``q_goal`` is invalid or outside the bounds, or
            no exact solution was found within ``timeout``.
    """
    return _search(
        is_valid,
        lower,
        upper,
        q_start,
        q_goal,
        seed=seed,
        timeout=timeout,
        resolution=resolution,
        simplify=simplify,
    ).path


# ---------------------------------------------------------------------------
# stage 2: toppra
# ---------------------------------------------------------------------------


def _dedupe(path: np.ndarray) -> np.ndarray:
    path = np.asarray(path, float)
    if path.ndim != 2 or len(path) < 2:
        raise ValueError("path must be (K, n) with K >= 2")
    keep = np.ones(len(path), bool)
    keep[1:] = np.linalg.norm(np.diff(path, axis=0), axis=1) > 1e-12
    keep[-1] = True
    out = path[keep]
    if len(out) < 2:
        raise BaselineError("the path has zero length: start and goal coincide")
    return out


def chord_lengths(path: np.ndarray) -> np.ndarray:
    """Cumulative chord length of a waypoint path, the spline's parameter [rad].

    Args:
        path: ``(K, n)`` waypoints [rad], no two consecutive ones equal.

    Returns:
        ``(K,)`` ``s_0 = 0``, ``s_k = s_{k-1} + ||path_k - path_{k-1}||`` [rad].
    """
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def path_spline(path: np.ndarray) -> Any:
    """The geometric path TOPP-RA retimes: a cubic spline through the waypoints.

    ``toppra.SplineInterpolator`` (SciPy's ``CubicSpline``, not-a-knot end
    conditions) over the cumulative chord length :func:`chord_lengths`, so
    its parameter is in [rad] and ``|dq/ds|`` is about 1.  Consecutive equal
    waypoints are dropped first.

    Args:
        path: ``(K, n)`` waypoints [rad], ``K >= 2``.

    Returns:
        The ``toppra.SplineInterpolator``; ``spline(s, order)`` for order 0, 1, 2.
    """
    import toppra as ta

    path = _dedupe(path)
    return ta.SplineInterpolator(chord_lengths(path), path)


def _as_limits(limits: np.ndarray | float, n: int, name: str) -> np.ndarray:
    out = np.broadcast_to(np.asarray(limits, float), (n,)).copy()
    if np.any(~np.isfinite(out)) or np.any(out <= 0):
        raise ValueError(f"{name} must be finite and positive, got {out}")
    return out


def joint_torques(model: pin.Model, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """Inverse dynamics ``pin.rnea`` row by row [N·m].

    Args:
        model: Pinocchio model (its ``gravity`` applies).
        q: ``(N, n)`` joint positions [rad].
        qd: ``(N, n)`` joint velocities [rad/s].
        qdd: ``(N, n)`` joint accelerations [rad/s²].

    Returns:
        ``(N, n)`` joint torques [N·m].
    """
    inv = rnea_function(model)
    return np.array([inv(a, b, c) for a, b, c in zip(q, qd, qdd, strict=True)]).reshape(
        np.shape(q)
    )


def _retime(
    spline: Any,
    model: pin.Model,
    torque_limits: np.ndarray,
    velocity_limits: np.ndarray,
    *,
    samples: int,
    margin: float,
    grid_points: int,
) -> _Retimed:
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    n = spline.dof
    if model.nv != n or model.nq != n:
        raise ValueError(f"the model has nq={model.nq}, nv={model.nv}; the path has {n} joints")
    if samples < 2:
        raise ValueError("samples must be at least 2")
    if not 0.0 <= margin < 1.0:
        raise ValueError(f"margin must be in [0, 1), got {margin}")
    tau = _as_limits(torque_limits, n, "torque_limits") * (1.0 - margin)
    vel = _as_limits(velocity_limits, n, "velocity_limits") * (1.0 - margin)
    constraints = [
        constraint.JointVelocityConstraint(np.column_stack([-vel, vel])),
        constraint.JointTorqueConstraint(
            rnea_function(model),
            np.column_stack([-tau, tau]),
            np.zeros(n),
            discretization_scheme=constraint.DiscretizationType.Interpolation,
        ),
    ]
    instance = algo.TOPPRA(
        constraints,
        spline,
        solver_wrapper="seidel",
        parametrizer="ParametrizeConstAccel",
        gridpt_min_nb_points=grid_points,
    )
    trajectory = instance.compute_trajectory(0.0, 0.0)
    status = str(instance.problem_data.return_code.name)
    if trajectory is None:
        raise BaselineError(f"TOPP-RA could not time-parameterize the path (status {status})")
    duration = float(trajectory.duration)
    times = np.linspace(0.0, duration, samples)
    q = np.asarray(trajectory(times), float)
    qd = np.asarray(trajectory(times, 1), float)
    qdd = np.asarray(trajectory(times, 2), float)
    return _Retimed(times=times, q=q, qd=qd, qdd=qdd, status=status)


def retime(
    path: np.ndarray,
    model: pin.Model,
    torque_limits: np.ndarray | float,
    velocity_limits: np.ndarray | float,
    *,
    samples: int,
    margin: float = DEFAULT_MARGIN,
    grid_points: int = DEFAULT_GRID_POINTS,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Time-optimal rest-to-rest retiming of the spline through ``path`` by TOPP-RA.

    The geometric path is :func:`path_spline` of ``path``.  Constraints:
    ``JointVelocityConstraint`` with ``+-velocity_limits`` and
    ``JointTorqueConstraint`` with ``+-torque_limits``, inverse dynamics
    ``pin.rnea`` on ``model`` (gravity included, zero dry friction), both
    scaled by ``1 - margin``.  TOPP-RA's ``seidel`` solver, at least
    ``grid_points`` grid points (more where the path curves, toppra's
    ``propose_gridpoints``), output by ``ParametrizeConstAccel`` (piecewise
    constant path acceleration: the samples lie exactly on the spline).

    Args:
        path: ``(K, n)`` waypoints [rad].
        model: Pinocchio model of the arm, ``nq == nv == n``.
        torque_limits: ``(n,)`` or scalar symmetric torque limits [N·m].
        velocity_limits: ``(n,)`` or scalar symmetric velocity limits [rad/s].
        samples: Number of uniformly spaced output times, ends included.
        margin: Fraction by which the limits given to TOPP-RA are tightened.
        grid_points: Minimum number of TOPP-RA grid points.

    Returns:
        ``(times, q, qd, qdd)``: ``(N,)`` [s] and ``(N, n)`` [rad], [rad/s], [rad/s²],
        ``N = samples``, from rest at ``path[0]`` to rest at ``path[-1]``.

    Raises:
        BaselineError: TOPP-RA found no parameterization (e.g. gravity alone
            exceeds a torque limit somewhere on the path).
    """
    r = _retime(
        path_spline(path),
        model,
        np.asarray(torque_limits, float),
        np.asarray(velocity_limits, float),
        samples=samples,
        margin=margin,
        grid_points=grid_points,
    )
    return r.times, r.q, r.qd, r.qdd


# ---------------------------------------------------------------------------
# both stages
# ---------------------------------------------------------------------------


def _spline_collisions(
    spline: Any, knots_s: np.ndarray, is_valid: ValidityFn, step: float
) -> np.ndarray:
    """Indices of knot intervals on which the spline is invalid at spacing <= ``step``."""
    bad: set[int] = set()
    for k in range(len(knots_s) - 1):
        a, b = knots_s[k], knots_s[k + 1]
        # bound the spacing in q by the largest |dq/ds| on a coarse grid (x 1.5 for safety)
        coarse = np.linspace(a, b, 9)
        speed = float(np.max(np.linalg.norm(spline(coarse, 1), axis=1)))
        m = max(2, int(np.ceil(1.5 * speed * (b - a) / step)) + 1)
        q = spline(np.linspace(a, b, m))
        if not np.all(np.asarray(is_valid(q), bool)):
            bad.add(k)
    return np.array(sorted(bad), dtype=int)


def plan_baseline(
    is_valid: ValidityFn,
    model: pin.Model,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    *,
    seed: int,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
    torque_limits: np.ndarray | float | None = None,
    velocity_limits: np.ndarray | float | None = None,
    samples: int = 200,
    timeout: float = 10.0,
    resolution: float = 0.01,
    simplify: bool = True,
    margin: float = DEFAULT_MARGIN,
    grid_points: int = DEFAULT_GRID_POINTS,
) -> BaselinePlan:
    """RRT-Connect then TOPP-RA: the sampling baseline's plan from rest to rest.

    The spline through the path's waypoints is checked with ``is_valid`` at
    spacing at most ``step = resolution * max_extent(lower, upper)`` [rad]
    (OMPL's segment check spacing); each knot interval longer than ``step``
    on which it collides gets the midpoint of its straight segment as an
    extra knot, up to :data:`MAX_REFINEMENTS` rounds.  What the refined
    spline still hits is reported in :attr:`BaselinePlan.spline_valid`, not
    raised.

    Args:
        is_valid: ``(M, n)`` configurations [rad] -> ``(M,)`` booleans, True where
            collision-free.
        model: Pinocchio model of the arm, ``nq == nv == n``.
        q_start: ``(n,)`` start configuration [rad].
        q_goal: ``(n,)`` goal configuration [rad].
        seed: Seed of OMPL's random numbers.
        lower: ``(n,)`` lower bounds of the sampled box [rad]; default
            ``model.lowerPositionLimit``.
        upper: ``(n,)`` upper bounds [rad]; default ``model.upperPositionLimit``.
        torque_limits: ``(n,)`` or scalar torque limits [N·m]; default
            ``model.effortLimit``.
        velocity_limits: ``(n,)`` or scalar velocity limits [rad/s]; default
            ``model.velocityLimit``.
        samples: Number of uniformly spaced output samples.
        timeout: RRT-Connect's time limit [s].
        resolution: Segment checking step as a fraction of the box's diagonal.
        simplify: Run OMPL's path simplifier.
        margin: Fraction by which the limits given to TOPP-RA are tightened.
        grid_points: Minimum number of TOPP-RA grid points.

    Returns:
        The :class:`BaselinePlan`.

    Raises:
        BaselineError: An invalid start or goal, no path within ``timeout``, or no
            time parameterization.
    """
    lo = np.asarray(model.lowerPositionLimit if lower is None else lower, float)
    hi = np.asarray(model.upperPositionLimit if upper is None else upper, float)
    tau_lim = np.asarray(model.effortLimit if torque_limits is None else torque_limits, float)
    vel_lim = np.asarray(
        model.velocityLimit if velocity_limits is None else velocity_limits, float
    )
    n = lo.shape[0]
    tau_lim = _as_limits(tau_lim, n, "torque_limits")
    vel_lim = _as_limits(vel_lim, n, "velocity_limits")

    t0 = time.perf_counter()
    found = _search(
        is_valid,
        lo,
        hi,
        np.asarray(q_start, float),
        np.asarray(q_goal, float),
        seed=seed,
        timeout=timeout,
        resolution=resolution,
        simplify=simplify,
    )
    t1 = time.perf_counter()

    step = resolution * max_extent(lo, hi)
    knots = _dedupe(found.path)
    refinements = 0
    while True:
        s = chord_lengths(knots)
        spline = path_spline(knots)
        bad = _spline_collisions(spline, s, is_valid, step)
        # intervals no longer than the check step are as fine as OMPL's own check:
        # a collision left there is the straight path's own, between OMPL's samples
        split = bad[np.diff(s)[bad] > step]
        if len(split) == 0 or refinements == MAX_REFINEMENTS:
            break
        mids = 0.5 * (knots[split] + knots[split + 1])
        knots = np.insert(knots, split + 1, mids, axis=0)
        refinements += 1
    t2 = time.perf_counter()
    r = _retime(
        spline,
        model,
        tau_lim,
        vel_lim,
        samples=samples,
        margin=margin,
        grid_points=grid_points,
    )
    t3 = time.perf_counter()

    tau = joint_torques(model, r.q, r.qd, r.qdd)
    return BaselinePlan(
        path=found.path,
        knots=knots,
        times=r.times,
        q=r.q,
        qd=r.qd,
        qdd=r.qdd,
        tau=tau,
        duration=float(r.times[-1]),
        plan_seconds=t1 - t0,
        check_seconds=t2 - t1,
        retime_seconds=t3 - t2,
        planner_states=found.planner_states,
        raw_waypoints=found.raw_waypoints,
        refinements=refinements,
        spline_valid=len(bad) == 0,
        torque_ratio=float(np.max(np.abs(tau) / tau_lim)),
        velocity_ratio=float(np.max(np.abs(r.qd) / vel_lim)),
        toppra_status=r.status,
    )


@dataclass(frozen=True)
class ScoredBaseline:
    """The baseline's plan for a :class:`~planner.task.problem.Problem`, scored as ours.

    Attributes:
        plan: The RRT-Connect + TOPP-RA plan.
        q_goal: ``(n,)`` the goal configuration it was asked to reach [rad].
        penalty: F_penalty (the paper's eq. 37, the scenario's weights) over
            ``penalty_samples`` samples uniform in time, as many as the
            search's samples of a polynomial plan.
        f_torque, f_theta, f_traj, t_total: Its terms [N·m], [rad], [m], [s].
        verified: Collision-free (the problem's exact geometry: the meshes'
            convex hulls, self-collision included), within the torque,
            velocity and joint limits at ``verify_samples`` dense samples.
        verify_samples: Samples of the dense check.
        seconds: Wall time of both stages [s].
    """

    plan: BaselinePlan
    q_goal: np.ndarray
    penalty: float
    f_torque: float
    f_theta: float
    f_traj: float
    t_total: float
    verified: bool
    verify_samples: int
    seconds: float


def baseline_goal(problem: Any) -> np.ndarray:
    """A goal configuration for the sampling baseline [rad].

    The goal's inverse kinematics (:class:`planner.model.spatial_ik.SpatialGoalIK`)
    with the posture joints at their start angles, else at the first
    posture of a fixed quasi-random draw within the gene bounds that
    reaches the goal clear of every obstacle (the exact geometry).

    Raises:
        BaselineError: No posture tried gives a collision-free goal configuration.
    """
    ik = problem.goal_ik
    ch = problem.chromosome
    cols = ch.posture_columns
    lo, hi = ch.lower[cols], ch.upper[cols]
    first = np.clip(problem.q_start[list(ik.posture_joints)], lo, hi)[None]
    rng = np.random.default_rng(0)
    posture = np.concatenate([first, lo + (hi - lo) * rng.random((255, len(lo)))])
    sol = ik.solve(posture)
    for q, ok in zip(sol.q, sol.reachable, strict=True):
        if ok and not problem.collision.collides(q[None])[0]:
            return np.asarray(q)
    raise BaselineError("no posture gives a collision-free goal configuration")


def plan_problem(problem: Any, seed: int, timeout: float = 30.0) -> ScoredBaseline:
    """The standard pipeline on a spatial problem, scored with F_penalty and verified.

    RRT-Connect plans against the search's geometry (capsules containing
    the collision meshes: a padded checker, so that OMPL's straight segments
    keep clear of the meshes between their check points); TOPP-RA retimes the
    path under the URDF's torque limits and, with ``constraints.velocity_limits``,
    its velocity limits.  The result is sampled and scored like a plan of
    ours: F_penalty from ``(m + 1) k + 1`` samples uniform in time (k the
    scenario's samples per segment, m its via points), and the dense check
    at ``verify_factor`` times as many samples on the exact geometry.  That
    check is sampled, not the continuous-time certificate of
    :func:`planner.verify`, which needs a polynomial trajectory.
    """
    from planner.model.kinematics import end_effector_path_points

    t0 = time.perf_counter()
    robot, sc = problem.robot, problem.scenario
    q_goal = baseline_goal(problem)
    search = problem.search_collision

    def is_valid(q: np.ndarray) -> np.ndarray:
        return ~np.asarray(search.collides(np.asarray(q, dtype=float)), dtype=bool)

    speed = robot.velocity_limits if sc.constraints.velocity_limits else np.full(robot.nq, 1e3)
    k = sc.trajectory.samples_per_segment
    segments = sc.trajectory.via_points + 1
    n_score = segments * k + 1
    n_dense = segments * k * sc.trajectory.verify_factor + 1
    plan = plan_baseline(
        is_valid,
        robot.model,
        problem.q_start,
        q_goal,
        seed=seed,
        lower=robot.lower_limits,
        upper=robot.upper_limits,
        torque_limits=robot.torque_limits,
        velocity_limits=speed,
        samples=n_dense,
        timeout=timeout,
    )
    seconds = time.perf_counter() - t0
    pick = np.round(np.linspace(0, n_dense - 1, n_score)).astype(int)  # uniform in time
    q, tau = plan.q[pick], plan.tau[pick]
    w = sc.weights
    f_torque = float(np.maximum(np.abs(tau) - robot.torque_limits, 0.0).sum())
    f_theta = float(np.abs(np.diff(q, axis=0)).sum())
    ee = end_effector_path_points(robot, q)
    f_traj = float(np.linalg.norm(np.diff(ee, axis=0), axis=-1).sum())
    t_total = float(plan.duration)
    penalty = w.torque * f_torque + w.joint_distance * f_theta + w.path_length * f_traj
    penalty += w.time * t_total
    free = not bool(problem.collision.collides(plan.q).any())
    within_tau = bool((np.abs(plan.tau) <= robot.torque_limits).all())
    within_v = not sc.constraints.velocity_limits or bool(
        (np.abs(plan.qd) <= robot.velocity_limits).all()
    )
    within_q = bool(((plan.q >= robot.lower_limits) & (plan.q <= robot.upper_limits)).all())
    return ScoredBaseline(
        plan=plan,
        q_goal=q_goal,
        penalty=float(penalty),
        f_torque=f_torque,
        f_theta=f_theta,
        f_traj=f_traj,
        t_total=t_total,
        verified=free and within_tau and within_v and within_q,
        verify_samples=n_dense,
        seconds=seconds,
    )
