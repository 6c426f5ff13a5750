"""Replay: result loading, contact highlighting, the HTML file and the CLI.

The browser itself is exercised in test_browser.py; here everything is
checked on the data that goes into the page (meshcat commands decoded from
the HTML) and against Coal distances computed independently of the viewer.
"""

from __future__ import annotations

import base64
import dataclasses
import json
import re
from pathlib import Path

import meshcat
import numpy as np
import pytest
import umsgpack
from plans import COLLIDING_GENES, FREE_GENES

import planner
from planner.cli import main
from planner.exceptions import ResultError
from planner.output.replay import load_result, replay_data, result_from_dict
from planner.output.report import result_dict, write_json
from planner.output.viewer import (
    ReplayScene,
    contact_flags,
    frame_times,
    serve,
    write_html,
)
from planner.task.problem import build_problem


@pytest.fixture(scope="module")
def scenario() -> planner.Scenario:
    return planner.load_scenario()


@pytest.fixture(scope="module")
def free_file(scenario, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("free") / "result.json"
    return write_json(replay_data(scenario, FREE_GENES), path)


@pytest.fixture(scope="module")
def colliding_file(scenario, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("colliding") / "result.json"
    return write_json(replay_data(scenario, COLLIDING_GENES), path)


@pytest.fixture(scope="module")
def colliding_scene(colliding_file) -> ReplayScene:
    return ReplayScene(load_result(colliding_file))


def _decode_commands(page: str) -> list[dict]:
    m = re.search(
        r'<script id="planner-replay-data" type="application/json">(.*?)</script>', page, re.S
    )
    assert m, "the replay data block is missing"
    payload = json.loads(m.group(1))
    return payload, [umsgpack.unpackb(base64.b64decode(c)) for c in payload["commands"]]


# ------------------------------------------------------------------ loading


def _tiny_reachable(scenario: planner.Scenario) -> tuple[planner.Scenario, int]:
    """A 6 x 2 GA budget and a seed whose best plan reaches the goal."""
    ga = dataclasses.replace(scenario.ga, population=6, generations=2, elitism=1)
    sc = scenario.replace(ga=ga)
    for seed in range(50):
        if planner.plan(sc, seed=seed).evaluation.reachable:
            return sc, seed
    raise AssertionError("no seed in 0..49 gives a reachable plan")


def test_unreachable_plan_is_a_clear_error(scenario):
    data = replay_data(scenario, FREE_GENES)
    data["indices"]["reachable"] = False
    with pytest.raises(ResultError, match="out of reach: there is no motion to replay"):
        result_from_dict(data)


def test_round_trip_of_a_planned_result(scenario, tmp_path):
    """What `planner plan` writes, replay reads back to the same trajectory."""
    sc, seed = _tiny_reachable(scenario)
    plan = planner.plan(sc, seed=seed)
    path = write_json(result_dict(plan), tmp_path / "result.json")

    res = load_result(path)
    problem = build_problem(sc)
    expected = problem.trajectory(plan.genes)
    t = np.linspace(-0.1, float(expected.total_time[0]) + 0.1, 57)
    np.testing.assert_allclose(res.trajectory.at(t).q, expected.at(t).q, atol=1e-12)
    np.testing.assert_allclose(res.q_start, problem.q_start, atol=1e-12)
    assert res.duration == pytest.approx(float(expected.total_time[0]))
    assert res.scenario == sc
    assert res.urdf_path == sc.urdf_path().resolve()
    assert list(res.genes) == list(problem.chromosome.names)
    np.testing.assert_allclose(list(res.genes.values()), plan.genes)
    assert res.joint_names == problem.robot.joint_names
    assert res.feasible == plan.feasible
    np.testing.assert_allclose(res.via_times, [plan.genes[6]])


def test_replay_data_matches_the_problem(scenario, free_file):
    res = load_result(free_file)
    expected = build_problem(scenario).trajectory(FREE_GENES)
    np.testing.assert_array_equal(res.trajectory.coefficients, expected.coefficients)
    np.testing.assert_array_equal(res.trajectory.durations, expected.durations)
    assert res.feasible is None


def test_truncated_file_is_a_clear_error(free_file, tmp_path):
    text = free_file.read_text()
    bad = tmp_path / "cut.json"
    bad.write_text(text[: len(text) // 2])
    with pytest.raises(ResultError, match=r"not valid JSON \(truncated\?\)") as info:
        load_result(bad)
    assert info.value.path == str(bad)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.update(format="something.else"), "'format' is 'something.else'"),
        (lambda d: d.pop("format"), "'format' is None"),
        (lambda d: d.update(format_version=99), "format_version 99 is newer"),
        (lambda d: d.update(format_version="1"), "'format_version' must be an integer"),
        (lambda d: d.pop("trajectory"), "'trajectory' is missing"),
        (lambda d: d["trajectory"].update(durations=[1.0]), "has shape"),
        (lambda d: d["trajectory"].update(durations=[1.0, -1.0]), "must all be > 0"),
        (lambda d: d["trajectory"]["coefficients"][0][0].__setitem__(0, None), "non-finite"),
        (lambda d: d["trajectory"].update(q_start=[0.0, 0.0, 0.0]), "does not start"),
        (lambda d: d["scenario"]["ga"].update(populaton=3), "bad scenario: .*ga.populaton"),
        (lambda d: d.update(genes={"theta1": "x"}), "'genes' must map"),
    ],
)
def test_invalid_results_are_rejected(free_file, edit, message):
    data = json.loads(free_file.read_text())
    edit(data)
    with pytest.raises(ResultError, match=message):
        result_from_dict(data, "x.json")


def test_missing_urdf_is_a_clear_error(free_file, tmp_path):
    data = json.loads(free_file.read_text())
    data["urdf_path"] = str(tmp_path / "gone.urdf")
    data["scenario"]["robot"]["urdf"] = "also-gone.urdf"
    data["scenario_base_dir"] = str(tmp_path)
    with pytest.raises(ResultError, match="robot URDF not found") as info:
        result_from_dict(data, "x.json")
    assert "gone.urdf" in str(info.value) and "also-gone.urdf" in str(info.value)


def test_moved_result_falls_back_to_the_scenario_urdf(free_file):
    data = json.loads(free_file.read_text())
    data["urdf_path"] = "/nonexistent/planar3r.urdf"
    res = result_from_dict(data)
    assert res.urdf_path == res.scenario.urdf_path()


def test_unreadable_and_non_json_files(tmp_path):
    with pytest.raises(ResultError, match="cannot be read"):
        load_result(tmp_path / "nope.json")
    junk = tmp_path / "junk.json"
    junk.write_text('{"format": NaN}')
    with pytest.raises(ResultError, match="NaN"):
        load_result(junk)
    junk.write_text("[1, 2]")
    with pytest.raises(ResultError, match="not a JSON object"):
        load_result(junk)


# ---------------------------------------------------------------- contacts


def test_frame_times():
    t = frame_times(1.0, 30)
    assert t[0] == 0 and t[-1] == 1.0 and len(t) == 31
    t = frame_times(1.01, 30)
    assert t[-1] == 1.01 and np.all(np.diff(t) <= 1 / 30 + 1e-12) and np.all(np.diff(t) > 0)


def test_contact_frames_match_coal_distances(colliding_scene):
    """Frames flagged at substeps=1 are exactly those where a distance is <= 0."""
    sc = colliding_scene
    times = sc.frames.times
    d = sc.collision.distances(sc.q_at(times))  # independent of contact_flags
    exact = contact_flags(sc.collision, sc.q_at, times, substeps=1)
    np.testing.assert_array_equal(exact, d <= 0)
    # The hand-made plan does collide, and only link 3 with obstacle 1.
    assert exact.any()
    pairs = {(int(i), int(k)) for _, i, k in np.argwhere(exact)}
    assert pairs == {(2, 0)}
    # Sub-sampled flags (the default) contain the exact ones, and every extra
    # flagged frame is next to an exact one (it catches contacts between frames).
    flagged = sc.frames.contact
    assert np.all(flagged >= exact)
    extra = np.argwhere(flagged & ~exact)[:, 0]
    hit = np.flatnonzero(exact.any(axis=(1, 2)))
    assert all(np.min(np.abs(hit - k)) == 1 for k in extra)


def test_contact_catches_a_touch_between_frames(colliding_scene):
    """A contact shorter than a frame still flags its frame."""
    sc = colliding_scene
    dense = np.linspace(0, sc.result.duration, 20001)
    d = sc.collision.distances(sc.q_at(dense)).min(axis=(1, 2))
    inside = dense[d <= 0]
    t0, t1 = inside.min(), inside.max()
    assert t1 - t0 < 0.5  # the hand-made plan grazes the obstacle briefly
    # Two frames 0.52 s apart, straddling the contact: neither frame time is
    # in contact, but the first frame's interval [mid - 0.26, mid] holds t0.
    mid = 0.5 * (t0 + t1)
    times = np.array([mid - 0.26, mid + 0.26])
    assert not contact_flags(sc.collision, sc.q_at, times, substeps=1).any()
    assert contact_flags(sc.collision, sc.q_at, times, substeps=8).any()


def test_free_plan_has_no_highlight(free_file):
    sc = ReplayScene(load_result(free_file))
    assert not sc.frames.contact.any()
    assert all(label == "" for label in sc.frames.labels())


def test_highlight_tracks_in_the_html(colliding_file, tmp_path):
    """The animation shows link 3's capsule and obstacle 1 in red exactly in contact frames."""
    res = load_result(colliding_file)
    scene = ReplayScene(res)
    page = write_html(res, tmp_path / "r.html", scene=scene).read_text()
    payload, cmds = _decode_commands(page)
    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    tracks = {}
    for a in anim["animations"]:
        for tr in a["clip"]["tracks"]:
            tracks[(a["path"], tr["name"])] = tr
    fps = scene.fps
    link = scene.frames.link_contact
    obst = scene.frames.obstacle_contact
    base = "/meshcat/replay/"
    for i in range(3):
        tr = tracks[(base + f"robot/collisions/link{i + 1}", ".visible")]
        assert tr["type"] == "boolean"
        np.testing.assert_allclose([k["time"] / fps for k in tr["keys"]], scene.frames.times)
        assert [k["value"] for k in tr["keys"]] == link[:, i].tolist()
    for j in range(4):
        red = tracks[(base + f"obstacles/obstacle{j + 1}_contact", ".visible")]
        grey = tracks[(base + f"obstacles/obstacle{j + 1}", ".visible")]
        assert [k["value"] for k in red["keys"]] == obst[:, j].tolist()
        assert [k["value"] for k in grey["keys"]] == (~obst[:, j]).tolist()
    assert link[:, 2].any() and not link[:, :2].any()
    assert obst[:, 0].any() and not obst[:, 1:].any()
    # The page's contact labels follow the same frames.
    for k, label in enumerate(payload["contacts"]):
        assert (label == "link 3 – obstacle 1") == bool(link[k, 2])
    # Every position track covers the whole motion, so the clips loop together.
    ends = np.array([tr["keys"][-1]["time"] for tr in tracks.values()])
    np.testing.assert_allclose(ends, res.duration * fps)


# --------------------------------------------------------------------- HTML


def test_html_is_self_contained(free_file, tmp_path):
    out = write_html(load_result(free_file), tmp_path / "sub" / "replay.html")
    page = out.read_text()
    assert sorted(p.name for p in out.parent.iterdir()) == ["replay.html"]  # no temp left
    assert page.startswith("<!DOCTYPE html>")
    assert not re.search(r"<script[^>]*\bsrc\s*=", page, re.I)
    assert not re.search(r"<link\b", page, re.I)
    assert not re.search(r"<(img|iframe|source|video|audio)\b[^>]*\bsrc\s*=", page, re.I)
    assert "fetch(" not in page.split("</script>")[-2]  # our script loads nothing
    urls = set(re.findall(r"https?://[^\s\"'<>)]+", page))
    assert urls <= {"http://www.w3.org/1999/xhtml"}, urls  # XML namespace names only
    assert "new MeshCat.Viewer" in page


def test_html_geometry_comes_from_the_urdf(scenario, tmp_path):
    """Change the URDF: the page's link geometry and colour change with it."""
    urdf = Path(scenario.urdf_path()).read_text()
    urdf = urdf.replace(
        '<cylinder radius="0.04" length="1.2"/>', '<cylinder radius="0.09" length="1.2"/>'
    )
    urdf = urdf.replace('rgba="0.20 0.45 0.80 1.0"', 'rgba="0.10 0.80 0.30 1.0"')
    (tmp_path / "arm.urdf").write_text(urdf)
    sc = scenario.replace(robot=dataclasses.replace(scenario.robot, urdf="arm.urdf"))
    sc = dataclasses.replace(sc, base_dir=str(tmp_path))
    res = result_from_dict(replay_data(sc, FREE_GENES))
    assert res.urdf_path == (tmp_path / "arm.urdf").resolve()
    _, cmds = _decode_commands(write_html(res, tmp_path / "r.html").read_text())
    objects = {c["path"]: c["object"] for c in cmds if c["type"] == "set_object"}
    visuals = sorted(p.rsplit("/", 1)[1] for p in objects if "/robot/visuals/" in p)
    assert visuals == ["base_link_0"] + [f"link{i}_{k}" for i in (1, 2, 3) for k in (0, 1, 2)]
    link1 = objects["/meshcat/replay/robot/visuals/link1_0"]
    assert link1["geometries"][0]["type"] == "CylinderGeometry"
    assert link1["geometries"][0]["radiusTop"] == pytest.approx(0.09)
    assert link1["geometries"][0]["height"] == pytest.approx(1.2)
    assert link1["materials"][0]["color"] == int(0.10 * 255) * 65536 + int(0.80 * 255) * 256 + int(
        0.30 * 255
    )


def test_html_scene_content(colliding_file, tmp_path):
    res = load_result(colliding_file)
    _, cmds = _decode_commands(
        write_html(res, tmp_path / "r.html", speed=2, loop=True).read_text()
    )
    paths = {c["path"] for c in cmds if c["type"] == "set_object"}
    for name in (
        "path",
        "markers/start",
        "markers/via1",
        "markers/goal",
        *(f"obstacles/obstacle{j}" for j in (1, 2, 3, 4)),
    ):
        assert f"/meshcat/replay/{name}" in paths
    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    assert anim["options"] == {"play": True, "repetitions": float("inf")}
    # Markers sit at the scenario's start and goal, the via marker where E is at t1.
    transforms = {
        c["path"]: np.array(c["matrix"]).reshape(4, 4).T
        for c in cmds
        if c["type"] == "set_transform"
    }
    sc = res.scenario
    np.testing.assert_allclose(
        transforms["/meshcat/replay/markers/start"][[0, 2], 3], sc.start.position
    )
    np.testing.assert_allclose(
        transforms["/meshcat/replay/markers/goal"][[0, 2], 3], sc.goal.position, atol=1e-12
    )
    scene = ReplayScene(res)
    np.testing.assert_allclose(
        transforms["/meshcat/replay/markers/via1"][:3, 3],
        scene.ee_positions(scene.q_at(res.via_times))[0],
    )


# ---------------------------------------------------------------- live path


class _FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, dt: float) -> None:
        self.now += max(dt, 1e-3)


def test_live_playback_drives_the_viewer(colliding_file):
    """serve() shows every frame in order and switches the highlights on and off."""
    from planner.output.viewer import RecordingWindow

    window = RecordingWindow()
    vis = meshcat.Visualizer(window=window)
    clock = _FakeClock()
    out = []

    class _Out:
        def write(self, s):
            out.append(s)

        def flush(self):
            pass

    scene = serve(
        load_result(colliding_file),
        speed=2.0,
        wait=False,
        hold=False,
        vis=vis,
        out=_Out(),
        clock=clock,
        sleep=clock.sleep,
    )
    assert clock.now == pytest.approx(scene.result.duration / 2.0, abs=0.05)
    cmds = [umsgpack.unpackb(c) for c in window.commands]
    highlight = [
        c["value"]
        for c in cmds
        if c["type"] == "set_property" and c["path"] == "/meshcat/replay/robot/collisions/link3"
    ]
    assert highlight == [False, True, False]
    tool = [
        c
        for c in cmds
        if c["type"] == "set_transform" and c["path"] == "/meshcat/replay/robot/visuals/link3_2"
    ]
    assert len(tool) >= len(scene.frames.times) - 1
    last = np.array(tool[-1]["matrix"]).reshape(4, 4).T
    np.testing.assert_allclose(last[:3, 3], scene.frames.ee[-1], atol=1e-9)
    assert "meshcat viewer:" in "".join(out)


# ---------------------------------------------------------------------- CLI


def test_cli_replay_html(colliding_file, tmp_path, capsys):
    out = tmp_path / "replay.html"
    assert main(["replay", str(colliding_file), "--html", str(out), "--speed", "0.5"]) == 0
    assert out.is_file() and "wrote" in capsys.readouterr().out
    assert '"speed": 0.5' in out.read_text()


def test_cli_replay_bad_inputs(free_file, tmp_path, capsys):
    cut = tmp_path / "cut.json"
    cut.write_text(free_file.read_text()[:1000])
    assert main(["replay", str(cut), "--html", str(tmp_path / "x.html")]) == 2
    err = capsys.readouterr().err
    assert "planner: error: result" in err and "truncated" in err
    assert not (tmp_path / "x.html").exists()
    for speed in ("0", "-1", "nan", "fast"):
        with pytest.raises(SystemExit) as info:
            main(["replay", str(free_file), "--speed", speed])
        assert info.value.code == 2


def test_cli_plan_writes_the_html(scenario, tmp_path, capsys):
    _, seed = _tiny_reachable(scenario)
    html_path = tmp_path / "out" / "replay.html"
    argv = [
        "plan",
        "--out",
        str(tmp_path / "out"),
        "--population",
        "6",
        "--generations",
        "2",
        "--no-figures",
        "--quiet",
        "--html",
        str(html_path),
        "--seed",
        str(seed),
    ]
    assert main(argv) in (0, 1)
    assert html_path.is_file()
    res = load_result(tmp_path / "out" / "result.json")
    payload, _ = _decode_commands(html_path.read_text())
    assert payload["duration"] == pytest.approx(res.duration)
    assert str(html_path) in capsys.readouterr().out
