"""The bounded preview family's whole control step (snapshot plus method,
``metrics()["control_step_us_median"]``) in closed loop, beside the plain numpy path
measured in the same run.

For each scenario (the report's 3R arm on ``short`` and ``long``, the Panda on
``panda_line`` when Pinocchio is installed) and each of mbpb, mbpbd, mbpbr, the motion
plus a 0.5 s hold is simulated ``--repeat`` times on the default path (the compiled
kernels: on the planar arm one fused call per step, elsewhere the snapshot then one
kernel call) and as often on the reference path (:func:`torquemin.kernels.reference_path`),
alternating; each run's median over its steps (>= 1000 per run) is kept, and the
smallest of the ``--repeat`` medians is printed (the least disturbed by other processes),
with the load average before and after.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bounded_control_step.py [--repeat 5]

A benchmark, not a test: it never fails on a timing.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

import torquemin as tm  # noqa: E402
from torquemin import kernels  # noqa: E402

SCENARIOS = ("short", "long", "panda_line")
METHODS = ("mbpb", "mbpbd", "mbpbr")
HOLD = 0.5  # [s]
#: The issue's targets [us] (median whole control step), by scenario's robot.
TARGETS = {"short": 12, "long": 12, "panda_line": 25}


def control_median(problem, name: str, reference: bool) -> tuple[float, int]:
    """``(median control step [us], steps)`` of one closed-loop run."""
    if reference:
        with kernels.reference_path():
            run = tm.simulate(problem, tm.make_method(name), hold=HOLD)
    else:
        run = tm.simulate(problem, tm.make_method(name), hold=HOLD)
    assert run.error is None, run.error
    return float(tm.metrics(run)["control_step_us_median"]), int(run.steps)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args(argv)
    out = {"load_average_before": os.getloadavg(), "rows": []}
    print("| scenario | method | steps | control step [us] | numpy control step [us] | "
          "numpy / compiled | target [us] |")
    print("|" + " --- |" * 7)
    for scenario in SCENARIOS:
        try:
            problem = tm.load_scenario(scenario).problem()
        except Exception as exc:  # a missing extra (pinocchio): say so, go on
            print(f"# skipping {scenario}: {exc}", file=sys.stderr)
            continue
        for name in METHODS:
            control_median(problem, name, False)  # warm-up (compilation, caches)
            fast, slow = [], []
            for _ in range(args.repeat):
                median, steps = control_median(problem, name, False)
                fast.append(median)
                slow.append(control_median(problem, name, True)[0])
            row = {"scenario": scenario, "method": name, "steps": steps,
                   "control_us": min(fast), "numpy_control_us": min(slow),
                   "all_control_us": fast, "all_numpy_control_us": slow}
            out["rows"].append(row)
            print(f"| {scenario} | {name} | {steps} | {min(fast):.1f} | {min(slow):.1f} | "
                  f"{min(slow) / min(fast):.1f} | {TARGETS.get(scenario, '')} |")
    out["load_average_after"] = os.getloadavg()
    print(f"\nload average before {tuple(round(x, 2) for x in out['load_average_before'])}, "
          f"after {tuple(round(x, 2) for x in out['load_average_after'])}; medians over each "
          f"run's steps, the smallest of {args.repeat} runs")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
