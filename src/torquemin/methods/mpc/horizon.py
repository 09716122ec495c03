"""The condensed QP of one ``mpc`` step (:mod:`torquemin.methods.mpc`): the knot states
linear in the accelerations, the torques linearised along the plan, the hard torque box
and torque rate, the task's tube, rest past the end, the trust region, and the
acceleration and proximal terms of the objective."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Sequence

import numpy as np

from torquemin.core.model import Snapshot, dynamics_derivatives
from torquemin.core.problem import Problem
from torquemin.methods.mpc.knots import TIME_EPS, motion_over
from torquemin.methods.qp import EQUALITY


def tube_directions(m: int, sides: int) -> tuple[np.ndarray, float]:
    """``(D, c)``: the rows ``|D e| <= c tube`` describe the polygon inside the tube
    ``||e|| <= tube`` (package docstring); ``D`` is ``(p, m)``, ``c`` dimensionless."""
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
    (tau_j - tau_0) + sum_i Bp[j, i] a_i`` (package docstring)."""
    D = np.diff(times)
    below = np.tri(times.size, D.size, -1)
    Bv = below * D
    Bp = Bv * (times[:, None] - times[None, :-1] - 0.5 * D)
    return Bv, Bp


def horizon_qp(problem: Problem, snap: Snapshot, times: np.ndarray, nominal: np.ndarray,
               tube: float, tube_sides: int, tube_margin: float,
               spacing: float, block_first: bool = False, torque_rate: float = 0.0,
               previous_torque: np.ndarray | None = None,
               jumps: Sequence[float] = (), trust: float = 0.0) -> HorizonQP:
    """The QP of the package docstring at ``snap``, knots ``times`` [s], linearised about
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
    # + dtau/dq_i (q_i - qbar_i), the knot states linear in z (package docstring)
    tau_bar, Dq, Dv = derivatives_along(robot, q_bar, qd_bar, nominal)
    if motion_over(problem, times[0]):
        Dq[:] = 0.0  # the motion is over: the posture is kept (package docstring)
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


def regularised(hqp: HorizonQP, weight: float, proximal: float = 0.0,
                nominal: np.ndarray | None = None) -> HorizonQP:
    """``hqp`` with ``weight`` times the mean diagonal of its torque Hessian added on
    the accelerations, each interval's in proportion to its length: ``min sum_i D_i
    (||tau_i||^2 + eps ||a_i||^2)``, and ``proximal`` times it on their distance from
    the linearisation point ``nominal`` (K, n) [rad/s^2], ``+ sum_i D_i rho ||a_i -
    abar_i||^2`` (package docstring; both 0: ``hqp`` itself)."""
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
