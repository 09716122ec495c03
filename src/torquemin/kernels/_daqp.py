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

from torquemin.kernels.constants import EQ_REDUCTION_OFF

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


@intrinsic
def call_pointers(typingctx, fn, args):  # pragma: no cover - compiled
    """Call the C function at address ``fn`` with the pointer arguments ``args`` (a
    tuple of integers: addresses), returning nothing (the Fortran-style BLAS and LAPACK
    routines of ``scipy.linalg.cython_blas`` / ``cython_lapack`` take every argument by
    pointer)."""
    if not (isinstance(fn, types.Integer) and isinstance(args, types.BaseTuple)
            and all(isinstance(a, types.Integer) for a in args.types)):
        return None
    sig = types.void(fn, args)
    count = len(args.types)

    def codegen(context, builder, signature, call_args):
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [i8p] * count)
        target = builder.inttoptr(call_args[0], fnty.as_pointer())
        values = [builder.inttoptr(builder.extract_value(call_args[1], i), i8p)
                  for i in range(count)]
        builder.call(target, values)
        return context.get_dummy_value()

    return sig, codegen


#: The BLAS/LAPACK routines :func:`factor`, :func:`least_distance_rows` and
#: :func:`from_least_distance` call, in the order of
#: :attr:`Binding.linalg`: (module, name) of SciPy's Cython wrappers.
LINALG = (("scipy.linalg.cython_lapack", "dpotrf"), ("scipy.linalg.cython_blas", "dtrsm"),
          ("scipy.linalg.cython_blas", "dtrsv"), ("scipy.linalg.cython_blas", "dgemv"))
#: The int32 word of DAQP's settings struct that holds ``eq_reduction``
#: (``csrc/include/types.h``: 15 float64 fields and the int32 ``cycle_tol`` and
#: ``iter_limit`` before it, 128 bytes).
EQ_REDUCTION_WORD = 32
#: Character codes of the BLAS arguments (uplo, trans, side, diag).
_L, _N, _T = ord("L"), ord("N"), ord("T")


@njit(cache=True)
def keep_alive(arrays):
    """Nothing. Called after the C calls that read ``arrays`` (a tuple) through addresses
    taken from them: numba frees a local array after its last use in the code, and
    taking its address is not a use that lasts, so without this call a scratch array
    of arguments could be freed (and its memory reused) before the C code reads it."""
    return None


@njit(cache=True)
def factor(linalg, H, f):
    """The least-distance form's factor (:func:`least_distance_rows`): ``(ok, R, v)``
    with ``H = R^T R`` (LAPACK's Cholesky; ``R`` in the upper triangle of a row-major
    (n, n) array, below it what LAPACK leaves) and ``v = R^-T f``; ``ok`` False where
    ``H`` is not positive definite (LAPACK's ``info > 0``). ``linalg``: the addresses
    of :data:`LINALG`."""
    n = H.shape[0]
    R = H.copy()  # row-major H is column-major H^T = H: 'L' leaves L = R^T, i.e. R above
    v = f.copy()
    ints = np.empty(3, dtype=np.int32)  # n, lda, info
    ints[0], ints[1], ints[2] = n, n, 0
    chars = np.empty(2, dtype=np.uint8)
    chars[0], chars[1] = _L, _N
    one = np.ones(1, dtype=np.int32)
    c, i = chars.ctypes.data, ints.ctypes.data
    call_pointers(linalg[0], (c, i, R.ctypes.data, i + 4, i + 8))  # dpotrf('L')
    if ints[2] != 0:
        return False, R, v
    call_pointers(linalg[2], (c, c + 1, c + 1, i, R.ctypes.data, i + 4, v.ctypes.data,
                              one.ctypes.data))  # L v = f
    keep_alive((ints, chars, one))
    return True, R, v


@njit(cache=True)
def least_distance_rows(linalg, R, v, A, upper, lower):
    """The QP ``min 0.5 z^T H z + f^T z``, ``lower <= A z <= upper`` as the least-distance
    problem DAQP solves, DAQP's own transformation made with BLAS's triangular solve
    instead of DAQP's scalar loops: with ``R, v`` of :func:`factor`, ``u = R z + v``
    makes the cost ``0.5 ||u||^2`` (less a constant) and the rows ``lower + M v <= M u
    <= upper + M v`` with ``M = A R^-1``; the multipliers are the QP's. Returns ``(M,
    upper_u, lower_u)``."""
    n, rows = R.shape[0], A.shape[0]
    M = A.copy()  # row-major (rows, n) is column-major A^T (n, rows)
    shift = np.zeros(rows)
    if rows > 0:
        ints = np.empty(3, dtype=np.int32)  # n, rows, 1
        ints[0], ints[1], ints[2] = n, rows, 1
        chars = np.empty(3, dtype=np.uint8)
        chars[0], chars[1], chars[2] = _L, _N, _T
        scalars = np.array([1.0, 0.0])  # alpha, beta
        c, i, a = chars.ctypes.data, ints.ctypes.data, scalars.ctypes.data
        # L Y = A^T (column-major): Y = M^T, i.e. M row-major
        call_pointers(linalg[1], (c, c, c + 1, c + 1, i, i + 4, a, R.ctypes.data, i,
                                  M.ctypes.data, i))
        # shift = M v = (M^T)^T v
        call_pointers(linalg[3], (c + 2, i, i + 4, a, M.ctypes.data, i, v.ctypes.data,
                                  i + 8, a + 8, shift.ctypes.data, i + 8))
        keep_alive((ints, chars, scalars))
    return M, upper + shift, lower + shift


@njit(cache=True)
def from_least_distance(linalg, R, v, u):
    """``z = R^-1 (u - v)`` [the QP's variables] from the least-distance solution ``u``
    (:func:`factor`'s ``R`` and ``v``)."""
    n = u.size
    z = u - v
    ints = np.empty(2, dtype=np.int32)
    ints[0], ints[1] = n, n
    chars = np.empty(3, dtype=np.uint8)
    chars[0], chars[1], chars[2] = _L, _T, _N
    one = np.ones(1, dtype=np.int32)
    c, i = chars.ctypes.data, ints.ctypes.data
    call_pointers(linalg[2], (c, c + 1, c + 2, i, R.ctypes.data, i + 4, z.ctypes.data,
                              one.ctypes.data))  # L^T z = u - v
    keep_alive((ints, chars, one))
    return z


@njit(cache=True)
def quadprog(address, settings, H, f, A, upper, lower, sense, x, lam, problem, result):
    """``daqp_quadprog`` on ``min 0.5 x^T H x + f^T x`` s.t. ``lower <= A x <= upper``
    (``sense`` DAQP's row flags, rewritten by the solver: pass a fresh copy), every array
    C-contiguous float64 (``sense`` int32), ``x`` (n,) and ``lam`` (rows,) filled with
    the solution and the multipliers; ``problem`` (:data:`PROBLEM_WORDS`,) and
    ``result`` (:data:`RESULT_WORDS`,) int64 scratch for the structs. The arrays are
    arguments so that the caller holds them while the C code runs. Returns ``(exitflag,
    iterations)``."""
    n, rows = A.shape[1], A.shape[0]  # (H may be empty: a least-distance problem)
    words = problem.view(np.int32)
    problem[:] = 0
    words[0] = n
    words[1] = rows
    words[2] = 0  # no simple bounds: every row is one of A's
    problem[2] = H.ctypes.data if H.size else 0  # none: a least-distance problem
    problem[3] = f.ctypes.data if f.size else 0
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
def solve(address, settings, H, f, A, upper, lower, sense, warm, equality, active, low,
          linalg):
    """:func:`quadprog` as :func:`torquemin.methods.qp.solve_qp` makes it: ``sense`` is
    left as it is (copied); with ``warm`` (the multipliers of an earlier solution of a
    QP with the same rows; an empty array: none) its nonzero inequality rows start as
    DAQP's working set (flag ``active``, plus ``low`` on a negative multiplier: the
    lower bound), and where that does not end optimal (exit flag 1, 2 or 4) the cold
    solve follows. With ``linalg`` (the addresses of :data:`LINALG`; empty: none) the
    QP goes to DAQP as :func:`factor` and :func:`least_distance_rows` make it (DAQP's own equality reduction
    off: it costs more set-up than it saves here), where ``H`` is positive definite.
    Returns ``(x, lam, exitflag, iterations)``."""
    if linalg.size:
        ok, R, v = factor(linalg, H, f)
        if ok:
            return _solve_least_distance(address, settings, R, v, A, upper, lower, sense,
                                         warm, equality, active, low, linalg)
    return _solve_direct(address, settings, H, f, A, upper, lower, sense, warm, equality,
                         active, low)


@njit(cache=True)
def _solve_least_distance(address, settings, R, v, A, upper, lower, sense, warm, equality,
                          active, low, linalg):
    """:func:`solve` through :func:`least_distance_rows` (``R, v`` of :func:`factor`)."""
    M, upper_u, lower_u = least_distance_rows(linalg, R, v, A, upper, lower)
    ldp_settings = settings.copy()
    ldp_settings.view(np.int32)[EQ_REDUCTION_WORD] = EQ_REDUCTION_OFF
    u, lam, flag, iterations = _solve_direct(address, ldp_settings, np.empty((0, 0)),
                                             np.empty(0), M, upper_u, lower_u, sense,
                                             warm, equality, active, low)
    return from_least_distance(linalg, R, v, u), lam, flag, iterations


@njit(cache=True)
def _solve_direct(address, settings, H, f, A, upper, lower, sense, warm, equality, active,
                  low):
    """:func:`solve` without ``linalg``; ``H`` and ``f`` empty: a least-distance problem
    (DAQP's ``H = NULL``, ``f = NULL``)."""
    n, rows = A.shape[1], A.shape[0]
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
        flag, done = quadprog(address, settings, H, f, A, upper, lower, start, x, lam,
                              problem, result)
        iterations += done  # (a warm attempt that failed counts too)
        if flag == 1 or flag == 2 or flag == 4:
            break
    return x, lam, flag, iterations


@njit(cache=True)
def solve_screened(address, settings, H, f, A, upper, lower, sense, keep, warm, equality,
                   active, low, tol, linalg, extent):
    """:func:`solve` on the rows ``keep`` (bool; the equality rows always) first, then
    with the rows its solution breaks by more than ``tol`` added, until it breaks none
    (:func:`torquemin.methods.qp.solve_qp_screened`). ``warm``: multipliers of all
    the rows, or empty: the first round's working set; each later round starts from
    the last one's on its rows and from ``warm`` on the rows added; ``linalg`` as for
    :func:`solve` (``H`` factored once for every round); ``extent`` (int64): row ``i``
    of ``A`` is zero from column ``extent[i]`` on (empty: every row full), read where a
    solution is checked against the rows left out. Returns ``(x, lam, exitflag,
    iterations)``, ``lam`` over all the rows (zero on those left out; on an exit that
    is not optimal, whatever DAQP left), ``iterations`` over all the rounds."""
    rows, n = A.shape
    ok, R, v = False, H, f
    if linalg.size:
        ok, R, v = factor(linalg, H, f)
    keep = keep.copy()
    for i in range(rows):
        if sense[i] == equality:
            keep[i] = True
    lam_all = np.zeros(rows)
    start = warm.copy()
    total = 0
    while True:
        index = np.flatnonzero(keep)
        k = index.size
        sub = np.empty((k, n))
        sub_upper, sub_lower = np.empty(k), np.empty(k)
        sub_sense = np.empty(k, dtype=sense.dtype)
        sub_warm = np.empty(k if start.size == rows else 0)
        for r in range(k):
            i = index[r]
            sub[r] = A[i]
            sub_upper[r], sub_lower[r], sub_sense[r] = upper[i], lower[i], sense[i]
            if start.size == rows:
                sub_warm[r] = start[i]
        if ok:
            x, lam, flag, iterations = _solve_least_distance(
                address, settings, R, v, sub, sub_upper, sub_lower, sub_sense, sub_warm,
                equality, active, low, linalg)
        else:
            x, lam, flag, iterations = _solve_direct(address, settings, H, f, sub,
                                                     sub_upper, sub_lower, sub_sense,
                                                     sub_warm, equality, active, low)
        total += iterations
        if not (flag == 1 or flag == 2 or flag == 4) or k == rows:
            break
        broken = False
        for i in range(rows):
            if keep[i]:
                continue
            value = 0.0
            for c in range(extent[i] if extent.size else n):
                value += A[i, c] * x[c]
            if value > upper[i] + tol or value < lower[i] - tol:
                keep[i] = True
                broken = True
        if not broken:
            break
        if start.size != rows:
            start = np.zeros(rows)
        for r in range(k):  # the next round: this one's working set on its rows, the
            start[index[r]] = lam[r]  # warm start's on the rows just added
    for r in range(index.size):
        lam_all[index[r]] = lam[r]
    return x, lam_all, flag, total


@dataclass(frozen=True)
class Binding:
    """What the kernels need: ``address`` of ``daqp_quadprog``, the ``settings``
    struct (float64 words, read-only) for ``primal_tol``, and ``linalg`` the addresses of
    :data:`LINALG` (int64; empty where SciPy's Cython BLAS or LAPACK could not be
    found, or the least-distance path did not agree with DAQP's own set-up: then
    :func:`solve` ignores it)."""

    address: int
    settings: np.ndarray
    linalg: np.ndarray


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
    binding = Binding(address=int(address), settings=settings,
                      linalg=np.zeros(0, dtype=np.int64))
    if not _agrees(binding, primal_tol):
        return None
    linalg = _linalg_addresses()
    if linalg.size and _least_distance_agrees(binding, linalg):
        binding = Binding(address=binding.address, settings=settings, linalg=linalg)
    return binding


def _linalg_addresses() -> np.ndarray:
    """The addresses of :data:`LINALG` (int64, read-only), or an empty array."""
    from numba.extending import get_cython_function_address

    try:
        found = [get_cython_function_address(module, name) for module, name in LINALG]
    except (ImportError, ValueError, AttributeError):
        return np.zeros(0, dtype=np.int64)
    out = np.array(found, dtype=np.int64)
    out.setflags(write=False)
    return out


def _least_distance_agrees(binding: Binding, linalg: np.ndarray) -> bool:
    """Random QPs with equality rows solved with and without ``linalg`` (DAQP's own set-up,
    bit-checked by :func:`_agrees`): the same exit flag and the same solution and
    multipliers to 1e-9 (the two differ in rounding only)."""
    rng = np.random.default_rng(11)
    none = np.zeros(0, dtype=np.int64)
    for n, rows in ((6, 10), (30, 50)):
        for _ in range(5):
            H, f, A, lower, upper, sense = _check_qp(rng, n, rows)
            out = [solve(binding.address, binding.settings, H, f, A, upper, lower, sense,
                         np.zeros(0), 5, 1, 2, way) for way in (none, linalg)]
            (x0, lam0, flag0, _), (x1, lam1, flag1, _) = out
            scale = max(1.0, float(np.abs(lam0).max()))
            if not (flag0 == flag1 == 1 and np.allclose(x0, x1, rtol=0, atol=1e-9)
                    and np.allclose(lam0, lam1, rtol=0, atol=1e-9 * scale)):
                return False
    return True


def _check_qp(rng: np.random.Generator, n: int, rows: int) -> tuple[np.ndarray, ...]:
    """A random feasible QP of the binding's checks: ``(H, f, A, lower, upper, sense)``,
    ``H`` positive definite, the rows a box around ``A x0``, the first two equalities."""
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
    return H, f, A, lower, upper, sense


def _both_ways_agree(address: int, settings: np.ndarray, H: np.ndarray, f: np.ndarray,
                     A: np.ndarray, upper: np.ndarray, lower: np.ndarray, sense: np.ndarray,
                     **options: float) -> bool:
    """One problem through the Python wrapper (``daqp.solve(..., **options)``) and
    through :func:`quadprog` with ``settings``: optimal on both, with the same bits
    (solution, multipliers, iterations)."""
    import daqp

    z, _, flag, info = daqp.solve(H.copy(), f.copy(), A.copy(), upper.copy(), lower.copy(),
                                  sense.copy(), **options)
    x, lam = np.empty(A.shape[1]), np.empty(A.shape[0])
    exit_c, iterations = quadprog(address, settings, H.copy(), f.copy(), A.copy(),
                                  upper.copy(), lower.copy(), sense.copy(), x, lam,
                                  np.zeros(PROBLEM_WORDS, np.int64),
                                  np.zeros(RESULT_WORDS, np.int64))
    return bool(exit_c == flag == 1 and iterations == info["iterations"]
                and np.array_equal(x, z) and np.array_equal(lam, info["lam"]))


def _agrees(binding: Binding, primal_tol: float) -> bool:
    """The same QPs through the Python wrapper and through :func:`quadprog`: the same
    bits (:func:`_both_ways_agree`)."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        H, f, A, lower, upper, sense = _check_qp(rng, 6, 10)
        if not _both_ways_agree(binding.address, binding.settings, H, f, A, upper, lower,
                                sense, primal_tol=primal_tol):
            return False
    return True


@lru_cache(maxsize=None)
def binding(primal_tol: float) -> Binding | None:
    """The checked :class:`Binding` for ``primal_tol``, or ``None`` (module docstring)."""
    return _load(primal_tol)


#: The float64 words of the settings struct that hold ``eps_prox`` and ``eta_prox``
#: (after five tolerances, ``cycle_tol`` and ``iter_limit`` sharing one word, and
#: ``fval_bound``), and DAQP's defaults there (``DAQP_DEFAULT_EPS_PROX``,
#: ``DAQP_DEFAULT_ETA``: automatic), which :func:`proximal_settings` checks first.
EPS_PROX_WORD, ETA_PROX_WORD = 7, 8
PROXIMAL_DEFAULTS = (-1e-6, -1.0)
#: An ``eta_prox`` coarse enough to change the check LPs' answers (see below).
COARSE_ETA = 0.1


@lru_cache(maxsize=None)
def proximal_settings(primal_tol: float, eps_prox: float,
                      eta_prox: float) -> np.ndarray | None:
    """The settings of ``binding(primal_tol)`` with DAQP's proximal-point weights
    ``eps_prox`` and ``eta_prox`` written in (what ``daqp.solve(..., eps_prox=,
    eta_prox=)`` passes: for an LP, whose Hessian is zero), read-only; ``None`` when
    there is no binding, the two words do not hold DAQP's defaults, or test LPs solved
    through both paths do not give the same bits."""
    found = binding(primal_tol)
    if found is None:
        return None
    if (found.settings[EPS_PROX_WORD], found.settings[ETA_PROX_WORD]) != PROXIMAL_DEFAULTS:
        return None
    def written(eps: float, eta: float) -> np.ndarray:
        out = found.settings.copy()
        out[EPS_PROX_WORD], out[ETA_PROX_WORD] = eps, eta
        out.setflags(write=False)
        return out

    # the weights asked for, and a coarse eta (0.1) that changes the LPs' answers: a
    # word that is not eta_prox would then disagree with the wrapper
    for eta in (eta_prox, COARSE_ETA):
        if not _lp_agrees(found.address, written(eps_prox, eta), primal_tol, eps_prox, eta):
            return None
    return written(eps_prox, eta_prox)


def _lp_agrees(address: int, settings: np.ndarray, primal_tol: float, eps_prox: float,
               eta_prox: float) -> bool:
    """Random bounded LPs (``min c^T x`` over a box of rows, the shape of PTR's
    least-violation LP) through the Python wrapper and through :func:`quadprog`: the
    same bits (:func:`_both_ways_agree`)."""
    rng = np.random.default_rng(11)
    for _ in range(10):
        n, k = 7, 4
        A = np.empty((2 * n, k + 1))
        A[:n, :k] = A[n:, :k] = rng.normal(size=(n, k))
        half = rng.uniform(0.5, 2.0, size=n)
        A[:n, k], A[n:, k] = -half, half
        target = rng.normal(size=n)
        big = np.full(n, 1e30)
        cost = np.zeros(k + 1)
        cost[k] = 1.0
        if not _both_ways_agree(address, settings, np.zeros((k + 1, k + 1)), cost, A,
                                np.concatenate([target, big]), np.concatenate([-big, target]),
                                np.zeros(2 * n, dtype=np.int32), primal_tol=primal_tol,
                                eps_prox=eps_prox, eta_prox=eta_prox):
            return False
    return True
