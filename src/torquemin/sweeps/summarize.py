"""The table and figures of a sweep folder: per method and parameter set, how often the
torque limits held with the task kept, how often the arm ended at rest, the spread of
peak torque, effort and step time, and -- when the study has the whole-motion optimum
(:mod:`torquemin.sweeps.optimum`) -- success on the motions the optimum found feasible,
the effort over the optimum's, and what happens on the infeasible ones."""

from __future__ import annotations

import csv
import io
import itertools
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from torquemin._files import write_atomic
from torquemin.core.stability import FINAL_SPEED, TRACKING, TRACKING_TOL
from torquemin.methods.registry import METHODS
from torquemin.sweeps.optimum import OPTIMUM, OPTIMUM_DEFAULTS, joined_table, optimum_join
from torquemin.sweeps.page import write_summary_page
from torquemin.sweeps.sweep import (ResultsFolder, code_column, load_table,
                                    other_code_warning)
from torquemin.viz.plotting import method_color, plt, save_figure
from torquemin.viz.table import render

#: A run "ends at rest" when its final joint speed norm is below this [rad/s]: the
#: bounded-and-stable goal's own threshold (:data:`torquemin.stability.FINAL_SPEED`).
REST_SPEED = FINAL_SPEED

#: (key, header) of the summary table, in order.
COLUMNS = (
    ("robot", "robot"),
    ("method", "method"),
    ("params", "parameters"),
    ("runs", "runs"),
    ("failed", "failed"),
    ("within_limits", "within limits, tracked"),
    ("at_rest", "at rest"),
    ("feasible_runs", "feasible"),
    ("success_on_feasible", "goal met on feasible"),
    ("optimum_ratio_median", "int/optimum [-] median"),
    ("optimum_ratio_p95", "p95"),
    ("in_box_on_infeasible", "in box on infeasible"),
    ("deviation_median_on_infeasible", "task deviation on infeasible median [m]"),
    ("unknown_share", "unknown"),
    ("peak_norm_torque_median", "peak |tau|/limit median"),
    ("peak_norm_torque_p95", "p95"),
    ("effort_median", "int ||tau||^2 median [N^2 m^2 s]"),
    ("effort_p95", "p95"),
    ("step_us_median", "step median [us]"),
    ("step_us_p95", "p95"),
)


@dataclass
class Summary:
    rows: list[dict]
    figures: list[Path]
    files: list[Path]
    #: One line per damaged part read around (``runs/`` parts that could not be read).
    warnings: list[str] = field(default_factory=list)

    def text(self) -> str:
        robots = {r["robot"] for r in self.rows}
        cols = [c for c in COLUMNS if c[0] != "robot" or len(robots) > 1]
        return render([h for _, h in cols], [[r[k] for k, _ in cols] for r in self.rows])

    def as_json(self) -> dict:
        """The summary as one JSON-ready object (see :func:`summary_json`)."""
        return summary_json(self.rows)


def _percentiles(values: np.ndarray) -> tuple[float | None, float | None]:
    values = values[np.isfinite(values)]
    if values.size == 0:
        return None, None
    return float(np.median(values)), float(np.percentile(values, 95))


def group_rows(table: Any) -> list[dict]:
    """One summary row per (robot, method, parameters), in the order first seen.

    ``within_limits`` (no torque over its limit *and* the task kept: max tracking error
    below the goal's :data:`~torquemin.core.stability.TRACKING`, so a run that abandoned
    the task is no success) and ``at_rest`` are shares of all runs of the group (a run
    that raised or broke down counts as neither); ``over_limit`` is the share of runs
    with a torque over its limit; the percentiles are over the runs with metrics. Peak
    normalised torque is max |tau_i| / limit_i (1 = at the limit). The columns on
    feasible and infeasible motions are those of :func:`feasibility_columns`.
    """
    data = table.to_pydict()
    data.update(optimum_join(data))
    count = table.num_rows
    groups: dict[tuple, list[int]] = {}
    for i in range(count):
        groups.setdefault((data["robot"][i], data["method"][i], data["params"][i]), []).append(i)

    def column(name: str, idx: list[int]) -> np.ndarray:
        values = data.get(name, [None] * count)
        return np.array([np.nan if values[i] is None else values[i] for i in idx], float)

    def order(item):  # robots as first seen, then the study's order of method sets
        (robot, _, _), idx = item
        sets = data.get("method_set_index", [0] * count)
        return robot_order[robot], min(sets[i] for i in idx)

    varying: dict[str, set[str]] = {}  # per method, the parameters its groups vary in
    for method in set(data["method"]):
        sets = [json.loads(p) for (_, m, p) in groups if m == method]
        varying[method] = {k for k in sets[0] if len({json.dumps(s.get(k)) for s in sets}) > 1}
    robot_order = {r: i for i, r in enumerate(dict.fromkeys(data["robot"]))}
    rows = []
    for (robot, method, params), idx in sorted(groups.items(), key=order):
        outcome = [data["outcome"][i] for i in idx]
        ok = np.array([o == "ok" for o in outcome])
        over = data.get("over_limit_fraction", [None] * count)
        in_box = np.array([o == "ok" and over[i] is not None and max(over[i]) == 0.0
                           for o, i in zip(outcome, idx)])
        tracked = np.nan_to_num(column("max_tracking_error", idx), nan=np.inf) \
            < TRACKING + TRACKING_TOL
        within = in_box & tracked
        final_speed = column("final_joint_speed_norm", idx)
        at_rest = ok & (np.nan_to_num(final_speed, nan=np.inf) < REST_SPEED)
        peak = _percentiles(column("peak_normalised_torque", idx))
        effort = _percentiles(column("torque_norm_sq_integral", idx))
        step = _percentiles(column("step_time_us_median", idx))
        rows.append({
            "robot": robot, "method": method, "params": describe_params(method, params, varying.get(method, set())),
            "params_json": params, "runs": len(idx), "failed": int((~ok).sum()),
            "within_limits": float(within.mean()), "at_rest": float(at_rest.mean()),
            "over_limit": float((ok & ~in_box).mean()),
            "peak_norm_torque_median": peak[0], "peak_norm_torque_p95": peak[1],
            "effort_median": effort[0], "effort_p95": effort[1],
            "step_us_median": step[0], "step_us_p95": step[1],
        })
        rows[-1].update(feasibility_columns(data, idx))
    return rows


def feasibility_columns(data: dict[str, list], idx: list[int]) -> dict:
    """The group ``idx``'s numbers on feasible and infeasible motions, from the columns
    ``data`` of a results table joined with :func:`~torquemin.sweeps.optimum.optimum_join`:

    - ``feasible_runs``: runs on motions whose bounded at-rest optimum in the goal's
      tube is ``feasible``; ``success_on_feasible``: the share of them that finished and
      meet :func:`torquemin.core.stability.goal` (column ``goal_ok``);
    - ``optimum_ratio_median`` / ``_p95``: of the runs' ``optimum_ratio`` (integral of
      ||tau||^2 over the optimum's in the run's tube) [-], over the runs that have one;
    - ``infeasible_runs``; ``in_box_on_infeasible``: the share of them that finished
      with no torque over its limit; ``deviation_median_on_infeasible``: their median
      max tracking error [m] (over the runs that finished); both ``None`` for the
      optimum, whose row there is IPOPT's last iterate, not a run;
    - ``unknown_runs`` and ``unknown_share``: runs on motions labelled ``unknown`` (IPOPT
      neither succeeded nor proved the motion infeasible, the optimum raised) or with
      no optimum in the study.

    A share or statistic over no runs is ``None``.
    """
    feas = [data["motion_feasibility"][i] for i in idx]
    empty = [None] * len(data["outcome"])

    def get(name: str, i: int):
        return data.get(name, empty)[i]

    feasible = [i for i, f in zip(idx, feas) if f == "feasible"]
    infeasible = [i for i, f in zip(idx, feas) if f == "infeasible"]
    unknown = len(idx) - len(feasible) - len(infeasible)

    def share(flags: list[bool]) -> float | None:
        return float(np.mean(flags)) if flags else None

    success = share([get("outcome", i) == "ok" and bool(get("goal_ok", i)) for i in feasible])
    ratios = np.array([get("optimum_ratio", i) for i in feasible
                       if get("optimum_ratio", i) is not None], float)
    ratio = _percentiles(ratios)
    # the optimum's row on a motion it labels infeasible is IPOPT's last iterate, no run
    controllers = [i for i in infeasible if data["method"][i] != OPTIMUM]
    in_box = share([get("outcome", i) == "ok" and get("over_limit_fraction", i) is not None
                    and max(get("over_limit_fraction", i)) == 0.0 for i in controllers])
    deviation = np.array([get("max_tracking_error", i) for i in controllers
                          if get("outcome", i) == "ok"
                          and get("max_tracking_error", i) is not None], float)
    return {"feasible_runs": len(feasible), "success_on_feasible": success,
            "optimum_ratio_median": ratio[0], "optimum_ratio_p95": ratio[1],
            "infeasible_runs": len(infeasible), "in_box_on_infeasible": in_box,
            "deviation_median_on_infeasible": _percentiles(deviation)[0],
            "unknown_runs": unknown, "unknown_share": unknown / len(idx) if idx else None}


#: The keys of each method's entry in :func:`summary_json`.
JSON_KEYS = ("method", "params", "runs", "feasible_runs", "success_on_feasible",
             "optimum_ratio_median", "optimum_ratio_p95", "in_box_on_infeasible",
             "unknown_runs", "robot", "params_json", "failed", "within_limits", "at_rest",
             "infeasible_runs", "deviation_median_on_infeasible", "unknown_share")


def summary_json(rows: list[dict]) -> dict:
    """The summary as one JSON-ready object: ``{"methods": [...]}``, one entry per row
    of :func:`group_rows` with the keys :data:`JSON_KEYS` (``params`` the parameters as
    an object, ``params_json`` as text)."""
    methods = []
    for row in rows:
        entry = {k: row.get(k) for k in JSON_KEYS}
        entry["params"] = json.loads(row["params_json"])
        methods.append(entry)
    return {"methods": methods}


def joined_runs(out: str | os.PathLike) -> Any:
    """The results table of the sweep folder ``out``, one row per run, with each run's
    ``optimum_ratio`` and its motion's feasibility joined in (see
    :func:`torquemin.sweeps.optimum.optimum_join`)."""
    return joined_table(load_table(out))


def summarize(out: str | os.PathLike, *, figures: bool = True) -> Summary:
    """Summarise the sweep folder ``out``: write ``summary.csv``, ``summary.txt``, the
    figures and ``summary.html`` (:mod:`torquemin.sweeps.page`) into it and return
    them (see :func:`group_rows` for the columns)."""
    folder = ResultsFolder(out)
    folder.info()  # refuse a folder that is not a sweep folder
    damaged: list = []
    table = folder.table(damaged=damaged)  # read around damaged parts, and say so
    rows = group_rows(table)
    summary = Summary(rows=rows, figures=[], files=[], warnings=[
        f"warning: skipped the damaged part {part} ("
        + ("rows unknown" if count is None else f"{count} rows") + "); rerun the sweep "
        "to set it aside and redo its runs" for part, count in damaged])
    if damaged:
        known = sum(count or 0 for _, count in damaged)
        unknown = sum(count is None for _, count in damaged)
        summary.warnings.append(
            f"warning: {len(damaged)} damaged parts skipped, {known} rows"
            + (f" (and {unknown} parts whose row count is unreadable)" if unknown else "")
            + f"; summarised {table.num_rows} rows")
    stale = other_code_warning(code_column(table), folder.path, "summarised with the rest")
    if stale:
        summary.warnings.append(stale)
    csv_path = folder.path / "summary.csv"
    keys = [k for k, _ in COLUMNS] + ["params_json"]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=keys, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    write_atomic(csv_path, buffer.getvalue())
    txt_path = folder.path / "summary.txt"
    write_atomic(txt_path, summary.text() + "\n")
    json_path = folder.path / "summary.json"
    write_atomic(json_path, json.dumps(summary.as_json(), indent=1) + "\n")
    summary.files += [csv_path, txt_path, json_path]
    if figures:
        summary.figures = save_figures(table, rows, folder.path)
    # the page ranks the worst runs by their optimum ratio where the study has one
    summary.files.append(write_summary_page(folder.path, rows, COLUMNS,
                                            joined_table(table).to_pydict(),
                                            summary.figures, folder.info()))
    return summary


# ---------------------------------------------------------------- figures
def describe_params(method: str, params_json: str,
                    shown: set[str] | frozenset[str] = frozenset()) -> str:
    """The parameters of a run in ``shown`` or different from the method's defaults
    ("defaults" if none, "-" for a method without parameters)."""
    params = json.loads(params_json)
    if not params:
        return "-"
    cls = METHODS.get(method)
    defaults = cls().describe_params() if cls is not None else \
        dict(OPTIMUM_DEFAULTS) if method == OPTIMUM else {}
    changed = {k: v for k, v in params.items() if k in shown or defaults.get(k) != v}
    return ", ".join(f"{k}={v}" for k, v in changed.items()) or "defaults"


def _label(row: dict) -> str:
    return row["method"] if row["params"] in ("-", "defaults") else \
        f"{row['method']} ({row['params']})"


def save_figures(table: Any, rows: list[dict], folder: Path) -> list[Path]:
    """``violation_vs_preview.png`` (share of runs over a torque limit against MBP's
    preview length, one line per method that has ``preview_steps``, a level for each
    other method but the optimum),
    ``peak_torque_distribution.png`` (peak normalised torque per method and parameter
    set) and, when the study has the optimum, ``optimum_ratio.png``
    (:func:`optimum_ratio_figure`)."""
    paths = []
    preview = {}
    for row in rows:
        params = json.loads(row["params_json"])
        if "preview_steps" in params:
            key = (row["robot"], row["method"], json.dumps(
                {k: v for k, v in params.items() if k != "preview_steps"}, sort_keys=True))
            preview.setdefault(key, []).append((params["preview_steps"], row["over_limit"]))
    if preview:
        fig, ax = plt.subplots(figsize=(6.4, 4.0))
        dts = sorted(set(table.column("dt").to_pylist()))
        for (robot, method, rest), points in preview.items():
            points.sort()
            # the parameters that differ from the method's defaults, not all of them
            changed = describe_params(method, rest)
            label = method if changed in ("-", "defaults") else f"{method} ({changed})"
            ax.plot([p for p, _ in points], [v for _, v in points], "o-", label=label,
                    color=method_color(method) if len(preview) <= 2 else None)
        # the optimum is no controller: on a motion it did not solve its row is IPOPT's
        # last iterate, not a run over a limit
        others = [r for r in rows if "preview_steps" not in json.loads(r["params_json"])
                  and r["method"] != OPTIMUM]
        for i, (row, style) in enumerate(zip(others, itertools.cycle([":", "--", "-."]))):
            ax.axhline(row["over_limit"], ls=style, lw=1.2,
                       color=f"C{(len(preview) + i) % 10}", label=f"{_label(row)} (no preview)")
        ax.set_xscale("log")
        ax.set_xlabel("preview length [control steps]"
                      + (f" (dt = {dts[0] * 1e3:g} ms)" if len(dts) == 1 else ""))
        ax.set_ylabel("share of runs over a torque limit [-]")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title("Torque-limit violations against preview length")
        paths.append(save_figure(fig, folder / "violation_vs_preview.png"))

    data = table.to_pydict()
    series, labels = [], []
    for row in rows:
        values = [v for r, m, p, v in zip(data["robot"], data["method"], data["params"],
                                          data.get("peak_normalised_torque", []))
                  if (r, m, p) == (row["robot"], row["method"], row["params_json"])
                  and v is not None]
        if values:
            series.append(values)
            labels.append(_label(row))
    if series:
        fig, ax = plt.subplots(figsize=(7.0, 0.35 * len(series) + 1.5))
        ax.boxplot(series, orientation="horizontal", tick_labels=labels, whis=(5, 95),
                   showfliers=True, flierprops={"markersize": 2})
        ax.axvline(1.0, color="red", lw=1, ls="--", label="torque limit")
        smallest = min(min(v) for v in series)
        if max(max(v) for v in series) > 20 * max(smallest, 1e-12):
            ax.set_xscale("log")
        ax.set_xlabel("peak normalised torque max |tau_i| / limit_i [-] (whiskers 5-95 %)")
        ax.invert_yaxis()
        ax.legend(fontsize=8, loc="lower right")
        ax.set_title("Peak normalised torque per method")
        paths.append(save_figure(fig, folder / "peak_torque_distribution.png"))
    ratio = optimum_ratio_figure(data, rows, folder)
    if ratio is not None:
        paths.append(ratio)
    return paths


def optimum_ratio_figure(data: dict[str, list], rows: list[dict], folder: Path) -> Path | None:
    """``optimum_ratio.png``: per method and parameter set, the runs' integral of
    ||tau||^2 over the bounded at-rest optimum's on the same motion in the same tube
    (dimensionless, log axis; box 25-75 %, whiskers 5-95 %, every run a dot), on the
    motions the optimum found feasible. ``None`` when no run has a ratio."""
    if "optimum_ratio" not in data:
        data = dict(data, **optimum_join(data))
    series, labels, names = [], [], []
    for row in rows:
        values = [v for r, m, p, f, v in zip(data["robot"], data["method"], data["params"],
                                             data["motion_feasibility"], data["optimum_ratio"])
                  if (r, m, p) == (row["robot"], row["method"], row["params_json"])
                  and f == "feasible" and v is not None and v > 0]
        if values:
            series.append(values)
            labels.append(_label(row) if len({r["robot"] for r in rows}) == 1
                          else f"{_label(row)} [{row['robot']}]")
            names.append(row["method"])
    if not series:
        return None
    fig, ax = plt.subplots(figsize=(7.0, 0.4 * len(series) + 1.6))
    ax.boxplot(series, orientation="horizontal", tick_labels=labels, whis=(5, 95),
               showfliers=False)
    rng = np.random.default_rng(0)  # jitter of the dots only
    for k, (values, name) in enumerate(zip(series, names), start=1):
        ax.plot(values, k + rng.uniform(-0.18, 0.18, len(values)), ".", ms=3, alpha=0.5,
                color=method_color(name))
    ax.axvline(1.0, color="black", lw=1, ls="--", label="the optimum (ratio 1)")
    ax.set_xscale("log")
    from matplotlib.ticker import FormatStrFormatter, NullFormatter

    everything = [v for values in series for v in values]
    ax.xaxis.set_major_formatter(FormatStrFormatter("%g"))
    ax.xaxis.set_minor_formatter(FormatStrFormatter("%g") if max(everything)
                                 < 10 * min(everything) else NullFormatter())
    ax.set_xlabel("integral of ||tau||^2 over the bounded at-rest optimum's, same motion "
                  "and tube [-]")
    ax.invert_yaxis()
    ax.grid(True, axis="x", which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title("Effort over the per-motion optimum (feasible motions)")
    return save_figure(fig, folder / "optimum_ratio.png")

