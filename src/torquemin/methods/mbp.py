"""MBP (Al Khudir, Halvorsen, Lanari and De Luca, RA-L 2019) and the damped MBPD.

Both minimise the torque norm now and ``preview_steps`` ahead, ``min 0.5 (w_k
||tau_k||^2 + w_+ ||tau_+||^2)`` s.t. the two task rows, the problem of
:mod:`torquemin.methods.preview` (which states it with the LQ approximations of the
spec, eq. 23), solved in closed form by :func:`torquemin.methods.linalg.min_norm_residual`.
MBPD adds momentum damping at both samples (report eq. 28).
"""

from __future__ import annotations

from dataclasses import dataclass


from torquemin import kernels
from torquemin.core.model import Snapshot
from torquemin.core.problem import Problem
from torquemin.core.step import Step
from torquemin.methods import fast, fast_urdf
from torquemin.methods.base import (MAX_PREVIEW_STEPS, ControlFunction, Method,
                                     StepFunction, require)
from torquemin.methods.linalg import min_norm_residual
from torquemin.methods.preview import preview_qp


class MBP(Method):
    """Model-based preview: minimise the torque norm now and ``preview_steps`` ahead."""

    name = "mbp"
    description = "Model-Based Preview (Al Khudir et al.): ||tau_k||^2 + ||tau_k+T||^2"
    has_future_torque = True

    @dataclass(frozen=True)
    class Params:
        preview_steps: int = 100  # p: preview T = p dt
        weight_current: float = 1.0  # w_k
        weight_future: float = 1.0  # w_{k+1}

    def validate(self) -> None:
        p = self.params
        require(p.preview_steps >= 1, self.name, "preview_steps must be >= 1")
        require(p.preview_steps <= MAX_PREVIEW_STEPS, self.name,
                f"preview_steps must be <= {MAX_PREVIEW_STEPS:.0e}")
        require(p.weight_current > 0 and p.weight_future > 0, self.name,
                "weights must be > 0")

    @property
    def _damping(self) -> float:
        return 0.0

    def compiled_step(self, problem: Problem) -> StepFunction | None:
        """The planar kernel with the previewed model inside it on a planar line; on any
        other robot the kernel solve with the model from ``robot.snapshot``."""
        p = self.params
        ctx = fast.planar_line_context(problem)
        if ctx is not None:
            return fast.preview_step(ctx, p.preview_steps, p.weight_current,
                                     p.weight_future, self._damping)
        if kernels.enabled():
            return fast.preview_step_any_robot(p.preview_steps, p.weight_current,
                                               p.weight_future, self._damping)
        return None

    def compiled_control(self, problem: Problem) -> ControlFunction | None:
        p = self.params
        ctx = fast.planar_line_context(problem)
        if ctx is None:
            urdf = fast_urdf.line_context(problem)
            return None if urdf is None else fast_urdf.preview_control(
                urdf, p.preview_steps, p.weight_current, p.weight_future, self._damping)
        return fast.preview_control(ctx, p.preview_steps, p.weight_current, p.weight_future,
                                    self._damping)

    def reference_step(self, problem: Problem, snap: Snapshot, t: float) -> Step:
        p = self.params
        qp = preview_qp(problem, snap, t, p.preview_steps, p.weight_current,
                        p.weight_future, self._damping)
        z, _, status = min_norm_residual(qp.F, qp.e, qp.A, qp.b)
        n = snap.q.size
        qdd = z[:n]
        plus = qp.preview
        tau_future = plus.M @ z[n:] + plus.S @ (snap.qd + qp.horizon * qdd) + plus.g
        return Step(qdd=qdd, tau=snap.M @ qdd + snap.n, status=status, tau_future=tau_future)


class MBPD(MBP):
    """MBP with momentum damping at both samples (report eq. 28)."""

    name = "mbpd"
    description = "MBP with null-space momentum damping at both samples"

    @dataclass(frozen=True)
    class Params(MBP.Params):
        damping: float = 10.0  # d [1/s] in D = d I

    def validate(self) -> None:
        super().validate()
        require(self.params.damping >= 0, self.name, "damping must be >= 0 [1/s]")

    @property
    def _damping(self) -> float:
        return self.params.damping
