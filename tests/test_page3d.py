"""The 3-D page writer (torquemin.viz.page3d): one offline file, frames at 30 fps with
the peaks kept, three.js inlined from the npm package, results converted with the
robot's limits. Needs pinocchio, example-robot-data and the npm package ``three``
(`npm ci` at the repository root); skips with the reason otherwise."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("pinocchio")
from torquemin.viz import page3d  # noqa: E402
from torquemin.viz.pagecheck import external_resources  # noqa: E402

PANDA_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]


def panda_urdf():
    from torquemin.errors import UserInputError
    from torquemin.robots.pinocchio import installed_urdf

    try:
        return installed_urdf("panda")
    except UserInputError as exc:
        pytest.skip(str(exc))


def need_three():
    try:
        page3d.find_three()
    except page3d.ThreeNotFoundError as exc:
        pytest.skip(str(exc))


def synthetic_runs(duration=0.5, dt=0.002):
    t = np.arange(0.0, duration + 1e-9, dt)
    q0 = np.radians([0.0, -45.0, 0.0, -135.0, 0.0, 90.0, 45.0])
    runs = []
    for k, name in enumerate(("slow", "fast")):
        amp = 0.3 * (k + 1)
        q = q0 + amp * np.sin(2 * np.pi * t / duration)[:, None] * np.linspace(1, 0.3, 7)
        ratio = np.abs(np.sin(np.pi * t / duration))[:, None] * np.linspace(0.2, 1.6, 7)
        over = (ratio > 1.2) if k == 1 else None
        ee = np.stack([0.3 + 0.2 * t, 0.1 * np.sin(6 * t), 0.5 + 0 * t], axis=1)
        runs.append(page3d.Run3D(name, f"synthetic run {name}", t, q, ratio * (k + 1) / 2,
                                 over, ee, ee + 0.002))
    return runs


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    need_three()
    urdf = panda_urdf()
    out = tmp_path_factory.mktemp("page") / "panda.html"
    return page3d.write_robot_page(out, urdf_path=urdf, package_dirs=[str(p) for p in urdf.parents][:6],
                                   joint_names_or_model=PANDA_JOINTS, runs=synthetic_runs(),
                                   title="synthetic Panda", fps=30)


def page_data(path):
    text = path.read_text(encoding="utf-8")
    return json.loads(re.search(r'<script type="application/json" id="page-data">(.*?)'
                                r"</script>", text, re.S).group(1).replace("<\\/", "</"))


def test_page_is_one_offline_file(page):
    assert external_resources(page.read_text(encoding="utf-8")) == []
    assert page.stat().st_size < 20e6


def test_checker_sees_what_loads():
    bad = ("<html><head><link rel=stylesheet href='x.css'><style>b{background:url(y.png)}"
           "</style></head><body><img src='http://example.invalid/a.png'>"
           "<a href='other.html'>ok</a><script>fetch('z.json')</script></body></html>")
    problems = " | ".join(external_resources(bad))
    for seen in ("<link>", "example.invalid/a.png", "url(y.png", "reaches out"):
        assert seen in problems, problems
    assert "other.html" not in problems
    assert external_resources("<a href='other.html'>a link</a><img src='data:image/png;"
                              "base64,AAAA'>") == []


def test_frames_keep_the_peaks(page):
    data = page_data(page)
    assert data["joint_names"] == PANDA_JOINTS
    times = np.array(data["times"])
    assert times[0] == 0 and times[-1] == pytest.approx(0.5)
    assert np.allclose(np.diff(times), 1 / 30, atol=1e-4)  # frames decimated to 30 fps
    fast = data["runs"][1]
    ratio = np.array(fast["ratio"]).reshape(times.size, 7)
    assert ratio.max() == pytest.approx(1.6, abs=0.01)  # binned by max: the peak is kept
    assert any(fast["over"]) and not any(data["runs"][0]["over"])
    assert len(fast["poses"]) == times.size * len(data["objects"]) * 7
    assert {o["col"] for o in data["objects"]} == set(range(-1, 7))  # base + 7 joints


def test_missing_three_is_one_line_naming_npm(tmp_path, monkeypatch):
    monkeypatch.setenv("TORQUEMIN_THREE_DIR", str(tmp_path))
    with pytest.raises(page3d.ThreeNotFoundError, match=r"npm install three") as info:
        page3d.three_script()
    assert "\n" not in str(info.value) and info.value.field == "three.js"


def test_inliner_turns_modules_into_a_classic_script(tmp_path):
    build = tmp_path / "build"
    (tmp_path / "examples/jsm/controls").mkdir(parents=True)
    build.mkdir()
    (tmp_path / "package.json").write_text('{"name": "three", "version": "0"}')
    (build / "three.core.js").write_text("const A = 1; class B {}\nexport { A, B as BB };\n")
    (build / "three.module.js").write_text(
        "import { A } from './three.core.js';\nexport { BB } from './three.core.js';\n"
        "const C = A + 1;\nexport { C };\n")
    (tmp_path / "examples/jsm/controls/OrbitControls.js").write_text(
        "import {\n\tC as K\n} from 'three';\nclass OrbitControls { k() { return K; } }\n"
        "export { OrbitControls };\n")
    js = page3d.three_script(tmp_path)
    assert not re.search(r"^\s*(import|export)\b", js, re.M)
    node = shutil.which("node")
    if node:
        out = subprocess.run([node, "-e", js + "\nconsole.log(THREE.C, typeof THREE.BB, "
                              "new THREE.OrbitControls().k())"],
                             capture_output=True, text=True, timeout=30)
        assert out.stdout.split() == ["2", "function", "2"], out.stderr


def fake_result(rng, n=3, steps=40):
    tau = rng.normal(scale=3.0, size=(steps, n))
    return SimpleNamespace(tau=tau, torque_upper=np.array([2.0, 4.0, 8.0]),
                           torque_lower=np.array([-1.0, -4.0, -2.0]),
                           qd=rng.normal(size=(steps, n)))


def test_torque_ratio_uses_the_limit_on_the_side_of_tau(rng):
    r = fake_result(rng)
    ratio = page3d.torque_ratio(r)
    lim = np.where(r.tau >= 0, r.torque_upper, -r.torque_lower)
    assert np.allclose(ratio * lim, np.abs(r.tau))


def test_speed_over_reads_the_velocity_limits(rng):
    r = fake_result(rng)
    assert page3d.speed_over(r, SimpleNamespace()) is None  # no velocity_limits
    assert page3d.speed_over(r, SimpleNamespace(velocity_limits=[np.inf] * 3)) is None
    over = page3d.speed_over(r, SimpleNamespace(velocity_limits=[0.5, np.inf, 1.0]))
    assert np.array_equal(over[:, 0], np.abs(r.qd[:, 0]) > 0.5)
    assert not over[:, 1].any()
    assert np.array_equal(over[:, 2], np.abs(r.qd[:, 2]) > 1.0)


def test_robot_without_urdf_file_gets_no_page(tmp_path):
    assert page3d.mesh_source(SimpleNamespace(urdf_path=None)) is None
    assert page3d.write_results_page(tmp_path / "x.html", [object()], SimpleNamespace()) is None
    assert not (tmp_path / "x.html").exists()


def test_run_shapes_are_checked():
    run = synthetic_runs()[0]
    run.q = run.q[:, :5]
    with pytest.raises(ValueError, match="q has shape"):
        run.checked(7)
