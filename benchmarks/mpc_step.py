"""Per-step wall time of ``mpc`` on the report's 3R arm (or any scenario, ``--scenarios``),
before and after its compiled path (issues 11 and 15: median step <= 150 us, control
step <= 100 us on the 3R arm; issue 12: 1 ms on the Panda), in one run.

``before`` is the method as it was without a compiled step: :meth:`MPC.reference_step`
(the numpy build of the horizon QP, the planar model through ``robot.snapshot``'s
kernel); ``after`` is :meth:`MPC.compiled_step` (knots, shifted nominal and QP built by
the numba kernels), the same DAQP call. Both run the same closed loops, alternating run
by run, until at least ``--steps`` steps of each are timed, on ``short`` and ``long``,
at the method's defaults and at each parameter set of ``--variants`` (``KEY=VALUE``
pairs joined by commas, e.g. ``far_spacing=0.1``; ``default``: none). Printed: the load average before and
after, the median and 90th percentile of the step (``step_time_us``) and of the whole
control step (snapshot plus step, ``control_step_us``), the median time of one DAQP
call (``solve_qp`` or ``solve_qp_screened``: most steps make one; on a planar line the
warm steps of ``after`` call DAQP inside the one-call kernel, ``mpc_planar_step``, so
there the column counts only the others: the first step and the relaxed ones), and
after / before. ``--check`` also compares the compiled and the plain
numpy reference closed loops (``kernels.reference_path()``) on short, long and planar4r
and prints their largest differences.

    OPENBLAS_NUM_THREADS=1 python benchmarks/mpc_step.py [--steps 1000] [--variants default far_spacing=0.1]
    OPENBLAS_NUM_THREADS=1 python benchmarks/mpc_step.py --check

A benchmark, not a test: it never fails on a timing.
"""

from __future__ import annotations

import argparse
import os
import time

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

import torquemin as tm  # noqa: E402
from torquemin import kernels  # noqa: E402
from torquemin.methods.mpc import solve as mpc_solve  # noqa: E402
from _timing import load_line  # noqa: E402

TARGET_STEP_US = 150.0
TARGET_CONTROL_US = 100.0


class DaqpClock:
    """Wraps ``solve_qp`` and ``solve_qp_screened`` of ``torquemin.methods.mpc.solve``
    (the DAQP calls of every horizon QP; a screened one may solve its QP more than once)
    and keeps the wall time [ns] of every call (the wrapper only times; the arguments
    pass unchanged)."""

    NAMES = ("solve_qp", "solve_qp_screened")

    def __init__(self) -> None:
        self.calls: list[int] = []
        self.originals = {name: getattr(mpc_solve, name) for name in self.NAMES}

    def __enter__(self) -> "DaqpClock":
        def timed(original):
            def call(*args, **kwargs):
                start = time.perf_counter_ns()
                try:
                    return original(*args, **kwargs)
                finally:
                    self.calls.append(time.perf_counter_ns() - start)
            return call

        for name, original in self.originals.items():
            setattr(mpc_solve, name, timed(original))
        return self

    def __exit__(self, *exc) -> None:
        for name, original in self.originals.items():
            setattr(mpc_solve, name, original)


def parse_variant(text: str) -> dict[str, float]:
    """``"far_spacing=0.1,knot_spacing=0.05"`` -> its parameters (``"default"``: none)."""
    if text == "default":
        return {}
    pairs = [item.split("=", 1) for item in text.split(",")]
    if any(len(pair) != 2 for pair in pairs):
        raise SystemExit(f"--variants: {text!r} is not KEY=VALUE[,KEY=VALUE...] or 'default'")
    return {key.strip(): float(value) for key, value in pairs}


def one_run(problem, params: dict, compiled: bool):
    """One closed loop: ``(step_us, control_us, daqp_us)``, the last one per DAQP call."""
    method = tm.make_method("mpc", **params)
    if not compiled:
        method.compiled_step = lambda p: None  # type: ignore[method-assign]
    with DaqpClock() as clock:
        result = tm.simulate(problem, method)
    if result.error is not None:
        raise SystemExit(f"the run failed: {result.error}")
    step = result.step_time_ns / 1e3
    model = getattr(result, "model_time_ns", None)
    control = step + model / 1e3 if model is not None else step
    return step, control, np.asarray(clock.calls) / 1e3


def measure(scenario: str, params: dict, steps: int) -> dict[str, dict]:
    problem = tm.load_scenario(scenario).problem()
    pools: dict[str, dict[str, list]] = {label: {"step": [], "control": [], "daqp": []}
                                         for label in ("before", "after")}
    for label, compiled in (("before", False), ("after", True)):  # warm-up (compilation)
        one_run(problem, params, compiled)
    while min(len(pool["step"]) for pool in pools.values()) < steps:
        for label, compiled in (("before", False), ("after", True)):
            step, control, daqp = one_run(problem, params, compiled)
            pools[label]["step"].extend(step)
            pools[label]["control"].extend(control)
            pools[label]["daqp"].extend(daqp)
    return pools


def check(label: str, params: dict) -> None:
    for scenario in ("short", "long", "planar4r"):
        problem = tm.load_scenario(scenario).problem()
        fast = tm.simulate(problem, tm.make_method("mpc", **params))
        with kernels.reference_path():
            ref = tm.simulate(problem, tm.make_method("mpc", **params))
        limit = float(np.max(problem.robot.torque_upper))
        dq = max(np.abs(fast.q - ref.q).max(), np.abs(fast.qd - ref.qd).max())
        dtau = np.abs(fast.tau - ref.tau).max() / limit
        print(f"check {scenario:8s} {label}: {fast.steps} steps, "
              f"max |dq|, |dqd| {dq:.1e}, max |dtau| / limit {dtau:.1e}, same status "
              f"{np.array_equal(fast.status, ref.status)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000, help="timed steps per path, at least")
    parser.add_argument("--scenarios", nargs="+", default=["short", "long"])
    parser.add_argument("--variants", nargs="+", default=["default", "knot_spacing=0.1"],
                        help="parameter sets KEY=VALUE[,KEY=VALUE] ('default': the method's)")
    parser.add_argument("--check", action="store_true",
                        help="compare compiled and reference closed loops instead")
    args = parser.parse_args()
    variants = [(text, parse_variant(text)) for text in args.variants]
    print(load_line("before"))
    if args.check:
        for label, params in variants:
            check(label, params)
    else:
        print(f"{'scenario':8s} {'variant':>16s} {'path':6s} {'steps':>6s} "
              f"{'step med':>9s} {'p90':>8s} {'control med':>11s} {'p90':>8s} "
              f"{'daqp med/call':>13s}   [us]")
        for scenario in args.scenarios:
            for label, params in variants:
                pools = measure(scenario, params, args.steps)
                medians = {}
                for path, pool in pools.items():
                    step, control = np.asarray(pool["step"]), np.asarray(pool["control"])
                    medians[path] = float(np.median(step)), float(np.median(control))
                    print(f"{scenario:8s} {label:>16s} {path:6s} {step.size:6d} "
                          f"{np.median(step):9.1f} {np.percentile(step, 90):8.1f} "
                          f"{np.median(control):11.1f} {np.percentile(control, 90):8.1f} "
                          f"{np.median(pool['daqp']):13.1f}")
                ratio = medians["after"][0] / medians["before"][0]
                print(f"{scenario:8s} {label:>16s} after / before (median step) {ratio:.2f}; "
                      f"targets: step {TARGET_STEP_US:.0f} us, control {TARGET_CONTROL_US:.0f} us")
    print(load_line("after"))


if __name__ == "__main__":
    main()
