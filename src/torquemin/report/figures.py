"""The figures and the video of a report folder, drawn from its saved results."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from torquemin.core.metrics import metrics
from torquemin.core.result import Result
from torquemin.methods.registry import REPORT_METHODS
from torquemin.report.folder import (BEYOND_METHODS, FIGURE_KINDS, FUTURE_TORQUE_PREVIEWS,
                                     OPTIMAL_FIGURE_KINDS, ReportFolder, RunSpec,
                                     STUDY_VARIANTS, mbp_run)
from torquemin.viz import plotting
from torquemin.viz.animation import render_video
from torquemin.viz.plotting import method_color, method_label


# ------------------------------------------------------------------ the study's figures
#: Which runs each figure compares, and its title.
DAMPED_METHODS = ("mtn", "mbp", "mtnd", "mbpd")
FIGURE_TITLES = {
    "torque_profiles": "torque per joint",
    "arm_motions": "arm motion",
    "damped": "damped methods against undamped",
    "norms": "joint torque and speed norms",
    "future_torque": "estimated future torque",
    "preview_sweep": "MBP preview sweep",
    "beyond": "bounded methods, mpc and the whole-motion optimum",
}


def sweep_rows(folder: ReportFolder, scenario: str) -> list[dict[str, Any]]:
    """The MBP preview sweep on ``scenario``: the metrics of each preview length, with
    ``preview_steps`` and ``preview_time`` [s]."""
    rows = []
    for p, result in folder.sweep_results(scenario):
        rows.append(dict(metrics(result), preview_steps=p, preview_time=p * result.dt))
    return rows


def future_torque_entries(folder: ReportFolder, scenario: str) -> list[tuple]:
    """``(label, colour, line style, result)`` of PTR and MBP at each preview of
    :data:`FUTURE_TORQUE_PREVIEWS`."""
    entries = [("PTR (one step ahead)", method_color("ptr"), "-",
                folder.result(RunSpec(scenario, "ptr")))]
    styles = ["-", "--", ":", "-."]
    for i, p in enumerate(FUTURE_TORQUE_PREVIEWS):
        color = method_color("mbp") if i == 0 else "darkred"
        entries.append((f"MBP (T = {p} Ts)", color, styles[i % len(styles)],
                        folder.result(mbp_run(scenario, p))))
    return entries


def beyond_results(folder: ReportFolder, scenario: str) -> tuple[list[Result], list[Result]]:
    """The runs of the ``beyond`` figure: the report's methods of figures 1-2, and the
    bounded preview methods and mpc this folder ran followed by the bounded and the bounded
    at-rest optima."""
    new = [folder.result(run) for m, run in folder.comparison_runs(scenario)
           if m in BEYOND_METHODS]
    new += [folder.optimum(scenario, v) for v in STUDY_VARIANTS]
    return folder.method_results(scenario, REPORT_METHODS), new


def make_figure(folder: ReportFolder, scenario: str, kind: str) -> Path | None:
    """Draw figure ``kind`` of ``scenario`` from the saved results and save it; ``None``
    when it does not apply (an arm figure for a robot without ``joint_positions``)."""
    title = f"{scenario}: {FIGURE_TITLES[kind]}"
    if kind == "torque_profiles":
        fig = plotting.torque_profiles(folder.method_results(scenario, REPORT_METHODS),
                                       title=title)
    elif kind == "arm_motions":
        robot = folder.scenario(scenario).robot
        if not hasattr(robot, "joint_positions"):
            return None
        fig = plotting.arm_motions(folder.method_results(scenario, REPORT_METHODS), robot,
                                   title=title)
    elif kind == "damped":
        fig = plotting.torque_profiles(folder.method_results(scenario, DAMPED_METHODS),
                                       title=title)
    elif kind == "norms":
        fig = plotting.norms(folder.method_results(scenario, REPORT_METHODS), title=title)
    elif kind == "future_torque":
        fig = plotting.future_torque(future_torque_entries(folder, scenario), title=title)
    elif kind == "preview_sweep":
        limits = folder.result(RunSpec(scenario, "mbp")).torque_upper
        fig = plotting.preview_sweep(sweep_rows(folder, scenario), limits, title=title)
    elif kind == "beyond":
        if not folder.has_optima():
            return None
        report_runs, new_runs = beyond_results(folder, scenario)
        fig = plotting.beyond(report_runs, new_runs, title=title)
    else:
        raise ValueError(f"unknown figure kind {kind!r}; allowed: "
                         f"{', '.join(FIGURE_KINDS + OPTIMAL_FIGURE_KINDS)}")
    return plotting.save_figure(fig, folder.figure_path(scenario, kind))


#: The methods of each video kind (:meth:`ReportFolder.video_kinds`).
VIDEO_METHODS = {"methods": REPORT_METHODS, "bounded": BEYOND_METHODS}


def make_video(folder: ReportFolder, scenario: str, fps: float = 30.0,
               kind: str = "methods") -> Path | None:
    """The methods of video ``kind`` (:data:`VIDEO_METHODS`: the report's four, or the
    bounded methods and mpc) side by side on ``scenario``, in real time; ``None`` for a
    robot without ``joint_positions``."""
    robot = folder.scenario(scenario).robot
    if not hasattr(robot, "joint_positions"):
        return None
    title = scenario if kind == "methods" else f"{scenario}, bounded methods and mpc"
    return render_video(folder.method_results(scenario, VIDEO_METHODS[kind]), robot,
                        folder.video_stem(scenario, kind), fps=fps, title=title)


def page3d_path(folder: ReportFolder, scenario: str) -> Path:
    """Where the 3-D page of ``scenario`` goes: ``<scenario>_compare_3d.html`` beside
    report.html."""
    from torquemin.viz.page3d import page_path

    return page_path(folder.root, scenario)


def page3d_runs(folder: ReportFolder, scenario: str) -> list[Result]:
    """The runs the 3-D page switches between: the report's six methods, then the
    bounded preview methods and mpc the folder ran."""
    return [folder.result(run) for _, run in folder.comparison_runs(scenario)]


def make_page3d(folder: ReportFolder, scenario: str) -> Path | None:
    """The 3-D page of every compared method on ``scenario`` (a URDF robot with
    meshes); ``None`` for other robots or when three.js is not installed (the report
    page then says why)."""
    from torquemin.viz.page3d import ThreeNotFoundError, mesh_source, write_scenario_page

    robot = folder.scenario(scenario).robot
    if mesh_source(robot) is None:
        return None
    results = page3d_runs(folder, scenario)
    try:
        return write_scenario_page(folder.root, scenario, results, robot,
                                   names=[method_label(r.method) for r in results])
    except ThreeNotFoundError:
        page3d_path(folder, scenario).unlink(missing_ok=True)  # not a stale one
        return None
