"""What every method is: the contract, its parameters, and the one dispatch between the
compiled and the reference step."""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, Callable, ClassVar

from torquemin import kernels
from torquemin.core.model import Snapshot
from torquemin.core.problem import Problem
from torquemin.core.step import Step
from torquemin.errors import MethodError


#: A step function bound to one problem: ``(problem, snapshot, t [s]) -> Step``.
StepFunction = Callable[[Problem, Snapshot, float], Step]


class Method(ABC):
    """A redundancy-resolution method: at every control step, from the model at the
    current state, the joint acceleration and torque to apply.

    The contract a subclass meets (the contract test runs every registered method
    through it):

    * class attributes ``name`` (the registry key, lower case) and ``description``
      (one line); ``has_future_torque`` when its steps carry ``Step.tau_future`` (the
      estimated torque at its preview instant [N m]), ``has_task_slack`` when they
      carry ``Step.task_slack`` (the task-row slack when the task was relaxed);
    * ``Params``: a frozen dataclass whose every field has a default (the report's
      value, or the documented one for methods beyond the report), typed ``float``,
      ``int``, ``bool`` or ``str``; values are coerced and checked by ``__init__``, and
      :meth:`validate` refuses out-of-range ones with a
      :class:`~torquemin.errors.MethodError` naming the parameter;
    * :meth:`reference_step`: the plain numpy step, the one the tests trust. It returns
      a :class:`~torquemin.core.step.Step`: ``qdd`` (n,) [rad/s^2] and ``tau`` (n,)
      [N m] finite, ``tau == M qdd + S qd + g`` of the snapshot, and a
      :class:`~torquemin.core.step.Status`: ``OK``; ``BOUND_ACTIVE`` when a torque bound
      is active at the solution; ``INFEASIBLE_RELAXED`` when the task and the bounds
      cannot both hold and the task was relaxed (the bounds kept);
      ``SINGULAR_DAMPED`` when a singular task matrix was regularised;
      ``SOLVER_INEXACT`` when an iterative solver stopped before its tolerance. A
      numerical breakdown raises (``numpy.linalg.LinAlgError`` or
      :class:`~torquemin.errors.NumericalBreakdown`); the simulation then ends the run
      and says where;
    * optionally :meth:`compiled_step`: for one problem, a compiled step function
      computing the same step (to 1e-9), or ``None`` where it has none.

    :meth:`step` is the one dispatch: the first time it sees a problem (and whenever
    the kernel switch :mod:`torquemin.kernels` changes) it asks :meth:`compiled_step`
    once, then calls the chosen path at every step.
    """

    name: ClassVar[str]
    description: ClassVar[str]
    has_future_torque: ClassVar[bool] = False
    #: True for methods whose steps report ``Step.task_slack``.
    has_task_slack: ClassVar[bool] = False

    @dataclass(frozen=True)
    class Params:
        pass

    #: The method's parameters: an instance of its own ``Params`` class.
    params: Any

    def __init__(self, **params: Any) -> None:
        fields = {f.name: f for f in dataclasses.fields(self.Params)}
        for key, value in params.items():
            if key not in fields:
                allowed = ", ".join(fields) or "none"
                raise MethodError(f"unknown parameter {key!r} for method {self.name!r}; "
                                  f"allowed: {allowed}", field="param")
            params[key] = _coerce(self.name, key, value, fields[key].type)
        self.params = self.Params(**params)
        self.validate()
        self._dispatch: tuple[Problem, bool, StepFunction] | None = None

    def validate(self) -> None:
        """Raise :class:`MethodError` for parameter values out of range."""

    def step(self, problem: Problem, snap: Snapshot, t: float) -> Step:
        """One control step at time ``t`` [s] from the state in ``snap``: the compiled
        path where :meth:`compiled_step` has one for ``problem``, else
        :meth:`reference_step` (chosen once per problem)."""
        dispatch = self._dispatch
        enabled = kernels.enabled()
        if dispatch is None or dispatch[0] is not problem or dispatch[1] != enabled:
            compiled = self.compiled_step(problem) if enabled else None
            dispatch = self._dispatch = (problem, enabled, compiled or self.reference_step)
        return dispatch[2](problem, snap, t)

    @abstractmethod
    def reference_step(self, problem: Problem, snap: Snapshot, t: float) -> Step:
        """The numpy step at time ``t`` [s] from the state in ``snap`` (the contract in
        the class docstring)."""

    def compiled_step(self, problem: Problem) -> StepFunction | None:
        """The compiled step function for ``problem``, or ``None`` (the reference runs).
        Called once per problem, only while the kernels are enabled."""
        return None

    @classmethod
    def has_compiled_step(cls) -> bool:
        """Whether the method declares a compiled path (overrides :meth:`compiled_step`)."""
        return cls.compiled_step is not Method.compiled_step

    def describe_params(self) -> dict[str, Any]:
        return dataclasses.asdict(self.params)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_dispatch"] = None  # bound to a problem and to compiled code
        return state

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
