"""Per-step time of every method on every benchmark robot: the default path (compiled
kernels where they apply), the plain numpy reference path and, for PTR, the generic NLP
solve, measured in one run on the same states, alternating block by block, after a
warm-up. Three times per method and robot, as ``metrics()`` reports them:

- ``model``: the snapshot at the state (M, S, g, J, h, x), :meth:`Robot.snapshot`;
- ``step``: ``method.step`` after the snapshot (``step_time_us_median``);
- ``control``: the whole control step as :func:`torquemin.simulate` runs it: one call
  where the method has a whole-step kernel (``compiled_control``), else the snapshot
  then the step (``control_step_us_median``); beside it the same on the plain numpy
  path, the baseline of the ratio, and the target of the speed issue.

    python benchmarks/step_time.py                 # table
    python benchmarks/step_time.py --json out.json # the same as JSON
    python benchmarks/step_time.py --steps 20      # quick smoke run
    python benchmarks/step_time.py --scenarios panda_line --methods mtn mbpbr

Robots are found through :data:`BENCH_SCENARIOS` (a label and a scenario each) plus
one shipped scenario per further robot model (for instance a Pinocchio Panda once a
scenario for it ships); add a line to the list to benchmark another.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

import torquemin as tm  # noqa: E402
from torquemin import kernels  # noqa: E402

#: (label, scenario) pairs always benchmarked; the states are the scenario's closed loop.
BENCH_SCENARIOS: list[tuple[str, str]] = [("report 3R arm", "long")]
#: How many states the generic PTR solve is timed on (it takes milliseconds per step).
GENERIC_STATES = 150
#: Steps run untimed first on every path.
WARMUP_STEPS = 50
#: The paths alternate in blocks of this many consecutive states.
BLOCK = 25
#: Targets for the median whole control step [us] (snapshot plus method), by robot
#: (``"planar"``: the report's 3R arm, ``"panda"``) and method.
TARGETS = {
    "planar": {"mtn": 5, "mtnd": 5, "mtnb": 5, "mbp": 8, "mbpd": 8, "mbpb": 12, "mbpbd": 12,
               "mbpbr": 12, "ptr": 10, "mpc": 100},
    "panda": {"mtn": 8, "mtnd": 8, "mtnb": 8, "mbp": 15, "mbpd": 15, "mbpb": 25, "mbpbd": 25,
              "mbpbr": 25, "ptr": 60, "mpc": 500},
}


def target_of(robot, name: str) -> float | None:
    kind = "panda" if getattr(robot, "name", "") == "panda" else (
        "planar" if type(robot).__name__ == "PlanarArm" and robot.n_joints == 3 else None)
    return TARGETS.get(kind, {}).get(name)


def robot_key(robot) -> str:
    return f"{type(robot).__name__}/{robot.n_joints}"


def discover_scenarios() -> list[tuple[str, str]]:
    """:data:`BENCH_SCENARIOS`, then the first shipped scenario of every other robot
    model (by class and joint count) that loads with the installed extras."""
    chosen = list(BENCH_SCENARIOS)
    seen = set()
    for _, name in chosen:
        seen.add(robot_key(tm.load_scenario(name).problem().robot))
    for name in tm.scenarios.list_scenarios():
        try:
            robot = tm.load_scenario(name).problem().robot
        except Exception as exc:  # a missing optional extra: say so, go on
            print(f"# skipping scenario {name!r}: {exc}", file=sys.stderr)
            continue
        if robot_key(robot) not in seen:
            seen.add(robot_key(robot))
            chosen.append((getattr(robot, "name", robot_key(robot)), name))
    return chosen


#: With ``--steps`` (a quick run), the states come from this cheap method's closed loop
#: instead of each method's own (whose whole run can take seconds, e.g. mpc's).
QUICK_STATES_METHOD = "mtnd"


def states_of(problem, name: str, steps: int | None):
    """The states of the method ``name``'s own closed loop on the scenario as ``(t, q,
    qd)``; with ``steps``, that many states spread over the motion (``main`` passes
    :data:`QUICK_STATES_METHOD` then, once per robot, instead of each method)."""
    run = tm.simulate(problem, tm.make_method(name))
    idx = np.arange(run.steps)
    if steps is not None and steps < run.steps:
        idx = np.linspace(0, run.steps - 1, steps).round().astype(int)
    return [(float(run.t[k]), run.q[k], run.qd[k]) for k in idx]


def time_step(method, problem, snap, t) -> float:
    start = time.perf_counter_ns()
    method.step(problem, snap, t)
    return (time.perf_counter_ns() - start) / 1e3


def time_control(method, control, problem, robot, q, qd, t) -> tuple[float, float]:
    """``(model, control)`` [us] of one whole control step: the fused call where the
    method has one (model 0: inside it), else the snapshot and the step."""
    clock = time.perf_counter_ns
    if control is not None:
        start = clock()
        control(q, qd, t)
        return 0.0, (clock() - start) / 1e3
    start = clock()
    snap = robot.snapshot(q, qd)
    middle = clock()
    method.step(problem, snap, t)
    end = clock()
    return (middle - start) / 1e3, (end - start) / 1e3


def summary(samples: list[float]) -> dict:
    a = np.asarray(samples)
    median = float(np.median(a))
    return {"median_us": median, "p5_us": float(np.percentile(a, 5)),
            "p95_us": float(np.percentile(a, 95)),
            "steps_per_s": 1e6 / median if median > 0 else None,
            "samples": int(a.size)}


def bench_method(name: str, problem, states: list, generic_states: int) -> dict:
    """The timings of method ``name`` on ``states`` (:func:`states_of`)."""
    robot = problem.robot
    paths = {"default": tm.make_method(name), "reference": tm.make_method(name)}
    if name == "ptr":
        paths["generic"] = tm.make_method(name, solver="generic")
    method_cls = tm.METHODS[name]
    # a compiled step of its own (else the default path differs only in the snapshots
    # and shared kernels the method calls)
    compiled = (kernels.enabled() and method_cls.has_compiled_step()
                and paths["default"].compiled_step(problem) is not None)
    samples = {key: [] for key in (*paths, "model", "control", "reference_control")}
    whole = {"control": tm.make_method(name), "reference_control": tm.make_method(name)}
    fused = whole["control"].control_function(problem)
    every = max(1, len(states) // max(generic_states, 1))
    warm = states[:min(WARMUP_STEPS, len(states))]
    for phase, todo in (("warmup", warm), ("timed", states)):
        # alternate between the paths block by block (steady caches within a block,
        # the same machine load for every path)
        for first in range(0, len(todo), BLOCK):
            block = todo[first:first + BLOCK]
            for key, method in paths.items():
                for i, (t, q, qd) in enumerate(block, start=first):
                    if key == "generic" and phase == "timed" and i % every:
                        continue
                    if key == "reference":
                        with kernels.reference_path():
                            dt = time_step(method, problem, robot.snapshot(q, qd), t)
                    else:  # the default path, and the generic solve as configured by default
                        dt = time_step(method, problem, robot.snapshot(q, qd), t)
                    if phase == "timed":
                        samples[key].append(dt)
            # the whole control step, then its numpy baseline, each over the block (one
            # path at a time, as above: alternating them state by state left each call
            # the other's caches and put mtn's fused step at 19.6 us against 7.6 us in
            # a closed loop)
            for t, q, qd in block:
                model, control = time_control(whole["control"], fused, problem, robot,
                                              q, qd, t)
                if phase == "timed":
                    samples["model"].append(model)
                    samples["control"].append(control)
            with kernels.reference_path():
                for t, q, qd in block:
                    _, baseline = time_control(whole["reference_control"], None,
                                               problem, robot, q, qd, t)
                    if phase == "timed":
                        samples["reference_control"].append(baseline)
    out = {key: summary(v) for key, v in samples.items()}
    out["fused"] = fused is not None
    out["target_us"] = target_of(robot, name)
    out["control_speedup_vs_numpy"] = (out["reference_control"]["median_us"]
                                       / out["control"]["median_us"])
    out["compiled_step"] = bool(compiled)
    out["speedup_vs_reference"] = out["reference"]["median_us"] / out["default"]["median_us"]
    if "generic" in out:
        out["speedup_vs_generic"] = out["generic"]["median_us"] / out["default"]["median_us"]
    return out


def machine() -> dict:
    info = {"platform": platform.platform(), "python": platform.python_version(),
            "processor": platform.processor(), "numpy": np.__version__,
            "numba": None, "cpus": os.cpu_count(), "torquemin": tm.__version__,
            "kernels_enabled": kernels.enabled()}
    try:
        import numba

        info["numba"] = numba.__version__
    except ImportError:
        pass
    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=5).stdout
        for line in lscpu.splitlines():
            if line.startswith("Model name:"):
                info["cpu"] = line.split(":", 1)[1].strip()
    except (OSError, subprocess.SubprocessError):
        pass
    try:
        info["load_average"] = os.getloadavg()
    except OSError:
        pass
    return info


def control_table(results: dict) -> str:
    """The whole control step per robot and method, with the target beside it."""
    lines = ["| robot | method | control step [us] | method step [us] | model [us] | "
             "numpy control step [us] | numpy / control | target [us] | met |",
             "|" + " --- |" * 9]
    for robot, methods in results["robots"].items():
        for name, res in methods.items():
            target = res["target_us"]
            control = res["control"]["median_us"]
            model = "in the step's kernel" if res["fused"] else f"{res['model']['median_us']:.1f}"
            step = "(one call)" if res["fused"] else f"{res['default']['median_us']:.1f}"
            met = "" if target is None else ("yes" if control <= target else "no")
            lines.append(f"| {robot} | {name} | {control:.1f} | {step} | {model} | "
                         f"{res['reference_control']['median_us']:.1f} | "
                         f"{res['control_speedup_vs_numpy']:.1f} | "
                         f"{'' if target is None else target} | {met} |")
    return "\n".join(lines)


def table(results: dict) -> str:
    head = ("| robot | method | path | median [us] | p5 [us] | p95 [us] | steps/s | "
            "reference / default | generic / default |")
    lines = [head, "|" + " --- |" * 9]
    for robot, methods in results["robots"].items():
        for name, res in methods.items():
            for key in ("default", "reference", "generic"):
                if key not in res:
                    continue
                r = res[key]
                label = {"default": "default (compiled step)" if res["compiled_step"]
                         else "default", "reference": "numpy reference",
                         "generic": "generic NLP (scipy)"}[key]
                ratio_ref = f"{res['speedup_vs_reference']:.1f}" if key == "default" else ""
                ratio_gen = (f"{res['speedup_vs_generic']:.0f}"
                             if key == "default" and "speedup_vs_generic" in res else "")
                lines.append(f"| {robot} | {name} | {label} | {r['median_us']:.1f} | "
                             f"{r['p5_us']:.1f} | {r['p95_us']:.1f} | "
                             f"{r['steps_per_s']:.0f} | {ratio_ref} | {ratio_gen} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=None,
                        help="states per robot (default: every step of the scenario)")
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    parser.add_argument("--methods", nargs="*", default=None,
                        help="method names (default: every registered method)")
    parser.add_argument("--scenarios", nargs="*", default=None,
                        help="scenario names (default: BENCH_SCENARIOS and one per "
                             "further robot model)")
    args = parser.parse_args(argv)
    names = args.methods or list(tm.METHODS)
    generic_states = GENERIC_STATES if args.steps is None else min(GENERIC_STATES, args.steps)
    results = {"machine": machine(), "robots": {}, "units": "microseconds per step"}
    chosen = (discover_scenarios() if args.scenarios is None
              else [(scenario, scenario) for scenario in args.scenarios])
    for label, scenario in chosen:
        problem = tm.load_scenario(scenario).problem()
        # a quick run: every method on the states of one cheap closed loop
        quick = (None if args.steps is None
                 else states_of(problem, QUICK_STATES_METHOD, args.steps))
        results["robots"][label] = {
            name: bench_method(name, problem,
                               quick if quick is not None else states_of(problem, name, None),
                               generic_states) for name in names}
        results["robots"][label]["_scenario"] = scenario
    scen = {r: m.pop("_scenario") for r, m in results["robots"].items()}
    results["scenarios"] = scen
    print(control_table(results))
    print()
    print(table(results))
    m = results["machine"]
    print(f"\nmachine: {m.get('cpu', m['processor'])}, {m['cpus']} CPUs, {m['platform']}, "
          f"Python {m['python']}, numpy {m['numpy']}, numba {m['numba']}, "
          f"load average {m.get('load_average')}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
