"""Link-obstacle distances for any arm: a compiled broad phase, then Coal.

The general search path (:mod:`planner.search.evaluator`, backend ``general``)
needs, at every sample, which links come within the clearance margin delta
of which obstacles, and by how much.  Coal answers that exactly, but only one
configuration at a time (Pinocchio has batched collision queries,
``computeCollisionsInParallel``, and no batched distance query), at about
3 us per link-obstacle pair and 35 us per sample of the paper's arm (12
pairs) from Python.  So the distances come in two stages:

1. **Broad phase** (:class:`PairBounds`, one compiled pass over a batch): the
   forward kinematics of the serial chain (the composition of
   :func:`planner.model.kinematics.forward_kinematics`: joint placements, then
   the rotation about each joint's axis), each collision geometry enclosed in
   a sphere-swept segment (a capsule: exact for capsules, the axis and radius
   of a cylinder, the centre of a sphere, the longest axis of the local AABB
   and the half diagonal across it for any other shape), and for every
   collision pair the segment-segment distance minus both radii, less
   ``SLACK``: a lower bound of the Coal distance.  It also gives the end
   effector, for the path length.
2. **Coal** (:meth:`planner.model.collision.CollisionModel.pair_distances`):
   exact distances for the pairs whose bound is below the margin, one
   ``computeDistance`` per pair after one placement update per sample.

A pair whose bound is at least delta is at least delta away: it adds nothing
to a clearance-margin sum, so those sums are Coal's exactly.  Measured on the
paper's scenario (seed 0, the 322,000 samples of the 3,192 full evaluations),
2.9 % of the samples have a pair within the bound, and the bound of a
capsule against a cylinder crossing its plane is the plane distance itself.
Tried and measured before this: numpy for the same bounds (about 10 ms per
elementwise operation over the 3.9 million pairs of a run, several seconds
in all) and a Coal collision query with ``security_margin`` = delta on the
samples an axis-aligned box test keeps (18 % of them, about 3 us each); the
compiled pass costs about 0.1 us per pair.
"""

from __future__ import annotations

import math
from functools import lru_cache

import coal
import numpy as np
from numba import njit

from planner.model.collision import CollisionModel
from planner.parallel import parallel_kernels, run_parts

__all__ = ["SLACK", "PairBounds", "pair_bounds", "pair_bounds_into"]

#: Subtracted from every bound [m]: rounding in the bound and Coal's own
#: tolerance (GJK 1e-9) can never make a pair the bound clears closer than delta.
SLACK = 1e-7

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


@_jit
def pair_bounds_into(
    q: np.ndarray,
    joint_rotation: np.ndarray,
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
    slack: float,
    ee_out: np.ndarray,
    bound_out: np.ndarray,
    first: int,
    stop: int,
    step: int,
) -> None:
    """End effector and collision-pair distance bounds of M configurations.

    Args:
        q: ``(M, n)`` joint angles [rad].
        joint_rotation, joint_translation: ``(n, 3, 3)``, ``(n, 3)`` each
            joint's placement in its parent's frame.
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
        slack: Subtracted from each bound [m].
        ee_out: Output ``(M, 3)`` world end effector [m].
        bound_out: Output ``(M, P)`` lower bounds of the pair distances [m].
        first, stop, step: The configurations computed, ``range(first, stop, step)``
            (:func:`planner.parallel.run_parts` deals them to threads).
    """
    n = q.shape[1]
    g_count = geometry_joint.shape[0]
    rot = np.empty((n + 1, 3, 3))
    pos = np.zeros((n + 1, 3))
    tmp = np.empty((3, 3))
    turn = np.empty((3, 3))
    start = np.empty((g_count, 3))
    full = np.empty((g_count, 3))
    length2 = np.empty(g_count)
    for i in range(3):
        for j in range(3):
            rot[0, i, j] = 1.0 if i == j else 0.0
    for g in range(g_count):  # lengths are frame-free; world geometry is placed once
        length2[g] = 0.0
        for i in range(3):
            length2[g] += 4.0 * geometry_half[g, i] * geometry_half[g, i]
            if geometry_joint[g] == 0:
                start[g, i] = geometry_center[g, i] - geometry_half[g, i]
                full[g, i] = 2.0 * geometry_half[g, i]
    for b in range(first, stop, step):
        for j in range(n):
            # p_j = p_{j-1} + R_{j-1} t_j;  R_j = R_{j-1} M_j Rot(axis_j, q_j)
            for i in range(3):
                acc = pos[j, i]
                for c in range(3):
                    acc += rot[j, i, c] * joint_translation[j, c]
                pos[j + 1, i] = acc
            for i in range(3):
                for c in range(3):
                    acc = 0.0
                    for k in range(3):
                        acc += rot[j, i, k] * joint_rotation[j, k, c]
                    tmp[i, c] = acc
            ax, ay, az = axes[j, 0], axes[j, 1], axes[j, 2]
            sn, cs = math.sin(q[b, j]), math.cos(q[b, j])
            v = 1.0 - cs
            turn[0, 0] = cs + ax * ax * v
            turn[0, 1] = ax * ay * v - az * sn
            turn[0, 2] = ax * az * v + ay * sn
            turn[1, 0] = ay * ax * v + az * sn
            turn[1, 1] = cs + ay * ay * v
            turn[1, 2] = ay * az * v - ax * sn
            turn[2, 0] = az * ax * v - ay * sn
            turn[2, 1] = az * ay * v + ax * sn
            turn[2, 2] = cs + az * az * v
            for i in range(3):
                for c in range(3):
                    acc = 0.0
                    for k in range(3):
                        acc += tmp[i, k] * turn[k, c]
                    rot[j + 1, i, c] = acc
        for i in range(3):
            acc = pos[n, i]
            for c in range(3):
                acc += rot[n, i, c] * ee[c]
            ee_out[b, i] = acc
        for g in range(g_count):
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
        for p in range(pairs.shape[0]):
            g1, g2 = pairs[p, 0], pairs[p, 1]
            kind = geometry_kind[g2]
            if kind == _HALFSPACE:  # {x: n.(x - c) <= 0}: c = start + full / 2, n = full / 2
                lo = math.inf
                for e in range(2):
                    acc = 0.0
                    for i in range(3):
                        x = start[g1, i] + e * full[g1, i]
                        c = start[g2, i] + 0.5 * full[g2, i]
                        acc += 0.5 * full[g2, i] * (x - c)
                    lo = min(lo, acc)
                bound_out[b, p] = lo - geometry_radius[g1] - slack
                continue
            d = _segment_distance(start, full, length2, g1, g2)
            d -= geometry_radius[g2]
            if kind == _BOX:  # the box lies in each of its three slabs: the farthest slab
                for k in range(3):
                    pa = 0.0
                    pb = 0.0
                    for i in range(3):
                        c = start[g2, i] + 0.5 * full[g2, i]
                        pa += box_axes[g2, k, i] * (start[g1, i] - c)
                        pb += box_axes[g2, k, i] * (start[g1, i] + full[g1, i] - c)
                    gap = max(min(pa, pb) - box_half[g2, k], -box_half[g2, k] - max(pa, pb))
                    d = max(d, gap)
            bound_out[b, p] = d - geometry_radius[g1] - slack


def _swept_segment(geometry: coal.CollisionGeometry) -> tuple[np.ndarray, np.ndarray, float]:
    """Centre, half axis [m] and radius [m] of a capsule containing a Coal shape (local frame).

    A halfspace is no capsule: its surface point and unit normal (the kernel
    tells it by its kind, :func:`pair_bounds_into`).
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
    """The compiled broad phase of a collision model (module docstring).

    Args:
        collision: Link and obstacle geometry (any serial revolute arm).

    Link i's distance to target k (an obstacle, or a body it is checked
    against for self-collision) is the least over its geometries' pairs with
    k (:meth:`planner.model.collision.CollisionModel.reduce_pairs`).
    """

    def __init__(self, collision: CollisionModel) -> None:
        self.collision = collision
        robot = collision.robot
        model = robot.model
        n = robot.nq
        self._shape = collision.pair_index.shape
        self._chain = (
            np.ascontiguousarray([model.jointPlacements[j].rotation for j in range(1, n + 1)]),
            np.ascontiguousarray([model.jointPlacements[j].translation for j in range(1, n + 1)]),
            np.ascontiguousarray(robot.axes, dtype=float),
            np.ascontiguousarray(model.frames[robot.ee_frame_id].placement.translation),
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
        # pairs whose bound is the distance itself (less SLACK): capsules and spheres
        # against each other or against a halfspace; the others go to Coal near delta
        swept = [isinstance(o.geometry, coal.Capsule | coal.Sphere) for o in gm.geometryObjects]
        plane = [isinstance(o.geometry, coal.Halfspace) for o in gm.geometryObjects]
        self._closed_form = np.array(
            [swept[a] and (swept[b] or plane[b]) for a, b in self._pairs], dtype=bool
        )

    def pair_bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """End effector and collision-pair distance bounds at configurations ``(M, n)``.

        Returns:
            ``(M, 3)`` world end effector [m] and ``(M, n_pairs)`` lower bounds
            of the Coal distance of each collision pair [m].
        """
        flat = np.ascontiguousarray(q, dtype=float)
        ee = np.empty((flat.shape[0], 3))
        out = np.empty((flat.shape[0], len(self._pairs)))
        args = (flat, *self._chain, *self._geometry, self._pairs, SLACK, ee, out)
        threads = parallel_kernels(self.collision.num_threads)
        run_parts(pair_bounds_into, args, len(flat), threads, min_rows=64)  # configurations
        return ee, out

    def _links(self, pairs: np.ndarray) -> np.ndarray:
        """``(M, n_pairs)`` pair values -> ``(M, n_links * n_targets)``, least per group."""
        return self.collision.reduce_pairs(pairs)

    def bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """End effector and link-obstacle distance bounds at configurations ``(..., n)``.

        Returns:
            ``(..., 3)`` world end effector [m] and ``(..., n_links,
            n_obstacles)`` lower bounds of the Coal distances [m].
        """
        q = np.asarray(q, dtype=float)
        lead = q.shape[:-1]
        ee, pairs = self.pair_bounds(q.reshape(-1, q.shape[-1]))
        return ee.reshape(lead + (3,)), self._links(pairs).reshape(lead + self._shape)

    def distances(self, q: np.ndarray, delta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Link-obstacle distances, exact (Coal) wherever they are below ``delta``.

        Args:
            q: ``(..., n)`` configurations [rad].
            delta: Pairs whose bound is below it get Coal's distance [m].

        Returns:
            ``(..., 3)`` end effector [m]; ``(..., n_links, n_targets)``
            distances [m]: below ``delta``, Coal's, or the closed form where
            the bound is exact (capsules and spheres against each other or a
            halfspace: the segment distance less both radii, the plane
            distance less the radius); the bound (>= delta) elsewhere;
            ``(...)`` whether a sample had a pair sent to Coal.
        """
        q = np.asarray(q, dtype=float)
        lead = q.shape[:-1]
        qf = q.reshape(-1, q.shape[-1])
        ee, pairs = self.pair_bounds(qf)
        sample, pair = np.nonzero(pairs < delta)
        closed = self._closed_form[pair]
        if closed.any():  # the bound is the distance
            pairs[sample[closed], pair[closed]] += SLACK
        sample, pair = sample[~closed], pair[~closed]
        if sample.size:
            pairs[sample, pair] = self.collision.pair_distances(qf, sample, pair)
        queried = np.zeros(pairs.shape[0], dtype=bool)
        queried[sample] = True
        d = self._links(pairs).reshape(lead + self._shape)
        return ee.reshape(lead + (3,)), d, queried.reshape(lead)


@lru_cache(maxsize=16)
def pair_bounds(collision: CollisionModel) -> PairBounds:
    """The :class:`PairBounds` of a collision model (built once)."""
    return PairBounds(collision)
