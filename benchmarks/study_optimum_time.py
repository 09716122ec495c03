"""The per-motion optimum of a study: time per motion, IPOPT iterations and statuses, and
whether other solver settings change the result.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/study_optimum_time.py \\
        [--study studies/feasible_reach.toml] [--motions 0:10 | 0,2,5] \\
        [--try 'coarse20={"coarse_factor": 20}' --try 'iter200={"max_iter": 200}']

For each motion (its index range in the study), solves the bounded at-rest optimum in the
2 mm tube (``torquemin.sweeps.optimum.solve_motion``, as the sweep does) with the
default settings and with each ``--try`` (``name=JSON`` of
``torquemin.optimal.SolverSettings`` fields), and prints per motion and setting: IPOPT's
status and feasibility label, the integral of ||tau||^2 [N^2 m^2 s] and its relative
change against the defaults, IPOPT iterations, wall and CPU seconds; then the median and
total per setting. CPU time (this process) is the number to read on a shared machine.
A benchmark, not a test: it never fails on a timing.
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from torquemin.core.metrics import metrics  # noqa: E402
from torquemin.optimal import SolverSettings  # noqa: E402
from torquemin.sweeps import optimum  # noqa: E402
from torquemin.sweeps.study import build_robot, load_study  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--study", default="studies/feasible_reach.toml")
    parser.add_argument("--motions", default="0:10",
                        help="index range START:STOP, or a list I,J,K")
    parser.add_argument("--try", dest="tries", action="append", default=[],
                        help='NAME=JSON of SolverSettings fields, e.g. coarse20={"coarse_factor": 20}')
    args = parser.parse_args()
    study = load_study(args.study)
    if ":" in args.motions:
        start, stop = (int(v) for v in args.motions.split(":"))
        indices = list(range(start, min(stop, len(study.motions))))
    else:
        indices = [int(v) for v in args.motions.split(",")]
    start = indices[0]
    configs = {"default": SolverSettings()}
    for item in args.tries:
        name, _, text = item.partition("=")
        configs[name] = SolverSettings(**json.loads(text))
    params = dict(optimum.OPTIMUM_DEFAULTS)
    # warm up: CasADi import and the compiled warm-start method, outside the timings
    optimum.solve_motion(study.motions[start], build_robot(study.motions[start].robot),
                         params, settings=SolverSettings(max_iter=5, coarse_factor=0))
    totals: dict[str, list] = {name: [] for name in configs}
    print(f"{'motion':>6} {'T [s]':>6} {'setting':>10} {'status':>28} {'label':>10} "
          f"{'int tau^2':>12} {'rel. change':>11} {'iter':>5} {'wall [s]':>8} {'cpu [s]':>7}")
    for index in indices:
        motion = study.motions[index]
        robot = build_robot(motion.robot)
        reference = None
        for name, settings in configs.items():
            wall, cpu = time.perf_counter(), time.process_time()
            result = optimum.solve_motion(motion, robot, params, settings=settings)
            wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
            status = result.meta["ipopt_status"]
            value = metrics(result)["torque_norm_sq_integral"]
            if reference is None:
                reference = (status, value)
            change = abs(value - reference[1]) / reference[1]
            totals[name].append((wall, cpu, status == reference[0], change))
            print(f"{index:>6} {motion.duration:>6.2f} {name:>10} {status:>28} "
                  f"{optimum.feasibility(status):>10} {value:>12.6g} {change:>11.2e} "
                  f"{result.meta['ipopt_iterations']:>5} {wall:>8.2f} {cpu:>7.2f}", flush=True)
    print()
    for name, rows in totals.items():
        a = np.array(rows, float)
        print(f"{name:>10}: {len(rows)} motions, wall median {np.median(a[:, 0]):.2f} s "
              f"total {a[:, 0].sum():.1f} s; cpu median {np.median(a[:, 1]):.2f} s total "
              f"{a[:, 1].sum():.1f} s; same status as default on {int(a[:, 2].sum())}; "
              f"max rel. change of the integral {a[:, 3].max():.2e}")


if __name__ == "__main__":
    main()
