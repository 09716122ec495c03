"""Shared linear algebra of the closed-form methods.

Every closed form of the report (MTN, MTND, MTNB, MBP, MBPD) is the same problem

    min_z 0.5 ||F z + e||^2   s.t.  A z = b,

with ``F`` square and invertible (``F = W^(1/2) M`` for the one-sample methods, a block
lower-triangular matrix of inertias for the preview methods). Substituting the residual
``u = F z + e`` turns it into a minimum-norm problem ``min ||u|| s.t. G u = b + G e``
with ``G = A F^-1``, whose solution is ``u = G^T (G G^T)^-1 (b + G e)``. This equals the
report's weighted pseudo-inverse formulas (eqs. 5, 8, 22); the tests check it against a
direct KKT solve.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from torquemin import kernels
from torquemin.kernels.constants import SINGULAR_DAMPING, SINGULAR_RCOND
from torquemin.core.step import Status



def min_norm_residual(F: np.ndarray, e: np.ndarray, A: np.ndarray,
                      b: np.ndarray) -> tuple[np.ndarray, np.ndarray, Status]:
    """Solve ``min 0.5 ||F z + e||^2 s.t. A z = b``; return ``(z, F z + e, status)``.

    Where ``A F^-1`` loses rank the constraint is solved in the damped least-squares
    sense and the status is ``SINGULAR_DAMPED``.
    """
    lu = sla.lu_factor(F, check_finite=False)
    G = sla.lu_solve(lu, A.T, trans=1, check_finite=False).T  # A F^-1
    rhs = b + G @ e
    GG = G @ G.T
    status = Status.OK
    try:
        chol = sla.cho_factor(GG, check_finite=False)
        diag = np.diag(chol[0]) ** 2
        if diag.min() <= SINGULAR_RCOND * diag.max():
            raise np.linalg.LinAlgError("ill-conditioned task")
        lam = sla.cho_solve(chol, rhs, check_finite=False)
    except np.linalg.LinAlgError:
        scale = max(float(np.trace(GG)), np.finfo(float).tiny)
        lam = np.linalg.solve(GG + SINGULAR_DAMPING * scale * np.eye(len(GG)), rhs)
        status = Status.SINGULAR_DAMPED
    u = G.T @ lam
    z = sla.lu_solve(lu, u - e, check_finite=False)
    return z, u, status


def min_torque_deviation(M: np.ndarray, n: np.ndarray, J: np.ndarray, b: np.ndarray,
                         tau_ref: np.ndarray | None = None,
                         weight_sqrt: np.ndarray | None = None,
                         ) -> tuple[np.ndarray, np.ndarray, Status]:
    """One-sample torque optimum: ``min 0.5 (tau - tau_ref)^T W (tau - tau_ref)`` with
    ``tau = M qdd + n`` and ``J qdd = b``; ``W = diag(weight_sqrt)^2`` (identity when
    ``None``), ``tau_ref`` zero when ``None``. Returns ``(qdd, tau, status)``.

    Runs a compiled kernel (Cholesky of ``M``) when :mod:`torquemin.kernels` is
    enabled (this code, its reference, when ``M`` is not positive definite)."""
    if kernels.enabled():
        size = M.shape[0]
        qdd, tau, status = kernels.compiled().torque_deviation(
            np.asarray(M, float), np.asarray(n, float), np.asarray(J, float),
            np.asarray(b, float), np.zeros(size) if tau_ref is None else
            np.asarray(tau_ref, float), np.ones(size) if weight_sqrt is None else
            np.asarray(weight_sqrt, float))
        if status >= 0:
            return qdd, tau, Status(status)
    e = n if tau_ref is None else n - tau_ref
    F = M
    if weight_sqrt is not None:
        F = weight_sqrt[:, None] * M
        e = weight_sqrt * e
    qdd, _, status = min_norm_residual(F, e, J, b)
    return qdd, M @ qdd + n, status
