"""Is a run bounded and stable at once? The goal of the bounded preview methods.

A run meets the goal when

* no torque is over its limit by more than :data:`torquemin.metrics.LIMIT_TOL` (1e-6 N m);
* it ends at rest: final ``||qd|| < FINAL_SPEED`` [rad/s];
* it tracks: max task error ``< TRACKING + TRACKING_TOL`` [m] (the tolerance lets a
  run that rides the edge of a ``TRACKING``-wide tube -- the whole-motion optimum in its
  2 mm tube, to IPOPT's constraint tolerance -- count as tracked);
* it does not chatter: away from the instants where the reference acceleration jumps
  (a bang-bang line's start, switch at ``T_f / 2`` and stop at ``T_f``), no joint's
  torque changes by more than ``CHATTER_STEP`` of its limit from one step to the next.

Why ``CHATTER_STEP = 0.05`` per step (of 1 ms in the report): a torque that follows the
state continuously changes per step by ``dtau/dt * Ts``; on the report's motions the
unbounded closed forms MTN, MTND and MBPD, whose torques are smooth functions of the
state and the reference, change by at most 2.5 % of a limit per step away from the
jumps, and bounds becoming active or inactive (corners, not jumps) keep ``mbpbd`` at
3.3 %. Chatter is an active-set or solver flip-flop: a jump of the order of the limit
itself (the reference's own switch makes bounded methods jump by 1.5 times the limit,
from one side of the box to the other; MBP jumps by 0.6 of a limit when its preview
passes the stop of ``long``). 5 % per step -- at least 20 steps to cross one limit --
lies between the two. ``benchmarks/bounded_variants.py`` prints the value for each run.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from torquemin.core.metrics import metrics, over_limit
from torquemin.core.problem import Problem
from torquemin.core.result import Result

FINAL_SPEED = 0.05  # [rad/s]
TRACKING = 2e-3  # [m]
TRACKING_TOL = 1e-9  # [m]
CHATTER_STEP = 0.05  # [fraction of the torque limit per step]
#: Steps on either side of a reference-acceleration jump left out of the chatter check.
JUMP_WINDOW_STEPS = 2


def reference_jumps(problem: Problem, duration: float) -> np.ndarray:
    """Sample indices ``k`` where the reference acceleration jumps between ``t_k`` and
    ``t_{k+1}``: a change larger than a tenth of its largest value (none for a smooth
    timing law such as the quintic line). ``duration`` [s] is the simulated time."""
    dt = problem.dt
    count = int(round(duration / dt)) + 2
    acc = np.array([problem.reference(k * dt)[2] for k in range(-1, count)])
    change = np.linalg.norm(np.diff(acc, axis=0), axis=1)
    scale = np.linalg.norm(acc, axis=1).max()
    return np.flatnonzero(change > 0.1 * scale) - 1  # index k of the step t_k -> t_k+1


def max_torque_step(result: Result, problem: Problem,
                    window: int = JUMP_WINDOW_STEPS) -> tuple[float, float]:
    """Largest ``|tau_i(t_{k+1}) - tau_i(t_k)| / limit_i`` over the steps farther than
    ``window`` steps from a reference jump, and the time ``t_k`` [s] where it happens."""
    tau = result.tau
    limit = np.maximum(np.abs(result.torque_upper), np.abs(result.torque_lower))
    step = (np.abs(np.diff(tau, axis=0)) / limit).max(axis=1)
    keep = np.ones(step.size, dtype=bool)
    for k in reference_jumps(problem, float(result.t[-1])):
        keep[max(k - window, 0):max(k + window + 1, 0)] = False
    if not keep.any():
        return 0.0, 0.0
    index = int(np.argmax(np.where(keep, step, -np.inf)))
    return float(step[index]), float(result.t[index])


def goal(result: Result, problem: Problem) -> dict[str, Any]:
    """The goal's numbers for one run and whether each holds (``*_ok``) and all hold
    (``ok``)."""
    step, at = max_torque_step(result, problem)
    values = metrics(result)
    speed = values["final_joint_speed_norm"]
    report = {
        "steps_over_limit": int(over_limit(result).any(axis=1).sum()),
        "final_joint_speed_norm": speed,
        "max_tracking_error": values["max_tracking_error"],
        "max_torque_step": step,
        "max_torque_step_time": at,
        "torque_norm_sq_integral": values["torque_norm_sq_integral"],
    }
    report["bounded_ok"] = report["steps_over_limit"] == 0
    report["rest_ok"] = speed < FINAL_SPEED
    report["tracking_ok"] = report["max_tracking_error"] < TRACKING + TRACKING_TOL
    report["chatter_ok"] = step <= CHATTER_STEP
    report["ok"] = (report["bounded_ok"] and report["rest_ok"] and report["tracking_ok"]
                    and report["chatter_ok"] and result.error is None)
    return report
