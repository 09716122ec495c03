"""The methods' fast paths: one compiled kernel call per step (see
:mod:`torquemin.kernels` for when they apply). Each function returns the same
:class:`Step` as the method's numpy reference code, which the tests compare it with."""

from __future__ import annotations

import math

import numpy as np

from torquemin import kernels
from torquemin.kernels import FastContext, line_scalars
from torquemin.methods.base import Method, Status, Step
from torquemin.robots.base import Snapshot

_STATUS = tuple(Status)


def _status(code: int) -> Status:
    if code < 0:
        raise np.linalg.LinAlgError("inertia matrix not positive definite")
    return _STATUS[code]


def context(owner: Method, problem) -> FastContext | None:
    """The fast-path context on ``problem``, or ``None`` (reference); cached on
    ``owner`` (a method instance, or a function)."""
    cache = owner.__dict__.get("_kernel_cache")
    if cache is None:
        cache = owner.__dict__["_kernel_cache"] = {}
    return kernels.fast_context(cache, problem)


def one_sample_step(ctx: FastContext, snap: Snapshot, t: float, bounded: bool,
                    damping: float) -> Step:
    """MTN (``bounded=False, damping=0``), MTND (``damping > 0`` [1/s]) and MTNB
    (``bounded=True``)."""
    s, v, a = line_scalars(ctx.problem.trajectory, t)
    mid, weight_sqrt = (ctx.mid, ctx.weight_sqrt) if bounded else (ctx.zeros, ctx.ones)
    qdd, tau, status = kernels.compiled().one_sample(
        snap.M, snap.S, snap.g, snap.qd, snap.J, snap.h, snap.x, ctx.start,
        ctx.displacement, s, v, a, ctx.kp, ctx.kd, mid, weight_sqrt, damping)
    return Step(qdd=qdd, tau=tau, status=_status(status))


def preview_step(ctx: FastContext, snap: Snapshot, t: float, preview_steps: int,
                 weight_current: float, weight_future: float, damping: float) -> Step:
    """MBP and MBPD, the previewed model computed inside the kernel."""
    trajectory = ctx.problem.trajectory
    horizon = preview_steps * ctx.problem.dt
    s, v, a = line_scalars(trajectory, t)
    a_preview = line_scalars(trajectory, t + horizon)[2]
    K, inertia, lengths, mu, gx, gy = ctx.arm
    qdd, tau, tau_future, status = kernels.compiled().planar_preview(
        snap.q, snap.qd, snap.M, snap.S, snap.g, snap.J, snap.h, snap.x, K, inertia,
        lengths, mu, gx, gy, ctx.start, ctx.displacement, s, v, a, a_preview, ctx.kp,
        ctx.kd, horizon, math.sqrt(weight_current), math.sqrt(weight_future), damping)
    return Step(qdd=qdd, tau=tau, status=_status(status), tau_future=tau_future)


def preview_problem(ctx: FastContext, snap: Snapshot, t: float, preview_steps: int,
                    weight_current: float, weight_future: float, damping: float):
    """:func:`torquemin.methods.mbp.preview_qp` built by one kernel call."""
    from torquemin.methods.mbp import PreviewQP

    trajectory = ctx.problem.trajectory
    horizon = preview_steps * ctx.problem.dt
    s, v, a = line_scalars(trajectory, t)
    a_preview = line_scalars(trajectory, t + horizon)[2]
    K, inertia, lengths, mu, gx, gy = ctx.arm
    F, e, A, b, q_plus, Mp, Sp, gp, Jp, hp, xp = kernels.compiled().planar_preview_qp(
        snap.q, snap.qd, snap.M, snap.S, snap.g, snap.J, snap.h, snap.x, K, inertia,
        lengths, mu, gx, gy, ctx.start, ctx.displacement, s, v, a, a_preview, ctx.kp,
        ctx.kd, horizon, math.sqrt(weight_current), math.sqrt(weight_future), damping)
    plus = Snapshot(q=q_plus, qd=snap.qd, M=Mp, S=Sp, g=gp, J=Jp, h=hp, x=xp)
    return PreviewQP(F=F, e=e, A=A, b=b, preview=plus, horizon=horizon)


def bounded_preview_step(method, problem, snap: Snapshot, t: float) -> Step | None:
    """MBPB and MBPBD with one previewed sample, no null-space damping and no terminal
    rest penalty on the fast path: the QP set up by one kernel, DAQP, the step; ``None``
    (the method's own code runs) elsewhere and when the box and the task cannot both
    hold (stage 2)."""
    p = method.params
    if p.preview_samples != 1 or p.null_space_damping or p.terminal_rest_weight:
        return None
    ctx = context(method, problem)
    if ctx is None:
        return None
    from torquemin.methods import mbpb
    from torquemin.methods.qp_solver import EQUALITY, solve_qp

    trajectory = problem.trajectory
    horizon = p.preview_steps * problem.dt
    s, v, a = line_scalars(trajectory, t)
    a_preview = line_scalars(trajectory, t + horizon)[2]
    K, inertia, lengths, mu, gx, gy = ctx.arm
    H, f, C, lower, upper, Mp, Sp, gp = kernels.compiled().planar_bounded_preview_qp(
        snap.q, snap.qd, snap.M, snap.S, snap.g, snap.J, snap.h, snap.x, K, inertia,
        lengths, mu, gx, gy, ctx.start, ctx.displacement, s, v, a, a_preview, ctx.kp,
        ctx.kd, horizon, math.sqrt(p.weight_current), math.sqrt(p.weight_future),
        p.damping, ctx.lower, ctx.upper, p.bound_preview)
    m = snap.J.shape[0]
    sense = np.zeros(lower.size, dtype=np.intc)
    sense[:2 * m] = EQUALITY
    sol = solve_qp(H, f, C, lower, upper, sense)
    if not sol.optimal:
        return None
    n = snap.q.size
    qdd = sol.z[:n]
    tau_future = Mp @ sol.z[n:2 * n] + Sp @ (snap.qd + horizon * qdd) + gp
    return Step(qdd=qdd, tau=snap.M @ qdd + snap.n,
                status=mbpb.box_status(sol.multipliers, 2 * m),
                tau_future=tau_future, task_slack=np.zeros(m))


def preview_step_any_robot(problem, snap: Snapshot, t: float, preview_steps: int,
                           weight_current: float, weight_future: float,
                           damping: float) -> Step:
    """MBP and MBPD on any robot: the previewed model from ``robot.snapshot`` and the
    task rows in Python, the solve in one kernel."""
    horizon = preview_steps * problem.dt
    plus = problem.robot.snapshot(snap.q + snap.qd * horizon, snap.qd)
    b = np.concatenate([problem.task_acceleration(snap, t) - snap.h,
                        problem.reference(t + horizon)[2]
                        - (plus.J - snap.J) @ snap.qd / horizon])
    f = lambda a: np.asarray(a, dtype=np.float64)  # noqa: E731
    qdd, tau, tau_future, status = kernels.compiled().preview_solve(
        f(snap.M), f(snap.S), f(snap.g), f(snap.J), f(snap.qd), f(plus.M), f(plus.S),
        f(plus.g), f(plus.J), b, horizon, math.sqrt(weight_current),
        math.sqrt(weight_future), damping)
    return Step(qdd=qdd, tau=tau, status=_status(status), tau_future=tau_future)


def ptr_step(ctx: FastContext, snap: Snapshot, t: float, velocity_feedback: bool) -> Step:
    """Exact PTR on a 3-joint planar arm (``n - m = 1``)."""
    dt = ctx.problem.dt
    s, v, a = line_scalars(ctx.problem.trajectory, t + dt)
    K, inertia, lengths, mu, gx, gy = ctx.arm
    qdd, tau, tau_future, status = kernels.compiled().planar_ptr(
        snap.q, snap.qd, snap.M, snap.S, snap.g, K, inertia, lengths, mu, gx, gy, dt,
        ctx.start, ctx.displacement, s, v, a, ctx.kp, velocity_feedback, ctx.lower,
        ctx.upper)
    return Step(qdd=qdd, tau=tau, status=_status(status), tau_future=tau_future)
