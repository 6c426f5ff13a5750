"""Replaying a plan in meshcat: a live viewer on localhost, or one HTML file.

The scene of a planar plan, in the model frame (paper (x, y) = model (X, Z),
z up; see :mod:`planner.model.robot`):

* the arm, from the visual geometry of the URDF named in the result, through
  Pinocchio's :class:`~pinocchio.visualize.MeshcatVisualizer`;
* the obstacles, as grey cylinders (axis along model Y) of the scenario's
  circles;
* the end effector's path, as a line (a thin ribbon in the plane, so that it
  is more than one pixel wide), with markers at the start (green), at each via
  point (teal) and at the goal (purple);
* contacts: at every frame the Coal link-obstacle distances
  (:meth:`CollisionModel.distances`) are evaluated, and where one is <= 0 the
  link's collision capsule and the obstacle turn red for those frames.

The scene of a spatial plan (an arm among solids, :attr:`Scenario.spatial
<planner.task.scenario.Scenario.spatial>`), in the world frame:

* the arm, from the URDF's visual meshes (``package://`` URIs resolved in
  :func:`planner.model.robot.mesh_dirs`), sent whole so that the HTML file
  needs none of them: an STL file's bytes, a Collada file's triangles in its
  materials' colours (:func:`collada_mesh`: meshcat's own Collada loader
  drops parts of the UR5's links);
* the obstacles as solids (:data:`SOLID_COLOR`): spheres, boxes, cylinders and
  capsules turned as Coal has them (:func:`planner.model.collision.obstacle_geometry`;
  meshcat's cylinder axis is its +y, Coal's +z), a halfspace as a wide thin
  slab (:data:`FLOOR_COLOR`) under its surface;
* the end effector's path as a tube, markers at the start (E at t = 0), the
  via points and the goal (the scenario's goal position), sized to the arm;
* contacts of the exact geometry the verification checks (the convex hulls
  of the collision meshes, with the self-collision pairs): a link in contact,
  with an obstacle or another link (both then), shows its hulls in red, an
  obstacle in contact turns red;
* a camera from above and behind the arm, at an angle, fitted to its workspace.

:func:`serve` plays the trajectory in real time (scaled by ``speed``) on a
meshcat server it starts on localhost.  :func:`write_html` writes one
self-contained HTML file (meshcat's viewer script inlined, the scene and a
keyframe animation embedded, no network access) with play/pause, a time
slider, a speed box and a link to the current moment; opening it with
``?t=SECONDS`` shows the arm at that time, paused.  That page is
:func:`replay_html`'s text, which :meth:`planner.Plan.show` embeds in a
notebook cell.
"""

from __future__ import annotations

import base64
import contextlib
import html
import io
import json
import math
import sys
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import coal
import meshcat
import meshcat.geometry as mg
import meshcat.transformations as tf
import numpy as np
import pinocchio as pin
import umsgpack
from meshcat.animation import Animation
from pinocchio.visualize import MeshcatVisualizer
from pinocchio.visualize.meshcat_visualizer import (
    applyScalingOnHomegeneousTransform,
    createCapsule,
)

from planner.exceptions import ModelError, ViewerError
from planner.files import write_text_atomic
from planner.model.collision import (
    CollisionModel,
    obstacle_geometry,
)
from planner.model.robot import Robot, mesh_dirs, to_model_point
from planner.output.replay import LoadedResult

__all__ = [
    "DEFAULT_FPS",
    "Camera",
    "RecordingWindow",
    "ReplayFrames",
    "ReplayScene",
    "ShadedMeshGeometry",
    "ViewerError",
    "collada_mesh",
    "contact_flags",
    "frame_times",
    "html_document",
    "replay_html",
    "serve",
    "spatial_collision_model",
    "start_server",
    "stop_server",
    "write_html",
]

#: Animation keyframes per second of plan time.
DEFAULT_FPS = 30
#: Sub-samples per frame at which contacts are checked (a contact shorter
#: than a frame still flags the frame).
DEFAULT_CONTACT_SUBSTEPS = 4

#: Colours (0xRRGGBB) of the scene elements the URDF does not describe.
OBSTACLE_COLOR = 0x8A8F96
PATH_COLOR = 0x1B1B1B
START_COLOR = 0x2CA02C
VIA_COLOR = 0x00A0B0
GOAL_COLOR = 0x8E44AD
#: RGBA of a link capsule or obstacle in contact.
CONTACT_RGBA = (0.90, 0.10, 0.10, 1.0)
#: Extent of the drawn obstacle cylinders across the plane [m] (the Coal
#: cylinders of the checks are longer, see ``collision.OBSTACLE_HALF_DEPTH``;
#: across the plane only the circle matters).
OBSTACLE_DISPLAY_DEPTH = 0.3
#: Radius of the start / via / goal markers [m].
MARKER_RADIUS = 0.055
#: Width of the path ribbon [m].
PATH_WIDTH = 0.025
#: Vertical field of view of the camera [deg] (narrower than meshcat's 75).
CAMERA_FOV = 35.0
#: Spatial scenes: colour of the solid obstacles and of halfspaces (a floor,
#: a table top).
SOLID_COLOR = 0xB48A5E
FLOOR_COLOR = 0xD9D6CF
#: Spatial scenes: marker radius, path tube radius, halfspace slab thickness
#: and its margin around the workspace, as fractions of the arm's reach.
SPATIAL_MARKER_SCALE = 0.03
SPATIAL_PATH_SCALE = 0.006
FLOOR_THICKNESS_SCALE = 0.03
FLOOR_MARGIN_SCALE = 0.6
#: Spatial scenes: the camera's elevation above the horizon, and its azimuth
#: from straight behind the arm (base to task, seen from behind) [deg]; the
#: others tried, in order, where obstacles hide the path from there.
SPATIAL_CAMERA_ELEVATION = 30.0
SPATIAL_CAMERA_AZIMUTHS = (45.0, -45.0, 30.0, -30.0, 60.0, -60.0, 15.0, -15.0, 75.0, -75.0)
#: Spatial scenes: where the fitted view puts the scene, in normalized
#: device coordinates (x_lo, x_hi, y_lo, y_hi), -1 .. 1 across the view: the
#: HTML page's control bar covers its bottom.
SPATIAL_VIEW_BOX = (-0.9, 0.9, -0.72, 0.88)
#: Background gradient (top, bottom), RGB in [0, 1].
BACKGROUND = ((0.98, 0.98, 0.99), (0.82, 0.85, 0.89))

_Z = np.array([0.0, 0.0, 1.0])

#: Root of the replay scene in meshcat's tree (under ``/meshcat``).
ROOT = "replay"
ROBOT_NODE = "robot"


def frame_times(duration: float, fps: float = DEFAULT_FPS) -> np.ndarray:
    """Times of the animation frames: every ``1/fps`` s from 0, and the end.

    Args:
        duration: Length of the motion [s], > 0.
        fps: Frames per second of plan time.

    Returns:
        ``(F,)`` increasing times [s] from 0 to ``duration`` inclusive.
    """
    step = 1.0 / fps
    n = math.floor(duration / step + 1e-9)
    t = np.arange(n + 1) * step
    if duration - t[-1] > 1e-9:
        t = np.append(t, duration)
    else:
        t[-1] = duration
    return t


def contact_flags(
    collision: CollisionModel,
    q_of_t: Callable[[np.ndarray], np.ndarray],
    times: np.ndarray,
    substeps: int = DEFAULT_CONTACT_SUBSTEPS,
) -> np.ndarray:
    """Which link touches which obstacle at each frame.

    Frame k stands for the interval ``[t_k - h/2, t_k + h/2]`` around its time
    (clipped to the motion, ``h`` the spacing to its neighbours); it is
    flagged where the Coal distance is <= 0 at any of ``substeps`` evenly
    spaced times of that interval.  With ``substeps=1`` only ``t_k`` itself
    is checked.

    Args:
        collision: The collision model.
        q_of_t: Joint angles ``(K, n)`` [rad] at times ``(K,)`` [s].
        times: ``(F,)`` increasing frame times [s].
        substeps: Checks per frame, >= 1.

    Returns:
        ``(F, n_links, n_obstacles)`` booleans.
    """
    times = np.asarray(times, dtype=float)
    f = times.shape[0]
    n, m = collision.pair_index.shape
    if m == 0 or f == 0:
        return np.zeros((f, n, m), dtype=bool)
    if substeps <= 1:
        probe = times[:, None]
    else:
        mid = 0.5 * (times[1:] + times[:-1]) if f > 1 else times[:0]
        lo = np.concatenate([[times[0]], mid])
        hi = np.concatenate([mid, [times[-1]]])
        u = (np.arange(substeps) + 0.5) / substeps
        probe = lo[:, None] + (hi - lo)[:, None] * u[None, :]
        probe = np.concatenate([times[:, None], probe], axis=1)  # t_k itself too
    q = q_of_t(probe.reshape(-1))
    d = collision.distances(q).reshape(f, probe.shape[1], n, m)
    return np.any(d <= 0.0, axis=1)


@dataclass(frozen=True, eq=False)
class ReplayFrames:
    """The motion sampled at the animation frames.

    Attributes:
        times: ``(F,)`` frame times [s].
        q: ``(F, n)`` joint angles [rad].
        ee: ``(F, 3)`` end-effector position, model frame [m].
        contact: ``(F, n_links, n_targets)`` link i touches target k: the
            obstacles (planar plans: nothing else), then, with
            self-collision, the fixed base and the links
            (:attr:`CollisionModel.target_names
            <planner.model.collision.CollisionModel.target_names>`).
        n_obstacles: Obstacle columns (the first ones); None: all of them.
    """

    times: np.ndarray
    q: np.ndarray
    ee: np.ndarray
    contact: np.ndarray
    n_obstacles: int | None = None

    @property
    def _k_obs(self) -> int:
        return self.contact.shape[2] if self.n_obstacles is None else self.n_obstacles

    @property
    def self_collision(self) -> bool:
        """Columns after the obstacles: the base, then each link."""
        return self.contact.shape[2] > self._k_obs

    @property
    def link_contact(self) -> np.ndarray:
        """``(F, n_links)``: the link touches some obstacle (or another link, or the base)."""
        out = np.asarray(self.contact.any(axis=2))
        if self.self_collision:  # the link is the other body of a pair, too
            k = self._k_obs + 1
            out = out | self.contact[:, :, k : k + out.shape[1]].any(axis=1)
        return out

    @property
    def base_contact(self) -> np.ndarray:
        """``(F,)``: some link touches the fixed base (self-collision)."""
        if not self.self_collision:
            return np.zeros(self.contact.shape[0], dtype=bool)
        return np.asarray(self.contact[:, :, self._k_obs].any(axis=1))

    @property
    def obstacle_contact(self) -> np.ndarray:
        """``(F, n_obstacles)``: some link touches the obstacle."""
        return np.asarray(self.contact[:, :, : self._k_obs].any(axis=1))

    def labels(self) -> list[str]:
        """Per frame, the contacts as text (``""`` when there is none)."""
        k_obs = self._k_obs
        out = []
        for c in self.contact:
            text = []
            for i, k in np.argwhere(c):
                if k < k_obs:
                    text.append(f"link {i + 1} – obstacle {k + 1}")
                elif k == k_obs:
                    text.append(f"link {i + 1} – the base")
                else:  # link k - k_obs - 1 (< i) and link i
                    text.append(f"link {k - k_obs} – link {i + 1}")
            out.append(", ".join(text))
        return out


@dataclass(frozen=True)
class Camera:
    """Where the viewer's camera looks from, in the model frame.

    The replay scene is shifted by ``-target`` so that meshcat's orbit
    controls, which turn about the origin, turn about the target.

    Attributes:
        target: ``(3,)`` point looked at [m].
        eye: ``(3,)`` camera position [m].
        fov: Vertical field of view [deg] (meshcat's default camera).
    """

    target: np.ndarray
    eye: np.ndarray
    fov: float = CAMERA_FOV

    @property
    def local_position(self) -> list[float]:
        """The eye in the camera rig's frame, (x, z, -y) of the shifted scene."""
        d = np.asarray(self.eye) - np.asarray(self.target)
        return [float(d[0]), float(d[2]), float(-d[1])]

    def project(self, points: np.ndarray, width: int, height: int) -> np.ndarray:
        """Pixel coordinates of model points in a ``width`` x ``height`` view.

        Args:
            points: ``(..., 3)`` model-frame points [m].
            width: View width [px].
            height: View height [px].

        Returns:
            ``(..., 2)`` (column, row) from the top-left corner [px].
        """
        eye = np.asarray(self.eye, dtype=float)
        fwd = np.asarray(self.target, dtype=float) - eye
        fwd /= np.linalg.norm(fwd)
        right = np.cross(fwd, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, fwd)
        p = np.asarray(points, dtype=float) - eye
        depth = p @ fwd
        k = 1.0 / math.tan(math.radians(self.fov) / 2.0)
        x = k * (p @ right) / depth / (width / height)
        y = k * (p @ up) / depth
        return np.stack([(x + 1.0) * 0.5 * width, (1.0 - y) * 0.5 * height], axis=-1)


class RecordingWindow:
    """A stand-in for meshcat's ``ViewerWindow`` that records commands.

    Lets the same scene code that drives a live server produce the command
    stream of a static HTML file, without starting a server.

    Attributes:
        commands: The msgpack-encoded commands, in the order sent.
        web_url: Always ``None`` (there is no server).
    """

    def __init__(self) -> None:
        self.commands: list[bytes] = []
        self.web_url = None

    def send(self, command: Any) -> None:
        """Record one meshcat command (anything with a ``lower()`` method)."""
        self.commands.append(umsgpack.packb(command.lower()))

    def get_image(self) -> None:  # pragma: no cover - present for API parity
        raise ViewerError("a recording window cannot capture images")


def _ribbon(points: np.ndarray, width: float) -> mg.TriangularMeshGeometry:
    """A flat strip of ``width`` [m] along a polyline in the plane Y = 0."""
    p = np.asarray(points, dtype=float)
    tangent = np.gradient(p, axis=0) if len(p) > 1 else np.array([[1.0, 0.0, 0.0]])
    normal = np.stack([-tangent[:, 2], np.zeros(len(p)), tangent[:, 0]], axis=1)
    norm = np.linalg.norm(normal, axis=1)
    last = np.array([0.0, 0.0, 1.0])
    for k in range(len(p)):  # at rest the tangent vanishes: keep the previous normal
        if norm[k] > 1e-12:
            last = normal[k] / norm[k]
        normal[k] = last
    off = 0.5 * width * normal
    off[:, 1] = 0.0
    vertices = np.empty((2 * len(p), 3))
    vertices[0::2] = p + off
    vertices[1::2] = p - off
    vertices[:, 1] = -0.002  # just in front of the plane
    i = 2 * np.arange(len(p) - 1)
    faces = np.concatenate([np.stack([i, i + 1, i + 2], 1), np.stack([i + 1, i + 3, i + 2], 1)])
    return mg.TriangularMeshGeometry(vertices, faces)


def _tube(points: np.ndarray, radius: float, sides: int = 10) -> mg.TriangularMeshGeometry | None:
    """A closed-ring tube of ``radius`` [m] along a 3D polyline (None: no length).

    The rings' frames are carried along the curve by parallel transport, so
    the tube does not twist; where the curve stops (the arm at rest) the
    repeated points are dropped.
    """
    p = np.asarray(points, dtype=float)
    if len(p) == 0:
        return None
    keep = np.concatenate([[True], np.linalg.norm(np.diff(p, axis=0), axis=1) > 1e-9])
    p = p[keep]
    if len(p) < 2:
        return None
    tangent = np.gradient(p, axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-12)
    seed = np.eye(3)[int(np.argmin(np.abs(tangent[0])))]
    normal = np.cross(tangent[0], seed)
    normal /= np.linalg.norm(normal)
    angles = 2.0 * math.pi * np.arange(sides) / sides
    rings = np.empty((len(p), sides, 3))
    for k in range(len(p)):
        t = tangent[k]
        normal = normal - (normal @ t) * t  # parallel transport: keep it normal to t
        nn = np.linalg.norm(normal)
        if nn < 1e-9:  # a cusp: start again from any normal
            normal = np.cross(t, np.eye(3)[int(np.argmin(np.abs(t)))])
            nn = np.linalg.norm(normal)
        normal /= nn
        binormal = np.cross(t, normal)
        ring = np.cos(angles)[:, None] * normal + np.sin(angles)[:, None] * binormal
        rings[k] = p[k] + radius * ring
    vertices = rings.reshape(-1, 3)
    ring0 = np.arange(len(p) - 1)[:, None] * sides
    j = np.arange(sides)[None, :]
    a, b = ring0 + j, ring0 + (j + 1) % sides
    c, d = a + sides, b + sides
    faces = np.concatenate(
        [np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)]
    )
    return mg.TriangularMeshGeometry(vertices, faces)


# ------------------------------------------------------------------ Collada

#: Colour of Collada triangles whose material gives no diffuse colour (a texture).
COLLADA_DEFAULT_RGB = (0.75, 0.75, 0.75)


class ShadedMeshGeometry(mg.TriangularMeshGeometry):
    """A triangle mesh with vertex normals and vertex colours, packed small.

    meshcat's :class:`~meshcat.geometry.TriangularMeshGeometry` sends
    neither normals nor compact arrays: here the normals go as signed bytes
    and the colours as bytes (three.js normalizes both), and the faces as
    16-bit indices where there are fewer than 65536 vertices.
    """

    def __init__(
        self, vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray, rgb: np.ndarray
    ) -> None:
        super().__init__(vertices, faces)
        n = np.asarray(normals, dtype=float)
        self.normals = np.clip(np.round(n * 127.0), -127, 127).astype(np.int8)
        self.rgb = np.clip(np.round(np.asarray(rgb, dtype=float) * 255.0), 0, 255).astype(np.uint8)

    def lower(self, object_data: Any) -> dict[str, Any]:
        index = self.faces.astype(np.uint16) if len(self.vertices) < 65536 else self.faces
        return {
            "uuid": self.uuid,
            "type": "BufferGeometry",
            "data": {
                "attributes": {
                    "position": _packed(self.vertices, normalized=False),
                    "normal": _packed(self.normals, normalized=True),
                    "color": _packed(self.rgb, normalized=True),
                },
                "index": _packed(index, normalized=False),
            },
        }


#: msgpack extension codes of the typed arrays meshcat's viewer unpacks.
_EXT_CODES = {
    np.dtype(np.int8): ("Int8Array", 0x11),
    np.dtype(np.uint8): ("Uint8Array", 0x12),
    np.dtype(np.uint16): ("Uint16Array", 0x14),
    np.dtype(np.uint32): ("Uint32Array", 0x16),
    np.dtype(np.float32): ("Float32Array", 0x17),
}


def _packed(array: np.ndarray, normalized: bool) -> dict[str, Any]:
    """A three.js buffer attribute of ``(N, k)`` rows, as ``mg.pack_numpy_array`` packs them."""
    a = np.ascontiguousarray(array)
    name, code = _EXT_CODES[a.dtype]
    return {
        "itemSize": int(a.shape[1]),
        "type": name,
        "array": umsgpack.Ext(code, a.tobytes()),
        "normalized": normalized,
    }


def _floats(el: ET.Element | None) -> np.ndarray:
    text = "" if el is None or el.text is None else el.text
    return np.array(text.split(), dtype=float)


def _ref(el: ET.Element | None, key: str) -> str:
    """The id a Collada URL attribute (``url="#id"``, ``source="#id"``) points to."""
    value = "" if el is None else el.get(key, "")
    return value[1:] if value.startswith("#") else value


def _node_matrix(node: ET.Element) -> np.ndarray:
    """The local transform of a Collada ``<node>`` (its transform elements, in order)."""
    M = np.eye(4)
    for el in node:
        if el.tag == "matrix":
            M = M @ _floats(el).reshape(4, 4)
        elif el.tag == "translate":
            M = M @ tf.translation_matrix(_floats(el)[:3])
        elif el.tag == "rotate":
            v = _floats(el)
            M = M @ tf.rotation_matrix(math.radians(v[3]), v[:3])
        elif el.tag == "scale":
            M = M @ np.diag([*_floats(el)[:3], 1.0])
    return M


def _corner_indices(prim: ET.Element, stride: int) -> np.ndarray:
    """``(3 T, stride)`` index rows of a primitive's triangle corners (polygons: fans)."""
    empty = np.zeros((0, stride), dtype=int)
    if prim.tag == "polygons":
        fans = [_fan(_floats(el).astype(int).reshape(-1, stride)) for el in prim.findall("p")]
        return np.concatenate(fans) if fans else empty
    rows = [_floats(el).astype(int) for el in prim.findall("p")]
    flat = np.concatenate(rows).reshape(-1, stride) if rows else empty
    if prim.tag == "triangles":
        return flat[: len(flat) // 3 * 3]
    counts = _floats(prim.find("vcount")).astype(int)  # polylist
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(int)
    fans = [_fan(flat[a : a + c]) for a, c in zip(starts, counts, strict=True)]
    return np.concatenate(fans) if fans else empty


class _Collada:
    """A minimal Collada reader: the triangles of the visual scene, with their diffuse colours."""

    PRIMITIVES = ("triangles", "polylist", "polygons")

    def __init__(self, path: str | Path) -> None:
        root = ET.parse(path).getroot()
        for el in root.iter():
            if isinstance(el.tag, str) and "}" in el.tag:
                el.tag = el.tag.split("}", 1)[1]
        self.root = root
        unit = root.find("asset/unit")
        self.unit = float(unit.get("meter", "1")) if unit is not None else 1.0
        diffuse: dict[str, tuple[float, float, float]] = {}
        for effect in root.iter("effect"):
            c = _floats(effect.find(".//diffuse/color"))
            if c.size >= 3:
                diffuse[effect.get("id", "")] = (float(c[0]), float(c[1]), float(c[2]))
        self.material_rgb = {
            m.get("id", ""): diffuse.get(
                _ref(m.find("instance_effect"), "url"), COLLADA_DEFAULT_RGB
            )
            for m in root.iter("material")
        }
        self.geometries = {g.get("id", ""): g for g in root.iter("geometry")}
        self.library_nodes = {
            n.get("id", ""): n for lib in root.iter("library_nodes") for n in lib
        }
        #: (positions, normals, faces, colours) of each primitive read
        self.parts: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []

    def read(self) -> None:
        """Read every geometry instance of the (first or chosen) visual scene."""
        scenes = list(self.root.iter("visual_scene"))
        wanted = _ref(self.root.find("scene/instance_visual_scene"), "url")
        scenes = [v for v in scenes if v.get("id") == wanted] or scenes
        for scene in scenes[:1]:
            for node in scene.findall("node"):
                self.visit(node, np.eye(4))
        if not scenes:  # geometry without a scene: as it is
            for g in self.geometries.values():
                self.add_geometry(g, np.eye(4), {})

    def visit(self, node: ET.Element, M: np.ndarray, depth: int = 0) -> None:
        if depth > 64:  # a cycle of instance_node references
            return
        M = M @ _node_matrix(node)
        for el in node:
            if el.tag == "instance_geometry":
                g = self.geometries.get(_ref(el, "url"))
                if g is not None:
                    bind = {
                        im.get("symbol", ""): _ref(im, "target")
                        for im in el.iter("instance_material")
                    }
                    self.add_geometry(g, M, bind)
            elif el.tag == "instance_node":
                ref = self.library_nodes.get(_ref(el, "url"))
                if ref is not None:
                    self.visit(ref, M, depth + 1)
            elif el.tag == "node":
                self.visit(el, M, depth + 1)

    def add_geometry(self, geometry: ET.Element, M: np.ndarray, bind: dict[str, str]) -> None:
        mesh = geometry.find("mesh")
        if mesh is None:
            return
        sources: dict[str, np.ndarray] = {}
        for src in mesh.findall("source"):
            acc = src.find("technique_common/accessor")
            stride = int(acc.get("stride", "1")) if acc is not None else 1
            values = _floats(src.find("float_array"))
            sources[src.get("id", "")] = values[: values.size // stride * stride].reshape(
                -1, stride
            )
        vertex_inputs = {
            vert.get("id", ""): {i.get("semantic", ""): _ref(i, "source") for i in vert}
            for vert in mesh.findall("vertices")
        }
        for prim in mesh:
            if prim.tag in self.PRIMITIVES:
                self.add_primitive(prim, sources, vertex_inputs, M, bind)

    def add_primitive(
        self,
        prim: ET.Element,
        sources: dict[str, np.ndarray],
        vertex_inputs: dict[str, dict[str, str]],
        M: np.ndarray,
        bind: dict[str, str],
    ) -> None:
        inputs = prim.findall("input")
        if not inputs:
            return
        stride = max(int(i.get("offset", "0")) for i in inputs) + 1
        positions: np.ndarray | None = None
        normals: np.ndarray | None = None
        pos_off = nrm_off = 0
        for i in inputs:
            semantic, src, off = i.get("semantic"), _ref(i, "source"), int(i.get("offset", "0"))
            if semantic == "VERTEX":
                vin = vertex_inputs.get(src, {})
                positions, pos_off = sources.get(vin.get("POSITION", "")), off
                if "NORMAL" in vin and normals is None:
                    normals, nrm_off = sources.get(vin["NORMAL"]), off
            elif semantic == "NORMAL":
                normals, nrm_off = sources.get(src), off
        idx = _corner_indices(prim, stride)
        if positions is None or len(idx) == 0:
            return
        # one vertex per (position, normal) pair of the corners
        pi = idx[:, pos_off]
        ni = idx[:, nrm_off] if normals is not None else np.zeros_like(pi)
        unique, inverse = np.unique(pi * (int(ni.max()) + 1) + ni, return_inverse=True)
        first = np.zeros(len(unique), dtype=int)
        first[inverse[::-1]] = np.arange(len(pi))[::-1]  # a corner of each vertex
        pos = positions[pi[first], :3] @ (M[:3, :3] * self.unit).T + M[:3, 3] * self.unit
        faces = inverse.reshape(-1, 3)
        if normals is not None:
            nrm = normals[ni[first], :3] @ np.linalg.inv(M[:3, :3])  # the inverse transpose
            nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
        else:
            nrm = _vertex_normals(pos, faces)
        symbol = prim.get("material", "")
        rgb = self.material_rgb.get(bind.get(symbol, symbol), COLLADA_DEFAULT_RGB)
        self.parts.append((pos, nrm, faces, np.tile(rgb, (len(pos), 1))))


def collada_mesh(path: str | Path) -> ShadedMeshGeometry | None:
    """A Collada (.dae) file as one mesh, each triangle in its material's diffuse colour.

    meshcat's viewer (0.3.2) loads a Collada file whose meshes have several
    materials with parts of it missing (it merges the meshes, and drops the
    materials of those with more than one: the UR5's links), so visual
    meshes go to it as plain triangles instead: positions, the file's
    normals and a colour per vertex.  Node transforms and the file's unit
    are applied; the up axis is not (as URDF tools read meshes).  Textures
    are not read: their triangles take :data:`COLLADA_DEFAULT_RGB`.

    Returns:
        The mesh, or None when the file holds no triangles this reader
        understands (``<triangles>``, ``<polylist>``, ``<polygons>``).

    Raises:
        OSError, ET.ParseError, ValueError: The file cannot be read or parsed.
    """
    reader = _Collada(path)
    reader.read()
    parts = reader.parts
    if not parts:
        return None
    offsets = np.cumsum([0] + [len(part[0]) for part in parts[:-1]])
    return ShadedMeshGeometry(
        np.concatenate([part[0] for part in parts]),
        np.concatenate([part[2] + o for part, o in zip(parts, offsets, strict=True)]),
        np.concatenate([part[1] for part in parts]),
        np.concatenate([part[3] for part in parts]),
    )


def _fan(polygon: np.ndarray) -> np.ndarray:
    """The corners of the fan triangulation of one polygon's ``(k, stride)`` index rows."""
    k = len(polygon)
    if k < 3:
        return np.zeros((0, polygon.shape[1]), dtype=int)
    j = np.arange(1, k - 1)
    return polygon[np.stack([np.zeros_like(j), j, j + 1], axis=1).reshape(-1)]


def _vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals of a triangle mesh."""
    v = vertices[faces]
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    out = np.zeros_like(vertices)
    for c in range(3):
        np.add.at(out, faces[:, c], n)
    return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-12)


class _Visualizer(MeshcatVisualizer):
    """Pinocchio's meshcat visualizer, but Collada visuals go as :func:`collada_mesh` meshes."""

    def loadViewerGeometryObject(self, geometry_object, geometry_type, color=None):  # noqa: N802
        path = str(geometry_object.meshPath)
        if geometry_type == pin.GeometryType.VISUAL and path.lower().endswith(".dae"):
            try:
                mesh = collada_mesh(path)
            except (OSError, ET.ParseError, ValueError, IndexError, KeyError):
                mesh = None  # left to Pinocchio's loader
            if mesh is not None:
                rgba = geometry_object.meshColor if color is None else color
                material = mg.MeshPhongMaterial(color=0xFFFFFF, vertexColors=True)
                if geometry_object.overrideMaterial or color is not None:  # the URDF's colour
                    material = mg.MeshPhongMaterial(color=_color_int(rgba))
                if float(rgba[3]) != 1.0:
                    material.transparent, material.opacity = True, float(rgba[3])
                node = self.viewer[self.getViewerNodeName(geometry_object, geometry_type)]
                node.set_object(mesh, material)
                return
        super().loadViewerGeometryObject(geometry_object, geometry_type, color)


def _hidden_points(eye: np.ndarray, points: np.ndarray, obstacles: Sequence[Any]) -> int:
    """How many of ``points`` a bounded obstacle hides from ``eye`` (Coal, the sight lines)."""
    shapes = []
    for ob in obstacles:
        if ob.shape in ("halfspace", "circle"):
            continue
        shape, placement = obstacle_geometry(ob)
        shapes.append((shape, coal.Transform3s(placement.rotation, placement.translation)))
    if not shapes:
        return 0
    request = coal.CollisionRequest()
    hidden = 0
    for point in np.asarray(points, dtype=float):
        v = point - eye
        length = float(np.linalg.norm(v))
        reach = length - min(0.02, 0.1 * length)  # short of the point: it may touch a face
        if reach <= 0:
            continue
        axis = v / length
        rotation = np.asarray(pin.Quaternion.FromTwoVectors(_Z, axis).matrix())
        sight = coal.Capsule(1e-4, reach)
        where = coal.Transform3s(rotation, eye + 0.5 * reach * axis)
        for shape, placement in shapes:
            if coal.collide(sight, where, shape, placement, request, coal.CollisionResult()):
                hidden += 1
                break
    return hidden


def _color_int(rgba: Sequence[float]) -> int:
    return int(rgba[0] * 255) * 65536 + int(rgba[1] * 255) * 256 + int(rgba[2] * 255)


def spatial_collision_model(robot: Robot, result: LoadedResult) -> CollisionModel:
    """The geometry a spatial plan's verification checks, for the result's robot.

    As :func:`planner.task.problem.build_problem` builds it: the convex hulls
    of the URDF's collision meshes (:func:`planner.model.fitting.convex_geometry_model`),
    the scenario's obstacles, and the self-collision pairs less the SRDF's
    disabled ones.
    """
    from planner.task.problem import spatial_collision

    exact, _ = spatial_collision(result.scenario, robot, num_threads=1, search=False)
    return exact


#: Rotation taking meshcat's cylinder axis (+y) to Coal's (+z).
_Y_TO_Z = tf.rotation_matrix(math.pi / 2.0, [1.0, 0.0, 0.0])


def _solid(
    ob: Any, grow: float, floor: tuple[np.ndarray, float, float] | None
) -> tuple[mg.Geometry, np.ndarray]:
    """The meshcat geometry of a spatial obstacle, grown by ``grow`` [m], and its 4x4 placement.

    ``floor`` is (centre, width, thickness) [m] of a halfspace's slab: the
    centre a point of the workspace (projected onto the surface), the slab
    a square of that width under the surface.
    """
    _, placement = obstacle_geometry(ob)
    M = placement.homogeneous
    if ob.shape == "sphere":
        return mg.Sphere(float(ob.radius) + grow), M
    if ob.shape == "box":
        return mg.Box([float(v) + 2.0 * grow for v in ob.size]), M
    if ob.shape == "cylinder":
        geom = mg.Cylinder(float(ob.length) + 2.0 * grow, float(ob.radius) + grow)
        return geom, M @ _Y_TO_Z
    if ob.shape == "capsule":
        return createCapsule(float(ob.length), float(ob.radius) + grow), M
    assert ob.shape == "halfspace" and floor is not None
    centre, width, thickness = floor
    R, p = M[:3, :3], M[:3, 3]
    local = R.T @ (np.asarray(centre) - p)
    local[2] = -0.5 * thickness + grow  # the slab's top is the surface (a hair above: grown)
    T = M.copy()
    T[:3, 3] = p + R @ local
    return mg.Box([width + 2.0 * grow, width + 2.0 * grow, thickness]), T


class ReplayScene:
    """The replay of one result: geometry, frames, camera, and meshcat output.

    Args:
        result: The checked result (see :func:`planner.output.replay.load_result`).
        fps: Animation frames per second of plan time.
        contact_substeps: Contact checks per frame (see :func:`contact_flags`).

    Raises:
        ResultError: The URDF does not match the trajectory.
        ModelError: The URDF (or a mesh it names) is unusable.
    """

    def __init__(
        self,
        result: LoadedResult,
        fps: float = DEFAULT_FPS,
        contact_substeps: int = DEFAULT_CONTACT_SUBSTEPS,
    ) -> None:
        if not (math.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be > 0, got {fps}")
        self.result = result
        self.fps = float(fps)
        sc = result.scenario
        #: a spatial plan (an arm among solids), else a planar one
        self.spatial = bool(sc.spatial)
        self.robot: Robot = result.robot()
        model = self.robot.model
        if self.spatial:
            self.collision = spatial_collision_model(self.robot, result)
            # the highlights: the link (and base) hulls, not the obstacles (drawn apart)
            self.highlight_model = pin.GeometryModel()
            gm = self.collision.geometry_model
            for gid in sorted({*self.collision.geometry_link, *self.collision.base_geometries}):
                self.highlight_model.addGeometryObject(pin.GeometryObject(gm.geometryObjects[gid]))
        else:
            self.collision = CollisionModel(
                self.robot, sc.obstacles, sc.robot.link_radius, num_threads=1
            )
            self.highlight_model = self.collision.geometry_model
        try:
            self.visual_model = pin.buildGeomFromUrdf(
                model, str(result.urdf_path), pin.GeometryType.VISUAL, None, mesh_dirs(self.robot)
            )
        except Exception as exc:  # Pinocchio raises ValueError/RuntimeError
            raise ModelError(
                str(result.urdf_path), f"cannot load its <visual> geometry: {exc}"
            ) from exc
        self._data = model.createData()
        self._vdata = pin.GeometryData(self.visual_model)
        self._cdata = pin.GeometryData(self.highlight_model)

        times = frame_times(result.duration, self.fps)
        q = self.q_at(times)
        contact = contact_flags(self.collision, self.q_at, times, contact_substeps)
        if self.spatial:
            self.frames = ReplayFrames(
                times=times,
                q=q,
                ee=self.ee_positions(q),
                contact=contact,
                n_obstacles=self.collision.n_obstacles,
            )
        else:
            self.frames = ReplayFrames(times=times, q=q, ee=self.ee_positions(q), contact=contact)
        dense_t = np.linspace(0.0, result.duration, 401)
        self.path = self.ee_positions(self.q_at(dense_t))
        # the scenario's start position, or (a start configuration) E at t = 0
        self.start_marker = (
            to_model_point(np.asarray(sc.start.position))
            if sc.start.position is not None
            else self.path[0].copy()
        )
        goal = np.asarray(sc.goal.position, dtype=float)
        self.goal_marker = goal.copy() if self.spatial else to_model_point(goal)
        self.via_markers = self.ee_positions(self.q_at(result.via_times))
        #: the arm's size [m]: what the spatial markers and path are scaled to
        self.reach = float(np.sum(self.robot.link_lengths))
        if self.spatial:
            self.workspace = self._workspace_points(q)
            self.camera = self._fit_spatial_camera()
        else:
            self.camera = self._fit_camera(q)
        self.viz: MeshcatVisualizer | None = None
        self._shown: dict[str, bool] = {}

    # ----------------------------------------------------------------- model
    def q_at(self, t: np.ndarray) -> np.ndarray:
        """Joint angles ``(K, n)`` [rad] at times ``(K,)`` [s]."""
        return self.result.trajectory.at(np.asarray(t, dtype=float)).q[0]

    def ee_positions(self, q: np.ndarray) -> np.ndarray:
        """End-effector positions ``(K, 3)`` in the model frame [m]."""
        model, data, fid = self.robot.model, self._data, self.robot.ee_frame_id
        out = np.zeros((len(q), 3))
        for k, qk in enumerate(q):
            pin.framesForwardKinematics(model, data, qk)
            out[k] = data.oMf[fid].translation
        return out

    def joint_positions(self, q: np.ndarray) -> np.ndarray:
        """Every joint origin and the end effector, ``(K * (n + 1), 3)`` [m], for ``(K, n)`` q."""
        model, data = self.robot.model, self._data
        pts: list[np.ndarray] = []
        for qk in q:
            pin.framesForwardKinematics(model, data, qk)
            pts.extend(data.oMi[j].translation for j in range(1, model.njoints))
            pts.append(data.oMf[self.robot.ee_frame_id].translation)
        return np.array(pts)

    def _fit_camera(self, q: np.ndarray, aspect: float = 4.0 / 3.0) -> Camera:
        """A camera in front of the plane (on -Y, slightly above and to the side)."""
        pts = [
            self.joint_positions(q),
            np.zeros((1, 3)),
            self.path,
            self.start_marker[None],
            self.goal_marker[None],
        ]
        for ob in self.result.scenario.obstacles:
            c = to_model_point(np.asarray(ob.center))
            pts.append(c + ob.radius * np.array([[1, 0, 0], [-1, 0, 0], [0, 0, 1], [0, 0, -1]]))
        p = np.concatenate(pts)
        lo, hi = p.min(axis=0) - 0.3, p.max(axis=0) + 0.3
        lo[2] -= 0.12 * (hi[2] - lo[2])  # room for the HTML page's control bar
        target = 0.5 * (lo + hi)
        target[1] = 0.0
        half = max(0.5 * (hi[2] - lo[2]), 0.5 * (hi[0] - lo[0]) / aspect)
        dist = half / math.tan(math.radians(CAMERA_FOV) / 2.0) + 0.6
        az, el = math.radians(8.0), math.radians(6.0)
        direction = np.array(
            [math.sin(az) * math.cos(el), -math.cos(az) * math.cos(el), math.sin(el)]
        )
        return Camera(target=target, eye=target + dist * direction)

    def _workspace_points(self, q: np.ndarray) -> np.ndarray:
        """Spatial scenes: points the view must hold (world frame) [m].

        The joint origins and the end effector at every frame, the path, the
        markers, and the corners of every bounded obstacle's box (not the
        halfspaces: they have no end).
        """
        signs = np.array([[(b >> i & 1) * 2 - 1 for i in range(3)] for b in range(8)], float)
        pts = [
            self.joint_positions(q),
            self.path,
            self.start_marker[None],
            self.goal_marker[None],
            self.via_markers.reshape(-1, 3),
            self._visual_corners(q[:: max(1, len(q) // 24)], signs),
        ]
        for ob in self.result.scenario.obstacles:
            if ob.shape == "halfspace":
                continue
            if ob.shape == "sphere":
                half = np.full(3, float(ob.radius or 0.0))
            elif ob.shape == "box":
                half = 0.5 * np.asarray(ob.size, dtype=float)
            else:  # cylinder, capsule: along z
                r, h = float(ob.radius or 0.0), 0.5 * float(ob.length or 0.0)
                half = np.array([r, r, h + (r if ob.shape == "capsule" else 0.0)])
            _, placement = obstacle_geometry(ob)
            corners = (signs * half) @ np.asarray(placement.rotation).T
            pts.append(corners + np.asarray(placement.translation))
        return np.concatenate(pts)

    def _visual_corners(self, q: np.ndarray, signs: np.ndarray) -> np.ndarray:
        """The corners of the visual geometries' boxes at the configurations ``q`` [m]."""
        model, data = self.robot.model, self._data
        gm, gd = self.visual_model, self._vdata
        boxes = []
        for obj in gm.geometryObjects:
            try:
                obj.geometry.computeLocalAABB()
                box = obj.geometry.aabb_local
                lo, hi = np.asarray(box.min_, dtype=float), np.asarray(box.max_, dtype=float)
            except (AttributeError, RuntimeError):
                lo = hi = np.zeros(3)
            if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
                lo = hi = np.zeros(3)
            centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
            boxes.append(centre + signs * half * np.asarray(obj.meshScale, dtype=float))
        out = []
        for qk in q:
            pin.forwardKinematics(model, data, qk)
            pin.updateGeometryPlacements(model, data, gm, gd)
            for gid, corners in enumerate(boxes):
                M = gd.oMg[gid]
                out.append(corners @ np.asarray(M.rotation).T + np.asarray(M.translation))
        return np.concatenate(out) if out else np.zeros((0, 3))

    def _fit_spatial_camera(self, aspect: float = 4.0 / 3.0) -> Camera:
        """Spatial scenes: a camera above and behind the arm, turned aside, that sees it all.

        Behind: opposite the horizontal direction from the base to the task
        (the start and goal of the end effector), turned to one side by the
        first of :data:`SPATIAL_CAMERA_AZIMUTHS` (45 degrees) and raised by
        :data:`SPATIAL_CAMERA_ELEVATION`; far enough that every
        :meth:`_workspace_points` point lies in the view (leaving room for
        the HTML page's control bar).  Where obstacles hide some of the path
        and markers from there (a shelf's side board), the other azimuths are
        tried in turn, and the camera looks from where they hide the least.
        """
        base = self.joint_positions(self.frames.q[:1])[0]
        task = 0.5 * (self.start_marker + self.goal_marker) - base
        u = np.array([task[0], task[1]])
        u = u / np.linalg.norm(u) if np.linalg.norm(u) > 1e-6 else np.array([1.0, 0.0])
        sights = np.concatenate(
            [
                self.path[::10],
                self.via_markers.reshape(-1, 3),
                [self.start_marker, self.goal_marker],
            ]
        )
        best: tuple[int, Camera] | None = None
        for azimuth in SPATIAL_CAMERA_AZIMUTHS:
            camera = self._spatial_camera(-u, azimuth, SPATIAL_CAMERA_ELEVATION, aspect)
            hidden = _hidden_points(camera.eye, sights, self.result.scenario.obstacles)
            if best is None or hidden < best[0]:
                best = (hidden, camera)
            if hidden == 0:
                break
        assert best is not None
        return best[1]

    def _spatial_camera(
        self, back: np.ndarray, azimuth: float, elevation: float, aspect: float
    ) -> Camera:
        """The camera looking from horizontal direction ``back`` turned by ``azimuth`` [deg].

        Fitted so that every :meth:`_workspace_points` point lies within the
        view's middle (the normalized device coordinates in
        :data:`SPATIAL_VIEW_BOX`: the control bar covers the bottom).
        """
        p = self.workspace
        a, el = math.radians(azimuth), math.radians(elevation)
        h = np.array(
            [
                math.cos(a) * back[0] - math.sin(a) * back[1],
                math.sin(a) * back[0] + math.cos(a) * back[1],
            ]
        )
        d = np.array([math.cos(el) * h[0], math.cos(el) * h[1], math.sin(el)])  # target -> eye
        right = np.cross(-d, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, -d)
        tan_v = math.tan(math.radians(CAMERA_FOV) / 2.0)
        tan_h = tan_v * aspect
        x_lo, x_hi, y_lo, y_hi = SPATIAL_VIEW_BOX
        target = 0.5 * (p.min(axis=0) + p.max(axis=0))
        size = float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))
        dist = max(size / tan_v, 0.5 * self.reach)
        for _ in range(12):  # perspective: shift and scale until the points fill the box
            rel = p - (target + dist * d)
            depth = np.maximum(rel @ -d, 1e-3)
            x = (rel @ right) / (depth * tan_h)
            y = (rel @ up) / (depth * tan_v)
            mean_depth = float(np.mean(depth))
            shift_x = 0.5 * (x.max() + x.min()) - 0.5 * (x_lo + x_hi)
            shift_y = 0.5 * (y.max() + y.min()) - 0.5 * (y_lo + y_hi)
            target = target + right * shift_x * mean_depth * tan_h
            target = target + up * shift_y * mean_depth * tan_v
            grow = max((x.max() - x.min()) / (x_hi - x_lo), (y.max() - y.min()) / (y_hi - y_lo))
            dist *= grow
            if abs(grow - 1.0) < 1e-3 and abs(shift_x) < 1e-3 and abs(shift_y) < 1e-3:
                break
        return Camera(target=target, eye=target + dist * d)

    # ------------------------------------------------------------ placements
    def _node(self, obj: pin.GeometryObject, kind: pin.GeometryType) -> str:
        assert self.viz is not None
        return self.viz.getViewerNodeName(obj, kind)

    def placements(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Meshcat transforms (4x4) of the moving visuals and capsules at ``q``.

        Keys are node names relative to the replay root; the same transforms
        as Pinocchio's ``MeshcatVisualizer.display`` sends.
        """
        model, data = self.robot.model, self._data
        pin.forwardKinematics(model, data, q)
        out = {}
        for gm, gd, kind in (
            (self.visual_model, self._vdata, pin.GeometryType.VISUAL),
            (self.highlight_model, self._cdata, pin.GeometryType.COLLISION),
        ):
            pin.updateGeometryPlacements(model, data, gm, gd)
            for gid, obj in enumerate(gm.geometryObjects):
                if obj.parentJoint == 0:
                    continue
                out[self._node(obj, kind)] = applyScalingOnHomegeneousTransform(
                    gd.oMg[gid].homogeneous, obj.meshScale
                )
        return out

    def visibility(self, k: int) -> dict[str, bool]:
        """Which contact highlights are shown at frame ``k`` (node -> visible).

        A link in contact shows its (red) Coal capsule (spatial plans: its
        convex hulls; the base's, when a link touches the base); an obstacle
        in contact is swapped for a red copy.
        """
        assert self.viz is not None
        gm = self.collision.geometry_model
        links = self.frames.link_contact[k]
        obst = self.frames.obstacle_contact[k]
        out = {}
        if self.spatial:
            base = bool(self.frames.base_contact[k])
            for obj in self.highlight_model.geometryObjects:
                j = int(obj.parentJoint)
                out[self._node(obj, pin.GeometryType.COLLISION)] = (
                    bool(links[j - 1]) if j > 0 else base
                )
        else:
            for i in range(self.robot.nq):
                obj = gm.geometryObjects[gm.getGeometryId(f"link{i + 1}")]
                out[self._node(obj, pin.GeometryType.COLLISION)] = bool(links[i])
        for j in range(len(obst)):
            out[f"obstacles/obstacle{j + 1}"] = not bool(obst[j])
            out[f"obstacles/obstacle{j + 1}_contact"] = bool(obst[j])
        return out

    # --------------------------------------------------------------- meshcat
    def load(self, vis: meshcat.Visualizer) -> MeshcatVisualizer:
        """Put the scene into a meshcat visualizer and show frame 0.

        Args:
            vis: A meshcat visualizer (live, or over a :class:`RecordingWindow`).

        Returns:
            The Pinocchio visualizer driving the arm.
        """
        root = vis[ROOT]
        vis["/Background"].set_property("top_color", list(BACKGROUND[0]))
        vis["/Background"].set_property("bottom_color", list(BACKGROUND[1]))
        vis["/Grid"].set_property("visible", False)
        vis["/Axes"].set_property("visible", False)
        camera = vis["/Cameras/default/rotated/<object>"]
        camera.set_property("fov", float(self.camera.fov))
        camera.set_property("position", self.camera.local_position)
        root.set_transform(tf.translation_matrix(-np.asarray(self.camera.target)))

        viz = _Visualizer(self.robot.model, self.highlight_model, self.visual_model)
        with _quiet_warnings():
            viz.initViewer(viewer=root)
            viz.loadViewerModel(rootNodeName=ROBOT_NODE, collision_color=list(CONTACT_RGBA))
        self.viz = viz
        viz.displayCollisions(True)

        if self.spatial:
            self._load_spatial(root)
            self._shown = {}
            self.show(vis, 0)
            return viz
        for obj in self.collision.geometry_model.geometryObjects:
            if obj.parentJoint == 0:  # Coal's obstacle cylinders: drawn below instead
                root[self._node(obj, pin.GeometryType.COLLISION)].set_property("visible", False)
        for j, ob in enumerate(self.result.scenario.obstacles):
            assert ob.radius is not None  # a circle
            place = tf.translation_matrix(to_model_point(np.asarray(ob.center)))
            for suffix, color, grow in (
                ("", OBSTACLE_COLOR, 0.0),
                ("_contact", _color_int(CONTACT_RGBA), 0.003),
            ):
                node = root[f"obstacles/obstacle{j + 1}{suffix}"]
                node.set_object(
                    mg.Cylinder(OBSTACLE_DISPLAY_DEPTH + grow, float(ob.radius) + grow),
                    mg.MeshLambertMaterial(color=color),
                )
                node.set_transform(place)
        root["path"].set_object(
            _ribbon(self.path, PATH_WIDTH), mg.MeshBasicMaterial(color=PATH_COLOR)
        )
        markers = [("start", self.start_marker, START_COLOR)]
        markers += [(f"via{i + 1}", p, VIA_COLOR) for i, p in enumerate(self.via_markers)]
        markers.append(("goal", self.goal_marker, GOAL_COLOR))
        for name, p, color in markers:
            node = root[f"markers/{name}"]
            node.set_object(mg.Sphere(MARKER_RADIUS), mg.MeshLambertMaterial(color=color))
            node.set_transform(tf.translation_matrix(p))
        self._shown = {}
        self.show(vis, 0)
        return viz

    def _load_spatial(self, root: meshcat.Visualizer) -> None:
        """The spatial scene's obstacles, path and markers (below the replay root)."""
        scale = self.reach
        p = self.workspace
        centre = 0.5 * (p.min(axis=0) + p.max(axis=0))
        width = float(np.max(p.max(axis=0) - p.min(axis=0))) + 2.0 * FLOOR_MARGIN_SCALE * scale
        floor = (centre, width, FLOOR_THICKNESS_SCALE * scale)
        for j, ob in enumerate(self.result.scenario.obstacles):
            base_color = FLOOR_COLOR if ob.shape == "halfspace" else SOLID_COLOR
            for suffix, color, grow in (
                ("", base_color, 0.0),
                ("_contact", _color_int(CONTACT_RGBA), 0.002),
            ):
                geometry, matrix = _solid(ob, grow, floor)
                node = root[f"obstacles/obstacle{j + 1}{suffix}"]
                node.set_object(geometry, mg.MeshLambertMaterial(color=color))
                node.set_transform(matrix)
        tube = _tube(self.path, SPATIAL_PATH_SCALE * scale)
        if tube is not None:
            root["path"].set_object(tube, mg.MeshBasicMaterial(color=PATH_COLOR))
        markers = [("start", self.start_marker, START_COLOR)]
        markers += [(f"via{i + 1}", q, VIA_COLOR) for i, q in enumerate(self.via_markers)]
        markers.append(("goal", self.goal_marker, GOAL_COLOR))
        radius = SPATIAL_MARKER_SCALE * scale
        for name, point, color in markers:
            node = root[f"markers/{name}"]
            node.set_object(mg.Sphere(radius), mg.MeshLambertMaterial(color=color))
            node.set_transform(tf.translation_matrix(point))

    def show(self, vis: meshcat.Visualizer, k: int) -> None:
        """Move the live scene to frame ``k`` (only changed highlights are sent)."""
        assert self.viz is not None, "call load() first"
        self.viz.display(self.frames.q[k])
        root = vis[ROOT]
        for node, visible in self.visibility(k).items():
            if self._shown.get(node) != visible:
                root[node].set_property("visible", visible)
                self._shown[node] = visible

    def animation(self, vis: meshcat.Visualizer) -> Animation:
        """The keyframe animation of the whole motion (after :meth:`load`).

        Every track has a key at every frame, so all clips share one duration;
        key ``k`` is at ``times[k]`` seconds (frame number ``times[k] * fps``).
        """
        anim = Animation(default_framerate=self.fps)
        root = vis[ROOT]
        for k, (t, q) in enumerate(zip(self.frames.times, self.frames.q, strict=True)):
            frame = anim.at_frame(root, float(t) * self.fps)
            for node, matrix in self.placements(q).items():
                frame[node].set_transform(matrix)
            for node, visible in self.visibility(k).items():
                frame[node].set_property("visible", "boolean", visible)
        return anim


@contextlib.contextmanager
def _quiet_warnings():
    """Pinocchio warns about meshcat features 0.3.2 lacks; keep the output quiet."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        yield


# ------------------------------------------------------------------- HTML

_STYLE = """
html, body { margin: 0; height: 100%; overflow: hidden;
  font: 13px/1.35 system-ui, -apple-system, "Segoe UI", sans-serif; }
#meshcat-pane { width: 100vw; height: 100vh; overflow: hidden; }
#replay-bar { position: absolute; left: 0; right: 0; bottom: 0; display: flex;
  flex-wrap: wrap; gap: 4px 10px; align-items: center; padding: 6px 10px;
  background: rgba(255, 255, 255, 0.88); border-top: 1px solid #c8ccd2; }
#replay-bar button { min-width: 4.5em; }
#replay-time { flex: 1 1 200px; }
#replay-label { font-variant-numeric: tabular-nums; min-width: 9em; }
#replay-contact { color: #c01010; font-weight: 600; }
.replay-dot { display: inline-block; width: 10px; height: 10px; border-radius: 50%;
  margin: 0 3px 0 6px; vertical-align: -1px; }
#replay-error { position: absolute; top: 35%; left: 10%; right: 10%; text-align: center;
  color: #a00000; font-size: 16px; }
"""

_SCRIPT = r"""
(function () {
  "use strict";
  var data = JSON.parse(document.getElementById("planner-replay-data").textContent);
  var el = function (id) { return document.getElementById(id); };
  function fail(message) {
    var box = el("replay-error");
    box.textContent = message;
    box.hidden = false;
    document.body.setAttribute("data-replay-state", "error");
  }
  function bytes(b64) {
    var bin = atob(b64), out = new Uint8Array(bin.length);
    for (var i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
    return out;
  }
  var viewer;
  try {
    viewer = new MeshCat.Viewer(el("meshcat-pane"));
    data.commands.forEach(function (c) { viewer.handle_command_bytearray(bytes(c)); });
  } catch (e) {
    fail("The 3D view could not start (is WebGL available?): " + e);
    return;
  }
  window.viewer = viewer;
  var anim = viewer.animator, T = data.duration, times = data.times;
  anim.mixer.timeScale = data.speed;
  var shown = 0, wasPlaying = anim.playing, userPaused = false, dragging = false;

  function frameAt(t) {  // last frame whose time is <= t
    var lo = 0, hi = times.length - 1;
    while (lo < hi) {
      var mid = (lo + hi + 1) >> 1;
      if (times[mid] <= t + 1e-9) lo = mid; else hi = mid - 1;
    }
    return lo;
  }
  function seek(t) {
    t = Math.max(0, Math.min(T, t));
    if (!anim.actions.length) return;
    if (anim.playing) { anim.pause(); userPaused = true; }
    if (!anim.actions[0].isScheduled()) { anim.play(); anim.pause(); }
    anim.seek(t);
    anim.display_progress(t);
    shown = t;
    render();
  }
  function play() {
    if (shown >= T - 1e-6) { anim.seek(0); shown = 0; }
    userPaused = false;
    anim.play();
  }
  function pause() { userPaused = true; anim.pause(); }
  function render() {
    var t = shown;
    if (!dragging) el("replay-time").value = t.toFixed(3);
    el("replay-label").textContent = t.toFixed(3) + " / " + T.toFixed(3) + " s";
    el("replay-play").textContent = anim.playing ? "Pause" : "Play";
    el("replay-link").href = "?t=" + t.toFixed(3);
    var c = data.contacts[frameAt(t)];
    el("replay-contact").textContent = c ? "contact: " + c : "";
    document.body.setAttribute("data-replay-time", t.toFixed(3));
    document.body.setAttribute("data-replay-state", anim.playing ? "playing" : "paused");
  }
  function tick() {
    if (anim.playing) shown = Math.min(anim.time, T);
    else if (wasPlaying && !userPaused) shown = T;  // ran to its end
    wasPlaying = anim.playing;
    render();
    requestAnimationFrame(tick);
  }
  el("replay-play").addEventListener("click", function () {
    if (anim.playing) pause(); else play();
    render();
  });
  var slider = el("replay-time");
  slider.addEventListener("input", function () {
    dragging = true;
    seek(parseFloat(slider.value));
  });
  slider.addEventListener("change", function () { dragging = false; render(); });
  el("replay-speed").addEventListener("change", function () {
    var v = parseFloat(el("replay-speed").value);
    if (isFinite(v) && v > 0) anim.mixer.timeScale = v;
  });

  // Embedded by Plan.show (an iframe's srcdoc), a relative link would open the
  // notebook's own page in the frame: there is no URL to link to, so no link.
  if (window.location.href === "about:srcdoc") el("replay-link").hidden = true;
  var q = new URLSearchParams(window.location.search).get("t");
  if (q !== null) {
    var t = parseFloat(q);
    if (isFinite(t)) seek(t);
    else console.warn("planner replay: ignoring ?t=" + q + " (not a number)");
  }
  window.plannerReplay = { seek: seek, play: play, pause: pause, duration: T,
                           time: function () { return shown; } };
  render();
  requestAnimationFrame(tick);
})();
"""


def _viewer_js() -> str:
    """meshcat's bundled viewer script (three.js, msgpack, dat.GUI, ...)."""
    path = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
    try:
        js = path.read_text("utf-8")
    except OSError as exc:
        raise ViewerError(f"meshcat's viewer script is missing: {path}") from exc
    return js.replace("</script", "<\\/script")


def html_document(
    scene: ReplayScene,
    commands: Sequence[bytes],
    speed: float = 1.0,
    title: str = "planner replay",
) -> str:
    """The self-contained HTML page of a replay.

    Args:
        scene: The scene (for the frame times, duration and contact labels).
        commands: msgpack-encoded meshcat commands, applied in order on load.
        speed: Initial playback speed factor.
        title: Page title.

    Returns:
        The HTML text.
    """
    payload = {
        "duration": scene.result.duration,
        "speed": float(speed),
        "times": [round(float(t), 6) for t in scene.frames.times],
        "contacts": scene.frames.labels(),
        "commands": [base64.b64encode(c).decode("ascii") for c in commands],
    }
    data_json = json.dumps(payload, ensure_ascii=True, allow_nan=False).replace("</", "<\\/")
    t_total = scene.result.duration
    legend = "".join(
        f'<span class="replay-dot" style="background:#{c:06x}"></span>{name}'
        for name, c in (
            ("start", START_COLOR),
            ("via", VIA_COLOR),
            ("goal", GOAL_COLOR),
            ("contact", _color_int(CONTACT_RGBA)),
        )
    )
    parts = [
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n',
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n',
        f"<title>{html.escape(title)}</title>\n<style>{_STYLE}</style>\n</head>\n<body>\n",
        '<div id="meshcat-pane"></div>\n',
        '<div id="replay-error" hidden></div>\n',
        '<div id="replay-bar">',
        '<button id="replay-play" type="button">Play</button>',
        f'<input id="replay-time" type="range" min="0" max="{t_total:.6f}" step="0.001" '
        'value="0" aria-label="time [s]">',
        f'<span id="replay-label">0.000 / {t_total:.3f} s</span>',
        '<label>speed <input id="replay-speed" type="number" min="0.05" step="0.05" '
        f'value="{speed:g}" style="width:4.5em"></label>',
        '<a id="replay-link" href="?t=0.000">link to this moment</a>',
        '<span id="replay-contact"></span>',
        f'<span class="replay-legend">{legend}</span>',
        "</div>\n",
        "<script>\n",
        _viewer_js(),
        "\n</script>\n",
        f'<script id="planner-replay-data" type="application/json">{data_json}</script>\n',
        "<script>",
        _SCRIPT,
        "</script>\n</body>\n</html>\n",
    ]
    return "".join(parts)


def _write_atomic(text: str, path: Path) -> Path:
    return write_text_atomic(path, text)


def replay_html(
    result: LoadedResult,
    speed: float = 1.0,
    loop: bool = False,
    fps: float = DEFAULT_FPS,
    scene: ReplayScene | None = None,
) -> str:
    """The replay as one self-contained HTML page (the text :func:`write_html` writes).

    The page needs no server and no network: meshcat's viewer script is
    inlined and the scene and animation are embedded.  It autoplays (once, or
    forever with ``loop``); ``?t=SECONDS`` opens it paused at that time.
    :meth:`planner.Plan.show` embeds it in a notebook cell.

    Args:
        result: The checked result.
        speed: Initial playback speed factor (> 0).
        loop: Repeat the animation forever.
        fps: Animation keyframes per second of plan time.
        scene: A scene already built for ``result`` (built here if ``None``).

    Returns:
        The HTML text.

    Raises:
        ValueError: ``speed`` is not > 0.
    """
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed must be > 0, got {speed}")
    scene = scene or ReplayScene(result, fps=fps)
    window = RecordingWindow()
    vis = meshcat.Visualizer(window=window)
    scene.load(vis)
    vis.set_animation(scene.animation(vis), play=True, repetitions=math.inf if loop else 1)
    name = Path(result.source).name if result.source != "<dict>" else "plan"
    title = f"planner replay: {name} ({result.duration:.2f} s)"
    return html_document(scene, window.commands, speed, title)


def write_html(
    result: LoadedResult,
    path: str | Path,
    speed: float = 1.0,
    loop: bool = False,
    fps: float = DEFAULT_FPS,
    scene: ReplayScene | None = None,
) -> Path:
    """Write the replay as one self-contained HTML file (atomically).

    The file is :func:`replay_html`'s page: no server and no network needed;
    it autoplays (once, or forever with ``loop``); ``?t=SECONDS`` opens it
    paused at that time.

    Args:
        result: The checked result.
        path: Output file.
        speed: Initial playback speed factor (> 0).
        loop: Repeat the animation forever.
        fps: Animation keyframes per second of plan time.
        scene: A scene already built for ``result`` (built here if ``None``).

    Returns:
        The path written.

    Raises:
        ViewerError: The file cannot be written.
        ValueError: ``speed`` is not > 0.
    """
    page = replay_html(result, speed=speed, loop=loop, fps=fps, scene=scene)
    try:
        return _write_atomic(page, Path(path))
    except OSError as exc:
        raise ViewerError(f"cannot write {path}: {exc.strerror or exc}") from exc


# ------------------------------------------------------------------- live


def start_server() -> meshcat.Visualizer:
    """Start a meshcat server on localhost (a child process) and connect to it."""
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            return meshcat.Visualizer()
    except Exception as exc:  # zmq / subprocess errors
        raise ViewerError(f"cannot start the meshcat server: {exc}") from exc


def serve(
    result: LoadedResult,
    speed: float = 1.0,
    loop: bool = False,
    *,
    wait: bool = True,
    hold: bool = True,
    fps: float = DEFAULT_FPS,
    vis: meshcat.Visualizer | None = None,
    out: TextIO | None = None,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> ReplayScene:
    """Replay in a live meshcat viewer on localhost, in real time.

    Prints the viewer's URL, waits for a browser to connect (``wait``), plays
    the motion at ``speed`` times real time (forever with ``loop``), then,
    with ``hold``, keeps the last pose on screen until interrupted.  Ctrl-C
    (``KeyboardInterrupt``) propagates to the caller, which exits; the meshcat
    server child process is stopped at exit.

    Args:
        result: The checked result.
        speed: Playback speed factor (> 0): 2 plays twice as fast.
        loop: Repeat forever.
        wait: Start playing once a browser has connected.
        hold: After the last frame, keep serving until interrupted.
        fps: Frames per second of plan time.
        vis: A connected meshcat visualizer (a server is started if ``None``).
        out: Where messages go (standard output if ``None``).
        clock: Monotonic clock [s] (for tests).
        sleep: Sleep function [s] (for tests).

    Returns:
        The scene (when ``hold`` is false and ``loop`` is false).
    """
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed must be > 0, got {speed}")
    out = out or sys.stdout
    scene = ReplayScene(result, fps=fps)
    own_server = vis is None
    if vis is None:
        vis = start_server()
    try:
        _play_live(scene, vis, speed, loop, wait, hold, out, clock, sleep)
    finally:
        if own_server:
            stop_server(vis)
    return scene


def _play_live(
    scene: ReplayScene,
    vis: meshcat.Visualizer,
    speed: float,
    loop: bool,
    wait: bool,
    hold: bool,
    out: TextIO,
    clock: Callable[[], float],
    sleep: Callable[[float], None],
) -> None:
    vis.delete()
    scene.load(vis)
    url = vis.url()
    print(f"meshcat viewer: {url}", file=out, flush=True)
    if wait:
        print(
            "open it in a browser; playback starts when one connects (Ctrl-C quits)",
            file=out,
            flush=True,
        )
        vis.wait()
    times = scene.frames.times
    duration = float(times[-1])
    while True:
        start = clock()
        shown = -1
        while True:
            t = (clock() - start) * speed
            k = int(np.searchsorted(times, min(t, duration), side="right") - 1)
            if k != shown:
                scene.show(vis, k)
                shown = k
            if t >= duration:
                break
            next_t = times[min(k + 1, len(times) - 1)]
            sleep(max(0.0, min((next_t - t) / speed, 0.1)))
        if not loop:
            break
    if hold:
        print(
            f"finished ({duration:.3f} s of motion); still serving {url} (Ctrl-C quits)",
            file=out,
            flush=True,
        )
        while True:
            sleep(3600.0)


def stop_server(vis: meshcat.Visualizer) -> None:
    """Stop the meshcat server child process that :func:`start_server` started."""
    proc = getattr(vis.window, "server_proc", None)
    if proc is not None and proc.poll() is None:
        proc.kill()
        proc.wait()
