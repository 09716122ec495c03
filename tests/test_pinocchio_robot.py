"""URDF robots through Pinocchio: the same arm as the analytic one, dynamics identities
on the Panda, the pose task, and one-line errors for bad input."""

import dataclasses
import pickle

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

import torquemin as tm  # noqa: E402
from torquemin.errors import UserInputError  # noqa: E402
from torquemin.robots import report_arm  # noqa: E402
from torquemin.robots.pinocchio import (PinocchioRobot, from_planar_arm,  # noqa: E402
                                        installed_robot, load_urdf)
from torquemin.robots.planar import PlanarArm  # noqa: E402
from torquemin.scenarios import scenario_from_dict  # noqa: E402
from torquemin.simulate import simulate  # noqa: E402

FIELDS = ("M", "S", "g", "J", "h", "x")


@pytest.fixture(scope="module")
def panda():
    return installed_robot("panda")


def random_states(rng, n, count):
    return [(rng.uniform(-np.pi, np.pi, n), rng.uniform(-2, 2, n)) for _ in range(count)]


@pytest.mark.parametrize("gravity", [(0.0, 0.0), (0.0, -9.81)])
def test_planar_arm_through_pinocchio_is_the_analytic_arm(rng, gravity):
    arms = [report_arm(),
            PlanarArm(link_lengths=[0.5, 0.4, 0.3, 0.2], link_masses=[4, 3, 2, 1],
                      link_com=[0.2, 0.1, 0.15, 0.05], link_inertia=[0.1, 0.05, 0.02, 0.01],
                      torque_limits=[30, 15, 6, 2], q0=[0.5, -1.0, -0.5, -0.5])]
    for arm in arms:
        arm = dataclasses.replace(arm, gravity=np.array(gravity))
        robot = from_planar_arm(arm)
        assert robot.n_joints == arm.n_joints and robot.task_dim == 2
        np.testing.assert_array_equal(robot.torque_upper, arm.torque_upper)
        for q, qd in random_states(rng, arm.n_joints, 5):
            a, b = arm.snapshot(q, qd), robot.snapshot(q, qd)
            for name in FIELDS:
                np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=0,
                                           atol=1e-9 * max(1.0, np.abs(getattr(a, name)).max()),
                                           err_msg=name)


def _replace_robot(scenario, robot):
    return dataclasses.replace(scenario, robot=robot)


def _same_metrics(a, b, rtol=1e-6):
    for key in ("peak_abs_torque", "over_limit_fraction", "max_torque_norm",
                "torque_norm_sq_integral", "max_joint_speed_norm", "final_joint_speed_norm",
                "max_tracking_error", "steps", "status_counts"):
        if isinstance(a[key], dict):
            assert a[key] == b[key], key
        else:
            np.testing.assert_allclose(b[key], a[key], rtol=rtol, atol=1e-12, err_msg=key)


CASES = [(s, m) for s in ("short", "long") for m in tm.METHODS]


@pytest.mark.parametrize("scenario,method", CASES)
def test_same_metrics_through_pinocchio(scenario, method):
    analytic = tm.load_scenario(scenario)
    through_pin = _replace_robot(analytic, from_planar_arm(analytic.robot))
    a, b = (tm.metrics(simulate(s.problem(), tm.make_method(method)))
            for s in (analytic, through_pin))
    _same_metrics(a, b)


def test_panda_dynamics_identities(panda, rng):
    """On random states: M is crba's (symmetrised) and its columns are rnea at qd = 0;
    rnea = M qdd + S qd + g; J and h against finite differences; Mdot - 2 S skew."""
    model, data = panda.model, panda.model.createData()
    n, eps = panda.n_joints, 1e-6
    assert n == 7 and panda.task_dim == 3
    for q, qd in random_states(rng, n, 4):
        qdd = rng.normal(size=n)
        s = panda.snapshot(q, qd)
        crba = pin.crba(model, data, q)
        np.testing.assert_allclose(np.triu(s.M), np.triu(crba), atol=1e-12)
        np.testing.assert_allclose(s.M, s.M.T, atol=0)
        assert np.linalg.eigvalsh(s.M).min() > 0
        g = pin.rnea(model, data, q, np.zeros(n), np.zeros(n))
        columns = np.column_stack([pin.rnea(model, data, q, np.zeros(n), e) - g
                                   for e in np.eye(n)])
        np.testing.assert_allclose(s.M, columns, atol=1e-10)
        np.testing.assert_allclose(pin.rnea(model, data, q, qd, qdd),
                                   s.M @ qdd + s.S @ qd + s.g, atol=1e-10)
        J_fd = np.column_stack([(panda.task_value(q + eps * e) - panda.task_value(q - eps * e))
                                / (2 * eps) for e in np.eye(n)])
        np.testing.assert_allclose(s.J, J_fd, atol=1e-8)
        Jqd_fd = (panda.snapshot(q + eps * qd, qd).J - panda.snapshot(q - eps * qd, qd).J) @ qd
        np.testing.assert_allclose(s.h, Jqd_fd / (2 * eps), atol=1e-7)
        Mdot = (panda.snapshot(q + eps * qd, qd).M - panda.snapshot(q - eps * qd, qd).M) / (2 * eps)
        skew = Mdot - 2 * s.S
        np.testing.assert_allclose(skew, -skew.T, atol=1e-7)


def test_pose_task_error_is_the_log_map(rng):
    """Pose task: J against differences of the SO(3) error, h against differences of
    J qd, and a small rotation gives back its rotation vector."""
    robot = installed_robot("panda", task="pose")
    n, eps = robot.n_joints, 1e-6
    assert robot.task_dim == 6
    for q, qd in random_states(rng, n, 3):
        s = robot.snapshot(q, qd)
        assert s.x.shape == (12,) and s.J.shape == (6, n)
        J_fd = np.column_stack([robot.task_error(robot.task_value(q + eps * e),
                                                 robot.task_value(q - eps * e)) / (2 * eps)
                                for e in np.eye(n)])
        np.testing.assert_allclose(s.J, J_fd, atol=1e-8)
        Jqd_fd = (robot.snapshot(q + eps * qd, qd).J - robot.snapshot(q - eps * qd, qd).J) @ qd
        np.testing.assert_allclose(s.h, Jqd_fd / (2 * eps), atol=1e-7)
    x = robot.task_value(robot.q0)
    w = np.array([0.01, -0.02, 0.03])
    rotated = np.concatenate([x[:3] + 0.1, (pin.exp3(w) @ x[3:].reshape(3, 3)).ravel()])
    np.testing.assert_allclose(robot.task_error(rotated, x), np.concatenate([[0.1] * 3, w]),
                               atol=1e-12)


def test_pose_scenario_holds_the_orientation():
    scenario = scenario_from_dict({
        "robot": {"kind": "urdf", "robot": "panda", "task": "pose"},
        "trajectory": {"kind": "quintic_line", "displacement": [0.05, 0.05, 0.0],
                       "duration": 0.2},
        "control": {"dt": 0.001, "kp": 10.0, "kd": 1.0}}, name="pose")
    result = simulate(scenario.problem(), tm.make_method("mtnd"))
    assert result.error is None and result.x.shape == (result.steps, 12)
    robot = scenario.robot
    start = robot.task_value(robot.q0)
    np.testing.assert_allclose(result.x_desired[-1, 3:], start[3:])
    np.testing.assert_allclose(result.x_desired[-1, :3], start[:3] + [0.05, 0.05, 0.0])
    assert tm.metrics(result)["max_tracking_error"] < 1e-3


def test_pickles_by_rebuilding(panda):
    back = pickle.loads(pickle.dumps(panda))
    q = panda.q0 + 0.1
    np.testing.assert_array_equal(back.snapshot(q, q).M, panda.snapshot(q, q).M)
    assert back.frame == panda.frame and back.joint_names == panda.joint_names


def test_locked_fingers_and_limits_from_the_urdf(panda):
    assert "panda_finger_joint1" not in panda.joint_names and panda.n_joints == 7
    np.testing.assert_array_equal(panda.torque_upper, [87, 87, 87, 87, 12, 12, 12])
    custom = installed_robot("panda", torque_limits=[50.0] * 7)
    np.testing.assert_array_equal(custom.torque_lower, [-50.0] * 7)


@pytest.mark.parametrize("kwargs,field,words", [
    ({"frame": "nowhere"}, "robot.frame", ["panda_hand_tcp", "panda_link7"]),
    ({"task": "pose", "locked_joints": ["panda_joint7", "panda_finger_joint1",
                                        "panda_finger_joint2"]}, "robot", ["task dimension"]),
    ({"torque_limits": [1.0, 2.0]}, "robot.torque_limits", ["7"]),
    ({"locked_joints": ["elbow"]}, "robot.locked_joints", ["panda_joint1"]),
    ({"task": "orientation"}, "robot.task", ["planar", "position", "pose"]),
])
def test_bad_robot_options(kwargs, field, words):
    with pytest.raises(UserInputError) as info:
        installed_robot("panda", **kwargs)
    message = str(info.value)
    assert info.value.field == field and "\n" not in message
    assert all(w in message for w in words), message


def test_bad_urdf_files(tmp_path):
    with pytest.raises(UserInputError, match="no URDF file"):
        load_urdf(tmp_path / "missing.urdf")
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(UserInputError, match="does not parse"):
        load_urdf(broken)
    not_urdf = tmp_path / "scene.urdf"
    not_urdf.write_text("<mujoco/>")
    with pytest.raises(UserInputError, match="not a URDF"):
        load_urdf(not_urdf)
    bad_joint = tmp_path / "bad_joint.urdf"
    bad_joint.write_text("<robot name='x'><link name='a'/><link name='b'/><joint name='j' "
                         "type='revolute'><parent link='a'/><child link='nobody'/></joint></robot>")
    with pytest.raises(UserInputError) as info:
        load_urdf(bad_joint)
    assert info.value.field == "robot.urdf" and "\n" not in str(info.value)
    with pytest.raises(UserInputError, match="allowed: panda"):
        installed_robot("r2d2")


def test_urdf_without_effort_limits_asks_for_them(tmp_path):
    arm = report_arm()
    from torquemin.robots.pinocchio import planar_arm_urdf

    text = planar_arm_urdf(arm).replace('effort="54.0"', 'effort="0"')
    path = tmp_path / "arm.urdf"
    path.write_text(text)
    with pytest.raises(UserInputError, match="joint1.*torque_limits"):
        load_urdf(path, task="planar", frame="end_effector")
    robot = load_urdf(path, task="planar", frame="end_effector", torque_limits=[54, 24, 6])
    assert isinstance(robot, PinocchioRobot) and robot.name == "arm"
