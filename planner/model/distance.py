"""Link-target distances for any arm: one compiled pass, closed forms, then Coal.

The general search path (:mod:`planner.search.evaluator`, backend ``general``)
needs, at every sample, how far each link is from each target (an obstacle,
or a body it is checked against for self-collision) wherever that is below
the clearance margin delta, and a lower bound elsewhere.  Coal answers
exactly, but one pair at a time (Pinocchio has batched collision queries,
``computeCollisionsInParallel``, and no batched distance query), at about 3
us per pair from Python.  So :class:`PairBounds` runs one compiled pass
(:func:`pair_values_into`) over a batch of configurations:

1. the forward kinematics of the serial chain (joint placements, then the
   rotation about each joint's axis, as
   :func:`planner.model.kinematics.forward_kinematics`), each collision
   geometry held in a sphere-swept segment (exact for capsules and spheres;
   the axis and radius of a cylinder; the longest axis of the local AABB and
   the half diagonal across it for any other shape), and the end effector;
2. per collision pair, the **closed form** where the shapes have one: a
   capsule or a sphere against a capsule or a sphere (segment-segment
   distance less both radii), a halfspace (plane distance less the radius)
   or a box of the world (the core segment's distance to the box, exact:
   :func:`_segment_box`, less the radius; where the core meets the box the
   depth is Coal's).  Coal's signed distance equals these to ~1e-9 m
   (tests/test_distance.py), penetration included: inflating a convex shape
   by r lowers its signed distance to any other by exactly r;
3. for the other pairs, a **lower bound** of Coal's distance (segment
   distances, a box's three slabs) less ``SLACK``; those within delta go to
   Coal (:meth:`planner.model.collision.CollisionModel.pair_distances`);
4. two cheap shortcuts that change no value below delta: a pair whose
   bounding spheres are at least delta + ``CULL`` apart gets that bound
   (delta + ``CULL``) without its closed form, and a box whose nearest slab
   is that far gets the slab bound;
5. per (link, target) *column*, the least of its pairs, per link the least
   of its columns; optionally the gravity torques G(q) of the same
   kinematics (the repair of the search needs them at every sample:
   :meth:`PairBounds.gravity`, Pinocchio's ``computeGeneralizedGravity`` to
   rounding), and only chosen columns (:meth:`PairBounds.columns`' ``mask``:
   the between-sample check asks for the few near delta).

Measured on the UR5 shelf scenario (seed 0, 1.2 million configurations: the
samples of the search and the cuts of its between-sample check; 2-core VM):
2.7 us per configuration (49 pairs) on one thread, 1.4 us on two, against
5.4 us on two for the bounds alone and the numpy reduction to columns
before the closed forms, the shortcuts and the fused reduction
(docs/performance.md); 1 % of the configurations need Coal.  The first
version, numpy for the bounds, cost about 10 ms per elementwise operation
over the 3.9 million pairs of a paper run.
"""

from __future__ import annotations

import math
from functools import lru_cache

import coal
import numpy as np
from numba import njit

from planner.model.collision import CollisionModel
from planner.parallel import parallel_kernels, run_parts

__all__ = [
    "SLACK",
    "PairBounds",
    "columns_at",
    "kernel_workspace",
    "pair_bounds",
    "pair_values_into",
    "place_geometry",
]

#: Subtracted from every bound [m]: rounding in the bound and Coal's own
#: tolerance (GJK 1e-9) can never make a pair the bound clears closer than delta.
SLACK = 1e-7

#: :meth:`PairBounds.columns` gives a pair whose bounding spheres are at least
#: delta + CULL apart that distance as its bound [m], without the closed form:
#: such a pair is far from the margin, and the between-sample check only cuts
#: where a bound lies within half a motion's reach of delta.
CULL = 0.05

#: A capsule's core segment this close to a box [m] may meet it (the closed form
#: rounds to ~1e-17 there): its distance is Coal's (a penetration depth).
CORE_CONTACT = 1e-9

#: Kinds of geometry in the kernel: a sphere-swept segment, a halfspace, a box.
_SWEPT, _HALFSPACE, _BOX = 0, 1, 2

_jit = njit(cache=True, nogil=True, error_model="numpy")
_inner = njit(cache=True, nogil=True, error_model="numpy", inline="always")


@_inner
def _segment_distance(p: np.ndarray, d: np.ndarray, dd: np.ndarray, g1: int, g2: int) -> float:
    """Distance between segments p[g] + s d[g], s in [0, 1], of rows g1 and g2.

    ``dd`` holds each |d[g]|^2.  C. Ericson, Real-Time Collision Detection
    (2005), 5.1.9.
    """
    r0, r1, r2 = p[g1, 0] - p[g2, 0], p[g1, 1] - p[g2, 1], p[g1, 2] - p[g2, 2]
    u0, u1, u2 = d[g1, 0], d[g1, 1], d[g1, 2]
    v0, v1, v2 = d[g2, 0], d[g2, 1], d[g2, 2]
    a, e = dd[g1], dd[g2]
    f = v0 * r0 + v1 * r1 + v2 * r2
    s = t = 0.0
    if a <= 0.0 and e <= 0.0:
        pass
    elif a <= 0.0:
        t = min(max(f / e, 0.0), 1.0)
    else:
        c = u0 * r0 + u1 * r1 + u2 * r2
        if e <= 0.0:
            s = min(max(-c / a, 0.0), 1.0)
        else:
            b = u0 * v0 + u1 * v1 + u2 * v2
            denom = a * e - b * b
            if denom > 0.0:
                s = min(max((b * f - c * e) / denom, 0.0), 1.0)
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = min(max(-c / a, 0.0), 1.0)
            elif t > 1.0:
                t = 1.0
                s = min(max((b - c) / a, 0.0), 1.0)
    x = r0 + u0 * s - v0 * t
    y = r1 + u1 * s - v1 * t
    z = r2 + u2 * s - v2 * t
    return math.sqrt(x * x + y * y + z * z)


@_inner
def _place(
    q: np.ndarray,
    joint_turn: np.ndarray,
    joint_translation: np.ndarray,
    rot: np.ndarray,
    pos: np.ndarray,
    local: np.ndarray,
) -> None:
    """Joint frames of configuration ``q`` ``(n,)``: ``rot[j], pos[j]`` of joint j (0: the world).

    p_j = p_{j-1} + R_{j-1} t_j;  R_j = R_{j-1} M_j Rot(a_j, q_j), with
    M_j Rot(a_j, q) = M_j + sin(q) M_j K_j + (1 - cos(q)) M_j K_j^2 (Rodrigues,
    K_j the cross-product matrix of the unit axis a_j): ``joint_turn[j]``
    holds the three matrices.
    """
    n = q.shape[0]
    for j in range(n):
        for i in range(3):
            acc = pos[j, i]
            for c in range(3):
                acc += rot[j, i, c] * joint_translation[j, c]
            pos[j + 1, i] = acc
        sn = math.sin(q[j])
        v = 1.0 - math.cos(q[j])
        for i in range(3):
            for c in range(3):
                local[i, c] = (
                    joint_turn[j, 0, i, c]
                    + sn * joint_turn[j, 1, i, c]
                    + v * joint_turn[j, 2, i, c]
                )
        for i in range(3):
            for c in range(3):
                rot[j + 1, i, c] = (
                    rot[j, i, 0] * local[0, c]
                    + rot[j, i, 1] * local[1, c]
                    + rot[j, i, 2] * local[2, c]
                )


def joint_turns(rotation: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """``(n, 3, 3, 3)`` [M_j, M_j K_j, M_j K_j^2] of joint placements M_j and unit axes a_j.

    The matrices :func:`_place` turns a joint with (K_j: the cross-product matrix of a_j).
    """
    out = np.empty((len(axes), 3, 3, 3))
    for j, (M, a) in enumerate(zip(rotation, axes, strict=True)):
        K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
        out[j] = (M, M @ K, M @ K @ K)
    return out


@_inner
def _box_slope(
    a0: float, a1: float, a2: float, u0: float, u1: float, u2: float,
    h0: float, h1: float, h2: float, s: float,
) -> float:  # fmt: skip
    """Half the derivative in s of the squared distance of a + s u to the box |x_i| <= h_i."""
    g = 0.0
    x = a0 + s * u0
    if x > h0:
        g += (x - h0) * u0
    elif x < -h0:
        g += (x + h0) * u0
    x = a1 + s * u1
    if x > h1:
        g += (x - h1) * u1
    elif x < -h1:
        g += (x + h1) * u1
    x = a2 + s * u2
    if x > h2:
        g += (x - h2) * u2
    elif x < -h2:
        g += (x + h2) * u2
    return g


@_inner
def _box_point(x0: float, x1: float, x2: float, h0: float, h1: float, h2: float) -> float:
    """Distance of the point x to the box |x_i| <= h_i (0 inside)."""
    e0 = max(abs(x0) - h0, 0.0)
    e1 = max(abs(x1) - h1, 0.0)
    e2 = max(abs(x2) - h2, 0.0)
    return math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)


@_inner
def _segment_box(
    a0: float, a1: float, a2: float, u0: float, u1: float, u2: float,
    h0: float, h1: float, h2: float,
) -> float:  # fmt: skip
    """Distance of the segment a + s u, s in [0, 1], to the box |x_i| <= h_i (box frame) [m].

    The squared distance of a + s u to the box is a convex, continuously
    differentiable, piecewise quadratic function of s, with breaks where a
    coordinate crosses a face plane (s = (+-h_i - a_i) / u_i); its slope is
    piecewise linear and nondecreasing.  The least value is at s = 0 or 1
    when the slope does not change sign, else at the root of the slope,
    which is linear between the two breaks that bracket it: exact to
    rounding.  0 when the segment meets the box.
    """
    g = _box_slope(a0, a1, a2, u0, u1, u2, h0, h1, h2, 0.0)
    if g >= 0.0:
        return _box_point(a0, a1, a2, h0, h1, h2)
    gr = _box_slope(a0, a1, a2, u0, u1, u2, h0, h1, h2, 1.0)
    if gr <= 0.0:
        return _box_point(a0 + u0, a1 + u1, a2 + u2, h0, h1, h2)
    sl, gl, sr = 0.0, g, 1.0
    for k in range(6):  # shrink [sl, sr] to the breaks next to the root
        a, u, h = (a0, u0, h0) if k < 2 else ((a1, u1, h1) if k < 4 else (a2, u2, h2))
        if u == 0.0:
            continue
        s = ((h if k % 2 == 0 else -h) - a) / u
        if sl < s < sr:
            gs = _box_slope(a0, a1, a2, u0, u1, u2, h0, h1, h2, s)
            if gs < 0.0:
                sl, gl = s, gs
            else:
                sr, gr = s, gs
    s = min(max(sl - gl * (sr - sl) / (gr - gl), sl), sr)
    return _box_point(a0 + s * u0, a1 + s * u1, a2 + s * u2, h0, h1, h2)


#: How a pair's value is found (:func:`pair_values_into`): a lower bound (Coal
#: below delta); the closed form (capsules and spheres against each other or
#: a halfspace); the closed form unless the core segment meets the box (Coal).
_BOUND, _EXACT, _EXACT_BOX = 0, 1, 2


@_jit
def pair_values_into(
    q: np.ndarray,
    joint_turn: np.ndarray,
    joint_translation: np.ndarray,
    axes: np.ndarray,
    ee: np.ndarray,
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
    column_mask: np.ndarray,
    delta: float,
    cull: float,
    slack: float,
    ee_out: np.ndarray,
    column_out: np.ndarray,
    link_out: np.ndarray,
    coal_out: np.ndarray,
    pair_out: np.ndarray,
    need_out: np.ndarray,
    mass: np.ndarray,
    lever: np.ndarray,
    gravity: np.ndarray,
    gravity_out: np.ndarray,
    first: int,
    stop: int,
    step: int,
) -> None:
    """End effector, (link, target) and link clearances of M configurations.

    Each collision pair gets the closed-form distance where its shapes have
    one (``pair_mode``), else a lower bound of Coal's distance less
    ``slack``; a pair without the closed form whose value is below ``delta``
    needs Coal (counted in ``coal_out``; with ``pair_out`` and ``need_out``
    of M rows, flagged there with every pair value).

    Args:
        q: ``(M, n)`` joint angles [rad].
        joint_turn: ``(n, 3, 3, 3)`` each joint's placement rotation in its
            parent's frame and its turn (:func:`joint_turns`).
        joint_translation: ``(n, 3)`` each joint's placement translation [m].
        axes: ``(n, 3)`` unit joint axes in the joint frames.
        ee: ``(3,)`` end effector in the last joint's frame [m].
        geometry_joint: ``(G,)`` parent joint of each geometry (0: the world).
        geometry_center, geometry_half: ``(G, 3)`` centre and half axis of its
            sphere-swept segment in the parent joint's frame [m].
        geometry_radius: ``(G,)`` its radius [m].
        geometry_kind: ``(G,)`` 0: a sphere-swept segment; 1: a halfspace of
            the world (centre: a point of its surface, half axis: its unit
            outward normal); 2: a box of the world, also bounded by its three
            slabs (the segment's farthest slab gap: exact where a face is
            nearest).  Halfspaces and boxes are only ever the second of a pair.
        box_axes: ``(G, 3, 3)`` a box's unit axes in the world (rows).
        box_half: ``(G, 3)`` its half extents [m].
        pairs: ``(P, 2)`` geometry indices of each collision pair.
        pair_mode: ``(P,)`` ``_BOUND``, ``_EXACT`` or ``_EXACT_BOX``.
        column_start: ``(C + 1,)`` the pairs of column c are
            ``column_start[c] .. column_start[c + 1] - 1``.
        column_link: ``(C,)`` the link of each column (ascending).
        column_mask: ``(M, C)`` the columns to compute at each configuration
            (the others are +inf, their pairs skipped), or ``(0, C)``: all.
        delta: Clearance margin [m]: bounds below it need Coal.
        cull: A pair whose bounding spheres (around each segment's midpoint,
            and a box's half diagonal) are at least this far apart gets this
            as its bound, without the closed form [m] (> delta; inf: never).
        slack: Subtracted from each bound [m].
        ee_out: Output ``(M, 3)`` world end effector [m].
        column_out: Output ``(M, C)`` least pair value of each column [m].
        link_out: Output ``(M, n)`` least column value of each link (+inf
            for a link without columns) [m].
        coal_out: Output ``(M,)`` pairs that need Coal.
        pair_out, need_out: Outputs ``(M, P)`` pair values [m] and whether
            each needs Coal, or ``(0, P)`` (not written).
        mass, lever: ``(n,)`` mass [kg] and ``(n, 3)`` centre of mass [m] of
            each joint's body (its frame).
        gravity: ``(3,)`` the gravity acceleration [m/s^2] (world).
        gravity_out: Output ``(M, n)`` gravity torques G(q) [N·m], or ``(0, n)``
            (not written): tau_i = -z_i . sum_{k >= i} (c_k - p_i) x m_k g,
            for joint i's world axis z_i and origin p_i and body k's centre
            of mass c_k; Pinocchio's ``computeGeneralizedGravity`` to
            rounding (tests/test_distance.py).
        first, stop, step: The configurations computed, ``range(first, stop, step)``
            (:func:`planner.parallel.run_parts` deals them to threads).
    """
    n = q.shape[1]
    keep_pairs = pair_out.shape[0] > 0
    want_gravity = gravity_out.shape[0] > 0
    masked = column_mask.shape[0] > 0
    rot, pos, local, start, full, center, length2, reach = kernel_workspace(
        n, geometry_joint, geometry_center, geometry_half, geometry_radius, geometry_kind,
        box_half,
    )  # fmt: skip
    every = np.empty(0, dtype=np.int64)
    for b in range(first, stop, step):
        place_geometry(
            q[b], joint_turn, joint_translation, geometry_joint, geometry_center,
            geometry_half, rot, pos, local, start, full, center,
        )  # fmt: skip
        for i in range(3):
            acc = pos[n, i]
            for c in range(3):
                acc += rot[n, i, c] * ee[c]
            ee_out[b, i] = acc
        if want_gravity:  # the subtree of joint j: its mass and first moment, tip to root
            m_sum = s0 = s1 = s2 = 0.0
            for j in range(n, 0, -1):
                m = mass[j - 1]
                c0, c1, c2 = pos[j, 0], pos[j, 1], pos[j, 2]
                z0 = z1 = z2 = 0.0
                for c in range(3):
                    c0 += rot[j, 0, c] * lever[j - 1, c]
                    c1 += rot[j, 1, c] * lever[j - 1, c]
                    c2 += rot[j, 2, c] * lever[j - 1, c]
                    z0 += rot[j, 0, c] * axes[j - 1, c]
                    z1 += rot[j, 1, c] * axes[j - 1, c]
                    z2 += rot[j, 2, c] * axes[j - 1, c]
                m_sum += m
                s0 += m * c0
                s1 += m * c1
                s2 += m * c2
                r0 = s0 - m_sum * pos[j, 0]
                r1 = s1 - m_sum * pos[j, 1]
                r2 = s2 - m_sum * pos[j, 2]
                w0 = r1 * gravity[2] - r2 * gravity[1]
                w1 = r2 * gravity[0] - r0 * gravity[2]
                w2 = r0 * gravity[1] - r1 * gravity[0]
                gravity_out[b, j - 1] = -(z0 * w0 + z1 * w1 + z2 * w2)
        coal_out[b] = columns_at(
            b, b if masked else -1, column_mask, geometry_radius, geometry_kind, box_axes,
            box_half, pairs, pair_mode, column_start, column_link, delta, cull, slack, start,
            full, center, length2, reach, column_out, link_out, b if keep_pairs else -1,
            pair_out, need_out, every, -1,
        )  # fmt: skip


@_inner
def kernel_workspace(
    n: int,
    geometry_joint: np.ndarray,
    geometry_center: np.ndarray,
    geometry_half: np.ndarray,
    geometry_radius: np.ndarray,
    geometry_kind: np.ndarray,
    box_half: np.ndarray,
) -> tuple[np.ndarray, ...]:
    """Work arrays of :func:`place_geometry` and :func:`columns_at`, world geometry placed.

    Returns ``rot (n + 1, 3, 3)`` (the world's identity first), ``pos (n + 1, 3)``,
    ``local (3, 3)``, each geometry's segment ``start``, ``full`` (start to end)
    and ``center`` ``(G, 3)`` (filled for the world's, which never move), its
    squared length ``length2 (G,)`` and ``reach (G,)``: the radius of a sphere
    about the segment's midpoint holding the shape (a box: its half diagonal).
    """
    g_count = geometry_joint.shape[0]
    rot = np.empty((n + 1, 3, 3))
    pos = np.zeros((n + 1, 3))
    local = np.empty((3, 3))
    start = np.empty((g_count, 3))
    full = np.empty((g_count, 3))
    center = np.empty((g_count, 3))
    length2 = np.empty(g_count)
    reach = np.empty(g_count)
    for i in range(3):
        for j in range(3):
            rot[0, i, j] = 1.0 if i == j else 0.0
    for g in range(g_count):  # lengths are frame-free; world geometry is placed once
        length2[g] = 0.0
        extent = 0.0
        for i in range(3):
            length2[g] += 4.0 * geometry_half[g, i] * geometry_half[g, i]
            extent += box_half[g, i] * box_half[g, i]
            if geometry_joint[g] == 0:
                start[g, i] = geometry_center[g, i] - geometry_half[g, i]
                full[g, i] = 2.0 * geometry_half[g, i]
                center[g, i] = geometry_center[g, i]
        reach[g] = 0.5 * math.sqrt(length2[g]) + geometry_radius[g]
        if geometry_kind[g] == _BOX:
            reach[g] = math.sqrt(extent)
    return rot, pos, local, start, full, center, length2, reach


@_inner
def place_geometry(
    q: np.ndarray,
    joint_turn: np.ndarray,
    joint_translation: np.ndarray,
    geometry_joint: np.ndarray,
    geometry_center: np.ndarray,
    geometry_half: np.ndarray,
    rot: np.ndarray,
    pos: np.ndarray,
    local: np.ndarray,
    start: np.ndarray,
    full: np.ndarray,
    center: np.ndarray,
) -> None:
    """Joint frames (:func:`_place`) and the moving geometries' segments at ``q`` ``(n,)``."""
    _place(q, joint_turn, joint_translation, rot, pos, local)
    for g in range(geometry_joint.shape[0]):
        jt = geometry_joint[g]
        if jt == 0:
            continue
        for i in range(3):
            acc_c = pos[jt, i]
            acc_h = 0.0
            for c in range(3):
                acc_c += rot[jt, i, c] * geometry_center[g, c]
                acc_h += rot[jt, i, c] * geometry_half[g, c]
            start[g, i] = acc_c - acc_h
            full[g, i] = 2.0 * acc_h
            center[g, i] = acc_c


@_inner
def columns_at(
    b: int,
    bm: int,
    column_mask: np.ndarray,
    geometry_radius: np.ndarray,
    geometry_kind: np.ndarray,
    box_axes: np.ndarray,
    box_half: np.ndarray,
    pairs: np.ndarray,
    pair_mode: np.ndarray,
    column_start: np.ndarray,
    column_link: np.ndarray,
    delta: float,
    cull: float,
    slack: float,
    start: np.ndarray,
    full: np.ndarray,
    center: np.ndarray,
    length2: np.ndarray,
    reach: np.ndarray,
    column_out: np.ndarray,
    link_out: np.ndarray,
    bp: int,
    pair_out: np.ndarray,
    need_out: np.ndarray,
    listed: np.ndarray,
    count: int,
) -> int:
    """Row ``b`` of ``column_out`` and ``link_out``, geometry placed (:func:`pair_values_into`).

    ``bm``: the row of ``column_mask`` (-1: every column); ``bp``: the row of
    ``pair_out`` and ``need_out`` to write (-1: none); the columns computed
    are ``listed[:count]`` (ascending; ``count`` -1: every column), the others
    are left as they are.
    Returns the number of pairs that need Coal.
    """
    coal = 0
    for j in range(link_out.shape[1]):
        link_out[b, j] = math.inf
    for i_listed in range(column_link.shape[0] if count < 0 else count):
        c = i_listed if count < 0 else listed[i_listed]
        least = math.inf
        wanted = bm < 0 or column_mask[bm, c]
        for p in range(column_start[c], column_start[c + 1]):
            if not wanted:
                if bp >= 0:
                    pair_out[bp, p] = math.inf
                    need_out[bp, p] = False
                continue
            g1, g2, mode = pairs[p, 0], pairs[p, 1], pair_mode[p]
            kind = geometry_kind[g2]
            exact = mode != _BOUND
            far = False
            if kind != _HALFSPACE:  # bounding spheres at least cull apart: the bound is cull
                x = center[g1, 0] - center[g2, 0]
                y = center[g1, 1] - center[g2, 1]
                z = center[g1, 2] - center[g2, 2]
                gap = cull + reach[g1] + reach[g2]
                far = x * x + y * y + z * z >= gap * gap
            if far:
                d = cull
                exact = False
            elif kind == _HALFSPACE:  # {x: n.(x - c) <= 0}: c = the centre, n = full / 2
                lo = math.inf
                for e in range(2):
                    acc = 0.0
                    for i in range(3):
                        acc += 0.5 * full[g2, i] * (start[g1, i] + e * full[g1, i] - center[g2, i])
                    lo = min(lo, acc)
                d = lo - geometry_radius[g1]
            elif mode == _EXACT_BOX:  # the core segment in the box frame
                a0 = a1 = a2 = u0 = u1 = u2 = 0.0
                for i in range(3):
                    r = start[g1, i] - center[g2, i]
                    a0 += box_axes[g2, 0, i] * r
                    a1 += box_axes[g2, 1, i] * r
                    a2 += box_axes[g2, 2, i] * r
                    u0 += box_axes[g2, 0, i] * full[g1, i]
                    u1 += box_axes[g2, 1, i] * full[g1, i]
                    u2 += box_axes[g2, 2, i] * full[g1, i]
                h0, h1, h2 = box_half[g2, 0], box_half[g2, 1], box_half[g2, 2]
                # the farthest slab gap: a lower bound, exact where a face is nearest
                slab = max(
                    max(min(a0, a0 + u0) - h0, -h0 - max(a0, a0 + u0)),
                    max(min(a1, a1 + u1) - h1, -h1 - max(a1, a1 + u1)),
                    max(min(a2, a2 + u2) - h2, -h2 - max(a2, a2 + u2)),
                )
                core = slab
                exact = False
                if slab - geometry_radius[g1] < cull:
                    core = _segment_box(a0, a1, a2, u0, u1, u2, h0, h1, h2)
                    exact = core > CORE_CONTACT
                    if not exact:  # the core meets the box: the slab gap bounds the depth
                        core = slab
                d = core - geometry_radius[g1]
            else:
                d = _segment_distance(start, full, length2, g1, g2) - geometry_radius[g2]
                if kind == _BOX:  # the box lies in each of its three slabs: the farthest slab
                    for k in range(3):
                        pa = 0.0
                        pb = 0.0
                        for i in range(3):
                            pa += box_axes[g2, k, i] * (start[g1, i] - center[g2, i])
                            pb += box_axes[g2, k, i] * (start[g1, i] + full[g1, i] - center[g2, i])
                        gap = max(min(pa, pb) - box_half[g2, k], -box_half[g2, k] - max(pa, pb))
                        d = max(d, gap)
                d -= geometry_radius[g1]
            need = False
            if not exact:
                d -= slack
                need = d < delta
            least = min(least, d)
            if need:
                coal += 1
            if bp >= 0:
                pair_out[bp, p] = d
                need_out[bp, p] = need
        column_out[b, c] = least
        j = column_link[c]
        link_out[b, j] = min(link_out[b, j], least)
    return coal


def _swept_segment(geometry: coal.CollisionGeometry) -> tuple[np.ndarray, np.ndarray, float]:
    """Centre, half axis [m] and radius [m] of a capsule containing a Coal shape (local frame).

    A halfspace is no capsule: its surface point and unit normal (the kernel
    tells it by its kind, :func:`pair_values_into`).
    """
    if isinstance(geometry, coal.Halfspace):
        normal = np.asarray(geometry.n, dtype=float)
        return normal * float(geometry.d), normal, 0.0
    if isinstance(geometry, coal.Capsule | coal.Cylinder):
        return (
            np.zeros(3),
            np.array([0.0, 0.0, float(geometry.halfLength)]),
            float(geometry.radius),
        )
    if isinstance(geometry, coal.Sphere):
        return np.zeros(3), np.zeros(3), float(geometry.radius)
    geometry.computeLocalAABB()
    lo = np.array(geometry.aabb_local.min_, dtype=float)
    hi = np.array(geometry.aabb_local.max_, dtype=float)
    center, extent = 0.5 * (lo + hi), 0.5 * (hi - lo)
    axis = int(np.argmax(extent))
    half = np.zeros(3)
    half[axis] = extent[axis]
    return center, half, float(np.linalg.norm(np.delete(extent, axis)))


class PairBounds:
    """The compiled distances of a collision model (module docstring).

    Args:
        collision: Link and obstacle geometry (any serial revolute arm).

    Link i's distance to target k (an obstacle, or a body it is checked
    against for self-collision) is the least over its geometries' pairs with
    k: a *column* of the model's (link, target) table
    (:attr:`planner.model.collision.CollisionModel.pair_index`); only the
    columns that have pairs are computed (:attr:`column_groups`).

    Attributes:
        column_groups: ``(C,)`` flat (link, target) index of each column.
        column_link: ``(C,)`` its link (ascending).
        exact: ``(n_pairs,)`` whether a pair's value is a closed form (a
            capsule or a sphere against a capsule, a sphere, a halfspace or
            a box of the world; for a box only where the capsule's core
            segment misses it) rather than a bound.
    """

    def __init__(self, collision: CollisionModel) -> None:
        self.collision = collision
        robot = collision.robot
        model = robot.model
        n = robot.nq
        self._shape = collision.pair_index.shape
        joint_axes = np.ascontiguousarray(robot.axes, dtype=float)
        rotation = np.array([model.jointPlacements[j].rotation for j in range(1, n + 1)])
        self._chain = (
            joint_turns(rotation.reshape(n, 3, 3), joint_axes),
            np.ascontiguousarray([model.jointPlacements[j].translation for j in range(1, n + 1)]),
            joint_axes,
            np.ascontiguousarray(model.frames[robot.ee_frame_id].placement.translation),
        )
        self._inertia = (
            np.array([model.inertias[j].mass for j in range(1, n + 1)], dtype=float),
            np.array([model.inertias[j].lever for j in range(1, n + 1)], dtype=float).reshape(
                n, 3
            ),
            np.array(model.gravity.linear, dtype=float),
        )
        gm = collision.geometry_model
        joint, center, half, radius, kind, axes, extent = [], [], [], [], [], [], []
        for obj in gm.geometryObjects:
            c, h, r = _swept_segment(obj.geometry)
            R, t = np.asarray(obj.placement.rotation), np.asarray(obj.placement.translation)
            joint.append(int(obj.parentJoint))
            center.append(t + R @ c)
            half.append(R @ h)
            radius.append(r)
            world = obj.parentJoint == 0
            if isinstance(obj.geometry, coal.Halfspace):
                kind.append(_HALFSPACE)
            elif isinstance(obj.geometry, coal.Box) and world:
                kind.append(_BOX)
            else:
                kind.append(_SWEPT)
            axes.append(R.T)
            box = isinstance(obj.geometry, coal.Box)
            extent.append(np.asarray(obj.geometry.halfSide, dtype=float) if box else np.zeros(3))
        self._geometry = (
            np.array(joint, dtype=np.int64).reshape(-1),
            np.array(center, dtype=float).reshape(-1, 3),
            np.array(half, dtype=float).reshape(-1, 3),
            np.array(radius, dtype=float).reshape(-1),
            np.array(kind, dtype=np.int64).reshape(-1),
            np.ascontiguousarray(np.array(axes, dtype=float).reshape(-1, 3, 3)),
            np.array(extent, dtype=float).reshape(-1, 3),
        )
        self._pairs = np.array(
            [(p.first, p.second) for p in gm.collisionPairs], dtype=np.int64
        ).reshape(-1, 2)
        # the closed forms: capsules and spheres against each other, a halfspace or a box
        swept = [isinstance(o.geometry, coal.Capsule | coal.Sphere) for o in gm.geometryObjects]
        kinds = self._geometry[4]
        mode = [
            (_EXACT_BOX if kinds[b] == _BOX else _EXACT)
            if swept[a] and (swept[b] or kinds[b] in (_HALFSPACE, _BOX))
            else _BOUND
            for a, b in self._pairs
        ]
        self._mode = np.array(mode, dtype=np.int64).reshape(-1)
        self.exact = self._mode != _BOUND
        groups = collision.pair_index.reshape(-1)
        self.column_groups = np.flatnonzero(groups >= 0)
        starts = groups[self.column_groups]
        self._column_start = np.append(starts, len(self._pairs)).astype(np.int64)
        if (np.diff(self._column_start) < 1).any():  # the pairs of a column are consecutive
            raise AssertionError("collision pairs are not grouped by (link, target)")
        self.column_link = (self.column_groups // max(self._shape[1], 1)).astype(np.int64)
        self._links, self._link_starts = np.unique(self.column_link, return_index=True)

    @property
    def kernel_geometry(self) -> tuple[np.ndarray, ...]:
        """The geometry arrays of :func:`pair_values_into`, ``joint_turn`` .. ``column_link``.

        Without the axes and end effector: what a kernel that places the
        geometry (:func:`place_geometry`) and computes columns
        (:func:`columns_at`) takes, in :func:`pair_values_into`'s order.
        """
        joint_turn, joint_translation, _, _ = self._chain
        return (
            joint_turn,
            joint_translation,
            *self._geometry,
            self._pairs,
            self._mode,
            self._column_start,
            self.column_link,
        )

    @property
    def n_columns(self) -> int:
        """Number of (link, target) columns that have collision pairs."""
        return len(self.column_groups)

    def _run(
        self,
        q: np.ndarray,
        delta: float,
        pairs: bool,
        cull: float = math.inf,
        gravity: np.ndarray | None = None,
        mask: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The kernel on ``(M, n)`` configurations: ee, columns, links, Coal count, pairs, need.

        ``gravity``: ``(M, n)`` written with the gravity torques [N·m], or
        None; ``mask``: ``(M, C)`` the columns to compute, or None (all).
        """
        flat = np.ascontiguousarray(q, dtype=float)
        m, p = flat.shape[0], len(self._pairs)
        if gravity is None:
            gravity = np.empty((0, self._shape[0]))
        if mask is None:
            mask = np.empty((0, self.n_columns), dtype=np.bool_)
        ee = np.empty((m, 3))
        columns = np.empty((m, self.n_columns))
        link = np.empty((m, self._shape[0]))
        count = np.empty(m, dtype=np.int64)
        pair_out = np.empty((m if pairs else 0, p))
        need = np.empty((m if pairs else 0, p), dtype=np.bool_)
        args = (
            flat,
            *self._chain,
            *self._geometry,
            self._pairs,
            self._mode,
            self._column_start,
            self.column_link,
            np.ascontiguousarray(mask, dtype=np.bool_),
            float(delta),
            max(float(cull), float(delta)),
            SLACK,
            ee,
            columns,
            link,
            count,
            pair_out,
            need,
            *self._inertia,
            gravity,
        )
        threads = parallel_kernels(self.collision.num_threads)
        run_parts(pair_values_into, args, m, threads, min_rows=64)  # configurations
        return ee, columns, link, count, pair_out, need

    def pair_bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """End effector and collision-pair values at configurations ``(M, n)``, without Coal.

        Returns:
            ``(M, 3)`` world end effector [m] and ``(M, n_pairs)`` lower
            bounds of the Coal distance of each collision pair [m]: the
            closed form itself where :attr:`exact` (and the core segment
            misses the box), else a bound less :data:`SLACK`.
        """
        ee, _, _, _, values, _ = self._run(q, -math.inf, pairs=True)
        return ee, values

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Gravity torques G(q) [N·m] at configurations ``(..., n)`` [rad].

        The kernel's closed form (:func:`pair_values_into`), computed along
        with the distances by :meth:`columns`; Pinocchio's
        ``computeGeneralizedGravity`` to rounding.
        """
        q = np.asarray(q, dtype=float)
        qf = q.reshape(-1, q.shape[-1])
        out = np.empty(qf.shape)
        self._run(qf, -math.inf, pairs=False, gravity=out)
        return out.reshape(q.shape)

    def _least(self, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(M, n_pairs)`` pair values -> ``(M, C)`` columns and ``(M, n)`` links (least)."""
        columns = np.minimum.reduceat(pairs, self._column_start[:-1], axis=1)
        link = np.full((pairs.shape[0], self._shape[0]), np.inf)
        if columns.shape[1]:
            link[:, self._links] = np.minimum.reduceat(columns, self._link_starts, axis=1)
        return columns, link

    def columns(
        self,
        q: np.ndarray,
        delta: float,
        gravity: np.ndarray | None = None,
        mask: np.ndarray | None = None,
        cull: float | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Column and link clearances, exact (closed form or Coal) wherever below ``delta``.

        Args:
            q: ``(..., n)`` configurations [rad].
            delta: Pairs without a closed form whose bound is below it get
                Coal's distance [m].
            gravity: An ``(..., n)`` C-contiguous array to write the gravity
                torques G(q) into [N·m] (the same pass), or None.
            mask: ``(..., C)`` the columns to compute (the others are +inf
                and cost nothing), or None: all.
            cull: Pairs whose bounding spheres are this far apart get this
                value as their bound [m] (default: delta + :data:`CULL`;
                ``math.inf``: every pair gets its closed form or bound).

        Returns:
            ``(..., 3)`` end effector [m]; ``(..., C)`` the least distance of
            each (link, target) column (:attr:`column_groups`) [m] and
            ``(..., n)`` of each link (+inf without columns): exact below
            ``delta`` (Coal's, or the closed form), elsewhere the closed form
            or a lower bound (>= delta); ``(...)`` whether a sample had a
            pair sent to Coal.
        """
        q = np.asarray(q, dtype=float)
        lead = q.shape[:-1]
        qf = q.reshape(-1, q.shape[-1])
        cull = delta + CULL if cull is None else float(cull)
        g = None if gravity is None else gravity.reshape(qf.shape)
        if g is not None and not np.shares_memory(g, gravity):
            raise ValueError("gravity must be a C-contiguous (..., n) array")
        mf = None if mask is None else np.reshape(mask, (len(qf), self.n_columns))
        ee, columns, link, count, _, _ = self._run(qf, delta, False, cull, g, mf)
        rows = np.flatnonzero(count)
        if rows.size:  # again with the pairs, and Coal where needed
            qr = qf[rows]
            mr = None if mf is None else mf[rows]
            _, _, _, _, values, need = self._run(qr, delta, True, cull, mask=mr)
            sample, pair = np.nonzero(need)
            values[sample, pair] = self.collision.pair_distances(qr, sample, pair)
            columns[rows], link[rows] = self._least(values)
        queried = np.zeros(len(qf), dtype=bool)
        queried[rows] = True
        return (
            ee.reshape(lead + (3,)),
            columns.reshape(lead + (self.n_columns,)),
            link.reshape(lead + (self._shape[0],)),
            queried.reshape(lead),
        )

    def _table(self, columns: np.ndarray) -> np.ndarray:
        """``(M, C)`` columns -> ``(M, n_links, n_targets)``, +inf where a link has no pair."""
        out = np.full((columns.shape[0], self._shape[0] * self._shape[1]), np.inf)
        out[:, self.column_groups] = columns
        return out.reshape((-1,) + self._shape)

    def bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """End effector and link-target distance bounds at configurations ``(..., n)``.

        Returns:
            ``(..., 3)`` world end effector [m] and ``(..., n_links,
            n_targets)`` lower bounds of the Coal distances (:meth:`pair_bounds`) [m].
        """
        q = np.asarray(q, dtype=float)
        lead = q.shape[:-1]
        ee, pairs = self.pair_bounds(q.reshape(-1, q.shape[-1]))
        columns, _ = self._least(pairs)
        return ee.reshape(lead + (3,)), self._table(columns).reshape(lead + self._shape)

    def distances(
        self, q: np.ndarray, delta: float, cull: float | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Link-target distances, exact (closed form or Coal) wherever they are below ``delta``.

        Args:
            q: ``(..., n)`` configurations [rad].
            delta: Pairs without a closed form whose bound is below it get
                Coal's distance [m].
            cull: As for :meth:`columns`.

        Returns:
            ``(..., 3)`` end effector [m]; ``(..., n_links, n_targets)``
            distances [m] (:meth:`columns`, +inf where a link and a target
            have no pair); ``(...)`` whether a sample had a pair sent to Coal.
        """
        q = np.asarray(q, dtype=float)
        lead = q.shape[:-1]
        ee, columns, _, queried = self.columns(q.reshape(-1, q.shape[-1]), delta, cull=cull)
        d = self._table(columns).reshape(lead + self._shape)
        return ee.reshape(lead + (3,)), d, queried.reshape(lead)


@lru_cache(maxsize=16)
def pair_bounds(collision: CollisionModel) -> PairBounds:
    """The :class:`PairBounds` of a collision model (built once)."""
    return PairBounds(collision)
