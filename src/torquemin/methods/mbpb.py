"""MBPB, MBPBD and MBPBR: the MBP problem with the torque box as hard constraints, solved as a
small dense QP every step (the report's "future work": MTNB's bounds with MBP's preview).

The variables are the joint accelerations at the current sample and at
``preview_samples`` previewed ones, ``z = (qdd_0, qdd_1, ..., qdd_N)`` [rad/s^2], with the
LQ approximations of MBP (spec, "MBP"): sample ``j`` is at ``t_k + j T``,
``T = preview_steps * dt``, its model at ``q_j = q_k + qd_k j T`` with the current
velocity, its velocity ``v_j = qd_k + T (qdd_0 + ... + qdd_{j-1})`` and

    tau_j = M_j qdd_j + S_j v_j + g_j,
    task row j:  J_j qdd_j + (J_j - J_{j-1}) / T * v_j = xdd_d(t_k + j T)   (j >= 1),
    task row 0:  J_k qdd_0 = xdd_k - h_k                                      (feedback).

With one preview sample this is exactly MBP (the problem is built by
:func:`torquemin.methods.preview.preview_qp` and extended sample by sample). The objective is
``0.5 (w_k ||tau_0 - tau_D,0||^2 + sum_j (w_+ / N) ||tau_j - tau_D,j||^2)`` with the
momentum-damping target ``tau_D,j = -d M_j v_j`` (``d = 0`` for ``mbpb``; MBPD's
substitution ``S -> S + d M``, report eq. 28). ``null_space_damping`` ``d_N`` [1/s]
adds the target ``-d_N M_j P_j v_j`` at the current and every previewed sample, with
``P = I - M^-1 J^T (J M^-1 J^T)^-1 J`` the inertia-weighted null-space projector: it
damps only the self-motion, not the momentum the task itself needs.
``terminal_rest_weight`` ``w_r`` (dimensionless, relative to ``w_+ / N``) adds, for the
previewed velocities ``v_j`` at ``t_k + j T`` (``j = 1 .. N + 1``) that lie past the end
of the motion ``T_f`` (where the reference is at rest), the penalty
``w_r (w_+ / N) ||M_j v_j / T||^2`` -- the torque [N m] that would stop ``v_j`` within
one preview interval -- ramped in linearly over one interval (see
:func:`_add_terminal_rest`). It uses only the reference, which the preview already sees.

Constraints:

* the current torque box, always hard: ``tau- - n_k <= M_k qdd_0 <= tau+ - n_k``;
* the box on every previewed torque ``tau_j`` (with its true ``S_j``), hard, when
  ``bound_preview`` (default; a softened preview box -- a penalised slack -- was tried,
  behaved as the hard one on ``long`` and worse on ``short``, and was dropped: README);
* the task rows as equalities;
* on a robot with joint limits (``joint_limits``, default on; none on the report's arm),
  the rows of :mod:`torquemin.methods.limits` on the current acceleration, hard: the
  next velocity inside ``velocity_fraction`` of its box, the next position inside the
  position box shrunk by ``position_margin`` [rad], and the braking (viability) bound
  with ``max_deceleration`` [rad/s^2] (Del Prete, IEEE RA-L 2018), the tightest of the
  three per joint.

``rest_weight`` (mbpbr: 100) adds past the end of the motion the null-space rest term of
:func:`_add_rest_posture`, so that the self-motion stops against gravity instead of
drifting.

When that QP has no solution (the box and the task cannot both hold), a second QP puts a
slack ``s`` [m/s^2 for a position task] on every task row, ``A z + s = b``, penalised far
above the torque cost (the current row's slack 1000 times more than the previewed ones),
keeps every box hard (so the applied torque stays inside the box), reports
``INFEASIBLE_RELAXED`` and records the current row's slack in ``Step.task_slack``. With
joint limits, should that fail too (the limits and the torque box conflict after a
state that was not viable, e.g. on another plant), a third QP also puts a slack on the
limit rows, 1000 times costlier than the task's, the torque box still hard.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from torquemin.core.model import Snapshot
from torquemin.core.problem import Problem
from torquemin.core.step import Status, Step
from torquemin.errors import NumericalBreakdown
from torquemin.methods import fast, fast_urdf
from torquemin.core.model import has_limits
from torquemin.methods.base import (MAX_PREVIEW_SAMPLES, MAX_PREVIEW_STEPS,
                                    ControlFunction, Method, StepFunction, require)
from torquemin.methods.limits import LimitRows, on_samples, robot_limit_rows
from torquemin.methods.preview import PreviewQP, preview_qp
from torquemin.methods.qp import EQUALITY, QPSolution, box_status, require_daqp, solve_qp

#: Penalty on the current task row's slack, relative to the mean diagonal of the torque
#: Hessian (units: see the module docstring); the previewed rows' slack costs
#: ``PREVIEW_SLACK_WEIGHT`` times that.
TASK_SLACK_WEIGHT = 1e6
PREVIEW_SLACK_WEIGHT = 1e-3
#: DAQP's exit flag at its iteration limit, and the relative Tikhonov term of the retry
#: (:func:`_solve`).
ITERATION_LIMIT_FLAG = -4
REGULARISATION = 1e-6
#: Penalty on a joint-limit row's slack (only when the limits cannot hold: stage 3 of
#: :func:`solve_bounded_preview`), relative to the current task row's.
LIMIT_SLACK_WEIGHT = 1e3


@dataclass(frozen=True)
class BoundedPreviewQP:
    """The bounded preview problem at one state (see the module docstring).

    ``F, e``: the objective ``0.5 ||F z + e||^2``; ``A z = b``: the task rows;
    ``C z`` in ``[lower, upper]``: the torque rows, ``C[:n]`` the current torque's;
    ``previews``: the model at each previewed sample; ``horizon``: ``T`` [s];
    ``limits``: the joint position and velocity rows on the current acceleration
    (:mod:`torquemin.methods.limits`), or ``None``.
    """

    F: np.ndarray
    e: np.ndarray
    A: np.ndarray
    b: np.ndarray
    C: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    previews: tuple[Snapshot, ...]
    horizon: float
    limits: LimitRows | None = None

    def torques(self, z: np.ndarray, snap: Snapshot) -> np.ndarray:
        """``(N + 1, n)`` torques ``tau_j = M_j qdd_j + S_j v_j + g_j`` [N m] of the
        accelerations ``z`` (``tau_0`` the applied one)."""
        n = snap.q.size
        qdd = z.reshape(-1, n)
        out = [snap.M @ qdd[0] + snap.n]
        velocity = snap.qd.copy()
        for j, p in enumerate(self.previews, start=1):
            velocity = velocity + self.horizon * qdd[j - 1]
            out.append(p.M @ qdd[j] + p.S @ velocity + p.g)
        return np.vstack(out)


def bounded_preview_qp(problem: Problem, snap: Snapshot, t: float, preview_steps: int,
                       preview_samples: int, weight_current: float, weight_future: float,
                       damping: float, bound_preview: bool,
                       null_space_damping: float = 0.0,
                       terminal_rest_weight: float = 0.0,
                       build_preview: Callable[..., PreviewQP] = preview_qp,
                       limits: LimitRows | None = None,
                       rest: tuple[float, float, float] | None = None) -> BoundedPreviewQP:
    """Build the problem of the module docstring at ``snap``, time ``t`` [s].
    ``build_preview`` builds its first two samples, MBP's problem (the numpy
    :func:`~torquemin.methods.preview.preview_qp`, or its compiled twin). ``limits``:
    the joint-limit rows on the current acceleration (kept hard); ``rest``:
    ``(weight, damping [1/s], stiffness [1/s^2])`` of the null-space rest term past the
    end of the motion (:func:`_add_rest_posture`)."""
    n, m = snap.q.size, snap.J.shape[0]
    N = preview_samples
    wf = weight_future / N
    base = build_preview(problem, snap, t, preview_steps, weight_current, wf, damping)
    T = base.horizon
    previews = [base.preview]
    size = n * (N + 1)
    if null_space_damping:
        base = _add_null_space_damping(base, snap, null_space_damping, weight_current, wf)
    if N == 1:
        F, e, A, b = base.F, base.e, base.A, base.b
    else:
        F = np.zeros((size, size))
        F[:2 * n, :2 * n] = base.F
        e = np.zeros(size)
        e[:2 * n] = base.e
        A = np.zeros((m * (N + 1), size))
        A[:2 * m, :2 * n] = base.A
        b = np.zeros(m * (N + 1))
        b[:2 * m] = base.b
        sw = np.sqrt(wf)
        robot = problem.robot
        for j in range(2, N + 1):
            p = robot.snapshot(snap.q + snap.qd * (j * T), snap.qd)
            Sd = p.S + damping * p.M
            if null_space_damping:
                Sd = Sd + null_space_damping * null_space_inertia(p)
            rows = slice(j * n, (j + 1) * n)
            for i in range(j):
                F[rows, i * n:(i + 1) * n] = (sw * T) * Sd
            F[rows, rows] = sw * p.M
            e[rows] = sw * (Sd @ snap.qd + p.g)
            dJ = p.J - previews[-1].J
            trow = slice(j * m, (j + 1) * m)
            for i in range(j):
                A[trow, i * n:(i + 1) * n] = dJ
            A[trow, rows] = p.J
            _, _, xdd_j = problem.reference(t + j * T)
            b[trow] = xdd_j - dJ @ snap.qd / T
            previews.append(p)
    if terminal_rest_weight:
        F, e = _add_terminal_rest(problem, snap, t, T, F, e, previews,
                                  terminal_rest_weight * wf)
    if rest is not None and rest[0] > 0:
        F, e = _add_rest_posture(problem, snap, t, T, F, e, rest[0] * weight_current,
                                 rest[1], rest[2])
    robot = problem.robot
    lo, hi = np.asarray(robot.torque_lower, float), np.asarray(robot.torque_upper, float)
    count = N + 1 if bound_preview else 1
    C = np.zeros((n * count, size))
    lower = np.empty(n * count)
    upper = np.empty(n * count)
    C[:n, :n] = snap.M
    lower[:n], upper[:n] = lo - snap.n, hi - snap.n
    for j in range(1, count):
        p = previews[j - 1]
        rows = slice(j * n, (j + 1) * n)
        for i in range(j):
            C[rows, i * n:(i + 1) * n] = T * p.S
        C[rows, rows] = p.M
        offset = p.S @ snap.qd + p.g
        lower[rows], upper[rows] = lo - offset, hi - offset
    if limits is not None and limits.count == 0:
        limits = None
    return BoundedPreviewQP(F=F, e=e, A=A, b=b, C=C, lower=lower, upper=upper,
                            previews=tuple(previews), horizon=T, limits=limits)


def _add_rest_posture(problem: Problem, snap: Snapshot, t: float, T: float,
                      F: np.ndarray, e: np.ndarray, weight: float, damping: float,
                      stiffness: float) -> tuple[np.ndarray, np.ndarray]:
    """The null-space rest term past the end of the motion ``T_f``: the row
    ``sqrt(weight r) m P (qdd_0 + d qd + k (q - q_0))`` [N m], penalised like a torque.
    ``P = I - J#_M J`` is the inertia-weighted null-space projector, ``m = tr(M) / n``
    [kg m^2] the mean joint inertia (so that a light wrist joint's self-motion is stopped
    as firmly as a heavy one's: weighting by ``M`` itself would leave a joint of 1e-4
    kg m^2 spinning), ``q_0`` the robot's start configuration, the posture anchor
    (``k = 0`` by default: no anchor, the self-motion stops where it is), ``d`` [1/s],
    ``k`` [1/s^2]. It asks the self-motion for the acceleration of a damped spring, so
    that it comes to rest at a fixed point instead of drifting where the torque cost
    pulls it (gravity); the task rows keep the task part. ``r = min(1, (t - T_f) / T)``
    ramps it in over one preview interval ``T`` [s]."""
    duration = getattr(problem.trajectory, "duration", None)
    if duration is None or t <= duration:
        return F, e
    ramp = min(1.0, (t - duration) / T)
    n = snap.q.size
    P = np.linalg.solve(snap.M, null_space_inertia(snap))
    scaled = (np.sqrt(weight * ramp) * float(np.trace(snap.M)) / n) * P
    row = np.zeros((n, F.shape[1]))
    row[:, :n] = scaled
    anchor = np.asarray(problem.robot.q0, float)
    rhs = scaled @ (damping * snap.qd + stiffness * (snap.q - anchor))
    return np.vstack([F, row]), np.concatenate([e, rhs])


def null_space_inertia(snap: Snapshot) -> np.ndarray:
    """``M P`` with ``P = I - J#_M J`` the inertia-weighted null-space projector,
    ``J#_M = M^-1 J^T (J M^-1 J^T)^-1``: ``M P = M - J^T (J M^-1 J^T)^-1 J``
    [kg m^2]. ``-d M P qd`` damps only the self-motion, not the task's momentum."""
    MinvJt = np.linalg.solve(snap.M, snap.J.T)
    return snap.M - snap.J.T @ np.linalg.solve(snap.J @ MinvJt, snap.J)


def _add_null_space_damping(base: PreviewQP, snap: Snapshot, d: float, wk: float,
                            wf: float) -> PreviewQP:
    """The null-space damping target ``-d M P v`` at the current and the first
    previewed sample, added to MBP's ``(F, e)``."""
    n = snap.q.size
    F, e = base.F.copy(), base.e.copy()
    MP_k, MP_p = null_space_inertia(snap), null_space_inertia(base.preview)
    e[:n] += np.sqrt(wk) * d * (MP_k @ snap.qd)
    F[n:, :n] += (np.sqrt(wf) * base.horizon * d) * MP_p
    e[n:] += np.sqrt(wf) * d * (MP_p @ snap.qd)
    return dataclasses.replace(base, F=F, e=e)


def _add_terminal_rest(problem: Problem, snap: Snapshot, t: float, T: float,
                       F: np.ndarray, e: np.ndarray, previews: Sequence[Snapshot],
                       weight: float) -> tuple[np.ndarray, np.ndarray]:
    """Rest rows for the previewed velocities past the end of the motion.

    The velocity at ``t + j T`` is ``v_j = qd_k + T (qdd_0 + ... + qdd_{j-1})``,
    ``j = 1 .. N + 1`` (``N + 1``: after the last previewed acceleration acted for
    ``T``). Where ``t + j T >= T_f`` the reference is at rest, and the row
    ``sqrt(weight r_j) M_j v_j / T`` [N m] -- the torque that would stop ``v_j`` within
    one preview interval -- is penalised like a torque; ``r_j = min(1, (t + j T - T_f)
    / T)`` ramps it in over one interval, so the torque does not jump when it appears.
    """
    duration = getattr(problem.trajectory, "duration", None)
    if duration is None:
        return F, e
    n = snap.q.size
    N = len(previews)
    rows, rhs = [], []
    for j in range(1, N + 2):
        ramp = (t + j * T - duration) / T
        if ramp <= 0:
            continue
        M = previews[min(j, N) - 1].M
        sw = np.sqrt(weight * min(1.0, ramp))
        row = np.zeros((n, F.shape[1]))
        for i in range(j):
            row[:, i * n:(i + 1) * n] = sw * M
        rows.append(row)
        rhs.append(sw * (M @ snap.qd) / T)
    if not rows:
        return F, e
    return np.vstack([F, *rows]), np.concatenate([e, *rhs])


@dataclass(frozen=True)
class BoundedSolution:
    """What :func:`solve_bounded_preview` found: ``z`` the accelerations, ``task_slack``
    the slack of every task row (zero unless relaxed), the QP's solution and status."""

    z: np.ndarray
    task_slack: np.ndarray
    status: Status
    qp: QPSolution
    relaxed: bool


def solve_bounded_preview(bqp: BoundedPreviewQP, n: int) -> BoundedSolution:
    """Solve the bounded preview QP; relax the task rows when the box and the task
    cannot both hold. ``n`` is the number of joints."""
    F, e, A, b, C = bqp.F, bqp.e, bqp.A, bqp.b, bqp.C
    size, tasks = F.shape[1], A.shape[0]
    H = F.T @ F
    f = F.T @ e
    limits = bqp.limits
    if limits is not None:  # the joint-limit rows after the torque rows
        C = np.vstack([C, on_samples(limits, size)])
        box_lower = np.concatenate([bqp.lower, limits.lower])
        box_upper = np.concatenate([bqp.upper, limits.upper])
    else:
        box_lower, box_upper = bqp.lower, bqp.upper
    rows = C.shape[0]
    lower = np.concatenate([b, box_lower])
    upper = np.concatenate([b, box_upper])
    sense = np.zeros(tasks + rows, dtype=np.intc)
    sense[:tasks] = EQUALITY
    limits_hold = limits is None or limits.feasible
    sol = None
    if limits_hold:
        # stage 1: the task exactly
        sol = _solve(H, f, np.vstack([A, C]), lower, upper, sense)
        if sol.optimal:
            return BoundedSolution(z=sol.z, task_slack=np.zeros(tasks),
                                   status=box_status(sol.multipliers, tasks), qp=sol,
                                   relaxed=False)
    # stage 2: a heavily penalised slack s on every task row, A z + s = b; the boxes
    # stay hard (always feasible without joint limits: each sample's acceleration is
    # then free)
    m = tasks // (size // n)
    weight = TASK_SLACK_WEIGHT * float(np.trace(H)) / size
    slack_weights = np.full(tasks, weight * PREVIEW_SLACK_WEIGHT)
    slack_weights[:m] = weight
    sol2 = None
    if limits_hold:
        sol2 = _solve_with_slack(H, f, A, C, lower, upper, sense, slack_weights, ())
    if sol2 is None or not sol2.optimal:
        # stage 3 (only with joint limits, which can conflict with the torque box or
        # each other after a non-viable state): slack also on the limit rows, far
        # costlier than the task's; the torque box stays hard. Should DAQP fail on it,
        # the limit rows are dropped for this step (the torque box and the task slack
        # of stage 2 alone, always feasible)
        if limits is None:
            assert sol is not None and sol2 is not None  # no limits: both stages ran
            raise NumericalBreakdown(f"the bounded preview QP failed (DAQP exit flag "
                                     f"{sol.exitflag}, relaxed {sol2.exitflag})")
        limit_rows = np.arange(rows - limits.count, rows) + tasks
        limit_weights = np.full(limits.count, weight * LIMIT_SLACK_WEIGHT)
        sol2 = _solve_with_slack(H, f, A, C, lower, upper, sense,
                                 np.concatenate([slack_weights, limit_weights]), limit_rows)
        if not sol2.optimal:
            # last resort: the torque box alone (the limit rows dropped for this step)
            torque_rows = tasks + rows - limits.count
            sol2 = _solve_with_slack(H, f, A, C[:rows - limits.count],
                                     lower[:torque_rows], upper[:torque_rows],
                                     sense[:torque_rows], slack_weights, ())
        if not sol2.optimal:
            raise NumericalBreakdown(f"the bounded preview QP failed with relaxed joint "
                                     f"limits (DAQP exit flag {sol2.exitflag})")
    return BoundedSolution(z=sol2.z[:size], task_slack=sol2.z[size:size + tasks],
                           status=Status.INFEASIBLE_RELAXED, qp=sol2, relaxed=True)


def _solve_with_slack(H: np.ndarray, f: np.ndarray, A: np.ndarray, C: np.ndarray,
                      lower: np.ndarray, upper: np.ndarray, sense: np.ndarray,
                      weights: np.ndarray, slack_rows: ArrayLike) -> QPSolution:
    """The QP with a slack on every task row and on the constraint rows ``slack_rows``
    (indices into the stacked ``[A; C]``), penalised ``0.5 sum w_i s_i^2``."""
    size, tasks, rows = H.shape[0], A.shape[0], C.shape[0]
    slack_rows = np.concatenate([np.arange(tasks), np.asarray(slack_rows, int)])
    k = slack_rows.size
    total = size + k
    H2 = np.zeros((total, total))
    H2[:size, :size] = H
    H2[size:, size:] = np.diag(weights)
    C2 = np.zeros((tasks + rows, total))
    C2[:tasks, :size] = A
    C2[tasks:, :size] = C
    C2[slack_rows, size + np.arange(k)] = 1.0
    return _solve(H2, np.concatenate([f, np.zeros(k)]), C2, lower, upper, sense)


def _solve(H: np.ndarray, f: np.ndarray, C: np.ndarray, lower: np.ndarray,
           upper: np.ndarray, sense: np.ndarray) -> QPSolution:
    """DAQP on the QP; should it stop at its iteration limit (an ill-conditioned ``H``:
    a wrist joint of 1e-4 kg m^2 gives its acceleration almost no torque cost), once
    more with ``H + REGULARISATION * mean(diag H) I``."""
    sol = solve_qp(H, f, C, lower, upper, sense)
    if sol.exitflag != ITERATION_LIMIT_FLAG:
        return sol
    eps = REGULARISATION * float(np.trace(H)) / H.shape[0]
    return solve_qp(H + eps * np.eye(H.shape[0]), f, C, lower, upper, sense)


class MBPB(Method):
    """Bounded model-based preview: MBP's torque-norm preview with the torque box as
    hard constraints on the current (and the previewed) torques, one QP per step."""

    name = "mbpb"
    description = ("Bounded MBP: MBP's preview with the torque box as hard constraints, "
                   "a QP (DAQP) per step")
    has_future_torque = True
    has_task_slack = True

    @dataclass(frozen=True)
    class Params:
        preview_steps: int = 100  # p: spacing of the preview samples, T = p dt
        preview_samples: int = 1  # N: previewed samples at t + T, ..., t + N T
        weight_current: float = 1.0  # w_k
        weight_future: float = 1.0  # w_+, shared by the N previewed samples
        bound_preview: bool = True  # the box also on the previewed torques (hard)
        damping: float = 0.0  # d [1/s]: momentum damping target -d M v (MBPD's)
        null_space_damping: float = 0.0  # [1/s]: self-motion damping target -d M P v
        # w_r (dimensionless, relative to w_+ / N): penalty on the previewed velocities
        # past the end of the motion, ||M_j v_j / T||^2 [N^2 m^2] (module docstring)
        terminal_rest_weight: float = 0.0
        # the robot's joint position and velocity limits as hard constraints
        # (torquemin.methods.limits); no effect on a robot without them
        joint_limits: bool = True
        max_deceleration: float = 5.0  # A [rad/s^2] of the braking (viability) bound
        velocity_fraction: float = 0.95  # the velocity box used, of the limits
        position_margin: float = 0.01  # [rad] the position box shrunk on each side
        # null-space rest past the end of the motion: weight (dimensionless, relative
        # to w_k) of || m P (qdd + d qd + k (q - q0)) ||^2 [N^2 m^2], m = tr(M) / n
        rest_weight: float = 0.0
        rest_damping: float = 20.0  # d [1/s]
        rest_stiffness: float = 0.0  # k [1/s^2], anchor: the start configuration

    def validate(self) -> None:
        p = self.params
        require(p.max_deceleration > 0, self.name, "max_deceleration must be > 0 [rad/s^2]")
        require(0 < p.velocity_fraction <= 1, self.name,
                "velocity_fraction must be in (0, 1]")
        require(p.position_margin >= 0, self.name, "position_margin must be >= 0 [rad]")
        require(p.rest_weight >= 0 and p.rest_damping >= 0 and p.rest_stiffness >= 0,
                self.name, "rest_weight, rest_damping and rest_stiffness must be >= 0")
        require(p.preview_steps >= 1, self.name, "preview_steps must be >= 1")
        require(p.preview_samples >= 1, self.name, "preview_samples must be >= 1")
        require(p.preview_samples <= MAX_PREVIEW_SAMPLES, self.name,
                f"preview_samples must be <= {MAX_PREVIEW_SAMPLES} (the QP grows with it)")
        require(p.preview_steps <= MAX_PREVIEW_STEPS, self.name,
                f"preview_steps must be <= {MAX_PREVIEW_STEPS:.0e}")
        require(p.weight_current > 0 and p.weight_future > 0, self.name,
                "weights must be > 0")
        require(p.terminal_rest_weight >= 0, self.name,
                "terminal_rest_weight must be >= 0 (dimensionless)")
        require(p.damping >= 0 and p.null_space_damping >= 0, self.name,
                "damping and null_space_damping must be >= 0 [1/s]")

    def build(self, problem: Problem, snap: Snapshot, t: float,
              build_preview: Callable[..., PreviewQP] = preview_qp) -> BoundedPreviewQP:
        """The QP of this step (for tests and inspection)."""
        p = self.params
        limits = None
        if p.joint_limits and has_limits(problem.robot):
            limits = robot_limit_rows(problem.robot, snap, problem.dt, p.max_deceleration,
                                      p.velocity_fraction, p.position_margin)
        return bounded_preview_qp(problem, snap, t, p.preview_steps, p.preview_samples,
                                  p.weight_current, p.weight_future, p.damping,
                                  p.bound_preview, p.null_space_damping,
                                  p.terminal_rest_weight, build_preview, limits,
                                  (p.rest_weight, p.rest_damping, p.rest_stiffness))

    def _numpy_step(self, ctx: fast.FastContext | None) -> StepFunction:
        """The numpy step (MBP's two samples built by the planar kernel where ``ctx``
        says it applies): what the compiled paths fall back to when the task, the box
        and the joint limits cannot all hold (the relaxed stages)."""
        if ctx is None:
            return self.reference_step
        builder = fast.preview_problem_builder(ctx)

        def general(problem: Problem, snap: Snapshot, t: float) -> Step:
            return self._solve(self.build(problem, snap, t, builder), snap)

        return general

    def compiled_step(self, problem: Problem) -> StepFunction | None:
        """The QP built and solved (DAQP's C function) in one kernel call, every
        option and the joint limits included: on a planar line with the previewed
        models computed in the kernel, on any other robot from ``robot.snapshot``.
        The relaxed stages (the task, the box and the limits cannot all hold) run the
        numpy code. Without DAQP's C binding (:func:`torquemin.kernels.daqp_binding`):
        on a planar line MBP's two samples built by a kernel and the rest in numpy,
        elsewhere the reference."""
        require_daqp()  # the C binding loads daqp's library without importing it
        ctx = fast.planar_line_context(problem)
        general = self._numpy_step(ctx)
        if ctx is None:
            return fast.bounded_preview_step_any_robot(problem, self.params, general)
        return fast.bounded_preview_step(ctx, self.params, general) or general

    def compiled_control(self, problem: Problem) -> ControlFunction | None:
        """On a planar line: the planar model, the QP and DAQP's solve in one kernel
        call (:func:`torquemin.methods.fast.bounded_preview_control`); on a URDF robot
        following a line (a planar or position task): the Pinocchio calls and one
        kernel per previewed sample
        (:func:`torquemin.methods.fast_urdf.bounded_preview_control`)."""
        require_daqp()
        ctx = fast.planar_line_context(problem)
        if ctx is None:
            urdf = fast_urdf.line_context(problem)
            return None if urdf is None else fast_urdf.bounded_preview_control(
                urdf, self.params, self.reference_step)
        return fast.bounded_preview_control(ctx, self.params, self._numpy_step(ctx))

    def reference_step(self, problem: Problem, snap: Snapshot, t: float) -> Step:
        return self._solve(self.build(problem, snap, t), snap)

    @staticmethod
    def _solve(bqp: BoundedPreviewQP, snap: Snapshot) -> Step:
        n = snap.q.size
        sol = solve_bounded_preview(bqp, n)
        z = sol.z
        qdd = z[:n]
        plus = bqp.previews[0]
        tau_future = plus.M @ z[n:2 * n] + plus.S @ (snap.qd + bqp.horizon * qdd) + plus.g
        m = snap.J.shape[0]
        return Step(qdd=qdd, tau=snap.M @ qdd + snap.n, status=sol.status,
                    tau_future=tau_future, task_slack=sol.task_slack[:m])


class MBPBD(MBPB):
    """MBPB with MBP's momentum damping (report eq. 28) at every sample."""

    name = "mbpbd"
    description = "Bounded MBP with momentum damping at every sample"

    @dataclass(frozen=True)
    class Params(MBPB.Params):
        damping: float = 10.0  # d [1/s] in D = d I (the report's MBPD value)


class MBPBR(MBPB):
    """MBPB brought to rest: self-motion (null-space) damping and a rest penalty on the
    previewed velocities past the end of the motion, no whole-momentum damping, the
    previewed torque weighted twice the current one, and past the end of the motion a
    null-space rest term that stops the self-motion against gravity. The variant that meets the
    bounded-and-stable goal on the report's scenarios at the lowest torque found (README,
    "Bounded and stable: mbpb"; its values were tuned on those two motions)."""

    name = "mbpbr"
    description = ("Bounded MBP brought to rest: self-motion damping and a rest penalty "
                   "past the end of the motion")

    @dataclass(frozen=True)
    class Params(MBPB.Params):
        weight_future: float = 2.0  # w_+ (dimensionless), shared by the N samples
        null_space_damping: float = 6.0  # [1/s]: self-motion damping target -d M P v
        terminal_rest_weight: float = 20.0  # w_r, dimensionless (module docstring)
        # past the end of the motion: the self-motion to rest, || m P (qdd + d qd) ||^2
        # weighted 100 times the current torque (dimensionless); d = rest_damping
        rest_weight: float = 100.0
