"""The report's study from one call: every run, figure, video and table, into one folder
(its layout: :mod:`torquemin.report.folder`).

:func:`reproduce` runs the simulations (in a process pool over the independent runs)
and then :func:`render`, which :func:`plot` also calls on an existing folder to redo
every figure and table from the saved results without simulating again.
"""

from __future__ import annotations

import json
import os
import sys
import time
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from torquemin._files import check_writable, write_atomic
from torquemin._optional import import_casadi, require
from torquemin._version import __version__
from torquemin.core.result import FORMAT_VERSION
from torquemin.errors import UserInputError
from torquemin.optimal import DEFAULT_TUBE, check_robot
from torquemin.report import pages
from torquemin.report.comparison import solve_study_optima
from torquemin.report.figures import make_figure, make_page3d, make_video
from torquemin.report.folder import (BEYOND_METHODS, FIGURE_KINDS, LAYOUT_VERSION, OPTIMAL_FIGURE_KINDS,
                                     REPORT_SCENARIOS, ReportFolder, RunSpec,
                                     STUDY_VARIANTS, VIDEO_KINDS, study_optimum_path,
                                     study_runs)
from torquemin.report.pages import write_reports
from torquemin.scenarios import load_scenario
from torquemin.scenarios.run import run_scenario

# ------------------------------------------------------------------ jobs (workers)
def _simulate_job(scenario_file: str, method: str, params: dict, out: str) -> str:
    run_scenario(scenario_file, method, params).save(out)
    return out


def _figure_job(root: str, scenario: str, kind: str) -> str | None:
    path = make_figure(ReportFolder.open(root), scenario, kind)
    return None if path is None else str(path)


def _optimum_job(root: str, scenario_file: str) -> list[str]:
    return [str(p) for p in solve_study_optima(root, scenario_file)]


def _video_job(root: str, scenario: str, fps: float, kind: str = "methods") -> str | None:
    path = make_video(ReportFolder.open(root), scenario, fps=fps, kind=kind)
    return None if path is None else str(path)


def _page3d_job(root: str, scenario: str) -> str | None:
    path = make_page3d(ReportFolder.open(root), scenario)
    return None if path is None else str(path)


def _init_worker(parent: int | None = None) -> None:
    # Tiny matrices: one BLAS thread per worker (threaded BLAS in two processes on two
    # cores is several times slower).
    from torquemin import _threads

    for var in _threads.THREAD_VARIABLES:
        os.environ[var] = "1"
    # a forked worker keeps the parent's run limits: every run in it on one thread too
    _threads.RUN_LIMITS = {library: 1 for library in _threads.RUN_LIMITS}
    if parent is not None:  # a killed reproduce leaves no worker behind
        from torquemin.sweeps.sweep import die_with_parent

        die_with_parent(parent)


class _Runner:
    """Runs jobs in a process pool (or inline for one worker) under one progress bar."""

    def __init__(self, workers: int, progress: bool, total: int):
        self.pool = None
        if workers > 1:
            import multiprocessing as mp

            # fork is fast and the pool starts before any thread of ours; elsewhere the
            # platform default.
            method = "fork" if "fork" in mp.get_all_start_methods() else None
            self.pool = ProcessPoolExecutor(max_workers=workers, initializer=_init_worker,
                                            initargs=(os.getpid(),),
                                            mp_context=mp.get_context(method))
        from tqdm import tqdm

        tqdm.monitor_interval = 0
        self.bar = tqdm(total=total, desc="reproduce", unit="job", disable=not progress,
                        file=sys.stderr, dynamic_ncols=True, leave=False)

    def run(self, tasks: Sequence[tuple[str, Callable, tuple]]) -> list:
        """Every ``(label, fn, args)`` task, in parallel when there is a pool; the
        results in the order of ``tasks``."""
        if self.pool is None:
            out = []
            for name, fn, args in tasks:
                self.bar.set_postfix_str(name, refresh=False)
                out.append(fn(*args))
                self.bar.update()
            return out
        futures: list[Future] = []
        for name, fn, args in tasks:
            future = self.pool.submit(fn, *args)
            future.add_done_callback(lambda _f, name=name: self._done(name))
            futures.append(future)
        return [f.result() for f in futures]

    def _done(self, name: str) -> None:
        self.bar.set_postfix_str(name, refresh=False)
        self.bar.update()

    def close(self, cancel: bool = False) -> None:
        self.bar.close()
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=cancel)


def default_workers() -> int:
    """Worker processes: one per core, at most 2 (there are few long runs)."""
    return max(1, min(2, os.cpu_count() or 1))


def _cost(run: RunSpec, steps: dict[str, int]) -> float:
    """A rough cost estimate to start the longest runs first."""
    weight = {"ptr": 6.0, "mbp": 2.0, "mbpd": 2.0}.get(run.method, 1.0)
    return steps[run.scenario] * weight


# ------------------------------------------------------------------ entry points
@dataclass
class Summary:
    """What a :func:`reproduce` or :func:`plot` call wrote, and how long it took [s]."""

    root: Path
    files: list[Path]
    seconds: float
    simulated: int = 0


def check_optimal_available(scenarios: Sequence[Any]) -> None:
    """Refuse ``--optimal`` in one line before any work: CasADi (``torquemin[optimal]``)
    and DAQP (``torquemin[qp]``) must be installed and every robot must be the planar
    arm (the optimum's dynamics are written for it only)."""
    import_casadi()
    require("daqp", "reproduce --optimal (the bounded methods mbpb, mbpbd, mbpbr and mpc)", "qp",
            "--optimal")
    for scenario in scenarios:
        check_robot(scenario.robot)


def _remove_stale_optimal(folder: "ReportFolder", names: Sequence[str]) -> None:
    """Without ``--optimal``, files of an earlier ``--optimal`` run of the same scenarios
    would no longer match the results (the page would show them): remove them."""
    for name in names:
        stale = [study_optimum_path(folder, name, v) for v in STUDY_VARIANTS]
        stale += [folder.run_path(RunSpec(name, m)) for m in BEYOND_METHODS]
        stale += [folder.figure_path(name, kind) for kind in OPTIMAL_FIGURE_KINDS]
        stale += [Path(f"{folder.video_stem(name, 'bounded')}{suffix}")
                  for suffix in (".mp4", ".gif")]
        for path in stale:
            path.unlink(missing_ok=True)


def reproduce(out: str | os.PathLike = "results", scenarios: Sequence[str] = REPORT_SCENARIOS,
              *, video: bool = True, optimal: bool = False, workers: int | None = None,
              progress: bool = True, fps: float = 30.0) -> Summary:
    """Run the report's study on ``scenarios`` (shipped names or TOML paths) into
    ``out`` and write every figure, video (unless ``video`` is false), table and the
    HTML page. Returns the written files.

    With ``optimal`` (issue 5), also run the bounded preview methods and mpc
    (``BEYOND_METHODS``, defaults), solve the bounded and bounded at-rest whole-motion optima of
    each scenario (CasADi/IPOPT), and add the comparison table (results.md,
    report.html) and a figure per scenario (``<scenario>_beyond.png``).

    Bad input raises :class:`UserInputError` before anything is written: an unknown
    scenario, a repeated one, an output folder that cannot be written, or ``optimal``
    without CasADi or DAQP installed.
    """
    start = time.perf_counter()
    loaded = [load_scenario(s) for s in scenarios]
    if not loaded:
        raise UserInputError("give at least one scenario", field="--scenario")
    names = [s.name for s in loaded]
    if len(set(names)) != len(names):
        raise UserInputError(f"scenario names repeat: {', '.join(names)}", field="--scenario")
    if optimal:
        check_optimal_available(loaded)
    root = check_writable(out)
    for sub in ("runs", "figures", "videos"):
        if video or sub != "videos":
            check_writable(root / sub)
    folder = ReportFolder(root=root)
    if not video:  # a video of an earlier run would no longer match these results
        for name in names:
            for suffix in (".mp4", ".gif"):
                for kind in VIDEO_KINDS:
                    Path(f"{folder.video_stem(name, kind)}{suffix}").unlink(missing_ok=True)
    if not optimal:
        _remove_stale_optimal(folder, names)
    written: list[Path] = []
    for s in loaded:
        written.append(write_atomic(folder.scenario_path(s.name), Path(s.source).read_bytes()))
    runs = study_runs(names, beyond=optimal)
    manifest = {
        "layout_version": LAYOUT_VERSION, "result_format": FORMAT_VERSION,
        "torquemin": __version__, "scenarios": names,
        "runs": [{"scenario": r.scenario, "method": r.method, "preview_steps": r.preview_steps,
                  "file": folder.run_path(r).relative_to(root).as_posix()} for r in runs],
        "video": video, "optimal": optimal,
    }
    # the manifest goes last (after the runs) so that an interrupted run is not a folder
    # that `plot` accepts with results missing
    steps = {s.name: round((s.trajectory.duration + s.hold) / s.dt) for s in loaded}
    order = sorted(runs, key=lambda r: -_cost(r, steps))
    jobs = [(Path(folder.run_path(r)).stem, _simulate_job,
             (str(folder.scenario_path(r.scenario)), r.method, r.params, str(folder.run_path(r))))
            for r in order]
    if optimal:  # the longest jobs (IPOPT, several seconds each) first
        jobs = [(f"{name} optimum", _optimum_job, (str(root), str(folder.scenario_path(name))))
                for name in sorted(names, key=lambda n: -steps[n])] + jobs
    kinds = FIGURE_KINDS + (OPTIMAL_FIGURE_KINDS if optimal else ())
    n_render = len(names) * (len(kinds) + (2 if video and optimal else 1 if video else 0)
                             + 1) + 1
    runner = _Runner(workers or default_workers(), progress, len(jobs) + n_render)
    ok = False
    try:
        for done in runner.run(jobs):
            written += [Path(p) for p in ([done] if isinstance(done, str) else done)]
        written.append(write_atomic(root / "manifest.json", json.dumps(manifest, indent=1)))
        folder.manifest = manifest
        written += _render(folder, runner, video=video, fps=fps, kinds=kinds)
        ok = True
    finally:
        runner.close(cancel=not ok)
    return Summary(root=root, files=written, seconds=time.perf_counter() - start,
                   simulated=len(jobs))


def plot(result_dir: str | os.PathLike, *, video: bool = False, workers: int | None = None,
         progress: bool = True, fps: float = 30.0) -> Summary:
    """Redo every figure, table and the HTML page of an output folder of
    :func:`reproduce` from its saved results (no simulation); videos too if ``video``."""
    start = time.perf_counter()
    folder = ReportFolder.open(result_dir)
    check_writable(folder.root / "figures", field_name="RESULT_DIR")
    for run in folder.runs:  # refuse missing or foreign files before drawing anything
        folder.result(run)
    for name in folder.scenarios:  # and a damaged scenario copy or optimum
        folder.scenario(name)
        if folder.has_optima():
            for variant in STUDY_VARIANTS:
                folder.optimum(name, variant)
    kinds = folder.figure_kinds()
    n_render = sum(len(kinds) + (len(folder.video_kinds(s)) if video else 0) + 1
                   for s in folder.scenarios) + 1
    runner = _Runner(workers or default_workers(), progress, n_render)
    ok = False
    try:
        files = _render(folder, runner, video=video, fps=fps, kinds=kinds)
        ok = True
    finally:
        runner.close(cancel=not ok)
    return Summary(root=folder.root, files=files, seconds=time.perf_counter() - start)


def _render(folder: ReportFolder, runner: _Runner, *, video: bool, fps: float,
            kinds: Sequence[str] = FIGURE_KINDS) -> list[Path]:
    root = str(folder.root)
    tasks = []
    if video:  # first: the longest jobs
        tasks += [(f"{s} {kind} video", _video_job, (root, s, fps, kind))
                  for s in folder.scenarios for kind in folder.video_kinds(s)]
    tasks += [(f"{s} {kind}", _figure_job, (root, s, kind))
              for s in folder.scenarios for kind in kinds]
    tasks += [(f"{s} 3-D page", _page3d_job, (root, s)) for s in folder.scenarios]
    written = [Path(p) for p in runner.run(tasks) if p]
    written += pages.write_reports(folder)
    runner.bar.update()
    return written



def add_optima_to_study(root: str | os.PathLike, *,
                        tube: float | None = DEFAULT_TUBE) -> list[Path]:
    """Solve the bounded and the bounded at-rest optimum of every scenario of the study
    folder ``root`` (written by ``torquemin reproduce``), save them in its ``runs/``,
    and rewrite its tables and page (``results.md`` and ``report.html`` then carry the
    comparison table). Returns the written paths."""
    folder = ReportFolder.open(root)
    written = []
    for scenario in folder.scenarios:
        written += solve_study_optima(root, folder.scenario(scenario), tube=tube)
    return written + write_reports(folder)
