"""Compiled paths of the methods on URDF robots (Pinocchio), beside
:mod:`torquemin.methods.fast` (the planar arm's).

The whole control step of MTN, MTND, MTNB (:func:`one_sample_control`), MBP, MBPD
(:func:`preview_control`) and MBPB, MBPBD, MBPBR (:func:`bounded_preview_control`) on a
plain straight line: the robot's Pinocchio calls leave
the model in its ``Data`` (:meth:`~torquemin.robots.pinocchio.PinocchioRobot.nonlinear_views`,
``model_views``) and one kernel reads it through views and computes the step, with no
:class:`~torquemin.core.model.Snapshot` built (tests/test_urdf_control.py compares them
with the reference steps to 1e-9).

The exact PTR for ``n - m > 1`` (:func:`ptr_step`): the robot gives the model at the
next configuration ``q_+`` with the velocity-linear factors for the unit velocities
(:meth:`~torquemin.robots.pinocchio.PinocchioRobot.unit_velocity_terms`, one Pinocchio
call per joint plus three), and one kernel
(:func:`torquemin.kernels._numba_urdf.ptr_step`) does the set-up, the polynomial and the
active-set Newton method. When the warm start leaves the box, the kernel solves the
least-violation LP with DAQP's C function (the LP of
:func:`torquemin.methods.ptr.least_violation_daqp`, the same bits); without DAQP's
binding it runs in Python (:func:`torquemin.methods.ptr.least_violation`) and the kernel
runs again from its point. On a plain line the whole control step is one such kernel
(:func:`ptr_control`): the model at the state from ``computeAllTerms`` instead of a
snapshot, the unit-velocity terms in the robot's second ``Data``. Either equals
:meth:`torquemin.methods.ptr.PTR.reference_step` to round-off
(tests/test_ptr_urdf_kernel.py: 1e-9 on random states and in closed loop).
"""

from __future__ import annotations

import math
from typing import Any, Callable, NamedTuple

import numpy as np

from torquemin import kernels
from torquemin.core.problem import Problem
from torquemin.core.model import Snapshot
from torquemin.core.step import Step
from torquemin.core.trajectories import is_plain_line
from torquemin.methods.base import ControlFunction, StepFunction
from torquemin.methods.fast import (bounded_constants, bounded_step, given_scalars,
                                    kernel_status, line_now_function, line_scalars, no_slack,
                                    timed_in_kernels, timing_code)
from torquemin.methods.qp import PRIMAL_TOL


class AffineSet(NamedTuple):
    """The task set ``tau = tau_p + N z`` [N m] (what the least-violation LP reads)."""

    tau_p: np.ndarray
    N: np.ndarray


def covers_ptr(problem: Problem) -> bool:
    """Whether :func:`ptr_step` applies: kernels on, a robot with
    ``unit_velocity_terms`` (Pinocchio), a position task (planar or 3-D: the task
    error is a difference) with ``n - m > 1``."""
    robot = problem.robot
    return (kernels.enabled() and hasattr(robot, "unit_velocity_terms")
            and getattr(robot, "task", None) in ("planar", "position")
            and robot.n_joints - robot.task_dim > 1)


#: ``least_violation(affine, lower, upper) -> (z, scaling)``: the LP of
#: :func:`torquemin.methods.ptr.least_violation`.
LeastViolation = Callable[[Any, np.ndarray, np.ndarray], tuple[np.ndarray, float]]


class _PTRKernel:
    """What :func:`ptr_step` and :func:`ptr_control` share: the arrays the robot's
    ``unit_velocity_terms`` fills, the box, the LP's settings, and :meth:`solve`, which
    runs a kernel (a closure over every argument before ``tau_warm``), solves the
    least-violation LP in Python where the kernel asks for it, and keeps the method's
    warm start as the reference does."""

    def __init__(self, method: Any, problem: Problem, least_violation: LeastViolation,
                 lp_settings: np.ndarray | None) -> None:
        robot: Any = problem.robot
        n = self.n = robot.n_joints
        self.method, self.least_violation = method, least_violation
        self.dt = float(problem.dt)
        self.S_unit = np.empty((n, n, n))
        self.dJ_unit = np.empty((n, 6, n))
        # with one degree of freedom per joint the kernel forms dJ_unit from J6, and
        # the robot does not copy Pinocchio's (dJ_copy None)
        self.support = np.ascontiguousarray(robot.joint_support, dtype=float)
        self.dJ_copy = None if self.support.size else self.dJ_unit
        self.lower = np.ascontiguousarray(robot.torque_lower, dtype=float)
        self.upper = np.ascontiguousarray(robot.torque_upper, dtype=float)
        self.feedback = bool(method.params.velocity_feedback)
        self.zeros = np.zeros(n)
        self.out = np.empty(4 * n + 3 + n * n)
        binding = kernels.daqp_binding(PRIMAL_TOL) if lp_settings is not None else None
        self.address = 0 if binding is None else binding.address
        if lp_settings is None:
            lp_settings = np.zeros(0)
            lp_settings.setflags(write=False)  # the type the checked settings have
        self.lp_settings = lp_settings

    def solve(self, run: Callable[..., None], t: float) -> Step:
        """The step at ``t`` [s] from ``run(tau_warm, mode, z_in, address,
        lp_settings, out)``."""
        n, out, zeros, method = self.n, self.out, self.zeros, self.method
        warm = method._warm
        mode = 0 if warm is not None and warm[0] < t else -1
        run(warm[1] if mode == 0 else zeros, mode, zeros, self.address, self.lp_settings,
            out)
        if out[3 * n + 1]:  # the LP's point is needed from Python
            k = int(out[3 * n + 2])
            affine = AffineSet(out[3 * n + 3:4 * n + 3].copy(),
                               out[4 * n + 3:4 * n + 3 + n * k].reshape(n, k).copy())
            z, scaling = self.least_violation(affine, self.lower, self.upper)
            run(zeros, 2 if scaling > 1.0 else 1, np.ascontiguousarray(z, dtype=float), 0,
                self.lp_settings, out)
        tau = out[n:2 * n].copy()
        method._warm = (t, tau)
        return Step(qdd=out[:n].copy(), tau=tau, status=kernel_status(int(out[3 * n])),
                    tau_future=out[2 * n:3 * n].copy())


def ptr_step(method: Any, problem: Problem, least_violation: LeastViolation,
             lp_settings: np.ndarray | None = None) -> StepFunction:
    """The exact PTR step of ``method`` (a :class:`torquemin.methods.ptr.PTR`) on
    ``problem`` (:func:`covers_ptr`) in one kernel call. When the warm start leaves the
    box the kernel solves the least-violation LP itself with DAQP's C function
    (``lp_settings``: :func:`torquemin.kernels.daqp_proximal_settings` for the LP's
    weights); without them, or where DAQP reports no optimum, ``least_violation``
    gives the start point and the kernel runs again. Keeps ``method._warm`` as the
    reference does."""
    robot: Any = problem.robot
    ptr = _PTRKernel(method, problem, least_violation, lp_settings)
    kp = np.ascontiguousarray(problem.kp, dtype=float)
    kernel = kernels.compiled_urdf().ptr_step
    unit_terms, dt = robot.unit_velocity_terms, ptr.dt
    S_unit, dJ_unit, lower, upper = ptr.S_unit, ptr.dJ_unit, ptr.lower, ptr.upper

    def step(problem: Problem, snap: Snapshot, t: float) -> Step:
        qd = snap.qd
        M1u, g1, J6, p = unit_terms(snap.q + qd * dt, S_unit, ptr.dJ_copy)
        x_d, xd_d, xdd_next = problem.reference(t + dt)
        args = (qd, snap.M, snap.S @ qd + snap.g, M1u, g1, J6, p, S_unit, dJ_unit,
                ptr.support, dt, x_d, xd_d, xdd_next, kp, ptr.feedback, lower, upper)
        return ptr.solve(lambda *rest: kernel(*args, *rest), t)

    return step


def ptr_control(method: Any, ctx: LineContext, least_violation: LeastViolation,
                lp_settings: np.ndarray | None = None) -> ControlFunction:
    """:func:`ptr_step` as a whole control step on a plain line: the model at the state
    from ``computeAllTerms`` (:meth:`nonlinear_views`; the step reads only the inertia
    and ``S qd + g`` there, so no Coriolis matrix and no snapshot), at ``q_+`` from
    ``unit_velocity_terms`` on the robot's second ``Data``, and one kernel
    (:func:`torquemin.kernels._numba_urdf.control_ptr`) that also evaluates the line."""
    robot: Any = ctx.robot
    ptr = _PTRKernel(method, ctx.problem, least_violation, lp_settings)
    kernel = kernels.compiled_urdf().control_ptr
    state_views, unit_terms = robot.nonlinear_views, robot.unit_velocity_terms
    n, m, line, dt = ctx.n, ctx.m, ctx.line, ptr.dt
    S_unit, dJ_unit, lower, upper = ptr.S_unit, ptr.dJ_unit, ptr.lower, ptr.upper
    given = given_scalars(ctx)

    def control(q: np.ndarray, qd: np.ndarray, t: float) -> tuple[Step, np.ndarray]:
        q = np.ascontiguousarray(q, dtype=np.float64)
        qd = np.ascontiguousarray(qd, dtype=np.float64)
        Mu, nle, _, _, p_state, _ = state_views(q, qd)
        M1u, g1, J6, p = unit_terms(q + qd * dt, S_unit, ptr.dJ_copy, True)
        s, v, a = given(t + dt)
        args = (Mu, nle, qd, M1u, g1, J6, p, S_unit, dJ_unit, ptr.support, dt, m, line, t,
                s, v, a, ptr.feedback, lower, upper)
        step = ptr.solve(lambda *rest: kernel(*args, *rest), t)
        return step, p_state[:m].copy()

    return control


# ------------------------------------------------------------------ whole control steps
class LineContext:
    """The constants of the whole-control-step kernels for a URDF robot on a plain
    straight line (:func:`line_context`): the packed line and gains, the torque
    weighting, the robot's :meth:`model_views`."""

    __slots__ = ("problem", "robot", "n", "m", "line", "trajectory", "model_views", "start",
                 "displacement", "kp", "kd", "mid", "weight_sqrt", "timed_in_kernel")

    def __init__(self, problem: Problem) -> None:
        robot: Any = problem.robot
        self.problem, self.robot, self.trajectory = problem, robot, problem.trajectory
        self.n, self.m = robot.n_joints, robot.task_dim
        # the limit weighting of torquemin.methods.mtnb.limit_weighting
        mid = 0.5 * (robot.torque_upper + robot.torque_lower)
        weight_sqrt = 1.0 / (robot.torque_upper - robot.torque_lower)
        f = lambda a: np.ascontiguousarray(a, dtype=float).ravel()  # noqa: E731
        # a bang-bang line's timing scalars are computed inside the kernels
        self.timed_in_kernel = timed_in_kernels(problem.trajectory)
        self.line = np.concatenate([f(problem.trajectory.start),
                                    f(problem.trajectory.displacement), f(problem.kp),
                                    f(problem.kd), f(mid), f(weight_sqrt),
                                    [problem.trajectory.duration,
                                     timing_code(problem.trajectory)]])
        self.model_views = robot.model_views
        m, n = self.m, self.n
        self.start, self.displacement = self.line[:m], self.line[m:2 * m]
        self.kp = self.line[2 * m:2 * m + m * m].reshape(m, m)
        self.kd = self.line[2 * m + m * m:2 * m + 2 * m * m].reshape(m, m)
        self.mid = self.line[2 * m + 2 * m * m:2 * m + 2 * m * m + n]
        self.weight_sqrt = self.line[2 * m + 2 * m * m + n:2 * m + 2 * m * m + 2 * n]


def line_context(problem: Problem) -> LineContext | None:
    """The :class:`LineContext` when the URDF kernels cover ``problem`` (kernels on, a
    robot with ``model_views``, a planar or position task, a plain straight line),
    else ``None``."""
    robot = problem.robot
    if not (kernels.enabled() and hasattr(robot, "model_views")
            and getattr(robot, "task", None) in ("planar", "position")
            and is_plain_line(problem.trajectory)):
        return None
    return LineContext(problem)


def one_sample_step(ctx: LineContext, bounded: bool, damping: float) -> StepFunction:
    """MTN, MTND, MTNB from a snapshot: the planar arm's kernel
    (:func:`torquemin.kernels._numba.one_sample`, any ``n`` and ``m``) for the line
    reference."""
    kernel = kernels.compiled().one_sample
    mid, weight_sqrt = ((ctx.mid, ctx.weight_sqrt) if bounded
                        else (np.zeros(ctx.n), np.ones(ctx.n)))
    trajectory = ctx.trajectory

    def step(problem: Problem, snap: Snapshot, t: float) -> Step:
        s, v, a = line_scalars(trajectory, t)
        qdd, tau, code = kernel(snap.M, snap.S, snap.g, snap.qd, snap.J, snap.h, snap.x,
                                ctx.start, ctx.displacement, s, v, a, ctx.kp, ctx.kd, mid,
                                weight_sqrt, damping)
        return Step(qdd=qdd, tau=tau, status=kernel_status(code))

    return step


def one_sample_control(ctx: LineContext, bounded: bool, damping: float) -> ControlFunction:
    """MTN (``bounded=False, damping=0``), MTND (``damping > 0`` [1/s]) and MTNB
    (``bounded=True``): two Pinocchio calls (``computeAllTerms``, which gives the
    nonlinear torque ``S qd + g`` without the Coriolis matrix, and the frame placement)
    and one kernel (:func:`torquemin.kernels._numba_urdf.control_one_sample_nle`) per
    step."""
    kernel = kernels.compiled_urdf().control_one_sample_nle
    n, m, line, given = ctx.n, ctx.m, ctx.line, given_scalars(ctx)
    views = ctx.robot.nonlinear_views

    def control(q: np.ndarray, qd: np.ndarray, t: float) -> tuple[Step, np.ndarray]:
        q = np.ascontiguousarray(q, dtype=np.float64)
        qd = np.ascontiguousarray(qd, dtype=np.float64)
        Mu, nle, J6, dJ6, p, R = views(q, qd)
        s, v, a = given(t)
        out = np.empty(2 * n + m + 1)
        kernel(Mu, nle, J6, dJ6, p, R, qd, m, line, t, s, v, a, bounded, damping, out)
        return Step(out[:n], out[n:2 * n], kernel_status(int(out[-1]))), out[2 * n:2 * n + m]

    return control


def preview_control(ctx: LineContext, preview_steps: int, weight_current: float,
                    weight_future: float, damping: float) -> ControlFunction:
    """MBP and MBPD: the model at the state (``computeAllTerms`` and the frame
    placement: the state's velocity terms enter only as ``S qd + g``) and at the
    previewed ``(q + qd T, qd)`` (four Pinocchio calls on the robot's second ``Data``,
    the Coriolis matrix too), one kernel that reads both
    (:func:`torquemin.kernels._numba_urdf.control_preview`)."""
    kernel = kernels.compiled_urdf().control_preview
    n, m, line, views = ctx.n, ctx.m, ctx.line, ctx.model_views
    state_views = ctx.robot.nonlinear_views
    horizon = preview_steps * ctx.problem.dt
    wk, wp = math.sqrt(weight_current), math.sqrt(weight_future)
    given = given_scalars(ctx, horizon)

    def control(q: np.ndarray, qd: np.ndarray, t: float) -> tuple[Step, np.ndarray]:
        q = np.ascontiguousarray(q, dtype=np.float64)
        qd = np.ascontiguousarray(qd, dtype=np.float64)
        Mu_p, C_p, g_p, J6_p, _, p_p, _ = views(q + qd * horizon, qd, True)
        Mu, nle, J6, dJ6, p, R = state_views(q, qd)
        s, v, a, a_preview = given(t)
        out = np.empty(3 * n + m + 1)
        kernel(Mu, nle, J6, dJ6, p, R, Mu_p, C_p, g_p, J6_p, p_p, qd, m, line, t, s, v, a,
               a_preview, horizon, wk, wp, damping, out)
        return (Step(out[:n], out[n:2 * n], kernel_status(int(out[-1])), out[2 * n:3 * n]),
                out[3 * n:3 * n + m])

    return control


def bounded_preview_control(ctx: LineContext, params: Any,
                            fallback: StepFunction) -> ControlFunction | None:
    """MBPB, MBPBD and MBPBR (every option, the joint limits included): the model at
    the state from ``computeAllTerms`` and the frame placement (the bounded QP reads the
    state's velocity terms only as ``S qd + g``), each previewed model at ``(q + qd j
    T, qd)`` from four Pinocchio calls on the robot's second ``Data``, and one kernel
    that reads both, builds the QP and calls DAQP's C solver
    (:func:`torquemin.kernels._numba_urdf.control_bounded_preview`): ``2 + 4 N``
    Pinocchio calls and ``N`` kernel calls a step. When the task, the box and the
    limits cannot all hold, the snapshot is taken and ``fallback`` (the numpy
    relaxation) runs. ``None`` when DAQP's C solver cannot be called."""
    binding = kernels.daqp_binding(PRIMAL_TOL)
    if binding is None:
        return None
    problem, robot = ctx.problem, ctx.robot
    consts = bounded_constants(problem, params, binding.settings)
    horizon, N = params.preview_steps * problem.dt, params.preview_samples
    now = line_now_function(ctx.trajectory, horizon, N)
    urdf = kernels.compiled_urdf()
    store, kernel = urdf.store_preview, urdf.control_bounded_preview
    n, m, line, address = ctx.n, ctx.m, ctx.line, binding.address
    state_views, views = robot.nonlinear_views, ctx.model_views
    # the previewed models, filled anew at every step
    Ms, Ss, gs, Js = np.empty((N, n, n)), np.empty((N, n, n)), np.empty((N, n)), np.empty((N, m, n))
    zero_slack = no_slack(m)

    def control(q: np.ndarray, qd: np.ndarray, t: float) -> tuple[Step, np.ndarray]:
        q = np.ascontiguousarray(q, dtype=np.float64)
        qd = np.ascontiguousarray(qd, dtype=np.float64)
        for j in range(1, N):
            Mu, C, g, J6, _, p, _ = views(q + qd * (j * horizon), qd, True)
            store(Mu, C, g, J6, p, j - 1, Ms, Ss, gs, Js)
        Mu_p, C_p, g_p, J6_p, _, p_p, _ = views(q + qd * (N * horizon), qd, True)
        Mu, nle, J6, dJ6, p, R = state_views(q, qd)
        out = np.empty(3 * n + 3 + m)
        kernel(Mu, nle, J6, dJ6, p, R, Mu_p, C_p, g_p, J6_p, p_p, q, qd, Ms, Ss, gs, Js,
               line, consts, now(t), out, address)
        step = bounded_step(out, n, zero_slack)
        if step is None:
            snap = robot.snapshot(q, qd)
            return fallback(problem, snap, t), snap.x
        return step, out[3 * n + 3:3 * n + 3 + m]

    return control
