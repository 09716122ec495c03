"""Pose trajectories: a straight position line with a constant orientation.

A pose task's value is 12 numbers, the frame's origin [m] and its rotation matrix row
by row; its velocity and acceleration are 6 numbers, linear then angular, in world axes
(see :mod:`torquemin.robots.pinocchio`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from torquemin.trajectories import Line


@dataclass(frozen=True)
class ConstantOrientationLine:
    """``position`` (a 3-D :class:`~torquemin.trajectories.Line`) with the orientation
    held at ``rotation`` (3, 3) throughout."""

    position: Line
    rotation: np.ndarray

    def __post_init__(self) -> None:
        R = np.array(self.rotation, dtype=float).reshape(3, 3)
        R.setflags(write=False)
        object.__setattr__(self, "rotation", R)

    @property
    def duration(self) -> float:
        """Length of the motion [s]."""
        return self.position.duration

    @property
    def start(self) -> np.ndarray:
        """(12,) start pose: origin [m], then the rotation row by row."""
        return np.concatenate([self.position.start, self.rotation.reshape(-1)])

    @property
    def end(self) -> np.ndarray:
        """(12,) end pose."""
        return np.concatenate([self.position.end, self.rotation.reshape(-1)])

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x_d, xd_d, xdd_d)`` at ``t`` [s]: the (12,) pose, and the (6,) velocity
        [m/s, rad/s] and acceleration [m/s^2, rad/s^2] (angular parts zero)."""
        p, v, a = self.position.sample(t)
        zero = np.zeros(3)
        return (np.concatenate([p, self.rotation.reshape(-1)]), np.concatenate([v, zero]),
                np.concatenate([a, zero]))

    def path_points(self, count: int = 201) -> np.ndarray:
        """(count, 3) positions along the line [m]."""
        return self.position.path_points(count)
