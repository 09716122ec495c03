"""What every method is and returns."""

from __future__ import annotations

import dataclasses
import enum
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from torquemin.errors import MethodError
from torquemin.problem import Problem
from torquemin.robots.base import Snapshot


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


@dataclass(frozen=True, slots=True)
class Step:
    """What a method returns for one step. SI units.

    qdd : (n,) joint acceleration to apply [rad/s^2].
    tau : (n,) commanded torque ``M qdd + n`` [N m].
    tau_future : (n,) the method's estimate of the torque at its preview instant
        [N m], or ``None`` for methods that have none (``Method.has_future_torque``).
    status : the outcome.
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


class Method(ABC):
    """A redundancy-resolution method. Subclasses set ``name``, ``description``,
    ``Params`` (a frozen dataclass whose defaults are the report's) and ``step``."""

    name: ClassVar[str]
    description: ClassVar[str]
    has_future_torque: ClassVar[bool] = False
    #: True for methods whose steps report ``Step.task_slack``.
    has_task_slack: ClassVar[bool] = False

    @dataclass(frozen=True)
    class Params:
        pass

    def __init__(self, **params: Any):
        fields = {f.name: f for f in dataclasses.fields(self.Params)}
        for key, value in params.items():
            if key not in fields:
                allowed = ", ".join(fields) or "none"
                raise MethodError(f"unknown parameter {key!r} for method {self.name!r}; "
                                  f"allowed: {allowed}", field="param")
            params[key] = _coerce(self.name, key, value, fields[key].type)
        self.params = self.Params(**params)
        self.validate()

    def validate(self) -> None:
        """Raise :class:`MethodError` for parameter values out of range."""

    @abstractmethod
    def step(self, problem: Problem, snap: Snapshot, t: float) -> Step:
        """One control step at time ``t`` [s] from the state in ``snap``."""

    def describe_params(self) -> dict[str, Any]:
        return dataclasses.asdict(self.params)

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.describe_params().items())
        return f"{type(self).__name__}({args})"


def _coerce(method: str, key: str, value: Any, annotation: Any) -> Any:
    kind = annotation if isinstance(annotation, type) else {"float": float, "int": int,
                                                            "bool": bool}.get(str(annotation))
    where = f"parameter {key!r} of method {method!r}"
    if kind is bool:
        if isinstance(value, bool):
            return value
        raise MethodError(f"{where} must be true or false, got {value!r}", field="param")
    if kind is int:
        if isinstance(value, bool) or not (isinstance(value, int) or
                                           (isinstance(value, float) and value.is_integer())):
            raise MethodError(f"{where} must be an integer, got {value!r}", field="param")
        return int(value)
    if kind is float:
        if (isinstance(value, bool) or not isinstance(value, (int, float))
                or not math.isfinite(value)):
            raise MethodError(f"{where} must be a finite number, got {value!r}",
                              field="param")
        return float(value)
    return value


def require(condition: bool, method: str, message: str) -> None:
    if not condition:
        raise MethodError(f"method {method!r}: {message}", field="param")
