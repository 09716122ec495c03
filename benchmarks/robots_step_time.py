"""Per-step time of every method on URDF robots through Pinocchio (median microseconds).

A step of a controller is one model evaluation at the measured state (``snapshot``:
M, S, g, J, h, x through Pinocchio) plus the method's step (for MBP/MBPD and PTR this
includes their own extra model evaluations). Both are timed, separately, along the
scenario's own closed-loop motion (the report's eq. 9), after a warm-up.

    python benchmarks/robots_step_time.py                      # panda_line, all methods
    python benchmarks/robots_step_time.py --scenario ur5_line --steps 500 --json

This is a benchmark, not a test: it prints numbers and never fails on a timing.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import torquemin as tm  # noqa: E402


def time_method(scenario, method: str, steps: int, warmup: int) -> dict:
    problem, robot = scenario.problem(), scenario.robot
    stepper = tm.make_method(method)
    q, qd = np.array(robot.q0, float), np.zeros(robot.n_joints)
    snap_ns, step_ns = [], []
    clock = time.perf_counter_ns
    for k in range(warmup + steps):
        t = k * problem.dt
        start = clock()
        snap = robot.snapshot(q, qd)
        middle = clock()
        step = stepper.step(problem, snap, t)
        end = clock()
        if k >= warmup:
            snap_ns.append(middle - start)
            step_ns.append(end - middle)
        q, qd = q + qd * problem.dt + 0.5 * step.qdd * problem.dt**2, qd + step.qdd * problem.dt
    snap_us, step_us = np.array(snap_ns) / 1e3, np.array(step_ns) / 1e3
    total = snap_us + step_us
    return {"scenario": scenario.name, "robot": robot.name, "joints": robot.n_joints,
            "method": method, "steps": steps,
            "snapshot_us_median": float(np.median(snap_us)),
            "method_us_median": float(np.median(step_us)),
            "total_us_median": float(np.median(total)),
            "total_us_p5": float(np.percentile(total, 5)),
            "total_us_p95": float(np.percentile(total, 95)),
            "steps_per_second": float(1e6 / np.median(total))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", action="append",
                        help="scenario name or TOML path (repeatable; default panda_line)")
    parser.add_argument("--method", action="append", help="method (repeatable; default all)")
    parser.add_argument("--steps", type=int, default=300, help="timed steps per method")
    parser.add_argument("--ptr-steps", type=int, default=30,
                        help="timed steps for PTR (its generic solve takes ~25 ms a step)")
    parser.add_argument("--warmup", type=int, default=20, help="untimed steps first")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = parser.parse_args()
    rows = []
    for name in args.scenario or ["panda_line"]:
        scenario = tm.load_scenario(name)
        for method in args.method or list(tm.METHODS):
            steps = args.ptr_steps if method == "ptr" else args.steps
            rows.append(time_method(scenario, method, steps, args.warmup))
    if args.json:
        print(json.dumps({"machine": platform.platform(), "processor": platform.processor(),
                          "python": platform.python_version(), "rows": rows}))
        return
    print(f"{platform.platform()}, Python {platform.python_version()}, "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")
    header = (f"{'scenario':12s} {'method':6s} {'snapshot':>9s} {'method':>9s} {'total':>9s} "
              f"{'p95':>9s} {'steps/s':>9s}   [us, medians]")
    print(header)
    for r in rows:
        print(f"{r['scenario']:12s} {r['method']:6s} {r['snapshot_us_median']:9.1f} "
              f"{r['method_us_median']:9.1f} {r['total_us_median']:9.1f} "
              f"{r['total_us_p95']:9.1f} {r['steps_per_second']:9.0f}")


if __name__ == "__main__":
    main()
