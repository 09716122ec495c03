"""Every "needs extra X" import in one place: the heavy optional dependencies (CasADi,
MuJoCo, DAQP, Pinocchio, Dask, ...) are imported where they are used, through
:func:`require`, so that a missing one is a one-line error naming the extra."""

from __future__ import annotations

import importlib
from types import ModuleType

from torquemin.errors import MissingDependency, UserInputError


def require(module: str, needed_by: str, extra: str, field: str) -> ModuleType:
    """``import module``, or a :class:`MissingDependency` (a :class:`UserInputError`)
    for ``field`` saying that ``needed_by`` needs it and how to install it
    (``pip install torquemin[extra]``)."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise MissingDependency(f"{needed_by} needs {module}, which is not installed; "
                                f"install it with `pip install torquemin[{extra}]`",
                                field=field) from None


def import_casadi() -> ModuleType:
    """CasADi, or a :class:`UserInputError` that names the extra to install."""
    try:
        import casadi
    except ImportError:
        raise UserInputError("the whole-motion optimum needs CasADi; install it with "
                             "`pip install torquemin[optimal]`", field="optimal") from None
    return casadi
