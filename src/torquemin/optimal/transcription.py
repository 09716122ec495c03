"""The whole-motion optimum: direct transcription with CasADi and IPOPT.

The yardstick for the local methods. On the *same* time grid as
:func:`torquemin.simulate.simulate` (``t_k = k Ts``, ``k = 0 .. N-1``) and with the *same*
Euler integration (report eq. 9)::

    qd_{k+1} = qd_k + qdd_k Ts,      q_{k+1} = q_k + qd_k Ts + qdd_k Ts^2 / 2,

it finds the joint motion that starts at rest at ``q0`` and minimises

    energy    sum_k ||tau_k||^2 Ts                                  [N^2 m^2 s]
    weighted  sum_k (tau_k - mid)^T W (tau_k - mid) Ts,  W = diag(1 / (tau+ - tau-)^2)
              (the weighting of MTNB)
    peak      the largest normalised torque max_k,i |tau_k,i| / tau_max,i, by bisection
              (see :func:`feasibility_margin`)

subject to the task, either exactly (``f(q_k) = x_d(t_k)`` at every sample) or inside a
tube ``||f(q_k) - x_d(t_k)|| <= tube`` [m], optionally the torque box
``tau- <= tau_k <= tau+`` (scaled by ``limit_scale``), and optionally rest at the end
(``qd = 0`` at the last sample and after it).

Transcription (why it is written this way: the naive one, with ``q, qd, tau`` as
variables and the dynamics as equality constraints, fails in IPOPT's restoration phase
on ``short``):

- *inverse dynamics*: the variables are ``q_k`` and ``qd_k`` only; eliminating ``qdd``
  from eq. 9 leaves the linear, sparse relation ``(q_{k+1} - q_k) / Ts = (qd_k +
  qd_{k+1}) / 2``; then ``qdd_k = (qd_{k+1} - qd_k) / Ts`` and ``tau_k = M(q_k) qdd_k +
  c(q_k, qd_k) + g(q_k)`` are explicit expressions, so the only nonlinear constraints
  are the task and the box. (Keeping ``qd_k`` as variables, rather than expressing it
  through the recursion in ``q`` alone, keeps every constraint local in time and the
  Hessian banded.)
- *normalised torques*: the box is written on ``(tau - mid) / half_range`` in
  ``[-s, s]``; the objective is divided by a constant of its own size.
- *continuation*: the problem (box included) is first solved on a coarse grid
  (``coarse_factor`` Ts) from a run of a cheap local method (MTND), then its solution,
  interpolated, warm-starts the fine grid. Should the fine solve not succeed, it is
  retried from its last iterate, and with the box the box is then tightened in stages
  from the unbounded solution (``box_stages``), each stage warm-started from the last.
  A user-given warm start (a :class:`~torquemin.result.Result`, e.g. a bounded run of
  PTR) replaces the coarse stage.

Only a run whose last IPOPT call returns ``Solve_Succeeded`` is called an optimum
(``meta["optimal"]``); anything else is reported with IPOPT's own status.

With the box (``bounds``), a robot's joint limits are bounds too: ``|qd_k| <= v``
[rad/s] and ``lo <= q_k <= hi`` [rad] at every sample (none on the report's arm).

Scope: the planar arm (:class:`~torquemin.robots.planar.PlanarArm`), whose dynamics
:mod:`torquemin.robots.planar_expr` writes once for numpy and CasADi, and URDF robots
(:class:`~torquemin.robots.pinocchio.PinocchioRobot`) with a planar, position or pose
task, through :mod:`torquemin.robots.casadi_dynamics` (a recursive Newton-Euler on CasADi
symbols from the Pinocchio model; the PyPI wheel has no ``pinocchio.casadi``). A pose's
tube is on the robot's own 6-vector error ``(p_d - p, log3(R_d R^T))`` [m, rad], the
error the simulation's tracking measures (:func:`rotation_error`).
"""

from __future__ import annotations

import math
import os
import shutil
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from torquemin._optional import import_casadi
from torquemin.core.model import limits_of
from torquemin.core.result import Result
from torquemin.errors import UserInputError
from torquemin.robots import planar_expr as expr
from torquemin.robots.planar import PlanarArm
from torquemin.simulate import sample_count

if TYPE_CHECKING:
    from torquemin.scenarios import Scenario

#: IPOPT's return status of a converged solve: the only one called an optimum.
SUCCESS = "Solve_Succeeded"
#: Default half-width of the task tube [m]: the tracking level the local methods reach.
DEFAULT_TUBE = 2e-3
OBJECTIVES = ("energy", "weighted", "peak")
#: Normalised torque within this of the (scaled) limit counts as a bound being active.
ACTIVE_TOL = 1e-6


def check_robot(robot: Any) -> None:
    """Refuse robots whose dynamics are not available as CasADi expressions."""
    if isinstance(robot, PlanarArm):
        return
    task = getattr(robot, "task", None)
    if hasattr(robot, "model") and hasattr(robot, "frame_id") and task in ("planar",
                                                                            "position",
                                                                            "pose"):
        return
    raise UserInputError(
        f"the whole-motion optimum supports the planar arm and URDF robots, not "
        f"{getattr(robot, 'name', type(robot).__name__)!r}", field="robot.kind")


def rotation_cos(R_d: Any, R: Any, ca: Any) -> tuple[Any, Any]:
    """``(E, cos(theta))`` of the rotation ``E = R_d R^T`` from ``R`` to ``R_d``
    (``cos(theta) = (tr E - 1) / 2``), as CasADi expressions."""
    E = ca.mtimes(R_d, R.T)
    return E, 0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0)


def rotation_error(R_d: Any, R: Any, ca: Any) -> Any:
    """``log3(R_d R^T)`` [rad] (3, 1), the orientation error of a pose task
    (:meth:`torquemin.robots.pinocchio.PinocchioRobot.task_error`), as a smooth CasADi
    expression for the small angles a tube admits: with ``E = R_d R^T``, ``A = (E -
    E^T) / 2`` and ``c = (tr E - 1) / 2 = cos(theta)``, ``log3(E) = vee(A) theta /
    sin(theta)`` and ``theta / sin(theta) = 1 + (1 - c) / 3 + O(theta^4)``: the
    expression's relative error is below 1e-11 at 2 mrad, and it has no singularity at
    ``theta = 0``, where the exact formula has one. It vanishes at ``theta = pi`` too:
    the transcription keeps ``c >= 0`` (:data:`MAX_POSE_ANGLE_COS`) to exclude that
    branch."""
    E, c = rotation_cos(R_d, R, ca)
    A = 0.5 * (E - E.T)
    return ca.vertcat(A[2, 1], A[0, 2], A[1, 0]) * (1.0 + (1.0 - c) / 3.0)


#: The pose tasks' rows ``cos(theta) >= this`` (theta the orientation error's angle):
#: keeps the rotation error away from its second zero at pi (:func:`rotation_error`).
MAX_POSE_ANGLE_COS = 0.0


def robot_functions(robot: Any, ca: Any, dt: float) -> tuple[Any, Any, Any]:
    """CasADi functions ``torque(q_k, qd_k, qd_{k+1})`` [N m] (with ``qdd_k = (qd_{k+1} -
    qd_k) / dt``), ``error(q, x_d)``, the task error ``x_d - x(q)`` of the robot's own
    :meth:`task_error` (m,) [m; rad for a pose's orientation, :func:`rotation_error`],
    with ``x_d`` the trajectory's task value (a pose: the origin and the rotation row by
    row, 12 numbers), and ``angle_cos(q, x_d)``, the cosine of a pose's orientation
    error (``None`` for other tasks): the planar arm's closed form, or a URDF robot's
    recursive Newton-Euler and frame placement."""
    n = robot.n_joints
    qk, qdk, qdn = (ca.SX.sym(name, n) for name in ("q", "qd", "qd_next"))
    qdd = (qdn - qdk) / dt
    angle_cos = None
    if isinstance(robot, PlanarArm):
        ops = expr.casadi_ops()
        tau = ca.vertcat(*expr.inverse_dynamics(robot, qk, qdk, qdd, ops))
        xd = ca.SX.sym("x_d", robot.task_dim)
        error = xd - ca.vertcat(*expr.task_position(robot, qk, ops))
    else:
        from torquemin.robots.casadi_dynamics import CasadiDynamics

        dyn = CasadiDynamics.from_model(robot.model, robot.frame_id)
        tau = dyn.rnea_expr(qk, qdk, qdd)
        R, p = dyn.frame_placement_expr(qk)
        if robot.task == "pose":
            xd = ca.SX.sym("x_d", 12)
            R_d = ca.reshape(xd[3:], 3, 3).T  # row by row
            error = ca.vertcat(xd[:3] - p, rotation_error(R_d, R, ca))
            angle_cos = ca.Function("angle_cos", [qk, xd], [rotation_cos(R_d, R, ca)[1]])
        else:
            xd = ca.SX.sym("x_d", robot.task_dim)
            error = xd - p[:robot.task_dim]
    return (ca.Function("torque", [qk, qdk, qdn], [tau]),
            ca.Function("error", [qk, xd], [error]), angle_cos)


@dataclass(frozen=True)
class OptimalOptions:
    """What to optimise.

    bounds : keep every torque in the box ``limit_scale * [tau-, tau+]`` (centred on
        ``mid``) [N m], and every joint inside its position and velocity limits.
    rest : the arm at rest from the end of the motion on, through the hold (``qd_k = 0``
        at every sample ``t_k >= T_f``, and at the last two samples): what the local
        methods are asked to do during a hold (until 0.2 only at the last sample, so
        that under gravity the optimum moved the self-motion to a cheaper pose during
        the hold while every method held still: Panda's 1 mm optimum 442 N^2 m^2 s).
    tube : ``None`` for the exact task, else the tube half-width [m].
    objective : ``"energy"``, ``"weighted"`` or ``"peak"`` (see the module docstring).
    limit_scale : uniform scaling ``s`` of the torque box (1 = the robot's limits).
    hold : seconds at rest at the final point after the motion [s]; ``None``: the
        scenario's ``hold``.
    """

    bounds: bool = False
    rest: bool = False
    tube: float | None = None
    objective: str = "energy"
    limit_scale: float = 1.0
    hold: float | None = None

    def __post_init__(self) -> None:
        if self.objective not in OBJECTIVES:
            raise UserInputError(f"unknown objective {self.objective!r}; allowed: "
                                 f"{', '.join(OBJECTIVES)}", field="--objective")
        if self.tube is not None and not (self.tube > 0 and math.isfinite(self.tube)):
            raise UserInputError(f"the tube must be > 0 [m], got {self.tube}", field="--tube")
        if not (self.limit_scale > 0 and math.isfinite(self.limit_scale)):
            raise UserInputError(f"must be > 0, got {self.limit_scale}", field="limit_scale")
        if self.hold is not None and not self.hold >= 0:
            raise UserInputError(f"must be >= 0 [s], got {self.hold}", field="hold")

    def label(self) -> str:
        parts = [self.objective]
        if self.bounds:
            parts.append("bounds" if self.limit_scale == 1 else f"bounds x{self.limit_scale:g}")
        if self.rest:
            parts.append("rest")
        parts.append("exact task" if self.tube is None else f"tube {self.tube:g} m")
        return ", ".join(parts)


@dataclass(frozen=True)
class SolverSettings:
    """IPOPT and continuation settings.

    tol : IPOPT's ``tol`` (scaled NLP error).
    constr_viol_tol : IPOPT's ``constr_viol_tol`` (absolute, on the scaled constraints).
    max_iter : iterations per IPOPT call.
    coarse_factor : the coarse grid's step is this many Ts (0 or 1: no coarse stage).
    box_stages : the fallback's box half-widths before the final one, as multiples of
        the final ``limit_scale`` (empty: 2, 1.3, 1.1).
    print_level : IPOPT's ``print_level`` (0 = silent, 5 = every iteration).
    max_seconds : IPOPT's ``max_cpu_time`` [s of CPU] per call (0: none); a call that
        reaches it ends ``Maximum_CpuTime_Exceeded``.
    screen : stop after the coarse stage when IPOPT found the coarse problem infeasible
        or ran out of iterations on it (``solver.SCREENED_STATUSES``; not on another
        failure, nor where it stopped at ``max_seconds``, which say nothing of the
        motion): the fine grid is then neither built nor
        solved, and the result is the coarse stage's, with its status; only where the
        coarse grid has at least ``solver.SCREEN_MIN_INTERVALS`` (25) intervals over
        the motion (the whole cascade runs on shorter motions). Off by default; a
        study's optimum (:data:`torquemin.sweeps.optimum.SETTINGS`) screens: the
        cascade takes minutes on such a motion and has not yet made one feasible where
        it was measured, but the label is the coarse grid's (on the 1,000-motion study
        ``mpc`` met the goal on 20 screened motions: docs/studies.md).
    jit : compile the fine grid's NLP functions (objective, constraints, their
        Jacobian and the Lagrangian's Hessian) to C with the system's C compiler
        (CasADi's ``jit``, ``gcc -O1``: :data:`JIT_OPTIONS`) before its first cold
        IPOPT call, instead of evaluating them in CasADi's virtual machine. Only that
        instance is compiled (every stage of a solve but the warm-started retry;
        not the trial solves of the ``peak`` bisection, nor a solve warm-started from
        a :class:`Solution`): each instance compiles on its own; the coarse grid is
        never compiled. CasADi writes the C file and the library into the working
        directory while the instance lives. Worth it where those evaluations dominate,
        on URDF robots: on ``panda_line`` (bounds, rest,
        1 mm) IPOPT's fine solve took 27.5 s instead of 215.3 s (the Hessian 13.2 s
        instead of 156.1 s), the same iterates (467.656218 either way), for about 66 s
        of compiling. On the 3R arm compiling (about 7 s) costs more than it saves.
    """

    tol: float = 1e-10
    constr_viol_tol: float = 1e-10
    max_iter: int = 500
    coarse_factor: int = 10
    box_stages: tuple[float, ...] = ()
    print_level: int = 0
    max_seconds: float = 0.0
    screen: bool = False
    jit: bool = False


#: CasADi's options for :attr:`SolverSettings.jit` (``compiler = "shell"`` runs ``gcc``).
JIT_OPTIONS = {"jit": True, "compiler": "shell",
               "jit_options": {"flags": ["-O1"], "verbose": False}}


def require_compiler(field: str) -> None:
    """Refuse :attr:`SolverSettings.jit` where no ``gcc`` is on the PATH (a
    :class:`UserInputError` for ``field``)."""
    if shutil.which("gcc") is None:
        raise UserInputError("compiling the optimum (jit) needs a C compiler, gcc, on "
                             "the PATH; install one or solve without jit", field=field)


@dataclass
class Grid:
    """The time grid of one transcription: ``steps`` controls of ``dt`` [s]."""

    dt: float
    steps: int  # N: torques tau_0 .. tau_{N-1}, states q_0 .. q_N

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.steps + 1) * self.dt


def simulation_grid(scenario: Scenario, hold: float) -> Grid:
    """The grid :func:`torquemin.simulate.simulate` uses for ``scenario``."""
    return Grid(dt=scenario.dt, steps=sample_count(scenario.trajectory.duration + hold,
                                                   scenario.dt))


def limit_normalisation(robot: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(mid, half_range)`` of the torque limits [N m]: the box is ``|tau - mid| <=
    half_range``."""
    upper = np.asarray(robot.torque_upper, float)
    lower = np.asarray(robot.torque_lower, float)
    return 0.5 * (upper + lower), 0.5 * (upper - lower)


@dataclass
class Solution:
    """The raw outcome of one IPOPT call on one grid."""

    grid: Grid
    q: np.ndarray  # (N + 1, n) [rad]
    qd: np.ndarray  # (N + 1, n) [rad/s]
    status: str
    iterations: int
    objective: float  # in the objective's own units
    solve_time: float  # [s]
    constraint_violation: float  # max violation of the scaled constraints
    multipliers: dict = field(default_factory=dict, repr=False)

    @property
    def success(self) -> bool:
        return self.status == SUCCESS


class Transcription:
    """The NLP on one grid, built once; :meth:`solve` may be called with different box
    scalings and warm starts (the bisection does)."""

    def __init__(self, scenario: Scenario, grid: Grid, options: OptimalOptions,
                 settings: SolverSettings = SolverSettings()) -> None:
        ca = import_casadi()
        if settings.jit:
            require_compiler("jit")

        robot = scenario.robot
        check_robot(robot)
        self.scenario, self.grid, self.options, self.settings = scenario, grid, options, settings
        n, N, dt = robot.n_joints, grid.steps, grid.dt
        self.n = n
        mid, half = limit_normalisation(robot)
        self.mid, self.half = mid, half
        self.position_lower, self.position_upper, self.velocity_limits = limits_of(robot)
        #: the first sample at or after the end of the motion: at rest from it on
        self.rest_from = int(math.ceil(scenario.trajectory.duration / dt - 1e-9))

        # Per-sample functions, mapped over the grid.
        torque, task_error, angle_cos = robot_functions(robot, ca, dt)

        # Variables: w = [q_1, qd_1, ..., q_N, qd_N]; q_0 = q0 and qd_0 = 0 are fixed.
        W = ca.MX.sym("w", 2 * n, N)  # MX over mapped SX functions: fast to build
        Q = ca.horzcat(ca.DM(np.asarray(robot.q0, float)), W[:n, :])
        QD = ca.horzcat(ca.DM.zeros(n, 1), W[n:, :])
        self.w = ca.vec(W)
        TAU = torque.map(N)(Q[:, :N], QD[:, :N], QD[:, 1:])  # (n, N)
        tau_hat = (TAU - ca.DM(mid)) / ca.DM(half)

        # Objective, divided by a constant of its size (the limits held all along).
        horizon = N * dt
        if options.objective == "weighted":
            weight = 1.0 / (2.0 * half) ** 2  # W = diag(1 / (tau+ - tau-)^2)
            dev = TAU - ca.DM(mid)
            cost = ca.sum2(ca.sum1(ca.DM(weight) * dev**2)) * dt
            self.cost_scale = float(np.sum(weight * half**2)) * horizon
        else:
            cost = ca.sum2(ca.sum1(TAU**2)) * dt
            self.cost_scale = float(np.sum(half**2)) * horizon
        self.cost_scale = max(self.cost_scale * 1e-2, 1e-12)
        self.cost = ca.Function("cost", [self.w], [cost])

        # Constraints, in blocks: integration, task, box.
        blocks, lower, upper = [], [], []
        # Eq. 9 without qdd: (q_{k+1} - q_k) / dt - (qd_k + qd_{k+1}) / 2 = 0 [rad/s].
        integ = (Q[:, 1:] - Q[:, :N]) / dt - 0.5 * (QD[:, :N] + QD[:, 1:])
        blocks.append(ca.vec(integ))
        lower.append(np.zeros(n * N))
        upper.append(np.zeros(n * N))
        # Task at t_1 .. t_{N-1} (t_0 holds by the start). Not at t_N: the simulation
        # records no sample there (and with rest q_N = q_{N-1}, a dependent constraint).
        task_samples = N
        times = grid.times[1:task_samples]
        x_desired = ca.DM(np.array([scenario.trajectory.sample(t)[0]
                                    for t in times]).T)  # (task value size, K)
        err = task_error.map(times.size)(Q[:, 1:task_samples], x_desired)  # (m, K)
        if angle_cos is not None:  # a pose: the orientation error's first branch only
            blocks.append(angle_cos.map(times.size)(Q[:, 1:task_samples], x_desired).T)
            lower.append(np.full(times.size, MAX_POSE_ANGLE_COS))
            upper.append(np.full(times.size, np.inf))
        if options.tube is None:
            blocks.append(ca.vec(err))
            lower.append(np.zeros(err.numel()))
            upper.append(np.zeros(err.numel()))
        else:
            blocks.append(ca.sum1((err / options.tube) ** 2).T)  # ||e / tube||^2 <= 1
            lower.append(np.full(times.size, -np.inf))
            upper.append(np.ones(times.size))
        # The box block is always there; without bounds its limits are infinite (IPOPT
        # drops such rows), so one transcription serves every bounds/rest combination.
        start = sum(b.numel() for b in blocks)
        blocks.append(ca.vec(tau_hat))
        lower.append(-np.ones(n * N))
        upper.append(np.ones(n * N))
        self.box_slice = slice(start, start + n * N)
        g = ca.vertcat(*blocks)
        self.lbg, self.ubg = np.concatenate(lower), np.concatenate(upper)

        nlp = {"x": self.w, "f": cost / self.cost_scale, "g": g}
        opts = {
            "ipopt.tol": settings.tol,
            "ipopt.constr_viol_tol": settings.constr_viol_tol,
            "ipopt.max_iter": settings.max_iter,
            "ipopt.print_level": settings.print_level,
            "ipopt.mu_strategy": "adaptive",
            "ipopt.linear_solver": "mumps",
            "ipopt.sb": "yes",  # no banner
            "print_time": False,
        }
        if settings.max_seconds > 0:
            opts["ipopt.max_cpu_time"] = float(settings.max_seconds)
        self._ipopt_opts = opts
        self._nlp = nlp
        self._solvers: dict = {}
        self.setup_seconds = 0.0  # creating IPOPT instances (CasADi derives the Hessian)
        self.torque_fn = ca.Function("torques", [self.w], [TAU])
        self.g_fn = ca.Function("g", [self.w], [g])

    # ------------------------------------------------------------------ helpers
    def _solver(self, warm: bool, max_iter: int | None):
        """The IPOPT instance for a cold or a warm (multipliers given) start."""
        key = (warm, max_iter)
        if key not in self._solvers:
            ca = import_casadi()
            opts = dict(self._ipopt_opts)
            if max_iter is not None:
                opts["ipopt.max_iter"] = max_iter
            if self.settings.jit and not warm and max_iter is None:
                # the cold instance only: every stage of a solve but its retry (each
                # instance compiles on its own, about a minute on the Panda)
                opts.update(JIT_OPTIONS)
            if warm:
                opts.update({"ipopt.warm_start_init_point": "yes",
                             "ipopt.warm_start_bound_push": 1e-9,
                             "ipopt.warm_start_mult_bound_push": 1e-9,
                             "ipopt.mu_init": 1e-6})
            start = time.perf_counter()
            try:
                self._solvers[key] = ca.nlpsol("optimal", "ipopt", self._nlp, opts)
            except RuntimeError as exc:
                if "jit" not in opts:
                    raise
                raise UserInputError(
                    "compiling the optimum (jit) failed: CasADi writes its C file and "
                    f"library into the working directory ({os.getcwd()}), which must be "
                    f"writable; {str(exc).strip().splitlines()[-1]}", field="jit") from None
            self.setup_seconds += time.perf_counter() - start
        return self._solvers[key]

    def pack(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """``(N + 1, n)`` states to the variable vector (drops the fixed first sample)."""
        return np.hstack([q[1:], qd[1:]]).ravel()

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = self.n
        W = np.asarray(w, float).reshape(self.grid.steps, 2 * n)
        q = np.vstack([np.asarray(self.scenario.robot.q0, float), W[:, :n]])
        qd = np.vstack([np.zeros(n), W[:, n:]])
        return q, qd

    def bounds_for(self, bounds: bool, rest: bool, limit_scale: float,
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(lbx, ubx, lbg, ubg)`` of one variant: the box ``[-s, s]`` on the normalised
        torques (or none), rest fixing ``qd_k = 0`` from the end of the motion on
        (:attr:`rest_from`) and at the last two samples (or not)."""
        lbg, ubg = self.lbg.copy(), self.ubg.copy()
        lbg[self.box_slice] = -limit_scale if bounds else -np.inf
        ubg[self.box_slice] = limit_scale if bounds else np.inf
        n, N = self.n, self.grid.steps
        lbx = np.full((N, 2 * n), -np.inf)
        ubx = np.full((N, 2 * n), np.inf)
        if bounds:  # the joint limits at every sample (infinite where none)
            lbx[:, :n], ubx[:, :n] = self.position_lower, self.position_upper
            lbx[:, n:], ubx[:, n:] = -self.velocity_limits, self.velocity_limits
        if rest:  # row k - 1 holds sample k; columns n: are the velocities
            first = min(N - 2, self.rest_from - 1)
            lbx[first:, n:] = 0.0
            ubx[first:, n:] = 0.0
        return lbx.ravel(), ubx.ravel(), lbg, ubg

    def violation(self, w: np.ndarray, bounds: bool, rest: bool, limit_scale: float) -> float:
        """Largest violation of the (scaled) constraints and variable bounds at ``w``."""
        lbx, ubx, lbg, ubg = self.bounds_for(bounds, rest, limit_scale)
        g = np.asarray(self.g_fn(w)).ravel()
        over = np.maximum(np.maximum(lbg - g, g - ubg), 0.0)
        wv = np.maximum(np.maximum(lbx - w, w - ubx), 0.0)
        return float(max(over.max(initial=0.0), wv.max(initial=0.0)))

    def solve(self, q: np.ndarray, qd: np.ndarray, *, bounds: bool, rest: bool,
              limit_scale: float = 1.0, multipliers: dict | None = None,
              max_iter: int | None = None) -> Solution:
        """One IPOPT call from the guess ``(q, qd)`` (``(N + 1, n)``, first row
        ignored); with ``multipliers`` (from a previous :class:`Solution`) IPOPT's
        warm-start options are used."""
        lbx, ubx, lbg, ubg = self.bounds_for(bounds, rest, limit_scale)
        args = dict(x0=self.pack(q, qd), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        solver = self._solver(bool(multipliers), max_iter)
        if multipliers:
            args.update(lam_x0=multipliers["lam_x"], lam_g0=multipliers["lam_g"])
        start = time.perf_counter()
        out = solver(**args)
        elapsed = time.perf_counter() - start
        stats = solver.stats()
        w = np.asarray(out["x"]).ravel()
        q_opt, qd_opt = self.unpack(w)
        return Solution(
            grid=self.grid, q=q_opt, qd=qd_opt, status=str(stats["return_status"]),
            iterations=int(stats.get("iter_count", -1)),
            objective=float(self.cost(w)), solve_time=elapsed,
            constraint_violation=self.violation(w, bounds, rest, limit_scale),
            multipliers={"lam_x": np.asarray(out["lam_x"]).ravel(),
                         "lam_g": np.asarray(out["lam_g"]).ravel()})

    def torques(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """``(N, n)`` torques of the states ``(q, qd)`` [N m]."""
        return np.asarray(self.torque_fn(self.pack(q, qd))).T


# ---------------------------------------------------------------------- warm starts
def states_of(result: Result) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t, q, qd)`` of a run including the state after its last step (eq. 9),
    ``(N + 1,)``, ``(N + 1, n)``, ``(N + 1, n)`` [s, rad, rad/s]."""
    dt = result.dt
    q_end = result.q[-1] + result.qd[-1] * dt + 0.5 * result.qdd[-1] * dt * dt
    qd_end = result.qd[-1] + result.qdd[-1] * dt
    t = np.append(result.t, result.t[-1] + dt)
    return t, np.vstack([result.q, q_end]), np.vstack([result.qd, qd_end])


def resample(times: np.ndarray, q: np.ndarray, qd: np.ndarray,
             new_times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation of a state series onto ``new_times`` [s] (held constant
    past its ends)."""
    def interp(series: np.ndarray) -> np.ndarray:
        return np.column_stack([np.interp(new_times, times, series[:, i])
                                for i in range(series.shape[1])])

    return interp(q), interp(qd)


