"""The shipped real-robot scenarios: every method keeps its task constraint on the
Panda, the scenarios load and run, and bad URDF scenarios fail in one line."""

import dataclasses
import sys

import numpy as np
import pytest

pytest.importorskip("pinocchio")

import torquemin as tm  # noqa: E402
from torquemin.cli import main  # noqa: E402
from torquemin.scenarios import load_scenario  # noqa: E402
from torquemin.simulate import sample_count  # noqa: E402


@pytest.fixture(scope="module")
def panda_line():
    return load_scenario("panda_line")


def test_panda_line_is_what_it_says(panda_line):
    robot, line = panda_line.robot, panda_line.trajectory
    assert robot.n_joints == 7 and robot.task_dim == 3
    np.testing.assert_array_equal(robot.torque_upper, [87, 87, 87, 87, 12, 12, 12])
    np.testing.assert_allclose(np.linalg.norm(line.displacement), 0.3)
    np.testing.assert_allclose(robot.gravity, [0, 0, -9.81])
    assert np.abs(robot.snapshot(robot.q0, np.zeros(7)).g).max() > 1  # gravity is in n


# PTR takes about 8 ms a step on the Panda (its exact solve is a bound-constrained Newton
# method in n - m = 4 dimensions there); it runs the first 0.2 s here, the others the
# whole motion.
@pytest.mark.parametrize("method", list(tm.METHODS))
def test_every_method_keeps_the_task_on_the_panda(panda_line, method, first_part):
    if method == "mpc":
        pytest.skip("mpc holds the task in a tube, not the acceleration-level task row")
    problem = panda_line.problem()
    if method == "ptr":
        problem = dataclasses.replace(problem, trajectory=first_part(problem.trajectory, 0.2))
    result = tm.simulate(problem, tm.make_method(method))
    assert result.error is None
    assert result.steps == sample_count(problem.trajectory.duration, problem.dt)
    robot = panda_line.robot
    worst = 0.0
    for k in range(result.steps):
        q, qd, qdd, t = result.q[k], result.qd[k], result.qdd[k], result.t[k]
        snap = robot.snapshot(q, qd)
        np.testing.assert_allclose(result.tau[k], snap.M @ qdd + snap.n, rtol=1e-10, atol=1e-8)
        if method == "ptr":  # PTR's task is the velocity at the next sample
            nxt = robot.snapshot(q + qd * problem.dt, qd + qdd * problem.dt)
            x_d, xd_d, _ = problem.reference(t + problem.dt)
            target = xd_d + problem.kp @ robot.task_error(x_d, nxt.x)
            residual, scale = nxt.J @ nxt.qd - target, max(1.0, np.abs(target).max())
        else:
            commanded = problem.task_acceleration(snap, t)
            residual = snap.J @ qdd + snap.h - commanded
            if result.task_slack is not None:  # a bounded method relaxed the task by this
                residual = residual + result.task_slack[k]
            scale = max(1.0, np.abs(commanded).max(), np.abs(snap.h).max())
        worst = max(worst, float(np.abs(residual).max() / scale))
    assert worst < 1e-8, worst


@pytest.mark.parametrize("name,joints,task", [("ur5_line", 6, 3), ("planar4r", 4, 2)])
def test_other_shipped_scenarios_run(name, joints, task):
    scenario = load_scenario(name)
    assert scenario.robot.n_joints == joints and scenario.robot.task_dim == task
    assert joints - task >= 2
    values = tm.metrics(tm.simulate(scenario.problem(), tm.make_method("mtnd")))
    assert values["error"] is None and values["max_tracking_error"] < 5e-3


def test_scenarios_are_listed():
    from torquemin.scenarios import list_scenarios

    assert {"short", "long", "panda_line", "ur5_line", "planar4r"} <= set(list_scenarios())


URDF_SCENARIO = """
[robot]
kind = "urdf"
{robot}
[trajectory]
kind = "quintic_line"
displacement = [0.05, 0.0, 0.0]
duration = 0.2
[control]
dt = 0.001
kp = 10.0
kd = 1.0
"""

BAD = {
    "missing urdf": ('urdf = "nowhere.urdf"', "robot.urdf", "no URDF file"),
    "unparsable urdf": ('urdf = "broken.urdf"', "robot.urdf", "does not parse"),
    "unknown frame": ('robot = "panda"\nframe = "flange"', "robot.frame", "panda_hand_tcp"),
    "unknown robot": ('robot = "r2d2"', "robot.robot", "allowed: panda"),
    "robot and urdf": ('robot = "panda"\nurdf = "x.urdf"', "robot.robot", "exactly one"),
    "task too large": ('robot = "ur5"\ntask = "pose"', "robot", "task dimension"),
    "bad task": ('robot = "ur5"\ntask = "wrench"', "robot.task", "position"),
    "limit count": ('robot = "ur5"\ntorque_limits = [1.0, 2.0]', "robot.torque_limits", "6"),
    "gravity": ('robot = "ur5"\ngravity = [0.0, -9.81]', "robot.gravity", "3"),
    "unknown key": ('robot = "ur5"\nlink_lengths = [1.0]', "[robot]", "allowed"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_urdf_scenarios_fail_in_one_line(case, tmp_path, capsys):
    robot, field, words = BAD[case]
    (tmp_path / "broken.urdf").write_text("<robot name='x'><link name='a'>")
    path = tmp_path / "bad.toml"
    path.write_text(URDF_SCENARIO.format(robot=robot))
    assert main(["run", "-s", str(path), "-m", "mtn"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert field in err and words in err, err


def test_relative_urdf_path_is_read_from_the_scenario_folder(tmp_path):
    from torquemin.robots import report_arm
    from torquemin.robots.pinocchio import planar_arm_urdf

    (tmp_path / "arm.urdf").write_text(planar_arm_urdf(report_arm()))
    path = tmp_path / "mine.toml"
    path.write_text(URDF_SCENARIO.format(
        robot='urdf = "arm.urdf"\ntask = "planar"\nframe = "end_effector"\ngravity = 0\nq0_deg = [-45.0, 135.0, -135.0]')
        .replace("[0.05, 0.0, 0.0]", "[0.05, 0.05]"))
    scenario = load_scenario(path)
    assert scenario.robot.n_joints == 3 and scenario.robot.task_dim == 2
    np.testing.assert_allclose(scenario.trajectory.start, [2 ** 0.5, 1 - 2 ** 0.5], atol=1e-12)


def test_robot_not_installed(monkeypatch, tmp_path):
    from torquemin.errors import UserInputError
    from torquemin.robots import pinocchio as backend

    monkeypatch.setattr(backend, "robots_folder", lambda: tmp_path)
    with pytest.raises(UserInputError, match=r"not installed.*torquemin\[pinocchio\]"):
        backend.installed_robot("panda")


def test_missing_pinocchio_names_the_extra(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "pinocchio", None)
    path = tmp_path / "p.toml"
    path.write_text(URDF_SCENARIO.format(robot='robot = "panda"'))
    assert main(["run", "-s", str(path), "-m", "mtn"]) == 2
    err = capsys.readouterr().err
    assert "torquemin[pinocchio]" in err and err.count("\n") == 1


def test_benchmark_smoke(monkeypatch, capsys):
    """The step-time benchmark runs (a few steps; timings are not checked)."""
    import json
    import runpy
    from pathlib import Path

    script = Path(__file__).parents[1] / "benchmarks" / "robots_step_time.py"
    monkeypatch.setattr(sys, "argv", [str(script), "--method", "mtn", "--method", "mbpd",
                                      "--steps", "3", "--warmup", "1", "--json"])
    runpy.run_path(str(script), run_name="__main__")
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert [r["method"] for r in rows] == ["mtn", "mbpd"]
    assert all(r["joints"] == 7 and r["total_us_median"] > 0 for r in rows)
