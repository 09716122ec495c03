"""MTN (Hollerbach and Suh, 1987) and its momentum-damped variant MTND."""

from __future__ import annotations

from dataclasses import dataclass

from torquemin.methods import fast
from torquemin.methods.base import Method, Step, require
from torquemin.methods.linalg import min_torque_deviation
from torquemin.problem import Problem
from torquemin.robots.base import Snapshot


class MTN(Method):
    """Minimum torque norm: ``min 0.5 ||tau_k||^2`` s.t. the task acceleration (spec, MTN;
    report eq. 4-5)."""

    name = "mtn"
    description = "Minimum Torque Norm (Hollerbach & Suh): instantaneous min ||tau||"
    compiled_step = True  # a numba fast path (torquemin.methods.fast)

    def step(self, problem: Problem, snap: Snapshot, t: float) -> Step:
        ctx = fast.context(self, problem)
        if ctx is not None:
            return fast.one_sample_step(ctx, snap, t, bounded=False, damping=0.0)
        b = problem.task_acceleration(snap, t) - snap.h
        qdd, tau, status = min_torque_deviation(snap.M, snap.n, snap.J, b)
        return Step(qdd=qdd, tau=tau, status=status)


class MTND(Method):
    """MTN with momentum damping: ``min 0.5 ||tau_k - tau_D||^2``,
    ``tau_D = -d M_k qd_k`` (report eq. 25-27)."""

    name = "mtnd"
    description = "MTN with null-space momentum damping: min ||tau + d M qd||"
    compiled_step = True  # a numba fast path (torquemin.methods.fast)

    @dataclass(frozen=True)
    class Params:
        damping: float = 10.0  # d [1/s] in D = d I

    def validate(self) -> None:
        require(self.params.damping >= 0, self.name, "damping must be >= 0 [1/s]")

    def step(self, problem: Problem, snap: Snapshot, t: float) -> Step:
        ctx = fast.context(self, problem)
        if ctx is not None:
            return fast.one_sample_step(ctx, snap, t, bounded=False,
                                        damping=self.params.damping)
        b = problem.task_acceleration(snap, t) - snap.h
        tau_damp = -self.params.damping * (snap.M @ snap.qd)
        qdd, tau, status = min_torque_deviation(snap.M, snap.n, snap.J, b, tau_ref=tau_damp)
        return Step(qdd=qdd, tau=tau, status=status)
