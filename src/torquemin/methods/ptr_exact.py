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
quadratic form ``Q(v) = J_+ M_+^-1 S(q_+, v) v - h(q_+, v)`` is sampled with the robot's
own snapshots at ``q_+`` and its bilinear form recovered by polarisation,
``2 B(a, b) = Q(a + b) - Q(a) - Q(b)``. The variable ``u`` is scaled to the feasible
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

import numpy as np
import scipy.linalg as sla

from torquemin.methods.linalg import SINGULAR_DAMPING, SINGULAR_RCOND
from torquemin.methods.mtnb import limit_weighting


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


def residual_map(G: np.ndarray) -> np.ndarray:
    """``K = G^T Gamma^-1`` with ``Gamma = G G^T``, damped exactly as
    :func:`torquemin.methods.linalg.min_norm_residual` damps it, so that the MTNB
    residual is ``K rho``."""
    GG = G @ G.T
    try:
        chol = sla.cho_factor(GG, check_finite=False)
        diag = np.diag(chol[0]) ** 2
        if diag.min() <= SINGULAR_RCOND * diag.max():
            raise np.linalg.LinAlgError("ill-conditioned task")
        return sla.cho_solve(chol, G, check_finite=False).T
    except np.linalg.LinAlgError:
        scale = max(float(np.trace(GG)), np.finfo(float).tiny)
        return np.linalg.solve(GG + SINGULAR_DAMPING * scale * np.eye(len(GG)), G).T


def ptr_quartic(ptr, z0: np.ndarray, scale: float) -> PTRQuartic:
    """The exact polynomial of the PTR problem ``ptr`` (a :class:`.ptr.PTRProblem`)
    about ``z0`` with the step ``scale`` [N m]. Uses ``1 + k (k + 3) / 2`` snapshots at
    ``q_+`` (3 for ``k = 1``)."""
    problem, snap = ptr.problem, ptr.snap
    robot, dt = problem.robot, problem.dt
    k = ptr.N.shape[1]
    q1 = snap.q + snap.qd * dt
    M_chol = sla.cho_factor(snap.M, check_finite=False)
    w0 = snap.qd + dt * sla.cho_solve(M_chol, ptr.tau_p + ptr.N @ z0 - snap.n,
                                      check_finite=False)
    D = (dt * scale) * sla.cho_solve(M_chol, ptr.N, check_finite=False)  # (n, k)
    at0 = robot.snapshot(q1, w0)
    JMinv = sla.cho_solve(sla.cho_factor(at0.M, check_finite=False), at0.J.T,
                          check_finite=False).T  # J_+ M_+^-1
    mid, weight_sqrt = limit_weighting(robot)
    K = residual_map(JMinv / weight_sqrt)

    def quad(v: np.ndarray, at=None) -> np.ndarray:
        s = robot.snapshot(q1, v) if at is None else at
        return JMinv @ (s.S @ v) - s.h

    _, _, xdd_next = problem.reference(ptr.t_next)
    Q0 = quad(w0, at0)
    rho0 = xdd_next + JMinv @ (at0.g - mid) + Q0
    m = rho0.size
    R1 = np.empty((m, k))
    R2 = np.empty((m, k, k))
    for i in range(k):
        Qi = quad(D[:, i])
        R2[:, i, i] = Qi
        R1[:, i] = quad(w0 + D[:, i]) - Q0 - Qi
    for i in range(k):
        for j in range(i + 1, k):
            Bij = 0.5 * (quad(D[:, i] + D[:, j]) - R2[:, i, i] - R2[:, j, j])
            R2[:, i, j] = R2[:, j, i] = Bij
    return PTRQuartic(e0=K @ rho0, E1=K @ R1, E2=np.einsum("am,mij->aij", K, R2),
                      z0=np.asarray(z0, float), scale=float(scale))


# ---------------------------------------------------------------------- k = 1
def _poly(c: np.ndarray, u: float) -> float:
    acc = 0.0
    for coef in c[::-1]:
        acc = acc * u + coef
    return acc


def _quadratic_roots(a: float, b: float, c: float) -> list[float]:
    """Real roots of ``a u^2 + b u + c`` (stable formula; ``a`` may vanish)."""
    big = max(abs(a), abs(b), abs(c))
    if big == 0.0:
        return []
    if abs(a) <= 1e-14 * big:
        return [] if b == 0.0 else [-c / b]
    disc = b * b - 4.0 * a * c
    if disc < 0.0:
        return []
    s = np.sqrt(disc)
    t = -0.5 * (b + (s if b >= 0 else -s))
    roots = [t / a]
    if t != 0.0:
        roots.append(c / t)
    return sorted(roots)


def _increasing_root(c: np.ndarray, a: float, b: float) -> float:
    """The root of the cubic ``c`` (increasing on ``[a, b]``, ``c(a) < 0 < c(b)``),
    safeguarded Newton to machine precision."""
    dc = np.array([c[1], 2 * c[2], 3 * c[3]])
    u = 0.5 * (a + b)
    for _ in range(100):
        fu = _poly(c, u)
        if fu == 0.0:
            return u
        if fu < 0:
            a = u
        else:
            b = u
        d = _poly(dc, u)
        step = u - fu / d if d > 0 else 0.5 * (a + b)
        if not (a < step < b):
            step = 0.5 * (a + b)
        if abs(step - u) <= 4 * np.finfo(float).eps * max(1.0, abs(u)) or b - a <= 4 * \
                np.finfo(float).eps * max(1.0, abs(u)):
            return step
        u = step
    return u  # pragma: no cover - Newton-bisection always converges well before


def minimise_on_interval(coefficients: np.ndarray) -> float:
    """The global minimiser on ``[-1, 1]`` of the quartic ``sum c_i u^i``."""
    c = np.asarray(coefficients, float)
    deriv = np.array([c[1], 2 * c[2], 3 * c[3], 4 * c[4]])
    breaks = [-1.0] + [r for r in _quadratic_roots(12 * c[4], 6 * c[3], 2 * c[2])
                       if -1.0 < r < 1.0] + [1.0]
    candidates = [-1.0, 1.0]
    for a, b in zip(breaks[:-1], breaks[1:]):
        da, db = _poly(deriv, a), _poly(deriv, b)
        if da < 0.0 < db:
            candidates.append(_increasing_root(deriv, a, b))
        elif da == 0.0 and db > 0.0:
            candidates.append(a)
    values = [_poly(c, u) for u in candidates]
    return candidates[int(np.argmin(values))]


def least_violation_on_line(tau_p: np.ndarray, direction: np.ndarray, lower: np.ndarray,
                            upper: np.ndarray) -> tuple[float, float]:
    """``min_z max_i |tau_p + d z - mid|_i / half_i`` (the smallest uniform scaling of the
    box about its centre that meets the line). Returns ``(z, scaling)``."""
    mid, half = 0.5 * (upper + lower), 0.5 * (upper - lower)
    a, b = (tau_p - mid) / half, direction / half
    moving = np.abs(b) > 1e-14 * max(float(np.abs(b).max()), np.finfo(float).tiny)
    if not moving.any():
        return 0.0, float(np.abs(a).max())
    am, bm = a[moving], b[moving]
    # breakpoints of max_i |a_i + b_i z|: zeros of each term and crossings of two terms
    cands = [-am / bm]
    A1, B1 = am[:, None], bm[:, None]
    A2, B2 = am[None, :], bm[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        for sign in (1.0, -1.0):
            cands.append(((sign * A2 - A1) / (B1 - sign * B2)).ravel())
    z = np.concatenate(cands)
    z = z[np.isfinite(z)]
    violation = np.abs(a[None, :] + b[None, :] * z[:, None]).max(axis=1)
    best = int(np.argmin(violation))
    return float(z[best]), float(violation[best])


# ---------------------------------------------------------------------- k > 1
def minimise_on_polytope(quartic: PTRQuartic, C: np.ndarray, d: np.ndarray,
                         u_start: np.ndarray, max_iterations: int = 100,
                         ) -> tuple[np.ndarray, bool]:
    """Minimise ``0.5 ||e(u)||^2`` subject to ``C u <= d`` from the feasible
    ``u_start`` by a primal active-set Newton method (Newton steps on the working
    set's null space, the Hessian's negative curvature clipped, Armijo backtracking,
    blocking constraints added, the most negative multiplier dropped). Returns
    ``(u, converged)``: ``converged`` means the KKT conditions hold to tolerance."""
    u = np.array(u_start, float)
    k = u.size
    row_norm = np.linalg.norm(C, axis=1)
    tol_c = 1e-12 * np.maximum(1.0, np.abs(d))
    working: list[int] = []
    for i in np.flatnonzero(d - C @ u <= tol_c):
        if len(working) < k and np.linalg.matrix_rank(C[working + [int(i)]]) == len(working) + 1:
            working.append(int(i))
    f = quartic.value(u)
    for _ in range(max_iterations):
        g, H = quartic.gradient_hessian(u)
        if working:
            Cw = C[working]
            Z = sla.null_space(Cw)
        else:
            Cw = np.zeros((0, k))
            Z = np.eye(k)
        if Z.shape[1]:
            gz = Z.T @ g
            w, V = np.linalg.eigh(Z.T @ H @ Z)
            w = np.maximum(w, max(1e-12 * float(np.abs(w).max()), 1e-300))
            p = -Z @ (V @ ((V.T @ gz) / w))
        else:
            p = np.zeros(k)
        # stationary on the working set when the predicted decrease is round-off of f
        if -float(g @ p) <= 1e-14 * f + 1e-300:
            if not working:
                return u, True
            lam = np.linalg.lstsq(Cw.T, -g, rcond=None)[0]
            tol = 1e-9 * float(np.linalg.norm(g)) / row_norm[working].min() + 1e-300
            if lam.min() >= -tol:
                return u, True
            working.pop(int(np.argmin(lam)))
            continue
        Cp = C @ p
        slack = d - C @ u
        alpha_max, blocking = 1.0, None
        for i in np.flatnonzero(Cp > 1e-15 * row_norm * np.linalg.norm(p)):
            if i in working:
                continue
            a = max(slack[i], 0.0) / Cp[i]
            if a < alpha_max:
                alpha_max, blocking = a, int(i)
        alpha, slope = alpha_max, float(g @ p)
        for _ in range(60):
            f_new = quartic.value(u + alpha * p)
            if f_new <= f + 1e-4 * alpha * slope:
                break
            alpha *= 0.5
            blocking = None
        else:
            return u, False
        u, f = u + alpha * p, f_new
        if blocking is not None:
            working.append(blocking)
    return u, False
