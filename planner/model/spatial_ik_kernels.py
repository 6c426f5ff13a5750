"""Compiled kernels (numba) of the spatial goal inverse kinematics.

:class:`planner.model.spatial_ik.SpatialGoalIK` documents the algorithm and
calls these kernels; its module docstring says why they are compiled.  Each
kernel works on one row at a time, with scalar loops, and takes its rows as
``range(first, stop, step)`` so that :func:`planner.parallel.run_parts` can
deal a batch to threads (the kernels release the GIL, ``nogil``).  A row
reads only its own inputs and writes only its own outputs, so its result
does not depend on the other rows or on the thread count, to the bit.

The chain is given as two arrays (built by :func:`planner.model.spatial_ik._chain`),
for the m joints that move the frame:

* ``place`` ``(m + 1, 3, 4)``: each joint's placement ``[R | t]`` in its
  parent joint's frame (t [m]), then the frame's placement in joint m's;
* ``turn`` ``(m, 3, 3, 3)``: for each joint's unit axis ``a``, a rotation
  ``Q`` with ``Q e_z = a`` (exact permutations for axes along x, y, z), so
  that a solved joint turns about the z axis of its realigned frame, and
  ``K``, ``K @ K`` (``K`` the cross-product matrix of ``a``), so that a
  posture joint's rotation by ``q`` is ``(I + K sin q) + K K (1 - cos q)``
  (Rodrigues).

A goal is ``(G, 3, 4)`` ``[R_goal | p_goal]`` (p [m]; R unread for a
position goal), one per row or one (G = 1) for every row.

Cut at the k solved joints, the chain is ``S_0 Rz(q_1) S_1 ... Rz(q_k) S_k``
(:func:`_segments` composes the fixed parts ``S_i`` once per row; the
posture joints are fixed in them); :func:`_pose_error` then gives the
frame's pose, its ``LOCAL_WORLD_ALIGNED`` Jacobian in the solved joints
(column i is ``[z_i x (p - p_i); z_i]``) and the task error, for 3 k 3x4
products.  :func:`_step` is one damped-least-squares step and
:func:`_descend` the descent from one seed; :func:`ik_rows` runs the seeds
of each row.  All products and sums are written out in a fixed order (no
BLAS, no fused multiply-add: numba does not contract without ``fastmath``).

Entry points: :func:`ik_rows` (the solver), :func:`frame_rows` (its
kinematics, for ``frame_kinematics`` and ``task_errors``) and
:func:`log3_rows` (tests).  Each compiles once per process and numba cache:
every array the callers pass is a writable C-contiguous float64 or int64
array, and no inner function is called with a literal constant (either would
compile a second variant).
"""

from __future__ import annotations

import math

import numpy as np

from planner.compiled import inner as _inner
from planner.compiled import jit as _jit

__all__ = ["frame_rows", "ik_rows", "log3_rows"]


#: Indices of ``settings`` (:func:`ik_rows`): the largest step [rad], the
#: initial damping, the position [m] and rotation [rad] tolerances, the
#: damping's bounds, the iteration cap per seed and the stall window
#: (iterations; both integers, as floats).
(
    MAX_STEP,
    DAMPING,
    TOL_POSITION,
    TOL_ROTATION,
    LAMBDA_MIN,
    LAMBDA_MAX,
    MAX_ITERATIONS,
    STALL_WINDOW,
) = range(8)
SETTINGS = 8
#: A row's ``status`` (:func:`ik_rows`).
REACHED, NOT_CONVERGED, OUTSIDE_LIMITS = range(3)


@_inner
def _mat3(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    """``out[:, :3] = A[:, :3] @ B[:3, :3]`` (``out`` distinct from ``A`` and ``B``)."""
    for r in range(3):
        for c in range(3):
            t = A[r, 0] * B[0, c]
            for i in range(1, 3):
                t += A[r, i] * B[i, c]
            out[r, c] = t


@_inner
def _move(T: np.ndarray, B: np.ndarray) -> None:
    """``T[:, 3] += T[:, :3] @ B[:, 3]``: the origin of the frame ``T @ B`` [m]."""
    for r in range(3):
        t = T[r, 0] * B[0, 3]
        for i in range(1, 3):
            t += T[r, i] * B[i, 3]
        T[r, 3] = T[r, 3] + t


@_inner
def _segments(
    place: np.ndarray,
    turn: np.ndarray,
    gene_of: np.ndarray,
    genes: np.ndarray,
    row: int,
    frames: np.ndarray,
    T: np.ndarray,
    W: np.ndarray,
) -> None:
    """The fixed parts ``S_0 .. S_k`` (``frames``, ``(k + 1, 3, 4)``) between the solved joints.

    Joint j (< m) is solved when ``gene_of[j] < 0``; otherwise it is fixed at
    ``genes[row, gene_of[j]]`` [rad].  ``T`` ``(3, 4)`` and ``W`` ``(2, 3, 3)``
    are scratch.
    """
    A, B = W[0], W[1]
    m = turn.shape[0]
    for r in range(3):
        for c in range(4):
            T[r, c] = 1.0 if r == c else 0.0
    f = 0
    for j in range(m):
        # [R | p] <- [R P_R | p + R P_t] (A = R P_R), then the joint's own turn
        _move(T, place[j])
        _mat3(T, place[j], A)
        if gene_of[j] < 0:  # a solved joint: close segment f, start the next z-aligned
            S = frames[f]
            _mat3(A, turn[j, 0], S)
            for r in range(3):
                S[r, 3] = T[r, 3]
                T[r, 3] = 0.0
                for c in range(3):
                    T[r, c] = turn[j, 0, c, r]
            f += 1
        else:  # a posture joint: R <- A Rot(axis, q), Rot = (I + K sin q) + K K (1 - cos q)
            angle = genes[row, gene_of[j]]
            s, u = math.sin(angle), 1.0 - math.cos(angle)
            K, KK = turn[j, 1], turn[j, 2]
            for r in range(3):
                for c in range(3):
                    B[r, c] = (1.0 if r == c else 0.0) + K[r, c] * s + KK[r, c] * u
            _mat3(A, B, T)
    S = frames[f]  # the last segment ends at the frame
    _mat3(T, place[m], S)
    _move(T, place[m])
    for r in range(3):
        S[r, 3] = T[r, 3]


@_inner
def _log3(M: np.ndarray, w: np.ndarray) -> None:
    """``w[3:6] = log3(M)``, the rotation vector of a rotation ``M`` (``M[:3, :3]``).

    ``theta = atan2(|v|, tr M - 1)`` with ``v = vee(M - M^T) = 2 sin(theta) axis``
    is accurate at every angle; the axis is ``v / |v|`` except near pi (cos
    theta < -0.95), where ``v`` vanishes and the axis comes from the
    symmetric part ``(M + M^T) / 2 - cos(theta) I = (1 - cos(theta)) axis axis^T``
    (the column of its largest diagonal entry, signed like ``v``).
    """
    trace = M[0, 0]
    for i in range(1, 3):
        trace += M[i, i]
    c = trace - 1.0  # 2 cos(theta)
    s = 0.0
    for i in range(3):
        a, b = (i + 1) % 3, (i + 2) % 3
        w[3 + i] = M[b, a] - M[a, b]
        s = w[3] * w[3] if i == 0 else s + w[3 + i] * w[3 + i]
    s = math.sqrt(s)  # 2 sin(theta)
    theta = math.atan2(s, c)
    f = theta / s if s > 0.0 else 0.5
    if c < -1.9:
        best, top = 0, 0.0
        for i in range(3):
            diag = 0.5 * (M[i, i] + M[i, i]) - 0.5 * c
            if i == 0 or diag > top:
                best, top = i, diag
        dot, n = 0.0, 0.0
        for i in range(3):  # column `best` of the symmetric part, in place of v
            axis = 0.5 * (M[i, best] + M[best, i]) - (0.5 * c if i == best else 0.0)
            dot = axis * w[3 + i] if i == 0 else dot + axis * w[3 + i]
            n = axis * axis if i == 0 else n + axis * axis
            w[3 + i] = axis
        f = (-theta if dot < 0.0 else theta) / math.sqrt(n)
    for i in range(3):
        w[3 + i] = w[3 + i] * f


@_inner
def _pose_error(
    frames: np.ndarray,
    qs: np.ndarray,
    goal: np.ndarray,
    gi: int,
    d: int,
    T: np.ndarray,
    J: np.ndarray,
    O: np.ndarray,  # noqa: E741
    M: np.ndarray,
    e: np.ndarray,
) -> tuple[float, float, float]:
    """The frame's pose and Jacobian in the k solved joints, and the task error.

    Args:
        frames: ``(k + 1, 3, 4)`` the chain's fixed parts (:func:`_segments`).
        qs: ``(k,)`` angles of the solved joints [rad].
        goal: ``(G, 3, 4)`` goals ``[R_goal | p_goal]``.
        gi: This row's goal.
        d: 3 (position goal) or 6 (pose goal).
        T: ``(3, 4)`` out: the frame's pose ``[R | p]`` (p [m]).
        J: ``(6, k)`` out: the ``LOCAL_WORLD_ALIGNED`` Jacobian, column i
            ``[z_i x (p - p_i); z_i]`` (z_i, p_i: world axis and origin of
            solved joint i).
        O: ``(3, k)`` scratch (the joint origins).
        M: Scratch (its ``[:3, :3]``: ``R_goal R^T``).
        e: ``(6,)`` out: the task error ``[p_goal - p; log3(R_goal R^T)]``
            (``e[:3]`` only for d = 3).

    Returns:
        ``|e[:3]|`` [m], ``|e[3:]|`` [rad] (0 for d = 3) and ``|e[:d]|``.
    """
    k = J.shape[1]
    S = frames[0]
    for r in range(3):
        for c in range(4):
            T[r, c] = S[r, c]
    for i in range(k):
        cq, sq = math.cos(qs[i]), math.sin(qs[i])
        S = frames[i + 1]
        for r in range(3):  # row r of [R Rz(q) | p] S
            x, y, z, p = T[r, 0], T[r, 1], T[r, 2], T[r, 3]
            J[3 + r, i] = z
            O[r, i] = p
            xq, yq = x * cq + y * sq, y * cq - x * sq
            for col in range(4):
                T[r, col] = xq * S[0, col] + yq * S[1, col] + z * S[2, col]
            T[r, 3] += p
    for i in range(k):
        for r in range(3):  # (z x lever)_r = z_a lever_b - z_b lever_a
            a, b = (r + 1) % 3, (r + 2) % 3
            J[r, i] = J[3 + a, i] * (T[b, 3] - O[b, i]) - J[3 + b, i] * (T[a, 3] - O[a, i])
    G = goal[gi]
    for r in range(3):
        e[r] = G[r, 3] - T[r, 3]
    sp = e[0] * e[0]
    for r in range(1, 3):
        sp += e[r] * e[r]
    if d == 3:
        return math.sqrt(sp), 0.0, math.sqrt(sp)
    for r in range(3):
        for c in range(3):  # (R_goal R^T)[r, c]
            t = G[r, 0] * T[c, 0]
            for i in range(1, 3):
                t += G[r, i] * T[c, i]
            M[r, c] = t
    _log3(M, e)
    sr, sa = e[3] * e[3], sp
    for r in range(3, 6):
        sr = sr if r == 3 else sr + e[r] * e[r]
        sa += e[r] * e[r]
    return math.sqrt(sp), math.sqrt(sr), math.sqrt(sa)


@_inner
def _step(
    J: np.ndarray,
    e: np.ndarray,
    d: int,
    lam: float,
    q: np.ndarray,
    limits: np.ndarray,
    max_step: float,
    Jb: np.ndarray,
    M: np.ndarray,
    r: np.ndarray,
    out: np.ndarray,
) -> None:
    """The next configuration ``out`` ``(k,)`` [rad] of the solved joints: one DLS step from ``q``.

    ``dq = Jb^T (Jb Jb^T + lam^2 I)^-1 e`` on the first ``d`` rows of ``J``,
    where ``Jb`` is ``J`` with the column of every joint zeroed that sits on
    a limit the gradient ``J^T e`` pushes it out of; scaled as a whole so
    that ``max |dq| <= max_step``; ``q + dq`` then brought onto the limits
    ``(2, k)``: wrapped by whole turns if a joint's range spans one, then
    clipped.  ``Jb``, ``M`` (``(d, d + 1)`` used) and ``r`` are scratch.
    """
    k = q.shape[0]
    for c in range(k):
        g = J[0, c] * e[0]
        for i in range(1, d):
            g += J[i, c] * e[i]
        lo, hi = limits[0, c], limits[1, c]
        keep = 0.0 if (q[c] <= lo and g < 0.0) or (q[c] >= hi and g > 0.0) else 1.0
        for i in range(d):
            Jb[i, c] = J[i, c] * keep
    for a in range(d):  # M = [Jb Jb^T + lam^2 I | e]
        for b in range(d):
            t = Jb[a, 0] * Jb[b, 0]
            for c in range(1, k):
                t += Jb[a, c] * Jb[b, c]
            M[a, b] = t + lam * lam if a == b else t
        M[a, d] = e[a]
    # Gauss-Jordan elimination without pivoting (the matrix is positive definite)
    for j in range(d):
        for c in range(j, d + 1):
            r[c] = M[j, c] / M[j, j]
        for i in range(d):
            f = M[i, j]
            for c in range(j, d + 1):
                M[i, c] = r[c] if i == j else M[i, c] - f * r[c]
    big = 0.0
    for c in range(k):
        v = Jb[0, c] * M[0, d]
        for i in range(1, d):
            v += Jb[i, c] * M[i, d]
        out[c] = v
        if abs(v) > big or v != v:  # a NaN wins, as in a max
            big = abs(v)
    scale = max_step / max(big, 1e-300) if big > max_step else 1.0
    for c in range(k):
        lo, hi = limits[0, c], limits[1, c]
        v = q[c] + out[c] * scale
        if hi - lo >= 2.0 * math.pi and (v < lo or v > hi):
            v = lo + (v - lo) % (2.0 * math.pi)
        out[c] = lo if v < lo else (hi if v > hi else v)


@_inner
def _descend(
    frames: np.ndarray,
    seed: np.ndarray,
    limits: np.ndarray,
    goal: np.ndarray,
    gi: int,
    d: int,
    settings: np.ndarray,
    Q: np.ndarray,
    E: np.ndarray,
    JJ: np.ndarray,
    T: np.ndarray,
    O: np.ndarray,  # noqa: E741
    Jb: np.ndarray,
    M: np.ndarray,
    r: np.ndarray,
    past: np.ndarray,
) -> tuple[bool, float, float, int]:
    """The adaptive DLS from one seed ``(k,)`` [rad] (the algorithm of ``SpatialGoalIK``).

    ``Q`` ``(2, k)``, ``E`` ``(2, 6)``, ``JJ`` ``(2, 6, k)``: the current and
    the trial configuration, task error and Jacobian; the other arrays are
    scratch (``past``: ``|e|`` of the last iterations, cyclically).

    Returns:
        Whether it converged, the position [m] and rotation [rad] errors of
        its last taken configuration, and the row of ``Q`` that holds it.
    """
    lam, max_step = settings[DAMPING], settings[MAX_STEP]
    tol_p, tol_r = settings[TOL_POSITION], settings[TOL_ROTATION]
    iterations, window = int(settings[MAX_ITERATIONS]), int(settings[STALL_WINDOW])
    cur, t = 0, 0  # the seed is the first trial, taken whatever its error
    for c in range(seed.shape[0]):
        Q[t, c] = seed[c]
    ep, er, na = 0.0, 0.0, 0.0
    for it in range(iterations + 1):
        ept, ert, nt = _pose_error(frames, Q[t], goal, gi, d, T, JJ[t], O, M, E[t])
        ok = ept < tol_p and ert < tol_r
        take = ok or nt < na or it == 0
        stuck = not take and lam >= settings[LAMBDA_MAX]  # refused at the largest damping
        if take:
            cur, na, ep, er = t, nt, ept, ert
        if it > 0:
            if take:
                lam = max(lam / 3.0, settings[LAMBDA_MIN])
            else:
                lam = min(lam * 4.0, settings[LAMBDA_MAX])
        slot = it % window
        if it >= window and na > 0.5 * past[slot]:
            stuck = True  # |e| did not halve in `window` iterations
        past[slot] = na
        if ok or stuck or it == iterations:
            return ok, ep, er, cur
        t = 1 - cur
        _step(JJ[cur], E[cur], d, lam, Q[cur], limits, max_step, Jb, M, r, Q[t])
    return False, ep, er, cur


@_jit
def ik_rows(
    genes: np.ndarray,
    gene_limits: np.ndarray,
    gene_of: np.ndarray,
    solved: np.ndarray,
    place: np.ndarray,
    turn: np.ndarray,
    seeds: np.ndarray,
    limits: np.ndarray,
    goal: np.ndarray,
    d: int,
    settings: np.ndarray,
    q: np.ndarray,
    status: np.ndarray,
    best: np.ndarray,
    first: int,
    stop: int,
    step: int,
) -> None:
    """Goal configurations of the rows ``range(first, stop, step)`` of a batch of posture genes.

    Per row, the algorithm of ``SpatialGoalIK``: the seeds in order, the
    first that converges wins.

    Args:
        genes: ``(B, P)`` posture genes [rad].
        gene_limits: ``(2, P)`` the genes' lower and upper limits [rad].
        gene_of: ``(n,)`` each joint's gene column, -1 for a solved joint.
        solved: ``(k,)`` the solved joints, ascending.
        place, turn: The chain (module docstring).
        seeds: ``(S, k)`` seeds of the solved joints [rad], in order.
        limits: ``(2, k)`` lower and upper limits of the solved joints [rad].
        goal: ``(G, 3, 4)`` goals ``[R_goal | p_goal]``: one per row, or one for all.
        d: 3 (position goal) or 6 (pose goal).
        settings: ``(SETTINGS,)`` the solver's settings (:data:`MAX_STEP` ...).
        q: ``(B, n)`` out: the configurations [rad], NaN rows where unreachable.
        status: ``(B,)`` out: :data:`REACHED`, :data:`NOT_CONVERGED` or
            :data:`OUTSIDE_LIMITS` (a gene not finite or outside its limits:
            the row is not solved).
        best: ``(B, 2)`` out: position [m] and rotation [rad] errors of the
            converged seed or, for an unreachable row, of its best seed
            (inf for rows outside the limits; rotation 0 for d = 3).
        first, stop, step: The rows.
    """
    k, n = solved.shape[0], q.shape[1]
    frames = np.empty((k + 1, 3, 4))
    W, M = np.empty((2, 3, 3)), np.empty((6, 7))
    Q, E, JJ = np.empty((2, k)), np.empty((2, 6)), np.empty((2, 6, k))
    T, O, Jb = np.empty((3, 4)), np.empty((3, k)), np.empty((6, k))  # noqa: E741
    r, past = np.empty(7), np.empty(int(settings[STALL_WINDOW]))
    for i in range(first, stop, step):
        status[i] = OUTSIDE_LIMITS
        best[i, 0], best[i, 1] = np.inf, (np.inf if d == 6 else 0.0)
        for j in range(n):
            q[i, j] = np.nan
        inside = True
        for g in range(genes.shape[1]):
            inside = inside and gene_limits[0, g] <= genes[i, g] <= gene_limits[1, g]  # NaN: no
        if not inside:
            continue
        gi = i if goal.shape[0] > 1 else 0
        _segments(place, turn, gene_of, genes, i, frames, T, W)
        ok, cur, bp, br = False, 0, np.inf, np.inf
        least, lp, lr = np.inf, np.inf, np.inf
        for s in range(seeds.shape[0]):
            ok, ps, rs, cur = _descend(
                frames, seeds[s], limits, goal, gi, d, settings, Q, E, JJ, T, O, Jb, M, r, past
            )
            if ok or s == 0:
                bp, br = ps, rs
            elif ps + rs < least:  # the best of the later seeds
                least, lp, lr = ps + rs, ps, rs
            if ok:
                break
        if not ok and least < bp + br:
            bp, br = lp, lr
        best[i, 0], best[i, 1] = bp, (br if d == 6 else 0.0)
        status[i] = REACHED if ok else NOT_CONVERGED
        if ok:
            for c in range(k):
                q[i, solved[c]] = Q[cur, c]
            for j in range(n):
                if gene_of[j] >= 0:
                    q[i, j] = genes[i, gene_of[j]]


@_jit
def frame_rows(
    q: np.ndarray,
    gene_of: np.ndarray,
    solved: np.ndarray,
    place: np.ndarray,
    turn: np.ndarray,
    goal: np.ndarray,
    d: int,
    T_out: np.ndarray,
    J_out: np.ndarray,
    err_out: np.ndarray,
    first: int,
    stop: int,
    step: int,
) -> None:
    """Pose, Jacobian and task error of a frame at the configurations ``range(first, stop, step)``.

    The solver's own computation (:func:`_segments`, :func:`_pose_error`):
    the chain cut at the ``solved`` joints, the others fixed at their angles.

    Args:
        q: ``(B, n)`` joint angles [rad].
        gene_of: ``(n,)`` -1 for a solved joint, ``j`` for any other joint j.
        solved: ``(k,)`` the solved joints, ascending (among the m joints moving the frame).
        place, turn: The chain of the m joints moving the frame.
        goal: ``(G, 3, 4)`` goals ``[R_goal | p_goal]`` (G = B, or 1 for all rows).
        d: 3 (position goal) or 6 (pose goal).
        T_out: ``(B, 3, 4)`` out: poses ``[R | p]`` (p [m]).
        J_out: ``(B, 6, k)`` out: ``LOCAL_WORLD_ALIGNED`` Jacobians in the solved joints.
        err_out: ``(B, 2)`` out: position [m] and rotation [rad] errors.
        first, stop, step: The rows.
    """
    k = solved.shape[0]
    frames = np.empty((k + 1, 3, 4))
    W, M = np.empty((2, 3, 3)), np.empty((6, 7))
    O, e, qs = np.empty((3, k)), np.empty(6), np.empty(k)  # noqa: E741
    for i in range(first, stop, step):
        gi = i if goal.shape[0] > 1 else 0
        _segments(place, turn, gene_of, q, i, frames, T_out[i], W)
        for c in range(k):
            qs[c] = q[i, solved[c]]
        ep, er, _ = _pose_error(frames, qs, goal, gi, d, T_out[i], J_out[i], O, M, e)
        err_out[i, 0], err_out[i, 1] = ep, er


@_jit
def log3_rows(R: np.ndarray, out: np.ndarray) -> None:
    """``out[i] = log3(R[i])`` for rotations ``(N, 3, 3)`` (the kernels' log3, for tests)."""
    w = np.empty(6)
    for i in range(R.shape[0]):
        _log3(R[i], w)
        for c in range(3):
            out[i, c] = w[3 + c]
