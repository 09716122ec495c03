"""The planar arm's dynamics written once, for numpy arrays and for CasADi symbols.

The functions here take an *array namespace* ``ops`` that provides ``cos`` and ``sin``
(:data:`NUMPY`, or :func:`casadi_ops` for CasADi ``SX``/``MX`` symbols) and work on
lists of scalar components, so the same code evaluates

- on numpy arrays of any leading shape (``q[..., i]`` is joint ``i``; e.g. a whole
  time series ``(N, n)`` at once), and
- on CasADi symbols (``q[i]`` of an ``SX``/``MX`` column), to build the whole-motion
  optimal-control problem of :mod:`torquemin.optimal`.

The formulas are those of :mod:`torquemin.robots.planar` (absolute link angles
``theta = T q``, ``M_abs[j, k] = K[j, k] cos(theta_j - theta_k) + delta_jk I_j``,
``S_abs[j, k] = K[j, k] sin(theta_j - theta_k) thetad_k``, ``M = T^T M_abs T``), with
the constant coefficients ``K`` and ``mu`` taken from the arm itself, so a
:class:`~torquemin.robots.planar.PlanarArm` and these functions cannot drift apart
(``tests/test_optimal.py`` checks them against ``PlanarArm.snapshot`` to 1e-12).
SI units, radians.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any, Sequence

import numpy as np

from torquemin._optional import import_casadi
from torquemin.robots.planar import PlanarArm

#: The numpy namespace.
NUMPY = SimpleNamespace(cos=np.cos, sin=np.sin)


def casadi_ops() -> SimpleNamespace:
    """The CasADi namespace (``casadi.cos``, ``casadi.sin``); needs the ``optimal`` extra."""
    ca = import_casadi()
    return SimpleNamespace(cos=ca.cos, sin=ca.sin)


def components(v: Any, n: int) -> list:
    """The ``n`` components of a joint vector: ``v[..., i]`` for numpy arrays (any
    leading shape), ``v[i]`` for CasADi columns and plain sequences."""
    if isinstance(v, np.ndarray):
        return [v[..., i] for i in range(n)]
    return [v[i] for i in range(n)]


def _absolute(joint: Sequence) -> list:
    """Absolute link angles (or their rates) ``theta = T q``: running sums."""
    out, total = [], 0
    for i, value in enumerate(joint):
        total = value if i == 0 else total + value
        out.append(total)
    return out


def task_position(arm: PlanarArm, q: Any, ops: SimpleNamespace = NUMPY) -> tuple[Any, Any]:
    """End-effector position ``(x, y) = f(q)`` [m]."""
    theta = _absolute(components(q, arm.n_joints))
    lengths = arm.link_lengths
    x = sum(float(lengths[i]) * ops.cos(th) for i, th in enumerate(theta))
    y = sum(float(lengths[i]) * ops.sin(th) for i, th in enumerate(theta))
    return x, y


def inverse_dynamics(arm: PlanarArm, q: Any, qd: Any, qdd: Any,
                     ops: SimpleNamespace = NUMPY, *,
                     gravity: bool = True) -> list:
    """Joint torques ``tau = M(q) qdd + S(q, qd) qd + g(q)`` [N m], one entry per joint.

    In absolute angles ``tau_abs_j = sum_k K_jk (cos(theta_j - theta_k) thetadd_k +
    sin(theta_j - theta_k) thetad_k^2) + I_j thetadd_j + mu_j (g_x sin theta_j -
    g_y cos theta_j)`` and ``tau = T^T tau_abs`` (``tau_i = sum_{j >= i} tau_abs_j``).
    """
    n = arm.n_joints
    coefficients = arm.dynamics_coefficients
    K, mu = coefficients["K"], coefficients["mu"]
    inertia = arm.link_inertia
    gx, gy = (float(v) for v in arm.gravity) if gravity else (0.0, 0.0)
    theta = _absolute(components(q, n))
    thetad = _absolute(components(qd, n))
    thetadd = _absolute(components(qdd, n))
    cos = [ops.cos(th) for th in theta]
    sin = [ops.sin(th) for th in theta]
    tau_abs = []
    for j in range(n):
        total = float(inertia[j]) * thetadd[j]
        for k in range(n):
            if K[j, k] == 0.0:
                continue
            cos_diff = cos[j] * cos[k] + sin[j] * sin[k]
            sin_diff = sin[j] * cos[k] - cos[j] * sin[k]
            total = total + float(K[j, k]) * (cos_diff * thetadd[k]
                                              + sin_diff * thetad[k] * thetad[k])
        if gx or gy:
            total = total + float(mu[j]) * (gx * sin[j] - gy * cos[j])
        tau_abs.append(total)
    tau, acc = [None] * n, 0
    for i in reversed(range(n)):
        acc = tau_abs[i] if i == n - 1 else acc + tau_abs[i]
        tau[i] = acc
    return tau


def mass_matrix(arm: PlanarArm, q: Any, ops: SimpleNamespace = NUMPY) -> list[list]:
    """Joint-space inertia ``M(q)`` [kg m^2] as nested lists (row ``i``, column ``j``):
    column ``j`` is the torque of a unit acceleration of joint ``j`` at rest without
    gravity."""
    n = arm.n_joints
    columns = []
    for j in range(n):
        unit = [1.0 if i == j else 0.0 for i in range(n)]
        columns.append(inverse_dynamics(arm, q, [0.0] * n, unit, ops, gravity=False))
    return [[columns[j][i] for j in range(n)] for i in range(n)]
