"""The bounded preview family's whole control step (snapshot plus method,
``metrics()["control_step_us_median"]``) in closed loop, beside the plain numpy path
measured in the same run.

For each scenario (the report's 3R arm on ``short`` and ``long``, the Panda on
``panda_line`` when Pinocchio is installed) and each of mbpb, mbpbd, mbpbr, the motion
plus a 0.5 s hold is simulated ``--repeat`` times on three paths, alternating:

- the default (``Method.control_function``: on the planar arm one fused call per step,
  on a URDF robot the Pinocchio calls and one kernel, no snapshot built);
- "snapshot + step kernel": the compiled snapshot, then the compiled step
  (``Method.compiled_step``, one kernel; the previewed snapshots from
  ``robot.snapshot``): on a URDF robot the default before its fused step (on the planar
  arm the fused step is older: this column is then only the path without it);
- the plain numpy reference (:func:`torquemin.kernels.reference_path`).

Each run's median over its steps (>= 1000 per run) is kept, and the smallest of the
``--repeat`` medians is printed (the least disturbed by other processes), with the
load average before and after.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bounded_control_step.py [--repeat 5]
    OPENBLAS_NUM_THREADS=1 python benchmarks/bounded_control_step.py --scenarios panda_line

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


def control_median(problem, name: str, path: str) -> tuple[float, int]:
    """``(median control step [us], steps)`` of one closed-loop run on ``path``
    (``"default"``, ``"step"``: without the fused control step, ``"numpy"``)."""
    method = tm.make_method(name)
    if path == "numpy":
        with kernels.reference_path():
            run = tm.simulate(problem, method, hold=HOLD)
    else:
        if path == "step":  # the instance's own attribute hides the class's method
            method.compiled_control = lambda problem: None
        run = tm.simulate(problem, method, hold=HOLD)
    assert run.error is None, run.error
    return float(tm.metrics(run)["control_step_us_median"]), int(run.steps)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args(argv)
    out = {"load_average_before": os.getloadavg(), "rows": []}
    print("| scenario | method | steps | control step [us] | snapshot + step kernel [us] | "
          "ratio | numpy control step [us] | numpy / default | target [us] |")
    print("|" + " --- |" * 9)
    for scenario in args.scenarios:
        try:
            problem = tm.load_scenario(scenario).problem()
        except Exception as exc:  # a missing extra (pinocchio): say so, go on
            print(f"# skipping {scenario}: {exc}", file=sys.stderr)
            continue
        for name in METHODS:
            control_median(problem, name, "default")  # warm-up (compilation, caches)
            control_median(problem, name, "step")
            times: dict[str, list[float]] = {"default": [], "step": [], "numpy": []}
            for _ in range(args.repeat):
                for path, values in times.items():
                    median, steps = control_median(problem, name, path)
                    values.append(median)
            best = {path: min(values) for path, values in times.items()}
            row = {"scenario": scenario, "method": name, "steps": steps,
                   "control_us": best["default"], "step_path_control_us": best["step"],
                   "numpy_control_us": best["numpy"], "all_control_us": times["default"],
                   "all_step_path_control_us": times["step"],
                   "all_numpy_control_us": times["numpy"]}
            out["rows"].append(row)
            print(f"| {scenario} | {name} | {steps} | {best['default']:.1f} | "
                  f"{best['step']:.1f} | {best['step'] / best['default']:.2f} | "
                  f"{best['numpy']:.1f} | {best['numpy'] / best['default']:.1f} | "
                  f"{TARGETS.get(scenario, '')} |")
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
