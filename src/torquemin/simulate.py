"""The control loop: one method step per sample, then the plant advances the state."""

from __future__ import annotations

import math
import time

import numpy as np

from torquemin._threads import run_threads
from torquemin._version import __version__
from torquemin.errors import MethodError, NumericalBreakdown, UserInputError
from torquemin.methods.base import Method
from torquemin.core.step import Status, Step
from torquemin.plants.base import EulerPlant, Plant
from torquemin.core.problem import Problem
from torquemin.core.model import limits_of
from torquemin.core.result import LIMITS, Result
from torquemin.core.trajectories import desired_positions


#: Most samples one simulation may have (its arrays are allocated up front).
MAX_SAMPLES = 10**7


def sample_count(duration: float, dt: float) -> int:
    """Samples ``t_k = k dt`` from 0 up to the first at or after ``duration`` [s]."""
    return int(math.ceil(duration / dt - 1e-9)) + 1


def _check_step(step: object, n: int, method: Method) -> None:
    """A method's first step, checked once: a :class:`Step` whose ``qdd`` and ``tau``
    are float vectors of the robot's ``n`` joints (else one line, not numpy's broadcast
    of a wrong length into the records)."""
    if not isinstance(step, Step):
        raise MethodError(f"{method.name!r} returned {type(step).__name__}, not a "
                          "torquemin Step", field="method")
    for name in ("qdd", "tau"):
        value = getattr(step, name)
        if (not isinstance(value, np.ndarray) or value.shape != (n,)
                or value.dtype.kind != "f"):
            shape = getattr(value, "shape", type(value).__name__)
            raise MethodError(f"{method.name!r} returned Step.{name} of shape {shape}; "
                              f"the robot has {n} joints: a float array of shape ({n},)",
                              field="method")


def simulate(problem: Problem, method: Method, *, hold: float = 0.0,
             plant: Plant | None = None, q0: np.ndarray | None = None,
             meta: dict | None = None) -> Result:
    """Run ``method`` on ``problem`` from rest at ``q0`` (default the robot's) over the
    trajectory's duration plus ``hold`` seconds at the final point.

    The loop (spec): at ``t_k`` take the model at ``(q_k, qd_k)``, let the method choose
    ``qdd_k, tau_k``, then let the plant (default: Euler, report eq. 9) produce the next
    state. An independent plant (``plant.independent``, e.g. MuJoCo) applies the
    method's torque; then the result also holds the joint acceleration the plant
    realised over each step, ``(qd_{k+1} - qd_k) / dt`` (``result.qdd_realised``).
    A numerical breakdown (a singular system or a non-finite value) ends the run
    early; the steps so far are kept and ``result.error`` says where it happened.
    """
    if not isinstance(problem, Problem):
        raise UserInputError(f"must be a torquemin Problem, got {type(problem).__name__}",
                             field="problem")
    if not isinstance(method, Method):
        raise UserInputError(f"must be a torquemin Method (see make_method), got "
                             f"{type(method).__name__}", field="method")
    if (isinstance(hold, bool) or not isinstance(hold, (int, float))
            or not math.isfinite(hold) or hold < 0):
        raise UserInputError(f"must be a number >= 0 [s], got {hold!r}", field="hold")
    robot = problem.robot
    plant = plant or EulerPlant()
    dt = problem.dt
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise UserInputError(f"must be a number > 0 [s], got {dt!r}", field="dt")
    N = sample_count(problem.trajectory.duration + hold, dt)
    if N > MAX_SAMPLES:
        raise UserInputError(f"the run would have {N:.3g} samples ((duration + hold) / dt); "
                             f"at most {MAX_SAMPLES:.0e}: raise dt or shorten the motion",
                             field="dt")
    n, m = robot.n_joints, robot.task_dim
    q = np.array(robot.q0 if q0 is None else q0, dtype=float)
    qd = np.zeros(n)
    plant.reset(q, qd)
    tau_future = np.zeros((N, n)) if method.has_future_torque else None
    qdd_realised = np.zeros((N, n)) if getattr(plant, "independent", False) else None
    task_slack = np.zeros((N, m)) if getattr(method, "has_task_slack", False) else None
    # the whole reference at once (the same numbers as problem.reference(t)[0], which
    # step by step costs 3-4 us of Python, more than a compiled control step); the
    # task's value as the trajectory gives it (12 numbers for a pose)
    times = np.arange(N) * dt
    if type(problem).reference is Problem.reference:
        xd_series = desired_positions(problem.trajectory, times)
    else:  # a Problem of the user's own
        xd_series = np.array([problem.reference(float(t))[0] for t in times])
    x_series = np.zeros(xd_series.shape)
    ones = np.ones(n)
    q_rec, qd_rec, qdd_rec, tau_rec = (np.zeros((N, n)) for _ in range(4))
    tracking = np.zeros(N)
    status = np.zeros(N, dtype=np.int8)
    step_ns = np.zeros(N, dtype=np.int64)
    model_ns = np.zeros(N, dtype=np.int64)
    error = None
    done = 0
    clock = time.perf_counter_ns
    # The model and the step in one compiled call where the method has one for this
    # problem (the same step; the snapshot's time is then inside the step's).
    control = method.control_function(problem)
    # numpy's warnings (overflow, invalid, division by zero) are errors inside the loop:
    # a breakdown with its one line, never printed (underflow stays silent, as numpy's
    # default). One errstate for the whole loop: entering one per step costs more than
    # a compiled step.
    # BLAS on RUN_LIMITS threads whatever the import order (torquemin._threads: the
    # number of threads changes the runs of the 7-joint robots in their 4th digit).
    with np.errstate(all="raise", under="ignore"), run_threads():
        for k in range(N):
            t = k * dt
            try:
                if control is not None:
                    start = clock()
                    step, x = control(q, qd, t)
                    step_ns[k] = clock() - start
                else:
                    start = clock()
                    snap = robot.snapshot(q, qd)
                    middle = clock()
                    step = method.step(problem, snap, t)
                    step_ns[k] = clock() - middle
                    model_ns[k] = middle - start
                    x = snap.x
                if k == 0:
                    _check_step(step, n, method)
                # one sum per array (as dot products with ones: a fifth of sum()'s
                # time): an inf or a nan makes it non-finite, and inf - inf or a sum
                # past 1.8e308 raises inside the errstate (a breakdown too, where
                # isfinite().all() let such a step through to the plant)
                if not math.isfinite(step.qdd.dot(ones) + step.tau.dot(ones)):
                    raise NumericalBreakdown("non-finite joint acceleration or torque")
            except (np.linalg.LinAlgError, NumericalBreakdown, FloatingPointError,
                    ZeroDivisionError, OverflowError) as exc:
                error = f"numerical breakdown at t = {t:.4f} s (step {k} of {N}): {exc}"
                break
            q_rec[k], qd_rec[k], qdd_rec[k], tau_rec[k] = q, qd, step.qdd, step.tau
            if tau_future is not None:
                tau_future[k] = step.tau_future
            if task_slack is not None and step.task_slack is not None:
                task_slack[k] = step.task_slack
            x_series[k] = x
            e = robot.task_error(xd_series[k], x)
            tracking[k] = math.sqrt(e.dot(e))  # np.linalg.norm's own arithmetic, 1-D
            status[k] = int(step.status)
            done = k + 1
            try:
                q_next, qd_next = plant.advance(q, qd, step, dt)
                if qdd_realised is not None:
                    qdd_realised[k] = (qd_next - qd) / dt
            except (FloatingPointError, ZeroDivisionError, OverflowError) as exc:
                error = (f"numerical breakdown at t = {t:.4f} s (step {k} of {N}) advancing "
                         f"the state: {exc}")
                break
            q, qd = q_next, qd_next
    info = {
        "method": method.name,
        "params": method.describe_params(),
        "dt": dt,
        "robot": getattr(robot, "name", type(robot).__name__),
        "plant": plant.name,
        "hold": hold,
        "duration": problem.trajectory.duration,
        "version": __version__,
        "error": error,
        "status_labels": {int(s): s.label for s in Status},
        # the model evaluated inside the step's compiled call: step_time_ns is the
        # whole control step, the snapshot's own time is not separable
        "model_in_step": control is not None,
    }
    info.update(meta or {})
    cut = slice(0, done)
    return Result(
        t=times[cut],
        q=q_rec[cut], qd=qd_rec[cut], qdd=qdd_rec[cut], tau=tau_rec[cut],
        tau_future=None if tau_future is None else tau_future[cut],
        qdd_realised=None if qdd_realised is None else qdd_realised[cut],
        x=x_series[cut], x_desired=xd_series[cut], tracking_error=tracking[cut],
        status=status[cut], step_time_ns=step_ns[cut],
        model_time_ns=None if control is not None else model_ns[cut],
        torque_lower=np.asarray(robot.torque_lower, float),
        torque_upper=np.asarray(robot.torque_upper, float),
        meta=info,
        task_slack=None if task_slack is None else task_slack[cut],
        **dict(zip(LIMITS, limits_of(robot))),
    )
