"""Per-step wall time of ``mpc`` on the 3R arm, beside a baseline (``mbpbr``, the bounded
preview with one QP of 6 variables per step).

Runs each method on ``short`` (and ``long`` with ``--long``), repeats each run
``--repeat`` times and keeps the smallest median (the least disturbed by other processes
on the machine). Prints the load average before and after, the medians, the 90th
percentiles, the QP size of mpc at the start, and the ratio of mpc's median to the
baseline's. The issue's target is a median of 150 us (compiled, warm-started).

    OPENBLAS_NUM_THREADS=1 python benchmarks/mpc_step_time.py [--repeat 3] [--long]

A benchmark, not a test: it never fails on a timing.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import torquemin as tm  # noqa: E402
from _timing import load_line, step_times_us  # noqa: E402

BASELINE = "mbpbr"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--long", action="store_true", help="also the long motion")
    args = parser.parse_args()
    print(load_line("before"))
    for scenario in ("short", "long") if args.long else ("short",):
        problem = tm.load_scenario(scenario).problem()
        knots = tm.make_method("mpc").knots(problem, 0.0)  # [s], the first step's
        medians = {}
        for method in (BASELINE, "mpc"):
            times = step_times_us(scenario, method, repeat=args.repeat)
            medians[method] = float(np.median(times))
            print(f"{scenario:6s} {method:7s} median {medians[method]:9.1f} us   "
                  f"p90 {np.percentile(times, 90):9.1f} us")
        print(f"{scenario:6s} mpc: {knots.size - 1} intervals at t = 0 "
              f"({3 * (knots.size - 1)} QP variables); mpc / {BASELINE} = "
              f"{medians['mpc'] / medians[BASELINE]:.1f}")
    print(load_line("after"))


if __name__ == "__main__":
    main()
