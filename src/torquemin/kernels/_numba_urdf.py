"""Compiled (numba) kernels for URDF robots (Pinocchio): the frame terms of a snapshot
from the arrays Pinocchio leaves in its ``Data``, and the exact PTR step on any
redundant robot. Imported through :func:`torquemin.kernels.compiled_urdf` only.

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


@njit(cache=True)
def frame_jacobian(J6, p, m):
    """(m, n) task Jacobian in ``LOCAL_WORLD_ALIGNED`` axes from the world Jacobian
    ``J6`` (6, n) and the frame origin ``p`` (3,) [m]: ``m = 2`` (world x, y), 3
    (position) or 6 (position and orientation)."""
    n = J6.shape[1]
    J = np.empty((m, n))
    for j in range(n):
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
    return J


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
    for i in range(n):
        for j in range(i, n):
            M[i, j] = Mu[i, j]
            M[j, i] = Mu[i, j]
    J[:, :] = frame_jacobian(J6, p, m)
    # the spatial acceleration at the world origin at qdd = 0, the angular velocity and
    # the frame origin's velocity
    a = np.zeros(6)
    w = np.zeros(3)
    vp = np.zeros(3)
    for j in range(n):
        wx, wy, wz = J6[3, j], J6[4, j], J6[5, j]
        for i in range(6):
            a[i] += dJ6[i, j] * qd[j]
        w[0] += wx * qd[j]
        w[1] += wy * qd[j]
        w[2] += wz * qd[j]
        vp[0] += (J6[0, j] + (wy * p[2] - wz * p[1])) * qd[j]
        vp[1] += (J6[1, j] + (wz * p[0] - wx * p[2])) * qd[j]
        vp[2] += (J6[2, j] + (wx * p[1] - wy * p[0])) * qd[j]
    h[0] = a[0] + (a[4] * p[2] - a[5] * p[1]) + (w[1] * vp[2] - w[2] * vp[1])
    h[1] = a[1] + (a[5] * p[0] - a[3] * p[2]) + (w[2] * vp[0] - w[0] * vp[2])
    if m >= 3:
        h[2] = a[2] + (a[3] * p[1] - a[4] * p[0]) + (w[0] * vp[1] - w[1] * vp[0])
    if m == 6:
        h[3] = a[3]
        h[4] = a[4]
        h[5] = a[5]
        x[:3] = p
        for i in range(3):
            for j in range(3):
                x[3 + 3 * i + j] = R[i, j]
    else:
        for i in range(m):
            x[i] = p[i]
