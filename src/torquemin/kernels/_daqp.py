"""DAQP's C solver called from compiled (numba) code, without the Python wrapper.

The ``daqp`` Python package (extra ``qp``) is a Cython extension that bundles DAQP's C
library and exports its symbols (``daqp_quadprog``, ``daqp_default_settings``; see
``nm -D daqp*.so``). This module loads that same shared object through :mod:`ctypes`,
takes the address of ``daqp_quadprog(DAQPResult*, DAQPProblem*, DAQPSettings*)``, and
gives numba kernels :func:`quadprog`: the same C call that ``daqp.solve`` makes
(``daqp.pyx``: cold start, no warm start), with the problem and result structs laid out
in small integer arrays and the settings filled once by DAQP's own
``daqp_default_settings`` with :data:`torquemin.methods.qp.PRIMAL_TOL`'s value written
over ``primal_tol`` -- the settings ``daqp.solve(..., primal_tol=PRIMAL_TOL)`` passes.

The struct layouts are those of the DAQP version in :data:`LAYOUT_VERSIONS` (read from
its ``csrc/include/types.h`` and ``api.h``). :func:`binding` returns ``None`` (the
caller then keeps the Python wrapper) when ``daqp`` is missing, when its version is not
one whose layout was checked, or when a test problem solved through both paths does not
give the same bits.

The function address is passed to the kernels as an integer and called through an LLVM
``inttoptr`` (:func:`call3`), so the kernels stay cacheable (numba cannot cache code
that bakes a ctypes function's address in).
"""

from __future__ import annotations

import ctypes
import importlib.metadata
import importlib.util
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

#: ``daqp`` (PyPI) versions whose ``DAQPProblem``/``DAQPResult``/``DAQPSettings``
#: layouts are the ones written below (DAQPProblem: ``int n, m, ms; double *H, *f, *A,
#: *bupper, *blower; int *sense, *break_points; int nh, problem_type`` = 80 bytes;
#: DAQPResult: ``double *x, *lam; double fval, soft_slack; int exitflag, iter, nodes;
#: double solve_time, setup_time`` = 64 bytes; DAQPSettings: 136 bytes).
LAYOUT_VERSIONS = ("0.11.0",)
#: int64 words of the problem and result structs, float64 words of the settings.
PROBLEM_WORDS = 10
RESULT_WORDS = 8
SETTINGS_WORDS = 17


@intrinsic
def call3(typingctx, fn, a, b, c):  # pragma: no cover - compiled
    """Call the C function at address ``fn`` (an integer) with the three pointer
    arguments ``a, b, c`` (integers: addresses), returning nothing."""
    if not all(isinstance(x, types.Integer) for x in (fn, a, b, c)):
        return None
    sig = types.void(fn, a, b, c)

    def codegen(context, builder, signature, args):
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i8p, i8p])
        target = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(target, [builder.inttoptr(x, i8p) for x in args[1:]])
        return context.get_dummy_value()

    return sig, codegen


@njit(cache=True)
def quadprog(address, settings, H, f, A, upper, lower, sense, x, lam, problem, result):
    """``daqp_quadprog`` on ``min 0.5 x^T H x + f^T x`` s.t. ``lower <= A x <= upper``
    (``sense`` DAQP's row flags, rewritten by the solver: pass a fresh copy), every array
    C-contiguous float64 (``sense`` int32), ``x`` (n,) and ``lam`` (rows,) filled with
    the solution and the multipliers; ``problem`` (:data:`PROBLEM_WORDS`,) and
    ``result`` (:data:`RESULT_WORDS`,) int64 scratch for the structs. The arrays are
    arguments so that the caller holds them while the C code runs. Returns ``(exitflag,
    iterations)``."""
    n, rows = H.shape[0], A.shape[0]
    words = problem.view(np.int32)
    problem[:] = 0
    words[0] = n
    words[1] = rows
    words[2] = 0  # no simple bounds: every row is one of A's
    problem[2] = H.ctypes.data
    problem[3] = f.ctypes.data
    problem[4] = A.ctypes.data
    problem[5] = upper.ctypes.data
    problem[6] = lower.ctypes.data
    problem[7] = sense.ctypes.data
    result[:] = 0
    result[0] = x.ctypes.data
    result[1] = lam.ctypes.data
    call3(address, result.ctypes.data, problem.ctypes.data, settings.ctypes.data)
    flags = result.view(np.int32)
    return flags[8], flags[9]


@njit(cache=True)
def solve(address, settings, H, f, A, upper, lower, sense, warm, equality, active, low):
    """:func:`quadprog` as :func:`torquemin.methods.qp.solve_qp` makes it: ``sense`` is
    left as it is (copied); with ``warm`` (the multipliers of an earlier solution of a
    QP with the same rows; an empty array: none) its nonzero inequality rows start as
    DAQP's working set (flag ``active``, plus ``low`` on a negative multiplier: the
    lower bound), and where that does not end optimal (exit flag 1, 2 or 4) the cold
    solve follows. Returns ``(x, lam, exitflag, iterations)``."""
    n, rows = H.shape[0], A.shape[0]
    x, lam = np.empty(n), np.empty(rows)
    problem = np.zeros(PROBLEM_WORDS, np.int64)
    result = np.zeros(RESULT_WORDS, np.int64)
    flag, iterations = 0, 0
    for attempt in range(2 if warm.size == rows else 1):
        start = sense.copy()
        if attempt == 0 and warm.size == rows:
            for i in range(rows):
                if start[i] != equality and warm[i] != 0.0:
                    start[i] |= active
                    if warm[i] < 0.0:
                        start[i] |= low
        flag, iterations = quadprog(address, settings, H, f, A, upper, lower, start, x, lam,
                                    problem, result)
        if flag == 1 or flag == 2 or flag == 4:
            break
    return x, lam, flag, iterations


@njit(cache=True)
def solve_screened(address, settings, H, f, A, upper, lower, sense, keep, warm, equality,
                   active, low, tol):
    """:func:`solve` on the rows ``keep`` (bool; the equality rows always) first, then
    with the rows its solution breaks by more than ``tol`` added, until it breaks none
    (:func:`torquemin.methods.qp.solve_qp_screened`). ``warm``: multipliers of all
    the rows, or empty. Returns ``(x, lam, exitflag, iterations)``, ``lam`` over all
    the rows (zero on those left out)."""
    rows, n = A.shape
    keep = keep.copy()
    for i in range(rows):
        if sense[i] == equality:
            keep[i] = True
    lam_all = np.zeros(rows)
    while True:
        index = np.flatnonzero(keep)
        k = index.size
        sub = np.empty((k, n))
        sub_upper, sub_lower = np.empty(k), np.empty(k)
        sub_sense = np.empty(k, dtype=sense.dtype)
        sub_warm = np.empty(k if warm.size == rows else 0)
        for r in range(k):
            i = index[r]
            sub[r] = A[i]
            sub_upper[r], sub_lower[r], sub_sense[r] = upper[i], lower[i], sense[i]
            if warm.size == rows:
                sub_warm[r] = warm[i]
        x, lam, flag, iterations = solve(address, settings, H, f, sub, sub_upper,
                                         sub_lower, sub_sense, sub_warm, equality, active,
                                         low)
        if not (flag == 1 or flag == 2 or flag == 4) or k == rows:
            break
        broken = False
        for i in range(rows):
            if keep[i]:
                continue
            v = 0.0
            for c in range(n):
                v += A[i, c] * x[c]
            if v > upper[i] + tol or v < lower[i] - tol:
                keep[i] = True
                broken = True
        if not broken:
            break
    for r in range(index.size):
        lam_all[index[r]] = lam[r]
    return x, lam_all, flag, iterations


@dataclass(frozen=True)
class Binding:
    """What the kernels need: ``address`` of ``daqp_quadprog`` and the ``settings``
    struct (float64 words, read-only) for ``primal_tol``."""

    address: int
    settings: np.ndarray


def _load(primal_tol: float) -> Binding | None:
    spec = importlib.util.find_spec("daqp")
    if spec is None or spec.origin is None:
        return None
    try:
        version = importlib.metadata.version("daqp")
    except importlib.metadata.PackageNotFoundError:
        return None
    if version not in LAYOUT_VERSIONS:
        return None
    try:
        lib = ctypes.CDLL(spec.origin)
        solve, defaults = lib.daqp_quadprog, lib.daqp_default_settings
    except (OSError, AttributeError):
        return None
    defaults.argtypes, defaults.restype = [ctypes.c_void_p], None
    settings = np.zeros(SETTINGS_WORDS + 3)  # room past the struct's end
    defaults(ctypes.c_void_p(settings.ctypes.data))
    settings[0] = primal_tol
    settings.setflags(write=False)
    address = ctypes.cast(solve, ctypes.c_void_p).value
    if address is None:
        return None
    binding = Binding(address=int(address), settings=settings)
    return binding if _agrees(binding, primal_tol) else None


def _agrees(binding: Binding, primal_tol: float) -> bool:
    """The same QPs through the Python wrapper and through :func:`quadprog`: the same
    bits (solution, multipliers, exit flag, iterations)."""
    import daqp

    rng = np.random.default_rng(7)
    for _ in range(20):
        n, rows = 6, 10
        F = rng.normal(size=(n, n))
        H = F.T @ F + 0.1 * np.eye(n)
        f = rng.normal(size=n)
        A = rng.normal(size=(rows, n))
        centre = A @ rng.normal(size=n)  # feasible: a box around A x0
        lower = centre - rng.uniform(0.0, 1.0, size=rows)
        upper = centre + rng.uniform(0.0, 1.0, size=rows)
        lower[:2] = upper[:2] = centre[:2]
        sense = np.zeros(rows, dtype=np.intc)
        sense[:2] = 5
        z, _, flag, info = daqp.solve(H.copy(), f.copy(), A.copy(), upper.copy(),
                                      lower.copy(), sense.copy(), primal_tol=primal_tol)
        x, lam = np.empty(n), np.empty(rows)
        exit_c, iters = quadprog(binding.address, binding.settings, H.copy(), f.copy(),
                                 A.copy(), upper.copy(), lower.copy(), sense.copy(), x,
                                 lam, np.zeros(PROBLEM_WORDS, np.int64),
                                 np.zeros(RESULT_WORDS, np.int64))
        if not (exit_c == flag == 1 and iters == info["iterations"]
                and np.array_equal(x, z) and np.array_equal(lam, info["lam"])):
            return False
    return True


@lru_cache(maxsize=None)
def binding(primal_tol: float) -> Binding | None:
    """The checked :class:`Binding` for ``primal_tol``, or ``None`` (module docstring)."""
    return _load(primal_tol)
