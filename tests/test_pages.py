"""Every HTML page torquemin writes, checked as a file and in a real browser:

- report.html of a small `reproduce` (a 0.1 s Panda line, so it also writes the
  scenario's 3-D page and links it), the 3-D page of a `run --out`, summary.html of a
  tiny sweep;
- always: each page parsed, every resource inline (links to pages beside it allowed,
  and they exist);
- where /usr/bin/chromium exists (skipped with the reason otherwise): each page loads
  in headless Chromium with no console error and no network request, and the 3-D canvas
  of one page (the run's) is not blank.
"""

from __future__ import annotations

import re
from html.parser import HTMLParser
from pathlib import Path

import pytest

from torquemin.cli import main
from torquemin.viz.pagecheck import (canvas_content, external_resources, find_chromium,
                                     problems, render)

pytest.importorskip("pinocchio")
pytest.importorskip("pyarrow")

#: A Panda line of 0.1 s: 2 sqrt(L_i / a_i) = 0.1 s on every axis.
TINY_PANDA = """
name = "panda_tiny"
description = "Panda, 0.03 m line in 0.1 s (page tests)"
[robot]
kind = "urdf"
robot = "panda"
frame = "panda_hand_tcp"
task = "position"
q0_deg = [0.0, -45.0, 0.0, -135.0, 0.0, 90.0, 45.0]
[trajectory]
kind = "bang_bang_line"
displacement = [0.01, 0.02, -0.02]
acceleration = [4.0, 8.0, 8.0]
[control]
dt = 0.001
kp = 10.0
kd = 1.0
"""

TINY_STUDY = """
name = "tiny"
description = "two short random motions of a 3R arm, two methods (page tests)"
seed = 3
[robot]
kind = "planar"
name = "3R arm"
link_lengths = [1.0, 1.0, 1.0]
link_masses = [10.0, 10.0, 10.0]
gravity = [0.0, 0.0]
torque_limits = [54.0, 24.0, 6.0]
q0_deg = [-45.0, 135.0, -135.0]
[motions]
count = 2
profile = "bang_bang_line"
length = [0.02, 0.05]
acceleration = [2.0, 3.0]
joint_range_deg = [-170, 170]
min_singular_value = 0.2
workspace_margin = 0.05
[control]
dt = 0.001
kp = 10.0
kd = 1.0
[[methods]]
name = "mtn"
[[methods]]
name = "mbp"
preview_steps = [10]
"""


def cli(args):
    code = main([str(a) for a in args])
    assert code == 0, f"torquemin {' '.join(map(str, args))} exited {code}"


@pytest.fixture(scope="module")
def pages(tmp_path_factory) -> dict[str, Path]:
    """Every kind of page, written by the CLI: {name: path}."""
    from torquemin.viz.page3d import ThreeNotFoundError, find_three

    try:
        find_three()
    except ThreeNotFoundError as exc:
        pytest.skip(str(exc))
    tmp = tmp_path_factory.mktemp("pages")
    scenario = tmp / "panda_tiny.toml"
    scenario.write_text(TINY_PANDA)
    cli(["reproduce", "--no-video", "-s", scenario, "-o", tmp / "study", "-j", "1"])
    cli(["run", "-s", scenario, "-m", "mtn", "-o", tmp / "run"])
    cli(["compare", "-s", scenario, "-o", tmp / "compare"])
    study = tmp / "tiny.toml"
    study.write_text(TINY_STUDY)
    cli(["sweep", study, "-o", tmp / "sweep", "-w", "0"])
    cli(["summarize", tmp / "sweep"])
    return {"report": tmp / "study" / "report.html",
            "reproduce_3d": tmp / "study" / "panda_tiny_compare_3d.html",
            "run_3d": tmp / "run" / "panda_tiny_mtn_3d.html",
            "compare_3d": tmp / "compare" / "panda_tiny_compare_3d.html",
            "summary": tmp / "sweep" / "summary.html"}


class Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.hrefs: list[str] = []

    def handle_starttag(self, tag, attrs):
        if tag == "a":
            self.hrefs += [v for k, v in attrs if k == "href" and v]


def test_every_page_is_written_and_self_contained(pages):
    for name, path in pages.items():
        assert path.is_file(), f"{name}: {path} not written"
        text = path.read_text(encoding="utf-8")
        assert external_resources(text) == [], name
        links = Links()
        links.feed(text)
        for href in links.hrefs:  # links to pages beside it, which exist
            if not href.startswith(("#", "data:")):
                assert not re.match(r"[a-z]+://", href), f"{name} links out: {href}"
                assert (path.parent / href).is_file(), f"{name}: {href} missing"
    report = pages["report"].read_text(encoding="utf-8")
    assert "href='panda_tiny_compare_3d.html'" in report  # the report links its 3-D page
    assert "torquemin rerun" in pages["summary"].read_text(encoding="utf-8")


def page_runs(path: Path) -> list[str]:
    import json

    text = path.read_text(encoding="utf-8")
    data = json.loads(re.search(r'<script type="application/json" id="page-data">(.*?)'
                                r"</script>", text, re.S).group(1).replace("<\\/", "</"))
    return [r["name"] for r in data["runs"]]


def test_3d_pages_hold_their_runs(pages):
    """run: its one method; compare: every method that ran; reproduce: the six of the
    study (by their labels)."""
    from torquemin.methods import METHODS
    from torquemin.report.folder import STUDY_METHODS

    assert page_runs(pages["run_3d"]) == ["mtn"]
    compared = page_runs(pages["compare_3d"])
    assert set(compared) <= set(METHODS) and set(STUDY_METHODS) <= set(compared)
    assert len(page_runs(pages["reproduce_3d"])) == len(STUDY_METHODS)


def test_without_three_the_run_says_how_to_install_it(tmp_path, monkeypatch, capsys):
    """A missing three.js skips the 3-D page with one line naming `npm install three`;
    the run's other files are written."""
    scenario = tmp_path / "panda_tiny.toml"
    scenario.write_text(TINY_PANDA)
    monkeypatch.setenv("TORQUEMIN_THREE_DIR", str(tmp_path / "nothing"))
    assert main(["run", "-s", str(scenario), "-m", "mtn", "-o", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert "3-D page skipped" in err and "npm install three" in err
    assert (tmp_path / "out" / "panda_tiny_mtn.npz").is_file()
    assert not (tmp_path / "out" / "panda_tiny_mtn_3d.html").exists()


def test_rerun_of_an_unknown_id_is_one_line(pages, capsys):
    capsys.readouterr()
    assert main(["rerun", str(pages["summary"].parent), "0123456789abcdef"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: RUN_ID:") and "\n" not in err


def test_the_rerun_command_of_the_summary_repeats_the_run(pages, capsys):
    """The first command of summary.html's worst runs prints the run's own metrics."""
    import json

    from torquemin.sweeps.sweep import load_table

    text = pages["summary"].read_text(encoding="utf-8")
    run_id = re.search(r"torquemin rerun \S+ ([0-9a-f]{16})", text).group(1)
    capsys.readouterr()
    assert main(["rerun", str(pages["summary"].parent), run_id, "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    table = load_table(pages["summary"].parent).to_pydict()
    row = table["run_id"].index(run_id)
    for key in ("peak_normalised_torque", "torque_norm_sq_integral", "final_joint_speed_norm"):
        assert again[key] == pytest.approx(table[key][row], rel=1e-12)


# ------------------------------------------------------------------ headless chromium
need_chromium = pytest.mark.skipif(find_chromium() is None,
                                   reason="no /usr/bin/chromium (apt-get install chromium) "
                                          "for the headless rendering check")


@need_chromium
def test_checker_sees_requests_and_errors(tmp_path):
    """The browser check would notice a page that loads something or throws."""
    bad = tmp_path / "bad.html"
    bad.write_text('<!DOCTYPE html><html><body><img src="http://example.invalid/x.png">'
                   "<script>fetch('https://example.invalid/y.json').catch(() => {});"
                   "throw new Error('boom');</script></body></html>")
    seen = render(bad, size=(400, 300), budget_ms=500)
    assert any("example.invalid/x.png" in u for u in seen.requests), seen.requests
    assert any("example.invalid/y.json" in u for u in seen.requests), seen.requests
    assert any("boom" in line for line in seen.console)


@need_chromium
@pytest.mark.parametrize("name", ["report", "summary"])
def test_page_loads_offline_without_errors(pages, name):
    seen = render(pages[name], size=(1000, 700), budget_ms=500)
    assert problems(seen) == []


@need_chromium
def test_3d_page_renders_the_robot(pages, tmp_path):
    """The run's 3-D page (short motion, one method): rendered, no error, no request,
    and the canvas between the overlay panels is not blank."""
    shot = tmp_path / "shot.png"
    seen = render(pages["run_3d"], fragment="t=0.05&paused&lite", screenshot=shot)
    assert problems(seen, webgl=True, screenshot=shot) == []
    colours, share = canvas_content(shot)
    assert colours > 200 and share > 0.03


def test_blank_canvas_is_caught(tmp_path):
    """The canvas check fails on a screenshot of the empty scene."""
    from PIL import Image

    from torquemin.viz.pagecheck import BACKGROUND, Rendered

    blank = tmp_path / "blank.png"
    Image.new("RGB", (1200, 800), BACKGROUND).save(blank)
    assert canvas_content(blank) == (1, 0.0)
    seen = Rendered(body='<body data-status="rendered">', console=[], requests=[],
                    screenshot=blank)
    assert any("nearly blank" in p for p in problems(seen, webgl=True, screenshot=blank))
