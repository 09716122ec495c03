"""Run a study: every (motion, method, parameters) combination, on local worker
processes or a Dask cluster, into one Parquet table that survives interruption.

Folder layout under ``out``::
    .lock               held (``flock``) by the one sweep working on the folder; it holds
                        that sweep's process id. A second sweep is refused; the lock of a
                        killed sweep is released by the kernel and taken over
    study.json          which study wrote the folder (its fingerprint); others are refused
    runs/part-*.parquet one row per finished run; each part written to a hidden temporary
                        file and renamed, so a part is complete or absent
    series/<run_id>.npz with --keep-series: each run's Result (compressed)
    quarantine/         parts that could not be read, set aside (their runs are computed
                        again)

A run's id hashes its motion, method and full parameters; a rerun skips every id
already in ``runs/`` and computes only the rest. A run that raises becomes a row with
``outcome = "raised"`` and its error; a numerical breakdown inside the simulation keeps
its metrics over the steps done, with ``outcome = "breakdown"``.

Worker processes die with their sweep: each asks the kernel for SIGKILL when its parent
dies (``prctl(PR_SET_PDEATHSIG)`` on Linux; elsewhere a thread that watches the parent's
process id), so a killed sweep leaves no process behind.
"""

from __future__ import annotations

import concurrent.futures as cf
import ctypes
import ctypes.util
import dataclasses
import json
import multiprocessing
import os
import shutil
import signal
import socket
import sys
import threading
import time
import uuid
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from types import ModuleType
from typing import Any, Callable

import numpy as np

from torquemin._files import atomic_output, read_text, write_atomic
from torquemin._threads import THREAD_VARIABLES
from torquemin._optional import require
from torquemin._version import __version__, code_fingerprint
from torquemin.core.metrics import metrics
from torquemin.core.problem import Problem
from torquemin.core.result import Result
from torquemin.core.step import Status
from torquemin.errors import NumericalBreakdown, TorqueminError, UserInputError
from torquemin.methods.registry import make_method
from torquemin.simulate import simulate
from torquemin.sweeps.study import (Motion, Run, Study, build_robot, canonical_hash,
                                    load_study, motion_plant)
from torquemin.optimal.transcription import require_compiler
from torquemin.sweeps.optimum import (GOAL_COLUMNS, OPTIMUM, goal_columns,
                                      motion_problem, optimum_columns, solve_motion)

#: Seconds to wait for a Dask scheduler to answer (and for it to have a worker).
CONNECT_TIMEOUT_S = 5.0
#: A part is written when it holds this many rows, or when its oldest row is this old.
PART_ROWS = 64
PART_SECONDS = 1.0
#: Seconds between checks for finished runs (bounds the delay of a time-based flush).
POLL_SECONDS = 0.25
FOLDER_FORMAT = 1
#: A study with more runs than this is refused unless confirmed (``--yes``).
MAX_RUNS = 10**6


class SweepFolderError(UserInputError):
    """A results folder that belongs to another study, or is not a sweep folder."""

class SchedulerError(UserInputError):
    """A Dask scheduler that cannot be reached or has no workers."""

class SweepBusy(SweepFolderError):
    """Another live sweep holds the folder's lock."""

class SweepAborted(TorqueminError, RuntimeError):
    """The execution machinery failed (a worker process died, the cluster went away);
    the runs finished before are saved and a rerun resumes."""

def require_extra(module: str) -> ModuleType:
    """Import an optional dependency of the sweeps, or say which extra installs it."""
    return require(module, "sweeps", "sweep", "sweep")


def _plant_kind(definition: Any) -> str:
    """The plant kind of a study's definition (its parsed file): ``[plant] kind``, else
    ``"model"``."""
    table = definition.get("plant") if isinstance(definition, dict) else None
    kind = table.get("kind", "model") if isinstance(table, dict) else "model"
    return str(kind)


# ---------------------------------------------------------------- one run (on a worker)
_ROBOTS: dict[str, Any] = {}


def _robot(table: dict):
    """The robot of ``table``, built once per worker process."""
    key = canonical_hash(table)
    if key not in _ROBOTS:
        _ROBOTS[key] = build_robot(table)
    return _ROBOTS[key]


def task_of(run: Run, study: Study, keep_series: bool, jit: bool = False,
            screen: bool | None = None) -> dict:
    """A run as plain data (what is sent to a worker); ``jit``: the optimum's NLP
    compiled (:attr:`torquemin.optimal.SolverSettings.jit`); ``screen``: whether the
    optimum stops where its coarse stage fails
    (:attr:`~torquemin.optimal.SolverSettings.screen`; ``None``: as the study's settings)."""
    return {"run_id": run.run_id, "motion": dataclasses.asdict(run.motion),
            "method": run.method, "params": run.params, "keep_series": keep_series,
            "study": study.name, "fingerprint": study.fingerprint, "jit": jit,
            "screen": screen}


def simulate_motion(motion: Motion, method: str, params: dict) -> Result:
    """Simulate ``method`` with ``params`` on ``motion`` (on its plant: the model
    plant, or the study's ``[plant]``, built anew for the run); returns a Result."""
    robot = _robot(motion.robot)
    problem = Problem(robot=robot, trajectory=motion.trajectory(), dt=motion.dt,
                      kp=np.array(motion.kp), kd=np.array(motion.kd))
    plant, meta = None, {"scenario": motion.motion_id}
    if motion.plant is not None:
        plant = motion_plant(motion.plant, robot, motion.dt)
        if "integrator" in motion.plant:
            meta["plant_integrator"] = motion.plant["integrator"]
    return simulate(problem, make_method(method, **params), hold=motion.hold,
                    q0=np.array(motion.q0), plant=plant, meta=meta)


def execute_run(task: dict) -> dict:
    """Run one task; never raises for a failing run: returns ``{"row", "result"}`` where
    ``row`` holds the metrics (or the error) and ``result`` the Result if kept."""
    motion = Motion(**task["motion"])
    row = {"run_id": task["run_id"], "host": socket.gethostname(), "version": __version__,
           "code": code_fingerprint()}
    start = time.perf_counter()
    result = None
    try:
        if task["method"] == OPTIMUM:  # one NLP solve; IPOPT's status is in the row
            row["feasibility"] = "unknown"  # until IPOPT says otherwise
            result = solve_motion(motion, _robot(motion.robot), task["params"],
                                  jit=bool(task.get("jit")),
                                  screen=task.get("screen"))
            row.update(optimum_columns(result))
        else:
            result = simulate_motion(motion, task["method"], task["params"])
        if result.steps == 0:  # broke down at the first step: no metrics, say why
            raise NumericalBreakdown(result.error)
        values = metrics(result)
        row["outcome"] = "breakdown" if result.error else "ok"
        row.update(metric_columns(values))
        if result.meta.get("screened"):  # a coarse-grid iterate: no run to judge
            row["dt"] = motion.dt  # the control step, as in every row; the grid's is
            # in solver_settings (coarse_factor)
            row.update(dict.fromkeys((*GOAL_COLUMNS, "max_torque_step")))
        else:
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

    def lock(self) -> "FolderLock":
        """Create the folder and take its lock (see :class:`FolderLock`)."""
        if self.path.exists() and not self.path.is_dir():
            raise SweepFolderError(f"{self.path} is a file, not a folder", field="--out")
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SweepFolderError(f"cannot create {self.path}: {exc.strerror or exc}",
                                   field="--out") from None
        return FolderLock(self.path / ".lock").acquire()

    def claim(self, study: Study) -> None:
        """Create the folder for ``study``, or check it already belongs to it."""
        info_path = self.path / "study.json"
        if info_path.is_file():
            info = self.info("--out")
            if info.get("fingerprint") != study.fingerprint:
                theirs, mine = _plant_kind(info.get("definition")), _plant_kind(study.definition)
                plants = (f"; it was swept on the {theirs} plant, this on the {mine} plant "
                          "(--plant or [plant])" if theirs != mine else "")
                raise SweepFolderError(
                    f"{self.path} holds results of study {info.get('study')!r} (fingerprint "
                    f"{info.get('fingerprint')}), not of {study.name!r} ({study.fingerprint})"
                    f"{plants}: refusing to mix; choose another --out", field="--out")
            return
        if self.path.exists() and not self.path.is_dir():
            raise SweepFolderError(f"{self.path} is a file, not a folder", field="--out")
        if self.path.exists() and any(p.name != ".lock" for p in self.path.iterdir()):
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

    def info(self, field: str = "FOLDER") -> dict:
        """The parsed ``study.json``; one line naming the file if it is missing, not
        UTF-8, not JSON or not an object with a string ``fingerprint``."""
        info_path = self.path / "study.json"
        if not info_path.is_file():
            raise SweepFolderError(f"{self.path} is not a sweep results folder (no "
                                   "study.json)", field=field)
        text = read_text(info_path, SweepFolderError, field)
        try:
            info = json.loads(text)
        except ValueError as exc:
            raise SweepFolderError(f"{info_path} is not valid JSON ({exc})",
                                   field=field) from None
        if not isinstance(info, dict) or not isinstance(info.get("fingerprint"), str):
            raise SweepFolderError(f"{info_path} is not a sweep folder's study.json (need an "
                                   "object with a string fingerprint)", field=field)
        return info

    def parts(self) -> list[Path]:
        return sorted(self.runs.glob("part-*.parquet")) if self.runs.is_dir() else []

    def remove_temporaries(self) -> int:
        """Delete the hidden temporary parts a killed sweep left in ``runs/`` (call only
        while holding the lock: no other sweep is writing); returns how many."""
        stale = list(self.runs.glob(".part-*")) if self.runs.is_dir() else []
        for path in stale:
            path.unlink(missing_ok=True)
        return len(stale)

    def read_part(self, part: Path) -> Any:
        """The table of one part; :class:`DamagedPart` if it cannot be read whole or
        has no ``run_id`` column."""
        pq = require_extra("pyarrow.parquet")
        try:
            table = pq.read_table(part)
        except Exception as exc:  # ArrowInvalid, OSError, ...: the bytes are not a table
            raise DamagedPart(part, f"{type(exc).__name__}: {exc}") from None
        if "run_id" not in table.column_names:
            raise DamagedPart(part, "no run_id column")
        return table

    def quarantine(self, part: Path, reason: str) -> Path:
        """Move an unreadable part to ``quarantine/`` (its runs are computed again)."""
        target = self.path / "quarantine" / part.name
        target.parent.mkdir(exist_ok=True)
        shutil.move(str(part), str(target))
        return target

    def finished(self, warn: Callable[[str], None] | None = None
                 ) -> dict[str, tuple[str | None, str | None]]:
        """Each run id in ``runs/`` with the :func:`~torquemin._version.code_fingerprint`
        of the code that computed it (None in rows written before the column existed)
        and its row's ``outcome``, the row :meth:`table` keeps. An unreadable part is
        moved to ``quarantine/`` with a one-line warning (``warn``, default stderr), so
        its runs are redone."""
        ids: list[str] = []
        codes: list[str | None] = []
        outcomes: list[str | None] = []
        for part in self.parts():
            try:
                table = self.read_part(part)
            except DamagedPart as exc:
                moved = self.quarantine(part, exc.reason)
                (warn or _warn)(f"warning: {part} is damaged ({exc.reason}); moved to "
                                f"{moved}, its runs are computed again")
                continue
            ids.extend(table.column("run_id").to_pylist())
            codes.extend(code_column(table))
            outcomes.extend(outcome_column(table))
        return {rid: (codes[i], outcomes[i]) for rid, i in chosen_rows(ids, outcomes).items()}

    def write_part(self, rows: list[dict]) -> Path:
        """Write ``rows`` as one new part, atomically."""
        pa = require_extra("pyarrow")
        pq = require_extra("pyarrow.parquet")
        name = f"part-{datetime.now(timezone.utc):%Y%m%dT%H%M%S%f}-{uuid.uuid4().hex[:8]}.parquet"
        final = self.runs / name
        with atomic_output(final, durable=True) as tmp:
            pq.write_table(rows_to_table(rows, pa), tmp)
        return final

    def table(self, damaged: list | None = None) -> Any:
        """Every finished run, one row per run id (:func:`chosen_rows`: the first written
        wins, but a failed row gives way to a later one, a run computed again with
        ``--retry-failed``).

        An unreadable part raises a one-line :class:`SweepFolderError` naming it; with a
        list ``damaged``, it is skipped instead and ``(path, rows or None)`` appended
        (``rows`` when the part's footer still says how many it held)."""
        pa = require_extra("pyarrow")
        pq = require_extra("pyarrow.parquet")
        parts = self.parts()
        tables = []
        for part in parts:
            try:
                tables.append(self.read_part(part))
            except DamagedPart as exc:
                if damaged is None:
                    raise SweepFolderError(f"{part} is damaged ({exc.reason}); rerun the "
                                           "sweep to set it aside and redo its runs",
                                           field="FOLDER") from None
                try:
                    rows = pq.ParquetFile(part).metadata.num_rows
                except Exception:
                    rows = None
                damaged.append((part, rows))
        if not tables:
            raise SweepFolderError(f"{self.path} has no finished runs yet", field="FOLDER")
        table = pa.concat_tables(tables, promote_options="default")
        ids = table.column("run_id").to_pylist()
        chosen = chosen_rows(ids, outcome_column(table))
        if len(chosen) < len(ids):
            table = table.take(sorted(chosen.values()))
        return table


class DamagedPart(Exception):
    """A part of ``runs/`` that cannot be read (internal: turned into a warning or a
    :class:`SweepFolderError`)."""
    def __init__(self, part: Path, reason: str):
        self.part, self.reason = part, reason
        super().__init__(f"{part}: {reason}")


class FolderLock:
    """An advisory lock (``fcntl.flock``) on ``path``, held for a sweep's life; the file
    holds the holder's process id. The kernel releases it when the holder dies, so a
    killed sweep's lock is taken over by the next sweep."""
    def __init__(self, path: Path):
        self.path = Path(path)
        self._fd: int | None = None

    def acquire(self) -> "FolderLock":
        import fcntl

        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise SweepFolderError(f"cannot create {self.path}: {exc.strerror or exc}",
                                   field="--out") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
            finally:
                os.close(fd)
            raise SweepBusy(f"{self.path.parent} is being swept by process {holder}; wait "
                            "for it to end or stop it, or choose another --out",
                            field="--out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None

    def __enter__(self) -> "FolderLock":
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def code_column(table: Any) -> list[str | None]:
    """The ``code`` column of a results table (Arrow) as a list; None for every row
    when the table was written before the column existed."""
    if "code" in table.column_names:
        return table.column("code").to_pylist()
    return [None] * table.num_rows


def other_code_warning(codes: Any, where: Path, fate: str) -> str | None:
    """One line when some of the finished rows' ``codes`` (their code fingerprints)
    are not this code's: the run ids do not change with the code, so such rows would be
    reused silently. None when every row is this code's."""
    codes = list(codes)
    current = code_fingerprint()
    other = sum(code != current for code in codes)
    if not other:
        return None
    return (f"warning: {other} of the {len(codes)} finished runs in {where} were computed "
            f"by other torquemin code (this code is {current}; rows carry theirs in the "
            f"'code' column); they are {fate}: sweep into a new folder to compute them "
            "with this code")


def _warn(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def chosen_rows(ids: list[str], outcomes: list[str | None]) -> dict[str, int]:
    """The row kept for each run id, by index in the order written: the first, unless
    its ``outcome`` is not ``ok`` (it raised or broke down) and a later row of the same
    run exists (the run computed again with ``--retry-failed``): then the later one."""
    chosen: dict[str, int] = {}
    for i, rid in enumerate(ids):
        if rid not in chosen or outcomes[chosen[rid]] != "ok":
            chosen[rid] = i
    return chosen


def outcome_column(table: Any) -> list[str | None]:
    """A part's ``outcome`` column as a list (``"ok"`` where a part predates it)."""
    if "outcome" not in table.column_names:
        return ["ok"] * table.num_rows
    return table.column("outcome").to_pylist()


def rows_to_table(rows: list[dict], pa: ModuleType) -> Any:
    """Rows (dicts, possibly with different keys) to a pyarrow Table; a key a row lacks
    is null there."""
    keys: dict[str, None] = {}
    for row in rows:
        keys.update(dict.fromkeys(row))
    return pa.table({k: pa.array([row.get(k) for row in rows]) for k in keys})


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def load_table(out: str | os.PathLike) -> Any:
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


#: ``prctl`` option: the signal a process gets when its parent dies (linux/prctl.h).
PR_SET_PDEATHSIG = 1
#: Seconds between checks of the parent's process id where ``prctl`` is missing.
WATCH_PARENT_SECONDS = 0.5


def die_with_parent(parent: int) -> None:
    """End this process when process ``parent`` (its parent) ends: the kernel's
    parent-death signal on Linux, else a daemon thread that polls ``os.getppid()``."""
    libc_name = ctypes.util.find_library("c") if sys.platform.startswith("linux") else None
    armed = False
    if libc_name:
        try:
            libc = ctypes.CDLL(libc_name, use_errno=True)
            armed = libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)
    if armed:
        return

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(WATCH_PARENT_SECONDS)
        os._exit(1)

    threading.Thread(target=watch, name="torquemin-watch-parent", daemon=True).start()


def _init_worker(parent: int | None = None) -> None:
    # Ctrl-C goes to the whole process group; only the parent handles it.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent is not None:
        die_with_parent(parent)


class ProcessBackend:
    """``workers`` local processes (spawned, one BLAS thread each)."""

    def __init__(self, workers: int):
        self._saved = {v: os.environ.get(v) for v in THREAD_VARIABLES}
        for var in self._saved:  # inherited by the spawned workers
            os.environ[var] = "1"
        self.pool = cf.ProcessPoolExecutor(max_workers=workers, initializer=_init_worker,
                                           initargs=(os.getpid(),),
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

    def submit(self, task: dict) -> Any:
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
              backend_factory: Callable[[], Any] | None = None,
              max_total: int | None = MAX_RUNS, confirm: bool = False,
              jit: bool = False, screen: bool | None = None,
              retry_failed: bool = False) -> SweepReport:
    """Run every combination of ``study`` not yet in ``out``.

    ``workers`` local processes (default: the CPUs available; 0 runs in this process),
    or the Dask cluster at ``scheduler`` (``tcp://HOST:PORT``). ``max_runs`` stops after
    that many new runs. Ctrl-C stops cleanly: finished runs are written, runs in flight
    are dropped, and the report says ``interrupted``. A study of more than ``max_total``
    runs is refused unless ``confirm``. The folder is locked for the sweep's life (a
    second sweep on it is refused); a damaged part is moved to ``quarantine/`` and its
    runs computed again. Runs are drawn as they are submitted, so work starts at once.
    ``jit``: every optimum run compiles its fine grid's NLP first
    (:attr:`torquemin.optimal.SolverSettings.jit`; each row's ``solver_settings`` says
    so): about a minute a motion on a 7-joint robot, where a hard motion's solve then
    gets several times the iterations within the same CPU cap; refused without gcc.
    ``screen``: ``False`` runs every optimum's whole cascade, ``True`` screens it
    (:attr:`torquemin.optimal.SolverSettings.screen`), ``None`` as
    :data:`torquemin.sweeps.optimum.SETTINGS` says (it screens). ``retry_failed``: the
    runs whose row in ``out`` raised or broke down are computed again (after an
    upgrade that mends them); the new row is the one the table keeps.
    """
    require_extra("pyarrow")
    if not isinstance(study, Study):
        raise UserInputError(f"must be a Study (see load_study), got {type(study).__name__}",
                             field="study")
    if workers is not None and scheduler is not None:
        raise UserInputError("give either --workers or --scheduler, not both", field="--workers")
    for name, value in (("--workers", workers), ("--max-runs", max_runs)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int)):
            raise UserInputError(f"must be an integer, got {value!r}", field=name)
    if workers is not None and workers < 0:
        raise UserInputError(f"must be >= 0, got {workers}", field="--workers")
    if max_runs is not None and max_runs < 0:
        raise UserInputError(f"must be >= 0, got {max_runs}", field="--max-runs")
    total = study.run_count
    if jit:
        require_compiler("--jit")
    if max_total is not None and total > max_total and not confirm:
        raise UserInputError(f"the study has {total} runs ({len(study.motions)} motions x "
                             f"{len(study.method_sets)} method sets), more than {max_total}; "
                             "give --yes to run them anyway", field="--yes")
    folder = ResultsFolder(out)
    session = uuid.uuid4().hex[:12]
    param_names = study.param_names()
    set_index = {canonical_hash([name, params]): i
                 for i, (name, params) in enumerate(study.method_sets)}
    started = time.perf_counter()
    computed = failed = skipped = 0
    interrupted = False
    buffer: list[dict] = []
    buffer_since = 0.0
    by_id: dict[str, tuple[int, Run]] = {}

    def flush() -> None:
        nonlocal buffer
        if buffer:
            folder.write_part(buffer)
            buffer = []

    def record(output: dict) -> None:
        nonlocal computed, failed, buffer_since
        row = output["row"]
        index, run = by_id.pop(row["run_id"])
        full = {"run_id": run.run_id, "study": study.name, "fingerprint": study.fingerprint,
                "session": session, "method": run.method,
                "method_set_index": set_index[canonical_hash([run.method, run.params])],
                "params": json.dumps(run.params, sort_keys=True)}
        full.update({f"param_{k}": run.params.get(k) for k in param_names})
        full.update(motion_columns(run.motion, index))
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

    # the backend first: a refused scheduler leaves nothing behind
    if backend_factory is not None:
        backend = backend_factory()
    elif scheduler is not None:
        backend = DaskBackend(scheduler)
    elif workers == 0:
        backend = InlineBackend()
    else:
        backend = ProcessBackend(workers or _cpu_count())
    lock = bar = None
    exhausted = walked_all = False
    done_ids: set[str] = set()
    try:
        lock = folder.lock()
        folder.claim(study)
        folder.remove_temporaries()
        finished = folder.finished()
        done_ids = {rid for rid, (_, outcome) in finished.items()
                    if not retry_failed or outcome == "ok"}
        stale = other_code_warning([finished[rid][0] for rid in done_ids], folder.path,
                                   "kept, not recomputed")
        if stale:
            _warn(stale)
        bar = _progress_bar(total, min(len(done_ids), total), study.name, progress)
        queue = study.indexed_runs()
        submitted = 0
        pending: set = set()
        while True:
            while not exhausted and len(pending) < backend.window:
                if max_runs is not None and submitted >= max_runs:
                    exhausted = True
                    break
                item = next(queue, None)
                if item is None:
                    exhausted = walked_all = True
                    break
                index, run = item
                if run.run_id in done_ids or run.run_id in by_id:
                    skipped += 1
                    continue
                by_id[run.run_id] = (index, run)
                pending.add(backend.submit(task_of(run, study, keep_series, jit, screen)))
                submitted += 1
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
            if bar is not None:
                bar.close()
            try:
                backend.close(interrupted)
            finally:
                if lock is not None:
                    lock.release()
    if not walked_all:
        # the walk stopped early: the finished runs not walked over are still present
        skipped = max(skipped, min(len(done_ids), total - computed))
    remaining = total - skipped - computed
    return SweepReport(total, skipped, computed, failed, remaining, interrupted,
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


def sweep_file(study_path: str | os.PathLike, out: str | os.PathLike,
               **options: Any) -> SweepReport:
    """Load the study at ``study_path`` and run it into ``out`` (see :func:`run_sweep`)."""
    return run_sweep(load_study(study_path), out, **options)

