"""A method's control step, this checkout against another one (e.g. an older commit in
a git worktree), alternating run by run, with the same Python.

    git worktree add /tmp/before b7f1d91
    OPENBLAS_NUM_THREADS=1 python benchmarks/step_versions.py --other /tmp/before \\
        [--scenarios panda_line short] [--methods mpc] [--repeat 5] [--hold 0.5]

Each timed run is a fresh process with one source tree first on ``PYTHONPATH`` that
simulates the scenario with the method at its defaults (plus the hold [s]) and reports
``metrics()``' ``step_time_us_median`` and ``control_step_us_median`` (the snapshot
plus the step); one untimed run per tree first fills numba's cache, and the tree that
runs first alternates from pair to pair (the first of a pair ran 5-12 % slower,
whichever tree it was). Printed per
scenario and method: the median over the ``--repeat`` runs of each tree, this / other,
and the two runs' integrals of ||tau||^2 [N^2 m^2 s] (a change that should not move
the result shows it here), with the load average before and after. A benchmark, not a
test: it never fails on a timing.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

from _timing import load_line

HERE = Path(__file__).resolve().parents[1] / "src"

RUN = """
import json, sys
import torquemin as tm
problem = tm.load_scenario(sys.argv[1]).problem()
run = tm.simulate(problem, tm.make_method(sys.argv[2]), hold=float(sys.argv[3]))
m = tm.metrics(run)
print(json.dumps({k: m[k] for k in ("step_time_us_median", "control_step_us_median",
                                    "torque_norm_sq_integral")}))
"""


def one_run(source: Path, scenario: str, method: str, hold: float) -> dict:
    """The metrics of one run in a fresh process with ``source`` on ``PYTHONPATH``."""
    env = dict(os.environ, PYTHONPATH=str(source), OPENBLAS_NUM_THREADS="1")
    done = subprocess.run([sys.executable, "-c", RUN, scenario, method, str(hold)],
                          env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{source}: {scenario} {method} failed:\n{done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--other", type=Path, required=True,
                        help="the other checkout (its src/ is used)")
    parser.add_argument("--scenarios", nargs="+", default=["panda_line", "short"])
    parser.add_argument("--methods", nargs="+", default=["mpc"])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--hold", type=float, default=0.5, help="[s] after the motion")
    args = parser.parse_args(argv)
    trees = {"this": HERE, "other": args.other.resolve() / "src"}
    if not (trees["other"] / "torquemin").is_dir():
        # Without this check the child imports the installed torquemin instead, and the
        # two "trees" silently time the same code.
        parser.error(f"--other: {trees['other']} holds no torquemin package; give the "
                     "checkout's root, not its src/")
    print(load_line("before"))
    print("| scenario | method | control step this [us] | other [us] | this / other | "
          "step this [us] | other [us] | integral this | other |")
    print("|" + " --- |" * 9)
    for scenario in args.scenarios:
        for method in args.methods:
            for source in trees.values():  # numba's cache, untimed
                one_run(source, scenario, method, args.hold)
            runs: dict[str, list[dict]] = {name: [] for name in trees}
            order = list(trees)
            for _ in range(args.repeat):
                # the tree that runs first alternates: the first of a pair ran 5-12 %
                # slower, whichever tree it was (one run each way on the same code)
                for name in order:
                    runs[name].append(one_run(trees[name], scenario, method, args.hold))
                order.reverse()

            def median(name: str, key: str) -> float:
                return statistics.median(r[key] for r in runs[name])

            control = {name: median(name, "control_step_us_median") for name in trees}
            step = {name: median(name, "step_time_us_median") for name in trees}
            print(f"| {scenario} | {method} | {control['this']:.1f} | {control['other']:.1f} "
                  f"| {control['this'] / control['other']:.2f} | {step['this']:.1f} | "
                  f"{step['other']:.1f} | {runs['this'][0]['torque_norm_sq_integral']:.10g} "
                  f"| {runs['other'][0]['torque_norm_sq_integral']:.10g} |")
    print(load_line("after"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
