"""A small dense QP solver behind a shim: DAQP (Arnstrom, Bemporad and Axehill), a dual
active-set method made for exactly these problems (a dozen variables, a few dozen
constraints, solved thousands of times); and where DAQP's answer to a QP does not check
(:func:`solve_qp_checked`), a second opinion from Clarabel (Goulart and Chen), an
interior-point method, slower but indifferent to the conditioning that trips an active
set.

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
from torquemin.kernels.constants import EQ_REDUCTION_OFF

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
#: A row of a QP broken by more than this (:func:`largest_breach`: in the row's units, N
#: m on a torque row, or relative to its bound where that exceeds 1) in a solution DAQP
#: calls optimal is not DAQP's round-off: the QP is solved again
#: (:func:`solve_qp_checked`). On ``mpc``'s relaxed QPs (up to 400 rows in 170
#: variables, slack weights 1e4-1e6 times the torque cost's) DAQP has called a solution
#: optimal that broke a torque row by 0.73 N m, and a feasible QP infeasible.
CHECK_TOL = 1e-6
#: Clarabel's bound on a row is finite below this (DAQP's "no bound" is 1e30).
NO_BOUND = 1e29


def require_daqp() -> ModuleType:
    """The ``daqp`` module, or a :class:`~torquemin.errors.MissingDependency` naming the
    extra (``qp``)."""
    return require("daqp", "each bounded preview method (mbpb, mbpbd, mbpbr)", "qp", "method")


def require_clarabel() -> ModuleType:
    """The ``clarabel`` module, or a :class:`~torquemin.errors.MissingDependency` naming
    the extra (``qp``): ``mpc`` asks for it before its first step, so that a run does not
    stop at the first relaxed QP whose DAQP answer needs checking."""
    return require("clarabel", "mpc (its check of DAQP's answers to relaxed QPs)", "qp",
                   "method")


@dataclass(frozen=True, slots=True)
class QPSolution:
    """``z`` the minimiser, ``multipliers`` one per row of ``C`` (sign convention above),
    ``exitflag`` DAQP's (or, with ``solver`` "clarabel", :func:`solve_qp_interior`'s),
    ``iterations`` the solver's iterations (over every call the solve made: a warm start
    that failed, the screening rounds; DAQP's active-set iterations plus Clarabel's
    interior-point ones where :func:`solve_qp_checked` asked both)."""

    z: np.ndarray
    multipliers: np.ndarray
    exitflag: int
    iterations: int
    solver: str = "daqp"  # or "clarabel" (:func:`solve_qp_checked`)

    @property
    def optimal(self) -> bool:
        return self.exitflag in OPTIMAL_FLAGS

    @property
    def infeasible(self) -> bool:
        return self.exitflag == INFEASIBLE_FLAG


def solve_qp(H: np.ndarray, f: np.ndarray, C: np.ndarray, lower: np.ndarray,
             upper: np.ndarray, sense: np.ndarray,
             warm: np.ndarray | None = None, *, factored: bool = False) -> QPSolution:
    """Solve the dense QP above with DAQP. ``sense`` is an int array, ``EQUALITY`` for
    equality rows and 0 for two-sided inequalities. ``H`` must be positive definite.

    ``warm``: the multipliers of an earlier solution of a QP with the same rows (say, the
    last control step's); DAQP then starts from its active set (each nonzero
    inequality row in the working set, on the bound its multiplier's sign says) instead
    of the empty one. The minimiser is the same (``H`` is positive definite), only the
    way there is shorter; where the warm start does not end optimal, the cold solve is
    made. With the compiled kernels DAQP's C solver is called from compiled code
    (:mod:`torquemin.kernels._daqp`, the same bits as the Python wrapper), else
    through ``daqp.solve``.

    ``factored``: ``H`` is factored by LAPACK (``H = R^T R``) and DAQP gets the
    least-distance problem it would otherwise form itself, ``min 0.5 ||u||^2`` with
    ``u = R z + R^-T f`` and the rows ``C R^-1`` (:class:`Factored`; in compiled code
    :func:`torquemin.kernels._daqp.least_distance_rows`): the same minimiser and
    multipliers to rounding, and on ``mpc``'s QPs of about 100 variables half of
    DAQP's time or less (its own set-up is scalar loops of ``n^3 / 3 + rows n^2 /
    2``); the bounded family's QPs of a dozen variables and ``mpc``'s relaxed QPs
    keep DAQP's own. Where ``H`` is not positive definite (to LAPACK), DAQP's own
    set-up is made."""
    require_daqp()
    H, f, C, lower, upper, sense, warm = _arrays(H, f, C, lower, upper, sense, warm)
    binding = _compiled_binding()
    if binding is not None:
        from torquemin.kernels import _daqp

        z, lam, exitflag, iterations = _daqp.solve(
            binding.address, binding.settings, H, f, C, upper, lower, sense,
            np.zeros(0) if warm is None else warm, EQUALITY, ACTIVE, LOWER,
            binding.linalg if factored else binding.linalg[:0])
        return QPSolution(z=z, multipliers=lam, exitflag=int(exitflag),
                          iterations=int(iterations))
    return _solve_wrapped(H, f, C, lower, upper, sense, warm,
                          Factored.of(H, f) if factored else None)


@dataclass(frozen=True)
class Factored:
    """The least-distance form's factor of a QP's ``H, f`` on the Python path: ``L``
    lower triangular (column-major) with ``H = L L^T`` (so ``R = L^T``) and ``v = L^-1
    f``, made by the LAPACK and BLAS routines that
    :func:`torquemin.kernels._daqp.factor` and ``least_distance_rows`` call in compiled
    code, on the same data (SciPy's wrappers of the same library), so that the two
    paths give the same bits."""

    L: np.ndarray
    v: np.ndarray

    @classmethod
    def of(cls, H: np.ndarray, f: np.ndarray) -> "Factored | None":
        """The factor, or ``None`` where ``H`` is not positive definite."""
        from scipy.linalg import blas, lapack

        L, info = lapack.dpotrf(H, lower=1, clean=0)
        if info != 0:
            return None
        return cls(L=L, v=blas.dtrsv(L, f, lower=1))

    def rows(self, C: np.ndarray, lower: np.ndarray, upper: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(M, lower + M v, upper + M v)`` with ``M = C R^-1``: the rows in ``u``."""
        from scipy.linalg import blas

        if C.shape[0] == 0:
            return np.zeros((0, C.shape[1])), lower, upper
        MT = blas.dtrsm(1.0, self.L, np.asfortranarray(C.T), lower=1)  # L M^T = C^T
        shift = blas.dgemv(1.0, MT, self.v, trans=1)
        return np.ascontiguousarray(MT.T), lower + shift, upper + shift

    def solution(self, u: np.ndarray) -> np.ndarray:
        """``z = R^-1 (u - v)`` (``L^T z = u - v``)."""
        from scipy.linalg import blas

        return blas.dtrsv(self.L, u - self.v, lower=1, trans=1)


def _solve_wrapped(H: np.ndarray, f: np.ndarray, C: np.ndarray, lower: np.ndarray,
                   upper: np.ndarray, sense: np.ndarray, warm: np.ndarray | None,
                   factored: Factored | None) -> QPSolution:
    """:func:`solve_qp` through ``daqp.solve`` (the Python wrapper); with ``factored``,
    its least-distance form."""
    daqp = require_daqp()
    options: dict = {"primal_tol": PRIMAL_TOL}
    cost: tuple[np.ndarray | None, np.ndarray | None] = (H, f)
    if factored is not None:
        C, lower, upper = factored.rows(C, lower, upper)
        cost = (None, None)  # DAQP's least-distance problem
        options["eq_reduction"] = EQ_REDUCTION_OFF
    starts = [sense] if warm is None else [warm_sense(sense, warm), sense]
    iterations = 0
    for start in starts:
        z, _, exitflag, info = daqp.solve(*cost, C, upper, lower, start, **options)
        iterations += int(info["iterations"])  # (a warm attempt that failed counts too)
        if exitflag in OPTIMAL_FLAGS:
            break
    z = np.asarray(z) if factored is None else factored.solution(np.asarray(z))
    return QPSolution(z=z, multipliers=np.asarray(info["lam"]),
                      exitflag=int(exitflag), iterations=iterations)


def solve_qp_screened(H: np.ndarray, f: np.ndarray, C: np.ndarray, lower: np.ndarray,
                      upper: np.ndarray, sense: np.ndarray, keep: np.ndarray,
                      warm: np.ndarray | None = None) -> QPSolution:
    """:func:`solve_qp` on the same QP, first with only the rows ``keep`` (a bool mask;
    the equality rows are always kept): the rows its solution breaks (by more than
    :data:`PRIMAL_TOL`) are added and it is solved again, until it breaks none. That
    solution is then the QP's own (it is optimal on a larger set that it does not
    leave), with the multipliers of the rows left out zero; with the compiled kernels
    ``H`` is factored once for every round (as ``solve_qp(..., factored=True)``). DAQP's
    set-up costs
    ``rows n^2 / 2`` (its ``A R^-1``), so where most rows are far from binding, as the
    joint limits, the torque box and the trust region are on most steps of ``mpc``,
    this is the faster way to the same minimiser. Where a reduced QP is infeasible, so
    is the whole (it has the same rows and more), and that is what is reported.
    ``warm``: multipliers of the whole QP's rows, as for :func:`solve_qp`: the first
    round's working set; each later round starts from the last one's on its rows and
    from ``warm`` on the rows added. ``iterations`` counts every round's."""
    H, f, C, lower, upper, sense, warm = _arrays(H, f, C, lower, upper, sense, warm)
    rows = sense.size
    binding = _compiled_binding()
    if binding is not None:
        from torquemin.kernels import _daqp

        z, lam, exitflag, iterations = _daqp.solve_screened(
            binding.address, binding.settings, H, f, C, upper, lower, sense,
            np.asarray(keep, dtype=np.bool_), np.zeros(0) if warm is None else warm,
            EQUALITY, ACTIVE, LOWER, PRIMAL_TOL, binding.linalg, np.zeros(0, np.int64))
        return QPSolution(z=z, multipliers=lam, exitflag=int(exitflag),
                          iterations=int(iterations))
    keep = keep | (sense == EQUALITY)
    factored = Factored.of(H, f)
    start, total = warm, 0
    while True:
        index = np.flatnonzero(keep)
        sol = _solve_wrapped(H, f, C[index], lower[index], upper[index], sense[index],
                             None if start is None else start[index], factored)
        total += sol.iterations
        if not sol.optimal or index.size == rows:
            break
        value = C @ sol.z
        broken = ~keep & ((value > upper + PRIMAL_TOL) | (value < lower - PRIMAL_TOL))
        if not broken.any():
            break
        keep = keep | broken
        # the next round: this one's working set on its rows, the warm start's on the
        # rows just added
        start = np.zeros(rows) if start is None else start.copy()
        start[index] = sol.multipliers
    multipliers = np.zeros(rows)
    multipliers[index] = sol.multipliers
    return replace(sol, multipliers=multipliers, iterations=total)


def solve_qp_checked(H: np.ndarray, f: np.ndarray, C: np.ndarray, lower: np.ndarray,
                     upper: np.ndarray, sense: np.ndarray,
                     warm: np.ndarray | None = None,
                     keep: np.ndarray | None = None) -> QPSolution:
    """:func:`solve_qp` (with ``keep``, a bool mask of rows: :func:`solve_qp_screened`
    from those rows), its answer checked: where DAQP's optimum breaks one of its own
    rows by more than :data:`CHECK_TOL` (:func:`largest_breach`), or DAQP ends neither
    optimal nor infeasible, the QP is solved again by Clarabel
    (:func:`solve_qp_interior`), whose answer is returned where it is infeasible or
    optimal within :data:`CHECK_TOL` of every row; else DAQP's with exit flag 0 (not
    optimal: the caller's next formulation is tried, as ``mpc``'s scaled slack weights
    are). DAQP's "infeasible" is taken as said: it has called feasible QPs infeasible
    too (tests/test_qp.py), but asking Clarabel each time cost ``mpc`` 60 % more on a
    7-joint robot's first step, where its relaxed QPs are infeasible by the dozen.
    ``iterations`` counts both solvers' (DAQP's active-set iterations and Clarabel's
    interior-point ones)."""
    sol = (solve_qp(H, f, C, lower, upper, sense, warm) if keep is None
           else solve_qp_screened(H, f, C, lower, upper, sense, keep, warm))
    if sol.infeasible or (sol.optimal and largest_breach(C, lower, upper, sol.z) <= CHECK_TOL):
        return sol
    second = solve_qp_interior(H, f, C, lower, upper, sense)
    iterations = second.iterations + sol.iterations
    if second.infeasible or (second.optimal
                             and largest_breach(C, lower, upper, second.z) <= CHECK_TOL):
        return replace(second, iterations=iterations)
    # neither answer holds: not optimal (a caller tries its next formulation)
    return replace(sol, exitflag=0, iterations=iterations)


def largest_breach(C: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                   z: np.ndarray) -> float:
    """The most ``z`` breaks a row ``lower <= C z <= upper`` by, each breach over the
    magnitude of the bound it breaks where that exceeds 1 (so in the row's units on a
    row with bounds within +-1, relative beyond: an interior point's accuracy is
    relative); 0 where it keeps them all."""
    if C.shape[0] == 0:
        return 0.0
    value = C @ z
    over = (value - upper) / np.maximum(np.abs(upper), 1.0)
    under = (lower - value) / np.maximum(np.abs(lower), 1.0)
    return max(float(np.max(np.maximum(over, under))), 0.0)


def solve_qp_interior(H: np.ndarray, f: np.ndarray, C: np.ndarray, lower: np.ndarray,
                      upper: np.ndarray, sense: np.ndarray) -> QPSolution:
    """The QP of :func:`solve_qp` solved by Clarabel's interior-point method (its default
    tolerances, relative 1e-8, on the cost scaled to a largest entry of 1):
    ``exitflag`` 1 where Clarabel reports it solved, :data:`INFEASIBLE_FLAG` where it
    reports the rows infeasible (its word, within its tolerances), else 0. The
    multipliers keep the convention above and are zero on every row whose multiplier is
    below its distance to the bound or :data:`ACTIVE_MULTIPLIER` of the largest. They
    are no warm start for DAQP: on a degenerate QP they mark more rows than can be
    independent (149 for 150 variables and 9 equality rows on the fixture of
    tests/test_qp.py), and DAQP warm-started from them has called optimal a point that
    broke a row by 0.03 (``mpc`` keeps no warm start from them). A bound of magnitude
    :data:`NO_BOUND` or more is none. Milliseconds where DAQP takes
    tenths of one (47-66 ms on a relaxed ``mpc`` QP of 363 rows in 150 variables):
    :func:`solve_qp_checked`'s second opinion, not a first choice."""
    clarabel = require_clarabel()
    from scipy import sparse

    H, f, C, lower, upper, sense, _ = _arrays(H, f, C, lower, upper, sense, None)
    equal = sense == EQUALITY
    above = ~equal & (upper < NO_BOUND)
    below = ~equal & (lower > -NO_BOUND)
    A = sparse.csc_matrix(np.vstack([C[equal], C[above], -C[below]]))
    b = np.concatenate([lower[equal], upper[above], -lower[below]])
    cones = [clarabel.ZeroConeT(int(equal.sum())),
             clarabel.NonnegativeConeT(int(above.sum() + below.sum()))]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    # the cost divided by its largest entry (the minimiser is the same, the multipliers
    # scale with it): unscaled, Clarabel 0.11 stopped at its first iteration calling
    # feasible QPs infeasible where H's entries or f's reach 1e8-1e9 (39 of 40 random
    # QPs of 30 variables with H's eigenvalues 1 to 1e8), as mpc's relaxed QPs' do
    k = max(float(np.max(np.abs(H), initial=0.0)), float(np.max(np.abs(f), initial=0.0)),
            1.0)
    result = clarabel.DefaultSolver(sparse.csc_matrix(np.triu(H / k)), f / k, A, b, cones,
                                    settings).solve()
    z, dual = np.asarray(result.x, dtype=float), k * np.asarray(result.z, dtype=float)
    gap = np.asarray(result.s, dtype=float)
    # Clarabel's stationarity is H z + f + A^T y = 0, y >= 0 on the inequality cone, and
    # y s -> 0 with the slack s = b - A z: a row is taken as active where y > s and y is
    # above ACTIVE_MULTIPLIER of the largest (on the fixture of tests/test_qp.py, 2.2
    # against 8.7e10 on tube rows 1 mm inside; by their distance to the bound, 1e-7
    # relative, rows that matter were lost)
    ne, na = int(equal.sum()), int(above.sum())
    top = float(np.max(np.abs(dual), initial=0.0))
    dual[ne:][(dual[ne:] <= gap[ne:]) | (dual[ne:] <= ACTIVE_MULTIPLIER * top)] = 0.0
    lam = np.zeros(C.shape[0])
    lam[equal] = dual[:ne]
    lam[above] += dual[ne:ne + na]
    lam[below] -= dual[ne + na:]
    status = result.status
    exitflag = (1 if status == clarabel.SolverStatus.Solved
                else INFEASIBLE_FLAG if status == clarabel.SolverStatus.PrimalInfeasible
                else 0)
    return QPSolution(z=z, multipliers=lam, exitflag=exitflag,
                      iterations=int(result.iterations), solver="clarabel")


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
