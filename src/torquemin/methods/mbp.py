"""MBP (Al Khudir, Halvorsen, Lanari and De Luca, RA-L 2019) and the damped MBPD.

Two samples, the current one and a preview ``T = preview_steps * dt`` ahead, with the
LQ approximations of the spec: the previewed model at ``q_+ = q_k + qd_k T`` with the
current velocity. The problem ``min 0.5 (w_k ||tau_k||^2 + w_+ ||tau_+||^2)`` s.t. the
two task rows is written as ``min 0.5 ||F z + e||^2 s.t. A z = b`` over
``z = (qdd_k, qdd_+)`` with

    F = [[sqrt(w_k) M_k,        0            ],      e = [sqrt(w_k) n_k           ;
         [sqrt(w_+) T S_+,   sqrt(w_+) M_+   ]],          sqrt(w_+) (S_+ qd_k + g_+)],

so ``F^T F`` and ``F^T e`` are the spec's ``Q`` and ``r`` (eq. 23). Damping replaces
``n_k`` by ``n_k + d M_k qd_k`` and ``S_+`` by ``S_+ + d M_+`` (report eq. 28).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from torquemin import kernels
from torquemin.methods import fast
from torquemin.methods.base import Method, Step, require
from torquemin.methods.linalg import min_norm_residual
from torquemin.problem import Problem
from torquemin.robots.base import Snapshot


@dataclass(frozen=True)
class PreviewQP:
    """The MBP problem at one state, in the ``(F, e, A, b)`` form above."""

    F: np.ndarray
    e: np.ndarray
    A: np.ndarray
    b: np.ndarray
    preview: Snapshot  # the model at (q_+, qd_k)
    horizon: float  # T [s]

    @property
    def Q(self) -> np.ndarray:
        return self.F.T @ self.F

    @property
    def r(self) -> np.ndarray:
        return self.F.T @ self.e


def preview_qp(problem: Problem, snap: Snapshot, t: float, preview_steps: int,
               weight_current: float, weight_future: float, damping: float) -> PreviewQP:
    """Build the MBP/MBPD problem of the spec at state ``snap`` and time ``t`` [s]
    (one compiled kernel call on the fast path, :mod:`torquemin.kernels`)."""
    ctx = fast.context(preview_qp, problem)
    if ctx is not None:
        return fast.preview_problem(ctx, snap, t, preview_steps, weight_current,
                                    weight_future, damping)
    n = snap.q.size
    T = preview_steps * problem.dt
    plus = problem.robot.snapshot(snap.q + snap.qd * T, snap.qd)
    S_plus = plus.S + damping * plus.M
    n_k = snap.n + damping * (snap.M @ snap.qd)
    wk, wp = np.sqrt(weight_current), np.sqrt(weight_future)
    F = np.zeros((2 * n, 2 * n))
    F[:n, :n] = wk * snap.M
    F[n:, :n] = (wp * T) * S_plus
    F[n:, n:] = wp * plus.M
    e = np.concatenate([wk * n_k, wp * (S_plus @ snap.qd + plus.g)])
    m = snap.J.shape[0]
    A = np.zeros((2 * m, 2 * n))
    A[:m, :n] = snap.J
    A[m:, :n] = plus.J - snap.J
    A[m:, n:] = plus.J
    h_plus = (plus.J - snap.J) @ snap.qd / T
    _, _, xdd_preview = problem.reference(t + T)
    b = np.concatenate([problem.task_acceleration(snap, t) - snap.h, xdd_preview - h_plus])
    return PreviewQP(F=F, e=e, A=A, b=b, preview=plus, horizon=T)


class MBP(Method):
    """Model-based preview: minimise the torque norm now and ``preview_steps`` ahead."""

    name = "mbp"
    description = "Model-Based Preview (Al Khudir et al.): ||tau_k||^2 + ||tau_k+T||^2"
    compiled_step = True  # a numba fast path (torquemin.methods.fast)
    has_future_torque = True

    @dataclass(frozen=True)
    class Params:
        preview_steps: int = 100  # p: preview T = p dt
        weight_current: float = 1.0  # w_k
        weight_future: float = 1.0  # w_{k+1}

    def validate(self) -> None:
        p = self.params
        require(p.preview_steps >= 1, self.name, "preview_steps must be >= 1")
        require(p.weight_current > 0 and p.weight_future > 0, self.name,
                "weights must be > 0")

    @property
    def _damping(self) -> float:
        return 0.0

    def step(self, problem: Problem, snap: Snapshot, t: float) -> Step:
        p = self.params
        ctx = fast.context(self, problem)
        if ctx is not None:
            return fast.preview_step(ctx, snap, t, p.preview_steps, p.weight_current,
                                     p.weight_future, self._damping)
        if kernels.enabled():
            return fast.preview_step_any_robot(problem, snap, t, p.preview_steps,
                                               p.weight_current, p.weight_future,
                                               self._damping)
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
