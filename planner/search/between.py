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

:func:`between_violation` runs it in one compiled pass per row
(:func:`between_rows_into`): each interval whose bound is below delta is
refined depth first, the clearances at its cuts from the closed forms of
:mod:`planner.model.distance` (the same inlined code as
:func:`planner.model.distance.pair_values_into`), only for the columns whose
bound over the piece is below delta.  Where no closed form decides a cut (a
pair without one within delta, or a capsule's core meeting a box: Coal's to
answer), the row goes to :func:`between_levels`, the general path: level by
level over every interval of those rows at once, a kernel to find the
intervals to cut (:func:`interval_flags_into`), another to place the cuts
(:func:`cuts_into`), :meth:`planner.model.distance.PairBounds.columns` for
the clearances at the cuts (Coal for the few pairs that need it, called
between the kernels) and a third kernel to sum the margins and pick the
pieces of the next level (:func:`level_into`).  The two give the same cuts,
values and sums (summed in another order: equal to rounding), so every
clearance below delta is exact whatever the geometry; a column at or above
delta may be a lower bound (a shape pair without a closed form), which only
makes the check cut more.

Measured on the UR5 shelf scenario (seed 0, 3,939 individuals, 394,000
sample intervals, 18 % of them cut, 630,000 cuts): the level-by-level path
alone took about 1.7 s on one thread and 1.4-2.0 s on two, its numpy glue
(the (intervals, columns) temporaries, the gathers and the per-level
dispatch) about a third of it; the one-pass kernel 1.1-1.2 s on two threads,
its time that of the distances at the cuts (about 2.5 us each on one thread
on this 2-core VM; docs/performance.md).  The first numpy version took 6.0 s.

The columns computed at the cuts are those whose bound is below delta:
where a column's bound over an interval is at least delta, no cut or piece of it can be below delta
(each joint's motion over an interval taken as monotone, as the bound
itself takes it), so it can add no margin and keep no piece; the others are
+inf.  So the one-pass kernel lists, for each interval it cuts, the
columns whose bound over the whole interval is not at least delta, and its
pieces, cuts, margins and leftovers look at those alone: the same values and
sums, in the same order, as over every column (0.66 -> 0.41 s on one thread
for the seed-0 UR5 plan's calls; docs/performance.md).  tests/test_between.py
checks both paths against a direct numpy transcription that computes every
column.
"""

from __future__ import annotations

import math

import numpy as np

from planner.compiled import inner as _inner
from planner.compiled import jit as _jit
from planner.model.distance import (
    CULL,
    SLACK,
    PairBounds,
    columns_at,
    kernel_workspace,
    place_geometry,
)
from planner.parallel import parallel_kernels, run_parts

__all__ = [
    "between_rows_into",
    "between_violation",
    "cuts_into",
    "interval_flags_into",
    "level_into",
]


#: The ``listed`` argument of the helpers below when they take every column (count -1).
_EVERY = np.empty(0, dtype=np.int64)


@_inner
def _column_bound(
    qa: np.ndarray, qb: np.ndarray, da: np.ndarray, db: np.ndarray, rho: np.ndarray, c: int
) -> float:
    """Column c's clearance bound over an interval: min(d_a, d_b, (d_a + d_b - B) / 2) [m]."""
    travel = 0.0
    for j in range(qa.shape[0]):
        travel += abs(qb[j] - qa[j]) * rho[c, j]
    return min(min(da[c], db[c]), 0.5 * (da[c] + db[c] - travel))


@_inner
def _clear(d: np.ndarray, delta: float, listed: np.ndarray, count: int) -> bool:
    """Whether every column of ``d`` keeps delta (a NaN does not).

    The columns ``listed[:count]``; ``count`` -1: every column (so for the
    other helpers here).
    """
    for i in range(d.shape[0] if count < 0 else count):
        if not d[i if count < 0 else listed[i]] >= delta:
            return False
    return True


@_inner
def _below(
    qa: np.ndarray,
    qb: np.ndarray,
    da: np.ndarray,
    db: np.ndarray,
    rho: np.ndarray,
    rho_max: np.ndarray,
    delta: float,
    listed: np.ndarray,
    count: int,
) -> bool:
    """Whether the interval bound of some column is below delta (module docstring).

    ``rho`` is ``(C, n)`` here (each column's reaches together), ``rho_max``
    ``(n,)`` its largest entry per joint.  A column
    that is +inf at an end (not computed there: :func:`between_violation`)
    is not below.  The columns ``listed[:count]`` (-1: all).
    """
    c_count, n = rho.shape
    most = 0.0  # the largest travel of any column: sum_i |dq_i| max_c rho[c, i]
    for i in range(n):
        most += abs(qb[i] - qa[i]) * rho_max[i]
    for k in range(c_count if count < 0 else count):
        c = k if count < 0 else listed[k]
        a, b = da[c], db[c]
        if a == math.inf or b == math.inf:
            continue
        if a < delta or b < delta:
            return True
        if a + b - most >= 2.0 * delta:  # clear whatever this column's reach
            continue
        if _column_bound(qa, qb, da, db, rho, c) < delta:
            return True
    return False


@_inner
def _link_margin(
    d: np.ndarray, column_link: np.ndarray, delta: float, listed: np.ndarray, count: int
) -> float:
    """Sum over links of max(0, delta - the link's least column value) [m].

    ``column_link`` is ascending, so a link's columns are consecutive (and
    so are they in ``listed[:count]``, ascending; -1: every column).
    """
    total = 0.0
    k = 0
    k_count = column_link.shape[0] if count < 0 else count
    while k < k_count:
        link = column_link[k if count < 0 else listed[k]]
        least = math.inf
        while k < k_count:
            c = k if count < 0 else listed[k]
            if column_link[c] != link:
                break
            least = min(least, d[c])
            k += 1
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
                q[b, r], q[b, r + 1], columns[b, r], columns[b, r + 1], rho, rho_max, delta,
                _EVERY, -1,
            )  # fmt: skip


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
        margin: Output ``(I,)``: the margin violation at the m - 1 cuts [m].
        keep: Output ``(I, m)``: whether piece p (between points p and p + 1)
            has both ends at or above delta in every column and a bound below
            it in some column.
        first, stop, step: The intervals computed, ``range(first, stop, step)``.
    """
    m = keep.shape[1]
    for i in range(first, stop, step):
        total = 0.0
        for p in range(1, m):
            total += _link_margin(ends_d[i, p], column_link, delta, _EVERY, -1)
        margin[i] = total
        clear_prev = _clear(ends_d[i, 0], delta, _EVERY, -1)
        for p in range(m):
            clear = _clear(ends_d[i, p + 1], delta, _EVERY, -1)
            keep[i, p] = (
                clear_prev
                and clear
                and _below(ends_q[i, p], ends_q[i, p + 1], ends_d[i, p], ends_d[i, p + 1], rho,
                           rho_max, delta, _EVERY, -1)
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
    delta: float,
    low: np.ndarray,
    out: np.ndarray,
) -> None:
    """The margin violation of the pieces left after the last level [m].

    Args:
        qa, qb: ``(K, n)`` the pieces' ends [rad]; da, db ``(K, C)`` their
            column clearances [m].
        rho: ``(C, n)`` as for :func:`interval_flags_into`.
        column_link, delta: As for :func:`level_into`.
        low: Work ``(C,)``.
        out: Output ``(K,)``: sum over links of max(0, delta - least column bound).
    """
    for i in range(qa.shape[0]):
        out[i] = _leftover(qa[i], qb[i], da[i], db[i], rho, column_link, delta, low, _EVERY, -1)


@_inner
def _copy(src: np.ndarray, dst: np.ndarray) -> None:
    """``dst[:] = src`` for 1-D arrays, without numba's overlap check and temporary."""
    for i in range(src.shape[0]):
        dst[i] = src[i]


@_inner
def _leftover(
    qa: np.ndarray,
    qb: np.ndarray,
    da: np.ndarray,
    db: np.ndarray,
    rho: np.ndarray,
    column_link: np.ndarray,
    delta: float,
    low: np.ndarray,
    listed: np.ndarray,
    count: int,
) -> float:
    """The margin violation of one piece left below delta after the last level [m].

    Over the columns ``listed[:count]`` (-1: all).
    """
    for k in range(rho.shape[0] if count < 0 else count):
        c = k if count < 0 else listed[k]
        low[c] = _column_bound(qa, qb, da, db, rho, c)
    return _link_margin(low, column_link, delta, listed, count)


@_jit
def between_rows_into(
    coefficients: np.ndarray,
    durations: np.ndarray,
    k: int,
    q: np.ndarray,
    columns: np.ndarray,
    rho: np.ndarray,
    rho_max: np.ndarray,
    delta: float,
    levels: np.ndarray,
    n_links: int,
    joint_turn: np.ndarray,
    joint_translation: np.ndarray,
    geometry_joint: np.ndarray,
    geometry_center: np.ndarray,
    geometry_half: np.ndarray,
    geometry_radius: np.ndarray,
    geometry_kind: np.ndarray,
    box_axes: np.ndarray,
    box_half: np.ndarray,
    pairs: np.ndarray,
    pair_mode: np.ndarray,
    column_start: np.ndarray,
    column_link: np.ndarray,
    cull: float,
    slack: float,
    rows: np.ndarray,
    out: np.ndarray,
    unresolved: np.ndarray,
    first: int,
    stop: int,
    step: int,
) -> None:
    """The whole check of rows ``rows`` in one pass, where no cut needs Coal.

    Each interval whose bound is below delta is refined depth first: a
    piece of level L gets ``levels[L] - 1`` cuts, their column clearances
    from the closed forms of :func:`planner.model.distance.pair_values_into`
    (only the columns whose bound over the piece is below delta), their
    margins, and its sub-pieces that go on; a piece past the last level adds
    its leftover margin.  The same cuts, values and sums as the level-wise
    :func:`between_levels` (summed in another order).  A row where some cut
    has a pair without a closed form below delta (Coal's to decide) is left
    to :func:`between_levels`: ``unresolved``.

    Args:
        coefficients, durations, k, q, columns: As for :func:`between_violation`.
        rho, rho_max: ``(C, n)`` and ``(n,)`` as for :func:`interval_flags_into`.
        delta: Clearance margin [m].
        levels: Pieces per cut at each level (each >= 2).
        n_links: Number of links.
        joint_turn .. column_link: The compiled geometry of the collision
            model (:attr:`planner.model.distance.PairBounds.kernel_geometry`).
        cull, slack: As for :func:`planner.model.distance.pair_values_into`.
        rows: ``(K,)`` the rows of the arrays above to check.
        out: Output ``(K,)``: the violation [m] of row ``rows[i]`` (0 where unresolved).
        unresolved: Output ``(K,)``: a cut needed Coal.
        first, stop, step: The entries of ``rows`` computed, ``range(first, stop, step)``.
    """
    n_samples, n = q.shape[1], q.shape[2]
    c_count = columns.shape[2]
    depth = levels.shape[0]
    m_max = 2
    size = 2
    for level in range(depth):
        m_max = max(m_max, levels[level])
        size += levels[level]
    rot, pos, local, start, full, center, length2, reach = kernel_workspace(
        n, geometry_joint, geometry_center, geometry_half, geometry_radius, geometry_kind,
        box_half,
    )  # fmt: skip
    s_lo, s_hi = np.empty(size), np.empty(size)
    s_level = np.empty(size, dtype=np.int64)
    s_qa, s_qb = np.empty((size, n)), np.empty((size, n))
    s_da, s_db = np.empty((size, c_count)), np.empty((size, c_count))
    ends_q, ends_d = np.empty((m_max + 1, n)), np.empty((m_max + 1, c_count))
    cut_link = np.empty((m_max + 1, n_links))
    active = np.empty(c_count, dtype=np.int64)
    near = np.empty(c_count, dtype=np.int64)
    low = np.empty(c_count)
    no_mask = np.empty((0, c_count), dtype=np.bool_)
    no_pairs = np.empty((0, pairs.shape[0]))
    no_need = np.empty((0, pairs.shape[0]), dtype=np.bool_)
    for i_row in range(first, stop, step):
        b = rows[i_row]
        total = 0.0
        bad = False
        for r in range(n_samples - 1):
            qa, qb, da, db = q[b, r], q[b, r + 1], columns[b, r], columns[b, r + 1]
            if not _below(qa, qb, da, db, rho, rho_max, delta, _EVERY, -1):
                continue
            # the columns whose bound over the interval is not at least delta: no
            # other can add a margin or keep a piece at any level (module
            # docstring), so the pieces look at these alone
            n_active = 0
            for c in range(c_count):
                if not _column_bound(qa, qb, da, db, rho, c) >= delta:
                    active[n_active] = c
                    n_active += 1
            seg = r // k
            h = durations[b, seg] / k
            s_lo[0] = (r % k) * h
            s_hi[0] = s_lo[0] + h
            s_level[0] = 0
            _copy(qa, s_qa[0])
            _copy(qb, s_qb[0])
            for i in range(n_active):
                c = active[i]
                s_da[0, c] = da[c]
                s_db[0, c] = db[c]
            top = 1
            while top > 0 and not bad:
                top -= 1
                lo, hi, level = s_lo[top], s_hi[top], s_level[top]
                if level == depth:
                    total += _leftover(
                        s_qa[top], s_qb[top], s_da[top], s_db[top], rho, column_link, delta,
                        low, active, n_active,
                    )  # fmt: skip
                    continue
                m = levels[level]
                _copy(s_qa[top], ends_q[0])
                _copy(s_qb[top], ends_q[m])
                n_near = 0
                for i in range(n_active):
                    c = active[i]
                    ends_d[0, c] = s_da[top, c]
                    ends_d[m, c] = s_db[top, c]
                    # only the columns whose bound is below delta get values at the cuts
                    if _column_bound(ends_q[0], ends_q[m], ends_d[0], ends_d[m], rho, c) < delta:
                        near[n_near] = c
                        n_near += 1
                poly = coefficients[b, seg]
                for p in range(1, m):
                    t = lo + (hi - lo) * (p / m)
                    for j in range(n):
                        ends_q[p, j] = poly[j, 0] + t * (
                            poly[j, 1] + t * (poly[j, 2] + t * (poly[j, 3] + t * (
                                poly[j, 4] + t * poly[j, 5])))
                        )  # fmt: skip
                    place_geometry(
                        ends_q[p], joint_turn, joint_translation, geometry_joint,
                        geometry_center, geometry_half, rot, pos, local, start, full, center,
                    )  # fmt: skip
                    for i in range(n_active):
                        ends_d[p, active[i]] = math.inf
                    coal = columns_at(
                        p, -1, no_mask, geometry_radius, geometry_kind, box_axes, box_half,
                        pairs, pair_mode, column_start, column_link, delta, cull, slack, start,
                        full, center, length2, reach, ends_d, cut_link, -1, no_pairs, no_need,
                        near, n_near,
                    )  # fmt: skip
                    if coal > 0:
                        bad = True
                        break
                    total += _link_margin(ends_d[p], column_link, delta, active, n_active)
                if bad:
                    break
                width = (hi - lo) / m
                clear_prev = _clear(ends_d[0], delta, active, n_active)
                for p in range(m):
                    clear = _clear(ends_d[p + 1], delta, active, n_active)
                    if (
                        clear_prev
                        and clear
                        and _below(
                            ends_q[p], ends_q[p + 1], ends_d[p], ends_d[p + 1], rho, rho_max,
                            delta, active, n_active,
                        )
                    ):  # fmt: skip
                        s_lo[top] = lo + p * width
                        s_hi[top] = s_lo[top] + width
                        s_level[top] = level + 1
                        _copy(ends_q[p], s_qa[top])
                        _copy(ends_q[p + 1], s_qb[top])
                        for i in range(n_active):
                            c = active[i]
                            s_da[top, c] = ends_d[p, c]
                            s_db[top, c] = ends_d[p + 1, c]
                        top += 1
                    clear_prev = clear
            if bad:
                break
        out[i_row] = 0.0 if bad else total
        unresolved[i_row] = bad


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
    fused: bool = True,
    rows: np.ndarray | None = None,
) -> np.ndarray:
    """Violation of the clearance margin between the samples of R trajectories [m].

    Each row in one compiled pass (:func:`between_rows_into`) where its cuts
    need no Coal, the others level by level (:func:`between_levels`): the
    same result to rounding (tests/test_between.py).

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
        fused: False: every row level by level.
        rows: ``(K,)`` the rows to check (default: all), which the one-pass
            kernel reads in place.

    Returns:
        ``(K,)`` the violation of each row checked (module docstring).
    """
    if rows is None:
        rows = np.arange(len(q))
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    if not fused or columns.shape[-1] == 0 or len(rows) == 0:
        return between_levels(
            bounds, coefficients[rows], durations[rows], k, q[rows], columns[rows], rho, delta,
            levels, num_threads,
        )  # fmt: skip
    q = np.ascontiguousarray(q, dtype=float)
    columns = np.ascontiguousarray(columns, dtype=float)
    rho_t = np.ascontiguousarray(np.transpose(rho), dtype=float)  # (C, n): per column
    coefficients = np.ascontiguousarray(coefficients, dtype=float)
    total = np.empty(len(rows))
    unresolved = np.empty(len(rows), dtype=np.bool_)
    args = (
        coefficients,
        np.ascontiguousarray(durations, dtype=float),
        int(k),
        q,
        columns,
        rho_t,
        np.ascontiguousarray(rho_t.max(axis=0)),
        float(delta),
        np.ascontiguousarray(levels, dtype=np.int64),
        bounds.collision.pair_index.shape[0],
        *bounds.kernel_geometry,
        float(delta) + CULL,
        SLACK,
        rows,
        total,
        unresolved,
    )
    run_parts(between_rows_into, args, len(rows), parallel_kernels(num_threads), min_rows=4)
    left = np.flatnonzero(unresolved)
    if left.size:
        at = rows[left]
        total[left] = between_levels(
            bounds, coefficients[at], durations[at], k, q[at], columns[at], rho, delta, levels,
            num_threads,
        )  # fmt: skip
    return total


def between_levels(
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
    """:func:`between_violation` level by level over every interval at once, Coal between.

    Kernels find the intervals to cut (:func:`interval_flags_into`), place
    the cuts (:func:`cuts_into`) and sum the margins and pick the pieces of
    the next level (:func:`level_into`); the clearances at the cuts come from
    :meth:`PairBounds.columns` (Coal where a pair without a closed form comes
    within delta).  Arguments and result as for :func:`between_violation`.
    """
    total = np.zeros(len(q))
    c_count = columns.shape[-1]
    if c_count == 0 or len(q) == 0:  # nothing to touch
        return total
    n = q.shape[-1]
    link = bounds.column_link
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
        step = (ends_q, ends_d, rho_t, rho_max, link, delta, margin, keep)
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
        leftover_into(qa, qb, da, db, rho_t, link, delta, np.empty(c_count), left)
        total += np.bincount(row, weights=left, minlength=len(total))
    return total
