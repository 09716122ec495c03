"""mpc's compiled path (:class:`torquemin.methods.mpc.CompiledHorizon`) against the numpy
reference: the knots, the shifted nominal and every array of the horizon QP at random
states, nominals and times (near the reference's switch, the end of the motion and past
it), with and without ``block_first`` and the torque rate; then whole closed loops."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import torquemin as tm
from torquemin import kernels

pytest.importorskip("daqp")
pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="no compiled kernels "
                                "(numba missing or TORQUEMIN_NO_NUMBA)")

from torquemin.core.model import limits_of  # noqa: E402
from torquemin.methods.mpc import (MPC, CompiledHorizon, ahead_limit_rows,  # noqa: E402
                                   horizon_qp, knot_times, proximal_weight,
                                   reference_breakpoints, regularised, shifted_nominal,
                                   trust_rows)

ARRAYS = ("H", "f", "C", "lower", "upper", "G", "w", "tube_E", "tube_e0", "tube_radius")


def times_to_check(problem, rng):
    T, dt = problem.trajectory.duration, problem.dt
    fixed = [0.0, 0.5 * T - 1e-4, 0.5 * T - 0.5 * dt, 0.5 * T, 0.5 * T + 3e-4, T - 2 * dt,
             T - dt, T - 1e-10, T, T + 0.05, T + 1.0]
    return fixed + list(rng.uniform(0.0, T, size=3))


class Eased(tm.QuinticLine):
    """A line whose timing law the planar kernels do not know (the same as its base)."""

    def timing(self, tau):
        s, ds, dds = super().timing(tau)
        return s, ds, dds


def on_line(kind, scenario="short"):
    """``scenario``'s problem with its line timed by ``kind`` (0.8 s)."""
    base = tm.load_scenario(scenario)
    line = base.problem().trajectory
    return tm.Problem(robot=base.robot, trajectory=kind(line.start, line.displacement, 0.8),
                      dt=base.dt, kp=base.problem().kp, kd=base.problem().kd)


#: (scenario, whether the planar kernels build the model along the plan too)
BUILDS = [("short", True), ("planar4r", True), ("quintic", True), ("eased", False),
          ("panda_line", False), ("panda_pose", False)]


@pytest.mark.parametrize("scenario, planar", BUILDS)
def test_compiled_horizon_equals_the_numpy_build(scenario, planar, rng):
    """Every array of the QP, on the planar kernels' model and on the robot's own (the
    Panda's position and pose tasks, an arm on a line the planar kernels do not know)."""
    if scenario in ("quintic", "eased"):
        problem = on_line(tm.QuinticLine if scenario == "quintic" else Eased)
    else:
        problem = tm.load_scenario(scenario).problem()
    robot = problem.robot
    n, T = robot.n_joints, problem.trajectory.duration
    breakpoints = reference_breakpoints(problem)
    jumps = np.array([*breakpoints, T])
    for spacing, far in ((0.025, 0.025), (0.1, 0.1), (0.025, 0.1), (0.1, 0.025)):
        params = MPC.Params(knot_spacing=spacing, far_spacing=far)
        horizon = CompiledHorizon.of(problem, params)
        assert horizon is not None and (horizon.kind is not None) == planar
        for t in times_to_check(problem, rng):
            times = horizon.knots(t, breakpoints)
            reference = knot_times(t, problem.dt, T, spacing, params.rest_knots,
                                   params.min_intervals, breakpoints, params.first_spacing,
                                   far, params.near_span)
            assert np.array_equal(times, reference), t
            K = times.size - 1
            q = robot.q0 + rng.normal(scale=0.2, size=n)
            qd = rng.normal(scale=0.5, size=n)
            nominal = rng.normal(size=(K, n))
            previous_plan = knot_times(max(t - problem.dt, 0.0), problem.dt, T, spacing,
                                       params.rest_knots, params.min_intervals, breakpoints,
                                       params.first_spacing, far, params.near_span)
            plan = rng.normal(size=(previous_plan.size - 1, n))
            np.testing.assert_allclose(horizon.shifted(times, previous_plan, plan),
                                       shifted_nominal(times, previous_plan, plan),
                                       rtol=1e-12, atol=1e-12 * np.abs(plan).max())
            for block_first in (False, True):
                for rate in (0.0, 40.0):
                    for previous in (None, rng.normal(scale=5.0, size=n)):
                        variant = dataclasses.replace(params, block_first=block_first,
                                                      torque_rate=rate)
                        fast = CompiledHorizon.of(problem, variant).build(
                            robot.snapshot(q, qd), times, nominal, previous, jumps)
                        with kernels.reference_path():
                            ref = regularised(
                                horizon_qp(problem, robot.snapshot(q, qd), times, nominal,
                                           variant.tube, variant.tube_sides,
                                           variant.tube_margin, spacing, block_first, rate,
                                           previous, tuple(jumps)),
                                variant.acceleration_weight,
                                proximal_weight(variant, previous), nominal)
                        for name in ARRAYS:
                            a, b = getattr(fast, name), getattr(ref, name)
                            assert a.shape == b.shape, (name, t)
                            scale = float(np.abs(b).max()) if b.size else 0.0
                            assert np.allclose(a, b, rtol=0, atol=1e-12 * scale), (name, t)
                        assert np.array_equal(fast.sense, ref.sense)
                        assert (fast.block_rows, fast.rest_rows, fast.box_rows) == \
                            (ref.block_rows, ref.rest_rows, ref.box_rows)
                        z = rng.normal(size=K * n)
                        moved = np.abs(horizon_bp(times) @ (z.reshape(-1, n) - nominal)).max()
                        assert horizon.moved(times, z, nominal) == pytest.approx(moved,
                                                                                 rel=1e-12)
                    lo, hi, v = limits_of(robot)
                    if not (np.isfinite(lo).any() or np.isfinite(v).any()):
                        lo, hi = robot.q0 - 1.0, robot.q0 + np.r_[np.inf, np.ones(n - 1)]
                        v = np.r_[2.0, np.full(n - 1, np.inf)]  # some joints limited
                    for a, b in zip(horizon.ahead_limit_rows(times, q, qd, lo, hi, v),
                                    ahead_limit_rows(times, q, qd, lo, hi, v)):
                        assert a.shape == b.shape and a.size
                        finite = np.isfinite(b)
                        assert np.array_equal(np.isfinite(a), finite)
                        assert np.array_equal(a[~finite], b[~finite])  # the same infinities
                        scale = float(np.abs(b[finite]).max())
                        assert np.allclose(a[finite], b[finite], rtol=0, atol=1e-12 * scale)
                    P, centre = horizon.trust_rows(times, nominal)
                    P_ref, centre_ref = trust_rows(times, nominal)
                    assert np.array_equal(P, P_ref)
                    np.testing.assert_allclose(centre, centre_ref, rtol=1e-12,
                                               atol=1e-12 * np.abs(centre_ref).max())


def horizon_bp(times):
    from torquemin.methods.mpc import condensed_maps

    return condensed_maps(times)[1]


@pytest.mark.parametrize("scenario, params", [("short", {}),
                                              ("planar4r", {"knot_spacing": 0.1}),
                                              ("long", {"knot_spacing": 0.1}),
                                              ("panda_line", {"knot_spacing": 0.1,
                                                              "tube": 0.001})])
def test_compiled_and_reference_closed_loops_agree(scenario, params):
    """The whole run of the compiled path equals the numpy reference's to 1e-9 (joint
    states [rad, rad/s]) and 1e-9 of the torque limits [N m], the same status at every
    step (long, planar4r and the Panda, with its joint limits, at ``knot_spacing`` 0.1:
    their reference runs at the default take 5 to 20 s; benchmarks/mpc_step.py --check
    compares the defaults). The accelerations, the QP's variables, to 1e-8 of their
    largest value: along a joint whose torque costs little only the small acceleration
    term fixes them, and the two paths' rounding differs there (on the Panda by 2e-9 of
    the largest, 1.1e-7 rad/s^2, where the torques differ by 4e-11 of the limits)."""
    problem = tm.load_scenario(scenario).problem()
    limit = float(np.max(problem.robot.torque_upper))
    method = tm.make_method("mpc", **params)
    assert method.compiled_step(problem) is not None
    fast = tm.simulate(problem, method)
    with kernels.reference_path():
        ref = tm.simulate(problem, tm.make_method("mpc", **params))
    assert fast.error is None and ref.error is None
    assert np.array_equal(fast.status, ref.status)
    accelerations = max(1e-9 * limit, 1e-8 * float(np.abs(ref.qdd).max()))
    for series, atol in (("q", 1e-9), ("qd", 1e-9), ("qdd", accelerations),
                         ("tau", 1e-9 * limit), ("tau_future", 1e-9 * limit)):
        assert np.allclose(getattr(fast, series), getattr(ref, series), rtol=0,
                           atol=atol), series


def test_the_reference_path_and_which_compiled_build():
    """Inside ``kernels.reference_path()`` the numpy reference runs; with the kernels, a
    planar arm on a plain line has the planar model kernels and any other problem the
    robot's own model with the compiled assembly."""
    problem = tm.load_scenario("short").problem()
    method = tm.make_method("mpc")
    with kernels.reference_path():
        snap = problem.robot.snapshot(problem.robot.q0, np.zeros(3))
        method.step(problem, snap, 0.0)
        assert method._dispatch[2] == method.reference_step
        assert CompiledHorizon.of(problem, method.params) is None
    eased = on_line(Eased)
    assert CompiledHorizon.of(eased, method.params).kind is None
    assert CompiledHorizon.of(problem, method.params).kind is not None
    assert method.compiled_step(eased) is not None


def test_the_fused_step_makes_the_warm_steps(monkeypatch):
    """On a planar line the warm steps go through the one-call kernel (``_fused_step``);
    without the finer knots only the first step and the relaxed ones take the long way
    (the closed loops above hold it to the reference; with them, the steps on the finer
    knots too: tests/test_mpc.py)."""
    problem = tm.load_scenario("short").problem()
    method = tm.make_method("mpc", relaxed_spacing=0.0)
    long_way = []
    original = MPC._step
    monkeypatch.setattr(MPC, "_step", lambda self, *a: long_way.append(a[-1]) or
                        original(self, *a))
    result = tm.simulate(problem, method)
    relaxed = int(np.sum(result.status == tm.Status.INFEASIBLE_RELAXED))
    assert long_way[0] == 0.0 and len(long_way) == 1 + relaxed, (len(long_way), relaxed)


@pytest.mark.parametrize("box", [1.0, 0.77])
def test_the_whole_control_step_is_the_snapshot_and_the_step(monkeypatch, box):
    """On a planar line ``mpc``'s control function (the model at the state inside the
    fused kernel, ``mpc_planar_control``) runs the closed loop of the snapshot and
    :meth:`MPC.step` to the bit: the torques, the task values, the statuses (``short``,
    and ``short`` with 0.77 of its box: relaxed steps and the finer knots after them)."""
    problem = tm.load_scenario("short").problem()
    robot = dataclasses.replace(problem.robot, torque_limits=box * problem.robot.torque_limits)
    problem = dataclasses.replace(problem, robot=robot)
    method = tm.make_method("mpc")
    assert method.control_function(problem) is not None
    spacings = []
    original = MPC._step
    monkeypatch.setattr(MPC, "_step", lambda self, horizon, *a: spacings.append(
        horizon.spacing) or original(self, horizon, *a))
    whole = tm.simulate(problem, method)
    fine = spacings.count(method.params.relaxed_spacing)
    monkeypatch.setattr(MPC, "compiled_control", lambda self, problem: None)
    apart = tm.simulate(problem, tm.make_method("mpc"))
    assert apart.meta["model_in_step"] is False and whole.meta["model_in_step"] is True
    assert np.array_equal(whole.tau, apart.tau) and np.array_equal(whole.x, apart.x)
    assert np.array_equal(whole.status, apart.status)
    if box < 1:  # (both kinds of step that leave the fused kernel occur)
        assert np.sum(whole.status == tm.Status.INFEASIBLE_RELAXED) >= 2 and fine >= 50


@pytest.mark.parametrize("scenario", ["panda_line", "short"])
def test_compiled_completion_equals_the_numpy_one(scenario, rng):
    """The joint-limit and trust rows that complete a QP (``complete``): the compiled
    kernels' equal :func:`with_joint_limits` and :func:`with_trust`'s, at random states,
    on the Panda's own limits, on limits some joints lack, on a box narrower than twice
    the margin and from states past a limit (where the braking bound gives way)."""
    from torquemin.methods.mpc import NumpyHorizon

    problem = tm.load_scenario(scenario).problem()
    robot = problem.robot
    n, T = robot.n_joints, problem.trajectory.duration
    breakpoints = reference_breakpoints(problem)
    jumps = np.array([*breakpoints, T])
    lo, hi, v = limits_of(robot)
    if not np.isfinite(lo).any():  # the planar arm: some joints limited
        lo = robot.q0 - np.r_[np.inf, 0.5, 1e-3]
        hi = robot.q0 + np.r_[np.inf, 0.5, 1e-3]
        v = np.r_[2.0, np.inf, 3.0]
        robot = dataclasses.replace(robot, position_limits=np.column_stack([lo, hi]),
                                    velocity_limits=v)
        problem = dataclasses.replace(problem, robot=robot)
    for params in (MPC.Params(), MPC.Params(position_margin=0.01, velocity_fraction=0.9,
                                            braking=0.5, trust=0.0)):
        compiled = CompiledHorizon.of(problem, params)
        numpy_horizon = NumpyHorizon(problem, params)
        for t in times_to_check(problem, rng):
            times = compiled.knots(t, breakpoints)
            K = times.size - 1
            for spread in (0.1, 2.0):  # inside the limits, and past them
                q = np.clip(robot.q0 + rng.normal(scale=spread, size=n), -10, 10)
                qd = rng.normal(scale=spread, size=n)
                snap = robot.snapshot(q, qd)
                nominal = rng.normal(size=(K, n))
                hqp = compiled.build(snap, times, nominal, None, jumps)
                fast = compiled.complete(hqp, snap, True, nominal)
                with kernels.reference_path():
                    ref = numpy_horizon.complete(hqp, snap, True, nominal)
                assert (fast.limit_rows, fast.first_limit_rows, fast.trust_rows) == \
                    (ref.limit_rows, ref.first_limit_rows, ref.trust_rows)
                assert fast.limit_rows > 0 and np.array_equal(fast.sense, ref.sense)
                assert np.array_equal(fast.C, ref.C)
                for a, b in ((fast.lower, ref.lower), (fast.upper, ref.upper),
                             *zip(fast.first_box, ref.first_box)):
                    finite = np.isfinite(b)
                    assert np.array_equal(np.isfinite(a), finite)
                    assert np.array_equal(a[~finite], b[~finite])
                    scale = max(1.0, float(np.abs(b[finite]).max()))
                    assert np.allclose(a[finite], b[finite], rtol=0, atol=1e-12 * scale)
