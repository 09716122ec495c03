"""What stays constant during one simulation: robot, desired motion, step and gains."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from torquemin.core.model import Robot, Snapshot
from torquemin.core.trajectories import Line


@dataclass(frozen=True)
class Problem:
    """A redundancy-resolution problem: a robot following a task trajectory.

    Parameters
    ----------
    robot : the robot model (any backend of :class:`torquemin.robots.Robot`).
    trajectory : the desired task motion.
    dt : control and integration step ``Ts`` [s].
    kp, kd : (m, m) task feedback gains [1/s^2], [1/s].
    """

    robot: Robot
    trajectory: Line
    dt: float
    kp: np.ndarray
    kd: np.ndarray

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x_d, xd_d, xdd_d)`` at time ``t`` [s]."""
        return self.trajectory.sample(t)

    def task_acceleration(self, snap: Snapshot, t: float) -> np.ndarray:
        """Commanded task acceleration with PD feedback (spec, "Task feedback"):
        ``xdd_d + K_D (xd_d - J qd) + K_P (x_d - f(q))``."""
        x_d, xd_d, xdd_d = self.trajectory.sample(t)
        return (xdd_d + self.kd @ (xd_d - snap.J @ snap.qd)
                + self.kp @ self.robot.task_error(x_d, snap.x))
