"""The table and figures of a sweep folder: per method and parameter set, how often the
torque limits held, how often the arm ended at rest, and the spread of peak torque,
effort and step time."""

from __future__ import annotations

import csv
import io
import itertools
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
import numpy as np

from torquemin._files import write_atomic
from torquemin.core.stability import FINAL_SPEED
from torquemin.methods.registry import METHODS
from torquemin.sweeps.page import write_summary_page
from torquemin.sweeps.sweep import ResultsFolder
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
    ("within_limits", "within limits"),
    ("at_rest", "at rest"),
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


def _percentiles(values: np.ndarray) -> tuple[float | None, float | None]:
    values = values[np.isfinite(values)]
    if values.size == 0:
        return None, None
    return float(np.median(values)), float(np.percentile(values, 95))


def group_rows(table) -> list[dict]:
    """One summary row per (robot, method, parameters), in the order first seen.

    ``within_limits`` and ``at_rest`` are shares of all runs of the group (a run that
    raised or broke down counts as neither); the percentiles are over the runs with
    metrics. Peak normalised torque is max |tau_i| / limit_i (1 = at the limit).
    """
    data = table.to_pydict()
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
        within = np.array([o == "ok" and over[i] is not None and max(over[i]) == 0.0
                           for o, i in zip(outcome, idx)])
        final_speed = column("final_joint_speed_norm", idx)
        at_rest = ok & (np.nan_to_num(final_speed, nan=np.inf) < REST_SPEED)
        peak = _percentiles(column("peak_normalised_torque", idx))
        effort = _percentiles(column("torque_norm_sq_integral", idx))
        step = _percentiles(column("step_time_us_median", idx))
        rows.append({
            "robot": robot, "method": method, "params": describe_params(method, params, varying.get(method, set())),
            "params_json": params, "runs": len(idx), "failed": int((~ok).sum()),
            "within_limits": float(within.mean()), "at_rest": float(at_rest.mean()),
            "peak_norm_torque_median": peak[0], "peak_norm_torque_p95": peak[1],
            "effort_median": effort[0], "effort_p95": effort[1],
            "step_us_median": step[0], "step_us_p95": step[1],
        })
    return rows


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
    csv_path = folder.path / "summary.csv"
    keys = [k for k, _ in COLUMNS] + ["params_json"]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=keys, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    write_atomic(csv_path, buffer.getvalue())
    txt_path = folder.path / "summary.txt"
    write_atomic(txt_path, summary.text() + "\n")
    summary.files += [csv_path, txt_path]
    if figures:
        summary.figures = save_figures(table, rows, folder.path)
    summary.files.append(write_summary_page(folder.path, rows, COLUMNS, table.to_pydict(),
                                            summary.figures, folder.info()))
    return summary


# ---------------------------------------------------------------- figures
def describe_params(method: str, params_json: str, shown: set[str] = frozenset()) -> str:
    """The parameters of a run in ``shown`` or different from the method's defaults
    ("defaults" if none, "-" for a method without parameters)."""
    params = json.loads(params_json)
    if not params:
        return "-"
    cls = METHODS.get(method)
    defaults = cls().describe_params() if cls is not None else {}
    changed = {k: v for k, v in params.items() if k in shown or defaults.get(k) != v}
    return ", ".join(f"{k}={v}" for k, v in changed.items()) or "defaults"


def _label(row: dict) -> str:
    return row["method"] if row["params"] in ("-", "defaults") else \
        f"{row['method']} ({row['params']})"


def save_figures(table, rows: list[dict], folder: Path) -> list[Path]:
    """``violation_vs_preview.png`` (share of runs over a torque limit against MBP's
    preview length, one line per method that has ``preview_steps``) and
    ``peak_torque_distribution.png`` (peak normalised torque per method and parameter
    set)."""
    paths = []
    preview = {}
    for row in rows:
        params = json.loads(row["params_json"])
        if "preview_steps" in params:
            key = (row["robot"], row["method"], json.dumps(
                {k: v for k, v in params.items() if k != "preview_steps"}, sort_keys=True))
            preview.setdefault(key, []).append((params["preview_steps"],
                                                1.0 - row["within_limits"]))
    if preview:
        fig, ax = plt.subplots(figsize=(6.4, 4.0))
        dts = sorted(set(table.column("dt").to_pylist()))
        for (robot, method, rest), points in preview.items():
            points.sort()
            label = method if rest == "{}" or len(preview) == 1 else f"{method} {rest}"
            ax.plot([p for p, _ in points], [v for _, v in points], "o-", label=label,
                    color=method_color(method) if len(preview) <= 2 else None)
        others = [r for r in rows if "preview_steps" not in json.loads(r["params_json"])]
        for i, (row, style) in enumerate(zip(others, itertools.cycle([":", "--", "-."]))):
            ax.axhline(1.0 - row["within_limits"], ls=style, lw=1.2,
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
    return paths

