"""Plans in Jupyter: the HTML repr, ``Plan.show()`` and the example notebook.

The notebook examples/plan_in_a_notebook.ipynb is executed by nbclient on an
ipykernel that runs this interpreter (a kernelspec written to a temporary
folder on ``JUPYTER_PATH``, so a ``python`` elsewhere on PATH is never used),
and its real outputs are checked: the plan's table, the figures as PNG, the
replay iframe and the scene inside it.
"""

from __future__ import annotations

import base64
import copy
import html
import json
import re
import sys
from pathlib import Path

import nbformat
import numpy as np
import pytest
import umsgpack
from nbclient import NotebookClient
from plans import COLLIDING_GENES, FREE_GENES
from waiting import CAP

import planner
from planner.cli import main
from planner.exceptions import ResultError
from planner.output.report import format_tables, result_dict, write_json
from planner.planning import Plan
from planner.task.verification import violations

NOTEBOOK = Path(__file__).resolve().parents[1] / "examples" / "plan_in_a_notebook.ipynb"
KERNEL = "planner-test-python"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

# ---------------------------------------------------------------- helpers


def _plan(scenario: planner.Scenario, genes: np.ndarray) -> Plan:
    """A hand-made plan (no search): the genes' evaluation and dense verification."""
    problem = planner.build_problem(scenario)
    return Plan(
        scenario=scenario,
        seed=0,
        genes=np.asarray(genes, dtype=float),
        evaluation=planner.evaluate(problem, genes),
        verification=planner.verify(problem, genes),
        history=(),
        evaluations=0,
        candidate_rank=0,
        search_seconds=0.0,
    )


def _cells(fragment: str, tag: str) -> list[str]:
    """Text of every ``<tag>`` cell in an HTML fragment (entities decoded)."""
    found = re.findall(rf"<{tag}\b[^>]*>(.*?)</{tag}>", fragment, re.S)
    return [html.unescape(re.sub(r"<[^>]+>", "", c)).strip() for c in found]


def _table2_html(page: str) -> dict[str, str]:
    """Table 2 of a plan's HTML repr, quantity -> value."""
    body = re.search(r"<tbody>(.*?)</tbody>", page, re.S)
    assert body, page
    cells = _cells(body.group(1), "td")
    assert len(cells) % 2 == 0
    return dict(zip(cells[::2], cells[1::2], strict=True))


def _table2_text(report: str) -> dict[str, str]:
    """Table 2 of the text report (format_tables), quantity -> value."""
    lines = report.split("Table 2: values of the plan\n", 1)[1].split("\n\n", 1)[0]
    return dict(re.split(r"\s{2,}", line.strip()) for line in lines.splitlines())


def _srcdoc(fragment: str) -> str:
    """The page inside the fragment's one ``<iframe srcdoc="...">``."""
    frames = re.findall(r'<iframe srcdoc="([^"]*)"', fragment)
    assert len(frames) == 1, fragment[:300]
    return html.unescape(frames[0])


def _replay_payload(page: str) -> dict:
    m = re.search(
        r'<script id="planner-replay-data" type="application/json">(.*?)</script>', page, re.S
    )
    assert m, "the replay data block is missing"
    return json.loads(m.group(1))


_UUID = re.compile(r"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}")


def _numbered_uuids(value, seen: dict[str, str]):
    """meshcat commands with their random uuids numbered in order of appearance
    (two builds of one scene then compare equal, references between objects kept)."""
    if isinstance(value, dict):
        return {k: _numbered_uuids(v, seen) for k, v in value.items()}
    if isinstance(value, list):
        return [_numbered_uuids(v, seen) for v in value]
    if isinstance(value, str) and _UUID.fullmatch(value):
        return seen.setdefault(value, f"uuid-{len(seen)}")
    return value


def _commands(page: str) -> list:
    seen: dict[str, str] = {}
    decoded = [umsgpack.unpackb(base64.b64decode(c)) for c in _replay_payload(page)["commands"]]
    return [_numbered_uuids(c, seen) for c in decoded]


def _check_scene(page: str, scenario: planner.Scenario) -> None:
    """The page's meshcat scene: the arm's links and one cylinder per obstacle."""
    objects = {c["path"] for c in _commands(page) if c["type"] == "set_object"}
    n = len(scenario.obstacles)
    assert n == 4
    for j in range(1, n + 1):
        assert f"/meshcat/replay/obstacles/obstacle{j}" in objects, objects
    assert "/meshcat/replay/obstacles/obstacle5" not in objects
    for link in (1, 2, 3):
        assert any(p.startswith(f"/meshcat/replay/robot/visuals/link{link}") for p in objects)


# --------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def scenario() -> planner.Scenario:
    return planner.load_scenario("builtin:paper.toml")


@pytest.fixture(scope="module")
def free_plan(scenario) -> Plan:
    return _plan(scenario, FREE_GENES)


@pytest.fixture(scope="module")
def colliding_plan(scenario) -> Plan:
    return _plan(scenario, COLLIDING_GENES)


@pytest.fixture(scope="module")
def free_replay(free_plan, monkeypatch_module) -> tuple[str, str]:
    """``free_plan.show()``'s HTML and the replay page it was built from."""
    pages: list[str] = []
    build = Plan.replay_html

    def recording(self, *args, **kwargs):
        pages.append(build(self, *args, **kwargs))
        return pages[-1]

    monkeypatch_module.setattr(Plan, "replay_html", recording)
    shown = free_plan.show(height=360)
    monkeypatch_module.undo()
    assert len(pages) == 1
    return shown.data, pages[0]


@pytest.fixture(scope="module")
def monkeypatch_module():
    with pytest.MonkeyPatch.context() as mp:
        yield mp


# ------------------------------------------------------------ _repr_html_


def test_repr_html_is_the_reports_table2(free_plan):
    page = free_plan._repr_html_()
    assert "Table 2" in page
    rows = _table2_html(page)
    # the same quantities and values as the text report's Table 2
    assert rows == _table2_text(format_tables(free_plan))
    # which are the plan's indices
    e = free_plan.evaluation
    expected = {
        "path traveling time [s]": e.t_total,
        "total joints moving distance [rad]": e.f_theta,
        "path length [m]": e.f_traj,
        "torque excess f_torque [N·m]": e.f_torque,
        "F_penalty": e.penalty,
    }
    for label, value in expected.items():
        assert float(rows[label]) == pytest.approx(value, abs=5e-4), label
    first_segment = planner.build_problem(free_plan.scenario).trajectory(free_plan.genes)
    assert float(rows["intermediate time [s]"]) == pytest.approx(
        first_segment.durations[0][0], abs=5e-4
    )
    assert free_plan.table2() == list(rows.items())


def test_repr_html_verdict_passed(free_plan):
    assert free_plan.verification.passed
    page = free_plan._repr_html_()
    verdict = _cells(page, "div")[-1]
    assert verdict.startswith("Dense verification (1001 samples, 500 per segment)")
    assert verdict.endswith("passed")
    assert "failed" not in page and "<li>" not in page


def test_repr_html_verdict_failed_gives_the_reason(colliding_plan):
    v = colliding_plan.verification
    assert not v.passed
    page = colliding_plan._repr_html_()
    assert _cells(page, "div")[-1].endswith("failed")
    assert "passed" not in page
    reasons = _cells(page, "li")
    assert reasons == violations(v)
    assert reasons[0].startswith("link 3 touches obstacle 1 at t = 1.4")


def test_repr_html_escapes_text(colliding_plan, monkeypatch):
    import planner.planning

    monkeypatch.setattr(planner.planning, "violations", lambda v: ['<script>x("&")</script>'])
    page = colliding_plan._repr_html_()
    assert "<script>" not in page
    assert "<li>&lt;script&gt;x(&quot;&amp;&quot;)&lt;/script&gt;</li>" in page
    assert _cells(page, "li") == ['<script>x("&")</script>']


def test_repr_html_of_an_unreachable_plan(scenario):
    genes = FREE_GENES.copy()
    genes[-1] = -1.05  # theta_g: no configuration reaches the goal with this orientation
    p = _plan(scenario, genes)
    assert not p.evaluation.reachable
    page = p._repr_html_()
    assert _table2_html(page)["F_penalty"] == "inf"
    assert _cells(page, "li") == violations(p.verification)
    assert "out of reach" in _cells(page, "li")[0]
    with pytest.raises(ResultError, match="out of reach"):
        p.show()


# ------------------------------------------------------------------ show()


def test_show_embeds_the_replay_page(free_replay, free_plan):
    from IPython.display import HTML

    shown, page = free_replay
    assert _srcdoc(shown) == page  # escaped once, round-trips exactly
    assert page.startswith("<!DOCTYPE html>") and "new MeshCat.Viewer" in page
    assert 'sandbox="allow-scripts"' in shown
    assert "height:360px" in shown and "width:100%" in shown
    assert not re.search(r"<(script|link|img)\b[^>]*\b(src|href)=", page)  # nothing fetched
    payload = _replay_payload(page)
    assert payload["duration"] == pytest.approx(free_plan.evaluation.t_total)
    _check_scene(page, free_plan.scenario)
    assert isinstance(HTML(shown), HTML)


def test_show_is_the_replay_that_the_cli_writes(free_replay, free_plan, tmp_path):
    """``planner replay --html`` of the plan's result.json is the same page (but its title)."""
    _, page = free_replay
    result = write_json(result_dict(free_plan), tmp_path / "result.json")
    assert main(["replay", str(result), "--html", str(tmp_path / "replay.html")]) == 0
    written = (tmp_path / "replay.html").read_text("utf-8")

    def skeleton(text: str) -> str:
        text = re.sub(r"<title>.*?</title>", "<title/>", text)
        data = r'(id="planner-replay-data"[^>]*>).*?(</script>)'
        return re.sub(data, r"\1\2", text, count=1, flags=re.S)

    assert skeleton(page) == skeleton(written)
    assert _commands(page) == _commands(written)
    a, b = _replay_payload(page), _replay_payload(written)
    assert {k: v for k, v in a.items() if k != "commands"} == {
        k: v for k, v in b.items() if k != "commands"
    }


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"height": 0}, "height must be 120 to 4000 px, got 0"),
        ({"height": 5000}, "height must be 120 to 4000 px"),
        ({"height": 480.0}, "height must be an integer"),
        ({"height": "480"}, "height must be an integer"),
        ({"height": True}, "height must be an integer"),
        ({"speed": 0}, "speed must be > 0, got 0"),
        ({"speed": float("nan")}, "speed must be > 0"),
        ({"speed": -1.0}, "speed must be > 0"),
        ({"speed": "fast"}, "speed must be a number"),
        ({"speed": 1j}, "speed must be a number"),
        ({"loop": "yes"}, "loop must be True or False"),
    ],
)
def test_show_checks_its_arguments(free_plan, monkeypatch, kwargs, message):
    monkeypatch.setattr(Plan, "replay_html", lambda *a, **k: pytest.fail("built a replay"))
    with pytest.raises(ValueError, match=re.escape(message)):
        free_plan.show(**kwargs)


def test_show_passes_speed_and_loop(free_plan, monkeypatch):
    seen = {}

    def fake(self, speed, loop):
        seen.update(speed=speed, loop=loop)
        return "<p>a & b</p>"

    monkeypatch.setattr(Plan, "replay_html", fake)
    shown = free_plan.show(height=np.int64(200), speed=2, loop=True).data
    assert seen == {"speed": 2.0, "loop": True}
    assert 'srcdoc="&lt;p&gt;a &amp; b&lt;/p&gt;"' in shown and "height:200px" in shown


def test_show_without_ipython(free_plan, monkeypatch):
    monkeypatch.setitem(sys.modules, "IPython", None)
    monkeypatch.setitem(sys.modules, "IPython.display", None)
    with pytest.raises(ImportError, match=re.escape("Plan.show() needs IPython")):
        free_plan.show()


# ---------------------------------------------------------------- notebook


def test_notebook_is_saved_without_outputs():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code
    for cell in code:
        assert cell.outputs == [] and cell.execution_count is None, cell.source


@pytest.fixture(scope="module")
def executed(tmp_path_factory) -> tuple[list, dict]:
    """The notebook run top to bottom, plus a last cell reporting the kernel's view."""
    tmp = tmp_path_factory.mktemp("notebook")
    spec = tmp / "jupyter" / "kernels" / KERNEL
    spec.mkdir(parents=True)
    (spec / "kernel.json").write_text(
        json.dumps(
            {
                "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
                "display_name": "planner tests",
                "language": "python",
            }
        )
    )
    work = tmp / "cwd"
    work.mkdir()
    nb = nbformat.read(NOTEBOOK, as_version=4)
    n_cells = len(nb.cells)
    probe = copy.deepcopy(nb.cells[-1])
    probe.update(
        cell_type="code",
        execution_count=None,
        outputs=[],
        metadata={},
        id="probe",
        source="import json, sys\n"
        "e, v = result.evaluation, result.verification\n"
        "print(json.dumps({'executable': sys.executable, 't_total': e.t_total, "
        "'f_theta': e.f_theta, 'f_traj': e.f_traj, 'f_torque': e.f_torque, "
        "'penalty': e.penalty, 'passed': v.passed, 'table2': result.table2()}))",
    )
    nb.cells.append(probe)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("JUPYTER_PATH", str(tmp / "jupyter"))
        client = NotebookClient(
            nb,
            kernel_name=KERNEL,
            timeout=CAP,
            startup_timeout=CAP,
            resources={"metadata": {"path": str(work)}},
        )
        client.execute()
    assert list(work.iterdir()) == [], "the notebook wrote files"
    probe_out = nb.cells[-1].outputs
    assert [o.output_type for o in probe_out] == ["stream"], probe_out
    return nb.cells[:n_cells], json.loads(probe_out[0].text)


def _outputs(cells: list, source: str) -> list:
    matches = [c for c in cells if c.cell_type == "code" and c.source.strip() == source]
    assert len(matches) == 1, source
    return matches[0].outputs


def _html_result(cells: list, source: str) -> str:
    outs = [o for o in _outputs(cells, source) if o.output_type == "execute_result"]
    assert len(outs) == 1 and "text/html" in outs[0].data, source
    return outs[0].data["text/html"]


def test_notebook_runs_on_this_python(executed):
    cells, probe = executed
    assert Path(probe["executable"]).resolve() == Path(sys.executable).resolve()
    for cell in cells:
        for out in cell.get("outputs", []):
            assert out.output_type != "error", cell.source
            assert not (out.output_type == "stream" and out.name == "stderr"), (
                cell.source,
                out.text,
            )


def test_notebook_shows_the_plans_table(executed):
    cells, probe = executed
    page = _html_result(cells, "result")
    assert "Table 2: values of the plan" in page
    rows = _table2_html(page)
    assert list(rows.items()) == [tuple(r) for r in probe["table2"]]
    assert float(rows["path traveling time [s]"]) == pytest.approx(probe["t_total"], abs=5e-4)
    assert float(rows["F_penalty"]) == pytest.approx(probe["penalty"], abs=5e-4)
    assert probe["passed"]
    assert _cells(page, "div")[-1].endswith("passed")
    feasible = _outputs(cells, "result = planner.plan(scenario)\nresult.feasible")
    assert feasible[0].data["text/plain"] == "True"


def test_notebook_draws_figures(executed):
    cells, _ = executed
    for name in ("fig06_path.png", "fig10_torques.png"):
        outs = _outputs(cells, f'figures["{name}"]')
        images = [o for o in outs if "image/png" in o.get("data", {})]
        assert len(images) == 1, (name, outs)
        png = base64.b64decode(images[0].data["image/png"])
        assert png.startswith(PNG_SIGNATURE) and len(png) > 10_000, name


def test_notebook_embeds_the_replay(executed):
    cells, probe = executed
    shown = _html_result(cells, "result.show(height=480)")
    assert "height:480px" in shown
    page = _srcdoc(shown)
    assert "new MeshCat.Viewer" in page
    payload = _replay_payload(page)
    assert payload["duration"] == pytest.approx(probe["t_total"])
    _check_scene(page, planner.load_scenario("builtin:paper.toml"))
