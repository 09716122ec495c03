"""The compiled exact PTR on URDF robots (one kernel for the set-up, the polynomial and
the active-set Newton method, :func:`torquemin.methods.fast_urdf.ptr_step`) against the
plain reference (:func:`torquemin.kernels.reference_path`: Pinocchio's frame functions,
polarised snapshots, scipy's linprog): the same step to 1e-9 on random states, with and
without a warm start, and the same closed loop on ``panda_line``."""

import numpy as np
import pytest

import torquemin as tm
from torquemin import kernels
from torquemin.core.step import Status
from torquemin.methods import fast_urdf
from torquemin.methods.ptr import PTR

pytest.importorskip("pinocchio")
pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="needs numba")


def assert_same_step(got, want):
    for field in ("qdd", "tau", "tau_future"):
        a, b = getattr(got, field), getattr(want, field)
        assert np.abs(a - b).max() <= 1e-9 * max(1.0, np.abs(b).max()), field


@pytest.mark.parametrize("scenario", ["panda_line", "ur5_line", "xarm7_line"])
def test_compiled_step_equals_reference(scenario, rng):
    problem = tm.load_scenario(scenario).problem()
    robot = problem.robot
    assert fast_urdf.covers_ptr(problem)
    statuses = set()
    for i in range(30):
        q = robot.q0 + 0.3 * rng.standard_normal(robot.n_joints)
        qd = rng.standard_normal(robot.n_joints)
        t = 0.2 + 0.01 * i
        fast, ref = PTR(), PTR()
        if i % 2:  # a warm start from the step before, inside or outside the box
            tau = rng.uniform(robot.torque_lower, robot.torque_upper) * (0.3 if i % 4 else 1.5)
            fast._warm = ref._warm = (t - problem.dt, tau)
        got = fast.step(problem, robot.snapshot(q, qd), t)
        assert fast._dispatch[2].__qualname__.startswith("ptr_step")
        with kernels.reference_path():
            want = ref.step(problem, robot.snapshot(q, qd), t)
        assert got.status == want.status
        statuses.add(got.status)
        assert_same_step(got, want)
        np.testing.assert_allclose(fast._warm[1], got.tau)
    assert Status.BOUND_ACTIVE in statuses or Status.INFEASIBLE_RELAXED in statuses


@pytest.mark.parametrize("scenario", ["panda_line", "ur5_line", "xarm7_line"])
def test_compiled_control_equals_reference(scenario, rng):
    """The whole control step (:func:`fast_urdf.ptr_control`: no snapshot, the model at
    the state from ``computeAllTerms``, the line in the kernel) against the reference
    step from the snapshot, on random states with and without warm starts; it returns
    the task position at the state."""
    problem = tm.load_scenario(scenario).problem()
    robot = problem.robot
    statuses = set()
    for i in range(30):
        q = robot.q0 + 0.3 * rng.standard_normal(robot.n_joints)
        qd = rng.standard_normal(robot.n_joints)
        t = [0.0, 0.2 + 0.01 * i, problem.trajectory.duration + 0.1][i % 3]
        fast, ref = PTR(), PTR()
        if i % 2:
            tau = rng.uniform(robot.torque_lower, robot.torque_upper) * (0.3 if i % 4 else 1.5)
            fast._warm = ref._warm = (t - problem.dt, tau)
        control = fast.control_function(problem)
        assert control.__qualname__.startswith("ptr_control")
        got, x = control(q, qd, t)
        with kernels.reference_path():
            snap = robot.snapshot(q, qd)
            want = ref.step(problem, snap, t)
        np.testing.assert_allclose(x, snap.x, atol=1e-12)
        assert got.status == want.status
        statuses.add(got.status)
        assert_same_step(got, want)
        np.testing.assert_allclose(fast._warm[1], got.tau)
    assert Status.BOUND_ACTIVE in statuses or Status.INFEASIBLE_RELAXED in statuses


def test_pose_task_keeps_the_reference():
    """The kernel covers position tasks with n - m > 1; a pose task (its error is a
    log map, and n - m = 1 on the Panda) runs the reference step."""
    problem = tm.load_scenario("panda_pose").problem()
    assert not fast_urdf.covers_ptr(problem)
    assert PTR().compiled_step(problem) is None


@pytest.mark.parametrize("path", ["step", "control"])
def test_panda_line_closed_loop_compiled_equals_reference(path):
    """0.15 s of ``panda_line`` in closed loop: the compiled PTR (its step with the
    compiled snapshot, or its whole control step) against the plain reference,
    positions to 1e-9 rad and velocities to 1e-9 of their largest."""
    problem = tm.load_scenario("panda_line").problem()
    steps = 150

    def loop(fused):
        method, robot = PTR(), problem.robot
        control = method.control_function(problem) if fused else None
        assert fused == (control is not None)
        q, qd = robot.q0.copy(), np.zeros(robot.n_joints)
        out = []
        for k in range(steps):
            if control is not None:
                step = control(q, qd, k * problem.dt)[0]
            else:
                step = method.step(problem, robot.snapshot(q, qd), k * problem.dt)
            qd = qd + problem.dt * step.qdd
            q = q + problem.dt * qd
            out.append(np.concatenate([q, qd, step.tau]))
        return np.array(out)

    got = loop(path == "control")
    with kernels.reference_path():
        want = loop(False)
    n = problem.robot.n_joints
    assert np.abs(got[:, :n] - want[:, :n]).max() <= 1e-9
    speed = max(1.0, np.abs(want[:, n:2 * n]).max())
    assert np.abs(got[:, n:2 * n] - want[:, n:2 * n]).max() <= 1e-9 * speed
    assert np.abs(got[:, 2 * n:] - want[:, 2 * n:]).max() <= 1e-6


def test_the_lp_in_the_kernel_gives_the_python_lps_steps(rng):
    """Where the warm start leaves the box (or there is none), the kernel solves the
    least-violation LP with DAQP's C function: the same steps, bit for bit, as the
    kernel given the LP's point from Python (``lp_settings=None``, the path where the
    binding is missing), and the Python LP is never called. On states of PTR's own
    closed loop (where the LP's point is mostly inside the box, so the polynomial and
    Newton's method start from it) and on random ones (where the box misses the task
    set)."""
    from torquemin.methods.ptr import LP_PROXIMAL_ETA, LP_PROXIMAL_WEIGHT, least_violation
    from torquemin.methods.qp import PRIMAL_TOL

    problem = tm.load_scenario("panda_line").problem()
    robot = problem.robot
    calls = []

    def python_lp(affine, lower, upper):
        calls.append(1)
        return least_violation(affine, lower, upper)

    settings = kernels.daqp_proximal_settings(PRIMAL_TOL, LP_PROXIMAL_WEIGHT, LP_PROXIMAL_ETA)
    assert settings is not None
    loop = tm.simulate(problem, PTR())
    states = [(loop.q[k], loop.qd[k], float(loop.t[k]))
              for k in rng.choice(loop.steps, size=30, replace=False)]
    states += [(robot.q0 + 0.3 * rng.standard_normal(robot.n_joints),
                rng.standard_normal(robot.n_joints), 0.2 + 0.01 * i) for i in range(6)]
    lp_statuses = []
    for i, (q, qd, t) in enumerate(states):
        inside, outside = PTR(), PTR()
        if i % 2:  # a warm start outside the box on half of them
            tau = rng.uniform(robot.torque_lower, robot.torque_upper) * 1.5
            inside._warm = outside._warm = (t - problem.dt, tau)
        snap = robot.snapshot(q, qd)
        got = fast_urdf.ptr_step(inside, problem, python_lp, settings)(problem, snap, t)
        assert not calls
        want = fast_urdf.ptr_step(outside, problem, python_lp, None)(problem, snap, t)
        if calls:
            lp_statuses.append(want.status)
        calls.clear()
        assert got.status == want.status
        for field in ("qdd", "tau", "tau_future"):
            assert np.array_equal(getattr(got, field), getattr(want, field)), field
    # the LP ran (every cold start and warm start outside the box), with its point
    # inside the box (Newton from it) and outside (relaxed)
    assert len(lp_statuses) >= 18
    assert Status.INFEASIBLE_RELAXED in lp_statuses
    assert any(s != Status.INFEASIBLE_RELAXED for s in lp_statuses)
