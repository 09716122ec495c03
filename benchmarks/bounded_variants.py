"""What it takes to be bounded and stable at once: the variants of mbpb/mbpbd tried,
on both report scenarios, with and without a 0.5 s hold at the end.

Prints the README's table (markdown): per scenario the steps over a limit, the final
||qd|| at T_f and after the hold [rad/s], the max tracking error [mm], the largest
step-to-step torque change away from the reference's jumps [share of the limit], the
integral of ||tau||^2 [N^2 m^2 s], and whether the goal (torquemin.stability) holds on
all four runs. The last column is long's integral over MBP's (the unbounded preview,
which ends long whipping): the yardstick until the whole-motion optimum lands.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bounded_variants.py      (about a minute)
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import torquemin as tm  # noqa: E402
from torquemin.stability import goal  # noqa: E402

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
)


def run(scenario: str, method: str, params: dict, hold: float) -> dict:
    problem = tm.load_scenario(scenario).problem()
    result = tm.simulate(problem, tm.make_method(method, **params), hold=hold)
    return goal(result, problem)


def main() -> None:
    header = ("| variant | short: over / final qd / after hold / err mm / step / int "
              "| long: over / final qd / after hold / err mm / step / int | goal | "
              "long int / mbp |")
    print(header)
    print("|" + "---|" * 5)
    mbp_long = None
    for label, method, params in VARIANTS:
        cells, ok = [], True
        for scenario in ("short", "long"):
            g0, g1 = run(scenario, method, params, 0.0), run(scenario, method, params, 0.5)
            ok = ok and g0["ok"] and g1["ok"]
            over = max(g0["steps_over_limit"], g1["steps_over_limit"])
            cells.append(f"{over} / {g0['final_joint_speed_norm']:.3f} / "
                         f"{g1['final_joint_speed_norm']:.3f} / "
                         f"{1e3 * g0['max_tracking_error']:.2f} / "
                         f"{g0['max_torque_step']:.3f} / "
                         f"{g0['torque_norm_sq_integral']:.0f}")
            if scenario == "long":
                integral = g0["torque_norm_sq_integral"]
        mbp_long = mbp_long or integral
        print(f"| {label} | {cells[0]} | {cells[1]} | {'yes' if ok else 'no'} | "
              f"{integral / mbp_long:.2f} |", flush=True)


if __name__ == "__main__":
    main()
