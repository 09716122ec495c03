"""Redundancy-resolution methods: one module per family, a registry by name."""

from torquemin.methods.base import Method
from torquemin.core.step import Status, Step
from torquemin.methods.registry import METHODS, REPORT_METHODS, make_method

__all__ = ["Method", "Status", "Step", "METHODS", "REPORT_METHODS", "make_method"]
