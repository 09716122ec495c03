"""The joint position and velocity limits in an ``mpc`` step's QP
(:mod:`torquemin.methods.mpc`): the next step's rows with the braking (viability) bound,
the knots' rows ahead."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from torquemin.core.model import Snapshot, limits_of
from torquemin.methods.limits import limit_rows, on_samples
from torquemin.methods.mpc.horizon import HorizonQP, appended, condensed_maps, per_joint


def braking_capacity(snap: Snapshot, robot: Any) -> np.ndarray:
    """``(n,)`` [rad/s^2]: per joint the largest deceleration the torque box allows it at
    ``snap`` whatever the other joints do, ``sum_j |M^-1_ij| r_j - |(M^-1 (n - c))_i|``
    (``c`` the box's centre, ``r`` its half-width [N m]), at least 1e-6."""
    lower = np.asarray(robot.torque_lower, float)
    upper = np.asarray(robot.torque_upper, float)
    Minv = np.linalg.inv(snap.M)
    reach = np.abs(Minv) @ (0.5 * (upper - lower))
    bias = np.abs(Minv @ (snap.n - 0.5 * (upper + lower)))
    return np.maximum(reach - bias, 1e-6)


#: :func:`ahead_limit_rows`' signature (a horizon's own may be passed; the compiled
#: path builds these rows inside ``mpc_complete`` instead).
AheadRows = Callable[..., tuple[np.ndarray, np.ndarray, np.ndarray]]


def ahead_limit_rows(times: np.ndarray, q: np.ndarray, qd: np.ndarray, lower: np.ndarray,
                     upper: np.ndarray, velocity: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(L, lo, hi)``: the joint limits at the knots 2..K as rows ``lo <= L a <= hi``
    on the accelerations, from the state ``(q, qd)`` [rad, rad/s] at ``times[0]``:
    first ``|qd_j| <= velocity`` [rad/s] (``qd_j = qd + Bv[j] a``), then ``lower <= q_j
    <= upper`` [rad] (``q_j = q + qd (tau_j - t) + Bp[j] a``), knot by knot, for the
    joints with a finite limit (:func:`with_joint_limits`)."""
    n = q.size
    Bv, Bp = condensed_maps(times)
    elapsed = (times - times[0])[2:]
    blocks, lows, highs = [], [], []
    for finite, B, low, high, start in (
            (np.isfinite(velocity), Bv, -velocity, velocity, np.tile(qd, elapsed.size)),
            (np.isfinite(lower) | np.isfinite(upper), Bp, lower, upper,
             (q + np.outer(elapsed, qd)).ravel())):
        keep = np.tile(finite, elapsed.size)
        blocks.append(per_joint(B[2:], n)[keep])
        lows.append((np.tile(low, elapsed.size) - start)[keep])
        highs.append((np.tile(high, elapsed.size) - start)[keep])
    return np.vstack(blocks), np.concatenate(lows), np.concatenate(highs)


def with_joint_limits(hqp: HorizonQP, snap: Snapshot, robot: Any, dt: float,
                      velocity_fraction: float = 1.0, position_margin: float = 0.0,
                      braking: float = 1.0, rows: AheadRows | None = None) -> HorizonQP:
    """``hqp`` with the robot's joint limits as its last rows (before the trust
    region's), for the joints with a finite limit: at knot 1, the next control step
    ``dt`` [s] after ``snap``, the rows of :func:`torquemin.methods.limits.limit_rows`
    on the current acceleration ``a_0``: the discrete-time velocity box (of
    ``velocity_fraction`` of the limits), the position box shrunk by ``position_margin``
    [rad] and the braking (viability) bound with each joint's deceleration ``braking``
    times :func:`braking_capacity` [rad/s^2]; at the knots
    2..K ``|qd_j| <= velocity_fraction v`` [rad/s] and ``lo + margin <= q_j <= hi -
    margin`` [rad], ``qd_j = qd_k + Bv[j] a`` and ``q_j = q_k + qd_k (tau_j - t) + Bp[j]
    a`` (exact for constant accelerations: :func:`ahead_limit_rows`, or ``rows``, a
    function of its arguments that gives the same, the compiled path's).

    The braking bound is needed although the plan stops inside the limits by the end:
    the knots only see the plan's positions at the knots, and each step the plan put off
    the braking to a later interval. On ``short`` with a position box 0.02 rad inside
    the free run's range (a motion the optimum calls infeasible), joint 2 came to 1e-5
    rad of its bound at 0.014 rad/s, where no torque in the box could stop it within the
    next step; the QP with the limits was then infeasible on every later step and the
    arm crossed the box by 11 mrad. Where the state is not viable any more (``a_lo >
    a_hi``: a plant that did not do what was commanded, a start at a limit) the knot-1
    rows of that joint keep their one-step boxes only."""
    assert hqp.trust_rows == 0, "the joint limits go before the trust region"
    lo, hi, v = limits_of(robot)
    if not (np.isfinite(v).any() or np.isfinite(lo).any() or np.isfinite(hi).any()):
        return hqp  # none (the planar arms by default): nothing to build, every step
    size = hqp.H.shape[0]
    A = braking * braking_capacity(snap, robot)
    first = limit_rows(snap, dt, lo, hi, v, A, velocity_fraction, position_margin)
    # a joint no longer viable with A (its A fell along the motion) brakes with A, not
    # with more than it has: the row stays one the box can meet
    A = A[first.joints]
    a_lo, a_hi = np.minimum(first.lower, A), np.maximum(first.upper, -A)
    box = limit_rows(snap, dt, lo, hi, v, None, velocity_fraction, position_margin)
    box_lo, box_hi = box.lower, box.upper
    bad = a_lo > a_hi
    if bad.any():  # the one-step boxes alone, without the braking bound
        a_lo, a_hi = np.where(bad, box_lo, a_lo), np.where(bad, box_hi, a_hi)
    ahead, ahead_lo, ahead_hi = (ahead_limit_rows if rows is None else rows)(
        hqp.times, snap.q, snap.qd, lo + position_margin, hi - position_margin,
        velocity_fraction * v)
    L = np.vstack([on_samples(first, size), ahead])
    return appended(hqp, L, np.concatenate([a_lo, ahead_lo]),
                    np.concatenate([a_hi, ahead_hi]), limit_rows=L.shape[0],
                    first_limit_rows=first.count, first_box=(box_lo, box_hi))
