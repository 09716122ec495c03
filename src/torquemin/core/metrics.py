"""Numbers about a :class:`~torquemin.result.Result`."""

from __future__ import annotations

from typing import Any

import numpy as np

from torquemin.core.step import Status
from torquemin.core.result import Result

#: Torque above a limit by more than this counts as over the limit [N m].
LIMIT_TOL = 1e-6
#: A joint speed above its limit by more than this counts as over it [rad/s].
VELOCITY_TOL = 1e-6
#: A joint position beyond its limit by more than this counts as over it [rad].
POSITION_TOL = 1e-6

#: The metric keys, in table order, with units.
UNITS = {
    "peak_abs_torque": "N m",
    "over_limit_fraction": "",
    "max_torque_norm": "N m",
    "torque_norm_sq_integral": "N^2 m^2 s",
    "max_joint_speed_norm": "rad/s",
    "final_joint_speed_norm": "rad/s",
    "max_tracking_error": "m",
    "step_time_us_median": "us",
    "model_time_us_median": "us",
    "control_step_us_median": "us",
    "max_acceleration_mismatch": "rad/s^2",
    "peak_normalised_speed": "",
    "position_limit_margin": "rad",
    "steps_over_any_limit": "",
}


def over_limit(result: Result) -> np.ndarray:
    """(N, n) mask of torques outside their limits by more than ``LIMIT_TOL``."""
    return ((result.tau > result.torque_upper + LIMIT_TOL)
            | (result.tau < result.torque_lower - LIMIT_TOL))


def normalised_torque(result: Result) -> np.ndarray:
    """(N, n) torque over its limit on the same side, so 1 is at the limit."""
    tau = result.tau
    return np.where(tau >= 0, tau / result.torque_upper, tau / -result.torque_lower)


def _limits(result: Result) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The result's joint limits, infinite where it has none [rad, rad, rad/s]."""
    n = result.q.shape[1]
    def get(name: str, default: float) -> np.ndarray:
        value = getattr(result, name, None)
        return np.full(n, default) if value is None else np.asarray(value, float)
    return (get("position_lower", -np.inf), get("position_upper", np.inf),
            get("velocity_limits", np.inf))


def over_any_limit(result: Result) -> np.ndarray:
    """(N,) mask of steps with a torque, a joint speed or a joint position outside its
    limit (by more than ``LIMIT_TOL``, ``VELOCITY_TOL``, ``POSITION_TOL``)."""
    lower, upper, velocity = _limits(result)
    speed = np.abs(result.qd) > velocity + VELOCITY_TOL
    position = (result.q < lower - POSITION_TOL) | (result.q > upper + POSITION_TOL)
    return np.any(over_limit(result) | speed | position, axis=1)


def normalised_speed(result: Result) -> np.ndarray | None:
    """(N, k) ``|qd_i| / v_i`` of the k joints with a finite velocity limit, or
    ``None`` where there are none."""
    velocity = _limits(result)[2]
    finite = np.isfinite(velocity)
    if not finite.any():
        return None
    return np.abs(result.qd[:, finite]) / velocity[finite]


def position_limit_margin(result: Result) -> float | None:
    """The smallest distance of any joint to its position limit over the run [rad]
    (negative when a limit was crossed), or ``None`` where no joint has one."""
    lower, upper, _ = _limits(result)
    if not (np.isfinite(lower).any() or np.isfinite(upper).any()):
        return None
    return float(min((result.q - lower).min(), (upper - result.q).min()))


@np.errstate(over="ignore")  # a finite torque of 1e300 has an infinite norm: say inf, silently
def metrics(result: Result) -> dict[str, Any]:
    """The metrics of a run, JSON-ready (lists for per-joint values, SI units).

    peak_abs_torque : per joint, max |tau| [N m].
    over_limit_fraction : per joint, share of steps over the limit.
    max_torque_norm : max ||tau|| [N m].
    torque_norm_sq_integral : sum of ||tau||^2 dt [N^2 m^2 s].
    max_joint_speed_norm, final_joint_speed_norm : max and last ||qd|| [rad/s].
    max_tracking_error : max task-error norm [m].
    step_time_us_median : median wall time of a method step [us]; ``None`` for a result
        without per-step timing (``meta["step_times_measured"]`` false: the optimum).
        Where the method evaluated the model inside its own compiled call
        (``meta["model_in_step"]``, the planar arm's whole-step kernels) it is the
        whole control step.
    model_time_us_median : median wall time of the model snapshot of a step (M, S, g,
        J, h, x at the state) [us]; ``None`` where it was not measured separately.
    control_step_us_median : median wall time of the whole control step, snapshot plus
        method, over the same steps [us] (at least ``step_time_us_median``); ``None``
        where neither was measured.
    status_counts : steps per status label.
    max_task_slack : largest norm of a relaxed task row [m/s^2], or ``None`` for
        methods that never relax the task.
    plant : what advanced the state (``euler``: the model's own eq. 9; ``mujoco``).
    max_acceleration_mismatch : max over the steps of ``||qdd_realised - qdd||``, the
        realised against the commanded joint acceleration [rad/s^2]; ``None`` for the
        model's own integration.
    peak_normalised_speed : max over steps and joints of ``|qd_i| / v_i`` (1 at the
        velocity limit); ``None`` for a robot without velocity limits.
    position_limit_margin : the smallest distance to a position limit over the run
        [rad], negative when one was crossed; ``None`` for a robot without them.
    steps_over_any_limit : steps with a torque, velocity or position over its limit.
    """
    if result.steps == 0:
        raise ValueError("the result has no steps")
    tau = result.tau
    speed = np.linalg.norm(result.qd, axis=1)
    torque_norm = np.linalg.norm(tau, axis=1)
    counts = np.bincount(result.status.astype(int), minlength=len(Status))
    timed = result.meta.get("step_times_measured", True)
    model_ns = result.model_time_ns if timed else None
    if timed and model_ns is None and result.meta.get("model_in_step"):
        model_ns = np.zeros_like(result.step_time_ns)  # inside the step's own time
    return {
        "scenario": result.meta.get("scenario", "?"),
        "method": result.method,
        "steps": result.steps,
        "dt": result.dt,
        "peak_abs_torque": np.abs(tau).max(axis=0).tolist(),
        "torque_limits": result.torque_upper.tolist(),
        "over_limit_fraction": over_limit(result).mean(axis=0).tolist(),
        "peak_normalised_torque": float(np.abs(normalised_torque(result)).max()),
        "max_torque_norm": float(torque_norm.max()),
        "torque_norm_sq_integral": float(np.sum(torque_norm**2) * result.dt),
        "max_joint_speed_norm": float(speed.max()),
        "final_joint_speed_norm": float(speed[-1]),
        "max_tracking_error": float(result.tracking_error.max()),
        "step_time_us_median": (float(np.median(result.step_time_ns) / 1e3)
                                if timed else None),
        "model_time_us_median": (None if model_ns is None or result.meta.get("model_in_step")
                                 else float(np.median(model_ns) / 1e3)),
        "control_step_us_median": (None if model_ns is None else
                                   float(np.median(model_ns + result.step_time_ns) / 1e3)),
        "status_counts": {s.label: int(counts[s]) for s in Status if counts[s]},
        "max_task_slack": (None if result.task_slack is None else
                           float(np.linalg.norm(result.task_slack, axis=1).max())),
        "error": result.error,
        "plant": result.meta.get("plant", "euler"),
        "max_acceleration_mismatch": (
            None if result.qdd_realised is None
            else float(np.linalg.norm(result.qdd_realised - result.qdd, axis=1).max())),
        "peak_normalised_speed": (None if (speed_ratio := normalised_speed(result)) is None
                                  else float(speed_ratio.max())),
        "position_limit_margin": position_limit_margin(result),
        "steps_over_any_limit": int(over_any_limit(result).sum()),
    }
