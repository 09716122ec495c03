"""The whole control step of MTN, MTND, MTNB, MBP, MBPD and the bounded family (MBPB,
MBPBD, MBPBR) on URDF robots (Pinocchio's calls and the kernels of
:mod:`torquemin.methods.fast_urdf`) against the reference
step on the reference snapshot: the same step to 1e-9 on random states and the same
closed loop on ``panda_line``."""

import numpy as np
import pytest

import torquemin as tm
from torquemin import kernels
from torquemin.core.step import Status
from torquemin.methods import fast_urdf

pytest.importorskip("pinocchio")
pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="needs numba")

#: (name, parameters) at their defaults.
METHODS = (("mtn", {}), ("mtnd", {}), ("mtnb", {}), ("mbp", {}), ("mbpd", {}), ("mbpb", {}),
           ("mbpbd", {}), ("mbpbr", {}))
#: The bounded family with three and four previewed samples and the options that add
#: rows and terms. Not on the xArm7: at its random states these QPs are conditioned so
#: that the compiled snapshot's round-off moves both compiled paths (this one and the
#: snapshot then the step kernel) 2e-9 to 5e-8 of the peak away from the reference.
PREVIEWS = (("mbpbr", {"preview_samples": 3}),
            ("mbpbd", {"preview_samples": 4, "null_space_damping": 3.0,
                       "bound_preview": False}))


@pytest.mark.parametrize("scenario", ["panda_line", "ur5_line", "xarm7_line"])
def test_control_step_equals_reference(scenario, rng):
    problem = tm.load_scenario(scenario).problem()
    robot = problem.robot
    duration = problem.trajectory.duration
    for name, params in METHODS + (PREVIEWS if scenario != "xarm7_line" else ()):
        control = tm.make_method(name, **params).control_function(problem)
        assert control is not None, name
        for i in range(10):
            q = robot.q0 + 0.3 * rng.standard_normal(robot.n_joints)
            qd = rng.standard_normal(robot.n_joints)
            t = 0.15 * duration * i  # during and after the motion (the rest terms)
            step, x = control(q, qd, t)
            with kernels.reference_path():
                snap = robot.snapshot(q, qd)
                want = tm.make_method(name, **params).step(problem, snap, t)
            assert step.status == want.status
            np.testing.assert_allclose(x, snap.x, rtol=0, atol=1e-12)
            for field in ("qdd", "tau", "tau_future"):
                a, b = getattr(step, field), getattr(want, field)
                if b is None:
                    assert a is None
                    continue
                # a relaxed step (the bounded family's numpy relaxation on both paths)
                # determines the previewed torque weakly: 1e-7 there, as in
                # tests/test_bounded_kernels.py
                loose = field == "tau_future" and want.status == Status.INFEASIBLE_RELAXED
                tol = 1e-7 if loose else 1e-9
                assert np.abs(a - b).max() <= tol * max(1.0, np.abs(b).max()), (name, field)


@pytest.mark.parametrize("name", ["mtnb", "mbpd"])
def test_control_step_on_a_line_the_kernels_do_not_time(name, rng):
    """On a bang-bang line the kernels compute the timing scalars from the time; on a
    quintic line Python passes them: the step equals the reference step there too."""
    import dataclasses

    problem = tm.load_scenario("panda_line").problem()
    line = problem.trajectory
    smooth = dataclasses.replace(problem, trajectory=tm.QuinticLine(
        line.start, line.displacement, line.duration))
    assert not fast_urdf.line_context(smooth).timed_in_kernel
    assert fast_urdf.line_context(problem).timed_in_kernel
    control = tm.make_method(name).control_function(smooth)
    robot = problem.robot
    for i in range(5):
        q = robot.q0 + 0.3 * rng.standard_normal(robot.n_joints)
        qd = rng.standard_normal(robot.n_joints)
        t = 0.2 * line.duration * i + 0.01
        step, _ = control(q, qd, t)
        with kernels.reference_path():
            want = tm.make_method(name).step(smooth, robot.snapshot(q, qd), t)
            bang = tm.make_method(name).step(problem, robot.snapshot(q, qd), t)
        assert np.abs(step.tau - want.tau).max() <= 1e-9 * max(1.0, np.abs(want.tau).max())
        if 0 < t < line.duration:
            assert np.abs(step.tau - bang.tau).max() > 1e-6  # the scalars are used


def test_pose_task_has_no_control_kernel():
    problem = tm.load_scenario("panda_pose").problem()
    assert fast_urdf.line_context(problem) is None
    assert tm.make_method("mtn").control_function(problem) is None


@pytest.mark.parametrize("name", ["mtnd", "mbpd", "mbpb", "mbpbr"])
def test_panda_line_closed_loop_equals_reference(name):
    """The whole run through :func:`torquemin.simulate` (which takes the control
    kernel) against the plain reference run."""
    problem = tm.load_scenario("panda_line").problem()
    got = tm.simulate(problem, tm.make_method(name))
    with kernels.reference_path():
        want = tm.simulate(problem, tm.make_method(name))
    assert got.steps == want.steps
    speed = max(1.0, np.abs(want.qd).max())
    assert np.abs(got.q - want.q).max() <= 1e-9
    assert np.abs(got.qd - want.qd).max() <= 1e-9 * speed
    assert np.abs(got.tau - want.tau).max() <= 1e-9 * max(1.0, np.abs(want.tau).max())


@pytest.mark.parametrize("name", ["mtn", "mtnd", "mtnb"])
def test_compiled_step_from_a_snapshot_equals_reference(name, rng):
    """``method.step`` on a snapshot (the compiled one-sample kernel) against the
    reference step."""
    problem = tm.load_scenario("panda_line").problem()
    robot = problem.robot
    method = tm.make_method(name)
    assert method.compiled_step(problem) is not None
    for i in range(10):
        q = robot.q0 + 0.3 * rng.standard_normal(robot.n_joints)
        snap = robot.snapshot(q, rng.standard_normal(robot.n_joints))
        got = method.step(problem, snap, 0.11 * i)
        want = method.reference_step(problem, snap, 0.11 * i)
        assert got.status == want.status
        for field in ("qdd", "tau"):
            b = getattr(want, field)
            assert np.abs(getattr(got, field) - b).max() <= 1e-9 * max(1.0, np.abs(b).max())


def test_the_second_data_leaves_the_first_views_alone(rng):
    """``model_views(..., second=True)`` (the fused bounded and MBP steps read the
    state's model and a previewed one at once) works in its own ``Data``: the first
    ``Data``'s views keep their values, and the second's equal what the first gives at
    the same state."""
    robot = tm.load_scenario("panda_line").problem().robot
    q1, q2 = (robot.q0 + 0.3 * rng.standard_normal(7) for _ in range(2))
    qd1, qd2 = rng.standard_normal(7), rng.standard_normal(7)
    first = robot.nonlinear_views(q1, qd1)
    before = [np.array(a, copy=True) for a in first]
    second = [np.array(a, copy=True) for a in robot.model_views(q2, qd2, True)]
    for a, b in zip(first, before):
        assert np.array_equal(a, b)
    for a, b in zip(robot.model_views(q2, qd2), second):
        assert np.array_equal(np.asarray(a), b)
