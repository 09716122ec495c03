"""The exact PTR's fast set-up on a Pinocchio robot (n - m > 1): the velocity-linear
model factors instead of polarised snapshots, and DAQP instead of scipy's linprog for
the least-violation LP. Each is checked against the path it replaces (the plain
reference, :func:`torquemin.kernels.reference_path`)."""

import numpy as np
import pytest

import torquemin as tm
from torquemin import kernels
from torquemin.methods.ptr import PTR, least_violation, least_violation_daqp, ptr_problem
from torquemin.methods.ptr_exact import ptr_quartic

pytest.importorskip("pinocchio")
pytest.importorskip("daqp")


@pytest.fixture(scope="module")
def panda_problem():
    return tm.load_scenario("panda_line").problem()


def random_states(robot, rng, count, speed=1.0, spread=0.3):
    """``count`` states near ``q0``: position noise ``spread`` [rad], velocity noise
    ``speed`` [rad/s]."""
    n = robot.n_joints
    for _ in range(count):
        yield robot.q0 + spread * rng.standard_normal(n), speed * rng.standard_normal(n)


@pytest.mark.parametrize("task", ["position", "pose"])
def test_velocity_factors_reproduce_the_snapshot(task, rng):
    """``S(q, v)`` is the snapshot's Coriolis matrix and ``Jdot(q, v) v`` its ``h``;
    both are linear in ``v`` (so every bilinear form follows from them)."""
    from torquemin.robots.pinocchio import installed_robot

    robot = installed_robot("panda", task=task)
    for q, v in random_states(robot, rng, 3):
        w = rng.standard_normal(robot.n_joints)
        S, Jdot = robot.velocity_quadratic_terms(q, np.vstack([v, w, 2.0 * v - 3.0 * w]))
        snap = robot.snapshot(q, v)
        assert np.allclose(S[0], snap.S, rtol=0, atol=1e-12 * np.abs(snap.S).max())
        assert np.allclose(Jdot[0] @ v, snap.h, rtol=0, atol=1e-12 * np.abs(snap.h).max())
        assert np.allclose(S[2], 2.0 * S[0] - 3.0 * S[1], rtol=0,
                           atol=1e-12 * np.abs(S).max())
        assert np.allclose(Jdot[2], 2.0 * Jdot[0] - 3.0 * Jdot[1], rtol=0,
                           atol=1e-12 * np.abs(Jdot).max())


def test_quartic_from_velocity_factors_equals_polarisation(panda_problem, rng):
    """The polynomial's coefficients from the ``k + 1`` velocity factors equal those
    from the ``1 + k (k + 3) / 2`` polarised snapshots (k = 4 on the Panda), 1e-10
    relative to each coefficient array's size."""
    robot = panda_problem.robot
    for q, qd in random_states(robot, rng, 4):
        ptr = ptr_problem(panda_problem, robot.snapshot(q, qd), 0.3, True)
        z0 = 20.0 * rng.standard_normal(ptr.N.shape[1])
        fast = ptr_quartic(ptr, z0, 87.0, polarise=False)
        reference = ptr_quartic(ptr, z0, 87.0, polarise=True)
        for a, b in ((fast.e0, reference.e0), (fast.E1, reference.E1),
                     (fast.E2, reference.E2)):
            assert np.abs(a - b).max() <= 1e-10 * np.abs(b).max()


def test_daqp_least_violation_equals_linprog(panda_problem, rng):
    """DAQP's solution of the least-violation LP is HiGHS's (``linprog``): the same
    scaling and torque, at states where the box meets the affine set (slow, s < 1)
    and where it does not (far from the line and fast, s > 1)."""
    robot = panda_problem.robot
    lower, upper = robot.torque_lower, robot.torque_upper
    scalings = []
    for speed, spread, t in ((0.01, 0.001, 0.0), (1.0, 0.3, 0.3)):
        for q, qd in random_states(robot, rng, 4, speed, spread):
            ptr = ptr_problem(panda_problem, robot.snapshot(q, qd), t, True)
            found = least_violation_daqp(ptr, 0.5 * (upper + lower), 0.5 * (upper - lower))
            assert found is not None  # DAQP's optimum, no fall-back to linprog
            z_fast, s_fast = found
            with kernels.reference_path():
                z_ref, s_ref = least_violation(ptr, lower, upper)
            assert abs(s_fast - s_ref) <= 1e-9 * max(1.0, s_ref)
            assert np.allclose(ptr.torque(z_fast), ptr.torque(z_ref), rtol=0,
                               atol=1e-9 * max(1.0, s_ref) * upper.max())
            scalings.append(s_ref)
    assert min(scalings) < 1.0 < max(scalings)


def test_panda_closed_loop_matches_reference_path(panda_problem):
    """The first 0.2 s of ``panda_line`` with the fast set-up reproduce the reference
    path's closed loop (polarisation, linprog): joint positions to 1e-9 rad, velocities
    to 1e-9 of the largest, torques to 1e-6 N m."""
    from test_ptr_exact import closed_loop

    robot = panda_problem.robot
    steps = int(round(0.2 / panda_problem.dt))
    start = (robot.q0, np.zeros(robot.n_joints), 0, steps)
    q, qd, tau = closed_loop(panda_problem, PTR(), *start)
    with kernels.reference_path():
        q_ref, qd_ref, tau_ref = closed_loop(panda_problem, PTR(), *start)
    # the fast path also takes the compiled snapshot (its J and h differ from the
    # reference's in the last bits), and this closed loop spins the arm up to some
    # 80 rad/s, so velocities agree to 1e-9 of their largest value
    assert np.allclose(q, q_ref, rtol=0, atol=1e-9)
    assert np.allclose(qd, qd_ref, rtol=0, atol=1e-9 * max(1.0, np.abs(qd_ref).max()))
    assert np.allclose(tau, tau_ref, rtol=0, atol=1e-6)
