"""Compiled paths of the methods on URDF robots (Pinocchio), beside
:mod:`torquemin.methods.fast` (the planar arm's).

The exact PTR for ``n - m > 1`` (:func:`ptr_step`): the robot gives the model at the
next configuration ``q_+`` with the velocity-linear factors for the unit velocities
(:meth:`~torquemin.robots.pinocchio.PinocchioRobot.unit_velocity_terms`, one Pinocchio
call per joint plus three), and one kernel
(:func:`torquemin.kernels._numba_urdf.ptr_step`) does the set-up, the polynomial and the
active-set Newton method. When the warm start leaves the box, the least-violation LP
runs in Python (:func:`torquemin.methods.ptr.least_violation`, DAQP) and the kernel
runs again from its point. The step equals :meth:`torquemin.methods.ptr.PTR.reference_step`
to round-off (tests/test_ptr_urdf_kernel.py: 1e-9 on random states and in closed loop).
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import numpy as np

from torquemin import kernels
from torquemin.core.problem import Problem
from torquemin.core.model import Snapshot
from torquemin.core.step import Status, Step
from torquemin.methods.base import StepFunction

_STATUS = tuple(Status)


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


def ptr_step(method: Any, problem: Problem, least_violation: LeastViolation) -> StepFunction:
    """The exact PTR step of ``method`` (a :class:`torquemin.methods.ptr.PTR`) on
    ``problem`` (:func:`covers_ptr`) in one kernel call (two when the warm start is
    infeasible: then ``least_violation`` gives the start point). Keeps
    ``method._warm`` as the reference does."""
    robot: Any = problem.robot
    n = robot.n_joints
    dt = float(problem.dt)
    S_unit = np.empty((n, n, n))
    dJ_unit = np.empty((n, 6, n))
    lower = np.ascontiguousarray(robot.torque_lower, dtype=float)
    upper = np.ascontiguousarray(robot.torque_upper, dtype=float)
    kp = np.ascontiguousarray(problem.kp, dtype=float)
    feedback = bool(method.params.velocity_feedback)
    zeros = np.zeros(n)
    out = np.empty(4 * n + 3 + n * n)
    kernel = kernels.compiled_urdf().ptr_step
    unit_terms = robot.unit_velocity_terms

    def step(problem: Problem, snap: Snapshot, t: float) -> Step:
        qd = snap.qd
        M1u, g1, J6, p = unit_terms(snap.q + qd * dt, S_unit, dJ_unit)
        x_d, xd_d, xdd_next = problem.reference(t + dt)
        nvec = snap.S @ qd + snap.g
        warm = method._warm
        mode = 0 if warm is not None and warm[0] < t else -1
        args = (qd, snap.M, nvec, M1u, g1, J6, p, S_unit, dJ_unit, dt, x_d, xd_d,
                xdd_next, kp, feedback, lower, upper)
        kernel(*args, warm[1] if mode == 0 else zeros, mode, zeros, out)
        if out[3 * n + 1]:  # the warm start left the box: the LP's point
            k = int(out[3 * n + 2])
            affine = AffineSet(out[3 * n + 3:4 * n + 3].copy(),
                               out[4 * n + 3:4 * n + 3 + n * k].reshape(n, k).copy())
            z, scaling = least_violation(affine, lower, upper)
            kernel(*args, zeros, 2 if scaling > 1.0 else 1,
                   np.ascontiguousarray(z, dtype=float), out)
        code = int(out[3 * n])
        if code < 0:
            raise np.linalg.LinAlgError("inertia matrix not positive definite")
        tau = out[n:2 * n].copy()
        method._warm = (t, tau)
        return Step(qdd=out[:n].copy(), tau=tau, status=_STATUS[code],
                    tau_future=out[2 * n:3 * n].copy())

    return step
