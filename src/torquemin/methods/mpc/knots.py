"""The knots of an ``mpc`` step's horizon (:mod:`torquemin.methods.mpc`): the sliding
grid from the current step to past the end of the motion, the reference's breakpoints
where fixed knots sit, and whether the motion is over."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from torquemin.core.problem import Problem

#: Growth of the sliding knot spacing from ``first_spacing`` to ``knot_spacing``.
KNOT_GROWTH = 2.0
#: Tolerance on knot times [s].
TIME_EPS = 1e-9


def sliding_offsets(span: float, first_spacing: float, spacing: float,
                    min_count: int, far_spacing: float | None = None,
                    near_span: float = math.inf) -> np.ndarray:
    """Offsets [s] of the sliding knots after ``tau_1``: spacings ``first_spacing``,
    doubling (``KNOT_GROWTH``) up to ``spacing``, then ``spacing`` up to ``near_span``
    [s] after ``tau_1``, then doubling again up to ``far_spacing`` (default
    ``spacing``), until past ``span`` [s], at least ``min_count`` of them."""
    far = spacing if far_spacing is None else max(far_spacing, spacing)
    steps: list[float] = []
    total, step = 0.0, min(first_spacing, spacing)
    while total < span - TIME_EPS or len(steps) < min_count:
        steps.append(step)
        total += step
        step = min(step * KNOT_GROWTH, spacing if total < near_span - TIME_EPS else far)
    return np.cumsum(steps)


def knot_times(t: float, dt: float, duration: float, spacing: float, rest_knots: int,
               min_intervals: int, breakpoints: Sequence[float] = (),
               first_spacing: float | None = None, far_spacing: float | None = None,
               near_span: float = math.inf) -> np.ndarray:
    """The knots ``(tau_0 = t, tau_1 = t + dt, sliding...)`` [s] of the step at ``t``
    (package docstring; sliding knots at :func:`sliding_offsets` after ``tau_1``), with
    fixed knots at the reference's ``breakpoints`` [s], at the end of the motion
    ``duration`` and ``rest_knots`` spacings after it (``tau_1 + rest_knots spacing``
    once the motion is over); a sliding knot within ``dt / 2`` of a fixed one gives way
    to it; at least ``min_intervals`` intervals in all."""
    first = t + dt
    end = max(duration, first) + rest_knots * spacing
    sliding = first + sliding_offsets(end - first, first_spacing or spacing, spacing,
                                      min_intervals - 1, far_spacing, near_span)
    sliding = sliding[sliding <= end + TIME_EPS] if sliding.size >= min_intervals else sliding
    fixed = np.array([b for b in (*breakpoints, duration, duration + rest_knots * spacing)
                      if b > first + 0.5 * dt])
    if fixed.size:
        near = np.abs(sliding[:, None] - fixed[None, :]).min(axis=1) < 0.5 * dt
        sliding = sliding[~near]
    grid = np.union1d(sliding, fixed)
    return np.concatenate([[t, first], grid])


def reference_breakpoints(problem: Problem) -> tuple[float, ...]:
    """Times [s] inside the motion where the reference acceleration jumps (a bang-bang
    line's switch), found on the control grid as in
    :func:`torquemin.core.stability.reference_jumps` (a change larger than a tenth of the
    largest acceleration) and refined by bisection to ``TIME_EPS``. Knots there keep
    the plan's piecewise-constant accelerations from cutting the reference's corner."""
    dt, duration = problem.dt, problem.trajectory.duration
    times = np.arange(0.0, duration + dt, dt)
    acc = np.array([problem.reference(tk)[2] for tk in times])
    change = np.linalg.norm(np.diff(acc, axis=0), axis=1)
    scale = float(np.linalg.norm(acc, axis=1).max())
    out = []
    for k in np.flatnonzero(change > 0.1 * scale):
        lo, hi = times[k], times[k + 1]
        left = acc[k]
        while hi - lo > TIME_EPS:
            mid = 0.5 * (lo + hi)
            if np.linalg.norm(problem.reference(mid)[2] - left) > 0.5 * change[k]:
                hi = mid
            else:
                lo = mid
        if TIME_EPS < hi < duration - TIME_EPS:
            out.append(float(hi))
    return tuple(out)


def motion_over(problem: Problem, t: float) -> bool:
    """Whether the step at ``t`` [s] is at or past the end of the motion (a hold): the
    posture term is dropped (:func:`horizon_qp`) and a lost task gives way to rest
    (:func:`solve_horizon`'s ``held``)."""
    return t >= problem.trajectory.duration - TIME_EPS
