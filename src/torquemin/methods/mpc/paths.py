"""The numpy and the compiled pieces of an ``mpc`` step (:mod:`torquemin.methods.mpc`),
with the same methods: :class:`NumpyHorizon` (the reference path) and
:class:`CompiledHorizon` (numba kernels), to rounding the same QP."""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Sequence

import numpy as np

from torquemin import kernels
from torquemin.core.model import Snapshot, limits_of
from torquemin.core.problem import Problem
from torquemin.core.trajectories import BangBangLine, QuinticLine
from torquemin.methods import fast
from torquemin.methods.mpc.horizon import (HorizonQP, condensed_maps, derivatives_along,
                                          horizon_qp, proximal_weight, regularised,
                                          trust_rows, tube_directions, with_trust)
from torquemin.methods.mpc.joint_limits import ahead_limit_rows, with_joint_limits
from torquemin.methods.mpc.knots import KNOT_GROWTH, TIME_EPS, knot_times
from torquemin.methods.mpc.nominal import shifted_nominal
from torquemin.methods.qp import EQUALITY


class NumpyHorizon:
    """The numpy pieces of the mpc step for one problem (the reference path):
    :meth:`knots` :func:`knot_times`, :meth:`shifted` :func:`shifted_nominal`,
    :meth:`build` :func:`horizon_qp` (without the trust region and the joint limits)
    and :meth:`moved` the largest joint move [rad] of a plan at the knots;
    :class:`CompiledHorizon` has the same methods. ``spacing`` [s]: the knots' (default
    ``params.knot_spacing``; ``relaxed_spacing`` on a finer step), which changes the
    grid only: the tube's margin and the rest slack's scale keep ``knot_spacing``."""

    def __init__(self, problem: Problem, params: Any, spacing: float | None = None) -> None:
        self.problem, self.params = problem, params
        self.spacing = float(params.knot_spacing if spacing is None else spacing)

    def jumps(self, breakpoints: Sequence[float]) -> np.ndarray:
        """The times [s] where the reference acceleration jumps: ``breakpoints`` and the
        end of the motion."""
        return np.array([*breakpoints, self.problem.trajectory.duration], dtype=float)

    def knots(self, t: float, breakpoints: Sequence[float]) -> np.ndarray:
        """:func:`knot_times` [s] at ``t`` [s] with the method's parameters."""
        p, problem = self.params, self.problem
        return knot_times(t, problem.dt, problem.trajectory.duration, self.spacing,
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
    numpy assembly took 2.6 of a step's 6.8 ms). ``spacing``: :class:`NumpyHorizon`'s
    (the fused step, :meth:`MPC._fused_step`, is for ``knot_spacing``'s grid only)."""

    def __init__(self, problem: Problem, params: Any, kind: int | None,
                 spacing: float | None = None) -> None:
        self.kernels = kernels.compiled()
        self.problem, self.params, self.kind = problem, params, kind
        self.spacing = float(params.knot_spacing if spacing is None else spacing)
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
    def of(cls, problem: Problem, params: Any,
           spacing: float | None = None) -> "CompiledHorizon | None":
        """The compiled pieces for ``problem`` (knots at ``spacing``, default
        ``knot_spacing``), or ``None`` without the compiled kernels (no numba, or the
        reference path asked for)."""
        if not kernels.enabled():
            return None
        if fast.planar_line_context(problem) is not None:
            trajectory = type(problem.trajectory)
            for line, kind in LINE_KINDS:
                if issubclass(trajectory, line) and trajectory.timing is line.timing:
                    return cls(problem, params, kind, spacing)
        return cls(problem, params, None, spacing)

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
            float(t), self.dt, self.duration, self.spacing, float(p.rest_knots),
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
