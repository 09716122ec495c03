"""The PTR objective as an exact polynomial, and its exact minimisation.

At the next state ``q_+ = q_k + qd_k dt`` (fixed) the MTNB torque for the feed-forward
acceleration ``xdd_d(t_+)`` has the weighted residual (see :mod:`.linalg`)

    e = sqrt(W) (tau_+ - mid) = G^T Gamma^-1 rho(qd_+),      G = J_+ M_+^-1 sqrt(W)^-1,
    rho(qd_+) = xdd_d(t_+) - h(q_+, qd_+) + J_+ M_+^-1 (S(q_+, qd_+) qd_+ + g_+ - mid),

with ``Gamma = G G^T`` (damped when singular, as in :func:`.linalg.min_norm_residual`).
``h`` and ``S qd`` are quadratic forms in the velocity at a fixed configuration, and the
next velocity ``qd_+ = qd_k + dt M_k^-1 (tau_k - n_k)`` is affine in the torque. On the
feasible affine set ``tau_k = tau_p + N z`` with ``z = z_0 + scale u``, ``e`` is a
quadratic polynomial in ``u``,

    e(u) = e_0 + E_1 u + E_2[u, u],

and the objective ``0.5 ||e(u)||^2`` a quartic. The coefficients are exact: the
quadratic form ``Q(v) = J_+ M_+^-1 S(q_+, v) v - h(q_+, v)`` comes either from the
velocity-linear factors ``S(q_+, v)`` and ``Jdot(q_+, v)`` (``h = Jdot v``) at ``k + 1``
velocities, when the robot has ``velocity_quadratic_terms`` (Pinocchio robots), since
``2 B(a, b) = J_+ M_+^-1 (S(a) b + S(b) a) - Jdot(a) b - Jdot(b) a``; or from the robot's
own snapshots at ``q_+``, its bilinear form recovered by polarisation,
``2 B(a, b) = Q(a + b) - Q(a) - Q(b)`` (any robot, and the reference path). The variable ``u`` is scaled to the feasible
set's extent so that the coefficients are of comparable size.

Minimisers:

- ``n - m = 1`` (:func:`minimise_on_interval`): the feasible set is a segment, ``u`` in
  ``[-1, 1]``; the minimum is at an end or at a root of the cubic derivative, found on
  each interval where the derivative is monotone (split at the roots of the quadratic
  second derivative) by safeguarded Newton steps to machine precision.
- ``n - m > 1`` (:func:`minimise_on_polytope`): a primal active-set Newton method on the
  polytope ``lower <= tau_p + N z <= upper``, warm-started by the caller.
- empty feasible set, ``n - m = 1`` (:func:`least_violation_on_line`): the torque on the
  line that needs the smallest uniform scaling of the box, by enumerating the
  breakpoints of the convex piecewise-linear violation.
"""

from __future__ import annotations

from dataclasses import dataclass

from typing import Any, Callable

import numpy as np
from scipy.linalg import lapack

from torquemin import kernels
from torquemin.kernels import scalar as ptr_scalar
from torquemin.kernels.constants import SINGULAR_DAMPING, SINGULAR_RCOND
from torquemin.core.model import Robot, Snapshot
from torquemin.methods.mtnb import limit_weighting

#: A robot's ``velocity_quadratic_terms(q, velocities) -> (S, Jdot)``.
VelocityTerms = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class PTRQuartic:
    """The weighted future-torque residual ``e(u) = e0 + E1 u + E2[u, u]`` [1] on the
    feasible affine set, ``z = z0 + scale u``; the PTR objective is ``0.5 ||e(u)||^2``.

    e0 : (n,);  E1 : (n, k);  E2 : (n, k, k), symmetric in its last two axes.
    """

    e0: np.ndarray
    E1: np.ndarray
    E2: np.ndarray
    z0: np.ndarray
    scale: float

    def residual(self, u: np.ndarray) -> np.ndarray:
        return self.e0 + self.E1 @ u + np.einsum("aij,i,j->a", self.E2, u, u)

    def value(self, u: np.ndarray) -> float:
        e = self.residual(u)
        return 0.5 * float(e @ e)

    def jacobian(self, u: np.ndarray) -> np.ndarray:
        """(n, k) derivative of the residual."""
        return self.E1 + 2.0 * np.einsum("aij,j->ai", self.E2, u)

    def gradient_hessian(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        e, Je = self.residual(u), self.jacobian(u)
        return Je.T @ e, Je.T @ Je + 2.0 * np.einsum("a,aij->ij", e, self.E2)

    def interval_coefficients(self) -> np.ndarray:
        """For ``k = 1``: the objective's coefficients ``(f0, f1, f2, f3, f4)``,
        ``f(u) = sum f_i u^i``."""
        r0, r1, r2 = self.e0, self.E1[:, 0], self.E2[:, 0, 0]
        return np.array([0.5 * r0 @ r0, r0 @ r1, 0.5 * r1 @ r1 + r0 @ r2, r1 @ r2,
                         0.5 * r2 @ r2])


def cholesky_factor(A: np.ndarray) -> tuple[np.ndarray, bool]:
    """``scipy.linalg.cho_factor(A, check_finite=False)`` (the same LAPACK call, so the
    same bits) without scipy's per-call overhead (some 20 us, several calls a step).
    Raises :class:`numpy.linalg.LinAlgError` when ``A`` is not positive definite."""
    c, info = lapack.dpotrf(A, lower=0, clean=0)
    if info != 0:
        raise np.linalg.LinAlgError(f"not positive definite (LAPACK dpotrf info {info})")
    return c, False


def cholesky_solve(factor: tuple[np.ndarray, bool], b: np.ndarray) -> np.ndarray:
    """``scipy.linalg.cho_solve(factor, b, check_finite=False)`` for a factor of
    :func:`cholesky_factor` (the same LAPACK call)."""
    x, info = lapack.dpotrs(factor[0], b, lower=0)
    if info != 0:  # pragma: no cover - only for malformed arguments
        raise ValueError(f"LAPACK dpotrs info {info}")
    return x


def residual_map(G: np.ndarray) -> np.ndarray:
    """``K = G^T Gamma^-1`` with ``Gamma = G G^T``, damped exactly as
    :func:`torquemin.methods.linalg.min_norm_residual` damps it, so that the MTNB
    residual is ``K rho``."""
    GG = G @ G.T
    try:
        chol = cholesky_factor(GG)
        diag = np.diag(chol[0]) ** 2
        if diag.min() <= SINGULAR_RCOND * diag.max():
            raise np.linalg.LinAlgError("ill-conditioned task")
        return cholesky_solve(chol, G).T
    except np.linalg.LinAlgError:
        scale = max(float(np.trace(GG)), np.finfo(float).tiny)
        return np.linalg.solve(GG + SINGULAR_DAMPING * scale * np.eye(len(GG)), G).T


def velocity_terms_of(robot: Robot) -> VelocityTerms | None:
    """The robot's optional ``velocity_quadratic_terms(q, velocities)`` (see
    :meth:`torquemin.robots.pinocchio.PinocchioRobot.velocity_quadratic_terms`) when
    the fast paths are on (:func:`torquemin.kernels.fast_paths`), else ``None``."""
    if not kernels.fast_paths():
        return None
    return getattr(robot, "velocity_quadratic_terms", None)


def ptr_quartic(ptr: Any, z0: np.ndarray, scale: float,
                polarise: bool | None = None) -> PTRQuartic:
    # ptr: Any, a ptr.PTRProblem read by attribute (ptr.py imports this module)
    """The exact polynomial of the PTR problem ``ptr`` (a :class:`.ptr.PTRProblem`)
    about ``z0`` with the step ``scale`` [N m].

    The quadratic form ``Q`` comes from the robot's ``velocity_quadratic_terms`` when
    it has one (``k + 1`` evaluations of the velocity-linear factors ``S(q_+, v)``,
    ``Jdot(q_+, v)``) or, with ``polarise = True`` or without that method (or on the
    reference path, the default ``polarise = None``), by polarising
    ``1 + k (k + 3) / 2`` snapshots at ``q_+`` (3 for ``k = 1``). Both give the same
    coefficients to round-off."""
    problem, snap = ptr.problem, ptr.snap
    robot, dt = problem.robot, problem.dt
    k = ptr.N.shape[1]
    q1 = snap.q + snap.qd * dt
    M_chol = getattr(ptr, "M_factor", None) or cholesky_factor(snap.M)
    w0 = snap.qd + dt * cholesky_solve(M_chol, ptr.tau_p + ptr.N @ z0 - snap.n)
    D = (dt * scale) * cholesky_solve(M_chol, ptr.N)  # (n, k)
    if polarise is None:
        terms = velocity_terms_of(robot)
    else:
        terms = None if polarise else getattr(robot, "velocity_quadratic_terms", None)
    at_next = getattr(ptr, "at_next", None)
    # M, J and g at q_+ do not depend on the velocity: the set-up's snapshot serves
    at0 = at_next if terms is not None and at_next is not None else robot.snapshot(q1, w0)
    JMinv = cholesky_solve(cholesky_factor(at0.M), at0.J.T).T  # J_+ M_+^-1
    mid, weight_sqrt = limit_weighting(robot)
    K = residual_map(JMinv / weight_sqrt)
    _, _, xdd_next = problem.reference(ptr.t_next)
    m = at0.J.shape[0]
    R1 = np.empty((m, k))
    R2 = np.empty((m, k, k))
    if terms is not None:
        V = np.vstack([w0, D.T])  # (k + 1, n): the velocities a, d_1 .. d_k
        S, Jdot = terms(q1, V)
        # P[i, :, j] = J_+ M_+^-1 S(V_i) V_j - Jdot(V_i) V_j: Q(a) = P[a, :, a],
        # 2 B(a, b) = P[a, :, b] + P[b, :, a]
        P = JMinv @ (S @ V.T) - Jdot @ V.T  # (k + 1, m, k + 1)
        Q0 = P[0, :, 0]
        R1[:] = P[0, :, 1:] + P[1:, :, 0].T
        R2[:] = 0.5 * (P[1:, :, 1:].transpose(1, 0, 2) + P[1:, :, 1:].transpose(1, 2, 0))
    else:
        def quad(v: np.ndarray, at: Snapshot | None = None) -> np.ndarray:
            s = robot.snapshot(q1, v) if at is None else at
            return JMinv @ (s.S @ v) - s.h

        Q0 = quad(w0, at0)
        for i in range(k):
            Qi = quad(D[:, i])
            R2[:, i, i] = Qi
            R1[:, i] = quad(w0 + D[:, i]) - Q0 - Qi
        for i in range(k):
            for j in range(i + 1, k):
                Bij = 0.5 * (quad(D[:, i] + D[:, j]) - R2[:, i, i] - R2[:, j, j])
                R2[:, i, j] = R2[:, j, i] = Bij
    rho0 = xdd_next + JMinv @ (at0.g - mid) + Q0
    E2 = (K @ R2.reshape(m, k * k)).reshape(-1, k, k)
    return PTRQuartic(e0=K @ rho0, E1=K @ R1, E2=E2,
                      z0=np.asarray(z0, float), scale=float(scale))


# ---------------------------------------------------------------------- k = 1
def minimise_on_interval(coefficients: np.ndarray) -> float:
    """The global minimiser on ``[-1, 1]`` of the quartic ``sum c_i u^i``
    (:func:`torquemin.methods.ptr_scalar.minimise_on_interval`, compiled when
    :mod:`torquemin.kernels` is enabled)."""
    c = np.ascontiguousarray(coefficients, dtype=float)
    if kernels.enabled():
        return float(kernels.compiled().minimise_on_interval(c))
    return float(ptr_scalar.minimise_on_interval(c))


def least_violation_on_line(tau_p: np.ndarray, direction: np.ndarray, lower: np.ndarray,
                            upper: np.ndarray) -> tuple[float, float]:
    """``min_z max_i |tau_p + d z - mid|_i / half_i`` (the smallest uniform scaling of the
    box about its centre that meets the line). Returns ``(z, scaling)``
    (:func:`torquemin.methods.ptr_scalar.least_violation_on_line`, compiled when
    :mod:`torquemin.kernels` is enabled)."""
    args = [np.ascontiguousarray(x, dtype=float) for x in (tau_p, direction, lower, upper)]
    solve = (kernels.compiled().least_violation_on_line if kernels.enabled()
             else ptr_scalar.least_violation_on_line)
    z, scaling = solve(*args)
    return float(z), float(scaling)


# ---------------------------------------------------------------------- k > 1
def minimise_on_polytope(quartic: PTRQuartic, C: np.ndarray, d: np.ndarray,
                         u_start: np.ndarray, max_iterations: int = 100,
                         ) -> tuple[np.ndarray, bool]:
    """Minimise ``0.5 ||e(u)||^2`` subject to ``C u <= d`` from the feasible
    ``u_start`` by a primal active-set Newton method (Newton steps on the working
    set's null space, the Hessian's negative curvature clipped, Armijo backtracking,
    blocking constraints added, the most negative multiplier dropped). Returns
    ``(u, converged)``: ``converged`` means the KKT conditions hold to tolerance.
    (:func:`torquemin.methods.ptr_scalar.active_set_newton`, compiled when
    :mod:`torquemin.kernels` is enabled.)"""
    u = np.ascontiguousarray(u_start, dtype=float)
    # round-off floor of f: the residual cannot be resolved below eps times its terms
    # (on the redundant robots the future torque can often reach mid exactly: f -> 0)
    e_scale = (np.linalg.norm(quartic.e0) + np.linalg.norm(quartic.E1)
               + np.linalg.norm(quartic.E2)) * max(1.0, float(np.abs(u).max()))
    f_floor = 0.5 * (64 * np.finfo(float).eps * e_scale) ** 2 + 1e-300
    n, k = quartic.E1.shape
    args = [np.ascontiguousarray(a, dtype=float) for a in
            (quartic.e0, quartic.E1, quartic.E2.reshape(n * k, k), C, d)]
    solve: Any = (kernels.compiled().active_set_newton if kernels.enabled()
                  else ptr_scalar.active_set_newton)
    u, converged = solve(*args, u, float(f_floor), int(max_iterations))
    return np.asarray(u), bool(converged)
