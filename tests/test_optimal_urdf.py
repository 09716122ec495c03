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


def test_pose_tasks_are_refused_naming_the_task():
    with pytest.raises(UserInputError) as err:
        optimal.check_robot(tm.load_scenario("panda_pose").robot)
    assert str(err.value).startswith("robot.task:")
