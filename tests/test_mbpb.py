"""The bounded preview methods (issue 5, section 1): the QP against MBP's closed form
where no bound is active, the KKT conditions where bounds are active, the slack where
the box and the task cannot both hold, and the goal (bounded and stable) on the report's
scenarios."""

import dataclasses

import numpy as np
import pytest

import torquemin as tm
from torquemin.methods import Status
from torquemin.methods.preview import preview_qp
from torquemin.methods.mbpb import bounded_preview_qp
from torquemin.core.result import Result
from torquemin.core.stability import CHATTER_STEP, FINAL_SPEED, TRACKING, goal

pytest.importorskip("daqp")


@pytest.fixture(scope="module")
def problem():
    return tm.load_scenario("long").problem()


def states(rng, count, speed):
    for _ in range(count):
        q = np.deg2rad([-45.0, 135.0, -135.0]) + rng.normal(scale=0.3, size=3)
        yield q, rng.normal(scale=speed, size=3), rng.uniform(0, 1.8)


def with_limits(problem, factor, **changes):
    """The problem on the report's arm with its torque limits scaled by ``factor``."""
    robot = dataclasses.replace(problem.robot, torque_limits=factor * problem.robot.torque_upper)
    return dataclasses.replace(problem, robot=robot, **changes)


def steps_with_status(method, problem, rng, count, speed, status):
    """``(snap, t, step)`` for the random states whose step has ``status``."""
    for q, qd, t in states(rng, count, speed):
        snap = problem.robot.snapshot(q, qd)
        step = method.step(problem, snap, t)
        if step.status == status:
            yield snap, t, step


def inside(tau, robot, tol=1e-8):
    return bool(np.all(tau <= robot.torque_upper + tol) and
                np.all(tau >= robot.torque_lower - tol))


@pytest.mark.parametrize("name,damping", [("mbp", 0.0), ("mbpd", 10.0)])
def test_equals_mbp_where_no_bound_is_active(name, damping, problem, rng):
    """With limits 100 times the report's no bound is active on random states, and
    mbpb (mbpbd) is mbp (mbpd) to 1e-8."""
    problem = with_limits(problem, 100.0)
    bounded = tm.make_method("mbpbd" if damping else "mbpb")
    plain = tm.make_method(name)
    checked = 0
    for snap, t, step in steps_with_status(bounded, problem, rng, 8, 1.0, Status.OK):
        ref = plain.step(problem, snap, t)
        assert np.allclose(step.qdd, ref.qdd, rtol=0, atol=1e-8)
        assert np.allclose(step.tau, ref.tau, rtol=0, atol=1e-8)
        assert np.allclose(step.tau_future, ref.tau_future, rtol=0, atol=1e-8)
        assert np.all(step.task_slack == 0)
        checked += 1
    assert checked == 8


def test_one_preview_sample_is_mbps_problem(problem, rng):
    """The N-sample builder at N = 1 is MBP's problem; at N = 2 its first two samples
    are too, and its torques match tau_j = M_j qdd_j + S_j v_j + g_j."""
    for q, qd, t in states(rng, 3, 0.8):
        snap = problem.robot.snapshot(q, qd)
        base = preview_qp(problem, snap, t, 100, 1.0, 1.0, 10.0)
        one = bounded_preview_qp(problem, snap, t, 100, 1, 1.0, 1.0, 10.0, True)
        assert np.array_equal(one.F, base.F) and np.array_equal(one.A, base.A)
        two = bounded_preview_qp(problem, snap, t, 100, 2, 1.0, 2.0, 10.0, True)
        assert np.allclose(two.F[:6, :6], base.F) and np.allclose(two.b[:4], base.b)
        z = rng.normal(size=9)
        T = two.horizon
        p1, p2 = two.previews
        v1, v2 = qd + T * z[:3], qd + T * (z[:3] + z[3:6])
        expected = [snap.M @ z[:3] + snap.n, p1.M @ z[3:6] + p1.S @ v1 + p1.g,
                    p2.M @ z[6:] + p2.S @ v2 + p2.g]
        assert np.allclose(two.torques(z, snap), expected, atol=1e-10)
        rows = two.C @ z
        assert np.allclose(rows[3:6] + p1.S @ qd + p1.g, expected[1], atol=1e-10)
        assert np.allclose(rows[6:] + p2.S @ qd + p2.g, expected[2], atol=1e-10)


@pytest.mark.parametrize("params", [{}, {"preview_samples": 2}, {"damping": 10.0},
                                    {"null_space_damping": 20.0},
                                    {"null_space_damping": 6.0, "terminal_rest_weight": 20.0}])
def test_kkt_conditions_where_bounds_are_active(params, problem, rng):
    """Limits halved, no task feedback (so random states are not far off the reference):
    many random states make a bound active. At the QP's solution, stationarity
    H z + f + C^T lam = 0, the task rows, the box, the multipliers' signs and
    complementarity hold (for a convex QP they certify the optimum); the method's step
    is that solution."""
    from torquemin.methods.qp import EQUALITY, solve_qp

    problem = with_limits(problem, 0.5, kp=0 * problem.kp, kd=0 * problem.kd)
    method = tm.make_method("mbpb", **params)
    active = 0
    for snap, t, step in steps_with_status(method, problem, rng, 15, 0.5,
                                           Status.BOUND_ACTIVE):
        active += 1
        bqp = method.build(problem, snap, t)
        H, f = bqp.F.T @ bqp.F, bqp.F.T @ bqp.e
        tasks = bqp.A.shape[0]
        C = np.vstack([bqp.A, bqp.C])
        lower, upper = np.concatenate([bqp.b, bqp.lower]), np.concatenate([bqp.b, bqp.upper])
        sense = np.zeros(C.shape[0], dtype=np.intc)
        sense[:tasks] = EQUALITY
        sol = solve_qp(H, f, C, lower, upper, sense)
        z, lam = sol.z, sol.multipliers
        assert np.allclose(z[:3], step.qdd, atol=1e-9)
        scale = np.abs(H @ z).max() + np.abs(f).max()
        assert np.abs(H @ z + f + C.T @ lam).max() < 1e-7 * scale  # stationarity
        assert np.abs(bqp.A @ z - bqp.b).max() < 1e-9  # task
        rows = bqp.C @ z
        assert np.all(rows <= bqp.upper + 1e-8) and np.all(rows >= bqp.lower - 1e-8)
        box = lam[tasks:]
        lam_scale = np.abs(box).max()
        assert lam_scale > 0
        slack_up, slack_lo = bqp.upper - rows, rows - bqp.lower
        # sign and complementarity: lam > 0 only at the upper bound, < 0 only at the lower
        assert np.all(np.abs(box * np.minimum(slack_up, slack_lo)) < 1e-6 * lam_scale)
        assert np.all(slack_up[box > 1e-9 * lam_scale] < 1e-7)
        assert np.all(slack_lo[box < -1e-9 * lam_scale] < 1e-7)
        assert inside(step.tau, problem.robot)
    assert active >= 3


@pytest.mark.parametrize("samples", [1, 2])
def test_terminal_rest_penalises_the_previewed_velocities_past_the_end(samples, problem, rng):
    """The rest rows: nothing while every previewed velocity is before T_f; past it,
    the objective grows by w_r (w_+/N) r_j ||M_j v_j / T||^2 for each velocity v_j at
    t + j T >= T_f (j = 1 .. N + 1), with the ramp r_j = min(1, (t + j T - T_f) / T)."""
    duration, T, weight = problem.trajectory.duration, 0.1, 20.0
    q, qd, _ = next(states(rng, 1, 0.5))
    snap = problem.robot.snapshot(q, qd)
    n, size = 3, 3 * (samples + 2)
    for t in (duration - (samples + 1.5) * T, duration - 1.5 * T, duration - 0.4 * T,
              duration + 0.3):
        args = (problem, snap, t, 100, samples, 1.0, 2.0, 0.0, True, 6.0)
        plain = bounded_preview_qp(*args)
        rest = bounded_preview_qp(*args, terminal_rest_weight=weight)
        assert np.array_equal(rest.A, plain.A) and np.array_equal(rest.C, plain.C)
        for _ in range(3):
            z = rng.normal(size=size - n)
            expected = 0.0
            velocity = qd.copy()
            for j in range(1, samples + 2):
                velocity = velocity + T * z[(j - 1) * n:j * n]
                ramp = min(1.0, (t + j * T - duration) / T)
                if ramp > 0:
                    M = rest.previews[min(j, samples) - 1].M
                    expected += weight * (2.0 / samples) * ramp * np.sum((M @ velocity / T)**2)
            gained = np.sum((rest.F @ z + rest.e)**2) - np.sum((plain.F @ z + plain.e)**2)
            assert gained == pytest.approx(expected, rel=1e-10, abs=1e-9)
        if t < duration - samples * T - T:
            assert np.array_equal(rest.F, plain.F)


def test_infeasible_state_relaxes_the_task_inside_the_box(problem):
    """At a high joint speed the Coriolis torques alone exceed joint 3's limit by far:
    no torque in the box gives the task's acceleration. The step says so, its torques
    stay in the box, and the recorded slack is the task row's residual."""
    robot = problem.robot
    q = np.deg2rad([-45.0, 135.0, -135.0])
    qd = np.array([8.0, -8.0, 8.0])
    snap = robot.snapshot(q, qd)
    for name in ("mbpb", "mbpbd", "mbpbr"):
        step = tm.make_method(name).step(problem, snap, 0.2)
        assert step.status == Status.INFEASIBLE_RELAXED
        assert inside(step.tau, robot)
        residual = problem.task_acceleration(snap, 0.2) - snap.h - snap.J @ step.qdd
        assert np.linalg.norm(step.task_slack) > 1e-3
        assert np.allclose(step.task_slack, residual, atol=1e-8)


def test_slack_is_recorded_and_saved(tmp_path):
    scenario = tm.load_scenario("short")
    method = tm.make_method("mbpb", preview_steps=400)  # a long preview that relaxes
    result = tm.simulate(scenario.problem(), method, meta={"scenario": "short"})
    relaxed = result.status == Status.INFEASIBLE_RELAXED
    assert relaxed.any()
    assert np.all(np.linalg.norm(result.task_slack[relaxed], axis=1) > 0)
    assert np.all(result.task_slack[~relaxed] == 0)
    assert tm.metrics(result)["max_task_slack"] > 0
    loaded = Result.load(result.save(tmp_path / "run.npz"))
    assert np.array_equal(loaded.task_slack, result.task_slack)
    old = tm.simulate(scenario.problem(), tm.make_method("mtn"))
    assert old.task_slack is None and Result.load(old.save(tmp_path / "o.npz")).task_slack is None


@pytest.fixture(scope="module")
def best_runs():
    """The variants that meet the goal (mbpbd and mbpbr, defaults) on both report
    scenarios, with and without a 0.5 s hold at the end."""
    out = {}
    for method in ("mbpbd", "mbpbr"):
        for name in ("short", "long"):
            scenario = tm.load_scenario(name)
            for hold in (0.0, 0.5):
                problem = scenario.problem()
                result = tm.simulate(problem, tm.make_method(method), hold=hold)
                out[method, name, hold] = result, goal(result, problem)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("method", ["mbpbd", "mbpbr"])
@pytest.mark.parametrize("scenario", ["short", "long"])
@pytest.mark.parametrize("hold", [0.0, 0.5])
def test_best_variant_is_bounded_and_stable(best_runs, method, scenario, hold):
    result, g = best_runs[method, scenario, hold]
    assert result.error is None
    assert g["steps_over_limit"] == 0  # tolerance 1e-6 N m (metrics.LIMIT_TOL)
    assert g["final_joint_speed_norm"] < FINAL_SPEED
    assert g["max_tracking_error"] < TRACKING
    assert g["max_torque_step"] <= CHATTER_STEP
    assert not np.any(result.status == Status.INFEASIBLE_RELAXED)


@pytest.mark.slow
def test_the_report_conclusion_no_longer_holds(best_runs):
    """The report: "no method is stable and within bounds at the same time" -- for its
    six methods; mbpbd is both on long, where its torque integral is within a factor
    two of unbounded, whipping MBP's."""
    _, g = best_runs["mbpbd", "long", 0.0]
    problem = tm.load_scenario("long").problem()
    mbp = goal(tm.simulate(problem, tm.make_method("mbp")), problem)
    assert not (mbp["bounded_ok"] or mbp["rest_ok"] or mbp["chatter_ok"])  # the check bites
    assert g["ok"] and g["torque_norm_sq_integral"] < 2 * mbp["torque_norm_sq_integral"]
    _, low = best_runs["mbpbr", "long", 0.0]  # ratio to the optimum: tests/test_optimal.py
    assert low["ok"] and low["torque_norm_sq_integral"] < g["torque_norm_sq_integral"]


def test_reference_jumps_are_the_bang_bang_switches():
    """The chatter check leaves out the start, the switch at T_f/2 and the stop at T_f,
    found from the reference itself; a quintic line has none."""
    from torquemin.core.stability import reference_jumps
    from torquemin.core.trajectories import QuinticLine

    problem = tm.load_scenario("short").problem()
    duration, dt = problem.trajectory.duration, problem.dt
    jumps = reference_jumps(problem, duration + 0.5)
    assert len(jumps) == 3
    for k, at in zip(jumps, (0.0, duration / 2, duration)):
        assert k * dt <= at + 1e-12 <= (k + 1) * dt + 1e-12
    smooth = dataclasses.replace(problem, trajectory=QuinticLine(
        start=problem.trajectory.start, displacement=problem.trajectory.displacement,
        duration=duration))
    assert len(reference_jumps(smooth, duration + 0.5)) == 0


def test_missing_daqp_is_a_user_error(monkeypatch, problem):
    import sys

    from torquemin.errors import UserInputError

    monkeypatch.setitem(sys.modules, "daqp", None)  # import daqp raises ImportError
    snap = problem.robot.snapshot(problem.robot.q0, np.zeros(3))
    with pytest.raises(UserInputError, match=r"pip install torquemin\[qp\]"):
        tm.make_method("mbpb").step(problem, snap, 0.0)
