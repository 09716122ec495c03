"""Compiled (numba) kernels of the per-step work. Imported through
:func:`torquemin.kernels.compiled` only (its tolerances and status codes come
from :mod:`torquemin.kernels.constants`); every kernel computes the same quantities as
the numpy reference code named in its docstring (the tests compare them).

Small dense linear algebra is written out as loops (the matrices are at most a few
rows): Cholesky factorisations and triangular solves, no inverses.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from torquemin.kernels import scalar as ptr_scalar
from torquemin.kernels._daqp import PROBLEM_WORDS, RESULT_WORDS, quadprog, solve_screened
from torquemin.kernels.constants import (ACTIVE_TOL, SINGULAR_DAMPING, SINGULAR_RCOND,
                                         STATUS_BOUND_ACTIVE, STATUS_INFEASIBLE_RELAXED,
                                         STATUS_OK, STATUS_SINGULAR_DAMPED)


# ------------------------------------------------------------------ linear algebra
@njit(cache=True)
def cholesky(A):
    """Lower Cholesky factor of the SPD ``A``; ``ok`` False when not positive."""
    n = A.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return L, False
        L[j, j] = np.sqrt(d)
        for i in range(j + 1, n):
            v = A[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / L[j, j]
    return L, True


@njit(cache=True)
def chol_solve_into(L, y):
    """``y <- (L L^T)^-1 y`` in place (forward then back substitution)."""
    n = L.shape[0]
    for i in range(n):
        v = y[i]
        for k in range(i):
            v -= L[i, k] * y[k]
        y[i] = v / L[i, i]
    for i in range(n - 1, -1, -1):
        v = y[i]
        for k in range(i + 1, n):
            v -= L[k, i] * y[k]
        y[i] = v / L[i, i]


@njit(cache=True)
def chol_solve_vec(L, b):
    y = b.copy()
    chol_solve_into(L, y)
    return y


@njit(cache=True)
def chol_solve_mat(L, B):
    """``(L L^T)^-1 B`` for ``B`` of any memory layout (e.g. ``J.T``), column by
    column in one new array."""
    out = np.empty(B.shape)
    out[:, :] = B
    for j in range(B.shape[1]):
        chol_solve_into(L, out[:, j])
    return out


@njit(cache=True)
def matvec(A, x):
    out = np.zeros(A.shape[0])
    for i in range(A.shape[0]):
        v = 0.0
        for j in range(A.shape[1]):
            v += A[i, j] * x[j]
        out[i] = v
    return out


@njit(cache=True)
def affine(A, x, c):
    """``A x + c`` in one new array (each row's sum in column order, then ``+ c``)."""
    out = np.empty(A.shape[0])
    for i in range(A.shape[0]):
        v = 0.0
        for j in range(A.shape[1]):
            v += A[i, j] * x[j]
        out[i] = v + c[i]
    return out


@njit(cache=True)
def tmatvec(A, x):
    """``A^T x``."""
    return matvec(A.T, x)


@njit(cache=True)
def mm(A, B):
    """``A B`` for small matrices (any memory layout)."""
    out = np.zeros((A.shape[0], B.shape[1]))
    for i in range(A.shape[0]):
        for k in range(A.shape[1]):
            aik = A[i, k]
            for j in range(B.shape[1]):
                out[i, j] += aik * B[k, j]
    return out


@njit(cache=True)
def dot(a, b):
    acc = 0.0
    for i in range(a.size):
        acc += a[i] * b[i]
    return acc


@njit(cache=True)
def spd_solve_checked(GG, rhs):
    """``GG^-1 rhs`` as :func:`torquemin.methods.linalg.min_norm_residual` solves it:
    Cholesky, or, when ``GG`` is not positive definite or its Cholesky diagonal is below
    ``SINGULAR_RCOND`` of its largest, the damped system. Returns ``(x, status)``."""
    m = GG.shape[0]
    L, ok = cholesky(GG)
    if ok:
        dmin, dmax = np.inf, 0.0
        for i in range(m):
            d = L[i, i] * L[i, i]
            dmin, dmax = min(dmin, d), max(dmax, d)
        if dmin > SINGULAR_RCOND * dmax:
            return chol_solve_vec(L, rhs), STATUS_OK
    trace = 0.0
    for i in range(m):
        trace += GG[i, i]
    scale = max(trace, 1e-300)
    D = GG.copy()
    for i in range(m):
        D[i, i] += SINGULAR_DAMPING * scale
    L, ok = cholesky(D)
    return chol_solve_vec(L, rhs), STATUS_SINGULAR_DAMPED


@njit(cache=True)
def spd_inverse_checked(GG):
    """``GG^-1`` (damped as :func:`spd_solve_checked`), column by column."""
    m = GG.shape[0]
    out = np.empty((m, m))
    status = STATUS_OK
    for j in range(m):
        e = np.zeros(m)
        e[j] = 1.0
        col, status = spd_solve_checked(GG, e)
        out[:, j] = col
    return out, status


# ------------------------------------------------------------------ the Euler plant
@njit(cache=True)
def euler_step(q, qd, qdd, dt):
    """:meth:`torquemin.plants.base.EulerPlant.advance` (report eq. 9), the same
    arithmetic element by element: ``(q_next, qd_next, finite)``; ``finite`` false where
    a value is not finite (numpy raises at the overflow that makes one inside the
    simulation's errstate; the caller raises then)."""
    n = q.size
    q_next = np.empty(n)
    qd_next = np.empty(n)
    finite = True
    for i in range(n):
        q_next[i] = q[i] + qd[i] * dt + 0.5 * qdd[i] * dt * dt
        qd_next[i] = qd[i] + qdd[i] * dt
        finite = finite and np.isfinite(q_next[i]) and np.isfinite(qd_next[i])
    return q_next, qd_next, finite


# ------------------------------------------------------------------ planar arm
@njit(cache=True)
def _suffix2(A):
    """``T^T A T`` for ``T`` the lower-triangular matrix of ones (suffix sums)."""
    n = A.shape[0]
    B = A.copy()
    for i in range(n - 2, -1, -1):
        for j in range(n):
            B[i, j] += B[i + 1, j]
    for j in range(n - 2, -1, -1):
        for i in range(n):
            B[i, j] += B[i, j + 1]
    return B


@njit(cache=True)
def _suffix1(v):
    out = v.copy()
    for i in range(v.size - 2, -1, -1):
        out[i] += out[i + 1]
    return out


@njit(cache=True)
def _cumsum(v):
    out = np.empty(v.size)
    acc = 0.0
    for i in range(v.size):
        acc += v[i]
        out[i] = acc
    return out


@njit(cache=True)
def planar_configuration(q, K, inertia, lengths, mu, gx, gy):
    """Velocity-free part of the planar arm at ``q``: ``M, g, J, x`` and, for the
    velocity quadratic forms, ``K_sin[j, k] = K[j, k] sin(theta_j - theta_k)`` and
    ``l cos(theta)``, ``l sin(theta)``."""
    n = q.size
    theta = _cumsum(q)
    c, s = np.cos(theta), np.sin(theta)
    Mabs = np.empty((n, n))
    Ksin = np.empty((n, n))
    for j in range(n):
        for k in range(n):
            Mabs[j, k] = K[j, k] * (c[j] * c[k] + s[j] * s[k])
            Ksin[j, k] = K[j, k] * (s[j] * c[k] - c[j] * s[k])
        Mabs[j, j] += inertia[j]
    M = _suffix2(Mabs)
    g = _suffix1(mu * (gx * s - gy * c))
    lc, ls = lengths * c, lengths * s
    x = np.array([lc.sum(), ls.sum()])
    J = np.empty((2, n))
    J[0] = _suffix1(-ls)
    J[1] = _suffix1(lc)
    return M, g, J, x, Ksin, lc, ls


@njit(cache=True)
def planar_model(q, qd, K, inertia, lengths, mu, gx, gy):
    """:meth:`PlanarArm.snapshot`: ``M, S, g, J, h, x`` at ``(q, qd)`` (new arrays,
    :func:`_planar_model_into`'s arithmetic)."""
    n = q.size
    work = np.empty((3, max(n, 4), n))
    M, S = np.empty((n, n)), np.empty((n, n))
    g, J, x = np.empty(n), np.empty((2, n)), np.empty(2)
    _planar_model_into(q, qd, K, inertia, lengths, mu, gx, gy, work, M, S, g, J, x)
    c = work[2, 1]  # cos, sin of the absolute angles and their rates, left there
    s = work[2, 2]
    thetad = work[2, 3]
    h = np.zeros(2)
    for i in range(n):
        w = thetad[i] * thetad[i]
        h[0] -= (lengths[i] * c[i]) * w
        h[1] -= (lengths[i] * s[i]) * w
    return M, S, g, J, h, x


# ------------------------------------------------------------------ closed forms
@njit(cache=True)
def task_rhs(J, h, x, qd, start, disp, s, v, a, kp, kd):
    """``xdd_d + K_D (xd_d - J qd) + K_P (x_d - x) - h`` for the line reference ``x_d =
    start + disp s`` (:meth:`torquemin.core.problem.Problem.task_acceleration` minus
    ``h``)."""
    m = J.shape[0]
    n = J.shape[1]
    ev = np.empty(m)
    ep = np.empty(m)
    for i in range(m):
        vel = 0.0
        for j in range(n):
            vel += J[i, j] * qd[j]
        ev[i] = disp[i] * v - vel
        ep[i] = (start[i] + disp[i] * s) - x[i]
    b = np.empty(m)
    for i in range(m):
        fd = 0.0
        fp = 0.0
        for j in range(m):
            fd += kd[i, j] * ev[j]
            fp += kp[i, j] * ep[j]
        b[i] = disp[i] * a + (fd + fp) - h[i]
    return b


@njit(cache=True)
def preview_rows(J, h, x, qd, Jp, start, disp, s, v, a, a_preview, kp, kd, horizon):
    """The 2m task rows of MBP's preview QP for the line reference: :func:`task_rhs`,
    then ``disp d2s/dt2(t + T) - (J_+ - J) qd / T`` (``a_preview`` that ``d2s/dt2``,
    ``horizon`` = T [s])."""
    m = J.shape[0]
    n = J.shape[1]
    b = np.empty(2 * m)
    b[:m] = task_rhs(J, h, x, qd, start, disp, s, v, a, kp, kd)
    for i in range(m):
        dJqd = 0.0
        for k in range(n):
            dJqd += (Jp[i, k] - J[i, k]) * qd[k]
        b[m + i] = disp[i] * a_preview - dJqd / horizon
    return b


@njit(cache=True)
def torque_deviation(M, nvec, J, b, tau_ref, weight_sqrt):
    """:func:`torquemin.methods.linalg.min_torque_deviation`: ``min 0.5 (tau -
    tau_ref)^T W (tau - tau_ref)``, ``tau = M qdd + n``, ``J qdd = b``, through a
    Cholesky factor of ``M``. Returns ``(qdd, tau, status)``; status ``-1`` when ``M``
    is not positive definite."""
    n = M.shape[0]
    m = J.shape[0]
    L, ok = cholesky(M)
    if not ok:
        return np.full(n, np.nan), np.full(n, np.nan), -1
    Y = chol_solve_mat(L, J.T)  # M^-1 J^T
    GG = np.empty((m, m))
    rhs = np.empty(m)
    for i in range(m):
        for j in range(m):
            acc = 0.0
            for k in range(n):
                acc += Y[k, i] * Y[k, j] / (weight_sqrt[k] * weight_sqrt[k])
            GG[i, j] = acc
        acc = 0.0
        for k in range(n):
            acc += Y[k, i] * (nvec[k] - tau_ref[k])
        rhs[i] = b[i] + acc
    lam, status = spd_solve_checked(GG, rhs)
    qdd = np.empty(n)
    for k in range(n):
        acc = 0.0
        for i in range(m):
            acc += Y[k, i] * lam[i]
        qdd[k] = acc / (weight_sqrt[k] * weight_sqrt[k]) - (nvec[k] - tau_ref[k])
    chol_solve_into(L, qdd)
    return qdd, affine(M, qdd, nvec), status


@njit(cache=True)
def one_sample(M, S, g, qd, J, h, x, start, disp, s, v, a, kp, kd, mid, weight_sqrt,
               damping):
    """MTN, MTND and MTNB: :func:`one_sample_nonlinear` with the nonlinear torque ``S qd
    + g`` [N m]. Returns ``(qdd, tau, status)``."""
    return one_sample_nonlinear(M, affine(S, qd, g), qd, J, h, x, start, disp, s, v, a, kp,
                                kd, mid, weight_sqrt, damping)


@njit(cache=True)
def one_sample_nonlinear(M, nvec, qd, J, h, x, start, disp, s, v, a, kp, kd, mid,
                         weight_sqrt, damping):
    """MTN, MTND and MTNB from the nonlinear torque ``nvec`` [N m] (``S qd + g``, or
    Pinocchio's ``nle``): :func:`torque_deviation` for the task acceleration with
    feedback and ``tau_ref = mid - damping M qd``. Returns ``(qdd, tau, status)``."""
    n = M.shape[0]
    b = task_rhs(J, h, x, qd, start, disp, s, v, a, kp, kd)
    tau_ref = np.empty(n)
    for r in range(n):
        mq = 0.0
        for k in range(n):
            mq += M[r, k] * qd[k]
        tau_ref[r] = mid[r] - damping * mq
    return torque_deviation(M, nvec, J, b, tau_ref, weight_sqrt)


@njit(cache=True)
def preview_solve(M, S, g, J, qd, Mp, Sp, gp, Jp, b, horizon, wk, wp, damping):
    """MBP and MBPD (:func:`torquemin.methods.mbp.preview_qp` solved by
    :func:`torquemin.methods.linalg.min_norm_residual`) for the task rows ``b`` (2m),
    with ``wk, wp`` the square roots of the weights: returns ``(qdd, tau, tau_future,
    status)``. The block lower-triangular ``F`` is solved block by block with Cholesky
    factors of ``M`` and ``M_+``; status ``-1`` when one is not positive definite."""
    n = M.shape[0]
    m = J.shape[0]
    T = horizon
    Sd = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            Sd[i, j] = Sp[i, j] + damping * Mp[i, j]
    nvec = np.empty(n)
    e = np.empty(2 * n)
    for r in range(n):
        sq = 0.0
        mq = 0.0
        dq = 0.0
        for k in range(n):
            sq += S[r, k] * qd[k]
            mq += M[r, k] * qd[k]
            dq += Sd[r, k] * qd[k]
        nvec[r] = sq + g[r]
        e[r] = wk * (nvec[r] + damping * mq)
        e[n + r] = wp * (dq + gp[r])
    L, ok = cholesky(M)
    Lp, okp = cholesky(Mp)
    if not (ok and okp):
        return np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan), -1
    # X = G^T = F^-T A^T, column r of A^T is row r of A: (J, 0) for r < m, then (Jp - J,
    # Jp); the second block first, since the first's right-hand side needs it
    X = np.empty((2 * n, 2 * m))
    x1 = np.empty(n)
    x2 = np.empty(n)
    for r in range(2 * m):
        for k in range(n):
            x2[k] = 0.0 if r < m else Jp[r - m, k]
        chol_solve_into(Lp, x2)
        for k in range(n):
            x2[k] = x2[k] / wp
        for k in range(n):
            acc = 0.0
            for j in range(n):
                acc += Sd[j, k] * x2[j]
            a1 = J[r, k] if r < m else Jp[r - m, k] - J[r - m, k]
            x1[k] = a1 - (wp * T) * acc
        chol_solve_into(L, x1)
        for k in range(n):
            X[k, r] = x1[k] / wk
            X[n + k, r] = x2[k]
    GG = np.empty((2 * m, 2 * m))
    rhs = np.empty(2 * m)
    for i in range(2 * m):
        for j in range(2 * m):
            acc = 0.0
            for k in range(2 * n):
                acc += X[k, i] * X[k, j]
            GG[i, j] = acc
        acc = 0.0
        for k in range(2 * n):
            acc += X[k, i] * e[k]
        rhs[i] = b[i] + acc
    lam, status = spd_solve_checked(GG, rhs)
    z1 = np.empty(n)
    z2 = np.empty(n)
    for k in range(2 * n):
        acc = 0.0
        for i in range(2 * m):
            acc += X[k, i] * lam[i]
        if k < n:
            z1[k] = acc - e[k]
        else:
            z2[k - n] = acc - e[k]
    chol_solve_into(L, z1)
    for k in range(n):
        z1[k] = z1[k] / wk
    for r in range(n):
        acc = 0.0
        for k in range(n):
            acc += Sd[r, k] * z1[k]
        z2[r] = z2[r] - (wp * T) * acc
    chol_solve_into(Lp, z2)
    tau = np.empty(n)
    tau_future = np.empty(n)
    for r in range(n):
        z2[r] = z2[r] / wp
    for r in range(n):
        mz = 0.0
        pz = 0.0
        sv = 0.0
        for k in range(n):
            mz += M[r, k] * z1[k]
            pz += Mp[r, k] * z2[k]
            sv += Sp[r, k] * (qd[k] + T * z1[k])
        tau[r] = mz + nvec[r]
        tau_future[r] = (pz + sv) + gp[r]
    return z1, tau, tau_future, status


@njit(cache=True)
def planar_preview(q, qd, M, S, g, J, h, x, K, inertia, lengths, mu, gx, gy, start, disp,
                   s, v, a, a_preview, kp, kd, horizon, wk, wp, damping):
    """:func:`preview_solve` with the previewed planar model at ``(q + qd T, qd)``
    (:func:`planar_model`) and the task rows for the line reference computed here."""
    Mp, Sp, gp, Jp, hp, xp = planar_model(q + qd * horizon, qd, K, inertia, lengths, mu,
                                          gx, gy)
    b = preview_rows(J, h, x, qd, Jp, start, disp, s, v, a, a_preview, kp, kd, horizon)
    return preview_solve(M, S, g, J, qd, Mp, Sp, gp, Jp, b, horizon, wk, wp, damping)


@njit(cache=True)
def planar_preview_qp(q, qd, M, S, g, J, h, x, K, inertia, lengths, mu, gx, gy, start,
                      disp, s, v, a, a_preview, kp, kd, horizon, wk, wp, damping):
    """:func:`torquemin.methods.mbp.preview_qp` for a planar arm and a line: ``(F, e, A,
    b)`` and the previewed model ``(M_+, S_+, g_+, J_+, h_+, x_+)``."""
    n = M.shape[0]
    m = J.shape[0]
    T = horizon
    q_plus = q + qd * T
    Mp, Sp, gp, Jp, hp, xp = planar_model(q_plus, qd, K, inertia, lengths, mu, gx, gy)
    Sd = Sp + damping * Mp
    nk = matvec(S, qd) + g + damping * matvec(M, qd)
    F = np.zeros((2 * n, 2 * n))
    F[:n, :n] = wk * M
    F[n:, :n] = (wp * T) * Sd
    F[n:, n:] = wp * Mp
    e = np.empty(2 * n)
    e[:n] = wk * nk
    e[n:] = wp * (matvec(Sd, qd) + gp)
    A = np.zeros((2 * m, 2 * n))
    A[:m, :n] = J
    A[m:, :n] = Jp - J
    A[m:, n:] = Jp
    b = preview_rows(J, h, x, qd, Jp, start, disp, s, v, a, a_preview, kp, kd, T)
    return F, e, A, b, q_plus, Mp, Sp, gp, Jp, hp, xp


# ------------------------------------------------------------------ exact PTR
#: The scalar solvers of :mod:`torquemin.methods.ptr_scalar`, compiled.
minimise_on_interval = njit(cache=True)(ptr_scalar.minimise_on_interval)
least_violation_on_line = njit(cache=True)(ptr_scalar.least_violation_on_line)
active_set_newton = njit(cache=True)(ptr_scalar.active_set_newton)


@njit(cache=True)
def planar_ptr(q, qd, M, S, g, K, inertia, lengths, mu, gx, gy, dt, start, disp, s1, v1,
               a1, kp, velocity_feedback, lower, upper):
    """Exact PTR for a planar arm with ``n - m = 1`` (3 joints, position task): the
    same polynomial as :func:`torquemin.methods.ptr_exact.ptr_quartic`, here from the
    arm's closed form (``S(q, v) v`` and ``h(q, v)`` are linear in ``(T v)^2``
    elementwise), minimised by :func:`minimise_on_interval`. Returns
    ``(qdd, tau, tau_future, status)``."""
    n = q.size
    nvec = matvec(S, qd) + g
    q1 = q + qd * dt
    M1, g1, J1, x1, Ksin, lc, ls = planar_configuration(q1, K, inertia, lengths, mu, gx, gy)
    target = disp * v1
    if velocity_feedback:
        target = target + matvec(kp, (start + disp * s1) - x1)
    L, ok = cholesky(M)
    if not ok:
        return np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan), -1
    Y = chol_solve_mat(L, J1.T.copy())  # M^-1 J1^T
    E = dt * Y.T  # (2, n)
    r = target - matvec(J1, qd) + matvec(E, nvec)
    # tau_p = E^T (E E^T)^-1 r (minimum norm), N = unit normal of E's rows
    EE = mm(E, E.T)
    det = EE[0, 0] * EE[1, 1] - EE[0, 1] * EE[1, 0]
    y0 = (EE[1, 1] * r[0] - EE[0, 1] * r[1]) / det
    y1 = (EE[0, 0] * r[1] - EE[1, 0] * r[0]) / det
    tau_p = E[0] * y0 + E[1] * y1
    N = np.array([E[0, 1] * E[1, 2] - E[0, 2] * E[1, 1],
                  E[0, 2] * E[1, 0] - E[0, 0] * E[1, 2],
                  E[0, 0] * E[1, 1] - E[0, 1] * E[1, 0]])
    N = N / np.sqrt(dot(N, N))
    # the feasible segment of z
    lo, hi = -np.inf, np.inf
    for i in range(n):
        if abs(N[i]) < 1e-14:
            continue
        za, zb = (lower[i] - tau_p[i]) / N[i], (upper[i] - tau_p[i]) / N[i]
        lo, hi = max(lo, min(za, zb)), min(hi, max(za, zb))
    size = 1e-12 * max(1.0, abs(lo), abs(hi))
    status = STATUS_OK
    minimise = False
    if not hi >= lo - size:
        z0, _ = least_violation_on_line(tau_p, N, lower, upper)
        scale = 1.0
        status = STATUS_INFEASIBLE_RELAXED
    elif hi - lo <= size:
        z0, scale = 0.5 * (lo + hi), 1.0
    else:
        z0, scale = 0.5 * (lo + hi), 0.5 * (hi - lo)
        minimise = True
    # the polynomial e(u) = e0 + e1 u + e2 u^2 of the weighted future-torque residual
    w0 = qd + dt * chol_solve_vec(L, tau_p + N * z0 - nvec)
    dvec = (dt * scale) * chol_solve_vec(L, N)
    L1, ok1 = cholesky(M1)
    if not ok1:
        return np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan), -1
    JMinv = chol_solve_mat(L1, J1.T.copy()).T  # J1 M1^-1, (2, n)
    span = upper - lower
    mid = 0.5 * (upper + lower)
    G = JMinv * span  # J1 M1^-1 sqrt(W)^-1
    Ginv, _ = spd_inverse_checked(mm(G, G.T))
    Kres = mm(G.T, Ginv)  # (n, 2)
    # Q(v) = Lq (T v)^2 with Lq = J1 M1^-1 T^T K_sin + [l cos; l sin]
    TK = _suffix1_rows(Ksin)
    Lq = mm(JMinv, TK)
    Lq[0] += lc
    Lq[1] += ls
    tw, td = _cumsum(w0), _cumsum(dvec)
    rho0 = disp * a1 + matvec(JMinv, g1 - mid) + matvec(Lq, tw * tw)
    rho1 = 2.0 * matvec(Lq, tw * td)
    rho2 = matvec(Lq, td * td)
    e0, e1, e2 = matvec(Kres, rho0), matvec(Kres, rho1), matvec(Kres, rho2)
    u = 0.0
    if minimise:
        coef = np.array([0.5 * dot(e0, e0), dot(e0, e1), 0.5 * dot(e1, e1) + dot(e0, e2),
                         dot(e1, e2), 0.5 * dot(e2, e2)])
        u = minimise_on_interval(coef)
    tau = tau_p + N * (z0 + scale * u)
    if status != STATUS_INFEASIBLE_RELAXED:
        active = False
        for i in range(n):
            tau[i] = min(max(tau[i], lower[i]), upper[i])
            tol = ACTIVE_TOL * span[i]
            if tau[i] <= lower[i] + tol or tau[i] >= upper[i] - tol:
                active = True
        if active:
            status = STATUS_BOUND_ACTIVE
    tau_future = mid + (e0 + e1 * u + e2 * (u * u)) * span
    qdd = chol_solve_vec(L, tau - nvec)
    return qdd, tau, tau_future, status


@njit(cache=True)
def _suffix1_rows(A):
    """``T^T A`` (suffix sums down the rows)."""
    B = A.copy()
    for i in range(A.shape[0] - 2, -1, -1):
        B[i] += B[i + 1]
    return B


# ------------------------------------------------------------------ whole control steps
# One call per control step on the planar arm: the model at the state and the method
# together (the same kernels as above, called inside numba, so the arithmetic and the
# results are those of the two separate calls, bit for bit). The constants come packed
# in two float64 arrays (see torquemin.methods.fast.FastContext.packed): ``arm`` =
# (K (n*n), inertia, lengths, mu (n each), gx, gy) and ``line`` = (start (2), disp (2),
# kp (4), kd (4), mid, weight_sqrt, lower, upper (n each), the duration [s], the timing
# LINE_GIVEN or LINE_BANG_BANG); the step is written into ``out`` = (qdd, tau,
# tau_future (n each), x (2), status): one array in, no tuple of arrays out, so the call
# from Python costs little. A bang-bang line's timing scalars are computed here from
# the time ``t`` (:func:`bang_bang_scalars`); for any other line Python passes them.
#: The line's timing scalars come from Python (LINE_GIVEN), or are computed in the
#: kernel from the time for a :class:`torquemin.core.trajectories.BangBangLine`
#: (LINE_BANG_BANG): in ``line`` here, in ``consts[BC_LINE_TIMING]`` below.
LINE_GIVEN, LINE_BANG_BANG = 0.0, 1.0


@njit(cache=True)
def bang_bang_scalars(T, t):
    """:func:`torquemin.methods.fast.line_scalars` of a
    :class:`~torquemin.core.trajectories.BangBangLine` of duration ``T`` [s] at ``t``
    [s]: ``(s, ds/dt, d2s/dt2)``, the same branches and arithmetic."""
    if t < 0.0:
        return 0.0, 0.0, 0.0
    if t >= T:
        return 1.0, 0.0, 0.0
    tau = t / T
    if tau <= 0.5:
        s, ds, dds = 2 * (tau * tau), 4 * tau, 4.0
    else:
        r = 1.0 - tau
        s, ds, dds = 1 - 2 * (r * r), 4 * r, -4.0
    return s, ds / T, dds / (T * T)


@njit(cache=True)
def line_timing(line, at, t, s, v, a):
    """``(s, ds/dt, d2s/dt2)`` at ``t`` [s]: :func:`bang_bang_scalars` where the packed
    ``line`` says its timing is bang-bang (``line[at]`` the duration [s], ``line[at +
    1]`` LINE_GIVEN or LINE_BANG_BANG), else the given ``s, v, a``."""
    if line[at + 1] == LINE_BANG_BANG:
        return bang_bang_scalars(line[at], t)
    return s, v, a


@njit(cache=True)
def _timing_at(n):
    """Where the planar packed ``line`` keeps its duration and timing
    (:func:`line_timing`): after its 12 + 4 n constants."""
    return 12 + 4 * n


@njit(cache=True)
def _unpack_arm(arm, n):
    """``(K, inertia, lengths, mu, gx, gy)`` of the packed ``arm``."""
    nn = n * n
    return (arm[:nn].reshape((n, n)), arm[nn:nn + n], arm[nn + n:nn + 2 * n],
            arm[nn + 2 * n:nn + 3 * n], arm[nn + 3 * n], arm[nn + 3 * n + 1])


@njit(cache=True)
def _unpack(arm, line, n):
    K, inertia, lengths, mu, gx, gy = _unpack_arm(arm, n)
    start = line[0:2]
    disp = line[2:4]
    kp = line[4:8].reshape((2, 2))
    kd = line[8:12].reshape((2, 2))
    mid = line[12:12 + n]
    weight_sqrt = line[12 + n:12 + 2 * n]
    lower = line[12 + 2 * n:12 + 3 * n]
    upper = line[12 + 3 * n:12 + 4 * n]
    return K, inertia, lengths, mu, gx, gy, start, disp, kp, kd, mid, weight_sqrt, lower, upper


@njit(cache=True)
def _write(out, n, qdd, tau, tau_future, x, status):
    out[:n] = qdd
    out[n:2 * n] = tau
    out[2 * n:3 * n] = tau_future
    out[3 * n:3 * n + 2] = x
    out[3 * n + 2] = status


@njit(cache=True)
def control_one_sample(q, qd, arm, line, out, t, s, v, a, bounded, damping):
    """:func:`planar_model` then :func:`one_sample` (MTN, MTND, MTNB) at ``t`` [s]."""
    n = q.size
    s, v, a = line_timing(line, _timing_at(n), t, s, v, a)
    (K, inertia, lengths, mu, gx, gy, start, disp, kp, kd, mid, weight_sqrt, lower,
     upper) = _unpack(arm, line, n)
    M, S, g, J, h, x = planar_model(q, qd, K, inertia, lengths, mu, gx, gy)
    if not bounded:
        mid = np.zeros(n)
        weight_sqrt = np.ones(n)
    qdd, tau, status = one_sample(M, S, g, qd, J, h, x, start, disp, s, v, a, kp, kd, mid,
                                  weight_sqrt, damping)
    _write(out, n, qdd, tau, tau, x, status)


@njit(cache=True)
def control_preview(q, qd, arm, line, out, t, s, v, a, a_preview, horizon, wk, wp,
                    damping):
    """:func:`planar_model` then :func:`planar_preview` (MBP, MBPD) at ``t`` [s];
    ``a_preview`` is ``d2s/dt2`` at ``t + horizon``."""
    n = q.size
    s, v, a = line_timing(line, _timing_at(n), t, s, v, a)
    a_preview = line_timing(line, _timing_at(n), t + horizon, 0.0, 0.0, a_preview)[2]
    (K, inertia, lengths, mu, gx, gy, start, disp, kp, kd, mid, weight_sqrt, lower,
     upper) = _unpack(arm, line, n)
    M, S, g, J, h, x = planar_model(q, qd, K, inertia, lengths, mu, gx, gy)
    qdd, tau, tau_future, status = planar_preview(
        q, qd, M, S, g, J, h, x, K, inertia, lengths, mu, gx, gy, start, disp, s, v, a,
        a_preview, kp, kd, horizon, wk, wp, damping)
    _write(out, n, qdd, tau, tau_future, x, status)


@njit(cache=True)
def control_ptr(q, qd, arm, line, out, dt, t, s1, v1, a1, velocity_feedback):
    """:func:`planar_model` then :func:`planar_ptr` (exact PTR, 3 joints) at ``t`` [s];
    ``s1, v1, a1`` the timing scalars at ``t + dt``."""
    n = q.size
    s1, v1, a1 = line_timing(line, _timing_at(n), t + dt, s1, v1, a1)
    (K, inertia, lengths, mu, gx, gy, start, disp, kp, kd, mid, weight_sqrt, lower,
     upper) = _unpack(arm, line, n)
    M, S, g, J, h, x = planar_model(q, qd, K, inertia, lengths, mu, gx, gy)
    qdd, tau, tau_future, status = planar_ptr(
        q, qd, M, S, g, K, inertia, lengths, mu, gx, gy, dt, start, disp, s1, v1, a1, kp,
        velocity_feedback, lower, upper)
    _write(out, n, qdd, tau, tau_future, x, status)


# ------------------------------------------------------------------ bounded preview
# The bounded preview family (mbpb, mbpbd, mbpbr; torquemin.methods.mbpb): the QP of
# bounded_preview_qp with every option (N previewed samples, momentum and null-space
# damping, the terminal and posture rest terms, the joint-limit rows of
# torquemin.methods.limits), built here in loops (the same arithmetic as the numpy
# reference up to round-off; the null-space inertia with LU solves, as numpy's), and
# stage 1 of solve_bounded_preview solved by DAQP's C function (torquemin.kernels._daqp).
# Everything constant comes packed in one float64 array ``consts``
# (torquemin.methods.fast.bounded_constants): DAQP's settings struct (BC_SETTINGS
# words), the scalars (BC_* below, counted from there), six arrays of n (torque lower and
# upper [N m], the rest anchor q0 [rad], position lower and upper [rad], velocity limits
# [rad/s]), then the indices of the joints with a limit row (as floats; BC_JOINTS of
# them). The step is written into ``out`` = (qdd, tau, tau_future (n each), x (2),
# status): a status of BOUNDED_FALLBACK says stage 1 did not apply (the limits cannot all
# hold, or DAQP did not return an optimum): the caller then runs the numpy path, which
# relaxes.
BC_SETTINGS = 20
BC_HORIZON, BC_WK, BC_WF, BC_DAMPING, BC_NSD, BC_BOUND_PREVIEW = 20, 21, 22, 23, 24, 25
BC_TERMINAL, BC_REST, BC_REST_DAMPING, BC_REST_STIFFNESS, BC_DURATION = 26, 27, 28, 29, 30
BC_DT, BC_DECELERATION, BC_VELOCITY_FRACTION, BC_POSITION_MARGIN, BC_JOINTS = 31, 32, 33, 34, 35
BC_SAMPLES, BC_LINE_TIMING = 36, 37
BC_SCALARS = 38
#: ``consts[BC_LINE_TIMING]`` (LINE_GIVEN or LINE_BANG_BANG, above): the line's timing
#: scalars come from Python in ``line_now``, or are computed here from ``t =
#: line_now[0]`` and the duration ``BC_DURATION``.
#: ``out``'s status when stage 1 does not apply (the caller relaxes in numpy).
BOUNDED_FALLBACK = -2
#: DAQP's equality sense (torquemin.methods.qp.EQUALITY) and
#: torquemin.methods.qp.ACTIVE_MULTIPLIER.
_DAQP_EQUALITY = 5
_ACTIVE_MULTIPLIER = 1e-9


@njit(cache=True)
def _lu_solve_in_place(LU, X):
    """``X <- A^-1 X`` with ``LU`` holding ``A`` (overwritten by its factors): LU with
    partial pivoting, the algorithm of LAPACK's ``gesv`` that ``numpy.linalg.solve``
    calls (the pivot the largest magnitude in its column, the column below it scaled by
    the pivot's reciprocal), written out for small matrices (no copies to Fortran order,
    no workspace). Raises ``LinAlgError`` on an exactly singular ``A``, as numpy."""
    n = LU.shape[0]
    for k in range(n):
        p = k
        for i in range(k + 1, n):
            if abs(LU[i, k]) > abs(LU[p, k]):
                p = i
        if p != k:
            for j in range(n):
                tmp = LU[k, j]
                LU[k, j] = LU[p, j]
                LU[p, j] = tmp
            for j in range(X.shape[1]):
                tmp = X[k, j]
                X[k, j] = X[p, j]
                X[p, j] = tmp
        if LU[k, k] == 0.0:
            raise np.linalg.LinAlgError("Singular matrix")
        r = 1.0 / LU[k, k]
        for i in range(k + 1, n):
            LU[i, k] *= r
            for j in range(k + 1, n):
                LU[i, j] -= LU[i, k] * LU[k, j]
    for j in range(X.shape[1]):
        for i in range(n):
            v = X[i, j]
            for k in range(i):
                v -= LU[i, k] * X[k, j]
            X[i, j] = v
        for i in range(n - 1, -1, -1):
            v = X[i, j]
            for k in range(i + 1, n):
                v -= LU[i, k] * X[k, j]
            X[i, j] = v / LU[i, i]


@njit(cache=True)
def lu_solve(A, B):
    """``A^-1 B`` (:func:`_lu_solve_in_place` on copies)."""
    X = B.copy()
    _lu_solve_in_place(A.copy(), X)
    return X


@njit(cache=True)
def null_space_inertia(M, J):
    """:func:`torquemin.methods.mbpb.null_space_inertia`: ``M - J^T (J M^-1 J^T)^-1 J``
    [kg m^2] (LU solves, as numpy's; the products summed in numpy's order)."""
    n, m = M.shape[0], J.shape[0]
    X = np.empty((n, m))  # M^-1 J^T
    for i in range(n):
        for r in range(m):
            X[i, r] = J[r, i]
    _lu_solve_in_place(M.copy(), X)
    G = np.zeros((m, m))  # J M^-1 J^T
    for a in range(m):
        for k in range(n):
            jak = J[a, k]
            for b in range(m):
                G[a, b] += jak * X[k, b]
    Y = J.copy()  # (J M^-1 J^T)^-1 J
    _lu_solve_in_place(G, Y)
    out = np.zeros((n, n))  # J^T Y
    for i in range(n):
        for r in range(m):
            jri = J[r, i]
            for k in range(n):
                out[i, k] += jri * Y[r, k]
    for i in range(n):
        for k in range(n):
            out[i, k] = M[i, k] - out[i, k]
    return out


@njit(cache=True)
def _viability_upper(q, qd, upper, dt, A):
    """:func:`torquemin.methods.limits.viability_upper` for one joint."""
    room = upper - q - 0.5 * dt * qd
    vmax = (0.5 * (np.sqrt(A * A * dt * dt + 8.0 * A * max(room, 0.0)) - A * dt)
            + (2.0 / dt) * min(room, 0.0))
    return (vmax - qd) / dt


@njit(cache=True)
def limit_bounds(q, qd, dt, position_lower, position_upper, velocity, deceleration,
                 velocity_fraction, position_margin, joints):
    """:func:`torquemin.methods.limits.limit_rows`' bounds ``(lower, upper)``
    [rad/s^2] on the accelerations of ``joints``."""
    k = joints.size
    lower = np.empty(k)
    upper = np.empty(k)
    for r in range(k):
        i = joints[r]
        lower[r], upper[r] = joint_bounds(q[i], qd[i], dt, position_lower[i],
                                          position_upper[i], velocity[i], deceleration,
                                          True, velocity_fraction, position_margin)
    return lower, upper


@njit(cache=True)
def joint_bounds(q, qd, dt, position_lower, position_upper, velocity, A, braking,
                 velocity_fraction, position_margin):
    """One joint's ``(a_lo, a_hi)`` [rad/s^2] of
    :func:`torquemin.methods.limits.limit_rows`: the position box shrunk by the margin
    (its middle where narrower than twice it), the velocity box at
    ``velocity_fraction``, and with ``braking`` the braking bound of deceleration ``A``
    [rad/s^2], else the one-step position box."""
    lo = position_lower + position_margin
    hi = position_upper - position_margin
    if lo > hi:  # a box narrower than twice the margin: its middle
        lo = hi = 0.5 * (position_lower + position_upper)
    v = velocity_fraction * velocity
    if braking:
        up = _viability_upper(q, qd, hi, dt, A)
        down = _viability_upper(-q, -qd, -lo, dt, A)
    else:
        up = 2.0 * (hi - q - dt * qd) / (dt * dt)
        down = 2.0 * (-lo + q + dt * qd) / (dt * dt)
    return -min((v - (-qd)) / dt, down), min((v - qd) / dt, up)


@njit(cache=True)
def bounded_preview_core(q, qd, M, S, g, J, b0, Ms, Ss, gs, Js, xdd, t, consts, address,
                         out):
    """The bounded preview step at ``(q, qd)`` [rad, rad/s], time ``t`` [s], from the
    current model ``M, S, g, J``, the task row ``b0`` (``task_acceleration - h``), the
    previewed models ``Ms, Ss, gs, Js`` (N, ...) at ``q + qd j T`` and the reference
    accelerations ``xdd`` (N, m) at ``t + j T``, written into ``out`` (see above)."""
    n = M.shape[0]
    m = J.shape[0]
    N = Ms.shape[0]
    c = consts
    T, wkr, wf, d, nsd = c[BC_HORIZON], c[BC_WK], c[BC_WF], c[BC_DAMPING], c[BC_NSD]
    duration = c[BC_DURATION]
    base = BC_SCALARS
    tau_lo, tau_hi = c[base:base + n], c[base + n:base + 2 * n]
    q0 = c[base + 2 * n:base + 3 * n]
    settings = c[:BC_SETTINGS].copy()  # DAQP's own, per call (as daqp.solve builds it)
    joints = np.empty(int(c[BC_JOINTS]), dtype=np.int64)
    for k in range(joints.size):
        joints[k] = int(c[base + 6 * n + k])
    size = n * (N + 1)
    nk = matvec(S, qd) + g
    # ------------------------------------------------ the objective rows (F, e)
    ramps = np.zeros(N + 2)
    terminal_rows = 0
    if c[BC_TERMINAL] != 0.0:
        for j in range(1, N + 2):
            ramps[j] = (t + j * T - duration) / T
            if ramps[j] > 0:
                terminal_rows += 1
    rest = c[BC_REST] > 0 and t > duration
    total = size + n * terminal_rows + (n if rest else 0)
    F = np.zeros((total, size))
    e = np.zeros(total)
    wk, wp = np.sqrt(wkr), np.sqrt(wf)
    # MBP's two samples (preview_qp), written in place: S_+ + d M_+ and the products
    # in the reference's order
    M1, S1, g1 = Ms[0], Ss[0], gs[0]
    wpT = wp * T
    for i in range(n):
        Mqd = 0.0
        Spqd = 0.0
        for k in range(n):
            sp = S1[i, k] + d * M1[i, k]
            F[i, k] = wk * M[i, k]
            F[n + i, k] = wpT * sp
            F[n + i, n + k] = wp * M1[i, k]
            Mqd += M[i, k] * qd[k]
            Spqd += sp * qd[k]
        e[i] = wk * (nk[i] + d * Mqd)
        e[n + i] = wp * (Spqd + g1[i])
    MP = np.zeros((n, n))
    if nsd != 0.0 or rest:
        MP = null_space_inertia(M, J)
    if nsd != 0.0:
        MPp = null_space_inertia(Ms[0], Js[0])
        e[:n] += np.sqrt(wkr) * nsd * matvec(MP, qd)
        F[n:2 * n, :n] += (np.sqrt(wf) * T * nsd) * MPp
        e[n:2 * n] += np.sqrt(wf) * nsd * matvec(MPp, qd)
    for j in range(2, N + 1):
        Mj, Sj = Ms[j - 1], Ss[j - 1]
        Sd = Sj + d * Mj
        if nsd != 0.0:
            Sd = Sd + nsd * null_space_inertia(Mj, Js[j - 1])
        for i in range(j):
            F[j * n:(j + 1) * n, i * n:(i + 1) * n] = (wp * T) * Sd
        F[j * n:(j + 1) * n, j * n:(j + 1) * n] = wp * Mj
        e[j * n:(j + 1) * n] = wp * (matvec(Sd, qd) + gs[j - 1])
    row = size
    if terminal_rows:
        weight = c[BC_TERMINAL] * wf
        for j in range(1, N + 2):
            if not ramps[j] > 0:
                continue
            Mj = Ms[min(j, N) - 1]
            sw = np.sqrt(weight * min(1.0, ramps[j]))
            for i in range(j):
                F[row:row + n, i * n:(i + 1) * n] = sw * Mj
            e[row:row + n] = sw * matvec(Mj, qd) / T
            row += n
    if rest:
        ramp = min(1.0, (t - duration) / T)
        P = lu_solve(M, MP)
        trace = 0.0
        for i in range(n):
            trace += M[i, i]
        scaled = (np.sqrt(c[BC_REST] * ramp) * trace / n) * P
        F[row:row + n, :n] = scaled
        e[row:row + n] = matvec(scaled, c[BC_REST_DAMPING] * qd
                                + c[BC_REST_STIFFNESS] * (q - q0))
    # ------------------------------------------------ the rows (task; torque; limits)
    tasks = m * (N + 1)
    count = N + 1 if c[BC_BOUND_PREVIEW] != 0.0 else 1
    rows = tasks + n * count + joints.size
    C = np.zeros((rows, size))
    lower = np.empty(rows)
    upper = np.empty(rows)
    C[:m, :n] = J
    lower[:m] = b0
    prev = J
    for j in range(1, N + 1):
        Jj = Js[j - 1]
        dJ = Jj - prev
        for i in range(j):
            C[j * m:(j + 1) * m, i * n:(i + 1) * n] = dJ
        C[j * m:(j + 1) * m, j * n:(j + 1) * n] = Jj
        lower[j * m:(j + 1) * m] = xdd[j - 1] - matvec(dJ, qd) / T
        prev = Jj
    upper[:tasks] = lower[:tasks]
    for i in range(n):
        for k in range(n):
            C[tasks + i, k] = M[i, k]
        lower[tasks + i] = tau_lo[i] - nk[i]
        upper[tasks + i] = tau_hi[i] - nk[i]
    for j in range(1, count):
        r = tasks + j * n
        Mj, Sj, gj = Ms[j - 1], Ss[j - 1], gs[j - 1]
        for i in range(n):
            offset = 0.0
            for k in range(n):
                TS = T * Sj[i, k]
                for b in range(j):
                    C[r + i, b * n + k] = TS
                C[r + i, j * n + k] = Mj[i, k]
                offset += Sj[i, k] * qd[k]
            offset += gj[i]
            lower[r + i] = tau_lo[i] - offset
            upper[r + i] = tau_hi[i] - offset
    if joints.size:
        a_lo, a_hi = limit_bounds(q, qd, c[BC_DT], c[base + 3 * n:base + 4 * n],
                                  c[base + 4 * n:base + 5 * n], c[base + 5 * n:base + 6 * n],
                                  c[BC_DECELERATION], c[BC_VELOCITY_FRACTION],
                                  c[BC_POSITION_MARGIN], joints)
        r = tasks + n * count
        for k in range(joints.size):
            if not a_lo[k] <= a_hi[k]:  # the limits cannot all hold: relax in numpy
                out[3 * n + 2] = BOUNDED_FALLBACK
                return
            C[r + k, joints[k]] = 1.0
            lower[r + k] = a_lo[k]
            upper[r + k] = a_hi[k]
    # ------------------------------------------------ stage 1: DAQP
    H = mm(F.T, F)
    f = tmatvec(F, e)
    sense = np.zeros(rows, dtype=np.int32)
    sense[:tasks] = _DAQP_EQUALITY
    z = np.empty(size)
    lam = np.empty(rows)
    flag, _ = quadprog(address, settings, H, f, C, upper, lower, sense, z, lam,
                       np.zeros(PROBLEM_WORDS, np.int64), np.zeros(RESULT_WORDS, np.int64))
    if not (flag == 1 or flag == 2 or flag == 4):
        out[3 * n + 2] = BOUNDED_FALLBACK
        return
    scale = 1.0
    for i in range(rows):
        scale = max(scale, abs(lam[i]))
    status = STATUS_OK
    for i in range(tasks, rows):
        if abs(lam[i]) > _ACTIVE_MULTIPLIER * scale:
            status = STATUS_BOUND_ACTIVE
    qdd = z[:n].copy()
    out[:n] = qdd
    out[n:2 * n] = matvec(M, qdd) + nk
    out[2 * n:3 * n] = matvec(Ms[0], z[n:2 * n]) + matvec(Ss[0], qd + T * qdd) + gs[0]
    out[3 * n + 2] = status


@njit(cache=True)
def _line_inputs(consts, line_now):
    """``(t, s, v, a, accel)``: the time [s], the line's timing scalars at ``t`` and its
    ``d2s/dt2`` at ``t + j T`` (``j = 1 .. N``), from ``line_now`` or, for a bang-bang
    line, computed here (``BC_LINE_TIMING``)."""
    N = int(consts[BC_SAMPLES])
    t = line_now[0]
    if consts[BC_LINE_TIMING] == LINE_BANG_BANG:
        T, horizon = consts[BC_DURATION], consts[BC_HORIZON]
        s, v, a = bang_bang_scalars(T, t)
        accel = np.empty(N)
        for j in range(1, N + 1):
            accel[j - 1] = bang_bang_scalars(T, t + j * horizon)[2]
        return t, s, v, a, accel
    return t, line_now[1], line_now[2], line_now[3], line_now[4:4 + N]


@njit(cache=True)
def _planar_previews(q, qd, K, inertia, lengths, mu, gx, gy, T, N):
    """The planar model at ``(q + qd j T, qd)``, ``j = 1 .. N``: ``Ms, Ss, gs, Js``."""
    n = q.size
    Ms, Ss = np.empty((N, n, n)), np.empty((N, n, n))
    gs, Js = np.empty((N, n)), np.empty((N, 2, n))
    for j in range(1, N + 1):
        Mj, Sj, gj, Jj, _, _ = planar_model(q + qd * (j * T), qd, K, inertia, lengths,
                                            mu, gx, gy)
        Ms[j - 1], Ss[j - 1], gs[j - 1], Js[j - 1] = Mj, Sj, gj, Jj
    return Ms, Ss, gs, Js


@njit(cache=True)
def planar_bounded_preview(q, qd, M, S, g, J, h, x, arm, line, consts, line_now, out,
                           address):
    """:func:`bounded_preview_core` on the planar arm following a line (the packed
    ``arm`` and ``line`` of the whole-control-step kernels), from its snapshot
    ``M, S, g, J, h, x``; ``line_now`` = ``(t [s], s, ds/dt, d2s/dt2)`` at ``t``, then
    the line's ``d2s/dt2`` at ``t + j T``, ``j = 1 .. N`` (only ``t`` for a bang-bang
    line, :func:`_line_inputs`)."""
    n = q.size
    t, s, v, a, accel = _line_inputs(consts, line_now)
    N = accel.size
    (K, inertia, lengths, mu, gx, gy, start, disp, kp, kd, mid, weight_sqrt, lower,
     upper) = _unpack(arm, line, n)
    b0 = task_rhs(J, h, x, qd, start, disp, s, v, a, kp, kd)
    Ms, Ss, gs, Js = _planar_previews(q, qd, K, inertia, lengths, mu, gx, gy,
                                      consts[BC_HORIZON], N)
    xdd = np.empty((N, 2))
    for j in range(N):
        xdd[j] = disp * accel[j]
    bounded_preview_core(q, qd, M, S, g, J, b0, Ms, Ss, gs, Js, xdd, t, consts, address,
                         out)
    out[3 * n:3 * n + 2] = x


@njit(cache=True)
def control_bounded_preview(q, qd, arm, line, consts, line_now, out, address):
    """:func:`planar_model` then :func:`planar_bounded_preview` (MBPB, MBPBD, MBPBR)."""
    n = q.size
    (K, inertia, lengths, mu, gx, gy, start, disp, kp, kd, mid, weight_sqrt, lower,
     upper) = _unpack(arm, line, n)
    M, S, g, J, h, x = planar_model(q, qd, K, inertia, lengths, mu, gx, gy)
    planar_bounded_preview(q, qd, M, S, g, J, h, x, arm, line, consts, line_now, out,
                           address)


@njit(cache=True)
def line_bounded_preview(q, qd, M, S, g, J, h, x, Ms, Ss, gs, Js, line, consts, line_now,
                         out, address):
    """:func:`bounded_preview_core` on any robot whose task error is ``x_d - x``,
    following a plain line: the task rows from the line here (``line`` = (start (m),
    displacement (m), K_P (m*m), K_D (m*m)); ``line_now`` as for
    :func:`planar_bounded_preview`), the previewed models ``Ms, Ss, gs, Js`` given."""
    m = J.shape[0]
    t, s, v, a, accel = _line_inputs(consts, line_now)
    N = accel.size
    start, disp = line[:m], line[m:2 * m]
    kp = line[2 * m:2 * m + m * m].reshape((m, m))
    kd = line[2 * m + m * m:2 * m + 2 * m * m].reshape((m, m))
    b0 = task_rhs(J, h, x, qd, start, disp, s, v, a, kp, kd)
    xdd = np.empty((N, m))
    for j in range(N):
        xdd[j] = disp * accel[j]
    bounded_preview_core(q, qd, M, S, g, J, b0, Ms, Ss, gs, Js, xdd, t, consts, address,
                         out)


# ------------------------------------------------------------------ mpc
# The per-step work of :mod:`torquemin.methods.mpc` on a planar arm following a plain
# bang-bang or quintic line (``kind`` 0 or 1): knots, the shifted nominal and the
# horizon QP, each the same arithmetic as its numpy reference (named in the docstring;
# the tests compare them). The method's tolerances come in as arguments (``eps`` is
# ``mpc.TIME_EPS``, ``growth`` ``mpc.KNOT_GROWTH``).
@njit(cache=True)
def mpc_knot_times(t, dt, duration, spacing, rest_knots, min_intervals, breakpoints,
                   first_spacing, far_spacing, near_span, growth, eps):
    """:func:`torquemin.methods.mpc.knot_times` [s] (a ``far_spacing`` below
    ``spacing`` is read as ``spacing``, as there)."""
    far_spacing = max(far_spacing, spacing)
    first = t + dt
    end = max(duration, first) + rest_knots * spacing
    span = end - first
    offsets = np.empty(16)
    count = 0
    total = 0.0
    step = min(first_spacing, spacing)
    while total < span - eps or count < min_intervals - 1:
        if count == offsets.size:
            grown = np.empty(2 * offsets.size)
            grown[:count] = offsets[:count]
            offsets = grown
        total += step
        offsets[count] = total
        count += 1
        step = min(step * growth, spacing if total < near_span - eps else far_spacing)
    sliding = first + offsets[:count]
    if count >= min_intervals:
        sliding = sliding[sliding <= end + eps]
    candidates = np.empty(breakpoints.size + 2)
    candidates[:breakpoints.size] = breakpoints
    candidates[breakpoints.size] = duration
    candidates[breakpoints.size + 1] = duration + rest_knots * spacing
    fixed = candidates[candidates > first + 0.5 * dt]
    if fixed.size:
        keep = np.ones(sliding.size, dtype=np.bool_)
        for i in range(sliding.size):
            near = np.inf
            for b in fixed:
                near = min(near, abs(sliding[i] - b))
            keep[i] = not near < 0.5 * dt
        sliding = sliding[keep]
    grid = np.unique(np.concatenate((sliding, fixed)))
    out = np.empty(grid.size + 2)
    out[0] = t
    out[1] = first
    out[2:] = grid
    return out


@njit(cache=True)
def line_position(start, disp, duration, kind, t):
    """``x_d(t)`` [m] of a plain line (``Line.sample``): ``kind`` 0 the bang-bang timing
    law, 1 the quintic."""
    if t < 0.0:
        return start.copy()
    if t >= duration:
        return start + disp
    tau = t / duration
    if kind == 0:
        if tau <= 0.5:
            s = 2 * (tau * tau)
        else:
            r = 1.0 - tau
            s = 1 - 2 * (r * r)
    else:
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    return start + disp * s


@njit(cache=True)
def mpc_condensed_maps(times):
    """:func:`torquemin.methods.mpc.condensed_maps`: ``(Bv, Bp)`` (K + 1, K)."""
    K = times.size - 1
    Bv = np.zeros((K + 1, K))
    Bp = np.zeros((K + 1, K))
    for j in range(K + 1):
        for i in range(min(j, K)):
            D = times[i + 1] - times[i]
            Bv[j, i] = D
            Bp[j, i] = D * (times[j] - times[i] - 0.5 * D)
    return Bv, Bp


@njit(cache=True)
def mpc_shifted_nominal(times, plan_times, plan_accelerations):
    """:func:`torquemin.methods.mpc.shifted_nominal` (K, n) [rad/s^2]."""
    P, n = plan_accelerations.shape
    area = np.zeros((P + 1, n))
    for k in range(P):
        D = plan_times[k + 1] - plan_times[k]
        for a in range(n):
            area[k + 1, a] = area[k, a] + plan_accelerations[k, a] * D
    K = times.size - 1
    out = np.empty((K, n))
    for a in range(n):
        at = np.interp(times, plan_times, area[:, a].copy())
        for i in range(K):
            out[i, a] = (at[i + 1] - at[i]) / (times[i + 1] - times[i])
    return out


@njit(cache=True)
def mpc_planar_step(t, q, qd, M0, S0, g0, plan_times, plan_accelerations, knot_args, arm,
                    start, disp, kind, tau_lower, tau_upper, Dt, apothem, tube_args,
                    block_first, has_previous, previous, jumps, breakpoints, equality,
                    trust, band, warm, address, settings, active, low, tol,
                    active_multiplier, linalg):
    """One warm step of :meth:`torquemin.methods.mpc.MPC` on a planar arm following a
    plain line, from the knots to DAQP's answer in one call, as the method's step makes
    it with the kernels above (:func:`mpc_knot_times`, :func:`mpc_shifted_nominal`,
    :func:`mpc_horizon_qp`, :func:`mpc_trust_rows`, the rows near binding as
    ``mpc.screened_rows``, :func:`torquemin.kernels._daqp.solve_screened`).
    ``knot_args`` = (dt, duration, knot_spacing, rest_knots, min_intervals,
    first_spacing, far_spacing, near_span, growth, eps); ``tube_args`` = (tube,
    tube_margin, knot_spacing, torque_rate, acceleration_weight, proximal_weight).
    Returns ``(times, z, lam, exitflag, first_active, tau, tau_future)``, ``tau`` =
    ``M0 z_0 + S0 qd + g0`` the step's torque and ``tau_future`` the plan's torque at the
    next knot [N m]; the caller takes the step only where ``exitflag`` is optimal (1, 2
    or 4) and else makes it the long way (relaxed QP)."""
    dt, duration, spacing, rest_knots, min_intervals = (knot_args[0], knot_args[1],
                                                        knot_args[2], knot_args[3],
                                                        int(knot_args[4]))
    times = mpc_knot_times(t, dt, duration, spacing, rest_knots, min_intervals,
                           breakpoints, knot_args[5], knot_args[6], knot_args[7],
                           knot_args[8], knot_args[9])
    nominal = mpc_shifted_nominal(times, plan_times, plan_accelerations)
    K, n = nominal.shape
    size = K * n
    # the trust region's rows written into the QP's spare rows (no copy of C)
    spare = (K - 1) * n if trust > 0 else 0
    H, f, C, lower, upper, sense, G, w, E, e0, radius, nb, nr, ng, extent = (
        _mpc_horizon_rows(q, qd, M0, S0, g0, nominal, times, arm, start, disp, duration,
                          kind, tau_lower, tau_upper, Dt, apothem, tube_args[0],
                          tube_args[1], tube_args[2], block_first, tube_args[3],
                          has_previous, previous, jumps, knot_args[9], equality,
                          tube_args[4], tube_args[5], spare))
    if trust > 0:
        rows = C.shape[0] - spare
        _fill_trust_rows(C, lower, upper, rows, mpc_condensed_maps(times)[1], nominal, trust)
        for j in range(2, K + 1):
            for a in range(n):
                extent[rows + (j - 2) * n + a] = j * n
    # the rows near binding at the linearisation point (mpc.screened_rows), each row's
    # value over its extent (the rest is zero)
    guess = nominal.ravel()
    keep = np.empty(C.shape[0], dtype=np.bool_)
    for i in range(C.shape[0]):
        value = 0.0
        for c in range(extent[i]):
            value += C[i, c] * guess[c]
        keep[i] = (abs(value - 0.5 * (upper[i] + lower[i]))
                   >= (1.0 - band) * (0.5 * (upper[i] - lower[i])))
        if warm.size == keep.size and warm[i] != 0.0:
            keep[i] = True
    z, lam, flag, iterations = solve_screened(address, settings, H, f, C, upper, lower,
                                              sense, keep, warm, equality, active, low,
                                              tol, linalg, extent)
    scale = max(np.abs(lam).max(), 1.0)
    first_active = False
    for i in range(nb + nr, nb + nr + n):
        if abs(lam[i]) > active_multiplier * scale:
            first_active = True
    tau = np.empty(n)
    tau_future = np.empty(n)
    for a in range(n):
        v = g0[a]
        for b in range(n):
            v += M0[a, b] * z[b] + S0[a, b] * qd[b]
        tau[a] = v
        u = w[n + a]
        for c in range(size):
            u += G[n + a, c] * z[c]
        tau_future[a] = u
    return times, z, lam, flag, first_active, tau, tau_future


@njit(cache=True)
def mpc_planar_control(t, q, qd, plan_times, plan_accelerations, knot_args, arm, start,
                       disp, kind, tau_lower, tau_upper, Dt, apothem, tube_args,
                       block_first, has_previous, previous, jumps, breakpoints, equality,
                       trust, band, warm, address, settings, active, low, tol,
                       active_multiplier, linalg):
    """:func:`mpc_planar_step` with the model at the state in the same call: the planar
    arm's ``M, S, g`` at ``(q, qd)`` from the packed ``arm`` (:func:`planar_model`, the
    snapshot's arithmetic), then the step. Returns its tuple and the task value ``x``
    (2,) [m] at the state."""
    K, inertia, lengths, mu, gx, gy = _unpack_arm(arm, q.size)
    M0, S0, g0, _, _, x = planar_model(q, qd, K, inertia, lengths, mu, gx, gy)
    times, z, lam, flag, first_active, tau, tau_future = mpc_planar_step(
        t, q, qd, M0, S0, g0, plan_times, plan_accelerations, knot_args, arm, start, disp,
        kind, tau_lower, tau_upper, Dt, apothem, tube_args, block_first, has_previous,
        previous, jumps, breakpoints, equality, trust, band, warm, address, settings,
        active, low, tol, active_multiplier, linalg)
    return times, z, lam, flag, first_active, tau, tau_future, x


@njit(cache=True)
def _fill_trust_rows(P, lower, upper, row0, Bp, nominal, trust):
    """The rows of :func:`mpc_trust_rows` written into ``P`` from row ``row0`` on (``P``
    zero there), with ``centre -+ trust`` into ``lower``, ``upper``."""
    K, n = nominal.shape
    for j in range(2, K + 1):
        for a in range(n):
            row = row0 + (j - 2) * n + a
            v = 0.0
            for i in range(j):
                P[row, i * n + a] = Bp[j, i]
                v += Bp[j, i] * nominal[i, a]
            lower[row], upper[row] = v - trust, v + trust


@njit(cache=True)
def mpc_trust_rows(times, nominal):
    """:func:`torquemin.methods.mpc.trust_rows`: ``(P, centre)``, ``P = Bp[2:] (x) I``
    ((K - 1) n, K n) and ``centre = P nominal`` [rad]."""
    K, n = nominal.shape
    Bv, Bp = mpc_condensed_maps(times)
    P = np.zeros(((K - 1) * n, K * n))
    centre, spare = np.zeros((K - 1) * n), np.zeros((K - 1) * n)
    _fill_trust_rows(P, centre, spare, 0, Bp, nominal, 0.0)
    return P, centre


@njit(cache=True)
def _ahead_rows_count(K, lower, upper, velocity):
    """How many rows :func:`mpc_ahead_limit_rows` has at ``K`` intervals."""
    rows = 0
    for a in range(lower.size):
        if np.isfinite(velocity[a]):
            rows += 1
        if np.isfinite(lower[a]) or np.isfinite(upper[a]):
            rows += 1
    return (K - 1) * rows


@njit(cache=True)
def _fill_ahead_rows(L, lo, hi, row0, times, Bv, Bp, q, qd, lower, upper, velocity):
    """The rows of :func:`mpc_ahead_limit_rows` written into ``L``, ``lo``, ``hi`` from row
    ``row0`` on (``L`` zero there)."""
    K, n = times.size - 1, q.size
    row = row0
    for j in range(2, K + 1):
        for a in range(n):
            if np.isfinite(velocity[a]):
                for i in range(j):
                    L[row, i * n + a] = Bv[j, i]
                lo[row], hi[row] = -velocity[a] - qd[a], velocity[a] - qd[a]
                row += 1
    for j in range(2, K + 1):
        elapsed = times[j] - times[0]
        for a in range(n):
            if np.isfinite(lower[a]) or np.isfinite(upper[a]):
                for i in range(j):
                    L[row, i * n + a] = Bp[j, i]
                start = q[a] + elapsed * qd[a]
                lo[row], hi[row] = lower[a] - start, upper[a] - start
                row += 1


@njit(cache=True)
def mpc_ahead_limit_rows(times, q, qd, lower, upper, velocity):
    """:func:`torquemin.methods.mpc.ahead_limit_rows`: ``(L, lo, hi)``, the velocity
    rows then the position rows of the knots 2..K, knot by knot, joints with a finite
    limit only."""
    K, n = times.size - 1, q.size
    Bv, Bp = mpc_condensed_maps(times)
    count = _ahead_rows_count(K, lower, upper, velocity)
    L = np.zeros((count, K * n))
    lo, hi = np.empty(count), np.empty(count)
    _fill_ahead_rows(L, lo, hi, 0, times, Bv, Bp, q, qd, lower, upper, velocity)
    return L, lo, hi


@njit(cache=True)
def mpc_first_limit_rows(q, qd, M, nvec, tau_lower, tau_upper, dt, lower, upper, velocity,
                         velocity_fraction, position_margin, braking):
    """The knot-1 rows of :func:`torquemin.methods.mpc.with_joint_limits` on the current
    acceleration: ``(joints, a_lo, a_hi, box_lo, box_hi)``, the joints with a finite
    limit, their bounds [rad/s^2] with the braking bound (deceleration ``braking``
    times :func:`torquemin.methods.mpc.braking_capacity`; where a joint is no longer
    viable, its one-step boxes) and the one-step boxes alone, the arithmetic of
    :func:`torquemin.methods.limits.limit_rows`."""
    n = q.size
    Minv = np.linalg.inv(M)
    capacity = np.empty(n)
    for i in range(n):
        reach, bias = 0.0, 0.0
        for j in range(n):
            reach += abs(Minv[i, j]) * (0.5 * (tau_upper[j] - tau_lower[j]))
            bias += Minv[i, j] * (nvec[j] - 0.5 * (tau_upper[j] + tau_lower[j]))
        capacity[i] = max(reach - abs(bias), 1e-6)
    count = 0
    for i in range(n):
        if np.isfinite(lower[i]) or np.isfinite(upper[i]) or np.isfinite(velocity[i]):
            count += 1
    joints = np.empty(count, dtype=np.int64)
    a_lo, a_hi = np.empty(count), np.empty(count)
    box_lo, box_hi = np.empty(count), np.empty(count)
    r = 0
    for i in range(n):
        if not (np.isfinite(lower[i]) or np.isfinite(upper[i]) or np.isfinite(velocity[i])):
            continue
        A = braking * capacity[i]
        first_lo, first_hi = joint_bounds(q[i], qd[i], dt, lower[i], upper[i],
                                          velocity[i], A, True, velocity_fraction,
                                          position_margin)
        b_lo, b_hi = joint_bounds(q[i], qd[i], dt, lower[i], upper[i], velocity[i], A,
                                  False, velocity_fraction, position_margin)
        # a joint no longer viable with A brakes with A, not with more than it has
        first_lo, first_hi = min(first_lo, A), max(first_hi, -A)
        if first_lo > first_hi:  # the one-step boxes alone
            first_lo, first_hi = b_lo, b_hi
        joints[r] = i
        a_lo[r], a_hi[r], box_lo[r], box_hi[r] = first_lo, first_hi, b_lo, b_hi
        r += 1
    return joints, a_lo, a_hi, box_lo, box_hi


@njit(cache=True)
def mpc_complete(C, lower, upper, sense, times, q, qd, M, nvec, tau_lower, tau_upper, dt,
                 position_lower, position_upper, velocity, velocity_fraction,
                 position_margin, braking, limits, nominal, trust):
    """:meth:`torquemin.methods.mpc.CompiledHorizon.complete` in one allocation: the QP's
    rows ``C`` with, where ``limits``, the joint-limit rows of
    :func:`torquemin.methods.mpc.with_joint_limits` (knot 1's from
    :func:`mpc_first_limit_rows`, then :func:`mpc_ahead_limit_rows`' with the margins)
    and, where ``trust > 0`` [rad], the trust region's (:func:`mpc_trust_rows`) after
    them. Returns ``(C, lower, upper, sense, first_rows, limit_rows, trust_rows, box_lo,
    box_hi)``."""
    K, n = times.size - 1, q.size
    rows, size = C.shape
    Bv, Bp = mpc_condensed_maps(times)
    joints = np.zeros(0, dtype=np.int64)
    a_lo, a_hi = np.zeros(0), np.zeros(0)
    box_lo, box_hi = np.zeros(0), np.zeros(0)
    lo = position_lower + position_margin
    hi = position_upper - position_margin
    v = velocity_fraction * velocity
    ahead = 0
    if limits:
        joints, a_lo, a_hi, box_lo, box_hi = mpc_first_limit_rows(
            q, qd, M, nvec, tau_lower, tau_upper, dt, position_lower, position_upper,
            velocity, velocity_fraction, position_margin, braking)
        ahead = _ahead_rows_count(K, lo, hi, v)
    first = joints.size
    trusted = (K - 1) * n if trust > 0 else 0
    total = rows + first + ahead + trusted
    C2 = np.zeros((total, size))
    C2[:rows] = C
    lower2, upper2 = np.empty(total), np.empty(total)
    lower2[:rows], upper2[:rows] = lower, upper
    sense2 = np.zeros(total, dtype=sense.dtype)
    sense2[:rows] = sense
    for r in range(first):
        C2[rows + r, joints[r]] = 1.0
        lower2[rows + r], upper2[rows + r] = a_lo[r], a_hi[r]
    if ahead:
        _fill_ahead_rows(C2, lower2, upper2, rows + first, times, Bv, Bp, q, qd, lo, hi, v)
    if trusted:
        _fill_trust_rows(C2, lower2, upper2, rows + first + ahead, Bp, nominal, trust)
    return (C2, lower2, upper2, sense2, first, first + ahead, trusted, box_lo, box_hi)


@njit(cache=True)
def mpc_moved(times, z, nominal):
    """``max |Bp (z - nominal)|`` [rad] (the trust test of ``MPC.reference_step``)."""
    K, n = nominal.shape
    Bv, Bp = mpc_condensed_maps(times)
    moved = 0.0
    for j in range(K + 1):
        for a in range(n):
            v = 0.0
            for i in range(K):
                v += Bp[j, i] * (z[i * n + a] - nominal[i, a])
            moved = max(moved, abs(v))
    return moved


@njit(cache=True)
def _suffix2_pair(A, B, n):
    """``T^T A T`` and ``T^T B T`` in place on the leading (n, n) blocks (``T`` the
    lower-triangular ones: suffix sums over the rows, then over the columns)."""
    for i in range(n - 2, -1, -1):
        for j in range(n):
            A[i, j] += A[i + 1, j]
            B[i, j] += B[i + 1, j]
    for j in range(n - 2, -1, -1):
        for i in range(n):
            A[i, j] += A[i, j + 1]
            B[i, j] += B[i, j + 1]


@njit(cache=True)
def _planar_model_into(q, qd, K, inertia, lengths, mu, gx, gy, work, M, S, g, J, x):
    """:func:`planar_model`'s ``M, S, g, J, x`` written into the given arrays, the same
    arithmetic, no allocation (``work`` (2, n, n) and (4, n) scratch: ``work[0]``)."""
    n = q.size
    A = work[0]
    B = work[1]
    theta = work[2, 0]
    c = work[2, 1]
    s = work[2, 2]
    thetad = work[2, 3]
    acc = 0.0
    accd = 0.0
    for i in range(n):
        acc += q[i]
        accd += qd[i]
        theta[i] = acc
        thetad[i] = accd
    for i in range(n):
        c[i] = np.cos(theta[i])
        s[i] = np.sin(theta[i])
    for j in range(n):
        for k in range(n):
            A[j, k] = K[j, k] * (c[j] * c[k] + s[j] * s[k])
            B[j, k] = K[j, k] * (s[j] * c[k] - c[j] * s[k]) * thetad[k]
        A[j, j] += inertia[j]
    _suffix2_pair(A, B, n)
    x[0] = 0.0
    x[1] = 0.0
    for i in range(n):
        M[i] = A[i]
        S[i] = B[i]
        g[i] = mu[i] * (gx * s[i] - gy * c[i])
        x[0] += lengths[i] * c[i]
        x[1] += lengths[i] * s[i]
        J[0, i] = -(lengths[i] * s[i])
        J[1, i] = lengths[i] * c[i]
    for i in range(n - 2, -1, -1):
        g[i] += g[i + 1]
        J[0, i] += J[0, i + 1]
        J[1, i] += J[1, i + 1]


@njit(cache=True)
def _planar_derivatives_into(q, qd, qdd, K, inertia, lengths, mu, gx, gy, work, M, S, g, J,
                             x, Dq, Dv, tau):
    """:func:`_planar_model_into` and the inverse dynamics at ``qdd`` with its
    derivatives (:meth:`torquemin.robots.planar.PlanarArm.inverse_dynamics_derivatives`,
    the same closed form) written into ``tau`` (n,) [N m], ``Dq`` (n, n) [N m/rad] and
    ``Dv`` (n, n) [N m s/rad]."""
    n = q.size
    _planar_model_into(q, qd, K, inertia, lengths, mu, gx, gy, work, M, S, g, J, x)
    c = work[2, 1]  # cos and sin of the absolute angles, left by _planar_model_into
    s = work[2, 2]
    omega = work[2, 3]
    alpha = np.empty(n)
    acc = 0.0
    for i in range(n):
        acc += qdd[i]
        alpha[i] = acc
    for j in range(n):
        row = 0.0
        for k in range(n):
            sin_jk = s[j] * c[k] - c[j] * s[k]
            cos_jk = c[j] * c[k] + s[j] * s[k]
            value = K[j, k] * (sin_jk * alpha[k] - cos_jk * omega[k] * omega[k])
            Dq[j, k] = value
            if k != j:
                row += value
            Dv[j, k] = 2.0 * K[j, k] * sin_jk * omega[k]
        Dq[j, j] = -row + mu[j] * (gx * c[j] + gy * s[j])
    _suffix2_pair(Dq, Dv, n)
    for r in range(n):
        v = g[r]
        for k in range(n):
            v += M[r, k] * qdd[k] + S[r, k] * qd[k]
        tau[r] = v


@njit(cache=True)
def planar_inverse_dynamics_derivatives(q, qd, qdd, K, inertia, lengths, mu, gx, gy):
    """``(tau, dtau_dq, dtau_dqd)`` of the planar arm (:func:`_planar_derivatives_into`)
    as new arrays."""
    n = q.size
    work = np.empty((3, max(n, 4), n))
    M, S = np.empty((n, n)), np.empty((n, n))
    g, J, x = np.empty(n), np.empty((2, n)), np.empty(2)
    Dq, Dv, tau = np.empty((n, n)), np.empty((n, n)), np.empty(n)
    _planar_derivatives_into(q, qd, qdd, K, inertia, lengths, mu, gx, gy, work, M, S, g, J,
                             x, Dq, Dv, tau)
    return tau, Dq, Dv


@njit(cache=True)
def _crossing(a, b, jumps, eps):
    for j in jumps:
        if a + eps < j <= b + eps:
            return True
    return False


@njit(cache=True)
def mpc_horizon_qp(q, qd, M0, S0, g0, nominal, times, arm, start, disp, duration, kind,
                   tau_lower, tau_upper, Dt, apothem, tube, tube_margin, spacing,
                   block_first, torque_rate, has_previous, previous, jumps, eps, equality,
                   acceleration_weight, proximal_weight):
    """:func:`_mpc_horizon_rows` without spare rows, as :func:`mpc_assemble` returns it."""
    (H, f, C, lower, upper, sense, G, w, E, e0, radius, nb, nr,
     ng, _) = _mpc_horizon_rows(q, qd, M0, S0, g0, nominal, times, arm, start, disp,
                                duration, kind, tau_lower, tau_upper, Dt, apothem, tube,
                                tube_margin, spacing, block_first, torque_rate,
                                has_previous, previous, jumps, eps, equality,
                                acceleration_weight, proximal_weight, 0)
    return H, f, C, lower, upper, sense, G, w, E, e0, radius, nb, nr, ng


@njit(cache=True)
def _mpc_horizon_rows(q, qd, M0, S0, g0, nominal, times, arm, start, disp, duration, kind,
                      tau_lower, tau_upper, Dt, apothem, tube, tube_margin, spacing,
                      block_first, torque_rate, has_previous, previous, jumps, eps,
                      equality, acceleration_weight, proximal_weight, spare):
    """:func:`torquemin.methods.mpc.horizon_qp` (without the trust region) for a planar
    arm and a plain line, the model at the knots by :func:`planar_model`, ``(M0, S0,
    g0)`` the snapshot's, with the acceleration and proximal terms of
    :func:`torquemin.methods.mpc.regularised` (``acceleration_weight``,
    ``proximal_weight``; 0: none): the model along the linearisation point and the
    inverse dynamics' derivatives there (:func:`_planar_derivatives_into`), the QP by
    :func:`_mpc_assemble_rows` (``spare`` zero rows after its own, and each row's
    extent)."""
    n = q.size
    m = 2
    K = times.size - 1
    Karm, inertia, lengths, mu, gx, gy = _unpack_arm(arm, n)
    Bv, Bp = mpc_condensed_maps(times)
    # the linearisation point and the model along it
    Ms = np.empty((K, n, n))
    Dqs = np.zeros((K, n, n))
    Dvs = np.zeros((K, n, n))
    taus = np.zeros((K, n))
    Js = np.empty((K, m, n))
    ebar = np.empty((K, m))
    Ms[0] = M0
    n0 = np.empty(n)
    for r in range(n):
        v = g0[r]
        for c in range(n):
            v += S0[r, c] * qd[c]
        n0[r] = v
    qb = np.empty(n)
    qdb = np.empty(n)
    work = np.empty((3, max(n, 4), n))
    Mj = np.empty((n, n))
    Sj = np.empty((n, n))
    gj = np.empty(n)
    x = np.empty(m)
    for j in range(1, K + 1):
        for a in range(n):
            v = 0.0
            p = 0.0
            for i in range(K):
                v += Bv[j, i] * nominal[i, a]
                p += Bp[j, i] * nominal[i, a]
            qdb[a] = qd[a] + v
            qb[a] = q[a] + (times[j] - times[0]) * qd[a] + p
        if j < K:
            _planar_derivatives_into(qb, qdb, nominal[j], Karm, inertia, lengths, mu, gx,
                                     gy, work, Ms[j], Sj, gj, Js[j - 1], x, Dqs[j], Dvs[j],
                                     taus[j])
        else:
            _planar_model_into(qb, qdb, Karm, inertia, lengths, mu, gx, gy, work, Mj, Sj,
                               gj, Js[j - 1], x)
        xd = line_position(start, disp, duration, kind, times[j])
        for d in range(m):
            ebar[j - 1, d] = x[d] - xd[d]
    return _mpc_assemble_rows(qd, n0, Ms, Dqs, Dvs, taus, Js, ebar, nominal, times,
                              duration, tau_lower, tau_upper, Dt, apothem, tube,
                              tube_margin, spacing, block_first, torque_rate, has_previous,
                              previous, jumps, eps, equality, acceleration_weight,
                              proximal_weight, spare)


@njit(cache=True)
def mpc_assemble(qd, n0, Ms, Dqs, Dvs, taus, Js, ebar, nominal, times, duration, tau_lower,
                 tau_upper, Dt, apothem, tube, tube_margin, spacing, block_first,
                 torque_rate, has_previous, previous, jumps, eps, equality,
                 acceleration_weight, proximal_weight):
    """:func:`_mpc_assemble_rows` without spare rows: ``(H, f, C, lower, upper, sense, G,
    w, E, e0, radius, block_rows, rest_rows, box_rows)``."""
    (H, f, C, lower, upper, sense, G, w, E, e0, radius, nb, nr,
     ng, _) = _mpc_assemble_rows(qd, n0, Ms, Dqs, Dvs, taus, Js, ebar, nominal, times,
                                 duration, tau_lower, tau_upper, Dt, apothem, tube,
                                 tube_margin, spacing, block_first, torque_rate,
                                 has_previous, previous, jumps, eps, equality,
                                 acceleration_weight, proximal_weight, 0)
    return H, f, C, lower, upper, sense, G, w, E, e0, radius, nb, nr, ng


@njit(cache=True)
def _mpc_assemble_rows(qd, n0, Ms, Dqs, Dvs, taus, Js, ebar, nominal, times, duration,
                       tau_lower, tau_upper, Dt, apothem, tube, tube_margin, spacing,
                       block_first, torque_rate, has_previous, previous, jumps, eps,
                       equality, acceleration_weight, proximal_weight, spare):
    """The QP of :func:`torquemin.methods.mpc.horizon_qp` (without the trust region,
    with the acceleration term ``acceleration_weight`` and the proximal term
    ``proximal_weight``) from the model along the linearisation point, for any robot:
    ``n0`` (n,) the nonlinear torque ``S qd + g``
    at the state [N m], ``Ms`` (K, n, n) the inertia at knots 0..K-1 (knot 0 the
    snapshot's), ``Dqs``, ``Dvs`` (K, n, n) and ``taus`` (K, n) the inverse dynamics'
    derivatives and value at the plan (rows 1..K-1; row 0 is not read), ``Js`` (K, m, n)
    the task Jacobians and ``ebar`` (K, m) the task errors ``x - x_d`` [m] at knots
    1..K. With ``e_i = tau_i - tau_0`` and ``c_l = e_l + D_l / 2`` the torque map is
    ``G_ii = M_i``, ``G_il = D_l (A_i - c_l B_i)`` below the diagonal (``A_i = Dv_i + e_i
    Dq_i``, ``B_i = Dq_i``: ``dtau/dqd Bv + dtau/dq Bp``); ``H`` and ``f`` from that
    structure with the suffix sums ``P^XY_l = sum_{j>l} D_j X_j^T Y_j``. ``C`` has
    ``spare`` zero rows after the QP's own (``lower``, ``upper`` and ``sense`` 0 there),
    for a caller's rows. Returns ``(H, f, C, lower, upper, sense, G, w, E, e0, radius,
    block_rows, rest_rows, box_rows, extent)``: row ``r`` of ``C`` is zero from column
    ``extent[r]`` on (a knot's rows reach only the intervals before it; ``size`` on the
    spare rows)."""
    n = qd.size
    m = Js.shape[1]
    K = times.size - 1
    size = K * n
    D = times[1:] - times[:-1]
    Bv, Bp = mpc_condensed_maps(times)
    centre = np.empty(K)  # c_l
    A = np.zeros((K, n, n))
    B = np.zeros((K, n, n))
    posture = times[0] < duration - eps  # past the end: the posture's effect dropped
    for i in range(K):
        e = times[i] - times[0]
        centre[i] = e + 0.5 * D[i]
        if i > 0 and not posture:
            for r in range(n):
                for c in range(n):
                    A[i, r, c] = Dvs[i, r, c]
        elif i > 0:
            for r in range(n):
                for c in range(n):
                    A[i, r, c] = Dvs[i, r, c] + e * Dqs[i, r, c]
                    B[i, r, c] = Dqs[i, r, c]
    # torques tau = G z + w, w_i = tau_bar_i - (G abar)_i (w_0 = n0: tau_0 is exact)
    G = np.zeros((size, size))
    w = np.empty(size)
    for i in range(K):
        for r in range(n):
            for c in range(n):
                G[i * n + r, i * n + c] = Ms[i, r, c]
            for l in range(i):
                for c in range(n):
                    G[i * n + r, l * n + c] = D[l] * (A[i, r, c] - centre[l] * B[i, r, c])
            if i == 0:
                w[r] = n0[r]
            else:
                v = 0.0
                for c in range((i + 1) * n):
                    v += G[i * n + r, c] * nominal[c // n, c % n]
                w[i * n + r] = taus[i, r] - v
    # H = G^T W G, f = G^T W w (W = D_i per block), with the suffix sums over j > l:
    # H_ll = D_l M_l^T M_l + D_l^2 (PAA - c_l (PAB + PAB^T) + c_l^2 PBB),
    # H_il = D_i D_l (X_l - c_i Y_l) for i < l, X_l = A_l^T M_l + PAA - c_l PAB,
    # Y_l = B_l^T M_l + PAB^T - c_l PBB; f_l = D_l (M_l^T w_l + pA - c_l pB)
    H = np.zeros((size, size))
    f = np.zeros(size)
    PAA = np.zeros((n, n))
    PAB = np.zeros((n, n))
    PBB = np.zeros((n, n))
    pA = np.zeros(n)
    pB = np.zeros(n)
    X = np.empty((n, n))
    Y = np.empty((n, n))
    MM = np.empty((n, n))
    for l in range(K - 1, -1, -1):
        cl = centre[l]
        for r in range(n):
            for c in range(n):
                am = 0.0
                bm = 0.0
                mmv = 0.0
                for k in range(n):
                    am += A[l, k, r] * Ms[l, k, c]
                    bm += B[l, k, r] * Ms[l, k, c]
                    mmv += Ms[l, k, r] * Ms[l, k, c]
                X[r, c] = am + PAA[r, c] - cl * PAB[r, c]
                Y[r, c] = bm + PAB[c, r] - cl * PBB[r, c]
                MM[r, c] = mmv
        for r in range(n):
            for c in range(n):
                H[l * n + r, l * n + c] = D[l] * MM[r, c] + D[l] * D[l] * (
                    PAA[r, c] - cl * (PAB[r, c] + PAB[c, r]) + cl * cl * PBB[r, c])
            mw = 0.0
            for k in range(n):
                mw += Ms[l, k, r] * w[l * n + k]
            f[l * n + r] = D[l] * mw + D[l] * (pA[r] - cl * pB[r])
        for i in range(l):
            ci = centre[i]
            for r in range(n):
                for c in range(n):
                    v = D[i] * D[l] * (X[r, c] - ci * Y[r, c])
                    H[i * n + r, l * n + c] = v
                    H[l * n + c, i * n + r] = v
        # fold interval l into the suffix sums for the intervals before it
        for r in range(n):
            for c in range(n):
                aa = 0.0
                ab = 0.0
                bb = 0.0
                for k in range(n):
                    aa += A[l, k, r] * A[l, k, c]
                    ab += A[l, k, r] * B[l, k, c]
                    bb += B[l, k, r] * B[l, k, c]
                PAA[r, c] += D[l] * aa
                PAB[r, c] += D[l] * ab
                PBB[r, c] += D[l] * bb
            va = 0.0
            vb = 0.0
            for k in range(n):
                va += A[l, k, r] * w[l * n + k]
                vb += B[l, k, r] * w[l * n + k]
            pA[r] += D[l] * va
            pB[r] += D[l] * vb
    # (H is symmetric as built: MM, PAA, PBB and PAB + PAB^T are, term by term)
    if acceleration_weight > 0 or proximal_weight > 0:
        # regularised: (eps + rho) D_i / mean(D) on interval i's diagonal, rho's pull
        # towards the nominal in f
        trace = 0.0
        for k in range(size):
            trace += H[k, k]
        curvature = trace / size
        mean = np.mean(D)
        for i in range(K):
            for a in range(n):
                share = D[i] / mean
                H[i * n + a, i * n + a] += share * (acceleration_weight * curvature)
                if proximal_weight > 0:
                    pull = share * (proximal_weight * curvature)
                    H[i * n + a, i * n + a] += pull
                    f[i * n + a] -= pull * nominal[i, a]
    # task errors e_j = E_j z + e0_j, knots 1..K
    E = np.zeros((K * m, size))
    e0 = np.empty(K * m)
    for j in range(1, K + 1):
        for d in range(m):
            row = (j - 1) * m + d
            v = 0.0
            for i in range(j):
                for c in range(n):
                    coefficient = Js[j - 1, d, c] * Bp[j, i]
                    E[row, i * n + c] = coefficient
                    v += coefficient * nominal[i, c]
            e0[row] = ebar[j - 1, d] - v
    # the tube at knots 2..K
    sides = Dt.shape[0]
    radius = np.empty(K - 1)
    for j in range(2, K + 1):
        ramp = min(1.0, (times[j] - times[1]) / spacing)
        if times[j] >= duration - eps:
            ramp = 0.0
        radius[j - 2] = apothem * tube * (1.0 - tube_margin * ramp)
    # rest at the knots j >= 2 at or past the end of the motion
    rest_count = 0
    for j in range(2, K + 1):
        if times[j] >= duration - eps:
            rest_count += 1
    nr = rest_count * n
    # a_0 = a_1, but not once knot 2 is at rest (horizon_qp)
    block = block_first and not (K >= 2 and times[2] >= duration - eps)
    nb = n if block else 0
    # torque rows: the box (interval 1 dropped with block), then the rate rows
    box_count = K - 1 if block else K
    rate_free = np.zeros(max(K - 1, 0), dtype=np.bool_)
    rate_count = 0
    with_previous = False
    if torque_rate > 0:
        for i in range(K - 1):
            rate_free[i] = _crossing(times[i], times[i + 1], jumps, eps)
            if not rate_free[i]:
                rate_count += 1
        with_previous = has_previous and not _crossing(times[0] - D[0], times[0], jumps, eps)
    ng = n * (box_count + rate_count + (1 if with_previous else 0))
    nt = (K - 1) * sides
    rows = nb + nr + ng + nt
    C = np.zeros((rows + spare, size))
    lower = np.zeros(rows + spare)
    upper = np.zeros(rows + spare)
    sense = np.zeros(rows + spare, dtype=np.intc)
    extent = np.full(rows + spare, size, dtype=np.int64)
    for r in range(nb):
        C[r, r] = 1.0
        C[r, n + r] = -1.0
        extent[r] = 2 * n
    row = nb
    for j in range(2, K + 1):
        if times[j] >= duration - eps:
            for a in range(n):
                for i in range(K):
                    C[row, i * n + a] = Bv[j, i]
                lower[row] = -qd[a]
                upper[row] = -qd[a]
                row += 1  # (Bv[j, i] is zero for i >= j: extent as it is, size)
    for r in range(nb + nr):
        sense[r] = equality
    for i in range(K):
        if block and i == 1:
            continue
        for a in range(n):
            C[row, :(i + 1) * n] = G[i * n + a, :(i + 1) * n]
            lower[row] = tau_lower[a] - w[i * n + a]
            upper[row] = tau_upper[a] - w[i * n + a]
            extent[row] = (i + 1) * n
            row += 1
    if torque_rate > 0:
        if with_previous:
            for a in range(n):
                step = torque_rate * (0.5 * (tau_upper[a] - tau_lower[a])) * D[0]
                C[row, :n] = G[a, :n]
                lower[row] = previous[a] - step - w[a]
                upper[row] = previous[a] + step - w[a]
                extent[row] = n
                row += 1
        for i in range(K - 1):
            if rate_free[i]:
                continue
            for a in range(n):
                half = 0.5 * (tau_upper[a] - tau_lower[a])
                width = torque_rate * (D[i] * half)
                top = (i + 1) * n + a
                offset = w[top] - w[i * n + a]
                for c in range((i + 2) * n):
                    C[row, c] = G[top, c] - G[i * n + a, c]
                lower[row] = -width - offset
                upper[row] = width - offset
                extent[row] = (i + 2) * n
                row += 1
    for j in range(2, K + 1):
        for s in range(sides):
            te0 = 0.0
            for d in range(m):
                te0 += e0[(j - 1) * m + d] * Dt[s, d]
                for c in range(j * n):
                    C[row, c] += Dt[s, d] * E[(j - 1) * m + d, c]
            lower[row] = -radius[j - 2] - te0
            upper[row] = radius[j - 2] - te0
            extent[row] = j * n
            row += 1
    return H, f, C, lower, upper, sense, G, w, E, e0, radius, nb, nr, ng, extent
