"""The ``mpc`` method (:mod:`torquemin.methods.mpc`): its parameters, the step (the cold
start or the shifted plan, the QP solves, the plan kept for the next step) and the fused
compiled step."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from torquemin import kernels
from torquemin.core.model import Snapshot, has_limits
from torquemin.core.problem import Problem
from torquemin.core.step import Status, Step
from torquemin.errors import NumericalBreakdown
from torquemin.methods.base import ControlFunction, Method, StepFunction, require
from torquemin.methods.mbpb import MBPBR
from torquemin.methods.mpc.horizon import HorizonQP
from torquemin.methods.mpc.knots import TIME_EPS, motion_over, reference_breakpoints
from torquemin.methods.mpc.nominal import following_nominal
from torquemin.methods.mpc.paths import CompiledHorizon, NumpyHorizon
from torquemin.methods.mpc.solve import (ACTIVE_MULTIPLIER, SCREEN_BAND, HorizonSolution,
                                         RelaxedWarm, into_the_box, solve_horizon)
from torquemin.methods.mtn import MTND
from torquemin.methods.qp import (ACTIVE, EQUALITY, LOWER, OPTIMAL_FLAGS, PRIMAL_TOL,
                                  require_clarabel)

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
#: The local methods a cold start can follow (``MPC.Params.cold_start``); ``None``:
#: the least joint acceleration (:func:`following_nominal`).
COLD_STARTS: dict[str, type[Method] | None] = {"mtnd": MTND, "mbpbr": MBPBR, "pinv": None}
#: ``cold_start = "best"``: each of these, the plan with the least predicted cost kept.
BEST_OF = ("pinv", "mtnd", "mbpbr")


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
    # the steps up to this time [s] use the knots at ``relaxed_spacing`` (MPC.Params)
    fine_until: float = -math.inf


class MPC(Method):
    """Receding-horizon torque-optimal control over the rest of the motion: one QP per
    step (real-time iteration), the torque box hard at every knot, the task a tube
    [m] around the reference, rest past the end (package docstring)."""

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
        # [s]: for relaxed_hold [s] after a step of the motion (not of a hold) whose
        # QP was relaxed with the task still held (not rest first), the knots at this
        # spacing in place of knot_spacing (the grid only: the tube's margin and the
        # rest slack's scale keep knot_spacing); 0, or not below knot_spacing: none.
        # 0.01 since 2026-12-25 (0 before): on every study where it changed an outcome
        # it met the goal on more feasible motions and on none fewer (the untouched
        # seed 20261231: 135 of 139 against 133), for 1.5-1.9 times a study's time,
        # all of it on relaxed stretches (docs/studies.md, "Finer knots after a
        # relaxed step, the default")
        relaxed_spacing: float = 0.01
        relaxed_hold: float = 0.05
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
        # the xArm7's wrist, otherwise chatters and spins; package docstring). 1e-4
        # since 2026-12-22 (1e-3 held the 4-link arm's light distal links back: docs,
        # Studies at scale); a cold start's relaxed QPs take at least COLD_RELAXED_WEIGHT,
        # also at 0
        acceleration_weight: float = 1e-4
        # rho: sum_i D_i rho ||a_i - abar_i||^2, rho this times the same curvature: the
        # real-time iteration's step damped towards the linearisation point (without
        # it the xArm7's joints flipped their acceleration every other step; package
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
        # limit per 1 ms step, 80 % of stability.CHATTER_STEP (package docstring)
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
        require(p.relaxed_spacing >= 0 and p.relaxed_hold >= 0, self.name,
                "relaxed_spacing and relaxed_hold must be >= 0 [s] (relaxed_spacing 0: none)")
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
        return NumpyHorizon(problem, self.params, self._spacing(problem, t)).knots(
            t, self._breakpoints(problem))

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
        horizon = NumpyHorizon(problem, self.params, self._spacing(problem, t))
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
        """One step: the horizon QP (package docstring), numpy and DAQP."""
        require_clarabel()  # (DAQP's absence is said at the first QP: solve_qp)
        return self._step(NumpyHorizon(problem, self.params, self._spacing(problem, t)),
                          problem, snap, t)

    def _refines(self) -> bool:
        """Whether ``relaxed_spacing`` puts finer knots on a relaxed stretch: above 0
        and below ``knot_spacing`` (a spacing at or above it has nothing to refine)."""
        p = self.params
        return 0 < p.relaxed_spacing < p.knot_spacing

    def _spacing(self, problem: Problem, t: float) -> float:
        """The knots' spacing [s] of the step at ``t`` [s]: ``relaxed_spacing`` on a
        warm step of the motion within ``relaxed_hold`` of a relaxed one that kept the
        task, else ``knot_spacing``."""
        p = self.params
        self._breakpoints(problem)
        fine = (self._refines() and self._continues(problem, t)
                and t <= self._memory.fine_until + TIME_EPS and not motion_over(problem, t))
        return p.relaxed_spacing if fine else p.knot_spacing

    def compiled_step(self, problem: Problem) -> StepFunction | None:
        """With the compiled kernels: the knots, the shifted nominal and the horizon QP
        built by numba kernels (:class:`CompiledHorizon`; the model along the plan by the
        robot's own ``snapshot`` but on a planar arm following a plain line), the same
        QP as :func:`horizon_qp`, solved by the same :func:`solve_horizon`; without
        them ``None``."""
        horizons = self._compiled_horizons(problem)
        if horizons is None:
            return None
        horizon, fine = horizons

        def step(problem: Problem, snap: Snapshot, t: float) -> Step:
            if fine is not None and self._spacing(problem, t) != self.params.knot_spacing:
                return self._step(fine, problem, snap, t)
            fused = self._fused_step(horizon, problem, t, snap.q, snap.qd, snap)
            return fused[0] if fused is not None else self._step(horizon, problem, snap, t)

        return step

    def compiled_control(self, problem: Problem) -> ControlFunction | None:
        """On a planar arm following a plain line: :meth:`compiled_step`'s steps, the
        fused warm step with the model at the state in the same kernel call
        (``mpc_planar_control``: no snapshot); every other step (a run's first, a
        relaxed QP, the finer knots) from the robot's snapshot. Elsewhere ``None``."""
        horizons = self._compiled_horizons(problem)
        if horizons is None or horizons[0].kind is None:
            return None
        horizon, fine = horizons
        robot = problem.robot

        def control(q: np.ndarray, qd: np.ndarray, t: float) -> tuple[Step, np.ndarray]:
            if fine is None or self._spacing(problem, t) == self.params.knot_spacing:
                fused = self._fused_step(horizon, problem, t, q, qd, None)
                if fused is not None:
                    return fused
                snap = robot.snapshot(q, qd)
                return self._step(horizon, problem, snap, t), snap.x
            snap = robot.snapshot(q, qd)
            return self._step(fine, problem, snap, t), snap.x

        return control

    def _compiled_horizons(self, problem: Problem
                           ) -> tuple[CompiledHorizon, CompiledHorizon | None] | None:
        """The compiled pieces at ``knot_spacing`` and, where ``relaxed_spacing``
        refines, at that spacing; ``None`` without the compiled kernels."""
        require_clarabel()  # (DAQP's absence is said at the first QP: solve_qp)
        horizon = CompiledHorizon.of(problem, self.params)
        if horizon is None:
            return None
        fine = (CompiledHorizon.of(problem, self.params, self.params.relaxed_spacing)
                if self._refines() else None)
        return horizon, fine

    def _fused_step(self, horizon: "CompiledHorizon", problem: Problem, t: float,
                    q: np.ndarray, qd: np.ndarray, snap: Snapshot | None
                    ) -> tuple[Step, np.ndarray] | None:
        """The step of :meth:`_step` in one kernel call (``mpc_planar_step``: the same
        kernels in the same order) and the task value [m] at the state, where it can
        be: a planar arm on a plain line without joint limits, one QP per step, a warm
        step (not a run's first), and the QP solved as it stands. ``None`` elsewhere
        (then :meth:`_step` makes it; on a relaxed QP, from the start). ``snap``: the
        state's model, or ``None`` for the model computed in the same call
        (``mpc_planar_control``). On short the median step took 282 us through the
        pieces and 169 us in one call, on long 357 and 246 (SCREEN_BAND 0.5)."""
        p, mem = self.params, self._memory
        breakpoints = self._breakpoints(problem)
        binding = kernels.daqp_binding(PRIMAL_TOL)
        if (horizon.kind is None or mem.limited or p.iterations != 1 or SCREEN_BAND >= 1
                or binding is None or not self._continues(problem, t)):
            return None
        contiguous = np.ascontiguousarray
        q, qd = contiguous(q, dtype=np.float64), contiguous(qd, dtype=np.float64)
        n = q.size
        Dt, apothem = horizon.tube(2)
        warm = mem.multipliers if mem.multipliers is not None else np.zeros(0)
        rest = (mem.times, contiguous(mem.accelerations), horizon.knot_args, horizon.arm,
                horizon.start, horizon.displacement, horizon.kind, horizon.lower,
                horizon.upper, Dt, apothem, horizon.tube_args, p.block_first, True,
                contiguous(mem.torque, dtype=np.float64), horizon.jumps(breakpoints),
                horizon.breakpoint_array(breakpoints), EQUALITY, p.trust, SCREEN_BAND,
                warm, binding.address, binding.settings, ACTIVE, LOWER, PRIMAL_TOL,
                ACTIVE_MULTIPLIER, binding.linalg)
        if snap is None:
            times, z, lam, flag, first_active, tau, tau_future, x = (
                horizon.kernels.mpc_planar_control(float(t), q, qd, *rest))
        else:
            times, z, lam, flag, first_active, tau, tau_future = (
                horizon.kernels.mpc_planar_step(float(t), q, qd, contiguous(snap.M),
                                                contiguous(snap.S), contiguous(snap.g),
                                                *rest))
            x = snap.x
        if flag not in OPTIMAL_FLAGS:
            return None
        qdd = z[:n].copy()
        mem.t, mem.times, mem.accelerations = t, times, z.reshape(-1, n)
        mem.torque, mem.multipliers, mem.slack = tau, lam, 0.0
        return (Step(qdd=qdd, tau=tau,
                     status=Status.BOUND_ACTIVE if first_active else Status.OK,
                     tau_future=tau_future, task_slack=np.zeros(2)), x)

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
        if previous is None:
            mem.fine_until = -math.inf  # a new run
        if sol.status == Status.INFEASIBLE_RELAXED and not rest_first:
            mem.fine_until = t + p.relaxed_hold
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
                                       held=held, screen_relaxed=previous is not None)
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
            if sol.status == Status.INFEASIBLE_RELAXED and sol.qp.solver == "daqp":
                # (an interior point's multipliers are no active set to start DAQP
                # from: torquemin.methods.qp.solve_qp_interior)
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
