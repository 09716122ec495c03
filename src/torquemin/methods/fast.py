"""The methods' compiled paths: one numba kernel call per step.

A method's :meth:`~torquemin.methods.base.Method.compiled_step` asks
:func:`planar_line_context` whether its problem is one the planar kernels cover (a
:class:`~torquemin.robots.PlanarArm` following a plain straight
:class:`~torquemin.core.trajectories.Line`) and, if so, returns one of the step
functions built here around that context. Each returns the same :class:`Step` as the
method's numpy reference step, which the tests compare it with (to 1e-9).
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from torquemin import kernels
from torquemin.core.model import Snapshot
from torquemin.core.problem import Problem
from torquemin.core.step import Status, Step
from torquemin.core.trajectories import Line
from torquemin.methods.base import StepFunction
from torquemin.methods.preview import PreviewQP
from torquemin.methods.qp import EQUALITY, box_status, solve_qp
from torquemin.robots.planar import PlanarArm

_STATUS = tuple(Status)


def _status(code: int) -> Status:
    if code < 0:
        raise np.linalg.LinAlgError("inertia matrix not positive definite")
    return _STATUS[code]


def is_plain_line(trajectory: Any) -> bool:
    """Whether ``trajectory`` is a straight :class:`~torquemin.core.trajectories.Line`
    whose ``sample`` is the base one (the kernels' reference arithmetic)."""
    return isinstance(trajectory, Line) and type(trajectory).sample is Line.sample


def line_scalars(trajectory: Line, t: float) -> tuple[float, float, float]:
    """For a plain line (:func:`is_plain_line`): ``(s, ds/dt, d2s/dt2)`` at ``t`` [s],
    so that ``x_d = start + d s``, ``xd_d = d ds/dt``, ``xdd_d = d d2s/dt2`` (the same
    arithmetic as ``sample``)."""
    T = trajectory.duration
    if t < 0.0:  # the same branches as Line.sample (tests compare the two)
        return 0.0, 0.0, 0.0
    if t >= T:
        return 1.0, 0.0, 0.0
    s, ds, dds = trajectory.timing(t / T)
    return s, ds / T, dds / T**2


def _contiguous(a: Any) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).copy()


class FastContext:
    """The constant arrays the compiled kernels need for one problem (contiguous
    float64 copies): the planar arm's coefficients, the line reference, the gains, the
    torque limits [N m]."""

    __slots__ = ("problem", "arm", "start", "displacement", "kp", "kd", "lower", "upper",
                 "mid", "weight_sqrt", "zeros", "ones", "n_joints")

    def __init__(self, problem: Problem) -> None:
        robot = problem.robot
        assert isinstance(robot, PlanarArm) and is_plain_line(problem.trajectory)
        self.problem = problem
        self.arm = robot.kernel_coefficients()
        self.start = _contiguous(problem.trajectory.start)
        self.displacement = _contiguous(problem.trajectory.displacement)
        self.kp, self.kd = _contiguous(problem.kp), _contiguous(problem.kd)
        self.lower, self.upper = _contiguous(robot.torque_lower), _contiguous(robot.torque_upper)
        self.mid = 0.5 * (self.upper + self.lower)
        self.weight_sqrt = 1.0 / (self.upper - self.lower)
        self.n_joints = robot.n_joints
        self.zeros, self.ones = np.zeros(self.n_joints), np.ones(self.n_joints)

    def scalars(self, t: float, horizon: float) -> tuple[float, float, float, float]:
        """``(s, ds/dt, d2s/dt2)`` at ``t`` and ``d2s/dt2`` at ``t + horizon`` [s]."""
        trajectory = self.problem.trajectory
        s, v, a = line_scalars(trajectory, t)
        return s, v, a, line_scalars(trajectory, t + horizon)[2]


def planar_line_context(problem: Problem) -> FastContext | None:
    """The :class:`FastContext` of ``problem`` when the planar kernels cover it (numba
    enabled, a planar arm, a plain line), else ``None``."""
    if not kernels.enabled():
        return None
    if isinstance(problem.robot, PlanarArm) and is_plain_line(problem.trajectory):
        return FastContext(problem)
    return None


# ------------------------------------------------------------------ one sample
def one_sample_step(ctx: FastContext, bounded: bool, damping: float) -> StepFunction:
    """MTN (``bounded=False, damping=0``), MTND (``damping > 0`` [1/s]) and MTNB
    (``bounded=True``)."""
    mid, weight_sqrt = (ctx.mid, ctx.weight_sqrt) if bounded else (ctx.zeros, ctx.ones)
    kernel = kernels.compiled().one_sample

    def step(problem: Problem, snap: Snapshot, t: float) -> Step:
        s, v, a = line_scalars(ctx.problem.trajectory, t)
        qdd, tau, status = kernel(snap.M, snap.S, snap.g, snap.qd, snap.J, snap.h, snap.x,
                                  ctx.start, ctx.displacement, s, v, a, ctx.kp, ctx.kd, mid,
                                  weight_sqrt, damping)
        return Step(qdd=qdd, tau=tau, status=_status(status))

    return step


# ------------------------------------------------------------------ preview (MBP)
def preview_step(ctx: FastContext, preview_steps: int, weight_current: float,
                 weight_future: float, damping: float) -> StepFunction:
    """MBP and MBPD, the previewed model computed inside the kernel."""
    horizon = preview_steps * ctx.problem.dt
    K, inertia, lengths, mu, gx, gy = ctx.arm
    wk, wp = math.sqrt(weight_current), math.sqrt(weight_future)
    kernel = kernels.compiled().planar_preview

    def step(problem: Problem, snap: Snapshot, t: float) -> Step:
        s, v, a, a_preview = ctx.scalars(t, horizon)
        qdd, tau, tau_future, status = kernel(
            snap.q, snap.qd, snap.M, snap.S, snap.g, snap.J, snap.h, snap.x, K, inertia,
            lengths, mu, gx, gy, ctx.start, ctx.displacement, s, v, a, a_preview, ctx.kp,
            ctx.kd, horizon, wk, wp, damping)
        return Step(qdd=qdd, tau=tau, status=_status(status), tau_future=tau_future)

    return step


def preview_problem_builder(ctx: FastContext) -> Callable[..., PreviewQP]:
    """A compiled :func:`torquemin.methods.preview.preview_qp` for ``ctx``'s problem:
    the same arguments, the problem built by one kernel call."""
    K, inertia, lengths, mu, gx, gy = ctx.arm
    kernel = kernels.compiled().planar_preview_qp

    def build(problem: Problem, snap: Snapshot, t: float, preview_steps: int,
              weight_current: float, weight_future: float, damping: float) -> PreviewQP:
        horizon = preview_steps * problem.dt
        s, v, a, a_preview = ctx.scalars(t, horizon)
        F, e, A, b, q_plus, Mp, Sp, gp, Jp, hp, xp = kernel(
            snap.q, snap.qd, snap.M, snap.S, snap.g, snap.J, snap.h, snap.x, K, inertia,
            lengths, mu, gx, gy, ctx.start, ctx.displacement, s, v, a, a_preview, ctx.kp,
            ctx.kd, horizon, math.sqrt(weight_current), math.sqrt(weight_future), damping)
        plus = Snapshot(q=q_plus, qd=snap.qd, M=Mp, S=Sp, g=gp, J=Jp, h=hp, x=xp)
        return PreviewQP(F=F, e=e, A=A, b=b, preview=plus, horizon=horizon)

    return build


def bounded_preview_step(ctx: FastContext, params: Any,
                         fallback: StepFunction) -> StepFunction:
    """MBPB and MBPBD with one previewed sample, no null-space damping and no terminal
    rest penalty: the QP set up by one kernel, DAQP, the step. When the box and the
    task cannot both hold (the relaxed stage 2), ``fallback`` runs instead."""
    p = params
    horizon = p.preview_steps * ctx.problem.dt
    K, inertia, lengths, mu, gx, gy = ctx.arm
    wk, wp = math.sqrt(p.weight_current), math.sqrt(p.weight_future)
    kernel = kernels.compiled().planar_bounded_preview_qp

    def step(problem: Problem, snap: Snapshot, t: float) -> Step:
        s, v, a, a_preview = ctx.scalars(t, horizon)
        H, f, C, lower, upper, Mp, Sp, gp = kernel(
            snap.q, snap.qd, snap.M, snap.S, snap.g, snap.J, snap.h, snap.x, K, inertia,
            lengths, mu, gx, gy, ctx.start, ctx.displacement, s, v, a, a_preview, ctx.kp,
            ctx.kd, horizon, wk, wp, p.damping, ctx.lower, ctx.upper, p.bound_preview)
        m = snap.J.shape[0]
        sense = np.zeros(lower.size, dtype=np.intc)
        sense[:2 * m] = EQUALITY
        sol = solve_qp(H, f, C, lower, upper, sense)
        if not sol.optimal:
            return fallback(problem, snap, t)
        n = snap.q.size
        qdd = sol.z[:n]
        tau_future = Mp @ sol.z[n:2 * n] + Sp @ (snap.qd + horizon * qdd) + gp
        return Step(qdd=qdd, tau=snap.M @ qdd + snap.n,
                    status=box_status(sol.multipliers, 2 * m),
                    tau_future=tau_future, task_slack=np.zeros(m))

    return step


def preview_step_any_robot(preview_steps: int, weight_current: float, weight_future: float,
                           damping: float) -> StepFunction:
    """MBP and MBPD on any robot: the previewed model from ``robot.snapshot`` and the
    task rows in Python, the solve in one kernel."""
    kernel = kernels.compiled().preview_solve
    wk, wp = math.sqrt(weight_current), math.sqrt(weight_future)

    def step(problem: Problem, snap: Snapshot, t: float) -> Step:
        horizon = preview_steps * problem.dt
        plus = problem.robot.snapshot(snap.q + snap.qd * horizon, snap.qd)
        b = np.concatenate([problem.task_acceleration(snap, t) - snap.h,
                            problem.reference(t + horizon)[2]
                            - (plus.J - snap.J) @ snap.qd / horizon])
        f = lambda a: np.asarray(a, dtype=np.float64)  # noqa: E731
        qdd, tau, tau_future, status = kernel(
            f(snap.M), f(snap.S), f(snap.g), f(snap.J), f(snap.qd), f(plus.M), f(plus.S),
            f(plus.g), f(plus.J), b, horizon, wk, wp, damping)
        return Step(qdd=qdd, tau=tau, status=_status(status), tau_future=tau_future)

    return step


# ------------------------------------------------------------------ PTR
def ptr_step(ctx: FastContext, velocity_feedback: bool) -> StepFunction:
    """Exact PTR on a 3-joint planar arm (``n - m = 1``)."""
    dt = ctx.problem.dt
    K, inertia, lengths, mu, gx, gy = ctx.arm
    kernel = kernels.compiled().planar_ptr

    def step(problem: Problem, snap: Snapshot, t: float) -> Step:
        s, v, a = line_scalars(ctx.problem.trajectory, t + dt)
        qdd, tau, tau_future, status = kernel(
            snap.q, snap.qd, snap.M, snap.S, snap.g, K, inertia, lengths, mu, gx, gy, dt,
            ctx.start, ctx.displacement, s, v, a, ctx.kp, velocity_feedback, ctx.lower,
            ctx.upper)
        return Step(qdd=qdd, tau=tau, status=_status(status), tau_future=tau_future)

    return step
