"""The outcome of one simulation: time series and what produced them.

A :class:`Result` saves to and loads from one compressed ``.npz`` file (numpy's own
format, readable without torquemin): one array per series, and the metadata as JSON.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from torquemin.errors import ResultFormatError
from torquemin._files import atomic_output

#: Bumped whenever the saved layout changes; :meth:`Result.load` refuses others.
FORMAT_VERSION = 1

SERIES = ("t", "q", "qd", "qdd", "tau", "tau_future", "x", "x_desired", "tracking_error",
          "status", "step_time_ns", "task_slack", "qdd_realised", "model_time_ns")

#: Optional joint-limit arrays (files written before them load as ``None``: no limits).
LIMITS = ("position_lower", "position_upper", "velocity_limits")


@dataclass
class Result:
    """Time series of one run, time-major, SI units.

    Attributes
    ----------
    t : (N,) sample times [s]; step ``k`` runs from ``t[k]`` to ``t[k] + dt``.
    q, qd, qdd : (N, n) joint positions [rad], velocities [rad/s], accelerations [rad/s^2].
    tau : (N, n) applied torques [N m].
    tau_future : (N, n) the method's estimated future torque [N m], or ``None``.
    qdd_realised : (N, n) the joint acceleration an independent plant (MuJoCo) realised
        over each step, ``(qd[k+1] - qd[k]) / dt`` [rad/s^2], or ``None`` for the
        model's own integration (where it is ``qdd``).
    x, x_desired : (N, m) task value and its reference [m for positions].
    tracking_error : (N,) norm of the task error [m for positions].
    status : (N,) :class:`torquemin.methods.Status` codes.
    step_time_ns : (N,) wall time of each method step [ns].
    model_time_ns : (N,) wall time of each step's model snapshot (M, S, g, J, h, x at
        the state) [ns], or ``None`` (results saved before it was measured).
    torque_lower, torque_upper : (n,) torque limits [N m].
    task_slack : (N, m) the slack of the task row where a bounded method relaxed the
        task [m/s^2 for positions] (zero where the task held), or ``None`` for methods
        that never relax (optional: results saved without it load with ``None``).
    position_lower, position_upper : (n,) joint position limits [rad] (``-inf``/``inf``
        where none), or ``None`` for a result without limits (old files load so).
    velocity_limits : (n,) joint velocity limits [rad/s] (``inf`` where none), or
        ``None``.
    meta : scenario, method, parameters, dt, robot, plant, version, and ``error`` (the
        message of a numerical breakdown that ended the run early, else ``None``).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    x: np.ndarray
    x_desired: np.ndarray
    tracking_error: np.ndarray
    status: np.ndarray
    step_time_ns: np.ndarray
    torque_lower: np.ndarray
    torque_upper: np.ndarray
    tau_future: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    task_slack: np.ndarray | None = None
    qdd_realised: np.ndarray | None = None
    model_time_ns: np.ndarray | None = None
    position_lower: np.ndarray | None = None
    position_upper: np.ndarray | None = None
    velocity_limits: np.ndarray | None = None

    @property
    def steps(self) -> int:
        return int(self.t.size)

    @property
    def dt(self) -> float:
        return float(self.meta["dt"])

    @property
    def error(self) -> str | None:
        return self.meta.get("error")

    @property
    def method(self) -> str:
        return str(self.meta.get("method", "?"))

    def save(self, path: str | os.PathLike) -> Path:
        """Write to ``path`` (``.npz``) atomically: a temporary file, then a rename."""
        path = Path(path)
        arrays = {name: getattr(self, name) for name in SERIES if getattr(self, name) is not None}
        arrays["torque_lower"] = self.torque_lower
        arrays["torque_upper"] = self.torque_upper
        for name in LIMITS:
            if getattr(self, name) is not None:
                arrays[name] = np.asarray(getattr(self, name), float)
        meta = dict(self.meta, format_version=FORMAT_VERSION)
        arrays["meta"] = np.array(json.dumps(meta))
        with atomic_output(path) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Result":
        """Read a result written by :meth:`save`; refuse other files and versions, and
        damaged ones (truncated, bit-flipped, empty), in one line naming the file."""
        if not isinstance(path, (str, os.PathLike)):
            raise ResultFormatError(f"must be a path to a .npz file, got "
                                    f"{type(path).__name__}", field="path")
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                if not hasattr(data, "files") or "meta" not in data.files:
                    raise ResultFormatError(f"{path} is not a torquemin result (no meta)",
                                            field="result")
                meta = json.loads(str(data["meta"]))
                if not isinstance(meta, dict):
                    raise ResultFormatError(f"{path} is not a torquemin result (its meta is "
                                            "not an object)", field="result")
                version = meta.get("format_version")
                if version != FORMAT_VERSION:
                    raise ResultFormatError(
                        f"{path} has result format {version}, this torquemin reads "
                        f"{FORMAT_VERSION}; re-run the simulation", field="result")
                arrays = {name: data[name] for name in data.files if name != "meta"}
            unknown = set(arrays) - set(SERIES) - {"torque_lower", "torque_upper", *LIMITS}
            if unknown:
                raise ResultFormatError(f"{path} is not a torquemin result (unknown array "
                                        f"{sorted(unknown)[0]!r})", field="result")
            optional = {name: arrays.pop(name, None)
                        for name in ("tau_future", "qdd_realised", "model_time_ns", *LIMITS)}
            result = cls(meta=meta, **optional, **arrays)
            result.check()
        except ResultFormatError:
            raise
        except Exception as exc:  # BadZipFile, EOFError, zlib.error, a missing array...
            raise ResultFormatError(f"{path} is not a torquemin result or is damaged "
                                    f"({type(exc).__name__}: {exc})", field="result") from None
        return result

    def check(self) -> None:
        """Refuse series of inconsistent shapes (a tampered or foreign file)."""
        n_steps = self.t.shape[0] if self.t.ndim == 1 else -1
        if n_steps < 0:
            raise ResultFormatError("t must be one-dimensional", field="result")
        for name in SERIES:
            value = getattr(self, name)
            if value is not None and (value.ndim == 0 or value.shape[0] != n_steps):
                raise ResultFormatError(f"{name} has shape {value.shape}, need {n_steps} "
                                        "rows (one per sample)", field="result")
        if not isinstance(self.meta.get("dt"), (int, float)):
            raise ResultFormatError("meta.dt must be a number [s]", field="result")
