"""What it takes to be bounded and stable at once: the variants of mbpb/mbpbd tried,
on both report scenarios, with and without a 0.5 s hold at the end.

Prints the README's table (markdown): per scenario the steps over a limit, the final
||qd|| at T_f and after the hold [rad/s], the max tracking error [mm], the largest
step-to-step torque change away from the reference's jumps [share of the limit], the
integral of ||tau||^2 [N^2 m^2 s], and whether the goal (torquemin.stability) holds on
all four runs. The last two columns are each scenario's integral over the bounded,
at-rest whole-motion optimum's (``torquemin optimal --bounds --rest``, 2 mm tube;
needs ``pip install torquemin[optimal]``, about 10 s per scenario); issue 5 aims at
<= 1.5 on long.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bounded_variants.py      (about two minutes)
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import torquemin as tm  # noqa: E402
from torquemin.core.stability import goal  # noqa: E402

VARIANTS = (
    ("mbp (unbounded, reference)", "mbp", {}),
    ("mbpd (unbounded, reference)", "mbpd", {}),
    ("ptr (bounded, reference)", "ptr", {}),
    ("mbpb", "mbpb", {}),
    ("mbpb bound_preview=false", "mbpb", {"bound_preview": False}),
    ("mbpbd (d = 10)", "mbpbd", {}),
    ("mbpbd bound_preview=false", "mbpbd", {"bound_preview": False}),
    ("mbpbd damping=3", "mbpbd", {"damping": 3.0}),
    ("mbpbd damping=5", "mbpbd", {"damping": 5.0}),
    ("mbpbd weight_future=0.5", "mbpbd", {"weight_future": 0.5}),
    ("mbpbd weight_future=2", "mbpbd", {"weight_future": 2.0}),
    ("mbpbd preview_steps=200", "mbpbd", {"preview_steps": 200}),
    ("mbpbd preview_steps=400", "mbpbd", {"preview_steps": 400}),
    ("mbpbd preview_samples=2", "mbpbd", {"preview_samples": 2}),
    ("mbpbd preview_samples=3", "mbpbd", {"preview_samples": 3}),
    ("mbpb null_space_damping=5", "mbpb", {"null_space_damping": 5.0}),
    ("mbpb null_space_damping=20", "mbpb", {"null_space_damping": 20.0}),
    ("mbpbd null_space_damping=20", "mbpbd", {"null_space_damping": 20.0}),
    ("mbpbd terminal_rest_weight=20", "mbpbd", {"terminal_rest_weight": 20.0}),
    ("mbpbd damping=3 terminal_rest_weight=20", "mbpbd",
     {"damping": 3.0, "terminal_rest_weight": 20.0}),
    ("mbpb terminal_rest_weight=10", "mbpb", {"terminal_rest_weight": 10.0}),
    ("mbpb null_space_damping=3 terminal_rest_weight=10", "mbpb",
     {"null_space_damping": 3.0, "terminal_rest_weight": 10.0}),
    ("mbpb null_space_damping=6 terminal_rest_weight=20", "mbpb",
     {"null_space_damping": 6.0, "terminal_rest_weight": 20.0}),
    ("mbpbr (weight_future=2, null_space_damping=6, terminal_rest_weight=20)", "mbpbr", {}),
    ("mbpbr null_space_damping=4", "mbpbr", {"null_space_damping": 4.0}),
    ("mbpbr null_space_damping=5", "mbpbr", {"null_space_damping": 5.0}),
    ("mbpbr null_space_damping=7", "mbpbr", {"null_space_damping": 7.0}),
    ("mbpbr null_space_damping=8", "mbpbr", {"null_space_damping": 8.0}),
    ("mbpbr terminal_rest_weight=10", "mbpbr", {"terminal_rest_weight": 10.0}),
    ("mbpbr terminal_rest_weight=50", "mbpbr", {"terminal_rest_weight": 50.0}),
    ("mbpbr terminal_rest_weight=100", "mbpbr", {"terminal_rest_weight": 100.0}),
    ("mbpbr weight_future=3", "mbpbr", {"weight_future": 3.0}),
    ("mbpbr weight_current=0.5", "mbpbr", {"weight_current": 0.5}),
    ("mbpbr damping=2", "mbpbr", {"damping": 2.0}),
    ("mbpbr preview_samples=2", "mbpbr", {"preview_samples": 2}),
    ("mbpbr preview_steps=80", "mbpbr", {"preview_steps": 80}),
    ("mbpbr preview_steps=120", "mbpbr", {"preview_steps": 120}),
)


def run(scenario: str, method: str, params: dict, hold: float) -> dict:
    problem = tm.load_scenario(scenario).problem()
    result = tm.simulate(problem, tm.make_method(method, **params), hold=hold)
    return goal(result, problem)


def optimum_integral(scenario: str) -> float:
    """The bounded, at-rest whole-motion optimum's integral of ||tau||^2 [N^2 m^2 s]."""
    from torquemin.optimal import solve_optimal

    result = solve_optimal(scenario, bounds=True, rest=True)
    if result.meta["ipopt_status"] != "Solve_Succeeded":
        raise SystemExit(f"the optimum of {scenario} did not converge: "
                         f"{result.meta['ipopt_status']}")
    return float(tm.metrics(result)["torque_norm_sq_integral"])


def main() -> None:
    optimum = {name: optimum_integral(name) for name in ("short", "long")}
    print(f"bounded at-rest optimum: short {optimum['short']:.2f}, "
          f"long {optimum['long']:.2f} N^2 m^2 s\n")
    header = ("| variant | short: over / final qd / after hold / err mm / step / int "
              "| long: over / final qd / after hold / err mm / step / int | goal | "
              "short int / opt | long int / opt |")
    print(header)
    print("|" + "---|" * 6)
    for label, method, params in VARIANTS:
        cells, ratios, ok = [], [], True
        for scenario in ("short", "long"):
            g0, g1 = run(scenario, method, params, 0.0), run(scenario, method, params, 0.5)
            ok = ok and g0["ok"] and g1["ok"]
            over = max(g0["steps_over_limit"], g1["steps_over_limit"])
            cells.append(f"{over} / {g0['final_joint_speed_norm']:.3f} / "
                         f"{g1['final_joint_speed_norm']:.3f} / "
                         f"{1e3 * g0['max_tracking_error']:.2f} / "
                         f"{g0['max_torque_step']:.3f} / "
                         f"{g0['torque_norm_sq_integral']:.0f}")
            ratios.append(g0["torque_norm_sq_integral"] / optimum[scenario])
        print(f"| {label} | {cells[0]} | {cells[1]} | {'yes' if ok else 'no'} | "
              f"{ratios[0]:.2f} | {ratios[1]:.2f} |", flush=True)


if __name__ == "__main__":
    main()
