"""Compiled (numba) kernels for URDF robots (Pinocchio): the frame terms of a snapshot
from the arrays Pinocchio leaves in its ``Data`` (:func:`snapshot_terms`), the exact PTR
step for ``n - m > 1`` (:func:`ptr_step`, and :func:`control_ptr` around it for a line)
and the whole control steps of MTN, MTND, MTNB
(:func:`control_one_sample_nle`), MBP, MBPD (:func:`control_preview`) and MBPB, MBPBD,
MBPBR (:func:`control_bounded_preview`). Imported through :func:`torquemin.kernels.compiled_urdf`
only. Each computes what the numpy reference code computes (the tests compare them).

Pinocchio's world-frame joint Jacobian ``J6`` (``data.J``, the spatial velocity at the
world origin, linear rows first) and its time derivative ``dJ6`` (``data.dJ``) give the
task frame's terms in ``LOCAL_WORLD_ALIGNED`` axes at the frame origin ``p`` [m]::

    J_lin = J6_lin - [p]x J6_ang           (v_p = v_o + w x p)
    h_lin = (dJ6 qd)_lin - p x (dJ6 qd)_ang + w x v_p     (classical acceleration)
    h_ang = (dJ6 qd)_ang,                  J_ang = J6_ang

which are what ``getFrameJacobian`` and ``getFrameClassicalAcceleration`` return (the
tests compare them to 1e-12).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from torquemin.kernels._active_set import active_set_newton as active_set_newton_loops
from torquemin.kernels._active_set import householder_qr, smallest_singular_value_bound
from torquemin.kernels._numba import (active_set_newton, chol_solve_mat, chol_solve_vec,
                                      cholesky, dot, line_bounded_preview, line_timing,
                                      matvec, mm, one_sample_nonlinear, preview_rows,
                                      preview_solve, spd_inverse_checked, tmatvec)
from torquemin.kernels._daqp import PROBLEM_WORDS, RESULT_WORDS, quadprog
from torquemin.kernels.constants import (ACTIVE_TOL, STATUS_BOUND_ACTIVE,
                                         STATUS_INFEASIBLE_RELAXED, STATUS_OK,
                                         STATUS_SOLVER_INEXACT)
from torquemin.kernels.scalar import EPS


@njit(cache=True)
def frame_jacobian(J6, p, m):
    """(m, n) task Jacobian in ``LOCAL_WORLD_ALIGNED`` axes from the world Jacobian
    ``J6`` (6, n) and the frame origin ``p`` (3,) [m]: ``m = 2`` (world x, y), 3
    (position) or 6 (position and orientation)."""
    J = np.empty((m, J6.shape[1]))
    frame_jacobian_into(J6, p, J)
    return J


@njit(cache=True)
def frame_jacobian_into(J6, p, J):
    """:func:`frame_jacobian` written into ``J`` (m, n), ``m`` its row count."""
    m = J.shape[0]
    for j in range(J6.shape[1]):
        wx, wy, wz = J6[3, j], J6[4, j], J6[5, j]
        lin0 = J6[0, j] + (wy * p[2] - wz * p[1])
        lin1 = J6[1, j] + (wz * p[0] - wx * p[2])
        J[0, j] = lin0
        J[1, j] = lin1
        if m >= 3:
            J[2, j] = J6[2, j] + (wx * p[1] - wy * p[0])
        if m == 6:
            J[3, j] = wx
            J[4, j] = wy
            J[5, j] = wz


@njit(cache=True)
def frame_jacobian_derivative(J6, dJ6, p, v, m):
    """(m, n) time derivative of :func:`frame_jacobian` along the velocity ``v``
    [rad/s] (``dJ6`` computed at ``v``): ``dJ_lin - [p]x dJ_ang - [p_dot]x J_ang``
    with ``p_dot = J_lin v``; what ``getFrameJacobianTimeVariation`` returns in
    ``LOCAL_WORLD_ALIGNED`` axes."""
    n = J6.shape[1]
    J = frame_jacobian(J6, p, 3)
    pd = np.zeros(3)
    for j in range(n):
        for i in range(3):
            pd[i] += J[i, j] * v[j]
    D = np.empty((m, n))
    for j in range(n):
        wx, wy, wz = J6[3, j], J6[4, j], J6[5, j]
        ax, ay, az = dJ6[3, j], dJ6[4, j], dJ6[5, j]
        D[0, j] = dJ6[0, j] + (ay * p[2] - az * p[1]) + (wy * pd[2] - wz * pd[1])
        D[1, j] = dJ6[1, j] + (az * p[0] - ax * p[2]) + (wz * pd[0] - wx * pd[2])
        if m >= 3:
            D[2, j] = dJ6[2, j] + (ax * p[1] - ay * p[0]) + (wx * pd[1] - wy * pd[0])
        if m == 6:
            D[3, j] = ax
            D[4, j] = ay
            D[5, j] = az
    return D


@njit(cache=True)
def frame_jacobian_derivative_into(J6, dJ6, p, v, out):
    """:func:`frame_jacobian_derivative` written into ``out`` (m, n)."""
    out[:, :] = frame_jacobian_derivative(J6, dJ6, p, v, out.shape[0])


@njit(cache=True)
def joint_jacobian_derivatives_into(J6, support, dJb):
    """``dJb[a]`` (6, n): the world joint Jacobian's time derivative along the unit
    velocity ``e_a``, from the Jacobian ``J6`` alone, for a robot whose joints all have
    one degree of freedom: column ``j`` is the spatial cross product ``J_a x J_j``
    where joint ``a`` supports joint ``j`` (``support[a, j]`` nonzero), else zero; what
    Pinocchio's ``data.dJ`` is after ``computeCoriolisMatrix(q, e_a)`` (``ov_j x J_j``,
    tests/test_ptr_urdf_kernel.py compares them)."""
    n = J6.shape[1]
    for a in range(n):
        vx, vy, vz, wx, wy, wz = J6[0, a], J6[1, a], J6[2, a], J6[3, a], J6[4, a], J6[5, a]
        for j in range(n):
            if support[a, j] == 0.0:
                for r in range(6):
                    dJb[a, r, j] = 0.0
                continue
            ux, uy, uz, ox, oy, oz = (J6[0, j], J6[1, j], J6[2, j], J6[3, j], J6[4, j],
                                      J6[5, j])
            # [v; w] x [u; o] = [w x u + v x o; w x o]
            dJb[a, 0, j] = (wy * uz - wz * uy) + (vy * oz - vz * oy)
            dJb[a, 1, j] = (wz * ux - wx * uz) + (vz * ox - vx * oz)
            dJb[a, 2, j] = (wx * uy - wy * ux) + (vx * oy - vy * ox)
            dJb[a, 3, j] = wy * oz - wz * oy
            dJb[a, 4, j] = wz * ox - wx * oz
            dJb[a, 5, j] = wx * oy - wy * ox


@njit(cache=True)
def snapshot_terms(Mu, J6, dJ6, p, R, qd, M, J, h, x):
    """The snapshot's frame terms from Pinocchio's ``Data`` after
    ``computeCoriolisMatrix``, ``crba`` and ``updateFramePlacement`` at ``(q, qd)``,
    written into the new arrays ``M`` (n, n), ``J`` (m, n), ``h`` (m,), ``x`` (m, or
    12 for a pose: the origin then ``R`` row by row). ``Mu``: ``data.M``, the upper
    triangle filled [kg m^2]; ``J6``, ``dJ6``: ``data.J``, ``data.dJ``; ``p``, ``R``:
    the frame's placement in the world [m]; ``qd`` [rad/s]; the task dimension ``m``
    (2, 3 or 6) is ``J``'s row count. (Filled in place: a numba call that returns
    arrays costs about 1 us per array, one that fills them a tenth of that.)"""
    n = qd.size
    m = J.shape[0]
    _symmetric_into(Mu, M)
    frame_jacobian_into(J6, p, J)
    _task_value_into(p, R, m, x)
    # the spatial acceleration at the world origin at qdd = 0, the angular velocity and
    # the frame origin's velocity
    # (as scalars: three small arrays cost more than these sums)
    a0 = a1 = a2 = a3 = a4 = a5 = 0.0
    w0 = w1 = w2 = 0.0
    v0 = v1 = v2 = 0.0
    for j in range(n):
        wx, wy, wz = J6[3, j], J6[4, j], J6[5, j]
        qj = qd[j]
        a0 += dJ6[0, j] * qj
        a1 += dJ6[1, j] * qj
        a2 += dJ6[2, j] * qj
        a3 += dJ6[3, j] * qj
        a4 += dJ6[4, j] * qj
        a5 += dJ6[5, j] * qj
        w0 += wx * qj
        w1 += wy * qj
        w2 += wz * qj
        v0 += (J6[0, j] + (wy * p[2] - wz * p[1])) * qj
        v1 += (J6[1, j] + (wz * p[0] - wx * p[2])) * qj
        v2 += (J6[2, j] + (wx * p[1] - wy * p[0])) * qj
    h[0] = a0 + (a4 * p[2] - a5 * p[1]) + (w1 * v2 - w2 * v1)
    h[1] = a1 + (a5 * p[0] - a3 * p[2]) + (w2 * v0 - w0 * v2)
    if m >= 3:
        h[2] = a2 + (a3 * p[1] - a4 * p[0]) + (w0 * v1 - w1 * v0)
    if m == 6:
        h[3] = a3
        h[4] = a4
        h[5] = a5


@njit(cache=True)
def state_terms(Mu, J6, dJ6, p, R, qd, m):
    """:func:`snapshot_terms` into new arrays: ``(M, J, h, x)`` for a task of
    dimension ``m`` (``x`` of 12 for a pose)."""
    n = qd.size
    M = np.empty((n, n))
    J = np.empty((m, n))
    h = np.empty(m)
    x = np.empty(12 if m == 6 else m)
    snapshot_terms(Mu, J6, dJ6, p, R, qd, M, J, h, x)
    return M, J, h, x


@njit(cache=True)
def _symmetric_into(Mu, M):
    """``M`` (n, n) the inertia from ``Mu``, Pinocchio's with its upper triangle filled."""
    n = Mu.shape[0]
    for i in range(n):
        for j in range(i, n):
            M[i, j] = Mu[i, j]
            M[j, i] = Mu[i, j]


@njit(cache=True)
def _task_value_into(p, R, m, x):
    """``x`` the task value of a task of dimension ``m``: the frame origin ``p`` [m]
    (its first ``m`` coordinates), for a pose (``m = 6``) then ``R`` row by row."""
    if m == 6:
        x[:3] = p
        for i in range(3):
            for j in range(3):
                x[3 + 3 * i + j] = R[i, j]
    else:
        for i in range(m):
            x[i] = p[i]


@njit(cache=True)
def knot_terms(Mu, dtau_dq, dtau_dv, tau_in, J6, p, R, dynamics, M, dq, dqd, tau, J, x):
    """One knot of a horizon's model (:meth:`torquemin.robots.pinocchio.PinocchioRobot.
    models_along`) from Pinocchio's ``Data`` after ``computeRNEADerivatives`` (or
    ``computeJointJacobians``) and ``updateFramePlacement``, written into ``J`` (m, n)
    and ``x`` (the task value, as :func:`snapshot_terms` writes it), and with
    ``dynamics`` into ``M`` (n, n, the inertia symmetrised) [kg m^2], ``dq`` and ``dqd``
    (n, n) the inverse dynamics' derivatives [N m/rad, N m s/rad] and ``tau`` (n,) the
    inverse dynamics [N m]."""
    m = J.shape[0]
    if dynamics:
        _symmetric_into(Mu, M)
        dq[:, :] = dtau_dq
        dqd[:, :] = dtau_dv
        tau[:] = tau_in
    frame_jacobian_into(J6, p, J)
    _task_value_into(p, R, m, x)


# ------------------------------------------------------------------ exact PTR, any robot
# The step of torquemin.methods.ptr.PTR._solve_exact for n - m > 1 (its set-up
# ptr_problem, the polynomial ptr_exact.ptr_quartic and the active-set Newton method)
# in one call, from the model at the state (M, n = S qd + g) and at the next
# configuration q_+ = q + qd dt (M_+, g_+, the world Jacobian J6 and the frame origin p,
# and the velocity-linear factors for the unit velocities e_a: S(q_+, e_a) and
# dJ6(q_+, e_a)). S(q_+, v) and Jdot(q_+, v) are linear in v, so these n evaluations
# give the quadratic form of any velocity (the reference evaluates them at the k + 1
# velocities it needs instead). The linear algebra is loops with no LAPACK call where
# the matrices have their usual rank: the minimum-norm solution and null space from a
# Householder QR (min_norm_and_null_space) and the active-set Newton method of
# torquemin.kernels._active_set, each handing a rank-deficient case to the
# reference's SVD-based code.
#
# ``mode``: -1: no warm start: return with ``out[3 n + 1] = 1`` after the set-up; 0:
# start from the warm torque if its projection onto the task set lies in
# the box, else return with ``out[3 n + 1] = 1`` (the caller solves the least-violation
# LP and calls again); 1: start from ``z_in`` (the LP's point, inside the box); 2: the
# box misses the task set: the torque is ``tau_p + N z_in`` (relaxed).
# ``out`` = (qdd, tau, tau_future (n each), status, need_lp, k, tau_p (n), N (n * n,
# row-major (n, k) in the first n k entries)); status -1: an inertia matrix is not
# positive definite.
@njit(cache=True)
def _symmetric(Mu):
    M = np.empty(Mu.shape)
    _symmetric_into(Mu, M)
    return M


@njit(cache=True)
def least_violation(address, settings, tau_p, N, lower, upper):
    """:func:`torquemin.methods.ptr.least_violation_daqp` in the kernel: the point ``z``
    of the task set ``tau_p + N z`` [N m] that needs the smallest scaling ``s`` of the
    box ``lower .. upper`` about its centre, by DAQP's proximal-point iterations on the
    LP (``settings`` from :func:`torquemin.kernels.daqp_proximal_settings`, the same
    rows and scaling as the Python function). Returns ``(z, s, ok)``; ``ok`` false when
    DAQP reports no optimum."""
    n, k = N.shape
    mid = 0.5 * (upper + lower)
    half = 0.5 * (upper - lower)
    z_scale = half.max()  # z = z_scale y: y and s of one size
    A = np.empty((2 * n, k + 1))
    for i in range(n):
        for j in range(k):
            A[i, j] = z_scale * N[i, j]
            A[n + i, j] = z_scale * N[i, j]
        A[i, k] = -half[i]
        A[n + i, k] = half[i]
    target = mid - tau_p
    up = np.empty(2 * n)
    lo = np.empty(2 * n)
    up[:n] = target
    up[n:] = 1e30  # DAQP's "no bound"
    lo[:n] = -1e30
    lo[n:] = target
    cost = np.zeros(k + 1)
    cost[k] = 1.0
    x = np.empty(k + 1)
    lam = np.empty(2 * n)
    flag, _ = quadprog(address, settings, np.zeros((k + 1, k + 1)), cost, A, up, lo,
                       np.zeros(2 * n, dtype=np.int32), x, lam,
                       np.zeros(PROBLEM_WORDS, np.int64), np.zeros(RESULT_WORDS, np.int64))
    return z_scale * x[:k], x[k], flag == 1 or flag == 2 or flag == 4


@njit(cache=True)
def min_norm_and_null_space(E, r):
    """The minimum-norm solution ``tau_p`` of ``E tau = r`` and an orthonormal basis
    ``N`` (n, k) of ``E``'s null space, for the (m, n) ``E`` of the PTR set-up
    (:func:`torquemin.methods.ptr.ptr_problem`, which takes both from one SVD). Here
    from a Householder QR of ``E^T``: the same ``tau_p`` to round-off and a basis of
    the same space (the step does not depend on which orthonormal basis). Unless a
    lower bound on ``R``'s smallest singular value
    (:func:`torquemin.kernels._active_set.smallest_singular_value_bound`) exceeds 1e3
    times the SVD's rank tolerance, the SVD decides the rank as in the reference."""
    m, n = E.shape
    ET = np.ascontiguousarray(E.T)
    Q = np.empty((n, n))
    R = np.empty((n, m))
    householder_qr(ET, n, m, Q, R)
    frob = np.sqrt((E * E).sum())
    tol = max(m, n) * EPS * frob
    if smallest_singular_value_bound(R, m) > 1e3 * tol:
        # E = R^T Q1^T: tau_p = Q1 R^-T r
        y = np.empty(m)
        for i in range(m):
            v = r[i]
            for j in range(i):
                v -= R[j, i] * y[j]
            y[i] = v / R[i, i]
        tau_p = np.zeros(n)
        for j in range(n):
            for i in range(m):
                tau_p[j] += Q[j, i] * y[i]
        return tau_p, Q[:, m:].copy()
    U, sv, Vt = np.linalg.svd(np.ascontiguousarray(E), full_matrices=True)
    tol = max(m, n) * EPS * sv.max()
    rank = 0
    for i in range(sv.size):
        if sv[i] > tol:
            rank += 1
    tau_p = np.zeros(n)
    for i in range(rank):
        c = 0.0
        for a in range(m):
            c += U[a, i] * r[a]
        c /= sv[i]
        for j in range(n):
            tau_p[j] += Vt[i, j] * c
    return tau_p, Vt[rank:].T.copy()


@njit(cache=True)
def ptr_step(qd, M, nvec, M1u, g1, J6, p, Sb, dJb, support, dt, x_d, xd_d, xdd_next, kp,
             velocity_feedback, lower, upper, tau_warm, mode, z_in, address, lp_settings,
             out):
    """The exact PTR step for ``n - m > 1`` (see the block comment above). ``M1u``:
    ``data.M`` at ``q_+`` (upper triangle); ``Sb`` (n, n, n), ``dJb`` (n, 6, n): the
    Coriolis matrix and ``data.dJ`` at ``(q_+, e_a)``, or with a (n, n) ``support``
    (one degree of freedom per joint) ``dJb`` is filled here from ``J6``
    (:func:`joint_jacobian_derivatives_into`); ``x_d``, ``xd_d`` [m, m/s] at
    ``t + dt``, ``xdd_next`` [m/s^2]; ``kp`` (m, m) [1/s]. With ``address`` (DAQP's C
    function, else 0) the least-violation LP is solved here (:func:`least_violation`,
    ``lp_settings``) and the step goes on from its point; ``need_lp`` is then set only
    when DAQP reports no optimum there."""
    n = qd.size
    m = x_d.size
    out[3 * n + 1] = 0.0
    if support.shape[0] > 0:  # dJb from J6 here, not copied from Pinocchio
        joint_jacobian_derivatives_into(J6, support, dJb)
    L, ok = cholesky(M)
    M1 = _symmetric(M1u)
    L1, ok1 = cholesky(M1)
    if not (ok and ok1):
        out[:3 * n] = np.nan
        out[3 * n] = -1.0
        return
    J1 = frame_jacobian(J6, p, m)
    # ------------------------------------------------ set-up (ptr.ptr_problem)
    target = xd_d.copy()
    if velocity_feedback:
        err = np.empty(m)
        for i in range(m):
            err[i] = x_d[i] - p[i]
        target = target + matvec(kp, err)
    Y = chol_solve_mat(L, J1.T.copy())  # M^-1 J1^T
    E = dt * Y.T  # (m, n)
    r = target - matvec(J1, qd) + matvec(E, nvec)
    tau_p, N = min_norm_and_null_space(E, r)
    k = N.shape[1]
    out[3 * n + 2] = k
    out[3 * n + 3:4 * n + 3] = tau_p
    for i in range(n):
        for j in range(k):
            out[4 * n + 3 + i * k + j] = N[i, j]
    # ------------------------------------------------ the start point
    need_lp = mode == -1  # no warm start: the LP's point is needed
    z0 = z_in.copy()
    if mode == 0:
        z0 = tmatvec(N, tau_warm - tau_p)
        tw = tau_p + matvec(N, z0)
        for i in range(n):
            if tw[i] < lower[i] or tw[i] > upper[i]:
                need_lp = True
    if need_lp:
        ok = False
        scaling = 0.0
        if address != 0:
            z0, scaling, ok = least_violation(address, lp_settings, tau_p, N, lower, upper)
        if not ok:  # the caller solves the LP
            out[3 * n + 1] = 1.0
            return
        mode = 2 if scaling > 1.0 else 1
    # ------------------------------------------------ the polynomial (ptr_exact.ptr_quartic)
    span = upper - lower
    mid = 0.5 * (upper + lower)
    scale = 0.5 * span.max()
    w0 = qd + dt * chol_solve_vec(L, tau_p + matvec(N, z0) - nvec)
    D = (dt * scale) * chol_solve_mat(L, N)  # (n, k)
    JMinv = chol_solve_mat(L1, J1.T.copy()).T.copy()  # J1 M1^-1, (m, n)
    G = JMinv * span  # J1 M1^-1 sqrt(W)^-1 (sqrt(W) = 1 / span)
    Ginv, _ = spd_inverse_checked(mm(G, G.T))
    Kres = mm(G.T, Ginv)  # (n, m)
    # the velocities a = w0, d_1 .. d_k as the rows of V, and T_a = J1 M1^-1 S(e_a) -
    # Jdot(e_a), so that J1 M1^-1 S(V_i) V_j - Jdot(V_i) V_j = sum_a V_i[a] T_a V_j
    V = np.empty((k + 1, n))
    V[0] = w0
    for i in range(k):
        V[i + 1] = D[:, i]
    P = np.zeros((k + 1, m, k + 1))
    for a in range(n):
        Ta = mm(JMinv, Sb[a]) - frame_jacobian_derivative(J6, dJb[a], p, _unit(n, a), m)
        TV = mm(Ta, V.T.copy())  # (m, k + 1)
        for i in range(k + 1):
            c = V[i, a]
            if c != 0.0:
                for row in range(m):
                    for j in range(k + 1):
                        P[i, row, j] += c * TV[row, j]
    R1 = np.empty((m, k))
    R2 = np.empty((m, k * k))
    for row in range(m):
        for i in range(k):
            R1[row, i] = P[0, row, 1 + i] + P[1 + i, row, 0]
            for j in range(k):
                R2[row, i * k + j] = 0.5 * (P[1 + i, row, 1 + j] + P[1 + j, row, 1 + i])
    rho0 = xdd_next + matvec(JMinv, g1 - mid)
    for row in range(m):
        rho0[row] += P[0, row, 0]
    e0 = matvec(Kres, rho0)
    E1 = mm(Kres, R1)
    E2 = mm(Kres, R2).reshape((n * k, k))  # E2[a, i, j] at [a k + i, j]
    # ------------------------------------------------ the minimiser
    u = np.zeros(k)
    converged = True
    status = STATUS_OK
    if mode == 2:
        status = STATUS_INFEASIBLE_RELAXED
        tau = tau_p + matvec(N, z0)
    else:
        tau0 = tau_p + matvec(N, z0)
        C = np.empty((2 * n, k))
        d = np.empty(2 * n)
        for i in range(n):
            for j in range(k):
                C[i, j] = N[i, j] * scale
                C[n + i, j] = -N[i, j] * scale
            d[i] = upper[i] - tau0[i]
            d[n + i] = tau0[i] - lower[i]
        e_scale = (np.sqrt(dot(e0, e0)) + np.sqrt((E1 * E1).sum())
                   + np.sqrt((E2 * E2).sum()))
        f_floor = 0.5 * (64 * EPS * e_scale) ** 2 + 1e-300
        u, converged, fallback = active_set_newton_loops(e0, E1, E2, C, d, u, f_floor, 100)
        if fallback:  # a working set dependent to round-off: the reference decides
            u, converged = active_set_newton(e0, E1, E2, C, d, u, f_floor, 100)
        tau = tau_p + matvec(N, z0 + scale * u)
        active = False
        for i in range(n):
            tau[i] = min(max(tau[i], lower[i]), upper[i])
            tol_i = ACTIVE_TOL * span[i]
            if tau[i] <= lower[i] + tol_i or tau[i] >= upper[i] - tol_i:
                active = True
        if not converged:
            status = STATUS_SOLVER_INEXACT
        elif active:
            status = STATUS_BOUND_ACTIVE
    # the residual e(u) = e0 + E1 u + E2[u, u]: tau_future = mid + e / sqrt(W)
    e = e0 + matvec(E1, u)
    for a in range(n):
        acc = 0.0
        for i in range(k):
            for j in range(k):
                acc += E2[a * k + i, j] * u[i] * u[j]
        e[a] += acc
    out[:n] = chol_solve_vec(L, tau - nvec)
    out[n:2 * n] = tau
    out[2 * n:3 * n] = mid + e * span
    out[3 * n] = status


@njit(cache=True)
def control_ptr(Mu, nle, qd, M1u, g1, J6, p, Sb, dJb, support, dt, m, line, t, s, v, a,
                velocity_feedback, lower, upper, tau_warm, mode, z_in, address, lp_settings,
                out):
    """The exact PTR's whole control step for a line reference: :func:`ptr_step` with
    the model at the state from ``computeAllTerms``'s arrays (``Mu`` the inertia's upper
    triangle [kg m^2], ``nle`` = ``S qd + g`` [N m], all the step reads there), the
    reference at ``t + dt`` [s] from the packed ``line`` (its timing scalars there as
    :func:`line_timing` gives them) and its gain ``K_P``; the other arguments and
    ``out`` as :func:`ptr_step`'s."""
    n = qd.size
    s, v, a = line_timing(line, _timing_at(n, m), t + dt, s, v, a)
    start, disp, kp, _, _, _ = _unpack_line(line, n, m)
    x_d = start + s * disp
    xd_d = v * disp
    xdd_next = a * disp
    ptr_step(qd, _symmetric(Mu), nle, M1u, g1, J6, p, Sb, dJb, support, dt, x_d, xd_d,
             xdd_next, np.ascontiguousarray(kp), velocity_feedback, lower, upper, tau_warm,
             mode, z_in, address, lp_settings, out)


@njit(cache=True)
def _unit(n, a):
    e = np.zeros(n)
    e[a] = 1.0
    return e


# ------------------------------------------------------------------ whole control steps
# The model and the method in one call from the views of Pinocchio's Data
# (PinocchioRobot.model_views): no Snapshot, no array returned (``out`` is filled).
# ``line`` packs the constants: start (m), disp (m), kp (m m), kd (m m), mid (n),
# weight_sqrt (n), the duration [s] and the timing (LINE_GIVEN or LINE_BANG_BANG, as the
# planar arm's: a bang-bang line's timing scalars are computed here from the time).
@njit(cache=True)
def _unpack_line(line, n, m):
    start = line[0:m]
    disp = line[m:2 * m]
    kp = line[2 * m:2 * m + m * m].reshape((m, m))
    kd = line[2 * m + m * m:2 * m + 2 * m * m].reshape((m, m))
    o = 2 * m + 2 * m * m
    return start, disp, kp, kd, line[o:o + n], line[o + n:o + 2 * n]


@njit(cache=True)
def _timing_at(n, m):
    """Where the packed ``line`` keeps its duration and timing (:func:`line_timing`)."""
    return 2 * m + 2 * m * m + 2 * n


@njit(cache=True)
def control_one_sample_nle(Mu, nle, J6, dJ6, p, R, qd, m, line, t, s, v, a, bounded,
                           damping, out):
    """MTN, MTND and MTNB (:func:`torquemin.kernels._numba.one_sample_nonlinear`) from
    ``computeAllTerms``'s arrays (the frame terms by :func:`snapshot_terms`) for a line
    reference: the nonlinear torque ``nle`` [N m] stands for ``S qd + g`` (the same
    torque to round-off), so no Coriolis matrix is needed. ``out`` = (qdd, tau (n
    each), x (m), status); the line's timing scalars at ``t`` [s] as
    :func:`line_timing` gives them."""
    n = qd.size
    s, v, a = line_timing(line, _timing_at(n, m), t, s, v, a)
    M, J, h, x = state_terms(Mu, J6, dJ6, p, R, qd, m)
    start, disp, kp, kd, mid, weight_sqrt = _unpack_line(line, n, m)
    if not bounded:
        mid = np.zeros(n)
        weight_sqrt = np.ones(n)
    qdd, tau, status = one_sample_nonlinear(M, nle, qd, J, h, x, start, disp, s, v, a, kp,
                                            kd, mid, weight_sqrt, damping)
    out[:n] = qdd
    out[n:2 * n] = tau
    out[2 * n:2 * n + m] = x[:m]
    out[2 * n + m] = status


@njit(cache=True)
def control_preview(Mu, nle, J6, dJ6, p, R, Mu_p, C_p, g_p, J6_p, p_p, qd, m, line, t, s, v,
                    a, a_preview, horizon, wk, wp, damping, out):
    """MBP and MBPD: the model at the state from ``computeAllTerms``'s arrays (``Mu, nle,
    J6, dJ6, p, R``: the preview solve reads the state's velocity terms only as ``S qd
    + g``, which is ``nle``), the previewed one at ``(q + qd T, qd)`` from the views of
    a second ``Data`` (``Mu_p, C_p, g_p, J6_p, p_p``), the task rows for the line
    reference, and :func:`torquemin.kernels._numba.preview_solve`; ``out`` = (qdd,
    tau, tau_future (n each), x (m), status); the line's timing scalars at ``t`` and
    ``t + horizon`` [s] as :func:`line_timing` gives them."""
    n = qd.size
    at = _timing_at(n, m)
    s, v, a = line_timing(line, at, t, s, v, a)
    a_preview = line_timing(line, at, t + horizon, 0.0, 0.0, a_preview)[2]
    M, J, h, x = state_terms(Mu, J6, dJ6, p, R, qd, m)
    Mp = _symmetric(Mu_p)
    Jp = frame_jacobian(J6_p, p_p, m)
    start, disp, kp, kd, _, _ = _unpack_line(line, n, m)
    b = preview_rows(J, h, x, qd, Jp, start, disp, s, v, a, a_preview, kp, kd, horizon)
    qdd, tau, tau_future, status = preview_solve(M, np.zeros((n, n)), nle, J, qd, Mp, C_p,
                                                 g_p, Jp, b, horizon, wk, wp, damping)
    out[:n] = qdd
    out[n:2 * n] = tau
    out[2 * n:3 * n] = tau_future
    out[3 * n:3 * n + m] = x[:m]
    out[3 * n + m] = status


@njit(cache=True)
def store_preview(Mu, C, g, J6, p, j, Ms, Ss, gs, Js):
    """The model at one previewed state from the views of
    :meth:`~torquemin.robots.pinocchio.PinocchioRobot.model_views` written into row
    ``j`` of ``Ms``, ``Ss`` (N, n, n) [kg m^2, N m s/rad], ``gs`` (N, n) [N m] and ``Js``
    (N, m, n): what ``robot.snapshot`` would give there (its ``M``, ``S``, ``g``,
    ``J``)."""
    _symmetric_into(Mu, Ms[j])
    Ss[j] = C
    gs[j] = g
    frame_jacobian_into(J6, p, Js[j])


@njit(cache=True)
def control_bounded_preview(Mu, nle, J6, dJ6, p, R, Mu_p, C_p, g_p, J6_p, p_p, q, qd, Ms, Ss,
                            gs, Js, line, consts, line_now, out, address):
    """MBPB, MBPBD and MBPBR: the model at the state from ``computeAllTerms``'s arrays
    (``Mu, nle, J6, dJ6, p, R``: the bounded QP reads the state's velocity terms only as
    ``S qd + g``, which is ``nle``), the last previewed model from the views of a
    second ``Data`` (``Mu_p, C_p, g_p, J6_p, p_p``; the earlier ones already in ``Ms``
    ... by :func:`store_preview`), then
    :func:`torquemin.kernels._numba.line_bounded_preview` (``line`` = start, disp, K_P,
    K_D; ``line_now``, ``consts`` and ``address`` as there). ``out`` = (qdd, tau,
    tau_future (n each), unused, unused, status, x (m)); status ``BOUNDED_FALLBACK``
    when the relaxed stages must run."""
    n = qd.size
    m = Js.shape[1]
    store_preview(Mu_p, C_p, g_p, J6_p, p_p, Ms.shape[0] - 1, Ms, Ss, gs, Js)
    M, J, h, x = state_terms(Mu, J6, dJ6, p, R, qd, m)
    line_bounded_preview(q, qd, M, np.zeros((n, n)), nle, J, h, x, Ms, Ss, gs, Js, line,
                         consts, line_now, out, address)
    out[3 * n + 3:3 * n + 3 + m] = x[:m]
