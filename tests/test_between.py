"""The general backend's between-sample check (:mod:`planner.search.between`).

Checked against a direct numpy transcription of its definition (the cuts,
the per-link margins, the pieces kept) on the UR5 shelf scenario, and for
soundness: where it finds no violation, Coal finds every link at least the
margin away from everything at dense times between the samples.
"""

from __future__ import annotations

import numpy as np
import pytest

import planner
from planner.model import distance
from planner.search.between import between_violation
from planner.task.objective import genes_trajectory


def _reference(bounds, coefficients, durations, k, q, cols, rho, delta, levels):
    """The check's definition, level by level in plain numpy."""
    n_links = bounds.collision.pair_index.shape[0]

    def margin(values):  # (..., C) -> (...): sum over links of max(0, delta - least column)
        least = np.full(values.shape[:-1] + (n_links,), np.inf)
        for c, link in enumerate(bounds.column_link):
            least[..., link] = np.minimum(least[..., link], values[..., c])
        return np.maximum(delta - least, 0.0).sum(axis=-1)

    def low(qa, qb, da, db):
        travel = np.abs(qb - qa) @ rho
        return np.minimum(np.minimum(da, db), 0.5 * (da + db - travel))

    total = np.zeros(len(q))
    row, r = np.nonzero((low(q[:, :-1], q[:, 1:], cols[:, :-1], cols[:, 1:]) < delta).any(-1))
    seg = r // k
    lo = (r % k) * (durations[row, seg] / k)
    hi = lo + durations[row, seg] / k
    qa, qb, da, db = q[row, r], q[row, r + 1], cols[row, r], cols[row, r + 1]
    for m in levels:
        if not row.size:
            break
        tau = lo[:, None] + (hi - lo)[:, None] * (np.arange(1, m) / m)
        c = coefficients[row, seg][:, None]
        t = tau[..., None]
        qc = sum(c[..., p] * t**p for p in range(6))
        _, dc, _, _ = bounds.columns(qc, delta)
        np.add.at(total, row, margin(dc).sum(axis=1))
        ends_q = np.concatenate([qa[:, None], qc, qb[:, None]], axis=1)
        ends_d = np.concatenate([da[:, None], dc, db[:, None]], axis=1)
        pieces = low(ends_q[:, :-1], ends_q[:, 1:], ends_d[:, :-1], ends_d[:, 1:])
        ends = (ends_d >= delta).all(axis=-1)
        i, piece = np.nonzero(ends[:, :-1] & ends[:, 1:] & (pieces < delta).any(axis=-1))
        width = (hi - lo)[i] / m
        lo = lo[i] + piece * width
        hi = lo + width
        row, seg = row[i], seg[i]
        qa, qb = ends_q[i, piece], ends_q[i, piece + 1]
        da, db = ends_d[i, piece], ends_d[i, piece + 1]
    if row.size:
        np.add.at(total, row, margin(low(qa, qb, da, db)))
    return total


@pytest.fixture(scope="module")
def ur5():
    return planner.build_problem(planner.load_scenario("builtin:ur5_shelf.toml"))


@pytest.fixture(scope="module")
def batch(ur5):
    """Trajectories near a plan (many pass close to the shelf), their samples and columns."""
    rng = np.random.default_rng(4)
    plan = planner.plan(ur5, seed=0)
    ch = ur5.chromosome
    scale = np.geomspace(1e-4, 3e-2, 120)[:, None]  # from a hair to a few percent of the ranges
    near = plan.genes + scale * (ch.upper - ch.lower) * rng.standard_normal((120, ch.size))
    genes = np.clip(near, ch.lower, ch.upper)
    traj, reachable = genes_trajectory(ur5, genes)
    k = ur5.scenario.trajectory.samples_per_segment
    s = traj.sample(k)
    bounds = distance.pair_bounds(ur5.search_collision)
    delta = 0.005  # wider than the default margin: more cuts, more of the check exercised
    _, cols, _, _ = bounds.columns(s.q, delta)
    keep = reachable & (cols.min(axis=(1, 2)) > 0.0)  # no sample in contact, as refine() asks
    rho = ur5.search_collision.target_reach()[:, bounds.column_groups]
    return bounds, traj, k, s.q[keep], cols[keep], rho, delta, np.flatnonzero(keep)


@pytest.mark.parametrize("fused", [True, False])
@pytest.mark.parametrize("levels", [(8, 4), (2, 2, 2, 2, 2), (3, 4)])
def test_between_violation_is_its_definition(batch, levels, fused):
    """Both paths (one compiled pass per row, and level by level) equal the
    definition; the compiled pass leaves no row of this batch to the other."""
    bounds, traj, k, q, cols, rho, delta, rows = batch
    levels = np.array(levels, dtype=np.int64)
    args = (traj.coefficients[rows], traj.durations[rows], k, q, cols, rho, delta, levels)
    got = between_violation(bounds, *args, num_threads=2, fused=fused)
    want = _reference(bounds, *args)
    assert len(rows) > 20 and (want > 0).sum() > 5 and (want == 0).sum() >= 3
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)
    assert np.array_equal(got == 0, want == 0)
    assert (~_unresolved(bounds, *args)).sum() > 20  # the one-pass kernel did the rows
    one = between_violation(bounds, *args, num_threads=1, fused=fused)
    np.testing.assert_array_equal(one, got)  # threads change nothing


def test_no_violation_means_clear_between_the_samples(batch):
    """Soundness: where the check adds nothing (and the samples keep delta),
    Coal's distances at 16 times per sample interval keep delta too."""
    bounds, traj, k, q, cols, rho, delta, rows = batch
    levels = np.array([8, 4], dtype=np.int64)
    v = between_violation(
        bounds, traj.coefficients[rows], traj.durations[rows], k, q, cols, rho, delta, levels, 2
    )
    clear = (v == 0) & (cols.min(axis=(1, 2)) >= delta)
    assert clear.sum() >= 3
    search = bounds.collision
    for i in np.flatnonzero(clear)[:4]:
        total = traj.durations[rows[i]].sum()
        t = np.linspace(0.0, total, 16 * (q.shape[1] - 1) + 1)
        dense = traj.at(t).q[rows[i]]
        d = search.distances(dense)
        assert np.nanmin(d) >= delta - 1e-7


def _unresolved(bounds, coefficients, durations, k, q, cols, rho, delta, levels):
    """Rows the one-pass kernel leaves to the level-by-level check (a cut needs Coal)."""
    from planner.model.distance import CULL, SLACK
    from planner.search.between import between_rows_into

    rho_t = np.ascontiguousarray(rho.T)
    out, unresolved = np.empty(len(q)), np.empty(len(q), dtype=bool)
    between_rows_into(
        np.ascontiguousarray(coefficients), np.ascontiguousarray(durations), k,
        np.ascontiguousarray(q), np.ascontiguousarray(cols), rho_t, rho_t.max(axis=0), delta,
        levels, bounds.collision.pair_index.shape[0], *bounds.kernel_geometry, delta + CULL,
        SLACK, np.arange(len(q)), out, unresolved, 0, len(q), 1,
    )  # fmt: skip
    return unresolved


def test_rows_whose_cuts_need_coal_are_checked_level_by_level():
    """The Panda's cylinder has no closed form, and a capsule whose core meets a
    box gets Coal's depth: where a cut needs Coal, the one-pass kernel hands
    its row to the level-by-level check; the result is the definition either
    way (random plans: most of them touch something)."""
    panda = planner.build_problem(planner.load_scenario("builtin:panda_table.toml"))
    rng = np.random.default_rng(5)
    ch = panda.chromosome
    genes = ch.random(rng, 160)
    traj, reachable = genes_trajectory(panda, genes)
    k = panda.scenario.trajectory.samples_per_segment
    s = traj.sample(k)
    bounds = distance.pair_bounds(panda.search_collision)
    assert not bounds.exact.all()  # the cylinder's pairs are bounds
    delta = 0.05  # wide: many cuts near the cylinder
    _, cols, _, _ = bounds.columns(s.q, delta)
    keep = np.flatnonzero(reachable)
    rho = panda.search_collision.target_reach()[:, bounds.column_groups]
    levels = np.array([8, 4], dtype=np.int64)
    args = (traj.coefficients[keep], traj.durations[keep], k, s.q[keep], cols[keep], rho, delta)
    unresolved = _unresolved(bounds, *args, levels)
    assert unresolved.sum() >= 3 and (~unresolved).sum() >= 3
    got = between_violation(bounds, *args, levels, num_threads=2)
    want = _reference(bounds, *args, levels)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)
    level = between_violation(bounds, *args, levels, num_threads=2, fused=False)
    np.testing.assert_array_equal(got[unresolved], level[unresolved])  # the same code
    np.testing.assert_allclose(got, level, rtol=1e-12, atol=1e-15)  # sums in another order
