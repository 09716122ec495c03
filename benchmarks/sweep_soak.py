"""Soak: a sweep killed with SIGKILL at random moments, again and again, then resumed.

Each round starts ``torquemin sweep`` (local worker processes) into the same folder,
waits a random time, kills it with SIGKILL, and checks that every process it started
(its workers, the multiprocessing resource tracker) is gone. A last run completes the
study. The end state must hold every run of the study exactly once, no process left,
and no part set aside. Prints the counts; exits 1 if a promise is broken.

    PYTHONPATH=src python benchmarks/sweep_soak.py [--rounds 20] [--workers 2] [--seed 0]

Not a test (it takes a minute or two); the unit tests cover each piece quickly.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

STUDY = """
name = "soak"
seed = 11
[robot]
kind = "planar"
name = "report 3R arm"
link_lengths = [1.0, 1.0, 1.0]
link_masses = [10.0, 10.0, 10.0]
gravity = [0.0, 0.0]
torque_limits = [54.0, 24.0, 6.0]
q0_deg = [-45.0, 135.0, -135.0]
[motions]
count = {count}
length = [0.05, 0.3]
acceleration = [1.0, 3.0]
joint_range_deg = [-170, 170]
min_singular_value = 0.2
workspace_margin = 0.05
[control]
dt = 0.002
kp = 10.0
kd = 1.0
[[methods]]
name = "mtn"
[[methods]]
name = "mtnd"
damping = [5.0, 10.0]
"""


def descendants(pid: int) -> set[int]:
    """Every process whose parent chain reaches ``pid`` (Linux /proc)."""
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                parents[int(entry.name)] = int(
                    (entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
    out, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, parent in parents.items() if parent in frontier} - out
        out |= frontier
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=20)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--motions", type=int, default=1000, help="random motions (x3 runs)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--min-wait", type=float, default=6.0, help="[s]")
    parser.add_argument("--max-wait", type=float, default=20.0, help="[s]")
    args = parser.parse_args()

    import pyarrow.parquet as pq

    from torquemin.sweeps.study import load_study

    rng = np.random.default_rng(args.seed)
    root = Path(tempfile.mkdtemp(prefix="torquemin-soak-"))
    study_path = root / "soak.toml"
    study_path.write_text(STUDY.format(count=args.motions))
    expected = {run.run_id for run in load_study(study_path).runs()}
    out = root / "out"
    command = [sys.executable, "-m", "torquemin.cli", "sweep", str(study_path), "--out",
               str(out), "--workers", str(args.workers)]
    env = dict(os.environ)
    orphans = kills = 0
    seen_processes = 0
    started = time.perf_counter()
    for round_ in range(args.rounds):
        proc = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        wait = rng.uniform(args.min_wait, args.max_wait)
        deadline = time.monotonic() + wait
        children: set[int] = set()
        while time.monotonic() < deadline and proc.poll() is None:
            children |= descendants(proc.pid)
            time.sleep(0.05)
        if proc.poll() is None:
            children |= descendants(proc.pid)
            proc.send_signal(signal.SIGKILL)
            kills += 1
        proc.wait()
        seen_processes += len(children)
        gone_by = time.monotonic() + 10.0
        while time.monotonic() < gone_by and any(alive(p) for p in children):
            time.sleep(0.05)
        left = [p for p in children if alive(p)]
        orphans += len(left)
        rows = sum(pq.read_metadata(p).num_rows for p in (out / "runs").glob("part-*.parquet")) \
            if (out / "runs").is_dir() else 0
        print(f"round {round_ + 1:2d}: killed after {wait:4.1f} s, {len(children)} child "
              f"processes seen, {len(left)} left, {rows} rows so far", flush=True)
        if left:
            for pid in left:
                os.kill(pid, signal.SIGKILL)
    final = subprocess.run(command, env=env, capture_output=True, text=True)
    ids = [i for p in sorted((out / "runs").glob("part-*.parquet"))
           for i in pq.read_table(p, columns=["run_id"]).column(0).to_pylist()]
    quarantined = list((out / "quarantine").iterdir()) if (out / "quarantine").exists() else []
    temporaries = list((out / "runs").glob(".part-*"))
    duplicates = len(ids) - len(set(ids))
    missing = len(expected - set(ids))
    extra = len(set(ids) - expected)
    print(f"\n{args.rounds} rounds, {kills} SIGKILLs, {seen_processes} child processes seen, "
          f"{orphans} left behind; final resume exit {final.returncode}: "
          f"{final.stdout.strip()}")
    print(f"study runs {len(expected)}; rows {len(ids)}; distinct {len(set(ids))}; "
          f"duplicates {duplicates}; missing {missing}; foreign {extra}; quarantined parts "
          f"{len(quarantined)}; temporary parts left {len(temporaries)}; "
          f"{time.perf_counter() - started:.0f} s; folder {out}")
    ok = (orphans == 0 and duplicates == 0 and missing == 0 and extra == 0
          and final.returncode == 0 and not temporaries)
    print("OK" if ok else "BROKEN")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
