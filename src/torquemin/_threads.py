"""BLAS threads during a run, whatever the import order.

Every matrix here is tiny (n <= 7 or so): BLAS threads only add overhead, and two
processes with threaded BLAS on two cores run several times slower than with one
thread each. Worse, the number of threads changes the order of summation inside BLAS,
and a 7-joint QP's active set is sensitive to it: the same ``mpc`` run on the xArm7
gave 539.212 N^2 m^2 s on one thread and 538.677 on two. ``torquemin/__init__.py``
sets ``OPENBLAS_NUM_THREADS`` (and OMP's, MKL's) to 1 only where numpy was not imported
yet, so a script that began ``import numpy, torquemin`` ran on as many threads as the
machine has cores, one that began ``import torquemin`` on one.

:func:`run_threads` limits the BLAS libraries loaded in the process (through
``threadpoolctl``) for the length of a run to :data:`RUN_THREADS`: the value of
``OPENBLAS_NUM_THREADS`` (else ``OMP_NUM_THREADS``, ``MKL_NUM_THREADS``) that the
environment had before torquemin was imported, or 1 where none was set.
"""

from __future__ import annotations

import contextlib
import os
import sys
from typing import Iterator

#: The environment variables that set BLAS's threads, in the order they are read.
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def user_threads(environ: dict | os._Environ = os.environ) -> int:
    """The BLAS threads the user asked for in ``environ`` (the first of
    :data:`THREAD_VARIABLES` set to a positive integer), else 1."""
    for name in THREAD_VARIABLES:
        value = environ.get(name, "").strip()
        if value.isdigit() and int(value) > 0:
            return int(value)
    return 1


#: BLAS threads inside a run (set when torquemin is imported, before its own defaults).
RUN_THREADS = user_threads()

_controller = None
_modules_seen = -1


def _blas_controller():
    """A ``threadpoolctl.ThreadpoolController`` of the loaded libraries; made again when
    modules were imported since (a library loaded later is then included). Making one
    takes about 2 ms, using it about 30 us."""
    global _controller, _modules_seen
    if _controller is None or len(sys.modules) != _modules_seen:
        from threadpoolctl import ThreadpoolController

        _controller = ThreadpoolController()
        _modules_seen = len(sys.modules)
    return _controller


@contextlib.contextmanager
def run_threads(threads: int | None = None) -> Iterator[None]:
    """Limit every loaded BLAS library to ``threads`` (default :data:`RUN_THREADS`)
    threads inside the ``with`` block; the previous limits come back after it."""
    with _blas_controller().limit(limits=threads or RUN_THREADS, user_api="blas"):
        yield
