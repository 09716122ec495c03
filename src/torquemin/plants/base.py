"""The plant interface and the report's Euler integration."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from torquemin import kernels
from torquemin.core.step import Step


class Plant(Protocol):
    """Advances the robot's state by one step ``dt`` under a method's command.

    ``independent`` is true for a plant with its own model of the robot (it applies the
    commanded torque, e.g. MuJoCo), false for one that integrates the commanded
    acceleration on the method's own model.
    """

    name: str
    independent: bool

    def reset(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Start from ``(q, qd)`` [rad, rad/s]."""

    def advance(self, q: np.ndarray, qd: np.ndarray, step: Step,
                dt: float) -> tuple[np.ndarray, np.ndarray]:
        """The state one step ``dt`` [s] after ``(q, qd)`` under ``step``."""


_FLOAT64 = np.dtype(np.float64)


class EulerPlant:
    """The report's integration of the commanded acceleration (eq. 9)::

        qd_{k+1} = qd_k + qdd_k dt,   q_{k+1} = q_k + qd_k dt + qdd_k dt^2 / 2
    """

    name = "euler"
    independent = False
    #: the compiled step (:func:`torquemin.kernels._numba.euler_step`, numpy's
    #: arithmetic in one call instead of eight small-array operations), bound by
    #: :meth:`reset` while the kernels are enabled
    _compiled = None

    def reset(self, q: np.ndarray, qd: np.ndarray) -> None:
        self._compiled = kernels.compiled().euler_step if kernels.enabled() else None

    def advance(self, q: np.ndarray, qd: np.ndarray, step: Step,
                dt: float) -> tuple[np.ndarray, np.ndarray]:
        qdd = step.qdd
        # (float64 vectors of one length only: numpy's own path raises, or computes in
        # its own precision, on anything else)
        if (self._compiled is not None and q.dtype == _FLOAT64 and qd.dtype == _FLOAT64
                and qdd.dtype == _FLOAT64 and q.shape == qd.shape == qdd.shape
                and q.ndim == 1):
            q_next, qd_next, finite = self._compiled(q, qd, qdd, dt)
            if not finite:
                raise FloatingPointError("overflow in the Euler step")
            return q_next, qd_next
        return q + qd * dt + 0.5 * qdd * dt * dt, qd + qdd * dt
