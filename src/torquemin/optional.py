"""Imports of the heavy optional dependencies, with the fix in the error message."""

from __future__ import annotations

import importlib
from types import ModuleType

from torquemin.errors import MissingDependency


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
