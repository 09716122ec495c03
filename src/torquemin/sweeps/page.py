"""``summary.html`` of a sweep folder: one self-contained page (figures embedded as
base64) with the per-method table, every figure, the study as it was run and the worst
runs of each method with the command that re-runs each one alone.

The table shows whatever columns the summary rows carry: the known ones with their
headers (``columns``), any others under their key, so that columns added to
:mod:`torquemin.sweeps.summarize` appear without a change here.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
from pathlib import Path
from typing import Any, Sequence

from torquemin._files import write_atomic
from torquemin._version import __version__
from torquemin.sweeps.rerun import rerun_command

#: Runs listed per method and parameter set (after every failed one).
WORST_RUNS = 3
#: Per-run columns that rank the worst runs, the first the table has (largest first):
#: the run's integral of ||tau||^2 over the whole-motion optimum's, else its peak
#: |tau_i| / limit_i.
RANKING = (("optimum_ratio", "int ||tau||^2 / optimum's [-]"),
           ("peak_normalised_torque", "peak |tau|/limit [-]"))
#: Per-run facts shown beside each worst run: (column, header).
RUN_FACTS = (("motion_id", "motion"), ("outcome", "outcome"),
             ("peak_normalised_torque", "peak |tau|/limit [-]"),
             ("torque_norm_sq_integral", "int ||tau||^2 [N^2 m^2 s]"),
             ("final_joint_speed_norm", "final ||qd|| [rad/s]"),
             ("max_tracking_error", "max tracking error [m]"))

CSS = """
body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;font-size:13px;margin:1em 0}
th,td{border:1px solid #ccc;padding:3px 7px;text-align:right;vertical-align:top}
th{background:#f2f2f2}td.l,th.l{text-align:left}
figure{margin:2em 0}img{max-width:100%}figcaption{font-size:14px;margin-top:.4em}
pre{background:#f6f8fa;padding:.8em;overflow:auto;font-size:12px}
code{font-size:12px;white-space:nowrap}.fail{color:#b00020}
"""


def cell(value: Any) -> str:
    """A table cell: floats to 3 significant digits, missing values as ``-``."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.3g}"
    if isinstance(value, (list, tuple)):
        return ", ".join(cell(v) for v in value)
    return str(value)


def table_columns(rows: Sequence[dict], columns: Sequence[tuple[str, str]],
                  hidden: Sequence[str] = ("params_json",)) -> list[tuple[str, str]]:
    """``(key, header)`` of every key the rows carry: those of ``columns`` first, in
    its order, then the others under their own key; ``robot`` only when it varies."""
    present: dict[str, None] = {}
    for row in rows:
        present.update(dict.fromkeys(row))
    known = dict(columns)
    out = [(k, h) for k, h in columns if k in present]
    out += [(k, k.replace("_", " ")) for k in present if k not in known]
    robots = {row.get("robot") for row in rows}
    return [(k, h) for k, h in out if k not in hidden and (k != "robot" or len(robots) > 1)]


def _table(headers: Sequence[str], rows: Sequence[Sequence[str]], left: int = 0) -> str:
    def tag(kind: str, i: int, text: str) -> str:
        cls = " class='l'" if i < left else ""
        return f"<{kind}{cls}>{text}</{kind}>"

    head = "".join(tag("th", i, html.escape(h)) for i, h in enumerate(headers))
    body = "".join("<tr>" + "".join(tag("td", i, c) for i, c in enumerate(r)) + "</tr>"
                   for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def worst_runs(data: dict[str, list], limit: int = WORST_RUNS) -> list[dict]:
    """Per (robot, method, parameters), in the order first seen: its runs that did not
    finish (``outcome`` other than ``ok``: raised or broke down), then its ``limit``
    finished runs with the largest value of the first :data:`RANKING` column the table
    has. ``data``: the run table as columns (``table.to_pydict()``). Each entry:
    ``{"robot", "method", "params", "ranking": (key, header), "failed": [i...],
    "worst": [i...]}`` with row indices into ``data``."""
    count = len(data.get("run_id", []))
    groups: dict[tuple, list[int]] = {}
    for i in range(count):
        groups.setdefault((data["robot"][i], data["method"][i], data["params"][i]), []).append(i)
    out = []
    for (robot, method, params), idx in groups.items():
        failed = [i for i in idx if data["outcome"][i] != "ok"]
        key, header = RANKING[-1]
        for k, h in RANKING:
            values = data.get(k)
            if values is not None and any(values[i] is not None for i in idx):
                key, header = k, h
                break
        values = data.get(key, [None] * count)
        ranked = sorted((i for i in idx if i not in failed and values[i] is not None
                         and not math.isnan(values[i])), key=lambda i: -values[i])
        out.append({"robot": robot, "method": method, "params": params,
                    "ranking": (key, header), "failed": failed, "worst": ranked[:limit]})
    return out


def _worst_html(folder: Path, data: dict[str, list], labels: dict[tuple, str]) -> str:
    parts = []
    for group in worst_runs(data):
        key, header = group["ranking"]
        label = labels.get((group["robot"], group["method"], group["params"]),
                           f"{group['method']} {group['params']}")
        facts = [(k, h) for k, h in RUN_FACTS if k in data and k != key]
        headers = ["run id", header] + [h for _, h in facts] + ["error", "re-run it alone"]
        rows = []
        for i in group["failed"] + group["worst"]:
            error = data.get("error", [None] * (i + 1))[i]
            rows.append([html.escape(data["run_id"][i]),
                         cell(data.get(key, [None] * (i + 1))[i])]
                        + [html.escape(cell(data[k][i])) for k, _ in facts]
                        + [f"<span class='fail'>{html.escape(error)}</span>" if error else "",
                           f"<code>{html.escape(rerun_command(folder, data['run_id'][i]))}</code>"])
        n_failed = len(group["failed"])
        parts.append(f"<h3>{html.escape(label)}</h3><p>{n_failed} run(s) did not finish"
                     f"{' (listed first)' if n_failed else ''}; then the "
                     f"{len(group['worst'])} finished run(s) with the largest "
                     f"{html.escape(header)}.</p>")
        parts.append(_table(headers, rows, left=1) if rows else "")
    return "\n".join(parts)


def summary_page(folder: str | os.PathLike, rows: Sequence[dict],
                 columns: Sequence[tuple[str, str]], data: dict[str, list],
                 figures: Sequence[Path], info: dict) -> str:
    """The HTML text of ``summary.html`` (see the module docstring). ``rows``: the
    summary rows; ``columns``: known ``(key, header)``; ``data``: the run table as
    columns; ``figures``: PNG files; ``info``: the folder's ``study.json``."""
    folder = Path(folder)
    name = str(info.get("study", folder.name))
    cols = table_columns(rows, columns)
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
             f"<title>torquemin sweep {html.escape(name)}</title><style>{CSS}</style></head>"
             "<body>", f"<h1>Sweep {html.escape(name)}</h1>",
             f"<p>{html.escape(str(info.get('description', '')))}</p>",
             f"<p>Folder {html.escape(str(folder))}: {len(data.get('run_id', []))} runs "
             f"finished; study file {html.escape(str(info.get('source', '?')))}, fingerprint "
             f"{html.escape(str(info.get('fingerprint', '?')))}, created "
             f"{html.escape(str(info.get('created', '?')))} by torquemin "
             f"{html.escape(str(info.get('created_by', '?')))}; this page by torquemin "
             f"{html.escape(__version__)}.</p>",
             "<h2>Per method and parameters</h2>",
             "<p>One row per method and parameter set; shares are of all its runs, "
             "percentiles over the runs with metrics. Peak |tau|/limit is max_i |tau_i| / "
             "limit_i (1 = at the limit).</p>",
             _table([h for _, h in cols],
                    [[html.escape(cell(r.get(k))) for k, _ in cols] for r in rows],
                    left=sum(1 for k, _ in cols if k in ("robot", "method", "params")))]
    if figures:
        parts.append("<h2>Figures</h2>")
    for path in figures:
        path = Path(path)
        data64 = base64.b64encode(path.read_bytes()).decode()
        parts.append(f"<figure id='{html.escape(path.stem)}'><img src='data:image/png;base64,"
                     f"{data64}' alt='{html.escape(path.stem)}'><figcaption>"
                     f"{html.escape(path.name)}</figcaption></figure>")
    labels = {(r.get("robot"), r.get("method"), r.get("params_json")):
              f"{r.get('method')} ({r.get('params')})" for r in rows}
    parts += ["<h2>The worst runs of each method</h2>",
              "<p>Each command simulates that run alone again, from the study definition "
              "kept in this folder, and prints its metrics (add <code>--out DIR</code> for "
              "its result, torque figure and, for a URDF robot, its 3-D page).</p>",
              _worst_html(folder, data, labels),
              "<h2>The study as run</h2>",
              "<p>The definition kept in study.json (the study file as parsed when the "
              "folder was created).</p>",
              f"<pre>{html.escape(json.dumps(info.get('definition', {}), indent=1))}</pre>",
              "</body></html>"]
    return "\n".join(parts)


def write_summary_page(folder: str | os.PathLike, rows: Sequence[dict],
                       columns: Sequence[tuple[str, str]], data: dict[str, list],
                       figures: Sequence[Path], info: dict) -> Path:
    """Write ``summary.html`` into ``folder`` (atomically) and return its path."""
    return write_atomic(Path(folder) / "summary.html",
                        summary_page(folder, rows, columns, data, figures, info))
