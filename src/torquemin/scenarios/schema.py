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
    position_limits_deg = [[-170, 170], ...]  # optional [deg]; default none
    velocity_limits = [2, 2, 2]    # optional [rad/s]; default none (inf = none)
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

A URDF robot (Pinocchio) instead of the planar arm::

    [robot]
    kind = "urdf"
    robot = "panda"                # a robot of example-robot-data by name, or
    urdf = "path/to/arm.urdf"      # a URDF file (relative to the scenario file)
    frame = "panda_hand_tcp"       # optional; default per robot
    task = "position"              # "planar" (x, y), "position" (3) or "pose" (6)
    gravity = [0, 0, -9.81]        # optional [m/s^2] in world axes; default -z; or 0
    torque_limits = [...]          # optional [N m]; default the URDF's effort limits
    q0_deg = [...]                 # optional [deg]; default per robot, else zero
    locked_joints = ["..."]        # optional; default fingers and grippers
    position_limits_deg = [[lo, hi], ...]  # optional [deg]; default the URDF's
    velocity_limits = [...]        # optional [rad/s]; default the URDF's

The trajectory's ``displacement`` is then 3-D (2-D for a planar task); a pose task
keeps the start orientation. An optional ``[plant]`` section chooses what advances
the state::

    [plant]
    kind = "mujoco"                # default "model": the report's eq. 9
    integrator = "rk4"             # mujoco only: rk4, euler, implicitfast or eq9
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from torquemin._files import check_file_name, read_text
from torquemin.core.problem import Problem
from torquemin.core.trajectories import BangBangLine, Line, QuinticLine
from torquemin.errors import ScenarioError, UserInputError
from torquemin.plants import PLANTS
from torquemin.robots.pinocchio import DEFAULT_GRAVITY, TASKS, installed_robot, load_urdf
from torquemin.robots.planar import PlanarArm
from torquemin.simulate import MAX_SAMPLES, sample_count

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
    plant: str = "model"
    plant_options: dict = field(default_factory=dict)
    data: dict = field(default_factory=dict, repr=False)

    def problem(self) -> Problem:
        return Problem(robot=self.robot, trajectory=self.trajectory, dt=self.dt,
                       kp=self.kp, kd=self.kd)


# ---------------------------------------------------------------- field readers
def section(data: dict, key: str, allowed: set[str], required: bool = True) -> dict:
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


def _is_bound(v: Any) -> bool:
    """A number or an infinity (``inf`` in TOML: no limit)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and not math.isnan(v)


def joint_limit_options(table: dict, n: int | None = None) -> dict[str, Any]:
    """``position_limits`` [rad] and ``velocity_limits`` [rad/s] from the [robot] keys
    ``position_limits_deg = [[lo, hi], ...]`` [deg] and ``velocity_limits = [...]``
    [rad/s] where present (``inf`` leaves a side unlimited). Lengths are checked against
    ``n`` here when known, else by the robot."""
    options: dict[str, Any] = {}
    name = "robot.position_limits_deg"
    if "position_limits_deg" in table:
        v = table["position_limits_deg"]
        if (not isinstance(v, list) or not v or not all(
                isinstance(p, list) and len(p) == 2 and all(_is_bound(x) for x in p)
                for p in v)):
            raise ScenarioError(f"must be a list of [lower, upper] pairs in degrees, got {v!r}",
                                field=name)
        if n is not None and len(v) != n:
            raise ScenarioError(f"has {len(v)} pairs, need one per joint ({n})", field=name)
        options["position_limits"] = np.deg2rad(np.array(v, dtype=float))
    name = "robot.velocity_limits"
    if "velocity_limits" in table:
        v = table["velocity_limits"]
        if not isinstance(v, list) or not v or not all(_is_bound(x) for x in v):
            raise ScenarioError(f"must be a list of numbers [rad/s], got {v!r}", field=name)
        if n is not None and len(v) != n:
            raise ScenarioError(f"has {len(v)} entries, need one per joint ({n})", field=name)
        options["velocity_limits"] = np.array(v, dtype=float)
    return options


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
        **joint_limit_options(table, n),
    )


def build_urdf(table: dict) -> Any:
    """A :class:`~torquemin.robots.pinocchio.PinocchioRobot` from the [robot] table."""
    where = "robot"
    if ("robot" in table) == ("urdf" in table):
        raise ScenarioError("give exactly one of robot = NAME (an installed robot) or "
                            "urdf = PATH", field="robot.robot")
    options: dict[str, Any] = {"task": string(table, "task", where, list(TASKS),
                                              default="position")}
    if "frame" in table:
        options["frame"] = string(table, "frame", where)
    gravity = table.get("gravity", list(DEFAULT_GRAVITY))
    if _is_number(gravity) and gravity == 0:
        gravity = [0.0, 0.0, 0.0]
    options["gravity"] = numbers({"gravity": gravity}, "gravity", where, length=3)
    limits = numbers(table, "torque_limits", where, required=False, positive=True)
    if limits is not None:
        options["torque_limits"] = limits
    q0 = numbers(table, "q0_deg", where, required=False)
    if q0 is not None:
        options["q0"] = np.deg2rad(q0)
    if "locked_joints" in table:
        locked = table["locked_joints"]
        if not isinstance(locked, list) or not all(isinstance(j, str) for j in locked):
            raise ScenarioError(f"must be a list of joint names, got {locked!r}",
                                field="robot.locked_joints")
        options["locked_joints"] = locked
    if "name" in table:
        options["name"] = string(table, "name", where)
    options.update(joint_limit_options(table))
    if "robot" in table:
        return installed_robot(string(table, "robot", where), **options)
    return load_urdf(string(table, "urdf", where), **options)


#: Robot kinds: ``kind`` -> (builder from the [robot] table, the table's allowed keys).
ROBOT_KINDS: dict[str, tuple[Callable[[dict], Any], set[str]]] = {
    "planar": (build_planar, {"kind", "name", "link_lengths", "link_masses", "link_com",
                              "link_inertia", "gravity", "torque_limits", "q0_deg",
                              "position_limits_deg", "velocity_limits"}),
    "urdf": (build_urdf, {"kind", "name", "robot", "urdf", "frame", "task", "gravity",
                          "torque_limits", "q0_deg", "locked_joints",
                          "position_limits_deg", "velocity_limits"}),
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


def scenario_name(name: Any) -> str:
    """The scenario's ``name`` if it is a plain file name (it becomes part of output
    file names); else a one-line :class:`ScenarioError` naming ``name``."""
    return check_file_name(name, field="name", error=ScenarioError)


def scenario_from_dict(data: dict, name: str, source: str = "") -> Scenario:
    """Validate a parsed scenario file and build its objects."""
    if not isinstance(data, dict):
        raise ScenarioError(f"must be a table of sections, got {type(data).__name__}",
                            field="scenario")
    unknown = set(data) - {"name", "description", "robot", "trajectory", "control", "plant"}
    if unknown:
        raise ScenarioError(f"unknown section or key {sorted(unknown)[0]!r}; allowed: name, "
                            "description, [robot], [trajectory], [control], [plant]",
                            field="scenario")
    robot_table = data.get("robot")
    if not isinstance(robot_table, dict):
        raise ScenarioError("missing section", field="[robot]")
    kind = string(robot_table, "kind", "robot", sorted(ROBOT_KINDS))
    builder, keys = ROBOT_KINDS[kind]
    robot_table = section(data, "robot", keys)
    try:
        robot = builder(robot_table)
    except ScenarioError:
        raise
    except UserInputError as exc:
        raise ScenarioError.from_error(exc) from None
    check_start(robot)
    traj_table = section(data, "trajectory", TRAJECTORY_KEYS)
    # a robot whose task is not a point (a pose) says where its position line starts
    # and how the line becomes its task trajectory
    if hasattr(robot, "line_start"):
        start = np.asarray(robot.line_start(), float)
    else:
        start = np.asarray(robot.task_value(robot.q0), float)
    trajectory = build_trajectory(traj_table, start)
    if hasattr(robot, "trajectory_from_line"):
        trajectory = robot.trajectory_from_line(trajectory)
    if hasattr(robot, "check_reachable"):
        try:
            robot.check_reachable(trajectory.path_points())
        except UserInputError as exc:
            raise ScenarioError.from_error(exc) from None
    control = section(data, "control", {"dt", "kp", "kd"})
    dt = number(control, "dt", "control", positive=True)
    if dt > 0.1 * trajectory.duration:
        raise ScenarioError(f"dt = {dt} s is too coarse for a {trajectory.duration:.3f} s "
                            "motion; need dt <= duration / 10", field="control.dt")
    m = robot.task_dim
    hold = number(traj_table, "hold", "trajectory", default=0.0, nonnegative=True)
    plant, plant_options = plant_of(data)
    samples = sample_count(trajectory.duration + hold, dt)
    if samples > MAX_SAMPLES:
        raise ScenarioError(f"the run would have {samples:.3g} samples ((duration + hold) "
                            f"/ dt); at most {MAX_SAMPLES:.0e}: raise dt or shorten the "
                            "motion", field="control.dt")
    return Scenario(
        name=scenario_name(data.get("name", name)),
        description=str(data.get("description", "")),
        robot=robot, trajectory=trajectory, dt=dt,
        kp=gains(control, "kp", m), kd=gains(control, "kd", m),
        hold=hold, source=source, data=data, plant=plant, plant_options=plant_options,
    )


def plant_of(data: dict) -> tuple[str, dict]:
    """The optional ``[plant]`` table of a scenario or study file: ``(kind, options)``,
    ``("model", {})`` without one; ``options`` the plant's ``integrator`` where given
    (only a plant that has integrators takes one)."""
    table = section(data, "plant", {"kind", "integrator"}, required=False)
    kind = string(table, "kind", "plant", list(PLANTS), default="model")
    options = {}
    if "integrator" in table:
        integrators = PLANTS[kind].integrators
        if not integrators:
            takers = [name for name, plant in PLANTS.items() if plant.integrators]
            raise ScenarioError(f"only the {' and '.join(takers)} plant takes an integrator",
                                field="plant.integrator")
        options["integrator"] = string(table, "integrator", "plant", list(integrators))
    return kind, options


def read_toml(path: Path, error: type[UserInputError] = ScenarioError,
              field_name: str = "scenario") -> dict:
    """The parsed TOML file at ``path``; an unreadable or malformed file raises ``error``
    naming ``field_name``."""
    text = read_text(path, error, field_name)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path} is not valid TOML: {exc}", field=field_name) from None


def read_scenario_file(path: Path) -> Scenario:
    data = read_toml(path)
    robot = data.get("robot")
    if isinstance(robot, dict) and isinstance(robot.get("urdf"), str):
        urdf = Path(robot["urdf"]).expanduser()
        if not urdf.is_absolute() and (path.parent / urdf).exists():
            data["robot"] = dict(robot, urdf=str(path.parent / urdf))
    return scenario_from_dict(data, name=path.stem, source=str(path))
