"""Wall and CPU time of `torquemin reproduce` on both report scenarios, with and without
the videos (the issue's targets: < 20 s and < 60 s on a 2-core machine), and of
`torquemin reproduce --optimal` (what `make run` runs: also mbpb, mbpbd and the bounded
whole-motion optima), with and without the videos.

Runs the installed command line in a subprocess (so the times include start-up and
imports), ``--repeat`` times each, and prints the median wall time, the median CPU time
(the command and its workers) and the load average before each run: on a shared machine
the wall time is only meaningful next to the load.

    python benchmarks/reproduce_time.py [--repeat 3] [--jobs 2] [--only LABEL ...]
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


#: What is measured: a label and the options after `torquemin reproduce`.
CONFIGURATIONS = {
    "--no-video": ["--no-video"],
    "with videos": [],
    "--optimal --no-video": ["--optimal", "--no-video"],
    "--optimal": ["--optimal"],
}


def one_run(args: list[str]) -> tuple[float, float, float]:
    """(wall [s], CPU of the children [s], 1-minute load average before)."""
    load = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(args, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, load


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--jobs", type=int, default=None)
    parser.add_argument("--only", nargs="*", choices=list(CONFIGURATIONS),
                        help="measure only these configurations (default: all)")
    opts = parser.parse_args()
    exe = shutil.which("torquemin") or str(Path(sys.executable).with_name("torquemin"))
    env_note = f"{os.cpu_count()} cores, OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}"
    print(f"torquemin reproduce, both scenarios ({env_note}), {opts.repeat} runs each")
    for label, extra in CONFIGURATIONS.items():
        if opts.only and label not in opts.only:
            continue
        walls, cpus, loads = [], [], []
        for _ in range(opts.repeat):
            out = tempfile.mkdtemp(prefix="tm-bench-")
            try:
                args = [exe, "reproduce", "--out", out, *extra]
                if opts.jobs:
                    args += ["--jobs", str(opts.jobs)]
                wall, cpu, load = one_run(args)
            finally:
                shutil.rmtree(out, ignore_errors=True)
            walls.append(wall), cpus.append(cpu), loads.append(load)
        print(f"  {label:22s} wall median {statistics.median(walls):6.1f} s "
              f"(min {min(walls):.1f}), CPU median {statistics.median(cpus):6.1f} s, "
              f"load average before {', '.join(f'{x:.1f}' for x in loads)}")


if __name__ == "__main__":
    main()
