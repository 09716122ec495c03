"""Solvers for the bounded preview family's tiny dense QP, side by side on the same
problems: the QPs that mbpb and mbpbr solve along their own closed loops on the report's
3R arm (``long``: 6 variables, 10 rows) and on the Panda (``panda_line``: 14 variables,
27 rows with the joint limits), recorded from the numpy reference path.

- ``daqp.solve``: DAQP through its Python (Cython) wrapper, as torquemin.methods.qp does;
- ``DAQP C, one call``: the same C function (``daqp_quadprog``) called from a numba
  kernel (torquemin.kernels._daqp), one Python-to-kernel call per QP;
- ``DAQP C, in a kernel``: the same inside one compiled loop (what a whole compiled
  control step pays: no Python at all);
- ``proxsuite dense``: ProxQP's dense backend (``proxsuite.proxqp.dense.QP``, set up and
  solved per QP, eps_abs 1e-12), when ``proxsuite`` is importable (it is not a
  dependency: ``pip install proxsuite``, or put its site-packages on ``--extra-path``:
  after ``pip install --target DIR proxsuite`` that is
  ``DIR/cmeel.prefix/lib/python3.11/site-packages``).

Each solver's answer is compared with ``daqp.solve``'s (max |z - z_daqp| over the
problems, [rad/s^2]); medians of the per-QP times [us] over every recorded QP
(>= 1000 per problem set), the solvers alternating in blocks, after a warm-up.

    python benchmarks/qp_solvers.py [--extra-path DIR] [--json out.json]

A benchmark, not a test: it never fails on a timing.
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
from torquemin.methods import mbpb as mbpb_module  # noqa: E402
from torquemin.methods.qp import EQUALITY, PRIMAL_TOL  # noqa: E402

#: (label, scenario, method, hold [s])
PROBLEM_SETS = [("3R arm mbpb", "long", "mbpb", 0.5), ("3R arm mbpbr", "long", "mbpbr", 0.5),
                ("Panda mbpb", "panda_line", "mbpb", 0.5),
                ("Panda mbpbr", "panda_line", "mbpbr", 0.5)]
BLOCK = 50
#: ProxQP's own setup + solve time of each timed QP [us] (its ``results.info``).
PROXSUITE_OWN_TIMES: list[float] = []


def record_qps(scenario: str, method: str, hold: float) -> list[tuple]:
    """Every QP the numpy reference solves along the method's closed loop (stage 1 and
    any relaxed stage): ``(H, f, C, lower, upper, sense)``."""
    recorded = []
    original = mbpb_module.solve_qp

    def recording(H, f, C, lower, upper, sense):
        recorded.append(tuple(np.array(a) for a in (H, f, C, lower, upper, sense)))
        return original(H, f, C, lower, upper, sense)

    mbpb_module.solve_qp = recording
    try:
        with kernels.reference_path():
            tm.simulate(tm.load_scenario(scenario).problem(), tm.make_method(method), hold=hold)
    finally:
        mbpb_module.solve_qp = original
    return [qp for qp in recorded if qp[0].shape == recorded[0][0].shape]


def solvers(extra_path: str | None) -> dict:
    import daqp
    from numba import njit

    from torquemin.kernels._daqp import PROBLEM_WORDS, RESULT_WORDS, quadprog

    binding = kernels.daqp_binding(PRIMAL_TOL)
    out = {}

    def wrapper(H, f, C, lower, upper, sense):
        z, _, flag, info = daqp.solve(H, f, C, upper, lower, sense.copy(),
                                      primal_tol=PRIMAL_TOL)
        return np.asarray(z)

    out["daqp.solve (Python wrapper)"] = wrapper
    if binding is not None:
        address, settings = binding.address, binding.settings

        @njit(cache=False)
        def one(H, f, C, lower, upper, sense, x, lam, repeats):
            for _ in range(repeats):
                quadprog(address, settings, H, f, C, upper, lower, sense.copy(), x, lam,
                         np.zeros(PROBLEM_WORDS, np.int64), np.zeros(RESULT_WORDS, np.int64))
            return x

        def c_call(H, f, C, lower, upper, sense):
            x, lam = np.empty(H.shape[0]), np.empty(C.shape[0])
            return one(H, f, C, lower, upper, sense, x, lam, 1)

        def c_kernel(H, f, C, lower, upper, sense, repeats=20):
            x, lam = np.empty(H.shape[0]), np.empty(C.shape[0])
            return one(H, f, C, lower, upper, sense, x, lam, repeats)

        out["DAQP C, one call"] = c_call
        out["DAQP C, in a kernel"] = c_kernel
    if extra_path:
        sys.path.insert(0, extra_path)
    try:
        from proxsuite import proxqp
    except ImportError as exc:
        print(f"# proxsuite not importable ({exc}): left out", file=sys.stderr)
        proxqp = None
    if proxqp is not None:
        def prox(H, f, C, lower, upper, sense):
            eq = sense == EQUALITY
            n = H.shape[0]
            qp = proxqp.dense.QP(n, int(eq.sum()), int((~eq).sum()))
            qp.settings.eps_abs = 1e-12
            qp.settings.eps_rel = 0.0
            qp.settings.compute_timings = True
            qp.init(H, f, C[eq], lower[eq], C[~eq], lower[~eq], upper[~eq])
            qp.solve()
            info = qp.results.info
            PROXSUITE_OWN_TIMES.append(info.setup_time + info.solve_time)  # [us]
            return np.array(qp.results.x)

        out["proxsuite dense"] = prox
    return out


def bench(qps: list[tuple], table: dict) -> dict:
    clock = time.perf_counter_ns
    reference = [table["daqp.solve (Python wrapper)"](*qp) for qp in qps]
    results = {}
    for name, solve in table.items():
        worst = 0.0
        for qp, z in zip(qps[:50], reference[:50]):  # warm-up and the answers
            worst = max(worst, float(np.abs(solve(*qp) - z).max()))
        for qp, z in zip(qps, reference):
            worst = max(worst, float(np.abs(solve(*qp) - z).max()))
        results[name] = {"samples": [], "max_abs_diff": worst}
    PROXSUITE_OWN_TIMES.clear()
    for first in range(0, len(qps), BLOCK):
        for name, solve in table.items():
            repeats = 20 if name.endswith("in a kernel") else 1
            for qp in qps[first:first + BLOCK]:
                start = clock()
                solve(*qp)
                results[name]["samples"].append((clock() - start) / 1e3 / repeats)
    for name, res in results.items():
        a = np.asarray(res.pop("samples"))
        res.update(median_us=float(np.median(a)), p95_us=float(np.percentile(a, 95)),
                   qps=int(a.size))
    if PROXSUITE_OWN_TIMES:
        a = np.asarray(PROXSUITE_OWN_TIMES)
        results["proxsuite dense, its own setup + solve time"] = {
            "median_us": float(np.median(a)), "p95_us": float(np.percentile(a, 95)),
            "qps": int(a.size), "max_abs_diff": results["proxsuite dense"]["max_abs_diff"]}
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--extra-path", help="a directory with proxsuite installed")
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args(argv)
    table = solvers(args.extra_path)
    load = os.getloadavg()
    out = {"load_average_before": load, "sets": {}}
    print("| problems | QP size (vars x rows) | solver | median [us] | p95 [us] | "
          "/ daqp.solve | max abs diff to daqp.solve |")
    print("|" + " --- |" * 7)
    for label, scenario, method, hold in PROBLEM_SETS:
        try:
            qps = record_qps(scenario, method, hold)
        except Exception as exc:  # a missing extra (pinocchio): say so, go on
            print(f"# skipping {label}: {exc}", file=sys.stderr)
            continue
        res = bench(qps, table)
        out["sets"][label] = res
        base = res["daqp.solve (Python wrapper)"]["median_us"]
        shape = f"{qps[0][0].shape[0]} x {qps[0][2].shape[0]}"
        for name, r in res.items():
            print(f"| {label} ({r['qps']} QPs) | {shape} | {name} | {r['median_us']:.2f} | "
                  f"{r['p95_us']:.2f} | {r['median_us'] / base:.2f} | "
                  f"{r['max_abs_diff']:.1e} |")
    out["load_average_after"] = os.getloadavg()
    print(f"\nload average before {tuple(round(x, 2) for x in load)}, after "
          f"{tuple(round(x, 2) for x in out['load_average_after'])}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
