"""What the timing scripts in benchmarks/ share: the load-average line they print
before and after their runs, and the per-step times of the least disturbed of a few
runs. (Imported by the scripts as ``_timing``: they run as ``python benchmarks/X.py``,
so this directory is first on ``sys.path``.)"""

from __future__ import annotations

import os

import numpy as np

import torquemin as tm


def load_line(when: str) -> str:
    """``"load average {when}: 1.02 0.98 1.10"`` (1, 5 and 15 minutes)."""
    return f"load average {when}: {' '.join(f'{x:.2f}' for x in os.getloadavg())}"


def step_times_us(scenario: str, method: str, params: dict | None = None,
                  repeat: int = 3) -> np.ndarray:
    """Per-step times [us] (``Result.step_time_ns``) of ``method`` with ``params`` on
    ``scenario``: of ``repeat`` runs, the one with the smallest median (the least
    disturbed by other processes on the machine)."""
    problem = tm.load_scenario(scenario).problem()
    best = None
    for _ in range(repeat):
        result = tm.simulate(problem, tm.make_method(method, **(params or {})))
        times = result.step_time_ns / 1e3
        if best is None or np.median(times) < np.median(best):
            best = times
    assert best is not None, "repeat must be >= 1"
    return best
