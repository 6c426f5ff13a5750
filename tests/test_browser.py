"""The replay in a real browser: headless Chromium renders the HTML file and the live viewer.

Needs Debian's ``chromium`` package (``apt-get install -y chromium``; .ci/run
installs it).  The tests fail, they do not skip, when it is missing.  Set
``PLANNER_CHROMIUM`` to use another Chromium binary.

Every wait is for a condition (tests/waiting.py: one generous cap), and the
playback is driven by the test: :func:`with_virtual_clock` gives the page a
clock (``performance.now``, which meshcat's animation reads) that moves only
when the test advances it (:meth:`Browser.advance`), so the replay is where
the test put it, however busy the machine is.

WebGL runs on SwiftShader (software): ``--use-angle=swiftshader
--enable-unsafe-swiftshader``.  DNS is disabled
(``--host-resolver-rules``), so a page that needs the network would fail.
"""

from __future__ import annotations

import asyncio
import base64
import dataclasses
import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import umsgpack
from PIL import Image
from plans import COLLIDING_GENES, FREE_GENES
from waiting import CAP, line_of, until

import planner
from planner.cli import main
from planner.output.replay import load_result, replay_data
from planner.output.report import result_dict, write_json
from planner.output.viewer import ReplayScene, write_html

WIDTH, HEIGHT = 800, 600
#: Rows of the screenshot that show the 3D view (below meshcat's "Open
#: Controls" strip, above the replay bar).
VIEW_ROWS = slice(25, 535)

CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--no-default-browser-check",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-extensions",
    "--disable-dev-shm-usage",
    "--hide-scrollbars",
    "--mute-audio",
    "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
    f"--window-size={WIDTH},{HEIGHT}",
]


@pytest.fixture(scope="module")
def chromium() -> str:
    """The Chromium binary; a clear failure (not a skip) when there is none."""
    candidates = [os.environ.get("PLANNER_CHROMIUM"), "chromium", "chromium-browser"]
    for name in candidates:
        if name and (path := shutil.which(name)):
            return path
    pytest.fail(
        "the browser test needs headless Chromium and none was found: install Debian's "
        "package with `apt-get install -y chromium` (or set PLANNER_CHROMIUM to a binary)",
        pytrace=False,
    )


def _run(chromium: str, args: list[str], profile: Path, timeout: float = CAP) -> str:
    cmd = [chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", *args]
    try:
        proc = subprocess.run(
            cmd,
            capture_output=True,
            text=True,
            encoding="utf-8",
            errors="replace",
            timeout=timeout,
        )
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"chromium timed out after {timeout} s: {' '.join(cmd)}", pytrace=False)
        raise AssertionError from exc
    if proc.returncode != 0:
        pytest.fail(f"chromium failed ({proc.returncode}): {proc.stderr[-2000:]}", pytrace=False)
    return proc.stdout


def screenshot(chromium: str, url: str, tmp: Path, name: str):
    """Render ``url`` (``chromium --screenshot``) as an ``(H, W, 3)`` int array."""
    png = tmp / f"{name}.png"
    _run(
        chromium,
        ["--virtual-time-budget=4000", f"--screenshot={png}", url],
        tmp / f"profile-{name}",
    )
    assert png.is_file(), f"chromium wrote no screenshot for {url}"
    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    assert img.shape == (HEIGHT, WIDTH, 3)
    return img


class Browser:
    """Headless Chromium driven over the DevTools protocol (its websocket, via tornado).

    Used where a test must act on the page (click, drag) or wait for a state,
    rather than take one screenshot after a fixed time.
    """

    def __init__(self, chromium: str, profile: Path) -> None:
        profile.mkdir(parents=True, exist_ok=True)
        self._log = open(profile.parent / f"{profile.name}.log", "w")  # noqa: SIM115
        self.proc = subprocess.Popen(
            [
                chromium,
                *CHROMIUM_FLAGS,
                f"--user-data-dir={profile}",
                "--remote-debugging-port=0",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=self._log,
        )
        self._ws = None
        self._loop: asyncio.AbstractEventLoop | None = None
        try:
            self._connect(profile)
        except BaseException:
            self.close()  # never leave a browser behind
            raise

    def _connect(self, profile: Path) -> None:
        port_file = profile / "DevToolsActivePort"

        def started() -> bool:
            if self.proc.poll() is not None:
                pytest.fail(f"chromium exited ({self.proc.returncode}) at start", pytrace=False)
            return port_file.is_file() and bool(port_file.read_text().strip())

        until(started, "chromium's DevTools endpoint")
        port = int(port_file.read_text().split()[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=CAP) as r:
            targets = json.load(r)
        ws_url = next(t["webSocketDebuggerUrl"] for t in targets if t["type"] == "page")
        from tornado.websocket import websocket_connect

        self._loop = asyncio.new_event_loop()

        async def connect():
            return await websocket_connect(ws_url, max_message_size=64 * 2**20)

        self._ws = self._loop.run_until_complete(connect())
        self._id = 0
        self.call(
            "Emulation.setDeviceMetricsOverride",
            width=WIDTH,
            height=HEIGHT,
            deviceScaleFactor=1,
            mobile=False,
        )

    def call(self, method: str, timeout: float = CAP, **params) -> dict:
        """Send one DevTools command and return its result."""
        self._id += 1
        msg_id = self._id

        async def run() -> dict:
            await self._ws.write_message(
                json.dumps({"id": msg_id, "method": method, "params": params})
            )
            while True:
                raw = await self._ws.read_message()
                if raw is None:
                    raise AssertionError("the DevTools connection closed")
                msg = json.loads(raw)
                if msg.get("id") == msg_id:
                    return msg

        msg = self._loop.run_until_complete(asyncio.wait_for(run(), timeout))
        if "error" in msg:
            raise AssertionError(f"{method}: {msg['error']}")
        return msg["result"]

    def js(self, expression: str):
        """Evaluate JavaScript in the page and return its (JSON) value."""
        res = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        if "exceptionDetails" in res:
            raise AssertionError(f"{expression}: {res['exceptionDetails']}")
        return res["result"].get("value")

    def wait_for(self, expression: str, what: str = "") -> None:
        """Poll a JavaScript condition until it holds (tests/waiting.py's cap)."""
        until(lambda: self.js(expression), what or expression)

    def frames(self, n: int) -> None:
        """Return once the page has rendered ``n`` more animation frames."""
        self.call(
            "Runtime.evaluate",
            expression=(
                f"new Promise(r => {{ let k = 0; const f = () => ++k >= {n} ? r(k) :"
                " requestAnimationFrame(f); requestAnimationFrame(f); })"
            ),
            awaitPromise=True,
        )

    def advance(self, seconds: float) -> None:
        """Move the virtual clock of a :func:`with_virtual_clock` page on by ``seconds``.

        Returns once the page has drawn two more frames (it has seen the new time).
        """
        self.js(f"plannerTestClock.advance({1000.0 * seconds!r})")
        self.frames(2)

    def open(self, url: str) -> None:
        self.call("Page.navigate", url=url)
        self.wait_for("document.readyState === 'complete'", what="the page to load")

    def screenshot(self) -> np.ndarray:
        data = self.call("Page.captureScreenshot", format="png")["data"]
        img = np.asarray(Image.open(io.BytesIO(base64.b64decode(data))).convert("RGB"))
        assert img.shape == (HEIGHT, WIDTH, 3), img.shape
        return img.astype(int)

    def close(self) -> None:
        if self._ws is not None:
            self._ws.close()
            self._ws = None
        if self._loop is not None:
            self._loop.close()
            self._loop = None
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()


@pytest.fixture
def browser(chromium, tmp_path):
    b = Browser(chromium, tmp_path / "cdp-profile")
    yield b
    b.close()


#: Put first in a page's <head>: ``performance.now`` (three.js's clock, which
#: meshcat's animator reads at every frame) returns a time that only
#: :meth:`Browser.advance` moves.
_VIRTUAL_CLOCK = (
    "<script>(() => { let ms = 0; performance.now = () => ms;"
    " window.plannerTestClock = { advance: (dt) => { ms += dt; } }; })();</script>"
)


def with_virtual_clock(page: Path) -> Path:
    """A copy of an HTML replay whose clock moves only when the test advances it.

    The replay does not play on by itself between two steps of a test,
    however long the machine takes to draw a frame.
    """
    html = page.read_text("utf-8")
    assert html.count("<head>") == 1
    out = page.with_name(page.stem + "-virtual-clock.html")
    out.write_text(html.replace("<head>", "<head>" + _VIRTUAL_CLOCK, 1), "utf-8")
    return out


def node_position(path: list[str]) -> str:
    """JS: the position of a meshcat scene node (relative to its parent)."""
    return f"viewer.scene_tree.find({json.dumps(path)}).object.position.toArray()"


def link_blue(img: np.ndarray) -> np.ndarray:
    """Pixels of the URDF's link colour (rgba 0.20 0.45 0.80), shaded."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (b - r > 80) & (b - g > 40)


def mass_orange(img: np.ndarray) -> np.ndarray:
    """Pixels of the URDF's mass colour (rgba 0.95 0.55 0.10), shaded."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (r > 190) & (g > 90) & (g < 180) & (b < 90)


def contact_red(img: np.ndarray) -> np.ndarray:
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (r > 180) & (g < 70) & (b < 70)


def near(mask: np.ndarray, xy: np.ndarray, radius: int) -> int:
    """How many pixels of ``mask`` lie within ``radius`` px of ``xy`` (column, row)."""
    x, y = np.round(xy).astype(int)
    win = mask[max(y - radius, 0) : y + radius + 1, max(x - radius, 0) : x + radius + 1]
    return int(win.sum())


def in_view(mask: np.ndarray) -> np.ndarray:
    out = np.zeros_like(mask)
    out[VIEW_ROWS] = mask[VIEW_ROWS]
    return out


@pytest.fixture(scope="module")
def pages(tmp_path_factory):
    """The HTML replays of the free and the colliding plan, with their scenes."""
    tmp = tmp_path_factory.mktemp("pages")
    sc = planner.load_scenario()
    out = {}
    for name, genes in (("free", FREE_GENES), ("colliding", COLLIDING_GENES)):
        path = write_json(replay_data(sc, genes), tmp / f"{name}.json")
        res = load_result(path)
        scene = ReplayScene(res)
        out[name] = (write_html(res, tmp / f"{name}.html", scene=scene), scene, path)
    return out


def _tip_points(scene: ReplayScene, t: float) -> np.ndarray:
    """Model positions of joints 2, 3 and the tool (where the orange masses are)."""
    pts = scene.joint_positions(scene.q_at(np.array([t])))
    return pts[1:]


def test_html_shows_the_arm_where_it_is_at_two_times(chromium, pages, tmp_path):
    page, scene, _ = pages["free"]
    t_a, t_b = 0.5, 3.0
    shot_a = screenshot(chromium, page.as_uri() + f"?t={t_a}", tmp_path, "a")
    shot_b = screenshot(chromium, page.as_uri() + f"?t={t_b}", tmp_path, "b")
    for shot, t in ((shot_a, t_a), (shot_b, t_b)):
        blue = in_view(link_blue(shot))
        assert blue.sum() > 1500, f"no arm at t={t}: {blue.sum()} link-coloured pixels"
        orange = mass_orange(shot)
        for p in scene.camera.project(_tip_points(scene, t), WIDTH, HEIGHT):
            assert near(orange, p, 8) > 10, f"no mass sphere at {p.round()} px at t={t} s"
    # The arm moved: the masses are elsewhere at the other time, and the
    # pixels changed along the arm.
    tips_a = scene.camera.project(_tip_points(scene, t_a), WIDTH, HEIGHT)
    tips_b = scene.camera.project(_tip_points(scene, t_b), WIDTH, HEIGHT)
    tool_a, tool_b = tips_a[-1], tips_b[-1]
    assert np.linalg.norm(tool_a - tool_b) > 60
    assert near(mass_orange(shot_b), tool_a, 4) == 0
    assert near(mass_orange(shot_a), tool_b, 4) == 0
    changed = in_view(np.abs(shot_a - shot_b).sum(axis=2) > 90)
    assert changed.sum() > 2000
    for p in (tool_a, tool_b):
        assert near(changed, p, 10) > 30
    # The static scene did not change: obstacle 3, far from the arm, looks the same.
    ob = scene.result.scenario.obstacles[2]
    centre = scene.camera.project(
        planner.model.robot.to_model_point(np.array(ob.center)), WIDTH, HEIGHT
    )
    assert near(changed, centre, 8) == 0


def test_html_highlights_the_contact(chromium, pages, tmp_path):
    page, scene, _ = pages["colliding"]
    contact_t = float(scene.frames.times[scene.frames.link_contact[:, 2]].mean())
    hit = screenshot(chromium, page.as_uri() + f"?t={contact_t:.3f}", tmp_path, "hit")
    free = screenshot(chromium, page.as_uri() + "?t=1.0", tmp_path, "free")
    red_hit, red_free = in_view(contact_red(hit)), in_view(contact_red(free))
    assert red_free.sum() < 20, "a highlight is shown although nothing touches"
    assert red_hit.sum() > 800, "the link and obstacle in contact are not highlighted"
    obstacle = scene.result.scenario.obstacles[0]
    centre = scene.camera.project(
        planner.model.robot.to_model_point(np.array(obstacle.center)), WIDTH, HEIGHT
    )
    assert near(red_hit, centre, 10) > 200  # obstacle 1 itself is red


def test_html_time_parameter_pauses_there(chromium, pages, tmp_path):
    page, scene, _ = pages["colliding"]
    contact_t = float(scene.frames.times[scene.frames.link_contact[:, 2]][0])
    dom = _run(
        chromium,
        ["--virtual-time-budget=4000", "--dump-dom", page.as_uri() + f"?t={contact_t:.3f}"],
        tmp_path / "profile-dom",
    )
    body = re.search(r"<body[^>]*>", dom).group(0)
    assert 'data-replay-state="paused"' in body, body
    assert f'data-replay-time="{contact_t:.3f}"' in body, body
    assert re.search(r'id="replay-contact"[^>]*>contact: link 3 – obstacle 1<', dom)
    assert f'href="?t={contact_t:.3f}"' in dom  # the link to this moment
    assert 'id="replay-error" hidden' in dom  # WebGL started


@pytest.fixture(scope="module")
def retimed_page(tmp_path_factory):
    """The free plan retimed by TOPP-RA (1000 segments, via point at 0.68 s, not 2.0 s):
    its result (as ``planner plan --retime toppra`` writes the trajectory and the
    ``"retiming"`` block) and its HTML replay."""
    pytest.importorskip("toppra")
    from planner.task.retiming import retime

    tmp = tmp_path_factory.mktemp("retimed")
    sc = planner.load_scenario()
    problem = planner.build_problem(sc)
    r = retime(problem, problem.trajectory(FREE_GENES))
    data = replay_data(sc, FREE_GENES)
    data["trajectory"]["durations"] = r.trajectory.durations[0].tolist()
    data["trajectory"]["coefficients"] = r.trajectory.coefficients[0].tolist()
    data["retiming"] = {"status": "retimed", "via_times": list(r.via_times)}
    res = load_result(write_json(data, tmp / "retimed.json"))
    scene = ReplayScene(res)
    return write_html(res, tmp / "retimed.html", scene=scene), scene, problem, r


def test_retimed_html_shows_the_arm_at_the_via_point_at_the_retimed_time(
    chromium, retimed_page, tmp_path
):
    page, scene, problem, r = retimed_page
    (t_via,) = r.via_times
    np.testing.assert_allclose(scene.q_at(np.array([t_via]))[0], FREE_GENES[:3], atol=1e-9)
    shot = screenshot(chromium, page.as_uri() + f"?t={t_via:.4f}", tmp_path, "retimed")
    orange = mass_orange(shot)
    tips = scene.camera.project(_tip_points(scene, t_via), WIDTH, HEIGHT)
    for p in tips:
        assert near(orange, p, 8) > 10, f"no mass sphere at {p.round()} px at t={t_via} s"
    # the plan in its own (slower) time is elsewhere then: the page plays the retimed motion
    slow = problem.trajectory(FREE_GENES).at(np.array([t_via])).q[0]
    tool = scene.camera.project(scene.joint_positions(slow)[-1:], WIDTH, HEIGHT)[0]
    assert np.linalg.norm(tool - tips[-1]) > 60
    assert near(orange, tool, 4) == 0


def test_html_play_pause_and_time_slider(browser, pages):
    page, scene, _ = pages["free"]
    T = scene.result.duration
    browser.open(with_virtual_clock(page).as_uri())  # its time moves when the test says
    browser.wait_for("window.plannerReplay !== undefined", what="the replay script")
    assert browser.js("viewer.animator.time_scrubber !== null")  # meshcat's own controls too
    assert browser.js("viewer.animator.duration") == pytest.approx(T, abs=1e-6)
    state = "document.body.dataset.replayState"
    now = "plannerReplay.time()"
    # It autoplays, in real time.
    assert browser.js(state) == "playing"
    browser.advance(0.3)
    assert browser.js(now) == pytest.approx(0.3, abs=1e-6)
    assert browser.js(state) == "playing"
    # Pause: the time stops.
    browser.js("document.getElementById('replay-play').click()")
    assert browser.js(state) == "paused"
    assert browser.js("document.getElementById('replay-play').textContent") == "Play"
    t0 = browser.js(now)
    browser.advance(0.5)
    assert browser.js(now) == t0
    # Drag the slider to 2.5 s (a keyframe): the arm is exactly where the plan has it.
    browser.js(
        "(() => { const s = document.getElementById('replay-time');"
        " s.value = '2.5'; s.dispatchEvent(new Event('input')); })()"
    )
    assert browser.js(now) == pytest.approx(2.5)
    assert browser.js(state) == "paused"
    expected = scene.placements(scene.q_at(np.array([2.5]))[0])
    for node in ("robot/visuals/link3_2", "robot/visuals/link2_0", "robot/collisions/link3"):
        got = browser.js(node_position(["meshcat", "replay", *node.split("/")]))
        np.testing.assert_allclose(got, expected[node][:3, 3], atol=1e-5, err_msg=node)
    # Play again, four times as fast: it runs to the end and stops there.
    browser.js(
        "(() => { const v = document.getElementById('replay-speed');"
        " v.value = '4'; v.dispatchEvent(new Event('change')); })()"
    )
    assert browser.js("viewer.animator.mixer.timeScale") == 4
    browser.js("document.getElementById('replay-play').click()")
    assert browser.js(state) == "playing"
    browser.advance(0.8 * (T - 2.5) / 4)  # four times as fast: 80 % of the way to the end
    assert browser.js(now) == pytest.approx(2.5 + 0.8 * (T - 2.5), abs=1e-6)
    assert browser.js(state) == "playing"
    browser.advance(0.4 * (T - 2.5) / 4)  # past the end: it stops there
    assert browser.js(state) == "paused"
    assert browser.js(now) == pytest.approx(T)
    tool = scene.camera.project(scene.frames.ee[-1], WIDTH, HEIGHT)
    assert near(mass_orange(browser.screenshot()), tool, 8) > 10  # the arm is at the goal


def test_live_viewer_serves_the_arm_and_stops_on_ctrl_c(browser, pages):
    _, _, result = pages["free"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "planner", "replay", str(result), "--no-wait", "--loop"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        encoding="utf-8",
    )
    try:
        line = line_of(proc.stdout, "the viewer's URL")  # printed once the scene is served
        m = re.search(r"meshcat viewer: (http://127\.0\.0\.1:\d+/static/)", line)
        assert m, f"no viewer URL printed: {line!r}"
        url = m.group(1)
        browser.open(url)
        goal = json.dumps(["meshcat", "replay", "markers", "goal", "<object>"])
        browser.wait_for(
            f"viewer.scene_tree.find({goal}).object.type === 'Mesh'",
            what="the scene to arrive over the websocket",
        )
        tool = node_position(["meshcat", "replay", "robot", "visuals", "link3_2"])
        p0 = browser.js(tool)
        until(lambda: browser.js(tool) != p0, "the arm to move in the live viewer")
        shot = browser.screenshot()
        blue = in_view(link_blue(shot))
        assert blue.sum() > 1500, f"the live viewer shows no arm ({blue.sum()} px)"
        assert in_view(contact_red(shot)).sum() < 20  # a free plan: nothing highlighted
    finally:
        proc.send_signal(signal.SIGINT)  # what Ctrl-C sends
        try:
            _, err = proc.communicate(timeout=CAP)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            pytest.fail("the viewer did not stop on SIGINT (Ctrl-C)")
    assert proc.returncode == 0, err
    assert "viewer stopped" in err and "Traceback" not in err, err
    with pytest.raises((urllib.error.URLError, ConnectionError)):  # the server is gone
        urllib.request.urlopen(url, timeout=5)


# --------------------------------------------------------------- spatial arms


@pytest.fixture(scope="module")
def ur5_page(tmp_path_factory):
    """A quick UR5 shelf plan (8 x 2 GA, feasible or not) replayed by ``planner replay --html``."""
    tmp = tmp_path_factory.mktemp("ur5")
    sc = planner.load_scenario("builtin:ur5_shelf.toml")
    sc = sc.replace(ga=dataclasses.replace(sc.ga, population=8, generations=2))
    result = write_json(result_dict(planner.plan(sc)), tmp / "result.json")
    page = tmp / "ur5.html"
    assert main(["replay", str(result), "--html", str(page)]) == 0
    return page, ReplayScene(load_result(result)), result


VISUALS = ["meshcat", "replay", "robot", "visuals"]


def _mesh_vertices(browser: Browser) -> dict[str, list[int]]:
    """Vertex counts of the three.js meshes under each visual node of the robot."""
    return browser.js(
        f"Object.fromEntries(viewer.scene_tree.find({json.dumps(VISUALS)}).object.children.map("
        "c => [c.name, c.children.filter(m => m.isMesh && m.geometry.attributes.normal"
        " && m.geometry.attributes.color).map(m => m.geometry.attributes.position.count)]))"
    )


def _arm_at(browser: Browser, t: float) -> tuple[np.ndarray, np.ndarray]:
    """A screenshot at time ``t`` and the arm's pixels: those that change when it is hidden."""
    browser.js(f"plannerReplay.seek({t})")
    shot = browser.screenshot()
    hide = f"viewer.scene_tree.find({json.dumps(VISUALS)}).object.visible"
    browser.js(f"(() => {{ {hide} = false; viewer.set_dirty(); }})()")
    browser.frames(2)
    bare = browser.screenshot()
    browser.js(f"(() => {{ {hide} = true; viewer.set_dirty(); }})()")
    browser.frames(2)
    return shot, in_view(np.abs(shot - bare).sum(axis=2) > 60)


def test_spatial_html_shows_the_ur5_meshes_and_moves_them(browser, ur5_page, tmp_path):
    page, scene, _ = ur5_page
    free = [k for k, label in enumerate(scene.frames.labels()) if not label]  # no red hulls
    a = free[0]
    tool = scene.camera.project(scene.frames.ee, WIDTH, HEIGHT)
    b = max(free, key=lambda k: np.linalg.norm(tool[k] - tool[a]))
    t_a, t_b = float(scene.frames.times[a]), float(scene.frames.times[b])
    browser.open(page.as_uri() + f"?t={t_a:.3f}")
    browser.wait_for("window.plannerReplay !== undefined", what="the replay script")
    assert browser.js("document.getElementById('replay-error').hidden")  # WebGL started
    # The seven links are the UR5's .dae meshes: thousands of vertices each (normals, colours).
    counts = _mesh_vertices(browser)
    assert sorted(counts) == sorted(o.name for o in scene.visual_model.geometryObjects)
    assert all(len(v) == 1 for v in counts.values()), counts
    assert sum(v[0] > 1000 for v in counts.values()) >= 6, counts
    assert sum(v[0] for v in counts.values()) > 50_000, counts
    # The arm covers a region, where the plan has it, and it moves.
    shot_a, arm_a = _arm_at(browser, t_a)
    shot_b, arm_b = _arm_at(browser, t_b)
    Image.fromarray(shot_a.astype(np.uint8)).save(tmp_path / "ur5_a.png")
    for arm, k in ((arm_a, a), (arm_b, b)):
        assert arm.sum() > 3000, f"no arm at frame {k}: {arm.sum()} px"
        assert near(arm, tool[k], 25) > 100, f"no arm around the tool at {tool[k].round()} px"
    assert np.linalg.norm(tool[a] - tool[b]) > 40
    changed = in_view(np.abs(shot_a - shot_b).sum(axis=2) > 90)
    assert changed.sum() > 2000, "the arm does not move"
    assert (arm_a ^ arm_b).sum() > 2000
    # only the arm moved: the shelf, the table, the path and the markers stay
    outside = changed & ~(arm_a | arm_b)
    assert outside.sum() < 0.03 * changed.sum(), (outside.sum(), changed.sum())


def test_spatial_html_is_offline(ur5_page):
    """The meshes are in the file: no URL, no file name, no package:// of the URDF."""
    page_path, scene, _ = ur5_page
    page = page_path.read_text()
    for text in ("package://", "file:", ".dae", ".stl", "ur_description"):
        assert text not in page, text
    assert not re.search(r"<script[^>]*\bsrc\s*=", page, re.I)
    urls = set(re.findall(r"https?://[^\s\"'<>)]+", page))
    assert urls <= {"http://www.w3.org/1999/xhtml"}, urls
    m = re.search(r'<script id="planner-replay-data" type="application/json">(.*?)</script>', page)
    cmds = [umsgpack.unpackb(base64.b64decode(c)) for c in json.loads(m.group(1))["commands"]]

    def strings(x):
        if isinstance(x, str):
            yield x
        elif isinstance(x, dict):
            for v in x.values():
                yield from strings(v)
        elif isinstance(x, list):
            for v in x:
                yield from strings(v)

    assert not [s for c in cmds for s in strings(c) if "://" in s or s.startswith("data:")]
    objects = {c["path"]: c["object"] for c in cmds if c["type"] == "set_object"}
    for obj in scene.visual_model.geometryObjects:  # the triangles themselves, as bytes
        (geometry,) = objects[f"/meshcat/replay/robot/visuals/{obj.name}"]["geometries"]
        attrs = geometry["data"]["attributes"]
        n = len(attrs["color"]["array"].data) // 3  # RGB bytes
        assert n > 1000 and len(attrs["position"]["array"].data) == 12 * n  # float32 x, y, z


def test_live_viewer_serves_the_spatial_arm(browser, ur5_page):
    _, _, result = ur5_page
    proc = subprocess.Popen(
        [sys.executable, "-m", "planner", "replay", str(result), "--no-wait", "--loop"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        encoding="utf-8",
    )
    try:
        line = line_of(proc.stdout, "the viewer's URL")
        m = re.search(r"meshcat viewer: (http://127\.0\.0\.1:\d+/static/)", line)
        assert m, f"no viewer URL printed: {line!r}"
        browser.open(m.group(1))
        goal = json.dumps(["meshcat", "replay", "markers", "goal", "<object>"])
        browser.wait_for(
            f"viewer.scene_tree.find({goal}).object.type === 'Mesh'",
            what="the scene to arrive over the websocket",
        )
        counts = _mesh_vertices(browser)  # sent before the markers
        assert len(counts) == 7 and sum(v[0] > 1000 for v in counts.values()) >= 6, counts
        tool = node_position([*VISUALS, "wrist_3_link_0"])
        p0 = browser.js(tool)
        until(lambda: browser.js(tool) != p0, "the UR5 to move in the live viewer")
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=CAP)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            pytest.fail("the viewer did not stop on SIGINT (Ctrl-C)")
    assert proc.returncode == 0, err
    assert "Traceback" not in err, err
