"""The whole control step (model snapshot plus method) on URDF robots: the path the
package ran before the Pinocchio speed work (main at 50cfe14), the path it runs now,
and the plain numpy reference, in one run on the same states [us per step, medians].

- ``old``: what the default ran at 50cfe14, rebuilt in this process: the reference
  snapshot (:meth:`PinocchioRobot.reference_snapshot`, Pinocchio's own frame
  functions), the old ``velocity_quadratic_terms`` (three Pinocchio calls per
  velocity), then the step as it dispatched then: the numpy reference for MTN, MTND,
  MTNB; the kernel solve with the previewed model from ``robot.snapshot`` for MBP, MBPD
  (``fast.preview_step_any_robot``); ``PTR.reference_step`` with the numpy fast paths
  (velocity factors, DAQP for the LP, the compiled Newton method) for PTR;
- ``new``: the default now: the whole-control-step kernel where the method has one
  (:meth:`Method.control_function`), else the compiled snapshot then ``method.step``
  (PTR: the one-kernel step of :mod:`torquemin.methods.fast_urdf`);
- ``numpy``: everything inside :func:`torquemin.kernels.reference_path`.

The states are each method's own closed loop on the scenario (cycled to ``--steps``
timed steps, at least 1000); the paths alternate block by block after a warm-up, each
path with its own method instance following the same sequence of states (PTR's warm
start included). The load average is printed before and after. Targets: issue 15's for
the Panda (``benchmarks/step_time.py``'s ``TARGETS``).

    python benchmarks/urdf_control_step.py                       # panda_line
    python benchmarks/urdf_control_step.py --scenarios panda_line ur5_line xarm7_line
    python benchmarks/urdf_control_step.py --methods ptr --steps 3000 --json out.json

A benchmark, not a test: it prints numbers and never fails on a timing.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from typing import Any, Iterator

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

import torquemin as tm  # noqa: E402
from torquemin import kernels  # noqa: E402

METHODS = ("mtn", "mtnd", "mtnb", "mbp", "mbpd", "ptr")
#: The Panda's targets of issue 15 [us] (benchmarks/step_time.py TARGETS["panda"]).
PANDA_TARGETS = {"mtn": 8, "mtnd": 8, "mtnb": 8, "mbp": 15, "mbpd": 15, "ptr": 60}
WARMUP = 50
BLOCK = 25


def old_velocity_quadratic_terms(robot: Any, q: np.ndarray, velocities: np.ndarray):
    """``PinocchioRobot.velocity_quadratic_terms`` as it was at 50cfe14."""
    import pinocchio as pin

    model, data, fid = robot.model, robot._data, robot.frame_id
    q = np.asarray(q, dtype=float)
    V = np.atleast_2d(np.asarray(velocities, dtype=float))
    n, m = model.nv, robot.task_dim
    S = np.empty((V.shape[0], n, n))
    Jdot = np.empty((V.shape[0], m, n))
    for i, v in enumerate(V):
        S[i] = pin.computeCoriolisMatrix(model, data, q, v)
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
        Jdot[i] = pin.getFrameJacobianTimeVariation(model, data, fid,
                                                    pin.LOCAL_WORLD_ALIGNED)[:m]
    return S, Jdot


@contextlib.contextmanager
def old_robot(robot: Any) -> Iterator[None]:
    """The robot's model functions as they were at 50cfe14, inside the block."""
    robot.snapshot = robot.reference_snapshot
    robot.velocity_quadratic_terms = lambda q, V: old_velocity_quadratic_terms(robot, q, V)
    try:
        yield
    finally:
        del robot.snapshot, robot.velocity_quadratic_terms


def states_of(problem, name: str) -> list[tuple[float, np.ndarray, np.ndarray]]:
    run = tm.simulate(problem, tm.make_method(name))
    return [(float(run.t[k]), run.q[k].copy(), run.qd[k].copy()) for k in range(run.steps)]


def bench(problem, name: str, steps: int) -> dict[str, Any]:
    robot = problem.robot
    states = states_of(problem, name)
    order = [states[i % len(states)] for i in range(WARMUP + steps)]
    methods = {key: tm.make_method(name) for key in ("old", "new", "numpy")}
    control = methods["new"].control_function(problem)
    clock = time.perf_counter_ns

    def old(t, q, qd):
        with old_robot(robot):
            start = clock()
            snap = robot.snapshot(q, qd)
            if name == "ptr":
                methods["old"].reference_step(problem, snap, t)
            else:
                methods["old"].step(problem, snap, t)
            return clock() - start

    def new(t, q, qd):
        start = clock()
        if control is not None:
            control(q, qd, t)
        else:
            methods["new"].step(problem, robot.snapshot(q, qd), t)
        return clock() - start

    def numpy(t, q, qd):
        with kernels.reference_path():
            start = clock()
            methods["numpy"].step(problem, robot.snapshot(q, qd), t)
            return clock() - start

    paths = {"old": old, "new": new, "numpy": numpy}
    samples: dict[str, list[float]] = {key: [] for key in paths}
    for first in range(0, len(order), BLOCK):
        block = order[first:first + BLOCK]
        for key, fn in paths.items():
            for i, (t, q, qd) in enumerate(block, start=first):
                dt = fn(t, q, qd)
                if i >= WARMUP:
                    samples[key].append(dt / 1e3)
    out: dict[str, Any] = {key: {"median_us": float(np.median(v)),
                                 "p5_us": float(np.percentile(v, 5)),
                                 "p95_us": float(np.percentile(v, 95)), "samples": len(v)}
                           for key, v in samples.items()}
    out["old_over_new"] = out["old"]["median_us"] / out["new"]["median_us"]
    out["numpy_over_new"] = out["numpy"]["median_us"] / out["new"]["median_us"]
    out["new_path"] = "one kernel call (control_function)" if control is not None else (
        "compiled snapshot + method.step")
    out["target_us"] = PANDA_TARGETS.get(name) if getattr(robot, "name", "") == "panda" else None
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", nargs="*", default=["panda_line"])
    parser.add_argument("--methods", nargs="*", default=list(METHODS))
    parser.add_argument("--steps", type=int, default=1500,
                        help="timed steps per path (at least 1000)")
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args(argv)
    if not kernels.enabled():
        print("the compiled kernels are off; nothing to compare", file=sys.stderr)
        return 1
    steps = max(1000, args.steps)
    results: dict[str, Any] = {"load_average_before": os.getloadavg(), "steps": steps,
                               "scenarios": {}}
    for scenario in args.scenarios:
        problem = tm.load_scenario(scenario).problem()
        results["scenarios"][scenario] = {name: bench(problem, name, steps)
                                          for name in args.methods}
    results["load_average_after"] = os.getloadavg()
    print("| scenario | method | old [us] | new [us] | old / new | numpy [us] | numpy / new "
          "| target [us] | met | new path |")
    print("|" + " --- |" * 10)
    for scenario, methods in results["scenarios"].items():
        for name, r in methods.items():
            target = r["target_us"]
            met = "" if target is None else ("yes" if r["new"]["median_us"] <= target else "no")
            print(f"| {scenario} | {name} | {r['old']['median_us']:.1f} | "
                  f"{r['new']['median_us']:.1f} | {r['old_over_new']:.2f} | "
                  f"{r['numpy']['median_us']:.1f} | {r['numpy_over_new']:.1f} | "
                  f"{'' if target is None else target} | {met} | {r['new_path']} |")
    print(f"\n{steps} timed steps per path; load average before "
          f"{results['load_average_before']}, after {results['load_average_after']}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
