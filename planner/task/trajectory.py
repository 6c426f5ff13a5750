"""Joint-space polynomial trajectories through via points (paper section 3.5).

From the start through the m_p via points the segments are quartic (eqs 11-22),
and the last segment, to the goal, is quintic (eqs 23-35).  Velocity and
acceleration are zero at the start and at the goal; at each via point the
angle and velocity are given (genes) and the acceleration is carried over from
the end of the previous segment (eq. 22), so acceleration is continuous.

The paper's printed coefficients are wrong where the segment's initial
velocity or acceleration is not zero; the ones used here are derived from the
boundary conditions (and proved against them in the tests).  For the quartic,
with h = E_{i+1} - E_i, V0, A0 the initial velocity and acceleration, V1 the
final velocity and T the duration::

    a3 = (4 h - (V1 + 3 V0) T - A0 T^2) / T^3
    a4 = (-3 h + (V1 + 2 V0) T + A0 T^2 / 2) / T^4

The paper's eq. 20 has ``-3 A0 T^2`` and no ``V0`` term; eq. 21 has
``2 A0 T`` where ``2 V0 T`` belongs.  Both agree with the above only when
V0 = A0 = 0, i.e. for the first segment.  For the quintic, with A1 the final
acceleration::

    b3 = (20 h - (8 V1 + 12 V0) T - (3 A0 - A1) T^2) / (2 T^3)
    b4 = (-30 h + (14 V1 + 16 V0) T + (3 A0 - 2 A1) T^2) / (2 T^4)
    b5 = (12 h - 6 (V1 + V0) T - (A0 - A1) T^2) / (2 T^5)

The paper's eqs 33-35 print the initial acceleration where the initial
velocity V0 belongs (``12 A0 T``, ``16 A0 T``, ``6 A0 T``).

Everything is batched: a :class:`Trajectory` holds B trajectories of the same
structure, one per individual of a GA population.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from planner.lazy import lazy_import

if TYPE_CHECKING:
    from planner.planar import kernels
else:
    kernels = lazy_import("planner.planar.kernels")


__all__ = [
    "SegmentSamples",
    "Trajectory",
    "TrajectorySamples",
    "quartic_coefficients",
    "quintic_coefficients",
]

_DEG = 6  # coefficients stored per segment (quintic); quartics have a5 = 0


def _conditions(*arrays: np.ndarray) -> tuple[tuple[int, ...], list[np.ndarray]]:
    """Broadcast boundary conditions; their common shape and flat contiguous copies."""
    parts = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in arrays))
    return parts[0].shape, [np.ascontiguousarray(p).reshape(-1) for p in parts]


def quartic_coefficients(
    q0: np.ndarray,
    v0: np.ndarray,
    a0: np.ndarray,
    q1: np.ndarray,
    v1: np.ndarray,
    T: np.ndarray,
) -> np.ndarray:
    """Coefficients ``(..., 5)`` of the quartic with q, q', q'' at 0 and q, q' at T."""
    shape, flat = _conditions(q0, v0, a0, q1, v1, T)
    out = np.empty((flat[0].size, 5))
    kernels.quartic_into(flat[0], flat[1], flat[2], flat[3], flat[4], flat[5], out)
    return out.reshape(shape + (5,))


def quintic_coefficients(
    q0: np.ndarray,
    v0: np.ndarray,
    a0: np.ndarray,
    q1: np.ndarray,
    v1: np.ndarray,
    a1: np.ndarray,
    T: np.ndarray,
) -> np.ndarray:
    """Coefficients ``(..., 6)`` of the quintic with q, q', q'' given at 0 and T."""
    shape, flat = _conditions(q0, v0, a0, q1, v1, a1, T)
    out = np.empty((flat[0].size, 6))
    kernels.quintic_into(flat[0], flat[1], flat[2], flat[3], flat[4], flat[5], flat[6], out)
    return out.reshape(shape + (6,))


class TrajectorySamples(NamedTuple):
    """A trajectory sampled in time.

    Attributes:
        t: ``(B, N)`` times from the start [s].
        q: ``(B, N, n)`` joint angles [rad].
        qd: ``(B, N, n)`` joint velocities [rad/s].
        qdd: ``(B, N, n)`` joint accelerations [rad/s^2].
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray

    def take(self, rows: np.ndarray | slice) -> TrajectorySamples:
        """The samples of trajectories ``rows`` (indices, a mask or a slice)."""
        return TrajectorySamples(*(x[rows] for x in self))


class SegmentSamples(NamedTuple):
    """Every segment of a trajectory sampled on its own, both ends included, with the jerk.

    Unlike :class:`TrajectorySamples`, a segment's end and the next one's
    start are two samples at the same time: their one-sided values, which
    differ where the trajectory's acceleration (or jerk) jumps at a knot.

    Attributes:
        t: ``(B, S, K + 1)`` times from the start [s].
        q: ``(B, S, K + 1, n)`` joint angles [rad].
        qd: ``(B, S, K + 1, n)`` joint velocities [rad/s].
        qdd: ``(B, S, K + 1, n)`` joint accelerations [rad/s^2].
        qddd: ``(B, S, K + 1, n)`` joint jerks [rad/s^3].
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    qddd: np.ndarray


@dataclass(frozen=True, eq=False)
class Trajectory:
    """B piecewise-polynomial joint trajectories with the same segment count.

    Attributes:
        coefficients: ``(B, S, n, 6)`` power-basis coefficients of each
            segment in its local time [rad, rad/s, ...].
        durations: ``(B, S)`` segment durations [s].
    """

    coefficients: np.ndarray
    durations: np.ndarray

    @classmethod
    def through_vias(
        cls,
        q_start: np.ndarray,
        q_via: np.ndarray,
        v_via: np.ndarray,
        q_goal: np.ndarray,
        durations: np.ndarray,
    ) -> Trajectory:
        """Quartics from rest at ``q_start`` through the vias, then a quintic to rest.

        Args:
            q_start: ``(n,)`` or ``(B, n)`` start angles [rad].
            q_via: ``(B, m, n)`` angles at the via points [rad].
            v_via: ``(B, m, n)`` velocities at the via points [rad/s].
            q_goal: ``(B, n)`` goal angles [rad].
            durations: ``(B, m + 1)`` segment durations [s], all > 0.
        """
        q_via = np.asarray(q_via, dtype=float)
        v_via = np.asarray(v_via, dtype=float)
        b, m, n = q_via.shape
        T = np.asarray(durations, dtype=float)
        if T.shape != (b, m + 1):
            raise ValueError(f"durations must have shape {(b, m + 1)}, got {T.shape}")
        coeffs = np.empty((b, m + 1, n, _DEG))
        ends = np.empty((2, b, n))
        ends[0] = q_start
        ends[1] = q_goal
        kernels.via_coefficients_into(
            ends[0],
            np.ascontiguousarray(q_via).reshape(b, m * n),
            np.ascontiguousarray(v_via).reshape(b, m * n),
            ends[1],
            np.ascontiguousarray(T),
            coeffs,
        )
        return cls(coefficients=coeffs, durations=T)

    @property
    def batch(self) -> int:
        """Number B of trajectories."""
        return int(self.durations.shape[0])

    @property
    def total_time(self) -> np.ndarray:
        """``(B,)`` total duration [s]."""
        return self.durations.sum(axis=1)

    @property
    def segment_starts(self) -> np.ndarray:
        """``(B, S)`` start time of each segment [s]."""
        return np.cumsum(self.durations, axis=1) - self.durations

    @staticmethod
    def _basis(tau: np.ndarray, derivatives: int = 3) -> tuple[np.ndarray, ...]:
        """The power basis at ``tau`` and its first ``derivatives - 1`` time derivatives.

        ``(..., 6)`` each; the d-th is k (k - 1) ... (k - d + 1) tau^(k - d) in slot k >= d.
        """
        p = tau[..., None] ** np.arange(_DEG)
        k = np.arange(_DEG)
        out = [p]
        falling = np.ones(_DEG, dtype=int)
        for d in range(1, derivatives):
            falling = falling * (k - d + 1)
            dp = np.zeros_like(p)
            dp[..., d:] = falling[d:] * p[..., :-d]
            out.append(dp)
        return tuple(out)

    def _eval_local(self, seg: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, ...]:
        """q, q', q'' at local times ``tau`` (B, K) of segments ``seg`` (B, K)."""
        c = np.take_along_axis(self.coefficients, seg[:, :, None, None], axis=1)  # (B, K, n, 6)
        basis = self._basis(tau)
        return tuple(np.einsum("bknp,bkp->bkn", c, x) for x in basis)

    def sample(self, samples_per_segment: int) -> TrajectorySamples:
        """Sample every segment uniformly in its own time.

        Each segment gets ``samples_per_segment`` intervals; segment ends are
        shared, so there are ``S * samples_per_segment + 1`` samples.  Each
        segment starts at the sum of the earlier durations; the polynomials
        are evaluated by Horner's rule (:func:`planner.planar.kernels.sample_into`).
        """
        k = int(samples_per_segment)
        if k < 1:
            raise ValueError(f"samples_per_segment must be >= 1, got {k}")
        b, s = self.durations.shape
        n = self.coefficients.shape[2]
        shape = (b, s * k + 1, n)
        t = np.empty(shape[:2])
        q, qd, qdd = np.empty(shape), np.empty(shape), np.empty(shape)
        kernels.sample_into(
            np.ascontiguousarray(self.coefficients, dtype=float),
            np.ascontiguousarray(self.durations, dtype=float),
            k,
            t,
            q,
            qd,
            qdd,
        )
        return TrajectorySamples(t=t, q=q, qd=qd, qdd=qdd)

    def sample_jerk(self, samples_per_segment: int) -> np.ndarray:
        """``(B, S k + 1, n)`` the jerk [rad/s^3] at the samples of :meth:`sample`.

        The same times as :meth:`sample` and, like it, at a knot the segment
        that starts there (the last sample: the end of the last segment).
        """
        k = int(samples_per_segment)
        if k < 1:
            raise ValueError(f"samples_per_segment must be >= 1, got {k}")
        c = self.coefficients
        tau = self.durations[:, :, None] * (np.arange(k) / k)  # (B, S, k)
        c3, c4, c5 = (c[:, :, None, :, j] for j in (3, 4, 5))  # (B, S, 1, n)
        t = tau[..., None]
        jerk = 6.0 * c3 + t * (24.0 * c4 + t * (60.0 * c5))  # (B, S, k, n)
        b, n = c.shape[0], c.shape[2]
        end = self.durations[:, -1, None]  # (B, 1)
        last = 6.0 * c[:, -1, :, 3] + end * (24.0 * c[:, -1, :, 4] + end * 60.0 * c[:, -1, :, 5])
        return np.concatenate([jerk.reshape(b, -1, n), last[:, None, :]], axis=1)

    def sample_segments(self, samples_per_segment: int) -> SegmentSamples:
        """Sample each segment at ``samples_per_segment + 1`` uniform local times, ends included.

        The angles and their first three time derivatives from the power
        basis (numpy, batched); a knot appears once per segment it bounds
        (:class:`SegmentSamples`).
        """
        k = int(samples_per_segment)
        if k < 1:
            raise ValueError(f"samples_per_segment must be >= 1, got {k}")
        tau = self.durations[:, :, None] * (np.arange(k + 1) / k)  # (B, S, K + 1)
        q, qd, qdd, qddd = (
            np.einsum("bsnp,bskp->bskn", self.coefficients, basis) for basis in self._basis(tau, 4)
        )
        t = self.segment_starts[:, :, None] + tau
        return SegmentSamples(t=t, q=q, qd=qd, qdd=qdd, qddd=qddd)

    def at(self, t: np.ndarray) -> TrajectorySamples:
        """Evaluate at global times ``t`` [s], shape ``(K,)`` or ``(B, K)``.

        Times before 0 or after the end hold the start or goal (at rest).
        """
        t = np.asarray(t, dtype=float)
        tb = np.broadcast_to(t, (self.batch, t.shape[-1])) if t.ndim == 1 else t
        starts = self.segment_starts
        ends = np.cumsum(self.durations, axis=1)
        seg = np.sum(tb[:, :, None] >= ends[:, None, :-1], axis=2)
        tc = np.clip(tb, 0.0, ends[:, -1:])
        tau = tc - np.take_along_axis(starts, seg, axis=1)
        q, qd, qdd = self._eval_local(seg, tau)
        rest = (tb < 0.0) | (tb > ends[:, -1:])
        qd[rest] = 0.0
        qdd[rest] = 0.0
        return TrajectorySamples(t=tb, q=q, qd=qd, qdd=qdd)

    def take(self, rows: np.ndarray | slice) -> Trajectory:
        """The trajectories ``rows`` (indices, a mask or a slice) as a batch."""
        return Trajectory(coefficients=self.coefficients[rows], durations=self.durations[rows])

    def select(self, index: int) -> Trajectory:
        """The single trajectory ``index`` as a batch of one."""
        return self.take(slice(index, index + 1))
