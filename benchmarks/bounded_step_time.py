"""Per-step wall time of the bounded preview methods beside MBP, on the 3R arm.

Runs each method on the report's scenarios (the simulation times every method step,
QP solve included, see ``Result.step_time_ns``), repeats each run ``--repeat`` times and
keeps the smallest median (the least disturbed by other processes on the machine).
Prints the medians, the 90th percentiles, and the ratio to MBP's median.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bounded_step_time.py [--repeat 3]

A benchmark, not a test: it never fails on a timing.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from _timing import step_times_us  # noqa: E402

#: (label, method, parameters)
CANDIDATES = (
    ("mbp", "mbp", {}),
    ("mbpd", "mbpd", {}),
    ("mbpb", "mbpb", {}),
    ("mbpbd", "mbpbd", {}),
    ("mbpb null_space_damping=20", "mbpb", {"null_space_damping": 20.0}),
    ("mbpbd preview_samples=2", "mbpbd", {"preview_samples": 2}),
    ("mbpbr", "mbpbr", {}),
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    for scenario in ("short", "long"):
        print(f"scenario {scenario}: per-step time [us], QP included")
        print(f"  {'method':32s} {'median':>8s} {'p90':>8s} {'/ mbp':>7s}")
        reference = None
        for label, method, params in CANDIDATES:
            times = step_times_us(scenario, method, params, args.repeat)
            median = float(np.median(times))
            reference = reference or median
            print(f"  {label:32s} {median:8.1f} {np.quantile(times, 0.9):8.1f} "
                  f"{median / reference:7.2f}")


if __name__ == "__main__":
    main()
