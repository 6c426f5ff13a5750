"""The compiled per-trajectory sums are numpy's, to the bit.

:func:`planner.search.sums.trajectory_sums_into` replaces ten numpy
reductions of the general search pass; the search's plans stay the same only
if every value is bit for bit what the numpy expression gives, so each is
compared with ``np.array_equal`` on random batches of the shapes the search
makes (n joints, N samples, L links, end effector in the plane or in space),
with terms spanning many orders of magnitude (so that any other order of
addition shows), links without columns (+inf) and contacts.
"""

from __future__ import annotations

import numpy as np
import pytest

from planner.search import sums


def _numpy_sums(q, ee, link, lower, upper, delta, below, band, contact):
    excess = np.maximum(lower - q, 0.0)
    excess += np.maximum(q - upper, 0.0)
    nearest = link.min(axis=-1)
    depth = np.maximum(-link, 0.0).sum(axis=-1)
    touching = depth > 0.0
    return nearest, {
        sums.EXCESS: excess.sum(axis=(1, 2)),
        sums.MARGIN: np.maximum(delta - link, 0.0).sum(axis=(1, 2)),
        sums.COUNT: (nearest < below).sum(axis=1),
        sums.NEAR: (np.abs(nearest) <= band).sum(axis=1),
        sums.DEPTH: (contact * touching + depth).sum(axis=1),
        sums.TOUCHING: touching.any(axis=1),
        sums.F_THETA: np.abs(np.diff(q, axis=1)).sum(axis=(1, 2)),
        sums.F_TRAJ: np.linalg.norm(np.diff(ee, axis=1), axis=-1).sum(axis=1),
    }


def _spread(rng, shape):
    """Signed values over 12 orders of magnitude."""
    return rng.standard_normal(shape) * np.exp(rng.uniform(-14.0, 14.0, shape))


@pytest.mark.parametrize(
    ("n", "samples", "links", "dim"),
    [(3, 101, 3, 2), (6, 101, 6, 3), (7, 101, 7, 3), (5, 11, 5, 3), (6, 251, 6, 3), (2, 3, 1, 2)],
)
def test_every_sum_is_numpys_to_the_bit(n, samples, links, dim):
    rng = np.random.default_rng(n * 1000 + samples)
    b = 17
    q = _spread(rng, (b, samples, n))
    ee = _spread(rng, (b, samples, dim))
    link = _spread(rng, (b, samples, links)) * 1e-6
    link[rng.random(link.shape) < 0.1] = np.inf  # links without columns
    link[3] = np.abs(link[3])  # a row without contact
    lower, upper = -np.abs(_spread(rng, n)), np.abs(_spread(rng, n))
    args = (1e-3, -1e-9, 1e-7, 1e-6)
    nearest = np.empty((b, samples))
    out = np.empty((b, sums.SUMS))
    sums.trajectory_sums_into(q, ee, link, lower, upper, *args, nearest, out, 0, b, 1)
    want_nearest, want = _numpy_sums(q, ee, link, lower, upper, *args)
    assert np.array_equal(nearest, want_nearest)
    for column, value in want.items():
        assert np.array_equal(out[:, column], value.astype(float)), column
    assert 0 < out[:, sums.TOUCHING].sum() < b  # both kinds of row
    # the rows dealt to two parts are the rows of one
    halves = np.empty_like(out)
    for first in (0, 1):
        sums.trajectory_sums_into(q, ee, link, lower, upper, *args, nearest, halves, first, b, 2)
    assert np.array_equal(halves, out)


@pytest.mark.parametrize("size", [1, 7, 8, 9, 127, 128, 129, 300, 606, 1000, 5000])
def test_pairwise_sum_is_numpys_row_sum(size):
    rng = np.random.default_rng(size)
    a = _spread(rng, (4, size))
    from numba import njit

    @njit
    def rows(x, frames, values):
        out = np.empty(x.shape[0])
        for i in range(x.shape[0]):
            out[i] = sums.pairwise_sum(x[i], 0, x.shape[1], frames, values)
        return out

    assert np.array_equal(rows(a, np.empty((64, 3), dtype=np.int64), np.empty(64)), a.sum(axis=1))


@pytest.mark.parametrize(("n", "samples"), [(6, 101), (7, 101), (6, 11), (3, 1001)])
def test_speed_sums_are_numpys_to_the_bit(n, samples):
    """The velocity floor's peak ratio and the speed excess at a time scale s:
    the numpy expressions of the search (``velocity_excess`` of ``qd / s``)."""
    rng = np.random.default_rng(samples + n)
    b = 9
    qd = _spread(rng, (b, samples, n))
    limits = np.abs(_spread(rng, n))
    scale = np.concatenate([np.ones(3), np.exp(rng.uniform(-3.0, 3.0, b - 3))])
    peak, excess = np.empty(b), np.empty(b)
    sums.speed_sums_into(qd, limits, scale, peak, excess)
    slower = qd / scale[:, None, None]
    assert np.array_equal(peak, (np.abs(slower) / limits).max(axis=(1, 2)))
    assert np.array_equal(excess, np.maximum(np.abs(slower) - limits, 0.0).sum(axis=(1, 2)))
    assert np.array_equal(peak[:3], (np.abs(qd[:3]) / limits).max(axis=(1, 2)))  # s = 1: qd
