"""MTN (Hollerbach and Suh, 1987) and its momentum-damped variant MTND."""

from __future__ import annotations

from dataclasses import dataclass

from torquemin.core.model import Snapshot
from torquemin.core.problem import Problem
from torquemin.core.step import Step
from torquemin.methods import fast, fast_urdf
from torquemin.methods.base import ControlFunction, Method, StepFunction, require
from torquemin.methods.linalg import min_torque_deviation


class MTN(Method):
    """Minimum torque norm: ``min 0.5 ||tau_k||^2`` s.t. the task acceleration (spec, MTN;
    report eq. 4-5)."""

    name = "mtn"
    description = "Minimum Torque Norm (Hollerbach & Suh): instantaneous min ||tau||"

    def compiled_step(self, problem: Problem) -> StepFunction | None:
        ctx = fast.planar_line_context(problem)
        if ctx is None:
            urdf = fast_urdf.line_context(problem)
            return None if urdf is None else fast_urdf.one_sample_step(urdf, False, 0.0)
        return fast.one_sample_step(ctx, bounded=False, damping=0.0)

    def compiled_control(self, problem: Problem) -> ControlFunction | None:
        ctx = fast.planar_line_context(problem)
        if ctx is None:
            urdf = fast_urdf.line_context(problem)
            return None if urdf is None else fast_urdf.one_sample_control(urdf, False, 0.0)
        return fast.one_sample_control(ctx, False, 0.0)

    def reference_step(self, problem: Problem, snap: Snapshot, t: float) -> Step:
        b = problem.task_acceleration(snap, t) - snap.h
        qdd, tau, status = min_torque_deviation(snap.M, snap.n, snap.J, b)
        return Step(qdd=qdd, tau=tau, status=status)


class MTND(Method):
    """MTN with momentum damping: ``min 0.5 ||tau_k - tau_D||^2``,
    ``tau_D = -d M_k qd_k`` (report eq. 25-27)."""

    name = "mtnd"
    description = "MTN with null-space momentum damping: min ||tau + d M qd||"

    @dataclass(frozen=True)
    class Params:
        damping: float = 10.0  # d [1/s] in D = d I

    def validate(self) -> None:
        require(self.params.damping >= 0, self.name, "damping must be >= 0 [1/s]")

    def compiled_step(self, problem: Problem) -> StepFunction | None:
        ctx = fast.planar_line_context(problem)
        if ctx is None:
            urdf = fast_urdf.line_context(problem)
            return None if urdf is None else fast_urdf.one_sample_step(
                urdf, False, self.params.damping)
        return fast.one_sample_step(ctx, bounded=False, damping=self.params.damping)

    def compiled_control(self, problem: Problem) -> ControlFunction | None:
        ctx = fast.planar_line_context(problem)
        if ctx is None:
            urdf = fast_urdf.line_context(problem)
            return None if urdf is None else fast_urdf.one_sample_control(
                urdf, False, self.params.damping)
        return fast.one_sample_control(ctx, False, self.params.damping)

    def reference_step(self, problem: Problem, snap: Snapshot, t: float) -> Step:
        b = problem.task_acceleration(snap, t) - snap.h
        tau_damp = -self.params.damping * (snap.M @ snap.qd)
        qdd, tau, status = min_torque_deviation(snap.M, snap.n, snap.J, b, tau_ref=tau_damp)
        return Step(qdd=qdd, tau=tau, status=status)
