"""The output folder of ``torquemin reproduce``: its layout, the runs it holds, and
the saved results.

Layout of the folder (every file written atomically: a temporary name, then a
rename, so an interrupted run leaves no half-written file under a final name)::

    DIR/
      manifest.json                        what was run: scenarios, runs, versions
      runs/<scenario>.toml                 the scenario file as it was run
      runs/<scenario>_<method>.npz         one Result per method (all six)
      runs/<scenario>_mbp_preview<p>.npz   the MBP preview sweep (p = 200 .. 900)
      runs/<scenario>_mbpb.npz, _mbpbd.npz, _mbpbr.npz, _mpc.npz  with --optimal: the bounded methods
      runs/<scenario>_optimal_bounded.npz, _optimal_bounded_rest.npz
                                           with --optimal: the bounded (at-rest) optima
      figures/<scenario>_<kind>.png        kinds: see FIGURE_KINDS (and OPTIMAL_FIGURE_KINDS
                                           with --optimal)
      videos/<scenario>_methods.mp4        (.gif when no MP4 encoder is available)
      videos/<scenario>_bounded.mp4        with --optimal: the bounded methods and mpc
      <scenario>_compare_3d.html           URDF robots with meshes: every method in 3-D
      results.csv, results.md              one row per scenario and method
      preview_sweep.csv                    one row per scenario and preview length
      report.html                          every table and figure, self-contained

Written by :func:`torquemin.report.reproduce.reproduce`; read back by
:class:`ReportFolder`.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Iterable, Sequence

from torquemin._files import check_file_name, path_under, read_text
from torquemin._version import __version__
from torquemin.core.result import FORMAT_VERSION, Result
from torquemin.errors import ResultFormatError, UserInputError
from torquemin.methods.registry import METHODS
from torquemin.scenarios import Scenario, load_scenario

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
#: Methods beyond the report, run with ``--optimal`` (``runs/`` and the comparison with
#: the optimum, not results.csv, which holds the report's six): the bounded preview
#: methods (issue 5) and the receding-horizon QP (issue 11), at their defaults.
BEYOND_METHODS = ("mbpb", "mbpbd", "mbpbr", "mpc")
#: Videos: the report's four methods; the bounded methods and mpc (with --optimal).
VIDEO_KINDS = ("methods", "bounded")
#: Figures drawn when the folder holds the optima: the bounded preview methods, mpc and the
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
class ReportFolder:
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
        return path_under(self.root, "runs", f"{run.stem}.npz", field="scenario")

    def scenario_path(self, scenario: str) -> Path:
        return path_under(self.root, "runs", f"{scenario}.toml", field="scenario")

    def figure_path(self, scenario: str, kind: str) -> Path:
        return path_under(self.root, "figures", f"{scenario}_{kind}.png", field="scenario")

    def video_stem(self, scenario: str, kind: str = "methods") -> Path:
        """Path without suffix of a video: ``methods`` (the report's four) or
        ``bounded`` (:data:`BEYOND_METHODS`, with ``--optimal``)."""
        return path_under(self.root, "videos", f"{scenario}_{kind}", field="scenario")

    def video_kinds(self, scenario: str) -> tuple[str, ...]:
        """The videos of ``scenario``: ``methods``, and ``bounded`` when the folder ran
        the bounded preview methods and mpc."""
        ran = {run for run in self.runs if run.scenario == scenario}
        bounded = all(RunSpec(scenario, m) in ran for m in BEYOND_METHODS)
        return VIDEO_KINDS if bounded else VIDEO_KINDS[:1]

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
        return all(study_optimum_path(self, s, v).is_file()
                   for s in self.scenarios for v in STUDY_VARIANTS)

    def optimum(self, scenario: str, variant: str) -> Result:
        """A saved optimum (``variant``: ``bounded`` or ``bounded_rest``)."""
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
        out = {}
        for name in self.scenarios:
            path = self.scenario_path(name)
            try:
                out[name] = load_scenario(path)
            except UserInputError as exc:  # a damaged copy: name the file
                raise ResultFormatError(f"{path} is damaged ({exc}); run `torquemin "
                                        "reproduce` again", field="RESULT_DIR") from None
        return out

    def scenario(self, name: str) -> Scenario:
        """The scenario as it was run (from the copy in ``runs/``)."""
        return self._scenarios[name]

    @classmethod
    def open(cls, root: str | os.PathLike) -> "ReportFolder":
        """An existing output folder; a one-line :class:`UserInputError` if it is not one
        or was written by another layout or result format."""
        root = Path(root)
        path = root / "manifest.json"
        if not path.is_file():
            raise UserInputError(f"{root} is not an output folder of `torquemin reproduce` "
                                 "(no manifest.json)", field="RESULT_DIR")
        try:
            manifest = json.loads(read_text(path, ResultFormatError, "RESULT_DIR"))
        except ValueError as exc:
            if isinstance(exc, ResultFormatError):
                raise
            raise ResultFormatError(f"{path} is unreadable ({exc})", field="RESULT_DIR") from None
        if not isinstance(manifest, dict):
            raise ResultFormatError(f"{path} is not a manifest (need a JSON object)",
                                    field="RESULT_DIR")
        layout, fmt = manifest.get("layout_version"), manifest.get("result_format")
        if layout != LAYOUT_VERSION or fmt != FORMAT_VERSION:
            raise ResultFormatError(
                f"{root} was written with layout {layout} and result format {fmt}; this "
                f"torquemin {__version__} reads layout {LAYOUT_VERSION}, format "
                f"{FORMAT_VERSION}; run `torquemin reproduce` again", field="RESULT_DIR")
        _check_manifest(path, manifest)
        return cls(root=root, manifest=manifest)


def _check_manifest(path: Path, manifest: dict) -> None:
    """Refuse a tampered manifest (one line naming the file): ``scenarios`` a list of
    plain file names, ``runs`` a list of objects with such a scenario, a method name
    and an integer or absent ``preview_steps``."""
    def refuse(what: str) -> None:
        raise ResultFormatError(f"{path} is damaged: {what}; run `torquemin reproduce` "
                                "again", field="RESULT_DIR")

    scenarios = manifest.get("scenarios")
    if not isinstance(scenarios, list) or not scenarios:
        refuse("scenarios must be a non-empty list of names")
    for name in scenarios:
        try:
            check_file_name(name, "scenarios")
        except UserInputError as exc:
            refuse(str(exc))
    runs = manifest.get("runs")
    if not isinstance(runs, list):
        refuse("runs must be a list")
    for run in runs:
        if not isinstance(run, dict) or run.get("scenario") not in scenarios:
            refuse("each run must be an object naming one of its scenarios")
        if not isinstance(run.get("method"), str):
            refuse("each run must name its method")
        try:
            check_file_name(run["method"], "method")
        except UserInputError as exc:
            refuse(str(exc))
        preview = run.get("preview_steps")
        if preview is not None and (isinstance(preview, bool) or not isinstance(preview, int)):
            refuse("preview_steps must be an integer")


# ---------------------------------------------------------------------- study folders
#: The optima a study folder of :func:`torquemin.reproduce.reproduce` can hold, as
#: ``runs/<scenario>_optimal_<variant>.npz``.
STUDY_VARIANTS = {"bounded": {"bounds": True, "rest": False},
                  "bounded_rest": {"bounds": True, "rest": True}}


def study_optimum_path(folder: ReportFolder | str | os.PathLike, scenario: str,
                       variant: str) -> Path:
    """Where a study folder (a :class:`~torquemin.reproduce.ReportFolder` or its root
    path) keeps one optimum."""
    import os
    from pathlib import Path

    root = Path(folder) if isinstance(folder, (str, os.PathLike)) else folder.root
    return root / "runs" / f"{scenario}_optimal_{variant}.npz"


def study_optima(folder: ReportFolder) -> dict[str, dict[str, Result]] | None:
    """The optima saved in a study folder, ``{scenario: {variant: Result}}``, or
    ``None`` when some scenario lacks one (see :func:`add_optima_to_study`)."""
    optima = {}
    for scenario in folder.scenarios:
        paths = {v: study_optimum_path(folder, scenario, v) for v in STUDY_VARIANTS}
        if not all(p.is_file() for p in paths.values()):
            return None
        optima[scenario] = {v: Result.load(p) for v, p in paths.items()}
    return optima
