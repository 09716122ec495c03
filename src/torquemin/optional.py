"""Imports of the heavy optional dependencies, with the fix in the error message."""

from __future__ import annotations

import importlib
from types import ModuleType

from torquemin.errors import UserInputError


def require(module: str, needed_by: str, extra: str, field: str) -> ModuleType:
    """``import module``, or a :class:`UserInputError` for ``field`` saying that
    ``needed_by`` needs it and how to install it (``pip install torquemin[extra]``)."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise UserInputError(f"{needed_by} needs {module}, which is not installed; install it "
                             f"with `pip install torquemin[{extra}]`", field=field) from None
