"""The robot interface every method runs on.

A robot model is an immutable description (link parameters, limits, start state). At a
state ``(q, qd)`` it returns a :class:`Snapshot` with everything a method needs:

``tau = M qdd + S qd + g``, ``x = f(q)``, ``xd = J qd``, ``xdd = J qdd + h``.

Methods only see snapshots and :meth:`Robot.snapshot` (to evaluate the model at other
states, e.g. a previewed one); they never know which backend computed them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from torquemin.errors import UserInputError


@dataclass(frozen=True, slots=True)
class Snapshot:
    """The model evaluated at one state. SI units, radians.

    Attributes
    ----------
    q, qd : (n,) joint positions [rad] and velocities [rad/s].
    M : (n, n) joint-space inertia matrix [kg m^2].
    S : (n, n) Christoffel factorisation of the Coriolis/centrifugal terms,
        ``c = S qd`` [N m s/rad], with ``Mdot - 2 S`` skew-symmetric.
    g : (n,) gravity torque [N m].
    J : (m, n) task Jacobian.
    h : (m,) ``Jdot qd`` [m/s^2 for a position task].
    x : (m,) task value ``f(q)`` [m for a position task].
    """

    q: np.ndarray
    qd: np.ndarray
    M: np.ndarray
    S: np.ndarray
    g: np.ndarray
    J: np.ndarray
    h: np.ndarray
    x: np.ndarray

    @property
    def c(self) -> np.ndarray:
        """Coriolis and centrifugal torque ``S qd`` [N m]."""
        return self.S @ self.qd

    @property
    def n(self) -> np.ndarray:
        """Nonlinear torque ``n = c + g`` [N m] (the report's ``n(q, qd)``)."""
        return self.S @ self.qd + self.g

    @property
    def xd(self) -> np.ndarray:
        """Task velocity ``J qd``."""
        return self.J @ self.qd


@runtime_checkable
class Robot(Protocol):
    """What a robot backend provides. See :class:`torquemin.robots.PlanarArm`."""

    name: str
    n_joints: int
    task_dim: int
    torque_lower: np.ndarray  # (n,) [N m]
    torque_upper: np.ndarray  # (n,) [N m]
    q0: np.ndarray  # (n,) start configuration [rad]

    def snapshot(self, q: np.ndarray, qd: np.ndarray) -> Snapshot:
        """The model at ``(q, qd)``."""

    def task_value(self, q: np.ndarray) -> np.ndarray:
        """The task variable ``x = f(q)``."""

    def task_error(self, x_desired: np.ndarray, x: np.ndarray) -> np.ndarray:
        """The (m,) task error ``x_desired - x`` (a log map for orientations)."""

def check_redundant(n_joints: int, task_dim: int) -> None:
    """Refuse a task that leaves nothing to resolve (``m >= n``)."""
    if task_dim >= n_joints:
        raise UserInputError(
            f"a task of dimension {task_dim} on {n_joints} joints has no redundancy to "
            f"resolve; need task dimension < number of joints",
            field="robot",
        )
