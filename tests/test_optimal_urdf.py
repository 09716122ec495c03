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
    for name in tm.METHODS:
        values = tm.metrics(tm.simulate(scenario.problem(), tm.make_method(name)))
        if values["error"] or values["max_tracking_error"] > TUBE:
            continue
        checked += 1
        assert free <= values["torque_norm_sq_integral"] * (1 + 1e-9), name
        if values["steps_over_any_limit"] == 0:
            assert bounded <= values["torque_norm_sq_integral"] * (1 + 1e-9), name
    assert checked >= 3


def test_joint_limits_are_bounds_of_the_optimum(scenarios):
    """A velocity limit below the optimum's own peak speed binds: the bounded optimum
    keeps it (and so costs more), the unbounded one does not."""
    from torquemin.robots.pinocchio import from_planar_arm

    scenario = scenarios[1]
    free = optimal.OptimalSolver(scenario, tube=TUBE).solve(bounds=True)
    peak = np.abs(free.qd).max(axis=0)
    limits = 0.8 * peak
    limited = replace(scenario, robot=from_planar_arm(scenarios[0].robot,
                                                      velocity_limits=limits))
    result = optimal.OptimalSolver(limited, tube=TUBE).solve(bounds=True)
    assert result.meta["optimal"]
    assert np.all(np.abs(result.qd) <= limits + 1e-8)
    assert tm.metrics(result)["peak_normalised_speed"] <= 1 + 1e-8
    assert (tm.metrics(result)["torque_norm_sq_integral"]
            >= tm.metrics(free)["torque_norm_sq_integral"])


def test_pose_tasks_are_refused_naming_the_task():
    with pytest.raises(UserInputError) as err:
        optimal.check_robot(tm.load_scenario("panda_pose").robot)
    assert str(err.value).startswith("robot.task:")
