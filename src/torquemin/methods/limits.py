"""Joint position and velocity limits as linear bounds on the joint acceleration that
stay feasible in discrete time (Del Prete, "Joint position and velocity bounds in
discrete-time acceleration/torque control of robot manipulators", IEEE RA-L 3(1), 2018).

With the report's integration (eq. 9) over one step ``dt`` [s],
``qd+ = qd + dt a`` and ``q+ = q + dt qd + dt^2 a / 2``, the acceleration ``a``
[rad/s^2] of each joint is bounded by the tightest of

* the velocity box on the next velocity: ``-v <= qd + dt a <= v`` [rad/s];
* the position box on the next position: ``lo <= q+ <= hi`` [rad];
* the viability (braking) bound: from the next state the joint can still stop before
  its position limit with the deceleration ``A`` [rad/s^2]:
  ``qd+^2 <= 2 A (hi - q+)`` while moving up (and its mirror image). With
  ``q+ = q + dt (qd + qd+) / 2`` this is a quadratic in ``qd+`` whose root gives
  ``qd+ <= (-A dt + sqrt(A^2 dt^2 + 8 A (hi - q - dt qd / 2))) / 2``.

If the state is viable (``qd^2 <= 2 A (hi - q)`` while moving up), braking with
``a = -A`` keeps it exactly viable, so the viability bound never excludes ``-A``
(mirror: ``+A``); with ``|qd| <= v`` and ``A <= v / dt`` the velocity box never
excludes them either. The lower bound can still exceed the upper one from a state
that was not viable (a plant that did not realise the commanded acceleration, a start
at a limit); :func:`acceleration_bounds` then reports it and the caller relaxes these
rows (keeping the torque box hard).

:func:`limit_rows` gives the rows ``lower <= C qdd <= upper`` on the current
acceleration (only the joints with a finite bound); :func:`on_samples` places them
among the variables of a previewing QP, and :func:`previewed_velocity_rows` bounds the
previewed velocities ``v_j = qd + T (qdd_0 + ... + qdd_{j-1})`` of such a QP.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from torquemin.core.model import Robot, Snapshot, limits_of


@dataclass(frozen=True)
class LimitRows:
    """Rows ``lower <= C qdd <= upper`` on the (n,) current joint acceleration
    [rad/s^2]: ``C`` (r, n) selects the ``joints`` with a finite bound; ``feasible`` is
    False where some row has ``lower > upper`` (the limits cannot all hold this step)."""

    C: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    joints: np.ndarray
    feasible: bool

    @property
    def count(self) -> int:
        return int(self.joints.size)


def viability_upper(q: np.ndarray, qd: np.ndarray, upper: np.ndarray, dt: float,
                    deceleration: float | np.ndarray) -> np.ndarray:
    """The largest acceleration [rad/s^2] after which each joint can still stop below
    ``upper`` [rad] with ``deceleration`` [rad/s^2] (module docstring); ``inf`` where
    ``upper`` is infinite. Where the next position must already move back
    (``room = hi - q - dt qd / 2 < 0``) the bound is the one that brings ``qd+`` to the
    largest value with ``q+ <= hi``, ``2 room / dt``. The bound implies the one-step
    position box ``q+ <= hi`` (``qd+ <= 2 room / dt``)."""
    A = deceleration
    room = upper - q - 0.5 * dt * qd  # [rad]; inf where there is no limit
    # one of the two terms is zero: the braking root for room >= 0, else 2 room / dt
    vmax = (0.5 * (np.sqrt(A * A * dt * dt + 8.0 * A * np.maximum(room, 0.0)) - A * dt)
            + (2.0 / dt) * np.minimum(room, 0.0))  # [rad/s]
    return (vmax - qd) / dt


def acceleration_bounds(q: np.ndarray, qd: np.ndarray, dt: float,
                        position_lower: np.ndarray, position_upper: np.ndarray,
                        velocity_limits: np.ndarray, deceleration: float | np.ndarray | None,
                        ) -> tuple[np.ndarray, np.ndarray]:
    """``(a_lo, a_hi)`` [rad/s^2]: per joint the tightest of the velocity, position and
    viability bounds on the current acceleration (module docstring); infinite where a
    joint has no limit. ``a_lo > a_hi`` can occur only from a state that was not
    viable. Both sides in one pass: the lower limit is the upper one of the mirrored
    joint ``(-q, -qd, -lo)``. ``deceleration`` [rad/s^2]: one for all joints or one
    per joint; ``None``: no braking bound, the one-step position box ``q+ <= hi`` alone
    (``a <= 2 (hi - q - dt qd) / dt^2``)."""
    q, qd = np.asarray(q, float), np.asarray(qd, float)
    v = np.asarray(velocity_limits, float)
    both_q = np.concatenate([q, -q])
    both_qd = np.concatenate([qd, -qd])
    limit = np.concatenate([np.asarray(position_upper, float),
                            -np.asarray(position_lower, float)])
    if deceleration is None:
        position = 2.0 * (limit - both_q - dt * both_qd) / (dt * dt)
    else:
        A = np.broadcast_to(np.asarray(deceleration, float), q.shape)
        position = viability_upper(both_q, both_qd, limit, dt, np.concatenate([A, A]))
    # (no inf - inf can occur: q and qd are finite, so infinite limits give +-inf)
    bound = np.minimum((np.concatenate([v, v]) - both_qd) / dt, position)
    n = q.size
    return -bound[n:], bound[:n]


def limit_rows(snap: Snapshot, dt: float, position_lower: np.ndarray,
               position_upper: np.ndarray, velocity_limits: np.ndarray,
               deceleration: float | np.ndarray | None, velocity_fraction: float = 1.0,
               position_margin: float = 0.0) -> LimitRows:
    """The rows on the current acceleration at ``snap`` for one step ``dt`` [s]: the
    velocity box shrunk to ``velocity_fraction`` of the limits, the position box shrunk by
    ``position_margin`` [rad] on each side, the braking bound with ``deceleration``
    [rad/s^2] (``None``: none, :func:`acceleration_bounds`). Joints without any finite
    bound get no row."""
    n = snap.q.size
    lo = np.asarray(position_lower, float) + position_margin
    hi = np.asarray(position_upper, float) - position_margin
    narrow = lo > hi  # a box narrower than twice the margin: its middle
    if narrow.any():
        with np.errstate(invalid="ignore"):  # (inf - inf on the joints not narrow)
            mid = 0.5 * (np.asarray(position_lower, float)
                         + np.asarray(position_upper, float))
        lo, hi = np.where(narrow, mid, lo), np.where(narrow, mid, hi)
    v = velocity_fraction * np.asarray(velocity_limits, float)
    a_lo, a_hi = acceleration_bounds(snap.q, snap.qd, dt, lo, hi, v, deceleration)
    finite = np.isfinite(a_lo) | np.isfinite(a_hi)
    if finite.all():
        joints, C, lower, upper = _ALL[n], _EYE[n], a_lo, a_hi
    else:
        joints = np.flatnonzero(finite)
        C, lower, upper = np.eye(n)[joints], a_lo[joints], a_hi[joints]
    return LimitRows(C=C, lower=lower, upper=upper, joints=joints,
                     feasible=bool((lower <= upper).all()))


class _Cache(dict[int, np.ndarray]):
    """Read-only constant arrays per joint count (built once)."""

    def __init__(self, build: Callable[[int], np.ndarray]) -> None:
        super().__init__()
        self._build = build

    def __missing__(self, n: int) -> np.ndarray:
        value = self._build(n)
        value.setflags(write=False)
        self[n] = value
        return value


_EYE = _Cache(np.eye)
_ALL = _Cache(np.arange)


def robot_limit_rows(robot: Robot, snap: Snapshot, dt: float, deceleration: float,
                     velocity_fraction: float = 1.0,
                     position_margin: float = 0.0) -> LimitRows:
    """:func:`limit_rows` with ``robot``'s own limits (none: no rows)."""
    lower, upper, velocity = limits_of(robot)
    return limit_rows(snap, dt, lower, upper, velocity, deceleration, velocity_fraction,
                      position_margin)


def on_samples(rows: LimitRows, size: int) -> np.ndarray:
    """The rows' matrix among ``size`` variables whose first ``n`` are the current
    acceleration ``qdd_0`` (the layout of a previewing QP, ``z = (qdd_0, qdd_1, ...)``)."""
    C = np.zeros((rows.count, size))
    C[:, :rows.C.shape[1]] = rows.C
    return C


def previewed_velocity_rows(qd: np.ndarray, velocity_limits: np.ndarray, horizon: float,
                            samples: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The velocity box on the previewed velocities of a previewing QP with variables
    ``z = (qdd_0, ..., qdd_N)`` (``N = samples``): for ``j = 1 .. N``,
    ``-v - qd <= T (qdd_0 + ... + qdd_{j-1}) <= v - qd`` [rad/s] with ``T = horizon``
    [s]. Returns ``(C, lower, upper)`` for the joints with a finite limit (rows sample
    by sample)."""
    qd = np.asarray(qd, float)
    v = np.asarray(velocity_limits, float)
    n = qd.size
    joints = np.flatnonzero(np.isfinite(v))
    k = joints.size
    select = np.eye(n)[joints]
    C = np.zeros((k * samples, n * (samples + 1)))
    lower = np.empty(k * samples)
    upper = np.empty(k * samples)
    for j in range(1, samples + 1):
        rows = slice((j - 1) * k, j * k)
        for i in range(j):
            C[rows, i * n:(i + 1) * n] = horizon * select
        lower[rows] = -v[joints] - qd[joints]
        upper[rows] = v[joints] - qd[joints]
    return C, lower, upper


__all__ = ["LimitRows", "acceleration_bounds", "viability_upper", "limit_rows",
           "robot_limit_rows", "on_samples", "previewed_velocity_rows"]
