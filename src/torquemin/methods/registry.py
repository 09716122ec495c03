"""The methods by name."""

from __future__ import annotations

from typing import Any

from torquemin.errors import MethodError
from torquemin.methods.base import Method
from torquemin.methods.mbp import MBP, MBPD
from torquemin.methods.mbpb import MBPB, MBPBD, MBPBR
from torquemin.methods.mpc import MPC
from torquemin.methods.mtn import MTN, MTND
from torquemin.methods.mtnb import MTNB
from torquemin.methods.ptr import PTR

#: The registered methods: the report's six in its order, then the bounded preview, then
#: the receding-horizon mpc.
METHODS: dict[str, type[Method]] = {cls.name: cls for cls in (MTN, MTNB, PTR, MBP, MTND, MBPD,
                                                              MBPB, MBPBD, MBPBR, MPC)}
#: The report's four main methods (figures 1, 2, 4-5).
REPORT_METHODS = ("mtn", "mtnb", "ptr", "mbp")


def make_method(name: str, **params: Any) -> Method:
    """The method registered as ``name``, with ``params`` over its report defaults."""
    if not isinstance(name, str):
        raise MethodError(f"must be a method name (a string), got {type(name).__name__}; "
                          f"allowed: {', '.join(METHODS)}", field="method")
    try:
        cls = METHODS[name.lower()]
    except KeyError:
        raise MethodError(f"unknown method {name!r}; allowed: {', '.join(METHODS)}",
                          field="method") from None
    return cls(**params)
