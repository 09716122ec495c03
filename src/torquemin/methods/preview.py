"""The MBP problem at one state (spec, "MBP"), shared by MBP, MBPD and the bounded
preview family.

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

from torquemin.core.model import Snapshot
from torquemin.core.problem import Problem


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
    (numpy; :func:`torquemin.methods.fast.preview_problem_builder` is its compiled
    twin)."""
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
