"""The chromosome: names, bounds and decoding of the genes (paper eq. 36).

For ``m`` via points and ``n`` joints the genes are, in order:

* ``theta{i}`` — joint angle of joint i at each via point [rad]  (m × n)
* ``theta_dot{i}`` — joint velocity of joint i at each via point [rad/s]  (m × n)
* ``t{k}`` — duration of segment k [s]  (m + 1)
* the posture genes, which fix the goal configuration
  (:class:`planner.model.kinematics.PlanarGoalIK`): ``theta{i}_goal``, joint
  i's angle at the goal for i <= n - 3 [rad], then ``theta_g``, the end
  effector's absolute orientation at the goal [rad] (left out when the goal
  fixes it, and for n = 2): n - 2 genes for a position goal, n - 3 for a
  pose goal, none for n = 2.

With more than one via point, angle and velocity names get a ``_v{k}``
suffix (``theta2_v1``).  The paper's case (m = 1, n = 3) has nine genes:
``theta1 theta2 theta3 theta_dot1 theta_dot2 theta_dot3 t1 t2 theta_g``.
(The paper's eq. 36 prints only eight; its text names the ninth, theta_g.)
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np

from planner.exceptions import GeneError
from planner.model.kinematics import posture_gene_names
from planner.task.scenario import GeneBounds

__all__ = ["Chromosome", "DecodedGenes"]


class DecodedGenes(NamedTuple):
    """Genes of a batch, split by meaning.

    Attributes:
        q_via: ``(B, m, n)`` via angles [rad].
        v_via: ``(B, m, n)`` via velocities [rad/s].
        durations: ``(B, m + 1)`` segment durations [s].
        posture: ``(B, P)`` posture genes [rad].
    """

    q_via: np.ndarray
    v_via: np.ndarray
    durations: np.ndarray
    posture: np.ndarray

    @property
    def theta_g(self) -> np.ndarray:
        """``(B,)`` the last posture gene (theta_g when the goal's orientation is free) [rad]."""
        return self.posture[:, -1]


@dataclass(frozen=True)
class Chromosome:
    """Layout of the real-coded chromosome.

    Attributes:
        n_joints: Number n of joints.
        n_via: Number m of via points.
        bounds: Gene ranges from the scenario.
        fixed_orientation: The goal fixes the end effector's orientation (no
            ``theta_g`` gene).
        posture_joints: Spatial arms: the joints (0-based) whose goal angles
            are the posture genes; None: the planar layout.
        joint_limits: ``(lower, upper)`` joint limits [rad] that the via-angle
            and posture gene ranges are cut to (spatial arms); None: the
            scenario's ranges as they are (the paper's).
    """

    n_joints: int
    n_via: int
    bounds: GeneBounds
    fixed_orientation: bool = False
    posture_joints: tuple[int, ...] | None = None
    joint_limits: tuple[tuple[float, ...], tuple[float, ...]] | None = None

    def __post_init__(self) -> None:
        if self.joint_limits is not None:
            lo, hi = self.joint_limits
            if len(lo) != self.n_joints or len(hi) != self.n_joints:
                raise ValueError(f"joint_limits needs {self.n_joints} lower and upper limits")
        if self.posture_joints is not None and any(
            not 0 <= i < self.n_joints for i in self.posture_joints
        ):
            raise ValueError(f"posture joints {self.posture_joints} out of range")

    @property
    def posture_names(self) -> tuple[str, ...]:
        """Names of the posture genes.

        Planar arms: :func:`planner.model.kinematics.posture_gene_names`;
        spatial arms: ``theta{i}_goal`` of each posture joint i (1-based).
        """
        if self.posture_joints is not None:
            return tuple(f"theta{i + 1}_goal" for i in self.posture_joints)
        return posture_gene_names(self.n_joints, self.fixed_orientation)

    @property
    def size(self) -> int:
        """Number of genes, 2 m n + m + 1 + P (P posture genes; 9 for the paper)."""
        return 2 * self.n_via * self.n_joints + self.n_via + 1 + len(self.posture_names)

    @property
    def posture_columns(self) -> slice:
        """Columns of the posture genes in a ``(B, size)`` gene array."""
        return slice(self.time_columns.stop, self.size)

    @property
    def names(self) -> tuple[str, ...]:
        """Gene names in chromosome order."""
        m, n = self.n_via, self.n_joints

        def suffix(k: int) -> str:
            return "" if m == 1 else f"_v{k + 1}"

        angles = [f"theta{i + 1}{suffix(k)}" for k in range(m) for i in range(n)]
        vels = [f"theta_dot{i + 1}{suffix(k)}" for k in range(m) for i in range(n)]
        times = [f"t{k + 1}" for k in range(m + 1)]
        return (*angles, *vels, *times, *self.posture_names)

    @property
    def velocity_columns(self) -> slice:
        """Columns of the via velocities (via-major) in a ``(B, size)`` gene array."""
        mn = self.n_via * self.n_joints
        return slice(mn, 2 * mn)

    @property
    def time_columns(self) -> slice:
        """Columns of the m + 1 segment durations in a ``(B, size)`` gene array."""
        mn = self.n_via * self.n_joints
        return slice(2 * mn, 2 * mn + self.n_via + 1)

    @cached_property
    def lower(self) -> np.ndarray:
        """Lower gene bounds (read-only)."""
        return self._bound(0)

    @cached_property
    def upper(self) -> np.ndarray:
        """Upper gene bounds (read-only)."""
        return self._bound(1)

    def _bound(self, side: int) -> np.ndarray:
        mn = self.n_via * self.n_joints
        b = self.bounds
        angles = np.full(self.n_joints, b.via_angle[side])
        if self.posture_joints is not None:
            posture = np.full(len(self.posture_joints), b.goal_angle[side])
        else:
            posture = np.array(
                [
                    b.final_orientation[side] if name == "theta_g" else b.goal_angle[side]
                    for name in self.posture_names
                ]
            )
        if self.joint_limits is not None:  # the gene ranges within the joint limits
            limit = np.asarray(self.joint_limits[side], dtype=float)
            pick = np.maximum if side == 0 else np.minimum
            angles = pick(angles, limit)
            if self.posture_joints is not None:
                posture = pick(posture, limit[list(self.posture_joints)])
        out = np.concatenate(
            [
                np.tile(angles, self.n_via),
                np.full(mn, b.via_velocity[side]),
                np.full(self.n_via + 1, b.segment_time[side]),
                posture,
            ]
        )
        out.setflags(write=False)
        return out

    def random(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """``(count, size)`` genes drawn uniformly within the bounds."""
        return rng.uniform(self.lower, self.upper, size=(count, self.size))

    def check(self, genes: np.ndarray) -> np.ndarray:
        """Validate genes: shape, finiteness, positive durations.

        Genes outside the bounds are allowed (the bounds are the search range),
        but durations must be > 0.

        Returns:
            ``(B, size)`` float array.

        Raises:
            GeneError: On a wrong shape, a NaN or infinite gene, or a duration <= 0.
        """
        g = np.asarray(genes, dtype=float)
        if g.ndim == 1:
            g = g[None]
        if g.ndim != 2 or g.shape[1] != self.size:
            raise GeneError(
                f"expected {self.size} genes ({' '.join(self.names)}), got shape {np.shape(genes)}"
            )
        bad = ~np.isfinite(g)
        if bad.any():
            j = int(np.argwhere(bad)[0][1])
            raise GeneError("must be finite", self.names[j], float(g[bad][0]))
        cols = self.time_columns
        times = g[:, cols]
        if (times <= 0).any():
            r, c = np.argwhere(times <= 0)[0]
            raise GeneError(
                "segment duration must be > 0 s", self.names[cols.start + c], float(times[r, c])
            )
        return g

    def decode(self, genes: np.ndarray) -> DecodedGenes:
        """Split ``(B, size)`` genes (unchecked) into their parts."""
        g = np.asarray(genes, dtype=float)
        b = g.shape[0]
        m, n = self.n_via, self.n_joints
        mn = m * n
        return DecodedGenes(
            q_via=g[:, :mn].reshape(b, m, n),
            v_via=g[:, self.velocity_columns].reshape(b, m, n),
            durations=g[:, self.time_columns],
            posture=g[:, self.posture_columns],
        )

    def as_dict(self, genes: np.ndarray) -> dict[str, float]:
        """One individual's genes by name."""
        g = np.asarray(genes, dtype=float).reshape(-1)
        return {name: float(v) for name, v in zip(self.names, g, strict=True)}
