"""Joint position and velocity limits (issue 12): read from the URDF and the scenario,
refused when malformed, carried by the result and measured by the metrics; the
discrete-time bounds of methods/limits.py stay feasible from every viable state; the
bounded methods keep every step inside the torque, velocity and position boxes."""

import dataclasses
import warnings

import numpy as np
import pytest

import torquemin as tm
from torquemin.core.metrics import metrics, over_any_limit
from torquemin.core.result import Result
from torquemin.errors import UserInputError
from torquemin.methods.limits import (acceleration_bounds, limit_rows, on_samples,
                                      previewed_velocity_rows)
from torquemin.robots.planar import report_arm
from torquemin.scenarios.schema import scenario_from_dict


def planar_data(**robot):
    table = {"kind": "planar", "link_lengths": [1, 1, 1], "link_masses": [10, 10, 10],
             "torque_limits": [54, 24, 6], "q0_deg": [-45, 135, -135]}
    table.update(robot)
    return {"robot": table,
            "trajectory": {"kind": "bang_bang_line", "displacement": [0.2, 0.2],
                           "acceleration": 2.0},
            "control": {"dt": 0.001, "kp": 10.0, "kd": 1.0}}


# ------------------------------------------------------------------ the model
def test_the_report_arm_has_no_joint_limits():
    arm = report_arm()
    assert np.all(np.isinf(arm.position_lower)) and np.all(arm.position_lower < 0)
    assert np.all(np.isinf(arm.position_upper)) and np.all(arm.position_upper > 0)
    assert np.all(np.isinf(arm.velocity_limits))


def test_limits_from_the_scenario_of_a_planar_arm():
    s = scenario_from_dict(planar_data(position_limits_deg=[[-90, 0], [0, 170], [-170, inf]],
                                       velocity_limits=[1.0, 2.0, inf]), "x")
    assert np.allclose(s.robot.position_lower, np.deg2rad([-90, 0, -170]))
    assert np.allclose(s.robot.position_upper[:2], np.deg2rad([0, 170]))
    assert np.isinf(s.robot.position_upper[2])
    assert np.allclose(s.robot.velocity_limits[:2], [1.0, 2.0])


inf = float("inf")


@pytest.mark.parametrize("robot,field", [
    ({"velocity_limits": [1.0, 2.0]}, "robot.velocity_limits"),
    ({"velocity_limits": [1.0, 0.0, 1.0]}, "robot.velocity_limits"),
    ({"velocity_limits": [1.0, -1.0, 1.0]}, "robot.velocity_limits"),
    ({"position_limits_deg": [[-90, 90], [0, 170]]}, "robot.position_limits_deg"),
    ({"position_limits_deg": [[-90, 90], [170, 0], [-170, 170]]}, "robot.position_limits_deg"),
    ({"position_limits_deg": [[-90, 90], [0, 170], [-100, -170]]}, "robot.position_limits_deg"),
    ({"position_limits_deg": [[-10, 10], [0, 170], [-170, 170]]}, "robot.q0_deg"),
    ({"position_limits_deg": [1, 2, 3]}, "robot.position_limits_deg"),
])
def test_bad_limits_name_their_field(robot, field):
    with pytest.raises(UserInputError) as err:
        scenario_from_dict(planar_data(**robot), "x")
    assert str(err.value).startswith(field + ":")
    assert "\n" not in str(err.value)


def test_bad_limits_exit_2_from_the_cli(tmp_path, capsys):
    from torquemin.cli import main
    path = tmp_path / "bad.toml"
    path.write_text("""
[robot]
kind = "planar"
link_lengths = [1, 1, 1]
link_masses = [10, 10, 10]
torque_limits = [54, 24, 6]
q0_deg = [-45, 135, -135]
velocity_limits = [1, 1]
[trajectory]
kind = "bang_bang_line"
displacement = [0.2, 0.2]
acceleration = 2
[control]
dt = 0.001
kp = 10
kd = 1
""")
    assert main(["run", "-s", str(path), "-m", "mtn", "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: robot.velocity_limits:") and "\n" not in err


@pytest.fixture(scope="module")
def panda_line():
    pytest.importorskip("pinocchio")
    return tm.load_scenario("panda_line")


def test_limits_read_from_the_panda_urdf(panda_line):
    """The Panda's URDF limits, as its datasheet gives them."""
    robot = panda_line.robot
    assert np.allclose(robot.velocity_limits, [2.175] * 4 + [2.61] * 3)
    assert np.allclose(robot.position_upper, [2.8973, 1.7628, 2.8973, -0.0698, 2.8973,
                                              3.7525, 2.8973])
    assert np.allclose(robot.position_lower, [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973,
                                              -0.0175, -2.8973])


def test_a_scenario_overrides_the_urdf_limits():
    pytest.importorskip("pinocchio")
    data = tm.load_scenario("panda_line").data
    data = dict(data, robot=dict(data["robot"], velocity_limits=[1.0] * 7,
                                 position_limits_deg=[[-100, 100]] * 3 + [[-170, -10]]
                                 + [[-100, 100], [-10, 200], [-100, 100]]))
    s = scenario_from_dict(data, "x")
    assert np.allclose(s.robot.velocity_limits, 1.0)
    assert np.allclose(np.rad2deg(s.robot.position_upper)[:3], 100)


def test_a_urdf_joint_without_velocity_limit_is_unlimited_and_said_once(tmp_path):
    pytest.importorskip("pinocchio")
    from torquemin.robots.pinocchio import LimitWarning, from_planar_arm, planar_arm_urdf
    path = tmp_path / "arm.urdf"
    path.write_text(planar_arm_urdf(report_arm()))  # velocity="0": none
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        robot = tm.robots.pinocchio.load_urdf(path, task="planar", frame="end_effector",
                                               q0=report_arm().q0)
    said = [w for w in caught if issubclass(w.category, LimitWarning)]
    assert len(said) == 1 and "velocity" in str(said[0].message)
    assert np.all(np.isinf(robot.velocity_limits))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        from_planar_arm(report_arm())  # the arm's own (no) limits: nothing to say


# ------------------------------------------------------------------ result and metrics
def test_old_results_load_without_limits_and_new_ones_keep_them(tmp_path, panda_line):
    r = tm.simulate(panda_line.problem(), tm.make_method("mtn"), hold=0.0)
    assert np.allclose(r.velocity_limits, panda_line.robot.velocity_limits)
    back = Result.load(r.save(tmp_path / "r.npz"))
    for name in ("position_lower", "position_upper", "velocity_limits"):
        assert np.array_equal(getattr(back, name), getattr(r, name))
    old = dataclasses.replace(r, position_lower=None, position_upper=None,
                              velocity_limits=None)
    old = Result.load(old.save(tmp_path / "old.npz"))
    assert old.velocity_limits is None
    d = metrics(old)
    assert d["peak_normalised_speed"] is None and d["position_limit_margin"] is None


def test_limit_metrics_are_what_they_say(panda_line):
    r = tm.simulate(panda_line.problem(), tm.make_method("mtn"), hold=0.0)
    d = metrics(r)
    v, lo, hi = r.velocity_limits, r.position_lower, r.position_upper
    assert d["peak_normalised_speed"] == pytest.approx(np.max(np.abs(r.qd) / v))
    assert d["position_limit_margin"] == pytest.approx(min(np.min(r.q - lo), np.min(hi - r.q)))
    tol = 1e-6
    over = ((np.abs(r.qd) > v + tol) | (r.q < lo - tol) | (r.q > hi + tol)
            | (r.tau > r.torque_upper + tol) | (r.tau < r.torque_lower - tol)).any(axis=1)
    assert d["steps_over_any_limit"] == int(over.sum()) > 0
    assert np.array_equal(over_any_limit(r), over)


def test_the_report_arm_has_no_limit_metrics():
    r = tm.simulate(tm.load_scenario("short").problem(), tm.make_method("mtn"))
    d = metrics(r)
    assert d["peak_normalised_speed"] is None and d["position_limit_margin"] is None
    assert d["steps_over_any_limit"] == int(np.any(
        (r.tau > r.torque_upper + 1e-6) | (r.tau < r.torque_lower - 1e-6), axis=1).sum())


# ------------------------------------------------------------------ the bounds
def test_viability_bound_never_infeasible_on_viable_states(rng):
    """On random viable states (inside the position and velocity boxes, able to stop
    before either position limit with the deceleration A), the bounds keep a
    non-empty interval that contains the braking accelerations it relies on; and one
    step with any acceleration in it lands on a viable state again."""
    dt, A = 1e-3, 5.0
    n = 7
    checked = 0
    for _ in range(2000):
        lo = rng.uniform(-3, 0, n)
        hi = lo + rng.uniform(0.05, 5, n)
        v = rng.uniform(0.5, 3, n)
        q = rng.uniform(lo, hi)
        qd = rng.uniform(-v, v)
        viable = np.where(qd > 0, qd**2 <= 2 * A * (hi - q), qd**2 <= 2 * A * (q - lo))
        if not viable.all():
            continue
        a_lo, a_hi = acceleration_bounds(q, qd, dt, lo, hi, v, A)
        assert np.all(a_lo <= a_hi)
        # braking toward the nearer side is always allowed
        brake = np.where(qd > 0, -A, A)
        assert np.all((a_lo <= brake + 1e-9) & (brake <= a_hi + 1e-9))
        a = rng.uniform(a_lo, a_hi)
        q1, qd1 = q + dt * qd + 0.5 * dt * dt * a, qd + dt * a
        assert np.all((q1 >= lo - 1e-12) & (q1 <= hi + 1e-12))
        assert np.all(np.abs(qd1) <= v + 1e-12)
        again = np.where(qd1 > 0, qd1**2 <= 2 * A * (hi - q1) + 1e-9,
                         qd1**2 <= 2 * A * (q1 - lo) + 1e-9)
        assert again.all()
        checked += 1
    assert checked > 200


def test_limit_rows_skip_unlimited_joints_and_sit_on_the_current_sample():
    snap = report_arm().snapshot(report_arm().q0, np.array([0.1, 0.0, 0.0]))
    inf3 = np.full(3, np.inf)
    rows = limit_rows(snap, 1e-3, -inf3, inf3, np.array([1.0, np.inf, 2.0]), 5.0)
    assert list(rows.joints) == [0, 2] and rows.feasible
    assert np.allclose(rows.upper, [(1.0 - 0.1) / 1e-3, 2.0 / 1e-3])
    C = on_samples(rows, 9)
    assert C.shape == (2, 9) and np.all(C[:, 3:] == 0)
    C, lower, upper = previewed_velocity_rows(np.array([0.1, 0, 0]), np.array([1, np.inf, 2]),
                                              0.1, 2)
    z = np.ones(9)
    assert np.allclose(C @ z, [0.1, 0.1, 0.2, 0.2])
    assert np.allclose(upper, [0.9, 2.0, 0.9, 2.0])


@pytest.mark.parametrize("method", ["mbpb", "mbpbd", "mbpbr"])
def test_every_bounded_step_on_panda_line_is_inside_all_three_boxes(panda_line, method):
    pytest.importorskip("daqp")
    r = tm.simulate(panda_line.problem(), tm.make_method(method), hold=panda_line.hold)
    assert r.error is None
    assert metrics(r)["steps_over_any_limit"] == 0
    assert np.all(np.abs(r.qd) <= r.velocity_limits)
    assert np.all((r.q >= r.position_lower) & (r.q <= r.position_upper))
