"""`torquemin reproduce` and `torquemin plot`: every file, the tables, the page, videos,
and one-line errors with exit status 2."""

import csv
import json
from html.parser import HTMLParser

import numpy as np
import pytest

import torquemin as tm
from torquemin.report import findings
from torquemin.report import folder, reproduce
from torquemin.report.folder import BEYOND_METHODS
from torquemin.cli import main
from torquemin._files import write_atomic

METHODS = ["mtn", "mtnb", "ptr", "mbp", "mtnd", "mbpd"]


def run_cli(args, capsys):
    code = main(args)
    out = capsys.readouterr()
    return code, out.out, out.err




@pytest.mark.slow
def test_reproduce_both_scenarios_then_plot(tmp_path, monkeypatch, capsys):
    """One `reproduce --no-video` of both scenarios (the CLI, two workers), checked
    file by file, then `plot` on its folder. A single test, so that `pytest -n 2`
    runs the study once."""
    study = tmp_path / "study"
    code, out, err = run_cli(["reproduce", "--no-video", "--out", str(study), "--jobs", "2"],
                             capsys)
    assert code == 0, err
    assert str(study / "report.html") in out  # the list of written files
    check_reproduce_writes_every_file(study)
    check_results_csv_has_a_row_per_scenario_and_method(study)
    check_report_html_parses_and_embeds_every_figure(study)
    check_plot_refuses_results_of_another_version(study, tmp_path, capsys)
    check_plot_redraws_from_saved_results_without_simulating(study, monkeypatch, capsys)
    check_optimal_table_goes_into_the_study(study, capsys)


class PageParser(HTMLParser):
    def __init__(self):
        super().__init__()
        self.images, self.tags = [], []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        if tag == "img":
            self.images.append(dict(attrs))


def check_reproduce_writes_every_file(study):
    for name in ("short", "long"):
        assert (study / "runs" / f"{name}.toml").is_file()
        for method in METHODS:
            assert tm.Result.load(study / "runs" / f"{name}_{method}.npz").steps > 600
        for p in folder.PREVIEW_SWEEP_STEPS:
            assert folder.ReportFolder.open(study).run_path(folder.mbp_run(name, p)).is_file()
        for kind in folder.FIGURE_KINDS:
            png = study / "figures" / f"{name}_{kind}.png"
            assert png.read_bytes()[:4] == b"\x89PNG", png
    for name in ("results.csv", "results.md", "preview_sweep.csv", "report.html",
                 "manifest.json"):
        assert (study / name).stat().st_size > 0
    assert not (study / "videos").exists() or not any((study / "videos").iterdir())
    # no temporary file left behind
    assert not [p for p in study.rglob(".*") if p.is_file()]


def check_results_csv_has_a_row_per_scenario_and_method(study):
    rows = list(csv.DictReader((study / "results.csv").open()))
    assert len(rows) == 12
    assert [(r["scenario"], r["method"]) for r in rows] == [
        (s, m) for s in ("short", "long") for m in METHODS]
    expected = {"scenario", "method", "steps", "dt", "peak_normalised_torque",
                "max_torque_norm", "torque_norm_sq_integral", "max_joint_speed_norm",
                "final_joint_speed_norm", "max_tracking_error", "step_time_us_median",
                "status_counts", "error"}
    expected |= {f"{k}_{j}" for k in ("peak_abs_torque", "over_limit_fraction")
                 for j in (1, 2, 3)}
    assert set(rows[0]) == expected
    # the table holds the metrics of the saved runs
    saved = tm.metrics(tm.Result.load(study / "runs" / "long_mbp.npz"))
    row = rows[METHODS.index("mbp") + 6]
    assert float(row["peak_abs_torque_2"]) == pytest.approx(saved["peak_abs_torque"][1], rel=1e-5)
    sweep = list(csv.DictReader((study / "preview_sweep.csv").open()))
    assert [int(r["preview_steps"]) for r in sweep] == list(folder.PREVIEW_SWEEP_STEPS) * 2


def check_report_html_parses_and_embeds_every_figure(study):
    parser = PageParser()
    parser.feed((study / "report.html").read_text())
    parser.close()
    assert "table" in parser.tags and "figcaption" in parser.tags
    files = {img.get("data-file") for img in parser.images}
    expected = {f"figures/{s}_{k}.png" for s in ("short", "long") for k in folder.FIGURE_KINDS}
    assert expected <= files
    import base64

    for img in parser.images:
        if img.get("data-file") in expected:
            head, data = img["src"].split(",", 1)
            assert head == "data:image/png;base64"
            assert base64.b64decode(data) == (study / img["data-file"]).read_bytes()
    text = (study / "report.html").read_text()
    assert "This run agrees" in text or "This run does not agree" in text


def check_plot_redraws_from_saved_results_without_simulating(study, monkeypatch, capsys):
    def no_simulation(*args, **kwargs):
        raise AssertionError("plot must not simulate")

    monkeypatch.setattr("torquemin.scenarios.run.run_scenario", no_simulation)
    monkeypatch.setattr(reproduce, "_simulate_job", no_simulation)
    figure = study / "figures" / "long_norms.png"
    figure.unlink()
    code, out, err = run_cli(["plot", str(study), "--jobs", "1"], capsys)
    assert code == 0, err
    assert figure.read_bytes()[:4] == b"\x89PNG"
    assert str(figure) in out


def check_plot_refuses_results_of_another_version(study, tmp_path, capsys):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(study, copy)
    path = copy / "runs" / "short_mtn.npz"
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays["meta"]))
    meta["format_version"] = 999
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez_compressed(path, **arrays)
    code, out, err = run_cli(["plot", str(copy)], capsys)
    assert code == 2 and err.count("\n") == 1 and "format 999" in err, err


def test_bad_input_exits_2_with_one_line(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    cases = [
        (["reproduce", "--no-video", "-o", str(tmp_path / "x"), "-s", "nowhere"], "scenario"),
        (["reproduce", "--no-video", "-o", str(blocker / "out")], "--out"),
        (["reproduce", "--no-video", "-o", str(tmp_path / "y"), "-s", "short", "-s", "short"],
         "--scenario"),
        (["plot", str(tmp_path)], "RESULT_DIR"),
    ]
    for args, field in cases:
        code, out, err = run_cli(args, capsys)
        assert code == 2, args
        assert err.count("\n") == 1 and field in err and "Traceback" not in err, err
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_plot_refuses_another_layout(tmp_path, capsys):
    (tmp_path / "manifest.json").write_text(json.dumps({"layout_version": 0,
                                                        "result_format": 1}))
    code, out, err = run_cli(["plot", str(tmp_path)], capsys)
    assert code == 2 and "layout 0" in err and err.count("\n") == 1


def test_write_atomic_leaves_nothing_when_interrupted(tmp_path, monkeypatch):
    target = tmp_path / "results.csv"

    def interrupted(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr("os.replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_atomic(target, "a,b\n")
    assert list(tmp_path.iterdir()) == []


@pytest.fixture(scope="module")
def short_runs():
    scenario = tm.load_scenario("short")
    return scenario, [tm.simulate(scenario.problem(), tm.make_method(m),
                                  meta={"scenario": "short"}) for m in ("mtn", "mbp")]


@pytest.mark.parametrize("encoder", ["mp4", "gif"])
def test_short_video_has_the_expected_frames(encoder, short_runs, tmp_path):
    from torquemin.viz.animation import ffmpeg_exe, frame_times, render_video

    if encoder == "mp4" and ffmpeg_exe() is None:
        pytest.skip("imageio-ffmpeg not installed")
    scenario, results = short_runs
    path = render_video(results, scenario.robot, tmp_path / "clip", fps=30, max_frames=6,
                        encoder=encoder)
    assert path.suffix == f".{encoder}" and list(tmp_path.iterdir()) == [path]
    if encoder == "mp4":
        import imageio_ffmpeg

        frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(path))
        assert frames == 6 and seconds == pytest.approx(6 / 30, abs=0.04)
    else:
        from PIL import Image

        with Image.open(path) as gif:
            assert gif.n_frames == 6
    # real time: one frame per 1/30 s over the motion, then the hold
    times = frame_times(results[0].t[-1], 30, hold=0.5)
    assert times.size == int(np.floor(results[0].t[-1] * 30 + 1e-9)) + 1 + 15
    assert np.all(np.diff(times) >= 0) and times[-1] == results[0].t[-1]


def test_segment_peaks_and_whip_ratio():
    values = np.concatenate([np.linspace(1, 3, 20), np.linspace(0.5, 5, 20),
                             np.linspace(0, 0.2, 20)])  # steps < 5 % of the max between jumps
    assert findings.segment_peaks(values) == [(19, 3.0), (39, 5.0), (59, 0.2)]
    # a synthetic run whose torque norm doubles in the last 15 % of the motion
    t = np.arange(101) * 0.01
    tau = np.ones((101, 3))
    tau[90:] = 2.0
    result = tm.Result(t=t, q=tau, qd=tau, qdd=tau, tau=tau, x=tau[:, :2], x_desired=tau[:, :2],
                       tracking_error=t, status=np.zeros(101, np.int8),
                       step_time_ns=np.zeros(101, np.int64), torque_lower=-np.ones(3),
                       torque_upper=np.ones(3), meta={"dt": 0.01, "duration": 1.0})
    assert findings.whip_ratio(result) == pytest.approx(2.0)
    assert findings.start_roughness(result) == 0.0


def check_optimal_table_goes_into_the_study(study, capsys):
    """`optimal-table --study` saves the optima in runs/ and puts the comparison table
    into results.md and report.html (issue 5, section 2)."""
    pytest.importorskip("casadi")
    code, out, err = run_cli(["optimal-table", "--study", str(study)], capsys)
    assert code == 0, err
    for name in ("short", "long"):
        for variant in ("bounded", "bounded_rest"):
            saved = tm.Result.load(study / "runs" / f"{name}_optimal_{variant}.npz")
            assert saved.meta["ipopt_status"] == "Solve_Succeeded"
    md = (study / "results.md").read_text()
    assert "## Against the whole-motion optimum" in md and "| long | ptr |" in md
    assert "Against the whole-motion optimum" in (study / "report.html").read_text()


@pytest.mark.slow
def test_reproduce_optimal_on_short_adds_the_comparison_and_the_beyond_figure(tmp_path, capsys):
    """`reproduce --optimal` (issue 5) on `short`: the bounded preview methods saved in runs/ but not
    in results.csv, the two optima solved, the comparison table (every method, the
    optima) in results.md and report.html, and `short_beyond.png` embedded with a
    computed caption; then `plot` redraws it from the saved results."""
    pytest.importorskip("casadi")
    pytest.importorskip("daqp")
    from torquemin.report.comparison import COMPARISON_COLUMNS
    from torquemin.report.folder import STUDY_VARIANTS

    study = tmp_path / "opt"
    code, out, err = run_cli(["reproduce", "--optimal", "--no-video", "-s", "short",
                              "--out", str(study), "--jobs", "2"], capsys)
    assert code == 0, err
    for method in BEYOND_METHODS:
        assert tm.Result.load(study / "runs" / f"short_{method}.npz").method == method
    for variant in STUDY_VARIANTS:
        assert tm.Result.load(study / "runs" / f"short_optimal_{variant}.npz").meta[
            "ipopt_status"] == "Solve_Succeeded"
    rows = list(csv.DictReader((study / "results.csv").open()))
    assert [r["method"] for r in rows] == METHODS  # the report's six only
    # the comparison table: one row per method and optimum, every column
    md = (study / "results.md").read_text()
    table = md[md.index("## Against the whole-motion optimum"):].splitlines()
    header = next(line for line in table if line.startswith("| scenario"))
    assert header.count("|") - 1 - header.count("\\|") == len(COMPARISON_COLUMNS)
    assert "issue 5 goal" in header
    body = [line.split(" | ") for line in table if line.startswith("| short |")]
    expected = METHODS + list(BEYOND_METHODS) + ["optimal (bounded)",
                                                 "optimal (bounded, at rest)"]
    assert [cells[1] for cells in body] == expected
    by_method = {cells[1]: cells for cells in body}
    assert by_method["optimal (bounded, at rest)"][4] == "1"  # its own ratio
    assert by_method["mbpbd"][-1].startswith("yes")  # meets the goal on short (issue 5)
    assert by_method["mbpbr"][-1].startswith("yes")
    assert by_method["mpc"][-1].startswith("yes")  # and issue 11's mpc
    assert float(by_method["mpc"][4]) < 1.15  # within issue 11's bound of the optimum
    # the page: the table, and every figure embedded, the new one with its caption
    parser = PageParser()
    text = (study / "report.html").read_text()
    parser.feed(text)
    files = {img.get("data-file") for img in parser.images}
    kinds = folder.FIGURE_KINDS + folder.OPTIMAL_FIGURE_KINDS
    assert {f"figures/short_{k}.png" for k in kinds} <= files
    assert "issue 5 goal" in text and "times the bounded at-rest optimum" in text
    beyond = study / "figures" / "short_beyond.png"
    assert beyond.read_bytes()[:4] == b"\x89PNG"
    beyond.unlink()
    code, out, err = run_cli(["plot", str(study), "--jobs", "1"], capsys)
    assert code == 0, err
    assert beyond.read_bytes()[:4] == b"\x89PNG" and str(beyond) in out
    # a later plain run into the same folder drops the optimum's files (stale)
    code, out, err = run_cli(["reproduce", "--no-video", "-s", "short", "--out", str(study),
                              "--jobs", "2"], capsys)
    assert code == 0, err
    assert not beyond.exists() and not (study / "runs" / "short_mbpb.npz").exists()
    assert "Against the whole-motion optimum" not in (study / "results.md").read_text()


def test_reproduce_optimal_without_casadi_fails_in_one_line(tmp_path, monkeypatch, capsys):
    import sys

    monkeypatch.setitem(sys.modules, "casadi", None)  # `import casadi` raises ImportError
    out_dir = tmp_path / "never"
    code, out, err = run_cli(["reproduce", "--optimal", "--no-video", "-o", str(out_dir)],
                             capsys)
    assert code == 2 and err.count("\n") == 1, err
    assert "pip install torquemin[optimal]" in err
    assert not out_dir.exists()
