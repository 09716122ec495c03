"""BLAS threads inside a run do not depend on the import order (torquemin._threads)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from torquemin import _threads

# A script that imports numpy before torquemin (numpy's BLAS then starts with as many
# threads as OpenBLAS picks, as no variable was set), and prints the BLAS libraries'
# threads outside and inside a run, and in a method step of a real simulation.
SCRIPT = r"""
import json
import numpy as np
import torquemin as tm
from threadpoolctl import threadpool_info
from torquemin import _threads
from torquemin.methods.mtn import MTN

seen = []

class Recording(MTN):
    name = "recording"
    def step(self, problem, snap, t):
        seen.append(sorted({i["num_threads"] for i in threadpool_info()
                            if i["user_api"] == "blas"}))
        return super().step(problem, snap, t)

outside = sorted({i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"})
with _threads.run_threads():
    inside = sorted({i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"})
problem = tm.load_scenario("short").problem()
method = Recording()
method.control_function = lambda problem: None  # the numpy step, where seen is filled
tm.simulate(problem, method)
print(json.dumps({"outside": outside, "inside": inside, "run": seen[0], "runs": len(seen),
                  "RUN_THREADS": _threads.RUN_THREADS}))
"""


def _run(env_extra: dict) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in _threads.THREAD_VARIABLES}
    env.update(env_extra)
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                         env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_user_threads_reads_the_first_positive_setting():
    assert _threads.user_threads({}) == 1
    assert _threads.user_threads({"OPENBLAS_NUM_THREADS": "3"}) == 3
    assert _threads.user_threads({"OMP_NUM_THREADS": "2"}) == 2
    assert _threads.user_threads({"OPENBLAS_NUM_THREADS": "0", "MKL_NUM_THREADS": "4"}) == 4
    assert _threads.user_threads({"OPENBLAS_NUM_THREADS": "many"}) == 1


@pytest.mark.slow
def test_a_run_uses_one_blas_thread_though_numpy_was_imported_first():
    report = _run({})
    assert report["RUN_THREADS"] == 1
    assert report["inside"] == [1] and report["run"] == [1], report
    assert report["runs"] > 100  # every step of short went through the recording step


@pytest.mark.slow
def test_a_run_keeps_the_threads_the_user_set():
    report = _run({"OPENBLAS_NUM_THREADS": "2"})
    assert report["RUN_THREADS"] == 2
    assert report["inside"] == [2] and report["run"] == [2], report
