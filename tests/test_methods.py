"""Each closed form against a direct solve of the same optimisation; PTR's constraints
and optimality along its feasible segment."""

import numpy as np
import pytest

import torquemin as tm
from torquemin.methods import Status
from torquemin.methods.preview import preview_qp
from torquemin.methods.ptr import PTR, ptr_problem, segment
from torquemin.core.problem import Problem


@pytest.fixture
def problem():
    return tm.load_scenario("long").problem()


def random_states(rng, count=6):
    for _ in range(count):
        q = np.deg2rad([-45.0, 135.0, -135.0]) + rng.normal(scale=0.4, size=3)
        yield q, rng.normal(scale=0.8, size=3), rng.uniform(0, 1.8)


def kkt(H, f, A, b):
    """Direct KKT solve of min 0.5 z'Hz + f'z s.t. A z = b."""
    n, m = H.shape[0], A.shape[0]
    K = np.block([[H, A.T], [A, np.zeros((m, m))]])
    return np.linalg.solve(K, np.concatenate([-f, b]))[:n]


def one_sample_qp(snap, b, W, tau_ref):
    # 0.5 (M z + n - tau_ref)' W (M z + n - tau_ref)
    H = snap.M.T @ W @ snap.M
    f = snap.M.T @ W @ (snap.n - tau_ref)
    return kkt(H, f, snap.J, b)


@pytest.mark.parametrize("name", ["mtn", "mtnd", "mtnb"])
def test_one_sample_closed_forms_match_kkt(name, problem, rng):
    robot = problem.robot
    method = tm.make_method(name)
    for q, qd, t in random_states(rng):
        snap = robot.snapshot(q, qd)
        step = method.step(problem, snap, t)
        b = problem.task_acceleration(snap, t) - snap.h
        n = robot.n_joints
        if name == "mtn":
            W, ref = np.eye(n), np.zeros(n)
        elif name == "mtnd":
            W, ref = np.eye(n), -10.0 * snap.M @ qd
        else:
            span = robot.torque_upper - robot.torque_lower
            W, ref = np.diag(1 / span**2), 0.5 * (robot.torque_upper + robot.torque_lower)
        expected = one_sample_qp(snap, b, W, ref)
        assert np.allclose(step.qdd, expected, rtol=1e-8, atol=1e-8)
        assert np.allclose(snap.J @ step.qdd + snap.h, b + snap.h, atol=1e-9)
        assert np.allclose(step.tau, snap.M @ step.qdd + snap.n, atol=1e-9)
        assert step.status == Status.OK


def test_mtn_matches_report_formula(problem, rng):
    """Report eq. 5 with its weighted pseudo-inverse, literally."""
    for q, qd, t in random_states(rng):
        s = problem.robot.snapshot(q, qd)
        b = problem.task_acceleration(s, t) - s.h
        Minv = np.linalg.inv(s.M)
        M2 = Minv @ Minv
        Jw = M2 @ s.J.T @ np.linalg.inv(s.J @ M2 @ s.J.T)
        qdd = Jw @ b - (np.eye(3) - Jw @ s.J) @ Minv @ s.n
        assert np.allclose(tm.make_method("mtn").step(problem, s, t).qdd, qdd, atol=1e-8)


@pytest.mark.parametrize("name,damping", [("mbp", 0.0), ("mbpd", 10.0)])
@pytest.mark.parametrize("preview_steps", [1, 100, 500])
def test_preview_closed_forms_match_spec_kkt(name, damping, preview_steps, problem, rng):
    """Build the spec's Q, r, A, b literally (eq. 23, damped per eq. 28) and solve the
    KKT system; compare with the method's step."""
    robot, n = problem.robot, problem.robot.n_joints
    method = tm.make_method(name, preview_steps=preview_steps)
    wk, w1 = 1.0, 1.0
    for q, qd, t in random_states(rng):
        s = robot.snapshot(q, qd)
        T = preview_steps * problem.dt
        p = robot.snapshot(q + qd * T, qd)
        Sk = s.S + damping * s.M
        Sp = p.S + damping * p.M
        Q = np.block([[wk * s.M @ s.M + w1 * T**2 * Sp.T @ Sp, w1 * T * Sp.T @ p.M],
                      [(w1 * T * Sp.T @ p.M).T, w1 * p.M @ p.M]])
        r = np.concatenate([wk * s.M @ (Sk @ qd + s.g) + w1 * T * Sp.T @ (Sp @ qd + p.g),
                            w1 * p.M @ (Sp @ qd + p.g)])
        A = np.block([[s.J, np.zeros((2, n))], [p.J - s.J, p.J]])
        xdd_prev = problem.reference(t + T)[2]
        b = np.concatenate([problem.task_acceleration(s, t) - s.h,
                            xdd_prev - (p.J - s.J) @ qd / T])
        z = kkt(Q, r, A, b)
        step = method.step(problem, s, t)
        assert np.allclose(step.qdd, z[:n], rtol=1e-8, atol=1e-8)
        assert np.allclose(A @ z, b, atol=1e-9)
        qp = preview_qp(problem, s, t, preview_steps, wk, w1, damping)
        assert np.allclose(qp.Q, Q, atol=1e-9) and np.allclose(qp.r, r, atol=1e-9)
        tau_next = p.M @ z[n:] + p.S @ (qd + T * z[:n]) + p.g
        assert np.allclose(step.tau_future, tau_next, atol=1e-8)


def test_mbp_with_one_preview_step_is_close_to_mtn(problem, rng):
    mbp, mtn = tm.make_method("mbp", preview_steps=1), tm.make_method("mtn")
    for q, qd, t in random_states(rng):
        s = problem.robot.snapshot(q, qd)
        a, b = mbp.step(problem, s, t).tau, mtn.step(problem, s, t).tau
        # two nearly equal samples: the torque of MBP is MTN's to within a few percent
        assert np.linalg.norm(a - b) <= 0.05 * np.linalg.norm(b) + 1e-6


def test_ptr_step_keeps_task_and_box_and_is_optimal_on_its_segment(problem, rng, report_runs):
    robot = problem.robot
    method = PTR()
    lo, hi = robot.torque_lower, robot.torque_upper
    feasible = 0
    # states along a bounded run, where the task velocity is reachable within the box
    run = report_runs["long", "ptr"]
    for k in rng.choice(run.steps - 1, size=8, replace=False):
        q, qd, t = run.q[k], run.qd[k], run.t[k]
        s = robot.snapshot(q, qd)
        step = method.step(problem, s, t)
        ptr = ptr_problem(problem, s, t, velocity_feedback=True)
        # task-velocity equality at the next step
        q1, qd1 = ptr.next_state(step.tau)
        x_d, xd_d, _ = problem.reference(t + problem.dt)
        target = xd_d + problem.kp @ (x_d - robot.task_value(q1))
        assert np.allclose(robot.snapshot(q1, qd1).J @ qd1, target, atol=1e-9)
        if step.status == Status.INFEASIBLE_RELAXED:
            continue
        feasible += 1
        assert np.all(step.tau >= lo - 1e-9) and np.all(step.tau <= hi + 1e-9)
        a, b = segment(ptr, lo, hi)
        best = min(ptr.objective(ptr.torque(np.array([z]))) for z in np.linspace(a, b, 2001))
        assert ptr.objective(step.tau) <= best + 1e-12 * max(1.0, abs(best))
    assert feasible == 8


def test_ptr_infeasible_state_is_reported_and_keeps_the_task(problem):
    """A fast state whose next-step task velocity needs more than the box: relaxed."""
    robot = problem.robot
    s = robot.snapshot(robot.q0, np.array([6.0, -6.0, 6.0]))
    step = PTR().step(problem, s, 0.0)
    assert step.status == Status.INFEASIBLE_RELAXED
    ptr = ptr_problem(problem, s, 0.0, velocity_feedback=True)
    q1, qd1 = ptr.next_state(step.tau)
    x_d, xd_d, _ = problem.reference(problem.dt)
    assert np.allclose(robot.snapshot(q1, qd1).J @ qd1,
                       xd_d + problem.kp @ (x_d - robot.task_value(q1)), atol=1e-9)


def test_unknown_parameters_and_bad_values_are_refused():
    from torquemin.errors import MethodError

    with pytest.raises(MethodError, match="allowed: damping"):
        tm.make_method("mtnd", dampin=3)
    with pytest.raises(MethodError, match="preview_steps"):
        tm.make_method("mbp", preview_steps=0)
    with pytest.raises(MethodError, match="integer"):
        tm.make_method("mbp", preview_steps=1.5)
    with pytest.raises(MethodError, match="allowed: mtn"):
        tm.make_method("nope")


def test_singular_task_is_damped_not_silent():
    """At a stretched arm the task Jacobian loses rank: the step says so."""
    arm = tm.robots.report_arm()
    from torquemin.core.trajectories import BangBangLine

    traj = BangBangLine.from_acceleration(np.array([3.0, 0.0]), [-0.1, 0.0], 1.0)
    problem = Problem(robot=arm, trajectory=traj, dt=1e-3, kp=10 * np.eye(2), kd=np.eye(2))
    s = arm.snapshot(np.zeros(3), np.zeros(3))
    step = tm.make_method("mtn").step(problem, s, 0.0)
    assert step.status == Status.SINGULAR_DAMPED
    assert np.all(np.isfinite(step.qdd))
