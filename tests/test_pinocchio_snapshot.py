"""The compiled snapshot of a Pinocchio robot (four Pinocchio calls, the frame terms
from views into ``Data``) against the reference one (Pinocchio's own frame functions):
the same arrays to 1e-12 on random states of the shipped URDF scenarios."""

import numpy as np
import pytest

import torquemin as tm
from torquemin import kernels

pin = pytest.importorskip("pinocchio")
pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="needs numba")

FIELDS = ("q", "qd", "M", "S", "g", "J", "h", "x")


def states(robot, rng, count):
    n = robot.n_joints
    lo, hi = robot.joint_lower, robot.joint_upper
    for _ in range(count):
        yield rng.uniform(lo, hi), 2.0 * rng.standard_normal(n)


@pytest.mark.parametrize("scenario", ["panda_line", "ur5_line", "xarm7_line", "panda_pose"])
def test_compiled_snapshot_equals_reference(scenario, rng):
    robot = tm.load_scenario(scenario).problem().robot
    for q, qd in states(robot, rng, 30):
        fast, ref = robot.snapshot(q, qd), robot.reference_snapshot(q, qd)
        for field in FIELDS:
            a, b = getattr(fast, field), getattr(ref, field)
            assert a.shape == b.shape, field
            scale = max(1.0, float(np.abs(b).max()))
            assert np.abs(a - b).max() <= 1e-12 * scale, (scenario, field)


@pytest.mark.parametrize("task", ["planar", "position", "pose"])
def test_every_task_kind(task, rng):
    from torquemin.robots.pinocchio import installed_robot

    robot = installed_robot("panda", task=task)
    for q, qd in states(robot, rng, 10):
        fast, ref = robot.snapshot(q, qd), robot.reference_snapshot(q, qd)
        for field in FIELDS:
            np.testing.assert_allclose(getattr(fast, field), getattr(ref, field),
                                       rtol=0, atol=1e-12 * max(1.0, np.abs(getattr(ref, field)).max()))


def test_snapshots_do_not_share_memory(rng):
    """Each snapshot owns its arrays: a later snapshot does not change an earlier one
    (the compiled path reads Pinocchio's Data through views)."""
    robot = tm.load_scenario("panda_line").problem().robot
    (q1, qd1), (q2, qd2) = states(robot, rng, 2)
    first = robot.snapshot(q1, qd1)
    kept = {f: getattr(first, f).copy() for f in FIELDS}
    robot.snapshot(q2, qd2)
    for field in FIELDS:
        np.testing.assert_array_equal(getattr(first, field), kept[field])


def test_reference_path_runs_the_reference(rng, monkeypatch):
    robot = tm.load_scenario("panda_line").problem().robot
    called = []
    monkeypatch.setattr(robot, "reference_snapshot",
                        lambda q, qd: called.append(1) or "reference")
    q, qd = next(states(robot, rng, 1))
    with kernels.reference_path():
        assert robot.snapshot(q, qd) == "reference"
    assert robot.snapshot(q, qd) != "reference"
    assert called == [1]


@pytest.mark.parametrize("task", ["position", "pose"])
def test_velocity_terms_compiled_equal_reference(task, rng):
    from torquemin.robots.pinocchio import installed_robot

    robot = installed_robot("panda", task=task)
    for q, _ in states(robot, rng, 5):
        V = rng.standard_normal((3, robot.n_joints))
        S, Jdot = robot.velocity_quadratic_terms(q, V)
        with kernels.reference_path():
            S_ref, Jdot_ref = robot.velocity_quadratic_terms(q, V)
        np.testing.assert_allclose(S, S_ref, rtol=0, atol=1e-12 * np.abs(S_ref).max())
        np.testing.assert_allclose(Jdot, Jdot_ref, rtol=0, atol=1e-12 * np.abs(Jdot_ref).max())


@pytest.mark.parametrize("task", ["planar", "position", "pose"])
def test_models_along_are_the_snapshots_and_derivatives_arrays(task, rng):
    """``models_along`` (mpc's model at its knots) gives the bits of ``snapshot``'s J and
    x on every row, and on the rows with an acceleration the inverse dynamics and its
    derivatives of :meth:`inverse_dynamics_derivatives` (the same Pinocchio call) and
    the snapshot's inertia (to round-off: ``computeRNEADerivatives`` forms it, not
    ``crba``)."""
    from torquemin.robots.pinocchio import installed_robot

    robot = installed_robot("panda", task=task)
    pairs = list(states(robot, rng, 6))
    q = np.array([a for a, _ in pairs])
    qd = np.array([b for _, b in pairs])
    qdd = rng.uniform(-5, 5, (4, 7))
    M, dq, dqd, tau, J, x = robot.models_along(q, qd, qdd)
    assert M.shape == dq.shape == dqd.shape == (4, 7, 7) and tau.shape == (4, 7)
    assert J.shape[0] == x.shape[0] == 6
    for k, (qk, qdk) in enumerate(pairs):
        snap = robot.snapshot(qk, qdk)
        assert np.array_equal(J[k], snap.J) and np.array_equal(x[k], snap.x), k
        if k < 4:
            np.testing.assert_allclose(M[k], snap.M, rtol=0,
                                       atol=1e-13 * np.abs(snap.M).max())
            want = robot.inverse_dynamics_derivatives(qk, qdk, qdd[k])
            for got, ref in zip((tau[k], dq[k], dqd[k]), want):
                assert np.array_equal(got, ref), k


def test_models_along_refuses_more_accelerations_than_states(rng):
    from torquemin.robots.pinocchio import installed_robot

    robot = installed_robot("panda")
    q = np.tile(robot.q0, (3, 1))
    assert robot.models_along(q, np.zeros_like(q), np.zeros((0, 7)))[0].shape == (0, 7, 7)
    for bad in (np.zeros((4, 7)), np.zeros((2, 6)), np.zeros(7)):
        with pytest.raises(ValueError, match="accelerations"):
            robot.models_along(q, np.zeros_like(q), bad)
