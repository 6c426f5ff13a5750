"""Replaying a plan in meshcat: a live viewer on localhost, or one HTML file.

The scene, in the model frame (paper (x, y) = model (X, Z), z up; see
:mod:`planner.model.robot`):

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
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import meshcat
import meshcat.geometry as mg
import meshcat.transformations as tf
import numpy as np
import pinocchio as pin
import umsgpack
from meshcat.animation import Animation
from pinocchio.visualize import MeshcatVisualizer
from pinocchio.visualize.meshcat_visualizer import applyScalingOnHomegeneousTransform

from planner.exceptions import ResultError, ViewerError
from planner.files import write_text_atomic
from planner.model.collision import CollisionModel
from planner.model.robot import Robot, to_model_point
from planner.output.replay import LoadedResult

__all__ = [
    "DEFAULT_FPS",
    "Camera",
    "RecordingWindow",
    "ReplayFrames",
    "ReplayScene",
    "ViewerError",
    "contact_flags",
    "frame_times",
    "html_document",
    "replay_html",
    "serve",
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
#: Background gradient (top, bottom), RGB in [0, 1].
BACKGROUND = ((0.98, 0.98, 0.99), (0.82, 0.85, 0.89))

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
        contact: ``(F, n_links, n_obstacles)`` link i touches obstacle k.
    """

    times: np.ndarray
    q: np.ndarray
    ee: np.ndarray
    contact: np.ndarray

    @property
    def link_contact(self) -> np.ndarray:
        """``(F, n_links)``: the link touches some obstacle."""
        return np.asarray(self.contact.any(axis=2))

    @property
    def obstacle_contact(self) -> np.ndarray:
        """``(F, n_obstacles)``: some link touches the obstacle."""
        return np.asarray(self.contact.any(axis=1))

    def labels(self) -> list[str]:
        """Per frame, the contacts as text (``""`` when there is none)."""
        out = []
        for c in self.contact:
            pairs = np.argwhere(c)
            out.append(", ".join(f"link {i + 1} – obstacle {k + 1}" for i, k in pairs))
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


def _color_int(rgba: Sequence[float]) -> int:
    return int(rgba[0] * 255) * 65536 + int(rgba[1] * 255) * 256 + int(rgba[2] * 255)


class ReplayScene:
    """The replay of one result: geometry, frames, camera, and meshcat output.

    Args:
        result: The checked result (see :func:`planner.output.replay.load_result`).
        fps: Animation frames per second of plan time.
        contact_substeps: Contact checks per frame (see :func:`contact_flags`).

    Raises:
        ResultError: The URDF does not match the trajectory.
        ModelError: The URDF is unusable.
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
        self.robot = Robot.from_urdf(result.urdf_path, sc.robot.end_effector)
        if self.robot.nq != result.q_start.shape[0]:
            raise ResultError(
                result.source,
                f"the trajectory has {result.q_start.shape[0]} joints but "
                f"'{result.urdf_path}' has {self.robot.nq}",
            )
        self.collision = CollisionModel(
            self.robot, sc.obstacles, sc.robot.link_radius, num_threads=1
        )
        model = self.robot.model
        self.visual_model = pin.buildGeomFromUrdf(
            model,
            str(result.urdf_path),
            pin.GeometryType.VISUAL,
            None,
            [str(Path(result.urdf_path).parent)],
        )
        self._data = model.createData()
        self._vdata = pin.GeometryData(self.visual_model)
        self._cdata = pin.GeometryData(self.collision.geometry_model)

        times = frame_times(result.duration, self.fps)
        q = self.q_at(times)
        self.frames = ReplayFrames(
            times=times,
            q=q,
            ee=self.ee_positions(q),
            contact=contact_flags(self.collision, self.q_at, times, contact_substeps),
        )
        dense_t = np.linspace(0.0, result.duration, 401)
        self.path = self.ee_positions(self.q_at(dense_t))
        # the scenario's start position, or (a start configuration) E at t = 0
        self.start_marker = (
            to_model_point(np.asarray(sc.start.position))
            if sc.start.position is not None
            else self.path[0].copy()
        )
        self.goal_marker = to_model_point(np.asarray(sc.goal.position))
        self.via_markers = self.ee_positions(self.q_at(result.via_times))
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
            (self.collision.geometry_model, self._cdata, pin.GeometryType.COLLISION),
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

        A link in contact shows its (red) Coal capsule; an obstacle in contact
        is swapped for a red copy.
        """
        assert self.viz is not None
        gm = self.collision.geometry_model
        links = self.frames.link_contact[k]
        obst = self.frames.obstacle_contact[k]
        out = {}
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

        viz = MeshcatVisualizer(self.robot.model, self.collision.geometry_model, self.visual_model)
        with _quiet_warnings():
            viz.initViewer(viewer=root)
            viz.loadViewerModel(rootNodeName=ROBOT_NODE, collision_color=list(CONTACT_RGBA))
        self.viz = viz
        viz.displayCollisions(True)

        for obj in self.collision.geometry_model.geometryObjects:
            if obj.parentJoint == 0:  # Coal's obstacle cylinders: drawn below instead
                root[self._node(obj, pin.GeometryType.COLLISION)].set_property("visible", False)
        for j, ob in enumerate(self.result.scenario.obstacles):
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
