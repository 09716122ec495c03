"""The whole-motion optimum in a study: the ``optimal`` entry of ``[[methods]]``, its run
on one motion, the goal's parts on every row, and the join that puts each run beside
its motion's optimum.

A study lists the optimum like a method (a list is a grid, as for the methods)::

    [[methods]]
    name = "optimal"
    bounds = true     # keep every torque in the robot's box (default true)
    rest = true       # at rest at the end (default true)
    tube = 0.002      # [m] half-width of the task tube (default optimal.DEFAULT_TUBE)

Each motion then gets one row per option set: the optimum's own trajectory and metrics,
IPOPT's status (``ipopt_status``) and the motion's feasibility label
(:func:`feasibility`). The *reference optimum* of a run is the bounded, at-rest optimum
(``bounds = rest = true``) of the same motion in the tube of the run: the run's own
``tube`` parameter if its method has one, else the goal's tracking tolerance
(:data:`torquemin.core.stability.TRACKING`, 2 mm). :func:`optimum_join` gives every row
``optimum_ratio``: its integral of ||tau||^2 over the reference optimum's (dimensionless),
``None`` when that optimum is missing or not ``feasible``. The join happens when a
folder is read, so rows stay independent and a sweep resumes in any order.

This module imports neither :mod:`.study` nor :mod:`.sweep` (both import it).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from torquemin.core.problem import Problem
from torquemin.core.result import Result
from torquemin.core.stability import TRACKING, goal
from torquemin.errors import UserInputError
from torquemin.optimal import DEFAULT_TUBE, SUCCESS, OptimalSolver, SolverSettings, check_robot

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from torquemin.scenarios import Scenario

#: The name of the optimum among a study's methods.
OPTIMUM = "optimal"
#: The optimum's options in a study, with their defaults (``tube`` [m]).
OPTIMUM_DEFAULTS: dict[str, Any] = {"bounds": True, "rest": True, "tube": DEFAULT_TUBE}
OPTIMUM_TYPES: dict[str, type] = {"bounds": bool, "rest": bool, "tube": float}

#: IPOPT's status for a problem it proved to have no feasible point (locally: IPOPT's
#: restoration phase converged to a point of nonzero infeasibility).
INFEASIBLE = "Infeasible_Problem_Detected"
#: Feasibility labels of a motion, from its bounded at-rest optimum's IPOPT status.
FEASIBILITY = ("feasible", "infeasible", "unknown")
#: The goal's parts a sweep row carries (see :func:`goal_columns`).
GOAL_COLUMNS = ("goal_ok", "bounded_ok", "rest_ok", "tracking_ok", "chatter_ok")


def feasibility(status: str | None) -> str:
    """The feasibility label of an IPOPT status.

    ``feasible``: ``Solve_Succeeded`` (a point inside the box, at rest and in the tube,
    locally optimal). ``infeasible``: ``Infeasible_Problem_Detected``. ``unknown``:
    anything else -- ``Solved_To_Acceptable_Level``, ``Maximum_Iterations_Exceeded``,
    ``Restoration_Failed``, ``Search_Direction_Becomes_Too_Small``,
    ``Error_In_Step_Computation``, ``Invalid_Number_Detected``, ... -- and no status at
    all (the solve raised).
    """
    if status == SUCCESS:
        return "feasible"
    if status == INFEASIBLE:
        return "infeasible"
    return "unknown"


# ---------------------------------------------------------------- the study entry
def optimum_sets(entry: dict, where: str) -> list[dict]:
    """Every option set of one ``optimal`` entry (its grid expanded, defaults filled
    in), validated: an unknown option or a value of the wrong type is a
    :class:`UserInputError` naming ``where.<option>``."""
    grid: dict[str, list] = {}
    for key, value in entry.items():
        if key == "name":
            continue
        if key not in OPTIMUM_DEFAULTS:
            raise UserInputError(f"the optimum has no option {key!r}; allowed: "
                                 f"{', '.join(OPTIMUM_DEFAULTS)}", field=f"{where}.{key}")
        values = value if isinstance(value, list) else [value]
        if not values:
            raise UserInputError("empty grid; give at least one value", field=f"{where}.{key}")
        for v in values:
            if OPTIMUM_TYPES[key] is bool:
                if not isinstance(v, bool):
                    raise UserInputError(f"must be true or false, got {v!r}",
                                         field=f"{where}.{key}")
            elif (isinstance(v, bool) or not isinstance(v, (int, float))
                  or not (math.isfinite(v) and v > 0)):
                raise UserInputError(f"must be a number > 0 [m], got {v!r}",
                                     field=f"{where}.{key}")
        grid[key] = [float(v) if OPTIMUM_TYPES[key] is float else v for v in values]
    out = []
    for combo in itertools.product(*grid.values()):
        params = dict(OPTIMUM_DEFAULTS)
        params.update(zip(grid, combo))
        out.append(params)
    return out


def check_optimum_robot(robot: Any, where: str) -> None:
    """Refuse a robot the optimum does not support (:func:`torquemin.optimal.check_robot`),
    naming the study's ``where``."""
    try:
        check_robot(robot)
    except UserInputError as exc:
        message = str(exc).split(": ", 1)[-1] if exc.field else str(exc)
        raise UserInputError(message, field=where) from None


def check_casadi(where: str) -> None:
    """Refuse an ``optimal`` entry when CasADi (extra ``torquemin[optimal]``) is missing."""
    import importlib.util

    if importlib.util.find_spec("casadi") is None:
        raise UserInputError("the optimum needs CasADi; install it with "
                             "`pip install torquemin[optimal]`", field=where)


# ---------------------------------------------------------------- one run
def with_start(robot: Any, q0: ArrayLike) -> Any:
    """``robot`` with its home configuration ``q0`` [rad] (the optimum starts at the
    robot's ``q0``; a motion draws its own)."""
    start = np.asarray(q0, float)
    if dataclasses.is_dataclass(robot):
        return dataclasses.replace(robot, q0=start)
    import copy

    other = copy.copy(robot)
    object.__setattr__(other, "q0", start)
    return other


def motion_problem(motion: Any, robot: Any) -> Problem:
    """The :class:`Problem` of a study motion (duck-typed: ``trajectory()``, ``dt`` [s],
    ``kp`` [1/s^2], ``kd`` [1/s])."""
    return Problem(robot=robot, trajectory=motion.trajectory(), dt=motion.dt,
                   kp=np.array(motion.kp), kd=np.array(motion.kd))


def motion_scenario(motion: Any, robot: Any) -> Scenario:
    """A :class:`~torquemin.scenarios.Scenario` of a study motion, the robot starting
    at the motion's ``q0``."""
    from torquemin.scenarios import Scenario

    return Scenario(name=motion.motion_id, description=f"study motion {motion.motion_id}",
                    robot=with_start(robot, motion.q0), trajectory=motion.trajectory(),
                    dt=motion.dt, kp=np.array(motion.kp), kd=np.array(motion.kd),
                    hold=motion.hold)


#: IPOPT and continuation settings of the optimum in a study: the optimum's defaults
#: but a coarse stage on a 20 Ts grid (default 10 Ts), each IPOPT call capped at 60 s
#: of CPU, and screened (:attr:`~torquemin.optimal.SolverSettings.screen`).
#:
#: - The coarse grid: measured with ``benchmarks/study_optimum_time.py`` on six motions
#:   of ``studies/feasible_reach.toml`` (four IPOPT solves, one it finds infeasible, one
#:   it cannot settle): the same IPOPT status on all six, integrals of ||tau||^2 within
#:   3e-14 (relative) of the defaults', half the CPU time on the solved ones (22 s
#:   instead of 42 s for four); fewer iterations (``max_iter = 200``) changed nothing on
#:   the solved ones and are not used.
#: - The cap (``max_seconds``): on the hardest motions of the seed-90210 study one call
#:   of the box stages ran 588 s (500 iterations) and a motion took 719 s; with the cap
#:   motions 2, 3 and 4 of it took 179, 118 and 185 s of CPU and got the same labels
#:   (unknown, infeasible, infeasible); a call that solves takes 3-23 s.
#: - The screen: on the 40 motions of the seed-777001 study, the coarse stage ended
#:   ``Infeasible_Problem_Detected`` on 7 and ``Maximum_Iterations_Exceeded`` on 2;
#:   all 9 went on through the whole cascade (nine IPOPT calls, 214-731 s each, 3,560
#:   of the study's 4,047 s of optimum) and ended ``infeasible`` (3) or ``unknown``
#:   (6), none ``feasible``. Screened, each such motion costs its coarse stage (2-6 s)
#:   and is labelled from it (where the coarse grid has at least
#:   :data:`~torquemin.optimal.solver.SCREEN_MIN_INTERVALS` intervals over the
#:   motion). ``torquemin sweep --no-screen`` runs the whole cascade.
SETTINGS = SolverSettings(coarse_factor=20, max_seconds=60.0, screen=True)


def solve_motion(motion: Any, robot: Any, params: dict,
                 settings: SolverSettings | None = None, *, jit: bool = False,
                 screen: bool | None = None) -> Result:
    """The optimum of ``motion`` with the options ``params`` (bounds, rest, tube [m]):
    a :class:`~torquemin.result.Result` whose ``meta`` has IPOPT's status. ``settings``
    default to :data:`SETTINGS`; ``jit``: those with the fine grid's NLP compiled
    (``torquemin sweep --jit``); ``screen``: overrides the settings' screen
    (``torquemin sweep --no-screen`` gives ``False``)."""
    settings = settings or SETTINGS
    if jit:
        settings = dataclasses.replace(settings, jit=True)
    if screen is not None:
        settings = dataclasses.replace(settings, screen=screen)
    solver = OptimalSolver(motion_scenario(motion, robot), tube=float(params["tube"]),
                           hold=motion.hold, settings=settings)
    result = solver.solve(bounds=bool(params["bounds"]), rest=bool(params["rest"]))
    result.meta["solver_settings"] = dataclasses.asdict(settings)
    return result


def optimum_columns(result: Result) -> dict:
    """The optimum's own columns of a sweep row: ``ipopt_status``, ``feasibility``,
    ``ipopt_iterations`` (over all its IPOPT calls), ``solve_seconds`` and
    ``build_seconds`` [s], ``constraint_violation``, and ``ipopt_stages`` (JSON: each
    IPOPT call's name, status, iterations and seconds), ``solver_settings`` (JSON of the
    :class:`~torquemin.optimal.SolverSettings` used), ``screened`` (the solve stopped at
    its coarse stage: :attr:`~torquemin.optimal.SolverSettings.screen`)."""
    meta = result.meta
    return {"ipopt_status": meta.get("ipopt_status"),
            "screened": bool(meta.get("screened", False)),
            "ipopt_stages": json.dumps(meta.get("stages", [])),
            "solver_settings": json.dumps(meta.get("solver_settings", {}), sort_keys=True),
            "feasibility": feasibility(meta.get("ipopt_status")),
            "ipopt_iterations": meta.get("ipopt_iterations"),
            "solve_seconds": meta.get("solve_seconds"),
            "build_seconds": meta.get("build_seconds"),
            "constraint_violation": meta.get("constraint_violation")}


def goal_columns(result: Result, problem: Problem) -> dict:
    """The parts of :func:`torquemin.core.stability.goal` as row columns: ``goal_ok``
    (all hold and no breakdown), ``bounded_ok``, ``rest_ok``, ``tracking_ok``,
    ``chatter_ok``, and the largest torque step ``max_torque_step`` [fraction of the
    limit per step]."""
    report = goal(result, problem)
    out = {"goal_ok": bool(report["ok"])}
    for key in GOAL_COLUMNS[1:]:
        out[key] = bool(report[key])
    out["max_torque_step"] = float(report["max_torque_step"])
    return out


# ---------------------------------------------------------------- the join
def reference_tube(method: str, params: dict) -> float:
    """The tube [m] of a run's reference optimum: its own ``tube`` parameter (the
    optimum's, or a method's with one), else the goal's tracking tolerance."""
    tube = params.get("tube")
    if isinstance(tube, (int, float)) and not isinstance(tube, bool) and tube > 0:
        return float(tube)
    return TRACKING


def _tube_key(tube: float) -> float:
    return round(float(tube), 12)


def optimum_join(data: dict[str, list]) -> dict[str, list]:
    """The per-row columns of the join, from a results table as columns (``table.to_pydict()``):

    - ``motion_feasibility``: the label of the motion's bounded at-rest optimum in the
      goal's tube (:data:`~torquemin.core.stability.TRACKING`); ``None`` when the study
      has no such optimum;
    - ``reference_feasibility``: the label of the run's reference optimum (same, in the
      run's tube; see :func:`reference_tube`);
    - ``optimum_integral``: its integral of ||tau||^2 [N^2 m^2 s];
    - ``optimum_ratio``: the run's integral over it [-], ``None`` unless the reference
      is ``feasible`` and the run finished (``outcome == "ok"``: a breakdown's
      integral covers only the steps done).

    An optimum row that raised counts as ``unknown``.
    """
    count = len(data.get("run_id", []))
    col = lambda name: data.get(name, [None] * count)  # noqa: E731
    methods, motions, params = col("method"), col("motion_id"), col("params")
    outcome, integral, label = col("outcome"), col("torque_norm_sq_integral"), col("feasibility")
    reference: dict[tuple, tuple[str, float | None]] = {}
    for i in range(count):
        if methods[i] != OPTIMUM:
            continue
        p = json.loads(params[i])
        if not (p.get("bounds") and p.get("rest")):
            continue
        lab = label[i] if outcome[i] == "ok" and label[i] in FEASIBILITY else "unknown"
        reference[(motions[i], _tube_key(p.get("tube", DEFAULT_TUBE)))] = (lab, integral[i])
    out: dict[str, list] = {"motion_feasibility": [], "reference_feasibility": [],
                            "optimum_integral": [], "optimum_ratio": []}
    for i in range(count):
        own = reference.get((motions[i], _tube_key(TRACKING)))
        p = json.loads(params[i]) if params[i] else {}
        ref = reference.get((motions[i], _tube_key(reference_tube(methods[i], p))))
        out["motion_feasibility"].append(own[0] if own else None)
        out["reference_feasibility"].append(ref[0] if ref else None)
        value = ref[1] if ref and ref[0] == "feasible" else None
        out["optimum_integral"].append(value)
        ratio = None
        if (value is not None and value > 0 and integral[i] is not None
                and outcome[i] == "ok" and np.isfinite(integral[i])):
            ratio = float(integral[i]) / float(value)
        out["optimum_ratio"].append(ratio)
    return out


def joined_table(table: Any) -> Any:
    """``table`` (a ``pyarrow.Table`` of a sweep folder) with the columns of
    :func:`optimum_join` appended (replacing any of the same name)."""
    import pyarrow as pa

    extra = optimum_join(table.to_pydict())
    for name, values in extra.items():
        if name in table.column_names:
            table = table.drop_columns([name])
        kind = pa.float64() if name.startswith("optimum") else pa.string()
        table = table.append_column(name, pa.array(values, type=kind))
    return table
