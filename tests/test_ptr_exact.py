"""The exact PTR solver against the generic scipy reference: the polynomial equals the
direct objective, both solvers reach the same objective, the closed loops agree."""

import numpy as np
import pytest

import torquemin as tm
from torquemin import kernels
from torquemin.methods import Status
from torquemin.methods.ptr import PTR, least_violation, ptr_problem
from torquemin.plants.base import EulerPlant
from torquemin.methods.ptr_exact import (least_violation_on_line, minimise_on_interval,
                                         ptr_quartic)
from torquemin.core.problem import Problem
from torquemin.robots.planar import PlanarArm
from torquemin.core.trajectories import BangBangLine


@pytest.fixture(scope="module")
def long_problem():
    return tm.load_scenario("long").problem()


def four_link_problem() -> Problem:
    """A 4R arm (n - m = 2) on a short bang-bang line."""
    arm = PlanarArm(link_lengths=np.full(4, 0.75), link_masses=np.full(4, 7.5),
                    torque_limits=np.array([54.0, 30.0, 15.0, 6.0]),
                    q0=np.deg2rad([-45.0, 100.0, -60.0, -60.0]), name="4R")
    start = arm.task_value(arm.q0)
    traj = BangBangLine.from_acceleration(start, [0.15, 0.15], 2.0)
    return Problem(robot=arm, trajectory=traj, dt=1e-3, kp=10 * np.eye(2), kd=np.eye(2))


def states_near(problem, run, rng, count, scale, null_only):
    """States along a closed-loop run, perturbed: ``null_only`` moves the velocity only
    along the task Jacobian's null space (the next-step task velocity stays reachable),
    otherwise position and velocity get noise of ``scale``."""
    n = run.q.shape[1]
    for k in rng.choice(run.steps - 1, size=count, replace=False):
        q, qd = run.q[k].copy(), run.qd[k].copy()
        if null_only:
            J = problem.robot.snapshot(q, qd).J
            qd += scale * rng.normal() * np.linalg.svd(J)[2][-1]
        else:
            q += rng.normal(scale=scale, size=n)
            qd += rng.normal(scale=scale, size=n)
        yield q, qd, run.t[k]


def test_quartic_equals_the_direct_objective(long_problem, rng):
    """The polynomial's coefficients are exact: it equals the objective evaluated through
    a snapshot and the MTNB solve, at arbitrary points of the line (k = 1) and plane
    (k = 2, cross terms included)."""
    four = four_link_problem()
    for problem in (long_problem, four):
        robot = problem.robot
        for _ in range(4):
            q = robot.q0 + rng.normal(scale=0.3, size=robot.n_joints)
            qd = rng.normal(scale=1.0, size=robot.n_joints)
            t = rng.uniform(0, problem.trajectory.duration)
            ptr = ptr_problem(problem, robot.snapshot(q, qd), t, velocity_feedback=True)
            k = ptr.N.shape[1]
            quartic = ptr_quartic(ptr, rng.normal(scale=5.0, size=k), 7.0)
            for _ in range(3):
                u = rng.uniform(-2, 2, size=k)
                tau = ptr.torque(quartic.z0 + quartic.scale * u)
                direct = ptr.objective(tau)
                assert quartic.value(u) == pytest.approx(direct, rel=1e-10, abs=1e-14)
                mid = 0.5 * (robot.torque_upper + robot.torque_lower)
                span = robot.torque_upper - robot.torque_lower
                assert np.allclose(mid + quartic.residual(u) * span, ptr.future_torque(tau),
                                   rtol=1e-10, atol=1e-9)


def test_interval_minimiser_is_global(rng):
    grid = np.linspace(-1.0, 1.0, 20001)
    for i in range(300):
        c = rng.normal(size=5) * 10.0 ** rng.uniform(-6, 2, size=5)
        c[4] = abs(c[4]) * (i % 4 != 0)  # some cubics (zero leading coefficient)
        values = np.polyval(c[::-1], grid)
        with kernels.reference_path():
            u_reference = minimise_on_interval(c)
        for u in (u_reference, minimise_on_interval(c)):  # numpy, and compiled if numba
            assert -1.0 <= u <= 1.0
            assert np.polyval(c[::-1], u) <= values.min() + 1e-12 * np.abs(values).max()


def test_least_violation_on_a_line_matches_the_lp(long_problem, rng):
    robot = long_problem.robot
    lo, hi = robot.torque_lower, robot.torque_upper
    for _ in range(8):
        q = robot.q0 + rng.normal(scale=0.3, size=3)
        s = robot.snapshot(q, rng.normal(scale=4.0, size=3))
        ptr = ptr_problem(long_problem, s, 0.3, velocity_feedback=True)
        z_lp, s_lp = least_violation(ptr, lo, hi)
        z, scaling = least_violation_on_line(ptr.tau_p, ptr.N[:, 0], lo, hi)
        assert scaling == pytest.approx(s_lp, rel=1e-9)
        if s_lp > 1:  # unique minimiser when the box misses the line
            assert np.allclose(ptr.torque(np.array([z])), ptr.torque(z_lp), atol=1e-7)


def test_exact_and_generic_reach_the_same_objective(long_problem, report_runs, rng):
    """At states near both closed loops (feasible and infeasible ones) the exact and
    the generic solvers find the same objective (1e-9 relative), and the exact one is
    never worse; relaxed steps give the same torque."""
    exact, generic = PTR(), PTR(solver="generic")
    robot = long_problem.robot
    lo, hi = robot.torque_lower, robot.torque_upper
    seen = {"feasible": 0, "infeasible": 0}
    for scenario, scale, null_only in (("short", 0.05, True), ("long", 0.05, True),
                                       ("long", 0.3, False)):
        problem = tm.load_scenario(scenario).problem()
        run = report_runs[scenario, "ptr"]
        for q, qd, t in states_near(problem, run, rng, 5, scale, null_only):
            s = robot.snapshot(q, qd)
            a, b = exact.step(problem, s, t), generic.step(problem, s, t)
            ptr = ptr_problem(problem, s, t, velocity_feedback=True)
            fa, fb = ptr.objective(a.tau), ptr.objective(b.tau)
            assert fa == pytest.approx(fb, rel=1e-9, abs=1e-15)
            assert fa <= fb * (1 + 1e-12) + 1e-15
            assert a.status == b.status or {a.status, b.status} <= {Status.OK,
                                                                    Status.BOUND_ACTIVE}
            if a.status == Status.INFEASIBLE_RELAXED:
                seen["infeasible"] += 1
                assert np.allclose(a.tau, b.tau, atol=1e-7)
            else:
                seen["feasible"] += 1
                assert np.all(a.tau >= lo) and np.all(a.tau <= hi)
                assert np.allclose(a.tau_future, ptr.future_torque(a.tau), atol=1e-9)
    assert seen["feasible"] >= 5 and seen["infeasible"] >= 2


def closed_loop(problem, method, q, qd, first, count):
    """``count`` steps of the simulation loop (Euler plant) from ``(q, qd)`` at step
    ``first``; returns the states after each step and the torques."""
    plant, dt = EulerPlant(), problem.dt
    qs, qds, taus = [], [], []
    for k in range(first, first + count):
        step = method.step(problem, problem.robot.snapshot(q, qd), k * dt)
        q, qd = plant.advance(q, qd, step, dt)
        qs.append(q), qds.append(qd), taus.append(step.tau)
    return np.array(qs), np.array(qds), np.array(taus)


@pytest.mark.slow
@pytest.mark.parametrize("scenario,first,count", [("short", 0, None), ("long", 0, 360),
                                                  ("long", -160, None)])
def test_exact_and_generic_closed_loops_agree(scenario, first, count, report_runs):
    """The simulation loop with the generic reference solver reproduces the exact one:
    joint trajectories to 1e-6. ``short`` whole; ``long`` (to keep the suite quick)
    over its first 360 steps, which hold every interior (bound-free) optimum, and its
    last 160, each window started from the exact run's state. The torques agree to
    1e-3 N m only: on the interior phases the objective is flat at its minimum
    (curvature ~ dt^2), where the generic Brent search cannot place the minimiser
    better than ~sqrt(eps) of the segment; the objective values agree to round-off
    there (test above)."""
    problem = tm.load_scenario(scenario).problem()
    exact = report_runs[scenario, "ptr"]
    first = first % exact.steps
    count = count or exact.steps - 1 - first
    q, qd, tau = closed_loop(problem, PTR(solver="generic"), exact.q[first],
                             exact.qd[first], first, count)
    window = slice(first + 1, first + 1 + count)
    assert np.allclose(q, exact.q[window], rtol=0, atol=1e-6)
    assert np.allclose(qd, exact.qd[window], rtol=0, atol=1e-6)
    assert np.allclose(tau, exact.tau[first:first + count], rtol=0, atol=1e-3)


def test_two_dimensional_feasible_set_newton_matches_generic(rng):
    """4R arm (n - m = 2): the warm-started active-set Newton method reaches the
    objective of the generic SLSQP solve (or a lower one) inside the box."""
    problem = four_link_problem()
    robot = problem.robot
    run = tm.simulate(problem, PTR())
    assert run.error is None
    assert np.all(run.status != Status.SOLVER_INEXACT)
    assert run.tracking_error.max() < 1e-3
    exact, generic = PTR(), PTR(solver="generic")
    checked = 0
    for k in rng.choice(run.steps - 1, size=6, replace=False):
        s = robot.snapshot(run.q[k], run.qd[k])
        a, b = exact.step(problem, s, run.t[k]), generic.step(problem, s, run.t[k])
        if a.status == Status.INFEASIBLE_RELAXED:
            continue
        checked += 1
        ptr = ptr_problem(problem, s, run.t[k], velocity_feedback=True)
        fa, fb = ptr.objective(a.tau), ptr.objective(b.tau)
        assert fa <= fb * (1 + 1e-9) + 1e-15
        assert np.all(a.tau >= robot.torque_lower) and np.all(a.tau <= robot.torque_upper)
    assert checked >= 3


def test_solver_parameter_is_checked():
    from torquemin.errors import MethodError

    with pytest.raises(MethodError, match="exact, generic"):
        tm.make_method("ptr", solver="fast")
