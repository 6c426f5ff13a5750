"""Shared fixtures and independent reference implementations for the core tests.

Everything under "reference" here is written from first principles in the
paper's plane coordinates (x right, y up, angles counter-clockwise positive,
gravity along -y) and does not call the planner package, so that the tests
compare the package against something that could disagree with it.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

import planner
from planner.task.problem import build_problem

# The paper's arm (section 5), typed in from the paper.
PAPER_LENGTHS = np.array([1.2, 0.9, 0.7])
PAPER_MASSES = np.array([1.1, 0.8, 0.6])
PAPER_TORQUE_LIMITS = np.array([50.0, 30.0, 10.0])
GRAVITY = 9.81


# ---------------------------------------------------------------------------
# reference: kinematics of a planar n-link arm with point masses at the tips
# ---------------------------------------------------------------------------


#: The repository's scripts/ folder.
SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def load_script(name: str) -> ModuleType:
    """scripts/NAME.py as a module (registered as ``scripts_NAME``), to call its ``main``."""
    spec = importlib.util.spec_from_file_location(f"scripts_{name}", SCRIPTS / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def ref_points(q: np.ndarray, lengths: np.ndarray = PAPER_LENGTHS) -> np.ndarray:
    """Base, every joint and the tip, ``(..., n + 1, 2)``: p_k = sum_{a<=k} l_a u(phi_a)."""
    q = np.asarray(q, dtype=float)
    phi = np.cumsum(q, axis=-1)
    steps = lengths[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=-1)  # (..., n, 2)
    tips = np.cumsum(steps, axis=-2)
    base = np.zeros(q.shape[:-1] + (1, 2))
    return np.concatenate([base, tips], axis=-2)


def ref_tip(q: np.ndarray, lengths: np.ndarray = PAPER_LENGTHS) -> np.ndarray:
    """End effector E, ``(..., 2)``."""
    return ref_points(q, lengths)[..., -1, :]


def _tip_jacobians(q: np.ndarray, lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians J_k (n, 2, n) of each mass point p_k and their q-derivatives (n, n, 2, n).

    dp_k/dq_j = sum_{j <= a <= k} l_a u'(phi_a), u' = (-sin, cos);
    d^2 p_k/(dq_j dq_i) = -sum_{max(i,j) <= a <= k} l_a u(phi_a).
    """
    n = len(q)
    phi = np.cumsum(q)
    u = np.stack([np.cos(phi), np.sin(phi)], axis=1)  # (n, 2)
    du = np.stack([-np.sin(phi), np.cos(phi)], axis=1)
    J = np.zeros((n, 2, n))
    dJ = np.zeros((n, n, 2, n))  # [k, i, :, j] = d(J_k[:, j]) / dq_i
    for k in range(n):
        for j in range(k + 1):
            J[k, :, j] = sum(lengths[a] * du[a] for a in range(j, k + 1))
            for i in range(k + 1):
                lo = max(i, j)
                dJ[k, i, :, j] = -sum(lengths[a] * u[a] for a in range(lo, k + 1))
    return J, dJ


def ref_mass_matrix(
    q: np.ndarray, lengths: np.ndarray = PAPER_LENGTHS, masses: np.ndarray = PAPER_MASSES
) -> tuple[np.ndarray, np.ndarray]:
    """M(q) = sum_k m_k J_k^T J_k and its derivatives dM/dq_i, ``(n, n)`` and ``(n, n, n)``.

    The derivative array is indexed ``[i, r, c]`` = dM_rc / dq_i.
    """
    J, dJ = _tip_jacobians(np.asarray(q, dtype=float), lengths)
    n = len(q)
    M = np.einsum("k,kar,kac->rc", masses, J, J)
    dM = np.zeros((n, n, n))
    for i in range(n):
        dM[i] = np.einsum("k,kar,kac->rc", masses, dJ[:, i], J) + np.einsum(
            "k,kar,kac->rc", masses, J, dJ[:, i]
        )
    return M, dM


def ref_gravity(
    q: np.ndarray, lengths: np.ndarray = PAPER_LENGTHS, masses: np.ndarray = PAPER_MASSES
) -> np.ndarray:
    """G(q) = dV/dq with V = g sum_k m_k y_k."""
    J, _ = _tip_jacobians(np.asarray(q, dtype=float), lengths)
    return GRAVITY * np.einsum("k,kj->j", masses, J[:, 1, :])


def ref_torque(
    q: np.ndarray,
    qd: np.ndarray,
    qdd: np.ndarray,
    lengths: np.ndarray = PAPER_LENGTHS,
    masses: np.ndarray = PAPER_MASSES,
) -> np.ndarray:
    """Lagrangian tau = M q'' + C(q, q') q' + G, with C from Christoffel symbols."""
    M, dM = ref_mass_matrix(q, lengths, masses)
    # c_ijk = 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i); dM[i, r, c] = dM_rc/dq_i
    c = 0.5 * (np.einsum("kij->ijk", dM) + np.einsum("jik->ijk", dM) - np.einsum("ijk->ijk", dM))
    coriolis = np.einsum("ijk,j,k->i", c, qd, qd)
    return M @ qdd + coriolis + ref_gravity(q, lengths, masses)


# ---------------------------------------------------------------------------
# reference: 2D distances
# ---------------------------------------------------------------------------


def ref_segment_point_distance(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Distance from point(s) ``c`` to segment(s) ``[a, b]``, all ``(..., 2)``."""
    ab = b - a
    t = np.clip(np.sum((c - a) * ab, axis=-1) / np.sum(ab * ab, axis=-1), 0.0, 1.0)
    return np.linalg.norm(a + t[..., None] * ab - c, axis=-1)


def ref_clearances(
    q: np.ndarray, obstacles, link_radius: float, lengths: np.ndarray = PAPER_LENGTHS
) -> np.ndarray:
    """Analytic link-obstacle clearance ``(..., n_links, n_obstacles)`` [m]."""
    pts = ref_points(q, lengths)
    n = len(lengths)
    out = np.empty(pts.shape[:-2] + (n, len(obstacles)))
    for i in range(n):
        for k, ob in enumerate(obstacles):
            d = ref_segment_point_distance(pts[..., i, :], pts[..., i + 1, :], np.array(ob.center))
            out[..., i, k] = d - ob.radius - link_radius
    return out


# ---------------------------------------------------------------------------
# reference: polynomial segments by a generic linear solve
# ---------------------------------------------------------------------------


def _basis_rows(t: float, degree: int) -> np.ndarray:
    """Rows of q, q', q'' for power-basis coefficients at local time t."""
    k = np.arange(degree + 1)
    p = float(t) ** k
    dp = np.where(k >= 1, k * float(t) ** np.maximum(k - 1, 0), 0.0)
    ddp = np.where(k >= 2, k * (k - 1) * float(t) ** np.maximum(k - 2, 0), 0.0)
    return np.stack([p, dp, ddp])


def solve_polynomial(conditions_0, conditions_T, T: float) -> np.ndarray:
    """Power-basis coefficients from boundary values by solving the linear system.

    Args:
        conditions_0: Values (q, q', q'') at t = 0 (any prefix of them).
        conditions_T: Values (q, q', q'') at t = T (any prefix).
        T: Duration.
    """
    degree = len(conditions_0) + len(conditions_T) - 1
    r0, rT = _basis_rows(0.0, degree), _basis_rows(T, degree)
    A = np.vstack([r0[: len(conditions_0)], rT[: len(conditions_T)]])
    rhs = np.concatenate([conditions_0, conditions_T])
    return np.linalg.solve(A, rhs)


def poly_eval(c: np.ndarray, t: float) -> np.ndarray:
    """q, q', q'' of power-basis coefficients ``c`` (last axis) at local time ``t``."""
    return np.einsum("dp,...p->...d", _basis_rows(t, c.shape[-1] - 1), c)


# ---------------------------------------------------------------------------
# fixtures
# ---------------------------------------------------------------------------


def reduced(
    scenario: planner.Scenario,
    population: int = 12,
    generations: int = 8,
    samples_per_segment: int | None = None,
) -> planner.Scenario:
    """A copy of ``scenario`` with a small GA budget (and optionally fewer samples)."""
    ga = dataclasses.replace(
        scenario.ga,
        population=population,
        generations=generations,
        elitism=min(scenario.ga.elitism, population - 1),
    )
    out = scenario.replace(ga=ga)
    if samples_per_segment is not None:
        out = out.replace(
            trajectory=dataclasses.replace(out.trajectory, samples_per_segment=samples_per_segment)
        )
    return out


@pytest.fixture(scope="session")
def paper_scenario() -> planner.Scenario:
    """The packaged paper scenario."""
    return planner.load_scenario()


@pytest.fixture(scope="session")
def small_scenario(paper_scenario) -> planner.Scenario:
    """The paper scenario with population 12, 8 generations and 20 samples per segment."""
    return reduced(paper_scenario, samples_per_segment=20)


@pytest.fixture(scope="session")
def easy_scenario(small_scenario) -> planner.Scenario:
    """The small scenario with only the paper's first obstacle: ~8 % of random individuals
    are feasible (0.02 % with all four), so short GA runs find feasible plans."""
    return small_scenario.replace(obstacles=small_scenario.obstacles[:1])


@pytest.fixture(scope="session")
def problem(paper_scenario) -> planner.Problem:
    """The built paper problem."""
    return build_problem(paper_scenario)


@pytest.fixture(scope="session")
def robot(problem) -> planner.Robot:
    """The paper's arm."""
    return problem.robot
