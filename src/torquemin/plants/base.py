"""The plant interface and the report's Euler integration."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from torquemin.methods.base import Step


class Plant(Protocol):
    """Advances the robot's state by one step ``dt`` under a method's command."""

    name: str

    def reset(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Start from ``(q, qd)`` [rad, rad/s]."""

    def advance(self, q: np.ndarray, qd: np.ndarray, step: Step,
                dt: float) -> tuple[np.ndarray, np.ndarray]:
        """The state one step ``dt`` [s] after ``(q, qd)`` under ``step``."""


class EulerPlant:
    """The report's integration of the commanded acceleration (eq. 9)::

        qd_{k+1} = qd_k + qdd_k dt,   q_{k+1} = q_k + qd_k dt + qdd_k dt^2 / 2
    """

    name = "euler"

    def reset(self, q: np.ndarray, qd: np.ndarray) -> None:
        pass

    def advance(self, q, qd, step, dt):
        return q + qd * dt + 0.5 * step.qdd * dt * dt, qd + step.qdd * dt
