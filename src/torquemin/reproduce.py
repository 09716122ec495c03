"""The report's study from one call: every run, figure, video and table, into one folder.

Layout of an output folder (every file written atomically: a temporary name, then a
rename, so an interrupted run leaves no half-written file under a final name)::

    DIR/
      manifest.json                        what was run: scenarios, runs, versions
      runs/<scenario>.toml                 the scenario file as it was run
      runs/<scenario>_<method>.npz         one Result per method (all six)
      runs/<scenario>_mbp_preview<p>.npz   the MBP preview sweep (p = 200 .. 900)
      runs/<scenario>_mbpb.npz, _mbpbd.npz, _mbpbr.npz  with --optimal: the bounded preview methods
      runs/<scenario>_optimal_bounded.npz, _optimal_bounded_rest.npz
                                           with --optimal: the bounded (at-rest) optima
      figures/<scenario>_<kind>.png        kinds: see FIGURE_KINDS (and OPTIMAL_FIGURE_KINDS
                                           with --optimal)
      videos/<scenario>_methods.mp4        (.gif when no MP4 encoder is available)
      results.csv, results.md              one row per scenario and method
      preview_sweep.csv                    one row per scenario and preview length
      report.html                          every table and figure, self-contained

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
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from torquemin import __version__
from torquemin.errors import ResultFormatError, UserInputError
from torquemin.files import check_writable, write_atomic
from torquemin.methods.registry import METHODS, REPORT_METHODS
from torquemin.result import FORMAT_VERSION, Result

#: Version of the folder layout above; :func:`plot` refuses folders of another one.
LAYOUT_VERSION = 1
#: The scenarios of the report, run by default.
REPORT_SCENARIOS = ("short", "long")
#: Every method of the report, one row each in the results table (methods added beyond
#: the report, such as ``mbpb``, are not part of its reproduction).
STUDY_METHODS = ("mtn", "mtnb", "ptr", "mbp", "mtnd", "mbpd")
#: Preview lengths of the MBP sweep, in steps (report: 100 Ts <= T <= 900 Ts).
PREVIEW_SWEEP_STEPS = tuple(range(100, 1000, 100))
#: MBP previews whose estimated future torque is drawn (report figures 6 and 7).
FUTURE_TORQUE_PREVIEWS = (100, 500)
#: MBP's own default preview [steps]: that run doubles as the sweep's p = 100 point.
DEFAULT_PREVIEW = METHODS["mbp"].Params().preview_steps
#: Figure kinds, in the order of the report.
FIGURE_KINDS = ("torque_profiles", "arm_motions", "damped", "norms", "future_torque",
                "preview_sweep")
#: Methods beyond the report (issue 5), run with ``--optimal`` (``runs/`` and the
#: comparison with the optimum, not results.csv, which holds the report's six).
BEYOND_METHODS = ("mbpb", "mbpbd", "mbpbr")
#: Figures drawn when the folder holds the optima: the bounded preview methods and the
#: optima beside the report's methods.
OPTIMAL_FIGURE_KINDS = ("beyond",)


@dataclass(frozen=True)
class RunSpec:
    """One simulation of the study: a method (with a preview length for the sweep) on
    a scenario."""

    scenario: str
    method: str
    preview_steps: int | None = None

    @property
    def params(self) -> dict[str, Any]:
        return {} if self.preview_steps is None else {"preview_steps": self.preview_steps}

    @property
    def stem(self) -> str:
        tail = "" if self.preview_steps is None else f"_preview{self.preview_steps}"
        return f"{self.scenario}_{self.method}{tail}"


def mbp_run(scenario: str, preview_steps: int) -> RunSpec:
    """The run of MBP with ``preview_steps``: the plain MBP run at its default."""
    if preview_steps == DEFAULT_PREVIEW:
        return RunSpec(scenario, "mbp")
    return RunSpec(scenario, "mbp", preview_steps)


def study_runs(scenarios: Iterable[str], beyond: bool = False) -> list[RunSpec]:
    """Every run of the study on ``scenarios``: the six methods, then the MBP sweep;
    with ``beyond``, the methods of :data:`BEYOND_METHODS` too."""
    runs: list[RunSpec] = []
    for name in scenarios:
        runs += [RunSpec(name, method) for method in STUDY_METHODS]
        if beyond:
            runs += [RunSpec(name, method) for method in BEYOND_METHODS]
        previews = sorted(set(PREVIEW_SWEEP_STEPS) | set(FUTURE_TORQUE_PREVIEWS))
        runs += [mbp_run(name, p) for p in previews if p != DEFAULT_PREVIEW]
    return runs


# ------------------------------------------------------------------ the folder
@dataclass
class StudyFolder:
    """An output folder of :func:`reproduce`: paths, the manifest and cached results."""

    root: Path
    manifest: dict[str, Any] = field(default_factory=dict)
    _results: dict[str, Result] = field(default_factory=dict, repr=False)

    @property
    def scenarios(self) -> list[str]:
        return list(self.manifest["scenarios"])

    @property
    def runs(self) -> list[RunSpec]:
        return [RunSpec(r["scenario"], r["method"], r.get("preview_steps"))
                for r in self.manifest["runs"]]

    def run_path(self, run: RunSpec) -> Path:
        return self.root / "runs" / f"{run.stem}.npz"

    def scenario_path(self, scenario: str) -> Path:
        return self.root / "runs" / f"{scenario}.toml"

    def figure_path(self, scenario: str, kind: str) -> Path:
        return self.root / "figures" / f"{scenario}_{kind}.png"

    def video_stem(self, scenario: str) -> Path:
        return self.root / "videos" / f"{scenario}_methods"

    def result(self, run: RunSpec) -> Result:
        """The saved result of ``run`` (loaded once); refuses files of other versions."""
        if run.stem not in self._results:
            path = self.run_path(run)
            if not path.is_file():
                raise ResultFormatError(f"{path} is missing; run `torquemin reproduce` "
                                        "again", field="result")
            self._results[run.stem] = Result.load(path)
        return self._results[run.stem]

    def method_results(self, scenario: str, methods: Sequence[str]) -> list[Result]:
        return [self.result(RunSpec(scenario, m)) for m in methods]

    def comparison_runs(self, scenario: str) -> list[tuple[str, RunSpec]]:
        """``(method, run)`` of the methods compared with the optimum: the report's six,
        then those of :data:`BEYOND_METHODS` that this folder ran."""
        ran = {run for run in self.runs if run.scenario == scenario}
        return [(m, RunSpec(scenario, m)) for m in STUDY_METHODS + BEYOND_METHODS
                if m in STUDY_METHODS or RunSpec(scenario, m) in ran]

    def has_optima(self) -> bool:
        """Whether every scenario's bounded and bounded at-rest optima are saved here."""
        from torquemin.optimal import STUDY_VARIANTS, study_optimum_path

        return all(study_optimum_path(self, s, v).is_file()
                   for s in self.scenarios for v in STUDY_VARIANTS)

    def optimum(self, scenario: str, variant: str) -> Result:
        """A saved optimum (``variant``: ``bounded`` or ``bounded_rest``)."""
        from torquemin.optimal import study_optimum_path

        path = study_optimum_path(self, scenario, variant)
        if path.name not in self._results:
            self._results[path.name] = Result.load(path)
        return self._results[path.name]

    def figure_kinds(self) -> tuple[str, ...]:
        """The figures of this folder: the report's, and the optimum's when it is here."""
        return FIGURE_KINDS + (OPTIMAL_FIGURE_KINDS if self.has_optima() else ())

    def sweep_results(self, scenario: str) -> list[tuple[int, Result]]:
        return [(p, self.result(mbp_run(scenario, p))) for p in PREVIEW_SWEEP_STEPS]

    @cached_property
    def _scenarios(self) -> dict[str, Any]:
        from torquemin.scenarios import load_scenario

        return {name: load_scenario(self.scenario_path(name)) for name in self.scenarios}

    def scenario(self, name: str):
        """The scenario as it was run (from the copy in ``runs/``)."""
        return self._scenarios[name]

    @classmethod
    def open(cls, root: str | os.PathLike) -> "StudyFolder":
        """An existing output folder; a one-line :class:`UserInputError` if it is not one
        or was written by another layout or result format."""
        root = Path(root)
        path = root / "manifest.json"
        if not path.is_file():
            raise UserInputError(f"{root} is not an output folder of `torquemin reproduce` "
                                 "(no manifest.json)", field="RESULT_DIR")
        try:
            manifest = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise ResultFormatError(f"{path} is unreadable ({exc})", field="RESULT_DIR") from None
        layout, fmt = manifest.get("layout_version"), manifest.get("result_format")
        if layout != LAYOUT_VERSION or fmt != FORMAT_VERSION:
            raise ResultFormatError(
                f"{root} was written with layout {layout} and result format {fmt}; this "
                f"torquemin {__version__} reads layout {LAYOUT_VERSION}, format "
                f"{FORMAT_VERSION}; run `torquemin reproduce` again", field="RESULT_DIR")
        return cls(root=root, manifest=manifest)


# ------------------------------------------------------------------ jobs (workers)
def _simulate_job(scenario_file: str, method: str, params: dict, out: str) -> str:
    from torquemin.runner import run_scenario

    run_scenario(scenario_file, method, params).save(out)
    return out


def _figure_job(root: str, scenario: str, kind: str) -> str | None:
    path = make_figure(StudyFolder.open(root), scenario, kind)
    return None if path is None else str(path)


def _optimum_job(root: str, scenario_file: str) -> list[str]:
    from torquemin.optimal import solve_study_optima

    return [str(p) for p in solve_study_optima(root, scenario_file)]


def _video_job(root: str, scenario: str, fps: float) -> str | None:
    path = make_video(StudyFolder.open(root), scenario, fps=fps)
    return None if path is None else str(path)


def _init_worker() -> None:
    # Tiny matrices: one BLAS thread per worker (threaded BLAS in two processes on two
    # cores is several times slower).
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"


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
    from torquemin.optimal import check_robot, import_casadi
    from torquemin.optional import require

    import_casadi()
    require("daqp", "reproduce --optimal (the bounded preview methods mbpb, mbpbd, mbpbr)", "qp",
            "--optimal")
    for scenario in scenarios:
        check_robot(scenario.robot)


def _remove_stale_optimal(folder: "StudyFolder", names: Sequence[str]) -> None:
    """Without ``--optimal``, files of an earlier ``--optimal`` run of the same scenarios
    would no longer match the results (the page would show them): remove them."""
    from torquemin.optimal import STUDY_VARIANTS, study_optimum_path

    for name in names:
        stale = [study_optimum_path(folder, name, v) for v in STUDY_VARIANTS]
        stale += [folder.run_path(RunSpec(name, m)) for m in BEYOND_METHODS]
        stale += [folder.figure_path(name, kind) for kind in OPTIMAL_FIGURE_KINDS]
        for path in stale:
            path.unlink(missing_ok=True)


def reproduce(out: str | os.PathLike = "results", scenarios: Sequence[str] = REPORT_SCENARIOS,
              *, video: bool = True, optimal: bool = False, workers: int | None = None,
              progress: bool = True, fps: float = 30.0) -> Summary:
    """Run the report's study on ``scenarios`` (shipped names or TOML paths) into
    ``out`` and write every figure, video (unless ``video`` is false), table and the
    HTML page. Returns the written files.

    With ``optimal`` (issue 5), also run the bounded preview methods
    (``BEYOND_METHODS``, defaults), solve the bounded and bounded at-rest whole-motion optima of
    each scenario (CasADi/IPOPT), and add the comparison table (results.md,
    report.html) and a figure per scenario (``<scenario>_beyond.png``).

    Bad input raises :class:`UserInputError` before anything is written: an unknown
    scenario, a repeated one, an output folder that cannot be written, or ``optimal``
    without CasADi or DAQP installed.
    """
    from torquemin.scenarios import load_scenario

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
    folder = StudyFolder(root=root)
    if not video:  # a video of an earlier run would no longer match these results
        for name in names:
            for suffix in (".mp4", ".gif"):
                Path(f"{folder.video_stem(name)}{suffix}").unlink(missing_ok=True)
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
    n_render = len(names) * (len(kinds) + (1 if video else 0)) + 1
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
    folder = StudyFolder.open(result_dir)
    check_writable(folder.root / "figures", field_name="RESULT_DIR")
    for run in folder.runs:  # refuse missing or foreign files before drawing anything
        folder.result(run)
    kinds = folder.figure_kinds()
    n_render = len(folder.scenarios) * (len(kinds) + (1 if video else 0)) + 1
    runner = _Runner(workers or default_workers(), progress, n_render)
    ok = False
    try:
        files = _render(folder, runner, video=video, fps=fps, kinds=kinds)
        ok = True
    finally:
        runner.close(cancel=not ok)
    return Summary(root=folder.root, files=files, seconds=time.perf_counter() - start)


def _render(folder: StudyFolder, runner: _Runner, *, video: bool, fps: float,
            kinds: Sequence[str] = FIGURE_KINDS) -> list[Path]:
    from torquemin import report

    root = str(folder.root)
    tasks = []
    if video:  # first: the longest jobs
        tasks += [(f"{s} video", _video_job, (root, s, fps)) for s in folder.scenarios]
    tasks += [(f"{s} {kind}", _figure_job, (root, s, kind))
              for s in folder.scenarios for kind in kinds]
    written = [Path(p) for p in runner.run(tasks) if p]
    written += report.write_reports(folder)
    runner.bar.update()
    return written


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
    "beyond": "bounded preview and the whole-motion optimum",
}


def sweep_rows(folder: StudyFolder, scenario: str) -> list[dict[str, Any]]:
    """The MBP preview sweep on ``scenario``: the metrics of each preview length, with
    ``preview_steps`` and ``preview_time`` [s]."""
    from torquemin.metrics import metrics

    rows = []
    for p, result in folder.sweep_results(scenario):
        rows.append(dict(metrics(result), preview_steps=p, preview_time=p * result.dt))
    return rows


def future_torque_entries(folder: StudyFolder, scenario: str) -> list[tuple]:
    """``(label, colour, line style, result)`` of PTR and MBP at each preview of
    :data:`FUTURE_TORQUE_PREVIEWS`."""
    from torquemin.plotting import method_color

    entries = [("PTR (one step ahead)", method_color("ptr"), "-",
                folder.result(RunSpec(scenario, "ptr")))]
    styles = ["-", "--", ":", "-."]
    for i, p in enumerate(FUTURE_TORQUE_PREVIEWS):
        color = method_color("mbp") if i == 0 else "darkred"
        entries.append((f"MBP (T = {p} Ts)", color, styles[i % len(styles)],
                        folder.result(mbp_run(scenario, p))))
    return entries


def beyond_results(folder: StudyFolder, scenario: str) -> tuple[list[Result], list[Result]]:
    """The runs of the ``beyond`` figure: the report's methods of figures 1-2, and the
    bounded preview methods this folder ran followed by the bounded and the bounded
    at-rest optima."""
    from torquemin.optimal import STUDY_VARIANTS

    new = [folder.result(run) for m, run in folder.comparison_runs(scenario)
           if m in BEYOND_METHODS]
    new += [folder.optimum(scenario, v) for v in STUDY_VARIANTS]
    return folder.method_results(scenario, REPORT_METHODS), new


def make_figure(folder: StudyFolder, scenario: str, kind: str) -> Path | None:
    """Draw figure ``kind`` of ``scenario`` from the saved results and save it; ``None``
    when it does not apply (an arm figure for a robot without ``joint_positions``)."""
    from torquemin import plotting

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


def make_video(folder: StudyFolder, scenario: str, fps: float = 30.0) -> Path | None:
    """The four methods side by side on ``scenario``, in real time; ``None`` for a robot
    without ``joint_positions``."""
    from torquemin.animation import render_video

    robot = folder.scenario(scenario).robot
    if not hasattr(robot, "joint_positions"):
        return None
    return render_video(folder.method_results(scenario, REPORT_METHODS), robot,
                        folder.video_stem(scenario), fps=fps, title=scenario)
