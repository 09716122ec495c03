"""MPC: a receding-horizon QP over the rest of the motion, the torque box hard at every
knot, the task a tube, rest past the end (issue "a method that solves it").

Every control step at ``t`` [s] solves one QP (real-time iteration) over the rest of the
motion, on a coarse grid of knots ``tau_0 = t < tau_1 = t + Ts < tau_2 < ... < tau_K``
(:func:`knot_times`): the first interval is the control step ``Ts``, then knots every
``knot_spacing`` after it, sliding with ``t``, so that the current step always sees the
same grid around it and its torque changes continuously from step to step (a grid fixed
in time was tried first: each time a knot left the horizon the current torque jumped,
by up to 0.9 of a limit per step on ``short``). Fixed knots sit where the reference's
acceleration jumps (:func:`reference_breakpoints`, a bang-bang line's switch), at the end
of the motion ``T_f`` and ``rest_knots`` spacings after it; a sliding knot within half a
control step of a fixed one gives way to it. Once the motion is over the horizon keeps
``rest_knots`` spacings, and always at least ``min_intervals`` intervals. Beyond
``near_span`` [s] after ``tau_1`` the spacing doubles again up to ``far_spacing``: the
plan far ahead is planned again many times before it is reached, and the QP's cost
grows with the cube of its knots. On ``long`` (1.8 s) the first step's horizon has 31
knots instead of 78 and a step takes 0.6 ms instead of 4.8; on the vertical arm's study
(200 motions, 197 feasible ones) the goal was met on 196 at either spacing, at a median
1.163 instead of 1.146 times the optimum's integral, and ``mpc``'s share of the
study's time fell from 405 s to 144 s (``far_spacing = knot_spacing``: no far knots).

The variables are the joint accelerations ``a_i`` [rad/s^2], constant over interval
``i`` (length ``D_i``). With them the knot states are linear (condensed, exact for
constant accelerations, so also the report's eq. 9 for the first interval)::

    qd_j = qd_k + sum_{i<j} D_i a_i,
    q_j  = q_k + qd_k (tau_j - t) + sum_{i<j} D_i (tau_j - tau_i - D_i / 2) a_i.

The model is linearised about the previous step's solution shifted to the new knots
(its accelerations averaged over each new interval, rolled out from the measured state),
``(qbar_j, qdbar_j, abar_j)``:

* torque of interval ``i``, the inverse dynamics ``tau = M(q) a + S(q, qd) qd + g(q)``
  to first order in all three arguments (Gauss-Newton; :func:`~torquemin.core.model.
  dynamics_derivatives`, Pinocchio's ``computeRNEADerivatives`` on a URDF robot)::

      tau_i = tau(qbar_i, qdbar_i, abar_i) + M(qbar_i) (a_i - abar_i)
              + dtau/dqd_i (qd_i - qdbar_i) + dtau/dq_i (q_i - qbar_i)    [N m],

  the first one exact, ``tau_0 = M_k a_0 + n_k``. Until 2026-12-21 the model was frozen
  at the linearisation point (``M(qbar_i) a_i + S(qbar_i, qdbar_i) qd_i + g(qbar_i)``):
  the QP then did not see how the posture changes gravity and inertia, and its fixed
  point was not the horizon's optimum. Started from the whole-motion optimum itself, the
  Panda's run (1 mm tube) went back to 710 N^2 m^2 s against the optimum's 468; with the
  derivatives it costs 573 (and 498 from the optimum: what is left is the self-motion
  the cold start finds), the xArm7's 202 instead of 540 (optimum 197.5). Once the motion
  is over the posture term is dropped (``dtau/dq = 0`` at a step at or past the end):
  with it the plan crept along the self-motion through the hold, towards less gravity
  inside the tube (the xArm7 at 0.012 rad/s after 0.5 s), since rest is asked only at
  the knots after the next one;
* task at knot ``j``: ``f(q_j) ~ f(qbar_j) + J(qbar_j) (q_j - qbar_j)``.

The QP::

    min   sum_i D_i (||tau_i||^2 + eps ||a_i||^2 + rho ||a_i - abar_i||^2)   [N^2 m^2 s]
    s.t.  tau- <= tau_i <= tau+                 every interval i (hard)
          f(q_j) - x_d(tau_j) inside the tube   every knot j >= 1 (linearised)
          qd_j = 0                              every knot j >= 2 at or past T_f

``eps`` (:func:`regularised`) is ``acceleration_weight`` times the mean curvature of the
torque cost, so it is dimensionless and small: it only decides for joints whose torque
costs nearly nothing. Without it, the xArm7's last joint (1.4e-4 kg m^2 about its axis,
the end effector within a millimetre of it) chattered at +-500 rad/s^2 along the whole
line, and on MuJoCo it was still spinning at 3.0 rad/s after the 0.5 s hold: at each
step the plan stopped it in the next interval (596 rad/s^2) and left the current one
nearly free (0.08 rad/s^2), with the joint's velocity row at 0.95 of its limit and one
tube row active; its torque costs next to nothing, so nothing else decided where.
A cold start's relaxed QPs (the slacks' weights make them the stiffest) take ``eps``
at least :data:`COLD_RELAXED_WEIGHT` times that curvature: at 1e-4 DAQP often ran them
into its iteration cap (a few still reach it: docs/studies.md).

The proximal term ``sum_i D_i rho ||a_i - abar_i||^2`` (``rho`` is ``proximal_weight``
times the same curvature) is zero at a fixed point, so it does not move the plan the
iteration converges to; it damps the one QP step per control step (on warm steps only:
a cold start's iterations run undamped to their plan, :func:`proximal_weight`). With the
derivatives and without it, the xArm7's joints reversed their acceleration change (by
more than 0.01 rad/s^2) on 15-43 % of the 1,500 steps (a period-2 oscillation of the
real-time iteration; the Panda's wrist by 3 rad/s^2 every other step), and two runs
that differed by rounding drifted 1e-4 rad apart; with 0.1, on at most 1 %, at 202.0
against 212.9 N^2 m^2 s.

The tube ``||f(q) - x_d|| <= tube`` (a 2-norm, as in the optimum) is replaced by a polygon
inside it, so the problem stays a QP: for a planar task (m = 2) the regular polygon with
``tube_sides`` sides inscribed in the circle (apothem ``tube cos(pi / tube_sides)``), for
other task dimensions the box of half-width ``tube / sqrt(m)``. At the knots after the
first, where the plan can still act, the polygon is shrunk, by ``1 - tube_margin`` from
one knot spacing after the first knot on, linearly in time before (so that a knot coming
close to the first one does not meet a narrower tube than it), and not at all at the
knots at rest past the end (where nothing moves between the knots): the
real motion between the knots and the model error of the linearisation then stay
inside the full polygon at the next step's first knot, whose position the current step
can hardly change any more.

At the first step of a run (no previous solution) the QP is solved up to
``cold_iterations`` times, each re-linearised about the last solution (a few SQP
iterations), starting from the arm following the task (``cold_start``;
:func:`following_nominal`; starting from rest put the first linearisation a whole
motion away from the tube): with the least joint acceleration (``"pinv"``), under a
local method (``"mtnd"``, ``"mbpbr"``), or, by default (``"best"``), from each of the
three, keeping the plan whose predicted integral ``sum_i D_i ||tau_i||^2`` is least
(an unrelaxed one first; of relaxed ones, the least rest slack, then task slack, first;
once a start has a plan inside the tube, a later one is dropped at a QP that can only be
solved with the joint limits ahead soft, which took up to 4 s each on the xArm7).
Each start leads the local search to its own branch of the self-motion. On
``panda_line`` (1 mm tube) the three plans predicted 490, 410 and 427
N^2 m^2 s after their ten iterations and the closed loops cost 573, 466 and 498, in
the same order; on the vertical arm's study of seed 31337 (60 motions, all feasible)
``"best"`` met the goal on all at a median 1.003 times the optimum (p95 1.018, worst
1.06), ``"pinv"`` at 1.003 (p95 1.37, worst 2.90). (Before the torque derivatives the
predicted integral did not rank the runs: it picked the worse one on the Panda and the
xArm7.) A start whose rollout leaves the finite numbers is skipped (near a
singularity, sigma_min(J) 0.2 m/rad, the least acceleration's rollout spun the joints
by whole turns). Afterwards the QP is solved ``iterations`` times per
step (default 1: real-time iteration). The QP keeps every joint at every knot within
``trust`` [rad] of the linearisation point (:func:`with_trust`): the linearisation only
holds near its point. (Until a135501 the QP was solved without these rows first and again
with them where its plan left the region: the same minimiser, since rows a minimiser
keeps do not move it, in two solves where one does; on the Panda every step made
both.) Without it, on the
4-link arm (light distal links, two redundant joints) the first QP swung the joints by
radians where the torque was cheap, the next linearisation was 1.7 m off the task and
every later QP was relaxed until DAQP broke down; with it the plan walks to the
optimum a trust region per iteration.

When the box, the tube and rest cannot all hold, a second QP adds a slack ``s_j``
[m] to every knot's task error and a slack to every rest row [rad/s], penalised far
above the torque cost (the rest slack far above the task slack: :data:`TASK_SLACK_WEIGHT`,
:data:`REST_SLACK_WEIGHT`). Once the task is lost (the last step's slack at its next
knot larger than the tube), rest comes first: the relaxed QP keeps rest hard while it
can (only the task relaxed), and relaxes both only where the arm cannot stop by the end
inside the box. With both relaxed at once, on motions whose line lies far outside what
the box allows (50-100 mm off) the task's penalty outweighed rest's and the arm ended at
0.11-0.16 rad/s; with rest hard on every relaxed step, on feasible motions whose QP was
relaxed only for a while the tracking paid for it (10-16 mm instead of 1.9). Once the
motion is over, with the task lost, rest hard is rarely possible (every knot from the
one after next is at rest, 6 ms ahead, and the torque rate leaves too little braking),
and the task's slack weighs :data:`HELD_TASK_SLACK_SCALE` of its weight: at its own
weight the task pulled against rest through the hold, and on panda_reach (1 mm tube,
0.5 s hold) motions 150 and 189 crept along at 0.59 and 0.36 rad/s, mostly in the
self-motion (189 went from 29 to 24 mm off in the hold; at a thousandth of the weight it
crept nearly as far, 4.1 mm against 5.2, at 0.035 rad/s), the xArm7's motion 149 at
1.13 rad/s. With the scale all three end below 0.001 rad/s, as far off the line as
before (to 0.4 mm).

Each slack pays a linear price beside its quadratic weight (:data:`SLACK_PRICE`: an
exact penalty, :func:`slack_pieces`), and a rest row may first keep up to
``rest_tolerance`` [rad/s] at a weight below the task's (:data:`REST_TOLERANCE_WEIGHT`),
as long as the task is held (once it is lost, rest first, the tolerance is not offered).
With the quadratic penalties alone, a relaxed plan took a little slack at every tube
row it rode (the penalty's slope is zero at zero slack) and paid for the last 1e-5
rad/s of rest with the task: on the 1,000-motion study of seed 20261222, 47 of the
679 feasible motions had a relaxed stretch of 61-1,499 steps and ended 2.0-3.6 mm off
the line (on motion 744, 2.0012 mm, where the plan needed 2e-5 rad/s of rest slack
and no task slack at all). With both, 35 of those 47 met the goal; the 30
non-feasible motions drawn from the same study ended at rest on 11 (12 before; the
largest final speed 0.469 rad/s, 0.461 before) and 40 successes drawn from it stayed
successes (their ratio to the optimum's p95 1.159 -> 1.086). A tolerance of 0.005
rad/s met the goal on 23 of the 47, the rest weight lowered to the cheap one
throughout on 39, but left the arm spinning at up to 5.6 rad/s where the motion
cannot be done. Offered once the task was lost too, the tolerance left 13 of the 321
motions the optimum does not solve ending above 0.05 rad/s (0.051-0.084) that had
ended below it (0.002-0.049); without it there, 5 of the 13 come back under, 12 of
the 30 non-feasible sample motions end at rest (11 with it), and the 35 mended misses
and the 40 successes are unchanged.

A relaxed QP starts from the active set of the last one of its kind (the same row set,
the same rows: :data:`RelaxedWarm`), since the knots slide with time. Its solution has
dozens of slack parts and tube rows active at once, and from the empty set DAQP
reached it in hundreds of iterations: on ``short`` with a box of 0.3 times the report's
(every step relaxed) the 615 warm-started relaxed QPs took 5,573 iterations in all
(median 1), their cold solves 202,572 (median 314), to the same minimiser.

The relaxed QP keeps the box hard (always feasible: every torque row has its
own acceleration), reports ``INFEASIBLE_RELAXED`` and records in ``Step.task_slack`` the
largest knot slack [m] (a position, not an acceleration, for this method). The joint
limits (:func:`with_joint_limits`: the next step's with a braking bound, the knots'
ahead) go last, never the box, and in stages: the limits ahead soft before the next
step's are given up (:func:`solve_horizon`, :data:`RELAXED_ROWS`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from torquemin import kernels
from torquemin.errors import NumericalBreakdown
from torquemin.methods import fast
from torquemin.methods.base import Method, StepFunction, require
from torquemin.methods.limits import limit_rows, on_samples
from torquemin.methods.mbpb import MBPBR
from torquemin.methods.mtn import MTND
from torquemin.core.step import Status, Step
from torquemin.methods.qp import (ACTIVE, EQUALITY, LOWER, OPTIMAL_FLAGS, PRIMAL_TOL,
                                  QPSolution, solve_qp, solve_qp_screened)
from torquemin.core.problem import Problem
from torquemin.core.model import Snapshot, dynamics_derivatives, has_limits, limits_of
from torquemin.core.trajectories import BangBangLine, QuinticLine

#: Stage-2 penalty on the task slack ``tube sigma`` [m] (``sigma`` dimensionless), as
#: ``0.5 w sigma^2`` with ``w`` this times the mean diagonal of the torque Hessian
#: (1e6 here and 1e8 for rest were tried: DAQP then reports the relaxed QP infeasible).
TASK_SLACK_WEIGHT = 1e4
#: Stage-2 penalty on the rest slack ``(tube / knot_spacing) sigma`` [rad/s], in the
#: same units: rest is kept before the task.
REST_SLACK_WEIGHT = 1e6
#: The linear price of the task's and rest's slacks, as a multiple of their quadratic
#: weights: an exact penalty, a slack only where the rows cannot hold (with the
#: quadratic alone every tube row a relaxed plan rode took a little slack; module
#: docstring).
SLACK_PRICE = 0.1
#: The weight of the cheap part of a rest slack (within ``MPC.Params.rest_tolerance``),
#: in the units of :data:`TASK_SLACK_WEIGHT` and below it: that much rest is given up
#: before any of the task.
REST_TOLERANCE_WEIGHT = 1e3
#: Once the motion is over and the task lost (a hold after a motion the box could not
#: follow), the task slack's weight and price times this: rest is then the relaxed QP's
#: objective and the task only decides among the ways to stop. At its own weight the
#: task pulled against rest through the hold: panda_reach's motion 189 crept along at
#: 0.36 rad/s, mostly in the self-motion, from 29 to 24 mm off (module docstring).
HELD_TASK_SLACK_SCALE = 1e-5
#: A relaxed step's torque outside the box by at most this fraction of a joint's half
#: range is DAQP's round-off, and is clipped (:func:`into_the_box`).
BOX_ROUNDOFF = 1e-6
#: The upper bound on a slack's nonnegative part (none, to DAQP).
SLACK_BOUND = 1e30
#: Scalings of both slack weights tried in turn when DAQP fails on the relaxed QP.
SLACK_WEIGHT_FALLBACK = (1.0, 1e-2, 1e-4)
#: The row sets the relaxed QP tries in turn (:func:`solve_horizon`), by name.
RELAXED_ROWS = ("all", "no trust region", "no torque rate", "soft limits ahead",
                "next step's boxes", "no next-step limits")
#: Stage-2 penalty on the slack of a joint-limit row ahead, in units of
#: :data:`LIMIT_UNIT` (rad, or rad/s on a velocity row), as the rest slack's: the last
#: resort before a limit is given up (:func:`solve_horizon`).
LIMIT_SLACK_WEIGHT = 1e6
LIMIT_UNIT = 1e-3
#: The first QP solve of a step starts with the rows whose value at the linearisation
#: point lies in this outer fraction of their range (and the last step's active ones);
#: rows its solution breaks are added (:func:`screened_rows`). In exact arithmetic only
#: the speed depends on it: median step on short 158, 159, 168, 185 us at 0.15, 0.25,
#: 0.5, 0.75 (long 224, 227, 244, 274; panda_line 1.94 ms at 0.1, 2.00 at 0.25, 2.04 at
#: 0.5), the same runs to the digit, and on panda_line, panda_pose and ur5_line. The
#: xArm7, whose run is sensitive to the order of summation, moved from 539.331 to 538.948
#: (0.07 %, tracking 0.972 -> 0.980 mm) between 0.5 and 0.25.
SCREEN_BAND = 0.25
#: A box multiplier above this (relative to the largest multiplier) marks it active.
ACTIVE_MULTIPLIER = 1e-9
#: Growth of the sliding knot spacing from ``first_spacing`` to ``knot_spacing``.
KNOT_GROWTH = 2.0
#: The least acceleration term of a cold start's relaxed QPs (dimensionless, as
#: ``MPC.Params.acceleration_weight``: a share of the torque cost's mean curvature; the
#: rest of it is added, ``solve_horizon(..., relaxed_acceleration_weight=)``, also where
#: ``acceleration_weight`` is 0). With the term at 1e-4 alone, the Panda's cold start ran
#: its relaxed QPs (300 variables, 900 rows, the slacks' weights far above the
#: accelerations' curvature) into DAQP's iteration cap: panda_reach motion 10's first
#: step took 37 s, 3.1 s at 1e-3. The plain QPs and the warm steps' keep the term as
#: asked (with the floor on every cold-start QP the 4-link study's p95 went from 1.23 to
#: 1.40 times the optimum). docs/studies.md, "The acceleration term at 1e-4 with a floor".
COLD_RELAXED_WEIGHT = 1e-3
#: The cold start's iterations stop once no knot's joint moves more than this [rad].
COLD_TOLERANCE = 1e-7
#: Tolerance on knot times [s].
TIME_EPS = 1e-9
#: The local methods a cold start can follow (``MPC.Params.cold_start``); ``None``:
#: the least joint acceleration (:func:`following_nominal`).
COLD_STARTS: dict[str, type[Method] | None] = {"mtnd": MTND, "mbpbr": MBPBR, "pinv": None}
#: ``cold_start = "best"``: each of these, the plan with the least predicted cost kept.
BEST_OF = ("pinv", "mtnd", "mbpbr")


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
    (module docstring; sliding knots at :func:`sliding_offsets` after ``tau_1``), with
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


def tube_directions(m: int, sides: int) -> tuple[np.ndarray, float]:
    """``(D, c)``: the rows ``|D e| <= c tube`` describe the polygon inside the tube
    ``||e|| <= tube`` (module docstring); ``D`` is ``(p, m)``, ``c`` dimensionless."""
    if m == 2:
        angles = 2.0 * np.pi * np.arange(sides // 2) / sides
        return np.column_stack([np.cos(angles), np.sin(angles)]), math.cos(math.pi / sides)
    return np.eye(m), 1.0 / math.sqrt(m)


@dataclass(frozen=True)
class HorizonQP:
    """The QP of one step: ``min 0.5 z^T H z + f^T z``, ``lower <= C z <= upper``
    (``sense``: equality rows), ``z`` the stacked accelerations ``(K n,)`` [rad/s^2].

    ``times`` (K + 1,) knots [s]; ``G, w``: torques ``tau = G z + w`` (K n,) [N m];
    row blocks of ``C``: ``rest`` rows, then the ``box`` rows, then the ``tube`` rows,
    the ``limit_rows`` joint-limit rows (:func:`with_joint_limits`), the ``trust_rows``
    rows of the trust region (:func:`with_trust`) last; ``tube_D``
    the polygon's directions, ``tube_E`` the task-error rows ``e = E z +
    e0`` (K m,) [m] of knots 1..K, ``rest_knots`` the knot indices at rest.
    """

    times: np.ndarray
    H: np.ndarray
    f: np.ndarray
    C: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    sense: np.ndarray
    G: np.ndarray
    w: np.ndarray
    block_rows: int
    rest_rows: int
    box_rows: int
    tube_D: np.ndarray
    tube_E: np.ndarray
    tube_e0: np.ndarray
    tube_radius: np.ndarray
    trust_rows: int = 0
    limit_rows: int = 0
    #: the first of the ``limit_rows`` are on the current acceleration (knot 1, with
    #: the braking bound); ``first_box``: their bounds without it (lower, upper)
    first_limit_rows: int = 0
    first_box: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def rate_rows(self) -> int:
        """How many of the ``box_rows`` are torque-rate rows (after the box's own: one
        per joint and interval, but interval 1's where ``block_rows``)."""
        return self.box_rows - (self.H.shape[0] - self.block_rows)

    def torques(self, z: np.ndarray) -> np.ndarray:
        """``(K, n)`` the linearised torques of ``z`` [N m] (row 0 exact)."""
        n = self.w.size // (self.times.size - 1)
        return (self.G @ z + self.w).reshape(-1, n)


def per_joint(B: np.ndarray, n: int) -> np.ndarray:
    """``B (x) I_n`` (``np.kron(B, np.eye(n))``): the map ``B`` applied to each of ``n``
    joints, rows and columns ordered by knot then joint; built by ``n`` strided
    assignments (``np.kron`` took 50 us of a 3R step)."""
    out = np.zeros((B.shape[0] * n, B.shape[1] * n))
    for a in range(n):
        out[a::n, a::n] = B
    return out


def condensed_maps(times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(Bv, Bp)`` (K + 1, K): ``qd_j = qd_k + sum_i Bv[j, i] a_i``, ``q_j = q_k + qd_k
    (tau_j - tau_0) + sum_i Bp[j, i] a_i`` (module docstring)."""
    D = np.diff(times)
    below = np.tri(times.size, D.size, -1)
    Bv = below * D
    Bp = Bv * (times[:, None] - times[None, :-1] - 0.5 * D)
    return Bv, Bp


def motion_over(problem: Problem, t: float) -> bool:
    """Whether the step at ``t`` [s] is at or past the end of the motion (a hold): the
    posture term is dropped (:func:`horizon_qp`) and a lost task gives way to rest
    (:func:`solve_horizon`'s ``held``)."""
    return t >= problem.trajectory.duration - TIME_EPS


def horizon_qp(problem: Problem, snap: Snapshot, times: np.ndarray, nominal: np.ndarray,
               tube: float, tube_sides: int, tube_margin: float,
               spacing: float, block_first: bool = False, torque_rate: float = 0.0,
               previous_torque: np.ndarray | None = None,
               jumps: Sequence[float] = (), trust: float = 0.0) -> HorizonQP:
    """The QP of the module docstring at ``snap``, knots ``times`` [s], linearised about
    the accelerations ``nominal`` (K, n) [rad/s^2] rolled out from ``snap``;
    ``torque_rate`` [1/s] (0: none) the rate limit, ``previous_torque`` (n,) [N m] the
    torque applied at the step before (``None``: none, the first step), ``jumps`` [s]
    the times where the reference acceleration jumps (its breakpoints and the end of
    the motion), across which the rate is free; ``trust`` [rad] (0: none) the trust
    region, ``|q_j - qbar_j| <= trust`` for every joint at every knot (the joint limits
    are :func:`with_joint_limits`, applied to the result)."""
    robot = problem.robot
    n, m = snap.q.size, snap.J.shape[0]
    D = np.diff(times)
    K = D.size
    size = K * n
    Bv, Bp = condensed_maps(times)
    elapsed = times - times[0]
    qd_bar = snap.qd + Bv @ nominal
    q_bar = snap.q + np.outer(elapsed, snap.qd) + Bp @ nominal
    snaps = [snap] + [robot.snapshot(q_bar[j], qd_bar[j]) for j in range(1, K + 1)]
    M = np.stack([s.M for s in snaps[:K]])
    # the torque of interval i linearised about the plan in all its arguments,
    # tau_i = tau_bar_i + M_i (a_i - abar_i) + dtau/dqd_i (qd_i - qdbar_i)
    # + dtau/dq_i (q_i - qbar_i), the knot states linear in z (module docstring)
    tau_bar, Dq, Dv = derivatives_along(robot, q_bar, qd_bar, nominal)
    if motion_over(problem, times[0]):
        Dq[:] = 0.0  # the motion is over: the posture is kept (module docstring)
    G4 = (Dv[:, :, None, :] * Bv[:K, None, :, None]
          + Dq[:, :, None, :] * Bp[:K, None, :, None])
    index = np.arange(K)
    G4[index, :, index, :] += M
    G = G_all = G4.reshape(size, size)
    w = (tau_bar - (G @ nominal.ravel()).reshape(K, n)).ravel()
    w[:n] = snap.n  # the first interval's torque is exact: tau_0 = M_k a_0 + n_k
    weight = np.repeat(D, n)
    GW = G.T * weight
    H = GW @ G
    H = 0.5 * (H + H.T)
    f = GW @ w
    lo = np.tile(np.asarray(robot.torque_lower, float), K) - w
    hi = np.tile(np.asarray(robot.torque_upper, float), K) - w
    # task errors e_j = e_bar_j + J_j (q_j - q_bar_j), j = 1..K
    J = np.stack([s.J for s in snaps[1:]])
    e_bar = np.array([-robot.task_error(problem.reference(tj)[0], s.x)
                      for tj, s in zip(times[1:], snaps[1:])])
    E = (J[:, :, None, :] * Bp[1:, None, :, None]).reshape(K * m, size)
    e0 = e_bar.ravel() - E @ nominal.ravel()
    Dt, apothem = tube_directions(m, tube_sides)
    # the tube at knots 2..K (knot 1's position is fixed by the state already)
    duration = problem.trajectory.duration
    ramp = np.minimum(1.0, (times[2:] - times[1]) / spacing)
    ramp[times[2:] >= duration - TIME_EPS] = 0.0  # at rest past the end: no margin
    radius = apothem * tube * (1.0 - tube_margin * ramp)
    p = Dt.shape[0]
    T = np.einsum("pm,jmc->jpc", Dt, E.reshape(K, m, size)[1:]).reshape((K - 1) * p, size)
    Te0 = (e0.reshape(K, m)[1:] @ Dt.T).ravel()
    r = np.repeat(radius, p)
    # rest at the knots j >= 2 at or past the end of the motion
    rest = [j for j in range(2, K + 1) if times[j] >= duration - TIME_EPS]
    R = per_joint(Bv[rest], n) if rest else np.zeros((0, size))
    rv = -np.tile(snap.qd, len(rest))
    if block_first and 2 not in rest:
        # (not once knot 2 is at rest: a_0 = a_1 then fixes the stop, and its position
        # may lie a hair outside the tube: every step of a hold was relaxed, by 1e-7 m)
        # a_0 = a_1: the current acceleration held over the next interval; the box of
        # interval 1 then goes (its torque differs from the exact tau_0 only by the
        # state's change over one step, and a second box on one acceleration could
        # be disjoint from the first)
        B = np.hstack([np.eye(n), -np.eye(n), np.zeros((n, size - 2 * n))])
        keep = np.r_[0:n, 2 * n:size]
        G, lo, hi = G[keep], lo[keep], hi[keep]
    else:
        B = np.zeros((0, size))
    if torque_rate > 0:
        # |tau_i - tau_{i-1}| <= rate half D_{i-1} (tau_i is the torque at knot i), and
        # |tau_0 - tau_prev| <= rate half Ts: hard, like the box (box and rate together
        # always leave a torque: each interval's own acceleration can reach any point
        # of its window)
        half = 0.5 * (np.asarray(robot.torque_upper, float)
                      - np.asarray(robot.torque_lower, float))
        width = torque_rate * np.outer(D[:-1], half).ravel()
        rate = G_all[n:] - G_all[:-n]
        offset = w[n:] - w[:-n]
        rate_lo, rate_hi = -width - offset, width - offset
        # none across a jump of the reference: between knots i-1 and i when a jump lies
        # in (tau_{i-1}, tau_i] (and between the previous step and this one likewise)
        def crossing(a: float, b: float) -> bool:
            return any(a + TIME_EPS < j <= b + TIME_EPS for j in jumps)

        free = np.array([crossing(a, b) for a, b in zip(times[:-2], times[1:-1])])
        keep = ~np.repeat(free, n)
        rate, rate_lo, rate_hi = rate[keep], rate_lo[keep], rate_hi[keep]
        if previous_torque is not None and not crossing(times[0] - D[0], times[0]):
            step = torque_rate * half * D[0]
            rate = np.vstack([G_all[:n], rate])
            rate_lo = np.concatenate([previous_torque - step - w[:n], rate_lo])
            rate_hi = np.concatenate([previous_torque + step - w[:n], rate_hi])
        G = np.vstack([G, rate])
        lo, hi = np.concatenate([lo, rate_lo]), np.concatenate([hi, rate_hi])
    C = np.vstack([B, R, G, T])
    lower = np.concatenate([np.zeros(B.shape[0]), rv, lo, -r - Te0])
    upper = np.concatenate([np.zeros(B.shape[0]), rv, hi, r - Te0])
    sense = np.zeros(C.shape[0], dtype=np.intc)
    sense[:B.shape[0] + R.shape[0]] = EQUALITY
    hqp = HorizonQP(times=times, H=H, f=f, C=C, lower=lower, upper=upper, sense=sense,
                    G=G_all, w=w, block_rows=B.shape[0], rest_rows=R.shape[0],
                    box_rows=G.shape[0],
                    tube_D=Dt, tube_E=E, tube_e0=e0, tube_radius=radius)
    return with_trust(hqp, nominal, trust) if trust > 0 else hqp


def derivatives_along(robot: Any, q_bar: np.ndarray, qd_bar: np.ndarray,
                      nominal: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(tau, dtau_dq, dtau_dqd)`` (K, n), (K, n, n), (K, n, n): the inverse dynamics
    and its derivatives (:func:`dynamics_derivatives`) at knots 1..K-1 of the plan
    (``q_bar``, ``qd_bar`` (K + 1, n) [rad, rad/s], its accelerations ``nominal`` (K, n)
    [rad/s^2]); row 0 zeros (the first interval's torque is exact, never linearised)."""
    K, n = nominal.shape
    tau, dq, dqd = np.zeros((K, n)), np.zeros((K, n, n)), np.zeros((K, n, n))
    for i in range(1, K):
        tau[i], dq[i], dqd[i] = dynamics_derivatives(robot, q_bar[i], qd_bar[i], nominal[i])
    return tau, dq, dqd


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


def appended(hqp: HorizonQP, rows: np.ndarray, lower: np.ndarray, upper: np.ndarray,
             **counts: Any) -> HorizonQP:
    """``hqp`` with the inequality rows ``lower <= rows z <= upper`` after its own, and
    its fields ``counts`` (the row counts of what was added) replaced."""
    return replace(hqp, C=np.vstack([hqp.C, rows]),
                   lower=np.concatenate([hqp.lower, lower]),
                   upper=np.concatenate([hqp.upper, upper]),
                   sense=np.concatenate([hqp.sense, np.zeros(rows.shape[0], np.intc)]),
                   **counts)


def trust_rows(times: np.ndarray, nominal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(P, centre)``: the joint positions at the knots 2..K relative to the start's
    free motion, ``P z`` [rad] (``Bp (x) I``), and their values at ``nominal`` (K, n)
    [rad/s^2]: the rows of :func:`with_trust`."""
    P = per_joint(condensed_maps(times)[1][2:], nominal.shape[1])
    return P, P @ nominal.ravel()


def with_trust(hqp: HorizonQP, nominal: np.ndarray, trust: float,
               rows: tuple[np.ndarray, np.ndarray] | None = None) -> HorizonQP:
    """``hqp`` with the trust region ``|q_j - qbar_j| <= trust`` [rad] for every joint
    at the knots 2..K (knot 1 moves by ``Ts^2 / 2`` times ``a_0`` only) as its last
    rows, about the linearisation point's accelerations ``nominal`` (K, n)
    [rad/s^2]: ``q_j - qbar_j = sum_i Bp[j, i] (a_i - abar_i)``; ``rows``:
    :func:`trust_rows` of them where already computed (the compiled path's)."""
    P, centre = trust_rows(hqp.times, nominal) if rows is None else rows
    return appended(hqp, P, centre - trust, centre + trust, trust_rows=P.shape[0])


@dataclass(frozen=True)
class HorizonSolution:
    """``z`` the accelerations (K n,), ``task_slack`` (K, m) [m] and ``rest_slack``
    [rad/s] (zero unless relaxed), the status and the QP solution; ``kept``: which rows
    the relaxed QP kept (:data:`RELAXED_ROWS`; "" when not relaxed)."""

    z: np.ndarray
    task_slack: np.ndarray
    rest_slack: np.ndarray
    status: Status
    qp: QPSolution
    kept: str = ""
    relaxed_key: tuple = ()  # which relaxed QP ``qp`` is (:data:`RelaxedWarm`)


#: The warm starts of relaxed QPs (:func:`solve_horizon`): the multipliers of the last
#: one solved of each key, (its row set, whether rest was soft, its rows and columns).
#: A relaxed QP has dozens of slack parts and tube rows active at once; cold, DAQP took
#: a median 379 active-set iterations on each of motion 153's (seed 20261222; every
#: step relaxed), warm-started from the step before a median 7.
RelaxedWarm = Mapping[tuple, np.ndarray]


@dataclass(frozen=True)
class Plan:
    """What one start's QP iterations (``MPC._iterate``) end with: ``solution`` and
    ``qp`` the last QP's, ``accelerations`` the plan (K, n) [rad/s^2], ``multipliers``
    the next step's warm start (``None`` after a relaxed QP), ``relaxed_warm`` the
    relaxed QPs' warm starts with those solved on the way (:data:`RelaxedWarm`), and
    ``rank`` to choose between cold starts, the least first: (relaxed, its largest rest
    slack [rad/s] and task slack [m] (zeros unless relaxed), the plan's predicted
    integral ``sum_i D_i ||tau_i||^2`` [N^2 m^2 s], inf where not finite, 0 unranked)."""

    rank: tuple[bool, float, float, float]
    solution: HorizonSolution
    qp: HorizonQP
    accelerations: np.ndarray
    multipliers: np.ndarray | None
    relaxed_warm: RelaxedWarm

    @property
    def relaxed(self) -> bool:
        return self.rank[0]


def regularised(hqp: HorizonQP, weight: float, proximal: float = 0.0,
                nominal: np.ndarray | None = None) -> HorizonQP:
    """``hqp`` with ``weight`` times the mean diagonal of its torque Hessian added on
    the accelerations, each interval's in proportion to its length: ``min sum_i D_i
    (||tau_i||^2 + eps ||a_i||^2)``, and ``proximal`` times it on their distance from
    the linearisation point ``nominal`` (K, n) [rad/s^2], ``+ sum_i D_i rho ||a_i -
    abar_i||^2`` (module docstring; both 0: ``hqp`` itself)."""
    if weight <= 0 and proximal <= 0:
        return hqp
    D = np.diff(hqp.times)
    n = hqp.H.shape[0] // D.size
    share = np.repeat(D / D.mean(), n) * (float(np.trace(hqp.H)) / hqp.H.shape[0])
    f = hqp.f
    if proximal > 0:
        assert nominal is not None, "the proximal term needs the linearisation point"
        f = f - proximal * share * nominal.ravel()
    return replace(hqp, H=hqp.H + np.diag((weight + proximal) * share), f=f)


def proximal_weight(params: Any, previous_torque: np.ndarray | None) -> float:
    """The proximal term's weight of a step's QPs: ``params.proximal_weight`` on a warm
    step (``previous_torque`` given), 0 at a cold start, whose iterations should reach
    the plan they converge to undamped (with the term, ``short``'s cold start moved
    1.1e-4 rad after its 10 QPs instead of converging in 9)."""
    return float(params.proximal_weight) if previous_torque is not None else 0.0


def screened_rows(hqp: HorizonQP, guess: np.ndarray, warm: np.ndarray | None) -> np.ndarray:
    """The rows of ``hqp`` the first QP solve starts with (a bool mask,
    :func:`~torquemin.methods.qp.solve_qp_screened`): those whose value at ``guess``
    (the linearisation point's accelerations, (K n,) [rad/s^2]) lies in the outer
    :data:`SCREEN_BAND` of their range, and those active in ``warm`` (the last step's
    multipliers, where it had as many rows)."""
    value = hqp.C @ guess
    half = 0.5 * (hqp.upper - hqp.lower)
    keep = np.abs(value - 0.5 * (hqp.upper + hqp.lower)) >= (1.0 - SCREEN_BAND) * half
    if warm is not None and warm.shape == keep.shape:
        keep |= warm != 0
    return keep


@dataclass(frozen=True)
class SlackPieces:
    """The relaxed QP's slacks (:func:`solve_horizon`), each the sum of pieces: piece
    ``p`` enters its slack ``source[p]`` (an index among the QP's slack columns) as
    ``sign[p]`` times a variable bounded to ``[lower[p], upper[p]]`` (dimensionless),
    with ``quadratic[p]`` and ``price[p]`` times that slack's weight as its quadratic
    weight and linear price. :func:`slack_pieces` makes them."""

    source: np.ndarray
    sign: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    quadratic: np.ndarray
    price: np.ndarray

    def qp(self, H: np.ndarray, f: np.ndarray, A: np.ndarray, lower: np.ndarray,
           upper: np.ndarray, sense: np.ndarray, weights: np.ndarray
           ) -> tuple[np.ndarray, ...]:
        """``(H, f, C, lower, upper, sense)`` of the relaxed QP in the accelerations and
        the pieces, from the torque cost ``H, f`` (size,), the rows ``A`` in the
        accelerations and the slacks, their bounds and senses, and ``weights`` the
        slacks' weights (one per slack column of ``A``)."""
        size = H.shape[0]
        count = self.source.size
        w = weights[self.source]
        C = np.hstack([A[:, :size], A[:, size:][:, self.source] * self.sign])
        H2 = np.zeros((size + count, size + count))
        H2[:size, :size] = H
        H2[size:, size:] = np.diag(w * self.quadratic)
        f2 = np.concatenate([f, w * self.price])
        bounded = np.flatnonzero(np.isfinite(self.lower) | np.isfinite(self.upper))
        rows = np.zeros((bounded.size, size + count))
        rows[np.arange(bounded.size), size + bounded] = 1.0
        return (H2, f2, np.vstack([C, rows]),
                np.concatenate([lower, np.maximum(self.lower[bounded], -SLACK_BOUND)]),
                np.concatenate([upper, np.minimum(self.upper[bounded], SLACK_BOUND)]),
                np.concatenate([sense, np.zeros(bounded.size, dtype=np.intc)]))

    def slacks(self, z: np.ndarray, size: int) -> np.ndarray:
        """The accelerations (size,) followed by each slack column's value (the sum of
        its pieces) from the relaxed QP's solution ``z``."""
        sigma = np.zeros(int(self.source.max(initial=-1)) + 1)
        np.add.at(sigma, self.source, self.sign * z[size:])
        return np.concatenate([z[:size], sigma])


def slack_pieces(kinds: np.ndarray, task: int, rest: int, rest_cheap: float) -> SlackPieces:
    """The pieces of the relaxed QP's slack columns, ``kinds`` their indices in the
    layout task (``task`` of them), rest (``rest``), then the limits ahead: a task slack
    is the difference of two nonnegative parts, each priced linearly
    (:data:`SLACK_PRICE`, an exact penalty: a slack only where the rows cannot hold);
    a rest slack likewise, plus a cheap part within ``+-rest_cheap`` (its units;
    :data:`REST_TOLERANCE_WEIGHT`) taken before the task's; a limit's slack is one free
    part (module docstring)."""
    inf = math.inf
    pieces: list[tuple[int, float, float, float, float, float]] = []
    for j, kind in enumerate(kinds):
        if kind < task + rest:
            if kind >= task and rest_cheap > 0:
                pieces.append((j, 1.0, -rest_cheap, rest_cheap,
                               REST_TOLERANCE_WEIGHT / REST_SLACK_WEIGHT, 0.0))
            pieces += [(j, 1.0, 0.0, inf, 1.0, SLACK_PRICE), (j, -1.0, 0.0, inf, 1.0, SLACK_PRICE)]
        else:
            pieces.append((j, 1.0, -inf, inf, 1.0, 0.0))
    source, sign, lower, upper, quadratic, price = (np.array(c) for c in zip(*pieces)) \
        if pieces else (np.zeros(0, dtype=int),) + (np.zeros(0),) * 5
    return SlackPieces(source=source.astype(int), sign=sign, lower=lower, upper=upper,
                       quadratic=quadratic, price=price)


def solve_horizon(hqp: HorizonQP, n: int, tube: float, spacing: float,
                  rest_first: bool = False, warm: np.ndarray | None = None,
                  guess: np.ndarray | None = None, soft_limits: bool = True,
                  rest_tolerance: float = 0.0,
                  relaxed_warm: RelaxedWarm | None = None,
                  relaxed_acceleration_weight: float = 0.0,
                  held: bool = False) -> HorizonSolution | None:
    """Solve the horizon QP; relax the task (and, if need be, rest) when the box, the
    tube and rest cannot all hold; with ``rest_first``, rest stays hard in the relaxed
    QP while it can (module docstring). ``warm``: the multipliers of the last step's
    QP (its rows, where it had as many: :func:`~torquemin.methods.qp.solve_qp`);
    ``guess``: the linearisation point's accelerations (K n,) [rad/s^2], from which the
    first solve starts with the rows near binding only (:func:`screened_rows`; the
    same minimiser, found faster); ``None``: every row. ``soft_limits=False``: the
    relaxed QP does not try the row sets that soften the joint limits (the last
    resorts, and the dearest: seconds on a 7-joint robot), and ``None`` is returned
    where none of the others can be solved. ``relaxed_warm``: the multipliers of
    earlier relaxed QPs by key, each the warm start of the relaxed QP of its key (the
    same minimiser: its Hessian is positive definite). ``relaxed_acceleration_weight``
    (dimensionless): an acceleration term (:func:`regularised`) added to the relaxed
    QP's Hessian alone (a cold start's: up to :data:`COLD_RELAXED_WEIGHT`). ``held``:
    the step is at or past the end of the motion; with ``rest_first`` too, the task's
    slack then weighs :data:`HELD_TASK_SLACK_SCALE` of its weight, so that rest is the
    relaxed QP's objective (module docstring)."""
    size = hqp.H.shape[0]
    K = size // n
    m = hqp.tube_E.shape[0] // K
    nb, nr = hqp.block_rows, hqp.rest_rows
    first_box = slice(nb + nr, nb + nr + n)
    if guess is None:
        sol = solve_qp(hqp.H, hqp.f, hqp.C, hqp.lower, hqp.upper, hqp.sense, warm,
                       factored=True)
    else:
        sol = solve_qp_screened(hqp.H, hqp.f, hqp.C, hqp.lower, hqp.upper, hqp.sense,
                                screened_rows(hqp, guess, warm), warm)
    if sol.optimal:
        scale = max(float(np.abs(sol.multipliers).max()), 1.0)
        active = bool(np.any(np.abs(sol.multipliers[first_box]) > ACTIVE_MULTIPLIER * scale))
        return HorizonSolution(z=sol.z, task_slack=np.zeros((K - 1, m)),
                               rest_slack=np.zeros(nr),
                               status=Status.BOUND_ACTIVE if active else Status.OK, qp=sol)
    # stage 2: a slack tube * sigma_j on the task error of every tubed knot (e = E z + e0
    # - tube sigma_j inside the polygon) and (tube / spacing) sigma_v on every rest row;
    # the box stays hard. The dimensionless slacks are penalised relative to the mean
    # curvature of the torque cost, so the QP stays well scaled.
    curvature = float(np.trace(hqp.H)) / size
    # (a cold start's: the acceleration term raised to COLD_RELAXED_WEIGHT)
    H = regularised(hqp, relaxed_acceleration_weight).H
    Dt = hqp.tube_D
    ns = (K - 1) * m
    total = size + ns + nr
    tube_rows = slice(nb + nr + hqp.box_rows,
                      hqp.C.shape[0] - hqp.trust_rows - hqp.limit_rows)
    # the row sets tried in turn, (name, rows, their lower and upper bounds, whether the
    # limits ahead are soft): all; then without the trust region (it can conflict with
    # the box where the linearisation point breaks the box by more than it allows);
    # then without the torque rate and a_0 = a_1 (with the box of the current interval
    # and the rate from the last torque, they can leave no acceleration at all where
    # the arm is fast: the Coriolis torque alone changes by more than the rate allows;
    # the box rows stay: interval 1 has none then, a_0 = a_1 had made it redundant, its
    # torque is the next step's to plan again, the applied one keeps its box); then the
    # joint limits at the knots 2..K soft (:data:`LIMIT_SLACK_WEIGHT`), those of the
    # next step hard (with the braking bound, then its one-step boxes alone, then none:
    # a state already past them), never the box. Dropping all the limits at once left a
    # joint that could no longer stop within the next step free, and it ran on through
    # its limit: on long, with a position box 0.005 rad inside the free run's range, 13
    # to 18 mrad past it (braking 0.5 and 1), where the soft limits ahead keep it inside.
    full = hqp.C.shape[0]
    end = full - hqp.trust_rows
    box_end = nb + nr + hqp.box_rows
    every, no_trust, no_rate, soft_ahead, next_boxes, no_next = RELAXED_ROWS
    sets = {every: np.arange(full)}
    if hqp.trust_rows:
        sets[no_trust] = np.arange(end)
    if hqp.rate_rows or nb:
        sets[no_rate] = np.r_[nb:box_end - hqp.rate_rows, box_end:end]
    rows = [(name, keep, hqp.lower[keep], hqp.upper[keep], False)
            for name, keep in sets.items()]
    ahead = np.zeros(0, dtype=int)
    if hqp.limit_rows:
        start = end - hqp.limit_rows
        last = rows[-1][1]
        base = last[last < start]
        first = np.arange(start, start + hqp.first_limit_rows)
        ahead = np.arange(start + hqp.first_limit_rows, end)
        keep = np.r_[base, first, ahead]
        rows.append((soft_ahead, keep, hqp.lower[keep], hqp.upper[keep], True))
        if hqp.first_box is not None:
            rows.append((next_boxes, keep,
                         np.r_[hqp.lower[base], hqp.first_box[0], hqp.lower[ahead]],
                         np.r_[hqp.upper[base], hqp.first_box[1], hqp.upper[ahead]], True))
        keep = np.r_[base, ahead]
        rows.append((no_next, keep, hqp.lower[keep], hqp.upper[keep], True))
    # the slack columns: the task's, rest's, then the limits' ahead (LIMIT_UNIT each)
    nl = ahead.size
    C2 = np.zeros((full, total + nl))
    C2[:, :size] = hqp.C
    C2[nb:nb + nr, size + ns:total] = (tube / spacing) * np.eye(nr)
    C2[tube_rows, size:size + ns] = -tube * np.kron(np.eye(K - 1), Dt)
    C2[ahead, total:] = LIMIT_UNIT * np.eye(nl)
    weights = np.concatenate([np.full(ns, TASK_SLACK_WEIGHT), np.full(nr, REST_SLACK_WEIGHT),
                              np.full(nl, LIMIT_SLACK_WEIGHT)]) * curvature
    if held and rest_first:  # the motion over and the task lost: rest, then the task
        weights[:ns] *= HELD_TASK_SLACK_SCALE
    if not soft_limits:
        rows = [row for row in rows if not row[4]]
    sol2 = sol
    # the cheap part of each rest slack, |.| <= rest_tolerance [rad/s], in its units;
    # none once the task is lost (rest_first): rest then comes first from its first rad/s
    rest_cheap = 0.0 if rest_first else rest_tolerance / (tube / spacing)
    for kept, keep, lower, upper, soft in rows:
        # with rest_first, rest hard first (only the task relaxed), then rest relaxed too
        for rest_soft in ((False, True) if nr and rest_first else (True,)):
            cols = np.r_[0:size + ns, (size + ns if rest_soft else total):total,
                         total:(total + nl if soft else total)]
            A = C2[np.ix_(keep, cols)]
            columns = slack_pieces(cols[size:] - size, ns, nr, rest_cheap)
            for scale in SLACK_WEIGHT_FALLBACK:  # DAQP may fail on the stiffest weights
                # (DAQP's own set-up: on 101 relaxed QPs of 157 variables, captured
                # from a study motion, the factored form was slower at the median,
                # 7.0 against 5.8 ms, and their Hessians, with the slacks' weights,
                # have condition numbers up to 1e10)
                H2, f3, C3, lower3, upper3, sense3 = columns.qp(
                    H, hqp.f, A, lower, upper, hqp.sense[keep],
                    scale * weights[cols[size:] - size])
                key = (kept, rest_soft, C3.shape)
                sol2 = solve_qp(H2, f3, C3, lower3, upper3, sense3,
                                (relaxed_warm or {}).get(key))
                if sol2.optimal or (sol2.infeasible and not rest_soft):
                    break  # (with rest hard, infeasible: rest cannot hold; go on)
            if sol2.optimal:
                break
        if sol2.optimal:
            break
    if not sol2.optimal and not soft_limits:
        return None
    if not sol2.optimal:
        raise NumericalBreakdown(f"the mpc horizon QP failed (DAQP exit flag "
                                 f"{sol.exitflag}, relaxed {sol2.exitflag})")
    z = np.zeros(total + nl)
    z[cols] = columns.slacks(sol2.z, size)
    return HorizonSolution(z=z[:size],
                           task_slack=tube * z[size:size + ns].reshape(K - 1, m),
                           rest_slack=(tube / spacing) * z[size + ns:total],
                           status=Status.INFEASIBLE_RELAXED, qp=sol2, kept=kept,
                           relaxed_key=key)


def into_the_box(problem: Problem, snap: Snapshot, qdd: np.ndarray, tau: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """``(qdd, tau)`` of a relaxed step with the torque [N m] clipped into the box and
    the acceleration [rad/s^2] that gives it, where DAQP's relaxed solution leaves the
    box by round-off only (at most :data:`BOX_ROUNDOFF` of a joint's half range: on
    motion 8 of seed 20261222 one relaxed QP, with the slacks' prices, was reported
    optimal 8.7e-6 of a row outside, and the applied torque 2.2e-6 N m over 54 N m);
    else unchanged, so that a real breach stays visible."""
    lower = np.asarray(problem.robot.torque_lower, float)
    upper = np.asarray(problem.robot.torque_upper, float)
    clipped = np.clip(tau, lower, upper)
    change = np.abs(clipped - tau)
    if not change.any() or np.any(change > BOX_ROUNDOFF * 0.5 * (upper - lower)):
        return qdd, tau
    return np.linalg.solve(snap.M, clipped - snap.n), clipped


def shifted_nominal(times: np.ndarray, plan_times: np.ndarray,
                    plan_accelerations: np.ndarray) -> np.ndarray:
    """The previous plan's piecewise-constant accelerations (knots ``plan_times``)
    averaged over each interval of ``times`` [s]; zero past the plan's end (rest)."""
    n = plan_accelerations.shape[1]
    # integral of the plan's acceleration from plan_times[0], piecewise linear in time
    area = np.vstack([np.zeros(n), np.cumsum(plan_accelerations * np.diff(plan_times)[:, None],
                                             axis=0)])
    at = np.column_stack([np.interp(times, plan_times, area[:, i]) for i in range(n)])
    return np.diff(at, axis=0) / np.diff(times)[:, None]


def following_nominal(problem: Problem, snap: Snapshot, times: np.ndarray,
                      follower: Method | None = None) -> np.ndarray | None:
    """The accelerations (K, n) [rad/s^2] of the arm following the task from ``snap``,
    rolled out in control steps over ``times`` [s] and averaged over each interval:
    the cold start's first linearisation point (rest would put it a whole motion away
    from the tube). The steps are those of the local method ``follower`` (a fresh
    instance: its run from ``snap``), or, with ``None``, the least joint acceleration
    ``qdd = J^+ (xdd_c - h)`` with the task's PD feedback
    (:meth:`Problem.task_acceleration`). The least acceleration leaves the self-motion
    undamped: near a singularity (sigma_min(J) 0.2 m/rad) its rollout spun the joints by
    whole turns and put the first linearisation 0.27 m off the task, where MTND's
    damped run stays within a millimetre of it (module docstring). ``None`` where the
    rollout leaves the finite numbers: on 3 of the 201 motions of
    ``studies/panda_reach.toml`` the least acceleration drove the arm into a singularity
    (sigma_min(J) 0.18 -> 0.002 m/rad, 1e5 rad/s^2) and on to NaN, and the run stopped
    at its first step (:meth:`MPC._linearisation` then follows MBPBR; MTND's damped
    rollout ran away on that motion too)."""
    robot = problem.robot
    # the follower's whole control step where it has one (model and step in one kernel
    # call: on a planar arm the numbers of snapshot-then-step to the bit, on a URDF
    # robot to round-off, its MTND taking Pinocchio's nle for S qd + g; on long the
    # three rollouts were 0.66 of the first step's 0.70 s)
    control = None if follower is None else follower.control_function(problem)
    if follower is None:
        def law(current: Snapshot, t: float) -> np.ndarray:
            return np.linalg.lstsq(current.J, problem.task_acceleration(current, t)
                                   - current.h, rcond=None)[0]
    else:
        def law(current: Snapshot, t: float) -> np.ndarray:
            return follower.step(problem, current, t).qdd
    dt = problem.dt
    count = max(1, int(math.ceil((times[-1] - times[0]) / dt - TIME_EPS)))
    q, qd = snap.q.copy(), snap.qd.copy()
    acc = np.zeros((count, q.size))
    for k in range(count):
        t = times[0] + k * dt
        try:
            if control is not None:
                acc[k] = control(q, qd, t)[0].qdd
            else:
                acc[k] = law(snap if k == 0 else robot.snapshot(q, qd), t)
            qd = qd + dt * acc[k]
            q = q + dt * qd
        except (np.linalg.LinAlgError, FloatingPointError):
            # (inside simulate's errstate numpy raises where a value overflows: the
            # reference path's model, the state's update)
            return None
        if not (np.isfinite(qd).all() and np.isfinite(q).all()):
            return None  # the rollout ran away (into a singularity: the caller's to mend)
    plan = times[0] + dt * np.arange(count + 1)
    plan[-1] = max(plan[-1], times[-1])
    return shifted_nominal(times, plan, acc)


@dataclass
class _Memory:
    """The previous step's plan (per run): the problem it belongs to, its time [s], its
    knots [s] and accelerations (K, n) [rad/s^2]."""

    problem: Problem | None = None
    breakpoints: tuple[float, ...] = ()
    t: float = -math.inf
    times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    accelerations: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    torque: np.ndarray = field(default_factory=lambda: np.zeros(0))  # applied [N m]
    slack: float = 0.0  # the task slack at the plan's first tubed knot [m]
    # the multipliers of the step's (last) QP, where it was solved as it stands (not
    # relaxed): the next step's warm start
    multipliers: np.ndarray | None = None
    # the relaxed QPs' multipliers by key (:data:`RelaxedWarm`; from any earlier step)
    relaxed_warm: RelaxedWarm = field(default_factory=dict)
    limited: bool = False  # whether the robot has a finite joint limit


class MPC(Method):
    """Receding-horizon torque-optimal control over the rest of the motion: one QP per
    step (real-time iteration), the torque box hard at every knot, the task a tube
    [m] around the reference, rest past the end (module docstring)."""

    name = "mpc"
    description = ("Receding-horizon QP over the rest of the motion: torque box at every "
                   "knot, task tube, rest past the end (real-time iteration, DAQP)")
    has_future_torque = True
    has_task_slack = True

    @dataclass(frozen=True)
    class Params:
        # [m]: half-width of the task tube ||f(q) - x_d|| <= tube (the optimum's default)
        tube: float = 2e-3
        knot_spacing: float = 0.025  # [s]: spacing of the knots up to near_span ahead
        first_spacing: float = 0.005  # [s]: of the first sliding knots, doubling to the above
        # [s]: past near_span [s] after the next step the spacing doubles again, from
        # knot_spacing up to far_spacing (at most; one below knot_spacing: no doubling)
        far_spacing: float = 0.1
        near_span: float = 0.25
        rest_knots: int = 1  # knot spacings past the end of the motion, at rest
        # [rad/s]: of a relaxed QP while the task is held, the speed each rest row may
        # keep at a lower price than the task's slack (REST_TOLERANCE_WEIGHT); beyond
        # it, and once the task is lost, rest comes first
        rest_tolerance: float = 0.02
        min_intervals: int = 3  # intervals of the horizon, at least (near the end)
        tube_sides: int = 8  # sides of the polygon inside the tube (planar task)
        tube_margin: float = 0.05  # shrink of the polygon after the first knot (0..1)
        iterations: int = 1  # QP solves per step (1: real-time iteration)
        # eps: sum_i D_i eps ||a_i||^2 added to the torque cost, eps this times the mean
        # curvature of the torque cost (a joint whose torque costs nearly nothing, as
        # the xArm7's wrist, otherwise chatters and spins; module docstring). 1e-4
        # since 2026-12-22 (1e-3 held the 4-link arm's light distal links back: docs,
        # Studies at scale); a cold start's relaxed QPs take at least COLD_RELAXED_WEIGHT,
        # also at 0
        acceleration_weight: float = 1e-4
        # rho: sum_i D_i rho ||a_i - abar_i||^2, rho this times the same curvature: the
        # real-time iteration's step damped towards the linearisation point (without
        # it the xArm7's joints flipped their acceleration every other step; module
        # docstring)
        proximal_weight: float = 0.1
        cold_iterations: int = 10  # QP solves at a run's first step, at most
        # the cold start's first linearisation point: the run of this local method from
        # the state ("mtnd", "mbpbr"), or "pinv", the least joint acceleration J^+; or
        # "best": from each of the three, the plan with the least predicted integral kept
        cold_start: str = "best"
        # [rad]: trust region, |q_j - qbar_j| <= trust at every knot (0: none)
        trust: float = 0.1
        # the robot's joint position and velocity limits at every knot (where it has them)
        joint_limits: bool = True
        # of the velocity limits, kept at the knots: on MuJoCo, with the full box, 440
        # steps of panda_line went over by 1e-4 of a limit; 0.99 leaves 100 times that
        # (0.95, the bounded family's margin, made feasible Panda motions fail)
        velocity_fraction: float = 0.99
        position_margin: float = 0.002  # [rad] the position box shrunk on each side
        # of each joint's braking capacity (the deceleration the box allows it), the A
        # of the braking (viability) bound on the current acceleration (with_joint_limits)
        braking: float = 1.0
        block_first: bool = True  # the current acceleration held over the next interval
        # [1/s]: |dtau_i/dt| <= torque_rate * half range_i, at the current step (exact)
        # and between the planned intervals (linearised); 0: none. 40/s is 0.04 of a
        # limit per 1 ms step, 80 % of stability.CHATTER_STEP (module docstring)
        torque_rate: float = 40.0

    def __init__(self, **params: Any) -> None:
        super().__init__(**params)
        self._memory = _Memory()

    def validate(self) -> None:
        p = self.params
        require(p.tube > 0, self.name, "tube must be > 0 [m]")
        require(p.knot_spacing > 0 and p.first_spacing > 0 and p.far_spacing > 0,
                self.name, "knot_spacing, first_spacing and far_spacing must be > 0 [s]")
        require(p.near_span >= 0, self.name, "near_span must be >= 0 [s]")
        require(p.rest_knots >= 1, self.name, "rest_knots must be >= 1")
        require(p.rest_tolerance >= 0, self.name, "rest_tolerance must be >= 0 [rad/s]")
        require(p.min_intervals >= 2, self.name, "min_intervals must be >= 2")
        require(p.tube_sides >= 4 and p.tube_sides % 2 == 0, self.name,
                "tube_sides must be an even number >= 4")
        require(0 <= p.tube_margin < 1, self.name, "tube_margin must be in [0, 1)")
        require(p.iterations >= 1 and p.cold_iterations >= 1, self.name,
                "iterations and cold_iterations must be >= 1")
        require(p.trust >= 0, self.name, "trust must be >= 0 [rad] (0: none)")
        require(p.acceleration_weight >= 0 and p.proximal_weight >= 0, self.name,
                "acceleration_weight and proximal_weight must be >= 0")
        require(0 < p.velocity_fraction <= 1, self.name, "velocity_fraction must be in (0, 1]")
        require(p.position_margin >= 0, self.name, "position_margin must be >= 0 [rad]")
        require(p.braking > 0, self.name, "braking must be > 0")
        require(p.cold_start in COLD_STARTS or p.cold_start == "best", self.name,
                f"cold_start must be one of best, {', '.join(COLD_STARTS)}")

    def followers(self) -> list[Method | None]:
        """Fresh instances of the ``cold_start`` methods (``None`` for "pinv"): one, or
        the three of :data:`BEST_OF` for "best"."""
        names = BEST_OF if self.params.cold_start == "best" else (self.params.cold_start,)
        kinds = [COLD_STARTS[name] for name in names]
        return [None if kind is None else kind() for kind in kinds]

    def knots(self, problem: Problem, t: float) -> np.ndarray:
        """The knot times [s] of the step at ``t`` [s]."""
        return NumpyHorizon(problem, self.params).knots(t, self._breakpoints(problem))

    def _breakpoints(self, problem: Problem) -> tuple[float, ...]:
        """:func:`reference_breakpoints` of ``problem`` [s]; a new problem starts a new
        run (the memory forgets the last plan)."""
        mem = self._memory
        if mem.problem is not problem:
            mem.problem, mem.t = problem, -math.inf
            mem.breakpoints = reference_breakpoints(problem)
            mem.limited = has_limits(problem.robot)
        return mem.breakpoints

    def build(self, problem: Problem, snap: Snapshot, t: float,
              nominal: np.ndarray | None = None) -> HorizonQP:
        """The QP of the step at ``t`` [s] as :meth:`reference_step` builds it (the torque
        rate from the last step's torque, the acceleration term, the joint limits),
        linearised about ``nominal`` (K, n) [rad/s^2] (default: the shifted previous
        solution, or the cold start's :func:`following_nominal`), with the trust region
        (for inspection: nothing is kept)."""
        horizon = NumpyHorizon(problem, self.params)
        times, starts, previous, _ = self._linearisation(horizon, problem, snap, t)
        nominal = starts[0] if nominal is None else nominal
        return horizon.complete(horizon.build(snap, times, nominal, previous,
                                              horizon.jumps(self._memory.breakpoints)),
                                snap, self._limited(), nominal)

    def _continues(self, problem: Problem, t: float) -> bool:
        """Whether the step at ``t`` [s] follows the last one by one control step (a
        warm step, from the last plan) rather than starting a run (a cold start)."""
        return abs(t - self._memory.t - problem.dt) < 0.5 * problem.dt

    def _linearisation(self, horizon: "NumpyHorizon | CompiledHorizon", problem: Problem,
                       snap: Snapshot, t: float
                       ) -> tuple[np.ndarray, list[np.ndarray], np.ndarray | None, int]:
        """``(times, starts, previous, iterations)`` of the step at ``t`` [s]: its knots
        [s], the linearisation points (K, n) [rad/s^2] to start from (the previous plan
        shifted, or the cold starts': one each), the torque applied at the step before
        [N m] (``None`` at a cold start) and how many QP solves each start may take."""
        times = horizon.knots(t, self._breakpoints(problem))
        mem = self._memory
        if self._continues(problem, t):
            return (times, [horizon.shifted(times, mem.times, mem.accelerations)],
                    mem.torque, self.params.iterations)
        followers = self.followers()
        starts = [nominal for nominal in (following_nominal(problem, snap, times, follower)
                                          for follower in followers)
                  if nominal is not None]
        if not starts:  # the rollouts ran away: the bounded preview's (its torques stay
            # in the box, so its run stays finite; MTND's ran away too, on the Panda)
            tried = any(isinstance(follower, MBPBR) for follower in followers)
            nominal = None if tried else following_nominal(problem, snap, times, MBPBR())
            starts = [nominal if nominal is not None
                      else np.zeros((times.size - 1, snap.q.size))]
        return times, starts, None, self.params.cold_iterations

    def _limited(self) -> bool:
        """Whether the QPs keep the joint limits: asked for, and the robot has some."""
        return bool(self.params.joint_limits and self._memory.limited)

    def reference_step(self, problem: Problem, snap: Snapshot, t: float) -> Step:
        """One step: the horizon QP (module docstring), numpy and DAQP."""
        return self._step(NumpyHorizon(problem, self.params), problem, snap, t)

    def compiled_step(self, problem: Problem) -> StepFunction | None:
        """With the compiled kernels: the knots, the shifted nominal and the horizon QP
        built by numba kernels (:class:`CompiledHorizon`; the model along the plan by the
        robot's own ``snapshot`` but on a planar arm following a plain line), the same
        QP as :func:`horizon_qp`, solved by the same :func:`solve_horizon`; without
        them ``None``."""
        horizon = CompiledHorizon.of(problem, self.params)
        if horizon is None:
            return None

        def step(problem: Problem, snap: Snapshot, t: float) -> Step:
            fused = self._fused_step(horizon, problem, snap, t)
            return fused if fused is not None else self._step(horizon, problem, snap, t)

        return step

    def _fused_step(self, horizon: "CompiledHorizon", problem: Problem, snap: Snapshot,
                    t: float) -> Step | None:
        """The step of :meth:`_step` in one kernel call (``mpc_planar_step``: the same
        kernels in the same order), where it can be: a planar arm on a plain line without
        joint limits, one QP per step, a warm step (not a run's first), and the QP solved
        as it stands. ``None`` elsewhere (then :meth:`_step` makes it; on a relaxed QP,
        from the start). On short the median step took 282 us through the pieces and 169
        us in one call, on long 357 and 246 (SCREEN_BAND 0.5)."""
        p, mem = self.params, self._memory
        breakpoints = self._breakpoints(problem)
        binding = kernels.daqp_binding(PRIMAL_TOL)
        if (horizon.kind is None or mem.limited or p.iterations != 1 or SCREEN_BAND >= 1
                or binding is None or not self._continues(problem, t)):
            return None
        n = snap.q.size
        Dt, apothem = horizon.tube(2)
        warm = mem.multipliers if mem.multipliers is not None else np.zeros(0)
        contiguous = np.ascontiguousarray
        times, z, lam, flag, first_active, tau, tau_future = horizon.kernels.mpc_planar_step(
            float(t), contiguous(snap.q, dtype=np.float64),
            contiguous(snap.qd, dtype=np.float64), contiguous(snap.M), contiguous(snap.S),
            contiguous(snap.g), mem.times, contiguous(mem.accelerations), horizon.knot_args,
            horizon.arm, horizon.start, horizon.displacement, horizon.kind, horizon.lower,
            horizon.upper, Dt, apothem, horizon.tube_args, p.block_first, True,
            contiguous(mem.torque, dtype=np.float64), horizon.jumps(breakpoints),
            horizon.breakpoint_array(breakpoints), EQUALITY, p.trust, SCREEN_BAND, warm,
            binding.address, binding.settings, ACTIVE, LOWER, PRIMAL_TOL, ACTIVE_MULTIPLIER,
            binding.linalg)
        if flag not in OPTIMAL_FLAGS:
            return None
        qdd = z[:n].copy()
        mem.t, mem.times, mem.accelerations = t, times, z.reshape(-1, n)
        mem.torque, mem.multipliers, mem.slack = tau, lam, 0.0
        return Step(qdd=qdd, tau=tau, status=Status.BOUND_ACTIVE if first_active else Status.OK,
                    tau_future=tau_future, task_slack=np.zeros(2))

    def _step(self, horizon: "NumpyHorizon | CompiledHorizon", problem: Problem,
              snap: Snapshot, t: float) -> Step:
        """One step with the pieces of ``horizon`` (numpy or compiled, the same
        arithmetic): the cold start or the shifted plan, the QP solves (warm-started
        from the last step's active set, the rows near binding first), the plan kept for
        the next step."""
        p = self.params
        n = snap.q.size
        mem = self._memory
        times, starts, previous, iterations = self._linearisation(horizon, problem, snap, t)
        # the task lost by more than the tube at the last step's next knot: rest first
        rest_first = previous is not None and mem.slack > p.tube
        held = motion_over(problem, t)
        jumps = horizon.jumps(mem.breakpoints)
        # the last step's active set starts this one's QP: its knots slide with t, so a
        # row is the same one as before (where the rows' count is unchanged). On short
        # DAQP then takes a median 1 iteration instead of 33.
        warm = mem.multipliers if previous is not None else None
        relaxed_warm = mem.relaxed_warm if previous is not None else {}
        best: Plan | None = None
        failure: NumericalBreakdown | None = None
        for start in starts:
            # once a start has a plan inside the tube, a later start is dropped at a
            # QP that can only be solved with the joint limits ahead soft (its plan
            # then runs through a limit): on xarm7_line and ur5_line the MTND start
            # needed them at its first QP, stayed relaxed for all ten and took 27 s
            # and 4.5 s of the first step. Starts relaxed on the way with the limits
            # hard are kept: on panda_line MTND's is relaxed for four QPs, then wins.
            try:
                plan = self._iterate(horizon, snap, times, start, previous, jumps,
                                     iterations, rest_first, warm, len(starts) > 1,
                                     soft_limits=best is None or best.relaxed,
                                     relaxed_warm=relaxed_warm, held=held)
            except NumericalBreakdown as exc:  # its first QP failed: the other starts
                failure = failure or exc
                continue
            if plan is not None and (best is None or plan.rank < best.rank):
                best = plan
        if best is None:  # every start failed at its first QP
            assert failure is not None
            raise failure
        sol, hqp, nominal = best.solution, best.qp, best.accelerations
        qdd = nominal[0].copy()
        tau = snap.M @ qdd + snap.n
        if sol.status == Status.INFEASIBLE_RELAXED:
            qdd, tau = into_the_box(problem, snap, qdd, tau)
        mem.problem, mem.t, mem.times, mem.accelerations = problem, t, times, nominal
        mem.torque, mem.multipliers = tau, best.multipliers
        mem.relaxed_warm = best.relaxed_warm
        mem.slack = float(np.linalg.norm(sol.task_slack[0])) if sol.task_slack.size else 0.0
        torques = hqp.torques(sol.z)
        if sol.status == Status.INFEASIBLE_RELAXED:
            slack = sol.task_slack[np.argmax(np.linalg.norm(sol.task_slack, axis=1))]
        else:  # no slack: zeros
            slack = sol.task_slack[0]
        return Step(qdd=qdd, tau=tau, status=sol.status, tau_future=torques[1],
                    task_slack=slack)

    def _iterate(self, horizon: "NumpyHorizon | CompiledHorizon", snap: Snapshot,
                 times: np.ndarray, nominal: np.ndarray, previous: np.ndarray | None,
                 jumps: np.ndarray, iterations: int, rest_first: bool,
                 warm: np.ndarray | None, ranked: bool = True,
                 soft_limits: bool = True,
                 relaxed_warm: RelaxedWarm | None = None, held: bool = False) -> Plan | None:
        """Up to ``iterations`` QP solves from the linearisation point ``nominal`` (K, n)
        [rad/s^2], each about the last one's plan, until the plan moves less than
        :data:`COLD_TOLERANCE` [rad]: the :class:`Plan` (its integral ranked with
        ``ranked``, else 0). Each relaxed QP starts from the last of its key in
        ``relaxed_warm`` (:data:`RelaxedWarm`). ``soft_limits=False``: ``None`` as soon
        as a QP can only be solved with the joint limits ahead soft; ``held``: the step
        is at or past the end of the motion (both: :func:`solve_horizon`)."""
        p, n = self.params, snap.q.size
        sol: HorizonSolution | None = None
        hqp: HorizonQP | None = None
        relaxed_warm = dict(relaxed_warm or {})
        # a cold start's relaxed QPs: the acceleration term at least COLD_RELAXED_WEIGHT
        relaxed_acceleration = (max(COLD_RELAXED_WEIGHT - p.acceleration_weight, 0.0)
                                if previous is None else 0.0)
        for _ in range(iterations):
            # the trust region in the one QP: where the plan stays inside it, its rows
            # are inactive and the minimiser is the one without them
            built = horizon.complete(horizon.build(snap, times, nominal, previous, jumps),
                                     snap, self._limited(), nominal)
            try:
                solved = solve_horizon(built, n, p.tube, p.knot_spacing, rest_first, warm,
                                       nominal.ravel() if SCREEN_BAND < 1 else None,
                                       soft_limits, rest_tolerance=p.rest_tolerance,
                                       relaxed_warm=relaxed_warm,
                                       relaxed_acceleration_weight=relaxed_acceleration,
                                       held=held)
            except NumericalBreakdown:
                # a later iteration of a cold start, linearised about a plan far from
                # the arm's (a relaxed one), that no row set can solve: the last plan
                # stands (seed 20261222, motions 225, 234 and 279 broke down at t = 0)
                if sol is None:
                    raise
                break
            if solved is None:
                return None
            sol, hqp = solved, built
            warm = sol.qp.multipliers if sol.status != Status.INFEASIBLE_RELAXED else None
            if sol.status == Status.INFEASIBLE_RELAXED:
                relaxed_warm[sol.relaxed_key] = sol.qp.multipliers
            moved = horizon.moved(times, sol.z, nominal)
            nominal = sol.z.reshape(-1, n)
            if moved < COLD_TOLERANCE:
                break
        assert sol is not None and hqp is not None
        relaxed = sol.status == Status.INFEASIBLE_RELAXED
        cost = 0.0
        if ranked:
            cost = float(np.diff(times) @ np.sum(hqp.torques(sol.z) ** 2, axis=1))
            cost = cost if math.isfinite(cost) else math.inf
        # relaxed plans: the one nearest rest, then the task, first (their torque
        # integral leaves out what the slack costs)
        slack = ((float(np.abs(sol.rest_slack).max(initial=0.0)),
                  float(np.abs(sol.task_slack).max(initial=0.0))) if relaxed else (0.0, 0.0))
        return Plan(rank=(relaxed, *slack, cost), solution=sol, qp=hqp, accelerations=nominal,
                    multipliers=warm, relaxed_warm=relaxed_warm)


class NumpyHorizon:
    """The numpy pieces of the mpc step for one problem (the reference path):
    :meth:`knots` :func:`knot_times`, :meth:`shifted` :func:`shifted_nominal`,
    :meth:`build` :func:`horizon_qp` (without the trust region and the joint limits)
    and :meth:`moved` the largest joint move [rad] of a plan at the knots;
    :class:`CompiledHorizon` has the same methods."""

    def __init__(self, problem: Problem, params: Any) -> None:
        self.problem, self.params = problem, params

    def jumps(self, breakpoints: Sequence[float]) -> np.ndarray:
        """The times [s] where the reference acceleration jumps: ``breakpoints`` and the
        end of the motion."""
        return np.array([*breakpoints, self.problem.trajectory.duration], dtype=float)

    def knots(self, t: float, breakpoints: Sequence[float]) -> np.ndarray:
        """:func:`knot_times` [s] at ``t`` [s] with the method's parameters."""
        p, problem = self.params, self.problem
        return knot_times(t, problem.dt, problem.trajectory.duration, p.knot_spacing,
                          p.rest_knots, p.min_intervals, breakpoints, p.first_spacing,
                          p.far_spacing, p.near_span)

    def shifted(self, times: np.ndarray, plan_times: np.ndarray,
                plan_accelerations: np.ndarray) -> np.ndarray:
        """:func:`shifted_nominal` (K, n) [rad/s^2]."""
        return shifted_nominal(times, plan_times, plan_accelerations)

    def trust_rows(self, times: np.ndarray, nominal: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
        """:func:`trust_rows`."""
        return trust_rows(times, nominal)

    def ahead_limit_rows(self, times: np.ndarray, q: np.ndarray, qd: np.ndarray,
                         lower: np.ndarray, upper: np.ndarray, velocity: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:func:`ahead_limit_rows`."""
        return ahead_limit_rows(times, q, qd, lower, upper, velocity)

    def moved(self, times: np.ndarray, z: np.ndarray, nominal: np.ndarray) -> float:
        """The largest joint move [rad] of ``z`` from ``nominal`` at the knots."""
        n = nominal.shape[1]
        Bp = condensed_maps(times)[1]
        return float(np.abs(Bp @ (z - nominal.ravel()).reshape(-1, n)).max())

    def build(self, snap: Snapshot, times: np.ndarray, nominal: np.ndarray,
              previous_torque: np.ndarray | None, jumps: np.ndarray) -> HorizonQP:
        """:func:`horizon_qp` at ``snap`` with the method's parameters and the
        acceleration term (:func:`regularised`)."""
        p = self.params
        return regularised(horizon_qp(self.problem, snap, times, nominal, p.tube,
                                      p.tube_sides, p.tube_margin, p.knot_spacing,
                                      p.block_first, p.torque_rate, previous_torque,
                                      tuple(jumps)), p.acceleration_weight,
                           proximal_weight(p, previous_torque), nominal)

    def complete(self, hqp: HorizonQP, snap: Snapshot, limits: bool,
                 nominal: np.ndarray) -> HorizonQP:
        """The built QP as the method solves it: with ``limits`` the joint limits and
        their margins (:func:`with_joint_limits`), then, with a trust region in the
        parameters, the trust region about ``nominal`` (K, n) [rad/s^2]
        (:func:`with_trust`)."""
        p, problem = self.params, self.problem
        if limits:
            hqp = with_joint_limits(hqp, snap, problem.robot, problem.dt,
                                    p.velocity_fraction, p.position_margin, p.braking,
                                    self.ahead_limit_rows)
        if p.trust > 0:
            hqp = with_trust(hqp, nominal, p.trust, self.trust_rows(hqp.times, nominal))
        return hqp


#: The kernels' codes of the timing laws they cover (``line_position`` in the kernels).
LINE_KINDS = ((BangBangLine, 0), (QuinticLine, 1))


class CompiledHorizon:
    """The compiled pieces of the mpc step for one problem (:mod:`torquemin.kernels`):
    :meth:`knots` is :func:`knot_times`, :meth:`shifted` :func:`shifted_nominal`,
    :meth:`build` :func:`horizon_qp` with its acceleration term (:func:`regularised`;
    without the trust region) and :meth:`moved` the largest joint move, each to
    rounding. On a planar arm following a plain bang-bang or quintic line (``kind``
    the line's code) the model along the linearisation point is compiled too; on any
    other robot or reference (``kind`` ``None``) the robot's own ``snapshot`` gives it at
    the knots and a compiled kernel assembles the QP from it (on ``panda_line`` the
    numpy assembly took 2.6 of a step's 6.8 ms)."""

    def __init__(self, problem: Problem, params: Any, kind: int | None) -> None:
        self.kernels = kernels.compiled()
        self.problem, self.params, self.kind = problem, params, kind
        robot = problem.robot
        self.lower = np.ascontiguousarray(robot.torque_lower, dtype=np.float64)
        self.upper = np.ascontiguousarray(robot.torque_upper, dtype=np.float64)
        self.duration = float(problem.trajectory.duration)
        self.dt = float(problem.dt)
        if kind is not None:
            ctx = fast.planar_line_context(problem)
            assert ctx is not None
            self.arm = ctx.packed_arm
            self.start, self.displacement = ctx.start, ctx.displacement
        self.tube_D = np.zeros((0, 0))
        self.apothem = 0.0
        p = params
        # the fused step's parameters (MPC._fused_step), packed once
        self.knot_args = np.array([self.dt, self.duration, p.knot_spacing, p.rest_knots,
                                   p.min_intervals, p.first_spacing, p.far_spacing,
                                   p.near_span, KNOT_GROWTH, TIME_EPS])
        self.tube_args = np.array([p.tube, p.tube_margin, p.knot_spacing, p.torque_rate,
                                   p.acceleration_weight, p.proximal_weight])
        self.limits = tuple(np.ascontiguousarray(a, dtype=np.float64)
                            for a in limits_of(robot))
        self.any_limit = any(bool(np.isfinite(a).any()) for a in self.limits)

    @classmethod
    def of(cls, problem: Problem, params: Any) -> "CompiledHorizon | None":
        """The compiled pieces for ``problem``, or ``None`` without the compiled kernels
        (no numba, or the reference path asked for)."""
        if not kernels.enabled():
            return None
        if fast.planar_line_context(problem) is not None:
            trajectory = type(problem.trajectory)
            for line, kind in LINE_KINDS:
                if issubclass(trajectory, line) and trajectory.timing is line.timing:
                    return cls(problem, params, kind)
        return cls(problem, params, None)

    def tube(self, m: int) -> tuple[np.ndarray, float]:
        """The tube polygon's directions and apothem for a task of dimension ``m``."""
        if self.tube_D.shape[1] != m:
            D, self.apothem = tube_directions(m, self.params.tube_sides)
            self.tube_D = np.ascontiguousarray(D)
        return self.tube_D, self.apothem

    def jumps(self, breakpoints: Sequence[float]) -> np.ndarray:
        """The times [s] where the reference acceleration jumps: ``breakpoints`` and the
        end of the motion (kept from the last call while ``breakpoints`` is the same)."""
        if getattr(self, "_jumps_of", None) is not breakpoints:
            self._jumps_of = breakpoints
            self._jumps = np.array([*breakpoints, self.duration], dtype=np.float64)
        return self._jumps

    def breakpoint_array(self, breakpoints: Sequence[float]) -> np.ndarray:
        """``breakpoints`` [s] as an array: :meth:`jumps` without the end of the motion
        (a view of its cached array)."""
        return self.jumps(breakpoints)[:-1]

    def knots(self, t: float, breakpoints: Sequence[float]) -> np.ndarray:
        """:func:`knot_times` [s] at ``t`` [s] with the method's parameters."""
        p = self.params
        return self.kernels.mpc_knot_times(
            float(t), self.dt, self.duration, p.knot_spacing, float(p.rest_knots),
            p.min_intervals, self.breakpoint_array(breakpoints), p.first_spacing,
            p.far_spacing, p.near_span, KNOT_GROWTH, TIME_EPS)

    def shifted(self, times: np.ndarray, plan_times: np.ndarray,
                plan_accelerations: np.ndarray) -> np.ndarray:
        """:func:`shifted_nominal` (K, n) [rad/s^2]."""
        return self.kernels.mpc_shifted_nominal(times, plan_times,
                                                np.ascontiguousarray(plan_accelerations))

    def trust_rows(self, times: np.ndarray, nominal: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
        """:func:`trust_rows`."""
        return self.kernels.mpc_trust_rows(times, np.ascontiguousarray(nominal,
                                                                       dtype=np.float64))

    def ahead_limit_rows(self, times: np.ndarray, q: np.ndarray, qd: np.ndarray,
                         lower: np.ndarray, upper: np.ndarray, velocity: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:func:`ahead_limit_rows`."""
        def f64(x: np.ndarray) -> np.ndarray:
            return np.ascontiguousarray(x, dtype=np.float64)
        return self.kernels.mpc_ahead_limit_rows(times, f64(q), f64(qd), f64(lower),
                                                 f64(upper), f64(velocity))

    def moved(self, times: np.ndarray, z: np.ndarray, nominal: np.ndarray) -> float:
        """The largest joint move [rad] of ``z`` from ``nominal`` at the knots."""
        return float(self.kernels.mpc_moved(times, np.ascontiguousarray(z),
                                            np.ascontiguousarray(nominal)))

    def complete(self, hqp: HorizonQP, snap: Snapshot, limits: bool,
                 nominal: np.ndarray) -> HorizonQP:
        """:meth:`NumpyHorizon.complete` (the same rows and bounds, to rounding) in one
        kernel call that writes the QP's matrix once (``mpc_complete``; on
        ``panda_line`` at t = 0.3 s, 21 intervals, 781 rows: 120 us, the numpy pieces,
        which copy the matrix twice, 976 us in the same run)."""
        p = self.params
        limits = limits and self.any_limit
        if not limits and p.trust <= 0:
            return hqp
        lo, hi, v = self.limits
        C, lower, upper, sense, first, limit_rows, trust_rows, box_lo, box_hi = \
            self.kernels.mpc_complete(
                hqp.C, hqp.lower, hqp.upper, hqp.sense, hqp.times,
                np.ascontiguousarray(snap.q, dtype=np.float64),
                np.ascontiguousarray(snap.qd, dtype=np.float64),
                np.ascontiguousarray(snap.M, dtype=np.float64),
                np.ascontiguousarray(snap.n, dtype=np.float64), self.lower, self.upper,
                self.dt, lo, hi, v, p.velocity_fraction, p.position_margin, p.braking,
                limits, np.ascontiguousarray(nominal, dtype=np.float64), p.trust)
        counts: dict[str, Any] = {"trust_rows": int(trust_rows)}
        if limits:
            counts.update(limit_rows=int(limit_rows), first_limit_rows=int(first),
                          first_box=(box_lo, box_hi))
        return replace(hqp, C=C, lower=lower, upper=upper, sense=sense, **counts)

    def build(self, snap: Snapshot, times: np.ndarray, nominal: np.ndarray,
              previous_torque: np.ndarray | None, jumps: np.ndarray) -> HorizonQP:
        """:func:`horizon_qp` at ``snap`` with the method's parameters (trust 0) and the
        acceleration term (:func:`regularised`), ``previous_torque`` (n,) [N m] or
        ``None``, ``jumps`` [s]."""
        p = self.params
        has_previous = previous_torque is not None
        previous = (np.ascontiguousarray(previous_torque, dtype=np.float64) if has_previous
                    else np.zeros(snap.q.size))
        Dt, apothem = self.tube(snap.J.shape[0])
        nominal = np.ascontiguousarray(nominal, dtype=np.float64)
        qd = np.ascontiguousarray(snap.qd, dtype=np.float64)
        jumps = np.asarray(jumps, dtype=np.float64)
        if self.kind is not None:
            built = self.kernels.mpc_horizon_qp(
                np.ascontiguousarray(snap.q, dtype=np.float64), qd,
                np.ascontiguousarray(snap.M), np.ascontiguousarray(snap.S),
                np.ascontiguousarray(snap.g), nominal, times, self.arm, self.start,
                self.displacement, self.duration, self.kind, self.lower, self.upper, Dt,
                apothem, p.tube, p.tube_margin, p.knot_spacing, p.block_first,
                p.torque_rate, has_previous, previous, jumps, TIME_EPS, EQUALITY,
                p.acceleration_weight, proximal_weight(p, previous_torque))
        else:
            Ms, Dqs, Dvs, taus, Js, ebar = self._model_along(snap, times, nominal)
            built = self.kernels.mpc_assemble(
                qd, np.ascontiguousarray(snap.n, dtype=np.float64), Ms, Dqs, Dvs, taus, Js,
                ebar, nominal, times, self.duration, self.lower,
                self.upper, Dt, apothem, p.tube, p.tube_margin, p.knot_spacing,
                p.block_first, p.torque_rate, has_previous, previous, jumps, TIME_EPS,
                EQUALITY, p.acceleration_weight, proximal_weight(p, previous_torque))
        H, f, C, lower, upper, sense, G, w, E, e0, radius, nb, nr, ng = built
        return HorizonQP(times=times, H=H, f=f, C=C, lower=lower, upper=upper, sense=sense,
                         G=G, w=w, block_rows=int(nb), rest_rows=int(nr), box_rows=int(ng),
                         tube_D=Dt, tube_E=E, tube_e0=e0, tube_radius=radius)

    def _model_along(self, snap: Snapshot, times: np.ndarray, nominal: np.ndarray
                     ) -> tuple[np.ndarray, ...]:
        """The robot's model along the linearisation point (:func:`horizon_qp`'s): ``Ms``
        (K, n, n) the inertia at knots 0..K-1 (knot 0: ``snap``), ``Dqs``, ``Dvs`` (K, n,
        n) and ``taus`` (K, n) the inverse dynamics' derivatives and value at the plan's
        accelerations (:func:`dynamics_derivatives`; row 0 zeros, not read), ``Js`` (K,
        m, n) and the task errors ``ebar`` (K, m) [m] at knots 1..K."""
        robot, problem = self.problem.robot, self.problem
        K, n = times.size - 1, snap.q.size
        Bv, Bp = self.kernels.mpc_condensed_maps(times)
        qd_bar = snap.qd + Bv @ nominal
        q_bar = snap.q + np.outer(times - times[0], snap.qd) + Bp @ nominal
        along = getattr(robot, "models_along", None)
        if along is not None:  # a Pinocchio robot: one computeRNEADerivatives per knot,
            # no Snapshot per knot
            M1, Dq1, Dv1, tau1, Js, xs = along(q_bar[1:], qd_bar[1:], nominal[1:])
            Ms = np.concatenate([snap.M[None], M1])
            zero, zeros = np.zeros((1, n, n)), np.zeros((1, n))
            Dqs, Dvs = np.concatenate([zero, Dq1]), np.concatenate([zero, Dv1])
            taus = np.concatenate([zeros, tau1])
        else:
            snaps = [robot.snapshot(q_bar[j], qd_bar[j]) for j in range(1, K + 1)]
            Ms = np.stack([snap.M] + [s.M for s in snaps[:K - 1]])
            taus, Dqs, Dvs = derivatives_along(robot, q_bar, qd_bar, nominal)
            Js = np.ascontiguousarray(np.stack([s.J for s in snaps]), dtype=np.float64)
            xs = [s.x for s in snaps]
        positions = getattr(problem.trajectory, "positions", None)
        desired = (positions(times[1:]) if positions is not None
                   else [problem.reference(tj)[0] for tj in times[1:]])
        ebar = np.array([-robot.task_error(xd, x) for xd, x in zip(desired, xs)],
                        dtype=np.float64)
        return Ms, Dqs, Dvs, taus, Js, ebar
