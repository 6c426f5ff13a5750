"""Certified collision checking: no contact can hide between two samples.

Conservative advancement from Coal distances.  Between two times the links
move by a bounded amount: a point of link k moves at a speed of at most
sum_{i<=k} |dq_i/dt| rho_ik, where rho_ik bounds its distance from joint i's
axis (the chain length from joint i to the end of link k).  Over a time
interval the distance it travels is therefore at most

    B_k = sum_{i<=k} rho_ik * integral |dq_i/dt| dt,

and, the trajectory being polynomial, the integral is bounded in closed form:
with dq_i/dt(tau0 + s) = sum_p e_p s^p (Taylor coefficients at the interval
start), integral_0^h |dq_i/dt| <= sum_p |e_p| h^(p+1) / (p + 1).

Here rho bounds the distance from joint i's axis to the *core* of link k's
collision geometry (:meth:`planner.model.collision.CollisionModel.link_reach`):
for a capsule, its axis segment, so rho is the chain length; for boxes and
cylinders, their corners and rims.  A capsule's Coal distance (when positive)
is its segment's distance minus its radius, so it changes no faster than the
segment's points move; the distance of any other rigid shape changes no
faster than its farthest point moves.  So an interval [a, b] with midpoint m
is free of contact when, for every link, d(a) > B([a, m]) and d(b) > B([m, b])
(d: Coal distance to the nearest obstacle).  Intervals that fail are bisected,
with a new distance query at the midpoint, until they pass or a contact is
found; an interval narrower than ``min_width`` that still fails is reported
undecided (a grazing contact at the limit of resolution).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import factorial

import numpy as np

from planner.model.collision import CollisionModel
from planner.task.trajectory import Trajectory

__all__ = ["Certificate", "certify", "chain_reach"]


@dataclass(frozen=True)
class Certificate:
    """Outcome of :func:`certify`.

    Attributes:
        collision_free: Proven: no link touches any obstacle at any time.
        contact_time: Earliest time found where a link touches an obstacle [s],
            or None.
        undecided_time: Start of an interval that could be neither proven free
            nor shown in contact at ``min_width`` [s], or None.
        clearance_lower_bound: A lower bound of the continuous-time clearance
            over the whole motion [m] (meaningful when ``collision_free``).
        distance_queries: Coal distance queries made beyond the given samples.
        intervals: Intervals checked (the given ones and every bisection).
    """

    collision_free: bool
    contact_time: float | None
    undecided_time: float | None
    clearance_lower_bound: float
    distance_queries: int
    intervals: int


def chain_reach(segments: np.ndarray) -> np.ndarray:
    """``(n, n)`` rho[i, k]: distance bound from joint i to points of link k [m].

    rho[i, k] = |seg_i| + ... + |seg_k| for i <= k, else 0 (link k does not move
    with joint i > k).
    """
    lengths = np.linalg.norm(np.asarray(segments, dtype=float), axis=1)
    n = len(lengths)
    rho = np.zeros((n, n))
    for i in range(n):
        for k in range(i, n):
            rho[i, k] = lengths[i : k + 1].sum()
    return rho


def _travel_bound(coeffs: np.ndarray, tau0: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Bound of integral |dq/dt| over [tau0, tau0 + h] per joint.

    Args:
        coeffs: ``(M, n, 6)`` power coefficients of each interval's segment.
        tau0: ``(M,)`` interval starts in local time [s].
        h: ``(M,)`` interval widths [s].

    Returns:
        ``(M, n)`` bounds [rad].
    """
    deg = coeffs.shape[-1]
    p = np.arange(deg)
    powers = tau0[:, None] ** p  # (M, 6)
    total = np.zeros(coeffs.shape[:2])
    # e_r = q^(r+1)(tau0) / r!  for r = 0 .. deg - 2
    for r in range(deg - 1):
        order = r + 1
        falling = np.array([factorial(m) / factorial(m - order) if m >= order else 0.0 for m in p])
        shifted = np.zeros_like(powers)
        shifted[:, order:] = powers[:, : deg - order]
        deriv = np.einsum("mnp,mp->mn", coeffs * falling, shifted)
        e = deriv / factorial(r)
        total += np.abs(e) * (h ** (r + 1) / (r + 1))[:, None]
    return total


def certify(
    trajectory: Trajectory,
    collision: CollisionModel,
    samples_per_segment: int,
    distances: np.ndarray | None = None,
    min_width: float = 1e-9,
    max_queries: int = 200_000,
) -> Certificate:
    """Prove a single trajectory collision-free in continuous time, or find a contact.

    Args:
        trajectory: A batch of one trajectory.
        collision: Link and obstacle geometry.
        samples_per_segment: The uniform grid the check starts from (as in
            :meth:`Trajectory.sample`).
        distances: ``(N, n_links, n_targets)`` Coal distances at that grid,
            if already computed (:meth:`CollisionModel.distances`).
        min_width: Narrowest interval bisected [s].
        max_queries: Cap on extra distance queries (undecided beyond it).
    """
    if trajectory.batch != 1:
        raise ValueError("certify takes a batch of one trajectory")
    k = int(samples_per_segment)
    samples = trajectory.sample(k)
    if distances is None:
        distances = collision.distances(samples.q[0])
    if not collision.pair_link.size:
        return Certificate(True, None, None, float("inf"), 0, 0)
    # one column per (link, target): self-collision distances have their own reach
    d = distances.reshape(distances.shape[0], -1)  # (N, links * targets)
    rho = collision.target_reach()
    coeffs_all = trajectory.coefficients[0]  # (S, n, 6)
    durations = trajectory.durations[0]
    starts = trajectory.segment_starts[0]
    n_seg = len(durations)
    contacts = np.flatnonzero((d <= 0).any(axis=1))
    contact_time = float(samples.t[0, contacts[0]]) if contacts.size else None

    # interval j of segment s: local [j h, (j + 1) h], distances at grid j, j + 1
    seg = np.repeat(np.arange(n_seg), k)
    j = np.tile(np.arange(k), n_seg)
    h = durations[seg] / k
    lo = j * h
    hi = lo + h
    d_lo = d[:-1]
    d_hi = d[1:]
    queries = 0
    intervals = 0
    lower = np.inf
    undecided: float | None = None
    while seg.size:
        intervals += seg.size
        mid = 0.5 * (lo + hi)
        half = mid - lo
        c = coeffs_all[seg]
        b1 = _travel_bound(c, lo, half) @ rho  # (M, columns)
        b2 = _travel_bound(c, mid, hi - mid) @ rho
        m1 = d_lo - b1
        m2 = d_hi - b2
        ok = (m1 > 0).all(axis=1) & (m2 > 0).all(axis=1)
        if ok.any():
            lower = min(lower, float(np.minimum(m1[ok], m2[ok]).min()))
        bad = ~ok & (d_lo > 0).all(axis=1) & (d_hi > 0).all(axis=1)
        if not bad.any():
            break
        too_narrow = bad & (hi - lo < min_width)
        if too_narrow.any() or queries + int(bad.sum()) > max_queries:
            idx = np.flatnonzero(bad)[0]
            undecided = float(starts[seg[idx]] + lo[idx])
            break
        seg, lo, hi, d_lo, d_hi, mid = seg[bad], lo[bad], hi[bad], d_lo[bad], d_hi[bad], mid[bad]
        tm = starts[seg] + mid
        qm = trajectory.at(tm[None]).q[0]
        d_mid = collision.distances(qm).reshape(len(tm), -1)
        queries += len(tm)
        hit = (d_mid <= 0).any(axis=1)
        if hit.any():
            t_hit = float(tm[hit].min())
            contact_time = t_hit if contact_time is None else min(contact_time, t_hit)
        # children: [lo, mid] and [mid, hi]
        seg = np.concatenate([seg, seg])
        lo, hi = np.concatenate([lo, mid]), np.concatenate([mid, hi])
        d_lo, d_hi = np.concatenate([d_lo, d_mid]), np.concatenate([d_mid, d_hi])
    free = contact_time is None and undecided is None
    return Certificate(
        collision_free=free,
        contact_time=contact_time,
        undecided_time=undecided,
        clearance_lower_bound=lower if free else float("-inf"),
        distance_queries=queries,
        intervals=intervals,
    )
