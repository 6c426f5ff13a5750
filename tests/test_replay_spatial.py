"""The replay of spatial plans: meshes, solids, contacts and camera, without a browser.

tests/test_browser.py renders a UR5 replay in Chromium; here the scene and the
command stream of the HTML file are checked against Coal and the mesh files.
"""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path

import coal
import meshcat
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
import pytest
import umsgpack

import planner
from planner.model.collision import obstacle_geometry
from planner.model.robot import mesh_dirs
from planner.output.replay import load_result, replay_data
from planner.output.report import write_json
from planner.output.viewer import (
    SPATIAL_CAMERA_ELEVATION,
    SPATIAL_VIEW_BOX,
    RecordingWindow,
    ReplayFrames,
    ReplayScene,
    _hidden_points,
    _solid,
    collada_mesh,
    write_html,
)
from planner.task.problem import build_problem
from planner.task.scenario import Obstacle

ROOT = "/meshcat/replay/"


def _middle_genes(sc: planner.Scenario) -> np.ndarray:
    """The middle of every gene range: a reachable goal posture for the shipped arms."""
    c = build_problem(sc).chromosome
    return 0.5 * (c.lower + c.upper)


@pytest.fixture(scope="module")
def ur5(tmp_path_factory):
    """A UR5 shelf plan (the middle genes: it sweeps through the shelf), its scene and page."""
    tmp = tmp_path_factory.mktemp("ur5")
    sc = planner.load_scenario("builtin:ur5_shelf.toml")
    res = load_result(write_json(replay_data(sc, _middle_genes(sc)), tmp / "result.json"))
    scene = ReplayScene(res)
    page = write_html(res, tmp / "replay.html", scene=scene).read_text()
    return res, scene, page


def _commands(page: str) -> list[dict]:
    m = re.search(
        r'<script id="planner-replay-data" type="application/json">(.*?)</script>', page, re.S
    )
    assert m, "the replay data block is missing"
    payload = json.loads(m.group(1))
    return [umsgpack.unpackb(base64.b64decode(c)) for c in payload["commands"]]


def _objects(cmds: list[dict]) -> dict[str, dict]:
    return {c["path"]: c["object"] for c in cmds if c["type"] == "set_object"}


def _transforms(cmds: list[dict]) -> dict[str, np.ndarray]:
    return {
        c["path"]: np.array(c["matrix"]).reshape(4, 4).T
        for c in cmds
        if c["type"] == "set_transform"
    }


def _array(attribute: dict, dtype: type, k: int = 3) -> np.ndarray:
    return np.frombuffer(attribute["array"].data, dtype=dtype).reshape(-1, k)


def _coal_distance(ob: Obstacle, points: np.ndarray) -> np.ndarray:
    """Signed Coal distances of world points from an obstacle (negative: inside)."""
    shape, M = obstacle_geometry(ob)
    where = coal.Transform3s(M.rotation, M.translation)
    dot = coal.Sphere(1e-9)
    out = []
    for p in points:
        res = coal.DistanceResult()
        coal.distance(
            dot, coal.Transform3s(np.eye(3), p), shape, where, coal.DistanceRequest(), res
        )
        out.append(res.min_distance)
    return np.array(out)


def _surface_samples(geometry, n: int = 24) -> np.ndarray:
    """Points on the surface of a meshcat solid, in its own frame."""
    a = 2 * np.pi * np.arange(n) / n
    if isinstance(geometry, mg.Sphere):
        u = np.stack([np.cos(a), np.sin(a), np.zeros(n)], 1)
        v = np.stack([np.zeros(n), np.cos(a), np.sin(a)], 1)
        return geometry.radius * np.concatenate([u, v])
    if isinstance(geometry, mg.Box):
        half = 0.5 * np.asarray(geometry.lengths)
        signs = np.array([[(b >> i & 1) * 2 - 1 for i in range(3)] for b in range(8)])
        faces = np.diag(half)
        return np.concatenate([signs * half, faces, -faces])
    if isinstance(geometry, mg.Cylinder):  # meshcat's axis: +y
        h, r = 0.5 * geometry.height, geometry.radiusTop
        rim = np.stack([r * np.cos(a), np.zeros(n), r * np.sin(a)], 1)
        return np.concatenate([rim + [0, h, 0], rim - [0, h, 0]])
    return np.asarray(geometry.vertices, dtype=float)  # a mesh: its vertices


SOLIDS = [
    Obstacle(shape="sphere", position=(0.3, -0.2, 0.5), radius=0.07),
    Obstacle(shape="box", position=(0.4, 0.1, 0.2), size=(0.3, 0.1, 0.05), rpy=(0.3, -0.5, 1.1)),
    Obstacle(shape="cylinder", position=(0.1, 0.4, 0.3), radius=0.04, length=0.3),
    Obstacle(
        shape="cylinder",
        position=(0.1, 0.4, 0.3),
        radius=0.04,
        length=0.3,
        quaternion=(0.3, -0.2, 0.5, 0.8),
    ),
    Obstacle(shape="capsule", position=(-0.2, 0.1, 0.4), radius=0.05, length=0.2, rpy=(1, 0, 0)),
]


@pytest.mark.parametrize("ob", SOLIDS, ids=lambda o: f"{o.shape}-{o.rpy or o.quaternion}")
def test_obstacle_solids_are_coal_shapes(ob):
    """The drawn solid's surface is Coal's (meshcat's cylinder runs along +y, Coal's along +z)."""
    geometry, M = _solid(ob, 0.0, None)
    local = _surface_samples(geometry)
    world = local @ M[:3, :3].T + M[:3, 3]
    d = _coal_distance(ob, world)
    np.testing.assert_allclose(d, 0.0, atol=2e-6)
    assert _coal_distance(ob, M[:3, 3][None])[0] < 0  # the centre is inside
    grown, G = _solid(ob, 0.01, None)  # the red copy of a contact, a hair larger
    np.testing.assert_allclose(G, M)
    d = _coal_distance(ob, _surface_samples(grown) @ G[:3, :3].T + G[:3, 3])
    assert d.min() > 0.01 - 2e-6 and d.max() < np.sqrt(3) * 0.01 + 2e-6  # box corners: sqrt 3


@pytest.mark.parametrize("rpy", [None, (0.2, -0.3, 0.7)])
def test_halfspace_is_a_slab_under_its_surface(rpy):
    ob = Obstacle(shape="halfspace", position=(0.1, -0.2, -0.01), rpy=rpy)
    centre, width, thickness = np.array([0.5, 0.3, 0.4]), 2.0, 0.03
    geometry, M = _solid(ob, 0.0, (centre, width, thickness))
    assert geometry.lengths == pytest.approx([width, width, thickness])
    corners = _surface_samples(geometry)[:8]
    world = corners @ M[:3, :3].T + M[:3, 3]
    d = _coal_distance(ob, world)
    top = corners[:, 2] > 0
    np.testing.assert_allclose(d[top], 0.0, atol=1e-8)  # the top face is the surface
    np.testing.assert_allclose(d[~top], -thickness, atol=1e-8)
    # under the middle of the workspace: its centre projects onto the slab's top centre
    _, placement = obstacle_geometry(ob)
    n = np.asarray(placement.rotation)[:, 2]
    top_centre = M[:3, 3] + 0.5 * thickness * n
    foot = centre - ((centre - np.asarray(ob.position)) @ n) * n
    np.testing.assert_allclose(top_centre, foot, atol=1e-12)


def test_spatial_scene_uses_the_scenario_robot_and_hulls(ur5):
    res, scene, _ = ur5
    assert scene.spatial and res.spatial
    assert scene.robot.end_effector == "tool0"  # the library's, not written in the scenario
    assert res.scenario.robot.end_effector is None
    sc = res.scenario
    f = len(scene.frames.times)
    assert scene.frames.contact.shape == (f, 6, len(sc.obstacles) + 1 + 6)
    # the verification's geometry: the convex hulls of the collision meshes (and a box)
    gm = scene.collision.geometry_model
    links = [gm.geometryObjects[g] for g in scene.collision.geometry_link]
    kinds = {o.name: type(o.geometry).__name__ for o in links}
    assert kinds.pop("ee_link_0") == "Box" and set(kinds.values()) == {"Convex"}, kinds
    assert len(kinds) == 6
    meshes = [Path(o.meshPath) for o in scene.visual_model.geometryObjects]
    assert len(meshes) == 7 and all(m.suffix == ".dae" and m.is_file() for m in meshes)
    # the markers: the goal where the scenario puts it, the start at E at t = 0
    np.testing.assert_allclose(scene.goal_marker, sc.goal.position)
    np.testing.assert_allclose(scene.start_marker, scene.ee_positions(res.q_start[None])[0])


def test_contacts_are_the_verifications(ur5):
    """Frame contacts are where the problem's own collision model says distance <= 0."""
    res, scene, _ = ur5
    one = ReplayScene(res, contact_substeps=1)
    d = build_problem(res.scenario).collision.distances(one.frames.q)
    np.testing.assert_array_equal(one.frames.contact, d <= 0)
    assert one.frames.contact.any()  # the middle genes sweep through the shelf
    assert (scene.frames.contact >= one.frames.contact).all()  # substeps only add


def test_self_collision_highlights_both_links(ur5):
    _, scene, _ = ur5
    k_obs = scene.collision.n_obstacles
    f = len(scene.frames.times)
    contact = np.zeros((f, 6, k_obs + 7), dtype=bool)
    contact[1, 5, k_obs + 1 + 2] = True  # link 6 touches link 3
    contact[2, 1, k_obs] = True  # link 2 touches the base
    contact[3, 0, 4] = True  # link 1 touches obstacle 5
    frames = ReplayFrames(
        scene.frames.times, scene.frames.q, scene.frames.ee, contact, n_obstacles=k_obs
    )
    assert frames.link_contact[1].tolist() == [False, False, True, False, False, True]
    assert frames.link_contact[2].tolist() == [False, True, False, False, False, False]
    assert frames.base_contact.tolist()[:4] == [False, False, True, False]
    assert frames.obstacle_contact.shape == (f, k_obs)
    assert frames.obstacle_contact[3].tolist() == [False, False, False, False, True, False]
    assert not frames.obstacle_contact[:3].any()
    assert frames.labels()[:4] == [
        "",
        "link 3 – link 6",
        "link 2 – the base",
        "link 1 – obstacle 5",
    ]
    saved = scene.frames
    try:
        scene.frames = frames
        scene.load(meshcat.Visualizer(window=RecordingWindow()))
        shown = {k: v for k, v in scene.visibility(1).items() if "collisions" in k and v}
        parents = {
            int(o.parentJoint)
            for o in scene.highlight_model.geometryObjects
            if scene.viz.getViewerNodeName(o, pin.GeometryType.COLLISION) in shown
        }
        assert parents == {3, 6}
        shown = {k for k, v in scene.visibility(2).items() if "collisions" in k and v}
        assert any("base_link" in k for k in shown) and len(shown) == 2  # base and link 2
        vis3 = scene.visibility(3)
        assert vis3["obstacles/obstacle5_contact"] and not vis3["obstacles/obstacle5"]
    finally:
        scene.frames = saved


def test_page_holds_the_meshes_solids_and_path(ur5):
    res, scene, page = ur5
    cmds = _commands(page)
    objects = _objects(cmds)
    for text in ("package://", "file:", ".dae", ".stl"):
        assert text not in page
    # every visual is a triangle mesh of the .dae file, with its colours
    for obj in scene.visual_model.geometryObjects:
        o = objects[f"{ROOT}robot/visuals/{obj.name}"]
        (geometry,) = o["geometries"]
        assert geometry["type"] == "BufferGeometry"
        attrs = geometry["data"]["attributes"]
        pos = _array(attrs["position"], np.float32)
        assert len(pos) > 1000
        # the same mesh Coal (assimp) read from the file
        obj.geometry.computeLocalAABB()
        box = obj.geometry.aabb_local
        np.testing.assert_allclose(pos.min(axis=0), box.min_, atol=2e-6)
        np.testing.assert_allclose(pos.max(axis=0), box.max_, atol=2e-6)
        normals = _array(attrs["normal"], np.int8).astype(float) / 127
        assert len(normals) == len(pos)
        np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=0.02)
        assert len(_array(attrs["color"], np.uint8)) == len(pos)
        assert o["materials"][0]["vertexColors"]
    upper = objects[f"{ROOT}robot/visuals/upper_arm_link_0"]["geometries"][0]
    colours = _array(upper["data"]["attributes"]["color"], np.uint8)
    assert len({tuple(c) for c in colours}) >= 3  # the UR5's grey, dark grey and blue
    # the solids, each with its red copy
    transforms = _transforms(cmds)
    for j, ob in enumerate(res.scenario.obstacles):
        for suffix in ("", "_contact"):
            path = f"{ROOT}obstacles/obstacle{j + 1}{suffix}"
            assert objects[path]["geometries"][0]["type"] == "BoxGeometry"  # slab and boards
        if ob.shape == "box":
            geometry = objects[f"{ROOT}obstacles/obstacle{j + 1}"]["geometries"][0]
            assert [geometry[k] for k in ("width", "height", "depth")] == pytest.approx(ob.size)
            np.testing.assert_allclose(
                transforms[f"{ROOT}obstacles/obstacle{j + 1}"][:3, 3], ob.position
            )
    floor = transforms[f"{ROOT}obstacles/obstacle1"]
    slab = objects[f"{ROOT}obstacles/obstacle1"]["geometries"][0]
    assert floor[2, 3] + 0.5 * slab["depth"] == pytest.approx(-0.01)  # the table top
    # the path: a tube around E's path; the markers
    tube = objects[f"{ROOT}path"]["geometries"][0]
    ring = _array(tube["data"]["attributes"]["position"], np.float32).astype(float)
    gap = np.linalg.norm(ring[:, None] - scene.path[None, ::8], axis=2).min(axis=1)
    assert gap.max() < 0.05 and len(ring) > 1000
    np.testing.assert_allclose(
        transforms[f"{ROOT}markers/goal"][:3, 3], res.scenario.goal.position
    )
    np.testing.assert_allclose(transforms[f"{ROOT}markers/start"][:3, 3], scene.path[0])


def test_camera_sees_the_workspace_from_an_angle(ur5):
    res, scene, _ = ur5
    cam = scene.camera
    w, h = 800, 600
    px = cam.project(scene.workspace, w, h)
    ndc = np.stack([px[:, 0] / w * 2 - 1, 1 - px[:, 1] / h * 2], 1)
    x_lo, x_hi, y_lo, y_hi = SPATIAL_VIEW_BOX
    assert ndc[:, 0].min() >= x_lo - 1e-3 and ndc[:, 0].max() <= x_hi + 1e-3
    assert ndc[:, 1].min() >= y_lo - 1e-3 and ndc[:, 1].max() <= y_hi + 1e-3
    view = cam.target - cam.eye
    view /= np.linalg.norm(view)
    assert view[2] == pytest.approx(-np.sin(np.radians(SPATIAL_CAMERA_ELEVATION)))  # above
    # from behind the arm, turned aside: oblique to the direction of its task
    task = 0.5 * (scene.start_marker + scene.goal_marker)
    u = task[:2] / np.linalg.norm(task[:2])
    turn = np.degrees(np.arccos(-view[:2] @ u / np.linalg.norm(view[:2])))
    assert 10 < 180 - turn < 80, turn
    # into the shelf through its open side: no board hides the goal
    assert (
        _hidden_points(cam.eye, np.array([res.scenario.goal.position]), res.scenario.obstacles)
        == 0
    )


def test_collada_meshes_are_read_whole():
    """Every triangle of the UR5's .dae files, where Coal (assimp) puts them."""
    sc = planner.load_scenario("builtin:ur5_shelf.toml")
    robot = build_problem(sc).robot
    visual = pin.buildGeomFromUrdf(
        robot.model, str(robot.urdf_path), pin.GeometryType.VISUAL, None, mesh_dirs(robot)
    )
    for obj in visual.geometryObjects:
        mesh = collada_mesh(obj.meshPath)
        assert mesh is not None
        # assimp drops a few degenerate triangles (4 of the shoulder's 13492)
        assert abs(len(mesh.faces) - obj.geometry.num_tris) <= 1e-3 * len(mesh.faces)
        v = np.asarray(obj.geometry.vertices())
        np.testing.assert_allclose(mesh.vertices.min(axis=0), v.min(axis=0), atol=2e-6)
        np.testing.assert_allclose(mesh.vertices.max(axis=0), v.max(axis=0), atol=2e-6)


def test_stl_meshes_are_embedded_byte_for_byte(tmp_path):
    """The SO-100's .stl visuals: the page holds each file's bytes (no file names)."""
    sc = planner.load_scenario("builtin:so100_desk.toml")
    res = load_result(write_json(replay_data(sc, _middle_genes(sc)), tmp_path / "r.json"))
    scene = ReplayScene(res)
    page = write_html(res, tmp_path / "r.html", scene=scene).read_text()
    objects = _objects(_commands(page))
    for obj in scene.visual_model.geometryObjects:
        path = Path(obj.meshPath)
        assert path.suffix.lower() == ".stl"
        (geometry,) = objects[f"{ROOT}robot/visuals/{obj.name}"]["geometries"]
        assert geometry["format"] == "stl"
        assert geometry["data"].data == path.read_bytes()
    assert "package://" not in page and "file:" not in page
    # two spheres: drawn where the scenario has them
    transforms = _transforms(_commands(page))
    for j, ob in enumerate(sc.obstacles):
        np.testing.assert_allclose(
            transforms[f"{ROOT}obstacles/obstacle{j + 1}"][:3, 3], ob.position
        )
