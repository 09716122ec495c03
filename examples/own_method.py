"""Your own redundancy-resolution method in 30 lines: minimum joint-acceleration norm.

Subclass :class:`torquemin.Method`, give it frozen ``Params`` with defaults and a
``reference_step``; register it and every tool (``simulate``, the CLI's tables, sweeps)
can run it. Run: ``python examples/own_method.py``.
"""

from dataclasses import dataclass

import numpy as np

import torquemin as tm
from torquemin.methods.registry import METHODS


class MinAcceleration(tm.Method):
    """``min ||qdd||^2`` s.t. ``J qdd = xdd - h`` (the task with the report's PD)."""

    name = "minacc"
    description = "Minimum joint-acceleration norm (a kinematic baseline)"

    @dataclass(frozen=True)
    class Params:
        damping: float = 0.0  # [1/s]: joint-velocity damping in the null space

    def reference_step(self, problem, snap, t):
        b = problem.task_acceleration(snap, t) - snap.h  # [m/s^2]
        pinv = np.linalg.pinv(snap.J)
        null = np.eye(snap.q.size) - pinv @ snap.J
        qdd = pinv @ b - self.params.damping * (null @ snap.qd)  # [rad/s^2]
        return tm.Step(qdd=qdd, tau=snap.M @ qdd + snap.n)  # tau [N m]


METHODS[MinAcceleration.name] = MinAcceleration  # now tm.make_method("minacc") works

problem = tm.load_scenario("short").problem()
for name in ("mtn", "minacc"):
    values = tm.metrics(tm.simulate(problem, tm.make_method(name, **(
        {"damping": 5.0} if name == "minacc" else {}))))
    print(f"{name:7s} peak |tau|/limit = {values['peak_normalised_torque']:.2f}, "
          f"final ||qd|| = {values['final_joint_speed_norm']:.3f} rad/s, "
          f"max error = {values['max_tracking_error'] * 1e3:.2f} mm")
