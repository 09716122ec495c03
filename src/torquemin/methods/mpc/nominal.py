"""The linearisation points of an ``mpc`` step's QP (:mod:`torquemin.methods.mpc`): the
last plan shifted to the new knots, and at a run's first step the arm following the task
(under a local method, or with the least joint acceleration)."""

from __future__ import annotations

import math

import numpy as np

from torquemin.core.model import Snapshot
from torquemin.core.problem import Problem
from torquemin.methods.base import Method
from torquemin.methods.mpc.knots import TIME_EPS


def shifted_nominal(times: np.ndarray, plan_times: np.ndarray,
                    plan_accelerations: np.ndarray) -> np.ndarray:
    """The previous plan's piecewise-constant accelerations (knots ``plan_times``)
    averaged over each interval of ``times`` [s]; zero past the plan's end (rest)."""
    n = plan_accelerations.shape[1]
    # integral of the plan's acceleration from plan_times[0], piecewise linear in time
    area = np.vstack([np.zeros(n), np.cumsum(plan_accelerations * np.diff(plan_times)[:, None],
                                             axis=0)])
    at = np.column_stack([np.interp(times, plan_times, area[:, i]) for i in range(n)])
    return np.diff(at, axis=0) / np.diff(times)[:, None]


def following_nominal(problem: Problem, snap: Snapshot, times: np.ndarray,
                      follower: Method | None = None) -> np.ndarray | None:
    """The accelerations (K, n) [rad/s^2] of the arm following the task from ``snap``,
    rolled out in control steps over ``times`` [s] and averaged over each interval:
    the cold start's first linearisation point (rest would put it a whole motion away
    from the tube). The steps are those of the local method ``follower`` (a fresh
    instance: its run from ``snap``), or, with ``None``, the least joint acceleration
    ``qdd = J^+ (xdd_c - h)`` with the task's PD feedback
    (:meth:`Problem.task_acceleration`). The least acceleration leaves the self-motion
    undamped: near a singularity (sigma_min(J) 0.2 m/rad) its rollout spun the joints by
    whole turns and put the first linearisation 0.27 m off the task, where MTND's
    damped run stays within a millimetre of it (package docstring). ``None`` where the
    rollout leaves the finite numbers: on 3 of the 201 motions of
    ``studies/panda_reach.toml`` the least acceleration drove the arm into a singularity
    (sigma_min(J) 0.18 -> 0.002 m/rad, 1e5 rad/s^2) and on to NaN, and the run stopped
    at its first step (:meth:`MPC._linearisation` then follows MBPBR; MTND's damped
    rollout ran away on that motion too)."""
    robot = problem.robot
    # the follower's whole control step where it has one (model and step in one kernel
    # call: on a planar arm the numbers of snapshot-then-step to the bit, on a URDF
    # robot to round-off, its MTND taking Pinocchio's nle for S qd + g; on long the
    # three rollouts were 0.66 of the first step's 0.70 s)
    control = None if follower is None else follower.control_function(problem)
    if follower is None:
        def law(current: Snapshot, t: float) -> np.ndarray:
            return np.linalg.lstsq(current.J, problem.task_acceleration(current, t)
                                   - current.h, rcond=None)[0]
    else:
        def law(current: Snapshot, t: float) -> np.ndarray:
            return follower.step(problem, current, t).qdd
    dt = problem.dt
    count = max(1, int(math.ceil((times[-1] - times[0]) / dt - TIME_EPS)))
    q, qd = snap.q.copy(), snap.qd.copy()
    acc = np.zeros((count, q.size))
    for k in range(count):
        t = times[0] + k * dt
        try:
            if control is not None:
                acc[k] = control(q, qd, t)[0].qdd
            else:
                acc[k] = law(snap if k == 0 else robot.snapshot(q, qd), t)
            qd = qd + dt * acc[k]
            q = q + dt * qd
        except (np.linalg.LinAlgError, FloatingPointError):
            # (inside simulate's errstate numpy raises where a value overflows: the
            # reference path's model, the state's update)
            return None
        if not (np.isfinite(qd).all() and np.isfinite(q).all()):
            return None  # the rollout ran away (into a singularity: the caller's to mend)
    plan = times[0] + dt * np.arange(count + 1)
    plan[-1] = max(plan[-1], times[-1])
    return shifted_nominal(times, plan, acc)
