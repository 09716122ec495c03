"""PTR's step on URDF robots with its least-violation LP inside the kernel (DAQP's C
function, the default) against the LP in Python (``least_violation_daqp`` between two
kernel calls, what ran before and what runs without DAQP's binding), measured side by
side in one process.

For each scenario, PTR's own closed loop gives the states; both step functions
(:func:`torquemin.methods.fast_urdf.ptr_step` with the LP settings and with ``None``)
each with their own method instance (the warm start follows the same states) time
``step(problem, snapshot, t)`` on every state, alternating in blocks of 25 states,
``--passes`` times; the first pass is a warm-up. Prints the median, 25th and 75th
percentiles [us] and their ratio, with the load average before and after. The step
only: the snapshot (about 40 us on the Panda here) is the same on both paths.

    OPENBLAS_NUM_THREADS=1 python benchmarks/ptr_least_violation.py [--scenarios panda_line ur5_line]

A benchmark, not a test: it never fails on a timing.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

import torquemin as tm  # noqa: E402
from torquemin import kernels  # noqa: E402
from torquemin.methods import fast_urdf  # noqa: E402
from torquemin.methods.ptr import (LP_PROXIMAL_ETA, LP_PROXIMAL_WEIGHT, PTR,  # noqa: E402
                                   least_violation)
from torquemin.methods.qp import PRIMAL_TOL  # noqa: E402

from _timing import load_line  # noqa: E402

BLOCK = 25


def compare(scenario: str, passes: int) -> dict[str, np.ndarray]:
    """Per-step times [us] of both paths on ``scenario``'s PTR closed loop."""
    problem = tm.load_scenario(scenario).problem()
    robot = problem.robot
    run = tm.simulate(problem, PTR())
    settings = kernels.daqp_proximal_settings(PRIMAL_TOL, LP_PROXIMAL_WEIGHT, LP_PROXIMAL_ETA)
    if settings is None:
        raise SystemExit("no DAQP binding here: the LP runs in Python on both paths")
    paths = {}
    for name, lp in (("LP in the kernel", settings), ("LP in Python", None)):
        method = PTR()
        paths[name] = fast_urdf.ptr_step(method, problem, least_violation, lp)
    states = [(robot.snapshot(run.q[k], run.qd[k]), float(run.t[k])) for k in range(run.steps)]
    times: dict[str, list[int]] = {name: [] for name in paths}
    clock = time.perf_counter_ns
    for _ in range(passes):
        for start in range(0, len(states), BLOCK):
            for name, step in paths.items():
                for snap, t in states[start:start + BLOCK]:
                    begin = clock()
                    step(problem, snap, t)
                    times[name].append(clock() - begin)
    return {name: np.array(v[len(states):]) / 1e3 for name, v in times.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", nargs="+", default=["panda_line", "ur5_line"])
    parser.add_argument("--passes", type=int, default=4, help="passes over the states "
                        "(the first a warm-up)")
    args = parser.parse_args(argv)
    print(load_line("before"))
    print("| scenario | LP in the kernel [us] | LP in Python [us] | ratio of medians |")
    print("| --- | --- | --- | --- |")
    for scenario in args.scenarios:
        try:
            times = compare(scenario, args.passes)
        except Exception as exc:  # a missing extra (pinocchio): say so, go on
            print(f"# skipping {scenario}: {exc}", file=sys.stderr)
            continue
        cells = []
        for v in times.values():
            p25, p50, p75 = np.percentile(v, [25, 50, 75])
            cells.append((p50, f"{p50:.0f} (p25 {p25:.0f}, p75 {p75:.0f})"))
        print(f"| {scenario} | {cells[0][1]} | {cells[1][1]} | {cells[1][0] / cells[0][0]:.2f} |")
    print(load_line("after"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
