"""Solving an ``mpc`` step's QP (:mod:`torquemin.methods.mpc`): the plain solve from the
rows near binding, and where the box, the tube and rest cannot all hold, the relaxed QP
(the task and rest as exactly priced slacks, the box hard, the row sets tried in turn,
DAQP's answer checked by Clarabel where it breaks its rows); a relaxed step's torque
clipped where the solver left the box by round-off."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from torquemin.core.model import Snapshot
from torquemin.core.problem import Problem
from torquemin.core.step import Status
from torquemin.errors import NumericalBreakdown
from torquemin.methods.mpc.horizon import HorizonQP, regularised
from torquemin.methods.qp import QPSolution, solve_qp, solve_qp_checked, solve_qp_screened

#: Stage-2 penalty on the task slack ``tube sigma`` [m] (``sigma`` dimensionless), as
#: ``0.5 w sigma^2`` with ``w`` this times the mean diagonal of the torque Hessian
#: (1e6 here and 1e8 for rest were tried: DAQP then reports the relaxed QP infeasible).
TASK_SLACK_WEIGHT = 1e4
#: Stage-2 penalty on the rest slack ``(tube / knot_spacing) sigma`` [rad/s], in the
#: same units: rest is kept before the task.
REST_SLACK_WEIGHT = 1e6
#: The linear price of the task's and rest's slacks, as a multiple of their quadratic
#: weights: an exact penalty, a slack only where the rows cannot hold (with the
#: quadratic alone every tube row a relaxed plan rode took a little slack; package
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
#: 0.36 rad/s, mostly in the self-motion, from 29 to 24 mm off (package docstring).
HELD_TASK_SLACK_SCALE = 1e-5
#: A relaxed step's torque outside the box by at most this fraction of a joint's half
#: range is the solver's round-off, and is clipped (:func:`into_the_box`).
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
#: A warm step's relaxed QP starts from its rows near binding
#: (:func:`relaxed_screened_rows`) only where they are at most this share of its rows;
#: otherwise from all of them. The screen pays where it leaves out most rows: captured
#: in closed loop and solved both ways, the Panda's relaxed QPs kept 0.27-0.47 of their
#: rows and took 0.63 of the time (3,641 QPs of panda_reach motions 189, 11 and 31, 1 mm
#: tube), the report arm's kept 0.57-0.83 and took 1.19 to 1.82 times as long on the
#: motions the box cannot follow (seed 20261231's 144, 160, 183; 0.70-0.94 on 11 and on
#: the 1,000-motion study's 529) (docs/speed.md).
RELAXED_SCREEN_SHARE = 0.5
#: A box multiplier above this (relative to the largest multiplier) marks it active.
ACTIVE_MULTIPLIER = 1e-9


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


def hard_rows_infeasible(A: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                         sense: np.ndarray, size: int) -> bool:
    """Whether the hard rows of a relaxed QP's rows ``lower <= A (z, s) <= upper``,
    those that no slack column touches (``A``'s columns from ``size`` on: the torque
    box, the trust region, the torque rate, rest where it is kept hard, the joint
    limits kept hard), leave no acceleration ``z`` (K n,) [rad/s^2]: DAQP's answer on
    the least-distance problem ``min ||z||^2`` over those rows alone, ``size``
    variables and none of the slacks' weights. The slacks are unbounded
    (:data:`SLACK_BOUND`), so the other rows can always hold, and the relaxed QP is
    feasible at some slack weight exactly when it is at all of them. On panda_reach
    motions 2 and 4 this took 1-10 ms where each relaxed QP took 50-470 ms to be called
    infeasible, at each of the three slack scalings (:data:`SLACK_WEIGHT_FALLBACK`), and
    the two verdicts agreed on all 16 (docs/speed.md)."""
    hard = ~np.any(A[:, size:] != 0.0, axis=1)
    if not hard.any():
        return False
    return solve_qp(np.eye(size), np.zeros(size), np.ascontiguousarray(A[hard, :size]),
                    lower[hard], upper[hard], sense[hard]).infeasible


def rows_near_binding(value: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                      warm: np.ndarray | None) -> np.ndarray:
    """A bool mask of the rows ``lower <= C z <= upper`` whose ``value`` (``C z`` at a
    guess, in each row's units) lies in the outer :data:`SCREEN_BAND` of their range,
    or that are active in ``warm`` (multipliers of a QP with as many rows). A row
    bounded on one side only is always near (its range has no middle), one free on
    both sides never (``inf - inf``)."""
    half = 0.5 * (upper - lower)
    with np.errstate(invalid="ignore"):  # (a row free on both sides: inf - inf)
        keep = np.abs(value - 0.5 * (upper + lower)) >= (1.0 - SCREEN_BAND) * half
    if warm is not None and warm.shape == keep.shape:
        keep |= warm != 0
    return keep


def screened_rows(hqp: HorizonQP, guess: np.ndarray, warm: np.ndarray | None) -> np.ndarray:
    """The rows of ``hqp`` the first QP solve starts with (a bool mask,
    :func:`~torquemin.methods.qp.solve_qp_screened`): those near binding at ``guess``
    (the linearisation point's accelerations, (K n,) [rad/s^2]) or active in ``warm``
    (the last step's multipliers, where it had as many rows;
    :func:`rows_near_binding`)."""
    return rows_near_binding(hqp.C @ guess, hqp.lower, hqp.upper, warm)


def relaxed_screened_rows(C: np.ndarray, lower: np.ndarray, upper: np.ndarray, size: int,
                          guess: np.ndarray, warm: np.ndarray | None) -> np.ndarray:
    """The rows of a relaxed QP (:func:`solve_horizon`: ``lower <= C (z, s) <= upper``,
    the accelerations ``z`` its first ``size`` columns) its first solve starts with
    (:func:`~torquemin.methods.qp.solve_qp_screened`): every row a slack column
    touches, and the hard rows (the box, the trust region, the torque rate, the limits
    kept hard) near binding at the linearisation point ``guess`` (K n,) [rad/s^2] or
    active in ``warm`` (the last relaxed QP of its kind's multipliers), as
    :func:`screened_rows`."""
    keep = rows_near_binding(C[:, :size] @ guess, lower, upper, warm)
    keep |= np.any(C[:, size:] != 0.0, axis=1)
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
    part (package docstring)."""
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
                  held: bool = False, screen_relaxed: bool = False
                  ) -> HorizonSolution | None:
    """Solve the horizon QP; relax the task (and, if need be, rest) when the box, the
    tube and rest cannot all hold; with ``rest_first``, rest stays hard in the relaxed
    QP while it can (package docstring). ``warm``: the multipliers of the last step's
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
    relaxed QP's objective (package docstring). ``screen_relaxed`` (with ``guess``): a
    relaxed QP too starts from its rows near binding (:func:`relaxed_screened_rows`)
    where they are at most :data:`RELAXED_SCREEN_SHARE` of its rows, as ``mpc`` does on
    a warm step, where ``guess`` is the last plan; at a cold start it is a local
    method's rollout, far from the relaxed plan, and screened from it panda_reach
    motions 25-40 took 75.7 s instead of 54.3, to the same torques."""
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
                # (all rows in DAQP's own set-up: on 101 relaxed QPs of 157 variables,
                # captured from a study motion, the factored form was slower at the
                # median, 7.0 against 5.8 ms; their Hessians, with the slacks' weights,
                # have condition numbers up to 1e10)
                H2, f3, C3, lower3, upper3, sense3 = columns.qp(
                    H, hqp.f, A, lower, upper, hqp.sense[keep],
                    scale * weights[cols[size:] - size])
                key = (kept, rest_soft, C3.shape)
                warm2 = (relaxed_warm or {}).get(key)
                # DAQP's optimum checked against its rows (package docstring), on a
                # warm step from the rows near binding where they are few enough
                screen = (relaxed_screened_rows(C3, lower3, upper3, size, guess, warm2)
                          if screen_relaxed and guess is not None else None)
                if screen is not None and screen.sum() > RELAXED_SCREEN_SHARE * screen.size:
                    screen = None
                sol2 = solve_qp_checked(H2, f3, C3, lower3, upper3, sense3, warm2,
                                        keep=screen)
                if sol2.optimal or (sol2.infeasible and not rest_soft):
                    break  # (with rest hard, infeasible: rest cannot hold; go on)
                # infeasible with rest soft: the next scaling only helps where DAQP
                # was wrong, which the row set's hard rows alone tell, far faster
                if sol2.infeasible and hard_rows_infeasible(A, lower, upper,
                                                            hqp.sense[keep], size):
                    break
            if sol2.optimal:
                break
        if sol2.optimal:
            break
    if not sol2.optimal and not soft_limits:
        return None
    if not sol2.optimal:
        raise NumericalBreakdown(f"the mpc horizon QP failed (DAQP exit flag "
                                 f"{sol.exitflag}; relaxed, {sol2.solver} exit flag "
                                 f"{sol2.exitflag})")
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
    the acceleration [rad/s^2] that gives it, where the relaxed solution leaves the box
    by round-off only (at most :data:`BOX_ROUNDOFF` of a joint's half range: DAQP's
    answers are checked to :data:`~torquemin.methods.qp.CHECK_TOL` [N m], Clarabel's
    tolerance is relative, 1e-8); else unchanged, so that a real breach stays
    visible."""
    lower = np.asarray(problem.robot.torque_lower, float)
    upper = np.asarray(problem.robot.torque_upper, float)
    clipped = np.clip(tau, lower, upper)
    change = np.abs(clipped - tau)
    if not change.any() or np.any(change > BOX_ROUNDOFF * 0.5 * (upper - lower)):
        return qdd, tau
    return np.linalg.solve(snap.M, clipped - snap.n), clipped
