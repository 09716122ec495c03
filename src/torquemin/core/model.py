"""The robot interface every method runs on.

A robot model is an immutable description (link parameters, limits, start state). At a
state ``(q, qd)`` it returns a :class:`Snapshot` with everything a method needs:

``tau = M qdd + S qd + g``, ``x = f(q)``, ``xd = J qd``, ``xdd = J qdd + h``.

Methods only see snapshots and :meth:`Robot.snapshot` (to evaluate the model at other
states, e.g. a previewed one); they never know which backend computed them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from torquemin.errors import UserInputError


@dataclass(frozen=True, slots=True)
class Snapshot:
    """The model evaluated at one state. SI units, radians.

    Attributes
    ----------
    q, qd : (n,) joint positions [rad] and velocities [rad/s].
    M : (n, n) joint-space inertia matrix [kg m^2].
    S : (n, n) Christoffel factorisation of the Coriolis/centrifugal terms,
        ``c = S qd`` [N m s/rad], with ``Mdot - 2 S`` skew-symmetric.
    g : (n,) gravity torque [N m].
    J : (m, n) task Jacobian.
    h : (m,) ``Jdot qd`` [m/s^2 for a position task].
    x : (m,) task value ``f(q)`` [m for a position task].
    """

    q: np.ndarray
    qd: np.ndarray
    M: np.ndarray
    S: np.ndarray
    g: np.ndarray
    J: np.ndarray
    h: np.ndarray
    x: np.ndarray

    @property
    def c(self) -> np.ndarray:
        """Coriolis and centrifugal torque ``S qd`` [N m]."""
        return self.S @ self.qd

    @property
    def n(self) -> np.ndarray:
        """Nonlinear torque ``n = c + g`` [N m] (the report's ``n(q, qd)``)."""
        return self.S @ self.qd + self.g

    @property
    def xd(self) -> np.ndarray:
        """Task velocity ``J qd``."""
        return self.J @ self.qd


@runtime_checkable
class Robot(Protocol):
    """What a robot backend provides. See :class:`torquemin.robots.PlanarArm`."""

    name: str
    n_joints: int
    task_dim: int
    torque_lower: np.ndarray  # (n,) [N m]
    torque_upper: np.ndarray  # (n,) [N m]
    q0: np.ndarray  # (n,) start configuration [rad]
    position_lower: np.ndarray  # (n,) [rad]; -inf where a joint has no position limit
    position_upper: np.ndarray  # (n,) [rad]; +inf where a joint has no position limit
    velocity_limits: np.ndarray  # (n,) symmetric |qd_i| <= v_i [rad/s]; inf: unlimited

    def snapshot(self, q: np.ndarray, qd: np.ndarray) -> Snapshot:
        """The model at ``(q, qd)``."""

    def task_value(self, q: np.ndarray) -> np.ndarray:
        """The task variable ``x = f(q)``."""

    def task_error(self, x_desired: np.ndarray, x: np.ndarray) -> np.ndarray:
        """The (m,) task error ``x_desired - x`` (a log map for orientations)."""

#: Step [rad, rad/s] of the central differences of :func:`dynamics_derivatives` for a
#: robot without its own derivatives.
DERIVATIVE_STEP = 1e-6


def dynamics_derivatives(robot: Robot, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(tau, dtau_dq, dtau_dqd)``: the inverse dynamics ``tau = M qdd + S qd + g`` [N m]
    at ``(q, qd, qdd)`` [rad, rad/s, rad/s^2] and its (n, n) derivatives in ``q`` [N
    m/rad] and ``qd`` [N m s/rad]: the robot's own ``inverse_dynamics_derivatives`` where
    it has one (the planar arm's closed form, Pinocchio's ``computeRNEADerivatives``),
    else central differences of its :meth:`~Robot.snapshot` (step
    :data:`DERIVATIVE_STEP`, 4 n snapshots)."""
    own = getattr(robot, "inverse_dynamics_derivatives", None)
    if own is not None:
        return own(q, qd, qdd)
    q, qd, qdd = (np.asarray(v, dtype=float) for v in (q, qd, qdd))

    def tau(qa: np.ndarray, qda: np.ndarray) -> np.ndarray:
        s = robot.snapshot(qa, qda)
        return s.M @ qdd + s.S @ qda + s.g

    n = q.size
    dq, dqd = np.empty((n, n)), np.empty((n, n))
    for c in range(n):
        e = np.zeros(n)
        e[c] = DERIVATIVE_STEP
        dq[:, c] = (tau(q + e, qd) - tau(q - e, qd)) / (2 * DERIVATIVE_STEP)
        dqd[:, c] = (tau(q, qd + e) - tau(q, qd - e)) / (2 * DERIVATIVE_STEP)
    return tau(q, qd), dq, dqd


def joint_limits(n: int, position_limits: ArrayLike | None = None,
                 velocity_limits: ArrayLike | None = None,
                 q0: np.ndarray | None = None, *, names: tuple[str, ...] = (),
                 position_field: str = "robot.position_limits_deg",
                 velocity_field: str = "robot.velocity_limits",
                 start_field: str = "robot.q0_deg",
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validated joint limits of an ``n``-joint robot: ``(position_lower,
    position_upper, velocity_limits)``, read-only (n,) arrays [rad], [rad], [rad/s].

    ``position_limits`` is (n, 2) ``[[lower, upper], ...]`` [rad] (``None``: none, so
    ``-inf, +inf``; an infinite entry leaves that side unlimited), ``velocity_limits``
    (n,) [rad/s] (``None``: none, ``inf``). Refuses (one line naming the field) a wrong
    length, a lower limit above its upper one, a velocity limit <= 0, and a start
    configuration ``q0`` [rad] outside its position limits.
    """
    def label(i: int) -> str:
        return f"joint {i + 1}" + (f" ({names[i]})" if i < len(names) else "")

    if position_limits is None:
        lower, upper = np.full(n, -np.inf), np.full(n, np.inf)
    else:
        box = np.array(position_limits, dtype=float)
        if box.ndim != 2 or box.shape != (n, 2):
            raise UserInputError(f"need {n} pairs [lower, upper], one per joint; got shape "
                                 f"{box.shape}", field=position_field)
        if np.any(np.isnan(box)):
            raise UserInputError("must be numbers (inf for no limit)", field=position_field)
        lower, upper = box[:, 0].copy(), box[:, 1].copy()
        bad = np.flatnonzero(~(lower < upper))
        if bad.size:
            i = bad[0]
            raise UserInputError(f"{label(i)} has its lower limit {lower[i]:g} at or above its "
                                 f"upper limit {upper[i]:g}", field=position_field)
    if velocity_limits is None:
        velocity = np.full(n, np.inf)
    else:
        velocity = np.array(velocity_limits, dtype=float).reshape(-1)
        if velocity.size != n:
            raise UserInputError(f"has {velocity.size} entries, need one per joint ({n})",
                                 field=velocity_field)
        bad = np.flatnonzero(~(velocity > 0))
        if bad.size:
            raise UserInputError(f"{label(bad[0])} has velocity limit {velocity[bad[0]]:g}; "
                                 "need > 0 [rad/s] (inf for no limit)", field=velocity_field)
    if q0 is not None:
        q0 = np.asarray(q0, dtype=float)
        bad = np.flatnonzero((q0 < lower) | (q0 > upper))
        if bad.size:
            i = bad[0]
            raise UserInputError(
                f"{label(i)} starts at {np.rad2deg(q0[i]):.3f} deg, outside its position "
                f"limits [{np.rad2deg(lower[i]):.3f}, {np.rad2deg(upper[i]):.3f}] deg",
                field=start_field)
    for a in (lower, upper, velocity):
        a.setflags(write=False)
    return lower, upper, velocity


def has_limits(robot: Robot) -> bool:
    """Whether ``robot`` has any finite position or velocity limit."""
    return any(bool(np.any(np.isfinite(a))) for a in limits_of(robot))


def limits_of(robot: Robot) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(position_lower, position_upper, velocity_limits)`` of any robot [rad, rad,
    rad/s]; a backend without the attributes has none (infinite)."""
    n = robot.n_joints
    return (np.asarray(getattr(robot, "position_lower", np.full(n, -np.inf)), float),
            np.asarray(getattr(robot, "position_upper", np.full(n, np.inf)), float),
            np.asarray(getattr(robot, "velocity_limits", np.full(n, np.inf)), float))


def check_redundant(n_joints: int, task_dim: int) -> None:
    """Refuse a task that leaves nothing to resolve (``m >= n``)."""
    if task_dim >= n_joints:
        raise UserInputError(
            f"a task of dimension {task_dim} on {n_joints} joints has no redundancy to "
            f"resolve; need task dimension < number of joints",
            field="robot",
        )
