"""The inverse dynamics' derivatives that ``mpc`` linearises its torques with: the planar
arm's closed form and Pinocchio's ``computeRNEADerivatives`` against central differences
of the robots' own snapshots, and the compiled planar kernel against the numpy one."""

from __future__ import annotations

import numpy as np
import pytest

import torquemin as tm
from torquemin import kernels
from torquemin.core.model import dynamics_derivatives
from torquemin.robots.planar import PlanarArm


def vertical_arm(n=3):
    return PlanarArm(link_lengths=np.full(n, 0.5), link_masses=np.linspace(2.0, 1.0, n),
                     torque_limits=np.full(n, 60.0), q0=np.linspace(0.4, -0.3, n),
                     gravity=np.array([1.3, -9.81]))


class SnapshotOnly:
    """A robot with nothing but the protocol: the central differences' path."""

    def __init__(self, robot):
        self.robot = robot

    def snapshot(self, q, qd):
        return self.robot.snapshot(q, qd)


def random_state(n, rng):
    return rng.uniform(-2, 2, n), rng.uniform(-2, 2, n), rng.uniform(-5, 5, n)


ROBOTS = {"report arm": lambda: tm.load_scenario("short").robot,
          "vertical 3R": vertical_arm, "vertical 5R": lambda: vertical_arm(5)}


@pytest.mark.parametrize("name", list(ROBOTS))
def test_planar_closed_form_equals_central_differences(name, rng):
    robot = ROBOTS[name]()
    for _ in range(5):
        q, qd, qdd = random_state(robot.n_joints, rng)
        tau, dq, dqd = robot.inverse_dynamics_derivatives(q, qd, qdd)
        snap = robot.snapshot(q, qd)
        np.testing.assert_allclose(tau, snap.M @ qdd + snap.S @ qd + snap.g, atol=1e-12)
        fd_tau, fd_dq, fd_dqd = dynamics_derivatives(SnapshotOnly(robot), q, qd, qdd)
        scale = max(np.abs(dq).max(), np.abs(dqd).max(), 1.0)
        np.testing.assert_allclose(dq, fd_dq, atol=1e-7 * scale)
        np.testing.assert_allclose(dqd, fd_dqd, atol=1e-7 * scale)


@pytest.mark.skipif(not kernels.AVAILABLE, reason="no compiled kernels")
@pytest.mark.parametrize("name", list(ROBOTS))
def test_planar_kernel_equals_the_numpy_closed_form(name, rng):
    robot = ROBOTS[name]()
    coefficients = robot.kernel_coefficients()
    for _ in range(5):
        q, qd, qdd = random_state(robot.n_joints, rng)
        compiled = kernels.compiled().planar_inverse_dynamics_derivatives(q, qd, qdd,
                                                                          *coefficients)
        for got, want in zip(compiled, robot.inverse_dynamics_derivatives(q, qd, qdd)):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())


@pytest.mark.parametrize("task", ["position", "pose"])
def test_pinocchio_derivatives_equal_central_differences(task, rng):
    pytest.importorskip("pinocchio")
    from torquemin.robots.pinocchio import installed_robot

    robot = installed_robot("panda", task=task)
    lower, upper = robot.position_lower, robot.position_upper
    for _ in range(3):
        q = rng.uniform(lower, upper)
        qd, qdd = rng.uniform(-2, 2, 7), rng.uniform(-5, 5, 7)
        tau, dq, dqd = dynamics_derivatives(robot, q, qd, qdd)
        fd_tau, fd_dq, fd_dqd = dynamics_derivatives(SnapshotOnly(robot), q, qd, qdd)
        np.testing.assert_allclose(tau, fd_tau, atol=1e-10 * np.abs(tau).max())
        scale = max(np.abs(dq).max(), np.abs(dqd).max())
        np.testing.assert_allclose(dq, fd_dq, atol=1e-7 * scale)
        np.testing.assert_allclose(dqd, fd_dqd, atol=1e-7 * scale)
