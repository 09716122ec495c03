"""BLAS threads inside a run do not depend on the import order (torquemin._threads)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from torquemin import _threads

# A script that imports numpy before torquemin (numpy's BLAS then starts with as many
# threads as OpenBLAS picks, as no variable was set), and prints the OpenBLAS
# libraries' threads outside a run, inside run_threads, and in every method step of a
# real simulation.
SCRIPT = r"""
import json
import numpy as np
import torquemin as tm
from threadpoolctl import threadpool_info
from torquemin import _threads
from torquemin.methods.mtn import MTN

def openblas():
    return sorted({i["num_threads"] for i in threadpool_info()
                   if i["internal_api"] == "openblas"})

seen = []

class Recording(MTN):
    name = "recording"
    def step(self, problem, snap, t):
        seen.append(openblas())
        return super().step(problem, snap, t)

outside = openblas()
with _threads.run_threads():
    inside = openblas()
problem = tm.load_scenario("short").problem()
method = Recording()
method.control_function = lambda problem: None  # the numpy step, where seen is filled
tm.simulate(problem, method)
print(json.dumps({"outside": outside, "inside": inside, "run": seen,
                  "runs": len(seen), "limits": _threads.RUN_LIMITS}))
"""


def _run(env_extra: dict) -> dict:
    env = {k: v for k, v in os.environ.items()
           if k not in _threads.THREAD_VARIABLES + ("BLIS_NUM_THREADS",)}
    env.update(env_extra)
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                         env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_run_limits_are_what_each_library_would_read():
    assert _threads.run_limits({}) == {"openblas": 1, "mkl": 1, "blis": 1}
    assert _threads.run_limits({"OPENBLAS_NUM_THREADS": "3"})["openblas"] == 3
    # OpenBLAS reads OMP_NUM_THREADS only where OPENBLAS_NUM_THREADS is unset, and
    # torquemin sets that one: OMP alone reaches MKL, not OpenBLAS
    assert _threads.run_limits({"OMP_NUM_THREADS": "2"}) == {"openblas": 1, "mkl": 2,
                                                             "blis": 1}
    assert _threads.run_limits({"MKL_NUM_THREADS": "4", "OMP_NUM_THREADS": "2"})["mkl"] == 4
    assert _threads.run_limits({"OPENBLAS_NUM_THREADS": "0"})["openblas"] == 1
    assert _threads.run_limits({"OPENBLAS_NUM_THREADS": "many"})["openblas"] == 1


@pytest.mark.slow
@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one core: OpenBLAS starts on one "
                    "thread whatever the import order")
def test_a_run_uses_one_blas_thread_though_numpy_was_imported_first():
    report = _run({})
    assert report["limits"]["openblas"] == 1
    assert max(report["outside"]) > 1, report  # numpy's OpenBLAS, imported first
    assert report["inside"] == [1], report
    assert report["run"] == [[1]] * report["runs"] and report["runs"] > 100, report


@pytest.mark.slow
@pytest.mark.parametrize("env, threads", [({"OPENBLAS_NUM_THREADS": "2"}, 2),
                                          ({"OMP_NUM_THREADS": "2"}, 1)])
def test_a_run_keeps_the_threads_the_user_set(env, threads):
    report = _run(env)
    assert report["limits"]["openblas"] == threads
    assert report["inside"] == [threads], report
    assert report["run"] == [[threads]] * report["runs"], report
