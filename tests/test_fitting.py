"""Bounding capsules and convex hulls of collision meshes (planner/model/fitting.py).

The robots are UR5, Panda (full, and with its fingers locked) and SO-100 from
the installed example-robot-data package.  Containment is checked point by
point from the Coal objects themselves (a capsule's radius and half length,
placed by Pinocchio), and through Coal distances, which containment orders:
d(capsule) <= d(convex hull) <= d(mesh).
"""

from __future__ import annotations

import importlib.metadata as md
import math
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import pytest

from planner.model.fitting import (
    Capsule,
    capsule_geometry_model,
    convex_geometry_model,
    fit_capsule,
    fit_geometry,
    geometry_spheres,
    geometry_vertices,
)

ROBOTS_DIR = Path(
    str(
        md.distribution("example-robot-data").locate_file(
            "cmeel.prefix/share/example-robot-data/robots"
        )
    )
)
#: What resolves the URDFs' package://example-robot-data/robots/... meshes.
PACKAGE_DIRS = [str(ROBOTS_DIR.parent.parent)]
URDFS = {
    "ur5": ROBOTS_DIR / "ur_description/urdf/ur5_robot.urdf",
    "panda": ROBOTS_DIR / "panda_description/urdf/panda.urdf",
    "so100": ROBOTS_DIR / "so_arm_description/urdf/so100.urdf",
}
ROBOTS = ["ur5", "panda", "panda_locked", "so100"]


def _load(name: str) -> tuple[pin.Model, pin.GeometryModel]:
    urdf = str(URDFS["panda" if name == "panda_locked" else name])
    model = pin.buildModelFromUrdf(urdf)
    geom = pin.buildGeomFromUrdf(
        model, urdf, pin.GeometryType.COLLISION, package_dirs=PACKAGE_DIRS
    )
    if name == "panda_locked":
        fingers = [model.getJointId(j) for j in ("panda_finger_joint1", "panda_finger_joint2")]
        q_ref = pin.neutral(model)
        q_ref[model.idx_qs[fingers[0]]] = q_ref[model.idx_qs[fingers[1]]] = 0.03
        model, geom = pin.buildReducedModel(model, geom, fingers, q_ref)
    return model, geom


@pytest.fixture(scope="module")
def fitted() -> dict[str, tuple]:
    """name -> (model, meshes, capsules, sources, hulls), fitted once for the module."""
    out = {}
    for name in ROBOTS:
        model, geom = _load(name)
        capsules, sources = capsule_geometry_model(model, geom)
        out[name] = (model, geom, capsules, sources, convex_geometry_model(geom))
    return out


def _segment_distances(points: np.ndarray, capsule: Capsule) -> np.ndarray:
    """Distance from points to the capsule's segment, computed here from scratch."""
    a = capsule.center - capsule.half_axis
    ab = 2.0 * capsule.half_axis
    if not ab.any():
        return np.linalg.norm(points - a, axis=1)
    t = np.clip((points - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(points - a - t[:, None] * ab, axis=1)


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(R))
    return Q if np.linalg.det(Q) > 0 else -Q


def _capsule_surface(rng: np.random.Generator, n: int, radius: float, length: float) -> np.ndarray:
    """n points uniformly on the surface of the capsule of axis z centred at 0."""
    side = 2 * np.pi * radius * length
    on_side = rng.random(n) < side / (side + 4 * np.pi * radius**2)
    points = np.empty((n, 3))
    k = int(on_side.sum())
    angle = rng.uniform(0, 2 * np.pi, k)
    points[on_side] = np.c_[
        radius * np.cos(angle), radius * np.sin(angle), rng.uniform(-length / 2, length / 2, k)
    ]
    ends = rng.normal(size=(n - k, 3))
    ends *= radius / np.linalg.norm(ends, axis=1, keepdims=True)
    ends[:, 2] += np.sign(ends[:, 2]) * length / 2
    points[~on_side] = ends
    return points


def _assert_contains(capsule: Capsule, points: np.ndarray, radii: np.ndarray | float = 0.0):
    d = _segment_distances(points, capsule) + radii
    assert d.max() <= capsule.radius, d.max() - capsule.radius


def _assert_tight(capsule: Capsule, points: np.ndarray, radii: np.ndarray | float = 0.0):
    """No slack: some point touches the surface, and shortening either end frees one."""
    d = _segment_distances(points, capsule) + radii
    assert d.max() >= capsule.radius - 1e-9
    step = 1e-5 * max(1.0, float(np.abs(points).max()))
    if capsule.length > 10 * step:
        u = capsule.half_axis / np.linalg.norm(capsule.half_axis)
        for end in (-1.0, 1.0):  # move one end inwards by step
            shorter = Capsule(
                capsule.center - end * 0.5 * step * u,
                capsule.half_axis - 0.5 * step * u,
                capsule.radius,
            )
            d = _segment_distances(points, shorter) + radii
            assert d.max() > capsule.radius, end


# ---------------------------------------------------------------------------
# loading
# ---------------------------------------------------------------------------


def test_package_dirs_resolve_the_meshes():
    urdf = str(URDFS["ur5"])
    model = pin.buildModelFromUrdf(urdf)
    geom = pin.buildGeomFromUrdf(
        model, urdf, pin.GeometryType.COLLISION, package_dirs=PACKAGE_DIRS
    )
    assert isinstance(geom.geometryObjects[0].geometry, coal.BVHModelBase)
    for wrong in (ROBOTS_DIR, ROBOTS_DIR.parent):
        with pytest.raises(ValueError, match="could not be found"):
            pin.buildGeomFromUrdf(
                model, urdf, pin.GeometryType.COLLISION, package_dirs=[str(wrong)]
            )


def _read_binary_stl(path: Path) -> np.ndarray:
    data = path.read_bytes()
    n = int(np.frombuffer(data[80:84], dtype="<u4")[0])
    record = np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    return np.frombuffer(data[84 : 84 + 50 * n], dtype=record)["v"].reshape(-1, 3).astype(float)


def test_mesh_scale_is_applied_once(tmp_path):
    """Pinocchio bakes meshScale into the BVH vertices; geometry_vertices must not scale again."""
    stl = ROBOTS_DIR / "ur_description/meshes/ur5/collision/upperarm.stl"
    urdf = tmp_path / "scaled.urdf"
    urdf.write_text(
        f"""<robot name="scaled"><link name="base"/>
  <link name="arm"><collision><origin xyz="0.1 0.2 0.3" rpy="0.1 0.2 0.3"/>
    <geometry><mesh filename="{stl}" scale="2 3 0.5"/></geometry></collision></link>
  <joint name="j" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"""
    )
    model = pin.buildModelFromUrdf(str(urdf))
    geom = pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.COLLISION)
    obj = geom.geometryObjects[0]
    np.testing.assert_array_equal(obj.meshScale, [2.0, 3.0, 0.5])
    scaled = _read_binary_stl(stl) * [2.0, 3.0, 0.5]
    local = np.array(obj.geometry.vertices())
    np.testing.assert_allclose(local.min(axis=0), scaled.min(axis=0), atol=1e-6)
    np.testing.assert_allclose(local.max(axis=0), scaled.max(axis=0), atol=1e-6)
    # geometry_vertices: the same vertices, placed in the joint frame, not rescaled
    M = obj.placement
    expected = local @ np.asarray(M.rotation).T + np.asarray(M.translation)
    np.testing.assert_allclose(geometry_vertices(obj), expected, atol=1e-15)
    # and the capsule of that body contains them
    capsules, _ = capsule_geometry_model(model, geom)
    caps = capsules.geometryObjects[0]
    inside = (np.asarray(expected) - caps.placement.translation) @ caps.placement.rotation
    h, r = caps.geometry.halfLength, caps.geometry.radius
    d = np.hypot(np.hypot(inside[:, 0], inside[:, 1]), np.maximum(np.abs(inside[:, 2]) - h, 0))
    assert d.max() <= r


# ---------------------------------------------------------------------------
# fit_capsule
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(6))
def test_random_clouds_are_contained_tightly(seed):
    rng = np.random.default_rng(seed)
    n = [5, 40, 300, 3000, 17, 800][seed]
    points = rng.normal(size=(n, 3)) * rng.uniform(0.01, 1.0, 3)
    if seed % 2:
        points = rng.uniform(-1, 1, (n, 3)) * rng.uniform(0.01, 1.0, 3)
    points = points @ _random_rotation(rng).T + rng.uniform(-5, 5, 3)
    capsule = fit_capsule(points)
    _assert_contains(capsule, points)
    _assert_tight(capsule, points)
    # no worse than the sphere around the centroid
    r = np.linalg.norm(points - points.mean(axis=0), axis=1).max()
    assert capsule.volume <= 4 / 3 * math.pi * r**3
    # deterministic
    again = fit_capsule(points)
    np.testing.assert_array_equal(again.center, capsule.center)
    np.testing.assert_array_equal(again.half_axis, capsule.half_axis)
    assert again.radius == capsule.radius


@pytest.mark.parametrize(
    ("radius", "length", "n"), [(0.05, 0.3, 2000), (0.1, 0.05, 2000), (0.02, 1.0, 300)]
)
def test_points_on_a_capsule_give_that_capsule(radius, length, n):
    rng = np.random.default_rng(7)
    R = _random_rotation(rng)
    offset = rng.uniform(-1, 1, 3)
    points = _capsule_surface(rng, n, radius, length) @ R.T + offset
    capsule = fit_capsule(points)
    _assert_contains(capsule, points)
    true = Capsule(offset, R[:, 2] * length / 2, radius)
    assert abs(capsule.volume / true.volume - 1) < 0.02
    assert capsule.radius == pytest.approx(radius, rel=0.01)
    assert capsule.length == pytest.approx(length, rel=0.05, abs=0.01 * radius)
    if length > radius:
        u = capsule.half_axis / np.linalg.norm(capsule.half_axis)
        assert abs(u @ R[:, 2]) > math.cos(math.radians(1.0))


def test_one_point_and_repeated_points():
    for points in (np.array([[0.3, -0.2, 1.5]]), np.tile([0.3, -0.2, 1.5], (10, 1))):
        capsule = fit_capsule(points)
        np.testing.assert_allclose(capsule.center, [0.3, -0.2, 1.5], atol=1e-15)
        assert capsule.length == 0.0
        assert 0.0 < capsule.radius <= 1e-11
        _assert_contains(capsule, points)


def test_two_and_collinear_points():
    rng = np.random.default_rng(3)
    a, b = np.array([1.0, 2.0, 3.0]), np.array([-0.5, 2.5, 2.0])
    t = np.r_[0.0, 1.0, rng.random(50)]
    points = a + t[:, None] * (b - a)
    capsule = fit_capsule(points)
    _assert_contains(capsule, points)
    assert capsule.radius <= 1e-9
    ends = capsule.endpoints
    if np.linalg.norm(ends[0] - a) > np.linalg.norm(ends[0] - b):
        ends = ends[::-1]
    np.testing.assert_allclose(ends, [a, b], atol=1e-9)


def test_points_on_a_sphere_give_the_sphere():
    rng = np.random.default_rng(4)
    v = rng.normal(size=(2000, 3))
    points = 0.2 * v / np.linalg.norm(v, axis=1, keepdims=True) + [0.1, 0.0, -0.3]
    capsule = fit_capsule(points)
    _assert_contains(capsule, points)
    assert capsule.volume == pytest.approx(4 / 3 * math.pi * 0.2**3, rel=0.01)
    assert capsule.length <= 0.01


def test_flat_points():
    """A flat square: the capsule is found along its plane's diagonal or side."""
    g = np.linspace(-1.0, 1.0, 11)
    points = np.array([[x, y, 0.0] for x in g for y in g])
    capsule = fit_capsule(points)
    _assert_contains(capsule, points)
    _assert_tight(capsule, points)
    assert abs(capsule.half_axis[2]) < 1e-9
    assert capsule.volume < 4 / 3 * math.pi * math.sqrt(2) ** 3


def test_balls_are_contained():
    rng = np.random.default_rng(5)
    centers = rng.normal(size=(60, 3)) * [0.3, 0.1, 0.05]
    radii = rng.uniform(0.0, 0.05, 60)
    capsule = fit_capsule(centers, radii)
    _assert_contains(capsule, centers, radii)
    _assert_tight(capsule, centers, radii)
    # points sampled on the balls' surfaces are inside too
    v = rng.normal(size=(60, 50, 3))
    v *= radii[:, None, None] / np.linalg.norm(v, axis=2, keepdims=True)
    _assert_contains(capsule, (centers[:, None] + v).reshape(-1, 3))


def test_segment_ends_are_derived_for_all_points():
    """Points at the ends off the axis: each end must reach within sqrt(r^2 - rho^2) of them."""
    # a ring of radius 1 at z = 0 and two points on the axis at z = +-3
    angle = np.linspace(0.0, 2 * np.pi, 64, endpoint=False)
    ring = np.c_[np.cos(angle), np.sin(angle), np.zeros(64)]
    points = np.vstack([ring, [[0.0, 0.0, 3.0], [0.0, 0.0, -3.0]]])
    capsule = fit_capsule(points)
    _assert_contains(capsule, points)
    _assert_tight(capsule, points)


def test_bad_input():
    with pytest.raises(ValueError):
        fit_capsule(np.zeros((0, 3)))
    with pytest.raises(ValueError):
        fit_capsule(np.zeros((4, 2)))
    with pytest.raises(ValueError):
        fit_capsule(np.array([[0.0, np.nan, 0.0]]))
    with pytest.raises(ValueError):
        fit_capsule(np.zeros((2, 3)), radii=[0.1, -0.1])


# ---------------------------------------------------------------------------
# primitives
# ---------------------------------------------------------------------------


def _object(shape, name="obj", joint=1) -> pin.GeometryObject:
    rng = np.random.default_rng(11)
    placement = pin.SE3(_random_rotation(rng), rng.uniform(-0.5, 0.5, 3))
    return pin.GeometryObject(name, joint, 0, placement, shape)


def test_box_vertices_are_its_corners():
    obj = _object(coal.Box(0.2, 0.4, 0.6))
    corners = geometry_vertices(obj)
    assert corners.shape == (8, 3)
    local = (corners - obj.placement.translation) @ obj.placement.rotation
    np.testing.assert_allclose(np.sort(np.abs(local), axis=0), np.tile([0.1, 0.2, 0.3], (8, 1)))
    assert len({tuple(np.sign(v).round()) for v in local}) == 8


def test_sphere_and_capsule_are_exact():
    sphere = _object(coal.Sphere(0.07))
    with pytest.raises(TypeError):
        geometry_vertices(sphere)
    capsule = fit_geometry([sphere])
    np.testing.assert_allclose(capsule.center, sphere.placement.translation, atol=1e-12)
    assert capsule.length == 0.0
    assert capsule.radius == pytest.approx(0.07, abs=1e-11)

    obj = _object(coal.Capsule(0.03, 0.4))
    capsule = fit_geometry([obj])
    np.testing.assert_allclose(capsule.center, obj.placement.translation, atol=1e-12)
    assert capsule.radius == pytest.approx(0.03, abs=1e-11)
    assert capsule.length == pytest.approx(0.4, abs=1e-9)
    u = capsule.half_axis / np.linalg.norm(capsule.half_axis)
    assert abs(u @ obj.placement.rotation[:, 2]) == pytest.approx(1.0, abs=1e-12)


def test_cylinder_gets_a_capsule_on_its_axis():
    """Coaxial; a bit wider than the cylinder and shorter than it, smaller than r = R, L = 2h."""
    obj = _object(coal.Cylinder(0.05, 0.5))
    capsule = fit_geometry([obj])
    np.testing.assert_allclose(capsule.center, obj.placement.translation, atol=1e-15)
    u = capsule.half_axis / np.linalg.norm(capsule.half_axis)
    assert abs(u @ obj.placement.rotation[:, 2]) == pytest.approx(1.0, abs=1e-12)
    assert 0.05 < capsule.radius < 0.0505
    # the rim circle is on the surface: sqrt(r^2 - R^2) from the segment's end
    assert capsule.length / 2 + math.sqrt(capsule.radius**2 - 0.05**2) == pytest.approx(0.25)
    same_radius = Capsule(np.zeros(3), [0, 0, 0.25], 0.05)
    assert capsule.volume < same_radius.volume
    # the cylinder's rims (sampled finely) are inside
    angle = np.linspace(0, 2 * np.pi, 1000)
    rim = np.c_[0.05 * np.cos(angle), 0.05 * np.sin(angle), np.full(1000, 0.25)]
    rims = np.vstack([rim, rim * [1, 1, -1]]) @ obj.placement.rotation.T
    _assert_contains(capsule, rims + obj.placement.translation)
    # its circumscribing prism's corners are outside the cylinder, inside their hull
    prism = geometry_vertices(obj)
    local = (prism - obj.placement.translation) @ obj.placement.rotation
    assert np.hypot(local[:, 0], local[:, 1]).min() > 0.05


def test_swept_sphere_radius_inflates():
    box = coal.Box(0.1, 0.1, 0.1)
    box.setSweptSphereRadius(0.02)
    obj = _object(box)
    with pytest.raises(ValueError, match="swept"):
        geometry_vertices(obj)
    centers, radii = geometry_spheres(obj)
    np.testing.assert_allclose(radii, 0.02)
    capsule = fit_geometry([obj])
    assert capsule.radius >= 0.02
    _assert_contains(capsule, centers, radii)


def test_objects_of_different_joints_are_refused():
    with pytest.raises(ValueError, match="parent joints"):
        fit_geometry([_object(coal.Sphere(0.1), joint=1), _object(coal.Sphere(0.1), joint=2)])


# ---------------------------------------------------------------------------
# robots
# ---------------------------------------------------------------------------


def _random_configuration(model: pin.Model, rng: np.random.Generator) -> np.ndarray:
    """Uniform within the joint limits (all finite for these arms)."""
    lower, upper = model.lowerPositionLimit, model.upperPositionLimit
    assert np.isfinite(lower).all() and np.isfinite(upper).all()
    return rng.uniform(lower, upper)


def _capsule_of(obj: pin.GeometryObject) -> tuple[pin.SE3, float, float]:
    return obj.placement, float(obj.geometry.halfLength), float(obj.geometry.radius)


def _outside(points: np.ndarray, M: pin.SE3, half_length: float, radius: float) -> np.ndarray:
    """Distance of points beyond a Coal capsule placed at M (<= 0 inside)."""
    local = (points - np.asarray(M.translation)) @ np.asarray(M.rotation)
    axial = np.maximum(np.abs(local[:, 2]) - half_length, 0.0)
    return np.hypot(np.hypot(local[:, 0], local[:, 1]), axial) - radius


@pytest.mark.parametrize("name", ROBOTS)
def test_one_capsule_per_body(fitted, name):
    model, geom, capsules, sources, _ = fitted[name]
    joints = sorted({o.parentJoint for o in geom.geometryObjects})
    assert [o.parentJoint for o in capsules.geometryObjects] == joints
    assert 0 in joints
    assert sorted(sources) == list(range(capsules.ngeoms))
    assert sorted(i for ids in sources.values() for i in ids) == list(range(geom.ngeoms))
    for cid, ids in sources.items():
        obj = capsules.geometryObjects[cid]
        assert obj.name == f"{model.names[obj.parentJoint]}_capsule"
        assert isinstance(obj.geometry, coal.Capsule)
        assert obj.parentFrame == geom.geometryObjects[ids[0]].parentFrame
        assert all(geom.geometryObjects[i].parentJoint == obj.parentJoint for i in ids)
    if name == "panda_locked":  # the locked fingers' boxes are in the hand's capsule
        hand = capsules.geometryObjects[capsules.getGeometryId("panda_joint7_capsule")]
        names = {geom.geometryObjects[i].name for i in sources[capsules.getGeometryId(hand.name)]}
        assert {"panda_hand_0", "panda_leftfinger_0", "panda_rightfinger_3"} <= names


@pytest.mark.parametrize("name", ROBOTS)
def test_every_mesh_vertex_is_inside_its_capsule(fitted, name):
    model, geom, capsules, sources, _ = fitted[name]
    data = model.createData()
    q = _random_configuration(model, np.random.default_rng(13))
    mesh_data, caps_data = geom.createData(), capsules.createData()
    pin.updateGeometryPlacements(model, data, geom, mesh_data, q)
    pin.updateGeometryPlacements(model, data, capsules, caps_data, q)
    for cid, ids in sources.items():
        M, h, r = _capsule_of(capsules.geometryObjects[cid])
        oMc = caps_data.oMg[cid]
        for i in ids:
            obj = geom.geometryObjects[i]
            if isinstance(obj.geometry, coal.Box):
                signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
                local = signs * obj.geometry.halfSide
            else:
                local = np.array(obj.geometry.vertices())
            # in the joint frame, from the object's placement
            in_joint = local @ obj.placement.rotation.T + obj.placement.translation
            assert _outside(in_joint, M, h, r).max() <= 0.0, obj.name
            # in the world, from Pinocchio's placements of both models
            oMg = mesh_data.oMg[i]
            world = local @ oMg.rotation.T + oMg.translation
            assert _outside(world, oMc, h, r).max() <= 1e-12, obj.name


def _with_obstacles(geom: pin.GeometryModel, obstacles) -> pin.GeometryModel:
    out = pin.GeometryModel()
    for obj in geom.geometryObjects:
        out.addGeometryObject(obj.copy())
    n = out.ngeoms
    for k, (shape, M) in enumerate(obstacles):
        out.addGeometryObject(pin.GeometryObject(f"obstacle_{k}", 0, 0, M, shape))
        for i in range(n):
            out.addCollisionPair(pin.CollisionPair(i, n + k))
    return out


def _distances(model, geom, q) -> np.ndarray:
    """(robot objects, obstacles) signed Coal distances at q."""
    data, gdata = model.createData(), geom.createData()
    for request in gdata.distanceRequests:
        request.gjk_tolerance = 1e-10
        request.epa_tolerance = 1e-10
    pin.computeDistances(model, data, geom, gdata, q)
    n_obstacles = sum(o.name.startswith("obstacle_") for o in geom.geometryObjects)
    d = np.array([r.min_distance for r in gdata.distanceResults])
    return d.reshape(n_obstacles, -1).T


@pytest.mark.parametrize("name", ROBOTS)
def test_distances_are_ordered(fitted, name):
    """d(capsule) <= d(hull) <= d(mesh), to every obstacle, at random configurations."""
    model, geom, capsules, sources, hulls = fitted[name]
    rng = np.random.default_rng(12)
    reach = 0.3 if name == "so100" else 0.7
    obstacles = [
        (
            coal.Box(*rng.uniform(0.02, 0.2, 3)),
            pin.SE3(_random_rotation(rng), rng.uniform(-reach, reach, 3)),
        )
        for _ in range(4)
    ] + [
        (coal.Sphere(rng.uniform(0.01, 0.1)), pin.SE3(np.eye(3), rng.uniform(-reach, reach, 3)))
        for _ in range(3)
    ]
    meshes_o = _with_obstacles(geom, obstacles)
    hulls_o = _with_obstacles(hulls, obstacles)
    capsules_o = _with_obstacles(capsules, obstacles)
    gaps, clear = [], []
    for _ in range(4):
        q = _random_configuration(model, rng)
        d_mesh = _distances(model, meshes_o, q)
        d_hull = _distances(model, hulls_o, q)
        d_caps = _distances(model, capsules_o, q)
        assert np.all(d_hull <= d_mesh + 1e-9)
        clear.append(d_mesh > 0.0)
        for cid, ids in sources.items():
            assert np.all(d_caps[cid] <= d_hull[list(ids)].min(axis=0) + 1e-9)
            gaps.append(d_hull[list(ids)].min(axis=0) - d_caps[cid])
    assert np.mean(clear) > 0.5  # mostly clear of the meshes
    # the capsules are not absurdly loose: their clearance is within 10 cm of the hulls'
    assert np.concatenate(gaps).max() < 0.1


# ---------------------------------------------------------------------------
# convex model
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", ROBOTS)
def test_convex_model_replaces_every_mesh(fitted, name):
    _, geom, _, _, hulls = fitted[name]
    assert hulls.ngeoms == geom.ngeoms
    for mesh, hull in zip(geom.geometryObjects, hulls.geometryObjects, strict=True):
        assert not isinstance(hull.geometry, coal.BVHModelBase)
        assert (hull.name, hull.parentJoint, hull.parentFrame) == (
            mesh.name,
            mesh.parentJoint,
            mesh.parentFrame,
        )
        np.testing.assert_array_equal(hull.placement.homogeneous, mesh.placement.homogeneous)
        if isinstance(mesh.geometry, coal.BVHModelBase):
            assert isinstance(hull.geometry, coal.Convex)
            np.testing.assert_array_equal(hull.meshScale, np.ones(3))
            vertices = np.array(mesh.geometry.vertices())
            points = np.array(hull.geometry.points())
            assert 4 <= len(points) <= len(vertices)
            # the hull's points are mesh vertices, and every vertex is inside the hull
            assert {tuple(p) for p in points} <= {tuple(v) for v in vertices}
            # Coal's facets: normal . x + offset <= 0 inside
            normals = np.array(hull.geometry.normals())
            offsets = np.array(hull.geometry.offsets()).reshape(-1)
            assert (vertices @ normals.T + offsets).max() <= 1e-12
        else:
            assert type(hull.geometry) is type(mesh.geometry)
            assert hull.geometry is not mesh.geometry
            np.testing.assert_array_equal(hull.geometry.halfSide, mesh.geometry.halfSide)
    # the source is untouched
    assert all(
        isinstance(o.geometry, coal.BVHModelBase)
        for o in geom.geometryObjects
        if o.meshPath.endswith(".stl")
    )


def test_convex_model_keeps_collision_pairs():
    _, geom = _load("ur5")
    geom.addAllCollisionPairs()
    hulls = convex_geometry_model(geom)
    assert [(p.first, p.second) for p in hulls.collisionPairs] == [
        (p.first, p.second) for p in geom.collisionPairs
    ]


def test_flat_mesh_does_not_crash_qhull():
    """Coal's Qhull segfaults on coplanar points; a flat mesh is padded to a thin slab."""
    bvh = coal.BVHModelOBBRSS()
    square = np.array([[0.0, 0.0, 0.5], [1.0, 0.0, 0.5], [1.0, 1.0, 0.5], [0.0, 1.0, 0.5]])
    bvh.beginModel(2, 4)
    for v in square:
        bvh.addVertex(v)
    bvh.addTriangle(square[0], square[1], square[2])
    bvh.addTriangle(square[0], square[2], square[3])
    bvh.endModel()
    geom = pin.GeometryModel()
    geom.addGeometryObject(pin.GeometryObject("flat", 0, 0, pin.SE3.Identity(), bvh))
    hull = convex_geometry_model(geom).geometryObjects[0].geometry
    points = np.array(hull.points())
    assert np.ptp(points[:, 2]) <= 1e-5
    assert points[:, 2].min() < 0.5 < points[:, 2].max()
    np.testing.assert_allclose(points.min(axis=0)[:2], [0, 0], atol=1e-5)
    np.testing.assert_allclose(points.max(axis=0)[:2], [1, 1], atol=1e-5)
