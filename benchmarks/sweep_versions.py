"""Sweep wall time of a study's first runs, this checkout against another one (e.g. an
older commit in a git worktree), alternating run by run, with the same Python.

    git worktree add /tmp/before 5f32199
    OPENBLAS_NUM_THREADS=1 python benchmarks/sweep_versions.py --other /tmp/before \\
        [--study studies/random_reach.toml] [--runs 200] [--repeat 5] [--workers 2 0]

Each timed run is a fresh ``torquemin sweep STUDY --max-runs RUNS --workers W`` process
(start-up included) into a new folder, its source tree first on ``PYTHONPATH``; one
untimed run per tree first fills numba's cache. Printed: the medians per tree and worker
count, runs per second, and this / other, with the load average before and after. A
benchmark, not a test: it never fails on a timing.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _timing import load_line

HERE = Path(__file__).resolve().parents[1] / "src"


def sweep(source: Path, study: Path, out: Path, runs: int, workers: int) -> float:
    """Wall seconds of one sweep process with ``source`` on ``PYTHONPATH``."""
    env = dict(os.environ, PYTHONPATH=str(source), OPENBLAS_NUM_THREADS="1")
    code = ("import sys; from torquemin.cli import main; sys.argv = ['torquemin', 'sweep', "
            f"{str(study)!r}, '--out', {str(out)!r}, '--max-runs', '{runs}', "
            f"'--workers', '{workers}']; main()")
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"the sweep with {source} failed:\n{done.stderr[-2000:]}")
    return wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--other", type=Path, required=True,
                        help="the other checkout (its src/ is used)")
    parser.add_argument("--study", type=Path,
                        default=Path(__file__).resolve().parents[1] / "studies" / "random_reach.toml")
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--workers", type=int, nargs="+", default=[2, 0])
    args = parser.parse_args()
    trees = {"this": HERE, "other": args.other.resolve() / "src"}
    print(load_line("before"))
    with tempfile.TemporaryDirectory() as tmp:
        for label, source in trees.items():  # numba's cache, per tree
            sweep(source, args.study, Path(tmp) / f"warm-{label}", min(args.runs, 30), 0)
        walls: dict[tuple[str, int], list[float]] = {}
        for rep in range(args.repeat):
            for workers in args.workers:
                for label, source in trees.items():
                    out = Path(tmp) / f"{label}-{workers}-{rep}"
                    walls.setdefault((label, workers), []).append(
                        sweep(source, args.study, out, args.runs, workers))
    print(f"{args.runs} runs of {args.study.name}, {args.repeat} repeats, medians:")
    for workers in args.workers:
        this = statistics.median(walls[("this", workers)])
        other = statistics.median(walls[("other", workers)])
        print(f"  workers {workers}: this {this:.2f} s ({args.runs / this:.1f} runs/s), "
              f"other {other:.2f} s ({args.runs / other:.1f} runs/s), this / other "
              f"{this / other:.2f}")
    print(load_line("after"))


if __name__ == "__main__":
    main()
