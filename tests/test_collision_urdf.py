"""CollisionModel with URDF <collision> geometry: Coal distances against hand-computed
planar distances, the default capsules unchanged, analytic_capsules, link_reach bounds."""

from __future__ import annotations

from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import pytest
from conftest import ref_clearances

from planner.exceptions import ModelError
from planner.model.certification import chain_reach
from planner.model.collision import GJK_TOLERANCE, CollisionModel
from planner.model.kinematics import point_positions_xy
from planner.model.robot import Robot
from planner.task.scenario import Obstacle

HALF_PI = "1.5707963267948966"
INERTIA = '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>'
LIMIT = '<limit lower="-6.3" upper="6.3" effort="10" velocity="2"/>'


def arm_urdf(
    lengths: tuple[float, ...],
    collisions: dict[str, str] | None = None,
    axes: dict[int, str] | None = None,
) -> str:
    """A planar arm (joint ``j{i}`` moves link ``l{i}`` of length ``lengths[i-1]``), with
    ``collisions[link]`` XML inside each named link (``base``, ``l1``.., ``tool``)."""
    collisions = collisions or {}
    axes = axes or {}
    parts = ['<robot name="arm">', f'<link name="base">{collisions.get("base", "")}</link>']
    parent, xyz = "base", "0 0 0"
    for i, length in enumerate(lengths):
        name = f"l{i + 1}"
        axis = axes.get(i, "0 -1 0")
        parts.append(
            f'<joint name="j{i + 1}" type="revolute"><parent link="{parent}"/>'
            f'<child link="{name}"/><origin xyz="{xyz}"/><axis xyz="{axis}"/>{LIMIT}</joint>'
        )
        parts.append(
            f'<link name="{name}"><inertial><origin xyz="{length} 0 0"/><mass value="1"/>'
            f"{INERTIA}</inertial>{collisions.get(name, '')}</link>"
        )
        parent, xyz = name, f"{length} 0 0"
    parts.append(
        f'<joint name="tool_joint" type="fixed"><parent link="{parent}"/><child link="tool"/>'
        f'<origin xyz="{xyz}"/></joint><link name="tool">{collisions.get("tool", "")}</link>'
    )
    parts.append("</robot>")
    return "\n".join(parts)


def box(size: str, xyz: str, rpy: str = "0 0 0") -> str:
    return (
        f'<collision><origin xyz="{xyz}" rpy="{rpy}"/>'
        f'<geometry><box size="{size}"/></geometry></collision>'
    )


def cylinder_along_x(radius: float, length: float, x0: float = 0.0) -> str:
    """A cylinder along the link's +X axis from x0 to x0 + length."""
    return (
        f'<collision><origin xyz="{x0 + length / 2} 0 0" rpy="0 {HALF_PI} 0"/>'
        f'<geometry><cylinder radius="{radius}" length="{length}"/></geometry></collision>'
    )


def sphere(radius: float, xyz: str) -> str:
    return (
        f'<collision><origin xyz="{xyz}"/><geometry><sphere radius="{radius}"/></geometry>'
        "</collision>"
    )


def load(tmp_path: Path, text: str, name: str = "arm.urdf") -> Robot:
    path = tmp_path / name
    path.write_text(text)
    return Robot.from_urdf(path, "tool")


# --- hand-computed distances in the paper plane -------------------------------------------
#
# Every link lies in the plane and every obstacle is a cylinder across it, deeper than any
# link is thick, so the 3D distance is the plane distance between the obstacle's circle
# and the link geometry's projection on the plane: a box (length a along the link, height
# c across it in the plane) projects to an a x c rectangle, a cylinder along the link to a
# (length x diameter) rectangle (flat ends, unlike a capsule), a sphere to a disc.


def frames_xy(q: np.ndarray, lengths: tuple[float, ...]) -> list[tuple[np.ndarray, float]]:
    """Origin and absolute angle of each link's joint frame in the paper plane."""
    out, o, phi = [], np.zeros(2), 0.0
    for qi, length in zip(q, lengths, strict=True):
        phi += qi
        out.append((o.copy(), phi))
        o = o + length * np.array([np.cos(phi), np.sin(phi)])
    return out


def rect_circle(o, phi, x0, x1, half_width, center, radius) -> float:
    """Distance from a circle to the rectangle [x0, x1] x [-h, h] of the frame (o, phi)."""
    u = np.array([np.cos(phi), np.sin(phi)])
    n = np.array([-np.sin(phi), np.cos(phi)])
    rel = np.asarray(center) - o
    a, b = rel @ u, rel @ n
    da = max(x0 - a, 0.0, a - x1)
    db = max(abs(b) - half_width, 0.0)
    return float(np.hypot(da, db)) - radius


def disc_circle(o, phi, x, r, center, radius) -> float:
    p = o + x * np.array([np.cos(phi), np.sin(phi)])
    return float(np.hypot(*(np.asarray(center) - p))) - r - radius


def segment_circle(o, phi, length, r, center, radius) -> float:
    return rect_circle(o, phi, 0.0, length, 0.0, center, radius) - r


LENGTHS = (1.0, 0.8)
# link 1: a 1.0 x 0.1 x 0.3 box along it (0.3 across, in the plane); link 2: a cylinder
# of radius 0.1 along it, from its joint to the tip
BOX_CYL = {"l1": box("1.0 0.1 0.3", "0.5 0 0"), "l2": cylinder_along_x(0.1, 0.8)}


def box_cyl_ref(q: np.ndarray, obstacles) -> np.ndarray:
    (o1, p1), (o2, p2) = frames_xy(q, LENGTHS)
    return np.array(
        [
            [
                rect_circle(o1, p1, 0.0, 1.0, 0.15, ob.center, ob.radius),
                rect_circle(o2, p2, 0.0, 0.8, 0.1, ob.center, ob.radius),
            ]
            for ob in obstacles
        ]
    ).T


@pytest.fixture
def box_cyl_robot(tmp_path):
    return load(tmp_path, arm_urdf(LENGTHS, BOX_CYL))


def test_box_at_a_known_angle(box_cyl_robot):
    """Link 1 at 0.6 rad; an obstacle 0.2 m off the middle of the box's long side, one
    0.2 m off its far corner (diagonally), one off the cylinder's flat end."""
    q = np.array([0.6, 0.0])
    u = np.array([np.cos(0.6), np.sin(0.6)])
    n = np.array([-np.sin(0.6), np.cos(0.6)])
    side = 0.5 * u + (0.15 + 0.2 + 0.1) * n
    corner = 1.0 * u - 0.15 * n + (0.2 + 0.1) * (u - n) / np.sqrt(2)
    # cylinder: link 2 from u to 1.8 u; 0.1 past its end, 0.15 across: the flat end
    # gives hypot(0.1, 0.05) - 0.05, a capsule of radius 0.1 would give 0.0303
    end = 1.9 * u + 0.15 * n
    obstacles = [
        Obstacle(tuple(side), 0.1),
        Obstacle(tuple(corner), 0.1),
        Obstacle(tuple(end), 0.05),
    ]
    cm = CollisionModel(box_cyl_robot, obstacles, 0.05, num_threads=1)
    d = cm.distances(q)
    assert d.shape == (2, 3)
    np.testing.assert_allclose(d[0, 0], 0.2, atol=1e-7)
    np.testing.assert_allclose(d[0, 1], 0.2, atol=1e-7)
    np.testing.assert_allclose(d[1, 2], np.hypot(0.1, 0.05) - 0.05, atol=1e-7)
    np.testing.assert_allclose(d, box_cyl_ref(q, obstacles), atol=1e-7)


def test_random_configurations_match_hand_distances(box_cyl_robot):
    rng = np.random.default_rng(0)
    obstacles = [
        Obstacle((1.0, 0.8), 0.2),
        Obstacle((-0.6, 1.1), 0.3),
        Obstacle((0.4, -1.2), 0.15),
    ]
    cm = CollisionModel(box_cyl_robot, obstacles, 0.05, num_threads=1)
    q = rng.uniform(-np.pi, np.pi, (300, 2))
    d = cm.distances(q)
    ref = np.array([box_cyl_ref(qs, obstacles) for qs in q])
    assert d.shape == (300, 2, 3)
    sep = ref > 1e-6
    assert sep.any() and (~sep).any()
    np.testing.assert_allclose(d[sep], ref[sep], atol=1e-6)
    assert np.all(d[ref < -1e-6] < 0)


def test_collides_agrees_with_hand_sign_and_broad_phase(box_cyl_robot):
    rng = np.random.default_rng(1)
    obstacles = [Obstacle((1.0, 0.8), 0.2), Obstacle((-0.6, 1.1), 0.3)]
    cm = CollisionModel(box_cyl_robot, obstacles, 0.05, num_threads=2)
    q = rng.uniform(-np.pi, np.pi, (2000, 2))
    ref = np.array([box_cyl_ref(qs, obstacles) for qs in q]).reshape(len(q), -1)
    clear = np.abs(ref).min(axis=1) > 1e-6
    expected = (ref < 0).any(axis=1)
    assert expected[clear].any() and (~expected[clear]).any()
    pts = point_positions_xy(box_cyl_robot, q)
    np.testing.assert_array_equal(cm.collides(q)[clear], expected[clear])
    np.testing.assert_array_equal(cm.collides(q, pts), cm.collides(q))


def test_broad_phase_keeps_a_contact_with_a_wide_box(box_cyl_robot):
    """The box's side is 0.15 m from the link's axis: an obstacle touching it lies farther
    than link_radius (0.05) from the segment, and must not be discarded."""
    q = np.array([0.0, 0.0])
    ob = Obstacle((0.5, 0.15 + 0.1 - 0.01), 0.1)  # 0.01 m into the box's side
    cm = CollisionModel(box_cyl_robot, [ob], 0.05, num_threads=1)
    pts = point_positions_xy(box_cyl_robot, q[None])
    assert cm.distances(q)[0, 0] < 0
    assert cm.broad_phase(pts)[0]
    assert cm.collides(q[None], pts)[0]


def test_several_geometries_on_a_link_give_their_minimum(tmp_path):
    """Link 1: the box and a sphere of radius 0.2 at its tip; the distance is the least."""
    cols = {"l1": box("1.0 0.1 0.3", "0.5 0 0") + sphere(0.2, "1.0 0 0")}
    robot = load(tmp_path, arm_urdf(LENGTHS, cols))
    obstacles = [Obstacle((1.2, 0.5), 0.1), Obstacle((0.5, 0.5), 0.1)]
    cm = CollisionModel(robot, obstacles, 0.05, num_threads=1)
    assert [len(g) for g in cm.link_geometries] == [2, 1]
    assert cm.pair_index.shape == (2, 2)
    rng = np.random.default_rng(2)
    for q in rng.uniform(-np.pi, np.pi, (50, 2)):
        (o1, p1), (o2, p2) = frames_xy(q, LENGTHS)
        ref = np.array(
            [
                [
                    min(
                        rect_circle(o1, p1, 0, 1.0, 0.15, ob.center, ob.radius),
                        disc_circle(o1, p1, 1.0, 0.2, ob.center, ob.radius),
                    ),
                    segment_circle(o2, p2, 0.8, 0.05, ob.center, ob.radius),
                ]
                for ob in obstacles
            ]
        ).T
        d = cm.distances(q)
        sep = ref > 1e-6
        np.testing.assert_allclose(d[sep], ref[sep], atol=1e-6)
    # where the sphere is nearer than the box, the distance is the sphere's
    q = np.zeros(2)
    d = cm.distances(q)
    np.testing.assert_allclose(d[0, 0], np.hypot(0.2, 0.5) - 0.3, atol=1e-7)


def test_links_without_collision_fall_back_to_the_capsule(tmp_path):
    robot = load(tmp_path, arm_urdf(LENGTHS, {"l1": BOX_CYL["l1"]}))
    obstacles = [Obstacle((1.0, 0.8), 0.2), Obstacle((1.5, -0.4), 0.1)]
    cm = CollisionModel(robot, obstacles, 0.07, num_threads=1)
    assert cm.urdf_links == (True, False)
    gm = cm.geometry_model
    obj = gm.geometryObjects[cm.link_geometries[1][0]]
    assert isinstance(obj.geometry, coal.Capsule) and obj.geometry.radius == 0.07
    for q in np.random.default_rng(3).uniform(-np.pi, np.pi, (50, 2)):
        (o1, p1), (o2, p2) = frames_xy(q, LENGTHS)
        ref = np.array(
            [
                [
                    rect_circle(o1, p1, 0, 1.0, 0.15, ob.center, ob.radius),
                    segment_circle(o2, p2, 0.8, 0.07, ob.center, ob.radius),
                ]
                for ob in obstacles
            ]
        ).T
        sep = ref > 1e-6
        np.testing.assert_allclose(cm.distances(q)[sep], ref[sep], atol=1e-6)


def test_geometry_layout_and_maps(tmp_path):
    """Fixed child links' geometry moves with their joint; the base's is ignored."""
    cols = {
        "base": box("0.3 0.3 0.1", "0 0 -0.05"),
        "l1": box("1.0 0.1 0.3", "0.5 0 0") + sphere(0.2, "1.0 0 0"),
        "tool": sphere(0.05, "0 0 0"),
    }
    robot = load(tmp_path, arm_urdf(LENGTHS, cols))
    cm = CollisionModel(robot, [Obstacle((2.0, 2.0), 0.1), Obstacle((-2.0, 2.0), 0.1)], 0.05)
    gm = cm.geometry_model
    names = [o.name for o in gm.geometryObjects]
    assert names == ["link1", "link1_2", "link2", "obstacle1", "obstacle2"]
    assert cm.link_geometries == ((0, 1), (2,))
    assert cm.geometry_link == {0: 0, 1: 0, 2: 1}
    assert [gm.geometryObjects[g].parentJoint for g in (0, 1, 2)] == [1, 1, 2]
    # the tool sphere sits at the tip of link 2 in joint 2's frame
    np.testing.assert_allclose(gm.geometryObjects[2].placement.translation, [0.8, 0, 0])
    n_pairs = len(gm.collisionPairs)
    assert n_pairs == 3 * 2
    assert len(cm.pair_link) == len(cm.pair_obstacle) == n_pairs
    for p, pair in enumerate(gm.collisionPairs):
        assert pair.first in cm.link_geometries[cm.pair_link[p]]
        assert names[pair.second] == f"obstacle{cm.pair_obstacle[p] + 1}"
    for i in range(2):
        for k in range(2):
            first = cm.pair_index[i, k]
            assert cm.pair_link[first] == i and cm.pair_obstacle[first] == k
    assert cm.distances(np.zeros((4, 5, 2))).shape == (4, 5, 2, 2)


def test_every_geometry_data_is_configured(box_cyl_robot):
    cm = CollisionModel(box_cyl_robot, [Obstacle((2.0, 2.0), 0.1)], 0.05, num_threads=2)
    datas = [cm._gdata] + [cm._pool.getGeometryData(i) for i in range(cm._pool.size())]
    for gd in datas:
        for req in [*gd.collisionRequests, *gd.distanceRequests]:
            assert req.gjk_tolerance == GJK_TOLERANCE
        assert all(req.enable_contact for req in gd.collisionRequests)


def test_capsule_element_is_refused_by_name(tmp_path):
    """urdfdom drops a <collision> holding a <capsule> (and loads the rest)."""
    cap = '<collision><geometry><capsule radius="0.05" length="0.8"/></geometry></collision>'
    robot = load(tmp_path, arm_urdf(LENGTHS, {"l1": BOX_CYL["l1"], "l2": cap}))
    with pytest.raises(ModelError, match=r"link 'l2' has a <collision> with a <capsule>"):
        CollisionModel(robot, [], 0.05)


def test_missing_mesh_is_a_model_error(tmp_path):
    mesh = '<collision><geometry><mesh filename="nope.stl"/></geometry></collision>'
    robot = load(tmp_path, arm_urdf(LENGTHS, {"l1": mesh}))
    with pytest.raises(ModelError, match="cannot load its <collision> geometry"):
        CollisionModel(robot, [], 0.05)


# --- the default geometry, analytic_capsules ------------------------------------------------


@pytest.mark.parametrize("link_radius", [0.0, 0.05, 0.15])
def test_default_capsules_are_unchanged(robot, paper_scenario, link_radius):
    """No <collision> in the paper's URDF: one capsule per link, placed as before."""
    cm = CollisionModel(robot, paper_scenario.obstacles, link_radius, num_threads=1)
    gm = cm.geometry_model
    z = np.array([0.0, 0.0, 1.0])
    assert cm.urdf_links == (False, False, False)
    for i in range(robot.nq):
        seg = robot.segments[i]
        obj = gm.geometryObjects[gm.getGeometryId(f"link{i + 1}")]
        assert cm.link_geometries[i] == (i,)
        assert obj.parentJoint == i + 1
        rot = np.array(pin.Quaternion.FromTwoVectors(z, seg / np.linalg.norm(seg)).matrix())
        np.testing.assert_array_equal(obj.placement.rotation, rot)
        np.testing.assert_array_equal(obj.placement.translation, 0.5 * seg)
        assert isinstance(obj.geometry, coal.Capsule)
        assert obj.geometry.radius == link_radius
        assert obj.geometry.halfLength == 0.5 * float(np.linalg.norm(seg))
    n, k = cm.pair_index.shape
    np.testing.assert_array_equal(cm.pair_index, np.arange(n * k).reshape(n, k))
    q = np.random.default_rng(4).uniform(-np.pi, np.pi, (200, 3))
    np.testing.assert_allclose(
        cm.distances(q), ref_clearances(q, paper_scenario.obstacles, link_radius), atol=1e-5
    )
    assert cm.analytic_capsules == link_radius
    np.testing.assert_array_equal(cm.link_reach(), chain_reach(robot.segments))


def test_analytic_capsules_is_none_for_urdf_shapes(tmp_path):
    boxes = load(tmp_path, arm_urdf(LENGTHS, BOX_CYL), "a.urdf")
    assert CollisionModel(boxes, [], 0.05).analytic_capsules is None
    # cylinders exactly along every segment: still not capsules (flat ends)
    cyl = {"l1": cylinder_along_x(0.05, 1.0), "l2": cylinder_along_x(0.05, 0.8)}
    cylinders = load(tmp_path, arm_urdf(LENGTHS, cyl), "b.urdf")
    assert CollisionModel(cylinders, [], 0.05).analytic_capsules is None
    mixed = load(tmp_path, arm_urdf(LENGTHS, {"l2": cyl["l2"]}), "c.urdf")
    assert CollisionModel(mixed, [], 0.05).analytic_capsules is None


# --- link_reach ---------------------------------------------------------------------------


def sample_surface(shape, rng: np.random.Generator, m: int) -> tuple[np.ndarray, np.ndarray]:
    """``m`` points on the surface of a Coal box, cylinder, capsule or sphere (local frame),
    and points of its core (the shape less its swept radius)."""
    if isinstance(shape, coal.Box):
        h = np.asarray(shape.halfSide)
        p = rng.uniform(-h, h, (m, 3))
        axis = rng.integers(0, 3, m)
        p[np.arange(m), axis] = np.where(rng.random(m) < 0.5, -1, 1) * h[axis]
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        return np.vstack([p, corners * h]), np.vstack([p, corners * h])
    if isinstance(shape, coal.Sphere):
        v = rng.normal(size=(m, 3))
        return shape.radius * v / np.linalg.norm(v, axis=1, keepdims=True), np.zeros((1, 3))
    r, hl = shape.radius, shape.halfLength
    a = rng.uniform(0, 2 * np.pi, m)
    z = rng.uniform(-hl, hl, m)
    rim = np.stack([r * np.cos(a), r * np.sin(a), np.where(rng.random(m) < 0.5, -hl, hl)], 1)
    side = np.stack([r * np.cos(a), r * np.sin(a), z], axis=1)
    if isinstance(shape, coal.Cylinder):
        pts = np.vstack([side, rim])
        return pts, pts
    v = rng.normal(size=(m, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    caps = r * v + np.where(v[:, 2:] > 0, hl, -hl) * np.array([0, 0, 1.0])
    core = np.stack([np.zeros(m), np.zeros(m), z], axis=1)
    return np.vstack([side, caps]), core


def axis_distances(robot: Robot, data: pin.Data, points: np.ndarray) -> np.ndarray:
    """``(n, m)`` distance of each world point from each joint's axis line."""
    out = np.empty((robot.nq, len(points)))
    for i in range(robot.nq):
        M = data.oMi[i + 1]
        a = M.rotation @ robot.axes[i]
        rel = points - M.translation
        out[i] = np.linalg.norm(rel - np.outer(rel @ a, a), axis=1)
    return out


WIDE = {
    "l1": box("1.0 0.1 0.6", "0.5 0 0") + sphere(0.25, "0.2 0 0.2"),
    "l2": cylinder_along_x(0.2, 0.9, x0=-0.1),
    "l3": box("0.4 0.4 0.8", "0.6 0.1 0", rpy="0.3 0.2 0.1"),
}


@pytest.mark.parametrize(
    ("cols", "axes"),
    [
        (WIDE, {}),
        (WIDE, {1: "0 0 1", 2: "1 0 0"}),  # not planar: bounds hold in 3D too
        ({}, {}),  # default capsules
    ],
)
def test_link_reach_bounds_every_point(tmp_path, cols, axes):
    lengths = (1.0, 0.8, 0.6)
    robot = load(tmp_path, arm_urdf(lengths, cols, axes))
    cm = CollisionModel(robot, [], 0.1)
    rho_core = cm.link_reach()
    rho_surface = cm.link_reach(surface=True)
    assert np.all(rho_surface >= rho_core)
    np.testing.assert_array_equal(np.tril(rho_core, -1), 0)
    gm, model = cm.geometry_model, robot.model
    data, gdata = model.createData(), pin.GeometryData(gm)
    rng = np.random.default_rng(5)
    worst = np.zeros((3, 3))
    naive_exceeded = False
    chain = chain_reach(robot.segments)
    for q in rng.uniform(-np.pi, np.pi, (20, 3)):
        pin.forwardKinematics(model, data, q)
        pin.updateGeometryPlacements(model, data, gm, gdata)
        for k, ids in enumerate(cm.link_geometries):
            for g in ids:
                surface, core = sample_surface(gm.geometryObjects[g].geometry, rng, 400)
                M = gdata.oMg[g]
                for pts, rho in ((surface, rho_surface), (core, rho_core)):
                    world = pts @ M.rotation.T + M.translation
                    d = axis_distances(robot, data, world).max(axis=1)
                    assert np.all(d[: k + 1] <= rho[: k + 1, k] + 1e-12), (k, g, d, rho[:, k])
                    naive_exceeded |= bool(np.any(d[: k + 1] > chain[: k + 1, k] + 1e-9))
                world = surface @ M.rotation.T + M.translation
                d = axis_distances(robot, data, world).max(axis=1)
                worst[:, k] = np.maximum(worst[:, k], d)
    # the diagonal is nearly attained (the bound is not loose), and for the wide
    # geometries the chain lengths alone would not bound them
    if cols and not axes:
        assert np.all(np.diag(worst) > 0.9 * np.diag(rho_surface))
        assert naive_exceeded
    if not cols:
        np.testing.assert_array_equal(rho_core, chain)
        np.testing.assert_allclose(rho_surface - rho_core, 0.1 * np.triu(np.ones((3, 3))))


@pytest.mark.parametrize("cols", [WIDE, {}])
def test_link_reach_bounds_how_fast_distances_change(tmp_path, cols):
    """What the certificate needs: along a straight joint-space step dq, each link's Coal
    distance to an obstacle changes by at most sum_i rho[i, k] |dq_i| (for the default
    capsules with rho = chain_reach, the capsule radius not counted)."""
    lengths = (1.0, 0.8, 0.6)
    robot = load(tmp_path, arm_urdf(lengths, cols))
    rng = np.random.default_rng(6)
    obstacles = [Obstacle(tuple(rng.uniform(-2.5, 2.5, 2)), 0.1) for _ in range(12)]
    cm = CollisionModel(robot, obstacles, 0.1, num_threads=1)
    rho = cm.link_reach()
    q0 = rng.uniform(-np.pi, np.pi, (400, 3))
    dq = rng.uniform(-0.05, 0.05, (400, 3))
    d0, d1 = cm.distances(q0), cm.distances(q0 + dq)
    bound = np.abs(dq) @ rho  # (400, links)
    both = (d0 > 0) & (d1 > 0)
    change = np.where(both, np.abs(d1 - d0), 0).max(axis=2)
    assert both.any()
    assert np.all(change <= bound + 1e-7)
    # and the bound is nearly attained: not needlessly loose (for the default capsules,
    # adding the capsule radius to rho would be)
    assert (change / bound).max() > 0.9
    if cols:  # a bound from the chain lengths alone is broken by the wide shapes
        naive = np.abs(dq) @ chain_reach(robot.segments)
        assert np.any(change > naive + 1e-7)


TETRAHEDRON = np.array([[0, 0, 0], [0.6, 0.3, 0], [0.6, -0.3, 0], [0.3, 0, 0.4]])


def write_stl(path: Path, vertices: np.ndarray) -> None:
    faces = [(0, 1, 2), (0, 2, 3), (0, 3, 1), (1, 3, 2)]
    lines = ["solid t"]
    for f in faces:
        lines += ["facet normal 0 0 0", "outer loop"]
        lines += [f"vertex {' '.join(f'{x:g}' for x in vertices[i])}" for i in f]
        lines += ["endloop", "endfacet"]
    path.write_text("\n".join(lines + ["endsolid t"]))


def test_mesh_geometry_is_bounded_by_its_box(tmp_path):
    """A mesh (scaled by 2, off the link's axis) is bounded through the corners of its AABB:
    its vertices stay within rho of every joint axis, and the broad phase keeps its contacts."""
    write_stl(tmp_path / "tet.stl", TETRAHEDRON)
    mesh = (
        '<collision><origin xyz="0.2 0 0.1"/>'
        '<geometry><mesh filename="tet.stl" scale="2 2 2"/></geometry></collision>'
    )
    robot = load(tmp_path, arm_urdf(LENGTHS, {"l2": mesh}))
    obstacles = [Obstacle((1.0, 0.8), 0.2), Obstacle((-0.6, 1.1), 0.3), Obstacle((1.6, 0.0), 0.1)]
    cm = CollisionModel(robot, obstacles, 0.05, num_threads=1)
    assert cm.urdf_links == (False, True) and cm.analytic_capsules is None
    rho = cm.link_reach()
    model, data = robot.model, robot.model.createData()
    rng = np.random.default_rng(7)
    M_local = cm.geometry_model.geometryObjects[cm.link_geometries[1][0]].placement
    for q in rng.uniform(-np.pi, np.pi, (50, 2)):
        pin.forwardKinematics(model, data, q)
        M = data.oMi[2] * M_local
        world = (2 * TETRAHEDRON) @ M.rotation.T + M.translation
        assert np.all(axis_distances(robot, data, world).max(axis=1) <= rho[:, 1] + 1e-6)
    q = rng.uniform(-np.pi, np.pi, (1000, 2))
    hits = cm.collides(q)
    assert hits.any() and (~hits).any()
    np.testing.assert_array_equal(cm.collides(q, point_positions_xy(robot, q)), hits)
