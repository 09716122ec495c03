"""Scenario files: TOML, validated on load into a :class:`Scenario`.

Layout (units in brackets)::

    name = "short"                 # optional; default: the file's stem
    description = "..."            # optional
    [robot]
    kind = "planar"
    link_lengths = [1, 1, 1]       # [m]
    link_masses = [10, 10, 10]     # [kg]
    link_com = [0.5, 0.5, 0.5]     # optional [m from the joint]; default mid-link
    link_inertia = [...]           # optional [kg m^2 about the centre]; default m l^2/12
    gravity = [0, 0]               # [m/s^2] in the plane; or 0
    torque_limits = [54, 24, 6]    # [N m], symmetric
    q0_deg = [-45, 135, -135]      # [deg]
    [trajectory]
    kind = "bang_bang_line"        # or "quintic_line"
    displacement = [0.2, 0.2]      # [m per axis]
    acceleration = [2, 2]          # [m/s^2 per axis, or one number]  (bang_bang_line)
    duration = 1.0                 # [s]                               (quintic_line)
    hold = 0.0                     # optional [s] at rest at the end point after the motion
    [control]
    dt = 0.001                     # [s]
    kp = 10                        # [1/s^2]: K_P = kp I, or a list for a diagonal
    kd = 1                         # [1/s]:   K_D = kd I, or a list
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from torquemin.errors import ScenarioError, UserInputError
from torquemin.problem import Problem
from torquemin.robots.planar import PlanarArm
from torquemin.trajectories import BangBangLine, Line, QuinticLine

#: Smallest singular value of J(q0) below which the start is called singular.
SINGULAR_START = 1e-6


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: the robot, the desired motion and the control settings."""

    name: str
    description: str
    robot: Any
    trajectory: Line
    dt: float
    kp: np.ndarray
    kd: np.ndarray
    hold: float = 0.0
    source: str = ""
    data: dict = field(default_factory=dict, repr=False)

    def problem(self) -> Problem:
        return Problem(robot=self.robot, trajectory=self.trajectory, dt=self.dt,
                       kp=self.kp, kd=self.kd)


# ---------------------------------------------------------------- field readers
def _table(data: dict, key: str, allowed: set[str], required: bool = True) -> dict:
    value = data.get(key)
    if value is None:
        if required:
            raise ScenarioError("missing section", field=f"[{key}]")
        return {}
    if not isinstance(value, dict):
        raise ScenarioError("must be a table", field=key)
    unknown = set(value) - allowed
    if unknown:
        raise ScenarioError(f"unknown key {sorted(unknown)[0]!r}; allowed: "
                            f"{', '.join(sorted(allowed))}", field=f"[{key}]")
    return value


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def number(table: dict, key: str, where: str, *, default: float | None = None,
           positive: bool = False, nonnegative: bool = False) -> float:
    name = f"{where}.{key}"
    if key not in table:
        if default is None:
            raise ScenarioError("missing; need a number", field=name)
        return default
    v = table[key]
    if not _is_number(v):
        raise ScenarioError(f"must be a number, got {v!r}", field=name)
    if positive and v <= 0:
        raise ScenarioError(f"must be > 0, got {v}", field=name)
    if nonnegative and v < 0:
        raise ScenarioError(f"must be >= 0, got {v}", field=name)
    return float(v)


def numbers(table: dict, key: str, where: str, *, length: int | None = None,
            required: bool = True, positive: bool = False,
            scalar_ok: bool = False) -> np.ndarray | None:
    name = f"{where}.{key}"
    if key not in table:
        if required:
            raise ScenarioError("missing; need a list of numbers", field=name)
        return None
    v = table[key]
    if scalar_ok and _is_number(v):
        v = [v] * (length or 1)
    if not isinstance(v, list) or not v or not all(_is_number(x) for x in v):
        raise ScenarioError(f"must be a list of numbers, got {v!r}", field=name)
    if length is not None and len(v) != length:
        raise ScenarioError(f"has {len(v)} entries, need {length}", field=name)
    a = np.array(v, dtype=float)
    if positive and np.any(a <= 0):
        raise ScenarioError(f"entries must be > 0, got {v}", field=name)
    return a


def string(table: dict, key: str, where: str, allowed: list[str] | None = None,
           default: str | None = None) -> str:
    name = f"{where}.{key}"
    if key not in table:
        if default is None:
            raise ScenarioError(f"missing; allowed: {', '.join(allowed or [])}", field=name)
        return default
    v = table[key]
    if not isinstance(v, str) or (allowed and v not in allowed):
        raise ScenarioError(f"got {v!r}; allowed: {', '.join(allowed or ['a string'])}",
                            field=name)
    return v


# ---------------------------------------------------------------- sections
def build_planar(table: dict) -> PlanarArm:
    where = "robot"
    lengths = numbers(table, "link_lengths", where, positive=True)
    n = lengths.size
    if n < 2:
        raise ScenarioError("a planar arm needs at least 2 links", field="robot.link_lengths")
    masses = numbers(table, "link_masses", where, length=n, positive=True)
    limits = numbers(table, "torque_limits", where, length=n, positive=True)
    q0 = np.deg2rad(numbers(table, "q0_deg", where, length=n))
    gravity = numbers(table, "gravity", where, required=False, scalar_ok=True, length=2)
    return PlanarArm(
        link_lengths=lengths, link_masses=masses, torque_limits=limits, q0=q0,
        link_com=numbers(table, "link_com", where, length=n, required=False),
        link_inertia=numbers(table, "link_inertia", where, length=n, required=False),
        gravity=np.zeros(2) if gravity is None else gravity,
        name=table.get("name", f"planar {n}R arm"),
    )


#: Robot kinds: ``kind`` -> (builder from the [robot] table, the table's allowed keys).
ROBOT_KINDS: dict[str, tuple[Callable[[dict], Any], set[str]]] = {
    "planar": (build_planar, {"kind", "name", "link_lengths", "link_masses", "link_com",
                              "link_inertia", "gravity", "torque_limits", "q0_deg"}),
}

TRAJECTORY_KEYS = {"kind", "displacement", "acceleration", "duration", "hold"}


def build_trajectory(table: dict, start: np.ndarray) -> Line:
    where = "trajectory"
    kind = string(table, "kind", where, ["bang_bang_line", "quintic_line"])
    d = numbers(table, "displacement", where, length=start.size)
    if kind == "bang_bang_line":
        if "duration" in table:
            raise ScenarioError("a bang_bang_line's duration follows from displacement and "
                                "acceleration; remove it", field="trajectory.duration")
        acc = numbers(table, "acceleration", where, length=start.size, positive=True,
                      scalar_ok=True)
        return BangBangLine.from_acceleration(start, d, acc)
    if "acceleration" in table:
        raise ScenarioError("a quintic_line takes a duration, not an acceleration",
                            field="trajectory.acceleration")
    return QuinticLine(start=start, displacement=d,
                       duration=number(table, "duration", where, positive=True))


def gains(table: dict, key: str, m: int) -> np.ndarray:
    v = numbers(table, key, "control", length=m, scalar_ok=True)
    if np.any(v < 0):
        raise ScenarioError("gains must be >= 0", field=f"control.{key}")
    return np.diag(v)


def check_start(robot: Any, field_name: str = "robot.q0_deg") -> None:
    """Refuse a start configuration where the task Jacobian loses rank."""
    snap = robot.snapshot(robot.q0, np.zeros(robot.n_joints))
    sigma = np.linalg.svd(snap.J, compute_uv=False)
    if sigma.min() < SINGULAR_START * max(1.0, sigma.max()):
        raise ScenarioError(
            f"the start configuration is singular (smallest singular value of J is "
            f"{sigma.min():.2e}); choose joint angles away from stretched or folded poses",
            field=field_name)


def scenario_from_dict(data: dict, name: str, source: str = "") -> Scenario:
    """Validate a parsed scenario file and build its objects."""
    unknown = set(data) - {"name", "description", "robot", "trajectory", "control"}
    if unknown:
        raise ScenarioError(f"unknown section or key {sorted(unknown)[0]!r}; allowed: name, "
                            "description, [robot], [trajectory], [control]", field="scenario")
    robot_table = data.get("robot")
    if not isinstance(robot_table, dict):
        raise ScenarioError("missing section", field="[robot]")
    kind = string(robot_table, "kind", "robot", sorted(ROBOT_KINDS))
    builder, keys = ROBOT_KINDS[kind]
    robot_table = _table(data, "robot", keys)
    try:
        robot = builder(robot_table)
    except ScenarioError:
        raise
    except UserInputError as exc:
        raise ScenarioError(str(exc)) from None
    check_start(robot)
    traj_table = _table(data, "trajectory", TRAJECTORY_KEYS)
    start = np.asarray(robot.task_value(robot.q0), float)
    trajectory = build_trajectory(traj_table, start)
    if hasattr(robot, "check_reachable"):
        try:
            robot.check_reachable(trajectory.path_points())
        except UserInputError as exc:
            raise ScenarioError(str(exc)) from None
    control = _table(data, "control", {"dt", "kp", "kd"})
    dt = number(control, "dt", "control", positive=True)
    if dt > 0.1 * trajectory.duration:
        raise ScenarioError(f"dt = {dt} s is too coarse for a {trajectory.duration:.3f} s "
                            "motion; need dt <= duration / 10", field="control.dt")
    m = robot.task_dim
    return Scenario(
        name=str(data.get("name", name)),
        description=str(data.get("description", "")),
        robot=robot, trajectory=trajectory, dt=dt,
        kp=gains(control, "kp", m), kd=gains(control, "kd", m),
        hold=number(traj_table, "hold", "trajectory", default=0.0, nonnegative=True),
        source=source, data=data,
    )


def read_toml(path: Path, error: type[UserInputError] = ScenarioError,
              field_name: str = "scenario") -> dict:
    """The parsed TOML file at ``path``; an unreadable or malformed file raises ``error``
    naming ``field_name``."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise error(f"cannot read {path}: {exc.strerror}", field=field_name) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path} is not valid TOML: {exc}", field=field_name) from None


def read_scenario_file(path: Path) -> Scenario:
    return scenario_from_dict(read_toml(path), name=path.stem, source=str(path))
