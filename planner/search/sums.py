"""The general backend's per-trajectory sums of a sampled batch, compiled.

The general search pass (:meth:`planner.search.evaluator.SearchEvaluator._pass`)
reduces each trajectory's samples to the few numbers the search compares:
joint-limit excess, clearance margin, contacts and their depths, joint travel
f_theta and path length f_traj.  Written in numpy these were ten reductions
over ``(B, N, n)`` temporaries per batch, about 0.13 s of a UR5 plan's 1.4 s;
:func:`trajectory_sums_into` makes them in one pass per trajectory.

Every sum is numpy's own, to the bit: numpy adds a row of an axis reduction
pairwise (eight running sums in blocks of up to 128 terms, halves above;
:func:`pairwise_sum`), starting from 0, and a short last axis (fewer than
eight terms) in order.  So the search's values, and its plans, are those of
the numpy expressions each output names (tests/test_sums.py holds the two
equal on random batches of the shapes the search makes).
"""

from __future__ import annotations

import math

import numpy as np

from planner.compiled import inner as _inner
from planner.compiled import jit as _jit

__all__ = [
    "COUNT",
    "DEPTH",
    "EXCESS",
    "F_THETA",
    "F_TRAJ",
    "MARGIN",
    "NEAR",
    "SUMS",
    "TOUCHING",
    "pairwise_sum",
    "speed_sums_into",
    "trajectory_sums_into",
]

#: Columns of :func:`trajectory_sums_into`'s output.
EXCESS, MARGIN, COUNT, NEAR, DEPTH, TOUCHING, F_THETA, F_TRAJ = range(8)
#: Number of them.
SUMS = 8


@_inner
def _block_sum(a: np.ndarray, start: int, n: int) -> float:
    """numpy's sum of ``a[start:start + n]``, n <= 128 (:func:`pairwise_sum`)."""
    if n < 8:
        total = 0.0
        for i in range(n):
            total += a[start + i]
        return total
    r0, r1, r2, r3 = a[start], a[start + 1], a[start + 2], a[start + 3]
    r4, r5, r6, r7 = a[start + 4], a[start + 5], a[start + 6], a[start + 7]
    i = 8
    whole = n - n % 8
    while i < whole:
        j = start + i
        r0 += a[j]
        r1 += a[j + 1]
        r2 += a[j + 2]
        r3 += a[j + 3]
        r4 += a[j + 4]
        r5 += a[j + 5]
        r6 += a[j + 6]
        r7 += a[j + 7]
        i += 8
    total = 0.0 + (((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7)))
    while i < n:
        total += a[start + i]
        i += 1
    return total


@_inner
def pairwise_sum(
    a: np.ndarray, start: int, n: int, frames: np.ndarray, values: np.ndarray
) -> float:
    """``a[start:start + n]`` summed as numpy's add reduction sums one row.

    Fewer than 8 terms in order; up to 128 in eight running sums (term i
    to sum i mod 8), combined as ((s0 + s1) + (s2 + s3)) + ((s4 + s5) +
    (s6 + s7)) and added to 0, then the rest in order; above 128, the two
    halves (the first a multiple of 8) summed so and added.  That recursion
    runs here on an explicit stack (numba's cache cannot hold a recursive
    function): ``frames`` ``(64, 3)`` int64 and ``values`` ``(64,)`` are its
    work arrays.
    """
    if n <= 128:
        return _block_sum(a, start, n)
    top = 0  # frames: (start, n, halves pushed); values: the sums found, in order
    frames[0, 0], frames[0, 1], frames[0, 2] = start, n, 0
    found = 0
    while top >= 0:
        s, m = frames[top, 0], frames[top, 1]
        if m <= 128:
            values[found] = _block_sum(a, s, m)
            found += 1
            top -= 1
        elif frames[top, 2] == 0:  # the right half below the left, so the left comes first
            half = m // 2
            half -= half % 8
            frames[top, 2] = 1
            frames[top + 1, 0], frames[top + 1, 1], frames[top + 1, 2] = s + half, m - half, 0
            frames[top + 2, 0], frames[top + 2, 1], frames[top + 2, 2] = s, half, 0
            top += 2
        else:  # both halves summed: left + right
            values[found - 2] = values[found - 2] + values[found - 1]
            found -= 1
            top -= 1
    return values[0]


@_inner
def _positive(x: float) -> float:
    """``numpy.maximum(x, 0.0)``: x where x >= 0 (-0.0 too) or NaN, else 0."""
    return x if x >= 0.0 or x != x else 0.0


@_jit
def trajectory_sums_into(
    q: np.ndarray,
    ee: np.ndarray,
    link: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    delta: float,
    below: float,
    band: float,
    contact: float,
    nearest: np.ndarray,
    out: np.ndarray,
    first: int,
    stop: int,
    step: int,
) -> None:
    """The search's sums of trajectories ``range(first, stop, step)``.

    Args:
        q: ``(B, N, n)`` samples [rad].
        ee: ``(B, N, d)`` the end effector at them [m] (d = 2 in the paper
            plane, 3 in space).
        link: ``(B, N, L)`` each link's clearance at them [m] (+inf: none).
        lower, upper: ``(n,)`` joint limits [rad].
        delta: Clearance margin [m].
        below: Samples whose nearest link is below this count as contacts [m].
        band: Half width of the band about 0 where Coal decides [m].
        contact: The violation a contact adds on top of its depth [m].
        nearest: Output ``(B, N)``: ``link.min(axis=-1)``.
        out: Output ``(B, SUMS)``, numpy's values of, per row:
            EXCESS ``(max(lower - q, 0) + max(q - upper, 0)).sum(axis=(1, 2))``;
            MARGIN ``max(delta - link, 0).sum(axis=(1, 2))``;
            COUNT ``(nearest < below).sum(axis=1)``;
            NEAR ``(abs(nearest) <= band).sum(axis=1)``;
            DEPTH ``(contact * touching + depth).sum(axis=1)`` with
            ``depth = max(-link, 0).sum(axis=-1)`` and ``touching = depth > 0``;
            TOUCHING ``touching.any(axis=1)`` (1 or 0);
            F_THETA ``abs(diff(q, axis=1)).sum(axis=(1, 2))``;
            F_TRAJ ``norm(diff(ee, axis=1), axis=-1).sum(axis=1)``.
        first, stop, step: The rows computed.
    """
    n_samples, n = q.shape[1], q.shape[2]
    n_links, dim = link.shape[2], ee.shape[2]
    work = np.empty(n_samples * max(n, n_links))
    frames, values = np.empty((64, 3), dtype=np.int64), np.empty(64)
    for b in range(first, stop, step):
        for s in range(n_samples):
            for j in range(n):
                v = q[b, s, j]
                work[s * n + j] = _positive(lower[j] - v) + _positive(v - upper[j])
        out[b, EXCESS] = pairwise_sum(work, 0, n_samples * n, frames, values)
        for s in range(n_samples):
            for j in range(n_links):
                work[s * n_links + j] = _positive(delta - link[b, s, j])
        out[b, MARGIN] = pairwise_sum(work, 0, n_samples * n_links, frames, values)
        count = 0
        near = 0
        touching = 0
        for s in range(n_samples):
            least = math.inf
            depth = 0.0
            for j in range(n_links):
                v = link[b, s, j]
                if v < least or v != v:  # numpy's min: a NaN stays
                    least = v if least == least else least
                depth += _positive(-v)
            nearest[b, s] = least
            count += least < below
            near += abs(least) <= band
            if depth > 0.0:
                touching = 1
                work[s] = contact + depth
            else:
                work[s] = 0.0 + depth
        out[b, COUNT] = count
        out[b, NEAR] = near
        out[b, TOUCHING] = touching
        out[b, DEPTH] = pairwise_sum(work, 0, n_samples, frames, values)
        for s in range(n_samples - 1):
            for j in range(n):
                work[s * n + j] = abs(q[b, s + 1, j] - q[b, s, j])
        out[b, F_THETA] = pairwise_sum(work, 0, (n_samples - 1) * n, frames, values)
        for s in range(n_samples - 1):
            total = 0.0
            for i in range(dim):
                e = ee[b, s + 1, i] - ee[b, s, i]
                total += e * e
            work[s] = math.sqrt(total)
        out[b, F_TRAJ] = pairwise_sum(work, 0, n_samples - 1, frames, values)


@_jit
def speed_sums_into(
    qd: np.ndarray,
    limits: np.ndarray,
    scale: np.ndarray,
    peak: np.ndarray,
    excess: np.ndarray,
) -> None:
    """Joint speeds against their limits, per trajectory, run ``scale`` times slower.

    Args:
        qd: ``(B, N, n)`` sampled joint velocities at scale 1 [rad/s].
        limits: ``(n,)`` joint speed limits [rad/s].
        scale: ``(B,)`` each trajectory's time scale s (1: as sampled).
        peak: Output ``(B,)``: ``(abs(qd / s) / limits).max(axis=(1, 2))``.
        excess: Output ``(B,)``: numpy's
            ``maximum(abs(qd / s) - limits, 0).sum(axis=(1, 2))`` to the bit
            (:func:`planner.task.objective.velocity_excess` at that scale) [rad/s].
    """
    n_samples, n = qd.shape[1], qd.shape[2]
    work = np.empty(n_samples * n)
    frames, values = np.empty((64, 3), dtype=np.int64), np.empty(64)
    for b in range(qd.shape[0]):
        s = scale[b]
        most = -math.inf
        for i in range(n_samples):
            for j in range(n):
                v = abs(qd[b, i, j] / s)
                ratio = v / limits[j]
                if ratio > most or ratio != ratio:  # numpy's max: a NaN stays
                    most = ratio if most == most else most
                work[i * n + j] = _positive(v - limits[j])
        peak[b] = most
        excess[b] = pairwise_sum(work, 0, n_samples * n, frames, values)
