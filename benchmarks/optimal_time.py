"""Wall time of the whole-motion optimum: `torquemin optimal --scenario long --bounds
--rest` (target: under 60 s on the 2-core machine).

Runs the CLI command itself ``repeats`` times (a fresh process each: the CasADi build,
the warm-start run, the coarse and fine IPOPT solves are all inside) and prints the
median, then the split reported by the run (build, IPOPT). Not a test: it never fails on
a timing.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/optimal_time.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenario", default="long")
    args = parser.parse_args()
    exe = Path(sys.executable).with_name("torquemin")
    command = [str(exe), "optimal", "--scenario", args.scenario, "--bounds", "--rest", "--json"]
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    walls, last = [], None
    for _ in range(args.repeats):
        start = time.perf_counter()
        done = subprocess.run(command, capture_output=True, text=True, env=env, check=True)
        walls.append(time.perf_counter() - start)
        last = json.loads(done.stdout)
    info = last["optimal"]
    print(" ".join(command[1:]))
    print(f"wall time: median {statistics.median(walls):.1f} s over {len(walls)} runs "
          f"(min {min(walls):.1f}, max {max(walls):.1f}); target < 60 s")
    print(f"last run: IPOPT {info['ipopt_status']}, {info['ipopt_iterations']} iterations, "
          f"IPOPT {info['solve_seconds']:.1f} s, CasADi build {info['build_seconds']:.1f} s, "
          f"int ||tau||^2 = {last['torque_norm_sq_integral']:.2f} N^2 m^2 s")
    try:
        print(f"load average during the runs: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    except OSError:
        pass


if __name__ == "__main__":
    main()
