"""Per-step time of the bounded family (mbpb, mbpbd, mbpbr) on the Panda with and
without the joint-limit rows (median microseconds), split into the QP's set-up, the
limit rows and the solve.

    python benchmarks/limits_step_time.py                  # panda_line, 500 steps
    python benchmarks/limits_step_time.py --scenario xarm7_line --json

Timed along the method's own closed-loop motion (eq. 9) after a warm-up; the model
evaluation at the measured state (``snapshot``) is timed apart. This is a benchmark, not
a test: it prints numbers and never fails on a timing.
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import torquemin as tm  # noqa: E402
from torquemin.methods.limits import robot_limit_rows  # noqa: E402
from torquemin.methods.mbpb import solve_bounded_preview  # noqa: E402


def time_method(scenario, name: str, limits: bool, steps: int, warmup: int) -> dict:
    problem, robot = scenario.problem(), scenario.robot
    method = tm.make_method(name, joint_limits=limits)
    p = method.params
    q, qd = np.array(robot.q0, float), np.zeros(robot.n_joints)
    clock = time.perf_counter_ns
    rows_ns, build_ns, solve_ns, step_ns, snap_ns = [], [], [], [], []
    for k in range(warmup + steps):
        t = k * problem.dt
        a = clock()
        snap = robot.snapshot(q, qd)
        b = clock()
        if limits:
            robot_limit_rows(robot, snap, problem.dt, p.max_deceleration,
                             p.velocity_fraction, p.position_margin)
        c = clock()
        bqp = method.build(problem, snap, t)
        d = clock()
        solve_bounded_preview(bqp, robot.n_joints)
        e = clock()
        step = method.step(problem, snap, t)
        f = clock()
        if k >= warmup:
            snap_ns.append(b - a)
            rows_ns.append(c - b)
            build_ns.append(d - c)
            solve_ns.append(e - d)
            step_ns.append(f - e)
        q = q + qd * problem.dt + 0.5 * step.qdd * problem.dt**2
        qd = qd + step.qdd * problem.dt

    def med(values):
        return round(float(np.median(values)) / 1e3, 1)

    return {"scenario": scenario.name, "method": name, "joint_limits": limits,
            "snapshot_us": med(snap_ns), "limit_rows_us": med(rows_ns),
            "build_us (incl. rows)": med(build_ns), "solve_us": med(solve_ns),
            "step_us": med(step_ns)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="panda_line")
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--warmup", type=int, default=50)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    scenario = tm.load_scenario(args.scenario)
    rows = [time_method(scenario, name, limits, args.steps, args.warmup)
            for name in ("mbpb", "mbpbd", "mbpbr") for limits in (False, True)]
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    keys = list(rows[0])
    print(" | ".join(keys))
    for row in rows:
        print(" | ".join(str(row[k]) for k in keys))


if __name__ == "__main__":
    main()
