"""Position limits that bind: the report's motions with a position box ``INSET`` rad
inside the range the free ``mpc`` run sweeps (on each side the start leaves room for),
run with ``mpc`` and a 0.5 s hold. Prints how far each run went past the box (negative:
it stayed inside, by at least that much), on how many steps, the final joint speed and
the largest task error (the task gives way to the limits). The table in
docs/real-robots.md ("Position limits that bind") is this script's output.

Run: ``python examples/binding_position_limits.py [MOTION ...] [INSET ...]`` (default
``short long`` and 0.005 0.01 0.02 0.04; 5 s to 3.5 min a case: the relaxed QPs of
``long`` at 0.02, with the limits ahead soft, are the slow ones).
"""

import dataclasses
import sys

import numpy as np

import torquemin as tm

motions = [a for a in sys.argv[1:] if not a[0].isdigit()] or ["short", "long"]
insets = [float(a) for a in sys.argv[1:] if a[0].isdigit()] or [0.005, 0.01, 0.02, 0.04]
for name in motions:
    problem = tm.load_scenario(name).problem()
    free = tm.simulate(problem, tm.make_method("mpc")).q  # (steps, n) [rad]
    low, high = free.min(axis=0), free.max(axis=0)
    q0 = np.asarray(problem.robot.q0, float)
    for inset in insets:
        box = np.column_stack([np.where(q0 - low > 2 * inset, low + inset, low - 0.01),
                               np.where(high - q0 > 2 * inset, high - inset, high + 0.01)])
        robot = dataclasses.replace(problem.robot, position_limits=box)
        limited = dataclasses.replace(problem, robot=robot)
        result = tm.simulate(limited, tm.make_method("mpc"), hold=0.5)
        past = np.maximum(box[:, 0] - result.q, result.q - box[:, 1]).max(axis=1)  # [rad]
        values = tm.metrics(result)
        print(f"{name:5s} inset {inset:5.3f} rad: past the box {past.max() * 1e3:7.2f} mrad "
              f"on {int((past > 0).sum()):4d} steps, final ||qd|| "
              f"{values['final_joint_speed_norm']:.4f} rad/s, task error "
              f"{values['max_tracking_error'] * 1e3:5.1f} mm, "
              f"peak |tau|/limit {values['peak_normalised_torque']:.3f}", flush=True)
