"""The whole-motion optimum's solver: continuation over grids and box stages, the
bisection of the feasibility margin, and :func:`solve_optimal` (the NLP itself is
:mod:`torquemin.optimal.transcription`)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from torquemin._optional import import_casadi
from torquemin._version import __version__
from torquemin.core.model import has_limits, limits_of
from torquemin.core.result import LIMITS, Result
from torquemin.core.step import Status
from torquemin.errors import UserInputError
from torquemin.methods import make_method
from torquemin.optimal.transcription import (ACTIVE_TOL, DEFAULT_TUBE, Grid,
                                             OptimalOptions, Solution,
                                             SolverSettings, Transcription, check_robot,
                                             resample, simulation_grid, states_of)
from torquemin.robots import planar_expr as expr
from torquemin.robots.planar import PlanarArm
from torquemin.scenarios import Scenario, load_scenario
from torquemin.simulate import simulate


# ---------------------------------------------------------------------- the solver
#: A screened solve (:attr:`SolverSettings.screen`) stops at a failed coarse stage only
#: where the coarse grid has at least this many intervals over the motion: on fewer it
#: is no proxy of the fine problem (a 0.3 s motion on a 4 ms grid has 4 coarse intervals
#: of 80 ms; IPOPT called that problem infeasible and solved the fine one).
SCREEN_MIN_INTERVALS = 25
#: The coarse stage's statuses that end a screened solve: those measured (docs/studies.md,
#: "The whole-motion optimum in a study"). Any other failure (``Restoration_Failed``,
#: ``Invalid_Number_Detected``, ...) is numerical, and the CPU cap
#: (``Maximum_CpuTime_Exceeded``) says nothing of the motion (on a URDF robot the
#: uncompiled coarse stage can take longer than a compiled fine one): the solve goes on.
SCREENED_STATUSES = ("Infeasible_Problem_Detected", "Maximum_Iterations_Exceeded")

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
        scenario); default ``mtnd`` (cheap and without the whip at the end of ``long``),
        ``mbpbr`` on a robot with joint limits (its run keeps them).
    """

    def __init__(self, scenario: Scenario | str, *, tube: float | None = DEFAULT_TUBE,
                 objective: str = "energy", hold: float | None = None,
                 settings: SolverSettings = SolverSettings(),
                 warm_method: str | None = None) -> None:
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
        if warm_method is None:  # a robot with joint limits: a run that keeps them
            warm_method = "mbpbr" if has_limits(scenario.robot) else "mtnd"
        self.warm_method = warm_method
        self.grid = simulation_grid(scenario, self.hold)
        self._fine: Transcription | None = None
        self._coarse: Transcription | None = None
        self._guess: tuple[np.ndarray, np.ndarray] | None = None
        self._solved: dict = {}  # (bounds, rest, limit_scale, screen) -> (Solution, stages)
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
            # never compiled: on the Panda it solves in less time than its compile
            self._coarse = Transcription(coarse_scenario, Grid(self.grid.dt * factor, steps),
                                         self.options, replace(self.settings, jit=False))
            self._build_seconds += time.perf_counter() - start
        return self._coarse

    def first_guess(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(t, q, qd)`` of the warm-start run of ``warm_method`` [s, rad, rad/s]."""
        if self._guess is None:
            run = simulate(self.scenario.problem(), make_method(self.warm_method),
                           hold=self.hold)
            self._guess = states_of(run)
        return self._guess

    # --------------------------------------------------------------- solving
    def solve_states(self, *, bounds: bool, rest: bool, limit_scale: float = 1.0,
                     warm_start: Result | Solution | None = None,
                     screen: bool | None = None) -> tuple[Solution, list[Stage]]:
        """Continuation to the fine-grid solution (the coarse one where a screened solve
        stops); returns it and the stages run.

        Without ``warm_start``: the ``warm_method`` run, then the coarse grid, then the
        fine grid. With a :class:`Result` (e.g. a bounded PTR run): straight to the fine
        grid from it. With a :class:`Solution` on the fine grid (the bisection):
        straight to the fine grid, with IPOPT's warm start from its multipliers.
        Whenever a fine-grid call ends without ``Solve_Succeeded`` it is retried once
        from its own last iterate; with the box, the box is then tightened in stages
        from the unbounded solution (``box_stages``, default 2x, 1.3x, 1.1x, 1x).
        With ``settings.screen`` (or ``screen``, which overrides it), a coarse stage
        that ends with one of :data:`SCREENED_STATUSES` ends the solve, where the coarse
        grid has at least :data:`SCREEN_MIN_INTERVALS` intervals over the motion: its
        solution, on the coarse grid, is returned.
        """
        screening = self.settings.screen if screen is None else screen
        key = (bounds, rest, limit_scale, screening)
        if warm_start is None and key in self._solved:
            sol, stages = self._solved[key]
            return sol, list(stages)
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
                if (screening and sol.status in SCREENED_STATUSES
                        and self.scenario.trajectory.duration
                        >= SCREEN_MIN_INTERVALS * coarse.grid.dt - 1e-12):
                    self._solved[key] = (sol, list(stages))
                    return sol, stages
                if sol.success or sol.constraint_violation < 1e-6:
                    times, q, qd = coarse.grid.times, sol.q, sol.qd
            q, qd = resample(times, q, qd, self.grid.times)
        fine = self.fine  # built only now: a screened solve may not need it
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
        """Turn a solution (on the fine grid, or on the coarse one where a screened
        solve stopped) into a :class:`Result` like a simulation's."""
        coarse = self._coarse
        grid_of = coarse if coarse is not None and sol.grid is coarse.grid else self.fine
        robot = self.scenario.robot
        N, dt = sol.grid.steps, sol.grid.dt
        tau = grid_of.torques(sol.q, sol.qd)
        q, qd = sol.q[:N], sol.qd[:N]
        qdd = np.diff(sol.qd, axis=0) / dt
        if isinstance(robot, PlanarArm):
            x = np.column_stack(expr.task_position(robot, q))
        else:
            x = np.array([robot.task_value(qk) for qk in q])
        t = np.arange(N) * dt
        x_desired = np.array([self.scenario.trajectory.sample(tk)[0] for tk in t])
        tracking = np.array([np.linalg.norm(robot.task_error(xd, xk))
                             for xd, xk in zip(x_desired, x)])  # a pose's own error
        # Eq. 9 residual of the stored series (the simulation's own integration).
        residual = max(
            float(np.abs(sol.q[1:] - (sol.q[:-1] + sol.qd[:-1] * dt + 0.5 * qdd * dt * dt)).max()),
            float(np.abs(sol.qd[1:] - (sol.qd[:-1] + qdd * dt)).max()))
        tau_hat = (tau - grid_of.mid) / grid_of.half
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
            # a screened solve's coarse iterate (SolverSettings.screen), not a solution
            "screened": sol.grid is not self.grid,
        }
        meta.update(extra or {})
        step_ns = np.zeros(N, dtype=np.int64)  # not measured (meta "step_times_measured")
        return Result(t=t, q=q, qd=qd, qdd=qdd, tau=tau, x=x, x_desired=x_desired,
                      tracking_error=tracking, status=status, step_time_ns=step_ns,
                      torque_lower=np.asarray(robot.torque_lower, float),
                      torque_upper=np.asarray(robot.torque_upper, float), meta=meta,
                      **dict(zip(LIMITS, limits_of(robot))))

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
        free, stages = self.solve_states(bounds=False, rest=rest, screen=False)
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


def solve_optimal(scenario: Scenario | str, *, bounds: bool = False, rest: bool = False,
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


