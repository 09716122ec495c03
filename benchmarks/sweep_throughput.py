"""Sweep throughput: runs per second for a study of short random motions with 1 and 2
local worker processes, and the cost of the sweep machinery per run against calling the
simulation directly in a loop.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/sweep_throughput.py [--count 200] [--method mtn]

Prints wall times measured in this one run (a benchmark, not a test: it never fails on a
timing). On a shared or loaded machine the 2-worker speed-up is below 2x.
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from torquemin.core.metrics import metrics  # noqa: E402
from torquemin.sweeps.study import study_from_dict  # noqa: E402
from torquemin.sweeps.sweep import run_sweep, simulate_motion  # noqa: E402

ROBOT = {"kind": "planar", "name": "report 3R arm", "link_lengths": [1.0, 1.0, 1.0],
         "link_masses": [10.0, 10.0, 10.0], "gravity": [0.0, 0.0],
         "torque_limits": [54.0, 24.0, 6.0], "q0_deg": [-45.0, 135.0, -135.0]}


def short_study(count: int, method: str = "mtn"):
    return study_from_dict({
        "name": "throughput", "seed": 11, "robot": ROBOT,
        "motions": {"count": count, "length": [0.05, 0.15], "acceleration": [2.0, 3.0],
                    "joint_range_deg": [-170, 170], "min_singular_value": 0.2,
                    "workspace_margin": 0.05},
        "control": {"dt": 0.001, "kp": 10.0, "kd": 1.0},
        "methods": [{"name": method}],
    }, name="throughput")


def cpu_seconds() -> float:
    """CPU time of this process and its reaped children [s] (robust to other load)."""
    own = time.process_time()
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own + children.ru_utime + children.ru_stime


def timed_sweep(study, workers: int) -> tuple[float, float]:
    """(wall, CPU) seconds of one sweep into a fresh folder."""
    with tempfile.TemporaryDirectory() as folder:
        cpu, start = cpu_seconds(), time.perf_counter()
        report = run_sweep(study, folder, workers=workers, progress=False)
        elapsed, cpu = time.perf_counter() - start, cpu_seconds() - cpu
    assert report.computed == len(study.runs()) and report.failed == 0, report.summary()
    return elapsed, cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=200, help="number of motions")
    parser.add_argument("--method", default="mtn",
                        help="the method every run uses (a slower one, e.g. mbpbr, shows "
                             "the scaling without the fixed cost of starting workers)")
    args = parser.parse_args()
    study = short_study(args.count, args.method)
    runs = study.runs()
    steps = sum(round((r.motion.duration + r.motion.hold) / r.motion.dt) + 1 for r in runs)
    print(f"{len(runs)} runs ({runs[0].method}), {steps} control steps in all, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")

    cpu, start = cpu_seconds(), time.perf_counter()
    for run in runs:
        metrics(simulate_motion(run.motion, run.method, run.params))
    direct = (time.perf_counter() - start, cpu_seconds() - cpu)
    inline = timed_sweep(study, 0)
    one = timed_sweep(study, 1)
    two = timed_sweep(study, 2)

    n = len(runs)
    print(f"{'how':42s} {'wall [s]':>9s} {'runs/s':>8s} {'CPU [s]':>8s}")
    for label, (wall, cpu) in (("simulate + metrics in a loop (baseline)", direct),
                               ("sweep, in this process (--workers 0)", inline),
                               ("sweep, 1 worker process", one),
                               ("sweep, 2 worker processes", two)):
        print(f"{label:42s} {wall:9.2f} {n / wall:8.2f} {cpu:8.2f}")
    print(f"speed-up 2 workers / 1 worker (wall): {one[0] / two[0]:.2f}x")
    for label, (wall, cpu) in (("in process", inline), ("1 worker", one),
                               ("2 workers", two)):
        print(f"sweep machinery overhead ({label}): wall {(wall - direct[0]) / n * 1e3:+.2f} ms "
              f"per run ({(wall - direct[0]) / direct[0] * 100:+.1f} %), CPU "
              f"{(cpu - direct[1]) / n * 1e3:+.2f} ms per run "
              f"({(cpu - direct[1]) / direct[1] * 100:+.1f} %); a run takes "
              f"{direct[0] / n * 1e3:.1f} ms wall, {direct[1] / n * 1e3:.1f} ms CPU")


if __name__ == "__main__":
    main()
