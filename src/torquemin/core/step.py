"""What a method returns for one step, and the outcome it reports."""

from __future__ import annotations

import enum
from typing import NamedTuple

import numpy as np


class Status(enum.IntEnum):
    """Outcome of one step; stored per step in every result."""

    OK = 0
    BOUND_ACTIVE = 1  # a torque bound is active at the solution
    INFEASIBLE_RELAXED = 2  # the task and the bounds cannot both hold; relaxed
    SINGULAR_DAMPED = 3  # a singular task matrix was regularised (task not exact)
    SOLVER_INEXACT = 4  # an iterative solver stopped before its tolerance

    @property
    def label(self) -> str:
        return self.name.lower()


class Step(NamedTuple):
    """What a method returns for one step. SI units. Immutable: a named tuple (built
    faster than a frozen dataclass, which counted in a compiled control step), its
    fields in this order.

    qdd : (n,) joint acceleration to apply [rad/s^2].
    tau : (n,) commanded torque ``M qdd + n`` [N m].
    status : the outcome.
    tau_future : (n,) the method's estimate of the torque at its preview instant
        [N m], or ``None`` for methods that have none (``Method.has_future_torque``).
    task_slack : (m,) for methods that relax the task when it cannot hold within the
        torque box (``Method.has_task_slack``): the slack ``b - J qdd - h`` of the
        task acceleration row [m/s^2 for a position task], zero when the task held;
        ``None`` for the others.
    """

    qdd: np.ndarray
    tau: np.ndarray
    status: Status = Status.OK
    tau_future: np.ndarray | None = None
    task_slack: np.ndarray | None = None
