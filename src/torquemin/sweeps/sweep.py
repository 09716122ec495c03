"""Run a study: every (motion, method, parameters) combination, on local worker
processes or a Dask cluster, into one Parquet table that survives interruption.

Folder layout under ``out``::
    study.json          which study wrote the folder (its fingerprint); others are refused
    runs/part-*.parquet one row per finished run; each part written to a hidden temporary
                        file and renamed, so a part is complete or absent
    series/<run_id>.npz with --keep-series: each run's Result (compressed)

A run's id hashes its motion, method and full parameters; a rerun skips every id
already in ``runs/`` and computes only the rest. A run that raises becomes a row with
``outcome = "raised"`` and its error; a numerical breakdown inside the simulation keeps
its metrics over the steps done, with ``outcome = "breakdown"``.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import json
import multiprocessing
import os
import signal
import socket
import time
import uuid
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable

import numpy as np

from torquemin._files import atomic_output, write_atomic
from torquemin._optional import require
from torquemin._version import __version__
from torquemin.core.metrics import metrics
from torquemin.core.problem import Problem
from torquemin.core.step import Status
from torquemin.errors import NumericalBreakdown, TorqueminError, UserInputError
from torquemin.methods.registry import make_method
from torquemin.simulate import simulate
from torquemin.sweeps.study import (Motion, Run, Study, build_robot, canonical_hash,
                                    load_study)
from torquemin.sweeps.optimum import (OPTIMUM, goal_columns, motion_problem,
                                      optimum_columns, solve_motion)

#: Seconds to wait for a Dask scheduler to answer (and for it to have a worker).
CONNECT_TIMEOUT_S = 5.0
#: A part is written when it holds this many rows, or when its oldest row is this old.
PART_ROWS = 64
PART_SECONDS = 1.0
#: Seconds between checks for finished runs (bounds the delay of a time-based flush).
POLL_SECONDS = 0.25
FOLDER_FORMAT = 1


class SweepFolderError(UserInputError):
    """A results folder that belongs to another study, or is not a sweep folder."""

class SchedulerError(UserInputError):
    """A Dask scheduler that cannot be reached or has no workers."""

class SweepAborted(TorqueminError, RuntimeError):
    """The execution machinery failed (a worker process died, the cluster went away);
    the runs finished before are saved and a rerun resumes."""

def require_extra(module: str):
    """Import an optional dependency of the sweeps, or say which extra installs it."""
    return require(module, "sweeps", "sweep", "sweep")


# ---------------------------------------------------------------- one run (on a worker)
_ROBOTS: dict[str, Any] = {}


def _robot(table: dict):
    """The robot of ``table``, built once per worker process."""
    key = canonical_hash(table)
    if key not in _ROBOTS:
        _ROBOTS[key] = build_robot(table)
    return _ROBOTS[key]


def task_of(run: Run, study: Study, keep_series: bool) -> dict:
    """A run as plain data (what is sent to a worker)."""
    return {"run_id": run.run_id, "motion": dataclasses.asdict(run.motion),
            "method": run.method, "params": run.params, "keep_series": keep_series,
            "study": study.name, "fingerprint": study.fingerprint}


def simulate_motion(motion: Motion, method: str, params: dict):
    """Simulate ``method`` with ``params`` on ``motion``; returns a Result."""
    robot = _robot(motion.robot)
    problem = Problem(robot=robot, trajectory=motion.trajectory(), dt=motion.dt,
                      kp=np.array(motion.kp), kd=np.array(motion.kd))
    return simulate(problem, make_method(method, **params), hold=motion.hold,
                    q0=np.array(motion.q0), meta={"scenario": motion.motion_id})


def execute_run(task: dict) -> dict:
    """Run one task; never raises for a failing run: returns ``{"row", "result"}`` where
    ``row`` holds the metrics (or the error) and ``result`` the Result if kept."""
    motion = Motion(**task["motion"])
    row = {"run_id": task["run_id"], "host": socket.gethostname(), "version": __version__}
    start = time.perf_counter()
    result = None
    try:
        if task["method"] == OPTIMUM:  # one NLP solve; IPOPT's status is in the row
            row["feasibility"] = "unknown"  # until IPOPT says otherwise
            result = solve_motion(motion, _robot(motion.robot), task["params"])
            row.update(optimum_columns(result))
        else:
            result = simulate_motion(motion, task["method"], task["params"])
        if result.steps == 0:  # broke down at the first step: no metrics, say why
            raise NumericalBreakdown(result.error)
        values = metrics(result)
        row["outcome"] = "breakdown" if result.error else "ok"
        row.update(metric_columns(values))
        row.update(goal_columns(result, motion_problem(motion, _robot(motion.robot))))
    except Exception as exc:  # a failing run is a row, not a crashed sweep
        row["outcome"] = "raised"
        row["error"] = f"{type(exc).__name__}: {exc}"
        result = None
    row["wall_time_s"] = time.perf_counter() - start
    return {"row": row, "result": result if task["keep_series"] else None}


def metric_columns(values: dict) -> dict:
    """The metrics of :func:`torquemin.metrics.metrics` as table columns: per-joint
    lists stay list columns, ``status_counts`` becomes one ``status_<label>`` count per
    :class:`~torquemin.methods.Status`."""
    out = {k: v for k, v in values.items()
           if k not in ("scenario", "method", "status_counts")}
    counts = values.get("status_counts", {})
    for s in Status:
        out[f"status_{s.label}"] = int(counts.get(s.label, 0))
    return out


def motion_columns(motion: Motion, index: int) -> dict:
    return {"motion_id": motion.motion_id, "motion_index": index,
            "motion_source": motion.source, "robot": motion.robot_label,
            "q0": motion.q0, "start": motion.start, "displacement": motion.displacement,
            "length": motion.length, "acceleration": motion.acceleration,
            "duration": motion.duration, "profile": motion.profile, "hold": motion.hold,
            "dt": motion.dt, "start_sigma_min": motion.start_sigma_min}


# ---------------------------------------------------------------- the results folder
class ResultsFolder:
    """``study.json``, ``runs/`` parts and ``series/`` under one folder."""
    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.runs = self.path / "runs"
        self.series = self.path / "series"

    def claim(self, study: Study) -> None:
        """Create the folder for ``study``, or check it already belongs to it."""
        info_path = self.path / "study.json"
        if info_path.is_file():
            info = self.info()
            if info.get("fingerprint") != study.fingerprint:
                raise SweepFolderError(
                    f"{self.path} holds results of study {info.get('study')!r} (fingerprint "
                    f"{info.get('fingerprint')}), not of {study.name!r} ({study.fingerprint}): "
                    "refusing to mix; choose another --out", field="--out")
            return
        if self.path.exists() and any(self.path.iterdir()):
            raise SweepFolderError(f"{self.path} is not empty and has no study.json; choose "
                                   "an empty or new folder", field="--out")
        try:
            self.runs.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SweepFolderError(f"cannot create {self.runs}: {exc.strerror or exc}",
                                   field="--out") from None
        info = {"format": FOLDER_FORMAT, "study": study.name, "fingerprint": study.fingerprint,
                "description": study.description, "source": study.source,
                "definition": study.definition, "created_by": __version__,
                "created": _now()}
        write_atomic(info_path, json.dumps(info, indent=1, default=str), durable=True)

    def info(self) -> dict:
        info_path = self.path / "study.json"
        try:
            return json.loads(info_path.read_text())
        except (OSError, ValueError):
            raise SweepFolderError(f"{self.path} is not a sweep results folder (no readable "
                                   "study.json)", field="FOLDER") from None

    def parts(self) -> list[Path]:
        return sorted(self.runs.glob("part-*.parquet")) if self.runs.is_dir() else []

    def finished_ids(self) -> set[str]:
        pq = require_extra("pyarrow.parquet")
        ids: set[str] = set()
        for part in self.parts():
            ids.update(pq.read_table(part, columns=["run_id"]).column(0).to_pylist())
        return ids

    def write_part(self, rows: list[dict]) -> Path:
        """Write ``rows`` as one new part, atomically."""
        pa = require_extra("pyarrow")
        pq = require_extra("pyarrow.parquet")
        name = f"part-{datetime.now(timezone.utc):%Y%m%dT%H%M%S%f}-{uuid.uuid4().hex[:8]}.parquet"
        final = self.runs / name
        with atomic_output(final, durable=True) as tmp:
            pq.write_table(rows_to_table(rows, pa), tmp)
        return final

    def table(self):
        """Every finished run, one row per run id (the first written wins)."""
        pa = require_extra("pyarrow")
        pq = require_extra("pyarrow.parquet")
        parts = self.parts()
        if not parts:
            raise SweepFolderError(f"{self.path} has no finished runs yet", field="FOLDER")
        table = pa.concat_tables([pq.read_table(p) for p in parts], promote_options="default")
        ids = table.column("run_id").to_pylist()
        first: dict[str, int] = {}
        for i, rid in enumerate(ids):
            first.setdefault(rid, i)
        if len(first) < len(ids):
            table = table.take(sorted(first.values()))
        return table


def rows_to_table(rows: list[dict], pa):
    """Rows (dicts, possibly with different keys) to a pyarrow Table; a key a row lacks
    is null there."""
    keys: dict[str, None] = {}
    for row in rows:
        keys.update(dict.fromkeys(row))
    return pa.table({k: pa.array([row.get(k) for row in rows]) for k in keys})


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def load_table(out: str | os.PathLike):
    """The results table of a sweep folder (a ``pyarrow.Table``, one row per run)."""
    return ResultsFolder(out).table()


# ---------------------------------------------------------------- executors
class InlineBackend:
    """Runs each task in this process when it is submitted (``workers = 0``)."""
    window = 1

    def submit(self, task: dict) -> cf.Future:
        future: cf.Future = cf.Future()
        future.set_result(execute_run(task))
        return future

    def wait(self, pending: set) -> tuple[set, set]:
        return set(pending), set()

    def close(self, interrupted: bool) -> None:
        pass


def _init_worker() -> None:
    # Ctrl-C goes to the whole process group; only the parent handles it.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class ProcessBackend:
    """``workers`` local processes (spawned, one BLAS thread each)."""
    def __init__(self, workers: int):
        self._saved = {v: os.environ.get(v) for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                                       "MKL_NUM_THREADS")}
        for var in self._saved:  # inherited by the spawned workers
            os.environ[var] = "1"
        self.pool = cf.ProcessPoolExecutor(max_workers=workers, initializer=_init_worker,
                                           mp_context=multiprocessing.get_context("spawn"))
        self.window = 4 * workers

    def submit(self, task: dict) -> cf.Future:
        return self.pool.submit(execute_run, task)

    def wait(self, pending: set) -> tuple[set, set]:
        done, rest = cf.wait(pending, timeout=POLL_SECONDS, return_when=cf.FIRST_COMPLETED)
        return done, rest

    def close(self, interrupted: bool) -> None:
        try:
            if interrupted:
                # Runs in flight are not finished runs: stop them now, they run again
                # next time.
                for process in list(getattr(self.pool, "_processes", {}).values()):
                    process.terminate()
            self.pool.shutdown(wait=True, cancel_futures=True)
        finally:
            for var, value in self._saved.items():
                if value is None:
                    os.environ.pop(var, None)
                else:
                    os.environ[var] = value


class DaskBackend:
    """Tasks on an existing Dask ``distributed`` cluster at ``address``."""
    def __init__(self, address: str):
        distributed = require_extra("distributed")
        self._distributed = distributed
        if "://" not in address:
            raise SchedulerError(f"expected an address like tcp://HOST:8786, got {address!r}",
                                 field="--scheduler")
        advice = ("start one with `dask scheduler` and workers with `dask worker "
                  f"{address}`")
        try:  # a plain TCP probe first: refuses or times out fast, without Dask's retries
            host, port = distributed.comm.parse_host_port(
                distributed.comm.parse_address(address)[1])
            socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S).close()
        except (OSError, ValueError, TypeError) as exc:
            raise SchedulerError(f"cannot reach a Dask scheduler at {address} ({exc}); "
                                 f"{advice}", field="--scheduler") from None
        try:
            self.client = distributed.Client(address, timeout=CONNECT_TIMEOUT_S,
                                             set_as_default=False)
        except Exception as exc:  # anything else answering there is not a scheduler
            raise SchedulerError(
                f"no Dask scheduler answered at {address} within {CONNECT_TIMEOUT_S:g} s "
                f"({type(exc).__name__}); {advice}", field="--scheduler") from None
        try:
            self.client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError):
            self.client.close()
            raise SchedulerError(f"the Dask scheduler at {address} has no workers after "
                                 f"{CONNECT_TIMEOUT_S:g} s; start some with `dask worker "
                                 f"{address}`", field="--scheduler") from None
        threads = sum(w.get("nthreads", 1)
                      for w in self.client.scheduler_info()["workers"].values())
        self.window = max(64, 4 * threads)

    def submit(self, task: dict):
        return self.client.submit(execute_run, task, pure=False)

    def wait(self, pending: set) -> tuple[set, set]:
        deadline = time.monotonic() + POLL_SECONDS
        while True:
            done = {f for f in pending if f.done()}
            if done or time.monotonic() >= deadline:
                return done, pending - done
            time.sleep(0.01)

    def close(self, interrupted: bool) -> None:
        self.client.close()


# ---------------------------------------------------------------- the sweep
@dataclass
class SweepReport:
    """What a call of :func:`run_sweep` did."""
    total: int  # combinations in the study
    skipped: int  # already in the folder
    computed: int  # finished in this call
    failed: int  # of those, raised or broke down
    remaining: int  # still missing after this call
    interrupted: bool
    elapsed_s: float
    folder: Path

    def summary(self) -> str:
        state = "interrupted" if self.interrupted else "done"
        return (f"{state}: {self.computed} runs computed ({self.failed} failed), "
                f"{self.skipped} already present, {self.remaining} remaining of "
                f"{self.total}, in {self.elapsed_s:.1f} s; results in {self.folder}")


def run_sweep(study: Study, out: str | os.PathLike, *, workers: int | None = None,
              scheduler: str | None = None, keep_series: bool = False,
              max_runs: int | None = None, progress: bool = True,
              backend_factory: Callable[[], Any] | None = None) -> SweepReport:
    """Run every combination of ``study`` not yet in ``out``.

    ``workers`` local processes (default: the CPUs available; 0 runs in this process),
    or the Dask cluster at ``scheduler`` (``tcp://HOST:PORT``). ``max_runs`` stops after
    that many new runs. Ctrl-C stops cleanly: finished runs are written, runs in flight
    are dropped, and the report says ``interrupted``.
    """
    require_extra("pyarrow")
    if workers is not None and scheduler is not None:
        raise UserInputError("give either --workers or --scheduler, not both", field="--workers")
    if workers is not None and workers < 0:
        raise UserInputError(f"must be >= 0, got {workers}", field="--workers")
    if max_runs is not None and max_runs < 0:
        raise UserInputError(f"must be >= 0, got {max_runs}", field="--max-runs")
    folder = ResultsFolder(out)
    folder.claim(study)
    runs = study.runs()
    motion_index = {m.motion_id: i for i, m in enumerate(study.motions)}
    done_ids = folder.finished_ids()
    todo = [r for r in runs if r.run_id not in done_ids]
    skipped = len(runs) - len(todo)
    if max_runs is not None:
        todo = todo[:max_runs]
    by_id = {r.run_id: r for r in todo}
    session = uuid.uuid4().hex[:12]
    param_names = study.param_names()
    set_index = {canonical_hash([name, params]): i
                 for i, (name, params) in enumerate(study.method_sets)}
    started = time.perf_counter()
    computed = failed = 0
    interrupted = False
    buffer: list[dict] = []
    buffer_since = 0.0

    def flush() -> None:
        nonlocal buffer
        if buffer:
            folder.write_part(buffer)
            buffer = []

    def record(output: dict) -> None:
        nonlocal computed, failed, buffer_since
        row = output["row"]
        run = by_id[row["run_id"]]
        full = {"run_id": run.run_id, "study": study.name, "fingerprint": study.fingerprint,
                "session": session, "method": run.method,
                "method_set_index": set_index[canonical_hash([run.method, run.params])],
                "params": json.dumps(run.params, sort_keys=True)}
        full.update({f"param_{k}": run.params.get(k) for k in param_names})
        full.update(motion_columns(run.motion, motion_index[run.motion.motion_id]))
        full.update({k: v for k, v in row.items() if k != "run_id"})
        full.setdefault("error", None)
        if output["result"] is not None:
            output["result"].save(folder.series / f"{run.run_id}.npz")
            full["series_file"] = f"series/{run.run_id}.npz"
        full["finished_at"] = _now()
        if not buffer:
            buffer_since = time.monotonic()
        buffer.append(full)
        computed += 1
        failed += full["outcome"] != "ok"

    if not todo:
        return SweepReport(len(runs), skipped, 0, 0, len(runs) - skipped, False, 0.0,
                           folder.path)
    if backend_factory is not None:
        backend = backend_factory()
    elif scheduler is not None:
        backend = DaskBackend(scheduler)
    elif workers == 0:
        backend = InlineBackend()
    else:
        backend = ProcessBackend(workers or _cpu_count())
    bar = _progress_bar(len(runs), skipped, study.name, progress)
    queue = iter(todo)
    pending: set = set()
    try:
        exhausted = False
        while True:
            while not exhausted and len(pending) < backend.window:
                run = next(queue, None)
                if run is None:
                    exhausted = True
                    break
                pending.add(backend.submit(task_of(run, study, keep_series)))
            if not pending:
                break
            done, pending = backend.wait(pending)
            for future in done:
                try:
                    output = future.result()
                except Exception as exc:  # execute_run catches the run's own errors
                    raise SweepAborted(f"the sweep stopped: {type(exc).__name__}: "
                                       f"{str(exc).rstrip('.')}; the "
                                       "finished runs are saved, rerun to resume") from exc
                record(output)
                bar.set_postfix(done=computed, failed=failed, refresh=False)
                bar.update(1)
            if buffer and (len(buffer) >= PART_ROWS
                           or time.monotonic() - buffer_since >= PART_SECONDS):
                flush()
    except KeyboardInterrupt:
        interrupted = True
    finally:
        try:
            flush()
        finally:
            bar.close()
            backend.close(interrupted)
    remaining = len(runs) - skipped - computed
    return SweepReport(len(runs), skipped, computed, failed, remaining, interrupted,
                       time.perf_counter() - started, folder.path)


def _cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _progress_bar(total: int, initial: int, name: str, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=f"sweep {name}", unit="run",
                disable=not enabled, dynamic_ncols=True, smoothing=0.05)


def sweep_file(study_path: str | os.PathLike, out: str | os.PathLike, **options) -> SweepReport:
    """Load the study at ``study_path`` and run it into ``out`` (see :func:`run_sweep`)."""
    return run_sweep(load_study(study_path), out, **options)

