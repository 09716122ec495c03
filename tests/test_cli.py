"""The command line: JSON output, saved files, and one-line errors with exit 2."""

import json
import subprocess
import sys

import pytest

from torquemin.cli import main

JSON_KEYS = {"scenario", "method", "steps", "dt", "peak_abs_torque", "torque_limits",
             "over_limit_fraction", "max_torque_norm", "torque_norm_sq_integral",
             "max_joint_speed_norm", "final_joint_speed_norm", "max_tracking_error",
             "step_time_us_median", "status_counts"}

GOOD = """
[robot]
kind = "planar"
link_lengths = [1.0, 1.0, 1.0]
link_masses = [10.0, 10.0, 10.0]
gravity = [0.0, 0.0]
torque_limits = [54.0, 24.0, 6.0]
q0_deg = [-45.0, 135.0, -135.0]
[trajectory]
kind = "quintic_line"
displacement = [0.1, 0.1]
duration = 0.3
[control]
dt = 0.001
kp = 10.0
kd = 1.0
"""


def run_cli(args, capsys):
    code = main(args)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_run_json_has_exactly_the_documented_keys(capsys):
    code, out, err = run_cli(["run", "--scenario", "short", "--method", "mbp", "--json",
                              "--param", "preview_steps=50"], capsys)
    assert code == 0, err
    values = json.loads(out)
    assert JSON_KEYS <= set(values)
    assert values["method"] == "mbp" and values["steps"] == 634
    assert len(values["peak_abs_torque"]) == 3


def test_run_out_saves_result_and_figure(tmp_path, capsys):
    code, out, err = run_cli(["run", "-s", "short", "-m", "mtn", "-o", str(tmp_path)], capsys)
    assert code == 0, err
    assert (tmp_path / "short_mtn.npz").stat().st_size > 0
    assert (tmp_path / "short_mtn_torque.png").read_bytes()[:4] == b"\x89PNG"
    from torquemin import Result

    assert Result.load(tmp_path / "short_mtn.npz").steps == 634


def test_user_scenario_file(tmp_path, capsys):
    path = tmp_path / "mine.toml"
    path.write_text(GOOD)
    code, out, err = run_cli(["run", "-s", str(path), "-m", "mtnd", "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["scenario"] == "mine"


BAD_FILES = {
    "wrong type": (("link_masses = [10.0, 10.0, 10.0]", 'link_masses = "heavy"'), "robot.link_masses"),
    "negative mass": (("link_masses = [10.0, 10.0, 10.0]", "link_masses = [10.0, -1.0, 10.0]"), "robot.link_masses"),
    "negative length": (("link_lengths = [1.0, 1.0, 1.0]", "link_lengths = [1.0, 0.0, 1.0]"), "robot.link_lengths"),
    "q0 length": (("q0_deg = [-45.0, 135.0, -135.0]", "q0_deg = [-45.0, 135.0]"), "robot.q0_deg"),
    "dt": (("dt = 0.001", "dt = 0.0"), "control.dt"),
    "limits": (("torque_limits = [54.0, 24.0, 6.0]", "torque_limits = [54.0, -24.0, 6.0]"), "robot.torque_limits"),
    "missing": (("kd = 1.0", ""), "control.kd"),
    "unreachable": (("displacement = [0.1, 0.1]", "displacement = [2.0, 2.0]"), "trajectory.displacement"),
    "singular start": (("q0_deg = [-45.0, 135.0, -135.0]", "q0_deg = [0.0, 0.0, 0.0]"), "robot.q0_deg"),
    "unknown key": (("kd = 1.0", "kd = 1.0\nki = 3"), "[control]"),
    "unknown kind": (('kind = "quintic_line"', 'kind = "spline"'), "trajectory.kind"),
    "not toml": (("[control]", "[control"), "not valid TOML"),
    "non-redundant": (("link_lengths = [1.0, 1.0, 1.0]\nlink_masses = [10.0, 10.0, 10.0]",
                       "link_lengths = [1.0, 1.0]\nlink_masses = [10.0, 10.0]"), "robot"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_scenario_files_exit_2_with_one_line(case, tmp_path, capsys):
    (old, new), field = BAD_FILES[case]
    assert old in GOOD
    path = tmp_path / "bad.toml"
    path.write_text(GOOD.replace(old, new))
    out_dir = tmp_path / "out"
    code, out, err = run_cli(["run", "-s", str(path), "-m", "mtn", "-o", str(out_dir)], capsys)
    assert code == 2
    assert err.count("\n") == 1 and field in err, err
    assert "Traceback" not in err
    assert not out_dir.exists()  # nothing written


@pytest.mark.parametrize("args,field", [
    (["run", "-s", "short", "-m", "nope"], "method"),
    (["run", "-s", "short", "-m", "mbp", "-p", "horizon=3"], "param"),
    (["run", "-s", "short", "-m", "mbp", "-p", "preview_steps=-1"], "param"),
    (["run", "-s", "short", "-m", "mbp", "-p", "preview_steps"], "--param"),
    (["run", "-s", "nowhere", "-m", "mtn"], "scenario"),
    (["run", "-s", "nowhere.toml", "-m", "mtn"], "scenario"),
    (["compare", "-s", "nowhere"], "scenario"),
])
def test_bad_arguments_exit_2_with_one_line(args, field, capsys):
    code, out, err = run_cli(args, capsys)
    assert code == 2
    assert err.count("\n") == 1 and field in err, err


def test_listing_commands(capsys):
    code, out, _ = run_cli(["methods"], capsys)
    assert code == 0
    assert [line.split()[0] for line in out.splitlines()][:6] == ["mtn", "mtnb", "ptr", "mbp", "mtnd", "mbpd"]
    code, out, _ = run_cli(["scenarios"], capsys)
    assert {"short", "long"} <= {line.split()[0] for line in out.splitlines()}


def test_console_script_exit_status(tmp_path):
    """The installed entry point itself: status 2 and no traceback."""
    proc = subprocess.run([sys.executable, "-m", "torquemin.cli", "run", "-s", "short",
                           "-m", "nope"], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith("error: method") and "Traceback" not in proc.stderr
