"""One run of a sweep folder again, alone: the worst runs of ``summary.html`` come with
the command that does it (``torquemin rerun DIR RUN_ID``).

The study is rebuilt from the definition its folder keeps (``study.json``), so the run
is the same (motion, method, parameters) whatever the study file says today.
"""

from __future__ import annotations

import os
import shlex
from pathlib import Path

from torquemin.core.result import Result
from torquemin.errors import UserInputError
from torquemin.sweeps.study import Run, build_robot, study_from_dict
from torquemin.sweeps.sweep import ResultsFolder, simulate_motion


def find_run(folder: str | os.PathLike, run_id: str) -> Run:
    """The run ``run_id`` of the sweep folder ``folder``; a one-line
    :class:`UserInputError` when the folder is not a sweep folder or has no such run."""
    results = ResultsFolder(folder)
    info = results.info()
    definition = info.get("definition")
    if not isinstance(definition, dict):
        raise UserInputError(f"{results.path}/study.json keeps no study definition",
                             field="FOLDER")
    study = study_from_dict(definition, name=str(info.get("study", "study")),
                            source=str(info.get("source", "")))
    if study.fingerprint != info.get("fingerprint"):
        raise UserInputError(f"the study of {results.path} no longer draws the same motions "
                             f"with this torquemin (fingerprint {study.fingerprint}, the folder "
                             f"says {info.get('fingerprint')})", field="FOLDER")
    for run in study.runs():
        if run.run_id == run_id:
            return run
    raise UserInputError(f"no run {run_id!r} in the study of {results.path} (its ids are in "
                         "the run_id column of its table, and in summary.html)", field="RUN_ID")


def rerun(folder: str | os.PathLike, run_id: str) -> tuple[Run, Result, object]:
    """Simulate the run ``run_id`` of the sweep folder ``folder`` again (in this
    process); returns ``(run, result, robot)``."""
    run = find_run(folder, run_id)
    return run, simulate_motion(run.motion, run.method, run.params), build_robot(run.motion.robot)


def rerun_command(folder: str | os.PathLike, run_id: str) -> str:
    """The shell command that re-runs ``run_id`` of ``folder`` alone."""
    return f"torquemin rerun {shlex.quote(str(Path(folder)))} {shlex.quote(run_id)}"
