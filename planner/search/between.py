"""The search's between-sample clearance check on the general backend.

The sampled search sees nothing between two samples.  A link whose points
move at most B over an interval keeps, to each target, a clearance of at
least min(d_a, d_b, (d_a + d_b - B) / 2) there, B = sum_i |q_b,i - q_a,i|
rho[i, column] from the joint increments and the reach ``rho`` of each
joint's motion over the (link, target) column
(:meth:`planner.model.collision.CollisionModel.target_reach`).  An interval
whose bound is below delta for some column is cut into ``levels[0]`` pieces
with new clearances at the cuts; each piece whose ends keep delta and whose
bound is still below it is cut into ``levels[1]``, and so on.  The violation
adds, per link, max(0, delta - d) at every new point, with d the link's least
column, and max(0, delta - bound) for the pieces left below delta after the
last level: the same cuts and sums as the planar backend's compiled check
(:func:`planner.planar.kernels.between_samples`), per column instead of per
link because a column's distances may be lower bounds (see below).

:func:`between_violation` runs it level by level over every interval of a
batch at once: a compiled kernel finds the intervals to cut
(:func:`interval_flags_into`), another places the cuts
(:func:`cuts_into`), the clearances at the cuts come from the compiled
distances of :meth:`planner.model.distance.PairBounds.columns` (closed forms,
Coal where a pair without one comes within delta), and a third kernel sums
the margins and picks the pieces of the next level (:func:`level_into`).
Coal is called between the kernels, for the few pairs that need it, so every
clearance below delta is exact whatever the geometry; a column at or above
delta may be a lower bound (a shape pair without a closed form), which only
makes the check cut more.

Measured on the UR5 shelf scenario (seed 0, about 3,900 individuals, 394,000
sample intervals, 17.7 % of them cut, two threads): the numpy version of the
same levels took 6.0 s of a 15.5 s plan, most of it in array temporaries of
(intervals, columns) and the per-link reductions; this one 1.8 s, most of
it the distances at the cuts (docs/performance.md).  The columns computed at
the cuts are those whose bound is below delta: where a column's bound over
an interval is at least delta, no cut or piece of it can be below delta
(each joint's motion over an interval taken as monotone, as the bound
itself takes it), so it can add no margin and keep no piece; the others are
+inf.  tests/test_between.py checks the result against a direct numpy
transcription that computes every column.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from planner.model.distance import PairBounds
from planner.parallel import parallel_kernels, run_parts

__all__ = ["between_violation", "cuts_into", "interval_flags_into", "level_into"]

_jit = njit(cache=True, nogil=True, error_model="numpy")
_inner = njit(  # type: ignore[call-overload]  # options the stubs omit
    cache=True, nogil=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True
)


@_inner
def _below(
    qa: np.ndarray,
    qb: np.ndarray,
    da: np.ndarray,
    db: np.ndarray,
    rho: np.ndarray,
    rho_max: np.ndarray,
    delta: float,
) -> bool:
    """Whether the interval bound of some column is below delta (module docstring).

    ``rho`` is ``(C, n)`` here (each column's reaches together), ``rho_max``
    ``(n,)`` its largest entry per joint.  A column
    that is +inf at an end (not computed there: :func:`between_violation`)
    is not below.
    """
    c_count, n = rho.shape
    most = 0.0  # the largest travel of any column: sum_i |dq_i| max_c rho[c, i]
    for i in range(n):
        most += abs(qb[i] - qa[i]) * rho_max[i]
    for c in range(c_count):
        a, b = da[c], db[c]
        if a == math.inf or b == math.inf:
            continue
        if a < delta or b < delta:
            return True
        if a + b - most >= 2.0 * delta:  # clear whatever this column's reach
            continue
        travel = 0.0
        for i in range(n):
            travel += abs(qb[i] - qa[i]) * rho[c, i]
        if 0.5 * (a + b - travel) < delta:
            return True
    return False


@_inner
def _link_margin(d: np.ndarray, column_link: np.ndarray, n_links: int, delta: float) -> float:
    """Sum over links of max(0, delta - the link's least column value) [m].

    ``column_link`` is ascending, so a link's columns are consecutive.
    """
    total = 0.0
    c = 0
    c_count = column_link.shape[0]
    while c < c_count:
        link = column_link[c]
        least = math.inf
        while c < c_count and column_link[c] == link:
            least = min(least, d[c])
            c += 1
        if least < delta:
            total += delta - least
    return total


@_jit
def interval_flags_into(
    q: np.ndarray,
    columns: np.ndarray,
    rho: np.ndarray,
    rho_max: np.ndarray,
    delta: float,
    out: np.ndarray,
    first: int,
    stop: int,
    step: int,
) -> None:
    """Which sample intervals the check cuts.

    Args:
        q: ``(R, N, n)`` samples [rad].
        columns: ``(R, N, C)`` their column clearances [m].
        rho: ``(C, n)`` reach of each joint's motion over each column [m/rad].
        rho_max: ``(n,)`` the largest reach of each joint [m/rad].
        delta: Clearance margin [m].
        out: Output ``(R, N - 1)``: whether the bound of interval r (samples
            r and r + 1) is below delta for some column.
        first, stop, step: The rows computed, ``range(first, stop, step)``.
    """
    for b in range(first, stop, step):
        for r in range(q.shape[1] - 1):
            out[b, r] = _below(
                q[b, r], q[b, r + 1], columns[b, r], columns[b, r + 1], rho, rho_max, delta
            )


@_jit
def cuts_into(
    coefficients: np.ndarray,
    row: np.ndarray,
    seg: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    out: np.ndarray,
) -> None:
    """Configurations at the m - 1 inner cuts of intervals ``[lo, hi]`` (local times [s]).

    Args:
        coefficients: ``(R, S, n, 6)`` segment polynomials, ascending powers.
        row, seg: ``(I,)`` each interval's row and segment.
        lo, hi: ``(I,)`` its ends in the segment's local time [s].
        out: Output ``(I, m - 1, n)``: q at ``lo + (hi - lo) p / m``, p = 1 .. m - 1 [rad].
    """
    m = out.shape[1] + 1
    n = out.shape[2]
    for i in range(row.shape[0]):
        c = coefficients[row[i], seg[i]]
        for p in range(m - 1):
            t = lo[i] + (hi[i] - lo[i]) * ((p + 1) / m)
            for j in range(n):
                out[i, p, j] = c[j, 0] + t * (
                    c[j, 1] + t * (c[j, 2] + t * (c[j, 3] + t * (c[j, 4] + t * c[j, 5])))
                )


@_jit
def level_into(
    ends_q: np.ndarray,
    ends_d: np.ndarray,
    rho: np.ndarray,
    rho_max: np.ndarray,
    column_link: np.ndarray,
    n_links: int,
    delta: float,
    margin: np.ndarray,
    keep: np.ndarray,
    first: int,
    stop: int,
    step: int,
) -> None:
    """One level of the check: the cuts' margins and the pieces that go on.

    Args:
        ends_q: ``(I, m + 1, n)`` each interval's end, cuts and end [rad].
        ends_d: ``(I, m + 1, C)`` their column clearances [m].
        rho, rho_max, delta: As for :func:`interval_flags_into`.
        column_link: ``(C,)`` the link of each column (ascending).
        n_links: Number of links.
        margin: Output ``(I,)``: the margin violation at the m - 1 cuts [m].
        keep: Output ``(I, m)``: whether piece p (between points p and p + 1)
            has both ends at or above delta in every column and a bound below
            it in some column.
        first, stop, step: The intervals computed, ``range(first, stop, step)``.
    """
    m = keep.shape[1]
    c_count = ends_d.shape[2]
    for i in range(first, stop, step):
        total = 0.0
        for p in range(1, m):
            total += _link_margin(ends_d[i, p], column_link, n_links, delta)
        margin[i] = total
        clear_prev = True
        for c in range(c_count):
            clear_prev = clear_prev and ends_d[i, 0, c] >= delta
        for p in range(m):
            clear = True
            for c in range(c_count):
                clear = clear and ends_d[i, p + 1, c] >= delta
            keep[i, p] = (
                clear_prev
                and clear
                and _below(ends_q[i, p], ends_q[i, p + 1], ends_d[i, p], ends_d[i, p + 1], rho,
                           rho_max, delta)
            )  # fmt: skip
            clear_prev = clear


@_jit
def leftover_into(
    qa: np.ndarray,
    qb: np.ndarray,
    da: np.ndarray,
    db: np.ndarray,
    rho: np.ndarray,
    column_link: np.ndarray,
    n_links: int,
    delta: float,
    low: np.ndarray,
    out: np.ndarray,
) -> None:
    """The margin violation of the pieces left after the last level [m].

    Args:
        qa, qb: ``(K, n)`` the pieces' ends [rad]; da, db ``(K, C)`` their
            column clearances [m].
        rho: ``(C, n)`` as for :func:`interval_flags_into`.
        column_link, n_links, delta: As for :func:`level_into`.
        low: Work ``(C,)``.
        out: Output ``(K,)``: sum over links of max(0, delta - least column bound).
    """
    c_count, n = rho.shape
    for i in range(qa.shape[0]):
        for c in range(c_count):
            travel = 0.0
            for j in range(n):
                travel += abs(qb[i, j] - qa[i, j]) * rho[c, j]
            low[c] = min(min(da[i, c], db[i, c]), 0.5 * (da[i, c] + db[i, c] - travel))
        out[i] = _link_margin(low, column_link, n_links, delta)


def between_violation(
    bounds: PairBounds,
    coefficients: np.ndarray,
    durations: np.ndarray,
    k: int,
    q: np.ndarray,
    columns: np.ndarray,
    rho: np.ndarray,
    delta: float,
    levels: np.ndarray,
    num_threads: int,
) -> np.ndarray:
    """Violation of the clearance margin between the samples of R trajectories [m].

    Args:
        bounds: The compiled distances of the search's collision model.
        coefficients: ``(R, S, n, 6)`` segment polynomials, ascending powers.
        durations: ``(R, S)`` segment durations [s].
        k: Samples per segment (``q`` holds ``S k + 1`` samples a row).
        q: ``(R, N, n)`` the samples [rad].
        columns: ``(R, N, C)`` their column clearances (:meth:`PairBounds.columns`) [m].
        rho: ``(n, C)`` reach of each joint's motion over each column [m/rad].
        delta: Clearance margin [m].
        levels: Pieces per cut at each level (each >= 2).
        num_threads: Threads for the kernels.

    Returns:
        ``(R,)`` the violation (module docstring).
    """
    total = np.zeros(len(q))
    c_count = columns.shape[-1]
    if c_count == 0 or len(q) == 0:  # nothing to touch
        return total
    n = q.shape[-1]
    link, n_links = bounds.column_link, bounds.collision.pair_index.shape[0]
    threads = parallel_kernels(num_threads)
    q = np.ascontiguousarray(q, dtype=float)
    columns = np.ascontiguousarray(columns, dtype=float)
    rho_t = np.ascontiguousarray(np.transpose(rho), dtype=float)  # (C, n): per column
    rho_max = np.ascontiguousarray(rho_t.max(axis=0))
    flags = np.empty((q.shape[0], q.shape[1] - 1), dtype=np.bool_)
    args = (q, columns, rho_t, rho_max, delta, flags)
    run_parts(interval_flags_into, args, len(q), threads, min_rows=4)
    row, r = np.nonzero(flags)
    seg = r // k
    lo = (r % k) * (durations[row, seg] / k)
    hi = lo + durations[row, seg] / k
    qa, qb, da, db = q[row, r], q[row, r + 1], columns[row, r], columns[row, r + 1]
    coefficients = np.ascontiguousarray(coefficients, dtype=float)
    for m in levels:
        if not row.size:
            break
        m = int(m)
        qc = np.empty((len(row), m - 1, n))
        cuts_into(coefficients, row, seg, lo, hi, qc)
        # only the columns whose bound is below delta: no other can add or cut anything
        near = np.minimum(np.minimum(da, db), 0.5 * (da + db - np.abs(qb - qa) @ rho)) < delta
        mask = np.broadcast_to(near[:, None], (len(row), m - 1, c_count))
        _, dc, _, _ = bounds.columns(qc, delta, mask=mask)  # (I, m - 1, C)
        ends_q = np.concatenate([qa[:, None], qc, qb[:, None]], axis=1)  # (I, m + 1, n)
        ends_d = np.concatenate([da[:, None], dc, db[:, None]], axis=1)
        margin = np.empty(len(row))
        keep = np.empty((len(row), m), dtype=np.bool_)
        step = (ends_q, ends_d, rho_t, rho_max, link, n_links, delta, margin, keep)
        run_parts(level_into, step, len(row), threads, min_rows=64)
        total += np.bincount(row, weights=margin, minlength=len(total))
        i, piece = np.nonzero(keep)
        width = (hi - lo)[i] / m
        lo = lo[i] + piece * width
        hi = lo + width
        row, seg = row[i], seg[i]
        qa, qb = ends_q[i, piece], ends_q[i, piece + 1]
        da, db = ends_d[i, piece], ends_d[i, piece + 1]
    if row.size:  # the pieces left below delta after the last level
        left = np.empty(len(row))
        leftover_into(qa, qb, da, db, rho_t, link, n_links, delta, np.empty(c_count), left)
        total += np.bincount(row, weights=left, minlength=len(total))
    return total
