"""Tables and the results page of a study folder: results.csv, results.md,
preview_sweep.csv and a self-contained report.html (figures embedded as base64).

Every verdict on the report's findings comes from :mod:`torquemin.findings`, computed
from the saved results.
"""

from __future__ import annotations

import base64
import csv
import html
import io
from pathlib import Path
from typing import Any, Sequence

from torquemin._files import write_atomic
from torquemin._version import __version__
from torquemin.core import stability
from torquemin.core.metrics import LIMIT_TOL, metrics
from torquemin.methods.registry import REPORT_METHODS
from torquemin.report import findings
from torquemin.report.comparison import (comparison_columns, comparison_markdown,
                                         format_cell, study_comparison_rows)
from torquemin.report.figures import beyond_results, sweep_rows
from torquemin.report.findings import Claim
from torquemin.report.folder import (FIGURE_KINDS, ReportFolder, RunSpec, STUDY_METHODS,
                                     mbp_run)
from torquemin.viz.plotting import method_label, result_label

#: Scalar metric columns of results.csv, after scenario, method and the per-joint ones.
SCALAR_COLUMNS = ("steps", "dt", "peak_normalised_torque", "max_torque_norm",
                  "torque_norm_sq_integral", "max_joint_speed_norm", "final_joint_speed_norm",
                  "max_tracking_error", "step_time_us_median")
#: Per-joint metric columns, one column per joint (``peak_abs_torque_1`` ...).
JOINT_COLUMNS = ("peak_abs_torque", "over_limit_fraction")

#: One sentence per figure: what it shows.
DESCRIPTIONS = {
    "torque_profiles": "Torque of each joint over time for MTN, MTNB, PTR and MBP, limits "
                       "dashed; a curve that leaves the panel is clipped and its peak named.",
    "arm_motions": "The arm at evenly spaced instants for each method: the start black, "
                   "the end thick in the method's colour, the end-effector path dotted.",
    "damped": "Torque of each joint for the damped MTND and MBPD (dashed) against MTN and "
              "MBP, limits dashed.",
    "norms": "Norm of the joint torques [N m] and of the joint velocities [rad/s] over "
             "time for MTN, MTNB, PTR and MBP.",
    "future_torque": "Norm of the torque each method estimates for its preview instant: "
                     "PTR one step ahead, MBP 100 and 500 steps ahead.",
    "preview_sweep": "MBP's peak |tau| per joint (limits dashed) and final ||qd|| against "
                     "its preview length T from 100 Ts to 900 Ts.",
    "beyond": "Torque of each joint (limits dashed), ||tau|| [N m] and ||qd|| [rad/s] over "
              "time for {new} (bold) beside the report's {old} (faint).",
}
#: The report's figure for each of our figures, per scenario.
REPORT_FIGURES = {
    "short": {"torque_profiles": "figure 1 (top)", "arm_motions": "figure 1 (bottom)",
              "damped": "figure 3 (top)", "norms": "figure 4", "future_torque": "figure 6",
              "preview_sweep": "the text only"},
    "long": {"torque_profiles": "figure 2 (top)", "arm_motions": "figure 2 (bottom)",
             "damped": "figure 3 (bottom)", "norms": "figure 5", "future_torque": "figure 7",
             "preview_sweep": "the text only"},
}


# ------------------------------------------------------------------ data
def study_rows(folder: ReportFolder) -> list[dict[str, Any]]:
    """The metrics of every scenario and study method, in order."""
    return [metrics(folder.result(RunSpec(s, m))) for s in folder.scenarios for m in STUDY_METHODS]


def flat_row(values: dict[str, Any]) -> dict[str, Any]:
    """A metrics dict as one CSV row: per-joint lists spread over numbered columns,
    statuses as ``label:count`` joined by ``;``."""
    row: dict[str, Any] = {"scenario": values["scenario"], "method": values["method"]}
    for key in JOINT_COLUMNS:
        for j, v in enumerate(values[key], start=1):
            row[f"{key}_{j}"] = v
    for key in SCALAR_COLUMNS:
        row[key] = values[key]
    row["status_counts"] = ";".join(f"{k}:{v}" for k, v in values["status_counts"].items())
    row["error"] = values["error"] or ""
    return row


def _csv_text(rows: Sequence[dict[str, Any]]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    return buffer.getvalue()


def sweep_table_rows(folder: ReportFolder) -> list[dict[str, Any]]:
    out = []
    for s in folder.scenarios:
        for values in sweep_rows(folder, s):
            row = {"scenario": s, "preview_steps": values["preview_steps"],
                   "preview_time": values["preview_time"]}
            for j, v in enumerate(values["peak_abs_torque"], start=1):
                row[f"peak_abs_torque_{j}"] = v
            row["final_joint_speed_norm"] = values["final_joint_speed_norm"]
            row["max_tracking_error"] = values["max_tracking_error"]
            row["error"] = values["error"] or ""
            out.append(row)
    return out


def claims_for(folder: ReportFolder, scenario: str, kind: str) -> list[Claim]:
    """The report's findings about figure ``kind`` of ``scenario``, checked on this run."""
    if kind == "preview_sweep":
        return findings.preview_sweep(sweep_rows(folder, scenario)) \
            if scenario in REPORT_FIGURES else []
    builder = findings.FIGURE_FINDINGS.get(kind, {}).get(scenario)
    if builder is None:
        return []
    return builder(lambda m: folder.result(RunSpec(scenario, m)),
                   lambda p: folder.result(mbp_run(scenario, p)))


def study_claims(folder: ReportFolder, rows: Sequence[dict]) -> list[Claim]:
    """Findings about the whole study: tracking error, and the report's conclusion."""
    out = [findings.tracking(list(rows))]
    if "long" in folder.scenarios:
        out.append(findings.conclusion(lambda m: folder.result(RunSpec("long", m)),
                                       STUDY_METHODS))
    return out


# ------------------------------------------------------------------ markdown
def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    if isinstance(v, list):
        return ", ".join(_fmt(x) for x in v)
    return str(v)


MD_COLUMNS = (
    ("scenario", lambda m: m["scenario"]),
    ("method", lambda m: method_label(m["method"])),
    ("peak |tau| per joint [N m]", lambda m: ", ".join(f"{x:.3g}" for x in m["peak_abs_torque"])),
    ("over limit [% of steps]", lambda m: ", ".join(f"{100 * x:.1f}" for x in m["over_limit_fraction"])),
    ("max ||tau|| [N m]", lambda m: _fmt(m["max_torque_norm"])),
    ("int ||tau||^2 dt [N^2 m^2 s]", lambda m: _fmt(m["torque_norm_sq_integral"])),
    ("max ||qd|| [rad/s]", lambda m: _fmt(m["max_joint_speed_norm"])),
    ("final ||qd|| [rad/s]", lambda m: _fmt(m["final_joint_speed_norm"])),
    ("max tracking error [m]", lambda m: f"{m['max_tracking_error']:.2e}"),
    ("median step [us]", lambda m: f"{m['step_time_us_median']:.0f}"),
    ("statuses", lambda m: ", ".join(f"{k} {v}" for k, v in m["status_counts"].items())),
)


def _md_table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    def cells(items: Sequence[str]) -> str:  # a literal | inside a cell must be escaped
        return "| " + " | ".join(str(c).replace("|", "\\|") for c in items) + " |"

    lines = [cells(headers), "|" + "---|" * len(headers)] + [cells(r) for r in rows]
    return "\n".join(lines)


def _verdict(claim: Claim) -> str:
    return "agrees" if claim.agrees else "does NOT agree"


def markdown(folder: ReportFolder, rows: Sequence[dict], sweep: Sequence[dict],
             claims: dict[tuple[str, str], list[Claim]], general: Sequence[Claim],
             optimum: Sequence[dict] | None = None) -> str:
    out = [f"# Results (torquemin {__version__})", "",
           "One row per scenario and method; report parameters; SI units.", ""]
    out.append(_md_table([h for h, _ in MD_COLUMNS],
                         [[f(m) for _, f in MD_COLUMNS] for m in rows]))
    errors = [m for m in rows if m["error"]]
    for m in errors:
        out += ["", f"- {m['scenario']} / {method_label(m['method'])}: {m['error']}"]
    joints = len(rows[0]["peak_abs_torque"])
    out += ["", "## MBP preview sweep", ""]
    out.append(_md_table(["scenario", "preview T [steps]", "T [s]"]
                         + [f"peak |tau_{j + 1}| [N m]" for j in range(joints)]
                         + ["final ||qd|| [rad/s]", "max tracking error [m]"],
                         [[r["scenario"], str(r["preview_steps"]), f"{r['preview_time']:.2f}"]
                          + [f"{r[f'peak_abs_torque_{j + 1}']:.3g}" for j in range(joints)]
                          + [f"{r['final_joint_speed_norm']:.3g}",
                             f"{r['max_tracking_error']:.2e}"] for r in sweep]))
    out += ["", "## The report's findings, checked on this run", ""]
    for claim in general:
        out.append(f"- **{_verdict(claim)}**: {claim.text} {claim.evidence}")
    for (scenario, kind), items in claims.items():
        for claim in items:
            out.append(f"- **{_verdict(claim)}** ({scenario}, {kind.replace('_', ' ')}): "
                       f"{claim.text} {claim.evidence}")
    if optimum:
        out += ["", "## Against the whole-motion optimum", "", optimum_note(optimum), "",
                comparison_markdown(optimum)]
        for scenario in folder.scenarios:
            if "beyond" in folder.figure_kinds():
                out += ["", f"- {scenario} (figure `figures/{scenario}_beyond.png`): "
                        + beyond_caption(folder, scenario, optimum)]
    return "\n".join(out) + "\n"


# ------------------------------------------------------------------ html
CSS = """
body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;font-size:13px;margin:1em 0}
th,td{border:1px solid #ccc;padding:3px 7px;text-align:right}
th{background:#f2f2f2}td:nth-child(-n+2){text-align:left}
figure{margin:2em 0}img{max-width:100%}figcaption{font-size:14px;margin-top:.4em}
.yes{color:#176b2c}.no{color:#b00020}li{margin:.3em 0}
"""

def _html_table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>"
                   for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _claims_html(items: Sequence[Claim]) -> str:
    if not items:
        return ""
    lis = []
    for c in items:
        cls, word = ("yes", "This run agrees") if c.agrees else ("no", "This run does not agree")
        lis.append(f'<li><span class="{cls}"><b>{word}</b></span> with the report: '
                   f"{html.escape(c.text)} <small>{html.escape(c.evidence)}</small></li>")
    return "<ul>" + "".join(lis) + "</ul>"


def _settings(folder: ReportFolder) -> str:
    """The control settings of each scenario, as run."""
    import numpy as np

    parts = []
    for name in folder.scenarios:
        sc = folder.scenario(name)
        kp = ", ".join(f"{v:g}" for v in np.diag(sc.kp))
        kd = ", ".join(f"{v:g}" for v in np.diag(sc.kd))
        parts.append(f"{name}: Ts = {1e3 * sc.dt:g} ms, K_P = diag({kp}) 1/s^2, "
                     f"K_D = diag({kd}) 1/s, motion {sc.trajectory.duration:.4f} s")
    return "; ".join(parts)


#: What the optimum table of results.md and report.html says.
OPTIMUM_NOTE = ("Each method's integral of ||tau||^2 over that of the bounded and of the "
                "bounded, at-rest whole-motion optimum (`torquemin optimal`, task in a "
                "tube of the tracking error's size); a ratio below 1 is possible only for a "
                "run outside the bounds (or, against the at-rest one, not at rest).")


def goal_note() -> str:
    """What the goal column means, with the thresholds of :mod:`torquemin.stability`."""
    return (f"Issue 5 goal (`torquemin.stability.goal`, on the run as saved, without the "
            f"0.5 s hold): no torque over a limit by more than {LIMIT_TOL:g} N m, final "
            f"||qd|| < {stability.FINAL_SPEED:g} rad/s, max tracking error < "
            f"{stability.TRACKING:g} m, and no torque step larger than "
            f"{100 * stability.CHATTER_STEP:g} % of a limit away from the reference's "
            "acceleration jumps; 'no' names the parts missed.")


def optimum_note(optimum: Sequence[dict]) -> str:
    """The note above the comparison table (the goal's only when the rows carry it)."""
    return OPTIMUM_NOTE + (" " + goal_note() if optimum and "goal" in optimum[0] else "")


def _names(labels: Sequence[str]) -> str:
    labels = list(labels)
    return labels[0] if len(labels) == 1 else ", ".join(labels[:-1]) + " and " + labels[-1]


def beyond_caption(folder: ReportFolder, scenario: str, optimum: Sequence[dict]) -> str:
    """The ``beyond`` figure's caption: what it shows, then this run's numbers for its
    bold curves (from the comparison rows)."""
    old, new = beyond_results(folder, scenario)
    text = DESCRIPTIONS["beyond"].format(new=_names([result_label(r) for r in new]),
                                         old=_names([method_label(m) for m in REPORT_METHODS]))
    rows = {r["method"]: r for r in optimum if r["scenario"] == scenario}
    facts = []
    for result in new:
        if result.method == "optimal":
            continue
        row = rows[result.method]
        facts.append(
            f"{method_label(result.method)} {'stays in' if row['in_bounds'] else 'leaves'} "
            f"the bounds, ends at {row['final_joint_speed_norm']:.3g} rad/s and uses "
            f"{row['ratio_bounded_rest']:.3g} times the bounded at-rest optimum's integral "
            f"of ||tau||^2" + (f" (issue 5 goal: {row['goal_text']})" if "goal_text" in row
                               else ""))
    rest = [r for r in optimum if r["scenario"] == scenario and r["method"].startswith(
        "optimal (bounded, at rest)")]
    if rest:
        facts.append(f"the bounded at-rest optimum's integral is "
                     f"{rest[0]['torque_norm_sq_integral']:.3g} N^2 m^2 s")
    return text + (" On this run: " + "; ".join(facts) + "." if facts else "")


#: What each video shows.
VIDEO_CAPTIONS = {"methods": "the report's four methods (MTN, MTNB, PTR, MBP)",
                  "bounded": "the bounded methods (MBPB, MBPBD, MBPBR) and MPC"}


def _video_html(folder: ReportFolder, scenario: str, kind: str, video: Path) -> str:
    """A video, embedded (base64) so that the page stays one file; its caption names
    the file it was read from."""
    rel = video.relative_to(folder.root).as_posix()
    mime = "video/mp4" if video.suffix == ".mp4" else "image/gif"
    data = f"data:{mime};base64,{base64.b64encode(video.read_bytes()).decode()}"
    tag = (f"<video controls loop src='{data}' style='max-width:100%'></video>"
           if video.suffix == ".mp4" else f"<img src='{data}' alt='{scenario} {kind} video'>")
    return (f"<figure id='{scenario}_{kind}_video' data-file='{rel}'>{tag}<figcaption>Video "
            f"(also the file {html.escape(rel)}): {VIDEO_CAPTIONS[kind]} side by side in real "
            "time; a red ring marks a joint whose torque is over its limit.</figcaption>"
            "</figure>")


PAGE3D_DESCRIPTION = (
    "The robot's meshes moving in 3-D for every method (switch with the buttons or keys "
    "1-9; play, pause and a time slider), links coloured by |tau_i|/limit_i of the joint "
    "that drives them (red over the limit), a ring on each joint over its speed limit "
    "where the robot has one, the end-effector path and the desired line. One offline "
    "file ({size}), next to this page.")


def _page3d_html(folder: ReportFolder, scenario: str, claims: Sequence[Claim]) -> str:
    """The link to the scenario's 3-D page (URDF robots with meshes), with the torque
    figure's verdicts; for such a robot without the page, why it is missing."""
    from torquemin.report.figures import page3d_path
    from torquemin.viz.page3d import ThreeNotFoundError, find_three, mesh_source

    if mesh_source(folder.scenario(scenario).robot) is None:
        return ""
    path = page3d_path(folder, scenario)
    if not path.is_file():
        try:
            find_three()
            why = "it was not written (run `torquemin plot` on this folder)"
        except ThreeNotFoundError as exc:
            why = str(exc)
        return (f"<figure id='{scenario}_3d'><figcaption>No 3-D page for {html.escape(scenario)}"
                f": {html.escape(why)}</figcaption></figure>")
    rel = path.relative_to(folder.root).as_posix()
    size = f"{path.stat().st_size / 1e6:.1f} MB"
    return (f"<figure id='{scenario}_3d'><p><a href='{rel}'><b>Open the 3-D view of "
            f"{html.escape(scenario)}</b></a> ({html.escape(rel)})</p><figcaption>"
            f"{html.escape(PAGE3D_DESCRIPTION.format(size=size))}{_claims_html(claims)}"
            "</figcaption></figure>")


def page(folder: ReportFolder, rows: Sequence[dict], sweep: Sequence[dict],
         claims: dict[tuple[str, str], list[Claim]], general: Sequence[Claim],
         optimum: Sequence[dict] | None = None) -> str:
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
             f"<title>torquemin: reproducing the report</title><style>{CSS}</style></head><body>",
             "<h1>Torque minimisation for redundant manipulators: this run</h1>",
             f"<p>torquemin {html.escape(__version__)}; {html.escape(_settings(folder))}; "
             "methods at their report defaults. Every verdict below is computed from this "
             "run's results; the thresholds are in each line.</p>",
             "<h2>Results</h2>",
             _html_table([h for h, _ in MD_COLUMNS], [[f(m) for _, f in MD_COLUMNS]
                                                         for m in rows]),
             _claims_html(general)]
    if optimum:
        columns = comparison_columns(optimum)
        parts += ["<h2>Against the whole-motion optimum</h2>",
                  f"<p>{html.escape(optimum_note(optimum))}</p>",
                  _html_table([h for _, h in columns],
                              [[format_cell(r[k]) for k, _ in columns] for r in optimum])]
    joints = len(rows[0]["peak_abs_torque"])
    for scenario in folder.scenarios:
        parts.append(f"<h2>The {html.escape(scenario)} motion</h2>")
        for kind in folder.figure_kinds():
            path = folder.figure_path(scenario, kind)
            if not path.is_file():
                continue
            data = base64.b64encode(path.read_bytes()).decode()
            if kind == "beyond":  # beyond the report: no counterpart, no finding
                text = beyond_caption(folder, scenario, optimum or [])
            else:
                ref = REPORT_FIGURES.get(scenario, {}).get(kind)
                where = f" The report's counterpart: {ref}." if ref else ""
                none = ("" if claims.get((scenario, kind))
                        else " The report states no finding about it to check.")
                text = DESCRIPTIONS[kind] + where + none
            items = claims.get((scenario, kind), [])
            parts.append(
                f"<figure id='{scenario}_{kind}'><img src='data:image/png;base64,{data}' "
                f"alt='{scenario} {kind}' data-file='{path.relative_to(folder.root).as_posix()}'>"
                f"<figcaption>{html.escape(text)}{_claims_html(items)}</figcaption></figure>")
            if kind == "torque_profiles":
                parts.append(_page3d_html(folder, scenario, items))
            if kind == "preview_sweep":
                mine = [r for r in sweep if r["scenario"] == scenario]
                parts.append(_html_table(
                    ["preview T [steps]", "T [s]"] + [f"peak |tau_{j + 1}| [N m]"
                                                      for j in range(joints)]
                    + ["final ||qd|| [rad/s]", "max tracking error [m]"],
                    [[str(r["preview_steps"]), f"{r['preview_time']:.2f}"]
                     + [f"{r[f'peak_abs_torque_{j + 1}']:.3g}" for j in range(joints)]
                     + [f"{r['final_joint_speed_norm']:.3g}", f"{r['max_tracking_error']:.2e}"]
                     for r in mine]))
        for kind in folder.video_kinds(scenario):
            for suffix in (".mp4", ".gif"):
                video = Path(f"{folder.video_stem(scenario, kind)}{suffix}")
                if video.is_file():
                    parts.append(_video_html(folder, scenario, kind, video))
    parts.append("</body></html>")
    return "\n".join(parts)


def write_reports(folder: ReportFolder) -> list[Path]:
    """Write results.csv, results.md, preview_sweep.csv and report.html into the folder
    (atomically); return their paths."""
    rows = study_rows(folder)
    sweep = sweep_table_rows(folder)
    claims = {(s, k): claims_for(folder, s, k) for s in folder.scenarios for k in FIGURE_KINDS}
    claims = {key: items for key, items in claims.items() if items}
    general = study_claims(folder, rows)

    optimum = study_comparison_rows(folder)  # None unless the optima are in the folder
    root = folder.root
    return [
        write_atomic(root / "results.csv", _csv_text([flat_row(m) for m in rows])),
        write_atomic(root / "preview_sweep.csv", _csv_text(sweep)),
        write_atomic(root / "results.md", markdown(folder, rows, sweep, claims, general,
                                                   optimum)),
        write_atomic(root / "report.html", page(folder, rows, sweep, claims, general, optimum)),
    ]
