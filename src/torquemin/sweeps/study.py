"""Study files: many motions x methods x parameter grids, validated into a list of runs.

A study is TOML (units in brackets)::

    name = "random_reach"           # optional; default: the file's stem
    description = "..."             # optional
    seed = 7                        # seeds the motion generator

    [robot]                         # one robot, exactly as a scenario's [robot] table
    kind = "planar"                 # (any kind in scenarios.schema.ROBOT_KINDS)
    ...
    # or several:  [[robots]] tables, each one a scenario [robot] table

    [motions]
    count = 200                     # random rest-to-rest lines per robot
    profile = "bang_bang_line"      # or "quintic_line"
    length = [0.05, 0.6]            # [m] drawn uniformly in the range (or one number)
    acceleration = [0.5, 3.0]       # [m/s^2] peak path acceleration, uniformly in range
    joint_range_deg = [-180, 180]   # [deg] start angles: one pair for all joints, or a
                                    #   list of pairs; default: the robot's joint limits
                                    #   (attributes joint_lower/joint_upper [rad]) or +-180
    min_singular_value = 0.1        # [m/rad] smallest singular value of J at the start
    workspace_margin = 0.02         # [m] distance the whole path keeps from the boundary
    hold = 0.0                      # [s] at rest at the end point after each motion
    scenarios = ["short", "long"]   # shipped scenario names or TOML paths, run as they are

    [control]                       # for the random motions (scenarios keep their own)
    dt = 0.001                      # [s]
    kp = 10                         # [1/s^2]
    kd = 1                          # [1/s]

    [[methods]]
    name = "mbp"
    preview_steps = [1, 10, 100]    # a list is a grid; a single value is fixed
    [[methods]]
    name = "mtn"
    [[methods]]
    name = "optimal"                # the whole-motion optimum of each motion, its
    tube = 0.002                    #   feasibility and the runs' optimum_ratio: options
                                    #   bounds, rest, tube [m] (torquemin.sweeps.optimum)

Random motions are drawn from ``numpy.random.default_rng([seed, robot index, motion
index])``, so motion ``i`` is the same whatever the count: raising ``count`` or adding
grid values extends a study, and a rerun into the same folder computes only what is new.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import inspect
import itertools
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence, overload

import numpy as np

from torquemin._files import check_file_name
from torquemin.errors import ScenarioError, UserInputError
from torquemin.methods.registry import METHODS, make_method
from torquemin.plants import ALIASES, PLANTS, make_plant
from torquemin.scenarios import load_scenario
from torquemin.scenarios.schema import (ROBOT_KINDS, section, gains, number, numbers,
                                        plant_of, read_toml, string)
from torquemin.sweeps.optimum import (OPTIMUM, OPTIMUM_TYPES, check_casadi,
                                      check_optimum_robot, optimum_sets)
from torquemin.core.trajectories import BangBangLine, Line, QuinticLine


class StudyError(UserInputError):
    """A study file (or its values) is malformed, incomplete or out of range."""


#: Peak of ``s''(tau)`` of the minimum-jerk law ``10 tau^3 - 15 tau^4 + 6 tau^5``: the
#: root ``tau* = 1/2 - sqrt(3)/6`` of ``s''' = 60 - 360 tau + 360 tau^2`` gives
#: ``s''(tau*) = 10 / sqrt(3)``; so a quintic line of length L and duration T has peak
#: acceleration ``10 L / (sqrt(3) T^2)``.
QUINTIC_PEAK_ACCELERATION = 10.0 / math.sqrt(3.0)
#: Draws per random motion before the generator gives up on a robot and its settings.
MAX_DRAWS = 2000
PROFILES = ("bang_bang_line", "quintic_line")
MOTION_KEYS = {"count", "profile", "length", "acceleration", "joint_range_deg",
               "min_singular_value", "workspace_margin", "hold", "scenarios"}
TOP_KEYS = {"name", "description", "seed", "robot", "robots", "motions", "control",
            "plant", "methods"}


@dataclass(frozen=True)
class Motion:
    """One rest-to-rest line to follow, with everything needed to rebuild it anywhere.

    ``q0`` [rad] start configuration; ``start``, ``displacement`` [m]; ``duration``,
    ``hold`` [s]; ``acceleration`` [m/s^2] peak path acceleration; control ``dt`` [s],
    ``kp`` [1/s^2] and ``kd`` [1/s] as (m, m) lists; ``robot`` the robot's table (plain
    data, rebuilt on the worker); ``start_sigma_min`` [m/rad] of J at ``q0``; ``plant``
    what advances the state (``{"kind": ..., "integrator": ...}`` from the study's
    ``[plant]``), ``None`` for the model plant.
    """

    motion_id: str
    source: str  # "random" or "scenario"
    robot_label: str
    robot: dict
    q0: list
    start: list
    displacement: list
    profile: str
    duration: float
    acceleration: float
    hold: float
    dt: float
    kp: list
    kd: list
    start_sigma_min: float
    plant: dict | None = None

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.displacement))

    def trajectory(self) -> Line:
        cls = BangBangLine if self.profile == "bang_bang_line" else QuinticLine
        return cls(start=np.array(self.start), displacement=np.array(self.displacement),
                   duration=self.duration)

    def identity(self) -> dict:
        """What defines the motion's simulation (for the run id; the model plant is
        left out, so the runs of a study without ``[plant]`` keep their ids)."""
        return {k: v for k, v in dataclasses.asdict(self).items()
                if k not in ("motion_id", "source", "robot_label", "start_sigma_min",
                             "acceleration") and not (k == "plant" and v is None)}


@dataclass(frozen=True)
class Run:
    """One (motion, method, parameters) combination; ``params`` has every parameter of
    the method (defaults filled in)."""

    run_id: str
    motion: Motion
    method: str
    params: dict


@dataclass(frozen=True)
class Study:
    name: str
    description: str
    seed: int
    fingerprint: str
    motions: Sequence[Motion]  # a list, or :class:`Motions` drawn on demand
    method_sets: list[tuple[str, dict]]
    definition: dict = field(repr=False)
    source: str = ""

    def runs(self) -> list[Run]:
        """Every combination, motion-major, in a stable order."""
        return [run for _, run in self.indexed_runs()]

    def indexed_runs(self) -> Iterator[tuple[int, Run]]:
        """``(motion index, run)`` of every combination in the order of :meth:`runs`,
        drawn one motion at a time (a large study starts at once)."""
        for index, m in enumerate(self.motions):
            for name, params in self.method_sets:
                yield index, Run(run_id(m, name, params), m, name, params)

    @property
    def run_count(self) -> int:
        """How many runs :meth:`runs` has (without drawing the motions)."""
        return len(self.motions) * len(self.method_sets)

    def param_names(self) -> dict[str, type]:
        """Every parameter name any method of the study has, with its Python type."""
        out: dict[str, type] = {}
        for name, _ in self.method_sets:
            if name == OPTIMUM:
                for key, kind in OPTIMUM_TYPES.items():
                    out.setdefault(key, kind)
                continue
            for f in dataclasses.fields(METHODS[name].Params):
                kind = f.type if isinstance(f.type, type) else {
                    "float": float, "int": int, "bool": bool}.get(str(f.type), str)
                out.setdefault(f.name, kind)
        return out


def canonical_hash(data: Any, length: int = 16) -> str:
    """Hex digest of the canonical JSON of ``data`` (sorted keys; floats by repr)."""
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:length]


def run_id(motion: Motion, method: str, params: dict) -> str:
    return canonical_hash({"motion": motion.identity(), "method": method, "params": params})


# ---------------------------------------------------------------- robots
def build_robot(table: dict, where: str = "robot") -> Any:
    """A robot from a scenario-style ``[robot]`` table (any registered kind)."""
    if not isinstance(table, dict):
        raise StudyError("must be a table", field=where)
    kind = string(table, "kind", where, sorted(ROBOT_KINDS))
    builder, keys = ROBOT_KINDS[kind]
    unknown = set(table) - keys
    if unknown:
        raise StudyError(f"unknown key {sorted(unknown)[0]!r}; allowed: "
                         f"{', '.join(sorted(keys))}", field=f"[{where}]")
    try:
        return builder(table)
    except UserInputError as exc:
        raise StudyError.from_error(exc, field=where) from None


def _robot_tables(data: dict) -> list[dict]:
    if "robot" in data and "robots" in data:
        raise StudyError("give either [robot] or [[robots]], not both", field="robot")
    if "robot" in data:
        return [data["robot"]]
    robots = data.get("robots", [])
    if not isinstance(robots, list) or not all(isinstance(r, dict) for r in robots):
        raise StudyError("must be an array of tables [[robots]]", field="robots")
    return robots


# ---------------------------------------------------------------- value readers
def _range(table: dict, key: str) -> tuple[float, float]:
    """A positive ``[low, high]`` range (or one number: a fixed value) of ``[motions]``."""
    low, high = numbers(table, key, "motions", length=2, scalar_ok=True, positive=True)
    if low > high:
        raise StudyError(f"range [{low}, {high}] has low > high", field=f"motions.{key}")
    return float(low), float(high)


def _joint_ranges(table: dict, robot) -> np.ndarray:
    """(n, 2) start-angle ranges [rad], inside the robot's own joint limits if it has
    them."""
    n = robot.n_joints
    lower = getattr(robot, "joint_lower", None)
    upper = getattr(robot, "joint_upper", None)
    own = None
    if lower is not None and upper is not None:
        own = np.column_stack([np.asarray(lower, float), np.asarray(upper, float)])
    if "joint_range_deg" not in table:
        return own if own is not None else np.tile([-math.pi, math.pi], (n, 1))
    v = table["joint_range_deg"]
    where = "motions.joint_range_deg"
    try:
        a = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise StudyError(f"must be [low, high] or a list of {n} such pairs [deg], got "
                         f"{v!r}", field=where) from None
    if a.shape == (2,):
        a = np.tile(a, (n, 1))
    if a.shape != (n, 2) or not np.all(np.isfinite(a)) or np.any(a[:, 0] >= a[:, 1]):
        raise StudyError(f"must be [low, high] (low < high) or a list of {n} such pairs "
                         f"[deg], got {v!r}", field=where)
    a = np.deg2rad(a)
    if own is not None:
        a = np.column_stack([np.maximum(a[:, 0], own[:, 0]), np.minimum(a[:, 1], own[:, 1])])
        if np.any(a[:, 0] >= a[:, 1]):
            raise StudyError("the range leaves no room inside the robot's joint limits",
                             field=where)
    return a


def _reachability_check(robot, margin: float):
    check = getattr(robot, "check_reachable", None)
    if check is None:
        return None
    if "margin" in inspect.signature(check).parameters:
        return lambda points: check(points, margin=max(margin, 1e-6))
    return check


# ---------------------------------------------------------------- motion generator
def random_motions(robot: Any, robot_table: dict, label: str, robot_index: int,
                   settings: dict, control: dict, seed: int) -> list[Motion]:
    """``settings["count"]`` random rest-to-rest lines for ``robot`` (see
    :func:`random_motion`)."""
    return [random_motion(robot, robot_table, label, robot_index, settings, control, seed,
                          index) for index in range(settings["count"])]


def random_motion(robot: Any, robot_table: dict, label: str, robot_index: int,
                  settings: dict, control: dict, seed: int, index: int) -> Motion:
    """Random rest-to-rest line number ``index`` for ``robot``, from its own generator
    ``default_rng([seed, robot_index, index])`` (so it does not depend on the others).

    Each start configuration is uniform in the joint ranges and kept only if the
    smallest singular value of J there is at least ``min_singular_value``; the direction
    is uniform on the unit sphere of the task space, the length and the peak path
    acceleration uniform in their ranges; a line is kept only if every point of it is
    inside the workspace (the robot's ``check_reachable``, when it has one) and its
    duration is at least ten control steps.
    """
    ranges = settings["joint_ranges"]
    check = _reachability_check(robot, settings["workspace_margin"])
    n = robot.n_joints
    dt = control["dt"]
    rng = np.random.default_rng([seed, robot_index, index])
    for _ in range(MAX_DRAWS):
        q0 = rng.uniform(ranges[:, 0], ranges[:, 1])
        snap = robot.snapshot(q0, np.zeros(n))
        sigma_min = float(np.linalg.svd(snap.J, compute_uv=False).min())
        direction = rng.standard_normal(snap.x.size)
        length = rng.uniform(*settings["length"])
        acceleration = rng.uniform(*settings["acceleration"])
        if sigma_min < settings["min_singular_value"]:
            continue
        direction /= np.linalg.norm(direction)
        displacement = length * direction
        start = np.asarray(robot.task_value(q0), float)
        if settings["profile"] == "bang_bang_line":
            duration = 2.0 * math.sqrt(length / acceleration)  # a = 4 L / T^2
        else:
            duration = math.sqrt(QUINTIC_PEAK_ACCELERATION * length / acceleration)
        if duration < 10 * dt:
            continue
        line = Line(start=start, displacement=displacement, duration=duration)
        if check is not None:
            try:
                check(line.path_points())
            except UserInputError:
                continue
        break
    else:
        raise StudyError(
            f"no valid random motion for robot {label!r} after {MAX_DRAWS} draws; widen "
            "motions.joint_range_deg, or lower motions.length, "
            "motions.min_singular_value or motions.workspace_margin", field="motions")
    return Motion(
        motion_id=f"{label}#{index:05d}", source="random", robot_label=label,
        robot=robot_table, q0=q0.tolist(), start=start.tolist(),
        displacement=displacement.tolist(), profile=settings["profile"],
        duration=duration, acceleration=acceleration, hold=settings["hold"], dt=dt,
        kp=control["kp"], kd=control["kd"], start_sigma_min=sigma_min)


class Motions(Sequence[Motion]):
    """The motions of a study, drawn when they are read (a study of 10^10 motions
    loads at once): groups of ``(count, draw)`` where ``draw(i)`` gives motion ``i`` of
    the group, in order. Indexing and slicing draw only what they return."""

    def __init__(self, groups: list[tuple[int, Callable[[int], Motion]]]) -> None:
        self._groups = [(count, draw) for count, draw in groups if count]
        self._length = sum(count for count, _ in self._groups)

    def __len__(self) -> int:
        return self._length

    def __iter__(self) -> Iterator[Motion]:
        for count, draw in self._groups:
            for i in range(count):
                yield draw(i)

    @overload
    def __getitem__(self, index: int) -> Motion: ...

    @overload
    def __getitem__(self, index: slice) -> list[Motion]: ...

    def __getitem__(self, index: int | slice) -> Motion | list[Motion]:
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(self._length))]
        if index < 0:
            index += self._length
        if not 0 <= index < self._length:
            raise IndexError("motion index out of range")
        for count, draw in self._groups:
            if index < count:
                return draw(index)
            index -= count
        raise IndexError("motion index out of range")  # pragma: no cover

    def __repr__(self) -> str:
        return f"Motions({self._length} motions)"


def scenario_motion(name: str) -> Motion:
    """A scenario (shipped name or TOML path) as a motion, with its own control."""
    scenario = load_scenario(name)
    traj = scenario.trajectory
    robot = scenario.robot
    if not isinstance(traj, Line):
        raise StudyError(f"scenario {scenario.name!r} follows a {type(traj).__name__} (a pose "
                         "task); a study's motions are straight position lines",
                         field="motions.scenarios")
    profile = "bang_bang_line" if isinstance(traj, BangBangLine) else "quintic_line"
    L = float(np.linalg.norm(traj.displacement))
    peak = (4.0 if profile == "bang_bang_line" else QUINTIC_PEAK_ACCELERATION)
    snap = robot.snapshot(robot.q0, np.zeros(robot.n_joints))
    return Motion(
        motion_id=f"scenario:{scenario.name}", source="scenario",
        robot_label=str(getattr(robot, "name", type(robot).__name__)),
        robot=scenario.data["robot"], q0=np.asarray(robot.q0, float).tolist(),
        start=traj.start.tolist(), displacement=traj.displacement.tolist(),
        profile=profile, duration=float(traj.duration),
        acceleration=peak * L / traj.duration**2, hold=float(scenario.hold),
        dt=float(scenario.dt), kp=scenario.kp.tolist(), kd=scenario.kd.tolist(),
        start_sigma_min=float(np.linalg.svd(snap.J, compute_uv=False).min()),
        plant=plant_table(scenario.plant, scenario.plant_options))


# ---------------------------------------------------------------- methods
def method_sets(entries: Any) -> list[tuple[str, dict]]:
    """Every (method, full parameters) of the ``[[methods]]`` grids, validated."""
    if not isinstance(entries, list) or not entries:
        raise StudyError("missing; need at least one [[methods]] table with a name",
                         field="methods")
    out: list[tuple[str, dict]] = []
    seen: set[str] = set()
    for i, entry in enumerate(entries):
        where = f"methods[{i}]"
        if isinstance(entry, str):
            entry = {"name": entry}
        if not isinstance(entry, dict) or not isinstance(entry.get("name"), str):
            raise StudyError(f"need a table with a method name; allowed names: "
                             f"{', '.join(METHODS)}", field=where)
        name = entry["name"].lower()
        if name == OPTIMUM:
            out += _optimum_entry(entry, where, seen)
            continue
        if name not in METHODS:
            raise StudyError(f"unknown method {entry['name']!r}; allowed: "
                             f"{', '.join(METHODS)}, {OPTIMUM}", field=f"{where}.name")
        grid = {}
        for key, value in entry.items():
            if key == "name":
                continue
            values = value if isinstance(value, list) else [value]
            if not values:
                raise StudyError("empty grid; give at least one value",
                                 field=f"{where}.{key}")
            grid[key] = values
        for combo in itertools.product(*grid.values()):
            try:
                method = make_method(name, **dict(zip(grid, combo)))
            except UserInputError as exc:
                raise StudyError(str(exc), field=where) from None
            params = method.describe_params()
            key = canonical_hash([name, params])
            if key in seen:
                raise StudyError(f"method {name!r} with {params} appears twice", field=where)
            seen.add(key)
            out.append((name, params))
    return out


def _optimum_entry(entry: dict, where: str, seen: set[str]) -> list[tuple[str, dict]]:
    """The option sets of an ``optimal`` entry (see :mod:`torquemin.sweeps.optimum`)."""
    try:
        check_casadi(f"{where}.name")
        sets = optimum_sets(entry, where)
    except UserInputError as exc:
        raise _as_study_error(exc) from None
    out = []
    for params in sets:
        key = canonical_hash([OPTIMUM, params])
        if key in seen:
            raise StudyError(f"method {OPTIMUM!r} with {params} appears twice", field=where)
        seen.add(key)
        out.append((OPTIMUM, params))
    return out


def _check_optimum_robots(methods: list[tuple[str, dict]], entries: list,
                          motions: list[Motion]) -> None:
    """Refuse an ``optimal`` entry when a robot of the study's motions is one the optimum
    does not support."""
    if not any(name == OPTIMUM for name, _ in methods):
        return
    index = next(i for i, e in enumerate(entries)
                 if (e if isinstance(e, str) else e.get("name", "")).lower() == OPTIMUM)
    checked: set[str] = set()
    for motion in motions:
        key = canonical_hash(motion.robot)
        if key in checked:
            continue
        checked.add(key)
        try:
            check_optimum_robot(build_robot(motion.robot), f"methods[{index}].name")
        except UserInputError as exc:
            raise _as_study_error(exc, f" (motion {motion.motion_id})") from None


def _as_study_error(exc: UserInputError, suffix: str = "") -> StudyError:
    """``exc`` as a :class:`StudyError` naming the same field."""
    message = str(exc)
    if exc.field and message.startswith(f"{exc.field}: "):
        message = message[len(exc.field) + 2:]
    return StudyError(message + suffix, field=exc.field)


# ---------------------------------------------------------------- the study
def _same_robot(a: dict, b: dict) -> bool:
    """Two robot tables that differ at most in their name and home configuration."""
    def strip(table):
        return {k: v for k, v in table.items() if k not in ("name", "q0_deg")}
    return strip(a) == strip(b)


def _control(data: dict, m: int) -> dict:
    table = section(data, "control", {"dt", "kp", "kd"}, required=False)
    try:
        return {"dt": _control_dt(data),
                "kp": gains(dict({"kp": 10.0}, **table), "kp", m).tolist(),
                "kd": gains(dict({"kd": 1.0}, **table), "kd", m).tolist()}
    except ScenarioError as exc:
        raise StudyError.from_error(exc) from None


def _control_dt(data: dict) -> float:
    """The random motions' control step [s] (``[control] dt``, default 0.001)."""
    table = section(data, "control", {"dt", "kp", "kd"}, required=False)
    return number(table, "dt", "control", default=0.001, positive=True)


def plant_table(kind: str, options: dict) -> dict | None:
    """A motion's ``plant``: ``None`` for the model plant, else ``{"kind": ..., **options}``
    with the plant's default integrator filled in (so that leaving it out and writing
    the default give the same runs)."""
    if kind == "model" and not options:
        return None
    integrators = PLANTS[kind].integrators
    if integrators:
        options = {"integrator": integrators[0], **options}
    return {"kind": kind, **options}


def motion_plant(plant: dict, robot: Any, dt: float, field: str = "plant") -> Any:
    """The :class:`~torquemin.plants.Plant` of a motion's ``plant`` table for ``robot``
    at step ``dt`` [s]."""
    return make_plant(plant["kind"], robot, dt, field=field,
                      integrator=plant.get("integrator"))


def _check_plant(plant: dict, robots: list[tuple[Any, float]]) -> None:
    """Build the study's plant for each of its robots ``(robot, dt)`` once, so that a
    plant the robot cannot have (or a missing extra) is refused when the study loads,
    not in every run."""
    for robot, dt in robots:
        try:
            motion_plant(plant, robot, dt)
        except UserInputError as exc:
            raise StudyError.from_error(exc, field="plant") from None


def _plant_label(plant: dict | None) -> str:
    if plant is None:
        return "the model plant"
    return " ".join(f"{k} = {v!r}" for k, v in plant.items())


def _on_plant(draw: Callable[[int], Motion], plant: dict) -> Callable[[int], Motion]:
    """``draw`` with the study's ``plant`` on each motion it gives."""
    def on_plant(index: int) -> Motion:
        return dataclasses.replace(draw(index), plant=plant)

    return on_plant


def study_from_dict(data: dict, name: str, source: str = "") -> Study:
    """Validate a parsed study file and draw its motions."""
    try:
        return _study_from_dict(data, name, source)
    except StudyError:
        raise
    except ScenarioError as exc:  # from the shared field readers
        raise StudyError.from_error(exc) from None


def _study_from_dict(data: dict, name: str, source: str) -> Study:
    if not isinstance(data, dict):
        raise StudyError(f"must be a table of sections, got {type(data).__name__}",
                         field="study")
    study_name = check_file_name(data.get("name", name), "name", StudyError)
    unknown = set(data) - TOP_KEYS
    if unknown:
        raise StudyError(f"unknown section or key {sorted(unknown)[0]!r}; allowed: "
                         f"{', '.join(sorted(TOP_KEYS))}", field="study")
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise StudyError(f"must be an integer >= 0, got {seed!r}", field="seed")
    try:
        motions_table = section(data, "motions", MOTION_KEYS)
    except ScenarioError as exc:
        raise StudyError.from_error(exc) from None
    count = motions_table.get("count", 0)
    if isinstance(count, bool) or not isinstance(count, int) or count < 0:
        raise StudyError(f"must be an integer >= 0, got {count!r}", field="motions.count")
    scenario_names = motions_table.get("scenarios", [])
    if not isinstance(scenario_names, list) or not all(isinstance(s, str)
                                                       for s in scenario_names):
        raise StudyError("must be a list of scenario names or paths",
                         field="motions.scenarios")
    methods = method_sets(data.get("methods"))

    groups: list[tuple[int, Callable[[int], Motion]]] = []
    robot_tables = _robot_tables(data)
    if count and not robot_tables:
        raise StudyError("random motions need a robot; add a [robot] table",
                         field="robot")
    robot_labels: dict[str, dict] = {}
    built: list[Any] = []  # the robots, built once (the plant check uses them too)
    material: list[dict] = []  # what the fingerprint covers, normalised
    for index, table in enumerate(robot_tables):
        where = "robot" if "robot" in data else f"robots[{index}]"
        robot = build_robot(table, where)
        built.append(robot)
        label = str(getattr(robot, "name", f"robot {index}"))
        if label in robot_labels:
            raise StudyError(f"two robots are called {label!r}; give each a distinct name",
                             field=f"{where}.name")
        robot_labels[label] = table
        if not count:
            material.append({"robot": table})
            continue
        control = _control(data, robot.task_dim)
        length = _range(motions_table, "length")
        acceleration = _range(motions_table, "acceleration")
        settings = {
            "count": count,
            "profile": string(motions_table, "profile", "motions", list(PROFILES),
                              default="bang_bang_line"),
            "length": length, "acceleration": acceleration,
            "joint_ranges": _joint_ranges(motions_table, robot),
            "min_singular_value": number(motions_table, "min_singular_value", "motions",
                                         default=0.1, nonnegative=True),
            "workspace_margin": number(motions_table, "workspace_margin", "motions",
                                       default=0.0, nonnegative=True),
            "hold": number(motions_table, "hold", "motions", default=0.0, nonnegative=True),
        }
        draw = functools.partial(random_motion, robot, table, label, index, settings,
                                 control, seed)
        draw(0)  # the first now, so a generator that cannot draw is refused on load
        groups.append((count, draw))
        material.append({"robot": table, "control": control, "generator": {
            k: (v.tolist() if isinstance(v, np.ndarray) else v)
            for k, v in settings.items() if k != "count"}})
    scenario_motions: list[Motion] = []
    for scenario in scenario_names:
        try:
            motion = scenario_motion(scenario)
        except UserInputError as exc:
            raise StudyError.from_error(exc, field="motions.scenarios") from None
        # A scenario on the same robot as the study's is labelled with the study's name.
        for label, table in robot_labels.items():
            if _same_robot(table, motion.robot):
                motion = dataclasses.replace(motion, robot_label=label)
                break
        scenario_motions.append(motion)
    groups.append((len(scenario_motions), scenario_motions.__getitem__))
    plant = plant_table(*plant_of(data))
    for motion in scenario_motions:  # one plant for every motion of a study
        if motion.plant is not None and motion.plant != plant:
            raise StudyError(
                f"scenario {motion.motion_id.removeprefix('scenario:')!r} runs on its own "
                f"[plant] ({_plant_label(motion.plant)}), the study on "
                f"{_plant_label(plant)}: a study runs every motion on one plant; set the "
                "study's [plant] (or --plant) to the scenario's", field="motions.scenarios")
    if plant is not None:  # every motion, random and scenario ones, on the study's plant
        _check_plant(plant, [(robot, _control_dt(data)) for robot in built]
                     + [(build_robot(m.robot), m.dt) for m in scenario_motions])
        groups = [(count, _on_plant(draw, plant)) for count, draw in groups]
    motions = Motions(groups)
    if not len(motions):
        raise StudyError("the study has no motions; set motions.count > 0 with a [robot], "
                         "or list motions.scenarios", field="motions")
    ids = [m.motion_id for m in scenario_motions]  # random ones are label#index: distinct
    if len(set(ids)) != len(ids):
        raise StudyError("a scenario is listed twice", field="motions.scenarios")
    _check_optimum_robots(methods, data["methods"], motions)

    # The fingerprint covers what a run means (each robot with its generator settings
    # and control, and the seed), not the study's extent (the count, the method grids,
    # the scenario list): a larger count or grid continues the same study, anything else
    # is a different one.
    # (The plant, where the study sets one, too: a folder never mixes plants.)
    fingerprint = canonical_hash({"seed": seed, "robots": material} if plant is None
                                 else {"seed": seed, "robots": material, "plant": plant})
    return Study(name=study_name, description=str(data.get("description", "")),
                 seed=seed, fingerprint=fingerprint, motions=motions, method_sets=methods,
                 definition=data, source=source)


def load_study(path: str | os.PathLike, plant: str | None = None) -> Study:
    """Read and validate a study TOML file; ``plant`` (``"model"``, ``"mujoco"``)
    replaces its ``[plant]`` kind (the table's integrator kept where the kind is the
    same), as ``torquemin sweep --plant`` does."""
    file = Path(path)
    data = read_toml(file, StudyError, "study")
    if plant is not None:
        kind = ALIASES.get(plant, plant)
        if kind not in PLANTS:
            raise StudyError(f"got {plant!r}; allowed: {', '.join([*PLANTS, *ALIASES])}",
                             field="--plant")
        try:
            own, options = plant_of(data)  # the file's own table is checked all the same
        except ScenarioError as exc:
            raise StudyError.from_error(exc) from None
        data["plant"] = dict(options, kind=kind) if own == kind else {"kind": kind}
    return study_from_dict(data, name=file.stem, source=str(file))
