"""The whole-motion optimum on URDF robots (issue 12): the same arm as a URDF (CasADi
Newton-Euler from the Pinocchio model) has the same optimum as the planar arm's closed
form; the optimum is a lower bound of every local method inside its tube; the joint
limits are bounds of the NLP."""

from dataclasses import replace

import numpy as np
import pytest

import torquemin as tm
from torquemin import optimal
from torquemin.errors import UserInputError

pytest.importorskip("casadi")
pytest.importorskip("pinocchio")
pytest.importorskip("daqp")

TUBE = 1e-3  # m: the goal's own tracking tolerance


@pytest.fixture(scope="module")
def scenarios():
    """``short`` on the report arm, and on the same arm as a URDF robot (3 links: a
    2-link arm has no redundancy for a planar task, which torquemin refuses)."""
    from torquemin.robots.pinocchio import from_planar_arm

    planar = tm.load_scenario("short")
    return planar, replace(planar, robot=from_planar_arm(planar.robot))


@pytest.fixture(scope="module")
def solvers(scenarios):
    return tuple(optimal.OptimalSolver(s, tube=TUBE) for s in scenarios)


def test_urdf_optimum_is_the_planar_one(solvers):
    planar, urdf = (s.solve(bounds=True) for s in solvers)
    assert planar.meta["optimal"] and urdf.meta["optimal"]
    a, b = (tm.metrics(r)["torque_norm_sq_integral"] for r in (planar, urdf))
    assert b == pytest.approx(a, rel=1e-7)
    np.testing.assert_allclose(urdf.q, planar.q, atol=1e-6)


def test_urdf_optimum_is_at_most_every_local_method_in_the_tube(solvers, scenarios):
    solver, scenario = solvers[1], scenarios[1]
    free = tm.metrics(solver.solve(bounds=False))["torque_norm_sq_integral"]
    bounded = tm.metrics(solver.solve(bounds=True))["torque_norm_sq_integral"]
    assert free <= bounded * (1 + 1e-9)
    checked = 0
    for name in ("mtn", "mtnb", "ptr", "mbp", "mtnd", "mbpd", "mbpb", "mbpbd", "mbpbr"):
        values = tm.metrics(tm.simulate(scenario.problem(), tm.make_method(name)))
        if values["error"] or values["max_tracking_error"] > TUBE:
            continue
        checked += 1
        assert free <= values["torque_norm_sq_integral"] * (1 + 1e-9), name
        if values["steps_over_any_limit"] == 0:
            assert bounded <= values["torque_norm_sq_integral"] * (1 + 1e-9), name
    assert checked >= 3


def test_joint_limits_are_bounds_of_the_optimum(scenarios):
    """With the box, every sample's joint positions and velocities are bounded by the
    robot's limits (infinite where it has none); without it they are free. (Solving
    with a binding velocity limit takes IPOPT about a minute on ``short``: the Panda's
    bounded optimum is in the README numbers instead.)"""
    from torquemin.robots.pinocchio import from_planar_arm

    arm = scenarios[0].robot
    limits = np.array([0.9, 0.4, 2.0])
    box = np.deg2rad([[-170, 170], [-10, 175], [-175, 10]])
    limited = replace(scenarios[1], robot=from_planar_arm(
        arm, velocity_limits=limits, position_limits=box))
    solver = optimal.OptimalSolver(limited, tube=TUBE)
    fine = solver.fine
    n, N = 3, solver.grid.steps
    lbx, ubx, _, _ = (np.reshape(b, (N, 2 * n)) if i < 2 else b
                      for i, b in enumerate(fine.bounds_for(True, False, 1.0)))
    np.testing.assert_array_equal(ubx[:, n:], np.tile(limits, (N, 1)))
    np.testing.assert_array_equal(lbx[:, n:], np.tile(-limits, (N, 1)))
    np.testing.assert_array_equal(lbx[:, :n], np.tile(box[:, 0], (N, 1)))
    np.testing.assert_array_equal(ubx[:, :n], np.tile(box[:, 1], (N, 1)))
    free_lbx, free_ubx, _, _ = fine.bounds_for(False, False, 1.0)
    assert np.all(np.isinf(free_lbx)) and np.all(np.isinf(free_ubx))
    assert solver.warm_method == "mbpbr"  # a warm start that keeps the limits


def test_the_rotation_error_is_pinocchios_log3_for_small_angles():
    """The transcription's smooth log3 (no singularity at zero) against Pinocchio's,
    relative error theta^4 / 30 (2e-7 at 0.05 rad, 5e-13 at the 2 mm tube's 2 mrad)."""
    import casadi as ca
    import pinocchio as pin

    rng = np.random.default_rng(7)
    for angle in (1e-9, 2e-3, 0.05):
        for _ in range(20):
            R = pin.exp3(rng.normal(size=3))
            axis = rng.normal(size=3)
            R_d = pin.exp3(angle * axis / np.linalg.norm(axis)) @ R
            ours = np.array(ca.DM(optimal.transcription.rotation_error(
                ca.DM(R_d), ca.DM(R), ca))).ravel()
            exact = pin.log3(R_d @ R.T)
            np.testing.assert_allclose(ours, exact, rtol=max(angle**4 / 20, 1e-12),
                                       atol=1e-15)


def test_the_pose_error_is_the_robots_own():
    """The NLP's task error of a pose task is ``robot.task_error`` [m, rad], and its
    angle row the cosine of the orientation error."""
    import casadi as ca

    robot = tm.load_scenario("panda_pose").robot
    optimal.check_robot(robot)  # pose tasks are transcribed
    _, error, angle_cos = optimal.transcription.robot_functions(robot, ca, 1e-3)
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = np.asarray(robot.q0) + rng.uniform(-0.5, 0.5, robot.n_joints)
        q_d = q + rng.uniform(-2e-3, 2e-3, robot.n_joints)
        x, x_d = robot.task_value(q), robot.task_value(q_d)
        ours = np.array(error(q, x_d)).ravel()
        np.testing.assert_allclose(ours, robot.task_error(x_d, x), rtol=1e-9, atol=1e-13)
        theta = np.linalg.norm(robot.task_error(x_d, x)[3:])
        assert float(angle_cos(q, x_d)) == pytest.approx(np.cos(theta), abs=1e-12)


@pytest.mark.slow
def test_a_pose_optimum_is_solved_and_bounds_the_methods_in_its_tube():
    """The Panda's pose task on a short line (0.03 m in 0.16 s, 0.1 s hold; about 20 s
    of IPOPT): Solve_Succeeded, the robot's own 6-vector error inside the tube at every
    sample, every limit kept, at rest; and at most every local run that keeps the
    limits inside the same tube (mpc, 158.5 against 157.0 N^2 m^2 s)."""
    from torquemin.core.trajectories import BangBangLine

    scenario = tm.load_scenario("panda_pose")
    robot = scenario.robot
    line = BangBangLine.from_acceleration(robot.line_start(), [0.01, 0.02, -0.02],
                                          [1.6, 3.2, 3.2])
    short = replace(scenario, trajectory=robot.trajectory_from_line(line), hold=0.1)
    result = optimal.solve_optimal(short, bounds=True, rest=True, tube=TUBE)
    assert result.meta["ipopt_status"] == "Solve_Succeeded"
    values = tm.metrics(result)
    errors = [np.linalg.norm(robot.task_error(xd, x))  # [m, rad], the robot's own
              for xd, x in zip(result.x_desired, result.x)]
    assert max(errors) <= TUBE * (1 + 1e-6)
    assert values["steps_over_any_limit"] == 0
    assert values["final_joint_speed_norm"] < 1e-9
    checked = 0
    for name, params in (("mpc", {"tube": TUBE}), ("mbpbr", {}), ("mtnd", {})):
        run = tm.metrics(tm.simulate(short.problem(), tm.make_method(name, **params),
                                     hold=short.hold))
        if run["max_tracking_error"] > TUBE or run["steps_over_any_limit"]:
            continue
        checked += 1
        assert values["torque_norm_sq_integral"] <= run["torque_norm_sq_integral"] * (1 + 1e-9)
    assert checked >= 1
