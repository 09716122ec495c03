"""The comparison of the local methods with the whole-motion optima: the table
``make run`` writes into ``results.md`` and ``report.html``."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

from torquemin.core.metrics import metrics
from torquemin.core.result import Result
from torquemin.core.stability import goal
from torquemin.methods import METHODS
from torquemin.optimal import DEFAULT_TUBE, OptimalSolver
from torquemin.report.folder import (STUDY_VARIANTS, ReportFolder, study_optima,
                                     study_optimum_path)
from torquemin.scenarios import Scenario, load_scenario
from torquemin.scenarios.run import run_scenario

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
                report = goal(result, problems[scenario])
                rows[-1].update(goal=report["ok"], goal_text=goal_text(report),
                                goal_report=report)
    return rows


def format_cell(value: Any) -> str:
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
        lines.append("| " + " | ".join(format_cell(row[k]) for k, _ in columns) + " |")
    return "\n".join(lines)


def comparison(scenarios: Sequence[str] = ("short", "long"), methods: Sequence[str] | None = None,
               *, tube: float | None = DEFAULT_TUBE) -> list[dict]:
    """Run every method (default: all registered) and the two bounded optima on each
    scenario, and return :func:`comparison_rows`."""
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




def study_comparison_rows(folder: ReportFolder) -> list[dict] | None:
    """:func:`comparison_rows` of a study folder's methods (the report's six, then the
    bounded preview methods and mpc when the folder holds their runs) against the optima saved
    in it, with issue 5's goal; ``None`` when some scenario has no optima (see
    :func:`add_optima_to_study`)."""
    optima = study_optima(folder)
    if optima is None:
        return None
    runs = {(s, m): folder.result(run) for s in folder.scenarios
            for m, run in folder.comparison_runs(s)}
    problems = {s: folder.scenario(s).problem() for s in folder.scenarios}
    return comparison_rows(runs, optima, problems)


def solve_study_optima(root: str | os.PathLike, scenario: Scenario | str | os.PathLike, *,
                       tube: float | None = DEFAULT_TUBE) -> list[Path]:
    """Solve the bounded and the bounded at-rest optimum of ``scenario`` (a name, a TOML
    path or a :class:`~torquemin.scenarios.schema.Scenario`) and save them in the study
    folder ``root``'s ``runs/`` (one IPOPT problem built, two solves). Returns the
    written paths. A solve that does not end in ``Solve_Succeeded`` is saved too, with
    IPOPT's status in its ``meta``; the comparison table then says it is not an
    optimum."""
    if not isinstance(scenario, Scenario):  # as OptimalSolver tells them apart
        scenario = load_scenario(scenario)
    solver = OptimalSolver(scenario, tube=tube)
    return [solver.solve(**flags).save(study_optimum_path(root, scenario.name, variant))
            for variant, flags in STUDY_VARIANTS.items()]


