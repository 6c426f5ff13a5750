"""Pinocchio's RNEA against closed-form Lagrangian dynamics written here.

Two references, both derived by hand from the Lagrangian L = T - V and written
without calling the planner or Pinocchio's algorithms:

* planar n-link arms (n = 2, 3, 4) with a point mass at each link's tip, the
  arms written by :func:`planner.model.planar_arm.write_planar_arm` with random
  lengths and masses; RNEA through :class:`planner.model.dynamics.Dynamics`
  (batched) and ``pinocchio.rnea`` (one state at a time);
* the double pendulum of example-robot-data, two rigid bodies with distributed
  inertia (see :func:`test_double_pendulum_rnea_matches_closed_form`).

Conventions of the planar arms (README "Frame convention"): the paper's plane
(x, y) is the model's (X, Z), every joint turns about model -Y, so Pinocchio's
q are the paper's counter-clockwise relative angles, and gravity (0, 0, -9.81)
m/s^2 is the paper's -y.  Units: m, kg, rad, N·m, s.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from planner.model.dynamics import Dynamics
from planner.model.planar_arm import PlanarArm, write_planar_arm
from planner.model.robot import Robot

G = 9.81  # [m/s^2], Pinocchio's default gravity magnitude


# ---------------------------------------------------------------------------
# closed form: planar n-link arm with tip point masses
# ---------------------------------------------------------------------------


def tip_mass_mass_matrix(
    q: np.ndarray, lengths: np.ndarray, masses: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Mass matrix M(q) and its analytic derivatives, ``(N, n, n)`` and ``(N, n, n, n)``.

    Point k sits at p_k = sum_{a<=k} L_a (cos θ_a, sin θ_a), θ_a = q_1 + ... + q_a,
    so dp_k/dq_i = sum_{i<=a<=k} L_a (-sin θ_a, cos θ_a) for i <= k (0 otherwise) and

        M_ij = sum_k m_k dp_k/dq_i · dp_k/dq_j
             = sum_{k >= max(i,j)} m_k sum_{a=i..k} sum_{b=j..k} L_a L_b cos(θ_a - θ_b)  [kg m^2].

    With dθ_a/dq_l = [l <= a]:

        dM_ij/dq_l = -sum_{k >= max(i,j)} m_k sum_{a=i..k} sum_{b=j..k}
                     L_a L_b sin(θ_a - θ_b) ([l <= a] - [l <= b]).

    Returns ``(M, dM)`` with ``dM[:, i, j, l] = dM_ij/dq_l``.
    """
    theta = np.cumsum(q, axis=-1)
    N, n = q.shape
    diff = theta[:, :, None] - theta[:, None, :]  # θ_a - θ_b
    cos, sin = np.cos(diff), np.sin(diff)
    M = np.zeros((N, n, n))
    dM = np.zeros((N, n, n, n))
    for i in range(n):
        for j in range(n):
            for k in range(max(i, j), n):
                for a in range(i, k + 1):
                    for b in range(j, k + 1):
                        w = masses[k] * lengths[a] * lengths[b]
                        M[:, i, j] += w * cos[:, a, b]
                        for r in range(n):  # d/dq_r
                            dtheta = float(r <= a) - float(r <= b)
                            if dtheta:
                                dM[:, i, j, r] -= w * sin[:, a, b] * dtheta
    return M, dM


def tip_mass_gravity(q: np.ndarray, lengths: np.ndarray, masses: np.ndarray) -> np.ndarray:
    """G_i = dV/dq_i = g sum_k m_k dy_k/dq_i = g sum_{k>=i} m_k sum_{a=i..k} L_a cos θ_a [N·m]."""
    theta = np.cumsum(q, axis=-1)
    N, n = q.shape
    out = np.zeros((N, n))
    for i in range(n):
        for k in range(i, n):
            for a in range(i, k + 1):
                out[:, i] += G * masses[k] * lengths[a] * np.cos(theta[:, a])
    return out


def christoffel(dM: np.ndarray) -> np.ndarray:
    """Christoffel symbols of the first kind, ``c[:, i, j, k]``.

    c_ijk = (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) / 2, so the Coriolis and
    centrifugal torques are sum_jk c_ijk qd_j qd_k.
    """
    return 0.5 * (dM + np.einsum("nikj->nijk", dM) - np.einsum("njki->nijk", dM))


def tip_mass_torques(
    q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, lengths: np.ndarray, masses: np.ndarray
) -> np.ndarray:
    """tau = M(q) qdd + sum_jk c_ijk(q) qd_j qd_k + G(q) [N·m], for ``(N, n)`` states."""
    M, dM = tip_mass_mass_matrix(q, lengths, masses)
    c = christoffel(dM)
    return (
        np.einsum("nij,nj->ni", M, qdd)
        + np.einsum("nijk,nj,nk->ni", c, qd, qd)
        + tip_mass_gravity(q, lengths, masses)
    )


def random_arm(rng: np.random.Generator, n: int) -> PlanarArm:
    """Random lengths in [0.2, 1.5] m and tip masses in [0.1, 3] kg."""
    return PlanarArm(
        lengths=tuple(rng.uniform(0.2, 1.5, n)),
        tip_masses=tuple(rng.uniform(0.1, 3.0, n)),
        efforts=(100.0,) * n,
    )


def random_states(rng: np.random.Generator, count: int, n: int) -> tuple[np.ndarray, ...]:
    """Random q [rad], qd [rad/s] and qdd [rad/s^2], each ``(count, n)``."""
    q = rng.uniform(-2 * np.pi, 2 * np.pi, (count, n))
    qd = rng.uniform(-4.0, 4.0, (count, n))
    qdd = rng.uniform(-10.0, 10.0, (count, n))
    return q, qd, qdd


# ---------------------------------------------------------------------------
# the reference checked against itself
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("n", [2, 3, 4])
def test_reference_derivatives_match_finite_differences(n):
    """The analytic dM/dq of the reference agrees with central differences of its own M."""
    rng = np.random.default_rng(100 + n)
    arm = random_arm(rng, n)
    L, m = np.array(arm.lengths), np.array(arm.tip_masses)
    q = rng.uniform(-np.pi, np.pi, (5, n))
    M, dM = tip_mass_mass_matrix(q, L, m)
    h = 1e-6
    for r in range(n):
        e = np.zeros(n)
        e[r] = h
        fd = (tip_mass_mass_matrix(q + e, L, m)[0] - tip_mass_mass_matrix(q - e, L, m)[0]) / (
            2 * h
        )
        np.testing.assert_allclose(dM[..., r], fd, atol=1e-7 * np.abs(M).max())
    # M is symmetric positive definite, and Mdot - 2C is skew (C_ij = sum_k c_ijk qd_k)
    np.testing.assert_allclose(M, np.swapaxes(M, 1, 2), atol=1e-14)
    assert np.all(np.linalg.eigvalsh(M) > 0)
    qd = rng.uniform(-3, 3, (5, n))
    Mdot = np.einsum("nijl,nl->nij", dM, qd)
    C = np.einsum("nijk,nk->nij", christoffel(dM), qd)
    S = Mdot - 2 * C
    np.testing.assert_allclose(S, -np.swapaxes(S, 1, 2), atol=1e-12 * np.abs(Mdot).max())
    assert np.abs(S).max() > 1e-3 * np.abs(Mdot).max()  # not skew by being zero
    # Lagrange's equations directly: d/dt(M qd) - dT/dq = Mdot qd - ½ qdᵀ (dM/dq_i) qd
    direct = np.einsum("nij,nj->ni", Mdot, qd) - 0.5 * np.einsum("njki,nj,nk->ni", dM, qd, qd)
    via_christoffel = np.einsum("nijk,nj,nk->ni", christoffel(dM), qd, qd)
    np.testing.assert_allclose(via_christoffel, direct, atol=1e-12 * np.abs(direct).max())


# ---------------------------------------------------------------------------
# planar arms: RNEA == closed form
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("n", [2, 3, 4])
@pytest.mark.parametrize("seed", [0, 1])
def test_rnea_matches_tip_mass_lagrangian(tmp_path, n, seed):
    rng = np.random.default_rng(1000 * n + seed)
    arm = random_arm(rng, n)
    robot = Robot.from_urdf(write_planar_arm(arm, tmp_path / f"arm{n}.urdf"))
    assert robot.nq == n and robot.planar
    L, m = np.array(arm.lengths), np.array(arm.tip_masses)
    q, qd, qdd = random_states(rng, 200, n)
    expected = tip_mass_torques(q, qd, qdd, L, m)
    scale = max(1.0, float(np.abs(expected).max()))

    # batched: Dynamics.torques over (N, n) arrays (rneaInParallel)
    tau = Dynamics(robot).torques(q, qd, qdd)
    assert tau.shape == (200, n)
    np.testing.assert_allclose(tau, expected, rtol=0, atol=1e-9 * scale)
    # also over a (2, N/2, n) batch: the shape comes back
    tau3 = Dynamics(robot).torques(
        q.reshape(2, 100, n), qd.reshape(2, 100, n), qdd.reshape(2, 100, n)
    )
    np.testing.assert_allclose(tau3.reshape(200, n), expected, rtol=0, atol=1e-9 * scale)

    # one state at a time: pinocchio.rnea, and each term on its own
    model = robot.model
    data = model.createData()
    M_ref, dM_ref = tip_mass_mass_matrix(q, L, m)
    G_ref = tip_mass_gravity(q, L, m)
    c_ref = np.einsum("nijk,nj,nk->ni", christoffel(dM_ref), qd, qd)
    for s in range(0, 200, 10):
        np.testing.assert_allclose(
            pin.rnea(model, data, q[s], qd[s], qdd[s]), expected[s], rtol=0, atol=1e-9 * scale
        )
        M = pin.crba(model, data, q[s])
        M = np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle
        np.testing.assert_allclose(M, M_ref[s], rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(
            pin.computeGeneralizedGravity(model, data, q[s]), G_ref[s], rtol=0, atol=1e-9 * scale
        )
        np.testing.assert_allclose(
            pin.nonLinearEffects(model, data, q[s], qd[s]) - G_ref[s],
            c_ref[s],
            rtol=0,
            atol=1e-9 * scale,
        )


def test_rnea_hand_computed_2r(tmp_path):
    """A 2R arm, L = (1, 0.5) m, m = (2, 1) kg (tip masses), g = 9.81 m/s^2.

    (a) q = (0, π/2), qd = (1, 0) rad/s, qdd = 0: link 1 along +x, link 2 straight
        up, the arm spinning rigidly at 1 rad/s.  m1 at (1, 0), m2 at (1, 0.5) m.
        Gravity: τ1 = g (m1·1 + m2·1) = 9.81 · 3 = 29.43 N·m (both masses at
        x = 1 m); τ2 = g m2 · 0 = 0 (m2 straight above joint 2).
        Centripetal: m2 accelerates by -ω² p2 = (-1, -0.5) m/s², force
        F = m2 a = (-1, -0.5) N; about joint 2, r = (0, 0.5) m,
        r × F = 0·(-0.5) - 0.5·(-1) = 0.5 N·m.  About the base, m1: (1, 0) × (-2, 0) = 0
        and m2: (1, 0.5) × (-1, -0.5) = -0.5 + 0.5 = 0.  So τ = (29.43, 0.5) N·m.
    (b) q = (0, 0), qd = 0, qdd = (1, 0) rad/s²: the arm stretched along +x.
        Gravity: τ1 = g (m1 L1 + m2 (L1 + L2)) = 9.81 · 3.5 = 34.335 N·m,
        τ2 = g m2 L2 = 4.905 N·m.  Inertia: the masses accelerate tangentially
        by qdd1 · r: τ1 += m1 L1² + m2 (L1 + L2)² = 2 + 2.25 = 4.25 N·m and
        τ2 += m2 L2 (L1 + L2) = 0.75 N·m.  So τ = (38.585, 5.655) N·m.
    """
    arm = PlanarArm(lengths=(1.0, 0.5), tip_masses=(2.0, 1.0), efforts=(100.0, 100.0))
    robot = Robot.from_urdf(write_planar_arm(arm, tmp_path / "hand2r.urdf"))
    q = np.array([[0.0, np.pi / 2], [0.0, 0.0]])
    qd = np.array([[1.0, 0.0], [0.0, 0.0]])
    qdd = np.array([[0.0, 0.0], [1.0, 0.0]])
    by_hand = np.array([[29.43, 0.5], [38.585, 5.655]])
    np.testing.assert_allclose(Dynamics(robot).torques(q, qd, qdd), by_hand, rtol=0, atol=1e-12)
    L, m = np.array(arm.lengths), np.array(arm.tip_masses)
    np.testing.assert_allclose(tip_mass_torques(q, qd, qdd, L, m), by_hand, rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------
# example-robot-data's double pendulum, with distributed inertia
# ---------------------------------------------------------------------------

ERD_SUBPATH = "double_pendulum_description/urdf/double_pendulum.urdf"


def double_pendulum_urdf() -> Path:
    """The installed example-robot-data's ``double_pendulum.urdf``.

    example-robot-data >= 4.4 ships only the robot files (the ``example_robot_data``
    Python loaders moved to the separate ``example-robot-data-loaders``); with
    the pip (cmeel) wheel they sit under ``cmeel.prefix/share/example-robot-data/robots``.
    Use the loaders' ``getModelPath`` when they are installed, else find the
    file in the installed distribution's own file list.
    """
    if importlib.util.find_spec("example_robot_data") is not None:
        import example_robot_data

        path = Path(example_robot_data.getModelPath(ERD_SUBPATH)) / ERD_SUBPATH
        if path.is_file():
            return path
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        pytest.fail("example-robot-data (a dependency in pyproject.toml) is not installed")
    for f in dist.files or []:
        if f.as_posix().endswith(ERD_SUBPATH):
            path = Path(str(dist.locate_file(f)))
            if path.is_file():
                return path
    pytest.fail(f"example-robot-data {dist.version} has no {ERD_SUBPATH}")


def _axis_in_joint_frame(model: pin.Model) -> np.ndarray:
    """Unit rotation axis of each 1-DoF joint in its own frame, ``(n, 3)``."""
    data = model.createData()
    q0 = pin.neutral(model)
    J = pin.computeJointJacobians(model, data, q0)
    return np.array([data.oMi[j].rotation.T @ J[3:, j - 1] for j in range(1, model.njoints)])


def planar_double_pendulum(model: pin.Model) -> dict[str, float]:
    """Read a planar double pendulum's parameters from its Pinocchio model.

    Checks that the model is two revolute joints in series whose axes are
    parallel (possibly opposite); then every vector is split into its part
    along the common axis a (which changes no torque about a) and its part in
    the plane through the joints perpendicular to a, with basis (u, w),
    u × w = a, so that a positive rotation about a turns u towards w.  Angles
    are measured in (u, w) at q = 0.

    Returns:
        ``m1, m2`` [kg]; ``c1, c2`` in-plane distances of the COMs from their
        joints [m]; ``alpha1, alpha2`` their angles at q = 0 [rad]; ``I1, I2``
        rotational inertias about the axis through each COM [kg m^2];
        ``L1, phi1`` in-plane distance from joint 1 to joint 2 and its angle
        [m, rad]; ``gu, gw`` gravity in (u, w) [m/s^2]; ``s1, s2`` +1 or -1,
        each joint axis along or against a; ``axial_*`` the parts along a [m].
    """
    assert model.nq == 2 and model.nv == 2 and model.njoints == 3, "two 1-DoF joints"
    for j in (1, 2):
        assert model.joints[j].shortname().startswith("JointModelR"), model.joints[j].shortname()
    assert list(model.parents) == [0, 0, 1], "joints in series"
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    axes = _axis_in_joint_frame(model)
    world_axes = [data.oMi[j].rotation @ axes[j - 1] for j in (1, 2)]
    a = world_axes[0]
    s = [float(np.sign(a @ wa)) for wa in world_axes]
    for wa in world_axes:
        assert abs(abs(a @ wa) - 1.0) < 1e-12, "joint axes not parallel: not planar"
    # in-plane basis: u from the world axis least aligned with a, w = a × u
    e = np.eye(3)[int(np.argmin(np.abs(a)))]
    u = e - (e @ a) * a
    u /= np.linalg.norm(u)
    w = np.cross(a, u)

    def plane(j: int, v: np.ndarray) -> tuple[float, float, float]:
        """(radius, angle, axial part) of vector v given in joint j's frame at q = 0."""
        R = data.oMi[j].rotation
        vu, vw, va = (R.T @ u) @ v, (R.T @ w) @ v, (R.T @ a) @ v
        return float(np.hypot(vu, vw)), float(np.arctan2(vw, vu)), float(va)

    L1, phi1, axial_joint2 = plane(1, model.jointPlacements[2].translation)
    out = {"L1": L1, "phi1": phi1, "s1": s[0], "s2": s[1], "axial_joint2": axial_joint2}
    for j in (1, 2):
        Y = model.inertias[j]
        c, alpha, axial = plane(j, Y.lever)
        a_j = data.oMi[j].rotation.T @ a
        out |= {
            f"m{j}": float(Y.mass),
            f"c{j}": c,
            f"alpha{j}": alpha,
            f"axial_com{j}": axial,
            f"I{j}": float(a_j @ Y.inertia @ a_j),  # about a, through the COM
        }
    g = np.asarray(model.gravity.linear)
    out |= {"gu": float(g @ u), "gw": float(g @ w), "ga": float(g @ a)}
    return out


def double_pendulum_torques(
    p: dict[str, float], q: np.ndarray, qd: np.ndarray, qdd: np.ndarray
) -> np.ndarray:
    """Closed-form inverse dynamics of a planar double pendulum of two rigid bodies [N·m].

    In-plane angles θ1 = s1 q1, θ2 = s2 q2 (θ2 relative to body 1); e(φ) =
    (cos φ, sin φ), e'(φ) = (-sin φ, cos φ) in (u, w).  Positions:

        COM1:    c1 e(θ1 + α1)
        joint 2: L1 e(θ1 + φ1)
        COM2:    L1 e(θ1 + φ1) + c2 e(θ1 + θ2 + α2)

    T = ½ m1 c1² θ̇1² + ½ I1 θ̇1² + ½ m2 |v2|² + ½ I2 (θ̇1 + θ̇2)², with
    |v2|² = L1² θ̇1² + c2² (θ̇1 + θ̇2)² + 2 L1 c2 θ̇1 (θ̇1 + θ̇2) cos(θ2 + δ),
    δ = α2 - φ1 (the COM of body 2 off the line through the joints).  So

        M11 = I1 + m1 c1² + I2 + m2 (L1² + c2² + 2 L1 c2 cos(θ2 + δ))
        M12 = I2 + m2 (c2² + L1 c2 cos(θ2 + δ)),   M22 = I2 + m2 c2²
        h   = m2 L1 c2 sin(θ2 + δ)
        τθ1 = M11 θ̈1 + M12 θ̈2 - h (2 θ̇1 θ̇2 + θ̇2²) + G1
        τθ2 = M12 θ̈1 + M22 θ̈2 + h θ̇1² + G2

    with V = -Σ m g·p, g = (gu, gw) in the plane:
        G1 = -g · (m1 c1 e'(θ1 + α1) + m2 L1 e'(θ1 + φ1) + m2 c2 e'(θ1 + θ2 + α2)),
        G2 = -g · m2 c2 e'(θ1 + θ2 + α2).
    The joint torques are τ_qi = s_i τθi.  Products of inertia and the parts of
    the vectors along the axis change no torque about the axis (for ω ∥ a,
    a · (ω × I ω) = 0), so they do not appear.
    """
    s1, s2 = p["s1"], p["s2"]
    t1, t2 = s1 * q[:, 0], s2 * q[:, 1]
    v1, v2 = s1 * qd[:, 0], s2 * qd[:, 1]
    a1, a2 = s1 * qdd[:, 0], s2 * qdd[:, 1]
    m1, m2, c1, c2, I1, I2, L1 = (p[k] for k in ("m1", "m2", "c1", "c2", "I1", "I2", "L1"))
    delta = p["alpha2"] - p["phi1"]
    cos2, sin2 = np.cos(t2 + delta), np.sin(t2 + delta)
    M11 = I1 + m1 * c1**2 + I2 + m2 * (L1**2 + c2**2 + 2 * L1 * c2 * cos2)
    M12 = I2 + m2 * (c2**2 + L1 * c2 * cos2)
    M22 = I2 + m2 * c2**2
    h = m2 * L1 * c2 * sin2

    def g_dot_eprime(phi: np.ndarray) -> np.ndarray:
        return p["gu"] * -np.sin(phi) + p["gw"] * np.cos(phi)

    G2 = -m2 * c2 * g_dot_eprime(t1 + t2 + p["alpha2"])
    G1 = -m1 * c1 * g_dot_eprime(t1 + p["alpha1"]) - m2 * L1 * g_dot_eprime(t1 + p["phi1"]) + G2
    tau1 = M11 * a1 + M12 * a2 - h * (2 * v1 * v2 + v2**2) + G1
    tau2 = M12 * a1 + M22 * a2 + h * v1**2 + G2
    return np.stack([s1 * tau1, s2 * tau2], axis=-1)


def test_double_pendulum_rnea_matches_closed_form():
    """example-robot-data's double_pendulum.urdf: RNEA against the closed form above.

    What the URDF holds (example-robot-data 6.0.0, a SolidWorks export), as
    read back from Pinocchio and checked below:

    * both joints revolute about +X (not the planner's -Y): the pendulum
      swings in the model's Y-Z plane; with u = Y, w = Z (u × w = X) a
      positive angle turns +Y towards +Z.  Gravity (0, 0, -9.81) lies in that
      plane (no component along the axis), along -w.
    * joint 1 at (0.0060872, 0, 0.035) m in base_link; joint 2 at
      (0.023, 0, 0.1) m in link1: L1 = 0.1 m in the plane, along +Z (so
      q = 0 is the upright, inverted pendulum; φ1 = π/2), plus 0.023 m along
      the axis, which changes no torque about it.
    * link1: m = 0.26703 kg, COM (0.0086107, 2.1727e-6, 0.036012) m, i.e.
      c1 = 0.036 m nearly along the link, 2.2 µm off it (included as the angle
      α1 ≈ π/2 - 6.0e-5 rad), 8.6 mm along the axis; Ixx = 4.0827e-4 kg m².
    * link2: m = 0.33238 kg, COM (-0.0050107, 1.9371e-10, 0.10088) m: c2 ≈
      0.101 m, α2 ≈ π/2 - 1.9e-9 rad; Ixx = 1.1753e-3 kg m².
    * products of inertia (link1 ixz = 1.8738e-5 kg m², ...) couple the axis
      with the others: they load the bearings, not the joint torque about X,
      and so have no place in the closed form.
    * the limits are all zero (lower = upper = effort = velocity = 0; the
      model is not a planner :class:`~planner.model.robot.Robot`, which needs
      positive effort limits, so it is loaded with Pinocchio directly), and
      each joint has viscous damping 0.05 N·m·s/rad, which ``pinocchio.rnea``
      does not apply (it returns M qdd + C qd + G only): neither does the
      closed form.  Armature: none.
    """
    path = double_pendulum_urdf()
    model = pin.buildModelFromUrdf(str(path))
    p = planar_double_pendulum(model)

    # what the docstring says the URDF holds
    np.testing.assert_allclose(_axis_in_joint_frame(model), [[1, 0, 0], [1, 0, 0]], atol=1e-12)
    assert p["s1"] == p["s2"] == 1.0
    np.testing.assert_allclose([p["gu"], p["gw"], p["ga"]], [0.0, -9.81, 0.0], atol=1e-12)
    np.testing.assert_allclose([p["L1"], p["phi1"], p["axial_joint2"]], [0.1, np.pi / 2, 0.023])
    np.testing.assert_allclose([p["m1"], p["m2"]], [0.26703, 0.33238])
    np.testing.assert_allclose([p["I1"], p["I2"]], [0.00040827, 0.0011753])
    np.testing.assert_allclose([p["c1"], p["c2"]], [np.hypot(2.1727e-6, 0.036012), 0.10088])
    np.testing.assert_allclose(p["alpha1"], np.arctan2(0.036012, 2.1727e-6), rtol=1e-12)
    assert 5e-5 < np.pi / 2 - p["alpha1"] < 7e-5  # COM1 off the link line: kept, not dropped
    np.testing.assert_allclose([p["axial_com1"], p["axial_com2"]], [0.0086107, -0.0050107])
    assert abs(model.inertias[1].inertia[0, 2]) > 1e-5  # a product of inertia with the axis
    np.testing.assert_allclose(model.damping, [0.05, 0.05])
    np.testing.assert_allclose(model.armature, [0.0, 0.0])
    np.testing.assert_allclose(model.effortLimit, [0.0, 0.0])

    rng = np.random.default_rng(7)
    N = 300
    q = rng.uniform(-2 * np.pi, 2 * np.pi, (N, 2))
    qd = rng.uniform(-10.0, 10.0, (N, 2))
    qdd = rng.uniform(-50.0, 50.0, (N, 2))
    expected = double_pendulum_torques(p, q, qd, qdd)
    scale = max(1.0, float(np.abs(expected).max()))
    data = model.createData()
    tau = np.array([pin.rnea(model, data, q[s], qd[s], qdd[s]) for s in range(N)])
    np.testing.assert_allclose(tau, expected, rtol=0, atol=1e-9 * scale)
    # the torques are not all gravity: inertia and velocity terms are exercised
    gravity_only = double_pendulum_torques(p, q, 0 * qd, 0 * qdd)
    assert np.abs(tau - gravity_only).max() > np.abs(gravity_only).max()

    # each term on its own, against crba and the generalized gravity
    for s in range(0, N, 15):
        M = pin.crba(model, data, q[s])
        M = np.triu(M) + np.triu(M, 1).T
        M_ref = np.stack(
            [
                double_pendulum_torques(p, q[s : s + 1], 0 * qd[:1], np.eye(2)[k : k + 1])[0]
                - double_pendulum_torques(p, q[s : s + 1], 0 * qd[:1], 0 * qdd[:1])[0]
                for k in range(2)
            ],
            axis=1,
        )
        np.testing.assert_allclose(M, M_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(
            pin.computeGeneralizedGravity(model, data, q[s]),
            double_pendulum_torques(p, q[s : s + 1], 0 * qd[:1], 0 * qdd[:1])[0],
            rtol=0,
            atol=1e-12,
        )


def test_double_pendulum_at_rest_by_hand():
    """Gravity torque of the double pendulum held horizontal, from the URDF's numbers.

    At q = (π/2, 0) both links point along -Y (+X rotation by π/2 takes +Z to -Y),
    horizontal.  Each COM's lever arm about joint 1 is its horizontal (Y)
    distance, with the COMs' tiny Y offsets (2.17e-6 m, 1.9e-10 m) rotated into
    the vertical: lever1 = 0.036012, lever2 = 0.1 + 0.10088 m.  Holding the
    masses up against -Z takes a torque pointing -X about a horizontal lever
    along -Y: r × F = (0, -r, 0) × (0, 0, m g) = (-r m g, 0, 0), so
        τ1 = -g (0.26703 · 0.036012 + 0.33238 · 0.20088) = -0.74936... N·m,
        τ2 = -g · 0.33238 · 0.10088 = -0.32894... N·m.
    (The vertical offsets 2.17e-6 and 1.9e-10 m now lie along gravity and add
    nothing.)
    """
    model = pin.buildModelFromUrdf(str(double_pendulum_urdf()))
    tau = pin.rnea(model, model.createData(), np.array([np.pi / 2, 0.0]), np.zeros(2), np.zeros(2))
    by_hand = [-G * (0.26703 * 0.036012 + 0.33238 * 0.20088), -G * 0.33238 * 0.10088]
    np.testing.assert_allclose(tau, by_hand, rtol=0, atol=1e-12)
