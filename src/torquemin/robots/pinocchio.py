"""Any URDF robot through Pinocchio (the ``pin`` package, extra ``torquemin[pinocchio]``).

A :class:`PinocchioRobot` implements the same :class:`~torquemin.robots.base.Robot`
interface as the analytic planar arm, so every method runs on it unchanged. At a state
``(q, qd)`` it returns (SI units, radians)::

    M = crba(q) (symmetrised)                 joint-space inertia [kg m^2]
    S = computeCoriolisMatrix(q, qd)          Christoffel factorisation, c = S qd
    g = computeGeneralizedGravity(q)          gravity torque [N m]
    x = f(q), J                               task value and Jacobian of the chosen frame
    h = Jdot qd                               the frame's *classical* acceleration at
                                              qdd = 0 (not the spatial one)

Frame quantities are taken in ``LOCAL_WORLD_ALIGNED``: the frame's origin and its
velocity in world axes. Task kinds (:data:`TASKS`):

- ``planar`` (m = 2): the world x and y of the frame's origin [m];
- ``position`` (m = 3): the frame's origin in the world [m];
- ``pose`` (m = 6): origin [m] and orientation. The task value ``x`` is then 12 numbers,
  the origin and the rotation matrix row by row; the error is
  ``(p_d - p, log3(R_d R^T))`` [m, rad], the orientation error on SO(3) in world axes,
  which matches the angular rows of the ``LOCAL_WORLD_ALIGNED`` Jacobian.

Robots come from a URDF file (:func:`load_urdf`), by name from the URDFs that the
``example-robot-data`` package installs (:func:`installed_robot`, :data:`INSTALLED`),
or from a :class:`~torquemin.robots.planar.PlanarArm` (:func:`from_planar_arm`, the
same arm as a generated URDF). Joints that the controller must not move (gripper
fingers) are locked at zero through Pinocchio's reduced model; fixed joints are merged
by the URDF parser. Continuous joints are read as revolute joints without position
limits, so that ``q`` has one coordinate per joint.
"""

from __future__ import annotations

import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from torquemin import kernels
from torquemin._optional import require
from torquemin.core.model import Snapshot, check_redundant, joint_limits
from torquemin.core.trajectories import ConstantOrientationLine
from torquemin.errors import UserInputError

if TYPE_CHECKING:
    from torquemin.core.trajectories import Line
    from torquemin.robots.planar import PlanarArm

#: Task kinds and their dimension m.
TASKS = {"planar": 2, "position": 3, "pose": 6}

#: Default gravity for URDF robots: -z, the URDF convention [m/s^2].
DEFAULT_GRAVITY = (0.0, 0.0, -9.81)

#: Names of joints locked by default when a URDF is loaded by path (case-insensitive
#: substrings): gripper fingers are not part of the arm's redundancy.
GRIPPER_WORDS = ("finger", "gripper")

#: Position limits written for continuous joints [rad]; read back as no limit (inf).
CONTINUOUS_RANGE = 1e4


class LimitWarning(UserWarning):
    """A URDF joint without a velocity limit (treated as unlimited)."""

PIN_EXTRA = "pip install torquemin[pinocchio]"


def import_pinocchio() -> ModuleType:
    """The ``pinocchio`` module, or a :class:`UserInputError` that names the extra."""
    return require("pinocchio", "a URDF robot", "pinocchio", field="robot.kind")


# ---------------------------------------------------------------- installed robots
@dataclass(frozen=True)
class InstalledRobot:
    """A robot shipped by ``example-robot-data`` and torquemin's defaults for it."""

    urdf: str  # path below the package's ``robots`` folder
    frame: str  # default end-effector frame
    q0_deg: tuple[float, ...]  # default start configuration [deg], away from singularities
    locked_joints: tuple[str, ...] = ()
    description: str = ""


#: Robots known by name: ``robot = "panda"`` in a scenario.
INSTALLED: dict[str, InstalledRobot] = {
    "panda": InstalledRobot("panda_description/urdf/panda.urdf", "panda_hand_tcp",
                            (0.0, -45.0, 0.0, -135.0, 0.0, 90.0, 45.0),
                            ("panda_finger_joint1", "panda_finger_joint2"),
                            "Franka Emika Panda, 7 joints"),
    "ur3": InstalledRobot("ur_description/urdf/ur3_robot.urdf", "tool0",
                          (0.0, -60.0, 90.0, -120.0, -90.0, 0.0), (), "Universal Robots UR3"),
    "ur5": InstalledRobot("ur_description/urdf/ur5_robot.urdf", "tool0",
                          (0.0, -60.0, 90.0, -120.0, -90.0, 0.0), (), "Universal Robots UR5"),
    "ur10": InstalledRobot("ur_description/urdf/ur10_robot.urdf", "tool0",
                           (0.0, -60.0, 90.0, -120.0, -90.0, 0.0), (), "Universal Robots UR10"),
    "kinova": InstalledRobot("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector",
                             (0.0, 180.0, 90.0, 0.0, 60.0, 0.0), (),
                             "Kinova Jaco j2s6s200, 6 joints"),
    "xarm7": InstalledRobot("xarm_description/urdf/xarm7.urdf", "link_eef",
                            (0.0, -30.0, 0.0, 60.0, 0.0, 90.0, 0.0), (), "UFactory xArm 7"),
    "z1": InstalledRobot("z1_description/urdf/z1.urdf", "gripperStator",
                         (0.0, 60.0, -60.0, 0.0, 0.0, 0.0), ("jointGripper",), "Unitree Z1"),
}


def robots_folder() -> Path:
    """The ``robots`` folder that ``example-robot-data`` installs (under its share
    folder; the package has no Python loader)."""
    from importlib import metadata

    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        raise UserInputError("robots by name need the example-robot-data package, which is "
                             f"not installed; install it with `{PIN_EXTRA}`, or give a URDF "
                             "path with `urdf = ...`", field="robot.robot") from None
    marker = "share/example-robot-data/robots/"
    for file in dist.files or ():
        text = str(file).replace("\\", "/")
        if marker in text:
            full = Path(str(dist.locate_file(file)))
            depth = text[text.index(marker) + len(marker):].count("/") + 1
            return full.parents[depth - 1]
    raise UserInputError("the example-robot-data package has no robots folder; reinstall "
                         f"it with `{PIN_EXTRA}`", field="robot.robot")


def installed_urdf(name: str) -> Path:
    """The URDF file of the robot called ``name`` in :data:`INSTALLED`."""
    key = name.lower()
    if key not in INSTALLED:
        raise UserInputError(f"unknown robot {name!r}; allowed: {', '.join(INSTALLED)}, or a "
                             "URDF path with `urdf = ...`", field="robot.robot")
    path = robots_folder() / INSTALLED[key].urdf
    if not path.is_file():
        raise UserInputError(f"robot {name!r} is not installed ({path} is missing); install "
                             f"example-robot-data with `{PIN_EXTRA}`", field="robot.robot")
    return path


# ---------------------------------------------------------------- URDF text
def prepare_urdf(text: str, source: str = "URDF") -> str:
    """The URDF without geometry (``visual`` and ``collision``, whose mesh paths need not
    resolve) and with continuous joints as revolute ones, so that every joint has one
    coordinate. Raises :class:`UserInputError` if ``text`` is not a URDF."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise UserInputError(f"{source} does not parse as XML ({exc}); give a valid URDF file",
                             field="robot.urdf") from None
    if root.tag != "robot":
        raise UserInputError(f"{source} is not a URDF (its root element is <{root.tag}>, "
                             "need <robot>)", field="robot.urdf")
    for parent in root.iter():
        for child in list(parent):
            if child.tag in ("visual", "collision"):
                parent.remove(child)
    for joint in root.iter("joint"):
        if joint.get("type") == "continuous":
            joint.set("type", "revolute")
            limit = joint.find("limit")
            if limit is None:
                limit = ET.SubElement(joint, "limit", effort="0", velocity="0")
            limit.set("lower", f"{-CONTINUOUS_RANGE:g}")
            limit.set("upper", f"{CONTINUOUS_RANGE:g}")
    return ET.tostring(root, encoding="unicode")


def _fmt(values: Sequence[float]) -> str:
    return " ".join(repr(float(v)) for v in values)


def planar_arm_urdf(arm: PlanarArm) -> str:
    """A URDF of a :class:`~torquemin.robots.planar.PlanarArm`: revolute joints about z,
    link ``i`` along its x axis, centre of mass at ``link_com[i]`` with the inertia
    ``link_inertia[i]`` about z; the end effector is the frame ``end_effector`` at the
    tip of the last link."""
    parts = ['<robot name="planar_arm">', '<link name="base"/>']
    parent, offset = "base", 0.0
    for i, (length, mass, com, inertia) in enumerate(zip(
            arm.link_lengths, arm.link_masses, arm.link_com, arm.link_inertia)):
        link = f"link{i + 1}"
        parts.append(
            f'<link name="{link}"><inertial><origin xyz="{_fmt([com, 0, 0])}" rpy="0 0 0"/>'
            f'<mass value="{float(mass)!r}"/>'
            f'<inertia ixx="0" ixy="0" ixz="0" iyy="{float(inertia)!r}" iyz="0" '
            f'izz="{float(inertia)!r}"/></inertial></link>')
        parts.append(
            f'<joint name="joint{i + 1}" type="revolute"><parent link="{parent}"/>'
            f'<child link="{link}"/><origin xyz="{_fmt([offset, 0, 0])}" rpy="0 0 0"/>'
            f'<axis xyz="0 0 1"/><limit effort="{float(arm.torque_limits[i])!r}" '
            f'lower="{-CONTINUOUS_RANGE:g}" upper="{CONTINUOUS_RANGE:g}" velocity="0"/></joint>')
        parent, offset = link, float(length)
    parts.append('<link name="end_effector"/>')
    parts.append(f'<joint name="end_effector_joint" type="fixed"><parent link="{parent}"/>'
                 f'<child link="end_effector"/><origin xyz="{_fmt([offset, 0, 0])}" '
                 'rpy="0 0 0"/></joint>')
    parts.append("</robot>")
    return "\n".join(parts)


# ---------------------------------------------------------------- the robot
class PinocchioRobot:
    """A URDF robot whose task is a frame's planar position, position or pose.

    Parameters
    ----------
    urdf_xml : the URDF text (geometry is ignored).
    frame : end-effector frame name; default: the last link of the chain.
    task : ``"planar"`` (m = 2), ``"position"`` (m = 3) or ``"pose"`` (m = 6).
    gravity : (3,) gravity acceleration in world axes [m/s^2].
    torque_limits : (n,) symmetric limits [N m]; default: the URDF's effort limits.
    q0 : (n,) start configuration [rad]; default: zero.
    locked_joints : names of joints held at zero (removed by a reduced model);
        default: joints whose name contains "finger" or "gripper".
    position_limits : (n, 2) ``[[lower, upper], ...]`` [rad]; default: the URDF's
        ``lower``/``upper`` (continuous joints: none, ``-inf, inf``).
    velocity_limits : (n,) [rad/s]; default: the URDF's ``velocity``; a joint whose URDF
        gives none (0 or missing) is unlimited (inf) and a warning says so once.
    name : a label for tables and plots.
    source : where the URDF came from (a path or a robot name), for messages.
    urdf_path : the URDF file, when there is one (its meshes are drawn by the 3-D page,
        :mod:`torquemin.viz.page3d`); ``None`` for URDF text from elsewhere.

    Examples
    --------
    >>> robot = installed_robot("panda")          # doctest: +SKIP
    >>> robot.snapshot(robot.q0, 0 * robot.q0).x  # doctest: +SKIP
    array([ 0.3069, -0.    ,  0.4869])
    """

    def __init__(self, urdf_xml: str, *, frame: str | None = None, task: str = "position",
                 gravity: Sequence[float] = DEFAULT_GRAVITY,
                 torque_limits: Sequence[float] | None = None,
                 q0: Sequence[float] | None = None,
                 locked_joints: Sequence[str] | None = None,
                 name: str = "urdf robot", source: str = "URDF",
                 position_limits: Sequence[Sequence[float]] | None = None,
                 velocity_limits: Sequence[float] | None = None,
                 urdf_path: str | Path | None = None) -> None:
        pin = import_pinocchio()
        self._args = dict(urdf_xml=urdf_xml, frame=frame, task=task, gravity=gravity,
                          torque_limits=torque_limits, q0=q0, locked_joints=locked_joints,
                          name=name, source=source, position_limits=position_limits,
                          velocity_limits=velocity_limits, urdf_path=urdf_path)
        self.urdf_path = None if urdf_path is None else Path(urdf_path)
        if task not in TASKS:
            raise UserInputError(f"got {task!r}; allowed: {', '.join(TASKS)}", field="robot.task")
        self.task = task
        self.name = name
        self.source = source
        self.urdf_xml = prepare_urdf(urdf_xml, source)
        try:
            full = pin.buildModelFromXML(self.urdf_xml)
        except (RuntimeError, ValueError) as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise UserInputError(f"{source} is not a valid URDF ({first})",
                                 field="robot.urdf") from None
        movable = [full.names[i] for i in range(1, full.njoints)]
        if any(full.joints[i].nq != 1 or full.joints[i].nv != 1 for i in range(1, full.njoints)):
            raise UserInputError(f"{source} has joints with more than one coordinate; "
                                 "only revolute and prismatic joints are supported",
                                 field="robot.urdf")
        if locked_joints is None:
            locked_joints = [j for j in movable if any(w in j.lower() for w in GRIPPER_WORDS)]
        unknown = [j for j in locked_joints if j not in movable]
        if unknown:
            raise UserInputError(f"no joint {unknown[0]!r} in {source}; its joints: "
                                 f"{', '.join(movable)}", field="robot.locked_joints")
        self.locked_joints = tuple(locked_joints)
        if self.locked_joints:
            ids = [full.getJointId(j) for j in self.locked_joints]
            model = pin.buildReducedModel(full, ids, pin.neutral(full))
        else:
            model = full
        self.joint_names = tuple(model.names[i] for i in range(1, model.njoints))
        n = model.nv
        if n == 0:
            raise UserInputError(f"{source} has no movable joint left", field="robot.urdf")
        check_redundant(n, TASKS[task])

        g = np.array(gravity, dtype=float).reshape(-1)
        if g.size != 3 or not np.all(np.isfinite(g)):
            raise UserInputError("must be a 3-vector in world axes [m/s^2]",
                                 field="robot.gravity")
        model.gravity = pin.Motion(g, np.zeros(3))
        self.gravity = g

        if torque_limits is None:
            limits = np.array(model.effortLimit, dtype=float)
            missing = [self.joint_names[i] for i in np.flatnonzero(~(limits > 0))]
            if missing:
                raise UserInputError(f"{source} gives no effort limit for joint {missing[0]!r}; "
                                     f"set torque_limits (one per joint: "
                                     f"{', '.join(self.joint_names)}) [N m]",
                                     field="robot.torque_limits")
        else:
            limits = np.array(torque_limits, dtype=float).reshape(-1)
            if limits.size != n:
                raise UserInputError(f"has {limits.size} entries, need one per joint ({n}: "
                                     f"{', '.join(self.joint_names)})", field="robot.torque_limits")
            if not np.all(np.isfinite(limits)) or np.any(limits <= 0):
                raise UserInputError("torque limits must be finite and > 0 [N m]",
                                     field="robot.torque_limits")
        self.torque_limits = limits
        self.torque_upper, self.torque_lower = limits, -limits  # [N m]

        start = np.zeros(n) if q0 is None else np.array(q0, dtype=float).reshape(-1)
        if start.size != n or not np.all(np.isfinite(start)):
            raise UserInputError(f"has {start.size} entries, need one per joint ({n}: "
                                 f"{', '.join(self.joint_names)})", field="robot.q0_deg")
        self.q0 = start
        self.position_lower, self.position_upper, self.velocity_limits = self._joint_limits(
            model, position_limits, velocity_limits)

        frames = [f.name for f in model.frames][1:]
        if frame is None:
            frame = self._default_frame(model, pin)
        matches = [i for i, f in enumerate(model.frames) if f.name == frame]
        if not matches:
            raise UserInputError(f"no frame {frame!r} in {source}; available: "
                                 f"{', '.join(dict.fromkeys(frames))}", field="robot.frame")
        # a link and a joint may share a name: prefer the link's frame
        preference = {pin.FrameType.BODY: 0, pin.FrameType.FIXED_JOINT: 1}
        self.frame = frame
        self._frame_id = min(matches, key=lambda i: preference.get(model.frames[i].type, 2))
        self._model = model
        self._data = model.createData()
        self._pin = pin
        self._zeros = np.zeros(n)
        self._below_diagonal = np.tril(np.ones((n, n), dtype=bool), -1)  # a mask
        self._unit_velocities = [row.copy() for row in np.eye(n)]
        self._views = _DataViews(self._data, self._frame_id, n, TASKS[task])
        self._second_views: _DataViews | None = None  # model_views(..., second=True)
        for a in (self.gravity, self.torque_limits, self.torque_lower, self.q0,
                  self.position_lower, self.position_upper, self.velocity_limits):
            a.setflags(write=False)

    def _joint_limits(self, model: Any, position_limits: ArrayLike | None,
                      velocity_limits: ArrayLike | None,
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The validated joint limits (:func:`~torquemin.core.model.joint_limits`):
        the overrides, else the URDF's (module docstring)."""
        names = self.joint_names
        if position_limits is None:
            lower = np.array(model.lowerPositionLimit, dtype=float)
            upper = np.array(model.upperPositionLimit, dtype=float)
            continuous = (lower <= -CONTINUOUS_RANGE) & (upper >= CONTINUOUS_RANGE)
            lower[continuous], upper[continuous] = -np.inf, np.inf
            position_limits = np.column_stack([lower, upper])
        if velocity_limits is None:
            velocity_limits = np.array(model.velocityLimit, dtype=float)
            missing = ~(velocity_limits > 0) | ~np.isfinite(velocity_limits)
            if np.any(missing):
                joints = ", ".join(names[i] for i in np.flatnonzero(missing))
                warnings.warn(f"{self.source} gives no velocity limit for joint(s) {joints}; "
                              "treating them as unlimited in velocity (set "
                              "robot.velocity_limits to bound them)", LimitWarning,
                              stacklevel=3)
                velocity_limits = np.where(missing, np.inf, velocity_limits)
        return joint_limits(int(model.nv), position_limits, velocity_limits, self.q0,
                            names=names)

    @staticmethod
    def _default_frame(model: Any, pin: ModuleType) -> str:
        """The last link frame attached to the last joint of the chain."""
        last = model.njoints - 1
        bodies = [f.name for f in model.frames
                  if f.parentJoint == last and f.type == pin.FrameType.BODY]
        return bodies[-1] if bodies else model.frames[-1].name

    def __reduce__(self) -> tuple[Callable[[dict[str, Any]], PinocchioRobot],
                                  tuple[dict[str, Any]]]:
        # rebuild from the constructor's arguments (for workers)
        return (_rebuild, (self._args,))

    def __repr__(self) -> str:
        return (f"PinocchioRobot({self.name!r}, {self.n_joints} joints, frame={self.frame!r}, "
                f"task={self.task!r})")

    # ------------------------------------------------------------------ interface
    @property
    def n_joints(self) -> int:
        return self._model.nv

    @property
    def task_dim(self) -> int:
        return TASKS[self.task]

    @property
    def joint_lower(self) -> np.ndarray:
        """Where a study draws start angles from, at least [rad]: the position limits,
        ``-pi`` where a joint has none (read by :mod:`torquemin.sweeps.study`)."""
        return np.where(np.isfinite(self.position_lower), self.position_lower, -np.pi)

    @property
    def joint_upper(self) -> np.ndarray:
        """Where a study draws start angles from, at most [rad]: the position limits,
        ``pi`` where a joint has none."""
        return np.where(np.isfinite(self.position_upper), self.position_upper, np.pi)

    @property
    def frame_id(self) -> int:
        """The index of the task frame in :attr:`model`'s frames."""
        return self._frame_id

    @property
    def model(self) -> Any:
        """The (reduced) Pinocchio model (a ``pinocchio.Model``); do not modify it."""
        return self._model

    def _frame_value(self, placement: Any) -> np.ndarray:
        p = placement.translation
        if self.task == "planar":
            return p[:2].copy()
        if self.task == "position":
            return p.copy()
        return np.concatenate([p, placement.rotation.reshape(-1)])

    def snapshot(self, q: np.ndarray, qd: np.ndarray) -> Snapshot:
        """M, S, g, J, h and x at ``(q, qd)`` [SI units, radians].

        With the compiled kernels enabled (:func:`torquemin.kernels.enabled`): four
        Pinocchio calls (``computeCoriolisMatrix``, which also leaves the world joint
        Jacobian ``data.J``, its derivative ``data.dJ`` and the joint placements;
        ``crba``; ``computeGeneralizedGravity``; ``updateFramePlacement``) and one
        kernel that reads ``Data`` through views made once and forms the frame terms
        (:func:`torquemin.kernels._numba_urdf.snapshot_terms`); else
        :meth:`reference_snapshot`. Both give the same arrays to round-off (1e-12,
        tests/test_pinocchio_snapshot.py)."""
        if not kernels.enabled():
            return self.reference_snapshot(q, qd)
        return self.fast_terms(q, qd)

    def _data_and_views(self, second: bool) -> tuple[Any, _DataViews]:
        """``(data, views)`` of this robot's ``Data``, or with ``second`` of its second
        one (made at the first use)."""
        if not second:
            return self._data, self._views
        if self._second_views is None:
            self._second_views = _DataViews(self._model.createData(), self._frame_id,
                                            self.n_joints, self.task_dim)
        return self._second_views.data, self._second_views

    def model_views(self, q: np.ndarray, qd: np.ndarray,
                    second: bool = False) -> tuple[np.ndarray, ...]:
        """The model at ``(q, qd)`` [rad, rad/s] left in Pinocchio's ``Data`` by four
        calls (``computeCoriolisMatrix``, ``crba``, ``computeGeneralizedGravity``,
        ``updateFramePlacement``), as views ``(M_upper, C, g, J6, dJ6, p, R)``: the
        inertia with its upper triangle filled [kg m^2], the Coriolis matrix [N m
        s/rad], the gravity torque [N m], the world joint Jacobian (6, n) and its time
        derivative, the frame origin [m] and rotation. Valid until the next call on
        this robot (for kernels that read them at once). With ``second``, in a second
        ``Data`` of this robot's, valid until the next such call: the views of the
        first (this method's without it, :meth:`nonlinear_views`') stay valid, so one
        kernel can read the model at two states."""
        pin, model = self._pin, self._model
        data, views = self._data_and_views(second)
        pin.computeCoriolisMatrix(model, data, q, qd)
        pin.crba(model, data, q)
        pin.computeGeneralizedGravity(model, data, q)
        pin.updateFramePlacement(model, data, self._frame_id)
        return views.M, views.C, views.g, views.J, views.dJ, views.p, views.R

    def nonlinear_views(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, ...]:
        """The model at ``(q, qd)`` for a method that needs only ``n = S qd + g`` of the
        velocity terms (MTN, MTND, MTNB): one ``computeAllTerms`` call (inertia, the
        nonlinear torque ``nle``, the world Jacobian and its derivative, the joint
        placements) and ``updateFramePlacement``, as views ``(M_upper, nle, J6, dJ6, p,
        R)`` [kg m^2, N m, -, -, m, -], valid until the next call on this robot."""
        pin, model, data, views = self._pin, self._model, self._data, self._views
        pin.computeAllTerms(model, data, q, qd)
        pin.updateFramePlacement(model, data, self._frame_id)
        return views.M, views.nle, views.J, views.dJ, views.p, views.R

    def fast_terms(self, q: np.ndarray, qd: np.ndarray) -> Snapshot:
        """:meth:`snapshot` on the compiled path (kernels must be importable)."""
        pin, model, data, views = self._pin, self._model, self._data, self._views
        q = np.asarray(q, dtype=float)
        qd = np.asarray(qd, dtype=float)
        pin.computeCoriolisMatrix(model, data, q, qd)
        pin.crba(model, data, q)
        pin.computeGeneralizedGravity(model, data, q)
        pin.updateFramePlacement(model, data, self._frame_id)
        n, m = views.n, views.m
        M, J, h, x = np.empty((n, n)), np.empty((m, n)), np.empty(m), np.empty(views.mx)
        views.kernel(views.M, views.J, views.dJ, views.p, views.R, qd, M, J, h, x)
        return Snapshot(q, qd, M, views.C.copy(), views.g.copy(), J, h, x)

    def models_along(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray
                     ) -> tuple[np.ndarray, ...]:
        """The model at each row of ``q``, ``qd`` (r, n) [rad, rad/s] as a horizon QP
        needs it (``mpc`` at its knots): ``(M, dtau_dq, dtau_dqd, tau, J, x)``, for the
        first ``d = len(qdd)`` rows the inertia [kg m^2] and the inverse dynamics at the
        accelerations ``qdd`` (d, n) [rad/s^2] with its derivatives (:meth:`inverse_
        dynamics_derivatives`: (d, n, n) [N m/rad], [N m s/rad] and (d, n) [N m]), and
        for every row the task Jacobian (r, m, n) and the task value (r, m, or 12 for a
        pose). One ``computeRNEADerivatives`` per dynamics row (a ``computeJointJacobians``
        for the others) and ``updateFramePlacement``, read by one kernel through the
        views of ``Data``, without a :class:`Snapshot` per row. Needs the compiled kernels
        (:func:`torquemin.kernels.enabled`); ``0 <= d <= r``."""
        q = np.ascontiguousarray(q, dtype=float)
        qd = np.ascontiguousarray(qd, dtype=float)
        qdd = np.ascontiguousarray(qdd, dtype=float)
        if qdd.ndim != 2 or qdd.shape[1] != q.shape[1] or qdd.shape[0] > len(q):
            raise ValueError(f"accelerations must be (d, {q.shape[1]}) with d <= {len(q)}, "
                             f"got shape {qdd.shape}")
        dynamics = qdd.shape[0]
        pin, model, data, views, fid = self._pin, self._model, self._data, self._views, \
            self._frame_id
        rows, n, m = q.shape[0], views.n, views.m
        M, dq, dqd = np.empty((dynamics, n, n)), np.empty((dynamics, n, n)), \
            np.empty((dynamics, n, n))
        tau = np.empty((dynamics, n))
        spare = (np.empty((n, n)), np.empty((n, n)), np.empty((n, n)), np.empty(n))
        J, x = np.empty((rows, m, n)), np.empty((rows, views.mx))
        kernel = kernels.compiled_urdf().knot_terms
        for k in range(rows):
            if k < dynamics:
                pin.computeRNEADerivatives(model, data, q[k], qd[k], qdd[k])
                out = M[k], dq[k], dqd[k], tau[k]
            else:
                pin.computeJointJacobians(model, data, q[k])
                out = spare  # (not written)
            pin.updateFramePlacement(model, data, fid)
            kernel(views.M, views.dtau_dq, views.dtau_dv, views.tau, views.J, views.p,
                   views.R, k < dynamics, *out, J[k], x[k])
        return M, dq, dqd, tau, J, x

    def inverse_dynamics_derivatives(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray
                                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(tau, dtau_dq, dtau_dqd)``: the inverse dynamics (Pinocchio's ``rnea``) at
        ``(q, qd, qdd)`` [rad, rad/s, rad/s^2] and its (n, n) derivatives [N m/rad, N m
        s/rad], from ``computeRNEADerivatives`` (Carpentier and Mansard, RSS 2018), as
        fresh arrays."""
        pin, model, data = self._pin, self._model, self._data
        q, qd, qdd = (np.asarray(v, dtype=float) for v in (q, qd, qdd))
        pin.computeRNEADerivatives(model, data, q, qd, qdd)
        return data.tau.copy(), data.dtau_dq.copy(), data.dtau_dv.copy()

    def reference_snapshot(self, q: np.ndarray, qd: np.ndarray) -> Snapshot:
        """:meth:`snapshot` through Pinocchio's own frame functions (the reference):
        ``crba``, ``computeCoriolisMatrix``, ``computeGeneralizedGravity``,
        ``forwardKinematics`` to second order, ``getFrameClassicalAcceleration``,
        ``computeFrameJacobian``, ``updateFramePlacement``."""
        pin, model, data, fid = self._pin, self._model, self._data, self._frame_id
        q = np.asarray(q, dtype=float)
        qd = np.asarray(qd, dtype=float)
        M = np.array(pin.crba(model, data, q))  # the upper triangle is filled
        np.copyto(M, M.T, where=self._below_diagonal)  # the same bits, fewer temporaries
        S = pin.computeCoriolisMatrix(model, data, q, qd).copy()
        g = pin.computeGeneralizedGravity(model, data, q).copy()
        pin.forwardKinematics(model, data, q, qd, self._zeros)
        acc = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        J6 = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
        x = self._frame_value(pin.updateFramePlacement(model, data, fid))
        m = self.task_dim
        if m == 6:
            J, h = J6.copy(), np.concatenate([acc.linear, acc.angular])
        else:
            J, h = J6[:m].copy(), acc.linear[:m].copy()
        return Snapshot(q=q, qd=qd, M=M, S=S, g=g, J=J, h=h, x=x)

    def velocity_quadratic_terms(self, q: np.ndarray,
                                 velocities: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The velocity-linear factors of the two velocity quadratics at ``q`` [rad], for
        each row ``v`` of ``velocities`` (r, n) [rad/s]: ``S[i] = S(q, v)`` (the Coriolis
        matrix of :meth:`snapshot`, ``c = S(q, v) v``) [N m s/rad] and ``Jdot[i]``
        (m, n), the task Jacobian's time derivative along ``v``, so ``h = Jdot v``
        [m/s^2] (rows as in :meth:`snapshot`). Both are linear in ``v``, so the bilinear
        forms ``S(a) b``, ``Jdot(a) b`` of any two velocities follow from these
        (used by the exact PTR instead of polarising snapshots). Returns ``(S, Jdot)``
        with shapes (r, n, n) and (r, m, n)."""
        pin, model, data, fid = self._pin, self._model, self._data, self._frame_id
        q = np.asarray(q, dtype=float)
        V = np.atleast_2d(np.asarray(velocities, dtype=float))
        n, m = model.nv, self.task_dim
        S = np.empty((V.shape[0], n, n))
        Jdot = np.empty((V.shape[0], m, n))
        if kernels.enabled():
            # one Pinocchio call per velocity: computeCoriolisMatrix also leaves the
            # world Jacobian and its derivative along v, from which a kernel forms the
            # frame's (kernels._numba_urdf.frame_jacobian_derivative)
            views = self._views
            derivative = kernels.compiled_urdf().frame_jacobian_derivative_into
            for i in range(V.shape[0]):
                v = V[i]
                pin.computeCoriolisMatrix(model, data, q, v)
                if i == 0:  # the frame's placement at q, from the joints' just computed
                    pin.updateFramePlacement(model, data, fid)
                S[i] = views.C
                derivative(views.J, views.dJ, views.p, v, Jdot[i])
            return S, Jdot
        for i, v in enumerate(V):
            S[i] = pin.computeCoriolisMatrix(model, data, q, v)
            pin.computeJointJacobiansTimeVariation(model, data, q, v)
            Jdot[i] = pin.getFrameJacobianTimeVariation(model, data, fid,
                                                        pin.LOCAL_WORLD_ALIGNED)[:m]
        return S, Jdot

    @property
    def joint_support(self) -> np.ndarray:
        """(n, n) ``support[a, j] = 1`` where joint ``a`` is joint ``j`` or one of its
        ancestors, for a robot whose joints all have one degree of freedom (then
        ``data.dJ`` along ``e_a`` is ``J_a x J_j`` on those columns, which a kernel
        computes from the Jacobian); (0, 0) for other robots."""
        model = self._model
        if any(model.joints[i].nv != 1 for i in range(1, model.njoints)):
            return np.zeros((0, 0))
        support = np.zeros((model.nv, model.nv))
        for j in range(1, model.njoints):
            for a in model.supports[j][1:]:
                support[model.joints[a].idx_v, model.joints[j].idx_v] = 1.0
        return support

    def unit_velocity_terms(self, q: np.ndarray, S_out: np.ndarray,
                            dJ_out: np.ndarray | None, second: bool = False
                            ) -> tuple[np.ndarray, ...]:
        """The model at ``q`` [rad] for a kernel that needs the velocity quadratics of
        any velocity (the compiled exact PTR): for each unit velocity ``e_a`` the
        Coriolis matrix ``S(q, e_a)`` into ``S_out[a]`` (n, n) [N m s/rad] and the world
        Jacobian's derivative ``dJ6(q, e_a)`` into ``dJ_out[a]`` (6, n) (both linear in
        the velocity; ``dJ_out`` None: not copied, for a kernel that forms it from the
        Jacobian, :attr:`joint_support`), from one ``computeCoriolisMatrix`` call each;
        then ``crba``, ``computeGeneralizedGravity`` and the frame placement. Returns views into
        Pinocchio's ``Data`` ``(M_upper, g, J6, p)``: the inertia [kg m^2] with its
        upper triangle filled, the gravity torque [N m], the world joint Jacobian (6,
        n) and the frame origin (3,) [m], valid until the next call on this robot. With
        ``second``, in the robot's second ``Data`` (as :meth:`model_views`), so that the
        views of :meth:`nonlinear_views` stay valid."""
        pin, model = self._pin, self._model
        data, views = self._data_and_views(second)
        q = np.asarray(q, dtype=float)
        unit = self._unit_velocities
        for a in range(model.nv):
            pin.computeCoriolisMatrix(model, data, q, unit[a])
            S_out[a] = views.C
            if dJ_out is not None:
                dJ_out[a] = views.dJ
        pin.updateFramePlacement(model, data, self._frame_id)
        pin.crba(model, data, q)
        pin.computeGeneralizedGravity(model, data, q)
        return views.M, views.g, views.J, views.p

    def task_value(self, q: np.ndarray) -> np.ndarray:
        """The frame's position [m] (planar: world x, y; pose: then the rotation matrix
        row by row)."""
        pin, model, data = self._pin, self._model, self._data
        pin.forwardKinematics(model, data, np.asarray(q, dtype=float))
        return self._frame_value(pin.updateFramePlacement(model, data, self._frame_id))

    def task_error(self, x_desired: np.ndarray, x: np.ndarray) -> np.ndarray:
        """``x_desired - x`` [m]; for a pose ``(p_d - p, log3(R_d R^T))`` [m, rad]."""
        x_desired, x = np.asarray(x_desired, float), np.asarray(x, float)
        if self.task != "pose":
            return x_desired - x
        R_d, R = x_desired[3:].reshape(3, 3), x[3:].reshape(3, 3)
        return np.concatenate([x_desired[:3] - x[:3], self._pin.log3(R_d @ R.T)])

    # ------------------------------------------------------------------ scenarios
    def line_start(self) -> np.ndarray:
        """Where a straight-line trajectory starts: the task's position part at ``q0`` [m]."""
        x = self.task_value(self.q0)
        return x[:3] if self.task == "pose" else x

    def trajectory_from_line(self, line: Line) -> Line | ConstantOrientationLine:
        """The task trajectory for a position ``line``: the line itself, or for a pose
        the line with the start orientation held constant."""
        if self.task != "pose":
            return line

        rotation = self.task_value(self.q0)[3:].reshape(3, 3)
        return ConstantOrientationLine(position=line, rotation=rotation)

    def reach(self) -> tuple[np.ndarray, float]:
        """``(centre, radius)``: a ball around the first joint [m] that contains every
        position the frame can reach (the sum of the distances between consecutive
        joints and from the last joint to the frame)."""
        pin, model, data = self._pin, self._model, self._data
        pin.forwardKinematics(model, data, self.q0)
        pin.updateFramePlacement(model, data, self._frame_id)
        radius = sum(float(np.linalg.norm(model.jointPlacements[i].translation))
                     for i in range(2, model.njoints))
        radius += float(np.linalg.norm(model.frames[self._frame_id].placement.translation))
        return data.oMi[1].translation.copy(), radius

    def check_reachable(self, points: np.ndarray, margin: float = 1e-6) -> None:
        """Raise :class:`UserInputError` if a point of the line is certainly out of reach
        (outside the ball of :meth:`reach`)."""
        centre, radius = self.reach()
        pts = np.atleast_2d(points)
        dist = np.linalg.norm(pts - centre[: pts.shape[1]], axis=1)
        bad = np.flatnonzero(dist > radius - margin)
        if bad.size:
            p = ", ".join(f"{v:.4f}" for v in pts[bad[0]])
            raise UserInputError(f"the target passes through ({p}) m, {dist[bad[0]]:.4f} m from "
                                 f"the first joint, beyond the arm's reach of {radius:.4f} m",
                                 field="trajectory.displacement")


class _DataViews:
    """Numpy views into one Pinocchio ``Data``, made once: the arrays stay where they
    are for the life of ``data``, so a step reads the results of a Pinocchio call
    without another crossing into C++ (``data.M`` and the others are views, not
    copies; a test checks that they follow later calls)."""

    __slots__ = ("data", "M", "C", "g", "nle", "J", "dJ", "p", "R", "n", "m", "mx",
                 "kernel", "dtau_dq", "dtau_dv", "tau")
    kernel: Any

    def __init__(self, data: Any, frame_id: int, n: int, m: int) -> None:
        self.data = data  # keeps the arrays alive
        self.n, self.m, self.mx = n, m, 12 if m == 6 else m
        self.kernel = kernels.compiled_urdf().snapshot_terms if kernels.AVAILABLE else None
        self.M, self.C, self.g, self.J, self.dJ = data.M, data.C, data.g, data.J, data.dJ
        self.nle = data.nle
        self.dtau_dq, self.dtau_dv, self.tau = data.dtau_dq, data.dtau_dv, data.tau
        placement = data.oMf[frame_id]
        self.p, self.R = placement.translation, placement.rotation


def _rebuild(args: dict[str, Any]) -> PinocchioRobot:
    return PinocchioRobot(**args)


# ---------------------------------------------------------------- factories
def load_urdf(path: str | Path, **options: Any) -> PinocchioRobot:
    """A :class:`PinocchioRobot` from a URDF file; ``options`` as for the class."""
    path = Path(path).expanduser()
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise UserInputError(f"no URDF file {path}", field="robot.urdf") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserInputError(f"cannot read {path}: {getattr(exc, 'strerror', None) or exc}",
                             field="robot.urdf") from None
    options.setdefault("name", path.stem)
    return PinocchioRobot(text, source=str(path), urdf_path=path, **options)


def installed_robot(name: str, **options: Any) -> PinocchioRobot:
    """A robot of ``example-robot-data`` by name (:data:`INSTALLED`), with its default
    frame, start configuration and locked gripper joints unless ``options`` say
    otherwise."""
    path = installed_urdf(name)  # refuses an unknown name
    spec = INSTALLED[name.lower()]
    options.setdefault("frame", spec.frame)
    options.setdefault("locked_joints", spec.locked_joints)
    if options.get("q0") is None:
        options["q0"] = np.deg2rad(spec.q0_deg)
    options.setdefault("name", name.lower())
    return PinocchioRobot(path.read_text(), source=f"robot {name!r}", urdf_path=path,
                          **options)


def from_planar_arm(arm: PlanarArm, **options: Any) -> PinocchioRobot:
    """The planar arm as a Pinocchio robot with the planar position task (for checking
    one backend against the other). The arm's in-plane gravity becomes ``(gx, gy, 0)``."""
    options.setdefault("task", "planar")
    options.setdefault("frame", "end_effector")
    options.setdefault("gravity", (float(arm.gravity[0]), float(arm.gravity[1]), 0.0))
    options.setdefault("torque_limits", arm.torque_limits)
    options.setdefault("q0", arm.q0)
    options.setdefault("locked_joints", ())
    options.setdefault("position_limits", np.column_stack([arm.position_lower,
                                                           arm.position_upper]))
    options.setdefault("velocity_limits", arm.velocity_limits)
    options.setdefault("name", f"{arm.name} (pinocchio)")
    return PinocchioRobot(planar_arm_urdf(arm), source="generated planar arm URDF", **options)


__all__ = ["PinocchioRobot", "LimitWarning", "TASKS", "INSTALLED", "load_urdf", "installed_robot",
           "from_planar_arm", "planar_arm_urdf", "prepare_urdf", "robots_folder",
           "installed_urdf", "import_pinocchio"]
