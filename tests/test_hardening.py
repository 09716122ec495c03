"""Hostile and damaged input, one test per failure class: names that would write
outside their folder, concurrent and killed sweeps, damaged parts, bytes that are not
UTF-8, JSON of the wrong shape, a full disk, size caps, numpy warnings, a repeated
``--param``, and bad arguments to the public API."""

from __future__ import annotations

import copy
import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

import torquemin as tm
from torquemin._files import WriteError, check_file_name, path_under, write_atomic
from torquemin.cli import main, parse_params
from torquemin.errors import (MethodError, ResultFormatError, ScenarioError, TorqueminError,
                              UserInputError)
from torquemin.scenarios import load_scenario, scenario_from_dict
from torquemin.scenarios.schema import read_toml
from torquemin.simulate import MAX_SAMPLES
from study_tables import CONTROL, MOTIONS, ROBOT  # noqa: E402

SRC = Path(tm.__file__).resolve().parents[1]
SHORT = read_toml(Path(tm.__file__).parent / "scenarios" / "short.toml")
STUDY = {
    "name": "tiny", "seed": 3, "robot": ROBOT,
    "motions": dict(MOTIONS), "control": dict(CONTROL),
    "methods": [{"name": "mtn"}, {"name": "mtnd", "damping": [5.0, 10.0]}],
}


def scenario(**changes) -> dict:
    data = copy.deepcopy(SHORT)
    for key, value in changes.items():
        section, _, sub = key.partition("__")
        if sub:
            data[section][sub] = value
        else:
            data[section] = value
    return data


def toml_text(data: dict) -> str:
    """A small TOML writer for the flat tables used here."""
    def value(v):
        return json.dumps(v) if not isinstance(v, bool) else str(v).lower()
    lines = [f"{k} = {value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for name, table in data.items():
        if isinstance(table, dict):
            lines.append(f"[{name}]")
            lines += [f"{k} = {value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def cli(*args: str, cwd=None, timeout: float = 120) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(SRC))
    return subprocess.run([sys.executable, "-m", "torquemin.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


# ---------------------------------------------------------------- hostile names
@pytest.mark.parametrize("name", ["../../evil", "/tmp/evil", "a/b", "a\\b", "a\0b", ".hidden",
                                  "..", "x" * 101, "", "tab\there", 7])
def test_a_name_that_is_not_a_plain_file_name_is_refused(name):
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(scenario(name=name), name="short")
    assert info.value.field == "name"
    from torquemin.sweeps.study import StudyError, study_from_dict

    with pytest.raises(StudyError) as info:
        study_from_dict(dict(STUDY, name=name), name="tiny")
    assert info.value.field == "name"


def test_plain_names_pass_and_paths_stay_under_their_folder(tmp_path):
    assert check_file_name("short-2_a..b é") == "short-2_a..b é"
    assert path_under(tmp_path, "runs", "a.npz") == tmp_path / "runs" / "a.npz"
    for parts in (("..", "a.npz"), ("/etc/passwd",), ("runs", "..", "..", "x")):
        with pytest.raises(UserInputError):
            path_under(tmp_path, *parts)
    (tmp_path / "link").symlink_to("/")
    with pytest.raises(UserInputError):
        path_under(tmp_path, "link", "etc")


def test_run_with_a_hostile_name_writes_nothing_anywhere(tmp_path):
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    (work / "evil.toml").write_text(toml_text(scenario(name="../../evil")))
    before = tree(tmp_path)
    out = cli("run", "-s", "evil.toml", "-m", "mtn", "--out", "o", cwd=work)
    assert out.returncode == 2 and out.stderr.count("\n") == 1, out.stderr
    assert "name:" in out.stderr and "Traceback" not in out.stderr
    assert tree(tmp_path) == before


# ---------------------------------------------------------------- sweeps: lock, orphans
def _hold_lock(folder: Path) -> subprocess.Popen:
    code = ("import sys, time; from torquemin.sweeps.sweep import ResultsFolder; "
            "ResultsFolder(sys.argv[1]).lock(); print('held', flush=True); time.sleep(60)")
    proc = subprocess.Popen([sys.executable, "-c", code, str(folder)], stdout=subprocess.PIPE,
                            text=True, env=dict(os.environ, PYTHONPATH=str(SRC)))
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_second_sweep_on_a_locked_folder_is_refused_naming_the_holder(tmp_path):
    pytest.importorskip("pyarrow")
    from torquemin.sweeps.study import study_from_dict
    from torquemin.sweeps.sweep import SweepBusy, run_sweep

    study = study_from_dict(STUDY, name="tiny")
    holder = _hold_lock(tmp_path / "out")
    try:
        with pytest.raises(SweepBusy, match=f"process {holder.pid}") as info:
            run_sweep(study, tmp_path / "out", workers=0, progress=False)
        assert info.value.field == "--out"
        assert not (tmp_path / "out" / "runs").exists()
    finally:
        holder.kill()
        holder.wait()
    # the holder was killed: its lock is stale and taken over
    report = run_sweep(study, tmp_path / "out", workers=0, progress=False)
    assert report.computed == report.total == 9
    assert (tmp_path / "out" / ".lock").read_text().strip() == str(os.getpid())


def test_two_sweeps_started_together_never_compute_a_run_twice(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    study = tmp_path / "tiny.toml"
    study.write_text(toml_text({k: v for k, v in STUDY.items() if k != "methods"})
                     + '[[methods]]\nname = "mtn"\n[[methods]]\nname = "mtnd"\n'
                     'damping = [5.0, 10.0]\n')
    env = dict(os.environ, PYTHONPATH=str(SRC))
    args = [sys.executable, "-m", "torquemin.cli", "sweep", str(study), "--out",
            str(tmp_path / "out"), "--workers", "0"]
    procs = [subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for _ in range(2)]
    outputs = [p.communicate(timeout=120) for p in procs]
    codes = [p.returncode for p in procs]
    for code, (_, err) in zip(codes, outputs):
        assert code == 0 or (code == 2 and "is being swept by process" in err), err
    ids = [i for part in sorted((tmp_path / "out" / "runs").glob("part-*.parquet"))
           for i in pq.read_table(part, columns=["run_id"]).column(0).to_pylist()]
    assert len(ids) == len(set(ids)) == 9


def _descendants(pid: int) -> set[int]:
    """Process ids whose parent chain reaches ``pid`` (from /proc)."""
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            parents[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    out, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, parent in parents.items() if parent in frontier} - out
        out |= frontier
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_a_killed_sweep_leaves_no_process_behind(tmp_path):
    pytest.importorskip("pyarrow")
    study = tmp_path / "long.toml"
    data = copy.deepcopy(STUDY)
    data["motions"]["count"] = 400
    study.write_text(toml_text({k: v for k, v in data.items() if k != "methods"})
                     + '[[methods]]\nname = "ptr"\n')
    proc = subprocess.Popen([sys.executable, "-m", "torquemin.cli", "sweep", str(study),
                             "--out", str(tmp_path / "out"), "--workers", "2"],
                            env=dict(os.environ, PYTHONPATH=str(SRC)),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    children: set[int] = set()
    while time.monotonic() < deadline:  # until both workers and the tracker exist
        children = _descendants(proc.pid)
        if len(children) >= 3 and list((tmp_path / "out" / "runs").glob("part-*")):
            break
        time.sleep(0.2)
    assert len(children) >= 2, "the sweep started no workers"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and any(_alive(p) for p in children):
        time.sleep(0.1)
    assert not [p for p in children if _alive(p)]


# ---------------------------------------------------------------- damaged parts
def test_a_damaged_part_is_set_aside_by_sweep_and_read_around_by_summarize(tmp_path, capsys):
    pq = pytest.importorskip("pyarrow.parquet")
    from torquemin.sweeps.study import study_from_dict
    from torquemin.sweeps.summarize import summarize
    from torquemin.sweeps.sweep import PART_ROWS, load_table, run_sweep

    study = study_from_dict(STUDY, name="tiny")
    out = tmp_path / "out"
    run_sweep(study, out, workers=0, progress=False, max_runs=4)
    run_sweep(study, out, workers=0, progress=False)
    parts = sorted((out / "runs").glob("part-*.parquet"))
    assert len(parts) == 2 and PART_ROWS > 9
    first_rows = pq.read_metadata(parts[0]).num_rows
    parts[0].write_bytes(parts[0].read_bytes()[:-40])  # truncated: its footer is gone
    (out / "runs" / "part-zero.parquet").write_bytes(b"")
    summary = summarize(out, figures=False)
    assert sum(row["runs"] for row in summary.rows) == 9 - first_rows
    assert any("2 damaged parts skipped" in w for w in summary.warnings)
    with pytest.raises(UserInputError, match="damaged"):
        load_table(out)

    report = run_sweep(study, out, workers=0, progress=False)
    assert "is damaged" in capsys.readouterr().err
    assert report.computed == first_rows
    assert sorted(p.name for p in (out / "quarantine").iterdir()) == sorted(
        [parts[0].name, "part-zero.parquet"])
    ids = load_table(out).column("run_id").to_pylist()
    assert len(ids) == len(set(ids)) == 9
    assert summarize(out, figures=False).warnings == []


# ---------------------------------------------------------------- files read defensively
def test_bytes_that_are_not_utf8_are_one_line_naming_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"\xff\xfe" + toml_text(SHORT).encode())
    with pytest.raises(ScenarioError, match="bad.toml is not UTF-8"):
        load_scenario(bad)
    from torquemin.sweeps.study import StudyError, load_study

    with pytest.raises(StudyError, match="bad.toml is not UTF-8"):
        load_study(bad)
    out = cli("run", "-s", str(bad), "-m", "mtn")
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "bad.toml" in out.stderr


@pytest.mark.parametrize("content", [b"[1, 2]", b'{"fingerprint": 3}', b"\xff", b"{", b""])
def test_a_study_json_of_the_wrong_shape_is_refused(tmp_path, content):
    pytest.importorskip("pyarrow")
    from torquemin.sweeps.study import study_from_dict
    from torquemin.sweeps.summarize import summarize
    from torquemin.sweeps.sweep import SweepFolderError, run_sweep

    (tmp_path / "study.json").write_bytes(content)
    with pytest.raises(SweepFolderError, match="study.json"):
        run_sweep(study_from_dict(STUDY, name="tiny"), tmp_path, workers=0, progress=False)
    with pytest.raises(SweepFolderError, match="study.json"):
        summarize(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".lock", "study.json"]


def test_sweep_out_on_a_file_is_one_line(tmp_path):
    (tmp_path / "file").write_text("x")
    study = tmp_path / "tiny.toml"
    study.write_text(toml_text({k: v for k, v in STUDY.items() if k != "methods"})
                     + '[[methods]]\nname = "mtn"\n')
    out = cli("sweep", str(study), "--out", str(tmp_path / "file"), "--workers", "0")
    assert out.returncode == 2 and "is a file" in out.stderr
    assert out.stderr.strip().splitlines()[-1].startswith("error: --out")


@pytest.mark.parametrize("damage", ["truncate", "flip", "empty", "text"])
def test_a_damaged_result_archive_is_one_line(tmp_path, damage):
    result = tm.simulate(tm.load_scenario("short").problem(), tm.make_method("mtn"))
    path = result.save(tmp_path / "r.npz")
    data = path.read_bytes()
    path.write_bytes({"truncate": data[: len(data) // 2],
                      "flip": data[:200] + bytes([data[200] ^ 0xFF]) + data[201:],
                      "empty": b"", "text": b"\xff\xfe garbage"}[damage])
    try:
        loaded = tm.Result.load(path)
    except ResultFormatError as exc:
        assert str(path) in str(exc) and "\n" not in str(exc)
    else:  # a flip in a stored (uncompressed) byte may leave a readable archive
        assert damage == "flip" and loaded.steps == result.steps


def test_a_tampered_manifest_is_refused_before_anything_is_drawn(tmp_path):
    from torquemin.core.result import FORMAT_VERSION
    from torquemin.report.folder import LAYOUT_VERSION, ReportFolder

    good = {"layout_version": LAYOUT_VERSION, "result_format": FORMAT_VERSION,
            "scenarios": ["short"], "runs": [{"scenario": "short", "method": "mtn"}]}
    for manifest in ([1], dict(good, scenarios="short"), dict(good, scenarios=["../x"]),
                     dict(good, runs=[{"scenario": "long", "method": "mtn"}]),
                     dict(good, runs=[["short"]]),
                     dict(good, runs=[{"scenario": "short", "method": "mtn",
                                       "preview_steps": "9"}])):
        (tmp_path / "manifest.json").write_text(json.dumps(manifest))
        with pytest.raises(ResultFormatError, match="manifest.json"):
            ReportFolder.open(tmp_path)
    out = cli("plot", str(tmp_path))
    assert out.returncode == 2 and out.stderr.count("\n") == 1, out.stderr
    assert "manifest.json" in out.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["manifest.json"]


# ---------------------------------------------------------------- full disk
@pytest.fixture
def tiny_disk(tmp_path):
    """A 64 KiB tmpfs (needs root and a kernel that lets this process mount)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(disk)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)


def test_a_full_disk_is_one_line_naming_the_path_and_leaves_nothing(tiny_disk):
    big = np.random.default_rng(0).bytes(200_000)
    with pytest.raises(WriteError, match=f"cannot write {tiny_disk / 'big.bin'}: no space"):
        write_atomic(tiny_disk / "big.bin", big)
    assert list(tiny_disk.iterdir()) == []
    out = cli("run", "-s", "long", "-m", "mtn", "--out", str(tiny_disk / "o"))
    assert out.returncode == 1, out.stderr
    assert out.stderr.count("\n") == 1 and "no space left" in out.stderr
    assert [p.name for p in (tiny_disk / "o").iterdir()] == []


def test_a_permission_error_on_write_names_the_path(tmp_path):
    if os.geteuid() == 0:
        pytest.skip("root writes through permissions")
    folder = tmp_path / "ro"
    folder.mkdir(mode=0o500)
    with pytest.raises(WriteError, match=str(folder / "x.txt")):
        write_atomic(folder / "x.txt", "x")


# ---------------------------------------------------------------- size caps
def test_a_simulation_larger_than_the_sample_cap_is_refused_before_allocating():
    with pytest.raises(ScenarioError, match="1e\\+07") as info:
        scenario_from_dict(scenario(control__dt=1e-12), name="short")
    assert info.value.field == "control.dt"
    with pytest.raises(ScenarioError, match="samples"):
        scenario_from_dict(scenario(trajectory__hold=1e7), name="short")
    problem = tm.load_scenario("short").problem()
    with pytest.raises(UserInputError, match="samples") as info:
        tm.simulate(problem, tm.make_method("mtn"), hold=MAX_SAMPLES * problem.dt)
    assert info.value.field == "dt"


def test_preview_sizes_are_capped():
    with pytest.raises(MethodError, match="preview_samples must be <= 1000"):
        tm.make_method("mbpb", preview_samples=1_000_000_000)
    with pytest.raises(MethodError, match="preview_steps must be <="):
        tm.make_method("mbp", preview_steps=10**12)


def test_a_study_above_the_run_cap_needs_confirmation(tmp_path):
    pytest.importorskip("pyarrow")
    from torquemin.sweeps.study import study_from_dict
    from torquemin.sweeps.sweep import run_sweep

    study = study_from_dict(STUDY, name="tiny")
    with pytest.raises(UserInputError, match="has 9 runs") as info:
        run_sweep(study, tmp_path / "out", workers=0, progress=False, max_total=5)
    assert info.value.field == "--yes" and not (tmp_path / "out").exists()
    report = run_sweep(study, tmp_path / "out", workers=0, progress=False, max_total=5,
                       confirm=True, max_runs=2)
    assert report.computed == 2 and report.remaining == 7


def test_a_huge_study_is_counted_and_refused_at_once(tmp_path):
    data = copy.deepcopy(STUDY)
    data["motions"]["count"] = 10**10
    study = tmp_path / "huge.toml"
    study.write_text(toml_text({k: v for k, v in data.items() if k != "methods"})
                     + '[[methods]]\nname = "mtn"\n')
    start = time.monotonic()
    out = cli("sweep", str(study), "--out", str(tmp_path / "out"), "--workers", "0")
    assert out.returncode == 2 and "10000000000 runs" in out.stderr and "--yes" in out.stderr
    assert time.monotonic() - start < 60
    assert not (tmp_path / "out").exists()


def test_a_refused_scheduler_creates_nothing(tmp_path):
    pytest.importorskip("distributed")
    from torquemin.sweeps.study import study_from_dict
    from torquemin.sweeps.sweep import SchedulerError, run_sweep

    with pytest.raises(SchedulerError):
        run_sweep(study_from_dict(STUDY, name="tiny"), tmp_path / "out",
                  scheduler="not-an-address", progress=False)
    assert not (tmp_path / "out").exists()


def test_optimal_out_is_not_created_for_a_bad_scenario(tmp_path):
    out = cli("optimal", "-s", "nope", "--out", str(tmp_path / "o"))
    assert out.returncode == 2 and not (tmp_path / "o").exists()


# ---------------------------------------------------------------- numpy warnings
@pytest.mark.parametrize("method", ["mtn", "mbp", "ptr"])
def test_numpy_warnings_inside_a_step_are_a_breakdown_never_printed(method):
    for changes in ({"control__kp": 1e300}, {"robot__link_masses": [1e-300] * 3}):
        loaded = scenario_from_dict(scenario(**changes), name="short")
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # any warning fails the test
            result = tm.run_scenario(loaded, method)
            if result.steps:
                tm.metrics(result)
        if "robot__link_masses" in changes:
            assert result.error and "numerical breakdown" in result.error


def test_kp_1e300_prints_no_warning_from_the_cli(tmp_path):
    (tmp_path / "kp.toml").write_text(toml_text(scenario(control__kp=1e300)))
    out = cli("run", "-s", str(tmp_path / "kp.toml"), "-m", "mtn")
    assert "Warning" not in out.stderr and "Traceback" not in out.stderr
    assert out.stderr.count("\n") <= 1


# ---------------------------------------------------------------- the command line
def test_a_repeated_param_is_refused(capsys):
    with pytest.raises(UserInputError, match="'damping' is given twice") as info:
        parse_params(["damping=5", "damping=6"])
    assert info.value.field == "--param"
    assert main(["run", "-s", "short", "-m", "mtnd", "-p", "damping=5", "-p",
                 "damping=6"]) == 2
    assert capsys.readouterr().err.count("\n") == 1


@pytest.mark.parametrize("argv", [["run", "-s", "short"], ["run", "--bogus"], ["nope"],
                                  ["reproduce", "--jobs", "0"], ["sweep"]])
def test_usage_errors_print_one_line(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: "), err


# ---------------------------------------------------------------- the API
@pytest.mark.parametrize("call", [
    lambda: tm.load_scenario(3),
    lambda: tm.load_scenario(None),
    lambda: tm.make_method(None),
    lambda: tm.make_method(3.5),
    lambda: tm.make_method("mtnd", damping="x"),
    lambda: tm.run_scenario("short", "mtn", params=["damping"]),
    lambda: tm.run_scenario(42, "mtn"),
    lambda: tm.simulate(None, tm.make_method("mtn")),
    lambda: tm.simulate(tm.load_scenario("short").problem(), "mtn"),
    lambda: tm.simulate(tm.load_scenario("short").problem(), tm.make_method("mtn"),
                        hold=float("nan")),
    lambda: tm.Result.load(None),
    lambda: tm.Result.load("/nonexistent/r.npz"),
    lambda: scenario_from_dict([1, 2], name="x"),
])
def test_the_api_raises_torquemin_errors_for_bad_arguments(call):
    with pytest.raises(TorqueminError) as info:
        call()
    assert isinstance(info.value, UserInputError) and info.value.field


def test_the_sweep_api_checks_its_arguments(tmp_path):
    pytest.importorskip("pyarrow")
    from torquemin.sweeps.sweep import run_sweep, load_table

    with pytest.raises(UserInputError, match="must be a Study"):
        run_sweep({"name": "x"}, tmp_path)
    with pytest.raises(UserInputError, match="no finished runs"):
        load_table(tmp_path)


def test_plot_refuses_a_damaged_scenario_copy_before_drawing_anything(tmp_path):
    from torquemin.core.result import FORMAT_VERSION
    from torquemin.report.folder import LAYOUT_VERSION
    from torquemin.report.reproduce import plot

    (tmp_path / "manifest.json").write_text(json.dumps(
        {"layout_version": LAYOUT_VERSION, "result_format": FORMAT_VERSION,
         "scenarios": ["short"], "runs": [{"scenario": "short", "method": "mtn"}]}))
    result = tm.simulate(tm.load_scenario("short").problem(), tm.make_method("mtn"),
                         meta={"scenario": "short"})
    result.save(tmp_path / "runs" / "short_mtn.npz")
    (tmp_path / "runs" / "short.toml").write_bytes(b"[robot]\nkind = \xff\n")
    with pytest.raises(ResultFormatError, match="short.toml") as info:
        plot(tmp_path, progress=False, workers=1)
    assert "\n" not in str(info.value)
    assert not list(tmp_path.rglob("*.png")) and not list(tmp_path.rglob("*.html"))
