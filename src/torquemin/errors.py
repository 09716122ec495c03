"""Exceptions of torquemin.

Two families: :class:`UserInputError` for anything a user can cause and fix (a bad
scenario file, an unknown method or parameter, an unreachable target); the CLI prints
its message in one line and exits with status 2. :class:`NumericalBreakdown` for a
simulation that cannot go on (a singular matrix, a non-finite value); the steps computed
before it are kept in the result.
"""

from __future__ import annotations


class TorqueminError(Exception):
    """Base class of every error torquemin raises on purpose."""


class UserInputError(TorqueminError, ValueError):
    """Input a user can fix. The message names the field and what is allowed."""

    def __init__(self, message: str, field: str | None = None):
        self.field = field
        self.reason = message
        super().__init__(f"{field}: {message}" if field else message)

    @classmethod
    def from_error(cls, exc: "UserInputError", field: str | None = None) -> "UserInputError":
        """``exc`` as a ``cls``: the same message and field (``field`` where ``exc`` has
        none), so a converted error still names what to fix."""
        if exc.field is None and field is None:
            return cls(str(exc))
        return cls(exc.reason if exc.field else str(exc), field=exc.field or field)


class ScenarioError(UserInputError):
    """A scenario file (or its values) is malformed, incomplete or out of range."""


class MethodError(UserInputError):
    """An unknown method name or method parameter, or a bad parameter value."""


class ResultFormatError(UserInputError):
    """A saved result that is not a torquemin result, or written by another format version."""


class MissingDependency(UserInputError):
    """An optional dependency is not installed; the message names the extra to install."""


class NumericalBreakdown(TorqueminError, ArithmeticError):
    """A step produced a singular system or a non-finite value."""
