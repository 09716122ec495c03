"""A small dense QP solver behind a shim: DAQP (Arnstrom, Bemporad and Axehill), a dual
active-set method made for exactly these problems (a dozen variables, a few dozen
constraints, solved thousands of times).

The problem is ``min 0.5 z^T H z + f^T z`` s.t. ``lower <= C z <= upper``, rows flagged
as equalities hold with ``lower == upper``. DAQP's multipliers ``lam`` satisfy the
stationarity condition ``H z + f + C^T lam = 0``, with ``lam_i > 0`` only where the upper
bound of row ``i`` is active and ``lam_i < 0`` only where the lower one is.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np

from torquemin import kernels
from torquemin._optional import require
from torquemin.core.step import Status

if TYPE_CHECKING:  # (the module loads numba: only where the compiled kernels run)
    from torquemin.kernels._daqp import Binding

#: DAQP's ``sense`` code of an equality row.
EQUALITY = 5
#: DAQP's ``sense`` bits of a row in the starting working set (active), and of its
#: lower bound being the active one (``csrc/include/constants.h``: DAQP_ACTIVE,
#: DAQP_LOWER).
ACTIVE, LOWER = 1, 2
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
             upper: np.ndarray, sense: np.ndarray,
             warm: np.ndarray | None = None) -> QPSolution:
    """Solve the dense QP above with DAQP. ``sense`` is an int array, ``EQUALITY`` for
    equality rows and 0 for two-sided inequalities. ``H`` must be positive definite.

    ``warm``: the multipliers of an earlier solution of a QP with the same rows (say, the
    last control step's); DAQP then starts from its active set (each nonzero
    inequality row in the working set, on the bound its multiplier's sign says) instead
    of the empty one. The minimiser is the same (``H`` is positive definite), only the
    way there is shorter; where the warm start does not end optimal, the cold solve is
    made. With the compiled kernels DAQP's C solver is called from compiled code
    (:mod:`torquemin.kernels._daqp`, the same bits as the Python wrapper), else
    through ``daqp.solve``."""
    daqp = require_daqp()
    H, f, C, lower, upper, sense, warm = _arrays(H, f, C, lower, upper, sense, warm)
    binding = _compiled_binding()
    if binding is not None:
        from torquemin.kernels import _daqp

        z, lam, exitflag, iterations = _daqp.solve(
            binding.address, binding.settings, H, f, C, upper, lower, sense,
            np.zeros(0) if warm is None else warm, EQUALITY, ACTIVE, LOWER)
        return QPSolution(z=z, multipliers=lam, exitflag=int(exitflag),
                          iterations=int(iterations))
    starts = [sense] if warm is None else [warm_sense(sense, warm), sense]
    for start in starts:
        z, _, exitflag, info = daqp.solve(H, f, C, upper, lower, start,
                                          primal_tol=PRIMAL_TOL)
        if exitflag in OPTIMAL_FLAGS:
            break
    return QPSolution(z=np.asarray(z), multipliers=np.asarray(info["lam"]),
                      exitflag=int(exitflag), iterations=int(info["iterations"]))


def solve_qp_screened(H: np.ndarray, f: np.ndarray, C: np.ndarray, lower: np.ndarray,
                      upper: np.ndarray, sense: np.ndarray, keep: np.ndarray,
                      warm: np.ndarray | None = None) -> QPSolution:
    """:func:`solve_qp` on the same QP, first with only the rows ``keep`` (a bool mask;
    the equality rows are always kept): the rows its solution breaks (by more than
    :data:`PRIMAL_TOL`) are added and it is solved again, until it breaks none. That
    solution is then the QP's own (it is optimal on a larger set that it does not
    leave), with the multipliers of the rows left out zero. DAQP's set-up costs
    ``rows n^2 / 2`` (its ``A R^-1``), so where most rows are far from binding, as the
    joint limits, the torque box and the trust region are on most steps of ``mpc``,
    this is the faster way to the same minimiser. Where a reduced QP is infeasible, so
    is the whole (it has the same rows and more), and that is what is reported.
    ``warm``: multipliers of the whole QP's rows, as for :func:`solve_qp`."""
    H, f, C, lower, upper, sense, warm = _arrays(H, f, C, lower, upper, sense, warm)
    rows = sense.size
    binding = _compiled_binding()
    if binding is not None:
        from torquemin.kernels import _daqp

        z, lam, exitflag, iterations = _daqp.solve_screened(
            binding.address, binding.settings, H, f, C, upper, lower, sense,
            np.asarray(keep, dtype=np.bool_), np.zeros(0) if warm is None else warm,
            EQUALITY, ACTIVE, LOWER, PRIMAL_TOL)
        return QPSolution(z=z, multipliers=lam, exitflag=int(exitflag),
                          iterations=int(iterations))
    keep = keep | (sense == EQUALITY)
    while True:
        index = np.flatnonzero(keep)
        sol = solve_qp(H, f, C[index], lower[index], upper[index], sense[index],
                       None if warm is None else warm[index])
        if not sol.optimal or index.size == rows:
            break
        value = C @ sol.z
        broken = ~keep & ((value > upper + PRIMAL_TOL) | (value < lower - PRIMAL_TOL))
        if not broken.any():
            break
        keep = keep | broken
    multipliers = np.zeros(rows)
    multipliers[index] = sol.multipliers
    return replace(sol, multipliers=multipliers)


def _compiled_binding() -> Binding | None:
    """DAQP's C solver for a call from compiled code, where the kernels run (``None``:
    the Python wrapper, as on the reference path)."""
    return kernels.daqp_binding(PRIMAL_TOL) if kernels.enabled() else None


def _arrays(H: np.ndarray, f: np.ndarray, C: np.ndarray, lower: np.ndarray,
            upper: np.ndarray, sense: np.ndarray, warm: np.ndarray | None
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                       np.ndarray, np.ndarray | None]:
    """The QP's arrays as DAQP takes them (C-contiguous float64, ``sense`` int32), and
    ``warm`` (float64) or ``None`` where it has not one entry per row."""
    def f64(a: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(a, dtype=np.float64)

    sense = np.ascontiguousarray(sense, dtype=np.intc)
    if warm is not None and np.shape(warm) != sense.shape:
        warm = None
    return (f64(H), f64(f), f64(C), f64(lower), f64(upper), sense,
            None if warm is None else f64(warm))


def warm_sense(sense: np.ndarray, multipliers: np.ndarray) -> np.ndarray:
    """``sense`` with the inequality rows whose ``multipliers`` (a solution's of a QP with
    the same rows, sign convention above) are nonzero marked as DAQP's starting working
    set, on the bound they were active at (what the compiled call does too)."""
    active = (multipliers != 0) & (sense != EQUALITY)
    warm = sense.copy()
    warm[active] |= ACTIVE
    warm[active & (multipliers < 0)] |= LOWER
    return warm


def box_status(multipliers: np.ndarray, tasks: int) -> Status:
    """``BOUND_ACTIVE`` when a box row's multiplier (rows after the ``tasks`` task rows)
    exceeds ``ACTIVE_MULTIPLIER`` relative to the largest multiplier, else ``OK``."""
    scale = max(float(np.abs(multipliers).max()), 1.0)
    active = bool(np.any(np.abs(multipliers[tasks:]) > ACTIVE_MULTIPLIER * scale))
    return Status.BOUND_ACTIVE if active else Status.OK
