"""MTNB: torque norm weighted by the torque limits, centred on their midpoints."""

from __future__ import annotations

import numpy as np

from torquemin.core.model import Robot, Snapshot
from torquemin.core.problem import Problem
from torquemin.core.step import Step
from torquemin.methods import fast, fast_urdf
from torquemin.methods.base import ControlFunction, Method, StepFunction
from torquemin.methods.linalg import min_torque_deviation


def limit_weighting(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """``(mid, sqrt(W))`` for the torque limits: ``mid = (tau+ + tau-) / 2`` [N m] and
    ``W = diag(1 / (tau+_i - tau-_i)^2)`` (spec: the range, not the report's sum)."""
    mid = 0.5 * (robot.torque_upper + robot.torque_lower)
    weight_sqrt = 1.0 / (robot.torque_upper - robot.torque_lower)
    return mid, weight_sqrt


class MTNB(Method):
    """``min 0.5 (tau - mid)^T W (tau - mid)`` s.t. the task acceleration (spec, MTNB;
    report eq. 7-8)."""

    name = "mtnb"
    description = "Minimum Torque Norm with Bounds: torque weighted by the limits, centred"

    def compiled_step(self, problem: Problem) -> StepFunction | None:
        ctx = fast.planar_line_context(problem)
        if ctx is None:
            urdf = fast_urdf.line_context(problem)
            return None if urdf is None else fast_urdf.one_sample_step(urdf, True, 0.0)
        return fast.one_sample_step(ctx, bounded=True, damping=0.0)

    def compiled_control(self, problem: Problem) -> ControlFunction | None:
        ctx = fast.planar_line_context(problem)
        if ctx is None:
            urdf = fast_urdf.line_context(problem)
            return None if urdf is None else fast_urdf.one_sample_control(urdf, True, 0.0)
        return fast.one_sample_control(ctx, True, 0.0)

    def reference_step(self, problem: Problem, snap: Snapshot, t: float) -> Step:
        mid, weight_sqrt = limit_weighting(problem.robot)
        b = problem.task_acceleration(snap, t) - snap.h
        qdd, tau, status = min_torque_deviation(snap.M, snap.n, snap.J, b,
                                                tau_ref=mid, weight_sqrt=weight_sqrt)
        return Step(qdd=qdd, tau=tau, status=status)
