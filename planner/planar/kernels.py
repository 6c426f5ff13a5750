"""Compiled inner loops (numba): sampling, planar kinematics, clearances, search sums.

Every per-sample computation the search repeats millions of times lives here,
once, as a loop compiled by numba (``cache=True``: compiled on first use, then
loaded from the cache).  The numpy-facing functions of the package are thin
wrappers of these kernels, so each formula has one implementation:

* :func:`via_coefficients_into`, :func:`quartic_into`, :func:`quintic_into`:
  the segment polynomials (:mod:`planner.task.trajectory`);
* :func:`genes_trajectory_into`: chromosomes to trajectories (goal inverse
  kinematics and segment polynomials; :func:`planner.task.objective.genes_trajectory`);
* :func:`planar_ik_into`: goal inverse kinematics of a planar n-link arm
  (:class:`planner.model.kinematics.PlanarGoalIK`);
* :func:`sample_into`: q, q', q'' of piecewise polynomials at uniform local
  times (:meth:`planner.task.trajectory.Trajectory.sample`);
* :func:`planar_points_into`: joint origins and end effector of a planar chain
  (:func:`planner.model.kinematics.point_positions_xy`);
* :func:`link_clearances_into`: capsule-cylinder clearance of each link to its
  nearest obstacle (:meth:`planner.planar.clearance.PlanarClearance.links`);
* :func:`planar_gravity_into`, :func:`planar_torques_into`: gravity torques
  and inverse dynamics of a planar chain (:class:`planner.planar.dynamics.PlanarDynamics`);
* :func:`search_samples`: all of the above for whole trajectories in one pass,
  with the sums the search needs (joint-limit excess, clearance margin,
  contact depth, joint travel, path length) - no (B, N, ...) temporaries;
* :func:`time_scale_bounds_into`: the range of the time-scaling repair;
* :func:`search_values_into`: the time-scaling repair and every index and
  search value of a sampled batch, once its torques are known;
* :func:`screen_into`: the coarse screening, both of the above in one pass;
* :func:`between_samples`: the search's between-sample clearance check;
* :func:`de_trials_into`: the default optimizer's trial vectors.

Conventions are those of the numpy wrappers: the paper plane (x, y), a
planar chain given as complex joint offsets ``t = t_re + i t_im`` and angle
offsets ``beta`` (:func:`planner.model.kinematics.planar_chain`), obstacles as
centres ``(cx, cy)`` and reaches (obstacle radius plus capsule radius) [m].
Kernels write into arrays the caller allocates (C-contiguous float64) and
take no Python objects.  They run on the calling thread and release the GIL
(``nogil``).  The three that carry most of the search,
:func:`search_samples`, :func:`screen_into` and :func:`between_samples`, take
the trajectories to compute as ``range(start, stop, step)``, so that
:func:`planner.parallel.run_parts` can deal a batch to several threads (the
results are the same: each trajectory is computed alone).  numba's own
parallel targets (``parallel=True``) were dropped: they compiled every kernel
a second time, for about two thirds of a first run's compile
(docs/performance.md).
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from planner.compiled import inner as _inner
from planner.compiled import jit as _jit

__all__ = [
    "COMPILE_GROUPS",
    "PLAN_KERNELS",
    "beats_into",
    "between_samples",
    "cached",
    "compile_kernels",
    "de_trials_into",
    "genes_trajectory_into",
    "link_clearances_into",
    "planar_gravity_into",
    "planar_ik_into",
    "planar_points_into",
    "planar_torques_into",
    "quartic_into",
    "quintic_into",
    "sample_into",
    "screen_into",
    "search_samples",
    "search_values_into",
    "signatures",
    "time_scale_bounds_into",
    "via_coefficients_into",
]

#: Index 0 and True as values numba does not type as literals: a literal
#: argument would compile a second specialization of the inner function it is
#: passed to (about as costly as the first).
ZERO: Any = np.int64(0)
TRUE: Any = np.bool_(True)

#: Columns of the row sums written by :func:`search_samples`.
EXCESS, MARGIN, DEPTH, TOUCHING, F_THETA, F_TRAJ, HIT, NEAR = range(8)
ROW_SUMS = 8
#: Columns of the row values written by :func:`_repair_row`.
SCALE, F_TORQUE, F_TORQUE_REPAIRED, TORQUE_VIOLATION = range(4)
REPAIR_SUMS = 4
#: Rows of the table written by :func:`search_values_into`: the exact evaluation
#: (``EV_*``), the repaired chromosome's (``R_*``) and the search values (``S_*``).
(
    EV_T_TOTAL,
    EV_F_THETA,
    EV_F_TRAJ,
    EV_F_TORQUE,
    EV_PENALTY,
    EV_FITNESS,
    EV_VIOLATION,
    R_T_TOTAL,
    R_F_TORQUE,
    R_PENALTY,
    R_FITNESS,
    S_VIOLATION,
    S_PENALTY,
) = range(13)
SEARCH_VALUES = 13


@_inner
def _copy(dst: np.ndarray, src: np.ndarray) -> None:
    """dst[:] = src for 1-D arrays (a loop: no shape-check error path to compile)."""
    for j in range(src.shape[0]):
        dst[j] = src[j]


@_inner
def _poly(c: np.ndarray, tau: float) -> tuple[float, float, float]:
    """q, q', q'' of the polynomial sum_p c_p tau^p (degree 5), by Horner."""
    q = c[0] + tau * (c[1] + tau * (c[2] + tau * (c[3] + tau * (c[4] + tau * c[5]))))
    qd = c[1] + tau * (2.0 * c[2] + tau * (3.0 * c[3] + tau * (4.0 * c[4] + tau * 5.0 * c[5])))
    qdd = 2.0 * c[2] + tau * (6.0 * c[3] + tau * (12.0 * c[4] + tau * 20.0 * c[5]))
    return q, qd, qdd


@_inner
def _quartic(
    q0: float, v0: float, a0: float, q1: float, v1: float, T: float
) -> tuple[float, float, float, float, float]:
    """Quartic with q, q', q'' = q0, v0, a0 at 0 and q, q' = q1, v1 at T.

    Derived from the boundary conditions (the paper's eqs 20-21 are wrong).
    """
    h = q1 - q0
    a3 = (4.0 * h - (v1 + 3.0 * v0) * T - a0 * T * T) / (T * T * T)
    a4 = (-3.0 * h + (v1 + 2.0 * v0) * T + 0.5 * a0 * T * T) / (T * T * T * T)
    return q0, v0, 0.5 * a0, a3, a4


@_inner
def _quintic(
    q0: float, v0: float, a0: float, q1: float, v1: float, a1: float, T: float
) -> tuple[float, float, float, float, float, float]:
    """Quintic with q, q', q'' given at 0 and at T (derived; the paper's eqs 33-35 are wrong)."""
    h = q1 - q0
    T2 = T * T
    b3 = (20.0 * h - (8.0 * v1 + 12.0 * v0) * T - (3.0 * a0 - a1) * T2) / (2.0 * T2 * T)
    b4 = (-30.0 * h + (14.0 * v1 + 16.0 * v0) * T + (3.0 * a0 - 2.0 * a1) * T2) / (2.0 * T2 * T2)
    b5 = (12.0 * h - 6.0 * (v1 + v0) * T - (a0 - a1) * T2) / (2.0 * T2 * T2 * T)
    return q0, v0, 0.5 * a0, b3, b4, b5


@_jit
def quartic_into(
    q0: np.ndarray,
    v0: np.ndarray,
    a0: np.ndarray,
    q1: np.ndarray,
    v1: np.ndarray,
    T: np.ndarray,
    out: np.ndarray,
) -> None:
    """Quartic coefficients ``(M, 5)`` of ``(M,)`` boundary conditions."""
    for i in range(q0.shape[0]):
        c = _quartic(q0[i], v0[i], a0[i], q1[i], v1[i], T[i])
        for p in range(5):
            out[i, p] = c[p]


@_jit
def quintic_into(
    q0: np.ndarray,
    v0: np.ndarray,
    a0: np.ndarray,
    q1: np.ndarray,
    v1: np.ndarray,
    a1: np.ndarray,
    T: np.ndarray,
    out: np.ndarray,
) -> None:
    """Quintic coefficients ``(M, 6)`` of ``(M,)`` boundary conditions."""
    for i in range(q0.shape[0]):
        c = _quintic(q0[i], v0[i], a0[i], q1[i], v1[i], a1[i], T[i])
        for p in range(6):
            out[i, p] = c[p]


@_inner
def _via_row(
    q0: np.ndarray,
    qv: np.ndarray,
    vv: np.ndarray,
    qg: np.ndarray,
    T: np.ndarray,
    m: int,
    out: np.ndarray,
) -> None:
    """Coefficients ``(m + 1, n, 6)`` of one trajectory.

    Quartics from rest at ``q0`` through the m vias (angles ``qv``, velocities
    ``vv``, flat ``(m n)`` via-major; the acceleration carried over, eq. 22),
    then a quintic to rest at ``qg``; durations ``T`` ``(m + 1,)``.
    """
    nj = q0.shape[0]
    for j in range(nj):
        a_q, a_v, a_a = q0[j], 0.0, 0.0
        for s in range(m):
            Ts = T[s]
            c = _quartic(a_q, a_v, a_a, qv[s * nj + j], vv[s * nj + j], Ts)
            for p in range(5):
                out[s, j, p] = c[p]
            out[s, j, 5] = 0.0
            a_q, a_v = qv[s * nj + j], vv[s * nj + j]
            a_a = 2.0 * c[2] + 6.0 * c[3] * Ts + 12.0 * c[4] * Ts * Ts  # eq. 22
        c6 = _quintic(a_q, a_v, a_a, qg[j], 0.0, 0.0, T[m])
        for p in range(6):
            out[m, j, p] = c6[p]


@_jit
def via_coefficients_into(
    q_start: np.ndarray,
    q_via: np.ndarray,
    v_via: np.ndarray,
    q_goal: np.ndarray,
    T: np.ndarray,
    out: np.ndarray,
) -> None:
    """Coefficients ``(B, m + 1, n, 6)``: quartics from rest through the vias, a quintic to rest.

    Args:
        q_start: ``(B, n)``; q_via, v_via ``(B, m n)`` via-major; q_goal ``(B, n)``
            [rad, rad/s].
        T: ``(B, m + 1)`` segment durations [s].
        out: Output; quartics have a zero fifth coefficient.
    """
    m = T.shape[1] - 1
    for b in range(q_start.shape[0]):
        _via_row(q_start[b], q_via[b], v_via[b], q_goal[b], T[b], m, out[b])


@_inner
def _wrap(a: float) -> float:
    """``a`` wrapped to (-pi, pi] [rad]."""
    return math.pi - (math.pi - a) % (2.0 * math.pi)


@_inner
def _planar_ik(
    x: float,
    y: float,
    posture: np.ndarray,
    chain: tuple[np.ndarray, np.ndarray, np.ndarray],
    ee_beta: float,
    phi_fixed: float,
    sign: float,
    q: np.ndarray,
) -> bool:
    """Goal inverse kinematics of a planar n-link chain (n >= 2), in closed form.

    The posture genes fix the first k = n - 3 joints (none for n <= 3) and,
    unless ``phi_fixed`` is given (not NaN), the absolute angle phi of the
    end-effector frame.  Forward through the k fixed joints gives the origin
    p of joint a = k and the angle theta of the frame before it.  For n >= 3
    the last joint's frame angle is phi - ee_beta, so the wrist (the last
    joint's origin) is W = E - e^{i (phi - ee_beta)} t_n; for n = 2, W = E.
    The two joints a, b = a + 1 then reach W from p along their offsets
    u = t_{a+1}, v = t_{b+1} (complex, in their own frames): with
    cos psi = (|W - p|^2 - |u|^2 - |v|^2) / (2 |u| |v|), psi = sign arccos(.),
    theta_a = arg(W - p) - arg u - atan2(|v| sin psi, |u| + |v| cos psi),
    q_a = theta_a - theta - beta_a wrapped to (-pi, pi], q_b = psi - arg v +
    arg u - beta_b, and the last joint takes the rest of phi (not wrapped: phi
    is absolute).  For the paper's 3R arm (no offsets, links along +X) these
    are its eqs 3-9 with theta1 by atan2, operation for operation.

    Args:
        x, y: End-effector goal in the paper plane [m].
        posture: The posture genes (k joint angles [rad], then phi [rad]
            unless ``phi_fixed``).
        chain: ``(t_re, t_im, beta)`` of :func:`planner.model.kinematics.planar_chain`.
        ee_beta: Angle of the end-effector frame in the last joint's frame [rad].
        phi_fixed: The goal's fixed orientation [rad], or NaN (a posture gene).
        sign: +1 for ``elbow = "up"`` (psi >= 0), -1 for ``"down"``.
        q: Output ``(n,)`` [rad] (NaN where unreachable).

    Returns:
        Whether the goal is within reach for these posture genes.
    """
    t_re, t_im, beta = chain
    n = beta.shape[0]
    k = n - 3 if n >= 3 else 0
    px, py = t_re[0], t_im[0]
    theta = 0.0
    for j in range(k):
        q[j] = posture[j]
        theta += posture[j] + beta[j]
        cj, sj = math.cos(theta), math.sin(theta)
        px += cj * t_re[j + 1] - sj * t_im[j + 1]
        py += sj * t_re[j + 1] + cj * t_im[j + 1]
    a = k
    b = k + 1
    theta_c = 0.0
    if n >= 3:
        phi = phi_fixed if not math.isnan(phi_fixed) else posture[k]
        theta_c = phi - ee_beta
        cc, sc = math.cos(theta_c), math.sin(theta_c)
        wx = x - float(cc * t_re[n] - sc * t_im[n])
        wy = y - float(sc * t_re[n] + cc * t_im[n])
    else:
        wx, wy = x, y
    wx -= px
    wy -= py
    u_re, u_im, v_re, v_im = t_re[a + 1], t_im[a + 1], t_re[b + 1], t_im[b + 1]
    lu, lv = math.hypot(u_re, u_im), math.hypot(v_re, v_im)
    c2 = float((wx * wx + wy * wy - lu * lu - lv * lv) / (2.0 * lu * lv))
    if not abs(c2) <= 1.0 + 1e-12:
        for j in range(n):
            q[j] = np.nan
        return False
    psi = sign * math.acos(min(max(c2, -1.0), 1.0))
    au, av = math.atan2(u_im, u_re), math.atan2(v_im, v_re)
    ta = math.atan2(wy, wx) - au - math.atan2(lv * math.sin(psi), lu + lv * math.cos(psi))
    qa = _wrap(ta - theta - beta[a])
    qb = psi - av + au - beta[b]
    if qb > math.pi or qb <= -math.pi:
        qb = _wrap(qb)
    q[a], q[b] = qa, qb
    if n >= 3:
        q[n - 1] = theta_c - theta - beta[a] - qa - beta[b] - qb - beta[n - 1]
    return True


@_jit
def planar_ik_into(
    x: np.ndarray,
    y: np.ndarray,
    posture: np.ndarray,
    chain: tuple[np.ndarray, np.ndarray, np.ndarray],
    ee_beta: float,
    phi_fixed: float,
    sign: float,
    q: np.ndarray,
    reachable: np.ndarray,
) -> None:
    """Goal inverse kinematics (:func:`_planar_ik`) of ``(M,)`` goals into ``q`` ``(M, n)``.

    Args:
        x, y: ``(M,)`` end-effector positions [m]; posture ``(M, P)`` posture genes.
        reachable: Output ``(M,)``.
    """
    for i in range(x.shape[0]):
        reachable[i] = _planar_ik(x[i], y[i], posture[i], chain, ee_beta, phi_fixed, sign, q[i])


@_jit
def genes_trajectory_into(
    genes: np.ndarray,
    m: int,
    q_start: np.ndarray,
    goal: np.ndarray,
    chain: tuple[np.ndarray, np.ndarray, np.ndarray],
    ee_beta: float,
    phi_fixed: float,
    sign: float,
    coeffs: np.ndarray,
    durations: np.ndarray,
    reachable: np.ndarray,
) -> None:
    """Trajectories of planar chromosomes ``(B, 2 m n + m + 1 + P)``, in one pass.

    Gene layout of :class:`planner.task.chromosome.Chromosome`: via angles and
    via velocities (via-major, m n each), the m + 1 durations, the P posture
    genes.  The goal configuration is :func:`_planar_ik` of ``goal`` ``(2,)``
    at the posture genes; where it is unreachable, the start ``q_start``
    ``(n,)`` stands in.

    Args:
        coeffs: Output ``(B, m + 1, n, 6)``; durations ``(B, m + 1)``;
            reachable ``(B,)``.
    """
    nj = q_start.shape[0]
    mn = m * nj
    first = 2 * mn + m + 1
    qg = np.empty(nj)
    for b in range(genes.shape[0]):
        g = genes[b]
        ok = _planar_ik(goal[0], goal[1], g[first:], chain, ee_beta, phi_fixed, sign, qg)
        reachable[b] = ok
        if not ok:
            _copy(qg, q_start)
        for s in range(m + 1):
            durations[b, s] = g[2 * mn + s]
        _via_row(q_start, g[:mn], g[mn : 2 * mn], qg, durations[b], m, coeffs[b])


@_inner
def _sample_row(
    coeffs: np.ndarray,
    durations: np.ndarray,
    k: int,
    b: int,
    o: int,
    t: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    qdd: np.ndarray,
) -> None:
    """Sample trajectory b into row o of the outputs (see :func:`sample_into`)."""
    ns, nj = coeffs.shape[1], coeffs.shape[2]
    start = 0.0
    for s in range(ns):
        T = durations[b, s]
        count = k + 1 if s == ns - 1 else k
        for i in range(count):
            tau = T * (i / k)
            r = s * k + i
            t[o, r] = start + tau
            for j in range(nj):
                q[o, r, j], qd[o, r, j], qdd[o, r, j] = _poly(coeffs[b, s, j], tau)
        start += T


@_jit
def sample_into(
    coeffs: np.ndarray,
    durations: np.ndarray,
    k: int,
    t: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    qdd: np.ndarray,
) -> None:
    """Sample ``(B, S, n, 6)`` segments at k intervals each: ``(B, S k + 1, ...)`` outputs.

    Segment s is sampled at local times T_s i / k, i = 0..k-1 (and i = k for
    the last segment); its start time is the sum of the earlier durations.
    """
    for b in range(coeffs.shape[0]):
        _sample_row(coeffs, durations, k, b, b, t, q, qd, qdd)


@_inner
def _chain(
    q: np.ndarray,
    b: int,
    r: int,
    chain: tuple[np.ndarray, np.ndarray, np.ndarray],
    c: np.ndarray,
    s: np.ndarray,
    px: np.ndarray,
    py: np.ndarray,
    i: int,
) -> None:
    """Planar forward kinematics of configuration ``q[b, r]`` into row i of the buffers.

    p_0 = t_0, p_{j+1} = p_j + e^{i theta_j} t_{j+1}, theta_j = sum_{i <= j}
    (q_i + beta_i): points into ``px[i], py[i]`` ``(n + 1,)``, cos and sin of
    the theta_j into ``c[i], s[i]`` ``(n,)``.
    """
    t_re, t_im, beta = chain
    x, y = t_re[0], t_im[0]
    px[i, 0], py[i, 0] = x, y
    theta = 0.0
    for j in range(q.shape[2]):
        theta += q[b, r, j] + beta[j]
        cj, sj = math.cos(theta), math.sin(theta)
        c[i, j], s[i, j] = cj, sj
        x += cj * t_re[j + 1] - sj * t_im[j + 1]
        y += sj * t_re[j + 1] + cj * t_im[j + 1]
        px[i, j + 1], py[i, j + 1] = x, y


@_inner
def _clearances(
    px: np.ndarray,
    py: np.ndarray,
    obstacles: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    out: np.ndarray,
    b: int,
    r: int,
    i: int,
) -> None:
    """``out[b, r, j]``: clearance of link j to its nearest obstacle.

    Link j is the segment p_j -> p_{j+1} (row i of ``px, py``).
    """
    cx, cy, reach, inv_len2 = obstacles
    for j in range(out.shape[2]):
        ax, ay = px[i, j], py[i, j]
        ux, uy = px[i, j + 1] - ax, py[i, j + 1] - ay
        best = np.inf
        for o in range(cx.shape[0]):
            dx, dy = cx[o] - ax, cy[o] - ay
            u = (dx * ux + dy * uy) * inv_len2[j]
            u = min(max(u, 0.0), 1.0)
            dx -= u * ux
            dy -= u * uy
            best = min(best, math.sqrt(dx * dx + dy * dy) - reach[o])
        out[b, r, j] = best


@_inner
def _gravity(
    px: np.ndarray,
    c: np.ndarray,
    s: np.ndarray,
    body: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float],
    out: np.ndarray,
    b: int,
    r: int,
    i: int,
) -> None:
    """``out[b, r, j] = g sum_{k >= j} m_k (x_k - x_j)``, x_k body k's centre-of-mass x.

    Kinematics from row i of the :func:`_chain` buffers.
    """
    mass, lever_re, lever_im, _, g = body
    moment = 0.0
    mass_out = 0.0
    for j in range(out.shape[2] - 1, -1, -1):
        moment += mass[j] * (px[i, j] + c[i, j] * lever_re[j] - s[i, j] * lever_im[j])
        mass_out += mass[j]
        out[b, r, j] = g * (moment - px[i, j] * mass_out)


@_inner
def _inverse_dynamics(
    q: np.ndarray,
    qd: np.ndarray,
    qdd: np.ndarray,
    b: int,
    r: int,
    px: np.ndarray,
    py: np.ndarray,
    c: np.ndarray,
    s: np.ndarray,
    body: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float],
    scratch: np.ndarray,
    out: np.ndarray,
    i: int,
) -> None:
    """Planar Newton-Euler: ``out[b, r]`` = tau of ``(q, q', q'')[b, r]`` [N·m].

    Forward, with the base accelerating at g upward (gravity): joint j's
    origin p_j accelerates at a_j = a_{j-1} + alpha_{j-1} k x r - omega_{j-1}^2 r
    (r = p_j - p_{j-1}), body j's centre of mass at a_j + alpha_j k x c_j -
    omega_j^2 c_j.  Backward: F_j = m_j a_cj + F_{j+1} and the moment about
    p_j, tau_j = I_j alpha_j + c_j x m_j a_cj + (p_{j+1} - p_j) x F_{j+1} +
    tau_{j+1} (I_j about the plane normal through the centre of mass).
    ``px, py, c, s`` (row i) come from :func:`_chain`; ``scratch`` is ``(5, n)``.
    """
    mass, lever_re, lever_im, inertia, g = body
    n = q.shape[2]
    ax, ay = 0.0, g
    w = al = 0.0
    for j in range(n):
        if j > 0:
            rx, ry = px[i, j] - px[i, j - 1], py[i, j] - py[i, j - 1]
            ax += -al * ry - w * w * rx
            ay += al * rx - w * w * ry
        w += qd[b, r, j]
        al += qdd[b, r, j]
        cx = c[i, j] * lever_re[j] - s[i, j] * lever_im[j]
        cy = s[i, j] * lever_re[j] + c[i, j] * lever_im[j]
        scratch[0, j], scratch[1, j] = cx, cy
        scratch[2, j] = mass[j] * (ax - al * cy - w * w * cx)
        scratch[3, j] = mass[j] * (ay + al * cx - w * w * cy)
        scratch[4, j] = al
    fx = fy = moment = 0.0
    for j in range(n - 1, -1, -1):
        if j < n - 1:
            moment += (px[i, j + 1] - px[i, j]) * fy - (py[i, j + 1] - py[i, j]) * fx
        mfx, mfy = scratch[2, j], scratch[3, j]
        moment += inertia[j] * scratch[4, j] + scratch[0, j] * mfy - scratch[1, j] * mfx
        fx += mfx
        fy += mfy
        out[b, r, j] = moment


@_jit
def planar_torques_into(
    q: np.ndarray,
    qd: np.ndarray,
    qdd: np.ndarray,
    chain: tuple[np.ndarray, np.ndarray, np.ndarray],
    body: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float],
    out: np.ndarray,
) -> None:
    """Inverse dynamics ``(B, N, n)`` of planar-arm states ``(B, N, n)`` [N·m]."""
    n = q.shape[2]
    c, s, px, py = np.empty((1, n)), np.empty((1, n)), np.empty((1, n + 1)), np.empty((1, n + 1))
    scratch = np.empty((5, n))
    for b in range(q.shape[0]):
        for r in range(q.shape[1]):
            _chain(q, b, r, chain, c, s, px, py, ZERO)
            _inverse_dynamics(q, qd, qdd, b, r, px, py, c, s, body, scratch, out, ZERO)


@_jit
def planar_points_into(
    q: np.ndarray, chain: tuple[np.ndarray, np.ndarray, np.ndarray], pts: np.ndarray
) -> None:
    """Points ``(B, N, n + 1, 2)`` of configurations ``(B, N, n)``."""
    n = q.shape[2]
    c, s, px, py = np.empty((1, n)), np.empty((1, n)), np.empty((1, n + 1)), np.empty((1, n + 1))
    for b in range(q.shape[0]):
        for r in range(q.shape[1]):
            _chain(q, b, r, chain, c, s, px, py, ZERO)
            for j in range(n + 1):
                pts[b, r, j, 0], pts[b, r, j, 1] = px[0, j], py[0, j]


@_jit
def link_clearances_into(
    pts: np.ndarray,
    obstacles: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    out: np.ndarray,
) -> None:
    """Clearances ``(B, N, n)`` of points ``(B, N, n + 1, 2)``."""
    n = out.shape[2]
    px, py = np.empty((1, n + 1)), np.empty((1, n + 1))
    for b in range(pts.shape[0]):
        for r in range(pts.shape[1]):
            for j in range(n + 1):
                px[0, j], py[0, j] = pts[b, r, j, 0], pts[b, r, j, 1]
            _clearances(px, py, obstacles, out, b, r, ZERO)


@_jit
def planar_gravity_into(
    q: np.ndarray,
    chain: tuple[np.ndarray, np.ndarray, np.ndarray],
    body: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float],
    out: np.ndarray,
) -> None:
    """Gravity torques ``(B, N, n)`` of configurations ``(B, N, n)`` [N·m]."""
    n = q.shape[2]
    c, s, px, py = np.empty((1, n)), np.empty((1, n)), np.empty((1, n + 1)), np.empty((1, n + 1))
    for b in range(q.shape[0]):
        for r in range(q.shape[1]):
            _chain(q, b, r, chain, c, s, px, py, ZERO)
            _gravity(px, c, s, body, out, b, r, ZERO)


@_jit
def search_samples(
    coeffs: np.ndarray,
    durations: np.ndarray,
    k: int,
    chain: tuple[np.ndarray, np.ndarray, np.ndarray],
    obstacles: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    body: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float],
    lower: np.ndarray,
    upper: np.ndarray,
    delta: float,
    band: float,
    contact: float,
    t: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    qdd: np.ndarray,
    gravity: np.ndarray,
    link: np.ndarray,
    nearest: np.ndarray,
    sums: np.ndarray,
    tau: np.ndarray,
    start: int,
    stop: int,
    step: int,
) -> None:
    """Sample B planar-arm trajectories and reduce what the search needs, in one pass.

    Args:
        coeffs: ``(B, S, n, 6)`` segment coefficients; durations ``(B, S)`` [s].
        k: Intervals per segment (N = S k + 1 samples).
        chain: ``(t_re, t_im, beta)`` of the planar chain.
        obstacles: ``(cx, cy, reach, inv_len2)``: obstacle centres and reaches
            [m], and 1 / link length^2 per link.
        body: ``(mass, lever_re, lever_im, inertia, g)`` of the bodies
            (:class:`planner.planar.dynamics.PlanarDynamics`).
        lower, upper: ``(n,)`` joint limits [rad].
        delta: Clearance margin [m].
        band: Samples with ``|nearest| <= band`` are counted as near contact.
        contact: Violation of a sample in contact, on top of its depth [m].
        t, q, qd, qdd, gravity, link, nearest: Outputs ``(B, N[, n])``: times,
            samples, gravity torques [N·m], link clearances and their minimum [m].
        sums: Output ``(B, ROW_SUMS)``: joint-limit excess [rad]; clearance
            margin sum_{samples, links} max(0, delta - d) [m]; contact depth
            sum over touching samples of (contact + sum_links max(0, -d)) [m];
            samples touching (some d < 0); f_theta [rad]; f_traj [m]; samples
            with nearest < -band; samples with |nearest| <= band.
        tau: Output ``(B, N, n)``: the planar Newton-Euler torques [N·m]
            (:func:`_inverse_dynamics`) of the rows within the joint limits,
            clearance margin and contact free (NaN for the others), or an
            empty array for none.
        start, stop, step: The trajectories computed, ``range(start, stop, step)``
            (:func:`planner.parallel.run_parts` deals them to threads).
    """
    nb, nn, nj = q.shape
    dynamics = tau.shape[0] == nb
    rows = nn if dynamics else 1  # the row's kinematics, kept for its torques
    c, s = np.empty((rows, nj)), np.empty((rows, nj))
    px, py = np.empty((rows, nj + 1)), np.empty((rows, nj + 1))
    scratch = np.empty((5, nj))
    for b in range(start, stop, step):
        _row_pass(
            coeffs, durations, k, b, b, chain, obstacles, body, lower, upper, delta, band,
            contact, t, q, qd, qdd, gravity, link, nearest, sums, tau, dynamics,
            c, s, px, py, scratch,
        )  # fmt: skip


@_inner  # one row's work: compiled once for its two callers
def _row_pass(
    coeffs: np.ndarray,
    durations: np.ndarray,
    k: int,
    b: int,
    o: int,
    chain: tuple[np.ndarray, np.ndarray, np.ndarray],
    obstacles: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    body: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float],
    lower: np.ndarray,
    upper: np.ndarray,
    delta: float,
    band: float,
    contact: float,
    t: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    qdd: np.ndarray,
    gravity: np.ndarray,
    link: np.ndarray,
    nearest: np.ndarray,
    sums: np.ndarray,
    tau: np.ndarray,
    dynamics: bool,
    c: np.ndarray,
    s: np.ndarray,
    px: np.ndarray,
    py: np.ndarray,
    scratch: np.ndarray,
) -> None:
    """Trajectory b of :func:`search_samples` into row o of its outputs.

    ``c, s, px, py`` hold the kinematics of every sample (``(N, .)``) when
    ``dynamics``, else of one (``(1, .)``).
    """
    nn, nj = q.shape[1], q.shape[2]
    _sample_row(coeffs, durations, k, b, o, t, q, qd, qdd)
    excess = margin = depth_sum = f_theta = f_traj = 0.0
    touching = hit = near = 0
    ee_x = ee_y = 0.0
    for r in range(nn):
        i = r if dynamics else 0
        _chain(q, o, r, chain, c, s, px, py, i)
        _gravity(px, c, s, body, gravity, o, r, i)
        _clearances(px, py, obstacles, link, o, r, i)
        depth = 0.0
        low = np.inf
        for j in range(nj):
            d = link[o, r, j]
            low = min(low, d)
            if d < 0.0:
                depth -= d
            if d < delta:
                margin += delta - d
            x = q[o, r, j]
            if x < lower[j]:
                excess += lower[j] - x
            if x > upper[j]:
                excess += x - upper[j]
            if r > 0:
                f_theta += abs(x - q[o, r - 1, j])
        nearest[o, r] = low
        if depth > 0.0:
            touching += 1
            depth_sum += contact + depth
        if low < -band:
            hit += 1
        elif low <= band:
            near += 1
        x, y = px[i, nj], py[i, nj]
        if r > 0:
            f_traj += math.sqrt((x - ee_x) * (x - ee_x) + (y - ee_y) * (y - ee_y))
        ee_x, ee_y = x, y
    if dynamics:
        if excess == 0.0 and margin == 0.0 and hit == 0:
            for r in range(nn):
                _inverse_dynamics(q, qd, qdd, o, r, px, py, c, s, body, scratch, tau, r)
        else:
            for r in range(nn):
                for j in range(nj):
                    tau[o, r, j] = np.nan
    sums[o, EXCESS] = excess
    sums[o, MARGIN] = margin
    sums[o, DEPTH] = depth_sum
    sums[o, TOUCHING] = touching
    sums[o, F_THETA] = f_theta
    sums[o, F_TRAJ] = f_traj
    sums[o, HIT] = hit
    sums[o, NEAR] = near


@_inner
def _scale_bounds(
    v: np.ndarray,
    T: np.ndarray,
    b: int,
    velocity: tuple[float, float],
    duration: tuple[float, float],
) -> tuple[float, float]:
    """Time scales s in ``[lo, hi]`` keep row b's T s and v / s within their bounds."""
    vlo, vhi = velocity
    tlo, thi = duration
    low, high = 0.0, np.inf
    for s in range(T.shape[1]):
        low = max(low, tlo / T[b, s])
        high = min(high, thi / T[b, s])
    for i in range(v.shape[1]):
        x = v[b, i]
        if x > 0.0:  # x / s <= vhi  ->  s >= x / vhi;  x / s >= vlo > 0  ->  s <= x / vlo
            low = max(low, x / vhi if vhi > 0.0 else np.inf)
            if vlo > 0.0:
                high = min(high, x / vlo)
        elif x < 0.0:  # x / s >= vlo  ->  s >= x / vlo;  x / s <= vhi < 0  ->  s <= x / vhi
            low = max(low, x / vlo if vlo < 0.0 else np.inf)
            if vhi < 0.0:
                high = min(high, x / vhi)
        elif vlo > 0.0 or vhi < 0.0:  # 0 is out of bounds at every scale
            low = np.inf
    return low, high


@_jit
def time_scale_bounds_into(
    v: np.ndarray,
    T: np.ndarray,
    velocity: tuple[float, float],
    duration: tuple[float, float],
    lo: np.ndarray,
    hi: np.ndarray,
) -> None:
    """Range ``[lo, hi]`` ``(B,)`` of time scales s keeping T s and v / s in their bounds.

    Args:
        v: ``(B, mn)`` via velocities [rad/s]; T ``(B, S)`` durations [s].
        velocity, duration: (lower, upper) gene bounds.
        lo, hi: Outputs; lo > hi where no scale keeps the genes in bounds.
    """
    for b in range(v.shape[0]):
        lo[b], hi[b] = _scale_bounds(v, T, b, velocity, duration)


@_jit
def search_values_into(
    search: np.ndarray,
    fit: np.ndarray,
    need: np.ndarray,
    f_theta: np.ndarray,
    f_traj: np.ndarray,
    reachable: np.ndarray,
    durations: np.ndarray,
    tau: np.ndarray,
    tau_at: np.ndarray,
    gravity: np.ndarray,
    gravity_at: np.ndarray,
    genes: np.ndarray,
    columns: tuple[int, int, int, int],
    bounds: tuple[tuple[float, float], tuple[float, float]],
    limits: np.ndarray,
    target: np.ndarray,
    rounding: float,
    repair: bool,
    floor: np.ndarray,
    weights: tuple[float, float, float, float],
    table: np.ndarray,
    max_abs: np.ndarray,
    max_abs_repaired: np.ndarray,
    scaled: np.ndarray,
) -> None:
    """Exact evaluation, repair and search values of B sampled trajectories.

    What :class:`~planner.search.evaluator.SearchEvaluator` makes of a
    sampling pass and of the torques of the rows that need them: the repair
    (:func:`_repair_row`) and every index, in one pass.

    Args:
        search: ``(B,)`` search violation before torques (margins, contacts,
            joint-limit excess).
        fit: ``(B,)`` :attr:`~planner.task.objective.BatchEvaluation.violation`
            where reachable.
        need: ``(B,)`` the rows whose torques are known, to be repaired
            (reachable ones; for an exact evaluation those free of contact and
            within the joint limits, the ones with F_fit > 0).
        f_theta, f_traj: ``(B,)`` joint travel [rad] and path length [m].
        reachable: ``(B,)`` goal reachable.
        durations: ``(B, S)`` segment durations [s].
        tau: ``(., N, n)`` torques [N·m]; row b's are ``tau[tau_at[b]]``
            (read only for the rows that need them).
        gravity: ``(., N, n)`` gravity torques [N·m], at ``gravity_at[b]``.
        genes: ``(B, size)`` chromosomes; ``columns`` ``(v0, v1, t0, t1)``: the
            via-velocity columns ``v0:v1`` and the duration columns ``t0:t1``.
        bounds, limits, target, rounding, repair: As for :func:`_repair_row`.
        floor: ``(B,)`` the smallest time scale of each row's repair
            (:func:`_repair_row`).
        weights: (torque, joint distance, path length, time) of F_penalty.
        table: Output ``(SEARCH_VALUES, B)``: rows ``EV_*`` of the exact
            :class:`~planner.task.objective.BatchEvaluation` (f_theta, f_traj NaN
            and violation inf where unreachable), ``R_*`` of the repaired
            chromosome's, ``S_*`` the search violation and penalty (inf where
            unreachable, and where not computed).
        max_abs, max_abs_repaired: Outputs ``(B, n)``: peak |tau| before and
            after the repair (NaN where not computed) [N·m].
        scaled: Output ``(B, size)``: the repaired chromosomes.
    """
    v0, v1, t0, t1 = columns
    v, T = genes[:, v0:v1], genes[:, t0:t1]
    w_torque, w_joint, w_path, w_time = weights
    nj = max_abs.shape[1]
    rep = np.empty((search.shape[0], REPAIR_SUMS))
    for b in range(search.shape[0]):
        reach = reachable[b]
        has_torques = need[b]
        found = search[b]
        t_total = 0.0
        for s in range(durations.shape[1]):
            t_total += durations[b, s]
        path = w_joint * f_theta[b] + w_path * f_traj[b]
        scale = 1.0
        f1 = f2 = np.nan
        if has_torques:
            _repair_row(
                tau, tau_at[b], gravity, gravity_at[b], v, T, b, bounds, limits, target,
                rounding, repair, floor[b], max_abs, max_abs_repaired, rep, b,
            )  # fmt: skip
            scale, f1, f2 = rep[b, SCALE], rep[b, F_TORQUE], rep[b, F_TORQUE_REPAIRED]
            found = found + rep[b, TORQUE_VIOLATION]
        else:
            for j in range(nj):
                max_abs[b, j] = max_abs_repaired[b, j] = np.nan
        penalty = w_torque * f1 + path + w_time * t_total if reach else np.inf
        searched = w_torque * f2 + path + w_time * t_total * scale if has_torques else np.inf
        repaired = searched if has_torques else penalty
        table[EV_T_TOTAL, b] = t_total
        table[EV_F_THETA, b] = f_theta[b] if reach else np.nan
        table[EV_F_TRAJ, b] = f_traj[b] if reach else np.nan
        table[EV_F_TORQUE, b] = f1
        table[EV_PENALTY, b] = penalty
        table[EV_FITNESS, b] = 1.0 / penalty if has_torques else 0.0
        table[EV_VIOLATION, b] = fit[b] if reach else np.inf
        table[R_T_TOTAL, b] = t_total * scale
        table[R_F_TORQUE, b] = f2
        table[R_PENALTY, b] = repaired
        table[R_FITNESS, b] = 1.0 / repaired if has_torques else 0.0
        table[S_VIOLATION, b] = found if reach else np.inf
        table[S_PENALTY, b] = searched
        for d in range(genes.shape[1]):
            x = genes[b, d]
            if v0 <= d < v1:
                x = x / scale
            elif t0 <= d < t1:
                x = x * scale
            scaled[b, d] = x


@_inner
def _repair_row(
    tau: np.ndarray,
    tb: int,
    gravity: np.ndarray,
    b: int,
    v: np.ndarray,
    T: np.ndarray,
    vb: int,
    bounds: tuple[tuple[float, float], tuple[float, float]],
    limits: np.ndarray,
    target: np.ndarray,
    rounding: float,
    repair: bool,
    floor: float,
    max_abs: np.ndarray,
    max_abs_repaired: np.ndarray,
    out: np.ndarray,
    i: int,
) -> None:
    """Time-scaling repair of one sampled trajectory (see :func:`~.search.repair_scale`).

    With D = tau - G, the smallest s with |D / s^2 + G| <= target everywhere
    is 1 / sqrt(min u), u = (target - sign(D) G) / |D| over samples with D != 0;
    s is clipped to the range that keeps the genes in bounds (1 where that is
    empty, or without ``repair``).

    Args:
        tau: ``(., N, n)`` torques at s = 1 [N·m]; the trajectory's are ``tau[tb]``.
        gravity: ``(., N, n)`` gravity torques [N·m]; the trajectory's are
            ``gravity[b]``.
        v, T: Via velocities and durations of the genes; the trajectory's are row vb.
        bounds: (velocity, duration) gene bounds, each (lower, upper).
        limits, target: ``(n,)`` torque limits and the repair's target [N·m].
        rounding: Relative tolerance of the repaired torques against the target.
        repair: Apply the repair (else s = 1).
        floor: Smallest s the repair may choose (the joint-velocity limits':
            peak |q'| / limit; 0 for none).
        max_abs, max_abs_repaired: Outputs, row i ``(n,)``: peak |tau| at s = 1
            and after the repair [N·m].
        out: Output, row i ``(REPAIR_SUMS,)``: s; f_torque at s = 1 and after the
            repair [N·m]; sum of (|tau| - target (1 + rounding))^+ / limit
            after the repair.
    """
    nn, nj = tau.shape[1], tau.shape[2]
    u_min = np.inf
    f1 = 0.0
    for j in range(nj):
        max_abs[i, j] = 0.0
    for r in range(nn):
        for j in range(nj):
            x = tau[tb, r, j]
            a = abs(x)
            if a > max_abs[i, j]:
                max_abs[i, j] = a
            if a > limits[j]:
                f1 += a - limits[j]
            d = x - gravity[b, r, j]
            if d != 0.0:
                sign = 1.0 if d > 0.0 else -1.0
                u_min = min(u_min, (target[j] - sign * gravity[b, r, j]) / abs(d))
    s = 1.0
    lo, hi = _scale_bounds(v, T, vb, bounds[0], bounds[1])
    if repair and lo <= hi:
        s = 1.0 / math.sqrt(u_min) if u_min > 0.0 else np.inf
        s = min(max(max(s, floor), lo), hi)
    inv = 1.0 / (s * s)
    f2 = viol = 0.0
    for j in range(nj):
        max_abs_repaired[i, j] = 0.0
    for r in range(nn):
        for j in range(nj):
            x = tau[tb, r, j]
            if inv != 1.0:
                g = gravity[b, r, j]
                x = (x - g) * inv + g
            a = abs(x)
            if a > max_abs_repaired[i, j]:
                max_abs_repaired[i, j] = a
            if a > limits[j]:
                f2 += a - limits[j]
            e = a - target[j] * (1.0 + rounding)
            if e > 0.0:
                viol += e / limits[j]
    out[i, SCALE] = s
    out[i, F_TORQUE] = f1
    out[i, F_TORQUE_REPAIRED] = f2
    out[i, TORQUE_VIOLATION] = viol


@_jit
def screen_into(
    coeffs: np.ndarray,
    durations: np.ndarray,
    k: int,
    reachable: np.ndarray,
    chain: tuple[np.ndarray, np.ndarray, np.ndarray],
    obstacles: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    body: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float],
    lower: np.ndarray,
    upper: np.ndarray,
    delta: float,
    contact: float,
    v: np.ndarray,
    T: np.ndarray,
    bounds: tuple[tuple[float, float], tuple[float, float]],
    limits: np.ndarray,
    target: np.ndarray,
    rounding: float,
    repair: bool,
    weights: tuple[float, float, float, float],
    violation: np.ndarray,
    penalty: np.ndarray,
    start: int,
    stop: int,
    step: int,
) -> None:
    """Coarse search values of planar-arm trajectories in one pass (the screening).

    For each trajectory ``b = start, start + step, ... < stop``:
    :func:`search_samples`'s pass at k intervals per segment with the
    closed-form torques (contact where a clearance is < 0), then, for those
    free of contact, margin and joint-limit excess, the repair
    (:func:`_repair_row`).  ``violation`` gets excess + margin + contact per
    sample in contact (+ the repaired torque excess), ``penalty`` F_penalty
    of the repaired plan with ``weights`` (torque, joint distance, path
    length, time), inf where not computed; both inf where not ``reachable``.
    """
    nn, nj = coeffs.shape[1] * k + 1, coeffs.shape[2]
    t, nearest = np.empty((1, nn)), np.empty((1, nn))
    q, qd, qdd = np.empty((1, nn, nj)), np.empty((1, nn, nj)), np.empty((1, nn, nj))
    gravity, link, tau = np.empty((1, nn, nj)), np.empty((1, nn, nj)), np.empty((1, nn, nj))
    c, s = np.empty((nn, nj)), np.empty((nn, nj))
    px, py = np.empty((nn, nj + 1)), np.empty((nn, nj + 1))
    scratch = np.empty((5, nj))  # Newton-Euler
    sums, rep = np.empty((1, ROW_SUMS)), np.empty((1, REPAIR_SUMS))
    max_abs, max_abs_repaired = np.empty((1, nj)), np.empty((1, nj))
    w_torque, w_joint, w_path, w_time = weights
    for b in range(start, stop, step):
        violation[b] = penalty[b] = np.inf
        if not reachable[b]:
            continue
        _row_pass(
            coeffs, durations, k, b, ZERO, chain, obstacles, body, lower, upper, delta, 0.0,
            contact, t, q, qd, qdd, gravity, link, nearest, sums, tau, TRUE,
            c, s, px, py, scratch,
        )  # fmt: skip
        found = sums[0, EXCESS] + sums[0, MARGIN] + contact * sums[0, HIT]
        violation[b] = found
        if found != 0.0:
            continue
        _repair_row(
            tau, ZERO, gravity, ZERO, v, T, b, bounds, limits, target, rounding, repair, 0.0,
            max_abs, max_abs_repaired, rep, ZERO,
        )  # fmt: skip
        violation[b] = found + rep[0, TORQUE_VIOLATION]
        total = 0.0
        for i in range(durations.shape[1]):
            total += durations[b, i]
        penalty[b] = (
            w_torque * rep[0, F_TORQUE_REPAIRED]
            + w_joint * sums[0, F_THETA]
            + w_path * sums[0, F_TRAJ]
            + w_time * total * rep[0, SCALE]
        )


@_jit
def de_trials_into(
    x: np.ndarray,
    f: np.ndarray,
    cr: np.ndarray,
    r1: np.ndarray,
    r2: np.ndarray,
    guide: np.ndarray,
    u: np.ndarray,
    forced: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    out: np.ndarray,
) -> None:
    """Differential-evolution trial vectors, current-to-pbest/1/bin with bounce-back.

    v_i = x_i + F_i (x_guide_i - x_i) + F_i (x_r1_i - x_r2_i); gene d of trial
    i is v_id where ``u[i, d] < cr[i]`` or ``d == forced[i]``, else x_id; a
    gene beyond a bound is put halfway between the parent's and the bound.

    Args:
        x: ``(m, D)`` population; f, cr ``(m,)`` scale factors and crossover
            rates; r1, r2, guide ``(m,)`` member indices; u ``(m, D)`` uniform
            draws; forced ``(m,)`` gene taken from v in any case.
        lo, hi: ``(D,)`` gene bounds.
        out: Output ``(m, D)``.
    """
    for i in range(x.shape[0]):
        a, b, g, fi = r1[i], r2[i], guide[i], f[i]
        for d in range(x.shape[1]):
            xi = x[i, d]
            v = xi
            if u[i, d] < cr[i] or d == forced[i]:
                v = xi + fi * (x[g, d] - xi) + fi * (x[a, d] - x[b, d])
            if v < lo[d]:
                v = 0.5 * (lo[d] + xi)
            elif v > hi[d]:
                v = 0.5 * (hi[d] + xi)
            out[i, d] = v


@_jit
def beats_into(
    v1: np.ndarray, p1: np.ndarray, v2: np.ndarray, p2: np.ndarray, ties: bool, out: np.ndarray
) -> None:
    """Deb's rules elementwise: does individual 1 beat individual 2 (or tie, with ``ties``)?

    The smaller violation wins; between feasible ones (violation 0) the
    smaller penalty, a NaN penalty counting as +inf; infeasible ones with equal
    violations tie.
    """
    for i in range(out.shape[0]):
        a, b = v1[i], v2[i]
        if a != b:
            out[i] = a < b
            continue
        if a == 0.0:
            x, y = p1[i], p2[i]
            x = np.inf if x != x else x
            y = np.inf if y != y else y
            out[i] = x <= y if ties else x < y
        else:
            out[i] = ties


@_inner
def _interval_low(
    qa: np.ndarray,
    qb: np.ndarray,
    da: np.ndarray,
    db: np.ndarray,
    rho: np.ndarray,
    out: np.ndarray,
) -> None:
    """Lower bounds ``(n,)`` of each link's clearance over an interval [m].

    min(d_a, d_b, (d_a + d_b - B) / 2), B = sum_i |q_b,i - q_a,i| rho[i, link]:
    the clearance changes no faster than the link's points move.
    """
    n = qa.shape[0]
    for link in range(n):
        travel = 0.0
        for i in range(n):
            travel += abs(qb[i] - qa[i]) * rho[i, link]
        out[link] = min(min(da[link], db[link]), 0.5 * (da[link] + db[link] - travel))


@_jit
def between_samples(
    coeffs: np.ndarray,
    durations: np.ndarray,
    k: int,
    q: np.ndarray,
    link: np.ndarray,
    rho: np.ndarray,
    chain: tuple[np.ndarray, np.ndarray, np.ndarray],
    obstacles: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    delta: float,
    levels: np.ndarray,
    out: np.ndarray,
    start: int,
    stop: int,
    step: int,
) -> None:
    """Violation of the clearance margin between the samples, ``(B,)`` [m].

    A link whose points move at most B over an interval keeps a clearance of
    at least min(d_a, d_b, (d_a + d_b - B) / 2) there, B from the joint
    increments and the chain reach ``rho`` (:func:`planner.model.certification.chain_reach`).
    An interval whose bound is below delta for some link is cut into
    ``levels[0]`` pieces (new clearances at the cuts); each piece whose ends
    keep delta and whose bound is still below it is cut into ``levels[1]``,
    and so on.  The violation adds max(0, delta - d) at every new point and
    max(0, delta - bound) per link for the pieces left below delta after the
    last level.

    Args:
        coeffs, durations, k: The trajectories and the sampling of ``q``.
        q: ``(B, N, n)`` samples; link ``(B, N, n)`` their link clearances [m].
        rho: ``(n, n)`` chain reach [m].
        chain, obstacles: As for :func:`search_samples`.
        delta: Clearance margin [m].
        levels: Pieces per cut at each level (each >= 2).
        out: Output ``(B,)``.
        start, stop, step: The trajectories computed, ``range(start, stop, step)``
            (:func:`planner.parallel.run_parts` deals them to threads).
    """
    nn, nj = q.shape[1], q.shape[2]
    depth = levels.shape[0]
    cap = 1
    for m in levels:
        cap += m
    # a depth-first stack of intervals: times, level, end samples and clearances
    s_lo = np.empty(cap)
    s_hi = np.empty(cap)
    s_lev = np.empty(cap, dtype=np.int64)
    s_q = np.empty((cap, 2, nj))
    s_d = np.empty((cap, 2, nj))
    low = np.empty(nj)
    q_mid = np.empty((1, 1, nj))
    d_mid3 = np.empty((1, 1, nj))
    d_mid = d_mid3[0, 0]
    c, s = np.empty((1, nj)), np.empty((1, nj))
    px, py = np.empty((1, nj + 1)), np.empty((1, nj + 1))
    q_prev = np.empty(nj)
    d_prev = np.empty(nj)
    q_end = np.empty(nj)
    d_end = np.empty(nj)
    for b in range(start, stop, step):
        total = 0.0
        for r in range(nn - 1):
            _interval_low(q[b, r], q[b, r + 1], link[b, r], link[b, r + 1], rho, low)
            below = False
            for j in range(nj):
                below = below or low[j] < delta
            if not below:
                continue
            seg = r // k
            h = durations[b, seg] / k
            s_lo[0] = (r % k) * h
            s_hi[0] = s_lo[0] + h
            s_lev[0] = 0
            _copy(s_q[0, 0], q[b, r])
            _copy(s_q[0, 1], q[b, r + 1])
            _copy(s_d[0, 0], link[b, r])
            _copy(s_d[0, 1], link[b, r + 1])
            top = 1
            while top > 0:
                top -= 1
                lo, hi, lev = s_lo[top], s_hi[top], s_lev[top]
                if lev == depth:  # left below delta after the last level
                    _interval_low(s_q[top, 0], s_q[top, 1], s_d[top, 0], s_d[top, 1], rho, low)
                    for j in range(nj):
                        if low[j] < delta:
                            total += delta - low[j]
                    continue
                m = levels[lev]
                width = (hi - lo) / m
                _copy(q_prev, s_q[top, 0])
                _copy(d_prev, s_d[top, 0])
                _copy(q_end, s_q[top, 1])
                _copy(d_end, s_d[top, 1])
                for p in range(m):
                    if p < m - 1:
                        tau = lo + (hi - lo) * ((p + 1) / m)
                        for j in range(nj):
                            q_mid[0, 0, j] = _poly(coeffs[b, seg, j], tau)[0]
                        _chain(q_mid, ZERO, ZERO, chain, c, s, px, py, ZERO)
                        _clearances(px, py, obstacles, d_mid3, ZERO, ZERO, ZERO)
                        for j in range(nj):
                            if d_mid[j] < delta:
                                total += delta - d_mid[j]
                    else:
                        _copy(q_mid[0, 0], q_end)
                        _copy(d_mid, d_end)
                    _interval_low(q_prev, q_mid[0, 0], d_prev, d_mid, rho, low)
                    ends_ok = True
                    below = False
                    for j in range(nj):
                        ends_ok = ends_ok and d_prev[j] >= delta and d_mid[j] >= delta
                        below = below or low[j] < delta
                    if ends_ok and below:
                        s_lo[top] = lo + p * width
                        s_hi[top] = s_lo[top] + width
                        s_lev[top] = lev + 1
                        _copy(s_q[top, 0], q_prev)
                        _copy(s_q[top, 1], q_mid[0, 0])
                        _copy(s_d[top, 0], d_prev)
                        _copy(s_d[top, 1], d_mid)
                        top += 1
                    _copy(q_prev, q_mid[0, 0])
                    _copy(d_prev, d_mid)
        out[b] = total


#: Kernels every plan on the planar backend runs: what :func:`cached` looks for.
PLAN_KERNELS = (
    "beats_into",
    "between_samples",
    "de_trials_into",
    "genes_trajectory_into",
    "planar_ik_into",
    "planar_points_into",
    "sample_into",
    "screen_into",
    "search_samples",
    "search_values_into",
    "time_scale_bounds_into",
    "via_coefficients_into",
)
#: :data:`PLAN_KERNELS` in two groups for :func:`compile_kernels` in two
#: processes: the first, this process's, holds the three kernels that share
#: the big inner functions (``_row_pass``, ``_repair_row``); the second, the
#: other process's, all the rest (about as long to compile, measured:
#: docs/performance.md).  Each is compiled in this order: the second group
#: starts with kernels that share no inner function with the first's, so that
#: when it reaches those that do (``_poly``, ``_chain``, ``_clearances``,
#: ``_sample_row``), it may load them from the cache the first has written.
COMPILE_GROUPS = (
    ("search_samples", "screen_into", "search_values_into"),
    ("genes_trajectory_into", "planar_ik_into", "via_coefficients_into",
     "time_scale_bounds_into", "de_trials_into", "beats_into", "between_samples",
     "planar_points_into", "sample_into"),
)  # fmt: skip


def cached() -> bool:
    """Whether numba's cache holds the kernels a plan runs (False: the next plan compiles them).

    Looks for the cache index of each of :data:`PLAN_KERNELS`; True when that
    cannot be told.
    """

    def there(name: str) -> bool:
        return os.path.exists(globals()[name]._cache._cache_file._index_path)

    try:
        return all(map(there, PLAN_KERNELS))
    except AttributeError:  # pragma: no cover - another numba's private layout
        return True


def signatures() -> dict[str, tuple[Any, ...]]:
    """The argument types a plan passes each of :data:`PLAN_KERNELS` (numba types).

    :func:`compile_kernels` compiles these ahead of a plan; tests/test_kernels.py
    checks that a plan after it compiles nothing more (a signature that no
    longer matches its kernel's arguments fails there).
    """
    from numba import types as nt

    from planner.model.kinematics import PlanarChain

    f8, i8, b1 = nt.float64, nt.int64, nt.boolean

    def a(nd: int, dtype: Any = f8, layout: Any = "C", readonly: bool = False) -> Any:
        return nt.Array(dtype, nd, layout, readonly=readonly)

    f1, f2, f3, f4 = a(1), a(2), a(3), a(4)
    i1, bool1 = a(1, i8), a(1, b1)
    chain = nt.NamedUniTuple(a(1, readonly=True), 3, PlanarChain)
    obstacles = nt.UniTuple(f1, 4)
    body = nt.Tuple((f1, f1, f1, f1, f8))
    bounds = nt.UniTuple(nt.UniTuple(f8, 2), 2)
    weights = nt.UniTuple(f8, 4)
    rows = (i8, i8, i8)
    # fmt: off
    return {
        "beats_into": (f1, f1, f1, f1, b1, bool1),
        "between_samples": (f4, f2, i8, f3, f3, f2, chain, obstacles, f8, i1, f1, *rows),
        "de_trials_into": (
            f2, f1, f1, i1, i1, i1, f2, i1, a(1, readonly=True), a(1, readonly=True), f2,
        ),
        "genes_trajectory_into": (f2, i8, f1, f1, chain, f8, f8, f8, f4, f2, bool1),
        "planar_ik_into": (f1, f1, f2, chain, f8, f8, f8, f2, bool1),
        "planar_points_into": (f3, chain, f4),
        "sample_into": (f4, f2, i8, f2, f3, f3, f3),
        "screen_into": (
            f4, f2, i8, bool1, chain, obstacles, body, f1, f1, f8, f8, a(2, layout="A"),
            a(2, layout="A"), bounds, f1, f1, f8, b1, weights, f1, f1, *rows,
        ),
        "search_samples": (
            f4, f2, i8, chain, obstacles, body, f1, f1, f8, f8, f8, f2, f3, f3, f3, f3, f3,
            f2, f2, f3, *rows,
        ),
        "search_values_into": (
            f1, f1, bool1, f1, f1, bool1, f2, f3, i1, f3, i1, f2, nt.UniTuple(i8, 4), bounds,
            f1, f1, f8, b1, f1, weights, f2, f2, f2, f2,
        ),
        "time_scale_bounds_into": (f2, f2, nt.UniTuple(f8, 2), nt.UniTuple(f8, 2), f1, f1),
        "via_coefficients_into": (f2, f2, f2, f2, f2, f4),
    }
    # fmt: on


def compile_kernels(names: Sequence[str] | None = None, processes: int = 1) -> None:
    """Compile (or load from numba's cache) the kernels a plan runs, before the plan.

    numba compiles one function at a time in a process.  With ``processes``
    = 2, a second process (a fork of this one on Linux) compiles the second of
    :data:`COMPILE_GROUPS` into numba's cache while this one compiles the
    first, then this one loads the second from the cache: a first run's
    compile takes about the time of the larger group.  Should that process
    fail, this one compiles what it left.

    Args:
        names: Some of :data:`PLAN_KERNELS` (default: all).
        processes: 1 or 2.
    """
    sigs = signatures()
    wanted = list(PLAN_KERNELS if names is None else names)
    for name in wanted:
        if name not in sigs:
            raise ValueError(f"unknown kernel {name!r}; expected one of {sorted(sigs)}")
    if processes not in (1, 2):
        raise ValueError(f"processes must be 1 or 2, got {processes!r}")
    if processes == 2:  # in the groups' order (see COMPILE_GROUPS)
        order = [n for group in COMPILE_GROUPS for n in group]
        wanted.sort(key=lambda n: order.index(n) if n in order else len(order))
    with _llvm_level(COMPILE_OPT):
        _compile(wanted, sigs, processes)


#: LLVM optimization level of :func:`compile_kernels` (numba's default is 3):
#: at 2 the kernels compiled about 22 % faster, ran as fast (within this
#: machine's noise) and gave the same plans bit for bit (docs/performance.md).
COMPILE_OPT = 2


@contextlib.contextmanager
def _llvm_level(level: int) -> Iterator[None]:
    """numba's LLVM optimization level ``level`` inside, unless ``NUMBA_OPT`` chose one."""
    from numba.core import config as numba_config

    config: Any = numba_config
    old = config.OPT
    if os.environ.get("NUMBA_OPT") is not None:
        yield
        return
    config.OPT = config._OptLevel(level)
    try:
        yield
    finally:
        config.OPT = old


def _compile(wanted: list[str], sigs: dict[str, tuple[Any, ...]], processes: int) -> None:
    """:func:`compile_kernels`' work, its arguments checked."""
    elsewhere = [n for n in wanted if n in COMPILE_GROUPS[1]] if processes == 2 else []
    helper = _compile_elsewhere(elsewhere, sigs) if elsewhere else None
    try:
        for name in wanted:
            if name not in elsewhere:
                globals()[name].compile(sigs[name])
        if helper is not None:
            helper.wait(timeout=900)
    except BaseException:  # Ctrl-C, a stuck helper: stop it (and raise)
        if helper is not None and helper.poll() is None:
            helper.kill()
            helper.wait()
        raise
    for name in elsewhere:  # from the cache the helper wrote (compiled here if it did not)
        globals()[name].compile(sigs[name])


def _compile_elsewhere(names: list[str], sigs: dict[str, tuple[Any, ...]]) -> Any:
    """Start a process that compiles ``names`` into numba's cache (None: cannot).

    On Linux a fork of this one, which has imported numba and started no
    thread yet, so it compiles at once; elsewhere a new Python process
    running :func:`compile_kernels` on ``names``.  Either has ``poll``,
    ``wait(timeout)`` and ``kill``.
    """
    import sys

    if sys.platform.startswith("linux"):
        try:
            pid = os.fork()
        except OSError:
            return None
        if pid == 0:  # the child: compile, write the cache, and leave
            status = 1
            try:
                _compile(names, sigs, processes=1)
                status = 0
            except BaseException:
                pass
            finally:
                os._exit(status)
        return _Forked(pid)
    import subprocess
    from pathlib import Path

    root = str(Path(__file__).resolve().parents[2])  # the folder holding planner/
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
    env.setdefault("NUMBA_OPT", str(COMPILE_OPT))
    code = f"from planner.planar.kernels import compile_kernels; compile_kernels({list(names)!r})"
    try:
        return subprocess.Popen(
            [sys.executable, "-c", code],
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    except OSError:
        return None


class _Forked:
    """A forked child, with the parts of ``subprocess.Popen`` :func:`compile_kernels` uses."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        import time

        end = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if end is not None and time.monotonic() > end:
                raise TimeoutError(f"compiling process {self.pid} still runs after {timeout} s")
            time.sleep(0.02)
        assert self.returncode is not None
        return self.returncode

    def kill(self) -> None:
        import signal

        os.kill(self.pid, signal.SIGKILL)
