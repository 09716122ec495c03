"""Desired task motions ``x_d(t), xd_d(t), xdd_d(t)``.

Every trajectory is a rest-to-rest straight line ``x_d(t) = x_start + d s(t)`` with a
scalar timing law ``s`` going from 0 to 1 over ``[0, duration]``; before 0 it is at the
start, after ``duration`` at the end, both at rest (the preview of MBP looks past the
end of the motion).

A pose task (:class:`ConstantOrientationLine`) holds a constant orientation along a
position line: its value is 12 numbers, the frame's origin [m] and its rotation matrix
row by row; its velocity and acceleration are 6 numbers, linear then angular, in world
axes (see :mod:`torquemin.robots.pinocchio`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from torquemin.errors import UserInputError


@dataclass(frozen=True)
class Line:
    """A rest-to-rest straight line from ``start`` by ``displacement`` [m].

    Subclasses define the timing law ``s(tau), s'(tau), s''(tau)`` on the normalised
    time ``tau = t / duration`` in ``[0, 1]``.
    """

    start: np.ndarray
    displacement: np.ndarray
    duration: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", np.asarray(self.start, float))
        object.__setattr__(self, "displacement", np.asarray(self.displacement, float))
        if self.start.shape != self.displacement.shape:
            raise UserInputError(
                f"has {self.displacement.size} components, the task has {self.start.size}",
                field="trajectory.displacement",
            )
        if not (self.duration > 0 and math.isfinite(self.duration)):
            raise UserInputError("the motion's duration must be > 0 [s]", field="trajectory")

    def timing(self, tau: float) -> tuple[float, float, float]:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def end(self) -> np.ndarray:
        return self.start + self.displacement

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x_d, xd_d, xdd_d)`` at time ``t`` [s]: position [m], velocity [m/s],
        acceleration [m/s^2]. At rest before 0 and after the duration; ``t = 0``
        already accelerates (spec, "The report's experiment")."""
        T = self.duration
        if t < 0.0:
            return self.start.copy(), np.zeros_like(self.start), np.zeros_like(self.start)
        if t >= T:
            return self.end.copy(), np.zeros_like(self.start), np.zeros_like(self.start)
        s, ds, dds = self.timing(t / T)
        d = self.displacement
        return self.start + d * s, d * (ds / T), d * (dds / (T * T))

    def positions(self, times: np.ndarray) -> np.ndarray:
        """(k, m) the positions ``x_d`` [m] of :meth:`sample` at each of ``times`` [s]
        (the same arithmetic, without the velocities and accelerations)."""
        T = self.duration
        # s = 0 before the start and 1 after the end: start + d * 0 and start + d * 1
        # are start and end to the bit
        s = np.array([0.0 if t < 0.0 else 1.0 if t >= T else self.timing(t / T)[0]
                      for t in times])
        return self.start + s[:, None] * self.displacement

    def path_points(self, count: int = 201) -> np.ndarray:
        """(count, m) points along the line (for workspace checks and plots) [m]."""
        s = np.linspace(0.0, 1.0, count)[:, None]
        return self.start + s * self.displacement


@dataclass(frozen=True)
class BangBangLine(Line):
    """Bang-bang acceleration (the report's profile): ``+a`` for the first half of the
    motion, ``-a`` for the second; ``duration = 2 sqrt(L / a)`` for a displacement
    ``L`` and an acceleration ``a`` along each axis.

    Build it with :meth:`from_acceleration`.
    """

    def timing(self, tau: float) -> tuple[float, float, float]:
        # squares as products: Python's float ** calls pow(), numpy's and numba's
        # multiply, and pow() differs from the product in the last bit now and then
        # (the kernels time this line themselves and must give the same bits)
        if tau <= 0.5:
            return 2 * (tau * tau), 4 * tau, 4.0
        r = 1.0 - tau
        return 1 - 2 * (r * r), 4 * r, -4.0

    @classmethod
    def from_acceleration(cls, start: ArrayLike, displacement: ArrayLike,
                          acceleration: ArrayLike) -> "BangBangLine":
        """Line by ``displacement`` [m per axis] with ``acceleration`` [m/s^2 per axis,
        or one number for every moving axis]. A straight line needs the accelerations
        proportional to the displacements, so every moving axis gives the same
        ``2 sqrt(L_i / a_i)``."""
        d = np.asarray(displacement, float)
        a = np.broadcast_to(np.asarray(acceleration, float), d.shape)
        if not np.all(np.isfinite(a)) or np.any(a <= 0):
            raise UserInputError("accelerations must be > 0 [m/s^2]", field="trajectory.acceleration")
        moving = np.abs(d) > 0
        if not moving.any():
            raise UserInputError("the displacement is zero; nothing to move",
                                 field="trajectory.displacement")
        durations = 2 * np.sqrt(np.abs(d[moving]) / a[moving])
        if np.ptp(durations) > 1e-9 * durations.max():
            raise UserInputError(
                "per-axis durations 2 sqrt(L/a) differ "
                f"({', '.join(f'{x:.4f}' for x in durations)} s); a straight line needs the "
                "accelerations proportional to the displacements",
                field="trajectory.acceleration",
            )
        return cls(start=np.asarray(start, float), displacement=d, duration=float(durations[0]))


@dataclass(frozen=True)
class QuinticLine(Line):
    """Minimum-jerk timing ``s = 10 tau^3 - 15 tau^4 + 6 tau^5`` over ``duration`` [s]."""

    def timing(self, tau: float) -> tuple[float, float, float]:
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
        ds = 30 * tau**2 * (1 - tau) ** 2
        dds = 60 * tau * (1 - tau) * (1 - 2 * tau)
        return s, ds, dds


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

    def positions(self, times: np.ndarray) -> np.ndarray:
        """(k, 12) the poses ``x_d`` of :meth:`sample` at each of ``times`` [s]."""
        p = self.position.positions(times)
        return np.hstack([p, np.tile(self.rotation.reshape(-1), (p.shape[0], 1))])

    def path_points(self, count: int = 201) -> np.ndarray:
        """(count, 3) positions along the line [m]."""
        return self.position.path_points(count)


def is_plain_line(trajectory: Any) -> bool:
    """Whether ``trajectory`` is a straight :class:`Line` whose ``sample`` is the base
    one (the kernels' reference arithmetic, and :meth:`Line.positions`')."""
    return isinstance(trajectory, Line) and type(trajectory).sample is Line.sample


def desired_positions(trajectory: Any, times: np.ndarray) -> np.ndarray:
    """(k, size) the desired task values ``x_d`` of ``trajectory.sample`` at each of
    ``times`` [s] in one call (a simulation's whole reference before its loop): through
    :meth:`Line.positions` (the same arithmetic, bit for bit) where ``sample`` is this
    module's own, else ``sample(t)[0]`` time by time (a user's trajectory class)."""
    line = trajectory
    if isinstance(trajectory, ConstantOrientationLine):
        own = type(trajectory).sample is ConstantOrientationLine.sample
        line = trajectory.position if own else None
    if is_plain_line(line):
        return trajectory.positions(np.asarray(times, dtype=float))
    return np.array([trajectory.sample(float(t))[0] for t in times])
