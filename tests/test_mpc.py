"""mpc: the receding-horizon QP. Identities of its pieces, then the goal on the report's
motions and the relaxation on a motion the box cannot follow."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("daqp")

from torquemin import kernels  # noqa: E402
from torquemin.core.step import Status  # noqa: E402
from torquemin.methods.mpc import (MPC, condensed_maps, following_nominal,  # noqa: E402
                                   horizon_qp, knot_times, reference_breakpoints,
                                   shifted_nominal, slack_pieces, solve_horizon,
                                   tube_directions, with_trust)
from torquemin.methods.mpc import method as mpc_method, solve as mpc_solve  # noqa: E402
from torquemin.methods.qp import solve_qp_checked  # noqa: E402
from torquemin.methods.registry import make_method  # noqa: E402
from torquemin.core.metrics import metrics, over_limit  # noqa: E402
from torquemin.scenarios import load_scenario  # noqa: E402
from torquemin.simulate import simulate  # noqa: E402
from torquemin.core.stability import goal  # noqa: E402


def test_registered():
    assert isinstance(make_method("mpc"), MPC)
    assert make_method("mpc").params.tube == 2e-3


@pytest.mark.parametrize("t", [0.0, 0.2, 0.3155, 0.62, 0.632, 0.9])
def test_knots(t):
    duration, dt, spacing = 0.6325, 1e-3, 0.025
    times = knot_times(t, dt, duration, spacing, 1, 3, (duration / 2,), 0.005)
    assert times[0] == t and times[1] == pytest.approx(t + dt)
    assert np.all(np.diff(times) > 0.5 * dt - 1e-12)
    assert times.size - 1 >= 3
    if t < duration:
        assert times[-1] >= duration + spacing - 1e-9
    for fixed in (duration / 2, duration, duration + spacing):
        if fixed > t + 1.5 * dt:
            assert np.isclose(times, fixed).any()


@pytest.mark.parametrize("t", [0.0, 0.4, 1.5, 1.79])
def test_far_knots(t):
    """Past ``near_span`` the spacing doubles from ``knot_spacing`` up to ``far_spacing``
    and never beyond; before it, the knots are those of the uniform grid."""
    duration, dt, spacing, far, near = 1.822, 1e-3, 0.025, 0.1, 0.25
    uniform = knot_times(t, dt, duration, spacing, 1, 3, (duration / 2,), 0.005)
    times = knot_times(t, dt, duration, spacing, 1, 3, (duration / 2,), 0.005, far, near)
    cut = t + dt + near
    np.testing.assert_array_equal(times[times <= cut], uniform[uniform <= cut])
    gaps = np.diff(times)
    assert gaps.max() <= far + 1e-12 and np.all(gaps > 0.5 * dt - 1e-12)
    assert gaps[times[:-1] < cut].max() <= spacing + 1e-12
    if duration - t > near + 4 * far:  # a long way to go: the far spacing is reached
        assert np.isclose(gaps, far).any() and times.size < uniform.size
    for fixed in (duration / 2, duration, duration + spacing):
        if fixed > t + 1.5 * dt:
            assert np.isclose(times, fixed).any()


def test_condensed_maps_are_constant_acceleration_integration():
    rng = np.random.default_rng(3)
    times = np.array([0.0, 1e-3, 6e-3, 16e-3, 41e-3])
    a = rng.standard_normal((4, 3))
    q0, qd0 = rng.standard_normal(3), rng.standard_normal(3)
    Bv, Bp = condensed_maps(times)
    q, qd = q0.copy(), qd0.copy()
    for j, D in enumerate(np.diff(times)):  # eq. 9, exact for constant acceleration
        q, qd = q + qd * D + 0.5 * a[j] * D * D, qd + a[j] * D
        np.testing.assert_allclose(qd0 + Bv[j + 1] @ a, qd, atol=1e-12)
        np.testing.assert_allclose(q0 + qd0 * times[j + 1] + Bp[j + 1] @ a, q, atol=1e-12)


def test_polygon_inside_the_tube():
    for m, sides in ((2, 8), (2, 16), (3, 8)):
        D, c = tube_directions(m, sides)
        # the vertices of |D e| <= c are on or inside the unit sphere
        rng = np.random.default_rng(m)
        e = rng.standard_normal((2000, m))
        e /= np.linalg.norm(e, axis=1)[:, None]
        inside = np.abs(e @ D.T).max(axis=1) <= c + 1e-12
        assert not inside.any()  # the unit sphere is (weakly) outside the polygon
        assert c >= (np.cos(np.pi / sides) if m == 2 else 1 / np.sqrt(m)) - 1e-12


def test_first_torque_exact_and_linearisation_at_the_nominal():
    scenario = load_scenario("short")
    problem = scenario.problem()
    rng = np.random.default_rng(5)
    q, qd = scenario.robot.q0 + 0.1 * rng.standard_normal(3), rng.standard_normal(3)
    snap = scenario.robot.snapshot(q, qd)
    t = 0.1
    times = knot_times(t, problem.dt, problem.trajectory.duration, 0.025, 1, 3)
    nominal = rng.standard_normal((times.size - 1, 3))
    hqp = horizon_qp(problem, snap, times, nominal, 2e-3, 8, 0.05, 0.025)
    z = rng.standard_normal(nominal.size)
    tau = hqp.torques(z)
    np.testing.assert_allclose(tau[0], snap.M @ z[:3] + snap.n, atol=1e-10)
    # at the nominal, the linearised task error is the model's own
    Bv, Bp = condensed_maps(times)
    q_bar = q + np.outer(times - t, qd) + Bp @ nominal
    e = (hqp.tube_E @ nominal.ravel() + hqp.tube_e0).reshape(-1, 2)
    for j in range(1, times.size):
        x_d = problem.reference(times[j])[0]
        np.testing.assert_allclose(e[j - 1], scenario.robot.task_value(q_bar[j]) - x_d,
                                   atol=1e-12)


def vertical_problem():
    """``short`` on a 3R arm in a vertical plane (the vertical study's arm: 0.5 m links
    of 2 kg, 60 N m), where gravity makes the torque depend on the posture."""
    from torquemin.robots.planar import PlanarArm

    base = load_scenario("short").problem()
    arm = PlanarArm(link_lengths=np.full(3, 0.5), link_masses=np.full(3, 2.0),
                    torque_limits=np.full(3, 60.0), q0=np.array([0.6, -0.4, 0.3]),
                    gravity=np.array([0.0, -9.81]))
    x0 = arm.task_value(arm.q0)
    line = type(base.trajectory)(x0, np.array([0.1, 0.05]), 0.8)
    return dataclasses.replace(base, robot=arm, trajectory=line)


@pytest.mark.parametrize("scenario", ["vertical", "panda_line"])
def test_torque_map_is_the_first_order_expansion_of_the_dynamics(scenario):
    """``hqp.torques(z)`` (G z + w) is the inverse dynamics along the plan's rollout to
    first order about the nominal: equal at the nominal, and the error of a step ``eps
    d`` away falls with ``eps^2`` (4x per halving; a model frozen at the nominal, as
    before 2026-12-21, falls 2x: it misses the posture's effect on gravity and
    inertia)."""
    from torquemin.core.model import dynamics_derivatives

    problem = (vertical_problem() if scenario == "vertical"
               else load_scenario(scenario).problem())
    robot = problem.robot
    n = robot.n_joints
    rng = np.random.default_rng(11)
    q, qd = robot.q0 + 0.05 * rng.standard_normal(n), 0.3 * rng.standard_normal(n)
    snap = robot.snapshot(q, qd)
    t = 0.1
    times = knot_times(t, problem.dt, problem.trajectory.duration, 0.025, 1, 3)
    K = times.size - 1
    nominal = rng.standard_normal((K, n))
    hqp = horizon_qp(problem, snap, times, nominal, 2e-3, 8, 0.05, 0.025)
    Bv, Bp = condensed_maps(times)

    def true_torques(z):
        a = z.reshape(K, n)
        qd_j = qd + Bv @ a
        q_j = q + np.outer(times - t, qd) + Bp @ a
        return np.array([dynamics_derivatives(robot, q_j[i], qd_j[i], a[i])[0]
                         for i in range(K)])

    scale = np.abs(true_torques(nominal.ravel())).max()
    np.testing.assert_allclose(hqp.torques(nominal.ravel()), true_torques(nominal.ravel()),
                               rtol=0, atol=1e-9 * scale)
    d = 20.0 * rng.standard_normal(nominal.size)
    errors = [np.abs(hqp.torques(nominal.ravel() + eps * d)
                     - true_torques(nominal.ravel() + eps * d)).max()
              for eps in (0.04, 0.02)]
    assert errors[1] > 1e-9 * scale  # well above round-off
    assert 3.5 < errors[0] / errors[1] < 4.5, errors


def test_trust_rows_are_the_knot_positions_about_the_nominal():
    scenario = load_scenario("planar4r")
    problem = scenario.problem()
    rng = np.random.default_rng(11)
    snap = scenario.robot.snapshot(scenario.robot.q0, rng.standard_normal(4))
    times = knot_times(0.2, problem.dt, problem.trajectory.duration, 0.025, 1, 3)
    nominal = rng.standard_normal((times.size - 1, 4))
    hqp = horizon_qp(problem, snap, times, nominal, 2e-3, 8, 0.05, 0.025)
    trusted = with_trust(hqp, nominal, 0.1)
    assert trusted.trust_rows == 4 * (times.size - 2)
    np.testing.assert_array_equal(trusted.C[:hqp.C.shape[0]], hqp.C)
    z = rng.standard_normal(nominal.size)
    Bp = condensed_maps(times)[1]
    moved = (Bp @ (z.reshape(-1, 4) - nominal))[2:].ravel()  # q_j - qbar_j, knots 2..K
    rows = trusted.C[-trusted.trust_rows:] @ z
    np.testing.assert_allclose(rows - trusted.lower[-trusted.trust_rows:], moved + 0.1,
                               atol=1e-12)
    np.testing.assert_allclose(trusted.upper[-trusted.trust_rows:]
                               - trusted.lower[-trusted.trust_rows:], 0.2)


@pytest.mark.parametrize("block_first", [False, True])
def test_rate_rows_are_the_rows_the_rate_adds(block_first):
    scenario = load_scenario("short")
    problem = scenario.problem()
    snap = scenario.robot.snapshot(scenario.robot.q0, np.array([0.3, -0.2, 0.1]))
    times = knot_times(0.1, problem.dt, problem.trajectory.duration, 0.025, 1, 3)
    nominal = np.zeros((times.size - 1, 3))
    plain = horizon_qp(problem, snap, times, nominal, 2e-3, 8, 0.05, 0.025, block_first)
    rated = horizon_qp(problem, snap, times, nominal, 2e-3, 8, 0.05, 0.025, block_first,
                       40.0, np.ones(3), (problem.trajectory.duration / 2,))
    assert plain.rate_rows == 0
    assert rated.rate_rows == rated.box_rows - plain.box_rows > 0


def test_a_cold_start_rollout_that_runs_away_gives_way_to_mbpbrs():
    """Motion 5 of studies/panda_reach.toml: the least-acceleration rollout drives the
    Panda into a singularity and on to NaN (the run used to stop at its first step), and
    so does MTND's; the cold start then follows MBPBR's rollout (its torques in the box),
    finite, and the step is made. Inside numpy's errstate as in simulate: a rollout that
    runs away is dropped there too, never a FloatingPointError (a dot-product test of
    its state once raised on 22 of the xArm7 study's runs)."""
    with np.errstate(all="raise", under="ignore"):
        _runaway_rollouts_give_way()


def test_a_runaway_rollout_gives_way_on_the_reference_path_too():
    """The same with the kernels off: there numpy's model overflows inside the errstate
    (a FloatingPointError), and the rollout is dropped all the same."""
    with kernels.reference_path(), np.errstate(all="raise", under="ignore"):
        _runaway_rollouts_give_way()


def _runaway_rollouts_give_way():
    from pathlib import Path

    from torquemin.methods.mpc import NumpyHorizon
    from torquemin.methods.mbpb import MBPBR
    from torquemin.methods.mtn import MTND
    from torquemin.sweeps.study import load_study
    from torquemin.sweeps.sweep import _robot

    study = Path(__file__).resolve().parents[1] / "studies" / "panda_reach.toml"
    motion = load_study(study).motions[5]
    robot = _robot(motion.robot)
    problem = tm_problem(robot, motion)
    snap = robot.snapshot(np.array(motion.q0), np.zeros(robot.n_joints))
    method = MPC(tube=0.001)
    times = method.knots(problem, 0.0)
    assert following_nominal(problem, snap, times) is None
    _, starts, previous, _ = method._linearisation(NumpyHorizon(problem, method.params),
                                                   problem, snap, 0.0)
    assert len(starts) == 1 and previous is None
    nominal = starts[0]
    assert np.isfinite(nominal).all()
    # "best" skips the two rollouts that ran away and starts from MBPBR's alone
    best = MPC(tube=0.001, cold_start="best")
    _, starts, _, _ = best._linearisation(NumpyHorizon(problem, best.params), problem, snap,
                                          0.0)
    assert len(starts) == 1 and np.array_equal(starts[0], nominal)
    assert following_nominal(problem, snap, times, MTND()) is None
    np.testing.assert_array_equal(nominal, following_nominal(problem, snap, times, MBPBR()))
    step = method.step(problem, snap, 0.0)
    assert np.isfinite(step.tau).all()
    assert np.all(step.tau <= robot.torque_upper + 1e-9)
    assert np.all(step.tau >= robot.torque_lower - 1e-9)


def tm_problem(robot, motion):
    from torquemin.core.problem import Problem

    return Problem(robot=robot, trajectory=motion.trajectory(), dt=motion.dt,
                   kp=np.array(motion.kp), kd=np.array(motion.kd))


@pytest.mark.parametrize("cold_start", ["pinv", "mtnd", "mbpbr"])
def test_cold_start_follows_the_task(cold_start):
    scenario = load_scenario("planar4r")
    problem = scenario.problem()
    robot = scenario.robot
    snap = robot.snapshot(robot.q0, np.zeros(4))
    times = knot_times(0.0, problem.dt, problem.trajectory.duration, 0.025, 1, 3)
    nominal = following_nominal(problem, snap, times,
                                MPC(cold_start=cold_start).followers()[0])
    Bv, Bp = condensed_maps(times)
    q = robot.q0 + Bp @ nominal
    errors = [np.linalg.norm(robot.task_value(qj) - problem.reference(tj)[0])
              for tj, qj in zip(times, q)]
    assert max(errors) < 5e-3  # the knot averages of a task-following rollout [m]
    assert max(errors) < 0.01 * np.linalg.norm(problem.reference(times[-1])[0]
                                               - problem.reference(0.0)[0])


def test_a_later_cold_start_that_needs_soft_limits_is_dropped(monkeypatch):
    """Once a start has a plan inside the tube, a later start whose QP can only be
    solved with the joint limits ahead soft is dropped there (on xarm7_line the MTND
    start's ten such QPs took 27 s): the dropped QP really needed them, and the kept
    plan is the unrelaxed one."""
    pytest.importorskip("pinocchio")
    from torquemin.methods import mpc as mpc_module

    problem = load_scenario("xarm7_line").problem()
    robot = problem.robot
    snap = robot.snapshot(robot.q0, np.zeros(robot.q0.size))
    calls = []
    original = mpc_module.solve_horizon

    def recorded(*args, **kwargs):
        out = original(*args, **kwargs)
        calls.append((args, kwargs, out))
        return out

    monkeypatch.setattr(mpc_method, "solve_horizon", recorded)
    method = MPC(tube=0.001)
    step = method.step(problem, snap, 0.0)
    dropped = [(args, kwargs) for args, kwargs, out in calls if out is None]
    assert dropped and all(args[-1] is False for args, _ in dropped)
    args, kwargs = dropped[0]
    again = original(*args[:-1], True, **kwargs)
    assert again.status == Status.INFEASIBLE_RELAXED
    assert again.kept in mpc_module.RELAXED_ROWS[3:]  # the sets with the limits soft
    assert step.status != Status.INFEASIBLE_RELAXED
    assert not any(args[-1] is False and out is not None and out.kept in
                   mpc_module.RELAXED_ROWS[3:] for args, _, out in calls)


@pytest.mark.parametrize("order", [(5.0, 1.0, 3.0), (1.0, 3.0, 2.0), (2.0, 3.0, 1.0)])
def test_best_cold_start_keeps_the_cheapest_plan(monkeypatch, order):
    """``cold_start = "best"`` iterates from each of pinv, mtnd and mbpbr and keeps the
    plan with the least predicted integral, an unrelaxed one before a relaxed one (the
    ranks are set here, so that the least is first, middle or last); a warm step has
    one start."""
    from torquemin.methods.mpc import BEST_OF, NumpyHorizon

    problem = load_scenario("planar4r").problem()
    snap = problem.robot.snapshot(problem.robot.q0, np.zeros(4))
    plans = []
    original = MPC._iterate

    def ranked(self, *args, **kwargs):
        out = original(self, *args, **kwargs)
        i = len(plans)
        plans.append(out.accelerations.copy())
        return dataclasses.replace(out, rank=(False, 0.0, 0.0, order[i]))

    monkeypatch.setattr(MPC, "_iterate", ranked)
    method = MPC(cold_start="best")
    method.step(problem, snap, 0.0)
    assert len(plans) == len(BEST_OF) == 3
    best = int(np.argmin(order))
    assert not np.array_equal(plans[best], plans[(best + 1) % 3])  # distinct plans
    assert np.array_equal(method._memory.accelerations, plans[best])
    # a relaxed plan loses to an unrelaxed one, whatever its cost
    plans.clear()

    def relaxed_cheapest(self, *args, **kwargs):
        out = original(self, *args, **kwargs)
        i = len(plans)
        plans.append(out.accelerations.copy())
        return dataclasses.replace(out, rank=(i == best, 0.0, 0.0, order[i]))

    monkeypatch.setattr(MPC, "_iterate", relaxed_cheapest)
    other = MPC(cold_start="best")
    other.step(problem, snap, 0.0)
    second = min((i for i in range(3) if i != best), key=lambda i: order[i])
    assert np.array_equal(other._memory.accelerations, plans[second])
    _, starts, previous, _ = method._linearisation(NumpyHorizon(problem, method.params),
                                                   problem, snap, problem.dt)
    assert len(starts) == 1 and previous is not None  # a warm step: the shifted plan


def test_the_posture_term_is_dropped_once_the_motion_is_over():
    """At a step at or past the end of the motion the torque map has no dtau/dq term:
    ``G = diag(M) + dtau/dqd (x) Bv``; before the end it has it (module docstring)."""
    from torquemin.core.model import dynamics_derivatives

    problem = vertical_problem()
    robot, n = problem.robot, 3
    rng = np.random.default_rng(4)
    T = problem.trajectory.duration
    for t, posture in ((T - 0.1, True), (T, False), (T + 0.2, False)):
        q, qd = robot.q0 + 0.05 * rng.standard_normal(n), 0.2 * rng.standard_normal(n)
        snap = robot.snapshot(q, qd)
        times = knot_times(t, problem.dt, T, 0.025, 1, 3)
        K = times.size - 1
        nominal = rng.standard_normal((K, n))
        hqp = horizon_qp(problem, snap, times, nominal, 2e-3, 8, 0.05, 0.025)
        Bv, Bp = condensed_maps(times)
        qd_bar = qd + Bv @ nominal
        q_bar = q + np.outer(times - t, qd) + Bp @ nominal
        G = np.zeros((K * n, K * n))
        for i in range(K):
            M = robot.snapshot(q_bar[i], qd_bar[i]).M
            G[i * n:(i + 1) * n, i * n:(i + 1) * n] += M
            if i:
                _, dq, dqd = dynamics_derivatives(robot, q_bar[i], qd_bar[i], nominal[i])
                for l in range(i):
                    block = dqd * Bv[i, l] + (dq * Bp[i, l] if posture else 0.0)
                    G[i * n:(i + 1) * n, l * n:(l + 1) * n] += block
        np.testing.assert_allclose(hqp.G, G, rtol=0, atol=1e-10 * np.abs(G).max())


def test_shift_of_an_unchanged_grid_is_the_plan():
    times = np.array([0.0, 1e-3, 6e-3, 16e-3, 41e-3])
    plan = np.arange(12.0).reshape(4, 3)
    np.testing.assert_allclose(shifted_nominal(times, times, plan), plan)
    later = shifted_nominal(np.array([1e-3, 2e-3, 6e-3, 16e-3]), times, plan)
    np.testing.assert_allclose(later[0], plan[1])
    np.testing.assert_allclose(later[2], plan[2])


def test_breakpoint_of_the_bang_bang_line():
    problem = load_scenario("short").problem()
    (switch,) = reference_breakpoints(problem)
    assert switch == pytest.approx(problem.trajectory.duration / 2, abs=1e-8)


@pytest.mark.parametrize("name, hold", [("short", 0.0), ("short", 0.5), ("long", 0.0),
                                        ("planar4r", 0.0)])
def test_goal_on_the_report_motions(name, hold):
    scenario = load_scenario(name)
    problem = scenario.problem()
    result = simulate(problem, make_method("mpc"), hold=hold)
    assert result.error is None
    assert not over_limit(result).any()  # the box at every step
    report = goal(result, problem)
    assert report["ok"], report
    # mostly solved with the tube held: relaxed at most at the reference's jumps
    assert np.sum(result.status == Status.INFEASIBLE_RELAXED) <= 10


def short_with_a_tight_box(scale: float = 0.3):
    """``short`` with ``scale`` times the report's torque limits; at 0.3 infeasible
    inside the box, so nearly every ``mpc`` step is relaxed."""
    scenario = load_scenario("short")
    robot = dataclasses.replace(scenario.robot,
                                torque_limits=scale * scenario.robot.torque_limits)
    return dataclasses.replace(scenario, robot=robot).problem()


def finer_schedule(monkeypatch, problem, method, hold=0.0):
    """A run of ``method`` with ``relaxed_spacing``, and per step (its index) the QP it
    kept (the last solve_horizon call of the step): ``(grid, rest_first, status)``,
    ``grid`` "fine" where its knots are those at ``relaxed_spacing``, "coarse" where
    they are those at ``knot_spacing``, "either" where the two are the same (a short
    horizon at the end); the steps the fused kernel made have none (a warm step on
    ``knot_spacing``'s grid, its QP as it stands)."""
    from torquemin.methods.mpc import NumpyHorizon

    p, dt = method.params, problem.dt
    grids = {name: NumpyHorizon(problem, p, spacing)
             for name, spacing in (("fine", p.relaxed_spacing), ("coarse", p.knot_spacing))}
    breakpoints = reference_breakpoints(problem)
    kept = {}
    solve = mpc_method.solve_horizon

    def recorded(hqp, n, tube, spacing, rest_first=False, *args, **kwargs):
        sol = solve(hqp, n, tube, spacing, rest_first, *args, **kwargs)
        t = float(hqp.times[0])
        same = [name for name, grid in grids.items()
                if np.array_equal(grid.knots(t, breakpoints), hqp.times)]
        assert same, "the knots are neither grid's"
        kept[round(t / dt)] = ("either" if len(same) == 2 else same[0], rest_first,
                               sol.status)
        return sol

    monkeypatch.setattr(mpc_method, "solve_horizon", recorded)
    result = simulate(problem, method, hold=hold)
    monkeypatch.setattr(mpc_method, "solve_horizon", solve)
    return result, kept


def check_finer_schedule(kept, problem, hold, steps):
    """The steps within ``hold`` [s] after a step of the motion whose QP was relaxed with
    the task held (the triggers), and before the end of the motion, plan on the fine
    grid, every other step on the coarse one (either, where the two are the same).
    Returns the triggers."""
    dt, duration = problem.dt, problem.trajectory.duration
    triggers = [k for k, (_, rest_first, status) in kept.items()
                if status == Status.INFEASIBLE_RELAXED and not rest_first
                and k * dt < duration - 1e-9]
    expected = {k for r in triggers for k in range(r + 1, r + 1 + round(hold / dt))
                if k < steps and k * dt < duration - 1e-9}
    wrong = sorted(k for k, (grid, _, _) in kept.items()
                   if grid != "either" and (grid == "fine") != (k in expected))
    assert not wrong, wrong
    assert all(k in kept for k in expected)  # (the fused step makes no fine step)
    return triggers


def test_finer_knots_follow_a_relaxed_step_that_kept_the_task(monkeypatch):
    """With ``relaxed_spacing``, exactly the warm steps within ``relaxed_hold`` after a
    step whose QP was relaxed with the task held (not rest first) plan on knots at that
    spacing (``short`` with 0.77 of its box: a few such steps); every other step on
    ``knot_spacing``'s; a later run of the same instance starts afresh; the box is
    kept, and the compiled path's run is the numpy reference's (the same statuses,
    the torques to 1e-9 of the limits)."""
    problem = short_with_a_tight_box(0.77)
    params = {"relaxed_spacing": 0.01, "relaxed_hold": 0.02}
    method = make_method("mpc", **params)
    fast, kept = finer_schedule(monkeypatch, problem, method)
    assert fast.error is None and not over_limit(fast).any()
    assert check_finer_schedule(kept, problem, params["relaxed_hold"], fast.t.size)
    again, kept_again = finer_schedule(monkeypatch, problem, method)  # the same instance
    assert kept_again == kept and np.array_equal(again.tau, fast.tau)
    # and on another motion (its own schedule, nothing left from the last run's end)
    plain = load_scenario("short").problem()
    other, kept_other = finer_schedule(monkeypatch, plain, method)
    assert other.error is None
    check_finer_schedule(kept_other, plain, params["relaxed_hold"], other.t.size)
    with kernels.reference_path():
        ref, ref_kept = finer_schedule(monkeypatch, problem, make_method("mpc", **params))
    assert ref.error is None and np.array_equal(fast.status, ref.status)
    # (the reference path solves every step's QP through solve_horizon)
    assert {k: v[0] for k, v in ref_kept.items() if k in kept} == {k: v[0] for k, v in
                                                                   kept.items()}
    limit = float(np.max(problem.robot.torque_upper))
    assert np.allclose(fast.tau, ref.tau, rtol=0, atol=1e-9 * limit)


def test_finer_knots_follow_neither_a_lost_task_nor_the_hold(monkeypatch):
    """``short`` with 0.6 of its box and a hold: the steps relaxed with the task lost
    (rest first) and those of the hold trigger no finer knots, and the hold plans on
    ``knot_spacing``'s."""
    problem = short_with_a_tight_box(0.6)
    params = {"relaxed_spacing": 0.01, "relaxed_hold": 0.02}
    result, kept = finer_schedule(monkeypatch, problem, make_method("mpc", **params),
                                  hold=0.05)
    duration = problem.trajectory.duration
    assert result.error is None and not over_limit(result).any()
    lost = [k for k, (_, rest_first, status) in kept.items()
            if rest_first and status == Status.INFEASIBLE_RELAXED]
    held = [k for k, (_, _, status) in kept.items()
            if k * problem.dt >= duration and status == Status.INFEASIBLE_RELAXED]
    assert lost and held  # (both kinds of relaxed step occur)
    check_finer_schedule(kept, problem, params["relaxed_hold"], result.t.size)


def test_a_relaxed_spacing_not_below_the_knot_spacing_refines_nothing():
    """``relaxed_spacing`` at or above ``knot_spacing`` is accepted and changes nothing:
    the run on ``short`` with 0.77 of its box (relaxed steps that keep the task) is the
    run without the option, to the bit (so a default of 0.01 s cannot refuse a user's
    ``knot_spacing`` of 0.01 s or less)."""
    problem = short_with_a_tight_box(0.77)
    plain = simulate(problem, make_method("mpc", relaxed_spacing=0.0))
    assert np.any(plain.status == Status.INFEASIBLE_RELAXED)
    for spacing in (0.025, 0.03):  # knot_spacing's default, and above it
        same = simulate(problem, make_method("mpc", relaxed_spacing=spacing))
        assert np.array_equal(same.tau, plain.tau)
    finer = simulate(problem, make_method("mpc", relaxed_spacing=0.01))
    assert not np.array_equal(finer.tau, plain.tau)  # (the option does act here)


def test_infeasible_motion_relaxes_keeps_the_box_and_comes_to_rest():
    problem = short_with_a_tight_box()
    result = simulate(problem, make_method("mpc"), hold=1.0)
    assert result.error is None
    assert np.any(result.status == Status.INFEASIBLE_RELAXED)
    assert not over_limit(result).any()
    values = metrics(result)
    assert values["final_joint_speed_norm"] < 0.05
    assert values["max_task_slack"] > 0


def test_once_the_motion_is_over_a_lost_task_no_longer_pulls_against_rest():
    """In a hold, 0.28 m off the line and moving at 0.017 rad/s (rest cannot hold at the
    knots 6 ms ahead: the torque rate leaves too little braking), the relaxed plan with
    the task at its own weight speeds the arm up towards the line; once the motion is
    over (``held``) the task weighs :data:`~torquemin.methods.mpc.HELD_TASK_SLACK_SCALE`
    of it and the plan brakes (panda_reach's motion 189 crept through its hold at 0.36
    rad/s)."""
    scenario = load_scenario("short")
    problem = scenario.problem()
    end = problem.trajectory.duration
    snap = scenario.robot.snapshot(scenario.robot.q0, np.array([1e-2, -1e-2, 1e-2]))
    times = knot_times(end + 0.1, problem.dt, end, 0.025, 1, 3, first_spacing=0.005)
    nominal = np.zeros((times.size - 1, 3))
    hqp = horizon_qp(problem, snap, times, nominal, 2e-3, 8, 0.05, 0.025, True, 40.0,
                     snap.n)
    Bv = condensed_maps(times)[0]
    speeds = {}
    for held in (False, True):
        sol = solve_horizon(hqp, 3, 2e-3, 0.025, rest_first=True, held=held)
        assert sol.status == Status.INFEASIBLE_RELAXED
        assert np.abs(sol.task_slack).max() > 0.19  # the task is lost either way
        speeds[held] = np.linalg.norm(snap.qd + Bv @ sol.z.reshape(-1, 3), axis=1)
    now = np.linalg.norm(snap.qd)
    assert speeds[False][-1] > now  # pulled towards the line
    assert speeds[True][-1] < 0.7 * now  # braking
    assert np.all(np.diff(speeds[True]) <= 1e-12)


def test_held_is_the_step_at_or_past_the_end_of_the_motion(monkeypatch):
    """Every horizon QP of a run with a hold is told ``held`` exactly when its step is at
    or past the end of the motion (its first knot), on a motion the box makes
    infeasible, so that the relaxed QPs of the hold see it."""
    from torquemin.methods import mpc as mpc_module

    solve = mpc_module.solve_horizon
    seen = []

    def solve_recorded(hqp, *args, **kwargs):
        seen.append((float(hqp.times[0]), kwargs.get("held", False)))
        return solve(hqp, *args, **kwargs)

    monkeypatch.setattr(mpc_method, "solve_horizon", solve_recorded)
    problem = short_with_a_tight_box()
    result = simulate(problem, make_method("mpc"), hold=0.05)
    assert result.error is None
    end = problem.trajectory.duration
    times, held = np.array(seen).T
    assert np.any(held) and not np.all(held)
    np.testing.assert_array_equal(held.astype(bool), times >= end - 1e-9)


def test_hard_rows_that_cannot_hold_are_found_without_the_slacks():
    """:func:`~torquemin.methods.mpc.solve.hard_rows_infeasible` reads only the rows no
    slack column touches: two of them that contradict each other make the QP
    infeasible; the same contradiction on a row with a slack does not."""
    A = np.array([[1.0, 0.0, 0.0],   # z0 <= -1 (hard)
                  [1.0, 0.0, 0.0],   # z0 >= 1 (hard)
                  [0.0, 1.0, 1.0]])  # z1 + s = 0 (a slack: column 2)
    lower = np.array([-np.inf, 1.0, 0.0])
    upper = np.array([-1.0, np.inf, 0.0])
    sense = np.zeros(3, dtype=np.intc)
    assert mpc_solve.hard_rows_infeasible(A, lower, upper, sense, 2)
    A[1, 2] = 1.0  # the second row now has a slack
    assert not mpc_solve.hard_rows_infeasible(A, lower, upper, sense, 2)


def test_skipping_the_scalings_of_row_sets_whose_hard_rows_cannot_hold_changes_no_step(
        monkeypatch):
    """Motion 4 of studies/panda_reach.toml: at its first step a relaxed QP is called
    infeasible, and the other slack scalings are not tried since its hard rows cannot
    hold; every torque of the run is the one the whole cascade gives, which tries them."""
    pytest.importorskip("pinocchio")
    from pathlib import Path

    from torquemin.sweeps.study import load_study
    from torquemin.sweeps.sweep import simulate_motion

    study = Path(__file__).resolve().parents[1] / "studies" / "panda_reach.toml"
    motion = load_study(study).motions[4]
    check = mpc_solve.hard_rows_infeasible
    found = []

    def recorded(*args):
        found.append(check(*args))
        return found[-1]

    monkeypatch.setattr(mpc_solve, "hard_rows_infeasible", recorded)
    fast = simulate_motion(motion, "mpc", {})
    monkeypatch.setattr(mpc_solve, "hard_rows_infeasible", lambda *args: False)
    full = simulate_motion(motion, "mpc", {})
    assert any(found)
    assert fast.error is None and full.error is None
    np.testing.assert_array_equal(fast.tau, full.tau)
    np.testing.assert_array_equal(fast.status, full.status)


def recorded_relaxed_solves(monkeypatch, limit: int = 60) -> tuple[list, list, list, list]:
    """Record, on the next runs, the first ``limit`` relaxed QPs of warm steps (their
    arguments, the rows their solve started from (``None``: all), DAQP's solution), the
    rows :func:`~torquemin.methods.mpc.solve.relaxed_screened_rows` proposed for each,
    each solve_horizon call's ``screen_relaxed``, and the rows each relaxed QP of a
    cold start started from."""
    solve, propose = mpc_solve.solve_qp_checked, mpc_solve.relaxed_screened_rows
    seen, proposed, screen_relaxed, cold = [], [], [], []

    def recorded(H, f, C, lower, upper, sense, warm=None, keep=None):
        sol = solve(H, f, C, lower, upper, sense, warm, keep=keep)
        if not screen_relaxed[-1]:
            cold.append(keep)
        elif len(seen) < limit:
            seen.append(((H, f, C, lower, upper, sense, warm), keep, sol))
        return sol

    def proposing(*args):
        keep = propose(*args)
        proposed.append(keep)
        return keep

    def step(hqp, *args, **kwargs):
        screen_relaxed.append(kwargs["screen_relaxed"])
        return horizon(hqp, *args, **kwargs)

    horizon = mpc_method.solve_horizon
    monkeypatch.setattr(mpc_method, "solve_horizon", step)
    monkeypatch.setattr(mpc_solve, "solve_qp_checked", recorded)
    monkeypatch.setattr(mpc_solve, "relaxed_screened_rows", proposing)
    return seen, proposed, screen_relaxed, cold


def test_relaxed_qps_from_the_rows_near_binding_give_the_minimiser_of_all_rows(monkeypatch):
    """On a motion the box makes infeasible, each relaxed QP of a warm step, solved
    from the rows near binding (:func:`~torquemin.methods.mpc.solve.relaxed_screened_rows`,
    fewer than all; here whatever their share, ``RELAXED_SCREEN_SHARE = 1``), gives the
    exit flag and the minimiser that DAQP finds on all its rows, to 1e-9; a cold
    start's are solved on all their rows."""
    monkeypatch.setattr(mpc_solve, "RELAXED_SCREEN_SHARE", 1.0)
    seen, _, screen_relaxed, cold = recorded_relaxed_solves(monkeypatch)
    result = simulate(short_with_a_tight_box(), make_method("mpc"))
    assert result.error is None and len(seen) == 60
    assert not screen_relaxed[0] and all(screen_relaxed[-100:])  # cold, then warm
    assert cold and all(keep is None for keep in cold)
    screened = 0
    for args, keep, sol in seen:
        whole = solve_qp_checked(*args)  # (the unrecorded function)
        assert whole.exitflag == sol.exitflag
        if sol.optimal:
            scale = max(1.0, float(np.abs(whole.z).max()))
            assert np.abs(sol.z - whole.z).max() <= 1e-9 * scale
        screened += int(keep is not None and keep.sum() < keep.size)
    assert screened > 30


def test_relaxed_qps_that_keep_most_of_their_rows_near_binding_are_solved_on_all(
        monkeypatch):
    """The report arm's relaxed QPs keep more than :data:`RELAXED_SCREEN_SHARE` of their
    rows near binding, where the screen's extra rounds cost more than the rows it leaves
    out: each warm one is solved on all its rows, as without the screen."""
    seen, proposed, _, _ = recorded_relaxed_solves(monkeypatch, limit=10**6)
    result = simulate(short_with_a_tight_box(), make_method("mpc"))
    assert result.error is None and len(seen) > 100 and len(proposed) == len(seen)
    assert all(k.sum() > mpc_solve.RELAXED_SCREEN_SHARE * k.size for k in proposed)
    assert all(keep is None for _, keep, _ in seen)


def test_relaxed_qps_warm_started_from_the_last_of_their_kind_give_the_cold_minimiser(
        monkeypatch):
    """On a motion the box makes infeasible (every step relaxed from early on), each
    relaxed QP starts from the active set of the last relaxed QP of its key: the same
    minimiser as a cold solve (to 1e-9 of its largest entry), in far fewer DAQP
    iterations (:data:`~torquemin.methods.mpc.RelaxedWarm`)."""
    from torquemin.methods import mpc as mpc_module

    solve = mpc_solve.solve_qp_checked  # (the relaxed QPs' solve)
    seen = []

    def compared(H, f, C, lower, upper, sense, warm=None, **kwargs):
        sol = solve(H, f, C, lower, upper, sense, warm, **kwargs)
        if warm is not None and sol.optimal:  # (the hard QPs go through the screen)
            cold = solve(H, f, C, lower, upper, sense, None, **kwargs)
            assert cold.optimal
            scale = max(float(np.abs(cold.z).max()), 1.0)
            seen.append((float(np.abs(sol.z - cold.z).max()) / scale,
                         sol.iterations, cold.iterations))
        return sol

    monkeypatch.setattr(mpc_solve, "solve_qp_checked", compared)
    problem = short_with_a_tight_box()
    result = simulate(problem, make_method("mpc"))
    assert result.error is None
    assert np.sum(result.status == Status.INFEASIBLE_RELAXED) > 200
    differences, warm, cold = np.array(seen).T
    assert differences.size > 150, differences.size  # warm-started relaxed QPs
    assert differences.max() < 1e-9
    assert warm.sum() < 0.5 * cold.sum(), (differences.size, warm.sum(), cold.sum())


def test_the_rest_tolerance_is_offered_only_while_the_task_is_held(monkeypatch):
    """On a motion the box makes infeasible, the relaxed QPs of steps that follow one
    with the task lost (``rest_first``) give rest no cheap part (``rest_cheap`` 0: rest
    first from its first rad/s); those of steps with the task held offer
    ``rest_tolerance``."""
    from torquemin.methods import mpc as mpc_module

    solve, pieces = mpc_module.solve_horizon, mpc_module.slack_pieces
    state = {"rest_first": None}
    offered = {True: [], False: []}

    def solve_recorded(hqp, n, tube, spacing, rest_first=False, *args, **kwargs):
        state["rest_first"] = rest_first
        return solve(hqp, n, tube, spacing, rest_first, *args, **kwargs)

    def pieces_recorded(kinds, task, rest, rest_cheap):
        if rest:
            offered[bool(state["rest_first"])].append(rest_cheap)
        return pieces(kinds, task, rest, rest_cheap)

    monkeypatch.setattr(mpc_method, "solve_horizon", solve_recorded)
    monkeypatch.setattr(mpc_solve, "slack_pieces", pieces_recorded)
    problem = short_with_a_tight_box()
    result = simulate(problem, make_method("mpc"))
    assert result.error is None
    assert offered[True] and offered[False]
    assert max(offered[True]) == 0.0
    assert min(offered[False]) > 0.0


def first_steps(problem, method, steps: int = 3) -> list:
    """``steps`` steps of ``method`` on ``problem`` at its start state, at rest (the cold
    start, then warm steps at the same state)."""
    snap = problem.robot.snapshot(problem.robot.q0, np.zeros(problem.robot.n_joints))
    return [method.step(problem, snap, k * problem.dt) for k in range(steps)]


@pytest.mark.parametrize("reference", [False, True], ids=["compiled", "numpy"])
def test_a_cold_start_gives_its_relaxed_qps_the_acceleration_term_of_the_floor(
        monkeypatch, reference):
    """At a run's first step (the cold start) the relaxed QPs carry the acceleration term
    :data:`~torquemin.methods.mpc.COLD_RELAXED_WEIGHT` (the rest of it added to the
    method's own, as :func:`~torquemin.methods.mpc.regularised` adds it); the plain QPs,
    and every QP of the later steps, the method's alone."""
    from torquemin.methods import mpc as mpc_module

    solve, solve_qp = mpc_module.solve_horizon, mpc_solve.solve_qp_checked  # (relaxed)
    screened = mpc_solve.solve_qp_screened
    calls, hessians, plain = [], [], []

    def recorded(hqp, n, tube, spacing, *args, **kwargs):
        hessians.clear()
        plain.clear()
        sol = solve(hqp, n, tube, spacing, *args, **kwargs)
        assert sol is not None
        calls.append((kwargs.get("relaxed_acceleration_weight", 0.0), sol, hqp,
                      list(hessians), list(plain)))
        return sol

    def qp_recorded(H, *args, **kwargs):
        hessians.append(H)
        return solve_qp(H, *args, **kwargs)

    def screened_recorded(H, *args, **kwargs):
        plain.append(H)
        return screened(H, *args, **kwargs)

    monkeypatch.setattr(mpc_method, "solve_horizon", recorded)
    monkeypatch.setattr(mpc_solve, "solve_qp_checked", qp_recorded)
    monkeypatch.setattr(mpc_solve, "solve_qp_screened", screened_recorded)
    method = make_method("mpc")
    if reference:
        with kernels.reference_path():
            first_steps(short_with_a_tight_box(), method)
    else:
        first_steps(short_with_a_tight_box(), method)
    extra = mpc_module.COLD_RELAXED_WEIGHT - method.params.acceleration_weight
    assert extra > 0  # (the default is below the floor)
    weights = np.array([call[0] for call in calls])
    cold = np.flatnonzero(weights > 0)
    # the first step's calls, at most cold_iterations per cold start, then none
    assert cold.size and np.array_equal(cold, np.arange(cold.size))
    assert cold.size <= method.params.cold_iterations * len(mpc_module.BEST_OF)
    assert np.all(weights[cold] == extra) and np.all(weights[cold.size:] == 0.0)
    relaxed = [(k < cold.size, hqp, hessians) for k, (_, sol, hqp, hessians, _) in
               enumerate(calls) if sol.status == Status.INFEASIBLE_RELAXED]
    assert {first for first, _, _ in relaxed} == {True, False}
    for first, hqp, hessians in relaxed:
        size = hqp.H.shape[0]
        expected = mpc_module.regularised(hqp, extra).H if first else hqp.H
        assert hessians and all(H.shape[0] > size for H in hessians)  # the relaxed QPs
        for H in hessians:
            np.testing.assert_array_equal(H[:size, :size], expected)
    for _, _, hqp, _, plain_hessians in calls:  # the plain QP: the built one, as it is
        assert len(plain_hessians) == 1 and plain_hessians[0] is hqp.H
    assert np.abs(mpc_module.regularised(relaxed[0][1], extra).H - relaxed[0][1].H).max() > 0


def test_the_cold_start_floor_changes_only_the_relaxed_qps(monkeypatch):
    """Without :data:`~torquemin.methods.mpc.COLD_RELAXED_WEIGHT` (0) a cold start that
    relaxes no QP (``short`` with 3 times its box) takes the same steps to the bit: the
    floor never reaches a plain QP. (``short`` itself relaxes a QP of one of its three
    cold starts: its steps move by 3e-8 N m. What the floor does to a relaxed QP is the
    test above's.)"""
    from torquemin.methods import mpc as mpc_module

    relaxed = []
    solve = mpc_module.solve_horizon

    def recorded(*args, **kwargs):
        sol = solve(*args, **kwargs)
        relaxed.append(sol.status == Status.INFEASIBLE_RELAXED)
        return sol

    def taus(problem):
        relaxed.clear()
        steps = np.array([np.r_[step.tau, step.tau_future, step.qdd]
                          for step in first_steps(problem, make_method("mpc"))])
        return steps, any(relaxed)

    monkeypatch.setattr(mpc_method, "solve_horizon", recorded)
    short = short_with_a_tight_box(3.0)
    floored, relaxed_any = taus(short)
    assert not relaxed_any and relaxed  # (solve_horizon was called)
    monkeypatch.setattr(mpc_method, "COLD_RELAXED_WEIGHT", 0.0)
    np.testing.assert_array_equal(floored, taus(short)[0])


def relaxed_toy(price_scale: float = 1.0, rest_cheap: float = 0.0, rest: float = 0.5):
    """A relaxed QP of two accelerations ``z`` with the torque cost 0.5 ||z||^2 and the
    hard box ``z <= 1``: a task row ``z_0 + s_0 = 2`` that the box breaks (by 1), a
    task row ``z_1 + s_1 = 0.5`` that it does not, and a rest row ``z_0 - z_1 + s_2 =
    rest`` whose slack ``s_2`` is the rest's (at the box and on the task for 0.5).
    Solved through :class:`SlackPieces`; returns the slacks (3,)."""
    from torquemin.methods import mpc as mpc_module
    from torquemin.methods.qp import EQUALITY, solve_qp
    H, f = np.eye(2), np.zeros(2)
    # columns: z_0, z_1, then the slacks s_0, s_1 (the task's) and s_2 (rest's)
    A = np.array([[1.0, 0.0, 1.0, 0.0, 0.0], [0.0, 1.0, 0.0, 1.0, 0.0],
                  [1.0, -1.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0, 0.0],
                  [0.0, 1.0, 0.0, 0.0, 0.0]])
    lower = np.array([2.0, 0.5, rest, -1.0, -1.0])
    upper = np.array([2.0, 0.5, rest, 1.0, 1.0])
    sense = np.array([EQUALITY, EQUALITY, EQUALITY, 0, 0], dtype=np.intc)
    weights = np.array([mpc_module.TASK_SLACK_WEIGHT, mpc_module.TASK_SLACK_WEIGHT,
                        mpc_module.REST_SLACK_WEIGHT]) * 1e-3
    pieces = slack_pieces(np.arange(3), 2, 1, rest_cheap)
    pieces = dataclasses.replace(pieces, price=pieces.price * price_scale)
    sol = solve_qp(*pieces.qp(H, f, A, lower, upper, sense, weights))
    assert sol.optimal
    return pieces.slacks(sol.z, 2)[2:]


def test_relaxed_slacks_are_an_exact_penalty():
    """With the linear price a slack appears only where the rows cannot hold: the task
    row the box allows keeps none (with the quadratic weight alone it takes the
    torque's pull on it, z_1 / w), the other takes what the box leaves (1, less the
    torque's pull, which the price outweighs)."""
    quadratic = relaxed_toy(price_scale=0.0)
    exact = relaxed_toy()
    assert quadratic[1] > 1e-6  # the bleed the price removes
    assert exact[1] == pytest.approx(0.0, abs=1e-9)
    assert exact[0] == pytest.approx(1.0, abs=1e-9)
    assert exact[2] == pytest.approx(0.0, abs=1e-9)


def test_a_rest_tolerance_is_spent_before_the_task():
    """The rest row asks 0.6 of z_0 - z_1, 0.1 more than the box leaves with the task
    held: without a tolerance rest is priced far above the task, and the task row
    that the box allows gives the 0.1; a tolerance of 0.2 (in the rest slack's units)
    lets rest keep it in its cheap part, and the task keeps none."""
    from torquemin.methods import mpc as mpc_module
    assert mpc_module.REST_TOLERANCE_WEIGHT < mpc_module.TASK_SLACK_WEIGHT
    strict = relaxed_toy(rest=0.6)
    assert strict[1] == pytest.approx(0.1, abs=1e-4)
    assert abs(strict[2]) < 1e-4
    cheap = relaxed_toy(rest_cheap=0.2, rest=0.6)
    assert cheap[1] == pytest.approx(0.0, abs=1e-9)
    assert cheap[2] == pytest.approx(0.1, abs=1e-9)


def test_a_relaxed_torque_out_of_the_box_by_round_off_is_clipped():
    """DAQP's round-off on a relaxed QP (2.2e-6 N m over a limit on a study motion) is
    clipped, with the acceleration that gives the clipped torque; a real breach is
    left as it is, to be seen."""
    from torquemin.methods.mpc import into_the_box
    problem = load_scenario("short").problem()
    robot = problem.robot
    snap = robot.snapshot(robot.q0, np.array([0.3, -0.2, 0.1]))
    upper = np.asarray(robot.torque_upper, float)
    tau = np.array([upper[0] + 2e-6, 0.5 * upper[1], -upper[2] - 1e-7 * upper[2]])
    qdd = np.linalg.solve(snap.M, tau - snap.n)
    qdd2, tau2 = into_the_box(problem, snap, qdd, tau)
    assert tau2[0] == upper[0] and tau2[2] == -upper[2] and tau2[1] == tau[1]
    assert np.allclose(snap.M @ qdd2 + snap.n, tau2, atol=1e-12)
    breach = tau + np.array([0.0, 0.0, -0.1])
    qdd3, tau3 = into_the_box(problem, snap, qdd, breach)
    assert np.array_equal(tau3, breach) and np.array_equal(qdd3, qdd)


def test_params_validated():
    from torquemin.errors import MethodError

    for bad in ({"tube": 0.0}, {"tube_sides": 5}, {"tube_margin": 1.0},
                {"knot_spacing": -1.0}, {"far_spacing": 0.0}, {"near_span": -1.0},
                {"min_intervals": 1}, {"trust": -0.1}, {"cold_start": "mtn"},
                {"acceleration_weight": -1.0}, {"proximal_weight": -0.1}, {"braking": 0.0},
                {"rest_tolerance": -0.01}, {"relaxed_spacing": -0.01},
                {"relaxed_hold": -1.0}):
        with pytest.raises(MethodError):
            make_method("mpc", **bad)


def test_a_feasible_xarm7_motion_the_old_margins_missed_meets_the_goal():
    """Motion 20 of studies/xarm7_reach.toml: its whole-motion optimum in the 1 mm tube
    (full limits) solves it (IPOPT Solve_Succeeded, 753.2 N^2 m^2 s, 156 s with
    ``--jit``), with joint 5 at its velocity limit for half the motion. At the margins
    of 0.95 of the velocity limits and a 10 mrad position margin together (the defaults
    until 2026-12-24) ``mpc`` relaxed the task on 462 steps and ended 1.15 mm off the
    line (either margin alone, with the other at its present default, meets the goal);
    at the defaults it meets the goal: no step over any limit, at rest, within the 1 mm
    tube, within 1.2 times the optimum, no step relaxed."""
    pytest.importorskip("pinocchio")
    from pathlib import Path

    from torquemin.sweeps.study import load_study
    from torquemin.sweeps.sweep import simulate_motion

    study = Path(__file__).resolve().parents[1] / "studies" / "xarm7_reach.toml"
    motion = next(m for m in load_study(study).motions if m.motion_id == "xarm7#00020")
    result = simulate_motion(motion, "mpc", {"tube": 0.001})
    values = metrics(result)
    assert values["status_counts"] == {"ok": result.steps}
    assert values["steps_over_any_limit"] == 0
    assert values["peak_normalised_speed"] > 0.98  # the wider velocity box is used
    assert values["final_joint_speed_norm"] < 0.05
    assert values["max_tracking_error"] < 0.001
    assert values["torque_norm_sq_integral"] < 1.2 * 753.2


@pytest.mark.parametrize("limit", ["velocity", "position"])
def test_joint_limits_kept_with_their_margins(limit):
    """Every step keeps ``velocity_fraction`` of a velocity limit and the position box
    shrunk by ``position_margin`` (the knots' rows hold the plan inside them; the model
    plant realises the plan's first interval exactly). The velocity limit is 0.9 of the
    last joint's peak speed in the free run: the optimum finds that motion infeasible
    (IPOPT Infeasible_Problem_Detected), so mpc relaxes the task but keeps the box, the
    limit and rest; the position box (0.05 rad wider than the free run's range, which
    then touches its margin) leaves the goal met."""
    scenario = load_scenario("short")
    problem = scenario.problem()
    free = simulate(problem, make_method("mpc"))
    q0 = np.asarray(scenario.robot.q0, float)
    n = q0.size
    velocity, positions = np.full(n, np.inf), None
    if limit == "velocity":
        velocity[-1] = 0.9 * np.abs(free.qd[:, -1]).max()
    else:
        span = np.abs(free.q - q0).max(axis=0) + 0.05
        positions = np.column_stack([q0 - span, q0 + span])
    robot = dataclasses.replace(scenario.robot, velocity_limits=velocity,
                                position_limits=positions)
    limited = dataclasses.replace(problem, robot=robot)
    method = make_method("mpc")
    result = simulate(limited, method)
    assert result.error is None
    assert not over_limit(result).any()
    assert np.all(np.abs(result.qd) <= method.params.velocity_fraction * velocity + 1e-9)
    values = metrics(result)
    assert values["steps_over_any_limit"] == 0
    assert values["final_joint_speed_norm"] < 0.05
    if positions is not None:
        margin = method.params.position_margin
        assert np.all(result.q >= positions[:, 0] + margin - 1e-9)
        assert np.all(result.q <= positions[:, 1] - margin + 1e-9)
        report = goal(result, limited)
        assert report["ok"], report


def test_binding_position_limits_are_kept_on_a_motion_they_make_infeasible():
    """A position box 0.02 rad inside the free run's range on each side the start leaves
    room for (the optimum: IPOPT Infeasible_Problem_Detected, 97 s): every step relaxed,
    yet no joint leaves the box shrunk by ``position_margin`` (0.1's mpc crossed the box
    itself by 11 mrad: each step put the braking off to a later interval until no
    torque could stop the joint; with_joint_limits' braking bound), the torque box kept,
    the arm at rest after the hold."""
    problem = load_scenario("short").problem()
    free = simulate(problem, make_method("mpc"))
    q0 = np.asarray(problem.robot.q0, float)
    lo, hi, inset = free.q.min(axis=0), free.q.max(axis=0), 0.02
    positions = np.column_stack([np.where(q0 - lo > 2 * inset, lo + inset, lo - 0.01),
                                 np.where(hi - q0 > 2 * inset, hi - inset, hi + 0.01)])
    limited = dataclasses.replace(problem, robot=dataclasses.replace(
        problem.robot, position_limits=positions))
    method = make_method("mpc")
    result = simulate(limited, method, hold=0.5)
    assert result.error is None
    margin = method.params.position_margin
    assert np.all(result.q >= positions[:, 0] + margin - 1e-6)
    assert np.all(result.q <= positions[:, 1] - margin + 1e-6)
    values = metrics(result)
    assert values["status_counts"].get("infeasible_relaxed", 0) > 0.9 * result.steps
    assert not over_limit(result).any()
    assert values["final_joint_speed_norm"] < 0.05


def test_braking_capacity_is_each_joints_reach_under_the_torque_box(rng):
    """``braking_capacity`` equals, per joint, the smaller of its largest and its most
    negative acceleration under the torque box (two linear programs each), on random
    states of the report arm and of the vertical arm (gravity: an off-centre bias)."""
    from scipy.optimize import linprog

    from torquemin.methods.mpc import braking_capacity

    flat = load_scenario("short").robot
    vertical = dataclasses.replace(flat, gravity=np.array([0.0, -9.81]))
    for robot in (flat, vertical):
        for _ in range(5):
            snap = robot.snapshot(rng.uniform(-3, 3, 3), rng.uniform(-2, 2, 3))
            Minv = np.linalg.inv(snap.M)
            bounds = list(zip(robot.torque_lower, robot.torque_upper))
            expected = []
            for i in range(3):
                up = -linprog(-Minv[i], bounds=bounds).fun - Minv[i] @ snap.n
                down = linprog(Minv[i], bounds=bounds).fun - Minv[i] @ snap.n
                expected.append(min(up, -down))
            assert np.allclose(braking_capacity(snap, robot), np.maximum(expected, 1e-6),
                               rtol=1e-9, atol=1e-9)


def test_build_is_the_qp_the_step_solves(monkeypatch):
    """``MPC.build`` (for inspection) gives the QP the next step solves first: with the
    torque-rate rows from the last step's torque, the acceleration term and the joint
    limits (a velocity limit here), and the trust region after them (in the one QP)."""
    import torquemin.methods.mpc as mpc_module

    scenario = load_scenario("short")
    robot = dataclasses.replace(scenario.robot, velocity_limits=np.array([2.0, 2.0, 2.0]))
    problem = dataclasses.replace(scenario.problem(), robot=robot)
    method = make_method("mpc")
    q0 = np.asarray(robot.q0, float)
    method.reference_step(problem, robot.snapshot(q0, np.zeros(3)), 0.0)
    snap = robot.snapshot(q0 + 1e-4, np.array([0.05, -0.02, 0.03]))
    built = method.build(problem, snap, problem.dt)
    solved = []
    original = mpc_module.solve_horizon
    monkeypatch.setattr(mpc_method, "solve_horizon",
                        lambda hqp, *a, **k: solved.append(hqp) or original(hqp, *a, **k))
    method.reference_step(problem, snap, problem.dt)
    first = solved[0]
    assert built.rate_rows > 0 and built.limit_rows > 0 and built.trust_rows > 0
    assert first.C.shape == built.C.shape and first.trust_rows == built.trust_rows
    for name in ("H", "f", "C", "lower", "upper"):
        np.testing.assert_allclose(getattr(built, name), getattr(first, name), rtol=1e-12,
                                   atol=1e-12)
    assert np.array_equal(built.sense, first.sense)


def test_regularised_adds_the_acceleration_and_proximal_terms():
    """``regularised`` adds ``(eps + rho) D_i / mean(D)`` on each interval's
    accelerations, both the weights times the mean diagonal of H, and ``-rho D_i /
    mean(D) abar_i`` to f (the pull towards the linearisation point); nothing else
    changes, and 0 leaves it."""
    from torquemin.methods.mpc import regularised

    problem = load_scenario("short").problem()
    method = make_method("mpc", acceleration_weight=0.0, proximal_weight=0.0)
    snap = problem.robot.snapshot(problem.robot.q0, np.zeros(3))
    hqp = method.build(problem, snap, 0.0)
    assert regularised(hqp, 0.0) is hqp
    nominal = np.random.default_rng(3).standard_normal((hqp.times.size - 1, 3))
    out = regularised(hqp, 1e-3, 0.1, nominal)
    D = np.diff(hqp.times)
    share = np.repeat(D / D.mean(), 3) * np.trace(hqp.H) / hqp.H.shape[0]
    np.testing.assert_allclose(np.diag(out.H - hqp.H), share * 0.101, rtol=1e-12)
    np.testing.assert_array_equal(out.H - hqp.H, np.diag(np.diag(out.H - hqp.H)))
    np.testing.assert_array_equal(out.C, hqp.C)
    np.testing.assert_allclose(out.f - hqp.f, -0.1 * share * nominal.ravel(), rtol=1e-12,
                               atol=1e-12 * np.abs(hqp.f).max())
    # the proximal term alone: its minimiser moves towards the nominal, its H and f are
    # those of 0.5 rho' ||z - abar||^2 added (gradient zero at z = abar)
    alone = regularised(hqp, 0.0, 0.1, nominal)
    z = nominal.ravel()
    extra_gradient = (alone.H - hqp.H) @ z + (alone.f - hqp.f)
    np.testing.assert_allclose(extra_gradient, 0.0, atol=1e-12 * np.abs(hqp.f).max())


def reversal_share(qdd, least=0.01):
    """The share of steps on which each joint's acceleration change reverses its sign,
    both changes larger than ``least`` [rad/s^2] (a period-2 oscillation reverses on
    every step; changes at rounding level are not counted)."""
    change = np.diff(qdd, axis=0)
    large = np.abs(change) > least
    reverses = (np.sign(change[1:]) * np.sign(change[:-1]) < 0) & large[1:] & large[:-1]
    return np.mean(reverses, axis=0)


def test_a_nearly_free_joint_does_not_chatter():
    """The xArm7's last joint costs almost no torque (1.4e-4 kg m^2): with
    ``acceleration_weight = 0`` its acceleration flipped by about 1,000 rad/s^2 every step
    of ``xarm7_line``; with the default the median flip is below 1 rad/s^2 and the arm
    ends at rest. And with the torques linearised in the posture but no proximal term,
    its joints reversed their acceleration change (by more than 0.01 rad/s^2) on 15-43 %
    of the steps; with the default ``proximal_weight`` on at most 1 %."""
    pytest.importorskip("pinocchio")
    problem = load_scenario("xarm7_line").problem()
    result = simulate(problem, make_method("mpc", tube=0.001), hold=0.5)
    assert result.error is None
    assert np.median(np.abs(np.diff(result.qdd[:, -1]))) < 1.0
    values = metrics(result)
    assert values["steps_over_any_limit"] == 0
    assert values["final_joint_speed_norm"] < 1e-6
    assert values["max_tracking_error"] < 1e-3
    assert reversal_share(result.qdd).max() < 0.05
    # (from the one start the default keeps here: the oscillation is the warm steps')
    undamped = simulate(problem, make_method("mpc", tube=0.001, proximal_weight=0.0,
                                             cold_start="pinv"), hold=0.5)
    assert undamped.error is None
    assert reversal_share(undamped.qdd).max() > 0.3


def test_a_cold_start_qp_that_no_row_set_solves_leaves_the_last_plan(monkeypatch):
    """At a run's first step a later QP of a cold start, linearised about a relaxed plan
    far from the arm's, can defeat every row set (seed 20261222: three motions broke down
    at t = 0 that way). The start then keeps its last plan; a start whose first QP fails
    is dropped where another start has a plan; and a step whose every start fails
    still raises."""
    import torquemin.methods.mpc as mpc_module
    from torquemin.errors import NumericalBreakdown

    problem = load_scenario("short").problem()
    snap = problem.robot.snapshot(np.asarray(problem.robot.q0, float),
                                  np.zeros(problem.robot.n_joints))
    solve = mpc_module.solve_horizon

    def failing(calls: set[int] | None):
        """solve_horizon, raising on the QPs numbered in ``calls`` (1, 2, ...; None: all)."""
        count = [0]

        def patched(*args, **kwargs):
            count[0] += 1
            if calls is None or count[0] in calls:
                raise NumericalBreakdown("the mpc horizon QP failed (test)")
            return solve(*args, **kwargs)
        return patched, count

    # one start: its QPs 2..10 fail, the plan of QP 1 is the step's
    patched, count = failing(set(range(2, 11)))
    monkeypatch.setattr(mpc_method, "solve_horizon", patched)
    step = make_method("mpc", cold_start="pinv").reference_step(problem, snap, 0.0)
    assert count[0] == 2 and np.all(np.isfinite(step.tau))
    # three starts: the first one's first QP fails, the other two give the plan
    patched, count = failing({1})
    monkeypatch.setattr(mpc_method, "solve_horizon", patched)
    step = make_method("mpc", cold_start="best").reference_step(problem, snap, 0.0)
    assert count[0] > 2 and np.all(np.isfinite(step.tau))
    # every QP fails: the step raises
    patched, _ = failing(None)
    monkeypatch.setattr(mpc_method, "solve_horizon", patched)
    with pytest.raises(NumericalBreakdown):
        make_method("mpc").reference_step(problem, snap, 0.0)
