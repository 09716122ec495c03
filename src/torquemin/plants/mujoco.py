"""MuJoCo as an independent plant (the ``mujoco`` package, extra ``torquemin[mujoco]``).

At every step the method's *torque* (not its acceleration) is applied to a MuJoCo model
of the same robot, MuJoCo advances the state by the same ``Ts``, and the next control
step starts from MuJoCo's state. The MuJoCo model is built independently of the
method's model:

- a :class:`~torquemin.robots.planar.PlanarArm` becomes generated MJCF (hinges about z,
  point inertials, no geometry);
- a :class:`~torquemin.robots.pinocchio.PinocchioRobot` is loaded from the same URDF
  (MuJoCo reads URDF), with its locked joints made fixed at zero, as in Pinocchio's
  reduced model.

Everything MuJoCo models beyond the rigid-body equations of the spec is switched off:
joint damping, armature, friction loss, springs, joint limits and contacts (the whole
constraint solver). What remains is ``M(q) qdd + c(q, qd) + g(q) = tau``.

Integrators (``integrator``):

- ``rk4`` (default): MuJoCo's 4th-order Runge-Kutta with the torque held over the step
  (zero-order hold), the closest to the continuous robot;
- ``euler``: MuJoCo's semi-implicit Euler, ``qd+ = qd + Ts qdd``, ``q+ = q + Ts qd+``;
- ``implicitfast``: MuJoCo's implicit-in-velocity Euler (same as ``euler`` here, since
  nothing is damped, up to its treatment of the Coriolis terms);
- ``eq9``: MuJoCo's forward dynamics of the applied torque, integrated with the report's
  eq. 9 (``qd+ = qd + Ts qdd``, ``q+ = q + Ts qd + Ts^2 qdd / 2``): only the model
  differs from the default plant, not the integration.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np

from torquemin.errors import UserInputError
from torquemin._optional import require

if TYPE_CHECKING:
    from torquemin.core.step import Step
    from torquemin.robots.pinocchio import PinocchioRobot
    from torquemin.robots.planar import PlanarArm

#: Integrators of :class:`MujocoPlant` (the first is the default).
INTEGRATORS = ("rk4", "euler", "implicitfast", "eq9")

#: Inertia given to the axes a planar link never turns about [kg m^2] (MuJoCo needs
#: positive principal inertias; these axes are not excited by hinges about z).
OFF_AXIS_INERTIA = 1e-9


def import_mujoco() -> ModuleType:
    """The ``mujoco`` module, or a :class:`UserInputError` that names the extra."""
    return require("mujoco", "the MuJoCo plant", "mujoco", field="plant")


def full_inertia(mujoco: ModuleType, model: Any, data: Any) -> np.ndarray:
    """The dense (nv, nv) inertia matrix of ``data`` (after ``mj_forward``) [kg m^2].

    ``mj_fullM`` changed its signature in MuJoCo 3.10 from ``(m, dst, qM)`` to
    ``(m, d, dst)``; both are handled."""
    dst = np.zeros((model.nv, model.nv))
    try:
        mujoco.mj_fullM(model, data, dst)
    except TypeError:  # MuJoCo before 3.10
        mujoco.mj_fullM(model, dst, data.qM)
    return dst


def planar_arm_mjcf(arm: PlanarArm) -> str:
    """MJCF of a :class:`~torquemin.robots.planar.PlanarArm`: link ``i`` along its x
    axis, hinge about z at its start, centre of mass at ``link_com[i]`` with the inertia
    ``link_inertia[i]`` about z. Gravity ``(gx, gy, 0)`` [m/s^2]."""
    def num(v: float) -> str:
        return repr(float(v))

    gx, gy = arm.gravity
    body_open, body_close = [], []
    offset = 0.0
    for i, (length, mass, com, inertia) in enumerate(zip(
            arm.link_lengths, arm.link_masses, arm.link_com, arm.link_inertia)):
        izz = max(float(inertia), OFF_AXIS_INERTIA)
        body_open.append(
            f'<body name="link{i + 1}" pos="{num(offset)} 0 0">'
            f'<joint name="joint{i + 1}" type="hinge" axis="0 0 1"/>'
            f'<inertial pos="{num(com)} 0 0" mass="{num(mass)}" '
            f'diaginertia="{OFF_AXIS_INERTIA!r} {izz!r} {izz!r}"/>')
        body_close.append("</body>")
        offset = float(length)
    return (f'<mujoco model="planar arm"><option gravity="{num(gx)} {num(gy)} 0"/>'
            f'<worldbody>{"".join(body_open)}{"".join(body_close)}</worldbody></mujoco>')


def urdf_for_mujoco(robot: PinocchioRobot) -> str:
    """The robot's prepared URDF with its locked joints fixed (at zero)."""
    root = ET.fromstring(robot.urdf_xml)
    locked = set(robot.locked_joints)
    for joint in root.iter("joint"):
        if joint.get("name") in locked:
            joint.set("type", "fixed")
            for tag in ("axis", "limit", "dynamics", "mimic"):
                for child in joint.findall(tag):
                    joint.remove(child)
    return ET.tostring(root, encoding="unicode")


class MujocoPlant:
    """MuJoCo simulating ``robot`` under the methods' torques.

    Parameters
    ----------
    robot : a :class:`~torquemin.robots.planar.PlanarArm` or a
        :class:`~torquemin.robots.pinocchio.PinocchioRobot`.
    dt : the step ``Ts`` [s] (MuJoCo's timestep).
    integrator : one of :data:`INTEGRATORS` (see the module docstring).
    """

    independent = True  # the state comes from another model than the method's

    def __init__(self, robot: Any, dt: float, integrator: str = "rk4") -> None:
        # robot: Any, told apart by its attributes (urdf_xml or link_lengths), not its class
        mujoco = import_mujoco()
        if integrator not in INTEGRATORS:
            raise UserInputError(f"got {integrator!r}; allowed: {', '.join(INTEGRATORS)}",
                                 field="plant.integrator")
        if not dt > 0:
            raise UserInputError("must be > 0 [s]", field="control.dt")
        self._mj = mujoco
        self.integrator = integrator
        self.name = "mujoco"
        self.dt = float(dt)
        if hasattr(robot, "urdf_xml"):
            xml, joints = urdf_for_mujoco(robot), list(robot.joint_names)
            gravity = np.asarray(robot.gravity, float)
        elif hasattr(robot, "link_lengths"):
            xml = planar_arm_mjcf(robot)
            joints = [f"joint{i + 1}" for i in range(robot.n_joints)]
            gravity = np.array([robot.gravity[0], robot.gravity[1], 0.0])
        else:
            raise UserInputError(f"the MuJoCo plant cannot model a {type(robot).__name__}; "
                                 "it takes planar arms and URDF robots", field="plant")
        try:
            model = mujoco.MjModel.from_xml_string(xml)
        except ValueError as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else "error"
            raise UserInputError(f"MuJoCo cannot load the robot ({first})",
                                 field="plant") from None
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in joints]
        if min(ids) < 0 or model.nv != len(joints):
            raise UserInputError(f"MuJoCo's model of the robot has joints "
                                 f"{[model.joint(i).name for i in range(model.njnt)]}, "
                                 f"expected {joints}", field="plant")
        self.qpos_index = np.array([model.jnt_qposadr[i] for i in ids])
        self.dof_index = np.array([model.jnt_dofadr[i] for i in ids])
        # the rigid-body equations only
        model.opt.timestep = self.dt
        model.opt.gravity[:] = gravity
        flags = mujoco.mjtDisableBit
        model.opt.disableflags |= int(flags.mjDSBL_CONSTRAINT | flags.mjDSBL_CONTACT
                                      | flags.mjDSBL_LIMIT | flags.mjDSBL_FRICTIONLOSS
                                      | flags.mjDSBL_SPRING | flags.mjDSBL_DAMPER)
        model.dof_damping[:] = 0.0
        model.dof_armature[:] = 0.0
        model.dof_frictionloss[:] = 0.0
        model.jnt_stiffness[:] = 0.0
        model.opt.integrator = {
            "rk4": mujoco.mjtIntegrator.mjINT_RK4,
            "euler": mujoco.mjtIntegrator.mjINT_EULER,
            "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
            "eq9": mujoco.mjtIntegrator.mjINT_EULER,  # unused: eq9 integrates itself
        }[integrator]
        self.model = model
        self.data = mujoco.MjData(model)

    # ------------------------------------------------------------------ plant
    def _load(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray | None) -> None:
        d = self.data
        d.qpos[self.qpos_index] = q
        d.qvel[self.dof_index] = qd
        d.qfrc_applied[:] = 0.0
        if tau is not None:
            d.qfrc_applied[self.dof_index] = tau
        d.time = 0.0

    def reset(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Start from ``(q, qd)`` [rad, rad/s]."""
        self._load(q, qd, None)
        self._mj.mj_forward(self.model, self.data)

    def advance(self, q: np.ndarray, qd: np.ndarray, step: Step,
                dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Apply ``step.tau`` [N m] for one step from ``(q, qd)``; MuJoCo's next state."""
        if abs(dt - self.dt) > 1e-12 * self.dt:
            raise UserInputError(f"the MuJoCo plant was built for dt = {self.dt} s, the "
                                 f"simulation runs at {dt} s", field="control.dt")
        mj, m, d = self._mj, self.model, self.data
        self._load(q, qd, step.tau)
        if self.integrator == "eq9":
            mj.mj_forward(m, d)
            qdd = d.qacc[self.dof_index].copy()
            return q + qd * dt + 0.5 * qdd * dt * dt, qd + qdd * dt
        mj.mj_step(m, d)
        return d.qpos[self.qpos_index].copy(), d.qvel[self.dof_index].copy()

    # ------------------------------------------------------------------ model checks
    def acceleration(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """MuJoCo's forward dynamics: the joint acceleration that ``tau`` [N m] produces
        at ``(q, qd)`` [rad/s^2]."""
        self._load(q, qd, tau)
        self._mj.mj_forward(self.model, self.data)
        return self.data.qacc[self.dof_index].copy()

    def inertia(self, q: np.ndarray) -> np.ndarray:
        """MuJoCo's joint-space inertia at ``q``, in the robot's joint order [kg m^2]."""
        self._load(q, np.zeros(len(self.dof_index)), None)
        self._mj.mj_forward(self.model, self.data)
        full = full_inertia(self._mj, self.model, self.data)
        return full[np.ix_(self.dof_index, self.dof_index)]

    def bias(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """MuJoCo's ``c(q, qd) + g(q)`` [N m], in the robot's joint order."""
        self._load(q, qd, None)
        self._mj.mj_forward(self.model, self.data)
        return self.data.qfrc_bias[self.dof_index].copy()
