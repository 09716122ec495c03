"""A small dense QP solver behind a shim: DAQP (Arnstrom, Bemporad and Axehill), a dual
active-set method made for exactly these problems (a dozen variables, a few dozen
constraints, solved thousands of times).

The problem is ``min 0.5 z^T H z + f^T z`` s.t. ``lower <= C z <= upper``, rows flagged
as equalities hold with ``lower == upper``. DAQP's multipliers ``lam`` satisfy the
stationarity condition ``H z + f + C^T lam = 0``, with ``lam_i > 0`` only where the upper
bound of row ``i`` is active and ``lam_i < 0`` only where the lower one is.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType

import numpy as np

from torquemin._optional import require
from torquemin.core.step import Status

#: DAQP's ``sense`` code of an equality row.
EQUALITY = 5
#: DAQP's exit flags that mean "optimal" (plain, with a soft slack, inexact).
OPTIMAL_FLAGS = (1, 2, 4)
#: Primal feasibility tolerance passed to DAQP (its default, 1e-6, is the goal's own
#: tolerance on the torque limits [N m]; the box rows are torques).
PRIMAL_TOL = 1e-10
#: DAQP's exit flag of an empty feasible set.
INFEASIBLE_FLAG = -1
#: A multiplier above this (relative to the largest) marks a box row as active.
ACTIVE_MULTIPLIER = 1e-9


def require_daqp() -> ModuleType:
    """The ``daqp`` module, or a :class:`~torquemin.errors.MissingDependency` naming the
    extra (``qp``)."""
    return require("daqp", "each bounded preview method (mbpb, mbpbd, mbpbr)", "qp", "method")


@dataclass(frozen=True, slots=True)
class QPSolution:
    """``z`` the minimiser, ``multipliers`` one per row of ``C`` (sign convention above),
    ``exitflag`` DAQP's, ``iterations`` its active-set iterations."""

    z: np.ndarray
    multipliers: np.ndarray
    exitflag: int
    iterations: int

    @property
    def optimal(self) -> bool:
        return self.exitflag in OPTIMAL_FLAGS

    @property
    def infeasible(self) -> bool:
        return self.exitflag == INFEASIBLE_FLAG


def solve_qp(H: np.ndarray, f: np.ndarray, C: np.ndarray, lower: np.ndarray,
             upper: np.ndarray, sense: np.ndarray) -> QPSolution:
    """Solve the dense QP above with DAQP. ``sense`` is an int array, ``EQUALITY`` for
    equality rows and 0 for two-sided inequalities. ``H`` must be positive definite."""
    daqp = require_daqp()
    z, _, exitflag, info = daqp.solve(np.ascontiguousarray(H), f, np.ascontiguousarray(C),
                                      upper, lower, sense, primal_tol=PRIMAL_TOL)
    return QPSolution(z=np.asarray(z), multipliers=np.asarray(info["lam"]),
                      exitflag=int(exitflag), iterations=int(info["iterations"]))


def box_status(multipliers: np.ndarray, tasks: int) -> Status:
    """``BOUND_ACTIVE`` when a box row's multiplier (rows after the ``tasks`` task rows)
    exceeds ``ACTIVE_MULTIPLIER`` relative to the largest multiplier, else ``OK``."""
    scale = max(float(np.abs(multipliers).max()), 1.0)
    active = bool(np.any(np.abs(multipliers[tasks:]) > ACTIVE_MULTIPLIER * scale))
    return Status.BOUND_ACTIVE if active else Status.OK
