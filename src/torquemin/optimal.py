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

Scope: the planar arm (:class:`~torquemin.robots.planar.PlanarArm`), whose dynamics
:mod:`torquemin.robots.planar_expr` writes once for numpy and CasADi. URDF robots are
out of scope: the Pinocchio PyPI wheel has no ``pinocchio.casadi``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any, Sequence

import numpy as np

from torquemin import __version__
from torquemin.errors import UserInputError
from torquemin.methods.base import Status
from torquemin.result import Result

#: IPOPT's return status of a converged solve: the only one called an optimum.
SUCCESS = "Solve_Succeeded"
#: Default half-width of the task tube [m]: the tracking level the local methods reach.
DEFAULT_TUBE = 2e-3
OBJECTIVES = ("energy", "weighted", "peak")
#: Normalised torque within this of the (scaled) limit counts as a bound being active.
ACTIVE_TOL = 1e-6


def import_casadi():
    """CasADi, or a :class:`UserInputError` that names the extra to install."""
    try:
        import casadi
    except ImportError:
        raise UserInputError("the whole-motion optimum needs CasADi; install it with "
                             "`pip install torquemin[optimal]`", field="optimal") from None
    return casadi


def check_robot(robot: Any) -> None:
    """Refuse robots whose dynamics are not available as CasADi expressions."""
    from torquemin.robots.planar import PlanarArm

    if not isinstance(robot, PlanarArm):
        raise UserInputError(
            f"the whole-motion optimum supports the planar arm only, not "
            f"{getattr(robot, 'name', type(robot).__name__)!r} (URDF robots would need "
            "pinocchio.casadi, which the Pinocchio PyPI wheel does not ship)",
            field="robot.kind")


@dataclass(frozen=True)
class OptimalOptions:
    """What to optimise.

    bounds : keep every torque in the box ``limit_scale * [tau-, tau+]`` (centred on
        ``mid``) [N m].
    rest : the arm at rest at the last sample (``qd_{N-1} = qd_N = 0``).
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
    """

    tol: float = 1e-10
    constr_viol_tol: float = 1e-10
    max_iter: int = 500
    coarse_factor: int = 10
    box_stages: tuple[float, ...] = ()
    print_level: int = 0


@dataclass
class Grid:
    """The time grid of one transcription: ``steps`` controls of ``dt`` [s]."""

    dt: float
    steps: int  # N: torques tau_0 .. tau_{N-1}, states q_0 .. q_N

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.steps + 1) * self.dt


def simulation_grid(scenario, hold: float) -> Grid:
    """The grid :func:`torquemin.simulate.simulate` uses for ``scenario``."""
    from torquemin.simulate import sample_count

    return Grid(dt=scenario.dt, steps=sample_count(scenario.trajectory.duration + hold,
                                                   scenario.dt))


def limit_normalisation(robot) -> tuple[np.ndarray, np.ndarray]:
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

    def __init__(self, scenario, grid: Grid, options: OptimalOptions,
                 settings: SolverSettings = SolverSettings()):
        ca = import_casadi()
        from torquemin.robots import planar_expr as expr

        robot = scenario.robot
        check_robot(robot)
        self.scenario, self.grid, self.options, self.settings = scenario, grid, options, settings
        n, N, dt = robot.n_joints, grid.steps, grid.dt
        self.n = n
        ops = expr.casadi_ops()
        mid, half = limit_normalisation(robot)
        self.mid, self.half = mid, half

        # Per-sample functions, mapped over the grid.
        qk, qdk, qdn = (ca.SX.sym(name, n) for name in ("q", "qd", "qd_next"))
        qdd = (qdn - qdk) / dt
        tau = ca.vertcat(*expr.inverse_dynamics(robot, qk, qdk, qdd, ops))
        torque = ca.Function("torque", [qk, qdk, qdn], [tau])
        position = ca.Function("position", [qk], [ca.vertcat(*expr.task_position(robot, qk, ops))])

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
        x_desired = np.array([scenario.trajectory.sample(t)[0] for t in times]).T  # (m, K)
        X = position.map(times.size)(Q[:, 1:task_samples])
        err = X - ca.DM(x_desired)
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
            if warm:
                opts.update({"ipopt.warm_start_init_point": "yes",
                             "ipopt.warm_start_bound_push": 1e-9,
                             "ipopt.warm_start_mult_bound_push": 1e-9,
                             "ipopt.mu_init": 1e-6})
            start = time.perf_counter()
            self._solvers[key] = ca.nlpsol("optimal", "ipopt", self._nlp, opts)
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

    def bounds_for(self, bounds: bool, rest: bool, limit_scale: float):
        """``(lbx, ubx, lbg, ubg)`` of one variant: the box ``[-s, s]`` on the normalised
        torques (or none), rest fixing ``qd_{N-1} = qd_N = 0`` (or not)."""
        lbg, ubg = self.lbg.copy(), self.ubg.copy()
        lbg[self.box_slice] = -limit_scale if bounds else -np.inf
        ubg[self.box_slice] = limit_scale if bounds else np.inf
        n, N = self.n, self.grid.steps
        lbx = np.full((N, 2 * n), -np.inf)
        ubx = np.full((N, 2 * n), np.inf)
        if rest:  # rows N-2, N-1 hold samples N-1, N; columns n: are the velocities
            lbx[N - 2:, n:] = 0.0
            ubx[N - 2:, n:] = 0.0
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
    def interp(series):
        return np.column_stack([np.interp(new_times, times, series[:, i])
                                for i in range(series.shape[1])])

    return interp(q), interp(qd)


# ---------------------------------------------------------------------- the solver
@dataclass
class Stage:
    """One IPOPT call of a solve, for the record."""

    name: str
    status: str
    iterations: int
    seconds: float

    def as_dict(self) -> dict:
        return {"name": self.name, "status": self.status, "iterations": self.iterations,
                "seconds": round(self.seconds, 3)}


class OptimalSolver:
    """The whole-motion optimum of one scenario, with its transcriptions built once
    (building takes a few seconds on the 1 ms grid; every solve and the bisection of
    :meth:`margin` reuse them).

    Parameters
    ----------
    scenario : a :class:`~torquemin.scenarios.Scenario` (or a shipped name / TOML path)
        on the planar arm.
    tube : task tube half-width [m], or ``None`` for the exact task.
    objective : ``"energy"`` or ``"weighted"`` (``"peak"`` is :meth:`margin`).
    hold : seconds at rest after the motion [s]; ``None``: the scenario's.
    settings : IPOPT and continuation settings.
    warm_method : the local method whose run is the first guess (simulated on the
        scenario; ``mtnd``: cheap and without the whip at the end of ``long``).
    """

    def __init__(self, scenario, *, tube: float | None = DEFAULT_TUBE,
                 objective: str = "energy", hold: float | None = None,
                 settings: SolverSettings = SolverSettings(), warm_method: str = "mtnd"):
        from torquemin.scenarios import Scenario, load_scenario

        if not isinstance(scenario, Scenario):
            scenario = load_scenario(scenario)
        check_robot(scenario.robot)
        import_casadi()
        if objective == "peak":
            objective = "energy"  # the peak is found by bisection on the energy problem
        self.options = OptimalOptions(tube=tube, objective=objective, hold=hold)
        self.scenario = scenario
        self.hold = scenario.hold if hold is None else hold
        self.settings = settings
        self.warm_method = warm_method
        self.grid = simulation_grid(scenario, self.hold)
        self._fine: Transcription | None = None
        self._coarse: Transcription | None = None
        self._guess: tuple[np.ndarray, np.ndarray] | None = None
        self._solved: dict = {}  # (bounds, rest, limit_scale) -> (Solution, stages), cold starts
        self._build_seconds = 0.0

    # --------------------------------------------------------------- pieces
    @property
    def build_seconds(self) -> float:
        """Time spent building the transcriptions and their IPOPT instances [s]."""
        return self._build_seconds + sum(t.setup_seconds for t in (self._fine, self._coarse)
                                         if t is not None)

    @property
    def fine(self) -> Transcription:
        if self._fine is None:
            start = time.perf_counter()
            self._fine = Transcription(self.scenario, self.grid, self.options, self.settings)
            self._build_seconds += time.perf_counter() - start
        return self._fine

    @property
    def coarse(self) -> Transcription | None:
        factor = self.settings.coarse_factor
        if factor <= 1:
            return None
        if self._coarse is None:
            start = time.perf_counter()
            steps = int(math.ceil(self.grid.steps / factor))
            coarse_scenario = replace(self.scenario, dt=self.grid.dt * factor)
            self._coarse = Transcription(coarse_scenario, Grid(self.grid.dt * factor, steps),
                                         self.options, self.settings)
            self._build_seconds += time.perf_counter() - start
        return self._coarse

    def first_guess(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(t, q, qd)`` of the warm-start run of ``warm_method`` [s, rad, rad/s]."""
        if self._guess is None:
            from torquemin.methods import make_method
            from torquemin.simulate import simulate

            run = simulate(self.scenario.problem(), make_method(self.warm_method),
                           hold=self.hold)
            self._guess = states_of(run)
        return self._guess

    # --------------------------------------------------------------- solving
    def solve_states(self, *, bounds: bool, rest: bool, limit_scale: float = 1.0,
                     warm_start: Result | Solution | None = None,
                     ) -> tuple[Solution, list[Stage]]:
        """Continuation to the fine-grid solution; returns it and the stages run.

        Without ``warm_start``: the ``warm_method`` run, then the coarse grid, then the
        fine grid. With a :class:`Result` (e.g. a bounded PTR run): straight to the fine
        grid from it. With a :class:`Solution` on the fine grid (the bisection):
        straight to the fine grid, with IPOPT's warm start from its multipliers.
        Whenever a fine-grid call ends without ``Solve_Succeeded`` it is retried once
        from its own last iterate; with the box, the box is then tightened in stages
        from the unbounded solution (``box_stages``, default 2x, 1.3x, 1.1x, 1x).
        """
        key = (bounds, rest, limit_scale)
        if warm_start is None and key in self._solved:
            sol, stages = self._solved[key]
            return sol, list(stages)
        fine = self.fine
        stages: list[Stage] = []

        def run(transcription, name, q, qd, multipliers=None, *, box=bounds, scale=limit_scale):
            sol = transcription.solve(q, qd, bounds=box, rest=rest, limit_scale=scale,
                                      multipliers=multipliers)
            stages.append(Stage(name, sol.status, sol.iterations, sol.solve_time))
            return sol

        multipliers = None
        if isinstance(warm_start, Solution):
            q, qd = warm_start.q, warm_start.qd
            multipliers = warm_start.multipliers
        elif isinstance(warm_start, Result):
            q, qd = resample(*states_of(warm_start), self.grid.times)
        else:
            times, q, qd = self.first_guess()
            coarse = self.coarse
            if coarse is not None:
                cq, cqd = resample(times, q, qd, coarse.grid.times)
                sol = run(coarse, "coarse", cq, cqd)
                if sol.success or sol.constraint_violation < 1e-6:
                    times, q, qd = coarse.grid.times, sol.q, sol.qd
            q, qd = resample(times, q, qd, self.grid.times)
        sol = run(fine, "fine", q, qd, multipliers)
        if not sol.success:
            sol = run(fine, "fine retry", sol.q, sol.qd, sol.multipliers)
        if not sol.success and bounds:
            free = run(fine, "fine, no box", q, qd, box=False)
            levels = self.settings.box_stages or (2.0, 1.3, 1.1)
            for level in (*levels, 1.0):
                sol = run(fine, f"fine, box x{level:g}", free.q, free.qd,
                          scale=level * limit_scale)
                free = sol
            if not sol.success:
                sol = run(fine, "fine retry", sol.q, sol.qd, sol.multipliers)
        if warm_start is None:
            self._solved[key] = (sol, list(stages))
        return sol, stages

    def solve(self, *, bounds: bool = False, rest: bool = False, limit_scale: float = 1.0,
              warm_start: Result | Solution | None = None) -> Result:
        """The optimum as a :class:`~torquemin.result.Result` (``meta["optimal"]`` is
        true only for ``Solve_Succeeded``)."""
        sol, stages = self.solve_states(bounds=bounds, rest=rest, limit_scale=limit_scale,
                                        warm_start=warm_start)
        options = replace(self.options, bounds=bounds, rest=rest, limit_scale=limit_scale)
        return self.to_result(sol, options, stages)

    def to_result(self, sol: Solution, options: OptimalOptions, stages: Sequence[Stage],
                  extra: dict | None = None) -> Result:
        """Turn a fine-grid solution into a :class:`Result` like a simulation's."""
        from torquemin.robots import planar_expr as expr

        fine = self.fine
        robot = self.scenario.robot
        N, dt = self.grid.steps, self.grid.dt
        tau = fine.torques(sol.q, sol.qd)
        q, qd = sol.q[:N], sol.qd[:N]
        qdd = np.diff(sol.qd, axis=0) / dt
        x = np.column_stack(expr.task_position(robot, q))
        t = np.arange(N) * dt
        x_desired = np.array([self.scenario.trajectory.sample(tk)[0] for tk in t])
        tracking = np.linalg.norm(x_desired - x, axis=1)
        # Eq. 9 residual of the stored series (the simulation's own integration).
        residual = max(
            float(np.abs(sol.q[1:] - (sol.q[:-1] + sol.qd[:-1] * dt + 0.5 * qdd * dt * dt)).max()),
            float(np.abs(sol.qd[1:] - (sol.qd[:-1] + qdd * dt)).max()))
        tau_hat = (tau - fine.mid) / fine.half
        if not sol.success:
            status = np.full(N, int(Status.SOLVER_INEXACT), dtype=np.int8)
        else:
            active = (np.abs(tau_hat).max(axis=1) >= options.limit_scale - ACTIVE_TOL
                      if options.bounds else np.zeros(N, bool))
            status = np.where(active, int(Status.BOUND_ACTIVE), int(Status.OK)).astype(np.int8)
        solve_seconds = float(sum(s.seconds for s in stages))
        meta = {
            "method": "optimal",
            "scenario": self.scenario.name,
            "params": {"bounds": options.bounds, "rest": options.rest, "tube": options.tube,
                       "objective": options.objective, "limit_scale": options.limit_scale},
            "label": options.label(),
            "dt": dt,
            "robot": getattr(robot, "name", type(robot).__name__),
            "plant": "euler",
            "hold": self.hold,
            "duration": self.scenario.trajectory.duration,
            "version": __version__,
            "error": None,
            "status_labels": {int(s): s.label for s in Status},
            "optimal": sol.success,
            "step_times_measured": False,  # one NLP solve, no control steps to time
            "ipopt_status": sol.status,
            "ipopt_iterations": int(sum(s.iterations for s in stages)),
            "objective": sol.objective,
            "constraint_violation": sol.constraint_violation,
            "integration_residual": residual,
            # the smallest s with |tau - mid| <= s (tau+ - tau-)/2 (the box of the NLP)
            "limit_scaling_used": float(np.abs(tau_hat).max()),
            "solve_seconds": solve_seconds,
            "build_seconds": self.build_seconds,
            "stages": [s.as_dict() for s in stages],
        }
        meta.update(extra or {})
        step_ns = np.zeros(N, dtype=np.int64)  # not measured (meta "step_times_measured")
        return Result(t=t, q=q, qd=qd, qdd=qdd, tau=tau, x=x, x_desired=x_desired,
                      tracking_error=tracking, status=status, step_time_ns=step_ns,
                      torque_lower=np.asarray(robot.torque_lower, float),
                      torque_upper=np.asarray(robot.torque_upper, float), meta=meta)

    # --------------------------------------------------------------- margin
    def margin(self, *, rest: bool = False, tolerance: float = 1e-2,
               lower: float = 0.0, max_solves: int = 20,
               trial_iterations: int = 60) -> "Margin":
        """The smallest uniform scaling ``s`` of the limits (``|tau_i - mid_i| <= s
        half_range_i``) that still admits the motion, by bisection on ``s`` with the box
        problem.

        The bracket starts at ``[lower, s0]`` with ``s0`` the peak normalised torque of
        the unbounded optimum, a known feasible trajectory for the box ``s0``. Each
        trial warm-starts from the last feasible solution; ``s`` counts as feasible when
        IPOPT ends in ``Solve_Succeeded`` within ``trial_iterations`` iterations, as
        infeasible otherwise (IPOPT is a local solver: "infeasible" means it found no
        feasible point, not a proof).
        """
        free, stages = self.solve_states(bounds=False, rest=rest)
        if not free.success:
            raise UserInputError(f"the unbounded optimum did not converge ({free.status}); "
                                 "no feasible start for the bisection", field="optimal")
        tau_hat = (self.fine.torques(free.q, free.qd) - self.fine.mid) / self.fine.half
        high = float(np.abs(tau_hat).max()) * (1 + 1e-9)
        low = lower
        best, trials = free, []
        while high - low > tolerance and len(trials) < max_solves:
            mid = 0.5 * (low + high)
            sol = self.fine.solve(best.q, best.qd, bounds=True, rest=rest, limit_scale=mid,
                                  max_iter=trial_iterations)
            stages.append(Stage(f"box x{mid:.4g}", sol.status, sol.iterations, sol.solve_time))
            trials.append((mid, sol.status))
            if sol.success:
                high, best = mid, sol
            else:
                low = mid
        options = replace(self.options, bounds=True, rest=rest, limit_scale=high,
                          objective="peak")
        result = self.to_result(best, options, stages, extra={
            "margin": {"feasible": high, "infeasible": low, "tolerance": tolerance,
                       "trials": [[s, status] for s, status in trials]}})
        return Margin(feasible=high, infeasible=low, trials=trials, result=result)


@dataclass
class Margin:
    """The feasibility margin: the smallest tried scaling ``feasible`` of the limits at
    which IPOPT found the motion feasible, the largest ``infeasible`` at which it did
    not (``infeasible < s* <= feasible`` as far as a local solver can tell), the
    ``(s, IPOPT status)`` trials, and the feasible run at ``feasible``."""

    feasible: float
    infeasible: float
    trials: list
    result: Result


def solve_optimal(scenario, *, bounds: bool = False, rest: bool = False,
                  tube: float | None = DEFAULT_TUBE, objective: str = "energy",
                  limit_scale: float = 1.0, hold: float | None = None,
                  warm_start: Result | None = None,
                  settings: SolverSettings = SolverSettings()) -> Result:
    """The whole-motion optimum of ``scenario`` as a :class:`Result` (see the module
    docstring; ``objective="peak"`` runs :meth:`OptimalSolver.margin`).

    Examples
    --------
    >>> result = solve_optimal("short", bounds=True, rest=True)   # doctest: +SKIP
    >>> result.meta["ipopt_status"]                               # doctest: +SKIP
    'Solve_Succeeded'
    """
    OptimalOptions(bounds=bounds, rest=rest, tube=tube, objective=objective,
                   limit_scale=limit_scale, hold=hold)  # validate before building
    solver = OptimalSolver(scenario, tube=tube, objective=objective, hold=hold,
                           settings=settings)
    if objective == "peak":
        return solver.margin(rest=rest).result
    return solver.solve(bounds=bounds, rest=rest, limit_scale=limit_scale,
                        warm_start=warm_start)


# ---------------------------------------------------------------------- comparison
#: Columns of the comparison table: (row key, header).
COMPARISON_COLUMNS = (
    ("scenario", "scenario"),
    ("method", "method"),
    ("torque_norm_sq_integral", "int ||tau||^2 [N^2 m^2 s]"),
    ("ratio_bounded", "/ bounded optimum"),
    ("ratio_bounded_rest", "/ bounded at-rest optimum"),
    ("in_bounds", "in bounds"),
    ("final_joint_speed_norm", "final ||qd|| [rad/s]"),
    ("max_tracking_error", "max err [m]"),
    ("inside_tube", "inside tube"),
    ("goal_text", "issue 5 goal"),
)


def comparison_columns(rows: Sequence[dict]) -> list[tuple[str, str]]:
    """The :data:`COMPARISON_COLUMNS` that ``rows`` carry (the goal only when
    :func:`comparison_rows` was given the problems)."""
    keys = set(rows[0]) if rows else set()
    return [(k, h) for k, h in COMPARISON_COLUMNS if k in keys]


def goal_text(report: dict) -> str:
    """One cell for :func:`torquemin.stability.goal`: ``yes``, or ``no (...)`` naming the
    parts it misses (bounds, rest, tracking, chatter)."""
    misses = [part for part in ("bounded", "rest", "tracking", "chatter")
              if not report[f"{part}_ok"]]
    if report["ok"]:
        return "yes"
    names = {"bounded": "bounds"}
    return "no (" + ", ".join(names.get(m, m) for m in misses or ["error"]) + ")"


def optimum_label(result: Result) -> str:
    """``optimal (bounded)`` or ``optimal (bounded, at rest)`` (from the run's options),
    with IPOPT's status when it did not succeed: such a run is not an optimum."""
    params = result.meta.get("params", {})
    parts = [p for p, on in (("bounded", params.get("bounds")), ("at rest", params.get("rest")))
             if on]
    label = "optimal" + (f" ({', '.join(parts)})" if parts else "")
    if not result.meta.get("optimal", False):
        label += f" [IPOPT {result.meta.get('ipopt_status')}: not an optimum]"
    return label


def comparison_rows(runs: dict, optima: dict, problems: dict | None = None) -> list[dict]:
    """The comparison table as rows (dicts keyed as :data:`COMPARISON_COLUMNS`).

    runs : ``{(scenario, method): Result}`` of the local methods.
    optima : ``{scenario: {"bounded": Result, "bounded_rest": Result}}`` from
        :meth:`OptimalSolver.solve` (``bounds=True`` with ``rest`` false / true).
    problems : ``{scenario: Problem}``; when given, each row also gets issue 5's goal
        (:func:`torquemin.stability.goal`: ``goal`` true/false, ``goal_text`` naming what
        is missed, ``goal_report`` the numbers).

    Each method's integral of ``||tau||^2`` [N^2 m^2 s] is divided by each optimum's;
    "in bounds" is no torque over a limit by more than ``metrics.LIMIT_TOL``; "inside
    tube" is a tracking error within the optimum's tube, i.e. whether the method's own
    trajectory is a feasible point of the tube problem, so the ratio must be >= 1 for it
    (for the at-rest optimum, also only if the method ends at rest).
    """
    from torquemin.metrics import metrics

    rows = []
    for scenario, pair in optima.items():
        references = {key: metrics(pair[key])["torque_norm_sq_integral"]
                      for key in ("bounded", "bounded_rest")}
        tube = pair["bounded"].meta["params"]["tube"]
        entries = [(name, result) for (sc, name), result in runs.items() if sc == scenario]
        entries += [(optimum_label(pair[key]), pair[key]) for key in ("bounded", "bounded_rest")]
        for name, result in entries:
            values = metrics(result)
            cost = values["torque_norm_sq_integral"]
            error = values["max_tracking_error"]
            rows.append({
                "scenario": scenario,
                "method": name,
                "torque_norm_sq_integral": cost,
                "ratio_bounded": cost / references["bounded"],
                "ratio_bounded_rest": cost / references["bounded_rest"],
                "in_bounds": not any(values["over_limit_fraction"]),
                "final_joint_speed_norm": values["final_joint_speed_norm"],
                "max_tracking_error": error,
                "inside_tube": bool(tube is None or error <= tube * (1 + 1e-9)),
                "ipopt_status": result.meta.get("ipopt_status"),
            })
            if problems is not None:
                from torquemin.stability import goal

                report = goal(result, problems[scenario])
                rows[-1].update(goal=report["ok"], goal_text=goal_text(report),
                                goal_report=report)
    return rows


def _cell(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.3g}"
    return str(value)


def comparison_markdown(rows: Sequence[dict]) -> str:
    """The comparison rows as a GitHub-flavoured markdown table."""
    columns = comparison_columns(rows)
    headers = [h.replace("|", "\\|") for _, h in columns]  # a bare | splits cells
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    for row in rows:
        lines.append("| " + " | ".join(_cell(row[k]) for k, _ in columns) + " |")
    return "\n".join(lines)


def comparison(scenarios: Sequence[str] = ("short", "long"), methods: Sequence[str] | None = None,
               *, tube: float | None = DEFAULT_TUBE) -> list[dict]:
    """Run every method (default: all registered) and the two bounded optima on each
    scenario, and return :func:`comparison_rows`."""
    from torquemin.methods import METHODS
    from torquemin.runner import run_scenario
    from torquemin.scenarios import load_scenario

    runs, optima, problems = {}, {}, {}
    for name in scenarios:
        scenario = load_scenario(name)
        for method in (methods or list(METHODS)):
            runs[scenario.name, method] = run_scenario(scenario, method)
        solver = OptimalSolver(scenario, tube=tube)
        optima[scenario.name] = {"bounded": solver.solve(bounds=True, rest=False),
                                 "bounded_rest": solver.solve(bounds=True, rest=True)}
        problems[scenario.name] = scenario.problem()
    return comparison_rows(runs, optima, problems)


# ---------------------------------------------------------------------- study folders
#: The optima a study folder of :func:`torquemin.reproduce.reproduce` can hold, as
#: ``runs/<scenario>_optimal_<variant>.npz``.
STUDY_VARIANTS = {"bounded": {"bounds": True, "rest": False},
                  "bounded_rest": {"bounds": True, "rest": True}}


def study_optimum_path(folder, scenario: str, variant: str):
    """Where a study folder (a :class:`~torquemin.reproduce.StudyFolder` or its root
    path) keeps one optimum."""
    import os
    from pathlib import Path

    root = Path(folder) if isinstance(folder, (str, os.PathLike)) else folder.root
    return root / "runs" / f"{scenario}_optimal_{variant}.npz"


def study_optima(folder) -> dict[str, dict[str, Result]] | None:
    """The optima saved in a study folder, ``{scenario: {variant: Result}}``, or
    ``None`` when some scenario lacks one (see :func:`add_optima_to_study`)."""
    optima = {}
    for scenario in folder.scenarios:
        paths = {v: study_optimum_path(folder, scenario, v) for v in STUDY_VARIANTS}
        if not all(p.is_file() for p in paths.values()):
            return None
        optima[scenario] = {v: Result.load(p) for v, p in paths.items()}
    return optima


def study_comparison_rows(folder) -> list[dict] | None:
    """:func:`comparison_rows` of a study folder's methods (the report's six, then the
    bounded preview methods when the folder holds their runs) against the optima saved
    in it, with issue 5's goal; ``None`` when some scenario has no optima (see
    :func:`add_optima_to_study`)."""
    optima = study_optima(folder)
    if optima is None:
        return None
    runs = {(s, m): folder.result(run) for s in folder.scenarios
            for m, run in folder.comparison_runs(s)}
    problems = {s: folder.scenario(s).problem() for s in folder.scenarios}
    return comparison_rows(runs, optima, problems)


def solve_study_optima(root, scenario, *, tube: float | None = DEFAULT_TUBE) -> list:
    """Solve the bounded and the bounded at-rest optimum of ``scenario`` (a name, a TOML
    path or a :class:`~torquemin.scenarios.schema.Scenario`) and save them in the study
    folder ``root``'s ``runs/`` (one IPOPT problem built, two solves). Returns the
    written paths. A solve that does not end in ``Solve_Succeeded`` is saved too, with
    IPOPT's status in its ``meta``; the comparison table then says it is not an
    optimum."""
    from torquemin.scenarios import load_scenario

    if not hasattr(scenario, "trajectory"):
        scenario = load_scenario(scenario)
    solver = OptimalSolver(scenario, tube=tube)
    return [solver.solve(**flags).save(study_optimum_path(root, scenario.name, variant))
            for variant, flags in STUDY_VARIANTS.items()]


def add_optima_to_study(root, *, tube: float | None = DEFAULT_TUBE) -> list:
    """Solve the bounded and the bounded at-rest optimum of every scenario of the study
    folder ``root`` (written by ``torquemin reproduce``), save them in its ``runs/``,
    and rewrite its tables and page (``results.md`` and ``report.html`` then carry the
    comparison table). Returns the written paths."""
    from torquemin.report import write_reports
    from torquemin.reproduce import StudyFolder

    folder = StudyFolder.open(root)
    written = []
    for scenario in folder.scenarios:
        written += solve_study_optima(root, folder.scenario(scenario), tube=tube)
    return written + write_reports(folder)
