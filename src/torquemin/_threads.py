"""BLAS threads during a run, whatever the import order.

Every matrix here is tiny (n <= 7 or so): BLAS threads only add overhead, and two
processes with threaded BLAS on two cores run several times slower than with one
thread each. Worse, the number of threads changes the order of summation inside BLAS,
and a 7-joint QP's active set is sensitive to it: the same ``mpc`` run on the xArm7
(numpy path) gave 539.6765 N^2 m^2 s after ``import numpy, torquemin`` (numpy's
OpenBLAS then on 2 threads) and 539.7706 after ``import torquemin, numpy`` (1 thread).
``torquemin/__init__.py`` sets ``OPENBLAS_NUM_THREADS`` (and OMP's, MKL's) to 1 only
where they are unset, and they only act where numpy was not imported yet.

:func:`run_threads` limits the BLAS libraries loaded in the process (through
``threadpoolctl``) for the length of a run to the threads each would take from the
environment as it was before torquemin was imported, with torquemin's default of 1
filled in (:func:`run_limits`): OpenBLAS reads ``OPENBLAS_NUM_THREADS`` (torquemin sets
it, so ``OMP_NUM_THREADS`` alone does not reach it), MKL ``MKL_NUM_THREADS`` and then
``OMP_NUM_THREADS``, BLIS ``BLIS_NUM_THREADS``.
"""

from __future__ import annotations

import contextlib
import os
import sys
from typing import Iterator, Mapping

#: The environment variables torquemin gives a default of 1 (``torquemin/__init__``).
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
#: Per BLAS library (threadpoolctl's ``internal_api``), the variables it reads, in order.
LIBRARY_VARIABLES = {"openblas": ("OPENBLAS_NUM_THREADS",),
                     "mkl": ("MKL_NUM_THREADS", "OMP_NUM_THREADS"),
                     "blis": ("BLIS_NUM_THREADS",)}


def _positive(value: str | None) -> int | None:
    text = (value or "").strip()
    return int(text) if text.isdigit() and int(text) > 0 else None


def run_limits(environ: Mapping[str, str] = os.environ) -> dict[str, int]:
    """Per BLAS library, the threads of a run: the first of its variables
    (:data:`LIBRARY_VARIABLES`) set in ``environ`` to a positive integer, else 1."""
    out = {}
    for library, names in LIBRARY_VARIABLES.items():
        values = [_positive(environ.get(name)) for name in names]
        out[library] = next((v for v in values if v is not None), 1)
    return out


#: The threads of a run per BLAS library, read when torquemin is imported, before it
#: sets its own defaults (a worker process that must stay on one thread sets this).
RUN_LIMITS = run_limits()

_controller = None
_modules_seen = -1


def _blas_controller():
    """A ``threadpoolctl.ThreadpoolController`` of the loaded libraries; made again when
    modules were imported since (a library loaded later with them is then included; one
    loaded through ctypes alone is not). Making one takes about 2 ms, using it about
    30 us."""
    global _controller, _modules_seen
    if _controller is None or len(sys.modules) != _modules_seen:
        from threadpoolctl import ThreadpoolController

        _controller = ThreadpoolController()
        _modules_seen = len(sys.modules)
    return _controller


@contextlib.contextmanager
def run_threads(limits: Mapping[str, int] | None = None) -> Iterator[None]:
    """Limit every loaded BLAS library to its threads of :data:`RUN_LIMITS` (or
    ``limits``, per ``internal_api``) inside the ``with`` block; the previous limits
    come back after it, an exception included."""
    controller = _blas_controller()
    with contextlib.ExitStack() as stack:
        for library, threads in (limits or RUN_LIMITS).items():
            chosen = controller.select(internal_api=library)
            if chosen.lib_controllers:
                stack.enter_context(chosen.limit(limits=threads))
        yield
