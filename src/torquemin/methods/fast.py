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
from torquemin.core.model import Snapshot, has_limits, limits_of
from torquemin.core.problem import Problem
from torquemin.core.step import Status, Step
from torquemin.core.trajectories import BangBangLine, Line, is_plain_line
from torquemin.methods.base import ControlFunction, StepFunction
from torquemin.methods.preview import PreviewQP
from torquemin.methods.qp import EQUALITY, PRIMAL_TOL, box_status, solve_qp
from torquemin.robots.pinocchio import PinocchioRobot
from torquemin.robots.planar import PlanarArm

_STATUS = tuple(Status)


def kernel_status(code: int) -> Status:
    """The :class:`Status` of a kernel's status code; a negative code (the kernels'
    failed Cholesky of the inertia) raises :class:`numpy.linalg.LinAlgError`."""
    if code < 0:
        raise np.linalg.LinAlgError("inertia matrix not positive definite")
    return _STATUS[code]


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
    return s, ds / T, dds / (T * T)


def _contiguous(a: Any) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).copy()


class FastContext:
    """The constant arrays the compiled kernels need for one problem (contiguous
    float64 copies): the planar arm's coefficients, the line reference, the gains, the
    torque limits [N m]."""

    __slots__ = ("problem", "arm", "start", "displacement", "kp", "kd", "lower", "upper",
                 "mid", "weight_sqrt", "zeros", "ones", "n_joints", "packed_arm",
                 "packed_line", "timed_in_kernel")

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
        # the same constants packed for the whole-control-step kernels (kernels._numba)
        K, inertia, lengths, mu, gx, gy = self.arm
        self.packed_arm = np.concatenate([K.ravel(), inertia, lengths, mu, [gx, gy]])
        # a bang-bang line's timing scalars are computed inside those kernels
        self.timed_in_kernel = timed_in_kernels(problem.trajectory)
        self.packed_line = np.concatenate([self.start, self.displacement, self.kp.ravel(),
                                           self.kd.ravel(), self.mid, self.weight_sqrt,
                                           self.lower, self.upper,
                                           [problem.trajectory.duration,
                                            timing_code(problem.trajectory)]])

    def scalars(self, t: float, horizon: float) -> tuple[float, float, float, float]:
        """:func:`preview_scalars` of the problem's line."""
        return preview_scalars(self.problem.trajectory, t, horizon)


def preview_scalars(trajectory: Line, t: float,
                    horizon: float) -> tuple[float, float, float, float]:
    """``(s, ds/dt, d2s/dt2)`` at ``t`` and ``d2s/dt2`` at ``t + horizon`` [s]
    (:func:`line_scalars`)."""
    s, v, a = line_scalars(trajectory, t)
    return s, v, a, line_scalars(trajectory, t + horizon)[2]


def given_scalars(ctx: Any, horizon: float | None = None
                  ) -> Callable[[float], tuple[float, ...]]:
    """``t ->`` the timing scalars a whole-control-step kernel is passed for the line of
    ``ctx`` (a :class:`FastContext` or :class:`torquemin.methods.fast_urdf.LineContext`):
    zeros when the kernel computes them itself (``ctx.timed_in_kernel``), else
    :func:`line_scalars` at ``t`` (and ``d2s/dt2`` at ``t + horizon`` [s] when
    ``horizon`` is given)."""
    if ctx.timed_in_kernel:
        zeros = (0.0,) * (3 if horizon is None else 4)
        return lambda t: zeros
    trajectory = ctx.problem.trajectory
    if horizon is not None:
        return lambda t: preview_scalars(trajectory, t, horizon)
    return lambda t: line_scalars(trajectory, t)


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
        return Step(qdd=qdd, tau=tau, status=kernel_status(status))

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
        return Step(qdd=qdd, tau=tau, status=kernel_status(status), tau_future=tau_future)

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
        return Step(qdd=qdd, tau=tau, status=kernel_status(status), tau_future=tau_future)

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
        return Step(qdd=qdd, tau=tau, status=kernel_status(status), tau_future=tau_future)

    return step


# ------------------------------------------------------------------ whole control steps
def _control(ctx: FastContext, future: bool,
             call: Callable[[np.ndarray, np.ndarray, np.ndarray, float], None]) -> ControlFunction:
    """A :data:`ControlFunction` around one whole-control-step kernel ``call(q, qd, out,
    t)`` that writes ``(qdd, tau, tau_future, x, status)`` into ``out``."""
    n = ctx.n_joints
    size = 3 * n + 3

    def control(q: np.ndarray, qd: np.ndarray, t: float) -> tuple[Step, np.ndarray]:
        out = np.empty(size)
        call(np.ascontiguousarray(q, dtype=np.float64),
             np.ascontiguousarray(qd, dtype=np.float64), out, t)
        # positional: a named tuple is built faster so (Step's fields, in order)
        return (Step(out[:n], out[n:2 * n], kernel_status(int(out[-1])),
                     out[2 * n:3 * n] if future else None), out[3 * n:3 * n + 2])

    return control


def one_sample_control(ctx: FastContext, bounded: bool, damping: float) -> ControlFunction:
    """MTN, MTND, MTNB with the planar model in the same kernel call."""
    kernel = kernels.compiled().control_one_sample
    arm, line, given = ctx.packed_arm, ctx.packed_line, given_scalars(ctx)

    def call(q: np.ndarray, qd: np.ndarray, out: np.ndarray, t: float) -> None:
        s, v, a = given(t)
        kernel(q, qd, arm, line, out, t, s, v, a, bounded, damping)

    return _control(ctx, False, call)


def preview_control(ctx: FastContext, preview_steps: int, weight_current: float,
                    weight_future: float, damping: float) -> ControlFunction:
    """MBP and MBPD with the planar model in the same kernel call."""
    kernel = kernels.compiled().control_preview
    horizon = preview_steps * ctx.problem.dt
    wk, wp = math.sqrt(weight_current), math.sqrt(weight_future)
    arm, line, given = ctx.packed_arm, ctx.packed_line, given_scalars(ctx, horizon)

    def call(q: np.ndarray, qd: np.ndarray, out: np.ndarray, t: float) -> None:
        s, v, a, a_preview = given(t)
        kernel(q, qd, arm, line, out, t, s, v, a, a_preview, horizon, wk, wp, damping)

    return _control(ctx, True, call)


def ptr_control(ctx: FastContext, velocity_feedback: bool) -> ControlFunction:
    """Exact PTR (3 joints) with the planar model in the same kernel call."""
    kernel = kernels.compiled().control_ptr
    dt = ctx.problem.dt
    arm, line, given = ctx.packed_arm, ctx.packed_line, given_scalars(ctx)

    def call(q: np.ndarray, qd: np.ndarray, out: np.ndarray, t: float) -> None:
        s, v, a = given(t + dt)
        kernel(q, qd, arm, line, out, dt, t, s, v, a, velocity_feedback)

    return _control(ctx, True, call)


# ------------------------------------------------------------------ bounded preview
def bounded_constants(problem: Problem, params: Any, settings: np.ndarray) -> np.ndarray:
    """The bounded preview family's constants for the compiled step, packed as
    :mod:`torquemin.kernels._numba` reads them (``consts`` of ``bounded_preview_core``):
    DAQP's ``settings`` struct, the scalars, six arrays of n (torque lower and upper
    [N m], the rest anchor ``q0`` [rad], position lower and upper [rad], velocity limits
    [rad/s]) and the joints with a limit row (:func:`torquemin.methods.limits.limit_rows`'
    finite ones; none without ``joint_limits`` or on a robot without limits)."""
    p = params
    nb = kernels.compiled()
    robot = problem.robot
    N = p.preview_samples
    duration = getattr(problem.trajectory, "duration", None)
    position_lower, position_upper, velocity = limits_of(robot)
    joints = np.zeros(0)
    if p.joint_limits and has_limits(robot):
        finite = (np.isfinite(position_lower) | np.isfinite(position_upper)
                  | np.isfinite(velocity))
        joints = np.flatnonzero(finite).astype(float)
    head = np.zeros(nb.BC_SCALARS)
    head[:settings.size] = settings
    for index, value in ((nb.BC_HORIZON, p.preview_steps * problem.dt),
                         (nb.BC_WK, p.weight_current), (nb.BC_WF, p.weight_future / N),
                         (nb.BC_DAMPING, p.damping), (nb.BC_NSD, p.null_space_damping),
                         (nb.BC_BOUND_PREVIEW, 1.0 if p.bound_preview else 0.0),
                         (nb.BC_TERMINAL, p.terminal_rest_weight),
                         (nb.BC_REST, p.rest_weight * p.weight_current),
                         (nb.BC_REST_DAMPING, p.rest_damping),
                         (nb.BC_REST_STIFFNESS, p.rest_stiffness),
                         (nb.BC_DURATION, math.inf if duration is None else float(duration)),
                         (nb.BC_DT, problem.dt), (nb.BC_DECELERATION, p.max_deceleration),
                         (nb.BC_VELOCITY_FRACTION, p.velocity_fraction),
                         (nb.BC_POSITION_MARGIN, p.position_margin),
                         (nb.BC_JOINTS, float(joints.size)), (nb.BC_SAMPLES, float(N)),
                         (nb.BC_LINE_TIMING, timing_code(problem.trajectory))):
        head[index] = value
    return np.concatenate([head, _contiguous(robot.torque_lower),
                           _contiguous(robot.torque_upper), _contiguous(robot.q0),
                           position_lower, position_upper, velocity, joints])


def bounded_step(out: np.ndarray, n: int, no_slack: np.ndarray) -> Step | None:
    """The kernel's ``out`` as a :class:`Step` (``None``: the kernel fell back);
    ``no_slack`` the (read-only) zero task slack of a step whose task held."""
    code = int(out[3 * n + 2])
    if code < 0:
        return None
    return Step(out[:n], out[n:2 * n], _STATUS[code], out[2 * n:3 * n], no_slack)


def no_slack(m: int) -> np.ndarray:
    """A read-only zero task slack of length ``m`` [m/s^2], shared by the steps whose
    task held."""
    zeros = np.zeros(m)
    zeros.setflags(write=False)
    return zeros


def timed_in_kernels(trajectory: Any) -> bool:
    """Whether the kernels compute ``trajectory``'s timing scalars themselves
    (:func:`torquemin.kernels._numba.bang_bang_scalars`): a plain
    :class:`~torquemin.core.trajectories.BangBangLine` (its own ``timing``)."""
    return type(trajectory) is BangBangLine and is_plain_line(trajectory)


def timing_code(trajectory: Any) -> float:
    """How a packed line tells the kernels its timing: ``LINE_BANG_BANG`` where they
    compute it (:func:`timed_in_kernels`), else ``LINE_GIVEN`` (the scalars passed)."""
    nb = kernels.compiled()
    return nb.LINE_BANG_BANG if timed_in_kernels(trajectory) else nb.LINE_GIVEN


def line_now_function(trajectory: Line, horizon: float,
                      samples: int) -> Callable[[float], np.ndarray]:
    """``t -> (t, s, ds/dt, d2s/dt2 at t, d2s/dt2 at t + j T for j = 1 .. N)`` for the
    bounded kernels (one array, filled anew at every call); for a bang-bang line only
    ``(t,)`` (the kernel computes the rest), in an array reused at every call."""
    if timed_in_kernels(trajectory):
        buffer = np.empty(1)

        def time_only(t: float) -> np.ndarray:
            buffer[0] = t
            return buffer

        return time_only

    def now(t: float) -> np.ndarray:
        out = np.empty(4 + samples)
        out[0] = t
        out[1], out[2], out[3] = line_scalars(trajectory, t)
        for j in range(1, samples + 1):
            out[3 + j] = line_scalars(trajectory, t + j * horizon)[2]
        return out

    return now


def bounded_preview_step(ctx: FastContext, params: Any,
                         fallback: StepFunction) -> StepFunction | None:
    """MBPB, MBPBD and MBPBR on the planar arm following a line, every option: the
    previewed models, the QP and DAQP's solve in one kernel call
    (:func:`torquemin.kernels._numba.planar_bounded_preview`). When the task and the
    box (or the joint limits) cannot all hold, ``fallback`` (the numpy relaxation)
    runs. ``None`` when DAQP's C solver cannot be called from the kernels."""
    binding = kernels.daqp_binding(PRIMAL_TOL)
    if binding is None:
        return None
    consts = bounded_constants(ctx.problem, params, binding.settings)
    now = line_now_function(ctx.problem.trajectory, params.preview_steps * ctx.problem.dt,
                    params.preview_samples)
    kernel = kernels.compiled().planar_bounded_preview
    arm, line, address, n = ctx.packed_arm, ctx.packed_line, binding.address, ctx.n_joints
    zero_slack = no_slack(2)

    def step(problem: Problem, snap: Snapshot, t: float) -> Step:
        out = np.empty(3 * n + 3)
        kernel(snap.q, snap.qd, snap.M, snap.S, snap.g, snap.J, snap.h, snap.x, arm, line,
               consts, now(t), out, address)
        return bounded_step(out, n, zero_slack) or fallback(problem, snap, t)

    return step


def bounded_preview_control(ctx: FastContext, params: Any,
                            fallback: StepFunction) -> ControlFunction | None:
    """:func:`bounded_preview_step` with the planar model in the same kernel call
    (:func:`torquemin.kernels._numba.control_bounded_preview`); on a fallback the
    snapshot is taken and ``fallback`` runs."""
    binding = kernels.daqp_binding(PRIMAL_TOL)
    if binding is None:
        return None
    consts = bounded_constants(ctx.problem, params, binding.settings)
    now = line_now_function(ctx.problem.trajectory, params.preview_steps * ctx.problem.dt,
                    params.preview_samples)
    kernel = kernels.compiled().control_bounded_preview
    problem, robot = ctx.problem, ctx.problem.robot
    arm, line, address, n = ctx.packed_arm, ctx.packed_line, binding.address, ctx.n_joints
    zero_slack = no_slack(2)

    def control(q: np.ndarray, qd: np.ndarray, t: float) -> tuple[Step, np.ndarray]:
        q = np.ascontiguousarray(q, dtype=np.float64)
        qd = np.ascontiguousarray(qd, dtype=np.float64)
        out = np.empty(3 * n + 3)
        kernel(q, qd, arm, line, consts, now(t), out, address)
        step = bounded_step(out, n, zero_slack)
        if step is None:
            snap = robot.snapshot(q, qd)
            return fallback(problem, snap, t), snap.x
        return step, out[3 * n:3 * n + 2]

    return control


def _subtracting_task(robot: Any) -> bool:
    """Whether ``robot``'s task error is ``x_desired - x`` with ``x`` the task's (m,)
    value (the planar arm; a Pinocchio robot's ``planar`` and ``position`` tasks)."""
    return isinstance(robot, PlanarArm) or (isinstance(robot, PinocchioRobot)
                                            and robot.task != "pose")


def bounded_preview_step_any_robot(problem: Problem, params: Any,
                                   fallback: StepFunction) -> StepFunction | None:
    """MBPB, MBPBD and MBPBR on any robot: the previewed models from ``robot.snapshot``
    in Python, the QP and DAQP's solve in one kernel call; the task rows computed in
    the kernel for a plain line and a task error ``x_d - x``
    (:func:`torquemin.kernels._numba.line_bounded_preview`), else from the problem in
    Python (:func:`torquemin.kernels._numba.bounded_preview_core`). ``fallback`` when
    stage 1 does not apply. ``None`` when DAQP's C solver cannot be called."""
    binding = kernels.daqp_binding(PRIMAL_TOL)
    if binding is None:
        return None
    consts = bounded_constants(problem, params, binding.settings)
    horizon, N = params.preview_steps * problem.dt, params.preview_samples
    nb = kernels.compiled()
    address = binding.address
    robot, trajectory = problem.robot, problem.trajectory
    n, m = robot.n_joints, robot.task_dim
    zero_slack = no_slack(m)
    f = np.ascontiguousarray
    # the previewed models: filled anew at every step (the kernel copies them)
    Ms, Ss = np.empty((N, n, n)), np.empty((N, n, n))
    gs, Js, xdd = np.empty((N, n)), np.empty((N, m, n)), np.empty((N, m))

    def previews(snap: Snapshot) -> None:
        for j in range(1, N + 1):
            p = robot.snapshot(snap.q + snap.qd * (j * horizon), snap.qd)
            Ms[j - 1], Ss[j - 1], gs[j - 1], Js[j - 1] = p.M, p.S, p.g, p.J

    if is_plain_line(trajectory) and _subtracting_task(robot) and m == len(trajectory.start):
        line = np.concatenate([_contiguous(trajectory.start),
                               _contiguous(trajectory.displacement),
                               _contiguous(problem.kp).ravel(), _contiguous(problem.kd).ravel()])
        now = line_now_function(trajectory, horizon, N)
        kernel = nb.line_bounded_preview

        def step(problem: Problem, snap: Snapshot, t: float) -> Step:
            previews(snap)
            out = np.empty(3 * n + 3)
            # the snapshot's arrays as they are (float64; numba takes any layout)
            kernel(snap.q, snap.qd, snap.M, snap.S, snap.g, snap.J, snap.h, snap.x, Ms, Ss,
                   gs, Js, line, consts, now(t), out, address)
            return bounded_step(out, n, zero_slack) or fallback(problem, snap, t)

        return step

    core = nb.bounded_preview_core

    def general_step(problem: Problem, snap: Snapshot, t: float) -> Step:
        previews(snap)
        for j in range(1, N + 1):
            xdd[j - 1] = problem.reference(t + j * horizon)[2]
        b0 = problem.task_acceleration(snap, t) - snap.h
        out = np.empty(3 * n + 3)
        core(f(snap.q, dtype=np.float64), f(snap.qd, dtype=np.float64),
             f(snap.M, dtype=np.float64), f(snap.S, dtype=np.float64),
             f(snap.g, dtype=np.float64), f(snap.J, dtype=np.float64),
             f(b0, dtype=np.float64), Ms, Ss, gs, Js, xdd, t, consts, address, out)
        return bounded_step(out, n, zero_slack) or fallback(problem, snap, t)

    return general_step
