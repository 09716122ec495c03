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
For ``relaxed_hold`` (0.05 s) after a step of the motion whose QP had to be relaxed with
the task still held, the knots are ``relaxed_spacing`` (0.01 s) apart instead: there
the plan rides the edge of the tube or the box, and accelerations held for 25 ms cannot
follow it (on the untouched seed 20261231's 139 feasible motions the goal was met on 135
instead of 133, on none fewer; docs/studies.md).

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

DAQP's answer to a relaxed QP is checked against its own rows, and where it breaks one
by more than :data:`~torquemin.methods.qp.CHECK_TOL` the QP is solved again by Clarabel,
an interior-point method (:func:`~torquemin.methods.qp.solve_qp_checked`): these QPs
have slack weights 1e4-1e6 times the torque cost's, and on seed 20261230's motion 106
DAQP called 17 of 2,179 optimal that broke a row (a torque by up to 0.73 N m; twice the
applied torque was over its limit, by 5.4e-5 N m at most). Clarabel solved all 17.
A relaxed QP called infeasible is not tried at the other slack scalings where its hard
rows alone cannot hold (:func:`~torquemin.methods.mpc.solve.hard_rows_infeasible`): the
slacks are unbounded, so no scaling can help there. On a warm step, as for the plain
QP, DAQP starts a relaxed one from the rows near binding
(:func:`~torquemin.methods.mpc.solve.relaxed_screened_rows`: every row with a slack, the
hard rows near their bounds at the last plan, the warm start's active ones) and adds
the rows its answer breaks, where those are at most half its rows
(:data:`~torquemin.methods.mpc.solve.RELAXED_SCREEN_SHARE`). On the Panda and the
xArm7 they are about a third, and the warm relaxed QPs of panda_reach's slow runs took
0.63 of their time; the report arm's keep two thirds of their rows, and screened they
took up to 1.8 times as long (docs/speed.md; a cold start's rollout is too far from
the relaxed plan to screen from).

The relaxed QP keeps the box hard (always feasible: every torque row has its
own acceleration), reports ``INFEASIBLE_RELAXED`` and records in ``Step.task_slack`` the
largest knot slack [m] (a position, not an acceleration, for this method). The joint
limits (:func:`with_joint_limits`: the next step's with a braking bound, the knots'
ahead) go last, never the box, and in stages: the limits ahead soft before the next
step's are given up (:func:`solve_horizon`, :data:`RELAXED_ROWS`).

The method lives in one module per part (each imports only those above it):
:mod:`~torquemin.methods.mpc.knots` (the knot grid), :mod:`~torquemin.methods.mpc.horizon`
(the condensed QP), :mod:`~torquemin.methods.mpc.joint_limits` (the joint limits' rows),
:mod:`~torquemin.methods.mpc.solve` (the plain and the relaxed solve),
:mod:`~torquemin.methods.mpc.nominal` (the linearisation points),
:mod:`~torquemin.methods.mpc.paths` (the numpy and the compiled pieces) and
:mod:`~torquemin.methods.mpc.method` (the ``Method``); every public name of theirs
is imported here too (``from torquemin.methods.mpc import MPC, horizon_qp``).
"""

from __future__ import annotations

from torquemin.methods.mpc.knots import (KNOT_GROWTH, TIME_EPS, knot_times, motion_over,
                                         reference_breakpoints, sliding_offsets)
from torquemin.methods.mpc.horizon import (HorizonQP, appended, condensed_maps,
                                           derivatives_along, horizon_qp, per_joint,
                                           proximal_weight, regularised, trust_rows,
                                           tube_directions, with_trust)
from torquemin.methods.mpc.joint_limits import (AheadRows, ahead_limit_rows,
                                                braking_capacity, with_joint_limits)
from torquemin.methods.mpc.solve import (ACTIVE_MULTIPLIER, BOX_ROUNDOFF,
                                         HELD_TASK_SLACK_SCALE, LIMIT_SLACK_WEIGHT,
                                         LIMIT_UNIT, RELAXED_ROWS, REST_SLACK_WEIGHT,
                                         REST_TOLERANCE_WEIGHT, RELAXED_SCREEN_SHARE,
                                         SCREEN_BAND, SLACK_BOUND, SLACK_PRICE,
                                         SLACK_WEIGHT_FALLBACK,
                                         TASK_SLACK_WEIGHT, HorizonSolution, RelaxedWarm,
                                         SlackPieces, hard_rows_infeasible, into_the_box,
                                         relaxed_screened_rows, rows_near_binding,
                                         screened_rows, slack_pieces, solve_horizon)
from torquemin.methods.mpc.nominal import following_nominal, shifted_nominal
from torquemin.methods.mpc.paths import LINE_KINDS, CompiledHorizon, NumpyHorizon
from torquemin.methods.mpc.method import (BEST_OF, COLD_RELAXED_WEIGHT, COLD_STARTS,
                                          COLD_TOLERANCE, MPC, Plan)

__all__ = [
    "ACTIVE_MULTIPLIER", "BEST_OF", "BOX_ROUNDOFF", "COLD_RELAXED_WEIGHT", "COLD_STARTS",
    "COLD_TOLERANCE", "HELD_TASK_SLACK_SCALE", "KNOT_GROWTH", "LIMIT_SLACK_WEIGHT",
    "LIMIT_UNIT", "LINE_KINDS", "MPC", "RELAXED_ROWS", "RELAXED_SCREEN_SHARE",
    "REST_SLACK_WEIGHT", "REST_TOLERANCE_WEIGHT", "SCREEN_BAND", "SLACK_BOUND",
    "SLACK_PRICE", "SLACK_WEIGHT_FALLBACK", "TASK_SLACK_WEIGHT", "TIME_EPS", "AheadRows",
    "CompiledHorizon", "HorizonQP", "HorizonSolution", "NumpyHorizon", "Plan",
    "RelaxedWarm", "SlackPieces", "ahead_limit_rows", "appended", "braking_capacity",
    "condensed_maps", "derivatives_along", "following_nominal", "hard_rows_infeasible",
    "horizon_qp", "into_the_box", "knot_times", "motion_over", "per_joint",
    "proximal_weight", "reference_breakpoints", "regularised", "relaxed_screened_rows",
    "rows_near_binding", "screened_rows", "shifted_nominal",
    "slack_pieces", "sliding_offsets", "solve_horizon", "trust_rows", "tube_directions",
    "with_joint_limits", "with_trust",
]
