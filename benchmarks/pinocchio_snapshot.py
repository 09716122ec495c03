"""What a Pinocchio robot's snapshot costs, term by term [us per call, medians].

For each URDF scenario (Panda, UR5, xArm7 by default) this times, on the states of the
scenario's own ``mtnd`` closed loop, every piece of the two snapshot paths of
:class:`torquemin.robots.pinocchio.PinocchioRobot`:

- the reference (:meth:`~PinocchioRobot.reference_snapshot`): ``crba`` and its
  symmetrising copy, ``computeCoriolisMatrix``, ``computeGeneralizedGravity``,
  ``forwardKinematics`` to second order, ``getFrameClassicalAcceleration``,
  ``computeFrameJacobian``, ``updateFramePlacement`` and the task value, the Python glue
  (copies, slicing), and the ``Snapshot`` construction;
- the compiled path (:meth:`~PinocchioRobot.snapshot` with the kernels on): the four
  Pinocchio calls (``computeCoriolisMatrix``, ``crba``, ``computeGeneralizedGravity``,
  ``updateFramePlacement``), the frame kernel that reads ``Data`` through views, the
  output allocations and copies, and the ``Snapshot`` construction;
- the state's model of the MTN family's whole-control-step kernel (no snapshot):
  ``computeAllTerms`` (inertia, ``S qd + g``, Jacobians) and ``updateFramePlacement``;

then the two whole snapshots, alternating block by block in the same run, with their
ratio. Every figure is the median of ``--calls`` single-call timings (at least 1000),
after a warm-up; the clock's own cost (one ``perf_counter_ns`` pair) is printed and
not subtracted. The load average is printed before and after.

    python benchmarks/pinocchio_snapshot.py                 # Panda, UR5, xArm7
    python benchmarks/pinocchio_snapshot.py --scenarios panda_line --calls 5000
    python benchmarks/pinocchio_snapshot.py --json out.json

A benchmark, not a test: it prints numbers and never fails on a timing.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

import torquemin as tm  # noqa: E402
from torquemin import kernels  # noqa: E402
from torquemin.core.model import Snapshot  # noqa: E402

SCENARIOS = ("panda_line", "ur5_line", "xarm7_line")
#: Untimed calls before each measurement.
WARMUP = 200
#: The two whole paths alternate in blocks of this many calls.
BLOCK = 100


def per_call(fn, states, calls: int) -> np.ndarray:
    """``calls`` single-call timings [us] of ``fn(q, qd)`` cycling over ``states``."""
    clock = time.perf_counter_ns
    for i in range(WARMUP):
        q, qd = states[i % len(states)]
        fn(q, qd)
    out = np.empty(calls)
    for i in range(calls):
        q, qd = states[i % len(states)]
        start = clock()
        fn(q, qd)
        out[i] = clock() - start
    return out / 1e3


def pieces(robot, states, calls: int) -> dict[str, dict[str, float]]:
    """Median [us] of every piece of the two paths (each timed alone, its inputs left
    in ``Data`` by the calls before it, as in the snapshot)."""
    import pinocchio as pin

    model, data, fid, views = robot.model, robot._data, robot.frame_id, robot._views
    n, m = robot.n_joints, robot.task_dim
    lwa = pin.LOCAL_WORLD_ALIGNED
    zeros = np.zeros(n)
    below = np.tril(np.ones((n, n), dtype=bool), -1)
    kernel = kernels.compiled_urdf().snapshot_terms
    q0, qd0 = states[0]
    ref_snap = robot.reference_snapshot(q0, qd0)

    def prime(q, qd):  # the state every piece reads
        pin.computeCoriolisMatrix(model, data, q, qd)
        pin.crba(model, data, q)
        pin.computeGeneralizedGravity(model, data, q)
        pin.forwardKinematics(model, data, q, qd, zeros)
        pin.updateFramePlacement(model, data, fid)

    def symmetrise(q, qd):
        M = np.array(views.M)
        np.copyto(M, M.T, where=below)

    def glue_reference(q, qd):  # what the reference does besides the Pinocchio calls
        np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
        views.C.copy(), views.g.copy()
        J6 = views.J  # stands for computeFrameJacobian's returned array
        J6[:m].copy(), np.array([0.0, 0.0, 0.0])[:m].copy(), views.p.copy()

    def allocate(q, qd):  # the compiled path's outputs and copies
        np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
        np.empty((n, n)), np.empty((m, n)), np.empty(m), np.empty(views.mx)
        views.C.copy(), views.g.copy()

    out = (np.empty((n, n)), np.empty((m, n)), np.empty(m), np.empty(views.mx))
    snap_args = tuple(getattr(ref_snap, f) for f in ("q", "qd", "M", "S", "g", "J", "h", "x"))
    terms = {
        "reference": {
            "crba": lambda q, qd: pin.crba(model, data, q),
            "symmetrise M (copy + copyto)": symmetrise,
            "computeCoriolisMatrix": lambda q, qd: pin.computeCoriolisMatrix(model, data, q, qd),
            "computeGeneralizedGravity": lambda q, qd: pin.computeGeneralizedGravity(model, data, q),
            "forwardKinematics(q, qd, 0)": lambda q, qd: pin.forwardKinematics(model, data, q, qd,
                                                                               zeros),
            "getFrameClassicalAcceleration": lambda q, qd: pin.getFrameClassicalAcceleration(
                model, data, fid, lwa),
            "computeFrameJacobian": lambda q, qd: pin.computeFrameJacobian(model, data, q, fid,
                                                                           lwa),
            "updateFramePlacement + translation": lambda q, qd: pin.updateFramePlacement(
                model, data, fid).translation,
            "glue (asarray, copies, slices)": glue_reference,
            "Snapshot(**fields)": lambda q, qd: Snapshot(
                q=snap_args[0], qd=snap_args[1], M=snap_args[2], S=snap_args[3], g=snap_args[4],
                J=snap_args[5], h=snap_args[6], x=snap_args[7]),
        },
        "compiled": {
            "computeCoriolisMatrix": lambda q, qd: pin.computeCoriolisMatrix(model, data, q, qd),
            "crba": lambda q, qd: pin.crba(model, data, q),
            "computeGeneralizedGravity": lambda q, qd: pin.computeGeneralizedGravity(model, data, q),
            "updateFramePlacement": lambda q, qd: pin.updateFramePlacement(model, data, fid),
            "frame kernel (views in, outputs filled)": lambda q, qd: kernel(
                views.M, views.J, views.dJ, views.p, views.R, qd, *out),
            "glue (asarray, allocations, copies)": allocate,
            "Snapshot(positional)": lambda q, qd: Snapshot(*snap_args),
        },
        # the MTN family's control kernel needs only S qd + g of the velocity terms
        "control kernel (mtn family)": {
            "computeAllTerms": lambda q, qd: pin.computeAllTerms(model, data, q, qd),
            "updateFramePlacement": lambda q, qd: pin.updateFramePlacement(model, data, fid),
        },
    }
    result: dict[str, dict[str, float]] = {}
    for path, items in terms.items():
        result[path] = {}
        for label, fn in items.items():
            prime(q0, qd0)
            result[path][label] = float(np.median(per_call(fn, [(q0, qd0)], calls)))
        result[path]["sum of the pieces"] = sum(result[path].values())
    return result


def whole(robot, states, calls: int) -> dict[str, float]:
    """The two whole snapshots, alternating block by block [us, medians]."""
    clock = time.perf_counter_ns
    paths = {"reference": robot.reference_snapshot, "compiled": robot.snapshot}
    samples = {key: [] for key in paths}
    for key, fn in paths.items():
        per_call(fn, states, 10)  # warm
    for first in range(0, calls, BLOCK):
        for key, fn in paths.items():
            for i in range(first, min(first + BLOCK, calls)):
                q, qd = states[i % len(states)]
                start = clock()
                fn(q, qd)
                samples[key].append(clock() - start)
    out = {key: float(np.median(v)) / 1e3 for key, v in samples.items()}
    out["ratio reference / compiled"] = out["reference"] / out["compiled"]
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", nargs="*", default=list(SCENARIOS))
    parser.add_argument("--calls", type=int, default=2000,
                        help="single-call timings per figure (at least 1000)")
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args(argv)
    if not kernels.enabled():
        print("the compiled kernels are off (numba missing or TORQUEMIN_NO_NUMBA set); "
              "nothing to compare", file=sys.stderr)
        return 1
    calls = max(1000, args.calls)
    clock = time.perf_counter_ns
    overhead = np.median([-(clock() - clock()) for _ in range(10000)]) / 1e3
    results = {"load_average_before": os.getloadavg(), "clock_pair_us": float(overhead),
               "calls_per_figure": calls, "robots": {}}
    for name in args.scenarios:
        problem = tm.load_scenario(name).problem()
        robot = problem.robot
        run = tm.simulate(problem, tm.make_method("mtnd"))
        idx = np.linspace(0, run.steps - 1, 200).round().astype(int)
        states = [(np.array(run.q[k]), np.array(run.qd[k])) for k in idx]
        results["robots"][name] = {"robot": robot.name, "pieces": pieces(robot, states, calls),
                                   "whole": whole(robot, states, calls)}
    results["load_average_after"] = os.getloadavg()
    for name, res in results["robots"].items():
        print(f"## {name} ({res['robot']})\n")
        print("| path | piece | median [us] |\n| --- | --- | --- |")
        for path, items in res["pieces"].items():
            for label, value in items.items():
                print(f"| {path} | {label} | {value:.2f} |")
        w = res["whole"]
        print(f"\nwhole snapshot: reference {w['reference']:.2f} us, compiled "
              f"{w['compiled']:.2f} us, ratio {w['ratio reference / compiled']:.2f}\n")
    print(f"clock pair {overhead:.3f} us (not subtracted); load average before "
          f"{results['load_average_before']}, after {results['load_average_after']}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
