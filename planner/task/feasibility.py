"""Whether a plan can exist: certificates of infeasibility, before the search.

A search that finds nothing cannot tell "not found" from "does not exist".
:func:`check` can: it looks for a *certificate*, a proof that no motion at all
(not only none of the planner's polynomial family) goes from the start to any
configuration that puts the end effector on the goal, without a collision of
the verification's geometry and within the torque limits at rest.  Each proof
rests on exact quantities and certified bounds, never on samples alone:

* **Statics** (:class:`StaticsCertificate`).  Every plan starts and ends at
  rest (zero velocity and acceleration), where the torque is the gravity
  torque G(q).  At the start, G(q_start) is Pinocchio's; at the goal, joint
  1's gravity torque over *every* configuration that reaches the goal is
  bounded below in closed form: with M the mass the joint carries, w = g x z1
  (gravity across joint 1's axis) and p the goal,
  |G1| >= |M (p - o1) . w| - |w| sum_k m_k d_k, where d_k >= |c_k - p| is the
  chain length from body k's centre of mass to the end effector.
* **First joint** (:class:`ArcCertificate`).  Link 1's pose depends on
  joint 1 alone.  Its interval of joint-1 angles (the joint's limits) is
  split until each piece is proven free, proven blocked or narrower than
  the resolution.  A piece of half-width h around theta is *blocked* when
  some obstacle's Coal signed distance to link 1 satisfies
  d(theta) + rho h < 0, where rho bounds how far any point of link 1's core
  moves per radian (:meth:`planner.model.collision.CollisionModel.link_reach`):
  a signed distance changes no faster than the points of its shape move, so
  every angle of the piece collides.  Joint 1 moves continuously within its
  limits, so a plan must stay in the start's stretch between the nearest
  blocked pieces (or limits) on either side.  When no angle of that stretch
  can be joint 1's angle at the goal, no plan exists.  An angle "can be" the
  goal's when the rest of the chain, from joint 2's origin, reaches the goal:
  its distance lies within the chain's reach (every posture gene value and
  every inverse-kinematics branch at once, so the test is conservative).
* **Deeper prefixes** (:class:`PrefixCertificate`).  The same for joints 1..k
  together (k = 2, 3 as the budget allows): a certified subdivision of their
  angles into free, blocked and mixed cells, then the connected component of
  the start's cell among the cells not blocked, and the same reach test at
  each of them.  Here the angles are taken modulo 2 pi (joint limits are not
  used as walls), so the proof holds for any motion, limits or not.

Where no certificate is found the answer is "unknown"; a certificate kind
that does not apply (a chain whose joints are too many for the budget, a
joint without finite limits) is skipped, never guessed.  ``check`` with
``search=True`` then runs the planner: a verified plan makes the answer
"feasible".

The frame convention is the package's: planar tasks in the paper plane (x, y),
spatial ones in the world frame; angles [rad], lengths [m], torques [N·m].
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from planner.model.kinematics import forward_kinematics, last_link_tip, point_positions_xy
from planner.model.robot import to_model_point
from planner.planar.clearance import PlanarClearance
from planner.search.backend import select_backend
from planner.task.problem import Problem, build_problem
from planner.task.scenario import Scenario

if TYPE_CHECKING:
    from planner.model.distance import PairBounds
    from planner.planning import Plan

__all__ = [
    "STATUSES",
    "ArcCertificate",
    "Certificate",
    "Feasibility",
    "GoalCertificate",
    "PrefixCertificate",
    "StaticsCertificate",
    "Wall",
    "check",
]

#: The answers of :func:`check`.
STATUSES = ("infeasible", "feasible", "unknown")

#: A signed distance counts as a certified contact only below -EPS [m]: room
#: for Coal's penetration-depth tolerance (its EPA stops within ~1e-8 m).
EPS = 1e-6

#: Finest half-width of the first-joint subdivision [rad].
ARC_RESOLUTION = 1e-3

#: Cells per joint at the finest level of the prefix subdivision, by k.
PREFIX_CELLS = {2: 128, 3: 32}

#: Cells per angle at the finest level of the goal subdivision, by its k last links.
GOAL_CELLS = {1: 1024, 2: 64}

#: The general path asks Coal for exact distances only in cells whose links move
#: at most this far [m]; coarser cells are judged on the compiled lower bounds
#: alone (a wrong "mixed" costs a subdivision, never a wrong answer).
EXACT_MOVE = 0.1

#: Default budget of Coal distance evaluations (one configuration each) of one check.
DEFAULT_BUDGET = 12_000


def _deg(angle: float) -> str:
    """An angle for people: degrees, rounded to one decimal, as ``105.3°``."""
    value = round(math.degrees(angle), 1)
    return f"{value:g}°" if value != 0 else "0°"


@dataclass(frozen=True)
class Wall:
    """One side of the start's stretch of joint-1 angles: a blocked arc or a joint limit.

    Attributes:
        lower: Lower end of the arc [rad] (a limit: the limit itself).
        upper: Upper end of the arc [rad].
        side: ``"below"`` or ``"above"`` the start's angle.
        limit: The wall is the joint's position limit, not a collision.
        obstacles: 1-based obstacles link 1 hits in the arc (empty for a limit).
    """

    lower: float
    upper: float
    side: str
    limit: bool = False
    obstacles: tuple[int, ...] = ()

    @property
    def edge(self) -> float:
        """The wall's angle nearest the start [rad]."""
        return self.upper if self.side == "below" else self.lower

    def words(self) -> str:
        """``105° (link 1 hits obstacle 1 from 105° to 131°)`` or ``its limit 360°``."""
        if self.limit:
            return f"its limit {_deg(self.edge)}"
        what = " and ".join(f"obstacle {k}" for k in self.obstacles)
        return (
            f"{_deg(self.edge)} (link 1 hits {what} from {_deg(self.lower)} to {_deg(self.upper)})"
        )


@dataclass(frozen=True)
class ArcCertificate:
    """Proof by the first joint: its start stretch holds no goal angle.

    Attributes:
        start: Joint 1's start angle [rad].
        below: The wall below the start's angle.
        above: The wall above it.
        blocked: ``(B, 2)`` every certified blocked arc of joint 1 [rad],
            within its limits, merged where they touch.
        blocked_obstacles: The 1-based obstacles of each blocked arc.
        goal_arcs: ``(G, 2)`` the arcs of joint-1 angles not ruled out as the
            goal's (outside the start's stretch, by the certificate) [rad].
        limits: Joint 1's position limits [rad].
    """

    start: float
    below: Wall
    above: Wall
    blocked: np.ndarray
    blocked_obstacles: tuple[tuple[int, ...], ...]
    goal_arcs: np.ndarray
    limits: tuple[float, float]
    kind: str = field(default="first_joint", init=False)

    def words(self) -> str:
        """The certificate in a sentence."""
        lo, hi = self.below.edge, self.above.edge
        return (
            f"No plan exists: joint 1 would have to pass {self.below.words()} or "
            f"{self.above.words()}, and no joint-1 angle in between ({_deg(lo)} to "
            f"{_deg(hi)}, the start's {_deg(self.start)} included) lets the arm reach the goal."
        )


@dataclass(frozen=True)
class PrefixCertificate:
    """Proof by joints 1..k: the start's free region of their angles holds no goal.

    Attributes:
        k: The joints considered, 1..k.
        cells: Cells per joint of the finest grid over [-pi, pi)^k.
        blocked: ``(cells,) * k`` certified blocked cells (every configuration
            of the cell collides).
        region: ``(cells,) * k`` the start's connected region of cells not
            blocked (angles modulo 2 pi).
        start: ``(k,)`` the start's angles, wrapped to [-pi, pi) [rad].
        links: 1-based links whose collisions block the region's border.
        obstacles: 1-based obstacles they hit there.
    """

    k: int
    cells: int
    blocked: np.ndarray
    region: np.ndarray
    start: np.ndarray
    links: tuple[int, ...]
    obstacles: tuple[int, ...]
    kind: str = field(default="prefix", init=False)

    def words(self) -> str:
        """The certificate in a sentence."""
        share = 100.0 * float(self.region.mean())
        links = ", ".join(str(i) for i in self.links) or "1"
        obstacles = ", ".join(str(i) for i in self.obstacles)
        return (
            f"No plan exists: in the angles of joints 1-{self.k}, every configuration the "
            f"start can reach without a collision ({share:.1f} % of them) leaves the goal "
            f"out of the rest of the arm's reach; the region is closed off where links "
            f"{links} hit obstacles {obstacles}."
        )


@dataclass(frozen=True)
class GoalCertificate:
    """Proof at the goal: every configuration that reaches it collides.

    Planar arms, seen from the end effector: the directions of the last k
    links (absolute angles [rad], the last link's first) place them, and the
    rest of the arm must reach the base end of the first of them.  Wherever
    it can, one of those k links is proven to hit an obstacle (or, for k =
    n - 1, the one link left, from the base to that end).

    Attributes:
        k: The last k links considered.
        cells: Cells per angle of the grid over [-pi, pi)^k.
        blocked: ``(cells,) * k`` certified blocked cells.
        reachable: ``(cells,) * k`` cells from whose base end the rest of the
            arm may reach (conservative).
        links: 1-based links whose collisions block the reachable cells.
        obstacles: 1-based obstacles they hit there.
    """

    k: int
    cells: int
    blocked: np.ndarray
    reachable: np.ndarray
    links: tuple[int, ...]
    obstacles: tuple[int, ...]
    kind: str = field(default="goal", init=False)

    def words(self) -> str:
        """The certificate in a sentence."""
        links = " or ".join(f"link {i}" for i in self.links)
        obstacles = ", ".join(str(i) for i in self.obstacles)
        last = "last link" if self.k == 1 else f"last {self.k} links"
        return (
            "No plan exists: no configuration that puts the end effector on the goal is "
            f"free of collisions. In every direction of the {last} from which the rest of "
            f"the arm can reach, {links} hits an obstacle (obstacles {obstacles})."
        )


@dataclass(frozen=True)
class StaticsCertificate:
    """Proof by statics: a joint cannot hold the arm at rest at the start or at the goal.

    Attributes:
        where: ``"start"`` or ``"goal"``.
        joint: 1-based joint.
        torque: Its gravity torque there [N·m] (at the goal: a lower bound of
            its magnitude over every configuration that reaches the goal).
        limit: The joint's torque limit [N·m].
    """

    where: str
    joint: int
    torque: float
    limit: float
    kind: str = field(default="statics", init=False)

    @property
    def excess(self) -> float:
        """|torque| - limit [N·m]."""
        return abs(self.torque) - self.limit

    def words(self) -> str:
        """The certificate in a sentence."""
        if self.where == "start":
            return (
                f"No plan exists: at rest at the start, joint {self.joint} must hold "
                f"{abs(self.torque):.3f} N·m against gravity, {self.excess:.3f} N·m over "
                f"its limit {self.limit:g} N·m."
            )
        return (
            f"No plan exists: at rest at the goal, joint {self.joint} must hold at least "
            f"{abs(self.torque):.3f} N·m against gravity in every posture that reaches it, "
            f"{self.excess:.3f} N·m over its limit {self.limit:g} N·m."
        )


Certificate = ArcCertificate | GoalCertificate | PrefixCertificate | StaticsCertificate


@dataclass(frozen=True, eq=False)
class Feasibility:
    """The answer of :func:`check`.

    Attributes:
        status: ``"infeasible"`` (proven: :attr:`certificate`), ``"feasible"``
            (a verified plan exists: :attr:`plan`) or ``"unknown"``.
        certificate: The proof of infeasibility, or None.
        checked: The certificate kinds tried, in order.
        skipped: Kinds that did not apply, with the reason.
        distance_queries: Coal distance evaluations made (configurations).
        seconds: Wall time of the certificates [s] (the search excluded).
        plan: The search's plan, when ``check`` ran one (its verification
            passed when the status is "feasible").
    """

    status: str
    certificate: Certificate | None
    checked: tuple[str, ...]
    skipped: tuple[str, ...]
    distance_queries: int
    seconds: float
    plan: Plan | None = None

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {self.status!r}")
        if (self.status == "infeasible") != (self.certificate is not None):
            raise ValueError("an infeasible answer needs a certificate, and only it has one")

    @property
    def infeasible(self) -> bool:
        """A certificate proves that no plan exists."""
        return self.status == "infeasible"

    def words(self) -> str:
        """The answer in a sentence."""
        if self.certificate is not None:
            return self.certificate.words()
        if self.status == "feasible":
            return "A plan exists: the search found one that passed the dense verification."
        tried = ", ".join(self.checked) or "none"
        return (
            "Unknown: no certificate of infeasibility was found (tried: "
            f"{tried}), and no verified plan is known."
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready data: what result.json's ``"check"`` section holds."""
        data: dict[str, Any] = {
            "status": self.status,
            "words": self.words(),
            "checked": list(self.checked),
            "skipped": list(self.skipped),
            "distance_queries": self.distance_queries,
        }
        c = self.certificate
        if c is not None:
            data["certificate"] = _certificate_dict(c)
        return data


def _certificate_dict(c: Certificate) -> dict[str, Any]:
    """A certificate's data for JSON (grids as lists of booleans, by row)."""
    if isinstance(c, StaticsCertificate):
        return {
            "kind": c.kind,
            "where": c.where,
            "joint": c.joint,
            "torque": c.torque,
            "limit": c.limit,
            "excess": c.excess,
        }
    if isinstance(c, ArcCertificate):

        def wall(w: Wall) -> dict[str, Any]:
            return {
                "lower": w.lower,
                "upper": w.upper,
                "edge": w.edge,
                "limit": w.limit,
                "obstacles": list(w.obstacles),
            }

        return {
            "kind": c.kind,
            "joint": 1,
            "start": c.start,
            "below": wall(c.below),
            "above": wall(c.above),
            "blocked_arcs": c.blocked.tolist(),
            "blocked_obstacles": [list(o) for o in c.blocked_obstacles],
            "goal_arcs": c.goal_arcs.tolist(),
            "limits": list(c.limits),
        }
    if isinstance(c, GoalCertificate):
        return {
            "kind": c.kind,
            "last_links": c.k,
            "cells": c.cells,
            "links": list(c.links),
            "obstacles": list(c.obstacles),
            "reachable_share": float(c.reachable.mean()),
            "blocked_share": float(c.blocked.mean()),
        }
    return {
        "kind": c.kind,
        "joints": list(range(1, c.k + 1)),
        "cells": c.cells,
        "start": c.start.tolist(),
        "links": list(c.links),
        "obstacles": list(c.obstacles),
        "region_share": float(c.region.mean()),
        "blocked_share": float(c.blocked.mean()),
    }


# ----------------------------------------------------------------------------- geometry


class _Chain:
    """What the certificates need of a problem: positions, reach and distances."""

    def __init__(self, problem: Problem, general: bool | None = None) -> None:
        self.problem = problem
        robot = problem.robot
        self.n = robot.nq
        self.lengths = np.asarray(robot.link_lengths, dtype=float)
        self.collision = problem.collision
        self.n_obs = self.collision.n_obstacles
        self.rho = self.collision.link_reach()  # (joints, links)
        if general is None:
            general = select_backend(problem) != "planar"
        #: planar capsules among circles: the closed forms of
        #: :class:`planner.planar.clearance.PlanarClearance` (exact, in the plane)
        self.planar = None if general else PlanarClearance(problem)
        self.bounds: PairBounds | None = None
        if general:  # numba's compiled pass: imported only when a check needs it
            from planner.model.distance import pair_bounds

            self.bounds = pair_bounds(self.collision)
        #: the first joint's certified blocked arcs ``(a, b, pair)`` [rad], once found
        self.arcs: list[tuple[float, float, int]] | None = None
        #: each prefix stage's finest grids ``(blocked, which)``, by k
        self.grids: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.queries = 0
        # the goal the end of a sub-chain must reach, and whether the last link is fixed
        goal = np.asarray(problem.goal, dtype=float)
        self.goal = goal
        self.target = goal
        self.target_joint = self.n  # index in the origins array: n = the end effector
        orientation = getattr(problem.goal_ik, "orientation", None)
        if not problem.spatial and orientation is not None and self.n >= 3:
            self.target = goal - last_link_tip(robot, float(orientation))
            self.target_joint = self.n - 1  # joint n's origin is fixed by the pose

    def origins(self, q: np.ndarray) -> np.ndarray:
        """``(B, n + 1, d)`` joint origins and end effector in the task frame [m]."""
        if self.problem.spatial:
            return forward_kinematics(self.problem.robot, q)
        return point_positions_xy(self.problem.robot, q)

    def reach(self, k: int) -> tuple[float, float]:
        """Least and greatest distance [m] from joint k+1's origin (0-based k) to the target."""
        return self.reach_between(k, self.target_joint)

    def reach_between(self, a: int, b: int) -> tuple[float, float]:
        """Least and greatest distance [m] between the ends of links a+1..b (0-based, b excluded).

        The links are a series of rigid segments: their far end lies at most
        their total length away, and at least the longest less the others.
        """
        seg = self.lengths[a:b]
        if seg.size == 0:
            return 0.0, 0.0
        total = float(seg.sum())
        return max(0.0, 2.0 * float(seg.max()) - total), total

    def may_reach(self, q: np.ndarray, half: np.ndarray, k: int) -> np.ndarray:
        """Whether each cell of joints 1..k may hold a goal configuration's first k angles.

        Args:
            q: ``(B, n)`` cell centres (joints past k: any value).
            half: ``(k,)`` half-widths of the cells [rad].
            k: Joints fixed by the cell.

        Returns:
            ``(B,)`` False where no configuration of the cell lets the rest of
            the chain reach the goal (conservative: True when in doubt).

        With k = n - 1 joints for a planar arm and a position goal, the last
        link then runs from joint n's origin to the goal: a cell whose last
        link is proven to hit an obstacle (its segment's clearance, plus how
        far joint n's origin can be from the cell centre's) holds no goal
        configuration either.
        """
        o = self.origins(q)[:, k]
        dist = np.linalg.norm(o - self.target, axis=-1)
        # joint k+1's origin moves at most sum_i (chain length from joint i to it) h_i
        arm = np.cumsum(self.lengths[:k][::-1])[::-1]  # arm[i] = l_i + ... + l_(k-1)
        slack = float(arm @ half) * (1 + 1e-12) + 1e-12
        lo, hi = self.reach(k)
        out = (dist >= lo - slack) & (dist <= hi + slack)
        if self.planar is not None and self.target_joint == self.n == k and out.any():
            # every joint fixed: joint n's origin must lie at l_n from the goal (above, with
            # o the end effector: dist <= slack), and the last link must point at the goal
            pts = self.origins(q[out])
            joint_n, ee = pts[:, -2], pts[:, -1]
            arm_n = np.cumsum(self.lengths[: k - 1][::-1])[::-1]
            slack_n = float(arm_n @ half[: k - 1]) * (1 + 1e-12) + 1e-12
            to_goal = self.goal - joint_n
            far = np.linalg.norm(to_goal, axis=-1)
            ok = np.abs(far - self.lengths[-1]) <= slack_n
            # the last link's direction turns by at most sum(h) over the cell; the goal's
            # direction from joint n by at most asin(slack_n / far)
            ratio = np.minimum(1.0, slack_n / np.maximum(far, 1e-300))
            turn = float(half.sum()) + np.arcsin(ratio)
            link = ee - joint_n
            cross = link[:, 0] * to_goal[:, 1] - link[:, 1] * to_goal[:, 0]
            dot = (link * to_goal).sum(axis=-1)
            angle = np.abs(np.arctan2(cross, dot))
            ok &= (angle <= turn * (1 + 1e-9) + 1e-12) | (far <= slack_n)
            out[np.flatnonzero(out)[~ok]] = False
        if self.planar is not None and self.target_joint == self.n == k + 1 and out.any():
            # the true joint n lies within slack of o (and at l_n from the goal): every point
            # of its last link lies within slack of the segment o -> goal
            d = self.planar.segment(o[out], np.broadcast_to(self.goal, o[out].shape))
            collides = (d + slack < -EPS).any(axis=1)
            out[np.flatnonzero(out)[collides]] = False
        return out

    def classify(self, q: np.ndarray, half: np.ndarray, links: int) -> tuple[np.ndarray, ...]:
        """Certified state of cells of joints 1..``links``: centres ``q``, half-widths ``half``.

        A cell's links move at most ``move = half @ rho`` from its centre
        (:meth:`planner.model.collision.CollisionModel.link_reach`), and a
        signed distance changes no faster than its shape's points move.  So
        the cell is *free* when every link's distance to every obstacle
        exceeds its ``move``, and *blocked* when one is below ``-move - EPS``:
        every configuration of the cell then collides.  The distances are
        the compiled pass of :class:`planner.model.distance.PairBounds`,
        exact (closed forms, or Coal's signed distance) wherever they are
        below the largest ``move`` and lower bounds of Coal's elsewhere (in
        cells whose links move more than :data:`EXACT_MOVE`, lower bounds
        only: they are refined, or proven free by the bounds); for
        planar capsules among circles, the closed forms of
        :class:`planner.planar.clearance.PlanarClearance` (exact in the plane,
        where the shapes meet if and only if their cross-sections do).

        Returns:
            ``blocked (B,)``, ``free (B,)``, and ``which (B,)``: the collision
            pair that proves a blocked cell (else -1).
        """
        col = self.collision
        if len(q) == 0:
            return np.zeros(0, dtype=bool), np.zeros(0, dtype=bool), np.zeros(0, dtype=int)
        self.queries += len(q)
        move = half @ self.rho[: half.size, :links]  # (links,) how far each link's core moves
        top = float(move.max())
        if self.planar is not None:
            d = self.planar.pairs(point_positions_xy(self.problem.robot, q), links)
        else:
            assert self.bounds is not None
            # exact below delta, all that decides; while the cells are coarse, bounds alone
            delta = top * (1 + 1e-9) + 1e-9 if top <= EXACT_MOVE else -math.inf
            _, d, _ = self.bounds.distances(q, delta, cull=math.inf)
            d = d[:, :links, : self.n_obs]
        upper = (d + move[None, :, None]).reshape(len(q), -1)
        lower = d - move[None, :, None]
        # a bound proves no contact: only an exact value (below delta) proves one
        exact = self.planar is not None or top <= EXACT_MOVE
        blocked = (upper < -EPS).any(axis=1) & exact
        free = (lower > 0).all(axis=(1, 2)) & ~blocked
        column = np.argmin(upper, axis=1)  # the (link, obstacle) of the proof
        pair = col.pair_index[column // self.n_obs, column % self.n_obs]
        which = np.where(blocked, pair, -1)
        return blocked, free, which


# ----------------------------------------------------------------------------- statics


def _statics(problem: Problem) -> StaticsCertificate | None:
    """A joint that cannot hold the start, or joint 1 that cannot hold any goal posture."""
    robot = problem.robot
    model = robot.model
    limits = np.asarray(robot.torque_limits, dtype=float)
    data = model.createData()
    g0 = np.asarray(pin.computeGeneralizedGravity(model, data, problem.q_start))
    over = np.abs(g0) - limits
    tol = 1e-9 * np.maximum(1.0, limits)
    if (over > tol).any():
        i = int(np.argmax(over))
        return StaticsCertificate("start", i + 1, float(g0[i]), float(limits[i]))
    # joint 1 at the goal: |G1| >= |M (p - o1) . w| - |w| sum_k m_k d_k
    M1 = model.jointPlacements[1]
    o1 = np.asarray(M1.translation)
    z1 = np.asarray(M1.rotation) @ np.asarray(robot.axes[0])
    w = np.cross(np.asarray(model.gravity.linear), z1)
    if float(np.linalg.norm(w)) == 0.0:
        return None  # a vertical first axis: gravity puts no torque on it
    p = np.asarray(problem.goal, dtype=float)
    p = to_model_point(p) if p.shape == (2,) else p
    lengths = np.asarray(robot.link_lengths, dtype=float)
    segments = np.asarray(robot.segments, dtype=float)
    mass = 0.0
    spread = 0.0
    for k in range(robot.nq):
        inertia = model.inertias[k + 1]
        m = float(inertia.mass)
        d = float(np.linalg.norm(np.asarray(inertia.lever) - segments[k])) + float(
            lengths[k + 1 :].sum()
        )
        mass += m
        spread += m * d
    bound = abs(mass * float((p - o1) @ w)) - float(np.linalg.norm(w)) * spread
    if bound - limits[0] > tol[0] + 1e-9 * abs(bound):
        return StaticsCertificate("goal", 1, bound, float(limits[0]))
    return None


# ----------------------------------------------------------------------------- first joint


def _first_joint(chain: _Chain, budget: int) -> tuple[ArcCertificate | None, str]:
    """The first-joint certificate, or None with the reason it does not prove anything."""
    robot = chain.problem.robot
    lo, hi = float(robot.lower_limits[0]), float(robot.upper_limits[0])
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return None, "first_joint: joint 1 has no finite limits"
    if chain.n_obs == 0:
        return None, "first_joint: no obstacles"
    n = chain.n
    # pieces: (a, b, state) with state 'blocked', 'free' or 'open' (undecided at the resolution)
    pieces: list[tuple[float, float, str, tuple[int, ...]]] = []
    level = [(lo, hi)]
    while level:
        if chain.queries + len(level) > budget:
            return None, "first_joint: over the distance budget"
        a = np.array([x for x, _ in level])
        b = np.array([y for _, y in level])
        c = 0.5 * (a + b)
        h = 0.5 * (b - a)
        q = np.zeros((len(level), n))
        q[:, 0] = c
        is_blocked, is_free, proof = chain.classify(q, h[:1], 1)  # one level: one width
        nxt = []
        for j in range(len(level)):
            if is_blocked[j]:
                pieces.append((a[j], b[j], "blocked", (int(proof[j]),)))
            elif is_free[j]:
                pieces.append((a[j], b[j], "free", ()))
            elif h[j] <= ARC_RESOLUTION:
                pieces.append((a[j], b[j], "open", ()))
            else:
                nxt += [(a[j], c[j]), (c[j], b[j])]
        level = nxt
    pieces.sort()
    chain.arcs = [(p[0], p[1], p[3][0]) for p in pieces if p[2] == "blocked"]
    start = float(chain.problem.q_start[0])
    # the start's piece, then its stretch between the nearest blocked pieces
    idx = next(i for i, p in enumerate(pieces) if p[0] <= start <= p[1])
    if pieces[idx][2] == "blocked":  # cannot happen: the problem's start is collision-free
        return None, "first_joint: the start's angle is in a blocked piece"
    i0 = idx
    while i0 > 0 and pieces[i0 - 1][2] != "blocked":
        i0 -= 1
    i1 = idx
    while i1 < len(pieces) - 1 and pieces[i1 + 1][2] != "blocked":
        i1 += 1
    stretch = pieces[i0 : i1 + 1]
    # can a goal configuration's joint-1 angle lie in the stretch?  fine pieces for the test
    if _any_goal(chain, [(p[0], p[1]) for p in stretch]):
        return None, ""
    obstacle_of = chain.collision.pair_obstacle
    blocked, blocked_obs = _merge(
        [(a, b, "", (int(obstacle_of[pair]) + 1,)) for a, b, pair in chain.arcs]
    )
    below = _wall(blocked, blocked_obs, stretch[0][0], "below", lo)
    above = _wall(blocked, blocked_obs, stretch[-1][1], "above", hi)
    others = [(p[0], p[1]) for p in pieces[:i0] + pieces[i1 + 1 :] if p[2] != "blocked"]
    goal = [g for g in others if _any_goal(chain, [g])]
    goal_arcs, _ = _merge([(x, y, "", ()) for x, y in goal])
    cert = ArcCertificate(
        start=start,
        below=below,
        above=above,
        blocked=blocked,
        blocked_obstacles=blocked_obs,
        goal_arcs=goal_arcs,
        limits=(lo, hi),
    )
    return cert, ""


def _any_goal(chain: _Chain, arcs: list[tuple[float, float]]) -> bool:
    """Whether some joint-1 angle of ``arcs`` may be a goal configuration's (conservative)."""
    parts = []
    for a, b in arcs:
        m = max(1, math.ceil((b - a) / (2 * ARC_RESOLUTION)))
        edges = np.linspace(a, b, m + 1)
        parts.append(0.5 * (edges[:-1] + edges[1:]))
        half = (b - a) / (2 * m)
        q = np.zeros((m, chain.n))
        q[:, 0] = parts[-1]
        if chain.may_reach(q, np.array([half]), 1).any():
            return True
    return False


def _merge(
    pieces: list[tuple[float, float, str, tuple[int, ...]]],
) -> tuple[np.ndarray, tuple[tuple[int, ...], ...]]:
    """Sorted pieces merged where they touch: ``(A, 2)`` arcs and their obstacles."""
    arcs: list[list[float]] = []
    obs: list[set[int]] = []
    for a, b, _, o in sorted(pieces):
        if arcs and a <= arcs[-1][1]:
            arcs[-1][1] = max(arcs[-1][1], b)
            obs[-1].update(o)
        else:
            arcs.append([a, b])
            obs.append(set(o))
    return np.array(arcs, dtype=float).reshape(-1, 2), tuple(tuple(sorted(s)) for s in obs)


def _wall(
    blocked: np.ndarray,
    obstacles: tuple[tuple[int, ...], ...],
    edge: float,
    side: str,
    limit: float,
) -> Wall:
    """The blocked arc that ends (``below``) or starts (``above``) at ``edge``, or the limit."""
    for (a, b), o in zip(blocked, obstacles, strict=True):
        if (side == "below" and b == edge) or (side == "above" and a == edge):
            return Wall(float(a), float(b), side, obstacles=o)
    return Wall(limit, limit, side, limit=True)


# ----------------------------------------------------------------------------- prefixes


def _goal(chain: _Chain, k: int, budget: int) -> tuple[GoalCertificate | None, str]:
    """The goal certificate of the last k links (planar capsules among circles)."""
    n, cells = chain.n, GOAL_CELLS[k]
    name = f"goal {k}"
    if chain.planar is None:
        return None, f"{name}: planar arms with capsules among circles only"
    if chain.target_joint != n:
        return None, f"{name}: the goal fixes the end effector's orientation"
    if k >= n:
        return None, f"{name}: the arm has {n} joints"
    if chain.n_obs == 0:
        return None, f"{name}: no obstacles"
    planar = chain.planar
    tip = chain.lengths[::-1][:k]  # the last k links' lengths, the last link's first
    # lever[i, j]: how far from the point it turns about the direction i moves last link j
    lever = np.zeros((k, k))
    for j in range(k):
        lever[: j + 1, j] = np.cumsum(tip[: j + 1][::-1])[::-1]
    base = chain.origins(np.zeros((1, n)))[0, 0]
    lo, hi = chain.reach_between(0, n - k)
    goal = np.asarray(chain.goal, dtype=float)
    links = [n - 1 - j for j in range(k)]  # 0-based link of each of the last k, the last first

    def ends(psi: np.ndarray) -> np.ndarray:
        """``(B, k + 1, 2)``: the goal, then the base end of each of the last k links."""
        steps = tip[None, :, None] * np.stack([np.cos(psi), np.sin(psi)], axis=-1)
        return goal - np.concatenate([np.zeros((len(psi), 1, 2)), np.cumsum(steps, axis=1)], 1)

    def classify(psi: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, ...]:
        if len(psi) == 0:
            return np.zeros(0, dtype=bool), np.zeros(0, dtype=bool), np.zeros(0, dtype=int)
        chain.queries += len(psi)
        e = ends(psi)
        d = planar.segment(e[:, 1:], e[:, :-1])  # (B, k, obstacles), exact in the plane
        move = half @ lever  # (k,)
        upper = (d + move[None, :, None]).reshape(len(psi), -1)
        blocked = np.asarray((upper < -EPS).any(axis=1))
        free = np.asarray((d - move[None, :, None] > 0).all(axis=(1, 2))) & ~blocked
        column = np.argmin(upper, axis=1)
        link = np.asarray(links)[column // chain.n_obs]
        pair = chain.collision.pair_index[link, column % chain.n_obs]
        return blocked, free, np.where(blocked, pair, -1)

    grids = _subdivide(chain, k, cells, classify, budget)
    if grids is None:
        return None, f"{name}: over the distance budget"
    blocked, which = grids
    width = 2 * math.pi / cells
    slack = float(np.full(k, 0.5 * width) @ lever[:, k - 1]) * (1 + 1e-12) + 1e-12

    def reach(idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cells ``idx``: the rest of the arm may reach; and the pair proving the last link
        left (k = n - 1, from the base to the end) collides, else -1."""
        end = ends(-math.pi + (idx + 0.5) * width)[:, k]
        far = np.linalg.norm(end - base, axis=-1)
        ok = (far >= lo - slack) & (far <= hi + slack)
        proof = np.full(len(idx), -1, dtype=int)
        if k == n - 1 and ok.any():
            d = planar.segment(np.broadcast_to(base, end[ok].shape), end[ok])
            hit = (d + slack < -EPS).any(axis=1)
            proof[np.flatnonzero(ok)[hit]] = chain.collision.pair_index[
                0, np.argmin(d[hit], axis=1)
            ]
        return ok, proof

    ok, proof = reach(np.argwhere(~blocked))  # a reachable cell not proven blocked: no proof
    if (ok & (proof < 0)).any():
        return None, ""
    every = np.argwhere(np.ones(blocked.shape, dtype=bool))
    ok, proof = reach(every)
    reachable = ok.reshape(blocked.shape)
    hit = (proof >= 0).reshape(blocked.shape) & ~blocked
    blocked = blocked | hit
    which = np.where(hit, proof.reshape(blocked.shape), which)
    if not reachable.any():
        return None, ""
    proofs = np.unique(which[reachable])
    proofs = proofs[proofs >= 0]
    cert = GoalCertificate(
        k=k,
        cells=cells,
        blocked=blocked,
        reachable=reachable,
        links=tuple(sorted({int(chain.collision.pair_link[p]) + 1 for p in proofs})),
        obstacles=tuple(sorted({int(chain.collision.pair_obstacle[p]) + 1 for p in proofs})),
    )
    return cert, ""


def _projected(chain: _Chain, k: int, cells: int) -> Any:
    """What the previous stage proved of joints 1..k-1, for the cells of stage k.

    Returns None when nothing is known, else ``known(corners, size)``: for
    cells of ``size`` finest units at ``corners`` (``(B, k)``), whether their
    projection on joints 1..k-1 lies wholly in proven blocked cells (then they
    are blocked, whatever joint k does), and the collision pair that proves it.
    """
    width = 2 * math.pi / cells
    if k == 2:
        if chain.arcs is None:
            return None
        # column i of joint 1 ([-pi + i w, -pi + (i + 1) w], modulo 2 pi) inside a blocked arc
        lo = -math.pi + np.arange(cells) * width
        col = np.zeros(cells, dtype=bool)
        pair = np.full(cells, -1, dtype=int)
        for a, b, p in chain.arcs:
            shift = 2 * math.pi * np.arange(math.floor((-math.pi - b) / (2 * math.pi)), 3)
            for s in shift:
                inside = (lo >= a + s) & (lo + width <= b + s)
                col |= inside
                pair[inside] = p
        grid, proof = col, pair
    else:
        if k - 1 not in chain.grids:
            return None
        grid, proof = chain.grids[k - 1]
    ratio = grid.shape[0] // cells
    total = np.pad(np.cumsum(grid.astype(np.int64), axis=0), [(1, 0)] + [(0, 0)] * (grid.ndim - 1))
    for axis in range(1, grid.ndim):
        total = np.pad(np.cumsum(total, axis=axis), [(0, 0)] * axis + [(1, 0)])

    def known(corners: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
        lo = corners[:, : k - 1] * ratio
        hi = lo + size * ratio
        count = np.zeros(len(corners), dtype=np.int64)
        for signs in np.ndindex(*(2,) * (k - 1)):  # inclusion-exclusion over the box's corners
            at = tuple(np.where(np.array(signs)[None, :] == 1, hi, lo).T)
            count += (-1) ** (k - 1 - sum(signs)) * total[at]
        full = count == (size * ratio) ** (k - 1)
        return full, np.where(full, proof[tuple(lo.T)], -1)

    return known


def _subdivide(
    chain: _Chain,
    k: int,
    cells: int,
    classify: Any,
    budget: int,
    known: Any = None,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Certified blocked cells of the torus [-pi, pi)^k at ``cells`` per axis, coarse to fine.

    Cells start 8 per axis; a cell proven free or blocked (``classify(centres,
    half_widths)``, as :meth:`_Chain.classify`) is settled and paints its
    finest cells, a mixed one splits into 2^k, down to the finest level, where
    mixed cells stay passable.  ``known(corners, size)`` may settle cells as
    blocked without a query.

    Returns:
        ``(blocked, which)``: ``(cells,) * k`` booleans and the collision pair
        proving each blocked cell; None when the distance budget runs out.
    """
    width = 2 * math.pi / cells
    shape = (cells,) * k
    blocked = np.zeros(shape, dtype=bool)
    which = np.full(shape, -1, dtype=int)
    size = cells // 8  # finest cells per coarse cell side
    todo = np.array(list(np.ndindex(*(8,) * k)), dtype=int) * size  # corners, finest units
    while todo.size:
        half = np.full(k, 0.5 * size * width)
        is_blocked = np.zeros(len(todo), dtype=bool)
        is_free = np.zeros(len(todo), dtype=bool)
        proof = np.full(len(todo), -1, dtype=int)
        if known is not None:
            is_blocked, proof = known(todo, size)
        ask = np.flatnonzero(~is_blocked)
        if chain.queries + len(ask) > budget:
            return None
        centers = -math.pi + (todo[ask] + 0.5 * size) * width
        is_blocked[ask], is_free[ask], proof[ask] = classify(centers, half)
        hit = np.flatnonzero(is_blocked)
        if hit.size:  # paint every finest cell of the blocked cells
            offsets = np.array(list(np.ndindex(*(size,) * k)), dtype=int)
            idx = (todo[hit][:, None, :] + offsets[None, :, :]).reshape(-1, k)
            blocked[tuple(idx.T)] = True
            which[tuple(idx.T)] = np.repeat(proof[hit], len(offsets))
        mixed = ~(is_blocked | is_free)
        if size == 1:
            break  # mixed cells at the finest level stay passable
        size //= 2
        kids = np.array(list(np.ndindex(*(2,) * k)), dtype=int) * size
        todo = (todo[mixed][:, None, :] + kids[None, :, :]).reshape(-1, k)
    return blocked, which


def _prefix(chain: _Chain, k: int, budget: int) -> tuple[PrefixCertificate | None, str]:
    """The certificate of joints 1..k on the torus [-pi, pi)^k, or None with a reason."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n, cells = chain.n, PREFIX_CELLS[k]
    if chain.n_obs == 0:
        return None, f"prefix {k}: no obstacles"
    if budget - chain.queries < cells**k // 4:  # most of a grid resolves at coarse levels
        left = budget - chain.queries
        return None, f"prefix {k}: the budget left ({left}) is below a quarter of its grid"
    known = _projected(chain, k, cells)  # blocked by joints 1..k-1 alone, if known

    def classify(centers: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, ...]:
        q = np.zeros((len(centers), n))
        q[:, :k] = centers
        return chain.classify(q, half, k)

    grids = _subdivide(chain, k, cells, classify, budget, known)
    if grids is None:
        return None, f"prefix {k}: over the distance budget"
    blocked, which = grids
    width = 2 * math.pi / cells
    shape = blocked.shape
    chain.grids[k] = (blocked, which)
    passable = ~blocked
    # the start's component among passable cells, neighbours across faces, modulo 2 pi
    flat = np.arange(blocked.size).reshape(shape)
    rows, cols = [], []
    for axis in range(k):
        nb = np.roll(flat, -1, axis=axis)
        ok = passable & np.roll(passable, -1, axis=axis)
        rows.append(flat[ok])
        cols.append(nb[ok])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(r.size), (r, c)), shape=(blocked.size, blocked.size))
    _, labels = connected_components(graph, directed=False)
    start = (np.asarray(chain.problem.q_start[:k]) + math.pi) % (2 * math.pi) - math.pi
    s_idx = tuple(np.minimum((start + math.pi) // width, cells - 1).astype(int))
    if blocked[s_idx]:  # cannot happen: the problem's start is collision-free
        return None, f"prefix {k}: the start's cell is blocked"
    region = (labels.reshape(shape) == labels[flat[s_idx]]) & passable
    idx = np.argwhere(region)
    q = np.zeros((len(idx), n))
    q[:, :k] = -math.pi + (idx + 0.5) * width
    if chain.may_reach(q, np.full(k, 0.5 * width), k).any():
        return None, ""
    # the blocked cells next to the region: which links and obstacles close it off
    border = np.zeros(shape, dtype=bool)
    for axis in range(k):
        for step in (-1, 1):
            border |= np.roll(region, step, axis=axis)
    border &= blocked
    proofs = np.unique(which[border])
    proofs = proofs[proofs >= 0]
    links = tuple(sorted({int(chain.collision.pair_link[p]) + 1 for p in proofs}))
    obstacles = tuple(sorted({int(chain.collision.pair_obstacle[p]) + 1 for p in proofs}))
    cert = PrefixCertificate(
        k=k,
        cells=cells,
        blocked=blocked,
        region=region,
        start=start,
        links=links,
        obstacles=obstacles,
    )
    return cert, ""


# ----------------------------------------------------------------------------- check


def check(
    scenario: Scenario | Problem,
    search: bool = False,
    seed: int | None = None,
    budget: int = DEFAULT_BUDGET,
) -> Feasibility:
    """Prove that no plan exists, or say that one does, or that it is unknown.

    Args:
        scenario: The scenario (or an already built problem).
        search: When no certificate is found, run the planner
            (:func:`planner.plan`, the scenario's budget); a verified plan
            makes the answer "feasible".
        seed: The search's seed (default: the scenario's ``ga.seed``).
        budget: Most Coal distance evaluations (configurations) the
            certificates may make; deterministic, unlike a time limit.

    Returns:
        The answer, with its certificate or plan.

    Raises:
        ValueError: ``budget`` is not a positive integer.
    """
    if isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or budget < 1:
        raise ValueError(f"budget must be a positive integer, got {budget!r}")
    problem = scenario if isinstance(scenario, Problem) else build_problem(scenario)
    t0 = time.perf_counter()
    chain = _Chain(problem)
    checked: list[str] = []
    skipped: list[str] = []
    cert: Certificate | None = None

    def answer(status: str, plan: Plan | None = None) -> Feasibility:
        return Feasibility(
            status=status,
            certificate=cert,
            checked=tuple(checked),
            skipped=tuple(skipped),
            distance_queries=chain.queries,
            seconds=time.perf_counter() - t0,
            plan=plan,
        )

    checked.append("statics")
    cert = _statics(problem)
    if cert is not None:
        return answer("infeasible")
    stages: list[tuple[str, Any]] = [("first_joint", lambda: _first_joint(chain, budget))]
    for k in sorted(GOAL_CELLS):
        stages.append((f"goal {k}", lambda k=k: _goal(chain, k, budget)))
    for k in sorted(PREFIX_CELLS):
        if k <= chain.n:
            stages.append((f"prefix {k}", lambda k=k: _prefix(chain, k, budget)))
        else:
            skipped.append(f"prefix {k}: the arm has {chain.n} joints")
    for name, run in stages:
        found, why = run()
        if why:
            skipped.append(why)
            continue
        checked.append(name)
        if found is not None:
            cert = found
            return answer("infeasible")
    if not search:
        return answer("unknown")
    from planner.planning import plan as run_plan

    seconds = time.perf_counter() - t0  # the certificates' time, without the search
    result = run_plan(problem, seed=seed)
    status = "feasible" if result.feasible else "unknown"
    return dataclasses.replace(answer(status, result), seconds=seconds)
