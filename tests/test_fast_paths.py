"""Every compiled fast path against the numpy reference: the planar snapshot, each
method's step at random states, and whole closed loops on both report scenarios."""

import dataclasses

import numpy as np
import pytest

import torquemin as tm
from torquemin import kernels
from torquemin.methods import Status
from torquemin.methods import ptr_exact
from torquemin.methods.fast import planar_line_context, preview_problem_builder
from torquemin.robots.planar import PlanarArm

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE,
                                reason="no compiled kernels (numba missing or TORQUEMIN_NO_NUMBA)")

#: The methods that declare a compiled step (read from the registry, not kept by hand).
FAST_METHODS = tuple(name for name, cls in tm.METHODS.items() if cls.has_compiled_step())
#: The one-step methods of the random-state test: mpc's compiled path has its own tests
#: (tests/test_mpc_compiled.py): from a random state its cold start solves QPs over the
#: whole rest of the motion (seconds on long) and may break down there on both paths.
STEP_METHODS = tuple(name for name in FAST_METHODS if name != "mpc")


def arms():
    yield tm.robots.report_arm()
    yield PlanarArm(link_lengths=[0.6, 0.5, 0.4, 0.3], link_masses=[4.0, 3.0, 2.0, 1.0],
                    link_com=[0.2, 0.3, 0.1, 0.15], link_inertia=[0.1, 0.05, 0.02, 0.01],
                    gravity=[0.5, -9.81], torque_limits=[80.0, 40.0, 20.0, 10.0],
                    q0=[0.1, 0.4, -0.3, 0.2])


def test_fast_methods_include_the_report_six_and_the_bounded_preview():
    """Every method with a kernel declares it (mbpbr's compiled path builds MBP's two
    samples in the kernel and the rest in numpy)."""
    assert set(FAST_METHODS) >= {"mtn", "mtnb", "ptr", "mbp", "mtnd", "mbpd", "mbpb",
                                 "mbpbd", "mbpbr"}


def test_line_scalars_reproduce_sample(rng):
    from torquemin.methods.fast import line_scalars
    from torquemin.core.trajectories import BangBangLine, QuinticLine

    for traj in (BangBangLine.from_acceleration([1.0, -0.5], [0.3, -0.2], [1.5, 1.0]),
                 QuinticLine([1.0, -0.5], [0.3, -0.2], 0.8)):
        T = traj.duration
        for t in [-0.1, 0.0, 0.5 * T, T, T + 0.1, *rng.uniform(0, T, size=5)]:
            s, v, a = line_scalars(traj, t)
            x, xd, xdd = traj.sample(t)
            assert np.array_equal(traj.start + traj.displacement * s, x)
            assert np.array_equal(traj.displacement * v, xd)
            assert np.array_equal(traj.displacement * a, xdd)


def test_kernel_timing_of_a_bang_bang_line_is_line_scalars_to_the_bit(rng):
    """The whole-step kernels time a bang-bang line themselves: the same bits as
    ``line_scalars`` (Python's float ``**`` calls pow(), which differs from a product
    in the last bit about once in a thousand; both now multiply)."""
    from torquemin.methods.fast import line_scalars
    from torquemin.core.trajectories import BangBangLine

    nb = kernels.compiled()
    durations = rng.uniform(0.05, 5.0, size=200)
    for T in durations:
        line = BangBangLine([1.0, -0.5], [0.3, -0.2], float(T))
        for t in rng.uniform(-0.01, 1.01 * T, size=250):
            assert nb.bang_bang_scalars(float(T), float(t)) == line_scalars(line, float(t))


def test_snapshot_kernel_matches_numpy(rng):
    for arm in arms():
        for _ in range(5):
            q = rng.normal(size=arm.n_joints)
            qd = rng.normal(scale=2.0, size=arm.n_joints)
            fast, ref = arm.snapshot(q, qd), arm.snapshot_reference(q, qd)
            for name in ("M", "S", "g", "J", "h", "x"):
                assert np.allclose(getattr(fast, name), getattr(ref, name), rtol=1e-12,
                                   atol=1e-12), name


@pytest.mark.parametrize("name", STEP_METHODS)
def test_fast_step_matches_reference_at_random_states(name, rng):
    """Random states include infeasible PTR steps (large speeds) and, near the
    stretched arm, singular ones."""
    problem = tm.load_scenario("long").problem()
    robot = problem.robot
    method = tm.make_method(name)
    assert method.compiled_step(problem) is not None
    statuses = set()
    states = [(robot.q0 + rng.normal(scale=0.4, size=3), rng.normal(scale=s, size=3),
               rng.uniform(0, 2.0)) for s in (0.05, 0.5, 3.0) for _ in range(3)]
    if name != "ptr":  # PTR has no singularity handling: ~1e13 N m there on both paths
        states.append((np.array([0.0, 1e-9, 0.0]), np.zeros(3), 0.1))  # singular
    for q, qd, t in states:
        fast = method.step(problem, robot.snapshot(q, qd), t)
        with kernels.reference_path():
            ref = method.step(problem, robot.snapshot(q, qd), t)
        statuses.add(ref.status)
        assert fast.status == ref.status
        assert np.allclose(fast.qdd, ref.qdd, rtol=1e-9, atol=1e-9)
        assert np.allclose(fast.tau, ref.tau, rtol=1e-9, atol=1e-9)
        if method.has_future_torque:
            # mbpb's relaxed QP (its own numpy code on both paths, task slack penalised
            # 1e6 times the torque) determines the previewed acceleration weakly: the
            # snapshots' round-off shows there at 1e-9 relative
            loose = ref.status == Status.INFEASIBLE_RELAXED and name.startswith("mbpb")
            assert np.allclose(fast.tau_future, ref.tau_future, rtol=1e-7 if loose else 1e-9,
                               atol=1e-9)
    if name == "ptr" or name.startswith("mbpb"):  # relaxed steps (mbpb: its own stage 2)
        assert Status.INFEASIBLE_RELAXED in statuses
    else:
        assert Status.SINGULAR_DAMPED in statuses


def test_preview_qp_kernel_matches_reference(rng):
    """The MBP problem (also the base of the bounded preview methods) built by the
    kernel equals the numpy construction."""
    from torquemin.methods.preview import preview_qp

    problem = tm.load_scenario("long").problem()
    robot = problem.robot
    for _ in range(5):
        q, qd = robot.q0 + rng.normal(scale=0.4, size=3), rng.normal(size=3)
        t, steps, damping = rng.uniform(0, 2.0), int(rng.integers(1, 400)), rng.uniform(0, 10)
        build = preview_problem_builder(planar_line_context(problem))
        fast = build(problem, robot.snapshot(q, qd), t, steps, 1.5, 0.7, damping)
        with kernels.reference_path():
            ref = preview_qp(problem, robot.snapshot(q, qd), t, steps, 1.5, 0.7, damping)
        for name in ("F", "e", "A", "b"):
            assert np.allclose(getattr(fast, name), getattr(ref, name), rtol=1e-12,
                               atol=1e-12), name
        for name in ("q", "qd", "M", "S", "g", "J", "h", "x"):
            assert np.allclose(getattr(fast.preview, name), getattr(ref.preview, name),
                               rtol=1e-12, atol=1e-12), name
        assert fast.horizon == ref.horizon


@pytest.mark.parametrize("scenario", ["short", "long"])
def test_fast_and_reference_closed_loops_agree(scenario, report_runs):
    """Whole simulations: the reference path reproduces the fast one to 1e-9 (joint
    states) and 1e-9 of the torque limits (torques)."""
    problem = tm.load_scenario(scenario).problem()
    limit = float(np.max(problem.robot.torque_upper))
    for name in FAST_METHODS:
        if name == "mpc" and scenario == "long":
            continue  # its reference run takes 20 s: tests/test_mpc_compiled.py, spacing 0.1
        fast = report_runs[scenario, name]
        with kernels.reference_path():
            ref = tm.simulate(problem, tm.make_method(name))
        assert fast.steps == ref.steps
        assert np.array_equal(fast.status, ref.status), name
        assert np.allclose(fast.q, ref.q, rtol=0, atol=1e-9), name
        assert np.allclose(fast.qd, ref.qd, rtol=0, atol=1e-9), name
        assert np.allclose(fast.tau, ref.tau, rtol=0, atol=1e-9 * limit), name
        if fast.tau_future is not None:
            assert np.allclose(fast.tau_future, ref.tau_future, rtol=0, atol=1e-9 * limit)


@pytest.mark.parametrize("name", ["mtn", "mtnb", "mbp", "ptr"])
def test_whole_control_steps_on_a_line_the_kernels_do_not_time(name):
    """The kernels compute a bang-bang line's timing scalars from the time; on a
    quintic line Python passes them: both closed loops equal the reference path's, and
    a quintic line's run differs from the bang-bang one's (the scalars are used)."""
    from torquemin.core.trajectories import QuinticLine
    from torquemin.methods.fast import FastContext

    problem = tm.load_scenario("short").problem()
    line = problem.trajectory
    smooth = dataclasses.replace(problem, trajectory=QuinticLine(
        line.start, line.displacement, line.duration))
    assert FastContext(problem).timed_in_kernel and not FastContext(smooth).timed_in_kernel
    method = tm.make_method(name)
    assert method.control_function(smooth) is not None
    fast = tm.simulate(smooth, method)
    with kernels.reference_path():
        ref = tm.simulate(smooth, tm.make_method(name))
    assert fast.meta["model_in_step"] and not ref.meta["model_in_step"]
    assert np.array_equal(fast.status, ref.status)
    assert np.allclose(fast.q, ref.q, rtol=0, atol=1e-9)
    assert np.allclose(fast.tau, ref.tau, rtol=0, atol=1e-9 * 54.0)
    bang = tm.simulate(problem, method)
    assert not np.allclose(bang.tau, fast.tau, atol=1e-3)


def test_compiled_scalar_solvers_match_reference(rng):
    nb = kernels.compiled()
    for i in range(200):
        c = rng.normal(size=5) * 10.0 ** rng.uniform(-6, 2, size=5)
        c[4] = abs(c[4]) * (i % 4 != 0)
        with kernels.reference_path():
            reference = ptr_exact.minimise_on_interval(c)
        assert nb.minimise_on_interval(c) == pytest.approx(reference, abs=1e-12)
    limits = np.array([54.0, 24.0, 6.0])
    for _ in range(50):
        tau_p, d = rng.normal(scale=60, size=3), rng.normal(size=3)
        d /= np.linalg.norm(d)
        z, s = nb.least_violation_on_line(tau_p, d, -limits, limits)
        z_ref, s_ref = ptr_exact.least_violation_on_line(tau_p, d, -limits, limits)
        assert s == pytest.approx(s_ref, rel=1e-12)


def test_reference_path_applies_outside_planar_lines():
    """The switch, and a trajectory that overrides ``sample``: no fast path."""
    from torquemin.core.trajectories import BangBangLine

    class Shifted(BangBangLine):
        def sample(self, t):
            return super().sample(t + 0.01)

    problem = tm.load_scenario("short").problem()
    method = tm.make_method("mtn")
    with kernels.reference_path():
        assert not kernels.enabled() and planar_line_context(problem) is None
    assert kernels.enabled() and planar_line_context(problem) is not None
    traj = problem.trajectory
    other = tm.Problem(robot=problem.robot, dt=problem.dt, kp=problem.kp, kd=problem.kd,
                       trajectory=Shifted(traj.start, traj.displacement, traj.duration))
    assert planar_line_context(other) is None
    snap = problem.robot.snapshot(problem.robot.q0, np.zeros(3))
    assert np.all(np.isfinite(method.step(other, snap, 0.1).qdd))


class NotPlanar:
    """The report's arm behind the bare robot protocol: the robot-agnostic paths."""

    def __init__(self, arm):
        self.arm = arm
        for name in ("name", "n_joints", "task_dim", "torque_lower", "torque_upper", "q0"):
            setattr(self, name, getattr(arm, name))

    def snapshot(self, q, qd):
        return self.arm.snapshot(q, qd)

    def task_value(self, q):
        return self.arm.task_value(q)

    def task_error(self, x_desired, x):
        return self.arm.task_error(x_desired, x)


def test_robot_agnostic_paths_match_reference():
    """On a robot that is not a PlanarArm the compiled linear algebra (MTN family, MBP,
    the interval minimiser of PTR, mpc's horizon) still reproduces the numpy reference
    closed loop."""
    base = tm.load_scenario("short").problem()
    problem = tm.Problem(robot=NotPlanar(base.robot), trajectory=base.trajectory,
                         dt=base.dt, kp=base.kp, kd=base.kd)
    # mpc's reference path took 14 s of this test on the whole of short: it runs the
    # first half of short's time on a line of a quarter of its length (the same peak
    # acceleration)
    line = base.trajectory
    shorter = tm.Problem(robot=problem.robot, dt=base.dt, kp=base.kp, kd=base.kd,
                         trajectory=tm.BangBangLine(start=line.start,
                                                    displacement=0.25 * line.displacement,
                                                    duration=0.5 * line.duration))
    for name in FAST_METHODS:
        run_on = shorter if name == "mpc" else problem
        method = tm.make_method(name)
        assert planar_line_context(run_on) is None
        fast = tm.simulate(run_on, method)
        assert fast.error is None, name
        with kernels.reference_path():
            ref = tm.simulate(run_on, tm.make_method(name))
        assert np.array_equal(fast.status, ref.status), name
        assert np.allclose(fast.q, ref.q, rtol=0, atol=1e-9), name
        # (mpc's to 3e-7 N m: its two paths sum in different orders, and from step 159
        # of its line, with its acceleration term at 1e-4, they differ by 1.1e-7 N m of
        # a 21 N m peak, 1.1e-8 N m at 1e-3; q by 6e-12 rad)
        assert np.allclose(fast.tau, ref.tau, rtol=0, atol=3e-7 if name == "mpc" else 1e-7), name


@pytest.mark.parametrize("name,params", [
    ("ptr", {"velocity_feedback": False}),
    ("mbpd", {"preview_steps": 1, "weight_current": 2.0, "weight_future": 0.5,
              "damping": 3.0}),
    ("mtnd", {"damping": 3.0}),
    ("mbpb", {"bound_preview": False, "preview_steps": 250}),
])
def test_fast_paths_with_non_default_parameters(name, params):
    problem = tm.load_scenario("short").problem()
    fast = tm.simulate(problem, tm.make_method(name, **params))
    with kernels.reference_path():
        ref = tm.simulate(problem, tm.make_method(name, **params))
    assert np.array_equal(fast.status, ref.status)
    assert np.allclose(fast.q, ref.q, rtol=0, atol=1e-9)
    assert np.allclose(fast.tau, ref.tau, rtol=0, atol=1e-7)


@pytest.mark.parametrize("params", [{"terminal_rest_weight": 20.0},
                                    {"null_space_damping": 6.0}])
def test_bounded_preview_options_without_a_kernel_take_the_reference_path(params):
    """Options the compiled set-up does not model must not be dropped silently: the
    step with them differs from the step without, and equals the reference path's."""
    problem = tm.load_scenario("long").problem()
    robot = problem.robot
    run = tm.simulate(problem, tm.make_method("mbpbd"))  # a feasible state near the end,
    k = int(round((problem.trajectory.duration - 0.05) / problem.dt))  # preview past it
    t, snap = run.t[k], robot.snapshot(run.q[k], run.qd[k])
    with_option = tm.make_method("mbpb", **params).step(problem, snap, t)
    without = tm.make_method("mbpb").step(problem, snap, t)
    with kernels.reference_path():
        ref = tm.make_method("mbpb", **params).step(problem, snap, t)
    assert with_option.status == without.status == Status.OK
    assert not np.allclose(with_option.tau, without.tau, atol=1e-6)
    assert np.allclose(with_option.tau, ref.tau, rtol=1e-9, atol=1e-9)


def test_compiled_euler_step_is_numpys_arithmetic(rng):
    """The Euler plant's compiled step gives numpy's numbers to the bit, and says so
    where a value overflowed (numpy raises there inside simulate's errstate)."""
    from torquemin.plants.base import EulerPlant

    plant, reference = EulerPlant(), EulerPlant()
    plant.reset(np.zeros(3), np.zeros(3))
    assert plant._compiled is not None
    with kernels.reference_path():
        reference.reset(np.zeros(3), np.zeros(3))
    assert reference._compiled is None
    for n in (3, 7):
        for _ in range(50):
            q, qd = rng.normal(size=n), rng.normal(scale=3.0, size=n)
            step = tm.Step(rng.normal(scale=50.0, size=n), np.zeros(n))
            dt = float(rng.choice([1e-3, 5e-4, 2e-3]))
            for got, want in zip(plant.advance(q, qd, step, dt),
                                 reference.advance(q, qd, step, dt)):
                assert np.array_equal(got, want)
    # anything but float64 vectors of the state's length takes numpy's own path: its
    # precision, its errors (never a read past the end of an array)
    q, qd = rng.normal(size=3), rng.normal(size=3)
    single = tm.Step(rng.normal(size=3).astype(np.float32), np.zeros(3))
    for got, want in zip(plant.advance(q, qd, single, 1e-3),
                         reference.advance(q, qd, single, 1e-3)):
        assert np.array_equal(got, want)
    with pytest.raises(ValueError):
        plant.advance(q, qd, tm.Step(np.zeros(2), np.zeros(2)), 1e-3)
    with pytest.raises(FloatingPointError, match="overflow"):
        plant.advance(np.full(3, 1.7e308), np.full(3, 1e308), tm.Step(np.zeros(3),
                                                                       np.zeros(3)), 1.0)
