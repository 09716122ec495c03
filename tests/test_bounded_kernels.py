"""The bounded preview family's compiled step (mbpb, mbpbd, mbpbr): the QP built and
solved by DAQP's C function inside one numba kernel (:mod:`torquemin.kernels._daqp`),
against the numpy reference, with every option, with joint limits (a planar arm given
limits, and the Panda), at random states and in closed loop. The short and long closed
loops and the fused-versus-separate identity are in tests/test_fast_paths.py and
tests/test_method_contract.py (they read the registry)."""

import dataclasses

import numpy as np
import pytest

import torquemin as tm
from torquemin import kernels
from torquemin.core.step import Status
from torquemin.methods.qp import PRIMAL_TOL

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE,
                                reason="no compiled kernels (numba missing or TORQUEMIN_NO_NUMBA)")
daqp = pytest.importorskip("daqp")

#: (method, parameters): the defaults and the options the kernel models.
OPTIONS = [
    ("mbpb", {}),
    ("mbpbd", {}),
    ("mbpbr", {}),
    ("mbpb", {"preview_samples": 3}),
    ("mbpbr", {"preview_samples": 2, "rest_stiffness": 5.0}),
    ("mbpbd", {"bound_preview": False, "terminal_rest_weight": 5.0}),
    ("mbpb", {"null_space_damping": 3.0, "preview_steps": 40}),
]


def test_binding_gives_the_python_wrappers_bits(rng):
    """DAQP's C function called from numba returns what ``daqp.solve`` returns, bit for
    bit (solution, multipliers, exit flag, iterations), on random dense QPs of the
    family's sizes, feasible and not."""
    from torquemin.kernels._daqp import PROBLEM_WORDS, RESULT_WORDS, quadprog

    binding = kernels.daqp_binding(PRIMAL_TOL)
    assert binding is not None
    flags = set()
    for n, rows, equalities in ((6, 10, 4), (14, 27, 6), (12, 24, 8)):
        for _ in range(30):
            F = rng.normal(size=(n, n))
            H = F.T @ F + 1e-2 * np.eye(n)
            f = rng.normal(size=n)
            A = rng.normal(size=(rows, n))
            centre = A @ rng.normal(size=n)
            width = rng.uniform(-0.2, 1.0, size=rows)  # negative: an empty box row
            lower, upper = centre - np.abs(width), centre + width
            lower[:equalities] = upper[:equalities] = centre[:equalities]
            sense = np.zeros(rows, dtype=np.intc)
            sense[:equalities] = 5
            z, _, flag, info = daqp.solve(H, f, A, upper, lower, sense.copy(),
                                          primal_tol=PRIMAL_TOL)
            x, lam = np.empty(n), np.empty(rows)
            got, iterations = quadprog(binding.address, binding.settings, H, f, A, upper,
                                       lower, sense.copy(), x, lam,
                                       np.zeros(PROBLEM_WORDS, np.int64),
                                       np.zeros(RESULT_WORDS, np.int64))
            flags.add(flag)
            assert got == flag
            if flag == 1:
                assert iterations == info["iterations"]
                assert np.array_equal(x, z) and np.array_equal(lam, info["lam"])
    assert {1, -1} <= flags  # both outcomes were exercised


def compare(method, problem, states, loose_relaxed=True):
    """The compiled step against the reference at ``states`` ``(q, qd, t)``; returns
    the reference statuses."""
    robot = problem.robot
    compiled = method.compiled_step(problem)
    assert compiled is not None
    statuses = []
    for q, qd, t in states:
        fast = compiled(problem, robot.snapshot(q, qd), t)
        with kernels.reference_path():
            ref = method.reference_step(problem, robot.snapshot(q, qd), t)
        statuses.append(ref.status)
        assert fast.status == ref.status
        assert np.allclose(fast.qdd, ref.qdd, rtol=1e-9, atol=1e-9)
        assert np.allclose(fast.tau, ref.tau, rtol=1e-9, atol=1e-9)
        # the relaxed QP (numpy on both paths, the task slack penalised 1e6 times the
        # torque) determines the previewed acceleration weakly: 1e-7 there
        loose = loose_relaxed and ref.status == Status.INFEASIBLE_RELAXED
        assert np.allclose(fast.tau_future, ref.tau_future, rtol=1e-7 if loose else 1e-9,
                           atol=1e-9)
        assert np.allclose(fast.task_slack, ref.task_slack, rtol=1e-7, atol=1e-9)
    return statuses


def loop_states(problem, method, rng, count, hold=0.4):
    """``count`` states of the method's own closed loop (with a hold, so the rest
    terms past the end are exercised), some perturbed."""
    run = tm.simulate(problem, method, hold=hold)
    picks = rng.choice(run.steps, size=count, replace=False)
    out = []
    for i, k in enumerate(picks):
        q, qd = run.q[k].copy(), run.qd[k].copy()
        if i % 3 == 2:
            q = q + rng.normal(scale=0.05, size=q.size)
            qd = qd + rng.normal(scale=0.3, size=qd.size)
        out.append((q, qd, float(run.t[k])))
    return out


@pytest.mark.parametrize("name, params", OPTIONS)
def test_planar_compiled_step_matches_reference_with_every_option(name, params, rng):
    problem = tm.load_scenario("short").problem()
    method = tm.make_method(name, **params)
    states = loop_states(problem, method, rng, 12)
    n = problem.robot.n_joints
    states += [(problem.robot.q0 + rng.normal(scale=0.4, size=n),
                rng.normal(scale=2.0, size=n), rng.uniform(0, 1.2)) for _ in range(3)]
    statuses = compare(method, problem, states)
    # stage 1 (the kernel's own solve) ran at most states, the relaxation at some
    assert sum(s != Status.INFEASIBLE_RELAXED for s in statuses) >= 6
    assert Status.INFEASIBLE_RELAXED in statuses


def limited_planar_problem():
    """The report's arm on ``short`` with joint limits: position limits 0.6 rad around
    the start on joints 1 and 3 (none on joint 2), velocity limits 1.5 and 2 rad/s on
    joints 1 and 3 (so joint 2 has no limit row)."""
    problem = tm.load_scenario("short").problem()
    arm = problem.robot
    q0 = np.asarray(arm.q0, float)
    positions = np.array([[q0[0] - 0.6, q0[0] + 0.6], [-np.inf, np.inf],
                          [q0[2] - 0.6, q0[2] + 0.6]])
    limited = dataclasses.replace(arm, position_limits=positions,
                                  velocity_limits=np.array([1.5, np.inf, 2.0]))
    return dataclasses.replace(problem, robot=limited)


@pytest.mark.parametrize("name", ["mbpb", "mbpbr"])
def test_planar_arm_with_joint_limits(name, rng):
    """The limit rows (and their selection of joints) inside the planar kernel: the same
    steps at random and closed-loop states, and the same closed loop, fused."""
    problem = limited_planar_problem()
    method = tm.make_method(name)
    states = loop_states(problem, method, rng, 10, hold=0.0)
    n = problem.robot.n_joints
    states += [(problem.robot.q0 + rng.normal(scale=0.3, size=n),
                rng.normal(scale=1.0, size=n), rng.uniform(0, 0.6)) for _ in range(4)]
    compare(method, problem, states)
    fast = tm.simulate(problem, tm.make_method(name))
    assert fast.meta["model_in_step"]
    with kernels.reference_path():
        ref = tm.simulate(problem, tm.make_method(name))
    limit = float(np.max(problem.robot.torque_upper))
    assert np.array_equal(fast.status, ref.status)
    assert np.allclose(fast.q, ref.q, rtol=0, atol=1e-9)
    assert np.allclose(fast.tau, ref.tau, rtol=0, atol=1e-9 * limit)
    assert np.all(np.abs(fast.qd[:, [0, 2]]) <= [1.5, 2.0])


@pytest.fixture(scope="module")
def panda_problem():
    pytest.importorskip("pinocchio")
    return tm.load_scenario("panda_line").problem()


@pytest.mark.parametrize("name", ["mbpb", "mbpbd", "mbpbr"])
def test_any_robot_path_on_the_panda(panda_problem, name, rng):
    """The Panda (seven joints, joint limits): the previewed snapshots from Pinocchio,
    the QP and DAQP in the kernel; at closed-loop states, perturbed ones and fast random
    ones (the relaxation), and the whole closed loop to 1e-9."""
    method = tm.make_method(name)
    robot = panda_problem.robot
    states = loop_states(panda_problem, method, rng, 10)
    states += [(robot.q0 + rng.normal(scale=0.3, size=7), rng.normal(scale=2.0, size=7),
                rng.uniform(0, 1.0)) for _ in range(4)]
    compare(method, panda_problem, states)
    fast = tm.simulate(panda_problem, tm.make_method(name), hold=0.2)
    with kernels.reference_path():
        ref = tm.simulate(panda_problem, tm.make_method(name), hold=0.2)
    limit = float(np.max(robot.torque_upper))
    assert fast.steps == ref.steps and np.array_equal(fast.status, ref.status)
    assert np.allclose(fast.q, ref.q, rtol=0, atol=1e-9)
    assert np.allclose(fast.qd, ref.qd, rtol=0, atol=1e-9)
    assert np.allclose(fast.tau, ref.tau, rtol=0, atol=1e-9 * limit)
    assert np.allclose(fast.tau_future, ref.tau_future, rtol=0, atol=1e-9 * limit)


def test_without_the_binding_the_numpy_builder_runs(monkeypatch):
    """No DAQP binding (a daqp whose layout was not checked): no fused control step,
    and the compiled step is the one that builds MBP's samples by kernel (the same
    answers)."""
    from torquemin.methods import fast

    monkeypatch.setattr(fast.kernels, "daqp_binding", lambda tol: None)
    problem = tm.load_scenario("short").problem()
    method = tm.make_method("mbpbr")
    assert method.compiled_control(problem) is None
    assert method.compiled_step(problem) is not None
    run = tm.simulate(problem, method)
    assert not run.meta["model_in_step"] and run.error is None


def test_any_robot_path_with_a_pose_task(rng):
    """A pose task (its error a log map, so the task rows come from the problem in
    Python, not from the kernel's line arithmetic): the same steps as the reference."""
    pytest.importorskip("pinocchio")
    problem = tm.load_scenario("panda_pose").problem()
    method = tm.make_method("mbpbr")
    states = loop_states(problem, method, rng, 8, hold=0.2)
    statuses = compare(method, problem, states)
    assert sum(s != Status.INFEASIBLE_RELAXED for s in statuses) >= 4


def test_bang_bang_timing_in_the_kernel_is_line_scalars(rng):
    """The kernels' own bang-bang timing law gives ``line_scalars``' numbers bit for bit
    (before, inside and after the motion, at the switch)."""
    from torquemin.methods.fast import line_scalars

    nb = kernels.compiled()
    trajectory = tm.load_scenario("long").problem().trajectory
    T = trajectory.duration
    for t in [-0.1, 0.0, 0.5 * T, T, T + 0.2, *rng.uniform(-0.1, T + 0.3, size=300)]:
        assert nb.bang_bang_scalars(T, float(t)) == line_scalars(trajectory, float(t))


def test_a_line_whose_timing_comes_from_python(rng):
    """A minimum-jerk line (its timing scalars computed in Python and passed in): the
    same steps as the reference, fused and not."""
    from torquemin.core.trajectories import QuinticLine

    problem = tm.load_scenario("short").problem()
    line = problem.trajectory
    problem = dataclasses.replace(problem, trajectory=QuinticLine(
        start=line.start, displacement=line.displacement, duration=line.duration))
    method = tm.make_method("mbpbr", preview_samples=2)
    compare(method, problem, loop_states(problem, method, rng, 8, hold=0.2))
    fast = tm.simulate(problem, tm.make_method("mbpbr", preview_samples=2))
    assert fast.meta["model_in_step"]
    with kernels.reference_path():
        ref = tm.simulate(problem, tm.make_method("mbpbr", preview_samples=2))
    assert np.array_equal(fast.status, ref.status)
    assert np.allclose(fast.q, ref.q, rtol=0, atol=1e-9)
