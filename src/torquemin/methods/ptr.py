"""PTR, peak torque reduction (Li, Goldenberg and Zu, 1997), local form of the spec.

The unknown is the current torque ``tau_k``. With ``q_+ = q_k + qd_k dt`` and
``qd_+(tau_k) = qd_k + M_k^-1 (tau_k - n_k) dt``::

    min over tau_k   0.5 (tau_+ - mid)^T W (tau_+ - mid)
    s.t.  J(q_+) qd_+ = xd_target,      tau- <= tau_k <= tau+,

where ``tau_+`` is the MTNB torque at ``(q_+, qd_+)`` for the feed-forward acceleration
``xdd_d(t_+)``. The task equality is an affine set ``tau_k = tau_p + N z`` of dimension
``n - m``. Two solvers minimise over ``z`` in the box (parameter ``solver``):

- ``"exact"`` (default): the objective is an exact quartic polynomial in ``z``
  (:mod:`torquemin.methods.ptr_exact`); for ``n - m = 1`` its global minimum on the
  feasible segment is a root of the cubic derivative or an end, for ``n - m > 1`` an
  active-set Newton method warm-started from the previous step's torque finds it.
- ``"generic"``: the reference, with scipy on the direct objective (a grid and bounded
  Brent search on the segment when ``n - m = 1``, scaled SLSQP otherwise).

When the box misses the affine set, the least-violating torque that keeps the task
(the smallest uniform scaling of the limits about their centre; a linear program in
general, an enumeration of breakpoints on a line for the exact solver when
``n - m = 1``) is used and the status says ``INFEASIBLE_RELAXED``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg as sla
import scipy.optimize as so

from torquemin import kernels
from torquemin.kernels.constants import ACTIVE_TOL
from torquemin.errors import UserInputError
from torquemin.methods import fast, fast_urdf
from torquemin.methods.base import ControlFunction, Method, StepFunction, require
from torquemin.core.step import Status, Step
from torquemin.methods.linalg import min_torque_deviation
from torquemin.methods.mtnb import limit_weighting
from torquemin.methods.qp import OPTIMAL_FLAGS, PRIMAL_TOL
from torquemin.methods.qp import require_daqp
from torquemin.methods.ptr_exact import (cholesky_factor, cholesky_solve,
                                         least_violation_on_line, minimise_on_interval,
                                         minimise_on_polytope, ptr_quartic)
from torquemin.core.problem import Problem
from torquemin.core.model import Snapshot

#: The PTR solvers: the exact polynomial one and the generic scipy reference.
SOLVERS = ("exact", "generic")


@dataclass(frozen=True)
class PTRProblem:
    """The PTR problem at one state: the objective as a function of ``z`` on the
    feasible affine set ``tau = tau_p + N z``."""

    problem: Problem
    snap: Snapshot
    t_next: float
    tau_p: np.ndarray  # (n,) a torque on the affine set [N m]
    N: np.ndarray  # (n, n - m) orthonormal basis of its directions
    M_factor: tuple | None = None  # Cholesky factor of M_k (scipy.linalg.cho_factor)
    at_next: Snapshot | None = None  # the model at (q_+, qd_k): M, J, g, x at q_+

    def next_state(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s, dt = self.snap, self.problem.dt
        if self.M_factor is None:
            qdd = sla.solve(s.M, tau - s.n, assume_a="pos")
        else:
            qdd = cholesky_solve(self.M_factor, tau - s.n)
        return s.q + s.qd * dt, s.qd + qdd * dt

    def future_torque(self, tau: np.ndarray) -> np.ndarray:
        """``tau_+``: the MTNB torque at the next state reached with ``tau`` [N m]."""
        q1, qd1 = self.next_state(tau)
        nxt = self.problem.robot.snapshot(q1, qd1)
        mid, weight_sqrt = limit_weighting(self.problem.robot)
        _, _, xdd_next = self.problem.reference(self.t_next)
        _, tau1, _ = min_torque_deviation(nxt.M, nxt.n, nxt.J, xdd_next - nxt.h,
                                          tau_ref=mid, weight_sqrt=weight_sqrt)
        return tau1

    def objective(self, tau: np.ndarray) -> float:
        mid, weight_sqrt = limit_weighting(self.problem.robot)
        r = weight_sqrt * (self.future_torque(tau) - mid)
        return 0.5 * float(r @ r)

    def torque(self, z: np.ndarray) -> np.ndarray:
        return self.tau_p + self.N @ z


def ptr_problem(problem: Problem, snap: Snapshot, t: float,
                velocity_feedback: bool) -> PTRProblem:
    """Set up the affine parametrisation of the task-velocity equality at ``snap``."""
    dt = problem.dt
    q1 = snap.q + snap.qd * dt
    t1 = t + dt
    at_next = problem.robot.snapshot(q1, snap.qd)  # J(q_+) does not depend on velocity
    J1 = at_next.J
    x_d, xd_d, _ = problem.reference(t1)
    xd_target = xd_d
    if velocity_feedback:
        xd_target = xd_d + problem.kp @ problem.robot.task_error(x_d, at_next.x)
    # J1 (qd + dt M^-1 (tau - n)) = xd_target  <=>  E tau = r
    M_factor = cholesky_factor(snap.M)
    Minv_T = cholesky_solve(M_factor, J1.T)  # M^-1 J1^T
    E = dt * Minv_T.T
    r = xd_target - J1 @ snap.qd + E @ snap.n
    # one SVD for both: the minimum-norm solution (as lstsq, rcond = max(E.shape) eps)
    # and the null space (as scipy.linalg.null_space)
    U, sv, Vt = np.linalg.svd(E, full_matrices=True)
    rank = int(np.sum(sv > max(E.shape) * np.finfo(float).eps * sv.max()))
    tau_p = Vt[:rank].T @ ((U[:, :rank].T @ r) / sv[:rank])
    N = Vt[rank:].T
    return PTRProblem(problem=problem, snap=snap, t_next=t1, tau_p=tau_p, N=N,
                      M_factor=M_factor, at_next=at_next)


def least_violation(ptr: PTRProblem, lower: np.ndarray,
                    upper: np.ndarray) -> tuple[np.ndarray, float]:
    """The point of the affine set that needs the smallest uniform scaling ``s`` of the
    box about its centre: ``|tau - mid| <= s (upper - lower) / 2``. Returns ``(z, s)``;
    ``s <= 1`` means the box meets the affine set."""
    mid, half = 0.5 * (upper + lower), 0.5 * (upper - lower)
    k = ptr.N.shape[1]
    if kernels.fast_paths():
        found = least_violation_daqp(ptr, mid, half)
        if found is not None:
            return found
    # variables (z, s): +-(tau_p + N z - mid) - s half <= 0
    A = np.vstack([np.hstack([ptr.N, -half[:, None]]), np.hstack([-ptr.N, -half[:, None]])])
    b = np.concatenate([mid - ptr.tau_p, ptr.tau_p - mid])
    c = np.zeros(k + 1)
    c[-1] = 1.0
    res = so.linprog(c, A_ub=A, b_ub=b, bounds=[(None, None)] * (k + 1), method="highs")
    if not res.success:  # pragma: no cover - the LP is always feasible and bounded
        raise np.linalg.LinAlgError(f"PTR feasibility LP failed: {res.message}")
    return res.x[:k], float(res.x[-1])


#: DAQP's proximal weight for the least-violation LP (its Hessian is zero), on ``z``
#: scaled by the largest half-range: the proximal iterations end on the LP's optimal
#: vertex, the same point as HiGHS's to about 3e-12 N m at Panda states, in 11-20
#: iterations (tests/test_ptr_pinocchio_fast.py compares them).
LP_PROXIMAL_WEIGHT = 1e-2
#: DAQP's ``eta_prox`` for that LP (the proximal iterations' stopping tolerance).
LP_PROXIMAL_ETA = 1e-14


def least_violation_daqp(ptr: PTRProblem, mid: np.ndarray,
                         half: np.ndarray) -> tuple[np.ndarray, float] | None:
    """:func:`least_violation`'s LP solved by DAQP (proximal point iterations on the
    LP, some 20 times faster than scipy's ``linprog``): ``(z, s)``, or ``None`` when
    DAQP is not installed (extra ``qp``) or does not report an optimum."""
    try:
        daqp = require_daqp()
    except UserInputError:
        return None
    n, k = ptr.N.shape
    z_scale = float(half.max())  # z = z_scale y: y and s of one size
    # rows: N z - half s <= mid - tau_p  and  N z + half s >= mid - tau_p
    A = np.empty((2 * n, k + 1))
    A[:n, :k] = A[n:, :k] = z_scale * ptr.N
    A[:n, k], A[n:, k] = -half, half
    target = mid - ptr.tau_p
    big = np.full(n, 1e30)  # DAQP's "no bound"
    cost = np.zeros(k + 1)
    cost[k] = 1.0
    x, _, exitflag, _ = daqp.solve(np.zeros((k + 1, k + 1)), cost, A,
                                   np.concatenate([target, big]),
                                   np.concatenate([-big, target]),
                                   np.zeros(2 * n, dtype=np.int32),
                                   primal_tol=PRIMAL_TOL, eps_prox=LP_PROXIMAL_WEIGHT,
                                   eta_prox=LP_PROXIMAL_ETA)
    if exitflag not in OPTIMAL_FLAGS:
        return None
    x = np.asarray(x)
    return z_scale * x[:k], float(x[k])


def segment(ptr: PTRProblem, lower: np.ndarray, upper: np.ndarray) -> tuple[float, float]:
    """For ``n - m = 1``: the interval of ``z`` whose torque is inside the box."""
    d = ptr.N[:, 0]
    lo, hi = -np.inf, np.inf
    for i in range(d.size):
        if abs(d[i]) < 1e-14:
            continue
        a, b = (lower[i] - ptr.tau_p[i]) / d[i], (upper[i] - ptr.tau_p[i]) / d[i]
        lo, hi = max(lo, min(a, b)), min(hi, max(a, b))
    return lo, hi


def solve_generic(ptr: PTRProblem, lower: np.ndarray, upper: np.ndarray,
                  z_start: np.ndarray) -> tuple[np.ndarray, bool]:
    """Minimise the PTR objective over the feasible set with scipy. Returns
    ``(z, converged)``. The objective's curvature in ``tau`` is of order ``dt^2``, so
    the variable is scaled to the feasible set's extent and the objective to its
    spread over it (spec, "Solver note")."""
    f = lambda z: ptr.objective(ptr.torque(np.atleast_1d(z)))  # noqa: E731
    if ptr.N.shape[1] == 1:
        lo, hi = segment(ptr, lower, upper)
        if hi - lo <= 1e-12 * max(1.0, abs(lo)):
            return np.array([0.5 * (lo + hi)]), True
        grid = np.linspace(lo, hi, 41)
        values = np.array([f(z) for z in grid])
        i = int(np.argmin(values))
        a, b = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
        res = so.minimize_scalar(f, bounds=(a, b), method="bounded",
                                 options={"xatol": 1e-12 * (hi - lo), "maxiter": 200})
        z = res.x if res.fun <= values[i] else grid[i]
        return np.array([z]), bool(res.success)
    scale = 0.5 * float(np.max(upper - lower))
    f0 = f(z_start)
    probe = [abs(f(z_start + scale * 1e-2 * e) - f0) for e in np.eye(ptr.N.shape[1])]
    fscale = max(max(probe), 1e-300)
    A = np.vstack([ptr.N, -ptr.N]) * scale
    b = np.concatenate([upper - ptr.tau_p, ptr.tau_p - lower])
    cons = {"type": "ineq", "fun": lambda y: b - A @ (y + z_start / scale),
            "jac": lambda y: -A}
    res = so.minimize(lambda y: (f(z_start + scale * y) - f0) / fscale,
                      np.zeros(ptr.N.shape[1]), method="SLSQP", constraints=[cons],
                      options={"ftol": 1e-14, "maxiter": 500})
    return z_start + scale * res.x, bool(res.success)


def _lp_settings() -> np.ndarray | None:
    """DAQP's settings for the least-violation LP inside the URDF kernels
    (:data:`LP_PROXIMAL_WEIGHT`, :data:`LP_PROXIMAL_ETA`), ``None`` without DAQP."""
    return kernels.daqp_proximal_settings(PRIMAL_TOL, LP_PROXIMAL_WEIGHT, LP_PROXIMAL_ETA)


class PTR(Method):
    """Peak torque reduction: the current torque, inside its box, drives the velocity
    to the value that minimises the limit-weighted torque at the next step.

    ``solver = "exact"`` (default) minimises the exact quartic on the feasible set
    (:mod:`torquemin.methods.ptr_exact`); ``"generic"`` is the scipy reference
    (:func:`solve_generic` and the feasibility LP), kept to test the exact one against.
    """

    name = "ptr"
    description = "Peak Torque Reduction (Li et al.): bounded tau_k minimising tau_k+1"
    has_future_torque = True

    @dataclass(frozen=True)
    class Params:
        velocity_feedback: bool = True  # K_P feedback in the velocity target (spec)
        solver: str = "exact"  # "exact" (polynomial) or "generic" (scipy reference)

    def validate(self) -> None:
        require(self.params.solver in SOLVERS, self.name,
                f"solver must be one of {', '.join(SOLVERS)}, got {self.params.solver!r}")

    def __init__(self, **params: Any) -> None:
        super().__init__(**params)
        self._warm: tuple[float, np.ndarray] | None = None  # (t, tau) of the last step

    def compiled_step(self, problem: Problem) -> StepFunction | None:
        """The whole exact step in one kernel: on a 3-joint planar arm with a 2-D task
        (:func:`torquemin.methods.fast.ptr_step`), and on a URDF robot with a position
        task and ``n - m > 1`` (:func:`torquemin.methods.fast_urdf.ptr_step`)."""
        robot = problem.robot
        if self.params.solver != "exact":
            return None
        if fast_urdf.covers_ptr(problem):
            return fast_urdf.ptr_step(self, problem, least_violation, _lp_settings())
        if robot.n_joints - robot.task_dim != 1:
            return None
        ctx = fast.planar_line_context(problem)
        if ctx is None or ctx.n_joints != 3:
            return None
        return fast.ptr_step(ctx, self.params.velocity_feedback)

    def compiled_control(self, problem: Problem) -> ControlFunction | None:
        """The model and the exact step in one kernel, where :meth:`compiled_step` has
        its kernel and the reference is a plain line."""
        if self.params.solver == "exact" and fast_urdf.covers_ptr(problem):
            urdf_ctx = fast_urdf.line_context(problem)
            if urdf_ctx is None:  # not a plain line: the snapshot and the compiled step
                return None
            return fast_urdf.ptr_control(self, urdf_ctx, least_violation, _lp_settings())
        if self.compiled_step(problem) is None:
            return None
        ctx = fast.planar_line_context(problem)
        if ctx is None:
            return None
        return fast.ptr_control(ctx, self.params.velocity_feedback)

    def reference_step(self, problem: Problem, snap: Snapshot, t: float) -> Step:
        robot = problem.robot
        lower, upper = robot.torque_lower, robot.torque_upper
        ptr = ptr_problem(problem, snap, t, self.params.velocity_feedback)
        if self.params.solver == "generic":
            tau, status = self._solve_generic(ptr, lower, upper)
            tau_future = ptr.future_torque(tau)
        else:
            tau, status, tau_future = self._solve_exact(ptr, lower, upper, t)
        self._warm = (t, tau)
        assert ptr.M_factor is not None  # ptr_problem always factors M_k
        qdd = cholesky_solve(ptr.M_factor, tau - snap.n)
        return Step(qdd=qdd, tau=tau, status=status, tau_future=tau_future)

    @staticmethod
    def _solve_generic(ptr: PTRProblem, lower: np.ndarray,
                       upper: np.ndarray) -> tuple[np.ndarray, Status]:
        if ptr.N.shape[1] == 1:  # a segment: the LP only for the relaxed torque
            lo, hi = segment(ptr, lower, upper)
            feasible = hi >= lo - 1e-12 * max(1.0, abs(lo), abs(hi))
            z_start, scaling = (np.zeros(1), 0.0) if feasible else least_violation(
                ptr, lower, upper)
        else:
            z_start, scaling = least_violation(ptr, lower, upper)
        if scaling > 1.0:
            return ptr.torque(z_start), Status.INFEASIBLE_RELAXED
        z, converged = solve_generic(ptr, lower, upper, z_start)
        tau = np.clip(ptr.torque(z), lower, upper)
        status = Status.SOLVER_INEXACT if not converged else bound_status(tau, lower, upper)
        return tau, status

    def _solve_exact(self, ptr: PTRProblem, lower: np.ndarray, upper: np.ndarray,
                     t: float) -> tuple[np.ndarray, Status, np.ndarray]:
        k = ptr.N.shape[1]
        converged = True
        if k == 1:
            lo, hi = segment(ptr, lower, upper)
            size = 1e-12 * max(1.0, abs(lo), abs(hi))
            if not hi >= lo - size:
                z, _ = least_violation_on_line(ptr.tau_p, ptr.N[:, 0], lower, upper)
                tau = ptr.torque(np.array([z]))
                return tau, Status.INFEASIBLE_RELAXED, ptr.future_torque(tau)
            if hi - lo <= size:
                quartic = ptr_quartic(ptr, np.array([0.5 * (lo + hi)]), 1.0)
                u = np.zeros(1)
            else:
                quartic = ptr_quartic(ptr, np.array([0.5 * (lo + hi)]), 0.5 * (hi - lo))
                u = np.array([minimise_on_interval(quartic.interval_coefficients())])
        else:
            z_start = None
            if self._warm is not None and self._warm[0] < t:
                z_warm = ptr.N.T @ (self._warm[1] - ptr.tau_p)
                tau_warm = ptr.torque(z_warm)
                if np.all(tau_warm >= lower) and np.all(tau_warm <= upper):
                    z_start = z_warm
            if z_start is None:
                z_start, scaling = least_violation(ptr, lower, upper)
                if scaling > 1.0:
                    tau = ptr.torque(z_start)
                    return tau, Status.INFEASIBLE_RELAXED, ptr.future_torque(tau)
            scale = 0.5 * float(np.max(upper - lower))
            quartic = ptr_quartic(ptr, z_start, scale)
            tau0 = ptr.torque(z_start)
            C = np.vstack([ptr.N, -ptr.N]) * scale
            d = np.concatenate([upper - tau0, tau0 - lower])
            u, converged = minimise_on_polytope(quartic, C, d, np.zeros(k))
        tau = np.clip(ptr.torque(quartic.z0 + quartic.scale * u), lower, upper)
        mid, weight_sqrt = limit_weighting(ptr.problem.robot)
        tau_future = mid + quartic.residual(u) / weight_sqrt
        status = Status.SOLVER_INEXACT if not converged else bound_status(tau, lower, upper)
        return tau, status, tau_future


def bound_status(tau: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> Status:
    """``BOUND_ACTIVE`` when a torque is at its limit (to ``ACTIVE_TOL`` of the range)."""
    tol = ACTIVE_TOL * (upper - lower)
    active = np.any((tau <= lower + tol) | (tau >= upper - tol))
    return Status.BOUND_ACTIVE if active else Status.OK
